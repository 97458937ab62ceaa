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
use pfem_core::coupling::qr::dot;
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

/// What a correction leaves: the node graph of its elements, for the solver of the same mesh
/// (when it solved over them all: in 2D, or in 3D with no flat element), and its potential per
/// unit source, per particle, which the next correction starts from.
#[derive(Default)]
pub struct Reuse {
    /// The node graph built.
    pub graph: Option<Graph>,
    /// `phi / s` of the last solve (empty: none yet).
    pub guess: Vec<f64>,
}

/// Moves the particles `free` selects (by particle and component: a particle on a symmetry
/// plane keeps its normal coordinate) so that the measure of `elements` changes by `change`
/// (at most [`MAX_SHIFT`] spacings per particle; nothing below [`TOLERANCE`] of the measure);
/// returns the change made. `reuse` carries its potential from one correction to the next and
/// receives the node graph it builds.
pub fn give_back<D: Dim>(
    elements: &[D::Simplex],
    pos: &mut [D::Point],
    flags: &[Flags],
    free: impl Fn(usize, usize) -> bool,
    change: f64,
    h: f64,
    reuse: &mut Reuse,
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
    let graph = if elements.len() == all { &mut reuse.graph } else { &mut own };
    let before = total_measure::<D>(pos, elements);
    if before <= 0.0 || elements.is_empty() || change.abs() < TOLERANCE * before {
        return 0.0;
    }
    let geo: Vec<Geometry> =
        elements.iter().map(|e| element::geometry::<D>(&element::gather::<D>(e.as_ref(), &x)[..D::V])).collect();
    let graph = graph.get_or_insert_with(|| Graph::new::<D>(elements, x.len()));
    let phi = potential::<D>(elements, &geo, graph, flags, x.len(), change / before, &mut reuse.guess);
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
/// (`phi = 0` there and on the others), by conjugate gradients preconditioned with symmetric
/// Gauss-Seidel. `guess`: the last solve's `phi / s` per particle (empty: none), replaced by
/// this one's.
fn potential<D: Dim>(
    elements: &[D::Simplex],
    geo: &[Geometry],
    graph: &Graph,
    flags: &[Flags],
    n: usize,
    s: f64,
    guess: &mut Vec<f64>,
) -> Vec<f64> {
    let held = held_nodes::<D>(elements, flags, n);
    let (val, diag, rhs) = poisson::<D>(elements, geo, graph, &held, s);
    // The last solve's potential per unit source, a close first guess: the mesh moved little
    // since (19.7 iterations on the dam break instead of 31).
    let mut phi: Vec<f64> = (0..n).map(|i| if held[i] || guess.len() != n { 0.0 } else { s * guess[i] }).collect();
    // A loose solve is enough: the scale of the displacement is fitted to the measure after.
    let solved = gauss_seidel_cg(graph, &val, &diag, &rhs, &mut phi, 1e-2, 10 * n.max(10));
    if solved.is_none() {
        phi.iter_mut().for_each(|p| *p = 0.0);
    }
    *guess = phi.iter().map(|p| p / s).collect();
    phi
}

/// The weak form of `lap phi = s` over `elements` in the graph's layout, identity rows at the
/// `held` nodes: the matrix values, its diagonal (1 for a node in no element, whose row is
/// empty) and the right-hand side.
fn poisson<D: Dim>(
    elements: &[D::Simplex],
    geo: &[Geometry],
    graph: &Graph,
    held: &[bool],
    s: f64,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = held.len();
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
    // The diagonal, 1 on the identity rows (held nodes; a node in no element has an empty row).
    let mut diag = vec![1.0; n];
    for i in 0..n {
        if graph.neighbours(i).is_empty() {
            continue;
        }
        let at = graph.find(i, i as u32);
        if held[i] {
            val[at] = 1.0;
        }
        diag[i] = val[at];
    }
    (val, diag, rhs)
}

/// `A x = b` for a symmetric positive definite `A` in the graph's layout (`val`, its diagonal
/// `diag`, with 1 for an empty row, which stands for an identity row), by conjugate gradients
/// preconditioned with symmetric Gauss-Seidel, `M = (D + L) D^-1 (D + L^T)`, in Eisenstat's
/// form (Eisenstat 1981, "Efficient implementation of a class of preconditioned conjugate
/// gradient methods"): with `A = D^1/2 (I + L~ + L~^T) D^1/2`, the iterations run on
/// `(I + L~)^-1 (I + L~ + L~^T) (I + L~^T)^-1`, whose product is one backward and one forward
/// sweep (`t + (I + L~)^-1 (p - t)`, `t = (I + L~^T)^-1 p`): a preconditioned iteration for
/// about the cost of a plain product. `x` is the first guess and receives the solution; stops
/// when the residual of `A x = b` has fallen by `tol` (as the Jacobi iterations' test); the
/// iterations, or `None` on a breakdown or after `max`.
fn gauss_seidel_cg(
    graph: &Graph,
    val: &[f64],
    diag: &[f64],
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max: usize,
) -> Option<usize> {
    let n = b.len();
    if !diag.iter().all(|d| d.is_finite() && *d > 0.0) {
        return None;
    }
    if b.iter().all(|&v| v == 0.0) {
        x.iter_mut().for_each(|v| *v = 0.0);
        return Some(0);
    }
    let sd: Vec<f64> = diag.iter().map(|d| d.sqrt()).collect();
    let (lower, upper) = triangles(graph, val, &sd);
    // y = (I + L~^T) D^1/2 x.
    let mut y: Vec<f64> = (0..n).map(|i| sd[i] * x[i]).collect();
    for i in 0..n {
        let (c, v) = upper.row(i);
        y[i] += c.iter().zip(v).map(|(&j, a)| a * sd[j as usize] * x[j as usize]).sum::<f64>();
    }
    // r = (I + L~)^-1 (D^-1/2 b - (I + L~ + L~^T) D^1/2 x), by the product below on y.
    let mut r: Vec<f64> = (0..n).map(|i| b[i] / sd[i]).collect();
    lower.forward(&mut r);
    let bn = dot(&r, &r).sqrt();
    let (mut q, mut t, mut w) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut apply = |p: &[f64], q: &mut [f64]| -> f64 {
        upper.backward(p, &mut t);
        lower.forward_sum(p, &t, &mut w, q)
    };
    apply(&y, &mut q);
    r.iter_mut().zip(&q).for_each(|(ri, qi)| *ri -= qi);
    let mut p = r.clone();
    let mut rr = dot(&r, &r);
    // The residual of `A x = b` is `D^1/2 (I + L~)` times the iterations' own; it is checked once
    // theirs has fallen by `tol` (the true one is then at 0.8-1.6e-2 of `|b|`, measured on the
    // dam break, so a few iterations more follow).
    let b_norm = dot(b, b).sqrt();
    let true_norm = |r: &[f64]| {
        (0..n)
            .map(|i| {
                let (c, v) = lower.row(i);
                let acc = r[i] + c.iter().zip(v).map(|(&j, a)| a * r[j as usize]).sum::<f64>();
                (sd[i] * acc).powi(2)
            })
            .sum::<f64>()
            .sqrt()
    };
    for it in 0..=max {
        if rr.sqrt() <= tol * bn && true_norm(&r) <= tol * b_norm {
            // x = D^-1/2 (I + L~^T)^-1 y.
            upper.backward(&y, &mut t);
            x.iter_mut().zip(&t).zip(&sd).for_each(|((xi, ti), s)| *xi = ti / s);
            return Some(it);
        }
        if it == max {
            break;
        }
        let pq = apply(&p, &mut q);
        if !(pq > 0.0 && rr.is_finite()) {
            return None;
        }
        let alpha = rr / pq;
        let mut rr_new = 0.0;
        for i in 0..n {
            y[i] += alpha * p[i];
            r[i] -= alpha * q[i];
            rr_new += r[i] * r[i];
        }
        let beta = rr_new / rr;
        rr = rr_new;
        p.iter_mut().zip(&r).for_each(|(pi, ri)| *pi = ri + beta * *pi);
    }
    None
}

/// The strictly lower (or upper) part of `D^-1/2 A D^-1/2` for a matrix in a graph's layout,
/// as compressed rows of its own (the sweeps read them contiguously).
struct Triangle {
    ptr: Vec<u32>,
    col: Vec<u32>,
    val: Vec<f64>,
}

/// The strictly lower and upper [`Triangle`]s of `val` (in `graph`'s layout), `sd` the square
/// roots of its diagonal.
fn triangles(graph: &Graph, val: &[f64], sd: &[f64]) -> (Triangle, Triangle) {
    let n = sd.len();
    let half = graph.nbr.len() / 2;
    let mut lower =
        Triangle { ptr: Vec::with_capacity(n + 1), col: Vec::with_capacity(half), val: Vec::with_capacity(half) };
    let mut upper =
        Triangle { ptr: Vec::with_capacity(n + 1), col: Vec::with_capacity(half), val: Vec::with_capacity(half) };
    lower.ptr.push(0);
    upper.ptr.push(0);
    for i in 0..n {
        for k in graph.ptr[i] as usize..graph.ptr[i + 1] as usize {
            let j = graph.nbr[k] as usize;
            let part = match j.cmp(&i) {
                std::cmp::Ordering::Less => &mut lower,
                std::cmp::Ordering::Greater => &mut upper,
                std::cmp::Ordering::Equal => continue,
            };
            part.col.push(j as u32);
            part.val.push(val[k] / (sd[i] * sd[j]));
        }
        lower.ptr.push(lower.col.len() as u32);
        upper.ptr.push(upper.col.len() as u32);
    }
    (lower, upper)
}

impl Triangle {
    fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.ptr[i] as usize..self.ptr[i + 1] as usize;
        (&self.col[r.clone()], &self.val[r])
    }

    /// `(I + L~) u = w` in place, forward.
    fn forward(&self, w: &mut [f64]) {
        for i in 0..w.len() {
            let (c, v) = self.row(i);
            w[i] -= c.iter().zip(v).map(|(&j, a)| a * w[j as usize]).sum::<f64>();
        }
    }

    /// `(I + L~) w = p - t`, forward, and `q = w + t`; returns `p . q`.
    fn forward_sum(&self, p: &[f64], t: &[f64], w: &mut [f64], q: &mut [f64]) -> f64 {
        let mut pq = 0.0;
        for i in 0..p.len() {
            let (c, v) = self.row(i);
            w[i] = p[i] - t[i] - c.iter().zip(v).map(|(&j, a)| a * w[j as usize]).sum::<f64>();
            q[i] = w[i] + t[i];
            pq += p[i] * q[i];
        }
        pq
    }

    /// `(I + L~^T) t = p`, backward (row `i` of the upper part holds `L~^T`'s row `i`).
    fn backward(&self, p: &[f64], t: &mut [f64]) {
        for i in (0..p.len()).rev() {
            let (c, v) = self.row(i);
            t[i] = p[i] - c.iter().zip(v).map(|(&j, a)| a * t[j as usize]).sum::<f64>();
        }
    }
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
        let start = pos.clone();
        let made = give_back::<D2>(&elements, &mut pos, &flags, |_, _| true, -0.01, 0.1, &mut Reuse::default());
        let v1 = total_measure::<D2>(&pos, &elements);
        assert!((made - (v1 - v0)).abs() < 1e-15, "reported {made}, made {}", v1 - v0);
        assert!((made + 0.01).abs() < 1e-4, "asked -0.01, made {made}");
        // The square's centre does not move (the field is symmetric), to the accuracy of the
        // loose solve: Gauss-Seidel's sweeps in node order are not symmetric (measured: 3.1e-5 of
        // the largest shift).
        let largest = pos.iter().zip(&start).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
        let centre = pos[5 * 11 + 5];
        let off = (centre[0] - 0.5).abs().max((centre[1] - 0.5).abs());
        assert!(off < 1e-3 * largest, "centre at {centre:?}, largest shift {largest}");
    }

    #[test]
    fn particles_held_do_not_move_and_a_closed_body_is_left_alone() {
        let (el, mut pos, mut flags) = square(6);
        let elements = el;
        let start = pos.clone();
        // Only particle 0 may move.
        give_back::<D2>(&elements, &mut pos, &flags, |i, _| i == 0, -0.01, 1.0 / 6.0, &mut Reuse::default());
        assert!(pos.iter().zip(&start).skip(1).all(|(a, b)| a == b));
        assert!(pos[0] != start[0]);
        // No free surface: nothing to give back.
        for f in flags.iter_mut() {
            f.remove(Flags::FREE_SURFACE);
        }
        let mut closed = start.clone();
        assert_eq!(
            give_back::<D2>(&elements, &mut closed, &flags, |_, _| true, -0.01, 1.0 / 6.0, &mut Reuse::default()),
            0.0
        );
        assert_eq!(closed, start);
    }

    #[test]
    fn a_large_volume_error_is_given_back_a_tenth_of_a_spacing_at_a_time() {
        let (el, mut pos, flags) = square(10);
        let elements = el;
        let start = pos.clone();
        let made = give_back::<D2>(&elements, &mut pos, &flags, |_, _| true, -0.3, 0.1, &mut Reuse::default());
        let shift = pos.iter().zip(&start).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
        assert!((shift - 0.01).abs() < 1e-12, "largest shift {shift}");
        assert!(made < 0.0 && made > -0.3, "made {made}");
    }

    /// The volume correction's Poisson problem on a free square of `m x m` cells.
    fn square_poisson(m: usize) -> (Graph, Vec<f64>, Vec<f64>, Vec<f64>) {
        let (elements, pos, flags) = square(m);
        let x: Vec<[f64; 3]> = pos.iter().map(to_array::<D2>).collect();
        let geo: Vec<Geometry> =
            elements.iter().map(|e| element::geometry::<D2>(&element::gather::<D2>(e, &x)[..3])).collect();
        let graph = Graph::new::<D2>(&elements, pos.len());
        let held = held_nodes::<D2>(&elements, &flags, pos.len());
        let (val, diag, rhs) = poisson::<D2>(&elements, &geo, &graph, &held, -1.0);
        (graph, val, diag, rhs)
    }

    fn residual(graph: &Graph, val: &[f64], x: &[f64], b: &[f64]) -> f64 {
        let mut ax = vec![0.0; x.len()];
        crate::fractional::mul_rows(&graph.ptr, &graph.nbr, val, x, &mut ax);
        (ax.iter().zip(b).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() / dot(b, b)).sqrt()
    }

    #[test]
    fn gauss_seidel_conjugate_gradients_meet_the_jacobi_test_in_fewer_iterations() {
        let (graph, val, diag, rhs) = square_poisson(24);
        let n = rhs.len();
        let op = |x: &[f64], y: &mut [f64]| crate::fractional::mul_rows(&graph.ptr, &graph.nbr, &val, x, y);
        let mut jacobi = vec![0.0; n];
        let jacobi_its = crate::fractional::pcg_with(op, &diag, &rhs, &mut jacobi, 1e-6, 10 * n).unwrap();
        let mut x = vec![0.0; n];
        let its = gauss_seidel_cg(&graph, &val, &diag, &rhs, &mut x, 1e-6, 10 * n).unwrap();
        assert!(residual(&graph, &val, &x, &rhs) <= 1e-6, "residual {}", residual(&graph, &val, &x, &rhs));
        // Measured: 21 against 37 iterations.
        assert!(3 * its <= 2 * jacobi_its, "{its} against Jacobi's {jacobi_its}");
        let err = x.iter().zip(&jacobi).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let size = jacobi.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(err <= 1e-5 * size, "solutions differ by {err} of {size}");
        // From the solution itself, none is needed and it comes back (to rounding).
        let mut again = x.clone();
        assert_eq!(gauss_seidel_cg(&graph, &val, &diag, &rhs, &mut again, 1e-6, 10 * n), Some(0));
        assert!(again.iter().zip(&x).all(|(a, b)| (a - b).abs() <= 1e-12 * size));
        // A matrix that is not positive definite is refused.
        let mut bad = diag.clone();
        bad[n / 2] = -1.0;
        assert_eq!(gauss_seidel_cg(&graph, &val, &bad, &rhs, &mut vec![0.0; n], 1e-6, 10 * n), None);
    }
}
