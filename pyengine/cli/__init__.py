"""The ``duet`` command line.

Errors are one line on stderr and a non-zero exit code: 1 for a runtime failure, 2 for usage
(argparse), 130 for Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pyengine._core import DEFAULT_STAGE, BvhError, GraphFileError
from pyengine.data import default_data_dir
from pyengine.database import Database, DatabaseError
from pyengine.graph import build_graph, graph_report, load_graph, save_graph

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from pyengine.records import Telemetry, TickSnapshot
    from pyengine.show.control import Request
    from pyengine.show.remote import RemoteEngine
    from pyengine.show.server import Show


def _cmd_database(args: argparse.Namespace) -> int:
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    where = ", ".join(str(s) for s in sources)
    print(f"motion database from {where}")
    print(
        f"{len(db)} clips, {db.total_frames} frames ({db.total_frames * db.frame_time:.1f} s) "
        f"at {db.frame_rate:.6g} fps, {len(db.joint_names)} joints, meters"
    )
    for line in db.report():
        print(f"  {line}")
    return 0


def _threshold(text: str) -> float | str:
    """A threshold on the command line: ``0.8`` (absolute) or ``0.5%`` (percentile)."""
    if text.strip().endswith("%"):
        return text.strip()
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither a distance nor a percentile like 0.5%"
        ) from None


def _weight(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected JOINT=WEIGHT") from None


def _cmd_build(args: argparse.Namespace) -> int:
    sources = args.sources or [default_data_dir() / "manifest.toml"]
    db = Database.load(*sources, unit=args.unit)
    graph = build_graph(
        db,
        window=args.window,
        threshold=args.threshold,
        weights=dict(args.weight) if args.weight else None,
        measure=True if args.measure else None,
        progress=not args.quiet,
    )
    save_graph(graph, args.output)
    print(f"wrote {args.output}")
    for line in graph_report(graph):
        print(f"  {line}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    graph = load_graph(args.graph)
    print(f"{args.graph}")
    for line in graph_report(graph):
        print(f"  {line}")
    return 0


def _cmd_natnet_serve(args: argparse.Namespace) -> int:
    from pyengine.natnet import ReplayServer, Version

    server = ReplayServer(
        args.take,
        rate=args.rate,
        loop=args.loop,
        version=Version.parse(args.natnet_version),
        multicast=not args.unicast,
        group=args.group,
        bind=args.bind,
        command_port=args.command_port,
        data_port=args.data_port,
        unit=args.unit,
        name=args.name,
    )
    with server:
        how = (
            f"multicast {server.group}:{server.data_port}"
            if server.multicast
            else "unicast to each client"
        )
        print(
            f"streaming {server.name}: {server.motion.num_joints} bones, "
            f"{server.motion.num_frames} frames at {server.rate:g} Hz (unit {server.unit}), "
            f"NatNet {server.version}, {how}; commands on {server.bind}:{server.command_port}"
            + ("; looping" if server.loop else ""),
            flush=True,
        )
        try:
            while not server.finished.wait(0.2):
                pass
        except KeyboardInterrupt:
            print(f"stopped after {server.frames_sent} frames", file=sys.stderr)
            return 0
        # Let the last frames reach slow clients before the sockets close.
        server.finished.wait(0.2)
    print(f"streamed {server.frames_sent} frames")
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from pyengine.natnet import NatNetClient
    from pyengine.natnet.record import record, repair_recording

    if args.repair:
        frames = repair_recording(args.output)
        print(f"{args.output}: {frames} frames")
        return 0
    multicast = None if args.multicast is None else args.multicast == "multicast"
    client = NatNetClient(
        args.server,
        command_port=args.command_port,
        data_port=args.data_port,
        multicast=multicast,
        group=args.group,
        interface=args.interface,
        skeleton=args.skeleton,
        timeout=args.timeout,
    )
    with client:
        print(
            f"connected to {client.info.application if client.info else '?'} at "
            f"{args.server}:{args.command_port} (NatNet {client.version}, "
            f"{'multicast' if client.multicast else 'unicast'}); recording to {args.output}"
            + ("" if args.seconds is None else f" for {args.seconds:g} s")
            + " (Ctrl-C stops)",
            flush=True,
        )
        rec = record(client, args.output, seconds=args.seconds, timeout=args.timeout)
        stats = client.stats()
    why = "stopped by Ctrl-C: " if rec.interrupted else ""
    print(
        f"{why}{rec.frames} frames ({rec.frames * rec.frame_time:.2f} s, {rec.filled} filled "
        f"from {stats.drops} dropped) of skeleton {rec.skeleton.name} in {args.output}"
    )
    return 0


def _value(text: str) -> object:
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _param(text: str) -> tuple[str, object]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), _value(value)


def _pair(text: str) -> tuple[float, float]:
    try:
        x, z = (float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Z in meters, got {text!r}") from None
    return (x, z)


def _show(args: argparse.Namespace, demo: bool = False) -> tuple[Show, str | None]:
    """The show `duet run` (or `duet demo`) asks for: the config file first, options over it."""
    from pyengine.data import default_graph
    from pyengine.engine import Engine
    from pyengine.natnet import NatNetClient, ReplayServer
    from pyengine.show.addresses import DEFAULT_PUBLISH, tcp_address
    from pyengine.show.config import Config
    from pyengine.show.server import Show

    cfg = Config.load(args.config) if getattr(args, "config", None) else Config()
    graph_path = getattr(args, "graph", None)
    if graph_path is None and cfg.engine.get("graph"):
        # A path in the setup file is relative to the file, wherever duet runs from.
        assert cfg.source is not None
        graph_path = cfg.source.parent / str(cfg.engine["graph"])
    graph = load_graph(graph_path) if graph_path else default_graph(progress=not args.quiet)
    # The core owns the default stage; the file may set either side.
    width, depth = DEFAULT_STAGE
    stage = args.stage or (
        float(cfg.stage.get("width", width)),
        float(cfg.stage.get("depth", depth)),
    )
    # The demo's dancer starts clear of the replayed performer.
    sx, sz, sh = cfg.engine.get("start", (2.0, 1.0, 0.0) if demo else (0.0, 0.0, 0.0))
    engine = Engine(
        graph,
        seed=args.seed if args.seed is not None else int(cfg.engine.get("seed", 0)),
        stage=stage,
        start=(float(sx), float(sz), float(sh)),
    )
    mode = args.mode or cfg.engine.get("mode", "avoid" if demo else "random")
    params = dict(cfg.modes.get(mode, {}))
    params.update(dict(args.param or []))
    engine.set_mode(mode, **params)
    target = args.target or cfg.engine.get("target")
    if target is not None:
        engine.set_target((float(target[0]), float(target[1])))
    server = client = None
    source = "none"
    replay = args.replay
    if demo and replay is None:
        replay = default_data_dir() / "wander.bvh"
    try:
        if replay is not None:
            # A take replayed on loopback and ingested exactly like a Motive stream.
            server = ReplayServer(replay, loop=True, multicast=False, command_port=0).start()
            client = NatNetClient(command_port=server.command_port).connect()
            client.wait_for_pose(5.0)  # the show starts with the performer known
            v = server.version
            source = f"replay {Path(replay).name}, NatNet {v.major}.{v.minor} on loopback"
        elif args.natnet or cfg.natnet:
            n = cfg.natnet
            multicast = n.get("multicast")
            if args.multicast is not None:
                multicast = args.multicast == "multicast"
            host = args.natnet or n.get("server", "127.0.0.1")
            port = args.command_port or n.get("command_port", 1510)
            client = NatNetClient(
                host,
                command_port=port,
                data_port=args.data_port or n.get("data_port"),
                multicast=multicast,
                interface=n.get("interface"),
                skeleton=n.get("skeleton"),
            ).connect()
            source = f"natnet {host}:{port}"
        publish = None
        if not args.no_publish and (args.publish or not demo):
            publish = tcp_address(args.publish or cfg.publish.get("address", DEFAULT_PUBLISH))
        show = Show(
            engine,
            client=client,
            server=server,
            source=source,
            publish=publish,
            control=cfg.publish.get("control"),
            record=args.record,
        )
    except BaseException:
        if client is not None:
            client.close()
        if server is not None:
            server.stop()
        raise
    return show, publish


def _serve(show: Show, args: argparse.Namespace, connection: str | None) -> int:
    """Run the show, with the monitor in this terminal unless ``--frontend none``."""
    import threading

    seconds = args.seconds
    if args.frontend == "none":
        try:
            show.run(seconds)
        except KeyboardInterrupt:
            print("duet: stopped", file=sys.stderr)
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
        pass
    finally:
        show.stop()
        worker.join(timeout=5.0)
    if failure:
        raise failure[0]
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT pixels, got {text!r}") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"a window of {w}x{h} is too small")
    return (w, h)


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
            flat.screenshot(source, str(shot), size=size or (960, 720), settle=1.0)
        else:
            flat.run(source, control, size=size or (1280, 860), should_stop=should_stop)
    else:
        from frontends import view3d

        if shot is not None:
            view3d.screenshot(source, str(shot), size=size or (960, 720), settle=1.0)
        else:
            view3d.run(source, size=size or (1280, 860), should_stop=should_stop)
    if shot is not None:
        print(f"wrote {shot}", file=sys.stderr)


def _cmd_view(args: argparse.Namespace) -> int:
    if args.screenshot is None:
        from frontends.window import check_display

        check_display()
    with _attach(args) as remote, contextlib.suppress(KeyboardInterrupt):
        # The stage comes with every snapshot: the view draws the engine's own.
        _graphical(args.command, lambda: remote.latest(wait=0.0), remote.request, args)
    return 0


def _cmd_run(args: argparse.Namespace, demo: bool = False) -> int:
    show, publish = _show(args, demo=demo)
    with show:
        if publish is not None:
            print(
                f"publishing on {publish}, control on {show.control_address}",
                file=sys.stderr,
                flush=True,
            )
        code = _serve(
            show, args, None if publish is None else "-> " + publish.removeprefix("tcp://")
        )
        if show.recorder is not None:
            rec = show.recorder
            print(f"recorded {rec.frames} frames of the dancer to {rec.path}", file=sys.stderr)
    return code


def _cmd_demo(args: argparse.Namespace) -> int:
    return _cmd_run(args, demo=True)


def _attach(args: argparse.Namespace) -> RemoteEngine:
    """The engine at ``--connect``, once its first snapshot has come (else a clear error)."""
    from pyengine.show.remote import RemoteEngine

    remote = RemoteEngine(args.connect)
    if remote.latest(wait=args.timeout) is None:
        remote.close()
        raise OSError(
            f"no engine is publishing on {remote.address} (waited {args.timeout:g} s): "
            "start one with duet run"
        )
    return remote


def _link(remote: RemoteEngine) -> str:
    """Where the monitor is attached, and whether the engine still speaks."""
    import time

    label = "@ " + remote.address.removeprefix("tcp://")
    if remote.last_received is not None and time.monotonic() - remote.last_received > 1.0:
        label += f" (no data for {time.monotonic() - remote.last_received:.0f} s)"
    return label


def _cmd_monitor(args: argparse.Namespace) -> int:
    from frontends import monitor

    with _attach(args) as remote, contextlib.suppress(KeyboardInterrupt):
        monitor.run(
            lambda: remote.latest(wait=0.0),
            seconds=args.seconds,
            refresh=args.refresh,
            connection=lambda: _link(remote),
        )
    return 0


def _add_show_options(p: argparse.ArgumentParser, demo: bool) -> None:
    p.add_argument("--config", type=Path, help="stage setup file (TOML); options override it")
    p.add_argument("--mode", help="behaviour mode (random, avoid, seek or a plugin)")
    p.add_argument(
        "--param",
        type=_param,
        action="append",
        metavar="NAME=VALUE",
        help="a mode parameter (repeatable), e.g. min_distance=1.2",
    )
    p.add_argument("--target", type=_pair, metavar="X,Z", help="the choreographer's target")
    p.add_argument(
        "--stage",
        type=_pair,
        metavar="W,D",
        help=f"stage width and depth, meters (default {DEFAULT_STAGE[0]:g},{DEFAULT_STAGE[1]:g})",
    )
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--seconds", type=float, help="stop after this many seconds of show")
    p.add_argument("--record", type=Path, help="record the virtual dancer to this BVH file")
    p.add_argument(
        "--frontend",
        choices=["monitor", "stage", "view3d", "none"],
        default="monitor" if demo else "none",
        help="frontend in this process (default: %(default)s)",
    )
    p.add_argument(
        "--screenshot", type=Path, help="with --frontend stage|view3d: one picture, then stop"
    )
    p.add_argument("--size", type=_size, help="window or picture size, e.g. 1280x860")
    p.add_argument("--publish", help="publish snapshots on this ZeroMQ address")
    p.add_argument("--no-publish", action="store_true", help="do not publish")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _add_natnet_endpoint(p: argparse.ArgumentParser) -> None:
    p.add_argument("--command-port", type=int, default=1510, help="NatNet command port (1510)")
    p.add_argument(
        "--data-port", type=int, default=None, help="NatNet data port (default: as announced)"
    )
    p.add_argument("--group", default=None, help="multicast group (default: as announced)")


def _add_sources(p: argparse.ArgumentParser) -> None:
    p.add_argument("sources", nargs="*", type=Path, help="BVH files, folders or a manifest")
    p.add_argument("--unit", help="unit of every file (m, cm, mm, in); detected if omitted")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``duet``."""
    p = argparse.ArgumentParser(
        prog="duet", description="Duet: a virtual dance partner for live performance."
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    d = sub.add_parser(
        "database",
        help="load a motion database and report its clips",
        description="Load BVH files, folders or a manifest.toml (default: the embedded data), "
        "convert them to meters and one frame rate, and report every clip.",
    )
    _add_sources(d)
    d.set_defaults(func=_cmd_database)
    b = sub.add_parser(
        "build",
        help="build a motion graph file from BVH files, folders or a manifest",
        description="Build the motion graph of a database (default: the embedded data) and "
        "save it. Shows a progress bar; Ctrl-C stops it and writes nothing.",
    )
    _add_sources(b)
    b.add_argument(
        "-o", "--output", type=Path, default=Path("motion.duetgraph"), help="graph file to write"
    )
    b.add_argument("--window", type=float, default=1 / 3, help="window and blend length, seconds")
    b.add_argument(
        "--threshold",
        type=_threshold,
        help="absolute distance (0.8) or percentile of all pair distances (0.5%%)",
    )
    b.add_argument(
        "--weight",
        type=_weight,
        action="append",
        metavar="JOINT=W",
        help="override one joint's distance weight (repeatable)",
    )
    b.add_argument(
        "--measure",
        action="store_true",
        help="measure-synchronous graph from each clip's tempo (bpm in the manifest)",
    )
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=_cmd_build)
    i = sub.add_parser("info", help="report a graph file's statistics")
    i.add_argument("graph", type=Path, help="a graph file written by duet build")
    i.set_defaults(func=_cmd_info)
    s = sub.add_parser(
        "natnet-serve",
        help="stream a BVH take as a NatNet (Motive) skeleton",
        description="Replay a BVH take as a NatNet server, paced by an absolute clock: one "
        "skeleton named after the file, one bone per joint (id = index + 1), local "
        "coordinates, meters. Serves several clients; Ctrl-C stops it.",
    )
    s.add_argument("take", type=Path, help="the BVH take to stream")
    s.add_argument("--rate", type=float, help="frames per second (resamples; default: the take's)")
    s.add_argument("--loop", action="store_true", help="start again at the end")
    s.add_argument(
        "--natnet-version", default="4.1", help="bitstream version 3.0, 3.1, 4.0, 4.1 or 4.2"
    )
    s.add_argument(
        "--unicast", action="store_true", help="send frames to each client (default: multicast)"
    )
    s.add_argument("--group", default="239.255.42.99", help="multicast group")
    s.add_argument("--bind", default="127.0.0.1", help="address to serve on (default loopback)")
    s.add_argument("--command-port", type=int, default=1510, help="command port (1510)")
    s.add_argument("--data-port", type=int, default=1511, help="multicast data port (1511)")
    s.add_argument("--unit", help="the take's unit (m, cm, mm, in); detected if omitted")
    s.add_argument("--name", help="skeleton name (default: the file name)")
    s.set_defaults(func=_cmd_natnet_serve)
    r = sub.add_parser(
        "record",
        help="record the performer from a NatNet stream to a BVH take",
        description="Connect to Motive (or duet natnet-serve) and write the skeleton stream "
        "to a BVH take, flushed frame by frame: Ctrl-C or a crash keeps what was recorded.",
    )
    r.add_argument("output", type=Path, help="BVH file to write")
    r.add_argument("--server", default="127.0.0.1", help="NatNet server address")
    _add_natnet_endpoint(r)
    r.add_argument(
        "--multicast",
        dest="multicast",
        action="store_const",
        const="multicast",
        default=None,
        help="receive by multicast (default: as the server announces)",
    )
    r.add_argument(
        "--unicast", dest="multicast", action="store_const", const="unicast", help="by unicast"
    )
    r.add_argument("--interface", help="local address to receive multicast on")
    r.add_argument("--skeleton", help="skeleton to record (default: the first)")
    r.add_argument("--seconds", type=float, help="stop after this long (default: Ctrl-C)")
    r.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for the server")
    r.add_argument(
        "--repair",
        action="store_true",
        help="instead of recording, fix the frame count of a recording cut by a hard kill",
    )
    r.set_defaults(func=_cmd_record)
    run = sub.add_parser(
        "run",
        help="run the engine live: NatNet or a replayed take in, snapshots out",
        description="Run the virtual dancer in real time on a graph (default: the embedded "
        "data's), with the performer from Motive (--natnet HOST) or a replayed take "
        "(--replay), publishing snapshots and taking control commands over ZeroMQ "
        "(default tcp://127.0.0.1:5570, control on the next port).",
    )
    run.add_argument("graph", nargs="?", type=Path, help="graph file (default: embedded data)")
    run.add_argument("--natnet", metavar="HOST", help="the Motive (NatNet) server")
    run.add_argument("--command-port", type=int, help="NatNet command port (1510)")
    run.add_argument("--data-port", type=int, help="NatNet data port (as announced)")
    run.add_argument("--multicast", dest="multicast", action="store_const", const="multicast")
    run.add_argument("--unicast", dest="multicast", action="store_const", const="unicast")
    run.add_argument("--replay", type=Path, help="a BVH take to replay as the performer")
    _add_show_options(run, demo=False)
    run.set_defaults(func=_cmd_run, multicast=None)
    demo = sub.add_parser(
        "demo",
        help="the whole chain on the embedded data, with the terminal monitor",
        description="Build (or load the cached) graph of the embedded data, replay a default "
        "performer take as a NatNet server on loopback, ingest it like a Motive stream, run "
        "the engine in avoid mode and show the monitor. --seconds N ends it.",
    )
    demo.add_argument("--replay", type=Path, help="performer take (default: embedded wander)")
    _add_show_options(demo, demo=True)
    demo.set_defaults(
        func=_cmd_demo, natnet=None, command_port=None, data_port=None, multicast=None
    )
    mon = sub.add_parser(
        "monitor",
        help="the terminal dashboard of a running engine",
        description="Attach to an engine published by duet run and show its walk live.",
    )
    mon.add_argument(
        "--connect", default="127.0.0.1:5570", metavar="HOST:PORT", help="engine to watch"
    )
    mon.add_argument("--seconds", type=float, help="stop after this long")
    mon.add_argument("--refresh", type=float, default=8.0, help="refreshes per second")
    mon.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
    mon.set_defaults(func=_cmd_monitor)
    for kind, what in (
        ("stage", "the pygame top-down stage view: click to set the target, keys for modes"),
        ("view3d", "the moderngl 3D view of both dancers: drag to orbit, wheel to zoom"),
    ):
        v = sub.add_parser(kind, help=what, description=f"Attach {what}.")
        v.add_argument(
            "--connect", default="127.0.0.1:5570", metavar="HOST:PORT", help="engine to watch"
        )
        v.add_argument("--screenshot", type=Path, help="render one frame offscreen to this PNG")
        v.add_argument("--size", type=_size, help="window or picture size, e.g. 1280x860")
        v.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
        v.set_defaults(func=_cmd_view)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``duet``."""
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except (BvhError, DatabaseError, GraphFileError, ValueError, OSError) as e:
        print(f"duet: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("duet: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
