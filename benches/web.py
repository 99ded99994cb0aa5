"""The tablet page's server under load: 4 pages at 60 Hz on loopback for 60 s.

Runs the demo's show (the embedded graph, a replayed performer, 100 ticks/s) first without the
page's server, then with it and 4 pages in another process (so their own work is not counted
as the server's), each page taking frames at 60 Hz and one sending a command twice a second.
Prints the frame interval (median, p95, max), the command round trip (median, p95), the
engine's tick rate with and without the pages, and the server's CPU per page (the show's
process's CPU with the pages, less without, over 4).

    python benches/web.py [--seconds 60] [--pages 4] [--rate 60]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


async def _page(url: str, seconds: float, commands: bool) -> dict[str, list[float]]:
    from websockets.asyncio.client import connect

    intervals: list[float] = []
    trips: list[float] = []
    async with connect(url) as ws:
        sent: dict[int, float] = {}
        last = None
        end = time.monotonic() + seconds
        next_command = time.monotonic() + 0.5
        n = 0
        while time.monotonic() < end:
            if commands and time.monotonic() >= next_command:
                n += 1
                sent[n] = time.perf_counter()
                await ws.send(json.dumps({"cmd": "status", "id": n}))
                next_command += 0.5
            try:
                raw = await asyncio.wait_for(ws.recv(), 0.1)
            except TimeoutError:
                continue
            msg = json.loads(raw)
            now = time.perf_counter()
            if msg["t"] == "frame":
                if last is not None:
                    intervals.append(now - last)
                last = now
            elif msg["t"] == "reply" and msg["id"] in sent:
                trips.append(now - sent.pop(msg["id"]))
    return {"intervals": intervals, "trips": trips}


async def _pages(url: str, seconds: float, pages: int) -> list[dict[str, list[float]]]:
    return list(await asyncio.gather(*(_page(url, seconds, i == 0) for i in range(pages))))


def _client_main(url: str, seconds: float, pages: int) -> None:
    print(json.dumps(asyncio.run(_pages(url, seconds, pages))))


def _measure(show: object, seconds: float) -> tuple[float, float]:
    """The engine's ticks a second and this process's CPU share over ``seconds``."""
    engine = show.engine  # type: ignore[attr-defined]
    t0, c0, k0 = time.monotonic(), time.process_time(), engine.tick
    time.sleep(seconds)
    t1, c1, k1 = time.monotonic(), time.process_time(), engine.tick
    return (k1 - k0) / (t1 - t0), (c1 - c0) / (t1 - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--pages", type=int, default=4)
    p.add_argument("--rate", type=int, default=60)
    p.add_argument("--client-of", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.client_of:
        _client_main(args.client_of, args.seconds, args.pages)
        return

    from frontends.web import ShowSource, WebServer
    from pyengine.show.config import Config
    from pyengine.show.settings import open_show, resolve

    show = open_show(resolve(Config(), {}, demo=True))
    runner = threading.Thread(target=show.run, daemon=True)
    runner.start()
    time.sleep(2.0)  # past the start
    alone_rate, alone_cpu = _measure(show, min(20.0, args.seconds))
    web = WebServer(ShowSource(show), 0).start()
    url = f"ws://127.0.0.1:{web.port}/ws?rate={args.rate}"
    pages = subprocess.Popen(
        [
            sys.executable,
            __file__,
            "--client-of",
            url,
            "--seconds",
            str(args.seconds),
            "--pages",
            str(args.pages),
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    time.sleep(1.0)  # the pages connected
    with_rate, with_cpu = _measure(show, args.seconds - 2.0)
    out, _ = pages.communicate(timeout=args.seconds + 60)
    web.stop()
    show.stop()
    runner.join(10)
    show.close()
    results = json.loads(out)
    ms = 1000.0
    print(f"{args.pages} pages at {args.rate} Hz for {args.seconds:g} s, loopback")
    for i, r in enumerate(results):
        iv = np.array(r["intervals"]) * ms
        print(
            f"  page {i + 1}: {len(iv) + 1} frames; interval median {np.median(iv):.1f} ms, "
            f"p95 {np.percentile(iv, 95):.1f} ms, max {iv.max():.1f} ms"
        )
    trips = np.array(results[0]["trips"]) * ms
    print(
        f"  command round trip ({len(trips)}): median {np.median(trips):.2f} ms, "
        f"p95 {np.percentile(trips, 95):.2f} ms, max {trips.max():.2f} ms"
    )
    print(f"  engine: {alone_rate:.1f} ticks/s without the pages, {with_rate:.1f} with them")
    per_page = (with_cpu - alone_cpu) / args.pages
    print(
        f"  the show's process: {alone_cpu * 100:.1f}% of a core without the pages, "
        f"{with_cpu * 100:.1f}% with them: {per_page * 100:.2f}% of a core per page"
    )


if __name__ == "__main__":
    main()
