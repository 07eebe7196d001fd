"""`swarm watch`: a live web view of a running swarm, with an e-stop button.

    swarm watch [--port 8080] [--host 127.0.0.1] [--world FILE | --map YAML] [--foxglove]
                [--endpoint E] [--zenoh-config F] [--user U --password-file F] [--swarm S]

Open http://127.0.0.1:8080/ : the arena (or map), every robot with its heading, the neighbour
links within Delta_d, the wind, detections and gas readings, the formation error over time, the
event log, and a big E-STOP button (plus one per robot). The page draws from `/api/robots` (JSON,
pushed every 0.2 s on the WebSocket `/ws`); `/api/arena` has the walls and obstacles.

The server is starlette on uvicorn (no hand-written HTTP). It binds 127.0.0.1 unless --host says
otherwise, and any other address needs an access token (--token-file FILE, or the environment
variable SWARM_WATCH_TOKEN): then every request must carry it, as `?token=...` once (the page
keeps it in a cookie), as `Authorization: Bearer ...`, or in that cookie. E-stop requests must be
JSON POSTs, which a page from another site cannot send without the browser asking first, and
requests naming another host (DNS rebinding) are refused.

The e-stop goes out through `swarmd.cli.emergency.send_estop` (acknowledged, re-sent until every
robot acknowledges, like `swarm estop`) on the view's own session: under
deploy/zenoh/router-secure.json5 open it with the supervisor's credentials, or the router drops
it. `--foxglove` also serves Foxglove's live WebSocket protocol (port --foxglove-port, 8765) with
the channels of `swarm record`, on 127.0.0.1 only (that protocol has no access token).
"""

from __future__ import annotations

import argparse
import asyncio
import hmac
import ipaddress
import json
import math
import os
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from swarmd.cli.connect import add_connection_arguments, find_swarm, open_console_session
from swarmd.cli.emergency import send_estop
from swarmd.cli.live import SwarmView
from swarmd.errors import ConfigError

STATIC = Path(__file__).resolve().parent / "watch_static"
PUSH_PERIOD_S = 0.2
SERIES_PERIOD_S = 0.5  # formation error sampled twice a second, like the sim's summary
SERIES_KEPT = 1200  # 10 minutes
EVENTS_SHOWN = 200
TOKEN_COOKIE = "swarm_watch_token"
#: A state older than this is not drawn as current (its robot shown as stale).
STALE_S = 3.0


def _port(name: str):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: not a port number") from None
        if not 1 <= v <= 65535:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be from 1 to 65535")
        return v

    return parse


def _metres(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: not a number") from None
        if not (math.isfinite(v) and 0 < v <= 1000):
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a distance > 0 and <= 1000 m")
        return v

    return parse


def register(subparsers) -> None:
    p = subparsers.add_parser("watch", help="live web view of a swarm with an e-stop button (and Foxglove)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; others need a token)")
    p.add_argument("--port", type=_port("--port"), default=8080, help="HTTP port (default 8080)")
    p.add_argument("--token-file", default=None, metavar="FILE",
                   help="access token (first line); or set SWARM_WATCH_TOKEN. Required off loopback")
    arena = p.add_mutually_exclusive_group()
    arena.add_argument("--world", default=None, help="world config (TOML/JSON) whose arena, obstacles and source to draw")
    arena.add_argument("--map", default=None, help="ROS map_server YAML to draw as the arena")
    p.add_argument("--law", default="eq9", help="spacing law for D1 and Delta_d: eq9 | eq8 | PATH.json (default eq9)")
    p.add_argument("--d1", type=_metres("--d1"), default=None, help="fixed D1, m (default: the law at the measured wind)")
    p.add_argument("--foxglove", action="store_true", help="also serve Foxglove's live WebSocket protocol")
    p.add_argument("--foxglove-port", type=_port("--foxglove-port"), default=8765, help="its port (default 8765)")
    add_connection_arguments(p)
    p.set_defaults(func=cmd_watch)


# ---------------------------------------------------------------- the model behind the page
class LiveModel:
    """The JSON the page draws: robots, neighbour links within Delta_d, wind, formation error, events."""

    def __init__(self, view: SwarmView, *, law, d1_m: float | None, arena: dict | None, session=None):
        from swarmd.control import ControlParams

        self.view = view
        self.session = session
        self.law = law
        self.params = ControlParams(d1_m=d1_m)
        self.arena = arena
        self.series: deque[tuple[float, float]] = deque(maxlen=SERIES_KEPT)
        self.estops: deque[dict] = deque(maxlen=50)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="watch-series", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)

    @staticmethod
    def _current(rows: list[dict]) -> list[dict]:
        return [r for r in rows if r["alive"] and r["pose"] is not None and (r["last_heard_s"] or 0) < STALE_S]

    def geometry(self, rows: list[dict]) -> dict:
        """Mean measured wind, D1 and Delta_d for it, the links and the formation error now."""
        from swarmd.control import formation_error

        cur = self._current(rows)
        winds = np.array([r["wind"] for r in cur if r["wind"] is not None]) if cur else np.zeros((0, 2))
        mean = winds.mean(axis=0) if len(winds) else np.zeros(2)
        speed = float(np.hypot(*mean))
        d1, _d2, delta_d = self.params.distances(speed, self.law)
        pos = np.array([r["pose"][:2] for r in cur]) if cur else np.zeros((0, 2))
        links = []
        for i in range(len(cur)):
            for j in range(i + 1, len(cur)):
                if float(np.hypot(*(pos[i] - pos[j]))) <= delta_d:
                    links.append([cur[i]["robot"], cur[j]["robot"]])
        err = None
        if len(cur) >= 2 and speed > 1e-6:
            err = float(formation_error(pos, mean / speed, d1)["error"])
        return {"wind_mean": [float(mean[0]), float(mean[1])], "wind_speed_mps": speed, "d1_m": float(d1),
                "delta_d_m": float(delta_d), "links": links, "formation_error": err}

    def _sample(self) -> None:
        while not self._stop.wait(SERIES_PERIOD_S):
            try:
                g = self.geometry(self.view.rows())
            except Exception:  # a bad law or a degenerate geometry must not end the sampling
                continue
            if g["formation_error"] is not None:
                self.series.append((time.time() - self.view.started_wall, g["formation_error"]))

    def snapshot(self) -> dict:
        """The document served at /api/robots and pushed on /ws."""
        snap = self.view.snapshot(include_lost=True)
        broadcast = snap.pop("wind")
        g = self.geometry(snap["robots"])
        with self.view._lock:
            events = list(self.view.events)[-EVENTS_SHOWN:]
        return {
            **snap,
            **g,
            "wind_broadcast": broadcast,
            "formation_error_series": list(self.series),
            "events": events,
            "estops_sent": list(self.estops),
            "live": len([r for r in snap["robots"] if r["alive"]]),
        }

    def estop(self, robot: str | None) -> dict:
        if robot is not None and robot not in self.view.robots:
            raise ConfigError("robot", robot, f"not a robot of swarm {self.view.swarm}")
        outcome = send_estop(self.session, self.view.swarm, robot)
        sent = {"id": outcome.id, "robot": robot, "wall": time.time(),
                "acknowledged": sorted(r for r, a in outcome.acks.items() if a is not None),
                "not_acknowledged": sorted(r for r, a in outcome.acks.items() if a is None)}
        self.estops.append(sent)
        return sent


def arena_of(world: str | None, map_yaml: str | None) -> dict | None:
    """Walls and obstacles as line segments, and the plume source, from --world or --map."""
    if not (world or map_yaml):
        return None
    from sim.arena import Arena, load_map, resolve_map_path
    from sim.config import WorldConfig

    source = None
    if world:
        cfg = WorldConfig.from_file(world)
        arena = Arena.from_config(cfg.arena)
        source = [float(v) for v in cfg.plume.source_xy] if cfg.plume.source_xy is not None else None
    else:
        try:
            grid = load_map(resolve_map_path(map_yaml))
        except OSError as exc:
            raise ConfigError("--map", map_yaml, f"cannot read ({exc.strerror or exc})") from None
        rows, cols = grid.occupied.shape
        arena = Arena(grid.origin[0] + cols * grid.resolution, grid.origin[1] + rows * grid.resolution, grid=grid)
    return {"width": arena.width, "height": arena.height, "segments": np.round(arena.segments, 4).tolist(),
            "source": source}


# ---------------------------------------------------------------- access
def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def read_token(path: str | None) -> str | None:
    if path:
        from swarmd.files import KIB, read_text

        lines = read_text(path, "--token-file", limit=4 * KIB).splitlines()
        token = lines[0].strip() if lines else ""
        if len(token) < 16:
            raise ConfigError("--token-file", path, "the token (first line) must be at least 16 characters")
        return token
    env = os.environ.get("SWARM_WATCH_TOKEN", "").strip()
    if env and len(env) < 16:
        raise ConfigError("SWARM_WATCH_TOKEN", "<set>", "must be at least 16 characters")
    return env or None


def build_app(model: LiveModel, *, token: str | None, host: str, port: int):
    """The starlette application: page, static assets, /api/robots, /api/arena, /api/estop, /ws."""
    from starlette.applications import Starlette
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware
    from starlette.requests import HTTPConnection, Request
    from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, RedirectResponse
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket, WebSocketDisconnect

    def authorised(conn: HTTPConnection) -> bool:
        if token is None:
            return True
        given = [conn.query_params.get("token"), conn.cookies.get(TOKEN_COOKIE)]
        auth = conn.headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given.append(auth[7:].strip())
        return any(g and hmac.compare_digest(g.encode(), token.encode()) for g in given)

    def denied() -> PlainTextResponse:
        return PlainTextResponse("access token required (?token=...)", status_code=401)

    async def page(request: Request):
        if not authorised(request):
            return denied()
        if token is not None and request.query_params.get("token"):
            resp = RedirectResponse("/", status_code=303)  # keep the token out of the address bar
            resp.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
            return resp
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def robots(request: Request):
        if not authorised(request):
            return denied()
        return JSONResponse(model.snapshot(), headers={"Cache-Control": "no-store"})

    async def arena(request: Request):
        if not authorised(request):
            return denied()
        return JSONResponse({"swarm": model.view.swarm, "arena": model.arena})

    async def estop(request: Request):
        if not authorised(request):
            return denied()
        if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
            return JSONResponse({"error": "an e-stop is a JSON POST"}, status_code=415)
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            return JSONResponse({"error": "the body is not JSON"}, status_code=400)
        robot = body.get("robot") if isinstance(body, dict) else None
        if robot is not None and not isinstance(robot, str):
            return JSONResponse({"error": "robot must be a robot id or null"}, status_code=400)
        try:
            sent = await asyncio.get_running_loop().run_in_executor(None, model.estop, robot)
        except ConfigError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        except Exception as exc:  # the session closed, Zenoh refused the put
            return JSONResponse({"error": f"e-stop not sent: {exc}"}, status_code=503)
        return JSONResponse({"sent": sent})

    async def ws(websocket: WebSocket):
        if not authorised(websocket):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        try:
            while True:
                await websocket.send_text(json.dumps(model.snapshot()))
                await asyncio.sleep(PUSH_PERIOD_S)
        except (WebSocketDisconnect, RuntimeError, OSError):
            return

    allowed = ["127.0.0.1", "localhost", "::1", "[::1]"] if _is_loopback(host) else ["*"]
    return Starlette(
        routes=[
            Route("/", page),
            Route("/api/robots", robots),
            Route("/api/arena", arena),
            Route("/api/estop", estop, methods=["POST"]),
            WebSocketRoute("/ws", ws),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ],
        middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=allowed)],
    )


# ---------------------------------------------------------------- command
def cmd_watch(args) -> int:
    import sys

    import uvicorn

    from swarmd.law import resolve_law

    token = read_token(args.token_file)
    if not _is_loopback(args.host) and token is None:
        raise ConfigError("--host", args.host, "binding beyond loopback needs an access token "
                          "(--token-file FILE or SWARM_WATCH_TOKEN)")
    if args.foxglove and not _is_loopback(args.host):
        raise ConfigError("--foxglove", args.host, "Foxglove's protocol has no access token: it is served on "
                          "loopback only (watch on 127.0.0.1, or tunnel the port)")
    law = resolve_law(args.law)
    arena = arena_of(args.world, args.map)
    _check_port_free(args.host, args.port, "--port")
    if args.foxglove:
        _check_port_free("127.0.0.1", args.foxglove_port, "--foxglove-port")
    session = open_console_session(args)
    fox_server = recorder = None
    try:
        swarm, live = find_swarm(session, args)
        with SwarmView(session, swarm) as view:
            model = LiveModel(view, law=law, d1_m=args.d1, arena=arena, session=session)
            try:
                if args.foxglove:
                    fox_server, recorder = _start_foxglove(session, swarm, view, args.foxglove_port)
                app = build_app(model, token=token, host=args.host, port=args.port)
                where = f"http://{args.host if ':' not in args.host else f'[{args.host}]'}:{args.port}/"
                print(f"swarm watch: swarm {swarm} ({len(live)} robots) on {where}"
                      + (" (token required)" if token else "")
                      + (f"; Foxglove on ws://127.0.0.1:{args.foxglove_port}" if fox_server else "")
                      + "; stop with Ctrl-C", file=sys.stderr, flush=True)
                config = uvicorn.Config(app, host=args.host, port=args.port, log_level="warning",
                                        ws="websockets-sansio", lifespan="off", access_log=False)
                _Server(config).run()
                print("swarm watch: stopped", file=sys.stderr, flush=True)
            finally:
                if recorder is not None:
                    recorder.close()
                if fox_server is not None:
                    fox_server.stop()
                model.close()
    finally:
        session.close()
    return 0


def _server_class():
    import contextlib
    import signal

    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server, ending on SIGINT/SIGTERM by returning (so the session and the Foxglove
        server are closed and the exit status is 0) instead of re-raising the signal afterwards."""

        @contextlib.contextmanager
        def capture_signals(self):
            def stop(signum, frame):
                self.should_exit = True

            previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for s, h in previous.items():
                    signal.signal(s, h)

    return Server


def _Server(config):
    return _server_class()(config)


def _check_port_free(host: str, port: int, field: str) -> None:
    """Fail with one line now rather than with uvicorn's log after the swarm was found."""
    import socket

    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host.strip("[]"), port))
        except OSError as exc:
            raise ConfigError(field, f"{host}:{port}", f"cannot listen there ({exc.strerror})") from None


def _start_foxglove(session, swarm: str, view: SwarmView, port: int):
    import foxglove

    from swarmd.cli.mcap_log import SwarmLog
    from swarmd.cli.record import Recorder

    ctx = foxglove.Context()
    log = SwarmLog(ctx)
    server = foxglove.start_server(name=f"swarmd {swarm}", host="127.0.0.1", port=port, context=ctx)
    return server, Recorder(session, swarm, log, view=view)
