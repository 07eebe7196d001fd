"""Probe (not a test): do bare Zenoh peers see every liveliness DELETE when a host carrying two
peers is cut off? Evidence for the peer-topology note in test_agents_netns.py.

No swarmd agent is involved: each member is netns_member.py (a plain session from the shipped
peer-multicast.json5, one liveliness token, state at 10 Hz). r00 and r01 sit on hosts 1 and 2, r02
and r03 share host 3; once the six direct TCP links exist, host 3's link is cut and the near
members' DELETEs for r02/r03 are collected for 6 s. Needs root.

    python tests/netns/partition_token_probe.py --trials 5
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from agent_hosts import REPO, RobotLan, namespaces_unavailable, tcp_links, zenoh_config_copy  # noqa: E402

MEMBER = Path(__file__).with_name("netns_member.py")
HOST_OF = {"r00": 1, "r01": 2, "r02": 3, "r03": 3}
PORT = {"r00": 7447, "r01": 7447, "r02": 7447, "r03": 7448}


class _Member:
    def __init__(self, lan: RobotLan, rid: str, workdir: Path, listen: str):
        cfg = zenoh_config_copy(workdir, "peer-multicast.json5",
                                {'"tcp/0.0.0.0:0"': f'"tcp/{listen}"', '"wlan0"': '"vh"'})
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", lan.ns(HOST_OF[rid]), sys.executable, str(MEMBER), "--config", str(cfg),
             "--mode", "peer", "--robot", rid, "--interface", "vh"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
        self.lines: list[list[str]] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.split())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def deletes_after(self, t: float) -> dict[str, float]:
        return {p[1].rsplit("/", 1)[-1]: float(p[2]) - t for p in list(self.lines)
                if len(p) >= 3 and p[0] == "DELETE" and float(p[2]) > t}


def trial(workdir: Path) -> dict[str, dict[str, float]]:
    """One cut; for r00 and r01, the far robots whose DELETE arrived and after how long."""
    lan = RobotLan(3)
    members: dict[str, _Member] = {}
    try:
        listen = {r: f"{lan.addr(HOST_OF[r])}:{PORT[r]}" for r in HOST_OF}
        members = {r: _Member(lan, r, workdir, listen[r]) for r in HOST_OF}
        deadline = time.monotonic() + 40
        while len(tcp_links(lan, members, listen)) < 6:
            if time.monotonic() > deadline:
                raise RuntimeError("the six direct links did not form within 40 s")
            time.sleep(0.2)
        time.sleep(1.0)
        t_cut = time.monotonic()
        lan.cut(3)
        time.sleep(6.0)
        return {r: {k: v for k, v in members[r].deletes_after(t_cut).items() if k in ("r02", "r03")}
                for r in ("r00", "r01")}
    finally:
        for m in members.values():
            m.proc.kill()
            m.proc.wait()
        lan.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    reason = namespaces_unavailable()
    if reason:
        print(f"cannot run: {reason}")
        return 2
    workdir = Path(os.environ.get("TMPDIR", "/tmp")) / f"partition-probe-{os.getpid()}"
    workdir.mkdir(parents=True, exist_ok=True)
    missed = 0
    for i in tqdm(range(args.trials), desc="cuts"):
        seen = trial(workdir)
        n_missed = sum(2 - len(v) for v in seen.values())
        missed += n_missed
        tqdm.write(f"trial {i + 1}: " + "; ".join(
            f"{r} saw DELETE " + (", ".join(f"{k} {v:.2f} s" for k, v in sorted(d.items())) or "none")
            for r, d in seen.items()))
    print(f"{missed} of {4 * args.trials} expected DELETEs never arrived")
    return 0


if __name__ == "__main__":
    sys.exit(main())
