//! Service names: one prefix per robot (default `vf/<robot_name>/`), the CRTK names
//! after it, and the validation of both.

use super::IpcError;

/// The root of the default prefixes.
pub const DEFAULT_PREFIX_ROOT: &str = "vf/";

/// `measured_js`: [`crate::wire::JointState`], daemon -> clients.
pub const MEASURED_JS: &str = "measured_js";
/// `setpoint_js`: [`crate::wire::JointState`], daemon -> clients.
pub const SETPOINT_JS: &str = "setpoint_js";
/// `measured_cp`: [`crate::wire::CartesianPose`], daemon -> clients.
pub const MEASURED_CP: &str = "measured_cp";
/// `operating_state`: [`crate::wire::OperatingStateMsg`], daemon -> clients.
pub const OPERATING_STATE: &str = "operating_state";
/// `state`: [`crate::wire::FixtureState`], daemon -> clients.
pub const STATE: &str = "state";
/// `state_event`: event, notified after each published `state`.
pub const STATE_EVENT: &str = "state_event";
/// `servo_cf`: [`crate::wire::ForceCommand`], clients -> daemon.
pub const SERVO_CF: &str = "servo_cf";
/// `servo_cv`: [`crate::wire::VelocityCommand`], clients -> daemon.
pub const SERVO_CV: &str = "servo_cv";
/// `sim/hand_force`: [`crate::wire::HandForce`], clients -> daemon (simulation only).
pub const SIM_HAND_FORCE: &str = "sim/hand_force";
/// `control`: request-response [`crate::wire::Request`] -> [`crate::wire::Response`].
pub const CONTROL: &str = "control";
/// `daemon`: event service the daemon creates exclusively (its presence).
pub const DAEMON: &str = "daemon";

/// Every service suffix.
pub const ALL_SUFFIXES: [&str; 11] = [
    MEASURED_JS,
    SETPOINT_JS,
    MEASURED_CP,
    OPERATING_STATE,
    STATE,
    STATE_EVENT,
    SERVO_CF,
    SERVO_CV,
    SIM_HAND_FORCE,
    CONTROL,
    DAEMON,
];

/// iceoryx2's longest service name (`MAX_SERVICE_NAME_LENGTH`).
const MAX_SERVICE_NAME_LEN: usize = 255;

const fn longest_suffix() -> usize {
    let mut i = 0;
    let mut n = 0;
    while i < ALL_SUFFIXES.len() {
        if ALL_SUFFIXES[i].len() > n {
            n = ALL_SUFFIXES[i].len();
        }
        i += 1;
    }
    n
}

/// The longest valid prefix, bytes (so that every full name fits iceoryx2's limit).
pub const MAX_PREFIX_LEN: usize = MAX_SERVICE_NAME_LEN - longest_suffix();

fn allowed(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')
}

/// Checks a prefix: `seg/` or `seg/seg/...`, each segment non-empty of ASCII letters,
/// digits, `_`, `-`, `.` (and not `.` or `..`), at most [`MAX_PREFIX_LEN`] bytes.
pub fn validate_prefix(prefix: &str) -> Result<(), IpcError> {
    let bad = |reason: &'static str| IpcError::InvalidPrefix {
        prefix: prefix.to_owned(),
        reason,
    };
    if prefix.is_empty() {
        return Err(bad("it is empty"));
    }
    if prefix.len() > MAX_PREFIX_LEN {
        return Err(bad(
            "it is too long (the longest service name must fit iceoryx2's 255 bytes)",
        ));
    }
    let Some(body) = prefix.strip_suffix('/') else {
        return Err(bad("it must end with '/'"));
    };
    for segment in body.split('/') {
        if segment.is_empty() {
            return Err(bad(
                "a segment is empty (a leading '/' or '//' inside the prefix)",
            ));
        }
        if segment == "." || segment == ".." {
            return Err(bad("a segment is '.' or '..'"));
        }
        if !segment.chars().all(allowed) {
            return Err(bad(
                "only ASCII letters, digits, '_', '-', '.' and '/' between segments are allowed",
            ));
        }
    }
    Ok(())
}

/// The default prefix of a robot: `vf/<robot_name>/`. The name must be one valid
/// segment (ASCII letters, digits, `_`, `-`, `.`).
pub fn default_prefix(robot_name: &str) -> Result<String, IpcError> {
    if robot_name.is_empty() || robot_name.contains('/') {
        return Err(IpcError::InvalidPrefix {
            prefix: format!("{DEFAULT_PREFIX_ROOT}{robot_name}/"),
            reason: "the robot name must be one non-empty segment (no '/')",
        });
    }
    let prefix = format!("{DEFAULT_PREFIX_ROOT}{robot_name}/");
    validate_prefix(&prefix)?;
    Ok(prefix)
}

/// The full names of every service of one prefix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    /// The prefix (ends with `/`).
    pub prefix: String,
    /// `<prefix>measured_js`.
    pub measured_js: String,
    /// `<prefix>setpoint_js`.
    pub setpoint_js: String,
    /// `<prefix>measured_cp`.
    pub measured_cp: String,
    /// `<prefix>operating_state`.
    pub operating_state: String,
    /// `<prefix>state`.
    pub state: String,
    /// `<prefix>state_event`.
    pub state_event: String,
    /// `<prefix>servo_cf`.
    pub servo_cf: String,
    /// `<prefix>servo_cv`.
    pub servo_cv: String,
    /// `<prefix>sim/hand_force`.
    pub sim_hand_force: String,
    /// `<prefix>control`.
    pub control: String,
    /// `<prefix>daemon`.
    pub daemon: String,
}

impl ServiceNames {
    /// The names of `prefix` (validated with [`validate_prefix`]).
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        validate_prefix(prefix)?;
        let n = |suffix: &str| format!("{prefix}{suffix}");
        Ok(Self {
            prefix: prefix.to_owned(),
            measured_js: n(MEASURED_JS),
            setpoint_js: n(SETPOINT_JS),
            measured_cp: n(MEASURED_CP),
            operating_state: n(OPERATING_STATE),
            state: n(STATE),
            state_event: n(STATE_EVENT),
            servo_cf: n(SERVO_CF),
            servo_cv: n(SERVO_CV),
            sim_hand_force: n(SIM_HAND_FORCE),
            control: n(CONTROL),
            daemon: n(DAEMON),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_are_checked() {
        assert!(validate_prefix("vf/trident/").is_ok());
        assert!(validate_prefix("vf/test-12-3/").is_ok());
        assert!(validate_prefix("a/").is_ok());
        for bad in [
            "",
            "vf/trident",
            "/vf/",
            "vf//x/",
            "vf/../",
            "vf/a b/",
            "iox2://x/",
            "vf/é/",
        ] {
            assert!(
                matches!(validate_prefix(bad), Err(IpcError::InvalidPrefix { .. })),
                "{bad:?}"
            );
        }
        let long = format!("{}/", "a".repeat(MAX_PREFIX_LEN));
        assert!(validate_prefix(&long).is_err());
        let fits = format!("{}/", "a".repeat(MAX_PREFIX_LEN - 1));
        assert!(validate_prefix(&fits).is_ok());
    }

    #[test]
    fn names_follow_the_prefix() {
        assert_eq!(default_prefix("trident").unwrap(), "vf/trident/");
        assert!(default_prefix("a/b").is_err());
        assert!(default_prefix("").is_err());
        let n = ServiceNames::new("vf/r/").unwrap();
        assert_eq!(n.state, "vf/r/state");
        assert_eq!(n.sim_hand_force, "vf/r/sim/hand_force");
        assert_eq!(n.daemon, "vf/r/daemon");
        assert!(n.control.len() <= MAX_SERVICE_NAME_LEN);
    }
}
