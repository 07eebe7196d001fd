import pytest

from sim.processes import SimSwarm


@pytest.fixture(scope="module")
def swarm3():
    """Three real agent processes around one sim server, reused by the tests of a module."""
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as s:
        yield s
