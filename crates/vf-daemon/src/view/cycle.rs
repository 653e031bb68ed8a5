//! [`ViewEncoder`]: the view's messages of each record (scalars every cycle; the tool,
//! the constraints and the transforms decimated), the same for the file and the live
//! server.

use std::sync::Arc;

use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransforms, Pose as FoxPose, Quaternion,
    SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3 as FoxVector3,
};
use foxglove::{Encode, Schema};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use vf_core::robot::{JointVector, KinematicsWorkspace};

use crate::wire::{ConstraintWire, FixtureState, MAX_DOF};

use super::frames::{ROBOT_FRAME, TOOL_FRAME, frame_transforms, link_frame_names};
use super::scalars::{SCALARS_SCHEMA_NAME, SCALARS_TOPIC, scalars_schema, write_scalars};
use super::scene::{SceneView, pose};

/// The static scene's topic.
pub const SCENE_TOPIC: &str = "/vf/scene";
/// The tool and constraints topic.
pub const FIXTURE_TOPIC: &str = "/vf/fixture";
/// The transforms' topic.
pub const TF_TOPIC: &str = "/tf";

/// Record time between two updates of the 3-D channels (`/vf/fixture`, `/tf`), ns:
/// 20 ms, 50 updates a second.
pub const VIEW_PERIOD_NS: u64 = 20_000_000;

/// Colour of the tool.
const TOOL_COLOUR: Color = Color {
    r: 0.62,
    g: 0.66,
    b: 0.72,
    a: 1.0,
};

/// The view's channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ViewTopic {
    /// `/vf/scene`: the anatomy and the path (`foxglove.SceneUpdate`).
    Scene,
    /// `/vf/fixture`: the tool and the constraints (`foxglove.SceneUpdate`).
    Fixture,
    /// `/tf`: the frames (`foxglove.FrameTransforms`).
    Transforms,
    /// `/vf/scalars`: JSON (`vf.Scalars`).
    Scalars,
}

impl ViewTopic {
    /// Every channel, in the order they are registered.
    pub const ALL: [Self; 4] = [Self::Scene, Self::Fixture, Self::Transforms, Self::Scalars];

    /// The topic.
    pub fn topic(self) -> &'static str {
        match self {
            Self::Scene => SCENE_TOPIC,
            Self::Fixture => FIXTURE_TOPIC,
            Self::Transforms => TF_TOPIC,
            Self::Scalars => SCALARS_TOPIC,
        }
    }

    /// The schema (name, encoding `protobuf` or `jsonschema`, data).
    pub fn schema(self) -> Schema {
        match self {
            Self::Scene | Self::Fixture => SceneUpdate::get_schema(),
            Self::Transforms => FrameTransforms::get_schema(),
            Self::Scalars => Some(Schema::new(
                SCALARS_SCHEMA_NAME,
                "jsonschema",
                scalars_schema().into_bytes(),
            )),
        }
        .expect("the view's schemas are known")
    }

    /// The message encoding: `protobuf` or `json`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            Self::Scalars => "json",
            _ => "protobuf",
        }
    }
}

/// A record's `time_ns` as a Foxglove timestamp.
pub(super) fn timestamp(time_ns: u64) -> Timestamp {
    Timestamp::new(
        (time_ns / 1_000_000_000).min(u32::MAX as u64) as u32,
        (time_ns % 1_000_000_000) as u32,
    )
}

/// Turns records into the view's messages. Owns its scratch (forward kinematics,
/// buffers); runs on the recorder or the live thread, never on the control thread.
pub struct ViewEncoder {
    view: Arc<SceneView>,
    names: Vec<String>,
    kin: KinematicsWorkspace,
    /// The static scene still to be written (the file's first record).
    scene_pending: bool,
    /// Record time from which the next 3-D update is due.
    next_3d_ns: Option<u64>,
    /// The previous record's time and tip position (robot frame, m).
    previous: Option<(u64, [f64; 3])>,
    tf: FrameTransforms,
    buf: Vec<u8>,
    json: String,
}

impl ViewEncoder {
    /// An encoder for `view`; with `static_scene`, the first record also emits
    /// `/vf/scene` (the file; the live server sends it to each new subscriber instead).
    pub fn new(view: Arc<SceneView>, static_scene: bool) -> Self {
        let names = link_frame_names(&view.robot);
        let kin = KinematicsWorkspace::new(&view.robot);
        Self {
            view,
            names,
            kin,
            scene_pending: static_scene,
            next_3d_ns: None,
            previous: None,
            tf: FrameTransforms::default(),
            buf: Vec::with_capacity(64 * 1024),
            json: String::with_capacity(2048),
        }
    }

    /// The scene this encoder shows.
    pub fn view(&self) -> &Arc<SceneView> {
        &self.view
    }

    /// Emits the messages of one cycle's state `s` (records in time order) as
    /// `(channel, log time ns, bytes)`: the static scene (first record, when asked
    /// for), the scalars, and every [`VIEW_PERIOD_NS`] of record time the tool, the
    /// constraints and the transforms. Log times are the state's `time_ns`.
    pub fn encode(&mut self, s: &FixtureState, emit: &mut dyn FnMut(ViewTopic, u64, &[u8])) {
        let t = s.time_ns;
        if self.scene_pending {
            self.scene_pending = false;
            emit(ViewTopic::Scene, t, self.view.static_scene_bytes());
        }
        write_scalars(s, self.previous, &mut self.json);
        emit(ViewTopic::Scalars, t, self.json.as_bytes());
        self.previous = Some((t, s.tip_position_robot_m));
        if self.next_3d_ns.is_some_and(|next| t < next) {
            return;
        }
        self.next_3d_ns = Some(t.saturating_add(VIEW_PERIOD_NS));
        let stamp = timestamp(t);
        let fixture = fixture_update(&self.view, s, stamp);
        self.buf.clear();
        if fixture.encode(&mut self.buf).is_ok() {
            emit(ViewTopic::Fixture, t, &self.buf);
        }
        let mut q = JointVector::zeros();
        let dof = (s.dof as usize).min(MAX_DOF).min(self.view.robot.dof());
        for i in 0..dof {
            q[i] = s.q_measured[i];
        }
        if self
            .view
            .robot
            .forward_kinematics(&mut self.kin, &q)
            .is_ok()
        {
            frame_transforms(
                &self.view.robot,
                &self.names,
                &self.kin,
                &self.view.t_robot_ct,
                stamp,
                &mut self.tf,
            );
            self.buf.clear();
            if self.tf.encode(&mut self.buf).is_ok() {
                emit(ViewTopic::Transforms, t, &self.buf);
            }
        }
    }
}

/// `/vf/fixture` of state `s`: the entity `tool` (the capsules, `tool` frame) and the
/// entity `constraints` (one arrow per contact pair, `robot` frame; empty without
/// pairs, which clears the previous arrows).
pub fn fixture_update(view: &SceneView, s: &FixtureState, time: Timestamp) -> SceneUpdate {
    let mut tool = SceneEntity {
        timestamp: Some(time),
        frame_id: TOOL_FRAME.into(),
        id: "tool".into(),
        frame_locked: true,
        ..Default::default()
    };
    for c in &view.tool {
        let (a, b) = (c.a_tool, c.b_tool);
        let axis = b - a;
        let length = axis.norm();
        let rotation = rotation_from(&Vector3::z(), &axis);
        let centre = nalgebra::center(&a, &b);
        tool.cylinders.push(CylinderPrimitive {
            pose: Some(pose(&Isometry3::from_parts(
                Translation3::from(centre.coords),
                rotation,
            ))),
            size: Some(FoxVector3 {
                x: 2.0 * c.radius_m,
                y: 2.0 * c.radius_m,
                z: length,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(TOOL_COLOUR),
        });
        for end in [a, b] {
            tool.spheres.push(SpherePrimitive {
                pose: Some(pose(&Isometry3::translation(end.x, end.y, end.z))),
                size: Some(FoxVector3 {
                    x: 2.0 * c.radius_m,
                    y: 2.0 * c.radius_m,
                    z: 2.0 * c.radius_m,
                }),
                color: Some(TOOL_COLOUR),
            });
        }
    }
    let constraints = SceneEntity {
        timestamp: Some(time),
        frame_id: ROBOT_FRAME.into(),
        id: "constraints".into(),
        arrows: s
            .contacts()
            .iter()
            .map(|c| arrow_constraint(c, view.slack_colour_range_m))
            .collect(),
        ..Default::default()
    };
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![tool, constraints],
    }
}

/// The arrow of one contact constraint (robot frame): its tail on the surface point
/// `P_b`, pointing along the normal `n_b` (from the surface toward the tool axis), as
/// long as the axis distance (so that its head is on the axis point `P_k`; at least
/// 0.1 mm). Coloured by slack: red at 0 or less, yellow at half of
/// `slack_range_m`, green from `slack_range_m` on; active constraints opaque and
/// thicker (0.3 mm shaft), inactive ones faint (0.15 mm, alpha 0.35).
pub fn arrow_constraint(c: &ConstraintWire, slack_range_m: f64) -> ArrowPrimitive {
    let normal = Vector3::from(c.normal_robot);
    let rotation = rotation_from(&Vector3::x(), &normal);
    let tail = Point3::from(c.p_surface_robot_m);
    let length = if c.axis_distance_m.is_finite() {
        c.axis_distance_m.max(1e-4)
    } else {
        1e-4
    };
    let t = if c.slack_m.is_finite() {
        (c.slack_m / slack_range_m).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let active = c.active != 0;
    let shaft = if active { 0.3e-3 } else { 0.15e-3 };
    ArrowPrimitive {
        pose: Some(FoxPose {
            position: Some(FoxVector3 {
                x: tail.x,
                y: tail.y,
                z: tail.z,
            }),
            orientation: Some({
                let q = rotation.quaternion();
                Quaternion {
                    x: q.i,
                    y: q.j,
                    z: q.k,
                    w: q.w,
                }
            }),
        }),
        shaft_length: 0.75 * length,
        shaft_diameter: shaft,
        head_length: 0.25 * length,
        head_diameter: 2.0 * shaft,
        color: Some(Color {
            r: (2.0 * (1.0 - t)).min(1.0),
            g: (2.0 * t).min(1.0),
            b: 0.0,
            a: if active { 1.0 } else { 0.35 },
        }),
    }
}

/// The rotation taking `from` onto the direction of `to` (identity for a zero or
/// non-finite `to`; a half turn about an axis normal to `from` when opposite).
fn rotation_from(from: &Vector3<f64>, to: &Vector3<f64>) -> UnitQuaternion<f64> {
    if !(to.iter().all(|x| x.is_finite()) && to.norm() > 0.0) {
        return UnitQuaternion::identity();
    }
    UnitQuaternion::rotation_between(from, to).unwrap_or_else(|| {
        let normal = if from.x.abs() < 0.9 {
            from.cross(&Vector3::x())
        } else {
            from.cross(&Vector3::y())
        };
        UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(normal),
            std::f64::consts::PI,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::ConstraintWire;

    fn arrow_tip(a: &ArrowPrimitive) -> (Point3<f64>, Vector3<f64>) {
        let p = a.pose.unwrap();
        let (v, q) = (p.position.unwrap(), p.orientation.unwrap());
        let rot = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
        let dir = rot * Vector3::x();
        let tail = Point3::new(v.x, v.y, v.z);
        (tail + dir * (a.shaft_length + a.head_length), dir)
    }

    #[test]
    fn a_constraint_arrow_runs_from_the_surface_along_the_normal_to_the_axis() {
        for normal in [
            [0.0, 0.0, 1.0],
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.6, -0.48, 0.64],
        ] {
            let n = Vector3::from(normal);
            let surface = Point3::new(0.01, -0.02, 0.03);
            let axis = surface + n * 2.5e-3;
            let c = ConstraintWire {
                active: 1,
                p_axis_robot_m: axis.into(),
                p_surface_robot_m: surface.into(),
                normal_robot: normal,
                axis_distance_m: 2.5e-3,
                clearance_m: 1.5e-3,
                slack_m: 0.5e-3,
                ..ConstraintWire::ZERO
            };
            let a = arrow_constraint(&c, 3e-3);
            let (tip, dir) = arrow_tip(&a);
            assert!((dir - n).norm() < 1e-12, "{dir} vs {n}");
            assert!((tip - axis).norm() < 1e-12);
        }
    }

    #[test]
    fn arrows_go_from_red_inside_the_margin_to_green_far_from_it() {
        let c = |slack_m| ConstraintWire {
            normal_robot: [0.0, 0.0, 1.0],
            axis_distance_m: 1e-3,
            slack_m,
            ..ConstraintWire::ZERO
        };
        let red = arrow_constraint(&c(-1e-4), 3e-3).color.unwrap();
        let green = arrow_constraint(&c(5e-3), 3e-3).color.unwrap();
        assert_eq!((red.r, red.g), (1.0, 0.0));
        assert_eq!((green.r, green.g), (0.0, 1.0));
        assert!(red.a < 1.0, "inactive constraints are faint");
    }

    #[test]
    fn a_capsule_cylinder_spans_its_axis() {
        let scene = vf_core::scene::Scene::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        ))
        .unwrap();
        let view = SceneView::new(&scene).unwrap();
        let u = fixture_update(&view, &FixtureState::zeroed(), Timestamp::new(0, 0));
        let tool = &u.entities[0];
        assert_eq!(tool.frame_id, TOOL_FRAME);
        assert_eq!(tool.cylinders.len(), scene.tool.len());
        for (cyl, cap) in tool.cylinders.iter().zip(&scene.tool) {
            let p = cyl.pose.unwrap();
            let (v, q) = (p.position.unwrap(), p.orientation.unwrap());
            let rot = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
            let half = rot * Vector3::z() * (cyl.size.unwrap().z / 2.0);
            let centre = Point3::new(v.x, v.y, v.z);
            assert!(((centre + half) - cap.b_tool).norm() < 1e-12);
            assert!(((centre - half) - cap.a_tool).norm() < 1e-12);
            assert_eq!(cyl.size.unwrap().x, 2.0 * cap.radius_m);
        }
        assert!(u.entities[1].arrows.is_empty());
    }
}
