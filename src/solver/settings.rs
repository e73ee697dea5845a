//! What a run is told (numerical settings, stop criteria) and what it tells
//! back besides its history (failures, counters, timings, the outcome).

use crate::contact::FaceRule;
use crate::material::{FlowRule, MaterialFailure};

use super::finite::Element;
use super::linear::{LinearError, Method};

/// Numerical settings of a run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SolverSettings {
    pub element: Element,
    /// Quadrature degree of the volume rule (2: the 4-point rule).
    pub quadrature_degree: usize,
    /// Contact penalty as a multiple of E / R.
    pub penalty_factor: f64,
    /// The contact points of each curved face (`--contact-points`).
    pub contact_rule: FaceRule,
    /// Sub-steps of the return map where a point flows (`--substeps`; 1:
    /// backward Euler over the whole step). See
    /// [`crate::solver::finite::update_point`].
    pub substeps: usize,
    /// The flow rule of a step (`--flow`): backward Euler, or the midpoint rule
    /// (then with one sub-step). See [`crate::solver::finite::update_point`].
    /// `Default` has backward Euler (the rule of the FEniCSx references and of
    /// the settings every test states its steps against); a run's default is
    /// [`crate::run::DEFAULT_FLOW`], the midpoint rule.
    pub flow: FlowRule,
    /// With the midpoint rule: Newton's corrections below the residual ratio
    /// 1e-2 use the update's exact tangent (not major-symmetric), solved by
    /// GMRES with the factor of its symmetric part or an earlier factor as the
    /// preconditioner, so that the tail converges quadratically; `false` keeps
    /// the symmetric approximation throughout, whose tail converges linearly
    /// (docs/verification.md, "The midpoint rule's exact tangent").
    pub exact_midpoint_tail: bool,
    /// Largest admissible penetration after the Uzawa loop, relative to R.
    pub penetration_tol: f64,
    pub residual_tol: f64,
    pub increment_tol: f64,
    pub max_newton: usize,
    pub max_uzawa: usize,
    /// Smallest load increment (dominant strain) before the run gives up.
    pub min_step: f64,
    /// Largest load increment (dominant strain).
    pub max_step: f64,
    /// Error-controlled steps (`--step-tol`): the next step is sized so that the
    /// estimated backward-Euler error of the plastic flow, relative to the step's
    /// plastic increment ([`crate::solver::stepper::plastic_step_error`]), is
    /// this value; `None`: steps grow after an easy Newton solve (≤ 4
    /// iterations). Set it with [`SolverSettings::error_controlled`], which also
    /// sets the Newton tolerances that go with it. `Default` has `None` (the
    /// settings every test states its steps against); a run's default
    /// (`crate::run::RunConfig::new`, the command line) is
    /// `error_controlled(crate::run::DEFAULT_STEP_TOL)`.
    pub step_tol: Option<f64>,
    /// Threads of the assembly pool, for the run record (the caller sizes the rayon
    /// pool; the factorisation is always sequential, see `Simulation::new`).
    pub threads: usize,
    pub method: Method,
    /// Reuse the last factorisation as the preconditioner of CG on the current
    /// tangent for up to this many iterations before factorising anew (0: always
    /// factorise). See `solver::krylov`.
    pub krylov_max_iterations: usize,
    /// The tightest relative residual CG is asked for; it stops earlier once the
    /// linear residual is below a tenth of the Newton tolerance (`0.1 tol_r ref`),
    /// which leaves Newton's iteration counts those of the direct solve (a forcing
    /// term relative to the current residual, 0.1, changed the step sequence,
    /// docs/performance.md).
    pub krylov_tol: f64,
    /// CG is tried only when the contact set is the one of the factorised tangent
    /// and the Newton residual ratio `‖R‖ / ref` is below this (the quadratic tail,
    /// where the tangent barely changes between iterations).
    pub krylov_reuse_ratio: f64,
    /// CG is tried with the factor of a tangent whose (point, plane) contacts
    /// differ from the current tangent's in at most this many (0: the same
    /// contact set); each is a penalty change `ε N Nᵀ` that costs CG about one
    /// iteration.
    pub krylov_max_switched: usize,
    /// Carry the last factorisation into the next load step: its first
    /// correction is tried by CG with it under the same gate (contacts within
    /// `krylov_max_switched` of the factor's, residual ratio below
    /// `krylov_reuse_ratio`). Pays where steps are short
    /// and the contact set rarely changes between them (`--step-tol`, which
    /// turns it on). The factor is dropped after a failed step and after every
    /// `fresh_factor_every`-th step, so that a run resumed from a checkpoint
    /// written there is bit-identical.
    pub carry_factor: bool,
    /// With `carry_factor`: the step after every N-th converged step starts
    /// with a fresh factorisation (0: never forced). The run sets it to its
    /// checkpoint interval.
    pub fresh_factor_every: usize,
    /// Unloading: a step in which a loaded punch lets go (its force drops to zero)
    /// is halved until it is shorter than this (dominant strain), so that the
    /// strain of each lift-off is known to within it.
    pub liftoff_tol: f64,
    /// A force stop (`StopCriteria::force`): a loading step that takes a punch
    /// force beyond the stop force by more than this fraction of it is rolled
    /// back and shortened, so that the run ends with its largest punch force in
    /// `[F, F (1 + force_tol)]`.
    pub force_tol: f64,
    /// Solve the linear system of the symmetric solution only when the load
    /// path and the mesh have a mirror symmetry beyond the octant (two equal
    /// punch strains: half the unknowns; three: a sixth), `solver::symmetry`.
    pub symmetry: bool,
    /// Assemble the iterate after a correction below the increment tolerance
    /// (most likely the converged one) without its tangent, which the
    /// convergence test does not need; it is assembled again with the tangent if
    /// it does not converge after all. Changes no result (off only to measure it).
    pub probe_without_tangent: bool,
    /// What Newton's line search accepts ([`LineSearch`]).
    pub line_search: LineSearch,
    /// Levenberg–Marquardt damping of the corrections made while the residual
    /// ratio is above 1e-2: `(K + μ diag K) Δu = −R` with this `μ` (0: plain
    /// Newton). The converged solution is the same; the path to it avoids much
    /// of the overshoot along nearly plastic, soft modes that inverts elements
    /// or stalls Newton late in a run (`solver::newton`). The default steps
    /// ([`SolverSettings::error_controlled`]) set [`NEWTON_DAMPING`].
    pub newton_damping: f64,
    /// Print every Newton iteration to standard error (`--debug-newton`).
    pub debug_newton: bool,
}

/// When Newton's line search accepts the trial iterate `u + s Δu`
/// (`solver::newton`); a rejected trial halves `s`, down to 1/16.
///
/// The residual is the gradient of an incremental potential,
/// `R(u) = ∇Π(u)`: the hyperelastic–plastic energy with the return map as its
/// minimiser at each point, plus the penalty energy `(λ − ε g)₊² / 2ε` of each
/// contact point (rigid frictionless planes: the gap is linear in `x`), which
/// is why the tangent is symmetric. Along the correction,
/// `φ(s) = Π(u + s Δu)` has the slope `φ'(s) = Δu · R(u + s Δu)`, and
/// `φ'(0) = −Δu · K Δu < 0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LineSearch {
    /// Accept when `‖R‖` does not grow. The iteration-count stepping
    /// (`--step-tol off`) keeps it: its steps grow after easy Newton solves and
    /// halve after failures, so its results depend on this rule, and its
    /// recorded results (the regression fixture) are of it.
    Residual,
    /// Accept also when the potential has at most gone a little past its
    /// minimum along the correction, `φ'(s) ≤ ½ |φ'(0)|` (a curvature
    /// condition of Wolfe's kind, on the positive side only). `‖R‖` grows
    /// when new contact points enter or material points yield during a
    /// correction even though `Π` falls; halving such a step wastes the
    /// iteration. Measured with `--step-tol 0.03` on `medium` 5:5:2: 5 → 2
    /// cutbacks, 477 → 437 factorisations, forces the same to 2e-7 up to
    /// ε = 0.15 (docs/performance.md, "An energy line search").
    Energy,
}

impl LineSearch {
    /// Whether the trial is accepted: `norm` and `trial_norm` are `‖R‖` at
    /// `u` and at the trial, `slope0` and `slope` the slopes `φ'(0)` and `φ'(s)`.
    /// A non-finite trial is never accepted.
    pub fn accepts(self, norm: f64, trial_norm: f64, slope0: f64, slope: f64) -> bool {
        if !trial_norm.is_finite() || !slope.is_finite() {
            return false;
        }
        match self {
            LineSearch::Residual => trial_norm <= norm,
            LineSearch::Energy => trial_norm <= norm || slope <= 0.5 * slope0.abs(),
        }
    }
}

/// The damping `μ` of Newton's corrections far from convergence with the
/// default (error-controlled) steps, [`SolverSettings::newton_damping`]. Measured
/// on `medium` (CA, to D = 0.95): 5:5:2 460 → 419 factorisations and 4 → 1
/// cutbacks, 5:5:4 452 → 418 and 4 → 0, 5:3:3 507 → 469, 5:1:1 478 → 459 (the
/// nine Paper III ratios 4 040 → 3 889; on `paper` 5 656 → 5 740, where it does
/// not pay); 3e-4 and 3e-3 save less on 5:5:2 (448, 437); docs/performance.md,
/// "Damped corrections far from convergence".
pub const NEWTON_DAMPING: f64 = 1e-3;

impl SolverSettings {
    /// Error-controlled steps of tolerance `tol` (`--step-tol`) with the Newton
    /// tolerances that go with them, residual 1e-5 and increment 1e-4, the
    /// factor carried across steps, CG tried across up to four switched
    /// contacts (docs/performance.md, "The factor carried across steps") and
    /// the energy line search ([`LineSearch::Energy`]), and corrections damped
    /// far from convergence ([`NEWTON_DAMPING`]). The step
    /// no longer depends on Newton's iteration count, so looser tolerances do not
    /// change the step sequence; they save the CG-reused tail iterations (coarse
    /// 5:5:2 at 0.008: 1 415 → 1 043 Newton iterations, 12–18 % of the wall time in
    /// two back-to-back pairs) and move the forces by at most 7e-6, far below the
    /// step error they are chosen for (docs/verification.md, "Error-controlled
    /// steps").
    pub fn error_controlled(self, tol: f64) -> Self {
        SolverSettings {
            step_tol: Some(tol),
            residual_tol: 1e-5,
            increment_tol: 1e-4,
            carry_factor: true,
            krylov_max_switched: 4,
            line_search: LineSearch::Energy,
            newton_damping: NEWTON_DAMPING,
            ..self
        }
    }
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            element: Element::MeanDilatation,
            quadrature_degree: 2,
            penalty_factor: 3e3,
            contact_rule: FaceRule::Three,
            substeps: 1,
            flow: FlowRule::BackwardEuler,
            exact_midpoint_tail: true,
            penetration_tol: 5e-5,
            residual_tol: 1e-7,
            increment_tol: 1e-6,
            max_newton: 25,
            max_uzawa: 10,
            min_step: 1e-6,
            max_step: 0.01,
            step_tol: None,
            threads: 1,
            // A single-precision factor as CG's preconditioner: the same steps and
            // Newton iterations, forces within 3e-11, factorisations 0.46 → 0.28 s
            // on `medium` (docs/performance.md, "A cheaper factor").
            method: Method::Cholesky32,
            // Gated to the quadratic tail (`krylov_reuse_ratio`): 18 % fewer
            // factorisations on `medium`, forces unchanged (docs/performance.md).
            krylov_max_iterations: 10,
            krylov_tol: 1e-8,
            krylov_reuse_ratio: 1e-2,
            krylov_max_switched: 0,
            carry_factor: false,
            fresh_factor_every: 0,
            liftoff_tol: 1e-7,
            force_tol: 1e-4,
            // Half the unknowns for 5:5:c and 5:b:b, a sixth for 5:5:5: the default
            // run on `medium` 203 → 98 s, the same steps, iterations and
            // factorisations, forces within 2e-11 (docs/performance.md).
            symmetry: true,
            // One tangent assembly fewer per load step, bit-identical histories
            // (docs/performance.md, "The converged iterate's tangent").
            probe_without_tangent: true,
            line_search: LineSearch::Residual,
            newton_damping: 0.0,
            debug_newton: false,
        }
    }
}

/// Why a load step failed (each is answered with a cutback).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepFailure {
    #[error("material failure in element {element}: {failure}")]
    Material { element: u64, failure: MaterialFailure },
    #[error("linear solver: {0}")]
    Linear(#[from] LinearError),
    #[error("Newton did not converge in {iterations} iterations (residual ratio {ratio:.2e})")]
    NotConverged { iterations: usize, ratio: f64 },
    #[error("contact multipliers did not converge (penetration {penetration:.2e} mm)")]
    Uzawa { penetration: f64 },
    #[error("non-finite residual")]
    NotFinite,
}

/// Wall-clock time spent per phase (s), and the assemblies done, of this process
/// (a resumed run counts from the resume; the [`Counters`] are the run's).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Timing {
    pub setup_s: f64,
    pub assembly_s: f64,
    /// Assemblies of the residual with the tangent.
    pub tangent_assemblies: usize,
    /// Assemblies of the residual only (line-search trials, probes of a likely
    /// converged iterate, reactions).
    pub residual_assemblies: usize,
    pub contact_s: f64,
    pub factorization_s: f64,
    /// Triangular solves, including those of CG.
    pub solve_s: f64,
    /// CG iterations outside the triangular solves (matrix–vector products).
    pub krylov_s: f64,
    pub total_s: f64,
}

/// Counters of the run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Counters {
    pub load_steps: usize,
    /// Failed attempts of a load step (each halves the steps that follow; a failed
    /// extrapolated attempt is first tried again at its own increment without
    /// extrapolation).
    pub cutbacks: usize,
    /// Newton corrections of the converged steps (a failed attempt's are not
    /// counted; its factorisations and CG iterations are).
    pub newton_iterations: usize,
    pub factorizations: usize,
    pub uzawa_rounds: usize,
    /// Newton corrections solved by CG with an earlier factorisation.
    pub reused_factorizations: usize,
    /// CG iterations in all, failed attempts included (each one matrix–vector
    /// product and one pair of triangular solves).
    pub krylov_iterations: usize,
    /// Unloading steps halved because a punch let go within them (`liftoff_tol`).
    pub liftoff_bisections: usize,
}

/// When the run stops.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StopCriteria {
    pub relative_density: Option<f64>,
    pub dominant_strain: Option<f64>,
    /// Largest whole-particle punch force (N).
    pub force: Option<f64>,
    /// Hard cap on converged steps.
    pub max_steps: usize,
    /// Once the loading leg is complete, retract the punches along the ratio until
    /// every punch force is zero (`--unload`).
    pub then_unload: bool,
}

impl StopCriteria {
    /// Stop at dominant strain `e` (and after `max_steps` converged steps).
    pub fn at_strain(e: f64, max_steps: usize) -> Self {
        StopCriteria { relative_density: None, dominant_strain: Some(e), force: None, max_steps, then_unload: false }
    }

    /// No strain or density limit: a polyline path ends at its last target.
    pub fn end_of_path(max_steps: usize) -> Self {
        StopCriteria { relative_density: None, dominant_strain: None, force: None, max_steps, then_unload: false }
    }
}

/// How the run ended.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum Outcome {
    Completed { reason: String },
    Incomplete { reason: String },
}

#[cfg(test)]
mod tests {
    use super::LineSearch;

    /// Requirement: the residual rule accepts a trial only where `‖R‖` does not
    /// grow; the energy rule also where `‖R‖` grew but the potential has gone at
    /// most a little past its minimum along the correction (`φ'(s) ≤ ½ |φ'(0)|`);
    /// neither accepts a non-finite trial.
    #[test]
    fn line_searches_accept_what_their_rule_says() {
        let (norm, slope0) = (1.0, -2.0);
        for rule in [LineSearch::Residual, LineSearch::Energy] {
            assert!(rule.accepts(norm, 0.5, slope0, 5.0), "{rule:?}: a smaller residual");
            assert!(!rule.accepts(norm, f64::NAN, slope0, -1.0), "{rule:?}: NaN");
            assert!(!rule.accepts(norm, 0.5, slope0, f64::INFINITY), "{rule:?}: infinite slope");
        }
        // ‖R‖ grew; the potential still falls at s, or has passed its minimum by
        // at most half the initial slope.
        for slope in [-1.0, 0.0, 1.0] {
            assert!(!LineSearch::Residual.accepts(norm, 3.0, slope0, slope));
            assert!(LineSearch::Energy.accepts(norm, 3.0, slope0, slope), "slope {slope}");
        }
        // ‖R‖ grew and the minimum lies well before s: both halve.
        assert!(!LineSearch::Residual.accepts(norm, 3.0, slope0, 1.01));
        assert!(!LineSearch::Energy.accepts(norm, 3.0, slope0, 1.01));
    }
}
