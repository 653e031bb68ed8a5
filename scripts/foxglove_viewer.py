#!/usr/bin/env python3
"""A headless Foxglove viewer for the benchmarks: connects to a `vfd --foxglove` server
(retrying until it is up), subscribes to every channel, reads every message until the
server closes or the time limit passes, and prints what it got per topic.

Usage: scripts/foxglove_viewer.py ws://127.0.0.1:8765 [SECONDS]
Needs the `websockets` package (in the project's .venv)."""

import asyncio
import json
import struct
import sys
import time


async def main(uri, seconds):
    from websockets.asyncio.client import connect

    deadline = time.monotonic() + 60
    while True:
        try:
            ws = await connect(uri, subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                               max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)
    counts, sizes, topics = {}, {}, {}
    end = time.monotonic() + seconds
    async with ws:
        subscribed = False
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            except Exception:
                break  # the server closed
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for c in msg["channels"]:
                        topics[c["id"]] = c["topic"]
                    subs = [{"id": cid, "channelId": cid} for cid in topics]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    subscribed = True
                continue
            sub, _ = struct.unpack_from("<IQ", frame, 1)
            topic = topics.get(sub, str(sub))
            counts[topic] = counts.get(topic, 0) + 1
            sizes[topic] = sizes.get(topic, 0) + len(frame)
    print("viewer:", "subscribed" if subscribed else "never subscribed",
          ", ".join(f"{t} {counts[t]} msgs {sizes[t] / 1e6:.1f} MB" for t in sorted(counts)))


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 600))
