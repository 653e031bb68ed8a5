//! Joint limits: a joint's URDF `<limit>` merged with its override, validated, with the
//! warnings of unusable velocity and effort limits.

use super::error::{LimitField, OptionTable, RobotLoadWarning, UrdfLoadError};
use super::load::JointLimitOverride;
use super::model::{JointInfo, JointKind};

/// The `<limit>` as urdf-rs reports an absent element.
fn is_default_limit(l: &urdf_rs::JointLimit) -> bool {
    *l == urdf_rs::JointLimit::default()
}

/// A limit value and whether it came from the override (else from the URDF).
#[derive(Clone, Copy)]
struct Sourced {
    value: f64,
    from_option: bool,
}

/// The URDF's value of one attribute: `None` when the element is absent or (URDF 1.2)
/// the attribute is omitted (urdf-rs then reports `±inf`).
fn urdf_value(present: bool, v: f64, omitted: f64) -> Option<f64> {
    (present && v != omitted).then_some(v)
}

/// The override's value if it gives one, else the URDF's.
fn pick(over: Option<f64>, urdf: Option<f64>) -> Option<Sourced> {
    match over {
        Some(value) => Some(Sourced {
            value,
            from_option: true,
        }),
        None => urdf.map(|value| Sourced {
            value,
            from_option: false,
        }),
    }
}

/// Builds the error for a bad value, blaming the override or the URDF.
struct Blame<'a> {
    file: &'a str,
    joint: &'a str,
}

impl Blame<'_> {
    fn urdf(&self, field: &'static str, value: f64, reason: &'static str) -> UrdfLoadError {
        UrdfLoadError::InvalidValue {
            file: self.file.to_string(),
            joint: self.joint.to_string(),
            field,
            value,
            reason,
        }
    }

    fn option(&self, field: &'static str, value: f64, reason: impl Into<String>) -> UrdfLoadError {
        UrdfLoadError::BadOption {
            file: self.file.to_string(),
            table: OptionTable::JointLimits,
            joint: self.joint.to_string(),
            field: Some(field),
            value,
            reason: reason.into(),
        }
    }

    /// `field` is the override's name (`"lower"`); the URDF's is `"limit lower"`.
    fn value(
        &self,
        s: Sourced,
        field: &'static str,
        urdf_field: &'static str,
        reason: &'static str,
    ) -> UrdfLoadError {
        if s.from_option {
            self.option(field, s.value, reason)
        } else {
            self.urdf(urdf_field, s.value, reason)
        }
    }
}

/// Checks the override's own values: finite, rates and efforts positive, no position
/// limits for a continuous joint.
fn check_override(
    blame: &Blame<'_>,
    kind: JointKind,
    o: &JointLimitOverride,
) -> Result<(), UrdfLoadError> {
    for (field, v) in [("lower", o.lower), ("upper", o.upper)] {
        if let Some(v) = v {
            if kind == JointKind::Continuous {
                return Err(blame.option(field, v, "a continuous joint has no position limits"));
            }
            if !v.is_finite() {
                return Err(blame.option(field, v, "must be finite"));
            }
        }
    }
    for (field, v) in [("velocity", o.velocity), ("effort", o.effort)] {
        if let Some(v) = v
            && !(v.is_finite() && v > 0.0)
        {
            return Err(blame.option(field, v, "must be finite and > 0"));
        }
    }
    Ok(())
}

/// A velocity or effort limit: validated (not NaN, not negative), stored as found
/// (`+inf` when not given), with a warning when it is 0 or not given.
fn rate_limit(
    blame: &Blame<'_>,
    value: Option<Sourced>,
    field: LimitField,
    warnings: &mut Vec<RobotLoadWarning>,
) -> Result<f64, UrdfLoadError> {
    let (name, urdf_field) = match field {
        LimitField::Velocity => ("velocity", "limit velocity"),
        LimitField::Effort => ("effort", "limit effort"),
    };
    let warn = |value| RobotLoadWarning::UnusableLimit {
        file: blame.file.to_string(),
        joint: blame.joint.to_string(),
        field,
        value,
    };
    match value {
        None => {
            warnings.push(warn(None));
            Ok(f64::INFINITY)
        }
        Some(s) if s.value.is_nan() => Err(blame.value(s, name, urdf_field, "is not finite")),
        Some(s) if s.value < 0.0 => Err(blame.value(s, name, urdf_field, "is negative")),
        Some(s) => {
            if s.value == 0.0 {
                warnings.push(warn(Some(0.0)));
            }
            Ok(s.value)
        }
    }
}

/// The limits of an independent joint (an entry of `q`): the URDF's `<limit>` with the
/// override's fields replacing it, validated.
///
/// Position limits of revolute and prismatic joints are required (finite, `lower <=
/// upper`); velocity and effort limits that are 0 or not given are stored as found with
/// a warning; negative or NaN values are errors. Errors blame the override when the
/// value came from it.
pub(super) fn joint_info(
    file: &str,
    j: &urdf_rs::Joint,
    kind: JointKind,
    over: Option<&JointLimitOverride>,
    warnings: &mut Vec<RobotLoadWarning>,
) -> Result<JointInfo, UrdfLoadError> {
    let blame = Blame {
        file,
        joint: &j.name,
    };
    let none = JointLimitOverride::default();
    let o = over.unwrap_or(&none);
    check_override(&blame, kind, o)?;
    let l = &j.limit;
    let present = !is_default_limit(l);
    let (lower, upper) = match kind {
        JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
        JointKind::Revolute | JointKind::Prismatic => {
            let lower = pick(o.lower, urdf_value(present, l.lower, f64::NEG_INFINITY));
            let upper = pick(o.upper, urdf_value(present, l.upper, f64::INFINITY));
            position_limits(file, &blame, present, lower, upper)?
        }
    };
    let velocity = rate_limit(
        &blame,
        pick(o.velocity, urdf_value(present, l.velocity, f64::INFINITY)),
        LimitField::Velocity,
        warnings,
    )?;
    let effort = rate_limit(
        &blame,
        pick(o.effort, urdf_value(present, l.effort, f64::INFINITY)),
        LimitField::Effort,
        warnings,
    )?;
    Ok(JointInfo {
        name: j.name.clone(),
        kind,
        lower,
        upper,
        velocity_limit: velocity,
        effort_limit: effort,
    })
}

/// Required, finite, ordered position limits of an independent revolute or prismatic
/// joint.
fn position_limits(
    file: &str,
    blame: &Blame<'_>,
    present: bool,
    lower: Option<Sourced>,
    upper: Option<Sourced>,
) -> Result<(f64, f64), UrdfLoadError> {
    let missing = |field| UrdfLoadError::MissingLimit {
        file: file.to_string(),
        joint: blame.joint.to_string(),
        field,
    };
    let (lower, upper) = match (lower, upper) {
        (None, None) if !present => return Err(missing("limit")),
        (None, _) => return Err(missing("limit lower")),
        (_, None) => return Err(missing("limit upper")),
        (Some(lo), Some(hi)) => (lo, hi),
    };
    for (s, field, urdf_field) in [
        (lower, "lower", "limit lower"),
        (upper, "upper", "limit upper"),
    ] {
        if !s.value.is_finite() {
            return Err(blame.value(s, field, urdf_field, "is not finite"));
        }
    }
    if lower.value > upper.value {
        return Err(if lower.from_option {
            blame.option(
                "lower",
                lower.value,
                format!("is greater than the upper limit {}", upper.value),
            )
        } else if upper.from_option {
            blame.option(
                "upper",
                upper.value,
                format!("is less than the lower limit {}", lower.value),
            )
        } else {
            blame.urdf("limit lower", lower.value, "is greater than limit upper")
        });
    }
    Ok((lower.value, upper.value))
}

/// Position limits of an independent joint off the path (used to clamp its held
/// value): `±inf` for continuous joints and for a missing `<limit>` or attribute;
/// otherwise not NaN and `lower <= upper`.
pub(super) fn off_path_position_limits(
    file: &str,
    j: &urdf_rs::Joint,
    kind: JointKind,
) -> Result<(f64, f64), UrdfLoadError> {
    let l = &j.limit;
    if kind == JointKind::Continuous || is_default_limit(l) {
        return Ok((f64::NEG_INFINITY, f64::INFINITY));
    }
    let blame = Blame {
        file,
        joint: &j.name,
    };
    if l.lower.is_nan() {
        return Err(blame.urdf("limit lower", l.lower, "is not finite"));
    }
    if l.upper.is_nan() {
        return Err(blame.urdf("limit upper", l.upper, "is not finite"));
    }
    if l.lower > l.upper {
        return Err(blame.urdf("limit lower", l.lower, "is greater than limit upper"));
    }
    Ok((l.lower, l.upper))
}
