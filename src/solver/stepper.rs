//! The triaxial run: load steps along a load path, each solved by Newton, with
//! adaptive step size and cutback.
//!
//! The algorithm ([`Simulation::run`]):
//! 1. **Loading leg.** The load parameter advances by `Δ` (dominant strain, so
//!    `Δs = Δ R`) towards the stop target (a density or strain of a ratio path, or
//!    the end of a polyline path; a step never jumps a corner of the path); the
//!    planes move to `u(s)` (`solver::loadpath`). A step that takes a punch
//!    force beyond a stop force by more than `force_tol` of it is rolled back and
//!    shortened to land on it ([`increment_to_force`]).
//! 2. **Predictor.** Newton starts from the last converged state extrapolated
//!    along the last converged increment (not across a reversal or a corner of
//!    the path).
//! 3. **Newton** (`solver::newton`) solves the step: a report, or a typed failure.
//! 4. **Commit or roll back.** On success the run state is committed, the step is
//!    recorded (`solver::measures`) and the next `Δ` is sized by the step's
//!    estimated plastic error (`SolverSettings::step_tol`, [`plastic_step_error`];
//!    a run's default) or, without a step tolerance, grows by 1.5 after an easy
//!    step (≤ 4 iterations). On any failure (no convergence, inverted element, failed
//!    return map, singular matrix, NaN; each recorded in
//!    [`Simulation::failed_attempts`]) the state is rolled back and `Δ` is halved
//!    for what follows, down to `Δ_min`; a failed extrapolated attempt is first
//!    tried again at its own increment from the last converged state itself.
//! 5. **Unloading leg** (`--unload`, ratio paths). After the stop criterion the
//!    load parameter decreases along the same ratio until every punch force is
//!    zero. A converged step in which a loaded punch lets go is accepted only if
//!    it is shorter than `liftoff_tol`; otherwise it is rolled back and halved, so
//!    each lift-off strain is bracketed to within `liftoff_tol`.

use std::time::Instant;

use crate::config::LoadRatio;
use crate::contact::{ContactSurface, Planes};
use crate::material::j2::deviator;
use crate::material::{FlowRule, J2Hencky, Material};
use crate::mesh::Mesh;
use crate::packing::Packing;

use super::assembly::Assembler;
use super::dofs::DofMap;
use super::finite::{Isa, MaterialPoint};
use super::geometry::Geometry;
use super::linear::{LinearError, LinearSolver, Method};
use super::loadpath::LoadPath;
use super::measures::Branch;
use super::newton::NewtonWork;
use super::ordering;
use super::sparse::{FaceBlocks, LocalScatter};
use super::state::{Leg, RunState};
use super::symmetry::{self, Reduction};

pub use super::measures::StepRecord;
pub use super::settings::{Counters, Outcome, SolverSettings, StepFailure, StopCriteria, Timing};
pub use super::state::Checkpoint;

/// The full state of a simulation of one particle of material `M` along one load
/// path.
pub struct Simulation<'m, M: Material = J2Hencky> {
    pub mesh: &'m Mesh,
    pub settings: SolverSettings,
    pub contact: ContactSurface,
    /// The committed state (displacements, load parameter, material points,
    /// multipliers).
    pub state: RunState<M::State>,
    pub history: Vec<StepRecord>,
    pub timing: Timing,
    pub counters: Counters,
    /// The load-step attempts of this process that failed, each answered by a
    /// cutback or a retry, in order (a resumed run lists those since the resume).
    pub failed_attempts: Vec<FailedAttempt>,
    /// Residual ratios `‖R‖ / ref` of every Newton iteration of the last step.
    pub newton_trace: Vec<f64>,
    pub(crate) geometry: Geometry,
    pub(crate) assembler: Assembler,
    pub(crate) contact_blocks: FaceBlocks,
    /// With the mirror reduction: the contact faces' map into the reduced
    /// pattern, where their tangent blocks go.
    pub(crate) reduced_contact_blocks: Option<LocalScatter>,
    pub(crate) dofs: DofMap,
    pub(crate) material: M,
    pub(crate) path: LoadPath,
    /// Which of the three axis planes take part (an unconfined run drops the still
    /// ones).
    pub(crate) planes_in_use: [bool; 3],
    /// The lattice whose neighbours are the planes (SC: the triaxial tester).
    pub(crate) packing: Packing,
    pub(crate) solver: LinearSolver,
    /// The mirror symmetry the linear solve uses (`solver::symmetry`), if any.
    pub(crate) reduction: Option<Reduction>,
    /// Contact penalty ε (MPa/mm).
    pub(crate) penalty: f64,
    pub(crate) work: NewtonWork,
    /// The instruction set of the element kernel, chosen once per simulation.
    pub(crate) isa: Isa,
    /// Load increment for the next step and the last converged increment (signed;
    /// the predictor's scale); `None` before the first step.
    step_size: Option<f64>,
    last_increment: f64,
    leg: Leg,
    /// Dominant strains the loading leg's steps land on exactly (`set_marks`).
    marks: Vec<f64>,
    /// Converged displacements of a neighbouring run at its load parameters
    /// (`guide_with`): the predictor of the step that ends on one of them.
    guide: Vec<(f64, Vec<f64>)>,
}

/// A load-step attempt that failed: `summary.json`'s `failed_attempts`, and
/// the cause a progress warning names.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FailedAttempt {
    /// The step it tried (the number the step gets once one converges).
    pub step: usize,
    /// The dominant strain it started from (the load parameter over R).
    pub from_strain: f64,
    /// Its increment of dominant strain (negative while unloading).
    pub increment: f64,
    /// Whether it was the retry of a failed extrapolated attempt (from the last
    /// converged state, at the same increment).
    pub retry: bool,
    /// Why it failed ([`StepFailure`]'s message).
    pub reason: String,
}

/// The estimated local error of backward Euler's plastic flow over a step,
/// relative to the step's plastic increment:
///
/// `η = Σ_q w_q Δε̄p_q ½ |N_q,n+1 − N_q,n| / Σ_q w_q Δε̄p_q`,
///
/// `N = dev σ / |dev σ|` the flow direction at the start (`n`) and end (`n+1`)
/// of the step, `w_q` the reference volume of point `q`, `Δε̄p_q` its plastic
/// increment, over `points` (their volumes `volume(i)`); `directions` holds
/// `N_n` of every point on entry and `N_n+1` on return. Backward Euler
/// integrates the flow with the end direction, `Δεp ∝ Δε̄p N_n+1`; the
/// trapezoidal rule, which is second order, with `½ (N_n + N_n+1)`. Their
/// difference, `Δε̄p ½ (N_n+1 − N_n)`, estimates the first-order method's local
/// error, so `η` grows in proportion to the step (measured: ×1.9 for twice the
/// step on `coarse`). Zero for a step without plastic flow. `points` are those
/// of the converged step: `N_n+1` from their trial output, `Δε̄p` from their
/// trial and committed states.
///
/// A point without a stress deviator at the start (the first step) counts
/// `½ |N_n+1|` = ½, not zero: under a growing contact patch the path from the
/// natural state is not radial. (Counted as radial, the first step of 1/40 of
/// the way was accepted and grown, and 5:1:1 on `coarse` was 4 % low at
/// ε = 0.02.)
pub fn plastic_step_error<M: Material>(
    points: &[MaterialPoint<M::State>],
    volume: impl Fn(usize) -> f64,
    directions: &mut [[f64; 6]],
) -> f64 {
    let (mut error, mut plastic) = (0.0, 0.0);
    for (i, (p, dir)) in points.iter().zip(directions).enumerate() {
        let new = deviatoric_direction(&p.output.cauchy);
        let increment = M::equivalent_plastic_strain(&p.trial) - M::equivalent_plastic_strain(&p.committed);
        let w = volume(i) * increment;
        error += w * 0.5 * sym_norm(std::array::from_fn(|k| new[k] - dir[k]));
        plastic += w;
        *dir = new;
    }
    if plastic > 0.0 {
        error / plastic
    } else {
        0.0
    }
}

/// The step after one of `inc` (of the nominal `step`) whose plastic error was
/// `error`, for the tolerance `tol`: since the error is proportional to the
/// step, `0.9 inc tol / error`, within half and 1.5 times the nominal step
/// (1.5 times it without plastic flow).
fn next_step(step: f64, inc: f64, error: f64, tol: f64) -> f64 {
    if error > 0.0 {
        (0.9 * inc * tol / error).clamp(0.5 * step, 1.5 * step)
    } else {
        1.5 * step
    }
}

/// The increment of dominant strain from the committed state `here` (dominant
/// strain, whole-particle punch forces) that lands on a stop force
/// (`StopCriteria::force`), aimed at the middle `aim = F (1 + tol/2)` of the
/// accepted band `[F, F (1 + tol)]`; `None` where no punch force is heading
/// there.
///
/// `trials` are the attempts from `here` that converged beyond the band and
/// were rolled back. Without any, the secant through the committed state
/// before, `before`, and `here`: a step never goes past the force the last
/// increment points at. After a trial, the secant through the two latest of
/// `here` and the trials. Two close samples make the secant accurate whichever
/// way the force curves (a force convex in the load lies below its chords, a
/// concave one above), so the band is reached in a few trials. Where that
/// secant leaves the bracket between `here` and the nearest trial, the chord of
/// the bracket is taken (regula falsi), which lies inside it. Only committed
/// states and the trials since the last of them enter, so a run resumed from a
/// checkpoint steps as the run that wrote it.
fn increment_to_force(
    before: (f64, [f64; 3]),
    here: (f64, [f64; 3]),
    trials: &[(f64, [f64; 3])],
    aim: f64,
) -> Option<f64> {
    let upper = trials.iter().min_by(|a, b| a.0.total_cmp(&b.0)).copied();
    let inside = |x: f64| x > here.0 && upper.is_none_or(|u| x < u.0);
    let (a, b) = match trials {
        [] => (before, here),
        [t] => (here, *t),
        [.., t1, t2] => (*t1, *t2),
    };
    match secant_to(a, b, aim).filter(|&x| inside(x)) {
        Some(x) => Some(x - here.0),
        None => upper.and_then(|u| secant_to(here, u, aim)).filter(|&x| inside(x)).map(|x| x - here.0),
    }
}

/// The band a force stop (`StopCriteria::force`) ends in, `[F, F (1 + tol)]`
/// (`SolverSettings::force_tol`), on whole-particle punch forces.
#[derive(Debug, Clone, Copy)]
struct ForceBand {
    force: f64,
    tol: f64,
}

impl ForceBand {
    /// Some punch force has reached the band: the run is complete.
    fn reached(&self, forces: &[f64; 3]) -> bool {
        forces.iter().any(|&f| f >= self.force)
    }

    /// Some punch force is beyond the band: the step is rolled back.
    fn overshot(&self, forces: &[f64; 3]) -> bool {
        forces.iter().any(|&f| f > self.force * (1.0 + self.tol))
    }

    /// The middle of the band, what a landing step aims at.
    fn aim(&self) -> f64 {
        self.force * (1.0 + 0.5 * self.tol)
    }
}

/// The shortest increment (dominant strain) aimed at a stop force. Far below
/// `min_step`, the floor of cutbacks: the band `[F, F (1 + 1e-4)]` of a small
/// force is narrower than what `min_step` moves it by (0.5 N on `coarse`
/// 5:5:2 grows by 4.5e-4 N over 1e-6, nine times the band), while 1e-10 moves
/// it by 4.5e-8 N.
const SHORTEST_LANDING: f64 = 1e-10;

/// The dominant strain at which the line through the samples `a` and `b`
/// (dominant strain, punch forces) first reaches `aim` on a punch whose force
/// grows with the load: the smallest `x_b + (aim − F_b,i) / slope_i` over the
/// punches with `slope_i > 0`; `None` if none grows.
fn secant_to(a: (f64, [f64; 3]), b: (f64, [f64; 3]), aim: f64) -> Option<f64> {
    (0..3)
        .filter_map(|i| {
            let slope = (b.1[i] - a.1[i]) / (b.0 - a.0);
            (slope > 0.0 && slope.is_finite()).then(|| b.0 + (aim - b.1[i]) / slope)
        })
        .min_by(f64::total_cmp)
}

/// `dev s / |dev s|` of a symmetric tensor as `xx, yy, zz, xy, yz, xz` (zero for
/// a spherical one).
fn deviatoric_direction(s: &nalgebra::Matrix3<f64>) -> [f64; 6] {
    let dev = deviator(s);
    let d = [dev[(0, 0)], dev[(1, 1)], dev[(2, 2)], dev[(0, 1)], dev[(1, 2)], dev[(0, 2)]];
    let n = sym_norm(d);
    if n > 0.0 {
        d.map(|v| v / n)
    } else {
        [0.0; 6]
    }
}

/// The Frobenius norm of a symmetric tensor given as `xx, yy, zz, xy, yz, xz`.
fn sym_norm(d: [f64; 6]) -> f64 {
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + 2.0 * (d[3] * d[3] + d[4] * d[4] + d[5] * d[5])).sqrt()
}

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("linear solver set-up failed: {0}")]
    Linear(#[from] LinearError),
    #[error("the material has no midpoint flow rule (--flow midpoint)")]
    NoMidpointRule,
    #[error(
        "the midpoint flow rule takes no return-map sub-steps (--substeps {0}; they integrate backward Euler's flow)"
    )]
    MidpointSubsteps(usize),
    #[error("contact surface: {0}")]
    Contact(#[from] super::sparse::FaceOffPattern),
}

impl<'m, M: Material> Simulation<'m, M> {
    /// A run of `ratio` (the still punches dropped if `unconfined`).
    pub fn new(
        mesh: &'m Mesh,
        material: M,
        ratio: LoadRatio,
        unconfined: bool,
        settings: SolverSettings,
    ) -> Result<Self, SetupError> {
        let present = ratio.planes_in_use(unconfined);
        Self::with_path(mesh, material, LoadPath::Ratio { fractions: ratio.fractions() }, present, settings)
    }

    /// A run along `path` with the planes `present`.
    pub fn with_path(
        mesh: &'m Mesh,
        material: M,
        path: LoadPath,
        present: [bool; 3],
        settings: SolverSettings,
    ) -> Result<Self, SetupError> {
        if settings.flow == FlowRule::Midpoint {
            if !material.has_midpoint_rule() {
                return Err(SetupError::NoMidpointRule);
            }
            if settings.substeps > 1 {
                return Err(SetupError::MidpointSubsteps(settings.substeps));
            }
        }
        let t0 = Instant::now();
        let geometry = Geometry::new(mesh, settings.quadrature_degree);
        let assembler = Assembler::new(mesh);
        let dofs = DofMap::symmetry(mesh);
        let contact = ContactSurface::new(mesh, settings.contact_rule);
        let contact_blocks = FaceBlocks::new(&assembler.graph, contact.faces(), mesh.kind.face_nodes())?;
        let group = symmetry::load_group(&path, present);
        // The mirror reduction is exact only for an isotropic material.
        let reduction = match settings.symmetry && material.is_isotropic() {
            true => Reduction::new(mesh, &dofs, &assembler.pattern, &group, &geometry.shape),
            false => None,
        };
        // faer's own parallel supernodal kernels stay off (`threads` 1): they are not
        // guaranteed to round identically for different thread counts, and two threads
        // measured no faster on this 2-core machine (docs/performance.md, "Sparse
        // direct solvers"). The default single-precision factor is split over the
        // elimination tree instead, which uses the run's threads and gives the same
        // bits for any number of them (`linear::TreeLlt`, docs/performance.md, "The
        // factorisation on two cores"). Assembly is parallel and bit-identical too.
        // A material without a major-symmetric tangent makes the global tangent
        // non-symmetric: LU, and no CG reuse (CG needs a symmetric operator).
        // The midpoint rule's exact tangent, used in Newton's quadratic tail,
        // departs from symmetry by a few thousandths (measured): the Cholesky
        // factor of its symmetric part preconditions GMRES on it.
        let mut settings = settings;
        if !material.has_symmetric_tangent() {
            settings.method = Method::Lu;
            settings.krylov_max_iterations = 0;
        }
        let symmetric_part = settings.flow == FlowRule::Midpoint
            && settings.exact_midpoint_tail
            && matches!(settings.method, Method::Cholesky | Method::Cholesky32);
        let solver = match &reduction {
            Some(reduction) => {
                let orbits = ordering::node_nested_dissection(&reduction.orbit_graph(&assembler.graph));
                let order = orbits.map(|o| reduction.dof_order(&o));
                LinearSolver::new(&reduction.pattern, order.as_deref(), settings.method, 1)?
            }
            None => {
                let order = ordering::nested_dissection(&assembler.graph);
                LinearSolver::new(&assembler.pattern, order.as_deref(), settings.method, 1)?
            }
        };
        let reduced_contact_blocks = reduction.as_ref().map(|r| r.scatter_of(contact.faces(), mesh.kind.face_nodes()));
        let penalty = settings.penalty_factor * material.young_modulus() / mesh.radius;
        let n = assembler.n_dofs();
        let reduced_sizes = reduction.as_ref().map(|r| (r.n_dofs(), r.pattern.nnz()));
        let mut work = NewtonWork::new(n, assembler.pattern.nnz(), reduced_sizes);
        if symmetric_part {
            work.use_symmetric_part(reduction.as_ref().map_or(&assembler.pattern, |r| &r.pattern));
        }
        let state = RunState::new(n, mesh.n_cells() * geometry.n_quad(), contact.n_points());
        let timing = Timing { setup_s: t0.elapsed().as_secs_f64(), ..Default::default() };
        Ok(Simulation {
            mesh,
            settings,
            contact,
            state,
            history: Vec::new(),
            timing,
            counters: Counters::default(),
            failed_attempts: Vec::new(),
            newton_trace: Vec::new(),
            geometry,
            assembler,
            contact_blocks,
            reduced_contact_blocks,
            dofs,
            material,
            path,
            planes_in_use: present,
            packing: Packing::Sc,
            solver,
            reduction,
            penalty,
            work,
            isa: Isa::best(),
            step_size: None,
            last_increment: 0.0,
            leg: Leg::Loading,
            marks: Vec::new(),
            guide: Vec::new(),
        })
    }

    /// The same run with the particle in `packing` (the neighbours' planes move
    /// with the cell's affine strain, `crate::packing`); SC, the default, is the
    /// triaxial tester. Set before the first step.
    pub fn in_packing(mut self, packing: Packing) -> Self {
        self.packing = packing;
        self
    }

    pub fn packing(&self) -> Packing {
        self.packing
    }

    /// Make the loading leg's steps land exactly on these dominant strains (as on
    /// a corner of the path: no step jumps one), so that a run's forces at them
    /// are not interpolated (the step-accuracy study and its test). Not part of
    /// the checkpoint: a resumed run is given the same marks by its caller.
    pub fn set_marks(&mut self, strains: &[f64]) {
        self.marks = strains.to_vec();
        self.marks.sort_by(f64::total_cmp);
    }

    /// Start the Newton iteration of each step that ends at a load parameter of
    /// `guide` (mm) from the displacements given there, instead of extrapolating:
    /// the converged path of a run with nearby parameters (a finite-difference
    /// neighbour in `fit`) is within Newton's quadratic range, so a step takes one
    /// or two iterations instead of about ten (measured on `coarse`, docs/fit.md). Only the start changes: the step still
    /// converges to the tolerances, from its own material history, and a failed
    /// guided attempt is tried again from the converged state as a failed
    /// extrapolation is. Not part of the checkpoint.
    pub fn guide_with(&mut self, guide: Vec<(f64, Vec<f64>)>) {
        self.guide = guide;
    }

    pub fn radius(&self) -> f64 {
        self.mesh.radius
    }

    /// Punch displacements (mm) at load parameter `s`.
    pub fn punch_displacements(&self, s: f64) -> [f64; 3] {
        self.path.displacements(s)
    }

    /// The contact planes at load parameter `s` (the punches for SC).
    pub fn planes(&self, s: f64) -> Planes {
        self.packing.planes(self.radius(), self.punch_displacements(s), self.planes_in_use)
    }

    /// Dominant strain at which the cell reaches relative density `d` (bisection on
    /// `V_p / V_c(ε) = d`), if it does before the cell closes (ratio paths).
    pub fn strain_at_density(&self, d: f64) -> Option<f64> {
        let fr = self.path.fractions()?;
        let d0 = self.packing.initial_density();
        let dens = |e: f64| d0 / fr.iter().map(|f| 1.0 - f * e).product::<f64>();
        if dens(0.0) >= d {
            return Some(0.0);
        }
        let (mut lo, mut hi) = (0.0, 0.999);
        if dens(hi) < d {
            return None;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if dens(mid) < d {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(hi)
    }

    /// The load parameter, in dominant strain (`s / R`), at which the loading leg
    /// ends, and the stop reason it stands for. A polyline path ends at its end. A
    /// ratio path stops at the smaller of the strain at the density limit and the
    /// strain limit (without either, the strain at which the cell would close).
    pub fn target_strain(&self, stop: &StopCriteria) -> (f64, String) {
        if let Some(end) = self.path.end() {
            return (end / self.radius(), "reached the end of the load path".to_string());
        }
        let by_density = stop.relative_density.and_then(|d| Some((self.strain_at_density(d)?, d)));
        match (by_density, stop.dominant_strain) {
            (Some((s, d)), Some(e)) if s <= e => (s, format!("relative density reached {d}")),
            (Some((s, d)), None) => (s, format!("relative density reached {d}")),
            (_, Some(e)) => (e, format!("dominant strain reached {e}")),
            (None, None) => (0.999, "cell closed".to_string()),
        }
    }

    /// Run until a stop criterion, with `initial_step` the first dominant-strain
    /// increment; with `stop.then_unload`, then back along the ratio until every
    /// punch lets go. `on_step` sees the simulation at each converged step with that step's
    /// record (progress, fields, checkpoints) and may stop the run by returning
    /// `false`.
    pub fn run(
        &mut self,
        stop: &StopCriteria,
        initial_step: f64,
        mut on_step: impl FnMut(&Simulation<'m, M>, &StepRecord) -> bool,
    ) -> Outcome {
        let t0 = Instant::now();
        let mut outcome = Outcome::Incomplete { reason: "not started".into() };
        if self.leg == Leg::Loading {
            let (target, reason) = self.target_strain(stop);
            outcome = self.advance(stop, initial_step, target, reason, &mut on_step);
        }
        if stop.then_unload && matches!(outcome, Outcome::Completed { .. }) || self.leg == Leg::Unloading {
            if self.leg == Leg::Loading {
                self.leg = Leg::Unloading;
            }
            outcome =
                self.advance(stop, initial_step, 0.0, "unloaded to the starting punch positions".into(), &mut on_step);
        }
        self.timing.total_s += t0.elapsed().as_secs_f64();
        outcome
    }

    /// Load steps of the current leg towards the load parameter `target` (in
    /// dominant strain), see the module documentation.
    fn advance(
        &mut self,
        stop: &StopCriteria,
        initial_step: f64,
        target: f64,
        target_reason: String,
        on_step: &mut impl FnMut(&Simulation<'m, M>, &StepRecord) -> bool,
    ) -> Outcome {
        let r = self.radius();
        let forward = self.leg == Leg::Loading;
        let mut step = self.step_size.unwrap_or(initial_step).min(self.settings.max_step);
        let mut last_increment = self.last_increment;
        // The increment to try again without extrapolation after an extrapolated
        // attempt failed.
        let mut retry: Option<f64> = None;
        // The attempts from the committed state that went beyond the stop force
        // (`increment_to_force`).
        let mut trials: Vec<(f64, [f64; 3])> = Vec::new();
        // Only the loading leg stops at a force.
        let band = stop.force.filter(|_| forward).map(|force| ForceBand { force, tol: self.settings.force_tol });
        loop {
            if self.history.len() >= stop.max_steps {
                return Outcome::Incomplete { reason: format!("reached the step limit ({})", stop.max_steps) };
            }
            let s = self.state.path_parameter;
            let remaining = if forward { target - s / r } else { s / r - target };
            if remaining <= 1e-12 {
                return Outcome::Completed { reason: target_reason };
            }
            let to_corner = self.path.next_corner(s).map_or(f64::INFINITY, |c| (c - s) / r);
            let next_mark = self.marks.iter().find(|&&m| forward && m * r > s + 1e-12 * r);
            let to_mark = next_mark.map_or(f64::INFINITY, |m| m - s / r);
            let to_stop_force = band.map_or(f64::INFINITY, |b| self.to_stop_force(b, last_increment, &trials));
            let inc = retry.unwrap_or(step.min(remaining).min(to_corner).min(to_mark).min(to_stop_force));
            let new_s = if forward { s + inc * r } else { s - inc * r };
            let signed_inc = if forward { inc } else { -inc };
            // Predictor: extrapolate the last converged increment. The extrapolated
            // start can lie outside Newton's basin where contact points switch (the
            // residual then wanders and an element inverts), so a failed extrapolated
            // attempt is tried again at the same increment from the last converged
            // state. The failure still halves the steps that follow, as any failure
            // does: it marks a hard stretch of the load path. No extrapolation
            // across a reversal of the load direction.
            let retried = retry.take().is_some();
            let mut u0 = self.state.u.clone();
            let straight = last_increment * signed_inc > 0.0 && !self.turns(s, new_s);
            // A guide of another length (another mesh) is no start: it is ignored.
            let guided = match retried {
                true => None,
                false => self.guide.iter().find(|(g, u)| (g - new_s).abs() <= 1e-12 * r && u.len() == u0.len()),
            };
            let extrapolated = match (guided, &self.state.previous_u, !retried && straight) {
                (Some((_, u)), _, _) => {
                    u0.copy_from_slice(u);
                    // Another run's state: symmetric only if that run was.
                    if let Some(reduction) = &self.reduction {
                        reduction.symmetrize(&mut u0);
                    }
                    true
                }
                (None, Some(prev), true) if !self.history.is_empty() => {
                    let scale = signed_inc / last_increment;
                    for d in 0..u0.len() {
                        u0[d] += scale * (self.state.u[d] - prev[d]);
                    }
                    true
                }
                _ => false,
            };
            // Uzawa updates inside a failed step must not leak into its retry.
            let committed_multipliers = self.state.multipliers.clone();
            let planes = self.planes(new_s);
            match self.solve_step(u0, &planes) {
                Ok(report) => {
                    if !forward && inc > self.settings.liftoff_tol && self.lets_go(&report.contact.force) {
                        // A punch let go within the step: bracket the lift-off.
                        self.counters.liftoff_bisections += 1;
                        self.state.rollback(committed_multipliers);
                        step = 0.5 * inc;
                        continue;
                    }
                    if let Some(band) = band {
                        let trial = report.contact.whole_particle_force();
                        if inc > SHORTEST_LANDING && band.overshot(&trial) {
                            // Beyond the stop force: land on it instead.
                            trials.push((new_s / r, trial));
                            self.state.rollback(committed_multipliers);
                            continue;
                        }
                    }
                    let from = self.punch_displacements(s);
                    let branch = Branch::of_step(from, self.punch_displacements(new_s));
                    // Before the commit: the estimate compares the trial states
                    // with the committed ones.
                    let nq = self.geometry.n_quad();
                    let step_error = plastic_step_error::<M>(
                        &self.state.points,
                        |i| self.geometry.dv(i / nq, i % nq),
                        &mut self.state.flow_directions,
                    );
                    self.state.commit(report.u, new_s);
                    trials.clear();
                    self.counters.load_steps += 1;
                    self.counters.newton_iterations += report.iterations;
                    let rec =
                        self.record(self.history.len() + 1, &report.contact, report.iterations, branch, step_error);
                    self.history.push(rec);
                    last_increment = signed_inc;
                    match self.settings.step_tol {
                        Some(tol) => step = next_step(step, inc, step_error, tol).min(self.settings.max_step),
                        None if report.iterations <= 4 => step = (step * 1.5).min(self.settings.max_step),
                        None => {}
                    }
                    if self.settings.debug_newton {
                        trace!("step {} of {inc:.3e}: plastic step error {step_error:.3e}", self.history.len());
                    }
                    // A checkpoint may be written after this step: both the run
                    // that goes on and a run resumed from that checkpoint then
                    // start the next step from a fresh factorisation.
                    let every = self.settings.fresh_factor_every;
                    if every > 0 && self.history.len().is_multiple_of(every) {
                        self.forget_factor();
                    }
                    // What a checkpoint written by `on_step` must carry on with.
                    self.step_size = Some(step);
                    self.last_increment = last_increment;
                    if !on_step(self, &rec) {
                        return Outcome::Incomplete { reason: "interrupted".to_string() };
                    }
                    if forward {
                        if let Some(band) = band.filter(|b| b.reached(&rec.force)) {
                            return Outcome::Completed {
                                reason: format!("punch force reached {} N", crate::config::fmt_num(band.force)),
                            };
                        }
                    } else if rec.force.iter().zip(&self.planes_in_use).all(|(&f, &p)| !p || f <= 0.0) {
                        return Outcome::Completed { reason: "unloaded: every punch force is zero".to_string() };
                    }
                }
                Err(failure) => {
                    let attempt = FailedAttempt {
                        step: self.history.len() + 1,
                        from_strain: s / r,
                        increment: signed_inc,
                        retry: retried,
                        reason: failure.to_string(),
                    };
                    if self.settings.debug_newton {
                        trace!(
                            "step {} of {inc:.3e} from strain {:.5} failed{}: {}",
                            attempt.step,
                            attempt.from_strain,
                            if retried { " (the retry)" } else { "" },
                            attempt.reason
                        );
                    }
                    self.failed_attempts.push(attempt);
                    self.counters.cutbacks += 1;
                    self.forget_factor();
                    self.state.rollback(committed_multipliers);
                    if !retried {
                        step *= 0.5;
                        self.step_size = Some(step);
                    }
                    if extrapolated {
                        retry = Some(inc);
                        continue;
                    }
                    if step < self.settings.min_step {
                        return Outcome::Incomplete {
                            reason: format!(
                                "step {} at dominant strain {:.4}: {failure}; the increment fell below {:.1e}",
                                self.history.len() + 1,
                                self.state.path_parameter / r,
                                self.settings.min_step
                            ),
                        };
                    }
                }
            }
        }
    }

    /// The increment (dominant strain) from the committed state into the band
    /// `band` ([`increment_to_force`]), after the rolled-back `trials` from it;
    /// infinite where no punch force is heading there.
    fn to_stop_force(&self, band: ForceBand, last_increment: f64, trials: &[(f64, [f64; 3])]) -> f64 {
        let n = self.history.len();
        if n == 0 && trials.is_empty() {
            return f64::INFINITY;
        }
        let at = self.state.path_parameter / self.radius();
        let here = (at, self.history.last().map_or([0.0; 3], |rec| rec.force));
        // The committed state before: the last increment back.
        let before = (at - last_increment, if n >= 2 { self.history[n - 2].force } else { [0.0; 3] });
        increment_to_force(before, here, trials, band.aim()).map_or(f64::INFINITY, |x| x.max(SHORTEST_LANDING))
    }

    /// Whether the step from `s` to `new_s` leaves the direction of the last
    /// converged step (a corner of a polyline path): the predictor then starts
    /// from the converged state. The last step's direction is that of the last
    /// two recorded displacements (or of the first one from zero).
    fn turns(&self, s: f64, new_s: f64) -> bool {
        let n = self.history.len();
        let Some(last) = self.history.last() else { return false };
        let before = if n >= 2 { self.history[n - 2].displacement } else { [0.0; 3] };
        let (from, to) = (self.punch_displacements(s), self.punch_displacements(new_s));
        let d1: [f64; 3] = [0, 1, 2].map(|i| last.displacement[i] - before[i]);
        let d2: [f64; 3] = [0, 1, 2].map(|i| to[i] - from[i]);
        let dot: f64 = (0..3).map(|i| d1[i] * d2[i]).sum();
        let norms = d1.iter().map(|v| v * v).sum::<f64>().sqrt() * d2.iter().map(|v| v * v).sum::<f64>().sqrt();
        let straight = dot > (1.0 - 1e-9) * norms;
        !straight
    }

    /// Whether a punch that carries force at the committed state has none at
    /// `force` (octant punch forces of a trial state).
    fn lets_go(&self, force: &[f64; 3]) -> bool {
        let Some(last) = self.history.last() else { return false };
        (0..3).any(|i| self.planes_in_use[i] && last.force[i] > 0.0 && force[i] <= 0.0)
    }

    /// [`Simulation::follow_strains`], calling `at_each` after every strain of the
    /// list is reached.
    pub fn run_through(&mut self, strains: &[f64], mut at_each: impl FnMut(&Self)) -> Outcome {
        let mut outcome = Outcome::Completed { reason: "reached every strain of the path".into() };
        for &e in strains {
            outcome = self.follow_strains(&[e]);
            if matches!(outcome, Outcome::Incomplete { .. }) {
                break;
            }
            at_each(self);
        }
        outcome
    }

    /// Run through the given dominant strains (increasing), one load step to each
    /// (a step may still be cut back and split): another run's load path, so that
    /// two meshes or codes are compared without the difference of their adaptive
    /// step sequences. Stops at the first strain not reached. The step limit
    /// (`settings.max_step`) is restored afterwards.
    pub fn follow_strains(&mut self, strains: &[f64]) -> Outcome {
        let r = self.radius();
        let max_step = self.settings.max_step;
        let mut outcome = Outcome::Completed { reason: "reached every strain of the path".into() };
        for &e in strains {
            let inc = e - self.state.path_parameter / r;
            self.settings.max_step = inc;
            // Each strain of the path is tried in one step, whatever an earlier
            // failure did to the adaptive step size.
            self.step_size = None;
            let stop = StopCriteria::at_strain(e, usize::MAX);
            outcome = self.run(&stop, inc, |_, _| true);
            if matches!(outcome, Outcome::Incomplete { .. }) {
                break;
            }
        }
        self.settings.max_step = max_step;
        outcome
    }

    /// The state after the last converged step.
    pub fn checkpoint(&self) -> Checkpoint<M::State> {
        Checkpoint {
            u: self.state.u.clone(),
            previous_u: self.state.previous_u.clone(),
            path_parameter: self.state.path_parameter,
            committed: self.state.points.iter().map(|p| p.committed).collect(),
            multipliers: self.state.multipliers.clone(),
            flow_directions: self.state.flow_directions.clone(),
            history: self.history.clone(),
            counters: self.counters,
            step_size: self.step_size.unwrap_or(0.0),
            last_increment: self.last_increment,
            leg: self.leg,
        }
    }

    /// Continue from `c` (taken from a simulation of the same mesh and inputs).
    pub fn restore(&mut self, c: Checkpoint<M::State>) -> Result<(), String> {
        let state = &mut self.state;
        let sizes = (state.u.len(), state.points.len(), state.multipliers.len());
        let got = (c.u.len(), c.committed.len(), c.multipliers.len());
        if sizes != got || c.previous_u.as_ref().is_some_and(|p| p.len() != state.u.len()) {
            return Err(format!("sizes (DOFs, points, contact points) {got:?} do not match this mesh's {sizes:?}"));
        }
        // A checkpoint of format 3 or older has no flow directions.
        let n = c.flow_directions.len();
        if n != 0 && n != state.points.len() {
            return Err(format!("{n} flow directions for {} points", state.points.len()));
        }
        for (p, s) in state.points.iter_mut().zip(&c.committed) {
            p.committed = *s;
            p.trial = *s;
        }
        state.u = c.u;
        state.previous_u = c.previous_u;
        state.path_parameter = c.path_parameter;
        state.multipliers = c.multipliers;
        state.flow_directions = match n {
            0 => vec![[0.0; 6]; state.points.len()],
            _ => c.flow_directions,
        };
        self.history = c.history;
        self.counters = c.counters;
        self.step_size = (c.step_size > 0.0).then_some(c.step_size);
        self.last_increment = c.last_increment;
        self.leg = c.leg;
        if self.settings.substeps > 1 || self.settings.flow == FlowRule::Midpoint {
            self.rebuild_committed_gradients().map_err(|e| format!("the committed state does not assemble: {e}"))?;
        }
        Ok(())
    }

    /// Every point's committed deformation gradient, the start of its
    /// sub-steps' chord, which a checkpoint does not carry: the kernel's own
    /// gradient at the committed displacements, so the same bits as the run
    /// that wrote the checkpoint had. One residual assembly of every cell;
    /// the trial states it writes are put back to the committed ones. A point
    /// updated at its own committed state does not flow (within the return
    /// map's tolerance), so that assembly runs no sub-step and does not need
    /// the gradients it rebuilds.
    fn rebuild_committed_gradients(&mut self) -> Result<(), StepFailure> {
        let planes = self.planes(self.state.path_parameter);
        let u = self.state.u.clone();
        self.assemble_cells(&u, &planes, false, true)?;
        for p in &mut self.state.points {
            p.f_committed = p.f_trial;
            p.trial = p.committed;
        }
        Ok(())
    }

    /// Why the last failed attempt failed (for warnings).
    pub fn last_failure(&self) -> Option<&str> {
        self.failed_attempts.last().map(|f| f.reason.as_str())
    }

    /// Sizes of the linear system and its factor.
    pub fn factor_stats(&self) -> super::linear::FactorStats {
        self.solver.stats()
    }

    /// The instruction set the element kernel runs on ([`Isa`]).
    pub fn element_kernel(&self) -> Isa {
        self.isa
    }

    /// The axis permutations the linear solve is reduced by (identity first;
    /// the identity alone: the octant system is solved, `solver::symmetry`).
    pub fn symmetry_group(&self) -> Vec<symmetry::AxisPermutation> {
        self.reduction.as_ref().map_or(vec![[0, 1, 2]], |r| r.group.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::J2State;
    use crate::solver::finite::PointOutput;
    use nalgebra::Matrix3;

    /// Requirement: a stop force is aimed at along the line through the last
    /// two samples: without a trial the last committed increment's, after one
    /// the chord to it, after two the secant through both; a secant that leaves
    /// the bracket between the committed state and the nearest trial gives way
    /// to the bracket's chord, and no force heading up gives no increment.
    #[test]
    fn a_stop_force_is_aimed_at_by_the_secant_of_the_latest_samples() {
        let f = |v: f64| [v, v, 0.5 * v];
        let (before, here) = ((0.01, f(4.0)), (0.02, f(6.0)));
        // 200 N per unit strain on x: 8 N is 0.01 further.
        assert!((increment_to_force(before, here, &[], 8.0).unwrap() - 0.01).abs() < 1e-15);
        // A trial at 0.03 took x to 10 N: the chord from 6 N reaches 8 N at 0.025.
        let t1 = (0.03, f(10.0));
        assert!((increment_to_force(before, here, &[t1], 8.0).unwrap() - 0.005).abs() < 1e-15);
        // A second trial at 0.025 with 9.5 N: the secant through both trials
        // (100 N per unit strain) reaches 8 N at 0.01, behind the committed
        // state, outside the bracket: the chord from 6 N to 9.5 N is taken.
        let t2 = (0.025, f(9.5));
        assert!((increment_to_force(before, here, &[t1, t2], 8.0).unwrap() - 0.005 * 2.0 / 3.5).abs() < 1e-15);
        // Inside the bracket the secant stands: trials at 0.03 (10 N) and
        // 0.024 (8.6 N) point at 8 N at 0.0214...
        let t3 = (0.024, f(8.6));
        let x = increment_to_force(before, here, &[t1, t3], 8.0).unwrap();
        assert!((x - (0.024 - 0.6 / (1.4 / 0.006) - 0.02)).abs() < 1e-15, "{x}");
        // The first punch to get there decides: z (12 N, 400 N per unit strain)
        // reaches 16 N at 0.03, x (6 N, 200 N per unit strain) at 0.07.
        let g = |v: f64| [v, 0.0, 2.0 * v];
        assert!((increment_to_force((0.01, g(4.0)), (0.02, g(6.0)), &[], 16.0).unwrap() - 0.01).abs() < 1e-15);
        // Forces not growing: nothing to aim at.
        assert_eq!(increment_to_force((0.01, f(6.0)), (0.02, f(6.0)), &[], 8.0), None);
        assert_eq!(increment_to_force((0.01, f(7.0)), (0.02, f(6.0)), &[], 8.0), None);
    }

    /// A converged point: stress `cauchy`, plastic strain `from` → `to`.
    fn point(cauchy: Matrix3<f64>, from: f64, to: f64) -> MaterialPoint {
        let state = |eqps| J2State { eqps, ..Default::default() };
        MaterialPoint {
            committed: state(from),
            trial: state(to),
            output: PointOutput { cauchy, j: 1.0 },
            ..Default::default()
        }
    }

    /// Requirement: the step-error estimate is zero for a radial (proportional)
    /// stress path, half the change of the unit flow direction for a rotated one,
    /// weighted by volume × plastic increment; points without plastic flow and
    /// the stress's spherical part do not count; the directions are updated to the
    /// step's end.
    #[test]
    fn the_step_error_is_the_weighted_half_change_of_the_flow_direction() {
        let shear = |i: usize, j: usize| {
            let mut m = Matrix3::zeros();
            (m[(i, j)], m[(j, i)]) = (50.0, 50.0);
            m
        };
        let pressure = Matrix3::identity() * -80.0;
        let xy = deviatoric_direction(&shear(0, 1));
        let mut directions = [xy; 3];
        // Point 0: the same direction, doubled stress plus a pressure: radial.
        let radial = [point(shear(0, 1) * 2.0 + pressure, 0.1, 0.2)];
        let volume = |_| 2.0;
        assert_eq!(plastic_step_error::<J2Hencky>(&radial, volume, &mut directions[..1]), 0.0);
        // Point 1: rotated from xy to yz shear, |N_n+1 − N_n| = √2, with weight
        // 2 × 0.1; point 2: rotated but elastic (no weight). η = ½ √2.
        let mut directions = [xy; 3];
        let pts = [point(shear(0, 1), 0.1, 0.1), point(shear(1, 2), 0.2, 0.3), point(shear(0, 2), 0.4, 0.4)];
        let eta = plastic_step_error::<J2Hencky>(&pts, volume, &mut directions);
        assert!((eta - 0.5 * 2f64.sqrt()).abs() < 1e-15, "{eta}");
        assert_eq!(directions[1], deviatoric_direction(&shear(1, 2)));
        assert_eq!(directions[2], deviatoric_direction(&shear(0, 2)));
        // Both weights count: the rotated point (volume 1, increment 0.1) beside
        // a radial one (volume 3, increment 0.2) gives ½ √2 · 0.1 / (0.1 + 0.6).
        let mut directions = [xy; 2];
        let pts = [point(shear(1, 2), 0.2, 0.3), point(shear(0, 1) * 3.0, 0.1, 0.3)];
        let eta = plastic_step_error::<J2Hencky>(&pts, |i| 1.0 + 2.0 * i as f64, &mut directions);
        assert!((eta - 0.5 * 2f64.sqrt() * 0.1 / 0.7).abs() < 1e-15, "{eta}");
        // No plastic flow anywhere: zero.
        let elastic = [point(shear(1, 2), 0.3, 0.3)];
        assert_eq!(plastic_step_error::<J2Hencky>(&elastic, volume, &mut directions[..1]), 0.0);
    }
}
