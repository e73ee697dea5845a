//! Finite-strain element kernels (issue 3): tangents against finite differences of
//! the residual, symmetry of the mean-dilatation tangent, and a homogeneous plastic
//! compression of a cube that must reproduce the material-point solution.

use std::collections::HashMap;

use nalgebra::Matrix3;
use triaxfem::config::MaterialParams;
use triaxfem::material::driver::{run_path, StrainPath};
use triaxfem::material::{Hardening, J2Hencky, J2State};
use triaxfem::mesh::element::{CellKind, TET10_EDGES};
use triaxfem::mesh::{BoundaryGroup, Mesh};
use triaxfem::solver::assembly::{apply_constraints, Assembler, Local, Tangent};
use triaxfem::solver::dofs::DofMap;
use triaxfem::solver::finite::{cell_kernel, CellModel, Element, Isa, MaterialPoint};
use triaxfem::solver::geometry::Geometry;
use triaxfem::solver::linear::{LinearSolver, Method};

fn ca() -> J2Hencky {
    MaterialParams::preset("ca").unwrap().model()
}

/// A committed state deep in the plastic range (ε̄p ≈ 0.3, rotated Cp⁻¹).
fn plastic_state(mat: &J2Hencky) -> J2State {
    let f = Matrix3::new(0.75, 0.1, 0.0, 0.05, 1.1, 0.02, 0.0, -0.03, 1.2);
    let mut st = J2State::default();
    for i in 1..=30 {
        let s = i as f64 / 30.0;
        st = mat.update(&(Matrix3::identity() + (f - Matrix3::identity()) * s), &st, false).unwrap().state;
    }
    st
}

/// Requirement: the element tangent equals central differences of the element
/// residual (h = 1e-7, relative error ≤ 1e-6 of the largest entry) for both
/// elements, on curved cells of the coarse sphere mesh, with a plastic committed
/// state and a finite displacement; the mean-dilatation tangent is symmetric; and
/// each kernel writes every entry of the stiffness buffer, which the assembler
/// does not zero.
#[test]
fn element_tangents_match_finite_differences_of_the_residual() {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let geo = Geometry::new(&mesh, 2);
    let mat = ca();
    let st = plastic_state(&mat);
    for element in [Element::MeanDilatation, Element::Standard] {
        let model = CellModel::new(&geo, &mat, element);
        for c in [0, 17, 555, mesh.n_cells() - 1] {
            let (k, n, max) = tangent_checked_against_finite_differences(&model, c, st);
            for i in 0..n {
                for j in 0..n {
                    let (a, b) = (k[i * n + j], k[j * n + i]);
                    assert!((a - b).abs() < 1e-9 * max, "{element:?} cell {c}: asymmetric ({i},{j})");
                }
            }
        }
    }
}

/// Requirement: the element kernel compiled for AVX2 (the one runs use where
/// the processor has it) gives the portable kernel's residual, tangent, trial
/// states and point outputs to the bit, on every cell of the coarse mesh, for
/// both elements, with and without the tangent, from a virgin and from a plastic
/// committed state; and each call runs the kernel it asks for (`cell_kernel`
/// says which ran), so the comparison is not of the portable kernel with
/// itself. (On a processor without AVX2 both calls run the portable kernel,
/// and say so.)
#[test]
fn the_avx2_kernel_gives_the_portable_kernels_results_to_the_bit() {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let geo = Geometry::new(&mesh, 2);
    let mat = ca();
    let nq = geo.n_quad();
    let n = 30;
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let point_bits = |p: &MaterialPoint| {
        let mut b = bits(p.trial.cp_inv.as_slice());
        b.push(p.trial.eqps.to_bits());
        b.extend(bits(p.output.cauchy.as_slice()));
        b.push(p.output.j.to_bits());
        b
    };
    eprintln!("AVX2 available: {}", Isa::Avx2.available());
    let mut plastic_cells = 0;
    for element in [Element::MeanDilatation, Element::Standard] {
        let model = CellModel::new(&geo, &mat, element);
        assert_eq!(model.isa, Isa::best());
        for committed in [J2State::default(), plastic_state(&mat)] {
            for c in 0..mesh.n_cells() {
                // A compression of 5 % along z that yields the virgin state, with a
                // non-affine part.
                let nodes = &mesh.cells[10 * c..10 * c + 10];
                let ue: Vec<f64> = (0..n)
                    .map(|d| {
                        let z = mesh.coords[nodes[d / 3]][2];
                        let affine = if d % 3 == 2 { -0.05 * z } else { 0.0 };
                        affine + 0.004 * (((d * 37 + c) % 17) as f64 / 17.0 - 0.5)
                    })
                    .collect();
                for tangent in [true, false] {
                    let run = |isa: Isa| {
                        let mut pts = vec![MaterialPoint { committed, trial: committed, ..Default::default() }; nq];
                        let mut local = Local::new(n);
                        let ran = cell_kernel(&CellModel { isa, ..model }, c, &ue, &mut pts, &mut local, tangent);
                        // The kernel asked for is the one that ran, where the processor
                        // runs it (asked of the standard library, not of `Isa::available`,
                        // so that a broken check cannot turn both calls portable).
                        let want = if isa == Isa::Avx2 && processor_has_avx2() { Isa::Avx2 } else { Isa::Portable };
                        assert_eq!(ran.unwrap(), want, "{element:?} cell {c}: the kernel that ran");
                        let stiffness = if tangent { bits(&local.stiffness) } else { Vec::new() };
                        (bits(&local.residual), stiffness, pts.iter().map(point_bits).collect::<Vec<_>>(), pts)
                    };
                    let (portable, avx2) = (run(Isa::Portable), run(Isa::Avx2));
                    assert_eq!(portable.0, avx2.0, "{element:?} cell {c}: residual");
                    assert_eq!(portable.1, avx2.1, "{element:?} cell {c}: tangent");
                    assert_eq!(portable.2, avx2.2, "{element:?} cell {c}: states and outputs");
                    if committed.eqps == 0.0 && portable.3.iter().any(|p| p.trial.eqps > 0.0) {
                        plastic_cells += 1;
                    }
                }
            }
        }
    }
    // The virgin state's displacements take some cells into the plastic range,
    // so the comparison covers both branches of the return map.
    assert!(plastic_cells > 0, "no cell yielded from the virgin state");
}

/// Whether this processor runs AVX2 code.
fn processor_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The local tangent of cell `c` (Tet10) at a finite displacement, committed
/// state `st`, after checking every entry against central differences of the
/// residual (h = 1e-7, error ≤ 1e-6 of the largest entry): `(K, 3n, max |K|)`.
fn tangent_checked_against_finite_differences<M: triaxfem::material::Material>(
    model: &CellModel<M>,
    c: usize,
    st: M::State,
) -> (Vec<f64>, usize, f64) {
    let npe = 10;
    let n = 3 * npe;
    let ue: Vec<f64> = (0..n).map(|d| 0.02 * (((d * 37 + c) % 17) as f64 / 17.0 - 0.5)).collect();
    let mut pts = vec![MaterialPoint { committed: st, trial: st, ..Default::default() }; model.geometry.n_quad()];
    // The kernel must write every stiffness entry (the assembler does not zero
    // the buffer): any entry left unwritten stays NaN and fails the comparison.
    let mut local = Local::new(n);
    local.stiffness.fill(f64::NAN);
    cell_kernel(model, c, &ue, &mut pts, &mut local, true).unwrap();
    let k = local.stiffness.clone();
    let max = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let h = 1e-7;
    for d in 0..n {
        let (mut up, mut um) = (ue.clone(), ue.clone());
        up[d] += h;
        um[d] -= h;
        let (mut lp, mut lm) = (Local::new(n), Local::new(n));
        cell_kernel(model, c, &up, &mut pts, &mut lp, false).unwrap();
        cell_kernel(model, c, &um, &mut pts, &mut lm, false).unwrap();
        for row in 0..n {
            let fd = (lp.residual[row] - lm.residual[row]) / (2.0 * h);
            let an = k[row * n + d];
            assert!((fd - an).abs() < 1e-6 * max, "{:?} cell {c} K[{row}][{d}]: {an} vs FD {fd}", model.element);
        }
    }
    (k, n, max)
}

/// Global tangent `k` and residual `r` at `u` (trial states into `points`).
fn assemble(asm: &Assembler, model: &CellModel, u: &[f64], points: &mut [MaterialPoint], k: &mut [f64], r: &mut [f64]) {
    asm.assemble(
        None,
        points,
        model.geometry.n_quad(),
        |c, pts, local| {
            let mut ue = [0.0; 30];
            asm.gather(c, u, &mut ue);
            cell_kernel(model, c, &ue, pts, local, true).map(|_| ())
        },
        Some(Tangent::Own(k)),
        r,
    )
    .map_err(|(c, e)| format!("cell {c}: {e}"))
    .unwrap();
}

/// A unit cube of n³ hexahedra, each split into six Tet10 (Kuhn), with the faces
/// x = 0, y = 0, z = 0 as symmetry groups.
fn cube(n: usize) -> Mesh {
    block([n, n, n], [1.0, 1.0, 1.0])
}

/// A box `[0, L_x] × [0, L_y] × [0, L_z]` of `n_x n_y n_z` hexahedra split into Tet10.
fn block(n: [usize; 3], len: [f64; 3]) -> Mesh {
    let id = |i: usize, j: usize, k: usize| (i * (n[1] + 1) + j) * (n[2] + 1) + k;
    let mut coords: Vec<[f64; 3]> = Vec::new();
    for i in 0..=n[0] {
        for j in 0..=n[1] {
            for k in 0..=n[2] {
                coords.push([
                    len[0] * i as f64 / n[0] as f64,
                    len[1] * j as f64 / n[1] as f64,
                    len[2] * k as f64 / n[2] as f64,
                ]);
            }
        }
    }
    let mut mid: HashMap<(usize, usize), usize> = HashMap::new();
    let mut midpoint = |a: usize, b: usize, coords: &mut Vec<[f64; 3]>| {
        let key = (a.min(b), a.max(b));
        *mid.entry(key).or_insert_with(|| {
            let (x, y) = (coords[a], coords[b]);
            coords.push([(x[0] + y[0]) / 2.0, (x[1] + y[1]) / 2.0, (x[2] + y[2]) / 2.0]);
            coords.len() - 1
        })
    };
    let mut cells = Vec::new();
    let mut faces = Vec::new();
    let mut groups = Vec::new();
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                for perm in [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
                    let mut p = [i, j, k];
                    let mut corners = vec![id(p[0], p[1], p[2])];
                    for &ax in &perm {
                        p[ax] += 1;
                        corners.push(id(p[0], p[1], p[2]));
                    }
                    // Orient positively.
                    let v = |a: usize| nalgebra::Vector3::from(coords[corners[a]]);
                    if (v(1) - v(0)).cross(&(v(2) - v(0))).dot(&(v(3) - v(0))) < 0.0 {
                        corners.swap(1, 2);
                    }
                    let mut cell = corners.clone();
                    for &(a, b) in &TET10_EDGES {
                        cell.push(midpoint(corners[a], corners[b], &mut coords));
                    }
                    for tri in [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]] {
                        for axis in 0..3 {
                            if tri.iter().all(|&t| coords[corners[t]][axis] == 0.0) {
                                let c3 = [corners[tri[0]], corners[tri[1]], corners[tri[2]]];
                                faces.extend(c3);
                                faces.push(midpoint(c3[0], c3[1], &mut coords));
                                faces.push(midpoint(c3[1], c3[2], &mut coords));
                                faces.push(midpoint(c3[2], c3[0], &mut coords));
                                groups.push(BoundaryGroup::Symmetry(axis));
                            }
                        }
                    }
                    cells.extend(cell);
                }
            }
        }
    }
    let ncells = cells.len() / 10;
    Mesh {
        source: "cube".into(),
        hash: String::new(),
        kind: CellKind::Tet10,
        radius: 1.0,
        node_tags: (1..=coords.len() as u64).collect(),
        coords,
        cells,
        cell_tags: (1..=ncells as u64).collect(),
        faces,
        face_groups: groups,
    }
}

/// Requirement: a cube of Tet10 under homogeneous plastic compression (symmetry
/// rollers on x = 0, y = 0, z = 0, the face z = 1 moved down, lateral faces free)
/// reproduces the material-point uniaxial solution (loaded along x there, along z
/// here; `triaxfem material --path
/// uniaxial`) at every quadrature point, to 1e-8 of σ_y, with the default
/// mean-dilatation element and with the plain one, up to a log strain of −0.4.
#[test]
fn cube_compression_reproduces_the_material_point_solution() {
    let mesh = cube(2);
    let geo = Geometry::new(&mesh, 2);
    let asm = Assembler::new(&mesh);
    let mut mat = ca();
    mat.hardening = Hardening::Ludwik { sigma_y0: 37.0, k: 20.0, n: 0.6 };
    let steps = 20;
    let eps_end: f64 = -0.4;
    let reference = run_path(&mat, StrainPath::Uniaxial, eps_end, steps).unwrap();
    for element in [Element::MeanDilatation, Element::Standard] {
        let model = CellModel::new(&geo, &mat, element);
        let mut dofs = DofMap::symmetry(&mesh);
        let top: Vec<usize> = (0..mesh.n_nodes()).filter(|&n| (mesh.coords[n][2] - 1.0).abs() < 1e-12).collect();
        for &n in &top {
            dofs.fixed[3 * n + 2] = true;
        }
        let ndof = asm.n_dofs();
        let mut solver = LinearSolver::new(&asm.pattern, None, Method::Cholesky, 1).unwrap();
        let mut points = vec![MaterialPoint::default(); mesh.n_cells() * geo.n_quad()];
        let mut u = vec![0.0; ndof];
        let mut k = vec![0.0; asm.pattern.nnz()];
        let mut r = vec![0.0; ndof];
        let mut u_prev = u.clone();
        for (step, refp) in reference.iter().enumerate() {
            let uz = refp.strain.exp() - 1.0;
            // Predictor: near-affine first guess (ν = 0.4), then linear extrapolation.
            let guess: Vec<f64> = if step == 0 {
                (0..ndof).map(|d| mesh.coords[d / 3][d % 3] * if d % 3 == 2 { uz } else { -0.4 * uz }).collect()
            } else {
                (0..ndof).map(|d| 2.0 * u[d] - u_prev[d]).collect()
            };
            u_prev = u.clone();
            u = guess;
            for &n in &top {
                u[3 * n + 2] = uz;
            }
            let mut converged = false;
            for _ in 0..20 {
                assemble(&asm, &model, &u, &mut points, &mut k, &mut r);
                let norm: f64 = r.iter().zip(&dofs.fixed).filter(|(_, &f)| !f).map(|(v, _)| v * v).sum::<f64>().sqrt();
                if norm < 1e-10 * 37.0 {
                    converged = true;
                    break;
                }
                let mut rhs: Vec<f64> = r.iter().map(|v| -v).collect();
                apply_constraints(&asm.pattern, &mut k, &mut rhs, &dofs.fixed);
                solver.factorize(&k).unwrap();
                solver.solve(&mut rhs).unwrap();
                for d in 0..ndof {
                    u[d] += rhs[d];
                }
            }
            assert!(converged, "{element:?} step {step} did not converge");
            for p in &mut points {
                p.committed = p.trial;
            }
            for p in &points {
                let s = p.output.cauchy;
                assert!(
                    (s[(2, 2)] - refp.cauchy[(0, 0)]).abs() < 1e-8 * 37.0,
                    "{element:?} step {step}: σzz {} vs {}, σxx {}, eqps {} vs {}",
                    s[(2, 2)],
                    refp.cauchy[(0, 0)],
                    s[(0, 0)],
                    p.committed.eqps,
                    refp.eqps
                );
                assert!(s[(0, 0)].abs() < 1e-8 * 37.0 && s[(1, 1)].abs() < 1e-8 * 37.0);
                assert!((p.committed.eqps - refp.eqps).abs() < 1e-9);
            }
        }
        assert!(points[0].committed.eqps > 0.3);
    }
}

/// Stiffness of a clamped–guided elastic beam: the face x = 0 clamped, every node of
/// the face x = L moved by `δ` in z (so the end cannot rotate), reaction / δ.
fn beam_stiffness(element: Element, nu: f64) -> f64 {
    beam_stiffness_on(element, nu, [10, 1, 2])
}

fn beam_stiffness_on(element: Element, nu: f64, cells: [usize; 3]) -> f64 {
    let (l, h) = (10.0, 1.0);
    let mesh = block(cells, [l, h, h]);
    let geo = Geometry::new(&mesh, 2);
    let asm = Assembler::new(&mesh);
    let mat = J2Hencky {
        elastic: triaxfem::material::IsotropicElastic::from_young_poisson(4000.0, nu),
        hardening: Hardening::perfectly_plastic(1e9),
    };
    let model = CellModel::new(&geo, &mat, element);
    let ndof = asm.n_dofs();
    let mut fixed = vec![false; ndof];
    let delta = 1e-4;
    let mut u = vec![0.0; ndof];
    for n in 0..mesh.n_nodes() {
        let x = mesh.coords[n][0];
        if x == 0.0 || x == l {
            for d in 0..3 {
                fixed[3 * n + d] = true;
            }
            if x == l {
                u[3 * n + 2] = delta;
            }
        }
    }
    let mut points = vec![MaterialPoint::default(); mesh.n_cells() * geo.n_quad()];
    let mut k = vec![0.0; asm.pattern.nnz()];
    let mut r = vec![0.0; ndof];
    let mut solver = LinearSolver::new(&asm.pattern, None, Method::Cholesky, 1).unwrap();
    for _ in 0..6 {
        assemble(&asm, &model, &u, &mut points, &mut k, &mut r);
        let mut rhs: Vec<f64> = r.iter().map(|v| -v).collect();
        apply_constraints(&asm.pattern, &mut k, &mut rhs, &fixed);
        solver.factorize(&k).unwrap();
        solver.solve(&mut rhs).unwrap();
        for d in 0..ndof {
            u[d] += rhs[d];
        }
    }
    // Reaction on the moved face = sum of internal forces of its z DOFs.
    let reaction: f64 = (0..mesh.n_nodes()).filter(|&n| mesh.coords[n][0] == l).map(|n| r[3 * n + 2]).sum();
    reaction / delta
}

/// Requirement (locking): a slender clamped–guided beam (L/h = 10, two Tet10 layers
/// through the thickness) bent at small strain, with ν = 0.3 and ν = 0.4999.
/// Timoshenko's stiffness `1 / (L³/12EI + L/(κGA))` barely depends on ν (−0.5 %
/// from 0.3 to 0.4999); the clamped ends, which stop the lateral contraction, add a
/// true 3D stiffening that the mean-dilatation element on a mesh twice as fine in
/// every direction puts at +3.2 %. Measured on the coarse beam: mean dilatation
/// +4.5 % (within 1.3 % of that reference), plain element +20 % — the volumetric
/// locking the default element avoids. Bounds: 3 % and 10 % from the reference.
#[test]
fn mean_dilatation_avoids_the_volumetric_locking_of_the_plain_element() {
    let ratio = |e| beam_stiffness(e, 0.4999) / beam_stiffness(e, 0.3);
    let md = ratio(Element::MeanDilatation);
    let plain = ratio(Element::Standard);
    eprintln!("stiffness ν=0.4999 / ν=0.3: mean dilatation {md:.4}, plain {plain:.4}");
    let (e, l, h): (f64, f64, f64) = (4000.0, 10.0, 1.0);
    let timoshenko = |nu: f64| {
        let g = e / (2.0 * (1.0 + nu));
        1.0 / (l * l * l / (12.0 * e * h.powi(4) / 12.0) + l / (5.0 / 6.0 * g * h * h))
    };
    eprintln!(
        "Timoshenko: {:.4} N/mm (ν = 0.3); FE mean dilatation {:.4}, plain {:.4}",
        timoshenko(0.3),
        beam_stiffness(Element::MeanDilatation, 0.3),
        beam_stiffness(Element::Standard, 0.3)
    );
    let fine = beam_stiffness_on(Element::MeanDilatation, 0.4999, [20, 2, 4])
        / beam_stiffness_on(Element::MeanDilatation, 0.3, [20, 2, 4]);
    eprintln!("fine mesh, mean dilatation: {fine:.4}");
    assert!((md - fine).abs() < 0.03, "mean dilatation: {md} vs reference {fine}");
    assert!(plain > fine + 0.10, "plain element: {plain} vs reference {fine}");
}

/// A compressible neo-Hookean solid plus a term that derives from no potential,
/// `P = μ F + c F e₁⊗e₂ + (λ ln J − μ) F⁻ᵀ`: its tangent `∂P/∂F` is not
/// major-symmetric (the extra term gives `A_iJkL = c δ_ik δ_J2 δ_L1`, whose
/// transpose differs). Its tangent is taken by central differences of `P`
/// (h = 1e-6, error ~1e-10 of the stress), so only the element is under test.
struct Skewed {
    mu: f64,
    lambda: f64,
    c: f64,
}

impl Skewed {
    fn stress(&self, f: &Matrix3<f64>) -> Matrix3<f64> {
        let j = f.determinant();
        let f_inv_t = f.try_inverse().unwrap().transpose();
        let mut p = f * self.mu + f_inv_t * (self.lambda * j.ln() - self.mu);
        for i in 0..3 {
            p[(i, 1)] += self.c * f[(i, 0)];
        }
        p
    }
}

impl triaxfem::material::Material for Skewed {
    type State = ();
    const STATE_VALUES: usize = 0;

    fn mirror_state(_: &(), _: &[usize; 3]) {}

    fn update(
        &self,
        f: &Matrix3<f64>,
        _: &(),
        want_tangent: bool,
    ) -> Result<triaxfem::material::Response<()>, triaxfem::material::MaterialFailure> {
        let j = f.determinant();
        if j <= 0.0 {
            return Err(triaxfem::material::MaterialFailure::NonPositiveJ { j });
        }
        let p = self.stress(f);
        let mut tangent = [[0.0; 9]; 9];
        if want_tangent {
            let h = 1e-6;
            for k in 0..3 {
                for l in 0..3 {
                    let (mut fp, mut fm) = (*f, *f);
                    fp[(k, l)] += h;
                    fm[(k, l)] -= h;
                    let d = (self.stress(&fp) - self.stress(&fm)) / (2.0 * h);
                    for i in 0..3 {
                        for jj in 0..3 {
                            tangent[3 * i + jj][3 * k + l] = d[(i, jj)];
                        }
                    }
                }
            }
        }
        let kirchhoff = p * f.transpose();
        Ok(triaxfem::material::Response {
            first_piola: p,
            kirchhoff,
            tangent,
            state: (),
            plastic: false,
            equivalent_stress: triaxfem::material::j2::von_mises(&kirchhoff),
        })
    }
    fn has_symmetric_tangent(&self) -> bool {
        false
    }
    fn equivalent_plastic_strain(_: &()) -> f64 {
        0.0
    }
    fn state_values(_: &(), _: &mut Vec<f64>) {}
    fn state_from_values(_: &[f64]) {}
    fn young_modulus(&self) -> f64 {
        self.mu * (3.0 * self.lambda + 2.0 * self.mu) / (self.lambda + self.mu)
    }
    fn initial_yield(&self) -> f64 {
        37.0
    }
}

fn skewed() -> Skewed {
    let e = triaxfem::material::IsotropicElastic::from_young_poisson(4000.0, 0.4);
    Skewed { mu: e.mu, lambda: e.lambda, c: 0.3 * e.mu }
}

/// Requirement: for a material whose tangent is not major-symmetric, both
/// elements fill the whole local tangent (both triangles, and the mean-dilatation
/// `dπ` with the left contraction `(F:Ā) g_b`), which then equals central
/// differences of the element residual to 1e-6 of its largest entry, on curved
/// cells with a finite displacement; the tangent is measurably non-symmetric, so
/// the test exercises that path.
#[test]
fn element_tangents_of_a_non_symmetric_material_match_finite_differences() {
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let geo = Geometry::new(&mesh, 2);
    let mat = skewed();
    for element in [Element::MeanDilatation, Element::Standard] {
        let model = CellModel::new(&geo, &mat, element);
        for c in [0, 17, 555, mesh.n_cells() - 1] {
            let (k, n, max) = tangent_checked_against_finite_differences(&model, c, ());
            let asymmetry = (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| (k[i * n + j] - k[j * n + i]).abs())
                .fold(0.0, f64::max);
            assert!(asymmetry > 1e-3 * max, "{element:?} cell {c}: the tangent should not be symmetric");
        }
    }
}

/// Requirement: a run with a non-symmetric material switches the solver to LU
/// (and off CG reuse, which needs a symmetric operator) and Newton keeps its
/// quadratic rate with the non-symmetric tangent: hydrostatic compression on
/// coarse to ε = 0.01, in every step, once the contact set has settled (ratio
/// below 1e-3), each residual ratio is below `100 r_k²` (pairs within 100× of the
/// 1e-12 round-off floor left out). A symmetrised tangent would converge linearly.
/// The material is anisotropic, so no mirror reduction is used.
#[test]
fn a_non_symmetric_material_runs_on_lu_with_quadratic_newton() {
    use triaxfem::solver::stepper::{Outcome, Simulation, SolverSettings, StopCriteria};
    let mesh = Mesh::shipped("coarse", 1.0).unwrap().unwrap();
    let settings = SolverSettings { max_step: 0.0025, ..Default::default() };
    let mut sim = Simulation::new(&mesh, skewed(), "5:5:5".parse().unwrap(), false, settings).unwrap();
    assert_eq!(sim.settings.method, Method::Lu);
    assert_eq!(sim.settings.krylov_max_iterations, 0);
    // Not isotropic: swapping two axes does not map its solutions onto solutions,
    // so 5:5:5 is solved on the whole octant (with the reduction Newton stalls at
    // a residual ratio of 3.4).
    assert_eq!(sim.symmetry_group().len(), 1, "no mirror reduction for an anisotropic material");
    let stop = StopCriteria::at_strain(0.01, 100);
    let mut traces = Vec::new();
    let outcome = sim.run(&stop, 0.0025, |s, _| {
        traces.push(s.newton_trace.clone());
        true
    });
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    let mut pairs = 0;
    for (step, t) in traces.iter().enumerate() {
        for w in t.windows(2) {
            // A converged ratio (at the floor) followed by a new Uzawa round is no pair.
            if w[0] < 1e-3 && w[0] > 1e-10 && w[1] > 1e-10 {
                pairs += 1;
                assert!(w[1] <= 100.0 * w[0] * w[0], "step {}: {:.2e} after {:.2e} ({t:?})", step + 1, w[1], w[0]);
            }
        }
    }
    assert!(pairs >= 2, "the asymptotic range was reached: {traces:?}");
}
