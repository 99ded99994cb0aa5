"""Benchmark: the OSC stage output at the engine's rate (issue 16).

Run by hand (not a test): ``python benches/outputs.py [--seconds 60]``. The engine runs in
real time on the embedded graph (100 Hz) with an OSC output (the ``/duet`` scheme) to a
python-osc receiver in another process on loopback, for the issue's 60 s. Prints, with the
targets: ticks sent and received (no bundle lost), the largest datagram (under 9,216 bytes),
and the send cost per tick (under 0.3 ms for one dancer), against python-osc's own
`SimpleUDPClient` sending the same messages one datagram each, in the same run; then 100
outputs, sharing one encoding against each encoding its own.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from typing import Any

import pyengine
import pyengine.library.data
from pyengine.show.outputs import OscOutput


def receive(port: Any, counts: Any, stop: Any) -> None:
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import BlockingOSCUDPServer

    d = Dispatcher()
    seen = {"ticks": 0, "largest": 0}

    def on_tick(_: str, *args: object) -> None:
        seen["ticks"] += 1

    d.map("/duet/dancer/tick", on_tick)
    server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
    server.timeout = 0.1
    port.value = server.server_address[1]
    # The datagram sizes, read as the server reads them.
    handle = server.RequestHandlerClass

    class Sized(handle):  # type: ignore[misc, valid-type]
        def handle(self) -> None:
            seen["largest"] = max(seen["largest"], len(self.request[0]))
            super().handle()

    server.RequestHandlerClass = Sized
    while not stop.is_set():
        server.handle_request()
    counts[0], counts[1] = seen["ticks"], seen["largest"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    graph = pyengine.library.data.default_graph()
    port, counts, stop = mp.Value("i", 0), mp.Array("i", 2), mp.Event()
    child = mp.Process(target=receive, args=(port, counts, stop), daemon=True)
    child.start()
    while port.value == 0:
        time.sleep(0.01)
    eng = pyengine.Engine(graph, seed=0)
    eng.set_mode("avoid")
    eng.set_performer((-2.0, -1.0))
    with OscOutput("127.0.0.1", port.value, graph.joint_names) as out, eng.subscribe(out.send):
        eng.run(seconds=args.seconds, realtime=True)
        time.sleep(0.5)
        stop.set()
        child.join(5.0)
        sent, cost = out.bundles, out.send_seconds / max(out.bundles, 1)
        dropped = out.dropped
    received, largest = counts[0], counts[1]
    rate = 1 / graph.frame_time
    print(f"{args.seconds:g} s at {rate:g} Hz, {len(graph.joint_names)} joints, one dancer")
    print(
        f"  ticks sent {sent}, received {received}, lost {sent - received} (target 0); "
        f"{dropped} datagrams dropped by the sender"
    )
    print(f"  largest datagram {largest} bytes (target under 9216)")
    # The peer: python-osc's client sending each message of a tick on its own.
    from pythonosc.udp_client import SimpleUDPClient

    client = SimpleUDPClient("127.0.0.1", 9)
    snap = eng.snapshot
    names = graph.joint_names
    reps = 200
    t = time.perf_counter()
    for _ in range(reps):
        client.send_message("/duet/dancer/tick", [snap.tick, snap.time])
        client.send_message("/duet/dancer/root", [*snap.root, snap.heading])
        for n, p, q in zip(names, snap.positions.tolist(), snap.rotations.tolist(), strict=True):
            client.send_message(f"/duet/dancer/{n}", [*p, *q])
    peer = (time.perf_counter() - t) / reps
    print(
        f"  send cost {cost * 1e3:.3f} ms a tick (target under 0.3); python-osc's client, one "
        f"datagram a message: {peer * 1e3:.3f} ms ({peer / cost:.1f}x)"
    )
    fan_out(eng)


def fan_out(eng: pyengine.Engine, outputs: int = 100, ticks: int = 300) -> None:
    """``outputs`` OSC outputs sending every tick: each encoding its own, against sharing one
    encoding (as ``duet run`` makes them), in the same run."""
    snaps = [eng.step(1) for _ in range(ticks)]
    names = eng.graph.joint_names
    costs = {}
    for shared in (False, True):
        outs: list[OscOutput] = []
        for i in range(outputs):
            first = outs[0] if shared and outs else None
            outs.append(OscOutput("127.0.0.1", 40000 + i, names, share=first))
        t = time.perf_counter()
        for snap in snaps:
            for o in outs:
                o.send(snap)
        costs[shared] = (time.perf_counter() - t) / ticks
        for o in outs:
            o.close()
    print(
        f"{outputs} OSC outputs: {costs[True] * 1e3:.2f} ms a tick sharing one encoding, "
        f"{costs[False] * 1e3:.2f} ms each encoding its own ({costs[False] / costs[True]:.1f}x)"
    )


if __name__ == "__main__":
    main()
