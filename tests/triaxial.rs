//! The triaxial run: contact, loading, Newton and the physics it must reproduce
//! (issue 4). Most runs here use the `coarse` mesh and small strains so the suite
//! stays fast (Hertz runs on `medium`, the perfectly plastic band on the
//! pole-refined `meshes/octant-zpole.msh`); the measured figures on `medium` and
//! `paper` are in `docs/verification.md`.

use std::path::Path;

mod common;

use triaxfem::analytic::{hertz_force, nonlocal_equal_force, zunker_kamrin_pressure_ratio, HYDROSTATIC_NORMALS};
use triaxfem::config::{LoadRatio, MaterialParams};
use triaxfem::material::{Hardening, IsotropicElastic, J2Hencky};
use triaxfem::mesh::Mesh;
use triaxfem::solver::linear::Method;
use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StopCriteria};

fn coarse() -> Mesh {
    Mesh::shipped("coarse", 1.0).unwrap().unwrap()
}

fn ca() -> J2Hencky {
    MaterialParams::preset("ca").unwrap().model()
}

fn strain_stop(e: f64) -> StopCriteria {
    StopCriteria::at_strain(e, 1000)
}

fn simulate<'m>(
    mesh: &'m Mesh,
    material: J2Hencky,
    ratio: &str,
    unconfined: bool,
    settings: SolverSettings,
    max_strain: f64,
    first_step: f64,
) -> Simulation<'m> {
    let ratio: LoadRatio = ratio.parse().unwrap();
    let mut sim = Simulation::new(mesh, material, ratio, unconfined, settings).unwrap();
    let outcome = sim.run(&strain_stop(max_strain), first_step, |_, _| true);
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    sim
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs())
}

/// An elastic particle: J2 with the yield stress out of reach.
fn elastic(young: f64, nu: f64) -> J2Hencky {
    J2Hencky { elastic: IsotropicElastic::from_young_poisson(young, nu), hardening: Hardening::perfectly_plastic(1e7) }
}

/// `(u/R, F/F_Hertz − 1)` of the z punch at every step of a uniaxial run of
/// `elastic(4000, 0.4)` (R = 1) from u/R = 0.005 on (where the patch spans
/// more than a face of `medium`; on `coarse` only with six points).
fn hertz_errors(sim: &Simulation) -> Vec<(f64, f64)> {
    sim.history
        .iter()
        .map(|rec| (rec.displacement[2], rec.force[2]))
        .filter(|&(u, _)| u >= 0.005 - 1e-12)
        .map(|(u, f)| (u, f / hertz_force(4000.0, 0.4, 1.0, u) - 1.0))
        .collect()
}

/// Requirement: symmetric ratios give equal punch forces to 1e-6 relative —
/// 5:5:5 all three, 5:5:2 x = y, 5:2:2 y = z. The shipped meshes are exactly
/// symmetric under permutations of the axes (`meshes/octant.py`), so only
/// round-off and the Newton tolerance (1e-7 of the force) separate them.
#[test]
fn symmetric_ratios_give_equal_forces() {
    let mesh = coarse();
    for (ratio, pairs) in [("5:5:5", vec![(0, 1), (1, 2)]), ("5:5:2", vec![(0, 1)]), ("5:2:2", vec![(1, 2)])] {
        let sim = simulate(&mesh, ca(), ratio, false, SolverSettings::default(), 0.02, 0.005);
        for rec in &sim.history {
            for &(a, b) in &pairs {
                assert!(
                    rel(rec.force[a], rec.force[b]) < 1e-6,
                    "{ratio} step {}: F{a} = {} vs F{b} = {}",
                    rec.step,
                    rec.force[a],
                    rec.force[b]
                );
            }
        }
        assert!(sim.history.last().unwrap().force[0] > 5.0, "{ratio}: the punches did load the particle");
    }
}

/// Requirement: punch force = integral of the contact pressure = sum of the
/// contact nodal forces = reaction of the opposite symmetry plane, to 1e-8
/// relative (with a Newton tolerance of 1e-11 so that equilibrium holds to that
/// level), and contact is complementary: a contact point of punch z carries
/// pressure only where it touches (its gap is below the penetration tolerance,
/// `5e-5 R`), so no Uzawa multiplier left from an earlier state pulls on a point
/// that has lifted off.
#[test]
fn punch_force_equals_pressure_integral_and_reactions() {
    let mesh = coarse();
    let settings = SolverSettings { residual_tol: 1e-11, increment_tol: 1e-12, ..Default::default() };
    let mut sim = simulate(&mesh, ca(), "5:3:2", false, settings, 0.02, 0.005);
    let last = *sim.history.last().unwrap();
    let nodal = sim.contact_nodal_sum();
    let reactions = sim.reactions();
    for i in 0..3 {
        let octant = last.force[i] / 4.0;
        assert!(octant > 0.1, "punch {i} is in contact");
        assert!(rel(octant, nodal[i]) < 1e-8, "punch {i}: pressure integral {octant} vs nodal sum {}", nodal[i]);
        assert!(rel(octant, reactions[i]) < 1e-8, "punch {i}: {octant} vs symmetry reaction {}", reactions[i]);
    }
    let tol = SolverSettings::default().penetration_tol * mesh.radius;
    let profile = sim.contact_profile();
    assert!(profile.iter().any(|&(_, _, p)| p > 0.0));
    for (r, gap, p) in profile {
        assert!(p <= 0.0 || gap <= tol, "point at {r:.4} mm from the z axis: pressure {p} MPa at gap {gap:.2e} mm");
    }
    for rec in &sim.history {
        // Penetration stays below 1e-4 R at every converged step.
        assert!(rec.max_penetration < 1e-4, "step {}: penetration {}", rec.step, rec.max_penetration);
    }
}

/// Requirement: with return-map sub-steps (`--substeps 4`) and the mirror
/// reduction (5:5:2: only one cell of each mirror pair is integrated in a
/// step), the whole octant assembled at the converged state still balances:
/// the reaction of each symmetry plane equals its punch's octant force, to the
/// 1e-8 of the test above. Only a whole assembly like this one updates the
/// image cells, whose committed gradients (the sub-steps' chord start) are
/// never written. It is right because a point updated at its own committed
/// state does not flow (the return map's tolerance), so no sub-step runs;
/// with the sub-steps forced at every point the reaction is 2 % off
/// (checked).
#[test]
fn sub_stepped_mirror_runs_keep_reactions_equal_to_punch_forces() {
    mirror_run_keeps_reactions_equal_to_punch_forces(SolverSettings { substeps: 4, ..Default::default() });
}

/// Requirement: the same with the midpoint flow rule (`--flow midpoint`),
/// which needs the committed gradients the image cells do not have: at their
/// own committed state no point flows, so the rule's backward-Euler check
/// returns the elastic update without them.
#[test]
fn midpoint_mirror_runs_keep_reactions_equal_to_punch_forces() {
    let flow = triaxfem::material::FlowRule::Midpoint;
    mirror_run_keeps_reactions_equal_to_punch_forces(SolverSettings { flow, ..Default::default() });
}

/// The check of the two tests above: 5:5:2 on `coarse` to ε = 0.02 with `base`
/// and tight Newton tolerances; each symmetry plane's reaction against its
/// punch's octant force.
fn mirror_run_keeps_reactions_equal_to_punch_forces(base: SolverSettings) {
    let mesh = coarse();
    let settings = SolverSettings { residual_tol: 1e-11, increment_tol: 1e-12, ..base };
    let mut sim = simulate(&mesh, ca(), "5:5:2", false, settings, 0.02, 0.005);
    assert!(sim.symmetry_group().len() > 1, "5:5:2 is solved with the mirror reduction");
    let last = *sim.history.last().unwrap();
    let reactions = sim.reactions();
    for i in 0..3 {
        let octant = last.force[i] / 4.0;
        assert!(rel(octant, reactions[i]) < 1e-8, "punch {i}: {octant} vs symmetry reaction {}", reactions[i]);
    }
}

/// Requirement: Newton converges quadratically in a plastic step: once the contact
/// set has settled (here: residual ratio below 10⁻³), each ratio is bounded by
/// `100 r_k²`. Pairs whose second ratio is within 100× of the round-off floor (the
/// last, converged ratio) are left out. Measured trace on coarse 5:5:5 at ε = 0.02:
/// 0.34, 0.46, 0.11, 0.061, 4.5e-3, 1.2e-3, 5.0e-5, 4.7e-8, 1.9e-12, 1.6e-12 (floor);
/// a linear rate of 0.1 from 5e-5 would give 5e-6 ≫ 100 · (5e-5)² = 2.5e-7.
#[test]
fn newton_converges_quadratically_in_a_plastic_step() {
    let mesh = coarse();
    let settings = SolverSettings { residual_tol: 1e-11, increment_tol: 1e-12, ..Default::default() };
    let sim = simulate(&mesh, ca(), "5:5:5", false, settings, 0.02, 0.005);
    assert!(sim.history.last().unwrap().max_eqps > 0.01, "the step is plastic");
    let t = &sim.newton_trace;
    let floor = *t.last().unwrap();
    let pairs: Vec<(f64, f64)> =
        t.windows(2).map(|w| (w[0], w[1])).filter(|&(a, b)| a < 1e-3 && b > 100.0 * floor).collect();
    assert!(!pairs.is_empty(), "no iterations in the asymptotic range: {t:?}");
    for (a, b) in pairs {
        assert!(b <= 100.0 * a * a, "not quadratic ({a:.2e} → {b:.2e}): {t:?}");
    }
}

/// Requirement: plastic flow is isochoric; the particle's volume changes only
/// elastically. By the virial theorem the mean stress of the particle is
/// `σ_m = −Σ_i F_i (2R − δ_i) / (3 V)`; the elastic volume change is then
/// `ln(V/V₀) ≈ σ_m / K` (Hencky: ln J = tr τ / 3K). The measured particle volume
/// must agree with it within 5 % of the change itself, which is about 1 % of the
/// equivalent plastic strain reached — plastic dilatation of even 1 % of the
/// plastic strain would break it.
#[test]
fn particle_volume_changes_only_elastically() {
    let mesh = coarse();
    let material = ca();
    let sim = simulate(&mesh, material, "5:5:5", false, SolverSettings::default(), 0.08, 0.005);
    let r = 1.0;
    let v0 = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let last = sim.history.last().unwrap();
    let v = last.particle_volume;
    let sigma_m = -(0..3).map(|i| last.force[i] * (2.0 * r - 2.0 * last.displacement[i])).sum::<f64>() / (3.0 * v);
    let predicted = sigma_m / material.elastic.bulk();
    let measured = (v / v0).ln();
    assert!(last.max_eqps > 0.1, "deep enough into plasticity: {}", last.max_eqps);
    assert!((measured - predicted).abs() < 0.05 * predicted.abs(), "ln(V/V0) {measured:.3e} vs σm/K {predicted:.3e}");
}

/// Requirement: elastic uniaxial compression (`0:0:1 --unconfined`) follows Hertz,
/// `F = (4/3) E/(1 − ν²) √R u^{3/2}` per contact, at small strain.
///
/// Tolerance from the mesh study (`examples/hertz_study.rs`, docs/verification.md),
/// FE − Hertz relative error:
///
/// | u/R | 0.005 | 0.0075 | 0.01 | 0.015 | 0.02 |
/// |---|---|---|---|---|---|
/// | coarse | −9.6 % | −4.2 % | +4.9 % | +4.0 % | +5.6 % |
/// | medium | +4.3 % | +2.6 % | +3.2 % | +5.4 % | +6.4 % |
///
/// Below u/R ≈ 0.005 the contact radius √(Ru) is under one face and the error
/// jumps as contact points engage; at u/R = 0.02 the meshes agree to 0.8 %, so
/// the remaining +6 % is Hertz's own small-deformation error (a/R = 0.14). On
/// medium, for 0.005 ≤ u/R ≤ 0.02: 7 %.
#[test]
fn elastic_uniaxial_compression_follows_hertz() {
    let mesh = Mesh::shipped("medium", 1.0).unwrap().unwrap();
    let settings = SolverSettings { max_step: 0.0025, ..Default::default() };
    let sim = simulate(&mesh, elastic(4000.0, 0.4), "0:0:1", true, settings, 0.02, 0.0025);
    let errors = hertz_errors(&sim);
    for &(u, err) in &errors {
        assert!(err.abs() < 0.07, "u/R = {u}: FE vs Hertz {err:+.4}");
    }
    assert!(errors.len() >= 6);
    for rec in &sim.history {
        assert_eq!(rec.force[0], 0.0);
        assert_eq!(rec.force[1], 0.0);
    }
}

/// Requirement: six contact points per curved face (`--contact-points 6`,
/// `contact::FaceRule::Six`) resolve the contact patch at a smaller radius than
/// three: on `coarse`, elastic uniaxial compression follows Hertz within the
/// 7 % bound of the `medium` test above from u/R = 0.005 on, where three points
/// on `coarse` do not (measured, steps of 0.00125: six points +0.1 … +6.5 % for
/// 0.005 ≤ u/R ≤ 0.02; three points −9.6 % and −15.8 % at u/R = 0.005 and
/// 0.00625, then +2 … +6 %). So the test also fails if the rule is not applied.
#[test]
fn six_contact_points_resolve_the_hertz_patch_on_the_coarse_mesh() {
    use triaxfem::contact::FaceRule;
    let mesh = coarse();
    let worst = |rule| {
        let settings = SolverSettings { max_step: 0.00125, contact_rule: rule, ..Default::default() };
        let sim = simulate(&mesh, elastic(4000.0, 0.4), "0:0:1", true, settings, 0.02, 0.00125);
        let errors = hertz_errors(&sim);
        assert!(errors.len() >= 12, "{} steps in 0.005 ≤ u/R ≤ 0.02", errors.len());
        errors.iter().fold(0.0f64, |m, &(_, e)| m.max(e.abs()))
    };
    let (six, three) = (worst(FaceRule::Six), worst(FaceRule::Three));
    assert!(six < 0.07, "six points: {six:.4} from Hertz");
    assert!(three > 0.07, "three points: {three:.4} from Hertz (the coarse patch is under-resolved)");
}

/// Requirement: a six-point run resumes from its checkpoint file (every contact
/// point's multipliers) to the same history, bit for bit, as a run that never
/// stopped; its checkpoint does not restore into a three-point run, whose
/// contact points are others (a typed error, not a panic). A run directory's
/// checkpoint header carries the rule with the rest of the configuration, and
/// a header from before the option reads as three points.
#[test]
fn a_six_point_run_resumes_bit_identically_and_only_into_six_points() {
    use triaxfem::contact::FaceRule;
    let mesh = coarse();
    let ratio: LoadRatio = "5:5:2".parse().unwrap();
    let settings = |rule| SolverSettings { contact_rule: rule, ..Default::default() };
    let fresh = |rule| Simulation::new(&mesh, ca(), ratio.clone(), false, settings(rule)).unwrap();
    let stop = strain_stop(0.02);
    let mut whole = fresh(FaceRule::Six);
    assert!(matches!(whole.run(&stop, 0.002, |_, _| true), Outcome::Completed { .. }));
    let mut first = fresh(FaceRule::Six);
    assert!(matches!(first.run(&stop, 0.002, |_, rec| rec.step < 4), Outcome::Incomplete { .. }));
    let saved = common::through_file(&first.checkpoint(), "six-points");
    let err = fresh(FaceRule::Three).restore(saved.clone()).expect_err("three points are other contact points");
    assert!(err.contains("contact points"), "{err}");
    let mut resumed = fresh(FaceRule::Six);
    resumed.restore(saved).unwrap();
    assert!(matches!(resumed.run(&stop, 0.002, |_, _| true), Outcome::Completed { .. }));
    let csv = |h| triaxfem::output::history_csv_for(h, triaxfem::packing::Packing::Sc);
    assert_eq!(csv(&resumed.history), csv(&whole.history));

    let config = triaxfem::run::RunConfig {
        contact_rule: FaceRule::Six,
        ..triaxfem::run::RunConfig::new(ratio.clone(), MaterialParams::preset("ca").unwrap(), "coarse", "x".into())
    };
    let mut header = serde_json::to_value(&config).unwrap();
    assert_eq!(header["contact_rule"], "six");
    let back: triaxfem::run::RunConfig = serde_json::from_value(header.clone()).unwrap();
    assert_eq!(back.contact_rule, FaceRule::Six);
    header.as_object_mut().unwrap().remove("contact_rule");
    let old: triaxfem::run::RunConfig = serde_json::from_value(header).unwrap();
    assert_eq!(old.contact_rule, FaceRule::Three);
}

/// Requirement: elastic hydrostatic compression (5:5:5) follows the nonlocal
/// multi-contact law of Gonzalez & Cuitiño (2012) at small strain, and not Hertz:
/// the six contacts of the sphere stiffen one another (`triaxfem::analytic` has the
/// law, its Boussinesq kernel and why ν is near 1/2 here: the kernel is GC's law
/// exactly at ν = 1/2, per Brodu et al. 2015).
///
/// ν = 0.49 (E = 4000 MPa, σ_y out of reach), steps of 0.0025 to u/R = 0.02.
/// Mesh study (`examples/nonlocal_study.rs`, docs/verification.md), FE ÷ nonlocal
/// law for 0.005 ≤ u/R ≤ 0.02: coarse 0.82–1.00 (0.96–1.00 from u/R = 0.01),
/// medium 0.973–1.005, paper 0.969–0.988. Below u/R ≈ 0.005 the patch is under
/// one face (medium 0.78 at 0.0025). Bound on medium: 5 % (medium's largest
/// deviation, 2.7 %, plus the coarse-to-medium change from u/R = 0.01, up to
/// 2.4 %; paper stays inside it). Hertz is 11–22 % below the law over the same
/// range; from u/R = 0.01, where the law is 18 % or more above Hertz, the FE force
/// must also be more than 10 % above Hertz (measured 15–26 % on all three meshes),
/// so the test tells the two laws apart.
#[test]
fn elastic_hydrostatic_compression_follows_the_nonlocal_contact_law() {
    let mesh = Mesh::shipped("medium", 1.0).unwrap().unwrap();
    let (young, nu) = (4000.0, 0.49);
    let material = elastic(young, nu);
    let settings = SolverSettings { max_step: 0.0025, ..Default::default() };
    let sim = simulate(&mesh, material, "5:5:5", false, settings, 0.02, 0.0025);
    let mut checked = 0;
    for rec in &sim.history {
        let u = rec.displacement[2];
        if u < 0.005 - 1e-12 {
            continue;
        }
        let nonlocal = nonlocal_equal_force(young, nu, 1.0, u, &HYDROSTATIC_NORMALS).unwrap();
        let hertz = hertz_force(young, nu, 1.0, u);
        let f = rec.force[2];
        assert!((f / nonlocal - 1.0).abs() < 0.05, "u/R = {u}: FE {f:.4} N vs nonlocal {nonlocal:.4} N");
        if u >= 0.01 - 1e-12 {
            assert!(f > 1.10 * hertz, "u/R = {u}: FE {f:.4} N is not clear of Hertz {hertz:.4} N");
        }
        checked += 1;
    }
    assert!(checked >= 6, "only {checked} steps in 0.005 ≤ u/R ≤ 0.02");
}

/// Requirement: for an elastic–perfectly plastic sphere (CA elasticity, σ_y = 37
/// MPa, k = 0) in uniaxial unconfined compression, the mean contact pressure F/A
/// stays within 10 % of Zunker & Kamrin's fit `p/σ_y = 1 + 1.75 exp(−4.4 u/R)` for
/// 0.02 ≤ u/R ≤ 0.1 (docs/theory.md §10; that fit and Jackson & Green's agree within 3 %).
///
/// The contact area is counted from the active contact points, so it is only as good
/// as the patch edge is resolved: on the uniform shipped meshes it jumps by a ring
/// of points at a time and p/σ_y comes out 0.9–1.45 × the fit on coarse and
/// 0.97–1.14 × on `paper`. `meshes/octant-zpole.msh` puts size R/33 on the cap
/// the edge crosses (within 0.48 R of the z pole, 0.06 R deep) and is coarse
/// elsewhere (2 920 cells, mirror-symmetric in x and y, so the run solves half
/// the unknowns). Mesh study (docs/verification.md): this mesh gives
/// 0.970–1.049 over 50 steps, the earlier whole-octant one 0.969–1.056, one with
/// the bulk at R/6.7 (3 773 cells) 0.962–1.059, one with R/40 on the cap (7 927
/// cells) 0.955–1.040; the band is the requirement's.
#[test]
fn perfectly_plastic_mean_contact_pressure_follows_the_published_band() {
    let mesh = Mesh::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("meshes/octant-zpole.msh"), 1.0).unwrap();
    let material = J2Hencky { hardening: Hardening::perfectly_plastic(37.0), ..ca() };
    let sim = simulate(&mesh, material, "0:0:1", true, SolverSettings::default(), 0.1, 0.005);
    let mut checked = 0;
    for rec in &sim.history {
        let u = rec.displacement[2];
        if u < 0.02 - 1e-12 {
            continue;
        }
        let zk = zunker_kamrin_pressure_ratio(u, 1.0);
        let p = rec.mean_pressure[2] / 37.0;
        assert!((p / zk - 1.0).abs() < 0.10, "u/R = {u}: p/σy = {p:.3} vs Zunker–Kamrin {zk:.3}");
        checked += 1;
    }
    assert!(checked >= 30, "only {checked} steps in 0.02 ≤ u/R ≤ 0.1");
    assert!((sim.history.last().unwrap().displacement[2] - 0.1).abs() < 1e-12);
}

/// Requirement: hydrostatic (5:5:5) compression of CA stiffens sharply as the cell
/// closes: the slope dF/dε between the last two steps before D = 0.95 is more than
/// three times the slope in the early plastic range (ε = 0.02–0.04), where the
/// curve follows the Abbott–Firestone line. Measured on coarse: 696 N and 2505 N
/// per unit strain (ratio 3.6); medium gives the same final force within 1 %.
#[test]
fn hydrostatic_compression_stiffens_as_density_approaches_one() {
    let mesh = coarse();
    let ratio: LoadRatio = "5:5:5".parse().unwrap();
    let mut sim = Simulation::new(&mesh, ca(), ratio, false, SolverSettings::default()).unwrap();
    let stop = StopCriteria {
        relative_density: Some(0.95),
        dominant_strain: None,
        force: None,
        max_steps: 1000,
        then_unload: false,
    };
    let target = sim.strain_at_density(0.95).unwrap();
    let outcome = sim.run(&stop, target / 40.0, |_, _| true);
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    let h = &sim.history;
    let force_at = |e: f64| {
        let i = h.iter().position(|r| r.strain[0] >= e).unwrap();
        let (a, b) = (&h[i - 1], &h[i]);
        a.force[0] + (b.force[0] - a.force[0]) * (e - a.strain[0]) / (b.strain[0] - a.strain[0])
    };
    let early = (force_at(0.04) - force_at(0.02)) / 0.02;
    let n = h.len();
    let late = (h[n - 1].force[0] - h[n - 2].force[0]) / (h[n - 1].strain[0] - h[n - 2].strain[0]);
    assert!((h[n - 1].relative_density - 0.95).abs() < 1e-9);
    assert!(late > 3.0 * early, "late slope {late} vs early {early}");
}

/// 5:5:2 on `mesh` to ε = 0.1 with only three Newton iterations allowed and a
/// smallest increment of 1e-3, reuse off (the tests below rely on the iteration
/// counts of exact Newton corrections): the first steps converge, a later one
/// cannot. The simulation and its incomplete outcome's reason.
fn forced_to_fail(mesh: &Mesh) -> (Simulation<'_>, String) {
    let settings = SolverSettings { max_newton: 3, min_step: 1e-3, krylov_max_iterations: 0, ..Default::default() };
    let ratio: LoadRatio = "5:5:2".parse().unwrap();
    let mut sim = Simulation::new(mesh, ca(), ratio, false, settings).unwrap();
    let outcome = sim.run(&strain_stop(0.1), 0.004, |_, _| true);
    let Outcome::Incomplete { reason } = outcome else { panic!("expected an incomplete run, got {outcome:?}") };
    (sim, reason)
}

/// Requirement: a numerical failure inside a step becomes a cutback, and after the
/// smallest step the run stops cleanly: the outcome is incomplete, the message
/// names the step, the strain and the cause, and the converged history is kept.
/// Forced by [`forced_to_fail`].
#[test]
fn numerical_failure_ends_the_run_incomplete_with_the_history_kept() {
    let mesh = coarse();
    let (sim, reason) = forced_to_fail(&mesh);
    let n = sim.history.len();
    assert!(reason.starts_with(&format!("step {} at dominant strain ", n + 1)), "{reason}");
    assert!(reason.contains("Newton did not converge in 3 iterations"), "{reason}");
    assert!(reason.ends_with("the increment fell below 1.0e-3"), "{reason}");
    assert!(sim.counters.cutbacks >= 2);
    assert!(n >= 1, "some steps converged before the failure");
    // The kept history is the converged one: strictly increasing strain.
    assert!(sim.history.windows(2).all(|w| w[1].strain[0] > w[0].strain[0]));
}

/// Requirement: every failed attempt is recorded, in order, with the step it
/// tried, the strain it started from, its increment and its cause, one per
/// cutback; an extrapolated attempt that fails is retried at the same increment
/// from the same state before the step is halved. Forced by [`forced_to_fail`].
#[test]
fn every_failed_attempt_is_recorded_with_its_step_increment_and_cause() {
    let mesh = coarse();
    let (sim, reason) = forced_to_fail(&mesh);
    let attempts = &sim.failed_attempts;
    assert_eq!(attempts.len(), sim.counters.cutbacks);
    assert!(attempts.len() >= 2);
    let n = sim.history.len();
    for a in attempts {
        assert!(a.reason.starts_with("Newton did not converge in 3 iterations"), "{a:?}");
        assert!(a.increment > 0.0 && a.step >= 1 && a.step <= n + 1, "{a:?}");
    }
    assert!(attempts.windows(2).all(|w| w[1].step >= w[0].step), "in order: {attempts:?}");
    for (k, a) in attempts.iter().enumerate().filter(|(_, a)| a.retry) {
        let before = &attempts[k - 1];
        assert!(!before.retry, "a retry follows the extrapolated attempt it repeats: {attempts:?}");
        assert_eq!((a.step, a.from_strain, a.increment), (before.step, before.from_strain, before.increment));
    }
    assert!(attempts.iter().any(|a| a.retry), "the extrapolated attempts are retried: {attempts:?}");
    let last = attempts.last().unwrap();
    assert_eq!(last.step, n + 1);
    assert!(reason.contains(&last.reason), "{reason} names the last cause");
    assert_eq!(sim.last_failure(), Some(last.reason.as_str()));
}

/// Requirement: the same inputs give bit-identical histories for any thread count
/// (assembly is deterministic by construction; the factorisation is sequential).
#[test]
fn history_is_bit_identical_for_any_thread_count() {
    let mesh = coarse();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let sim = simulate(&mesh, ca(), "5:3:2", false, SolverSettings::default(), 0.015, 0.005);
            triaxfem::output::history_csv(&sim.history)
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
}

/// Requirement: a zero ratio entry holds that punch still (closed die on that axis,
/// the particle pushes on it as it spreads), while `--unconfined` removes it; and
/// the force criterion stops the run with its largest punch force at the stop
/// force, to `force_tol` (1e-4) above it: a step that would go further is
/// shortened, also a first step that would (a 0.5 N stop ended at 2.09 N, the
/// first step's force, before).
#[test]
fn zero_entries_hold_the_punch_and_unconfined_removes_it_and_force_stops() {
    let mesh = coarse();
    let confined = simulate(&mesh, ca(), "5:5:0", false, SolverSettings::default(), 0.03, 0.005);
    let unconfined = simulate(&mesh, ca(), "5:5:0", true, SolverSettings::default(), 0.03, 0.005);
    let (c, u) = (confined.history.last().unwrap(), unconfined.history.last().unwrap());
    assert_eq!(c.displacement[2], 0.0);
    // Measured at ε = 0.03 on coarse: F_z = 0.45 N against F_x = 15.7 N.
    assert!(c.force[2] > 0.01 * c.force[0], "the still punch carries load: {:?}", c.force);
    assert_eq!(u.force[2], 0.0);
    assert!(c.force[0] > u.force[0], "confinement stiffens: {} vs {}", c.force[0], u.force[0]);

    let stop = StopCriteria {
        relative_density: Some(0.95),
        dominant_strain: None,
        force: Some(5.0),
        max_steps: 1000,
        then_unload: false,
    };
    let tol = SolverSettings::default().force_tol;
    assert_eq!(tol, 1e-4);
    for (ratio, fmax) in [("5:5:5", 5.0), ("5:5:2", 0.5)] {
        let mut sim = Simulation::new(&mesh, ca(), ratio.parse().unwrap(), false, SolverSettings::default()).unwrap();
        let outcome = sim.run(&StopCriteria { force: Some(fmax), ..stop }, 0.004, |_, _| true);
        assert_eq!(outcome, Outcome::Completed { reason: format!("punch force reached {fmax} N") });
        let h = &sim.history;
        let largest = h.last().unwrap().force.iter().copied().fold(0.0, f64::max);
        assert!(largest >= fmax && largest <= fmax * (1.0 + tol), "{ratio}: {largest} N for a stop at {fmax} N");
        assert!(h[..h.len() - 1].iter().all(|r| r.force.iter().all(|&f| f < fmax)), "{ratio}: stopped late");
    }
}

/// Requirement: a run with a force stop resumes from a checkpoint written while
/// it lands on the stop force to the history of the run that never stopped, bit
/// for bit: the landing increment depends only on committed states and the
/// trials rolled back since the last of them, none of which the checkpoint
/// lacks (5:1:1, coarse, the run's default steps, 15 N: its last three steps
/// land, the first two short of the force; checkpoints after each of them).
#[test]
fn a_force_stop_resumes_bit_identically_while_it_lands() {
    let mesh = coarse();
    let settings = SolverSettings { fresh_factor_every: 1, ..Default::default() }.error_controlled(0.03);
    let fresh = || Simulation::new(&mesh, ca(), "5:1:1".parse().unwrap(), false, settings.clone()).unwrap();
    let stop = StopCriteria { force: Some(15.0), ..StopCriteria::at_strain(0.5, 1000) };
    let mut whole = fresh();
    assert_eq!(whole.run(&stop, 0.01, |_, _| true), Outcome::Completed { reason: "punch force reached 15 N".into() });
    let n = whole.history.len();
    // The last steps are short of the force, each shorter than the step before.
    let inc = |k: usize| whole.history[k].strain[0] - whole.history[k - 1].strain[0];
    assert!(whole.history[n - 2].force[0] < 15.0 && inc(n - 1) < inc(n - 2) && inc(n - 2) < inc(n - 3));
    for k in [n - 2, n - 1] {
        let mut first = fresh();
        assert!(matches!(first.run(&stop, 0.01, |_, rec| rec.step < k), Outcome::Incomplete { .. }));
        let state = common::through_file(&first.checkpoint(), &format!("force-stop-{k}"));
        let mut resumed = fresh();
        resumed.restore(state).unwrap();
        assert!(matches!(resumed.run(&stop, 0.01, |_, _| true), Outcome::Completed { .. }));
        assert_eq!(resumed.history, whole.history, "resumed after step {k}");
    }
}

/// Requirement (issue 16, lever "a cheaper factor"): a single-precision
/// factorisation of the scaled tangent, used as the preconditioner of CG on the
/// double-precision tangent, gives the forces of the double-precision direct
/// solve. Every correction is solved to a tenth of the Newton tolerance either
/// way, so the bound is that of the reuse test below, 1e-6 (measured on coarse
/// 5:5:2 to D = 0.95: 1e-11, the same Newton iteration counts); each solve takes
/// one or two CG iterations.
#[test]
fn a_single_precision_factor_leaves_the_forces_unchanged() {
    let mesh = coarse();
    let double = SolverSettings { method: Method::Cholesky, ..Default::default() };
    let a = simulate(&mesh, ca(), "5:5:2", false, double, 0.03, 0.003);
    let single = SolverSettings::default();
    assert_eq!(single.method, Method::Cholesky32, "the single-precision factor is the default");
    let b = simulate(&mesh, ca(), "5:5:2", false, single, 0.03, 0.003);
    assert_eq!(a.history.len(), b.history.len());
    // Every correction after a fresh single-precision factor is a CG solve of at
    // least one iteration (so CG really runs), and of one or two on average.
    let fresh = b.counters.factorizations;
    let extra = b.counters.krylov_iterations - a.counters.krylov_iterations;
    assert!(extra >= fresh && extra <= 3 * fresh, "{:?} vs {:?}", b.counters, a.counters);
    for (x, y) in a.history.iter().zip(&b.history) {
        assert!((x.strain[0] - y.strain[0]).abs() < 1e-12, "{:?} vs {:?}", x.strain, y.strain);
        for i in 0..3 {
            assert!(rel(x.force[i], y.force[i]) < 1e-6, "step {}: {:?} vs {:?}", x.step, x.force, y.force);
        }
    }
}

/// Requirement (issue 8): reusing factorisations as CG preconditioners (the
/// default, `--krylov-iterations 10`) saves factorisations without changing the
/// curves, in both steppings: gated to the settled tail of each step with
/// `--step-tol off`, and with the factor carried across steps and up to four
/// switched contacts with error-controlled steps (the run's default, 0.03). Each
/// pair converges every step to the same residual tolerance of the contact force
/// (1e-7 and 1e-5), so their forces may differ by about that much, and no more:
/// bound the tolerance itself (tightening the 1e-5 tolerance a hundredfold, to
/// 1e-7, moved no force by more than 7e-6, docs/verification.md). Measured here (coarse, to
/// ε = 0.03): 1.9e-10 with `off`, 1.7e-8 with 0.03; 3.3e-11 on medium to D = 0.95
/// with `off`, 8e-8 on coarse to D = 0.95 with 0.03.
#[test]
fn factorisation_reuse_leaves_the_forces_unchanged() {
    let mesh = coarse();
    for reuse in [SolverSettings::default(), SolverSettings::default().error_controlled(0.03)] {
        assert!(reuse.krylov_max_iterations > 0, "reuse is the default");
        let exact = SolverSettings { krylov_max_iterations: 0, ..reuse.clone() };
        let a = simulate(&mesh, ca(), "5:5:2", false, exact, 0.03, 0.003);
        let (step_tol, bound) = (reuse.step_tol, reuse.residual_tol);
        let b = simulate(&mesh, ca(), "5:5:2", false, reuse, 0.03, 0.003);
        assert!(b.counters.reused_factorizations > 0, "{:?}", b.counters);
        assert!(b.counters.factorizations < a.counters.factorizations, "{:?} vs {:?}", b.counters, a.counters);
        // The step sequences may differ (a cutback in one and not the other), so
        // the curves are compared at the final strain, which both reach exactly.
        let (x, y) = (a.history.last().unwrap(), b.history.last().unwrap());
        assert!((x.strain[0] - y.strain[0]).abs() < 1e-12, "{:?} vs {:?}", x.strain, y.strain);
        for i in 0..3 {
            let d = rel(x.force[i], y.force[i]);
            eprintln!("step_tol {:?}: force {i} differs by {d:.2e} (bound {bound:.0e})", step_tol);
            assert!(d < bound, "{:?} vs {:?}", x.force, y.force);
        }
    }
}

/// Requirement (issue 16): damping Newton's corrections far from convergence
/// (`K + μ diag K` while the residual ratio is above 1e-2; the default steps'
/// `NEWTON_DAMPING`) changes the path to each step's solution, not the solution.
/// Along one load path (5:5:2 on `coarse`, steps of 0.005 to ε = 0.03, the
/// default steps' settings otherwise), the damped and the plain Newton converge
/// every step to the same residual tolerance of the contact force (1e-5), so
/// their forces may differ by about that much and no more: the bound is the
/// tolerance itself. And the damping acted: the two runs' Newton iterations
/// differ.
#[test]
fn damped_newton_corrections_converge_to_the_undamped_solution() {
    use triaxfem::solver::settings::NEWTON_DAMPING;
    let mesh = coarse();
    let damped = SolverSettings::default().error_controlled(0.03);
    assert_eq!(damped.newton_damping, NEWTON_DAMPING, "the default steps damp");
    let plain = SolverSettings { newton_damping: 0.0, ..damped.clone() };
    let path = [0.005, 0.01, 0.015, 0.02, 0.025, 0.03];
    let run = |settings: SolverSettings| {
        let mut sim = Simulation::new(&mesh, ca(), "5:5:2".parse().unwrap(), false, settings).unwrap();
        let outcome = sim.follow_strains(&path);
        assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
        sim
    };
    let (a, b) = (run(plain), run(damped.clone()));
    let at = |sim: &Simulation, e: f64| *sim.history.iter().find(|r| (r.strain[0] - e).abs() < 1e-12).unwrap();
    let bound = damped.residual_tol;
    for e in path {
        let (x, y) = (at(&a, e), at(&b, e));
        for i in 0..3 {
            let d = rel(x.force[i], y.force[i]);
            eprintln!("ε = {e}: force {i} differs by {d:.2e} (bound {bound:.0e})");
            assert!(d < bound, "ε = {e}: {:?} vs {:?}", x.force, y.force);
        }
    }
    let iterations = |sim: &Simulation| sim.history.iter().map(|r| r.newton_iterations).collect::<Vec<_>>();
    eprintln!("Newton iterations: plain {:?}, damped {:?}", iterations(&a), iterations(&b));
    assert_ne!(iterations(&a), iterations(&b), "the damping changed no correction");
}

/// Requirement (issue 16, lever "no tangent that is not used"): the iterate after
/// a correction below the increment tolerance is assembled without its tangent
/// first, since the convergence test does not need it. Results are bit for bit
/// those of assembling every iterate with its tangent (the residual and the
/// material update do not depend on whether the tangent is computed), and each
/// step whose last correction was a full one below the tolerance saves that
/// tangent: at least one tangent assembly per converged step here (5:5:2 on
/// `coarse` to ε = 0.03, no line search in the last correction of any step), and
/// every tangent assembly saved is a residual assembly instead.
#[test]
fn the_converged_iterate_is_assembled_without_its_tangent() {
    let mesh = coarse();
    let always = SolverSettings { probe_without_tangent: false, ..Default::default() };
    let a = simulate(&mesh, ca(), "5:5:2", false, always, 0.03, 0.003);
    let probe = SolverSettings::default();
    assert!(probe.probe_without_tangent, "the probe is the default");
    let b = simulate(&mesh, ca(), "5:5:2", false, probe, 0.03, 0.003);
    assert_eq!(triaxfem::output::history_csv(&a.history), triaxfem::output::history_csv(&b.history));
    assert_eq!(a.counters, b.counters);
    let (ta, tb) = (a.timing, b.timing);
    let saved = ta.tangent_assemblies - tb.tangent_assemblies;
    eprintln!(
        "tangent / residual assemblies: {} / {} always, {} / {} with the probe, {} steps",
        ta.tangent_assemblies,
        ta.residual_assemblies,
        tb.tangent_assemblies,
        tb.residual_assemblies,
        b.counters.load_steps
    );
    assert!(saved >= b.counters.load_steps, "saved {saved} tangent assemblies in {} steps", b.counters.load_steps);
    // A probe that does not converge costs one residual assembly more.
    let probes = tb.residual_assemblies - ta.residual_assemblies;
    assert!(probes >= saved, "{probes} probes for {saved} saved tangents");
}
