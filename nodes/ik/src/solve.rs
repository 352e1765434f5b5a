//! The QP step and the iterate-to-tolerance loop.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::{Configuration, FrameTask, IkError, Limit, Task};

static QP_STEPS: AtomicU64 = AtomicU64::new(0);
static CLARABEL_SOLVES: AtomicU64 = AtomicU64::new(0);
static CLARABEL_ROWS: AtomicU64 = AtomicU64::new(0);
static ACTIVE_SET_SOLVES: AtomicU64 = AtomicU64::new(0);

/// Process-wide counts of how IK steps were solved, for benchmarks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SolverStatistics {
    /// Calls of [`solve_ik`].
    pub steps: u64,
    /// Steps whose limits were all inactive (unconstrained optimum feasible) or certified by the
    /// active-set KKT check are `steps - clarabel_steps`.
    pub certified_active_set_steps: u64,
    /// QPs given to clarabel (one step may give several in constraint generation).
    pub clarabel_solves: u64,
    pub clarabel_rows: u64,
}

pub fn solver_statistics() -> SolverStatistics {
    SolverStatistics {
        steps: QP_STEPS.load(Ordering::Relaxed),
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
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(IkError::Input(format!("dt_s must be positive, got {dt_s}")));
    }
    if !(damping > 0.0 && damping.is_finite()) {
        return Err(IkError::Input(format!(
            "damping must be positive (it keeps the QP strictly convex), got {damping}"
        )));
    }
    QP_STEPS.fetch_add(1, Ordering::Relaxed);
    let nv = configuration.nv();
    let mut hessian = DMatrix::<f64>::identity(nv, nv) * damping;
    let mut linear = DVector::<f64>::zeros(nv);
    for task in tasks {
        task.add_to_objective(configuration, &mut hessian, &mut linear)?;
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
    let unconstrained = -cholesky.solve(&linear);
    let feasible = g_blocks.iter().zip(&h_blocks).all(|(g, h)| {
        (g * &unconstrained - h)
            .iter()
            .all(|&v| v <= FEASIBILITY_SLACK)
    });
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
        return Ok(solve_qp_clarabel(&upper_triangle_csc(&hessian), &linear, &g, &all)? / dt_s);
    }
    if let Some(x) = certified_active_set(&cholesky, &g, &h, &unconstrained) {
        return Ok(x / dt_s);
    }
    let p = upper_triangle_csc(&hessian);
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
        candidate = solve_qp_clarabel(&p, &linear, &g_working, &h_working)?;
        if selected.len() == rows {
            return Ok(candidate / dt_s);
        }
    }
    let all: Vec<f64> = h.iter().copied().collect();
    Ok(solve_qp_clarabel(&p, &linear, &g, &all)? / dt_s)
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
    pub max_iterations: usize,
    /// Converged when every goal's position error is at most this ...
    pub position_tolerance_m: f64,
    /// ... and every goal with an orientation cost has an orientation error at most this.
    pub orientation_tolerance_rad: f64,
    /// Unreachable when the lowest total weighted task error improved by less than
    /// `stall_improvement` (relative) over this many iterations.
    pub stall_iterations: usize,
    /// Relative improvement below which the solve counts as stalled.
    pub stall_improvement: f64,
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
        }
    }
}

/// How [`solve_to_tolerance`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IkStatus {
    Converged,
    /// The goals cannot be met within the limits; the best pose misses by these residuals.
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
    pub iterations: usize,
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

/// Iterates [`solve_ik`] + integrate from `start` until the `goals` (frame tasks, part of the
/// objective) are met within tolerance, stall (unreachable) or the iteration budget runs out.
/// `tasks` are the other objective terms (posture, CoM, feet, ...).
pub fn solve_to_tolerance(
    start: &Configuration,
    goals: &[FrameTask],
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    options: &SolveOptions,
) -> Result<IkSolution, IkError> {
    let started = Instant::now();
    let mut all_tasks: Vec<&dyn Task> = goals.iter().map(|g| g as &dyn Task).collect();
    all_tasks.extend_from_slice(tasks);
    // The best pose is the one with the lowest total weighted task error (goals and the other
    // tasks together): for an unreachable goal that is the compromise the costs ask for, not a
    // transient that comes closer to the goal by pulling the held frames away.
    let score = |configuration: &Configuration| -> Result<f64, IkError> {
        all_tasks.iter().try_fold(0.0, |sum, task| {
            Ok(sum + task.weighted_error_squared(configuration)?)
        })
    };
    let converged = |(p, o): (f64, f64)| {
        p <= options.position_tolerance_m && o <= options.orientation_tolerance_rad
    };

    let mut current = start.clone();
    let mut best = start.clone();
    let mut best_residuals = goal_residuals(&current, goals);
    let mut best_score = score(&current)?;
    let mut history = vec![best_score];
    let mut status = IkStatus::MaxIterations;
    let mut iterations = 0;
    if converged(best_residuals) {
        status = IkStatus::Converged;
    } else {
        while iterations < options.max_iterations {
            let velocity = solve_ik(&current, &all_tasks, limits, options.dt_s, options.damping)?;
            current.integrate_inplace(&velocity, options.dt_s)?;
            iterations += 1;
            let residuals = goal_residuals(&current, goals);
            if converged(residuals) {
                best = current.clone();
                best_residuals = residuals;
                status = IkStatus::Converged;
                break;
            }
            let s = score(&current)?;
            if s < best_score {
                best_score = s;
                best_residuals = residuals;
                best = current.clone();
            }
            history.push(best_score);
            if history.len() > options.stall_iterations {
                let before = history[history.len() - 1 - options.stall_iterations];
                if before - best_score <= options.stall_improvement * before {
                    status = IkStatus::Unreachable {
                        residual_m: best_residuals.0,
                        residual_rad: best_residuals.1,
                    };
                    break;
                }
            }
        }
    }
    debug_assert!(best.within_limits());
    Ok(IkSolution {
        configuration: best,
        status,
        iterations,
        position_residual_m: best_residuals.0,
        orientation_residual_rad: best_residuals.1,
        solve_time_s: started.elapsed().as_secs_f64(),
    })
}
