//! Forward kinematics, Jacobians and centre of mass into a preallocated workspace.

use nalgebra::{DMatrix, Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::model::{JointKind, Model};
use crate::KinematicsError;

/// Whether the base (the root link) is fixed in the world or a 6-DoF free flyer.
///
/// Floating-base velocity convention (the MuJoCo free-joint convention, also used by mink):
/// the first six velocity entries are `[v; ω]`, `v` the linear velocity of the root origin in
/// world axes and `ω` the angular velocity of the root in its own (body) axes. Integration is
/// `p += v·dt`, `R ← R·exp(ω·dt)`; see [`integrate_base`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Base {
    Fixed,
    Floating,
}

impl Base {
    /// Number of velocity entries the base contributes.
    pub fn dof_count(self) -> usize {
        match self {
            Base::Fixed => 0,
            Base::Floating => 6,
        }
    }
}

/// Axes in which a frame Jacobian expresses the frame's spatial velocity (rows `[v; ω]`,
/// `v` the velocity of the frame origin).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// World axes (Pinocchio's LOCAL_WORLD_ALIGNED).
    WorldAligned,
    /// The frame's own axes (Pinocchio's LOCAL).
    Local,
}

/// Workspace of one model: every link pose, joint axes and centre-of-mass terms. Sized once by
/// [`Data::new`]; [`Data::forward`] and the Jacobian functions do not allocate.
#[derive(Debug, Clone)]
pub struct Data {
    link_poses: Vec<Isometry3<f64>>,
    /// World axis of each configuration entry's joint.
    dof_axes_world: Vec<Vector3<f64>>,
    /// World position of each link's centre of mass times its mass.
    subtree_mass_moment: Vec<Vector3<f64>>,
    subtree_mass_kg: Vec<f64>,
    com_world_m: Vector3<f64>,
    dof_count: usize,
}

impl Data {
    pub fn new(model: &Model) -> Self {
        let n_links = model.links().len();
        Data {
            link_poses: vec![Isometry3::identity(); n_links],
            dof_axes_world: vec![Vector3::zeros(); model.dof_count()],
            subtree_mass_moment: vec![Vector3::zeros(); n_links],
            subtree_mass_kg: vec![0.0; n_links],
            com_world_m: Vector3::zeros(),
            dof_count: model.dof_count(),
        }
    }

    /// Computes every link pose and the centre of mass for the root pose `base` and joint
    /// configuration `q` (configuration order of the model; rad for revolute, m for prismatic).
    pub fn forward(
        &mut self,
        model: &Model,
        base: &Isometry3<f64>,
        q: &[f64],
    ) -> Result<(), KinematicsError> {
        if q.len() != self.dof_count {
            return Err(KinematicsError::ConfigurationLength {
                expected: self.dof_count,
                got: q.len(),
            });
        }
        self.link_poses[0] = *base;
        for joint in model.joints() {
            let parent = self.link_poses[joint.parent_link];
            let at_zero = parent * joint.origin;
            let pose = match (joint.kind, joint.dof) {
                (JointKind::Revolute | JointKind::Continuous, Some(dof)) => {
                    at_zero * UnitQuaternion::from_axis_angle(&joint.axis, q[dof])
                }
                (JointKind::Prismatic, Some(dof)) => {
                    at_zero * Translation3::from(joint.axis.into_inner() * q[dof])
                }
                _ => at_zero,
            };
            if let Some(dof) = joint.dof {
                self.dof_axes_world[dof] = at_zero.rotation * joint.axis.into_inner();
            }
            self.link_poses[joint.child_link] = pose;
        }
        // Centre of mass: accumulate mass moments from the leaves to the root (reverse topological order).
        for (i, link) in model.links().iter().enumerate() {
            self.subtree_mass_kg[i] = link.mass_kg;
            self.subtree_mass_moment[i] =
                (self.link_poses[i] * nalgebra::Point3::from(link.com_local_m)).coords
                    * link.mass_kg;
        }
        for joint in model.joints().iter().rev() {
            let (m, s) = (
                self.subtree_mass_kg[joint.child_link],
                self.subtree_mass_moment[joint.child_link],
            );
            self.subtree_mass_kg[joint.parent_link] += m;
            self.subtree_mass_moment[joint.parent_link] += s;
        }
        let total = self.subtree_mass_kg[0];
        self.com_world_m = if total > 0.0 {
            self.subtree_mass_moment[0] / total
        } else {
            base.translation.vector
        };
        Ok(())
    }

    /// World pose of a link (frame) computed by the last [`Data::forward`].
    pub fn link_pose(&self, link: usize) -> &Isometry3<f64> {
        &self.link_poses[link]
    }

    pub fn link_poses(&self) -> &[Isometry3<f64>] {
        &self.link_poses
    }

    /// Centre of mass of the whole model in world coordinates (m).
    pub fn com(&self) -> Vector3<f64> {
        self.com_world_m
    }

    fn check_columns(
        out: &DMatrix<f64>,
        rows: usize,
        model_dofs: usize,
        base: Base,
    ) -> Result<(), KinematicsError> {
        let cols = model_dofs + base.dof_count();
        if out.nrows() != rows || out.ncols() != cols {
            return Err(KinematicsError::JacobianShape {
                rows,
                cols,
                got_rows: out.nrows(),
                got_cols: out.ncols(),
            });
        }
        Ok(())
    }

    /// 3×nv Jacobian of the world velocity of a point fixed to `link`, the point given in world
    /// coordinates at the current configuration. Columns: base (if floating), then joints.
    pub fn point_jacobian(
        &self,
        model: &Model,
        link: usize,
        point_world: &Vector3<f64>,
        base: Base,
        out: &mut DMatrix<f64>,
    ) -> Result<(), KinematicsError> {
        Self::check_columns(out, 3, model.dof_count(), base)?;
        out.fill(0.0);
        let offset = base.dof_count();
        self.walk_chain(model, link, |dof, kind, axis, joint_origin| {
            let column = match kind {
                JointKind::Prismatic => *axis,
                _ => axis.cross(&(point_world - joint_origin)),
            };
            out.fixed_view_mut::<3, 1>(0, offset + dof)
                .copy_from(&column);
        });
        if base == Base::Floating {
            let root = &self.link_poses[0];
            out.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            let r = root.rotation.to_rotation_matrix().into_inner();
            let lever = point_world - root.translation.vector;
            out.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-lever.cross_matrix() * r));
        }
        Ok(())
    }

    /// 6×nv Jacobian of the spatial velocity `[v; ω]` of `link`'s frame (rows: linear, angular).
    pub fn frame_jacobian(
        &self,
        model: &Model,
        link: usize,
        reference: ReferenceFrame,
        base: Base,
        out: &mut DMatrix<f64>,
    ) -> Result<(), KinematicsError> {
        Self::check_columns(out, 6, model.dof_count(), base)?;
        out.fill(0.0);
        let offset = base.dof_count();
        let frame = self.link_poses[link];
        let p = frame.translation.vector;
        self.walk_chain(model, link, |dof, kind, axis, joint_origin| {
            let (linear, angular) = match kind {
                JointKind::Prismatic => (*axis, Vector3::zeros()),
                _ => (axis.cross(&(p - joint_origin)), *axis),
            };
            out.fixed_view_mut::<3, 1>(0, offset + dof)
                .copy_from(&linear);
            out.fixed_view_mut::<3, 1>(3, offset + dof)
                .copy_from(&angular);
        });
        if base == Base::Floating {
            let root = &self.link_poses[0];
            let r = root.rotation.to_rotation_matrix().into_inner();
            let lever = p - root.translation.vector;
            out.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            out.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-lever.cross_matrix() * r));
            out.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        }
        if reference == ReferenceFrame::Local {
            let rt = frame.rotation.inverse().to_rotation_matrix().into_inner();
            for mut column in out.column_iter_mut() {
                let linear = rt * Vector3::new(column[0], column[1], column[2]);
                let angular = rt * Vector3::new(column[3], column[4], column[5]);
                column.fixed_rows_mut::<3>(0).copy_from(&linear);
                column.fixed_rows_mut::<3>(3).copy_from(&angular);
            }
        }
        Ok(())
    }

    /// 3×nv Jacobian of the centre of mass (world coordinates).
    pub fn com_jacobian(
        &self,
        model: &Model,
        base: Base,
        out: &mut DMatrix<f64>,
    ) -> Result<(), KinematicsError> {
        Self::check_columns(out, 3, model.dof_count(), base)?;
        out.fill(0.0);
        let total = self.subtree_mass_kg[0];
        if total <= 0.0 {
            return Ok(());
        }
        let offset = base.dof_count();
        for joint in model.joints() {
            let Some(dof) = joint.dof else { continue };
            let child = joint.child_link;
            let axis = self.dof_axes_world[dof];
            let column = match joint.kind {
                JointKind::Prismatic => axis * (self.subtree_mass_kg[child] / total),
                _ => {
                    let origin = self.link_poses[child].translation.vector;
                    axis.cross(
                        &(self.subtree_mass_moment[child] - origin * self.subtree_mass_kg[child]),
                    ) / total
                }
            };
            out.fixed_view_mut::<3, 1>(0, offset + dof)
                .copy_from(&column);
        }
        if base == Base::Floating {
            let root = &self.link_poses[0];
            let r = root.rotation.to_rotation_matrix().into_inner();
            let lever = self.com_world_m - root.translation.vector;
            out.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&Matrix3::identity());
            out.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(-lever.cross_matrix() * r));
        }
        Ok(())
    }

    /// Calls `f(dof, kind, world axis, world joint origin)` for every moving joint between `link` and the root.
    fn walk_chain(
        &self,
        model: &Model,
        link: usize,
        mut f: impl FnMut(usize, JointKind, &Vector3<f64>, &Vector3<f64>),
    ) {
        let joints = model.joints();
        let mut current = model.links()[link].parent_joint;
        while let Some(j) = current {
            let joint = &joints[j];
            if let Some(dof) = joint.dof {
                let origin = self.link_poses[joint.child_link].translation.vector;
                f(dof, joint.kind, &self.dof_axes_world[dof], &origin);
            }
            current = model.links()[joint.parent_link].parent_joint;
        }
    }
}

/// Integrates a floating-base velocity `[v_world; ω_body]` (see [`Base`]) over `dt_s`.
pub fn integrate_base(base: &Isometry3<f64>, velocity: &[f64], dt_s: f64) -> Isometry3<f64> {
    let v = Vector3::new(velocity[0], velocity[1], velocity[2]);
    let w = Vector3::new(velocity[3], velocity[4], velocity[5]);
    // Renormalise so that long integrations do not drift off the unit sphere.
    let rotation = UnitQuaternion::new_normalize(
        (base.rotation * UnitQuaternion::from_scaled_axis(w * dt_s)).into_inner(),
    );
    Isometry3::from_parts(
        Translation3::from(base.translation.vector + v * dt_s),
        rotation,
    )
}
