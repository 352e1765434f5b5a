//! The policy's observation, exactly as the original deployment builds it (fact sheet §2.3–2.4).
//!
//! Per tick: the IMU gives gravity in the pelvis frame, from which a tilt-only pelvis orientation is
//! built (the true orientation up to world yaw); forward kinematics from that root and the measured
//! joints gives the 33 observed body poses; each tick's poses are expressed in that tick's own heading
//! frame (7 numbers per body → 231). The last 6 ticks form the state window. The goal part holds the
//! targets pushed 19, 15, 11, 7 and 3 ticks ago, relative to the *measured* head tracking frame (its
//! position and heading), then the scaled joint velocities.

use crate::g1::{HEAD_LINK_TO_HEAD_TRACK_M, NUM_JOINTS, OBSERVED_BODIES};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use std::collections::VecDeque;

/// Ticks in the state window (K).
pub const STATE_FRAMES: usize = 6;
/// Observed bodies.
pub const NUM_BODIES: usize = OBSERVED_BODIES.len();
/// Numbers per body per tick: position (3) and quaternion xyzw (4).
pub const BODY_FEATURES: usize = 7;
/// Numbers per tick in the state window.
pub const STATE_DIM: usize = NUM_BODIES * BODY_FEATURES;
/// Tracked sites in the goal: head, left hand, right hand.
pub const NUM_SITES: usize = 3;

/// The parts of the observation a deployment may tune; the defaults are the original deployment's.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    /// Targets in the goal (H); the checkpoint fixes it (`embed_goal` input width 21·H + 29).
    pub target_history: usize,
    /// Ticks between consecutive targets in the goal (S).
    pub target_stride: usize,
    /// Target positions further than this from the head are pulled in to this distance (m).
    pub max_target_distance_m: f64,
    /// Factor on joint velocities in the goal part.
    pub joint_velocity_scale: f64,
    /// Append the scaled IMU angular velocity (models trained with `--use_omega`).
    pub use_angular_velocity: bool,
    pub angular_velocity_scale: f64,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        ObservationConfig {
            target_history: 5,
            target_stride: 4,
            max_target_distance_m: 5.0,
            joint_velocity_scale: 0.05,
            use_angular_velocity: false,
            angular_velocity_scale: 0.25,
        }
    }
}

impl ObservationConfig {
    /// Length of the goal vector: H·3·3 positions + H·3·4 quaternions + joint velocities (+ 3).
    pub fn goal_dim(&self) -> usize {
        self.target_history * NUM_SITES * 7
            + NUM_JOINTS
            + if self.use_angular_velocity { 3 } else { 0 }
    }
}

/// What the robot reports in one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotState {
    /// IMU orientation as the G1 reports it: (w, x, y, z).
    pub imu_quaternion_wxyz: [f64; 4],
    /// IMU angular velocity (rad/s, body frame).
    pub gyroscope: [f64; 3],
    /// Joint positions (rad) and velocities (rad/s) in motor order.
    pub joint_position: [f64; NUM_JOINTS],
    pub joint_velocity: [f64; NUM_JOINTS],
    /// Pose of the URDF `head_link` in `world` (mocap on the robot, ground truth in simulation).
    pub head_link_in_world: Isometry3<f64>,
}

/// The three commanded tracking-frame poses, in `world`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiteTargets {
    pub head: Isometry3<f64>,
    pub left_hand: Isometry3<f64>,
    pub right_hand: Isometry3<f64>,
}

impl SiteTargets {
    pub fn sites(&self) -> [&Isometry3<f64>; NUM_SITES] {
        [&self.head, &self.left_hand, &self.right_hand]
    }
}

/// Forward kinematics of the observed bodies: world poses of [`OBSERVED_BODIES`] (in that order) for a
/// floating base at `root` (the pelvis) and joints in motor order.
pub trait BodyKinematics {
    fn observed_body_poses(
        &mut self,
        root: &Isometry3<f64>,
        joints: &[f64; NUM_JOINTS],
        out: &mut [Isometry3<f64>; NUM_BODIES],
    );
}

/// One policy input.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// State window, oldest first, unnormalised; slots past `valid_frames` are zero.
    pub state: [[f32; STATE_DIM]; STATE_FRAMES],
    /// Number of filled slots (1..=6); the recurrent net's output is read at `valid_frames − 1`.
    pub valid_frames: usize,
    /// Goal vector ([`ObservationConfig::goal_dim`] numbers).
    pub goal: Vec<f32>,
}

/// Builds observations tick by tick, keeping the state and target histories.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    config: ObservationConfig,
    frames: VecDeque<[f32; STATE_DIM]>,
    /// Every tick since start, capped: the original counter is never reset and only its min with K matters.
    ticks: usize,
    targets: VecDeque<SiteTargets>,
    bodies: [Isometry3<f64>; NUM_BODIES],
}

/// Hamilton product, normalised and with w ≥ 0, as the training code's `quatmultiply` does.
fn canonical_product(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    canonical(&(a * b))
}

fn canonical(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let q = UnitQuaternion::new_normalize(*q.quaternion());
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        q
    }
}

/// Heading of an orientation: the yaw of its x axis, atan2(y, x) of R·(1, 0, 0).
pub fn heading(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

/// Gravity direction in the body frame, Rᵀ·(0, 0, −1), from a (w, x, y, z) quaternion.
pub fn body_gravity(q_wxyz: &[f64; 4]) -> Vector3<f64> {
    let [w, x, y, z] = *q_wxyz;
    Vector3::new(
        2.0 * (w * y - z * x),
        -2.0 * (z * y + w * x),
        1.0 - 2.0 * (w * w + z * z),
    )
}

/// The tilt-only orientation whose body-frame gravity is `g`: rotation about a horizontal axis, no yaw
/// component of its own (fact sheet §2.3 step 2).
pub fn tilt_from_gravity(g: &Vector3<f64>) -> UnitQuaternion<f64> {
    const EPS: f64 = 1e-6;
    let g = g.normalize();
    let axis = Vector3::new(-g.y, g.x, 0.0);
    let n = axis.norm();
    if n < EPS {
        return if g.z < 0.0 {
            UnitQuaternion::identity()
        } else {
            // Upside down: half a turn about x.
            UnitQuaternion::from_quaternion(Quaternion::new(0.0, 1.0, 0.0, 0.0))
        };
    }
    let axis = axis / n;
    let angle = (-g.z).clamp(-1.0, 1.0).acos();
    let (s, c) = (0.5 * angle).sin_cos();
    UnitQuaternion::from_quaternion(Quaternion::new(c, axis.x * s, axis.y * s, axis.z * s))
}

fn push_quaternion_xyzw(out: &mut [f32], q: &UnitQuaternion<f64>) {
    out[0] = q.i as f32;
    out[1] = q.j as f32;
    out[2] = q.k as f32;
    out[3] = q.w as f32;
}

impl ObservationBuilder {
    pub fn new(config: ObservationConfig) -> Self {
        ObservationBuilder {
            frames: VecDeque::with_capacity(STATE_FRAMES + 1),
            targets: VecDeque::with_capacity(config.target_history * config.target_stride + 1),
            ticks: 0,
            bodies: [Isometry3::identity(); NUM_BODIES],
            config,
        }
    }

    pub fn config(&self) -> &ObservationConfig {
        &self.config
    }

    /// Forgets both histories (the next tick starts a new sequence).
    pub fn reset(&mut self) {
        self.frames.clear();
        self.targets.clear();
        self.ticks = 0;
    }

    /// The root (pelvis) pose the observation uses: at the origin, tilted as the IMU says, yaw-free.
    pub fn observation_root(state: &RobotState) -> Isometry3<f64> {
        let tilt = tilt_from_gravity(&body_gravity(&state.imu_quaternion_wxyz));
        Isometry3::from_parts(Translation3::identity(), tilt)
    }

    /// The 231 numbers of one tick: every body in the pelvis heading frame.
    fn state_frame(
        &mut self,
        kin: &mut dyn BodyKinematics,
        state: &RobotState,
    ) -> [f32; STATE_DIM] {
        let root = Self::observation_root(state);
        kin.observed_body_poses(&root, &state.joint_position, &mut self.bodies);
        let pelvis = self.bodies[0];
        let unheading =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -heading(&pelvis.rotation));
        let mut out = [0f32; STATE_DIM];
        for (b, body) in self.bodies.iter().enumerate() {
            let p = unheading * (body.translation.vector - pelvis.translation.vector);
            let q = canonical_product(&unheading, &body.rotation);
            let o = &mut out[b * BODY_FEATURES..(b + 1) * BODY_FEATURES];
            o[0] = p.x as f32;
            o[1] = p.y as f32;
            o[2] = p.z as f32;
            push_quaternion_xyzw(&mut o[3..7], &q);
        }
        out
    }

    /// Pose of the measured head tracking frame in world: `head_link` moved along its own z.
    pub fn measured_head_track(state: &RobotState) -> Isometry3<f64> {
        let offset = Vector3::from(HEAD_LINK_TO_HEAD_TRACK_M);
        let h = &state.head_link_in_world;
        Isometry3::from_parts(
            Translation3::from(h.translation.vector + h.rotation * offset),
            h.rotation,
        )
    }

    /// Adds one tick (robot state and the target in force) and returns the policy input.
    pub fn push(
        &mut self,
        kin: &mut dyn BodyKinematics,
        state: &RobotState,
        target: &SiteTargets,
    ) -> Observation {
        let frame = self.state_frame(kin, state);
        self.frames.push_back(frame);
        while self.frames.len() > STATE_FRAMES {
            self.frames.pop_front();
        }
        self.ticks = (self.ticks + 1).min(STATE_FRAMES);

        // Target queue of H·S slots: the first push fills it, later pushes drop the oldest.
        let capacity = self.config.target_history * self.config.target_stride;
        if self.targets.is_empty() {
            self.targets.extend(std::iter::repeat_n(*target, capacity));
        } else {
            self.targets.pop_front();
            self.targets.push_back(*target);
        }

        let mut obs_state = [[0f32; STATE_DIM]; STATE_FRAMES];
        // Left-aligned: the last `ticks` frames, oldest first.
        let valid = self.ticks;
        let start = self.frames.len() - valid;
        for (slot, f) in self.frames.iter().skip(start).enumerate() {
            obs_state[slot] = *f;
        }

        let head = Self::measured_head_track(state);
        let unheading =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -heading(&head.rotation));
        let h = self.config.target_history;
        let mut goal = vec![0f32; self.config.goal_dim()];
        let quat_base = h * NUM_SITES * 3;
        for i in 0..h {
            let t = &self.targets[i * self.config.target_stride];
            for (j, site) in t.sites().into_iter().enumerate() {
                let mut p = unheading * (site.translation.vector - head.translation.vector);
                let n = p.norm();
                if n > self.config.max_target_distance_m {
                    p *= self.config.max_target_distance_m / n;
                }
                let k = (i * NUM_SITES + j) * 3;
                goal[k] = p.x as f32;
                goal[k + 1] = p.y as f32;
                goal[k + 2] = p.z as f32;
                let q = canonical_product(&unheading, &site.rotation);
                let k = quat_base + (i * NUM_SITES + j) * 4;
                push_quaternion_xyzw(&mut goal[k..k + 4], &q);
            }
        }
        let dq_base = quat_base + h * NUM_SITES * 4;
        for (g, dq) in goal[dq_base..dq_base + NUM_JOINTS]
            .iter_mut()
            .zip(&state.joint_velocity)
        {
            *g = (self.config.joint_velocity_scale * dq) as f32;
        }
        if self.config.use_angular_velocity {
            for (k, w) in state.gyroscope.iter().enumerate() {
                goal[dq_base + NUM_JOINTS + k] = (self.config.angular_velocity_scale * w) as f32;
            }
        }
        Observation {
            state: obs_state,
            valid_frames: valid,
            goal,
        }
    }
}

/// The policy's state normaliser: s̃ = clamp((s − μ)/√(σ² + ε), −c, c) on every 231-vector of the window.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct Normalizer {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    #[serde(default = "Normalizer::default_epsilon")]
    pub epsilon: f64,
    #[serde(default = "Normalizer::default_clip")]
    pub clip: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum NormalizerError {
    #[error("cannot read normaliser file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("normaliser file {path} is not valid YAML/JSON: {source}")]
    Parse {
        path: String,
        source: serde_yaml::Error,
    },
    #[error("normaliser {what} has {got} values, the state has {expected}")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("normaliser var has a negative or non-finite value at index {0}")]
    BadVariance(usize),
}

impl Normalizer {
    fn default_epsilon() -> f64 {
        1e-5
    }
    fn default_clip() -> f64 {
        5.0
    }

    /// The identity normaliser except for the ε and the clip (for tests and untrained models).
    pub fn identity() -> Self {
        Normalizer {
            mean: vec![0.0; STATE_DIM],
            var: vec![1.0 - 1e-5; STATE_DIM],
            epsilon: 1e-5,
            clip: 5.0,
        }
    }

    /// Reads `{mean: [...], var: [...]}` (YAML or JSON; `count` and other keys are ignored).
    pub fn from_file(path: &std::path::Path) -> Result<Self, NormalizerError> {
        #[derive(serde::Deserialize)]
        struct File {
            mean: Vec<f64>,
            var: Vec<f64>,
            #[serde(default = "Normalizer::default_epsilon")]
            epsilon: f64,
            #[serde(default = "Normalizer::default_clip")]
            clip: f64,
        }
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| NormalizerError::Io {
            path: p.clone(),
            source,
        })?;
        let f: File = serde_yaml::from_str(&text)
            .map_err(|source| NormalizerError::Parse { path: p, source })?;
        let n = Normalizer {
            mean: f.mean,
            var: f.var,
            epsilon: f.epsilon,
            clip: f.clip,
        };
        n.validate()?;
        Ok(n)
    }

    pub fn validate(&self) -> Result<(), NormalizerError> {
        for (what, v) in [("mean", &self.mean), ("var", &self.var)] {
            if v.len() != STATE_DIM {
                return Err(NormalizerError::Length {
                    what,
                    got: v.len(),
                    expected: STATE_DIM,
                });
            }
        }
        if let Some(i) = self.var.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(NormalizerError::BadVariance(i));
        }
        Ok(())
    }

    /// Normalises the whole window in place.
    pub fn apply(&self, state: &mut [[f32; STATE_DIM]; STATE_FRAMES]) {
        for frame in state.iter_mut() {
            for (k, s) in frame.iter_mut().enumerate() {
                let v = (*s as f64 - self.mean[k]) / (self.var[k] + self.epsilon).sqrt();
                *s = v.clamp(-self.clip, self.clip) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A toy chain: body b sits 0.1·b m above the root along the root's z, rotated b·0.1 rad about z.
    struct ToyKinematics;
    impl BodyKinematics for ToyKinematics {
        fn observed_body_poses(
            &mut self,
            root: &Isometry3<f64>,
            q: &[f64; NUM_JOINTS],
            out: &mut [Isometry3<f64>; NUM_BODIES],
        ) {
            for (b, o) in out.iter_mut().enumerate() {
                let joint = if b > 0 { q[0] } else { 0.0 };
                let local = Isometry3::new(
                    Vector3::new(0.0, 0.0, 0.1 * b as f64),
                    Vector3::new(0.0, 0.0, 0.1 * b as f64 + joint),
                );
                *o = root * local;
            }
        }
    }

    fn state(imu_yaw: f64, imu_pitch: f64) -> RobotState {
        let r = UnitQuaternion::from_euler_angles(0.0, imu_pitch, imu_yaw);
        RobotState {
            imu_quaternion_wxyz: [r.w, r.i, r.j, r.k],
            gyroscope: [0.1, 0.2, 0.3],
            joint_position: [0.0; NUM_JOINTS],
            joint_velocity: [1.0; NUM_JOINTS],
            head_link_in_world: Isometry3::new(
                Vector3::new(1.0, 2.0, 1.2),
                Vector3::new(0.0, 0.0, 0.5),
            ),
        }
    }

    fn targets() -> SiteTargets {
        SiteTargets {
            head: Isometry3::new(Vector3::new(2.0, 2.0, 1.6), Vector3::zeros()),
            left_hand: Isometry3::new(Vector3::new(1.2, 2.3, 1.0), Vector3::zeros()),
            right_hand: Isometry3::new(Vector3::new(100.0, 2.0, 1.0), Vector3::zeros()),
        }
    }

    #[test]
    fn gravity_and_tilt_agree_for_random_orientations() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..1000 {
            let r = UnitQuaternion::from_euler_angles(
                rng.gen_range(-1.4..1.4),
                rng.gen_range(-1.4..1.4),
                rng.gen_range(-3.1..3.1),
            );
            let g = body_gravity(&[r.w, r.i, r.j, r.k]);
            assert!((g - r.inverse() * Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
            let t = tilt_from_gravity(&g);
            // Same gravity in the body frame, so the tilt equals the true orientation up to a yaw.
            assert!((t.inverse() * Vector3::new(0.0, 0.0, -1.0) - g).norm() < 1e-9);
            let yaw_only = t * r.inverse();
            assert!((yaw_only * Vector3::z() - Vector3::z()).norm() < 1e-9);
        }
        assert_eq!(
            tilt_from_gravity(&Vector3::new(0.0, 0.0, -1.0)),
            UnitQuaternion::identity()
        );
    }

    #[test]
    fn state_frame_is_yaw_invariant_and_goal_is_head_relative() {
        let mut kin = ToyKinematics;
        let mut a = ObservationBuilder::new(ObservationConfig::default());
        let mut b = ObservationBuilder::new(ObservationConfig::default());
        let oa = a.push(&mut kin, &state(0.0, 0.2), &targets());
        let ob = b.push(&mut kin, &state(1.3, 0.2), &targets());
        for k in 0..STATE_DIM {
            assert!(
                (oa.state[0][k] - ob.state[0][k]).abs() < 1e-6,
                "feature {k}"
            );
        }
        assert_eq!(oa.valid_frames, 1);
        assert!(oa.state[1].iter().all(|v| *v == 0.0));
        // Pelvis at the origin, heading removed: its quaternion has no yaw and w ≥ 0.
        assert!(oa.state[0][..3].iter().all(|v| v.abs() < 1e-7));
        assert!(oa.state[0][6] >= 0.0);

        let cfg = ObservationConfig::default();
        assert_eq!(oa.goal.len(), cfg.goal_dim());
        assert_eq!(cfg.goal_dim(), 134);
        // Head target relative to the measured head track point, rotated by −heading (0.5 rad).
        let head_track = ObservationBuilder::measured_head_track(&state(0.0, 0.2));
        let d = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.5)
            * (Vector3::new(2.0, 2.0, 1.6) - head_track.translation.vector);
        assert!((oa.goal[0] as f64 - d.x).abs() < 1e-6 && (oa.goal[2] as f64 - d.z).abs() < 1e-6);
        // The far right-hand target is pulled in to 5 m.
        let far = Vector3::new(oa.goal[6] as f64, oa.goal[7] as f64, oa.goal[8] as f64);
        assert!((far.norm() - 5.0).abs() < 1e-5);
        // Joint velocity term.
        assert!((oa.goal[105] - 0.05).abs() < 1e-7);
    }

    #[test]
    fn histories_follow_the_documented_order() {
        let mut kin = ToyKinematics;
        let mut builder = ObservationBuilder::new(ObservationConfig::default());
        let mut last = None;
        for tick in 0..30 {
            let mut s = state(0.0, 0.0);
            s.joint_position[0] = 0.01 * tick as f64;
            let mut t = targets();
            t.head.translation.vector.x = tick as f64 * 0.01;
            last = Some((tick, builder.push(&mut kin, &s, &t)));
            let (_, o) = last.as_ref().unwrap();
            assert_eq!(o.valid_frames, (tick + 1).min(STATE_FRAMES));
        }
        let (tick, obs) = last.unwrap();
        // Goal slot i holds the target pushed 19 − 4 i ticks ago (x = 0.01·tick of that push).
        let head_track = ObservationBuilder::measured_head_track(&state(0.0, 0.0));
        let unheading = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -0.5);
        for i in 0..5 {
            let pushed = tick - (19 - 4 * i);
            let expected = unheading
                * (Vector3::new(pushed as f64 * 0.01, 2.0, 1.6) - head_track.translation.vector);
            assert!(
                (obs.goal[i * 9] as f64 - expected.x).abs() < 1e-6,
                "slot {i}"
            );
        }
        // State slots oldest first: body 1's quaternion encodes joint 0 of that tick.
        let yaw = |f: &[f32; STATE_DIM]| 2.0 * (f[7 + 5] as f64).atan2(f[7 + 6] as f64);
        for slot in 0..STATE_FRAMES {
            let tick_of_slot = tick - (STATE_FRAMES - 1 - slot);
            assert!(
                (yaw(&obs.state[slot]) - (0.1 + 0.01 * tick_of_slot as f64)).abs() < 1e-5,
                "slot {slot}"
            );
        }
    }

    #[test]
    fn normaliser_clamps_and_rejects_bad_files() {
        let mut n = Normalizer::identity();
        n.mean[0] = 1.0;
        let mut w = [[0f32; STATE_DIM]; STATE_FRAMES];
        w[0][0] = 100.0;
        w[0][1] = 0.5;
        n.apply(&mut w);
        assert_eq!(w[0][0], 5.0);
        assert!((w[0][1] - 0.5).abs() < 1e-6);
        n.var[3] = -1.0;
        assert!(matches!(n.validate(), Err(NormalizerError::BadVariance(3))));
    }
}
