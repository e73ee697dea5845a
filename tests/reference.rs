//! Regression against the independent FEniCSx runs in `reference/fenicsx/`
//! (issue 7): triaxfem runs the same cases on the same mesh and its force–strain
//! curve of every loaded punch must follow the reference along the whole curve.
//!
//! The two codes share the mesh, the quadrature (4 points per cell, 3 per curved
//! face), the penalty (3000 E/R) and the continuum model, but nothing else: the
//! reference reads the mesh with gmsh, solves the three-field element as a mixed
//! P2/DG0/DG0 system (triaxfem condenses it per cell), codes the return map in
//! NumPy with a finite-difference tangent, and uses a pure penalty (triaxfem adds
//! Uzawa multipliers once a penetration exceeds 5e-5 R; the test checks that it
//! never needed to here). Driven along the same load path they solve the same
//! discrete equations, so their forces agree to the Newton tolerance (1e-7 of the
//! force; measured ≤ 2e-8 in all but one case) — except that an incremental step
//! with unilateral contact can have more than one converged solution: a contact
//! point at the threshold may end active in one code and inactive in the other,
//! and the forces then differ by up to that point's share of the punch force
//! (5:1:1 near ε_x = 0.287: 2.8e-4). Bound: `max(1e-6, min(w / A, 0.03)) F`, with `w` the
//! reference area of one contact point (the curved surface over the number of
//! points) and `A` the reference's contact area of that punch (octant); while the
//! patch holds fewer than 34 points (one point's share above 3 %) the 3 %
//! target caps it. docs/verification.md has the
//! measured figures and the comparison with triaxfem's default, coarser stepping.

mod common;

use std::path::Path;

use triaxfem::config::{LoadRatio, MaterialParams};
use triaxfem::mesh::Mesh;
use triaxfem::output::{history_csv, read_history};
use triaxfem::packing::Packing;
use triaxfem::solver::loadpath::LoadPath;
use triaxfem::solver::measures::Branch;
use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StepRecord, StopCriteria};

/// Bound on |F_triaxfem − F_reference| for a punch force `f` on an (octant)
/// contact area `area`, `point_area` the reference area of one contact point.
fn tolerance(f: f64, area: f64, point_area: f64) -> f64 {
    f * (1e-6_f64).max((point_area / area).min(0.03))
}

struct Case {
    mesh: &'static str,
    name: &'static str,
    ratio: &'static str,
    unconfined: bool,
}

const CASES: [Case; 6] = [
    Case { mesh: "medium", name: "5-5-5", ratio: "5:5:5", unconfined: false },
    Case { mesh: "coarse", name: "5-5-5", ratio: "5:5:5", unconfined: false },
    Case { mesh: "coarse", name: "5-5-2", ratio: "5:5:2", unconfined: false },
    Case { mesh: "coarse", name: "5-1-1", ratio: "5:1:1", unconfined: false },
    Case { mesh: "coarse", name: "0-0-1-unconfined", ratio: "0:0:1", unconfined: true },
    Case { mesh: "coarse", name: "0-0-1-unconfined-k0", ratio: "0:0:1", unconfined: true },
];

fn reference(mesh: &str, name: &str) -> (Vec<StepRecord>, serde_json::Value) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("reference/fenicsx").join(mesh);
    let history = read_history(&dir.join(format!("{name}.csv"))).expect("reference CSV reads");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap()).unwrap();
    assert_eq!(meta["completed"], true, "{mesh}/{name}: the reference run is complete");
    assert_eq!(meta["mesh"], format!("meshes/octant-{mesh}.msh"), "{mesh}/{name}: the reference's mesh");
    (history, meta)
}

/// The reference's material (CA, or CA with k = 0), from its JSON sidecar.
fn reference_material(meta: &serde_json::Value) -> triaxfem::material::J2Hencky {
    let m = &meta["material"];
    let value = |key: &str| m[key].as_f64().unwrap();
    MaterialParams {
        young: value("young_MPa"),
        nu: value("poisson"),
        sigma_y0: value("sigma_y0_MPa"),
        k: value("k_MPa"),
        n: value("n"),
        ..MaterialParams::preset("ca").unwrap()
    }
    .model()
}

/// Requirement: triaxfem agrees with the FEniCSx reference on the punch forces
/// along the whole curve (coarse mesh: 5:5:5, 5:5:2, 5:1:1 to D = 0.9, uniaxial
/// unconfined 0:0:1 to ε = 0.1 with CA and with k = 0; medium mesh: 5:5:5 to
/// D = 0.9), within the bound above (never more than the 3 % target).
#[test]
fn force_strain_curves_follow_the_fenicsx_reference() {
    let coarse = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let medium = Mesh::shipped("medium", 1.0).unwrap().unwrap();
    let results: Vec<(usize, Vec<StepRecord>, Vec<StepRecord>, f64)> = std::thread::scope(|s| {
        let handles: Vec<_> = CASES
            .iter()
            .enumerate()
            .map(|(k, case)| {
                let mesh = if case.mesh == "medium" { &medium } else { &coarse };
                s.spawn(move || {
                    let (theirs, meta) = reference(case.mesh, case.name);
                    assert_eq!(meta["ratio"], case.ratio);
                    assert_eq!(meta["unconfined"], case.unconfined);
                    let ratio: LoadRatio = case.ratio.parse().unwrap();
                    let material = reference_material(&meta);
                    // The reference's load path, step by step (its increments of
                    // 0.005, halved where its Newton failed), with enough Newton
                    // iterations (the reference allows 30 with a line search) that
                    // triaxfem needs no cutback of its own.
                    let settings = SolverSettings { max_newton: 40, ..Default::default() };
                    let mut sim = Simulation::new(mesh, material, ratio, case.unconfined, settings).unwrap();
                    let strains: Vec<f64> = theirs.iter().map(StepRecord::dominant_strain).collect();
                    let outcome = sim.follow_strains(&strains);
                    assert!(matches!(outcome, Outcome::Completed { .. }), "{}/{}: {outcome:?}", case.mesh, case.name);
                    assert_eq!(
                        sim.counters.uzawa_rounds, 0,
                        "{}/{}: the bound assumes a pure penalty",
                        case.mesh, case.name
                    );
                    (k, theirs, sim.history, sim.contact.total_weight() / sim.contact.n_points() as f64)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut worst = Vec::new();
    for (k, theirs, ours, point_area) in results {
        let case = &CASES[k];
        // triaxfem's own history along the reference path is guarded by a
        // fixture of the octant solve (recorded before the solver core was
        // split); the default reduced symmetric solve follows it to the Newton
        // residual tolerance with the same iterations (`tests/regression.rs`).
        common::assert_history_close_to_fixture(
            &format!("fenicsx-path-{}-{}.csv", case.mesh, case.name),
            &history_csv(&ours),
            SolverSettings::default().residual_tol,
        );
        let mut max_err = 0.0_f64;
        let mut compared = 0;
        for r in &theirs {
            let e = r.dominant_strain();
            let ours = ours
                .iter()
                .find(|o| (o.dominant_strain() - e).abs() < 1e-12)
                .expect("triaxfem stopped at every reference strain");
            for axis in (0..3).filter(|&i| r.force[i] > 0.0) {
                let (f, diff) = (ours.force[axis], (ours.force[axis] - r.force[axis]).abs());
                assert!(
                    diff <= tolerance(r.force[axis], r.area[axis] / 4.0, point_area),
                    "{}/{} punch {axis} at ε = {:.4}: triaxfem {f:.6} N vs FEniCSx {:.6} N ({:.2e} relative)",
                    case.mesh,
                    case.name,
                    r.strain[axis],
                    r.force[axis],
                    diff / r.force[axis]
                );
                max_err = max_err.max(diff / r.force[axis]);
                compared += 1;
            }
        }
        assert!(compared >= 20, "{}/{}: only {compared} points compared", case.mesh, case.name);
        assert!(theirs.last().unwrap().relative_density > 0.9 - 1e-9 || case.unconfined);
        worst.push(format!("{}/{} {max_err:.1e}", case.mesh, case.name));
    }
    eprintln!("largest relative force difference: {}", worst.join(", "));
}

/// Requirement: triaxfem's unloading follows the FEniCSx reference along a load–
/// unload path: perfectly plastic CA (k = 0), uniaxial unconfined 0:0:1 on
/// `coarse`, loaded to ε = 0.02 in the reference's steps and unloaded along the
/// ratio to 0.014 in steps of 5e-4 (just above lift-off, 0.01365 in triaxfem). triaxfem
/// drives the same path as a polyline through the reference's strains (each a
/// corner, so each a converged step) and its punch force must agree with the
/// reference at every step of both branches within the bound above.
#[test]
fn unloading_follows_the_fenicsx_reference() {
    let coarse = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let (theirs, meta) = reference("coarse", "0-0-1-unconfined-k0-unload");
    assert_eq!((meta["ratio"].as_str(), meta["unconfined"].as_bool()), (Some("0:0:1"), Some(true)));
    let material = reference_material(&meta);
    let unloading = theirs.iter().filter(|r| r.branch == Branch::Unloading).count();
    assert!(unloading >= 10, "the reference has an unloading branch ({unloading} steps)");
    let targets: Vec<[f64; 3]> = theirs.iter().map(|r| r.strain).collect();
    let path = LoadPath::polyline(&targets, coarse.radius).unwrap();
    let settings = SolverSettings { max_newton: 40, ..Default::default() };
    let mut sim = Simulation::with_path(&coarse, material, path, [false, false, true], settings).unwrap();
    let stop = StopCriteria::end_of_path(500);
    let outcome = sim.run(&stop, 0.005, |_, _| true);
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    assert_eq!(sim.counters.uzawa_rounds, 0, "the bound assumes a pure penalty");
    let point_area = sim.contact.total_weight() / sim.contact.n_points() as f64;
    let mut from = 0;
    let mut worst = 0.0_f64;
    for r in &theirs {
        let k = (from..sim.history.len())
            .find(|&k| {
                let o = &sim.history[k];
                o.branch == r.branch && (o.strain[2] - r.strain[2]).abs() < 1e-12
            })
            .unwrap_or_else(|| panic!("triaxfem reached strain {} ({:?})", r.strain[2], r.branch));
        from = k + 1;
        let ours = sim.history[k].force[2];
        let diff = (ours - r.force[2]).abs();
        assert!(
            diff <= tolerance(r.force[2], r.area[2] / 4.0, point_area),
            "{:?} at ε = {:.4}: triaxfem {ours:.6} N vs FEniCSx {:.6} N ({:.2e} relative)",
            r.branch,
            r.strain[2],
            r.force[2],
            diff / r.force[2]
        );
        worst = worst.max(diff / r.force[2]);
    }
    eprintln!("largest relative force difference along load and unload: {worst:.1e}");
}

/// Requirement (issue 17): in a BCC and an FCC packing (CA, hydrostatic 5:5:5,
/// `coarse`; BCC to D = 0.95, past the onset of its second neighbours, FCC to
/// D = 0.9) triaxfem agrees with the FEniCSx reference extended to
/// inclined planes (`reference/fenicsx/triaxial.py --packing`), plane by plane:
/// the force of one contact of every plane that carries load, along the
/// reference's load path, within the bound above (the octant's share of the
/// contact area in place of the punch's). triaxfem's own history along the path
/// is guarded by a fixture (to the Newton tolerance, as above).
#[test]
fn packings_follow_the_fenicsx_reference() {
    let coarse = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let cases = [(Packing::Bcc, "bcc-5-5-5"), (Packing::Fcc, "fcc-5-5-5")];
    let results: Vec<_> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(packing, name)| {
                let coarse = &coarse;
                s.spawn(move || {
                    let (theirs, meta) = reference("coarse", name);
                    assert_eq!(meta["packing"], packing.name());
                    let ratio: LoadRatio = meta["ratio"].as_str().unwrap().parse().unwrap();
                    let settings = SolverSettings { max_newton: 40, ..Default::default() };
                    let mut sim = Simulation::new(coarse, reference_material(&meta), ratio, false, settings)
                        .unwrap()
                        .in_packing(packing);
                    let strains: Vec<f64> = theirs.iter().map(StepRecord::dominant_strain).collect();
                    let outcome = sim.follow_strains(&strains);
                    assert!(matches!(outcome, Outcome::Completed { .. }), "{name}: {outcome:?}");
                    assert_eq!(sim.counters.uzawa_rounds, 0, "{name}: the bound assumes a pure penalty");
                    (packing, name, theirs, sim.history, sim.contact.total_weight() / sim.contact.n_points() as f64)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (packing, name, theirs, ours, point_area) in results {
        common::assert_history_close_to_fixture(
            &format!("fenicsx-path-coarse-{name}.csv"),
            &triaxfem::output::history_csv_for(&ours, packing),
            SolverSettings::default().residual_tol,
        );
        let (mut compared, mut worst) = (0, 0.0_f64);
        for r in &theirs {
            let e = r.dominant_strain();
            let o = ours.iter().find(|o| (o.dominant_strain() - e).abs() < 1e-12).expect("every reference strain");
            for nb in packing.neighbours().into_iter().filter(|nb| r.contact_force[nb.slot] > 0.0) {
                let (f, want) = (o.contact_force[nb.slot], r.contact_force[nb.slot]);
                let bound = tolerance(want, r.contact_area[nb.slot] * nb.octant_share, point_area);
                assert!(
                    (f - want).abs() <= bound,
                    "{name} plane {} at ε = {e:.4}: triaxfem {f:.6} N vs FEniCSx {want:.6} N ({:.2e} relative)",
                    triaxfem::contact::SLOT_NAMES[nb.slot],
                    (f - want).abs() / want
                );
                worst = worst.max((f - want).abs() / want);
                compared += 1;
            }
        }
        assert!(compared >= 10, "{name}: only {compared} points compared");
        assert!(theirs.last().unwrap().relative_density > 0.9 - 1e-9, "{name}: the reference reaches D = 0.9");
        eprintln!("{name}: largest relative contact-force difference {worst:.1e} over {compared} points");
    }
}
