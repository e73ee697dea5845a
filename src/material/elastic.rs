//! Small-strain isotropic linear elasticity:
//! `σ = λ tr(ε) I + 2 μ ε`, `λ = E ν / ((1 + ν)(1 − 2ν))`, `μ = E / (2 (1 + ν))`.
//! Units: MPa.

/// Lamé constants of an isotropic elastic solid.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IsotropicElastic {
    pub lambda: f64,
    pub mu: f64,
}

impl IsotropicElastic {
    /// From Young's modulus `E` (MPa) and Poisson's ratio `ν` (validated by the caller:
    /// `E > 0`, `−1 < ν < 0.5`).
    pub fn from_young_poisson(young: f64, nu: f64) -> Self {
        IsotropicElastic { lambda: young * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), mu: young / (2.0 * (1.0 + nu)) }
    }

    /// Bulk modulus `K = λ + 2μ/3 = E / (3 (1 − 2ν))`.
    pub fn bulk(&self) -> f64 {
        self.lambda + 2.0 * self.mu / 3.0
    }

    /// Stress of a (symmetric) small strain.
    pub fn stress(&self, eps: &nalgebra::Matrix3<f64>) -> nalgebra::Matrix3<f64> {
        nalgebra::Matrix3::identity() * (self.lambda * eps.trace()) + eps * (2.0 * self.mu)
    }
}
