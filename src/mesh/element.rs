//! Reference elements: linear and quadratic tetrahedra and their boundary triangles.
//!
//! Internal node order (the VTK order, so cells are written to ParaView unpermuted):
//!
//! ```text
//!             3                       Tet10 mid-edge nodes
//!            /|\                      4: (0,1)   5: (1,2)   6: (0,2)
//!           / | \                     7: (0,3)   8: (1,3)   9: (2,3)
//!          7  |  9
//!         /   8   \                   barycentric L0 = 1 − ξ − η − ζ,
//!        /    |    \                  L1 = ξ, L2 = η, L3 = ζ
//!       0 ----|6--- 2   (6 between 0 and 2, behind)
//!        \    |    /
//!         4   |   5                   corner: N_i = L_i (2 L_i − 1)
//!          \  |  /                    edge (a,b): N = 4 L_a L_b
//!           \ | /
//!             1
//! ```
//!
//! gmsh numbers the last two mid-edge nodes the other way round — its node 8 sits on
//! edge (2,3) and node 9 on edge (1,3) — hence [`GMSH_TET10_TO_INTERNAL`]. The
//! 6-node triangle is ordered alike in gmsh and here: corners 0, 1, 2, then edges
//! (0,1), (1,2), (2,0). The mesh tests check the permutation on every cell of the
//! shipped meshes: each mid-edge node lies near the midpoint of its two corners.
//!
//! Elements are fully isoparametric: the geometry is interpolated with the same
//! quadratic functions as the displacement, so the curved edges of a sphere mesh are
//! represented (no straight-edge assumption).

/// Maximum nodes per cell of any supported kind.
pub const MAX_NODES: usize = 10;

/// `internal[i] = gmsh[GMSH_TET10_TO_INTERNAL[i]]`.
pub const GMSH_TET10_TO_INTERNAL: [usize; 10] = [0, 1, 2, 3, 4, 5, 6, 7, 9, 8];

/// Local mid-edge node `4 + k` sits on the corners `TET10_EDGES[k]`.
pub const TET10_EDGES: [(usize, usize); 6] = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)];

/// Local mid-edge node `3 + k` of a 6-node triangle sits on `TRI6_EDGES[k]`.
pub const TRI6_EDGES: [(usize, usize); 3] = [(0, 1), (1, 2), (2, 0)];

/// The kind of volume cell of a mesh (all cells of one mesh share it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum CellKind {
    Tet4,
    Tet10,
}

impl CellKind {
    pub fn nodes(self) -> usize {
        match self {
            CellKind::Tet4 => 4,
            CellKind::Tet10 => 10,
        }
    }

    /// Nodes of one boundary triangle of this kind of cell.
    pub fn face_nodes(self) -> usize {
        match self {
            CellKind::Tet4 => 3,
            CellKind::Tet10 => 6,
        }
    }

    /// Polynomial order of the shape functions.
    pub fn order(self) -> usize {
        match self {
            CellKind::Tet4 => 1,
            CellKind::Tet10 => 2,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            CellKind::Tet4 => "tet4",
            CellKind::Tet10 => "tet10",
        }
    }

    /// Shape functions at reference point `xi` (first `nodes()` entries are used).
    pub fn shape(self, xi: [f64; 3]) -> [f64; MAX_NODES] {
        let l = barycentric(xi);
        let mut n = [0.0; MAX_NODES];
        match self {
            CellKind::Tet4 => n[..4].copy_from_slice(&l),
            CellKind::Tet10 => {
                for i in 0..4 {
                    n[i] = l[i] * (2.0 * l[i] - 1.0);
                }
                for (k, &(a, b)) in TET10_EDGES.iter().enumerate() {
                    n[4 + k] = 4.0 * l[a] * l[b];
                }
            }
        }
        n
    }

    /// Reference gradients `∂N_a/∂ξ_j` at `xi`.
    pub fn shape_gradients(self, xi: [f64; 3]) -> [[f64; 3]; MAX_NODES] {
        // ∂L/∂ξ for L0..L3.
        const DL: [[f64; 3]; 4] = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let l = barycentric(xi);
        let mut g = [[0.0; 3]; MAX_NODES];
        match self {
            CellKind::Tet4 => g[..4].copy_from_slice(&DL),
            CellKind::Tet10 => {
                for i in 0..4 {
                    for j in 0..3 {
                        g[i][j] = (4.0 * l[i] - 1.0) * DL[i][j];
                    }
                }
                for (k, &(a, b)) in TET10_EDGES.iter().enumerate() {
                    for j in 0..3 {
                        g[4 + k][j] = 4.0 * (DL[a][j] * l[b] + l[a] * DL[b][j]);
                    }
                }
            }
        }
        g
    }

    /// Reference coordinates of the nodes.
    pub fn reference_nodes(self) -> Vec<[f64; 3]> {
        let corners = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let mut v = corners.to_vec();
        if self == CellKind::Tet10 {
            for &(a, b) in &TET10_EDGES {
                v.push([
                    0.5 * (corners[a][0] + corners[b][0]),
                    0.5 * (corners[a][1] + corners[b][1]),
                    0.5 * (corners[a][2] + corners[b][2]),
                ]);
            }
        }
        v
    }
}

fn barycentric(xi: [f64; 3]) -> [f64; 4] {
    [1.0 - xi[0] - xi[1] - xi[2], xi[0], xi[1], xi[2]]
}

/// Triangle shape functions (3 or 6 nodes) at `(ξ, η)`, with their reference gradients.
pub fn triangle_shape(nodes: usize, xi: [f64; 2]) -> ([f64; 6], [[f64; 2]; 6]) {
    const DL: [[f64; 2]; 3] = [[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]];
    let l = [1.0 - xi[0] - xi[1], xi[0], xi[1]];
    let mut n = [0.0; 6];
    let mut g = [[0.0; 2]; 6];
    if nodes == 3 {
        n[..3].copy_from_slice(&l);
        g[..3].copy_from_slice(&DL);
    } else {
        debug_assert_eq!(nodes, 6);
        for i in 0..3 {
            n[i] = l[i] * (2.0 * l[i] - 1.0);
            for j in 0..2 {
                g[i][j] = (4.0 * l[i] - 1.0) * DL[i][j];
            }
        }
        for (k, &(a, b)) in TRI6_EDGES.iter().enumerate() {
            n[3 + k] = 4.0 * l[a] * l[b];
            for j in 0..2 {
                g[3 + k][j] = 4.0 * (DL[a][j] * l[b] + l[a] * DL[b][j]);
            }
        }
    }
    (n, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    const KINDS: [CellKind; 2] = [CellKind::Tet4, CellKind::Tet10];
    const SAMPLES: [[f64; 3]; 4] = [[0.1, 0.2, 0.3], [0.25, 0.25, 0.25], [0.6, 0.1, 0.05], [0.0, 0.5, 0.5]];

    /// Requirement: N_a(x_b) = δ_ab (nodal interpolation).
    #[test]
    fn shape_functions_are_one_at_their_own_node_and_zero_at_the_others() {
        for kind in KINDS {
            for (b, xb) in kind.reference_nodes().into_iter().enumerate() {
                let n = kind.shape(xb);
                for a in 0..kind.nodes() {
                    let expected = if a == b { 1.0 } else { 0.0 };
                    assert!((n[a] - expected).abs() < 1e-15, "{kind:?} N{a}(x{b}) = {}", n[a]);
                }
            }
        }
    }

    /// Requirement: Σ N_a = 1 and Σ ∂N_a/∂ξ = 0 everywhere (partition of unity).
    #[test]
    fn shape_functions_are_a_partition_of_unity() {
        for kind in KINDS {
            for xi in SAMPLES {
                let n = kind.shape(xi);
                let g = kind.shape_gradients(xi);
                assert!((n[..kind.nodes()].iter().sum::<f64>() - 1.0).abs() < 1e-14);
                for j in 0..3 {
                    let s: f64 = g[..kind.nodes()].iter().map(|r| r[j]).sum();
                    assert!(s.abs() < 1e-14);
                }
            }
        }
    }

    /// Requirement: analytic gradients equal central finite differences (h = 1e-6,
    /// error O(h²) ≈ 1e-12 for these polynomials, so 1e-8 is a safe bound).
    #[test]
    fn shape_gradients_match_finite_differences() {
        let h = 1e-6;
        for kind in KINDS {
            for xi in SAMPLES {
                let g = kind.shape_gradients(xi);
                for j in 0..3 {
                    let mut xp = xi;
                    let mut xm = xi;
                    xp[j] += h;
                    xm[j] -= h;
                    let (np, nm) = (kind.shape(xp), kind.shape(xm));
                    for a in 0..kind.nodes() {
                        let fd = (np[a] - nm[a]) / (2.0 * h);
                        assert!((fd - g[a][j]).abs() < 1e-8, "{kind:?} dN{a}/dxi{j}");
                    }
                }
            }
        }
    }

    /// Requirement: the quadratic basis reproduces any quadratic field exactly.
    #[test]
    fn tet10_interpolates_quadratics_exactly() {
        let f =
            |x: [f64; 3]| 1.0 + 2.0 * x[0] - x[1] + 0.5 * x[2] + 3.0 * x[0] * x[1] - x[2] * x[2] + 0.7 * x[1] * x[2];
        let nodes = CellKind::Tet10.reference_nodes();
        for xi in SAMPLES {
            let n = CellKind::Tet10.shape(xi);
            let interp: f64 = (0..10).map(|a| n[a] * f(nodes[a])).sum();
            assert!((interp - f(xi)).abs() < 1e-14);
        }
    }

    /// Requirement: the triangle bases are interpolating partitions of unity with
    /// finite-difference-exact gradients.
    #[test]
    fn triangle_shapes_interpolate_and_differentiate() {
        let nodes6 = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]];
        for nn in [3, 6] {
            for (b, xb) in nodes6.iter().take(nn).enumerate() {
                let (n, _) = triangle_shape(nn, *xb);
                for (a, na) in n.iter().take(nn).enumerate() {
                    assert!((na - if a == b { 1.0 } else { 0.0 }).abs() < 1e-15);
                }
            }
            let xi = [0.2, 0.3];
            let (_, g) = triangle_shape(nn, xi);
            for j in 0..2 {
                let h = 1e-6;
                let (mut xp, mut xm) = (xi, xi);
                xp[j] += h;
                xm[j] -= h;
                let (np, _) = triangle_shape(nn, xp);
                let (nm, _) = triangle_shape(nn, xm);
                for a in 0..nn {
                    assert!(((np[a] - nm[a]) / (2.0 * h) - g[a][j]).abs() < 1e-8);
                }
            }
        }
    }
}
