//! [`SceneReport`]: what a user needs to trust a scene, computed once and rendered as
//! text: the load warnings, the robot and the tool, the meshes and their BVH build
//! times, the registration, the path, the clearance of the tool shaft from every mesh
//! along the whole path (tip on the path, shaft through the entry point), and the
//! robot's reach of those poses within its joint limits.
//!
//! The `scene_report` example and `vfd check` print it; neither computes any of it
//! again. The report reads no clock: its times are the ones the scene measured while
//! loading.

use std::fmt;

use crate::registration::{RegistrationError, expected_tre_rms};

use super::{Scene, SweepError, SweepOptions, sweep_path};

/// The worst clearance of one mesh along the path.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshClearance {
    /// The mesh's name.
    pub name: String,
    /// Its margin, m.
    pub margin_m: f64,
    /// The smallest clearance of any capsule along the path, m (infinite: never within
    /// the search distance).
    pub min_clearance_m: f64,
    /// Where along the path, m of arc length.
    pub at_arc_length_m: f64,
}

impl MeshClearance {
    /// The tool keeps this mesh's margin along the whole path.
    pub fn kept(&self) -> bool {
        self.min_clearance_m >= self.margin_m
    }
}

/// The range of one joint the path uses.
#[derive(Clone, Debug, PartialEq)]
pub struct JointUse {
    /// The joint's name.
    pub name: String,
    /// Smallest and largest value along the path (m or rad).
    pub used: (f64, f64),
    /// Its limits (m or rad).
    pub limits: (f64, f64),
}

/// The report of a scene (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneReport {
    text_head: String,
    /// Poses of the sweep.
    pub poses: usize,
    /// The sweep's step, m.
    pub step_m: f64,
    /// Per mesh, the worst clearance.
    pub clearance: Vec<MeshClearance>,
    /// The smallest slack beyond the margins, m.
    pub min_slack_m: f64,
    /// Mean and largest number of pairs per pose.
    pub pairs_mean_max: (f64, usize),
    /// Poses the robot reaches by inverse kinematics within its joint limits.
    pub reached: usize,
    /// The joint ranges the reached poses use.
    pub joints: Vec<JointUse>,
    /// The joint values at the path's start (when reached).
    pub start_q: Option<Vec<f64>>,
}

/// Why a report could not be made.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReportError {
    /// The sweep along the path failed.
    #[error("sweep along the path: {0}")]
    Sweep(#[from] SweepError),
    /// The expected TRE could not be computed.
    #[error("expected TRE: {0}")]
    Registration(#[from] RegistrationError),
}

fn mm(v: f64) -> String {
    if v.is_finite() {
        format!("{:.3} mm", v * 1e3)
    } else {
        "none within search distance".to_owned()
    }
}

impl SceneReport {
    /// Computes the report of `scene` (the sweep along the whole path takes some
    /// hundred milliseconds on the bundled scenes).
    pub fn new(scene: &Scene) -> Result<Self, ReportError> {
        let text_head = head(scene)?;
        let opts = SweepOptions::default();
        let sweep = sweep_path(scene, &opts)?;
        let clearance = scene
            .anatomy
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (mut worst, mut at) = (f64::INFINITY, 0.0);
                for s in &sweep {
                    if s.min_clearance_m[i] < worst {
                        worst = s.min_clearance_m[i];
                        at = s.arc_length_m;
                    }
                }
                MeshClearance {
                    name: m.name().to_owned(),
                    margin_m: m.margin_m(),
                    min_clearance_m: worst,
                    at_arc_length_m: at,
                }
            })
            .collect();
        let min_slack_m = sweep
            .iter()
            .map(|s| s.min_slack_m)
            .fold(f64::INFINITY, f64::min);
        let pairs: Vec<usize> = sweep.iter().map(|s| s.pairs).collect();
        let pairs_mean_max = (
            pairs.iter().sum::<usize>() as f64 / pairs.len().max(1) as f64,
            pairs.iter().max().copied().unwrap_or(0),
        );
        let reached = sweep.iter().filter(|s| s.q.is_some()).count();
        let joints = scene
            .robot
            .joints()
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let used = sweep
                    .iter()
                    .filter_map(|s| s.q.map(|q| q[i]))
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                        (a.min(v), b.max(v))
                    });
                JointUse {
                    name: j.name.clone(),
                    used,
                    limits: (j.lower, j.upper),
                }
            })
            .collect();
        let n = scene.robot.dof();
        let start_q = sweep
            .first()
            .and_then(|s| s.q)
            .map(|q| (0..n).map(|i| q[i]).collect());
        Ok(Self {
            text_head,
            poses: sweep.len(),
            step_m: opts.step_m,
            clearance,
            min_slack_m,
            pairs_mean_max,
            reached,
            joints,
            start_q,
        })
    }

    /// Every mesh's margin is kept along the path and the robot reaches every pose.
    pub fn ok(&self) -> bool {
        self.clearance.iter().all(MeshClearance::kept) && self.reached == self.poses
    }
}

/// The parts that need no sweep: warnings, robot, tool, meshes, registration, path.
fn head(scene: &Scene) -> Result<String, RegistrationError> {
    use std::fmt::Write;
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "scene `{}` ({})", scene.name, scene.source.display());
    let _ = writeln!(
        w,
        "  path checked against its points and the anatomy in {:.1} ms",
        scene.path_check_time.as_secs_f64() * 1e3
    );
    if scene.warnings.is_empty() {
        let _ = writeln!(w, "  no load warnings");
    } else {
        let _ = writeln!(w, "  {} load warnings:", scene.warnings.len());
        for x in &scene.warnings {
            let _ = writeln!(w, "    warning: {x}");
        }
    }
    let _ = writeln!(w, "\nrobot: {} independent joints", scene.robot.dof());
    for (i, j) in scene.robot.joints().iter().enumerate() {
        let _ = writeln!(
            w,
            "  q{i} {:<14} {:?} limits [{:.4}, {:.4}] velocity limit {:.4}",
            j.name, j.kind, j.lower, j.upper, j.velocity_limit
        );
    }
    let _ = writeln!(w, "tool: {} capsules", scene.tool.len());
    for (c, name) in scene.tool.iter().zip(&scene.tool_names) {
        let _ = writeln!(
            w,
            "  {name:<8} length {:.1} mm radius {:.2} mm",
            (c.b_tool - c.a_tool).norm() * 1e3,
            c.radius_m * 1e3
        );
    }
    let _ = writeln!(w, "\nanatomy (robot frame):");
    for (m, info) in scene.anatomy.iter().zip(&scene.anatomy_info) {
        let _ = writeln!(
            w,
            "  {:<14} {:>8} triangles ({} degenerate dropped), margin {}, {}read {:.1} ms, transform + BVH build {:.1} ms",
            m.name(),
            m.triangle_count(),
            m.dropped_degenerate(),
            mm(m.margin_m()),
            if info.critical { "critical, " } else { "" },
            info.read_time.as_secs_f64() * 1e3,
            info.build_time.as_secs_f64() * 1e3,
        );
    }
    let _ = writeln!(w, "\nregistration (robot <- CT):");
    match &scene.registration {
        Some(reg) => {
            let _ = writeln!(
                w,
                "  {} fiducials, FRE RMS {}",
                reg.fre_m.len(),
                mm(reg.fre_rms_m)
            );
            for (i, f) in reg.fre_m.iter().enumerate() {
                let _ = writeln!(w, "    fiducial {i}: FRE {}", mm(*f));
            }
            if let Some(fle) = scene.fle_rms_m {
                let mut worst: f64 = 0.0;
                for p in &scene.path_points_ct {
                    worst = worst.max(expected_tre_rms(&scene.fiducials_ct, fle, p)?);
                }
                let _ = writeln!(
                    w,
                    "  declared FLE RMS {}: expected TRE RMS at the path points at most {}",
                    mm(fle),
                    mm(worst)
                );
            }
        }
        None => {
            let _ = writeln!(w, "  given as a transform (no fiducials)");
        }
    }
    let _ = writeln!(
        w,
        "\npath: {} sample points, degree-5 B-spline, length {}",
        scene.path_points_ct.len(),
        mm(scene.path.length_m())
    );
    Ok(s)
}

impl fmt::Display for SceneReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text_head)?;
        writeln!(
            f,
            "\nclearance along the path ({} poses, {} mm steps, tip on the path, shaft through the entry point, best roll):",
            self.poses,
            self.step_m * 1e3
        )?;
        for c in &self.clearance {
            if c.min_clearance_m.is_finite() {
                let verdict = if c.kept() {
                    "keeps its margin"
                } else {
                    "VIOLATES its margin"
                };
                writeln!(
                    f,
                    "  {:<14} smallest clearance {} at {:.1} mm along the path (margin {}): {verdict}",
                    c.name,
                    mm(c.min_clearance_m),
                    c.at_arc_length_m * 1e3,
                    mm(c.margin_m)
                )?;
            } else {
                writeln!(f, "  {:<14} never within the search distance", c.name)?;
            }
        }
        writeln!(
            f,
            "  smallest slack beyond the margins {}; pairs per pose: mean {:.1}, max {}",
            mm(self.min_slack_m),
            self.pairs_mean_max.0,
            self.pairs_mean_max.1
        )?;
        writeln!(
            f,
            "\nrobot reach: {} of {} poses reached by inverse kinematics within the joint limits",
            self.reached, self.poses
        )?;
        if self.reached > 0 {
            for (i, j) in self.joints.iter().enumerate() {
                writeln!(
                    f,
                    "  q{i} {:<14} used [{:.4}, {:.4}] of [{:.4}, {:.4}]",
                    j.name, j.used.0, j.used.1, j.limits.0, j.limits.1
                )?;
            }
            if let Some(q) = &self.start_q {
                let v: Vec<String> = q.iter().map(|x| format!("{x:.6}")).collect();
                writeln!(f, "  tip at the path start: home_q = [{}]", v.join(", "))?;
            }
        }
        writeln!(
            f,
            "\nverdict: {}",
            if self.ok() {
                "the tool keeps every margin along the whole path and the robot reaches it"
            } else {
                "MARGIN VIOLATED or a pose unreachable somewhere along the path"
            }
        )
    }
}
