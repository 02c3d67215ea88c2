"""Fixtures for flying the SITL stub (and, where present, real PX4 SITL) with the real MAVSDK.

Rules every MAVSDK test here follows (see /work/shared/library-facts.md for why):
* one `Mavsdk` per vehicle, `udpin://0.0.0.0:P` URLs, ports chosen free per test so parallel runs
  (and a real PX4 on 14540+) never share a port;
* `destroy()` only after every awaited command has returned (a pending ACK hangs the exit);
* a pytest timeout on every test.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from sitl.launcher import Launcher, VehicleSpec, line_specs
from sitl.ports import free_port_block as _free_port_block


def free_port_block(n: int, lo: int = 30000, hi: int = 60000) -> int:
    """A base port P such that UDP ports P..P+n-1 are free right now (best effort)."""
    return _free_port_block(n, lo, hi, udp=True)


@pytest.fixture
def make_launcher() -> Iterator[Callable[..., Launcher]]:
    """Factory: make_launcher(count=1, specs=None, **kw) -> a started Launcher on free ports."""
    started: list[Launcher] = []

    def make(count: int = 1, specs: list[VehicleSpec] | None = None, **kw: Any) -> Launcher:
        specs = specs or line_specs(count)
        kw.setdefault("base_port", free_port_block(max(s.sysid for s in specs)))
        launcher = Launcher(specs, **kw).start()
        started.append(launcher)
        return launcher

    yield make
    for launcher in started:
        launcher.stop()


@pytest.fixture(scope="module")
def px4(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """One real PX4 SITL+SIH instance at PX4's default home, for the module (tests marked px4 only)."""
    from px4_runner import px4_instances

    try:
        with px4_instances(tmp_path_factory.mktemp("px4"), [None]) as (inst,):
            yield inst
    except LookupError as e:
        pytest.skip(str(e))

