"""The Foxglove view of `vfd run`, read with independent tools.

* The recording (`--record F.mcap`) read with the official `mcap` package and
  `mcap-protobuf-support`: every channel decodes, with the Foxglove schema names; each
  anatomy mesh is the scene's mesh file (triangle count and vertices, read here from the
  STL with a reader of our own, in the CT frame, metres); the recorded transforms
  `robot -> ... -> tool` compose to the tip pose the raw `/vf/cycle` record holds at the
  same time stamp (decoded with docs/ipc.md's ctypes declarations); `robot -> ct` maps the
  scene file's CT fiducials onto its robot fiducials (a registration); the scalars' tip
  error is the raw state's.
* The live view (`--foxglove ADDR`) read with the `websockets` package and protobuf
  classes built from the schemas the server advertises: viewers offering only
  `foxglove.websocket.v1` or only `foxglove.sdk.v1` are served, one offering an unknown
  subprotocol is refused with HTTP 400; a viewer that connects late gets
  the static scene on subscribing, and the state channels stream; a second viewer that
  subscribes and never reads does not slow the control loop (no record lost between the
  control, IO and live threads, every cycle run).
"""

import asyncio
import base64
import json
import math
import os
import pathlib
import re
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import tomllib

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
VFD = os.environ.get("VFD_BIN", str(REPO / "target" / "release" / "vfd"))
SCENE = REPO / "assets" / "scenes" / "nasal_phantom.toml"

sys.path.insert(0, str(REPO / "tests" / "python_ipc"))
from _docblocks import block  # noqa: E402

DECL: dict = {}
exec(compile(block("vf_ipc ctypes declarations"), str(REPO / "docs" / "ipc.md"), "exec"), DECL)
FixtureState = DECL["FixtureState"]
CYCLE_INPUT_BYTES = 272  # vf_daemon::record::CycleInput, version 2


def need_vfd():
    if not os.path.exists(VFD):
        pytest.skip(f"vfd not built at {VFD} (set VFD_BIN)")


# ---------------------------------------------------------------- independent oracles

def scene_meshes():
    """Each anatomy entry of the bundled scene: name, critical, and its triangles in the
    CT frame (metres) read from its binary STL, degenerate ones left out."""
    scene = tomllib.loads(SCENE.read_text())
    unit = {"mm": 1e-3, "m": 1.0}[scene["unit"]]
    out = []
    for entry in scene["anatomy"]:
        assert "transform" not in entry, "the oracle reads meshes given in the CT frame"
        path = (SCENE.parent / entry["file"]).resolve()
        data = path.read_bytes()
        n, = struct.unpack_from("<I", data, 80)
        assert len(data) == 84 + 50 * n, "a binary STL"
        tris = np.frombuffer(data, dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                   ("a", "<u2")]), count=n, offset=84)
        v = tris["v"].astype(np.float64) * unit
        area = np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
        out.append((entry["name"], entry.get("critical", False), v[area > 0]))
    return out, scene


def quat_matrix(x, y, z, w):
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def transform_matrix(t):
    m = np.eye(4)
    m[:3, :3] = quat_matrix(t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return m


def compose_to(transforms, child, root="robot"):
    """The pose of `child` in `root`, walking up through the parents."""
    parent_of = {t.child_frame_id: t for t in transforms}
    assert len(parent_of) == len(transforms), "one parent per frame"
    m = np.eye(4)
    frame = child
    while frame != root:
        t = parent_of[frame]
        m = transform_matrix(t) @ m
        frame = t.parent_frame_id
    return m


def check_meshes(entities, meshes):
    """Every anatomy mesh is an entity of the scene's triangles (shared vertices)."""
    by_id = {e.id: e for e in entities}
    for name, critical, tris in meshes:
        e = by_id[f"anatomy/{name}"]
        assert e.frame_id == "ct"
        prim = e.triangles[0]
        assert len(prim.indices) == 3 * len(tris), name
        pts = np.array([[p.x, p.y, p.z] for p in prim.points])
        got = pts[np.array(prim.indices).reshape(-1, 3)]
        assert np.abs(got - tris).max() < 1e-9, "the mesh file's triangles, CT frame, m"
        colour = prim.color
        assert (colour.r > 0.8 and colour.g < 0.3) == critical, "critical ones red"
        assert 0 < colour.a < 1, "semi-transparent"
    assert "path" in by_id and len(by_id["path"].lines[0].points) > 10


# ---------------------------------------------------------------- the recording

@pytest.fixture(scope="module")
def recording():
    need_vfd()
    pytest.importorskip("mcap_protobuf.decoder")
    out = pathlib.Path(tempfile.mkdtemp()) / "fox.mcap"
    prefix = f"vf/pyfox-{os.getpid()}/"
    proc = subprocess.run(
        [VFD, "run", "--robot", "kinematic", "--no-realtime", "--duration", "2",
         "--prefix", prefix, "--record", str(out)],
        capture_output=True, text=True, timeout=180,
    )
    assert proc.returncode == 0, proc.stderr
    from mcap.decoder import DecoderFactory as BaseFactory
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    class OwnFactory(BaseFactory):
        """The raw cycle records as bytes (decoded below), the scalars as JSON."""

        def decoder_for(self, message_encoding, schema):
            if message_encoding == "vf-repr-c-le":
                return bytes
            if message_encoding == "json" and schema.encoding == "jsonschema":
                return lambda data: json.loads(data)
            return None
    messages = {}
    schemas = {}
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), OwnFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    yield schemas, messages
    out.unlink(missing_ok=True)


def test_every_channel_decodes_with_its_schema(recording):
    schemas, messages = recording
    assert schemas == {
        "/vf/cycle": ("vf.RecordedCycle.v1", "vf-repr-c-le", "vf-repr-c-le"),
        "/vf/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
        "/vf/fixture": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
        "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
        "/vf/scalars": ("vf.Scalars", "jsonschema", "json"),
    }
    cycles = len(messages["/vf/cycle"])
    assert cycles >= 1900
    assert len(messages["/vf/scene"]) == 1, "the static scene once"
    assert len(messages["/vf/scalars"]) == cycles, "scalars every cycle"
    # The 3-D channels every 20 ms of record time.
    span_s = (messages["/vf/cycle"][-1][0] - messages["/vf/cycle"][0][0]) * 1e-9
    for topic in ("/vf/fixture", "/tf"):
        n = len(messages[topic])
        assert abs(n - span_s / 0.02) <= 3, (topic, n, span_s)
    tool = messages["/vf/fixture"][0][1].entities[0]
    assert tool.id == "tool" and tool.frame_id == "tool" and len(tool.cylinders) == 2


def test_the_meshes_are_the_scenes_mesh_files(recording):
    _, messages = recording
    meshes, _ = scene_meshes()
    (_, scene), = messages["/vf/scene"]
    check_meshes(scene.entities, meshes)


def raw_states(messages):
    out = {}
    for t, data in messages["/vf/cycle"]:
        s = FixtureState.from_buffer_copy(bytes(data)[CYCLE_INPUT_BYTES:])
        out[t] = s
    return out


def test_the_transforms_compose_to_the_recorded_tip_pose(recording):
    _, messages = recording
    states = raw_states(messages)
    checked = 0
    for t, tf in messages["/tf"]:
        s = states[t]
        m = compose_to(tf.transforms, "tool")
        p = np.array(s.tip_position_robot_m[:])
        r = quat_matrix(*s.tip_orientation_robot_xyzw[:])
        assert np.abs(m[:3, 3] - p).max() < 1e-9
        assert np.abs(m[:3, :3] - r).max() < 1e-9
        stamp = tf.transforms[0].timestamp
        assert stamp.seconds * 10**9 + stamp.nanos == t
        checked += 1
    assert checked >= 90


def test_the_constraint_arrows_are_the_recorded_pairs(recording):
    _, messages = recording
    states = raw_states(messages)
    arrows_seen = 0
    for t, update in messages["/vf/fixture"]:
        s = states[t]
        constraints = next(e for e in update.entities if e.id == "constraints")
        assert constraints.frame_id == "robot"
        assert len(constraints.arrows) == s.pair_count
        for a, i in zip(constraints.arrows, range(s.pair_count)):
            c = s.contacts[i]
            o = a.pose.orientation
            direction = quat_matrix(o.x, o.y, o.z, o.w) @ [1.0, 0.0, 0.0]
            tail = np.array([a.pose.position.x, a.pose.position.y, a.pose.position.z])
            assert np.abs(tail - np.array(c.p_surface_robot_m[:])).max() < 1e-12
            assert np.abs(direction - np.array(c.normal_robot[:])).max() < 1e-9
            head = tail + direction * (a.shaft_length + a.head_length)
            assert np.abs(head - np.array(c.p_axis_robot_m[:])).max() < 1e-6
            arrows_seen += 1
    assert arrows_seen > 0, "the run has contact pairs to show"


def test_robot_to_ct_is_a_registration_of_the_scenes_fiducials(recording):
    _, messages = recording
    _, scene = scene_meshes()
    unit = {"mm": 1e-3, "m": 1.0}[scene["unit"]]
    fid = scene["registration"]["fiducials"]
    ct = np.array(fid["ct"]) * unit
    robot = np.array(fid["robot"]) * unit
    m = compose_to(messages["/tf"][0][1].transforms, "ct")
    mapped = ct @ m[:3, :3].T + m[:3, 3]
    rms = math.sqrt(((mapped - robot) ** 2).sum(axis=1).mean())
    assert rms < 1e-3, f"fiducials {rms * 1e3:.3f} mm RMS apart"


def test_the_scalars_are_the_raw_states(recording):
    _, messages = recording
    states = raw_states(messages)
    for t, row in messages["/vf/scalars"]:
        s = states[t]
        assert row["seq"] == s.seq
        if math.isnan(s.tip_error_m):
            assert row["tip_error_m"] is None
        else:
            assert row["tip_error_m"] == s.tip_error_m
        pairs = [s.contacts[i] for i in range(s.pair_count)]
        if pairs:
            assert row["clearance_m"] == min(c.clearance_m for c in pairs)
        else:
            assert row["clearance_m"] is None
        assert row["compute_us"] == pytest.approx(s.timing.compute_ns * 1e-3)


# ---------------------------------------------------------------- the live view

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def message_classes(channels):
    """Protobuf classes built from the advertised schemas (base64 FileDescriptorSets)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    classes = {}
    for ch in channels:
        if ch["encoding"] != "protobuf":
            continue
        fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
        pool = descriptor_pool.DescriptorPool()
        pending = list(fds.file)
        added = set()
        while pending:
            ready = [f for f in pending if all(d in added for d in f.dependency)]
            assert ready, "the descriptor set holds every dependency"
            for f in ready:
                pool.Add(f)
                added.add(f.name)
                pending.remove(f)
        classes[ch["id"]] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(ch["schemaName"]))
    return classes


async def refused(uri, protocols):
    """The HTTP status a client offering only `protocols` is refused with (None: accepted)."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus
    try:
        async with connect(uri, subprotocols=protocols) as ws:
            assert ws.subprotocol in protocols
            return None
    except InvalidStatus as e:
        return e.response.status_code, e.response.body.decode(errors="replace")


async def live_session(uri, seconds):
    from websockets.asyncio.client import connect
    # The protocol's name in its specification (what older Foxglove Studio versions
    # and Lichtblick offer) alone; a second viewer offers only the new name.
    protocols = ["foxglove.websocket.v1"]

    async def handshake(ws):
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo"
        channels = []
        while not {c["topic"] for c in channels} >= {"/vf/scene", "/vf/fixture", "/tf",
                                                    "/vf/scalars"}:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                channels += msg["channels"]
        sub = {"op": "subscribe",
               "subscriptions": [{"id": 100 + i, "channelId": c["id"]}
                                 for i, c in enumerate(channels)]}
        await ws.send(json.dumps(sub))
        return info, channels, {100 + i: c for i, c in enumerate(channels)}

    # A viewer that subscribes to everything and then never reads again: a socket
    # with a small receive buffer, and a client that stops reading after one frame.
    host, port = uri.removeprefix("ws://").rsplit(":", 1)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, int(port)))
    dead = await connect(uri, sock=sock, subprotocols=protocols, max_size=None, max_queue=1)
    await handshake(dead)
    assert dead.subprotocol == "foxglove.websocket.v1"
    # The new name alone works too, with the same messages.
    async with connect(uri, subprotocols=["foxglove.sdk.v1"], max_size=None) as sdk:
        assert sdk.subprotocol == "foxglove.sdk.v1"
        sdk_info, sdk_channels, _ = await handshake(sdk)
        assert sdk_info["name"] == "vfd"
        assert {c["topic"] for c in sdk_channels} >= {"/vf/scene", "/vf/scalars"}
    # A client offering only a subprotocol we do not serve is refused, and says why.
    status, body = await refused(uri, ["foxglove.websocket.v2"])
    assert status == 400 and "foxglove.websocket.v1" in body, (status, body)
    async with connect(uri, subprotocols=protocols, max_size=None) as ws:
        assert ws.subprotocol == "foxglove.websocket.v1"
        info, channels, by_sub = await handshake(ws)
        classes = message_classes(channels)
        got = {}
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, str):
                continue
            assert frame[0] == 1, "message data"
            sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
            ch = by_sub[sub_id]
            payload = frame[13:]
            if ch["encoding"] == "json":
                decoded = json.loads(payload)
            else:
                decoded = classes[ch["id"]].FromString(payload)
            got.setdefault(ch["topic"], []).append((stamp, decoded))
    # What the dead viewer gets when it reads again: its queue kept the newest
    # messages and dropped older ones (gaps in the cycle sequence).
    dead_seqs = []
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        try:
            frame = await asyncio.wait_for(dead.recv(), timeout=0.5)
        except (asyncio.TimeoutError, Exception):
            break
        if isinstance(frame, bytes) and frame[13:14] == b"{":
            dead_seqs.append(json.loads(frame[13:])["seq"])
    await dead.close()
    return info, channels, got, ws.subprotocol, dead_seqs


def test_live_view_streams_the_scene_and_the_state_and_a_dead_viewer_costs_nothing():
    need_vfd()
    pytest.importorskip("websockets")
    pytest.importorskip("google.protobuf")
    port = free_port()
    prefix = f"vf/pyfoxlive-{os.getpid()}/"
    proc = subprocess.Popen(
        [VFD, "run", "--no-record", "--robot", "kinematic", "--no-realtime", "--duration", "6",
         "--prefix", prefix, "--foxglove", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines = []
    ready = threading.Event()

    def read_stdout():
        for line in proc.stdout:
            lines.append(line)
            if "foxglove: live view on" in line:
                ready.set()

    reader = threading.Thread(target=read_stdout, daemon=True)
    reader.start()
    try:
        assert ready.wait(60), "".join(lines) + proc.stderr.read()
        addr = next(l for l in lines if "live view on" in l).split("ws://")[1].split()[0]
        assert addr == f"127.0.0.1:{port}"
        time.sleep(1.0)  # connect late: the scene must still come
        info, channels, got, subprotocol, dead_seqs = asyncio.run(live_session(f"ws://{addr}", 2.5))
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(timeout=5)
    out = "".join(lines)
    assert subprotocol == "foxglove.websocket.v1"
    assert info["name"] == "vfd" and info["capabilities"] == []
    assert info["metadata"]["version"] and info["sessionId"]
    print(f"dead viewer: {len(dead_seqs)} scalars after it read again, "
          f"{sum(1 for a, b in zip(dead_seqs, dead_seqs[1:]) if b != a + 1)} gaps; "
          f"live viewer: {len(got['/vf/scalars'])} scalars")
    schema_names = {c["topic"]: c["schemaName"] for c in channels}
    assert schema_names == {"/vf/scene": "foxglove.SceneUpdate",
                            "/vf/fixture": "foxglove.SceneUpdate",
                            "/tf": "foxglove.FrameTransforms",
                            "/vf/scalars": "vf.Scalars"}
    gaps = sum(1 for a, b in zip(dead_seqs, dead_seqs[1:]) if b != a + 1)
    assert gaps >= 1, "the stalled viewer's queue dropped its oldest messages"
    meshes, _ = scene_meshes()
    assert len(got["/vf/scene"]) == 1, "the static scene once, on subscribing"
    check_meshes(got["/vf/scene"][0][1].entities, meshes)
    scalars = got["/vf/scalars"]
    assert len(scalars) > 500, "state messages stream"
    seqs = [row["seq"] for _, row in scalars]
    assert seqs == sorted(seqs)
    assert all(row["seq"] for _, row in scalars)
    assert len(got["/tf"]) > 20 and len(got["/vf/fixture"]) > 20
    tf = got["/tf"][-1][1]
    assert {t.child_frame_id for t in tf.transforms} >= {"ct", "tool"}
    # The dead viewer did not slow the loop: every cycle of the 6 s ran, the control
    # thread's hand-off lost nothing, the IO thread published every record, and the
    # live thread was handed every one.
    cycles = int(out.split("IO: ")[1].split()[0])
    assert cycles == 6000, out
    assert "records lost 0" in out, out
    live = out.split("  foxglove: ")[1].split("\n")[0]
    records, clients = live.split("; ")
    assert records == "6000 records published, 0 dropped", out
    # The dead viewer, the foxglove.sdk.v1 viewer and the live one served; the
    # unknown subprotocol refused; the dead viewer's dropped messages counted.
    served, refused_n, dropped = (int(w) for w in
                                  re.match(r"(\d+) clients served, (\d+) refused, (\d+) messages "
                                           r"dropped for slow clients$", clients).groups())
    assert (served, refused_n) == (3, 1), out
    assert dropped > 0, out
