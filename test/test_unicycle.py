"""Exact arc integration of eq. 1 and pose conversions."""
import math

import numpy as np
import pytest

from formation_ros.core.unicycle import integrate_arc, quaternion_to_yaw, wrap_angle, yaw_to_quaternion


def euler(poses, v, w, dt, n=200000):
    p = poses.copy()
    h = dt / n
    for _ in range(n):
        p[:, 0] += h * v * np.cos(p[:, 2])
        p[:, 1] += h * v * np.sin(p[:, 2])
        p[:, 2] += h * w
    return p


def test_arc_matches_fine_integration():
    poses = np.array([[0.0, 0.0, 0.3], [1.0, -2.0, -2.0], [0.5, 0.5, 3.0]])
    v = np.array([0.5, -1.0, 0.2])
    w = np.array([2.0, 0.7, -5.0])
    exact = integrate_arc(poses, v, w, 0.9)
    np.testing.assert_allclose(exact, euler(poses, v, w, 0.9), atol=2e-5)


def test_arc_is_a_circle_of_radius_v_over_w():
    poses = np.array([[0.0, 0.0, 0.0]])
    v, w = np.array([1.0]), np.array([2.0])
    end = integrate_arc(poses, v, w, math.pi / 2)  # a half turn
    np.testing.assert_allclose(end[0], [0.0, 1.0, math.pi], atol=1e-15)


def test_zero_turn_is_a_straight_line_and_splitting_is_consistent():
    poses = np.array([[1.0, 2.0, 0.4]])
    straight = integrate_arc(poses, np.array([2.0]), np.array([0.0]), 1.5)
    np.testing.assert_allclose(straight[0], [1 + 3 * math.cos(0.4), 2 + 3 * math.sin(0.4), 0.4])
    one = integrate_arc(poses, np.array([0.3]), np.array([1e-9]), 2.0)
    p = poses
    for _ in range(4):
        p = integrate_arc(p, np.array([0.3]), np.array([1e-9]), 0.5)
    np.testing.assert_allclose(p, one, atol=1e-15)


def test_quaternion_round_trip():
    for th in np.linspace(-7, 7, 57):
        assert abs(wrap_angle(quaternion_to_yaw(*yaw_to_quaternion(th)) - th)) < 1e-14


def test_period_samples_equal_chained_arcs():
    from formation_ros.core.unicycle import integrate_period

    rng = np.random.default_rng(3)
    poses = np.column_stack((rng.uniform(-3, 3, (50, 2)), rng.uniform(-4, 4, 50)))
    v, w = rng.uniform(-1, 1, 50), rng.uniform(-6, 6, 50)
    period = integrate_period(poses, v, w, 0.005, 4)
    p = poses
    for k in range(4):
        p = integrate_arc(p, v, w, 0.005)
        np.testing.assert_allclose(period[k], p, atol=1e-14)


def test_frames_compose_and_inverse():
    """The odom -> world transform of an agent (core/frames.py) against rotation matrices."""
    import math

    from formation_ros.core.frames import IDENTITY, compose, inverse

    rng = np.random.default_rng(3)
    for _ in range(200):
        a = tuple(rng.uniform(-5, 5, 2)) + (float(rng.uniform(-4, 4)),)
        p = tuple(rng.uniform(-5, 5, 2)) + (float(rng.uniform(-4, 4)),)
        c, s = math.cos(a[2]), math.sin(a[2])
        x, y, th = compose(a, p)
        np.testing.assert_allclose([x, y], np.array(a[:2]) + np.array([[c, -s], [s, c]]) @ np.array(p[:2]),
                                   atol=1e-12)
        assert math.cos(th - (a[2] + p[2])) == pytest.approx(1.0, abs=1e-12) and -math.pi <= th <= math.pi
        back = compose(inverse(a), (x, y, th))
        np.testing.assert_allclose(back[:2], p[:2], atol=1e-12)
        assert math.cos(back[2] - p[2]) == pytest.approx(1.0, abs=1e-12)
    p = (0.1, -2.0, 3.14159)
    assert compose(IDENTITY, p) == p  # bit for bit: lock-step stays the headless run
