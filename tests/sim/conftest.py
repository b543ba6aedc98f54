import pytest

from sim_core import load_params, load_scenario, simulate


@pytest.fixture(scope="session")
def params():
    return load_params()


@pytest.fixture(scope="session")
def nominal(params):
    """The nominal 5 s snap-start, run once for the whole session."""
    return simulate(load_scenario("snap_start"), params)
