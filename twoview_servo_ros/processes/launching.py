"""The launch description of a process graph (``graph.LAUNCH_ARGUMENTS``, ``launch_specs``):
what ``launch/*.launch.py`` return, so that the two files hold only their graph's name.

``launch`` and ``launch_ros`` are imported when a description is made, not with this
module: every ROS 2 install has them, the package's own tests and tools do not need them.
"""
from __future__ import annotations

from typing import Any

from . import graph


def description(graph_name: str) -> Any:
    """A ``LaunchDescription`` of ``graph_name``: its arguments declared, then (once they
    are known) the one-host DDS profile where asked and one ``Node`` per spec."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    arguments = graph.LAUNCH_ARGUMENTS[graph_name]  # KeyError: not a graph of the package
    return LaunchDescription(
        [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description,
                               choices=list(a.choices) or None) for a in arguments]
        + [OpaqueFunction(function=lambda context: _actions(graph_name, context))])


def _actions(graph_name: str, context: Any) -> list:
    from launch.actions import SetEnvironmentVariable
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    values = {a.name: LaunchConfiguration(a.name).perform(context)
              for a in graph.LAUNCH_ARGUMENTS[graph_name]}
    one_host = graph.parse_bool('one_host_dds', values['one_host_dds'])
    actions = [SetEnvironmentVariable(k, v)
               for k, v in graph.dds_environment(context.environment, one_host).items()]
    for spec in graph.launch_specs(graph_name, values):
        actions.append(Node(
            package='twoview_servo_ros', executable=spec.executable, name=spec.name,
            namespace='',  # a full name: the overrides below are node-qualified, as the CLI's
            output='screen', arguments=list(spec.arguments),
            parameters=list(spec.params_files) + ([spec.overrides] if spec.overrides else []),
            remappings=list(spec.remaps), ros_arguments=['--log-level', values['log_level']]))
    return actions
