"""Everything that differs by operating system, in one place: multicast sockets, where the
cache lives, the open-file limit, whether there is a display, the sleep granularity the
real-time pacing must live with, and the allocator tuning of build workers.

Each function takes the platform as an argument (`platform_kind` of ``sys.platform`` unless
given), so the Windows and macOS branches' logic is tested on any machine
(tests/test_system.py). The bottom of the package: it imports nothing of Duet's.

What differs, and why (checked against each platform's documentation):

- **Multicast receive.** Linux delivers a group's datagrams to a socket bound to the port on
  any address (binding the interface's own address receives nothing of the group); Windows
  refuses a bind to the group address and wants the interface address or INADDR_ANY; both
  join the group on the interface named (``IP_ADD_MEMBERSHIP`` with that interface, never
  the default route's card on a machine with a capture and an office network).
  ``SO_REUSEADDR`` goes before the bind everywhere (so Motive's own tools and Duet can share
  the port); ``SO_REUSEPORT`` exists only on Linux and macOS.
- **Multicast send.** ``IP_MULTICAST_IF`` names the card a group is sent from, everywhere.
- **Files.** Caches go where each platform keeps them: ``%LOCALAPPDATA%\\duet\\Cache`` on
  Windows, ``~/Library/Caches/duet`` on macOS, ``$XDG_CACHE_HOME/duet`` elsewhere.
- **Limits.** Only POSIX has an open-file soft limit to raise (Windows has none to set).
- **Time.** ``time.sleep`` is high-resolution on Windows 10 and later from Python 3.11; the
  pacing is written for the coarse 15.6 ms tick of older timers anyway (it sleeps towards an
  absolute deadline and never relies on a sleep being short).
- **Signals.** Ctrl-C reaches Python as ``KeyboardInterrupt`` on every platform; Duet never
  uses ``loop.add_signal_handler`` (absent on Windows), and long native calls check for it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import socket
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from collections.abc import Mapping

Platform = Literal["windows", "macos", "linux", "posix"]

COARSE_SLEEP = 1 / 64
"""Seconds: the granularity of a sleep on a coarse timer (Windows' default 15.625 ms tick),
which the real-time pacing is tested against."""


def platform_kind(name: str | None = None) -> Platform:
    """The kind of platform ``name`` (``sys.platform`` unless given) is."""
    name = sys.platform if name is None else name
    if name.startswith(("win", "cygwin", "msys")):
        return "windows"
    if name == "darwin":
        return "macos"
    if name.startswith("linux"):
        return "linux"
    return "posix"


def multicast_bind_address(interface: str, platform: Platform | None = None) -> str:
    """The address a multicast receiver binds its port on: any address on Linux and macOS
    (where the group's datagrams reach a socket bound so), the interface's own address (or
    INADDR_ANY for none) on Windows, which refuses the group address."""
    kind = platform or platform_kind()
    if kind == "windows":
        return interface if interface not in ("", "0.0.0.0") else "0.0.0.0"
    return ""


def multicast_receiver(
    group: str,
    port: int,
    interface: str,
    *,
    receive_buffer: int = 1 << 20,
    platform: Platform | None = None,
) -> socket.socket:
    """A non-blocking UDP socket that receives ``group:port`` on the card whose address is
    ``interface`` (``0.0.0.0``: the one the system picks). `OSError` names the group, port and
    interface when the system refuses (a wrong interface is the usual cause)."""
    kind = platform or platform_kind()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if kind != "windows" and hasattr(socket, "SO_REUSEPORT"):
            with contextlib.suppress(OSError):
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        s.bind((multicast_bind_address(interface, kind), port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership(group, interface))
        s.setblocking(False)
    except OSError as e:
        s.close()
        raise OSError(
            e.errno,
            f"cannot receive multicast group {group} port {port} on interface {interface}: "
            f"{e.strerror or e} (is {interface} an address of this machine, on the network "
            "the sender is on? name it with --interface)",
        ) from e
    return s


def membership(group: str, interface: str) -> bytes:
    """The ``IP_ADD_MEMBERSHIP`` request: join ``group`` on the card ``interface``."""
    return socket.inet_aton(group) + socket.inet_aton(interface or "0.0.0.0")


def send_multicast_from(sock: socket.socket, interface: str | None) -> None:
    """Send ``sock``'s multicast datagrams from the card ``interface`` (None or ``0.0.0.0``:
    the one the system routes by)."""
    if not interface or interface == "0.0.0.0":
        return
    try:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(interface))
    except OSError as e:
        raise OSError(
            e.errno,
            f"cannot send multicast from interface {interface}: {e.strerror or e} (is it an "
            "address of this machine? name the card with --interface)",
        ) from e


def cache_home(
    platform: Platform | None = None,
    environ: Mapping[str, str] | None = None,
    home: Path | None = None,
) -> Path:
    """The folder where this platform keeps an application's caches, for Duet."""
    kind = platform or platform_kind()
    env = os.environ if environ is None else environ
    home = Path.home() if home is None else home
    if kind == "windows":
        base = env.get("LOCALAPPDATA") or str(home / "AppData" / "Local")
        return Path(base) / "duet" / "Cache"
    if kind == "macos":
        return home / "Library" / "Caches" / "duet"
    return Path(env.get("XDG_CACHE_HOME") or home / ".cache") / "duet"


def raise_fd_limit(want: int) -> int:
    """Raise this process's soft limit on open files towards ``want`` (never above the hard
    limit, never lowering it); the limit in force, or -1 where the OS has none to set."""
    try:
        import resource
    except ImportError:  # Windows
        return -1
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = want if hard == resource.RLIM_INFINITY else min(want, hard)
    if soft != resource.RLIM_INFINITY and soft < target:
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
    return int(resource.getrlimit(resource.RLIMIT_NOFILE)[0])


def has_display(platform: Platform | None = None, environ: Mapping[str, str] | None = None) -> bool:
    """Whether a window can open: always on Windows and macOS (a desktop session); on other
    systems only with an X or Wayland display, or SDL told to draw offscreen."""
    kind = platform or platform_kind()
    env = os.environ if environ is None else environ
    if kind in ("windows", "macos"):
        return True
    return bool(
        env.get("DISPLAY") or env.get("WAYLAND_DISPLAY") or env.get("SDL_VIDEODRIVER") == "dummy"
    )


def keep_heap(platform: Platform | None = None) -> bool:
    """Let a build worker reuse freed memory (glibc only; see `pyengine.library.distributed`):
    raises glibc's mmap and trim thresholds. Whether it did."""
    if (platform or platform_kind()) != "linux":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameters
    libc.mallopt(m_mmap_threshold, 32 << 20)
    libc.mallopt(m_trim_threshold, 256 << 20)
    return True


__all__ = [
    "COARSE_SLEEP",
    "cache_home",
    "has_display",
    "keep_heap",
    "membership",
    "multicast_bind_address",
    "multicast_receiver",
    "platform_kind",
    "raise_fd_limit",
    "send_multicast_from",
]
