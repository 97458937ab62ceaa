//! The P1/P1 element of the implicit schemes: linearised (Picard) matrix and right-hand side of
//! one simplex, in local unknowns `a * (N + 1) + c` (`c < N` a velocity component of node `a`,
//! `c = N` its pressure).
//!
//! Weak form on the element's current configuration (seed eqs. 4, 6-10), backward Euler:
//!
//! - momentum, test `w`: `rho (v - v_n) / dt . w + 2 mu~ dev(sym grad v) : grad w - p div w =
//!   rho b . w` (zero traction on the free surface is the natural condition, seed 3.5.1);
//! - continuity, test `q`: `q div v + q (p - p_n) / (K dt)` (the second term only when
//!   quasi-incompressible) `+ tau grad q . ((v - v_n) / dt + grad p / rho - b) = 0`, PSPG
//!   (Tezduyar 1992, as used in PFEM by Cremonesi et al. 2010, seed ref. 18) with
//!   `tau = s [(2 / dt)^2 + 9 (4 nu / h^2)^2]^(-1/2)`, `h` the diameter of the disc (ball) of the
//!   element's measure; there is no convective term in the Lagrangian frame.
//!
//! The mass is lumped (`rho |e| / (N + 1)` per node). The matrix has a positive definite
//! symmetric part (`[[A, -B^T], [B, C]]`), which keeps the LU pivots tame.

use pfem_core::math::Dim;

/// Largest local size: a tetrahedron's 4 nodes times 4 unknowns.
pub const MAX_LOCAL: usize = 16;

/// What the element kernel needs besides positions.
#[derive(Debug, Clone, Copy)]
pub struct ElementInput {
    /// Step size.
    pub dt: f64,
    /// BDF coefficient of the new value (1 for backward Euler).
    pub a0: f64,
    /// Density.
    pub rho: f64,
    /// Apparent viscosity.
    pub mu: f64,
    /// Inverse bulk modulus (0: incompressible).
    pub inv_bulk: f64,
    /// Body force per unit mass.
    pub body: [f64; 3],
    /// Scale of tau.
    pub stab: f64,
    /// Time scale of tau (normally `dt`).
    pub tau_time: f64,
    /// Per node: the history part of the velocity time derivative, `dv/dt = (a0 v - hist) / dt`
    /// (for backward Euler `hist = v_n`).
    pub v_hist: [[f64; 3]; 4],
    /// Per node: `Some(its own motion)` at a free-slip wall's particle, whose velocity unknown
    /// is the fluid's sliding past it. The mesh moves with the particle, so the Galerkin
    /// divergence (the elements' change of measure) takes the motion there; the momentum and
    /// the PSPG acceleration take the fluid's velocity, and its momentum the pressure in
    /// gradient form, `int N grad p`.
    pub motion: [Option<[f64; 3]>; 4],
    /// Per node: the pressure at the start of the step (quasi-incompressible). The continuity
    /// constrains the divergence of the whole displacement rate `a0 (x - x_n) / dt`, so the
    /// pressure's rate is taken the same way, `a0 (p - p_n) / dt`: the step's pressure change
    /// is `-K` times its volume strain, the equation of state over the step's actual motion.
    /// (BDF2 on the pressure, `(a0 p - hist) / dt`, against that rate adds a third of the last
    /// step's change to each step's: the heated cavity's acoustic modes grew from it until the
    /// mesh tangled.)
    pub p_start: [f64; 4],
    /// Per node: the part of the step's displacement rate that is history, `(x - x_n) / dt =
    /// (v + d_hist) / a0` (zero for backward Euler); the continuity constrains the divergence
    /// of the whole rate.
    pub d_hist: [[f64; 3]; 4],
    /// A flat element (see [`flat`]): only its measure's rate and its pressure's work on it
    /// are assembled.
    pub flat: bool,
}

/// Element geometry: shape-function gradients and measure.
pub struct Geometry {
    /// Gradients of the V shape functions.
    pub grad: [[f64; 3]; 4],
    /// Measure (area, volume), signed.
    pub measure: f64,
    /// `measure * grad`, computed without the division, so finite for a flat simplex: the
    /// derivative of the measure with respect to each node (a facet's area vector over N).
    pub measure_grad: [[f64; 3]; 4],
}

/// Gradients and measure from node positions (`x[a][k]`).
pub fn geometry<D: Dim>(x: &[[f64; 3]]) -> Geometry {
    let mut grad = [[0.0; 3]; 4];
    let mut measure_grad = [[0.0; 3]; 4];
    let measure;
    if D::N == 2 {
        let (a, b, c) = (x[0], x[1], x[2]);
        let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
        measure = 0.5 * det;
        let inv = 1.0 / det;
        grad[0] = [(b[1] - c[1]) * inv, (c[0] - b[0]) * inv, 0.0];
        grad[1] = [(c[1] - a[1]) * inv, (a[0] - c[0]) * inv, 0.0];
        grad[2] = [(a[1] - b[1]) * inv, (b[0] - a[0]) * inv, 0.0];
        measure_grad[0] = [0.5 * (b[1] - c[1]), 0.5 * (c[0] - b[0]), 0.0];
        measure_grad[1] = [0.5 * (c[1] - a[1]), 0.5 * (a[0] - c[0]), 0.0];
        measure_grad[2] = [0.5 * (a[1] - b[1]), 0.5 * (b[0] - a[0]), 0.0];
    } else {
        let e = |i: usize| [x[i][0] - x[0][0], x[i][1] - x[0][1], x[i][2] - x[0][2]];
        let (e1, e2, e3) = (e(1), e(2), e(3));
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        };
        let c23 = cross(e2, e3);
        let det = e1[0] * c23[0] + e1[1] * c23[1] + e1[2] * c23[2];
        measure = det / 6.0;
        let inv = 1.0 / det;
        // Rows of the inverse Jacobian: the gradients of nodes 1, 2, 3.
        let c31 = cross(e3, e1);
        let c12 = cross(e1, e2);
        for k in 0..3 {
            grad[1][k] = c23[k] * inv;
            grad[2][k] = c31[k] * inv;
            grad[3][k] = c12[k] * inv;
            grad[0][k] = -(grad[1][k] + grad[2][k] + grad[3][k]);
            measure_grad[1][k] = c23[k] / 6.0;
            measure_grad[2][k] = c31[k] / 6.0;
            measure_grad[3][k] = c12[k] / 6.0;
            measure_grad[0][k] = -(c23[k] + c31[k] + c12[k]) / 6.0;
        }
    }
    Geometry { grad, measure, measure_grad }
}

/// Positions of the nodes `ids` of an element, from the per-particle positions `x`.
pub fn gather<D: Dim>(ids: &[u32], x: &[[f64; 3]]) -> [[f64; 3]; 4] {
    let mut xe = [[0.0; 3]; 4];
    for (a, &v) in ids.iter().enumerate() {
        xe[a] = x[v as usize];
    }
    xe
}

/// Node positions half way between two configurations of an element (the mid-step geometry
/// of the continuity's Galerkin term).
pub fn midpoints(a: &[[f64; 3]; 4], b: &[[f64; 3]; 4]) -> [[f64; 3]; 4] {
    let mut m = [[0.0; 3]; 4];
    for (node, (p, q)) in m.iter_mut().zip(a.iter().zip(b)) {
        for k in 0..3 {
            node[k] = 0.5 * (p[k] + q[k]);
        }
    }
    m
}

/// Whether the simplex `ids` has a non-positive (or undefined) measure at positions `x`.
pub fn inverted<D: Dim>(ids: &[u32], x: &[[f64; 3]]) -> bool {
    let m = geometry::<D>(&gather::<D>(ids, x)[..D::V]).measure;
    m.is_nan() || m <= 0.0
}

/// Smallest height of a simplex: `N |e| / (largest facet measure)`, the length in the acoustic
/// and viscous time-step limits.
pub fn min_height<D: Dim>(x: &[[f64; 3]]) -> f64 {
    let m = geometry::<D>(x).measure.abs();
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let mut facet: f64 = 0.0;
    for skip in 0..D::V {
        let f: Vec<[f64; 3]> = (0..D::V).filter(|&k| k != skip).map(|k| x[k]).collect();
        let area = if D::N == 2 {
            let d = sub(f[1], f[0]);
            d[0].hypot(d[1])
        } else {
            let (u, w) = (sub(f[1], f[0]), sub(f[2], f[0]));
            let c = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
            0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
        };
        facet = facet.max(area);
    }
    D::N as f64 * m / facet
}

/// Shape quality of the simplex `ids` at positions `x`: smallest height over longest edge
/// (0 for a flat simplex, 0.87 for an equilateral triangle).
pub fn quality<D: Dim>(ids: &[u32], x: &[[f64; 3]]) -> f64 {
    let xe = gather::<D>(ids, x);
    let mut longest: f64 = 0.0;
    for a in 0..D::V {
        for b in a + 1..D::V {
            let d: f64 = (0..3).map(|k| (xe[a][k] - xe[b][k]).powi(2)).sum();
            longest = longest.max(d.sqrt());
        }
    }
    if longest == 0.0 { 0.0 } else { min_height::<D>(&xe[..D::V]) / longest }
}

/// Whether the simplex `ids` is a flat tetrahedron at positions `x`
/// ([`pfem_core::math::flat_tetrahedron`], radius ratio below 1e-2): four nearly coplanar
/// particles, which a lattice fill makes everywhere (its cubes' faces and diagonal planes are
/// co-circular, and round-off picks the Delaunay cells there). Its viscous and PSPG integrals
/// grow as 1/measure and mean nothing; but it cannot be left out either: its two sides triangulate
/// the same quadrilateral differently, so without it the mesh is not conforming and the crack's
/// faces carry spurious pressure forces (a tank at rest moved at 0.16 m/s after one step). So a
/// flat element keeps only the terms that stay finite as it flattens: the rate of its measure
/// (continuity) and the pressure's work on it (momentum), through `measure_grad`. Triangles
/// never need this (a dropped one leaves a conforming hole), so 2D is untouched.
pub fn flat<D: Dim>(ids: &[u32], x: &[[f64; 3]]) -> bool {
    if D::N != 3 {
        return false;
    }
    let p: [D::Point; 4] = std::array::from_fn(|a| D::point(&x[ids[a] as usize][..D::N]));
    pfem_core::math::flat_tetrahedron::<D>(&[&p[0], &p[1], &p[2], &p[3]])
}

/// [`flat`] for each of `elements` at positions `x`.
pub fn flat_flags<D: Dim, S: AsRef<[u32]>>(elements: &[S], x: &[[f64; 3]]) -> Vec<bool> {
    elements.iter().map(|el| flat::<D>(el.as_ref(), x)).collect()
}

/// The first of `elements` that is not flat and has a non-positive measure at positions `x`.
pub fn first_inverted<D: Dim, S: AsRef<[u32]>>(elements: &[S], flat: &[bool], x: &[[f64; 3]]) -> Option<usize> {
    elements.iter().zip(flat).position(|(el, &f)| !f && inverted::<D>(el.as_ref(), x))
}

/// Element size for tau: the diameter of the disc (2D) or ball (3D) of the element's measure.
pub fn size<D: Dim>(measure: f64) -> f64 {
    let m = measure.abs();
    if D::N == 2 {
        2.0 * (m / std::f64::consts::PI).sqrt()
    } else {
        2.0 * (3.0 * m / (4.0 * std::f64::consts::PI)).cbrt()
    }
}

/// PSPG parameter.
pub fn tau_pspg(dt: f64, nu: f64, h: f64, scale: f64) -> f64 {
    let a = 2.0 / dt;
    let b = 4.0 * nu / (h * h);
    scale / (a * a + 9.0 * b * b).sqrt()
}

/// Velocity gradient `l[i][j] = d v_i / d x_j` of an element from its nodal velocities.
pub fn velocity_gradient<D: Dim>(g: &Geometry, v: &[[f64; 3]]) -> [[f64; 3]; 3] {
    let mut l = [[0.0; 3]; 3];
    for (a, va) in v.iter().enumerate().take(D::V) {
        for i in 0..D::N {
            for j in 0..D::N {
                l[i][j] += va[i] * g.grad[a][j];
            }
        }
    }
    l
}

/// Strain-rate norm `sqrt(eps:eps / 2)` of the deviatoric strain rate (seed eqs. 9, 16).
pub fn strain_rate_norm<D: Dim>(g: &Geometry, v: &[[f64; 3]]) -> f64 {
    let l = velocity_gradient::<D>(g, v);
    let div: f64 = (0..D::N).map(|i| l[i][i]).sum();
    let mut s = 0.0;
    for i in 0..3 {
        for j in 0..3 {
            let e = 0.5 * (l[i][j] + l[j][i]) - if i == j { div / 3.0 } else { 0.0 };
            s += e * e;
        }
    }
    (0.5 * s).sqrt()
}

/// Fills the element matrix `k` (row-major, `s x s` with `s = (N + 1) V`) and vector `f`.
///
/// `mid` is the element at mid-step, `(x_n + x)/2`: the Galerkin divergence `q div v` is
/// integrated there. In 2D the area is quadratic in the positions, so `|e(x_n + dt v)| -
/// |e(x_n)| = dt int_{e(mid)} div v` exactly, and the continuity rows (whose PSPG parts sum to
/// zero over the nodes) then conserve the meshed volume exactly over a step; in 3D the error is
/// O(dt^3) instead of the O(dt^2) of integrating on either end.
pub fn picard<D: Dim>(g: &Geometry, mid: &Geometry, inp: &ElementInput, k: &mut [f64], f: &mut [f64]) {
    let (n, nv) = (D::N, D::V);
    let s = (n + 1) * nv;
    k[..s * s].iter_mut().for_each(|x| *x = 0.0);
    f[..s].iter_mut().for_each(|x| *x = 0.0);
    let vol = g.measure.abs();
    let share = vol / nv as f64;
    let share_mid = mid.measure.abs() / nv as f64;
    let (dt, a0) = (inp.dt, inp.a0);
    let h = size::<D>(vol);
    let tau = if inp.flat { 0.0 } else { tau_pspg(inp.tau_time, inp.mu / inp.rho, h, inp.stab) };
    // `share * grad`, and at mid-step, finite for a flat element.
    let share_grad =
        |a: usize, i: usize| if inp.flat { g.measure_grad[a][i] / nv as f64 } else { share * g.grad[a][i] };
    let share_grad_mid =
        |a: usize, i: usize| if inp.flat { mid.measure_grad[a][i] / nv as f64 } else { share_mid * mid.grad[a][i] };
    let row = |a: usize, c: usize| a * (n + 1) + c;
    let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    // Sum of the velocity histories (for the PSPG acceleration term).
    let mut hist_sum = [0.0; 3];
    for a in 0..nv {
        for i in 0..n {
            hist_sum[i] += inp.v_hist[a][i];
        }
    }
    for a in 0..nv {
        let ga = &g.grad[a];
        // Momentum rows.
        for i in 0..n {
            let r = row(a, i);
            k[r * s + r] += inp.rho * share * a0 / dt;
            f[r] += inp.rho * share * (inp.v_hist[a][i] / dt + inp.body[i]);
            for b in 0..nv {
                let gb = &g.grad[b];
                let gab = dot(ga, gb);
                for kk in (0..n).filter(|_| !inp.flat) {
                    let mut v = ga[kk] * gb[i] - 2.0 / 3.0 * ga[i] * gb[kk];
                    if kk == i {
                        v += gab;
                    }
                    k[r * s + row(b, kk)] += inp.mu * vol * v;
                }
                // A sliding wall particle takes the pressure in gradient form (the same on a
                // wall's straight edge; without the traction of a missing corner element's
                // slanted facet, which is no part of the wall).
                if inp.motion[a].is_some() {
                    k[r * s + row(b, n)] += share_grad(b, i);
                } else {
                    k[r * s + row(b, n)] -= share_grad(a, i);
                }
            }
        }
        // Continuity row.
        let r = row(a, n);
        for b in 0..nv {
            let gb = &g.grad[b];
            for kk in 0..n {
                let galerkin = share_grad_mid(b, kk);
                let pspg = if inp.flat { 0.0 } else { tau * vol * ga[kk] * a0 / (nv as f64 * dt) };
                match inp.motion[b] {
                    Some(m) => {
                        k[r * s + row(b, kk)] += pspg;
                        f[r] -= galerkin * m[kk];
                    }
                    None => k[r * s + row(b, kk)] += galerkin + pspg,
                }
            }
            if !inp.flat {
                k[r * s + row(b, n)] += tau * vol / inp.rho * dot(ga, gb);
            }
        }
        if !inp.flat {
            let mut rhs = 0.0;
            for i in 0..n {
                rhs += ga[i] * (hist_sum[i] / (nv as f64 * dt) + inp.body[i]);
            }
            f[r] += tau * vol * rhs;
        }
        for b in 0..nv {
            for kk in 0..n {
                f[r] -= share_grad_mid(b, kk) * inp.d_hist[b][kk];
            }
        }
        if inp.inv_bulk > 0.0 {
            k[r * s + r] += share * inp.inv_bulk * a0 / dt;
            f[r] += share * inp.inv_bulk * a0 * inp.p_start[a] / dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pfem_core::{D2, D3};

    #[test]
    fn gradients_reproduce_linear_fields_and_measures() {
        let x2 = [[0.1, 0.2, 0.0], [1.3, 0.1, 0.0], [0.4, 0.9, 0.0]];
        let g = geometry::<D2>(&x2);
        let f = |p: &[f64; 3]| 2.0 * p[0] - 3.0 * p[1] + 1.0;
        let mut grad = [0.0; 2];
        for a in 0..3 {
            for k in 0..2 {
                grad[k] += f(&x2[a]) * g.grad[a][k];
            }
        }
        assert!((grad[0] - 2.0).abs() < 1e-12 && (grad[1] + 3.0).abs() < 1e-12);
        let x3 = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.0, 0.1], [0.1, 0.2, 1.0]];
        let g = geometry::<D3>(&x3);
        let f = |p: &[f64; 3]| p[0] + 2.0 * p[1] - p[2];
        let mut grad = [0.0; 3];
        for a in 0..4 {
            for k in 0..3 {
                grad[k] += f(&x3[a]) * g.grad[a][k];
            }
        }
        assert!((grad[0] - 1.0).abs() < 1e-12 && (grad[1] - 2.0).abs() < 1e-12 && (grad[2] + 1.0).abs() < 1e-12);
        assert!(g.measure > 0.0);
    }

    #[test]
    fn min_height_of_a_right_triangle_and_a_corner_tetrahedron() {
        // Legs 1 and 2: the height onto the hypotenuse is 2 / sqrt(5).
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        assert!((min_height::<D2>(&t) - 2.0 / 5f64.sqrt()).abs() < 1e-12);
        // Unit corner: the height onto the face x + y + z = 1 is 1 / sqrt(3).
        let c = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!((min_height::<D3>(&c) - 1.0 / 3f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rigid_rotation_has_no_strain_rate() {
        let x = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let g = geometry::<D2>(&x);
        let v: Vec<[f64; 3]> = x.iter().map(|p| [-p[1], p[0], 0.0]).collect();
        assert!(strain_rate_norm::<D2>(&g, &v) < 1e-14);
        // Simple shear v = (gamma y, 0): |eps| = gamma / 2.
        let v: Vec<[f64; 3]> = x.iter().map(|p| [3.0 * p[1], 0.0, 0.0]).collect();
        assert!((strain_rate_norm::<D2>(&g, &v) - 1.5).abs() < 1e-12);
    }
}
