//! Plausibility of a scene's lengths against its declared unit, and the uniqueness of
//! names.
//!
//! A scene file declares one length unit (`unit = "mm"` or `"m"`). A file written in
//! millimetres but declared in metres (or the reverse) parses, converts and builds
//! without complaint: every length is 1000 times off. The bounds here catch that. Each
//! quantity has an *accepted* range, outside which the value is impossible for any
//! surgical robot in the declared unit (an error), and a *usual* range, outside which
//! it is possible but unusual (a [`SceneWarning`]). The bounds are for surgical robots
//! in general (microsurgery to abdominal surgery), not for one phantom; every bound's
//! reason is in its constant's documentation.
//!
//! A unit mix-up moves every length by a factor of 1000. For the tool radius that
//! always leaves the accepted range (its usual range spans a factor of 100, its
//! accepted range less than 1000 times further either way), so every mixed-up scene
//! fails at its first capsule; the other ranges are wider and catch what is wrong on
//! its own (a 40 m path, a 1 m margin).

use super::SettingsFieldError;
use super::file::LengthUnit;
use super::warning::{SceneWarning, SceneWarningKind, num};

/// Accepted and usual ranges of one length, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlausibleRange {
    /// What the length is, for messages (`"tool radius"`).
    pub what: &'static str,
    /// Below this the value is impossible (an error), m.
    pub error_below_m: f64,
    /// Below this the value is unusual (a warning), m.
    pub warn_below_m: f64,
    /// Above this the value is unusual (a warning), m.
    pub warn_above_m: f64,
    /// Above this the value is impossible (an error), m.
    pub error_above_m: f64,
}

/// Radius of a tool capsule.
///
/// * Usual 0.1 mm to 10 mm: the thinnest instruments robots steer (retinal
///   micro-cannulas, needles) are about 0.2 mm across; the thickest shafts taken close
///   to anatomy (laparoscopic instruments, endoscopes, the 12-15 mm trocar sizes) are
///   about 20 mm across.
/// * Accepted 0.02 mm to 50 mm: 40 µm across is below any instrument (a human hair is
///   about 70 µm); 100 mm across is larger than any instrument and than the distal
///   links a scene may model as capsules. A 1 mm radius written in metres (1 m) or
///   metres written in millimetres (1 µm) falls outside.
pub const TOOL_RADIUS: PlausibleRange = PlausibleRange {
    what: "tool radius",
    error_below_m: 2e-5,
    warn_below_m: 1e-4,
    warn_above_m: 0.01,
    error_above_m: 0.05,
};

/// Safety margin of an anatomy mesh.
///
/// * Usual 0.1 mm to 30 mm: a margin is what absorbs the registration and tracking
///   errors (fractions of a millimetre at best) and the surgeon's safety distance; it
///   is millimetres in ENT, neuro and spine surgery and up to a few centimetres around
///   critical organs in abdominal surgery. Zero is accepted (the tool may touch) but
///   warned about: no registration error is then absorbed.
/// * Accepted up to 200 mm: a clearance of 20 cm keeps the tool away from anything it
///   could operate on (larger than a head, or the insufflated abdomen's height). A
///   1 mm margin written in a metre file (1 m) falls outside.
pub const MARGIN: PlausibleRange = PlausibleRange {
    what: "safety margin",
    error_below_m: 0.0,
    warn_below_m: 1e-4,
    warn_above_m: 0.03,
    error_above_m: 0.2,
};

/// Length of the reference path (the polyline of its points, as written).
///
/// * Usual 1 mm to 500 mm: a guided motion is from millimetres (a microsurgical
///   approach, an insertion) to the length of a body cavity (an endonasal approach is
///   40-100 mm, a colon or vessel segment at most some decimetres).
/// * Accepted 0.1 mm to 2 m: below 0.1 mm a path is finer than the CT or MRI it is
///   designed on resolves (0.3-1 mm voxels); above 2 m it is longer than a patient
///   and than any surgical robot's reach. A 40 mm path written in a metre file (40 m)
///   or metres in a millimetre file (0.04 mm) falls outside.
pub const PATH_LENGTH: PlausibleRange = PlausibleRange {
    what: "path length",
    error_below_m: 1e-4,
    warn_below_m: 1e-3,
    warn_above_m: 0.5,
    error_above_m: 2.0,
};

/// Distance from the robot base (the robot frame's origin, placed by the
/// registration) to the nearest point of the anatomy.
///
/// * Usual up to 2 m: surgical arms reach about 1 m and stand beside the table; a base
///   may be an RCM mechanism at the entry point (0 m) or a ceiling or cart mount some
///   way off.
/// * Accepted up to 5 m: an operating room is about 6-7 m across; no robot's base is
///   further than that from the patient it works on. A registration written in the
///   wrong unit puts the anatomy hundreds of metres (or a thousandth of the distance)
///   away.
pub const BASE_TO_ANATOMY: PlausibleRange = PlausibleRange {
    what: "distance from the robot base to the anatomy",
    error_below_m: 0.0,
    warn_below_m: 0.0,
    warn_above_m: 2.0,
    error_above_m: 5.0,
};

impl PlausibleRange {
    /// Checks `value_m` (metres), written as `written` in `unit` under the key `field`:
    /// an error outside the accepted range, a warning outside the usual one.
    /// Non-finite values are left to the caller's own checks (they are not lengths).
    pub(super) fn check(
        &self,
        field: &str,
        written: f64,
        unit: LengthUnit,
    ) -> Result<Option<SceneWarning>, SettingsFieldError> {
        let value_m = written * unit.to_metres();
        if !value_m.is_finite() {
            return Ok(None);
        }
        let mm = |v: f64| format!("{} mm", num(v * 1e3));
        let ranges = format!(
            "accepted {} to {}, usual {} to {}",
            mm(self.error_below_m),
            mm(self.error_above_m),
            mm(self.warn_below_m),
            mm(self.warn_above_m)
        );
        if value_m < self.error_below_m || value_m > self.error_above_m {
            return Err(SettingsFieldError::new(
                field,
                written,
                format!(
                    "a {} of {} is impossible for a surgical robot ({ranges}); is `unit = \"{}\"` the unit the file is written in?",
                    self.what,
                    mm(value_m),
                    unit.symbol()
                ),
            )
            .with_unit(unit.symbol()));
        }
        if value_m < self.warn_below_m || value_m > self.warn_above_m {
            return Ok(Some(SceneWarning::new(
                SceneWarningKind::UnusualValue,
                field,
                Some(written),
                unit.symbol(),
                format!(
                    "a {} of {} is unusual for a surgical robot ({ranges})",
                    self.what,
                    mm(value_m)
                ),
            )));
        }
        Ok(None)
    }
}

/// Checks that no two names in `names` are equal; the error names the later entry
/// (`{list}[j].name`) and the earlier one.
pub(super) fn unique_names<'a>(
    list: &str,
    names: impl IntoIterator<Item = &'a str>,
) -> Result<(), SettingsFieldError> {
    let mut seen: Vec<&str> = Vec::new();
    for (j, name) in names.into_iter().enumerate() {
        if let Some(i) = seen.iter().position(|n| *n == name) {
            return Err(SettingsFieldError::without_value(
                format!("{list}[{j}].name"),
                format!(
                    "\"{name}\" is also the name of {list}[{i}]; names must be unique (reports, warnings and pairs refer to them by name)"
                ),
            ));
        }
        seen.push(name);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_ordered_and_a_factor_1000_leaves_the_accepted_range() {
        for r in [TOOL_RADIUS, MARGIN, PATH_LENGTH, BASE_TO_ANATOMY] {
            assert!(r.error_below_m <= r.warn_below_m, "{}", r.what);
            assert!(r.warn_below_m < r.warn_above_m, "{}", r.what);
            assert!(r.warn_above_m < r.error_above_m, "{}", r.what);
        }
        // Every usual tool radius, scaled by 1000 either way, is an error.
        let r = TOOL_RADIUS;
        assert!(r.warn_below_m * 1e3 > r.error_above_m);
        assert!(r.warn_above_m * 1e-3 < r.error_below_m);
    }

    #[test]
    fn check_errors_warns_or_accepts() {
        let mm = LengthUnit::Millimetre;
        let e = TOOL_RADIUS
            .check("tool.capsules[0].radius", 1.0, LengthUnit::Metre)
            .unwrap_err();
        assert_eq!(e.field, "tool.capsules[0].radius");
        assert_eq!(e.value, Some(1.0));
        assert_eq!(e.unit, "m");
        assert!(e.reason.contains("1000 mm"), "{e}");
        let w = TOOL_RADIUS.check("r", 15.0, mm).unwrap().unwrap();
        assert_eq!(w.kind, SceneWarningKind::UnusualValue);
        assert_eq!(w.value, Some(15.0));
        assert!(TOOL_RADIUS.check("r", 1.0, mm).unwrap().is_none());
    }

    #[test]
    fn duplicate_names_name_both_entries() {
        let e = unique_names("anatomy", ["bone", "nerve", "bone"]).unwrap_err();
        assert_eq!(e.field, "anatomy[2].name");
        assert!(e.reason.contains("anatomy[0]"), "{e}");
        assert!(unique_names("anatomy", ["a", "b"]).is_ok());
    }
}
