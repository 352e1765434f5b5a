//! The kinematic tree built from a URDF.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::KinematicsError;

/// How a joint moves its child link relative to the joint frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Fixed,
    /// Rotation about `axis` (rad), bounded by its limits.
    Revolute,
    /// Rotation about `axis` (rad), unbounded.
    Continuous,
    /// Translation along `axis` (m), bounded by its limits.
    Prismatic,
}

/// Position, velocity and effort limits of a moving joint (rad or m, rad/s or m/s, N·m or N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

/// One URDF joint. Its frame is the child link frame at zero motion (URDF convention).
#[derive(Debug, Clone)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Child link frame relative to the parent link frame at zero motion.
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint (child) frame; unused for fixed joints.
    pub axis: Unit<Vector3<f64>>,
    pub parent_link: usize,
    pub child_link: usize,
    /// Index of this joint in the configuration vector, for moving joints.
    pub dof: Option<usize>,
    /// `None` for continuous and fixed joints.
    pub limits: Option<JointLimits>,
}

/// A simple shape attached to a link, from the URDF `<collision>` elements.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Sphere {
        radius_m: f64,
    },
    /// Along the local z axis, centred on the origin.
    Cylinder {
        radius_m: f64,
        length_m: f64,
    },
    /// Along the local z axis, centred on the origin (`length_m` is the segment, without the caps).
    Capsule {
        radius_m: f64,
        length_m: f64,
    },
    Box {
        size_m: Vector3<f64>,
    },
    Mesh {
        filename: String,
    },
}

/// A collision shape and where it sits in its link frame.
#[derive(Debug, Clone)]
pub struct CollisionShape {
    pub origin: Isometry3<f64>,
    pub shape: Shape,
}

/// One URDF link (every link is also a frame whose pose forward kinematics computes).
#[derive(Debug, Clone)]
pub struct Link {
    pub name: String,
    /// The joint whose child this link is; `None` for the root.
    pub parent_joint: Option<usize>,
    pub mass_kg: f64,
    /// Centre of mass in the link frame.
    pub com_local_m: Vector3<f64>,
    /// Inertia about the centre of mass, in the link frame (kg·m²).
    pub inertia_kg_m2: Matrix3<f64>,
    pub collisions: Vec<CollisionShape>,
}

/// A kinematic tree: links in topological order (every parent before its children), the root first.
#[derive(Debug, Clone)]
pub struct Model {
    pub name: String,
    links: Vec<Link>,
    joints: Vec<Joint>,
    /// Joint index of each configuration entry.
    dof_joints: Vec<usize>,
    link_by_name: HashMap<String, usize>,
    joint_by_name: HashMap<String, usize>,
    total_mass_kg: f64,
}

fn isometry_from_pose(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [roll, pitch, yaw] = pose.rpy.0;
    // URDF rpy is extrinsic x-y-z, i.e. R = Rz(yaw)·Ry(pitch)·Rx(roll), which is nalgebra's from_euler_angles.
    let rotation =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(roll, pitch, yaw));
    Isometry3::from_parts(Translation3::new(x, y, z), rotation)
}

impl Model {
    /// Loads a URDF file; moving joints take configuration indices in the file's joint order.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, KinematicsError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| KinematicsError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_urdf_str(&text)
    }

    /// Parses URDF text; moving joints take configuration indices in the file's joint order.
    pub fn from_urdf_str(text: &str) -> Result<Self, KinematicsError> {
        let robot =
            urdf_rs::read_from_string(text).map_err(|e| KinematicsError::Urdf(e.to_string()))?;
        Self::from_urdf_robot(&robot)
    }

    /// Builds the tree from a parsed URDF.
    pub fn from_urdf_robot(robot: &urdf_rs::Robot) -> Result<Self, KinematicsError> {
        let mut link_index_in_file: HashMap<&str, usize> = HashMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if link_index_in_file.insert(link.name.as_str(), i).is_some() {
                return Err(KinematicsError::Urdf(format!(
                    "link '{}' is defined twice",
                    link.name
                )));
            }
        }
        if robot.links.is_empty() {
            return Err(KinematicsError::Urdf("the URDF has no link".into()));
        }
        // child link (file index) -> joint (file index)
        let mut parent_joint_of: HashMap<usize, usize> = HashMap::new();
        let mut children_of: HashMap<usize, Vec<usize>> = HashMap::new();
        for (j, joint) in robot.joints.iter().enumerate() {
            let parent = *link_index_in_file
                .get(joint.parent.link.as_str())
                .ok_or_else(|| {
                    KinematicsError::Urdf(format!(
                        "joint '{}' names unknown parent link '{}'",
                        joint.name, joint.parent.link
                    ))
                })?;
            let child = *link_index_in_file
                .get(joint.child.link.as_str())
                .ok_or_else(|| {
                    KinematicsError::Urdf(format!(
                        "joint '{}' names unknown child link '{}'",
                        joint.name, joint.child.link
                    ))
                })?;
            if parent_joint_of.insert(child, j).is_some() {
                return Err(KinematicsError::Urdf(format!(
                    "link '{}' has two parent joints",
                    joint.child.link
                )));
            }
            children_of.entry(parent).or_default().push(j);
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|i| !parent_joint_of.contains_key(i))
            .collect();
        if roots.len() != 1 {
            let names: Vec<&str> = roots
                .iter()
                .map(|&i| robot.links[i].name.as_str())
                .collect();
            return Err(KinematicsError::Urdf(format!(
                "expected exactly one root link, found {names:?}"
            )));
        }

        // Breadth-first order from the root: parents always precede children.
        let mut order = vec![roots[0]];
        let mut new_index_of_file_link: HashMap<usize, usize> = HashMap::from([(roots[0], 0)]);
        let mut joint_order: Vec<usize> = Vec::new();
        let mut head = 0;
        while head < order.len() {
            let file_link = order[head];
            head += 1;
            if let Some(joints) = children_of.get(&file_link) {
                for &j in joints {
                    let child = link_index_in_file[robot.joints[j].child.link.as_str()];
                    new_index_of_file_link.insert(child, order.len());
                    order.push(child);
                    joint_order.push(j);
                }
            }
        }
        if order.len() != robot.links.len() {
            return Err(KinematicsError::Urdf(
                "the joints do not form a tree (a cycle or a detached link)".into(),
            ));
        }

        // Moving joints get configuration indices in the file's joint order.
        let mut dof_of_file_joint: HashMap<usize, usize> = HashMap::new();
        for (j, joint) in robot.joints.iter().enumerate() {
            match joint.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous | urdf_rs::JointType::Prismatic => {
                    let next = dof_of_file_joint.len();
                    dof_of_file_joint.insert(j, next);
                }
                urdf_rs::JointType::Fixed => {}
                ref other => {
                    return Err(KinematicsError::Urdf(format!(
                        "joint '{}' has unsupported type {other:?} (revolute, continuous, prismatic and fixed are supported)",
                        joint.name
                    )))
                }
            }
        }

        let mut joints = Vec::with_capacity(joint_order.len());
        let mut joint_new_index_of_file: HashMap<usize, usize> = HashMap::new();
        for &j in &joint_order {
            let joint = &robot.joints[j];
            let kind = match joint.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Fixed,
            };
            let axis_raw = Vector3::from(joint.axis.xyz.0);
            let axis = if kind == JointKind::Fixed {
                Vector3::x_axis()
            } else {
                Unit::try_new(axis_raw, 1e-12).ok_or_else(|| {
                    KinematicsError::Urdf(format!("joint '{}' has a zero axis", joint.name))
                })?
            };
            let limits = match kind {
                JointKind::Revolute | JointKind::Prismatic => {
                    if joint.limit.lower.is_nan()
                        || joint.limit.upper.is_nan()
                        || joint.limit.lower > joint.limit.upper
                    {
                        return Err(KinematicsError::Urdf(format!(
                            "joint '{}' has lower limit {} above upper limit {}",
                            joint.name, joint.limit.lower, joint.limit.upper
                        )));
                    }
                    Some(JointLimits {
                        lower: joint.limit.lower,
                        upper: joint.limit.upper,
                        velocity: joint.limit.velocity,
                        effort: joint.limit.effort,
                    })
                }
                _ => None,
            };
            joint_new_index_of_file.insert(j, joints.len());
            joints.push(Joint {
                name: joint.name.clone(),
                kind,
                origin: isometry_from_pose(&joint.origin),
                axis,
                parent_link: new_index_of_file_link
                    [&link_index_in_file[joint.parent.link.as_str()]],
                child_link: new_index_of_file_link[&link_index_in_file[joint.child.link.as_str()]],
                dof: dof_of_file_joint.get(&j).copied(),
                limits,
            });
        }
        let mut dof_joints = vec![0; dof_of_file_joint.len()];
        for (&file_joint, &dof) in &dof_of_file_joint {
            dof_joints[dof] = joint_new_index_of_file[&file_joint];
        }

        let links: Vec<Link> = order
            .iter()
            .map(|&file_link| {
                let link = &robot.links[file_link];
                let inertial = &link.inertial;
                let frame = isometry_from_pose(&inertial.origin);
                let i = &inertial.inertia;
                let inertia_in_inertial_frame = Matrix3::new(
                    i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
                );
                let r = frame.rotation.to_rotation_matrix();
                let collisions = link
                    .collision
                    .iter()
                    .map(|c| CollisionShape {
                        origin: isometry_from_pose(&c.origin),
                        shape: match &c.geometry {
                            urdf_rs::Geometry::Sphere { radius } => {
                                Shape::Sphere { radius_m: *radius }
                            }
                            urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                                radius_m: *radius,
                                length_m: *length,
                            },
                            urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                                radius_m: *radius,
                                length_m: *length,
                            },
                            urdf_rs::Geometry::Box { size } => Shape::Box {
                                size_m: Vector3::from(size.0),
                            },
                            urdf_rs::Geometry::Mesh { filename, .. } => Shape::Mesh {
                                filename: filename.clone(),
                            },
                        },
                    })
                    .collect();
                Link {
                    name: link.name.clone(),
                    parent_joint: parent_joint_of
                        .get(&file_link)
                        .map(|j| joint_new_index_of_file[j]),
                    mass_kg: inertial.mass.value,
                    com_local_m: frame.translation.vector,
                    inertia_kg_m2: r.matrix() * inertia_in_inertial_frame * r.matrix().transpose(),
                    collisions,
                }
            })
            .collect();
        let total_mass_kg = links.iter().map(|l| l.mass_kg).sum();
        let link_by_name = links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.clone(), i))
            .collect();
        let joint_by_name = joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.clone(), i))
            .collect();
        Ok(Model {
            name: robot.name.clone(),
            links,
            joints,
            dof_joints,
            link_by_name,
            joint_by_name,
            total_mass_kg,
        })
    }

    /// Reorders the configuration vector so that entry i is the joint named `names[i]`.
    /// Every moving joint must be named exactly once.
    pub fn with_joint_order(mut self, names: &[&str]) -> Result<Self, KinematicsError> {
        if names.len() != self.dof_joints.len() {
            return Err(KinematicsError::JointOrder(format!(
                "{} names given for {} moving joints",
                names.len(),
                self.dof_joints.len()
            )));
        }
        let mut new_dof_joints = Vec::with_capacity(names.len());
        for name in names {
            let j = *self
                .joint_by_name
                .get(*name)
                .ok_or_else(|| KinematicsError::JointOrder(format!("no joint named '{name}'")))?;
            if self.joints[j].dof.is_none() {
                return Err(KinematicsError::JointOrder(format!(
                    "joint '{name}' is fixed"
                )));
            }
            if new_dof_joints.contains(&j) {
                return Err(KinematicsError::JointOrder(format!(
                    "joint '{name}' is named twice"
                )));
            }
            new_dof_joints.push(j);
        }
        for (dof, &j) in new_dof_joints.iter().enumerate() {
            self.joints[j].dof = Some(dof);
        }
        self.dof_joints = new_dof_joints;
        Ok(self)
    }

    /// Number of moving joints (the length of the joint configuration).
    pub fn dof_count(&self) -> usize {
        self.dof_joints.len()
    }

    pub fn links(&self) -> &[Link] {
        &self.links
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_by_name.get(name).copied()
    }

    pub fn link(&self, name: &str) -> Result<usize, KinematicsError> {
        self.link_index(name)
            .ok_or_else(|| KinematicsError::UnknownFrame(name.to_string()))
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_by_name.get(name).copied()
    }

    /// Configuration index of the moving joint named `name`.
    pub fn dof_index(&self, name: &str) -> Option<usize> {
        self.joint_index(name).and_then(|j| self.joints[j].dof)
    }

    /// The joint behind configuration entry `dof`.
    pub fn dof_joint(&self, dof: usize) -> &Joint {
        &self.joints[self.dof_joints[dof]]
    }

    /// Names of the moving joints in configuration order.
    pub fn dof_names(&self) -> impl Iterator<Item = &str> {
        self.dof_joints
            .iter()
            .map(|&j| self.joints[j].name.as_str())
    }

    pub fn total_mass_kg(&self) -> f64 {
        self.total_mass_kg
    }

    /// Parent link of `link`, `None` for the root.
    pub fn parent_link(&self, link: usize) -> Option<usize> {
        self.links[link]
            .parent_joint
            .map(|j| self.joints[j].parent_link)
    }
}
