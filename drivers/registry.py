"""The driver kinds this package provides, added to the core's table (swarmd.driver) on import.

    kind = "sim"       the lockstep sim driver (drivers/sim_client.py): no other fields
    kind = "hardware"  a real robot composed from the [driver] table (drivers/hardware.py)

Builders import their modules lazily, so that importing `drivers` stays cheap.
"""

from __future__ import annotations

from swarmd.driver import DriverKind, register_kind
from swarmd.errors import ConfigError


def _validate_sim(table: dict) -> None:
    extra = sorted(set(table) - {"kind"})
    if extra:
        raise ConfigError(f"driver.{extra[0]}", table[extra[0]], "unknown field for kind='sim'")


def _build_sim(table, session, swarm_id, robot_id, drops):
    from drivers.sim_client import SimDriver

    return SimDriver(session, swarm_id, robot_id, drops)


def _validate_hardware(table: dict) -> None:
    from drivers.hardware import validate_config

    validate_config(table)


def _build_hardware(table, session, swarm_id, robot_id, drops):
    from drivers.hardware import HardwareDriver

    return HardwareDriver(table, zenoh_session=session, swarm_id=swarm_id, robot_id=robot_id)


def _hardware_files(table: dict) -> list[tuple[str, str]]:
    from drivers.hardware import named_files

    return named_files(table)


SIM = DriverKind("sim", _validate_sim, _build_sim)
HARDWARE = DriverKind("hardware", _validate_hardware, _build_hardware, _hardware_files)

for _kind in (SIM, HARDWARE):
    register_kind(_kind)

KINDS = tuple(k.name for k in (SIM, HARDWARE))
