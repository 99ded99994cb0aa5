"""Where a show publishes and listens: the endpoints both sides agree on."""

from __future__ import annotations

from pyengine.net import LOOPBACK

DEFAULT_PUBLISH = f"tcp://{LOOPBACK}:5570"
"""Snapshots are published here unless told otherwise; control is on the next port."""


def control_address(publish: str) -> str:
    """The control channel next to a publishing address: the port after it (any free port
    for a publishing address that asks for any, ``:0``)."""
    head, _, port = publish.rpartition(":")
    if not port.isdigit():
        raise ValueError(f"publishing address {publish!r} needs a port (tcp://HOST:PORT)")
    if int(port) == 0:
        return f"{head}:0"  # any free port for both: the show says which it bound
    return f"{head}:{int(port) + 1}"


def tcp_address(text: str) -> str:
    """``HOST:PORT`` or a ZeroMQ address, as a ZeroMQ address."""
    return text if "://" in text else f"tcp://{text}"


DEFAULT_WEB_PORT = 8765
"""The tablet page's port unless told (``--web``, ``[web] address``)."""


def web_address(text: str | int) -> tuple[str, int]:
    """``[HOST:]PORT`` (IPv6 in brackets) as ``(host, port)``; the host is loopback unless
    given. ValueError says what is wrong."""
    raw = str(text).strip()
    host, sep, port = raw.rpartition(":")
    if not sep:
        host, port = LOOPBACK, raw
    host = host.strip("[]") or LOOPBACK
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"web address {raw!r}: expected [HOST:]PORT with a port 0 to 65535")
    return host, int(port)
