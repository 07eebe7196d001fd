"""`swarm probe`: find and identify the robot's devices; `swarm gas-calibrate`: record clean-air R0.

    swarm probe [--roomba PORT] [--urg PORT] [--gas PORT] [--config robot.toml] [--json] [--move]

Each device is probed on its own; one that fails gets an "error" line saying what to check
(wrong baud, robot asleep, permission denied, no reply) and the exit status is 1. --move drives a
short, slow test (5 cm/s, 1 s forwards and 1 s back, stopping on any hazard) and reports the
odometry. Ports are pyserial URLs: a device node, a pty, or socket://host:port.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib

import numpy as np

from swarmd.driver import DriverFault
from swarmd.errors import ConfigError
from swarmd.progress import progress_bar



# ----------------------------------------------------------------- arguments

def _channel(text: str) -> dict:
    """NAME:MODEL:R_LOAD_OHM[:V_SUPPLY]"""
    parts = text.split(":")
    if not 3 <= len(parts) <= 4:
        raise argparse.ArgumentTypeError(f"--channel={text!r}: expected NAME:MODEL:R_LOAD_OHM[:V_SUPPLY]")
    try:
        ch = {"name": parts[0], "model": parts[1], "r_load_ohm": float(parts[2])}
        if len(parts) == 4:
            ch["v_supply"] = float(parts[3])
    except ValueError:
        raise argparse.ArgumentTypeError(f"--channel={text!r}: R_LOAD_OHM and V_SUPPLY must be numbers") from None
    return ch


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="robot config TOML: ports and gas channels from its [driver] table")
    p.add_argument("--gas", metavar="PORT", default=None, help="gas ADC bridge port")
    p.add_argument("--channel", action="append", type=_channel, default=None,
                   help="gas channel NAME:MODEL:R_LOAD_OHM[:V_SUPPLY] (repeat; default: tgs2620, 10 kOhm, 5 V each)")
    p.add_argument("--calibration", default=None, help="gas calibration JSON (R0 per channel)")


def register(subparsers) -> None:
    p = subparsers.add_parser("probe", help="find and identify the Roomba, URG and gas bridge",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--roomba", metavar="PORT", default=None, help="Roomba / Create 2 serial port")
    p.add_argument("--baud", type=int, default=None, help="Roomba baud (default: probe 115200, 57600, 19200)")
    p.add_argument("--urg", metavar="PORT", default=None, help="Hokuyo URG-04LX port")
    _add_common(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--move", action="store_true", help="drive a short, slow, bounded test (needs --roomba)")
    p.set_defaults(func=run_probe)

    c = subparsers.add_parser("gas-calibrate", help="record clean-air R0 of each gas channel into a JSON file")
    _add_common(c)
    c.add_argument("--seconds", type=float, default=60.0, help="recording time in clean air (default 60)")
    c.add_argument("--warmup", type=float, default=0.0, help="seconds to discard first (default 0)")
    c.add_argument("--out", required=True, help="calibration JSON to write")
    c.set_defaults(func=run_calibrate)


def _driver_table(path: str | None) -> dict:
    if not path:
        return {}
    from swarmd.config import CONFIG_FILE_LIMIT
    from swarmd.files import read_text

    try:
        doc = tomllib.loads(read_text(path, "--config", CONFIG_FILE_LIMIT))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--config", path, f"not a readable TOML file ({exc})") from None
    d = doc.get("driver", {})
    if not isinstance(d, dict):
        raise ConfigError("--config", path, "[driver] must be a table")
    return d


def _resolve(args) -> dict:
    """Ports and gas channels from the command line, falling back to --config."""
    d = _driver_table(args.config)
    out = {}
    for dev in ("roomba", "urg", "gas"):
        port = getattr(args, dev, None) or (d.get(dev) or {}).get("port")
        out[dev] = port
    gas_table = d.get("gas") or {}
    out["channels"] = args.channel or gas_table.get("channels")
    out["channels_origin"] = "--channel" if args.channel else "driver.gas.channels"
    out["calibration"] = args.calibration or gas_table.get("calibration")
    out["baud"] = getattr(args, "baud", None) or (d.get("roomba") or {}).get("baud")
    out["model"] = (d.get("roomba") or {}).get("model", "create2")
    return out


# ----------------------------------------------------------------- devices
# The drivers own the device logic (baud probing, SCIP handshake, mode decoding, line parsing):
# here they are only opened, asked to identify themselves, and printed.

def probe_roomba(port: str, baud: int | None = None, model: str = "create2", move: bool = False) -> dict:
    from drivers.roomba.base import RoombaBase

    ident = RoombaBase(port, baud, model).identify()
    info = ident.as_dict()
    if move:
        base = RoombaBase(port, ident.baud, model, v_max_mps=0.1)
        base.open()
        try:
            info["move"] = base.move_test()
        finally:
            base.close()
    return info


def probe_urg(port: str) -> dict:
    from drivers.urg.ranger import UrgRanger

    return UrgRanger(port).identify().as_dict()


def _gas_channels(port: str, r: dict, calibration: str | None) -> list:
    """The channels named on the command line or in the config; with none, as many default
    ones as the bridge says it has."""
    from drivers.gas.bridge import GasBridge
    from drivers.hardware import calibration_r0, gas_channels

    channels, origin = r["channels"], r["channels_origin"]
    if not channels:
        n = GasBridge(port, []).read_id().channels
        channels = [{"name": f"ch{i}"} for i in range(n)]
    return gas_channels(channels, calibration_r0(calibration, "--calibration"), origin)


def probe_gas(port: str, r: dict) -> dict:
    from drivers.gas.bridge import GasBridge

    return GasBridge(port, _gas_channels(port, r, r["calibration"])).identify().as_dict()


# ----------------------------------------------------------------- commands

def _error(exc: BaseException) -> dict:
    cause = getattr(exc, "cause", type(exc).__name__)
    detail = getattr(exc, "detail", "") or str(exc)
    return {"error": detail, "cause": cause}


def run_probe(args) -> int:
    r = _resolve(args)
    if not (r["roomba"] or r["urg"] or r["gas"]):
        raise ConfigError("--roomba/--urg/--gas", None, "name at least one port (or --config with ports)")
    if args.move and not r["roomba"]:
        raise ConfigError("--move", True, "needs --roomba")
    report: dict = {}
    jobs = [("roomba", lambda: probe_roomba(r["roomba"], r["baud"], r["model"], args.move)),
            ("urg", lambda: probe_urg(r["urg"])),
            ("gas", lambda: probe_gas(r["gas"], r))]
    for name, job in jobs:
        if not r[name]:
            continue
        try:
            report[name] = job()
        except (DriverFault, OSError) as exc:
            report[name] = _error(exc)
    ok = all("error" not in v for v in report.values())
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print_human(report)
    return 0 if ok else 1


def _print_human(report: dict) -> None:
    for name, info in report.items():
        if "error" in info:
            print(f"{name}: ERROR {info['error']}")
            continue
        if name == "roomba":
            print(f"roomba: {info['port']} at {info['baud']} baud, mode {info['oi_mode']}, "
                  f"battery {info['battery_voltage_v']:.2f} V {info['current_a']:+.3f} A "
                  f"{info['charge_mah']}/{info['capacity_mah']} mAh ({info['charging_state']})")
            print(f"  bumps {info['bumps']} wheel drops {info['wheel_drops']} cliffs {info['cliffs']}")
            print(f"  encoders {info['encoder_counts']}")
            if "move" in info:
                print(f"  move test: {info['move']}")
        elif name == "urg":
            print(f"urg: {info['model']} firmware {info['firmware']} serial {info['serial']}")
            print(f"  scan: {info['steps']} steps, {info['valid_returns']} valid, "
                  f"range {info['min_range_m']}..{info['max_range_m']} m over {info['fov_deg']} deg")
        elif name == "gas":
            print(f"gas: {info['bridge']} firmware {info['firmware']} at {info['rate_hz']} Hz")
            for ch in info["channels"]:
                print(f"  {ch['name']} ({ch['model']}): {ch['voltage_v']:.3f} V, Rs {ch['rs_ohm']} ohm, "
                      f"Rs/R0 {ch['rs_r0']} (R0 {ch['r0_source']})" + ("" if ch["in_range"] else "  OUT OF RANGE"))


def run_calibrate(args) -> int:
    try:
        return _calibrate(args)
    except DriverFault as exc:  # device trouble: one clear line, exit 1 (the dispatcher knows SwarmdError only)
        print(f"swarm gas-calibrate: error: {exc}", file=sys.stderr)
        return 1


def _calibrate(args) -> int:
    from drivers.gas import calibration as cal

    r = _resolve(args)
    if not r["gas"]:
        raise ConfigError("--gas", None, "name the gas bridge port (or --config with [driver.gas] port)")
    if not args.seconds > 0:
        raise ConfigError("--seconds", args.seconds, "must be > 0")
    if args.warmup < 0:
        raise ConfigError("--warmup", args.warmup, "must be >= 0")
    from drivers.gas.bridge import GasBridge

    bridge = GasBridge(r["gas"], _gas_channels(r["gas"], r, None))
    bridge.open()
    rows, last_seq = [], None
    try:
        t_start = time.monotonic()
        total = args.warmup + args.seconds
        with progress_bar(total=round(total, 1), unit="s", desc="gas calibration") as bar:
            while (now := time.monotonic()) - t_start < total:
                bar.n = round(min(now - t_start, total), 1)
                bar.refresh()
                g = bridge.latest()
                if g is not None and g.seq != last_seq:
                    last_seq = g.seq
                    if now - t_start >= args.warmup:
                        rows.append(g.rs_ohm.copy())
                time.sleep(0.02)
    finally:
        bridge.close()
    if not rows:
        raise DriverFault("stale:gas", f"no samples from {r['gas']} during {args.seconds:g} s")
    r0, spread = cal.clean_air_r0(np.array(rows))
    doc = cal.build([c.name for c in bridge.channels], [m.name for m in bridge.models], r0, spread, len(rows))
    cal.save(args.out, doc)
    for ch in doc["channels"]:
        note = "" if ch["settled"] else "  NOT SETTLED: warm it up longer and repeat"
        print(f"{ch['name']} ({ch['model']}): R0 {ch['r0_ohm']:.0f} ohm, spread {100 * ch['spread']:.2f} %{note}")
    print(f"wrote {args.out} ({len(rows)} samples)")
    return 0
