//! The upper body of the `locomotion` backend while it stands: QP IK (the `ik` crate) of both hand
//! tracking frames towards their targets and, when asked, of the head's orientation with the waist, the
//! pelvis and legs where they are measured (the walking policy owns them), plus the gravity torque of the
//! joints it moves at the commanded pose as feed-forward (the policy's soft gains alone let a leaned torso
//! sag by half a radian).
//!
//! Each tick is one velocity-limited QP step from the arm pose commanded last tick (not the measured one:
//! the soft arm gains the policy was trained with lag under gravity, and stepping from the lagging pose
//! would wind the command up). The non-arm joints carry a posture cost `frozen_cost` that keeps the QP
//! from moving them; what it would have moved them by is discarded.

use ik::kinematics::{Base, Model};
use ik::{
    solve_ik, Configuration, ConfigurationLimit, FrameTask, IkError, Limit, PostureTask, Task,
    VelocityLimit,
};
use nalgebra::{DVector, Isometry3};
use std::ops::Range;
use std::sync::Arc;

use crate::g1::NUM_JOINTS;

/// Motor indices of the left and right arm (shoulder pitch .. wrist yaw).
pub const LEFT_ARM: Range<usize> = 15..22;
pub const RIGHT_ARM: Range<usize> = 22..29;
/// Joints of one arm.
pub const ARM_JOINTS: usize = 7;
/// A left-arm joint angle times this is the mirrored right-arm angle (the G1's sagittal symmetry:
/// rolls and yaws change sign, pitches and the elbow do not).
pub const ARM_MIRROR: [f64; ARM_JOINTS] = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0];
/// Motor indices of the waist (yaw, roll, pitch).
pub const WAIST: Range<usize> = 12..15;
pub const GRAVITY_M_S2: f64 = 9.81;

#[cfg(test)]
fn is_arm(i: usize) -> bool {
    LEFT_ARM.contains(&i) || RIGHT_ARM.contains(&i)
}

#[derive(Debug, Clone, PartialEq)]
pub struct ArmCosts {
    pub hand_position: f64,
    pub hand_orientation: f64,
    /// Head tracking frame orientation (with the waist), when the waist is moved.
    pub head_orientation: f64,
    /// Pull of the arm joints towards the rest pose (null space).
    pub rest_posture: f64,
    /// Posture cost that holds the joints the arms do not own.
    pub frozen_cost: f64,
    pub lm_damping: f64,
    pub damping: f64,
    /// Not a cost but a limit: the arm and waist joints the IK moves turn no faster than this (rad/s), below
    /// the motors' own limits; `None`: the motors' limits. Raised at the motors' speed, an arm reaching up to
    /// a high shelf pushed the torso back faster than the walking policy recovers (shoulder pitch commanded
    /// at 3 rad/s, then the G1 fell backwards).
    pub max_joint_speed_rad_s: Option<f64>,
}

impl Default for ArmCosts {
    fn default() -> Self {
        ArmCosts {
            hand_position: 1.0,
            hand_orientation: 0.05,
            head_orientation: 0.5,
            rest_posture: 0.02,
            frozen_cost: 100.0,
            lm_damping: 0.5,
            damping: 1e-3,
            max_joint_speed_rad_s: None,
        }
    }
}

/// The arm joints and their feed-forward for one tick (motor order; non-arm entries are zero).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmCommand {
    pub q: [f64; NUM_JOINTS],
    /// Joint torque that holds the arms against gravity at `q` (N·m).
    pub gravity_torque: [f64; NUM_JOINTS],
}

pub struct ArmReach {
    configuration: Configuration,
    left_hand: usize,
    right_hand: usize,
    head: usize,
    rest: [f64; NUM_JOINTS],
    costs: ArmCosts,
    velocity_limit: VelocityLimit,
    commanded: Option<[f64; NUM_JOINTS]>,
    total_mass_kg: f64,
}

impl ArmReach {
    /// `model` in motor joint order; `rest` the arm pose the null space pulls towards (the policy's default).
    pub fn new(
        model: Arc<Model>,
        rest: [f64; NUM_JOINTS],
        costs: ArmCosts,
    ) -> Result<Self, IkError> {
        if model.dof_count() != NUM_JOINTS {
            return Err(IkError::Input(format!(
                "the arm model needs {NUM_JOINTS} joints in motor order, has {}",
                model.dof_count()
            )));
        }
        let mut velocity_limit = VelocityLimit::from_model(&model);
        if let Some(cap) = costs.max_joint_speed_rad_s {
            if !(cap.is_finite() && cap > 0.0) {
                return Err(IkError::Input(format!(
                    "max_joint_speed_rad_s must be a positive speed, not {cap}"
                )));
            }
            for i in LEFT_ARM.chain(RIGHT_ARM).chain(WAIST) {
                velocity_limit.max_velocity[i] = velocity_limit.max_velocity[i].min(cap);
            }
        }
        let configuration = Configuration::new_clamped(
            model.clone(),
            Base::Fixed,
            Isometry3::identity(),
            DVector::from_column_slice(&rest),
        )?;
        Ok(ArmReach {
            left_hand: configuration.frame("left_hand_track")?,
            head: configuration.frame("head_track")?,
            right_hand: configuration.frame("right_hand_track")?,
            velocity_limit,
            total_mass_kg: model.total_mass_kg(),
            configuration,
            rest,
            costs,
            commanded: None,
        })
    }

    /// The pose of frame `to` in frame `from` at the rest configuration (for frames fixed to one link, the
    /// same at any configuration).
    pub fn rest_offset(&self, from: &str, to: &str) -> Result<Isometry3<f64>, IkError> {
        let mut c = self.configuration.clone();
        c.set(
            Isometry3::identity(),
            &DVector::from_column_slice(&self.rest),
        )?;
        Ok(c.frame_pose(c.frame(from)?).inverse() * c.frame_pose(c.frame(to)?))
    }

    /// The next command starts from the measured arms (after an enable, or a fall).
    pub fn reset(&mut self) {
        self.commanded = None;
    }

    /// One QP step of `dt_s` towards the hand targets (world) and, with `head_target`, the head's
    /// orientation through the waist; the pelvis (world) and the other joints as measured.
    ///
    /// `left_target`/`right_target` `None` leaves that arm as measured (not moved, no feed-forward).
    pub fn step(
        &mut self,
        pelvis: &Isometry3<f64>,
        measured_q: &[f64; NUM_JOINTS],
        left_target: Option<&Isometry3<f64>>,
        right_target: Option<&Isometry3<f64>>,
        head_target: Option<&nalgebra::UnitQuaternion<f64>>,
        dt_s: f64,
    ) -> Result<ArmCommand, IkError> {
        let (left_owned, right_owned) = (left_target.is_some(), right_target.is_some());
        let owned = |i: usize| {
            (left_owned && LEFT_ARM.contains(&i))
                || (right_owned && RIGHT_ARM.contains(&i))
                || (head_target.is_some() && WAIST.contains(&i))
        };
        let start: [f64; NUM_JOINTS] = std::array::from_fn(|i| match &self.commanded {
            Some(c) if owned(i) => c[i],
            _ => measured_q[i],
        });
        let (lower, upper) = self.configuration.joint_limits();
        let start = DVector::from_iterator(
            NUM_JOINTS,
            (0..NUM_JOINTS).map(|i| start[i].clamp(lower[i], upper[i])),
        );
        self.configuration.set(*pelvis, &start)?;
        let c = &self.costs;
        let hand_task = |frame: usize, target: Option<&Isometry3<f64>>| {
            target.map(|t| {
                FrameTask::new(frame, *t, c.hand_position, c.hand_orientation)
                    .with_lm_damping(c.lm_damping)
            })
        };
        let left = hand_task(self.left_hand, left_target);
        let right = hand_task(self.right_hand, right_target);
        let posture = PostureTask {
            target: DVector::from_iterator(
                NUM_JOINTS,
                (0..NUM_JOINTS).map(|i| if owned(i) { self.rest[i] } else { start[i] }),
            ),
            cost: DVector::from_iterator(
                NUM_JOINTS,
                (0..NUM_JOINTS).map(|i| {
                    if owned(i) {
                        c.rest_posture
                    } else {
                        c.frozen_cost
                    }
                }),
            ),
            gain: 1.0,
        };
        let head = head_target.map(|r| {
            let mut t = ik::OrientationTask::new(self.head, *r, c.head_orientation);
            t.lm_damping = c.lm_damping;
            t
        });
        let mut tasks: Vec<&dyn Task> = vec![&posture];
        for t in [&left, &right].into_iter().flatten() {
            tasks.push(t);
        }
        if let Some(h) = &head {
            tasks.push(h);
        }
        let joint_limit = ConfigurationLimit::default();
        let limits: [&dyn Limit; 2] = [&joint_limit, &self.velocity_limit];
        let velocity = solve_ik(&self.configuration, &tasks, &limits, dt_s, c.damping)?;
        // Only the owned joints move: the rest stays as measured.
        let mut arms_only = velocity;
        for i in (0..NUM_JOINTS).filter(|i| !owned(*i)) {
            arms_only[i] = 0.0;
        }
        self.configuration.integrate_inplace(&arms_only, dt_s)?;
        let q_next = self.configuration.q();
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|i| q_next[i]);
        // Gravity: the potential M·g·z_com; the torque that holds joint j is M·g·∂z_com/∂q_j.
        let com_jacobian = self.configuration.com_jacobian()?;
        let gravity_torque: [f64; NUM_JOINTS] = std::array::from_fn(|j| {
            if owned(j) {
                self.total_mass_kg * GRAVITY_M_S2 * com_jacobian[(2, j)]
            } else {
                0.0
            }
        });
        self.commanded = Some(q);
        Ok(ArmCommand { q, gravity_torque })
    }

    /// World poses of both hand tracking frames for `pelvis` (world) and joints `q` (motor order).
    pub fn hand_poses_at(
        &self,
        pelvis: &Isometry3<f64>,
        q: &[f64; NUM_JOINTS],
    ) -> Result<(Isometry3<f64>, Isometry3<f64>), IkError> {
        let mut c = self.configuration.clone();
        let (lower, upper) = c.joint_limits();
        let q = DVector::from_iterator(
            NUM_JOINTS,
            (0..NUM_JOINTS).map(|i| q[i].clamp(lower[i], upper[i])),
        );
        c.set(*pelvis, &q)?;
        Ok((
            *c.frame_pose(self.left_hand),
            *c.frame_pose(self.right_hand),
        ))
    }

    /// World pose of a hand tracking frame at the last commanded configuration.
    pub fn hand_poses(&self) -> (Isometry3<f64>, Isometry3<f64>) {
        (
            *self.configuration.frame_pose(self.left_hand),
            *self.configuration.frame_pose(self.right_hand),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::g1::JOINT_NAMES;
    use crate::locomotion::HOLOSOMA_G1_29DOF;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn model() -> Arc<Model> {
        let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");
        Arc::new(
            Model::from_urdf_file(urdf)
                .unwrap()
                .with_joint_order(&JOINT_NAMES)
                .unwrap(),
        )
    }

    fn pelvis() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(1.0, -0.5, 0.78),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4),
        )
    }

    #[test]
    fn the_hands_reach_their_targets_and_nothing_but_the_arms_moves() {
        let rest = HOLOSOMA_G1_29DOF.default_q;
        let mut arms = ArmReach::new(model(), rest, ArmCosts::default()).unwrap();
        let pelvis = pelvis();
        let mut measured = rest;
        measured[3] = 0.9; // a bent left knee, as the policy might have it
                           // Targets: both hands 0.35 m ahead of the pelvis at chest height, in the pelvis' heading frame.
        let left = pelvis * Isometry3::translation(0.35, 0.2, 0.25);
        let right = pelvis * Isometry3::translation(0.35, -0.2, 0.25);
        let mut command = None;
        for _ in 0..150 {
            command = Some(
                arms.step(&pelvis, &measured, Some(&left), Some(&right), None, 0.02)
                    .unwrap(),
            );
        }
        let command = command.unwrap();
        let (l, r) = arms.hand_poses();
        let el = (l.translation.vector - left.translation.vector).norm();
        let er = (r.translation.vector - right.translation.vector).norm();
        assert!(el < 0.02 && er < 0.02, "hand errors {el:.3} {er:.3} m");
        for i in (0..NUM_JOINTS).filter(|i| !is_arm(*i)) {
            assert_eq!(command.q[i], measured[i], "joint {} moved", JOINT_NAMES[i]);
            assert_eq!(command.gravity_torque[i], 0.0);
        }
    }

    #[test]
    fn the_gravity_torque_of_an_arm_held_out_lifts_it() {
        let rest = HOLOSOMA_G1_29DOF.default_q;
        let mut arms = ArmReach::new(model(), rest, ArmCosts::default()).unwrap();
        let upright = Isometry3::translation(0.0, 0.0, 0.78);
        // Hold the left arm straight forward: shoulder pitch −π/2 raises it (URDF: pitch about +y).
        let mut measured = rest;
        measured[15] = -std::f64::consts::FRAC_PI_2;
        measured[18] = 0.0;
        // Targets where the hands are: the step keeps the pose and reports its gravity torque.
        arms.configuration
            .set(upright, &DVector::from_column_slice(&measured))
            .unwrap();
        let (l, r) = arms.hand_poses();
        let c = arms
            .step(&upright, &measured, Some(&l), Some(&r), None, 0.02)
            .unwrap();
        // Roughly the arm's weight (≈ 2.5 kg incl. hand) at half its length (≈ 0.25 m): 4–9 N·m,
        // and a negative shoulder-pitch torque lifts a forward arm (rotation about +y lowers it).
        let t = c.gravity_torque[15];
        assert!(
            (-9.0..-3.0).contains(&t),
            "shoulder pitch torque {t:.2} N·m"
        );
        // The right arm hangs near its rest pose: a small torque.
        assert!(c.gravity_torque[22].abs() < t.abs());
    }

    #[test]
    fn with_a_head_target_the_waist_pitches_the_torso_and_holds_it_against_gravity() {
        let rest = HOLOSOMA_G1_29DOF.default_q;
        let mut arms = ArmReach::new(model(), rest, ArmCosts::default()).unwrap();
        let pelvis = Isometry3::translation(0.0, 0.0, 0.76);
        let lean = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3);
        let left = pelvis * Isometry3::translation(0.45, 0.2, 0.2);
        let right = pelvis * Isometry3::translation(0.45, -0.2, 0.2);
        let mut c = None;
        for _ in 0..150 {
            c = Some(
                arms.step(&pelvis, &rest, Some(&left), Some(&right), Some(&lean), 0.02)
                    .unwrap(),
            );
        }
        let c = c.unwrap();
        assert!(
            (0.15..0.35).contains(&c.q[14]),
            "waist pitch {:.3}",
            c.q[14]
        );
        // Leaning forward, the upper body's weight pulls the torso down: the hold torque is negative
        // about +y (positive pitch leans forward) and far above the arms' few N·m.
        assert!(
            c.gravity_torque[14] < -5.0,
            "waist pitch torque {:.1}",
            c.gravity_torque[14]
        );
        assert_eq!(c.q[..12], rest[..12], "a leg joint moved");
    }

    #[test]
    fn a_joint_speed_cap_slows_every_arm_joint_and_the_hand_still_arrives() {
        // A hand raised from the side to above the shoulder (a high shelf): uncapped, some joint moves far
        // faster than 1 rad/s; capped, no arm joint changes by more than 1 rad/s x dt in any tick.
        let rest = HOLOSOMA_G1_29DOF.default_q;
        let pelvis = pelvis();
        let target = pelvis * Isometry3::translation(0.3, 0.2, 0.65);
        let dt_s = 0.02;
        let run = |cap: Option<f64>| {
            let costs = ArmCosts {
                max_joint_speed_rad_s: cap,
                ..ArmCosts::default()
            };
            let mut arms = ArmReach::new(model(), rest, costs).unwrap();
            let mut previous = rest;
            let mut fastest = 0.0_f64;
            for _ in 0..250 {
                let c = arms
                    .step(&pelvis, &rest, Some(&target), None, None, dt_s)
                    .unwrap();
                for i in LEFT_ARM {
                    fastest = fastest.max((c.q[i] - previous[i]).abs() / dt_s);
                }
                previous = c.q;
            }
            let (l, _) = arms.hand_poses();
            (
                fastest,
                (l.translation.vector - target.translation.vector).norm(),
            )
        };
        let (free_speed, _) = run(None);
        assert!(
            free_speed > 2.0,
            "uncapped, the fastest joint {free_speed:.2} rad/s"
        );
        let (capped_speed, error) = run(Some(1.0));
        assert!(
            capped_speed <= 1.0 + 1e-6,
            "capped, {capped_speed:.3} rad/s"
        );
        assert!(error < 0.03, "hand {error:.3} m off after 5 s");
        assert!(ArmReach::new(
            model(),
            rest,
            ArmCosts {
                max_joint_speed_rad_s: Some(0.0),
                ..ArmCosts::default()
            }
        )
        .is_err());
    }
}
