//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// Run the `triaxfem` binary: (exit code, stdout, stderr).
pub fn triaxfem(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_triaxfem")).args(args).output().expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// The `summary.json` of the run directory `dir`, parsed.
pub fn read_summary(dir: &std::path::Path) -> serde_json::Value {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A test's scratch directory: fresh and empty when made, removed with what
/// the test wrote into it when the guard drops after the test passed, and kept
/// when the test panicked, so that a failure's run directories can be read.
pub struct TempDir(PathBuf);

impl TempDir {
    /// `triaxfem-<prefix>-<pid>-<n>-<name>` under the system's temporary
    /// directory, `n` counting the directories this test process made: unique
    /// even where tests running in parallel threads share a helper and its
    /// `name`. Emptied if an earlier process of the same id left it.
    pub fn new(prefix: &str, name: &str) -> Self {
        static MADE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let d = std::env::temp_dir().join(format!("triaxfem-{prefix}-{}-{n}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display()));
        TempDir(d)
    }
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TempDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept the failed test's directory {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty scratch directory of its own ([`TempDir`]: removed after a
/// passing test).
pub fn temp_dir(name: &str) -> TempDir {
    TempDir::new("test", name)
}

/// The committed fixture `tests/fixtures/<name>` (docs/architecture.md, "Invariants the tests guard").
pub fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// Requirement helper: `history` (the text of a `history.csv`) carries, in every
/// column of the fixture `name`, exactly the fixture's values: the same rows, and
/// each value printed the same (`{:?}` is the shortest round-trip form of an
/// `f64`, so equal text is equal bits). Columns the fixture does not have (added
/// since it was recorded) are not compared. With `TRIAXFEM_BLESS=1` the fixture
/// is written instead (only to record the history of a deliberately changed
/// result; the commit then says why).
pub fn assert_history_matches_fixture(name: &str, history: &str) {
    let path = fixture_path(name);
    if std::env::var_os("TRIAXFEM_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, history).unwrap();
        return;
    }
    for (col, cells) in fixture_columns(name, history) {
        for (row, (want, got)) in cells.iter().enumerate() {
            assert_eq!(got, want, "{name}: step {} column {col} differs from the fixture", row + 1);
        }
    }
}

/// Requirement helper: `history` agrees with the fixture `name` in every column
/// of the fixture to `rel` of that column's largest magnitude (integer columns,
/// the step number and the Newton iterations, therefore exactly; text columns
/// exactly), row for row. For a result that is the same solution of the same
/// discrete equations reached by another, equally converged path (the reduced
/// symmetric solve), `rel` is the Newton residual tolerance. Returns the largest
/// relative difference found.
pub fn assert_history_close_to_fixture(name: &str, history: &str, rel: f64) -> f64 {
    let mut worst = 0.0_f64;
    for (col, cells) in fixture_columns(name, history) {
        let scale = cells.iter().filter_map(|(w, _)| w.parse::<f64>().ok()).fold(0.0_f64, |m, v| m.max(v.abs()));
        for (row, (want, got)) in cells.iter().enumerate() {
            match (want.parse::<f64>(), got.parse::<f64>()) {
                (Ok(a), Ok(b)) => {
                    let d = if scale > 0.0 { (a - b).abs() / scale } else { (a - b).abs() };
                    worst = worst.max(d);
                    assert!(
                        d <= rel,
                        "{name}: step {} column {col}: {b} vs fixture {a} ({d:.2e} of the column's largest)",
                        row + 1
                    );
                }
                _ => assert_eq!(got, want, "{name}: step {} column {col} differs from the fixture", row + 1),
            }
        }
    }
    worst
}

/// Every column of the fixture `name` with its (fixture, history) value pairs, row
/// for row; the history must have the same rows and every fixture column.
fn fixture_columns(name: &str, history: &str) -> Vec<(String, Vec<(String, String)>)> {
    let path = fixture_path(name);
    let fixture = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("fixture {}: {e}", path.display()));
    let (want_cols, want_rows) = csv_table(&fixture);
    let (got_cols, got_rows) = csv_table(history);
    assert_eq!(got_rows.len(), want_rows.len(), "{name}: number of steps");
    want_cols
        .into_iter()
        .enumerate()
        .map(|(c, col)| {
            let g = got_cols.iter().position(|x| *x == col).unwrap_or_else(|| panic!("{name}: column {col} is gone"));
            let cells = want_rows.iter().zip(&got_rows).map(|(w, h)| (w[c].clone(), h[g].clone())).collect();
            (col, cells)
        })
        .collect()
}

/// A CSV text as its header and rows of fields.
fn csv_table(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("").split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

/// `checkpoint` through the file format: encoded, written to a temporary file
/// unique to this process and `name`, and read back (what `--resume` reads).
pub fn through_file(
    checkpoint: &triaxfem::solver::stepper::Checkpoint<triaxfem::material::J2State>,
    name: &str,
) -> triaxfem::solver::stepper::Checkpoint<triaxfem::material::J2State> {
    use triaxfem::material::J2Hencky;
    use triaxfem::output::checkpoint;
    let file = std::env::temp_dir().join(format!("triaxfem-{name}-{}.bin", std::process::id()));
    std::fs::write(&file, checkpoint::encode::<J2Hencky>(&serde_json::json!({}), checkpoint)).unwrap();
    let (_, back) = checkpoint::read::<J2Hencky>(&file).unwrap();
    let _ = std::fs::remove_file(&file);
    back
}
