//! `history.csv`: one row per converged step, written by every run and read back by
//! `triaxfem plot` (and anyone with a spreadsheet).

use std::path::{Path, PathBuf};

use crate::solver::stepper::StepRecord;

/// Column names of `history.csv` (whole-particle values, units in the names).
pub const HISTORY_COLUMNS: [&str; 26] = [
    "step",
    "displacement_x_mm",
    "displacement_y_mm",
    "displacement_z_mm",
    "strain_x",
    "strain_y",
    "strain_z",
    "force_x_N",
    "force_y_N",
    "force_z_N",
    "area_x_mm2",
    "area_y_mm2",
    "area_z_mm2",
    "mean_pressure_x_MPa",
    "mean_pressure_y_MPa",
    "mean_pressure_z_MPa",
    "nominal_pressure_x_MPa",
    "nominal_pressure_y_MPa",
    "nominal_pressure_z_MPa",
    "cell_volume_mm3",
    "relative_density",
    "volumetric_constraint",
    "particle_volume_mm3",
    "max_penetration_mm",
    "newton_iterations",
    "max_eqps",
];

/// The CSV text of a history (values in full precision, `{:e}`-free decimal).
pub fn history_csv(history: &[StepRecord]) -> String {
    let mut s = HISTORY_COLUMNS.join(",");
    s.push('\n');
    for r in history {
        let mut row = vec![r.step.to_string()];
        for v in r
            .displacement
            .iter()
            .chain(&r.strain)
            .chain(&r.force)
            .chain(&r.area)
            .chain(&r.mean_pressure)
            .chain(&r.nominal_pressure)
            .chain(
                [r.cell_volume, r.relative_density, r.volumetric_constraint, r.particle_volume, r.max_penetration]
                    .iter(),
            )
        {
            row.push(format!("{v:?}"));
        }
        row.push(r.newton_iterations.to_string());
        row.push(format!("{:?}", r.max_eqps));
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// A `history.csv` that cannot be read back.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error("{}: cannot read: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: empty file (no header line)", path.display())]
    Empty { path: PathBuf },
    #[error("{}: missing column '{column}' in the header (not a triaxfem history.csv?)", path.display())]
    MissingColumn { path: PathBuf, column: &'static str },
    #[error("{}, line {line}: expected {expected} fields, found {found}", path.display())]
    FieldCount { path: PathBuf, line: usize, expected: usize, found: usize },
    #[error("{}, line {line}, column '{column}': '{value}' is not a number", path.display())]
    Value { path: PathBuf, line: usize, column: &'static str, value: String },
    #[error("{}: no converged steps", path.display())]
    NoRows { path: PathBuf },
}

/// Read a `history.csv` written by [`history_csv`]. Columns are found by name, so
/// files with extra columns (later versions) still read.
pub fn read_history(path: &Path) -> Result<Vec<StepRecord>, HistoryError> {
    let text = std::fs::read_to_string(path).map_err(|source| HistoryError::Io { path: path.into(), source })?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else { return Err(HistoryError::Empty { path: path.into() }) };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; HISTORY_COLUMNS.len()];
    for (slot, &column) in index.iter_mut().zip(HISTORY_COLUMNS.iter()) {
        *slot =
            names.iter().position(|&n| n == column).ok_or(HistoryError::MissingColumn { path: path.into(), column })?;
    }
    let mut records = Vec::new();
    for (i, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(HistoryError::FieldCount {
                path: path.into(),
                line: i + 1,
                expected: names.len(),
                found: fields.len(),
            });
        }
        let mut v = [0.0f64; HISTORY_COLUMNS.len()];
        for (k, &column) in HISTORY_COLUMNS.iter().enumerate() {
            let raw = fields[index[k]];
            v[k] = raw.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| HistoryError::Value {
                path: path.into(),
                line: i + 1,
                column,
                value: raw.to_string(),
            })?;
        }
        records.push(StepRecord::from_values(&v));
    }
    if records.is_empty() {
        return Err(HistoryError::NoRows { path: path.into() });
    }
    Ok(records)
}
