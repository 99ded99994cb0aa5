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
