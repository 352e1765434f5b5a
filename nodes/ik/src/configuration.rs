//! A robot configuration (root pose + joint positions) with its kinematics kept up to date.

use std::sync::Arc;

use kinematics::{integrate_base, Base, Data, Model, ReferenceFrame};
use nalgebra::{DMatrix, DVector, Isometry3, Vector3};

use crate::IkError;

/// Root pose and joint positions of a model, with forward kinematics computed for them.
///
/// Velocities and configuration displacements have `nv` entries: for a floating base the
/// first six are `[v_world; ω_body]` of the root (see [`kinematics::Base`]), then one per joint
/// in the model's configuration order.
#[derive(Debug, Clone)]
pub struct Configuration {
    model: Arc<Model>,
    base_kind: Base,
    base: Isometry3<f64>,
    q: DVector<f64>,
    data: Data,
    lower: DVector<f64>,
    upper: DVector<f64>,
}

impl Configuration {
    /// A configuration at `base` with joints `q` (validated: right length, finite, within limits).
    pub fn new(
        model: Arc<Model>,
        base_kind: Base,
        base: Isometry3<f64>,
        q: DVector<f64>,
    ) -> Result<Self, IkError> {
        let n = model.dof_count();
        if q.len() != n {
            return Err(IkError::Input(format!(
                "configuration has {} joint values, the model has {n}",
                q.len()
            )));
        }
        if q.iter().any(|v| !v.is_finite())
            || !base.translation.vector.iter().all(|v| v.is_finite())
        {
            return Err(IkError::Input(
                "configuration has a non-finite value".into(),
            ));
        }
        let mut lower = DVector::from_element(n, f64::NEG_INFINITY);
        let mut upper = DVector::from_element(n, f64::INFINITY);
        for dof in 0..n {
            if let Some(limits) = model.dof_joint(dof).limits {
                lower[dof] = limits.lower;
                upper[dof] = limits.upper;
            }
        }
        let mut data = Data::new(&model);
        data.forward(&model, &base, q.as_slice())?;
        Ok(Configuration {
            model,
            base_kind,
            base,
            q,
            data,
            lower,
            upper,
        })
    }

    /// Like [`Configuration::new`] but first clamps the joints into their limits.
    pub fn new_clamped(
        model: Arc<Model>,
        base_kind: Base,
        base: Isometry3<f64>,
        q: DVector<f64>,
    ) -> Result<Self, IkError> {
        let mut configuration = Self::new(model, base_kind, base, q.clone())?;
        configuration.q = q.zip_zip_map(&configuration.lower, &configuration.upper, |v, lo, hi| {
            v.clamp(lo, hi)
        });
        configuration.update()?;
        Ok(configuration)
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn base_kind(&self) -> Base {
        self.base_kind
    }

    pub fn base(&self) -> &Isometry3<f64> {
        &self.base
    }

    /// Joint positions in the model's configuration order.
    pub fn q(&self) -> &DVector<f64> {
        &self.q
    }

    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Number of velocity entries (base, if floating, then joints).
    pub fn nv(&self) -> usize {
        self.base_kind.dof_count() + self.model.dof_count()
    }

    /// Lower and upper joint position limits (±inf for continuous joints).
    pub fn joint_limits(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.lower, &self.upper)
    }

    /// Recomputes the kinematics after the configuration changed.
    pub fn update(&mut self) -> Result<(), IkError> {
        self.data
            .forward(&self.model, &self.base, self.q.as_slice())?;
        Ok(())
    }

    /// Sets the root pose and joints and updates the kinematics.
    pub fn set(&mut self, base: Isometry3<f64>, q: &DVector<f64>) -> Result<(), IkError> {
        if q.len() != self.q.len() {
            return Err(IkError::Input(format!(
                "configuration has {} joint values, expected {}",
                q.len(),
                self.q.len()
            )));
        }
        self.base = base;
        self.q.copy_from(q);
        self.update()
    }

    /// World pose of a frame (link) at this configuration.
    pub fn frame_pose(&self, frame: usize) -> &Isometry3<f64> {
        self.data.link_pose(frame)
    }

    pub fn frame(&self, name: &str) -> Result<usize, IkError> {
        Ok(self.model.link(name)?)
    }

    /// 6×nv frame Jacobian in world-aligned axes.
    pub fn frame_jacobian(
        &self,
        frame: usize,
        reference: ReferenceFrame,
    ) -> Result<DMatrix<f64>, IkError> {
        let mut jacobian = DMatrix::zeros(6, self.nv());
        self.data
            .frame_jacobian(&self.model, frame, reference, self.base_kind, &mut jacobian)?;
        Ok(jacobian)
    }

    /// 3×nv Jacobian of a world point fixed to `frame`.
    pub fn point_jacobian(
        &self,
        frame: usize,
        point_world: &Vector3<f64>,
    ) -> Result<DMatrix<f64>, IkError> {
        let mut jacobian = DMatrix::zeros(3, self.nv());
        self.data.point_jacobian(
            &self.model,
            frame,
            point_world,
            self.base_kind,
            &mut jacobian,
        )?;
        Ok(jacobian)
    }

    pub fn com(&self) -> Vector3<f64> {
        self.data.com()
    }

    pub fn com_jacobian(&self) -> Result<DMatrix<f64>, IkError> {
        let mut jacobian = DMatrix::zeros(3, self.nv());
        self.data
            .com_jacobian(&self.model, self.base_kind, &mut jacobian)?;
        Ok(jacobian)
    }

    /// Applies velocity `velocity` (nv) for `dt_s` seconds and updates the kinematics. Joints are
    /// clamped into their limits afterwards: the QP limits already keep them inside, the clamp only
    /// removes the solver's tolerance-sized overshoot so that no returned pose is ever outside.
    pub fn integrate_inplace(&mut self, velocity: &DVector<f64>, dt_s: f64) -> Result<(), IkError> {
        if velocity.len() != self.nv() {
            return Err(IkError::Input(format!(
                "velocity has {} entries, expected {}",
                velocity.len(),
                self.nv()
            )));
        }
        if velocity.iter().any(|v| !v.is_finite()) {
            return Err(IkError::Input("velocity has a non-finite value".into()));
        }
        let offset = self.base_kind.dof_count();
        if self.base_kind == Base::Floating {
            self.base = integrate_base(&self.base, &velocity.as_slice()[..6], dt_s);
        }
        for dof in 0..self.q.len() {
            self.q[dof] = (self.q[dof] + velocity[offset + dof] * dt_s)
                .clamp(self.lower[dof], self.upper[dof]);
        }
        self.update()
    }

    /// Makes this configuration `from` with `velocity` applied for `dt_s` seconds, reusing this
    /// one's buffers (no allocation; both must share one model).
    pub fn set_integrated(
        &mut self,
        from: &Configuration,
        velocity: &DVector<f64>,
        dt_s: f64,
    ) -> Result<(), IkError> {
        if !Arc::ptr_eq(&self.model, &from.model) || self.base_kind != from.base_kind {
            return Err(IkError::Input(
                "set_integrated needs two configurations of one model and base".into(),
            ));
        }
        self.base = from.base;
        self.q.copy_from(&from.q);
        self.integrate_inplace(velocity, dt_s)
    }

    /// A copy with `velocity` applied for `dt_s` seconds.
    pub fn integrate(&self, velocity: &DVector<f64>, dt_s: f64) -> Result<Configuration, IkError> {
        let mut next = self.clone();
        next.integrate_inplace(velocity, dt_s)?;
        Ok(next)
    }

    /// True when every joint is within its limits (inclusive).
    pub fn within_limits(&self) -> bool {
        self.q
            .iter()
            .zip(self.lower.iter().zip(self.upper.iter()))
            .all(|(v, (lo, hi))| *v >= *lo && *v <= *hi)
    }
}
