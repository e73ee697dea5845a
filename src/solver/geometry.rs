//! Geometry cache: reference-configuration shape-function gradients `∂N_a/∂X` and
//! integration weights `w_q det J` at every quadrature point of every cell,
//! computed once per mesh (the reference configuration never changes in a total
//! Lagrangian formulation).
//!
//! `∂N_a/∂X = J⁻ᵀ ∂N_a/∂ξ` with `J = ∂X/∂ξ = Σ_a X_a ⊗ ∂N_a/∂ξ` (isoparametric).

use rayon::prelude::*;

use crate::mesh::element::MAX_NODES;
use crate::mesh::quadrature::{self, Rule};
use crate::mesh::{jacobian, Mesh};

#[derive(Debug, Clone)]
pub struct Geometry {
    pub nodes_per_cell: usize,
    pub rule: Rule<3>,
    /// Shape function values at each quadrature point (same for all cells).
    pub shape: Vec<[f64; MAX_NODES]>,
    /// `[cell][q][a]` gradients, flattened.
    grads: Vec<[f64; 3]>,
    /// `[cell][q]` weights `w_q det J`.
    dv: Vec<f64>,
}

impl Geometry {
    /// Build the cache with a tetrahedron rule exact to `degree`.
    pub fn new(mesh: &Mesh, degree: usize) -> Self {
        let rule = quadrature::tetrahedron(degree);
        let npe = mesh.kind.nodes();
        let nq = rule.len();
        let ref_grads: Vec<_> = rule.points.iter().map(|&xi| mesh.kind.shape_gradients(xi)).collect();
        let shape = rule.points.iter().map(|&xi| mesh.kind.shape(xi)).collect();
        let per_cell: Vec<(Vec<[f64; 3]>, Vec<f64>)> = (0..mesh.n_cells())
            .into_par_iter()
            .map(|c| {
                let mut g = Vec::with_capacity(nq * npe);
                let mut dv = Vec::with_capacity(nq);
                for (q, xi) in rule.points.iter().enumerate() {
                    let j = jacobian(mesh, c, *xi);
                    let det = j.determinant();
                    // Mesh::load checked det J > 0 at these points for the standard
                    // rules; a custom rule on a bad cell would show up as NaN here.
                    let jinv_t =
                        j.try_inverse().map(|m| m.transpose()).unwrap_or(nalgebra::Matrix3::from_element(f64::NAN));
                    for a in 0..npe {
                        let r = nalgebra::Vector3::from(ref_grads[q][a]);
                        let x = jinv_t * r;
                        g.push([x[0], x[1], x[2]]);
                    }
                    dv.push(rule.weights[q] * det);
                }
                (g, dv)
            })
            .collect();
        let mut grads = Vec::with_capacity(mesh.n_cells() * nq * npe);
        let mut dv = Vec::with_capacity(mesh.n_cells() * nq);
        for (g, d) in per_cell {
            grads.extend(g);
            dv.extend(d);
        }
        Geometry { nodes_per_cell: npe, rule, shape, grads, dv }
    }

    pub fn n_quad(&self) -> usize {
        self.rule.len()
    }

    /// `∂N_a/∂X` of cell `c` at point `q`, one entry per node.
    pub fn grads(&self, c: usize, q: usize) -> &[[f64; 3]] {
        let npe = self.nodes_per_cell;
        let start = (c * self.n_quad() + q) * npe;
        &self.grads[start..start + npe]
    }

    /// `w_q det J` of cell `c` at point `q`.
    pub fn dv(&self, c: usize, q: usize) -> f64 {
        self.dv[c * self.n_quad() + q]
    }
}
