"""``twoview-servo video``: debug images of a bag -> MP4 / GIF with every frame."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from twoview_servo_ros import cli
from twoview_servo_ros.wire.bag import BagWriter, qos_profile_yaml
from twoview_servo_ros.wire.bag import messages as M


def debug_bag(path: Path, n: int = 6) -> None:
    with BagWriter(path) as w:
        w.add_topic('/two_view/debug_image', M.IMAGE, qos_profile_yaml())
        for k in range(n):
            img = np.zeros((120, 320, 3), np.uint8)
            cv2.circle(img, (20 + 40 * k, 60), 15, (255, 200, 0), -1)
            ns = 10**9 + k * 200_000_000
            w.write('/two_view/debug_image', ns, M.array_to_image_msg(img, 'rgb8', M.header(ns)))


@pytest.mark.parametrize('suffix', ['.mp4', '.gif'])
def test_video_of_debug_images(tmp_path, capsys, suffix):
    debug_bag(tmp_path / 'bag')
    out = tmp_path / f'run{suffix}'
    assert cli.main(['video', str(tmp_path / 'bag'), str(out), '--scale', '1']) == 0
    assert '6 frames' in capsys.readouterr().out
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 6


def test_video_without_debug_images_is_a_clear_error(tmp_path, capsys):
    with BagWriter(tmp_path / 'bag') as w:
        w.add_topic('/cmd_vel', M.TWIST, qos_profile_yaml())
        w.write('/cmd_vel', 1, M.twist_to_msg(0.0, 0.0))
    assert cli.main(['video', str(tmp_path / 'bag'), str(tmp_path / 'x.gif')]) == 1
    assert 'no /two_view/debug_image' in capsys.readouterr().err
