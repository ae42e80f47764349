"""Homing on a robot: feature_matcher, model_estimator and switching_controller.

    ros2 launch twoview_servo_ros homing.launch.py image:=/camera/image_raw \\
        camera_info:=/camera/camera_info cmd_vel:=/cmd_vel params_file:=my_robot.yaml

Teach the target (``ros2 service call /capture_target std_srvs/srv/Trigger`` at the goal, or
``target_image_path`` in the params file), then ``ros2 service call /start
std_srvs/srv/Trigger``. ``--show-args`` lists the arguments.

What runs, with which params files, overrides and remaps, comes from the package's process
graph (``twoview_servo_ros.graph.launch_specs('homing', ...)``), the table ``twoview-servo``
starts its own processes from; this file only turns those specs into launch actions.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from twoview_servo_ros import graph

GRAPH = 'homing'


def _actions(context):
    values = {a.name: LaunchConfiguration(a.name).perform(context)
              for a in graph.LAUNCH_ARGUMENTS[GRAPH]}
    one_host = graph.parse_bool('one_host_dds', values['one_host_dds'])
    actions = [SetEnvironmentVariable(k, v)
               for k, v in graph.dds_environment(context.environment, one_host).items()]
    for spec in graph.launch_specs(GRAPH, values):
        actions.append(Node(
            package='twoview_servo_ros', executable=spec.executable, name=spec.name,
            namespace='',  # a full name: the overrides below are node-qualified, as the CLI's
            output='screen', arguments=list(spec.arguments),
            parameters=list(spec.params_files) + ([spec.overrides] if spec.overrides else []),
            remappings=list(spec.remaps), ros_arguments=['--log-level', values['log_level']]))
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description,
                               choices=list(a.choices) or None)
         for a in graph.LAUNCH_ARGUMENTS[GRAPH]]
        + [OpaqueFunction(function=_actions)])
