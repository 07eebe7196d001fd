"""The detection rules of swarmd.rules, by hand, and the one window both engines and the
hardware supervisor keep."""

import numpy as np
import pytest

from swarmd.errors import ConfigError
from swarmd.rules import RULES, DetectionWindow, check_rule, decide_any, decide_rates, fused_probability


def test_three_rules_on_hand_computed_rates():
    # three robots detecting in 20 %, 20 % and 10 % of their samples: 1 - 0.8 * 0.8 * 0.9 = 0.424
    p = [0.2, 0.2, 0.1]
    assert fused_probability(p) == pytest.approx(0.424)
    assert decide_rates("fused", p, s_th=0.35)  # the swarm together passes S_th
    assert not decide_rates("per-robot", p, s_th=0.35)  # no robot alone does
    assert decide_rates("any-robot", p)  # some robot detected at all
    assert not decide_rates("fused", p, s_th=0.5)
    assert not decide_rates("any-robot", [0.0, 0.0, 0.0])
    assert decide_rates("per-robot", [0.0, 0.36], s_th=0.35)


def test_rules_broadcast_over_virtual_sources():
    rates = np.array([[0.2, 0.2, 0.1], [0.0, 0.0, 0.0], [0.4, 0.0, 0.0]])
    assert decide_rates("fused", rates).tolist() == [True, False, True]
    assert decide_rates("per-robot", rates).tolist() == [False, False, True]
    assert decide_rates("any-robot", rates).tolist() == [True, False, True]


def test_window_counts_only_after_the_formation_and_within_the_limit():
    win = DetectionWindow(2, time_limit_s=1.0)
    win.add(0.5, [True, True])  # before the formation: not counted
    assert win.decisions() == {r: False for r in RULES}
    win.open(1.0)
    for k in range(11):  # t = 1.0 ... 2.0: robot 0 detects in 4 of 11 samples, robot 1 never
        win.add(1.0 + 0.1 * k, [k < 4, False])
    win.add(2.5, [True, True])  # after the window: not counted
    assert win.samples.tolist() == [11, 11] and win.detections.tolist() == [4, 0]
    assert win.rates[0] == pytest.approx(4 / 11)
    assert win.decisions(0.35) == {"fused": True, "per-robot": True, "any-robot": True}
    assert win.decisions(0.5) == {"fused": False, "per-robot": False, "any-robot": True}
    assert win.first == (1.0, 0)
    s = win.summary(0.35)
    assert s["rules"]["fused"] and s["fused_probability"] == pytest.approx(4 / 11)


def test_window_one_robot_at_a_time_and_missing_robots():
    win = DetectionWindow(3, time_limit_s=10.0)
    win.open(0.0)
    for t in range(10):
        win.add_one(0, float(t), t % 2 == 0)  # robot 0: 5 of 10
        win.add_one(1, float(t), False)
    # robot 2 sent nothing: no rate, counts as 0
    assert win.rates.tolist() == [0.5, 0.0, 0.0]
    assert win.decisions(0.35)["per-robot"] and win.decisions(0.6) == {"fused": False, "per-robot": False,
                                                                        "any-robot": True}
    present = DetectionWindow(2, 10.0)
    present.open(0.0)
    present.add(1.0, [True, True], present=[True, False])
    assert present.samples.tolist() == [1, 0] and present.detections.tolist() == [1, 0]


def test_any_rule_from_detection_times():
    assert decide_any(10.0, [5.0, 70.0], 60.0)
    assert not decide_any(10.0, [5.0, 70.1], 60.0)
    assert not decide_any(None, [11.0], 60.0)


@pytest.mark.parametrize("bad", ["always", "", None, 3, "fused "])
def test_unknown_rule_is_one_line(bad):
    with pytest.raises(ConfigError) as e:
        check_rule(bad, "trial.success")
    assert e.value.field == "trial.success" and e.value.value == bad
    assert "fused, per-robot, any-robot" in str(e.value)


def test_the_old_rule_name_still_reads():
    assert check_rule("any-robot-detects-within-limit") == "any-robot"
