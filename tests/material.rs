//! Finite-strain J2 plasticity requirements (issue 3).

use nalgebra::{Matrix3, Rotation3, Vector3};
use triaxfem::material::j2::von_mises;
use triaxfem::material::{Hardening, IsotropicElastic, J2Hencky, J2State};

/// Cellulose acetate (docs/theory.md §9): E = 4000 MPa, ν = 0.4, σ_y0 = 37 MPa, k = 2.4 MPa, n = 1.25.
fn ca() -> J2Hencky {
    J2Hencky {
        elastic: IsotropicElastic::from_young_poisson(4000.0, 0.4),
        hardening: Hardening::Ludwik { sigma_y0: 37.0, k: 2.4, n: 1.25 },
    }
}

fn rotation() -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::new(1.0, -2.0, 0.5)), 1.3).matrix()
}

/// Drive a point along `F(s) = exp(s G)`-like linear path in `steps` increments.
fn drive(mat: &J2Hencky, f_end: &Matrix3<f64>, steps: usize) -> J2State {
    let mut st = J2State::default();
    for i in 1..=steps {
        let s = i as f64 / steps as f64;
        let f = Matrix3::identity() + (f_end - Matrix3::identity()) * s;
        st = mat.update(&f, &st, false).unwrap().state;
    }
    st
}

/// Max relative difference between the analytic tangent and central differences
/// of P (h = 1e-7 on F: truncation ~h² |P'''| and round-off ~1e-16 |P| / h, both
/// below 1e-7 of |A| here), relative to the largest tangent entry.
fn tangent_error(mat: &J2Hencky, f: &Matrix3<f64>, st: &J2State) -> f64 {
    let tangent = mat.update(f, st, true).unwrap().tangent;
    tangents_error(f, |f| mat.update(f, st, false).unwrap().first_piola, &[&tangent])[0]
}

/// For each of `tangents`, its largest difference from central differences of
/// `stress` (P as a function of F) at `f`, relative to its largest entry
/// (h = 1e-7 as above).
fn tangents_error(
    f: &Matrix3<f64>,
    stress: impl Fn(&Matrix3<f64>) -> Matrix3<f64>,
    tangents: &[&[[f64; 9]; 9]],
) -> Vec<f64> {
    let h = 1e-7;
    let mut max_a = vec![0.0f64; tangents.len()];
    let mut max_err = vec![0.0f64; tangents.len()];
    for k in 0..3 {
        for l in 0..3 {
            let mut fp = *f;
            let mut fm = *f;
            fp[(k, l)] += h;
            fm[(k, l)] -= h;
            let (pp, pm) = (stress(&fp), stress(&fm));
            for i in 0..3 {
                for j in 0..3 {
                    let fd = (pp[(i, j)] - pm[(i, j)]) / (2.0 * h);
                    for (t, a) in tangents.iter().enumerate() {
                        let a = a[3 * i + j][3 * k + l];
                        max_a[t] = max_a[t].max(a.abs());
                        max_err[t] = max_err[t].max((fd - a).abs());
                    }
                }
            }
        }
    }
    max_err.iter().zip(&max_a).map(|(e, a)| e / a).collect()
}

/// Requirement: tangent = central FD of the stress to ≤ 1e-6 relative in the
/// elastic range (with repeated eigenvalues at F = I), at first yield, and deep in
/// the plastic range (ε̄p > 1) under a large rotation.
#[test]
fn tangent_matches_finite_differences_elastic_yield_and_deep_plastic() {
    let mat = ca();
    let st0 = J2State::default();
    // Elastic, repeated eigenvalues (F = I) and a small general strain.
    assert!(tangent_error(&mat, &Matrix3::identity(), &st0) < 1e-6);
    let f_el = Matrix3::new(1.002, 0.001, 0.0, -0.0005, 0.999, 0.0008, 0.0003, 0.0, 1.001);
    assert!(!mat.update(&f_el, &st0, false).unwrap().plastic);
    assert!(tangent_error(&mat, &f_el, &st0) < 1e-6);
    // First yield: uniaxial stretch just past σ_y0/E (≈ 0.93 %).
    // Yield at ε1 − ε2 = σ_y0 / 2μ = 0.01295; take 0.0130.
    let f_y = Matrix3::from_diagonal(&Vector3::new(0.0092f64.exp(), (-0.0038f64).exp(), (-0.0038f64).exp()));
    let r = mat.update(&f_y, &st0, false).unwrap();
    assert!(r.plastic && r.state.eqps < 1e-4, "eqps {}", r.state.eqps);
    assert!(tangent_error(&mat, &f_y, &st0) < 1e-6);
    // Deep plastic: compress to a log strain of −1.5, then rotate and strain a bit more.
    let f_path = Matrix3::from_diagonal(&Vector3::new((-1.5f64).exp(), (0.75f64).exp(), (0.75f64).exp()));
    let st = drive(&mat, &f_path, 200);
    assert!(st.eqps > 1.0, "eqps {}", st.eqps);
    let f_more = rotation() * Matrix3::new(0.98, 0.02, 0.0, 0.01, 1.01, 0.0, 0.0, 0.005, 1.0) * f_path;
    let r = mat.update(&f_more, &st, false).unwrap();
    assert!(r.plastic);
    assert!(tangent_error(&mat, &f_more, &st) < 1e-6);
    // Perfect plasticity and n < 1 as well.
    for hardening in [Hardening::perfectly_plastic(37.0), Hardening::Ludwik { sigma_y0: 37.0, k: 40.0, n: 0.4 }] {
        let m = J2Hencky { hardening, ..mat };
        let st = drive(&m, &f_path, 200);
        assert!(tangent_error(&m, &f_more, &st) < 1e-6, "{hardening:?}");
    }
}

/// Requirement: the consistent tangent has major symmetry A_iJkL = A_kLiJ (the
/// exponential-map return derives from an incremental potential), so the global
/// system can use Cholesky/LDLT.
#[test]
fn tangent_has_major_symmetry() {
    let mat = ca();
    let f_path = Matrix3::from_diagonal(&Vector3::new(0.6, 1.2, 1.35));
    let st = drive(&mat, &f_path, 50);
    let f = rotation() * Matrix3::new(0.97, 0.03, 0.0, 0.01, 1.02, 0.01, 0.0, 0.0, 1.0) * f_path;
    let r = mat.update(&f, &st, true).unwrap();
    let max = r.tangent.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    for a in 0..9 {
        for b in 0..9 {
            assert!((r.tangent[a][b] - r.tangent[b][a]).abs() < 1e-10 * max, "({a},{b})");
        }
    }
}

/// Requirement (objectivity): superposing a rotation R on F gives P → R P,
/// τ → R τ Rᵀ and leaves ε̄p and Cp⁻¹ unchanged.
#[test]
fn superposed_rotation_rotates_stress_and_leaves_history_unchanged() {
    let mat = ca();
    let f = Matrix3::new(0.8, 0.1, 0.05, -0.02, 1.1, 0.0, 0.03, 0.04, 1.15);
    let st = drive(&mat, &Matrix3::from_diagonal(&Vector3::new(0.85, 1.05, 1.1)), 20);
    let r1 = mat.update(&f, &st, false).unwrap();
    let rot = rotation();
    let r2 = mat.update(&(rot * f), &st, false).unwrap();
    assert!(r1.plastic);
    assert!((r2.first_piola - rot * r1.first_piola).norm() < 1e-10 * r1.first_piola.norm());
    assert!((r2.kirchhoff - rot * r1.kirchhoff * rot.transpose()).norm() < 1e-10 * r1.kirchhoff.norm());
    assert!((r2.state.eqps - r1.state.eqps).abs() < 1e-14);
    assert!((r2.state.cp_inv - r1.state.cp_inv).norm() < 1e-12);
}

/// Requirement: after a plastic step the yield function vanishes,
/// |q − σ_y(ε̄p)| ≤ 1e-10 σ_y, and the plastic flow is isochoric, det Cp⁻¹ = det Fp⁻² = 1
/// to 1e-12.
#[test]
fn return_map_is_consistent_and_isochoric() {
    let mat = ca();
    let mut st = J2State::default();
    let f_end = Matrix3::new(0.5, 0.2, 0.0, 0.1, 1.3, 0.1, 0.0, -0.1, 1.4);
    for i in 1..=40 {
        let s = i as f64 / 40.0;
        let f = Matrix3::identity() + (f_end - Matrix3::identity()) * s;
        let r = mat.update(&f, &st, false).unwrap();
        if r.plastic {
            let sy = mat.hardening.flow_stress(r.state.eqps);
            assert!((von_mises(&r.kirchhoff) - sy).abs() <= 1e-10 * sy, "step {i}");
            assert!((r.state.cp_inv.determinant() - 1.0).abs() < 1e-12, "step {i}");
        }
        st = r.state;
    }
    assert!(st.eqps > 0.3);
}

/// Uniaxial Kirchhoff stress state `τ = diag(τ1, 0, 0)` in log strains, which is
/// exact for this model (coaxial, additive in logarithmic strain):
/// `ε1 = τ1/E + ε̄p`, `ε2 = ε3 = −ν τ1/E − ε̄p/2`, `τ1 = ± σ_y(ε̄p)` (tension +,
/// compression −), so for any ε̄p the deformation `F = diag(e^ε1, e^ε2, e^ε2)` and the
/// stress are known in closed form. Driving the material along that path in 50 steps
/// must give τ1 to 1e-10 relative and τ2, τ3 below 1e-10 σ_y.
fn check_uniaxial(mat: &J2Hencky, sign: f64, eqps_end: f64) {
    let young =
        mat.elastic.mu * (3.0 * mat.elastic.lambda + 2.0 * mat.elastic.mu) / (mat.elastic.lambda + mat.elastic.mu);
    let nu = mat.elastic.lambda / (2.0 * (mat.elastic.lambda + mat.elastic.mu));
    let mut st = J2State::default();
    let steps = 50;
    for i in 1..=steps {
        let ep = eqps_end * i as f64 / steps as f64;
        let tau1 = sign * mat.hardening.flow_stress(ep);
        let e1 = tau1 / young + sign * ep;
        let e2 = -nu * tau1 / young - sign * ep / 2.0;
        let f = Matrix3::from_diagonal(&Vector3::new(e1.exp(), e2.exp(), e2.exp()));
        let r = mat.update(&f, &st, false).unwrap();
        let sy = mat.hardening.flow_stress(ep);
        assert!((r.kirchhoff[(0, 0)] - tau1).abs() < 1e-10 * sy, "step {i}: τ1 {} vs {tau1}", r.kirchhoff[(0, 0)]);
        assert!(r.kirchhoff[(1, 1)].abs() < 1e-10 * sy && r.kirchhoff[(2, 2)].abs() < 1e-10 * sy);
        assert!((r.state.eqps - ep).abs() < 1e-12 * ep.max(1.0));
        st = r.state;
    }
}

/// Requirement: uniaxial tension and compression with linear hardening (E = 200 000,
/// ν = 0.3, σ_y0 = 250, H = 1000 MPa) to ε̄p = 0.8 match the closed form above; the
/// Cauchy stress is then τ1 / J with J = exp((1 − 2ν) τ1 / E).
#[test]
fn uniaxial_linear_hardening_matches_closed_form() {
    let mat = J2Hencky {
        elastic: IsotropicElastic::from_young_poisson(200_000.0, 0.3),
        hardening: Hardening::Linear { sigma_y0: 250.0, h: 1000.0 },
    };
    check_uniaxial(&mat, 1.0, 0.8);
    check_uniaxial(&mat, -1.0, 0.8);
}

/// Requirement: the Ludwik curve of CA (and of a strongly hardening n < 1 law)
/// matches the closed-form uniaxial solution up to ε̄p = 1.5.
#[test]
fn uniaxial_ludwik_matches_closed_form() {
    check_uniaxial(&ca(), -1.0, 1.5);
    let m = J2Hencky { hardening: Hardening::Ludwik { sigma_y0: 37.0, k: 60.0, n: 0.35 }, ..ca() };
    check_uniaxial(&m, 1.0, 1.5);
}

/// Requirement (bad input: every accepted n and k converges): the steepest Ludwik
/// laws the input checks accept (n = 0.05, k = 1e5 and 1e7 MPa), loaded from the
/// virgin state in one step, put the return map's root many halvings of its
/// bracket down (the slope `k n ε̄pⁿ⁻¹` is unbounded at first yield); the map
/// still finds it (with the old limit of 200 iterations it failed for
/// k = 1e7 from ε = 0.015 on), and the stress is on the yield surface.
#[test]
fn return_map_converges_for_the_steepest_accepted_ludwik_laws() {
    for k in [1e5, 1e7] {
        let m = J2Hencky { hardening: Hardening::Ludwik { sigma_y0: 37.0, k, n: 0.05 }, ..ca() };
        for e in [0.015_f64, 0.02, 0.05, 0.1, 0.3] {
            let f = Matrix3::from_diagonal(&Vector3::new((-e).exp(), 1.0, 1.0));
            let r = m.update(&f, &J2State::default(), false).unwrap_or_else(|e2| panic!("k {k}, ε {e}: {e2:?}"));
            assert!(r.plastic, "k {k}, ε {e}");
            let sy = m.hardening.flow_stress(r.state.eqps);
            assert!((von_mises(&r.kirchhoff) - sy).abs() <= 1e-10 * sy, "k {k}, ε {e}");
            assert!((r.state.cp_inv.determinant() - 1.0).abs() < 1e-12, "k {k}, ε {e}");
        }
    }
}

/// Requirement: a non-positive J is a typed failure, not a panic or NaN.
#[test]
fn inverted_point_is_a_typed_failure() {
    let mat = ca();
    let f = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    assert!(matches!(
        mat.update(&f, &J2State::default(), true),
        Err(triaxfem::material::MaterialFailure::NonPositiveJ { .. })
    ));
}

/// A path whose deviatoric direction turns: compression along x with lateral
/// expansion, and shears in the (x, y) and (y, z) planes growing with t².
fn turning_path(t: f64) -> Matrix3<f64> {
    let a = Matrix3::from_diagonal(&Vector3::new(-0.06, 0.02, 0.03));
    let b = Matrix3::new(0.0, 0.04, 0.0, 0.04, 0.0, 0.03, 0.0, 0.03, 0.0);
    Matrix3::identity() + a * t + b * (t * t)
}

/// The Kirchhoff stress at the end of `path` (t from 0 to 1) integrated in
/// `steps` equal steps, by the midpoint rule or by backward Euler.
fn integrate(mat: &J2Hencky, path: impl Fn(f64) -> Matrix3<f64>, steps: usize, midpoint: bool) -> Matrix3<f64> {
    let (mut st, mut fc, mut tau) = (J2State::default(), Matrix3::identity(), Matrix3::zeros());
    for i in 1..=steps {
        let f = path(i as f64 / steps as f64);
        let r = match midpoint {
            true => mat.update_midpoint(&f, &fc, &st, false),
            false => mat.update(&f, &st, false),
        };
        let r = r.unwrap();
        (st, fc, tau) = (r.state, f, r.kirchhoff);
    }
    tau
}

/// Requirement (the midpoint flow rule, issue 16): on a strain path whose flow
/// direction turns, the midpoint rule's error falls with the square of the
/// step and backward Euler's with the step. The observed orders between 16,
/// 32 and 64 steps, against the midpoint rule at 8 192 steps: measured 1.995
/// and 1.993 (midpoint), 1.03 and 1.02 (backward Euler); each must be within
/// 0.1 of its method's order. Both converge to the same solution: backward
/// Euler at 8 192 steps is within 6e-6 of the reference (measured 5.9e-6,
/// its own first-order error there).
#[test]
fn the_midpoint_rule_is_second_order_and_backward_euler_first_order_on_a_turning_path() {
    let mat = ca();
    let reference = integrate(&mat, turning_path, 8192, true);
    let error =
        |steps, midpoint| (integrate(&mat, turning_path, steps, midpoint) - reference).norm() / reference.norm();
    for (midpoint, order) in [(true, 2.0), (false, 1.0)] {
        let e: Vec<f64> = [16, 32, 64].iter().map(|&n| error(n, midpoint)).collect();
        for w in e.windows(2) {
            let p = (w[0] / w[1]).log2();
            assert!((p - order).abs() <= 0.1, "midpoint {midpoint}: order {p:.3} from {:.3e} / {:.3e}", w[0], w[1]);
        }
    }
    assert!(error(8192, false) <= 6e-6, "backward Euler at 8192 steps: {:.2e}", error(8192, false));
}

/// Requirement: along a radial path (log strains proportional, fixed principal
/// axes) the midpoint direction is the radial return's, so the midpoint rule
/// gives backward Euler's stress and state to round-off, step by step.
#[test]
fn the_midpoint_rule_is_the_radial_return_on_a_radial_path() {
    let mat = ca();
    let radial = |t: f64| Matrix3::from_diagonal(&Vector3::new((-0.08 * t).exp(), (0.04 * t).exp(), (0.04 * t).exp()));
    let (mut mid, mut be, mut fc) = (J2State::default(), J2State::default(), Matrix3::identity());
    let mut plastic_steps = 0;
    for i in 1..=20 {
        let f = radial(i as f64 / 20.0);
        let (a, b) = (mat.update_midpoint(&f, &fc, &mid, false).unwrap(), mat.update(&f, &be, false).unwrap());
        assert!((a.kirchhoff - b.kirchhoff).norm() <= 1e-11 * b.kirchhoff.norm(), "step {i}");
        assert!((a.state.eqps - b.state.eqps).abs() <= 1e-13, "step {i}");
        plastic_steps += b.plastic as usize;
        (mid, be, fc) = (a.state, b.state, f);
    }
    assert!(plastic_steps >= 10, "{plastic_steps} plastic steps");
}

/// The committed state after nine of ten equal steps of `path` (t from 0 to
/// 1, by the midpoint rule or by backward Euler), and the last step's `F` and
/// committed `F`.
fn last_step(
    mat: &J2Hencky,
    path: &dyn Fn(f64) -> Matrix3<f64>,
    midpoint: bool,
) -> (J2State, Matrix3<f64>, Matrix3<f64>) {
    let n = 10;
    let mut st = J2State::default();
    for i in 1..n {
        let (f, fc) = (path(i as f64 / n as f64), path((i - 1) as f64 / n as f64));
        st = match midpoint {
            true => mat.update_midpoint(&f, &fc, &st, false),
            false => mat.update(&f, &st, false),
        }
        .unwrap()
        .state;
    }
    (st, path(1.0), path((n - 1) as f64 / n as f64))
}

/// Requirement: the midpoint rule's symmetric tangent, the one of Newton's
/// corrections far from convergence (its own update's derivative with
/// `n ⊗ n` for the consistent `n ⊗ v`, and the step's rotation and the
/// yield-entry point held fixed), is major-symmetric, and close to central
/// differences of the midpoint stress: measured 7.1e-4 relative on a radial
/// path and 2.3e-3 on the turning one, where backward Euler's tangent is 3.2e-2
/// and 3.7e-2 off (46 and 16 times farther). Bounds: twice the larger
/// measurement, and ten times closer than backward Euler's tangent.
#[test]
fn the_midpoint_tangent_is_symmetric_and_close_to_finite_differences() {
    let mat = ca();
    let radial = |t: f64| Matrix3::from_diagonal(&Vector3::new((-0.06 * t).exp(), (0.03 * t).exp(), (0.03 * t).exp()));
    for (name, path, midpoint_history) in
        [("radial", &radial as &dyn Fn(f64) -> Matrix3<f64>, false), ("turning", &turning_path, true)]
    {
        let (st, f, fc) = last_step(&mat, path, midpoint_history);
        let r = mat.update_midpoint(&f, &fc, &st, true).unwrap();
        let be = mat.update(&f, &st, true).unwrap();
        assert!(r.plastic, "{name}");
        let max = r.tangent.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        for a in 0..9 {
            for b in 0..a {
                let sym = (r.tangent[a][b] - r.tangent[b][a]).abs();
                assert!(sym <= 1e-12 * max, "{name}: A not major-symmetric at ({a}, {b}), {sym:.2e}");
            }
        }
        let stress = |f: &Matrix3<f64>| mat.update_midpoint(f, &fc, &st, false).unwrap().first_piola;
        let errors = tangents_error(&f, stress, &[&r.tangent, &be.tangent]);
        let (err, err_be) = (errors[0], errors[1]);
        eprintln!("{name}: midpoint tangent {err:.2e} from FD, backward Euler's {err_be:.2e}");
        assert!(err <= 4.6e-3, "{name}: {err:.2e}");
        assert!(err * 10.0 <= err_be, "{name}: {err:.2e} against backward Euler's {err_be:.2e}");
    }
}

/// Requirement (Newton's quadratic tail with the midpoint rule): the midpoint
/// rule's exact tangent ([`J2Hencky::update_midpoint_exact`]) is its update's
/// derivative, the committed stress's rotation with the step and the start
/// of flow within the step included: central differences (h = 1e-7, whose
/// own error is about 1e-9 relative) agree to 5.9e-10 on a radial path,
/// 1.5e-9 on the turning one, 1.6e-9 in a step whose flow starts within it
/// (the committed state elastic) and 9.8e-10 in one that unloads from the
/// yield surface before it flows ([`unloading_first`]), where backward Euler's
/// tangent is 3.3e-2, 3.7e-2, 9.6e-3 and 7.3e-2 off and the symmetric
/// approximation 7.1e-4 and 2.3e-3 on the first two (the test above). Bound
/// 1e-7. Not major-symmetric: the skew part is measured at 2.8e-3, 5.5e-3 and
/// 1.3e-1 of the largest entry on the last three (the flow direction depends on
/// the trial stress), and must exceed 1e-3 there, so that a symmetrised
/// tangent fails the test.
/// Compression along x beyond yield up to t = 0.9; then a step back by 3 % of
/// that compression (elastic unloading) with a shear twice the elastic range,
/// whose chord leaves the yield surface inward first and flows again.
fn unloading_first(t: f64) -> Matrix3<f64> {
    let radial = |t: f64| Matrix3::from_diagonal(&Vector3::new((-0.06 * t).exp(), (0.03 * t).exp(), (0.03 * t).exp()));
    match t < 0.95 {
        true => radial(t),
        false => radial(0.87) * Matrix3::new(1.0, 0.01, 0.0, 0.01, 1.0, 0.0, 0.0, 0.0, 1.0),
    }
}

/// Requirement (Newton's tolerances, issue 16): the midpoint update is
/// continuous in the committed state where a step from the yield surface
/// first unloads and then flows. Two committed states that differ only by
/// ±1e-9 in ε̄p lie just inside and just outside the yield surface; the flow
/// starts where the chord leaves the surface for both, so their stresses
/// differ by the flow stress's own change (measured: see the message; bound
/// 1e-7 relative; measured 1.7e-10). A start of flow chosen by |s_n| against
/// the radius alone took s_n for one and the exit point for the other: their
/// stresses differed by 8.1e-2 (measured), and tightening Newton's
/// tolerances tenfold moved the forces of a run by up to 1.2e-4, where they
/// now move them by 1.0e-6 (docs/verification.md, "A start of flow continuous
/// across the yield surface").
#[test]
fn the_midpoint_update_is_continuous_across_the_yield_surface() {
    let mat = ca();
    let mut st = J2State::default();
    for i in 1..10 {
        st = mat.update(&unloading_first(i as f64 / 10.0), &st, false).unwrap().state;
    }
    assert!(st.eqps > 0.0, "plastic before the step");
    let (fc, f) = (unloading_first(0.9), unloading_first(1.0));
    let tau = |delta: f64| {
        let committed = J2State { eqps: st.eqps + delta, ..st };
        let r = mat.update_midpoint(&f, &fc, &committed, false).unwrap();
        assert!(r.plastic);
        r.kirchhoff
    };
    let (inside, outside) = (tau(1e-9), tau(-1e-9));
    let jump = (inside - outside).norm() / inside.norm();
    eprintln!("stresses from either side of the yield surface differ by {jump:.2e}");
    assert!(jump <= 1e-7, "{jump:.2e}");
}

#[test]
fn the_exact_midpoint_tangent_is_its_updates_derivative() {
    let mat = ca();
    let radial = |t: f64| Matrix3::from_diagonal(&Vector3::new((-0.06 * t).exp(), (0.03 * t).exp(), (0.03 * t).exp()));
    // Elastic up to t = 0.9 (the first yield is at about 0.5 % compression), then
    // a step that turns and yields.
    let entry = |t: f64| match t < 0.95 {
        true => Matrix3::from_diagonal(&Vector3::new(1.0 - 0.004 * t, 1.0 + 0.0015 * t, 1.0 + 0.0015 * t)),
        false => turning_path(0.3) * Matrix3::from_diagonal(&Vector3::new(0.996, 1.0015, 1.0015)),
    };
    for (name, path, midpoint_history) in [
        ("radial", &radial as &dyn Fn(f64) -> Matrix3<f64>, false),
        ("turning", &turning_path, true),
        ("yield entry", &entry, true),
        ("unloading first", &unloading_first, false),
    ] {
        let (st, f, fc) = last_step(&mat, path, midpoint_history);
        let r = mat.update_midpoint_exact(&f, &fc, &st).unwrap();
        let be = mat.update(&f, &st, true).unwrap();
        assert!(r.plastic, "{name}");
        let stress = |f: &Matrix3<f64>| mat.update_midpoint(f, &fc, &st, false).unwrap().first_piola;
        let errors = tangents_error(&f, stress, &[&r.tangent, &be.tangent]);
        let (err, err_be) = (errors[0], errors[1]);
        let max = r.tangent.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let skew = (0..9)
            .flat_map(|a| (0..a).map(move |b| (a, b)))
            .fold(0.0f64, |m, (a, b)| m.max((r.tangent[a][b] - r.tangent[b][a]).abs()))
            / max;
        eprintln!("{name}: midpoint tangent {err:.2e} from FD, backward Euler's {err_be:.2e}, skew part {skew:.2e}");
        assert!(err <= 1e-7, "{name}: {err:.2e}");
        assert!(name == "radial" || skew >= 1e-3, "{name}: skew part {skew:.2e}");
    }
}
