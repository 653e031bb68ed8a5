"""End to end from Python: start `vfd run` from the test, drive the whole path in
teleoperation with a `vfixtures.Client`, check the lease (a second client is refused
with LeaseHeld naming the holder), stop the daemon (the client then raises
DaemonNotRunning), and read the run's recording with `vfixtures.Recording` against
`vfd export --csv` (the daemon's own CSV writer) and the daemon's summary.

The daemon binary: `VFD_BIN`, else `<repo>/target/release/vfd`; without one the tests
are skipped. Every wait is bounded by one deadline for the module.
"""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

vfixtures = pytest.importorskip(
    "vfixtures", reason="the vfixtures wheel is not installed (scripts/check.sh builds it)")

ROOT = Path(__file__).resolve().parents[2]
BUDGET_S = 150.0
DEFLECTION = 0.8
PROGRESS_DONE = 0.995


def vfd_binary() -> Path:
    env = os.environ.get("VFD_BIN")
    return Path(env) if env else ROOT / "target" / "release" / "vfd"


def rotate_into_tool(q_xyzw, v_robot):
    """`R^T v` for the tool orientation `R` given as a unit quaternion (x, y, z, w)."""
    x, y, z, w = q_xyzw
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return r.T @ np.asarray(v_robot)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    binary = vfd_binary()
    if not binary.is_file():
        pytest.skip(f"no daemon binary at {binary} (cargo build --release -p vf-daemon "
                    f"--bin vfd, or set VFD_BIN)")
    tmp = tmp_path_factory.mktemp("vfd-py")
    rec = tmp / "run.mcap"
    log = tmp / "vfd.out"
    prefix = f"vf/pytest-py-{os.getpid()}/"
    logf = open(log, "wb")
    proc = subprocess.Popen(
        [str(binary), "run", "--mode", "teleop", "--prefix", prefix, "--record", str(rec),
         "--duration", str(3 * BUDGET_S)],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT)
    info = {"proc": proc, "prefix": prefix, "rec": rec, "log": log, "tmp": tmp,
            "deadline": time.monotonic() + BUDGET_S}
    try:
        yield info
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        logf.close()


def output(run) -> str:
    return run["log"].read_text(encoding="utf-8", errors="replace")


def test_drive_the_whole_path_from_python(run):
    prefix = run["prefix"]
    client = vfixtures.Client(prefix, attach_timeout=60.0)
    assert vfixtures.daemon_status(prefix) == "running"
    assert client.is_connected and client.client_id != 0
    first = client.wait_state(timeout=5.0)
    assert first.mode == "teleop" and first.dof == 7
    assert first.q_measured.shape == (7,)
    ping = client.ping()
    assert ping["lease_holder"] == 0

    resp = client.enable()
    assert resp["lease_holder"] == client.client_id
    # A second client is refused: the lease is held, and the error names the holder.
    with vfixtures.Client(prefix) as other:
        with pytest.raises(vfixtures.LeaseHeld, match="holds the command lease") as e:
            other.enable()
        assert e.value.holder == client.client_id
        assert isinstance(e.value, vfixtures.DaemonError)

    states = 0
    enabled_seen = set()
    state = first
    t0 = time.monotonic()
    while True:
        assert time.monotonic() < run["deadline"], (
            f"the tip did not reach the end of the path in time: progress {state.progress:.4f}\n"
            f"{output(run)[-2000:]}")
        state = client.wait_state(timeout=1.0)
        states += 1
        if state.commands_accepted > 0:
            enabled_seen.add((state.operating_state, state.safety, state.hold))
            assert state.lease_holder == client.client_id
        if state.at_end or (state.progress == state.progress and state.progress >= PROGRESS_DONE):
            break
        t = state.path_tangent
        d = rotate_into_tool(state.tip_orientation_xyzw, DEFLECTION * t) if np.all(np.isfinite(t)) else [0.0, 0.0, 0.0]
        client.servo_cv(d)
    drive_s = time.monotonic() - t0
    print(f"drove {drive_s:.1f} s over {states} states; states seen {enabled_seen}")
    assert state.progress >= PROGRESS_DONE or state.at_end
    assert state.tip_error_m < 5e-4, state
    # Driving: enabled, no daemon hold, no controller hold except the first cycles'
    # waiting for a command.
    assert {s for s in enabled_seen if s[0] != "ENABLED"} == set(), enabled_seen
    assert state.commands_rejected == 0
    assert client.operating_state == "ENABLED"
    stats = client.stats
    assert stats["commands_sent"] >= states - 1 and stats["states_received"] >= states

    client.disable()
    for _ in range(200):
        s = client.wait_state(timeout=1.0)
        if s.lease_holder == 0 and s.operating_state == "DISABLED":
            break
    assert (s.lease_holder, s.operating_state) == (0, "DISABLED")

    # Stop the daemon with Ctrl-C: it prints its summary, closes the recording, exits 0.
    proc = run["proc"]
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=max(1.0, run["deadline"] - time.monotonic()))
    out = output(run)
    assert rc == 0, out
    m = re.search(r"simulator \(ground truth\): (\d+) contacts", out)
    assert m and int(m.group(1)) == 0, out
    # The client notices the daemon is gone (after the states still queued for it).
    with pytest.raises(vfixtures.DaemonNotRunning):
        give_up = time.monotonic() + 10.0
        while time.monotonic() < give_up:
            client.wait_state(timeout=3.0)
    assert not client.is_connected
    assert vfixtures.daemon_status(prefix) == "not_running"


def test_recording_reads_as_vfd_exports_it(run):
    if run["proc"].poll() is None:
        pytest.skip("the drive test did not finish the run")
    rec = vfixtures.Recording(run["rec"])
    assert rec.complete
    assert rec.run_metadata["mode"] == "teleop"
    assert len(rec) > 1000 and rec.dof == 7
    out = run["tmp"] / "csv"
    subprocess.run([str(vfd_binary()), "export", str(run["rec"]), "--csv", str(out)],
                   check=True, cwd=ROOT, stdout=subprocess.DEVNULL, timeout=300)
    cycles = pd.read_csv(out / "cycles.csv", keep_default_na=False, na_values=["NaN"])
    assert len(cycles) == len(rec)
    for col in cycles.columns:
        a, b = rec.cycles[col], cycles[col]
        if b.dtype.kind == "f":
            assert np.array_equal(a.to_numpy(dtype=float), b.to_numpy(), equal_nan=True), col
        else:
            assert a.astype(str).tolist() == b.astype(str).tolist(), col
    cons = pd.read_csv(out / "constraints.csv", keep_default_na=False, na_values=["NaN"])
    assert len(cons) == len(rec.constraints) > 0
    for col in cons.columns:
        a, b = rec.constraints[col], cons[col]
        if a.dtype == bool:  # the CSV writes 0 / 1
            a = a.astype(np.int64)
        if b.dtype.kind == "f":
            assert np.array_equal(a.to_numpy(dtype=float), b.to_numpy(), equal_nan=True), col
        else:
            assert a.astype(str).tolist() == b.astype(str).tolist(), col
    events = pd.read_csv(out / "events.csv", keep_default_na=False)
    assert rec.events["what"].tolist() == events["what"].tolist()
    assert rec.events["value"].astype(str).tolist() == events["value"].astype(str).tolist()
    # The arrays are the columns.
    assert np.array_equal(rec.arrays["q_measured"][:, 3], rec.cycles["q3"].to_numpy())
    assert rec.time_s[0] == 0.0 and np.all(np.diff(rec.time_s) > 0)
    # The daemon's summary counted the same cycles.
    m = re.search(r"([\d,]+) cycles recorded", output(run))
    if m:
        assert int(m.group(1).replace(",", "")) == len(rec)
