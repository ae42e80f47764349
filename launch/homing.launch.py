"""Homing on a robot: feature_matcher, model_estimator and switching_controller.

    ros2 launch twoview_servo_ros homing.launch.py image:=/camera/image_raw \\
        camera_info:=/camera/camera_info cmd_vel:=/cmd_vel params_file:=my_robot.yaml

Teach the target (``ros2 service call /capture_target std_srvs/srv/Trigger`` at the goal, or
``target_image_path`` in the params file), then ``ros2 service call /start
std_srvs/srv/Trigger``. ``--show-args`` lists the arguments.

What runs, with which params files, overrides and remaps, comes from the package's process
graph (``twoview_servo_ros.processes.graph.launch_specs('homing', ...)``), the table
``twoview-servo`` starts its own processes from; this file only names the graph
(``twoview_servo_ros.processes.launching`` makes the actions).
"""
from twoview_servo_ros.processes.launching import description

GRAPH = 'homing'


def generate_launch_description():
    return description(GRAPH)
