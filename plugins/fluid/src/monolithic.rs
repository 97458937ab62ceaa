//! The monolithic scheme: velocity and pressure in one sparse system per nonlinear iteration,
//! factorised by faer's LU with the symbolic analysis kept while the mesh and the constraints
//! stay the same.
//!
//! Unknowns: `N` velocity components per meshed non-wall node and one pressure per meshed node
//! (wall nodes carry a pressure; their velocity is prescribed and eliminated). Each element's
//! matrix is computed in parallel into its own block of a buffer; the sparse values are then
//! gathered from that buffer by an index list built once per pattern.

use crate::element::{self, ElementInput, MAX_LOCAL};
use pfem_core::math::Dim;
use pfem_core::sparse::{Pattern, SparseError};
use rayon::prelude::*;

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
    /// `fixed[i]`.
    pub fn new<D: Dim>(elements: &[D::Simplex], fixed: &[bool]) -> Self {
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
                if fixed[i] {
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
}

/// The sparse pattern of one mesh and numbering, with the gather list.
pub struct System {
    /// Pattern and symbolic factorisation.
    pub pattern: Pattern,
    /// `values[k] = local[src[k]]`.
    src: Vec<u32>,
    /// Element-matrix buffer.
    local: Vec<f64>,
    /// Element-vector buffer.
    local_rhs: Vec<f64>,
    /// Sparse values.
    pub values: Vec<f64>,
}

impl System {
    /// The pattern for elements and a numbering.
    pub fn new<D: Dim>(elements: &[D::Simplex], dofs: &Dofs) -> Result<Self, SparseError> {
        let s = (D::N + 1) * D::V;
        let mut pairs = Vec::with_capacity(elements.len() * s * s);
        let mut src = Vec::with_capacity(elements.len() * s * s);
        let mut map = [NONE; MAX_LOCAL];
        for (e, el) in elements.iter().enumerate() {
            for (a, &v) in el.as_ref().iter().enumerate() {
                for c in 0..=D::N {
                    map[a * (D::N + 1) + c] = dofs.index[v as usize][c];
                }
            }
            for r in 0..s {
                if map[r] >= FIXED {
                    continue;
                }
                for c in 0..s {
                    if map[c] >= FIXED {
                        continue;
                    }
                    pairs.push((map[r] as usize, map[c] as usize));
                    src.push((e * s * s + r * s + c) as u32);
                }
            }
        }
        let pattern = Pattern::new(dofs.count, &pairs)?;
        Ok(Self {
            pattern,
            values: vec![0.0; src.len()],
            src,
            local: vec![0.0; elements.len() * s * s],
            local_rhs: vec![0.0; elements.len() * s],
        })
    }

    /// Assembles the Picard system at positions `x` (per particle; `x0` at the start of the
    /// step) into `values` and `rhs`.
    /// `props(e)` gives element `e`'s input; `prescribed[i]` the velocity of fixed nodes.
    #[allow(clippy::too_many_arguments)] // the inputs of one assembly, each used once
    pub fn assemble<D: Dim, F>(
        &mut self,
        elements: &[D::Simplex],
        x: &[[f64; 3]],
        x0: &[[f64; 3]],
        dofs: &Dofs,
        prescribed: &[[f64; 3]],
        props: F,
        rhs: &mut [f64],
    ) -> Result<(), usize>
    where
        F: Fn(usize, &element::Geometry) -> ElementInput + Sync,
    {
        let s = (D::N + 1) * D::V;
        let bad = std::sync::atomic::AtomicUsize::new(usize::MAX);
        self.local.par_chunks_mut(s * s).zip(self.local_rhs.par_chunks_mut(s)).enumerate().for_each(|(e, (k, f))| {
            let ids = elements[e].as_ref();
            let mut xe = [[0.0; 3]; 4];
            let mut xm = [[0.0; 3]; 4];
            for (a, &v) in ids.iter().enumerate() {
                xe[a] = x[v as usize];
                for k in 0..3 {
                    xm[a][k] = 0.5 * (x[v as usize][k] + x0[v as usize][k]);
                }
            }
            let g = element::geometry::<D>(&xe[..D::V]);
            let mid = element::geometry::<D>(&xm[..D::V]);
            if g.measure.is_nan() || g.measure <= 0.0 {
                bad.fetch_min(e, std::sync::atomic::Ordering::Relaxed);
                return;
            }
            let inp = props(e, &g);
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
        });
        let bad = bad.into_inner();
        if bad != usize::MAX {
            return Err(bad);
        }
        let (local, src) = (&self.local, &self.src);
        self.values.par_iter_mut().zip(src.par_iter()).for_each(|(v, &k)| *v = local[k as usize]);
        rhs.iter_mut().for_each(|r| *r = 0.0);
        for (e, el) in elements.iter().enumerate() {
            for (a, &v) in el.as_ref().iter().enumerate() {
                for c in 0..=D::N {
                    let d = dofs.index[v as usize][c];
                    if d < FIXED {
                        rhs[d as usize] += self.local_rhs[e * s + a * (D::N + 1) + c];
                    }
                }
            }
        }
        Ok(())
    }
}
