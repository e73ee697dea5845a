//! Bounded nonlinear least squares: the one Levenberg–Marquardt of the crate
//! (`calibrate`'s ETS fit and `fit`'s material fit both use it).
//!
//! **Problem.** Minimise `S(x) = ‖r(x)‖²` over the box `lower ≤ x ≤ upper`, with
//! `r : ℝᵖ → ℝᵐ` the (weighted) residuals and `J = ∂r/∂x` their Jacobian.
//!
//! **Step.** At `x` the linearised problem `min ‖r + J δ‖² + λ ‖D δ‖²`, with
//! Marquardt's scaling `D² = diag(JᵀJ)`, gives
//! `(JᵀJ + λ D²) δ = −Jᵀr`, without the parameters on a bound whose descent
//! points out of the box (they stay put); the trial point is `x + δ` projected
//! onto the box.
//! A trial that lowers `S` is accepted and `λ ← λ/3`; otherwise `λ ← 4λ` and the
//! step is solved again (the model's evaluation may also fail — a run that does
//! not converge — which counts as a rejected trial). Converged when a step lowers
//! `S` by less than `ftol · S`, when the step is below `xtol` relative to `x`, or
//! when no `λ` up to the cap gives a descent (the gradient is at round-off);
//! optionally when the decrease is below a fraction of the residual variance
//! (noisy data: the remaining steps are far inside the standard errors).
//!
//! **Uncertainty.** At the solution, with `s² = S / (m − p)` the residual variance,
//! the covariance of the free parameters is `C = s² (JᵀJ)⁺` (pseudo-inverse by
//! the symmetric eigen-decomposition of the column-scaled `JᵀJ`), the standard
//! errors `√C_jj`, the correlations `C_jk / √(C_jj C_kk)`. A direction of
//! `JᵀJ` whose eigenvalue is below `1e-10` of the largest is *flat*: the data do
//! not determine it, its standard errors are infinite ([`Uncertainty::flat`]).
//!
//! Why not a crate: the maintained `levenberg-marquardt` crate (0.15) is built on
//! nalgebra 0.34 (this crate uses 0.35: two copies), has no bounds, and drives the
//! residual and Jacobian evaluations itself one at a time, while `fit`'s
//! Jacobian is a batch of finite-element runs it schedules in parallel, caches
//! and resumes. The algorithm is fifty lines; it is tested below on problems with
//! known solutions.

use nalgebra::{DMatrix, DVector};

/// What the optimiser asks of a problem. Either call may fail (`None`): a
/// rejected trial, or, for the Jacobian at an accepted point, the end of the fit.
pub trait Problem {
    /// Residuals at `x` (length `m`, the same at every `x`).
    fn residuals(&mut self, x: &[f64]) -> Option<DVector<f64>>;
    /// Jacobian `∂r/∂x` (`m × p`) at `x`, where the residuals are `r`.
    fn jacobian(&mut self, x: &[f64], r: &DVector<f64>) -> Option<DMatrix<f64>>;
}

/// Settings of [`minimise`].
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    pub max_iterations: usize,
    /// Relative decrease of `S` below which an accepted step ends the fit.
    pub ftol: f64,
    /// Relative step below which the fit ends.
    pub xtol: f64,
    /// An accepted step that lowers `S` by less than `stat_tol · s²`, with
    /// `s² = S / (m − p)` the residual variance, ends the fit: it moved the
    /// parameters by a few per cent of their standard errors at most (the change
    /// of `S` across one standard error is `s²`). 0 turns the test off.
    pub stat_tol: f64,
    /// Starting damping.
    pub lambda: f64,
    /// Largest damping before the fit stops for want of a descent.
    pub max_lambda: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { max_iterations: 200, ftol: 1e-10, xtol: 1e-10, stat_tol: 0.0, lambda: 1e-3, max_lambda: 1e12 }
    }
}

/// Where the fit ended.
#[derive(Debug, Clone)]
pub struct Solution {
    pub x: Vec<f64>,
    pub residuals: DVector<f64>,
    /// Jacobian at `x` (the last one computed there).
    pub jacobian: DMatrix<f64>,
    /// `S = ‖r‖²`.
    pub cost: f64,
    /// Accepted steps.
    pub iterations: usize,
    /// Residual evaluations, the starting point's included.
    pub evaluations: usize,
    pub converged: bool,
    /// Why it stopped, in words.
    pub reason: String,
}

/// Why a fit could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LsqError {
    #[error("the model cannot be evaluated at the starting point")]
    Start,
    #[error("the model's Jacobian cannot be evaluated at the starting point")]
    Jacobian,
    #[error("{residuals} residuals cannot determine {parameters} parameters")]
    TooFew { residuals: usize, parameters: usize },
    #[error("bounds: parameter {index}: lower {lower} > upper {upper}")]
    Bounds { index: usize, lower: f64, upper: f64 },
}

/// Levenberg–Marquardt from `start` (projected into the box) within
/// `lower ≤ x ≤ upper` (the module documentation).
pub fn minimise(
    problem: &mut impl Problem,
    start: &[f64],
    lower: &[f64],
    upper: &[f64],
    settings: Settings,
) -> Result<Solution, LsqError> {
    let p = start.len();
    for i in 0..p {
        if lower[i] > upper[i] {
            return Err(LsqError::Bounds { index: i, lower: lower[i], upper: upper[i] });
        }
    }
    let project = |x: &mut [f64]| {
        for i in 0..p {
            x[i] = x[i].clamp(lower[i], upper[i]);
        }
    };
    let mut x = start.to_vec();
    project(&mut x);
    let r = problem.residuals(&x).ok_or(LsqError::Start)?;
    if r.len() < p {
        return Err(LsqError::TooFew { residuals: r.len(), parameters: p });
    }
    let jacobian = problem.jacobian(&x, &r).ok_or(LsqError::Jacobian)?;
    let mut at = Solution {
        cost: r.norm_squared(),
        x,
        residuals: r,
        jacobian,
        iterations: 0,
        evaluations: 1,
        converged: false,
        reason: String::new(),
    };
    let end = |mut at: Solution, converged: bool, reason: &str| {
        at.converged = converged;
        at.reason = reason.to_string();
        Ok(at)
    };
    let dof = (at.residuals.len() - p).max(1) as f64;
    let mut lambda = settings.lambda;
    while at.iterations < settings.max_iterations {
        let jtj = at.jacobian.transpose() * &at.jacobian;
        let g = at.jacobian.transpose() * &at.residuals;
        // Active bounds: a parameter on its bound whose descent direction −g
        // points out of the box takes no part in the step (projecting a step
        // that uses it would stall the others).
        let x = &at.x;
        let held: Vec<bool> =
            (0..p).map(|i| (x[i] <= lower[i] && g[i] > 0.0) || (x[i] >= upper[i] && g[i] < 0.0)).collect();
        let mut accepted = None;
        while lambda <= settings.max_lambda {
            let mut a = jtj.clone();
            let mut rhs = -&g;
            for d in 0..p {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-300);
                if held[d] {
                    a.row_mut(d).fill(0.0);
                    a.column_mut(d).fill(0.0);
                    a[(d, d)] = 1.0;
                    rhs[d] = 0.0;
                }
            }
            let Some(step) = a.lu().solve(&rhs) else {
                lambda *= 4.0;
                continue;
            };
            let mut trial: Vec<f64> = (0..p).map(|i| at.x[i] + step[i]).collect();
            project(&mut trial);
            if (0..p).all(|i| (trial[i] - at.x[i]).abs() <= settings.xtol * (at.x[i].abs() + settings.xtol)) {
                return end(at, true, "the step fell below xtol");
            }
            at.evaluations += 1;
            match problem.residuals(&trial) {
                Some(rt) if rt.norm_squared() < at.cost => {
                    accepted = Some((trial, rt));
                    break;
                }
                _ => lambda *= 4.0,
            }
        }
        let Some((trial, rt)) = accepted else {
            return end(at, true, "no descent left (gradient at round-off)");
        };
        let ct = rt.norm_squared();
        let decrease = at.cost - ct;
        let (small, noise) = (decrease <= settings.ftol * at.cost, decrease < settings.stat_tol * at.cost / dof);
        at.iterations += 1;
        at.x = trial;
        at.residuals = rt;
        at.cost = ct;
        lambda = (lambda / 3.0).max(1e-12);
        match problem.jacobian(&at.x, &at.residuals) {
            Some(j) => at.jacobian = j,
            None => return end(at, false, "the Jacobian failed"),
        }
        if small {
            return end(at, true, "the decrease fell below ftol");
        }
        if noise {
            return end(at, true, "the decrease fell below stat_tol of the residual variance");
        }
    }
    end(at, false, "the iteration limit")
}

/// Standard errors and correlations of a solution (the module documentation).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Uncertainty {
    /// `√C_jj` (infinite along a flat direction).
    pub std_error: Vec<f64>,
    /// `C_jk / √(C_jj C_kk)` (row-major, `p × p`; NaN where a standard error is
    /// infinite).
    pub correlation: Vec<Vec<f64>>,
    /// Parameters taking part (component ≥ 0.3 of the unit direction) in a flat
    /// direction of `JᵀJ`.
    pub flat: Vec<usize>,
    /// `s² = S / (m − p)`.
    pub residual_variance: f64,
}

/// [`Uncertainty`] of `solution`, with `free[j]` false for parameters held at a
/// bound (they are left out of the covariance, standard error 0).
pub fn uncertainty(solution: &Solution, free: &[bool]) -> Uncertainty {
    let (m, p) = solution.jacobian.shape();
    let idx: Vec<usize> = (0..p).filter(|&j| free[j]).collect();
    let q = idx.len();
    let dof = m.saturating_sub(q).max(1);
    let s2 = solution.cost / dof as f64;
    let mut std_error = vec![0.0; p];
    let mut correlation = vec![vec![f64::NAN; p]; p];
    let mut flat = Vec::new();
    if q > 0 {
        let j = DMatrix::from_fn(m, q, |i, c| solution.jacobian[(i, idx[c])]);
        let jtj = j.transpose() * &j;
        // Column scaling, so the eigenvalue threshold is scale-free.
        // A column of zeros (a parameter the residuals ignore) keeps scale 1 and
        // shows as a zero eigenvalue.
        let scale: Vec<f64> = (0..q).map(|c| if jtj[(c, c)] > 0.0 { jtj[(c, c)].sqrt() } else { 1.0 }).collect();
        let scaled = DMatrix::from_fn(q, q, |a, b| jtj[(a, b)] / (scale[a] * scale[b]));
        let eig = scaled.symmetric_eigen();
        let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
        let mut cov = DMatrix::zeros(q, q);
        for k in 0..q {
            let lam = eig.eigenvalues[k];
            let v = eig.eigenvectors.column(k);
            if lam > 1e-10 * top {
                cov += (v * v.transpose()) / lam;
            } else {
                for c in 0..q {
                    if v[c].abs() >= 0.3 && !flat.contains(&idx[c]) {
                        flat.push(idx[c]);
                    }
                }
            }
        }
        flat.sort_unstable();
        for a in 0..q {
            let inf_a = flat.contains(&idx[a]);
            std_error[idx[a]] = if inf_a { f64::INFINITY } else { (s2 * cov[(a, a)]).sqrt() / scale[a] };
            for b in 0..q {
                if !inf_a && !flat.contains(&idx[b]) {
                    correlation[idx[a]][idx[b]] = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
                }
            }
        }
    }
    Uncertainty { std_error, correlation, flat, residual_variance: s2 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Residuals given by a closure, Jacobian by central differences.
    struct Numeric<F: FnMut(&[f64]) -> Option<DVector<f64>>>(F);

    impl<F: FnMut(&[f64]) -> Option<DVector<f64>>> Problem for Numeric<F> {
        fn residuals(&mut self, x: &[f64]) -> Option<DVector<f64>> {
            (self.0)(x)
        }
        fn jacobian(&mut self, x: &[f64], r: &DVector<f64>) -> Option<DMatrix<f64>> {
            let mut j = DMatrix::zeros(r.len(), x.len());
            for c in 0..x.len() {
                let h = 1e-6 * x[c].abs().max(1.0);
                let (mut up, mut dn) = (x.to_vec(), x.to_vec());
                up[c] += h;
                dn[c] -= h;
                let d = ((self.0)(&up)? - (self.0)(&dn)?) / (2.0 * h);
                j.set_column(c, &d);
            }
            Some(j)
        }
    }

    /// Requirement: the optimiser finds the minimum of Rosenbrock's function
    /// (residuals `10(y − x²)`, `1 − x`; minimum at (1, 1)) from the classic start
    /// (−1.2, 1) to 1e-8.
    #[test]
    fn rosenbrock_minimum_is_found() {
        let mut prob = Numeric(|x: &[f64]| Some(DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]])));
        let s = minimise(&mut prob, &[-1.2, 1.0], &[-10.0; 2], &[10.0; 2], Settings::default()).unwrap();
        assert!(s.converged, "{}", s.reason);
        assert!((s.x[0] - 1.0).abs() < 1e-8 && (s.x[1] - 1.0).abs() < 1e-8, "{:?}", s.x);
    }

    /// Requirement: a bound that cuts off the unconstrained minimum holds the
    /// parameter on it and the others at their conditional optimum: for
    /// `r = (x − 3, y − x)` with `x ≤ 2`, the answer is (2, 2).
    #[test]
    fn an_active_bound_holds_and_the_rest_is_optimal() {
        let mut prob = Numeric(|x: &[f64]| Some(DVector::from_vec(vec![x[0] - 3.0, x[1] - x[0]])));
        let s = minimise(&mut prob, &[0.0, 0.0], &[-5.0, -5.0], &[2.0, 5.0], Settings::default()).unwrap();
        assert_eq!(s.x[0], 2.0);
        assert!((s.x[1] - 2.0).abs() < 1e-8, "{:?}", s.x);
    }

    /// Requirement: a model that fails (returns `None`) at part of the box is
    /// stepped around, not into: `√x` residuals are undefined for `x < 0`.
    #[test]
    fn failed_evaluations_are_rejected_trials() {
        let mut prob = Numeric(|x: &[f64]| (x[0] >= 0.0).then(|| DVector::from_vec(vec![x[0].sqrt() - 0.1, 0.0])));
        let s = minimise(&mut prob, &[4.0], &[-10.0], &[10.0], Settings::default()).unwrap();
        assert!((s.x[0] - 0.01).abs() < 1e-8, "{:?}", s.x);
    }

    /// Requirement: for a straight-line fit `y = a + b t` the standard errors and
    /// the correlation are the textbook ones: `C = s² (AᵀA)⁻¹`.
    #[test]
    fn linear_fit_has_textbook_standard_errors() {
        let t: Vec<f64> = (0..8).map(|k| k as f64).collect();
        let noise = [0.1, -0.2, 0.05, 0.15, -0.1, 0.0, -0.05, 0.1];
        let y: Vec<f64> = t.iter().zip(noise).map(|(t, e)| 1.0 + 2.0 * t + e).collect();
        let mut prob =
            Numeric(|x: &[f64]| Some(DVector::from_iterator(8, t.iter().zip(&y).map(|(t, y)| x[0] + x[1] * t - y))));
        let s = minimise(&mut prob, &[0.0, 0.0], &[-1e9; 2], &[1e9; 2], Settings::default()).unwrap();
        let u = uncertainty(&s, &[true, true]);
        let n = 8.0;
        let (st, stt) = (t.iter().sum::<f64>(), t.iter().map(|t| t * t).sum::<f64>());
        let det = n * stt - st * st;
        let s2 = s.cost / 6.0;
        let (va, vb, cab) = (s2 * stt / det, s2 * n / det, -s2 * st / det);
        assert!((u.std_error[0] - va.sqrt()).abs() < 1e-6 * va.sqrt());
        assert!((u.std_error[1] - vb.sqrt()).abs() < 1e-6 * vb.sqrt());
        assert!((u.correlation[0][1] - cab / (va * vb).sqrt()).abs() < 1e-6);
        assert!(u.flat.is_empty());
    }

    /// Requirement: a parameter the residuals do not depend on is reported as a
    /// flat direction with an infinite standard error.
    #[test]
    fn an_unused_parameter_is_a_flat_direction() {
        let mut prob = Numeric(|x: &[f64]| Some(DVector::from_vec(vec![x[0] - 1.0, 2.0 * x[0] - 2.1, 0.0 * x[1]])));
        let s = minimise(&mut prob, &[0.0, 5.0], &[-9.0; 2], &[9.0; 2], Settings::default()).unwrap();
        let u = uncertainty(&s, &[true, true]);
        assert_eq!(u.flat, vec![1]);
        assert!(u.std_error[1].is_infinite() && u.std_error[0].is_finite());
    }
}
