//! One triaxial run from a validated configuration to a self-describing run
//! directory: mesh → simulation → `history.csv` (after every step), ParaView fields
//! (`fields/`, as `--vtk` asks), plots (`plots/`) and, last, `summary.json`: a
//! directory with a summary is a finished run (complete or not, as it says).

use std::path::{Path, PathBuf};

use crate::config::{fmt_num, InputError, LoadRatio, MaterialParams, PathSpec};
use crate::contact::FaceRule;
use crate::material::{FlowRule, J2Hencky};
use crate::mesh::{Mesh, MeshError, MeshErrorKind};
use crate::output::checkpoint::{self, CheckpointError};
use crate::output::plot::{plot_runs, PlotError, RunData};
use crate::output::vtk::{FieldSeries, VtkOutput};
use crate::output::{history_csv_for, write_atomic, OutputDirError};
use crate::packing::Packing;
use crate::solver::finite::Element;
use crate::solver::linear::{FactorStats, Method};
use crate::solver::loadpath::LoadPath;
use crate::solver::measures::{unloading_summary, Branch};
use crate::solver::stepper::{
    Checkpoint, Counters, Outcome, SetupError, Simulation, SolverSettings, StepRecord, StopCriteria, Timing,
};

/// Everything a run needs, validated.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunConfig {
    pub ratio: LoadRatio,
    pub material: MaterialParams,
    /// A shipped mesh name or a path.
    pub mesh: String,
    pub until_density: Option<f64>,
    pub max_strain: Option<f64>,
    pub max_force: Option<f64>,
    /// Number of load steps the run aims for (the first increment is target / steps).
    pub steps: usize,
    /// The largest load step (dominant strain). The step error is of first order
    /// in it (docs/verification.md, "Step accuracy"): 0.0005 keeps every punch
    /// force within 0.5 % of the step-converged curve on `coarse`.
    #[serde(default = "default_max_step")]
    pub max_step: f64,
    /// Error-controlled steps: the tolerance of the estimated plastic step error
    /// (`SolverSettings::step_tol`; docs/verification.md, "Error-controlled
    /// steps"); [`RunConfig::new`] sets [`DEFAULT_STEP_TOL`]. `None`: steps
    /// grow after easy Newton solves (`--step-tol off`, and every run recorded
    /// before error-controlled steps became the default, whose records lack the
    /// key).
    #[serde(default)]
    pub step_tol: Option<f64>,
    pub out: PathBuf,
    pub unconfined: bool,
    pub threads: usize,
    pub element: Element,
    pub quiet: bool,
    /// ParaView fields: off, final state only, or every N steps.
    pub vtk: VtkOutput,
    /// Write the four figures into `plots/` at the end.
    pub plots: bool,
    /// CG iterations allowed with an earlier factorisation before factorising anew
    /// (0: factorise at every Newton iteration).
    pub krylov_iterations: usize,
    /// Write `checkpoint.bin` every N converged steps (0: only when the run ends
    /// incomplete).
    pub checkpoint_every: usize,
    /// After the stop criterion, retract the punches along the ratio until every
    /// punch force is zero (`--unload`).
    #[serde(default)]
    pub unload: bool,
    /// Follow these punch-strain targets instead of the ratio (`--path FILE`); the
    /// run ends at the last one.
    #[serde(default)]
    pub path: Option<PathSpec>,
    /// Print every Newton iteration to standard error (`--debug-newton`).
    #[serde(default)]
    pub debug_newton: bool,
    /// The factorisation: double-precision Cholesky, or a single-precision one
    /// as the preconditioner of CG (`--factor`; runs recorded before the option
    /// factorised in double precision).
    #[serde(default = "double_precision")]
    pub method: Method,
    /// The lattice the particle sits in (`--packing`): SC is the triaxial tester,
    /// BCC and FCC add their neighbours' planes (`crate::packing`).
    #[serde(default)]
    pub packing: Packing,
    /// Solve the linear system of the mirror-symmetric solution only, when the
    /// ratio has equal entries and the mesh is symmetric (`--symmetry`,
    /// `solver::symmetry`; runs recorded before the option solved the octant
    /// system).
    #[serde(default)]
    pub symmetry: bool,
    /// The contact points of each curved face (`--contact-points`; runs
    /// recorded before the option had three).
    #[serde(default)]
    pub contact_rule: FaceRule,
    /// Sub-steps of the return map where a point flows (`--substeps`; 1, the
    /// default and what runs recorded before the option did: backward Euler
    /// over the whole step; `SolverSettings::substeps`).
    #[serde(default = "one_substep")]
    pub substeps: usize,
    /// The flow rule of a step (`--flow`; runs recorded before the option
    /// integrated by backward Euler; `SolverSettings::flow`).
    #[serde(default)]
    pub flow: FlowRule,
}

/// Why sub-steps are refused with the midpoint rule, the same words for the
/// run's option and a study's entry.
pub const MIDPOINT_SUBSTEPS: &str =
    "sub-steps integrate backward Euler's flow: add --flow backward-euler (the midpoint rule, the default, takes the whole step)";

fn one_substep() -> usize {
    1
}

/// The most return-map sub-steps a run takes (`--substeps`).
pub const MAX_SUBSTEPS: usize = 64;
// `SUBSTEPS_RANGE` names the bound.
const _: () = assert!(MAX_SUBSTEPS == 64);

/// Why a sub-step count is refused, the same words for the run's option and a
/// study's entry.
pub const SUBSTEPS_RANGE: &str = "must be in 1..=64 (1: backward Euler over the whole step)";

/// `n` if it is a valid `--substeps` (1 to [`MAX_SUBSTEPS`]), else the
/// option's one-line error.
pub fn check_substeps(n: usize) -> Result<usize, InputError> {
    match n {
        1..=MAX_SUBSTEPS => Ok(n),
        _ => Err(InputError::Option { name: "substeps", value: n.to_string(), why: SUBSTEPS_RANGE }),
    }
}

fn double_precision() -> Method {
    Method::Cholesky
}

/// The step tolerance of a run unless told otherwise (`--step-tol`). With the
/// default flow rule, [`DEFAULT_FLOW`], it keeps every punch force within
/// 0.35 % of the step-converged curve on the studied cases in fewer steps than
/// backward Euler took at 0.03, where it was 1.2–1.5 % off
/// (docs/verification.md, "The midpoint flow rule by default").
pub const DEFAULT_STEP_TOL: f64 = 0.045;

/// The flow rule of a run unless told otherwise (`--flow`): the midpoint rule,
/// whose step error is of second order. [`SolverSettings::default`] keeps
/// backward Euler, the rule of the FEniCSx references and of every run
/// recorded before the option.
pub const DEFAULT_FLOW: FlowRule = FlowRule::Midpoint;

/// The most CG iterations a Newton correction may take with an earlier factor
/// (`--krylov-iterations`) before it is factorised anew.
pub const MAX_KRYLOV_ITERATIONS: usize = 1000;

/// `--step-tol`: a tolerance of error-controlled steps, or `off` for steps
/// that grow after easy Newton solves and halve after failures. Whether a
/// number is in range is [`RunConfig::validate`]'s to say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTol(pub Option<f64>);

impl StepTol {
    /// A run's default, [`DEFAULT_STEP_TOL`].
    pub const DEFAULT: StepTol = StepTol(Some(DEFAULT_STEP_TOL));
}

impl std::str::FromStr for StepTol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "off" => Ok(StepTol(None)),
            t => t
                .parse::<f64>()
                .map(|v| StepTol(Some(v)))
                .map_err(|_| "expected a tolerance in (0, 1] or off".to_string()),
        }
    }
}

impl std::fmt::Display for StepTol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Some(v) => write!(f, "{v}"),
            None => f.write_str("off"),
        }
    }
}

/// In a study file: a number, or the string `"off"`.
impl<'de> serde::Deserialize<'de> for StepTol {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(serde::Deserialize)]
        #[serde(untagged)]
        enum Value {
            Number(f64),
            Text(String),
        }
        match Value::deserialize(d)? {
            Value::Number(v) => Ok(StepTol(Some(v))),
            Value::Text(t) => t.parse().map_err(|e| serde::de::Error::custom(format!("step_tol '{t}': {e}"))),
        }
    }
}

/// The default largest load step (dominant strain), [`SolverSettings::default`]'s.
fn default_max_step() -> f64 {
    SolverSettings::default().max_step
}

impl RunConfig {
    /// A run of `ratio` on `mesh` into `out` with the documented defaults: to
    /// D = 0.95, 40 steps aimed for, error-controlled steps of [`DEFAULT_STEP_TOL`],
    /// confined, one assembly thread, mean-dilatation element, final fields, plots,
    /// no periodic checkpoints, factorisation reuse as in
    /// [`SolverSettings::default`]. Callers override fields with `..`.
    pub fn new(ratio: LoadRatio, material: MaterialParams, mesh: &str, out: PathBuf) -> Self {
        RunConfig {
            ratio,
            material,
            mesh: mesh.to_string(),
            until_density: Some(0.95),
            max_strain: None,
            max_force: None,
            steps: 40,
            max_step: default_max_step(),
            step_tol: StepTol::DEFAULT.0,
            out,
            unconfined: false,
            threads: 1,
            element: Element::MeanDilatation,
            quiet: true,
            vtk: VtkOutput::Final,
            plots: true,
            checkpoint_every: 0,
            krylov_iterations: SolverSettings::default().krylov_max_iterations,
            unload: false,
            path: None,
            debug_newton: false,
            method: SolverSettings::default().method,
            packing: Packing::Sc,
            symmetry: SolverSettings::default().symmetry,
            contact_rule: FaceRule::Three,
            substeps: SolverSettings::default().substeps,
            flow: DEFAULT_FLOW,
        }
    }

    /// The solver settings of this run: its options on top of
    /// [`SolverSettings::default`], with [`SolverSettings::error_controlled`]
    /// where its steps are. What [`execute`] runs, and what a test of a run's
    /// defaults takes from [`RunConfig::new`].
    pub fn solver_settings(&self) -> SolverSettings {
        let settings = SolverSettings {
            element: self.element,
            threads: self.threads,
            krylov_max_iterations: self.krylov_iterations,
            max_step: self.max_step,
            debug_newton: self.debug_newton,
            method: self.method,
            symmetry: self.symmetry,
            fresh_factor_every: self.checkpoint_every,
            contact_rule: self.contact_rule,
            substeps: self.substeps,
            flow: self.flow,
            ..Default::default()
        };
        match self.step_tol {
            Some(tol) => settings.error_controlled(tol),
            None => settings,
        }
    }

    /// The default run directory: `results/<ratio>-<material>-<mesh>/`, with
    /// `-unconfined` or the packing (`-bcc`, `-fcc`) after the ratio.
    pub fn default_out(ratio: &LoadRatio, material: &str, mesh: &str, unconfined: bool, packing: Packing) -> PathBuf {
        let mesh_name = Path::new(mesh).file_stem().and_then(|s| s.to_str()).unwrap_or("mesh");
        let suffix = if unconfined { "-unconfined" } else { "" };
        let lattice = if packing == Packing::Sc { String::new() } else { format!("-{packing}") };
        PathBuf::from("results").join(format!("{}{suffix}{lattice}-{material}-{mesh_name}", ratio.label()))
    }

    /// Range checks of the numeric options.
    pub fn validate(&self) -> Result<(), InputError> {
        self.material.validate()?;
        if let Some(d) = self.until_density {
            let d0 = self.packing.initial_density();
            if !(d > d0 && d < 1.5) {
                return Err(InputError::Option {
                    name: "until-density",
                    value: fmt_num(d),
                    why: match self.packing {
                        Packing::Sc => "must be above the initial density π/6 ≈ 0.524 and below 1.5",
                        Packing::Bcc => "must be above the initial density of BCC, π√3/8 ≈ 0.680, and below 1.5",
                        Packing::Fcc => "must be above the initial density of FCC, π/(3√2) ≈ 0.740, and below 1.5",
                    },
                });
            }
        }
        if self.packing != Packing::Sc && self.unconfined {
            return Err(InputError::Option {
                name: "unconfined",
                value: format!("with --packing {}", self.packing),
                why: "a packing has no punches to remove; --unconfined goes with the SC cell",
            });
        }
        if let Some(e) = self.max_strain {
            if !(e > 0.0 && e < 1.0) {
                return Err(InputError::Option { name: "max-strain", value: fmt_num(e), why: "must be in (0, 1)" });
            }
        }
        if let Some(f) = self.max_force {
            if !(f > 0.0 && f.is_finite()) {
                return Err(InputError::Option { name: "max-force", value: fmt_num(f), why: "must be > 0 N" });
            }
        }
        if self.steps == 0 || self.steps > 100_000 {
            return Err(InputError::Option {
                name: "steps",
                value: self.steps.to_string(),
                why: "must be in 1..=100000",
            });
        }
        // A CG iteration costs 1/15 (`medium`) to 1/27 (`paper`) of a
        // factorisation; a correction that has not converged in a thousand is
        // cheaper factorised, and a larger limit can only stall a run.
        if self.krylov_iterations > MAX_KRYLOV_ITERATIONS {
            return Err(InputError::Option {
                name: "krylov-iterations",
                value: self.krylov_iterations.to_string(),
                why: "must be at most 1000 (a CG iteration costs 1/15 to 1/27 of a factorisation)",
            });
        }
        // The lower end is the smallest step before a run gives up
        // (`SolverSettings::min_step`).
        if !(self.max_step >= 1e-6 && self.max_step <= 0.1) {
            return Err(InputError::Option {
                name: "max-step",
                value: fmt_num(self.max_step),
                why: "must be in [1e-6, 0.1] (dominant strain)",
            });
        }
        check_substeps(self.substeps)?;
        if self.flow == FlowRule::Midpoint && self.substeps > 1 {
            return Err(InputError::Option {
                name: "substeps",
                value: self.substeps.to_string(),
                why: MIDPOINT_SUBSTEPS,
            });
        }
        if let Some(tol) = self.step_tol {
            if !(tol > 0.0 && tol <= 1.0) {
                return Err(InputError::Option {
                    name: "step-tol",
                    value: fmt_num(tol),
                    why: "must be in (0, 1] (relative error of a step's plastic increment)",
                });
            }
        }
        if let Some(path) = &self.path {
            path.validate()?;
            if self.unload {
                return Err(InputError::Option {
                    name: "unload",
                    value: "with --path".into(),
                    why: "a --path lists its own unloading targets; --unload goes with --ratio",
                });
            }
        }
        if self.until_density.is_none() && self.max_strain.is_none() && self.max_force.is_none() {
            return Err(InputError::Option {
                name: "until-density",
                value: "none".into(),
                why: "give at least one stop criterion",
            });
        }
        Ok(())
    }
}

/// Why a run could not start or could not write its results.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error(transparent)]
    Output(#[from] OutputDirError),
    /// Writing results failed after the run had started (the directory was
    /// writable when it began).
    #[error("writing results to {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("checkpoint {}: {why}", path.display())]
    Resume { path: PathBuf, why: String },
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub outcome: Outcome,
    pub history: Vec<StepRecord>,
    pub out: PathBuf,
    pub timing: Timing,
    pub counters: Counters,
    pub factor: FactorStats,
    /// How many axis permutations the linear solve was reduced by (1: the octant
    /// system; 2 for 5:5:c, 6 for 5:5:5, `solver::symmetry`).
    pub symmetry_group: usize,
}

pub fn load_mesh(spec: &str, radius: f64) -> Result<Mesh, MeshError> {
    match Mesh::shipped(spec, radius) {
        Some(r) => r,
        // A misspelt name (no directory, no extension) says so, rather than
        // only "no such file".
        None if !spec.contains(['/', '.']) && !Path::new(spec).exists() => {
            Err(MeshError { path: spec.into(), kind: MeshErrorKind::UnknownName })
        }
        None => Mesh::load(Path::new(spec), radius),
    }
}

pub(crate) fn output_error(path: &Path) -> impl Fn(std::io::Error) -> RunError + '_ {
    move |source| OutputDirError::at(path)(source).into()
}

fn write_error(path: &Path) -> impl Fn(std::io::Error) -> RunError + '_ {
    move |source| RunError::Write { path: path.to_path_buf(), source }
}

/// Prepare the output directory and prove it writable before any work is done.
/// A resumed run keeps its field snapshots.
pub fn prepare_out(out: &Path, resuming: bool) -> Result<(), RunError> {
    crate::output::make_out_dir(out)?;
    let probe = out.join(".triaxfem-write-test");
    std::fs::write(&probe, b"").map_err(output_error(out))?;
    std::fs::remove_file(&probe).map_err(output_error(out))?;
    // A stale summary from an earlier run must not pass for this one's, nor stale
    // fields for its snapshots.
    for stale in ["summary.json", "fields.pvd"] {
        remove_if_present(&out.join(stale)).map_err(output_error(out))?;
    }
    if resuming {
        return Ok(());
    }
    if let Ok(entries) = std::fs::read_dir(out.join("fields")) {
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.ends_with(".vtu") && (name.starts_with("volume_") || name.starts_with("surface_")) {
                remove_if_present(&entry.path()).map_err(output_error(out))?;
            }
        }
    }
    Ok(())
}

fn remove_if_present(path: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Run one case. `on_step` is called after every converged step with the
/// simulation, the step's record and the fraction of the run done (by dominant
/// strain towards the stop target), for progress; it may return `false` to stop.
pub fn execute(
    config: &RunConfig,
    on_step: impl FnMut(&Simulation, &StepRecord, f64) -> bool,
) -> Result<RunResult, RunError> {
    execute_from(config, None, on_step)
}

/// The checkpoint of the run in `dir` and the configuration it was run with
/// (its output directory set to `dir`).
///
/// A complete run keeps no checkpoint; asking to resume it says so instead of
/// reporting the missing file.
pub fn resume_point(dir: &Path) -> Result<(RunConfig, Checkpoint), RunError> {
    let path = dir.join("checkpoint.bin");
    let bad = |why: String| RunError::Resume { path: path.clone(), why };
    if !path.exists() && read_summary(dir).is_some_and(|summary| summary["completed"] == true) {
        return Err(bad("absent: the run is complete (summary.json), nothing to resume".into()));
    }
    let (header, state) = checkpoint::read::<J2Hencky>(&path)?;
    let mut config: RunConfig =
        serde_json::from_value(header["config"].clone()).map_err(|e| bad(format!("header: {e}")))?;
    config.out = dir.to_path_buf();
    let mesh = load_mesh(&config.mesh, config.material.radius)?;
    if header["mesh_fnv1a64"] != mesh.hash.as_str() {
        return Err(bad(format!("mesh {} has changed since the checkpoint", config.mesh)));
    }
    Ok((config, state))
}

/// The `summary.json` of the run in `dir`, if there is a readable one.
pub fn read_summary(dir: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).ok()?).ok()
}

/// [`execute`], continuing from `resume` when given (see [`resume_point`]).
pub fn execute_from(
    config: &RunConfig,
    resume: Option<Checkpoint>,
    mut on_step: impl FnMut(&Simulation, &StepRecord, f64) -> bool,
) -> Result<RunResult, RunError> {
    config.validate()?;
    prepare_out(&config.out, resume.is_some())?;
    let mesh = load_mesh(&config.mesh, config.material.radius)?;
    let settings = config.solver_settings();
    let mut sim = match &config.path {
        None => Simulation::new(&mesh, config.material.model(), config.ratio.clone(), config.unconfined, settings)?,
        Some(spec) => {
            let path = LoadPath::polyline(&spec.targets, mesh.radius)
                .map_err(|e| InputError::PathFile { path: spec.file.clone(), why: e.to_string() })?;
            // An unconfined path run drops the planes that never move.
            let moves = |i: usize| spec.targets.iter().any(|t| t[i] > 0.0);
            let present = [0, 1, 2].map(|i| !config.unconfined || moves(i));
            Simulation::with_path(&mesh, config.material.model(), path, present, settings)?
        }
    }
    .in_packing(config.packing);
    let resuming = resume.is_some();
    if let Some(state) = resume {
        sim.restore(state).map_err(|why| RunError::Resume { path: config.out.join("checkpoint.bin"), why })?;
    }
    let checkpoint_path = config.out.join("checkpoint.bin");
    let header = serde_json::json!({ "config": config, "mesh_fnv1a64": mesh.hash });
    let stop = StopCriteria {
        relative_density: config.until_density,
        dominant_strain: config.max_strain,
        force: config.max_force,
        max_steps: 100 * config.steps,
        then_unload: config.unload,
    };
    let (target, _) = sim.target_strain(&stop);
    let out = &config.out;
    let history_path = out.join("history.csv");
    let mut fields = match config.vtk {
        VtkOutput::Off => None,
        _ if resuming => Some(FieldSeries::resume(out, &sim.history, sim.radius()).map_err(output_error(out))?),
        _ => Some(FieldSeries::new(out).map_err(output_error(out))?),
    };
    let mut write_err: Option<std::io::Error> = None;
    let outcome = sim.run(&stop, target / config.steps as f64, |sim: &Simulation, rec: &StepRecord| {
        let written = write_atomic(&history_path, history_csv_for(&sim.history, config.packing).as_bytes()).and_then(
            |_| match (&mut fields, config.vtk) {
                (Some(series), VtkOutput::Every(n)) if rec.step.is_multiple_of(n) => series.write(sim, rec.step),
                _ => Ok(()),
            },
        );
        let written = written.and_then(|_| match config.checkpoint_every {
            n if n > 0 && rec.step.is_multiple_of(n) => {
                write_atomic(&checkpoint_path, &checkpoint::encode::<J2Hencky>(&header, &sim.checkpoint()))
            }
            _ => Ok(()),
        });
        if let Err(e) = written {
            write_err = Some(e);
            return false;
        }
        on_step(sim, rec, progress_fraction(sim, rec, target, config.unload))
    });
    if let Some(e) = write_err {
        return Err(write_error(out)(e));
    }
    write_atomic(&history_path, history_csv_for(&sim.history, config.packing).as_bytes()).map_err(write_error(out))?;
    // An incomplete run (interrupted, or stopped by a numerical failure) can be
    // resumed from its last converged step; a complete one needs no checkpoint.
    match &outcome {
        Outcome::Incomplete { .. } if !sim.history.is_empty() => {
            write_atomic(&checkpoint_path, &checkpoint::encode::<J2Hencky>(&header, &sim.checkpoint()))
                .map_err(write_error(out))?
        }
        Outcome::Completed { .. } => remove_if_present(&checkpoint_path).map_err(write_error(out))?,
        _ => {}
    }
    if let (Some(series), Some(last)) = (&mut fields, sim.history.last()) {
        if series.last_step != Some(last.step) {
            series.write(&sim, last.step).map_err(write_error(out))?;
        }
    }
    if config.plots && !sim.history.is_empty() {
        let run = RunData {
            label: out.file_name().map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned()),
            history: sim.history.clone(),
            fractions: config.ratio.fractions(),
            radius: Some(config.material.radius),
            sigma_y0: Some(config.material.sigma_y0),
            packing: config.packing,
        };
        plot_runs(&[run], &out.join("plots"))?;
    }
    let summary = summary_json(config, &mesh, &sim, &outcome);
    write_atomic(&out.join("summary.json"), summary.as_bytes()).map_err(write_error(out))?;
    Ok(RunResult {
        outcome,
        history: sim.history.clone(),
        out: out.clone(),
        timing: sim.timing,
        counters: sim.counters,
        factor: sim.factor_stats(),
        symmetry_group: sim.symmetry_group().len(),
    })
}

/// The fraction of the run done at record `rec`: the load parameter over the
/// loading leg's target, the loading and unloading legs counting half each with
/// `--unload`.
fn progress_fraction(sim: &Simulation, rec: &StepRecord, target: f64, unload: bool) -> f64 {
    let loaded = (sim.state.path_parameter / sim.radius() / target).clamp(0.0, 1.0);
    match (unload, rec.branch) {
        (false, _) => loaded,
        (true, Branch::Loading) => 0.5 * loaded,
        (true, Branch::Unloading) => 1.0 - 0.5 * loaded,
    }
}

/// The resolved inputs of a run, as `summary.json` records them.
pub fn inputs_json(config: &RunConfig) -> serde_json::Value {
    serde_json::json!({
        "ratio": config.ratio.to_string(),
        "ratio_fractions": config.ratio.fractions(),
        "material": config.material,
        "mesh": config.mesh,
        "unconfined": config.unconfined,
        "until_density": config.until_density,
        "max_strain": config.max_strain,
        "max_force_N": config.max_force,
        "steps": config.steps,
        "max_step": config.max_step,
        "step_tol": config.step_tol,
        "factor": config.method,
        "threads": config.threads,
        "element": config.element,
        "vtk": config.vtk,
        "krylov_iterations": config.krylov_iterations,
        "unload": config.unload,
        "path": config.path,
        "packing": config.packing,
        "symmetry": config.symmetry,
        "contact_rule": config.contact_rule,
        "substeps": config.substeps,
        "flow": config.flow,
    })
}

fn summary_json(config: &RunConfig, mesh: &Mesh, sim: &Simulation, outcome: &Outcome) -> String {
    let (completed, reason) = match outcome {
        Outcome::Completed { reason } => (true, reason.clone()),
        Outcome::Incomplete { reason } => (false, reason.clone()),
    };
    let value = serde_json::json!({
        "triaxfem_version": env!("CARGO_PKG_VERSION"),
        "completed": completed,
        "stop_reason": reason,
        "inputs": inputs_json(config),
        "mesh": {
            "source": mesh.source.display().to_string(),
            "kind": mesh.kind.name(),
            "nodes": mesh.n_nodes(),
            "cells": mesh.n_cells(),
            "dofs": 3 * mesh.n_nodes(),
            "fnv1a64": mesh.hash,
        },
        "solver": sim.settings,
        "linear_system": {
            "dofs": sim.factor_stats().dofs,
            "mirror_permutations": sim.symmetry_group(),
        },
        "definitions": definitions_json(config.packing),
        "packing": packing_json(config.packing),
        "final": sim.history.last(),
        "unloading": unloading_summary(&sim.history, sim.first_contact_strains()),
        "counters": sim.counters,
        "failed_attempts": sim.failed_attempts,
        "timing": sim.timing,
        "element_kernel": sim.element_kernel(),
    });
    serde_json::to_string_pretty(&value).expect("serialisable") + "\n"
}

/// What `summary.json` says of the packing: its initial density and, per plane
/// slot, the neighbour shell, the lattice vector (units of R), the contacts of the
/// whole particle and the octant's share of one (the history's `contact_*_<slot>`
/// columns are per contact).
fn packing_json(packing: Packing) -> serde_json::Value {
    let planes: Vec<_> = packing
        .neighbours()
        .iter()
        .map(|nb| {
            serde_json::json!({
                "slot": crate::contact::SLOT_NAMES[nb.slot],
                "shell": nb.shell,
                "lattice_vector_R": nb.lattice,
                "contacts": nb.contacts,
                "octant_share": nb.octant_share,
            })
        })
        .collect();
    serde_json::json!({
        "lattice": packing,
        "initial_density": packing.initial_density(),
        "cell_volume_per_particle_R3": 8.0 * packing.cell_factor(),
        "planes": planes,
    })
}

/// What `summary.json` says its numbers mean (the packing's cell where it matters).
fn definitions_json(packing: Packing) -> serde_json::Value {
    if packing == Packing::Sc {
        serde_json::json!({
            "volumetric_constraint": "Phi = (V0 - Vc) / (V0 - Vf) with V0 = 8 R^3 and Vf = Vp = (4/3) pi R^3 (initial particle volume), so Phi = 1 at full density",
            "whole_particle": "forces and areas = 4 x octant values; particle volume = 8 x octant",
        })
    } else {
        serde_json::json!({
            "volumetric_constraint": "Phi = (V0 - Vc) / (V0 - Vf) with V0 the lattice's initial cell volume per particle (packing.cell_volume_per_particle_R3 R^3) and Vf = Vp = (4/3) pi R^3, so Phi = 1 at full density",
            "whole_particle": "force_i = 4 x the octant's plane forces resolved on axis i (the force across the particle's mid-plane, = the symmetry-plane reaction); area_i and mean_pressure_i belong to the <100> plane normal to i; contact_*_<slot> are one whole contact (octant value / packing.planes[].octant_share); particle volume = 8 x octant",
            "nominal_pressure": "the cell's mean stress sigma_ii = sum over the particle's contacts of F_c h_c n_ci^2 / V_cell (Love-Weber)",
            "relative_density": "Vp / V_cell with V_cell the lattice's cell volume per particle",
        })
    }
}
