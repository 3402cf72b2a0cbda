"""core.plausible: the world bound and the jump rule that refuse impossible poses."""
import math

import numpy as np
from hypothesis import given, strategies as st

from formation_ros.core.plausible import (
    JUMP_FACTOR, MAX_REACH, SETTLE, WORLD_MARGIN, PoseGate, plausible_samples, world_bound,
)


def test_bound_is_the_scenario_box_grown_by_the_reach_and_margin():
    b = world_bound([[0.0, 0.0], [2.0, -1.0], [1.2, 0.0, 0.3]], reach=5.0)
    grow = 5.0 + WORLD_MARGIN
    assert (b.xmin, b.xmax, b.ymin, b.ymax) == (-grow, 2.0 + grow, -1.0 - grow, 0.3 + grow)
    assert b.contains(0.0, 0.0) and not b.contains(1e300, 0.0) and not b.contains(math.nan, 0.0)
    wide = world_bound([[0.0, 0.0]], reach=math.inf)
    assert wide.xmax == MAX_REACH + WORLD_MARGIN and not wide.contains(1e6, 0.0)


@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=2, max_size=50),
       st.floats(0.001, 0.5))
def test_a_track_within_the_limits_is_always_accepted(steps, dt):
    gate = PoseGate(world_bound([[0, 0]], 100.0), v_max=1.0, w_max=5.0)
    x = y = th = t = 0.0
    assert gate.check(t, x, y, th) == "ok"
    for a, b in steps:  # speed |a| <= v_max, turn rate 5 b <= w_max
        t += dt
        x, y, th = x + a * dt * math.cos(th), y + a * dt * math.sin(th), th + 5.0 * b * dt
        assert gate.check(t, x, y, th) == "ok"


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True), st.floats())
def test_one_refused_pose_never_becomes_the_reference(x, y, th, t):
    gate = PoseGate(world_bound([[0, 0]], 10.0), v_max=1.0, w_max=5.0)
    assert gate.check(0.0, 0.0, 0.0, 0.0) == "ok"
    verdict = gate.check(t, x, y, th)
    if verdict not in ("ok", "rebased"):
        assert gate.ref == (0.0, 0.0, 0.0, 0.0)
        assert gate.check(0.02, 0.01, 0.0, 0.0) == "ok"  # the real robot goes on


def test_a_jump_is_refused_then_taken_up_once_it_settles():
    gate = PoseGate(None, v_max=1.0, w_max=5.0)
    assert gate.check(0.0, 0.0, 0.0, 0.0) == "ok"
    verdicts = [gate.check(0.02 * k, 3.0, 0.0, 0.0) for k in range(1, 60)]
    first = verdicts.index("rebased")
    assert set(verdicts[:first]) == {"jump"} and 0.02 * (first + 1) - 0.02 >= SETTLE - 1e-9
    assert verdicts[first + 1:] == ["ok"] * (len(verdicts) - first - 1)


def test_a_fake_track_interleaved_with_the_real_one_never_takes_over():
    gate = PoseGate(None, v_max=1.0, w_max=5.0)
    out = []
    for k in range(200):
        t = 0.01 * k
        out.append(gate.check(t, 0.0, 0.0, 0.0))  # the robot, standing
        out.append(gate.check(t + 0.005, 5.0, 5.0, 0.0))  # a second publisher, consistent with itself
    assert out[0::2] == ["ok"] * 200 and out[1::2] == ["jump"] * 200


def test_samples_of_a_run_get_one_verdict_each():
    t = np.arange(5) * 0.1
    p = np.zeros((5, 2, 3))
    p[:, 0, 0] = t * 0.5  # within the limits
    p[2, 1] = (1e300, 0.0, 0.0)
    p[3, 1] = (math.nan, 0.0, 0.0)
    p[4, 1] = (JUMP_FACTOR * 10.0, 0.0, 0.0)
    v = plausible_samples(t, p, world_bound([[0, 0]], 10.0), 1.0, 5.0)
    assert list(v[:, 0]) == ["ok"] * 5
    assert list(v[:, 1]) == ["ok", "ok", "bound", "nonfinite", "jump"]
