"""Exact arc integration of eq. 1 and pose conversions."""
import math

import numpy as np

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
