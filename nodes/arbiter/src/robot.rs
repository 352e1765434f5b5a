//! What the arbiter needs from the robot description: the fixed transform from the head frame
//! (whose pose localization/head_pose gives) to the reach camera's optical frame, and the hand
//! positions by forward kinematics of a joint state; plus the reach camera's pinhole model and
//! depth lookup.

use std::collections::HashMap;

use anyhow::Context;
use msgs::sensor_msgs::msg::{CameraInfo, Image, JointState};
use nalgebra::{Isometry3, Point3};
use node_runtime::drops::{DropReason, Invalid};
use vision_geometry::camera::PinholeCamera;

/// `urdf/g1_29dof.urdf` of this repository (the default of `urdf_path`).
pub const DEFAULT_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");
pub const LEFT_HAND_FRAME: &str = "left_hand_track";
pub const RIGHT_HAND_FRAME: &str = "right_hand_track";

fn invalid(reason: DropReason, detail: impl Into<String>) -> Invalid {
    Invalid {
        reason,
        detail: detail.into(),
    }
}

/// The robot model with the frames the arbiter uses.
pub struct Robot {
    model: kinematics::Model,
    data: kinematics::Data,
    head: usize,
    left_hand: usize,
    right_hand: usize,
    /// Camera pose in the head frame (both are fixed to the torso).
    camera_in_head: Isometry3<f64>,
    /// The navigation camera's optical frame in the reach camera's (fixed too).
    nav_in_reach: Isometry3<f64>,
}

impl Robot {
    /// Loads the URDF (empty path: the repository's) and checks that both frames exist and
    /// that no joint moves the camera relative to the head.
    pub fn load(
        urdf_path: &str,
        head_frame: &str,
        camera_frame: &str,
        nav_camera_frame: &str,
    ) -> anyhow::Result<Self> {
        let path = if urdf_path.is_empty() {
            DEFAULT_URDF
        } else {
            urdf_path
        };
        let model = kinematics::Model::from_urdf_file(path)
            .with_context(|| format!("parameter 'urdf_path': cannot load {path}"))?;
        let link = |name: &str, param: &str| {
            model
                .link_index(name)
                .with_context(|| format!("parameter '{param}': no frame {name} in {path}"))
        };
        let head = link(head_frame, "head_frame")?;
        let camera = link(camera_frame, "camera_frame")?;
        let nav_camera = link(nav_camera_frame, "nav_camera_frame")?;
        let left_hand = link(LEFT_HAND_FRAME, "urdf_path")?;
        let right_hand = link(RIGHT_HAND_FRAME, "urdf_path")?;
        let mut data = kinematics::Data::new(&model);
        let relative = |from: usize,
                        to: usize,
                        q: &[f64],
                        data: &mut kinematics::Data|
         -> anyhow::Result<Isometry3<f64>> {
            data.forward(&model, &Isometry3::identity(), q)?;
            Ok(data.link_pose(from).inverse() * data.link_pose(to))
        };
        let zero = vec![0.0; model.dof_count()];
        let bent = vec![0.3; model.dof_count()];
        let mut fixed = |from: usize, to: usize, what: &str| -> anyhow::Result<Isometry3<f64>> {
            let a = relative(from, to, &zero, &mut data)?;
            // The transform must not depend on the joints (one rigid body).
            let b = relative(from, to, &bent, &mut data)?;
            if (a.translation.vector - b.translation.vector).norm() > 1e-9
                || a.rotation.angle_to(&b.rotation) > 1e-9
            {
                anyhow::bail!("{what} moves with the joints");
            }
            Ok(a)
        };
        let camera_in_head = fixed(
            head,
            camera,
            &format!("parameter 'camera_frame': {camera_frame} relative to {head_frame}"),
        )?;
        let nav_in_reach = fixed(
            camera,
            nav_camera,
            &format!("parameter 'nav_camera_frame': {nav_camera_frame} relative to {camera_frame}"),
        )?;
        Ok(Robot {
            model,
            data,
            head,
            left_hand,
            right_hand,
            camera_in_head,
            nav_in_reach,
        })
    }

    pub fn camera_in_head(&self) -> Isometry3<f64> {
        self.camera_in_head
    }

    pub fn nav_in_reach(&self) -> Isometry3<f64> {
        self.nav_in_reach
    }

    /// World positions of the left and right hand frames for `joints` and the head pose.
    pub fn hand_positions(
        &mut self,
        joints: &JointState,
        head_world: &Isometry3<f64>,
    ) -> Result<(Point3<f64>, Point3<f64>), Invalid> {
        if joints.name.len() != joints.position.len() {
            return Err(invalid(
                DropReason::WrongLength,
                format!(
                    "{} names, {} positions",
                    joints.name.len(),
                    joints.position.len()
                ),
            ));
        }
        let by_name: HashMap<&str, f64> = joints
            .name
            .iter()
            .map(String::as_str)
            .zip(joints.position.iter().copied())
            .collect();
        let mut q = vec![0.0; self.model.dof_count()];
        for (dof, name) in self.model.dof_names().enumerate() {
            match by_name.get(name) {
                Some(v) if v.is_finite() => q[dof] = *v,
                Some(v) => return Err(invalid(DropReason::NonFinite, format!("{name} = {v}"))),
                None => return Err(invalid(DropReason::Other, format!("joint {name} missing"))),
            }
        }
        self.data
            .forward(&self.model, &Isometry3::identity(), &q)
            .map_err(|e| invalid(DropReason::Other, e.to_string()))?;
        // Root pose in world from the head: world_T_root = world_T_head * (root_T_head)^-1.
        let root = head_world * self.data.link_pose(self.head).inverse();
        let at = |link: usize| root * self.data.link_pose(link) * Point3::origin();
        Ok((at(self.left_hand), at(self.right_hand)))
    }
}

/// A camera's intrinsics from its camera_info (K, size); a non-finite K or a bad focal length or
/// size is dropped with the reason.
pub fn camera_from_info(info: &CameraInfo) -> Result<PinholeCamera, Invalid> {
    node_runtime::drops::check_finite("k", &info.k)?;
    PinholeCamera::from_k(&info.k, info.width, info.height)
        .map_err(|e| invalid(DropReason::Other, e.to_string()))
}

/// A depth image in metres (32FC1, or 16UC1 millimetres as REP-118).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub metres: Vec<f32>,
}

const MILLIMETRES_PER_METRE: f32 = 1000.0;

impl DepthImage {
    pub fn from_image(msg: &Image) -> Result<Self, Invalid> {
        let bytes_per = match msg.encoding.as_str() {
            "32FC1" => 4,
            "16UC1" | "mono16" => 2,
            other => {
                return Err(invalid(
                    DropReason::Malformed,
                    format!("depth encoding {other} (expected 32FC1 or 16UC1)"),
                ))
            }
        };
        let (w, h, step) = (msg.width as usize, msg.height as usize, msg.step as usize);
        if w == 0 || h == 0 || step < w * bytes_per || msg.data.len() < step * h {
            return Err(invalid(
                DropReason::WrongLength,
                format!(
                    "{}x{} {} with step {}: {} bytes",
                    msg.width,
                    msg.height,
                    msg.encoding,
                    msg.step,
                    msg.data.len()
                ),
            ));
        }
        let big = msg.is_bigendian != 0;
        let mut metres = Vec::with_capacity(w * h);
        for row in msg.data.chunks(step).take(h) {
            for px in row[..w * bytes_per].chunks_exact(bytes_per) {
                let v = if bytes_per == 4 {
                    let b = [px[0], px[1], px[2], px[3]];
                    if big {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    }
                } else {
                    let b = [px[0], px[1]];
                    let mm = if big {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    };
                    f32::from(mm) / MILLIMETRES_PER_METRE
                };
                metres.push(v);
            }
        }
        Ok(DepthImage {
            width: msg.width,
            height: msg.height,
            metres,
        })
    }

    /// Median of the valid depths in a `window` x `window` square around (u, v) of a color image
    /// of `color_size` (the depth image may have another resolution; it is registered to color).
    pub fn median_at(
        &self,
        u: f64,
        v: f64,
        color_size: (u32, u32),
        window: u32,
        range_m: (f64, f64),
    ) -> Option<f64> {
        let sx = f64::from(self.width) / f64::from(color_size.0);
        let sy = f64::from(self.height) / f64::from(color_size.1);
        let (cu, cv) = (
            ((u + 0.5) * sx - 0.5).round() as i64,
            ((v + 0.5) * sy - 0.5).round() as i64,
        );
        let half = i64::from(window / 2);
        let mut values: Vec<f64> = Vec::new();
        for y in (cv - half)..=(cv + half) {
            for x in (cu - half)..=(cu + half) {
                if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
                    continue;
                }
                let d = f64::from(self.metres[(y as usize) * self.width as usize + x as usize]);
                if d.is_finite() && d > 0.0 && d >= range_m.0 && d <= range_m.1 {
                    values.push(d);
                }
            }
        }
        if values.is_empty() {
            return None;
        }
        values.sort_by(|a, b| a.total_cmp(b));
        Some(values[values.len() / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn the_camera_is_fixed_to_the_head_and_fk_puts_the_hands_in_front() {
        let mut robot = Robot::load(
            "",
            "head_link",
            "reach_camera_color_optical_frame",
            "nav_camera_optical_frame",
        )
        .unwrap();
        // The two cameras sit a few cm apart; the navigation camera looks ~50 degrees higher
        // (its axis points up, -y, in the reach camera's optical frame).
        let n = robot.nav_in_reach();
        assert!(n.translation.vector.norm() < 0.1, "{n}");
        let axis = n.rotation * Vector3::z();
        assert!(axis.y < -0.7 && axis.y > -0.8, "{axis:?}");
        let c = robot.camera_in_head();
        // The D435 sits in front of the head frame and looks down and forward.
        let axis = c.rotation * Vector3::z();
        assert!(axis.x > 0.3 && axis.z < -0.3, "{axis:?}");
        let mut joints = JointState::default();
        for name in kinematics::G1_MOTOR_JOINT_NAMES {
            joints.name.push(name.to_string());
            joints.position.push(0.0);
        }
        let head = Isometry3::translation(1.0, 2.0, 1.3);
        let (l, r) = robot.hand_positions(&joints, &head).unwrap();
        assert!(l.x > 1.1 && r.x > 1.1 && l.y > 2.1 && r.y < 1.9, "{l} {r}");
        joints.position.pop();
        assert!(robot.hand_positions(&joints, &head).is_err());
    }

    #[test]
    fn depth_median_skips_holes_and_scales_to_the_color_grid() {
        let mut metres = vec![1.5f32; 80 * 60];
        metres[30 * 80 + 40] = f32::NAN;
        metres[30 * 80 + 41] = 0.0;
        let d = DepthImage {
            width: 80,
            height: 60,
            metres,
        };
        // Color 160x120: pixel (80.5, 60.5) is depth pixel (40, 30).
        assert_eq!(
            d.median_at(80.5, 60.5, (160, 120), 3, (0.1, 4.0)),
            Some(1.5)
        );
        assert_eq!(d.median_at(80.5, 60.5, (160, 120), 3, (2.0, 4.0)), None);
    }
}
