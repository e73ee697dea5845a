//! The sparse system's layout, owned by the solver: the node graph, the CSC
//! pattern of the DOF matrix, and the map that scatters face-local 3×3 blocks
//! (contact) into it.
//!
//! DOF `3 a + i` is component `i` of node `a`. The matrix is stored in compressed
//! sparse columns with the full (symmetric) node-graph pattern expanded to 3×3
//! blocks; within column `3 b + j` the rows of neighbour node `a` are the three
//! consecutive entries `col_ptr[3 b + j] + 3 k + (0, 1, 2)`, where `k` is the rank
//! of `a` among the (sorted) neighbours of `b`.

/// Node adjacency (two nodes are neighbours if a cell contains both); each list is
/// sorted and contains the node itself.
#[derive(Debug, Clone)]
pub struct NodeGraph {
    pub xadj: Vec<usize>,
    pub adj: Vec<usize>,
}

impl NodeGraph {
    pub fn from_cells(n_nodes: usize, cells: &[usize], nodes_per_cell: usize) -> Self {
        let mut lists: Vec<Vec<usize>> = vec![Vec::new(); n_nodes];
        for cell in cells.chunks_exact(nodes_per_cell) {
            for &a in cell {
                lists[a].extend_from_slice(cell);
            }
        }
        Self::from_lists(lists)
    }

    /// The graph whose vertex `a` has the neighbours `lists[a]` (in any order,
    /// repeats allowed; sorted and deduplicated here).
    pub fn from_lists(lists: Vec<Vec<usize>>) -> Self {
        let n_nodes = lists.len();
        let mut xadj = Vec::with_capacity(n_nodes + 1);
        let mut adj = Vec::new();
        xadj.push(0);
        for mut l in lists {
            l.sort_unstable();
            l.dedup();
            adj.extend(l);
            xadj.push(adj.len());
        }
        NodeGraph { xadj, adj }
    }

    pub fn n_nodes(&self) -> usize {
        self.xadj.len() - 1
    }

    pub fn neighbours(&self, a: usize) -> &[usize] {
        &self.adj[self.xadj[a]..self.xadj[a + 1]]
    }
}

/// CSC sparsity pattern of the DOF matrix (square, structurally symmetric, sorted rows).
#[derive(Debug, Clone)]
pub struct Pattern {
    pub n: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    /// Position of the diagonal entry of every column (found once, used by every
    /// constraint application).
    pub diag: Vec<usize>,
    /// Position of the first entry of every column whose row is in the lower
    /// half, `row ≥ n / 2` (the split of the two-thread [`Self::matvec`]).
    half: Vec<usize>,
}

impl Pattern {
    pub fn from_graph(graph: &NodeGraph) -> Self {
        let n_nodes = graph.n_nodes();
        let mut col_ptr = Vec::with_capacity(3 * n_nodes + 1);
        let mut row_idx = Vec::with_capacity(9 * graph.adj.len());
        col_ptr.push(0);
        for b in 0..n_nodes {
            for _j in 0..3 {
                for &a in graph.neighbours(b) {
                    row_idx.extend([3 * a, 3 * a + 1, 3 * a + 2]);
                }
                col_ptr.push(row_idx.len());
            }
        }
        Self::from_columns(3 * n_nodes, col_ptr, row_idx)
    }

    /// The pattern of `n` columns with (sorted) rows `row_idx[col_ptr[c]..col_ptr[c + 1]]`,
    /// every diagonal entry among them.
    pub fn from_columns(n: usize, col_ptr: Vec<usize>, row_idx: Vec<usize>) -> Self {
        let diag = (0..n)
            .map(|c| {
                col_ptr[c]
                    + row_idx[col_ptr[c]..col_ptr[c + 1]].binary_search(&c).expect("the diagonal is in the pattern")
            })
            .collect();
        let half =
            (0..n).map(|c| col_ptr[c] + row_idx[col_ptr[c]..col_ptr[c + 1]].partition_point(|&r| r < n / 2)).collect();
        Pattern { n, col_ptr, row_idx, diag, half }
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// For every entry `(row, col)`, the position of `(col, row)` (the pattern
    /// is structurally symmetric): what forms a matrix's symmetric part.
    pub fn transpose_positions(&self) -> Vec<usize> {
        (0..self.n)
            .flat_map(|col| (self.col_ptr[col]..self.col_ptr[col + 1]).map(move |p| (self.row_idx[p], col)))
            .map(|(row, col)| self.find(col, row).expect("the pattern is structurally symmetric"))
            .collect()
    }

    /// Index in the value array of entry (row, col), if it is in the pattern.
    pub fn find(&self, row: usize, col: usize) -> Option<usize> {
        let (s, e) = (self.col_ptr[col], self.col_ptr[col + 1]);
        self.row_idx[s..e].binary_search(&row).ok().map(|k| s + k)
    }

    /// `y = A x` for values in this pattern: every `y_r` summed from zero over the
    /// columns in order, `y_r = (…((A_r0 x_0 + A_r1 x_1) + A_r2 x_2) …)`. With two
    /// or more threads in the pool (and a matrix large enough to pay for it), the
    /// upper and lower halves of the rows are summed by two threads, each walking
    /// the columns in the same order over its own rows; so the sums, and the bits
    /// of `y`, are the same on any number of threads.
    pub fn matvec(&self, values: &[f64], x: &[f64], y: &mut [f64]) {
        /// Smaller systems stay on one thread. Measured on a banded matrix of 33
        /// entries per column (release build, two threads): the split loses
        /// below about 500 columns (24.6 against 20.6 µs at 256) and saves 30 %
        /// at 2 048 (92.5 against 132.9 µs).
        const PARALLEL_FROM: usize = 2048;
        let mid = self.n / 2;
        if self.n < PARALLEL_FROM || rayon::current_num_threads() < 2 {
            self.matvec_rows(values, x, (0, y), |c| (self.col_ptr[c], self.col_ptr[c + 1]));
            return;
        }
        let (upper, lower) = y.split_at_mut(mid);
        rayon::join(
            || self.matvec_rows(values, x, (0, upper), |c| (self.col_ptr[c], self.half[c])),
            || self.matvec_rows(values, x, (mid, lower), |c| (self.half[c], self.col_ptr[c + 1])),
        );
    }

    /// The rows `first..first + y.len()` of `A x` into `y`; `entries(c)` is the
    /// range of column `c`'s entries in those rows.
    fn matvec_rows(
        &self,
        values: &[f64],
        x: &[f64],
        (first, y): (usize, &mut [f64]),
        entries: impl Fn(usize) -> (usize, usize),
    ) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for col in 0..self.n {
            let (xc, (start, end)) = (x[col], entries(col));
            for p in start..end {
                y[self.row_idx[p] - first] += values[p] * xc;
            }
        }
    }
}

/// Two nodes of a boundary face that share no cell: the face's blocks are not in
/// the pattern (a mesh that `Mesh::load` accepted cannot have one).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("face {face}: nodes {a} and {b} share no cell, so the face is not a face of the mesh")]
pub struct FaceOffPattern {
    pub face: usize,
    pub a: usize,
    pub b: usize,
}

/// A face-local contribution: face `face` with nodes `nodes`, its residual `3n`
/// (node-major) and, optionally, its tangent `3n × 3n` (row-major).
#[derive(Debug, Clone, Copy)]
pub struct FaceLocal<'a> {
    pub face: usize,
    pub nodes: &'a [usize],
    pub residual: &'a [f64],
    pub tangent: Option<&'a [f64]>,
}

/// Where the 3×3 blocks of every node pair of a list of faces sit in a
/// [`Pattern`]: for face `f` and face nodes `(a, b)`, the rank of node `a` among
/// the neighbours of node `b`.
#[derive(Debug, Clone)]
pub struct FaceBlocks {
    nodes_per_face: usize,
    rank: Vec<u32>,
}

impl FaceBlocks {
    /// The map of `faces` (`nodes_per_face` node ids each) in the pattern of `graph`.
    pub fn new(graph: &NodeGraph, faces: &[usize], nodes_per_face: usize) -> Result<Self, FaceOffPattern> {
        let mut rank = Vec::with_capacity(faces.len() * nodes_per_face);
        for (f, nodes) in faces.chunks_exact(nodes_per_face).enumerate() {
            for &na in nodes {
                for &nb in nodes {
                    let k = graph.neighbours(nb).binary_search(&na).map_err(|_| FaceOffPattern {
                        face: f,
                        a: na,
                        b: nb,
                    })?;
                    rank.push(k as u32);
                }
            }
        }
        Ok(FaceBlocks { nodes_per_face, rank })
    }

    /// Add a face-local contribution to the global arrays.
    pub fn add(&self, pattern: &Pattern, local: &FaceLocal, matrix: Option<&mut [f64]>, residual: &mut [f64]) {
        let FaceLocal { face, nodes, residual: local_residual, tangent: local_tangent } = *local;
        let n = self.nodes_per_face;
        let ndof = 3 * n;
        for (a, &na) in nodes.iter().enumerate() {
            for j in 0..3 {
                residual[3 * na + j] += local_residual[3 * a + j];
            }
        }
        if let (Some(m), Some(k)) = (matrix, local_tangent) {
            let rank = &self.rank[face * n * n..(face + 1) * n * n];
            for (b, &nb) in nodes.iter().enumerate() {
                for l in 0..3 {
                    let col = pattern.col_ptr[3 * nb + l];
                    for a in 0..n {
                        let base = col + 3 * rank[a * n + b] as usize;
                        for j in 0..3 {
                            m[base + j] += k[(3 * a + j) * ndof + 3 * b + l];
                        }
                    }
                }
            }
        }
    }
}

/// No target: a local DOF whose row and column are left out (a fixed DOF of the
/// mirror-reduced system).
pub const NO_TARGET: u32 = u32::MAX;

/// Where the entries of element-local matrices go in the value array of another
/// [`Pattern`], one the element's DOFs map onto (the mirror-reduced system of
/// `solver::symmetry`, whose DOF `T(3 a + i)` stands for a whole orbit of octant
/// DOFs): local entry `(r, c)` of element `e` is added at the position stored
/// at `c · ndof + r` of `e`'s slot (column-major, so a local column's entries
/// are read in order), or dropped where a DOF has no target. Every mapped
/// element has the same number of nodes.
///
/// Assembling through this map sums `Tᵀ K_e T` straight into the target pattern,
/// without the octant matrix in between.
#[derive(Debug, Clone)]
pub struct LocalScatter {
    ndof: usize,
    /// The slot of each element in `columns` / `positions`, [`NO_TARGET`] for an
    /// element that is never added.
    slot: Vec<u32>,
    /// The target column of every local DOF, `ndof` per slot.
    columns: Vec<u32>,
    /// The target position of every local entry, `ndof²` per slot.
    positions: Vec<u32>,
}

impl LocalScatter {
    /// The map of `n_elements` elements into `pattern`: element `e`'s nodes are
    /// `nodes(e)` (`None`: never added), DOF `3 a + i` of the source numbering goes
    /// to `target(3 a + i)`. Every pair of target DOFs of one element must be in
    /// `pattern` (so it is for a pattern built from the source's node graph).
    pub fn new<'a>(
        pattern: &Pattern,
        n_elements: usize,
        nodes: impl Fn(usize) -> Option<&'a [usize]>,
        target: impl Fn(usize) -> Option<usize>,
    ) -> Self {
        let (mut slot, mut columns, mut positions) = (vec![NO_TARGET; n_elements], Vec::new(), Vec::new());
        let mut ndof = 0;
        let mut local: Vec<Option<usize>> = Vec::new();
        for (e, s) in slot.iter_mut().enumerate() {
            let Some(element) = nodes(e) else { continue };
            assert!(ndof == 0 || ndof == 3 * element.len(), "elements of one map have one size");
            ndof = 3 * element.len();
            *s = (columns.len() / ndof) as u32;
            local.clear();
            local.extend(element.iter().flat_map(|&a| (0..3).map(move |i| 3 * a + i)).map(&target));
            for &c in &local {
                columns.push(c.map_or(NO_TARGET, |c| c as u32));
            }
            for &c in &local {
                for &r in &local {
                    positions.push(match (r, c) {
                        (Some(r), Some(c)) => {
                            pattern.find(r, c).expect("an element's DOF pairs are in the target pattern") as u32
                        }
                        _ => NO_TARGET,
                    });
                }
            }
        }
        LocalScatter { ndof, slot, columns, positions }
    }

    /// Whether element `e` has a map.
    pub fn maps(&self, e: usize) -> bool {
        self.slot[e] != NO_TARGET
    }

    /// [`Self::add`] to every column: `values` is the whole target value array.
    pub fn add_all(&self, e: usize, local: &[f64], values: &mut [f64]) {
        self.add(e, local, (0, usize::MAX), 0, values);
    }

    /// Add element `e`'s local matrix `local` (row-major, `ndof × ndof`) to the
    /// target entries of the columns `c0..c1`, whose values are
    /// `values` (the target's value array from position `offset` on). Within an
    /// element, entries are added column by column, rows in order: a fixed order,
    /// so the sums do not depend on how the columns are split.
    pub fn add(&self, e: usize, local: &[f64], (c0, c1): (usize, usize), offset: usize, values: &mut [f64]) {
        debug_assert!(self.maps(e), "element {e} has no map");
        let s = self.slot[e] as usize;
        let n = self.ndof;
        let columns = &self.columns[s * n..(s + 1) * n];
        let positions = &self.positions[s * n * n..(s + 1) * n * n];
        for (c, &col) in columns.iter().enumerate() {
            if col == NO_TARGET || (col as usize) < c0 || col as usize >= c1 {
                continue;
            }
            for (r, &at) in positions[c * n..(c + 1) * n].iter().enumerate() {
                if at != NO_TARGET {
                    values[at as usize - offset] += local[r * n + c];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A banded node graph (each node a neighbour of the five before and after it)
    /// of `n_nodes` nodes, its pattern, pseudo-random values and a vector.
    fn banded(n_nodes: usize) -> (Pattern, Vec<f64>, Vec<f64>) {
        let lists = (0..n_nodes).map(|a| (a.saturating_sub(5)..(a + 6).min(n_nodes)).collect()).collect();
        let pattern = Pattern::from_graph(&NodeGraph::from_lists(lists));
        let mut next = crate::test_rng::uniform(0x9e37_79b9_7f4a_7c15);
        let values = (0..pattern.nnz()).map(|_| next()).collect();
        let x = (0..pattern.n).map(|_| next()).collect();
        (pattern, values, x)
    }

    /// Requirement: the mat-vec is `A x`, every `y_r` summed over the columns in
    /// order (the reference below, the serial product the code had before its
    /// rows were split), to the bit on one thread and on two, where the rows are
    /// split between the threads (a matrix above the size from which it runs in
    /// parallel) and also for a small one.
    #[test]
    fn the_matvec_is_a_times_x_with_the_same_bits_on_one_thread_and_two() {
        for n_nodes in [40, 1500] {
            let (pattern, values, x) = banded(n_nodes);
            let mut want = vec![0.0; pattern.n];
            for c in 0..pattern.n {
                for p in pattern.col_ptr[c]..pattern.col_ptr[c + 1] {
                    want[pattern.row_idx[p]] += values[p] * x[c];
                }
            }
            let on = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                let mut y = vec![f64::NAN; pattern.n];
                pool.install(|| pattern.matvec(&values, &x, &mut y));
                y
            };
            let bits = |y: &[f64]| y.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&on(1)), bits(&want), "{n_nodes} nodes, one thread");
            assert_eq!(bits(&on(2)), bits(&want), "{n_nodes} nodes, two threads");
        }
    }
}
