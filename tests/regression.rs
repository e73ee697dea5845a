//! Bit-identity of existing results across refactorings.
//!
//! **The iteration-count stepping** (`--step-tol off`): the history of the
//! default case of its time on `coarse` must come out of today's code to the
//! last bit. It was recorded with the code before the solver core was split
//! (commit 342274f) and matched through that work; it was re-recorded twice,
//! when the single-precision factor became the default (issue 16: same 62
//! steps and Newton iterations, forces moved by at most 2.6e-11 relative) and
//! when the J2 update got its own eigen-solver (same steps and iterations,
//! forces moved by at most 8.4e-12 of their column's largest). The
//! fixture is of the octant solve; the default reduced symmetric solve
//! (`solver::symmetry`) must follow it to the Newton tolerance with the same
//! steps and iterations.
//!
//! **The default run** (error-controlled steps of `DEFAULT_STEP_TOL`, issue
//! 16): its history on `coarse`, recorded when those steps became the default,
//! must come out bit for bit. Re-recorded with the J2 update's own eigen-solver:
//! the same 113 steps and 442 Newton iterations, the step ends within 3.4e-11
//! of the strain, forces within 1.4e-7 of their column's largest; and again
//! when the reduced tangent came to be assembled straight into its pattern
//! (the same sums in another order): the same steps and Newton iterations, step
//! ends within 3.4e-11, forces within 2.7e-8 of their column's largest; and
//! when the default steps' Newton corrections came to be damped far from
//! convergence (`SolverSettings::newton_damping`, another path to each step's
//! solution): the same 113 steps, 442 → 454 Newton iterations, step ends within
//! 2.3e-6 of the strain, forces within 7.7e-6 of their column's largest.
//! Since the midpoint rule and `--step-tol 0.045` became the default, that
//! history is the one of `--flow backward-euler --step-tol 0.03`, and both
//! fixtures above are pinned to backward Euler, the rule they were recorded
//! with.
//!
//! **The default run since the midpoint rule** (`--flow midpoint` at
//! `--step-tol 0.045`): its history on `coarse`, recorded when they became
//! the default, must come out bit for bit. Recorded again when the midpoint
//! rule's start of flow became continuous across the yield surface and its
//! exact tangent came into Newton's tail (docs/verification.md, "A start of
//! flow continuous across the yield surface"): 86 steps in both, 499 → 437
//! Newton iterations, final forces 155.866 / 108.262 → 155.851 / 108.264 N
//! (−9.7e-5 / +2.5e-5).

mod common;

use triaxfem::config::MaterialParams;
use triaxfem::material::FlowRule;
use triaxfem::output::vtk::VtkOutput;
use triaxfem::run::{execute, RunConfig};

/// Requirement: `--ratio 5:5:2 --step-tol off` (CA) on `coarse` to D = 0.95
/// gives, step for step, the recorded history, bit for bit (62 steps, final
/// forces 152.69 / 152.69 / 105.55 N).
#[test]
fn iteration_count_stepping_on_coarse_is_bit_identical_to_the_recorded_history() {
    let out = common::temp_dir("regression-5-5-2");
    let history = history_of(RunConfig { symmetry: false, step_tol: None, ..backward_euler_on_coarse(&out) });
    common::assert_history_matches_fixture("history-5-5-2-ca-coarse.csv", &history);
}

/// Requirement (issue 16, error-controlled steps): `--ratio 5:5:2 --flow
/// backward-euler --step-tol 0.03` (CA) on `coarse` to D = 0.95, the default
/// run from when error-controlled steps of 0.03 became the default until the
/// midpoint rule did, gives step for step the history recorded then, bit for
/// bit.
#[test]
fn backward_euler_at_three_hundredths_on_coarse_is_bit_identical_to_its_recorded_history() {
    let out = common::temp_dir("regression-5-5-2-step-tol");
    let history = history_of(RunConfig { step_tol: Some(0.03), ..backward_euler_on_coarse(&out) });
    common::assert_history_matches_fixture("history-5-5-2-ca-coarse-step-tol.csv", &history);
}

/// Requirement (issue 16, step accuracy by default): the default run,
/// `--ratio 5:5:2` (CA) on `coarse` to D = 0.95 with what `RunConfig::new`
/// chooses (the midpoint rule, error-controlled steps of 0.045), gives step
/// for step the history recorded when its start of flow became continuous,
/// bit for bit.
#[test]
fn default_run_on_coarse_is_bit_identical_to_its_recorded_history() {
    let out = common::temp_dir("regression-5-5-2-midpoint");
    let config = case_on_coarse(&out);
    assert_eq!(config.step_tol, Some(0.045), "a run's default steps are error-controlled");
    assert_eq!(config.flow, FlowRule::Midpoint, "a run's default flow rule is the midpoint rule");
    let history = history_of(config);
    common::assert_history_matches_fixture("history-5-5-2-ca-coarse-midpoint.csv", &history);
}

/// [`case_on_coarse`] with backward Euler, the flow rule its fixtures were
/// recorded with.
fn backward_euler_on_coarse(out: &std::path::Path) -> RunConfig {
    RunConfig { flow: FlowRule::BackwardEuler, ..case_on_coarse(out) }
}

/// `--ratio 5:5:2` (CA) on `coarse` to D = 0.95 with a run's defaults, into
/// `out`, without fields or plots, on two threads.
fn case_on_coarse(out: &std::path::Path) -> RunConfig {
    RunConfig {
        vtk: VtkOutput::Off,
        plots: false,
        threads: 2,
        ..RunConfig::new("5:5:2".parse().unwrap(), MaterialParams::preset("ca").unwrap(), "coarse", out.to_path_buf())
    }
}

/// Run `config` to completion and return its `history.csv`.
fn history_of(config: RunConfig) -> String {
    let result = execute(&config, |_, _, _| true).unwrap();
    assert!(matches!(result.outcome, triaxfem::solver::stepper::Outcome::Completed { .. }));
    assert_eq!(result.symmetry_group, if config.symmetry { 2 } else { 1 }, "5:5:2 is symmetric under x <-> y");
    std::fs::read_to_string(config.out.join("history.csv")).unwrap()
}

/// Requirement (issue 16, mirror symmetry): the default solve, reduced to the
/// unknowns of the x <-> y symmetric solution, gives the recorded octant history
/// with the same steps and Newton iterations and every value within the Newton
/// residual tolerance (1e-7 of its column's largest; measured 3e-11), and F_x =
/// F_y exactly.
#[test]
fn the_symmetric_solve_follows_the_recorded_octant_history() {
    let out = common::temp_dir("regression-5-5-2-symmetric");
    let config = RunConfig { step_tol: None, ..backward_euler_on_coarse(&out) };
    assert!(config.symmetry, "the reduced symmetric solve is a run's default");
    let history = history_of(config);
    let tol = triaxfem::solver::stepper::SolverSettings::default().residual_tol;
    let worst = common::assert_history_close_to_fixture("history-5-5-2-ca-coarse.csv", &history, tol);
    eprintln!("largest relative difference from the octant history: {worst:.2e}");
    let records = triaxfem::output::read_history(&out.join("history.csv")).unwrap();
    assert!(records.iter().all(|r| r.force[0] == r.force[1]), "F_x = F_y bit for bit");
}

/// Requirement (no result changes silently): a run recorded before the
/// midpoint rule and error-controlled steps became the default — its
/// checkpoint header lacks the `flow` and `step_tol` keys, as every header
/// written before those options did — resumes with backward Euler and the
/// iteration-count stepping it ran with, not with today's defaults.
#[test]
fn a_run_recorded_before_todays_defaults_resumes_with_what_it_ran_with() {
    let config = case_on_coarse(std::path::Path::new("unused"));
    assert_eq!((config.flow, config.step_tol), (FlowRule::Midpoint, Some(0.045)), "today's defaults");
    let mut header = serde_json::to_value(&config).unwrap();
    for key in ["flow", "step_tol", "substeps"] {
        assert!(header.as_object_mut().unwrap().remove(key).is_some(), "a header records {key}");
    }
    let old: RunConfig = serde_json::from_value(header).unwrap();
    assert_eq!(old.flow, FlowRule::BackwardEuler);
    assert_eq!(old.step_tol, None);
    assert_eq!(old.substeps, 1);
}
