//! `triaxfem bench` (the benchmark runs, JSON) and `triaxfem bench-linear`.

use std::time::Instant;

use crate::cli::args::{BenchArgs, BenchCase};
use crate::cli::commands::run::run_error;
use crate::cli::commands::{cores, load_mesh, write_or_print};
use crate::cli::error::{CliError, CliResult};
use triaxfem::material::IsotropicElastic;
use triaxfem::mesh::SHIPPED;
use triaxfem::run::{execute, RunConfig};
use triaxfem::solver::assembly::apply_constraints;
use triaxfem::solver::dofs::DofMap;
use triaxfem::solver::elastic::ElasticProblem;
use triaxfem::solver::linear::{LinearSolver, Method};
use triaxfem::solver::ordering;
use triaxfem::solver::stepper::Outcome;

/// Peak resident memory of this process so far (MiB), from /proc (Linux only).
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

pub fn bench(a: &BenchArgs) -> CliResult {
    let cases = if a.cases.is_empty() { vec![BenchCase::Medium, BenchCase::Paper] } else { a.cases.clone() };
    let threads = a.solver.threads();
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads).build_global();
    let mut results = Vec::new();
    for case in cases {
        let (ratio, mesh) = match case {
            BenchCase::Medium => ("5:5:2", "medium"),
            BenchCase::Paper => ("5:5:5", "paper"),
        };
        let dir = std::env::temp_dir().join(format!("triaxfem-bench-{}-{mesh}", std::process::id()));
        let config = a.solver.apply(RunConfig::new(
            ratio.parse().expect("valid"),
            triaxfem::config::MaterialParams::preset("ca").expect("preset"),
            mesh,
            dir.clone(),
        ));
        // A bad option (the same for every case) fails before the first run and
        // its progress line, with the run's one-line message (exit code 2).
        config.validate().map_err(CliError::input)?;
        note!("bench: {ratio} on {mesh} ...");
        let t0 = Instant::now();
        let r = execute(&config, |_, _, _| true);
        let wall = t0.elapsed().as_secs_f64();
        // The case's run directory is scratch, whether the run succeeded or not.
        let _ = std::fs::remove_dir_all(&dir);
        let r = r.map_err(|e| run_error(&e))?;
        let t = r.timing;
        let c = r.counters;
        let last = r.history.last().copied();
        note!("bench: {ratio} on {mesh}: {wall:.1} s, {} steps, {} factorisations", c.load_steps, c.factorizations);
        results.push(serde_json::json!({
            "case": format!("{ratio} {mesh}"),
            "ratio": ratio,
            "mesh": mesh,
            "completed": matches!(r.outcome, Outcome::Completed { .. }),
            "wall_s": wall,
            "phases_s": {
                "setup (geometry, ordering, symbolic)": t.setup_s,
                "assembly incl. material updates": t.assembly_s,
                "contact": t.contact_s,
                "numeric factorisation": t.factorization_s,
                "triangular solves": t.solve_s,
                "cg (matrix-vector products)": t.krylov_s,
                "output and rest (mesh load, history, fields, plots)": wall - t.total_s - t.setup_s,
            },
            "load_steps": c.load_steps,
            "cutbacks": c.cutbacks,
            "newton_iterations": c.newton_iterations,
            "factorizations": c.factorizations,
            "factor": config.method,
            "reused_factorizations": c.reused_factorizations,
            "krylov_iterations": c.krylov_iterations,
            "tangent_assemblies": t.tangent_assemblies,
            "residual_assemblies": t.residual_assemblies,
            "seconds_per_newton_iteration": wall / c.newton_iterations.max(1) as f64,
            "seconds_per_factorization": t.factorization_s / c.factorizations.max(1) as f64,
            "dofs": r.factor.dofs,
            "symmetry_group": r.symmetry_group,
            "matrix_nonzeros": r.factor.matrix_nonzeros,
            "factor_nonzeros": r.factor.factor_nonzeros,
            "peak_memory_mib_so_far": peak_memory_mib(),
            "threads": threads,
            "krylov_iterations_setting": config.krylov_iterations,
            "step_tol": config.step_tol,
            "substeps": config.substeps,
            "flow": config.flow,
            "final_force_N": last.map(|l| l.force),
            "final_relative_density": last.map(|l| l.relative_density),
        }));
    }
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "triaxfem_version": env!("CARGO_PKG_VERSION"),
        "cores": cores(),
        "element_kernel": triaxfem::solver::finite::Isa::best(),
        "cases": results,
    }))
    .expect("serialisable")
        + "\n";
    write_or_print(a.out.as_deref(), &json)
}

pub fn bench_linear(all_methods: bool) -> CliResult {
    let material = IsotropicElastic::from_young_poisson(4000.0, 0.4);
    say!("mesh,dofs,matrix_nnz,method,ordering_s,symbolic_s,numeric_s,solve_s,factor_nnz")?;
    for (name, _) in SHIPPED {
        let mesh = load_mesh(name, 1.0).map_err(CliError::internal)?;
        let problem = ElasticProblem::new(&mesh, material, 2);
        let pattern = &problem.assembler.pattern;
        let mut k = vec![0.0; pattern.nnz()];
        let mut r = vec![0.0; pattern.n];
        problem.assemble(&vec![0.0; pattern.n], Some(&mut k), &mut r);
        r.iter_mut().enumerate().for_each(|(i, v)| *v = 1.0 + (i % 7) as f64);
        apply_constraints(pattern, &mut k, &mut r, &DofMap::symmetry(&mesh).fixed);
        let methods: &[Method] =
            if all_methods { &[Method::Cholesky, Method::Ldlt, Method::Lu] } else { &[Method::Cholesky] };
        for &method in methods {
            let t0 = Instant::now();
            let order = ordering::nested_dissection(&problem.assembler.graph);
            let t_order = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let mut solver = LinearSolver::new(pattern, order.as_deref(), method, 1).map_err(CliError::internal)?;
            let t_sym = t1.elapsed().as_secs_f64();
            let t2 = Instant::now();
            solver.factorize(&k).map_err(CliError::internal)?;
            let t_num = t2.elapsed().as_secs_f64();
            let mut x = r.clone();
            let t3 = Instant::now();
            solver.solve(&mut x).map_err(CliError::internal)?;
            let t_solve = t3.elapsed().as_secs_f64();
            let s = solver.stats();
            say!(
                "{name},{},{},{method:?},{t_order:.3},{t_sym:.3},{t_num:.3},{t_solve:.3},{}",
                s.dofs,
                s.matrix_nonzeros,
                s.factor_nonzeros
            )?;
        }
    }
    Ok(())
}
