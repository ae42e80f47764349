"""Pure numpy/OpenCV core: models, estimation, trajectories, controllers, synthetic loop.

Nothing under ``core`` imports rclpy or pybullet.
"""
