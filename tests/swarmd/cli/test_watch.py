"""`swarm watch` end to end: real agents in the lockstep sim, the real `swarm watch` process, and
Debian's chromium driven by playwright. Robots appear and move on the page; the page's E-STOP
stops every robot. Screenshots are kept in test-artifacts/ (or $SWARM_TEST_ARTIFACTS).
Also: the access rules (token, host, JSON-only e-stop), the arena from a world file, and the
Foxglove live server."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from swarmd.zenoh_config import free_tcp_port

from console_helpers import REPO, LiveSim, run_swarm, swarm_cmd

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = Path(os.environ.get("SWARM_TEST_ARTIFACTS", REPO / "test-artifacts"))


class Watch:
    """`swarm watch ...` as a subprocess, up once its HTTP port answers."""

    def __init__(self, *args: str, port: int | None = None, env: dict | None = None):
        self.port = port or free_tcp_port()
        self.proc = subprocess.Popen(swarm_cmd() + ["watch", "--port", str(self.port), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, **(env or {})})
        self.url = f"http://127.0.0.1:{self.port}"

    def wait_up(self, timeout: float = 30.0, headers: dict | None = None) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"swarm watch exited {self.proc.returncode}: {self.proc.stderr.read()}")
            try:
                urllib.request.urlopen(urllib.request.Request(self.url + "/api/arena", headers=headers or {}), timeout=2)
                return
            except urllib.error.HTTPError:
                return  # it answers (401 without a token)
            except OSError:
                time.sleep(0.1)
        raise AssertionError("swarm watch did not come up")

    def stop(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            rc = self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        return rc, self.proc.stderr.read()


def get(url: str, headers: dict | None = None, data: bytes | None = None, method: str | None = None):
    req = urllib.request.Request(url, headers=headers or {}, data=data, method=method)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read(), dict(exc.headers)


def test_the_page_shows_robots_moving_and_its_estop_stops_every_robot():
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with LiveSim(4, tick_hz=20, upwind=True) as sim:
        watch = Watch("--endpoint", sim.endpoint, "--swarm", sim.swarm_id)
        try:
            watch.wait_up()
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1400, "height": 850})
                page.goto(watch.url + "/")
                page.wait_for_function("() => window.swarmWatch.frames > 3 && window.swarmWatch.doc.live === 4",
                                       timeout=20000)
                # robots appear: one row each, running, drawn from the live document
                rows = page.locator("#robots tbody tr")
                assert rows.count() == 4
                assert sorted(rows.nth(i).get_attribute("data-robot") for i in range(4)) == sim.robot_ids
                assert page.locator("#live").inner_text() == "4 live"
                assert page.locator("#conn").inner_text() == "live"  # the WebSocket push

                def page_poses() -> dict:
                    doc = page.evaluate("() => window.swarmWatch.doc")
                    return {r["robot"]: r["pose"] for r in doc["robots"]}

                before = page_poses()
                page.wait_for_timeout(1500)
                after = page_poses()
                moved = max(math.dist(before[r][:2], after[r][:2]) for r in before)
                assert moved > 0.01, f"robots did not move on the page ({moved} m)"
                truth = sim.world_poses()
                assert all(math.dist(after[r][:2], truth[r][:2]) < 0.5 for r in truth)
                doc = page.evaluate("() => window.swarmWatch.doc")
                assert doc["links"] and doc["delta_d_m"] > 0 and doc["formation_error_series"]
                page.screenshot(path=str(ARTIFACTS / "watch-running.png"))

                page.click("#estop-all")
                page.wait_for_function(
                    "() => window.swarmWatch.doc.robots.every(r => r.mode === 'estop')", timeout=15000)
                page.wait_for_function(
                    "() => document.getElementById('estop-status').textContent.includes('4/4 robots report e-stopped')",
                    timeout=5000)
                for i in range(4):
                    assert rows.nth(i).locator("td.mode").inner_text() == "estop"
                # every robot stops: after braking (v_max / a_max = 0.5 s) the world holds them still
                # while the lockstep clock goes on
                time.sleep(1.0)
                still, ticks = sim.world_poses(), sim.ticks
                time.sleep(1.5)
                later = sim.world_poses()
                assert sim.ticks > ticks + 10, "the sim stopped ticking"
                assert max(math.dist(still[r][:2], later[r][:2]) for r in still) < 1e-9
                doc = page.evaluate("() => window.swarmWatch.doc")
                assert sorted(e["robot"] for e in doc["events"] if e["kind"] == "estop") == sim.robot_ids
                assert len(doc["estops_sent"]) == 1 and doc["estops_sent"][0]["robot"] is None
                page.wait_for_timeout(500)
                page.screenshot(path=str(ARTIFACTS / "watch-estopped.png"))
                browser.close()
        finally:
            rc, err = watch.stop()
    assert rc == 0, err
    assert "swarm watch: stopped" in err
    assert (ARTIFACTS / "watch-running.png").stat().st_size > 10_000


@pytest.fixture(scope="module")
def sim():
    with LiveSim(3) as s:
        yield s


def test_access_token_host_check_and_json_only_estop(sim, tmp_path):
    token = "t0k3n-" + "x" * 20
    tf = tmp_path / "token"
    tf.write_text(token + "\n")
    watch = Watch("--endpoint", sim.endpoint, "--token-file", str(tf))
    try:
        watch.wait_up()
        assert get(watch.url + "/api/robots")[0] == 401
        assert get(watch.url + "/api/robots?token=wrong-wrong-wrong")[0] == 401
        status, body, _ = get(watch.url + "/api/robots", {"Authorization": f"Bearer {token}"})
        assert status == 200 and len(json.loads(body)["robots"]) == 3
        # ?token= once: a cookie for the page (HttpOnly, SameSite=Strict) and a redirect without it
        req = urllib.request.Request(watch.url + f"/?token={token}")
        opener = urllib.request.build_opener(type("NoRedirect", (urllib.request.HTTPRedirectHandler,),
                                                  {"redirect_request": lambda *a, **k: None}))
        try:
            opener.open(req, timeout=5)
            raise AssertionError("expected a redirect")
        except urllib.error.HTTPError as exc:
            assert exc.code == 303 and exc.headers["location"] == "/"
            cookie = exc.headers["set-cookie"]
            assert "httponly" in cookie.lower() and "samesite=strict" in cookie.lower()
        auth = {"Authorization": f"Bearer {token}"}
        # DNS rebinding: another Host is refused
        assert get(watch.url + "/api/robots", {**auth, "Host": "evil.example:80"})[0] == 400
        # an e-stop must be a JSON POST (a cross-site form cannot send one)
        status, _, _ = get(watch.url + "/api/estop", {**auth, "Content-Type": "application/x-www-form-urlencoded"},
                           data=b"robot=r00", method="POST")
        assert status == 415
        status, body, _ = get(watch.url + "/api/estop", {**auth, "Content-Type": "application/json"},
                              data=b'{"robot": "r99"}', method="POST")
        assert status == 400 and "r99" in json.loads(body)["error"]
        assert get(watch.url + "/api/estop", {"Content-Type": "application/json"}, data=b"{}", method="POST")[0] == 401
    finally:
        rc, err = watch.stop()
    assert rc == 0, err and token not in err

    proc = run_swarm("watch", "--host", "0.0.0.0", "--endpoint", sim.endpoint)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "access token" in proc.stderr
    proc = run_swarm("watch", "--host", "0.0.0.0", "--endpoint", sim.endpoint, "--foxglove", "--token-file", str(tf))
    assert proc.returncode == 2 and "--foxglove" in proc.stderr


def test_one_robot_estop_from_the_table_and_the_arena_of_a_world_file(sim, tmp_path):
    world = tmp_path / "world.json"
    world.write_text(json.dumps({"wind": {"speed_mps": 1.0}, "arena": {"obstacles": [[[5, 5], [6, 5], [6, 6]]]}}))
    watch = Watch("--endpoint", sim.endpoint, "--world", str(world))
    try:
        watch.wait_up()
        status, body, _ = get(watch.url + "/api/arena")
        arena = json.loads(body)["arena"]
        assert status == 200 and (arena["width"], arena["height"]) == (30.0, 40.0)
        assert len(arena["segments"]) == 4 + 3 and arena["source"] == [3.0, 20.0]
        status, body, _ = get(watch.url + "/api/estop", {"Content-Type": "application/json"},
                              data=b'{"robot": "r01"}', method="POST")
        assert status == 200 and json.loads(body)["sent"]["robot"] == "r01"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            doc = json.loads(get(watch.url + "/api/robots")[1])
            modes = {r["robot"]: r["mode"] for r in doc["robots"]}
            if modes["r01"] == "estop":
                break
            time.sleep(0.2)
        assert modes == {"r00": "running", "r01": "estop", "r02": "running"}
    finally:
        rc, err = watch.stop()
        from swarmd.messages import pack
        from swarmd import keys

        sim.swarm.session.put(keys.control(sim.swarm_id), pack("control", {"cmd": "start", "params": {}}))
    assert rc == 0, err


def test_foxglove_live_server_advertises_and_streams_the_swarm(sim):
    import websockets

    fport = free_tcp_port()
    watch = Watch("--endpoint", sim.endpoint, "--foxglove", "--foxglove-port", str(fport))
    try:
        watch.wait_up()

        async def talk():
            async with websockets.connect(f"ws://127.0.0.1:{fport}", subprotocols=["foxglove.sdk.v1"]) as ws:
                channels, info = {}, None
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline and not {"/robots/r00/pose", "/robots/r00/scan"} <= set(channels):
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
                    if msg["op"] == "serverInfo":
                        info = msg
                    elif msg["op"] == "advertise":
                        channels.update({c["topic"]: c for c in msg["channels"]})
                pose = channels["/robots/r00/pose"]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": pose["id"]}]}))
                while True:
                    data = await asyncio.wait_for(ws.recv(), 5)
                    if isinstance(data, bytes) and data[0] == 1:  # message data
                        return info, channels, data

        info, channels, data = asyncio.run(talk())
        assert info["name"].startswith("swarmd ")
        assert channels["/robots/r00/pose"]["schemaName"] == "foxglove.PoseInFrame"
        assert channels["/robots/r00/scan"]["schemaName"] == "foxglove.LaserScan"
        assert int.from_bytes(data[1:5], "little") == 7 and len(data) > 13
    finally:
        rc, err = watch.stop()
    assert rc == 0, err


def test_watch_counts_malformed_messages_and_bad_input_is_one_line(sim):
    from swarmd import keys

    watch = Watch("--endpoint", sim.endpoint)
    try:
        watch.wait_up()
        for _ in range(3):
            sim.swarm.session.put(keys.state(sim.swarm_id, "r00"), b"\xc1 not msgpack")
            sim.swarm.session.put(keys.event(sim.swarm_id, "r02"), b"\x93\x01\x02\x03")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            doc = json.loads(get(watch.url + "/api/robots")[1])
            if doc["console_drops"].get("state:not_msgpack", 0) >= 3 and doc["console_drops"].get("event:not_a_map", 0) >= 3:
                break
            time.sleep(0.2)
        assert doc["console_drops"]["state:not_msgpack"] >= 3 and doc["console_drops"]["event:not_a_map"] >= 3
        assert sorted(r["robot"] for r in doc["robots"]) == sim.robot_ids
        # its port is taken now: a second watch on it ends with one line
        t0 = time.monotonic()
        proc = run_swarm("watch", "--endpoint", sim.endpoint, "--port", str(watch.port))
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--port" in proc.stderr
        assert time.monotonic() - t0 < 15
    finally:
        rc, err = watch.stop()
    assert rc == 0, err
    proc = run_swarm("watch", "--endpoint", f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "1",
                     "--port", str(free_tcp_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "cannot open a Zenoh session" in proc.stderr
