//! [`SceneView`]: what the view needs of a scene, and the static scene message
//! (`/vf/scene`: the anatomy meshes and the path, in the `ct` frame).

use foxglove::Encode;
use foxglove::messages::{
    Color, KeyValuePair, LinePrimitive, Point3 as FoxPoint3, Pose as FoxPose, Quaternion,
    SceneEntity, SceneUpdate, Timestamp, TriangleListPrimitive, Vector3 as FoxVector3,
    line_primitive,
};
use nalgebra::Point3;
use vf_core::Pose;
use vf_core::geometry::ToolCapsule;
use vf_core::robot::RobotModel;
use vf_core::scene::Scene;

use super::ViewError;
use super::cycle::SCENE_TOPIC;
use super::frames::CT_FRAME;

/// Arc length between two samples of the path's line strip, m (0.5 mm: the strip
/// stays within a few µm of the spline on the bundled scenes' curvature).
pub const PATH_STEP_M: f64 = 0.5e-3;

/// Colour of the anatomy that is not critical (bone, cavity wall): ivory, half
/// transparent so that the tool inside stays visible.
const BONE_COLOUR: Color = Color {
    r: 0.89,
    g: 0.85,
    b: 0.76,
    a: 0.45,
};
/// Colour of critical structures (arteries, nerves): red, less transparent.
const CRITICAL_COLOUR: Color = Color {
    r: 0.90,
    g: 0.12,
    b: 0.12,
    a: 0.75,
};
/// Colour of the path.
const PATH_COLOUR: Color = Color {
    r: 0.10,
    g: 0.55,
    b: 1.00,
    a: 1.0,
};

/// One anatomy mesh as the view shows it.
#[derive(Clone, Debug)]
pub struct MeshView {
    /// The anatomy entry's name.
    pub name: String,
    /// Whether the scene marks it critical.
    pub critical: bool,
    /// Its margin, m.
    pub margin_m: f64,
    /// Vertices in the CT frame, m.
    pub vertices_ct_m: Vec<Point3<f64>>,
    /// Triangles as indices into `vertices_ct_m` (the scene's triangles, in order).
    pub triangles: Vec<[u32; 3]>,
}

/// What the view needs of a scene (built once at start-up, read-only afterwards):
/// the meshes and the path in the CT frame, the registration, the robot for the
/// forward kinematics, the tool, and the static scene message, encoded.
#[derive(Clone, Debug)]
pub struct SceneView {
    /// The robot (forward kinematics of the link frames).
    pub robot: RobotModel,
    /// The tool's capsules, tool frame, m.
    pub tool: Vec<ToolCapsule>,
    /// Names of the capsules.
    pub tool_names: Vec<String>,
    /// `T_robot_ct`: maps CT-frame points into the robot frame (the scene's, for a
    /// registered scene the registered one).
    pub t_robot_ct: Pose,
    /// The anatomy.
    pub meshes: Vec<MeshView>,
    /// The path sampled every [`PATH_STEP_M`] of arc length, CT frame, m.
    pub path_ct_m: Vec<Point3<f64>>,
    /// Slack at which a constraint arrow turns fully green, m (the scene's pair search
    /// distance: pairs are reported up to this slack).
    pub slack_colour_range_m: f64,
    /// `/vf/scene`'s message, protobuf-encoded (without its time stamps: see
    /// [`SceneView::scene_update`]).
    static_scene: Vec<u8>,
}

impl SceneView {
    /// The view of `scene` (the controller's scene: meshes placed by its `T_robot_ct`).
    /// Copies the meshes back into the CT frame and encodes the static scene (on
    /// TRIDENT, 200k triangles, some tens of milliseconds and about 5 MB).
    pub fn new(scene: &Scene) -> Result<Self, ViewError> {
        let ct_robot = scene.t_robot_ct.inverse();
        let meshes: Vec<MeshView> = scene
            .anatomy
            .iter()
            .enumerate()
            .map(|(i, m)| MeshView {
                name: m.name().to_owned(),
                critical: scene.anatomy_info.get(i).is_some_and(|a| a.critical),
                margin_m: m.margin_m(),
                vertices_ct_m: m.vertices().iter().map(|v| ct_robot * v).collect(),
                triangles: m.triangles().to_vec(),
            })
            .collect();
        let length = scene.path.length_m();
        let steps = ((length / PATH_STEP_M).ceil() as usize).max(1);
        let path_ct_m = (0..=steps)
            .map(|k| {
                let s = length * k as f64 / steps as f64;
                ct_robot * scene.path.point(scene.path.parameter_at_arc_length(s))
            })
            .collect();
        let mut view = Self {
            robot: scene.robot.clone(),
            tool: scene.tool.clone(),
            tool_names: scene.tool_names.clone(),
            t_robot_ct: scene.t_robot_ct,
            meshes,
            path_ct_m,
            slack_colour_range_m: scene.pairs.search_distance_m.max(1e-6),
            static_scene: Vec::new(),
        };
        let msg = view.scene_update(None);
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(0));
        msg.encode(&mut buf).map_err(|e| ViewError::Encode {
            topic: SCENE_TOPIC,
            message: e.to_string(),
        })?;
        view.static_scene = buf;
        Ok(view)
    }

    /// The static scene (`/vf/scene`): one entity per mesh, then the path; stamped
    /// with `time`, or unstamped.
    pub fn scene_update(&self, time: Option<Timestamp>) -> SceneUpdate {
        let mut entities: Vec<SceneEntity> =
            self.meshes.iter().map(|m| mesh_entity(m, time)).collect();
        entities.push(SceneEntity {
            timestamp: time,
            frame_id: CT_FRAME.into(),
            id: "path".into(),
            frame_locked: true,
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineStrip as i32,
                pose: Some(identity_pose()),
                thickness: 3.0,
                scale_invariant: true,
                points: self.path_ct_m.iter().map(point).collect(),
                color: Some(PATH_COLOUR),
                ..Default::default()
            }],
            ..Default::default()
        });
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// `/vf/scene`'s message, protobuf-encoded, unstamped (the entities have no
    /// timestamp: they hold from the start and follow their frame).
    pub fn static_scene_bytes(&self) -> &[u8] {
        &self.static_scene
    }
}

/// A mesh as a triangle list with shared vertices (`indices`: three per triangle).
fn mesh_entity(m: &MeshView, time: Option<Timestamp>) -> SceneEntity {
    let kv = |key: &str, value: String| KeyValuePair {
        key: key.into(),
        value,
    };
    SceneEntity {
        timestamp: time,
        frame_id: CT_FRAME.into(),
        id: format!("anatomy/{}", m.name),
        frame_locked: true,
        metadata: vec![
            kv("critical", m.critical.to_string()),
            kv("margin_m", m.margin_m.to_string()),
            kv("triangles", m.triangles.len().to_string()),
        ],
        triangles: vec![TriangleListPrimitive {
            pose: Some(identity_pose()),
            points: m.vertices_ct_m.iter().map(point).collect(),
            color: Some(if m.critical {
                CRITICAL_COLOUR
            } else {
                BONE_COLOUR
            }),
            colors: Vec::new(),
            indices: m.triangles.iter().flatten().copied().collect(),
        }],
        ..Default::default()
    }
}

/// A Foxglove point.
pub(super) fn point(p: &Point3<f64>) -> FoxPoint3 {
    FoxPoint3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// A Foxglove pose of a rigid transform.
pub(super) fn pose(t: &Pose) -> FoxPose {
    let v = t.translation.vector;
    let q = t.rotation.quaternion();
    FoxPose {
        position: Some(FoxVector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

/// The identity pose.
pub(super) fn identity_pose() -> FoxPose {
    pose(&Pose::identity())
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    fn bundled() -> Scene {
        Scene::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        ))
        .expect("bundled scene loads")
    }

    #[test]
    fn each_mesh_is_a_triangle_list_of_its_own_triangles_and_vertices() {
        let scene = bundled();
        let view = SceneView::new(&scene).unwrap();
        let msg = SceneUpdate::decode(view.static_scene_bytes()).unwrap();
        assert_eq!(msg.entities.len(), scene.anatomy.len() + 1);
        for (mesh, e) in scene.anatomy.iter().zip(&msg.entities) {
            assert_eq!(e.frame_id, CT_FRAME);
            let t = &e.triangles[0];
            assert_eq!(t.indices.len(), 3 * mesh.triangle_count());
            assert_eq!(t.points.len(), mesh.vertex_count());
            // Back in the robot frame through T_robot_ct, every vertex is the mesh's.
            for (p, v) in t.points.iter().zip(mesh.vertices()) {
                let robot = scene.t_robot_ct * Point3::new(p.x, p.y, p.z);
                assert!((robot - v).norm() < 1e-12, "{robot} vs {v}");
            }
            for (k, tri) in mesh.triangles().iter().enumerate() {
                assert_eq!(&t.indices[3 * k..3 * k + 3], tri);
            }
        }
    }

    #[test]
    fn the_path_strip_runs_along_the_spline_from_start_to_end() {
        let scene = bundled();
        let view = SceneView::new(&scene).unwrap();
        let first = scene.t_robot_ct * view.path_ct_m[0];
        let last = scene.t_robot_ct * *view.path_ct_m.last().unwrap();
        assert!((first - scene.path.point(0.0)).norm() < 1e-9);
        assert!((last - scene.path.point(1.0)).norm() < 1e-9);
        let steps: f64 = view
            .path_ct_m
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        // A polyline inscribed in the curve is a little shorter than it.
        let length = scene.path.length_m();
        assert!(steps <= length + 1e-9 && steps > length * 0.999);
    }
}
