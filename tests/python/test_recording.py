"""A `vfd run --record` file read with the official `mcap` Python package, complete
and cut by kill -9: the cycle channel and its schema, one message per cycle in order
with the documented sizes and versions, the scene and its files attached, the run's
metadata."""

import os
import pathlib
import struct
import subprocess
import tempfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
VFD = os.environ.get("VFD_BIN", str(REPO / "target" / "release" / "vfd"))

CYCLE_INPUT_BYTES = 272
FIXTURE_STATE_BYTES = 9152


@pytest.fixture(scope="module")
def recording():
    if not os.path.exists(VFD):
        pytest.skip(f"vfd not built at {VFD} (set VFD_BIN)")
    mcap_reader = pytest.importorskip("mcap.reader")
    out = pathlib.Path(tempfile.mkdtemp()) / "run.mcap"
    prefix = f"vf/pyrec-{os.getpid()}/"
    proc = subprocess.run(
        [VFD, "run", "--robot", "kinematic", "--no-realtime", "--duration", "1.5",
         "--prefix", prefix, "--record", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    line = next(l for l in proc.stdout.splitlines() if "recording:" in l)
    cycles = int(line.split("recording:")[1].split()[0])
    yield out, cycles, mcap_reader
    out.unlink(missing_ok=True)


def test_every_cycle_is_on_the_cycle_channel_in_order(recording):
    path, cycles, mcap_reader = recording
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        seqs = []
        # The Foxglove view's channels are checked in test_foxglove.py.
        for schema, channel, message in reader.iter_messages(topics=["/vf/cycle"]):
            assert channel.topic == "/vf/cycle"
            assert schema.name == "vf.RecordedCycle.v1"
            assert channel.message_encoding == "vf-repr-c-le"
            data = message.data
            assert len(data) == CYCLE_INPUT_BYTES + FIXTURE_STATE_BYTES
            version_in, = struct.unpack_from("<I", data, 0)
            seq_in, = struct.unpack_from("<Q", data, 8)
            version_state, = struct.unpack_from("<I", data, CYCLE_INPUT_BYTES)
            seq_state, = struct.unpack_from("<Q", data, CYCLE_INPUT_BYTES + 8)
            assert (version_in, version_state) == (2, 1)
            assert seq_in == seq_state
            cycle, = struct.unpack_from("<Q", data, 256)
            assert cycle == len(seqs), "the loop's own count, no record lost"
            seqs.append(seq_state)
    assert len(seqs) == cycles
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_the_scene_and_the_runs_settings_are_in_the_file(recording):
    path, _, mcap_reader = recording
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        scene = (REPO / "assets" / "scenes" / "nasal_phantom.toml").read_bytes()
        assert attachments["scene.toml"] == scene
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["vfd"]["rate_hz"] == "1000"
        assert metadata["vfd"]["robot"] == "kinematic"
        # Every file the scene references, byte for byte, for a replay without them.
        assets = REPO / "assets"
        for name, rel in [("scene/robot.urdf", "robots/steady_hand_rcm.urdf"),
                          ("scene/anatomy[0].file", "anatomy/nasal_phantom.stl"),
                          ("scene/path.file", "anatomy/nasal_phantom_path.csv")]:
            assert attachments[name] == (assets / rel).read_bytes(), name
        assert len(metadata["vfd.scene"]["t_robot_ct_bits"].split(",")) == 7


def test_a_run_killed_with_sigkill_reads_back_to_its_last_complete_chunk():
    """kill -9 mid-run: the file has no summary, but the official reader streams every
    record up to the cut, and the cycles are in order with none missing."""
    if not os.path.exists(VFD):
        pytest.skip(f"vfd not built at {VFD} (set VFD_BIN)")
    stream_reader = pytest.importorskip("mcap.stream_reader")
    records = pytest.importorskip("mcap.records")
    import signal
    import time
    out = pathlib.Path(tempfile.mkdtemp()) / "killed.mcap"
    prefix = f"vf/pykill-{os.getpid()}/"
    proc = subprocess.Popen(
        [VFD, "run", "--robot", "kinematic", "--no-realtime", "--duration", "120",
         "--prefix", prefix, "--record", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(5.0)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    cycles = []
    channels = {}
    reached_end = False
    try:
        for record in stream_reader.StreamReader(open(out, "rb")).records:
            if isinstance(record, records.Channel):
                channels[record.id] = record.topic
            elif isinstance(record, records.Message) and channels.get(record.channel_id) == "/vf/cycle":
                cycles.append(struct.unpack_from("<Q", record.data, 256)[0])
            elif isinstance(record, records.Footer):
                reached_end = True
    except Exception:
        pass  # the unfinished tail of the killed run
    assert not reached_end, "a killed run has no footer"
    # Cycles start about a second after launch; of the rest at most the last second
    # (one flush) is lost.
    assert len(cycles) >= 1500, f"only {len(cycles)} cycles read back"
    assert cycles == list(range(len(cycles))), "every cycle from the first, in order"
    out.unlink(missing_ok=True)
