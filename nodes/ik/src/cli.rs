//! `headctl kinematics fk|ik`: JSON lines in, JSON lines out.
//!
//! Every input line gives one output line, in order; a line that cannot be used gives
//! `{"line": N, "error": "..."}` and the run goes on (nothing lost, nothing guessed).
//! Quaternions are ROS order `[x, y, z, w]`; positions in metres, joints in rad.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use kinematics::{Base, Data, Model, G1_MOTOR_JOINT_NAMES};
use nalgebra::{DVector, Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::{
    g1, solve_to_tolerance_with_primary, ComTask, Configuration, ConfigurationLimit, DampingTask,
    FrameTask, IkStatus, Limit, PostureTask, SolveOptions, Task, VelocityLimit,
};

/// Quaternions whose norm is further than this from 1 are rejected rather than normalised.
const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// A pose on the wire.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseJson {
    pub position: [f64; 3],
    /// `[x, y, z, w]`.
    #[serde(default = "identity_quaternion")]
    pub orientation: [f64; 4],
}

fn identity_quaternion() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl PoseJson {
    pub fn from_isometry(pose: &Isometry3<f64>) -> Self {
        let q = pose.rotation.quaternion();
        PoseJson {
            position: pose.translation.vector.into(),
            orientation: [q.i, q.j, q.k, q.w],
        }
    }

    pub fn to_isometry(&self) -> anyhow::Result<Isometry3<f64>> {
        Ok(Isometry3::from_parts(
            Translation3::from(vector3(self.position, "position")?),
            unit_quaternion(self.orientation)?,
        ))
    }
}

fn vector3(v: [f64; 3], what: &str) -> anyhow::Result<Vector3<f64>> {
    anyhow::ensure!(
        v.iter().all(|x| x.is_finite()),
        "{what} has a non-finite value"
    );
    Ok(Vector3::from(v))
}

fn unit_quaternion(xyzw: [f64; 4]) -> anyhow::Result<UnitQuaternion<f64>> {
    anyhow::ensure!(
        xyzw.iter().all(|x| x.is_finite()),
        "orientation has a non-finite value"
    );
    let q = Quaternion::new(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
    anyhow::ensure!(
        (q.norm() - 1.0).abs() <= UNIT_QUATERNION_TOLERANCE,
        "orientation [x, y, z, w] = {xyzw:?} is not a unit quaternion (norm {})",
        q.norm()
    );
    Ok(UnitQuaternion::from_quaternion(q))
}

/// A robot state: root pose and joints, by name or as a vector in the model's order.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StateJson {
    /// Root link pose in the world; identity when absent.
    pub base: Option<PoseJson>,
    /// Joint positions by name; joints not named are 0.
    pub joints: Option<BTreeMap<String, f64>>,
    /// Joint positions in the model's configuration order (the URDF joint order).
    pub q: Option<Vec<f64>>,
}

impl StateJson {
    fn resolve(&self, model: &Model) -> anyhow::Result<(Isometry3<f64>, DVector<f64>)> {
        let base = match &self.base {
            Some(pose) => pose.to_isometry().context("base")?,
            None => Isometry3::identity(),
        };
        let mut q = DVector::zeros(model.dof_count());
        match (&self.joints, &self.q) {
            (Some(_), Some(_)) => anyhow::bail!("give either \"joints\" or \"q\", not both"),
            (Some(joints), None) => {
                for (name, value) in joints {
                    let dof = model
                        .dof_index(name)
                        .with_context(|| format!("no moving joint named '{name}'"))?;
                    anyhow::ensure!(value.is_finite(), "joint '{name}' is not finite");
                    q[dof] = *value;
                }
            }
            (None, Some(values)) => {
                anyhow::ensure!(
                    values.len() == model.dof_count(),
                    "\"q\" has {} values, the model has {} moving joints",
                    values.len(),
                    model.dof_count()
                );
                anyhow::ensure!(
                    values.iter().all(|v| v.is_finite()),
                    "\"q\" has a non-finite value"
                );
                q.copy_from_slice(values);
            }
            (None, None) => {}
        }
        Ok((base, q))
    }

    fn from_configuration(configuration: &Configuration) -> Self {
        let model = configuration.model();
        let joints = model
            .dof_names()
            .zip(configuration.q().iter())
            .map(|(n, v)| (n.to_string(), *v))
            .collect();
        StateJson {
            base: Some(PoseJson::from_isometry(configuration.base())),
            joints: Some(joints),
            q: None,
        }
    }
}

/// Loads a URDF with the G1 motor order when the model is a G1, else the URDF joint order.
pub fn load_model(urdf: &Path) -> anyhow::Result<Model> {
    let model =
        Model::from_urdf_file(urdf).with_context(|| format!("loading {}", urdf.display()))?;
    if G1_MOTOR_JOINT_NAMES
        .iter()
        .all(|n| model.dof_index(n).is_some())
        && model.dof_count() == G1_MOTOR_JOINT_NAMES.len()
    {
        return Ok(model.with_joint_order(&G1_MOTOR_JOINT_NAMES)?);
    }
    Ok(model)
}

#[derive(Serialize)]
struct FkOutput<'a> {
    frames: BTreeMap<&'a str, PoseJson>,
    com: [f64; 3],
}

#[derive(Serialize)]
struct LineError {
    line: usize,
    error: String,
}

/// Counts of a CLI run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunSummary {
    pub lines: usize,
    pub errors: usize,
}

fn for_each_line(
    reader: impl BufRead,
    mut writer: impl Write,
    mut handle: impl FnMut(&str) -> anyhow::Result<String>,
) -> anyhow::Result<RunSummary> {
    let mut summary = RunSummary::default();
    for (index, line) in reader.lines().enumerate() {
        let line = line.context("reading stdin")?;
        if line.trim().is_empty() {
            continue;
        }
        summary.lines += 1;
        let out = match handle(&line) {
            Ok(out) => out,
            Err(e) => {
                summary.errors += 1;
                serde_json::to_string(&LineError {
                    line: index + 1,
                    error: format!("{e:#}"),
                })?
            }
        };
        writeln!(writer, "{out}").context("writing stdout")?;
    }
    writer.flush().context("writing stdout")?;
    Ok(summary)
}

/// `fk`: one state per line → every frame's world pose and the centre of mass.
pub fn run_fk(urdf: &Path, reader: impl BufRead, writer: impl Write) -> anyhow::Result<RunSummary> {
    let model = load_model(urdf)?;
    let mut data = Data::new(&model);
    for_each_line(reader, writer, |line| {
        let state: StateJson = serde_json::from_str(line).context("parsing the state")?;
        let (base, q) = state.resolve(&model)?;
        data.forward(&model, &base, q.as_slice())?;
        let frames = model
            .links()
            .iter()
            .enumerate()
            .map(|(i, link)| {
                (
                    link.name.as_str(),
                    PoseJson::from_isometry(data.link_pose(i)),
                )
            })
            .collect();
        Ok(serde_json::to_string(&FkOutput {
            frames,
            com: data.com().into(),
        })?)
    })
}

/// A frame target of an IK problem.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetJson {
    pub frame: String,
    pub position: [f64; 3],
    /// `[x, y, z, w]`; with no orientation the orientation cost is 0.
    pub orientation: Option<[f64; 4]>,
    #[serde(default = "one")]
    pub position_cost: f64,
    #[serde(default = "one")]
    pub orientation_cost: f64,
}

/// A frame kept at its start pose.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldJson {
    pub frame: String,
    #[serde(default = "one")]
    pub position_cost: f64,
    #[serde(default = "one")]
    pub orientation_cost: f64,
}

fn one() -> f64 {
    1.0
}

fn default_true() -> bool {
    true
}

/// One IK problem.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemJson {
    /// Free-form label echoed in the answer.
    #[serde(default)]
    pub id: Option<serde_json::Value>,
    #[serde(default)]
    pub start: StateJson,
    /// Floating base (6-DoF free flyer) or fixed root.
    #[serde(default = "default_true")]
    pub floating_base: bool,
    pub targets: Vec<TargetJson>,
    #[serde(default)]
    pub hold: Vec<HoldJson>,
    /// Posture task towards the start joints (0 = off).
    #[serde(default)]
    pub posture_cost: f64,
    /// Centre of mass kept at its start position (0 = off).
    #[serde(default)]
    pub com_cost: f64,
    #[serde(default)]
    pub damping_cost: f64,
    #[serde(default)]
    pub lm_damping: f64,
    /// Add the URDF joint velocity limits (scaled by dt_s).
    #[serde(default)]
    pub velocity_limit: bool,
    /// Add the G1 hand ↔ thigh collision avoidance of the deployment.
    #[serde(default)]
    pub g1_collision_avoidance: bool,
    #[serde(default)]
    pub options: OptionsJson,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptionsJson {
    pub dt_s: f64,
    pub damping: f64,
    pub max_iterations: usize,
    pub position_tolerance_m: f64,
    pub orientation_tolerance_rad: f64,
    pub stall_iterations: usize,
    pub stall_improvement: f64,
    pub goal_priority_within_tolerances: f64,
    pub secondary_weight_near_goal: f64,
    pub line_search_halvings: usize,
    pub restarts: usize,
    pub restart_seed: u64,
}

impl Default for OptionsJson {
    fn default() -> Self {
        let d = SolveOptions::default();
        OptionsJson {
            dt_s: d.dt_s,
            damping: d.damping,
            max_iterations: d.max_iterations,
            position_tolerance_m: d.position_tolerance_m,
            orientation_tolerance_rad: d.orientation_tolerance_rad,
            stall_iterations: d.stall_iterations,
            stall_improvement: d.stall_improvement,
            goal_priority_within_tolerances: d.goal_priority_within_tolerances,
            secondary_weight_near_goal: d.secondary_weight_near_goal,
            line_search_halvings: d.line_search_halvings,
            restarts: d.restarts,
            restart_seed: d.restart_seed,
        }
    }
}

#[derive(Serialize)]
pub struct IkOutput {
    pub id: Option<serde_json::Value>,
    pub status: &'static str,
    pub position_residual_m: f64,
    pub orientation_residual_rad: f64,
    /// Per target: position error (m) and orientation error (rad).
    pub target_residuals: Vec<[f64; 2]>,
    pub iterations: usize,
    /// Starts tried after the first (see `SolveOptions::restarts`).
    pub restarts: usize,
    pub solve_time_s: f64,
    pub within_limits: bool,
    pub solution: StateJson,
}

/// Solves one problem (the library form of one `ik` line).
pub fn solve_problem(model: &Arc<Model>, problem: &ProblemJson) -> anyhow::Result<IkOutput> {
    let (base, q) = problem.start.resolve(model).context("start")?;
    let base_kind = if problem.floating_base {
        Base::Floating
    } else {
        Base::Fixed
    };
    let start = Configuration::new(model.clone(), base_kind, base, q.clone()).context("start")?;
    anyhow::ensure!(
        start.within_limits(),
        "the start configuration is outside the joint limits"
    );
    anyhow::ensure!(!problem.targets.is_empty(), "no target");
    let mut goals = Vec::new();
    for target in &problem.targets {
        let frame = model.link(&target.frame)?;
        let (orientation, orientation_cost) = match target.orientation {
            Some(o) => (
                unit_quaternion(o).with_context(|| format!("target '{}'", target.frame))?,
                target.orientation_cost,
            ),
            None => (UnitQuaternion::identity(), 0.0),
        };
        anyhow::ensure!(
            target.position_cost >= 0.0 && orientation_cost >= 0.0,
            "target '{}': costs must be non-negative",
            target.frame
        );
        let pose = Isometry3::from_parts(
            Translation3::from(vector3(target.position, "target position")?),
            orientation,
        );
        goals.push(
            FrameTask::new(frame, pose, target.position_cost, orientation_cost)
                .with_lm_damping(problem.lm_damping),
        );
    }
    let mut holds = Vec::new();
    for hold in &problem.hold {
        let frame = model.link(&hold.frame)?;
        holds.push(
            FrameTask::new(
                frame,
                *start.frame_pose(frame),
                hold.position_cost,
                hold.orientation_cost,
            )
            .with_lm_damping(problem.lm_damping),
        );
    }
    let posture = PostureTask::new(q, problem.posture_cost);
    let com = ComTask::new(start.com(), problem.com_cost);
    let damping = DampingTask {
        cost: problem.damping_cost,
    };
    // Held frames are primary (they keep their weight next to the goals), the rest secondary.
    let primary: Vec<&dyn Task> = holds.iter().map(|h| h as &dyn Task).collect();
    let mut tasks: Vec<&dyn Task> = Vec::new();
    if problem.posture_cost > 0.0 {
        tasks.push(&posture);
    }
    if problem.com_cost > 0.0 {
        tasks.push(&com);
    }
    if problem.damping_cost > 0.0 {
        tasks.push(&damping);
    }
    let configuration_limit = ConfigurationLimit::default();
    let velocity_limit = VelocityLimit::from_model(model);
    let collision_limit = if problem.g1_collision_avoidance {
        Some(g1::hand_thigh_collision_limit(model)?)
    } else {
        None
    };
    let mut limits: Vec<&dyn Limit> = vec![&configuration_limit];
    if problem.velocity_limit {
        limits.push(&velocity_limit);
    }
    if let Some(c) = &collision_limit {
        limits.push(c);
    }
    let o = &problem.options;
    let options = SolveOptions {
        dt_s: o.dt_s,
        damping: o.damping,
        max_iterations: o.max_iterations,
        position_tolerance_m: o.position_tolerance_m,
        orientation_tolerance_rad: o.orientation_tolerance_rad,
        stall_iterations: o.stall_iterations,
        stall_improvement: o.stall_improvement,
        goal_priority_within_tolerances: o.goal_priority_within_tolerances,
        secondary_weight_near_goal: o.secondary_weight_near_goal,
        line_search_halvings: o.line_search_halvings,
        restarts: o.restarts,
        restart_seed: o.restart_seed,
    };
    let solution =
        solve_to_tolerance_with_primary(&start, &goals, &primary, &tasks, &limits, &options)?;
    let status = match solution.status {
        IkStatus::Converged => "converged",
        IkStatus::Unreachable { .. } => "unreachable",
        IkStatus::MaxIterations => "max_iterations",
    };
    Ok(IkOutput {
        id: problem.id.clone(),
        status,
        position_residual_m: solution.position_residual_m,
        orientation_residual_rad: solution.orientation_residual_rad,
        target_residuals: goals
            .iter()
            .map(|g| {
                let (p, o) = g.residuals(&solution.configuration);
                [p, o]
            })
            .collect(),
        iterations: solution.iterations,
        restarts: solution.restarts,
        solve_time_s: solution.solve_time_s,
        within_limits: solution.configuration.within_limits(),
        solution: StateJson::from_configuration(&solution.configuration),
    })
}

/// `ik`: one problem per line → solution, status, residuals, iterations and solve time.
pub fn run_ik(urdf: &Path, reader: impl BufRead, writer: impl Write) -> anyhow::Result<RunSummary> {
    let model = Arc::new(load_model(urdf)?);
    for_each_line(reader, writer, |line| {
        let problem: ProblemJson = serde_json::from_str(line).context("parsing the problem")?;
        Ok(serde_json::to_string(&solve_problem(&model, &problem)?)?)
    })
}

/// Entry point shared by `headctl kinematics` and `head-kinematics`: `fk|ik --urdf FILE`.
/// Returns the process exit code (2 for bad arguments).
pub fn main_with_args(args: &[String]) -> i32 {
    const USAGE: &str =
        "usage: kinematics (fk|ik) --urdf FILE   (JSON lines on stdin, JSON lines on stdout)";
    let (mut verb, mut urdf) = (None, None);
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--urdf" => urdf = it.next().cloned(),
            "-h" | "--help" => {
                println!("{USAGE}");
                return 0;
            }
            "fk" | "ik" if verb.is_none() => verb = Some(arg.clone()),
            other => {
                eprintln!("unexpected argument '{other}'\n{USAGE}");
                return 2;
            }
        }
    }
    let (Some(verb), Some(urdf)) = (verb, urdf) else {
        eprintln!("{USAGE}");
        return 2;
    };
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    let result = if verb == "fk" {
        run_fk(Path::new(&urdf), stdin, stdout)
    } else {
        run_ik(Path::new(&urdf), stdin, stdout)
    };
    match result {
        Ok(summary) => {
            if summary.errors > 0 {
                eprintln!(
                    "{} of {} lines could not be used (see their \"error\")",
                    summary.errors, summary.lines
                );
                1
            } else {
                0
            }
        }
        Err(e) => {
            eprintln!("kinematics {verb}: {e:#}");
            2
        }
    }
}
