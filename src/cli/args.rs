//! The flags of every command (clap derive). Turning them into validated
//! configurations is each command's first step (`cli::commands`).

use clap::{Parser, Subcommand};

use triaxfem::config::MaterialParams;

#[derive(Parser)]
#[command(
    name = "triaxfem",
    version,
    about = "Finite-element model of one elastic-plastic particle in a triaxial cell (units: mm, N, MPa)",
    args_conflicts_with_subcommands = true,
    allow_negative_numbers = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// Loading ratio a:b:c of the x:y:z punch rates (non-negative, at least one
    /// positive, decimals allowed), e.g. 5:5:2. Punch i moves u_i = (r_i/r_max) u_dom.
    #[arg(long, allow_hyphen_values = true)]
    pub ratio: Option<String>,
    #[command(flatten)]
    pub material: MaterialArgs,
    /// Mesh: coarse | medium | paper | graded | graded-small (shipped, embedded) or a path to
    /// a MSH 4.1 file of the unit octant.
    #[arg(long, default_value = triaxfem::mesh::DEFAULT_MESH)]
    pub mesh: String,
    /// Stop when the relative density D = V_p / V_c reaches this value.
    #[arg(long, default_value_t = 0.95)]
    pub until_density: f64,
    /// Stop when the dominant engineering strain u_dom / R reaches this value.
    #[arg(long)]
    pub max_strain: Option<f64>,
    /// Stop when any whole-particle punch force reaches this value (N).
    #[arg(long)]
    pub max_force: Option<f64>,
    /// Number of load steps aimed for: the first step is the stop target over
    /// this; later steps follow --step-tol (a failed step is halved).
    #[arg(long, default_value_t = 40)]
    pub steps: usize,
    /// The largest load step (dominant strain). The step error is of first order
    /// in the step: with `--step-tol off` the default (0.01) leaves forces up to
    /// 3.8 % below the step-converged curve on `coarse`, 0.0005 within 0.5 %
    /// (docs/verification.md).
    #[arg(long, allow_negative_numbers = true, default_value_t = triaxfem::solver::stepper::SolverSettings::default().max_step)]
    pub max_step: f64,
    /// Output directory (default results/<ratio>-<material>-<mesh>/).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// Remove the punches whose ratio entry is zero (e.g. 0:0:1 is uniaxial
    /// unconfined compression); without it a zero entry holds that punch still.
    #[arg(long)]
    pub unconfined: bool,
    /// Element technology: mean-dilatation (locking-free, default) or standard.
    #[arg(long, value_enum, default_value = "mean-dilatation")]
    pub element: ElementArg,
    /// ParaView fields in DIR/fields/ (VTU + fields.pvd): every=N (every N-th
    /// step and the last), final, or off.
    #[arg(long, default_value = "final")]
    pub vtk: String,
    /// No progress output (errors only).
    #[arg(long)]
    pub quiet: bool,
    /// Write DIR/checkpoint.bin every N converged steps (0: only when the run
    /// ends incomplete); `--resume DIR` continues from it.
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: usize,
    /// Continue the interrupted run in DIR from its checkpoint.bin (its inputs are
    /// taken from the checkpoint; --threads and --quiet still apply).
    #[arg(long, conflicts_with = "ratio")]
    pub resume: Option<std::path::PathBuf>,
    /// After the stop criterion, retract the punches along the same ratio until
    /// every punch force is zero; the history records the unloading branch and
    /// summary.json the residual strain and elastic recovery per axis.
    #[arg(long)]
    pub unload: bool,
    /// Follow the punch-strain targets of a TOML file (`targets = [[ex, ey, ez], …]`,
    /// from zero, in order: load, unload, reload, change of ratio) instead of a
    /// fixed ratio; the run ends at the last target. --ratio then only names the
    /// run and is optional.
    #[arg(long)]
    pub path: Option<std::path::PathBuf>,
    /// Print every Newton iteration (residual ratio, correction, contact set),
    /// each step's plastic step error and each failed attempt's cause to
    /// standard error.
    #[arg(long)]
    pub debug_newton: bool,
    /// Mirror symmetry beyond the octant: with `on`, a ratio with equal entries
    /// (5:5:2, 5:1:1: half the unknowns; 5:5:5: a sixth) on a mesh that maps onto
    /// itself when those axes are swapped solves the linear system of the
    /// symmetric solution only; outputs stay those of the octant. Ignored where
    /// there is no such symmetry.
    #[arg(long, value_enum, default_value = "on")]
    pub symmetry: SymmetryArg,
    /// The lattice the particle sits in: sc (six neighbours on the axes: the
    /// triaxial tester), bcc (8 nearest along <111>, 6 second along <100>) or fcc
    /// (12 nearest along <110>, 6 second along <100>). The cell deforms with the
    /// strains of --ratio; each neighbour is a rigid plane on the bisector.
    #[arg(long, default_value = "sc")]
    pub packing: String,
    /// Contact points per curved face: 3 (the degree-2 rule, default; the rule
    /// of the FEniCSx references) or 6 (the degree-4 rule: the patch edge
    /// advances in smaller jumps and the forces early in a run are mostly closer
    /// to a finer mesh's, but the contact area counted from the pressed points
    /// comes out lower; docs/verification.md, "Mesh accuracy").
    #[arg(long, value_enum, default_value = "3")]
    pub contact_points: ContactPointsArg,
    /// The solver options, shared with `triaxfem bench`.
    #[command(flatten)]
    pub solver: SolverArgs,
}

#[derive(clap::Args, Debug)]
pub struct MaterialArgs {
    /// Material preset: ca (cellulose acetate), ptfe, ca-paper1 (docs/theory.md §9).
    #[arg(long, default_value = "ca")]
    pub material: String,
    /// TOML material file (keys: name, base, young, nu, sigma_y0, k, n, radius);
    /// replaces --material, the overrides below still apply.
    #[arg(long)]
    pub material_file: Option<std::path::PathBuf>,
    /// Young's modulus E (MPa), overrides the preset.
    #[arg(long)]
    pub young: Option<f64>,
    /// Poisson's ratio ν, overrides the preset.
    #[arg(long)]
    pub nu: Option<f64>,
    /// Initial yield stress σ_y0 (MPa), overrides the preset.
    #[arg(long)]
    sigma_y0: Option<f64>,
    /// Ludwik hardening coefficient k (MPa): σ_y = σ_y0 + k ε̄p^n.
    #[arg(long)]
    pub k: Option<f64>,
    /// Ludwik hardening exponent n.
    #[arg(long)]
    pub n: Option<f64>,
    /// Particle radius R (mm), overrides the preset.
    #[arg(long)]
    pub radius: Option<f64>,
}

impl MaterialArgs {
    pub fn resolve(&self) -> Result<MaterialParams, String> {
        let mut m = match &self.material_file {
            Some(path) => MaterialParams::from_toml(path).map_err(|e| e.to_string())?,
            None => MaterialParams::preset(&self.material).map_err(|e| e.to_string())?,
        };
        m.set([self.young, self.nu, self.sigma_y0, self.k, self.n, self.radius]);
        m.validate().map_err(|e| e.to_string())?;
        Ok(m)
    }
}

/// The solver options of a run, which `triaxfem bench` takes too: one
/// definition, so that both parse and check them alike.
#[derive(clap::Args, Debug, Clone)]
pub struct SolverArgs {
    /// Error-controlled steps: size each step so that the estimated error of the
    /// plastic flow's backward-Euler update, relative to the step's plastic
    /// increment, is this value (still at most --max-step). The default, 0.045,
    /// keeps every punch force within 0.35 % of the step-converged curve with the
    /// default --flow midpoint (coarse 5:5:5, 5:5:2, 5:1:1; medium 5:5:2);
    /// backward Euler at 0.03 is 1.2–1.5 % off, at 0.008 0.39 %; `off`: steps
    /// grow after easy Newton solves and halve after failures (docs/verification.md,
    /// "Error-controlled steps", "The midpoint flow rule by default")
    #[arg(long, allow_negative_numbers = true, default_value_t = triaxfem::run::StepTol::DEFAULT)]
    pub step_tol: triaxfem::run::StepTol,
    /// Threads for assembly, CG and the factorisation, 1 to 256 (default: all
    /// cores); results do not depend on it.
    #[arg(long, value_parser = thread_count)]
    pub threads: Option<usize>,
    /// CG iterations allowed on a Newton correction with the last factorisation as
    /// preconditioner before factorising anew, tried once the residual is below
    /// 1e-2 of the contact force and at most four contacts switched since that
    /// factorisation, which may be of an earlier step (with `--step-tol off`: of
    /// the same step and contact set only). 0: factorise every iteration; at most 1000. Forces
    /// move within the Newton tolerances: 8e-8 relative against 0 (coarse 5:5:2),
    /// ~1e-10 with `--step-tol off`.
    #[arg(long, default_value_t = triaxfem::solver::stepper::SolverSettings::default().krylov_max_iterations)]
    pub krylov_iterations: usize,
    /// The factorisation of the tangent: double (Cholesky, solves directly) or
    /// single (Cholesky of the scaled tangent in single precision, the
    /// preconditioner of CG on the double-precision tangent; half the memory).
    #[arg(long, value_enum, default_value = "single")]
    pub factor: FactorArg,
    /// Sub-steps of the return map where a point flows: the plastic flow of a
    /// load step is integrated in N backward-Euler steps along the step's
    /// strain chord, which follows the flow direction as it turns within the
    /// step. With --flow backward-euler only (the default midpoint rule takes
    /// the whole step): 4 cuts backward Euler's step error at --step-tol 0.03
    /// two to three times for about 1.5 × the run time (docs/verification.md,
    /// "Sub-stepping with the whole step's tangent"). 1: one update over the
    /// whole step.
    #[arg(long, default_value_t = triaxfem::solver::stepper::SolverSettings::default().substeps)]
    pub substeps: usize,
    /// The flow rule of a load step: midpoint (the direction at the step's
    /// midpoint, second order: within 0.5 % of the step-converged curve at the
    /// default tolerance, docs/verification.md, "The midpoint flow rule by
    /// default") or backward-euler (the direction at the step's end, first
    /// order; the rule of runs before midpoint became the default, which took
    /// --step-tol 0.03). --substeps needs backward-euler.
    #[arg(long, value_enum, default_value_t = FlowArg::of(triaxfem::run::DEFAULT_FLOW))]
    pub flow: FlowArg,
}

impl SolverArgs {
    /// The run's threads: `--threads`, else all cores.
    pub fn threads(&self) -> usize {
        self.threads.unwrap_or_else(crate::cli::commands::cores)
    }

    /// `config` with these options.
    pub fn apply(&self, config: triaxfem::run::RunConfig) -> triaxfem::run::RunConfig {
        triaxfem::run::RunConfig {
            step_tol: self.step_tol.0,
            threads: self.threads(),
            krylov_iterations: self.krylov_iterations,
            method: self.factor.method(),
            substeps: self.substeps,
            flow: self.flow.rule(),
            ..config
        }
    }
}

/// `triaxfem bench`: the benchmark cases and the run options they take.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Which cases: medium (5:5:2 on medium), paper (5:5:5 on paper); default both.
    #[arg(long = "case", value_enum)]
    pub cases: Vec<BenchCase>,
    /// JSON output file (default: standard output).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// The run's solver options.
    #[command(flatten)]
    pub solver: SolverArgs,
}

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// `merge`: write sweep.csv and the plots from the case directories only.
    #[arg(value_enum)]
    pub action: Option<SweepAction>,
    /// Loading ratio a:b:c, repeatable; `paper3` adds the nine Paper III ratios
    /// (default: paper3).
    #[arg(long = "ratio", allow_hyphen_values = true)]
    pub ratios: Vec<String>,
    /// Material preset or TOML material file (*.toml), repeatable (default: ca).
    #[arg(long = "material")]
    pub materials: Vec<String>,
    /// Mesh name or path, repeatable (default: medium).
    #[arg(long = "mesh")]
    pub meshes: Vec<String>,
    /// Packing sc | bcc | fcc, repeatable (default: sc; see `run --packing`).
    #[arg(long = "packing")]
    pub packings: Vec<String>,
    /// Parameter values KEY=v1,v2,... or KEY=lo..hi:count, repeatable; KEY is one
    /// of young, nu, sigma_y0, k, n, radius.
    #[arg(long = "set", allow_hyphen_values = true)]
    pub set: Vec<String>,
    /// TOML study file (keys ratios, materials, meshes, packings, [set],
    /// until_density, max_strain, max_force, steps, max_step, step_tol,
    /// contact_points, substeps, unconfined, vtk); command-line lists replace the
    /// file's, options override it.
    #[arg(long)]
    pub study: Option<std::path::PathBuf>,
    /// Stop each case at this relative density (default 0.95).
    #[arg(long)]
    pub until_density: Option<f64>,
    /// Stop each case at this dominant strain.
    #[arg(long)]
    pub max_strain: Option<f64>,
    /// Stop each case when a punch force reaches this value (N).
    #[arg(long)]
    pub max_force: Option<f64>,
    /// Load steps aimed for per case (default 40).
    #[arg(long)]
    pub steps: Option<usize>,
    /// The largest load step per case (dominant strain, default 0.01; see `run`).
    #[arg(long)]
    pub max_step: Option<f64>,
    /// Error-controlled steps per case, a tolerance or `off` (see `run`; default
    /// 0.045).
    #[arg(long, allow_negative_numbers = true)]
    pub step_tol: Option<triaxfem::run::StepTol>,
    /// Contact points per curved face, 3 or 6 (see `run`; default 3).
    #[arg(long)]
    pub contact_points: Option<usize>,
    /// Return-map sub-steps where a point flows, 1 to 64 (see `run`; default 1).
    #[arg(long)]
    pub substeps: Option<usize>,
    /// The flow rule of every case, midpoint or backward-euler (see `run`;
    /// default midpoint).
    #[arg(long, value_enum)]
    pub flow: Option<FlowArg>,
    /// Remove the punches whose ratio entry is zero.
    #[arg(long)]
    pub unconfined: bool,
    /// ParaView fields per case: every=N, final (default) or off.
    #[arg(long)]
    pub vtk: Option<String>,
    /// Study directory (default results/sweep).
    #[arg(long, default_value = "results/sweep")]
    pub out: std::path::PathBuf,
    /// Cases run at once (default: cores).
    #[arg(long, value_parser = thread_count)]
    pub jobs: Option<usize>,
    /// Assembly threads per case (default: cores / jobs).
    #[arg(long, value_parser = thread_count)]
    pub threads: Option<usize>,
    /// Run only shard i of n (1 ≤ i ≤ n); shards are balanced by the size of
    /// each case's system (cases of one size: those k with k mod n = i − 1).
    #[arg(long)]
    pub shard: Option<String>,
    /// Write a job script instead of running: `slurm` (a job array, one task per shard).
    #[arg(long, value_enum)]
    pub emit: Option<EmitArg>,
    /// Shards of the emitted job array (default: one per case, at most 1000).
    #[arg(long, value_parser = at_least_one)]
    pub shards: Option<usize>,
    /// Only errors.
    #[arg(long)]
    pub quiet: bool,
}

/// `triaxfem fit`'s flags.
#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// The experiment file (TOML: curves, their ratios, radii, columns, units).
    pub experiment: std::path::PathBuf,
    /// Parameters to fit, comma-separated, from young, nu, sigma_y0, k, n.
    #[arg(long, default_value = "sigma_y0,k,n")]
    pub params: String,
    /// Values of parameters held fixed, e.g. young=4000,nu=0.4 (the others come
    /// from the experiment's base material).
    #[arg(long, default_value = "")]
    pub fix: String,
    /// Start values, e.g. sigma_y0=30,k=3,n=1 (default: a coarse grid search
    /// along each parameter from the base material).
    #[arg(long, default_value = "")]
    pub start: String,
    /// Bounds within the default boxes, e.g. n=0.5:2,k=1:100 (defaults: docs/fit.md).
    #[arg(long, default_value = "")]
    pub bounds: String,
    /// Mesh of the model runs (replaces the experiment's; default coarse).
    #[arg(long)]
    pub mesh: Option<String>,
    /// Output directory (fit.json, fit.svg/png, runs/).
    #[arg(long, default_value = "fit")]
    pub out: std::path::PathBuf,
    /// Runs made at once (each on one thread).
    #[arg(long, value_parser = thread_count)]
    pub jobs: Option<usize>,
    /// Largest number of Levenberg–Marquardt steps.
    #[arg(long, default_value_t = 30)]
    pub max_iterations: usize,
    /// Make only shard i of n (1 ≤ i ≤ n) of the next round of runs, then stop
    /// (a task of a job array; run the fit again after the round).
    #[arg(long)]
    pub shard: Option<String>,
    /// Write a job script for the next round of runs instead of running: `slurm`.
    #[arg(long, value_enum)]
    pub emit: Option<EmitArg>,
    /// Only errors and the result.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum BenchCase {
    Medium,
    Paper,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum SweepAction {
    Merge,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum EmitArg {
    Slurm,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PathArg {
    Uniaxial,
    Shear,
    Hydrostatic,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum FactorArg {
    Double,
    Single,
}

impl FactorArg {
    pub fn method(self) -> triaxfem::solver::linear::Method {
        match self {
            FactorArg::Double => triaxfem::solver::linear::Method::Cholesky,
            FactorArg::Single => triaxfem::solver::linear::Method::Cholesky32,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum FlowArg {
    BackwardEuler,
    Midpoint,
}

impl FlowArg {
    /// The option's value of `rule` (the default's, [`triaxfem::run::DEFAULT_FLOW`]).
    pub fn of(rule: triaxfem::material::FlowRule) -> Self {
        match rule {
            triaxfem::material::FlowRule::BackwardEuler => FlowArg::BackwardEuler,
            triaxfem::material::FlowRule::Midpoint => FlowArg::Midpoint,
        }
    }

    pub fn rule(self) -> triaxfem::material::FlowRule {
        match self {
            FlowArg::BackwardEuler => triaxfem::material::FlowRule::BackwardEuler,
            FlowArg::Midpoint => triaxfem::material::FlowRule::Midpoint,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum SymmetryArg {
    On,
    Off,
}

impl SymmetryArg {
    pub fn on(self) -> bool {
        matches!(self, SymmetryArg::On)
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ContactPointsArg {
    #[value(name = "3")]
    Three,
    #[value(name = "6")]
    Six,
}

impl ContactPointsArg {
    pub fn rule(self) -> triaxfem::contact::FaceRule {
        match self {
            ContactPointsArg::Three => triaxfem::contact::FaceRule::Three,
            ContactPointsArg::Six => triaxfem::contact::FaceRule::Six,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ElementArg {
    MeanDilatation,
    Standard,
}

#[derive(Subcommand)]
pub enum Command {
    /// Print the size and quality figures of a mesh (a shipped name or a .msh path).
    Mesh {
        /// coarse | medium | paper | graded | graded-small | PATH
        #[arg(default_value = triaxfem::mesh::DEFAULT_MESH)]
        mesh: String,
    },
    /// Time one symbolic and one numeric factorisation of the elastic stiffness on
    /// the shipped meshes (release build), for Cholesky with nested dissection.
    BenchLinear {
        /// Also time LDLT and LU.
        #[arg(long)]
        all_methods: bool,
    },
    /// Run the fixed benchmark cases (5:5:2 on medium, 5:5:5 on paper, CA, to
    /// D = 0.95) and write JSON: wall time, per-phase times, steps, Newton
    /// iterations, factorisations, DOFs, factor non-zeros, peak memory, threads.
    Bench(BenchArgs),
    /// Plot one or several run directories (overlaid): force–strain, nominal
    /// pressure–Φ, mean pressure and area–strain, density–strain, as SVG and PNG.
    Plot {
        /// Run directories (each with a history.csv).
        #[arg(required = true)]
        dirs: Vec<std::path::PathBuf>,
        /// Output directory (default: DIR/plots for one run, ./plots for several).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
    /// Fit the extended truncated sphere (ETS) contact model of Paper V to one or
    /// more runs: contact pressure against the relative cell volume V_cell / V_p0.
    /// Prints H_eff, K, β and the fit quality; writes calibration.json and
    /// calibration.{svg,png}. Model form: docs/theory.md.
    Calibrate {
        /// Run directories (each with a history.csv).
        #[arg(required = true)]
        dirs: Vec<std::path::PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "calibration")]
        out: std::path::PathBuf,
        /// Pressure fitted: ets (force over the truncated sphere's contact area,
        /// as Paper V), mean (over the simulated contact area), nominal (over the
        /// punch face).
        #[arg(long, value_enum, default_value = "ets")]
        pressure: triaxfem::calibrate::PressureKind,
        /// Leave out samples whose punch strain u_i / R is below this (the contact
        /// patch spans less than a face there).
        #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
        min_strain: f64,
        /// Hold the bulk modulus K at this value (MPa) instead of fitting it
        /// (Paper V assumed K = 11 000 MPa).
        #[arg(long, allow_negative_numbers = true)]
        fix_bulk_modulus: Option<f64>,
        /// Hold β at this value instead of fitting it.
        #[arg(long, allow_negative_numbers = true)]
        fix_beta: Option<f64>,
    },
    /// Fit material parameters to measured punch-force curves: weighted least
    /// squares (Levenberg–Marquardt) of model minus measured force over the
    /// measured strain range. Writes fit.json (values, standard errors,
    /// correlations, runs) and fit.{svg,png}; warns about parameters the data do
    /// not identify. Runs are kept in OUT/runs/ and reused: an interrupted fit
    /// resumes. Experiment file format: docs/fit.md
    Fit(FitArgs),
    /// A study: every combination of the given ratios, materials, meshes and
    /// parameter values, each case a run directory under --out, run in parallel,
    /// resumable (complete cases are skipped), with sweep.csv and overlay plots.
    /// `sweep merge ...` (same study arguments) only assembles sweep.csv and the
    /// plots from the case directories, e.g. after sharded cluster runs.
    Sweep(SweepArgs),
    /// Run the material model along a strain path and write a CSV (strain, Cauchy
    /// stress components, von Mises stress, ε̄p, J): the calibration tool.
    Material {
        /// uniaxial (stress-free lateral), shear (simple shear), hydrostatic.
        #[arg(long, value_enum, default_value = "uniaxial")]
        path: PathArg,
        /// Final logarithmic strain of the loaded direction (negative: compression);
        /// for shear, the engineering shear strain γ.
        #[arg(long, default_value_t = -0.5, allow_negative_numbers = true)]
        strain: f64,
        /// Number of increments.
        #[arg(long, default_value_t = 100)]
        steps: usize,
        #[command(flatten)]
        material: MaterialArgs,
        /// Output CSV file (default: standard output).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
}

/// A count of one or more (`--shards`): 0 is rejected rather than taken as 1.
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// The most threads a process starts (`--threads`, `--jobs`, and a sweep's
/// `--jobs` × `--threads`). Beyond the cores a thread only adds overhead, and far
/// beyond them the process fails. Measured on two cores with a 0.8 s `coarse`
/// run: 256 threads took 3.4 s, 1000 had not finished after a minute, and
/// 100000 aborted the process while its pool started (no error, no results).
pub const MAX_THREADS: usize = 256;

/// A count of threads or parallel jobs: 1 to [`MAX_THREADS`].
fn thread_count(s: &str) -> Result<usize, String> {
    match at_least_one(s)? {
        n if n > MAX_THREADS => Err(format!("must be at most {MAX_THREADS}")),
        n => Ok(n),
    }
}
