//! The fractional-step scheme: the same stabilised P1/P1 system as the monolithic scheme,
//! solved by an algebraic velocity-pressure splitting instead of one LU of the coupled matrix.
//!
//! With the element blocks `[[A, G], [D, C]] [v; p] = [f; g]` (`A` mass plus viscosity, `G`
//! the pressure gradient, `D` the divergence with its PSPG acceleration part, `C` the PSPG
//! pressure Laplacian), one iteration from the last iterate `p*` is
//!
//! 1. momentum with the old pressure: `A v~ = f - G p*` (symmetric positive definite: Jacobi
//!    preconditioned conjugate gradients, a sparse Cholesky of `A` if they stall);
//! 2. pressure increment: `S dp = g - D v~ - C p*` with `S = C - D diag(A)^-1 G` (the SIMPLE
//!    approximation of the Schur complement), by flexible GMRES preconditioned with its
//!    symmetric part (its sparse Cholesky factor, or conjugate gradients on it with
//!    `pressure_solver = "cg"`);
//! 3. correction: `v = v~ - diag(A)^-1 G dp`, `p = p* + dp`.
//!
//! `S` is the discrete `B M^-1 B^T` of the splitting plus the PSPG term, so the free surface
//! needs no `p = 0` condition: zero traction stays natural, as in the monolithic scheme (seed
//! 3.5.1). The field repeats the iteration (with the geometry update) until the velocity
//! settles: a fixed point satisfies the coupled equations exactly, so the converged step equals
//! the monolithic one, while each iteration costs a few sparse products, a short CG and the
//! Cholesky of a pressure-sized matrix instead of an LU three (four) times that size.

use crate::monolithic::{Dofs, FIXED, Local};
use pfem_core::coupling::qr::dot;
use pfem_core::math::Dim;
use pfem_core::node_graph::{Graph, order_by_rank};
use pfem_core::sparse::{Factor, Pattern, SparseError};
use rayon::prelude::*;

/// Products with fewer entries run on one thread.
const PARALLEL_ENTRIES: usize = 200_000;

/// A compressed-row block.
pub(crate) struct Csr {
    pub(crate) row_ptr: Vec<u32>,
    pub(crate) col: Vec<u32>,
    pub(crate) val: Vec<f64>,
}

impl Csr {
    fn rows(&self) -> usize {
        self.row_ptr.len() - 1
    }

    fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.row_ptr[i] as usize..self.row_ptr[i + 1] as usize
    }

    /// `y = A x` (see [`mul_rows`]).
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        mul_rows(&self.row_ptr, &self.col, &self.val, x, y);
    }

    /// `y = A^T x` (sequential scatter).
    fn mul_t(&self, x: &[f64], y: &mut [f64]) {
        self.mul_t_of(&self.val, x, y);
    }

    /// `y = B^T x` for the block `B` with this layout and the values `val`.
    fn mul_t_of(&self, val: &[f64], x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..self.rows() {
            for k in self.range(i) {
                y[self.col[k] as usize] += val[k] * x[i];
            }
        }
    }
}

/// `y = A x` for compressed rows (`row_ptr`, `col`) and values `val` (a pattern, such as a node
/// graph's, need not be copied into a [`Csr`]), in parallel only for large blocks: a rayon call
/// costs a thread wake-up, more than a product with a few thousand rows (measured on the dam
/// break's conjugate gradients).
pub(crate) fn mul_rows(row_ptr: &[u32], col: &[u32], val: &[f64], x: &[f64], y: &mut [f64]) {
    let row = |(i, yi): (usize, &mut f64)| {
        let r = row_ptr[i] as usize..row_ptr[i + 1] as usize;
        *yi = col[r.clone()].iter().zip(&val[r]).map(|(&c, v)| v * x[c as usize]).sum();
    };
    if val.len() > PARALLEL_ENTRIES {
        y.par_iter_mut().enumerate().for_each(row);
    } else {
        y.iter_mut().enumerate().for_each(row);
    }
}

/// `work[b] -= w_i row_i[m]` for each neighbour `b = nb[m]`, the components `i` in order (each
/// value rounded as by one pass per component).
#[inline(always)]
fn subtract_terms<const N: usize>(work: &mut [f64], nb: &[u32], terms: [(f64, &[f64]); N]) {
    let rows = terms.map(|(_, r)| &r[..nb.len()]);
    for (m, &b) in nb.iter().enumerate() {
        let mut x = work[b as usize];
        for i in 0..N {
            x -= terms[i].0 * rows[i][m];
        }
        work[b as usize] = x;
    }
}

/// The splitting of one mesh and numbering.
pub struct Fractional {
    /// Position of each unknown in its block (velocity or pressure).
    block: Vec<u32>,
    is_pressure: Vec<bool>,
    /// `A` (velocity rows and columns), `G` (velocity rows, pressure columns), the values of
    /// `D^T` (in `G`'s layout) and `C` (pressure rows and columns). The values are sized and
    /// zeroed by [`Self::clear`], once per assembly.
    a: Csr,
    g: Csr,
    dt: Vec<f64>,
    c: Csr,
    /// The element nodes, `V` per element: with the graph's slots they place every element
    /// entry (no list of positions: the mesh changes almost every step, so it would be built
    /// for one or two uses).
    nodes: Vec<u32>,
    /// Per node, bit `c` set when velocity component `c` is an unknown.
    free: Vec<u8>,
    /// Per graph entry `u -> w`, the offset of `w`'s velocity unknowns in the rows of `u`'s.
    voff: Vec<u32>,
    /// Position of each velocity unknown's diagonal in `a`.
    diag_at: Vec<u32>,
    /// Prescribed components of the velocity blocks: identity rows of `A`.
    held: Vec<u32>,
    /// First velocity unknown of each node (`u32::MAX`: none).
    vel_of: Vec<u32>,
    /// Pressure unknown of each node.
    p_of: Vec<u32>,
    /// The nodes of the pressure unknowns.
    p_node: Vec<u32>,
    /// The node graph (`C` has its layout).
    graph: Graph,
    /// For each graph entry `u -> w`, the index of `w -> u`.
    transpose: Vec<u32>,
    /// `S` by columns (stored as the rows of its transpose), with the node of each row.
    s_full: Csr,
    s_row_node: Vec<u32>,
    /// Pattern of the lower triangle of `(S + S^T) / 2`, the full entries it averages, and its
    /// values: built with the blocks for the Cholesky path, and by the conjugate-gradient path
    /// only if its iterations stall (a 3D mesh large enough for that path has a triangle of
    /// millions of entries).
    s: Option<Pattern>,
    s_lower: Vec<(u32, u32)>,
    s_lower_values: Vec<f64>,
    /// The elimination order to factorise in (from the last mesh's), if any.
    s_order: Option<Vec<usize>>,
    /// Cholesky of `A` when conjugate gradients stall (very viscous flows).
    a_direct: Option<Pattern>,
    /// Conjugate-gradient iterations so far.
    pub cg_iterations: u64,
    /// Pressure (GMRES) iterations so far: one preconditioner solve each.
    pub pressure_iterations: u64,
    /// Solve with the symmetric part of `S` by conjugate gradients instead of its Cholesky.
    pub pressure_cg: bool,
    /// Conjugate-gradient iterations of the pressure solves so far (with `pressure_cg`).
    pub pressure_cg_iterations: u64,
}

impl Fractional {
    /// The blocks and the pattern of `S` for elements and a numbering. `rank`: per node, its
    /// place in the last mesh's elimination order of the pressure (`u32::MAX`: none), to
    /// factorise `S` in that order instead of computing AMD's anew. `pressure_cg`: solve with
    /// `S`'s symmetric part by conjugate gradients (see [`Self::pressure`]), so that its
    /// Cholesky pattern is built only if they stall.
    pub fn new<D: Dim>(
        elements: &[D::Simplex],
        dofs: &Dofs,
        graph: Graph,
        rank: Option<&[u32]>,
        pressure_cg: bool,
    ) -> Result<Self, SparseError> {
        let n = D::N;
        let nodes = dofs.index.len();
        let mut is_pressure = vec![false; dofs.count];
        let (mut vel_of, mut p_of) = (vec![u32::MAX; nodes], vec![u32::MAX; nodes]);
        let mut p_node = Vec::new();
        let (mut nv, mut np) = (0u32, 0u32);
        let mut block = vec![0u32; dofs.count];
        let mut held = Vec::new();
        for (u, idx) in dofs.index.iter().enumerate() {
            if idx[n] >= FIXED {
                continue;
            }
            // A node with any free velocity component gets a whole block; a prescribed
            // component in it (a symmetry plane, a free-slip wall) is an identity row.
            if (0..n).any(|c| idx[c] < FIXED) {
                vel_of[u] = nv;
                for c in 0..n {
                    if idx[c] < FIXED {
                        block[idx[c] as usize] = nv + c as u32;
                    } else {
                        held.push(nv + c as u32);
                    }
                }
                nv += n as u32;
            }
            is_pressure[idx[n] as usize] = true;
            block[idx[n] as usize] = np;
            p_of[u] = np;
            p_node.push(u as u32);
            np += 1;
        }
        let has_vel = |u: u32| vel_of[u as usize] != u32::MAX;
        // Offsets of each neighbour's velocity unknowns within a row of `A`.
        let mut voff = vec![0u32; graph.nbr.len()];
        // Reserved to their bounds (every graph entry with a velocity block): growing by pushes
        // copied them over and over.
        let entries = graph.nbr.len();
        let (mut a_ptr, mut g_ptr) = (Vec::with_capacity(nv as usize + 1), Vec::with_capacity(nv as usize + 1));
        let (mut a_col, mut g_col) = (Vec::with_capacity(n * n * entries), Vec::with_capacity(n * entries));
        a_ptr.push(0);
        g_ptr.push(0);
        let mut diag_at = vec![0u32; nv as usize];
        for u in 0..nodes {
            if vel_of[u] == u32::MAX {
                continue;
            }
            let nb = graph.neighbours(u);
            let mut o = 0;
            for (t, &b) in nb.iter().enumerate() {
                voff[graph.ptr[u] as usize + t] = o;
                if has_vel(b) {
                    o += n as u32;
                }
            }
            // Every component's row has the same columns: the first is built, the others copied.
            let (a0, g0) = (a_col.len(), g_col.len());
            let mut own = 0;
            for &b in nb {
                if has_vel(b) {
                    if b as usize == u {
                        own = a_col.len() - a0;
                    }
                    a_col.extend((0..n as u32).map(|k| vel_of[b as usize] + k));
                }
            }
            g_col.extend(nb.iter().map(|&b| p_of[b as usize]));
            let a_len = a_col.len() - a0;
            for i in 0..n {
                if i > 0 {
                    a_col.extend_from_within(a0..a0 + a_len);
                    g_col.extend_from_within(g0..g0 + nb.len());
                }
                diag_at[vel_of[u] as usize + i] = (a0 + i * a_len + own + i) as u32;
                a_ptr.push(a_col.len() as u32);
                g_ptr.push(g_col.len() as u32);
            }
        }
        // `C` has the graph's layout: unmeshed nodes have no neighbours.
        let (mut c_ptr, mut c_col) = (Vec::with_capacity(p_node.len() + 1), Vec::with_capacity(entries));
        c_ptr.push(0);
        for &u in &p_node {
            c_col.extend(graph.neighbours(u as usize).iter().map(|&b| p_of[b as usize]));
            c_ptr.push(c_col.len() as u32);
        }
        // S by columns: rows among c's neighbours and the neighbours of c's velocity
        // neighbours.
        let (s_col_ptr, s_rows) = graph.square(&p_node, &p_of, has_vel);
        let s_row_node: Vec<u32> = s_rows.iter().map(|&r| p_node[r as usize]).collect();
        let s_order = rank.map(|rank| order_by_rank(&graph, &p_node, rank));
        let s_full =
            Csr { row_ptr: s_col_ptr.iter().map(|&k| k as u32).collect(), val: vec![0.0; s_rows.len()], col: s_rows };
        let csr = |row_ptr: Vec<u32>, col: Vec<u32>| Csr { row_ptr, col, val: Vec::new() };
        let transpose = graph.transpose();
        let mut fs = Self {
            block,
            is_pressure,
            a: csr(a_ptr, a_col),
            dt: Vec::new(),
            g: csr(g_ptr, g_col),
            c: csr(c_ptr, c_col),
            nodes: elements.iter().flat_map(|e| e.as_ref().iter().copied()).collect(),
            free: dofs
                .index
                .iter()
                .map(|idx| (0..n).filter(|&c| idx[c] < FIXED).fold(0u8, |m, c| m | 1 << c))
                .collect(),
            voff,
            transpose,
            diag_at,
            held,
            vel_of,
            p_of,
            p_node,
            graph,
            s_lower_values: Vec::new(),
            s: None,
            s_full,
            s_row_node,
            s_lower: Vec::new(),
            s_order,
            a_direct: None,
            cg_iterations: 0,
            pressure_iterations: 0,
            pressure_cg,
            pressure_cg_iterations: 0,
        };
        if !pressure_cg {
            fs.cholesky_pattern()?;
        }
        Ok(fs)
    }

    /// The lower triangle of `(S + S^T) / 2` for the Cholesky factorisation, with the current
    /// values: each entry with the full entries of (b, c) and of (c, b). The pattern is
    /// symmetric and sorted, so column `pb` is asked for its rows `pc <= pb` in ascending
    /// order: a cursor per column finds them.
    fn cholesky_pattern(&mut self) -> Result<(), SparseError> {
        let np = self.p_node.len();
        let (ptr, rows) = (&self.s_full.row_ptr, &self.s_full.col);
        let mut next: Vec<usize> = ptr[..np].iter().map(|&k| k as usize).collect();
        // The pattern is symmetric: the lower triangle holds half the entries off the diagonal.
        let lower = (rows.len() + np) / 2;
        let (mut l_col_ptr, mut l_rows, mut s_lower) =
            (Vec::with_capacity(np + 1), Vec::with_capacity(lower), Vec::with_capacity(lower));
        l_col_ptr.push(0);
        for pc in 0..np {
            for k in ptr[pc] as usize..ptr[pc + 1] as usize {
                let pb = rows[k] as usize;
                if pb >= pc {
                    let t = next[pb];
                    debug_assert_eq!(rows[t] as usize, pc, "symmetric pattern");
                    next[pb] += 1;
                    l_rows.push(pb);
                    s_lower.push((k as u32, t as u32));
                }
            }
            l_col_ptr.push(l_rows.len());
        }
        let mut sp = Pattern::from_columns(np, l_col_ptr, l_rows)?;
        if let Some(order) = self.s_order.take() {
            sp.set_ordering(order)?;
        }
        self.s_lower_values = vec![0.0; s_lower.len()];
        self.s_lower = s_lower;
        self.symmetric_values();
        self.s = Some(sp);
        Ok(())
    }

    /// The Cholesky factor of `S`'s symmetric part (its pattern built first if need be).
    fn cholesky(&mut self) -> Result<Factor, SparseError> {
        if self.s.is_none() {
            self.cholesky_pattern()?;
        }
        self.s.as_mut().expect("built").cholesky(&self.s_lower_values)
    }

    /// The elimination order of the pressure unknowns, as nodes, and the factor's entries per
    /// unknown, once `S` has been factorised.
    pub fn pressure_order(&self) -> Option<(Vec<u32>, f64)> {
        let (order, fill) = self.s.as_ref()?.cholesky_order()?;
        Some((order.iter().map(|&b| self.p_node[b]).collect(), fill as f64 / self.p_node.len().max(1) as f64))
    }

    /// Clears the blocks for [`Self::scatter`].
    pub fn clear(&mut self) {
        for m in [&mut self.a, &mut self.g, &mut self.c] {
            m.val.clear();
            m.val.resize(m.col.len(), 0.0);
        }
        self.dt.clear();
        self.dt.resize(self.g.col.len(), 0.0);
    }

    /// Adds the element matrices `k` of the elements from `first` on into the blocks.
    /// Prescribed velocity components' rows and columns stay out (their values are in the
    /// right-hand side already).
    pub fn scatter<D: Dim>(&mut self, first: usize, k: &[f64]) {
        let (n, v) = (D::N, D::V);
        let s = (n + 1) * v;
        let Self { a, g, dt, c, graph, nodes, free, voff, vel_of, p_of, .. } = self;
        let full = (1u8 << n) - 1;
        let count = k.len() / (s * s);
        for (i, ids) in nodes[first * v..(first + count) * v].chunks_exact(v).enumerate() {
            let e = first + i;
            let ke = &k[i * s * s..(i + 1) * s * s];
            let slots = &graph.slot[e * v * v..(e + 1) * v * v];
            for (ia, &ua) in ids.iter().enumerate() {
                let ua = ua as usize;
                let (va, fa, lo_a) = (vel_of[ua], free[ua], graph.ptr[ua] as usize);
                let c_row = c.row_ptr[p_of[ua] as usize] as usize;
                for (ib, &ub) in ids.iter().enumerate() {
                    let ub = ub as usize;
                    let (vb, fb) = (vel_of[ub], free[ub]);
                    let sl = slots[ia * v + ib] as usize;
                    // Entry (ci, cj) of the node pair.
                    let kab = |ci: usize, cj: usize| ke[(ia * (n + 1) + ci) * s + ib * (n + 1) + cj];
                    if fa == full && fb == full {
                        // Both nodes' velocities free (most pairs): no test per component.
                        debug_assert!(va != u32::MAX && vb != u32::MAX, "free components have a block");
                        let rel_b = slots[ib * v + ia] as usize - graph.ptr[ub] as usize;
                        for ci in 0..n {
                            let j = va as usize + ci;
                            let row = &ke[(ia * (n + 1) + ci) * s + ib * (n + 1)..][..n + 1];
                            let at = a.row_ptr[j] as usize + voff[sl] as usize;
                            a.val[at..at + n].iter_mut().zip(row).for_each(|(x, k)| *x += k);
                            g.val[g.row_ptr[j] as usize + sl - lo_a] += row[n];
                            dt[g.row_ptr[vb as usize + ci] as usize + rel_b] += kab(n, ci);
                        }
                        c.val[c_row + sl - lo_a] += kab(n, n);
                        continue;
                    }
                    if va != u32::MAX {
                        for ci in (0..n).filter(|&ci| fa & 1 << ci != 0) {
                            let j = va as usize + ci;
                            if vb != u32::MAX {
                                let at = a.row_ptr[j] as usize + voff[sl] as usize;
                                for cj in (0..n).filter(|&cj| fb & 1 << cj != 0) {
                                    a.val[at + cj] += kab(ci, cj);
                                }
                            }
                            g.val[g.row_ptr[j] as usize + sl - lo_a] += kab(ci, n);
                        }
                    }
                    if vb != u32::MAX {
                        // D_(a),(b, cj) goes to D^T row (b, cj), column a.
                        let rel_b = slots[ib * v + ia] as usize - graph.ptr[ub] as usize;
                        for cj in (0..n).filter(|&cj| fb & 1 << cj != 0) {
                            dt[g.row_ptr[vb as usize + cj] as usize + rel_b] += kab(n, cj);
                        }
                    }
                    c.val[c_row + sl - lo_a] += kab(n, n);
                }
            }
        }
    }

    /// The values of `S = C - D diag(A)^-1 G`, column by column, and of its symmetric part.
    fn schur_values(&mut self, diag: &[f64], n: usize) {
        let nodes = self.vel_of.len();
        let mut work = vec![0.0; nodes];
        for pc in 0..self.p_node.len() {
            let c = self.p_node[pc] as usize;
            let lo = self.graph.ptr[c] as usize;
            let nb_c = self.graph.neighbours(c);
            for (t, &b) in nb_c.iter().enumerate() {
                work[b as usize] += self.c.val[self.transpose[lo + t] as usize];
            }
            for (t, &a) in nb_c.iter().enumerate() {
                let va = self.vel_of[a as usize];
                if va == u32::MAX {
                    continue;
                }
                let nb_a = self.graph.neighbours(a as usize);
                let tc = self.transpose[lo + t] as usize - self.graph.ptr[a as usize] as usize;
                // `term(i)`: component `i`'s entry of `G` over its diagonal, and its row of
                // `D^T`. All of `a`'s rows have its neighbours' layout, so one pass over them
                // subtracts every component's term (in component order, as separate passes
                // would: the same rounding).
                let term = |i: usize| {
                    let j = va as usize + i;
                    let gi = self.g.row_ptr[j] as usize;
                    (self.g.val[gi + tc] / diag[j], &self.dt[gi..gi + nb_a.len()])
                };
                match n {
                    2 => subtract_terms(&mut work, nb_a, [term(0), term(1)]),
                    3 => subtract_terms(&mut work, nb_a, [term(0), term(1), term(2)]),
                    _ => unreachable!("velocities have 2 or 3 components"),
                }
            }
            for k in self.s_full.range(pc) {
                let b = self.s_row_node[k] as usize;
                self.s_full.val[k] = work[b];
                work[b] = 0.0;
            }
        }
        self.symmetric_values();
    }

    /// The values of the lower triangle of `(S + S^T) / 2` from `S`'s (none before its pattern
    /// is built).
    fn symmetric_values(&mut self) {
        let full = &self.s_full.val;
        for (v, &(k, t)) in self.s_lower_values.iter_mut().zip(&self.s_lower) {
            *v = 0.5 * (full[k as usize] + full[t as usize]);
        }
    }

    /// Solves `S dp = r` (in place) by flexible GMRES preconditioned with the symmetric part of
    /// `S` (its Cholesky factor, or conjugate gradients on it): `S` is not symmetric (mid-step
    /// divergence, PSPG acceleration term), and its symmetric part alone leaves the splitting
    /// converging at 0.2-0.3 per iteration instead of the monolithic 0.03 (measured on the dam
    /// break). GMRES minimises the residual over the directions Richardson iterations with the
    /// same preconditioner would take, so it needs no more preconditioner solves for the same
    /// residual; flexible (the preconditioned directions kept), because the conjugate-gradient
    /// preconditioner is inexact and may switch to the factor part-way.
    fn pressure(&mut self, r: &mut [f64]) -> Result<(), SparseError> {
        const MAX_INNER: usize = 10;
        const INNER_TOLERANCE: f64 = 1e-3;
        let mut factor = if self.pressure_cg { None } else { Some(self.cholesky()?) };
        let diag = if self.pressure_cg { self.s_diagonal()? } else { Vec::new() };
        let np = r.len();
        let beta = dot(r, r).sqrt();
        if beta == 0.0 {
            return Ok(());
        }
        // Arnoldi basis `v`, preconditioned directions `z`, Hessenberg columns `h` (rotated),
        // and the rotated right-hand side `g` of the small least-squares problem.
        let mut v: Vec<Vec<f64>> = vec![r.iter().map(|x| x / beta).collect()];
        let mut z: Vec<Vec<f64>> = Vec::new();
        let mut h: Vec<Vec<f64>> = Vec::new();
        let (mut cs, mut sn, mut g): (Vec<f64>, Vec<f64>, _) = (Vec::new(), Vec::new(), vec![beta]);
        let mut w = vec![0.0; np];
        for j in 0..MAX_INNER {
            let mut zj = v[j].clone();
            if factor.is_none() {
                let mut x = vec![0.0; np];
                let (it, converged) = self.symmetric_cg(&diag, &zj, &mut x);
                self.pressure_cg_iterations += it as u64;
                if converged {
                    zj = x;
                } else {
                    // As the momentum solve does: the exact factor for the rest of this solve.
                    factor = Some(self.cholesky()?);
                }
            }
            if let Some(f) = &factor {
                f.solve(&mut zj)?;
            }
            // w = S z_j, with S stored by columns.
            self.s_full.mul_t(&zj, &mut w);
            z.push(zj);
            let mut hj = Vec::with_capacity(j + 2);
            for vi in &v {
                let hij = dot(&w, vi);
                w.iter_mut().zip(vi).for_each(|(a, b)| *a -= hij * b);
                hj.push(hij);
            }
            let norm = dot(&w, &w).sqrt();
            hj.push(norm);
            for i in 0..j {
                let (a, b) = (hj[i], hj[i + 1]);
                hj[i] = cs[i] * a + sn[i] * b;
                hj[i + 1] = -sn[i] * a + cs[i] * b;
            }
            let rho = hj[j].hypot(hj[j + 1]);
            let (c, s) = if rho == 0.0 { (1.0, 0.0) } else { (hj[j] / rho, hj[j + 1] / rho) };
            hj[j] = rho;
            hj[j + 1] = 0.0;
            cs.push(c);
            sn.push(s);
            g.push(-s * g[j]);
            g[j] *= c;
            h.push(hj);
            self.pressure_iterations += 1;
            if g[j + 1].abs() <= INNER_TOLERANCE * beta || norm == 0.0 {
                break;
            }
            v.push(w.iter().map(|x| x / norm).collect());
        }
        // dp = Z y, with H y = g (upper triangular after the rotations).
        let k = h.len();
        let mut y = vec![0.0; k];
        for i in (0..k).rev() {
            let acc: f64 = (i + 1..k).map(|m| h[m][i] * y[m]).sum();
            y[i] = (g[i] - acc) / h[i][i];
        }
        r.iter_mut().for_each(|x| *x = 0.0);
        for (zi, yi) in z.iter().zip(&y) {
            r.iter_mut().zip(zi).for_each(|(x, a)| *x += yi * a);
        }
        if r.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(SparseError::NonFinite) }
    }

    /// The diagonal of `S` (every node is its own neighbour in the pattern), which must be
    /// positive for Jacobi's preconditioner.
    fn s_diagonal(&self) -> Result<Vec<f64>, SparseError> {
        (0..self.p_node.len())
            .map(|pc| {
                let own = self.p_node[pc];
                let k = self.s_full.range(pc).find(|&k| self.s_row_node[k] == own).expect("the diagonal is in S");
                let d = self.s_full.val[k];
                if d.is_finite() && d > 0.0 {
                    Ok(d)
                } else {
                    Err(SparseError::Factor(format!("pressure operator: diagonal {d} at node {own}, not positive")))
                }
            })
            .collect()
    }

    /// `(S + S^T) / 2 z = b` by Jacobi-preconditioned conjugate gradients, matrix-free (from
    /// `S` by columns and its transpose): the iterations taken and whether they converged (not
    /// within the limit, or broke down on a symmetric part that is not positive definite).
    fn symmetric_cg(&self, diag: &[f64], b: &[f64], z: &mut [f64]) -> (usize, bool) {
        const MAX_CG: usize = 2000;
        const TOLERANCE: f64 = 1e-4;
        let mut t = vec![0.0; b.len()];
        let op = |x: &[f64], y: &mut [f64]| {
            self.s_full.mul(x, y);
            self.s_full.mul_t(x, &mut t);
            y.iter_mut().zip(&t).for_each(|(a, b)| *a = 0.5 * (*a + b));
        };
        match pcg_with(op, diag, b, z, TOLERANCE, MAX_CG) {
            Some(it) => (it, true),
            None => (MAX_CG, false),
        }
    }

    /// One splitting iteration on the element matrices scattered since [`Self::clear`] and the
    /// right-hand side in `local`: `x` holds the last iterate (all unknowns) and receives the
    /// next one.
    pub fn solve<D: Dim>(&mut self, local: &Local, x: &mut [f64], cg_tolerance: f64) -> Result<(), SparseError> {
        for &j in &self.held {
            self.a.val[self.diag_at[j as usize] as usize] = 1.0;
        }
        let (nv, np) = (self.a.rows(), self.c.rows());
        let (mut v, mut p, mut f, mut gq) = (vec![0.0; nv], vec![0.0; np], vec![0.0; nv], vec![0.0; np]);
        for i in 0..x.len() {
            let b = self.block[i] as usize;
            if self.is_pressure[i] {
                p[b] = x[i];
                gq[b] = local.rhs[i];
            } else {
                v[b] = x[i];
                f[b] = local.rhs[i];
            }
        }
        // 1. Momentum with the last pressure.
        let mut tmp = vec![0.0; nv];
        self.g.mul(&p, &mut tmp);
        f.iter_mut().zip(&tmp).for_each(|(fi, t)| *fi -= t);
        let diag: Vec<f64> = self.diag_at.iter().map(|&k| self.a.val[k as usize]).collect();
        self.momentum(&f, &diag, &mut v, cg_tolerance)?;
        // 2. Pressure increment.
        let mut r = vec![0.0; np];
        self.g.mul_t_of(&self.dt, &v, &mut r);
        let mut cp = vec![0.0; np];
        self.c.mul(&p, &mut cp);
        for b in 0..np {
            r[b] = gq[b] - r[b] - cp[b];
        }
        self.schur_values(&diag, D::N);
        self.pressure(&mut r)?;
        // 3. Correction.
        self.g.mul(&r, &mut tmp);
        for j in 0..nv {
            v[j] -= tmp[j] / diag[j];
        }
        for i in 0..x.len() {
            let b = self.block[i] as usize;
            x[i] = if self.is_pressure[i] { p[b] + r[b] } else { v[b] };
        }
        Ok(())
    }

    /// Solves `A v = f` (warm start in `v`).
    fn momentum(&mut self, f: &[f64], diag: &[f64], v: &mut [f64], tol: f64) -> Result<(), SparseError> {
        const MAX_CG: usize = 400;
        if let Some(it) = pcg(&self.a, diag, f, v, tol, MAX_CG) {
            self.cg_iterations += it as u64;
            return Ok(());
        }
        self.cg_iterations += MAX_CG as u64;
        // `A` is symmetric: the lower triangle by columns is the upper one by rows.
        let a = &self.a;
        let upper = |j: usize| a.range(j).filter(move |&k| a.col[k] as usize >= j);
        let vals: Vec<f64> = (0..a.rows()).flat_map(|j| upper(j).map(|k| a.val[k])).collect();
        if self.a_direct.is_none() {
            let mut col_ptr = vec![0usize];
            let mut rows = Vec::new();
            for j in 0..a.rows() {
                rows.extend(upper(j).map(|k| a.col[k] as usize));
                col_ptr.push(rows.len());
            }
            self.a_direct = Some(Pattern::from_columns(a.rows(), col_ptr, rows)?);
        }
        v.copy_from_slice(f);
        self.a_direct.as_mut().expect("set").cholesky_solve(&vals, v)
    }
}

/// Jacobi-preconditioned conjugate gradients for `A x = b` from the guess in `x`, until
/// `|r| <= tol |b|`; the iterations taken, or `None` after `max` without converging.
pub(crate) fn pcg(a: &Csr, diag: &[f64], b: &[f64], x: &mut [f64], tol: f64, max: usize) -> Option<usize> {
    pcg_with(|x, y| a.mul(x, y), diag, b, x, tol, max)
}

/// [`pcg`] with the operator given as `op(x, y)`: `y = A x`.
pub(crate) fn pcg_with(
    mut op: impl FnMut(&[f64], &mut [f64]),
    diag: &[f64],
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max: usize,
) -> Option<usize> {
    let n = b.len();
    let bn = dot(b, b).sqrt();
    if bn == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return Some(0);
    }
    let mut r = vec![0.0; n];
    op(x, &mut r);
    r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let mut p: Vec<f64> = r.iter().zip(diag).map(|(ri, d)| ri / d).collect();
    let mut rz = dot(&r, &p);
    let mut rr = dot(&r, &r);
    let mut q = vec![0.0; n];
    for it in 0..=max {
        if rr.sqrt() <= tol * bn {
            return Some(it);
        }
        if it == max {
            break;
        }
        op(&p, &mut q);
        let pq = dot(&p, &q);
        if pq.is_nan() || pq <= 0.0 {
            return None;
        }
        if rz.is_nan() || rz <= 0.0 {
            return None;
        }
        let alpha = rz / pq;
        // One pass for the update and both reductions; the preconditioned residual
        // `z = r / diag` is formed again where the direction needs it instead of stored (three
        // passes over the vectors per iteration instead of five, the same sums in the same
        // order).
        let (mut rz_new, mut rr_new) = (0.0, 0.0);
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
            rz_new += r[i] * (r[i] / diag[i]);
            rr_new += r[i] * r[i];
        }
        let beta = rz_new / rz;
        (rz, rr) = (rz_new, rr_new);
        for i in 0..n {
            p[i] = r[i] / diag[i] + beta * p[i];
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use pfem_core::D2;

    /// A 3 x 3 lattice of nodes (8 triangles), every velocity and pressure an unknown.
    fn lattice() -> (Vec<[u32; 3]>, Dofs) {
        let at = |i: u32, j: u32| j * 3 + i;
        let mut elements = Vec::new();
        for j in 0..2 {
            for i in 0..2 {
                elements.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                elements.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        let dofs = Dofs::new::<D2>(&elements, &[false; 9], &[0; 9]);
        (elements, dofs)
    }

    #[test]
    fn the_conjugate_gradient_path_builds_the_same_cholesky_factor_when_it_needs_one() {
        let (elements, dofs) = lattice();
        let build = |cg: bool| {
            let mut fs = Fractional::new::<D2>(&elements, &dofs, Graph::new::<D2>(&elements, 9), None, cg).unwrap();
            // A symmetric, diagonally dominant S in its pattern (each node has at most 8 others).
            for pc in 0..fs.p_node.len() {
                for k in fs.s_full.range(pc) {
                    let own = fs.s_full.col[k] as usize == pc;
                    fs.s_full.val[k] = if own { 10.0 + pc as f64 } else { -1.0 };
                }
            }
            fs.symmetric_values();
            fs
        };
        let (mut eager, mut lazy) = (build(false), build(true));
        assert!(eager.s.is_some() && lazy.s.is_none(), "only the Cholesky path builds the pattern up front");
        let b: Vec<f64> = (0..9).map(|i| 1.0 + i as f64).collect();
        let (mut x, mut y) = (b.clone(), b.clone());
        eager.cholesky().unwrap().solve(&mut x).unwrap();
        lazy.cholesky().unwrap().solve(&mut y).unwrap();
        assert_eq!(x, y);
        // And it solves S x = b.
        let mut sx = vec![0.0; 9];
        lazy.s_full.mul_t(&x, &mut sx);
        assert!(sx.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-12), "{sx:?}");
    }

    #[test]
    fn the_pressure_increment_reaches_its_tolerance_on_a_nonsymmetric_operator() {
        // The lattice of the test above, with S nonsymmetric (a skew part as large as the
        // symmetric coupling), by both preconditioners.
        let (elements, dofs) = lattice();
        for cg in [false, true] {
            let mut fs = Fractional::new::<D2>(&elements, &dofs, Graph::new::<D2>(&elements, 9), None, cg).unwrap();
            for pc in 0..fs.p_node.len() {
                for k in fs.s_full.range(pc) {
                    let row = fs.s_full.col[k] as usize;
                    fs.s_full.val[k] = match row.cmp(&pc) {
                        std::cmp::Ordering::Equal => 6.0 + pc as f64,
                        std::cmp::Ordering::Less => -1.8,
                        std::cmp::Ordering::Greater => -0.2,
                    };
                }
            }
            fs.symmetric_values();
            let b: Vec<f64> = (0..9).map(|i| (1.0 + i as f64).sin()).collect();
            let mut dp = b.clone();
            fs.pressure(&mut dp).unwrap();
            let mut sx = vec![0.0; 9];
            fs.s_full.mul_t(&dp, &mut sx);
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let res: Vec<f64> = b.iter().zip(&sx).map(|(a, c)| a - c).collect();
            assert!(norm(&res) <= 1e-3 * norm(&b), "cg {cg}: residual {:e} of {:e}", norm(&res), norm(&b));
            // The symmetric part alone is not the operator: more than one iteration.
            assert!((2..=10).contains(&fs.pressure_iterations), "cg {cg}: {} iterations", fs.pressure_iterations);
        }
    }

    #[test]
    fn pcg_solves_an_spd_system() {
        // [[4, 1], [1, 3]].
        let a = Csr { row_ptr: vec![0, 2, 4], col: vec![0, 1, 0, 1], val: vec![4.0, 1.0, 1.0, 3.0] };
        let mut x = vec![0.0; 2];
        let it = pcg(&a, &[4.0, 3.0], &[1.0, 2.0], &mut x, 1e-12, 10).unwrap();
        assert!(it <= 2, "{it}");
        assert!((x[0] - 1.0 / 11.0).abs() < 1e-12 && (x[1] - 7.0 / 11.0).abs() < 1e-12, "{x:?}");
        let mut y = vec![0.0; 2];
        a.mul_t(&[1.0, 1.0], &mut y);
        assert_eq!(y, vec![5.0, 4.0]);
    }
}
