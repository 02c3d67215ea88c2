from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.observability.flights import LoggedSwarm


@pytest.fixture(scope="session")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, LoggedSwarm]:
    """One logged 5-drone flight (takeoff, 6 s of formation on a circle), shared read-only."""
    d = tmp_path_factory.mktemp("flights") / "test-flight"
    f = LoggedSwarm(d)
    f.fly(6.0)
    f.close()
    return d, f


@pytest.fixture
def flight_copy(flight: tuple[Path, LoggedSwarm], tmp_path: Path) -> Path:
    """A writable copy (for tampering)."""
    dst = tmp_path / flight[0].name
    shutil.copytree(flight[0], dst)
    return dst
