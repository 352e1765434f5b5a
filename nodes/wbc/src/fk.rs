//! [`BodyKinematics`] on the project's URDF (`urdf/g1_29dof.urdf`): the observed bodies are URDF links,
//! the tracking frames are the URDF's `*_track` frames.

use crate::g1::{JOINT_NAMES, NUM_JOINTS, OBSERVED_BODIES};
use crate::observation::{BodyKinematics, NUM_BODIES};
use kinematics::{Data, KinematicsError, Model};
use nalgebra::Isometry3;

pub struct UrdfBodyKinematics {
    model: Model,
    data: Data,
    bodies: [usize; NUM_BODIES],
}

impl UrdfBodyKinematics {
    /// Uses `model` with its configuration reordered to motor order; every observed body must exist.
    pub fn new(model: Model) -> Result<Self, KinematicsError> {
        let model = model.with_joint_order(&JOINT_NAMES)?;
        let mut bodies = [0usize; NUM_BODIES];
        for (b, name) in bodies.iter_mut().zip(OBSERVED_BODIES) {
            *b = model.link(name)?;
        }
        let data = Data::new(&model);
        Ok(UrdfBodyKinematics {
            model,
            data,
            bodies,
        })
    }

    pub fn from_urdf_file(path: impl AsRef<std::path::Path>) -> Result<Self, KinematicsError> {
        Self::new(Model::from_urdf_file(path)?)
    }

    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl BodyKinematics for UrdfBodyKinematics {
    fn observed_body_poses(
        &mut self,
        root: &Isometry3<f64>,
        joints: &[f64; NUM_JOINTS],
        out: &mut [Isometry3<f64>; NUM_BODIES],
    ) {
        self.data
            .forward(&self.model, root, joints)
            .expect("the model has the 29 motor joints (checked in new)");
        for (o, b) in out.iter_mut().zip(self.bodies) {
            *o = *self.data.link_pose(b);
        }
    }
}
