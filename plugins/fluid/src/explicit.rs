//! The explicit scheme: weakly compressible Navier-Stokes (seed eq. 10), lumped mass, no
//! linear solve, limited by the acoustic time step.
//!
//! One step from `(x, v, p)` on the current mesh (symplectic Euler):
//!
//! 1. momentum: `M_a (v1 - v) / dt = sum_e |e| (p_e I - 2 mu dev eps(v)) g_a + M_a b`, with
//!    `p_e` the element mean of the nodal pressures (the same Galerkin terms as the implicit
//!    element, evaluated with the old state);
//! 2. positions: `x1 = x + dt v1`;
//! 3. pressure: `(sum_e |e| / V / K) (p1 - p) / dt + int N_a div v1 + tau int grad N_a . R = 0`,
//!    the divergence integrated at mid-step (so the compressed volume matches the pressure
//!    change exactly in 2D, as in the implicit schemes) and `R = (v1 - v) / dt + grad p / rho -
//!    b` the momentum residual (PSPG, explicit: it damps the P1/P1 pressure checkerboard and
//!    vanishes at hydrostatic rest).
//!
//! At a free-slip wall's particle the wall prescribes its motion and the velocity along the
//! wall's normal; the velocity along the wall is the fluid's sliding past it (`u`, updated by
//! the same lumped momentum). There the momentum takes the pressure in gradient form,
//! `-int N grad p` (as the implicit element does: a corner's missing element adds no slanted
//! traction), and the continuity the wall's motion, while the viscous stress and the PSPG
//! residual take the fluid's velocity.
//!
//! The step is stable for `dt <= 0.5 h_min / (c + |v|)` with `c = sqrt(K / rho)` and for the
//! viscous limit `dt <= h_min^2 / (2 N nu)`; [`limit`] gives both.

use crate::element::{self, ElementInput};
use pfem_core::math::Dim;
use rayon::prelude::*;

/// The explicit state of the meshed nodes (positions, velocities, pressures per particle).
pub struct Explicit<'a, D: Dim> {
    /// Elements of the mesh.
    pub elements: &'a [D::Simplex],
    /// Per element: flat (see [`element::flat`]): only its volume rate and the pressure's work
    /// on it count, and neither its measure's sign nor its height limits the step.
    pub flat: &'a [bool],
    /// Velocity prescribed (wall particles): whole, or along `plane`'s axes only at a free-slip
    /// wall's particle.
    pub fixed: &'a [bool],
    /// Whether each particle belongs to the mesh.
    pub meshed: &'a [bool],
    /// Per flowing particle on symmetry planes, bit `k` set for each plane's normal axis `k`:
    /// no velocity along it; per wall particle of a free-slip wall, its normal axis.
    pub plane: &'a [u8],
    /// Linear artificial bulk viscosity coefficient `c_L` (`zeta = c_L rho c h`).
    pub bulk_viscosity: f64,
}

/// Largest stable step over the elements (`props(e)` gives the element's material).
pub fn limit<D: Dim, F>(elements: &[D::Simplex], flat: &[bool], x: &[[f64; 3]], vmax: f64, props: F) -> f64
where
    F: Fn(usize) -> ElementInput + Sync,
{
    elements
        .par_iter()
        .enumerate()
        .filter(|(e, _)| !flat[*e])
        .map(|(e, ids)| {
            let xe = element::gather::<D>(ids.as_ref(), x);
            let h = element::min_height::<D>(&xe[..D::V]);
            let inp = props(e);
            let c = if inp.inv_bulk > 0.0 { (1.0 / (inp.rho * inp.inv_bulk)).sqrt() } else { f64::INFINITY };
            let acoustic = 0.5 * h / (c + vmax);
            let nu = inp.mu / inp.rho;
            let viscous = if nu > 0.0 { h * h / (2.0 * D::N as f64 * nu) } else { f64::INFINITY };
            acoustic.min(viscous)
        })
        .reduce(|| f64::INFINITY, f64::min)
}

/// Per element: its nodes' forces, each node's share of its mass and its input, or the element
/// itself when its measure is not positive.
type ElementForces = Result<([[f64; 3]; 4], f64, ElementInput), usize>;

/// The new nodal state of one explicit step.
pub struct Stepped {
    /// Positions.
    pub x: Vec<[f64; 3]>,
    /// Velocities (the particles' motion).
    pub v: Vec<[f64; 3]>,
    /// The fluid's velocity: `v`, except along a free-slip wall at its particles.
    pub u: Vec<[f64; 3]>,
    /// Pressures.
    pub p: Vec<f64>,
}

impl<D: Dim> Explicit<'_, D> {
    /// Whether particle `i` is a free-slip wall's: prescribed along its plane's normal only.
    pub fn sliding(&self, i: usize) -> bool {
        self.fixed[i] && self.plane[i] != 0
    }

    /// One step of `dt` from positions `x`, velocities `v` (the particles' motion), the fluid's
    /// velocity `u` (see [`Stepped::u`]) and pressures `p`, or the first element whose measure
    /// is not positive. `props(e, geometry, velocities)` gives the element's input.
    pub fn step<F>(
        &self,
        x: &[[f64; 3]],
        v: &[[f64; 3]],
        u: &[[f64; 3]],
        p: &[f64],
        dt: f64,
        props: F,
    ) -> Result<Stepped, usize>
    where
        F: Fn(usize, &element::Geometry, &[[f64; 3]]) -> ElementInput + Sync,
    {
        let (n, nv) = (D::N, D::V);
        // 1. Forces and lumped masses.
        let per: Vec<ElementForces> = self
            .elements
            .par_iter()
            .enumerate()
            .map(|(e, ids)| {
                let ids = ids.as_ref();
                let xe = element::gather::<D>(ids, x);
                let g = element::geometry::<D>(&xe[..nv]);
                let flat = self.flat[e];
                if !flat && (g.measure.is_nan() || g.measure <= 0.0) {
                    return Err(e);
                }
                let mut ve = [[0.0; 3]; 4];
                let mut pm = 0.0;
                for a in 0..nv {
                    ve[a] = u[ids[a] as usize];
                    pm += p[ids[a] as usize] / nv as f64;
                }
                // The pressure's force on node a along i is `int p d_i N_a` (a divergence form
                // whose boundary term is the walls' reaction); at a sliding wall particle it is
                // `-int N_a d_i p` (`|e| grad N_b` is the measure's gradient, also when flat).
                let sliding: [bool; 4] = std::array::from_fn(|a| a < nv && self.sliding(ids[a] as usize));
                let gradient_form =
                    |i: usize| -(0..nv).map(|b| p[ids[b] as usize] * g.measure_grad[b][i]).sum::<f64>() / nv as f64;
                let inp = props(e, &g, &ve[..nv]);
                // Linear artificial bulk viscosity (Landshoff; LS-DYNA's linear term):
                // zeta = c_L rho c h damps the acoustic ringing symplectic Euler keeps.
                let zeta = if inp.inv_bulk > 0.0 && self.bulk_viscosity > 0.0 {
                    let c = (1.0 / (inp.rho * inp.inv_bulk)).sqrt();
                    self.bulk_viscosity * inp.rho * c * element::min_height::<D>(&xe[..nv])
                } else {
                    0.0
                };
                let vol = g.measure;
                let mut f = [[0.0; 3]; 4];
                if flat {
                    let m = vol.abs() / nv as f64;
                    for a in 0..nv {
                        for i in 0..n {
                            let pressure = if sliding[a] { gradient_form(i) } else { pm * g.measure_grad[a][i] };
                            f[a][i] = pressure + inp.rho * m * inp.body[i];
                        }
                    }
                    return Ok((f, inp.rho * m, inp));
                }
                let sv = viscous_stress::<D>(&g, &ve[..nv], inp.mu, zeta);
                for a in 0..nv {
                    for i in 0..n {
                        let mut s = if sliding[a] { 0.0 } else { pm * g.grad[a][i] };
                        for j in 0..n {
                            s -= sv[i][j] * g.grad[a][j];
                        }
                        let pressure = if sliding[a] { gradient_form(i) } else { 0.0 };
                        f[a][i] = vol * s + pressure + inp.rho * vol / nv as f64 * inp.body[i];
                    }
                }
                Ok((f, inp.rho * vol / nv as f64, inp))
            })
            .collect();
        let np = x.len();
        let mut force = vec![[0.0; 3]; np];
        let mut mass = vec![0.0; np];
        for (e, r) in per.iter().enumerate() {
            let (f, m, _) = r.as_ref().map_err(|&e| e)?;
            for (a, &w) in self.elements[e].as_ref().iter().enumerate() {
                for i in 0..n {
                    force[w as usize][i] += f[a][i];
                }
                mass[w as usize] += m;
            }
        }
        let (mut x1, mut v1, mut u1) = (x.to_vec(), v.to_vec(), u.to_vec());
        for w in (0..np).filter(|&w| self.meshed[w]) {
            let sliding = self.sliding(w);
            for i in 0..n {
                let along = self.plane[w] & 1 << i == 0;
                if !self.fixed[w] && along {
                    v1[w][i] = v[w][i] + dt * force[w][i] / mass[w];
                    u1[w][i] = v1[w][i];
                } else if sliding && along && mass[w] > 0.0 {
                    // (A sliding particle in flat tetrahedra only has no mass to move.)
                    u1[w][i] = u[w][i] + dt * force[w][i] / mass[w];
                }
                // Walls move with their prescribed velocity.
                x1[w][i] = x[w][i] + dt * v1[w][i];
            }
        }
        // 3. Pressure from the mid-step divergence and the PSPG residual.
        let q: Vec<([f64; 4], [f64; 4])> = self
            .elements
            .par_iter()
            .enumerate()
            .map(|(e, ids)| {
                let ids = ids.as_ref();
                let (xe, xe1) = (element::gather::<D>(ids, x), element::gather::<D>(ids, &x1));
                let xm = element::midpoints(&xe, &xe1);
                let g = element::geometry::<D>(&xe[..nv]);
                let mid = element::geometry::<D>(&xm[..nv]);
                let inp = per[e].as_ref().expect("checked").2;
                let vol = g.measure;
                if self.flat[e] {
                    let mut rate = [0.0; 4];
                    let div: f64 = (0..nv)
                        .map(|a| (0..n).map(|i| v1[ids[a] as usize][i] * mid.measure_grad[a][i]).sum::<f64>())
                        .sum();
                    rate[..nv].iter_mut().for_each(|r| *r = div / nv as f64);
                    let c = vol.abs() / nv as f64 * inp.inv_bulk;
                    return (rate, [c; 4]);
                }
                let h = element::size::<D>(vol);
                let tau = element::tau_pspg(inp.tau_time, inp.mu / inp.rho, h, inp.stab);
                let (mut div, mut r) = (0.0, [0.0; 3]);
                for a in 0..nv {
                    let (w, g_a) = (ids[a] as usize, &g.grad[a]);
                    for i in 0..n {
                        // The volume follows the motion; the acceleration is the fluid's.
                        div += v1[w][i] * mid.grad[a][i];
                        r[i] += (u1[w][i] - u[w][i]) / (dt * nv as f64) + p[w] * g_a[i] / inp.rho;
                    }
                }
                for i in 0..n {
                    r[i] -= inp.body[i];
                }
                let (mut rate, mut compliance) = ([0.0; 4], [0.0; 4]);
                for a in 0..nv {
                    let stab: f64 = (0..n).map(|i| g.grad[a][i] * r[i]).sum();
                    rate[a] = mid.measure / nv as f64 * div + tau * vol * stab;
                    compliance[a] = vol / nv as f64 * inp.inv_bulk;
                }
                (rate, compliance)
            })
            .collect();
        let (mut rate, mut compliance) = (vec![0.0; np], vec![0.0; np]);
        for (e, (r, c)) in q.iter().enumerate() {
            for (a, &w) in self.elements[e].as_ref().iter().enumerate() {
                rate[w as usize] += r[a];
                compliance[w as usize] += c[a];
            }
        }
        let p1 = (0..np)
            .map(|w| if self.meshed[w] && compliance[w] > 0.0 { p[w] - dt * rate[w] / compliance[w] } else { p[w] })
            .collect();
        Ok(Stepped { x: x1, v: v1, u: u1, p: p1 })
    }
}

/// `2 mu dev(sym grad v) + zeta div v I` of an element (`zeta` the bulk viscosity).
fn viscous_stress<D: Dim>(g: &element::Geometry, v: &[[f64; 3]], mu: f64, zeta: f64) -> [[f64; 3]; 3] {
    let n = D::N;
    let l = element::velocity_gradient::<D>(g, v);
    let div: f64 = (0..n).map(|i| l[i][i]).sum();
    let mut s = [[0.0; 3]; 3];
    for i in 0..n {
        for j in 0..n {
            s[i][j] = mu * (l[i][j] + l[j][i]);
        }
        s[i][i] -= 2.0 / 3.0 * mu * div;
        s[i][i] += zeta * div;
    }
    s
}
