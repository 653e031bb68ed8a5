//! `/vf/scalars`: one JSON object per cycle with the quantities worth plotting (SI
//! units in the names), and its JSON Schema (`vf.Scalars`).

use std::fmt::Write as _;

use crate::wire::{FixtureState, MAX_DOF};

/// The scalar channel's topic.
pub const SCALARS_TOPIC: &str = "/vf/scalars";
/// The scalar channel's schema name (encoding `jsonschema`, messages `json`).
pub const SCALARS_SCHEMA_NAME: &str = "vf.Scalars";

/// Whether a field is an integer (a count, a code) or a real (`null` when unknown).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarKind {
    /// Always present.
    Integer,
    /// `null` when not finite (unknown, or no pairs for a minimum).
    Real,
}

/// The fields of `/vf/scalars`, in order: name, kind, description.
pub const SCALAR_FIELDS: [(&str, ScalarKind, &str); 26] = [
    ("seq", ScalarKind::Integer, "control cycle index"),
    ("backend_time_s", ScalarKind::Real, "the backend's clock, s"),
    (
        "tip_error_m",
        ScalarKind::Real,
        "distance from the tip to the path, m",
    ),
    (
        "clearance_m",
        ScalarKind::Real,
        "smallest clearance (axis distance minus capsule radius) over the cycle's pairs, m; null without pairs",
    ),
    (
        "slack_m",
        ScalarKind::Real,
        "smallest slack (clearance minus margin) over the cycle's pairs, m; null without pairs",
    ),
    (
        "min_slack_after_m",
        ScalarKind::Real,
        "smallest slack after the step (true geometry), m; null without pairs",
    ),
    (
        "tip_speed_m_s",
        ScalarKind::Real,
        "measured tip speed (tip displacement since the previous record over the time between them), m/s; null for the first",
    ),
    (
        "desired_tip_speed_m_s",
        ScalarKind::Real,
        "desired tip speed of the step (|dp_desired| / period), m/s",
    ),
    (
        "joint_speed_norm",
        ScalarKind::Real,
        "|dq| / period over the robot's joints (mixed m/s and rad/s)",
    ),
    ("progress", ScalarKind::Real, "path progress, 0..1"),
    (
        "compute_us",
        ScalarKind::Real,
        "this cycle's compute time (wake to hand-off), µs",
    ),
    (
        "lateness_us",
        ScalarKind::Real,
        "this cycle's wake lateness, µs",
    ),
    ("solve_us", ScalarKind::Real, "time in the QP solver(s), µs"),
    (
        "step_us",
        ScalarKind::Real,
        "time of the controller step, µs",
    ),
    (
        "step_scale",
        ScalarKind::Real,
        "fraction of the QP step that was commanded",
    ),
    (
        "tip_slack_m",
        ScalarKind::Real,
        "slack of the tip-direction constraint, m",
    ),
    (
        "overruns",
        ScalarKind::Integer,
        "cycles that missed their deadline since the start",
    ),
    (
        "pair_count",
        ScalarKind::Integer,
        "contact pairs of the step",
    ),
    (
        "pairs_dropped",
        ScalarKind::Integer,
        "pairs found but not kept",
    ),
    (
        "iterations",
        ScalarKind::Integer,
        "solver iterations, all attempts",
    ),
    ("limiter", ScalarKind::Integer, "LimiterCode (docs/ipc.md)"),
    (
        "hold_reason",
        ScalarKind::Integer,
        "HoldCode when the limiter is Hold, else 0",
    ),
    (
        "safety",
        ScalarKind::Integer,
        "SafetyCode: the daemon's own hold",
    ),
    ("operating_state", ScalarKind::Integer, "OperatingStateCode"),
    ("solver", ScalarKind::Integer, "SolverCode that produced dq"),
    (
        "records_lost",
        ScalarKind::Integer,
        "records the control thread's hand-off lost so far",
    ),
];

/// One field's value.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Value {
    Int(u64),
    Real(f64),
}

/// The JSON Schema of `/vf/scalars`.
pub fn scalars_schema() -> String {
    let mut s = String::from(
        r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"vf.Scalars","description":"One control cycle's scalars (vf-daemon src/view/scalars.rs)","type":"object","properties":{"#,
    );
    for (i, (name, kind, doc)) in SCALAR_FIELDS.iter().enumerate() {
        let ty = match kind {
            ScalarKind::Integer => r#""integer""#,
            ScalarKind::Real => r#"["number","null"]"#,
        };
        let _ = write!(
            s,
            r#"{}"{name}":{{"type":{ty},"description":"{doc}"}}"#,
            if i > 0 { "," } else { "" }
        );
    }
    s.push_str("}}");
    s
}

/// Writes the JSON object of one cycle's state `s` into `out` (cleared first).
/// `previous` is the previous record's time (ns) and tip position (robot frame, m),
/// for the measured tip speed.
pub fn write_scalars(s: &FixtureState, previous: Option<(u64, [f64; 3])>, out: &mut String) {
    let contacts = s.contacts();
    let min = |f: &dyn Fn(&crate::wire::ConstraintWire) -> f64| {
        contacts.iter().map(f).fold(f64::INFINITY, f64::min)
    };
    let period_s = s.timing.period_ns as f64 * 1e-9;
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let tip_speed = previous.map_or(f64::NAN, |(t, p)| {
        let dt = s.time_ns.saturating_sub(t) as f64 * 1e-9;
        let d = [
            s.tip_position_robot_m[0] - p[0],
            s.tip_position_robot_m[1] - p[1],
            s.tip_position_robot_m[2] - p[2],
        ];
        if dt > 0.0 { norm(&d) / dt } else { f64::NAN }
    });
    let dof = (s.dof as usize).min(MAX_DOF);
    let hold_reason = if s.limiter.code == crate::wire::LimiterCode::Hold as u32 {
        s.limiter.hold_reason
    } else {
        0
    };
    let values: [Value; SCALAR_FIELDS.len()] = [
        Value::Int(s.seq),
        Value::Real(s.backend_time_s),
        Value::Real(s.tip_error_m),
        Value::Real(min(&|c| c.clearance_m)),
        Value::Real(min(&|c| c.slack_m)),
        Value::Real(s.min_slack_after_m),
        Value::Real(tip_speed),
        Value::Real(norm(&s.dp_desired_robot_m) / period_s),
        Value::Real(norm(&s.dq[..dof]) / period_s),
        Value::Real(s.path.progress),
        Value::Real(s.timing.compute_ns as f64 * 1e-3),
        Value::Real(s.timing.lateness_ns as f64 * 1e-3),
        Value::Real(s.solve_time_ns as f64 * 1e-3),
        Value::Real(s.step_time_ns as f64 * 1e-3),
        Value::Real(s.step_scale),
        Value::Real(s.tip_slack_m),
        Value::Int(s.timing.overruns),
        Value::Int(s.pair_count.into()),
        Value::Int(s.pairs_dropped.into()),
        Value::Int(s.iterations.into()),
        Value::Int(s.limiter.code.into()),
        Value::Int(hold_reason.into()),
        Value::Int(s.safety.into()),
        Value::Int(s.operating_state.into()),
        Value::Int(s.solver.into()),
        Value::Int(s.records_lost),
    ];
    out.clear();
    out.push('{');
    for (i, ((name, _, _), v)) in SCALAR_FIELDS.iter().zip(values).enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "\"{name}\":");
        match v {
            Value::Int(n) => {
                let _ = write!(out, "{n}");
            }
            Value::Real(x) => write_real(x, out),
        }
    }
    out.push('}');
}

/// A JSON number that reads back to the same `f64` (Rust's shortest round-trip
/// formatting; exponent form outside `1e-5 ..= 1e16`), `null` when not finite.
fn write_real(x: f64, out: &mut String) {
    let _ = if !x.is_finite() {
        write!(out, "null")
    } else if x == 0.0 || (1e-5..1e16).contains(&x.abs()) {
        write!(out, "{x}")
    } else {
        write!(out, "{x:e}")
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reals_read_back_exactly_and_unknowns_are_null() {
        for x in [
            0.0,
            -0.0,
            1.5e-7,
            0.1,
            2.0 / 3.0,
            123456.789,
            -4.2e-12,
            7e20,
        ] {
            let mut s = String::new();
            write_real(x, &mut s);
            assert_eq!(s.parse::<f64>().unwrap(), x, "{s}");
        }
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut s = String::new();
            write_real(x, &mut s);
            assert_eq!(s, "null");
        }
    }

    #[test]
    fn a_record_gives_one_value_per_schema_field() {
        let mut r = FixtureState::zeroed();
        r.seq = 42;
        r.tip_error_m = 1.25e-4;
        r.timing.period_ns = 1_000_000;
        let mut out = String::new();
        write_scalars(&r, None, &mut out);
        assert!(out.starts_with("{\"seq\":42,"), "{out}");
        assert!(out.contains("\"tip_error_m\":0.000125,"), "{out}");
        assert!(out.contains("\"clearance_m\":null,"), "{out}");
        assert!(out.contains("\"tip_speed_m_s\":null,"), "{out}");
        assert_eq!(out.matches(':').count(), SCALAR_FIELDS.len());
        let schema = scalars_schema();
        for (name, _, _) in SCALAR_FIELDS {
            assert!(schema.contains(&format!("\"{name}\":{{")), "{name}");
        }
    }
}
