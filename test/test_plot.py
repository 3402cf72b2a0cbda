"""The run figure (paper Figs. 3-5): a real PNG, the right panels, the right data."""
import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from formation_ros.core.simulation import simulate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def mpl():
    import matplotlib  # a declared dependency (extra "plot"): its absence is a failure

    return matplotlib


@pytest.fixture(scope="module")
def run(paper):
    return simulate(paper)


@pytest.fixture(scope="module")
def drawn(mpl, paper, run, tmp_path_factory):
    from formation_ros.plot import plot_run

    out = tmp_path_factory.mktemp("plot") / "paper.png"
    fig = plot_run(out, run.times, run.control_points, run.names, paper.law,
                   min_clearance=paper.min_clearance, title="paper scenario")
    return out, fig


def robot_lines(ax, names):
    return [ln for ln in ax.lines if ln.get_label() in names]


def horizontal_lines_at(ax, y):
    out = []
    for ln in ax.lines:
        yd = np.asarray(ln.get_ydata(), dtype=float)
        if yd.size >= 2 and np.allclose(yd, y, rtol=0, atol=1e-12):
            out.append(ln)
    return out


@pytest.mark.processes
def test_import_needs_no_matplotlib(root):
    code = "import sys, formation_ros.plot; assert 'matplotlib' not in sys.modules, 'imported matplotlib'"
    res = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_missing_matplotlib_is_a_clear_runtime_error(monkeypatch, paper, run, tmp_path):
    from formation_ros.plot import plot_run

    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # makes the import fail
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    with pytest.raises(RuntimeError, match="plot needs matplotlib: pip install matplotlib"):
        plot_run(tmp_path / "x.png", run.times, run.control_points, run.names, paper.law)
    assert not (tmp_path / "x.png").exists()


def test_paper_png_is_a_real_non_blank_landscape_image(mpl, drawn):
    import matplotlib.image as mimg

    out, _ = drawn
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    img = mimg.imread(out)
    h, w = img.shape[:2]
    assert w > 1000 and w > h > 300, img.shape
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.05  # not blank
    # coloured robot lines, not only black text on white
    assert np.count_nonzero(np.ptp(rgb, axis=-1) > 0.3) > 2000


def test_six_panels_with_titles_and_labels(drawn):
    _, fig = drawn
    axes = fig.axes
    assert len(axes) == 6
    a, b, c = axes[:3]
    assert "Trajectories" in a.get_title() and "Fig. 3" in a.get_title()
    assert "obstacle" in b.get_title() and "Fig. 4" in b.get_title()
    assert "target" in c.get_title() and "Fig. 5" in c.get_title()
    assert a.get_xlabel() == "x [m]" and a.get_ylabel() == "y [m]"
    assert b.get_xlabel() == "time [s]" and c.get_xlabel() == "time [s]"
    assert "[m]" in b.get_ylabel() and "obstacle" in b.get_ylabel()
    assert "[m]" in c.get_ylabel() and "target" in c.get_ylabel()
    assert a.get_aspect() == 1.0  # equal aspect in the plane
    assert fig.get_suptitle() == "paper scenario"
    d, e, f = axes[3:]
    assert "gaps" in d.get_title() and "[deg]" in d.get_ylabel()
    assert "nearest robot" in e.get_title() and "[m]" in e.get_ylabel()
    assert "Safety filter" in f.get_title()
    for ax in (d, e, f):
        assert ax.get_xlabel() == "time [s]"
    for ax in axes:
        assert any(gl.get_visible() for gl in ax.xaxis.get_gridlines())


def test_one_line_per_robot_with_the_runs_data(drawn, paper, run):
    _, fig = drawn
    a, b, c = fig.axes[:3]
    names = list(run.names)
    n = len(names)
    q = run.control_points
    law = paper.law
    for ax in (a, b, c):
        lines = robot_lines(ax, names)
        assert [ln.get_label() for ln in lines] == names
    # the same colour for a robot in every panel, a different one per robot
    colours = [tuple(ln.get_color()) if not isinstance(ln.get_color(), str) else ln.get_color()
               for ln in robot_lines(a, names)]
    assert len(set(colours)) == n
    for ax in (b, c):
        assert [ln.get_color() for ln in robot_lines(ax, names)] == \
            [ln.get_color() for ln in robot_lines(a, names)]
    # (a) the control-point paths themselves
    for i, ln in enumerate(robot_lines(a, names)):
        np.testing.assert_allclose(ln.get_xdata(), q[:, i, 0])
        np.testing.assert_allclose(ln.get_ydata(), q[:, i, 1])
    # (b) clearance |q - O| - r, computed here independently (one obstacle)
    O, r = law.obstacle_centers[0], law.obstacle_radii[0]
    for i, ln in enumerate(robot_lines(b, names)):
        np.testing.assert_allclose(ln.get_xdata(), run.times)
        np.testing.assert_allclose(ln.get_ydata(), np.hypot(q[:, i, 0] - O[0], q[:, i, 1] - O[1]) - r)
    # (c) distance to the target |q - C|: starts far, ends on the circle
    C = law.target
    for i, ln in enumerate(robot_lines(c, names)):
        d = np.hypot(q[:, i, 0] - C[0], q[:, i, 1] - C[1])
        np.testing.assert_allclose(ln.get_ydata(), d)
        assert d[0] > 1.0 and abs(d[-1] - law.circle_radius) < 1e-3
    # (a) legend names every robot
    legend = [t.get_text() for t in a.get_legend().get_texts()]
    assert set(names) <= set(legend)


def test_bound_and_radius_lines(drawn, paper):
    _, fig = drawn
    _, b, c = fig.axes[:3]
    assert paper.min_clearance == pytest.approx(0.20)
    bound = horizontal_lines_at(b, paper.min_clearance)
    assert len(bound) == 1
    assert bound[0].get_linestyle() == "--"
    assert bound[0].get_label() == "claimed bound 0.20 m"
    radius = horizontal_lines_at(c, paper.law.circle_radius)
    assert len(radius) == 1
    assert radius[0].get_linestyle() == "--"
    assert radius[0].get_label() == "circle radius l = 0.10 m"
    # the bound lies inside the visible range of panel (b), the radius inside (c)
    lo, hi = b.get_ylim()
    assert lo <= 0.0 < paper.min_clearance < hi
    lo, hi = c.get_ylim()
    assert lo <= 0.0 < paper.law.circle_radius < hi


def test_obstacle_and_target_circles_are_drawn(drawn, paper):
    from matplotlib.patches import Circle

    _, fig = drawn
    a = fig.axes[0]
    circles = [p for p in a.patches if isinstance(p, Circle)]
    law = paper.law
    obstacle = [p for p in circles if np.allclose(p.center, law.obstacle_centers[0])
                and p.radius == pytest.approx(law.obstacle_radii[0])]
    assert len(obstacle) == 1 and obstacle[0].get_fill() and obstacle[0].get_hatch()
    target = [p for p in circles if np.allclose(p.center, law.target)
              and p.radius == pytest.approx(law.circle_radius)]
    assert len(target) >= 1
    # the whole scene is inside the panel: starts and the obstacle
    (x0, x1), (y0, y1) = a.get_xlim(), a.get_ylim()
    q0 = paper.initial_poses[:, :2]
    assert x0 < law.target[0] - law.circle_radius and x1 > q0[:, 0].max()
    assert y0 < q0[:, 1].min() and y1 > q0[:, 1].max()
    texts = [t.get_text() for t in a.texts]
    assert any("obstacle" in t and "0.20 m" in t for t in texts)


def test_no_bound_line_when_no_claim(mpl, paper, run, tmp_path):
    from formation_ros.plot import plot_run

    fig = plot_run(tmp_path / "p.png", run.times, run.control_points, run.names, paper.law)
    b = fig.axes[1]
    assert not any(ln.get_label().startswith("claimed bound") for ln in b.lines)
    assert not horizontal_lines_at(b, paper.min_clearance)
    assert len(robot_lines(b, list(run.names))) == len(run.names)


def test_law_without_obstacles(mpl, paper, tmp_path):
    from formation_ros.plot import plot_run
    import matplotlib.image as mimg

    law = dataclasses.replace(paper.law, obstacle_centers=np.zeros((0, 2)), obstacle_radii=np.zeros(0))
    tr = simulate(paper, law=law)
    out = tmp_path / "free.png"
    fig = plot_run(out, tr.times, tr.control_points, tr.names, law, min_clearance=0.2)
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    assert mimg.imread(out).shape[1] > 1000
    a, b, c = fig.axes[:3]
    names = list(tr.names)
    assert not robot_lines(b, names)  # nothing to plot ...
    assert any("no obstacle" in t.get_text() for t in b.texts)  # ... and the panel says so
    assert len(robot_lines(a, names)) == len(robot_lines(c, names)) == len(names)
    assert len(horizontal_lines_at(c, law.circle_radius)) == 1


def test_start_points_are_marked(mpl, paper, run, tmp_path):
    from formation_ros.plot import plot_run

    starts = run.control_points[0] + 0.5
    fig = plot_run(tmp_path / "s.png", run.times, run.control_points, run.names, paper.law,
                   start_points=starts)
    a = fig.axes[0]
    marked = [np.array([ln.get_xdata()[0], ln.get_ydata()[0]]) for ln in a.lines
              if len(ln.get_xdata()) == 1]
    for s in starts:
        assert any(np.allclose(m, s) for m in marked), s


@pytest.mark.parametrize("what", ["times", "robots", "last_dim", "names", "start_points", "times_2d"])
def test_shape_mismatch_raises_value_error(mpl, paper, run, tmp_path, what):
    from formation_ros.plot import plot_run

    t, q, names, start = run.times, run.control_points, list(run.names), None
    if what == "times":
        t = t[:-1]
    elif what == "robots":
        q = q[:, :-1]
    elif what == "last_dim":
        q = np.concatenate([q, q[..., :1]], axis=-1)
    elif what == "names":
        names = names[:-1]
    elif what == "start_points":
        start = np.zeros((len(names) + 1, 2))
    elif what == "times_2d":
        t = t[:, None]
    out = tmp_path / "bad.png"
    field = {"start_points": "start_points", "times_2d": "times"}.get(what, "control_points")
    with pytest.raises(ValueError, match=f"^{field}: expected") as err:
        plot_run(out, t, q, names, paper.law, start_points=start)
    assert "\n" not in str(err.value)
    assert not out.exists()


def test_gap_and_separation_panels_hold_the_runs_data(drawn, paper, run):
    """(d) the gaps (deg) and (e) the nearest-robot distances, computed here by brute force."""
    _, fig = drawn
    d, e, f = fig.axes[3:]
    names = list(run.names)
    q = run.control_points
    dq = q - paper.law.target
    sigma = np.arctan2(dq[..., 1], dq[..., 0])
    for i, ln in enumerate(robot_lines(d, names)):
        ahead = np.min([(sigma[:, j] - sigma[:, i]) % (2 * np.pi) for j in range(len(names)) if j != i], axis=0)
        np.testing.assert_allclose(ln.get_ydata(), np.degrees(ahead), atol=1e-9)
    assert len(horizontal_lines_at(d, 60.0)) == 1  # the even gap, 360/6
    for i, ln in enumerate(robot_lines(e, names)):
        near = np.min([np.hypot(*(q[:, i] - q[:, j]).T) for j in range(len(names)) if j != i], axis=0)
        np.testing.assert_allclose(ln.get_ydata(), near)
    low = [ln for ln in e.lines if ln.get_label() == "minimum over all pairs"][0]
    assert float(np.min(low.get_ydata())) < 0.005  # the paper's law: robots 3 mm apart
    assert any("safety filter off" in t.get_text() for t in f.texts)


def test_plot_of_a_run_with_every_term(mpl, root, tmp_path):
    from formation_ros.core.metrics import filter_status_of
    from formation_ros.core.scenario import load_scenario
    from formation_ros.plot import plot_run

    sc = load_scenario(root / "config" / "spacing.yaml").with_values(**{"target_motion.velocity": [0.0, 0.02]})
    tr = simulate(sc)
    fig = plot_run(tmp_path / "all.png", tr.times, tr.control_points, tr.names, sc.law, min_clearance=0.2,
                   targets=tr.targets, min_separation=0.05, filter_status=tr.filter_status)
    a, b, c, d, e, f = fig.axes
    path = [ln for ln in a.lines if ln.get_label() == "target path"][0]
    np.testing.assert_allclose(path.get_ydata(), tr.targets[:, 1])
    for i, ln in enumerate(robot_lines(c, list(tr.names))):  # distance to the moving target
        np.testing.assert_allclose(ln.get_ydata(), np.hypot(*(tr.control_points[:, i] - tr.targets).T))
    assert len(horizontal_lines_at(e, 0.05)) == 1
    acted = [ln for ln in f.lines if ln.get_label().startswith("filter changed the command")][0]
    assert np.max(acted.get_ydata()) >= 1
    assert f"({int(np.count_nonzero(tr.filter_status == 1))} robot-steps)" in acted.get_label()
