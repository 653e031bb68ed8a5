//! The simulated experiment from Python: `run_experiment` runs trials of the paper's
//! experiment (vf-sim) on Rust worker threads without the GIL and returns columns for
//! pandas (the `experiment` binary's `trials.csv` columns, plus the profiles).
//!
//! Decisions:
//! * Settings are overridden by name (`settings={"k_d": 0.5, "margin_m": 0.001}`):
//!   every field of the scene's controller settings (SI, as `Scene.controller_settings`
//!   names them; `k` is the paper's name of `admittance_gain`), every field of the
//!   simulator's settings (`tool_stiffness_n_per_m`, ...), the experiment's
//!   `time_limit_s`, `sample_period_s`, `tracker_noise_rms_m`, `fre_rms_m`, and
//!   `margin_m` (every mesh's margin, set before the scene loads so that its checks see
//!   it). An unknown name or a value out of range raises SettingError naming it.
//! * Trial seeds and registration seeds follow the binary's rules
//!   (`vf_sim::experiment::trial_specs`, `registration_seed`): a trial run from Python
//!   with `only_subjects` / `only_trials` is the same trial, bit for bit, as in the
//!   full experiment.

use std::path::PathBuf;

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use serde_json::{Map, Value};
use vf_core::scene::{ControllerSettings, SceneFile};
use vf_sim::SimSettings;
use vf_sim::experiment::{
    ExperimentConfig, ExperimentScene, TrialSpec, prepare_scene_from_file, registration_seed,
    run_trials, trial_specs,
};
use vf_sim::record::{Mode, TrialEnd, TrialRecord};

use crate::convert::{array, typed_array};
use crate::errors::{Kind, chain_text, load_error, raise};

/// The experiment fields that can be overridden.
const EXPERIMENT_KEYS: [&str; 4] = [
    "time_limit_s",
    "sample_period_s",
    "tracker_noise_rms_m",
    "fre_rms_m",
];

/// Field names of a settings struct (its serde form).
fn keys_of(v: &Value) -> Vec<String> {
    match v {
        Value::Object(m) => m.keys().cloned().collect(),
        _ => Vec::new(),
    }
}

fn controller_defaults() -> Value {
    serde_json::to_value(ControllerSettings::default()).unwrap_or(Value::Null)
}

fn sim_defaults() -> Value {
    serde_json::to_value(SimSettings::default()).unwrap_or(Value::Null)
}

/// Every name `settings=` accepts, sorted.
#[pyfunction]
pub(crate) fn setting_names() -> Vec<String> {
    let mut names = keys_of(&controller_defaults());
    names.extend(keys_of(&sim_defaults()).into_iter().filter(|k| k != "seed"));
    names.extend(EXPERIMENT_KEYS.iter().map(|s| s.to_string()));
    names.push("margin_m".into());
    names.push("k".into());
    names.sort();
    names
}

/// Parsed overrides.
#[derive(Default)]
struct Overrides {
    controller: Map<String, Value>,
    sim: Map<String, Value>,
    experiment: Vec<(String, f64)>,
    margin_m: Option<f64>,
}

/// A Python number or sequence of numbers as JSON, integral when the default is.
fn json_value(key: &str, obj: &Bound<'_, PyAny>, default: &Value) -> PyResult<Value> {
    let bad = |why: &str| raise(Kind::Setting, format!("settings[{key:?}]: {why}"));
    match default {
        Value::Number(n) if n.is_u64() => {
            let x: f64 = obj.extract().map_err(|_| bad("expected a number"))?;
            if !(x.is_finite() && x >= 0.0 && x.fract() == 0.0) {
                return Err(bad(&format!("{x} must be a non-negative integer")));
            }
            Ok(Value::from(x as u64))
        }
        Value::Array(_) | Value::Null => {
            if obj.is_none() {
                return Ok(Value::Null);
            }
            let v: Vec<f64> = obj
                .extract()
                .map_err(|_| bad("expected a list of numbers"))?;
            Ok(Value::Array(v.into_iter().map(Value::from).collect()))
        }
        _ => {
            let x: f64 = obj.extract().map_err(|_| bad("expected a number"))?;
            if !x.is_finite() {
                return Err(raise(
                    Kind::NonFinite,
                    format!("settings[{key:?}] = {x}: must be finite"),
                ));
            }
            Ok(Value::from(x))
        }
    }
}

fn parse_overrides(settings: Option<&Bound<'_, PyDict>>) -> PyResult<Overrides> {
    let mut out = Overrides::default();
    let Some(settings) = settings else {
        return Ok(out);
    };
    let (cdef, sdef) = (controller_defaults(), sim_defaults());
    for (k, v) in settings.iter() {
        let key: String = k
            .extract()
            .map_err(|_| raise(Kind::Setting, "settings: keys must be strings"))?;
        let name = if key == "k" {
            "admittance_gain"
        } else {
            key.as_str()
        };
        if let Some(d) = cdef.get(name) {
            out.controller.insert(name.into(), json_value(&key, &v, d)?);
        } else if let Some(d) = sdef.get(name).filter(|_| name != "seed") {
            out.sim.insert(name.into(), json_value(&key, &v, d)?);
        } else if EXPERIMENT_KEYS.contains(&name) {
            out.experiment.push((
                name.into(),
                json_value(&key, &v, &Value::from(0.5))?
                    .as_f64()
                    .unwrap_or(f64::NAN),
            ));
        } else if name == "margin_m" {
            let m = json_value(&key, &v, &Value::from(0.5))?
                .as_f64()
                .unwrap_or(f64::NAN);
            if m < 0.0 {
                return Err(raise(
                    Kind::Setting,
                    format!("settings[\"margin_m\"] = {m}: margins are >= 0 (metres)"),
                ));
            }
            out.margin_m = Some(m);
        } else {
            return Err(raise(
                Kind::Setting,
                format!(
                    "settings: unknown name {key:?} (known: {})",
                    setting_names().join(", ")
                ),
            ));
        }
    }
    Ok(out)
}

/// Merges `patch` into the serde form of `base` and reads it back.
fn merged<T: serde::Serialize + serde::de::DeserializeOwned>(
    base: &T,
    patch: &Map<String, Value>,
    what: &str,
) -> PyResult<T> {
    let mut v = serde_json::to_value(base).map_err(|e| raise(Kind::Setting, e.to_string()))?;
    if let Value::Object(m) = &mut v {
        for (k, x) in patch {
            m.insert(k.clone(), x.clone());
        }
    }
    serde_json::from_value(v).map_err(|e| raise(Kind::Setting, format!("{what}: {e}")))
}

/// The mode named `key` (`hands_on`, `teleop`, `freehand`).
pub(crate) fn mode_of(key: &str) -> PyResult<Mode> {
    Mode::ALL
        .iter()
        .copied()
        .find(|m| m.key() == key)
        .ok_or_else(|| {
            raise(
                Kind::Setting,
                format!("mode {key:?}: expected \"hands_on\", \"teleop\" or \"freehand\""),
            )
        })
}

/// Loads one scene of the experiment with the overrides applied.
fn load_scene(
    path: &std::path::Path,
    index: usize,
    config: &ExperimentConfig,
    ov: &Overrides,
) -> PyResult<ExperimentScene> {
    let mut file = SceneFile::read(path).map_err(|e| load_error(Kind::Scene, &e, path))?;
    if let Some(m) = ov.margin_m {
        let unit = file.unit.to_metres();
        for a in &mut file.anatomy {
            a.margin = m / unit;
        }
    }
    let mut scene = prepare_scene_from_file(file, path, config, registration_seed(config, index))
        .map_err(|e| load_error(Kind::Scene, &e, path))?;
    if !ov.controller.is_empty() {
        for s in [&mut scene.truth, &mut scene.control] {
            let c: ControllerSettings =
                merged(&s.controller, &ov.controller, "controller settings")?;
            c.validate()
                .map_err(|e| raise(Kind::Setting, e.to_string()))?;
            s.controller = c;
        }
    }
    Ok(scene)
}

/// The experiment's configuration from the arguments.
fn config_of(
    subjects: u32,
    trials: u32,
    modes: &[String],
    seed: u64,
    workers: Option<usize>,
    ov: &Overrides,
) -> PyResult<ExperimentConfig> {
    let mut config = ExperimentConfig {
        subjects,
        trials,
        modes: modes.iter().map(|m| mode_of(m)).collect::<PyResult<_>>()?,
        seed,
        ..ExperimentConfig::default()
    };
    if let Some(w) = workers {
        config.workers = w;
    }
    if !ov.sim.is_empty() {
        config.sim = merged(&config.sim, &ov.sim, "simulator settings")?;
    }
    // The controller's rate goes through the experiment's own setting, which checks it
    // against the physics rate (a whole number of physics steps per control period).
    config.control_rate_hz = ov.controller.get("rate_hz").and_then(Value::as_f64);
    for (k, v) in &ov.experiment {
        match k.as_str() {
            "time_limit_s" => config.time_limit_s = *v,
            "sample_period_s" => config.sample_period_s = *v,
            "tracker_noise_rms_m" => config.tracker_noise_rms_m = *v,
            _ => config.fre_rms_m = *v,
        }
    }
    config
        .validate()
        .map_err(|e| raise(Kind::Setting, chain_text(&e)))?;
    Ok(config)
}

/// Column builders of the trials table.
#[derive(Default)]
struct TrialColumns {
    scene: Vec<String>,
    subject: Vec<i64>,
    trial: Vec<i64>,
    mode: Vec<&'static str>,
    seed: Vec<u64>,
    avg_error_robot_mm: Vec<f64>,
    avg_error_tracker_mm: Vec<f64>,
    max_error_tracker_mm: Vec<f64>,
    execution_time_s: Vec<f64>,
    contacts: Vec<i64>,
    max_penetration_mm: Vec<f64>,
    min_clearance_mm: Vec<f64>,
    resyncs: Vec<i64>,
    end: Vec<&'static str>,
    end_limit_s: Vec<f64>,
    end_reason: Vec<Option<String>>,
    profile_samples: Vec<i64>,
}

impl TrialColumns {
    fn push(&mut self, t: &TrialRecord) {
        self.scene.push(t.scene.clone());
        self.subject.push(i64::from(t.subject));
        self.trial.push(i64::from(t.trial));
        self.mode.push(t.mode.key());
        self.seed.push(t.seed);
        self.avg_error_robot_mm
            .push(t.avg_error_robot_mm.unwrap_or(f64::NAN));
        self.avg_error_tracker_mm.push(t.avg_error_tracker_mm);
        self.max_error_tracker_mm.push(t.max_error_tracker_mm);
        self.execution_time_s.push(t.execution_time_s);
        self.contacts.push(i64::from(t.contacts));
        self.max_penetration_mm.push(t.max_penetration_mm);
        self.min_clearance_mm.push(t.min_clearance_mm);
        self.resyncs.push(i64::from(t.resyncs));
        self.end.push(vf_sim::report::end_key(&t.end));
        let (limit, reason) = match &t.end {
            TrialEnd::Completed => (f64::NAN, None),
            TrialEnd::TimedOut { limit_s } => (*limit_s, None),
            TrialEnd::Faulted { reason } => (f64::NAN, Some(reason.clone())),
        };
        self.end_limit_s.push(limit);
        self.end_reason.push(reason);
        self.profile_samples.push(t.profile.len() as i64);
    }

    /// The columns in `trials.csv` order.
    fn into_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let n = self.scene.len();
        let f = |v: Vec<f64>| array(py, v, &[n]);
        let i = |v: Vec<i64>| typed_array(py, v, &[n]);
        d.set_item("scene", self.scene)?;
        d.set_item("subject", i(self.subject)?)?;
        d.set_item("trial", i(self.trial)?)?;
        d.set_item("mode", self.mode)?;
        d.set_item("seed", typed_array(py, self.seed, &[n])?)?;
        d.set_item("avg_error_robot_mm", f(self.avg_error_robot_mm)?)?;
        d.set_item("avg_error_tracker_mm", f(self.avg_error_tracker_mm)?)?;
        d.set_item("max_error_tracker_mm", f(self.max_error_tracker_mm)?)?;
        d.set_item("execution_time_s", f(self.execution_time_s)?)?;
        d.set_item("contacts", i(self.contacts)?)?;
        d.set_item("max_penetration_mm", f(self.max_penetration_mm)?)?;
        d.set_item("min_clearance_mm", f(self.min_clearance_mm)?)?;
        d.set_item("resyncs", i(self.resyncs)?)?;
        d.set_item("end", self.end)?;
        d.set_item("end_limit_s", f(self.end_limit_s)?)?;
        d.set_item("end_reason", self.end_reason)?;
        d.set_item("profile_samples", i(self.profile_samples)?)?;
        Ok(d)
    }
}

/// The profiles of every trial, one row per sample (`trial_index` is the row of the
/// trial in the trials table).
fn profile_columns<'py>(
    py: Python<'py>,
    trials: &[TrialRecord],
    dof: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let n: usize = trials.iter().map(|t| t.profile.len()).sum();
    let mut idx = Vec::with_capacity(n);
    let (mut time, mut progress, mut er, mut et, mut speed) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let mut joints = Vec::with_capacity(n * dof);
    for (k, t) in trials.iter().enumerate() {
        for s in &t.profile {
            idx.push(k as i64);
            time.push(s.time_s);
            progress.push(s.progress_mm);
            er.push(s.error_robot_mm);
            et.push(s.error_tracker_mm);
            speed.push(s.tip_speed_mm_s);
            joints.extend_from_slice(&s.joint_speed[..dof]);
        }
    }
    let d = PyDict::new(py);
    d.set_item("trial_index", typed_array(py, idx, &[n])?)?;
    d.set_item("time_s", array(py, time, &[n])?)?;
    d.set_item("progress_mm", array(py, progress, &[n])?)?;
    d.set_item("error_robot_mm", array(py, er, &[n])?)?;
    d.set_item("error_tracker_mm", array(py, et, &[n])?)?;
    d.set_item("tip_speed_mm_s", array(py, speed, &[n])?)?;
    let js: Bound<'py, PyArrayDyn<f64>> = array(py, joints, &[n, dof])?;
    d.set_item("joint_speed", js)?;
    Ok(d)
}

/// Runs the paper's experiment (or part of it) in simulation. See the module docs.
///
/// Returns a dict: `trials` (columns of `trials.csv`), `profiles` (one row per
/// profile sample), `scenes` (name, triangles, path length, registration FRE and TRE
/// per scene), `paper` (the paper's Tables I and II numbers).
#[pyfunction]
#[pyo3(signature = (
    scenes, *, subjects=10, trials=5, modes=vec!["hands_on".to_owned(), "teleop".to_owned(), "freehand".to_owned()],
    seed=2005, workers=None, settings=None, only_subjects=None, only_trials=None, progress=None
))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_experiment<'py>(
    py: Python<'py>,
    scenes: Vec<PathBuf>,
    subjects: u32,
    trials: u32,
    modes: Vec<String>,
    seed: u64,
    workers: Option<usize>,
    settings: Option<&Bound<'py, PyDict>>,
    only_subjects: Option<Vec<u32>>,
    only_trials: Option<Vec<u32>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    if scenes.is_empty() {
        return Err(raise(Kind::Setting, "scenes: give at least one scene file"));
    }
    let ov = parse_overrides(settings)?;
    let config = config_of(subjects, trials, &modes, seed, workers, &ov)?;
    for (what, list, limit) in [
        ("only_subjects", &only_subjects, subjects),
        ("only_trials", &only_trials, trials),
    ] {
        if let Some(bad) = list.iter().flatten().find(|&&x| x >= limit) {
            return Err(raise(
                Kind::Range,
                format!("{what}: {bad} is out of range (0..{limit})"),
            ));
        }
    }
    // Load the scenes (the GIL released; a failure names its scene).
    let loaded: Vec<PyResult<ExperimentScene>> = py.detach(|| {
        scenes
            .iter()
            .enumerate()
            .map(|(i, p)| {
                // Errors become PyErr with the GIL re-acquired inside `raise`.
                load_scene(p, i, &config, &ov)
            })
            .collect()
    });
    let loaded: Vec<ExperimentScene> = loaded.into_iter().collect::<PyResult<_>>()?;
    let specs: Vec<TrialSpec> = trial_specs(&config, loaded.len())
        .into_iter()
        .filter(|s| {
            only_subjects
                .as_ref()
                .is_none_or(|v| v.contains(&s.subject))
        })
        .filter(|s| only_trials.as_ref().is_none_or(|v| v.contains(&s.trial)))
        .collect();
    let total = specs.len();
    let records = py.detach(|| {
        run_trials(&loaded, &specs, &config, &|done| {
            if let Some(cb) = &progress {
                Python::attach(|py| {
                    if let Err(e) = cb.call1(py, (done, total)) {
                        e.print(py);
                    }
                });
            }
        })
    });
    if records.len() != specs.len() {
        return Err(raise(
            Kind::Simulation,
            format!(
                "{} of {} trials did not return a record",
                specs.len() - records.len(),
                specs.len()
            ),
        ));
    }
    let out = PyDict::new(py);
    let mut cols = TrialColumns::default();
    records.iter().for_each(|t| cols.push(t));
    out.set_item("trials", cols.into_dict(py)?)?;
    let dof = loaded
        .iter()
        .map(|s| s.truth.robot.dof())
        .max()
        .unwrap_or(0);
    out.set_item("profiles", profile_columns(py, &records, dof)?)?;
    let infos = PyList::empty(py);
    for (s, p) in loaded.iter().zip(&scenes) {
        let d = PyDict::new(py);
        d.set_item("name", &s.name)?;
        d.set_item("file", p.display().to_string())?;
        d.set_item("triangles", s.truth.triangle_count())?;
        d.set_item("path_length_mm", s.truth.path.length_m() * 1e3)?;
        d.set_item("fre_rms_mm", s.registration.fre_rms_m * 1e3)?;
        d.set_item("tre_path_rms_mm", s.registration.tre_path_rms_m * 1e3)?;
        infos.append(d)?;
    }
    out.set_item("scenes", infos)?;
    out.set_item("paper", paper_dict(py)?)?;
    Ok(out)
}

/// The paper's numbers (Tables I and II, Section IV).
fn paper_dict<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let p = &vf_sim::report::PAPER;
    let d = PyDict::new(py);
    for mode in Mode::ALL {
        let r = p.row(mode);
        let row = PyDict::new(py);
        row.set_item("error_robot_mm", r.error_robot_mm)?;
        row.set_item("error_tracker_mm", r.error_tracker_mm)?;
        row.set_item("time_s", r.time_s)?;
        d.set_item(mode.key(), row)?;
    }
    d.set_item("p_robot_error", p.p_robot_error)?;
    d.set_item("p_time", p.p_time)?;
    d.set_item("p_tracker_error_upper", p.p_tracker_error_upper)?;
    d.set_item("registration_fre_mm", p.registration_fre_mm)?;
    d.set_item("tracker_accuracy_mm", p.tracker_accuracy_mm)?;
    d.set_item("subjects", p.subjects)?;
    d.set_item("trials_per_subject", p.trials_per_subject)?;
    Ok(d)
}
