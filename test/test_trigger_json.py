"""std_srvs/Trigger answers are JSON objects (``layouts.trigger_message``) that ``sim run``
parses with json, never prose read back with a regex (no rclpy, no DDS)."""
from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import pytest

from twoview_servo_ros.wire.layouts import parse_trigger_message, trigger_message
from twoview_servo_ros.experiments import evaluator

T_TARGET = 10.123456789012345  # more digits than the old '%.9f' prose carried
T_IMAGE = 10.223456789012345
T_RESET = 11.5


def test_message_is_a_json_object_with_text() -> None:
    msg = trigger_message('at target at sim time 10.123456789', sim_time_s=T_TARGET)
    assert json.loads(msg) == {'text': 'at target at sim time 10.123456789',
                               'sim_time_s': T_TARGET}
    assert parse_trigger_message(msg)['sim_time_s'] == T_TARGET  # full precision
    assert parse_trigger_message(trigger_message('servo started')) == {'text': 'servo started'}
    with pytest.raises(ValueError):
        trigger_message('x', sim_time_s=float('nan'))  # JSON has no NaN
    with pytest.raises(ValueError, match='human-readable'):
        trigger_message('x', text='y')


@pytest.mark.parametrize('message', [
    'target from image stamp 12.500000000 (300 features)', '', '[1, 2]', '{"text": 3}',
    '{"sim_time_s": 1.0}'])
def test_prose_or_other_json_is_rejected(message: str) -> None:
    with pytest.raises(ValueError, match='trigger response'):
        parse_trigger_message(message)
    with pytest.raises(RuntimeError, match="service 'go_to_target'"):
        evaluator.trigger_reply('go_to_target', SimpleNamespace(success=True, message=message))


class FakeEvaluator:
    """The services of the node graph as ``evaluator.Evaluator.call`` sees them."""

    def __init__(self, answers: dict[str, list[tuple[bool, str]]]) -> None:
        self.answers = answers
        self.calls: list[str] = []
        self.states: list[dict[str, Any]] = []
        self.recording = False

    def call(self, name: str, timeout_s: float) -> tuple[bool, dict[str, Any]]:
        self.calls.append(name)
        ok, message = self.answers[name].pop(0)
        return evaluator.trigger_reply(name, SimpleNamespace(success=ok, message=message))

    def spin(self, seconds: float) -> None:
        if 'reset_to_start' in self.calls:  # the controller answers frames after the reset
            self.states.append({'stamp': T_RESET + 0.1})


def answers() -> dict[str, list[tuple[bool, str]]]:
    return {
        'go_to_target': [(True, trigger_message('at target', sim_time_s=T_TARGET))],
        'capture_target': [
            (False, trigger_message('no image received yet')),
            (True, trigger_message('stale', image_stamp_s=T_TARGET - 0.1, features=310)),
            (True, trigger_message('target', image_stamp_s=T_IMAGE, features=320))],
        'reset_to_start': [(True, trigger_message('reset to start', sim_time_s=T_RESET))],
        'start': [(True, trigger_message('servo started'))],
    }


def test_teach_and_place_reads_the_times_from_the_json() -> None:
    ev = FakeEvaluator(answers())
    assert evaluator.teach_and_place(ev, 5.0) == (T_RESET, T_IMAGE)
    # the image taken before the move is not the target: asked again until a newer one
    assert ev.calls == ['go_to_target', 'capture_target', 'capture_target', 'capture_target',
                        'reset_to_start', 'start']
    assert ev.recording


def test_teach_and_place_names_a_missing_time() -> None:
    a = answers()
    a['reset_to_start'] = [(True, trigger_message('reset to start'))]
    with pytest.raises(RuntimeError, match="no time 'sim_time_s'"):
        evaluator.teach_and_place(FakeEvaluator(a), 5.0)
