"""Style check in the manner of ament_flake8 (99 columns)."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_flake8():
    r = subprocess.run([sys.executable, '-m', 'flake8', '--max-line-length', '99',
                        'twoview_servo_ros', 'test', 'launch', 'setup.py'], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
