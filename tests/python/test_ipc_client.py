"""An independent client of the daemon, written from docs/ipc.md alone.

Everything this test knows about the wire comes from the document: the ctypes
declarations are the document's own block, executed as it stands (so a declaration
that drifts from the daemon fails here), and the sizes, type names and codes are read
from its tables. It uses the official iceoryx2 Python package, not this project's code.

The test starts `vfd run --mode teleop` on a prefix of its own, attaches, checks every
payload's type details and the records' versions, takes the command lease, drives the
simulated robot along its path with joystick deflections (0.8 x the path tangent,
rotated from the robot frame into the tool frame), gives the lease back, stops the
daemon with SIGINT and reads the simulator's ground truth in its summary: no contact.

The daemon binary: `VFD_BIN`, else `<repo>/target/release/vfd`; without one the tests
are skipped. Every wait is bounded by one deadline for the whole module.
"""

import ctypes
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

iox2 = pytest.importorskip(
    "iceoryx2", reason="needs the iceoryx2 Python package (pip install iceoryx2==0.10.0)")
iox2.set_log_level(iox2.LogLevel.Error)  # not "no config file, using the defaults"

ROOT = Path(__file__).resolve().parents[2]
DOC_PATH = ROOT / "docs" / "ipc.md"
sys.path.insert(0, str(ROOT / "tests" / "python_ipc"))
from _docblocks import block  # noqa: E402

# The whole module (start, attach, drive, stop) finishes within this or fails.
MODULE_BUDGET_S = 120.0
# Deflection along the path, as a fraction of full deflection.
DEFLECTION = 0.8
# Driving ends here (or at the path's at-end flag).
PROGRESS_DONE = 0.995
# With no new state for this long the client sends its last deflection again (half the
# daemon's default command timeout, 0.1 s).
KEEP_ALIVE_S = 0.05

# --- what the document says ---------------------------------------------------------

DOC_TEXT = DOC_PATH.read_text(encoding="utf-8")
DECL: dict = {}
exec(compile(block("vf_ipc ctypes declarations"), str(DOC_PATH), "exec"), DECL)


def doc_code_table(enum: str) -> dict:
    """`{name: code}` of a code table of docs/ipc.md (the table under **`enum`**)."""
    m = re.search(r"\*\*`" + re.escape(enum) + r"`\*\*.*?\n\n((?:\|.*\n)+)", DOC_TEXT)
    assert m, f"docs/ipc.md has no code table {enum}"
    rows = {}
    for line in m.group(1).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0].isdigit():
            rows[cells[1].strip("`")] = int(cells[0])
    assert rows, f"code table {enum} is empty"
    return rows


def doc_payload_sizes() -> dict:
    """`{struct: (type name, size, alignment)}` from the layout sections' first line."""
    found = re.findall(
        r"### `(\w+)`\n\nType name `([\w:]+)`, (\d+) bytes, alignment (\d+)\.", DOC_TEXT)
    return {s: (t, int(n), int(a)) for s, t, n, a in found}


SIZES = doc_payload_sizes()
SAFETY = doc_code_table("SafetyCode")
HOLD = doc_code_table("HoldCode")
OPSTATE = doc_code_table("OperatingStateCode")
MODE = doc_code_table("ModeCode")
KIND = doc_code_table("RequestKind")
REJECT = doc_code_table("RejectReason")
CMD_REJECT = doc_code_table("CommandRejectCode")
LIMITER = doc_code_table("LimiterCode")


def name_of(table: dict, code: int) -> str:
    for k, v in table.items():
        if v == code:
            return k
    return f"?{code}"


def doc_services() -> dict:
    """`{suffix: (pattern, direction, payload struct)}` of the Services table."""
    rows = re.findall(r"^\| `<prefix>([\w/]+)` \| ([\w-]+) \| ([^|]+) \| [^|]+ \| ([^|]+) \|",
                      DOC_TEXT, re.M)
    services = {}
    for suffix, pattern, direction, payload in rows:
        struct = re.match(r"`(\w+)`", payload.strip())
        services[suffix] = (pattern, direction.strip(), struct.group(1) if struct else None)
    return services


SERVICES = doc_services()
# Published by the daemon every cycle / sent by clients, with the doc's payload struct.
STATE_SERVICES = {k: v[2] for k, v in SERVICES.items()
                  if v[:2] == ("publish-subscribe", "daemon -> clients")}
COMMAND_SERVICES = {k: v[2] for k, v in SERVICES.items()
                    if v[:2] == ("publish-subscribe", "clients -> daemon")}


def test_doc_tables_read():
    """The tables this test reads from docs/ipc.md are there and say what it expects."""
    assert STATE_SERVICES == {"measured_js": "JointState", "setpoint_js": "JointState",
                              "measured_cp": "CartesianPose",
                              "operating_state": "OperatingStateMsg", "state": "FixtureState"}
    assert COMMAND_SERVICES == {"servo_cf": "ForceCommand", "servo_cv": "VelocityCommand",
                                "sim/hand_force": "HandForce"}
    assert SERVICES["state_event"][0] == "event"
    assert SERVICES["control"][0] == "request-response"
    assert (KIND["Enable"], KIND["Disable"], KIND["Ping"]) == (1, 2, 6)
    assert SIZES["FixtureState"] == ("vf::FixtureState::v1", 9152, 8)


# --- the daemon --------------------------------------------------------------------


def vfd_binary() -> Path:
    env = os.environ.get("VFD_BIN")
    return Path(env) if env else ROOT / "target" / "release" / "vfd"


class Daemon:
    """`vfd run --mode teleop` on a prefix of this test, stdout to a file."""

    def __init__(self, binary: Path, prefix: str, log: Path, deadline: float):
        self.prefix = prefix
        self.log_path = log
        self.deadline = deadline
        self._log = open(log, "wb")
        # --duration is a backstop only: the daemon stops itself even if this process is
        # killed before its finalizer runs. The test stops it with SIGINT long before.
        self.proc = subprocess.Popen(
            [str(binary), "run", "--no-record", "--mode", "teleop", "--prefix", prefix,
             "--duration", str(3 * MODULE_BUDGET_S)],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)

    def remaining(self) -> float:
        return self.deadline - time.monotonic()

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def assert_alive(self):
        rc = self.proc.poll()
        assert rc is None, f"vfd exited with {rc}:\n{self.output()}"

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=30)
        self._log.close()


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    binary = vfd_binary()
    if not binary.is_file():
        pytest.skip(f"no daemon binary at {binary} (build it with `cargo build --release "
                    f"-p vf-daemon --bin vfd` or set VFD_BIN)")
    log = tmp_path_factory.mktemp("vfd") / "vfd.out"
    d = Daemon(binary, f"vf/pytest-{os.getpid()}/", log, time.monotonic() + MODULE_BUDGET_S)
    try:
        yield d
    finally:
        d.kill()


# --- a client, as docs/ipc.md describes one ----------------------------------------


def now_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def event_id(activation) -> int:
    """The event id of one `EventActivation` that `Listener.timed_wait` returns."""
    return activation.id.as_value


def copy_out(sample, cls):
    """Copy the record out of shared memory; the caller then drops the sample."""
    rec = cls()
    ctypes.memmove(ctypes.byref(rec), sample.payload_ptr, ctypes.sizeof(cls))
    return rec


class Client:
    def __init__(self, d: Daemon):
        self.d = d
        self.client_id = int.from_bytes(os.urandom(8), "little") or 1
        self.request_seq = 0
        self.command_seq = 0
        self.node = (iox2.NodeBuilder.new()
                     .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                     .create(iox2.ServiceType.Ipc))
        self.services = {}  # suffix -> port factory
        self.subs = {}
        # The daemon creates the services once its scene is loaded: open until then.
        while True:
            d.assert_alive()
            try:
                self._open_all()
                break
            except (iox2.PublishSubscribeOpenError, iox2.EventOpenError,
                    iox2.RequestResponseOpenError) as e:
                # Not created yet; any other failure (IncompatibleTypes, ...) is final.
                if "DoesNotExist" not in repr(e):
                    raise
                if d.remaining() <= 0:
                    raise AssertionError(f"could not open the services of {d.prefix}: {e!r}\n"
                                         f"{d.output()}") from e
                self.services.clear()
                self.subs.clear()
                time.sleep(0.1)

    def name(self, suffix: str):
        return iox2.ServiceName.new(self.d.prefix + suffix)

    def pubsub(self, suffix: str, payload):
        return self.node.service_builder(self.name(suffix)).publish_subscribe(payload)

    def _open_all(self):
        # Open, never create; ask for no limits.
        for suffix, struct in STATE_SERVICES.items():
            svc = self.pubsub(suffix, DECL[struct]).open()
            self.services[suffix] = svc
            self.subs[suffix] = svc.subscriber_builder().create()
        self.pubs = {}
        for suffix, struct in COMMAND_SERVICES.items():
            svc = self.pubsub(suffix, DECL[struct]).open()
            self.services[suffix] = svc
            self.pubs[suffix] = svc.publisher_builder().create()
        ev = self.node.service_builder(self.name("state_event")).event().open()
        self.services["state_event"] = ev
        self.listener = ev.listener_builder().create()
        ctl = (self.node.service_builder(self.name("control"))
               .request_response(DECL["Request"], DECL["Response"]).open())
        self.services["control"] = ctl
        self.control = ctl.client_builder().create()

    def newest(self, suffix: str):
        """Drains a state subscriber; returns a copy of its newest record, or None."""
        cls = DECL[STATE_SERVICES[suffix]]
        sub = self.subs[suffix]
        newest = None
        while True:
            sample = sub.receive()
            if sample is None:
                return newest
            newest = copy_out(sample, cls)
            sample.delete()  # release the shared-memory sample at once

    def wait_state(self, timeout_s: float = 2.0):
        deadline = min(time.monotonic() + timeout_s, self.d.deadline)
        while time.monotonic() < deadline:
            self.listener.timed_wait(iox2.Duration.from_millis(20))
            s = self.newest("state")
            if s is not None:
                return s
        self.d.assert_alive()
        raise AssertionError("no state record")

    def request(self, kind: str, **fields):
        """One request, a bounded wait (1 s) for its response."""
        self.request_seq += 1
        r = DECL["Request"](version=1, kind=KIND[kind], client_id=self.client_id,
                            request_seq=self.request_seq)
        for k, v in fields.items():
            setattr(r, k, v)
        pending = self.control.send_copy(r)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            response = pending.receive()
            if response is not None:
                resp = copy_out(response, DECL["Response"])
                response.delete()
                if resp.request_seq == self.request_seq:
                    pending.delete()
                    return resp
            time.sleep(0.0002)
        pending.delete()
        raise AssertionError(f"no response to {kind} within 1 s")

    def send_deflection(self, linear_tool):
        self.command_seq += 1
        cmd = DECL["VelocityCommand"](version=1, client_id=self.client_id, seq=self.command_seq,
                                      time_ns=now_ns())
        cmd.linear_tool[:] = linear_tool
        self.pubs["servo_cv"].send_copy(cmd)

    def close(self):
        for port in [*self.subs.values(), *self.pubs.values(), self.listener, self.control]:
            port.delete()
        # Port factories and the node have no delete(): they go with their last reference.
        self.services.clear()
        del self.node


@pytest.fixture(scope="module")
def client(daemon):
    c = Client(daemon)
    try:
        yield c
    finally:
        c.close()


# --- geometry ----------------------------------------------------------------------


def robot_to_tool(q_xyzw, v_robot):
    """v in the tool frame, given the tool frame's orientation q (x, y, z, w) in the
    robot frame: v_tool = R(q)^T v_robot."""
    x, y, z, w = q_xyzw
    r = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    return [sum(r[j][i] * v_robot[j] for j in range(3)) for i in range(3)]


def test_robot_to_tool_rotation():
    # A quarter turn about z: the robot's x axis is the tool's -y axis.
    h = math.sqrt(0.5)
    v = robot_to_tool([0.0, 0.0, h, h], [1.0, 0.0, 0.0])
    assert v == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)
    assert robot_to_tool([0.0, 0.0, 0.0, 1.0], [0.1, 0.2, 0.3]) == pytest.approx([0.1, 0.2, 0.3])


# --- the tests ---------------------------------------------------------------------


def test_payload_types_match_doc(client):
    """Every service declares the doc's type name, size and alignment, and the records
    received carry version 1 and consistent contents."""
    assert {s for s in SIZES} >= {*STATE_SERVICES.values(), *COMMAND_SERVICES.values(),
                                 "Request", "Response"}
    for suffix, struct in {**STATE_SERVICES, **COMMAND_SERVICES}.items():
        type_name, size, align = SIZES[struct]
        cls = DECL[struct]
        declared = (cls.type_name(), ctypes.sizeof(cls), ctypes.alignment(cls))
        assert declared == (type_name, size, align), struct
        # The binding's TypeDetail has no getters; its str() is iceoryx2's Debug output.
        details = client.services[suffix].static_config.message_type_details
        payload = str(details.payload)
        expected = f'data: "{type_name}" }}, size: {size}, alignment: {align}'
        assert expected in payload, (suffix, payload)
        assert "variant: FixedSize" in payload, (suffix, payload)
        assert 'data: "()" }, size: 0, alignment: 1' in str(details.user_header), suffix
    # The limits of the doc's "Service limits" table.
    for suffix in STATE_SERVICES:
        sc = client.services[suffix].static_config
        assert (sc.max_publishers, sc.max_subscribers, sc.history_size,
                sc.subscriber_max_buffer_size, sc.subscriber_max_borrowed_samples,
                sc.has_safe_overflow, sc.max_nodes) == (1, 16, 1, 4, 2, True, 34), suffix
    for suffix in COMMAND_SERVICES:
        sc = client.services[suffix].static_config
        assert (sc.max_publishers, sc.max_subscribers, sc.history_size,
                sc.subscriber_max_buffer_size, sc.subscriber_max_borrowed_samples,
                sc.has_safe_overflow, sc.max_nodes) == (16, 4, 0, 8, 2, True, 34), suffix
    for struct in ("Request", "Response"):
        type_name, size, align = SIZES[struct]
        cls = DECL[struct]
        declared = (cls.type_name(), ctypes.sizeof(cls), ctypes.alignment(cls))
        assert declared == (type_name, size, align), struct

    # A peer must match the type name, size and alignment: the doc's type name on a
    # record of another size, or the right layout without type_name(), is refused.
    class Wrong(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("_pad", ctypes.c_uint32)]

        @staticmethod
        def type_name():
            return SIZES["FixtureState"][0]

    class FixtureState(ctypes.Structure):  # noqa: N801 - the doc's layout, no type_name()
        _fields_ = DECL["FixtureState"]._fields_

    for cls in (Wrong, FixtureState):
        with pytest.raises(iox2.PublishSubscribeOpenError, match="IncompatibleTypes"):
            client.pubsub("state", cls).open()

    # state_event: the daemon notifies with event id 1 after each state.
    ids = set()
    for _ in range(20):
        ids.update(event_id(e) for e in client.listener.timed_wait(iox2.Duration.from_millis(20)))
    assert ids == {1}

    # History 1: a late subscriber gets the newest record of every state service at once;
    # afterwards one per cycle. Take a few cycles' worth.
    state = client.wait_state()
    records = {suffix: client.newest(suffix) for suffix in STATE_SERVICES if suffix != "state"}
    for _ in range(50):
        state = client.wait_state()
        for suffix in records:
            r = client.newest(suffix)
            if r is not None:
                records[suffix] = r
        if all(r is not None and r.seq == state.seq for r in records.values()):
            break
    # Published before the event, so a woken client finds the five records of a cycle.
    assert all(r is not None and r.seq == state.seq for r in records.values()), (
        state.seq, {k: r.seq for k, r in records.items() if r is not None})
    for suffix, r in {**records, "state": state}.items():
        assert r is not None, f"no record on {suffix}"
        assert r.version == 1, f"{suffix}: version {r.version}"
    assert state.boot_id != 0
    assert 0 < state.dof <= DECL["MAX_DOF"]
    assert state.mode == MODE["Teleop"]
    assert state.operating_state == OPSTATE["Disabled"]
    assert state.commands.lease_holder == 0
    assert state.safety == SAFETY["NoLease"]
    assert state.timing.period_ns == 1_000_000
    assert state.path.valid == 1 and state.path.length_m > 0
    assert math.isclose(math.hypot(*state.path.tangent_robot), 1.0, rel_tol=1e-6)
    assert math.isclose(math.hypot(*state.tip_orientation_robot_xyzw), 1.0, rel_tol=1e-6)
    # The five records of one cycle agree where they describe the same thing.
    js, cp, op = records["measured_js"], records["measured_cp"], records["operating_state"]
    assert js.dof == state.dof
    assert list(js.position[:js.dof]) == list(state.q_measured[:state.dof])
    assert list(cp.position_m) == list(state.tip_position_robot_m)
    assert list(cp.orientation_xyzw) == list(state.tip_orientation_robot_xyzw)
    assert op.state == state.operating_state
    assert op.is_homed == 1


def test_teleop_drive_along_path_then_no_contact(client, daemon):
    """Take the lease, drive the tip to the end of the path, give the lease back, stop
    the daemon: it exits 0 and its simulator saw no contact."""
    ping = client.request("Ping")
    assert ping.version == 1 and ping.accepted == 1
    assert (ping.kind, ping.client_id) == (KIND["Ping"], client.client_id)
    assert ping.lease_holder == 0, "a fresh daemon has no lease holder"
    accepted_before = client.wait_state().commands.accepted

    enable = client.request("Enable")
    assert enable.accepted == 1, f"Enable rejected: {name_of(REJECT, enable.reject_reason)}"
    assert enable.reject_reason == REJECT["None"]
    assert enable.lease_holder == client.client_id
    assert enable.mode == MODE["Teleop"]
    # A response carries the operating state last published, from before the request:
    # the Enable shows in the states that follow.
    assert enable.operating_state == OPSTATE["Disabled"]
    # The lease is ours: another client's Enable is refused with our id; a request of
    # another version is refused with the daemon's.
    other = client.client_id ^ 0x5A5A_5A5A_5A5A_5A5A
    held = client.request("Enable", client_id=other)
    assert (held.accepted, held.reject_reason, held.detail_u64, held.lease_holder) == (
        0, REJECT["LeaseHeld"], client.client_id, client.client_id)
    wrong = client.request("Ping", version=2)
    assert (wrong.accepted, wrong.reject_reason, wrong.detail_u64) == (
        0, REJECT["WrongVersion"], 1)
    # Drive: one deflection per new state, 0.8 x the path tangent in the tool frame, from
    # right after the Enable (the holder must keep sending: a command timeout holds the
    # robot, a lease timeout ends the lease). Should the states stop for a while, the
    # last deflection goes again so that the lease lives; such gaps are recorded.
    seen_safety, seen_hold, seen_opstate, seen_reject = Counter(), Counter(), Counter(), Counter()
    seen_limiter = Counter()
    before_driving = Counter()
    driving = None  # the first state of the drive: our command taken, robot enabled
    sent = resent = 0
    started = last_state_at = time.monotonic()
    largest_gap_s = 0.0
    last_seq = None
    state = None
    deflection = [0.0, 0.0, 0.0]
    while True:
        assert daemon.remaining() > 0, (
            f"the tip did not reach the end of the path within the budget: progress "
            f"{state.path.progress if state else float('nan'):.4f}, safety seen "
            f"{dict(seen_safety)}, holds seen {dict(seen_hold)}, before driving "
            f"{dict(before_driving)}")
        client.listener.timed_wait(iox2.Duration.from_millis(10))
        s = client.newest("state")
        now = time.monotonic()
        if s is None or s.seq == last_seq:
            if now - last_state_at > KEEP_ALIVE_S:
                client.send_deflection(deflection)
                resent += 1
                last_state_at = now
            continue
        largest_gap_s = max(largest_gap_s, now - last_state_at)
        state, last_seq, last_state_at = s, s.seq, now
        if (driving is None and s.commands.accepted > accepted_before
                and s.operating_state == OPSTATE["Enabled"]):
            driving = s
        if driving is not None:
            assert s.commands.lease_holder == client.client_id, (
                f"lost the lease while driving: state seq {s.seq} (drive from {driving.seq}), "
                f"{now - started:.3f} s after the Enable, {sent} commands sent, "
                f"{s.commands.accepted} accepted, {s.commands.rejected} rejected (last "
                f"{name_of(CMD_REJECT, s.commands.last_reject_reason)}), operating state "
                f"{name_of(OPSTATE, s.operating_state)}, safety {name_of(SAFETY, s.safety)}, "
                f"largest gap between states {largest_gap_s * 1e3:.0f} ms\n"
                f"{daemon.output()[-3000:]}")
            seen_safety[name_of(SAFETY, s.safety)] += 1
            seen_hold[name_of(HOLD, s.hold.code)] += 1
            seen_opstate[name_of(OPSTATE, s.operating_state)] += 1
            seen_limiter[name_of(LIMITER, s.limiter.code)] += 1
            if s.commands.rejected:
                seen_reject[name_of(CMD_REJECT, s.commands.last_reject_reason)] += 1
        else:
            before_driving[f"{name_of(OPSTATE, s.operating_state)}/"
                           f"{name_of(SAFETY, s.safety)}"] += 1
        if s.path.valid and (s.path.progress >= PROGRESS_DONE or s.path.flags & 0b10):
            break
        tangent = list(s.path.tangent_robot) if s.path.valid else [0.0, 0.0, 0.0]
        deflection = robot_to_tool(s.tip_orientation_robot_xyzw, [DEFLECTION * t for t in tangent])
        client.send_deflection(deflection)
        sent += 1
    drive_s = time.monotonic() - started
    report = (f"drove {drive_s:.1f} s, {sent} commands ({resent} sent again after a gap; "
              f"largest gap between states {largest_gap_s * 1e3:.0f} ms); while driving: "
              f"safety {dict(seen_safety)}, holds {dict(seen_hold)}, operating states "
              f"{dict(seen_opstate)}, command rejects {dict(seen_reject)}, limiters "
              f"{dict(seen_limiter)}; before (operating state/safety): {dict(before_driving)}")
    print(report)
    assert driving is not None, report
    assert state.path.progress >= PROGRESS_DONE or state.path.flags & 0b10, report
    # While driving: no daemon hold, no controller hold, always enabled, nothing rejected.
    assert set(seen_safety) == {"None"}, report
    assert set(seen_hold) == {"None"}, report
    assert set(seen_opstate) == {"Enabled"}, report
    assert state.commands.rejected == 0, report
    assert state.commands.accepted >= 1
    assert state.commands.last_reject_reason == CMD_REJECT["None"]
    # Until the Enable and the first command reach the control thread: disabled with no
    # lease, or enabled and holding for a cycle for want of a command.
    assert set(before_driving) <= {"Disabled/NoLease", "Enabled/CommandTimeout",
                                   "Enabled/None"}, report

    disable = client.request("Disable")
    assert disable.accepted == 1
    assert disable.lease_holder == 0
    after = client.wait_state()
    for _ in range(100):  # the next cycles show it
        if after.commands.lease_holder == 0:
            break
        after = client.wait_state()
    assert after.commands.lease_holder == 0
    assert after.operating_state == OPSTATE["Disabled"]

    # Stop the daemon as an operator would: Ctrl-C. It prints the summary and exits 0.
    daemon.proc.send_signal(signal.SIGINT)
    try:
        rc = daemon.proc.wait(timeout=max(1.0, daemon.remaining()))
    except subprocess.TimeoutExpired:
        pytest.fail(f"vfd did not stop on SIGINT:\n{daemon.output()}")
    out = daemon.output()
    assert rc == 0, f"vfd exited with {rc}:\n{out}"
    m = re.search(r"simulator \(ground truth\): (\d+) contacts", out)
    assert m, f"no simulator line in the summary:\n{out}"
    assert int(m.group(1)) == 0, f"the simulator saw contacts:\n{out}"
