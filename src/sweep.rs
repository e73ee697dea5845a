//! Studies: the product of ratios × materials × meshes × parameter values, each case
//! an ordinary run directory under the study's output directory, run in parallel,
//! resumable, shardable across a cluster, and summarised in `sweep.csv`.
//!
//! Order of the cases: ratios, then materials, then meshes, then the `set`
//! parameters in the order given (the last varies fastest). `n` shards cover
//! every case exactly once, balanced by the size of each case's reduced system
//! ([`Study::shard`]; when all cases have the same size, shard `i/n` takes the
//! cases whose index `k`, from 0, has `k mod n = i − 1`). Several workers
//! (`--jobs`) start the cases with the largest reduced system first
//! ([`launch_order`]); `sweep.csv` keeps the study's order.
//!
//! A case is complete when its `summary.json` says `completed: true` for the same
//! inputs (thread count aside) and the same mesh file (hash). Anything else — no
//! summary (killed mid-run), an incomplete or failed run, changed inputs — is run
//! again from the start. Since a run writes its summary last, an interrupted study
//! never leaves a case that looks complete.

use crate::packing::{Packing, UnknownPacking};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::config::{fmt_num, InputError, LoadRatio, MaterialParams};
use crate::contact::FaceRule;
use crate::output::plot::{plot_runs, RunData};
use crate::output::read_history;
use crate::output::vtk::VtkOutput;
use crate::output::write_atomic;
use crate::run::{execute, inputs_json, load_mesh, output_error, read_summary, RunConfig, RunError, StepTol};
use crate::solver::loadpath::LoadPath;
use crate::solver::stepper::{Outcome, StepRecord};
use crate::solver::symmetry::load_group;

/// Material parameters a study may vary, as `--set` keys.
pub const PARAMETERS: [&str; 6] = ["young", "nu", "sigma_y0", "k", "n", "radius"];

/// Dominant strains at which `sweep.csv` reports the punch forces.
pub const REPORT_STRAINS: [f64; 3] = [0.05, 0.10, 0.15];

/// A study as the user wrote it (command line or TOML file), not yet checked.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyDefinition {
    /// Ratios `a:b:c`, or `paper3` for the nine of Paper III.
    #[serde(default)]
    pub ratios: Vec<String>,
    /// Material presets (`ca`, `ptfe`, `ca-paper1`) or TOML material files (`*.toml`).
    #[serde(default)]
    pub materials: Vec<String>,
    /// Shipped mesh names or MSH paths.
    #[serde(default)]
    pub meshes: Vec<String>,
    /// Packings `sc`, `bcc`, `fcc` (default: sc).
    #[serde(default)]
    pub packings: Vec<String>,
    /// Parameter values: `key = [v1, v2]` or `key = "lo..hi:count"`; on the command
    /// line `--set key=v1,v2` or `--set key=lo..hi:count`.
    #[serde(default, deserialize_with = "set_table")]
    pub set: Vec<(String, String)>,
    pub until_density: Option<f64>,
    pub max_strain: Option<f64>,
    pub max_force: Option<f64>,
    pub steps: Option<usize>,
    pub max_step: Option<f64>,
    /// Error-controlled steps per case (`RunConfig::step_tol`): a tolerance or
    /// `"off"`; none given: the run's default.
    pub step_tol: Option<StepTol>,
    /// Contact points per curved face, 3 or 6 (`RunConfig::contact_rule`).
    pub contact_points: Option<usize>,
    /// Return-map sub-steps per case, 1 to 64 (`RunConfig::substeps`); none
    /// given: the run's default, 1.
    pub substeps: Option<usize>,
    /// The flow rule of every case, `"backward-euler"` or `"midpoint"`
    /// (`RunConfig::flow`); none given: the run's default, the midpoint rule.
    pub flow: Option<crate::material::FlowRule>,
    #[serde(default)]
    pub unconfined: bool,
    pub vtk: Option<String>,
}

/// `[set]` of a study file: each value a list of numbers or a range string.
fn set_table<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<(String, String)>, D::Error> {
    #[derive(serde::Deserialize)]
    #[serde(untagged)]
    enum Values {
        List(Vec<f64>),
        Text(String),
    }
    let table: std::collections::BTreeMap<String, Values> = serde::Deserialize::deserialize(d)?;
    Ok(table
        .into_iter()
        .map(|(k, v)| {
            let text = match v {
                Values::List(l) => l.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(","),
                Values::Text(t) => t,
            };
            (k, text)
        })
        .collect())
}

/// Why a study cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("study file {path}: {why}")]
    File { path: String, why: String },
    #[error("invalid study entry '{entry}': {why}")]
    Entry { entry: String, why: String },
    #[error("study case {case}: {source}")]
    Case { case: String, source: InputError },
    #[error("{0}")]
    Mesh(#[from] crate::mesh::MeshError),
    #[error("invalid option --shard '{0}': expected i/n with 1 ≤ i ≤ n")]
    Shard(String),
}

impl StudyDefinition {
    /// Read a TOML study file (unknown keys are errors).
    pub fn from_toml(path: &Path) -> Result<Self, StudyError> {
        let fail = |why: String| StudyError::File { path: path.display().to_string(), why };
        let text = std::fs::read_to_string(path).map_err(|e| fail(format!("cannot read: {e}")))?;
        toml::from_str(&text).map_err(|e| fail(crate::config::toml_error(&text, &e)))
    }

    /// Fill what the command line leaves open from `file`: lists given on the
    /// command line replace the file's, options given override it.
    pub fn over(self, file: StudyDefinition) -> StudyDefinition {
        let pick = |a: Vec<String>, b: Vec<String>| if a.is_empty() { b } else { a };
        StudyDefinition {
            ratios: pick(self.ratios, file.ratios),
            materials: pick(self.materials, file.materials),
            meshes: pick(self.meshes, file.meshes),
            packings: pick(self.packings, file.packings),
            set: if self.set.is_empty() { file.set } else { self.set },
            until_density: self.until_density.or(file.until_density),
            max_strain: self.max_strain.or(file.max_strain),
            max_force: self.max_force.or(file.max_force),
            steps: self.steps.or(file.steps),
            max_step: self.max_step.or(file.max_step),
            step_tol: self.step_tol.or(file.step_tol),
            contact_points: self.contact_points.or(file.contact_points),
            substeps: self.substeps.or(file.substeps),
            flow: self.flow.or(file.flow),
            unconfined: self.unconfined || file.unconfined,
            vtk: self.vtk.or(file.vtk),
        }
    }
}

/// The values of one `set` entry: a comma list, or `lo..hi:count` (count ≥ 2
/// evenly spaced values from lo to hi inclusive).
pub fn parse_values(key: &str, text: &str) -> Result<Vec<f64>, StudyError> {
    let entry = format!("set {key}={text}");
    let bad = |why: String| StudyError::Entry { entry: entry.clone(), why };
    if !PARAMETERS.contains(&key) {
        return Err(bad(format!("unknown parameter '{key}' (choose {})", PARAMETERS.join(", "))));
    }
    let number = |s: &str| -> Result<f64, StudyError> {
        let s = s.trim();
        if s.is_empty() {
            return Err(bad("empty value".into()));
        }
        s.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(format!("'{s}' is not a finite number")))
    };
    if text.trim().is_empty() {
        return Err(bad("empty list".into()));
    }
    if let Some((lo, rest)) = text.split_once("..") {
        let (hi, count) = rest.split_once(':').ok_or_else(|| bad("a range is lo..hi:count".into()))?;
        let (lo, hi) = (number(lo)?, number(hi)?);
        let count: usize = count
            .trim()
            .parse()
            .ok()
            .filter(|&c| c >= 2)
            .ok_or_else(|| bad("the count of a range must be ≥ 2".into()))?;
        if lo >= hi {
            return Err(bad("a range needs lo < hi".into()));
        }
        return Ok((0..count).map(|i| lo + (hi - lo) * i as f64 / (count - 1) as f64).collect());
    }
    text.split(',').map(number).collect()
}

/// One case of a study.
#[derive(Debug, Clone)]
pub struct Case {
    /// Directory name under the study's output directory (unique).
    pub name: String,
    pub config: RunConfig,
    /// The `set` values of this case.
    pub params: Vec<(String, f64)>,
    /// Hash of the mesh file (for the completion check).
    pub mesh_hash: String,
    /// The size of the system the run will solve, as cells of the mesh per
    /// mirror permutation ([`reduced_cells`]): parallel workers start the
    /// largest first ([`launch_order`]) and shards balance their totals
    /// ([`Study::shard`]).
    pub reduced_cells: f64,
}

/// How many cells a run of `config` on a mesh of `cells` cells solves for: the
/// mesh's cells divided by the order of the mirror group of its load (a sixth of the
/// octant for 5:5:5, half for 5:5:2, all of it for 5:4:3 or with `--symmetry
/// off`), `solver::symmetry::load_group`. An estimate of the relative cost: it
/// assumes the mesh is symmetric (the shipped meshes are) and ignores how many
/// steps the ratio takes.
pub fn reduced_cells(config: &RunConfig, cells: usize) -> f64 {
    let present = config.ratio.planes_in_use(config.unconfined);
    let order = match config.symmetry {
        true => load_group(&LoadPath::Ratio { fractions: config.ratio.fractions() }, present).len(),
        false => 1,
    };
    cells as f64 / order as f64
}

/// The order in which `jobs` workers take `cases`: one worker keeps the study's
/// order; several take the largest reduced systems first (stable among equals),
/// so that the cheap cases (5:5:5 solves a sixth of the octant) fill in at the end
/// instead of leaving a worker idle while the last large case runs.
pub fn launch_order<'a>(cases: &[&'a Case], jobs: usize) -> Vec<&'a Case> {
    let mut order = cases.to_vec();
    if jobs > 1 {
        order.sort_by(|a, b| b.reduced_cells.total_cmp(&a.reduced_cells));
    }
    order
}

/// A checked study: every case's inputs are valid and every mesh loads.
#[derive(Debug, Clone)]
pub struct Study {
    pub cases: Vec<Case>,
    pub out: PathBuf,
}

impl Study {
    /// Check a definition completely (so nothing fails after the first case
    /// starts) and expand it into cases under `out`.
    pub fn new(def: &StudyDefinition, out: &Path) -> Result<Study, StudyError> {
        let entry = |entry: &str, why: &str| StudyError::Entry { entry: entry.into(), why: why.into() };
        let mut ratios = Vec::new();
        for r in if def.ratios.is_empty() { vec!["paper3".to_string()] } else { def.ratios.clone() } {
            if r.trim() == "paper3" {
                ratios.extend(LoadRatio::paper3());
            } else {
                ratios.push(r.parse().map_err(|e: InputError| entry(&format!("ratio {r}"), &e.to_string()))?);
            }
        }
        let mut materials = Vec::new();
        for m in if def.materials.is_empty() { vec!["ca".to_string()] } else { def.materials.clone() } {
            let params = if m.ends_with(".toml") {
                MaterialParams::from_toml(Path::new(&m))
            } else {
                MaterialParams::preset(&m)
            };
            materials.push(params.map_err(|e| entry(&format!("material {m}"), &e.to_string()))?);
        }
        let mut packings = Vec::new();
        for p in if def.packings.is_empty() { vec!["sc".to_string()] } else { def.packings.clone() } {
            let packing: Packing =
                p.parse().map_err(|e: UnknownPacking| entry(&format!("packing {p}"), &e.to_string()))?;
            if !packings.contains(&packing) {
                packings.push(packing);
            }
        }
        let meshes =
            if def.meshes.is_empty() { vec![crate::mesh::DEFAULT_MESH.to_string()] } else { def.meshes.clone() };
        let mut hashes = Vec::new();
        for m in &meshes {
            let mesh = load_mesh(m, 1.0)?;
            hashes.push((mesh.hash.clone(), mesh.n_cells()));
        }
        let mut sets: Vec<(String, Vec<f64>)> = Vec::new();
        for (key, text) in &def.set {
            if sets.iter().any(|(k, _)| k == key) {
                return Err(entry(&format!("set {key}={text}"), "parameter given twice"));
            }
            sets.push((key.clone(), parse_values(key, text)?));
        }
        let vtk: VtkOutput = match &def.vtk {
            Some(v) => v.parse().map_err(|e: String| entry(&format!("vtk {v}"), &e))?,
            None => VtkOutput::Final,
        };
        // The product of the set values, last key fastest.
        let mut combos: Vec<Vec<(String, f64)>> = vec![Vec::new()];
        for (key, values) in &sets {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    values.iter().map(move |&v| {
                        let mut c = c.clone();
                        c.push((key.clone(), v));
                        c
                    })
                })
                .collect();
        }
        let contact_rule = match def.contact_points {
            None => FaceRule::Three,
            Some(n) => FaceRule::with_points(n).ok_or_else(|| StudyError::Entry {
                entry: format!("contact_points = {n}"),
                why: "3 or 6 contact points per face".into(),
            })?,
        };
        let substeps = def
            .substeps
            .map(|n| {
                crate::run::check_substeps(n).map_err(|_| StudyError::Entry {
                    entry: format!("substeps = {n}"),
                    why: crate::run::SUBSTEPS_RANGE.into(),
                })
            })
            .transpose()?;
        let mut cases: Vec<Case> = Vec::new();
        let (mut taken, mut next_suffix) = (HashSet::new(), HashMap::new());
        for (ratio, &packing) in ratios.iter().flat_map(|r| packings.iter().map(move |p| (r, p))) {
            for material in &materials {
                for (mesh, (hash, cells)) in meshes.iter().zip(&hashes) {
                    for combo in &combos {
                        let mut m = material.clone();
                        for (key, v) in combo {
                            let i = PARAMETERS.iter().position(|p| p == key).expect("checked key");
                            let mut values = [None; 6];
                            values[i] = Some(*v);
                            m.set(values);
                        }
                        let mut name = RunConfig::default_out(ratio, &m.name, mesh, def.unconfined, packing)
                            .file_name()
                            .expect("a name")
                            .to_string_lossy()
                            .into_owned();
                        for (key, v) in combo {
                            name.push_str(&format!("-{key}_{}", fmt_num(*v)));
                        }
                        // The first of base, base-2, base-3, ... not taken. Every suffix
                        // below `next_suffix[base]` is taken already, and a taken name
                        // stays taken, so the search starts there: a study of many cases
                        // with one name (a range finer than the names' digits) is not
                        // quadratic in its size.
                        let base = name.clone();
                        let mut k = next_suffix.get(&base).copied().unwrap_or(2);
                        while taken.contains(&name) {
                            name = format!("{base}-{k}");
                            k += 1;
                        }
                        next_suffix.insert(base, k);
                        taken.insert(name.clone());
                        // What the study leaves open is a run's default.
                        let defaults = RunConfig::new(ratio.clone(), m, mesh, out.join(&name));
                        let config = RunConfig {
                            until_density: def.until_density.or(defaults.until_density),
                            max_strain: def.max_strain,
                            max_force: def.max_force,
                            steps: def.steps.unwrap_or(defaults.steps),
                            max_step: def.max_step.unwrap_or(defaults.max_step),
                            step_tol: def.step_tol.map_or(defaults.step_tol, |t| t.0),
                            unconfined: def.unconfined,
                            vtk,
                            packing,
                            contact_rule,
                            substeps: substeps.unwrap_or(defaults.substeps),
                            flow: def.flow.unwrap_or(defaults.flow),
                            ..defaults
                        };
                        config.validate().map_err(|source| StudyError::Case { case: name.clone(), source })?;
                        let reduced_cells = reduced_cells(&config, *cells);
                        cases.push(Case {
                            name,
                            config,
                            params: combo.clone(),
                            mesh_hash: hash.clone(),
                            reduced_cells,
                        });
                    }
                }
            }
        }
        Ok(Study { cases, out: out.to_path_buf() })
    }

    /// The indices of shard `i` of `n` (1-based `i`), in study order.
    ///
    /// The cases are dealt out largest reduced system first ([`Case::reduced_cells`],
    /// stable among equals), each to the shard with the smallest total so far (the
    /// lower shard on a tie): greedy longest-processing-time scheduling, so a
    /// study over several meshes does not put all the fine-mesh cases into one
    /// shard. Cases of equal size are dealt round in study order, so when every
    /// case has the same size (one mesh, ratios of the same mirror symmetry)
    /// shard `i` holds the indices `k` with `k mod n = i − 1`.
    pub fn shard(&self, shard: Option<(usize, usize)>) -> Vec<usize> {
        let Some((i, n)) = shard else {
            return (0..self.cases.len()).collect();
        };
        let mut order: Vec<usize> = (0..self.cases.len()).collect();
        order.sort_by(|&a, &b| self.cases[b].reduced_cells.total_cmp(&self.cases[a].reduced_cells));
        let mut load = vec![0.0_f64; n];
        let mut mine = Vec::new();
        for k in order {
            let lightest = (0..n).fold(0, |best, s| if load[s] < load[best] { s } else { best });
            load[lightest] += self.cases[k].reduced_cells;
            if lightest == i - 1 {
                mine.push(k);
            }
        }
        mine.sort_unstable();
        mine
    }
}

/// Parse `i/n`.
pub fn parse_shard(s: &str) -> Result<(usize, usize), StudyError> {
    let bad = || StudyError::Shard(s.to_string());
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if i == 0 || n == 0 || i > n {
        return Err(bad());
    }
    Ok((i, n))
}

/// Inputs that must match for a finished case to count (the thread count does not
/// change results).
fn comparable_inputs(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("threads");
        // Runs recorded before packings existed are SC runs.
        o.entry("packing").or_insert_with(|| "sc".into());
        // And before the contact-point option, with three points per face.
        o.entry("contact_rule").or_insert_with(|| "three".into());
    }
    v
}

/// Whether `case` has a finished, complete run with the same inputs and mesh,
/// and its history intact.
pub fn is_complete(case: &Case) -> bool {
    let (summary, history) = on_disk(case);
    status(case, summary.as_ref(), history.as_deref()) == CaseStatus::Complete
}

/// A case's status in `sweep.csv` ([`sweep_csv`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CaseStatus {
    /// Finished at its stop criterion, with the study's inputs and mesh and an
    /// intact history.
    Complete,
    /// Finished without reaching its stop criterion.
    Incomplete,
    /// No summary: never started, killed, or failed before the end.
    NotRun,
    /// A summary, but a history that is missing, unreadable or ends at another
    /// step.
    Damaged,
    /// Finished with other inputs or another mesh.
    Stale,
}

impl CaseStatus {
    /// The text of the `status` column.
    fn as_str(self) -> &'static str {
        match self {
            CaseStatus::Complete => "complete",
            CaseStatus::Incomplete => "incomplete",
            CaseStatus::NotRun => "not run",
            CaseStatus::Damaged => "damaged",
            CaseStatus::Stale => "stale",
        }
    }
}

/// A case's `summary.json` and `history.csv`, each if it reads.
fn on_disk(case: &Case) -> (Option<serde_json::Value>, Option<Vec<StepRecord>>) {
    (read_summary(&case.config.out), read_history(&case.config.out.join("history.csv")).ok())
}

/// The case's status in `sweep.csv` (see [`sweep_csv`]) from what is on disk.
/// A history counts as intact when it reads and ends at the step its summary
/// names (a run that converged no step has no `final` record and an empty
/// history): a summary beside a deleted, truncated or damaged history is not a
/// finished case.
fn status(case: &Case, summary: Option<&serde_json::Value>, history: Option<&[StepRecord]>) -> CaseStatus {
    let Some(summary) = summary else { return CaseStatus::NotRun };
    let last_step = |h: &[StepRecord]| h.last().map_or(0, |r| r.step as u64);
    if history.map(last_step) != Some(summary["final"]["step"].as_u64().unwrap_or(0)) {
        return CaseStatus::Damaged;
    }
    let same_run = summary["mesh"]["fnv1a64"] == case.mesh_hash.as_str()
        && comparable_inputs(summary["inputs"].clone()) == comparable_inputs(inputs_json(&case.config));
    match summary["completed"].as_bool() {
        Some(true) if same_run => CaseStatus::Complete,
        Some(false) => CaseStatus::Incomplete,
        _ => CaseStatus::Stale,
    }
}

/// What happened to a case, for the progress view.
#[derive(Debug)]
pub enum Event<'a> {
    Skipped { case: &'a Case },
    Started { case: &'a Case },
    Finished { case: &'a Case, outcome: &'a Result<Outcome, RunError>, seconds: f64 },
}

/// Counts of a study run.
#[derive(Debug, Clone, Copy, Default)]
pub struct Tally {
    pub skipped: usize,
    pub completed: usize,
    pub incomplete: usize,
    pub failed: usize,
}

/// The workers [`run_cases`] starts for `cases` cases at `jobs` at a time.
pub fn workers(jobs: usize, cases: usize) -> usize {
    jobs.max(1).min(cases.max(1))
}

/// Run the cases `indices` of `study` (skipping complete ones) on `jobs` parallel
/// workers with `threads` assembly threads each. `stop` is polled after every step
/// of every case (Ctrl-C); `on_event` sees each case start and finish (it is called
/// from the worker threads, one at a time).
pub fn run_cases(
    study: &Study,
    indices: &[usize],
    jobs: usize,
    threads: usize,
    stop: &(dyn Fn() -> bool + Sync),
    on_event: &(dyn Fn(Event) + Sync),
) -> Tally {
    let tally = Mutex::new(Tally::default());
    let todo: Vec<&Case> = indices
        .iter()
        .map(|&k| &study.cases[k])
        .filter(|case| {
            let done = is_complete(case);
            if done {
                tally.lock().expect("tally").skipped += 1;
                on_event(Event::Skipped { case });
            }
            !done
        })
        .collect();
    let todo = launch_order(&todo, jobs);
    let next = AtomicUsize::new(0);
    let events = Mutex::new(());
    std::thread::scope(|scope| {
        for _ in 0..workers(jobs, todo.len()) {
            scope.spawn(|| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build();
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    if k >= todo.len() || stop() {
                        break;
                    }
                    let case = todo[k];
                    let mut config = case.config.clone();
                    config.threads = threads.max(1);
                    {
                        let _one = events.lock().expect("events");
                        on_event(Event::Started { case });
                    }
                    let t0 = Instant::now();
                    let run = || execute(&config, |_, _, _| !stop()).map(|r| r.outcome);
                    let outcome = match &pool {
                        Ok(pool) => pool.install(run),
                        Err(_) => run(),
                    };
                    {
                        let mut t = tally.lock().expect("tally");
                        match &outcome {
                            Ok(Outcome::Completed { .. }) => t.completed += 1,
                            Ok(Outcome::Incomplete { .. }) => t.incomplete += 1,
                            Err(_) => t.failed += 1,
                        }
                    }
                    let _one = events.lock().expect("events");
                    on_event(Event::Finished { case, outcome: &outcome, seconds: t0.elapsed().as_secs_f64() });
                }
            });
        }
    });
    tally.into_inner().expect("tally")
}

/// Linear interpolation of the punch forces at dominant strain `e` (None beyond the
/// last converged step).
fn forces_at(history: &[StepRecord], axis: usize, e: f64) -> Option<[f64; 3]> {
    let mut prev = (0.0, [0.0; 3]);
    for r in history {
        let s = r.strain[axis];
        if s >= e - 1e-12 {
            let t = if s > prev.0 { (e - prev.0) / (s - prev.0) } else { 1.0 };
            return Some([0, 1, 2].map(|i| prev.1[i] + t.clamp(0.0, 1.0) * (r.force[i] - prev.1[i])));
        }
        prev = (s, r.force);
    }
    None
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The header of `sweep.csv`.
pub fn sweep_columns() -> Vec<String> {
    let mut c: Vec<String> = ["case", "ratio", "unconfined", "packing", "material", "mesh"].map(String::from).to_vec();
    c.extend(["young_MPa", "nu", "sigma_y0_MPa", "k_MPa", "n", "radius_mm"].map(String::from));
    c.extend(
        [
            "status",
            "stop_reason",
            "load_steps",
            "final_dominant_strain",
            "final_relative_density",
            "final_coordination",
        ]
        .map(String::from),
    );
    c.extend(["final_force_x_N", "final_force_y_N", "final_force_z_N"].map(String::from));
    for e in REPORT_STRAINS {
        for axis in ["x", "y", "z"] {
            c.push(format!("force_{axis}_N_at_{e:.2}"));
        }
    }
    c
}

/// `sweep.csv` of every case of the study, from what is on disk (so merging shards
/// and a single run give the same file). Status: `complete`, `incomplete` (finished
/// without reaching its stop criterion), `not run` (no summary: never started,
/// killed, or failed before the end), `damaged` (a summary, but a history that is
/// missing, unreadable or ends at another step) or `stale` (finished with other
/// inputs).
pub fn sweep_csv(study: &Study) -> String {
    let mut s = sweep_columns().join(",");
    s.push('\n');
    for case in &study.cases {
        let c = &case.config;
        let m = &c.material;
        let mut row = vec![
            case.name.clone(),
            c.ratio.to_string(),
            c.unconfined.to_string(),
            c.packing.to_string(),
            m.name.clone(),
            c.mesh.clone(),
        ];
        row.extend([m.young, m.nu, m.sigma_y0, m.k, m.n, m.radius].map(|v| v.to_string()));
        let (summary, history) = on_disk(case);
        let status = status(case, summary.as_ref(), history.as_deref());
        let history = history.unwrap_or_default();
        let reason = summary.as_ref().and_then(|v| v["stop_reason"].as_str().map(String::from)).unwrap_or_default();
        row.push(status.as_str().into());
        row.push(reason);
        if matches!(status, CaseStatus::Complete | CaseStatus::Incomplete) && !history.is_empty() {
            let last = history.last().expect("non-empty");
            let axis = c.ratio.dominant();
            row.push(history.len().to_string());
            row.push(last.strain[axis].to_string());
            row.push(last.relative_density.to_string());
            row.push(last.coordination.to_string());
            row.extend(last.force.map(|f| f.to_string()));
            for e in REPORT_STRAINS {
                match forces_at(&history, axis, e) {
                    Some(f) => row.extend(f.map(|v| v.to_string())),
                    None => row.extend([String::new(), String::new(), String::new()]),
                }
            }
        } else {
            row.extend(std::iter::repeat_n(String::new(), 7 + 3 * REPORT_STRAINS.len()));
        }
        s.push_str(&row.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(","));
        s.push('\n');
    }
    s
}

/// Write `sweep.csv` and the overlay plots (every case with a history, in study
/// order: Paper III Figures 19–20 for `--ratio paper3`) into the study directory.
pub fn write_results(study: &Study) -> Result<Vec<PathBuf>, RunError> {
    crate::output::make_out_dir(&study.out)?;
    let csv = study.out.join("sweep.csv");
    write_atomic(&csv, sweep_csv(study).as_bytes()).map_err(output_error(&csv))?;
    let runs: Vec<RunData> = study.cases.iter().filter_map(|c| RunData::load(&c.config.out).ok()).collect();
    let mut files = vec![csv];
    if !runs.is_empty() {
        files.extend(plot_runs(&runs, &study.out.join("plots"))?);
    }
    Ok(files)
}

/// A Slurm job-array script running `shards` shards of the study (one task each),
/// and the merge step as a dependent job. `command` is the study's command line
/// without `--emit`, `--shards`, `--shard` and `--jobs` (already shell-quoted).
pub fn slurm_script(command: &str, out: &Path, shards: usize, cpus: usize) -> String {
    let out = shell_quote(&out.display().to_string());
    format!(
        "#!/bin/bash
# triaxfem study as a Slurm job array: {shards} shards, one per array task.
# Submit with:   sbatch {out}/sweep.slurm
# The last task to finish is not special: after the array, run the merge step
#   sbatch --dependency=afterok:<array job id> --wrap '{command} merge'
# (or run it by hand), which writes {out}/sweep.csv and the overlay plots.
#SBATCH --job-name=triaxfem-sweep
#SBATCH --array=1-{shards}
#SBATCH --cpus-per-task={cpus}
#SBATCH --output={out}/slurm-%A_%a.out
set -euo pipefail
{command} --shard \"${{SLURM_ARRAY_TASK_ID}}/{shards}\" --jobs 1 --threads \"${{SLURM_CPUS_PER_TASK:-{cpus}}}\"
"
    )
}

/// Quote a word for a POSIX shell when it needs it.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}
