//! The IK step's QP when every limit is a bound on one velocity entry:
//! minimise ½xᵀHx + cᵀx subject to lower ≤ x ≤ upper, H symmetric positive definite.
//!
//! Solved exactly by a primal active-set method (Nocedal & Wright, Algorithm 16.3, specialised to
//! bounds): the working set is a set of entries held at one of their bounds, the others solve the
//! equality-constrained problem on H's free block; a step is cut at the first bound it meets (which
//! joins the set), and at a stationary point the entry whose multiplier has the wrong sign leaves
//! the set. The objective decreases monotonically, so the method ends at the KKT point in finitely
//! many rounds. Entries that H couples to no other entry are separable and solved in closed form
//! first (on the G1 with one hand task: the legs and the other arm), so the active set works only
//! on the coupled chain.

use nalgebra::{DMatrix, DVector};

/// Where an entry of x is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoundState {
    Free,
    AtLower,
    AtUpper,
}

/// Multipliers this far on the wrong side of zero still count as optimal (round-off), relative to
/// the largest gradient entry (plus this absolute floor).
const MULTIPLIER_TOLERANCE: f64 = 1e-12;

/// Reusable buffers and the last working set (the warm start of the next solve).
#[derive(Debug, Clone, Default)]
pub struct BoxQpWorkspace {
    /// The working set of the last solve, per entry of x (empty before the first).
    pub states: Vec<BoundState>,
    coupled: Vec<usize>,
    free: Vec<usize>,
    /// Rounds (equality solves) of the last solve.
    pub rounds: usize,
}

/// Why a box QP had no answer.
#[derive(Debug, Clone, PartialEq)]
pub enum BoxQpError {
    /// Some lower bound lies above its upper bound.
    Infeasible {
        index: usize,
        lower: f64,
        upper: f64,
    },
    /// H (or a free block of it) is not positive definite.
    NotPositiveDefinite,
    /// The round limit was reached (cycling on a degenerate problem); the caller may use another
    /// solver.
    RoundLimit,
}

/// Solves the box QP; `workspace.states` (when sized like x) is used as the first working set.
pub fn solve_box_qp(
    hessian: &DMatrix<f64>,
    linear: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    workspace: &mut BoxQpWorkspace,
) -> Result<DVector<f64>, BoxQpError> {
    let n = linear.len();
    for i in 0..n {
        if lower[i] > upper[i] {
            return Err(BoxQpError::Infeasible {
                index: i,
                lower: lower[i],
                upper: upper[i],
            });
        }
    }
    let mut x = DVector::zeros(n);
    // Separable entries: the 1-D minimiser, clamped.
    workspace.coupled.clear();
    for i in 0..n {
        // H is symmetric: its column i (contiguous) is its row i.
        let coupled = hessian
            .column(i)
            .iter()
            .enumerate()
            .any(|(j, v)| j != i && *v != 0.0);
        if coupled {
            workspace.coupled.push(i);
        } else {
            if hessian[(i, i)] <= 0.0 {
                return Err(BoxQpError::NotPositiveDefinite);
            }
            x[i] = (-linear[i] / hessian[(i, i)]).clamp(lower[i], upper[i]);
        }
    }
    if workspace.states.len() != n {
        workspace.states = vec![BoundState::Free; n];
    }
    let coupled = std::mem::take(&mut workspace.coupled);
    let result = solve_coupled(hessian, linear, lower, upper, &coupled, &mut x, workspace);
    workspace.coupled = coupled;
    result.map(|()| x)
}

/// The active-set method on the coupled entries (x's separable entries are already final).
fn solve_coupled(
    hessian: &DMatrix<f64>,
    linear: &DVector<f64>,
    lower: &DVector<f64>,
    upper: &DVector<f64>,
    coupled: &[usize],
    x: &mut DVector<f64>,
    workspace: &mut BoxQpWorkspace,
) -> Result<(), BoxQpError> {
    workspace.rounds = 0;
    if coupled.is_empty() {
        return Ok(());
    }
    let states = &mut workspace.states;
    // A feasible start: warm-started entries on their bounds, the others at 0 clamped into range.
    for &i in coupled {
        if lower[i] == upper[i] {
            states[i] = BoundState::AtLower;
        }
        x[i] = match states[i] {
            BoundState::AtLower => lower[i],
            BoundState::AtUpper => upper[i],
            BoundState::Free => 0.0_f64.clamp(lower[i], upper[i]),
        };
    }
    // Each round either adds a bound (at most n in a row) or frees one after a full step, with a
    // strict decrease in between; this bound is far above what a non-cycling solve needs.
    let round_limit = 10 * coupled.len() + 20;
    let gradient_scale = linear.amax().max(1.0);
    loop {
        workspace.rounds += 1;
        if workspace.rounds > round_limit {
            return Err(BoxQpError::RoundLimit);
        }
        let free = &mut workspace.free;
        free.clear();
        free.extend(
            coupled
                .iter()
                .copied()
                .filter(|&i| states[i] == BoundState::Free),
        );
        let mut blocked = None;
        if !free.is_empty() {
            // The free block's minimiser with the held entries fixed: H_FF y = −(c_F + H_FB x_B).
            let m = free.len();
            let mut block = DMatrix::zeros(m, m);
            let mut rhs = DVector::zeros(m);
            for (a, &i) in free.iter().enumerate() {
                let mut r = -linear[i];
                for &j in coupled {
                    if states[j] != BoundState::Free {
                        r -= hessian[(i, j)] * x[j];
                    }
                }
                rhs[a] = r;
                for (b, &j) in free.iter().enumerate() {
                    block[(a, b)] = hessian[(i, j)];
                }
            }
            let y = block
                .cholesky()
                .ok_or(BoxQpError::NotPositiveDefinite)?
                .solve(&rhs);
            // Step from x towards y, cut at the first bound in the way.
            let mut step = 1.0_f64;
            for (a, &i) in free.iter().enumerate() {
                let p = y[a] - x[i];
                if p < 0.0 && x[i] + p < lower[i] {
                    let t = (lower[i] - x[i]) / p;
                    if t < step {
                        step = t;
                        blocked = Some((i, BoundState::AtLower));
                    }
                } else if p > 0.0 && x[i] + p > upper[i] {
                    let t = (upper[i] - x[i]) / p;
                    if t < step {
                        step = t;
                        blocked = Some((i, BoundState::AtUpper));
                    }
                }
            }
            let step = step.max(0.0);
            for (a, &i) in free.iter().enumerate() {
                x[i] += step * (y[a] - x[i]);
                x[i] = x[i].clamp(lower[i], upper[i]);
            }
        }
        if let Some((i, state)) = blocked {
            states[i] = state;
            x[i] = if state == BoundState::AtLower {
                lower[i]
            } else {
                upper[i]
            };
            continue;
        }
        // Stationary on the working set: the held entries' multipliers are ±(Hx + c)_i.
        let mut worst: Option<(usize, f64)> = None;
        for &i in coupled {
            if states[i] == BoundState::Free || lower[i] == upper[i] {
                continue;
            }
            let g = hessian.column(i).dot(x) + linear[i];
            // At the lower bound the objective must not fall by moving up (g ≥ 0); at the upper
            // bound not by moving down (g ≤ 0).
            let wrong = if states[i] == BoundState::AtLower {
                -g
            } else {
                g
            };
            if wrong > MULTIPLIER_TOLERANCE * gradient_scale && worst.is_none_or(|(_, w)| wrong > w)
            {
                worst = Some((i, wrong));
            }
        }
        match worst {
            Some((i, _)) => states[i] = BoundState::Free,
            None => return Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Brute force: every assignment of each entry to free / lower / upper, keep the feasible
    /// stationary points, return the one with the lowest objective.
    fn brute_force(
        h: &DMatrix<f64>,
        c: &DVector<f64>,
        lower: &DVector<f64>,
        upper: &DVector<f64>,
    ) -> DVector<f64> {
        let n = c.len();
        let objective = |x: &DVector<f64>| 0.5 * (x.transpose() * h * x)[0] + c.dot(x);
        let mut best: Option<(f64, DVector<f64>)> = None;
        for code in 0..3_usize.pow(n as u32) {
            let mut states = Vec::new();
            let mut k = code;
            for _ in 0..n {
                states.push(k % 3);
                k /= 3;
            }
            let mut x = DVector::zeros(n);
            let free: Vec<usize> = (0..n).filter(|&i| states[i] == 0).collect();
            for i in 0..n {
                x[i] = match states[i] {
                    1 => lower[i],
                    2 => upper[i],
                    _ => 0.0,
                };
            }
            if !free.is_empty() {
                let m = free.len();
                let block = DMatrix::from_fn(m, m, |a, b| h[(free[a], free[b])]);
                let rhs = DVector::from_fn(m, |a, _| {
                    let i = free[a];
                    -c[i]
                        - (0..n)
                            .filter(|&j| states[j] != 0)
                            .map(|j| h[(i, j)] * x[j])
                            .sum::<f64>()
                });
                let y = block.cholesky().unwrap().solve(&rhs);
                for (a, &i) in free.iter().enumerate() {
                    x[i] = y[a];
                }
            }
            if (0..n).all(|i| x[i] >= lower[i] - 1e-12 && x[i] <= upper[i] + 1e-12) {
                let f = objective(&x);
                if best.as_ref().is_none_or(|(bf, _)| f < *bf) {
                    best = Some((f, x));
                }
            }
        }
        best.unwrap().1
    }

    fn random_problem(
        rng: &mut rand::rngs::StdRng,
        n: usize,
    ) -> (DMatrix<f64>, DVector<f64>, DVector<f64>, DVector<f64>) {
        let a = DMatrix::from_fn(n + 2, n, |_, _| rng.gen_range(-1.0..1.0));
        let mut h = a.transpose() * a + DMatrix::identity(n, n) * 1e-3;
        // Some entries separable, as the legs of a one-hand problem.
        for i in 0..n {
            if rng.gen_bool(0.3) {
                for j in 0..n {
                    if j != i {
                        h[(i, j)] = 0.0;
                        h[(j, i)] = 0.0;
                    }
                }
            }
        }
        let c = DVector::from_fn(n, |_, _| rng.gen_range(-3.0..3.0));
        let lower = DVector::from_fn(n, |_, _| rng.gen_range(-1.0..0.2));
        let upper = DVector::from_fn(n, |i, _| lower[i] + rng.gen_range(0.0..1.5));
        (h, c, lower, upper)
    }

    #[test]
    fn the_active_set_answer_is_the_brute_force_optimum() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut workspace = BoxQpWorkspace::default();
        for trial in 0..400 {
            let n = 1 + trial % 6;
            let (h, c, lower, upper) = random_problem(&mut rng, n);
            // Every other problem warm-starts from the previous (unrelated) working set.
            if trial % 2 == 0 {
                workspace = BoxQpWorkspace::default();
            }
            let x = solve_box_qp(&h, &c, &lower, &upper, &mut workspace).unwrap();
            let expected = brute_force(&h, &c, &lower, &upper);
            assert!(
                (&x - &expected).amax() < 1e-8,
                "trial {trial}: {x} vs {expected}"
            );
        }
    }

    #[test]
    fn crossed_bounds_are_an_error_naming_the_entry() {
        let h = DMatrix::identity(2, 2);
        let c = DVector::zeros(2);
        let lower = DVector::from_vec(vec![0.0, 1.0]);
        let upper = DVector::from_vec(vec![1.0, 0.5]);
        let error = solve_box_qp(&h, &c, &lower, &upper, &mut BoxQpWorkspace::default());
        assert_eq!(
            error.unwrap_err(),
            BoxQpError::Infeasible {
                index: 1,
                lower: 1.0,
                upper: 0.5
            }
        );
    }
}
