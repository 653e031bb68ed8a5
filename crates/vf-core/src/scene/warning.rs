//! [`SceneWarning`]: what a scene load found unusual but not impossible.

use std::fmt;

/// What a [`SceneWarning`] is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SceneWarningKind {
    /// A value is possible in the declared unit but unusual for surgical robots (see
    /// the bounds in [`super::checks`]).
    UnusualValue,
    /// The spline strays from the straight segment between two consecutive path
    /// points by more than [`super::PATH_DEVIATION_FRACTION`] of the segment's length.
    PathOffPolyline,
    /// The tool tip, following the spline exactly, would come closer to an anatomy
    /// mesh than that mesh's margin plus the tip's radius.
    PathNearAnatomy,
    /// A warning about the robot model (its URDF), carried into the scene's list.
    Robot,
}

/// A warning of a scene load: the key as written in the scene file, the value (in the
/// file's unit) where there is one, and what is unusual about it.
///
/// `Display` gives one line: `` `key` = value unit: message ``.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneWarning {
    /// What the warning is about.
    pub kind: SceneWarningKind,
    /// The key as written in the scene file (`tool.capsules[0].radius`,
    /// `path.points[3]`, `path.file line 5`, `robot.urdf`).
    pub field: String,
    /// The value the warning is about, in the file's unit (`unit`); `None` when the
    /// warning is not about one number.
    pub value: Option<f64>,
    /// Unit of `value` as written (`"mm"`, `"m"`; empty when unitless or no value).
    pub unit: String,
    /// What is unusual, with the bounds or the numbers that make it so.
    pub message: String,
}

impl SceneWarning {
    /// A warning of any kind, for example a robot model's load warning folded into a
    /// scene's list: `SceneWarning::new(SceneWarningKind::Robot, "robot.urdf", None,
    /// "", w.to_string())`.
    pub fn new(
        kind: SceneWarningKind,
        field: impl Into<String>,
        value: Option<f64>,
        unit: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            kind,
            field: field.into(),
            value,
            unit: unit.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for SceneWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}`", self.field)?;
        if let Some(v) = self.value {
            write!(f, " = {}", with_unit(v, &self.unit))?;
        }
        write!(f, ": {}", self.message)
    }
}

/// A number for messages: four significant digits without trailing zeros, scientific
/// notation outside `1e-4 ..= 1e6`; NaN and infinities as Rust prints them.
pub(crate) fn num(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-4..1e6).contains(&a) {
        return format!("{v:.3e}");
    }
    let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

/// `num(v)` followed by the unit, if any.
pub(crate) fn with_unit(v: f64, unit: &str) -> String {
    if unit.is_empty() {
        num(v)
    } else {
        format!("{} {unit}", num(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(num(1.0), "1");
        assert_eq!(num(0.1), "0.1");
        assert_eq!(num(3.17272727), "3.173");
        assert_eq!(num(1234.5678), "1235");
        assert_eq!(num(0.00012346), "0.0001235");
        assert_eq!(num(1e-9), "1.000e-9");
        assert_eq!(num(f64::NAN), "NaN");
        assert_eq!(with_unit(40.0, "m"), "40 m");
    }

    #[test]
    fn display_names_the_field_value_and_unit() {
        let w = SceneWarning::new(
            SceneWarningKind::UnusualValue,
            "tool.capsules[0].radius",
            Some(15.0),
            "mm",
            "unusual",
        );
        assert_eq!(w.to_string(), "`tool.capsules[0].radius` = 15 mm: unusual");
        let w = SceneWarning::new(SceneWarningKind::Robot, "robot.urdf", None, "", "x");
        assert_eq!(w.to_string(), "`robot.urdf`: x");
    }
}
