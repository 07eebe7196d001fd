"""The robots' LAN for the network-namespace tests: three hosts on one bridge (agent_hosts.RobotLan)."""

import pytest

from agent_hosts import RobotLan, require_namespaces


@pytest.fixture
def lan():
    require_namespaces()
    net = RobotLan(3)
    yield net
    net.close()
    assert net.leftovers() == [], "namespaces left behind"
