"""A scripted NatNet server for tests: answers the handshake like Motive, then sends whatever
the test hands it (good frames, garbage, frames out of order) to the connected client."""

from __future__ import annotations

import select
import socket
import threading

from pyengine.natnet.protocol import (
    Message,
    ModelDefinitions,
    ServerInfo,
    Version,
    encode_model_definitions,
    encode_response,
    encode_server_info,
    packet,
    split_header,
)


class FakeServer:
    def __init__(self, models: ModelDefinitions, version: Version) -> None:
        self.models, self.version = models, version
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.client: tuple[str, int] | None = None
        self.connected = threading.Event()
        self.model_requests = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def info(self) -> ServerInfo:
        return ServerInfo("Fake", Version(3, 1), self.version, 10**9, 1511, False, "239.255.42.99")

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.02)
            if not ready:
                continue
            try:
                data, addr = self.sock.recvfrom(1 << 16)
            except OSError:
                return
            msg, payload = split_header(data)
            if msg == Message.CONNECT:
                self.client = addr
                self.sock.sendto(encode_server_info(self.info()), addr)
                self.connected.set()
            elif msg == Message.REQUEST_MODELDEF:
                self.model_requests += 1
                self.sock.sendto(encode_model_definitions(self.models, self.version), addr)
            elif msg == Message.REQUEST:
                text = bytes(payload).split(b"\0")[0].decode()
                reply = encode_response(120.0) if text == "FrameRate" else packet(100)
                self.sock.sendto(reply, addr)

    def send(self, data: bytes) -> None:
        assert self.client is not None
        self.sock.sendto(data, self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()
