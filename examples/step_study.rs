//! Step convergence: the default case run with uniform load steps of `DELTA`
//! (dominant strain), through the study strains 0.02, 0.05, 0.10, 0.15 and the
//! strain of D = 0.95, printing every punch force at each (docs/verification.md,
//! "step accuracy"). CA material (`--material=NAME` for another preset), confined.
//!
//! `cargo run --release --example step_study -- RATIO MESH DELTA [DELTA_LATE [FROM]]`
//!
//! `DELTA` = `adaptive` runs the default adaptive stepping instead (first step
//! 1/40 of the way, at most `--max-step=M`, default 0.01), landing on the same
//! strains.
//!
//! With `DELTA_LATE`, steps of that size are used beyond dominant strain `FROM`
//! (default 0.15, one of the study strains), to tell where the step error is
//! made. `--elastic` raises the yield stress out of reach (path-independent
//! limit: any difference between step sizes is then not the plastic flow's).
//! `--step-tol=T` (with `adaptive`) sizes the steps by the plastic step-error
//! estimate instead (`SolverSettings::step_tol`); `--first-step=D` starts it with a
//! step of `D` instead of 1/40 of the way.
//! `--max-switched=N` lets CG reuse the last factor across up to N switched
//! contacts (`SolverSettings::krylov_max_switched`; `--step-tol` sets 4),
//! `--reuse-ratio=R` tries that CG below Newton residual ratio R instead of
//! 1e-2 (`krylov_reuse_ratio`), and `--cg-max=N` allows it N iterations instead
//! of 10 (`krylov_max_iterations`).
//! `--residual-tol=T`, `--increment-tol=T` set Newton's tolerances, `--until=E`
//! stops at dominant strain E, `--double` factorises in double precision (as the
//! runs of `reference/step-convergence/` did; the default single-precision factor
//! moves those forces by about 1e-10), `--contact-points=6` places six contact
//! points on each curved face instead of three (`contact::FaceRule`),
//! `--line-search=residual|energy` sets Newton's line search
//! (`solver::settings::LineSearch`), `--substeps=N` integrates the flow in N
//! return-map sub-steps where a point flows (`SolverSettings::substeps`),
//! `--flow=midpoint` integrates each step's flow with the midpoint rule
//! (`SolverSettings::flow`), `--symmetric-tail` keeps its symmetric tangent in
//! Newton's tail too (`SolverSettings::exact_midpoint_tail` off), and the phase
//! times are printed at the end.
//!
//! Prints `strain,fx,fy,fz,steps_since_last` (whole-particle forces, N) at each
//! study strain, then the step count, counters, phase times and every failed
//! step attempt on standard error.

use triaxfem::config::{LoadRatio, MaterialParams};
use triaxfem::contact::FaceRule;
use triaxfem::material::FlowRule;
use triaxfem::solver::settings::LineSearch;
use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StopCriteria};

/// End with the one-line error `message` and exit code 2: every bad input of
/// the study ends here.
fn fail(message: impl std::fmt::Display) -> ! {
    eprintln!("{message}");
    std::process::exit(2)
}

/// The value of `result`, or [`fail`] with `step_study: what: error`.
fn or_exit<T, E: std::fmt::Display>(result: Result<T, E>, what: &str) -> T {
    result.unwrap_or_else(|e| fail(format!("step_study: {what}: {e}")))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| args.iter().any(|a| a == name);
    let (elastic, double, symmetric_tail) = (flag("--elastic"), flag("--double"), flag("--symmetric-tail"));
    let (ratio, mesh, delta) = match args.as_slice() {
        [r, m, d, ..] => (r, m, d),
        _ => fail("usage: step_study RATIO MESH|PATH DELTA [DELTA_LATE [FROM]]"),
    };
    // The text of an option `NAME=value`.
    let value = |name: &str| args.iter().find_map(|a| a.strip_prefix(name));
    // Newton tolerances, `--residual-tol=T` and `--increment-tol=T` (the tolerance
    // study: tightening them must not move a force).
    let option = |name: &str| value(name).map(|v| or_exit(v.parse::<f64>(), &format!("{name}{v}: a number")));
    // A count option (`--max-switched=N`, `--cg-max=N`): a non-negative integer,
    // not a number cast to one.
    let count = |name: &str, default: usize| {
        value(name).map_or(default, |v| or_exit(v.parse(), &format!("{name}{v}: a non-negative integer")))
    };
    let (residual_tol, increment_tol) = (option("--residual-tol="), option("--increment-tol="));
    let max_step = option("--max-step=");
    let preset = value("--material=").unwrap_or("ca").to_string();
    let contact_points = value("--contact-points=").map(str::to_string);
    let args_line_search = value("--line-search=").map(str::to_string);
    let args: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    let late: Option<f64> = args.get(3).map(|d| or_exit(d.parse(), &format!("DELTA_LATE {d}: a step")));
    let late_from: f64 = args.get(4).map_or(0.15, |d| or_exit(d.parse(), &format!("FROM {d}: a strain")));
    let ratio: LoadRatio = ratio.parse().unwrap_or_else(|e| fail(format!("step_study: {e}")));
    let adaptive = delta == "adaptive";
    let mesh = triaxfem::run::load_mesh(mesh, 1.0).unwrap_or_else(|e| fail(format!("step_study: {e}")));
    let mut params = or_exit(MaterialParams::preset(&preset), &format!("--material={preset}"));
    if elastic {
        // Yield far above any stress of the run: the hyperelastic limit, whose
        // converged solution does not depend on the load path.
        params.set([None, None, Some(1e6), None, None, None]);
    }
    let material = params.model();
    let defaults = SolverSettings::default();
    let settings = SolverSettings {
        // Uniform steps are not cut back for want of Newton iterations; the
        // adaptive mode keeps the defaults of a run.
        max_newton: if adaptive { defaults.max_newton } else { 40 },
        residual_tol: residual_tol.unwrap_or(defaults.residual_tol),
        increment_tol: increment_tol.unwrap_or(defaults.increment_tol),
        max_step: max_step.unwrap_or(defaults.max_step),
        method: if double { triaxfem::solver::linear::Method::Cholesky } else { defaults.method },
        contact_rule: match contact_points.as_deref().map(|n| n.parse().ok().and_then(FaceRule::with_points)) {
            None => FaceRule::Three,
            Some(Some(rule)) => rule,
            Some(None) => fail(format!("--contact-points={}: 3 or 6", contact_points.unwrap_or_default())),
        },
        substeps: or_exit(triaxfem::run::check_substeps(count("--substeps=", 1)), "--substeps"),
        flow: match value("--flow=") {
            None | Some("backward-euler") => FlowRule::BackwardEuler,
            Some("midpoint") => FlowRule::Midpoint,
            Some(other) => fail(format!("--flow={other}: backward-euler or midpoint")),
        },
        exact_midpoint_tail: !symmetric_tail,
        ..defaults
    };
    // Error-controlled steps come with their own Newton tolerances (as in a run);
    // `--residual-tol` and `--increment-tol` still override them.
    let settings = match option("--step-tol=") {
        Some(tol) => {
            let controlled = settings.error_controlled(tol);
            SolverSettings {
                residual_tol: residual_tol.unwrap_or(controlled.residual_tol),
                increment_tol: increment_tol.unwrap_or(controlled.increment_tol),
                ..controlled
            }
        }
        None => settings,
    };
    // The factor-reuse gate: `--max-switched=N` contacts switched since the
    // factor, `--reuse-ratio=R` the residual ratio below which CG with it is
    // tried, `--cg-max=N` its iteration limit (`SolverSettings::krylov_max_switched`,
    // `krylov_reuse_ratio`, `krylov_max_iterations`).
    let settings = SolverSettings {
        krylov_max_switched: count("--max-switched=", settings.krylov_max_switched),
        krylov_reuse_ratio: option("--reuse-ratio=").unwrap_or(settings.krylov_reuse_ratio),
        krylov_max_iterations: count("--cg-max=", settings.krylov_max_iterations),
        ..settings
    };
    // `--line-search=residual|energy` overrides the rule the stepping comes with
    // (`SolverSettings::line_search`: residual by default, energy with `--step-tol`).
    let settings = match args_line_search.as_deref() {
        None => settings,
        Some("residual") => SolverSettings { line_search: LineSearch::Residual, ..settings },
        Some("energy") => SolverSettings { line_search: LineSearch::Energy, ..settings },
        Some(other) => fail(format!("--line-search={other}: residual or energy")),
    };
    let mut sim = or_exit(Simulation::new(&mesh, material, ratio, false, settings), "setting up the simulation");
    let stop = StopCriteria { relative_density: Some(0.95), ..StopCriteria::end_of_path(usize::MAX) };
    let (end, _) = sim.target_strain(&stop);
    let until = option("--until=");
    let end = until.map_or(end, |e| e.min(end));
    let stop = StopCriteria { dominant_strain: until, ..stop };
    let mut marks: Vec<f64> = [0.02, 0.05, 0.10, 0.15].into_iter().filter(|&e| e < end).collect();
    marks.push(end);
    let mut strains = Vec::new();
    let mut from = 0.0;
    let delta: f64 =
        if adaptive { 1.0 } else { or_exit(delta.parse(), &format!("DELTA {delta}: a step or `adaptive`")) };
    for &m in &marks {
        let d = if m > late_from + 1e-12 { late.unwrap_or(delta) } else { delta };
        let n = ((m - from) / d).ceil().max(1.0) as usize;
        strains.extend((1..=n).map(|i| from + (m - from) * i as f64 / n as f64));
        from = m;
    }
    let t0 = std::time::Instant::now();
    let outcome = if adaptive {
        sim.set_marks(&marks);
        sim.run(&stop, option("--first-step=").unwrap_or(end / 40.0), |_, _| true)
    } else {
        sim.follow_strains(&strains)
    };
    if let Outcome::Incomplete { reason } = outcome {
        eprintln!("stopped at step {}: {reason}", sim.history.len());
    }
    println!("strain,fx,fy,fz,steps_since_last");
    let mut since = 0;
    for rec in &sim.history {
        since += 1;
        if marks.iter().any(|m| (rec.dominant_strain() - m).abs() < 1e-12) {
            let (e, f) = (rec.dominant_strain(), rec.force);
            println!("{e:.6},{:.10},{:.10},{:.10},{since}", f[0], f[1], f[2]);
            since = 0;
        }
    }
    eprintln!("{} steps, {:?}, {:.1} s", sim.history.len(), sim.counters, t0.elapsed().as_secs_f64());
    eprintln!("{:?}", sim.timing);
    for attempt in &sim.failed_attempts {
        eprintln!("failed: {attempt:?}");
    }
}
