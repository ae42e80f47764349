"""Runs a person can stop, and runs that stop by themselves (issue: long runs).

- SIGINT (once, twice) and SIGTERM to a running ``twoview-servo sim --json F`` subprocess:
  exit 130, no traceback, F written with ``end_reason: interrupted`` and a final zero
  command, and no process of the run alive afterwards;
- the same for ``sweep`` (pool workers, in-process, and a Dask LocalCluster's workers);
- a start facing away from the scene ends within a bounded wall time as ``no_model`` /
  ``target_lost`` with exit 3, and with stderr not a terminal no progress bar is drawn.

The simulator tests start the four node processes (about 15-30 s each on two cores).
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SIGINT_DOMAIN_ID = 200
FACING_AWAY_DOMAIN_ID = 201


def env_for(domain_id=None) -> dict:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    return env


def children(pid: int) -> list[int]:
    """The direct children of ``pid``, started by any of its threads (Linux /proc; Dask's
    worker processes are started from its event loop thread)."""
    out: list[int] = []
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            out += [int(x) for x in (task / 'children').read_text().split()]
        except OSError:
            pass
    return sorted(out)


def alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def wait_for(pred, timeout_s: float, what: str, proc=None) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f'the run ended ({proc.returncode}) before {what}')
        if time.monotonic() > end:
            pytest.fail(f'no {what} within {timeout_s:g} s')
        time.sleep(0.2)


def start_sim(tmp_path: Path, *extra: str, domain_id: int = SIGINT_DOMAIN_ID):
    err = open(tmp_path / 'stderr.txt', 'w')
    proc = subprocess.Popen([sys.executable, '-m', 'twoview_servo_ros.experiments.sim_run',
                             '--json', str(tmp_path / 'run.json'), '--log-dir',
                             str(tmp_path / 'logs'), *extra], env=env_for(domain_id),
                            stdout=subprocess.DEVNULL, stderr=err)
    err.close()
    return proc


@pytest.mark.ros
@pytest.mark.sim
@pytest.mark.parametrize('signals', [(signal.SIGINT,), (signal.SIGTERM,),
                                     (signal.SIGINT, signal.SIGINT)],
                         ids=['sigint', 'sigterm', 'sigint_twice'])
def test_signal_stops_a_sim_run(tmp_path, signals):
    proc = start_sim(tmp_path, '--start', '1', '-3', '0', '--duration', '100')
    stderr = tmp_path / 'stderr.txt'
    try:
        wait_for(lambda: 'servo started' in stderr.read_text(), 180, 'servo start', proc)
        time.sleep(2.0)  # a few servo frames
        kids = children(proc.pid)
        assert len(kids) == 4, kids  # the simulator and the three vision/control nodes
        for s in signals:
            proc.send_signal(s)
            time.sleep(0.05)
        rc = proc.wait(timeout=30)  # a stop that hangs fails here
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = stderr.read_text()
    assert rc == 130, err
    assert 'Traceback' not in err, err
    time.sleep(0.5)
    assert [k for k in kids if alive(k)] == []
    if len(signals) == 2:
        return  # stopped at once: no promise of a summary
    s = json.loads((tmp_path / 'run.json').read_text())
    assert s['end_reason'] == 'interrupted'
    assert s['frames'] >= 1 and s['rows'], s.get('frames')
    assert s['commands'][-1][1:] == [0.0, 0.0]  # the robot was left with a zero command
    assert set(s['exit_codes']) == {'p3dx_sim', 'feature_matcher', 'model_estimator',
                                    'switching_controller'}


@pytest.mark.ros
@pytest.mark.sim
def test_facing_away_ends_by_itself(tmp_path):
    """Heading 180 deg: the scene is behind the camera, no model ever; the run gives up
    after --give-up-s of servo time instead of waiting forever."""
    proc = start_sim(tmp_path, '--start', '0', '-3', '180', '--give-up-s', '3',
                     '--duration', '60', domain_id=FACING_AWAY_DOMAIN_ID)
    try:
        rc = proc.wait(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = (tmp_path / 'stderr.txt').read_text()
    assert rc == 3, err
    assert 'Traceback' not in err
    s = json.loads((tmp_path / 'run.json').read_text())
    assert s['end_reason'] in ('no_model', 'target_lost')
    assert s['give_up_s'] == 3.0
    # ended at the give-up time (10 Hz camera), far short of the 60 s duration
    assert 25 <= s['frames'] <= 40, s['frames']
    assert all(r['delta'] == -1 for r in s['rows'])
    # stderr is a file, not a terminal: log lines, but no progress bar
    assert '\r' not in err and '%|' not in err, err
    assert 'end: no_model' in err or 'end: target_lost' in err


def _interrupted_sweep(tmp_path, engine: str, workers: int, ready) -> tuple:
    """A 40-run ``sweep`` sent SIGINT once ``ready(proc)`` has returned: (stdout, JSON
    written), after the common checks (exit 130, no traceback, no child left alive)."""
    out = tmp_path / 'sweep.json'
    proc = subprocess.Popen([sys.executable, '-m', 'twoview_servo_ros.cli', 'sweep', '--n', '40',
                             '--workers', str(workers), '--engine', engine, '--json', str(out)],
                            env=env_for(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        ready(proc)
        kids = children(proc.pid)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert 'Traceback' not in stderr, stderr
    time.sleep(0.5)
    assert [k for k in kids if alive(k)] == []
    return stdout, json.loads(out.read_text())


@pytest.mark.parametrize('engine, workers', [('local', 2), ('local', 1), ('dask', 2)])
def test_sigint_stops_a_sweep(tmp_path, engine, workers):
    def ready(proc):
        if workers > 1:
            wait_for(lambda: len(children(proc.pid)) >= workers, 60, 'pool workers', proc)
        time.sleep(4.0)  # workers (or the process itself) inside a run

    stdout, d = _interrupted_sweep(tmp_path, engine, workers, ready)
    assert d['end_reason'] == 'interrupted'
    assert d['report']['n_planned'] == 40 and d['report']['n'] == len(d['runs']) < 40
    assert json.loads(stdout)['end_reason'] == 'interrupted'


def test_sigint_while_the_dask_cluster_starts(tmp_path):
    """A Ctrl-C as the first worker process appears lands while ``LocalCluster`` is still
    starting. Interrupted there, the half-built cluster was never ours to close, and
    distributed's exit hook failed on it: rc 130 but a traceback (``assert w.status in ...:
    Status.init``, or ``Nanny failed to start``), in 4 of 7 tries 2.0-3.2 s after the
    start. The start now finishes first, and the cluster closes as after any interrupt."""
    def ready(proc):
        wait_for(lambda: len(children(proc.pid)) >= 1, 60, 'a worker process', proc)

    _, d = _interrupted_sweep(tmp_path, 'dask', 2, ready)
    assert d['end_reason'] == 'interrupted'


def test_synth_sigint_writes_interrupted_json(tmp_path):
    """A command without a partial run of its own still writes end_reason interrupted."""
    out = tmp_path / 'synth.json'
    # A run that keeps its model for 250 s of servo time (10-20 s of wall time here). A
    # start facing away from the scene has no model, and a model-less loop runs its 3000 s
    # in about 2 s: it ended (exit 3) before the SIGINT came.
    proc = subprocess.Popen([sys.executable, '-m', 'twoview_servo_ros.cli', 'synth',
                             '--start', '-8', '-20', '-10', '--noise-px', '1',
                             '--duration', '1e5', '--give-up-s', '3000', '--json', str(out)],
                            env=env_for(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert 'Traceback' not in stderr, stderr
    d = json.loads(out.read_text())
    assert d['end_reason'] == 'interrupted' and d['command'] == 'synth'
