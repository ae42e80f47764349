"""The selection policies as objects (core/switching.py RULES): each answers for itself."""
import math

import pytest

from twoview_servo_ros.core.controllers import (EPIPOLAR, HOMOGRAPHY, ControllerConfig,
                                                Measurement)
from twoview_servo_ros.core.switching import (POLICIES, RULES, EpipoleJumpRule, InlierRule,
                                              OneLaw, PolicyConfig, ScheduleRule,
                                              SwitchingController, explains_more)


def ctl(name: str, **kw) -> SwitchingController:
    return SwitchingController(ControllerConfig(), 500.0, PolicyConfig(name=name, **kw))


def test_every_policy_name_has_a_rule_with_its_own_answers():
    assert set(RULES) == set(POLICIES)
    rules = {n: RULES[n](PolicyConfig(name=n)) for n in POLICIES}
    assert [n for n, r in rules.items() if not r.switching] == ['epipolar', 'homography']
    assert [n for n, r in rules.items() if not r.dwell] == ['schedule']
    assert [n for n, r in rules.items() if r.latches_on_jumps] == ['epipole_jump']
    assert isinstance(rules['epipolar'], OneLaw) and rules['epipolar'].law == EPIPOLAR
    assert rules['homography'].law == HOMOGRAPHY


def test_the_controller_builds_the_rule_of_its_policy_on_reset():
    c = ctl('inliers')
    assert isinstance(c._rule, InlierRule)
    c._rule.support = (50.0, 10.0, 0.0)
    c.reset()
    assert c._rule.support is None  # a reset forgets the smoothed support


def test_schedule_switches_at_its_times_from_its_start():
    r = ScheduleRule(PolicyConfig(name='schedule', schedule_s=(10.0, 20.0),
                                  schedule_start=HOMOGRAPHY))
    got = [r.choose(t, None, None, None) for t in (0.0, 9.9, 10.0, 19.9, 20.0, 99.0)]
    assert got == [HOMOGRAPHY, HOMOGRAPHY, EPIPOLAR, EPIPOLAR, HOMOGRAPHY, HOMOGRAPHY]


def test_inlier_rule_enters_at_the_margin_and_leaves_at_half_of_it():
    r = InlierRule(PolicyConfig(name='inliers', inlier_margin=0.5))
    c = ctl('inliers', inlier_margin=0.5)
    for f, delta, want in ((140.0, HOMOGRAPHY, HOMOGRAPHY), (150.0, HOMOGRAPHY, EPIPOLAR),
                           (130.0, EPIPOLAR, EPIPOLAR), (120.0, EPIPOLAR, HOMOGRAPHY)):
        r.support = (f, 100.0, 0.0)
        c.delta = delta
        assert r.choose(0.0, None, None, c) == want, (f, delta)


def test_inlier_rule_smooths_the_counts_of_valid_models_only():
    r = InlierRule(PolicyConfig(name='inliers'))

    class G:
        f_inliers, h_inliers = 100, 40

    m = Measurement(0.0, f_valid=True, h_valid=False)
    r.observe(0.0, m, G)
    assert r.support == (100.0, 0.0, 0.0)
    r.observe(0.5, Measurement(0.5, f_valid=False, h_valid=True), G)
    assert r.support == pytest.approx((50.0, 20.0, 0.5))  # half way at half the time constant


def test_epipole_jump_latches_the_homography_for_good():
    c = ctl('epipole_jump', epipole_jump_px=40.0)
    r = c._rule
    assert isinstance(r, EpipoleJumpRule)

    class G:
        epipole_jump_px = 10.0

    assert r.choose(0.0, G, None, c) == EPIPOLAR
    G.epipole_jump_px = 41.0
    assert r.choose(0.0, G, None, c) == HOMOGRAPHY
    G.epipole_jump_px = math.nan
    assert r.choose(0.0, G, None, c) == HOMOGRAPHY and c.latched_homography


@pytest.mark.parametrize('f,h,margin,want', [(0, 0, 0.25, False), (125, 100, 0.25, True),
                                             (124, 100, 0.25, False), (1, 0, 0.0, True)])
def test_explains_more(f, h, margin, want):
    assert explains_more(f, h, margin) is want
