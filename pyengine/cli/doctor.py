"""``duet doctor``: the night before the show, one page that says what is wrong and how to fix
it. Each check is one line, OK, WARN or FAIL, with the fix; ``--json`` gives the same record.

It checks what a show on this machine depends on, as `duet run` would use it: the install
(version, the core's build, the extras and what each enables), the network (this machine's
addresses, the card that reaches Motive, NatNet arriving on it: rate, version, skeleton,
latency), the ports the show binds and the keys beyond loopback, a display and OpenGL for
the views, sound input for ``--clock live``, an Ableton Link session for ``--clock link``,
the graph cache, and the setup file (every key checked by the settings' own resolver).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import json
import platform
import socket
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pyengine.net import local_addresses

if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterator

    from pyengine.show.settings import ShowSettings

Status = Literal["OK", "WARN", "FAIL"]


@dataclass(frozen=True)
class Check:
    """One line of the report."""

    area: str
    """What it is about: install, extras, network, natnet, ports, keys, display, sound, link,
    cache, setup."""
    status: Status
    found: str
    """What was found, in one line."""
    fix: str | None = None
    """What to do about it (None when nothing is wrong)."""


@dataclass(frozen=True)
class Report:
    """Every check, in the order they ran; ``ok`` when none failed."""

    checks: tuple[Check, ...]

    @property
    def ok(self) -> bool:
        return all(c.status != "FAIL" for c in self.checks)


EXTRA_USES = {
    "monitor": "the terminal monitor (duet monitor, --frontend monitor)",
    "stage": "the stage view (duet stage, --frontend stage)",
    "view3d": "the 3D view (duet view3d, --frontend view3d)",
    "audio": "beat tracking of a WAV file or a sound card (--clock audio, --clock live)",
    "link": "an Ableton Link session as the beat clock (--clock link)",
    "cluster": "builds on a Dask cluster (duet build --cluster, --workers)",
    "web": "the choreographer's tablet page (duet web, duet run --web)",
}
"""What each optional install enables (pyproject.toml says what each holds)."""


def installed(dist: str) -> str | None:
    """The installed version of the distribution ``dist``, or None."""
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def _extra_requirements() -> dict[str, list[str]]:
    """Each extra's distributions (`pyengine.cli.extra_requirements`, the one reader)."""
    from pyengine.cli import extra_requirements

    out: dict[str, list[str]] = {extra: [] for extra in EXTRA_USES}
    for extra, dist in extra_requirements():
        if extra in out:
            out[extra].append(dist)
    return out


def check_install() -> Iterator[Check]:
    from pyengine import _core

    version = _core.__version__
    where = Path(_core.__file__ or "")
    # An abi3 build says so in its file name: _core.abi3.so, or _core.pyd on Windows.
    abi3 = ".abi3." in where.name or where.name == "_core.pyd"
    build = "a debug build" if _core.DEBUG_BUILD else "a release build"
    found = (
        f"duet {version}, {build} of the core ({'abi3' if abi3 else 'for this Python only'}), "
        f"Python {platform.python_version()} on {sys.platform} {platform.machine()}"
    )
    if _core.DEBUG_BUILD:
        yield Check(
            "install",
            "WARN",
            found,
            "a debug core is many times slower: reinstall a release build (pip install .)",
        )
    else:
        yield Check("install", "OK", found)
    for extra, dists in _extra_requirements().items():
        missing = [d for d in dists if installed(d) is None]
        uses = EXTRA_USES[extra]
        if not dists:
            continue
        if missing:
            yield Check(
                "extras",
                "WARN",
                f"{extra}: not installed ({', '.join(missing)}), so no {uses}",
                f"pip install 'duet[{extra}]'",
            )
        else:
            have = ", ".join(f"{d} {installed(d)}" for d in dists)
            yield Check("extras", "OK", f"{extra}: {have}: {uses}")


def route_to(host: str, port: int) -> str | None:
    """The local address this machine sends to ``host`` from (None if it has no route)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect((host, port))  # UDP: no packet is sent, the route is looked up
            return str(s.getsockname()[0])
    except OSError:
        return None


def check_network(host: str | None, interface: str | None, port: int) -> Iterator[Check]:
    addresses = local_addresses()
    yield Check("network", "OK", f"this machine's addresses: {', '.join(addresses)}")
    if interface is not None and interface not in addresses and interface != "0.0.0.0":
        yield Check(
            "network",
            "FAIL",
            f"--interface {interface} is not an address of this machine",
            f"name one of {', '.join(addresses)} (the card on the capture network)",
        )
    if host is None:
        return
    try:
        ip = socket.gethostbyname(host)
    except OSError as e:
        yield Check(
            "network", "FAIL", f"{host} is not a known host ({e})", "give Motive's IP address"
        )
        return
    via = route_to(ip, port)
    if via is None:
        yield Check(
            "network",
            "FAIL",
            f"no route from this machine to {host} ({ip})",
            "connect this machine to the capture network, or check the address",
        )
    elif interface not in (None, "0.0.0.0", via):
        yield Check(
            "network",
            "WARN",
            f"{host} is reached through {via}, not the --interface {interface}",
            f"receive on {via} (--interface {via}) unless the capture network is on {interface}",
        )
    else:
        yield Check("network", "OK", f"{host} ({ip}) is reached through {via}")


def check_natnet(
    host: str,
    command_port: int,
    interface: str | None,
    multicast: bool | None,
    seconds: float,
) -> Iterator[Check]:
    from pyengine.natnet.client import NatNetClient, NatNetTimeout

    client = NatNetClient(
        host,
        command_port=command_port,
        interface=interface,
        multicast=multicast,
        timeout=min(3.0, max(0.5, seconds)),
        name="duet-doctor",
    )
    try:
        client.connect()
    except NatNetTimeout:
        yield Check(
            "natnet",
            "FAIL",
            f"no NatNet server answered at {host}:{command_port}",
            "is Motive streaming (Data Streaming on, the local interface set to the capture "
            "network), is this its address, and does the firewall let UDP "
            f"{command_port} and the data port in on this machine?",
        )
        return
    except OSError as e:
        yield Check("natnet", "FAIL", str(e), "name the card on the capture network: --interface")
        return
    try:
        info = client.info
        assert info is not None
        how = "multicast" if client.multicast else "unicast"
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            time.sleep(0.05)
        stats = client.stats()
        where = f"{how} on {client.interface}"
        server = f"{info.application} {info.version}, NatNet {stats.natnet_version}"
        if stats.frames == 0:
            hint = (
                "multicast is not reaching this card: name the card on the capture network "
                "(--interface ADDRESS), or receive by unicast (--unicast)"
                if client.multicast
                else "unicast frames are not arriving: check the firewall for UDP on this "
                "machine, and that Motive streams unicast"
            )
            yield Check(
                "natnet",
                "FAIL",
                f"{server} answered at {host}:{command_port}, but no frames arrived "
                f"({where}) in {seconds:g} s",
                f"{hint}; a firewall dropping UDP is the other usual cause",
            )
            return
        models = client.models
        names = [s.name for s in models.skeletons] if models is not None else []
        skeleton = f"skeletons {', '.join(names)}" if names else "no skeleton described"
        latency = f", latency {stats.latency_ms:.1f} ms" if stats.latency_ms is not None else ""
        found = (
            f"{server} at {host}: {stats.fps:.0f} frames/s {where}, {skeleton}{latency}; "
            f"{stats.drops} dropped, {stats.decode_errors} bad"
        )
        if not names:
            yield Check("natnet", "WARN", found, "add the performer's skeleton in Motive")
        elif stats.drops > stats.frames // 100:
            yield Check(
                "natnet", "WARN", found, "frames are lost: check the network between the two"
            )
        else:
            yield Check("natnet", "OK", found)
    finally:
        client.close()


def _busy(host: str, port: int, kind: int) -> OSError | None:
    """Why ``host:port`` cannot be bound (None if it can)."""
    try:
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, port))
    except OSError as e:
        return e
    return None


def check_ports(settings: ShowSettings) -> Iterator[Check]:
    from pyengine.show.addresses import control_address
    from pyengine.show.keys import KeysError, is_loopback, load_server_keys

    binds: list[tuple[str, str, int, int]] = []
    if settings.publish is not None:
        for what, address in (
            ("publishing", settings.publish),
            ("control", settings.control or control_address(settings.publish)),
        ):
            bind_host, _, bind_port = address.removeprefix("tcp://").rpartition(":")
            binds.append((what, bind_host.strip("[]"), int(bind_port), socket.SOCK_STREAM))
    if settings.outputs.natnet:
        from pyengine.natnet.protocol import DEFAULT_COMMAND_PORT
        from pyengine.show.outputs import parse_target

        out_host, out_port = parse_target(settings.outputs.natnet, DEFAULT_COMMAND_PORT)
        binds.append(("NatNet out", out_host, out_port, socket.SOCK_DGRAM))
    for what, host, port, kind in binds:
        if port == 0:
            continue
        proto = "TCP" if kind == socket.SOCK_STREAM else "UDP"
        e = _busy(host, port, kind)
        if e is None:
            yield Check("ports", "OK", f"{what}: {proto} {host}:{port} is free")
        else:
            yield Check(
                "ports",
                "FAIL",
                f"{what}: {proto} {host}:{port} cannot be bound ({e.strerror or e})",
                "stop what holds it (another duet run?) or choose another port"
                if e.errno in (98, 48, 10048)
                else f"is {host} an address of this machine?",
            )
    if settings.publish is not None and not is_loopback(settings.publish):
        if settings.keys is None and not settings.insecure:
            yield Check(
                "keys",
                "FAIL",
                f"{settings.publish} is beyond loopback, and no keys are given",
                "make keys (duet keys DIR) and pass --keys DIR, or --insecure on a closed network",
            )
        elif settings.keys is not None:
            try:
                load_server_keys(settings.keys)
                yield Check("keys", "OK", f"{settings.keys}: the show's keys and its clients'")
            except (KeysError, OSError) as e:
                yield Check("keys", "FAIL", str(e), f"duet keys {settings.keys} --client NAME")


def check_display() -> Iterator[Check]:
    from pyengine.system import has_display

    if has_display():
        yield Check("display", "OK", "a display for the stage and 3D views")
    else:
        yield Check(
            "display",
            "WARN",
            "no display (DISPLAY is not set): the views can only make pictures",
            "run the views where a screen is, attached with --connect, or use --screenshot",
        )
    if installed("moderngl") is None:
        return
    try:
        import moderngl

        # The stubs type `backend` wrongly; it is the string naming the context provider.
        ctx = (
            moderngl.create_standalone_context()
            if has_display()
            else moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        )
    except Exception as e:  # a driver may fail in any way
        yield Check(
            "display",
            "WARN",
            f"no OpenGL context for the 3D view ({type(e).__name__}: {e})",
            "install the graphics driver (or Mesa's EGL: apt install libegl1 libegl-mesa0)",
        )
        return
    try:
        gl = ctx.info.get("GL_VERSION", "?")
        renderer = ctx.info.get("GL_RENDERER", "?")
    finally:
        ctx.release()
    yield Check("display", "OK", f"OpenGL {gl} ({renderer}) for the 3D view")


def check_sound(clock: str | None) -> Iterator[Check]:
    wants_live = clock is not None and clock.startswith("live")
    if installed("sounddevice") is None:
        if wants_live:
            yield Check(
                "sound",
                "FAIL",
                f"--clock {clock} needs sounddevice, which is not installed",
                "pip install 'duet[audio]'",
            )
        return
    try:
        import sounddevice

        devices = [d for d in sounddevice.query_devices() if d["max_input_channels"] > 0]
    except Exception as e:  # PortAudio missing or failing
        yield Check(
            "sound",
            "FAIL" if wants_live else "WARN",
            f"the sound devices cannot be listed ({type(e).__name__}: {e})",
            "install PortAudio (apt install libportaudio2)",
        )
        return
    if not devices:
        yield Check(
            "sound",
            "FAIL" if wants_live else "WARN",
            "no sound input device: --clock live cannot hear the music",
            "plug in the sound card and give it with --clock live:DEVICE",
        )
        return
    names = ", ".join(str(d["name"]) for d in devices[:4])
    yield Check("sound", "OK", f"{len(devices)} sound inputs for --clock live: {names}")


def check_link(clock: str | None, seconds: float) -> Iterator[Check]:
    if clock is None or not clock.startswith("link"):
        return
    from pyengine.music.clock import ClockError, parse_clock

    try:
        link = parse_clock(clock)
    except (ClockError, ValueError, ModuleNotFoundError) as e:
        yield Check("link", "FAIL", f"--clock {clock}: {e}", "pip install 'duet[link]'")
        return
    try:
        deadline = time.monotonic() + seconds
        peers = 0
        while time.monotonic() < deadline and peers == 0:
            time.sleep(0.1)
            peers = int(getattr(link, "peers", 0))
    finally:
        with contextlib.suppress(Exception):
            getattr(link, "close", lambda: None)()
    if peers == 0:
        yield Check(
            "link",
            "WARN",
            f"no other Ableton Link peer in {seconds:g} s: the clock would not be confident",
            "start Link in the DJ software or DAW, on this network",
        )
    else:
        yield Check("link", "OK", f"an Ableton Link session with {peers} other peers")


def check_cache() -> Iterator[Check]:
    from pyengine.library.graph import GraphFileError, load_graph
    from pyengine.paths import cache_dir

    folder = cache_dir()
    files = sorted(folder.glob("*.duetgraph")) if folder.is_dir() else []
    if not files:
        yield Check("cache", "OK", f"{folder}: empty (the default graph is built at first use)")
        return
    size = sum(f.stat().st_size for f in files)
    for f in files:
        try:
            load_graph(f)
        except (GraphFileError, OSError) as e:
            yield Check(
                "cache", "FAIL", f"{f.name} does not load: {e}", f"delete {f} (it is rebuilt)"
            )
            return
    yield Check(
        "cache", "OK", f"{folder}: {len(files)} graphs, {size / 1e6:.1f} MB, every one loads"
    )


def _settings(args: argparse.Namespace) -> tuple[ShowSettings | None, Check]:
    from pyengine.cli.show import resolve_settings

    try:
        settings = resolve_settings(args)
    except ValueError as e:
        return None, Check("setup", "FAIL", str(e), "fix the setup file or the option named")
    where = f"{args.config}: every key valid" if args.config else "no setup file"
    return settings, Check("setup", "OK", f"{where}, the settings resolve as duet run's")


def run_checks(args: argparse.Namespace) -> Report:
    """Every check, as `duet doctor` runs them."""
    checks: list[Check] = []
    checks += check_install()
    settings, setup = _settings(args)
    checks.append(setup)
    natnet = settings.natnet if settings is not None else None
    host = natnet.server if natnet is not None else None
    interface = natnet.interface if natnet is not None else args.interface
    command_port = natnet.command_port if natnet is not None else 1510
    checks += check_network(host, interface, command_port)
    if natnet is not None and not any(c.area == "network" and c.status == "FAIL" for c in checks):
        checks += check_natnet(
            natnet.server, natnet.command_port, natnet.interface, natnet.multicast, args.seconds
        )
    if settings is not None:
        checks += check_ports(settings)
    checks += check_display()
    clock = settings.clock if settings is not None else None
    checks += check_sound(clock)
    checks += check_link(clock, args.seconds)
    checks += check_cache()
    return Report(tuple(checks))


def _cmd_doctor(args: argparse.Namespace) -> int:
    report = run_checks(args)
    if args.json:
        json.dump(
            {"ok": report.ok, "checks": [dataclasses.asdict(c) for c in report.checks]},
            sys.stdout,
            indent=2,
        )
        print()
    else:
        for c in report.checks:
            print(f"{c.status:<4}  {c.area:<8} {c.found}")
            if c.fix:
                print(f"{'':<14} -> {c.fix}")
        failed = sum(c.status == "FAIL" for c in report.checks)
        warned = sum(c.status == "WARN" for c in report.checks)
        print(f"{failed} failed, {warned} warnings, {len(report.checks)} checks")
    return 0 if report.ok else 1


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``duet doctor``."""
    from pyengine.cli.args import add_natnet_client

    d = sub.add_parser(
        "doctor",
        help="check this machine for a show: install, network, NatNet, ports, display",
        description="Check what a show on this machine depends on, as duet run would use it, "
        "and say how to fix what is wrong: one line each, OK, WARN or FAIL. Exit code 1 when "
        "a check fails.",
    )
    d.add_argument("--natnet", metavar="HOST", help="Motive's address: check NatNet from it")
    add_natnet_client(d, defaults=False)
    d.add_argument("--config", type=Path, help="the show's setup file, checked as duet run would")
    d.add_argument("--publish", help="where the show will publish (default: as duet run)")
    d.add_argument("--keys", type=Path, help="the show's keys folder, when beyond loopback")
    d.add_argument("--clock", help="the beat clock the show will use (live, link: checked)")
    d.add_argument(
        "--seconds", type=float, default=2.0, help="how long to listen to NatNet and Link (2)"
    )
    d.add_argument("--json", action="store_true", help="print the checks as one JSON record")
    d.set_defaults(func=_cmd_doctor, parser=d)
