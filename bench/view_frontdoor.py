"""What the view's front door (capsule_view/subprotocol.py) costs: the same stream served to one
client connected straight to the SDK's server and to one connected through the front door,
alternated in one run; CPU of the serving process and messages received, and their ratios.

    .venv/bin/python bench/view_frontdoor.py [--rate 2000] [--size 1000] [--seconds 5] [--repeat 3]

The stream is one channel of `--size`-byte messages at `--rate` per second (the view's own
traffic is about 60 scenes of ~3 KB and 500 plot rows of ~0.4 KB per second: ~0.4 MB/s); the
client is a separate process (websockets) that subscribes and counts, so its CPU is not the
server's.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import threading
import time


async def _client(url: str, subprotocol: str, seconds: float) -> int:
    import websockets
    n = 0
    async with websockets.connect(url, subprotocols=[subprotocol], max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                m = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise":
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i + 1, "channelId": c["id"]} for i, c in enumerate(d["channels"])]}))
            elif m[0] == 1:
                n += 1
    return n


def client_main(url: str, subprotocol: str, seconds: float) -> None:
    print(asyncio.run(_client(url, subprotocol, seconds)), flush=True)


def one_run(ch, port: int, rate: float, size: int, seconds: float, subprotocol: str) -> tuple[float, int, int]:
    """(server CPU seconds, messages logged, messages received) for one client on `port`."""
    import foxglove
    chan = foxglove.Channel("/bench", message_encoding="raw", schema=foxglove.Schema(name="bench", encoding="", data=b""),
                            context=ch.ctx)
    payload = b"x" * size
    client = subprocess.Popen([sys.executable, __file__, "--client", f"ws://127.0.0.1:{port}", subprotocol,
                               str(seconds + 2.0)], stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)               # the client connected and subscribed (bench only: no assertion)
    stop = threading.Event()
    logged = [0]

    def produce() -> None:
        period, t_next = 1.0 / rate, time.monotonic()
        while not stop.is_set():
            chan.log(payload)
            logged[0] += 1
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    cpu0 = time.process_time()
    th = threading.Thread(target=produce, daemon=True)
    th.start()
    time.sleep(seconds)
    stop.set()
    th.join()
    cpu = time.process_time() - cpu0
    out, _ = client.communicate(timeout=30)
    chan.close()
    return cpu, logged[0], int(out.strip() or 0)


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--client":
        client_main(sys.argv[2], sys.argv[3], float(sys.argv[4]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=2000.0)
    ap.add_argument("--size", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    from capsule_view.server import Channels
    ch = Channels(0)
    rows = {"direct": [], "front door": []}
    try:
        for _ in range(a.repeat):
            for label, port, proto in (("direct", ch.server.port, "foxglove.sdk.v1"),
                                       ("front door", ch.port, "foxglove.websocket.v1")):
                rows[label].append(one_run(ch, port, a.rate, a.size, a.seconds, proto))
    finally:
        ch.stop()
    print(f"{a.rate:g} msg/s x {a.size} B for {a.seconds:g} s, {a.repeat} runs each, alternated "
          f"(load average {os.getloadavg()[0]:.1f})")
    med = {}
    for label, rs in rows.items():
        cpus = sorted(r[0] / a.seconds for r in rs)
        got = [r[2] / max(1, r[1]) for r in rs]
        med[label] = cpus[len(cpus) // 2]
        print(f"  {label:10s}: server CPU {', '.join(f'{c * 100:.1f}' for c in cpus)} % of a core "
              f"(median {med[label] * 100:.1f} %); received {', '.join(f'{g * 100:.1f}' for g in got)} % of logged")
    print(f"  ratio front door / direct (median CPU): {med['front door'] / max(med['direct'], 1e-9):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
