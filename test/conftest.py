"""Shared fixtures.  Tests import the package from the repository checkout."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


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


# -- ROS 2 isolation: localhost discovery, a distinct domain per test, logs in a temp dir --
import itertools
import os

_DOMAINS = itertools.count()


@pytest.fixture(scope="session", autouse=True)
def ros_env(tmp_path_factory):
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ["ROS_LOG_DIR"] = str(tmp_path_factory.mktemp("ros_log"))
    yield


@pytest.fixture()
def domain_id():
    """A domain id no other test of this run uses (and, by the pid, unlikely another run)."""
    base = 1 + (os.getpid() * 37) % 120
    return base + next(_DOMAINS) % 100


@pytest.fixture()
def ros_context(domain_id):
    """A private, initialised rclpy Context on this test's domain."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, args=[])
    yield ctx
    rclpy.try_shutdown(context=ctx)


def wait_for(executor, condition, timeout=10.0, what="condition"):
    """Spin ``executor`` until ``condition()``; fail the test after ``timeout`` seconds."""
    import time

    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def spin_for(executor, seconds):
    """Spin for an observation window (to check that something does NOT happen)."""
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


@pytest.fixture()
def shm_clean():
    """Fast DDS leaves /dev/shm/fastrtps_* behind processes that were killed: remove new ones."""
    import glob

    before = set(glob.glob("/dev/shm/fastrtps_*"))
    yield
    for f in set(glob.glob("/dev/shm/fastrtps_*")) - before:
        try:
            os.unlink(f)
        except OSError:
            pass
