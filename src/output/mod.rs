//! Run outputs: `history.csv` and `summary.json`. The solver never depends on this
//! module. Files are written to a temporary name and renamed, so a reader never
//! sees a half-written file.

use std::io::Write;
use std::path::Path;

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

/// Write `contents` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(".{}.tmp", path.file_name().and_then(|n| n.to_str()).unwrap_or("out")));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}
