//! The command line: bad input gets a one-line error naming the culprit and exit
//! code 2, nothing is left that looks like a finished result; a good run writes a
//! self-describing run directory.

mod common;
use common::{read_summary, temp_dir, triaxfem};

use std::path::Path;
use std::process::Command;

/// Run with bad input and check: exit code 2, exactly one stderr line equal to
/// `error: {expected}` (or starting with it when `prefix`), and no summary.json.
fn rejects(args: &[&str], expected: &str, prefix: bool) {
    let out = temp_dir("cli-bad");
    let out_s = out.join("run").display().to_string();
    let mut full: Vec<&str> = args.to_vec();
    full.extend(["--out", &out_s, "--mesh", "coarse"]);
    let (code, _stdout, stderr) = triaxfem(&full);
    assert_eq!(code, 2, "{args:?}: exit code {code}, stderr {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{args:?}: one line expected, got {stderr}");
    let want = format!("error: {expected}");
    if prefix {
        assert!(lines[0].starts_with(&want), "{args:?}: {} does not start with {want}", lines[0]);
    } else {
        assert_eq!(lines[0], want, "{args:?}");
    }
    assert!(!out.join("run/summary.json").exists(), "{args:?}: a summary was written");
}

/// Requirement: a test's scratch directory (its run directories) is gone after
/// the test passed, so repeated `cargo test` runs do not fill the temporary
/// directory, and kept after it failed, as the evidence to read.
#[test]
fn a_passing_tests_scratch_directory_is_removed_and_a_failing_ones_kept() {
    let passed = {
        let dir = temp_dir("scratch-passing");
        std::fs::write(dir.join("history.csv"), "step\n").unwrap();
        dir.to_path_buf()
    };
    assert!(!passed.exists(), "{} is left behind", passed.display());
    let mut failed = None;
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let dir = temp_dir("scratch-failing");
        std::fs::write(dir.join("history.csv"), "step\n").unwrap();
        failed = Some(dir.to_path_buf());
        panic!("a failing test (expected by this test)");
    }));
    assert!(outcome.is_err());
    let failed = failed.unwrap();
    assert!(failed.join("history.csv").exists(), "{} was removed", failed.display());
    std::fs::remove_dir_all(&failed).unwrap();
}

#[test]
fn malformed_ratios_are_rejected_with_the_value() {
    rejects(&["--ratio", "5:5"], "invalid ratio '5:5': expected three numbers a:b:c (x:y:z), e.g. 5:5:2", false);
    rejects(&["--ratio", "5:x:2"], "invalid ratio '5:x:2': each entry must be a number", false);
    rejects(&["--ratio", "-1:5:5"], "invalid ratio '-1:5:5': entries must be non-negative", false);
    rejects(&["--ratio", "0:0:0"], "invalid ratio '0:0:0': at least one entry must be positive", false);
    rejects(&["--ratio", "inf:1:1"], "invalid ratio 'inf:1:1': entries must be finite", false);
    rejects(
        &["--ratio", "5:5:2:1"],
        "invalid ratio '5:5:2:1': expected three numbers a:b:c (x:y:z), e.g. 5:5:2",
        false,
    );
    rejects(&["--ratio", ""], "invalid ratio '': expected three numbers a:b:c (x:y:z), e.g. 5:5:2", false);
}

#[test]
fn nonsense_material_values_are_rejected_with_the_value() {
    // From ν = 0.4999999 the first step fails in the factorisation; near −1 a run crawls.
    for bad in ["0.5", "0.4999999", "-1", "-0.9999"] {
        rejects(
            &["--ratio", "5:5:2", "--nu", bad],
            &format!("invalid material: nu = {bad} (ν must be in [−0.999, 0.499999])"),
            false,
        );
    }
    let young = "E must be in [1e-6, 1e7] MPa";
    rejects(&["--ratio", "5:5:2", "--young", "-4000"], &format!("invalid material: young = -4000 ({young})"), false);
    rejects(&["--ratio", "5:5:2", "--young", "NaN"], &format!("invalid material: young = NaN ({young})"), false);
    // Values a run could not survive: the solver would fail without naming them.
    rejects(&["--ratio", "5:5:2", "--young", "1e308"], &format!("invalid material: young = 1e308 ({young})"), false);
    rejects(&["--ratio", "5:5:2", "--young", "1e-300"], &format!("invalid material: young = 1e-300 ({young})"), false);
    let sigma = "σ_y0 must be in (0, 1e7] MPa";
    rejects(&["--ratio", "5:5:2", "--sigma-y0", "0"], &format!("invalid material: sigma_y0 = 0 ({sigma})"), false);
    rejects(
        &["--ratio", "5:5:2", "--sigma-y0", "2e7"],
        &format!("invalid material: sigma_y0 = 20000000 ({sigma})"),
        false,
    );
    rejects(&["--ratio", "5:5:2", "--k", "-2"], "invalid material: k = -2 (k must be in [0, 1e7] MPa)", false);
    rejects(&["--ratio", "5:5:2", "--k", "1e300"], "invalid material: k = 1e300 (k must be in [0, 1e7] MPa)", false);
    for bad in ["0", "0.01", "1e300", "1e-300"] {
        rejects(
            &["--ratio", "5:5:2", "--n", bad],
            &format!("invalid material: n = {bad} (n must be in [0.05, 10])"),
            false,
        );
    }
    // At 1e-300 and 1e300 mm the run failed naming the mesh, not R.
    for bad in ["0", "1e-300", "1e300"] {
        rejects(
            &["--ratio", "5:5:2", "--radius", bad],
            &format!("invalid material: radius = {bad} (R must be in [1e-6, 1e6] mm)"),
            false,
        );
    }
    rejects(
        &["--ratio", "5:5:2", "--material", "steel"],
        "unknown material 'steel' (choose ca, ptfe or ca-paper1)",
        false,
    );
}

/// Requirement (issue 17): a packing that is not one, a stop density the packing
/// starts above, and `--unconfined` with a packing are one-line input errors.
#[test]
fn bad_packing_options_are_rejected() {
    rejects(&["--ratio", "5:5:5", "--packing", "hcp"], "unknown packing 'hcp' (choose sc, bcc or fcc)", false);
    rejects(
        &["--ratio", "5:5:5", "--packing", "fcc", "--until-density", "0.7"],
        "invalid option --until-density 0.7: must be above the initial density of FCC, π/(3√2) ≈ 0.740, and below 1.5",
        false,
    );
    rejects(
        &["--ratio", "0:0:1", "--packing", "bcc", "--unconfined"],
        "invalid option --unconfined with --packing bcc: a packing has no punches to remove; --unconfined goes with the SC cell",
        false,
    );
}

#[test]
fn bad_numeric_options_are_rejected() {
    rejects(
        &["--ratio", "5:5:2", "--until-density", "0.3"],
        "invalid option --until-density 0.3: must be above the initial density π/6 ≈ 0.524 and below 1.5",
        false,
    );
    rejects(&["--ratio", "5:5:2", "--max-strain", "1.5"], "invalid option --max-strain 1.5: must be in (0, 1)", false);
    rejects(&["--ratio", "5:5:2", "--max-force", "-3"], "invalid option --max-force -3: must be > 0 N", false);
    rejects(&["--ratio", "5:5:2", "--steps", "0"], "invalid option --steps 0: must be in 1..=100000", false);
    // A CG limit of 1e11 iterations was taken and could stall a run on one
    // correction; 1000 already costs tens of factorisations.
    for bad in ["1001", "100000000000"] {
        rejects(
            &["--ratio", "5:5:2", "--krylov-iterations", bad],
            &format!(
                "invalid option --krylov-iterations {bad}: must be at most 1000 (a CG iteration costs 1/15 to 1/27 of a factorisation)"
            ),
            false,
        );
    }
    for bad in ["0", "-0.001", "0.5", "NaN", "1e-300"] {
        rejects(
            &["--ratio", "5:5:2", "--max-step", bad],
            &format!("invalid option --max-step {bad}: must be in [1e-6, 0.1] (dominant strain)"),
            false,
        );
    }
    for bad in ["0", "-0.001", "2", "NaN"] {
        rejects(
            &["--ratio", "5:5:2", "--step-tol", bad],
            &format!(
                "invalid option --step-tol {bad}: must be in (0, 1] (relative error of a step's plastic increment)"
            ),
            false,
        );
    }
    for bad in ["0", "65"] {
        rejects(
            &["--ratio", "5:5:2", "--substeps", bad],
            &format!("invalid option --substeps {bad}: must be in 1..=64 (1: backward Euler over the whole step)"),
            false,
        );
    }
    // The midpoint flow rule, the default, integrates the whole step: sub-steps
    // are backward Euler's, and the error says how to ask for them.
    let midpoint_substeps = "invalid option --substeps 4: sub-steps integrate backward Euler's flow: add --flow \
        backward-euler (the midpoint rule, the default, takes the whole step)";
    rejects(&["--ratio", "5:5:2", "--substeps", "4"], midpoint_substeps, false);
    rejects(&["--ratio", "5:5:2", "--flow", "midpoint", "--substeps", "4"], midpoint_substeps, false);
    rejects(&["--ratio", "5:5:2", "--flow", "radial"], "invalid value 'radial' for '--flow <FLOW>'", true);
    // Error-controlled steps are the default; `off` turns them off, any other
    // text is rejected naming the choices.
    rejects(
        &["--ratio", "5:5:2", "--step-tol", "tight"],
        "invalid value 'tight' for '--step-tol <STEP_TOL>': expected a tolerance in (0, 1] or off",
        false,
    );
    // The benchmark takes the run's options (one clap struct, `SolverArgs`),
    // validated before any run; a negative tolerance too, which a copy of the
    // options without `allow_negative_numbers` answered with clap's
    // "unexpected argument '-0.001'".
    let step_tol = "must be in (0, 1] (relative error of a step's plastic increment)";
    let substeps = "must be in 1..=64 (1: backward Euler over the whole step)";
    for (option, bad, why) in [
        ("--step-tol", "0", step_tol),
        ("--step-tol", "-0.001", step_tol),
        ("--step-tol", "2", step_tol),
        ("--substeps", "0", substeps),
        ("--substeps", "65", substeps),
    ] {
        let (code, _, stderr) = triaxfem(&["bench", "--case", "medium", option, bad]);
        assert_eq!(code, 2, "bench {option} {bad}: {stderr}");
        assert_eq!(stderr.trim_end(), format!("error: invalid option {option} {bad}: {why}"));
    }
    for bad in ["every=0", "every=x", "sometimes", ""] {
        rejects(
            &["--ratio", "5:5:2", "--vtk", bad],
            &format!("invalid option --vtk '{bad}': expected every=N (N ≥ 1), final or off"),
            false,
        );
    }
}

/// Requirement: `--contact-points` takes 3 or 6; another count is a one-line
/// input error naming the option and its choices.
#[test]
fn bad_contact_point_counts_are_rejected() {
    for bad in ["4", "three", "0"] {
        rejects(
            &["--ratio", "5:5:2", "--contact-points", bad],
            &format!("invalid value '{bad}' for '--contact-points <CONTACT_POINTS>' [possible values: 3, 6]"),
            false,
        );
    }
    rejects(
        &["--ratio", "5:5:2", "--contact-points", ""],
        "a value is required for '--contact-points <CONTACT_POINTS>' but none was supplied [possible values: 3, 6]",
        false,
    );
}

/// Requirement (issue 5): `triaxfem plot` of a directory without a readable
/// history fails with one line naming the file, exit code 2.
#[test]
fn plot_of_a_directory_without_history_is_rejected() {
    let dir = temp_dir("cli-plot");
    let d = dir.display().to_string();
    let (code, _, stderr) = triaxfem(&["plot", &d]);
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.starts_with(&format!("error: {d}/history.csv: cannot read:")), "{stderr}");
    std::fs::write(dir.join("history.csv"), "step,foo\n1,2\n").unwrap();
    let (code, _, stderr) = triaxfem(&["plot", &d]);
    assert_eq!(code, 2);
    assert_eq!(
        stderr.trim(),
        format!(
            "error: {d}/history.csv: missing column 'displacement_x_mm' in the header (not a triaxfem history.csv?)"
        )
    );
}

/// Requirement (issue 5): with standard error piped (not a terminal) a run prints
/// a banner, then exactly one plain line per converged step, then one closing line;
/// with `--quiet` it prints nothing (errors only).
#[test]
fn piped_progress_is_one_line_per_step() {
    let dir = temp_dir("cli-progress");
    let out = dir.join("r").display().to_string();
    let (code, _, stderr) =
        triaxfem(&["--ratio", "5:5:2", "--mesh", "coarse", "--max-strain", "0.01", "--vtk", "off", "--out", &out]);
    assert_eq!(code, 0, "{stderr}");
    let rows = std::fs::read_to_string(Path::new(&out).join("history.csv")).unwrap().lines().count() - 1;
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(lines[0].starts_with("triaxfem: ratio 5:5:2 (confined), material ca, mesh coarse"), "{stderr}");
    assert!(lines.last().unwrap().starts_with("done: dominant strain reached 0.01; results in "), "{stderr}");
    let steps: Vec<&&str> = lines.iter().filter(|l| l.starts_with("step ")).collect();
    assert_eq!(steps.len(), rows, "{stderr}");
    for (k, line) in steps.iter().enumerate() {
        assert!(line.starts_with(&format!("step {:4}  strain ", k + 1)), "{line}");
        assert!(!line.contains('\r') && !line.contains('\u{1b}'), "no terminal control codes: {line:?}");
    }
    assert!(
        lines.iter().all(|l| l.starts_with("step ")
            || l.starts_with("warning: ")
            || l == &lines[0]
            || l == lines.last().unwrap()),
        "{stderr}"
    );
}

#[test]
fn broken_or_foreign_meshes_are_rejected_naming_the_file() {
    let dir = temp_dir("cli-mesh");
    let garbage = dir.join("garbage.msh");
    std::fs::write(&garbage, b"solid cube\nfacet normal 0 0 1\n").unwrap();
    let g = garbage.display().to_string();
    let out = dir.join("run").display().to_string();
    let (code, _, stderr) = triaxfem(&["--ratio", "5:5:2", "--mesh", &g, "--out", &out]);
    assert_eq!(code, 2);
    assert_eq!(
        stderr.trim(),
        format!("error: mesh {g}: line 1: expected $MeshFormat, found 'solid cube' (not an MSH file?)")
    );
    let (code, _, stderr) = triaxfem(&["--ratio", "5:5:2", "--mesh", "/nonexistent/octant.msh", "--out", &out]);
    assert_eq!(code, 2);
    assert!(stderr.starts_with("error: mesh /nonexistent/octant.msh: cannot read:"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1);
    // A misspelt shipped name is named as such, by the run and by `mesh`.
    for args in [&["--ratio", "5:5:2", "--mesh", "Medium", "--out", &out][..], &["mesh", "Medium"]] {
        let (code, _, stderr) = triaxfem(args);
        assert_eq!(code, 2, "{args:?}");
        assert_eq!(
            stderr.trim(),
            "error: mesh Medium: neither a shipped mesh (coarse, medium, paper, graded, graded-small) nor a file",
            "{args:?}"
        );
    }
}

/// Requirement (bad input): an output directory that cannot be made (below a
/// file, or a file itself) is one line naming it, exit 2, before any work.
#[test]
fn unwritable_output_directory_is_rejected_before_any_work() {
    let dir = temp_dir("cli-out");
    let file = dir.join("a-file");
    std::fs::write(&file, b"").unwrap();
    let out = file.join("run").display().to_string();
    let (code, _, stderr) = triaxfem(&["--ratio", "5:5:2", "--mesh", "coarse", "--out", &out]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.starts_with(&format!("error: output directory {out}: ")), "{stderr}");
    assert_eq!(stderr.lines().count(), 1);
    // The output path itself a file: said so, not by the system's "File exists".
    let f = file.display().to_string();
    let (code, _, stderr) = triaxfem(&["--ratio", "5:5:2", "--mesh", "coarse", "--out", &f]);
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(stderr.trim(), format!("error: output directory {f}: exists and is not a directory"));
}

#[test]
fn no_arguments_says_what_to_do() {
    let (code, _, stderr) = triaxfem(&[]);
    assert_eq!(code, 2);
    assert_eq!(stderr.trim(), "error: nothing to do: give --ratio a:b:c (e.g. 5:5:2) or a subcommand (see --help)");
}

/// Requirement: a run writes history.csv with the documented columns (one row per
/// converged step) and a summary.json that describes the run: inputs, mesh hash,
/// completion, stop reason, counters and timing.
#[test]
fn a_short_run_writes_a_self_describing_directory() {
    let dir = temp_dir("cli-run");
    let out = dir.join("r").display().to_string();
    // 5:5:5 on `coarse` to ε = 0.01, quietly, into `out`, with `extra` options.
    let short_run = |out: &str, extra: &[&str]| {
        let mut args = vec!["--ratio", "5:5:5", "--mesh", "coarse", "--max-strain", "0.01", "--out", out, "--quiet"];
        args.extend(extra);
        triaxfem(&args)
    };
    let (code, _, stderr) = short_run(&out, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.is_empty(), "--quiet prints nothing: {stderr}");
    let history = std::fs::read_to_string(Path::new(&out).join("history.csv")).unwrap();
    let header = history.lines().next().unwrap();
    assert_eq!(header.split(',').collect::<Vec<_>>(), triaxfem::output::history_columns());
    let rows: Vec<&str> = history.lines().skip(1).collect();
    assert!(rows.len() >= 2);
    let last: Vec<&str> = rows.last().unwrap().split(',').collect();
    assert!((last[4].parse::<f64>().unwrap() - 0.01).abs() < 1e-12, "strain_x of the last row is the stop strain");
    let branch = header.split(',').position(|c| c == "branch").expect("a branch column");
    assert!(rows.iter().all(|r| r.split(',').nth(branch) == Some("loading")), "a run without --unload only loads");
    let summary = read_summary(Path::new(&out));
    assert_eq!(summary["completed"], true);
    assert_eq!(summary["stop_reason"], "dominant strain reached 0.01");
    assert_eq!(summary["inputs"]["ratio"], "5:5:5");
    assert_eq!(summary["mesh"]["fnv1a64"].as_str().unwrap().len(), 16);
    assert_eq!(summary["counters"]["load_steps"].as_u64().unwrap() as usize, rows.len());
    assert!(summary["timing"]["total_s"].as_f64().unwrap() > 0.0);
    // The element kernel's instruction set, the one this processor runs best.
    let isa = serde_json::to_value(triaxfem::solver::finite::Isa::best()).unwrap();
    assert_eq!(summary["element_kernel"], isa);
    assert!(["avx2", "portable"].contains(&isa.as_str().unwrap()));
    // Error-controlled steps and the midpoint rule by default; `--step-tol off`
    // is the iteration-count stepping, and the summary says which.
    assert_eq!(summary["inputs"]["step_tol"], 0.045);
    assert_eq!(summary["inputs"]["flow"], "midpoint");
    let off = dir.join("off").display().to_string();
    let (code, _, stderr) = short_run(&off, &["--step-tol", "off", "--vtk", "off"]);
    assert_eq!(code, 0, "{stderr}");
    let summary = read_summary(Path::new(&off));
    assert!(summary["inputs"]["step_tol"].is_null(), "{}", summary["inputs"]);
}

/// Run triaxfem with `args`, read the first `N` bytes of its standard output
/// (`from_stdout`) or standard error, close that pipe, and wait: those bytes, the
/// exit status and the other stream's text.
fn close_after_first_bytes<const N: usize>(
    args: &[&str],
    from_stdout: bool,
) -> ([u8; N], std::process::ExitStatus, String) {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_triaxfem"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs");
    let (mut closed, mut other): (Box<dyn Read>, Box<dyn Read>) = match from_stdout {
        true => (Box::new(child.stdout.take().unwrap()), Box::new(child.stderr.take().unwrap())),
        false => (Box::new(child.stderr.take().unwrap()), Box::new(child.stdout.take().unwrap())),
    };
    let mut first = [0u8; N];
    closed.read_exact(&mut first).unwrap();
    drop(closed);
    let mut text = String::new();
    other.read_to_string(&mut text).unwrap();
    (first, child.wait().unwrap(), text)
}

/// Requirement: a command whose reader stops early (`triaxfem mesh medium | head
/// -1`) ends quietly with success instead of panicking as `println!` does on a
/// closed pipe: 200 000 CSV lines of `material` (20 MB, far beyond what a pipe
/// buffers) into a pipe closed after its first bytes.
#[test]
fn a_closed_pipe_on_standard_output_ends_the_command_without_a_panic() {
    let args = ["material", "--path", "uniaxial", "--strain", "0.5", "--steps", "200000"];
    let (first, status, stderr) = close_after_first_bytes::<4>(&args, true);
    assert!(status.success(), "{status:?} {stderr}");
    assert!(stderr.is_empty(), "{stderr}");
    assert_eq!(&first, b"stra", "the CSV header first");
}

/// Requirement: a run whose progress goes into a reader that stops early
/// (`triaxfem ... 2>&1 | head -1`) goes on without a panic and writes its
/// results: the progress lines after the first bytes go into a closed pipe
/// (`eprintln!` would panic there), the run completes with exit 0; and so does
/// a run with `--debug-newton`, whose trace the solver writes.
#[test]
fn a_closed_pipe_on_standard_error_does_not_stop_a_run() {
    let dir = temp_dir("cli-stderr-pipe");
    for (name, extra, banner) in [("r", None, &b"triaxfem:"[..]), ("d", Some("--debug-newton"), &b"  uzawa 0"[..])] {
        let out = dir.join(name).display().to_string();
        let mut args: Vec<&str> = "--ratio 5:5:2 --mesh coarse --max-strain 0.03 --vtk off --out".split(' ').collect();
        args.push(&out);
        args.extend(extra);
        let (first, status, _) = close_after_first_bytes::<9>(&args, false);
        assert_eq!(&first, banner, "{args:?}: what comes first");
        assert!(status.success(), "{args:?}: {status:?}");
        let summary = read_summary(Path::new(&out));
        assert_eq!(summary["completed"], true);
        assert!(summary["counters"]["load_steps"].as_u64().unwrap() >= 5, "more lines followed the first");
    }
}

/// Requirement: a run's directory says why its steps were cut back. Forced by a
/// first step of the whole way (`--steps 1 --max-step 0.1` to ε = 0.1 on
/// `coarse`), which fails and is halved (twice, measured; with backward Euler
/// a whole way of 0.06 failed too, but the midpoint rule, the default,
/// converges there in 14 Newton iterations): `summary.json` lists every failed
/// attempt (as many as the cutbacks) with its step, start, increment and cause,
/// and the progress warning names the same cause.
#[test]
fn a_runs_summary_lists_its_failed_attempts_and_their_causes() {
    let dir = temp_dir("cli-failed");
    let out = dir.join("r").display().to_string();
    let mut args: Vec<&str> =
        "--ratio 5:5:2 --mesh coarse --max-strain 0.1 --steps 1 --max-step 0.1 --vtk off --out".split(' ').collect();
    args.push(&out);
    let (code, _, stderr) = triaxfem(&args);
    assert_eq!(code, 0, "{stderr}");
    let summary = read_summary(Path::new(&out));
    assert_eq!(summary["completed"], true);
    let attempts = summary["failed_attempts"].as_array().expect("a list of failed attempts");
    let cutbacks = summary["counters"]["cutbacks"].as_u64().unwrap() as usize;
    assert!(cutbacks >= 1, "the step of the whole way fails: {}", summary["counters"]);
    assert_eq!(attempts.len(), cutbacks, "{attempts:?}");
    let first = &attempts[0];
    assert_eq!(first["step"], 1);
    assert_eq!(first["from_strain"], 0.0);
    assert_eq!(first["increment"], 0.1);
    assert_eq!(first["retry"], false, "the first step has nothing to extrapolate, so nothing to retry");
    let cause = first["reason"].as_str().unwrap();
    assert!(!cause.is_empty());
    // The warning of step 1 names step 1's last cause (a later step may fail too).
    let last = attempts.iter().rfind(|a| a["step"] == 1).unwrap()["reason"].as_str().unwrap();
    let warning = stderr.lines().find(|l| l.starts_with("warning: step 1 ")).expect("a cutback warning");
    assert!(warning.ends_with(&format!("last cause: {last}")), "{warning}");
}

/// Requirement (issue 17): a packing run's directory speaks of its packing: the
/// history has the per-contact columns of its planes (and no others), the summary
/// the lattice, its planes and what the numbers mean, the plots the contacts
/// figure, the surface fields one pressure per plane.
#[test]
fn a_packing_run_describes_its_packing() {
    let dir = temp_dir("cli-packing");
    let out = dir.join("bcc").display().to_string();
    let (code, _, stderr) = triaxfem(&[
        "--packing",
        "bcc",
        "--ratio",
        "5:5:5",
        "--mesh",
        "coarse",
        "--max-strain",
        "0.01",
        "--out",
        &out,
        "--quiet",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let out = Path::new(&out);
    let history = std::fs::read_to_string(out.join("history.csv")).unwrap();
    let header: Vec<&str> = history.lines().next().unwrap().split(',').collect();
    assert_eq!(header, triaxfem::output::history_columns_for(triaxfem::packing::Packing::Bcc));
    for column in ["coordination_number", "contact_force_111_N", "contact_area_100_mm2", "contact_pressure_111_MPa"] {
        assert!(header.contains(&column), "{column}");
    }
    assert!(!header.iter().any(|c| c.contains("_011_") || c.contains("_110_")), "FCC's planes are not BCC's");
    let summary = read_summary(out);
    assert_eq!(summary["inputs"]["packing"], "bcc");
    assert_eq!(summary["packing"]["lattice"], "bcc");
    assert!((summary["packing"]["initial_density"].as_f64().unwrap() - 0.6802).abs() < 1e-4);
    assert_eq!(summary["packing"]["planes"].as_array().unwrap().len(), 4);
    assert_eq!(summary["final"]["coordination"], 8);
    assert!(summary["definitions"]["nominal_pressure"].as_str().unwrap().contains("Love-Weber"));
    assert!(out.join("plots/contacts.png").exists());
    let surface = std::fs::read_dir(out.join("fields"))
        .unwrap()
        .flatten()
        .find(|e| e.file_name().to_string_lossy().starts_with("surface_"))
        .expect("a surface snapshot");
    let vtu = std::fs::read_to_string(surface.path()).unwrap();
    assert!(vtu.contains("Name=\"contact_pressure_111\"") && !vtu.contains("Name=\"contact_pressure_011\""));
}

/// Requirement: Ctrl-C (SIGINT) ends a run after the step in progress; the
/// converged history stays on disk and the summary says `completed: false`,
/// `stop_reason: "interrupted"`, with exit code 3.
#[test]
fn interrupt_keeps_the_history_and_marks_the_run_incomplete() {
    let dir = temp_dir("cli-interrupt");
    let out = dir.join("r");
    let child = Command::new(env!("CARGO_BIN_EXE_triaxfem"))
        .args(["--ratio", "5:5:5", "--mesh", "coarse", "--quiet", "--threads", "1", "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let history = out.join("history.csv");
    let t0 = std::time::Instant::now();
    while std::fs::read_to_string(&history).map_or(0, |h| h.lines().count()) < 3 {
        assert!(t0.elapsed().as_secs() < 120, "the run did not start");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let output = child.wait_with_output().unwrap();
    assert_eq!(output.status.code(), Some(3), "{}", String::from_utf8_lossy(&output.stderr));
    let summary = read_summary(&out);
    assert_eq!(summary["completed"], false);
    assert_eq!(summary["stop_reason"], "interrupted");
    let rows = std::fs::read_to_string(&history).unwrap().lines().count() - 1;
    assert_eq!(summary["counters"]["load_steps"].as_u64().unwrap() as usize, rows);
    assert!(rows >= 2 && (summary["final"]["relative_density"].as_f64().unwrap()) < 0.95);
    assert!(out.join("checkpoint.bin").exists(), "an interrupted run leaves a checkpoint to resume from");
}

/// Requirement (issue 9): a run killed outright (SIGKILL, no chance to clean up)
/// resumes from its last checkpoint with `--resume DIR` and produces the same
/// `history.csv`, byte for byte, as a run that was never interrupted; the field
/// series written before the kill is kept, and the finished run has no checkpoint.
#[test]
fn a_killed_run_resumes_to_the_same_history() {
    let dir = temp_dir("cli-resume");
    // The same checkpoint interval in both runs: error-controlled steps (the
    // default) start afresh from a factorisation after every checkpoint step, so
    // the interval moves forces at the CG tolerance (docs/cli.md).
    let args = [
        "--ratio",
        "5:5:2",
        "--mesh",
        "coarse",
        "--max-strain",
        "0.03",
        "--vtk",
        "every=3",
        "--quiet",
        "--checkpoint-every",
        "2",
    ];
    let whole = dir.join("whole").display().to_string();
    let mut full: Vec<&str> = args.to_vec();
    full.extend(["--out", &whole]);
    let (code, _, stderr) = triaxfem(&full);
    assert_eq!(code, 0, "{stderr}");

    let killed = dir.join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_triaxfem"))
        .args(args)
        .args(["--threads", "1", "--out"])
        .arg(&killed)
        .spawn()
        .unwrap();
    let rows =
        || std::fs::read_to_string(killed.join("history.csv")).map_or(0, |h| h.lines().count().saturating_sub(1));
    let t0 = std::time::Instant::now();
    while !(killed.join("checkpoint.bin").exists() && rows() >= 5) {
        assert!(t0.elapsed().as_secs() < 120, "the run did not reach step 5");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("summary.json").exists());
    let k = killed.display().to_string();
    // A checkpoint damaged in one bit of its state is refused, and the run
    // directory is left as it was; the intact one then resumes.
    let checkpoint = std::fs::read(killed.join("checkpoint.bin")).unwrap();
    let history_before = std::fs::read(killed.join("history.csv")).unwrap();
    let mut damaged = checkpoint.clone();
    damaged[checkpoint.len() / 2] ^= 0x10;
    std::fs::write(killed.join("checkpoint.bin"), &damaged).unwrap();
    let (code, _, stderr) = triaxfem(&["--resume", &k, "--quiet"]);
    assert_eq!(code, 2, "{stderr}");
    assert_eq!(
        stderr.trim(),
        format!("error: checkpoint {k}/checkpoint.bin: the state is damaged (its hash does not match)")
    );
    assert_eq!(std::fs::read(killed.join("history.csv")).unwrap(), history_before);
    assert!(!killed.join("summary.json").exists());
    std::fs::write(killed.join("checkpoint.bin"), &checkpoint).unwrap();
    let (code, _, stderr) = triaxfem(&["--resume", &k, "--quiet"]);
    assert_eq!(code, 0, "{stderr}");
    let a = std::fs::read_to_string(dir.join("whole/history.csv")).unwrap();
    let b = std::fs::read_to_string(killed.join("history.csv")).unwrap();
    assert_eq!(a, b, "resumed history differs");
    assert_eq!(
        std::fs::read_to_string(dir.join("whole/fields.pvd")).unwrap(),
        std::fs::read_to_string(killed.join("fields.pvd")).unwrap()
    );
    assert!(!killed.join("checkpoint.bin").exists(), "a complete run keeps no checkpoint");
    let summary = read_summary(&killed);
    assert_eq!(summary["completed"], true);

    // Nothing to resume (a complete run, a directory without a run), or a
    // damaged checkpoint: one line, exit 2.
    let (code, _, stderr) = triaxfem(&["--resume", &k]);
    assert_eq!(code, 2);
    assert_eq!(
        stderr.trim(),
        format!("error: checkpoint {k}/checkpoint.bin: absent: the run is complete (summary.json), nothing to resume")
    );
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = empty.display().to_string();
    let (code, _, stderr) = triaxfem(&["--resume", &e]);
    assert_eq!(code, 2);
    assert!(stderr.starts_with(&format!("error: checkpoint {e}/checkpoint.bin: cannot read:")), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    std::fs::write(killed.join("checkpoint.bin"), b"TRIAXFEM-CHECKPOINT-2\n\x05").unwrap();
    let (code, _, stderr) = triaxfem(&["--resume", &k]);
    assert_eq!(code, 2);
    assert_eq!(stderr.trim(), format!("error: checkpoint {k}/checkpoint.bin: truncated"));
    std::fs::write(killed.join("checkpoint.bin"), b"TRIAXFEM-CHECKPOINT-1\n\x05").unwrap();
    let (code, _, stderr) = triaxfem(&["--resume", &k]);
    assert_eq!(code, 2);
    assert!(stderr.contains("older triaxfem (checkpoint format 1)"), "{stderr}");
    std::fs::write(killed.join("checkpoint.bin"), b"solid cube").unwrap();
    let (_, _, stderr) = triaxfem(&["--resume", &k]);
    assert_eq!(stderr.trim(), format!("error: checkpoint {k}/checkpoint.bin: not a triaxfem checkpoint (bad magic)"));
}

/// Requirement (issue 18, bad input): `triaxfem fit` rejects a malformed curve
/// file (naming file, line and column), unknown parameters, a parameter both
/// fitted and fixed, empty bounds, a missing experiment file and an output
/// directory that cannot be made with one line and exit code 2, before any run.
#[test]
fn bad_fit_inputs_are_rejected() {
    let dir = temp_dir("cli-fit");
    let exp = dir.join("exp.toml");
    std::fs::write(
        &exp,
        "[[curve]]\nfile = \"c.csv\"\nratio = \"5:5:2\"\nradius = 1.0\npunches = [\"x\"]\n\
         position = { x = \"e\" }\nforce = { x = \"f\" }\n",
    )
    .unwrap();
    let e = exp.display().to_string();
    let csv = dir.join("c.csv");
    std::fs::write(&csv, "e,f\n0.01,1\n0.02,oops\n").unwrap();
    rejects(&["fit", &e], &format!("{}:3: column 'f': \"oops\" is not a number", csv.display()), false);
    std::fs::write(&csv, "e,f\n0.01,1\n0.02,2\n").unwrap();
    rejects(
        &["fit", &e, "--params", "sigma_y0,q"],
        "invalid option --params q: unknown parameter (choose from young, nu, sigma_y0, k, n)",
        false,
    );
    rejects(&["fit", &e, "--params", "k", "--fix", "k=3"], "invalid option --fix k: is also listed in --params", false);
    rejects(
        &["fit", &e, "--bounds", "n=2:1"],
        "invalid option --bounds n=2:1: must satisfy lower < upper within [0.2, 4]",
        false,
    );
    let missing = dir.join("missing.toml").display().to_string();
    rejects(&["fit", &missing], &format!("{missing}: "), true);
    // An output directory that cannot be made is bad input, found before any run.
    let file = dir.join("c.csv").display().to_string();
    let (code, _, stderr) = triaxfem(&["fit", &e, "--mesh", "coarse", "--out", &file]);
    assert_eq!(code, 2, "{stderr}");
    // The whole of stderr is the one line: the error comes before the banner.
    assert_eq!(stderr.trim(), format!("error: output directory {file}: exists and is not a directory"));
}

/// Requirement (issue 18, `--emit slurm`): the fit writes a job array for its
/// next round of runs and makes none; the script calls the same fit with
/// `--shard i/n`.
#[test]
fn fit_emits_a_job_array_for_its_next_round() {
    let dir = temp_dir("cli-fit-slurm");
    std::fs::write(
        dir.join("exp.toml"),
        "[[curve]]\nfile = \"c.csv\"\nratio = \"5:5:2\"\nradius = 1.0\npunches = [\"x\"]\n\
         position = { x = \"e\" }\nforce = { x = \"f\" }\n",
    )
    .unwrap();
    std::fs::write(dir.join("c.csv"), "e,f\n0.01,1\n0.02,2\n").unwrap();
    let exp = dir.join("exp.toml").display().to_string();
    let out = dir.join("fit").display().to_string();
    let (code, stdout, stderr) = triaxfem(&["fit", &exp, "--params", "sigma_y0", "--emit", "slurm", "--out", &out]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("the next round has 1 run(s): 1 array task(s)"), "{stdout}");
    let script = std::fs::read_to_string(dir.join("fit/fit.slurm")).unwrap();
    assert!(
        script.contains("#SBATCH --array=1-1") && script.contains("--shard \"${SLURM_ARRAY_TASK_ID}/1\""),
        "{script}"
    );
    let command = script.lines().last().unwrap();
    assert!(command.contains(" fit ") && !command.contains("--emit"), "{command}");
    assert_eq!(std::fs::read_dir(dir.join("fit/runs")).unwrap().count(), 0, "no run is made");
}

/// Requirement: more threads than the process can start (`--threads`, `--jobs`,
/// or a sweep's jobs × threads beyond 256) is a one-line input error naming the
/// options, not an abort (`--threads 100000` aborted while the pool started).
#[test]
fn thread_counts_beyond_what_a_process_can_start_are_rejected() {
    rejects(
        &["--ratio", "5:5:2", "--threads", "100000"],
        "invalid value '100000' for '--threads <THREADS>': must be at most 256",
        false,
    );
    let dir = temp_dir("cli-threads");
    let (run, study) = (dir.join("run").display().to_string(), dir.join("study").display().to_string());
    let (code, _stdout, stderr) = triaxfem(&[
        "--ratio",
        "5:5:2",
        "--mesh",
        "coarse",
        "--threads",
        "256",
        "--max-strain",
        "0.001",
        "--quiet",
        "--vtk",
        "off",
        "--out",
        &run,
    ]);
    assert_eq!(code, 0, "256 threads is allowed: {stderr}");
    assert!(read_summary(&dir.join("run"))["completed"].as_bool().unwrap());
    for (args, message) in [
        (
            &["bench", "--threads", "257"][..],
            "error: invalid value '257' for '--threads <THREADS>': must be at most 256",
        ),
        (
            &["fit", "experiment.toml", "--jobs", "300"],
            "error: invalid value '300' for '--jobs <JOBS>': must be at most 256",
        ),
        (
            &["sweep", "--ratio", "5:5:2", "--jobs", "1000"],
            "error: invalid value '1000' for '--jobs <JOBS>': must be at most 256",
        ),
        (
            &[
                "sweep",
                "--ratio",
                "5:5:2",
                "--ratio",
                "5:5:5",
                "--mesh",
                "coarse",
                "--jobs",
                "2",
                "--threads",
                "200",
                "--out",
                &study,
            ],
            "error: invalid options --jobs 2 --threads 200: 400 threads at once, at most 256",
        ),
    ] {
        let (code, _stdout, stderr) = triaxfem(args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert_eq!(stderr.trim(), message, "{args:?}");
    }
    assert!(!dir.join("study").exists(), "the rejected sweep made its directory");
}

/// Requirement: a count of threads, jobs or shards of 0 is a one-line input
/// error naming the option (it was taken as 1 without a word).
#[test]
fn zero_threads_jobs_or_shards_are_rejected() {
    rejects(
        &["--ratio", "5:5:2", "--threads", "0"],
        "invalid value '0' for '--threads <THREADS>': must be at least 1",
        false,
    );
    for (option, name) in [("--jobs", "JOBS"), ("--threads", "THREADS"), ("--shards", "SHARDS")] {
        rejects(
            &["sweep", "--ratio", "5:5:2", "--emit", "slurm", option, "0"],
            &format!("invalid value '0' for '{option} <{name}>': must be at least 1"),
            false,
        );
    }
    let expected = [
        (&["bench", "--threads", "0"][..], "error: invalid value '0' for '--threads <THREADS>': must be at least 1"),
        (
            &["fit", "experiment.toml", "--jobs", "0"],
            "error: invalid value '0' for '--jobs <JOBS>': must be at least 1",
        ),
    ];
    for (args, message) in expected {
        let (code, _stdout, stderr) = triaxfem(args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert_eq!(stderr.trim(), message, "{args:?}");
    }
}
