//! The bent pointer of the paper's experiment, as tool capsules (tool frame, m).

use nalgebra::{Point3, Vector3};
use vf_core::geometry::ToolCapsule;

/// A bent pointer: a straight tip segment from the tip (the tool frame's origin) along
/// `-z`, then the shaft, bent in the `x-z` plane away from `-z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BentTool {
    /// Length of the tip segment (m).
    pub tip_m: f64,
    /// Length of the shaft (m).
    pub shaft_m: f64,
    /// Angle between the shaft and the tip segment (degrees).
    pub bend_deg: f64,
    /// Radius of the tip segment (m).
    pub tip_radius_m: f64,
    /// Radius of the shaft (m).
    pub shaft_radius_m: f64,
}

impl BentTool {
    /// The bundled scenes' pointer: 15 mm tip, 150 mm shaft bent 20 degrees, 1 mm
    /// radius throughout.
    pub const SCENE: Self = Self {
        tip_m: 0.015,
        shaft_m: 0.15,
        bend_deg: 20.0,
        tip_radius_m: 0.001,
        shaft_radius_m: 0.001,
    };

    /// The two capsules: tip first.
    pub fn capsules(&self) -> Vec<ToolCapsule> {
        let bend = Point3::new(0.0, 0.0, -self.tip_m);
        let th = self.bend_deg.to_radians();
        let dir = Vector3::new(th.sin(), 0.0, -th.cos());
        vec![
            ToolCapsule {
                a_tool: Point3::origin(),
                b_tool: bend,
                radius_m: self.tip_radius_m,
            },
            ToolCapsule {
                a_tool: bend,
                b_tool: bend + dir * self.shaft_m,
                radius_m: self.shaft_radius_m,
            },
        ]
    }
}

/// The bundled scenes' pointer ([`BentTool::SCENE`]).
pub fn bent_tool() -> Vec<ToolCapsule> {
    BentTool::SCENE.capsules()
}
