//! Studies (issue 6): invalid definitions fail before any case starts; a rerun skips
//! complete cases and says so; a killed study resumes to the same results; shards
//! run separately (through the emitted Slurm script) and merged give the same
//! `sweep.csv` as one run.

mod common;
use common::{temp_dir, triaxfem};

use std::path::Path;
use std::process::Command;

use triaxfem::sweep::{launch_order, parse_shard, parse_values, Study, StudyDefinition};

/// A small study: 2 ratios × 2 yield stresses on the coarse mesh, to ε = 0.006.
const STUDY: [&str; 15] = [
    "sweep",
    "--ratio",
    "5:5:5",
    "--ratio",
    "5:5:2",
    "--mesh",
    "coarse",
    "--set",
    "sigma_y0=30,45",
    "--max-strain",
    "0.006",
    "--steps",
    "2",
    "--vtk",
    "off",
];

fn study_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = STUDY.to_vec();
    v.extend(["--out", out]);
    v.extend_from_slice(extra);
    v
}

fn case_dirs(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| d.flatten().filter(|e| e.path().is_dir()).map(|e| e.file_name().to_string_lossy().into()).collect())
        .unwrap_or_default();
    names.sort();
    names
}

/// Requirement (issue 6): invalid study definitions (unknown parameter, empty list,
/// bad range, bad ratio, material or mesh, bad study file, bad shard) fail before
/// any case starts, with a one-line message naming the entry (exit code 2).
#[test]
fn invalid_study_definitions_fail_before_any_case_starts() {
    let dir = temp_dir("sweep-invalid");
    let bad_file = dir.join("study.toml");
    std::fs::write(&bad_file, "ratios = [\"5:5:2\"]\nmeshes = [\"coarse\"]\nsteeps = 4\n").unwrap();
    let bad_file = bad_file.display().to_string();
    let cases: Vec<(Vec<&str>, String)> = vec![
        (
            vec!["--set", "foo=1,2"],
            "invalid study entry 'set foo=1,2': unknown parameter 'foo' (choose young, nu, sigma_y0, k, n, radius)".into(),
        ),
        (vec!["--set", "k="], "invalid study entry 'set k=': empty list".into()),
        (vec!["--set", "k=1,,2"], "invalid study entry 'set k=1,,2': empty value".into()),
        (vec!["--set", "k=1,two"], "invalid study entry 'set k=1,two': 'two' is not a finite number".into()),
        (vec!["--set", "k=5..1:3"], "invalid study entry 'set k=5..1:3': a range needs lo < hi".into()),
        (vec!["--set", "k=1..5:1"], "invalid study entry 'set k=1..5:1': the count of a range must be ≥ 2".into()),
        (vec!["--set", "k=1..5"], "invalid study entry 'set k=1..5': a range is lo..hi:count".into()),
        (vec!["--set", "k"], "invalid study entry 'set k': expected KEY=v1,v2,... or KEY=lo..hi:count".into()),
        (vec!["--set", "k=1", "--set", "k=2"], "invalid study entry 'set k=2': parameter given twice".into()),
        (vec!["--set", "nu=0.3,0.6"], "study case 5-5-2-ca-coarse-nu_0.6: invalid material: nu = 0.6 (ν must be in [−0.999, 0.499999])".into()),
        (vec!["--ratio", "5:5"], "invalid study entry 'ratio 5:5': invalid ratio '5:5': expected three numbers a:b:c (x:y:z), e.g. 5:5:2".into()),
        (vec!["--material", "steel"], "invalid study entry 'material steel': unknown material 'steel' (choose ca, ptfe or ca-paper1)".into()),
        (vec!["--vtk", "sometimes"], "invalid study entry 'vtk sometimes': invalid option --vtk 'sometimes': expected every=N (N ≥ 1), final or off".into()),
        (vec!["--max-strain", "2"], "study case 5-5-2-ca-coarse: invalid option --max-strain 2: must be in (0, 1)".into()),
        (vec!["--packing", "hcp"], "invalid study entry 'packing hcp': unknown packing 'hcp' (choose sc, bcc or fcc)".into()),
        (vec!["--contact-points", "4"], "invalid study entry 'contact_points = 4': 3 or 6 contact points per face".into()),
        (vec!["--substeps", "0"], "invalid study entry 'substeps = 0': must be in 1..=64 (1: backward Euler over the whole step)".into()),
        (vec!["--shard", "4/3"], "invalid option --shard '4/3': expected i/n with 1 ≤ i ≤ n".into()),
        (vec!["--study", &bad_file], format!("study file {bad_file}: line 3, column 1: unknown field `steeps`, expected one of `ratios`, `materials`, `meshes`, `packings`, `set`, `until_density`, `max_strain`, `max_force`, `steps`, `max_step`, `step_tol`, `contact_points`, `substeps`, `flow`, `unconfined`, `vtk`")),
    ];
    for (extra, expected) in cases {
        let out = dir.join("out");
        let out_s = out.display().to_string();
        let mut args = vec!["sweep", "--out", &out_s];
        if !extra.contains(&"--ratio") {
            args.extend(["--ratio", "5:5:2"]);
        }
        if !extra.contains(&"--study") {
            args.extend(["--mesh", "coarse"]);
        }
        args.extend(&extra);
        let (code, _, stderr) = triaxfem(&args);
        assert_eq!(code, 2, "{extra:?}: {stderr}");
        assert_eq!(stderr.trim_end(), format!("error: {expected}"), "{extra:?}");
        assert!(case_dirs(&out).is_empty(), "{extra:?}: a case started");
    }
    let (code, _, stderr) = triaxfem(&["sweep", "--mesh", "/nonexistent/octant.msh", "--ratio", "5:5:2"]);
    assert_eq!(code, 2);
    assert!(stderr.starts_with("error: mesh /nonexistent/octant.msh: cannot read:"), "{stderr}");
}

/// Requirement (issue 17): `--packing` lists multiply the study like any other
/// list; a BCC or FCC case is named `<ratio>-<packing>-<material>-<mesh>` and runs
/// in its packing, SC keeps today's names.
#[test]
fn packing_lists_expand_the_study() {
    let def = StudyDefinition {
        ratios: vec!["5:5:5".into(), "5:5:2".into()],
        meshes: vec!["coarse".into()],
        packings: vec!["sc".into(), "bcc".into(), "fcc".into(), "bcc".into()],
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    let names: Vec<&str> = study.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "5-5-5-ca-coarse",
            "5-5-5-bcc-ca-coarse",
            "5-5-5-fcc-ca-coarse",
            "5-5-2-ca-coarse",
            "5-5-2-bcc-ca-coarse",
            "5-5-2-fcc-ca-coarse"
        ],
        "a repeated packing counts once"
    );
    assert_eq!(study.cases[1].config.packing, triaxfem::packing::Packing::Bcc);
}

/// The study of 5:5:5 and 5:5:2 on `coarse` with the options of `options`
/// (its lists are replaced), checked.
fn two_ratios(options: StudyDefinition) -> Result<Study, triaxfem::sweep::StudyError> {
    let def =
        StudyDefinition { ratios: vec!["5:5:5".into(), "5:5:2".into()], meshes: vec!["coarse".into()], ..options };
    Study::new(&def, Path::new("/tmp/x"))
}

/// `field` of every case of [`two_ratios`]`(options)`.
fn per_case<T>(options: StudyDefinition, field: impl Fn(&triaxfem::run::RunConfig) -> T) -> Vec<T> {
    two_ratios(options).unwrap().cases.iter().map(|c| field(&c.config)).collect()
}

/// Requirement: `contact_points` (a study key and `--contact-points`) sets the
/// contact points of every case; a count other than 3 or 6 is a study error
/// naming the entry, before any case runs.
#[test]
fn contact_points_apply_to_every_case_and_bad_counts_are_rejected() {
    use triaxfem::contact::FaceRule;
    let def = |contact_points| StudyDefinition { contact_points, ..Default::default() };
    let rules = |n| per_case(def(n), |c| c.contact_rule);
    assert_eq!(rules(None), [FaceRule::Three; 2]);
    assert_eq!(rules(Some(6)), [FaceRule::Six; 2]);
    let Err(err) = two_ratios(def(Some(4))) else { panic!("4 points are rejected") };
    let err = err.to_string();
    assert!(err.contains("contact_points = 4") && err.contains("3 or 6"), "{err}");
}

/// Requirement (the midpoint flow rule in studies): `flow` (a study key and
/// `--flow`) sets the flow rule of every case, the midpoint rule (the run's
/// default) unless given; sub-steps with it, given or by default, are a study
/// error naming the case, before any case runs.
#[test]
fn the_flow_rule_applies_to_every_case_with_the_runs_default() {
    use triaxfem::material::FlowRule;
    let def = |flow| StudyDefinition { flow, ..Default::default() };
    assert_eq!(per_case(def(None), |c| c.flow), [FlowRule::Midpoint; 2]);
    assert_eq!(per_case(def(Some(FlowRule::BackwardEuler)), |c| c.flow), [FlowRule::BackwardEuler; 2]);
    for flow in [None, Some(FlowRule::Midpoint)] {
        let with_substeps = StudyDefinition { substeps: Some(4), ..def(flow) };
        let Err(err) = two_ratios(with_substeps) else { panic!("midpoint with sub-steps is rejected") };
        assert!(err.to_string().contains(triaxfem::run::MIDPOINT_SUBSTEPS), "{err}");
    }
    let backward_euler = StudyDefinition { substeps: Some(4), ..def(Some(FlowRule::BackwardEuler)) };
    assert_eq!(per_case(backward_euler, |c| c.substeps), [4; 2]);
    let dir = temp_dir("sweep-flow");
    let path = dir.join("study.toml");
    std::fs::write(&path, "flow = \"midpoint\"\n").unwrap();
    assert_eq!(StudyDefinition::from_toml(&path).unwrap().flow, Some(FlowRule::Midpoint));
    std::fs::write(&path, "flow = \"radial\"\n").unwrap();
    let err = StudyDefinition::from_toml(&path).unwrap_err().to_string();
    assert!(err.contains("radial"), "{err}");
}

/// Requirement (issue 16, return-map sub-steps in studies): `substeps` (a study
/// key and `--substeps`) sets the sub-steps of every case, 1 (backward Euler
/// over the whole step) unless given; a count outside 1 to 64 is a study error
/// naming the entry, before any case runs.
#[test]
fn substeps_apply_to_every_case_with_the_runs_default() {
    let def = |substeps| StudyDefinition { substeps, ..Default::default() };
    let counts = |n| {
        per_case(StudyDefinition { flow: Some(triaxfem::material::FlowRule::BackwardEuler), ..def(n) }, |c| c.substeps)
    };
    assert_eq!(counts(None), [1; 2]);
    assert_eq!(counts(Some(4)), [4; 2]);
    assert_eq!(counts(Some(64)), [64; 2]);
    for bad in [0, 65] {
        let Err(err) = two_ratios(def(Some(bad))) else { panic!("{bad} sub-steps are rejected") };
        assert!(
            err.to_string().starts_with(&format!("invalid study entry 'substeps = {bad}': must be in 1..=64")),
            "{err}"
        );
    }
    let dir = temp_dir("sweep-substeps");
    let path = dir.join("study.toml");
    std::fs::write(&path, "substeps = 4\n").unwrap();
    let file = StudyDefinition::from_toml(&path).unwrap();
    assert_eq!(file.substeps, Some(4));
    assert_eq!(StudyDefinition { substeps: Some(2), ..Default::default() }.over(file.clone()).substeps, Some(2));
    assert_eq!(
        StudyDefinition::default().over(file).substeps,
        Some(4),
        "the file's count where the command line gives none"
    );
}

/// Requirement (issue 16, error-controlled steps by default): a study's cases
/// step as a run does, with the step tolerance 0.045, unless `step_tol` (a study
/// key and `--step-tol`) gives another or `"off"`; a text that is neither is a
/// one-line study-file error naming the key.
#[test]
fn step_tolerances_apply_to_every_case_with_the_runs_default() {
    use triaxfem::run::StepTol;
    let tols = |step_tol: Option<StepTol>| per_case(StudyDefinition { step_tol, ..Default::default() }, |c| c.step_tol);
    assert_eq!(tols(None), [Some(triaxfem::run::DEFAULT_STEP_TOL); 2]);
    assert_eq!(tols(Some(StepTol(Some(0.008)))), [Some(0.008); 2]);
    assert_eq!(tols(Some("off".parse().unwrap())), [None; 2]);
    let dir = common::temp_dir("sweep-step-tol");
    let file = |text: &str| {
        let path = dir.join("study.toml");
        std::fs::write(&path, text).unwrap();
        StudyDefinition::from_toml(&path).map(|d| d.step_tol)
    };
    assert_eq!(file("step_tol = 0.01\n").unwrap(), Some(StepTol(Some(0.01))));
    assert_eq!(file("step_tol = \"off\"\n").unwrap(), Some(StepTol(None)));
    let err = file("step_tol = \"tight\"\n").unwrap_err().to_string();
    assert!(err.contains("step_tol 'tight': expected a tolerance in (0, 1] or off"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

/// Requirement (issue 6): the definition expands to the documented product, named
/// readably and uniquely, and `n` shards cover every case exactly once.
#[test]
fn study_expands_to_the_product_and_shards_partition_it() {
    let def = StudyDefinition {
        ratios: vec!["paper3".into(), "0:0:1".into()],
        materials: vec!["ca".into(), "ptfe".into()],
        meshes: vec!["coarse".into()],
        set: vec![("k".into(), "0..4:3".into())],
        unconfined: true,
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    assert_eq!(study.cases.len(), 10 * 2 * 3);
    assert_eq!(study.cases[0].name, "5-5-5-unconfined-ca-coarse-k_0");
    assert_eq!(study.cases[2].name, "5-5-5-unconfined-ca-coarse-k_4");
    assert_eq!(study.cases[3].name, "5-5-5-unconfined-ptfe-coarse-k_0");
    assert_eq!(study.cases[2].config.material.k, 4.0);
    assert_eq!(parse_values("k", "0..4:3").unwrap(), vec![0.0, 2.0, 4.0]);
    let mut seen = vec![0; study.cases.len()];
    for i in 1..=7 {
        for k in study.shard(Some(parse_shard(&format!("{i}/7")).unwrap())) {
            seen[k] += 1;
        }
    }
    assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
    let mut names: Vec<&str> = study.cases.iter().map(|c| c.name.as_str()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), study.cases.len(), "names are unique");
}

/// Requirement: cases that would share a directory name get the suffixes -2,
/// -3, ... in the study's order, the first free one each time (the names
/// `Study::new` gave before it kept a set of the names taken: its search through
/// the cases made a study of 30 000 cases take 2.5 s to name, and one of a
/// million had not been named after a minute; now 0.13 s and 4.7 s).
#[test]
fn cases_of_one_name_get_the_first_free_suffix() {
    let def = StudyDefinition {
        ratios: vec!["5:5:2".into(), "5:5:2".into(), "5:5:2".into()],
        meshes: vec!["coarse".into()],
        set: vec![("k".into(), "0..4:2".into())],
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    let names: Vec<&str> = study.cases.iter().map(|c| c.name.as_str()).collect();
    let base = "5-5-2-ca-coarse-k_";
    let want: Vec<String> = ["0", "4", "0-2", "4-2", "0-3", "4-3"].iter().map(|s| format!("{base}{s}")).collect();
    assert_eq!(names, want);
    assert_eq!(study.cases[4].config.out, Path::new("/tmp/x").join(format!("{base}0-3")));
}

/// Requirement: shards balance the sizes of the cases' systems. A study over a
/// coarse and a finer mesh (the mesh varies fastest) gives each of two shards one
/// case of each mesh, where dealing by index alone (`k mod n`) put both `medium`
/// cases into shard 2; cases of one size are dealt round, `k mod n = i − 1`.
#[test]
fn shards_balance_the_sizes_of_the_cases() {
    let def = StudyDefinition {
        ratios: vec!["5:5:2".into(), "5:5:1".into()],
        meshes: vec!["coarse".into(), "medium".into()],
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    let meshes: Vec<&str> = study.cases.iter().map(|c| c.config.mesh.as_str()).collect();
    assert_eq!(meshes, ["coarse", "medium", "coarse", "medium"]);
    assert!(study.cases[1].reduced_cells > 2.0 * study.cases[0].reduced_cells);
    for i in 1..=2 {
        let mut shard: Vec<&str> = study.shard(Some((i, 2))).iter().map(|&k| meshes[k]).collect();
        shard.sort_unstable();
        assert_eq!(shard, ["coarse", "medium"], "shard {i}/2");
    }
    let def = StudyDefinition {
        ratios: vec!["5:5:2".into()],
        meshes: vec!["coarse".into()],
        set: vec![("k".into(), "1..6:6".into())],
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    assert_eq!(study.cases.len(), 6);
    for i in 1..=4 {
        let round: Vec<usize> = (0..6).filter(|k| k % 4 == i - 1).collect();
        assert_eq!(study.shard(Some((i, 4))), round, "shard {i}/4");
    }
}

/// Requirement (issue 16, the nine ratios on two cores): parallel workers start the
/// cases with the largest reduced system first, so that a cheap 5:5:5 (a sixth of
/// the octant) fills in at the end; equal sizes and a single worker keep the
/// study's order.
#[test]
fn parallel_workers_start_the_largest_reduced_systems_first() {
    let def = StudyDefinition {
        ratios: vec!["paper3".into(), "5:4:3".into()],
        meshes: vec!["coarse".into(), "medium".into()],
        ..Default::default()
    };
    let study = Study::new(&def, Path::new("/tmp/x")).unwrap();
    let cells = |mesh: &str| triaxfem::run::load_mesh(mesh, 1.0).unwrap().n_cells() as f64;
    let (coarse, medium) = (cells("coarse"), cells("medium"));
    let find = |name: &str| study.cases.iter().find(|c| c.name == name).unwrap();
    assert_eq!(find("5-5-5-ca-coarse").reduced_cells, coarse / 6.0);
    assert_eq!(find("5-5-2-ca-medium").reduced_cells, medium / 2.0);
    assert_eq!(find("5-1-1-ca-coarse").reduced_cells, coarse / 2.0);
    assert_eq!(find("5-4-3-ca-medium").reduced_cells, medium);
    let mut whole = find("5-5-5-ca-coarse").config.clone();
    whole.symmetry = false;
    assert_eq!(triaxfem::sweep::reduced_cells(&whole, 2028), 2028.0);

    let cases: Vec<&triaxfem::sweep::Case> = study.cases.iter().collect();
    let names = |order: &[&triaxfem::sweep::Case]| order.iter().map(|c| c.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&launch_order(&cases, 1)), names(&cases), "one worker keeps the study's order");
    let order = launch_order(&cases, 2);
    assert_eq!(order.len(), cases.len());
    assert_eq!(order[0].name, "5-4-3-ca-medium");
    assert_eq!(order.last().unwrap().name, "5-5-5-ca-coarse");
    for pair in order.windows(2) {
        assert!(pair[0].reduced_cells >= pair[1].reduced_cells, "{} before {}", pair[0].name, pair[1].name);
        if pair[0].reduced_cells == pair[1].reduced_cells {
            let at = |c: &triaxfem::sweep::Case| study.cases.iter().position(|d| d.name == c.name).unwrap();
            assert!(at(pair[0]) < at(pair[1]), "equal sizes keep the study's order");
        }
    }
}

/// Requirement (the same, through the runner): `run_cases` with two workers hands
/// out the cases in that order. Three short runs on `coarse`: the two larger
/// systems (5:4:3, the whole octant, and 5:5:2, half) start first, and 5:5:5 (a
/// sixth) only when one of them has finished; in the study's order it would start
/// first.
#[test]
fn the_runner_with_two_workers_starts_the_smallest_case_last() {
    let dir = temp_dir("sweep-order");
    let def = StudyDefinition {
        ratios: vec!["5:5:5".into(), "5:5:2".into(), "5:4:3".into()],
        meshes: vec!["coarse".into()],
        max_strain: Some(0.002),
        steps: Some(2),
        vtk: Some("off".into()),
        ..Default::default()
    };
    let study = Study::new(&def, &dir).unwrap();
    let started = std::sync::Mutex::new(Vec::new());
    let tally = triaxfem::sweep::run_cases(&study, &[0, 1, 2], 2, 1, &|| false, &|event| {
        if let triaxfem::sweep::Event::Started { case } = event {
            started.lock().unwrap().push(case.name.clone());
        }
    });
    assert_eq!(tally.completed, 3, "{tally:?}");
    let started = started.into_inner().unwrap();
    assert_eq!(started.len(), 3);
    let mut first_two = started[..2].to_vec();
    first_two.sort();
    assert_eq!(first_two, ["5-4-3-ca-coarse", "5-5-2-ca-coarse"]);
    assert_eq!(started[2], "5-5-5-ca-coarse");
}

fn sweep_csv(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("sweep.csv")).unwrap()
}

/// Requirement (issue 6): a study writes sweep.csv (one row per case) and the
/// overlay plots; a second invocation does no work and says so; a study killed
/// midway and rerun completes with the same results as an uninterrupted run; the
/// emitted Slurm job array, its tasks run one by one as Slurm would, plus `sweep
/// merge` give the same sweep.csv too. A rerun with other contact points
/// (`--contact-points 6`) runs every case again, and so does one with other
/// return-map sub-steps (`--substeps 4`), whose forces they move.
#[test]
fn sweeps_resume_after_a_kill_and_shards_merge_to_the_same_results() {
    let dir = temp_dir("sweep-resume");
    // Uninterrupted.
    let whole = dir.join("whole");
    let whole_s = whole.display().to_string();
    let (code, _, stderr) = triaxfem(&study_args(&whole_s, &[]));
    assert_eq!(code, 0, "{stderr}");
    let reference = sweep_csv(&whole);
    assert_eq!(reference.lines().count(), 5, "{reference}");
    assert!(reference.lines().skip(1).all(|l| l.contains(",complete,dominant strain reached 0.006,")), "{reference}");
    for plot in ["force_strain", "pressure_constraint", "contact_pressure_area", "density_strain"] {
        assert!(whole.join(format!("plots/{plot}.png")).exists());
    }
    // Again: nothing to do.
    let (code, _, stderr) = triaxfem(&study_args(&whole_s, &[]));
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("nothing to run: all 4 cases are already complete"), "{stderr}");
    assert!(!stderr.contains("started"), "{stderr}");
    assert_eq!(sweep_csv(&whole), reference);
    // A case whose history lost its last step, does not read, or is gone is `damaged`,
    // not complete, though its summary says so: `merge` reports the study
    // incomplete, and a rerun runs that case again, to the same results.
    let name = case_dirs(&whole).into_iter().find(|c| c.starts_with("5-")).unwrap();
    let first = whole.join(&name);
    for damage in ["truncate", "garble", "delete"] {
        let history = std::fs::read_to_string(first.join("history.csv")).unwrap();
        match damage {
            "truncate" => {
                let kept: Vec<&str> = history.lines().collect();
                std::fs::write(first.join("history.csv"), kept[..kept.len() - 1].join("\n") + "\n").unwrap();
            }
            "garble" => std::fs::write(first.join("history.csv"), history.clone() + "not,a,step\n").unwrap(),
            _ => std::fs::remove_file(first.join("history.csv")).unwrap(),
        }
        let (code, _, stderr) = triaxfem(&study_args(&whole_s, &["merge"]));
        assert_eq!(code, 3, "{damage}: {stderr}");
        assert!(stderr.contains("1 of 4 cases are not complete"), "{damage}: {stderr}");
        let csv = sweep_csv(&whole);
        let row = csv.lines().find(|l| l.starts_with(&format!("{name},"))).unwrap();
        assert!(row.contains(",damaged,"), "{damage}: {row}");
        let (code, _, stderr) = triaxfem(&study_args(&whole_s, &[]));
        assert_eq!(code, 0, "{damage}: {stderr}");
        assert_eq!(stderr.matches("already complete, skipped").count(), 3, "{damage}: {stderr}");
        assert_eq!(sweep_csv(&whole), reference, "{damage}: the rerun case differs");
    }
    // Other contact points are other inputs: no case counts as complete.
    let (code, _, stderr) = triaxfem(&study_args(&whole_s, &["--contact-points", "6"]));
    assert_eq!(code, 0, "{stderr}");
    assert!(!stderr.contains("already complete"), "three-point cases were taken for six-point ones: {stderr}");
    assert_ne!(sweep_csv(&whole), reference, "six contact points moved no force");
    // So are another flow rule and return-map sub-steps (backward Euler's), and
    // each case's summary records them. Each reaches every case's runs: backward
    // Euler moves each final F_x from the midpoint rule's, and four sub-steps
    // move it from backward Euler's, by more than Newton's tolerances could
    // (measured 8.2e-4 to 1.2e-2 and 5.3e-4 to 7.7e-3 relative; the tolerances move
    // forces by at most 7e-6).
    let final_fx = |csv: &str| -> Vec<(String, f64)> {
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let at = header.iter().position(|h| *h == "final_force_x_N").unwrap();
        csv.lines()
            .skip(1)
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                (v[0].to_string(), v[at].parse().unwrap())
            })
            .collect()
    };
    let mut before = reference.clone();
    for (options, substeps) in
        [(&["--flow", "backward-euler"][..], 1), (&["--flow", "backward-euler", "--substeps", "4"][..], 4)]
    {
        let (code, _, stderr) = triaxfem(&study_args(&whole_s, options));
        assert_eq!(code, 0, "{options:?}: {stderr}");
        assert!(!stderr.contains("already complete"), "{options:?}: earlier cases were taken for these: {stderr}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(first.join("summary.json")).unwrap()).unwrap();
        assert_eq!(summary["inputs"]["substeps"], substeps, "{}", summary["inputs"]);
        assert_eq!(summary["inputs"]["flow"], "backward-euler", "{}", summary["inputs"]);
        let after = sweep_csv(&whole);
        for ((case, now), (same, was)) in final_fx(&after).iter().zip(final_fx(&before)) {
            assert_eq!(case, &same, "the rows of one case side by side");
            let moved = (now - was).abs() / was;
            eprintln!("{options:?} {case}: F_x {now} against {was}, {moved:.1e} relative");
            assert!(moved > 1e-4, "{options:?} {case}: moved F_x by only {moved:.1e} ({now} vs {was})");
        }
        before = after;
    }

    // Killed after the first case finished, then rerun.
    let killed = dir.join("killed");
    let killed_s = killed.display().to_string();
    let mut child = Command::new(env!("CARGO_BIN_EXE_triaxfem"))
        .args(study_args(&killed_s, &["--jobs", "1", "--quiet"]))
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while case_dirs(&killed).iter().filter(|c| killed.join(c).join("summary.json").exists()).count() < 1
        || case_dirs(&killed).len() < 2
    {
        assert!(t0.elapsed().as_secs() < 300, "the study did not start");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("sweep.csv").exists(), "a killed study wrote no sweep.csv");
    let (code, _, stderr) = triaxfem(&study_args(&killed_s, &[]));
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("already complete, skipped"), "the finished case was not rerun: {stderr}");
    assert_eq!(sweep_csv(&killed), reference, "resumed study differs");

    // The Slurm job array: three tasks, run one after the other, then the merge.
    let sharded = dir.join("sharded");
    let sharded_s = sharded.display().to_string();
    let (code, stdout, stderr) = triaxfem(&study_args(&sharded_s, &["--emit", "slurm", "--shards", "3"]));
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("(4 cases in 3 array tasks)"), "{stdout}");
    let script = std::fs::read_to_string(sharded.join("sweep.slurm")).unwrap();
    assert!(script.contains("#SBATCH --array=1-3") && !script.contains("--emit"), "{script}");
    for task in 1..=3 {
        let status = Command::new("bash")
            .arg(sharded.join("sweep.slurm"))
            .env("SLURM_ARRAY_TASK_ID", task.to_string())
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap();
        assert!(status.status.success(), "task {task}: {}", String::from_utf8_lossy(&status.stderr));
        assert!(String::from_utf8_lossy(&status.stderr).contains(&format!("shard {task}/3")));
    }
    assert!(!sharded.join("sweep.csv").exists(), "shards leave the merge to the merge step");
    let (code, _, stderr) = triaxfem(&study_args(&sharded_s, &["merge"]));
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(sweep_csv(&sharded), reference, "merged shards differ from one run");
}
