//! The byte layout of every wire struct as data (offsets from `offset_of!`, sizes from
//! the field types), for `examples/print_layout.rs`, the layout tests and other
//! languages' checks. Not for the hot path (it allocates).

use core::mem::{align_of, offset_of, size_of};

use super::{
    CartesianPose, CommandStatusWire, ConstraintWire, FixtureState, ForceCommand, HandForce,
    HoldWire, JointState, LimiterWire, LoopTimingWire, OperatingStateMsg, PathWire, Request,
    Response, RowWire, VelocityCommand, WirePayload,
};

/// One field of a wire struct.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    /// The field's name.
    pub name: &'static str,
    /// Its offset from the struct's start, bytes.
    pub offset: usize,
    /// Its size, bytes.
    pub size: usize,
    /// Its Rust type, module paths removed (`u32`, `[f64; 12]`, `PathWire`).
    pub ty: String,
}

/// One wire struct.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TypeLayout {
    /// The Rust name (`FixtureState`).
    pub name: &'static str,
    /// The iceoryx2 type name for a payload ([`WirePayload::TYPE_NAME`]); `None` for a
    /// part that only travels inside a payload.
    pub type_name: Option<&'static str>,
    /// The payload's version; `None` for a part.
    pub version: Option<u32>,
    /// `size_of`, bytes.
    pub size: usize,
    /// `align_of`, bytes.
    pub align: usize,
    /// Every field, in declaration (and offset) order.
    pub fields: Vec<FieldLayout>,
}

/// `core::any::type_name` without module paths.
fn short_type_name<T>() -> String {
    let full = core::any::type_name::<T>();
    let mut out = String::with_capacity(full.len());
    let mut ident = String::new();
    let mut chars = full.chars().peekable();
    while let Some(c) = chars.next() {
        if c.is_alphanumeric() || c == '_' {
            ident.push(c);
        } else if c == ':' && chars.peek() == Some(&':') {
            chars.next();
            ident.clear(); // a path segment: drop it
        } else {
            out.push_str(&ident);
            ident.clear();
            out.push(c);
        }
    }
    out.push_str(&ident);
    out
}

fn field<T, F>(name: &'static str, offset: usize, _: fn(&T) -> &F) -> FieldLayout {
    FieldLayout {
        name,
        offset,
        size: size_of::<F>(),
        ty: short_type_name::<F>(),
    }
}

macro_rules! fields {
    ($t:ty; $($f:ident),+ $(,)?) => {
        vec![$( field(stringify!($f), offset_of!($t, $f), |x: &$t| &x.$f) ),+]
    };
}

fn payload<T: WirePayload>(name: &'static str, fields: Vec<FieldLayout>) -> TypeLayout {
    TypeLayout {
        name,
        type_name: Some(T::TYPE_NAME),
        version: Some(T::VERSION),
        size: size_of::<T>(),
        align: align_of::<T>(),
        fields,
    }
}

fn part<T>(name: &'static str, fields: Vec<FieldLayout>) -> TypeLayout {
    TypeLayout {
        name,
        type_name: None,
        version: None,
        size: size_of::<T>(),
        align: align_of::<T>(),
        fields,
    }
}

/// Every wire struct: the payloads first, then the parts of [`FixtureState`].
pub fn wire_layouts() -> Vec<TypeLayout> {
    vec![
        payload::<JointState>(
            "JointState",
            fields!(JointState; version, dof, seq, time_ns, position, velocity, effort),
        ),
        payload::<CartesianPose>(
            "CartesianPose",
            fields!(CartesianPose; version, _pad, seq, time_ns, position_m, orientation_xyzw),
        ),
        payload::<OperatingStateMsg>(
            "OperatingStateMsg",
            fields!(OperatingStateMsg; version, state, is_homed, is_busy, seq, time_ns),
        ),
        payload::<ForceCommand>(
            "ForceCommand",
            fields!(ForceCommand; version, _pad, client_id, seq, time_ns, force_tool_n,
                torque_tool_nm),
        ),
        payload::<VelocityCommand>(
            "VelocityCommand",
            fields!(VelocityCommand; version, _pad, client_id, seq, time_ns, linear_tool,
                angular_tool),
        ),
        payload::<HandForce>(
            "HandForce",
            fields!(HandForce; version, _pad, client_id, seq, time_ns, force_robot_n),
        ),
        payload::<Request>(
            "Request",
            fields!(Request; version, kind, client_id, request_seq, mode, path_index, gains),
        ),
        payload::<Response>(
            "Response",
            fields!(Response; version, accepted, reject_reason, field, operating_state, mode,
                path_index, kind, request_seq, client_id, lease_holder, detail_u64,
                detail_f64, time_ns),
        ),
        payload::<FixtureState>(
            "FixtureState",
            fields!(FixtureState; version, operating_state, seq, time_ns, boot_id,
                backend_time_s, mode, dof, path_index, attempt, solver, solver_error,
                iterations, retries, pair_count, pairs_dropped, forcing_count, safety,
                q_measured, q_setpoint, dq, tip_position_robot_m, tip_orientation_robot_xyzw,
                tip_error_m, dp_desired_robot_m, step_scale, tip_slack_m, min_slack_after_m,
                solve_time_ns, step_time_ns, path, limiter, binding, hold, forcing, timing,
                commands, command_age_ns, measurement_age_ns, records_lost, contacts),
        ),
        part::<RowWire>("RowWire", fields!(RowWire; kind, index)),
        part::<PathWire>(
            "PathWire",
            fields!(PathWire; valid, flags, u, arc_length_m, progress, length_m,
                closest_point_robot_m, tangent_robot, offset_robot_m),
        ),
        part::<LimiterWire>(
            "LimiterWire",
            fields!(LimiterWire; code, mesh, capsule, joint, hold_reason, _pad, value),
        ),
        part::<HoldWire>(
            "HoldWire",
            fields!(HoldWire; code, joint, mesh, solver_error, row, value, lower, upper, amount),
        ),
        part::<ConstraintWire>(
            "ConstraintWire",
            fields!(ConstraintWire; capsule, sub_segment, mesh, triangle, active, _pad,
                p_axis_robot_m, p_surface_robot_m, normal_robot, axis_distance_m, clearance_m,
                slack_m),
        ),
        part::<LoopTimingWire>(
            "LoopTimingWire",
            fields!(LoopTimingWire; period_ns, lateness_ns, compute_ns, overruns,
                worst_lateness_ns, worst_compute_ns, lateness_histogram, compute_histogram),
        ),
        part::<CommandStatusWire>(
            "CommandStatusWire",
            fields!(CommandStatusWire; lease_holder, accepted, rejected, last_reject_reason,
                _pad, last_rejected_client),
        ),
    ]
}

fn json_str(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c => out.push(c),
        }
    }
    out.push('"');
}

/// [`wire_layouts`] as JSON: `[{"name", "type_name", "version", "size", "align",
/// "fields": [{"name", "offset", "size", "type"}]}]` (`null` type name and version for
/// parts).
pub fn wire_layouts_json() -> String {
    use core::fmt::Write;
    let mut out = String::from("[\n");
    let layouts = wire_layouts();
    for (i, t) in layouts.iter().enumerate() {
        out.push_str("  {\"name\": ");
        json_str(&mut out, t.name);
        out.push_str(", \"type_name\": ");
        match t.type_name {
            Some(n) => json_str(&mut out, n),
            None => out.push_str("null"),
        }
        match t.version {
            Some(v) => {
                let _ = write!(out, ", \"version\": {v}");
            }
            None => out.push_str(", \"version\": null"),
        }
        let _ = write!(
            out,
            ", \"size\": {}, \"align\": {}, \"fields\": [",
            t.size, t.align
        );
        for (j, f) in t.fields.iter().enumerate() {
            out.push_str("\n    {\"name\": ");
            json_str(&mut out, f.name);
            let _ = write!(
                out,
                ", \"offset\": {}, \"size\": {}, \"type\": ",
                f.offset, f.size
            );
            json_str(&mut out, &f.ty);
            out.push('}');
            if j + 1 < t.fields.len() {
                out.push(',');
            }
        }
        out.push_str("]}");
        if i + 1 < layouts.len() {
            out.push(',');
        }
        out.push('\n');
    }
    out.push_str("]\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_tile_every_struct_without_implicit_padding() {
        for t in wire_layouts() {
            let mut end = 0;
            for f in &t.fields {
                assert_eq!(f.offset, end, "{}.{}: a gap before it", t.name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{}: trailing padding", t.name);
        }
    }

    #[test]
    fn type_names_lose_their_paths() {
        assert_eq!(short_type_name::<[RowWire; 3]>(), "[RowWire; 3]");
        assert_eq!(short_type_name::<PathWire>(), "PathWire");
        assert_eq!(short_type_name::<[f64; 12]>(), "[f64; 12]");
    }
}
