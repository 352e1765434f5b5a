//! Tasks: each gives an error e (k) and its Jacobian J (k×nv); the QP minimises
//! ‖W (J Δq + gain·e)‖² (W = diag(cost)), plus Levenberg–Marquardt damping as mink does.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, UnitQuaternion, Vector3};

use kinematics::ReferenceFrame;

use crate::{Configuration, IkError};

/// A term of the IK objective.
pub trait Task {
    /// Error at the configuration (k entries); the task drives it to zero.
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError>;
    /// d(error)/d(Δq), k×nv.
    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError>;
    /// Cost of each error entry (k).
    fn cost(&self) -> DVector<f64>;
    /// Fraction of the error removed per step (1 = dead-beat).
    fn gain(&self) -> f64 {
        1.0
    }
    /// Levenberg–Marquardt damping: adds lm·‖W e‖²·I to the Hessian, so large errors take shorter steps.
    fn lm_damping(&self) -> f64 {
        0.0
    }

    /// ‖W e‖², this task's share of the total error used to pick the best pose.
    fn weighted_error_squared(&self, configuration: &Configuration) -> Result<f64, IkError> {
        let error = self.error(configuration)?;
        let cost = self.cost();
        if cost.len() != error.len() {
            return Err(IkError::Input(
                "a task's cost and error sizes disagree".into(),
            ));
        }
        Ok(cost.component_mul(&error).norm_squared())
    }

    /// Adds this task's share of the objective ½ΔqᵀHΔq + cᵀΔq to `hessian` (nv×nv) and `linear` (nv):
    /// H += (WJ)ᵀ(WJ) + μI, c += (WJ)ᵀ(gain·W e), μ = lm_damping·‖gain·W e‖² (mink's formulation).
    fn add_to_objective(
        &self,
        configuration: &Configuration,
        hessian: &mut DMatrix<f64>,
        linear: &mut DVector<f64>,
    ) -> Result<(), IkError> {
        let mut weighted_jacobian = self.jacobian(configuration)?;
        let error = self.error(configuration)?;
        let cost = self.cost();
        if cost.len() != error.len()
            || weighted_jacobian.nrows() != error.len()
            || weighted_jacobian.ncols() != hessian.ncols()
        {
            return Err(IkError::Input(
                "a task's cost, error and Jacobian sizes disagree".into(),
            ));
        }
        for (mut row, c) in weighted_jacobian.row_iter_mut().zip(cost.iter()) {
            row *= *c;
        }
        let weighted_error = cost.component_mul(&error) * self.gain();
        let mu = self.lm_damping() * weighted_error.norm_squared();
        // Frame Jacobians touch only the joints of one chain: work on the non-zero columns only.
        let columns: Vec<usize> = (0..weighted_jacobian.ncols())
            .filter(|&j| weighted_jacobian.column(j).iter().any(|v| *v != 0.0))
            .collect();
        for (a, &ja) in columns.iter().enumerate() {
            let column_a = weighted_jacobian.column(ja);
            linear[ja] += column_a.dot(&weighted_error);
            for &jb in &columns[a..] {
                let v = column_a.dot(&weighted_jacobian.column(jb));
                hessian[(ja, jb)] += v;
                if ja != jb {
                    hessian[(jb, ja)] += v;
                }
            }
        }
        if mu != 0.0 {
            for i in 0..hessian.nrows() {
                hessian[(i, i)] += mu;
            }
        }
        Ok(())
    }
}

/// Inverse of the left Jacobian of SO(3) at `phi`: d(log(R·R_target⁻¹))/dt = J_l⁻¹(φ)·ω_world.
fn so3_left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let skew = phi.cross_matrix();
    // Below this angle the series coefficient 1/12 is exact to double precision.
    const SMALL_ANGLE_RAD: f64 = 1e-4;
    let coefficient = if theta < SMALL_ANGLE_RAD {
        1.0 / 12.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() - 0.5 * skew + coefficient * skew * skew
}

/// Orientation error of `current` relative to `target`, world axes: log(R·R_target⁻¹).
pub fn orientation_error(
    current: &UnitQuaternion<f64>,
    target: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    (current * target.inverse()).scaled_axis()
}

/// Pose of a frame towards a target, with separate position and orientation costs.
/// Error rows: position (world, m) then orientation (world axes, rad).
#[derive(Debug, Clone)]
pub struct FrameTask {
    pub frame: usize,
    pub target: Isometry3<f64>,
    pub position_cost: f64,
    pub orientation_cost: f64,
    /// Per world axis factor on `position_cost` (1, 1, 1 by default; (1, 1, 0) leaves the height
    /// free, e.g. a head kept over the feet that may still crouch).
    pub position_axes: Vector3<f64>,
    pub gain: f64,
    pub lm_damping: f64,
}

impl FrameTask {
    pub fn new(
        frame: usize,
        target: Isometry3<f64>,
        position_cost: f64,
        orientation_cost: f64,
    ) -> Self {
        FrameTask {
            frame,
            target,
            position_cost,
            orientation_cost,
            position_axes: Vector3::new(1.0, 1.0, 1.0),
            gain: 1.0,
            lm_damping: 0.0,
        }
    }

    pub fn with_lm_damping(mut self, lm_damping: f64) -> Self {
        self.lm_damping = lm_damping;
        self
    }

    /// Weighs the position cost per world axis (see `position_axes`).
    pub fn with_position_axes(mut self, axes: Vector3<f64>) -> Self {
        self.position_axes = axes;
        self
    }

    pub fn with_gain(mut self, gain: f64) -> Self {
        self.gain = gain;
        self
    }

    /// Position error (m) and orientation error (rad) of the frame at `configuration`.
    pub fn residuals(&self, configuration: &Configuration) -> (f64, f64) {
        let pose = configuration.frame_pose(self.frame);
        let position = (pose.translation.vector - self.target.translation.vector).norm();
        let orientation = orientation_error(&pose.rotation, &self.target.rotation).norm();
        (position, orientation)
    }
}

impl Task for FrameTask {
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError> {
        let pose = configuration.frame_pose(self.frame);
        let position = pose.translation.vector - self.target.translation.vector;
        let orientation = orientation_error(&pose.rotation, &self.target.rotation);
        Ok(DVector::from_iterator(
            6,
            position.iter().chain(orientation.iter()).copied(),
        ))
    }

    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError> {
        let mut jacobian =
            configuration.frame_jacobian(self.frame, ReferenceFrame::WorldAligned)?;
        let pose = configuration.frame_pose(self.frame);
        let phi = orientation_error(&pose.rotation, &self.target.rotation);
        let angular = so3_left_jacobian_inverse(&phi) * jacobian.rows(3, 3);
        jacobian.rows_mut(3, 3).copy_from(&angular);
        Ok(jacobian)
    }

    fn cost(&self) -> DVector<f64> {
        let (p, o, a) = (
            self.position_cost,
            self.orientation_cost,
            self.position_axes,
        );
        DVector::from_row_slice(&[p * a.x, p * a.y, p * a.z, o, o, o])
    }

    fn gain(&self) -> f64 {
        self.gain
    }

    fn lm_damping(&self) -> f64 {
        self.lm_damping
    }
}

/// Orientation of a frame only (3 rows, world axes, rad), e.g. keep the pelvis upright.
#[derive(Debug, Clone)]
pub struct OrientationTask {
    pub frame: usize,
    pub target: UnitQuaternion<f64>,
    pub cost: f64,
    pub gain: f64,
    pub lm_damping: f64,
}

impl OrientationTask {
    pub fn new(frame: usize, target: UnitQuaternion<f64>, cost: f64) -> Self {
        OrientationTask {
            frame,
            target,
            cost,
            gain: 1.0,
            lm_damping: 0.0,
        }
    }
}

impl Task for OrientationTask {
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError> {
        let e = orientation_error(&configuration.frame_pose(self.frame).rotation, &self.target);
        Ok(DVector::from_column_slice(e.as_slice()))
    }

    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError> {
        let jacobian = configuration.frame_jacobian(self.frame, ReferenceFrame::WorldAligned)?;
        let phi = orientation_error(&configuration.frame_pose(self.frame).rotation, &self.target);
        let angular = so3_left_jacobian_inverse(&phi) * jacobian.rows(3, 3);
        Ok(DMatrix::from_iterator(
            3,
            angular.ncols(),
            angular.iter().copied(),
        ))
    }

    fn cost(&self) -> DVector<f64> {
        DVector::from_element(3, self.cost)
    }

    fn gain(&self) -> f64 {
        self.gain
    }

    fn lm_damping(&self) -> f64 {
        self.lm_damping
    }
}

/// Joint positions towards a reference posture (rows: joints; the floating base is free).
#[derive(Debug, Clone)]
pub struct PostureTask {
    pub target: DVector<f64>,
    /// One cost per joint.
    pub cost: DVector<f64>,
    pub gain: f64,
}

impl PostureTask {
    pub fn new(target: DVector<f64>, cost: f64) -> Self {
        let n = target.len();
        PostureTask {
            target,
            cost: DVector::from_element(n, cost),
            gain: 1.0,
        }
    }
}

impl Task for PostureTask {
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError> {
        if self.target.len() != configuration.q().len() {
            return Err(IkError::Input(format!(
                "posture target has {} joints, the model has {}",
                self.target.len(),
                configuration.q().len()
            )));
        }
        Ok(configuration.q() - &self.target)
    }

    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError> {
        let n = configuration.q().len();
        let mut jacobian = DMatrix::zeros(n, configuration.nv());
        jacobian
            .view_mut((0, configuration.nv() - n), (n, n))
            .fill_with_identity();
        Ok(jacobian)
    }

    fn cost(&self) -> DVector<f64> {
        self.cost.clone()
    }

    fn gain(&self) -> f64 {
        self.gain
    }

    /// The Jacobian is the identity on the joints: H gets cost² on its diagonal and
    /// c += cost²·gain·e, without forming the n×nv Jacobian.
    fn add_to_objective(
        &self,
        configuration: &Configuration,
        hessian: &mut DMatrix<f64>,
        linear: &mut DVector<f64>,
    ) -> Result<(), IkError> {
        let error = self.error(configuration)?;
        if self.cost.len() != error.len() {
            return Err(IkError::Input(format!(
                "posture task has {} costs for {} joints",
                self.cost.len(),
                error.len()
            )));
        }
        let offset = configuration.nv() - error.len();
        for (i, (&e, &w)) in error.iter().zip(self.cost.iter()).enumerate() {
            hessian[(offset + i, offset + i)] += w * w;
            linear[offset + i] += w * w * self.gain * e;
        }
        Ok(())
    }
}

/// Centre of mass towards a world point (3 rows, m).
#[derive(Debug, Clone)]
pub struct ComTask {
    pub target: Vector3<f64>,
    /// Per axis (x, y, z); e.g. zero z cost to constrain only the ground projection.
    pub cost: Vector3<f64>,
    pub gain: f64,
}

impl ComTask {
    pub fn new(target: Vector3<f64>, cost: f64) -> Self {
        ComTask {
            target,
            cost: Vector3::from_element(cost),
            gain: 1.0,
        }
    }
}

impl Task for ComTask {
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError> {
        let e = configuration.com() - self.target;
        Ok(DVector::from_column_slice(e.as_slice()))
    }

    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError> {
        configuration.com_jacobian()
    }

    fn cost(&self) -> DVector<f64> {
        DVector::from_column_slice(self.cost.as_slice())
    }

    fn gain(&self) -> f64 {
        self.gain
    }
}

/// Penalises the step itself, cost·‖Δq‖² (rows: every velocity entry, base included).
#[derive(Debug, Clone)]
pub struct DampingTask {
    pub cost: f64,
}

impl Task for DampingTask {
    fn error(&self, configuration: &Configuration) -> Result<DVector<f64>, IkError> {
        Ok(DVector::zeros(configuration.nv()))
    }

    fn jacobian(&self, configuration: &Configuration) -> Result<DMatrix<f64>, IkError> {
        Ok(DMatrix::identity(configuration.nv(), configuration.nv()))
    }

    fn cost(&self) -> DVector<f64> {
        // nv is unknown here; add_to_objective is overridden and does not use this.
        DVector::from_element(1, self.cost)
    }

    fn weighted_error_squared(&self, _configuration: &Configuration) -> Result<f64, IkError> {
        Ok(0.0)
    }

    fn add_to_objective(
        &self,
        configuration: &Configuration,
        hessian: &mut DMatrix<f64>,
        _linear: &mut DVector<f64>,
    ) -> Result<(), IkError> {
        for i in 0..configuration.nv() {
            hessian[(i, i)] += self.cost * self.cost;
        }
        Ok(())
    }
}
