//! The QP step and the iterate-to-tolerance loop.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::{Configuration, FrameTask, IkError, Limit, Task};

/// Feasibility slack when checking the unconstrained optimum against the limits (m or rad).
const FEASIBILITY_SLACK: f64 = 1e-12;

/// One IK step: stacks every task into ½ΔqᵀHΔq + cᵀΔq (plus `damping`·‖Δq‖²/2) and every limit
/// into GΔq ≤ h, solves the QP and returns the velocity Δq/dt (nv entries).
///
/// When the unconstrained minimiser already satisfies every limit it is the QP's optimum (the
/// problem is convex) and is returned without calling the solver; otherwise clarabel solves the QP.
pub fn solve_ik(
    configuration: &Configuration,
    tasks: &[&dyn Task],
    limits: &[&dyn Limit],
    dt_s: f64,
    damping: f64,
) -> Result<DVector<f64>, IkError> {
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(IkError::Input(format!("dt_s must be positive, got {dt_s}")));
    }
    if !(damping > 0.0 && damping.is_finite()) {
        return Err(IkError::Input(format!(
            "damping must be positive (it keeps the QP strictly convex), got {damping}"
        )));
    }
    let nv = configuration.nv();
    let mut hessian = DMatrix::<f64>::identity(nv, nv) * damping;
    let mut linear = DVector::<f64>::zeros(nv);
    for task in tasks {
        let (h, c) = task.qp_objective(configuration)?;
        hessian += h;
        linear += c;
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
    if feasible {
        return Ok(unconstrained / dt_s);
    }

    // Clarabel wants the upper triangle of P and A in compressed sparse columns.
    let p = upper_triangle_csc(&hessian);
    let mut g = DMatrix::zeros(rows, nv);
    let mut h = Vec::with_capacity(rows);
    let mut row = 0;
    for (gb, hb) in g_blocks.iter().zip(&h_blocks) {
        g.rows_mut(row, gb.nrows()).copy_from(gb);
        h.extend(hb.iter().copied());
        row += gb.nrows();
    }
    let a = dense_csc(&g);
    let cones = [SupportedConeT::NonnegativeConeT(rows)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .build()
        .map_err(|e| IkError::Solver(format!("clarabel settings: {e}")))?;
    let mut solver = DefaultSolver::new(&p, linear.as_slice(), &a, &h, &cones, settings);
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            Ok(DVector::from_vec(solver.solution.x.clone()) / dt_s)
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
    /// Unreachable when the best residual improved by less than `stall_improvement` over this many iterations.
    pub stall_iterations: usize,
    /// Relative improvement of the residual below which the solve counts as stalled.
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
    /// The configuration with the smallest goal residual seen; always within joint limits.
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
    // Position and orientation residuals on one scale: each relative to its tolerance.
    let score = |(p, o): (f64, f64)| {
        p / options.position_tolerance_m + o / options.orientation_tolerance_rad
    };
    let converged = |(p, o): (f64, f64)| {
        p <= options.position_tolerance_m && o <= options.orientation_tolerance_rad
    };

    let mut current = start.clone();
    let mut best = start.clone();
    let mut best_residuals = goal_residuals(&current, goals);
    let mut best_score = score(best_residuals);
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
            let s = score(residuals);
            if s < best_score {
                best_score = s;
                best_residuals = residuals;
                best = current.clone();
            }
            if converged(residuals) {
                status = IkStatus::Converged;
                break;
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
