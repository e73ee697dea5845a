//! Total-Lagrangian finite-strain element kernel, plain or with mean dilatation.
//!
//! Deformation gradient at a quadrature point: `F = I + Σ_a u_a ⊗ ∇₀N_a`.
//!
//! **Plain** (`Element::Standard`): `R_ai = Σ_q w_q (P_q ∇₀N_a)_i`,
//! `K_ai,bk = Σ_q w_q Σ_JL A_iJkL ∂_J N_a ∂_L N_b`.
//!
//! **Mean dilatation** (`Element::MeanDilatation`, the default): the volume change is
//! taken constant per cell, `θ = Σ_q w_q J_q / V₀` (the cell's current over reference
//! volume), and the material sees `F̄_q = (θ / J_q)^{1/3} F_q`. This is the three-field
//! Hu–Washizu element of Simo, Taylor & Pister (CMAME 51, 1985) with piecewise-constant
//! dilatation and pressure condensed out. The internal force is the exact gradient of
//! `Π = Σ_q w_q W(F̄_q(u))`, so the element tangent is symmetric whenever the
//! material tangent is:
//!
//! `δF̄ = α (δF − (F⁻ᵀ:δF / 3) F) + (δθ / 3θ) F̄`, `α = (θ/J)^{1/3}`,
//! `δθ = Σ_r w_r J_r F_r⁻ᵀ:δF_r / V₀`, hence `R_ai = Σ_q w_q (S_q ∇₀N_a)_i` with
//! `S_q = α_q P̄_q − (π_q/3) F_q⁻ᵀ + (Π' J_q / (3 θ V₀)) F_q⁻ᵀ`,
//! `π_q = P̄_q : F̄_q`, `Π' = Σ_q w_q π_q`.
//! The tangent is the directional derivative of `S_q` along each local DOF
//! (written out in [`cell_kernel`]), with `dP̄ = Ā : dF̄`.

use nalgebra::Matrix3;

use crate::material::{FlowRule, J2Hencky, J2State, Material, MaterialFailure};

use super::assembly::Local;
use super::geometry::Geometry;
use crate::mesh::element::MAX_NODES;

/// Element technology.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Element {
    /// Full integration of the displacement element (locks mildly under isochoric flow).
    Standard,
    /// Element-wise mean dilatation (three-field, condensed): locking-free, symmetric.
    MeanDilatation,
}

/// Per-point output besides the state (for fields and checks).
#[derive(Debug, Clone, Copy, Default)]
pub struct PointOutput {
    /// Cauchy stress σ = τ / J̄ (MPa).
    pub cauchy: Matrix3<f64>,
    /// Volume ratio used by the material (J̄ = θ for mean dilatation).
    pub j: f64,
}

/// One material point's buffers: committed state (read), trial state and output
/// (written), for a material with point state `S`; and the point's deformation
/// gradient (`F̄` for mean dilatation) at the committed state and at the last
/// update, the chord's ends of the return map's sub-steps
/// ([`CellModel::substeps`]) or the midpoint rule's step ([`CellModel::flow`];
/// written only then, [`CellModel::keeps_gradients`], so that backward Euler's
/// assembly does not store them).
#[derive(Debug, Clone, Copy)]
pub struct MaterialPoint<S = J2State> {
    pub committed: S,
    pub trial: S,
    pub output: PointOutput,
    pub f_committed: Matrix3<f64>,
    pub f_trial: Matrix3<f64>,
}

impl<S: Default> Default for MaterialPoint<S> {
    fn default() -> Self {
        MaterialPoint {
            committed: S::default(),
            trial: S::default(),
            output: PointOutput::default(),
            f_committed: Matrix3::identity(),
            f_trial: Matrix3::identity(),
        }
    }
}

/// The material update of `point` to the deformation gradient `f`: with the
/// midpoint rule (`flow`, from the point's committed gradient), or by backward
/// Euler with `n` sub-steps of the return map where the step is plastic.
///
/// Backward Euler over the whole step takes the flow direction at its end;
/// its error is of first order in the step (docs/verification.md, "Step
/// accuracy"). With `n > 1`, where the single update is plastic, the state and
/// stress come from `n` backward-Euler updates along the chord
/// `F_i = F_c + (i/n)(f − F_c)` from the committed gradient `F_c`, each from
/// the state of the one before, which follows the flow direction as it turns
/// within the step. The tangent stays that of the single update: consistent
/// for backward Euler over the step, symmetric, and close to the sub-stepped
/// update's derivative (the last sub-step's own tangent ignores that the
/// earlier sub-steps' flow depends on `f`, and costs Newton far more
/// iterations). Where the single update is elastic, so is every sub-step and
/// the result is the same, so the residual has no jump where a point starts
/// to flow. Inlined into the kernel, so that backward Euler's path is the
/// single update it was before the sub-steps (no copy of the response).
#[inline(always)]
pub fn update_point<M: Material>(
    material: &M,
    f: &Matrix3<f64>,
    point: &MaterialPoint<M::State>,
    want_tangent: bool,
    n: usize,
    (flow, exact): (FlowRule, bool),
) -> Result<crate::material::Response<M::State>, MaterialFailure> {
    if flow == FlowRule::Midpoint {
        return match want_tangent && exact {
            true => material.update_midpoint_exact(f, &point.f_committed, &point.committed),
            false => material.update_midpoint(f, &point.f_committed, &point.committed, want_tangent),
        };
    }
    let whole = material.update(f, &point.committed, want_tangent)?;
    if n <= 1 || !whole.plastic {
        return Ok(whole);
    }
    let fc = point.f_committed;
    let mut state = point.committed;
    let mut last = whole;
    for i in 1..=n {
        let fi = fc + (f - fc) * (i as f64 / n as f64);
        last = material.update(&fi, &state, false)?;
        state = last.state;
    }
    if want_tangent {
        last.tangent = whole.tangent;
    }
    Ok(last)
}

#[inline(always)]
fn contract(a: &[[f64; 9]; 9], m: &Matrix3<f64>) -> Matrix3<f64> {
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            let row = &a[3 * i + j];
            let mut s = 0.0;
            for k in 0..3 {
                for l in 0..3 {
                    s += row[3 * k + l] * m[(k, l)];
                }
            }
            r[(i, j)] = s;
        }
    }
    r
}

#[inline(always)]
fn dot(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    a.component_mul(b).sum()
}

/// What an element kernel needs besides the cell's own data.
pub struct CellModel<'a, M = J2Hencky> {
    pub geometry: &'a Geometry,
    pub material: &'a M,
    pub element: Element,
    /// The instruction set the kernel runs ([`Isa::best`] from [`CellModel::new`]).
    pub isa: Isa,
    /// Sub-steps of the return map where a point flows ([`update_point`]; 1:
    /// backward Euler over the whole step).
    pub substeps: usize,
    /// The flow rule of a step ([`update_point`]).
    pub flow: FlowRule,
    /// With the midpoint rule: the update's exact (not major-symmetric)
    /// tangent ([`Material::update_midpoint_exact`]) instead of its symmetric
    /// approximation.
    pub exact_tangent: bool,
}

impl<'a, M> CellModel<'a, M> {
    /// The model of `element` cells of `geometry` and `material`, run on the
    /// fastest instruction set this processor has.
    pub fn new(geometry: &'a Geometry, material: &'a M, element: Element) -> Self {
        CellModel {
            geometry,
            material,
            element,
            isa: Isa::best(),
            substeps: 1,
            flow: FlowRule::BackwardEuler,
            exact_tangent: false,
        }
    }

    /// Whether the points' tangents are the midpoint rule's exact ones.
    pub fn exact_midpoint_tangent(&self) -> bool {
        self.flow == FlowRule::Midpoint && self.exact_tangent
    }

    /// Whether the points keep their deformation gradients (the start of a
    /// step's sub-step chord, or the midpoint rule's committed gradient).
    pub fn keeps_gradients(&self) -> bool {
        self.substeps > 1 || self.flow == FlowRule::Midpoint
    }
}

impl<M> Clone for CellModel<'_, M> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<M> Copy for CellModel<'_, M> {}

/// `(F:A)_kL = Σ_iJ F_iJ A_iJkL`: the left contraction (equal to [`contract`]'s
/// right one when `A` is major-symmetric).
#[inline(always)]
fn contract_left(a: &[[f64; 9]; 9], m: &Matrix3<f64>) -> Matrix3<f64> {
    let mut r = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            let row = &a[3 * i + j];
            let mij = m[(i, j)];
            for k in 0..3 {
                for l in 0..3 {
                    r[(k, l)] += mij * row[3 * k + l];
                }
            }
        }
    }
    r
}

/// The instruction set an element kernel is compiled for.
///
/// The kernel's loops over a cell's rows (`mean_dilatation_tangent`) vectorise;
/// the portable build targets baseline x86-64 (SSE2, two doubles per operation),
/// [`Isa::Avx2`] is the same source compiled for AVX2 (four), chosen at run time
/// where the processor has it. Both perform the same IEEE operations in the same
/// order (Rust never fuses a multiply and an add, and LLVM does not reassociate
/// floating-point sums), so their results are identical to the bit; only the
/// speed differs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Isa {
    /// Baseline code for the build target.
    Portable,
    /// x86-64 with AVX2 (no FMA).
    Avx2,
}

impl Isa {
    /// The fastest instruction set this processor runs.
    pub fn best() -> Isa {
        if Isa::Avx2.available() {
            Isa::Avx2
        } else {
            Isa::Portable
        }
    }

    /// Whether this processor runs code compiled for `self`.
    pub fn available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2 => false,
        }
    }
}

/// Residual and (optionally) tangent of cell `c` with displacements `ue` (3 per node).
/// Writes the trial state and output of the cell's points. The whole local
/// tangent is filled (both triangles), for any material.
///
/// Runs the kernel compiled for the model's [`CellModel::isa`], or the portable
/// one where this processor does not run it (the same results on every
/// instruction set, see [`Isa`]), and returns the instruction set that ran.
pub fn cell_kernel<M: Material>(
    model: &CellModel<M>,
    c: usize,
    ue: &[f64],
    points: &mut [MaterialPoint<M::State>],
    local: &mut Local,
    want_tangent: bool,
) -> Result<Isa, MaterialFailure> {
    let call = KernelCall { model, c, ue, points, local, want_tangent };
    #[cfg(target_arch = "x86_64")]
    if model.isa == Isa::Avx2 && model.isa.available() {
        // SAFETY: the processor runs AVX2 code (checked just above).
        return unsafe { cell_kernel_avx2(call) }.map(|()| Isa::Avx2);
    }
    cell_kernel_body(call).map(|()| Isa::Portable)
}

/// The arguments of one [`cell_kernel`] call.
struct KernelCall<'a, 'm, M: Material> {
    model: &'a CellModel<'m, M>,
    c: usize,
    ue: &'a [f64],
    points: &'a mut [MaterialPoint<M::State>],
    local: &'a mut Local,
    want_tangent: bool,
}

/// The kernel's source compiled for AVX2: [`cell_kernel_body`] and what it
/// inlines.
///
/// # Safety
/// The processor must run AVX2 code.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn cell_kernel_avx2<M: Material>(call: KernelCall<'_, '_, M>) -> Result<(), MaterialFailure> {
    cell_kernel_body(call)
}

/// The kernel itself, inlined into each instruction set's entry point.
#[inline(always)]
fn cell_kernel_body<M: Material>(call: KernelCall<'_, '_, M>) -> Result<(), MaterialFailure> {
    let KernelCall { model, c, ue, points, local, want_tangent } = call;
    let (geo, material, element) = (model.geometry, model.material, model.element);
    let npe = geo.nodes_per_cell;
    let nq = geo.n_quad();
    let ndof = 3 * npe;
    debug_assert!(nq <= MAX_Q);
    let mut f = [Matrix3::<f64>::identity(); MAX_Q];
    let mut jac = [0.0; MAX_Q];
    let mut f_inv_t = [Matrix3::<f64>::zeros(); MAX_Q];
    let mut w = [0.0; MAX_Q];
    for q in 0..nq {
        let g = geo.grads(c, q);
        for a in 0..npe {
            for i in 0..3 {
                for jj in 0..3 {
                    f[q][(i, jj)] += ue[3 * a + i] * g[a][jj];
                }
            }
        }
        jac[q] = f[q].determinant();
        if jac[q].is_nan() || jac[q] <= 0.0 {
            return Err(MaterialFailure::NonPositiveJ { j: jac[q] });
        }
        f_inv_t[q] = f[q].try_inverse().ok_or(MaterialFailure::NonPositiveJ { j: jac[q] })?.transpose();
        w[q] = geo.dv(c, q);
    }

    match element {
        Element::Standard => {
            if want_tangent {
                // The stiffness is summed over the points below, so it starts
                // from zero (the assembler does not zero it).
                local.stiffness.fill(0.0);
            }
            for q in 0..nq {
                let r = update_point(
                    material,
                    &f[q],
                    &points[q],
                    want_tangent,
                    model.substeps,
                    (model.flow, model.exact_tangent),
                )?;
                if model.keeps_gradients() {
                    points[q].f_trial = f[q];
                }
                points[q].trial = r.state;
                points[q].output = PointOutput { cauchy: r.kirchhoff / jac[q], j: jac[q] };
                let g = geo.grads(c, q);
                for a in 0..npe {
                    for i in 0..3 {
                        let s: f64 = (0..3).map(|jj| r.first_piola[(i, jj)] * g[a][jj]).sum();
                        local.residual[3 * a + i] += w[q] * s;
                    }
                }
                if want_tangent {
                    let t = &r.tangent;
                    for a in 0..npe {
                        for b in 0..npe {
                            for i in 0..3 {
                                for k in 0..3 {
                                    let mut s = 0.0;
                                    for jj in 0..3 {
                                        for l in 0..3 {
                                            s += t[3 * i + jj][3 * k + l] * g[a][jj] * g[b][l];
                                        }
                                    }
                                    local.stiffness[(3 * a + i) * ndof + 3 * b + k] += w[q] * s;
                                }
                            }
                        }
                    }
                }
            }
        }
        Element::MeanDilatation => {
            let v0: f64 = w[..nq].iter().sum();
            let theta = (0..nq).map(|q| w[q] * jac[q]).sum::<f64>() / v0;
            let mut alpha = [0.0; MAX_Q];
            let mut fbar = [Matrix3::<f64>::zeros(); MAX_Q];
            let mut pbar = [Matrix3::<f64>::zeros(); MAX_Q];
            let mut abar = [[[0.0; 9]; 9]; MAX_Q];
            let mut pi = [0.0; MAX_Q];
            for q in 0..nq {
                alpha[q] = (theta / jac[q]).cbrt();
                fbar[q] = f[q] * alpha[q];
                let r = update_point(
                    material,
                    &fbar[q],
                    &points[q],
                    want_tangent,
                    model.substeps,
                    (model.flow, model.exact_tangent),
                )?;
                if model.keeps_gradients() {
                    points[q].f_trial = fbar[q];
                }
                points[q].trial = r.state;
                points[q].output = PointOutput { cauchy: r.kirchhoff / theta, j: theta };
                pbar[q] = r.first_piola;
                abar[q] = r.tangent;
                pi[q] = dot(&pbar[q], &fbar[q]);
            }
            let pi_total: f64 = (0..nq).map(|q| w[q] * pi[q]).sum();
            let coef = pi_total / (3.0 * theta * v0);
            for q in 0..nq {
                let s = pbar[q] * alpha[q] - f_inv_t[q] * (pi[q] / 3.0) + f_inv_t[q] * (coef * jac[q]);
                let g = geo.grads(c, q);
                for a in 0..npe {
                    for i in 0..3 {
                        let v: f64 = (0..3).map(|jj| s[(i, jj)] * g[a][jj]).sum();
                        local.residual[3 * a + i] += w[q] * v;
                    }
                }
            }
            if want_tangent {
                let pts = MeanDilatationPoints { w: &w, jac: &jac, f: &f, f_inv_t: &f_inv_t, alpha: &alpha };
                let st = MeanDilatationStress { pbar: &pbar, abar: &abar, pi: &pi, theta, v0, coef };
                let symmetric = material.has_symmetric_tangent() && !model.exact_midpoint_tangent();
                // Work arrays sized for the rule in use: the default four points,
                // or any rule up to MAX_Q.
                match nq {
                    ..=4 => mean_dilatation_tangent::<4>(geo, c, pts, st, symmetric, local),
                    _ => mean_dilatation_tangent::<MAX_Q>(geo, c, pts, st, symmetric, local),
                }
            }
        }
    }
    Ok(())
}

/// Kinematics of a cell's points for the mean-dilatation tangent.
struct MeanDilatationPoints<'a> {
    w: &'a [f64; MAX_Q],
    jac: &'a [f64; MAX_Q],
    f: &'a [Matrix3<f64>; MAX_Q],
    f_inv_t: &'a [Matrix3<f64>; MAX_Q],
    alpha: &'a [f64; MAX_Q],
}

/// Stresses and the cell's volume terms for the mean-dilatation tangent.
struct MeanDilatationStress<'a> {
    pbar: &'a [Matrix3<f64>; MAX_Q],
    abar: &'a [[[f64; 9]; 9]; MAX_Q],
    pi: &'a [f64; MAX_Q],
    theta: f64,
    v0: f64,
    coef: f64,
}

/// The mean-dilatation tangent `K_(a,i),(b,k) = Σ_q w_q (dS_q ∇₀N_a)_i` along the
/// local DOF `(b, k)`, `dF_q = e_k ⊗ g_bq` (`g = ∇₀N`). With `h_b = F⁻ᵀ g_b`,
/// `dJ/J = h_b[k]`, `dθ = Σ_r w_r J_r h_br[k] / V₀`, `dα = α (dθ/θ − h_b[k]) / 3`,
/// `Ā:dF̄ = dα Ā:F + α M` (`M_iJ = Σ_L Ā_iJkL g_bL`), `dF⁻ᵀ g_a = −h_b h_a[k]`, the
/// major symmetry of Ā (so `M:F̄ = α ((Ā:F) g_b)_k`) and `P̄:F = π/α`:
///
/// `dπ = dα (α (Ā:F):F + π/α) + α (α ((Ā:F) g_b)_k + (P̄ g_b)_k)`,
/// `dc = Σ_q w_q dπ_q / (3θV₀) − c dθ/θ`, and
///
/// ```text
/// (dS g_a)_i = dα (P̄ g_a + α (Ā:F) g_a)_i + α² Σ_JL Ā_iJkL g_aJ g_bL
///   + (dc J + c J h_b[k] − dπ/3) h_a[i] + (π/3 − c J) h_b[i] h_a[k].
/// ```
///
/// For a major-symmetric material only the blocks `a ≤ b` are computed: the
/// tangent is then the Hessian of the cell's energy, so the others are their
/// transposes. Otherwise every block is computed, and `dπ` takes the left
/// contraction `(F:Ā) g_b` where the symmetric case may use `(Ā:F) g_b`
/// (`dP̄:F̄ = (F̄:Ā):dF̄`).
///
/// `NQ` bounds the number of points (the size of the work arrays). Inlined into
/// the kernel, so that it is compiled for the kernel's instruction set.
#[inline(always)]
fn mean_dilatation_tangent<const NQ: usize>(
    geo: &Geometry,
    c: usize,
    pts: MeanDilatationPoints<'_>,
    st: MeanDilatationStress<'_>,
    symmetric: bool,
    local: &mut Local,
) {
    let npe = geo.nodes_per_cell;
    let nq = geo.n_quad();
    debug_assert!(nq <= NQ);
    let ndof = 3 * npe;
    let (w, jac, f, f_inv_t, alpha) = (pts.w, pts.jac, pts.f, pts.f_inv_t, pts.alpha);
    let (pbar, abar, pi, theta, v0, coef) = (st.pbar, st.abar, st.pi, st.theta, st.v0, st.coef);
    // Per point and node: h_a = F⁻ᵀ g_a, P̄ g_a, (Ā:F) g_a. The arrays the row loop
    // below reads are laid out by local row `r = 3a + i`, contiguous, so that the
    // loop over rows vectorises: `rows_u[q][r] = (P̄ g_a + α (Ā:F) g_a)_i`,
    // `rows_t[q][k][L][r] = Σ_J g_aJ Ā_iJkL`, `rows_hk[q][k][r] = h_a[k]`
    // (`h` itself is `h_a[i]` at `r`).
    const ROWS: usize = 3 * MAX_NODES;
    let mut h = [[[0.0; 3]; MAX_NODES]; NQ];
    let mut pg = [[[0.0; 3]; MAX_NODES]; NQ];
    let mut afg = [[[0.0; 3]; MAX_NODES]; NQ];
    // ((F:Ā) g_a)_k, the left contraction, for a non-symmetric Ā only.
    let mut fag = [[[0.0; 3]; MAX_NODES]; NQ];
    let mut rows_u = [[0.0; ROWS]; NQ];
    let mut rows_t = [[[[0.0; ROWS]; 3]; 3]; NQ];
    let mut rows_hk = [[[0.0; ROWS]; 3]; NQ];
    let mut s1 = [0.0; NQ];
    for q in 0..nq {
        let af = contract(&abar[q], &f[q]);
        let fa = if symmetric { af } else { contract_left(&abar[q], &f[q]) };
        s1[q] = alpha[q] * dot(&af, &f[q]) + pi[q] / alpha[q];
        let g = geo.grads(c, q);
        for a in 0..npe {
            for i in 0..3 {
                let (mut hi, mut pi_, mut ai) = (0.0, 0.0, 0.0);
                for jj in 0..3 {
                    hi += f_inv_t[q][(i, jj)] * g[a][jj];
                    pi_ += pbar[q][(i, jj)] * g[a][jj];
                    ai += af[(i, jj)] * g[a][jj];
                }
                h[q][a][i] = hi;
                pg[q][a][i] = pi_;
                afg[q][a][i] = ai;
                if !symmetric {
                    fag[q][a][i] = (0..3).map(|jj| fa[(i, jj)] * g[a][jj]).sum();
                }
                let r = 3 * a + i;
                rows_u[q][r] = pi_ + alpha[q] * ai;
                rows_hk[q][i][3 * a..3 * a + 3].fill(hi);
                for k in 0..3 {
                    for l in 0..3 {
                        rows_t[q][k][l][r] = (0..3).map(|jj| g[a][jj] * abar[q][3 * i + jj][3 * k + l]).sum();
                    }
                }
            }
        }
    }
    // The weights of the material and the last term depend on the point only:
    // `cm = w α²`, `chb = w (π/3 − c J)`.
    let mut cm = [0.0; NQ];
    let mut chb = [0.0; NQ];
    for q in 0..nq {
        cm[q] = w[q] * alpha[q] * alpha[q];
        chb[q] = (pi[q] / 3.0 - coef * jac[q]) * w[q];
    }
    // Per column node `b`: `chb_q h_b[i]` at row `r = 3a + i` (the last term), and g_b.
    let mut rows_hb = [[0.0; ROWS]; NQ];
    let mut gb = [[0.0; 3]; NQ];
    for b in 0..npe {
        for q in 0..nq {
            gb[q] = geo.grads(c, q)[b];
            for (r, v) in rows_hb[q].iter_mut().enumerate() {
                *v = chb[q] * h[q][b][r % 3];
            }
        }
        for k in 0..3 {
            let dtheta = (0..nq).map(|q| w[q] * jac[q] * h[q][b][k]).sum::<f64>() / v0;
            let mut dpi_total = 0.0;
            let (mut dalpha, mut dpi) = ([0.0; NQ], [0.0; NQ]);
            for q in 0..nq {
                dalpha[q] = alpha[q] * (dtheta / theta - h[q][b][k]) / 3.0;
                let left = if symmetric { afg[q][b][k] } else { fag[q][b][k] };
                dpi[q] = dalpha[q] * s1[q] + alpha[q] * (alpha[q] * left + pg[q][b][k]);
                dpi_total += w[q] * dpi[q];
            }
            let dcoef = dpi_total / (3.0 * theta * v0) - coef * dtheta / theta;
            // The weights of the first and third terms, which depend on the column.
            let (mut ch, mut cx) = ([0.0; NQ], [0.0; NQ]);
            for q in 0..nq {
                ch[q] = (dcoef * jac[q] + coef * jac[q] * h[q][b][k] - dpi[q] / 3.0) * w[q];
                cx[q] = w[q] * dalpha[q];
            }
            let col = 3 * b + k;
            let last = if symmetric { b } else { npe - 1 };
            let n_rows = 3 * (last + 1);
            // Each row's sum over the points in point order:
            // `cx (P̄ g_a + α (Ā:F) g_a)_i + cm Σ_L T_iL g_bL + ch h_a[i] + chb h_b[i] h_a[k]`.
            let mut v = [0.0; ROWS];
            for q in 0..nq {
                let (tk, [g0, g1, g2]) = (&rows_t[q][k], gb[q]);
                let (u, hq, hk, hb) = (&rows_u[q], h[q].as_flattened(), &rows_hk[q][k], &rows_hb[q]);
                let (cxq, cmq, chq) = (cx[q], cm[q], ch[q]);
                for r in 0..n_rows {
                    let material = tk[0][r] * g0 + tk[1][r] * g1 + tk[2][r] * g2;
                    v[r] += cxq * u[r] + cmq * material + chq * hq[r] + hb[r] * hk[r];
                }
            }
            // Every entry is written once: column `(b, k)` for the rows of
            // blocks `a ≤ b` (every block if not symmetric), and the row of the
            // same index for `a < b`, its transpose.
            for (r, &vr) in v[..n_rows].iter().enumerate() {
                local.stiffness[r * ndof + col] = vr;
                if symmetric && r < 3 * b {
                    local.stiffness[col * ndof + r] = vr;
                }
            }
        }
    }
}

/// Largest number of quadrature points per cell the kernel supports.
pub const MAX_Q: usize = 8;
