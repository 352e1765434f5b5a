//! Limits: each gives linear inequalities G·Δq ≤ h on the configuration displacement of one step.

use nalgebra::{DMatrix, DVector, Point3, Vector3};

use crate::{Configuration, IkError};

/// Rows (G, h) of G·Δq ≤ h, or `None` when a limit has no active row.
pub type Inequalities = Option<(DMatrix<f64>, DVector<f64>)>;

/// A constraint of the IK step.
pub trait Limit {
    /// Rows (G, h) of G·Δq ≤ h for a step of `dt_s` seconds; `None` when nothing is active.
    fn inequalities(
        &self,
        configuration: &Configuration,
        dt_s: f64,
    ) -> Result<Inequalities, IkError>;

    /// The same limit as bounds on single velocity entries, when it is one (every row bounds one
    /// entry): tightens `lower`/`upper` (nv entries, on the step Δq) and returns true. A limit
    /// whose rows couple entries returns false (the default) and is given as rows instead.
    fn tighten_bounds(
        &self,
        _configuration: &Configuration,
        _dt_s: f64,
        _lower: &mut DVector<f64>,
        _upper: &mut DVector<f64>,
    ) -> Result<bool, IkError> {
        Ok(false)
    }
}

/// Narrows entry `i` of the bound pair to [lo, hi].
fn tighten(lower: &mut DVector<f64>, upper: &mut DVector<f64>, i: usize, lo: f64, hi: f64) {
    lower[i] = lower[i].max(lo);
    upper[i] = upper[i].min(hi);
}

/// A narrower range for some joints than the model's (e.g. a waist allowed to lean only a little):
/// like [`ConfigurationLimit`], each step covers at most `gain` of the remaining distance to the
/// range's ends. A joint already outside its range may only move back towards it.
#[derive(Debug, Clone)]
pub struct JointRangeLimit {
    /// (joint index in `q`, lower, upper), radians or metres.
    pub ranges: Vec<(usize, f64, f64)>,
    pub gain: f64,
}

impl JointRangeLimit {
    pub fn new(ranges: Vec<(usize, f64, f64)>) -> Self {
        JointRangeLimit {
            ranges,
            gain: DEFAULT_CONFIGURATION_LIMIT_GAIN,
        }
    }
}

impl Limit for JointRangeLimit {
    fn inequalities(
        &self,
        configuration: &Configuration,
        _dt_s: f64,
    ) -> Result<Inequalities, IkError> {
        if self.ranges.is_empty() {
            return Ok(None);
        }
        let q = configuration.q();
        let offset = configuration.nv() - q.len();
        let mut g = DMatrix::zeros(2 * self.ranges.len(), configuration.nv());
        let mut h = DVector::zeros(2 * self.ranges.len());
        for (row, &(i, lower, upper)) in self.ranges.iter().enumerate() {
            if i >= q.len() || lower > upper {
                return Err(IkError::Input(format!(
                    "joint range limit on joint {i}: [{lower}, {upper}] with {} joints",
                    q.len()
                )));
            }
            g[(2 * row, offset + i)] = 1.0;
            // Outside the range the bound is 0: no further out, back in at any pace.
            h[2 * row] = (self.gain * (upper - q[i])).max(0.0);
            g[(2 * row + 1, offset + i)] = -1.0;
            h[2 * row + 1] = (self.gain * (q[i] - lower)).max(0.0);
        }
        Ok(Some((g, h)))
    }

    fn tighten_bounds(
        &self,
        configuration: &Configuration,
        dt_s: f64,
        lower: &mut DVector<f64>,
        upper: &mut DVector<f64>,
    ) -> Result<bool, IkError> {
        let Some((g, h)) = self.inequalities(configuration, dt_s)? else {
            return Ok(true);
        };
        let offset = configuration.nv() - configuration.q().len();
        for (pair, &(i, _, _)) in self.ranges.iter().enumerate() {
            debug_assert_eq!(g[(2 * pair, offset + i)], 1.0);
            tighten(lower, upper, offset + i, -h[2 * pair + 1], h[2 * pair]);
        }
        Ok(true)
    }
}

/// Joint position limits: each step may cover at most `gain` of the remaining distance to a limit,
/// so joints approach their limits but never cross them.
#[derive(Debug, Clone)]
pub struct ConfigurationLimit {
    pub gain: f64,
}

/// mink's default: 95 % of the distance to the limit per step.
pub const DEFAULT_CONFIGURATION_LIMIT_GAIN: f64 = 0.95;

impl Default for ConfigurationLimit {
    fn default() -> Self {
        ConfigurationLimit {
            gain: DEFAULT_CONFIGURATION_LIMIT_GAIN,
        }
    }
}

impl Limit for ConfigurationLimit {
    fn inequalities(
        &self,
        configuration: &Configuration,
        _dt_s: f64,
    ) -> Result<Inequalities, IkError> {
        let (lower, upper) = configuration.joint_limits();
        let q = configuration.q();
        let offset = configuration.nv() - q.len();
        let limited: Vec<usize> = (0..q.len())
            .filter(|&i| lower[i].is_finite() && upper[i].is_finite())
            .collect();
        if limited.is_empty() {
            return Ok(None);
        }
        let mut g = DMatrix::zeros(2 * limited.len(), configuration.nv());
        let mut h = DVector::zeros(2 * limited.len());
        for (row, &i) in limited.iter().enumerate() {
            g[(2 * row, offset + i)] = 1.0;
            h[2 * row] = self.gain * (upper[i] - q[i]);
            g[(2 * row + 1, offset + i)] = -1.0;
            h[2 * row + 1] = self.gain * (q[i] - lower[i]);
        }
        Ok(Some((g, h)))
    }

    fn tighten_bounds(
        &self,
        configuration: &Configuration,
        _dt_s: f64,
        lower: &mut DVector<f64>,
        upper: &mut DVector<f64>,
    ) -> Result<bool, IkError> {
        let (q_lower, q_upper) = configuration.joint_limits();
        let q = configuration.q();
        let offset = configuration.nv() - q.len();
        for i in 0..q.len() {
            if q_lower[i].is_finite() && q_upper[i].is_finite() {
                tighten(
                    lower,
                    upper,
                    offset + i,
                    -self.gain * (q[i] - q_lower[i]),
                    self.gain * (q_upper[i] - q[i]),
                );
            }
        }
        Ok(true)
    }
}

/// Joint speed limits: |Δq_i| ≤ v_max,i·dt.
#[derive(Debug, Clone)]
pub struct VelocityLimit {
    /// rad/s (or m/s) per joint, in configuration order; non-finite entries are unlimited.
    pub max_velocity: DVector<f64>,
}

impl VelocityLimit {
    /// The URDF velocity limits of every joint.
    pub fn from_model(model: &kinematics::Model) -> Self {
        let max_velocity = DVector::from_iterator(
            model.dof_count(),
            (0..model.dof_count()).map(|d| {
                model
                    .dof_joint(d)
                    .limits
                    .map_or(f64::INFINITY, |l| l.velocity)
            }),
        );
        VelocityLimit { max_velocity }
    }
}

impl VelocityLimit {
    /// The joint count (checked against the limit's entries) and the first joint's column in the
    /// tangent space (after the floating base, if any).
    fn joints_and_offset(&self, configuration: &Configuration) -> Result<(usize, usize), IkError> {
        let n = configuration.q().len();
        if self.max_velocity.len() != n {
            return Err(IkError::Input(format!(
                "velocity limit has {} entries, the model has {n} joints",
                self.max_velocity.len()
            )));
        }
        Ok((n, configuration.nv() - n))
    }
}

impl Limit for VelocityLimit {
    fn inequalities(
        &self,
        configuration: &Configuration,
        dt_s: f64,
    ) -> Result<Inequalities, IkError> {
        let (n, offset) = self.joints_and_offset(configuration)?;
        let limited: Vec<usize> = (0..n)
            .filter(|&i| self.max_velocity[i].is_finite())
            .collect();
        if limited.is_empty() {
            return Ok(None);
        }
        let mut g = DMatrix::zeros(2 * limited.len(), configuration.nv());
        let mut h = DVector::zeros(2 * limited.len());
        for (row, &i) in limited.iter().enumerate() {
            g[(2 * row, offset + i)] = 1.0;
            g[(2 * row + 1, offset + i)] = -1.0;
            h[2 * row] = self.max_velocity[i] * dt_s;
            h[2 * row + 1] = self.max_velocity[i] * dt_s;
        }
        Ok(Some((g, h)))
    }

    fn tighten_bounds(
        &self,
        configuration: &Configuration,
        dt_s: f64,
        lower: &mut DVector<f64>,
        upper: &mut DVector<f64>,
    ) -> Result<bool, IkError> {
        let (n, offset) = self.joints_and_offset(configuration)?;
        for i in 0..n {
            let step = self.max_velocity[i] * dt_s;
            if step.is_finite() {
                tighten(lower, upper, offset + i, -step, step);
            }
        }
        Ok(true)
    }
}

/// A capsule (a sphere when both ends coincide) fixed to a frame.
#[derive(Debug, Clone)]
pub struct Capsule {
    pub frame: usize,
    /// Segment ends in the frame.
    pub start_local_m: Vector3<f64>,
    pub end_local_m: Vector3<f64>,
    pub radius_m: f64,
}

impl Capsule {
    pub fn sphere(frame: usize, centre_local_m: Vector3<f64>, radius_m: f64) -> Self {
        Capsule {
            frame,
            start_local_m: centre_local_m,
            end_local_m: centre_local_m,
            radius_m,
        }
    }

    fn world_segment(&self, configuration: &Configuration) -> (Vector3<f64>, Vector3<f64>) {
        let pose = configuration.frame_pose(self.frame);
        (
            (pose * Point3::from(self.start_local_m)).coords,
            (pose * Point3::from(self.end_local_m)).coords,
        )
    }
}

/// Closest points between segments [p0, p1] and [q0, q1] (clamped parameters; robust when degenerate).
pub fn closest_points_between_segments(
    p0: &Vector3<f64>,
    p1: &Vector3<f64>,
    q0: &Vector3<f64>,
    q1: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    const DEGENERATE_LENGTH_SQUARED_M2: f64 = 1e-18;
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    let (s, t);
    if a <= DEGENERATE_LENGTH_SQUARED_M2 && e <= DEGENERATE_LENGTH_SQUARED_M2 {
        return (*p0, *q0);
    }
    if a <= DEGENERATE_LENGTH_SQUARED_M2 {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(&r);
        if e <= DEGENERATE_LENGTH_SQUARED_M2 {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(&d2);
            let denominator = a * e - b * b;
            let mut s_candidate = if denominator > DEGENERATE_LENGTH_SQUARED_M2 {
                ((b * f - c * e) / denominator).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t_candidate = (b * s_candidate + f) / e;
            if t_candidate < 0.0 {
                t_candidate = 0.0;
                s_candidate = (-c / a).clamp(0.0, 1.0);
            } else if t_candidate > 1.0 {
                t_candidate = 1.0;
                s_candidate = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s_candidate;
            t = t_candidate;
        }
    }
    (p0 + d1 * s, q0 + d2 * t)
}

/// Keeps pairs of capsules at least `min_distance_m` apart (surface to surface). A pair closer
/// than `detection_distance_m` gets the row −nᵀ(J_a − J_b)Δq ≤ gain·(d − d_min), n the unit
/// normal from b to a at the closest points.
#[derive(Debug, Clone)]
pub struct CollisionAvoidanceLimit {
    pub pairs: Vec<(Capsule, Capsule)>,
    pub min_distance_m: f64,
    pub detection_distance_m: f64,
    pub gain: f64,
}

/// mink's default bound relaxation gain for collision avoidance.
pub const DEFAULT_COLLISION_GAIN: f64 = 0.85;

impl CollisionAvoidanceLimit {
    /// Surface distance (m), closest points and normal (from b to a) of a pair.
    pub fn pair_distance(
        configuration: &Configuration,
        a: &Capsule,
        b: &Capsule,
    ) -> (f64, Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (a0, a1) = a.world_segment(configuration);
        let (b0, b1) = b.world_segment(configuration);
        let (pa, pb) = closest_points_between_segments(&a0, &a1, &b0, &b1);
        let between = pa - pb;
        let centre_distance = between.norm();
        // Coincident axes: any normal is as good; pick world z so the row stays well defined.
        let normal = if centre_distance > 1e-12 {
            between / centre_distance
        } else {
            Vector3::z()
        };
        (centre_distance - a.radius_m - b.radius_m, pa, pb, normal)
    }
}

impl Limit for CollisionAvoidanceLimit {
    fn inequalities(
        &self,
        configuration: &Configuration,
        _dt_s: f64,
    ) -> Result<Inequalities, IkError> {
        let mut rows: Vec<(nalgebra::RowDVector<f64>, f64)> = Vec::new();
        for (a, b) in &self.pairs {
            let (distance, pa, pb, normal) = Self::pair_distance(configuration, a, b);
            if distance > self.detection_distance_m {
                continue;
            }
            let ja = configuration.point_jacobian(a.frame, &pa)?;
            let jb = configuration.point_jacobian(b.frame, &pb)?;
            let row = -(normal.transpose() * (ja - jb));
            rows.push((row, self.gain * (distance - self.min_distance_m)));
        }
        if rows.is_empty() {
            return Ok(None);
        }
        let mut g = DMatrix::zeros(rows.len(), configuration.nv());
        let mut h = DVector::zeros(rows.len());
        for (i, (row, bound)) in rows.into_iter().enumerate() {
            g.row_mut(i).copy_from(&row);
            h[i] = bound;
        }
        Ok(Some((g, h)))
    }
}
