"""A show's settings, resolved once: each setting's default from its owner, then the setup
file (`pyengine.show.config`), then the options (``duet run``'s, or a script's), into one
typed record, `ShowSettings`, that `open_show` turns into a running `Show`.

`resolve` is the only place a setting is merged: ``duet run``, ``duet demo`` and the API read
the record, never the file or the options again. ``duet run --settings`` prints it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pyengine._core import DEFAULT_STAGE, FOOT_LOCK_MODES, GESTURE_REFRACTORY, PHASE_LOCK
from pyengine.net import LOOPBACK

if TYPE_CHECKING:
    from pyengine.engine.engine import Engine
    from pyengine.engine.ensemble import Ensemble
    from pyengine.library.graph import MotionGraph
    from pyengine.natnet.client import NatNetClient
    from pyengine.show.config import Config
    from pyengine.show.log import LogWriter
    from pyengine.show.outputs import Output
    from pyengine.show.server import Show

OPTIONS = (
    "graph",
    "natnet",
    "command_port",
    "data_port",
    "multicast",
    "interface",
    "replay",
    "stage",
    "clock",
    "publish",
    "no_publish",
    "keys",
    "insecure",
    "record",
    "plugin_budget",
    "foot_lock",
    "warp_band",
    "dancers",
    "seed",
    "mode",
    "param",
    "target",
    "osc",
    "vmc",
    "psn",
    "natnet_out",
    "natnet_out_unicast",
    "natnet_out_group",
    "natnet_out_data_port",
    "gestures",
    "gesture",
    "gesture_refractory",
    "web",
    "web_rate",
    "log",
    "motive_record",
)
"""The options `resolve` reads, named as ``duet run``'s (``--natnet-out`` is ``natnet_out``;
``plugin_budget`` in milliseconds, as on the command line)."""

DEMO_START = (2.0, 1.0, 0.0)
"""Where the demo's one dancer starts: clear of the replayed performer."""


@dataclass(frozen=True)
class NatNetSettings:
    """The Motive server the performer comes from."""

    server: str
    command_port: int
    data_port: int | None = None
    """None: the one the server announces."""
    multicast: bool | None = None
    """None: as the server announces."""
    interface: str | None = None
    skeleton: str | None = None
    """None: the first skeleton."""


@dataclass(frozen=True)
class DancerSettings:
    """One virtual dancer."""

    name: str
    mode: str
    params: Mapping[str, Any]
    start: tuple[float, float, float]
    seed: int
    target: tuple[float, float] | None = None
    colour: tuple[int, int, int] | None = None
    graph: Path | None = None
    """Its own graph file (None: the show's)."""


@dataclass(frozen=True)
class OutputSettings:
    """Where every tick goes besides the frontends (`pyengine.show.outputs`)."""

    osc: tuple[str, ...] = ()
    vmc: tuple[str, ...] = ()
    vmc_bones: Mapping[str, str] = field(default_factory=dict)
    psn: str | None = None
    psn_interface: str | None = None
    """The card PosiStageNet is sent from (None: the system's choice)."""
    natnet: str | None = None
    natnet_unicast: bool = False
    natnet_group: str | None = None
    """None: Duet's own output group."""
    natnet_data_port: int | None = None
    """None: Duet's own output data port."""


@dataclass(frozen=True)
class GestureSettings:
    recordings: Path
    actions: Mapping[str, str]
    """Gesture name to action text (`pyengine.engine.gestures.parse_action`)."""
    refractory: float


@dataclass(frozen=True)
class WebSettings:
    """The choreographer's tablet page (`frontends.web`)."""

    host: str
    port: int
    rate: int | None = None
    """Frames a second a page gets unless it asks (None: the page server's default)."""
    token: str | None = None
    """The access token beyond loopback (None: the one kept in the cache folder)."""


@dataclass(frozen=True)
class ShowSettings:
    """Everything a show is made from."""

    graph: Path | None
    """The graph file (None: the embedded data's, measure-synchronous under a clock)."""
    clock: str | None
    stage: tuple[float, float]
    dancers: tuple[DancerSettings, ...]
    plugin_budget: float | None
    """Seconds a plugin decision may take (None: all it takes)."""
    foot_lock: str
    warp_band: float
    replay: Path | None = None
    """A take replayed on loopback as the performer (instead of `natnet`)."""
    natnet: NatNetSettings | None = None
    publish: str | None = None
    """The snapshots' address (None: not published)."""
    control: str | None = None
    """The control channel's address (None: the port after `publish`)."""
    keys: Path | None = None
    insecure: bool = False
    record: Path | None = None
    outputs: OutputSettings = field(default_factory=OutputSettings)
    gestures: GestureSettings | None = None
    web: WebSettings | None = None
    """The tablet page, when asked for."""
    log: Path | None = None
    """The show log's file (`pyengine.show.log`), when asked for."""
    motive_record: bool = False
    """Ask Motive to record its own take, named as the log, while the show runs."""


def _beside(cfg: Config, value: object) -> Path:
    """A path the setup file gives, relative to the file wherever duet runs from."""
    assert cfg.source is not None
    return cfg.source.parent / str(value)


def _first(*values: Any) -> Any:
    """The first value given (not None); options come first, then the file, then defaults."""
    return next((v for v in values if v is not None), None)


def resolve(cfg: Config, options: Mapping[str, Any], *, demo: bool = False) -> ShowSettings:
    """The settings of ``cfg`` with ``options`` over it (keys as ``duet run``'s options, a
    missing or None value not given), every default read from its owner. ValueError names
    a setting that cannot be used."""
    from pyengine.engine.engine import DEFAULT_PLUGIN_BUDGET
    from pyengine.engine.modes import available_modes
    from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT
    from pyengine.paths import default_data_dir
    from pyengine.show.addresses import DEFAULT_PUBLISH, tcp_address

    unknown_options = sorted(set(options) - set(OPTIONS))
    if unknown_options:
        raise ValueError(f"no setting {unknown_options[0]!r}; the settings: {', '.join(OPTIONS)}")

    def opt(name: str) -> Any:
        return options.get(name)

    e, n = cfg.engine, cfg.natnet
    unknown = sorted(set(cfg.modes) - set(available_modes()))
    if unknown:
        # A misspelt [modes.avoidd] was silently ignored: its parameters never applied.
        known = ", ".join(available_modes())
        raise ValueError(f"{cfg.source}: [modes.{unknown[0]}] is no mode; the modes: {known}")
    graph = opt("graph") or (_beside(cfg, e["graph"]) if e.get("graph") else None)
    width, depth = DEFAULT_STAGE  # the core owns the default stage; the file may set a side
    stage = opt("stage") or (
        float(cfg.stage.get("width", width)),
        float(cfg.stage.get("depth", depth)),
    )
    replay = opt("replay")
    if demo and replay is None:
        replay = default_data_dir() / "wander.bvh"
    natnet = None
    if replay is None and (opt("natnet") or n):
        multicast = n.get("multicast")
        if opt("multicast") is not None:
            multicast = opt("multicast") == "multicast"
        natnet = NatNetSettings(
            server=_first(opt("natnet"), n.get("server"), LOOPBACK),
            command_port=int(
                _first(opt("command_port"), n.get("command_port"), DEFAULT_COMMAND_PORT)
            ),
            data_port=_first(opt("data_port"), n.get("data_port")),
            multicast=multicast,
            interface=_first(opt("interface"), n.get("interface")),
            skeleton=n.get("skeleton"),
        )
    publish = None
    if not opt("no_publish") and (opt("publish") or not demo):
        publish = tcp_address(_first(opt("publish"), cfg.publish.get("address"), DEFAULT_PUBLISH))
    keys = opt("keys") or (_beside(cfg, cfg.publish["keys"]) if cfg.publish.get("keys") else None)
    budget_ms = _first(opt("plugin_budget"), e.get("plugin_budget_ms"))
    stage = (float(stage[0]), float(stage[1]))
    # A show with a performer keeps clear of them unless told otherwise.
    performer = replay is not None or natnet is not None
    return ShowSettings(
        graph=None if graph is None else Path(graph),
        clock=_first(opt("clock"), e.get("clock")),
        stage=stage,
        dancers=_dancers(cfg, options, stage, performer=performer, demo=demo),
        plugin_budget=DEFAULT_PLUGIN_BUDGET if budget_ms is None else float(budget_ms) / 1000,
        foot_lock=str(_first(opt("foot_lock"), e.get("foot_lock"), FOOT_LOCK_MODES[0])),
        warp_band=float(_first(opt("warp_band"), e.get("warp_band"), PHASE_LOCK["band"])),
        replay=None if replay is None else Path(replay),
        natnet=natnet,
        publish=publish,
        control=cfg.publish.get("control"),
        keys=None if keys is None else Path(keys),
        insecure=bool(opt("insecure")),
        record=None if opt("record") is None else Path(opt("record")),
        outputs=OutputSettings(
            osc=(*cfg.outputs.get("osc", []), *(opt("osc") or [])),
            vmc=(*cfg.outputs.get("vmc", []), *(opt("vmc") or [])),
            vmc_bones=dict(cfg.outputs.get("vmc_bones", {})),
            psn=_first(opt("psn"), cfg.outputs.get("psn")),
            psn_interface=_first(
                cfg.outputs.get("psn_interface"), opt("interface"), n.get("interface")
            ),
            natnet=_first(opt("natnet_out"), cfg.outputs.get("natnet")),
            natnet_unicast=bool(opt("natnet_out_unicast") or cfg.outputs.get("natnet_unicast")),
            natnet_group=_first(opt("natnet_out_group"), cfg.outputs.get("natnet_group")),
            natnet_data_port=_first(
                opt("natnet_out_data_port"), cfg.outputs.get("natnet_data_port")
            ),
        ),
        gestures=_gestures(cfg, options),
        web=_web(cfg, options),
        log=_log_file(cfg, options),
        motive_record=bool(options.get("motive_record") or cfg.log.get("motive_record")),
    )


def _log_file(cfg: Config, options: Mapping[str, Any]) -> Path | None:
    if options.get("log") is not None:
        return Path(options["log"])
    return _beside(cfg, cfg.log["file"]) if cfg.log.get("file") else None


def _web(cfg: Config, options: Mapping[str, Any]) -> WebSettings | None:
    from pyengine.show.addresses import web_address

    address = _first(options.get("web"), cfg.web.get("address"))
    if address is None:
        return None
    host, port = web_address(address)
    rate = _first(options.get("web_rate"), cfg.web.get("rate"))
    return WebSettings(host, port, None if rate is None else int(rate), cfg.web.get("token"))


def _dancers(
    cfg: Config,
    options: Mapping[str, Any],
    stage: tuple[float, float],
    *,
    performer: bool,
    demo: bool,
) -> tuple[DancerSettings, ...]:
    """The file's ``[[dancers]]``, then as many more as ``dancers`` asks; what a dancer does
    not say comes from ``[engine]``, then the options over both."""
    from pyengine.engine.ensemble import dancer_names, starts
    from pyengine.show.config import parse_colour

    def opt(name: str) -> Any:
        return options.get(name)

    e = cfg.engine
    count = opt("dancers") or len(cfg.dancers) or int(e.get("dancers", 1))
    specs = [*cfg.dancers[:count], *({} for _ in range(count - len(cfg.dancers)))]
    names = dancer_names(count)
    if count == 1:
        default = e.get("start", DEMO_START if demo else (0.0, 0.0, 0.0))
        places = [tuple(float(v) for v in default)]
    else:
        places = list(starts(count, stage))
    seed = int(_first(opt("seed"), e.get("seed"), 0))
    fallback_mode = e.get("mode", "avoid" if performer else "random")
    dancers = []
    for i, spec in enumerate(specs):
        mode = str(_first(opt("mode"), spec.get("mode"), fallback_mode))
        params = {**cfg.modes.get(mode, {}), **spec.get("params", {}), **dict(opt("param") or [])}
        start = spec.get("start", places[i])
        target = _first(opt("target"), spec.get("target"), e.get("target"))
        dancers.append(
            DancerSettings(
                name=str(spec.get("name", names[i])),
                mode=mode,
                params=params,
                start=(float(start[0]), float(start[1]), float(start[2])),
                seed=int(spec.get("seed", seed + i)),
                target=None if target is None else (float(target[0]), float(target[1])),
                colour=parse_colour(spec["colour"]) if "colour" in spec else None,
                graph=_beside(cfg, spec["graph"]) if spec.get("graph") else None,
            )
        )
    return tuple(dancers)


def _gestures(cfg: Config, options: Mapping[str, Any]) -> GestureSettings | None:
    """The gestures of the setup file and the options (``--gestures``, ``--gesture``)."""
    from pyengine.engine.gestures import GestureError, parse_actions

    g = cfg.gestures
    where = options.get("gestures")
    if where is None and g.get("recordings"):
        where = _beside(cfg, g["recordings"])
    actions = parse_actions(dict(g.get("actions", {})))
    actions.update(parse_actions(options.get("gesture") or []))
    if where is None:
        if actions:
            raise GestureError("gesture actions are given but no recordings (--gestures DIR)")
        return None
    return GestureSettings(
        recordings=Path(where),
        actions={name: str(action) for name, action in actions.items()},
        refractory=float(
            _first(options.get("gesture_refractory"), g.get("refractory"), GESTURE_REFRACTORY)
        ),
    )


def open_show(settings: ShowSettings, *, progress: bool = False) -> Show:
    """The show ``settings`` describe, its performer source connected (a replay server on
    loopback, or Motive), its outputs open; nothing is left open if any part fails."""
    from pyengine.natnet import NatNetClient, ReplayServer
    from pyengine.show.server import Show

    graph = graph_of(settings, progress)
    ensemble = ensemble_of(settings, graph)
    if settings.gestures is not None:
        apply_gestures(ensemble, settings.gestures)
    server = client = None
    log: LogWriter | None = None
    source = "none"
    try:
        if settings.replay is not None:
            # A take replayed on loopback and ingested exactly like a Motive stream.
            server = ReplayServer(settings.replay, loop=True, multicast=False, command_port=0)
            server.start()
            client = NatNetClient(command_port=server.command_port).connect()
            client.wait_for_pose(5.0)  # the show starts with the performer known
            v = server.version
            source = f"replay {settings.replay.name}, NatNet {v.major}.{v.minor} on loopback"
        elif settings.natnet is not None:
            n = settings.natnet
            client = NatNetClient(
                n.server,
                command_port=n.command_port,
                data_port=n.data_port,
                multicast=n.multicast,
                interface=n.interface,
                skeleton=n.skeleton,
            ).connect()
            source = f"natnet {n.server}:{n.command_port}"
        if settings.log is not None:
            log = open_log(settings, graph, ensemble)
        return Show(
            ensemble,
            log=log,
            motive_take=_motive_take(settings) if settings.motive_record else None,
            outputs=open_outputs(ensemble, settings.outputs, client),
            client=client,
            server=server,
            source=source,
            publish=settings.publish,
            control=settings.control,
            record=settings.record,
            keys=settings.keys,
            insecure=settings.insecure,
        )
    except BaseException:
        if log is not None:
            log.close()
        if client is not None:
            client.close()
        if server is not None:
            server.stop()
        raise


def _motive_take(settings: ShowSettings) -> str:
    """The name Motive records its take under: the log's, else the time the show began."""
    import time

    if settings.log is not None:
        return settings.log.stem
    return time.strftime("duet-%Y%m%d-%H%M%S")


def open_log(settings: ShowSettings, graph: MotionGraph, ensemble: Ensemble) -> LogWriter:
    """The show log ``settings.log`` names, its header written: what the show is made of."""
    import time

    from pyengine._core import __version__
    from pyengine.show.codec import to_plain
    from pyengine.show.log import LOG_VERSION, LogHeader, LogWriter

    assert settings.log is not None
    clock = ensemble.clock
    header = LogHeader(
        version=LOG_VERSION,
        duet=__version__,
        started=time.time(),
        settings=to_plain(settings),
        graph=graph.identity(),
        frame_time=graph.frame_time,
        dancers=tuple(d.name for d in ensemble.dancers),
        clock_logged=clock is not None and not clock.replayable,
    )
    return LogWriter(settings.log, header)


def graph_of(settings: ShowSettings, progress: bool = False) -> MotionGraph:
    """The graph ``settings`` dance on (its file, or the embedded data's)."""
    from pyengine.library.data import default_graph
    from pyengine.library.graph import load_graph

    if settings.graph is not None:
        return load_graph(settings.graph)
    # With a beat clock the embedded data plays measure-synchronously: phase-locked.
    return default_graph(progress=progress, measure=settings.clock is not None)


def ensemble_of(settings: ShowSettings, graph: MotionGraph) -> Ensemble:
    """The dancers ``settings`` describe on ``graph``, in their modes, with the clock (the
    show's, and a replay's, one way to make them)."""
    from pyengine.engine.engine import Engine
    from pyengine.engine.ensemble import Ensemble
    from pyengine.library.graph import load_graph

    graphs: dict[Path, MotionGraph] = {}
    engines = []
    for d in settings.dancers:
        g = graph
        if d.graph is not None:
            g = graphs.get(d.graph) or graphs.setdefault(d.graph, load_graph(d.graph))
        engines.append(
            Engine(
                g,
                seed=d.seed,
                start=d.start,
                name=d.name,
                stage=settings.stage,
                plugin_budget=settings.plugin_budget,
                foot_lock=settings.foot_lock,
                warp_band=settings.warp_band,
            )
        )
    ensemble = Ensemble(engines, [d.colour for d in settings.dancers])
    if settings.clock is not None:
        from pyengine.music.clock import parse_clock

        ensemble.clock = parse_clock(settings.clock)
    for engine, d in zip(engines, settings.dancers, strict=True):
        engine.set_mode(d.mode, **d.params)
        if d.target is not None:
            engine.set_target(d.target)
    return ensemble


def apply_gestures(ensemble: Ensemble | Engine, g: GestureSettings) -> None:
    """Read the recordings ``g`` names and map its actions (every name must be recorded)."""
    from pyengine.engine.gestures import GestureError, load_recordings, parse_actions

    recordings = load_recordings(g.recordings)
    unknown = sorted(set(g.actions) - {r.name for r in recordings})
    if unknown:
        raise GestureError(f"{g.recordings}: no recording of the gesture {', '.join(unknown)}")
    ensemble.set_gestures(recordings, parse_actions(dict(g.actions)), g.refractory)


def open_outputs(
    ensemble: Ensemble, o: OutputSettings, client: NatNetClient | None = None
) -> list[Output]:
    """The stage outputs ``o`` names. OSC carries every dancer under its name; VMC is one
    avatar a port, so each dancer goes to its own port from the one given up; NatNet serves a
    skeleton per dancer; PosiStageNet a tracker per dancer, then the performer."""
    from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT as NATNET_PORT
    from pyengine.natnet.protocol import OUTPUT_DATA_PORT, OUTPUT_MULTICAST_GROUP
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
    out: list[Output] = []
    for t in o.osc:
        first = out[0] if out else None
        assert first is None or isinstance(first, OscOutput)
        out.append(OscOutput(*parse_target(t), names, share=first))
    for t in o.vmc:
        host, port = parse_target(t, VMC_PORT)
        if port + len(dancers) - 1 > 65535:
            raise ValueError(
                f"--vmc {t}: {len(dancers)} dancers take ports {port} to "
                f"{port + len(dancers) - 1}, past 65535: give a lower port"
            )
        out += [
            OscOutput(
                host, port + i, names, dancer=d, scheme="vmc", parents=parents, bones=o.vmc_bones
            )
            for i, d in enumerate(dancers)
        ]
    if o.psn:
        out.append(PsnOutput(*parse_target(str(o.psn), PSN_PORT), interface=o.psn_interface))
    if o.natnet:
        bind, port = parse_target(str(o.natnet), NATNET_PORT)
        group = o.natnet_group or OUTPUT_MULTICAST_GROUP
        data_port = o.natnet_data_port or OUTPUT_DATA_PORT
        if client is not None:
            _refuse_collision(client, bind, port, not o.natnet_unicast, group, data_port)
        out.append(
            NatNetOutput(
                bind,
                port,
                names,
                parents,
                graph.clip_motion(0).offsets,
                1 / graph.frame_time,
                name="Duet" if len(dancers) == 1 else dancers,
                multicast=not o.natnet_unicast,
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
