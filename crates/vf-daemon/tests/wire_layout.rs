//! The wire's byte layout against the tables of `docs/ipc.md` (written out here again),
//! its type names and versions, its code tables, and `FixtureState::fill_step`.

use nalgebra::{Point3, Vector3};
use vf_core::controller::{
    Attempt, HoldReason, Limiter, MAX_FORCING, MAX_STEP_PAIRS, OperatingState, QpBackend, RowKind,
    StepReport,
};
use vf_core::geometry::ContactPair;
use vf_core::path::PathProjection;
use vf_core::qp::QpError;
use vf_core::robot::JointVector;
use vf_daemon::wire::layout::wire_layouts;
use vf_daemon::wire::*;

/// (struct, field, offset, size, type): the field tables of docs/ipc.md.
const FIELDS: &[(&str, &str, usize, usize, &str)] = &[
    // JointState: 312 bytes, align 8
    ("JointState", "version", 0, 4, "u32"),
    ("JointState", "dof", 4, 4, "u32"),
    ("JointState", "seq", 8, 8, "u64"),
    ("JointState", "time_ns", 16, 8, "u64"),
    ("JointState", "position", 24, 96, "[f64; 12]"),
    ("JointState", "velocity", 120, 96, "[f64; 12]"),
    ("JointState", "effort", 216, 96, "[f64; 12]"),
    // CartesianPose: 80 bytes, align 8
    ("CartesianPose", "version", 0, 4, "u32"),
    ("CartesianPose", "_pad", 4, 4, "u32"),
    ("CartesianPose", "seq", 8, 8, "u64"),
    ("CartesianPose", "time_ns", 16, 8, "u64"),
    ("CartesianPose", "position_m", 24, 24, "[f64; 3]"),
    ("CartesianPose", "orientation_xyzw", 48, 32, "[f64; 4]"),
    // OperatingStateMsg: 32 bytes, align 8
    ("OperatingStateMsg", "version", 0, 4, "u32"),
    ("OperatingStateMsg", "state", 4, 4, "u32"),
    ("OperatingStateMsg", "is_homed", 8, 4, "u32"),
    ("OperatingStateMsg", "is_busy", 12, 4, "u32"),
    ("OperatingStateMsg", "seq", 16, 8, "u64"),
    ("OperatingStateMsg", "time_ns", 24, 8, "u64"),
    // ForceCommand: 80 bytes, align 8
    ("ForceCommand", "version", 0, 4, "u32"),
    ("ForceCommand", "_pad", 4, 4, "u32"),
    ("ForceCommand", "client_id", 8, 8, "u64"),
    ("ForceCommand", "seq", 16, 8, "u64"),
    ("ForceCommand", "time_ns", 24, 8, "u64"),
    ("ForceCommand", "force_tool_n", 32, 24, "[f64; 3]"),
    ("ForceCommand", "torque_tool_nm", 56, 24, "[f64; 3]"),
    // VelocityCommand: 80 bytes, align 8
    ("VelocityCommand", "version", 0, 4, "u32"),
    ("VelocityCommand", "_pad", 4, 4, "u32"),
    ("VelocityCommand", "client_id", 8, 8, "u64"),
    ("VelocityCommand", "seq", 16, 8, "u64"),
    ("VelocityCommand", "time_ns", 24, 8, "u64"),
    ("VelocityCommand", "linear_tool", 32, 24, "[f64; 3]"),
    ("VelocityCommand", "angular_tool", 56, 24, "[f64; 3]"),
    // HandForce: 56 bytes, align 8
    ("HandForce", "version", 0, 4, "u32"),
    ("HandForce", "_pad", 4, 4, "u32"),
    ("HandForce", "client_id", 8, 8, "u64"),
    ("HandForce", "seq", 16, 8, "u64"),
    ("HandForce", "time_ns", 24, 8, "u64"),
    ("HandForce", "force_robot_n", 32, 24, "[f64; 3]"),
    // Request: 64 bytes, align 8
    ("Request", "version", 0, 4, "u32"),
    ("Request", "kind", 4, 4, "u32"),
    ("Request", "client_id", 8, 8, "u64"),
    ("Request", "request_seq", 16, 8, "u64"),
    ("Request", "mode", 24, 4, "u32"),
    ("Request", "path_index", 28, 4, "u32"),
    ("Request", "gains", 32, 32, "[f64; 4]"),
    // Response: 80 bytes, align 8
    ("Response", "version", 0, 4, "u32"),
    ("Response", "accepted", 4, 4, "u32"),
    ("Response", "reject_reason", 8, 4, "u32"),
    ("Response", "field", 12, 4, "u32"),
    ("Response", "operating_state", 16, 4, "u32"),
    ("Response", "mode", 20, 4, "u32"),
    ("Response", "path_index", 24, 4, "u32"),
    ("Response", "kind", 28, 4, "u32"),
    ("Response", "request_seq", 32, 8, "u64"),
    ("Response", "client_id", 40, 8, "u64"),
    ("Response", "lease_holder", 48, 8, "u64"),
    ("Response", "detail_u64", 56, 8, "u64"),
    ("Response", "detail_f64", 64, 8, "f64"),
    ("Response", "time_ns", 72, 8, "u64"),
    // FixtureState: 9152 bytes, align 8
    ("FixtureState", "version", 0, 4, "u32"),
    ("FixtureState", "operating_state", 4, 4, "u32"),
    ("FixtureState", "seq", 8, 8, "u64"),
    ("FixtureState", "time_ns", 16, 8, "u64"),
    ("FixtureState", "boot_id", 24, 8, "u64"),
    ("FixtureState", "backend_time_s", 32, 8, "f64"),
    ("FixtureState", "mode", 40, 4, "u32"),
    ("FixtureState", "dof", 44, 4, "u32"),
    ("FixtureState", "path_index", 48, 4, "u32"),
    ("FixtureState", "attempt", 52, 4, "u32"),
    ("FixtureState", "solver", 56, 4, "u32"),
    ("FixtureState", "solver_error", 60, 4, "u32"),
    ("FixtureState", "iterations", 64, 4, "u32"),
    ("FixtureState", "retries", 68, 4, "u32"),
    ("FixtureState", "pair_count", 72, 4, "u32"),
    ("FixtureState", "pairs_dropped", 76, 4, "u32"),
    ("FixtureState", "forcing_count", 80, 4, "u32"),
    ("FixtureState", "safety", 84, 4, "u32"),
    ("FixtureState", "q_measured", 88, 96, "[f64; 12]"),
    ("FixtureState", "q_setpoint", 184, 96, "[f64; 12]"),
    ("FixtureState", "dq", 280, 96, "[f64; 12]"),
    ("FixtureState", "tip_position_robot_m", 376, 24, "[f64; 3]"),
    (
        "FixtureState",
        "tip_orientation_robot_xyzw",
        400,
        32,
        "[f64; 4]",
    ),
    ("FixtureState", "tip_error_m", 432, 8, "f64"),
    ("FixtureState", "dp_desired_robot_m", 440, 24, "[f64; 3]"),
    ("FixtureState", "step_scale", 464, 8, "f64"),
    ("FixtureState", "tip_slack_m", 472, 8, "f64"),
    ("FixtureState", "min_slack_after_m", 480, 8, "f64"),
    ("FixtureState", "solve_time_ns", 488, 8, "u64"),
    ("FixtureState", "step_time_ns", 496, 8, "u64"),
    ("FixtureState", "path", 504, 112, "PathWire"),
    ("FixtureState", "limiter", 616, 32, "LimiterWire"),
    ("FixtureState", "binding", 648, 32, "LimiterWire"),
    ("FixtureState", "hold", 680, 56, "HoldWire"),
    ("FixtureState", "forcing", 736, 112, "[RowWire; 14]"),
    ("FixtureState", "timing", 848, 560, "LoopTimingWire"),
    ("FixtureState", "commands", 1408, 40, "CommandStatusWire"),
    ("FixtureState", "command_age_ns", 1448, 8, "u64"),
    ("FixtureState", "measurement_age_ns", 1456, 8, "u64"),
    ("FixtureState", "records_lost", 1464, 8, "u64"),
    (
        "FixtureState",
        "contacts",
        1472,
        7680,
        "[ConstraintWire; 64]",
    ),
    // RowWire: 8 bytes, align 4
    ("RowWire", "kind", 0, 4, "u32"),
    ("RowWire", "index", 4, 4, "u32"),
    // PathWire: 112 bytes, align 8
    ("PathWire", "valid", 0, 4, "u32"),
    ("PathWire", "flags", 4, 4, "u32"),
    ("PathWire", "u", 8, 8, "f64"),
    ("PathWire", "arc_length_m", 16, 8, "f64"),
    ("PathWire", "progress", 24, 8, "f64"),
    ("PathWire", "length_m", 32, 8, "f64"),
    ("PathWire", "closest_point_robot_m", 40, 24, "[f64; 3]"),
    ("PathWire", "tangent_robot", 64, 24, "[f64; 3]"),
    ("PathWire", "offset_robot_m", 88, 24, "[f64; 3]"),
    // LimiterWire: 32 bytes, align 8
    ("LimiterWire", "code", 0, 4, "u32"),
    ("LimiterWire", "mesh", 4, 4, "u32"),
    ("LimiterWire", "capsule", 8, 4, "u32"),
    ("LimiterWire", "joint", 12, 4, "u32"),
    ("LimiterWire", "hold_reason", 16, 4, "u32"),
    ("LimiterWire", "_pad", 20, 4, "u32"),
    ("LimiterWire", "value", 24, 8, "f64"),
    // HoldWire: 56 bytes, align 8
    ("HoldWire", "code", 0, 4, "u32"),
    ("HoldWire", "joint", 4, 4, "u32"),
    ("HoldWire", "mesh", 8, 4, "u32"),
    ("HoldWire", "solver_error", 12, 4, "u32"),
    ("HoldWire", "row", 16, 8, "RowWire"),
    ("HoldWire", "value", 24, 8, "f64"),
    ("HoldWire", "lower", 32, 8, "f64"),
    ("HoldWire", "upper", 40, 8, "f64"),
    ("HoldWire", "amount", 48, 8, "f64"),
    // ConstraintWire: 120 bytes, align 8
    ("ConstraintWire", "capsule", 0, 4, "u32"),
    ("ConstraintWire", "sub_segment", 4, 4, "u32"),
    ("ConstraintWire", "mesh", 8, 4, "u32"),
    ("ConstraintWire", "triangle", 12, 4, "u32"),
    ("ConstraintWire", "active", 16, 4, "u32"),
    ("ConstraintWire", "_pad", 20, 4, "u32"),
    ("ConstraintWire", "p_axis_robot_m", 24, 24, "[f64; 3]"),
    ("ConstraintWire", "p_surface_robot_m", 48, 24, "[f64; 3]"),
    ("ConstraintWire", "normal_robot", 72, 24, "[f64; 3]"),
    ("ConstraintWire", "axis_distance_m", 96, 8, "f64"),
    ("ConstraintWire", "clearance_m", 104, 8, "f64"),
    ("ConstraintWire", "slack_m", 112, 8, "f64"),
    // LoopTimingWire: 560 bytes, align 8
    ("LoopTimingWire", "period_ns", 0, 8, "u64"),
    ("LoopTimingWire", "lateness_ns", 8, 8, "i64"),
    ("LoopTimingWire", "compute_ns", 16, 8, "u64"),
    ("LoopTimingWire", "overruns", 24, 8, "u64"),
    ("LoopTimingWire", "worst_lateness_ns", 32, 8, "i64"),
    ("LoopTimingWire", "worst_compute_ns", 40, 8, "u64"),
    ("LoopTimingWire", "lateness_histogram", 48, 256, "[u64; 32]"),
    ("LoopTimingWire", "compute_histogram", 304, 256, "[u64; 32]"),
    // CommandStatusWire: 40 bytes, align 8
    ("CommandStatusWire", "lease_holder", 0, 8, "u64"),
    ("CommandStatusWire", "accepted", 8, 8, "u64"),
    ("CommandStatusWire", "rejected", 16, 8, "u64"),
    ("CommandStatusWire", "last_reject_reason", 24, 4, "u32"),
    ("CommandStatusWire", "_pad", 28, 4, "u32"),
    ("CommandStatusWire", "last_rejected_client", 32, 8, "u64"),
];

/// (struct, iceoryx2 type name, version, size, alignment).
type TypeRow = (
    &'static str,
    Option<&'static str>,
    Option<u32>,
    usize,
    usize,
);

const TYPES: &[TypeRow] = &[
    ("JointState", Some("vf::JointState::v1"), Some(1), 312, 8),
    (
        "CartesianPose",
        Some("vf::CartesianPose::v1"),
        Some(1),
        80,
        8,
    ),
    (
        "OperatingStateMsg",
        Some("vf::OperatingState::v1"),
        Some(1),
        32,
        8,
    ),
    ("ForceCommand", Some("vf::ForceCommand::v1"), Some(1), 80, 8),
    (
        "VelocityCommand",
        Some("vf::VelocityCommand::v1"),
        Some(1),
        80,
        8,
    ),
    ("HandForce", Some("vf::HandForce::v1"), Some(1), 56, 8),
    ("Request", Some("vf::Request::v1"), Some(1), 64, 8),
    ("Response", Some("vf::Response::v1"), Some(1), 80, 8),
    (
        "FixtureState",
        Some("vf::FixtureState::v1"),
        Some(1),
        9152,
        8,
    ),
    ("RowWire", None, None, 8, 4),
    ("PathWire", None, None, 112, 8),
    ("LimiterWire", None, None, 32, 8),
    ("HoldWire", None, None, 56, 8),
    ("ConstraintWire", None, None, 120, 8),
    ("LoopTimingWire", None, None, 560, 8),
    ("CommandStatusWire", None, None, 40, 8),
];

/// (table, name, code): the code tables of docs/ipc.md.
const CODES: &[(&str, &str, u32)] = &[
    ("OperatingStateCode", "Disabled", 0),
    ("OperatingStateCode", "Enabled", 1),
    ("OperatingStateCode", "Paused", 2),
    ("OperatingStateCode", "Fault", 3),
    ("ModeCode", "HandsOn", 0),
    ("ModeCode", "Teleop", 1),
    ("AttemptCode", "Strict", 0),
    ("AttemptCode", "SlackFree", 1),
    ("AttemptCode", "RecoveryRelaxed", 2),
    ("SolverCode", "None", 0),
    ("SolverCode", "Dense", 1),
    ("SolverCode", "Clarabel", 2),
    ("QpErrorCode", "None", 0),
    ("QpErrorCode", "Infeasible", 1),
    ("QpErrorCode", "MaxIterations", 2),
    ("QpErrorCode", "NotPositiveDefinite", 3),
    ("QpErrorCode", "NonFinite", 4),
    ("QpErrorCode", "TooLarge", 5),
    ("QpErrorCode", "Numerical", 6),
    ("LimiterCode", "None", 0),
    ("LimiterCode", "Boundary", 1),
    ("LimiterCode", "Joint", 2),
    ("LimiterCode", "TipDirectionRelaxed", 3),
    ("LimiterCode", "Singular", 4),
    ("LimiterCode", "Hold", 5),
    ("HoldCode", "None", 0),
    ("HoldCode", "NoInput", 1),
    ("HoldCode", "Disabled", 2),
    ("HoldCode", "Fault", 3),
    ("HoldCode", "NonFiniteJoint", 4),
    ("HoldCode", "JointOutOfRange", 5),
    ("HoldCode", "NonFiniteInput", 6),
    ("HoldCode", "InputOutOfRange", 7),
    ("HoldCode", "SceneMismatch", 8),
    ("HoldCode", "InvalidSettings", 9),
    ("HoldCode", "Geometry", 10),
    ("HoldCode", "Infeasible", 11),
    ("HoldCode", "Solver", 12),
    ("HoldCode", "LinearisedViolation", 13),
    ("HoldCode", "TrueViolation", 14),
    ("RowKindCode", "None", 0),
    ("RowKindCode", "TipDirection", 1),
    ("RowKindCode", "Boundary", 2),
    ("RowKindCode", "JointLower", 3),
    ("RowKindCode", "JointUpper", 4),
    ("RowKindCode", "SlackLower", 5),
    ("RowKindCode", "SlackUpper", 6),
    ("CommandRejectCode", "None", 0),
    ("CommandRejectCode", "NotLeaseHolder", 1),
    ("CommandRejectCode", "NotFinite", 2),
    ("CommandRejectCode", "ForceOverBound", 3),
    ("CommandRejectCode", "VelocityOverBound", 4),
    ("CommandRejectCode", "StaleSeq", 5),
    ("CommandRejectCode", "WrongMode", 6),
    ("CommandRejectCode", "Disabled", 7),
    ("CommandRejectCode", "WrongVersion", 8),
    ("SafetyCode", "None", 0),
    ("SafetyCode", "CommandTimeout", 1),
    ("SafetyCode", "MeasurementStale", 2),
    ("SafetyCode", "BackendFault", 3),
    ("SafetyCode", "ControllerFault", 4),
    ("SafetyCode", "CommandRejected", 5),
    ("SafetyCode", "NoLease", 6),
    ("RequestKind", "Enable", 1),
    ("RequestKind", "Disable", 2),
    ("RequestKind", "SetMode", 3),
    ("RequestKind", "SetPath", 4),
    ("RequestKind", "SetGains", 5),
    ("RequestKind", "Ping", 6),
    ("RejectReason", "None", 0),
    ("RejectReason", "LeaseHeld", 1),
    ("RejectReason", "UnknownKind", 2),
    ("RejectReason", "BadValue", 3),
    ("RejectReason", "FaultNeedsEnable", 4),
    ("RejectReason", "WrongVersion", 5),
    ("RejectReason", "Busy", 6),
    ("FieldCode", "None", 0),
    ("FieldCode", "Mode", 1),
    ("FieldCode", "PathIndex", 2),
    ("FieldCode", "AdmittanceGain", 3),
    ("FieldCode", "TeleopSpeed", 4),
    ("FieldCode", "PathAttraction", 5),
    ("FieldCode", "ReservedGain", 6),
    ("FieldCode", "ClientId", 7),
];

#[test]
fn every_field_sits_where_the_docs_say() {
    let mut expected = FIELDS.iter();
    for t in wire_layouts() {
        for f in &t.fields {
            let row = expected
                .next()
                .unwrap_or_else(|| panic!("{}.{}: not in the table", t.name, f.name));
            assert_eq!(
                (row.0, row.1, row.2, row.3, row.4),
                (t.name, f.name, f.offset, f.size, f.ty.as_str()),
                "layout of {}.{}",
                t.name,
                f.name
            );
        }
    }
    assert!(
        expected.next().is_none(),
        "the table has more fields than the structs"
    );
}

#[test]
fn type_names_versions_sizes_and_alignments() {
    let layouts = wire_layouts();
    assert_eq!(layouts.len(), TYPES.len());
    for (t, row) in layouts.iter().zip(TYPES) {
        assert_eq!(
            (t.name, t.type_name, t.version, t.size, t.align),
            *row,
            "{}",
            t.name
        );
    }
    // The same facts straight from the types.
    assert_eq!(size_of::<FixtureState>(), 9152);
    assert_eq!(FixtureState::TYPE_NAME, "vf::FixtureState::v1");
    assert_eq!(JointState::TYPE_NAME, "vf::JointState::v1");
    assert_eq!(Request::VERSION, REQUEST_VERSION);
    for t in &layouts {
        assert_eq!(
            t.align,
            if t.name == "RowWire" { 4 } else { 8 },
            "{}",
            t.name
        );
    }
}

fn code_of(table: &str, name: &str) -> Option<u32> {
    macro_rules! look {
        ($($t:ident),+) => {
            match table {
                $(stringify!($t) => $t::ALL.iter().find(|v| v.name() == name).map(|v| v.code()),)+
                _ => None,
            }
        };
    }
    look!(
        OperatingStateCode,
        ModeCode,
        AttemptCode,
        SolverCode,
        QpErrorCode,
        LimiterCode,
        HoldCode,
        RowKindCode,
        CommandRejectCode,
        SafetyCode,
        RequestKind,
        RejectReason,
        FieldCode
    )
}

#[test]
fn code_tables_are_the_documented_ones() {
    for (table, name, code) in CODES {
        assert_eq!(code_of(table, name), Some(*code), "{table}::{name}");
    }
    let total = OperatingStateCode::ALL.len()
        + ModeCode::ALL.len()
        + AttemptCode::ALL.len()
        + SolverCode::ALL.len()
        + QpErrorCode::ALL.len()
        + LimiterCode::ALL.len()
        + HoldCode::ALL.len()
        + RowKindCode::ALL.len()
        + CommandRejectCode::ALL.len()
        + SafetyCode::ALL.len()
        + RequestKind::ALL.len()
        + RejectReason::ALL.len()
        + FieldCode::ALL.len();
    assert_eq!(total, CODES.len(), "a code without a documented row");
    assert_eq!(
        LimiterCode::from_code(6),
        Err(UnknownCode {
            table: "LimiterCode",
            code: 6
        })
    );
}

fn pair(i: u16) -> ContactPair {
    let f = f64::from(i);
    ContactPair {
        capsule: i % 2,
        sub_segment: i,
        mesh: 1,
        triangle: 1000 + u32::from(i),
        p_tool_robot: Point3::new(f, 0.1, 0.2),
        p_tool_tool: Point3::new(9.0, 9.0, 9.0),
        p_surface_robot: Point3::new(f, 0.3, 0.4),
        normal_robot: Vector3::new(0.0, 0.0, 1.0),
        axis_distance_m: 0.01 * f,
        clearance_m: 0.005 * f,
        slack_m: 0.001 * f,
    }
}

fn report() -> StepReport {
    let mut forcing = [RowKind::SlackLower; MAX_FORCING];
    forcing[0] = RowKind::Boundary(3);
    forcing[1] = RowKind::JointUpper(2);
    let mut pair_active = [false; MAX_STEP_PAIRS];
    pair_active[1] = true;
    let mut dq = JointVector::zeros();
    dq[0] = 1e-5;
    dq[6] = -2e-5;
    StepReport {
        dq,
        limiter: Limiter::Boundary {
            mesh: 1,
            capsule: 0,
            clearance_m: 0.002,
        },
        binding: Limiter::Joint { joint: 4 },
        attempt: Attempt::SlackFree,
        forcing,
        forcing_count: 2,
        retries: 3,
        step_scale: 0.5,
        state: OperatingState::Enabled,
        tip_error_m: 0.0007,
        path: Some(PathProjection {
            u: 0.25,
            point: Point3::new(0.1, 0.2, 0.3),
            tangent: Vector3::new(1.0, 0.0, 0.0),
            offset: Vector3::new(0.0, 0.0007, 0.0),
            distance_m: 0.0007,
            arc_length_m: 0.02,
            progress: 0.2,
            at_start: false,
            at_end: true,
            relocked: true,
        }),
        dp_desired: Vector3::new(1e-5, 2e-5, 3e-5),
        pairs: [pair(0); MAX_STEP_PAIRS],
        pair_count: 2,
        pair_active,
        pairs_dropped: 1,
        solver: Some(QpBackend::Dense),
        iterations: 7,
        solve_time_s: 12.5e-6,
        step_time_s: 80e-6,
        slack_m: 1e-9,
        min_slack_after_m: 0.0011,
    }
}

#[test]
fn fill_step_copies_the_whole_report() {
    let mut r = report();
    r.pairs[1] = pair(1);
    let mut s = FixtureState::zeroed();
    s.path.length_m = 0.1; // the daemon's: fill_step keeps it
    s.contacts[5] = ConstraintWire::from_pair(&pair(5), true); // stale: cleared
    s.fill_step(&r);

    assert_eq!(s.operating_state, OperatingStateCode::Enabled.code());
    assert_eq!((s.dq[0], s.dq[6], s.dq[11]), (1e-5, -2e-5, 0.0));
    assert_eq!(s.limiter.code, LimiterCode::Boundary.code());
    assert_eq!(
        (s.limiter.mesh, s.limiter.capsule, s.limiter.value),
        (1, 0, 0.002)
    );
    assert_eq!(s.limiter.joint, NO_INDEX);
    assert_eq!(
        (s.binding.code, s.binding.joint),
        (LimiterCode::Joint.code(), 4)
    );
    assert_eq!(s.hold.code, HoldCode::None.code());
    assert_eq!(s.attempt, AttemptCode::SlackFree.code());
    assert_eq!(s.forcing_count, 2);
    assert_eq!(
        s.forcing_rows(),
        &[
            RowWire {
                kind: RowKindCode::Boundary.code(),
                index: 3
            },
            RowWire {
                kind: RowKindCode::JointUpper.code(),
                index: 2
            },
        ]
    );
    assert_eq!(s.forcing[2], RowWire::NONE);
    assert_eq!((s.retries, s.step_scale, s.tip_error_m), (3, 0.5, 0.0007));
    assert_eq!(s.path.valid, 1);
    assert_eq!(s.path.flags, PATH_AT_END | PATH_RELOCKED);
    assert_eq!(
        (s.path.u, s.path.arc_length_m, s.path.progress),
        (0.25, 0.02, 0.2)
    );
    assert_eq!(s.path.length_m, 0.1);
    assert_eq!(s.path.closest_point_robot_m, [0.1, 0.2, 0.3]);
    assert_eq!(s.path.tangent_robot, [1.0, 0.0, 0.0]);
    assert_eq!(s.path.offset_robot_m, [0.0, 0.0007, 0.0]);
    assert_eq!(s.dp_desired_robot_m, [1e-5, 2e-5, 3e-5]);
    assert_eq!((s.pair_count, s.pairs_dropped), (2, 1));
    let c = s.contacts();
    assert_eq!(c.len(), 2);
    assert_eq!((c[0].active, c[1].active), (0, 1));
    assert_eq!(
        (c[1].capsule, c[1].sub_segment, c[1].mesh, c[1].triangle),
        (1, 1, 1, 1001)
    );
    assert_eq!(c[1].p_axis_robot_m, [1.0, 0.1, 0.2]);
    assert_eq!(c[1].p_surface_robot_m, [1.0, 0.3, 0.4]);
    assert_eq!(c[1].normal_robot, [0.0, 0.0, 1.0]);
    assert_eq!(
        (c[1].axis_distance_m, c[1].clearance_m, c[1].slack_m),
        (0.01, 0.005, 0.001)
    );
    assert_eq!(s.contacts[5], ConstraintWire::ZERO);
    assert_eq!(s.solver, SolverCode::Dense.code());
    assert_eq!(s.solver_error, 0);
    assert_eq!(
        (s.iterations, s.solve_time_ns, s.step_time_ns),
        (7, 12_500, 80_000)
    );
    assert_eq!((s.tip_slack_m, s.min_slack_after_m), (1e-9, 0.0011));

    // A hold: the reason's details, the solver error, no path.
    r.limiter = Limiter::Hold(HoldReason::Solver(QpError::Numerical));
    r.path = None;
    r.solver = None;
    r.pair_count = 0;
    r.forcing_count = 0;
    r.state = OperatingState::Fault;
    s.fill_step(&r);
    assert_eq!(s.limiter.code, LimiterCode::Hold.code());
    assert_eq!(s.limiter.hold_reason, HoldCode::Solver.code());
    assert_eq!(s.hold.code, HoldCode::Solver.code());
    assert_eq!(s.hold.solver_error, QpErrorCode::Numerical.code());
    assert_eq!(s.solver_error, QpErrorCode::Numerical.code());
    assert_eq!(s.solver, SolverCode::None.code());
    assert_eq!(s.operating_state, OperatingStateCode::Fault.code());
    assert_eq!(s.path.valid, 0);
    assert!(s.path.u.is_nan());
    assert_eq!(s.path.length_m, 0.1);
    assert!(s.contacts().is_empty() && s.forcing_rows().is_empty());
    assert_eq!(s.contacts[1], ConstraintWire::ZERO);
}

#[test]
fn zeroed_records_read_as_nothing() {
    let s = FixtureState::zeroed();
    assert_eq!(s.version, FIXTURE_STATE_VERSION);
    assert_eq!(
        OperatingStateCode::from_code(s.operating_state),
        Ok(OperatingStateCode::Disabled)
    );
    assert_eq!((s.limiter.code, s.limiter.joint), (0, NO_INDEX));
    assert!(
        s.limiter.value.is_nan(),
        "a real that does not apply is NaN"
    );
    assert_eq!(s.command_age_ns, u64::MAX);
    assert_eq!(s.tip_orientation_robot_xyzw, [0.0, 0.0, 0.0, 1.0]);
    assert!(
        Request::zeroed().kind().is_err(),
        "a zeroed request has no kind"
    );
    assert_eq!(
        Request::new(RequestKind::Enable).kind(),
        Ok(RequestKind::Enable)
    );
    let req = Request {
        client_id: 7,
        request_seq: 9,
        ..Request::new(RequestKind::SetPath)
    };
    let rej = Response::reject(&req, RejectReason::LeaseHeld);
    assert!(!rej.is_accepted());
    assert_eq!(
        (rej.request_seq, rej.client_id, rej.kind),
        (9, 7, RequestKind::SetPath.code())
    );
    assert_eq!(rej.reason(), Ok(RejectReason::LeaseHeld));
    assert!(Response::accept(&req).is_accepted());
}
