//! The standing body of the `locomotion` backend when a reach needs more than the walking policy can
//! do: the policy stands at one fixed height and cannot squat, so a goal on a low stool stays 0.1 m
//! below the hand. Crouching, the legs, waist and arms follow the whole-body kinematic tracker with
//! both feet pinned where they stand and the centre of mass over them, as joint-space PD with the
//! static gravity torque fed forward; rising, the joints return to the policy's default pose, and the
//! policy takes over again from there, as it does when the gantry lets go.
//!
//! Two pieces live here, both without DDS or the policy: the feed-forward of a body standing on two
//! feet ([`standing_gravity_torque`]) and the rules that decide when to crouch and when to rise
//! ([`CrouchRules`]). `locomotion_controller` runs them.

use ik::kinematics::ReferenceFrame;
use ik::{Configuration, IkError};
use nalgebra::{DMatrix, DVector, Isometry3};

use crate::arm_reach::GRAVITY_M_S2;
use crate::g1::NUM_JOINTS;
use crate::kinematic_tracker::TrackerCosts;

/// Floating-base velocity coordinates before the joints (linear, angular).
const BASE_DOF: usize = 6;
/// Unknowns of one foot's contact wrench (force and moment, world axes).
const WRENCH: usize = 6;

/// When the standing body crouches and rises, and how hard it holds the pose.
#[derive(Debug, Clone, PartialEq)]
pub struct CrouchConfig {
    /// Crouch at all (false, the default: a low reach stays what the standing policy allows). Off by
    /// default because it is not yet safe: a 0.2 m squat in place holds (tests/wbc/test_locomotion.py),
    /// but in the 24 physics trials the deep crouches of a reach with one arm out tipped back over the
    /// heels (README, "The 24 trials in physics"). Joint PD with gravity feed-forward has no balance
    /// feedback; a centre-of-mass loop on the posture made it worse (docs/locomotion.md).
    pub enabled: bool,
    /// Crouch once the head target's waist (`head_link`) is this far below where the waist stands (m).
    pub enter_drop_m: f64,
    /// Rise once it is back within this of the standing height (m); below `enter_drop_m`, so a target
    /// at the threshold does not crouch and rise in turn.
    pub exit_drop_m: f64,
    /// Rise (and then walk) once the head target's waist is this far horizontally from the measured
    /// waist (m): a goal elsewhere is walked to, never reached by dragging the pinned feet.
    pub exit_distance_m: f64,
    /// The policy must have stood (zero command) this long, with the waist slower than
    /// `settle_speed_m_s`, before the body crouches: a crouch begun while the last step still carried
    /// the body forward fell over its toes (measured: 0.5 m/s at the switch, down within 0.7 s).
    pub settle_s: f64,
    pub settle_speed_m_s: f64,
    /// Time to blend from the policy's joint targets to the tracker's, and back to the default pose (s).
    pub blend_s: f64,
    /// Gains while crouched: the policy's, times these, at most `max_kp`. The policy's gains were
    /// trained for a body the policy balances; held by joint PD alone, every joint must out-stiffen the
    /// gravity it carries (measured on a 0.2 m squat in physics: at ×1.5 the waist and hips yielded and
    /// the G1 tipped back over its heels within 2 s; at ×3, capped at 200, it held with at most 10.7° of tilt).
    pub kp_scale: f64,
    pub kd_scale: f64,
    /// Crouched, each ankle (pitch and roll) is at least this many times as stiff as half the body's
    /// gravitational stiffness as an inverted pendulum over the feet, M·g·h/2 (h: the centre of mass
    /// above the ankles): without a policy balancing it, joint PD alone holds the body up only if the
    /// ankles out-stiffen gravity (measured: at the policy's ankle gains ×1.5, 86 N·m/rad against
    /// M·g·h ≈ 190, the crouched G1 tipped over its toes within 1.5 s). Capped at `max_kp`.
    pub ankle_stiffness_margin: f64,
    /// The highest stiffness a crouched joint gets (N·m/rad): `g1_bridge`'s `kp_max`, which clamps
    /// (and counts) anything above it.
    pub max_kp: f64,
    /// Weight of the contact moments against the contact forces in the feed-forward's split of the
    /// body's weight between the feet (m²: a moment of 1 N·m costs as much as a force of 1/√w N).
    pub contact_moment_weight_m2: f64,
    /// The whole-body tracker's costs while crouched (its centre-of-mass cost keeps the balance).
    pub tracker: TrackerCosts,
}

impl Default for CrouchConfig {
    fn default() -> Self {
        CrouchConfig {
            enabled: false,
            enter_drop_m: 0.06,
            exit_drop_m: 0.03,
            exit_distance_m: 0.2,
            settle_s: 0.6,
            settle_speed_m_s: 0.05,
            blend_s: 1.0,
            kp_scale: 3.0,
            kd_scale: 2.0,
            contact_moment_weight_m2: 100.0,
            ankle_stiffness_margin: 1.5,
            max_kp: 200.0,
            tracker: TrackerCosts {
                com: 5.0,
                ..TrackerCosts::default()
            },
        }
    }
}

impl CrouchConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("crouch.enter_drop_m", self.enter_drop_m),
            ("crouch.exit_distance_m", self.exit_distance_m),
            ("crouch.blend_s", self.blend_s),
            ("crouch.settle_s", self.settle_s),
            ("crouch.settle_speed_m_s", self.settle_speed_m_s),
            ("crouch.kp_scale", self.kp_scale),
            ("crouch.kd_scale", self.kd_scale),
            (
                "crouch.contact_moment_weight_m2",
                self.contact_moment_weight_m2,
            ),
            ("crouch.ankle_stiffness_margin", self.ankle_stiffness_margin),
            ("crouch.max_kp", self.max_kp),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0 (got {v})"));
            }
        }
        if !(self.exit_drop_m.is_finite()
            && self.exit_drop_m >= 0.0
            && self.exit_drop_m < self.enter_drop_m)
        {
            return Err(format!(
                "crouch.exit_drop_m must lie in [0, crouch.enter_drop_m = {}) (got {})",
                self.enter_drop_m, self.exit_drop_m
            ));
        }
        Ok(())
    }
}

/// What the standing body should do this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Posture {
    /// The walking policy's own stance.
    Policy,
    Crouch,
}

/// The crouch and rise rules on the head target's waist against the waist measured standing.
#[derive(Debug, Clone, PartialEq)]
pub struct CrouchRules<'a> {
    pub config: &'a CrouchConfig,
}

impl CrouchRules<'_> {
    /// `now`: the current posture; `standing_waist_z_m`: where the waist is when the policy stands;
    /// `target_waist`, `measured_waist`: `head_link` in world; `settled`: the policy has stood still
    /// for `settle_s` (see [`Settling`]).
    pub fn next(
        &self,
        now: Posture,
        settled: bool,
        standing_waist_z_m: f64,
        target_waist: &Isometry3<f64>,
        measured_waist: &Isometry3<f64>,
    ) -> Posture {
        let c = self.config;
        if !c.enabled {
            return Posture::Policy;
        }
        let drop_m = standing_waist_z_m - target_waist.translation.z;
        let away_m =
            (target_waist.translation.vector.xy() - measured_waist.translation.vector.xy()).norm();
        match now {
            Posture::Policy if settled && drop_m > c.enter_drop_m && away_m < c.exit_distance_m => {
                Posture::Crouch
            }
            Posture::Crouch if drop_m < c.exit_drop_m || away_m >= c.exit_distance_m => {
                Posture::Policy
            }
            other => other,
        }
    }
}

/// How long the policy has stood still: zero command, not travelling, and the waist's horizontal
/// speed (from consecutive measurements) below `settle_speed_m_s`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Settling {
    still_for_s: f64,
    last_waist_xy: Option<nalgebra::Vector2<f64>>,
}

impl Settling {
    /// Updates with one tick; true once still for `settle_s`.
    pub fn update(
        &mut self,
        config: &CrouchConfig,
        standing: bool,
        measured_waist: &Isometry3<f64>,
        dt_s: f64,
    ) -> bool {
        let xy = measured_waist.translation.vector.xy();
        let speed_m_s = self
            .last_waist_xy
            .map(|last| (xy - last).norm() / dt_s.max(f64::EPSILON))
            .unwrap_or(f64::INFINITY);
        self.last_waist_xy = Some(xy);
        if standing && speed_m_s < config.settle_speed_m_s {
            self.still_for_s += dt_s;
        } else {
            self.still_for_s = 0.0;
        }
        self.still_for_s >= config.settle_s
    }

    pub fn reset(&mut self) {
        *self = Settling::default();
    }
}

/// Motor indices of the ankles (left pitch, roll; right pitch, roll).
pub const ANKLES: [usize; 4] = [4, 5, 10, 11];

/// The stiffness each ankle needs to hold `configuration` up on its feet (N·m/rad): the body as an
/// inverted pendulum over the ankles has gravitational stiffness M·g·h; the two ankles share it, times
/// `margin`, at most `max_kp`.
pub fn ankle_stiffness(
    configuration: &Configuration,
    feet: [usize; 2],
    margin: f64,
    max_kp: f64,
) -> f64 {
    let ankles_z = 0.5
        * (configuration.frame_pose(feet[0]).translation.z
            + configuration.frame_pose(feet[1]).translation.z);
    let height_m = (configuration.com().z - ankles_z).max(0.0);
    let mass_kg = configuration.model().total_mass_kg();
    (margin * mass_kg * GRAVITY_M_S2 * height_m / 2.0).min(max_kp)
}

/// Joint torques (motor order) that hold `configuration` (floating base) still against gravity while
/// it stands on the two foot frames `feet`: the body's weight is split between the feet's contact
/// wrenches by the smallest weighted norm that balances the base (forces preferred to moments by
/// `moment_weight_m2`), and each joint carries what is left, τ = G_j − J_cjᵀ f (static equilibrium:
/// G = Sᵀτ + J_cᵀ f, G the generalised gravity force M·g·∂z_com/∂q).
pub fn standing_gravity_torque(
    configuration: &Configuration,
    feet: [usize; 2],
    moment_weight_m2: f64,
) -> Result<[f64; NUM_JOINTS], IkError> {
    let nv = configuration.nv();
    if nv != BASE_DOF + NUM_JOINTS {
        return Err(IkError::Input(format!(
            "standing gravity torque needs a floating base and {NUM_JOINTS} joints, the configuration has {nv} velocities"
        )));
    }
    let mass_kg = configuration.model().total_mass_kg();
    let com_jacobian = configuration.com_jacobian()?;
    let gravity = DVector::from_fn(nv, |i, _| mass_kg * GRAVITY_M_S2 * com_jacobian[(2, i)]);
    // Contact Jacobian, both feet stacked: 12 × nv.
    let mut contact = DMatrix::zeros(2 * WRENCH, nv);
    for (k, foot) in feet.iter().enumerate() {
        let j = configuration.frame_jacobian(*foot, ReferenceFrame::WorldAligned)?;
        contact.rows_mut(k * WRENCH, WRENCH).copy_from(&j);
    }
    // Base rows: A f = G_b with A = J_cbᵀ (6 × 12). Weighted minimum norm: f = W⁻¹Aᵀ (A W⁻¹ Aᵀ)⁻¹ G_b.
    let a = contact.columns(0, BASE_DOF).transpose();
    let w_inv = DVector::from_fn(2 * WRENCH, |i, _| {
        if i % WRENCH < 3 {
            1.0
        } else {
            1.0 / moment_weight_m2
        }
    });
    let a_w = DMatrix::from_fn(BASE_DOF, 2 * WRENCH, |r, c| a[(r, c)] * w_inv[c]);
    let normal = &a_w * a.transpose();
    let g_base = gravity.rows(0, BASE_DOF).into_owned();
    let multipliers = normal.cholesky().map(|c| c.solve(&g_base)).ok_or_else(|| {
        IkError::Input("the feet cannot carry the base (singular contact Jacobian)".into())
    })?;
    let wrenches = a_w.transpose() * multipliers;
    let torque = gravity.rows(BASE_DOF, NUM_JOINTS)
        - contact.columns(BASE_DOF, NUM_JOINTS).transpose() * wrenches;
    Ok(std::array::from_fn(|i| torque[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ik::kinematics::{Base, Model};
    use nalgebra::Translation3;
    use std::sync::Arc;

    const LEFT_KNEE: usize = 3;
    const RIGHT_KNEE: usize = 9;
    const LEFT_ANKLE_PITCH: usize = 4;

    use crate::g1::test_model as model;

    /// The G1 with its legs bent by `knee` rad (hips and ankles sharing the bend so the torso stays upright).
    fn bent(model: &Arc<Model>, knee: f64) -> Configuration {
        let mut q = DVector::zeros(NUM_JOINTS);
        for (hip, kn, ankle) in [(0, 3, 4), (6, 9, 10)] {
            q[hip] = -0.5 * knee;
            q[kn] = knee;
            q[ankle] = -0.5 * knee;
        }
        Configuration::new(model.clone(), Base::Floating, Isometry3::identity(), q).unwrap()
    }

    fn feet(c: &Configuration) -> [usize; 2] {
        [
            c.frame("left_ankle_roll_link").unwrap(),
            c.frame("right_ankle_roll_link").unwrap(),
        ]
    }

    #[test]
    fn the_feed_forward_balances_the_body_on_its_feet() {
        // The base rows of static equilibrium hold: the feet's wrenches carry the whole weight, and what
        // the joints get back from the equation is what each one must hold.
        let model = model();
        let c = bent(&model, 0.8);
        let tau = standing_gravity_torque(&c, feet(&c), 100.0).unwrap();
        assert!(tau.iter().all(|t| t.is_finite()));
        // Symmetric pose: the knees share the load (within the G1's small left-right mass differences).
        assert!(
            (tau[LEFT_KNEE] - tau[RIGHT_KNEE]).abs() < 0.05 * tau[LEFT_KNEE].abs(),
            "{} vs {}",
            tau[LEFT_KNEE],
            tau[RIGHT_KNEE]
        );
        // A bent knee carries the body: a sizeable torque, extending (the URDF's knee flexes positive).
        assert!(tau[LEFT_KNEE] < -5.0, "knee {}", tau[LEFT_KNEE]);
    }

    #[test]
    fn a_deeper_crouch_loads_the_knees_more() {
        let model = model();
        let shallow = bent(&model, 0.6);
        let deep = bent(&model, 1.4);
        let t_shallow = standing_gravity_torque(&shallow, feet(&shallow), 100.0).unwrap();
        let t_deep = standing_gravity_torque(&deep, feet(&deep), 100.0).unwrap();
        assert!(
            t_deep[LEFT_KNEE].abs() > 1.5 * t_shallow[LEFT_KNEE].abs(),
            "{} vs {}",
            t_deep[LEFT_KNEE],
            t_shallow[LEFT_KNEE]
        );
        // Moments cost more than forces: the ankles carry only what the feet's spacing cannot.
        assert!(t_deep[LEFT_ANKLE_PITCH].abs() < t_deep[LEFT_KNEE].abs());
    }

    #[test]
    fn an_arm_holds_the_same_torque_as_on_a_fixed_base() {
        // Above the pelvis the contacts change nothing: a shoulder holds its arm's weight.
        let model = model();
        let mut c = bent(&model, 0.6);
        let mut q = c.q().clone();
        q[15] = -1.2; // left shoulder pitch: the arm forward
        c.set(*c.base(), &q).unwrap();
        let standing = standing_gravity_torque(&c, feet(&c), 100.0).unwrap();
        let fixed = Configuration::new(model.clone(), Base::Fixed, *c.base(), q).unwrap();
        let jac = fixed.com_jacobian().unwrap();
        let m = model.total_mass_kg();
        let expected = m * GRAVITY_M_S2 * jac[(2, 15)];
        assert!(
            (standing[15] - expected).abs() < 1e-6 * expected.abs().max(1.0),
            "{} vs {expected}",
            standing[15]
        );
        assert!(expected.abs() > 1.0);
    }

    fn pose(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            nalgebra::UnitQuaternion::identity(),
        )
    }

    #[test]
    fn crouch_for_a_low_target_rise_when_it_comes_back_or_moves_away() {
        let config = CrouchConfig {
            enabled: true,
            ..CrouchConfig::default()
        };
        let rules = CrouchRules { config: &config };
        let waist = pose(0.0, 0.0, 0.75);
        let low = pose(0.02, 0.0, 0.75 - config.enter_drop_m - 0.01);
        let between = pose(
            0.0,
            0.0,
            0.75 - 0.5 * (config.enter_drop_m + config.exit_drop_m),
        );
        let up = pose(0.0, 0.0, 0.75);
        let elsewhere = pose(config.exit_distance_m + 0.05, 0.0, 0.5);
        assert_eq!(
            rules.next(Posture::Policy, true, 0.75, &low, &waist),
            Posture::Crouch
        );
        // Not while the policy walks: it reaches the place first.
        assert_eq!(
            rules.next(Posture::Policy, false, 0.75, &low, &waist),
            Posture::Policy
        );
        // Settled means still for settle_s with the waist slower than settle_speed_m_s.
        let mut settling = Settling::default();
        let dt = 0.02;
        let ticks = (config.settle_s / dt).ceil() as usize + 1;
        assert!(!(0..ticks).any(|_| settling.update(&config, false, &waist, dt)));
        let settled = (0..ticks).map(|_| settling.update(&config, true, &waist, dt));
        assert!(settled.last().unwrap());
        // A waist still moving from the last step is not settled, however long the command was zero.
        let mut moving = Settling::default();
        let step = 2.0 * config.settle_speed_m_s * dt;
        assert!(!(0..3 * ticks).any(|k| moving.update(
            &config,
            true,
            &pose(step * k as f64, 0.0, 0.75),
            dt
        )));
        // Hysteresis: between the two thresholds the posture stays what it is.
        assert_eq!(
            rules.next(Posture::Crouch, true, 0.75, &between, &waist),
            Posture::Crouch
        );
        assert_eq!(
            rules.next(Posture::Policy, true, 0.75, &between, &waist),
            Posture::Policy
        );
        assert_eq!(
            rules.next(Posture::Crouch, true, 0.75, &up, &waist),
            Posture::Policy
        );
        assert_eq!(
            rules.next(Posture::Crouch, true, 0.75, &elsewhere, &waist),
            Posture::Policy
        );
        assert_eq!(
            rules.next(Posture::Policy, true, 0.75, &elsewhere, &waist),
            Posture::Policy
        );
        let off = CrouchConfig {
            enabled: false,
            ..config.clone()
        };
        let rules = CrouchRules { config: &off };
        assert_eq!(
            rules.next(Posture::Policy, true, 0.75, &low, &waist),
            Posture::Policy
        );
    }

    #[test]
    fn the_ankles_out_stiffen_gravity_and_stay_within_the_bridge_cap() {
        let model = model();
        let c = bent(&model, 0.8);
        let f = feet(&c);
        let kp = ankle_stiffness(&c, f, 1.5, 1e9);
        let h = c.com().z - c.frame_pose(f[0]).translation.z;
        let gravity_stiffness = model.total_mass_kg() * GRAVITY_M_S2 * h;
        assert!(
            (2.0 * kp - 1.5 * gravity_stiffness).abs() < 1e-9,
            "{kp} per ankle against M·g·h {gravity_stiffness}"
        );
        assert!(2.0 * kp > gravity_stiffness);
        assert_eq!(ankle_stiffness(&c, f, 1.5, 50.0), 50.0);
    }

    #[test]
    fn a_config_whose_thresholds_cross_is_refused_naming_the_parameter() {
        let bad = CrouchConfig {
            exit_drop_m: 0.1,
            enter_drop_m: 0.05,
            ..CrouchConfig::default()
        };
        let e = bad.validate().unwrap_err();
        assert!(e.contains("crouch.exit_drop_m"), "{e}");
        assert!(CrouchConfig::default().validate().is_ok());
    }
}
