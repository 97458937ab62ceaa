//! The monolithic scheme: velocity and pressure in one sparse system per nonlinear iteration,
//! factorised by faer's LU with the symbolic analysis kept while the mesh and the constraints
//! stay the same.
//!
//! Unknowns: `N` velocity components per meshed non-wall node and one pressure per meshed node
//! (wall nodes carry a pressure; their velocity is prescribed and eliminated). Each element's
//! matrix is computed in parallel into its own block of a buffer; the sparse values are then
//! gathered from that buffer by an index list built once per pattern.

use crate::element::{self, ElementInput};
use pfem_core::math::Dim;
use pfem_core::node_graph::Graph;
use pfem_core::sparse::{Pattern, SparseError};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The current nonlinear iterate: positions, velocities and pressures per particle.
pub struct Iterate<'a> {
    /// Positions at the start of the step.
    pub x0: &'a [[f64; 3]],
    /// End-of-step positions.
    pub x: &'a [[f64; 3]],
    /// Velocities.
    pub v: &'a [[f64; 3]],
    /// Pressures.
    pub p: &'a [f64],
    /// Per element: flat (see [`element::flat`]), so neither a measure of zero nor its sign
    /// fails the assembly.
    pub flat: &'a [bool],
}

/// Unknown numbering of one mesh.
pub struct Dofs {
    /// Per particle and component (`N` velocity components, then pressure): the unknown, or
    /// `FIXED` / `NONE`.
    pub index: Vec<[u32; 4]>,
    /// Number of unknowns.
    pub count: usize,
    /// Velocity unknowns (for norms).
    pub velocity: Vec<u32>,
}

/// A prescribed component.
pub const FIXED: u32 = u32::MAX - 1;
/// A particle outside the mesh.
pub const NONE: u32 = u32::MAX;

impl Dofs {
    /// Numbers the unknowns node by node: meshed nodes get a pressure, and a velocity unless
    /// `fixed[i]`; bit `k` of `normal[i]` prescribes component `k` alone (a symmetry plane).
    pub fn new<D: Dim>(elements: &[D::Simplex], fixed: &[bool], normal: &[u8]) -> Self {
        let n = fixed.len();
        let mut meshed = vec![false; n];
        for s in elements {
            for &v in s.as_ref() {
                meshed[v as usize] = true;
            }
        }
        let mut index = vec![[NONE; 4]; n];
        let mut count = 0u32;
        let mut velocity = Vec::new();
        for i in 0..n {
            if !meshed[i] {
                continue;
            }
            for c in 0..D::N {
                if fixed[i] || normal.get(i).is_some_and(|&m| m & 1 << c != 0) {
                    index[i][c] = FIXED;
                } else {
                    index[i][c] = count;
                    velocity.push(count);
                    count += 1;
                }
            }
            index[i][D::N] = count;
            count += 1;
        }
        Self { index, count: count as usize, velocity }
    }

    /// The number of pressure unknowns (one per meshed node).
    pub fn pressures(&self) -> usize {
        self.count - self.velocity.len()
    }
}

/// The element matrices and vectors of one assembly (shared by the implicit schemes), with
/// prescribed velocities eliminated, and the assembled right-hand side.
pub struct Local {
    /// Element matrices, `s x s` each, row-major (`s = (N + 1) V`): every element's, or after an
    /// assembly with a sink the last chunk's only.
    pub k: Vec<f64>,
    /// Element vectors.
    pub f: Vec<f64>,
    /// Assembled right-hand side, indexed by unknown.
    pub rhs: Vec<f64>,
}

impl Local {
    /// Buffers for `elements` elements and `unknowns` unknowns (the matrices' buffer is sized by
    /// each assembly: every element's, or one chunk's).
    pub fn new<D: Dim>(elements: usize, unknowns: usize) -> Self {
        let s = (D::N + 1) * D::V;
        Self { k: Vec::new(), f: vec![0.0; elements * s], rhs: vec![0.0; unknowns] }
    }

    /// The same buffers resized for another mesh (their memory reused: allocating megabytes
    /// anew every step costs page faults).
    pub fn resized<D: Dim>(mut self, elements: usize, unknowns: usize) -> Self {
        let s = (D::N + 1) * D::V;
        self.f.resize(elements * s, 0.0);
        self.rhs.resize(unknowns, 0.0);
        self
    }

    /// Computes every element's Picard matrix and vector at the iterate's positions in parallel,
    /// eliminates prescribed velocities and assembles the right-hand side.
    /// `props(e, geometry, nodal velocities, mean pressure)` gives element `e`'s input;
    /// `prescribed[i]` the velocity of fixed nodes. Fails with the first element whose measure
    /// is not positive.
    ///
    /// With a `sink`, the matrices are computed [`chunk_len`] elements at a time, each chunk's
    /// handed to `sink(first element, matrices)` and then overwritten by the next chunk's: a
    /// scheme that only adds them into its blocks keeps a chunk's worth (2 KB per tetrahedron)
    /// instead of the whole mesh's, and reads them while they are still in the cache. Elements
    /// past a failed chunk are not computed, but the chunks before it have gone to the sink: the
    /// caller discards what it added. Without a sink, `k` keeps every element's matrix.
    pub fn assemble<D: Dim, F>(
        &mut self,
        elements: &[D::Simplex],
        dofs: &Dofs,
        prescribed: &[[f64; 3]],
        it: &Iterate<'_>,
        props: F,
        mut sink: Option<&mut ChunkSink<'_>>,
    ) -> Result<(), usize>
    where
        F: Fn(usize, &element::Geometry, &[[f64; 3]], f64) -> ElementInput + Sync,
    {
        let s = (D::N + 1) * D::V;
        let len = if sink.is_some() { chunk_len::<D>() } else { elements.len() }.max(1);
        self.k.resize(len.min(elements.len()) * s * s, 0.0);
        for first in (0..elements.len()).step_by(len) {
            let count = len.min(elements.len() - first);
            let bad = AtomicUsize::new(usize::MAX);
            let (k, f) = (&mut self.k[..count * s * s], &mut self.f[first * s..(first + count) * s]);
            k.par_chunks_mut(s * s).zip(f.par_chunks_mut(s)).enumerate().for_each(|(i, (k, f))| {
                if !picard_element::<D, F>(elements, dofs, prescribed, it, &props, first + i, k, f) {
                    bad.fetch_min(first + i, Ordering::Relaxed);
                }
            });
            let bad = bad.into_inner();
            if bad != usize::MAX {
                return Err(bad);
            }
            if let Some(sink) = sink.as_mut() {
                sink(first, k);
            }
        }
        self.finish::<D>(elements, dofs, usize::MAX)
    }

    /// Newton: every element's Jacobian of its residual `R(u) = K(u) u - f(u)` (the Picard
    /// matrix and vector at the geometry and viscosity of `u`) by forward differences in its own
    /// unknowns, into `k`, and `-R` into the right-hand side: the solve then gives the update.
    /// `position(i, v)` is where node `i` ends the step moving at velocity `v` (for prescribed
    /// nodes, their own motion). Differences rather than a derived Jacobian: the residual
    /// depends on the velocity through the geometry (the element's end position) and the
    /// apparent viscosity of every rheology, and one routine covers all of them; the step,
    /// sqrt(eps) relative, leaves an error of about 1e-8 in the Jacobian, well below the
    /// convergence tolerance's effect. Without `jacobian` only `-R` is computed (a chord
    /// iteration reuses the last factorised Jacobian).
    #[allow(clippy::too_many_arguments)] // the inputs of one assembly, each used once
    pub fn assemble_newton<D: Dim, F, P>(
        &mut self,
        elements: &[D::Simplex],
        dofs: &Dofs,
        it: &Iterate<'_>,
        scale: [f64; 2],
        jacobian: bool,
        position: P,
        props: F,
    ) -> Result<(), usize>
    where
        F: Fn(usize, &element::Geometry, &[[f64; 3]], f64) -> ElementInput + Sync,
        P: Fn(usize, &[f64; 3]) -> [f64; 3] + Sync,
    {
        let (n, nv) = (D::N, D::V);
        let s = (n + 1) * nv;
        self.k.resize(elements.len() * s * s, 0.0);
        let bad = AtomicUsize::new(usize::MAX);
        self.k.par_chunks_mut(s * s).zip(self.f.par_chunks_mut(s)).enumerate().for_each(|(e, (jac, f))| {
            let ids = elements[e].as_ref();
            let xs = element::gather::<D>(ids, it.x0);
            let residual = |u: &[f64], r: &mut [f64]| -> bool {
                let (mut xe, mut ve, mut pm) = ([[0.0; 3]; 4], [[0.0; 3]; 4], 0.0);
                for a in 0..nv {
                    for c in 0..n {
                        ve[a][c] = u[a * (n + 1) + c];
                    }
                    xe[a] = position(ids[a] as usize, &ve[a]);
                    pm += u[a * (n + 1) + n] / nv as f64;
                }
                let g = element::geometry::<D>(&xe[..nv]);
                if !it.flat[e] && (g.measure.is_nan() || g.measure <= 0.0) {
                    return false;
                }
                let mid = element::geometry::<D>(&element::midpoints(&xe, &xs)[..nv]);
                let inp = props(e, &g, &ve[..nv], pm);
                let (mut k, mut fe) = ([0.0; element::MAX_LOCAL * element::MAX_LOCAL], [0.0; element::MAX_LOCAL]);
                element::picard::<D>(&g, &mid, &inp, &mut k, &mut fe);
                for i in 0..s {
                    r[i] = (0..s).map(|j| k[i * s + j] * u[j]).sum::<f64>() - fe[i];
                }
                true
            };
            let mut u = [0.0; element::MAX_LOCAL];
            for (a, &v) in ids.iter().enumerate() {
                for c in 0..n {
                    u[a * (n + 1) + c] = it.v[v as usize][c];
                }
                u[a * (n + 1) + n] = it.p[v as usize];
            }
            let (mut r0, mut r1) = ([0.0; element::MAX_LOCAL], [0.0; element::MAX_LOCAL]);
            if !residual(&u[..s], &mut r0[..s]) {
                bad.fetch_min(e, Ordering::Relaxed);
                return;
            }
            jac.iter_mut().for_each(|x| *x = 0.0);
            for (a, &v) in ids.iter().enumerate().filter(|_| jacobian) {
                for c in 0..=n {
                    if dofs.index[v as usize][c] >= FIXED {
                        continue;
                    }
                    let j = a * (n + 1) + c;
                    let typical = if c < n { scale[0] } else { scale[1] };
                    let h = 1.5e-8 * u[j].abs().max(typical);
                    let keep = u[j];
                    u[j] = keep + h;
                    let step = u[j] - keep; // the step as represented
                    if !residual(&u[..s], &mut r1[..s]) {
                        // The perturbed geometry inverted: the other side.
                        u[j] = keep - h;
                        if !residual(&u[..s], &mut r1[..s]) {
                            bad.fetch_min(e, Ordering::Relaxed);
                            return;
                        }
                        for i in 0..s {
                            jac[i * s + j] = (r0[i] - r1[i]) / step;
                        }
                    } else {
                        for i in 0..s {
                            jac[i * s + j] = (r1[i] - r0[i]) / step;
                        }
                    }
                    u[j] = keep;
                }
            }
            for i in 0..s {
                f[i] = -r0[i];
            }
        });
        self.finish::<D>(elements, dofs, bad.into_inner())
    }

    /// Assembles the right-hand side from the element vectors (or reports the bad element).
    fn finish<D: Dim>(&mut self, elements: &[D::Simplex], dofs: &Dofs, bad: usize) -> Result<(), usize> {
        let s = (D::N + 1) * D::V;
        if bad != usize::MAX {
            return Err(bad);
        }
        self.rhs.iter_mut().for_each(|r| *r = 0.0);
        for (e, el) in elements.iter().enumerate() {
            for (a, &v) in el.as_ref().iter().enumerate() {
                for c in 0..=D::N {
                    let d = dofs.index[v as usize][c];
                    if d < FIXED {
                        self.rhs[d as usize] += self.f[e * s + a * (D::N + 1) + c];
                    }
                }
            }
        }
        Ok(())
    }
}

/// Receives a chunk of element matrices: `(first element, matrices)` (see [`Local::assemble`]).
pub type ChunkSink<'a> = dyn FnMut(usize, &[f64]) + 'a;

/// Elements per chunk of [`Local::assemble`] with a sink: their matrices take about 512 KB, half
/// of a 1 MB L2 cache per core, as on the machines this was measured on (256 tetrahedra, 809
/// triangles).
fn chunk_len<D: Dim>() -> usize {
    let s = (D::N + 1) * D::V;
    (512 * 1024 / (s * s * std::mem::size_of::<f64>())).max(1)
}

/// Element `e`'s Picard matrix `k` and vector `f` at the iterate's positions, prescribed
/// velocities eliminated (see [`Local::assemble`]); false if its measure is not positive.
#[allow(clippy::too_many_arguments)] // the inputs of one element's assembly
fn picard_element<D: Dim, F>(
    elements: &[D::Simplex],
    dofs: &Dofs,
    prescribed: &[[f64; 3]],
    it: &Iterate<'_>,
    props: &F,
    e: usize,
    k: &mut [f64],
    f: &mut [f64],
) -> bool
where
    F: Fn(usize, &element::Geometry, &[[f64; 3]], f64) -> ElementInput,
{
    let s = (D::N + 1) * D::V;
    let ids = elements[e].as_ref();
    let xe = element::gather::<D>(ids, it.x);
    let xm = element::midpoints(&xe, &element::gather::<D>(ids, it.x0));
    let g = element::geometry::<D>(&xe[..D::V]);
    let mid = element::geometry::<D>(&xm[..D::V]);
    if !it.flat[e] && (g.measure.is_nan() || g.measure <= 0.0) {
        return false;
    }
    let ve = element::gather::<D>(ids, it.v);
    let pm = ids.iter().map(|&v| it.p[v as usize]).sum::<f64>() / D::V as f64;
    let inp = props(e, &g, &ve[..D::V], pm);
    element::picard::<D>(&g, &mid, &inp, k, f);
    // Eliminate prescribed velocities.
    for (a, &v) in ids.iter().enumerate() {
        for c in 0..D::N {
            if dofs.index[v as usize][c] == FIXED {
                let col = a * (D::N + 1) + c;
                let val = prescribed[v as usize][c];
                if val != 0.0 {
                    for r in 0..s {
                        f[r] -= k[r * s + col] * val;
                    }
                }
            }
        }
    }
    true
}

/// Unknowns of node `u`.
pub fn unknowns_of(dofs: &Dofs, u: usize, n: usize) -> u32 {
    (0..=n).filter(|&c| dofs.index[u][c] < FIXED).count() as u32
}

/// The monolithic system of one mesh and numbering: its pattern by columns (with the symbolic
/// LU) and where each element entry lands.
pub struct System {
    /// Pattern and symbolic factorisation.
    pub pattern: Pattern,
    /// Per element node pair (`V x V` per element, from the node graph), the offset of the row
    /// node's unknowns within the column node's columns: with `col_ptr` and each node's first
    /// unknown it places every element entry (a list of positions per entry would be built
    /// anew for almost every mesh and used once or twice).
    at: Vec<u32>,
    /// Start of each column in `values`.
    col_ptr: Vec<u32>,
    /// Nodes per element.
    v: usize,
    /// Per element and local unknown: the global unknown (`u32::MAX`: prescribed), for the
    /// chord iterations' residual, computed element by element.
    dof: Vec<u32>,
    /// Sparse values.
    pub values: Vec<f64>,
    /// The LU without pivoting met a vanishing pivot on this pattern: faer's pivoting LU (in
    /// COLAMD's column order) from then on.
    pivoting: bool,
    /// The fallback happened and was not yet reported ([`Self::take_fallback`]).
    fell_back: bool,
}

/// The elimination order of the LU without pivoting: AMD on the node graph, each node's
/// unknowns together, its velocity before its pressure (the pressure's pivot then has the
/// velocity's part; see `pfem_core::sparse::Pattern::unpivoted_solve`).
fn lu_order<D: Dim>(graph: &Graph, dofs: &Dofs) -> Result<Vec<usize>, SparseError> {
    let nodes = dofs.index.len();
    let meshed: Vec<u32> = (0..nodes as u32).filter(|&u| dofs.index[u as usize][D::N] < FIXED).collect();
    let mut local = vec![u32::MAX; nodes];
    for (i, &u) in meshed.iter().enumerate() {
        local[u as usize] = i as u32;
    }
    // The graph's nodes are the meshed ones (both come from the same elements).
    let mut ptr = vec![0usize];
    let mut rows = Vec::new();
    for &u in &meshed {
        rows.extend(graph.neighbours(u as usize).iter().map(|&b| local[b as usize] as usize));
        ptr.push(rows.len());
    }
    let order = pfem_core::sparse::amd_order(meshed.len(), &ptr, &rows)?;
    Ok(order
        .iter()
        .flat_map(|&i| dofs.index[meshed[i] as usize][..=D::N].iter().filter(|&&d| d < FIXED).map(|&d| d as usize))
        .collect())
}

impl System {
    /// The pattern for elements and a numbering: column `(b, c)` holds the unknowns of `b`'s
    /// neighbours, in node order (the numbering is node-major, so the rows come sorted).
    pub fn new<D: Dim>(
        elements: &[D::Simplex],
        dofs: &Dofs,
        graph: &Graph,
        old: Option<System>,
    ) -> Result<Self, SparseError> {
        let n = D::N;
        let nodes = dofs.index.len();
        let per: Vec<u32> = (0..nodes).map(|u| unknowns_of(dofs, u, n)).collect();
        // Offset of each neighbour's unknowns within a column of node u.
        let mut off = vec![0u32; graph.nbr.len()];
        let mut col_ptr = vec![0usize];
        let mut rows = Vec::new();
        for u in 0..nodes {
            let (lo, hi) = (graph.ptr[u] as usize, graph.ptr[u + 1] as usize);
            let mut o = 0;
            for k in lo..hi {
                off[k] = o;
                o += per[graph.nbr[k] as usize];
            }
            for c in 0..=n {
                if dofs.index[u][c] >= FIXED {
                    continue;
                }
                for &a in &graph.nbr[lo..hi] {
                    for cc in 0..=n {
                        let d = dofs.index[a as usize][cc];
                        if d < FIXED {
                            rows.push(d as usize);
                        }
                    }
                }
                col_ptr.push(rows.len());
            }
        }
        let (mut at, mut values, mut dof, old_pattern) = match old {
            Some(o) => (o.at, o.values, o.dof, Some(o.pattern)),
            None => (Vec::new(), Vec::new(), Vec::new(), None),
        };
        dof.clear();
        for el in elements {
            for &a in el.as_ref() {
                for c in 0..=n {
                    let d = dofs.index[a as usize][c];
                    dof.push(if d < FIXED { d } else { u32::MAX });
                }
            }
        }
        at.clear();
        at.extend(graph.slot.iter().map(|&k| off[k as usize]));
        let col_start: Vec<u32> = col_ptr.iter().map(|&k| k as u32).collect();
        let entries = rows.len();
        let mut pattern = Pattern::from_columns(dofs.count, col_ptr, rows)?;
        if let Some(o) = old_pattern {
            pattern.reuse_storage(o);
        }
        pattern.set_ordering(lu_order::<D>(graph, dofs)?)?;
        values.clear();
        values.resize(entries, 0.0);
        Ok(Self { pattern, at, col_ptr: col_start, v: D::V, dof, values, pivoting: false, fell_back: false })
    }

    /// Solves the linearised system of the element matrices in `local`: `x` receives the new
    /// unknowns (Picard) or the update (Newton: `local` holds the Jacobian and `-R`). With
    /// `refactor` false the last factorisation is reused (a chord iteration): Newton's update
    /// comes from the old Jacobian; Picard's system is solved as `x + K_0^-1 (f - K x)`, `x` the
    /// current unknowns (given in `x`). Returns whether it factorised.
    pub fn solve(&mut self, local: &Local, x: &mut [f64], refactor: bool, newton: bool) -> Result<bool, SparseError> {
        if !refactor {
            let mut r = local.rhs.clone();
            if !newton {
                self.subtract_product(local, x, &mut r);
            }
            let resolved =
                if self.pivoting { self.pattern.lu_resolve(&mut r) } else { self.pattern.unpivoted_resolve(&mut r) };
            // A non-finite update from the old factors: factorise anew below.
            let resolved = match resolved {
                Err(SparseError::NonFinite) => false,
                r => r?,
            };
            if resolved {
                if newton {
                    x.copy_from_slice(&r);
                } else {
                    x.iter_mut().zip(&r).for_each(|(x, d)| *x += d);
                }
                return Ok(false);
            }
        }
        self.scatter(local);
        x.copy_from_slice(&local.rhs);
        if !self.pivoting {
            match self.pattern.unpivoted_solve(&self.values, x) {
                // A vanishing pivot, or rounding grown past the finite range: the pivoting LU,
                // for this pattern from now on, in COLAMD's order (the node order is AMD's on the
                // graph, not the order of `A^T A` that a pivoting LU fills least in). Values
                // that are not finite are no reason to pivot.
                Err(SparseError::ZeroPivot(_) | SparseError::NonFinite)
                    if self.values.iter().all(|v| v.is_finite()) =>
                {
                    self.pivoting = true;
                    self.fell_back = true;
                    self.pattern.clear_ordering();
                    x.copy_from_slice(&local.rhs);
                }
                done => return done.map(|_| true),
            }
        }
        self.pattern.lu_solve(&self.values, x)?;
        Ok(true)
    }

    /// Whether this pattern fell back to the pivoting LU since last asked.
    pub fn take_fallback(&mut self) -> bool {
        std::mem::take(&mut self.fell_back)
    }

    /// Adds the element matrices into the sparse values: entry (a, ci; b, cj) of an element
    /// lands in column `dof(b, cj)` at the offset of `a`'s unknowns in it (`at`) plus the rank
    /// of `ci` among them. Prescribed rows and columns stay out.
    fn scatter(&mut self, local: &Local) {
        self.values.iter_mut().for_each(|v| *v = 0.0);
        let s = local.k.len().checked_div(local.f.len()).unwrap_or(0);
        if s == 0 {
            return;
        }
        let v = self.v;
        let n1 = s / v;
        for ((ke, de), at) in local.k.chunks(s * s).zip(self.dof.chunks(s)).zip(self.at.chunks(v * v)) {
            for (j, &col) in de.iter().enumerate().filter(|(_, d)| **d != u32::MAX) {
                let start = self.col_ptr[col as usize] as usize;
                let b = j / n1;
                for a in 0..v {
                    // The rank of each free component of `a` among its unknowns.
                    let base = start + at[b * v + a] as usize;
                    let mut r = 0;
                    for ci in 0..n1 {
                        if de[a * n1 + ci] != u32::MAX {
                            self.values[base + r] += ke[(a * n1 + ci) * s + j];
                            r += 1;
                        }
                    }
                }
            }
        }
    }

    /// `r -= K x`, element by element from the element matrices (no scatter into the sparse
    /// values, which a chord iteration does not factorise).
    fn subtract_product(&self, local: &Local, x: &[f64], r: &mut [f64]) {
        // Local size: k holds s x s values per element, f holds s.
        let s = local.k.len().checked_div(local.f.len()).unwrap_or(0);
        for (ke, de) in local.k.chunks(s * s).zip(self.dof.chunks(s)) {
            let mut xe = [0.0; crate::element::MAX_LOCAL];
            for (j, &d) in de.iter().enumerate() {
                xe[j] = if d == u32::MAX { 0.0 } else { x[d as usize] };
            }
            for (i, &d) in de.iter().enumerate().filter(|(_, d)| **d != u32::MAX) {
                r[d as usize] -= ke[i * s..(i + 1) * s].iter().zip(&xe[..s]).map(|(k, x)| k * x).sum::<f64>();
            }
        }
    }
}
