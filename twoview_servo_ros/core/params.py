"""Parameters: one schema and one strict loader for the nodes and the non-ROS tools.

The params YAML under config/ is a ROS 2 params file (``/**: ros__parameters: {...}`` and
node sections ``/<node>: ros__parameters: {...}``). Its sections map onto the core's config
dataclasses by field name: ``controller.*`` -> :class:`ControllerConfig`, ``policy.*`` ->
:class:`PolicyConfig`, ``estimator.*`` -> :class:`EstimatorConfig`, ``matcher.*`` ->
:class:`MatcherConfig`. Which node declares which sections and which node-level
parameters (``camera.*``, ``limits.*``, ...) is ``core.schema``'s (:data:`NODES`,
``schema.node_params``), so a file can be checked here without rclpy.

Strict: an unknown node section, key or section (``controler:``, ``ros_parameters:``,
``controller.k_cc``) or a value of the wrong type (``T1: "forty"``, ``k_c: true``,
``T1: 40`` for a float, which rclpy would refuse too) raises :class:`ParamsError` naming it
and the nearest valid name. Ranges are :data:`ranges.RANGES`.

Overlays: :func:`load_node_params` reads the package defaults file first and then the
given files on top, with ROS 2's precedence (a node's own section beats ``/**`` whatever
the file; a later file beats an earlier one), so a file holds only what it changes.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import re
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import yaml

from . import schema
from .p3dx import VelocityLimits
from .ranges import RANGES
from .schema import NODES, SECTION_NODE
from .sections import SECTIONS, all_defaults, field_defaults  # noqa: F401 (re-exported)

__all__ = ['RANGES', 'NODES', 'ParamsError', 'load_params_file', 'load_node_params',
           'node_configs', 'configs_from_flat', 'validate_flat', 'build']

PARAMS_FILE = 'twoview_servo.yaml'
WILDCARD = '/**'
ROS_PARAMETERS = 'ros__parameters'


class ParamsError(ValueError):
    """A params file or value that does not fit the schema (the message names it)."""


def config_path(name: str) -> Path | None:
    """config/<name> of the source tree, else of the installed share/ directory."""
    src = Path(__file__).resolve().parents[2] / 'config' / name
    if src.is_file():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory
        path = Path(get_package_share_directory('twoview_servo_ros')) / 'config' / name
    except Exception:  # noqa: BLE001 - no ament index outside a ROS install
        return None
    return path if path.is_file() else None


def default_params_path() -> Path | None:
    """config/twoview_servo.yaml of the source tree, else of the installed share/ directory."""
    return config_path(PARAMS_FILE)


# ----------------------------------------------------------------------------------------------
# The nodes: which sections each declares and its own parameters are core.schema's
# (:data:`NODES`, ``schema.node_params``); this module reads files against them.


def flatten(d: dict, prefix: str = '') -> dict[str, Any]:
    """Nested dict -> dotted names, as ROS 2 flattens a params file."""
    out = {}
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    """Dotted names -> the nested dict of a params file (the inverse of :func:`flatten`)."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        *heads, last = name.split('.')
        d = out
        for h in heads:
            d = d.setdefault(h, {})
        d[last] = value
    return out


def node_defaults(node: str) -> dict[str, Any]:
    """Every parameter ``node`` declares (its sections, its own, rclpy's), with defaults."""
    out = all_defaults(NODES[node])
    out.update({p.name: p.value for p in schema.node_params(node)})
    out.update({p.name: p.value for p in schema.ROS_AUTOMATIC})
    return out


def node_ranges(node: str) -> dict[str, tuple]:
    """The closed range of every parameter of ``node`` that has one."""
    sections = NODES[node]
    out = {k: r for k, r in RANGES.items() if k.split('.', 1)[0] in sections}
    out.update({p.name: p.range for p in schema.node_params(node) if p.range is not None})
    return out


def range_of(name: str) -> Optional[tuple]:
    """The closed range of parameter ``name`` (a pipeline field's or a node's own), if any."""
    if name in RANGES:
        return RANGES[name]
    for node in NODES:
        r = node_ranges(node).get(name)
        if r is not None:
            return r
    return None


def known_names() -> dict[str, Any]:
    """Every name a ``/**`` section may hold (a parameter of some node), with a default."""
    out: dict[str, Any] = {}
    for node in NODES:
        for k, v in node_defaults(node).items():
            out.setdefault(k, v)
    return out


# ----------------------------------------------------------------------------------------------
# Types: what rclpy would accept for a statically typed parameter declared with this default.

_EXP_FLOAT = re.compile(r'^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$')


def ros_type(default: Any) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'integer'
    if isinstance(default, float):
        return 'double'
    if isinstance(default, str):
        return 'string'
    if isinstance(default, (list, tuple)):
        return 'string_array' if default and isinstance(default[0], str) else 'double_array'
    raise TypeError(f'no ROS parameter type for {default!r}')


def _type_of(value: Any) -> str:
    """The ROS type rcl would give ``value`` read from a file ('list' for a mixed list)."""
    if isinstance(value, (list, tuple)):
        if not value:
            return 'empty list'
        for t in ('bool', 'integer', 'double', 'string'):
            if all(_type_of(v) == t for v in value):
                return f'{t}_array'
        return 'mixed list'
    try:
        return ros_type(value)
    except TypeError:
        return type(value).__name__


def coerce(name: str, value: Any, default: Any, from_file: bool) -> Any:
    """``value`` as the type of ``default``, or :class:`ParamsError` naming ``name``.

    ``from_file``: the rules of a params file read by rclpy, where ``40`` is an integer that
    a float parameter refuses (write ``40.0``). In Python (``from_file=False``) an int is
    taken for a float. A bool is never a number, a number never a string.
    """
    want = ros_type(default)
    if want == 'double' and isinstance(value, str) and _EXP_FLOAT.match(value.strip()):
        value = float(value)  # YAML 1.1 reads 1e-3 as a string, rcl as a double
    got = _type_of(value)
    if want == got:
        return list(value) if want.endswith('_array') else value
    if want.endswith('_array') and got == 'empty list':
        return []  # rcl reads [] as "not set"; the node keeps it an empty array
    if want == 'double' and got == 'integer':
        if not from_file:
            return float(value)
        raise ParamsError(f'{name}: {value!r} is an integer, the parameter is a float '
                          f'(write {float(value)!r}: rclpy refuses an integer here)')
    if want == 'double_array' and got == 'integer_array' and not from_file:
        return [float(v) for v in value]
    raise ParamsError(f'{name}: {value!r} is of type {got}, the parameter is of type {want} '
                      f'(default {default!r})')


def nearest(name: str, candidates: Iterable[str]) -> str:
    """' (did you mean ...?)' with the closest of ``candidates`` (difflib), or ''."""
    close = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.5)
    return f" (did you mean '{close[0]}'?)" if close else ''


def _unknown(name: str, known: Iterable[str], where: str) -> str:
    known = list(known)
    head = name.split('.', 1)[0]
    heads = sorted({k.split('.', 1)[0] for k in known if '.' in k})
    if '.' in name and head not in heads:
        return f"unknown section '{head}' in {where}{nearest(head, heads)}"
    return f"unknown parameter '{name}' in {where}{nearest(name, known)}"


# ----------------------------------------------------------------------------------------------
# Reading files


def read_params_document(path: str | Path | dict) -> dict[str, dict[str, Any]]:
    """A params file, checked: ``{'/**' or node name: {dotted name: value}}``.

    Raises :class:`ParamsError` for an unreadable file, an unknown node section, a key other
    than ``ros__parameters``, an unknown parameter or a wrong type (all of them, joined).
    ``path`` may also be a document already read (a dict, as ``yaml.safe_load`` gives it,
    e.g. a rig's overlay): it is checked the same way.
    """
    if isinstance(path, dict):
        doc, path = path, '<overlay>'
    else:
        try:
            with open(path) as f:
                doc = yaml.safe_load(f) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ParamsError(f'cannot read params file {path}: {exc}') from exc
    if not isinstance(doc, dict):
        raise ParamsError(f'params file {path}: the top level must be a mapping')
    valid_sections = [WILDCARD] + ['/' + n for n in NODES]
    errs: list[str] = []
    out: dict[str, dict[str, Any]] = {}
    for key, body in doc.items():
        skey = str(key)
        node = None if skey == WILDCARD else skey.lstrip('/')
        if node is not None and node not in NODES:
            errs.append(f"unknown node section '{skey}' in {path}"
                        f"{nearest('/' + node, valid_sections)}; valid: "
                        f"{', '.join(valid_sections)}")
            continue
        where = f'{skey} of {path}'
        if not isinstance(body, dict):
            errs.append(f'{where}: must be a mapping with {ROS_PARAMETERS!r}')
            continue
        for k in body:
            if k != ROS_PARAMETERS:
                errs.append(f"unknown key '{k}' in {where}{nearest(str(k), [ROS_PARAMETERS])}")
        rp = body.get(ROS_PARAMETERS, {})
        if not isinstance(rp, dict):
            errs.append(f'{where}: {ROS_PARAMETERS} must be a mapping')
            continue
        known = known_names() if node is None else node_defaults(node)
        flat = {}
        for name, value in flatten(rp).items():
            if name not in known:
                errs.append(_unknown(name, known, where))
                continue
            try:
                flat[name] = coerce(name, value, known[name], from_file=True)
            except ParamsError as exc:
                errs.append(f'{exc} (in {where})')
        out[WILDCARD if node is None else node] = flat
    if errs:
        raise ParamsError('; '.join(errs))
    return out


def load_params_file(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Flat parameters from one params file: ``/**``, then ``node_name``'s section on top.

    The whole file is checked (see :func:`read_params_document`), not only these sections.
    """
    doc = read_params_document(path)
    flat = dict(doc.get(WILDCARD, {}))
    if node_name:
        flat.update(doc.get(node_name.lstrip('/'), {}))
    return flat


def overlay_files(path: str | Path | None) -> list[Path]:
    """The files a run reads, in order: the package defaults, then ``path`` on top."""
    files = []
    default = default_params_path()
    if default is not None:
        files.append(Path(default))
    if path:
        p = Path(path)
        if not files or p.resolve() != files[0].resolve():
            files.append(p)
    return files


def load_node_params(node: str, paths: Sequence[str | Path | dict]) -> dict[str, Any]:
    """What ``node`` gets from ``--params-file`` of each path in turn (ROS 2's precedence).

    rcl keeps the ``/**`` values and the node's own values apart and lets the node's own win;
    within each kind a later file overrides an earlier one.
    """
    if node not in NODES:
        raise ParamsError(f"unknown node '{node}'{nearest(node, NODES)}")
    wild: dict[str, Any] = {}
    own: dict[str, Any] = {}
    for p in paths:
        doc = read_params_document(p)
        wild.update(doc.get(WILDCARD, {}))
        own.update(doc.get(node, {}))
    mine = node_defaults(node)
    return {k: v for k, v in {**wild, **own}.items() if k in mine}


def node_configs(path: str | Path | None = None, under: Optional[dict] = None
                 ) -> tuple[dict[str, Any], VelocityLimits]:
    """The section configs as each owning node would build them, and the velocity limits.

    ``path`` is an overlay on the package defaults (None: the defaults alone); ``under``, a
    params document (``{'/**': {'ros__parameters': ...}}``, a rig's), lies between the two:
    it changes the defaults, and the file still overrides it.
    """
    files: list = overlay_files(path)
    if under:
        files.insert(1 if default_params_path() is not None else 0, under)
    configs = {}
    ctrl: dict[str, Any] = {}
    for section in SECTIONS:
        node = SECTION_NODE[section]
        flat = load_node_params(node, files)
        configs[section] = build(section, flat)
        if node == 'switching_controller':
            ctrl = flat
    own = node_defaults(schema.CONTROLLER)
    limits = VelocityLimits(**{n: float(ctrl.get(f'limits.{n}', own[f'limits.{n}']))
                               for n in ('v_max', 'w_max', 'a_max', 'alpha_max')})
    return configs, limits


# ----------------------------------------------------------------------------------------------
# Building configs


def build(section: str, flat: dict[str, Any]):
    """The section's config dataclass from flat parameters (unknown keys, wrong types and
    out-of-range values are rejected, naming the parameter)."""
    cls = SECTIONS[section]
    names = {f.name: f for f in dataclasses.fields(cls)}
    defaults = field_defaults(section)
    kwargs = {}
    for key, val in flat.items():
        if not key.startswith(section + '.'):
            continue
        name = key[len(section) + 1:]
        if name not in names:
            raise ParamsError(f"unknown parameter '{key}'{nearest(key, defaults)}")
        val = coerce(key, val, defaults[key], from_file=False)
        lo_hi = RANGES.get(key)
        if lo_hi is not None and not (math.isfinite(val) and lo_hi[0] <= val <= lo_hi[1]):
            raise ParamsError(f'{key} = {val!r} outside [{lo_hi[0]:g}, {lo_hi[1]:g}]')
        if isinstance(names[name].default, tuple) or name == 'schedule_s':
            val = tuple(float(v) for v in (val or ()))
        kwargs[name] = val
    return cls(**kwargs)


def configs_from_flat(flat: dict[str, Any]) -> dict[str, Any]:
    """All section configs; raises ValueError naming the first bad parameter."""
    return {s: build(s, flat) for s in SECTIONS}


def validate_flat(flat: dict[str, Any]) -> str:
    """'' if the parameters build valid configs, else the reason (for SetParametersResult)."""
    try:
        configs_from_flat(flat)
    except (ValueError, TypeError) as exc:
        return str(exc)
    return ''
