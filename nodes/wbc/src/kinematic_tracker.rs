//! The `ik` backend: a kinematic whole-body tracker on the floating-base G1 (QP IK of the `ik` crate).
//!
//! Each tick takes one velocity-limited QP step from the configuration it holds towards the three
//! targets: the head tracking frame (pose), both hand tracking frames (position, and orientation at a low
//! cost), feet kept on the ground where the head target puts them, the pelvis upright and turned with the
//! head, the centre of mass over the feet, and a posture regulariser. The feet are placed under the
//! waist the *head target* implies (their standing offsets in its stance frame, see `stance_frame_of`;
//! a kinematic simulation moves the base directly), so the base goes where the head target leads and
//! only there: a hand target far ahead bends the body but does not drag the feet after it (when the
//! feet followed the pelvis, reaching a low stool walked the robot into it). It is the baseline and the controller of the kinematic
//! simulator, never a controller for real hardware.

use ik::kinematics::{Base, Model};
use ik::{
    solve_ik, ComTask, Configuration, ConfigurationLimit, DampingTask, FrameTask, IkError, Limit,
    OrientationTask, PostureTask, Task, VelocityLimit,
};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use std::sync::Arc;

use crate::observation::SiteTargets;

#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerCosts {
    pub head_position: f64,
    pub head_orientation: f64,
    pub hand_position: f64,
    pub hand_orientation: f64,
    pub foot_position: f64,
    pub foot_orientation: f64,
    pub pelvis_orientation: f64,
    pub com: f64,
    pub posture: f64,
    pub damping: f64,
    /// Levenberg–Marquardt damping of the frame tasks (keeps unreachable targets from jerking the body).
    pub lm_damping: f64,
}

impl Default for TrackerCosts {
    fn default() -> Self {
        TrackerCosts {
            head_position: 2.0,
            head_orientation: 0.5,
            hand_position: 1.0,
            hand_orientation: 0.05,
            foot_position: 10.0,
            foot_orientation: 2.0,
            pelvis_orientation: 0.5,
            com: 0.5,
            posture: 0.05,
            damping: 1e-3,
            lm_damping: 0.5,
        }
    }
}

struct Frames {
    head: usize,
    left_hand: usize,
    right_hand: usize,
    left_foot: usize,
    right_foot: usize,
    pelvis: usize,
    /// `head_link` (at the waist) in the head tracking frame: both are fixed on `torso_link`.
    waist_in_head: Isometry3<f64>,
}

/// A foot's pose relative to the stance frame of the head tracking frame (planar offset and yaw),
/// and its height above ground.
#[derive(Debug, Clone, Copy)]
struct FootRest {
    planar_offset: Vector2<f64>,
    height_m: f64,
    rotation_in_yaw_frame: UnitQuaternion<f64>,
}

pub struct KinematicTracker {
    configuration: Configuration,
    frames: Frames,
    posture: DVector<f64>,
    feet: [FootRest; 2],
    /// Feet pinned in world (`pin_feet`): kept there whatever the head target does.
    pinned_feet: Option<[Isometry3<f64>; 2]>,
    velocity_limit: VelocityLimit,
    costs: TrackerCosts,
}

fn yaw(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

fn yaw_rotation(angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
}

impl KinematicTracker {
    /// Starts at the measured configuration (`pelvis` in world, joints in motor order), standing: the
    /// feet's current poses relative to the pelvis are where they are kept.
    pub fn new(
        model: Arc<Model>,
        pelvis: Isometry3<f64>,
        joints: &[f64],
        costs: TrackerCosts,
    ) -> Result<Self, IkError> {
        let configuration = Configuration::new_clamped(
            model.clone(),
            Base::Floating,
            pelvis,
            DVector::from_column_slice(joints),
        )?;
        let frame = |n: &str| configuration.frame(n);
        let frames = Frames {
            head: frame("head_track")?,
            left_hand: frame("left_hand_track")?,
            right_hand: frame("right_hand_track")?,
            left_foot: frame("left_ankle_roll_link")?,
            right_foot: frame("right_ankle_roll_link")?,
            pelvis: frame("pelvis")?,
            waist_in_head: configuration.frame_pose(frame("head_track")?).inverse()
                * configuration.frame_pose(frame("head_link")?),
        };
        let posture = ik::g1::stand_posture(&model)?;
        let velocity_limit = VelocityLimit::from_model(&model);
        let mut tracker = KinematicTracker {
            feet: [FootRest {
                planar_offset: Vector2::zeros(),
                height_m: 0.0,
                rotation_in_yaw_frame: UnitQuaternion::identity(),
            }; 2],
            configuration,
            frames,
            posture,
            pinned_feet: None,
            velocity_limit,
            costs,
        };
        tracker.feet = [
            tracker.foot_rest(tracker.frames.left_foot),
            tracker.foot_rest(tracker.frames.right_foot),
        ];
        Ok(tracker)
    }

    /// The stance frame of a head tracking pose: the ground projection of the waist (`head_link`) that
    /// pose implies, turned with the head's heading. The feet stand in this frame. The waist, not the
    /// head: a reach pitches the torso about the waist, which carries the head forward (0.15 m for a
    /// low stool) but must not walk the feet forward with it (that put the hips into the stool's legs).
    fn stance_frame_of(&self, head: &Isometry3<f64>) -> Isometry3<f64> {
        let waist = head * self.frames.waist_in_head;
        Isometry3::from_parts(
            Translation3::new(waist.translation.x, waist.translation.y, 0.0),
            yaw_rotation(yaw(&head.rotation)),
        )
    }

    fn foot_rest(&self, foot: usize) -> FootRest {
        let yaw_frame = self.stance_frame_of(self.configuration.frame_pose(self.frames.head));
        let pose = self.configuration.frame_pose(foot);
        let local = yaw_frame.inverse() * pose;
        FootRest {
            planar_offset: Vector2::new(local.translation.x, local.translation.y),
            height_m: pose.translation.z,
            rotation_in_yaw_frame: local.rotation,
        }
    }

    /// Where a foot goes for a head target: its standing offset in the target's stance frame.
    fn foot_target(&self, rest: &FootRest, head_target: &Isometry3<f64>) -> Isometry3<f64> {
        let yaw_frame = self.stance_frame_of(head_target);
        let xy = yaw_frame * nalgebra::Point3::new(rest.planar_offset.x, rest.planar_offset.y, 0.0);
        Isometry3::from_parts(
            Translation3::new(xy.x, xy.y, rest.height_m),
            yaw_frame.rotation * rest.rotation_in_yaw_frame,
        )
    }

    /// Keeps both feet where they are now, in world, instead of under the head target: a body that
    /// stands on real feet (the `locomotion` backend's crouch) bends over them, it cannot slide them.
    /// Pinned, the centre of mass is kept over the middle of the soles (`SOLE_CENTRE_IN_ANKLE_ROLL_M`),
    /// not over the ankle joints: the crouched G1 balanced over its ankles tipped back over its heels.
    pub fn pin_feet(&mut self) {
        self.pinned_feet = Some([
            *self.configuration.frame_pose(self.frames.left_foot),
            *self.configuration.frame_pose(self.frames.right_foot),
        ]);
    }

    /// Frame indices of the left and right foot (`left_ankle_roll_link`, `right_ankle_roll_link`).
    pub fn foot_frames(&self) -> [usize; 2] {
        [self.frames.left_foot, self.frames.right_foot]
    }

    /// The configuration the tracker holds (floating base, motor order).
    pub fn configuration(&self) -> &Configuration {
        &self.configuration
    }

    fn foot_goals(&self, head_target: &Isometry3<f64>) -> [Isometry3<f64>; 2] {
        self.pinned_feet.unwrap_or_else(|| {
            [
                self.foot_target(&self.feet[0], head_target),
                self.foot_target(&self.feet[1], head_target),
            ]
        })
    }

    /// One QP step of `dt_s` towards `targets`.
    pub fn step(&mut self, targets: &SiteTargets, dt_s: f64) -> Result<(), IkError> {
        let [left_foot_goal, right_foot_goal] = self.foot_goals(&targets.head);
        let c = &self.costs;
        let lm = c.lm_damping;
        let head = FrameTask::new(
            self.frames.head,
            targets.head,
            c.head_position,
            c.head_orientation,
        )
        .with_lm_damping(lm);
        let left = FrameTask::new(
            self.frames.left_hand,
            targets.left_hand,
            c.hand_position,
            c.hand_orientation,
        )
        .with_lm_damping(lm);
        let right = FrameTask::new(
            self.frames.right_hand,
            targets.right_hand,
            c.hand_position,
            c.hand_orientation,
        )
        .with_lm_damping(lm);
        let left_foot = FrameTask::new(
            self.frames.left_foot,
            left_foot_goal,
            c.foot_position,
            c.foot_orientation,
        );
        let right_foot = FrameTask::new(
            self.frames.right_foot,
            right_foot_goal,
            c.foot_position,
            c.foot_orientation,
        );
        let pelvis = OrientationTask::new(
            self.frames.pelvis,
            yaw_rotation(yaw(&targets.head.rotation)),
            c.pelvis_orientation,
        );
        let lf = self
            .configuration
            .frame_pose(self.frames.left_foot)
            .translation
            .vector;
        let rf = self
            .configuration
            .frame_pose(self.frames.right_foot)
            .translation
            .vector;
        let mid = match self.pinned_feet {
            // Over the middle of the soles, which a real body balances on.
            Some(feet) => {
                let sole =
                    nalgebra::Point3::from(Vector3::from(crate::g1::SOLE_CENTRE_IN_ANKLE_ROLL_M));
                0.5 * ((feet[0] * sole).coords + (feet[1] * sole).coords)
            }
            // A kinematic simulation has no balance to keep: over the ankles, as it always was.
            None => 0.5 * (lf + rf),
        };
        let mut com = ComTask::new(Vector3::new(mid.x, mid.y, 0.0), c.com);
        com.cost.z = 0.0; // height is the head's business
        let posture = PostureTask::new(self.posture.clone(), c.posture);
        let damping = DampingTask { cost: c.damping };
        let tasks: [&dyn Task; 9] = [
            &head,
            &left,
            &right,
            &left_foot,
            &right_foot,
            &pelvis,
            &com,
            &posture,
            &damping,
        ];
        let joint_limits = ConfigurationLimit::default();
        let limits: [&dyn Limit; 2] = [&joint_limits, &self.velocity_limit];
        let v = solve_ik(&self.configuration, &tasks, &limits, dt_s, c.damping)?;
        self.configuration.integrate_inplace(&v, dt_s)
    }

    /// Jumps to a measured state (after a reset of the simulation, or when tracking is re-enabled).
    pub fn reset(&mut self, pelvis: Isometry3<f64>, joints: &[f64]) -> Result<(), IkError> {
        self.configuration
            .set(pelvis, &DVector::from_column_slice(joints))?;
        self.feet = [
            self.foot_rest(self.frames.left_foot),
            self.foot_rest(self.frames.right_foot),
        ];
        if self.pinned_feet.is_some() {
            self.pin_feet();
        }
        Ok(())
    }

    pub fn pelvis(&self) -> &Isometry3<f64> {
        self.configuration.base()
    }

    /// Joint positions in the model's configuration order (motor order for a model built so).
    pub fn joints(&self) -> &[f64] {
        self.configuration.q().as_slice()
    }

    /// Current poses of the three tracked frames.
    pub fn sites(&self) -> SiteTargets {
        SiteTargets {
            head: *self.configuration.frame_pose(self.frames.head),
            left_hand: *self.configuration.frame_pose(self.frames.left_hand),
            right_hand: *self.configuration.frame_pose(self.frames.right_hand),
        }
    }

    pub fn within_limits(&self) -> bool {
        self.configuration.within_limits()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::g1::test_model as model;
    use crate::g1::JOINT_NAMES;

    fn standing(model: &Arc<Model>) -> KinematicTracker {
        let q: Vec<f64> = ik::g1::stand_posture_motor_order().to_vec();
        // Put the feet on the ground: find the pelvis height that does it.
        let probe = KinematicTracker::new(
            model.clone(),
            Isometry3::identity(),
            &q,
            TrackerCosts::default(),
        )
        .unwrap();
        let foot_z = probe
            .configuration
            .frame_pose(probe.frames.left_foot)
            .translation
            .z;
        let ankle_height = 0.035;
        KinematicTracker::new(
            model.clone(),
            Isometry3::translation(0.0, 0.0, ankle_height - foot_z),
            &q,
            TrackerCosts::default(),
        )
        .unwrap()
    }

    fn feet_of(t: &KinematicTracker) -> [Vector3<f64>; 2] {
        [t.frames.left_foot, t.frames.right_foot]
            .map(|f| t.configuration.frame_pose(f).translation.vector)
    }

    /// Neither foot moved 3 cm from `start`.
    fn assert_feet_stayed(t: &KinematicTracker, start: &[Vector3<f64>; 2]) {
        for (now, then) in feet_of(t).iter().zip(start.iter()) {
            assert!(
                (now - then).norm() < 0.03,
                "a foot moved {:.3} m",
                (now - then).norm()
            );
        }
    }

    #[test]
    fn the_base_follows_a_walking_head_target_and_the_feet_stay_on_the_ground() {
        let model = model();
        let mut t = standing(&model);
        let start = t.sites();
        let foot_z = t.configuration.frame_pose(t.frames.left_foot).translation.z;
        let dt = 1.0 / 30.0;
        // The head target walks 1 m forward at 0.3 m/s, turning 0.5 rad; the hands are carried.
        let mut target = start;
        for k in 0..200 {
            let s = ((k as f64) * dt * 0.3).min(1.0);
            let turn = yaw_rotation(0.5 * s);
            let shift = Translation3::new(s, 0.0, 0.0);
            target.head =
                shift * Isometry3::from_parts(start.head.translation, turn * start.head.rotation);
            target.left_hand = shift * start.left_hand;
            target.right_hand = shift * start.right_hand;
            t.step(&target, dt).unwrap();
            assert!(t.within_limits());
        }
        let head = t.sites().head;
        assert!(
            (head.translation.vector - target.head.translation.vector).norm() < 0.03,
            "{head:?}"
        );
        assert!(
            t.pelvis().translation.x > 0.9,
            "the base walked: {}",
            t.pelvis().translation.x
        );
        for foot in [t.frames.left_foot, t.frames.right_foot] {
            assert!(
                (t.configuration.frame_pose(foot).translation.z - foot_z).abs() < 0.01,
                "feet on the ground"
            );
        }
    }

    #[test]
    fn a_hand_target_out_of_reach_does_not_drag_the_feet_after_it() {
        let model = model();
        let mut t = standing(&model);
        let start = t.sites();
        let feet_start = feet_of(&t);
        let mut target = start;
        // The head stays; the hand is asked for 1 m ahead, low (beyond the arm).
        target.right_hand =
            Isometry3::from_parts(Translation3::new(1.2, -0.2, 0.5), start.right_hand.rotation);
        for _ in 0..300 {
            t.step(&target, 1.0 / 30.0).unwrap();
        }
        assert_feet_stayed(&t, &feet_start);
        assert!(t.within_limits());
    }

    #[test]
    fn a_head_target_pitched_forward_about_the_waist_bends_the_body_in_place() {
        let model = model();
        let mut t = standing(&model);
        let start = t.sites();
        let feet_start = feet_of(&t);
        // A reach to a low stool: the torso pitches 20° about the waist and the waist comes down
        // 0.1 m, which carries the head 0.15 m forward.
        let waist = start.head * t.frames.waist_in_head;
        let bent_waist = Translation3::new(0.0, 0.0, -0.1)
            * waist
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 20f64.to_radians());
        let mut target = start;
        target.head = bent_waist * waist.inverse() * start.head;
        assert!(target.head.translation.x - start.head.translation.x > 0.12);
        for _ in 0..300 {
            t.step(&target, 1.0 / 30.0).unwrap();
        }
        assert_feet_stayed(&t, &feet_start);
        let head = t.sites().head.translation.vector;
        assert!(
            (head - target.head.translation.vector).norm() < 0.05,
            "the head is {:.3} m from its target",
            (head - target.head.translation.vector).norm()
        );
        assert!(t.within_limits());
    }

    #[test]
    fn with_pinned_feet_a_head_target_ahead_bends_the_body_over_them() {
        // What the unpinned tracker would walk to (the head 0.3 m ahead) a pinned one leans and
        // crouches towards, the feet and the centre of mass staying where they stood.
        let model = model();
        let mut t = standing(&model);
        // With the costs the locomotion backend's crouch uses (its centre-of-mass cost holds the balance).
        t.costs = crate::crouch::CrouchConfig::default().tracker;
        t.pin_feet();
        let start = t.sites();
        let feet_start = feet_of(&t);
        let mut target = start;
        target.head = Translation3::new(0.3, 0.0, -0.25) * start.head;
        target.right_hand = Isometry3::from_parts(
            Translation3::new(0.45, -0.2, 0.45),
            start.right_hand.rotation,
        );
        for _ in 0..300 {
            t.step(&target, 1.0 / 30.0).unwrap();
        }
        assert_feet_stayed(&t, &feet_start);
        let sole = Vector3::from(crate::g1::SOLE_CENTRE_IN_ANKLE_ROLL_M);
        let mid = 0.5 * (feet_start[0] + feet_start[1]) + sole;
        let com = t.configuration.com();
        assert!(
            (com.xy() - mid.xy()).norm() < 0.02,
            "the centre of mass is not over the soles: {com:?} over {mid:?}"
        );
        assert!(
            t.pelvis().translation.z < 0.7,
            "the pelvis came down: {}",
            t.pelvis().translation.z
        );
        assert!(t.within_limits());
    }

    #[test]
    fn a_hand_reaches_a_low_goal_by_bending() {
        let model = model();
        let mut t = standing(&model);
        let start = t.sites();
        let mut target = start;
        // As the reaching module asks: the head comes down and forward with the hand.
        target.head = Translation3::new(0.1, 0.0, -0.2) * start.head;
        target.right_hand = Isometry3::from_parts(
            Translation3::new(0.45, -0.2, 0.45),
            start.right_hand.rotation,
        );
        for _ in 0..300 {
            t.step(&target, 1.0 / 30.0).unwrap();
        }
        let hand = t.sites().right_hand.translation.vector;
        assert!(
            (hand - target.right_hand.translation.vector).norm() < 0.05,
            "{hand:?}"
        );
        assert!(t.within_limits());
    }

    /// The node's start when the robot state is all zeros (knees straight, a singular leg) with the
    /// head link where the tests' peer puts it: the tracker must step (finite, within limits) and lead
    /// the base to a head target ahead, as the `ik` backend's scenario test expects.
    #[test]
    fn from_the_all_zero_joint_state_the_tracker_steps_and_the_base_follows_the_head() {
        const HEAD_LINK_HEIGHT_M: f64 = 1.193;
        let model = model();
        let q = vec![0.0; JOINT_NAMES.len()];
        let probe = KinematicTracker::new(
            model.clone(),
            Isometry3::identity(),
            &q,
            TrackerCosts::default(),
        )
        .unwrap();
        let head_link = probe.configuration.frame("head_link").unwrap();
        let pelvis = Isometry3::translation(0.0, 0.0, HEAD_LINK_HEIGHT_M)
            * probe.configuration.frame_pose(head_link).inverse();
        let mut t = KinematicTracker::new(model, pelvis, &q, TrackerCosts::default()).unwrap();
        let start = t.sites();
        let dt = 1.0 / 30.0;
        // Hold the measured pose first (no target yet), then the scenario test's target 0.3 m ahead.
        for _ in 0..10 {
            t.step(&start, dt).unwrap();
        }
        let mut target = start;
        for site in [
            &mut target.head,
            &mut target.left_hand,
            &mut target.right_hand,
        ] {
            *site = Translation3::new(0.3, 0.0, 0.0) * *site;
        }
        for _ in 0..90 {
            t.step(&target, dt).unwrap();
            assert!(t.joints().iter().all(|q| q.is_finite()));
            assert!(t.within_limits());
        }
        assert!(
            t.pelvis().translation.x > 0.1,
            "the base moved towards the head target: {}",
            t.pelvis().translation.x
        );
    }
}
