"""Delay compensation (core.prediction): the predicted pose is where the robot is."""
import math

import numpy as np
import pytest

from formation_ros.core.prediction import CommandLog, arc, predict
from formation_ros.core.unicycle import integrate_arc


def test_arc_equals_the_vectorised_unicycle():
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y, th, v, w, dt = rng.normal(size=6)
        w = w if rng.random() > 0.1 else 0.0
        ref = integrate_arc(np.array([[x, y, th]]), np.array([v]), np.array([w]), abs(dt))[0]
        assert arc(x, y, th, v, w, abs(dt)) == pytest.approx(tuple(ref), abs=1e-12)


def test_prediction_replays_the_commands_the_robot_is_driving():
    """A robot driving the logged commands with a known delay: the prediction from a
    stale pose lands exactly where the robot is at the target time."""
    delay = 0.05
    log = CommandLog()
    sent = [(k * 0.02, 0.5 + 0.1 * math.sin(k), 2.0 * math.cos(0.3 * k)) for k in range(40)]
    for t, v, w in sent:
        log.add(t, v, w)
    # the truth: integrate the robot in fine steps, command j active from t_j + delay
    def truth(t_end, pose=(1.0, 2.0, 0.3), t=0.0, dt=1e-4):
        x, y, th = pose
        while t < t_end - 1e-12:
            step = min(dt, t_end - t)
            active = [c for c in sent if c[0] + delay <= t + 1e-12]
            v, w = (active[-1][1], active[-1][2]) if active else (0.0, 0.0)
            x, y, th = arc(x, y, th, v, w, step)
            t += step
        return x, y, th

    t0, t1 = 0.31, 0.31 + 2 * delay
    p0 = truth(t0)
    assert predict(p0, t0, t1, log, delay) == pytest.approx(truth(t1), abs=1e-6)
    assert predict(p0, t0, t0, log, delay) == p0
    assert predict((0.0, 0.0, 0.0), 0.0, 0.05, CommandLog(), delay) == (0.0, 0.0, 0.0)  # nothing sent


def test_log_keeps_its_horizon():
    log = CommandLog(horizon=0.1)
    for k in range(100):
        log.add(k * 0.01, 1.0, 0.0)
    assert len(log.entries) == 11 and log.entries[0][0] == pytest.approx(0.89)
