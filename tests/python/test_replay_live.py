"""`vfd replay FILE --foxglove ADDR --speed X`: a recording replayed into the live
Foxglove view, read by an independent WebSocket client (the `websockets` package):
the replayed scalars arrive in cycle order, paced by the recorded clock, each stamped
with the recorded time of its cycle (read from the raw `/vf/cycle` records with the
`mcap` package), and the replay still reports every cycle bit-identical."""

import asyncio
import json
import os
import pathlib
import socket
import struct
import subprocess
import tempfile
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
VFD = os.environ.get("VFD_BIN", str(REPO / "target" / "release" / "vfd"))

CYCLE_INPUT_BYTES = 272  # vf_daemon::record::CycleInput, version 2
# FixtureState: seq at byte 8, time_ns at byte 16 (docs/ipc.md).


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def recording():
    if not os.path.exists(VFD):
        pytest.skip(f"vfd not built at {VFD} (set VFD_BIN)")
    pytest.importorskip("websockets")
    reader = pytest.importorskip("mcap.reader")
    out = pathlib.Path(tempfile.mkdtemp()) / "replay_live.mcap"
    prefix = f"vf/pyreplive-{os.getpid()}/"
    proc = subprocess.run(
        [VFD, "run", "--robot", "kinematic", "--no-realtime", "--duration", "3",
         "--with-operator", "--prefix", prefix, "--record", str(out)],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    raw = {}
    with open(out, "rb") as f:
        for _, channel, message in reader.make_reader(f).iter_messages():
            if channel.topic == "/vf/cycle":
                state = message.data[CYCLE_INPUT_BYTES:]
                seq, time_ns = struct.unpack_from("<QQ", state, 8)
                raw[seq] = time_ns
    yield out, raw
    out.unlink(missing_ok=True)


async def watch(uri, seconds):
    from websockets.asyncio.client import connect
    protocols = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
    deadline = time.monotonic() + 30
    while True:
        try:
            ws = await connect(uri, subprotocols=protocols, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    async with ws:
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo"
        channels = []
        while "/vf/scalars" not in {c["topic"] for c in channels}:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                channels += msg["channels"]
        scalars = next(c for c in channels if c["topic"] == "/vf/scalars")
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": 7, "channelId": scalars["id"]}]}))
        got = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == 1:
                sub, stamp = struct.unpack_from("<IQ", frame, 1)
                assert sub == 7
                got.append((time.monotonic(), stamp, json.loads(frame[13:])))
        return got


def test_a_replay_feeds_the_live_view_at_the_recorded_pace(recording):
    path, raw = recording
    port = free_port()
    proc = subprocess.Popen(
        [VFD, "replay", str(path), "--foxglove", f"127.0.0.1:{port}", "--speed", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        got = asyncio.run(watch(f"ws://127.0.0.1:{port}", 2.0))
    finally:
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, out + err
    assert "bit-identical" in out, out
    assert len(got) > 500, f"{len(got)} scalar messages in 2 s of a 1 kHz replay"
    for _, stamp, s in got:
        assert raw[s["seq"]] == stamp, "stamped with the recorded cycle's time"
    seqs = [s["seq"] for _, _, s in got]
    assert seqs == sorted(seqs)
    # Paced at the recorded clock: the recorded time spanned by what arrived is close
    # to the wall time it took to arrive (speed 1).
    wall = got[-1][0] - got[0][0]
    recorded = (got[-1][1] - got[0][1]) * 1e-9
    assert 0.7 * wall < recorded < 1.3 * wall + 0.1, (wall, recorded)
