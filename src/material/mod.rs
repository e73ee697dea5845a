//! Constitutive models. Each is a pure function of the deformation and the
//! committed state; history lives in the caller's buffers.
//!
//! A model is a [`Material`]: an update `(F, committed state) → (P, τ, ∂P/∂F,
//! trial state)`, an associated point state that the checkpoint stores as raw
//! values, and a flag that says whether its tangent is major-symmetric (the
//! element then fills one triangle and the solver uses Cholesky; otherwise the
//! element fills both and the solver uses LU). [`J2Hencky`] is the first.

pub mod driver;
pub mod eigen3;
pub mod elastic;
pub mod hardening;
pub mod j2;

use nalgebra::Matrix3;

pub use elastic::IsotropicElastic;
pub use hardening::Hardening;
pub use j2::{J2Hencky, J2State};

/// A failed update: a recoverable numerical failure (answered by a cutback).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MaterialFailure {
    #[error("non-positive volume ratio J = {j:.3e} (inverted material point)")]
    NonPositiveJ { j: f64 },
    #[error("return map did not converge (residual {residual:.3e} MPa after {iterations} iterations)")]
    ReturnMap { residual: f64, iterations: usize },
}

/// How a load step integrates the plastic flow (`--flow`): the flow direction
/// at the step's end, or at its midpoint. Backward Euler's error is of first
/// order in the step, the midpoint rule's of second (docs/theory.md, "The
/// midpoint flow rule").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowRule {
    /// Backward Euler over the whole step (the radial return; the default, and
    /// what runs recorded before the option did).
    #[default]
    BackwardEuler,
    /// The generalised midpoint rule with α = ½ and consistency at the step's
    /// end ([`J2Hencky::update_midpoint`]).
    Midpoint,
}

/// The result of an update.
#[derive(Debug, Clone, Copy)]
pub struct Response<S> {
    /// First Piola–Kirchhoff stress `P` (MPa).
    pub first_piola: Matrix3<f64>,
    /// Kirchhoff stress `τ = J σ` (MPa).
    pub kirchhoff: Matrix3<f64>,
    /// `∂P_ij/∂F_kl` at `[3i + j][3k + l]` (MPa), if asked for.
    pub tangent: [[f64; 9]; 9],
    /// The trial state after the update.
    pub state: S,
    /// Whether the step was plastic.
    pub plastic: bool,
    /// Von Mises equivalent Kirchhoff stress after the update.
    pub equivalent_stress: f64,
}

/// A constitutive model of the particle.
pub trait Material: Sync + Send {
    /// The history of one material point (committed between load steps).
    type State: Copy + Default + std::fmt::Debug + PartialEq + Send + Sync;
    /// Number of `f64` values of a state ([`Material::state_values`]).
    const STATE_VALUES: usize;

    /// Stress, tangent (if `want_tangent`) and trial state at deformation gradient `f`.
    fn update(
        &self,
        f: &Matrix3<f64>,
        committed: &Self::State,
        want_tangent: bool,
    ) -> Result<Response<Self::State>, MaterialFailure>;
    /// Whether the model integrates its flow with the midpoint rule as well
    /// ([`Material::update_midpoint`], [`FlowRule::Midpoint`]); `false` by
    /// default, and such a model is refused a midpoint run.
    fn has_midpoint_rule(&self) -> bool {
        false
    }
    /// The update of a step from the committed gradient `f_committed` to `f`
    /// with the flow direction of the step's midpoint ([`FlowRule::Midpoint`]).
    /// Only called when [`Material::has_midpoint_rule`]; the default is the
    /// model's own update.
    fn update_midpoint(
        &self,
        f: &Matrix3<f64>,
        _f_committed: &Matrix3<f64>,
        committed: &Self::State,
        want_tangent: bool,
    ) -> Result<Response<Self::State>, MaterialFailure> {
        self.update(f, committed, want_tangent)
    }
    /// [`Material::update_midpoint`] with its tangent the update's exact
    /// derivative, which need not be major-symmetric (the solver then solves
    /// with GMRES, the factor of the tangent's symmetric part preconditioning
    /// it). The default is the model's midpoint update with its own tangent.
    fn update_midpoint_exact(
        &self,
        f: &Matrix3<f64>,
        f_committed: &Matrix3<f64>,
        committed: &Self::State,
    ) -> Result<Response<Self::State>, MaterialFailure> {
        self.update_midpoint(f, f_committed, committed, true)
    }
    /// Whether `∂P/∂F` is major-symmetric, `A_iJkL = A_kLiJ` (the model derives
    /// from a potential).
    fn has_symmetric_tangent(&self) -> bool;
    /// Whether the response is isotropic (`P(Q F Qᵀ) = Q P(F) Qᵀ` for every
    /// orthogonal `Q`), so that swapping two axes maps solutions onto solutions
    /// and the mirror reduction of the linear solve (`solver::symmetry`) is exact.
    /// A model with a preferred direction answers `false` (the default) and is
    /// always solved on the whole octant.
    fn is_isotropic(&self) -> bool {
        false
    }
    /// The state at the mirror image of a point under the axis permutation `p`
    /// (a point `x` maps to `y` with `y[p[i]] = x[i]`): for an isotropic model,
    /// its tensors with their components permuted the same way (`A'_{p(i) p(j)} =
    /// A_ij`), its scalars unchanged. Used only when [`Material::is_isotropic`].
    fn mirror_state(state: &Self::State, p: &[usize; 3]) -> Self::State;
    /// The equivalent plastic strain of a state (0 for a model without one).
    fn equivalent_plastic_strain(state: &Self::State) -> f64;
    /// A state as `STATE_VALUES` raw values (exact: the checkpoint keeps their bits).
    fn state_values(state: &Self::State, out: &mut Vec<f64>);
    /// The inverse of [`Material::state_values`].
    fn state_from_values(values: &[f64]) -> Self::State;
    /// Small-strain Young's modulus (MPa): the contact penalty's scale.
    fn young_modulus(&self) -> f64;
    /// A stress that marks the onset of inelasticity (MPa): the scale of Newton's
    /// force floor `1e-6 σ R²`.
    fn initial_yield(&self) -> f64;
}

/// `A'` with `A'_{p(i) p(j)} = A_ij`: a tensor's components under the axis
/// permutation `p` (a point `x` maps to `y` with `y[p[i]] = x[i]`).
pub fn permute_tensor(a: &Matrix3<f64>, p: &[usize; 3]) -> Matrix3<f64> {
    let mut out = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            out[(p[i], p[j])] = a[(i, j)];
        }
    }
    out
}
