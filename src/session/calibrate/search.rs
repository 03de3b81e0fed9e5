//! The search: argmin's Nelder–Mead over the unit cube of the bounds,
//! stopped by its own convergence test or by the evaluation budget, then a
//! central-difference Jacobian of the residuals at the fit.
//!
//! Why Nelder–Mead (argmin): a few parameters, an objective without
//! gradients whose members are deterministic for a fixed seed list (common
//! random numbers make even a chaotic ensemble a smooth enough function),
//! and a deterministic search, so a configuration gives the same fit every
//! time. Evaluations are memoised by their exact parameter bits; the
//! initial simplex and the Jacobian's points run as one parallel batch
//! each, every evaluation's members in parallel.
//!
//! Bounds: the optimiser moves freely; a point outside the cube is
//! evaluated at its clamp and charged a penalty that grows with the
//! distance, so the simplex returns inside.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use argmin::core::{
    CostFunction, Executor, IterState, KV, Problem, Solver, State, TerminationReason, TerminationStatus,
};
use argmin::solver::neldermead::NelderMead;

use super::{Calibration, CalibrationError};
use crate::analysis::calibration::{Evaluation, FittedParameter, Outcome};
use crate::analysis::fit::{self, LocalFit};

/// Progress after each new evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub evaluations: usize,
    pub budget: usize,
    pub best_objective: f64,
}

type St = IterState<Vec<f64>, (), (), (), (), f64>;

/// The objective in unit coordinates, memoised, counting new evaluations.
struct Objective<'a> {
    cal: &'a Calibration,
    pool: &'a rayon::ThreadPool,
    book: Mutex<Book>,
    used: &'a AtomicUsize,
    progress: &'a (dyn Fn(Progress) + Sync),
}

#[derive(Default)]
struct Book {
    index: HashMap<Vec<u64>, usize>,
    evals: Vec<Evaluation>,
    best: f64,
}

fn key(theta: &[f64]) -> Vec<u64> {
    theta.iter().map(|v| v.to_bits()).collect()
}

impl Objective<'_> {
    fn theta(&self, u: &[f64]) -> (Vec<f64>, f64) {
        let theta = self.cal.params.iter().zip(u).map(|(p, u)| p.spec.bounds.from_unit(*u)).collect();
        let excess = u.iter().map(|u| (u - u.clamp(0.0, 1.0)).powi(2)).sum();
        (theta, excess)
    }

    /// Evaluates the vectors not yet in the book, in one parallel batch.
    fn ensure(&self, thetas: &[Vec<f64>]) {
        let missing: Vec<Vec<f64>> = {
            let Ok(book) = self.book.lock() else { return };
            let mut seen = std::collections::HashSet::new();
            thetas.iter().filter(|t| !book.index.contains_key(&key(t)) && seen.insert(key(t))).cloned().collect()
        };
        if missing.is_empty() {
            return;
        }
        let evals = self.cal.evaluate_many(self.pool, &missing);
        let Ok(mut book) = self.book.lock() else { return };
        for e in evals {
            let n = self.used.fetch_add(1, Ordering::Relaxed) + 1;
            book.best = if book.evals.is_empty() { e.objective } else { book.best.min(e.objective) };
            let at = book.evals.len();
            book.index.insert(key(&e.theta), at);
            book.evals.push(e);
            (self.progress)(Progress { evaluations: n, budget: self.cal.spec.budget, best_objective: book.best });
        }
    }

    fn objective_at(&self, theta: &[f64]) -> f64 {
        self.ensure(std::slice::from_ref(&theta.to_vec()));
        let Ok(book) = self.book.lock() else { return f64::INFINITY };
        book.index.get(&key(theta)).map_or(f64::INFINITY, |&i| book.evals[i].objective)
    }
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        let (theta, excess) = self.theta(u);
        let f = self.objective_at(&theta);
        Ok(f + (1.0 + f) * 10.0 * excess)
    }
}

/// Nelder–Mead that stops before an iteration could exceed the budget
/// (one iteration costs at most `n + 2` evaluations: reflection,
/// contraction and a shrink of `n` vertices).
struct Budgeted<'a> {
    nm: NelderMead<Vec<f64>, f64>,
    used: &'a AtomicUsize,
    budget: usize,
    n: usize,
}

impl<'a, 'b> Solver<Objective<'b>, St> for Budgeted<'a> {
    fn name(&self) -> &str {
        "Nelder-Mead within an evaluation budget"
    }

    fn init(&mut self, p: &mut Problem<Objective<'b>>, s: St) -> Result<(St, Option<KV>), argmin::core::Error> {
        self.nm.init(p, s)
    }

    fn next_iter(&mut self, p: &mut Problem<Objective<'b>>, s: St) -> Result<(St, Option<KV>), argmin::core::Error> {
        self.nm.next_iter(p, s)
    }

    fn terminate(&mut self, s: &St) -> TerminationStatus {
        let inner = <NelderMead<Vec<f64>, f64> as Solver<Objective<'b>, St>>::terminate(&mut self.nm, s);
        if inner.terminated() {
            return inner;
        }
        if self.used.load(Ordering::Relaxed) + self.n + 2 > self.budget {
            return TerminationStatus::Terminated(TerminationReason::SolverExit("evaluation budget spent".into()));
        }
        TerminationStatus::NotTerminated
    }
}

/// The simplex around `u0`: `u0` and one step along each axis, inwards
/// where the step would leave the cube.
fn simplex(u0: &[f64], step: f64) -> Vec<Vec<f64>> {
    let mut out = vec![u0.to_vec()];
    for j in 0..u0.len() {
        let mut v = u0.to_vec();
        v[j] = if u0[j] + step <= 1.0 { u0[j] + step } else { u0[j] - step };
        out.push(v);
    }
    out
}

/// Runs the calibration on `pool`; `progress` sees every new evaluation.
pub fn run(
    cal: &Calibration,
    pool: &rayon::ThreadPool,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Outcome, CalibrationError> {
    let used = AtomicUsize::new(0);
    let obj = Objective { cal, pool, book: Mutex::new(Book::default()), used: &used, progress };
    let u0: Vec<f64> = cal.params.iter().map(|p| p.spec.bounds.to_unit(p.initial)).collect();
    let vertices = simplex(&u0, cal.spec.initial_step);
    obj.ensure(&vertices.iter().map(|u| obj.theta(u).0).collect::<Vec<_>>());
    // The first vertex, as the optimiser sees it (`from_unit(to_unit(θ0))`
    // may differ from θ0 in the last bit).
    let initial = lookup(&obj, &obj.theta(&u0).0)?;
    if let Err(why) = &initial.cases {
        return Err(CalibrationError::InitialFails(why.clone()));
    }
    let tol = (cal.spec.tolerance * initial.objective).max(1e-12);
    let nm =
        NelderMead::new(vertices).with_sd_tolerance(tol).map_err(|e| CalibrationError::Optimizer(e.to_string()))?;
    let n = cal.params.len();
    let solver = Budgeted { nm, used: &used, budget: cal.spec.budget, n };
    let max_iters = (4 * cal.spec.budget + 100) as u64;
    let res = Executor::new(obj, solver)
        .configure(|s| s.max_iters(max_iters))
        .timer(false)
        .run()
        .map_err(|e| CalibrationError::Optimizer(e.to_string()))?;
    let state = res.state();
    let reason = state.get_termination_reason().cloned();
    let converged = matches!(reason, Some(TerminationReason::SolverConverged));
    let termination = reason.map_or_else(|| "not terminated".to_string(), |r| r.text().to_string());
    let u_best = state.get_best_param().cloned().unwrap_or(u0);
    let obj = res.problem.problem.ok_or_else(|| CalibrationError::Optimizer("the problem was not returned".into()))?;
    let theta_best = obj.theta(&u_best).0;
    let best = lookup(&obj, &theta_best)?;
    let history = obj.book.into_inner().map(|b| b.evals).unwrap_or_default();
    let (local, jacobian_evaluations) = local_statistics(cal, pool, &best, &u_best);
    Ok(finish(cal, initial, best, history, local, jacobian_evaluations, converged, termination, &u_best))
}

fn lookup(obj: &Objective, theta: &[f64]) -> Result<Evaluation, CalibrationError> {
    obj.ensure(std::slice::from_ref(&theta.to_vec()));
    let book = obj.book.lock().map_err(|_| CalibrationError::Optimizer("a worker panicked".into()))?;
    book.index
        .get(&key(theta))
        .map(|&i| book.evals[i].clone())
        .ok_or_else(|| CalibrationError::Optimizer("lost an evaluation".into()))
}

/// Central differences in search coordinates (one-sided at a bound), all
/// `2n` points in one parallel batch.
fn local_statistics(cal: &Calibration, pool: &rayon::ThreadPool, best: &Evaluation, u: &[f64]) -> (LocalFit, usize) {
    const H: f64 = 0.02;
    let bounds: Vec<_> = cal.params.iter().map(|p| p.spec.bounds).collect();
    let mut points = Vec::new();
    for j in 0..u.len() {
        for s in [1.0, -1.0] {
            let mut v = u.to_vec();
            v[j] = (u[j] + s * H).clamp(0.0, 1.0);
            points.push(v.iter().zip(&bounds).map(|(u, b)| b.from_unit(*u)).collect::<Vec<f64>>());
        }
    }
    let evals = cal.evaluate_many(pool, &points);
    let r0 = best.residuals();
    let mut jac = vec![vec![0.0; u.len()]; r0.len()];
    for j in 0..u.len() {
        let (plus, minus) = (&evals[2 * j], &evals[2 * j + 1]);
        let (rp, rm) = (plus.residuals(), minus.residuals());
        let dq = bounds[j].q(plus.theta[j]) - bounds[j].q(minus.theta[j]);
        for i in 0..r0.len() {
            let d = match (rp.get(i), rm.get(i)) {
                (Some(a), Some(b)) if dq != 0.0 => (a - b) / dq,
                _ => f64::NAN,
            };
            jac[i][j] = d;
        }
    }
    let scales: Vec<_> = bounds.iter().map(|b| b.scale).collect();
    let mut local = fit::local_fit(&r0, &jac, &best.theta, &scales);
    for j in 0..u.len() {
        if jac.iter().any(|row| !row[j].is_finite()) {
            local.std_error[j] = None;
            local.sensitivity[j] = f64::NAN;
        }
    }
    (local, evals.len())
}

#[allow(clippy::too_many_arguments)]
fn finish(
    cal: &Calibration,
    initial: Evaluation,
    best: Evaluation,
    history: Vec<Evaluation>,
    local: LocalFit,
    jacobian_evaluations: usize,
    converged: bool,
    termination: String,
    u_best: &[f64],
) -> Outcome {
    let mut warnings = Vec::new();
    let parameters: Vec<FittedParameter> = cal
        .params
        .iter()
        .enumerate()
        .map(|(j, p)| {
            let at_bound = u_best[j] <= 1e-3 || u_best[j] >= 1.0 - 1e-3;
            let fitted = best.theta[j];
            let path = match p.spec.mount {
                Some(m) => format!("{} [{}]", p.spec.path, m.name()),
                None => p.spec.path.to_string(),
            };
            if at_bound {
                warnings.push(format!(
                    "{path} ended at a bound ({fitted:.4e}); the fit wants a value outside [{}, {}]",
                    p.spec.bounds.min, p.spec.bounds.max
                ));
            }
            match local.std_error[j] {
                Some(se) if fitted != 0.0 && se / fitted.abs() > 0.5 => warnings.push(format!(
                    "{path} is poorly determined: standard error {se:.3e} is {:.0} % of its value",
                    100.0 * se / fitted.abs()
                )),
                None if local.residual_variance.is_some() => warnings.push(format!(
                    "{path} is not determined by these residuals (the Jacobian is rank deficient there)"
                )),
                _ => {}
            }
            FittedParameter {
                path: p.spec.path.to_string(),
                mount: p.spec.mount,
                initial: p.initial,
                fitted,
                min: p.spec.bounds.min,
                max: p.spec.bounds.max,
                std_error: local.std_error[j],
                sensitivity: local.sensitivity[j],
                at_bound,
            }
        })
        .collect();
    if local.residual_variance.is_none() {
        warnings.push(format!(
            "{} residuals for {} parameters: no standard errors (more figures than parameters are needed)",
            best.residuals().len(),
            parameters.len()
        ));
    }
    let target = cal.target_summary(&initial, &best);
    Outcome {
        parameters,
        initial,
        best,
        history,
        jacobian_evaluations,
        converged,
        termination,
        local,
        target,
        warnings,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simplex_steps_inwards_at_the_upper_bound() {
        let s = simplex(&[0.5, 0.95], 0.2);
        assert_eq!(s, vec![vec![0.5, 0.95], vec![0.7, 0.95], vec![0.5, 0.75]]);
    }
}
