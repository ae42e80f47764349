"""The ROS part of ``twoview-servo bench``: the node processes, this process's publisher and
recorder, the latency, drops and backlog per rate, and the machine's stalls beside them."""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import math
import os
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Sequence

import numpy as np

from ...processes import graph
from ...core.camera import PinholeCamera
from ...core.params import overlay_files
from .common import DEFAULT_DOMAIN_ID, Log, NODE_MODULES, stats


def stall_probe(cpus: set[int], seconds: float = 3.0, floor_ms: float = 10.0,
                clock: Callable[[], float] = time.perf_counter) -> dict[str, Any]:
    """How often this machine stops a bare busy loop: the floor under any latency tail here.

    For ``seconds`` on each core in turn, a loop that only reads the clock records every gap
    over 1 ms: the scheduler (or the hypervisor under a virtual machine) took the core away.
    Per core: ``stalls_per_s`` (gaps over ``floor_ms``), ``longest_ms`` and ``lost_pct`` (the
    share of the time in gaps over 1 ms). A pipeline whose frame needs the CPU for ``T`` ms
    on a machine that stalls ``n`` times a second for up to ``L`` ms sees about ``n T``
    of its frames delayed by up to ``L``.
    """
    own = os.sched_getaffinity(0)
    out: dict[str, Any] = {'seconds_per_core': seconds, 'floor_ms': floor_ms, 'cores': {}}
    try:
        for c in sorted(cpus):
            os.sched_setaffinity(0, {c})
            gaps = []
            last = clock()
            end = last + seconds
            while last < end:
                now = clock()
                if now - last > 1e-3:
                    gaps.append(now - last)
                last = now
            g = np.array(gaps) * 1e3
            out['cores'][str(c)] = {
                'stalls_per_s': float(np.sum(g > floor_ms)) / seconds,
                'longest_ms': float(g.max()) if g.size else 0.0,
                'lost_pct': float(g.sum()) / (10.0 * seconds)}
    finally:
        os.sched_setaffinity(0, own)
    cores = out['cores'].values()
    out['stalls_per_s'] = max((c['stalls_per_s'] for c in cores), default=0.0)
    out['longest_ms'] = max((c['longest_ms'] for c in cores), default=0.0)
    return out


def proc_status_mb(pid: int, field: str) -> float:
    """A size field of /proc/PID/status (``VmRSS``, ``VmHWM``...) in MB; NaN if unreadable."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith(field + ':'):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float('nan')


def peak_rss_mb(pid: int) -> float:
    """VmHWM of a process in MB (NaN when /proc is unreadable)."""
    return proc_status_mb(pid, 'VmHWM')


def rss_mb(pid: int) -> float:
    """VmRSS (the resident set now) of a process in MB (NaN when /proc is unreadable)."""
    return proc_status_mb(pid, 'VmRSS')


def parse_cpus(spec: str, timing_cpu: int, allowed: set[int]) -> set[int]:
    if spec == 'all':
        return set(allowed)
    if spec == 'same':
        return {timing_cpu}
    cpus = {int(c) for c in spec.split(',') if c.strip()}
    if not cpus or not cpus <= allowed:
        raise ValueError(f'--ros-cpus {spec!r}: must be a subset of {sorted(allowed)}')
    return cpus


def ros_env(args: argparse.Namespace) -> tuple[int, dict[str, str]]:
    """The domain id (``--domain-id``, else the environment, else the default) and the
    environment of the node processes (localhost discovery, this checkout first on the path,
    the one-host DDS profile, which this process takes too: it publishes the images)."""
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get('ROS_DOMAIN_ID', DEFAULT_DOMAIN_ID))
    return domain, graph.child_env(domain)


def start_nodes(params_file: str, camera: PinholeCamera, cpus: set[int],
                env: dict[str, str]) -> dict[str, subprocess.Popen]:
    """``feature_matcher``, ``model_estimator`` and ``switching_controller`` (autostart,
    TwistStamped) as processes on ``cpus``, logging warnings only, output discarded."""
    sets = {'matcher_node': {}, 'estimator_node': {},
            'controller_node': {'autostart': 'true', 'use_stamped': 'true',
                                'camera.alpha_x': repr(float(camera.alpha_x))}}
    procs: dict[str, subprocess.Popen] = {}
    own = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)  # the children inherit it
    try:
        for mod, values in sets.items():  # the defaults, then the overlay
            cmd = graph.command(mod, overlay_files(params_file), values, log_level='warn')
            procs[mod] = graph.spawn(cmd, env, stderr=subprocess.DEVNULL)
    finally:
        os.sched_setaffinity(0, own)
    return procs


class RosRig:
    """This process's side of the ROS measurements: publishes the frames (rgb8) and
    camera_info on a private context, records when matches, geometry and cmd_vel come back.

    ``rec``: ``published`` {stamp key (us): (publish ns, index)}, ``cmd`` [(key, arrival ns,
    frames published by then)], ``geom`` [(key, n_matches)], ``geom_at`` / ``matches_at``
    {key: arrival ns}.
    """

    def __init__(self, domain: int, camera: PinholeCamera,
                 frames_rgb: Sequence[np.ndarray]) -> None:
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_msgs.msg import Float64MultiArray, Header

        from ...nodes import conversions as conv
        self.rclpy, self.conv, self.Header = rclpy, conv, Header
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = node = rclpy.create_node('bench_publisher', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(node)
        latest = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.img_pub = node.create_publisher(Image, 'camera/image_raw', latest)
        self.info_pub = node.create_publisher(CameraInfo, 'camera/camera_info', latest)
        self.tgt_pub = node.create_publisher(Image, 'target/image', latched)
        self.rec: dict[str, Any] = {'published': {}, 'cmd': [], 'geom': [], 'n_pub': 0,
                                    'geom_at': {}, 'matches_at': {}}
        rec = self.rec

        def on_cmd(msg: TwistStamped) -> None:
            now = time.time_ns()
            st = msg.header.stamp
            rec['cmd'].append((round((st.sec * 1_000_000_000 + st.nanosec) / 1e3), now,
                               rec['n_pub']))

        def on_geom(msg: Float64MultiArray) -> None:
            now = time.time_ns()
            a = np.asarray(msg.data)
            if a.size > 2:
                key = round(float(a[1]) * 1e6)
                rec['geom'].append((key, int(a[2])))
                rec['geom_at'][key] = now

        def on_matches(msg: PointCloud2) -> None:
            st = msg.header.stamp
            rec['matches_at'][round((st.sec * 1_000_000_000 + st.nanosec) / 1e3)] = \
                time.time_ns()

        node.create_subscription(TwistStamped, 'cmd_vel', on_cmd, 1000)
        node.create_subscription(Float64MultiArray, 'two_view/geometry', on_geom, 1000)
        node.create_subscription(PointCloud2, 'two_view/matches', on_matches, 1000)
        self.msgs = [conv.array_to_image_msg(f, 'rgb8', Header(frame_id='camera_optical_frame'))
                     for f in frames_rgb]
        self.info = conv.camera_to_camera_info(camera, Header(frame_id='camera_optical_frame'))

    def publish(self, k: int) -> int:
        """Publish frame ``k`` (cyclically) stamped now; returns the stamp in ns."""
        ns = (time.time_ns() // 1000) * 1000
        stamp = self.conv.sec_to_stamp(0.0)
        stamp.sec, stamp.nanosec = divmod(ns, 1_000_000_000)
        msg = self.msgs[k % len(self.msgs)]
        msg.header.stamp = stamp
        self.info.header.stamp = stamp
        self.info_pub.publish(self.info)
        self.img_pub.publish(msg)
        self.rec['n_pub'] += 1
        self.rec['published'][ns // 1000] = (ns, self.rec['n_pub'] - 1)
        return ns

    def wait_ready(self, procs: dict[str, subprocess.Popen], target_rgb: np.ndarray,
                   timeout_s: float) -> None:
        """Nodes up, target latched, then frames at 5 Hz until a geometry with matches."""
        end = time.monotonic() + timeout_s
        names = set(NODE_MODULES.values())
        while time.monotonic() < end and not names <= set(self.node.get_node_names()):
            self.ex.spin_once(timeout_sec=0.1)
            if any(p.poll() is not None for p in procs.values()):
                raise RuntimeError('a node process exited during start-up')
        tmsg = self.conv.array_to_image_msg(target_rgb, 'rgb8', self.Header(frame_id='camera'))
        self.tgt_pub.publish(tmsg)
        k = 0
        while time.monotonic() < end and not any(n > 0 for _, n in self.rec['geom']):
            self.publish(k)
            k += 1
            t_next = time.monotonic() + 0.2
            while time.monotonic() < t_next:
                self.ex.spin_once(timeout_sec=0.02)
        if not any(n > 0 for _, n in self.rec['geom']):
            raise RuntimeError('no geometry with matches came back from the nodes')

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


@contextlib.contextmanager
def ros_lock(path: Optional[str], log: Log) -> Iterator[None]:
    """An exclusive flock on ``path`` (none when ``path`` is None) while the block runs."""
    if path is None:
        yield
        return
    with open(path, 'a') as f:
        log(f'waiting for the lock {path}')
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def ros_figures(args: argparse.Namespace, params_file: str, camera: PinholeCamera,
                target_rgb: np.ndarray, frames_rgb: Sequence[np.ndarray], cpus: set[int],
                durations: tuple[float, float], log: Log,
                compute: Optional[Callable[[], dict[str, float]]] = None) -> dict[str, Any]:
    """Images at each rate through the three node processes; latency, drops, backlog, RSS.

    ``compute``, when given, is timed right after each rate, the nodes alive and idle: the
    in-process time of the same pipeline under the machine's load of that moment
    (``compute_ms`` of each rate)."""

    domain, env = ros_env(args)
    stalls = stall_probe(cpus, 1.0 if args.quick else 3.0)
    log(f"machine stalls: {stalls['stalls_per_s']:.1f}/s over {stalls['floor_ms']:g} ms, "
        f"longest {stalls['longest_ms']:.0f} ms")
    procs = start_nodes(params_file, camera, cpus, env)
    out: dict[str, Any] = {'domain_id': domain, 'cpus': sorted(cpus), 'rates': [],
                           'machine_stalls': stalls}
    rig: Optional[RosRig] = None
    try:
        rig = RosRig(domain, camera, frames_rgb)
        rig.wait_ready(procs, target_rgb, 60.0 if not args.quick else 45.0)
        for rate, dur in zip(args.rates, durations * len(args.rates)):
            rr = ros_rate(rig.ex, rig.rec, rig.publish, float(rate), dur)
            if compute is not None:
                rr['compute_ms'] = compute()
            out['rates'].append(rr)
            log(f'ROS {rate:g} Hz: latency median {rr["latency_ms"]["median"]:.1f} ms, '
                f'dropped {rr["dropped_frames"]}/{rr["published"]}')
        out['peak_rss_mb'] = {NODE_MODULES[m]: peak_rss_mb(p.pid) for m, p in procs.items()}
    finally:
        codes = graph.stop(procs)
        if rig is not None:
            rig.close()
    out['exit_codes'] = {NODE_MODULES[m]: c for m, c in codes.items()}
    primary = out['rates'][0]
    for key in ('latency_ms', 'input_hz', 'dropped_frames', 'max_backlog', 'backlog_growing'):
        out[key] = primary[key]
    return out


def ros_rate(ex: Any, rec: dict, publish: Callable[[int], int], rate: float,
             duration: float, tick: Optional[Callable[[float], None]] = None
             ) -> dict[str, Any]:
    """Publish at ``rate`` for ``duration`` s, then drain; the figures of this rate.

    ``tick(seconds since the first frame)``, when given, is called between frames (the load
    benchmark samples the nodes' memory there).
    """
    period = 1.0 / rate
    keys = []
    t0 = time.monotonic()
    k = 0
    while True:
        now = time.monotonic()
        due = t0 + k * period
        if due > t0 + duration:
            break
        if tick is not None:
            tick(now - t0)
        if now >= due:
            keys.append(publish(k) // 1000)
            k += 1
            continue
        ex.spin_once(timeout_sec=min(due - now, 0.005))
    t_pub = time.monotonic() - t0
    drain = time.monotonic() + 1.0
    while time.monotonic() < drain:
        ex.spin_once(timeout_sec=0.02)
    mine = set(keys)
    pub = rec['published']
    lat, arrival, backlog = [], [], []
    hops: dict[str, list[float]] = {'image_to_matches': [], 'matches_to_geometry': [],
                                    'geometry_to_cmd_vel': []}
    for key, now_ns, n_pub in rec['cmd']:
        if key in mine:
            ns, idx = pub[key]
            lat.append((now_ns - ns) * 1e-6)
            arrival.append((now_ns - pub[keys[0]][0]) * 1e-9)
            backlog.append(n_pub - 1 - idx)
            m_ns, g_ns = rec['matches_at'].get(key), rec['geom_at'].get(key)
            if m_ns is not None and g_ns is not None:
                hops['image_to_matches'].append((m_ns - ns) * 1e-6)
                hops['matches_to_geometry'].append((g_ns - m_ns) * 1e-6)
                hops['geometry_to_cmd_vel'].append((now_ns - g_ns) * 1e-6)
    geoms = {key for key, _ in rec['geom'] if key in mine}
    third = max(len(lat) // 3, 1)
    first = float(np.median(lat[:third])) if lat else math.nan
    last = float(np.median(lat[-third:])) if lat else math.nan
    slope = float(np.polyfit(arrival, lat, 1)[0]) if len(lat) >= 3 else math.nan
    return {'rate_hz': rate, 'input_hz': (len(keys) - 1) / t_pub if len(keys) > 1 else 0.0,
            'duration_s': t_pub, 'published': len(keys), 'geometry': len(geoms),
            'commands': len(lat), 'dropped_frames': len(keys) - len(geoms),
            'latency_ms': stats(lat), 'latency_max_ms': float(max(lat)) if lat else math.nan,
            'max_backlog': int(max(backlog)) if backlog else 0,
            'hop_latency_ms': {k: stats(v)['median'] for k, v in hops.items()},
            'hop_latency_p99_ms': {k: stats(v)['p99'] for k, v in hops.items()},
            'latency_first_third_ms': first, 'latency_last_third_ms': last,
            'latency_trend_ms_per_s': slope,
            'backlog_growing': bool(last > first + max(5.0, 0.5 * first)) if lat else False}


def latency_ratio(ros: dict, compute: dict[str, float]) -> dict[str, Any]:
    """The ROS latency beside the in-process compute of the same run, per rate.

    ``compute_ms``: ours end to end in this process, one core (image message to twist, the
    codecs included), timed right after that rate (the rate's own ``compute_ms``, so both
    see the machine's load of the same minute; else ``compute``, the vision figures of 2.);
    ``dds_overhead_ms`` = latency - compute (median from medians, p99 from
    p99s: an estimate, the two tails need not fall on the same frames); the machine's stalls
    (a bare loop, before the nodes started) beside them: a p99 near ``longest_ms`` is the
    machine's, not the pipeline's."""
    st = ros.get('machine_stalls', {})
    out: dict[str, Any] = {'compute_ms': dict(compute), 'rates': [],
                           'machine_stalls': {k: st.get(k) for k in ('stalls_per_s',
                                                                     'longest_ms')}}
    for rr in ros['rates']:
        lat = rr['latency_ms']
        comp = rr.get('compute_ms', compute)
        out['rates'].append({
            'rate_hz': rr['rate_hz'], 'latency_ms': dict(lat), 'compute_ms': dict(comp),
            'dds_overhead_ms': {q: lat[q] - comp[q] for q in ('median', 'p99')},
            'latency_over_compute': {q: lat[q] / comp[q] if comp[q] > 0 else math.nan
                                     for q in ('median', 'p99')},
            'hop_latency_ms': rr.get('hop_latency_ms'),
        })
    return out
