"""What differs by operating system (`pyengine.system`): each branch's logic run here, the
Linux one end to end on loopback, and the real-time pacing on a coarse (Windows) timer."""

from __future__ import annotations

import math
import socket
from pathlib import Path

import pytest

import pyengine
from pyengine import system
from pyengine.engine.engine import Engine


def test_multicast_binds_as_each_platform_needs() -> None:
    # Windows refuses the group address and wants the card's own (or INADDR_ANY); Linux and
    # macOS hear the group only on a socket bound to any address.
    assert system.multicast_bind_address("192.168.0.20", "windows") == "192.168.0.20"
    assert system.multicast_bind_address("0.0.0.0", "windows") == "0.0.0.0"
    assert system.multicast_bind_address("", "windows") == "0.0.0.0"
    for kind in ("linux", "macos", "posix"):
        assert system.multicast_bind_address("192.168.0.20", kind) == ""
    # The join names the card, never the default route's.
    assert system.membership("239.255.42.99", "192.168.0.20") == bytes(
        [239, 255, 42, 99, 192, 168, 0, 20]
    )
    assert system.membership("239.255.42.99", "") == bytes([239, 255, 42, 99, 0, 0, 0, 0])


@pytest.mark.parametrize(
    ("name", "kind"),
    [("win32", "windows"), ("cygwin", "windows"), ("darwin", "macos"), ("linux", "linux")],
)
def test_platform_kinds(name: str, kind: str) -> None:
    assert system.platform_kind(name) == kind


def test_a_group_is_received_on_the_interface_named() -> None:
    group, port = "239.255.42.123", _free_udp_port()
    rx = system.multicast_receiver(group, port, "127.0.0.1")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        system.send_multicast_from(tx, "127.0.0.1")
        tx.sendto(b"frame", (group, port))
        rx.settimeout(5.0)
        data, _ = rx.recvfrom(64)
        assert data == b"frame"
    finally:
        rx.close()
        tx.close()


def test_a_wrong_interface_is_named_with_the_fix() -> None:
    # 198.51.100.77 (TEST-NET-2) is nobody's address here: the join is refused, and the error
    # says which interface and what to do.
    with pytest.raises(OSError, match=r"on interface 198\.51\.100\.77.*--interface"):
        system.multicast_receiver("239.255.42.99", _free_udp_port(), "198.51.100.77")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        with pytest.raises(OSError, match=r"from interface 198\.51\.100\.77.*--interface"):
            system.send_multicast_from(tx, "198.51.100.77")
        system.send_multicast_from(tx, None)  # the system's choice: nothing to set
        system.send_multicast_from(tx, "0.0.0.0")
    finally:
        tx.close()


def test_caches_go_where_each_platform_keeps_them(tmp_path: Path) -> None:
    home = tmp_path / "home"
    assert system.cache_home("windows", {"LOCALAPPDATA": r"C:\Users\ada\AppData\Local"}, home) == (
        Path(r"C:\Users\ada\AppData\Local") / "duet" / "Cache"
    )
    assert system.cache_home("windows", {}, home) == home / "AppData" / "Local" / "duet" / "Cache"
    assert system.cache_home("macos", {}, home) == home / "Library" / "Caches" / "duet"
    assert system.cache_home("linux", {}, home) == home / ".cache" / "duet"
    xdg = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert system.cache_home("linux", xdg, home) == tmp_path / "xdg" / "duet"


def test_a_display_is_known_per_platform() -> None:
    assert system.has_display("windows", {})
    assert system.has_display("macos", {})  # no DISPLAY there, and a desktop all the same
    assert not system.has_display("linux", {})
    assert system.has_display("linux", {"DISPLAY": ":0"})
    assert system.has_display("linux", {"WAYLAND_DISPLAY": "wayland-0"})
    assert system.has_display("linux", {"SDL_VIDEODRIVER": "dummy"})


def test_the_allocator_is_tuned_on_linux_only() -> None:
    assert not system.keep_heap("windows")
    assert not system.keep_heap("macos")


class CoarseClock:
    """A wall clock whose sleeps last at least what was asked, rounded up to a coarse timer's
    tick (Windows' default 15.625 ms), and whose reads cost a little time."""

    def __init__(self, granule: float) -> None:
        self.granule_ns = round(granule * 1e9)
        self.now = 0
        self.sleeps = 0

    def perf_counter_ns(self) -> int:
        self.now += 20_000  # 20 us a read: the loop's own work
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        want = max(0, round(seconds * 1e9))
        self.now += max(1, math.ceil(want / self.granule_ns)) * self.granule_ns


def test_pacing_keeps_real_time_on_a_coarse_timer(
    graph: pyengine.MotionGraph, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With every sleep lasting a whole 15.625 ms tick, the dancer still keeps the graph's
    rate: the ticks come one or two a wake-up, never behind their time by more than one timer
    tick and one frame, and no debt is dropped over 10 s."""
    from pyengine.engine import engine as engine_module

    clock = CoarseClock(system.COARSE_SLEEP)
    monkeypatch.setattr(engine_module.time, "perf_counter_ns", clock.perf_counter_ns)
    monkeypatch.setattr(engine_module.time, "sleep", clock.sleep)
    e = Engine(graph, seed=1)
    stamps: list[int] = []
    with e.subscribe(lambda s: stamps.append(clock.now)):
        s = e.run(seconds=10.0, realtime=True)
    dt = graph.frame_time
    n = round(10.0 / dt)
    assert s.tick == n == len(stamps)
    # Each tick i is due at (i + 1) * dt: never early, and late by at most a timer tick and
    # a frame (what a coarse timer costs), so the average rate is the graph's.
    lateness = [t / 1e9 - (i + 1) * dt for i, t in enumerate(stamps)]
    assert min(lateness) >= -1e-3
    assert max(lateness) <= system.COARSE_SLEEP + dt
    assert clock.now / 1e9 == pytest.approx(10.0, abs=system.COARSE_SLEEP + dt)
    bursts: dict[int, int] = {}
    for t in stamps:
        bursts[t] = bursts.get(t, 0) + 1
    assert max(bursts.values()) <= math.ceil(system.COARSE_SLEEP / dt) + 1
    assert clock.sleeps >= n / 3  # it waited on the timer, it did not spin


def test_ctrl_c_is_not_caught_by_a_signal_handler_of_an_event_loop() -> None:
    # Windows has no loop.add_signal_handler: nothing on the live path may rely on one.
    root = Path(pyengine.__file__).parent
    users = [
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if "add_signal_handler(" in p.read_text(encoding="utf-8")
        or '"ipc://' in p.read_text(encoding="utf-8")
    ]
    assert users == []


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
