//! What a run leaves for people to look at (issue 5): the four plots as valid SVG
//! and PNG, ParaView fields that read back with the mesh's sizes and the solver's
//! values, and clear errors when a run directory cannot be plotted.

mod common;
use common::temp_dir;

use std::collections::HashMap;
use std::path::Path;

use triaxfem::config::{LoadRatio, MaterialParams};
use triaxfem::mesh::Mesh;
use triaxfem::output::plot::{plot_runs, PlotError, RunData, FIGURES};
use triaxfem::output::vtk::{surface_vtu, volume_vtu, VtkOutput};
use triaxfem::output::{history_csv, read_history};
use triaxfem::run::{execute, RunConfig};
use triaxfem::solver::measures::CellFields;
use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StopCriteria};

fn small_run(out: &Path, vtk: VtkOutput) -> RunConfig {
    RunConfig {
        until_density: None,
        max_strain: Some(0.012),
        steps: 3,
        vtk,
        ..RunConfig::new("5:5:2".parse().unwrap(), MaterialParams::preset("ca").unwrap(), "coarse", out.to_path_buf())
    }
}

/// A PNG that decodes, has the stated size and is not blank (plot lines and text
/// give many colours; an empty canvas has one).
fn check_png(path: &Path) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert!(info.width >= 600 && info.height >= 400, "{}: {}×{}", path.display(), info.width, info.height);
    let colours: std::collections::HashSet<&[u8]> = buf[..info.buffer_size()].chunks(3).collect();
    assert!(colours.len() > 20, "{}: only {} colours: blank or text-less", path.display(), colours.len());
}

/// An SVG document with text rendered (axis labels) and drawn paths.
fn check_svg(path: &Path) {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.trim_start().starts_with("<svg") && s.trim_end().ends_with("</svg>"), "{}", path.display());
    assert!(s.contains("<text") && (s.contains("<polyline") || s.contains("<path")), "{}", path.display());
    assert!(s.contains("strain") || s.contains("Φ"), "{}: no axis label", path.display());
}

/// Requirement (issue 5): every run leaves the four plots as SVG and PNG.
#[test]
fn a_run_leaves_the_four_plots_as_valid_svg_and_png() {
    let out = temp_dir("output-plots");
    let result = execute(&small_run(&out, VtkOutput::Off), |_, _, _| true).unwrap();
    assert!(matches!(result.outcome, Outcome::Completed { .. }));
    for name in FIGURES {
        check_svg(&out.join(format!("plots/{name}.svg")));
        check_png(&out.join(format!("plots/{name}.png")));
    }
    // `triaxfem plot` of the directory (and an overlay of it with itself) works too.
    let again = out.join("replot");
    let runs = vec![RunData::load(&out).unwrap(), RunData::load(&out).unwrap()];
    assert_eq!(runs[0].fractions, [1.0, 1.0, 0.4]);
    assert_eq!(runs[0].radius, Some(MaterialParams::preset("ca").unwrap().radius));
    assert_eq!(plot_runs(&runs, &again).unwrap().len(), 8);
}

/// Requirement (issue 5): plotting a directory with a missing or malformed
/// history fails with an error naming the file (and the line and column).
#[test]
fn plotting_a_missing_or_malformed_history_fails_clearly() {
    let dir = temp_dir("output-bad-history");
    let err = RunData::load(&dir).unwrap_err().to_string();
    assert!(err.contains("history.csv: cannot read"), "{err}");

    let header = triaxfem::output::history_columns().join(",");
    let n = header.split(',').count();
    let mut row: Vec<String> = (0..n).map(|i| (i + 1).to_string()).collect();
    let branch = header.split(',').position(|c| c == "branch").expect("a branch column");
    row[branch] = "loading".into();
    let cases = [
        (String::new(), "empty file".to_string()),
        ("a,b,c\n1,2,3\n".to_string(), "missing column 'step'".to_string()),
        (format!("{header}\n"), "no converged steps".to_string()),
        (format!("{header}\n1,2,3\n"), format!("line 2: expected {n} fields, found 3")),
        (
            format!("{header}\n{}\n", row.join(",").replacen(",8,", ",eight,", 1)),
            "line 2, column 'force_x_N': 'eight' is not a number".into(),
        ),
        (
            format!("{header}\n{}\n", row.join(",").replace(",loading", ",sideways")),
            "line 2, column 'branch': 'sideways' is not loading or unloading".into(),
        ),
    ];
    for (text, expected) in cases {
        std::fs::write(dir.join("history.csv"), text).unwrap();
        let err = RunData::load(&dir).unwrap_err();
        assert!(matches!(err, PlotError::History(_)), "{err:?}");
        let err = err.to_string();
        assert!(err.contains("history.csv") && err.contains(&expected), "{err} should say {expected}");
    }
    // A malformed summary is an error too (a missing one is not).
    std::fs::write(dir.join("history.csv"), format!("{header}\n{}\n", row.join(","))).unwrap();
    std::fs::write(dir.join("summary.json"), "{ not json").unwrap();
    let err = RunData::load(&dir).unwrap_err().to_string();
    assert!(err.contains("summary.json: not JSON"), "{err}");
}

/// Requirement: `history.csv` reads back exactly (full-precision values).
#[test]
fn history_reads_back_exactly() {
    let out = temp_dir("output-history");
    let result = execute(&small_run(&out, VtkOutput::Off), |_, _, _| true).unwrap();
    let back = read_history(&out.join("history.csv")).unwrap();
    assert_eq!(history_csv(&back), history_csv(&result.history));
}

/// A minimal reader of the ASCII VTU files: piece sizes and every data array by name.
struct Vtu {
    points: usize,
    cells: usize,
    arrays: HashMap<String, (usize, Vec<f64>)>,
}

fn attribute(tag: &str, name: &str) -> Option<String> {
    let start = tag.find(&format!("{name}=\""))? + name.len() + 2;
    Some(tag[start..start + tag[start..].find('"')?].to_string())
}

fn read_vtu(path: &Path) -> Vtu {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.starts_with("<?xml") && s.contains("<VTKFile type=\"UnstructuredGrid\""));
    let piece = &s[s.find("<Piece").unwrap()..];
    let piece_tag = &piece[..piece.find('>').unwrap()];
    let points = attribute(piece_tag, "NumberOfPoints").unwrap().parse().unwrap();
    let cells = attribute(piece_tag, "NumberOfCells").unwrap().parse().unwrap();
    let mut arrays = HashMap::new();
    let mut rest = piece;
    while let Some(i) = rest.find("<DataArray") {
        rest = &rest[i..];
        let tag_end = rest.find('>').unwrap();
        let tag = &rest[..tag_end];
        let body_end = rest.find("</DataArray>").unwrap();
        let values: Vec<f64> =
            rest[tag_end + 1..body_end].split_whitespace().map(|v| v.parse().expect("a number")).collect();
        let components = attribute(tag, "NumberOfComponents").map_or(1, |c| c.parse().unwrap());
        arrays.insert(attribute(tag, "Name").unwrap(), (components, values));
        rest = &rest[body_end..];
    }
    assert_eq!(s.matches("<DataArray").count(), arrays.len(), "array names are unique");
    Vtu { points, cells, arrays }
}

/// Requirement (issue 5): the VTU output of a coarse run reads back with the
/// mesh's numbers of points and cells (quadratic cells kept quadratic) and the
/// solver's field values; the surface shows the contact pressure where the
/// punches are.
#[test]
fn vtu_fields_read_back_with_the_mesh_sizes_and_the_solver_values() {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let material = MaterialParams::preset("ca").unwrap().model();
    let ratio: LoadRatio = "5:5:2".parse().unwrap();
    let mut sim = Simulation::new(&mesh, material, ratio, false, SolverSettings::default()).unwrap();
    let stop = StopCriteria::at_strain(0.02, 100);
    assert!(matches!(sim.run(&stop, 0.005, |_, _| true), Outcome::Completed { .. }));
    let dir = temp_dir("output-vtu");
    std::fs::write(dir.join("volume.vtu"), volume_vtu(&sim)).unwrap();
    std::fs::write(dir.join("surface.vtu"), surface_vtu(&sim)).unwrap();

    let v = read_vtu(&dir.join("volume.vtu"));
    assert_eq!((v.points, v.cells), (mesh.n_nodes(), mesh.n_cells()));
    assert!(v.arrays["types"].1.iter().all(|&t| t == 24.0), "quadratic tetrahedra");
    let connectivity: Vec<f64> = mesh.cells.iter().map(|&n| n as f64).collect();
    assert_eq!(v.arrays["connectivity"].1, connectivity);
    assert_eq!(v.arrays["offsets"].1.last(), Some(&(10.0 * mesh.n_cells() as f64)));
    let (c, u) = &v.arrays["displacement"];
    assert_eq!((*c, u.as_slice()), (3, sim.state.u.as_slice()), "displacements round-trip exactly");
    let fields = sim.cell_fields();
    type Get = fn(&CellFields) -> f64;
    let scalar: [(&str, Get); 4] = [
        ("von_mises", |f| f.von_mises),
        ("pressure", |f| f.pressure),
        ("eqps", |f| f.eqps),
        ("max_principal_stress", |f| f.max_principal),
    ];
    for (name, get) in scalar {
        let (c, values) = &v.arrays[name];
        assert_eq!(*c, 1);
        assert_eq!(values.len(), mesh.n_cells());
        assert!(values.iter().zip(&fields).all(|(a, f)| *a == get(f)), "{name}");
    }
    // The Cauchy stress tensor: 9 components a cell, symmetric, its mean stress the
    // pressure field's negative, and its largest principal value at least that mean
    // (and above every diagonal entry, a principal value bounding the Rayleigh
    // quotient).
    let (c, sigma) = &v.arrays["cauchy_stress"];
    assert_eq!((*c, sigma.len()), (9, 9 * mesh.n_cells()));
    for (cell, f) in fields.iter().enumerate() {
        let t = &sigma[9 * cell..9 * cell + 9];
        assert_eq!(t, &f.cauchy[..]);
        let scale = t.iter().fold(1e-12, |m: f64, v| m.max(v.abs()));
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            assert!((t[3 * i + j] - t[3 * j + i]).abs() <= 1e-12 * scale, "cell {cell}: symmetric");
        }
        assert!(((t[0] + t[4] + t[8]) / 3.0 + f.pressure).abs() <= 1e-12 * scale, "cell {cell}: trace");
        for d in [t[0], t[4], t[8]] {
            assert!(f.max_principal >= d - 1e-9 * scale, "cell {cell}: largest principal stress");
        }
    }
    // Physics: compressed, so the mean pressure is positive on average, and the
    // largest cell ε̄p is at most the largest point value of the history.
    let pressure = &v.arrays["pressure"].1;
    assert!(pressure.iter().sum::<f64>() > 0.0);
    let eqps_max = v.arrays["eqps"].1.iter().cloned().fold(0.0, f64::max);
    assert!(eqps_max > 0.0 && eqps_max <= sim.history.last().unwrap().max_eqps);

    let s = read_vtu(&dir.join("surface.vtu"));
    assert_eq!(s.cells, sim.contact.n_faces());
    assert!(s.arrays["types"].1.iter().all(|&t| t == 22.0), "quadratic triangles");
    let punch = &s.arrays["punch"].1;
    let coords = &s.arrays["coordinates"].1;
    let conn = &s.arrays["connectivity"].1;
    assert!(punch.iter().all(|&p| [0.0, 1.0, 2.0, 3.0].contains(&p)));
    for axis in 0..3 {
        // A face pressed by punch i lies near the pole of axis i.
        let pressed: Vec<usize> = (0..s.cells).filter(|&f| punch[f] == (axis + 1) as f64).collect();
        assert!(!pressed.is_empty(), "punch {axis} presses some face");
        for f in pressed {
            let corner = conn[6 * f] as usize;
            assert!(coords[3 * corner + axis] > 0.8, "face {f} pressed by punch {axis} is far from its pole");
        }
    }
    let (c, p) = &s.arrays["contact_pressure_xyz"];
    assert_eq!((*c, p.len()), (3, 3 * s.cells));
    assert!(p.iter().all(|&x| x >= 0.0), "no tensile contact pressure");
}

/// Requirement (issue 5): `--vtk every=N` writes every N-th step and the final one,
/// and `fields.pvd` lists exactly the files present.
#[test]
fn vtk_series_lists_every_nth_step_and_the_last() {
    let out = temp_dir("output-pvd");
    let result = execute(&small_run(&out, VtkOutput::Every(2)), |_, _, _| true).unwrap();
    let steps = result.history.len();
    assert!(steps >= 3, "{steps} steps");
    let pvd = std::fs::read_to_string(out.join("fields.pvd")).unwrap();
    let files: Vec<String> = pvd.lines().filter_map(|l| attribute(l, "file")).collect();
    let mut expected: Vec<usize> = (1..=steps).filter(|s| s % 2 == 0).collect();
    if steps % 2 != 0 {
        expected.push(steps);
    }
    assert_eq!(files.len(), 2 * expected.len(), "{pvd}");
    for s in expected {
        for part in ["volume", "surface"] {
            let f = format!("fields/{part}_{s:04}.vtu");
            assert!(files.contains(&f), "{f} not in the pvd");
            assert!(out.join(&f).exists(), "{f} listed but missing");
        }
    }
}
