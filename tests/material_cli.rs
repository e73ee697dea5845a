//! The material-point driver and material files on the command line (issue 3).

mod common;

use common::{temp_dir, triaxfem};

/// Requirement: `triaxfem material --path uniaxial` writes a CSV whose last row is
/// the closed-form perfectly plastic uniaxial state: σ_xx = −σ_y0, lateral stresses
/// zero, ε̄p = |ε| − σ_y0/E (log strains, exact for this model).
#[test]
fn material_driver_writes_the_uniaxial_path() {
    let (code, stdout, stderr) =
        triaxfem(&["material", "--path", "uniaxial", "--strain", "-0.5", "--steps", "50", "--k", "0"]);
    assert_eq!(code, 0, "{stderr}");
    let mut lines = stdout.lines();
    assert_eq!(
        lines.next().unwrap(),
        "strain,sigma_xx_MPa,sigma_yy_MPa,sigma_zz_MPa,sigma_xy_MPa,von_mises_MPa,eqps,J"
    );
    let last: Vec<f64> = lines.last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    let tau = -37.0;
    let j = ((1.0 - 2.0 * 0.4) * tau / 4000.0f64).exp();
    assert!((last[1] - tau / j).abs() < 1e-9, "σxx {}", last[1]);
    assert!(last[2].abs() < 1e-9 && last[3].abs() < 1e-9);
    assert!((last[6] - (0.5 - 37.0 / 4000.0)).abs() < 1e-12, "eqps {}", last[6]);
}

/// Requirement: a TOML material file sets the parameters; a bad value or an unknown
/// key is a one-line error naming the file.
#[test]
fn material_files_are_read_and_checked() {
    let dir = temp_dir("material-files");
    let good = dir.join("soft.toml");
    std::fs::write(&good, "name = \"soft\"\nbase = \"ca\"\nsigma_y0 = 20.0\nk = 0.0\n").unwrap();
    let (code, stdout, stderr) =
        triaxfem(&["material", "--material-file", good.to_str().unwrap(), "--strain", "-0.2", "--steps", "10"]);
    assert_eq!(code, 0, "{stderr}");
    let last: Vec<f64> = stdout.lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    // Kirchhoff von Mises stress = J × Cauchy = σ_y0 of the file.
    assert!((last[5] * last[7] - 20.0).abs() < 1e-9, "von Mises {}", last[5]);

    let typo = dir.join("typo.toml");
    std::fs::write(&typo, "young = 4000.0\nsigma_yo = 20.0\n").unwrap();
    let (code, _, stderr) = triaxfem(&["material", "--material-file", typo.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        stderr.starts_with(&format!(
            "error: material file {}: line 2, column 1: unknown field `sigma_yo`",
            typo.display()
        )),
        "{stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "{stderr}");

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "nu = 0.7\n").unwrap();
    let (code, _, stderr) = triaxfem(&["material", "--material-file", bad.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert_eq!(stderr.trim(), "error: invalid material: nu = 0.7 (ν must be in [−0.999, 0.499999])");
}

/// Requirement: a strain or a step count out of range is a one-line error naming
/// the value, a huge one in short form (it was printed in 301 digits).
#[test]
fn material_driver_options_out_of_range_are_rejected() {
    for (args, want) in [
        (&["--strain", "0"][..], "error: invalid option --strain 0: must be non-zero, finite and |strain| ≤ 5"),
        (&["--strain", "-7"], "error: invalid option --strain -7: must be non-zero, finite and |strain| ≤ 5"),
        (&["--strain", "1e300"], "error: invalid option --strain 1e300: must be non-zero, finite and |strain| ≤ 5"),
        (&["--steps", "0"], "error: invalid option --steps 0: must be in 1..=1000000"),
    ] {
        let (code, stdout, stderr) = triaxfem(&[&["material"][..], args].concat());
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert_eq!(stderr.trim(), want, "{args:?}");
        assert!(stdout.is_empty(), "{args:?}: {stdout}");
    }
}
