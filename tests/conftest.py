import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fleetutil import Procs  # noqa: E402

# no per-example deadline: a shared 2-core machine makes any example's time a matter of luck
settings.register_profile("suite", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("suite")


# Tests that run robots in real time (a fleet, an agent, a router): they need the cores to themselves,
# so the README's test command runs them alone, one at a time, after the rest (`-m fleet`), and only
# the rest in two processes (`-m "not fleet" -n 2`).  A test is one if it takes `procs` or lives in
# one of these modules (whose fleets are started otherwise).
FLEET_MODULES = frozenset({"test_dashboard", "test_live", "test_forkserver"})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "procs" in getattr(item, "fixturenames", ()) or item.module.__name__ in FLEET_MODULES:
            item.add_marker(pytest.mark.fleet)


@pytest.fixture(scope="session")
def compiled_kernel():
    """The ideal simulator's compiled kernel, compiled into numba's disk cache once per session (~10 s
    cold, a load after), before the first fleet test: a fleet's launcher then compares its run with
    the simulator through the kernel (`sim.fleet.outcome.compare_with_sim`) rather than the numpy
    path, which costs several seconds of each fleet test."""
    from sim.engine.ideal import kernel_cached, simulate
    from sim.scenario import load_scenario

    simulate(load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml"),
             duration_s=0.01, accelerate=True)
    assert kernel_cached()


@pytest.fixture
def procs(compiled_kernel):
    p = Procs()
    try:
        yield p
    finally:
        p.cleanup()
