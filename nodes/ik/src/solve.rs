//! The QP step and the iterate-to-tolerance loop.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::box_qp::{solve_box_qp, BoxQpError, BoxQpWorkspace};
use crate::{Configuration, FrameTask, IkError, Limit, Task};

static QP_STEPS: AtomicU64 = AtomicU64::new(0);
static CLARABEL_SOLVES: AtomicU64 = AtomicU64::new(0);
static CLARABEL_ROWS: AtomicU64 = AtomicU64::new(0);
static ACTIVE_SET_SOLVES: AtomicU64 = AtomicU64::new(0);
static BOX_QP_SOLVES: AtomicU64 = AtomicU64::new(0);

/// Process-wide counts of how IK steps were solved, for benchmarks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SolverStatistics {
    /// Calls of [`solve_ik`].
    pub steps: u64,
    /// Steps whose limits were all bounds, solved by the box active-set solver.
    pub box_qp_steps: u64,
    /// Steps with general rows certified by the active-set KKT check.
    pub certified_active_set_steps: u64,
    /// QPs given to clarabel (one step may give several in constraint generation).
    pub clarabel_solves: u64,
    pub clarabel_rows: u64,
}

pub fn solver_statistics() -> SolverStatistics {
    SolverStatistics {
        steps: QP_STEPS.load(Ordering::Relaxed),
        box_qp_steps: BOX_QP_SOLVES.load(Ordering::Relaxed),
        certified_active_set_steps: ACTIVE_SET_SOLVES.load(Ordering::Relaxed),
        clarabel_solves: CLARABEL_SOLVES.load(Ordering::Relaxed),
        clarabel_rows: CLARABEL_ROWS.load(Ordering::Relaxed),
    }
}

/// Feasibility slack when checking the unconstrained optimum against the limits (m or rad).
const FEASIBILITY_SLACK: f64 = 1e-12;

/// One IK step: stacks every task into ½ΔqᵀHΔq + cᵀΔq (plus `damping`·‖Δq‖²/2) and every limit
/// into GΔq ≤ h, solves the QP and returns the velocity Δq/dt (nv entries).
///
/// How the QP is solved: when the unconstrained minimiser satisfies every limit it is the optimum
/// (the problem is convex). Otherwise an active-set guess is tried and kept only if it passes the
/// KKT optimality check; failing that, clarabel solves the QP (by constraint generation: only the
/// violated rows first, adding rows until the solution satisfies all of them, which makes it the
/// optimum of the full QP). [`solver_statistics`] counts which path each step took.
pub fn solve_ik(
    configuration: &Configuration,
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    dt_s: f64,
    damping: f64,
) -> Result<DVector<f64>, IkError> {
    solve_ik_impl(configuration, tasks, limits, dt_s, damping, false)
}

/// [`solve_ik`] with every limit row handed to clarabel at once (no shortcut): the reference the
/// fast paths are tested against.
pub fn solve_ik_with_clarabel(
    configuration: &Configuration,
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    dt_s: f64,
    damping: f64,
) -> Result<DVector<f64>, IkError> {
    solve_ik_impl(configuration, tasks, limits, dt_s, damping, true)
}

fn solve_ik_impl(
    configuration: &Configuration,
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    dt_s: f64,
    damping: f64,
    clarabel_only: bool,
) -> Result<DVector<f64>, IkError> {
    let mut workspace = StepWorkspace::default();
    let objective = Objective::build(configuration, &[(tasks, 1.0)], damping)?;
    let path = if clarabel_only {
        QpPath::ClarabelOnly
    } else {
        QpPath::Fastest
    };
    solve_step(
        configuration,
        &objective,
        limits,
        dt_s,
        path,
        &mut workspace,
    )
}

/// ½ΔqᵀHΔq + cᵀΔq of one step.
struct Objective {
    hessian: DMatrix<f64>,
    linear: DVector<f64>,
}

impl Objective {
    /// Σ weight · (each task's terms) + damping·‖Δq‖²/2, over groups of tasks sharing a weight.
    fn build(
        configuration: &Configuration,
        groups: &[(&[&dyn Task], f64)],
        damping: f64,
    ) -> Result<Self, IkError> {
        check_damping(damping)?;
        let nv = configuration.nv();
        let mut hessian = DMatrix::<f64>::zeros(nv, nv);
        let mut linear = DVector::<f64>::zeros(nv);
        // Groups in order of decreasing weight: the sum so far is scaled by each weight ratio, so one
        // matrix holds them all.
        let mut ordered: Vec<&(&[&dyn Task], f64)> = groups.iter().filter(|g| g.1 > 0.0).collect();
        ordered.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut scale = 1.0;
        for (index, &&(tasks, weight)) in ordered.iter().enumerate() {
            if index > 0 {
                let ratio = ordered[index - 1].1 / weight;
                hessian *= ratio;
                linear *= ratio;
            }
            for task in tasks {
                task.add_to_objective(configuration, &mut hessian, &mut linear)?;
            }
            scale = weight;
        }
        if scale != 1.0 {
            hessian *= scale;
            linear *= scale;
        }
        for i in 0..nv {
            hessian[(i, i)] += damping;
        }
        Ok(Objective { hessian, linear })
    }
}

fn check_damping(damping: f64) -> Result<(), IkError> {
    if !(damping > 0.0 && damping.is_finite()) {
        return Err(IkError::Input(format!(
            "damping must be positive (it keeps the QP strictly convex), got {damping}"
        )));
    }
    Ok(())
}

/// Which QP path a step may take.
#[derive(Clone, Copy, PartialEq, Eq)]
enum QpPath {
    /// Box limits by the active-set box solver, general rows by the certified active set, else clarabel.
    Fastest,
    /// Every row to clarabel at once (the reference).
    ClarabelOnly,
}

/// Buffers kept across the steps of one solve (the box solver's working set warm-starts the next step).
#[derive(Default)]
struct StepWorkspace {
    box_qp: BoxQpWorkspace,
}

/// Solves one step's QP under `limits` and returns the velocity Δq/dt.
fn solve_step(
    configuration: &Configuration,
    objective: &Objective,
    limits: &[&dyn Limit],
    dt_s: f64,
    path: QpPath,
    workspace: &mut StepWorkspace,
) -> Result<DVector<f64>, IkError> {
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(IkError::Input(format!("dt_s must be positive, got {dt_s}")));
    }
    QP_STEPS.fetch_add(1, Ordering::Relaxed);
    let nv = configuration.nv();
    let Objective { hessian, linear } = objective;

    if path == QpPath::Fastest {
        // Limits that are bounds on single entries become a box; any other limit gives rows.
        let mut lower = DVector::from_element(nv, f64::NEG_INFINITY);
        let mut upper = DVector::from_element(nv, f64::INFINITY);
        let mut all_box = true;
        for limit in limits {
            if !limit.tighten_bounds(configuration, dt_s, &mut lower, &mut upper)?
                && limit.inequalities(configuration, dt_s)?.is_some()
            {
                all_box = false;
                break;
            }
        }
        if all_box {
            match solve_box_qp(hessian, linear, &lower, &upper, &mut workspace.box_qp) {
                Ok(x) => {
                    BOX_QP_SOLVES.fetch_add(1, Ordering::Relaxed);
                    return Ok(x / dt_s);
                }
                Err(BoxQpError::Infeasible {
                    index,
                    lower,
                    upper,
                }) => {
                    return Err(IkError::Solver(format!(
                        "the limits leave no step for velocity entry {index}: [{lower}, {upper}]"
                    )))
                }
                Err(BoxQpError::NotPositiveDefinite) => {
                    return Err(IkError::Solver(
                        "the QP Hessian is not positive definite".into(),
                    ))
                }
                // Cycling on a degenerate problem: the general path below decides.
                Err(BoxQpError::RoundLimit) => {}
            }
        }
    }

    let mut g_blocks = Vec::new();
    let mut h_blocks = Vec::new();
    for limit in limits {
        if let Some((g, h)) = limit.inequalities(configuration, dt_s)? {
            g_blocks.push(g);
            h_blocks.push(h);
        }
    }
    let rows: usize = g_blocks.iter().map(|g| g.nrows()).sum();

    let cholesky = hessian
        .clone()
        .cholesky()
        .ok_or_else(|| IkError::Solver("the QP Hessian is not positive definite".into()))?;
    let unconstrained = -cholesky.solve(linear);
    let feasible = g_blocks.iter().zip(&h_blocks).all(|(g, h)| {
        (g * &unconstrained - h)
            .iter()
            .all(|&v| v <= FEASIBILITY_SLACK)
    });
    let clarabel_only = path == QpPath::ClarabelOnly;
    if rows == 0 || (feasible && !clarabel_only) {
        return Ok(unconstrained / dt_s);
    }

    // Stack every limit row once.
    let mut g = DMatrix::zeros(rows, nv);
    let mut h = DVector::zeros(rows);
    let mut row = 0;
    for (gb, hb) in g_blocks.iter().zip(&h_blocks) {
        g.rows_mut(row, gb.nrows()).copy_from(gb);
        h.rows_mut(row, hb.nrows()).copy_from(hb);
        row += gb.nrows();
    }
    if clarabel_only {
        let all: Vec<f64> = h.iter().copied().collect();
        return Ok(solve_qp_clarabel(&upper_triangle_csc(hessian), linear, &g, &all)? / dt_s);
    }
    if let Some(x) = certified_active_set(&cholesky, &g, &h, &unconstrained) {
        return Ok(x / dt_s);
    }
    let p = upper_triangle_csc(hessian);
    let mut working: Vec<bool> = vec![false; rows];
    let mut candidate = unconstrained;
    for _ in 0..MAX_CONSTRAINT_ROUNDS {
        let residual = &g * &candidate - &h;
        let mut added = false;
        for (i, &r) in residual.iter().enumerate() {
            if r > FEASIBILITY_SLACK && !working[i] {
                working[i] = true;
                added = true;
            }
        }
        if !added {
            if residual.iter().all(|&r| r <= CLARABEL_FEASIBILITY_SLACK) {
                return Ok(candidate / dt_s);
            }
            // Violations only within rows already in the working set: solver tolerance; take all rows.
            working.iter_mut().for_each(|w| *w = true);
        }
        let selected: Vec<usize> = (0..rows).filter(|&i| working[i]).collect();
        let g_working = g.select_rows(selected.iter());
        let h_working: Vec<f64> = selected.iter().map(|&i| h[i]).collect();
        candidate = solve_qp_clarabel(&p, linear, &g_working, &h_working)?;
        if selected.len() == rows {
            return Ok(candidate / dt_s);
        }
    }
    let all: Vec<f64> = h.iter().copied().collect();
    Ok(solve_qp_clarabel(&p, linear, &g, &all)? / dt_s)
}

/// Gap and feasibility tolerance of clarabel.
const CLARABEL_TOLERANCE: f64 = 1e-7;
/// Rounds of the active-set guess before handing the QP to clarabel.
const MAX_ACTIVE_SET_ROUNDS: usize = 12;
/// Multipliers this far below zero still count as non-negative (round-off).
const MULTIPLIER_SLACK: f64 = 1e-10;

/// Guesses the active rows (starting from those the unconstrained optimum violates), solves the
/// equality-constrained QP on them from its KKT system, and returns the solution only when it is
/// certified optimal for the whole QP: every row satisfied and every multiplier non-negative
/// (stationarity holds by construction, complementarity because inactive rows get zero
/// multipliers). `None` when no certified guess is found within a few rounds; clarabel then solves.
fn certified_active_set(
    cholesky: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    g: &DMatrix<f64>,
    h: &DVector<f64>,
    unconstrained: &DVector<f64>,
) -> Option<DVector<f64>> {
    let mut working: Vec<usize> = Vec::new();
    let mut candidate = unconstrained.clone();
    for _ in 0..MAX_ACTIVE_SET_ROUNDS {
        let residual = g * &candidate - h;
        let violated: Vec<usize> = (0..h.len())
            .filter(|&i| residual[i] > FEASIBILITY_SLACK && !working.contains(&i))
            .collect();
        if violated.is_empty() && !working.is_empty() {
            ACTIVE_SET_SOLVES.fetch_add(1, Ordering::Relaxed);
            return Some(candidate);
        }
        working.extend(violated);
        loop {
            // KKT on the working rows W: Hx + c + G_Wᵀλ = 0, G_W x = h_W. With x0 = −H⁻¹c and
            // Y = H⁻¹G_Wᵀ: (G_W Y)λ = G_W x0 − h_W, x = x0 − Yλ (Schur complement on H's factor).
            let g_working = g.select_rows(working.iter());
            let y = cholesky.solve(&g_working.transpose());
            let h_working = DVector::from_iterator(working.len(), working.iter().map(|&i| h[i]));
            let rhs = &g_working * unconstrained - h_working;
            let multipliers = (&g_working * &y).cholesky()?.solve(&rhs);
            if multipliers.iter().any(|v| !v.is_finite()) {
                return None;
            }
            candidate = unconstrained - &y * &multipliers;
            // A negative multiplier: that row pulls instead of pushing; drop the worst and re-solve.
            let (worst, worst_value) =
                multipliers
                    .iter()
                    .enumerate()
                    .fold(
                        (0, 0.0),
                        |(wi, wv), (j, &v)| if v < wv { (j, v) } else { (wi, wv) },
                    );
            if worst_value >= -MULTIPLIER_SLACK {
                break;
            }
            working.remove(worst);
            if working.is_empty() {
                candidate = unconstrained.clone();
                break;
            }
        }
    }
    None
}

/// Rounds of constraint generation before solving with every row at once.
const MAX_CONSTRAINT_ROUNDS: usize = 8;
/// Violation accepted from clarabel's own tolerance when checking a solution against every row.
const CLARABEL_FEASIBILITY_SLACK: f64 = 1e-6;

fn solve_qp_clarabel(
    p: &CscMatrix<f64>,
    linear: &DVector<f64>,
    g: &DMatrix<f64>,
    h: &[f64],
) -> Result<DVector<f64>, IkError> {
    CLARABEL_SOLVES.fetch_add(1, Ordering::Relaxed);
    CLARABEL_ROWS.fetch_add(h.len() as u64, Ordering::Relaxed);
    let a = dense_csc(g);
    let cones = [SupportedConeT::NonnegativeConeT(h.len())];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        // The step only needs ~1e-9 accuracy (it is re-solved every iteration); the defaults aim at 1e-8 gaps.
        .tol_gap_abs(CLARABEL_TOLERANCE)
        .tol_gap_rel(CLARABEL_TOLERANCE)
        .tol_feas(CLARABEL_TOLERANCE)
        .equilibrate_enable(false)
        .build()
        .map_err(|e| IkError::Solver(format!("clarabel settings: {e}")))?;
    let mut solver = DefaultSolver::new(p, linear.as_slice(), &a, h, &cones, settings);
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(DVector::from_vec(solver.solution.x.clone()))
        }
        status => Err(IkError::Solver(format!("clarabel: {status:?}"))),
    }
}

fn upper_triangle_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let n = m.ncols();
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..n {
        for i in 0..=j {
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), n, colptr, rowval, nzval)
}

fn dense_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(m.ncols() + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

/// Options of [`solve_to_tolerance`].
#[derive(Debug, Clone)]
pub struct SolveOptions {
    /// Step duration given to the limits (velocity limits scale with it).
    pub dt_s: f64,
    /// Tikhonov damping of the QP (keeps it strictly convex).
    pub damping: f64,
    /// Iterations (QP steps) in all, over every restart.
    pub max_iterations: usize,
    /// Converged when every goal's position error is at most this ...
    pub position_tolerance_m: f64,
    /// ... and every goal with an orientation cost has an orientation error at most this.
    pub orientation_tolerance_rad: f64,
    /// Stalled when the merit (the weighted task error being minimised) improved by less than
    /// `stall_improvement` (relative) over this many iterations.
    pub stall_iterations: usize,
    /// Relative improvement below which the solve counts as stalled.
    pub stall_improvement: f64,
    /// Goals first near the goal: once every goal is within this many times its tolerances, the
    /// other tasks' weight drops to `secondary_weight_near_goal`, so that a posture or other
    /// secondary task cannot hold the goal a few millimetres off its target (the weighted optimum
    /// of goal + posture is not on the target). 0 keeps one weighting throughout.
    pub goal_priority_within_tolerances: f64,
    /// Weight of the non-goal tasks in the near-goal phase (relative to the goals).
    pub secondary_weight_near_goal: f64,
    /// A step that does not lower the merit is halved up to this many times; when none of them
    /// does, the pose is a local minimum of the merit (stalled). 0 takes every full step.
    pub line_search_halvings: usize,
    /// Further starts tried when a solve ends short of the goals (local minimum, joint limits)
    /// and the chain's reach bound does not prove them out of reach: the joints of the goals'
    /// chains at the middle of their ranges, then seeded draws in the middle half of the ranges.
    pub restarts: usize,
    /// Seed of the restarts' draws (the answer is a deterministic function of the input).
    pub restart_seed: u64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            dt_s: 1.0,
            damping: 1e-3,
            max_iterations: 200,
            position_tolerance_m: 1e-3,
            orientation_tolerance_rad: 1e-2,
            stall_iterations: 10,
            stall_improvement: 1e-3,
            goal_priority_within_tolerances: 20.0,
            secondary_weight_near_goal: 1e-3,
            line_search_halvings: 5,
            restarts: 20,
            restart_seed: 0,
        }
    }
}

impl SolveOptions {
    fn validate(&self) -> Result<(), IkError> {
        let checks = [
            ("dt_s", self.dt_s > 0.0 && self.dt_s.is_finite()),
            ("damping", self.damping > 0.0 && self.damping.is_finite()),
            (
                "position_tolerance_m",
                self.position_tolerance_m >= 0.0 && self.position_tolerance_m.is_finite(),
            ),
            (
                "orientation_tolerance_rad",
                self.orientation_tolerance_rad >= 0.0 && self.orientation_tolerance_rad.is_finite(),
            ),
            (
                "stall_improvement",
                self.stall_improvement >= 0.0 && self.stall_improvement.is_finite(),
            ),
            (
                "goal_priority_within_tolerances",
                self.goal_priority_within_tolerances >= 0.0
                    && self.goal_priority_within_tolerances.is_finite(),
            ),
            (
                "secondary_weight_near_goal",
                self.secondary_weight_near_goal >= 0.0 && self.secondary_weight_near_goal <= 1.0,
            ),
        ];
        for (name, ok) in checks {
            if !ok {
                return Err(IkError::Input(format!(
                    "solve option {name} is out of range"
                )));
            }
        }
        Ok(())
    }
}

/// How [`solve_to_tolerance`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IkStatus {
    Converged,
    /// The goals cannot be met within the limits from any start tried (or the chain cannot reach
    /// that far at all); the best pose misses by these residuals.
    Unreachable {
        residual_m: f64,
        residual_rad: f64,
    },
    MaxIterations,
}

/// The best pose found and how it was found.
#[derive(Debug, Clone)]
pub struct IkSolution {
    /// The converged configuration, else the one with the lowest total weighted task error seen;
    /// always within joint limits.
    pub configuration: Configuration,
    pub status: IkStatus,
    /// QP steps in all (every restart included).
    pub iterations: usize,
    /// Starts tried after the first.
    pub restarts: usize,
    /// Largest goal position error at `configuration` (m).
    pub position_residual_m: f64,
    /// Largest goal orientation error at `configuration` among goals with an orientation cost (rad).
    pub orientation_residual_rad: f64,
    pub solve_time_s: f64,
}

fn goal_residuals(configuration: &Configuration, goals: &[FrameTask]) -> (f64, f64) {
    goals.iter().fold((0.0_f64, 0.0_f64), |(p, o), goal| {
        let (gp, go) = goal.residuals(configuration);
        let go = if goal.orientation_cost > 0.0 { go } else { 0.0 };
        (p.max(gp), o.max(go))
    })
}

fn weighted_error(configuration: &Configuration, tasks: &[&dyn Task]) -> Result<f64, IkError> {
    tasks.iter().try_fold(0.0, |sum, task| {
        Ok(sum + task.weighted_error_squared(configuration)?)
    })
}

/// True when some goal lies beyond what its kinematic chain can reach from where the chain's first
/// moving joint is in `configuration`: the distance from that joint's axis point to the goal frame
/// is at most the sum of the distances between successive moving joints' axis points (invariant
/// under each revolute joint's own rotation; a prismatic joint adds its travel). With a fixed base
/// the first joint never moves, so this proves the goals unreachable; with a floating base it says
/// that no change of the chain's joints alone can reach them.
pub fn goals_out_of_reach(
    configuration: &Configuration,
    goals: &[FrameTask],
    tolerance_m: f64,
) -> bool {
    let model = configuration.model();
    let data = configuration.data();
    goals.iter().any(|goal| {
        let mut reach_m = 0.0;
        let mut point = configuration.frame_pose(goal.frame).translation.vector;
        let mut first_joint_point = None;
        let mut link = goal.frame;
        while let Some(j) = model.links()[link].parent_joint {
            let joint = &model.joints()[j];
            if joint.dof.is_some() {
                let axis_point = (data.link_pose(joint.parent_link) * joint.origin)
                    .translation
                    .vector;
                reach_m += (point - axis_point).norm();
                if joint.kind == kinematics::JointKind::Prismatic {
                    reach_m += joint.limits.map_or(f64::INFINITY, |l| l.upper - l.lower);
                }
                point = axis_point;
                first_joint_point = Some(axis_point);
            }
            link = joint.parent_link;
        }
        let anchor = first_joint_point.unwrap_or(point);
        (goal.target.translation.vector - anchor).norm() > reach_m + tolerance_m
    })
}

/// How one start's descent ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AttemptEnd {
    Converged,
    Stalled,
    OutOfIterations,
}

/// Iterates QP steps + integration from `start` until the `goals` (frame tasks, part of the
/// objective) are met within tolerance, stall (unreachable) or the iteration budget runs out.
/// `tasks` are the other objective terms (posture, CoM, feet, ...).
///
/// Each step minimises the merit (Σ goals' weighted error + w·Σ other tasks' weighted error,
/// w = 1, or `secondary_weight_near_goal` once every goal is within
/// `goal_priority_within_tolerances` of its tolerances) by one QP step, halved until the merit
/// falls (a monotone descent that cannot oscillate). A start that stalls short of the goals is
/// followed by up to `restarts` other starts unless [`goals_out_of_reach`] proves the goals out of
/// reach. The answer: the first converged pose, else the pose with the lowest total weighted task
/// error over every start (the compromise the costs ask for).
pub fn solve_to_tolerance(
    start: &Configuration,
    goals: &[FrameTask],
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    options: &SolveOptions,
) -> Result<IkSolution, IkError> {
    solve_to_tolerance_with_primary(start, goals, &[], tasks, limits, options)
}

/// [`solve_to_tolerance`] with `primary` tasks that keep the goals' weight in the near-goal phase
/// (e.g. feet held on the floor: the goal is not reached by sliding them); `secondary` tasks
/// (posture, CoM, damping) give way there.
pub fn solve_to_tolerance_with_primary(
    start: &Configuration,
    goals: &[FrameTask],
    primary: &[&dyn Task],
    secondary: &[&dyn Task],
    limits: &[&dyn Limit],
    options: &SolveOptions,
) -> Result<IkSolution, IkError> {
    let started = Instant::now();
    options.validate()?;
    let tasks = secondary;
    let mut goal_tasks: Vec<&dyn Task> = goals.iter().map(|g| g as &dyn Task).collect();
    goal_tasks.extend_from_slice(primary);
    let mut all_tasks = goal_tasks.clone();
    all_tasks.extend_from_slice(tasks);
    let score = |configuration: &Configuration| weighted_error(configuration, &all_tasks);
    let converged = |(p, o): (f64, f64)| {
        p <= options.position_tolerance_m && o <= options.orientation_tolerance_rad
    };
    let proven_out_of_reach = start.base_kind() == kinematics::Base::Fixed
        && goals_out_of_reach(start, goals, options.position_tolerance_m);

    let mut solver = Descent {
        goals,
        goal_tasks: &goal_tasks,
        tasks,
        limits,
        options,
        workspace: StepWorkspace::default(),
        iterations: 0,
    };
    let mut best: Option<(Configuration, f64)> = None;
    let mut stalled = false;
    let mut restarts = 0;
    let mut seeds = RestartSeeds::new(start, goals, options.restart_seed)?;
    let mut attempt_start = start.clone();
    loop {
        let (pose, end) = solver.descend(attempt_start)?;
        if end == AttemptEnd::Converged {
            best = Some((pose, 0.0));
            break;
        }
        stalled |= end == AttemptEnd::Stalled;
        // Restarts change only the chains' joints: no use once the chains cannot reach from here.
        let hopeless =
            proven_out_of_reach || goals_out_of_reach(&pose, goals, options.position_tolerance_m);
        let s = score(&pose)?;
        if best.as_ref().is_none_or(|(_, bs)| s < *bs) {
            best = Some((pose, s));
        }
        if hopeless || restarts >= options.restarts || solver.iterations >= options.max_iterations {
            break;
        }
        restarts += 1;
        attempt_start = seeds.next(restarts)?;
    }
    let (configuration, _) = best.expect("at least one attempt ran");
    let residuals = goal_residuals(&configuration, goals);
    // Unreachable: some start ended in a local minimum short of the goals (or the chain cannot
    // reach them at all); MaxIterations: every start was still descending when the budget ran out.
    let status = if converged(residuals) {
        IkStatus::Converged
    } else if stalled || proven_out_of_reach {
        IkStatus::Unreachable {
            residual_m: residuals.0,
            residual_rad: residuals.1,
        }
    } else {
        IkStatus::MaxIterations
    };
    debug_assert!(configuration.within_limits());
    Ok(IkSolution {
        configuration,
        status,
        iterations: solver.iterations,
        restarts,
        position_residual_m: residuals.0,
        orientation_residual_rad: residuals.1,
        solve_time_s: started.elapsed().as_secs_f64(),
    })
}

/// The monotone descent of one start, sharing the iteration budget across starts.
struct Descent<'a> {
    goals: &'a [FrameTask],
    /// The goals and the primary tasks (always weight 1).
    goal_tasks: &'a [&'a dyn Task],
    tasks: &'a [&'a dyn Task],
    limits: &'a [&'a dyn Limit],
    options: &'a SolveOptions,
    workspace: StepWorkspace,
    iterations: usize,
}

impl Descent<'_> {
    fn secondary_weight(&self, residuals: (f64, f64)) -> f64 {
        let o = self.options;
        let k = o.goal_priority_within_tolerances;
        if k > 0.0
            && residuals.0 <= k * o.position_tolerance_m
            && residuals.1 <= k * o.orientation_tolerance_rad
        {
            o.secondary_weight_near_goal
        } else {
            1.0
        }
    }

    fn merit(&self, configuration: &Configuration, secondary_weight: f64) -> Result<f64, IkError> {
        let goals = weighted_error(configuration, self.goal_tasks)?;
        if secondary_weight == 0.0 {
            return Ok(goals);
        }
        Ok(goals + secondary_weight * weighted_error(configuration, self.tasks)?)
    }

    fn descend(&mut self, start: Configuration) -> Result<(Configuration, AttemptEnd), IkError> {
        let o = self.options;
        let converged =
            |(p, q): (f64, f64)| p <= o.position_tolerance_m && q <= o.orientation_tolerance_rad;
        let mut current = start;
        let mut residuals = goal_residuals(&current, self.goals);
        if converged(residuals) {
            return Ok((current, AttemptEnd::Converged));
        }
        let mut weight = self.secondary_weight(residuals);
        let mut merit = self.merit(&current, weight)?;
        let mut history = vec![merit];
        let mut trial = current.clone();
        while self.iterations < o.max_iterations {
            let objective = Objective::build(
                &current,
                &[(self.goal_tasks, 1.0), (self.tasks, weight)],
                o.damping,
            )?;
            let velocity = solve_step(
                &current,
                &objective,
                self.limits,
                o.dt_s,
                QpPath::Fastest,
                &mut self.workspace,
            )?;
            self.iterations += 1;
            // Halve until the merit falls.
            let mut fraction = 1.0;
            let mut accepted = None;
            for _ in 0..=o.line_search_halvings {
                trial.set_integrated(&current, &velocity, o.dt_s * fraction)?;
                let trial_merit = self.merit(&trial, weight)?;
                if trial_merit < merit || o.line_search_halvings == 0 {
                    accepted = Some(trial_merit);
                    break;
                }
                fraction *= 0.5;
            }
            let Some(next_merit) = accepted else {
                return Ok((current, AttemptEnd::Stalled));
            };
            std::mem::swap(&mut current, &mut trial);
            merit = next_merit;
            residuals = goal_residuals(&current, self.goals);
            if converged(residuals) {
                return Ok((current, AttemptEnd::Converged));
            }
            let next_weight = self.secondary_weight(residuals);
            if next_weight != weight {
                // Entering (or leaving) the near-goal phase changes the merit: start its history anew.
                weight = next_weight;
                merit = self.merit(&current, weight)?;
                history.clear();
            }
            history.push(merit);
            if history.len() > o.stall_iterations {
                let before = history[history.len() - 1 - o.stall_iterations];
                if before - merit <= o.stall_improvement * before {
                    return Ok((current, AttemptEnd::Stalled));
                }
            }
        }
        Ok((current, AttemptEnd::OutOfIterations))
    }
}

/// The starts tried after the first: the goals' chain joints (those a goal's Jacobian moves) at
/// the middle of their ranges, then uniform in the middle half of their ranges; other joints and
/// the base as in the first start.
struct RestartSeeds {
    start: Configuration,
    chain: Vec<usize>,
    rng: rand::rngs::StdRng,
}

/// Restart draws lie within this fraction of each joint's range around its middle.
const RESTART_RANGE_FRACTION: f64 = 0.5;

impl RestartSeeds {
    fn new(start: &Configuration, goals: &[FrameTask], seed: u64) -> Result<Self, IkError> {
        use rand::SeedableRng;
        let n = start.q().len();
        let offset = start.nv() - n;
        let mut chain = Vec::new();
        for goal in goals {
            let jacobian = goal.jacobian(start)?;
            for dof in 0..n {
                if !chain.contains(&dof) && jacobian.column(offset + dof).iter().any(|v| *v != 0.0)
                {
                    chain.push(dof);
                }
            }
        }
        chain.sort_unstable();
        Ok(RestartSeeds {
            start: start.clone(),
            chain,
            rng: rand::rngs::StdRng::seed_from_u64(seed),
        })
    }

    fn next(&mut self, restart: usize) -> Result<Configuration, IkError> {
        use rand::Rng;
        let (lower, upper) = self.start.joint_limits();
        let mut q = self.start.q().clone();
        for &dof in &self.chain {
            let (lo, hi) = (lower[dof], upper[dof]);
            if !(lo.is_finite() && hi.is_finite()) {
                continue;
            }
            let middle = 0.5 * (lo + hi);
            q[dof] = if restart == 1 {
                middle
            } else {
                let half = 0.5 * RESTART_RANGE_FRACTION * (hi - lo);
                self.rng.gen_range(middle - half..=middle + half)
            };
        }
        let mut next = self.start.clone();
        next.set(*self.start.base(), &q)?;
        Ok(next)
    }
}
