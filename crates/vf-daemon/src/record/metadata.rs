//! The recording's metadata records: the run's settings ([`RUN_METADATA`]) and the
//! controller's scene as the run built it ([`SCENE_METADATA`]), and their reading
//! back ([`RecordedRun`]) for the replay.
//!
//! # Decisions
//!
//! * **Settings in the command line's words.** `mode = "hands-on"`, `qp_backend =
//!   "clarabel"`, `robot = "sim"`: what `vfd run` accepts, so a user can read and
//!   repeat a run from its file.
//! * **The registration as bits.** The simulated registration (seeded) decides where
//!   the anatomy sits for the controller; its result `T_robot_ct` is written as the
//!   hexadecimal bits of its seven numbers, so that the replay can check that it
//!   rebuilt the very same scene, not one within a rounding of it.

use std::collections::BTreeMap;

use vf_core::controller::QpBackend;
use vf_core::scene::Scene;

use crate::daemon::{
    BackendKind, DaemonConfig, ForceSource, Mode, qp_backend_from_word, qp_backend_word,
};

use super::cycle::CYCLE_INPUT_VERSION;

/// Name of the run's metadata record.
pub const RUN_METADATA: &str = "vfd";
/// Name of the scene's metadata record.
pub const SCENE_METADATA: &str = "vfd.scene";

/// The run's settings and versions.
pub fn run_metadata(config: &DaemonConfig, prefix: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_owned(), v);
    };
    put("vfd_version", env!("CARGO_PKG_VERSION").into());
    put("cycle_input_version", CYCLE_INPUT_VERSION.to_string());
    put(
        "fixture_state_version",
        crate::wire::FIXTURE_STATE_VERSION.to_string(),
    );
    put("scene", config.scene.display().to_string());
    // f64's Display is the shortest string that reads back to the same bits.
    put("rate_hz", config.rate_hz.to_string());
    put("mode", config.mode.word().into());
    put("force_source", config.force_source.word().into());
    put("qp_backend", qp_backend_word(config.qp_backend).into());
    put("robot", config.backend.word().into());
    put("seed", config.seed.to_string());
    put("prefix", prefix.to_owned());
    m
}

/// `T_robot_ct`'s seven numbers: translation (m) then the quaternion (i, j, k, w).
fn registration_numbers(scene: &Scene) -> [f64; 7] {
    let t = scene.t_robot_ct.translation.vector;
    let q = scene.t_robot_ct.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// The controller's scene as the run built it (after the simulated registration).
pub fn scene_metadata(scene: &Scene) -> BTreeMap<String, String> {
    let n = registration_numbers(scene);
    let mut m = BTreeMap::new();
    m.insert("name".into(), scene.name.clone());
    m.insert(
        "t_robot_ct_bits".into(),
        n.iter()
            .map(|x| format!("{:016x}", x.to_bits()))
            .collect::<Vec<_>>()
            .join(","),
    );
    m.insert(
        "t_robot_ct".into(),
        format!(
            "translation_m [{}, {}, {}] quaternion_ijkw [{}, {}, {}, {}]",
            n[0], n[1], n[2], n[3], n[4], n[5], n[6]
        ),
    );
    m.insert(
        "meshes".into(),
        scene
            .anatomy
            .iter()
            .map(|a| format!("{}:{}", a.name(), a.triangle_count()))
            .collect::<Vec<_>>()
            .join(","),
    );
    m
}

/// A metadata value is missing or does not parse.
#[derive(Debug, thiserror::Error)]
#[error("metadata {record}.{key}: {message}")]
pub struct MetadataError {
    /// The record (`vfd`, `vfd.scene`).
    pub record: &'static str,
    /// The key.
    pub key: &'static str,
    /// What is wrong.
    pub message: String,
}

/// What a replay needs of the run's settings, read from the metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedRun {
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// The mode the run started in.
    pub mode: Mode,
    /// The hands-on force source.
    pub force_source: ForceSource,
    /// The QP backend.
    pub qp_backend: QpBackend,
    /// The robot backend the run drove.
    pub robot: BackendKind,
    /// The simulated registration's seed.
    pub seed: u64,
    /// The vfd version that recorded.
    pub vfd_version: String,
}

impl RecordedRun {
    /// From the `vfd` metadata record.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, MetadataError> {
        // A key's value read by `parse` (a number, or the command line's word).
        fn entry<T>(
            m: &BTreeMap<String, String>,
            key: &'static str,
            parse: fn(&str) -> Option<T>,
        ) -> Result<T, MetadataError> {
            let v = m.get(key).map(String::as_str).ok_or(MetadataError {
                record: RUN_METADATA,
                key,
                message: "missing".into(),
            })?;
            parse(v).ok_or_else(|| MetadataError {
                record: RUN_METADATA,
                key,
                message: format!("'{v}' is not a value this vfd reads"),
            })
        }
        Ok(Self {
            rate_hz: entry(m, "rate_hz", |v| v.parse().ok())?,
            mode: entry(m, "mode", Mode::from_word)?,
            force_source: entry(m, "force_source", ForceSource::from_word)?,
            qp_backend: entry(m, "qp_backend", qp_backend_from_word)?,
            robot: entry(m, "robot", BackendKind::from_word)?,
            seed: entry(m, "seed", |v| v.parse().ok())?,
            vfd_version: entry(m, "vfd_version", |v| Some(v.to_owned()))?,
        })
    }
}

/// Checks that `scene` has the registration the `vfd.scene` record holds, bit for bit.
pub fn check_scene(m: &BTreeMap<String, String>, scene: &Scene) -> Result<(), MetadataError> {
    let err = |message: String| MetadataError {
        record: SCENE_METADATA,
        key: "t_robot_ct_bits",
        message,
    };
    let bits = m
        .get("t_robot_ct_bits")
        .ok_or_else(|| err("missing".into()))?;
    let recorded: Vec<u64> = bits
        .split(',')
        .map(|h| u64::from_str_radix(h, 16))
        .collect::<Result<_, _>>()
        .map_err(|e| err(format!("'{bits}': {e}")))?;
    let rebuilt: Vec<u64> = registration_numbers(scene)
        .iter()
        .map(|x| x.to_bits())
        .collect();
    if recorded != rebuilt {
        return Err(err(format!(
            "the rebuilt scene's registration differs from the recorded one ({} vs {bits}): the scene or the registration code changed",
            rebuilt
                .iter()
                .map(|b| format!("{b:016x}"))
                .collect::<Vec<_>>()
                .join(",")
        )));
    }
    Ok(())
}
