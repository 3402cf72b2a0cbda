"""One OS process per node: the paper scenario, Ctrl-C/SIGTERM, no process left behind;
and the package built by colcon as on a ROS 2 install, started as `ros2 run` would."""
import glob
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formation_ros.core.metrics import score
from formation_ros.runner import RunOptions, run_processes
from formation_ros.core.simulation import simulate


from helpers import alive, children_of  # noqa: E402

pytestmark = pytest.mark.processes


def test_processes_layout_runs_the_paper_scenario_and_leaves_nothing(paper, domain_id, shm_clean):
    pids = []
    res = run_processes(paper, RunOptions("lockstep", domain=domain_id), on_start=pids.extend)
    assert len(pids) == 7  # the simulator and six agents, each its own process
    ref = simulate(paper)
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9  # lock-step is reproducible
    rep = score(res.times, res.control_points(0.05), res.names, paper.law, paper.min_clearance,
                paper.radius_tolerance)
    assert rep.passed, rep.format_table()
    assert not [p for p in pids if alive(p)]


@pytest.mark.parametrize("sig,mode", [(signal.SIGTERM, "realtime"), (signal.SIGINT, "realtime"),
                                      (signal.SIGINT, "lockstep")])
def test_cli_processes_stop_on_signal_with_no_process_left(paper_path, domain_id, sig, mode, shm_clean):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    cli = subprocess.Popen([sys.executable, "-m", "formation_ros.cli", "run", str(paper_path),
                            "--processes", "--mode", mode],  # with the progress display
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90  # the simulator starts once the six agents are on the graph
        kids = []
        while len(kids) < 7:
            assert cli.poll() is None, cli.communicate()
            assert time.monotonic() < deadline, "node processes did not start"
            time.sleep(0.05)
            kids = children_of(cli.pid)
        grandkids = [g for k in kids for g in children_of(k)]
        cli.send_signal(sig)
        out, err = cli.communicate(timeout=90)  # nodes still starting under load stop slowly
    finally:
        if cli.poll() is None:
            cli.kill()
        for k in kids:  # whatever happened, leave no node behind (each is its own group)
            try:
                os.killpg(k, signal.SIGKILL) if alive(k) else None
            except ProcessLookupError:
                pass
    assert cli.returncode == 130, err
    assert "Traceback" not in err
    deadline = time.monotonic() + 5
    while [p for p in kids + grandkids if alive(p)] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in kids + grandkids if alive(p)]


def test_colcon_build_and_ros2_run_layout(root, tmp_path, domain_id, shm_clean):
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.fail("colcon is not installed (scripts/setup installs the test extra)")
    src = tmp_path / "ws" / "src" / "formation_ros"
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                           capture_output=True, text=True, check=True).stdout.split()
    for rel in files:
        if (root / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, src / rel)
    ws = tmp_path / "ws"
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    env.pop("PYTHONWARNINGS", None)
    env.pop("AMENT_PREFIX_PATH", None)
    r = subprocess.run([str(colcon), "build", "--packages-select", "formation_ros"], cwd=ws, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    install = ws / "install" / "formation_ros"
    # `source install/setup.bash`, as a ROS user does: the environment it leaves
    r = subprocess.run(["bash", "-c", "source install/setup.bash && env -0"], cwd=ws, env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    env = dict(line.split("=", 1) for line in r.stdout.split("\0") if "=" in line)
    assert str(install) in env["AMENT_PREFIX_PATH"].split(os.pathsep)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    check = subprocess.run([sys.executable, "-c", (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
        "print(get_package_prefix('formation_ros')); print(get_package_share_directory('formation_ros'))\n"
        "from formation_ros.runner import executable; print(executable('agent')[0])")],
        env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert check.returncode == 0, check.stderr
    prefix, share, agent_exe = check.stdout.split()
    assert Path(prefix) == install and Path(share) == install / "share" / "formation_ros"
    lib = install / "lib" / "formation_ros"
    assert Path(agent_exe) == lib / "agent"  # what run --processes starts on a ROS install
    for exe in ("agent", "simulator", "recorder", "replay", "formation-ros"):  # the `ros2 run` names
        path = lib / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    assert not list(lib.glob("formation-ros-*"))  # the pip names are for PATH only
    config = Path(share) / "config" / "paper.yaml"
    assert config.is_file()
    assert (Path(share) / "launch" / "formation.launch.py").is_file()
    # `ros2 run formation_ros formation-ros --version`
    r = subprocess.run([str(lib / "formation-ros"), "--version"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "formation-ros 0.1.0", r.stdout + r.stderr

    # `ros2 run formation_ros agent --ros-args --params-file ... -r __ns:=/robot_0`
    agent = subprocess.Popen([str(lib / "agent"), "--ros-args",
                              "--params-file", str(config), "-r", "__ns:=/robot_0"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id, args=[])
        probe = Node("probe", context=ctx)
        try:
            deadline = time.monotonic() + 90  # a Python process starting rclpy under load takes seconds
            while probe.count_publishers("/robot_0/cmd_vel") < 1 or \
                    ("agent", "/robot_0") not in probe.get_node_names_and_namespaces():
                assert agent.poll() is None, agent.communicate()
                assert time.monotonic() < deadline, "the agent did not come up"
                time.sleep(0.05)  # polling the ROS graph, with a deadline
        finally:
            probe.destroy_node()
            rclpy.try_shutdown(context=ctx)
        agent.send_signal(signal.SIGINT)
        out, err = agent.communicate(timeout=60)
    finally:
        if agent.poll() is None:
            agent.kill()
    assert agent.returncode == 0, err
    assert "Traceback" not in err
    assert "Warning" not in err, err  # no lark DeprecationWarning (nor any other) at start


def test_pip_puts_only_prefixed_node_executables_on_path():
    """pip's console scripts carry the package prefix; the short `ros2 run` names are colcon's."""
    from formation_ros.runner import executable

    bindir = Path(sys.executable).parent
    for exe in ("agent", "simulator", "recorder", "replay"):
        assert (bindir / f"formation-ros-{exe}").is_file(), exe
        assert not (bindir / exe).exists(), exe
        assert executable(exe) == [str(bindir / f"formation-ros-{exe}")]


@pytest.mark.parametrize("exe", ["agent", "simulator", "recorder"])
def test_node_executables_refuse_bad_parameters_files_in_one_line(tmp_path, exe, domain_id, paper_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**:\n  ros__parameters:\n    k_a: [\n")
    typed = tmp_path / "typed.yaml"
    typed.write_text(paper_path.read_text().replace("duration: 25.0 ", "duration: 25 "))
    path = Path(sys.executable).parent / f"formation-ros-{exe}"
    r = subprocess.run([str(path), "--ros-args", "--params-file", str(broken)], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{exe}: error: --ros-args: Couldn't parse params file" in r.stderr
    if exe == "simulator":  # the node's own validation: one line naming the parameter
        r = subprocess.run([str(path), "--ros-args", "--params-file", str(typed)], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert "simulator: error: duration: has the wrong type" in r.stderr


# -- hostile input and signals (issue 11) -----------------------------------------------------

def many_robots(tmp_path, n, duration=1.0, mode="lockstep", step_timeout=None):
    """A scenario file of ``n`` robots on a 3 m circle (``step_timeout``: how long the
    simulator waits for the agents to match, default the scenario's 5 s)."""
    import math

    import yaml

    names = [f"r{i}" for i in range(n)]
    doc = {"/**": {"ros__parameters": {
        "target": [0.0, 0.0], "circle_radius": 0.5, "obstacles": {"x": [1.3], "y": [0.0], "radius": [0.3]},
        "k_a": 20.0, "k_nu": 5.0, "control_point_offset": 0.05, "u_max": 1.0, "v_max": 1.0, "w_max": 20.0,
        "duration": duration, "robots": names, "mode": mode}},
        "simulator": {"ros__parameters": {"initial_poses": {
            r: [3 * math.cos(2 * math.pi * i / n + 0.1), 3 * math.sin(2 * math.pi * i / n + 0.1),
                2 * math.pi * i / n + 0.1 + math.pi] for i, r in enumerate(names)}}}}
    if step_timeout is not None:
        doc["simulator"]["ros__parameters"]["step_timeout"] = step_timeout
    path = tmp_path / f"n{n}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def clean_stderr(err):
    for bad in ("Traceback", "[FATAL]", "RCLError", "context is invalid", "Exception ignored", "Broken pipe"):
        assert bad not in err, err


def cli_proc(*args, domain_id, **kw):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    return subprocess.Popen([sys.executable, "-m", "formation_ros.cli", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.parametrize("sig,mode", [(signal.SIGTERM, "realtime"), (signal.SIGINT, "realtime"),
                                      (signal.SIGTERM, "lockstep")])
def test_in_process_run_ends_on_signal_with_a_word_and_no_callback_dump(paper_path, domain_id, sig, mode):
    cli = cli_proc("run", paper_path, "--mode", mode, "--duration", "60.0" if mode == "realtime" else "2000.0",
                   domain_id=domain_id)
    try:
        deadline = time.monotonic() + 60
        line = ""
        while "starting nodes: 100%" not in line:  # the nodes exist, the loop runs
            assert time.monotonic() < deadline and cli.poll() is None, cli.communicate()
            line = cli.stderr.readline()
        time.sleep(0.5)  # callbacks are running
        cli.send_signal(sig)
        out, err = cli.communicate(timeout=30)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 130, err
    assert f"formation-ros: interrupted ({signal.Signals(sig).name})" in err
    clean_stderr(err)


def test_sigint_while_many_nodes_start_ends_the_run(tmp_path, domain_id):
    """The count `run` handles in one process takes seconds to start: progress is shown,
    and Ctrl-C ends it there, not once every node exists."""
    from formation_ros.runner import MAX_ROBOTS

    path = many_robots(tmp_path, MAX_ROBOTS["in_process"])
    cli = cli_proc("run", path, domain_id=domain_id)
    try:
        deadline = time.monotonic() + 60
        line = ""
        while not line.startswith("starting nodes: 25%"):
            assert time.monotonic() < deadline and cli.poll() is None, cli.communicate()
            line = cli.stderr.readline()
        t0 = time.monotonic()
        cli.send_signal(signal.SIGINT)
        out, err = cli.communicate(timeout=30)
    finally:
        if cli.poll() is None:
            cli.kill()
    took = time.monotonic() - t0
    assert cli.returncode == 130 and "interrupted (SIGINT)" in err, err
    # it stops creating nodes at once; destroying the ~100 made may take a while under load
    assert "starting nodes: 100%" not in err, err
    assert took < 30, f"the run ended {took:.1f} s after SIGINT"
    clean_stderr(err)


def test_closed_stdout_ends_quietly_with_141(paper_path, domain_id):
    """`formation-ros run ... | head`: the reader is gone before the table is written."""
    cli = cli_proc("run", paper_path, "--duration", "2.0", "--json", "-q", domain_id=domain_id)
    cli.stdout.close()
    err = cli.stderr.read()
    cli.wait(timeout=120)
    assert cli.returncode == 141, err
    assert err == "", err


def test_recorder_killed_while_nodes_start_is_one_line_and_no_traceback(paper_path, tmp_path, domain_id, shm_clean):
    """The recorder is SIGKILLed as soon as its process exists, so always before it joins
    the graph and before the runner starts the simulator: the start fails with one line
    naming it (a run that was asked for a bag never goes on without one it never had).
    The recorder killed during the run: test_faults.py."""
    cli = cli_proc("run", paper_path, "--processes", "--mode", "realtime", "--bag", tmp_path / "k.mcap", "-q",
                   domain_id=domain_id)
    try:
        deadline = time.monotonic() + 60
        rec = []
        while not rec:
            assert time.monotonic() < deadline and cli.poll() is None, cli.communicate()
            time.sleep(0.05)
            rec = [k for k in children_of(cli.pid)
                   if "recorder" in open(f"/proc/{k}/cmdline").read().split("\0")[1]]
        os.kill(rec[0], signal.SIGKILL)
        out, err = cli.communicate(timeout=120)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 1, err
    lines = [x for x in err.splitlines() if x.strip()]
    # under load a node may take longer than the 20 s grace to exit: the runner kills it and says so
    if len(lines) == 2 and lines[0].startswith("formation-ros: killed ") and "did not stop within 20 s" in lines[0]:
        lines = lines[1:]
    assert lines == ["formation-ros: error: the recorder process exited early (code -9)"], err
    clean_stderr(err)


def test_agents_stopped_mid_publish_print_nothing(tmp_path, domain_id, shm_clean):
    """Real time, one process per node: the agents are stopped while their timers publish
    (what benchmarks/bench_dds.py does dozens of times): no [FATAL] dump, no traceback."""
    # 12 agent processes discover each other in 5 s unless the machine is loaded: then more
    path = many_robots(tmp_path, 12, duration=3.0, mode="realtime", step_timeout=30.0)
    cli = cli_proc("run", path, "--processes", "-q", domain_id=domain_id)
    out, err = cli.communicate(timeout=180)
    # a loaded machine may starve all 12 agents at once: then the run says it stalled, exit 3
    assert cli.returncode == 0 or (cli.returncode == 3 and "DEGRADED: stalled" in out), err
    clean_stderr(err)


def test_processes_run_values_beat_the_scenarios_own_sections(paper_path, tmp_path, domain_id, shm_clean):
    """The scenario sets its own trajectory file, wait_for_recorder: false and a recorder
    output: run --processes --bag still waits for the recorder (every /clock step is in
    the bag), records to --bag, and writes the scenario's trajectory file as well; and
    --duration reaches the node processes, which read the file (2 s there, 1 s run)."""
    import yaml

    from formation_ros.recording.bag import read_bag

    doc = yaml.safe_load(paper_path.read_text())
    doc["/**"]["ros__parameters"]["duration"] = 2.0
    doc["simulator"]["ros__parameters"].update(trajectory_file=str(tmp_path / "own.npz"), wait_for_recorder=False)
    doc["recorder"] = {"ros__parameters": {"output": str(tmp_path / "theirs.mcap")}}
    sc = tmp_path / "sc.yaml"
    sc.write_text(yaml.safe_dump(doc))
    cli = cli_proc("run", sc, "--processes", "--bag", tmp_path / "ours.mcap", "-q", "--json", "--duration", "1.0",
                   domain_id=domain_id)
    out, err = cli.communicate(timeout=180)
    assert cli.returncode == 0, err
    assert not (tmp_path / "theirs.mcap").exists()
    clocks = [m for m in read_bag(tmp_path / "ours.mcap").messages if m.topic == "/clock"]
    assert len({m.data for m in clocks}) == 1.0 * 50 + 1  # every step, the first one too
    own = np.load(tmp_path / "own.npz")
    assert own["poses"].shape[0] == 1.0 * 200 + 1


@pytest.mark.parametrize("args,line", [
    (["--ros-args", "--bogus"], "agent: error: --ros-args: unknown ROS argument(s): --bogus"),
    (["--ros-args", "--params-file", "PAPER", "-p", "k_a:=abc"], "agent: error: -p k_a:=abc: must be a number"),
])
def test_agent_executable_refuses_bad_ros_args_in_one_line(args, line, paper_path, domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    from formation_ros.runner import executable

    r = subprocess.run([*executable("agent"), *[str(paper_path) if a == "PAPER" else a for a in args]], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip().startswith(line), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
