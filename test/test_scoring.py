"""Scoring at scale and at the edges: the separations sweep equals every pair's distance,
10 000 robots score in bounded time, and table cells keep their width whatever the value."""
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from formation_ros.core.law import control_point
from formation_ros.core.metrics import NAME_WIDTH, NUMBER_WIDTH, PAIRS_MAX, RobotScore, Report, _nearest, score, separations


def every_pair(q):
    """The quadratic reference: every pair's hypot, the nearest (first index on ties)."""
    n = q.shape[1]
    d = q[:, :, None, :] - q[:, None, :, :]
    r = np.hypot(d[..., 0], d[..., 1])
    r[:, np.arange(n), np.arange(n)] = np.inf
    who = np.argmin(r, axis=2)
    return np.take_along_axis(r, who[..., None], axis=2)[..., 0], who


coordinate = st.one_of(st.integers(-3, 3).map(float),  # ties and points stacked on lines
                       st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, allow_subnormal=True))


@settings(max_examples=200, deadline=None)
@given(arrays(float, st.tuples(st.integers(1, 3), st.integers(2, 40), st.just(2)), elements=coordinate))
def test_the_sweep_equals_every_pair_exactly(q):
    ref, ref_who = every_pair(q)
    for t in range(len(q)):  # the sweep itself (separations takes every pair below PAIRS_MAX robots)
        dist, who = _nearest(q[t])
        assert np.array_equal(dist, ref[t]) and np.array_equal(who, ref_who[t])
    dist, who = separations(q)
    assert np.array_equal(dist, ref) and np.array_equal(who, ref_who)


@pytest.mark.parametrize("shape", ["uniform", "circle", "line", "cross", "cluster and outlier"])
def test_the_sweep_equals_every_pair_on_shapes_robots_take(shape):
    rng = np.random.default_rng(7)
    n = 600
    assert n > PAIRS_MAX  # separations sweeps these
    th = rng.uniform(0, 2 * np.pi, n)
    p = {"uniform": rng.uniform(-5, 5, (n, 2)), "circle": 0.1 * np.c_[np.cos(th), np.sin(th)],
         "line": np.c_[np.full(n, 3.0), rng.uniform(-1, 1, n)],
         "cross": np.r_[np.c_[np.zeros(n // 2), np.linspace(-1, 1, n // 2)], np.c_[np.linspace(-1, 1, n // 2), np.zeros(n // 2)]],
         "cluster and outlier": np.r_[rng.normal(size=(n - 1, 2)) * 1e-3, [[1e3, 1e3]]]}[shape]
    dist, who = separations(p[None])
    ref, ref_who = every_pair(p[None])
    assert np.array_equal(dist, ref) and np.array_equal(who, ref_who)


def test_a_sample_with_a_non_finite_point_has_no_separation():
    q = np.array([[[0.0, 0.0], [1.0, 0.0], [np.nan, 0.0]], [[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]])
    dist, who = separations(q)
    assert np.isnan(dist[0]).all() and (who[0] == -1).all()
    assert dist[1].tolist() == [1.0, 1.0, 2.0] and who[1].tolist() == [1, 0, 1]


def test_ten_thousand_robots_score_in_bounded_time_with_progress(paper):
    """Before: every pair at every sample, 4.3 s and 3.7 GB a sample here (90 min for the
    25 s run).  Now each of these samples takes milliseconds."""
    rng = np.random.default_rng(3)
    T, n = 20, 10_000
    start = np.c_[rng.uniform(2, 12, n), rng.uniform(-5, 5, n)]
    s = np.linspace(0, 1, T)[:, None, None]
    th = rng.uniform(0, 2 * np.pi, n)
    q = (1 - s) * start + s * 0.1 * np.c_[np.cos(th), np.sin(th)]  # from a field to the circle
    seen = []
    t0 = time.process_time()
    rep = score(np.arange(T) * 0.02, q, [f"r{i}" for i in range(n)], paper.law, 0.2, progress=lambda d, t: seen.append(d))
    took = time.process_time() - t0
    assert took < 20.0, took  # measured: about 2 s
    assert seen[-1] == T and seen == sorted(seen)
    assert len(rep.robots) == n and all(math.isfinite(r.min_separation) for r in rep.robots)


@pytest.mark.parametrize("value", [1e308, -1e308, 1.7976931348623157e308, 1e20, 5e-324])
def test_every_table_cell_keeps_its_width_whatever_the_value(value):
    long = "robot_" + "x" * 300
    robots = tuple(RobotScore(name, (value,), value, value, 0, True, min_separation=value, nearest="a")
                   for name in ("a", long))
    rep = Report(robots, claims={}, final_gaps=(value, value))
    lines = rep.format_table().splitlines()
    assert len(lines[2]) == len(lines[0]) == len(lines[3]), lines[:4]  # the columns line up
    assert len(lines[0]) < 12 + NAME_WIDTH + 5 * 24 and lines[3].startswith("robot_xxx") and "~" in lines[3]
    for line in lines[2:4]:
        for cell in line.split()[1:]:
            assert len(cell) <= NUMBER_WIDTH, cell


def test_claim_lines_keep_huge_figures_short(paper):
    law = paper.law
    q = np.full((3, 2, 2), 1e300)
    q[:, 1, 0] = -1e300
    text = score(np.arange(3) * 0.02, q, ["a", "b"], law, 1e308, min_separation=1e308).format_table()
    words = [w for w in text.split() if not set(w) <= {"-"}]
    assert max(len(w) for w in words) <= 40, max(words, key=len)
    assert "1.000e+308" in text


def test_scoring_a_real_run_is_unchanged_by_the_sweep(paper):
    from formation_ros.core.simulation import simulate

    tr = simulate(paper)
    q = control_point(tr.poses[::4], paper.law.control_point_offset)
    dist, who = separations(q)
    ref, ref_who = every_pair(q)
    assert np.array_equal(dist, ref) and np.array_equal(who, ref_who)


def side_changes_by_robot(q, target, centers):
    """The reference: each robot's nonzero sides in order, their sign changes counted."""
    total = np.zeros(q.shape[1], dtype=int)
    for o in centers:
        to_o = o - target
        side = np.sign(to_o[0] * (q[..., 1] - target[1]) - to_o[1] * (q[..., 0] - target[0]))
        for i in range(q.shape[1]):
            s = side[:, i][side[:, i] != 0]
            total[i] += int(np.count_nonzero(s[1:] != s[:-1]))
    return total


@settings(max_examples=100, deadline=None)
@given(arrays(float, st.tuples(st.integers(1, 12), st.integers(1, 5), st.just(2)), elements=st.integers(-2, 2).map(float)),
       arrays(float, st.tuples(st.integers(1, 3), st.just(2)), elements=st.integers(-2, 2).map(float)))
def test_side_changes_count_as_robot_by_robot(q, centers):
    from formation_ros.core.metrics import _side_changes

    target = np.array([0.5, 0.0])
    assert np.array_equal(_side_changes(q, target, centers), side_changes_by_robot(q, target, centers))


def test_many_obstacles_score_in_time_linear_in_their_count(paper):
    import dataclasses

    rng = np.random.default_rng(5)
    m = 2000
    law = dataclasses.replace(paper.law, obstacle_centers=rng.uniform(5, 50, (m, 2)), obstacle_radii=np.full(m, 0.1))
    q = rng.uniform(-1, 1, (100, 50, 2))
    t0 = time.process_time()
    rep = score(np.arange(100) * 0.02, q, [f"r{i}" for i in range(50)], law, 0.2)
    assert time.process_time() - t0 < 20.0  # measured: about 1 s
    assert all(len(r.clearances) == m for r in rep.robots)
