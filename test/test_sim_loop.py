"""The whole loop through the ROS 2 nodes, each its own process, in the PyBullet world.

SLOW: each closed-loop test simulates up to 120 s (180 s with the fault) in lockstep, about
5-8 minutes of wall time on two cores (SIFT takes about 0.25 s a frame); the determinism test
runs two short loops (about 10 s each).
Deselect with ``-k 'not closed_loop'`` for a quick run.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from twoview_servo_ros.core.p3dx import VelocityLimits

pytestmark = [getattr(__import__('pytest').mark, m) for m in ('ros', 'sim', 'slow')]

ROOT = Path(__file__).resolve().parents[1]


def run_sim(tmp_path: Path, name: str, domain_id: int, *extra: str, timeout_s: float = 900
            ) -> dict:
    out = tmp_path / f'{name}.json'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    proc = subprocess.run([sys.executable, '-m', 'twoview_servo_ros.experiments.sim_run',
                           '--json', str(out), '--quiet', '--log-dir', str(tmp_path / name),
                           *extra], env=env, capture_output=True, text=True,
                          timeout=timeout_s)
    assert proc.returncode in (0, 3), f'sim run failed ({proc.returncode}): {proc.stderr}'
    return json.loads(out.read_text())


def assert_converged(summary: dict, position_m: float = 0.05, phi_deg: float = 1.0) -> None:
    """The run ended at the target: its own verdict, and ground truth within the bounds."""
    e = summary['final_error']
    assert summary['converged'], e
    assert e['position_m'] <= position_m and e['phi_deg'] <= phi_deg, e


def test_lockstep_runs_are_deterministic(tmp_path):
    a = run_sim(tmp_path, 'a', 104, '--duration', '3', '--seed', '0')
    b = run_sim(tmp_path, 'b', 104, '--duration', '3', '--seed', '0')
    ta, tb = np.array(a['trajectory']), np.array(b['trajectory'])
    n = min(len(ta), len(tb))
    assert n >= 25
    assert np.abs(ta[:n, 0] - tb[:n, 0]).max() < 1e-9  # same servo times
    assert np.abs(ta[:n, 1:3] - tb[:n, 1:3]).max() <= 1e-6  # x, z in metres
    assert np.abs(ta[:n, 3] - tb[:n, 3]).max() <= 1e-6
    # it moved: the comparison is not between two robots standing still
    assert np.hypot(*(ta[n - 1, 1:3] - ta[0, 1:3])) > 1e-3


def test_a_typical_rig_through_the_nodes_is_deterministic_and_late(tmp_path):
    """The typical rig through the node processes in lockstep: the camera pitched and
    distorted on the simulator, each frame published 100 ms after its exposure, the base
    lagging. Two runs give the same trajectory, every frame's stamp is its exposure (the
    odom paired with it is the pose then), and the robot moves."""
    a = run_sim(tmp_path, 'ta', 109, '--duration', '2', '--rig', 'typical')
    b = run_sim(tmp_path, 'tb', 109, '--duration', '2', '--rig', 'typical')
    assert a['rig'] == 'typical' and a['image_profile'] == 'realistic'
    ta, tb = np.array(a['trajectory']), np.array(b['trajectory'])
    n = min(len(ta), len(tb))
    assert n >= 25  # 15 Hz
    assert np.abs(ta[:n, :4] - tb[:n, :4]).max() <= 1e-6
    assert np.hypot(*(ta[n - 1, 1:3] - ta[0, 1:3])) > 1e-3
    periods = np.diff(ta[:n, 0])
    assert np.allclose(periods, 1.0 / 15.0, atol=1e-6)


def test_closed_loop_from_an_untuned_start(tmp_path):
    """The rendered loop through the four node processes with the package defaults, from
    (-1.5, -4, -8 deg) in the mixed scene: not the demo's start, and the one the old per-start
    tuning file sent 11 cm off (and the defaults of then 69 cm). It ends within 5 cm and 1 deg
    of the target by ground truth, by its own image-based verdict, and on the way every frame
    is answered, the commands respect the P3-DX limits and are continuous at the switches.
    The verdict comes at 120.3 s, 1.3 cm off, the robot backing the last centimetres in at
    under 1 mm/s: the run is given 150 s, not the sweeps' 120, so that the test is about
    where it ends and not about a few tenths of a second."""
    s = run_sim(tmp_path, 'loop', 104, '--start', '-1.5', '-4', '-8', '--scene', 'mixed',
                '--duration', '150')
    assert s['latency_ms']['median'] > 0 and s['loop_rate_hz'] > 0
    rows = s['rows']
    n_expected = int(s['duration_s'] * 10) - 5  # 10 Hz camera, lockstep: no frame lost
    assert len(rows) >= n_expected, (len(rows), s['duration_s'])
    v = np.array([r['v'] for r in rows])
    w = np.array([r['w'] for r in rows])
    dt = np.diff([r['t'] for r in rows])  # servo time: the frames' stamps from the start
    limits = VelocityLimits()
    assert np.abs(v).max() <= limits.v_max + 1e-9 and np.abs(w).max() <= limits.w_max + 1e-9
    # the acceleration limits over the frames' own stamp intervals (a frame lost or a dt
    # taken from another clock shows here), and the limit binds on the way: without the
    # saturation the commands would break it, so this check can fail
    dv, dw = np.abs(np.diff(v)), np.abs(np.diff(w))
    assert np.all(dv <= limits.a_max * dt + 1e-9), (dv - limits.a_max * dt).max()
    assert np.all(dw <= limits.alpha_max * dt + 1e-9), (dw - limits.alpha_max * dt).max()
    assert np.any(dv >= 0.99 * limits.a_max * dt), 'the acceleration limit never bound'
    assert s['max_velocity_jump_at_switch']['v_mps'] <= 0.03 + 1e-9
    assert_converged(s)


def test_recorded_sim_run_replays_deterministically(tmp_path):
    """A simulator run recorded with bag_record (`sim --record`) and replayed with
    `twoview-servo replay` under the same config: the same commands within 1e-6. A determinism
    test (the nodes and the replay run the same core code): it catches lost or reordered
    frames and hidden state, not a bug the two share."""
    bag = tmp_path / 'run'
    s = run_sim(tmp_path, 'rec', 105, '--duration', '6', '--seed', '0', '--record', str(bag))
    assert (bag / 'metadata.yaml').is_file()
    out = tmp_path / 'replayed'
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    proc = subprocess.run([sys.executable, '-m', 'twoview_servo_ros.cli', 'replay', str(bag),
                           '--target-stamp', repr(s['target_stamp_s']), '--out', str(out),
                           '--tolerance', '1e-6'], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    agree = json.loads((out / 'agreement.json').read_text())
    assert agree['frames_compared'] >= 40
    assert agree['max_abs_dv'] <= 1e-6 and agree['max_abs_dw'] <= 1e-6
    assert max(abs(r['v']) for r in s['rows']) > 0.0  # the robot was commanded to move


FAULT_DOMAIN_ID = 163
WATCHDOG_S = 0.5   # switching_controller watchdog_timeout_s in config/twoview_servo.yaml
FRAME_S = 0.1      # p3dx_sim camera period (10 Hz)


def test_matcher_killed_and_restarted_mid_run(tmp_path):
    """feature_matcher SIGKILLed 8 s into the servo, started again 3 s later (the target
    re-published): zero commands from the watchdog during the outage, the other nodes live
    on, the robot drives again afterwards and gets back to within 10 cm / 2 deg of the
    target."""
    s = run_sim(tmp_path, 'fault', FAULT_DOMAIN_ID, '--start', '1', '-3', '0', '--scene',
                'mixed', '--duration', '180', '--fault-kill-matcher', '8', '3',
                '--lockstep-timeout', '0.5')
    f = s['fault']
    assert f['applied'] == 'restarted', f
    assert f['matcher_exit_code'] == -9  # SIGKILL, not a clean exit
    k, r = f['killed_sim_s'], f['restarted_sim_s']
    assert abs(f['killed_servo_s'] - 8.0) <= 0.3 and abs(r - k - 3.0) <= 0.3, f
    # no process crashed: the others lived through it, the new matcher too, all exit 0
    assert all(s['nodes_alive_at_end'].values()), s['nodes_alive_at_end']
    assert all(c == 0 for c in s['exit_codes'].values()), s['exit_codes']
    # the watchdog: zero from at most watchdog + one frame after the kill until the restart
    cmds = np.array(s['commands'])
    t = cmds[:, 0]
    stop_by = k + WATCHDOG_S + FRAME_S + 1e-6
    outage = cmds[(t >= stop_by - 1e-3) & (t <= r + 1e-6)]
    first_zero = cmds[(t > k - 1e-6) & (cmds[:, 1] == 0.0) & (cmds[:, 2] == 0.0)]
    assert first_zero.size and first_zero[0, 0] <= stop_by, first_zero[:1]
    assert len(outage) >= 3, outage
    assert np.all(outage[:, 1] == 0.0) and np.all(outage[:, 2] == 0.0), outage
    assert np.all(cmds[(t >= first_zero[0, 0]) & (t <= r + 1e-6), 1:] == 0.0)
    # driving again after the restart: valid models, non-zero commands, the robot moves
    assert f['first_valid_after_restart_sim_s'] is not None
    assert f['first_valid_after_restart_sim_s'] - r <= 5.0
    after = cmds[t > r]
    assert np.any(after[:, 1] != 0.0) and np.any(after[:, 2] != 0.0)
    rows = [row for row in s['rows'] if row['stamp'] > r]
    assert len(rows) >= 50
    assert np.mean([row['delta'] >= 0 for row in rows]) >= 0.9
    moved = np.hypot(rows[-1]['x'] - rows[0]['x'], rows[-1]['z'] - rows[0]['z'])
    assert moved > 0.05, f'moved {moved:.3f} m after the restart'
    # and it still gets there: back to the goal region by ground truth, the run not lost.
    # (Accuracy and the verdict are test_closed_loop_from_an_untuned_start's. After the outage
    # the end phase can be left a few cm beside the goal, which the posture law does not
    # close; the verdict then rightly stays silent: one fresh-clone run ended 4.6 cm off
    # laterally, timed out.)
    closest = min(np.hypot(row['x'], row['z']) for row in rows)
    assert closest < f['distance_at_kill_m'], (closest, f['distance_at_kill_m'])
    assert s['end_reason'] in ('converged', 'timed_out'), s['end_reason']
    e = s['final_error']
    assert e['position_m'] <= 0.10 and e['phi_deg'] <= 2.0, e
