"""The law against the paper and the theory (DESIGN.md section 1)."""
import numpy as np
import pytest

from formation_ros.core import law
from formation_ros.core.law import LawParams
from formation_ros.core.unicycle import integrate_arc

RNG = np.random.default_rng(20091)


def random_params(saturate: bool, m: int = 1) -> LawParams:
    return LawParams(
        target=RNG.uniform(-1, 1, 2), circle_radius=RNG.uniform(0.05, 1.0),
        obstacle_centers=RNG.uniform(-3, 3, (m, 2)), obstacle_radii=RNG.uniform(0, 0.5, m),
        k_a=RNG.uniform(0.1, 10), k_nu=RNG.uniform(0.1, 10),
        control_point_offset=RNG.choice([-1, 1]) * RNG.uniform(0.01, 0.3),
        u_max=RNG.uniform(0.05, 1.0) if saturate else np.inf,
        v_max=RNG.uniform(0.05, 1.0) if saturate else np.inf,
        w_max=RNG.uniform(0.2, 5.0) if saturate else np.inf,
    )


def random_poses(n: int) -> np.ndarray:
    return np.column_stack((RNG.uniform(-5, 5, (n, 2)), RNG.uniform(-np.pi, np.pi, n)))


def control_point_velocity(poses, v, w, d):
    """q_dot of eq. 3 under (v, w): v (cos, sin) + d w (-sin, cos)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.column_stack((v * c - d * w * s, v * s + d * w * c))


def test_tangential_term_is_orthogonal_to_q_minus_c():
    for _ in range(50):
        p = random_params(False, m=3)
        q = RNG.uniform(-5, 5, (200, 2))
        sign = law.side_sign(q, p.target, p.obstacle_centers)
        dq = q - p.target
        e = law.radius_error(q, p.target, p.circle_radius)
        tangential = law.command(q, sign, p) - law.attractive_term(dq, e, p.k_a)
        dot = np.einsum("ij,ij->i", tangential, dq)
        scale = np.linalg.norm(tangential, axis=1) * np.linalg.norm(dq, axis=1)
        assert np.all(np.abs(dot) <= 1e-12 * np.maximum(scale, 1.0))
        assert np.any(scale > 1e-3)  # the regulator really acted


def test_radial_rate_is_minus_ka_e_rho():
    """Polar form (DESIGN.md): rho_dot = -k_a e rho for the unsaturated command."""
    p = random_params(False)
    q = RNG.uniform(-5, 5, (500, 2))
    sign = law.side_sign(q, p.target, p.obstacle_centers)
    u = law.command(q, sign, p)
    dq = q - p.target
    rho = np.linalg.norm(dq, axis=1)
    rho_dot = np.einsum("ij,ij->i", u, dq) / rho
    e = rho**2 - p.circle_radius**2
    np.testing.assert_allclose(rho_dot, -p.k_a * e * rho, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("saturate", [False, True])
def test_abs_e_never_increases_over_random_states(saturate):
    """d|e_i|/dt = sign(e) 2 (q - C) . q_dot <= 0 through the whole chain law -> (v, w)."""
    worst = -np.inf
    for _ in range(200):
        p = random_params(saturate, m=RNG.integers(1, 4))
        poses = random_poses(100)
        d = p.control_point_offset
        q = law.control_point(poses, d)
        sign = law.side_sign(q + RNG.normal(0, 0.1, q.shape), p.target, p.obstacle_centers)
        v, w = law.control(poses, sign, p)
        qdot = control_point_velocity(poses, v, w, d)
        e = law.radius_error(q, p.target, p.circle_radius)
        rate = np.sign(e) * 2 * np.einsum("ij,ij->i", q - p.target, qdot)
        scale = np.abs(e) * np.linalg.norm(q - p.target, axis=1) * np.linalg.norm(qdot, axis=1)
        worst = max(worst, float(np.max(rate - 1e-12 * (1 + scale))))
        if saturate:
            assert np.all(np.abs(v) <= p.v_max * (1 + 1e-12))
            assert np.all(np.abs(w) <= p.w_max * (1 + 1e-12))
            assert np.all(np.linalg.norm(qdot, axis=1) <= p.u_max * (1 + 1e-9))
    assert worst <= 0.0


def test_saturation_keeps_direction():
    p = random_params(True)
    poses = random_poses(300)
    q = law.control_point(poses, p.control_point_offset)
    sign = law.side_sign(q, p.target, p.obstacle_centers)
    u_raw = law.command(q, sign, p)
    v, w = law.control(poses, sign, p)
    qdot = control_point_velocity(poses, v, w, p.control_point_offset)
    cross = u_raw[:, 0] * qdot[:, 1] - u_raw[:, 1] * qdot[:, 0]
    dot = np.einsum("ij,ij->i", u_raw, qdot)
    assert np.all(np.abs(cross) <= 1e-9 * np.linalg.norm(u_raw, axis=1) * np.linalg.norm(qdot, axis=1) + 1e-15)
    assert np.all(dot >= 0)
    assert np.any(np.linalg.norm(qdot, axis=1) < 0.99 * np.linalg.norm(u_raw, axis=1))  # it did saturate


def test_mapping_moves_the_control_point_with_u():
    """Eq. 4: through the exact arc, (q(t + h) - q(t)) / h -> u as h -> 0 (first order)."""
    d = 0.07
    poses = random_poses(100)
    u = RNG.uniform(-1, 1, (100, 2))
    v, w = law.unicycle_mapping(poses[:, 2], u, d)
    q0 = law.control_point(poses, d)
    errs = []
    for h in (1e-3, 1e-4, 1e-5):
        q1 = law.control_point(integrate_arc(poses, v, w, h), d)
        errs.append(np.max(np.abs((q1 - q0) / h - u)))
    assert errs[2] < 1e-3
    assert errs[0] / errs[1] > 8 and errs[1] / errs[2] > 8  # error shrinks with h: O(h)
    # and at the instant, q_dot equals u exactly
    np.testing.assert_allclose(control_point_velocity(poses, v, w, d), u, atol=1e-12)


def test_distance_to_obstacle_circle_eq26():
    q = np.array([[3.0, 0.0], [1.5, 0.0], [1.0, 1.0]])
    centers = np.array([[1.0, 0.0], [0.0, 5.0]])
    radii = np.array([1.0, 2.0])
    delta = law.obstacle_distance(q, centers, radii, 1e-6)
    np.testing.assert_allclose(delta[:, 0], [1.0, 0.5, 1e-6])  # outside, inside, on the circle
    np.testing.assert_allclose(delta[:, 1], [abs(np.hypot(3, 5) - 2), abs(np.hypot(1.5, 5) - 2), abs(np.hypot(1, 4) - 2)])


def test_side_sign_equals_paper_formula_when_line_not_vertical():
    for _ in range(100):
        target = RNG.uniform(-2, 2, 2)
        centers = RNG.uniform(-4, 4, (3, 2))
        centers[:, 0] += np.where(np.abs(centers[:, 0] - target[0]) < 1e-3, 0.1, 0.0)
        q0 = RNG.uniform(-5, 5, (200, 2))
        np.testing.assert_array_equal(law.side_sign(q0, target, centers),
                                      law.paper_side_sign(q0, target, centers))


def test_side_sign_on_a_vertical_line_separates_the_sides():
    target = np.array([0.0, 0.0])
    centers = np.array([[0.0, 2.0]])
    q0 = np.array([[-0.5, 4.0], [0.5, 4.0]])
    assert law.paper_side_sign(q0, target, centers).ravel().tolist() == [-1.0, -1.0]  # the paper's flaw
    assert law.side_sign(q0, target, centers).ravel().tolist() == [1.0, -1.0]


def test_regulator_eq29_value():
    e = np.array([2.0, -1.0])
    delta = np.array([[0.5, 1.0], [0.25, 2.0]])
    sign = np.array([[1.0, -1.0], [-1.0, -1.0]])
    np.testing.assert_allclose(law.regulator(e, delta, sign, 3.0),
                               [3 * 2 * (2 - 1), 3 * -1 * (-4 - 0.5)])


@pytest.mark.parametrize("saturate", [False, True])
def test_control_one_equals_vectorised_control(saturate):
    """The agent node's plain-float path is the same law as the vectorised one."""
    for m in (0, 1, 3):
        p = random_params(saturate, m=max(m, 1))
        if m == 0:
            p = LawParams(target=p.target, circle_radius=p.circle_radius, k_a=p.k_a, k_nu=p.k_nu,
                          control_point_offset=p.control_point_offset, u_max=p.u_max, v_max=p.v_max,
                          w_max=p.w_max)
        poses = random_poses(300)
        q = law.control_point(poses, p.control_point_offset)
        sign = law.side_sign(q, p.target, p.obstacle_centers)
        v, w = law.control(poses, sign, p)
        one = np.array([law.control_one(*poses[i], sign[i].tolist(), p) for i in range(len(poses))])
        np.testing.assert_allclose(one[:, 0], v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(one[:, 1], w, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(one[:, 2:], q, rtol=0, atol=1e-12)


# -- any finite input (issue 11) ---------------------------------------------------------------

def exact_law(x, y, th, sign, p):
    """The law (eqs. 13, 12, 26, 29, 27, both saturations, 2) in 60-digit decimal
    arithmetic, which neither overflows nor underflows here: the reference.  The control
    point (eq. 3) is the float one: a pose at 1e308 m has no finer resolution to give."""
    import math
    from decimal import Decimal as D, localcontext

    with localcontext() as ctx:
        ctx.prec = 60
        c, s = D(math.cos(th)), D(math.sin(th))
        d = D(p.control_point_offset)
        qx, qy = D(x + p.control_point_offset * math.cos(th)), D(y + p.control_point_offset * math.sin(th))
        dx, dy = qx - D(float(p.target[0])), qy - D(float(p.target[1]))
        l = D(p.circle_radius)
        e = dx * dx + dy * dy - l * l
        ux, uy = -D(p.k_a) * e * dx, -D(p.k_a) * e * dy
        if len(p.obstacle_radii):
            acc = D(0)
            for (ox, oy), r, sj in zip(p.obstacle_centers.tolist(), p.obstacle_radii.tolist(), sign):
                dist = ((qx - D(ox)) ** 2 + (qy - D(oy)) ** 2).sqrt()
                acc += D(sj) / max(abs(dist - D(r)), D(p.distance_epsilon))
            nu = D(p.k_nu) * e * acc
            ux, uy = ux - nu * dy, uy + nu * dx
        norm = (ux * ux + uy * uy).sqrt()
        if norm > D(p.u_max):
            ux, uy = ux * D(p.u_max) / norm, uy * D(p.u_max) / norm
        v, w = c * ux + s * uy, (c * uy - s * ux) / d
        f = D(1)
        if v:
            f = min(f, D(p.v_max) / abs(v))
        if w:
            f = min(f, D(p.w_max) / abs(w))
        return float(f * v), float(f * w)


BASE = dict(target=[0.0, 0.0], circle_radius=0.1, obstacle_centers=[[1.2, 0.0]], obstacle_radii=[0.2],
            k_a=1.0, k_nu=1.0, control_point_offset=0.1, u_max=1.0, v_max=1.0, w_max=5.0)
EXTREMES = [dict(target=[1e200, 0.0]), dict(target=[1e200, -3e199]), dict(target=[-1e308, 1e308]),
            dict(k_a=1e300), dict(k_a=1.7e308), dict(k_nu=1e308), dict(distance_epsilon=1e-300, k_nu=1e10),
            dict(u_max=1e300, v_max=1e300, w_max=1e300, k_a=1e200), dict(control_point_offset=1e-300),
            dict(k_a=1e-300, target=[1e200, 1e200], u_max=1e300, v_max=1e300, w_max=1e300)]
POSES = [(3.0, 0.5, np.pi), (1.0, 0.01, 0.3), (1e300, -1e300, 1.0), (1.5, 0.0, 2.0), (-1e308, 1e308, -2.0)]


@pytest.mark.parametrize("extreme", EXTREMES, ids=[",".join(e) for e in EXTREMES])
def test_the_law_is_right_for_any_finite_input(extreme):
    """Where the plain formulas overflow (e = inf, a gain times e = inf, a norm = inf),
    both paths give the exact law's command (to 1e-12), finite and within the limits."""
    import warnings

    p = LawParams(**{**BASE, **extreme})
    for pose in POSES:
        sign = law.side_sign(law.control_point(np.array([pose]), p.control_point_offset), p.target,
                             p.obstacle_centers)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no numpy overflow warning reaches the user either
            one = law.control_one(*pose, sign[0].tolist(), p)[:2]
            vec = law.control(np.array([pose]), sign, p)
        ref = exact_law(*pose, sign[0].tolist(), p)
        for got in (one, (vec[0][0], vec[1][0])):
            assert all(np.isfinite(got)) and abs(got[0]) <= p.v_max * (1 + 1e-12) and abs(got[1]) <= p.w_max * (1 + 1e-12)
            for g, r in zip(got, ref):
                assert abs(g - r) <= 1e-12 * abs(r) + 1e-290, (pose, got, ref)


def test_the_scaled_path_is_the_plain_one_on_ordinary_input():
    from formation_ros.core.law.scaled import control_scaled

    for _ in range(400):
        p = random_params(True, m=2)
        pose = random_poses(1)[0]
        sign = law.side_sign(law.control_point(pose[None], p.control_point_offset), p.target, p.obstacle_centers)[0]
        plain = law.control_one(*pose, sign.tolist(), p)[:2]
        scaled = control_scaled(*pose, sign.tolist(), p)
        np.testing.assert_allclose(scaled, plain, rtol=1e-11, atol=1e-13)


def test_saturation_of_a_huge_finite_u_keeps_its_direction():
    """``sqrt(ux^2 + uy^2)`` overflowed at 1.3e154 and saturated u to 0: the robots never moved."""
    import warnings

    u = np.array([[1e200, -1e200], [1.5e308, 1.5e308], [-3e307, 0.0], [0.3, 0.4]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = law.saturate_planar(u, 2.0)
    assert np.allclose(np.hypot(out[:, 0], out[:, 1]), [2.0, 2.0, 2.0, 0.5])
    np.testing.assert_allclose(out[:3] / np.abs(out[:3]).max(axis=1, keepdims=True),
                               u[:3] / np.abs(u[:3]).max(axis=1, keepdims=True))


def test_side_sign_survives_overflowing_coordinates():
    q0 = np.array([[1e308, 1e308], [1e308, -1e308]])
    s = law.side_sign(q0, np.array([-1e308, 0.0]), np.array([[1e308, 0.0]]))
    assert s[:, 0].tolist() == [1.0, -1.0]
