"""Wire formats: the versioned layouts over standard ROS messages, their codecs, compressed
image payloads and rosbag2 files. No rclpy here: the nodes, the replay and the bag tools share
them."""
