//! Giving back the volume remeshing creates or destroys (`volume_correction`).
//!
//! The alpha shape adds elements no particle carried (a front's tip wetting the floor under
//! it, a gap closing) and drops others, while the particles still carry the first mesh's
//! volume: the solver conserves the meshed volume exactly (2D), remeshing does not. This
//! moves the free (not prescribed) particles by a potential displacement `d = grad phi`, with
//! `lap phi = s` over the fluid, `phi = 0` on its free surface and no flux through walls: a
//! uniform dilatation `s = dV / V` of each body that has a free surface, by the smooth field
//! with that divergence and those boundary conditions that has the least L2 norm.
//! Velocities and pressures are untouched. A source in the continuity equation gives the
//! volume back too, but through the momentum: every remesh that closes a gap then makes a
//! pressure spike (measured on the dam break with the whole error given back each step: wall
//! pressures of over a hundred times rho g H). The idea, an artificial divergence from the
//! volume error, is the one that keeps the volume of meshfree Lagrangian methods (Suchde et
//! al. 2023, "Volume and mass conservation in Lagrangian meshfree methods").

use crate::element::{self, Geometry};
use crate::field::to_array;
use crate::fractional::{mul_rows, pcg_with};
use pfem_core::math::Dim;
use pfem_core::mesh::total_measure;
use pfem_core::node_graph::Graph;
use pfem_core::particles::Flags;

/// Volume error, as a share of the fluid's volume, below which nothing is given back: the
/// remeshing of a step creates about 1e-4 of it (dam break), so the correction runs every few
/// steps, each time a few thousandths of a spacing.
const TOLERANCE: f64 = 5e-4;

/// Largest displacement of one correction, in particle spacings: a larger volume error is
/// given back over several steps.
const MAX_SHIFT: f64 = 0.1;

/// Moves the particles `free` selects (by particle and component: a particle on a symmetry
/// plane keeps its normal coordinate) so that the measure of `elements` changes by `change`
/// (at most [`MAX_SHIFT`] spacings per particle; nothing below [`TOLERANCE`] of the measure);
/// returns the change made. The node graph of `elements` it builds (when it solves over them
/// all: in 2D, or in 3D with no flat element) is left in `graph`, for the solver of the same
/// mesh.
pub fn give_back<D: Dim>(
    elements: &[D::Simplex],
    pos: &mut [D::Point],
    flags: &[Flags],
    free: impl Fn(usize, usize) -> bool,
    change: f64,
    h: f64,
    graph: &mut Option<Graph>,
) -> f64 {
    let x: Vec<[f64; 3]> = pos.iter().map(to_array::<D>).collect();
    // Flat tetrahedra hold no volume, and their gradients are unbounded (in 2D none is flat).
    let solid: Vec<D::Simplex>;
    let all = elements.len();
    let elements = if D::N == 3 {
        solid = elements.iter().filter(|e| !element::flat::<D>(e.as_ref(), &x)).copied().collect();
        &solid[..]
    } else {
        elements
    };
    let mut own = None;
    let graph = if elements.len() == all { graph } else { &mut own };
    let before = total_measure::<D>(pos, elements);
    if before <= 0.0 || elements.is_empty() || change.abs() < TOLERANCE * before {
        return 0.0;
    }
    let geo: Vec<Geometry> =
        elements.iter().map(|e| element::geometry::<D>(&element::gather::<D>(e.as_ref(), &x)[..D::V])).collect();
    let graph = graph.get_or_insert_with(|| Graph::new::<D>(elements, x.len()));
    let phi = potential::<D>(elements, &geo, graph, flags, x.len(), change / before);
    let d = nodal_gradient::<D>(elements, &geo, &phi, &free);
    let largest = d.iter().map(|v| v.iter().map(|c| c * c).sum::<f64>().sqrt()).fold(0.0, f64::max);
    if largest == 0.0 {
        return 0.0;
    }
    let cap = MAX_SHIFT * h / largest;
    let moved = |scale: f64| -> Vec<D::Point> {
        let mut out = pos.to_vec();
        for (i, v) in d.iter().enumerate() {
            for k in 0..D::N {
                out[i][k] += scale * v[k];
            }
        }
        out
    };
    // The measure is smooth in the scale: one trial gives the slope, then the scale that makes
    // the change asked for (the nodal gradient's divergence is not exactly `s`).
    let trial = total_measure::<D>(&moved(1.0), elements) - before;
    if trial == 0.0 || trial.signum() != change.signum() {
        return 0.0;
    }
    let mut scale = (change / trial).min(cap);
    for _ in 0..4 {
        let out = moved(scale);
        let arrays: Vec<[f64; 3]> = out.iter().map(to_array::<D>).collect();
        if !elements.iter().any(|e| element::inverted::<D>(e.as_ref(), &arrays)) {
            let made = total_measure::<D>(&out, elements) - before;
            pos.copy_from_slice(&out);
            return made;
        }
        scale *= 0.5;
    }
    0.0
}

/// `phi` (over `n` particles) with `lap phi = s` on the bodies that have a free surface
/// (`phi = 0` there and on the others), by Jacobi-preconditioned conjugate gradients.
fn potential<D: Dim>(
    elements: &[D::Simplex],
    geo: &[Geometry],
    graph: &Graph,
    flags: &[Flags],
    n: usize,
    s: f64,
) -> Vec<f64> {
    let held = held_nodes::<D>(elements, flags, n);
    let (v, vv) = (D::V, D::V * D::V);
    let mut val = vec![0.0; graph.nbr.len()];
    let mut rhs = vec![0.0; n];
    for (e, (el, g)) in elements.iter().zip(geo).enumerate() {
        let ids = el.as_ref();
        let vol = g.measure.abs();
        for a in 0..v {
            let i = ids[a] as usize;
            if held[i] {
                continue;
            }
            // Weak form of `lap phi = s`: `int grad phi . grad psi = -int s psi`.
            rhs[i] -= s * vol / v as f64;
            for b in (0..v).filter(|&b| !held[ids[b] as usize]) {
                let k: f64 = (0..D::N).map(|c| g.grad[a][c] * g.grad[b][c]).sum();
                val[graph.slot[e * vv + a * v + b] as usize] += vol * k;
            }
        }
    }
    let mut diag = vec![1.0; n];
    for i in 0..n {
        if graph.neighbours(i).is_empty() {
            continue;
        }
        let at = graph.find(i, i as u32);
        if held[i] {
            val[at] = 1.0;
        } else if val[at] > 0.0 {
            diag[i] = val[at];
        }
    }
    let mut phi = vec![0.0; n];
    // A loose solve is enough: the scale of the displacement is fitted to the measure after.
    // The matrix has the graph's layout, which it reads in place.
    let op = |x: &[f64], y: &mut [f64]| mul_rows(&graph.ptr, &graph.nbr, &val, x, y);
    if pcg_with(op, &diag, &rhs, &mut phi, 1e-2, 10 * n.max(10)).is_none() {
        phi.iter_mut().for_each(|p| *p = 0.0);
    }
    phi
}

/// Nodes where `phi = 0`: on the free surface, in no element, or in a body without a free
/// surface (a closed one, whose volume cannot change).
fn held_nodes<D: Dim>(elements: &[D::Simplex], flags: &[Flags], n: usize) -> Vec<bool> {
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    let mut meshed = vec![false; n];
    for el in elements {
        let ids = el.as_ref();
        let r0 = root(&mut parent, ids[0]);
        for &w in ids {
            meshed[w as usize] = true;
            let r = root(&mut parent, w);
            parent[r as usize] = r0;
        }
    }
    let surface = |i: usize| flags[i].contains(Flags::FREE_SURFACE);
    let mut open = vec![false; n];
    for i in (0..n).filter(|&i| meshed[i] && surface(i)) {
        let r = root(&mut parent, i as u32);
        open[r as usize] = true;
    }
    (0..n)
        .map(|i| {
            let r = root(&mut parent, i as u32);
            !meshed[i] || surface(i) || !open[r as usize]
        })
        .collect()
}

/// The element gradients of `phi` averaged at the nodes, weighted by measure, in the components
/// `free` selects (0 elsewhere).
fn nodal_gradient<D: Dim>(
    elements: &[D::Simplex],
    geo: &[Geometry],
    phi: &[f64],
    free: &impl Fn(usize, usize) -> bool,
) -> Vec<[f64; 3]> {
    let n = phi.len();
    let mut sum = vec![[0.0; 3]; n];
    let mut weight = vec![0.0; n];
    for (el, g) in elements.iter().zip(geo) {
        let ids = el.as_ref();
        let vol = g.measure.abs();
        let mut grad = [0.0; 3];
        for (a, &i) in ids.iter().enumerate() {
            for c in 0..D::N {
                grad[c] += g.grad[a][c] * phi[i as usize];
            }
        }
        for &i in ids {
            for c in 0..D::N {
                sum[i as usize][c] += vol * grad[c];
            }
            weight[i as usize] += vol;
        }
    }
    (0..n)
        .map(|i| {
            let mut d = [0.0; 3];
            for (c, dc) in d.iter_mut().enumerate().take(D::N) {
                if weight[i] > 0.0 && free(i, c) {
                    *dc = sum[i][c] / weight[i];
                }
            }
            d
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pfem_core::D2;
    use pfem_core::math::Vector;

    /// A square of fluid on a lattice of `m x m` cells, its boundary nodes flagged free.
    fn square(m: usize) -> (Vec<[u32; 3]>, Vec<<D2 as Dim>::Point>, Vec<Flags>) {
        let h = 1.0 / m as f64;
        let mut pos = Vec::new();
        let mut flags = Vec::new();
        for j in 0..=m {
            for i in 0..=m {
                pos.push(D2::point(&[i as f64 * h, j as f64 * h]));
                let edge = i == 0 || j == 0 || i == m || j == m;
                flags.push(if edge { Flags::FLUID | Flags::FREE_SURFACE } else { Flags::FLUID });
            }
        }
        let at = |i: usize, j: usize| (j * (m + 1) + i) as u32;
        let mut el = Vec::new();
        for j in 0..m {
            for i in 0..m {
                el.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                el.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        (el, pos, flags)
    }

    #[test]
    fn a_free_square_shrinks_by_the_volume_asked_and_stays_centred() {
        let (el, mut pos, flags) = square(10);
        let elements = el;
        let v0 = total_measure::<D2>(&pos, &elements);
        let made = give_back::<D2>(&elements, &mut pos, &flags, |_, _| true, -0.01, 0.1, &mut None);
        let v1 = total_measure::<D2>(&pos, &elements);
        assert!((made - (v1 - v0)).abs() < 1e-15, "reported {made}, made {}", v1 - v0);
        assert!((made + 0.01).abs() < 1e-4, "asked -0.01, made {made}");
        // The square's centre does not move (the field is symmetric).
        let centre = pos[5 * 11 + 5];
        assert!((centre[0] - 0.5).abs() < 1e-9 && (centre[1] - 0.5).abs() < 1e-9, "centre at {centre:?}");
    }

    #[test]
    fn particles_held_do_not_move_and_a_closed_body_is_left_alone() {
        let (el, mut pos, mut flags) = square(6);
        let elements = el;
        let start = pos.clone();
        // Only particle 0 may move.
        give_back::<D2>(&elements, &mut pos, &flags, |i, _| i == 0, -0.01, 1.0 / 6.0, &mut None);
        assert!(pos.iter().zip(&start).skip(1).all(|(a, b)| a == b));
        assert!(pos[0] != start[0]);
        // No free surface: nothing to give back.
        for f in flags.iter_mut() {
            f.remove(Flags::FREE_SURFACE);
        }
        let mut closed = start.clone();
        assert_eq!(give_back::<D2>(&elements, &mut closed, &flags, |_, _| true, -0.01, 1.0 / 6.0, &mut None), 0.0);
        assert_eq!(closed, start);
    }

    #[test]
    fn a_large_volume_error_is_given_back_a_tenth_of_a_spacing_at_a_time() {
        let (el, mut pos, flags) = square(10);
        let elements = el;
        let start = pos.clone();
        let made = give_back::<D2>(&elements, &mut pos, &flags, |_, _| true, -0.3, 0.1, &mut None);
        let shift = pos.iter().zip(&start).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
        assert!((shift - 0.01).abs() < 1e-12, "largest shift {shift}");
        assert!(made < 0.0 && made > -0.3, "made {made}");
    }
}
