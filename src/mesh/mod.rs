//! Meshes of the sphere octant: reading, checking and scaling.
//!
//! A mesh file describes the *unit* octant `{x, y, z ≥ 0, |x| ≤ 1}`; [`Mesh::load`]
//! reads it, checks that it really is that octant, and scales it by the particle
//! radius `R`. Physical groups (named, see `meshes/octant.py`):
//!
//! | name | dim | meaning |
//! |---|---|---|
//! | `particle` | 3 | the solid (optional name; any single volume group) |
//! | `symmetry_x`, `symmetry_y`, `symmetry_z` | 2 | the flat faces `x = 0`, `y = 0`, `z = 0` |
//! | `curved` | 2 | the spherical surface: contact candidate for all three punches |

pub mod element;
pub mod msh;
pub mod quadrature;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use element::CellKind;
use element::GMSH_TET10_TO_INTERNAL;

/// Tolerance (relative to the unit radius) for "on a plane" and "on the sphere".
pub const ON_SURFACE_TOL: f64 = 1e-6;

/// The boundary groups of the octant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum BoundaryGroup {
    /// The plane `x_axis = 0`, symmetry roller on that component.
    Symmetry(usize),
    /// The spherical surface.
    Curved,
}

impl BoundaryGroup {
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "symmetry_x" => BoundaryGroup::Symmetry(0),
            "symmetry_y" => BoundaryGroup::Symmetry(1),
            "symmetry_z" => BoundaryGroup::Symmetry(2),
            "curved" => BoundaryGroup::Curved,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            BoundaryGroup::Symmetry(0) => "symmetry_x",
            BoundaryGroup::Symmetry(1) => "symmetry_y",
            BoundaryGroup::Symmetry(_) => "symmetry_z",
            BoundaryGroup::Curved => "curved",
        }
    }

    pub const ALL: [BoundaryGroup; 4] =
        [BoundaryGroup::Symmetry(0), BoundaryGroup::Symmetry(1), BoundaryGroup::Symmetry(2), BoundaryGroup::Curved];
}

/// Why a mesh file was rejected.
#[derive(Debug, thiserror::Error)]
pub enum MeshErrorKind {
    #[error("cannot read: {0}")]
    Io(#[from] std::io::Error),
    #[error("neither a shipped mesh ({}) nor a file", shipped_names().join(", "))]
    UnknownName,
    #[error(transparent)]
    Syntax(#[from] msh::MshError),
    #[error("missing physical group '{0}' (expected symmetry_x, symmetry_y, symmetry_z, curved)")]
    MissingGroup(&'static str),
    #[error("unknown physical group '{name}' (dimension {dim}); expected symmetry_x, symmetry_y, symmetry_z, curved, particle")]
    UnknownGroup { name: String, dim: i32 },
    #[error("element {tag}: unsupported element type ({kind}); triaxfem needs 4- or 10-node tetrahedra with 3- or 6-node boundary triangles")]
    UnsupportedElement { tag: u64, kind: String },
    #[error("no tetrahedra in the file")]
    NoCells,
    #[error("mixed element orders: {0}")]
    MixedOrders(String),
    #[error("element {element}: references node {node}, which is not in $Nodes")]
    DanglingNode { element: u64, node: u64 },
    #[error("node {0} appears twice in $Nodes")]
    DuplicateNode(u64),
    #[error("element {element}: non-positive Jacobian determinant {det_j:.3e} (inverted or degenerate tetrahedron)")]
    InvertedElement { element: u64, det_j: f64 },
    #[error("not an octant of the unit sphere: node {node} at ({x:.6}, {y:.6}, {z:.6}) {why}")]
    NotOctant { node: u64, x: f64, y: f64, z: f64, why: &'static str },
    #[error("boundary triangle {element} in group '{group}' has node {node} that no tetrahedron uses")]
    OrphanFaceNode { element: u64, group: &'static str, node: u64 },
    #[error("boundary triangle {element} in group '{group}' is not a face of any tetrahedron (its nodes are not all in one cell)")]
    FaceNotOnCell { element: u64, group: &'static str },
    #[error("particle radius {} mm: must be in {RADIUS_RANGE_TEXT}", crate::config::fmt_num(*.0))]
    Radius(f64),
}

/// The particle radii a run accepts (mm): at 1e-300 and 1e300 mm the cells'
/// Jacobians underflow or overflow; 1e-6 and 1e6 mm (1 nm, 1 km) run to
/// ε = 0.03 on `coarse`.
pub const RADIUS_RANGE: std::ops::RangeInclusive<f64> = 1e-6..=1e6;

/// The text of [`RADIUS_RANGE_TEXT`] as a macro, for messages that are made by
/// `concat!` (a `&'static str`, as the material checks' are).
macro_rules! radius_range_text {
    () => {
        "[1e-6, 1e6] mm"
    };
}
pub(crate) use radius_range_text;

/// [`RADIUS_RANGE`] as the error messages write it.
pub const RADIUS_RANGE_TEXT: &str = radius_range_text!();

/// A mesh file that could not be used, with the file named.
#[derive(Debug, thiserror::Error)]
#[error("mesh {}: {kind}", path.display())]
pub struct MeshError {
    pub path: PathBuf,
    #[source]
    pub kind: MeshErrorKind,
}

/// A checked, scaled tetrahedral mesh of the octant.
#[derive(Debug, Clone)]
pub struct Mesh {
    /// Where the mesh came from (for the run record).
    pub source: PathBuf,
    /// FNV-1a 64-bit hash of the file's bytes, hex.
    pub hash: String,
    pub kind: CellKind,
    /// Particle radius the unit mesh was scaled by (mm).
    pub radius: f64,
    /// Node coordinates (mm).
    pub coords: Vec<[f64; 3]>,
    /// Cell connectivity, `kind.nodes()` entries per cell, internal node order.
    pub cells: Vec<usize>,
    /// gmsh element tag of each cell, for messages.
    pub cell_tags: Vec<u64>,
    /// gmsh node tag of each node, for messages.
    pub node_tags: Vec<u64>,
    /// Boundary triangles, `kind.face_nodes()` entries per face.
    pub faces: Vec<usize>,
    pub face_groups: Vec<BoundaryGroup>,
}

impl Mesh {
    pub fn n_nodes(&self) -> usize {
        self.coords.len()
    }

    pub fn n_cells(&self) -> usize {
        self.cell_tags.len()
    }

    pub fn n_faces(&self) -> usize {
        self.face_groups.len()
    }

    pub fn cell(&self, c: usize) -> &[usize] {
        let n = self.kind.nodes();
        &self.cells[c * n..(c + 1) * n]
    }

    pub fn face(&self, f: usize) -> &[usize] {
        let n = self.kind.face_nodes();
        &self.faces[f * n..(f + 1) * n]
    }

    /// Read a MSH 4.1 file of the unit octant and scale it to radius `radius` (mm).
    pub fn load(path: &Path, radius: f64) -> Result<Mesh, MeshError> {
        let wrap = |kind: MeshErrorKind| MeshError { path: path.to_path_buf(), kind };
        let bytes = std::fs::read(path).map_err(|e| wrap(e.into()))?;
        Self::from_bytes(&bytes, path, radius).map_err(wrap)
    }

    /// As [`Mesh::load`], from bytes already in memory (`path` is only recorded).
    pub fn from_bytes(bytes: &[u8], path: &Path, radius: f64) -> Result<Mesh, MeshErrorKind> {
        // Validated by the configuration too, but a checkpoint header reaches this
        // before any configuration check.
        if !RADIUS_RANGE.contains(&radius) {
            return Err(MeshErrorKind::Radius(radius));
        }
        let raw = msh::parse(bytes)?;
        let mut mesh = build(&raw, path)?;
        mesh.hash = format!("{:016x}", fnv1a(bytes));
        check_octant(&mut mesh)?;
        for x in &mut mesh.coords {
            for v in x.iter_mut() {
                *v *= radius;
            }
        }
        mesh.radius = radius;
        check_jacobians(&mesh)?;
        Ok(mesh)
    }

    /// Volume by quadrature of the isoparametric map (exact for the mesh's geometry:
    /// det J of a quadratic map is a cubic polynomial, integrated by a degree-3 rule).
    pub fn volume(&self) -> f64 {
        let rule = quadrature::tetrahedron(3);
        (0..self.n_cells())
            .map(|c| {
                rule.points
                    .iter()
                    .zip(&rule.weights)
                    .map(|(xi, w)| w * jacobian(self, c, *xi).determinant())
                    .sum::<f64>()
            })
            .sum()
    }

    /// Nodes that lie on a boundary group.
    pub fn group_nodes(&self, group: BoundaryGroup) -> Vec<usize> {
        let mut on = vec![false; self.n_nodes()];
        for f in 0..self.n_faces() {
            if self.face_groups[f] == group {
                for &n in self.face(f) {
                    on[n] = true;
                }
            }
        }
        (0..self.n_nodes()).filter(|&n| on[n]).collect()
    }
}

/// Jacobian `∂x/∂ξ` of cell `c` at reference point `xi` (columns: ∂x/∂ξ_j).
pub fn jacobian(mesh: &Mesh, c: usize, xi: [f64; 3]) -> nalgebra::Matrix3<f64> {
    let g = mesh.kind.shape_gradients(xi);
    let mut j = nalgebra::Matrix3::zeros();
    for (a, &node) in mesh.cell(c).iter().enumerate() {
        let x = mesh.coords[node];
        for r in 0..3 {
            for s in 0..3 {
                j[(r, s)] += x[r] * g[a][s];
            }
        }
    }
    j
}

/// FNV-1a, 64 bit: a stable fingerprint of a mesh file for run records.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn build(raw: &msh::RawMsh, path: &Path) -> Result<Mesh, MeshErrorKind> {
    // Physical names: every one must be known.
    for ((dim, _), name) in &raw.physical_names {
        let known = match dim {
            2 => BoundaryGroup::from_name(name).is_some(),
            3 => true,
            _ => false,
        };
        if !known {
            return Err(MeshErrorKind::UnknownGroup { name: name.clone(), dim: *dim });
        }
    }
    let group_of_entity = |tag: i32| -> Option<BoundaryGroup> {
        raw.entity_physicals.get(&(2, tag))?.iter().find_map(|p| {
            let name = raw.physical_names.get(&(2, *p))?;
            BoundaryGroup::from_name(name)
        })
    };

    let mut index: HashMap<u64, usize> = HashMap::with_capacity(raw.node_tags.len());
    for (i, &t) in raw.node_tags.iter().enumerate() {
        if index.insert(t, i).is_some() {
            return Err(MeshErrorKind::DuplicateNode(t));
        }
    }

    // Volume cells.
    let mut kind: Option<CellKind> = None;
    let mut file_cells: Vec<usize> = Vec::new();
    let mut cell_tags = Vec::new();
    for b in &raw.element_blocks {
        if b.entity_dim != 3 {
            continue;
        }
        let k = match b.element_type {
            4 => CellKind::Tet4,
            11 => CellKind::Tet10,
            t => {
                return Err(MeshErrorKind::UnsupportedElement {
                    tag: b.tags.first().copied().unwrap_or(0),
                    kind: msh::element_type_name(t),
                })
            }
        };
        if let Some(prev) = kind {
            if prev != k {
                return Err(MeshErrorKind::MixedOrders(format!("both {} and {} cells", prev.name(), k.name())));
            }
        }
        kind = Some(k);
        let npe = k.nodes();
        for (e, &tag) in b.tags.iter().enumerate() {
            let conn = &b.connectivity[e * npe..(e + 1) * npe];
            let mut local = [0usize; element::MAX_NODES];
            for (a, &node) in conn.iter().enumerate() {
                local[a] = *index.get(&node).ok_or(MeshErrorKind::DanglingNode { element: tag, node })?;
            }
            for i in 0..npe {
                let from = if k == CellKind::Tet10 { GMSH_TET10_TO_INTERNAL[i] } else { i };
                file_cells.push(local[from]);
            }
            cell_tags.push(tag);
        }
    }
    let kind = kind.ok_or(MeshErrorKind::NoCells)?;

    // Compact the nodes to those used by cells (gmsh may write geometry points).
    let mut new_id = vec![usize::MAX; raw.node_tags.len()];
    let mut coords = Vec::new();
    let mut node_tags = Vec::new();
    let cells: Vec<usize> = file_cells
        .iter()
        .map(|&i| {
            if new_id[i] == usize::MAX {
                new_id[i] = coords.len();
                coords.push(raw.node_coords[i]);
                node_tags.push(raw.node_tags[i]);
            }
            new_id[i]
        })
        .collect();

    // Cells of every node, to check that each boundary triangle is a cell's face
    // (contact and the symmetry rollers scatter face terms into cell blocks).
    let npc = kind.nodes();
    let mut node_cells: Vec<Vec<usize>> = vec![Vec::new(); coords.len()];
    for (c, cell) in cells.chunks_exact(npc).enumerate() {
        for &n in cell {
            node_cells[n].push(c);
        }
    }
    let on_one_cell = |face: &[usize]| {
        node_cells[face[0]].iter().any(|&c| face.iter().all(|n| cells[c * npc..(c + 1) * npc].contains(n)))
    };

    // Boundary triangles.
    let mut faces = Vec::new();
    let mut face_groups = Vec::new();
    let mut seen_groups = std::collections::HashSet::new();
    for b in &raw.element_blocks {
        match b.entity_dim {
            2 => {}
            0 | 1 => continue,
            3 => continue,
            _ => {
                return Err(MeshErrorKind::UnsupportedElement {
                    tag: b.tags.first().copied().unwrap_or(0),
                    kind: msh::element_type_name(b.element_type),
                })
            }
        }
        let want = match kind {
            CellKind::Tet4 => 2,
            CellKind::Tet10 => 9,
        };
        if b.element_type != want {
            let tag = b.tags.first().copied().unwrap_or(0);
            return Err(if matches!(b.element_type, 2 | 9) {
                MeshErrorKind::MixedOrders(format!(
                    "{} cells with {} boundary elements",
                    kind.name(),
                    msh::element_type_name(b.element_type)
                ))
            } else {
                MeshErrorKind::UnsupportedElement { tag, kind: msh::element_type_name(b.element_type) }
            });
        }
        let Some(group) = group_of_entity(b.entity_tag) else {
            continue;
        };
        seen_groups.insert(group);
        let npe = kind.face_nodes();
        for (e, &tag) in b.tags.iter().enumerate() {
            for &node in &b.connectivity[e * npe..(e + 1) * npe] {
                let i = *index.get(&node).ok_or(MeshErrorKind::DanglingNode { element: tag, node })?;
                if new_id[i] == usize::MAX {
                    return Err(MeshErrorKind::OrphanFaceNode { element: tag, group: group.name(), node });
                }
                faces.push(new_id[i]);
            }
            if !on_one_cell(&faces[faces.len() - npe..]) {
                return Err(MeshErrorKind::FaceNotOnCell { element: tag, group: group.name() });
            }
            face_groups.push(group);
        }
    }
    for g in BoundaryGroup::ALL {
        if !seen_groups.contains(&g) {
            return Err(MeshErrorKind::MissingGroup(g.name()));
        }
    }
    Ok(Mesh {
        source: path.to_path_buf(),
        hash: String::new(),
        kind,
        radius: 1.0,
        coords,
        cells,
        cell_tags,
        node_tags,
        faces,
        face_groups,
    })
}

/// The unit octant: all nodes in `x, y, z ≥ 0`, `|x| ≤ 1`; nodes of a symmetry group
/// on their plane, nodes of the curved group on the sphere. Coordinates within the
/// tolerance of a plane are snapped onto it (gmsh writes 1e-17 for 0).
fn check_octant(mesh: &mut Mesh) -> Result<(), MeshErrorKind> {
    let tol = ON_SURFACE_TOL;
    let bad = |mesh: &Mesh, n: usize, why: &'static str| {
        let x = mesh.coords[n];
        MeshErrorKind::NotOctant { node: mesh.node_tags[n], x: x[0], y: x[1], z: x[2], why }
    };
    for n in 0..mesh.n_nodes() {
        let x = mesh.coords[n];
        if x.iter().any(|&v| v < -tol) {
            return Err(bad(mesh, n, "has a negative coordinate"));
        }
        if (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() > 1.0 + tol {
            return Err(bad(
                mesh,
                n,
                "lies outside the unit sphere (meshes are unit-radius; R is applied at load time)",
            ));
        }
    }
    for f in 0..mesh.n_faces() {
        let group = mesh.face_groups[f];
        for a in 0..mesh.kind.face_nodes() {
            let n = mesh.face(f)[a];
            let x = mesh.coords[n];
            match group {
                BoundaryGroup::Symmetry(axis) => {
                    if x[axis].abs() > tol {
                        return Err(bad(mesh, n, "is in a symmetry group but off its plane"));
                    }
                    mesh.coords[n][axis] = 0.0;
                }
                BoundaryGroup::Curved => {
                    let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                    if (r - 1.0).abs() > tol {
                        return Err(bad(mesh, n, "is in group 'curved' but off the unit sphere"));
                    }
                }
            }
        }
    }
    // The extent must reach the unit sphere along each axis.
    for axis in 0..3 {
        let max = mesh.coords.iter().map(|x| x[axis]).fold(f64::MIN, f64::max);
        if (max - 1.0).abs() > 1e-3 {
            let n = mesh.coords.iter().position(|x| x[axis] == max).unwrap_or(0);
            return Err(bad(mesh, n, "is the farthest node along an axis, but not at radius 1"));
        }
    }
    Ok(())
}

/// Every cell must have a positive Jacobian determinant at its nodes and at the
/// quadrature points used by the solver.
fn check_jacobians(mesh: &Mesh) -> Result<(), MeshErrorKind> {
    let mut points = mesh.kind.reference_nodes();
    points.extend(quadrature::tetrahedron(2).points);
    let scale = mesh.radius.powi(3);
    for c in 0..mesh.n_cells() {
        for &xi in &points {
            let det_j = jacobian(mesh, c, xi).determinant();
            if det_j.is_nan() || det_j <= 1e-12 * scale {
                return Err(MeshErrorKind::InvertedElement { element: mesh.cell_tags[c], det_j });
            }
        }
    }
    Ok(())
}

/// The names of the shipped meshes, in [`SHIPPED`]'s order.
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(name, _)| *name).collect()
}

/// The shipped meshes, by name, embedded in the binary so that a run needs no files
/// beside it. `meshes/octant.py` regenerates them (see `meshes/README.md`).
pub const SHIPPED: [(&str, &[u8]); 5] = [
    ("coarse", include_bytes!("../../meshes/octant-coarse.msh")),
    ("medium", include_bytes!("../../meshes/octant-medium.msh")),
    ("paper", include_bytes!("../../meshes/octant-paper.msh")),
    ("graded", include_bytes!("../../meshes/octant-graded.msh")),
    ("graded-small", include_bytes!("../../meshes/octant-graded-small.msh")),
];

/// The default mesh of a run: `medium` (uniform R/12, 27 705 DOFs). `graded-small`
/// (graded toward the three contact poles, 25 164 DOFs) is faster and closer to a
/// finer mesh at ε = 0.05 but about 1 % low at D = 0.95, where `medium` is within
/// 0.35 % on average; neither is within 1 % everywhere (docs/verification.md,
/// "Mesh accuracy", the nine Paper III ratios).
pub const DEFAULT_MESH: &str = "medium";

impl Mesh {
    /// A shipped mesh by name (`coarse`, `medium`, `paper`, `graded`, `graded-small`),
    /// scaled to `radius`.
    pub fn shipped(name: &str, radius: f64) -> Option<Result<Mesh, MeshError>> {
        let (_, bytes) = SHIPPED.iter().find(|(n, _)| *n == name)?;
        let path = PathBuf::from(format!("meshes/octant-{name}.msh"));
        Some(Mesh::from_bytes(bytes, &path, radius).map_err(|kind| MeshError { path, kind }))
    }
}
