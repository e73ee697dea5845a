//! The `triaxfem` command line: a thin layer over the library.

use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};

use triaxfem::material::IsotropicElastic;
use triaxfem::mesh::{Mesh, SHIPPED};
use triaxfem::solver::assembly::apply_constraints;
use triaxfem::solver::dofs::DofMap;
use triaxfem::solver::elastic::ElasticProblem;
use triaxfem::solver::linear::{LinearSolver, Method};
use triaxfem::solver::ordering;

#[derive(Parser)]
#[command(
    name = "triaxfem",
    version,
    about = "Finite-element model of one particle in a triaxial cell (units: mm, N, MPa)"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Loading ratio a:b:c of the x:y:z punch rates (e.g. 5:5:2).
    #[arg(long)]
    ratio: Option<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Print the size and quality figures of a mesh (a shipped name or a .msh path).
    Mesh {
        /// coarse | medium | paper | PATH
        #[arg(default_value = "medium")]
        mesh: String,
    },
    /// Time one symbolic and one numeric factorisation of the elastic stiffness on
    /// the shipped meshes (release build), for Cholesky with nested dissection.
    BenchLinear {
        /// Also time LDLT and LU.
        #[arg(long)]
        all_methods: bool,
    },
}

fn load_mesh(spec: &str, radius: f64) -> Result<Mesh, String> {
    match Mesh::shipped(spec, radius) {
        Some(r) => r.map_err(|e| e.to_string()),
        None => Mesh::load(std::path::Path::new(spec), radius).map_err(|e| e.to_string()),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match (cli.command, cli.ratio) {
        (Some(Command::Mesh { mesh }), _) => mesh_info(&mesh),
        (Some(Command::BenchLinear { all_methods }), _) => bench_linear(all_methods),
        (None, Some(_)) => Err("the triaxial run (--ratio) is not implemented yet; see issue 4".to_string()),
        (None, None) => Err("nothing to do: give --ratio a:b:c or a subcommand (see --help)".to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn mesh_info(spec: &str) -> Result<(), String> {
    let mesh = load_mesh(spec, 1.0)?;
    let exact = std::f64::consts::PI / 6.0;
    println!("mesh {} ({}), hash {}", mesh.source.display(), mesh.kind.name(), mesh.hash);
    println!(
        "  nodes {}, cells {}, boundary faces {}, DOFs {}",
        mesh.n_nodes(),
        mesh.n_cells(),
        mesh.n_faces(),
        3 * mesh.n_nodes()
    );
    println!(
        "  volume {:.10} (π/6 = {:.10}, relative error {:.2e})",
        mesh.volume(),
        exact,
        (mesh.volume() - exact).abs() / exact
    );
    Ok(())
}

fn bench_linear(all_methods: bool) -> Result<(), String> {
    let material = IsotropicElastic::from_young_poisson(4000.0, 0.4);
    println!("mesh,dofs,matrix_nnz,method,ordering_s,symbolic_s,numeric_s,solve_s,factor_nnz");
    for (name, _) in SHIPPED {
        let mesh = load_mesh(name, 1.0)?;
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
            let mut solver = LinearSolver::new(pattern, order.as_deref(), method, 1).map_err(|e| e.to_string())?;
            let t_sym = t1.elapsed().as_secs_f64();
            let t2 = Instant::now();
            solver.factorize(&k).map_err(|e| e.to_string())?;
            let t_num = t2.elapsed().as_secs_f64();
            let mut x = r.clone();
            let t3 = Instant::now();
            solver.solve(&mut x).map_err(|e| e.to_string())?;
            let t_solve = t3.elapsed().as_secs_f64();
            let s = solver.stats();
            println!(
                "{name},{},{},{method:?},{t_order:.3},{t_sym:.3},{t_num:.3},{t_solve:.3},{}",
                s.dofs, s.matrix_nonzeros, s.factor_nonzeros
            );
        }
    }
    Ok(())
}
