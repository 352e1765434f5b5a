//! A velocity-commanded walking policy behind its ONNX contract (holosoma's locomotion export):
//!
//! | name | dtype | shape | meaning |
//! |---|---|---|---|
//! | input `actor_obs` | float32 | [1, 100] | [`crate::locomotion::observation`] |
//! | output `action` | float32 | [1, 29] | raw action, motor order ([`LocomotionSpec::joint_targets`]) |
//!
//! The file's metadata_props describe it: `dof_names` (JSON list, must be the Unitree motor order),
//! `kp`, `kd` (JSON lists, the PD gains it was trained with, N·m/rad and N·m·s/rad) and `command_ranges`
//! (JSON object, `lin_vel_x`, `lin_vel_y`, `ang_vel_yaw` as [lo, hi]). All are checked at load.

use crate::g1::{JOINT_NAMES, NUM_JOINTS};
use crate::locomotion::{
    observation, GaitPhase, LocomotionSpec, ProprioState, VelocityCommand, OBSERVATION_DIM,
};
use crate::policy::{joint_action, open_session, PolicyError};
use ort::session::Session;
use ort::value::TensorRef;
use std::path::Path;

pub const INPUT_OBSERVATION: &str = "actor_obs";
pub const OUTPUT_ACTION: &str = "action";

/// The command ranges the policy was trained on ([lo, hi] each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRanges {
    pub vx_m_s: [f64; 2],
    pub vy_m_s: [f64; 2],
    pub yaw_rate_rad_s: [f64; 2],
}

impl CommandRanges {
    /// The command clamped into the trained ranges.
    pub fn clamp(&self, c: &VelocityCommand) -> VelocityCommand {
        VelocityCommand {
            vx_m_s: c.vx_m_s.clamp(self.vx_m_s[0], self.vx_m_s[1]),
            vy_m_s: c.vy_m_s.clamp(self.vy_m_s[0], self.vy_m_s[1]),
            yaw_rate_rad_s: c
                .yaw_rate_rad_s
                .clamp(self.yaw_rate_rad_s[0], self.yaw_rate_rad_s[1]),
        }
    }
}

/// What the ONNX file says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyMetadata {
    pub kp: [f64; NUM_JOINTS],
    pub kd: [f64; NUM_JOINTS],
    pub command_ranges: CommandRanges,
}

/// Parses and checks the metadata_props of a locomotion export (`lookup` gives a key's value).
pub fn parse_metadata(lookup: impl Fn(&str) -> Option<String>) -> Result<PolicyMetadata, String> {
    let get = |key: &str| lookup(key).ok_or_else(|| format!("metadata_props has no `{key}`"));
    let json = |key: &str| -> Result<serde_json::Value, String> {
        serde_json::from_str(&get(key)?).map_err(|e| format!("metadata `{key}` is not JSON: {e}"))
    };
    let names: Vec<String> = serde_json::from_value(json("dof_names")?)
        .map_err(|e| format!("metadata `dof_names`: {e}"))?;
    if names.len() != NUM_JOINTS || names.iter().zip(JOINT_NAMES.iter()).any(|(a, b)| a != b) {
        return Err(format!(
            "metadata `dof_names` is not the G1 29-DoF motor order (got {} names: {:?})",
            names.len(),
            names.iter().take(3).collect::<Vec<_>>()
        ));
    }
    let gains = |key: &str| -> Result<[f64; NUM_JOINTS], String> {
        let v: Vec<f64> =
            serde_json::from_value(json(key)?).map_err(|e| format!("metadata `{key}`: {e}"))?;
        if v.len() != NUM_JOINTS || v.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
            return Err(format!(
                "metadata `{key}` needs {NUM_JOINTS} non-negative gains, got {v:?}"
            ));
        }
        Ok(std::array::from_fn(|i| v[i]))
    };
    let ranges = json("command_ranges")?;
    let range = |key: &str| -> Result<[f64; 2], String> {
        let v: Vec<f64> = serde_json::from_value(ranges.get(key).cloned().unwrap_or_default())
            .map_err(|e| format!("metadata `command_ranges.{key}`: {e}"))?;
        match v.as_slice() {
            [lo, hi] if lo.is_finite() && hi.is_finite() && lo <= hi => Ok([*lo, *hi]),
            _ => Err(format!(
                "metadata `command_ranges.{key}` must be [lo, hi], got {v:?}"
            )),
        }
    };
    Ok(PolicyMetadata {
        kp: gains("kp")?,
        kd: gains("kd")?,
        command_ranges: CommandRanges {
            vx_m_s: range("lin_vel_x")?,
            vy_m_s: range("lin_vel_y")?,
            yaw_rate_rad_s: range("ang_vel_yaw")?,
        },
    })
}

/// A loaded walking policy and the state one episode of it carries (gait clock, last action).
pub struct LocomotionPolicy {
    session: Session,
    spec: LocomotionSpec,
    metadata: PolicyMetadata,
    phase: GaitPhase,
    last_action: [f32; NUM_JOINTS],
}

/// One tick's result.
#[derive(Debug, Clone, PartialEq)]
pub struct LocomotionStep {
    /// Joint position targets, rad, motor order.
    pub joint_targets: [f64; NUM_JOINTS],
    /// The command the policy saw (clamped into its trained ranges).
    pub command: VelocityCommand,
    pub standing: bool,
}

impl LocomotionPolicy {
    pub fn load(
        model: &Path,
        spec: LocomotionSpec,
        intra_threads: usize,
    ) -> Result<Self, PolicyError> {
        let path = model.display().to_string();
        let session = open_session(model, intra_threads)?;
        let contract = |message: String| PolicyError::Contract {
            path: path.clone(),
            message,
        };
        if !session
            .inputs()
            .iter()
            .any(|i| i.name() == INPUT_OBSERVATION)
        {
            return Err(contract(format!("missing input `{INPUT_OBSERVATION}`")));
        }
        if !session.outputs().iter().any(|o| o.name() == OUTPUT_ACTION) {
            return Err(contract(format!("missing output `{OUTPUT_ACTION}`")));
        }
        let metadata = {
            let meta = session.metadata().map_err(|e| contract(e.to_string()))?;
            parse_metadata(|key| meta.custom(key)).map_err(contract)?
        };
        let mut policy = LocomotionPolicy {
            session,
            phase: GaitPhase::new(&spec),
            spec,
            metadata,
            last_action: [0.0; NUM_JOINTS],
        };
        // One dry run proves the shapes fit, at start rather than on the robot.
        policy
            .infer(&[0.0; OBSERVATION_DIM])
            .map_err(|e| contract(e.to_string()))?;
        Ok(policy)
    }

    pub fn spec(&self) -> &LocomotionSpec {
        &self.spec
    }

    pub fn metadata(&self) -> &PolicyMetadata {
        &self.metadata
    }

    /// A new episode: gait clock at its start, no previous action.
    pub fn reset(&mut self) {
        self.phase = GaitPhase::new(&self.spec);
        self.last_action = [0.0; NUM_JOINTS];
    }

    /// The raw action for one observation.
    pub fn infer(
        &mut self,
        obs: &[f32; OBSERVATION_DIM],
    ) -> Result<[f32; NUM_JOINTS], PolicyError> {
        let err = |e: ort::Error| PolicyError::Inference(e.to_string());
        let input =
            TensorRef::from_array_view(([1usize, OBSERVATION_DIM], &obs[..])).map_err(err)?;
        let outputs = self
            .session
            .run(ort::inputs![INPUT_OBSERVATION => input])
            .map_err(err)?;
        let (_, data) = outputs[OUTPUT_ACTION]
            .try_extract_tensor::<f32>()
            .map_err(err)?;
        joint_action(data)
    }

    /// One policy tick: command clamped to the trained ranges, gait clock advanced, observation built,
    /// inference, joint targets.
    pub fn step(
        &mut self,
        state: &ProprioState,
        command: &VelocityCommand,
    ) -> Result<LocomotionStep, PolicyError> {
        let command = self.metadata.command_ranges.clamp(command);
        self.phase.advance(&command);
        let obs = observation(&self.spec, state, &command, &self.phase, &self.last_action);
        let action = self.infer(&obs)?;
        // The training code keeps the clipped raw action as the next observation's `actions` term.
        let clip = self.spec.action_clip as f32;
        self.last_action = action.map(|a| a.clamp(-clip, clip));
        Ok(LocomotionStep {
            joint_targets: self.spec.joint_targets(&action),
            command,
            standing: self.phase.standing(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn holosoma_like() -> HashMap<&'static str, String> {
        let names: Vec<&str> = JOINT_NAMES.to_vec();
        HashMap::from([
            ("dof_names", serde_json::to_string(&names).unwrap()),
            ("kp", serde_json::to_string(&[40.0; NUM_JOINTS]).unwrap()),
            ("kd", serde_json::to_string(&[2.0; NUM_JOINTS]).unwrap()),
            (
                "command_ranges",
                r#"{"lin_vel_x": [-1.0, 1.0], "lin_vel_y": [-0.5, 0.5], "ang_vel_yaw": [-1.0, 1.0], "heading": [-3.14, 3.14]}"#
                    .to_string(),
            ),
        ])
    }

    #[test]
    fn metadata_of_a_holosoma_export_is_read() {
        let m = holosoma_like();
        let meta = parse_metadata(|k| m.get(k).cloned()).unwrap();
        assert_eq!(meta.kp[0], 40.0);
        assert_eq!(meta.command_ranges.vy_m_s, [-0.5, 0.5]);
        let c = meta.command_ranges.clamp(&VelocityCommand {
            vx_m_s: 2.0,
            vy_m_s: -0.7,
            yaw_rate_rad_s: 0.2,
        });
        assert_eq!((c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s), (1.0, -0.5, 0.2));
    }

    #[test]
    fn metadata_with_another_joint_order_or_missing_gains_is_refused() {
        let mut m = holosoma_like();
        let mut names: Vec<&str> = JOINT_NAMES.to_vec();
        names.swap(0, 1);
        m.insert("dof_names", serde_json::to_string(&names).unwrap());
        let err = parse_metadata(|k| m.get(k).cloned()).unwrap_err();
        assert!(err.contains("motor order"), "{err}");
        let mut m = holosoma_like();
        m.remove("kd");
        let err = parse_metadata(|k| m.get(k).cloned()).unwrap_err();
        assert!(err.contains("`kd`"), "{err}");
        let mut m = holosoma_like();
        m.insert("kp", "[1, 2]".into());
        assert!(parse_metadata(|k| m.get(k).cloned()).is_err());
    }
}
