//! [`SimSettings`]: the simulator's validated configuration.

use super::SimSetupError;

/// Settings of the simulated robot (TOML table; every field optional; SI units).
///
/// Servo gains are *force based* (absolute N/m, N·m/rad): a static load `F` on a
/// prismatic joint moves it by `F / servo_stiffness`, whatever the link masses. The
/// defaults model a stiff, gravity-compensated, non-backdrivable research robot like
/// the Steady-Hand (see `docs/simulator.md` for where each number comes from).
#[derive(serde::Deserialize, serde::Serialize, Clone, Debug, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimSettings {
    /// Physics rate (Hz, >= 1000 recommended, > 0). Default 1000.
    pub physics_rate_hz: f64,
    /// Stiffness of a prismatic joint's position servo (N/m, > 0). Default 1e5.
    pub servo_stiffness: f64,
    /// Damping of a prismatic joint's position servo (N·s/m, >= 0). Default 600.
    pub servo_damping: f64,
    /// Force limit of a prismatic joint's servo (N, > 0). Default 100.
    pub servo_max_force: f64,
    /// Stiffness of a revolute joint's position servo (N·m/rad, > 0). Default 1000.
    pub servo_rot_stiffness: f64,
    /// Damping of a revolute joint's position servo (N·m·s/rad, >= 0). Default 4.
    pub servo_rot_damping: f64,
    /// Torque limit of a revolute joint's servo (N·m, > 0). Default 20.
    pub servo_max_torque: f64,
    /// Resolution of a prismatic joint's encoder (m, > 0). Default 1e-5 (the paper's
    /// robot: 10 µm).
    pub encoder_resolution_m: f64,
    /// Resolution of a revolute joint's encoder (rad, > 0). Default 1e-5.
    pub encoder_resolution_rad: f64,
    /// Translational stiffness of the tool mount (N/m, > 0), acting at the handle
    /// point: a static hand force `F` moves the handle (and, the force creating no
    /// torque about it, the tip) by `F / k`. Default 2e4.
    pub tool_stiffness_n_per_m: f64,
    /// Rotational stiffness of the tool mount about the handle point (N·m/rad, > 0).
    /// Default 50.
    pub tool_rot_stiffness_nm_per_rad: f64,
    /// Translational damping of the tool mount (N·s/m, >= 0). Default 40.
    pub tool_damping_n_s_per_m: f64,
    /// Rotational damping of the tool mount (N·m·s/rad, >= 0). Default 0.05.
    pub tool_rot_damping_nm_s_per_rad: f64,
    /// Standard deviation of the force sensor's white noise, per axis (N, >= 0).
    /// Default 0.05.
    pub ft_noise_n: f64,
    /// Constant bias of the force sensor (N, tool frame, finite). Default `[0; 3]`.
    pub ft_bias_n: [f64; 3],
    /// Standard deviation of the torque channel's white noise, per axis (N·m, >= 0).
    /// The torque is measured about the handle point, where the hand force acts, so
    /// its true value is zero. Default 0.001.
    pub ft_torque_noise_nm: f64,
    /// Where the hand force acts and the force sensor sits (tool frame, m). Default
    /// (`None`): the far end (`b`) of the scene's last tool capsule (the shaft's
    /// proximal end, at the handle).
    pub handle_point_tool_m: Option<[f64; 3]>,
    /// Contact prediction distance of the tool-anatomy contacts (m, > 0): manifolds are
    /// computed for features closer than this. rapier's default (2 cm at unit length
    /// scale) gives thousands of manifolds against a 100k-triangle mesh. It must exceed
    /// the tool's motion in one step (20 mm/s x 1 ms = 20 um for the bundled robot).
    /// Default 5e-5 (measured: 2e-4 costs 25 % more per step in contact).
    pub contact_prediction_m: f64,
    /// Natural frequency of the soft tool-anatomy contact constraint (Hz, > 0): higher
    /// is stiffer (less penetration under a push), bounded by stability at the physics
    /// rate. rapier's default for contacts with fixed bodies is 60 Hz. Default 500.
    pub contact_natural_frequency_hz: f64,
    /// Damping ratio of the contact constraint (> 0). Default 5 (rapier's default 10).
    pub contact_damping_ratio: f64,
    /// Tool capsules are cut into collider pieces of at most this length (m, > 0), so
    /// that each piece's bounding box holds few triangles. Default 0.004.
    pub collider_piece_length_m: f64,
    /// Seed of the sensor noise. Default 0.
    pub seed: u64,
    /// Mass given to a body none of whose URDF links has an `<inertial>` (kg, > 0).
    /// Default 0.2.
    pub missing_inertia_mass_kg: f64,
    /// Radius of the solid sphere the placeholder mass is spread over (m, > 0). Default
    /// 0.05.
    pub missing_inertia_radius_m: f64,
    /// Gravity in the robot frame (m/s², finite). Default zero (the robot's own
    /// controller compensates gravity).
    pub gravity_robot_m_s2: [f64; 3],
    /// rapier's solver iterations (substeps) per physics step (1..=16). Default 1 (measured: 2 costs about 1.5x per step for no gain in the servo and compliance tests).
    pub solver_iterations: usize,
    /// Divergence test: a joint speed above this multiple of the URDF velocity limit
    /// is a divergence (> 1). Default 100.
    pub divergence_speed_factor: f64,
    /// Divergence test: a tool-mount deflection above this (m of translation, or rad
    /// of rotation) is a divergence (> 0). Default 0.05.
    pub divergence_deflection: f64,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            physics_rate_hz: 1000.0,
            servo_stiffness: 1e5,
            servo_damping: 600.0,
            servo_max_force: 100.0,
            servo_rot_stiffness: 1000.0,
            servo_rot_damping: 4.0,
            servo_max_torque: 20.0,
            encoder_resolution_m: 1e-5,
            encoder_resolution_rad: 1e-5,
            tool_stiffness_n_per_m: 2e4,
            tool_rot_stiffness_nm_per_rad: 50.0,
            tool_damping_n_s_per_m: 40.0,
            tool_rot_damping_nm_s_per_rad: 0.05,
            ft_noise_n: 0.05,
            ft_bias_n: [0.0; 3],
            ft_torque_noise_nm: 0.001,
            handle_point_tool_m: None,
            contact_prediction_m: 5e-5,
            contact_natural_frequency_hz: 500.0,
            contact_damping_ratio: 5.0,
            collider_piece_length_m: 0.004,
            seed: 0,
            missing_inertia_mass_kg: 0.2,
            missing_inertia_radius_m: 0.05,
            gravity_robot_m_s2: [0.0; 3],
            solver_iterations: 1,
            divergence_speed_factor: 100.0,
            divergence_deflection: 0.05,
        }
    }
}

impl SimSettings {
    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), SimSetupError> {
        let field = |field: &'static str, value: f64, reason: &'static str| {
            Err(SimSetupError::Field {
                field,
                value,
                reason,
            })
        };
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                field(name, v, "must be finite and > 0")
            }
        };
        let non_negative = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                field(name, v, "must be finite and >= 0")
            }
        };
        positive("physics_rate_hz", self.physics_rate_hz)?;
        positive("servo_stiffness", self.servo_stiffness)?;
        non_negative("servo_damping", self.servo_damping)?;
        positive("servo_max_force", self.servo_max_force)?;
        positive("servo_rot_stiffness", self.servo_rot_stiffness)?;
        non_negative("servo_rot_damping", self.servo_rot_damping)?;
        positive("servo_max_torque", self.servo_max_torque)?;
        positive("encoder_resolution_m", self.encoder_resolution_m)?;
        positive("encoder_resolution_rad", self.encoder_resolution_rad)?;
        positive("tool_stiffness_n_per_m", self.tool_stiffness_n_per_m)?;
        positive(
            "tool_rot_stiffness_nm_per_rad",
            self.tool_rot_stiffness_nm_per_rad,
        )?;
        non_negative("tool_damping_n_s_per_m", self.tool_damping_n_s_per_m)?;
        non_negative(
            "tool_rot_damping_nm_s_per_rad",
            self.tool_rot_damping_nm_s_per_rad,
        )?;
        non_negative("ft_noise_n", self.ft_noise_n)?;
        non_negative("ft_torque_noise_nm", self.ft_torque_noise_nm)?;
        for v in self.ft_bias_n {
            if !v.is_finite() {
                return field("ft_bias_n", v, "must be finite");
            }
        }
        if let Some(p) = self.handle_point_tool_m {
            for v in p {
                if !v.is_finite() {
                    return field("handle_point_tool_m", v, "must be finite");
                }
            }
        }
        positive("contact_prediction_m", self.contact_prediction_m)?;
        positive(
            "contact_natural_frequency_hz",
            self.contact_natural_frequency_hz,
        )?;
        positive("contact_damping_ratio", self.contact_damping_ratio)?;
        positive("collider_piece_length_m", self.collider_piece_length_m)?;
        positive("missing_inertia_mass_kg", self.missing_inertia_mass_kg)?;
        positive("missing_inertia_radius_m", self.missing_inertia_radius_m)?;
        for v in self.gravity_robot_m_s2 {
            if !v.is_finite() {
                return field("gravity_robot_m_s2", v, "must be finite");
            }
        }
        if !(1..=16).contains(&self.solver_iterations) {
            return field(
                "solver_iterations",
                self.solver_iterations as f64,
                "must be in 1..=16",
            );
        }
        if !(self.divergence_speed_factor.is_finite() && self.divergence_speed_factor > 1.0) {
            return field(
                "divergence_speed_factor",
                self.divergence_speed_factor,
                "must be finite and > 1",
            );
        }
        positive("divergence_deflection", self.divergence_deflection)?;
        Ok(())
    }

    /// Physics step (s).
    pub fn dt_s(&self) -> f64 {
        1.0 / self.physics_rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_fields_are_named() {
        assert_eq!(SimSettings::default().validate(), Ok(()));
        let s = SimSettings {
            servo_rot_damping: -1.0,
            ..SimSettings::default()
        };
        match s.validate() {
            Err(SimSetupError::Field { field, value, .. }) => {
                assert_eq!((field, value), ("servo_rot_damping", -1.0));
            }
            other => panic!("{other:?}"),
        }
        let s = SimSettings {
            ft_bias_n: [0.0, f64::NAN, 0.0],
            ..SimSettings::default()
        };
        assert!(matches!(
            s.validate(),
            Err(SimSetupError::Field {
                field: "ft_bias_n",
                ..
            })
        ));
    }

    #[test]
    fn toml_with_unknown_field_is_rejected() {
        let ok: SimSettings = toml::from_str("physics_rate_hz = 2000.0\nseed = 7").expect("parses");
        assert_eq!((ok.physics_rate_hz, ok.seed), (2000.0, 7));
        assert!(toml::from_str::<SimSettings>("servo_stifness = 1.0").is_err());
    }
}
