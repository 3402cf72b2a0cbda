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
    from formation_ros.scenario import load_scenario

    return load_scenario(paper_path)
