"""``duet run``, ``duet demo``, ``duet monitor``, ``duet stage``, ``duet view3d``: the show and
the frontends that watch it."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from frontends import PICTURE_SIZE, WINDOW_SIZE
from frontends.web import DEFAULT_RATE as DEFAULT_WEB_RATE
from frontends.web import MAX_RATE as MAX_WEB_RATE
from pyengine._core import (
    DEFAULT_STAGE,
    FOOT_LOCK_MODES,
    GESTURE_REFRACTORY,
    MAX_DANCERS,
    PHASE_LOCK,
)
from pyengine.cli.args import add_natnet_client, int_in, pair, param, positive, size
from pyengine.engine.engine import DEFAULT_PLUGIN_BUDGET
from pyengine.engine.modes import BUILTIN
from pyengine.natnet.protocol import (
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    OUTPUT_DATA_PORT,
    OUTPUT_MULTICAST_GROUP,
)
from pyengine.show.addresses import DEFAULT_PUBLISH, DEFAULT_WEB_PORT

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable

    from frontends.web import Source, WebServer
    from pyengine.records import Telemetry, TickSnapshot
    from pyengine.show.control import Request
    from pyengine.show.remote import RemoteEngine
    from pyengine.show.server import Show
    from pyengine.show.settings import ShowSettings, WebSettings

SIZE_HELP = (
    f"window or picture size (default {WINDOW_SIZE[0]}x{WINDOW_SIZE[1]}, a picture "
    f"{PICTURE_SIZE[0]}x{PICTURE_SIZE[1]})"
)
CONNECT = DEFAULT_PUBLISH.removeprefix("tcp://")
"""Where frontends look for an engine unless told: where `duet run` publishes."""
KEYS_HELP = (
    "CURVE keys from `duet keys`: the folder holding client.key_secret and server.key, or a "
    "NAME.key_secret file with server.key beside it"
)


def _cmd_keys(args: argparse.Namespace) -> int:
    from pyengine.show.keys import make_keys

    clients = tuple(args.client or ["client"])
    for path in make_keys(args.folder, clients):
        print(path)
    print(
        f"give {args.folder / 'server.key'} and a NAME.key_secret to each frontend machine; "
        f"start the engine with --keys {args.folder}",
        file=sys.stderr,
    )
    return 0


def resolve_settings(args: argparse.Namespace, demo: bool = False) -> ShowSettings:
    """The show ``duet run`` (or ``duet demo``) asks for: the setup file first, options
    over it, resolved once."""
    from pyengine.show.config import Config
    from pyengine.show.settings import OPTIONS, resolve

    cfg = Config.load(args.config) if getattr(args, "config", None) else Config()
    return resolve(cfg, {k: getattr(args, k, None) for k in OPTIONS}, demo=demo)


def _show(args: argparse.Namespace, demo: bool = False) -> tuple[Show, ShowSettings]:
    from pyengine.show.settings import open_show

    settings = resolve_settings(args, demo)
    return open_show(settings, progress=not args.quiet), settings


def _web_server(
    source: Source, web: WebSettings, events: Callable[[str], object] | None = None
) -> WebServer:
    """The tablet page over ``source``, listening (its links printed); beyond loopback with
    the setup's token or the one kept in the cache folder."""
    import websockets  # noqa: F401  (missing, the command says to install duet[web])

    from frontends.web import DEFAULT_RATE, WebServer, keep_token, print_links
    from pyengine.net import is_loopback_host
    from pyengine.paths import cache_dir

    token = web.token
    if token is None and not is_loopback_host(web.host):
        token = keep_token(cache_dir())
    server = WebServer(
        source,
        f"[{web.host}]:{web.port}",
        rate=web.rate or DEFAULT_RATE,
        token=token,
        events=events,
    ).start()
    print_links(server, sys.stderr)
    return server


def _serve(show: Show, args: argparse.Namespace, connection: str | None) -> int:
    """Run the show, with the monitor in this terminal unless ``--frontend none``."""
    import threading

    seconds = args.seconds
    if args.frontend == "none":
        try:
            show.run(seconds)
        except KeyboardInterrupt:
            print("duet: stopped", file=sys.stderr)
            return 130  # as the README says of Ctrl-C
        return 0
    from frontends import monitor

    if args.frontend in ("stage", "view3d") and not getattr(args, "screenshot", None):
        from frontends.window import check_display

        check_display()  # before the engine starts: no display is a clear error, not a hang
    failure: list[BaseException] = []

    def engine() -> None:
        try:
            show.run(seconds)
        except BaseException as e:
            failure.append(e)

    worker = threading.Thread(target=engine, name="duet-engine", daemon=True)
    worker.start()
    code = 0
    try:
        if args.frontend == "monitor":
            monitor.run(
                show.latest,
                connection=connection,
                should_stop=lambda: not worker.is_alive(),
            )
        else:
            _graphical(
                args.frontend,
                show.latest,
                show.submit,
                args,
                should_stop=lambda: not worker.is_alive(),
            )
            if worker.is_alive() and not getattr(args, "screenshot", None):
                # Closing a frontend never stops the show.
                print(
                    "duet: the window is closed; the engine goes on (Ctrl-C stops it)",
                    file=sys.stderr,
                    flush=True,
                )
                while worker.is_alive():
                    worker.join(timeout=0.2)
    except KeyboardInterrupt:
        code = 130
    finally:
        show.stop()
        worker.join(timeout=5.0)
    if failure:
        raise failure[0]
    return code


def _graphical(
    kind: str,
    source: Callable[[], tuple[TickSnapshot, Telemetry] | None],
    control: Callable[[Request], object],
    args: argparse.Namespace,
    should_stop: Callable[[], bool] | None = None,
) -> None:
    """The stage view or the 3D view, in a window or (``--screenshot``) as one picture."""
    shot = getattr(args, "screenshot", None)
    size = getattr(args, "size", None)
    if kind == "stage":
        from frontends import stage as flat

        if shot is not None:
            flat.screenshot(source, str(shot), size=size or PICTURE_SIZE, settle=1.0)
        else:
            flat.run(source, control, size=size or WINDOW_SIZE, should_stop=should_stop)
    else:
        from frontends import view3d

        if shot is not None:
            view3d.screenshot(source, str(shot), size=size or PICTURE_SIZE, settle=1.0)
        else:
            view3d.run(source, control, size=size or WINDOW_SIZE, should_stop=should_stop)
    if shot is not None:
        print(f"wrote {shot}", file=sys.stderr)


def _cmd_view(args: argparse.Namespace) -> int:
    if args.screenshot is None:
        from frontends.window import check_display

        check_display()
    with _attach(args) as remote:
        try:
            # The stage comes with every snapshot: the view draws the engine's own.
            _graphical(args.command, lambda: remote.latest(wait=0.0), remote.request, args)
        except KeyboardInterrupt:
            return 130
    return 0


def _cmd_run(args: argparse.Namespace, demo: bool = False) -> int:
    if args.screenshot is not None and args.frontend not in ("stage", "view3d"):
        # It was silently ignored: the run went on and no picture came.
        args.parser.error(
            f"--screenshot needs --frontend stage or view3d (the frontend is {args.frontend})"
        )
    if args.settings:
        import json

        from pyengine.show.codec import to_plain

        # What this run would be, resolved: defaults, the setup file, then the options.
        json.dump(to_plain(resolve_settings(args, demo)), sys.stdout, indent=2)
        print()
        return 0
    show, settings = _show(args, demo=demo)
    publish = settings.publish
    with show, contextlib.ExitStack() as stack:
        where = []  # what the monitor's header says the show is reached by
        if publish is not None:
            print(
                f"publishing on {publish}, control on {show.control_address}",
                file=sys.stderr,
                flush=True,
            )
            where.append("-> " + publish.removeprefix("tcp://"))
        if settings.web is not None:
            from frontends.web import ShowSource

            page = stack.enter_context(
                _web_server(ShowSource(show), settings.web, events=show.event)
            )
            where.append("page " + page.links()[0])
        recorders = dict(show.recorders)
        code = _serve(show, args, "  ".join(where) or None)
        for name, rec in recorders.items():
            print(f"recorded {rec.frames} frames of {name} to {rec.path}", file=sys.stderr)
        if show.log is not None:
            show.log.close()  # whole on disk before it is reported (closing again is nothing)
            print(
                f"logged {show.log.tick} ticks to {show.log.path} ({show.log.size} bytes)",
                file=sys.stderr,
            )
        if show.log_error is not None:
            print(f"duet: error: {show.log_error}", file=sys.stderr)
            code = code or 1
        if show.record_error is not None:
            # The show went on; the exit code still says the recording is short.
            print(f"duet: error: {show.record_error}", file=sys.stderr)
            code = code or 1
    return code


def _cmd_demo(args: argparse.Namespace) -> int:
    return _cmd_run(args, demo=True)


def _attach(args: argparse.Namespace) -> RemoteEngine:
    """The engine at ``--connect``, once its first snapshot has come (else a clear error)."""
    from pyengine.show.remote import RemoteEngine

    remote = RemoteEngine(args.connect, keys=args.keys)
    if remote.latest(wait=args.timeout) is None:
        why = remote.silence()
        remote.close()
        raise OSError(f"no snapshot from {remote.address} in {args.timeout:g} s: {why}")
    return remote


def _link(remote: RemoteEngine) -> str:
    """Where the monitor is attached, and whether the engine still speaks."""
    import time

    label = "@ " + remote.address.removeprefix("tcp://")
    if remote.last_received is not None and time.monotonic() - remote.last_received > 1.0:
        label += f" (no data for {time.monotonic() - remote.last_received:.0f} s)"
    return label


def _cmd_web(args: argparse.Namespace) -> int:
    """The tablet page for a show already running elsewhere (or in another process)."""
    import time

    from frontends.web import RemoteSource
    from pyengine.show.addresses import web_address
    from pyengine.show.settings import WebSettings

    host, port = web_address(args.listen)
    with (
        _attach(args) as remote,
        _web_server(RemoteSource(remote), WebSettings(host, port, args.rate)),
    ):
        end = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.1)
        except KeyboardInterrupt:
            return 130
    return 0


def _cmd_monitor(args: argparse.Namespace) -> int:
    from frontends import monitor

    with _attach(args) as remote:
        try:
            monitor.run(
                lambda: remote.latest(wait=0.0),
                seconds=args.seconds,
                refresh=args.refresh,
                connection=lambda: _link(remote),
            )
        except KeyboardInterrupt:
            return 130
    return 0


def _add_show_options(p: argparse.ArgumentParser, demo: bool) -> None:
    p.add_argument("--config", type=Path, help="stage setup file (TOML); options override it")
    p.add_argument(
        "--mode",
        help=f"behaviour mode (built in: {', '.join(BUILTIN)}; or a plugin's name; default: "
        "the setup file's, else avoid with a performer (--natnet, --replay, duet demo), "
        "random without)",
    )
    p.add_argument(
        "--param",
        type=param,
        action="append",
        metavar="NAME=VALUE",
        help="a mode parameter (repeatable), e.g. min_distance=1.2",
    )
    p.add_argument("--target", type=pair, metavar="X,Z", help="the choreographer's target")
    p.add_argument(
        "--stage",
        type=pair,
        metavar="W,D",
        help=f"stage width and depth, meters (default {DEFAULT_STAGE[0]:g},{DEFAULT_STAGE[1]:g})",
    )
    p.add_argument("--seed", type=int_in(0, 2**63 - 1), help="random seed (default 0)")
    p.add_argument(
        "--dancers",
        type=int_in(1, MAX_DANCERS),
        metavar="N",
        help=f"virtual dancers on the stage, 1 to {MAX_DANCERS} (default: the setup's "
        "[[dancers]], or 1)",
    )
    p.add_argument(
        "--plugin-budget",
        type=float,
        metavar="MS",
        help="milliseconds a plugin mode may take per decision before the random walk "
        f"decides instead (default {DEFAULT_PLUGIN_BUDGET * 1000:g})",
    )
    p.add_argument(
        "--foot-lock",
        choices=FOOT_LOCK_MODES,
        help="where planted feet are held: in blends, everywhere, or off "
        f"(default {FOOT_LOCK_MODES[0]})",
    )
    p.add_argument(
        "--clock",
        metavar="SPEC",
        help="the beat clock: fixed:BPM[/BEATS] (downbeat at the start, or a cue), "
        "tap[:BEATS] (the operator taps downbeats on the control channel), "
        "performer[:BEATS] (the tempo of the performer's motion), audio[:FILE.wav][:BEATS] "
        "(a WAV file heard from the start, looping; the embedded track without a file), "
        "live[:DEVICE][:BEATS] (a sound card's input) or link[:BEATS] (Ableton Link)",
    )
    p.add_argument(
        "--warp-band",
        type=float,
        metavar="FRACTION",
        help="in a measure-synchronous graph with a confident clock, the playback rate stays "
        f"within 1 +- this (default {PHASE_LOCK['band']:g}, at most {PHASE_LOCK['max_band']:g})",
    )
    p.add_argument(
        "--gestures",
        type=Path,
        metavar="DIR",
        help="gesture recordings to read the performer for (a folder or one file)",
    )
    p.add_argument(
        "--gesture",
        action="append",
        metavar="NAME=ACTION",
        help="what a gesture does (repeatable): mode:NAME[,P=V], param:NAME=VALUE, "
        "target:performer|pointed|clear, pause, resume, none",
    )
    p.add_argument(
        "--gesture-refractory",
        type=positive,
        metavar="S",
        help=f"seconds after a gesture in which no other fires (default {GESTURE_REFRACTORY:g})",
    )
    p.add_argument(
        "--osc",
        action="append",
        metavar="HOST:PORT",
        help="send every tick as OSC to this receiver (repeatable; the /duet scheme)",
    )
    p.add_argument(
        "--vmc",
        action="append",
        metavar="HOST[:PORT]",
        help="send every tick as VMC (avatar receivers in Unity, Unreal, Blender, Godot; "
        "port 39539 unless given; repeatable)",
    )
    p.add_argument(
        "--natnet-out",
        metavar="BIND[:PORT]",
        help="serve the dancer as a Motive skeleton over NatNet on this address (command "
        "port 1510 unless given; multicast on Duet's own group and data port, not Motive's)",
    )
    p.add_argument(
        "--natnet-out-unicast", action="store_true", help="NatNet out to each client, unicast"
    )
    p.add_argument(
        "--natnet-out-group",
        metavar="GROUP",
        help=f"NatNet out's multicast group (default {OUTPUT_MULTICAST_GROUP}; Motive's is "
        f"{DEFAULT_MULTICAST_GROUP})",
    )
    p.add_argument(
        "--natnet-out-data-port",
        type=int_in(1, 65535),
        metavar="PORT",
        help=f"NatNet out's data port (default {OUTPUT_DATA_PORT}; Motive's is "
        f"{DEFAULT_DATA_PORT})",
    )
    p.add_argument(
        "--psn",
        nargs="?",
        const="236.10.10.10",
        metavar="GROUP[:PORT]",
        help="send the dancers' positions as PosiStageNet (lighting desks, media servers; "
        "default 236.10.10.10:56565)",
    )
    p.add_argument("--seconds", type=float, help="stop after this many seconds of show")
    p.add_argument("--record", type=Path, help="record the virtual dancer to this BVH file")
    p.add_argument(
        "--log",
        type=Path,
        metavar="FILE",
        help="log every input and tick of the show to this new file, for duet replay",
    )
    p.add_argument(
        "--motive-record",
        action="store_true",
        help="ask Motive to record its own take meanwhile, named as the log",
    )
    p.add_argument(
        "--frontend",
        choices=["monitor", "stage", "view3d", "none"],
        default="monitor" if demo else "none",
        help="frontend in this process (default: %(default)s)",
    )
    p.add_argument(
        "--screenshot", type=Path, help="with --frontend stage|view3d: one picture, then stop"
    )
    p.add_argument(
        "--settings",
        action="store_true",
        help="print the settings this run would use (defaults, the setup file, then these "
        "options) as JSON, and stop",
    )
    p.add_argument("--size", type=size, help=SIZE_HELP)
    p.add_argument(
        "--web",
        metavar="[HOST:]PORT",
        help=f"serve the tablet page on this port (loopback unless a host is given, e.g. "
        f"0.0.0.0:{DEFAULT_WEB_PORT}; beyond loopback the page needs the link it prints)",
    )
    p.add_argument(
        "--web-rate",
        type=int_in(1, MAX_WEB_RATE),
        metavar="HZ",
        help=f"frames a second a page gets unless it asks (default {DEFAULT_WEB_RATE})",
    )
    p.add_argument("--publish", help="publish snapshots on this ZeroMQ address")
    p.add_argument("--no-publish", action="store_true", help="do not publish")
    p.add_argument(
        "--keys",
        type=Path,
        metavar="DIR",
        help="CURVE keys from `duet keys DIR`: encrypt publishing and control, admit only "
        "authorized frontends (required to listen beyond loopback)",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="listen beyond loopback without keys (a closed network only: anyone on it "
        "could watch and steer the show)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register the show's commands."""
    run = sub.add_parser(
        "run",
        help="run the engine live: NatNet or a replayed take in, snapshots out",
        description="Run the virtual dancer in real time on a graph (default: the embedded "
        "data's), with the performer from Motive (--natnet HOST) or a replayed take "
        "(--replay), publishing snapshots and taking control commands over ZeroMQ "
        f"(default {DEFAULT_PUBLISH}, control on the next port).",
    )
    run.add_argument("graph", nargs="?", type=Path, help="graph file (default: embedded data)")
    run.add_argument("--natnet", metavar="HOST", help="the Motive (NatNet) server")
    # No defaults: a setup file's [natnet] may say, and the protocol's ports come last.
    add_natnet_client(run, defaults=False)
    run.add_argument("--replay", type=Path, help="a BVH take to replay as the performer")
    _add_show_options(run, demo=False)
    run.set_defaults(func=_cmd_run, parser=run)
    demo = sub.add_parser(
        "demo",
        help="the whole chain on the embedded data, with the terminal monitor",
        description="Build (or load the cached) graph of the embedded data, replay a default "
        "performer take as a NatNet server on loopback, ingest it like a Motive stream, run "
        "the engine in avoid mode and show the monitor. --seconds N ends it.",
    )
    demo.add_argument("--replay", type=Path, help="performer take (default: embedded wander)")
    _add_show_options(demo, demo=True)
    demo.add_argument(
        "--interface", metavar="ADDRESS", help="the card to send PosiStageNet from (--psn)"
    )
    demo.set_defaults(
        func=_cmd_demo,
        parser=demo,
        natnet=None,
        command_port=None,
        data_port=None,
        multicast=None,
    )
    mon = sub.add_parser(
        "monitor",
        help="the terminal dashboard of a running engine",
        description="Attach to an engine published by duet run and show its walk live.",
    )
    mon.add_argument("--connect", default=CONNECT, metavar="HOST:PORT", help="engine to watch")
    mon.add_argument("--seconds", type=float, help="stop after this long")
    mon.add_argument("--refresh", type=float, default=8.0, help="refreshes per second")
    mon.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
    mon.add_argument("--keys", type=Path, metavar="DIR", help=KEYS_HELP)
    mon.set_defaults(func=_cmd_monitor)
    for kind, what in (
        ("stage", "the pygame top-down stage view: click to set the target, keys for modes"),
        ("view3d", "the moderngl 3D view of both dancers: drag to orbit, wheel to zoom"),
    ):
        v = sub.add_parser(kind, help=what, description=f"Attach {what}.")
        v.add_argument("--connect", default=CONNECT, metavar="HOST:PORT", help="engine to watch")
        v.add_argument("--screenshot", type=Path, help="render one frame offscreen to this PNG")
        v.add_argument("--size", type=size, help=SIZE_HELP)
        v.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
        v.add_argument("--keys", type=Path, metavar="DIR", help=KEYS_HELP)
        v.set_defaults(func=_cmd_view)
    web = sub.add_parser(
        "web",
        help="the choreographer's tablet page for a running engine",
        description="Serve the tablet page (the stage from above, steered by touch) for an "
        "engine published by duet run, speaking to it as any remote frontend does.",
    )
    web.add_argument("--connect", default=CONNECT, metavar="HOST:PORT", help="engine to steer")
    web.add_argument(
        "--listen",
        default=str(DEFAULT_WEB_PORT),
        metavar="[HOST:]PORT",
        help="where the page is served (default %(default)s on loopback; beyond loopback "
        "the page needs the link it prints)",
    )
    web.add_argument(
        "--rate",
        type=int_in(1, MAX_WEB_RATE),
        metavar="HZ",
        help=f"frames a second a page gets unless it asks (default {DEFAULT_WEB_RATE})",
    )
    web.add_argument("--seconds", type=float, help="stop after this long")
    web.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
    web.add_argument("--keys", type=Path, metavar="DIR", help=KEYS_HELP)
    web.set_defaults(func=_cmd_web)
    keys = sub.add_parser(
        "keys",
        help="make CURVE keys for an engine reachable beyond loopback",
        description="Write a key pair for the engine (server.key_secret, stays on the stage "
        "machine) and one per frontend (client.key_secret; copy it with server.key to the "
        "frontend's machine), authorizing each frontend (authorized/NAME.key). Existing keys "
        "are never overwritten.",
    )
    keys.add_argument("folder", type=Path, help="where to write the keys")
    keys.add_argument(
        "--client",
        action="append",
        metavar="NAME",
        help="a frontend's name (repeatable; default: one named client)",
    )
    keys.set_defaults(func=_cmd_keys)
