//! `triaxfem sweep`: a study of many cases.

use std::time::Instant;

use crate::cli::args::{EmitArg, SweepAction, SweepArgs, MAX_THREADS};
use crate::cli::commands::cores;
use crate::cli::commands::run::{install_interrupt_handler, INTERRUPTED};
use crate::cli::error::{CliError, CliResult};
use triaxfem::solver::stepper::Outcome;

/// The study of the command line (and study file), checked.
pub fn study(a: &SweepArgs) -> Result<triaxfem::sweep::Study, String> {
    use triaxfem::sweep::{Study, StudyDefinition};
    let mut set = Vec::new();
    for entry in &a.set {
        let (key, values) = entry
            .split_once('=')
            .ok_or_else(|| format!("invalid study entry 'set {entry}': expected KEY=v1,v2,... or KEY=lo..hi:count"))?;
        set.push((key.trim().to_string(), values.to_string()));
    }
    let cli = StudyDefinition {
        ratios: a.ratios.clone(),
        materials: a.materials.clone(),
        meshes: a.meshes.clone(),
        packings: a.packings.clone(),
        set,
        until_density: a.until_density,
        max_strain: a.max_strain,
        max_force: a.max_force,
        steps: a.steps,
        max_step: a.max_step,
        step_tol: a.step_tol,
        contact_points: a.contact_points,
        substeps: a.substeps,
        flow: a.flow.map(|f| f.rule()),
        unconfined: a.unconfined,
        vtk: a.vtk.clone(),
    };
    let def = match &a.study {
        Some(path) => cli.over(StudyDefinition::from_toml(path).map_err(|e| e.to_string())?),
        None => cli,
    };
    Study::new(&def, &a.out).map_err(|e| e.to_string())
}

/// The study's command line for a job script: this invocation without the
/// options that select what to do (`--emit`, `--shards`, `--shard`, `--jobs`,
/// `--threads`), with the binary's absolute path.
pub fn study_command() -> String {
    let skip_with_value = ["--emit", "--shards", "--shard", "--jobs", "--threads"];
    let mut words = vec![std::env::current_exe().map_or("triaxfem".into(), |p| p.display().to_string())];
    let mut args = std::env::args().skip(1).peekable();
    while let Some(arg) = args.next() {
        if skip_with_value.contains(&arg.as_str()) {
            args.next();
            continue;
        }
        if skip_with_value.iter().any(|o| arg.starts_with(&format!("{o}="))) {
            continue;
        }
        words.push(arg);
    }
    words.iter().map(|w| triaxfem::sweep::shell_quote(w)).collect::<Vec<_>>().join(" ")
}

pub fn sweep(a: &SweepArgs) -> CliResult {
    use triaxfem::sweep::{parse_shard, run_cases, write_results, Event};
    let study = study(a).map_err(CliError::input)?;
    let shard = a.shard.as_deref().map(parse_shard).transpose().map_err(CliError::input)?;
    let out_error = |source| CliError::input(triaxfem::output::OutputDirError::at(&a.out)(source));
    let n = study.cases.len();
    if let Some(EmitArg::Slurm) = a.emit {
        let shards = a.shards.unwrap_or(n.min(1000)).clamp(1, n.max(1));
        triaxfem::output::make_out_dir(&a.out).map_err(CliError::input)?;
        let script = a.out.join("sweep.slurm");
        let threads = a.threads.unwrap_or(2);
        let text = triaxfem::sweep::slurm_script(&study_command(), &a.out, shards, threads);
        triaxfem::output::write_atomic(&script, text.as_bytes()).map_err(out_error)?;
        say!("wrote {} ({n} cases in {shards} array tasks)", script.display())?;
        return Ok(());
    }
    let report = |what: &str| {
        if !a.quiet {
            note!("{what}");
        }
    };
    let all_complete = |study: &triaxfem::sweep::Study, indices: &[usize]| {
        indices.iter().all(|&k| triaxfem::sweep::is_complete(&study.cases[k]))
    };
    if let Some(SweepAction::Merge) = a.action {
        write_results(&study).map_err(CliError::input)?;
        let done = (0..n).filter(|&k| triaxfem::sweep::is_complete(&study.cases[k])).count();
        report(&format!("merged {n} cases ({done} complete) into {}", study.out.join("sweep.csv").display()));
        return if done == n {
            Ok(())
        } else {
            Err(CliError::incomplete(format!("{} of {n} cases are not complete", n - done)))
        };
    }
    install_interrupt_handler();
    let indices = study.shard(shard);
    let jobs = a.jobs.unwrap_or_else(cores);
    let threads = a.threads.unwrap_or((cores() / jobs).max(1));
    // At most (the complete cases are skipped, so fewer may run).
    let at_once = triaxfem::sweep::workers(jobs, indices.len()) * threads;
    if at_once > MAX_THREADS {
        return Err(CliError::input(format!(
            "invalid options --jobs {jobs} --threads {threads}: {at_once} threads at once, at most {MAX_THREADS}"
        )));
    }
    triaxfem::output::make_out_dir(&a.out).map_err(CliError::input)?;
    let scope = match shard {
        Some((i, s)) => format!("shard {i}/{s}: {} of {n} cases", indices.len()),
        None => format!("{n} cases"),
    };
    report(&format!("triaxfem sweep: {scope}, {jobs} at a time, {threads} thread(s) each → {}", a.out.display()));
    let started = Instant::now();
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let total = indices.len();
    let tally = run_cases(
        &study,
        &indices,
        jobs,
        threads,
        &|| INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst),
        &|event| match event {
            Event::Skipped { case } => {
                let k = finished.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                report(&format!("[{k}/{total}] {}: already complete, skipped", case.name));
            }
            Event::Started { case } => report(&format!("        {}: started", case.name)),
            Event::Finished { case, outcome, seconds } => {
                let k = finished.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                let how = match outcome {
                    Ok(Outcome::Completed { reason }) => format!("complete ({reason})"),
                    Ok(Outcome::Incomplete { reason }) => format!("INCOMPLETE: {reason}"),
                    Err(e) => format!("FAILED: {e}"),
                };
                report(&format!(
                    "[{k}/{total}] {}: {how} in {seconds:.1} s (study {:.0} s)",
                    case.name,
                    started.elapsed().as_secs_f64()
                ));
            }
        },
    );
    if tally.skipped == total {
        report(&format!("nothing to run: all {total} cases are already complete"));
    }
    if shard.is_none() {
        write_results(&study).map_err(CliError::internal)?;
        report(&format!("wrote {} and plots/", study.out.join("sweep.csv").display()));
    } else {
        report("shard done; after all shards, `triaxfem sweep merge` with the same study arguments writes sweep.csv");
    }
    if all_complete(&study, &indices) {
        Ok(())
    } else {
        Err(CliError::incomplete(format!(
            "{} of {total} cases did not complete ({} incomplete, {} failed{}); rerun the same command to resume",
            total - tally.skipped - tally.completed,
            tally.incomplete,
            tally.failed,
            if INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) { ", interrupted" } else { "" }
        )))
    }
}
