"""A Ctrl-C while ``twoview-servo`` is still importing ends with exit code 130 and no
traceback (twoview_servo_ros/entry.py, the console script of setup.py).

The command runs as its console script does (``from <module> import <function>``, as
setup.py names it), with an import hook that holds the import of numpy, the first of the
command's heavy imports, for up to a minute after saying so on stderr: the SIGINT is sent
then, while the command is certainly still importing (on a loaded machine a signal sent on
a timing guess could land after the imports), long before ``cli.main`` installs its own
handling.
"""
import runpy
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def console_script(monkeypatch, name: str = 'twoview-servo') -> tuple[str, str]:
    """(module, function) of a console script of setup.py."""
    import setuptools
    seen: dict = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kw: seen.update(kw))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / 'setup.py'), run_name='setup')
    target = dict(s.replace(' ', '').split('=', 1)
                  for s in seen['entry_points']['console_scripts'])[name]
    module, _, func = target.partition(':')
    return module, func


def start(monkeypatch, *argv: str) -> subprocess.Popen:
    module, func = console_script(monkeypatch)
    code = (HOLD + f'import sys; sys.argv = ["twoview-servo", *{list(argv)!r}]; '
            f'from {module} import {func}; sys.exit({func}())')
    return subprocess.Popen([sys.executable, '-c', code], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


#: an import hook for the child: the first import of numpy says so on
#: stderr and waits there (inside the import), so the test's SIGINT lands during the imports
HOLD = """
import sys, time
class _Hold:
    def find_spec(self, name, path=None, target=None):
        if name == 'numpy':
            sys.meta_path.remove(self)
            sys.stderr.write('held import: numpy\\n'); sys.stderr.flush()
            time.sleep(60)
        return None
sys.meta_path.insert(0, _Hold())
"""


def interrupt_at(proc: subprocess.Popen, module: str) -> tuple[str, str]:
    """SIGINT while the import of ``module`` is held (``HOLD``); stdout and stderr."""
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.strip() == f'held import: {module}':
            break
    else:
        pytest.fail(f'{module} was never imported: {"".join(seen)[-2000:]}')
    proc.send_signal(signal.SIGINT)
    out, rest = proc.communicate(timeout=120)
    return out, ''.join(seen) + rest


@pytest.mark.parametrize('argv', [['synth', '--duration', '1'], ['--help']],
                         ids=['synth', 'help'])
def test_ctrl_c_during_the_imports_exits_130_without_a_traceback(monkeypatch, argv):
    proc = start(monkeypatch, *argv)
    out, err = interrupt_at(proc, 'numpy')
    assert proc.returncode == 130, err[-3000:]
    assert 'Traceback' not in err, err[-3000:]
    assert 'twoview-servo: interrupted while starting' in err, err[-3000:]
    # caught by the entry point, not by cli.main (whose own Ctrl-C ends a run with 130 too):
    # nothing of the command ran, not even --help
    assert out == '', out


def test_the_console_script_is_the_entry_point_and_runs_the_command(monkeypatch):
    assert console_script(monkeypatch) == ('twoview_servo_ros.entry', 'main')
    from twoview_servo_ros import cli, entry
    seen = []
    monkeypatch.setattr(cli, 'main', lambda argv=None: seen.append(argv) or 3)
    assert entry.main(['synth', '--duration', '1']) == 3  # the command's exit code
    assert seen == [['synth', '--duration', '1']]


def test_an_interrupt_in_the_imports_is_exit_130(monkeypatch, capsys):
    """In process: the KeyboardInterrupt of an import becomes 130 and one line."""
    from twoview_servo_ros import entry

    def interrupted_import(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.delitem(sys.modules, 'twoview_servo_ros.cli', raising=False)
    monkeypatch.setattr('builtins.__import__', _failing_import(interrupted_import))
    previous = signal.getsignal(signal.SIGINT)
    try:
        assert entry.main(['synth']) == 130
    finally:
        signal.signal(signal.SIGINT, previous)
    assert capsys.readouterr().err == 'twoview-servo: interrupted while starting\n'


def _failing_import(fail):
    real = __import__

    def imp(name, globals=None, locals=None, fromlist=(), level=0):
        if level == 1 and name == 'cli':
            return fail()
        return real(name, globals, locals, fromlist, level)
    return imp
