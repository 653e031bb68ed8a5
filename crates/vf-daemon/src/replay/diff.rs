//! Comparing a replayed [`FixtureState`] with the recorded one, bit for bit, and naming
//! the first field that differs (`contacts[3].slack_m`, `dq[2]`), from the wire
//! layout tables ([`crate::wire::layout`]).

use crate::record::bytes_of;
use crate::wire::FixtureState;
use crate::wire::layout::{TypeLayout, wire_layouts};

/// Fields of the state that are not the controller's outputs but the live run's
/// clock and bookkeeping: they are not compared.
///
/// * `boot_id` is set when publishing (the recording holds 0);
/// * `solve_time_ns`, `step_time_ns`, `timing`: measured durations and counters of
///   the live machine;
/// * `command_age_ns`, `measurement_age_ns`: ages against the live clock (the
///   decisions they led to are recorded and replayed);
/// * `records_lost`: the live ring's counter.
pub const NOT_COMPARED: [&str; 7] = [
    "boot_id",
    "solve_time_ns",
    "step_time_ns",
    "timing",
    "command_age_ns",
    "measurement_age_ns",
    "records_lost",
];

/// The first field that differs between two records.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldDifference {
    /// The field's path (`contacts[3].slack_m`).
    pub field: String,
    /// The recorded value, as text (floats in full precision, with their bits).
    pub recorded: String,
    /// The replayed value.
    pub replayed: String,
}

/// The byte layouts the comparison walks (built once).
pub struct StateDiffer {
    layouts: Vec<TypeLayout>,
}

impl Default for StateDiffer {
    fn default() -> Self {
        Self::new()
    }
}

/// `[T; N]` → (`T`, `N`); anything else → `None`.
fn array_of(ty: &str) -> Option<(&str, usize)> {
    let inner = ty.strip_prefix('[')?.strip_suffix(']')?;
    let (t, n) = inner.rsplit_once(';')?;
    Some((t.trim(), n.trim().parse().ok()?))
}

fn scalar_text(ty: &str, b: &[u8]) -> String {
    let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
    match (ty, b.len()) {
        ("f64", 8) => {
            let bits = u64_of(b);
            format!("{:?} (bits {bits:016x})", f64::from_bits(bits))
        }
        ("i64", 8) => format!("{}", u64_of(b) as i64),
        (_, 8) => format!("{}", u64_of(b)),
        (_, 4) => format!("{}", u32::from_le_bytes(b.try_into().unwrap_or([0; 4]))),
        _ => format!("{b:02x?}"),
    }
}

impl StateDiffer {
    /// The differ.
    pub fn new() -> Self {
        Self {
            layouts: wire_layouts(),
        }
    }

    fn layout(&self, name: &str) -> Option<&TypeLayout> {
        self.layouts.iter().find(|l| l.name == name)
    }

    /// The first compared field (in layout order) whose bits differ, if any.
    pub fn first_difference(
        &self,
        recorded: &FixtureState,
        replayed: &FixtureState,
    ) -> Option<FieldDifference> {
        let (a, b) = (bytes_of(recorded), bytes_of(replayed));
        if a == b {
            return None;
        }
        let top = self.layout("FixtureState")?;
        for f in &top.fields {
            if NOT_COMPARED.contains(&f.name) {
                continue;
            }
            let range = f.offset..f.offset + f.size;
            if a[range.clone()] != b[range] {
                return Some(self.name_within(&f.ty, f.name.to_owned(), f.offset, a, b));
            }
        }
        None
    }

    /// Descends into the field of type `ty` at `offset` to its first differing scalar.
    fn name_within(
        &self,
        ty: &str,
        path: String,
        offset: usize,
        a: &[u8],
        b: &[u8],
    ) -> FieldDifference {
        if let Some((elem, n)) = array_of(ty) {
            let size = self
                .layout(elem)
                .map_or_else(|| scalar_size(elem), |l| l.size);
            for i in 0..n {
                let o = offset + i * size;
                if a[o..o + size] != b[o..o + size] {
                    return self.name_within(elem, format!("{path}[{i}]"), o, a, b);
                }
            }
        } else if let Some(part) = self.layout(ty) {
            for f in &part.fields {
                let o = offset + f.offset;
                if a[o..o + f.size] != b[o..o + f.size] {
                    return self.name_within(&f.ty, format!("{path}.{}", f.name), o, a, b);
                }
            }
        }
        let size = scalar_size(ty);
        FieldDifference {
            field: path,
            recorded: scalar_text(ty, &a[offset..offset + size]),
            replayed: scalar_text(ty, &b[offset..offset + size]),
        }
    }
}

fn scalar_size(ty: &str) -> usize {
    match ty {
        "u32" | "i32" | "f32" => 4,
        _ => 8,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_states_have_no_difference_and_clock_fields_are_ignored() {
        let d = StateDiffer::new();
        let a = FixtureState::zeroed();
        let mut b = a;
        assert_eq!(d.first_difference(&a, &b), None);
        b.timing.compute_ns = 123;
        b.solve_time_ns = 5;
        b.command_age_ns = 9;
        assert_eq!(d.first_difference(&a, &b), None);
    }

    #[test]
    fn a_flipped_bit_is_named_down_to_the_element() {
        let d = StateDiffer::new();
        let a = FixtureState::zeroed();
        let mut b = a;
        b.contacts[3].slack_m = f64::from_bits(1);
        let diff = d.first_difference(&a, &b).unwrap();
        assert_eq!(diff.field, "contacts[3].slack_m");
        assert!(diff.replayed.contains("0000000000000001"), "{diff:?}");
        let mut c = a;
        c.dq[2] = -0.0;
        assert_eq!(d.first_difference(&a, &c).unwrap().field, "dq[2]");
        let mut e = a;
        e.path.closest_point_robot_m[1] = 1e-3;
        assert_eq!(
            d.first_difference(&a, &e).unwrap().field,
            "path.closest_point_robot_m[1]"
        );
        let mut g = a;
        g.iterations = 7;
        let diff = d.first_difference(&a, &g).unwrap();
        assert_eq!(
            (diff.field.as_str(), diff.replayed.as_str()),
            ("iterations", "7")
        );
    }
}
