//! Sparse linear systems on faer: assemble by pattern, factorise, solve.
//!
//! A [`Pattern`] is built once per mesh from the (row, column) pairs an assembly touches, in the
//! order it will add values; each assembly then fills a plain `Vec<f64>` in that order and the
//! matrix is formed without sorting. The symbolic factorisations (LU, Cholesky) are computed once
//! per pattern and reused for every numeric factorisation (Picard and Newton iterations, every
//! step until the next remesh changes the mesh).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::lu::{LuSymbolicParams, NumericLu, SymbolicLu, factorize_symbolic_lu};
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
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
    argsort: faer::sparse::Argsort<usize>,
    entries: usize,
    lu: Option<Arc<SymbolicLu<usize>>>,
    llt: Option<SymbolicLlt<usize>>,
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
        Ok(Self { n, symbolic, argsort, entries: pairs.len(), lu: None, llt: None })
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
        SparseColMat::new_from_argsort(self.symbolic.clone(), &self.argsort, values)
            .map_err(|e| SparseError::Pattern(format!("{e:?}")))
    }

    /// Factorises with LU (partial pivoting); the symbolic part is computed on first use. The
    /// supernodal kernels are forced: faer's default heuristic picks the simplicial ones for
    /// the PFEM systems, which measured 5-10x slower on the dam break's monolithic matrices.
    pub fn lu(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let a = self.matrix(values)?;
        if self.lu.is_none() {
            let params = LuSymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            let sym = factorize_symbolic_lu(a.symbolic(), params).map_err(|e| SparseError::Factor(format!("{e:?}")))?;
            self.lu = Some(Arc::new(sym));
        }
        let sym = self.lu.clone().expect("set");
        let mut numeric = NumericLu::new();
        let par = Par::Seq;
        let mut buf = MemBuffer::try_new(sym.factorize_numeric_lu_scratch::<f64>(par, Default::default()))
            .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        sym.factorize_numeric_lu(&mut numeric, a.as_ref(), par, MemStack::new(&mut buf), Default::default())
            .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        Ok(Factor::Lu(Box::new(LuFactor { symbolic: sym, numeric })))
    }

    /// Factorises a symmetric positive definite matrix with Cholesky (the lower triangle is
    /// read); the symbolic part is computed on first use.
    pub fn cholesky(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let a = self.matrix(values)?;
        if self.llt.is_none() {
            self.llt = Some(
                SymbolicLlt::try_new(a.symbolic(), Side::Lower).map_err(|e| SparseError::Factor(format!("{e:?}")))?,
            );
        }
        let llt = Llt::try_new_with_symbolic(self.llt.clone().expect("set"), a.as_ref(), Side::Lower)
            .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        Ok(Factor::Llt(llt))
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

/// A numeric LU factorisation with its symbolic part.
pub struct LuFactor {
    symbolic: Arc<SymbolicLu<usize>>,
    numeric: NumericLu<usize, f64>,
}

/// A numeric factorisation.
pub enum Factor {
    /// LU.
    Lu(Box<LuFactor>),
    /// Cholesky.
    Llt(Llt<usize, f64>),
}

impl Factor {
    /// Solves `A x = b` in place.
    pub fn solve(&self, b: &mut [f64]) -> Result<(), SparseError> {
        let n = b.len();
        let mut m = faer::Mat::<f64>::from_fn(n, 1, |i, _| b[i]);
        match self {
            Factor::Lu(lu) => {
                let par = Par::Seq;
                let req = lu.symbolic.solve_in_place_scratch::<f64>(1, par);
                let mut buf = MemBuffer::try_new(req).map_err(|e| SparseError::Factor(format!("{e:?}")))?;
                let lu_ref = faer::sparse::linalg::lu::LuRef::new_unchecked(&lu.symbolic, &lu.numeric);
                lu_ref.solve_in_place_with_conj(Conj::No, m.as_mut(), par, MemStack::new(&mut buf));
            }
            Factor::Llt(l) => l.solve_in_place(m.as_mut()),
        }
        for (i, v) in b.iter_mut().enumerate() {
            *v = m[(i, 0)];
        }
        if b.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(SparseError::NonFinite) }
    }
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
    }
}
