//! Step accuracy (docs/verification.md, "Step accuracy"): the punch forces against
//! the step-converged curve on `coarse`.
//!
//! The reference, `tests/fixtures/step-converged-coarse.csv`, is the Richardson
//! extrapolation (first order, the order the study measured: 0.6–1.5, mostly
//! ≈ 1) of runs with uniform steps of 0.001 and 0.0005 through the study
//! strains (`examples/step_study`, raw results in `reference/step-convergence/`).
//! Its own uncertainty, the difference to an extrapolation with the observed
//! order, is below 0.15 %.

mod common;

use triaxfem::config::MaterialParams;
use triaxfem::mesh::Mesh;
use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StopCriteria};

/// The reference forces of `ratio` at its study strains: `(strain, [fx, fy, fz])`.
fn reference(ratio: &str) -> Vec<(f64, [f64; 3])> {
    let text = std::fs::read_to_string(common::fixture_path("step-converged-coarse.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter_map(|line| {
            let v: Vec<&str> = line.split(',').collect();
            (v[0] == ratio).then(|| {
                let x: Vec<f64> = v[1..].iter().map(|s| s.parse().unwrap()).collect();
                (x[0], [x[1], x[2], x[3]])
            })
        })
        .collect()
}

/// Run CA on `coarse` at `ratio` with the largest step `max_step` (first step
/// 1/40 of the way to D = 0.95, as a run), landing on the reference strains up
/// to `until`; the largest relative force error over those strains and punches.
fn largest_error(ratio: &str, max_step: f64, until: f64) -> f64 {
    study_with(ratio, SolverSettings { max_step, ..Default::default() }, until).worst
}

/// What [`study_with`] measured: the largest relative force error, the forces
/// at the reference strains and the run's Newton iterations.
struct Study {
    worst: f64,
    forces: Vec<[f64; 3]>,
    newton_iterations: usize,
}

/// The run of [`largest_error`] with the solver settings `settings`, with its
/// forces and counts.
fn study_with(ratio: &str, settings: SolverSettings, until: f64) -> Study {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let material = MaterialParams::preset("ca").unwrap().model();
    let settings = SolverSettings { threads: 2, ..settings };
    let mut sim = Simulation::new(&mesh, material, ratio.parse().unwrap(), false, settings).unwrap();
    let to_density = StopCriteria { relative_density: Some(0.95), ..StopCriteria::end_of_path(100_000) };
    let (end, _) = sim.target_strain(&to_density);
    // The reference's last strain is that of D = 0.95, written to 6 decimals.
    let marks: Vec<(f64, [f64; 3])> = reference(ratio)
        .into_iter()
        .map(|(e, f)| (if (e - end).abs() < 1e-5 { end } else { e }, f))
        .filter(|(e, _)| *e <= until + 1e-9)
        .collect();
    let strains: Vec<f64> = marks.iter().map(|m| m.0).collect();
    sim.set_marks(&strains);
    let stop = StopCriteria { dominant_strain: Some(until.min(end)), ..to_density };
    let outcome = sim.run(&stop, end / 40.0, |_, _| true);
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    let mut worst = 0.0f64;
    let mut forces = Vec::new();
    for (e, reference) in marks {
        let rec = sim.history.iter().find(|r| (r.dominant_strain() - e).abs() < 1e-9).expect("a step at each mark");
        forces.push(rec.force);
        for i in 0..3 {
            let error = (rec.force[i] - reference[i]) / reference[i];
            eprintln!(
                "{ratio} ε = {e:.4} axis {i}: {:.1} vs {:.1} N, {:+.3} %",
                rec.force[i],
                reference[i],
                100.0 * error
            );
            worst = worst.max(error.abs());
        }
    }
    Study { worst, forces, newton_iterations: sim.counters.newton_iterations }
}

/// Requirement (issue 16): with steps of at most 0.0005, every punch force is
/// within 0.5 % of the step-converged solution. 5:5:5 is the case with the
/// largest step error in the study (−0.39 % at ε = 0.05 at this step); checked
/// at 0.02 and 0.05, where the error of a step is made within the few
/// hundredths of strain before (the study's split runs).
#[test]
fn steps_of_half_a_thousandth_keep_forces_within_half_a_percent_of_the_converged_curve() {
    let worst = largest_error("5:5:5", 0.0005, 0.05);
    assert!(worst <= 5e-3, "largest force error {:.3} %", 100.0 * worst);
}

/// Requirement (issue 16, the guard of the default): the default stepping
/// (steps up to 0.01, grown after easy Newton solves) stays within the error the
/// study measured for it on 5:5:5 to D = 0.95 (at most 3.84 %, at D = 0.95;
/// 3.16 % at ε = 0.05), with the reference's own 0.15 % added: a coarser step
/// policy fails here, a finer one passes.
#[test]
fn the_default_stepping_keeps_the_step_error_the_study_measured() {
    let worst = largest_error("5:5:5", SolverSettings::default().max_step, 1.0);
    assert!(worst <= 0.0384 + 0.0015, "largest force error {:.3} %", 100.0 * worst);
}

/// Requirement (issue 16, steps chosen by error): with `--step-tol 0.008`, the
/// tolerance the study recommends for 0.5 %, the steps are sized by the plastic
/// step-error estimate and every punch force stays close to the step-converged
/// curve at all five strains to D = 0.95. The study (docs/verification.md,
/// "Error-controlled steps") measured at most 0.28 % on 5:5:5 (0.39 % on 5:5:2
/// and 5:1:1, which take four times as long); the bound is that plus the
/// reference's own 0.15 %, so an estimate half as large fails (`--step-tol
/// 0.016`, which it amounts to, measured 0.57 %).
#[test]
fn error_controlled_steps_keep_every_force_within_the_error_the_study_measured() {
    let settings = SolverSettings::default().error_controlled(0.008);
    let worst = study_with("5:5:5", settings, 1.0).worst;
    assert!(worst <= 0.0028 + 0.0015, "largest force error {:.3} %", 100.0 * worst);
}

/// Requirement (issue 16, steps chosen by error at the default's cost): with
/// `--step-tol 0.03` the steps are again sized by the plastic step-error
/// estimate, and every force on 5:5:5 to D = 0.95 stays within the error the
/// study measured at that tolerance (at most 1.39 %, at D = 0.95; −0.14 %,
/// −0.84 %, −0.99 %, −1.03 % at the other strains), with the reference's own
/// 0.15 % added. That is under half the default stepping's 3.84 % (the test
/// above), for about its factorisations (258 against 233 for 5:5:5; 319
/// against 342 for 5:5:2; docs/verification.md, "Error-controlled steps at the
/// default's cost").
///
/// The same run with the residual line search (`LineSearch::Residual`) lands
/// on the same forces but needs more Newton iterations (measured: 377 against
/// 375 since the corrections far from convergence are damped, 380 against 374
/// before; forces within 5.3e-7, 1.05e-7 before): the energy rule, which
/// `--step-tol` selects, changes how Newton gets there, not where. The force
/// bound, 3.2e-6, is twice the largest move the tolerance study measured for
/// Newton's `--step-tol` tolerances (1.6e-6 each).
#[test]
fn error_controlled_steps_at_three_hundredths_keep_the_error_the_study_measured() {
    use triaxfem::solver::settings::LineSearch;
    let settings = SolverSettings::default().error_controlled(0.03);
    assert_eq!(settings.line_search, LineSearch::Energy);
    let energy = study_with("5:5:5", settings.clone(), 1.0);
    assert!(energy.worst <= 0.0139 + 0.0015, "largest force error {:.3} %", 100.0 * energy.worst);
    let residual = study_with("5:5:5", SolverSettings { line_search: LineSearch::Residual, ..settings }, 1.0);
    for (a, b) in energy.forces.iter().zip(&residual.forces) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() <= 3.2e-6 * b[i], "energy {a:?} vs residual {b:?}");
        }
    }
    eprintln!("Newton iterations: energy {}, residual {}", energy.newton_iterations, residual.newton_iterations);
    assert!(
        energy.newton_iterations < residual.newton_iterations,
        "energy line search: {} Newton iterations, residual: {}",
        energy.newton_iterations,
        residual.newton_iterations
    );
}

/// Requirement (issue 16, step accuracy): four return-map sub-steps where a
/// point flows (`--substeps 4`) cut backward Euler's step error at 0.03.
/// With `--step-tol 0.03`, every force on 5:5:5 to D = 0.95 stays within the
/// error the study measured for that setting (at most 0.57 %, at D = 0.95;
/// docs/verification.md, "Sub-stepping with the whole step's tangent"), with
/// the reference's own 0.15 % added: 0.72 %, which backward Euler at the same
/// tolerance (1.39 %, the test above) fails. The sub-stepped update keeps
/// backward Euler's tangent, so the steps stay about the same (113 against
/// 107) and Newton needs at most a third more iterations (measured 493
/// against 375).
#[test]
fn four_return_map_substeps_cut_backward_eulers_step_error_at_three_hundredths() {
    at_three_hundredths(SolverSettings { substeps: 4, ..Default::default() }, 0.0057 + 0.0015);
}

/// The check of the sub-steps' test: 5:5:5 on `coarse` with `base` at
/// `--step-tol 0.03`, [`within`] `bound`.
fn at_three_hundredths(base: SolverSettings, bound: f64) {
    within(&study_with("5:5:5", base.error_controlled(0.03), 1.0), bound);
}

/// Every force of `study` within `bound` of the step-converged curve, in at
/// most a third more Newton iterations than backward Euler's 375 on 5:5:5 at
/// `--step-tol 0.03`.
fn within(study: &Study, bound: f64) {
    assert!(study.worst <= bound, "largest force error {:.3} %", 100.0 * study.worst);
    eprintln!("Newton iterations: {}", study.newton_iterations);
    assert!(study.newton_iterations <= 375 * 4 / 3, "{} Newton iterations", study.newton_iterations);
}

/// Requirement (issue 16, step accuracy within 0.5 %): four return-map
/// sub-steps with `--step-tol 0.025` and steps of at most 0.003
/// (`--max-step 0.003`) keep every force within 0.5 % of the step-converged
/// curve. The study measured 0.32 / 0.42 / 0.33 % on `coarse` 5:5:5 / 5:5:2 /
/// 5:1:1 and 0.41 % on `medium` 5:5:2 (docs/verification.md, "Within 0.5 %:
/// four sub-steps, `--step-tol 0.025` and steps of at most 0.003"). This is
/// 5:1:1 to ε = 0.15, where steps of up to 0.01 made its largest error. The
/// bound is the study's 0.33 % up to that strain plus the reference's 0.15 %.
/// Backward Euler at 0.03 (1.46 % at ε = 0.15) fails it, and
/// so do the four sub-steps at 0.03 with steps of up to 0.01 (0.74 %).
#[test]
fn four_substeps_with_a_capped_step_keep_five_to_one_within_half_a_percent() {
    let settings = SolverSettings { substeps: 4, max_step: 0.003, ..SolverSettings::default().error_controlled(0.025) };
    let study = study_with("5:1:1", settings, 0.15);
    assert!(study.worst <= 0.0033 + 0.0015, "largest force error {:.3} %", 100.0 * study.worst);
}

/// Requirement: a run with error-controlled steps resumes from its checkpoint
/// (through the file format, which carries the flow directions the next step's
/// estimate starts from) to the same history, bit for bit, as a run that never
/// stopped (5:5:2, coarse, `--step-tol 0.008`, to ε = 0.01). The factor carried
/// from step to step is dropped after every checkpoint step (every 4th here, as
/// a run does with `--checkpoint-every 4`), so the step after the checkpoint
/// starts from a fresh factorisation in both runs.
#[test]
fn an_error_controlled_run_resumes_bit_identically_from_its_checkpoint() {
    resumes_bit_identically(SolverSettings::default());
}

/// Requirement: a run with return-map sub-steps resumes bit for bit too. A
/// checkpoint does not carry the points' committed deformation gradients (the
/// start of each sub-step chord); `Simulation::restore` rebuilds them from the
/// committed displacements with the element kernel, so they have the bits the
/// uninterrupted run had (without the rebuild the histories differ: checked).
/// The sub-steps must also have acted: the final forces differ from backward
/// Euler's on the same steps' settings by more than Newton's tolerances could
/// move them (measured: 1.9e-4 relative on x).
#[test]
fn a_sub_stepped_run_resumes_bit_identically_from_its_checkpoint() {
    resumes_and_acts(SolverSettings { substeps: 4, ..Default::default() });
}

/// [`resumes_bit_identically`] with `base`, whose final F_x must also differ
/// from backward Euler's on the same case by more than Newton's tolerances
/// could move it (1e-5 relative): the setting acted.
fn resumes_and_acts(base: SolverSettings) {
    let changed = resumes_bit_identically(base);
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let mut plain = resume_case(&mesh, SolverSettings::default());
    assert!(matches!(plain.run(&StopCriteria::at_strain(0.01, 1000), 0.004, |_, _| true), Outcome::Completed { .. }));
    let (a, b) = (changed.last().unwrap().force[0], plain.history.last().unwrap().force[0]);
    eprintln!("final F_x: {a}, backward Euler {b}, {:.2e} relative", (a - b).abs() / b);
    assert!((a - b).abs() > 1e-5 * b, "the setting left the forces as they were: {a} vs {b}");
}

/// The case of the resume checks: 5:5:2 on `mesh` with the error-controlled
/// steps of `--step-tol 0.008` on top of `base`, its factor dropped after
/// every 4th step.
fn resume_case(mesh: &Mesh, base: SolverSettings) -> Simulation<'_> {
    let settings = SolverSettings { threads: 2, fresh_factor_every: 4, ..base }.error_controlled(0.008);
    assert!(settings.carry_factor, "the factor is carried across steps");
    let material = MaterialParams::preset("ca").unwrap().model();
    Simulation::new(mesh, material, "5:5:2".parse().unwrap(), false, settings).unwrap()
}

/// The resume check of the two tests above on [`resume_case`]; the
/// uninterrupted run's history.
fn resumes_bit_identically(base: SolverSettings) -> Vec<triaxfem::solver::stepper::StepRecord> {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let fresh = || resume_case(&mesh, base.clone());
    let stop = StopCriteria::at_strain(0.01, 1000);
    let mut whole = fresh();
    assert!(matches!(whole.run(&stop, 0.004, |_, _| true), Outcome::Completed { .. }));
    let mut first = fresh();
    assert!(matches!(first.run(&stop, 0.004, |_, rec| rec.step < 12), Outcome::Incomplete { .. }));
    let state = common::through_file(&first.checkpoint(), "step-tol");
    let mut resumed = fresh();
    resumed.restore(state).unwrap();
    assert!(matches!(resumed.run(&stop, 0.004, |_, _| true), Outcome::Completed { .. }));
    let errors = |s: &Simulation| s.history.iter().map(|r| r.plastic_step_error).collect::<Vec<_>>();
    assert!(errors(&whole).iter().all(|&e| e > 0.0), "every step of the run flows plastically");
    assert_eq!(resumed.history, whole.history);
    assert_eq!(errors(&resumed), errors(&whole));
    whole.history
}

/// Requirement (issue 16, step accuracy within 0.5 % by default): a run's
/// defaults, the midpoint flow rule at `--step-tol 0.045`, keep every force on
/// 5:5:5 to D = 0.95 within the error the study measured for them (at most
/// 0.34 %, at ε = 0.10; docs/verification.md, "The midpoint flow rule by
/// default"), with the reference's own 0.15 % added: 0.49 %, which backward
/// Euler at 0.03 (1.39 %) and four sub-steps (0.57 %, the tests above) fail.
/// Since the continuous start of flow and the exact tangent in Newton's tail
/// the error is 0.31 % (measured) and Newton takes fewer iterations than
/// backward Euler at 0.03 (354 against 375, 247 against 254 factorisations;
/// 395 with the symmetric tangent throughout); the bound allows a third more
/// than backward Euler, the sub-steps' allowance.
/// With backward Euler's tangent instead the rule took 842 iterations at 0.03
/// (measured), which the bound catches.
#[test]
fn the_runs_defaults_keep_every_force_within_half_a_percent_of_the_converged_curve() {
    let ca = MaterialParams::preset("ca").unwrap();
    let run = triaxfem::run::RunConfig::new("5:5:5".parse().unwrap(), ca, "coarse", "unused".into());
    let study = study_with("5:5:5", run.solver_settings(), 1.0);
    within(&study, 0.0034 + 0.0015);
}

/// Requirement: a midpoint run resumes bit for bit too. The midpoint rule
/// needs each point's committed deformation gradient, which a checkpoint does
/// not carry; `Simulation::restore` rebuilds it as for the sub-steps. The rule
/// must also have acted: the final forces differ from backward Euler's.
#[test]
fn a_midpoint_run_resumes_bit_identically_from_its_checkpoint() {
    resumes_and_acts(SolverSettings { flow: triaxfem::material::FlowRule::Midpoint, ..Default::default() });
}
