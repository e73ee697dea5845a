//! DOF numbering and constraints.
//!
//! Three displacement DOFs per node, `dof(node, i) = 3 node + i`. Constraints are
//! a fixed/free flag per DOF plus a prescribed value; they are applied to the
//! assembled system by value changes ([`super::assembly::apply_constraints`]), so
//! the sparsity pattern — and the symbolic factorisation — never changes.

use crate::mesh::{BoundaryGroup, Mesh};

#[derive(Debug, Clone)]
pub struct DofMap {
    pub fixed: Vec<bool>,
}

pub fn dof(node: usize, component: usize) -> usize {
    3 * node + component
}

impl DofMap {
    pub fn free(n_nodes: usize) -> Self {
        DofMap { fixed: vec![false; 3 * n_nodes] }
    }

    /// Symmetry rollers of the octant: `u_i = 0` on the plane `x_i = 0`.
    pub fn symmetry(mesh: &Mesh) -> Self {
        let mut map = Self::free(mesh.n_nodes());
        for axis in 0..3 {
            for n in mesh.group_nodes(BoundaryGroup::Symmetry(axis)) {
                map.fixed[dof(n, axis)] = true;
            }
        }
        map
    }

    pub fn n_dofs(&self) -> usize {
        self.fixed.len()
    }

    pub fn n_fixed(&self) -> usize {
        self.fixed.iter().filter(|&&f| f).count()
    }
}
