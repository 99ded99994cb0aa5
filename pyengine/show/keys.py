"""CURVE keys for a show reachable beyond loopback: ZeroMQ's CurveZMQ encrypts the snapshots and
the control channel, and the engine accepts only clients whose public key it was given.

``duet keys DIR`` writes, with pyzmq's certificate format:

- ``DIR/server.key_secret`` (the engine's key pair: stays on the stage machine),
- ``DIR/server.key`` (its public half: every frontend needs it),
- ``DIR/client.key_secret`` (a frontend's key pair: copy it with ``server.key`` to the machines
  that watch or steer the show),
- ``DIR/authorized/client.key`` (the public keys the engine lets in: add one per frontend).

The engine loads the first and the last (`load_server_keys`); a frontend the two in the middle
(`load_client_keys`). Secrets are written readable by their owner only.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import zmq
import zmq.auth

from pyengine.net import is_loopback_host

if TYPE_CHECKING:
    from zmq.auth.thread import ThreadAuthenticator

SERVER = "server"
CLIENT = "client"
AUTHORIZED = "authorized"


class KeysError(ValueError):
    """Keys that cannot be used: names the folder or file and what is missing."""


@dataclass(frozen=True)
class ServerKeys:
    public: bytes
    secret: bytes
    authorized: Path
    """The folder of client public keys the engine accepts."""


@dataclass(frozen=True)
class ClientKeys:
    public: bytes
    secret: bytes
    server: bytes
    """The engine's public key: a frontend talks only to the engine that holds its secret."""


def make_keys(folder: str | Path, clients: tuple[str, ...] = (CLIENT,)) -> list[Path]:
    """Write a server key pair (unless ``folder`` has one) and one key pair per client name
    into ``folder``, authorizing each client; refuses to overwrite existing keys and names
    that are not plain file names. Returns the files written."""
    d = Path(folder)
    for name in clients:
        # A name is a file name in the folder, never a path out of it.
        if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name):
            raise KeysError(f"client name {name[:80]!r}: use 1 to 64 letters, digits, '_' or '-'")
    if len(set(clients)) != len(clients) or SERVER in clients or not clients:
        raise KeysError(f"client names must be distinct and not {SERVER!r}: {clients}")
    # A folder that has the engine's keys already gets the new clients only.
    have_server = all((d / f"{SERVER}{x}").exists() for x in (".key", ".key_secret"))
    names = clients if have_server else (SERVER, *clients)
    for name in names:
        for suffix in (".key", ".key_secret"):
            if (d / f"{name}{suffix}").exists():
                raise KeysError(f"{d / (name + suffix)} exists: keys are never overwritten")
    (d / AUTHORIZED).mkdir(parents=True, exist_ok=True)
    written = []
    for name in names:
        public, secret = zmq.auth.create_certificates(d, name)
        Path(secret).chmod(0o600)
        written += [Path(public), Path(secret)]
        if name != SERVER:
            dest = d / AUTHORIZED / f"{name}.key"
            shutil.copyfile(public, dest)
            written.append(dest)
    return written


def _load(path: Path, secret: bool) -> tuple[bytes, bytes | None]:
    if not path.is_file():
        raise KeysError(f"{path} is missing (`duet keys DIR` makes it)")
    try:
        public, sec = zmq.auth.load_certificate(path)
    except (ValueError, OSError) as e:
        raise KeysError(f"{path}: not a CURVE certificate ({e})") from e
    if secret and sec is None:
        raise KeysError(f"{path} holds no secret key")
    return public, sec


def load_server_keys(folder: str | Path) -> ServerKeys:
    d = Path(folder)
    public, secret = _load(d / f"{SERVER}.key_secret", secret=True)
    assert secret is not None
    authorized = d / AUTHORIZED
    if not authorized.is_dir() or not any(authorized.glob("*.key")):
        raise KeysError(f"{authorized} holds no client public keys: no frontend could connect")
    return ServerKeys(public, secret, authorized)


def load_client_keys(folder: str | Path, name: str = CLIENT) -> ClientKeys:
    """A frontend's keys: ``folder/NAME.key_secret`` and ``folder/server.key``; ``folder`` may
    also be a ``NAME.key_secret`` file itself (the server's key lies beside it)."""
    d = Path(folder)
    if d.name.endswith(".key_secret"):
        d, name = d.parent, d.name.removesuffix(".key_secret")
    public, secret = _load(d / f"{name}.key_secret", secret=True)
    assert secret is not None
    server, _ = _load(d / f"{SERVER}.key", secret=False)
    return ClientKeys(public, secret, server)


def is_loopback(address: str) -> bool:
    """True for an endpoint only this machine can reach (loopback TCP, ipc, inproc)."""
    scheme, _, rest = address.partition("://")
    if scheme in ("ipc", "inproc"):
        return True
    return is_loopback_host(rest.rpartition(":")[0])


def secure_server(sock: zmq.Socket[bytes], keys: ServerKeys) -> None:
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.curve_server = True


def secure_client(sock: zmq.Socket[bytes], keys: ClientKeys) -> None:
    sock.curve_secretkey = keys.secret
    sock.curve_publickey = keys.public
    sock.curve_serverkey = keys.server


def authenticator(ctx: zmq.Context[zmq.Socket[bytes]], keys: ServerKeys) -> ThreadAuthenticator:
    """The ZAP handler that admits the authorized client keys only (stop it when done)."""
    from zmq.auth.thread import ThreadAuthenticator

    auth = ThreadAuthenticator(ctx)
    auth.start()
    auth.configure_curve(domain="*", location=str(keys.authorized))
    return auth
