//! `triaxfem fit`: material parameters recovered from measured curves.

mod common;

use std::path::{Path, PathBuf};

use common::TempDir;

use triaxfem::config::{LoadRatio, MaterialParams};
use triaxfem::fit::{self, Experiment, FitOptions, FitOutcome, FitReport, Mode, Noise, Param};
use triaxfem::run::load_mesh;
use triaxfem::solver::stepper::{Simulation, SolverSettings};

/// A measured curve made by a physical-unit run (radius `radius`, its own
/// material) through the strains `step, 2 step, …, reach`, written as CSV with
/// strains and forces, each force times (1 + noise · N(0, 1)).
fn synthetic_curve(
    dir: &Path,
    name: &str,
    ratio: &str,
    unconfined: bool,
    material: &MaterialParams,
    (step, reach): (f64, f64),
    noise: Option<&mut Noise>,
) -> PathBuf {
    let mesh = load_mesh("coarse", material.radius).unwrap();
    let ratio: LoadRatio = ratio.parse().unwrap();
    let mut sim = Simulation::new(&mesh, material.model(), ratio, unconfined, SolverSettings::default()).unwrap();
    let n = (reach / step).round() as usize;
    let strains: Vec<f64> = (1..=n).map(|i| i as f64 * step).collect();
    sim.follow_strains(&strains);
    let mut noise = noise;
    let mut csv = String::from("strain_x,strain_y,strain_z,force_x,force_y,force_z\n");
    for r in &sim.history {
        let f = r.force.map(|f| match noise.as_deref_mut() {
            Some(g) => f * (1.0 + 0.01 * g.gauss()),
            None => f,
        });
        csv += &format!("{},{},{},{},{},{}\n", r.strain[0], r.strain[1], r.strain[2], f[0], f[1], f[2]);
    }
    let path = dir.join(format!("{name}.csv"));
    std::fs::write(&path, csv).unwrap();
    path
}

/// The experiment file of `curves` (name, ratio, unconfined, punches).
fn experiment(dir: &Path, curves: &[(&str, &str, bool, &str)], step: f64) -> PathBuf {
    let mut toml = format!("base = \"ca\"\nmesh = \"coarse\"\nstep = {step}\n");
    for (name, ratio, unconfined, punches) in curves {
        toml += &format!(
            "\n[[curve]]\nfile = \"{name}.csv\"\nratio = \"{ratio}\"\nradius = 1.0\nunconfined = {unconfined}\n\
             punches = [{}]\nposition = {{ x = \"strain_x\", y = \"strain_y\", z = \"strain_z\" }}\n\
             force = {{ x = \"force_x\", y = \"force_y\", z = \"force_z\" }}\n",
            punches.split(',').map(|p| format!("\"{p}\"")).collect::<Vec<_>>().join(", ")
        );
    }
    let path = dir.join("experiment.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

fn scratch(name: &str) -> TempDir {
    TempDir::new("fit", name)
}

fn options(out: &Path, params: &[Param], start: &[(Param, f64)], fix: &[(Param, f64)]) -> FitOptions {
    FitOptions {
        params: params.to_vec(),
        fix: fix.to_vec(),
        start: start.to_vec(),
        bounds: Vec::new(),
        mesh: None,
        out: out.to_path_buf(),
        jobs: 1,
        mode: Mode::Run,
        max_iterations: 30,
        report: None,
    }
}

fn done(outcome: FitOutcome) -> FitReport {
    match outcome {
        FitOutcome::Done(r) => *r,
        FitOutcome::Pending { .. } => panic!("every run is made in Run mode"),
    }
}

fn estimate<'a>(r: &'a FitReport, name: &str) -> &'a fit::Estimate {
    r.parameters.iter().find(|p| p.name == name).expect("a fitted parameter")
}

/// `|value − truth| ≤ 2 σ`, with the numbers in the message.
fn within_two_sigma(r: &FitReport, name: &str, truth: f64) {
    let p = estimate(r, name);
    assert!(
        (p.value - truth).abs() <= 2.0 * p.std_error,
        "{name}: {} ± {} does not cover {truth} within 2σ\n{r:#?}",
        p.value,
        p.std_error
    );
}

/// Requirement (issue: synthetic recovery; a non-identifiable case is flagged):
/// curves of CA on `coarse` at two ratios (5:5:2, 5:1:1, to ε = 0.05) with 1 %
/// multiplicative noise give back σ_y0, k and n within two of their reported
/// standard errors from a start 30 % off; σ_y0 to better than 1 % (one standard
/// error), while CA's weak hardening (k ε̄pⁿ below 1 MPa at these strains) leaves
/// k and n unidentified, and the fit says so.
#[test]
fn noisy_curves_at_two_ratios_recover_sigma_y0_and_flag_the_hardening() {
    let dir = scratch("noisy");
    let ca = MaterialParams::preset("ca").unwrap();
    let (step, reach) = (0.01, 0.05);
    let mut noise = Noise(0x05ee_df17);
    synthetic_curve(&dir, "a", "5:5:2", false, &ca, (step, reach), Some(&mut noise));
    synthetic_curve(&dir, "b", "5:1:1", false, &ca, (step, reach), Some(&mut noise));
    let toml = experiment(&dir, &[("a", "5:5:2", false, "x,y,z"), ("b", "5:1:1", false, "x,y,z")], step);
    let exp = Experiment::from_toml(&toml).unwrap();
    let start = [(Param::SigmaY0, 0.7 * ca.sigma_y0), (Param::K, 1.3 * ca.k), (Param::N, 0.7 * ca.n)];
    let params = [Param::SigmaY0, Param::K, Param::N];
    let r = done(fit::fit(&exp, &options(&dir.join("out"), &params, &start, &[])).unwrap());
    eprintln!("noisy CA: {} iterations, {} runs, {:.1} s", r.iterations, r.runs_made, r.seconds);
    for (name, truth) in [("sigma_y0", ca.sigma_y0), ("k", ca.k), ("n", ca.n)] {
        within_two_sigma(&r, name, truth);
    }
    let s = estimate(&r, "sigma_y0");
    assert!(s.identified && s.std_error < 0.01 * s.value, "{s:?}");
    assert!(!estimate(&r, "n").identified, "n cannot be told from these data: {r:#?}");
    assert!(r.warnings.iter().any(|w| w.starts_with("n is not identified")), "{:?}", r.warnings);
}

/// Requirement (issue: the same with E free, uniaxial unconfined): a particle
/// between two platens (1:0:0 unconfined, to ε = 0.05) with 1 % noise, E, σ_y0,
/// k and n all free from a start 30 % off: all four within 2σ, E identified
/// with a standard error below 10 % (the elastic–plastic force of a sphere
/// depends on E / σ_y0 through the size of the elastic core), σ_y0 identified
/// (measured: 36.4 ± 2.2 MPa, the hardening trading with it on one curve), and
/// CA's weak hardening flagged again. With E, σ_y0 and k free, Euler's
/// relation replaces the σ_y0 run of every Jacobian.
#[test]
fn uniaxial_unconfined_curve_identifies_young_with_the_yield_stress() {
    let dir = scratch("uniaxial");
    let ca = MaterialParams::preset("ca").unwrap();
    let (step, reach) = (0.01, 0.05);
    let mut noise = Noise(0x0e_1a57);
    synthetic_curve(&dir, "u", "1:0:0", true, &ca, (step, reach), Some(&mut noise));
    let exp = Experiment::from_toml(&experiment(&dir, &[("u", "1:0:0", true, "x")], step)).unwrap();
    let start = [
        (Param::Young, 1.3 * ca.young),
        (Param::SigmaY0, 0.7 * ca.sigma_y0),
        (Param::K, 1.3 * ca.k),
        (Param::N, 0.7 * ca.n),
    ];
    let params = [Param::Young, Param::SigmaY0, Param::K, Param::N];
    let r = done(fit::fit(&exp, &options(&dir.join("out"), &params, &start, &[])).unwrap());
    eprintln!("uniaxial, E free: {} iterations, {} runs, {:.1} s", r.iterations, r.runs_made, r.seconds);
    eprintln!("{:?}", r.parameters.iter().map(|p| (p.name, p.value, p.std_error)).collect::<Vec<_>>());
    for (name, truth) in [("young", ca.young), ("sigma_y0", ca.sigma_y0), ("k", ca.k), ("n", ca.n)] {
        within_two_sigma(&r, name, truth);
    }
    let e = estimate(&r, "young");
    assert!(e.identified && e.std_error < 0.1 * e.value, "{e:?}");
    assert!(estimate(&r, "sigma_y0").identified, "{r:#?}");
    assert!(!estimate(&r, "n").identified, "{r:#?}");
}

/// Requirement (issue: the CA preset's own curve returns the preset to 1e-3),
/// and a fit resumes from its runs: the noise-free uniaxial curve of CA, fitted
/// for E and σ_y0 from a start 30 % off, gives CA's E and σ_y0 to 1e-3; planned
/// (`Plan`: no run made) and sharded (`Shard`) calls stop at the first round
/// that lacks runs; the fit made again from the same directory makes no run and
/// gives the same parameters bit for bit.
#[test]
fn the_ca_presets_own_uniaxial_curve_returns_the_preset_and_fits_resume() {
    let dir = scratch("preset");
    let ca = MaterialParams::preset("ca").unwrap();
    let (step, reach) = (0.01, 0.03);
    synthetic_curve(&dir, "u", "1:0:0", true, &ca, (step, reach), None);
    let exp = Experiment::from_toml(&experiment(&dir, &[("u", "1:0:0", true, "x")], step)).unwrap();
    let start = [(Param::Young, 1.3 * ca.young), (Param::SigmaY0, 0.7 * ca.sigma_y0)];
    let params = [Param::Young, Param::SigmaY0];
    let out = dir.join("out");
    let mut opts = options(&out, &params, &start, &[]);
    opts.mode = Mode::Plan;
    match fit::fit(&exp, &opts).unwrap() {
        FitOutcome::Pending { runs: 1, made: 0 } => {}
        other => panic!("the first round is the start point's one run: {other:?}"),
    }
    opts.mode = Mode::Shard(1, 1);
    match fit::fit(&exp, &opts).unwrap() {
        FitOutcome::Pending { runs: 1, made: 1 } => {}
        other => panic!("a shard makes its share of one round, the start run: {other:?}"),
    }
    match fit::fit(&exp, &opts).unwrap() {
        FitOutcome::Pending { runs: 3, made: 2 } => {}
        other => panic!("then the Jacobian's round: the start run (made) and two neighbours: {other:?}"),
    }
    opts.mode = Mode::Run;
    let first = done(fit::fit(&exp, &opts).unwrap());
    eprintln!("CA preset: {} iterations, {} runs, {:.1} s", first.iterations, first.runs_made, first.seconds);
    for (name, truth) in [("young", ca.young), ("sigma_y0", ca.sigma_y0)] {
        let p = estimate(&first, name);
        assert!((p.value - truth).abs() <= 1e-3 * truth, "{name}: {} vs {truth}", p.value);
    }
    assert!(first.runs_reused >= 3, "the sharded runs are reused: {}", first.runs_reused);
    let again = done(fit::fit(&exp, &opts).unwrap());
    assert_eq!(again.runs_made, 0, "every run is on disk");
    for (a, b) in first.parameters.iter().zip(&again.parameters) {
        assert_eq!(a.value.to_bits(), b.value.to_bits(), "{}", a.name);
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
    assert_eq!(json["parameters"][0]["name"], "young");
    assert!(json["correlation"][0][1].as_f64().unwrap().abs() <= 1.0);
    assert!(out.join("fit.png").is_file() && out.join("fit.svg").is_file());
}

/// Requirement (issue: malformed or inconsistent data get a one-line error
/// naming the file, line and column).
#[test]
fn bad_measured_data_are_rejected_naming_file_line_and_column() {
    let dir = scratch("bad");
    let exp = experiment(&dir, &[("c", "5:5:2", false, "x,z")], 0.005);
    let header = "strain_x,strain_y,strain_z,force_x,force_y,force_z\n";
    let cases = [
        ("0.01,0.01,0.004,1.0,1.0,0.5\n0.02,0.02,0.008,2.0,abc,1.0\n", None, "force"),
        ("0.01,0.01,0.004,1.0,1.0,0.5\n0.02,0.02,0.008,2.0,2.0,x1\n", Some((3, "force_z")), "is not a number"),
        (
            "0.01,0.01,0.004,1.0,1.0,0.5\n0.02,0.02,0.02,2.0,2.0,1.0\n",
            Some((3, "strain_z")),
            "does not follow the ratio 5:5:2",
        ),
        ("0.02,0.02,0.008,1.0,1.0,0.5\n0.01,0.01,0.004,2.0,2.0,1.0\n", Some((3, "strain_x")), "does not increase"),
        ("0.01,0.01,0.004,-1.0,1.0,0.5\n", Some((2, "force_x")), "negative"),
        ("0.01,0.01,0.004,1.0\n", Some((2, "force_z")), "the row has 4 fields"),
    ];
    for (rows, place, why) in cases {
        std::fs::write(dir.join("c.csv"), format!("{header}{rows}")).unwrap();
        match Experiment::from_toml(&exp) {
            Ok(_) if place.is_none() => {} // force_y is not a fitted punch: not read
            Ok(_) => panic!("accepted: {rows}"),
            Err(e) => {
                let text = e.to_string();
                assert!(!text.contains('\n'), "one line: {text}");
                let (line, column) = place.unwrap_or((0, ""));
                assert!(text.contains(&format!("c.csv:{line}: column '{column}'")) && text.contains(why), "{text}");
            }
        }
    }
    std::fs::write(dir.join("c.csv"), "strain_x,force_x\n0.01,1\n").unwrap();
    let e = Experiment::from_toml(&exp).unwrap_err().to_string();
    assert!(e.contains("c.csv:1: column 'strain_y': no such column"), "{e}");
    // A particle radius outside the range a run accepts names the value.
    let good = std::fs::read_to_string(&exp).unwrap();
    std::fs::write(&exp, good.replace("radius = 1.0", "radius = 1e300")).unwrap();
    let e = Experiment::from_toml(&exp).unwrap_err().to_string();
    assert!(e.contains("radius = 1e300: must be in [1e-6, 1e6] mm") && !e.contains('\n'), "{e}");
    // So do a model step and a measured force far out of range (they were
    // printed in 301 and 309 digits).
    std::fs::write(&exp, good.replace("step = 0.005", "step = 1e300")).unwrap();
    let e = Experiment::from_toml(&exp).unwrap_err().to_string();
    assert!(e.contains("step = 1e300: must be in (0, 0.05] (dominant strain)") && !e.contains('\n'), "{e}");
    std::fs::write(&exp, &good).unwrap();
    std::fs::write(dir.join("c.csv"), format!("{header}0.01,0.01,0.004,-1e308,1.0,0.5\n")).unwrap();
    let e = Experiment::from_toml(&exp).unwrap_err().to_string();
    assert!(e.contains("column 'force_x': force -1e308 N is negative"), "{e}");
    std::fs::write(dir.join("experiment.toml"), "curve = []\nbogus = 1\n").unwrap();
    let e = Experiment::from_toml(&exp).unwrap_err().to_string();
    assert!(e.contains("experiment.toml") && e.contains("line 2, column 1: unknown field `bogus`"), "{e}");
    assert!(fit::parse_params("sigma_y0,q").unwrap_err().to_string().contains("unknown parameter"));
    assert!(fit::parse_assignments("fix", "young=abc").unwrap_err().to_string().contains("--fix young=abc"));
}

/// The step-converged 5:5:5 curve of CA on `coarse` (the Richardson reference
/// of docs/verification.md, "Step accuracy", R = 1 mm) at ε = 0.02, 0.05 and
/// 0.10, as a measured curve in `dir/converged.csv`.
fn step_converged_curve(dir: &Path) {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/step-converged-coarse.csv");
    let mut csv = String::from("strain_x,strain_y,strain_z,force_x,force_y,force_z\n");
    for line in std::fs::read_to_string(fixture).unwrap().lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        let e: f64 = v[1].parse().unwrap();
        if v[0] == "5:5:5" && e <= 0.1 + 1e-9 {
            csv += &format!("{e},{e},{e},{},{},{}\n", v[2], v[3], v[4]);
        }
    }
    assert_eq!(csv.lines().count(), 4, "three reference strains");
    std::fs::write(dir.join("converged.csv"), csv).unwrap();
}

/// Requirement (the fit's model forces are step-converged where asked): fitted
/// to the step-converged CA curve (5:5:5 on `coarse`, ε = 0.02, 0.05, 0.10), σ_y0
/// alone free, the model of fixed 0.005 steps carries backward Euler's step
/// error (its forces 0.74, 4.30 and 2.37 % low there, docs/fit.md) into σ_y0,
/// and `richardson = true` (forces `2 F(0.0025) − F(0.005)`, −0.13, +0.21 and
/// +0.43 %) gives CA's 37 MPa back within 0.43 % + 0.15 %: the largest force
/// error of the extrapolation at these strains plus the reference's own
/// uncertainty. Without the extrapolation σ_y0 lies outside that bound, and
/// the fit reports the model's step error at its parameters (`step_error`,
/// estimated from a run of half the step, the largest over the path's steps:
/// measured −4.77 % at ε = 0.07), at least the −4.30 % measured at ε = 0.05
/// less the same bound, with a warning.
#[test]
fn richardson_extrapolated_model_forces_fit_the_step_converged_curve() {
    let dir = scratch("richardson");
    step_converged_curve(&dir);
    let ca = MaterialParams::preset("ca").unwrap();
    let toml = experiment(&dir, &[("converged", "5:5:5", false, "x")], 0.005);
    let plain = std::fs::read_to_string(&toml).unwrap();
    let start = [(Param::SigmaY0, 0.95 * ca.sigma_y0)];
    let bound = (0.43 + 0.15) / 100.0;
    let mut fitted = Vec::new();
    for richardson in [false, true] {
        std::fs::write(&toml, plain.replace("step = 0.005", &format!("step = 0.005\nrichardson = {richardson}")))
            .unwrap();
        let exp = Experiment::from_toml(&toml).unwrap();
        assert_eq!(exp.richardson, richardson);
        let out = dir.join(format!("out-{richardson}"));
        let mut opts = options(&out, &[Param::SigmaY0], &start, &[]);
        opts.mode = Mode::Plan;
        match fit::fit(&exp, &opts).unwrap() {
            FitOutcome::Pending { runs, made: 0 } if runs == 1 + richardson as usize => {}
            other => panic!("the start point's round: one run, and its half-step run to extrapolate: {other:?}"),
        }
        opts.mode = Mode::Run;
        let r = done(fit::fit(&exp, &opts).unwrap());
        let s = estimate(&r, "sigma_y0").value;
        eprintln!(
            "richardson = {richardson}: sigma_y0 {s:.4} MPa ({:+.3} %), {} iterations, {} runs, {:.1} s",
            100.0 * (s / ca.sigma_y0 - 1.0),
            r.iterations,
            r.runs_made,
            r.seconds
        );
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
        assert_eq!(json["richardson"], richardson);
        if richardson {
            assert!(json["step_error"].is_null(), "{}", json["step_error"]);
        } else {
            // The estimate F(0.005) / (2 F(0.0025) − F(0.005)) − 1 at the fit, the
            // largest over the path's steps to ε = 0.10: the deficit measured at
            // CA's parameters is −4.30 % at ε = 0.05, one of those steps, so the
            // estimate is at least that large less the same 0.43 % + 0.15 % (the
            // extrapolation's error and the reference's), negative, and at a step.
            let e = &json["step_error"];
            let (relative, strain) = (e["relative"].as_f64().unwrap(), e["strain"].as_f64().unwrap());
            eprintln!("estimated step error {:+.3} % at strain {strain}", 100.0 * relative);
            assert!(relative <= -0.0430 + bound, "{e}");
            let k = strain / 0.005;
            assert!((k - k.round()).abs() < 1e-9 && (0.005..=0.1 + 1e-9).contains(&strain), "{e}");
            assert!(r.warnings.iter().any(|w| w.starts_with("the model's step error is -4.")), "{:?}", r.warnings);
        }
        fitted.push(s);
    }
    assert!((fitted[1] / ca.sigma_y0 - 1.0).abs() <= bound, "extrapolated: {} MPa", fitted[1]);
    assert!((fitted[0] / ca.sigma_y0 - 1.0).abs() > bound, "one step size: {} MPa", fitted[0]);
    // A value that is not a boolean is a one-line error naming the file and key.
    std::fs::write(&toml, plain.replace("step = 0.005", "step = 0.005\nrichardson = 2")).unwrap();
    let e = Experiment::from_toml(&toml).unwrap_err().to_string();
    assert!(e.contains("experiment.toml") && e.contains("richardson") && !e.contains('\n'), "{e}");
}
