"""The network facts every room shares: the loopback address the defaults use, and the one
rule for whether an address only this machine can reach."""

from __future__ import annotations

import ipaddress

LOOPBACK = "127.0.0.1"
"""Where servers listen and clients look unless told: this machine only."""


def is_loopback_host(host: str) -> bool:
    """True for a host only this machine reaches: ``localhost``, ``127.x.y.z``, ``::1``
    (brackets allowed). A name or an interface (``eth0``, ``*``) is taken as reachable."""
    h = host.strip().strip("[]")
    if h.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def local_addresses() -> list[str]:
    """This machine's IPv4 addresses, loopback first."""
    import ifaddr

    out = []
    for adapter in ifaddr.get_adapters():
        for ip in adapter.ips:
            if isinstance(ip.ip, str):
                out.append(ip.ip)
    return sorted(set(out), key=lambda a: (not a.startswith("127."), a))
