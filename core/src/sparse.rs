//! Sparse linear systems on faer: assemble by pattern, factorise, solve.
//!
//! A [`Pattern`] is built once per mesh from the (row, column) pairs an assembly touches, in the
//! order it will add values; each assembly then fills a plain `Vec<f64>` in that order and the
//! matrix is formed without sorting. The symbolic factorisations (LU, Cholesky) are computed once
//! per pattern and reused for every numeric factorisation (Picard and Newton iterations, every
//! step until the next remesh changes the mesh).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::lu::{LuSymbolicParams, NumericLu, SymbolicLu, factorize_symbolic_lu};
use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Conj, Par, Side};
use std::sync::Arc;

/// Why a sparse solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SparseError {
    /// The pattern could not be built.
    #[error("sparse pattern: {0}")]
    Pattern(String),
    /// The factorisation failed (singular or, for Cholesky, not positive definite).
    #[error("factorisation failed: {0}")]
    Factor(String),
    /// The solution is not finite.
    #[error("the solution is not finite (singular system?)")]
    NonFinite,
}

/// The sparsity pattern of an assembly, with its symbolic factorisations.
pub struct Pattern {
    n: usize,
    symbolic: SymbolicSparseColMat<usize>,
    /// How assembly-order values map to the matrix (`None`: they are in column order already).
    argsort: Option<faer::sparse::Argsort<usize>>,
    entries: usize,
    lu: Option<Arc<SymbolicLu<usize>>>,
    llt: Option<Arc<SymbolicCholesky<usize>>>,
    /// A fill-reducing ordering for Cholesky given instead of AMD: (forward, inverse).
    ordering: Option<(Vec<usize>, Vec<usize>)>,
    /// Numeric storage kept between factorisations of the same pattern.
    lu_numeric: Option<NumericLu<usize, f64>>,
    llt_values: Vec<f64>,
    /// Scratch memory of the factorisations and solves, kept (megabytes allocated anew at
    /// every factorisation cost page faults).
    scratch: Vec<std::mem::MaybeUninit<u8>>,
}

/// A stack over `scratch`, grown to `req` first.
fn stack(
    scratch: &mut Vec<std::mem::MaybeUninit<u8>>,
    req: faer::dyn_stack::StackReq,
) -> Result<&mut MemStack, SparseError> {
    let need = req.unaligned_bytes_required();
    if scratch.len() < need {
        // An allocation that fails is an error of the solve, not an abort of the run.
        scratch
            .try_reserve_exact(need - scratch.len())
            .map_err(|_| SparseError::Factor(format!("out of memory for {need} bytes of scratch")))?;
        scratch.resize(need, std::mem::MaybeUninit::uninit());
    }
    Ok(MemStack::new(&mut scratch[..]))
}

impl std::fmt::Debug for Pattern {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Pattern({} x {}, {} entries)", self.n, self.n, self.entries)
    }
}

impl Pattern {
    /// A pattern for an `n x n` matrix from the (row, col) of each value, in assembly order
    /// (repeats are summed).
    pub fn new(n: usize, pairs: &[(usize, usize)]) -> Result<Self, SparseError> {
        let idx: Vec<Pair<usize, usize>> = pairs.iter().map(|&(row, col)| Pair { row, col }).collect();
        let (symbolic, argsort) = SymbolicSparseColMat::try_new_from_indices(n, n, &idx)
            .map_err(|e| SparseError::Pattern(format!("{e:?}")))?;
        Ok(Self {
            n,
            symbolic,
            argsort: Some(argsort),
            entries: pairs.len(),
            lu: None,
            llt: None,
            ordering: None,
            lu_numeric: None,
            llt_values: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// A pattern from compressed columns (`col_ptr` of length `n + 1`, the rows of each column
    /// sorted and unique); values are then given in that order, and no sort is needed, which
    /// matters when the mesh changes every step.
    pub fn from_columns(n: usize, col_ptr: Vec<usize>, rows: Vec<usize>) -> Result<Self, SparseError> {
        let entries = rows.len();
        let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, rows);
        Ok(Self {
            n,
            symbolic,
            argsort: None,
            entries,
            lu: None,
            llt: None,
            ordering: None,
            lu_numeric: None,
            llt_values: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// Takes over the numeric storage of another pattern's factorisations (a mesh's successor
    /// reuses its predecessor's buffers instead of allocating them anew every step).
    pub fn reuse_storage(&mut self, old: Pattern) {
        self.lu_numeric = old.lu_numeric;
        let mut v = old.llt_values;
        v.clear();
        self.llt_values = v;
        self.scratch = old.scratch;
    }

    /// Factorises with Cholesky in this elimination order instead of AMD's (`order[k]`: the
    /// unknown eliminated `k`-th), for a pattern close to one AMD ordered already: AMD costs
    /// several times the numeric factorisation of a small mesh's pressure matrix, and a mesh
    /// that changes a little every step keeps the fill of its predecessor's ordering. Applies
    /// to the next symbolic analysis (the first Cholesky factorisation).
    pub fn set_ordering(&mut self, order: Vec<usize>) -> Result<(), SparseError> {
        let mut inv = vec![usize::MAX; self.n];
        for (k, &u) in order.iter().enumerate() {
            if u >= self.n || inv[u] != usize::MAX {
                return Err(SparseError::Pattern(format!("not a permutation of 0..{}", self.n)));
            }
            inv[u] = k;
        }
        if order.len() != self.n {
            return Err(SparseError::Pattern(format!("an ordering of {} for a pattern of {}", order.len(), self.n)));
        }
        self.ordering = Some((order, inv));
        self.llt = None;
        Ok(())
    }

    /// The elimination order of the Cholesky factorisation (after the first one) and the
    /// number of entries of its factor (the fill).
    pub fn cholesky_order(&self) -> Option<(Vec<usize>, usize)> {
        let sym = self.llt.as_ref()?;
        let order = match sym.perm() {
            Some(p) => p.arrays().0.to_vec(),
            None => (0..self.n).collect(),
        };
        Some((order, sym.len_val()))
    }

    /// Matrix size.
    pub fn size(&self) -> usize {
        self.n
    }

    /// Number of values an assembly provides.
    pub fn entries(&self) -> usize {
        self.entries
    }

    fn matrix(&self, values: &[f64]) -> Result<SparseColMat<usize, f64>, SparseError> {
        if values.len() != self.entries {
            return Err(SparseError::Pattern(format!("{} values for a pattern of {}", values.len(), self.entries)));
        }
        match &self.argsort {
            Some(a) => SparseColMat::new_from_argsort(self.symbolic.clone(), a, values)
                .map_err(|e| SparseError::Pattern(format!("{e:?}"))),
            None => Ok(SparseColMat::new(self.symbolic.clone(), values.to_vec())),
        }
    }

    /// Factorises with LU (partial pivoting); the symbolic part is computed on first use. The
    /// supernodal kernels are forced: faer's default heuristic picks the simplicial ones for
    /// the PFEM systems, which measured 5-10x slower on the dam break's monolithic matrices.
    pub fn lu(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let sym = self.lu_symbolic(values)?;
        let mut numeric = NumericLu::new();
        self.lu_numeric_into(&sym, values, &mut numeric)?;
        Ok(Factor::Lu(Box::new(LuFactor { symbolic: sym, numeric })))
    }

    /// Factorises with LU and solves `A x = b` in place, keeping the numeric storage for the
    /// next factorisation of this pattern (no allocation in the Picard loop).
    pub fn lu_solve(&mut self, values: &[f64], b: &mut [f64]) -> Result<(), SparseError> {
        let sym = self.lu_symbolic(values)?;
        let mut numeric = self.lu_numeric.take().unwrap_or_default();
        let done = self.lu_numeric_into(&sym, values, &mut numeric);
        self.lu_numeric = Some(numeric);
        done?;
        self.lu_resolve(b).map(|_| ())
    }

    /// Solves `A x = b` in place with the last LU factorisation of this pattern (made by
    /// [`lu_solve`](Self::lu_solve)) without factorising again: the chord iterations of a
    /// nonlinear solver whose matrix changed little. `Ok(false)` when there is none yet.
    pub fn lu_resolve(&mut self, b: &mut [f64]) -> Result<bool, SparseError> {
        let (Some(sym), Some(numeric)) = (self.lu.as_ref(), self.lu_numeric.as_ref()) else {
            return Ok(false);
        };
        solve_lu(sym, numeric, b, &mut self.scratch).map(|_| true)
    }

    fn lu_symbolic(&mut self, values: &[f64]) -> Result<Arc<SymbolicLu<usize>>, SparseError> {
        if self.lu.is_none() {
            let a = self.matrix(values)?;
            let params = LuSymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            let sym = factorize_symbolic_lu(a.symbolic(), params).map_err(|e| SparseError::Factor(format!("{e:?}")))?;
            self.lu = Some(Arc::new(sym));
        }
        Ok(self.lu.clone().expect("set"))
    }

    fn lu_numeric_into(
        &mut self,
        sym: &SymbolicLu<usize>,
        values: &[f64],
        numeric: &mut NumericLu<usize, f64>,
    ) -> Result<(), SparseError> {
        let a = self.matrix(values)?;
        let par = Par::Seq;
        let st = stack(&mut self.scratch, sym.factorize_numeric_lu_scratch::<f64>(par, Default::default()))?;
        sym.factorize_numeric_lu(numeric, a.as_ref(), par, st, Default::default())
            .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        Ok(())
    }

    /// Factorises a symmetric positive definite matrix with Cholesky (the lower triangle is
    /// read); the symbolic part (AMD ordering) is computed on first use. Supernodal kernels are
    /// forced for the same reason as in [`Pattern::lu`].
    pub fn cholesky(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let a = self.matrix(values)?;
        if self.llt.is_none() {
            let params = CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            let ordering = match &self.ordering {
                Some((fwd, inv)) => SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(fwd, inv, self.n)),
                None => SymmetricOrdering::Amd,
            };
            let sym = factorize_symbolic_cholesky(a.symbolic(), Side::Lower, ordering, params)
                .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
            self.llt = Some(Arc::new(sym));
        }
        let sym = self.llt.clone().expect("set");
        let mut l = std::mem::take(&mut self.llt_values);
        l.resize(sym.len_val(), 0.0);
        let req = sym.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut buf = MemBuffer::try_new(req).map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        sym.factorize_numeric_llt(
            &mut l,
            a.as_ref(),
            Side::Lower,
            Default::default(),
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        )
        .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        Ok(Factor::Llt(Box::new(LltFactor { symbolic: sym, values: l })))
    }

    /// Factorises with Cholesky and solves `A x = b` in place, keeping the factor's storage for
    /// the next factorisation of this pattern.
    pub fn cholesky_solve(&mut self, values: &[f64], b: &mut [f64]) -> Result<(), SparseError> {
        let f = self.cholesky(values)?;
        let r = f.solve(b);
        if let Factor::Llt(l) = f {
            self.llt_values = l.values;
        }
        r
    }

    /// `y = A x` for assembled values (for residuals).
    pub fn mul(&self, values: &[f64], x: &[f64], y: &mut [f64]) -> Result<(), SparseError> {
        let a = self.matrix(values)?;
        y.iter_mut().for_each(|v| *v = 0.0);
        let a = a.as_ref();
        for (j, &xj) in x.iter().enumerate().take(self.n) {
            for (i, v) in a.row_idx_of_col(j).zip(a.val_of_col(j)) {
                y[i] += v * xj;
            }
        }
        Ok(())
    }
}

/// The approximate minimum degree order of the symmetric pattern `A + A^T` (compressed columns,
/// rows sorted): `order[k]` is the unknown to eliminate `k`-th.
pub fn amd_order(n: usize, col_ptr: &[usize], rows: &[usize]) -> Result<Vec<usize>, SparseError> {
    let a = faer::sparse::SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, rows);
    let (mut fwd, mut inv) = (vec![0usize; n], vec![0usize; n]);
    let req = faer::sparse::linalg::amd::order_scratch::<usize>(n, rows.len());
    let mut buf = MemBuffer::try_new(req).map_err(|e| SparseError::Factor(format!("{e:?}")))?;
    faer::sparse::linalg::amd::order(&mut fwd, &mut inv, a, Default::default(), MemStack::new(&mut buf))
        .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
    Ok(fwd)
}

/// A numeric LU factorisation with its symbolic part.
pub struct LuFactor {
    symbolic: Arc<SymbolicLu<usize>>,
    numeric: NumericLu<usize, f64>,
}

/// A numeric Cholesky factorisation with its symbolic part.
pub struct LltFactor {
    symbolic: Arc<SymbolicCholesky<usize>>,
    values: Vec<f64>,
}

/// A numeric factorisation.
pub enum Factor {
    /// LU.
    Lu(Box<LuFactor>),
    /// Cholesky.
    Llt(Box<LltFactor>),
}

impl Factor {
    /// Solves `A x = b` in place.
    pub fn solve(&self, b: &mut [f64]) -> Result<(), SparseError> {
        let mut scratch = Vec::new();
        match self {
            Factor::Lu(lu) => solve_lu(&lu.symbolic, &lu.numeric, b, &mut scratch),
            Factor::Llt(l) => {
                let st = stack(&mut scratch, l.symbolic.solve_in_place_scratch::<f64>(1, Par::Seq))?;
                solve_in_place(b, |m| {
                    LltRef::new(&l.symbolic, &l.values).solve_in_place_with_conj(Conj::No, m, Par::Seq, st)
                })
            }
        }
    }
}

/// Solves with an LU factorisation in place, its scratch in `scratch`.
fn solve_lu(
    sym: &SymbolicLu<usize>,
    numeric: &NumericLu<usize, f64>,
    b: &mut [f64],
    scratch: &mut Vec<std::mem::MaybeUninit<u8>>,
) -> Result<(), SparseError> {
    let st = stack(scratch, sym.solve_in_place_scratch::<f64>(1, Par::Seq))?;
    let lu_ref = faer::sparse::linalg::lu::LuRef::new_unchecked(sym, numeric);
    solve_in_place(b, |m| lu_ref.solve_in_place_with_conj(Conj::No, m, Par::Seq, st))
}

/// `b` as a one-column matrix for `solve`, copied back; an error when the result is not finite.
fn solve_in_place(b: &mut [f64], solve: impl FnOnce(faer::MatMut<'_, f64>)) -> Result<(), SparseError> {
    let mut m = faer::Mat::<f64>::from_fn(b.len(), 1, |i, _| b[i]);
    solve(m.as_mut());
    for (i, v) in b.iter_mut().enumerate() {
        *v = m[(i, 0)];
    }
    if b.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(SparseError::NonFinite) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lu_and_cholesky_solve_a_small_system_with_repeated_entries() {
        // [[4, 1, 0], [1, 3, 1], [0, 1, 2]] assembled with the diagonal split in two halves.
        let pairs = [(0, 0), (0, 0), (1, 1), (2, 2), (0, 1), (1, 0), (1, 2), (2, 1), (1, 1)];
        let vals = [2.0, 2.0, 1.5, 2.0, 1.0, 1.0, 1.0, 1.0, 1.5];
        let mut p = Pattern::new(3, &pairs).unwrap();
        let x = [1.0, -2.0, 3.0];
        let mut b = vec![0.0; 3];
        p.mul(&vals, &x, &mut b).unwrap();
        assert_eq!(b, vec![2.0, -2.0, 4.0]);
        let mut y = b.clone();
        p.lu(&vals).unwrap().solve(&mut y).unwrap();
        assert!(y.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-12), "{y:?}");
        let mut z = b.clone();
        p.cholesky(&vals).unwrap().solve(&mut z).unwrap();
        assert!(z.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-12), "{z:?}");
        // Refactorising new values reuses the symbolic analysis.
        let vals2: Vec<f64> = vals.iter().map(|v| 2.0 * v).collect();
        let mut w = b.clone();
        p.lu(&vals2).unwrap().solve(&mut w).unwrap();
        assert!(w.iter().zip(&x).all(|(a, b)| (a - 0.5 * b).abs() < 1e-12));
        // The same matrix given by columns.
        let mut q = Pattern::from_columns(3, vec![0, 2, 5, 7], vec![0, 1, 0, 1, 2, 1, 2]).unwrap();
        let cols = [4.0, 1.0, 1.0, 3.0, 1.0, 1.0, 2.0];
        let mut u = b.clone();
        q.lu(&cols).unwrap().solve(&mut u).unwrap();
        assert!(u.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-12), "{u:?}");
    }

    /// The 5-point Laplacian of an `m x m` grid plus the identity, lower triangle by columns.
    fn grid_lower(m: usize) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = m * m;
        let (mut col_ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
        for j in 0..n {
            rows.push(j);
            vals.push(5.0);
            for i in [j + 1, j + m] {
                if i < n && (i != j + 1 || (j + 1) % m != 0) {
                    rows.push(i);
                    vals.push(-1.0);
                }
            }
            col_ptr.push(rows.len());
        }
        (n, col_ptr, rows, vals)
    }

    #[test]
    fn a_given_cholesky_ordering_is_used_and_amds_own_reproduces_its_fill() {
        let (n, col_ptr, rows, vals) = grid_lower(12);
        let x: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let solve = |p: &mut Pattern| {
            // b = A x with the full symmetric matrix from its lower triangle.
            let mut b = vec![0.0; n];
            for j in 0..n {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    let i = rows[k];
                    b[i] += vals[k] * x[j];
                    if i != j {
                        b[j] += vals[k] * x[i];
                    }
                }
            }
            p.cholesky_solve(&vals, &mut b).unwrap();
            b.iter().zip(&x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
        };
        let mut amd = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
        assert!(amd.cholesky_order().is_none());
        assert!(solve(&mut amd) < 1e-12);
        let (order, fill) = amd.cholesky_order().unwrap();
        // AMD's own order given back: the same fill.
        let mut again = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
        again.set_ordering(order.clone()).unwrap();
        assert!(solve(&mut again) < 1e-12);
        assert_eq!(again.cholesky_order().unwrap(), (order, fill));
        // The natural (banded) order fills the band: more entries, the same solution.
        let mut natural = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
        natural.set_ordering((0..n).collect()).unwrap();
        assert!(solve(&mut natural) < 1e-12);
        let (o, f) = natural.cholesky_order().unwrap();
        assert_eq!(o, (0..n).collect::<Vec<_>>());
        assert!(f > fill, "natural {f} vs AMD {fill}");
        // AMD's order computed apart (of the full pattern, both triangles) fills as much.
        let (mut full_ptr, mut full_rows) = (vec![0], Vec::new());
        for j in 0..n {
            let mut col: Vec<usize> = (0..n)
                .filter(|&i| {
                    let (lo, hi) = (i.min(j), i.max(j));
                    rows[col_ptr[lo]..col_ptr[lo + 1]].contains(&hi)
                })
                .collect();
            full_rows.append(&mut col);
            full_ptr.push(full_rows.len());
        }
        let mut apart = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
        apart.set_ordering(amd_order(n, &full_ptr, &full_rows).unwrap()).unwrap();
        assert!(solve(&mut apart) < 1e-12);
        assert_eq!(apart.cholesky_order().unwrap().1, fill);
        // Not a permutation: an error.
        assert!(natural.set_ordering(vec![0; n]).is_err());
        assert!(natural.set_ordering(vec![0]).is_err());
    }
}
