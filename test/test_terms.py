"""The terms beyond the paper (DESIGN.md section 5), each against its theory: the slots,
vectorised = one-agent term by term, the ring-gap spacing term, the safety filter and its
exact QP, the moving target's feed-forward."""
import dataclasses
import math

import numpy as np
import pytest

from formation_ros.core import law
from formation_ros.core.law import LawParams, SafetyParams, SpacingParams, TargetMotion
from formation_ros.core.law.safety import solve_qp, solve_qp_one
from formation_ros.core.law.neighbours import pairs_within
from formation_ros.core.metrics import separations, score, score_poses
from formation_ros.core.scenario import parse_scenario
from formation_ros.core.simulation import simulate

RNG = np.random.default_rng(2017)

#: term configurations of the equivalence test: each new term alone, then all together
CONFIGS = ["paper_no_obstacle", "regulator", "spacing", "safety", "safety_obstacle_rows", "target",
           "target_no_feed_forward", "all"]


def params_for(config: str, saturate: bool) -> LawParams:
    m = int(RNG.integers(1, 4))
    p = LawParams(
        target=RNG.uniform(-0.5, 0.5, 2), circle_radius=RNG.uniform(0.3, 1.0),
        obstacle_centers=RNG.uniform(-3, 3, (m, 2)), obstacle_radii=RNG.uniform(0, 0.4, m),
        k_a=RNG.uniform(0.1, 10), k_nu=RNG.uniform(0.1, 10),
        control_point_offset=RNG.choice([-1, 1]) * RNG.uniform(0.05, 0.3),
        u_max=RNG.uniform(0.3, 1.0) if saturate else np.inf,
        v_max=RNG.uniform(0.3, 1.0) if saturate else np.inf,
        w_max=RNG.uniform(2.0, 5.0) if saturate else np.inf)
    no_obstacles = dict(obstacle_centers=np.zeros((0, 2)), obstacle_radii=np.zeros(0))
    spacing = SpacingParams(k_s=RNG.uniform(0.1, 3.0))
    safety = SafetyParams(enabled=True, distance=RNG.uniform(0.1, 0.3), gamma=RNG.uniform(1, 100),
                          sensing_radius=RNG.uniform(0.8, 1.5))
    motion = TargetMotion(velocity=tuple(RNG.uniform(-0.1, 0.1, 2)))
    if config == "paper_no_obstacle":
        return dataclasses.replace(p, **no_obstacles)
    if config == "regulator":
        return p
    if config == "spacing":
        return dataclasses.replace(p, spacing=spacing)
    if config == "safety":
        return dataclasses.replace(p, safety=safety)
    if config == "safety_obstacle_rows":
        return dataclasses.replace(p, safety=dataclasses.replace(safety, obstacles=True, obstacle_margin=0.1))
    if config == "target":
        return dataclasses.replace(p, motion=motion)
    if config == "target_no_feed_forward":
        return dataclasses.replace(p, motion=dataclasses.replace(motion, feed_forward=False))
    return dataclasses.replace(p, spacing=spacing, motion=motion,
                               safety=dataclasses.replace(safety, obstacles=True, obstacle_margin=0.1))


def random_poses(n: int, spread: float = 2.0) -> np.ndarray:
    return np.column_stack((RNG.uniform(-spread, spread, (n, 2)), RNG.uniform(-np.pi, np.pi, n)))


@pytest.mark.parametrize("saturate", [False, True])
@pytest.mark.parametrize("config", CONFIGS)
def test_one_agent_form_equals_the_vectorised_form_term_by_term(config, saturate):
    """Each agent alone, knowing the others' control points, computes what the vectorised
    law computes for it: to 1e-12, with the same safety-filter status."""
    statuses = []
    for _ in range(8):
        p = params_for(config, saturate)
        n = 40
        poses = random_poses(n)
        d = p.control_point_offset
        q = law.control_point(poses, d)
        sign = law.side_sign(q + RNG.normal(0, 0.1, q.shape), p.target, p.obstacle_centers)
        C = p.target + RNG.normal(0, 0.1, 2)
        C_dot = np.array(p.motion.velocity) if p.motion.moving else None
        v, w, st = law.control_status(poses, sign, p, C, C_dot)
        for i in range(n):
            others = [(j, q[j, 0], q[j, 1]) for j in range(n) if j != i]
            one = law.control_one_status(*poses[i], sign[i].tolist(), p, i, others, tuple(C), C_dot)
            np.testing.assert_allclose(one[:2], (v[i], w[i]), rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(one[2:4], q[i], rtol=0, atol=1e-12)
            assert one[4] == st[i]
        statuses.append(st)
    st = np.concatenate(statuses)
    if p.safety.active:  # the filter really acted, and the test covered its branches
        assert np.count_nonzero(st == law.ACTIVE) > 10
    else:
        assert not st.any()


def test_the_slots_say_which_terms_keep_theorem_1(paper):
    names = [t.name for t in law.TERMS]
    assert names == ["attractive", "regulator", "spacing", "safety", "target", "saturation"]
    assert names.index("safety") == len(names) - 3 and names[-1] == "saturation"
    tangential = {t.name for t in law.TERMS if t.tangential}
    assert tangential == {"regulator", "spacing"}
    p = paper.law
    assert [t.name for t in law.active_terms(p)] == ["attractive", "regulator", "saturation"]
    assert law.theorem_1_applies(p) == (True, [])
    assert law.theorem_1_applies(dataclasses.replace(p, spacing=SpacingParams(1.0))) == (True, [])
    assert law.theorem_1_applies(dataclasses.replace(p, safety=SafetyParams(True, 0.05))) == (False, ["safety"])
    moving = TargetMotion(velocity=(0.1, 0.0))
    assert law.theorem_1_applies(dataclasses.replace(p, motion=moving)) == (True, [])
    assert law.theorem_1_applies(dataclasses.replace(
        p, motion=dataclasses.replace(moving, feed_forward=False))) == (False, ["target"])
    for t in law.TERMS:  # every slot's keys are scenario keys
        from formation_ros.core.schema import LAW_KEYS

        assert set(t.keys) <= set(LAW_KEYS), t.name


@pytest.mark.parametrize("config", ["spacing", "target", "all"])
def test_abs_e_never_increases_with_the_terms_that_keep_theorem_1(config):
    """d|e_i|/dt <= 0 through the whole chain (relative to the moving target) with every
    term that claims to keep Theorem 1, saturated; the safety filter (in 'all') is left
    out since it does not claim it."""
    worst = -np.inf
    for _ in range(100):
        p = params_for(config, True)
        p = dataclasses.replace(p, safety=SafetyParams())
        poses = random_poses(60)
        d = p.control_point_offset
        q = law.control_point(poses, d)
        sign = law.side_sign(q, p.target, p.obstacle_centers)
        C_dot = np.array(p.motion.velocity) if p.motion.moving else None
        v, w = law.control(poses, sign, p, target_velocity=C_dot)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        qdot = np.column_stack((v * c - d * w * s, v * s + d * w * c))
        rel = qdot - (C_dot if C_dot is not None else 0.0)
        e = law.radius_error(q, p.target, p.circle_radius)
        rate = np.sign(e) * 2 * np.einsum("ij,ij->i", q - p.target, rel)
        scale = np.abs(e) * np.linalg.norm(q - p.target, axis=1) * np.linalg.norm(rel, axis=1)
        worst = max(worst, float(np.max(rate - 1e-12 * (1 + scale))))
        assert np.all(np.abs(v) <= p.v_max * (1 + 1e-12)) and np.all(np.abs(w) <= p.w_max * (1 + 1e-12))
        assert np.all(np.linalg.norm(qdot, axis=1) <= p.u_max * (1 + 1e-9))
    assert worst <= 0.0


# -- spacing -------------------------------------------------------------------------------------

def test_spacing_term_is_k_s_times_the_gap_difference():
    """On random states, the spacing slot adds exactly k_s (g+ - g-) (q - C)^perp, with the
    gaps computed here by brute force."""
    p = LawParams(target=[0.3, -0.2], circle_radius=0.5, k_a=2.0, spacing=SpacingParams(1.7))
    off = dataclasses.replace(p, spacing=SpacingParams())
    q = RNG.uniform(-2, 2, (9, 2))
    sign = np.zeros((9, 0))
    added = law.command(q, sign, p) - law.command(q, sign, off)
    dq = q - p.target
    sigma = np.arctan2(dq[:, 1], dq[:, 0])
    for i in range(9):
        ahead = min((sigma[j] - sigma[i]) % (2 * np.pi) for j in range(9) if j != i)
        behind = min((sigma[i] - sigma[j]) % (2 * np.pi) for j in range(9) if j != i)
        expected = 1.7 * (ahead - behind) * np.array([-dq[i, 1], dq[i, 0]])
        np.testing.assert_allclose(added[i], expected, rtol=1e-12, atol=1e-12)
    one = LawParams(target=[0, 0], circle_radius=1.0, spacing=SpacingParams(2.0))
    assert np.all(law.command(np.array([[2.0, 0.0]]), np.zeros((1, 0)), one)[:, 1] == 0)  # one robot: no term


def ring_scenario(n, angles, k_s=0.2, duration=40.0):
    l, d = 1.0, 0.05
    poses = {}
    for i, a in enumerate(angles):  # control point on the circle, heading along the tangent
        th = a + np.pi / 2
        poses[f"r{i}"] = [float(l * np.cos(a) - d * np.cos(th)), float(l * np.sin(a) - d * np.sin(th)), float(th)]
    return parse_scenario({
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": l, "k_a": 2.0, "k_s": k_s, "control_point_offset": d,
            "u_max": 1.0, "v_max": 1.0, "w_max": 10.0, "duration": duration, "robots": list(poses),
            "claims": {"spacing_tolerance": 0.5}}},
        "simulator": {"ros__parameters": {"initial_poses": poses}}})


@pytest.mark.parametrize("n", [3, 5, 8])
def test_gaps_converge_at_the_predicted_rate_and_robots_never_overtake(n):
    """On the circle the gaps follow g_dot = -k_s L_ring g: the slowest mode decays at
    k_s 2 (1 - cos 2 pi/N).  Measured from the simulated run (unicycles, zero-order hold)."""
    k_s = 0.2
    gaps0 = RNG.uniform(0.3, 1.0, n)
    angles = np.concatenate(([0.0], np.cumsum(gaps0 / gaps0.sum() * 2 * np.pi)[:-1]))
    sc = ring_scenario(n, angles, k_s)
    tr = simulate(sc)
    k = sc.substeps
    t, q = tr.times[::k], tr.control_points[::k]
    sigma = np.arctan2(q[..., 1], q[..., 0])
    gaps = (np.roll(sigma, -1, axis=1) - sigma) % (2 * np.pi)  # to the robot that started next
    # never overtake: no gap ever closes (it would wrap to about 2 pi)
    assert np.all(gaps > 0.5 * gaps0.min() / gaps0.sum() * 2 * np.pi) and np.all(gaps < np.pi)
    np.testing.assert_allclose(gaps.sum(axis=1), 2 * np.pi)
    dev = gaps - 2 * np.pi / n
    # the slowest mode: project the deviation on the first Fourier mode of the ring
    k1 = np.exp(-2j * np.pi * np.arange(n) / n)
    amp = np.abs(dev @ k1)
    rate = 2 * (1 - np.cos(2 * np.pi / n)) * k_s
    late = (t > 5.0) & (amp > 1e-6 * amp[0])
    slope = np.polyfit(t[late], np.log(amp[late]), 1)[0]
    assert slope == pytest.approx(-rate, rel=0.03), (slope, -rate)
    rep = score_poses(t, tr.poses[::k], tr.names, sc)
    assert rep.claims["spacing"]["pass"], rep.format_table()
    assert rep.claims["lyapunov"]["pass"]  # Theorem 1: the term is tangential
    # exact at every control instant: the held command's q_dot never increases |e_i| ...
    P, (v, w) = tr.poses[::k][:-1], tr.commands[::k][:-1].transpose(2, 0, 1)
    c, s = np.cos(P[..., 2]), np.sin(P[..., 2])
    d = sc.law.control_point_offset
    qdot = np.stack((v * c - d * w * s, v * s + d * w * c), axis=-1)
    e = np.sum(q[:-1] ** 2, axis=-1) - 1.0
    assert np.max(np.sign(e) * np.sum(q[:-1] * qdot, axis=-1)) <= 1e-15
    # ... and what |e_i| does between samples is the zero-order hold: it shrinks as dt^2
    growth = []
    for rate in (50.0, 200.0):
        fine = sc.with_values(control_rate=rate, duration=10.0)
        tf = simulate(fine)
        qf = tf.control_points[::fine.substeps]
        growth.append(np.max(np.diff(np.abs(np.sum(qf ** 2, axis=-1) - 1.0), axis=0)))
    assert growth[0] / growth[1] == pytest.approx(16.0, rel=0.1)  # h^2: 4 times the rate, 16 times less


def test_spacing_on_the_paper_scenario_keeps_theorem_1_and_gives_up_corollary_1(paper):
    sc = paper.with_values(k_s=1.0)
    tr = simulate(sc)
    k = sc.substeps
    rep = score_poses(tr.times[::k], tr.poses[::k], tr.names, sc)
    assert rep.claims["lyapunov"]["pass"] and rep.claims["spacing"]["pass"], rep.format_table()
    assert rep.gap_spread < 0.01 and rep.spacing_time < 10.0
    assert "side_of_line" not in rep.claims and "spacing term" in rep.not_claimed["side_of_line"]
    base = score_poses(*(simulate(paper).times[::k], simulate(paper).poses[::k]), tr.names, paper)
    assert base.gap_spread > 150  # the paper's law: two clusters of three
    assert min(r.min_separation for r in base.robots) < 0.005


# -- the safety filter -----------------------------------------------------------------------------

def kkt_optimal(u0, rows, u, tol=1e-9):
    """True when u is the minimiser of |u - u0|^2 over a.u <= b: feasible, and u0 - u is a
    non-negative combination of the active rows' normals."""
    a = np.array([r[:2] for r in rows])
    b = np.array([r[2] for r in rows])
    scale = 1 + np.abs(b) + np.linalg.norm(a, axis=1) * np.linalg.norm(u)
    if np.any(a @ u > b + tol * scale):
        return False
    active = np.abs(a @ u - b) <= 1e-7 * scale
    g = u0 - u
    if not active.any():
        return np.linalg.norm(g) <= 1e-9
    lam, *_ = np.linalg.lstsq(a[active].T, g, rcond=None)
    return bool(np.all(lam >= -1e-7) and np.linalg.norm(a[active].T @ lam - g) <= 1e-7 * (1 + np.linalg.norm(g)))


def test_exact_qp_meets_the_kkt_conditions_and_agrees_with_its_one_agent_form():
    solved = infeasible = 0
    for _ in range(3000):
        K = int(RNG.integers(1, 7))
        rows = [(*RNG.normal(0, 1, 2), float(RNG.normal(0, 1))) for _ in range(K)]
        u0 = RNG.normal(0, 2, 2)
        a = np.array([[r[:2] for r in rows]])
        b = np.array([[r[2] for r in rows]])
        if np.all(a[0] @ u0 <= b[0]):
            continue
        u, ok = solve_qp(u0[None], a, b, np.ones((1, K), dtype=bool))
        ux, uy, ok1 = solve_qp_one(u0[0], u0[1], rows)
        assert ok[0] == ok1
        if ok1:
            solved += 1
            np.testing.assert_allclose(u[0], (ux, uy), rtol=1e-12, atol=1e-12)
            assert kkt_optimal(u0, rows, u[0])
        else:
            infeasible += 1
            assert (ux, uy) == (0.0, 0.0)
            # really infeasible: no point of a fine grid satisfies every row
            g = np.linspace(-50, 50, 201)
            X, Y = np.meshgrid(g, g)
            pts = np.stack((X.ravel(), Y.ravel()), axis=1)
            assert not np.any(np.all(pts @ a[0].T <= b[0] + 1e-9, axis=1))
    assert solved > 1000 and infeasible > 20


def test_infeasible_filter_brakes_and_is_counted():
    """Two robots already closer than D, squeezed against an obstacle row: no safe command,
    so the robot brakes (v = w = 0) and the status says so."""
    p = LawParams(target=[0.0, 0.0], circle_radius=1.0, obstacle_centers=[[0.0, 0.5]], obstacle_radii=[0.1],
                  safety=SafetyParams(True, 0.4, 10.0, 2.0, True, 0.0))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])
    q = law.control_point(poses, p.control_point_offset)
    sign = law.side_sign(q, p.target, p.obstacle_centers)
    v, w, st = law.control_status(poses, sign, p)
    assert st[0] == law.INFEASIBLE and v[0] == 0.0 and w[0] == 0.0
    one = law.control_one_status(*poses[0], sign[0].tolist(), p, 0, [(1, *q[1]), (2, *q[2])])
    assert one[4] == law.INFEASIBLE and one[:2] == (0.0, 0.0)


def crowd(seed, n=12, D=0.2, gamma=1e3, l=0.5, k_s=1.0):
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform(-3, 3, 2)
        if all(np.hypot(*(p - x)) > D + 0.25 for x in pts):
            pts.append(p)
    poses = {f"r{i}": [float(p[0]), float(p[1]), float(rng.uniform(-np.pi, np.pi))] for i, p in enumerate(pts)}
    return parse_scenario({
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": l, "k_a": 2.0, "k_s": k_s, "control_point_offset": 0.1,
            "u_max": 1.0, "v_max": 1.0, "w_max": 20.0, "duration": 20.0, "robots": list(poses),
            "safety": {"enabled": True, "distance": D, "gamma": gamma, "sensing_radius": 1.0},
            "claims": {"min_separation": D}}},
        "simulator": {"ros__parameters": {"initial_poses": poses}}})


@pytest.mark.parametrize("k_s", [0.0, 1.0])
@pytest.mark.parametrize("gamma", [1e2, 1e4, 1e6])
def test_separation_never_below_d_when_feasible(gamma, k_s):
    """12 robots from random starts converge on a circle where they have 0.26 m each; with
    D = 0.2 m no two control points ever come closer than D, at any integration sample,
    with or without the spacing term."""
    closest, unfiltered, acted = [], [], 0
    for seed in range(4):
        sc = crowd(seed, gamma=gamma, k_s=k_s)
        tr = simulate(sc)
        assert not np.any(tr.filter_status == law.INFEASIBLE)
        acted += np.count_nonzero(tr.filter_status == law.ACTIVE)
        sep = separations(tr.control_points)[0].min()
        closest.append(sep)
        assert sep >= 0.2, (seed, sep)
        k = sc.substeps
        rep = score_poses(tr.times[::k], tr.poses[::k], tr.names, sc)
        assert rep.claims["min_separation"]["pass"], rep.format_table()
        if k_s == 0.0:
            off_law = dataclasses.replace(sc.law, safety=SafetyParams())
            unfiltered.append(separations(simulate(sc, law=off_law).control_points)[0].min())
    assert acted > 100  # the filter was put to work
    if k_s == 0.0:  # the paper's law alone bunches them: the filter is what keeps them apart
        assert min(unfiltered) < 0.05, unfiltered


def test_scenario_refuses_a_safety_distance_the_circle_cannot_hold(paper):
    from formation_ros.core.schema import ScenarioError

    room = 2 * 0.1 * math.sin(math.pi / 6)  # 0.1 m for six robots on l = 0.1 m
    paper.with_values(**{"safety.enabled": True, "safety.distance": 0.099, "safety.sensing_radius": 0.3})
    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"safety.enabled": True, "safety.distance": room, "safety.sensing_radius": 0.3})
    assert info.value.field == "safety.distance" and "2 l sin(pi/N)" in str(info.value)
    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"safety.enabled": True, "safety.distance": 0.0})
    assert info.value.field == "safety.distance"
    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"safety.enabled": True, "safety.distance": 0.05, "safety.sensing_radius": 0.05})
    assert info.value.field == "safety.sensing_radius"
    with pytest.raises(ScenarioError) as info:  # obstacle rows whose margin reaches the circle
        paper.with_values(**{"safety.enabled": True, "safety.distance": 0.05, "safety.obstacles": True,
                             "safety.obstacle_margin": 0.95})
    assert info.value.field == "safety.obstacle_margin"


def test_pairs_within_equals_brute_force():
    for n in (2, 50, 300, 2000):
        q = RNG.uniform(-10, 10, (n, 2))
        q[: n // 3] = q[0] + RNG.normal(0, 0.3, (n // 3, 2))  # a dense cluster too
        for r in (0.2, 1.0, 3.0):
            i, j = pairs_within(q, r)
            d = q[:, None] - q[None]
            d2 = d[..., 0] ** 2 + d[..., 1] ** 2
            bi, bj = np.nonzero(np.triu(d2 <= r * r, 1))
            np.testing.assert_array_equal(np.column_stack((i, j)), np.column_stack((bi, bj)))


# -- the moving target ---------------------------------------------------------------------------------

def moving_scenario(feed_forward, path=None, k_s=0.0):
    motion = {"velocity": [0.2, 0.1]} if path is None else path
    return parse_scenario({
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": 0.5, "k_a": 5.0, "k_s": k_s, "control_point_offset": 0.1,
            "u_max": 1.0, "v_max": 1.0, "w_max": 20.0, "duration": 30.0, "robots": ["a", "b", "c"],
            "target_motion": {**motion, "feed_forward": feed_forward}}},
        "simulator": {"ros__parameters": {"initial_poses": {
            "a": [2.0, 0.0, 3.0], "b": [-1.5, 1.0, 0.0], "c": [0.0, -2.0, 1.5]}}}})


def tracking_error(sc):
    tr = simulate(sc)
    dq = tr.control_points - tr.targets[:, None, :]
    err = np.abs(np.hypot(dq[..., 0], dq[..., 1]) - sc.law.circle_radius)
    k = sc.substeps
    return tr, err[tr.times >= 20.0].max(), score_poses(tr.times[::k], tr.poses[::k], tr.names, sc)


def test_moving_target_is_tracked_exactly_with_feed_forward_and_lags_without():
    tr, err_ff, rep = tracking_error(moving_scenario(True))
    np.testing.assert_allclose(tr.targets[-1], [0.2 * 30, 0.1 * 30])
    assert err_ff < 1e-9  # the relative dynamics are the paper's
    assert rep.passed and rep.claims["lyapunov"]["pass"], rep.format_table()
    _, err_lag, rep = tracking_error(moving_scenario(False))
    assert 0.02 < err_lag < 0.5  # a bounded lag: 0.073 m here
    assert not rep.claims["convergence"]["pass"]
    assert "lyapunov" not in rep.claims and "not fed forward" in rep.not_claimed["lyapunov"]


def test_waypoint_path_is_followed_and_the_robots_stay_within_their_limits():
    path = {"times": [8.0, 16.0], "x": [1.0, 1.0], "y": [0.0, 1.2]}
    sc = moving_scenario(True, path, k_s=0.5)
    C, C_dot = sc.law.target_state(np.array([0.0, 4.0, 8.0, 12.0, 16.0, 25.0]))
    np.testing.assert_allclose(C, [[0, 0], [0.5, 0], [1, 0], [1, 0.6], [1, 1.2], [1, 1.2]])
    np.testing.assert_allclose(C_dot, [[0.125, 0], [0.125, 0], [0, 0.15], [0, 0.15], [0, 0], [0, 0]])
    tr, err, rep = tracking_error(sc)
    assert err < 1e-6 and rep.passed, rep.format_table()
    assert np.max(np.abs(tr.commands[..., 0])) <= 1.0 and np.max(np.abs(tr.commands[..., 1])) <= 20.0


def test_a_target_faster_than_the_robots_is_refused(paper):
    from formation_ros.core.schema import ScenarioError

    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"target_motion.velocity": [-1.0, 0.0]})  # u_max = 1 m/s
    assert info.value.field == "target_motion.velocity" and "not below what the robots can follow" in str(info.value)
    with pytest.raises(ScenarioError) as info:  # |d| w_max = 0.05 * 20 = 1.0 m/s binds too
        paper.with_values(**{"target_motion.velocity": [0.0, 0.99]}, w_max=19.0)
    assert info.value.field == "target_motion.velocity"
    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"target_motion.times": [1.0], "target_motion.x": [-2.0], "target_motion.y": [0.0]})
    assert info.value.field == "target_motion.times[0]"
    with pytest.raises(ScenarioError) as info:
        paper.with_values(**{"target_motion.times": [2.0, 1.0], "target_motion.x": [0.0, 0.0],
                             "target_motion.y": [0.1, 0.2]})
    assert info.value.field == "target_motion.times[1]"
    with pytest.raises(ScenarioError) as info:  # the circle would sweep over the obstacle at (1.2, 0)
        paper.with_values(**{"target_motion.velocity": [0.1, 0.0]})
    assert info.value.field == "obstacles[0]" and "moving target" in str(info.value)


def test_live_target_faster_than_the_limits_is_slowed_to_fit():
    p = LawParams(target=[0, 0], circle_radius=0.5, u_max=0.5, v_max=0.5, w_max=4.0, control_point_offset=0.1,
                  motion=TargetMotion(velocity=(0.1, 0.0)))
    poses = random_poses(50)
    sign = np.zeros((50, 0))
    v, w = law.control(poses, sign, p, target_velocity=np.array([3.0, 0.0]))  # 3 m/s, limits 0.4 m/s
    assert np.all(np.abs(v) <= 0.5) and np.all(np.abs(w) <= 4.0)
