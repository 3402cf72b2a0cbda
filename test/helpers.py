"""Helpers shared by the tests (imported as ``helpers``; fixtures live in conftest.py).

Every wait has a deadline: :func:`wait_for` spins an executor, :func:`poll` checks a
condition without one (the ROS graph from another process, a file on disk).
"""
from __future__ import annotations

import glob
import math
import time

import pytest

__all__ = ["wait_for", "spin_for", "poll", "params", "odom_msg", "realtime_scenario", "AGENT_PARAMS",
           "alive", "children_of", "process_with", "parse_with_step_timeout", "write_odometry_bag"]

#: The paper's law for a probe-driven agent (target at the origin, one obstacle).
AGENT_PARAMS = dict(target=[0.0, 0.0], circle_radius=0.1, **{"obstacles.x": [1.2], "obstacles.y": [0.0],
                    "obstacles.radius": [0.2]}, k_a=20.0, k_nu=5.0, control_point_offset=0.05,
                    u_max=1.0, v_max=1.0, w_max=20.0)


def wait_for(executor, condition, timeout=10.0, what="condition"):
    """Spin ``executor`` until ``condition()``; fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def spin_for(executor, seconds):
    """Spin for an observation window (to check that something does NOT happen)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def poll(condition, timeout=20.0, what="condition", every=0.05, between=None):
    """Call ``condition()`` until it is true; fail the test after ``timeout`` seconds.
    ``between()``, when given, runs instead of sleeping between two checks."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        if between is not None:
            between()
        else:
            time.sleep(every)


def params(**kw):
    """``rclpy.parameter.Parameter`` overrides from keywords."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in kw.items()]


def odom_msg(x, y, th, stamp_ns=0):
    """A nav_msgs/Odometry at pose (x, y, th) stamped ``stamp_ns``."""
    from nav_msgs.msg import Odometry

    from formation_ros.core.unicycle import yaw_to_quaternion

    m = Odometry()
    m.header.frame_id = "odom"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.pose.pose.position.x, m.pose.pose.position.y = x, y
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = yaw_to_quaternion(th)
    return m


def realtime_scenario(duration=5.0):
    """Two robots, one obstacle, real time: a small scenario for wall-clock runs."""
    from formation_ros.core.scenario import parse_scenario

    return parse_scenario({
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": 0.5,
            "obstacles": {"x": [1.3], "y": [0.0], "radius": [0.3]},
            "k_a": 20.0, "k_nu": 5.0, "control_point_offset": 0.05, "u_max": 1.0, "v_max": 1.0,
            "w_max": 20.0, "duration": duration, "robots": ["a", "b"], "mode": "realtime"}},
        "simulator": {"ros__parameters": {"initial_poses": {
            "a": [2.5, 0.2, math.pi], "b": [2.5, -0.3, math.pi]}}},
    })


def parse_with_step_timeout(sc, step_timeout):
    """``sc`` (a parsed scenario) with the simulator's ``step_timeout`` set."""
    import yaml

    from formation_ros.core.scenario import parse_scenario

    doc = yaml.safe_load(sc.text)
    doc["simulator"]["ros__parameters"]["step_timeout"] = step_timeout
    doc["/**"]["ros__parameters"]["duration"] = sc.duration
    return parse_scenario(doc, path=sc.path)


def alive(pid):
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def children_of(pid):
    """The pids whose parent is ``pid`` (from /proc)."""
    out = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            with open(stat) as f:
                parts = f.read().split(") ")[1].split()
            if int(parts[1]) == pid:
                out.append(int(stat.split("/")[2]))
        except (OSError, IndexError, ValueError):
            pass
    return out


def process_with(root_pid, text):
    """A descendant of ``root_pid`` whose command line contains ``text``, or None."""
    todo, seen = [root_pid], set()
    while todo:
        pid = todo.pop()
        if pid in seen:
            continue
        seen.add(pid)
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if pid != root_pid and text in f.read().replace(b"\0", b" ").decode(errors="replace"):
                    return pid
        except OSError:
            pass
        todo.extend(children_of(pid))
    return None


def write_odometry_bag(path, scenario, stamps_ns, poses, mode="lockstep", chunk_size=1024 * 1024, extra=(),
                       extra_last=False):
    """A formation recording written with the package's BagWriter, no ROS graph: the
    scenario inside, each robot's odometry ``poses (T, n, 3)`` stamped ``stamps_ns (T,)``
    (a NaN pose is sent as NaN fields), with ``extra`` ``(topic, stamp_ns, (x, y, th))``
    messages (a second publisher on a robot's topic) in stamp order, or after the rest
    with ``extra_last``."""
    from rclpy.serialization import serialize_message

    from formation_ros.core.unicycle import yaw_to_quaternion
    from formation_ros.recording.bag import BagWriter
    w = BagWriter(path, chunk_size=chunk_size)
    w.attach("scenario.yaml", scenario.text.encode(), "application/yaml", 0)
    w.metadata("formation_ros", {"version": "test", "mode": mode})
    for r in scenario.names:
        w.add_channel(f"/{r}/odom", "nav_msgs/msg/Odometry")
    msgs = [(int(ns), f"/{r}/odom", tuple(poses[k, i])) for k, ns in enumerate(stamps_ns)
            for i, r in enumerate(scenario.names)]
    more = [(int(ns), t, p) for t, ns, p in extra]
    for ns, topic, (x, y, th) in (sorted(msgs, key=lambda m: m[0]) + more if extra_last
                                  else sorted(msgs + more, key=lambda m: m[0])):
        m = odom_msg(0.0, 0.0, 0.0, ns)
        m.pose.pose.position.x, m.pose.pose.position.y = float(x), float(y)
        if math.isnan(th):
            m.pose.pose.orientation.w = math.nan
        else:
            o = m.pose.pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(th)
        w.write(topic, serialize_message(m), ns)
    w.close()
    return path
