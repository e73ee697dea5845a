//! The main job: one triaxial run (or the nine Paper III ratios), and `--resume`.

use crate::cli::args::{ElementArg, RunArgs};
use crate::cli::error::{CliError, CliResult, Failure};
use crate::cli::progress;
use triaxfem::config::{LoadRatio, PathSpec};
use triaxfem::packing::Packing;
use triaxfem::run::{RunConfig, RunError};
use triaxfem::solver::finite::Element;
use triaxfem::solver::stepper::Outcome;

/// The run configurations of the command line: one, or the nine Paper III ratios
/// for `--ratio paper3` (each in `<out>/<ratio>`).
pub fn build_configs(a: &RunArgs) -> Result<Vec<RunConfig>, String> {
    // The path file is read once, whatever number of runs it serves.
    let path = match &a.path {
        Some(file) => Some(PathSpec::from_toml(file).map_err(|e| e.to_string())?),
        None => None,
    };
    let mesh_name = std::path::Path::new(&a.mesh).file_stem().and_then(|s| s.to_str()).unwrap_or("mesh");
    if let (Some(spec), Some(file), None) = (&path, &a.path, &a.ratio) {
        // A path run: the ratio only labels it (its first target's proportions).
        let ratio = LoadRatio { rates: spec.targets[0].map(|e| e.max(0.0)) };
        let ratio = if ratio.max() > 0.0 { ratio } else { LoadRatio { rates: [1.0, 1.0, 1.0] } };
        let m = a.material.resolve()?;
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("path");
        let out = a.out.clone().unwrap_or_else(|| format!("results/path-{stem}-{}-{mesh_name}", m.name).into());
        return Ok(vec![build_config(a, ratio, Some(out), path.clone())?]);
    }
    let Some(ratio) = &a.ratio else {
        return Err("nothing to do: give --ratio a:b:c (e.g. 5:5:2) or a subcommand (see --help)".into());
    };
    if ratio.trim() == "paper3" {
        let m = a.material.resolve()?;
        let base = a.out.clone().unwrap_or_else(|| format!("results/paper3-{}-{mesh_name}", m.name).into());
        return LoadRatio::paper3()
            .into_iter()
            .map(|r| build_config(a, r.clone(), Some(base.join(r.label())), path.clone()))
            .collect();
    }
    let ratio: LoadRatio = ratio.parse().map_err(|e: triaxfem::config::InputError| e.to_string())?;
    Ok(vec![build_config(a, ratio, a.out.clone(), path)?])
}

/// One validated run configuration of the flags, for `ratio`, into `out`
/// (default: the ratio's directory), along `path` if one was given.
pub fn build_config(
    a: &RunArgs,
    ratio: LoadRatio,
    out: Option<std::path::PathBuf>,
    path: Option<PathSpec>,
) -> Result<RunConfig, String> {
    let m = a.material.resolve()?;
    let packing: Packing = a.packing.parse().map_err(|e: triaxfem::packing::UnknownPacking| e.to_string())?;
    let out = out.unwrap_or_else(|| RunConfig::default_out(&ratio, &m.name, &a.mesh, a.unconfined, packing));
    let config = a.solver.apply(RunConfig {
        until_density: Some(a.until_density),
        max_strain: a.max_strain,
        max_force: a.max_force,
        steps: a.steps,
        max_step: a.max_step,
        unconfined: a.unconfined,
        element: match a.element {
            ElementArg::MeanDilatation => Element::MeanDilatation,
            ElementArg::Standard => Element::Standard,
        },
        quiet: a.quiet,
        vtk: a.vtk.parse()?,
        plots: true,
        checkpoint_every: a.checkpoint_every,
        unload: a.unload,
        path,
        debug_newton: a.debug_newton,
        packing,
        symmetry: a.symmetry.on(),
        contact_rule: a.contact_points.rule(),
        ..RunConfig::new(ratio, m, &a.mesh, out)
    });
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

/// Set by the first Ctrl-C / SIGTERM: the run stops after the step in progress.
pub static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

pub fn install_interrupt_handler() {
    let _ = ctrlc::set_handler(|| {
        if INTERRUPTED.swap(true, std::sync::atomic::Ordering::SeqCst) {
            // A second signal: stop at once (the history of converged steps is on disk).
            std::process::exit(130);
        }
        note!("triaxfem: interrupted; stopping after the step in progress (again to quit at once)");
    });
}

pub fn run_cases(mut configs: Vec<RunConfig>) -> CliResult {
    install_interrupt_handler();
    let threads = configs[0].threads;
    // Assembly uses the global pool (results do not depend on its size).
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
    if configs.len() == 1 {
        return run_case(configs.pop().expect("one"));
    }
    let mut first_error = None;
    for config in configs {
        if INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            break;
        }
        if let Err(e) = run_case(config) {
            e.print();
            first_error.get_or_insert(e);
        }
    }
    match first_error {
        None => Ok(()),
        Some(e) => Err(CliError::new(e.failure, "at least one run did not complete (see above)")),
    }
}

/// `--resume DIR`: the run's own inputs from its checkpoint, this invocation's
/// threads and verbosity.
pub fn resume(a: &RunArgs) -> CliResult {
    let dir = a.resume.as_deref().expect("checked by the caller");
    let (mut config, state) = triaxfem::run::resume_point(dir).map_err(CliError::input)?;
    config.threads = a.solver.threads();
    config.quiet = a.quiet;
    install_interrupt_handler();
    let _ = rayon::ThreadPoolBuilder::new().num_threads(config.threads).build_global();
    run_case_from(config, Some(state))
}

pub fn run_case(config: RunConfig) -> CliResult {
    run_case_from(config, None)
}

pub fn run_case_from(config: RunConfig, state: Option<triaxfem::solver::stepper::Checkpoint>) -> CliResult {
    let quiet = config.quiet;
    let banner = format!(
        "triaxfem: ratio {} ({}), material {}, mesh {}, until D = {}{} → {}",
        config.ratio,
        if config.unconfined { "unconfined" } else { "confined" },
        config.material.name,
        config.mesh,
        config.until_density.map_or("-".to_string(), |d| d.to_string()),
        config.max_strain.map_or(String::new(), |e| format!(" or strain {e}")),
        config.out.display()
    );
    let mut progress = progress::Progress::new(quiet, banner);
    let result = triaxfem::run::execute_from(&config, state, |sim, rec, fraction| {
        progress.step(sim, rec, fraction);
        !INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
    });
    progress.finish();
    match result {
        Err(e) => Err(run_error(&e)),
        Ok(r) => match r.outcome {
            Outcome::Completed { reason } => {
                if !quiet {
                    note!("done: {reason}; results in {}", r.out.display());
                }
                Ok(())
            }
            Outcome::Incomplete { reason } => Err(CliError::incomplete(format!(
                "run incomplete: {reason}; partial history in {}",
                r.out.join("history.csv").display()
            ))),
        },
    }
}

/// The command-line error of a failed run: bad input (options, mesh, output
/// directory, checkpoint) exits 2, a failed write 4, a set-up failure as internal.
pub fn run_error(e: &RunError) -> CliError {
    let failure = match e {
        RunError::Input(_)
        | RunError::Mesh(_)
        | RunError::Output(_)
        | RunError::Checkpoint(_)
        | RunError::Resume { .. } => Failure::Input,
        RunError::Write { .. } | RunError::Plot(_) => Failure::Write,
        RunError::Setup(_) => Failure::Internal,
    };
    CliError::from_error(failure, e)
}
