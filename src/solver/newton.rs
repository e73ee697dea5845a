//! One load step's equilibrium: damped Newton with a line search on `‖R‖`, the
//! factor-reuse gate, and the augmented-Lagrangian (Uzawa) rounds around it.
//!
//! At fixed punch planes, from a start `u₀`:
//! 1. assemble `K`, `R = f_int + f_contact`, apply the symmetry rollers;
//! 2. solve `K Δu = −R` (far from convergence, with the damped tangent
//!    `K + μ diag K` of `SolverSettings::newton_damping`), by CG preconditioned
//!    with the last factor when the gate
//!    allows it (same step unless the factor is carried, a contact set within
//!    `krylov_max_switched` contacts of the factor's, residual ratio below
//!    `krylov_reuse_ratio`), else by a fresh factorisation (symbolic analysis
//!    reused), solved directly, or, for the single-precision factor
//!    (`Method::Cholesky32`, the default), by CG on the double-precision `K`
//!    with that factor as preconditioner (1–2 iterations). With the midpoint
//!    rule, the corrections after one below the residual ratio 1e-2 assemble
//!    the update's exact tangent (`SolverSettings::exact_midpoint_tail`), which
//!    is not symmetric: GMRES instead of CG, and a fresh factorisation is of
//!    its symmetric part `(K + Kᵀ)/2` (an indefinite one fails the attempt,
//!    as an indefinite symmetric tangent does);
//! 3. line search: the full step unless the trial is rejected
//!    ([`super::settings::LineSearch`]: `‖R‖` grew, and with the energy rule
//!    also the potential's slope along the correction exceeds half its initial
//!    magnitude), halving down to 1/16;
//! 4. converged when `‖R‖ ≤ tol_r · max(‖f_contact‖, f_floor)`, the last
//!    correction is below `tol_u R`, and the contact set did not change (an
//!    iterate after a correction below `tol_u R` is assembled without its
//!    tangent first: the test does not need it, and the converged iterate's
//!    tangent would go unused);
//! 5. then, if the largest penetration exceeds `pen_tol R`, the multipliers take
//!    the pressures (`λ ← p`) and Newton starts again (an Uzawa round).
//!
//! The result is a [`NewtonReport`] or a typed [`StepFailure`]; nothing is
//! committed here (the caller commits or rolls back the run state).

use std::time::Instant;

use crate::contact::{ContactLoad, ContactSummary, Planes};
use crate::material::{permute_tensor, Material};

use super::assembly::{apply_constraints, Tangent};
use super::finite::{cell_kernel, CellModel, MaterialPoint, PointOutput};
use super::krylov;
use super::linear::LinearError;
use super::settings::StepFailure;
use super::sparse::FaceLocal;
use super::stepper::Simulation;
use super::symmetry::{AxisPermutation, CellMirror};

/// The residual ratio `‖R‖ / ref` above which a correction solves the damped
/// tangent (`SolverSettings::newton_damping`): outside the quadratic tail (the
/// value the reuse gate's `krylov_reuse_ratio` has by default, but not tied to
/// it). At and below it Newton is undamped and converges quadratically.
const DAMPING_RATIO: f64 = 1e-2;

/// CG iterations allowed on a correction preconditioned with a fresh
/// single-precision factor before the step counts as failed.
const SINGLE_PRECISION_CG_LIMIT: usize = 50;

/// A converged step: the displacement, Newton iterations (all Uzawa rounds) and
/// the contact state at it.
#[derive(Debug, Clone)]
pub struct NewtonReport {
    pub u: Vec<f64>,
    pub iterations: usize,
    pub contact: ContactSummary,
}

/// Work arrays of the Newton loop, allocated once per simulation: the tangent
/// values (in the assembler's pattern; empty with the mirror reduction, whose
/// tangent is assembled straight into `reduced_tangent`), the residual, the right-hand side /
/// correction, the line-search base point, CG's vectors, and the contacts of
/// the tangent in the work arrays and of the one in the factorisation.
pub struct NewtonWork {
    pub tangent: Vec<f64>,
    pub residual: Vec<f64>,
    rhs: Vec<f64>,
    base: Vec<f64>,
    cg: krylov::CgWorkspace,
    /// The pressed contact points of the tangent in `tangent` and of the one in
    /// the factorisation, each `point << 8 | plane bits`, in point order.
    tangent_contacts: Vec<u64>,
    factor_contacts: Vec<u64>,
    /// Whether the factorisation may be reused (`false`: the next correction
    /// factorises).
    reusable: bool,
    /// The reduced tangent and right-hand side (`solver::symmetry`), empty when
    /// the octant system is solved.
    pub(crate) reduced_tangent: Vec<f64>,
    reduced_rhs: Vec<f64>,
    /// For a tangent that is not symmetric (the midpoint rule's): the position
    /// of each entry's transpose in the solved pattern and the symmetric part
    /// `(K + Kᵀ) / 2` that is factorised; `None` for a symmetric tangent.
    symmetric_part: Option<(Vec<usize>, Vec<f64>)>,
    gmres: krylov::GmresWorkspace,
    /// Whether the next assembly's tangent is the midpoint rule's exact one
    /// (set in the quadratic tail when `symmetric_part` is in use), and
    /// whether the tangent in the work arrays is.
    exact_tangent: bool,
    tangent_is_exact: bool,
}

impl NewtonWork {
    /// Work arrays for an octant system of `n_dofs` and `nnz` entries, and a
    /// reduced one of `reduced = (dofs, entries)` if the symmetry is used.
    pub fn new(n_dofs: usize, nnz: usize, reduced: Option<(usize, usize)>) -> Self {
        let (reduced_dofs, reduced_nnz) = reduced.unwrap_or((0, 0));
        NewtonWork {
            // The reduced system's tangent is assembled directly: no octant matrix.
            tangent: vec![0.0; if reduced.is_some() { 0 } else { nnz }],
            residual: vec![0.0; n_dofs],
            rhs: vec![0.0; n_dofs],
            base: vec![0.0; n_dofs],
            cg: krylov::CgWorkspace::default(),
            tangent_contacts: Vec::new(),
            factor_contacts: Vec::new(),
            reusable: false,
            reduced_tangent: vec![0.0; reduced_nnz],
            reduced_rhs: vec![0.0; reduced_dofs],
            symmetric_part: None,
            gmres: krylov::GmresWorkspace::default(),
            exact_tangent: false,
            tangent_is_exact: false,
        }
    }

    /// Solve a tangent that is not symmetric, in `pattern` (the solved one):
    /// factorise its symmetric part, and solve every correction by GMRES on
    /// the tangent with that factor as the preconditioner.
    pub fn use_symmetric_part(&mut self, pattern: &super::sparse::Pattern) {
        self.symmetric_part = Some((pattern.transpose_positions(), vec![0.0; pattern.nnz()]));
    }
}

/// How many entries two contact lists in increasing order (`point << 8 |
/// plane bits`) do not share: a point pressed in one and not the other counts
/// one, a point pressed by other planes two.
fn switched(a: &[u64], b: &[u64]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Equal => (i, j) = (i + 1, j + 1),
            std::cmp::Ordering::Less => (i, n) = (i + 1, n + 1),
            std::cmp::Ordering::Greater => (j, n) = (j + 1, n + 1),
        }
    }
    n + (a.len() - i) + (b.len() - j)
}

/// Set every image cell's trial states and outputs to its representative's,
/// mirrored (`solver::symmetry::CellMirror`).
fn mirror_points<M: Material>(points: &mut [MaterialPoint<M::State>], cells: &CellMirror, group: &[AxisPermutation]) {
    let nq = cells.n_quad;
    for (c, source) in cells.source.iter().enumerate() {
        let Some((rep, g)) = *source else { continue };
        let p = &group[g];
        for q in 0..nq {
            let from = &points[rep * nq + cells.point_of[c * nq + q]];
            let (trial, output) = (M::mirror_state(&from.trial, p), from.output);
            let to = &mut points[c * nq + q];
            to.trial = trial;
            to.output = PointOutput { cauchy: permute_tensor(&output.cauchy, p), j: output.j };
        }
    }
}

/// The damping of a correction made at residual ratio `ratio`: the settings'
/// `mu` outside the quadratic tail (`ratio > DAMPING_RATIO`), none in it.
fn correction_damping(mu: f64, ratio: f64) -> f64 {
    if ratio > DAMPING_RATIO {
        mu
    } else {
        0.0
    }
}

/// `K ← K + μ diag K`: the diagonal entries (positions `diag` in the values)
/// scaled by `1 + μ`; nothing for `μ = 0`.
///
/// Levenberg–Marquardt damping of a Newton correction, `(K + μ diag K) Δu = −R`.
/// It leaves the solution alone (a converged iterate is one of `R = 0`, and the
/// tail is undamped) and changes only the path to it: a mode whose stiffness is
/// below about `μ` times its diagonal is cut back, the others hardly move. With
/// CA's slight hardening (`dσ_y/dε̄p` of a few MPa against E = 4 000 MPa) a nearly
/// fully plastic particle has such modes, and a correction along them overshoots
/// by far more than the step (corrections of 1e-2 R in steps of 2e-3 R), inverts
/// elements at the patch edge or stalls; `μ = 1e-3`, about the ratio of that
/// hardening to E, removes most of those failed attempts on `medium` (16 → 6
/// cutbacks over the nine Paper III ratios), not on `paper` (63 → 64;
/// docs/performance.md, "Damped corrections far from convergence").
fn damp_diagonal(diag: &[usize], values: &mut [f64], mu: f64) {
    if mu != 0.0 {
        for &p in diag {
            values[p] *= 1.0 + mu;
        }
    }
}

impl<M: Material> Simulation<'_, M> {
    /// The contact load of the current multipliers for the planes `planes`.
    pub(crate) fn contact_load(&self, planes: &Planes) -> ContactLoad<'_> {
        ContactLoad { planes: *planes, penalty: self.penalty, multipliers: &self.state.multipliers }
    }

    /// Assemble `R` (and `K`) at `u` into the work arrays; trial states are written.
    ///
    /// With the mirror reduction and its cell orbits (`solver::symmetry`), only
    /// the representative cells are integrated, each `|G|` times, so that the
    /// work arrays hold what the reduction needs (`Tᵀ` of them is `Tᵀ R` of the
    /// whole octant) but not the octant's own residual; the image cells' material
    /// points are then the representatives' mirrored.
    pub(crate) fn assemble(
        &mut self,
        u: &[f64],
        planes: &Planes,
        tangent: bool,
    ) -> Result<ContactSummary, StepFailure> {
        self.assemble_cells(u, planes, tangent, false)
    }

    /// [`Self::assemble`], every cell integrated once if `whole` (the octant's own
    /// residual, for the rollers' reactions).
    pub(crate) fn assemble_cells(
        &mut self,
        u: &[f64],
        planes: &Planes,
        tangent: bool,
        whole: bool,
    ) -> Result<ContactSummary, StepFailure> {
        let t0 = Instant::now();
        let model = CellModel {
            geometry: &self.geometry,
            material: &self.material,
            element: self.settings.element,
            isa: self.isa,
            substeps: self.settings.substeps,
            flow: self.settings.flow,
            exact_tangent: self.work.exact_tangent,
        };
        let asm = &self.assembler;
        let npe = self.mesh.kind.nodes();
        let work = &mut self.work;
        if tangent {
            work.tangent_is_exact = model.exact_midpoint_tangent();
        }
        let mirror = match (&self.reduction, whole) {
            (Some(r), false) => r.cells.as_ref().map(|cells| (cells, &r.group[..])),
            _ => None,
        };
        // A representative stands for its whole orbit.
        let weight = mirror.map_or(1.0, |(_, group)| group.len() as f64);
        // With the mirror reduction the tangent goes straight into `Tᵀ K T`.
        assert!(!(whole && tangent), "a whole assembly is of the residual only");
        let matrix = match (tangent, &self.reduction) {
            (false, _) => None,
            (true, Some(r)) => {
                Some(Tangent::Mapped { values: &mut work.reduced_tangent, pattern: &r.pattern, map: &r.cell_scatter })
            }
            (true, None) => Some(Tangent::Own(&mut work.tangent)),
        };
        let result = asm.assemble(
            mirror.map(|(cells, _)| &cells.is_image[..]),
            &mut self.state.points,
            self.geometry.n_quad(),
            |c, pts, local| {
                let mut ue = [0.0; 30];
                asm.gather(c, u, &mut ue[..3 * npe]);
                cell_kernel(&model, c, &ue[..3 * npe], pts, local, tangent)?;
                if weight != 1.0 {
                    if tangent {
                        local.stiffness.iter_mut().for_each(|v| *v *= weight);
                    }
                    local.residual.iter_mut().for_each(|v| *v *= weight);
                }
                Ok(())
            },
            matrix,
            &mut work.residual,
        );
        if let (Some((cells, group)), Ok(())) = (mirror, &result) {
            mirror_points::<M>(&mut self.state.points, cells, group);
        }
        self.timing.assembly_s += t0.elapsed().as_secs_f64();
        match tangent {
            true => self.timing.tangent_assemblies += 1,
            false => self.timing.residual_assemblies += 1,
        }
        if let Err((c, failure)) = result {
            return Err(StepFailure::Material { element: self.mesh.cell_tags[c], failure });
        }
        let t1 = Instant::now();
        let load = ContactLoad { planes: *planes, penalty: self.penalty, multipliers: &self.state.multipliers };
        let (pattern, blocks) = (&asm.pattern, &self.contact_blocks);
        // The contact blocks go where the cells' tangent went.
        let (mut matrix, mut reduced) = match (tangent, &self.reduced_contact_blocks) {
            (false, _) => (None, None),
            (true, Some(map)) => (None, Some((map, &mut work.reduced_tangent[..]))),
            (true, None) => (Some(&mut work.tangent[..]), None),
        };
        let residual = &mut work.residual;
        let contacts = &mut work.tangent_contacts;
        if tangent {
            contacts.clear();
        }
        let summary = self.contact.evaluate(&self.mesh.coords, u, &load, tangent, |c| {
            if tangent {
                contacts.push((c.point as u64) << 8 | u64::from(c.planes));
            }
            let local = FaceLocal { face: c.face, nodes: c.nodes, residual: c.residual, tangent: c.tangent };
            blocks.add(pattern, &local, matrix.as_deref_mut(), residual);
            if let (Some((map, values)), Some(k)) = (reduced.as_mut(), c.tangent) {
                map.add_all(c.face, k, values);
            }
        });
        self.timing.contact_s += t1.elapsed().as_secs_f64();
        Ok(summary)
    }

    /// `‖R‖` on the free DOFs; with the mirror reduction, of the residual's
    /// symmetric part (`solver::symmetry::Reduction::symmetric_norm`: the same
    /// for a symmetric residual, without the round-off no symmetric correction
    /// can remove).
    fn residual_norm(&self) -> f64 {
        if let Some(reduction) = &self.reduction {
            return reduction.symmetric_norm(&self.work.residual);
        }
        self.work.residual.iter().zip(&self.dofs.fixed).filter(|(_, &f)| !f).map(|(v, _)| v * v).sum::<f64>().sqrt()
    }

    /// No factor to reuse: the next correction factorises.
    pub(crate) fn forget_factor(&mut self) {
        self.work.reusable = false;
    }

    /// Try to solve `K du = rhs` (the constrained tangent in the work arrays,
    /// Newton residual ratio `ratio`) by CG preconditioned with the last
    /// factorisation; on success `rhs` holds `du`. `false` (reuse disabled, no
    /// factor of a tangent with this contact set or one within
    /// `krylov_max_switched` contacts of it, residual not yet in the quadratic
    /// tail, CG indefinite or too slow) means the caller factorises.
    ///
    /// The gate is what makes reuse pay: a contact point changing state changes
    /// `K` by a penalty term `ε N Nᵀ` with `ε` ≈ 3000 E/R, a large eigenvalue
    /// shift CG needs about one iteration per changed point to absorb, whereas in
    /// the tail the tangent changes only through the plastic flow of one Newton
    /// correction and CG converges in a few iterations.
    fn solve_reusing_factor(&mut self, rhs: &mut [f64], ratio: f64) -> bool {
        let max_iterations = self.settings.krylov_max_iterations;
        if max_iterations == 0
            || !self.solver.is_factorized()
            || !self.work.reusable
            || switched(&self.work.factor_contacts, &self.work.tangent_contacts) > self.settings.krylov_max_switched
            || ratio > self.settings.krylov_reuse_ratio
        {
            return false;
        }
        let solved = self.cg_with_factor(rhs, ratio, max_iterations);
        self.counters.reused_factorizations += usize::from(solved);
        solved
    }

    /// CG on the tangent in the work arrays preconditioned with the current factor,
    /// to the tolerance described in [`Self::solve_reusing_factor`]; on success
    /// `rhs` holds the solution.
    fn cg_with_factor(&mut self, rhs: &mut [f64], ratio: f64, max_iterations: usize) -> bool {
        // The correction needs a linear residual well below the Newton tolerance,
        // not below 1e-8 of a residual that is already small: `0.1 tol_r ref`
        // (absolute), as a fraction of `‖rhs‖ = ratio ref`, never looser than 1e-2.
        let krylov_tol = self.settings.krylov_tol.max((0.1 * self.settings.residual_tol / ratio).min(1e-2));
        let t0 = Instant::now();
        let mut solve_s = 0.0;
        let (pattern, k) = match &self.reduction {
            Some(reduction) => (&reduction.pattern, &self.work.reduced_tangent),
            None => (&self.assembler.pattern, &self.work.tangent),
        };
        let solver = &mut self.solver;
        let precondition = |z: &mut [f64]| {
            let t = Instant::now();
            let ok = solver.solve(z).is_ok();
            solve_s += t.elapsed().as_secs_f64();
            ok
        };
        let matvec = |v: &[f64], out: &mut [f64]| pattern.matvec(k, v, out);
        let symmetric = !self.work.tangent_is_exact;
        let result = match symmetric {
            true => krylov::pcg(&mut self.work.cg, rhs, krylov_tol, max_iterations, matvec, precondition),
            false => krylov::gmres(&mut self.work.gmres, rhs, krylov_tol, max_iterations, matvec, precondition),
        };
        self.timing.solve_s += solve_s;
        self.timing.krylov_s += t0.elapsed().as_secs_f64() - solve_s;
        if self.settings.debug_newton {
            trace!("    {}: {result:?}", if symmetric { "cg" } else { "gmres" });
        }
        let (x, iterations) = match symmetric {
            true => (&self.work.cg.x, self.work.cg.iterations),
            false => (&self.work.gmres.x, self.work.gmres.iterations),
        };
        self.counters.krylov_iterations += iterations;
        if result.is_ok() {
            rhs.copy_from_slice(x);
        }
        result.is_ok()
    }

    /// Solve `K du = rhs` for the Newton correction (the tangent in the work
    /// arrays, residual ratio `ratio`); on success `rhs`
    /// holds `du`, zero on the rollers. The octant system gets its rollers by
    /// value changes; with the symmetry (`solver::symmetry`) the reduced system
    /// `Tᵀ K T dv = Tᵀ rhs` is solved instead and `du = T dv`.
    fn solve_correction(&mut self, rhs: &mut [f64], ratio: f64) -> Result<(), StepFailure> {
        let damping = correction_damping(self.settings.newton_damping, ratio);
        let Some(reduction) = &self.reduction else {
            apply_constraints(&self.assembler.pattern, &mut self.work.tangent, rhs, &self.dofs.fixed);
            damp_diagonal(&self.assembler.pattern.diag, &mut self.work.tangent, damping);
            return self.solve_system(rhs, ratio);
        };
        damp_diagonal(&reduction.pattern.diag, &mut self.work.reduced_tangent, damping);
        let mut reduced = std::mem::take(&mut self.work.reduced_rhs);
        reduction.reduce_vector(rhs, &mut reduced);
        let result = self.solve_system(&mut reduced, ratio);
        if let Some(reduction) = &self.reduction {
            reduction.expand(&reduced, rhs);
        }
        self.work.reduced_rhs = reduced;
        result
    }

    /// Solve the system the Newton loop factorises (the constrained octant
    /// tangent, or the reduced one) for `rhs` in place: by CG with the last
    /// factor when the gate allows it, else by a fresh factorisation.
    fn solve_system(&mut self, rhs: &mut [f64], ratio: f64) -> Result<(), StepFailure> {
        if self.solve_reusing_factor(rhs, ratio) {
            return Ok(());
        }
        let t0 = Instant::now();
        let values = if self.reduction.is_some() { &self.work.reduced_tangent } else { &self.work.tangent };
        match (&mut self.work.symmetric_part, self.work.tangent_is_exact) {
            (Some((transpose, part)), true) => {
                part.iter_mut().zip(transpose.iter()).zip(values).for_each(|((s, &t), v)| *s = 0.5 * (v + values[t]));
                self.solver.factorize(part)?
            }
            _ => self.solver.factorize(values)?,
        }
        self.work.factor_contacts.clone_from(&self.work.tangent_contacts);
        self.work.reusable = true;
        self.counters.factorizations += 1;
        self.timing.factorization_s += t0.elapsed().as_secs_f64();
        if self.solver.preconditions_only() || self.work.tangent_is_exact {
            // A single-precision factor is a preconditioner only: CG on the
            // double-precision tangent (1–2 iterations, measured); so is the
            // factor of an exact midpoint tangent's symmetric part (GMRES on
            // the tangent: 2–9 iterations a correction with a fresh or an
            // earlier factor on `coarse` 5:5:2, measured).
            if !self.cg_with_factor(rhs, ratio, SINGLE_PRECISION_CG_LIMIT) {
                return Err(StepFailure::Linear(LinearError::Internal(
                    "the Krylov solve preconditioned with a fresh factor did not converge".into(),
                )));
            }
        } else {
            let t1 = Instant::now();
            self.solver.solve(rhs)?;
            self.timing.solve_s += t1.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// Solve the equilibrium at the planes `planes`, starting from `u`.
    pub(crate) fn solve_step(&mut self, mut u: Vec<f64>, planes: &Planes) -> Result<NewtonReport, StepFailure> {
        let r_len = self.radius();
        let floor = 1e-6 * self.material.initial_yield() * r_len * r_len;
        let mut iterations = 0;
        self.newton_trace.clear();
        // Reuse stays within a step unless the factor is carried
        // (`SolverSettings::carry_factor`, which the stepper drops at checkpoint
        // steps): a step's corrections then depend only on the state it starts
        // from, so a run resumed from a checkpoint is bit-identical.
        if !self.settings.carry_factor {
            self.forget_factor();
        }
        'uzawa: for round in 0..self.settings.max_uzawa {
            self.counters.uzawa_rounds += usize::from(round > 0);
            self.work.exact_tangent = false;
            let mut summary = self.assemble(&u, planes, true)?;
            let mut prev_signature = u64::MAX;
            let mut last_du = f64::INFINITY;
            // Whether the residual at `u` was assembled without its tangent (a
            // probe of a likely converged iterate, see below).
            let mut tangent_missing = false;
            for it in 0..self.settings.max_newton {
                let norm = self.residual_norm();
                if !norm.is_finite() {
                    return Err(StepFailure::NotFinite);
                }
                let contact_norm = summary.force.iter().map(|f| f * f).sum::<f64>().sqrt();
                let reference = contact_norm.max(floor);
                let ratio = norm / reference;
                self.newton_trace.push(ratio);
                if self.settings.debug_newton {
                    trace!(
                        "  uzawa {round} it {it}: |R|/ref {ratio:.3e} du {last_du:.3e} active {} changed {} pen {:.3e}",
                        summary.active,
                        summary.signature != prev_signature,
                        summary.max_penetration
                    );
                }
                // Settled: the contact set at u is the one of the previous iterate, or
                // the residual (which is evaluated with u's own contact set) is already
                // far below the tolerance.
                let settled = summary.signature == prev_signature || ratio <= 1e-2 * self.settings.residual_tol;
                if it > 0
                    && ratio <= self.settings.residual_tol
                    && last_du <= self.settings.increment_tol * r_len
                    && settled
                {
                    if summary.max_penetration <= self.settings.penetration_tol * r_len {
                        return Ok(NewtonReport { u, iterations, contact: summary });
                    }
                    self.state.multipliers = self.contact.pressures(&self.mesh.coords, &u, &self.contact_load(planes));
                    continue 'uzawa;
                }
                if it + 1 == self.settings.max_newton {
                    return Err(StepFailure::NotConverged { iterations: it + 1, ratio });
                }
                if tangent_missing {
                    // The probe did not converge: the same residual again, with its
                    // tangent (the residual and contact state are those of the probe).
                    summary = self.assemble(&u, planes, true)?;
                    tangent_missing = false;
                }
                // Newton correction, in the work vector taken out of `self` for the
                // iteration and put back after it (an error return leaves it empty;
                // the `resize` then restores it).
                let mut rhs = std::mem::take(&mut self.work.rhs);
                rhs.resize(self.work.residual.len(), 0.0);
                for (d, v) in rhs.iter_mut().zip(&self.work.residual) {
                    *d = -v;
                }
                self.solve_correction(&mut rhs, ratio)?;
                iterations += 1;
                // In the quadratic tail the midpoint rule's exact tangent keeps
                // Newton quadratic (its symmetric approximation converges
                // linearly, at about 0.1 a correction); farther out the
                // symmetric one, whose factor is the robust one.
                self.work.exact_tangent = self.work.symmetric_part.is_some() && ratio <= DAMPING_RATIO;
                // Line search on ‖R‖: full step unless the residual grows. Only the
                // full step assembles the tangent with the residual; a shorter
                // accepted step is assembled again with it (a rejected trial costs
                // a residual, not a tangent).
                //
                // A correction below the increment tolerance is most likely the
                // last one: the iterate after it is then assembled without the
                // tangent, which the convergence test does not need (an iterate
                // that does not converge after all is assembled again with it).
                let mut s = 1.0;
                // The potential's slope along the correction at `u` (the rollers'
                // entries of `rhs` are zero; with the mirror reduction `rhs = T dv`
                // and `Tᵀ` of the work residual is `Tᵀ R`, so the product is the
                // octant's).
                let slope0 = krylov::dot(&rhs, &self.work.residual);
                let mut base = std::mem::take(&mut self.work.base);
                base.clear();
                base.extend_from_slice(&u);
                prev_signature = summary.signature;
                let correction = rhs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let probe = self.settings.probe_without_tangent && correction <= self.settings.increment_tol * r_len;
                loop {
                    for d in 0..u.len() {
                        u[d] = base[d] + s * rhs[d];
                    }
                    match self.assemble(&u, planes, s == 1.0 && !probe) {
                        Ok(sm) => {
                            summary = sm;
                            let new_norm = self.residual_norm();
                            let slope = krylov::dot(&rhs, &self.work.residual);
                            let accepted = self.settings.line_search.accepts(norm, new_norm, slope0, slope);
                            if accepted || (new_norm.is_finite() && (s < 0.1 || norm / reference < 1e-3)) {
                                break;
                            }
                        }
                        Err(e) if s < 0.1 => return Err(e),
                        Err(_) => {}
                    }
                    s *= 0.5;
                }
                if s < 1.0 {
                    summary = self.assemble(&u, planes, true)?;
                } else {
                    tangent_missing = probe;
                }
                last_du = s * correction;
                (self.work.rhs, self.work.base) = (rhs, base);
                if self.settings.debug_newton && s < 1.0 {
                    trace!("    line search step {s}");
                }
            }
        }
        let penetration = self.assemble(&u, planes, false).map(|s| s.max_penetration).unwrap_or(f64::NAN);
        Err(StepFailure::Uzawa { penetration })
    }
}

#[cfg(test)]
mod tests {
    use super::{correction_damping, damp_diagonal, switched, DAMPING_RATIO};

    /// Requirement: only corrections outside the quadratic tail are damped, so
    /// that Newton keeps its quadratic rate where it converges; and the damping
    /// scales the diagonal entries, and only them, by `1 + μ` (nothing for 0).
    #[test]
    fn only_corrections_outside_the_tail_are_damped_and_only_on_the_diagonal() {
        assert_eq!(correction_damping(1e-3, 0.3), 1e-3);
        assert_eq!(correction_damping(1e-3, 1.01 * DAMPING_RATIO), 1e-3);
        assert_eq!(correction_damping(1e-3, DAMPING_RATIO), 0.0);
        assert_eq!(correction_damping(1e-3, 1e-6), 0.0);
        assert_eq!(correction_damping(0.0, 0.3), 0.0);
        let (diag, mut values) = ([0usize, 3], vec![2.0, 5.0, 7.0, 4.0]);
        damp_diagonal(&diag, &mut values, 0.5);
        assert_eq!(values, [3.0, 5.0, 7.0, 6.0]);
        damp_diagonal(&diag, &mut values, 0.0);
        assert_eq!(values, [3.0, 5.0, 7.0, 6.0]);
    }

    /// Requirement: the reuse gate counts the contacts two tangents do not share,
    /// whichever list is longer and wherever the differences lie.
    #[test]
    fn switched_contacts_are_the_entries_two_lists_do_not_share() {
        let a = [1 << 8 | 1, 2 << 8 | 1, 5 << 8 | 4];
        assert_eq!(switched(&a, &a), 0);
        assert_eq!(switched(&a, &[]), 3);
        assert_eq!(switched(&[], &a), 3);
        // Point 3 enters, point 5 is pressed by another plane: 1 + 2.
        let b = [1 << 8 | 1, 2 << 8 | 1, 3 << 8 | 1, 5 << 8 | 2];
        assert_eq!(switched(&a, &b), 3);
        assert_eq!(switched(&b, &a), 3);
    }
}
