"""Evaluation against ground truth: final error, path length, switches, velocity jumps."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .frames import Pose2D


@dataclass
class RunResult:
    """A run's time series (``rows``: one dict per control step) and its summary."""

    rows: list
    summary: dict

    def series(self, key: str) -> np.ndarray:
        return np.array([r.get(key, math.nan) for r in self.rows], float)


def switch_times(rows: Sequence[dict]) -> list[float]:
    """The times at which a run's rows change law (``delta`` from 0 to 1 or back; rows with
    no law, such as a stop, neither start nor end one): a run's switches as the nodes log
    them, for the summaries of the rendered loop and of the closed loop through the nodes."""
    out = []
    prev = None
    for r in rows:
        d = r['delta']
        if d in (0, 1):
            if prev is not None and d != prev:
                out.append(float(r['t']))
            prev = d
    return out


def velocity_jumps(rows: Sequence[dict], switch_times: Sequence[float]) -> tuple[float, float]:
    """Largest |dv|, |dw| between the step before and the step of each switch."""
    t = np.array([r['t'] for r in rows])
    # the controller's command where the run logs it apart from the robot's velocity
    v = np.array([r['v_cmd'] if 'v_cmd' in r else r['v'] for r in rows])
    w = np.array([r['w_cmd'] if 'w_cmd' in r else r['w'] for r in rows])
    jv = jw = 0.0
    for ts in switch_times:
        k = int(np.searchsorted(t, ts - 1e-9))
        if 0 < k < len(t):
            jv = max(jv, abs(v[k] - v[k - 1]))
            jw = max(jw, abs(w[k] - w[k - 1]))
    return jv, jw


def summarise(rows: Sequence[dict], start: Pose2D, converged: bool,
              switch_times: Sequence[float], extra: dict | None = None) -> RunResult:
    """The JSON summary of the `synth` schema (final_error from ground truth)."""
    last = rows[-1]
    x, z, phi = last['x'], last['z'], last['phi']
    xs = np.array([r['x'] for r in rows])
    zs = np.array([r['z'] for r in rows])
    path = float(np.sum(np.hypot(np.diff(xs), np.diff(zs)))) if len(rows) > 1 else 0.0
    jv, jw = velocity_jumps(rows, switch_times)
    summary = {
        'start': {'x': start.x, 'z': start.z, 'phi_deg': math.degrees(start.phi)},
        'final': {'x': x, 'z': z, 'phi_deg': math.degrees(phi)},
        'final_error': {'position_m': math.hypot(x, z), 'x_m': abs(x), 'z_m': abs(z),
                        'phi_deg': abs(math.degrees(phi))},
        'converged': bool(converged),
        'switch_times_s': [float(s) for s in switch_times],
        'max_velocity_jump_at_switch': {'v_mps': jv, 'w_radps': jw},
        'peak_velocity': {'v_mps': float(max(abs(r['v']) for r in rows)),
                          'w_radps': float(max(abs(r['w']) for r in rows))},
        'path_length_m': path,
        'duration_s': float(last['t']),
    }
    if extra:
        summary.update(extra)
    return RunResult(list(rows), summary)


def success(summary: dict, pos_m: float = 0.05, phi_deg: float = 1.0) -> bool:
    e = summary['final_error']
    return e['position_m'] <= pos_m and e['phi_deg'] <= phi_deg
