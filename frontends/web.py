"""The choreographer's tablet page (`duet run --web`, `duet web --connect`): the stage in a
browser, steered by touch.

A `WebServer` serves one page (``frontends/page/``: HTML, CSS and JavaScript written here, no
build step) and a WebSocket on the same port, from an asyncio loop on a thread of its own, so
the engine's tick never waits for it. Its `Source` is the show in this process (`ShowSource`:
the newest snapshot, requests applied between ticks like the network's) or one running
elsewhere (`RemoteSource`: a `RemoteEngine`, as any remote frontend).

State goes to each page at its own rate (30 Hz unless it asks ``?rate=60``) from one "latest
frame" slot: every send takes the newest snapshot, encoded once for all pages, so a slow
tablet skips frames and never holds back the show or the other pages. The show's facts (the
stage, skeletons, modes and their parameters, the dancers) go in a ``setup`` message on
connecting and whenever they change. Commands come back as JSON, the control channel's
requests (`pyengine.show.control`) with an ``id``; each is answered with its `Reply`.

Beyond loopback the page needs the show's access token: the link printed at start carries it
after ``#`` (never sent in a request line, so no server or proxy logs it), the page takes it
out of the address bar and trades it, in a header, for a cookie (``HttpOnly``,
``SameSite=Strict``). Without it nothing of the show is served: no page, no state, no
commands. On loopback no token is asked, but only loopback host names are answered (a web
site cannot reach the page by pointing a name of its own at 127.0.0.1) and, always, a
WebSocket from another site's page is refused.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import json
import math
import secrets
import socket
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol
from urllib.parse import parse_qs, urlsplit

from frontends import bones, grid_lines
from pyengine.net import LOOPBACK, is_loopback_host
from pyengine.show.addresses import DEFAULT_WEB_PORT, web_address
from pyengine.show.codec import to_plain
from pyengine.show.control import (
    PLAYBACK_SPEEDS,
    ControlError,
    Modes,
    Reply,
    decode_request_json,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from websockets.asyncio.server import ServerConnection
    from websockets.http11 import Request as HttpRequest
    from websockets.http11 import Response

    from pyengine.records import ModeSpec, Telemetry, TickSnapshot
    from pyengine.show.control import Request
    from pyengine.show.remote import RemoteEngine
    from pyengine.show.server import Show

    Latest = tuple[TickSnapshot, Telemetry]

DEFAULT_RATE = 30
"""Frames a second a page gets unless it asks for more."""
MAX_RATE = 60
"""The most frames a second a page may ask for (``?rate=N``)."""
REPLY_TIMEOUT = 2.0
"""Seconds a command waits for the engine before the page is told it did not answer."""
MAX_MESSAGE = 64 * 1024
"""The largest message a page may send (a command is a few hundred bytes)."""
SEND_BUFFER = 16 * 1024
"""Bytes a page's connection holds unsent, in the kernel and again in the server (a few
frames): a tablet back from a Wi-Fi stall gets the present, not seconds of stale frames."""
PING_INTERVAL = 5.0
"""Seconds between keep-alive pings: a tablet that left the Wi-Fi is dropped within three."""
PAGE = Path(__file__).with_name("page")
"""The page's files."""
_FILES = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/page.js": ("page.js", "text/javascript; charset=utf-8"),
}
"""What is served with the token (or on loopback)."""
_OPEN = {
    "/unlock.js": ("unlock.js", "text/javascript; charset=utf-8"),
    "/page.css": ("page.css", "text/css; charset=utf-8"),
}
"""What is served without it: the script that trades a link's token for the cookie, and
the style sheet."""
_UNLOCK = "unlock.html"
"""The page `/` answers without the token (status 401): it holds nothing of the show."""
TOKEN_FILE = "web.token"
"""The token kept in the cache folder, so a tablet's cookie outlives a restart."""
_HEADERS = (
    ("Cache-Control", "no-store"),
    ("X-Content-Type-Options", "nosniff"),
    ("Referrer-Policy", "no-referrer"),
    ("X-Frame-Options", "DENY"),
    (
        "Content-Security-Policy",
        "default-src 'self'; connect-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
    ),
)


class Source(Protocol):
    """Where the page's state comes from and its commands go."""

    def latest(self) -> Latest | None:
        """The newest snapshot and telemetry (the same object until a newer one comes)."""

    def request(self, request: Request) -> Reply:
        """Apply one request and answer it (blocking; called off the server's loop)."""


class ShowSource:
    """The show in this process."""

    def __init__(self, show: Show, timeout: float = REPLY_TIMEOUT) -> None:
        self.show, self.timeout = show, timeout

    def latest(self) -> Latest | None:
        return self.show.latest()

    def request(self, request: Request) -> Reply:
        done = threading.Event()
        answer: list[Reply] = []

        def reply(r: Reply) -> None:
            answer.append(r)
            done.set()

        self.show.submit(request, reply)
        if not done.wait(self.timeout):
            return Reply(ok=False, error=f"the engine did not answer within {self.timeout:g} s")
        return answer[0]


class RemoteSource:
    """A show elsewhere, through its publishing and control channels."""

    def __init__(self, remote: RemoteEngine) -> None:
        self.remote = remote

    def latest(self) -> Latest | None:
        return self.remote.latest(wait=0.0)

    def request(self, request: Request) -> Reply:
        from pyengine.show.remote import EngineUnreachable

        try:
            return self.remote.request(request)
        except EngineUnreachable as e:
            return Reply(ok=False, error=str(e))
        except ValueError as e:  # the engine's refusal, its own words
            return Reply(ok=False, error=str(e))


def _number(v: Any) -> Any:
    """A mode parameter as JSON can carry it (a plugin's may be anything)."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return round(f, 6) if math.isfinite(f) else None


def _xz(positions: Any) -> list[float]:
    """Joint positions seen from above, flat ``x0, z0, x1, z1...``, to the millimetre."""
    import numpy as np

    out: list[float] = np.round(np.asarray(positions)[:, [0, 2]].astype(float), 3).ravel().tolist()
    return out


def _hex(colour: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(max(0, min(255, int(c))) for c in colour))


def setup_key(tel: Telemetry) -> tuple[Any, ...]:
    """What the setup message is made of: a new one goes out when this changes."""
    return (
        tel.stage,
        tel.parents,
        tel.carrier,
        tel.performer_parents,
        tel.dancers,
        tel.modes,
        tel.source,
        tel.beats_per_measure,
        tel.target_rate,
        tel.downstage,
    )


def setup_message(
    tel: Telemetry, modes: Sequence[ModeSpec] = (), rate: int = DEFAULT_RATE
) -> dict[str, Any]:
    """The show's facts a page draws and steers with: the stage and where the audience is,
    the skeletons' bones, the dancers and their colours, every mode the engine offers with
    its parameters (``modes``: the engine's answer to `Modes`, the core's table; a mode not
    in it gets a button and no sliders), the grid lines."""
    specs = {m.name: m for m in modes}
    offered = []
    for name in tel.modes:
        spec = specs.get(name)
        params = [] if spec is None else [to_plain(p) for p in spec.params]
        offered.append({"name": name, "doc": "" if spec is None else spec.doc, "params": params})
    w, d = tel.stage
    perf = tel.performer_parents
    return {
        "t": "setup",
        "stage": [w, d],
        "downstage": list(tel.downstage),
        "grid": [grid_lines(w), grid_lines(d)],
        "bones": bones(tel.parents, tel.carrier),
        "performer_bones": None if perf is None else bones(perf),
        "dancers": [{"name": x.name, "colour": _hex(x.colour)} for x in tel.dancers]
        or [{"name": "dancer", "colour": _hex(tel.colour("dancer"))}],
        "modes": offered,
        "tick_rate": tel.target_rate,
        "beats_per_measure": tel.beats_per_measure,
        "source": tel.source,
        "rate": rate,
        "speeds": list(PLAYBACK_SPEEDS),
    }


def warnings_of(snap: TickSnapshot, tel: Telemetry) -> list[str]:
    """What the operator must see now: the engine's note (a late or failed plugin, a refused
    request), a stale performer, a dancer off stage, Motive lost, a failing output."""
    out = []
    if snap.note:
        out.append(snap.note)
    p = snap.performer
    if p is not None and p.stale:
        out.append(f"the performer is stale: no data for {p.age:.1f} s")
    for d in snap.dancers:
        if d.off_stage[0] > 0:
            out.append(f"{d.dancer} is {d.off_stage[0]:.2f} m off the stage")
    n = tel.natnet
    if n is not None and not n.connected:
        out.append(f"Motive is not connected ({n.last_error or n.server})")
    for o in tel.outputs:
        if o.failures:
            out.append(f"output {o.kind} {o.target} is failing: {o.last_error}")
    return out


def frame_message(snap: TickSnapshot, tel: Telemetry) -> dict[str, Any]:
    """One tick as a page draws it: every dancer (from above), the performer, the clock,
    the engine's state and the warnings."""
    dancers = []
    for d in snap.dancers:
        dancers.append(
            {
                "name": d.dancer,
                "mode": d.mode,
                "params": {k: _number(v) for k, v in d.mode_params.items()},
                "target": None if d.target is None else [d.target[0], d.target[1]],
                "arrived": d.arrived,
                "root": [round(d.root[0], 4), round(d.root[2], 4)],
                "heading": round(d.heading, 4),
                "joints": _xz(d.positions),
                "clip": d.clip,
                "off": d.off_stage[0],
            }
        )
    p = snap.performer
    performer = None
    if p is not None:
        performer = {
            "pos": [round(p.position[0], 4), round(p.position[1], 4)],
            "vel": [round(p.velocity[0], 4), round(p.velocity[1], 4)],
            "stale": p.stale,
            "joints": None if p.pose is None else _xz(p.pose),
        }
    c = snap.clock
    clock = None
    if c is not None:
        clock = {
            "bpm": round(c.bpm, 3),
            "beat": round(c.beat, 4),
            "beats": c.beats_per_measure,
            "source": c.source,
            "confidence": round(c.confidence, 3),
        }
    return {
        "t": "frame",
        "tick": snap.tick,
        "time": round(snap.time, 4),
        "paused": tel.paused,
        "rate": round(tel.actual_rate, 1),
        "gestures_on": snap.gestures_on,
        "gestures_read": snap.gestures_read,
        "gesture": None if snap.gesture is None else snap.gesture.name,
        "dancers": dancers,
        "performer": performer,
        "clock": clock,
        "warnings": warnings_of(snap, tel),
        "playback": None if tel.playback is None else to_plain(tel.playback),
    }


def reply_message(reply: Reply, ident: Any) -> dict[str, Any]:
    """A command's answer, with the id the page gave it."""
    return {"t": "reply", "id": ident, **to_plain(reply)}


def keep_token(folder: Path) -> str:
    """The show's access token, kept in ``folder`` (made, readable by its owner only, the
    first time), so the tablets' cookies outlive a restart of the show."""
    path = folder / TOKEN_FILE
    with contextlib.suppress(OSError):
        text = path.read_text(encoding="ascii").strip()
        if len(text) >= 16:
            return text
    folder.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(18)
    tmp = path.with_suffix(".tmp")
    tmp.touch(mode=0o600)
    tmp.write_text(token + "\n", encoding="ascii")
    tmp.replace(path)
    return token


@dataclass
class _Page:
    """One connected page."""

    rate: int
    sent: int = 0


class WebServer:
    """The page and its WebSocket on ``address`` (``[HOST:]PORT``; loopback unless a host
    is given), fed by ``source``.

    ``token`` is required to listen beyond loopback (``require_token`` forces it on loopback
    too, for tests); ``rate`` is the frames a second a page gets unless it asks."""

    def __init__(
        self,
        source: Source,
        address: str | int = DEFAULT_WEB_PORT,
        *,
        rate: int = DEFAULT_RATE,
        token: str | None = None,
        require_token: bool | None = None,
        events: Callable[[str], object] | None = None,
    ) -> None:
        self.source = source
        self.events = events
        """Told when a page comes and goes (a show log keeps it)."""
        self.host, self.port = web_address(address)
        if not 1 <= rate <= MAX_RATE:
            raise ValueError(f"web rate {rate}: 1 to {MAX_RATE} frames a second")
        self.rate = rate
        self.require_token = (
            not is_loopback_host(self.host) if require_token is None else require_token
        )
        if self.require_token and not token:
            raise ValueError(
                f"serving the page on {self.host} (beyond loopback) needs an access token"
            )
        self.token = token
        self.pages: dict[int, _Page] = {}
        """The pages connected now, by connection."""
        self.commands = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="duet-web-cmd")
        self._frame: tuple[object, str] | None = None
        self._setup: tuple[tuple[Any, ...], int, str] | None = None
        self._specs: tuple[tuple[str, ...], tuple[ModeSpec, ...]] | None = None
        """The engine's modes with their parameters, for the modes it offers."""
        self._files: dict[str, bytes] = {}

    @property
    def cookie(self) -> str:
        """The cookie's name: one a port, so two shows on one machine keep theirs apart."""
        return f"duet_web_{self.port}"

    # -- running ------------------------------------------------------------------------------

    def start(self) -> WebServer:
        """Listen (on a thread of its own); OSError says why it cannot."""
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=lambda: asyncio.run(self._main(ready, failure)), name="duet-web", daemon=True
        )
        self._thread.start()
        ready.wait(10.0)
        if failure or not ready.is_set():
            self._thread.join(1.0)
            why = failure[0] if failure else "it did not start in 10 s"
            raise OSError(f"cannot serve the page on {self.host}:{self.port}: {why}")
        return self

    async def _main(self, ready: threading.Event, failure: list[BaseException]) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        try:
            async with serve(
                self._connection,
                self.host,
                self.port,
                process_request=self._http,
                max_size=MAX_MESSAGE,
                write_limit=SEND_BUFFER,
                compression=None,  # frames are small; deflating each for each page costs more
                ping_interval=PING_INTERVAL,
                ping_timeout=2 * PING_INTERVAL,
                server_header=None,
            ) as server:
                self.port = server.sockets[0].getsockname()[1]
                ready.set()
                await self._stopping.wait()
        except OSError as e:
            failure.append(e)
            ready.set()

    def stop(self) -> None:
        """Close every page's connection (they reconnect to the next show) and stop."""
        if self._loop is not None and self._stopping is not None:
            with contextlib.suppress(RuntimeError):  # the loop already ended
                self._loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            self._thread.join(5.0)
        self._pool.shutdown(wait=False, cancel_futures=True)

    def __enter__(self) -> WebServer:
        return self if self._thread is not None else self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def links(self) -> list[str]:
        """The page's address (with the token after ``#``), one per address of this machine
        where it listens on all of them."""
        from pyengine.net import local_addresses

        hosts = [self.host]
        if self.host in ("0.0.0.0", "::"):
            # Every card's address, those a tablet could reach first.
            found = local_addresses()
            hosts = [a for a in found if not a.startswith("127.")] + [LOOPBACK]
        fragment = f"#{self.token}" if self.token else ""
        return [f"http://{f'[{h}]' if ':' in h else h}:{self.port}/{fragment}" for h in hosts]

    # -- HTTP ---------------------------------------------------------------------------------

    def _file(self, name: str) -> bytes:
        if name not in self._files:
            self._files[name] = (PAGE / name).read_bytes()
        return self._files[name]

    def _authorised(self, request: HttpRequest) -> bool:
        if not self.require_token:
            return True
        assert self.token is not None
        given = request.headers.get("Authorization", "")
        if given.startswith("Bearer ") and secrets.compare_digest(
            given[7:].strip().encode(), self.token.encode()
        ):
            return True
        for part in request.headers.get_all("Cookie"):
            for item in part.split(";"):
                key, _, value = item.strip().partition("=")
                if key == self.cookie and secrets.compare_digest(
                    value.encode(), self.token.encode()
                ):
                    return True
        return False

    def _respond(
        self, status: int, body: bytes, kind: str, extra: tuple[tuple[str, str], ...] = ()
    ) -> Response:
        from http import HTTPStatus

        from websockets.datastructures import Headers
        from websockets.http11 import Response

        headers = Headers([("Content-Type", kind), ("Content-Length", str(len(body)))])
        for k, v in (*_HEADERS, *extra):
            headers[k] = v
        return Response(status, HTTPStatus(status).phrase, headers, body)

    def _text(self, status: int, text: str) -> Response:
        return self._respond(status, (text + "\n").encode(), "text/plain; charset=utf-8")

    def _http(self, connection: ServerConnection, request: HttpRequest) -> Response | None:
        """Every request before any WebSocket: the page's files, the token's trade, and the
        checks a WebSocket must pass (None lets it through)."""
        path = urlsplit(request.path).path
        host = request.headers.get("Host", "")
        if not self.require_token and not is_loopback_host(urlsplit(f"//{host}").hostname or ""):
            # On loopback without a token: only this machine's own names are answered.
            return self._text(403, f"this page answers only on loopback, not {host!r}")
        if path == "/ws":
            origin = request.headers.get("Origin")
            if origin is not None and urlsplit(origin).netloc != host:
                return self._text(403, "a WebSocket from another site's page is refused")
            if not self._authorised(request):
                return self._text(401, "this show needs its access token")
            return None
        if path == "/session":
            if not self._authorised(request):
                return self._text(403, "that is not this show's access token")
            cookie = f"{self.cookie}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            return self._respond(204, b"", "text/plain", (("Set-Cookie", cookie),))
        if path == "/favicon.ico":
            return self._respond(204, b"", "image/x-icon")  # none, and no error in the console
        if path in _OPEN:
            name, kind = _OPEN[path]
            return self._respond(200, self._file(name), kind)
        if path in _FILES:
            if not self._authorised(request):
                if path == "/":
                    return self._respond(401, self._file(_UNLOCK), _FILES["/"][1])
                return self._text(401, "this show needs its access token")
            name, kind = _FILES[path]
            return self._respond(200, self._file(name), kind)
        return self._text(404, f"no {path} here")

    # -- a page -------------------------------------------------------------------------------

    def _frame_text(self, latest: Latest) -> str:
        """The newest frame as text, encoded once whoever sends it."""
        if self._frame is None or self._frame[0] is not latest:
            self._frame = (latest, json.dumps(frame_message(*latest), separators=(",", ":")))
        return self._frame[1]

    async def _mode_specs(self, tel: Telemetry) -> tuple[ModeSpec, ...]:
        """The engine's own table of the modes it offers, asked once (again when they
        change); none if it does not answer (the page then has buttons without sliders)."""
        if self._specs is None or self._specs[0] != tel.modes:
            loop = asyncio.get_running_loop()
            reply = await loop.run_in_executor(self._pool, self.source.request, Modes())
            self._specs = (tel.modes, reply.modes if reply.ok else ())
        return self._specs[1]

    async def _setup_text(self, tel: Telemetry, rate: int) -> tuple[tuple[Any, ...], str]:
        key = setup_key(tel)
        if self._setup is None or self._setup[0] != key or self._setup[1] != rate:
            specs = await self._mode_specs(tel)
            text = json.dumps(setup_message(tel, specs, rate), separators=(",", ":"))
            self._setup = (key, rate, text)
        return key, self._setup[2]

    async def _connection(self, ws: ServerConnection) -> None:
        from websockets.exceptions import ConnectionClosed

        query = parse_qs(urlsplit(ws.request.path if ws.request else "").query)
        try:
            rate = int(query.get("rate", [str(self.rate)])[0])
        except ValueError:
            rate = self.rate
        page = _Page(rate=max(1, min(MAX_RATE, rate)))
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER)
        self.pages[id(ws)] = page
        where = _peer(ws)
        self._event(f"a tablet page connected from {where} ({len(self.pages)} now)")
        push = asyncio.create_task(self._push(ws, page))
        try:
            async for message in ws:
                await self._command(ws, message)
        except ConnectionClosed:
            pass
        finally:
            push.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await push
            self.pages.pop(id(ws), None)
            self._event(f"the tablet page from {where} left ({len(self.pages)} now)")

    def _event(self, text: str) -> None:
        if self.events is not None:
            with contextlib.suppress(Exception):  # a log's trouble is not the page's
                self.events(text)

    async def _push(self, ws: ServerConnection, page: _Page) -> None:
        """The newest frame at the page's rate; a send that waits (a slow tablet) makes the
        page skip what came meanwhile, never queue it."""
        from websockets.exceptions import ConnectionClosed

        loop = asyncio.get_running_loop()
        period = 1.0 / page.rate
        shown: object = None
        setup: tuple[Any, ...] | None = None
        due = loop.time()
        try:
            while True:
                latest = self.source.latest()
                if latest is not None and latest is not shown:
                    shown = latest
                    key, text = await self._setup_text(latest[1], page.rate)
                    if key != setup:
                        await ws.send(text)
                        setup = key
                    await ws.send(self._frame_text(latest))
                    page.sent += 1
                due += period
                now = loop.time()
                if due < now:  # late: this page skips to the present
                    due = now
                await asyncio.sleep(due - now)
        except ConnectionClosed:
            return

    async def _command(self, ws: ServerConnection, message: str | bytes) -> None:
        loop = asyncio.get_running_loop()
        request: Request | ControlError
        if isinstance(message, bytes):
            ident, request = None, ControlError("commands are JSON text, not binary")
        else:
            ident, request = decode_request_json(message)
        if isinstance(request, ControlError):
            reply = Reply(ok=False, error=str(request))
        else:
            self.commands += 1
            try:
                reply = await asyncio.wait_for(
                    loop.run_in_executor(self._pool, self.source.request, request),
                    REPLY_TIMEOUT + 1.0,
                )
            except TimeoutError:
                reply = Reply(ok=False, error="the engine did not answer in time")
        await ws.send(json.dumps(reply_message(reply, ident), separators=(",", ":")))


def _peer(ws: ServerConnection) -> str:
    addr = ws.remote_address
    return "?" if not addr else f"{addr[0]}:{addr[1]}"


def print_links(server: WebServer, out: Any) -> None:
    """The page's address for the operator, with a QR code a tablet's camera opens (the
    token inside it), where ``segno`` is installed."""
    links = server.links()
    for link in links:
        print(f"the tablet page: {link}", file=out, flush=True)
    if not server.require_token:
        return  # loopback: a tablet could not open it anyway
    try:
        import segno
    except ImportError:
        print("(pip install 'duet[web]' for a QR code of the link)", file=out)
        return
    segno.make(links[0], error="m").terminal(out=out, compact=True)
    out.flush()
