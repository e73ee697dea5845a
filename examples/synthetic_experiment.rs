//! Writes the synthetic "measured" curves of `docs/examples/fit-ca/`: CA
//! (the preset) on the `coarse` mesh, 5:5:2 and 5:1:1 confined, to a dominant
//! strain of 0.15 with the run's own adaptive steps, as a tester would log
//! them: punch displacements in µm and punch forces in N, each force times
//! (1 + 0.01 N(0, 1)) from a fixed seed. `triaxfem fit` should give back CA's
//! σ_y0 within its standard error from these.
//!
//! `cargo run --release --example synthetic_experiment [OUT_DIR]`

use std::fmt::Write;

use triaxfem::config::MaterialParams;
use triaxfem::fit::Noise;
use triaxfem::mesh::Mesh;
use triaxfem::solver::stepper::{Simulation, SolverSettings, StopCriteria};

fn main() {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "docs/examples/fit-ca".into()));
    std::fs::create_dir_all(&out).expect("output directory");
    let ca = MaterialParams::preset("ca").expect("preset");
    let mesh = Mesh::shipped("coarse", ca.radius).expect("shipped").expect("valid");
    let mut noise = Noise(0x7e57_da7a);
    for (name, ratio) in [("ca-5-5-2", "5:5:2"), ("ca-5-1-1", "5:1:1")] {
        let mut sim =
            Simulation::new(&mesh, ca.model(), ratio.parse().expect("ratio"), false, SolverSettings::default())
                .expect("set-up");
        let outcome = sim.run(&StopCriteria::at_strain(0.15, 1000), 0.15 / 40.0, |_, _| true);
        eprintln!("{name}: {outcome:?}, {} steps", sim.history.len());
        let mut csv = String::from("# synthetic: CA on coarse, 1 % force noise (examples/synthetic_experiment.rs)\n");
        csv += "u_x_um,u_y_um,u_z_um,F_x_N,F_y_N,F_z_N\n";
        for r in &sim.history {
            let u = r.displacement.map(|v| 1e3 * v);
            let f = r.force.map(|v| v * (1.0 + 0.01 * noise.gauss()));
            writeln!(csv, "{:.4},{:.4},{:.4},{:.5},{:.5},{:.5}", u[0], u[1], u[2], f[0], f[1], f[2]).expect("string");
        }
        std::fs::write(out.join(format!("{name}.csv")), csv).expect("write");
    }
}
