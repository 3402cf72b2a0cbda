"""Shared fixtures (helpers are in helpers.py).  Tests import the package from the checkout.

ROS 2 isolation: localhost discovery, logs in a temp dir, and a ROS domain per test that
no other test of this run, and no other test run on this machine, holds at the same time
(``domain_coordinator`` reserves it with a local port; the domain in ``ROS_DOMAIN_ID``,
the user's own, is never handed out).
"""
import contextlib
import glob
import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Property-based tests (Hypothesis) are bounded so the suite stays within its time: a
# fixed number of examples, a per-example deadline, no database written into the
# checkout.  FORMATION_ROS_FUZZ=thorough runs ten times as many examples.
settings.register_profile("suite", max_examples=60, deadline=2000, database=None, derandomize=False,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=600, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("FORMATION_ROS_FUZZ", "suite") if os.environ.get("FORMATION_ROS_FUZZ")
                      in ("suite", "thorough") else "suite")

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "test"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return ROOT / "config" / "paper.yaml"


@pytest.fixture(scope="session")
def paper(paper_path):
    from formation_ros.core.scenario import load_scenario

    return load_scenario(paper_path)


@pytest.fixture(scope="session", autouse=True)
def ros_env(tmp_path_factory):
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ["ROS_LOG_DIR"] = str(tmp_path_factory.mktemp("ros_log"))
    yield


class _Selector:
    """Domain ids 1..101 in turn from a per-process start, skipping ``ROS_DOMAIN_ID``."""

    def __init__(self):
        env = os.environ.get("ROS_DOMAIN_ID", "")
        self.avoid = int(env) if env.isdigit() else None
        self.value = os.getpid() % 101

    def __call__(self):
        while True:
            d = self.value % 101 + 1
            self.value += 1
            if d != self.avoid:
                return d


_SELECTOR = _Selector()


@contextlib.contextmanager
def reserved_domain():
    """A ROS domain id in 1..101 held for the block (see the module docstring)."""
    from domain_coordinator import domain_id

    with domain_id(_SELECTOR) as d:
        yield d


@pytest.fixture()
def domain_id():
    with reserved_domain() as d:
        yield d


@pytest.fixture(scope="module")
def module_domain():
    """A domain for a module-scoped fixture (a recorded run shared by several tests)."""
    with reserved_domain() as d:
        yield d


@pytest.fixture(scope="session")
def paper_view_bag(paper_path, tmp_path_factory):
    """The paper scenario in lock-step over DDS as `formation-ros run --bag` records it
    (markers, trails, distances, diagnostics), plus /rosout and /parameter_events (the
    recorder's ``rosout``) and INFO log lines: (bag path, RunResult).  Shared by the
    Foxglove, layout and animation tests."""
    import yaml

    from formation_ros.core.scenario import parse_scenario
    from formation_ros.runner import RunOptions, run_in_process

    text = paper_path.read_text() + "recorder:\n  ros__parameters:\n    rosout: true\n"
    sc = parse_scenario(yaml.safe_load(text), text=text, path=str(paper_path))
    bag = tmp_path_factory.mktemp("view") / "paper.mcap"
    with reserved_domain() as d:
        res = run_in_process(sc, RunOptions("lockstep", domain=d, bag=str(bag), visualize=True, log_level="info"))
    return bag, res


@pytest.fixture()
def ros_context(domain_id):
    """A private, initialised rclpy Context on this test's domain."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=[])
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Nodes:
    """Nodes of one test on one executor: ``add`` them, ``executor`` spins them; the
    fixture shuts the executor down and destroys every node, whatever the test did."""

    def __init__(self, ctx):
        from formation_ros.nodes.process import make_executor

        self.context = ctx
        self.executor = make_executor("events", ctx)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, name="probe"):
        """A plain node in the robot's or agent's place."""
        from rclpy.node import Node

        return self.add(Node(name, context=self.context))

    def close(self):
        self.executor.shutdown()
        for node in reversed(self.nodes):
            node.destroy_node()


@pytest.fixture()
def ros(ros_context):
    """:class:`Nodes` on the test's private context."""
    nodes = Nodes(ros_context)
    yield nodes
    nodes.close()


@pytest.fixture()
def shm_clean():
    """Fast DDS leaves /dev/shm/fastrtps_* behind processes that were killed: remove new ones."""
    before = set(glob.glob("/dev/shm/fastrtps_*"))
    yield
    for f in set(glob.glob("/dev/shm/fastrtps_*")) - before:
        try:
            os.unlink(f)
        except OSError:
            pass
