"""A long `duet run` under the stage's ordinary troubles, measured from outside.

The show follows a replayed performer (`duet natnet-serve`, a separate process) that is killed
and restarted halfway (another Motive restart), records the dancer to a disk that fills
partway (the run's file size is capped with RLIMIT_FSIZE), and dances a plugin mode that
misbehaves (late at random, one decision in three far over its budget). It plays a graph
file that is truncated in place a third of the way in, sends to 200 OSC outputs (the first
one is listened to), and is sent, every 10 s, a control request nested thousands deep and a
NaN target, each of which must be refused with a reply. A frontend-side `RemoteEngine`
samples the telemetry every second.

Reported: the tick rate per second (median and worst after the first seconds, against the
graph's rate), the performer frames lost or reordered after each restart and how long the
show waited for the restarted server, the hostile requests answered, the OSC datagrams the
outputs dropped and those the listener got against the ticks, the recorder's end, the run's
exit code, and whether the take on disk loads. Run by hand; ``--minutes 10`` is the issue's
soak.

    python benches/soak.py --minutes 10
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import msgpack
import zmq

import pyengine
from pyengine.show.addresses import control_address
from pyengine.show.remote import RemoteEngine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.ports import free_tcp_pair, free_udp_port  # noqa: E402

if TYPE_CHECKING:
    from pyengine.records import Telemetry

SHOW = """
import random, sys, time
from pyengine import register_mode
from pyengine.cli import main

@register_mode("flaky")
class Flaky:
    '''Late at random: a third of its decisions take 30 ms, over a 5 ms budget.'''

    def __init__(self):
        self.rng = random.Random(1)

    def choose(self, candidates, context):
        if self.rng.random() < 1 / 3:
            time.sleep(0.03)
        return self.rng.randrange(len(candidates))

sys.exit(main(sys.argv[1:]))
"""


def serve(take: Path, port: int) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            *(sys.executable, "-m", "pyengine", "natnet-serve", str(take), "--loop"),
            *("--unicast", "--command-port", str(port)),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--disk", type=int, default=8_000_000, help="bytes the recording may reach")
    args = ap.parse_args()
    seconds = args.minutes * 60
    take = pyengine.default_data_dir() / "wander.bvh"
    natnet, tcp = free_udp_port(), free_tcp_pair()
    work = Path(tempfile.mkdtemp())
    out = work / "dancer.bvh"
    graph = work / "soak.duetgraph"
    subprocess.run([sys.executable, "-m", "pyengine", "build", "-q", "-o", str(graph)], check=True)
    disk = args.disk
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(0.5)
    osc_ports = [listener.getsockname()[1], *(free_udp_port() for _ in range(199))]
    heard = [0]

    def listen() -> None:
        while True:
            try:
                listener.recv(65536)
                heard[0] += 1
            except TimeoutError:
                continue
            except OSError:
                return

    threading.Thread(target=listen, daemon=True).start()

    def full_disk() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (disk, disk))

    server = serve(take, natnet)
    time.sleep(1.0)
    show = subprocess.Popen(
        [
            *(sys.executable, "-c", SHOW, "run", str(graph), "--natnet", "127.0.0.1"),
            *(a for port in osc_ports for a in ("--osc", f"127.0.0.1:{port}")),
            *("--command-port", str(natnet), "--mode", "flaky", "--record", str(out)),
            *("--publish", f"tcp://127.0.0.1:{tcp}", "--seconds", str(seconds), "-q"),
        ],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=full_disk,
    )
    remote = RemoteEngine(f"127.0.0.1:{tcp}")
    samples: list[tuple[float, float, int, int, int, int]] = []

    def sample(tel: Telemetry) -> None:
        n = tel.natnet
        if n is not None:
            row = (time.monotonic() - t0, tel.actual_rate, n.frames, n.drops)
            samples.append((*row, n.out_of_order, n.restarts))

    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context()
    hostile = {"sent": 0, "refused": 0, "unanswered": 0}
    unanswered: list[str] = []

    def attack() -> None:
        """A request nested thousands deep on a raw socket, then a NaN target."""
        req = ctx.socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(control_address(f"tcp://127.0.0.1:{tcp}"))
        # Written by hand: msgpack itself refuses to pack past 511 levels.
        head = msgpack.packb({"cmd": "set_mode", "name": "avoid", "params": {"x": 0}})
        req.send(head[:-1] + b"\x91" * 5000 + b"\x00")  # [[[...[0]...]]] for the 0
        hostile["sent"] += 1
        if req.poll(5000):
            reply = msgpack.unpackb(req.recv())
            hostile["refused"] += not reply.get("ok", True)
        else:
            hostile["unanswered"] += 1
            unanswered.append(f"nested at {time.monotonic() - t0:.0f} s")
        req.close(0)
        hostile["sent"] += 1
        try:
            remote.set_target((float("nan"), 0.0))
        except ValueError:
            hostile["refused"] += 1
        except OSError as e:
            hostile["unanswered"] += 1
            unanswered.append(f"NaN target at {time.monotonic() - t0:.0f} s: {e}")

    t0 = time.monotonic()
    restart_at = t0 + seconds / 2
    cut_at, cut = t0 + seconds / 3, False
    attack_at = t0 + 10.0
    restarted = None
    last_tel: Telemetry | None = None
    try:
        while show.poll() is None:
            got = remote.latest(wait=1.0)
            now = time.monotonic()
            if got is not None:
                sample(got[1])
                last_tel = got[1]
            time.sleep(0.25)
            if not cut and now >= cut_at:
                os.truncate(graph, graph.stat().st_size // 2)  # in place, under the show
                cut = True
            if now >= attack_at:
                attack()
                attack_at = now + 10.0
            if restarted is None and now >= restart_at:
                server.kill()  # Motive goes down...
                server.wait()
                time.sleep(2.0)
                down = remote.latest(wait=0.5)
                if down is not None:
                    sample(down[1])  # the count while the server is away
                server = serve(take, natnet)  # ...and comes back on the same ports
                restarted = time.monotonic() - t0
    finally:
        remote.close()
        ctx.destroy(linger=0)
        server.kill()
        err = show.communicate(timeout=30)[1]
        listener.close()
    target = 1.0 / pyengine.load_bvh(take).frame_time
    rates = [r for t, r, *_ in samples if t > 3.0]
    print(f"soak of {seconds:.0f} s: {len(samples)} telemetry samples")
    if rates:
        print(
            f"tick rate: median {statistics.median(rates):.1f}, worst {min(rates):.1f} "
            f"ticks/s of {target:.0f} ({min(rates) / target:.0%} at worst)"
        )
    if restarted is not None:
        before = [s for s in samples if s[0] <= restarted]  # the last: the count at the kill
        after = [s for s in samples if s[0] > restarted]
        if before and after:
            b, a = before[-1], after[-1]
            back = next((s[0] for s in after if s[2] > b[2]), None)
            wait = "never" if back is None else f"{back - restarted:.2f} s"
            print(
                f"server restarted at {restarted:.0f} s: frames again after {wait}; after it "
                f"{a[3] - b[3]} lost, {a[4] - b[4]} out of order, {a[5] - b[5]} restarts seen"
            )
    print(
        f"hostile requests: {hostile['sent']} sent, {hostile['refused']} refused with a "
        f"reply, {hostile['unanswered']} unanswered {unanswered or ''}"
    )
    if last_tel is not None:
        osc = [o for o in last_tel.outputs if o.kind.startswith("osc")]
        ticks = max((o.bundles for o in osc), default=0)
        print(
            f"OSC: {len(osc)} outputs, {sum(o.dropped for o in osc)} datagrams dropped, "
            f"{sum(o.failures for o in osc)} failures; the listener got {heard[0]} datagrams "
            f"for {ticks} ticks sent"
        )
    lines = [x for x in err.splitlines() if x.startswith("duet:")]
    print(f"duet run exit code {show.returncode}; its errors: {lines or 'none'}")
    try:
        m = pyengine.load_bvh(out)
        print(f"the take on disk loads: {m.num_frames} frames, {out.stat().st_size} bytes")
    except (OSError, ValueError) as e:
        print(f"the take on disk does not load: {e}")


if __name__ == "__main__":
    main()
