//! Finite-strain J2 plasticity: Hencky (logarithmic) elasticity, multiplicative
//! split `F = Fe Fp`, isochoric plastic flow, exponential-map return.
//!
//! Source: J. C. Simo, CMAME 99 (1992) 61–112; E. A. de Souza Neto, D. Perić,
//! D. R. J. Owen, *Computational Methods for Plasticity* (Wiley 2008), §14.4,
//! Boxes 14.3–14.5. The theory is written out in `docs/theory.md`.
//!
//! State at a point: `Cp⁻¹ = Fp⁻¹ Fp⁻ᵀ` (symmetric, `det = 1`) and `ε̄p`.
//!
//! Update for a given `F` (all in the principal frame of the trial elastic left
//! Cauchy–Green tensor):
//! 1. `be_tr = F Cp⁻¹ Fᵀ = Σ x_A n_A ⊗ n_A`, trial log strains `ε_A = ½ ln x_A`;
//! 2. Kirchhoff trial stress `τ_A = K tr ε + s_A`, `s = 2μ dev ε`, `q = √(3/2) |s|`;
//! 3. if `q > σ_y(ε̄p_n)`, solve `q − 3μ Δγ − σ_y(ε̄p_n + Δγ) = 0` (bracketed Newton),
//!    scale `s ← β s`, `β = 1 − 3μ Δγ / q`, `ε̄p ← ε̄p_n + Δγ`;
//! 4. `be = Σ exp(2 ε^e_A) n_A ⊗ n_A` with `ε^e = tr ε / 3 + β dev ε`,
//!    `Cp⁻¹ ← F⁻¹ be F⁻ᵀ`, `P = τ F⁻ᵀ`.
//!
//! Consistent tangent `A = ∂P/∂F`: `τ(be_tr)` is an isotropic tensor function with
//! principal values `y_A(x)`; its derivative is
//! `dτ = Σ_AB (∂y_A/∂x_B) (n_B · dbe · n_B) n_A⊗n_A + Σ_{A≠B} θ_AB (n_A · dbe · n_B) n_A⊗n_B`,
//! `∂y_A/∂x_B = D_AB / (2 x_B)` with the principal consistent modulus
//! `D = K 1⊗1 + 2μβ I_dev + 6μ² (Δγ/q − 1/(3μ + H)) N⊗N` (plastic; `N = s/|s|`), and
//! `θ_AB = (y_A − y_B)/(x_A − x_B) = 2μβ (ε_A − ε_B)/(x_A − x_B)`, evaluated stably
//! (it tends to `2μβ / (2 x_B)` for repeated eigenvalues). Then
//! `dbe = dF Cp⁻¹ Fᵀ + F Cp⁻¹ dFᵀ` and `dP = dτ F⁻ᵀ − τ F⁻ᵀ dFᵀ F⁻ᵀ`. The update derives
//! from an incremental potential, so `A` has major symmetry (tested).

use nalgebra::{Matrix3, Vector3};

use super::hardening::Hardening;
use super::{IsotropicElastic, Material, MaterialFailure, Response};

/// History at one material point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct J2State {
    /// Inverse plastic right Cauchy–Green tensor `Cp⁻¹`.
    pub cp_inv: Matrix3<f64>,
    /// Equivalent plastic strain `ε̄p`.
    pub eqps: f64,
}

impl Default for J2State {
    fn default() -> Self {
        J2State { cp_inv: Matrix3::identity(), eqps: 0.0 }
    }
}

/// Finite-strain J2 elastoplasticity with Hencky elasticity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct J2Hencky {
    pub elastic: IsotropicElastic,
    pub hardening: Hardening,
}

/// Tolerance of the scalar return map, relative to the flow stress.
const RETURN_TOL: f64 = 1e-13;

/// Iterations the scalar return map may take. Newton converges in a few; the
/// bisection that guards it halves a bracket `[0, q_tr / 3μ]`, and with a
/// steep Ludwik law (small n, large k: the slope `k n ε̄pⁿ⁻¹` is unbounded at
/// first yield) the root can lie at Δγ ≈ 1e-60, some 200 halvings down, before
/// the last digits. 2000 halvings reach below the smallest double, so the limit
/// only stops a map that has no root.
const RETURN_MAX_ITERATIONS: usize = 2000;

impl Material for J2Hencky {
    type State = J2State;
    const STATE_VALUES: usize = 10;

    fn update(
        &self,
        f: &Matrix3<f64>,
        committed: &J2State,
        want_tangent: bool,
    ) -> Result<Response<J2State>, MaterialFailure> {
        self.update(f, committed, want_tangent)
    }

    fn has_midpoint_rule(&self) -> bool {
        true
    }

    fn update_midpoint(
        &self,
        f: &Matrix3<f64>,
        f_committed: &Matrix3<f64>,
        committed: &J2State,
        want_tangent: bool,
    ) -> Result<Response<J2State>, MaterialFailure> {
        self.update_midpoint(f, f_committed, committed, want_tangent)
    }

    fn update_midpoint_exact(
        &self,
        f: &Matrix3<f64>,
        f_committed: &Matrix3<f64>,
        committed: &J2State,
    ) -> Result<Response<J2State>, MaterialFailure> {
        self.update_midpoint_exact(f, f_committed, committed)
    }

    /// The update derives from an incremental potential: `A` is major-symmetric.
    fn has_symmetric_tangent(&self) -> bool {
        true
    }

    /// Hencky elasticity and J2 flow depend on `F` through invariants of the
    /// elastic left stretch and the Kirchhoff stress only.
    fn is_isotropic(&self) -> bool {
        true
    }

    fn mirror_state(state: &J2State, p: &[usize; 3]) -> J2State {
        J2State { cp_inv: super::permute_tensor(&state.cp_inv, p), eqps: state.eqps }
    }

    fn equivalent_plastic_strain(state: &J2State) -> f64 {
        state.eqps
    }

    /// `Cp⁻¹` column-major, then `ε̄p`.
    fn state_values(state: &J2State, out: &mut Vec<f64>) {
        out.extend(state.cp_inv.iter().cloned().chain([state.eqps]));
    }

    fn state_from_values(v: &[f64]) -> J2State {
        J2State { cp_inv: Matrix3::from_column_slice(&v[..9]), eqps: v[9] }
    }

    fn young_modulus(&self) -> f64 {
        let (lambda, mu) = (self.elastic.lambda, self.elastic.mu);
        mu * (3.0 * lambda + 2.0 * mu) / (lambda + mu)
    }

    fn initial_yield(&self) -> f64 {
        self.hardening.initial_yield()
    }
}

impl J2Hencky {
    /// The update of one point (see the module documentation); also
    /// [`Material::update`].
    pub fn update(
        &self,
        f: &Matrix3<f64>,
        state: &J2State,
        want_tangent: bool,
    ) -> Result<Response<J2State>, MaterialFailure> {
        let (j, x, q_frame) = trial_frame(f, state)?;
        let mu = self.elastic.mu;
        let kappa = self.elastic.bulk();
        let eps: Vector3<f64> = x.map(|v| 0.5 * v.ln());
        let tr = eps.sum();
        let dev = eps.add_scalar(-tr / 3.0);
        let s_tr = dev * (2.0 * mu);
        let norm = s_tr.norm();
        let q_tr = (1.5f64).sqrt() * norm;
        let sy = self.hardening.flow_stress(state.eqps);

        let (dgamma, plastic) =
            if q_tr - sy > RETURN_TOL * sy { (self.return_map(q_tr, state.eqps)?, true) } else { (0.0, false) };
        let beta = if plastic { 1.0 - 3.0 * mu * dgamma / q_tr } else { 1.0 };
        let tau_p: Vector3<f64> = s_tr * beta + Vector3::repeat(kappa * tr);
        let eps_e: Vector3<f64> = dev * beta + Vector3::repeat(tr / 3.0);

        let tau = q_frame * Matrix3::from_diagonal(&tau_p) * q_frame.transpose();
        let be = q_frame * Matrix3::from_diagonal(&eps_e.map(|e| (2.0 * e).exp())) * q_frame.transpose();
        let f_inv = f.try_inverse().ok_or(MaterialFailure::NonPositiveJ { j })?;
        let f_inv_t = f_inv.transpose();
        let cp_inv = symmetrize(&(f_inv * be * f_inv_t));
        let p = tau * f_inv_t;
        let new_state = J2State { cp_inv, eqps: state.eqps + dgamma };

        let mut tangent = [[0.0; 9]; 9];
        if want_tangent {
            // Principal consistent modulus D (3×3).
            let mut d = Matrix3::from_element(kappa - 2.0 * mu * beta / 3.0);
            for a in 0..3 {
                d[(a, a)] += 2.0 * mu * beta;
            }
            if plastic {
                let h = self.hardening.slope(state.eqps + dgamma);
                let n_hat = s_tr / norm;
                let c = 6.0 * mu * mu * (dgamma / q_tr - 1.0 / (3.0 * mu + h));
                d += n_hat * n_hat.transpose() * c;
            }
            let mut dy_dx = Matrix3::zeros();
            for a in 0..3 {
                for b in 0..3 {
                    dy_dx[(a, b)] = d[(a, b)] / (2.0 * x[b]);
                }
            }
            // θ_AB for A > B only: the loop below reads the lower triangle.
            let mut theta = Matrix3::zeros();
            for a in 1..3 {
                for b in 0..a {
                    theta[(a, b)] = 2.0 * mu * beta * log_quotient(x[a], x[b]);
                }
            }
            // Column by column ([`Frame::fill_tangent`]): in the principal frame,
            // dτ' is diagonal from D and off-diagonal from θ.
            let frame = Frame { f, cp_inv: &state.cp_inv, q: &q_frame, f_inv_t: &f_inv_t, p: &p };
            frame.fill_tangent(&mut tangent, |a, b, _, _| {
                let mut dyp = Matrix3::zeros();
                for r in 0..3 {
                    dyp[(r, r)] = (0..3).map(|c| dy_dx[(r, c)] * 2.0 * a[c] * b[c]).sum();
                    for c in 0..r {
                        let v = theta[(r, c)] * (a[r] * b[c] + b[r] * a[c]);
                        dyp[(r, c)] = v;
                        dyp[(c, r)] = v;
                    }
                }
                dyp
            });
        }
        Ok(Response {
            first_piola: p,
            kirchhoff: tau,
            tangent,
            state: new_state,
            plastic,
            equivalent_stress: beta * q_tr,
        })
    }

    /// The update of one point with the flow direction of the step's midpoint
    /// (the generalised midpoint rule with α = ½, consistency at the end):
    /// `s = s_tr − √6 μ Δε̄p n`, `n ∥ s_a + s_tr`, where `s_a` is the deviatoric
    /// Kirchhoff stress where the flow starts within the step (the committed
    /// one, rotated with the step's relative rotation, or the point on the
    /// straight way from it to the trial stress where that leaves the yield
    /// surface, if it does so within the step: from inside, or from the surface
    /// after turning inward); `fc` is the step's
    /// committed deformation gradient. docs/theory.md §6, "The midpoint flow
    /// rule", derives it.
    ///
    /// Tangent (symmetric approximation): in the frame of `be_tr`,
    /// `dτ = K tr(dε) I + 2μ(1 − a) dev dε + (2μ a − c)(n : dε) n` with
    /// `a = √6 μ Δε̄p / |s_a + s_tr|`, `c = 2√6 μ² (s:n) / ((2/3) σ_y H + √6 μ (s:n))`
    /// (the consistent one has `n ⊗ v`, `v` close to `s`, where this has `n ⊗ n`).
    pub fn update_midpoint(
        &self,
        f: &Matrix3<f64>,
        fc: &Matrix3<f64>,
        state: &J2State,
        want_tangent: bool,
    ) -> Result<Response<J2State>, MaterialFailure> {
        self.midpoint(f, fc, state, want_tangent, false)
    }

    /// [`Self::update_midpoint`] with the update's exact derivative as its
    /// tangent (the committed stress's rotation with the step included):
    ///
    /// `dτ = K tr(dε) I + ds_tr − √6 μ (dΔε̄p n + Δε̄p dn)` with `ds_tr = 2μ dev dε`,
    /// `dn = (I − n ⊗ n) dm / |m|`, `m = s_a + s_tr`, and `dΔε̄p` from the
    /// consistency `N : ds = √(2/3) H dΔε̄p` (`N = s / |s|`):
    /// `dΔε̄p = (N : ds_tr − √6 μ Δε̄p N : dn) / (√(2/3) H + √6 μ N : n)`. The start
    /// of flow `s_a` moves with the step's rotation (`s_n = R s_n0 Rᵀ`), and,
    /// where the flow starts within the step, with `s_tr` along the yield
    /// surface. Not major-symmetric: `n` depends on `s_tr` while the update
    /// returns along `n`, not along `s`.
    pub fn update_midpoint_exact(
        &self,
        f: &Matrix3<f64>,
        fc: &Matrix3<f64>,
        state: &J2State,
    ) -> Result<Response<J2State>, MaterialFailure> {
        self.midpoint(f, fc, state, true, true)
    }

    fn midpoint(
        &self,
        f: &Matrix3<f64>,
        fc: &Matrix3<f64>,
        state: &J2State,
        want_tangent: bool,
        exact: bool,
    ) -> Result<Response<J2State>, MaterialFailure> {
        let (j, x, q_frame) = trial_frame(f, state)?;
        let mu = self.elastic.mu;
        let kappa = self.elastic.bulk();
        // Backward Euler's test of the trial state, with its operations (so the
        // same points flow): an elastic step is backward Euler's update.
        let eps: Vector3<f64> = x.map(|v| 0.5 * v.ln());
        let q_trial = (1.5f64).sqrt() * (eps.add_scalar(-eps.sum() / 3.0) * (2.0 * mu)).norm();
        let sy_n = self.hardening.flow_stress(state.eqps);
        if q_trial - sy_n <= RETURN_TOL * sy_n {
            return self.update(f, state, want_tangent);
        }
        let eps_tr = q_frame * Matrix3::from_diagonal(&eps) * q_frame.transpose();
        let log_strain = |b: &Matrix3<f64>| {
            let (x, q) = super::eigen3::symmetric_eigen(b);
            q * Matrix3::from_diagonal(&x.map(|v| 0.5 * v.ln())) * q.transpose()
        };
        let tr = eps_tr.trace();
        let s_tr = deviator(&eps_tr) * (2.0 * mu);
        let s_n0 = deviator(&log_strain(&symmetrize(&(fc * state.cp_inv * fc.transpose())))) * (2.0 * mu);
        let fc_inv = fc.try_inverse().ok_or(MaterialFailure::NonPositiveJ { j })?;
        let frel = f * fc_inv;
        let (lc, vc) = super::eigen3::symmetric_eigen(&symmetrize(&(frel.transpose() * frel)));
        let u_inv = vc * Matrix3::from_diagonal(&lc.map(|v| 1.0 / v.sqrt())) * vc.transpose();
        let rot = frel * u_inv;
        let s_n = rot * s_n0 * rot.transpose();
        let radius = (2.0f64 / 3.0).sqrt() * sy_n;
        let dot = |a: &Matrix3<f64>, b: &Matrix3<f64>| a.component_mul(b).sum();
        let d = s_tr - s_n;
        // `entry`: the fraction β of the way from s_n to s_tr where the chord
        // leaves the yield surface, the larger root of |s_n + β d| = radius, if
        // the flow starts within the step: from an elastic s_n, and from an s_n
        // on the surface whose chord first turns inward (s_n : d < 0), which
        // unloads elastically before it flows again. The larger root falls to 0
        // as s_n : d rises to 0, so the start of flow moves continuously with
        // the trial stress, also across the surface (a test on |s_n| alone
        // would decide on the round-off of a committed plastic point's norm).
        let (a, b, c) = (dot(&d, &d), dot(&s_n, &d), dot(&s_n, &s_n) - radius * radius);
        let disc = b * b - a * c;
        let beta = if disc > 0.0 { ((-b + disc.sqrt()) / a).clamp(0.0, 1.0) } else { 0.0 };
        let (s_start, entry) = match beta > 0.0 {
            true => (s_n + d * beta, Some(beta)),
            false => (s_n, None),
        };
        let m = s_start + s_tr;
        if m.norm() <= 1e-12 * s_tr.norm() {
            return self.update(f, state, want_tangent);
        }
        let n = m / m.norm();
        let (at, tt) = (dot(&s_tr, &n), dot(&s_tr, &s_tr));
        let r6 = 6.0f64.sqrt();
        let c23 = (2.0f64 / 3.0).sqrt();
        let eqps = state.eqps;
        let g = |de: f64| {
            let norm = (tt - 2.0 * r6 * mu * de * at + 6.0 * mu * mu * de * de).max(0.0).sqrt();
            (norm - c23 * self.hardening.flow_stress(eqps + de), norm)
        };
        // |s_tr − √6 μ Δε̄p n| falls to its least at `hi`, the part of s_tr
        // normal to n; where even that lies outside the yield surface (a trial
        // stress far outside it and turned far from the start of flow) there is
        // no root, and the step is left to backward Euler.
        let (mut lo, mut hi) = (0.0, at / (r6 * mu));
        if hi <= 0.0 || g(hi).0 > 0.0 {
            return self.update(f, state, want_tangent);
        }
        let mut de = 0.0;
        for _ in 0..RETURN_MAX_ITERATIONS {
            let (res, norm) = g(de);
            if res.abs() <= RETURN_TOL * radius {
                break;
            }
            if res > 0.0 {
                lo = de;
            } else {
                hi = de;
            }
            let slope = (-r6 * mu * at + 6.0 * mu * mu * de) / norm.max(1e-300) - c23 * self.hardening.slope(eqps + de);
            let mut next = de - res / slope;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if next == de {
                break;
            }
            de = next;
        }
        let s_new = s_tr - n * (r6 * mu * de);
        let eps_e = Matrix3::identity() * (tr / 3.0) + s_new / (2.0 * mu);
        let tau = Matrix3::identity() * (kappa * tr) + s_new;
        let (xe, qe) = super::eigen3::symmetric_eigen(&eps_e);
        let be = qe * Matrix3::from_diagonal(&xe.map(|e| (2.0 * e).exp())) * qe.transpose();
        let f_inv = f.try_inverse().ok_or(MaterialFailure::NonPositiveJ { j })?;
        let f_inv_t = f_inv.transpose();
        let cp_inv = symmetrize(&(f_inv * be * f_inv_t));
        let p = tau * f_inv_t;
        let mut tangent = [[0.0; 9]; 9];
        if want_tangent && !exact {
            let a_coef = r6 * mu * de / m.norm();
            let sn = dot(&s_new, &n);
            let h = self.hardening.slope(eqps + de);
            let sy = self.hardening.flow_stress(eqps + de);
            let c_coef = 2.0 * r6 * mu * mu * sn / (2.0 / 3.0 * sy * h + r6 * mu * sn);
            let n_p = q_frame.transpose() * n * q_frame;
            let l = log_derivative(&x);
            let frame = Frame { f, cp_inv: &state.cp_inv, q: &q_frame, f_inv_t: &f_inv_t, p: &p };
            frame.fill_tangent(&mut tangent, |a, b, _, _| {
                let de_p = log_strain_change(&l, a, b);
                let trd = de_p.trace();
                let dev_d = de_p - Matrix3::identity() * (trd / 3.0);
                let nd = dot(&n_p, &de_p);
                Matrix3::identity() * (kappa * trd)
                    + dev_d * (2.0 * mu * (1.0 - a_coef))
                    + n_p * ((2.0 * mu * a_coef - c_coef) * nd)
            });
            // τ is not coaxial with be_tr, so that operator has a small skew part;
            // the solver takes one triangle of the tangent: its symmetric part.
            for r in 0..9 {
                for c in 0..r {
                    let v = 0.5 * (tangent[r][c] + tangent[c][r]);
                    tangent[r][c] = v;
                    tangent[c][r] = v;
                }
            }
        }
        if want_tangent && exact {
            // Everything in the frame of be_tr (primes dropped in the comments).
            let to_frame = |t: &Matrix3<f64>| q_frame.transpose() * t * q_frame;
            let (n_p, start_p, d_p) = (to_frame(&n), to_frame(&s_start), to_frame(&d));
            let s_p = to_frame(&s_new);
            let big_n = s_p / s_p.norm();
            let m_norm = m.norm();
            let sd = dot(&start_p, &d_p);
            let h = self.hardening.slope(eqps + de);
            let denominator = c23 * h + r6 * mu * dot(&big_n, &n_p);
            // The rotated committed stress s_n = R s_n0 Rᵀ changes with F through
            // the rotation of the step, frel = F Fc⁻¹ = R U: Rᵀ dR = Ω with
            // Ω U + U Ω = Rᵀ dfrel − dfrelᵀ R, solved in U's eigenbasis.
            let u_sqrt = lc.map(f64::sqrt);
            let rot_s_n0 = rot * s_n0;
            let ds_n = |k: usize, column: usize| {
                let dfrel = Vector3::from_fn(|i, _| if i == k { 1.0 } else { 0.0 }) * fc_inv.row(column);
                let skew = vc.transpose() * (rot.transpose() * dfrel - dfrel.transpose() * rot) * vc;
                let omega = vc * Matrix3::from_fn(|i, j| skew[(i, j)] / (u_sqrt[i] + u_sqrt[j])) * vc.transpose();
                let r_omega = rot * omega;
                to_frame(&(r_omega * s_n0 * rot.transpose() + rot_s_n0 * r_omega.transpose()))
            };
            let l = log_derivative(&x);
            let frame = Frame { f, cp_inv: &state.cp_inv, q: &q_frame, f_inv_t: &f_inv_t, p: &p };
            frame.fill_tangent(&mut tangent, |a, b, k, column| {
                let de_p = log_strain_change(&l, a, b);
                let trd = de_p.trace();
                let ds_tr = (de_p - Matrix3::identity() * (trd / 3.0)) * (2.0 * mu);
                // ds_a: the start of flow moves with s_n, and where it starts
                // within the step (s_a = s_n + β d on the yield surface) with
                // s_tr and β too.
                let ds_a = match entry {
                    None => ds_n(k, column),
                    Some(beta) => {
                        let z = ds_n(k, column) * (1.0 - beta) + ds_tr * beta;
                        z - d_p * (dot(&start_p, &z) / sd)
                    }
                };
                // n = m / |m|, m = s_a + s_tr; consistency |s| = √(2/3) σ_y
                // gives dΔε̄p; then ds = ds_tr − √6 μ (dΔε̄p n + Δε̄p dn).
                let dm = ds_a + ds_tr;
                let dn = (dm - n_p * dot(&n_p, &dm)) / m_norm;
                let dde = (dot(&big_n, &ds_tr) - r6 * mu * de * dot(&big_n, &dn)) / denominator;
                Matrix3::identity() * (kappa * trd) + ds_tr - (n_p * dde + dn * de) * (r6 * mu)
            });
        }
        Ok(Response {
            first_piola: p,
            kirchhoff: tau,
            tangent,
            state: J2State { cp_inv, eqps: eqps + de },
            plastic: true,
            equivalent_stress: (1.5f64).sqrt() * s_new.norm(),
        })
    }

    /// Solve `r(Δγ) = q_tr − 3μ Δγ − σ_y(ε̄p_n + Δγ) = 0` on the bracket
    /// `[0, q_tr / 3μ]` (r(0) > 0 > r(q_tr/3μ) for non-softening laws): Newton steps,
    /// replaced by bisection whenever they leave the bracket.
    fn return_map(&self, q_tr: f64, eqps_n: f64) -> Result<f64, MaterialFailure> {
        let mu = self.elastic.mu;
        let r = |dg: f64| q_tr - 3.0 * mu * dg - self.hardening.flow_stress(eqps_n + dg);
        let (mut lo, mut hi) = (0.0, q_tr / (3.0 * mu));
        let scale = self.hardening.flow_stress(eqps_n);
        let mut dg = 0.0;
        let mut res = r(dg);
        for it in 0..RETURN_MAX_ITERATIONS {
            if res.abs() <= RETURN_TOL * scale && it > 0 {
                return Ok(dg);
            }
            if res > 0.0 {
                lo = dg;
            } else {
                hi = dg;
            }
            let slope = 3.0 * mu + self.hardening.slope(eqps_n + dg);
            let mut next = dg + res / slope;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if next == dg {
                return Ok(dg);
            }
            dg = next;
            res = r(dg);
        }
        Err(MaterialFailure::ReturnMap { residual: res, iterations: RETURN_MAX_ITERATIONS })
    }
}

/// `J = det F`, and the eigenvalues and eigenvectors (columns) of the trial
/// `be_tr = F Cp⁻¹ Fᵀ`: what both updates start from. A non-positive `J` or
/// eigenvalue is an inverted point.
#[inline(always)]
fn trial_frame(f: &Matrix3<f64>, state: &J2State) -> Result<(f64, Vector3<f64>, Matrix3<f64>), MaterialFailure> {
    let j = f.determinant();
    if j.is_nan() || j <= 0.0 {
        return Err(MaterialFailure::NonPositiveJ { j });
    }
    let be_tr = symmetrize(&(f * state.cp_inv * f.transpose()));
    let (x, q_frame) = super::eigen3::symmetric_eigen(&be_tr);
    if x.iter().any(|&v| v.is_nan() || v <= 0.0) {
        return Err(MaterialFailure::NonPositiveJ { j });
    }
    Ok((j, x, q_frame))
}

/// What both updates' tangents share: the deformation `f`, the committed
/// `Cp⁻¹`, the eigenvectors `q` of `be_tr` (columns), `F⁻ᵀ` and `P`.
struct Frame<'a> {
    f: &'a Matrix3<f64>,
    cp_inv: &'a Matrix3<f64>,
    q: &'a Matrix3<f64>,
    f_inv_t: &'a Matrix3<f64>,
    p: &'a Matrix3<f64>,
}

impl Frame<'_> {
    /// `A = ∂P/∂F` column by column from `dtau(a, b)`, the Kirchhoff stress's
    /// change in the frame of `be_tr` for the frame's `dbe = a bᵀ + b aᵀ`. Each
    /// `dF = e_k ⊗ e_l` is of rank one: `dbe = e_k ⊗ m_l + m_l ⊗ e_k` with `m_l`
    /// the l-th row of `M = Cp⁻¹ Fᵀ`, so in the frame `a = Qᵀ e_k` (row k of
    /// `Q`) and `b = Qᵀ m_l` (row l of `M Q`). Then `dτ F⁻ᵀ = Q dτ' (Qᵀ F⁻ᵀ)`,
    /// and since `τ F⁻ᵀ = P`, `τ d(F⁻ᵀ) = −(P e_l) ⊗ (e_kᵀ F⁻ᵀ)`.
    #[inline(always)]
    fn fill_tangent(
        &self,
        tangent: &mut [[f64; 9]; 9],
        dtau: impl Fn(&[f64; 3], &[f64; 3], usize, usize) -> Matrix3<f64>,
    ) {
        let (q, f_inv_t, p) = (self.q, self.f_inv_t, self.p);
        let mq = self.cp_inv * self.f.transpose() * q;
        let g = q.transpose() * f_inv_t;
        for k in 0..3 {
            let a = [q[(k, 0)], q[(k, 1)], q[(k, 2)]];
            for l in 0..3 {
                let b = [mq[(l, 0)], mq[(l, 1)], mq[(l, 2)]];
                let dp = q * (dtau(&a, &b, k, l) * g);
                for i in 0..3 {
                    for jj in 0..3 {
                        tangent[3 * i + jj][3 * k + l] = dp[(i, jj)] - p[(i, l)] * f_inv_t[(k, jj)];
                    }
                }
            }
        }
    }
}

/// The log's derivative in the frame of `be_tr` (eigenvalues `x`), for the
/// midpoint rule's tangents: `dε_rc = L_rc dbe_rc` (Daleckii–Krein: `1/(2x_r)` on
/// the diagonal, [`log_quotient`] off it).
fn log_derivative(x: &Vector3<f64>) -> Matrix3<f64> {
    let mut l = Matrix3::zeros();
    for r in 0..3 {
        l[(r, r)] = 0.5 / x[r];
        for c in 0..r {
            let v = log_quotient(x[r], x[c]);
            l[(r, c)] = v;
            l[(c, r)] = v;
        }
    }
    l
}

/// The log strain's change in the frame of `be_tr` for the frame's
/// `dbe = a bᵀ + b aᵀ` ([`Frame::fill_tangent`]), `l` from [`log_derivative`].
#[inline(always)]
fn log_strain_change(l: &Matrix3<f64>, a: &[f64; 3], b: &[f64; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| l[(r, c)] * (a[r] * b[c] + b[r] * a[c]))
}

/// `(ln x_a − ln x_b) / (2 (x_a − x_b))`, stable as `x_a → x_b` (limit `1 / (2 x_b)`).
fn log_quotient(xa: f64, xb: f64) -> f64 {
    let t = (xa - xb) / xb;
    if t.abs() < 1e-4 {
        0.5 / xb * (1.0 - t / 2.0 + t * t / 3.0 - t * t * t / 4.0)
    } else {
        0.5 * (xa.ln() - xb.ln()) / (xa - xb)
    }
}

fn symmetrize(m: &Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}

/// The deviator `dev s = s − (tr s / 3) I`.
pub fn deviator(s: &Matrix3<f64>) -> Matrix3<f64> {
    s - Matrix3::identity() * (s.trace() / 3.0)
}

/// von Mises equivalent of a stress tensor: `√(3/2) |dev σ|`.
pub fn von_mises(s: &Matrix3<f64>) -> f64 {
    (1.5 * deviator(s).norm_squared()).sqrt()
}
