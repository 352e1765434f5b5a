//! The learned policy behind its ONNX contract.
//!
//! | name | dtype | shape | meaning |
//! |---|---|---|---|
//! | input `state` | float32 | [1, 6, 231] | state window, oldest first, normalised ([`crate::observation::Normalizer`]) |
//! | input `goal` | float32 | [1, G] | goal vector, G = 21·H + 29 (+3 with angular velocity); 134 for H = 5 |
//! | input `last_index` | int64 | [1] | index of the newest valid frame, min(ticks, 6) − 1 |
//! | output `action` | float32 | [1, 29] | mean action μ in motor order (target = offset + scale·μ) |
//!
//! The recurrent net restarts from a zero hidden state on every call (the deployment re-runs the window
//! each tick) and its output is read at `last_index`, which is why that index is an input.

use crate::g1::{action_to_position, NUM_JOINTS};
use crate::observation::{Normalizer, Observation, STATE_DIM, STATE_FRAMES};
use ort::environment::Environment;
use ort::session::Session;
use ort::value::TensorRef;
use std::path::Path;

pub const INPUT_STATE: &str = "state";
pub const INPUT_GOAL: &str = "goal";
pub const INPUT_LAST_INDEX: &str = "last_index";
pub const OUTPUT_ACTION: &str = "action";

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("ONNX Runtime could not be loaded from {path}: {message} (set ORT_DYLIB_PATH to libonnxruntime.so)")]
    Runtime { path: String, message: String },
    #[error("cannot load policy model {path}: {message}")]
    Load { path: String, message: String },
    #[error("policy model {path} does not follow the contract: {message}")]
    Contract { path: String, message: String },
    #[error("policy inference failed: {0}")]
    Inference(String),
    #[error("policy output has non-finite values")]
    NonFinite,
}

/// A loaded policy: model, normaliser and reusable buffers.
pub struct OnnxPolicy {
    session: Session,
    normalizer: Normalizer,
    goal_dim: usize,
    state: Vec<f32>,
}

/// Loads ONNX Runtime from `ORT_DYLIB_PATH` (or the system library) once per process.
pub fn runtime() -> Result<&'static Environment, PolicyError> {
    static ENVIRONMENT: std::sync::OnceLock<Result<Environment, String>> =
        std::sync::OnceLock::new();
    let path = std::env::var("ORT_DYLIB_PATH").unwrap_or_else(|_| "libonnxruntime.so".into());
    ENVIRONMENT
        .get_or_init(|| {
            let builder = ort::init_from(&path).map_err(|e| e.to_string())?;
            builder.with_name("head").build().map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|message| PolicyError::Runtime {
            path,
            message: message.clone(),
        })
}

/// An ONNX Runtime session for `model` on `intra_threads` threads (every policy of this crate loads this way).
pub fn open_session(model: &Path, intra_threads: usize) -> Result<Session, PolicyError> {
    let environment = runtime()?;
    let load = |message: String| PolicyError::Load {
        path: model.display().to_string(),
        message,
    };
    Session::builder(environment)
        .map_err(|e| load(e.to_string()))?
        .with_intra_threads(intra_threads)
        .map_err(|e| load(e.to_string()))?
        .commit_from_file(model)
        .map_err(|e| load(e.to_string()))
}

/// A model's output as one action per joint: the right length and finite, or the error saying which not.
pub fn joint_action(data: &[f32]) -> Result<[f32; NUM_JOINTS], PolicyError> {
    if data.len() != NUM_JOINTS {
        return Err(PolicyError::Inference(format!(
            "action has {} values, expected {NUM_JOINTS}",
            data.len()
        )));
    }
    let mut action = [0f32; NUM_JOINTS];
    action.copy_from_slice(data);
    if action.iter().any(|v| !v.is_finite()) {
        return Err(PolicyError::NonFinite);
    }
    Ok(action)
}

impl OnnxPolicy {
    /// Loads `model` and checks its inputs and outputs against the contract for a goal of `goal_dim`.
    /// `intra_threads` is the number of threads inference may use (1 keeps a control loop predictable).
    pub fn load(
        model: &Path,
        normalizer: Normalizer,
        goal_dim: usize,
        intra_threads: usize,
    ) -> Result<Self, PolicyError> {
        let path = model.display().to_string();
        normalizer.validate().map_err(|e| PolicyError::Contract {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let session = open_session(model, intra_threads)?;
        let inputs: Vec<String> = session
            .inputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        for name in [INPUT_STATE, INPUT_GOAL, INPUT_LAST_INDEX] {
            if !inputs.iter().any(|n| n == name) {
                return Err(PolicyError::Contract {
                    path,
                    message: format!("missing input `{name}` (has {inputs:?})"),
                });
            }
        }
        if !session.outputs().iter().any(|o| o.name() == OUTPUT_ACTION) {
            return Err(PolicyError::Contract {
                path,
                message: format!("missing output `{OUTPUT_ACTION}`"),
            });
        }
        let mut policy = OnnxPolicy {
            session,
            normalizer,
            goal_dim,
            state: vec![0.0; STATE_FRAMES * STATE_DIM],
        };
        // One dry run proves the shapes fit (a wrong goal width fails here, at start, not on the robot).
        let probe = Observation {
            state: [[0.0; STATE_DIM]; STATE_FRAMES],
            valid_frames: 1,
            goal: vec![0.0; goal_dim],
        };
        policy.infer(&probe).map_err(|e| PolicyError::Contract {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Ok(policy)
    }

    pub fn goal_dim(&self) -> usize {
        self.goal_dim
    }

    /// The raw mean action μ for one observation.
    pub fn infer(&mut self, obs: &Observation) -> Result<[f32; NUM_JOINTS], PolicyError> {
        if obs.goal.len() != self.goal_dim {
            return Err(PolicyError::Inference(format!(
                "goal has {} values, model expects {}",
                obs.goal.len(),
                self.goal_dim
            )));
        }
        let mut window = obs.state;
        self.normalizer.apply(&mut window);
        for (dst, src) in self.state.chunks_exact_mut(STATE_DIM).zip(window.iter()) {
            dst.copy_from_slice(src);
        }
        let last_index = [(obs.valid_frames.clamp(1, STATE_FRAMES) - 1) as i64];
        let err = |e: ort::Error| PolicyError::Inference(e.to_string());
        let state =
            TensorRef::from_array_view(([1usize, STATE_FRAMES, STATE_DIM], &self.state[..]))
                .map_err(err)?;
        let goal =
            TensorRef::from_array_view(([1usize, self.goal_dim], &obs.goal[..])).map_err(err)?;
        let index = TensorRef::from_array_view(([1usize], &last_index[..])).map_err(err)?;
        let outputs = self
            .session
            .run(ort::inputs![INPUT_STATE => state, INPUT_GOAL => goal, INPUT_LAST_INDEX => index])
            .map_err(err)?;
        let (_, data) = outputs[OUTPUT_ACTION]
            .try_extract_tensor::<f32>()
            .map_err(err)?;
        joint_action(data)
    }

    /// Joint position targets (rad, motor order) for one observation.
    pub fn joint_targets(&mut self, obs: &Observation) -> Result<[f64; NUM_JOINTS], PolicyError> {
        let mu = self.infer(obs)?;
        Ok(std::array::from_fn(|i| action_to_position(i, mu[i] as f64)))
    }
}
