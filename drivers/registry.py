"""Choose a body by the `kind` of the config's [driver] table."""

from __future__ import annotations

from drivers.base import Driver
from swarmd.errors import ConfigError
from swarmd.messages import DropCounter

KINDS = ("sim", "hardware")


def make_driver(driver_cfg: dict, session, swarm_id: str, robot_id: str, drops: DropCounter | None = None) -> Driver:
    """Build (not open) the driver for a validated agent config's [driver] table."""
    kind = driver_cfg.get("kind")
    if kind == "sim":
        extra = set(driver_cfg) - {"kind"}
        if extra:
            raise ConfigError(f"driver.{sorted(extra)[0]}", driver_cfg[sorted(extra)[0]], "unknown field for kind='sim'")
        from drivers.sim_client import SimDriver

        return SimDriver(session, swarm_id, robot_id, drops)
    if kind == "hardware":
        from drivers.hardware import HardwareDriver

        return HardwareDriver(driver_cfg, zenoh_session=session, swarm_id=swarm_id, robot_id=robot_id)
    raise ConfigError("driver.kind", kind, f"must be one of {', '.join(KINDS)}")
