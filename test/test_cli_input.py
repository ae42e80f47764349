"""Bad command-line input fails at once with exit code 2 and a message naming the option; the
exit codes are the same, and documented, for every subcommand. No ROS, no simulator."""
import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from twoview_servo_ros import cli
from twoview_servo_ros.cli import settings
from twoview_servo_ros.cli import types as cli_types
from twoview_servo_ros.core import synthetic
from twoview_servo_ros.core.outcome import EXIT_CODES_HELP

ROOT = Path(__file__).resolve().parents[1]

# (argv, the option the message must name, a word of the reason)
BAD = [
    (['synth', '--duration', '-5'], '--duration', 'range'),
    (['synth', '--duration', '0'], '--duration', 'range'),
    (['synth', '--start', 'nan', '-3', '0'], '--start', 'finite'),
    (['synth', '--start', '1', 'inf', '0'], '--start', 'finite'),
    (['synth', '--noise-px', '-3'], '--noise-px', 'range'),
    (['synth', '--focal-scale', '0'], '--focal-scale', 'range'),
    (['synth', '--rho', '0'], '--rho', 'range'),
    (['synth', '--seed', '-1'], '--seed', 'range'),
    (['synth', '--seed', '1.5'], '--seed', 'integer'),
    (['synth', '--params', 'no/such/file.yaml'], '--params', 'does not exist'),
    (['paper', '--seed', 'x'], '--seed', 'integer'),
    (['sweep', '--n', '0'], '--n', 'range'),
    (['sweep', '--workers', '0'], '--workers', 'range'),
    (['sweep', '--noise-px', 'nan'], '--noise-px', 'finite'),
    (['sim', '--scene', 'nowhere'], '--scene', 'invalid choice'),
    (['sim', '--duration', 'nan'], '--duration', 'finite'),
    (['sim', '--lockstep-timeout', '0'], '--lockstep-timeout', 'range'),
    (['sim', '--setup-timeout', '-1'], '--setup-timeout', 'range'),
    (['sim', '--fault-kill-matcher', '8', '-3'], '--fault-kill-matcher', 'range'),
    (['bench', '--frames', '1'], '--frames', 'range'),
    (['bench', '--repeats', '0'], '--repeats', 'range'),
    (['bench', '--scene', 'nowhere'], '--scene', 'invalid choice'),
    (['bench', '--rates', '30', '-1'], '--rates', 'range'),
    (['bench', '--ros-duration', '0'], '--ros-duration', 'range'),
    (['bench', '--ros-cpus', 'a,b'], '--ros-cpus', 'core numbers'),
    (['bench', '--domain-id', '300'], '--domain-id', 'range'),
    (['bench', '--cpu', '-1'], '--cpu', 'range'),
    (['bench', '--load-size', '10x10'], '--load-size', '[16, 8192]'),
    (['bench', '--load-size', 'big'], '--load-size', 'WxH'),
    (['bench', '--load-rate', '0'], '--load-rate', 'range'),
    (['bench', '--load-warmup', '-1'], '--load-warmup', 'range'),
    (['replay', 'no/such/bag'], 'bag', 'does not exist'),
    (['replay', '.', '--target-stamp', '-1'], '--target-stamp', 'range'),
    (['replay', '.', '--tolerance', 'nan'], '--tolerance', 'finite'),
    (['plot', 'no/such/bag'], 'bag', 'does not exist'),
    (['bench', '--loop', 'synthetc'], '--loop', 'invalid choice'),
    # --set: a parameter of the schema, checked as in a params file, on every subcommand
    (['synth', '--set', 'controller.k_cc=1'], '--set', "did you mean 'controller.k_c'"),
    (['sweep', '--set', 'controler.k_c=1'], '--set', "unknown section 'controler'"),
    (['sim', '--set', 'controller.T1=forty'], '--set', 'of type double'),
    (['bench', '--set', 'limits.v_max=1000'], '--set', 'outside'),
    (['paper', '--set', 'controller.k_c'], '--set', 'KEY=VALUE'),
    (['replay', '.', '--set', 'policy.nam=inliers'], '--set', "did you mean 'policy.name'"),
]


@pytest.mark.parametrize('argv,option,why', BAD, ids=[' '.join(b[0]) for b in BAD])
def test_bad_input_exits_2_naming_the_option(argv, option, why, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert f'argument {option}' in err and why in err, err
    assert 'Traceback' not in err


@pytest.mark.parametrize('text,value', [('3', 3.0), ('-2.5', -2.5), ('1e-3', 1e-3)])
def test_finite_numbers_pass(text, value):
    assert cli_types.finite_float(text) == value


@pytest.mark.parametrize('parse,text', [
    (cli_types.positive_float, '0'), (cli_types.positive_float, '-0.0'),
    (cli_types.non_negative_float, '-1e-9'), (cli_types.positive_int, '0'),
    (cli_types.number(0.0, 1.0, hi_open=True), '1'), (cli_types.finite_float, 'nan'),
    (cli_types.finite_float, '-inf'), (cli_types.positive_int, '2.0')])
def test_bounds_are_exact(parse, text):
    with pytest.raises(argparse.ArgumentTypeError):
        parse(text)
    assert cli_types.number(0.0, 1.0, hi_open=True)('0') == 0.0
    assert cli_types.positive_float('1e-12') == 1e-12


def subcommands() -> dict[str, argparse.ArgumentParser]:
    ap = cli.build_parser()
    action = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_documents_the_exit_codes():
    subs = subcommands()
    assert {'synth', 'paper', 'sweep', 'sim', 'bench', 'replay', 'plot'} <= set(subs)
    for name, p in subs.items():
        text = ' '.join(p.format_help().split())
        assert EXIT_CODES_HELP in text, name
    assert EXIT_CODES_HELP in ' '.join(cli.build_parser().format_help().split())


def test_every_numeric_option_has_a_checking_type():
    """No option of any subcommand parses with a bare float or int (which take nan, inf
    and negatives); every enumeration is a choices list."""
    for name, p in subcommands().items():
        for a in p._actions:
            assert a.type not in (float, int), (name, a.dest)
            if a.dest in ('scene', 'controller', 'policy', 'loop'):
                assert a.choices or hasattr(a.type, 'names'), (name, a.dest)


def test_the_scene_names_are_those_of_the_rendered_worlds():
    """The command lines offer the simulator's worlds and profiles (named in cli_types so
    that parsing does not load pybullet); every synthetic world has a rendered twin."""
    from twoview_servo_ros.sim import image_profiles, scenes
    assert cli_types.RENDERED_SCENES == scenes.SCENES
    assert set(synthetic.SCENES) < set(scenes.SCENES)
    assert set(cli_types.IMAGE_PROFILES) == set(image_profiles.PROFILES)
    from twoview_servo_ros.experiments.bench.fronts import FRONT_NAMES
    assert cli_types.FRONTS == FRONT_NAMES


def test_synth_exits_3_when_it_does_not_converge(capsys):
    assert cli.main(['synth', '--start', '1', '-3', '0', '--duration', '2']) == 3
    assert 'converged=False' in capsys.readouterr().out


def make_demo(tmp_path: Path, code: int) -> subprocess.CompletedProcess:
    """`make demo` with a stand-in twoview-servo that exits ``code`` (and an up-to-date venv
    stamp, so make does not build one)."""
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    exe = venv / 'bin' / 'twoview-servo'
    exe.write_text(f'#!/bin/sh\nexit {code}\n')
    exe.chmod(0o755)
    (venv / '.installed').touch()
    return subprocess.run(['make', '-s', '-C', str(ROOT), 'demo', f'VENV={venv}',
                           f'OUT={tmp_path / "out"}'], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, MAKEFLAGS=''))


@pytest.mark.parametrize('code', [0, 1, 3])
def test_make_demo_fails_when_the_run_does_not_converge(tmp_path, code):
    proc = make_demo(tmp_path, code)
    assert (proc.returncode == 0) == (code == 0), proc.stderr
    if code == 3:
        assert 'not converged' in proc.stderr


@pytest.mark.parametrize('preset,expected', [(None, '1'), ('3', '3')])
def test_cli_defaults_blas_to_one_thread_before_numpy(preset, expected):
    """The CLI's in-process runs (synth, paper, sweep --workers 1) are small-matrix work: a
    BLAS thread pool made one synthetic run cost 8x the CPU of a pool worker's. Importing the
    CLI defaults the thread counts to 1 before numpy loads; a value the user set wins."""
    from twoview_servo_ros import BLAS_THREAD_VARS
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    if preset is not None:
        env['OPENBLAS_NUM_THREADS'] = preset
    code = ('import os, sys; import twoview_servo_ros.cli; '
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [expected, 'True'], out.stdout


# ----------------------------------------------------------------------------------------------
# One command line: help on every flag, one spelling for one choice, --set everywhere


def options(parser: argparse.ArgumentParser, path=('twoview-servo',)):
    """(command path, action) of every option and positional of the whole tree."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from options(sub, path + (name,))
        elif not isinstance(a, argparse._HelpAction):
            yield path, a


def test_every_flag_of_every_subcommand_has_help():
    missing = [f"{' '.join(path)} {a.option_strings or a.dest}"
               for path, a in options(cli.build_parser())
               if not a.help or a.help == argparse.SUPPRESS or not a.help.strip()]
    assert missing == []


def choice_names(a: argparse.Action) -> tuple:
    return tuple(a.choices or ()) or tuple(getattr(a.type, 'names', ()))


def test_one_spelling_for_one_choice():
    """The worlds are 'synthetic' and 'sim' wherever a choice names them (sweep --world,
    bench --loop), and a choice word means one thing across the subcommands."""
    acts = {(path[-1], a.dest): a for path, a in options(cli.build_parser())}
    assert set(choice_names(acts['sweep', 'world'])) == {'synthetic', 'sim'}
    assert {'synthetic', 'sim'} <= set(choice_names(acts['bench', 'loop']))
    words = [w for a in acts.values() for w in choice_names(a)]
    assert 'synth' not in words  # the old spelling is an alias only
    # an option of the same name offers the same words in every subcommand that has it
    by_dest: dict = {}
    for (sub, dest), a in acts.items():
        if choice_names(a) and dest not in ('scene',):  # synth's points are not rendered
            by_dest.setdefault(dest, set()).add(tuple(sorted(choice_names(a))))
    assert {d: v for d, v in by_dest.items() if len(v) > 1} == {}


def test_the_old_spelling_works_and_says_it_is_old(capsys):
    ap = cli.build_parser()
    new = ap.parse_args(['bench', '--loop', 'synthetic'])
    assert capsys.readouterr().err == ''
    old = ap.parse_args(['bench', '--loop', 'synth'])
    assert old.loop == new.loop  # the same closed loop
    err = capsys.readouterr().err
    assert '--loop synth is the old spelling of --loop synthetic' in err


def test_set_is_on_every_subcommand_with_a_params_file():
    subs = subcommands()
    with_params = {n for n, p in subs.items() if '--params' in p._option_string_actions}
    assert {'synth', 'sim', 'sweep', 'bench'} <= with_params
    assert all('--set' in subs[n]._option_string_actions for n in with_params)


def test_set_values_take_the_parameter_type():
    parse = settings.parse_setting
    assert parse('controller.k_c=2') == ('controller.k_c', 2.0)  # an int for a float
    assert parse('policy.name=inliers') == ('policy.name', 'inliers')
    assert parse('autostart=true') == ('autostart', True)
    assert parse('camera.d=[0.1, 0]') == ('camera.d', [0.1, 0.0])
    assert parse('target_image_path=1') == ('target_image_path', '1')  # a string as written
    for bad in ('autostart=maybe', 'seed=1.5', 'controller.k_c=[1]'):
        with pytest.raises(argparse.ArgumentTypeError, match=bad.split('=')[0]):
            parse(bad)


OVERLAID = """
/**:
  ros__parameters:
    controller: {k_c: 0.2, rho: 3.0}
/switching_controller:
  ros__parameters:
    controller: {k_c: 0.3}
    limits: {v_max: 0.4}
"""


def test_set_beats_the_params_file_wildcard_and_node_sections(tmp_path):
    """In the file the command reads, a --set value is in the node section of every node
    that declares it: over the file's /** and its node sections, as ROS 2 reads them; the
    rest of the file stays; the file goes when the command ends."""
    from twoview_servo_ros.core import params
    given = tmp_path / 'mine.yaml'
    given.write_text(OVERLAID)
    args = argparse.Namespace(params=str(given), param_sets=[
        ('controller.k_c', 0.7), ('limits.v_max', 0.25), ('mount.forward_m', 0.1),
        ('controller.k_c', 0.9)])  # the later one wins
    remove = settings.overlay(args)
    try:
        assert args.params != str(given)
        configs, limits = params.node_configs(args.params)
        assert configs['controller'].k_c == 0.9 and configs['controller'].rho == 3.0
        assert limits.v_max == 0.25
        assert configs['mount'].forward_m == 0.1
        for node in ('switching_controller', 'model_estimator', 'p3dx_sim'):  # mount.*
            got = params.load_node_params(node, params.overlay_files(args.params))
            assert got['mount.forward_m'] == 0.1, node
    finally:
        remove()
    assert not Path(args.params).exists()
    nothing = argparse.Namespace(params=None, param_sets=[])
    settings.overlay(nothing)()
    assert nothing.params is None


PROBES = [('synth', 'twoview_servo_ros.cli', 'cmd_synth'),
          ('paper', 'twoview_servo_ros.cli', 'cmd_paper'),
          ('sweep', 'twoview_servo_ros.cli', 'cmd_sweep'),
          ('sim', 'twoview_servo_ros.experiments.sim_run', 'run'),
          ('bench', 'twoview_servo_ros.experiments.bench', 'run'),
          ('replay', 'twoview_servo_ros.experiments.replay', 'replay')]


@pytest.mark.parametrize('sub,module,func', PROBES, ids=[p[0] for p in PROBES])
def test_set_reaches_the_command(sub, module, func, monkeypatch, tmp_path):
    """Each command runs with --params pointing at a file with the settings in it (what
    its runs, workers and node processes read)."""
    import importlib
    from twoview_servo_ros.core import params
    seen = {}

    def probe(args):
        seen['configs'], seen['limits'] = params.node_configs(args.params)
        seen['path'] = args.params
        return 0

    monkeypatch.setattr(importlib.import_module(module), func, probe)
    extra = ['.'] if sub == 'replay' else []
    assert cli.main([sub, *extra, '--set', 'controller.k_c=0.6', '--set',
                     'limits.w_max=0.3']) == 0
    assert seen['configs']['controller'].k_c == 0.6 and seen['limits'].w_max == 0.3
    assert not Path(seen['path']).exists()  # removed when the command ended


def test_a_bad_combination_of_settings_is_exit_2(capsys):
    """Each value is checked as it is parsed; what only the whole config can check (a
    policy name, T1 < T2) is exit 2 when the command loads it, before a run starts."""
    assert cli.main(['synth', '--set', 'policy.name=bogus']) == 2
    assert cli.main(['synth', '--set', 'controller.T1=500.0']) == 2
    err = capsys.readouterr().err
    assert 'twoview-servo: error:' in err and 'Traceback' not in err


SET_DOMAIN_ID = 230  # test_rcl_reads_the_overlay_with_ros_precedence's private Context


def overlay_of_overlaid(tmp_path) -> tuple:
    given = tmp_path / 'mine.yaml'
    given.write_text(OVERLAID)
    args = argparse.Namespace(params=str(given), param_sets=[
        ('controller.k_c', 0.7), ('camera.d', [0.1, 0.0]), ('policy.name', 'inliers')])
    return args, settings.overlay(args)


def test_the_overlay_has_no_yaml_aliases(tmp_path):
    """camera.d goes to two nodes: written twice, not as an anchor and an alias (rcl's
    parser refuses aliases: 'Will not support aliasing')."""
    args, remove = overlay_of_overlaid(tmp_path)
    try:
        text = Path(args.params).read_text()
    finally:
        remove()
    assert '&' not in text and '*id' not in text, text
    assert text.count('- 0.1') == 2


@pytest.mark.ros
def test_rcl_reads_the_overlay_with_ros_precedence(tmp_path, ros_context):
    """The files as a node process gets them (package defaults, then the overlay): rcl
    parses them and the node sees the settings over the file's /** and node sections."""
    from rclpy.node import Node
    from twoview_servo_ros.core import params
    args, remove = overlay_of_overlaid(tmp_path)
    try:
        argv = ['x', '--ros-args']
        for f in params.overlay_files(args.params):
            argv += ['--params-file', str(f)]
        ctx = ros_context(SET_DOMAIN_ID, argv)
    finally:
        remove()
    ctrl = Node('switching_controller', context=ctx)
    est = Node('model_estimator', context=ctx)
    try:
        for name, default in (('controller.k_c', 0.0), ('controller.rho', 0.0),
                              ('limits.v_max', 0.0), ('policy.name', '')):
            ctrl.declare_parameter(name, default)
        est.declare_parameter('camera.d', [0.0])
        assert ctrl.get_parameter('controller.k_c').value == 0.7  # over /** 0.2, node 0.3
        assert ctrl.get_parameter('controller.rho').value == 3.0  # the file's, kept
        assert ctrl.get_parameter('limits.v_max').value == 0.4
        assert ctrl.get_parameter('policy.name').value == 'inliers'
        assert list(est.get_parameter('camera.d').value) == [0.1, 0.0]
    finally:
        ctrl.destroy_node()
        est.destroy_node()
