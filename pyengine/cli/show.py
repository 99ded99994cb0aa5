"""``duet run``, ``duet demo``, ``duet monitor``, ``duet stage``, ``duet view3d``: the show and
the frontends that watch it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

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
from pyengine.library.graph import load_graph
from pyengine.natnet.protocol import (
    DEFAULT_COMMAND_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_MULTICAST_GROUP,
    OUTPUT_DATA_PORT,
    OUTPUT_MULTICAST_GROUP,
)
from pyengine.paths import default_data_dir
from pyengine.show.addresses import DEFAULT_PUBLISH

if TYPE_CHECKING:
    import argparse
    from collections.abc import Callable

    from pyengine._core import MotionGraph
    from pyengine.engine.ensemble import Ensemble
    from pyengine.natnet.client import NatNetClient
    from pyengine.records import Telemetry, TickSnapshot
    from pyengine.show.config import Config
    from pyengine.show.control import Request
    from pyengine.show.outputs import Output
    from pyengine.show.remote import RemoteEngine
    from pyengine.show.server import Show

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


def _show(args: argparse.Namespace, demo: bool = False) -> tuple[Show, str | None]:
    """The show `duet run` (or `duet demo`) asks for: the config file first, options over it."""
    from pyengine.library.data import default_graph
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
    clock_spec = args.clock or cfg.engine.get("clock")
    # With a beat clock the embedded data plays measure-synchronously: phase-locked.
    graph = (
        load_graph(graph_path)
        if graph_path
        else default_graph(progress=not args.quiet, measure=bool(clock_spec))
    )
    # The core owns the default stage; the file may set either side.
    width, depth = DEFAULT_STAGE
    stage = args.stage or (
        float(cfg.stage.get("width", width)),
        float(cfg.stage.get("depth", depth)),
    )
    ensemble = _ensemble(args, cfg, graph, stage, demo)
    _gestures(ensemble, args, cfg)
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
            port = args.command_port or n.get("command_port", DEFAULT_COMMAND_PORT)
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
        keys = args.keys
        if keys is None and cfg.publish.get("keys"):
            assert cfg.source is not None
            keys = cfg.source.parent / str(cfg.publish["keys"])  # relative to the file
        outputs = _outputs(ensemble, args, cfg, client)
        show = Show(
            ensemble,
            outputs=outputs,
            client=client,
            server=server,
            source=source,
            publish=publish,
            control=cfg.publish.get("control"),
            record=args.record,
            keys=keys,
            insecure=args.insecure,
        )
    except BaseException:
        if client is not None:
            client.close()
        if server is not None:
            server.stop()
        raise
    return show, publish


def _ensemble(
    args: argparse.Namespace,
    cfg: Config,
    graph: MotionGraph,
    stage: tuple[float, float],
    demo: bool,
) -> Ensemble:
    """The dancers of the setup file's ``[[dancers]]`` and ``--dancers N`` (the file's
    ``[engine]`` settings for what a dancer does not say)."""
    from pyengine.engine.engine import Engine
    from pyengine.engine.ensemble import Ensemble, dancer_names, starts
    from pyengine.engine.modes import available_modes

    performer = bool(getattr(args, "replay", None) or args.natnet or cfg.natnet)
    unknown = sorted(set(cfg.modes) - set(available_modes()))
    if unknown:
        # A misspelt [modes.avoidd] was silently ignored: its parameters never applied.
        known = ", ".join(available_modes())
        raise ValueError(f"{cfg.source}: [modes.{unknown[0]}] is no mode; the modes: {known}")
    from pyengine.show.config import parse_colour

    n = args.dancers or len(cfg.dancers) or int(cfg.engine.get("dancers", 1))
    specs = [*cfg.dancers[:n], *({} for _ in range(n - len(cfg.dancers)))]
    names = dancer_names(n)
    if n == 1:
        # The demo's dancer starts clear of the replayed performer.
        default = cfg.engine.get("start", (2.0, 1.0, 0.0) if demo else (0.0, 0.0, 0.0))
        places = [tuple(float(v) for v in default)]
    else:
        places = list(starts(n, stage))
    seed = args.seed if args.seed is not None else int(cfg.engine.get("seed", 0))
    budget_ms = args.plugin_budget or cfg.engine.get("plugin_budget_ms")
    settings = {
        "stage": stage,
        "plugin_budget": DEFAULT_PLUGIN_BUDGET if budget_ms is None else float(budget_ms) / 1000,
        "foot_lock": args.foot_lock or cfg.engine.get("foot_lock", FOOT_LOCK_MODES[0]),
        "warp_band": float(
            args.warp_band
            if args.warp_band is not None
            else cfg.engine.get("warp_band", PHASE_LOCK["band"])
        ),
    }
    graphs: dict[str, MotionGraph] = {}
    engines = []
    for i, spec in enumerate(specs):
        g = graph
        if spec.get("graph"):
            # One graph each: a path in the setup file is relative to the file.
            assert cfg.source is not None
            path = str(cfg.source.parent / str(spec["graph"]))
            g = graphs.get(path) or graphs.setdefault(path, load_graph(path))
        start = spec.get("start", places[i])
        engines.append(
            Engine(
                g,
                seed=int(spec.get("seed", seed + i)),
                start=(float(start[0]), float(start[1]), float(start[2])),
                name=str(spec.get("name", names[i])),
                **settings,
            )
        )
    colours = [parse_colour(s["colour"]) if "colour" in s else None for s in specs]
    ensemble = Ensemble(engines, colours)
    clock_spec = args.clock or cfg.engine.get("clock")
    if clock_spec:
        from pyengine.music.clock import parse_clock

        ensemble.clock = parse_clock(str(clock_spec))
    for engine, spec in zip(engines, specs, strict=True):
        mode = (
            args.mode
            or spec.get("mode")
            # A show with a performer keeps clear of them unless told otherwise.
            or cfg.engine.get("mode", "avoid" if demo or performer else "random")
        )
        params = dict(cfg.modes.get(mode, {}))
        params.update(spec.get("params", {}))
        params.update(dict(args.param or []))
        engine.set_mode(mode, **params)
        target = args.target or spec.get("target") or cfg.engine.get("target")
        if target is not None:
            engine.set_target((float(target[0]), float(target[1])))
    return ensemble


def _outputs(
    ensemble: Ensemble,
    args: argparse.Namespace,
    cfg: Config,
    client: NatNetClient | None = None,
) -> list[Output]:
    """The stage outputs of the setup file and the options (``--osc HOST:PORT``,
    ``--vmc HOST[:PORT]``, ``--natnet-out BIND[:PORT]``, ``--psn [GROUP[:PORT]]``). OSC
    carries every dancer under its name; VMC is one avatar a port, so each dancer goes to
    its own port from the one given up; NatNet serves a skeleton per dancer; PosiStageNet a
    tracker per dancer, then the performer."""
    from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT as NATNET_PORT
    from pyengine.show.outputs import (
        PSN_PORT,
        VMC_PORT,
        NatNetOutput,
        OscOutput,
        PsnOutput,
        parse_target,
    )

    graph = ensemble.graph
    names = graph.joint_names
    parents = [int(p) for p in graph.clip_motion(0).parents]
    dancers = [d.name for d in ensemble.dancers]
    bones = dict(cfg.outputs.get("vmc_bones", {}))
    osc = [*cfg.outputs.get("osc", []), *(args.osc or [])]
    vmc = [*cfg.outputs.get("vmc", []), *(args.vmc or [])]
    out: list[Output] = []
    for t in osc:
        first = out[0] if out else None
        assert first is None or isinstance(first, OscOutput)
        out.append(OscOutput(*parse_target(t), names, share=first))
    for t in vmc:
        host, port = parse_target(t, VMC_PORT)
        if port + len(dancers) - 1 > 65535:
            raise ValueError(
                f"--vmc {t}: {len(dancers)} dancers take ports {port} to "
                f"{port + len(dancers) - 1}, past 65535: give a lower port"
            )
        out += [
            OscOutput(host, port + i, names, dancer=d, scheme="vmc", parents=parents, bones=bones)
            for i, d in enumerate(dancers)
        ]
    psn = getattr(args, "psn", None) or cfg.outputs.get("psn")
    if psn:
        out.append(PsnOutput(*parse_target(str(psn), PSN_PORT)))
    natnet = getattr(args, "natnet_out", None) or cfg.outputs.get("natnet")
    if natnet:
        unicast = getattr(args, "natnet_out_unicast", False) or cfg.outputs.get(
            "natnet_unicast", False
        )
        ref = graph.clip_motion(0)
        bind, port = parse_target(str(natnet), NATNET_PORT)
        group = getattr(args, "natnet_out_group", None) or cfg.outputs.get(
            "natnet_group", OUTPUT_MULTICAST_GROUP
        )
        data_port = getattr(args, "natnet_out_data_port", None) or cfg.outputs.get(
            "natnet_data_port", OUTPUT_DATA_PORT
        )
        if client is not None:
            _refuse_collision(client, bind, port, not unicast, group, data_port)
        out.append(
            NatNetOutput(
                bind,
                port,
                names,
                parents,
                ref.offsets,
                1 / graph.frame_time,
                name="Duet" if len(dancers) == 1 else dancers,
                multicast=not unicast,
                group=group,
                data_port=data_port,
            )
        )
    return out


def _refuse_collision(
    client: NatNetClient, bind: str, port: int, multicast: bool, group: str, data_port: int
) -> None:
    """A NatNet output on the input's own server address or multicast stream is refused
    before the show starts (it would talk to Motive's clients as if it were Motive)."""
    import socket

    source = f"the NatNet input from {client.server}:{client.command_port}"
    try:
        same_host = socket.gethostbyname(bind) == socket.gethostbyname(client.server)
    except OSError:
        same_host = False
    if same_host and port == client.command_port:
        raise ValueError(
            f"NatNet out on {bind}:{port} collides with {source} (the same command port): "
            "give --natnet-out another address or port"
        )
    theirs = client.stream
    if multicast and theirs is not None and (group, data_port) == theirs:
        raise ValueError(
            f"NatNet out multicast on {group}:{data_port} collides with {source}, which "
            f"streams on {theirs[0]}:{theirs[1]}: choose another --natnet-out-group or "
            "--natnet-out-data-port"
        )


def _gestures(engine: Ensemble, args: argparse.Namespace, cfg: Config) -> None:
    """The gestures of the setup file and the options (``--gestures``, ``--gesture``)."""
    from pyengine.engine.gestures import GestureError, load_recordings, parse_actions

    g = cfg.gestures
    where = args.gestures
    if where is None and g.get("recordings"):
        assert cfg.source is not None
        where = cfg.source.parent / str(g["recordings"])  # relative to the file
    actions = parse_actions(dict(g.get("actions", {})))
    actions.update(parse_actions(args.gesture or []))
    if where is None:
        if actions:
            raise GestureError("gesture actions are given but no recordings (--gestures DIR)")
        return
    recordings = load_recordings(where)
    unknown = sorted(set(actions) - {r.name for r in recordings})
    if unknown:
        raise GestureError(f"{where}: no recording of the gesture {', '.join(unknown)}")
    engine.set_gestures(
        recordings,
        actions,
        args.gesture_refractory or float(g.get("refractory", GESTURE_REFRACTORY)),
    )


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
    show, publish = _show(args, demo=demo)
    with show:
        if publish is not None:
            print(
                f"publishing on {publish}, control on {show.control_address}",
                file=sys.stderr,
                flush=True,
            )
        recorders = dict(show.recorders)
        code = _serve(
            show, args, None if publish is None else "-> " + publish.removeprefix("tcp://")
        )
        for name, rec in recorders.items():
            print(f"recorded {rec.frames} frames of {name} to {rec.path}", file=sys.stderr)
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
        "--frontend",
        choices=["monitor", "stage", "view3d", "none"],
        default="monitor" if demo else "none",
        help="frontend in this process (default: %(default)s)",
    )
    p.add_argument(
        "--screenshot", type=Path, help="with --frontend stage|view3d: one picture, then stop"
    )
    p.add_argument("--size", type=size, help="window or picture size, e.g. 1280x860")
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
        v.add_argument("--size", type=size, help="window or picture size, e.g. 1280x860")
        v.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the engine")
        v.add_argument("--keys", type=Path, metavar="DIR", help=KEYS_HELP)
        v.set_defaults(func=_cmd_view)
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
