"""Hostile input, table-driven (issue 11): bad scenarios, options, bags and node arguments,
with the neighbours of each case (other encodings of the same value, other limits, other
commands taking the same option).  Each one is refused with exactly one line naming the
field (or option) and the reason, with the exit code of the README's table, and no
traceback; or it is handled correctly and the scores say what happened.

The command line is called in this process (``formation_ros.cli.main``): what is checked
is the code and the line it prints, as a user sees them; node executables are their
``main(args)``, which is what ``ros2 run`` calls.
"""
from __future__ import annotations

import copy
import math
import os

import numpy as np
import pytest
import yaml

from formation_ros import cli
from formation_ros.core.scenario import load_scenario, parse_scenario
from formation_ros.core.schema import ScenarioError

PAPER = os.path.join(os.path.dirname(__file__), "..", "config", "paper.yaml")


def run_cli(capsys, *args) -> tuple[int, str, str]:
    """``formation-ros ARGS`` in this process: (exit code, stdout, stderr)."""
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as exit_:  # argparse
        code = exit_.code
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith(("run:", "starting nodes"))]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def paper_doc():
    with open(PAPER) as f:
        return yaml.safe_load(f)


# -- bad scenarios ---------------------------------------------------------------------------
# (id, edit of the paper's file text or of its parsed document, field, words of the reason)

def shared(**kw):
    def edit(doc):
        doc["/**"]["ros__parameters"].update(kw)
    return edit


def sim(**kw):
    def edit(doc):
        doc["simulator"]["ros__parameters"].update(kw)
    return edit


def rec(**kw):
    def edit(doc):
        doc["recorder"] = {"ros__parameters": kw}
    return edit


def text(old, new):
    def edit(t):
        assert old in t, old
        return t.replace(old, new)
    edit.is_text = True
    return edit


def rename(name):
    """robot_0 renamed ``name`` (the robot list and its pose)."""
    def edit(doc):
        p = doc["/**"]["ros__parameters"]
        p["robots"] = [name if r == "robot_0" else r for r in p["robots"]]
        poses = doc["simulator"]["ros__parameters"]["initial_poses"]
        poses[name] = poses.pop("robot_0")
    return edit


SCENARIOS = [
    # duration: zero control steps, and its encodings and neighbours
    ("duration shorter than one period", shared(duration=0.01), "duration", "at least one control period"),
    ("duration half a period", shared(duration=0.011), "duration", "at least one control period"),
    ("control_rate so low the run has no step", shared(control_rate=0.01), "duration", "at least one control period"),
    ("duration written inf", text("duration: 25.0 ", "duration: inf "), "duration", "must be finite (got inf)"),
    ("duration written .nan", text("duration: 25.0 ", "duration: .nan "), "duration", "must be finite"),
    ("duration written -1e3", text("duration: 25.0 ", "duration: -1e3 "), "duration", "must be > 0"),
    ("duration an integer", text("duration: 25.0 ", "duration: 25 "), "duration", "floating-point"),
    ("duration a boolean", shared(duration=True), "duration", "must be a number"),
    ("duration a list", shared(duration=[25.0]), "duration", "must be a number"),
    ("duration a string", shared(duration="long"), "duration", "must be a number"),
    # the simulator section: every error names simulator.<key>, like its rules do
    ("simulation_rate not > 0", sim(simulation_rate=0.0), "simulator.simulation_rate", "must be > 0"),
    ("simulation_rate an integer", sim(simulation_rate=200), "simulator.simulation_rate", "floating-point"),
    ("simulation_rate not a multiple", sim(simulation_rate=75.0), "simulator.simulation_rate", "integer multiple"),
    ("simulation_rate written inf", text("simulation_rate: 200.0 ", "simulation_rate: inf "),
     "simulator.simulation_rate", "must be finite"),
    ("step_timeout negative", sim(step_timeout=-1.0), "simulator.step_timeout", "must be > 0"),
    ("unknown simulator key", sim(bogus=1.0), "simulator.bogus", "unknown key"),
    ("a pose with a string", sim(initial_poses={**paper_doc()["simulator"]["ros__parameters"]["initial_poses"],
                                                "robot_0": [1.0, "a", 0.0]}),
     "simulator.initial_poses.robot_0[1]", "must be a number"),
    ("a pose with 2 numbers", sim(initial_poses={**paper_doc()["simulator"]["ros__parameters"]["initial_poses"],
                                                 "robot_0": [1.0, 2.0]}),
     "simulator.initial_poses.robot_0", "must have 3 numbers"),
    ("trajectory_file a number", sim(trajectory_file=5), "simulator.trajectory_file", "must be a string"),
    ("wait_for_recorder a string", sim(wait_for_recorder="yes"), "simulator.wait_for_recorder", "true or false"),
    ("min_odom_subscribers 0", sim(min_odom_subscribers=0), "simulator.min_odom_subscribers", "must be >= 1"),
    # the robots' own limits (simulator v_max, w_max)
    ("robot v_max 0", sim(v_max=0.0), "simulator.v_max", "must be > 0"),
    ("robot w_max negative", sim(w_max=-2.0), "simulator.w_max", "must be > 0"),
    ("robot v_max nan", sim(v_max=float("nan")), "simulator.v_max", "must be finite"),
    ("robot v_max an integer", sim(v_max=1), "simulator.v_max", "floating-point"),
    # the recorder section
    ("chunk_size 0", rec(chunk_size=0), "recorder.chunk_size", "must be > 0"),
    ("chunk_size a float", rec(chunk_size=1.5), "recorder.chunk_size", "must be an integer"),
    ("compression bogus", rec(compression="gzip"), "recorder.compression", "zstd, lz4 or none"),
    ("topic_pattern not a regex", rec(topic_pattern="(["), "recorder.topic_pattern", "regular expression"),
    ("flush_period inf", rec(flush_period=float("inf")), "recorder.flush_period", "must be finite"),
    # the law's limits written other ways
    ("u_max written 0e0", text("u_max: 1.0 ", "u_max: 0e0 "), "u_max", "must be > 0"),
    ("k_a written -inf", text("k_a: 20.0 ", "k_a: -.inf "), "k_a", "must be finite"),
    ("domain_id 300", shared(domain_id=300), "domain_id", "from 0 to 232"),
    ("domain_id -5", shared(domain_id=-5), "domain_id", "from 0 to 232"),
    ("domain_id a float", shared(domain_id=3.0), "domain_id", "must be an integer"),
    # numbers past what a run can count or a ROS parameter can hold (issue 17)
    ("duration 1e308", text("duration: 25.0 ", "duration: 1e308 "), "duration", "more than a run counts"),
    ("duration 1.0e+200", text("duration: 25.0 ", "duration: 1.0e+200 "),
     "duration", "more than a run counts"),
    ("simulation_rate 1e308", sim(simulation_rate=1e308), "simulator.simulation_rate", "integer multiple"),
    ("domain_id beyond 64 bits", shared(domain_id=2 ** 70), "domain_id", "64-bit integer"),
    ("a QoS depth beyond 64 bits", shared(**{"qos": {"odom": {"depth": -2 ** 64}}}), "qos.odom.depth", "64-bit"),
    ("a QoS depth past what rclpy takes", shared(**{"qos": {"odom": {"depth": 10 ** 12}}}), "qos.odom.depth",
     "must be at most 10000"),
    ("trail_length beyond 64 bits", shared(trail_length=10 ** 30), "trail_length", "64-bit"),
    # names, by ROS's rules and length limits (issue 17)
    ("a 300-character robot name", rename("r" * 300), "robots", "more than the 255 of a ROS node name"),
    ("a 230-character robot name", rename("r" * 230), "robots",
     "/obstacle_clearance is 250 characters, more than the 247 of a ROS topic name"),
    ("a robot name with a dash", rename("robot-0"), "robots", "not '-'"),
    ("a robot name starting with a digit", rename("0robot"), "robots", "must not start with a digit"),
    ("a robot name with a slash", rename("a/b"), "robots", "not '/'"),
    ("world_pose_topic with //", shared(world_pose_topic="/mocap//{robot}"), "world_pose_topic",
     "must not contain repeated '/'"),
    ("world_pose_topic too long", shared(world_pose_topic="/" + "m" * 240 + "/{robot}"), "world_pose_topic",
     "more than the 247 of a ROS topic name"),
    ("target_pose_topic an unknown substitution", shared(target_pose_topic="/{where}/pose"), "target_pose_topic",
     "unknown substitution {where}"),
    ("target_twist_topic a token with a digit", shared(target_twist_topic="/target/1twist"), "target_twist_topic",
     "token that starts with a digit"),
    # YAML that is not a ROS 2 parameters file, or that would blow up (issue 17)
    ("a key given twice", text("k_a: 20.0 ", "k_a: 20.0\n    k_a: 0.5 "), "k_a",
     "is given twice (lines 13 and 14)"),
    ("a simulator key given twice",
     text("simulation_rate: 200.0", "simulation_rate: 200.0\n    simulation_rate: 100.0"),
     "simulator.simulation_rate", "is given twice"),
    ("a dotted key also given nested", text("k_a: 20.0 ", "obstacles.x: [2.0]\n    k_a: 20.0 "), "obstacles.x",
     "is given twice"),
    ("a section given twice", text("simulator:\n", "simulator:\n  ros__parameters: {}\nsimulator:\n"),
     "simulator", "is given twice (lines"),
]


@pytest.mark.parametrize("case,edit,field,reason", SCENARIOS, ids=[c[0] for c in SCENARIOS])
def test_bad_scenario_is_one_line_naming_the_field(case, edit, field, reason, tmp_path, capsys):
    with open(PAPER) as f:
        raw = f.read()
    if getattr(edit, "is_text", False):
        raw = edit(raw)
    else:
        doc = yaml.safe_load(raw)
        edit(doc)
        raw = yaml.safe_dump(doc, sort_keys=False)
    path = tmp_path / "bad.yaml"
    path.write_text(raw)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field == field, str(info.value)
    assert reason in str(info.value) and "\n" not in str(info.value)
    for command in ("simulate", "run"):  # the same line from both commands, blamed on the file
        code, out, err = run_cli(capsys, command, path, "-q")
        assert code == 2 and out == ""
        assert one_line(err) == f"formation-ros: error: {path}: {info.value}"


def test_number_encodings_read_as_ros_2_reads_them(tmp_path):
    """rcl reads 1e9, 1.0e9, inf and nan as doubles; PyYAML's YAML 1.1 as strings: the
    validator reads them as ROS 2 does, so a file means the same to simulate and the nodes."""
    from formation_ros.core.scenario import yaml_load

    assert yaml_load("a: 1e9\nb: 2.5E-3\nc: -Infinity\nd: 25\ne: 1e\nf: .inf") == \
        {"a": 1e9, "b": 2.5e-3, "c": -math.inf, "d": 25, "e": "1e", "f": math.inf}
    raw = open(PAPER).read().replace("duration: 25.0 ", "duration: 2.5e1 ")
    (tmp_path / "s.yaml").write_text(raw)
    assert load_scenario(tmp_path / "s.yaml").duration == 25.0


@pytest.mark.parametrize("content,reason", [
    (b"\xff\xfe\x00binary", "not a text file"),
    (b"/**:\n  ros__parameters: [\n", "not valid YAML"),
    (b"", "must be a ROS 2 parameters file"),
    (b"- a\n- b\n", "must be a ROS 2 parameters file"),
])
def test_scenario_files_that_are_not_parameters_files(tmp_path, capsys, content, reason):
    path = tmp_path / "x.yaml"
    path.write_bytes(content)
    code, out, err = run_cli(capsys, "simulate", path)
    assert code == 2 and reason in one_line(err)


def alias_bomb(path):
    """2 KB of nested maps inside ros__parameters that expand past 600 MB if built."""
    lines = ["/**:", "  ros__parameters:", "    m0: &m0 {" + ", ".join(f"k{j}: 1.0" for j in range(10)) + "}"]
    lines += [f"    m{i}: &m{i} {{" + ", ".join(f"k{j}: *m{i - 1}" for j in range(10)) + "}" for i in range(1, 9)]
    path.write_text("\n".join(lines) + "\n")
    assert path.stat().st_size < 2500
    return path


def obstacles(count):
    """The paper's scenario with ``count`` obstacles far from everything, on a line (a
    generator, writing the lists as flow sequences: 200 000 of them fit in 4 MiB)."""
    def make(path):
        raw = open(PAPER).read()
        start = raw.index("    obstacles:")
        end = raw.index("\n", raw.index("radius:", start))
        xs = ", ".join(f"{50 + j % 100}.0" for j in range(count))
        path.write_text(raw[:start] + f"    obstacles:\n      x: [{xs}]\n      y: [{', '.join(['50.0'] * count)}]\n"
                        f"      radius: [{', '.join(['0.0'] * count)}]" + raw[end:])
        return path
    return make


def fifo(path):
    os.mkfifo(path)
    return path


def huge(path):
    with open(path, "wb") as f:
        f.write(open(PAPER, "rb").read())
        f.seek(64 << 20)  # sparse: 64 MB long, no disk taken
        f.write(b"\n")
    return path


#: (case, how the file is made, words of the line): each finishes within seconds.
FILES = [
    ("alias bomb", alias_bomb, "line 4: an alias (*m0): a ROS 2 parameters file has none"),
    ("merge key", lambda p: (p.write_text(open(PAPER).read().replace("k_a: 20.0", "<<: {k_a: 20.0}")), p)[1],
     "a merge key (<<)"),
    ("a key that is a list", lambda p: (p.write_text(open(PAPER).read().replace("k_a: 20.0", "? [k_a]\n    : 20.0")),
                                        p)[1], "a key must be a name"),
    ("nested 10 000 deep", lambda p: (p.write_text(open(PAPER).read() + "    x: " + "[" * 10000 + "]" * 10000),
                                      p)[1], "nest"),
    ("/dev/zero", lambda p: "/dev/zero", "/dev/zero: is not a regular file"),
    ("a FIFO nobody writes", fifo, "is not a regular file"),
    ("a directory", lambda p: (p.mkdir(), p)[1], "is not a regular file"),
    ("a 64 MB file", huge, "is more than the 4194304 bytes a scenario may take"),
    ("200 000 obstacles", obstacles(200_000), "obstacles.x: has more than the 100000 entries a list may hold"),
    ("1001 obstacles", obstacles(1001), "obstacles: 1001 obstacles is more than the 1000 a scenario may hold"),
]


@pytest.mark.parametrize("case,make,words", FILES, ids=[c[0] for c in FILES])
def test_scenario_files_that_would_hang_or_exhaust_memory_are_refused_at_once(case, make, words, tmp_path,
                                                                                capsys):
    import time

    path = make(tmp_path / "x.yaml")
    for command in ("simulate", "run"):
        t0 = time.monotonic()
        code, out, err = run_cli(capsys, command, path, "-q")
        took = time.monotonic() - t0
        assert code == 2 and words in one_line(err), err
        assert took < 10.0, f"{case}: {command} took {took:.1f} s to refuse"


def test_a_thousand_obstacles_run_quickly(tmp_path, capsys):
    """The limit is a size every path that touches obstacles handles fast: checked, the
    law over them every step, the scores."""
    import time

    path = obstacles(1000)(tmp_path / "x.yaml")
    path.write_text(path.read_text().replace("duration: 25.0", "duration: 2.0"))
    t0 = time.monotonic()
    code, out, err = run_cli(capsys, "simulate", path, "-q")
    assert code == 0, err
    assert "PASS  obstacle avoidance" in out and time.monotonic() - t0 < 30.0


def test_scenarios_that_run_and_say_what_happened(capsys, tmp_path):
    """Finite but extreme: nothing refused, nothing non-finite, and the scores true."""
    doc = paper_doc()
    doc["/**"]["ros__parameters"]["target"] = [1e200, 0.0]  # e overflows in the plain formulas
    sc = parse_scenario(doc)
    from formation_ros.core.metrics import score_poses
    from formation_ros.core.simulation import simulate

    tr = simulate(sc)
    assert np.isfinite(tr.poses).all()
    speed = np.hypot(*np.diff(tr.poses[..., :2], axis=0).transpose(2, 0, 1)) * sc.simulation_rate
    assert speed.max() > 0.99 * sc.law.v_max  # they drive towards the target, at full speed
    rep = score_poses(tr.times[::sc.substeps], tr.poses[::sc.substeps], tr.names, sc)
    assert not rep.claims["convergence"]["pass"] and all(r.convergence_time is None for r in rep.robots)
    assert "nan" not in rep.format_table()
    # a gain so large that the plain command overflows: the robots still move, within the limits
    doc = paper_doc()
    doc["/**"]["ros__parameters"]["k_a"] = 1e300
    sc = parse_scenario(doc)
    tr = simulate(sc)
    assert np.isfinite(tr.commands).all()
    assert np.abs(tr.commands[..., 0]).max() == pytest.approx(sc.law.v_max)
    assert np.abs(tr.commands[..., 1]).max() <= sc.law.w_max * (1 + 1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_claim_on_a_non_finite_figure_fails_with_the_reason(bad):
    """A trajectory that is not finite from some sample on (what a robot beyond the float
    range, or a damaged log, gives): every claim is FAIL and says why; the table and the
    JSON say non-finite, never nan or a time of convergence."""
    import json

    from formation_ros.core.law import LawParams
    from formation_ros.core.metrics import score

    law = LawParams(target=[0, 0], circle_radius=1.0, obstacle_centers=[[3.0, 0.0]], obstacle_radii=[0.5])
    t = np.linspace(0, 3, 4)
    a = np.array([[2.0, 1.0], [1.5, 0.5], [bad, 0.5], [1.0, 0.0]])
    b = np.array([[3.0, 0.7], [2.0, 0.5], [1.0, 0.0005], [1.0, 0.0004]])
    rep = score(t, np.stack([a, b], axis=1), ["a", "b"], law, 0.1, 1e-3)
    assert not rep.passed and all(not c["pass"] and c["nonfinite"] == ["a"] for c in rep.claims.values())
    table = rep.format_table()
    assert table.count("trajectory not finite from t = 2.00 s") == 4, table
    assert "non-finite trajectory: a from t = 2.00 s" in table and "nan" not in table.replace("non-finite", "")
    assert rep.robots[0].nonfinite_at == 2.0 and not rep.robots[0].finite and rep.robots[1].finite
    out = json.loads(json.dumps(rep.to_dict()))  # valid JSON: no NaN
    assert out["robots"][0]["finite"] is False and out["robots"][0]["nonfinite_at"] == 2.0
    # a trajectory finite but past the range of |e| = |rho^2 - l^2|: compared scaled, no claim lost
    far = np.array([[1e200, 0.0], [1e200 - 1e190, 0.0], [9e199, 0.0], [8e199, 0.0]])
    rep = score(t, far[:, None, :], ["far"], law, 0.0, 1e-3)
    assert rep.claims["lyapunov"]["pass"] and not rep.claims["convergence"]["pass"]
    assert rep.robots[0].finite
    back = far[::-1].copy()
    assert not score(t, back[:, None, :], ["far"], law, 0.0, 1e-3).claims["lyapunov"]["pass"]


@pytest.mark.parametrize("field,edit", [
    ("duration", text("duration: 25.0 ", "duration: 1.0e+9 ")),
    ("simulator.simulation_rate", text("simulation_rate: 200.0 ", "simulation_rate: 5.0e+7 ")),
])
def test_runs_that_do_not_fit_in_memory_are_refused_before_allocating(tmp_path, capsys, field, edit):
    path = tmp_path / "big.yaml"
    path.write_text(edit(open(PAPER).read()))
    code, out, err = run_cli(capsys, "simulate", path, "-q")
    line = one_line(err)
    assert code == 2 and f"{path}: {field}: simulate:" in line and "of memory, more than the" in line, line
    code, out, err = run_cli(capsys, "run", path, "-q")  # the simulator node's logs: refused too
    line = one_line(err)
    assert code == 2 and "run: the simulator's logs" in line and "of memory" in line, line


def test_more_robots_than_run_handles_are_refused_and_pointed_to_simulate(tmp_path, capsys):
    from formation_ros.runner import MAX_ROBOTS

    for layout, extra in (("in_process", ()), ("processes", ("--processes",))):
        n = MAX_ROBOTS[layout] + 1
        doc = paper_doc()
        names = [f"r{i}" for i in range(n)]
        doc["/**"]["ros__parameters"]["robots"] = names
        doc["simulator"]["ros__parameters"]["initial_poses"] = {
            r: [3.0 * math.cos(0.1 + i / n), 3.0 * math.sin(0.1 + i / n), 0.0] for i, r in enumerate(names)}
        path = tmp_path / f"many_{layout}.yaml"
        path.write_text(yaml.safe_dump(doc))
        code, out, err = run_cli(capsys, "run", path, "-q", *extra)
        line = one_line(err)
        assert code == 2 and f"robots: {n} robots is more than run handles" in line
        assert "formation-ros simulate" in line


# -- bad options: every command that takes them ----------------------------------------------

OPTIONS = [
    (("run", PAPER, "--duration", "inf"), "--duration: must be finite (got inf)"),
    (("run", PAPER, "--duration", "nan"), "--duration: must be finite"),
    (("run", PAPER, "--duration", "1e400"), "--duration: must be finite"),
    (("run", PAPER, "--duration", "0"), "--duration: must be > 0"),
    (("run", PAPER, "--duration", "-1"), "--duration: must be > 0"),
    (("run", PAPER, "--duration", "0.001"), "--duration: must be at least one control period"),
    (("run", PAPER, "--duration", "soon"), "argument --duration: invalid float value"),
    (("run", PAPER, "--domain", "-5"), "--domain: must be a ROS domain id from 0 to 232 (got -5)"),
    (("run", PAPER, "--domain", "300"), "--domain: must be a ROS domain id from 0 to 232 (got 300)"),
    (("run", PAPER, "--processes", "--domain", "233"), "--domain: must be a ROS domain id"),
    (("run", PAPER, "--domain", "1.5"), "argument --domain: invalid int value"),
    (("run", PAPER, "--mode", "fast"), "argument --mode: invalid choice"),
    (("run", PAPER, "--executor", "multi"), "argument --executor: invalid choice"),
    (("run", PAPER, "--bag", "/nonexistent_dir/x.mcap"), "--bag: cannot write /nonexistent_dir/x.mcap"),
    (("run", PAPER, "--processes", "--bag", "/nonexistent_dir/x.mcap"), "--bag: cannot write"),
    (("run", PAPER, "--bag", "/"), "--bag: / is a directory"),
    (("replay", "BAG", "--domain", "-5"), "--domain: must be a ROS domain id from 0 to 232 (got -5)"),
    (("replay", "BAG", "--domain", "300"), "--domain: must be a ROS domain id from 0 to 232 (got 300)"),
    (("replay", "BAG", "--clock-rate", "0"), "--clock-rate: must be > 0 (got 0.0)"),
    (("replay", "BAG", "--clock-rate", "-5"), "--clock-rate: must be > 0 (got -5.0)"),
    (("replay", "BAG", "--clock-rate", "inf"), "--clock-rate: must be finite"),
    (("replay", "BAG", "--rate", "0"), "--rate: must be > 0"),
    (("replay", "BAG", "--rate", "nan"), "--rate: must be finite"),
    (("replay", "BAG", "--rate", "-2"), "--rate: must be > 0"),
    (("replay", "BAG", "--wait", "-3"), "--wait: must be >= 0 (got -3.0)"),
    (("replay", "BAG", "--wait", "inf"), "--wait: must be finite"),
    (("replay", "BAG", "--topics", "/nope"), "topics: not in the bag: /nope"),
    (("simulate", PAPER, "--seed", "-1"), "--seed: must be >= 0 (got -1)"),
    (("simulate", PAPER, "--seed", str(2 ** 64)), "--seed: must fit in a 64-bit integer"),
    (("simulate", PAPER, "--seed", "1.5"), "argument --seed: invalid int value"),
    (("margin", PAPER, "--seed", "-1"), "--seed: must be >= 0"),
    (("run", PAPER, "--seed", "-1"), "--seed: must be >= 0"),
    (("run", PAPER, "--duration", "1e308"), "--duration: is inf control steps"),
    (("run", PAPER, "--duration", "1e200"), "--duration: is 5e+201 control steps"),
    (("run", PAPER, "--static-peers", "garbage"), "--static-peers: 'garbage' is not an IPv4 address nor a host name"),
    (("run", PAPER, "--static-peers", "::1"), "--static-peers: '::1'"),
    (("run", PAPER, "--static-peers", "10.0.0.1;10.0.0.2"), "is not one address"),
    (("run", PAPER, "--static-peers", ""), "is not one address"),
    (("run", PAPER, "--processes", "--static-peers", "garbage"), "--static-peers: 'garbage'"),
    (("replay", "BAG", "--rate", "1e308"), "--rate: must be at most 1000"),
    (("replay", "BAG", "--clock-rate", "1e9"), "--clock-rate: must be at most 1000 Hz"),
    (("animate", "BAG", "-o", "x.gif", "--fps", "1e6"), "--fps: must be from 0.01 to 100"),
    (("animate", "BAG", "-o", "x.gif", "--fps", "1e-9"), "--fps: must be from 0.01 to 100"),
    (("animate", "BAG", "-o", "x.gif", "--fps", "0"), "--fps: must be > 0"),
    (("animate", "BAG", "-o", "x.gif", "--size", "100000"), "--size: must be from 64 to 4096"),
    (("animate", "BAG", "-o", "x.gif", "--size", "-5"), "--size: must be from 64 to 4096"),
    (("animate", "BAG", "-o", "x.gif", "--speed", "nan"), "--speed: must be finite"),
    (("animate", "BAG", "-o", "x.avi"), "the format is chosen by the extension: .gif or .mp4"),
    (("animate", "BAG", "-o", "/nonexistent_dir/x.gif"), "-o: cannot write /nonexistent_dir/x.gif"),
    (("plot", "BAG", "-o", "a.txt"), "-o: a.txt: the format is chosen by the extension, one of"),
    (("plot", "BAG", "-o", "noextension"), "the format is chosen by the extension"),
    (("plot", "BAG", "-o", "/nonexistent_dir/x.png"), "-o: cannot write /nonexistent_dir/x.png"),
    (("simulate",), "the following arguments are required: scenario"),
    (("bogus",), "argument COMMAND: invalid choice"),
    (("plot", "BAG"), "the following arguments are required: -o/--output"),
]


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    """A finished formation recording without ROS: the paper's scenario and some odometry."""
    from formation_ros.recording.bag import BagWriter

    path = tmp_path_factory.mktemp("bags") / "small.mcap"
    w = BagWriter(path)
    w.attach("scenario.yaml", open(PAPER, "rb").read(), "application/yaml", 0)
    w.add_channel("/robot_0/cmd_vel", "geometry_msgs/msg/Twist")
    w.write("/robot_0/cmd_vel", bytes(4 + 48), 1, 1)
    w.close()
    return path


@pytest.mark.parametrize("args,line", OPTIONS, ids=[" ".join(a[1:] if a[0] != "run" else a[2:]) or a[0]
                                                   for a, _ in OPTIONS])
def test_bad_option_is_one_line_naming_the_option(args, line, small_bag, capsys, monkeypatch, domain_id):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    args = [small_bag if a == "BAG" else a for a in args]
    code, out, err = run_cli(capsys, *args)
    got = one_line(err)
    assert code == 2 and line in got, got
    assert not got.startswith(f"formation-ros: error: {PAPER}"), "an option error blamed on the scenario file"


@pytest.mark.parametrize("value", ["abc", "300", "-1", "1.5"])
@pytest.mark.parametrize("command", ["run", "replay"])
def test_bad_ros_domain_id_variable(value, command, small_bag, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", value)
    code, out, err = run_cli(capsys, command, PAPER if command == "run" else small_bag)
    assert code == 2 and "ROS_DOMAIN_ID: must be a ROS domain id from 0 to 232" in one_line(err)


def test_trajectory_file_in_a_bad_directory_is_one_line_in_both_layouts(tmp_path, capsys):
    raw = open(PAPER).read().replace("  ros__parameters:\n    simulation_rate",
                                     "  ros__parameters:\n    trajectory_file: /nonexistent_dir/t.npz\n"
                                     "    simulation_rate")
    path = tmp_path / "t.yaml"
    path.write_text(raw)
    lines = set()
    for extra in ((), ("--processes",)):
        code, out, err = run_cli(capsys, "run", path, "-q", *extra)
        assert code == 2
        lines.add(one_line(err))
    assert lines == {f"formation-ros: error: {path}: simulator.trajectory_file: cannot write "
                     "/nonexistent_dir/t.npz (directory /nonexistent_dir does not exist)"}


# -- bad bags: every command that reads one ---------------------------------------------------

def mcap_file(path, profile="ros2", scenario=None, channels=(), messages=()):
    """An MCAP file written with the bare ``mcap`` writer (no formation_ros code)."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        if scenario is not None:
            w.add_attachment(create_time=0, log_time=0, name="scenario.yaml", media_type="application/yaml",
                             data=scenario)
        ids = {}
        for topic, schema, encoding, data in channels:
            sid = w.register_schema(name=schema, encoding=encoding, data=data)
            ids[topic] = w.register_channel(topic=topic, message_encoding="cdr" if encoding == "ros2msg" else "json",
                                            schema_id=sid)
        for topic, payload in messages:
            w.add_message(channel_id=ids[topic], log_time=1, publish_time=1, data=payload)
        w.finish()
    return path


def odometry_schema() -> bytes:
    from formation_ros.recording.bag import message_definition

    return message_definition("nav_msgs/msg/Odometry").encode()


BAGS = {
    "text file": lambda p: (p.write_bytes(b"not an mcap file at all"), p)[1],
    "empty file": lambda p: (p.write_bytes(b""), p)[1],
    "magic only": lambda p: (p.write_bytes(b"\x89MCAP0\r\n"), p)[1],
    "a directory": lambda p: (p.mkdir(), p)[1],
    "missing": lambda p: p,
    "json MCAP, not ROS 2": lambda p: mcap_file(p, profile="", channels=[("/x", "thing", "jsonschema", b"{}")],
                                                messages=[("/x", b"{}")]),
    "ROS 2 MCAP without scenario": lambda p: mcap_file(p, channels=[("/odom", "nav_msgs/msg/Odometry", "ros2msg",
                                                                     odometry_schema())]),
    "scenario not text": lambda p: mcap_file(p, scenario=b"\xff\xfe\x00\x01"),
    "scenario not YAML": lambda p: mcap_file(p, scenario=b"/**: [\n"),
    "scenario invalid": lambda p: mcap_file(p, scenario=open(PAPER, "rb").read().replace(b"k_a: 20.0", b"k_a: -1.0")),
    "no odometry": lambda p: mcap_file(p, scenario=open(PAPER, "rb").read()),
    "odometry bytes damaged": lambda p: mcap_file(
        p, scenario=open(PAPER, "rb").read(),
        channels=[(f"/robot_{i}/odom", "nav_msgs/msg/Odometry", "ros2msg", odometry_schema()) for i in range(6)],
        messages=[(f"/robot_{i}/odom", b"\x00\x01\x00\x00\xff") for i in range(6)]),
    "odometry all outside the world": lambda p: mcap_file(
        p, scenario=open(PAPER, "rb").read(),
        channels=[(f"/robot_{i}/odom", "nav_msgs/msg/Odometry", "ros2msg", odometry_schema()) for i in range(6)],
        messages=[(f"/robot_{i}/odom", far_odometry(k)) for k in range(3) for i in range(6)]),
}


def far_odometry(k: int) -> bytes:
    """Serialized odometry 1e300 m away, stamped k * 20 ms."""
    from rclpy.serialization import serialize_message

    from helpers import odom_msg

    return serialize_message(odom_msg(1e300, 0.0, 0.0, k * 20_000_000))

#: What each command says; ``None``: the command does not need what is missing (recover
#: and replay take any ROS 2 recording, report and plot a formation run).
FORMATION_ONLY = {"recover": None, "replay": None}
BAG_REASONS = {
    "text file": "not an MCAP file", "empty file": "not an MCAP file", "magic only": "not an MCAP file",
    "a directory": "cannot read", "missing": "cannot read",
    "json MCAP, not ROS 2": {"report": "no scenario inside", "plot": "no scenario inside",
                             "recover": "not a ROS 2 recording", "replay": "is not a ROS message type name"},
    "ROS 2 MCAP without scenario": {"report": "no scenario inside", "plot": "no scenario inside", **FORMATION_ONLY},
    "scenario not text": {"report": "is not text", "plot": "is not text", **FORMATION_ONLY},
    "scenario not YAML": {"report": "not valid YAML", "plot": "not valid YAML", **FORMATION_ONLY},
    "scenario invalid": {c: "the scenario inside is invalid: k_a: must be > 0" for c in ("report", "plot")}
    | FORMATION_ONLY,
    "no odometry": {"report": "no odometry of robot_0", "plot": "no odometry of robot_0", **FORMATION_ONLY},
    "odometry bytes damaged": {"report": "cannot be decoded", "plot": "cannot be decoded", **FORMATION_ONLY},
    "odometry all outside the world": {c: "no common stamps at which every pose is plausible" for c in ("report", "plot")}
    | FORMATION_ONLY,
}


@pytest.mark.parametrize("command", ["report", "plot", "recover", "replay"])
@pytest.mark.parametrize("kind", list(BAGS))
def test_bad_bag_is_one_line_and_leaves_no_file(kind, command, tmp_path, capsys, monkeypatch, domain_id):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    bag = BAGS[kind](tmp_path / "in.mcap")
    reason = BAG_REASONS[kind]
    if isinstance(reason, dict):
        reason = reason.get(command)
    out_file = tmp_path / ("out.png" if command == "plot" else "out.mcap")
    extra = {"plot": ("-o", out_file), "recover": ("-o", out_file), "replay": ("--wait", "0", "-q")}.get(command, ())
    code, out, err = run_cli(capsys, command, bag, *extra)
    if reason is None:  # what this command does not need is no error: recover/replay copy it
        assert code == 0, err
        return
    assert code == 2, (code, err)
    assert reason in one_line(err), err
    assert not out_file.exists(), "a refused input left an output file"
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".part")]


# -- bad node arguments: every executable ------------------------------------------------------

def node_main(exe):
    import importlib

    return importlib.import_module(f"formation_ros.nodes.{exe}").main


NODE_ARGS = [
    ("agent", ["--bogus"], "--ros-args: unknown ROS argument(s): --bogus"),
    ("simulator", ["--bogus", "-x"], "--ros-args: unknown ROS argument(s): --bogus -x"),
    ("recorder", ["--bogus"], "unknown ROS argument(s)"),
    ("replay", ["--bogus"], "unknown ROS argument(s)"),
    ("agent", ["-r"], "--ros-args: Couldn't parse trailing -r flag"),
    ("agent", ["--params-file", "/nonexistent.yaml"], "--ros-args: Couldn't parse params file"),
    ("agent", ["--log-level", "loud"], "--ros-args: Couldn't parse log level"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=abc"], "-p k_a:=abc: must be a number (got 'abc')"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=[1.0,2.0]"], "-p k_a:=[1.0,2.0]: must be a number"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=true"], "k_a: has the wrong type"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=1e400"], "-p k_a:=1e400: must be finite"),
    ("agent", ["--params-file", PAPER, "-p", "k_aa:=1.0"], "-p k_aa:=1.0: /agent has no parameter 'k_aa'"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=-1.0"], "k_a: must be > 0 (got -1.0)"),
    ("agent", ["--params-file", PAPER, "-p", "k_a:=2"], "k_a: has the wrong type"),
    ("agent", ["-p", "k_a:=abc"], "k_a: has the wrong type"),
    ("agent", ["--params-file", PAPER, "-p", "mode:=fast"], "mode: must be one of lockstep, realtime"),
    ("simulator", ["--params-file", PAPER, "-p", "simulation_rate:=abc"], "-p simulation_rate:=abc: must be a number"),
    ("simulator", ["--params-file", PAPER, "-p", "trajectory_file:=/nonexistent_dir/t.npz"],
     "trajectory_file: cannot write /nonexistent_dir/t.npz (directory /nonexistent_dir does not exist)"),
    ("simulator", ["--params-file", PAPER, "-p", "duration:=0.001"], "duration: must be at least one control period"),
    ("simulator", ["--params-file", PAPER, "-p", "duration:=1e9"], "duration: the simulator's logs"),
    ("simulator", ["--params-file", PAPER, "-p", "v_max:=0.0"], "v_max: must be > 0"),
    ("recorder", ["--params-file", PAPER, "-p", "output:=/nonexistent_dir/x.mcap"], "output:"),
    ("recorder", ["--params-file", PAPER, "-p", "chunk_size:=1.5"], "chunk_size: has the wrong type"),
    ("recorder", ["--params-file", PAPER, "-p", "compression:=7"], "compression: has the wrong type"),
    ("recorder", ["--params-file", PAPER, "-p", "robots:=abc"], "robots: has the wrong type"),
    ("replay", ["-p", "bag:=/nonexistent.mcap"], "bag: /nonexistent.mcap: cannot read"),
    ("replay", ["-p", "rate:=0.0"], "rate: must be > 0"),
    ("replay", ["-p", "clock_rate:=-5.0"], "clock_rate: must be > 0"),
    ("replay", ["-p", "wait:=-3.0"], "wait: must be >= 0"),
    ("replay", ["-p", "rate:=inf"], "rate: must be finite"),
    ("replay", ["-p", "rate:=1e308"], "rate: must be at most 1000"),
    ("replay", ["-p", "clock_rate:=1e9"], "clock_rate: must be at most 1000 Hz"),
]


@pytest.mark.parametrize("exe,ros_args,line", NODE_ARGS, ids=[f"{e} {' '.join(a)}" for e, a, _ in NODE_ARGS])
def test_bad_node_arguments_are_one_line_and_exit_2(exe, ros_args, line, capfd, domain_id, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    code = node_main(exe)(["prog", "--ros-args", *ros_args])
    out, err = capfd.readouterr()
    errors = [x for x in err.splitlines() if x.strip() and not x.startswith("[INFO]")]
    assert code == 2, err
    assert len(errors) == 1 and "Traceback" not in err, err
    assert errors[0].startswith("prog: error: ") and line in errors[0], errors[0]


def test_a_well_typed_rule_a_params_file_section_beats_is_warned_about(tmp_path, capfd, domain_id, monkeypatch):
    """ROS 2 precedence: a node's own section of a params file wins over ``-p`` (the entry
    that appears first is applied first); the node says so instead of ignoring the rule."""
    import rclpy

    from formation_ros.nodes.params import check_parameter_rules
    from formation_ros.nodes.simulator import SimulatorNode

    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    argv = ["prog", "--ros-args", "--params-file", PAPER, "-p", "simulation_rate:=100.0"]
    rclpy.init(args=argv)
    try:
        node = SimulatorNode()
        assert node.get_parameter("simulation_rate").value == 200.0  # the file's section won
        check_parameter_rules(node, argv)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    err = capfd.readouterr().err
    assert "-p simulation_rate:=100.0 is not applied" in err and "ROS 2 precedence" in err


def test_run_values_beat_the_scenarios_own_sections(paper):
    """What ``run --processes`` passes a node comes after the scenario file, by the node's
    fully qualified name, so that it wins (checked with rcl's own resolution)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from formation_ros.runner import plan_nodes, write_overrides

    doc = paper_doc()
    doc["simulator"]["ros__parameters"].update(trajectory_file="/tmp/mine.npz", wait_for_recorder=False)
    doc["recorder"] = {"ros__parameters": {"output": "theirs.mcap"}}
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp())
    (folder / "sc.yaml").write_text(yaml.safe_dump(doc))
    specs = plan_nodes(paper, "lockstep", bag="ours.mcap")
    specs[-1].parameters["trajectory_file"] = "/tmp/run.npz"
    over = write_overrides(specs, folder / "run.yaml")
    for spec, want in ((specs[-1], {"trajectory_file": "/tmp/run.npz", "wait_for_recorder": True}),
                       (specs[0], {"output": "ours.mcap"}), (specs[1], {"mode": "lockstep"})):
        ctx = Context()
        rclpy.init(context=ctx, args=["x", "--ros-args", "--params-file", str(folder / "sc.yaml"),
                                      "--params-file", str(over)], domain_id=0)
        try:
            node = Node(spec.executable, namespace=spec.namespace or None, context=ctx)
            for k, v in want.items():
                node.declare_parameter(k, type(v)())
                assert node.get_parameter(k).value == v, (spec.executable, k)
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)


# -- replay: bounded, and stopped by its flag however fast /clock is asked for ---------------

def _two_second_bag(path):
    from formation_ros.recording.bag import BagWriter

    w = BagWriter(path)
    w.add_channel("/robot_0/cmd_vel", "geometry_msgs/msg/Twist")
    for t in (0, 2_000_000_000):
        w.write("/robot_0/cmd_vel", bytes(4 + 48), t, t)
    w.close()
    return path


class _SlowNode:
    """What a Replayer needs of a node, with a /clock that takes 3 ms to publish (longer
    than a 1 kHz tick): a publisher that cannot keep up."""

    def __init__(self):
        self.clock_ticks = 0

    def create_publisher(self, cls, topic, qos):
        import time
        from types import SimpleNamespace

        def publish(msg):
            if topic == "/clock":
                self.clock_ticks += 1
                time.sleep(0.003)
        return SimpleNamespace(publish=publish, get_subscription_count=lambda: 1)


def test_replay_stops_on_its_flag_even_when_clock_ticks_fall_behind(tmp_path):
    """``replay --clock --clock-rate 1000`` with a /clock slower than its ticks: late ticks
    are not made up (before, the loop caught up forever and never looked at the stop
    flag, so SIGTERM was ignored), and a stop request ends the pass at once."""
    import time

    from formation_ros.nodes.replay import Replayer
    from formation_ros.recording.bag import read_bag

    node = _SlowNode()
    r = Replayer(node, read_bag(_two_second_bag(tmp_path / "b.mcap")), clock=True, clock_rate=1000.0)
    t0 = time.monotonic()
    assert r.play(lambda: time.monotonic() < t0 + 0.3) is False
    assert time.monotonic() - t0 < 1.0
    t0 = time.monotonic()
    assert r.play() is True  # a whole pass: on time, one tick per publish at most
    took = time.monotonic() - t0
    assert 2.0 <= took < 3.0 and node.clock_ticks < 2 * 1000 * took


@pytest.mark.processes
def test_replay_ends_on_sigterm(tmp_path, domain_id):
    import signal
    import subprocess
    import sys

    bag = _two_second_bag(tmp_path / "b.mcap")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    p = subprocess.Popen([sys.executable, "-m", "formation_ros.cli", "replay", str(bag), "--loop", "--clock",
                          "--clock-rate", "1000", "--wait", "0"], stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert p.stderr.readline().startswith("replay:")  # playing (its progress line)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=10) == 0
        assert "replay: published" in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_animations_past_the_frame_count_or_the_memory_are_refused_before_drawing(monkeypatch, tmp_path):
    from formation_ros.animate import MAX_FRAMES, AnimateError, animate_run, frame_times
    from formation_ros.core import memory
    from formation_ros.core.law import LawParams

    with pytest.raises(AnimateError, match=f"is 3e\\+10 frames, more than the {MAX_FRAMES}"):
        frame_times(np.array([0.0, 3.0]), 10.0, 1e-9)
    assert len(frame_times(np.array([0.0, 3.0]), 10.0, 3.0 * 10.0 / (MAX_FRAMES - 1))[0]) == MAX_FRAMES
    monkeypatch.setattr(memory, "available_bytes", lambda: 100 << 20)  # 100 MiB free
    law = LawParams(target=[0, 0], circle_radius=1.0, obstacle_centers=np.zeros((0, 2)), obstacle_radii=[])
    t = np.linspace(0.0, 10.0, 11)
    with pytest.raises(ScenarioError, match="--size: animate: 101 frames of 2048x2048 would need about"):
        animate_run(tmp_path / "a.gif", t, np.zeros((11, 1, 3)), ["a"], law, fps=10.0, speed=1.0, size=2048)
    assert not (tmp_path / "a.gif").exists()


def test_a_figure_that_fails_midway_leaves_the_existing_file_as_it_was(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from formation_ros.core.law import LawParams
    from formation_ros.plot import plot_run

    out = tmp_path / "old.png"
    out.write_bytes(b"the previous figure")
    law = LawParams(target=[0, 0], circle_radius=1.0, obstacle_centers=np.zeros((0, 2)), obstacle_radii=[])

    def broken(self, fname, **kw):
        with open(fname, "wb") as f:
            f.write(b"half a PN")
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError):
        plot_run(out, np.linspace(0, 1, 3), np.ones((3, 1, 2)), ["a"], law)
    assert out.read_bytes() == b"the previous figure" and os.listdir(tmp_path) == ["old.png"]
    monkeypatch.undo()
    plot_run(out, np.linspace(0, 1, 3), np.ones((3, 1, 2)), ["a"], law)
    assert out.read_bytes().startswith(b"\x89PNG") and os.listdir(tmp_path) == ["old.png"]
    plot_run(tmp_path / "f.pdf", np.linspace(0, 1, 3), np.ones((3, 1, 2)), ["a"], law)
    assert (tmp_path / "f.pdf").read_bytes().startswith(b"%PDF")  # the format the extension names
