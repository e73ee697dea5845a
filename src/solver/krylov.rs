//! Preconditioned conjugate gradients, for reusing an earlier factorisation;
//! and GMRES ([`gmres`]), for the midpoint rule's exact tangent, which is not
//! symmetric.
//!
//! Newton's tangent changes little between iterations (and steps), so the Cholesky
//! factor of an earlier tangent `K₀` is an excellent preconditioner for the current
//! `K`: the preconditioned operator `K₀⁻¹ K` is the identity plus a small or
//! low-rank perturbation (plastic zones, contact points changing state), and CG on
//! it converges in a few iterations, each one matrix–vector product and one pair of
//! triangular solves, far cheaper than a new factorisation.
//!
//! CG needs `K` and the preconditioner symmetric positive definite. The tangent is
//! symmetric (the formulation is variational); if it is indefinite CG meets a
//! non-positive curvature `pᵀKp ≤ 0` and reports it, and the caller factorises.
//!
//! Algorithm (Saad, *Iterative Methods for Sparse Linear Systems*, Alg. 9.1):
//! `r = b − Kx, z = M⁻¹r, p = z`; repeat `α = rᵀz / pᵀKp, x += αp, r −= αKp`,
//! stop when `‖r‖ ≤ tol ‖b‖`, else `z' = M⁻¹r, β = r'ᵀz' / rᵀz, p = z' + βp`.

/// Why CG stopped without converging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KrylovFailure {
    /// Not converged within the iteration limit; the relative residual reached.
    MaxIterations { residual: f64 },
    /// `pᵀKp ≤ 0`: the matrix (or the preconditioner) is not positive definite
    /// (CG); or, for GMRES, the projected matrix is singular.
    Indefinite,
    /// The preconditioner failed or produced non-finite values.
    Preconditioner,
}

/// The Euclidean inner product.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The vectors of one CG solve, kept between solves so the Newton loop does not
/// allocate; sized on first use.
#[derive(Debug, Default, Clone)]
pub struct CgWorkspace {
    /// The solution of the last successful solve.
    pub x: Vec<f64>,
    /// Matrix–vector products (CG iterations) of the last solve, converged or not.
    pub iterations: usize,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    kp: Vec<f64>,
}

impl CgWorkspace {
    fn resize(&mut self, n: usize) {
        for v in [&mut self.x, &mut self.r, &mut self.z, &mut self.p, &mut self.kp] {
            v.clear();
            v.resize(n, 0.0);
        }
    }
}

/// Solve `K x = b` from `x = 0` by preconditioned CG in the vectors of `ws` (no
/// allocation once they are sized): `matvec(v, out)` sets `out = K v`,
/// `precondition(z)` replaces `z` by `M⁻¹ z`. Returns the number of iterations
/// when `‖b − Kx‖ ≤ tol ‖b‖` within `max_iterations`; the solution is `ws.x`.
/// `ws.iterations` counts the iterations done, also when CG fails.
pub fn pcg(
    ws: &mut CgWorkspace,
    b: &[f64],
    tol: f64,
    max_iterations: usize,
    mut matvec: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&mut [f64]) -> bool,
) -> Result<usize, KrylovFailure> {
    let n = b.len();
    ws.resize(n);
    ws.iterations = 0;
    let CgWorkspace { x, iterations, r, z, p, kp } = ws;
    let b_norm = dot(b, b).sqrt();
    if b_norm == 0.0 {
        return Ok(0);
    }
    r.copy_from_slice(b);
    z.copy_from_slice(b);
    if !precondition(z) {
        return Err(KrylovFailure::Preconditioner);
    }
    p.copy_from_slice(z);
    let mut rz = dot(r, z);
    for it in 1..=max_iterations {
        matvec(p, kp);
        *iterations = it;
        let curvature = dot(p, kp);
        let positive = |v: f64| v.partial_cmp(&0.0) == Some(std::cmp::Ordering::Greater);
        if !positive(curvature) || !positive(rz) {
            return Err(KrylovFailure::Indefinite);
        }
        let alpha = rz / curvature;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * kp[i];
        }
        let residual = dot(r, r).sqrt() / b_norm;
        if residual <= tol {
            return Ok(it);
        }
        if it == max_iterations {
            return Err(KrylovFailure::MaxIterations { residual });
        }
        z.copy_from_slice(r);
        if !precondition(z) {
            return Err(KrylovFailure::Preconditioner);
        }
        let rz_new = dot(r, z);
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    Err(KrylovFailure::MaxIterations { residual: f64::NAN })
}

/// The vectors of one GMRES solve ([`gmres`]), kept between solves; sized on
/// first use.
#[derive(Debug, Default, Clone)]
pub struct GmresWorkspace {
    /// The solution of the last successful solve.
    pub x: Vec<f64>,
    /// Matrix–vector products (GMRES iterations) of the last solve.
    pub iterations: usize,
    /// The Krylov basis `v_j` and the preconditioned `z_j = M⁻¹ v_j`.
    v: Vec<Vec<f64>>,
    z: Vec<Vec<f64>>,
}

/// Solve `K x = b` from `x = 0` by flexible right-preconditioned GMRES without
/// restarts (Saad, Alg. 9.6), for a `K` that is not symmetric: `matvec(v,
/// out)` sets `out = K v`, `precondition(z)` replaces `z` by `M⁻¹ z`. Each
/// iteration orthogonalises `K M⁻¹ v_j` against the basis (modified
/// Gram–Schmidt) and rotates the Hessenberg column to triangular form (Givens),
/// so `‖b − K x‖` is known without forming `x`; `x = Σ y_j z_j` from the kept
/// `z_j`, exact for the preconditioner as applied even if it is not exactly
/// linear (a single-precision factor). Returns the iterations when
/// `‖b − Kx‖ ≤ tol ‖b‖` within `max_iterations` (the basis size); the solution
/// is `ws.x`. `ws.iterations` counts the iterations done, also on failure.
pub fn gmres(
    ws: &mut GmresWorkspace,
    b: &[f64],
    tol: f64,
    max_iterations: usize,
    mut matvec: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&mut [f64]) -> bool,
) -> Result<usize, KrylovFailure> {
    let n = b.len();
    ws.x.clear();
    ws.x.resize(n, 0.0);
    ws.iterations = 0;
    let b_norm = dot(b, b).sqrt();
    if b_norm == 0.0 {
        return Ok(0);
    }
    let m = max_iterations;
    for list in [&mut ws.v, &mut ws.z] {
        list.resize_with(m + 1, Vec::new);
        list.iter_mut().for_each(|v| v.resize(n, 0.0));
    }
    ws.v[0].iter_mut().zip(b).for_each(|(v, b)| *v = b / b_norm);
    // h: the rotated Hessenberg columns (column j has j + 2 entries), g: the
    // rotated right-hand side β e₁, (c, s): the rotations.
    let mut h: Vec<Vec<f64>> = Vec::with_capacity(m);
    let (mut g, mut rotations): (Vec<f64>, Vec<(f64, f64)>) = (vec![b_norm], Vec::with_capacity(m));
    let mut residual = 1.0;
    for j in 0..m {
        ws.iterations = j + 1;
        let (z, v) = (&mut ws.z, &mut ws.v);
        z[j].copy_from_slice(&v[j]);
        if !precondition(&mut z[j]) || z[j].iter().any(|x| !x.is_finite()) {
            return Err(KrylovFailure::Preconditioner);
        }
        let (done, rest) = v.split_at_mut(j + 1);
        let w = &mut rest[0];
        matvec(&z[j], w);
        let mut column = Vec::with_capacity(j + 2);
        for vi in done.iter() {
            let hij = dot(w, vi);
            w.iter_mut().zip(vi).for_each(|(w, v)| *w -= hij * v);
            column.push(hij);
        }
        let norm = dot(w, w).sqrt();
        column.push(norm);
        if norm > 0.0 {
            w.iter_mut().for_each(|w| *w /= norm);
        }
        for (i, &(c, s)) in rotations.iter().enumerate() {
            let (a, b): (f64, f64) = (column[i], column[i + 1]);
            column[i] = c * a + s * b;
            column[i + 1] = -s * a + c * b;
        }
        let (a, b) = (column[j], column[j + 1]);
        let r = a.hypot(b);
        if r.is_nan() || r <= 0.0 {
            return Err(KrylovFailure::Indefinite);
        }
        let (c, s) = (a / r, b / r);
        column[j] = r;
        column[j + 1] = 0.0;
        rotations.push((c, s));
        g.push(-s * g[j]);
        g[j] *= c;
        h.push(column);
        residual = g[j + 1].abs() / b_norm;
        if residual <= tol || norm == 0.0 {
            // Back substitution for y, then x = Σ y_i z_i.
            let mut y = vec![0.0; j + 1];
            for i in (0..=j).rev() {
                let sum: f64 = (i + 1..=j).map(|k| h[k][i] * y[k]).sum();
                y[i] = (g[i] - sum) / h[i][i];
            }
            for (yi, zi) in y.iter().zip(&ws.z) {
                ws.x.iter_mut().zip(zi).for_each(|(x, z)| *x += yi * z);
            }
            return Ok(j + 1);
        }
    }
    Err(KrylovFailure::MaxIterations { residual })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`pcg`] with a fresh workspace, returning the solution.
    fn cg(
        b: &[f64],
        tol: f64,
        max_iterations: usize,
        matvec: impl FnMut(&[f64], &mut [f64]),
        precondition: impl FnMut(&mut [f64]) -> bool,
    ) -> Result<(Vec<f64>, usize), KrylovFailure> {
        let mut ws = CgWorkspace::default();
        let its = pcg(&mut ws, b, tol, max_iterations, matvec, precondition)?;
        Ok((ws.x, its))
    }

    /// A 1D Laplacian with a diagonal shift: SPD, condition number ~ 400.
    fn laplacian(v: &[f64], out: &mut [f64], shift: f64) {
        let n = v.len();
        for i in 0..n {
            let left = if i > 0 { v[i - 1] } else { 0.0 };
            let right = if i + 1 < n { v[i + 1] } else { 0.0 };
            out[i] = (2.0 + shift) * v[i] - left - right;
        }
    }

    #[test]
    fn unpreconditioned_cg_solves_an_spd_system_in_at_most_n_iterations() {
        let n = 40;
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin()).collect();
        let (x, its) = cg(&b, 1e-12, n, |v, o| laplacian(v, o, 0.01), |_| true).unwrap();
        assert!(its <= n);
        let mut kx = vec![0.0; n];
        laplacian(&x, &mut kx, 0.01);
        let err: f64 = kx.iter().zip(&b).map(|(a, c)| (a - c).abs()).fold(0.0, f64::max);
        assert!(err < 1e-10, "{err}");
    }

    #[test]
    fn an_exact_preconditioner_converges_in_one_iteration() {
        // M = K (a tridiagonal solve by the Thomas algorithm).
        let n = 30;
        let shift = 0.5;
        let solve = |z: &mut [f64]| laplacian_solve(z, shift);
        let b: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
        let (_, its) = cg(&b, 1e-10, 5, |v, o| laplacian(v, o, shift), solve).unwrap();
        assert_eq!(its, 1);
    }

    #[test]
    fn indefinite_matrices_and_the_iteration_limit_are_reported() {
        let b = vec![1.0, -1.0, 0.5];
        let negative = |v: &[f64], o: &mut [f64]| o.iter_mut().zip(v).for_each(|(o, v)| *o = -v);
        let mut ws = CgWorkspace::default();
        assert_eq!(pcg(&mut ws, &b, 1e-10, 10, negative, |_| true), Err(KrylovFailure::Indefinite));
        assert_eq!(ws.iterations, 1, "the first curvature is negative");
        let b: Vec<f64> = (0..50).map(|i| (i as f64).cos()).collect();
        assert!(matches!(
            pcg(&mut ws, &b, 1e-14, 2, |v, o| laplacian(v, o, 0.0), |_| true),
            Err(KrylovFailure::MaxIterations { .. })
        ));
        assert_eq!(ws.iterations, 2);
    }

    /// Solve [`laplacian`] with `shift` exactly in place (the Thomas algorithm).
    fn laplacian_solve(z: &mut [f64], shift: f64) -> bool {
        let n = z.len();
        let (mut c, mut d) = (vec![0.0; n], z.to_vec());
        let diag = 2.0 + shift;
        c[0] = -1.0 / diag;
        d[0] /= diag;
        for i in 1..n {
            let m = diag + c[i - 1];
            c[i] = -1.0 / m;
            d[i] = (d[i] + d[i - 1]) / m;
        }
        for i in (0..n - 1).rev() {
            d[i] -= c[i] * d[i + 1];
        }
        z.copy_from_slice(&d);
        true
    }

    /// A 1D convection–diffusion operator: the Laplacian (shifted) plus a
    /// skew part `c (v_{i+1} − v_{i−1}) / 2`, not symmetric.
    fn convection(v: &[f64], out: &mut [f64], c: f64) {
        laplacian(v, out, 0.1);
        let n = v.len();
        for i in 0..n {
            let left = if i > 0 { v[i - 1] } else { 0.0 };
            let right = if i + 1 < n { v[i + 1] } else { 0.0 };
            out[i] += 0.5 * c * (right - left);
        }
    }

    /// Requirement: GMRES solves a non-symmetric system (where CG does not
    /// apply) to its tolerance, in at most `n` iterations unpreconditioned and
    /// in a few with the symmetric part's exact solve as the preconditioner
    /// (the midpoint rule's use: the factor of the tangent's symmetric part).
    #[test]
    fn gmres_solves_a_non_symmetric_system_with_the_symmetric_parts_factor() {
        let n = 40;
        let c = 0.3;
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin() + 0.1).collect();
        let symmetric_solve = |z: &mut [f64]| laplacian_solve(z, 0.1);
        let mut ws = GmresWorkspace::default();
        let mut kx = vec![0.0; n];
        let mut plain = 0;
        for (precondition, limit) in [(false, n), (true, n)] {
            let its = match precondition {
                false => gmres(&mut ws, &b, 1e-11, limit, |v, o| convection(v, o, c), |_| true),
                true => gmres(&mut ws, &b, 1e-11, limit, |v, o| convection(v, o, c), symmetric_solve),
            }
            .unwrap();
            convection(&ws.x, &mut kx, c);
            let err = kx.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt() / dot(&b, &b).sqrt();
            assert!(err <= 1e-10, "preconditioned {precondition}: relative residual {err:.2e} in {its} iterations");
            eprintln!("preconditioned {precondition}: {its} iterations, {err:.2e}");
            if precondition {
                assert!(its * 2 <= plain, "{its} iterations with the symmetric part against {plain} without");
            }
            plain = its;
        }
        assert!(matches!(
            gmres(&mut ws, &b, 1e-14, 3, |v, o| convection(v, o, c), |_| true),
            Err(KrylovFailure::MaxIterations { .. })
        ));
        assert_eq!(ws.iterations, 3);
    }
}
