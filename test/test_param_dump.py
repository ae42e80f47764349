"""Dump and reload: what ``ros2 param dump`` does, through rclpy's parameter services.

For each of the six nodes: list_parameters and get_parameters (the services ros2param
calls) return every declared parameter, also with the empty array ``policy.schedule_s``
among them; the dump, written as ros2param writes it (dotted names nested, under
``/<node>: ros__parameters``), passes the strict loader and, given back with
``--params-file``, gives a fresh node the same values.

And the package params file, as rcl reads it, gives each node exactly the defaults it
declares (those of core/schema.py): the file changes no value.
"""
import shutil
import time

import pytest
import yaml

import rclpy
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python

from twoview_servo_ros.core import params, schema
from twoview_servo_ros.nodes.common import unknown_overrides
from twoview_servo_ros.nodes.controller_node import ControllerNode
from twoview_servo_ros.nodes.estimator_node import EstimatorNode
from twoview_servo_ros.nodes.matcher_node import MatcherNode

pytestmark = [pytest.mark.ros, pytest.mark.sim]

DOMAIN_ID = 190


def _sim_node(**kw):
    from twoview_servo_ros.nodes.sim_node import SimNode
    return SimNode(**kw)


def _record_node(**kw):
    from twoview_servo_ros.nodes.bag_record_node import BagRecordNode
    return BagRecordNode(**kw)


def _play_node(**kw):
    from twoview_servo_ros.nodes.bag_play_node import BagPlayNode
    return BagPlayNode(**kw)


# node name -> (constructor, overrides that differ from the defaults)
NODES = {
    'feature_matcher': (MatcherNode, [Parameter('matcher.ratio', value=0.7),
                                      Parameter('matcher.n_features', value=800),
                                      Parameter('image_transport', value='compressed')]),
    'model_estimator': (EstimatorNode, [Parameter('estimator.h_threshold_px', value=2.0),
                                        Parameter('camera.cx', value=321.5)]),
    'switching_controller': (ControllerNode, [Parameter('controller.k_c', value=0.3),
                                              Parameter('limits.v_max', value=0.8)]),
    'p3dx_sim': (_sim_node, [Parameter('start_z', value=-4.0),
                             Parameter('camera.width', value=320),
                             Parameter('camera.height', value=240)]),
    'bag_record': (_record_node, [Parameter('storage', value='sqlite3'),
                                  Parameter('topics', value=['cmd_vel', 'odom'])]),
    'bag_play': (_play_node, [Parameter('rate', value=2.0),
                              Parameter('remap', value=['cmd_vel:=other'])]),
}


def needed(node_name: str, tmp_path) -> list:
    """What a bag tool needs to start: the recorder a directory to write (by default it
    writes into the working directory), the player a bag (and a wait before playing it,
    so that it does not shut the context down while it is being dumped)."""
    if node_name == 'bag_record':
        return [Parameter('output', value=str(tmp_path / 'rec'))]
    if node_name == 'bag_play':
        from twoview_servo_ros.wire.bag import BagWriter, qos_profile_yaml
        from twoview_servo_ros.wire.bag import messages as M
        bag = tmp_path / 'play'
        if not bag.exists():
            with BagWriter(bag) as w:
                w.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist', qos_profile_yaml())
                w.write('/cmd_vel', 1_000_000, M.twist_to_msg(0.0, 0.0))
        return [Parameter('bag', value=str(bag)), Parameter('delay_s', value=60.0)]
    return []


def new_context(args=None) -> Context:
    c = Context()
    rclpy.init(context=c, domain_id=DOMAIN_ID, args=args)
    return c


def call(ex, client, request, timeout_s: float = 10.0):
    assert client.wait_for_service(timeout_sec=timeout_s), client.srv_name
    fut = client.call_async(request)
    end = time.monotonic() + timeout_s
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert fut.done(), f'no answer from {client.srv_name}'
    return fut.result()


def dump(ctx, node) -> dict:
    """``ros2 param dump /<node>`` as a dict, through the node's parameter services."""
    probe = rclpy.create_node('dump_probe', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        name = node.get_fully_qualified_name()
        lst = call(ex, probe.create_client(ListParameters, f'{name}/list_parameters'),
                   ListParameters.Request())
        names = sorted(lst.result.names)
        got = call(ex, probe.create_client(GetParameters, f'{name}/get_parameters'),
                   GetParameters.Request(names=names))
    finally:
        ex.remove_node(node)
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown()
    assert len(got.values) == len(names), f'get_parameters answered {len(got.values)} of ' \
        f'{len(names)} names'
    nested: dict = {}
    for n, v in zip(names, got.values):
        value = parameter_value_to_python(v)
        if not isinstance(value, (str, bytes)) and hasattr(value, '__len__'):
            value = list(value)
        d = nested
        *heads, last = n.split('.')
        for h in heads:
            d = d.setdefault(h, {})
        d[last] = value
    return {name: {'ros__parameters': nested}}


def values(node) -> dict:
    out = {}
    for n, p in node._parameters.items():
        v = p.value
        out[n] = list(v) if v is not None and not isinstance(v, (str, bytes, bool, int,
                                                                 float)) else v
    return out


@pytest.mark.parametrize('node_name', list(NODES))
def test_dump_returns_every_parameter_and_reloads_to_the_same_values(node_name, tmp_path):
    make, overrides = NODES[node_name]
    overrides = overrides + needed(node_name, tmp_path)
    ctx = new_context()
    try:
        node = make(context=ctx, parameter_overrides=overrides)
        before = values(node)
        doc = dump(ctx, node)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    flat = params.flatten(doc['/' + node_name]['ros__parameters'])
    assert set(flat) == set(before), 'the dump lost parameters'
    for p in overrides:
        assert flat[p.name] == p.value
    if node_name == 'switching_controller':
        assert flat['policy.schedule_s'] == []
    path = tmp_path / f'{node_name}.yaml'
    path.write_text(yaml.safe_dump(doc, default_flow_style=False))
    params.read_params_document(path)  # the strict loader takes a dump as it is
    if node_name == 'bag_record':  # a bag is never overwritten: the reload writes anew
        shutil.rmtree(tmp_path / 'rec')

    ctx = new_context(['--ros-args', '--params-file', str(path)])
    try:
        node = make(context=ctx)
        after = values(node)
        assert unknown_overrides(node) == []
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert after == before


def test_a_nonempty_schedule_survives_the_round_trip(tmp_path):
    over = [Parameter('policy.schedule_s', value=[10.0, 20.0, 35.0]),
            Parameter('policy.name', value='schedule')]
    ctx = new_context()
    try:
        node = ControllerNode(context=ctx, parameter_overrides=over)
        doc = dump(ctx, node)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    path = tmp_path / 'c.yaml'
    path.write_text(yaml.safe_dump(doc))
    ctx = new_context(['--ros-args', '--params-file', str(path)])
    try:
        node = ControllerNode(context=ctx)
        assert list(node.get_parameter('policy.schedule_s').value) == [10.0, 20.0, 35.0]
        assert node.params.configs()['policy'].schedule_s == (10.0, 20.0, 35.0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('node_name', list(NODES))
def test_the_package_params_file_gives_each_node_the_schema_s_defaults(node_name, tmp_path):
    """Started with ``--params-file config/twoview_servo.yaml`` (rcl's reading, not the
    strict loader's), a node has the values it has without the file, and those are the
    schema's defaults, of the same types: the generated file changes nothing."""
    make, _ = NODES[node_name]
    given = needed(node_name, tmp_path)
    got = {}
    for args in (None, ['--ros-args', '--params-file', str(params.default_params_path())]):
        ctx = new_context(args)
        try:
            node = make(context=ctx, parameter_overrides=given)
            got[args is None] = values(node), {n: p.type_ for n, p in node._parameters.items()}
            assert unknown_overrides(node) == []
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
        if node_name == 'bag_record':
            shutil.rmtree(tmp_path / 'rec')
    assert got[False] == got[True]
    vals, types = got[False]
    want = params.node_defaults(node_name)
    assert set(vals) == set(want)
    skip = {p.name for p in given}
    for name, value in want.items():
        if name not in skip:
            assert vals[name] == value, (node_name, name)
            assert types[name].name.lower() == params.ros_type(value), (node_name, name)
    assert len(schema.node_params(node_name)) + sum(
        len(params.field_defaults(s)) for s in schema.NODES[node_name]) \
        + len(schema.ROS_AUTOMATIC) == len(vals)
