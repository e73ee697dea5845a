//! Quadrature rules on the reference tetrahedron and triangle.
//!
//! Reference tetrahedron: `{ξ, η, ζ ≥ 0, ξ + η + ζ ≤ 1}`, volume 1/6.
//! Reference triangle: `{ξ, η ≥ 0, ξ + η ≤ 1}`, area 1/2.
//! Weights sum to the reference measure, so `∫ f ≈ Σ w_q f(x_q) det J`.
//!
//! Exactness (the rule integrates every polynomial of total degree ≤ `degree`
//! exactly; the tests check each monomial against `a! b! c! / (a + b + c + 3)!`):
//!
//! | rule | points | degree |
//! |---|---|---|
//! | tetrahedron centroid | 1 | 1 |
//! | tetrahedron, symmetric (Keast 2) | 4 | 2 |
//! | tetrahedron, collapsed Gauss–Legendre (Stroud conical product) | n³ | 2n − 3 |
//! | triangle centroid | 1 | 1 |
//! | triangle, edge-interior (Strang–Fix) | 3 | 2 |
//! | triangle, Dunavant 4 | 6 | 4 |
//! | triangle, collapsed Gauss–Legendre | n² | 2n − 2 |

/// A quadrature rule: points in reference coordinates and their weights.
#[derive(Debug, Clone)]
pub struct Rule<const D: usize> {
    pub points: Vec<[f64; D]>,
    pub weights: Vec<f64>,
    /// Highest total polynomial degree integrated exactly.
    pub degree: usize,
}

impl<const D: usize> Rule<D> {
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
}

/// Gauss–Legendre points and weights on `[0, 1]` (n points, exact to degree 2n − 1).
///
/// Roots of `P_n` found by Newton from the Chebyshev-like guess
/// `cos(π (i + 3/4) / (n + 1/2))`, weights `2 / ((1 − x²) P_n'(x)²)` mapped to `[0, 1]`.
pub fn gauss_legendre_01(n: usize) -> (Vec<f64>, Vec<f64>) {
    assert!(n >= 1);
    let mut x = Vec::with_capacity(n);
    let mut w = Vec::with_capacity(n);
    for i in 0..n {
        let mut t = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            // Three-term recurrence for P_n(t) and its derivative.
            let (mut p0, mut p1) = (1.0, t);
            for k in 2..=n {
                let k = k as f64;
                let p2 = ((2.0 * k - 1.0) * t * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 1 { t } else { p1 };
            let pnm1 = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (t * pn - pnm1) / (t * t - 1.0);
            let dt = pn / dp;
            t -= dt;
            if dt.abs() < 1e-16 {
                break;
            }
        }
        let wt = 2.0 / ((1.0 - t * t) * dp * dp);
        x.push(0.5 * (1.0 - t));
        w.push(0.5 * wt);
    }
    (x, w)
}

/// Tetrahedron rule exact to at least `degree`.
pub fn tetrahedron(degree: usize) -> Rule<3> {
    match degree {
        0 | 1 => Rule { points: vec![[0.25; 3]], weights: vec![1.0 / 6.0], degree: 1 },
        2 => {
            // a = (5 + 3√5)/20, b = (5 − √5)/20
            let a = (5.0 + 3.0 * 5f64.sqrt()) / 20.0;
            let b = (5.0 - 5f64.sqrt()) / 20.0;
            Rule { points: vec![[b, b, b], [a, b, b], [b, a, b], [b, b, a]], weights: vec![1.0 / 24.0; 4], degree: 2 }
        }
        d => collapsed_tetrahedron((d + 3).div_ceil(2)),
    }
}

/// Stroud conical product rule: `ξ = u`, `η = v (1 − u)`, `ζ = w (1 − u)(1 − v)`,
/// Jacobian `(1 − u)² (1 − v)`, Gauss–Legendre in each of `u, v, w` (n points).
/// A monomial of degree p becomes degree p + 2 in u, so the rule is exact to 2n − 3.
pub fn collapsed_tetrahedron(n: usize) -> Rule<3> {
    let (x, w) = gauss_legendre_01(n);
    let mut points = Vec::with_capacity(n * n * n);
    let mut weights = Vec::with_capacity(n * n * n);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let (u, v, s) = (x[i], x[j], x[k]);
                points.push([u, v * (1.0 - u), s * (1.0 - u) * (1.0 - v)]);
                weights.push(w[i] * w[j] * w[k] * (1.0 - u).powi(2) * (1.0 - v));
            }
        }
    }
    Rule { points, weights, degree: 2 * n - 3 }
}

/// Triangle rule exact to at least `degree`.
pub fn triangle(degree: usize) -> Rule<2> {
    match degree {
        0 | 1 => Rule { points: vec![[1.0 / 3.0; 2]], weights: vec![0.5], degree: 1 },
        2 => Rule {
            points: vec![[1.0 / 6.0, 1.0 / 6.0], [2.0 / 3.0, 1.0 / 6.0], [1.0 / 6.0, 2.0 / 3.0]],
            weights: vec![1.0 / 6.0; 3],
            degree: 2,
        },
        3 | 4 => {
            let (a, wa) = (0.445_948_490_915_965, 0.223_381_589_678_011);
            let (b, wb) = (0.091_576_213_509_771, 0.109_951_743_655_322);
            Rule {
                points: vec![
                    [a, a],
                    [1.0 - 2.0 * a, a],
                    [a, 1.0 - 2.0 * a],
                    [b, b],
                    [1.0 - 2.0 * b, b],
                    [b, 1.0 - 2.0 * b],
                ],
                weights: vec![wa / 2.0, wa / 2.0, wa / 2.0, wb / 2.0, wb / 2.0, wb / 2.0],
                degree: 4,
            }
        }
        d => collapsed_triangle((d + 2).div_ceil(2)),
    }
}

/// Collapsed rule on the triangle: `ξ = u`, `η = v (1 − u)`, Jacobian `1 − u`; exact to 2n − 2.
pub fn collapsed_triangle(n: usize) -> Rule<2> {
    let (x, w) = gauss_legendre_01(n);
    let mut points = Vec::with_capacity(n * n);
    let mut weights = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            points.push([x[i], x[j] * (1.0 - x[i])]);
            weights.push(w[i] * w[j] * (1.0 - x[i]));
        }
    }
    Rule { points, weights, degree: 2 * n - 2 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn factorial(n: u32) -> f64 {
        (1..=n).map(f64::from).product()
    }

    /// Requirement: each tetrahedron rule integrates every monomial ξ^a η^b ζ^c with
    /// a + b + c ≤ degree exactly: ∫ = a! b! c! / (a + b + c + 3)!.
    #[test]
    fn tetrahedron_rules_are_exact_to_their_stated_degree() {
        for d in 1..=8 {
            let rule = tetrahedron(d);
            assert!(rule.degree >= d);
            for a in 0..=rule.degree as u32 {
                for b in 0..=(rule.degree as u32 - a) {
                    for c in 0..=(rule.degree as u32 - a - b) {
                        let exact = factorial(a) * factorial(b) * factorial(c) / factorial(a + b + c + 3);
                        let q: f64 = rule
                            .points
                            .iter()
                            .zip(&rule.weights)
                            .map(|(p, w)| w * p[0].powi(a as i32) * p[1].powi(b as i32) * p[2].powi(c as i32))
                            .sum();
                        assert!((q - exact).abs() < 1e-14, "deg {d}: ({a},{b},{c}) {q} vs {exact}");
                    }
                }
            }
        }
    }

    /// Requirement: the rules are not exact beyond their stated degree for the
    /// symmetric ones (the table above is tight), which guards against typos that
    /// accidentally give a different rule.
    #[test]
    fn symmetric_rules_degree_is_tight() {
        let rule = tetrahedron(2);
        let exact = factorial(3) / factorial(6);
        let q: f64 = rule.points.iter().zip(&rule.weights).map(|(p, w)| w * p[0].powi(3)).sum();
        assert!((q - exact).abs() > 1e-6);
    }

    /// Requirement: each triangle rule integrates ξ^a η^b (a + b ≤ degree) exactly:
    /// ∫ = a! b! / (a + b + 2)!.
    #[test]
    fn triangle_rules_are_exact_to_their_stated_degree() {
        for d in 1..=8 {
            let rule = triangle(d);
            assert!(rule.degree >= d);
            for a in 0..=rule.degree as u32 {
                for b in 0..=(rule.degree as u32 - a) {
                    let exact = factorial(a) * factorial(b) / factorial(a + b + 2);
                    let q: f64 = rule
                        .points
                        .iter()
                        .zip(&rule.weights)
                        .map(|(p, w)| w * p[0].powi(a as i32) * p[1].powi(b as i32))
                        .sum();
                    assert!((q - exact).abs() < 1e-13, "deg {d}: ({a},{b}) {q} vs {exact}");
                }
            }
        }
    }
}
