"""What every node of the package shares: ``main()``, parameters, diagnostics and input QoS.

- :func:`run_node` is the ``main()`` of ros2/demos: init, spin, catch Ctrl-C and external
  shutdown, then ``destroy_node()`` and ``try_shutdown()``.
- :class:`SectionParams` declares the parameters of core config sections from
  ``core.params`` and ``core.schema`` (the one source of names, defaults and ranges), with
  descriptors so rclpy rejects out-of-range values itself, and validates cross-field updates
  with ``params.validate_flat``; :func:`declare_node_params` declares a node's own
  parameters from ``core.schema`` the same way.
- :class:`Diagnostics` publishes a ``diagnostic_msgs/DiagnosticArray`` on ``diagnostics``:
  one status per node with its state and counters of rejected inputs.
- :func:`latest_only_qos`: keep-last depth 1, so a slow node processes only the newest frame
  and never builds a backlog (drop-oldest).
"""
from __future__ import annotations

import signal
from typing import Any, Callable, Iterable, Optional

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions

from ..core import params, schema
from ..core.outcome import EXIT_BAD_INPUT

SPIN_PERIOD_S = 0.1


def latest_only_qos(best_effort: bool = False) -> QoSProfile:
    """Keep-last depth 1 (drop-oldest): the reader holds only the newest sample.

    Reliable by default so that a lockstep simulation never loses a frame; ``best_effort``
    matches a best-effort publisher such as many camera drivers (a reliable reader would not).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                                   else ReliabilityPolicy.RELIABLE),
                      durability=DurabilityPolicy.VOLATILE)


def transient_local_qos() -> QoSProfile:
    """Latched topics (``target/image``): a late subscriber still gets the last sample."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def steady_clock() -> Clock:
    """A wall clock for timers that must run whatever ``use_sim_time`` says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class _StopRequest:
    """Set by SIGINT / SIGTERM; the spin loop checks it between callbacks.

    Raising KeyboardInterrupt from the handler instead could land inside rclpy's C++ take of
    a message and come out as a RuntimeError; a flag is only read between callbacks.
    """

    def __init__(self) -> None:
        self.signum = 0

    def __call__(self, signum: int, frame: Any) -> None:
        self.signum = signum


def run_node(node_cls: Callable[[], Node], args: Optional[list[str]] = None) -> int:
    """``main()`` of a node: spin ``node_cls()`` until SIGINT, SIGTERM or external shutdown.

    rclpy's own signal handler would shut the context down before ``destroy_node`` runs, so
    a node could not publish on its way out (the controller's final zero velocity). It is
    therefore off: SIGINT and SIGTERM set a flag that the spin loop, woken at least every
    ``SPIN_PERIOD_S``, reads; then ``destroy_node()`` runs with the context still valid.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node = None
    status = 0
    try:
        node = node_cls()
        unknown = unknown_overrides(node)
        if unknown:
            raise params.ParamsError('; '.join(unknown))
        while rclpy.ok() and not stop.signum:
            rclpy.spin_once(node, timeout_sec=SPIN_PERIOD_S)
    except params.ParamsError as exc:  # a bad params file: the node refuses to start
        if node is not None:  # else the declaration that refused it has logged it
            node.get_logger().error(f'invalid parameters, not starting: {exc}')
        status = EXIT_BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


# ----------------------------------------------------------------------------------------------
# Parameters


def _descriptor(name: str, value: Any, description: str,
                rng: Optional[tuple[float, float]] = None) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, description=description)
    lo_hi = rng if rng is not None else params.RANGES.get(name)
    if lo_hi is not None and not isinstance(value, bool):
        if isinstance(value, int):
            d.integer_range = [IntegerRange(from_value=int(lo_hi[0]), to_value=int(lo_hi[1]),
                                            step=1)]
        elif isinstance(value, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo_hi[0]),
                                                         to_value=float(lo_hi[1]), step=0.0)]
    return d


def _overrides(node: Node) -> dict[str, Parameter]:
    """The values the command line and the params files give this node (by name).

    rclpy keeps them in ``Node._parameter_overrides`` and offers no public accessor; with
    ``allow_undeclared_parameters=False`` (the default) it drops those never declared.
    """
    return dict(getattr(node, '_parameter_overrides', {}) or {})


def unknown_overrides(node: Node) -> list[str]:
    """Overrides that name no declared parameter of ``node`` nor of any node of the package
    (a ``/**`` value is meant for all nodes), each with the nearest declared name."""
    declared = set(node._parameters)
    known = params.known_names()
    return [f"unknown parameter '{n}'{params.nearest(n, declared)}"
            for n in sorted(set(_overrides(node)) - declared) if n not in known]


def declare_with_descriptor(node: Node, name: str, value: Any, description: str,
                            rng: Optional[tuple[float, float]] = None) -> Any:
    """Declare one parameter with a description and a range (``rng``, else ``params.RANGES``).

    An empty list default is declared as a DOUBLE_ARRAY (rclpy cannot infer a type from
    ``[]``) and then SET to an empty array: a parameter left "not set" breaks the
    get_parameters service (so ``ros2 param dump``), and a params file's ``[]`` (which rcl
    reads as "not set") ends up the same empty array.

    An override of the wrong type or out of range raises ``params.ParamsError`` naming the
    parameter, after an error line in the node's log.
    """
    desc = _descriptor(name, value, description, rng)
    try:
        if isinstance(value, (list, tuple)) and not value:
            desc.type = ParameterType.PARAMETER_DOUBLE_ARRAY
            node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, desc)
            if node.get_parameter_or(name, None).type_ == Parameter.Type.NOT_SET:
                node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])])
        else:
            node.declare_parameter(name, value, desc)
    except (rclpy.exceptions.InvalidParameterTypeException,
            rclpy.exceptions.InvalidParameterValueException) as exc:
        given = _overrides(node).get(name)
        reason = f'{name}: {exc}'
        if given is not None:
            try:
                params.coerce(name, given.value, value, from_file=True)
            except params.ParamsError as bad:
                reason = str(bad)  # names the parameter, the type and the default
        node.get_logger().error(f'invalid parameters, not starting: {reason}')
        raise params.ParamsError(reason) from exc
    return param_value(node, name)


def declare_node_params(node: Node, schema_node: str) -> dict[str, Any]:
    """Declare the parameters of ``schema_node`` (its name in ``core.schema``, whatever the
    node is renamed to) besides its config sections: each with the schema's default,
    description and range. Returns ``{name: value}``.

    A string outside its ``choices`` raises ``params.ParamsError`` naming the parameter and
    the choices, after an error line in the node's log, as a wrong type or a value out of
    range does (``declare_with_descriptor``).
    """
    out = {}
    for p in schema.node_params(schema_node):
        val = declare_with_descriptor(node, p.name, p.value, schema.description(p), p.range)
        if p.choices is not None and val not in p.choices:
            reason = (f'{p.name}: {val!r} is not one of '
                      f"{', '.join(repr(c) for c in p.choices)}")
            node.get_logger().error(f'invalid parameters, not starting: {reason}')
            raise params.ParamsError(reason)
        out[p.name] = val
    return out


def param_value(node: Node, name: str) -> Any:
    """A declared parameter's value; an unset array reads as ``[]``."""
    try:
        val = node.get_parameter(name).value
    except rclpy.exceptions.ParameterUninitializedException:
        return []
    if val is None:
        return []
    if not isinstance(val, (str, bytes)) and hasattr(val, '__len__') \
            and not isinstance(val, list):
        val = list(val)
    return val


class SectionParams:
    """The node parameters of some ``core.params`` sections, validated as a whole.

    ``flat`` holds the current dotted values; ``configs()`` builds the config dataclasses.
    ``on_change(flat)`` runs after an accepted update (inside the set-parameters callback,
    with the values about to be set).
    """

    def __init__(self, node: Node, sections: Iterable[str],
                 on_change: Optional[Callable[[dict], None]] = None) -> None:
        self.node = node
        self.sections = tuple(sections)
        self.on_change = on_change
        self.flat: dict[str, Any] = {}
        for name, default in params.all_defaults(self.sections).items():
            self.flat[name] = declare_with_descriptor(node, name, default,
                                                      schema.describe(name, default))
        reason = params.validate_flat(self.flat)
        if reason:
            node.get_logger().error(f'invalid parameters, not starting: {reason}')
            raise params.ParamsError(reason)
        node.add_on_set_parameters_callback(self._on_set)

    def configs(self) -> dict[str, Any]:
        built = params.configs_from_flat(self.flat)
        return {s: built[s] for s in self.sections}

    def _on_set(self, changed: list[Parameter]) -> SetParametersResult:
        mine = [p for p in changed if p.name in self.flat]
        if not mine:
            return SetParametersResult(successful=True)
        flat = dict(self.flat)
        for p in mine:
            val = p.value
            flat[p.name] = list(val) if isinstance(val, (tuple,)) or (
                hasattr(val, 'tolist') and not isinstance(val, (str, bytes))) else val
        reason = params.validate_flat(flat)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        self.flat = flat
        if self.on_change is not None:
            self.on_change(flat)
        return SetParametersResult(successful=True)


# ----------------------------------------------------------------------------------------------
# Diagnostics


LOG_THROTTLE_S = 2.0  # one log line per this many seconds for a repeated bad input


class Diagnostics:
    """One DiagnosticStatus for the node on ``diagnostics``, published on a wall timer.

    ``count(key)`` increments a counter (rejected inputs and the like); ``set_state(level,
    message)`` records the current state (``DiagnosticStatus.OK / WARN / ERROR``). The state
    is also published at once whenever it changes. ``decode(convert, msg, what)`` is the one
    way a handler turns a message into data: a ``ValueError`` becomes a throttled error line
    and a ``rejected_<what>`` count, and the handler gets None.
    """

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR

    def __init__(self, node: Node, period_s: float = 1.0, hardware_id: str = '') -> None:
        self.node = node
        self.hardware_id = hardware_id or node.get_name()
        self.counters: dict[str, int] = {}
        self.values: dict[str, str] = {}
        self.level = DiagnosticStatus.OK
        self.message = 'starting'
        self.pub = node.create_publisher(DiagnosticArray, 'diagnostics', 10)
        self.timer = node.create_timer(period_s, self.publish, clock=steady_clock())

    def decode(self, convert: Callable[[Any], Any], msg: Any, what: str) -> Any:
        try:
            return convert(msg)
        except ValueError as exc:
            self.count(f'rejected_{what}')
            self.node.get_logger().error(f'{what} rejected: {exc}',
                                         throttle_duration_sec=LOG_THROTTLE_S)
            return None

    def count(self, key: str, n: int = 1) -> int:
        self.counters[key] = self.counters.get(key, 0) + n
        return self.counters[key]

    def set_value(self, key: str, value: Any) -> None:
        self.values[key] = str(value)

    def set_state(self, level: int, message: str) -> None:
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed:
            self.publish()

    def status(self) -> DiagnosticStatus:
        st = DiagnosticStatus(level=self.level, name=self.node.get_fully_qualified_name(),
                              message=self.message, hardware_id=self.hardware_id)
        st.values = ([KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
                     + [KeyValue(key=k, value=v) for k, v in sorted(self.values.items())])
        return st

    def publish(self) -> None:
        try:
            msg = DiagnosticArray(status=[self.status()])
            msg.header.stamp = self.node.get_clock().now().to_msg()
            self.pub.publish(msg)
        except Exception:  # the context may be shutting down; diagnostics are best effort
            pass
