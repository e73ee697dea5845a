//! Mesh reader and reference-element requirements (issue 2).

use std::path::Path;

use triaxfem::mesh::element::TET10_EDGES;
use triaxfem::mesh::{BoundaryGroup, CellKind, Mesh, MeshErrorKind};

fn meshes_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("meshes")
}

fn read(name: &str) -> Vec<u8> {
    std::fs::read(meshes_dir().join(name)).unwrap()
}

fn load_bytes(bytes: &[u8]) -> Result<Mesh, MeshErrorKind> {
    Mesh::from_bytes(bytes, Path::new("test.msh"), 1.0)
}

/// Requirement: the curved isoparametric `paper` mesh has the volume of the octant,
/// π R³ / 6, to 1e-5 relative (for R = 1 and for the PTFE radius R = 0.8, which also
/// proves that the radius is applied at load time).
#[test]
fn paper_mesh_volume_matches_the_octant_to_1e_5() {
    for radius in [1.0, 0.8] {
        let mesh = Mesh::shipped("paper", radius).unwrap().unwrap();
        let exact = std::f64::consts::PI * radius.powi(3) / 6.0;
        let rel = (mesh.volume() - exact).abs() / exact;
        assert!(rel < 1e-5, "R = {radius}: relative volume error {rel:.3e}");
    }
}

/// Every shipped mesh: its name, the range its cell count is announced in, and the
/// FNV-1a hash of its bytes (`summary.json`'s `mesh.fnv1a64`) when the references
/// were made. One table, so that a mesh added to `SHIPPED` is missing from both
/// tests below or from neither, and the second says which.
const SHIPPED_MESHES: [(&str, usize, usize, &str); 5] = [
    ("coarse", 1500, 2500, "776b313a35c5180b"),
    ("medium", 4500, 7000, "0d2a34c90e780fe5"),
    ("paper", 15000, 17000, "2826c8cc2729d9db"),
    ("graded", 6000, 8000, "1c8f3c3a18d547bd"),
    ("graded-small", 4500, 6000, "e674efd24f2c53a8"),
];

/// Requirement: the shipped meshes are Tet10 with the announced sizes (Paper III used
/// about 16 000 tetrahedra) and all four boundary groups.
#[test]
fn shipped_meshes_load_with_all_groups() {
    for (name, min, max, _) in SHIPPED_MESHES {
        let mesh = Mesh::shipped(name, 1.0).unwrap().unwrap();
        assert_eq!(mesh.kind, CellKind::Tet10);
        assert!((min..max).contains(&mesh.n_cells()), "{name}: {} cells", mesh.n_cells());
        for g in BoundaryGroup::ALL {
            assert!(!mesh.group_nodes(g).is_empty(), "{name}: empty group {g:?}");
        }
    }
}

/// Requirement: the shipped meshes are the files the references and studies were
/// made on (`reference/fenicsx/`, `reference/mesh-convergence/`,
/// `reference/step-convergence/`, the regression fixtures): a regenerated or edited
/// mesh moves every force, so it must come with new references.
#[test]
fn the_shipped_meshes_are_the_ones_the_references_were_made_on() {
    let names: Vec<&str> = SHIPPED_MESHES.iter().map(|m| m.0).collect();
    assert_eq!(names, triaxfem::mesh::shipped_names(), "every shipped mesh is in the table");
    for (name, _, _, hash) in SHIPPED_MESHES {
        assert_eq!(Mesh::shipped(name, 1.0).unwrap().unwrap().hash, hash, "{name}");
    }
}

/// Requirement: the gmsh → internal Tet10 permutation is right: in every cell of every
/// shipped mesh each mid-edge node `4 + k` lies next to the midpoint of its edge
/// `TET10_EDGES[k]` (within a tenth of the edge length: curved edges bow out by
/// their sagitta h²/(8R), a few percent of h). A swapped pair of nodes would put
/// each on another edge, half an edge length or more from that edge's midpoint.
#[test]
fn tet10_node_permutation_matches_the_geometry() {
    for name in triaxfem::mesh::shipped_names() {
        let mesh = Mesh::shipped(name, 1.0).unwrap().unwrap();
        for c in 0..mesh.n_cells() {
            let cell = mesh.cell(c);
            let x = |i: usize| mesh.coords[cell[i]];
            for (k, &(a, b)) in TET10_EDGES.iter().enumerate() {
                let (xa, xb, xm) = (x(a), x(b), x(4 + k));
                let len = dist(xa, xb);
                let mid = [(xa[0] + xb[0]) / 2.0, (xa[1] + xb[1]) / 2.0, (xa[2] + xb[2]) / 2.0];
                assert!(
                    dist(mid, xm) < 0.1 * len,
                    "{name} cell {}: node {} off edge ({a},{b})",
                    mesh.cell_tags[c],
                    4 + k
                );
            }
        }
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Requirement: ASCII and binary MSH 4.1 give the same mesh.
#[test]
fn binary_and_ascii_files_give_the_same_mesh() {
    let a = Mesh::load(&meshes_dir().join("octant-coarse.msh"), 1.0).unwrap();
    let b = Mesh::load(&meshes_dir().join("octant-coarse-binary.msh"), 1.0).unwrap();
    assert_eq!(a.cells, b.cells);
    assert_eq!(a.faces, b.faces);
    assert_eq!(a.face_groups, b.face_groups);
    for (x, y) in a.coords.iter().zip(&b.coords) {
        // ASCII stores 16 significant digits, binary the exact double.
        assert!(dist(*x, *y) < 1e-15, "{x:?} vs {y:?}");
    }
}

/// Requirement: linear tetrahedra are read too, with 3-node boundary triangles.
#[test]
fn tet4_mesh_loads() {
    let mesh = Mesh::load(&meshes_dir().join("octant-coarse-tet4.msh"), 1.0).unwrap();
    assert_eq!(mesh.kind, CellKind::Tet4);
    assert_eq!(mesh.faces.len(), 3 * mesh.n_faces());
    // Straight-sided cells inscribe the sphere: a little less than π/6.
    let v = mesh.volume();
    assert!(v < std::f64::consts::PI / 6.0 && v > 0.97 * std::f64::consts::PI / 6.0, "{v}");
}

/// Requirement: the file name is in the message of every rejected mesh.
#[test]
fn load_errors_name_the_file() {
    let err = Mesh::load(Path::new("/nonexistent/octant.msh"), 1.0).unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("mesh /nonexistent/octant.msh: cannot read"), "{msg}");
}

// ---- malformed inputs: each check of the reader, with its message ----

fn coarse_text() -> String {
    String::from_utf8(read("octant-coarse.msh")).unwrap()
}

/// Replace the coordinate line of the node with gmsh tag `tag` in an ASCII file.
fn edit_node(text: &str, tag: usize, coords: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines.iter().position(|l| *l == "$Nodes").unwrap();
    let mut i = start + 2;
    loop {
        let head: Vec<usize> = lines[i].split_whitespace().map(|v| v.parse().unwrap()).collect();
        let n = head[3];
        let tags: Vec<usize> = lines[i + 1..i + 1 + n].iter().map(|l| l.trim().parse().unwrap()).collect();
        if let Some(k) = tags.iter().position(|&t| t == tag) {
            let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
            out[i + 1 + n + k] = coords.to_string();
            return out.join("\n") + "\n";
        }
        i += 1 + 2 * n;
    }
}

/// Coordinates of the node with gmsh tag `tag` in the shipped coarse mesh.
fn node_xyz(tag: u64) -> [f64; 3] {
    let m = load_bytes(&read("octant-coarse.msh")).unwrap();
    let i = m.node_tags.iter().position(|&t| t == tag).unwrap();
    m.coords[i]
}

/// Replace the line `n` lines after the line that starts with `marker`.
fn edit_line_after(text: &str, marker: &str, n: usize, f: impl Fn(&str) -> String) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let i = lines.iter().position(|l| l.starts_with(marker)).expect("marker") + n;
    let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    out[i] = f(lines[i]);
    out.join("\n") + "\n"
}

/// The line index (after `$Elements`) of the first element line of the 3D block.
fn first_tet_line(text: &str) -> usize {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines.iter().position(|l| *l == "$Elements").unwrap();
    let header = lines[start + 2..]
        .iter()
        .position(|l| {
            let p: Vec<&str> = l.split_whitespace().collect();
            p.len() == 4 && p[0] == "3" && p[2] == "11"
        })
        .unwrap();
    start + 2 + header + 1
}

fn err_text(bytes: &[u8]) -> String {
    load_bytes(bytes).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn rejects_unknown_physical_group() {
    let t = coarse_text().replace("2 4 \"curved\"", "2 4 \"lateral\"");
    assert_eq!(
        err_text(t.as_bytes()),
        "unknown physical group 'lateral' (dimension 2); expected symmetry_x, symmetry_y, symmetry_z, curved, particle"
    );
}

#[test]
fn rejects_missing_physical_group() {
    // Drop the name of group 3 and its use: the entity loses its physical tag.
    let t = coarse_text().replace("5\n2 1 \"symmetry_x\"", "4\n2 1 \"symmetry_x\"").replace("2 3 \"symmetry_z\"\n", "");
    let t = t.replace("2 3 \"symmetry_z\"", "");
    let lines: Vec<String> = t
        .lines()
        .map(|l| {
            // Surface entity lines with physical tag 3: "tag minx .. maxz 1 3 nb ..." → no physical.
            let p: Vec<&str> = l.split_whitespace().collect();
            if p.len() > 9 && p[7] == "1" && p[8] == "3" && !l.contains('"') {
                let mut q: Vec<&str> = p[..7].to_vec();
                q.push("0");
                q.extend_from_slice(&p[9..]);
                q.join(" ")
            } else {
                l.to_string()
            }
        })
        .collect();
    let t = lines.join("\n");
    assert_eq!(
        err_text(t.as_bytes()),
        "missing physical group 'symmetry_z' (expected symmetry_x, symmetry_y, symmetry_z, curved)"
    );
}

#[test]
fn rejects_unsupported_element_type() {
    // A single hexahedron: a valid MSH 4.1 file with a foreign element.
    let t = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 8 1 8\n3 1 0 8\n1\n2\n3\n4\n5\n6\n7\n8\n\
0 0 0\n1 0 0\n1 1 0\n0 1 0\n0 0 1\n1 0 1\n1 1 1\n0 1 1\n$EndNodes\n$Elements\n1 1 1 1\n3 1 5 1\n1 1 2 3 4 5 6 7 8\n$EndElements\n";
    assert_eq!(
        err_text(t.as_bytes()),
        "element 1: unsupported element type (8-node hexahedron); triaxfem needs 4- or 10-node tetrahedra with 3- or 6-node boundary triangles"
    );
}

#[test]
fn rejects_dangling_node_reference() {
    let t = coarse_text();
    let line = first_tet_line(&t);
    let lines: Vec<&str> = t.lines().collect();
    let tag = lines[line].split_whitespace().next().unwrap().to_string();
    let t = edit_line_after(&t, "$Elements", line - lines.iter().position(|l| *l == "$Elements").unwrap(), |l| {
        let mut p: Vec<String> = l.split_whitespace().map(String::from).collect();
        p[1] = "999999".into();
        p.join(" ")
    });
    assert_eq!(err_text(t.as_bytes()), format!("element {tag}: references node 999999, which is not in $Nodes"));
}

#[test]
fn rejects_inverted_element() {
    let t = coarse_text();
    let lines: Vec<&str> = t.lines().collect();
    let line = first_tet_line(&t);
    let tag = lines[line].split_whitespace().next().unwrap().to_string();
    let t = edit_line_after(&t, "$Elements", line - lines.iter().position(|l| *l == "$Elements").unwrap(), |l| {
        // Swap corners 1 and 2 and their edges (0,1)↔(0,2), (1,3)↔(2,3) in gmsh
        // order: a mirrored, negatively oriented cell.
        let mut p: Vec<String> = l.split_whitespace().map(String::from).collect();
        p.swap(2, 3);
        p.swap(5, 7);
        p.swap(9, 10);
        p.join(" ")
    });
    let msg = err_text(t.as_bytes());
    assert!(msg.starts_with(&format!("element {tag}: non-positive Jacobian determinant -")), "{msg}");
}

#[test]
fn rejects_a_mesh_that_is_not_an_octant() {
    // Move node 1 below the z = 0 plane.
    let t = edit_node(&coarse_text(), 1, "0.1 0.1 -0.5");
    let msg = err_text(t.as_bytes());
    assert!(
        msg.starts_with(
            "not an octant of the unit sphere: node 1 at (0.100000, 0.100000, -0.500000) has a negative coordinate"
        ),
        "{msg}"
    );

    // A sphere of radius 2 (a mesh in mm, not unit): every coordinate doubled.
    let t = coarse_text();
    let mut out = String::new();
    let mut in_nodes = false;
    for l in t.lines() {
        if l == "$Nodes" {
            in_nodes = true;
        } else if l == "$EndNodes" {
            in_nodes = false;
        }
        let p: Vec<&str> = l.split_whitespace().collect();
        if in_nodes && p.len() == 3 && p.iter().any(|s| s.contains('.') || s.contains('e')) {
            let v: Vec<String> = p.iter().map(|s| (s.parse::<f64>().unwrap() * 2.0).to_string()).collect();
            out.push_str(&v.join(" "));
        } else {
            out.push_str(l);
        }
        out.push('\n');
    }
    let msg = err_text(out.as_bytes());
    assert!(msg.contains("lies outside the unit sphere (meshes are unit-radius; R is applied at load time)"), "{msg}");
}

#[test]
fn rejects_a_node_of_the_curved_group_off_the_sphere() {
    // Pull a node of the curved surface inwards by 10 %.
    let mesh = load_bytes(&read("octant-coarse.msh")).unwrap();
    let on_sphere = mesh.group_nodes(BoundaryGroup::Curved)[0];
    let tag = mesh.node_tags[on_sphere];
    let x = node_xyz(tag);
    let t = edit_node(&coarse_text(), tag as usize, &format!("{} {} {}", 0.9 * x[0], 0.9 * x[1], 0.9 * x[2]));
    let msg = err_text(t.as_bytes());
    assert!(msg.contains("is in group 'curved' but off the unit sphere"), "{msg}");
}

#[test]
fn rejects_wrong_version_and_foreign_files() {
    let t = coarse_text().replacen("4.1 0 8", "2.2 0 8", 1);
    assert_eq!(
        err_text(t.as_bytes()),
        "unsupported MSH version 2.2 (triaxfem reads MSH 4.1; re-export with `-format msh41`)"
    );
    assert_eq!(err_text(b"ply\nformat ascii 1.0\n"), "line 1: expected $MeshFormat, found 'ply' (not an MSH file?)");
    assert_eq!(err_text(b"solid cube\n"), "line 1: expected $MeshFormat, found 'solid cube' (not an MSH file?)");
}

#[test]
fn rejects_truncated_files() {
    let bytes = read("octant-coarse.msh");
    let msg = err_text(&bytes[..bytes.len() / 2]);
    assert!(msg.starts_with("line ") && msg.contains("unexpected end of file"), "{msg}");
    let bin = read("octant-coarse-binary.msh");
    let msg = err_text(&bin[..bin.len() / 2]);
    assert!(msg.starts_with("byte "), "{msg}");
}

/// Requirement: a count in a header that the file cannot hold is rejected before
/// anything is allocated for it.
#[test]
fn rejects_huge_counts_without_allocating() {
    let t = coarse_text();
    let t = edit_line_after(&t, "$Nodes", 1, |_| "5 99999999999999 1 99999999999999".into());
    let msg = err_text(t.as_bytes());
    assert!(msg.contains("node count 99999999999999 is larger than the rest of the file can hold"), "{msg}");
}

/// Requirement: a boundary triangle that is not a face of any cell (here the first
/// triangle of `symmetry_x` with one corner moved to a far corner on the same
/// plane) is a one-line error naming the triangle, not a panic when the contact
/// surface or the rollers are set up.
#[test]
fn rejects_a_boundary_triangle_that_is_not_a_face_of_any_cell() {
    let t = coarse_text();
    let lines: Vec<&str> = t.lines().collect();
    let start = lines.iter().position(|l| *l == "$Elements").unwrap();
    let header: Vec<usize> = lines[start + 2].split_whitespace().map(|v| v.parse().unwrap()).collect();
    assert_eq!(header[..3], [2, 1, 9], "the first block is a triangle block");
    let count = header[3];
    let first: Vec<&str> = lines[start + 3].split_whitespace().collect();
    let last: Vec<&str> = lines[start + 2 + count].split_whitespace().collect();
    let mut edited: Vec<String> = first.iter().map(|s| s.to_string()).collect();
    edited[3] = last[1].to_string();
    let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    out[start + 3] = edited.join(" ");
    let msg = err_text((out.join("\n") + "\n").as_bytes());
    assert_eq!(
        msg,
        format!(
            "boundary triangle {} in group 'symmetry_x' is not a face of any tetrahedron (its nodes are not all in one cell)",
            first[0]
        )
    );
}

/// Requirement: a radius outside the accepted range, [1e-6, 1e6] mm (reachable
/// through an edited checkpoint header before any configuration check), is an
/// error naming it, not a panic or a failure blamed on a cell.
#[test]
fn rejects_a_radius_out_of_range_without_panicking() {
    for (r, shown) in
        [(0.0, "0"), (-1.0, "-1"), (f64::NAN, "NaN"), (f64::INFINITY, "inf"), (1e-300, "1e-300"), (1e300, "1e300")]
    {
        let err = Mesh::from_bytes(&read("octant-coarse.msh"), Path::new("coarse"), r).map(|_| ()).unwrap_err();
        assert_eq!(err.to_string(), format!("particle radius {shown} mm: must be in [1e-6, 1e6] mm"));
    }
    for r in [1e-6, 1e6] {
        assert!(Mesh::from_bytes(&read("octant-coarse.msh"), Path::new("coarse"), r).is_ok(), "{r}");
    }
}

/// Requirement: the pole-graded meshes (`meshes/octant.py --graded`, built from
/// the permuted fundamental domain like the uniform ones: the shipped `graded` and
/// `graded-small`) map onto themselves under every permutation
/// of the axes, node for node and cell for cell, so a hydrostatic run on them
/// solves the sixth of the system the mirror symmetry allows; and their curved
/// isoparametric cells fill the octant's volume π/6 to 1e-5.
#[test]
fn the_graded_meshes_are_exactly_symmetric_and_fill_the_octant() {
    use triaxfem::config::MaterialParams;
    use triaxfem::solver::stepper::{Simulation, SolverSettings};
    for name in ["graded", "graded-small"] {
        let mesh = Mesh::shipped(name, 1.0).unwrap().unwrap();
        let exact = std::f64::consts::PI / 6.0;
        assert!((mesh.volume() - exact).abs() < 1e-5 * exact, "{}: volume {}", mesh.source.display(), mesh.volume());
        let material = MaterialParams::preset("ca").unwrap().model();
        let sim = Simulation::new(&mesh, material, "5:5:5".parse().unwrap(), false, SolverSettings::default()).unwrap();
        assert_eq!(sim.symmetry_group().len(), 6, "{}: all six axis permutations", mesh.source.display());
    }
}
