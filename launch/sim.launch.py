"""The simulated closed loop: p3dx_sim (PyBullet P3-DX) and the three servo nodes.

    ros2 launch twoview_servo_ros sim.launch.py scene:=mixed start:='1.0 -3.0 0.0' rig:=typical

With ``teach:=true`` (the default) the one-shot ``sim_teach`` process teaches by showing, as
``twoview-servo sim`` does: the robot is put at the target pose, the target image captured,
the robot put at the start and the servo started; the robot then homes. The simulator runs
on the wall clock unless ``lockstep:=true``, and the servo nodes on its /clock
(``use_sim_time``). ``--show-args`` lists the arguments.

What runs, with which params files, overrides and remaps, comes from the package's process
graph (``twoview_servo_ros.graph.launch_specs('sim', ...)``), the table ``twoview-servo sim``
starts its own processes from; this file only turns those specs into launch actions.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from twoview_servo_ros import graph

GRAPH = 'sim'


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
