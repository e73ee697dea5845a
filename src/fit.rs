//! From measured punch-force curves to material parameters: `triaxfem fit`.
//!
//! **Data.** An experiment file (TOML, `docs/fit.md`) lists curves: each a CSV of
//! punch positions (strains or displacements) and punch forces, with its loading
//! ratio, confinement, particle radius, units, and the punches to fit. Every
//! curve is a loading branch along its ratio; its points are placed on the
//! model's path by the dominant punch's strain `ε = u_dom / R`.
//!
//! **Model.** The particle of radius `R` under the curve's ratio, with
//! parameters `(E, ν, σ_y0, k, n)`, driven through the fixed dominant strains
//! `Δε, 2Δε, …` (`step` of the experiment) whatever the parameters: an adaptive
//! step sequence would change with them and its step error (≈ 1 %) would be
//! noise in the finite differences. Model forces between those strains are
//! interpolated linearly. That fixed path's own step error is a bias (forces
//! 2.7–4.3 % low at 0.005 on `coarse`); `richardson = true` cancels its first-order
//! term with a second run of half the step, `2 F(Δε/2) − F(Δε)`.
//!
//! **Scaling.** The model is exactly homogeneous: with lengths scaled by `R`
//! and stresses by `σ_y0`, `F = σ_y0 R² f(u/R; E/σ_y0, ν, k/σ_y0, n)`. Every run is
//! made in those units (`R = 1 mm`, `σ_y0 = 1 MPa`), so curves of different radii
//! share runs, and parameter sets differing by a common factor of `E`, `σ_y0`,
//! `k` share a run. When all three are free, Euler's relation
//! `E ∂F/∂E + σ_y0 ∂F/∂σ_y0 + k ∂F/∂k = F` gives the `σ_y0` column of the
//! Jacobian without a run.
//!
//! **Fit.** Weighted least squares `min Σ ((F_model − F_meas) / s)²` over every
//! (curve, point, punch) sample, with `s = max(|F_meas|, 0.02 max |F_meas|)` per
//! curve and punch (relative errors: measured forces span decades), or `s = 1 N`
//! (`weighting = "absolute"`). Levenberg–Marquardt ([`crate::lsq`]) in the
//! physical parameters within bounds; forward-difference sensitivities (relative
//! step 1e-3), the runs of one round made in parallel. Standard errors and
//! correlations come from the final Jacobian. A parameter is flagged as *not
//! identified* when it lies on a flat direction of `JᵀJ`, correlates with
//! another beyond ±0.99, or its standard error exceeds half its value.
//!
//! **Runs.** Each run is kept in `OUT/runs/<key>.json` (its dimensionless
//! parameters and forces); the optimiser is deterministic, so a fit started
//! again replays the runs already made from there (an interrupted fit resumes,
//! a finished one costs no run). With `--shard K/N` a process makes only its
//! share of the first round that lacks runs and stops, so that a cluster job
//! array (`--emit slurm`) spreads one round over its tasks.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::config::{fmt_num, InputError, LoadRatio, MaterialParams};
use crate::lsq::{self, LsqError, Problem};
use crate::mesh::{Mesh, MeshError};
use crate::output::plot::{self, Figure, PlotError};
use crate::output::write_atomic;
use crate::run::load_mesh;
use crate::solver::stepper::{Outcome, Simulation, SolverSettings};

/// A material parameter the fit can free or fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    Young,
    Nu,
    SigmaY0,
    K,
    N,
}

impl Param {
    pub const ALL: [Param; 5] = [Param::Young, Param::Nu, Param::SigmaY0, Param::K, Param::N];

    /// The name on the command line and in `fit.json` (the material file's key).
    pub fn name(self) -> &'static str {
        match self {
            Param::Young => "young",
            Param::Nu => "nu",
            Param::SigmaY0 => "sigma_y0",
            Param::K => "k",
            Param::N => "n",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Param::Young | Param::SigmaY0 | Param::K => "MPa",
            Param::Nu | Param::N => "-",
        }
    }

    pub fn parse(s: &str) -> Result<Param, FitError> {
        Param::ALL.into_iter().find(|p| p.name() == s.trim()).ok_or_else(|| FitError::Option {
            name: "params",
            value: s.to_string(),
            why: "unknown parameter (choose from young, nu, sigma_y0, k, n)".into(),
        })
    }

    pub fn get(self, m: &MaterialParams) -> f64 {
        match self {
            Param::Young => m.young,
            Param::Nu => m.nu,
            Param::SigmaY0 => m.sigma_y0,
            Param::K => m.k,
            Param::N => m.n,
        }
    }

    pub fn set(self, m: &mut MaterialParams, v: f64) {
        match self {
            Param::Young => m.young = v,
            Param::Nu => m.nu = v,
            Param::SigmaY0 => m.sigma_y0 = v,
            Param::K => m.k = v,
            Param::N => m.n = v,
        }
    }

    /// The default box: wide, physical (ν below 0.5, where the elastic law is
    /// incompressible; n away from 0, where the hardening slope is infinite).
    pub fn default_bounds(self) -> (f64, f64) {
        match self {
            Param::Young => (1.0, 1e6),
            Param::Nu => (0.0, 0.49),
            Param::SigmaY0 => (1e-3, 1e4),
            // k > 0 (its logarithm is fitted); a perfectly plastic fit fixes k = 0.
            Param::K => (1e-3, 1e5),
            // Below 0.2 the hardening slope k n ε̄p^(n−1) is so steep at small ε̄p
            // that it acts as a jump of the yield stress (and stiffens the runs).
            Param::N => (0.2, 4.0),
        }
    }

    /// Whether the optimiser works in `ln p` (the moduli and the hardening
    /// coefficient: positive, scale-like, and the hardening term `k ε̄pⁿ` is
    /// linear in `(ln k, n)`) or in `p` itself (ν, n).
    pub fn logarithmic(self) -> bool {
        matches!(self, Param::Young | Param::SigmaY0 | Param::K)
    }

    fn coordinate(self, v: f64) -> f64 {
        if self.logarithmic() {
            v.ln()
        } else {
            v
        }
    }

    fn value_at(self, y: f64) -> f64 {
        if self.logarithmic() {
            y.exp()
        } else {
            y
        }
    }

    /// Multipliers of the start value tried by the coarse start grid (ν: values).
    fn grid(self) -> &'static [f64] {
        match self {
            Param::Nu => &[0.2, 0.3, 0.4, 0.45],
            _ => &[0.5, 2.0],
        }
    }
}

/// Parse `name=value,name=value` (`--fix`, `--start`).
pub fn parse_assignments(option: &'static str, text: &str) -> Result<Vec<(Param, f64)>, FitError> {
    let mut out = Vec::new();
    for item in text.split(',').filter(|s| !s.trim().is_empty()) {
        let bad = |why: &str| FitError::Option { name: option, value: item.to_string(), why: why.into() };
        let (name, value) = item.split_once('=').ok_or_else(|| bad("expected name=value"))?;
        let p = Param::parse(name).map_err(|_| bad("unknown parameter (choose from young, nu, sigma_y0, k, n)"))?;
        let v: f64 = value.trim().parse().map_err(|_| bad("the value is not a number"))?;
        if !v.is_finite() {
            return Err(bad("the value is not finite"));
        }
        out.push((p, v));
    }
    Ok(out)
}

/// Parse `a,b,c` (`--params`), in order, without repeats.
pub fn parse_params(text: &str) -> Result<Vec<Param>, FitError> {
    let mut out: Vec<Param> = Vec::new();
    for name in text.split(',').filter(|s| !s.trim().is_empty()) {
        let p = Param::parse(name)?;
        if out.contains(&p) {
            return Err(FitError::Option { name: "params", value: name.into(), why: "listed twice".into() });
        }
        out.push(p);
    }
    if out.is_empty() {
        return Err(FitError::Option { name: "params", value: text.into(), why: "name at least one parameter".into() });
    }
    Ok(out)
}

/// How the samples are weighted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Weighting {
    /// `s = max(|F|, 0.02 max |F|)` per curve and punch.
    #[default]
    Relative,
    /// `s = 1 N`.
    Absolute,
}

/// What the position columns of a curve hold.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Position {
    /// Engineering strain `u / R` (–).
    #[default]
    Strain,
    /// Punch displacement (in `displacement_unit`).
    Displacement,
}

/// Column names per axis.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisColumns {
    x: Option<String>,
    y: Option<String>,
    z: Option<String>,
}

impl AxisColumns {
    fn get(&self, axis: usize) -> Option<&str> {
        [&self.x, &self.y, &self.z][axis].as_deref()
    }
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CurveFile {
    file: PathBuf,
    label: Option<String>,
    ratio: String,
    /// Particle radius (mm).
    radius: f64,
    #[serde(default)]
    unconfined: bool,
    #[serde(default)]
    measured: Position,
    displacement_unit: Option<String>,
    force_unit: Option<String>,
    punches: Vec<String>,
    position: AxisColumns,
    force: AxisColumns,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentFile {
    /// Material preset the fixed parameters and the start come from.
    base: Option<String>,
    mesh: Option<String>,
    step: Option<f64>,
    richardson: Option<bool>,
    #[serde(default)]
    weighting: Weighting,
    curve: Vec<CurveFile>,
}

/// Converged displacements of a run at its load parameters (mm).
type Displacements = Vec<(f64, Vec<f64>)>;

/// One measured point: the dominant strain and the forces (N) of the punches
/// used (NaN elsewhere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataPoint {
    /// Line of the CSV file (1 = header).
    pub line: usize,
    pub strain: f64,
    pub force: [f64; 3],
}

/// A measured curve, read and checked.
#[derive(Debug, Clone)]
pub struct Curve {
    pub label: String,
    pub file: PathBuf,
    pub ratio: LoadRatio,
    pub radius: f64,
    pub unconfined: bool,
    /// Punch axes fitted.
    pub punches: Vec<usize>,
    pub points: Vec<DataPoint>,
}

/// An experiment: curves and how to model them.
#[derive(Debug, Clone)]
pub struct Experiment {
    pub path: PathBuf,
    /// The material the fixed parameters and the default start come from.
    pub base: MaterialParams,
    /// Mesh of the model (a shipped name or a path).
    pub mesh: String,
    /// Dominant-strain increment of the model's fixed path.
    pub step: f64,
    /// Model forces extrapolated from two step sizes,
    /// `2 F(step/2) − F(step)` ([`Model`]), instead of `F(step)`.
    pub richardson: bool,
    pub weighting: Weighting,
    pub curves: Vec<Curve>,
}

/// Why a fit could not be done.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{}: {why}", path.display())]
    File { path: PathBuf, why: String },
    #[error("{}:{line}: column '{column}': {why}", file.display())]
    Data { file: PathBuf, line: usize, column: String, why: String },
    #[error("invalid option --{name} {value}: {why}")]
    Option { name: &'static str, value: String, why: String },
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("the model cannot be run at the start: {0}")]
    Start(String),
    #[error("least squares: {0}")]
    Lsq(#[from] LsqError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("{}: cannot write: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Output(#[from] crate::output::OutputDirError),
}

fn axis_of(name: &str) -> Option<usize> {
    match name.trim() {
        "x" => Some(0),
        "y" => Some(1),
        "z" => Some(2),
        _ => None,
    }
}

impl Experiment {
    /// Read the experiment file and every curve it lists (CSV paths relative to
    /// the file), checking each value (the errors name file, line and column).
    pub fn from_toml(path: &Path) -> Result<Experiment, FitError> {
        let fail = |why: String| FitError::File { path: path.to_path_buf(), why };
        let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
        let f: ExperimentFile = toml::from_str(&text).map_err(|e| fail(crate::config::toml_error(&text, &e)))?;
        let base = MaterialParams::preset(f.base.as_deref().unwrap_or("ca")).map_err(|e| fail(e.to_string()))?;
        let step = f.step.unwrap_or(0.005);
        if !(step > 0.0 && step <= 0.05) {
            return Err(fail(format!("step = {}: must be in (0, 0.05] (dominant strain)", fmt_num(step))));
        }
        if f.curve.is_empty() {
            return Err(fail("no [[curve]]".into()));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut curves = Vec::new();
        for (k, c) in f.curve.into_iter().enumerate() {
            curves.push(read_curve(c, dir, k).map_err(|e| match e {
                FitError::File { path: p, why } if p.as_os_str().is_empty() => fail(format!("curve {}: {why}", k + 1)),
                e => e,
            })?);
        }
        Ok(Experiment {
            path: path.to_path_buf(),
            base,
            mesh: f.mesh.unwrap_or_else(|| "coarse".into()),
            step,
            richardson: f.richardson.unwrap_or(false),
            weighting: f.weighting,
            curves,
        })
    }
}

/// Check a curve's description and read its CSV. Errors about the description
/// carry an empty path (the caller names the experiment file and the curve).
fn read_curve(c: CurveFile, dir: &Path, index: usize) -> Result<Curve, FitError> {
    let desc = |why: String| FitError::File { path: PathBuf::new(), why };
    let ratio: LoadRatio = c.ratio.parse().map_err(|e: InputError| desc(e.to_string()))?;
    if !crate::mesh::RADIUS_RANGE.contains(&c.radius) {
        let range = crate::mesh::RADIUS_RANGE_TEXT;
        return Err(desc(format!("radius = {}: must be in {range}", fmt_num(c.radius))));
    }
    let to_mm = match (c.measured, c.displacement_unit.as_deref()) {
        (Position::Strain, None) => 1.0,
        (Position::Strain, Some(u)) => {
            return Err(desc(format!("displacement_unit = \"{u}\" with measured = \"strain\"")));
        }
        (Position::Displacement, None | Some("mm")) => 1.0,
        (Position::Displacement, Some("um" | "µm")) => 1e-3,
        (Position::Displacement, Some(u)) => return Err(desc(format!("displacement_unit = \"{u}\": use mm or um"))),
    };
    let to_n = match c.force_unit.as_deref() {
        None | Some("N") => 1.0,
        Some("mN") => 1e-3,
        Some(u) => return Err(desc(format!("force_unit = \"{u}\": use N or mN"))),
    };
    let mut punches = Vec::new();
    for p in &c.punches {
        let axis = axis_of(p).ok_or_else(|| desc(format!("punch \"{p}\": use x, y or z")))?;
        if ratio.rates[axis] == 0.0 && c.unconfined {
            return Err(desc(format!("punch {p}: an unconfined curve has no {p} punch (its rate is 0)")));
        }
        if c.force.get(axis).is_none() {
            return Err(desc(format!("punch {p}: no force column (force.{p})")));
        }
        if !punches.contains(&axis) {
            punches.push(axis);
        }
    }
    if punches.is_empty() {
        return Err(desc("punches: name at least one of x, y, z".into()));
    }
    let fr = ratio.fractions();
    let dominant = ratio.dominant();
    if c.position.get(dominant).is_none() {
        return Err(desc(format!("no position column of the dominant punch (position.{})", ["x", "y", "z"][dominant])));
    }
    let file = dir.join(&c.file);
    let text = std::fs::read_to_string(&file).map_err(|e| FitError::File { path: file.clone(), why: e.to_string() })?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let Some((h, header)) = lines.next() else {
        return Err(FitError::File { path: file, why: "empty file".into() });
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| FitError::Data {
            file: file.clone(),
            line: h + 1,
            column: name.to_string(),
            why: "no such column in the header".into(),
        })
    };
    let pos_cols: Vec<Option<(usize, &str)>> = (0..3)
        .map(|a| c.position.get(a).map(|n| column(n).map(|i| (i, n))))
        .map(Option::transpose)
        .collect::<Result<_, _>>()?;
    let force_cols: Vec<Option<(usize, &str)>> = (0..3)
        .map(|a| if punches.contains(&a) { c.force.get(a).map(|n| column(n).map(|i| (i, n))) } else { None })
        .map(Option::transpose)
        .collect::<Result<_, _>>()?;
    let mut points: Vec<DataPoint> = Vec::new();
    for (i, l) in lines {
        let line = i + 1;
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        let value = |(col, name): (usize, &str)| -> Result<f64, FitError> {
            let bad = |why: String| FitError::Data { file: file.clone(), line, column: name.to_string(), why };
            let cell = cells.get(col).ok_or_else(|| bad(format!("the row has {} fields", cells.len())))?;
            let v: f64 = cell.parse().map_err(|_| bad(format!("\"{cell}\" is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("{cell} is not finite")))
            }
        };
        let mut strain = [f64::NAN; 3];
        for a in 0..3 {
            if let Some(col) = pos_cols[a] {
                let v = value(col)? * to_mm / if c.measured == Position::Displacement { c.radius } else { 1.0 };
                if !(0.0..1.0).contains(&v) {
                    return Err(FitError::Data {
                        file: file.clone(),
                        line,
                        column: col.1.into(),
                        why: format!("strain {} is not in [0, 1)", fmt_num(v)),
                    });
                }
                strain[a] = v;
            }
        }
        let e = strain[dominant];
        for a in 0..3 {
            // Positions must follow the ratio: within 5 % of the dominant strain
            // (and 0.001), what a tester's punch control holds.
            let expected = fr[a] * e;
            if let Some(col) = pos_cols[a] {
                if (strain[a] - expected).abs() > 0.05 * e + 1e-3 {
                    return Err(FitError::Data {
                        file: file.clone(),
                        line,
                        column: col.1.into(),
                        why: format!(
                            "strain {:.5} does not follow the ratio {} (expected {expected:.5} at dominant strain {e:.5})",
                            strain[a], ratio
                        ),
                    });
                }
            }
        }
        if let Some(last) = points.last() {
            if e <= last.strain {
                return Err(FitError::Data {
                    file: file.clone(),
                    line,
                    column: pos_cols[dominant].map_or("", |c| c.1).into(),
                    why: format!("dominant strain {} does not increase (a loading curve is expected)", fmt_num(e)),
                });
            }
        }
        let mut force = [f64::NAN; 3];
        for a in 0..3 {
            if let Some(col) = force_cols[a] {
                force[a] = value(col)? * to_n;
                if force[a] < 0.0 {
                    return Err(FitError::Data {
                        file: file.clone(),
                        line,
                        column: col.1.into(),
                        why: format!("force {} N is negative (compression is positive)", fmt_num(force[a])),
                    });
                }
            }
        }
        points.push(DataPoint { line, strain: e, force });
    }
    if points.is_empty() {
        return Err(FitError::File { path: file, why: "no data rows".into() });
    }
    Ok(Curve {
        label: c.label.unwrap_or_else(|| {
            file.file_stem().map_or_else(|| format!("curve {}", index + 1), |s| s.to_string_lossy().into_owned())
        }),
        file,
        ratio,
        radius: c.radius,
        unconfined: c.unconfined,
        punches,
        points,
    })
}

/// One sample of the least-squares sum: a measured point at or beyond the
/// model's first step, for one fitted punch.
#[derive(Debug, Clone, Copy)]
struct Sample {
    curve: usize,
    axis: usize,
    strain: f64,
    measured: f64,
    scale: f64,
}

fn samples(exp: &Experiment) -> Vec<Sample> {
    let mut out = Vec::new();
    for (k, c) in exp.curves.iter().enumerate() {
        for &axis in &c.punches {
            let peak = c.points.iter().map(|p| p.force[axis].abs()).fold(0.0, f64::max);
            // Below the model's first step its forces are interpolated linearly
            // from zero, while a contact starts as ε^(3/2) (Hertz): those points
            // would measure the interpolation, not the material.
            for p in c.points.iter().filter(|p| p.strain >= exp.step * (1.0 - 1e-9)) {
                let scale = match exp.weighting {
                    Weighting::Relative => p.force[axis].abs().max(0.02 * peak).max(1e-300),
                    Weighting::Absolute => 1.0,
                };
                out.push(Sample { curve: k, axis, strain: p.strain, measured: p.force[axis], scale });
            }
        }
    }
    out
}

/// A model run in the scaled units (R = 1 mm, σ_y0 = 1 MPa): ratio,
/// confinement, the dimensionless material, and the number of fixed steps.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunKey {
    pub rates: [f64; 3],
    pub unconfined: bool,
    /// `E / σ_y0`.
    pub young: f64,
    pub nu: f64,
    /// `k / σ_y0`.
    pub k: f64,
    pub n: f64,
    pub step: f64,
    pub steps: usize,
    /// FNV-1a hash of the mesh file.
    pub mesh: String,
}

impl RunKey {
    /// The file name: FNV-1a 64 (the mesh fingerprint's hash) of the exact bits
    /// of every field.
    fn file_name(&self) -> String {
        let text = format!(
            "{:?}|{}|{:x}|{:x}|{:x}|{:x}|{:x}|{}|{}",
            self.rates.map(f64::to_bits),
            self.unconfined,
            self.young.to_bits(),
            self.nu.to_bits(),
            self.k.to_bits(),
            self.n.to_bits(),
            self.step.to_bits(),
            self.steps,
            self.mesh
        );
        format!("{:016x}.json", crate::mesh::fnv1a(text.as_bytes()))
    }
}

/// What a run gave: the dominant strain and the punch forces (scaled units:
/// N / (MPa mm²)) at every converged step, or why it failed.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunResponse {
    pub key: RunKey,
    pub strain: Vec<f64>,
    pub force: Vec<[f64; 3]>,
    pub failed: Option<String>,
    pub seconds: f64,
    /// Newton iterations of the run.
    #[serde(default)]
    pub newton_iterations: usize,
    /// The converged displacements at every step (load parameter, vector): the
    /// predictor of the runs made next to it (kept in memory only).
    #[serde(skip)]
    pub displacements: Vec<(f64, Vec<f64>)>,
}

/// A model curve: the dominant strain and the three scaled punch forces at each
/// step of a run's path ([`Model::curves`]).
type ModelCurve = Vec<(f64, [f64; 3])>;

/// Force of punch `axis` on `curve` at dominant strain `e`, linear between
/// steps and zero at zero strain; None beyond the last step.
fn force_at(curve: &[(f64, [f64; 3])], axis: usize, e: f64) -> Option<f64> {
    let mut prev = (0.0, 0.0);
    for &(s, f) in curve {
        if s >= e - 1e-12 {
            let t = if s > prev.0 { ((e - prev.0) / (s - prev.0)).clamp(0.0, 1.0) } else { 1.0 };
            return Some(prev.1 + t * (f[axis] - prev.1));
        }
        prev = (s, f[axis]);
    }
    None
}

impl RunResponse {
    /// The run's steps as a model curve; None for a failed run.
    fn curve(&self) -> Option<ModelCurve> {
        self.failed.is_none().then(|| self.strain.iter().copied().zip(self.force.iter().copied()).collect())
    }
}

/// How the fit uses its runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Make every run it needs.
    Run,
    /// Make only share `k` of `n` (1-based) of the first round that lacks runs,
    /// then stop (a task of a job array).
    Shard(usize, usize),
    /// Make no run: stop at the first round that lacks runs and say how many.
    Plan,
}

/// The runs behind the fit: made in parallel, kept on disk, reused.
pub struct Model {
    mesh: Mesh,
    mesh_name: String,
    dir: PathBuf,
    step: f64,
    /// Each curve's forces are `2 F(step/2) − F(step)` from a second run of
    /// half the step ([`Experiment::richardson`]).
    richardson: bool,
    /// Steps of each curve's run: far enough for every curve of its group
    /// (ratio and confinement), fixed by the experiment.
    steps: Vec<usize>,
    jobs: usize,
    mode: Mode,
    cache: HashMap<String, Arc<RunResponse>>,
    /// Displacements of the last runs made (a few per path), the guides of the
    /// next ones.
    guides: Vec<(RunKey, Arc<Displacements>)>,
    /// Runs made by this process, and runs reused (from disk or memory).
    pub made: usize,
    pub reused: usize,
    /// Set when a round lacked runs in `Shard` or `Plan` mode: its size.
    pub pending: Option<usize>,
    /// Every distinct run the fit used, in order of first use.
    pub used: Vec<String>,
    report: Option<fn(&str)>,
    /// Why the last failed run failed.
    last_failure: Option<String>,
}

impl Model {
    pub fn new(exp: &Experiment, dir: &Path, jobs: usize, mode: Mode) -> Result<Model, FitError> {
        let mesh = load_mesh(&exp.mesh, 1.0)?;
        let dir = dir.join("runs");
        crate::output::create_dir(&dir).map_err(|source| FitError::Io { path: dir.clone(), source })?;
        let steps = exp
            .curves
            .iter()
            .map(|c| {
                let reach = exp
                    .curves
                    .iter()
                    .filter(|o| o.ratio == c.ratio && o.unconfined == c.unconfined)
                    .flat_map(|o| o.points.iter().map(|p| p.strain))
                    .fold(0.0, f64::max);
                ((reach / exp.step) * (1.0 - 1e-12)).ceil().max(1.0) as usize
            })
            .collect();
        Ok(Model {
            mesh,
            mesh_name: exp.mesh.clone(),
            dir,
            step: exp.step,
            richardson: exp.richardson,
            steps,
            jobs: jobs.max(1),
            mode,
            cache: HashMap::new(),
            guides: Vec::new(),
            made: 0,
            reused: 0,
            pending: None,
            used: Vec::new(),
            report: None,
            last_failure: None,
        })
    }

    /// The key of the run of `curve`'s group (ratio and confinement) for
    /// `material`, long enough for every curve of `exp` in that group.
    fn key(&self, exp: &Experiment, curve: usize, material: &MaterialParams) -> RunKey {
        let c = &exp.curves[curve];
        let s = material.sigma_y0;
        RunKey {
            rates: c.ratio.rates,
            unconfined: c.unconfined,
            young: material.young / s,
            nu: material.nu,
            k: material.k / s,
            n: material.n,
            step: self.step,
            steps: self.steps[curve],
            mesh: self.mesh.hash.clone(),
        }
    }

    /// The runs behind `material`'s forces: each curve's run ([`Model::key`]),
    /// then, with Richardson extrapolation, each curve's run of half the step
    /// (twice the steps, through the same strains and more).
    fn keys(&self, exp: &Experiment, material: &MaterialParams, extrapolate: bool) -> Vec<RunKey> {
        let mut keys: Vec<RunKey> = (0..exp.curves.len()).map(|c| self.key(exp, c, material)).collect();
        if extrapolate {
            let fine: Vec<RunKey> =
                keys.iter().map(|k| RunKey { step: 0.5 * k.step, steps: 2 * k.steps, ..k.clone() }).collect();
            keys.extend(fine);
        }
        keys
    }

    /// The runs of `keys` in memory, in order; None if one is not.
    fn cached(&self, keys: &[RunKey]) -> Option<Vec<Arc<RunResponse>>> {
        keys.iter().map(|k| self.cache.get(&k.file_name()).cloned()).collect()
    }

    /// Each curve's model curve at `material` (runs in memory, [`Model::keys`]):
    /// the run's steps and forces, or with `extrapolate` the first-order
    /// Richardson value `2 F(step/2) − F(step)` at those steps, where the run of
    /// half the step has steps too. Backward Euler's step error is of first
    /// order (docs/verification.md, "Step accuracy"), so the combination
    /// cancels its leading term (docs/fit.md, "The model's step error").
    /// Between steps a curve is linear ([`force_at`]). None where a run is
    /// missing or failed.
    fn curves(&self, exp: &Experiment, material: &MaterialParams, extrapolate: bool) -> Option<Vec<ModelCurve>> {
        let runs = self.cached(&self.keys(exp, material, extrapolate))?;
        let n = exp.curves.len();
        (0..n)
            .map(|c| {
                let coarse = runs[c].curve()?;
                if !extrapolate {
                    return Some(coarse);
                }
                // One coarse run per curve first ([`Model::keys`]), then the fine ones.
                let fine = runs[n + c].curve()?;
                coarse
                    .into_iter()
                    .map(|(s, f)| {
                        let g = [0, 1, 2].map(|axis| force_at(&fine, axis, s));
                        Some((s, [2.0 * g[0]? - f[0], 2.0 * g[1]? - f[1], 2.0 * g[2]? - f[2]]))
                    })
                    .collect()
            })
            .collect()
    }

    /// The model's step error at `material` ([`StepError`]), from one more run
    /// per curve, of half the step: `F(step)` against the Richardson value
    /// `2 F(step/2) − F(step)` at each step of the model's path up to the
    /// curve's last sample, for every fitted punch. The extrapolation is within
    /// 0.43–0.67 % of the step-converged forces on `coarse` (docs/fit.md, "The
    /// model's step error"), where `F(step)` is 2.7–4.3 % below them. Each error
    /// is relative to the extrapolated force, floored at 2 % of that punch's
    /// largest on the curve (as the relative weighting floors the measured
    /// force); the largest in magnitude is returned. None with `richardson`
    /// (its own error would need a quarter step), outside `Mode::Run`, or where
    /// a run failed.
    fn step_error(&mut self, exp: &Experiment, samples: &[Sample], material: &MaterialParams) -> Option<StepError> {
        if self.richardson || self.mode != Mode::Run {
            return None;
        }
        // Makes the runs of half the step.
        self.predict_with(exp, samples, std::slice::from_ref(material), true).pop()??;
        let (coarse, extrapolated) = (self.curves(exp, material, false)?, self.curves(exp, material, true)?);
        let mut worst: Option<StepError> = None;
        for (c, curve) in exp.curves.iter().enumerate() {
            let reach = samples.iter().filter(|s| s.curve == c).fold(0.0, |m: f64, s| m.max(s.strain));
            // The steps up to the last sample; both curves have the same ones.
            let steps: Vec<_> =
                coarse[c].iter().zip(&extrapolated[c]).filter(|(p, _)| p.0 <= reach * (1.0 + 1e-9)).collect();
            for &axis in &curve.punches {
                let peak = steps.iter().fold(0.0, |m: f64, (_, x)| m.max(x.1[axis].abs()));
                for (p, x) in &steps {
                    let (strain, coarse, extrapolated) = (p.0, p.1[axis], x.1[axis]);
                    let relative = (coarse - extrapolated) / extrapolated.abs().max(0.02 * peak).max(1e-300);
                    if worst.as_ref().is_none_or(|w| relative.abs() > w.relative.abs()) {
                        let (curve, punch) = (curve.label.clone(), ["x", "y", "z"][axis]);
                        worst = Some(StepError { relative, curve, punch, strain });
                    }
                }
            }
        }
        worst
    }

    /// Model forces (N) at every sample (`samples(exp)`) for each material; None
    /// for a material whose run failed or was not made (`Shard`/`Plan` mode).
    fn predict(
        &mut self,
        exp: &Experiment,
        samples: &[Sample],
        materials: &[MaterialParams],
    ) -> Vec<Option<DVector<f64>>> {
        self.predict_with(exp, samples, materials, self.richardson)
    }

    /// [`Model::predict`], with the forces extrapolated from two step sizes or
    /// not as `extrapolate` says.
    fn predict_with(
        &mut self,
        exp: &Experiment,
        samples: &[Sample],
        materials: &[MaterialParams],
        extrapolate: bool,
    ) -> Vec<Option<DVector<f64>>> {
        let keys: Vec<Vec<RunKey>> = materials.iter().map(|m| self.keys(exp, m, extrapolate)).collect();
        // The round: every distinct run these materials need, in order; the runs
        // not in memory come from disk or are made. A shard's share is taken from
        // the whole round, so that every task of an array agrees on it whichever
        // runs the others have already made.
        let mut round: Vec<RunKey> = Vec::new();
        for key in keys.iter().flatten() {
            if !round.contains(key) {
                round.push(key.clone());
            }
        }
        let mut todo: Vec<usize> = Vec::new();
        for (i, key) in round.iter().enumerate() {
            let name = key.file_name();
            if !self.used.contains(&name) {
                self.used.push(name.clone());
            }
            if self.cache.contains_key(&name) {
                continue;
            }
            match self.load(key) {
                Some(r) => {
                    self.reused += 1;
                    self.cache.insert(name, Arc::new(r));
                }
                None => todo.push(i),
            }
        }
        if !todo.is_empty() && self.pending.is_none() {
            let mine: Vec<RunKey> = match self.mode {
                Mode::Run => todo.iter().map(|&i| round[i].clone()).collect(),
                Mode::Shard(k, n) => todo.iter().filter(|&&i| i % n == k - 1).map(|&i| round[i].clone()).collect(),
                Mode::Plan => Vec::new(),
            };
            if self.mode != Mode::Run {
                self.pending = Some(round.len());
            }
            let t0 = Instant::now();
            let made = self.make(&mine);
            if let Some(report) = self.report {
                let newton: usize = made.iter().map(|r| r.newton_iterations).sum();
                report(&format!(
                    "  {} run(s) in {:.1} s ({newton} Newton iterations); {} made so far",
                    made.len(),
                    t0.elapsed().as_secs_f64(),
                    self.made + made.len()
                ));
            }
            for mut r in made {
                self.made += 1;
                if let Some(why) = &r.failed {
                    self.last_failure = Some(why.clone());
                }
                if r.failed.is_none() {
                    self.guides.push((r.key.clone(), Arc::new(std::mem::take(&mut r.displacements))));
                    // Four per path are enough to have a near one; memory stays bounded.
                    let key = r.key.clone();
                    let same: Vec<usize> = (0..self.guides.len())
                        .filter(|&i| {
                            self.guides[i].0.rates == key.rates && self.guides[i].0.unconfined == key.unconfined
                        })
                        .collect();
                    if same.len() > 4 {
                        self.guides.remove(same[0]);
                    }
                }
                let path = self.dir.join(r.key.file_name());
                let json = serde_json::to_string(&r).expect("plain data serialises") + "\n";
                // A run that cannot be kept is still used; the next fit makes it again.
                let _ = write_atomic(&path, json.as_bytes());
                // The fit goes on with the forces as the file gives them back, so
                // that a fit resumed from the files takes the very same steps.
                let mut kept: RunResponse = serde_json::from_str(&json).expect("written by serde_json");
                kept.key = r.key.clone();
                self.cache.insert(r.key.file_name(), Arc::new(kept));
            }
        }
        materials
            .iter()
            .map(|m| {
                let curves = self.curves(exp, m, extrapolate)?;
                let mut f = DVector::zeros(samples.len());
                for (i, s) in samples.iter().enumerate() {
                    let r = exp.curves[s.curve].radius;
                    f[i] = m.sigma_y0 * r * r * force_at(&curves[s.curve], s.axis, s.strain)?;
                }
                Some(f)
            })
            .collect()
    }

    /// The run of `key` from `runs/`, if it is there. The file is named by the
    /// exact bits of the key; the key stored inside (JSON decimals, which need not
    /// parse back to the last bit) must agree to 1e-12, which rules out a
    /// collision of names.
    fn load(&self, key: &RunKey) -> Option<RunResponse> {
        let text = std::fs::read_to_string(self.dir.join(key.file_name())).ok()?;
        let mut r: RunResponse = serde_json::from_str(&text).ok()?;
        let near = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
        let k = &r.key;
        let same = (0..3).all(|i| near(k.rates[i], key.rates[i]))
            && k.unconfined == key.unconfined
            && near(k.young, key.young)
            && near(k.nu, key.nu)
            && near(k.k, key.k)
            && near(k.n, key.n)
            && near(k.step, key.step)
            && k.steps == key.steps
            && k.mesh == key.mesh;
        r.key = key.clone();
        same.then_some(r)
    }

    /// Make the runs `keys` on `jobs` workers (one assembly thread each).
    fn make(&self, keys: &[RunKey]) -> Vec<RunResponse> {
        let next = AtomicUsize::new(0);
        let done = Mutex::new(Vec::new());
        std::thread::scope(|scope| {
            for _ in 0..self.jobs.min(keys.len()) {
                scope.spawn(|| {
                    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build();
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        if i >= keys.len() {
                            break;
                        }
                        let guide = self.guide_for(&keys[i]);
                        let run = || model_run(&self.mesh, &keys[i], guide.as_ref().map(|g| g.as_slice()));
                        let r = match &pool {
                            Ok(pool) => pool.install(run),
                            Err(_) => run(),
                        };
                        done.lock().expect("results").push((i, r));
                    }
                });
            }
        });
        let mut done = done.into_inner().expect("results");
        done.sort_by_key(|(i, _)| *i);
        done.into_iter().map(|(_, r)| r).collect()
    }

    /// The displacements of the nearest run in memory of the same path (ratio,
    /// confinement, steps), in the log-distance of the dimensionless parameters.
    fn guide_for(&self, key: &RunKey) -> Option<Arc<Displacements>> {
        let same_path = |k: &RunKey| {
            k.rates == key.rates && k.unconfined == key.unconfined && k.step == key.step && k.mesh == key.mesh
        };
        let log = |v: f64| v.max(1e-12).ln();
        let distance = |k: &RunKey| {
            [(k.young, key.young), (k.k + 1e-3, key.k + 1e-3), (k.n, key.n)]
                .iter()
                .map(|(a, b)| (log(*a) - log(*b)).powi(2))
                .sum::<f64>()
                + (k.nu - key.nu).powi(2)
        };
        self.guides
            .iter()
            .filter(|(k, g)| same_path(k) && !g.is_empty())
            .min_by(|a, b| distance(&a.0).total_cmp(&distance(&b.0)))
            .map(|(_, g)| g.clone())
    }

    /// The mesh the runs use (name as given).
    pub fn mesh_name(&self) -> &str {
        &self.mesh_name
    }
}

/// One run of the model in scaled units through the fixed strains of `key`,
/// each step started from `guide`'s displacements where it has them
/// ([`Simulation::guide_with`]).
pub fn model_run(mesh: &Mesh, key: &RunKey, guide: Option<&[(f64, Vec<f64>)]>) -> RunResponse {
    let t0 = Instant::now();
    let material = MaterialParams {
        name: "fit".into(),
        young: key.young,
        nu: key.nu,
        sigma_y0: 1.0,
        k: key.k,
        n: key.n,
        radius: 1.0,
    };
    let mut out = RunResponse {
        key: key.clone(),
        strain: Vec::new(),
        force: Vec::new(),
        failed: None,
        seconds: 0.0,
        newton_iterations: 0,
        displacements: Vec::new(),
    };
    let ratio = LoadRatio { rates: key.rates };
    // Backward Euler, not a run's midpoint default: the cached runs and the
    // first-order extrapolation assume it (docs/fit.md, "The model's step error").
    let settings = SolverSettings::default();
    match Simulation::new(mesh, material.model(), ratio, key.unconfined, settings) {
        Err(e) => out.failed = Some(e.to_string()),
        Ok(mut sim) => {
            if let Some(g) = guide {
                sim.guide_with(g.to_vec());
            }
            let strains: Vec<f64> = (1..=key.steps).map(|i| i as f64 * key.step).collect();
            let mut displacements = Vec::new();
            let outcome =
                sim.run_through(&strains, |sim| displacements.push((sim.state.path_parameter, sim.state.u.clone())));
            if let Outcome::Incomplete { reason } = outcome {
                out.failed = Some(reason);
            }
            for r in &sim.history {
                out.strain.push(r.dominant_strain());
                out.force.push(r.force);
            }
            out.newton_iterations = sim.counters.newton_iterations;
            out.displacements = displacements;
        }
    }
    out.seconds = t0.elapsed().as_secs_f64();
    out
}

/// The least-squares problem of a fit in the optimiser's coordinates `y`
/// (`ln p` or `p`, [`Param::logarithmic`]).
struct FitProblem<'a> {
    exp: &'a Experiment,
    model: &'a mut Model,
    free: &'a [Param],
    base: MaterialParams,
    samples: Vec<Sample>,
    /// Upper bounds in `y`.
    upper: Vec<f64>,
}

impl FitProblem<'_> {
    fn material(&self, y: &[f64]) -> MaterialParams {
        let mut m = self.base.clone();
        for (p, v) in self.free.iter().zip(y) {
            p.set(&mut m, p.value_at(*v));
        }
        m
    }

    fn weighted(&self, f: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(f.len(), self.samples.iter().zip(f.iter()).map(|(s, f)| (f - s.measured) / s.scale))
    }

    /// Forward-difference step in `y`: 1e-3 (relative 1e-3 for a logarithmic
    /// parameter), backwards at the upper bound.
    fn finite_step(p: Param, y: f64, upper: f64) -> f64 {
        let h = if p.logarithmic() { 1e-3 } else { 1e-3 * y.abs().max(1e-3) };
        if y + h > upper {
            -h
        } else {
            h
        }
    }
}

impl Problem for FitProblem<'_> {
    fn residuals(&mut self, y: &[f64]) -> Option<DVector<f64>> {
        let m = self.material(y);
        let f = self.model.predict(self.exp, &self.samples, std::slice::from_ref(&m)).pop()??;
        Some(self.weighted(&f))
    }

    fn jacobian(&mut self, y: &[f64], _r: &DVector<f64>) -> Option<DMatrix<f64>> {
        let idx = |p: Param| self.free.iter().position(|q| *q == p);
        // Euler's relation replaces the σ_y0 run when E, σ_y0 and k are all free:
        // in logarithms, ∂F/∂ln E + ∂F/∂ln σ_y0 + ∂F/∂ln k = F.
        let euler = match (idx(Param::Young), idx(Param::SigmaY0), idx(Param::K)) {
            (Some(e), Some(s), Some(k)) => Some((e, s, k)),
            _ => None,
        };
        let mut points = vec![self.material(y)];
        let mut steps = Vec::new();
        for (j, p) in self.free.iter().enumerate() {
            if euler.is_some_and(|(_, s, _)| s == j) {
                steps.push(0.0);
                continue;
            }
            let h = Self::finite_step(*p, y[j], self.upper[j]);
            let mut yp = y.to_vec();
            yp[j] += h;
            steps.push(h);
            points.push(self.material(&yp));
        }
        let f = self.model.predict(self.exp, &self.samples, &points);
        let base = f[0].clone()?;
        let mut jac = DMatrix::zeros(self.samples.len(), y.len());
        let mut next = 1;
        for j in 0..y.len() {
            if steps[j] == 0.0 {
                continue;
            }
            let fj = f[next].clone()?;
            next += 1;
            for i in 0..self.samples.len() {
                jac[(i, j)] = (fj[i] - base[i]) / steps[j] / self.samples[i].scale;
            }
        }
        if let Some((e, s, k)) = euler {
            for i in 0..self.samples.len() {
                jac[(i, s)] = base[i] / self.samples[i].scale - jac[(i, e)] - jac[(i, k)];
            }
        }
        Some(jac)
    }
}

/// What `triaxfem fit` is asked.
#[derive(Debug, Clone)]
pub struct FitOptions {
    pub params: Vec<Param>,
    pub fix: Vec<(Param, f64)>,
    pub start: Vec<(Param, f64)>,
    pub bounds: Vec<(Param, f64, f64)>,
    /// Replaces the experiment's mesh.
    pub mesh: Option<String>,
    pub out: PathBuf,
    pub jobs: usize,
    pub mode: Mode,
    pub max_iterations: usize,
    /// Where progress lines go (one per round of runs), if anywhere.
    pub report: Option<fn(&str)>,
}

impl FitOptions {
    /// The box of `p`: `--bounds` or the default.
    pub fn bounds_of(&self, p: Param) -> (f64, f64) {
        self.bounds.iter().find(|b| b.0 == p).map_or_else(|| p.default_bounds(), |b| (b.1, b.2))
    }

    /// The options agree with each other: nothing both fitted and fixed, starts
    /// only for fitted parameters, bounds inside the defaults.
    pub fn check(&self) -> Result<(), FitError> {
        let option = |name: &'static str, value: String, why: String| FitError::Option { name, value, why };
        for (p, _) in &self.fix {
            if self.params.contains(p) {
                return Err(option("fix", p.name().into(), "is also listed in --params".into()));
            }
        }
        for (p, _) in &self.start {
            if !self.params.contains(p) {
                return Err(option("start", p.name().into(), "is not in --params".into()));
            }
        }
        for &(p, lo, hi) in &self.bounds {
            let (dl, dh) = p.default_bounds();
            if !(lo < hi && lo >= dl && hi <= dh) {
                return Err(option(
                    "bounds",
                    format!("{}={}:{}", p.name(), fmt_num(lo), fmt_num(hi)),
                    format!("must satisfy lower < upper within [{dl}, {dh}]"),
                ));
            }
        }
        if let Mode::Shard(k, n) = self.mode {
            if !(1..=n).contains(&k) {
                return Err(option("shard", format!("{k}/{n}"), "must satisfy 1 ≤ i ≤ n".into()));
            }
        }
        Ok(())
    }
}

/// One fitted parameter.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Estimate {
    pub name: &'static str,
    pub unit: &'static str,
    pub value: f64,
    pub std_error: f64,
    pub start: f64,
    pub lower: f64,
    pub upper: f64,
    /// Held on a bound at the solution.
    pub at_bound: bool,
    pub identified: bool,
}

/// The model's estimated step error at the fitted parameters
/// ([`Model::step_error`]): its largest relative force error over the samples,
/// and where.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StepError {
    /// `F(step) / F_extrapolated − 1` (negative: the model's forces are low).
    pub relative: f64,
    pub curve: String,
    pub punch: &'static str,
    pub strain: f64,
}

/// The fit's result (`fit.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct FitReport {
    pub experiment: String,
    pub mesh: String,
    pub step: f64,
    /// Model forces extrapolated from the step and half of it
    /// ([`Experiment::richardson`]).
    pub richardson: bool,
    /// The model's step error at the fitted parameters, without `richardson`
    /// (null with it, or in Shard and Plan modes).
    pub step_error: Option<StepError>,
    pub weighting: Weighting,
    pub parameters: Vec<Estimate>,
    /// The parameters held fixed, with their values.
    pub fixed: BTreeMap<&'static str, f64>,
    /// Correlation matrix of the free parameters (order of `parameters`).
    pub correlation: Vec<Vec<f64>>,
    pub samples: usize,
    /// `√(Σ r²)` of the weighted residuals.
    pub residual_norm: f64,
    /// RMS weighted residual (relative weighting: the RMS relative force error).
    pub rms_residual: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub converged: bool,
    pub stop_reason: String,
    /// How the start was found.
    pub start: String,
    /// Runs: distinct runs used, made by this invocation, reused from `runs/`.
    pub runs_used: usize,
    pub runs_made: usize,
    pub runs_reused: usize,
    pub run_files: Vec<String>,
    pub warnings: Vec<String>,
    pub seconds: f64,
    /// The fitted material (all parameters).
    #[serde(skip)]
    pub material: MaterialParams,
}

/// What a call of [`fit`] ended with.
#[derive(Debug)]
pub enum FitOutcome {
    Done(Box<FitReport>),
    /// `Shard`/`Plan` mode: a round lacks this many runs (a shard made its share).
    Pending {
        runs: usize,
        made: usize,
    },
}

/// The material the fit starts from: the experiment's base with `--fix` and
/// `--start` applied (scaled units: R = 1 mm), after [`FitOptions::check`]; an
/// out-of-range value is an error here, before any run.
pub fn start_material(exp: &Experiment, opts: &FitOptions) -> Result<MaterialParams, FitError> {
    opts.check()?;
    let mut base = exp.base.clone();
    for (p, v) in opts.fix.iter().chain(&opts.start) {
        p.set(&mut base, *v);
    }
    base.radius = 1.0;
    base.validate()?;
    Ok(base)
}

/// Fit `exp` as `opts` asks, write `fit.json` and the overlay plot into `opts.out`.
pub fn fit(exp: &Experiment, opts: &FitOptions) -> Result<FitOutcome, FitError> {
    let t0 = Instant::now();
    let mut exp = exp.clone();
    if let Some(mesh) = &opts.mesh {
        exp.mesh = mesh.clone();
    }
    let base = start_material(&exp, opts)?;
    let (lower, upper): (Vec<f64>, Vec<f64>) = opts.params.iter().map(|p| opts.bounds_of(*p)).unzip();
    crate::output::make_out_dir(&opts.out)?;
    let mut model = Model::new(&exp, &opts.out, opts.jobs, opts.mode)?;
    model.report = opts.report;
    let free = opts.params.clone();
    let mut x: Vec<f64> = free.iter().enumerate().map(|(j, p)| p.get(&base).clamp(lower[j], upper[j])).collect();
    let internal = |v: &[f64]| -> Vec<f64> { free.iter().zip(v).map(|(p, v)| p.coordinate(*v)).collect() };
    let physical = |y: &[f64]| -> Vec<f64> { free.iter().zip(y).map(|(p, y)| p.value_at(*y)).collect() };
    let mut problem = FitProblem {
        exp: &exp,
        model: &mut model,
        free: &free,
        base: base.clone(),
        samples: samples(&exp),
        upper: internal(&upper),
    };
    // Without a start, a coarse grid along each free parameter in turn.
    let start_text = if opts.start.is_empty() {
        let mut best = problem.residuals(&internal(&x)).map_or(f64::INFINITY, |r| r.norm_squared());
        for j in 0..free.len() {
            let candidates: Vec<Vec<f64>> = free[j]
                .grid()
                .iter()
                .map(|g| {
                    let mut t = x.clone();
                    t[j] = if free[j] == Param::Nu { *g } else { x[j] * g }.clamp(lower[j], upper[j]);
                    t
                })
                .collect();
            let materials: Vec<MaterialParams> = candidates.iter().map(|t| problem.material(&internal(t))).collect();
            let f = problem.model.predict(&exp, &problem.samples, &materials);
            for (t, f) in candidates.iter().zip(f) {
                if let Some(f) = f {
                    let c = problem.weighted(&f).norm_squared();
                    if c < best {
                        best = c;
                        x = t.clone();
                    }
                }
            }
        }
        format!(
            "coarse grid along each parameter from the base material (multipliers 0.5, 2; ν 0.2 to 0.45), best point {}",
            free.iter().zip(&x).map(|(p, v)| format!("{}={v}", p.name())).collect::<Vec<_>>().join(", ")
        )
    } else {
        "given (--start)".into()
    };
    let settings = lsq::Settings {
        max_iterations: opts.max_iterations,
        ftol: 1e-8,
        xtol: 1e-7,
        stat_tol: 1e-2,
        ..Default::default()
    };
    let solution = lsq::minimise(&mut problem, &internal(&x), &internal(&lower), &internal(&upper), settings);
    let samples = problem.samples.clone();
    if let Some(runs) = model.pending {
        return Ok(FitOutcome::Pending { runs, made: model.made });
    }
    let solution = solution.map_err(|e| match (e, model.last_failure.clone()) {
        (LsqError::Start, Some(why)) => FitError::Start(why),
        (e, _) => FitError::Lsq(e),
    })?;
    let values = physical(&solution.x);
    let at_bound: Vec<bool> = (0..free.len())
        .map(|j| solution.x[j] <= free[j].coordinate(lower[j]) || solution.x[j] >= free[j].coordinate(upper[j]))
        .collect();
    // A parameter on a bound stays in the covariance: its standard error is the
    // curvature's answer to how far the data would let it move.
    let unc = lsq::uncertainty(&solution, &vec![true; free.len()]);
    let mut material = base.clone();
    for (p, v) in free.iter().zip(&values) {
        p.set(&mut material, *v);
    }
    let mut warnings = Vec::new();
    let mut parameters = Vec::new();
    for (j, p) in free.iter().enumerate() {
        let value = values[j];
        // The delta method: σ(p) = p σ(ln p).
        let se = if p.logarithmic() { value * unc.std_error[j] } else { unc.std_error[j] };
        let mut why = Vec::new();
        if unc.flat.contains(&j) {
            why.push("the data leave a flat direction of the fit along it".to_string());
        }
        for (k, q) in free.iter().enumerate() {
            let c = unc.correlation[j][k];
            if k != j && c.abs() > 0.99 {
                why.push(format!("correlation {c:+.3} with {}", q.name()));
            }
        }
        if se.is_finite() && se > 0.5 * value.abs() {
            why.push(format!("standard error {se:.3e} exceeds half its value"));
        }
        if at_bound[j] {
            warnings.push(format!("{} = {value} is on its bound [{}, {}]", p.name(), lower[j], upper[j]));
        }
        if !why.is_empty() {
            warnings.push(format!("{} is not identified by these data: {}", p.name(), why.join("; ")));
        }
        parameters.push(Estimate {
            name: p.name(),
            unit: p.unit(),
            value,
            std_error: se,
            start: x[j],
            lower: lower[j],
            upper: upper[j],
            at_bound: at_bound[j],
            identified: why.is_empty(),
        });
    }
    let step_error = model.step_error(&exp, &samples, &material);
    if let Some(e) = step_error.as_ref().filter(|e| e.relative.abs() > 0.01) {
        warnings.push(format!(
            "the model's step error is {:+.1} % of the force at the fitted parameters ({} F_{} at strain {}): \
             richardson = true in the experiment file removes most of it (docs/fit.md)",
            100.0 * e.relative,
            e.curve,
            e.punch,
            fmt_num(e.strain)
        ));
    }
    if !solution.converged {
        warnings.push(format!("the fit did not converge: {}", solution.reason));
    }
    let n = samples.len() as f64;
    let report = FitReport {
        experiment: exp.path.display().to_string(),
        mesh: model.mesh_name().to_string(),
        step: exp.step,
        richardson: exp.richardson,
        step_error,
        weighting: exp.weighting,
        parameters,
        fixed: Param::ALL.iter().filter(|p| !free.contains(p)).map(|p| (p.name(), p.get(&base))).collect(),
        correlation: unc.correlation.clone(),
        samples: samples.len(),
        residual_norm: solution.cost.sqrt(),
        rms_residual: (solution.cost / n).sqrt(),
        iterations: solution.iterations,
        evaluations: solution.evaluations,
        converged: solution.converged,
        stop_reason: solution.reason.clone(),
        start: start_text,
        runs_used: model.used.len(),
        runs_made: model.made,
        runs_reused: model.reused,
        run_files: model.used.iter().map(|f| format!("runs/{f}")).collect(),
        warnings,
        seconds: t0.elapsed().as_secs_f64(),
        material: material.clone(),
    };
    let json = serde_json::to_string_pretty(&report).expect("plain data serialises") + "\n";
    let path = opts.out.join("fit.json");
    write_atomic(&path, json.as_bytes()).map_err(|source| FitError::Io { path, source })?;
    // The fitted curves at every step of the final (coarse) runs.
    let model_curves = model.curves(&exp, &material, exp.richardson);
    let curves: Vec<ModelCurve> = (0..exp.curves.len())
        .map(|c| {
            let r = exp.curves[c].radius;
            let scale = material.sigma_y0 * r * r;
            let Some(points) = model_curves.as_ref().map(|m| &m[c]) else { return Vec::new() };
            std::iter::once((0.0, [0.0; 3])).chain(points.iter().map(|&(e, f)| (e, f.map(|v| v * scale)))).collect()
        })
        .collect();
    let residuals: Vec<(usize, usize, f64, f64)> = samples
        .iter()
        .zip(solution.residuals.iter())
        .map(|(s, r)| (s.curve, s.axis, s.strain, r * s.scale / s.measured.abs().max(1e-300)))
        .collect();
    plot::write_figure(&opts.out, "fit", (1100, 900), &FitFigure { exp: &exp, model: &curves, residuals: &residuals })?;
    Ok(FitOutcome::Done(Box::new(report)))
}

/// Measured points and fitted curves (force against dominant strain), and the
/// relative residuals below.
struct FitFigure<'a> {
    exp: &'a Experiment,
    model: &'a [Vec<(f64, [f64; 3])>],
    /// (curve, axis, strain, (model − measured) / measured).
    residuals: &'a [(usize, usize, f64, f64)],
}

impl Figure for FitFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(plot::text)?;
        let (top, bottom) = root.split_vertically(600);
        let x1 = self.exp.curves.iter().flat_map(|c| c.points.iter().map(|p| p.strain)).fold(1e-6, f64::max);
        let y1 = self
            .exp
            .curves
            .iter()
            .flat_map(|c| c.points.iter().flat_map(|p| p.force.into_iter().filter(|f| f.is_finite())))
            .fold(1e-9, f64::max);
        let mut c = plot::chart(
            &top,
            "measured (points) and fitted (lines) punch forces",
            0.0..1.05 * x1,
            0.0..1.1 * y1,
            "dominant strain u_dom / R (–)",
            "punch force (N)",
        )?;
        for (k, curve) in self.exp.curves.iter().enumerate() {
            let colour = plot::RUN_COLOURS[k % plot::RUN_COLOURS.len()];
            let dominant = curve.ratio.dominant();
            for &axis in &curve.punches {
                let label = format!("{} F_{}", curve.label, ["x", "y", "z"][axis]);
                let pts: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.strain, p.force[axis])).collect();
                let marker = axis == dominant;
                c.draw_series(pts.into_iter().map(|q| {
                    if marker {
                        Circle::new(q, 3, colour.filled()).into_dyn()
                    } else {
                        Circle::new(q, 3, colour.stroke_width(1)).into_dyn()
                    }
                }))
                .map_err(plot::text)?;
                let line: Vec<(f64, f64)> =
                    self.model[k].iter().filter(|(e, _)| *e <= 1.05 * x1).map(|(e, f)| (*e, f[axis])).collect();
                if marker {
                    c.draw_series(LineSeries::new(line, colour.stroke_width(2)))
                        .map_err(plot::text)?
                        .label(label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(2)));
                } else {
                    c.draw_series(std::iter::once(DashedPathElement::new(line, 6, 4, colour.stroke_width(2))))
                        .map_err(plot::text)?
                        .label(label)
                        .legend(move |(x, y)| {
                            DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, colour.stroke_width(2))
                        });
                }
            }
        }
        plot::legend(&mut c, SeriesLabelPosition::UpperLeft)?;
        let r1 = self.residuals.iter().map(|r| r.3.abs() * 100.0).filter(|v| v.is_finite()).fold(0.5, f64::max);
        let mut c = plot::chart(
            &bottom,
            "",
            0.0..1.05 * x1,
            -1.1 * r1..1.1 * r1,
            "dominant strain u_dom / R (–)",
            "(model − measured) / measured (%)",
        )?;
        c.draw_series(std::iter::once(PathElement::new(vec![(0.0, 0.0), (1.05 * x1, 0.0)], BLACK.mix(0.5))))
            .map_err(plot::text)?;
        for &(k, _, e, r) in self.residuals {
            let colour = plot::RUN_COLOURS[k % plot::RUN_COLOURS.len()];
            if r.is_finite() {
                c.draw_series(std::iter::once(Circle::new((e, 100.0 * r), 3, colour.filled()))).map_err(plot::text)?;
            }
        }
        Ok(())
    }
}

/// Gaussian deviates from a fixed seed (xorshift64* and Box–Muller), for
/// synthetic "measured" curves whose noise is the same at every run (the tests
/// and `examples/synthetic_experiment.rs`).
pub struct Noise(pub u64);

impl Noise {
    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// A Slurm job array making one round of a fit's runs (`shards` tasks), for
/// `--emit slurm`. `command` is the fit's command line without `--emit` and
/// `--jobs` (shell-quoted).
pub fn slurm_script(command: &str, out: &Path, shards: usize) -> String {
    let out = crate::sweep::shell_quote(&out.display().to_string());
    format!(
        "#!/bin/bash
# One round of a triaxfem fit as a Slurm job array: {shards} task(s), each making its
# share of the round's runs into {out}/runs/.
# Submit with:   sbatch {out}/fit.slurm
# After the array, run the fit again (without --emit) to go on: it reuses the
# runs, and either finishes or needs the next round (then --emit slurm again).
#SBATCH --job-name=triaxfem-fit
#SBATCH --array=1-{shards}
#SBATCH --cpus-per-task=1
#SBATCH --output={out}/slurm-%A_%a.out
set -euo pipefail
{command} --shard \"${{SLURM_ARRAY_TASK_ID}}/{shards}\" --jobs 1
"
    )
}
