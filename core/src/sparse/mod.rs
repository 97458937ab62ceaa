//! Sparse linear systems on faer: assemble by pattern, factorise, solve.
//!
//! A [`Pattern`] is built once per mesh from the (row, column) pairs an assembly touches, in the
//! order it will add values; each assembly then fills a plain `Vec<f64>` in that order and the
//! matrix is formed without sorting. The symbolic factorisations (LU, Cholesky) are computed once
//! per pattern and reused for every numeric factorisation (Picard and Newton iterations, every
//! step until the next remesh changes the mesh).

use faer::dyn_stack::StackReq;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::perm::PermRef;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::lu::supernodal::{
    SupernodalLu, SymbolicSupernodalLu, factorize_supernodal_numeric_lu, factorize_supernodal_numeric_lu_scratch,
    factorize_supernodal_symbolic_lu, factorize_supernodal_symbolic_lu_scratch,
};
use faer::sparse::linalg::{colamd, qr};
use faer::sparse::{Pair, SparseColMat, SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, Par, Side};
use std::sync::Arc;

mod llt;
mod unpivoted;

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
    /// The LU without pivoting met a vanishing pivot (pivoting is needed).
    #[error("the LU without pivoting met a vanishing pivot at unknown {0}")]
    ZeroPivot(usize),
}

/// The matrix of a pattern and its values: the values in place when they are given one per
/// entry of the pattern, or summed into a new matrix from triplets (copying the pattern and
/// values of every factorisation was 2-3 % of a dam-break step).
enum Matrix<'a> {
    Borrowed(SparseColMatRef<'a, usize, f64>),
    Summed(SparseColMat<usize, f64>),
}

impl<'a> Matrix<'a> {
    /// The matrix of a pattern's parts (its fields, so that the caller may borrow the others
    /// mutably meanwhile).
    fn of(
        symbolic: &'a SymbolicSparseColMat<usize>,
        argsort: Option<&faer::sparse::Argsort<usize>>,
        entries: usize,
        values: &'a [f64],
    ) -> Result<Self, SparseError> {
        if values.len() != entries {
            return Err(SparseError::Pattern(format!("{} values for a pattern of {entries}", values.len())));
        }
        match argsort {
            Some(a) => SparseColMat::new_from_argsort(symbolic.clone(), a, values)
                .map(Matrix::Summed)
                .map_err(|e| SparseError::Pattern(format!("{e:?}"))),
            None => Ok(Matrix::Borrowed(SparseColMatRef::new(symbolic.as_ref(), values))),
        }
    }

    fn as_ref(&self) -> SparseColMatRef<'_, usize, f64> {
        match self {
            Matrix::Borrowed(m) => *m,
            Matrix::Summed(m) => m.as_ref(),
        }
    }
}

/// The sparsity pattern of an assembly, with its symbolic factorisations.
pub struct Pattern {
    n: usize,
    symbolic: SymbolicSparseColMat<usize>,
    /// How assembly-order values map to the matrix (`None`: they are in column order already).
    argsort: Option<faer::sparse::Argsort<usize>>,
    entries: usize,
    lu: Option<Arc<LuSymbolic>>,
    llt: Option<Arc<LltSymbolic>>,
    unpivoted: Option<Arc<UnpivotedSymbolic>>,
    unpivoted_numeric: Option<unpivoted::Numeric>,
    /// A fill-reducing ordering given instead of AMD (Cholesky) or COLAMD (LU): (forward,
    /// inverse).
    ordering: Option<(Vec<usize>, Vec<usize>)>,
    /// Numeric storage kept between factorisations of the same pattern.
    lu_numeric: Option<LuNumeric>,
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
        Ok(Self::of_symbolic(symbolic, Some(argsort), pairs.len()))
    }

    /// A pattern from compressed columns (`col_ptr` of length `n + 1`, the rows of each column
    /// sorted and unique); values are then given in that order, and no sort is needed, which
    /// matters when the mesh changes every step.
    pub fn from_columns(n: usize, col_ptr: Vec<usize>, rows: Vec<usize>) -> Result<Self, SparseError> {
        let entries = rows.len();
        let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, rows);
        Ok(Self::of_symbolic(symbolic, None, entries))
    }

    /// A pattern with no factorisation yet.
    fn of_symbolic(
        symbolic: SymbolicSparseColMat<usize>,
        argsort: Option<faer::sparse::Argsort<usize>>,
        entries: usize,
    ) -> Self {
        Self {
            n: symbolic.ncols(),
            symbolic,
            argsort,
            entries,
            lu: None,
            llt: None,
            unpivoted: None,
            unpivoted_numeric: None,
            ordering: None,
            lu_numeric: None,
            llt_values: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// Takes over the numeric storage of another pattern's factorisations (a mesh's successor
    /// reuses its predecessor's buffers instead of allocating them anew every step).
    pub fn reuse_storage(&mut self, old: Pattern) {
        self.lu_numeric = old.lu_numeric;
        self.unpivoted_numeric = old.unpivoted_numeric;
        let mut v = old.llt_values;
        v.clear();
        self.llt_values = v;
        self.scratch = old.scratch;
    }

    /// Factorises in this elimination order (`order[k]`: the unknown eliminated `k`-th) instead
    /// of AMD's (Cholesky) or COLAMD's (LU, as the column order): the fill-reducing orderings
    /// cost several times the numeric factorisation of a small mesh's matrices, and a caller
    /// often knows a good order more cheaply (the last mesh's, or one of the node graph).
    /// Applies to the next symbolic analyses (the first factorisations).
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
        self.lu = None;
        self.unpivoted = None;
        Ok(())
    }

    /// Drops a given ordering: AMD (Cholesky, LU without pivoting) or COLAMD (LU) from the next
    /// symbolic analyses on.
    pub fn clear_ordering(&mut self) {
        self.ordering = None;
        self.llt = None;
        self.lu = None;
        self.unpivoted = None;
    }

    /// The elimination order of the Cholesky factorisation (after the first one) and the
    /// number of entries of its factor (the fill).
    pub fn cholesky_order(&self) -> Option<(Vec<usize>, usize)> {
        let sym = self.llt.as_ref()?;
        Some((sym.permuted.fwd.clone(), sym.symbolic.len_val()))
    }

    /// Matrix size.
    pub fn size(&self) -> usize {
        self.n
    }

    /// Number of values an assembly provides.
    pub fn entries(&self) -> usize {
        self.entries
    }

    fn matrix<'a>(&'a self, values: &'a [f64]) -> Result<Matrix<'a>, SparseError> {
        Matrix::of(&self.symbolic, self.argsort.as_ref(), self.entries, values)
    }

    /// Factorises with LU (partial pivoting); the symbolic part is computed on first use. The
    /// supernodal kernels are used: faer's default heuristic picks the simplicial ones for
    /// the PFEM systems, which measured 5-10x slower on the dam break's monolithic matrices.
    pub fn lu(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let sym = self.lu_symbolic()?;
        let mut numeric = LuNumeric::default();
        self.lu_numeric_into(&sym, values, &mut numeric)?;
        Ok(Factor::Lu(Box::new(LuFactor { symbolic: sym, numeric })))
    }

    /// Factorises with LU and solves `A x = b` in place, keeping the numeric storage for the
    /// next factorisation of this pattern (no allocation in the Picard loop).
    pub fn lu_solve(&mut self, values: &[f64], b: &mut [f64]) -> Result<(), SparseError> {
        let sym = self.lu_symbolic()?;
        let mut numeric = self.lu_numeric.take().unwrap_or_default();
        let done = self.lu_numeric_into(&sym, values, &mut numeric);
        // A failed factorisation leaves no factor for `lu_resolve` to use.
        self.lu_numeric = done.is_ok().then_some(numeric);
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

    /// The symbolic LU, computed on first use: the column order (given, or COLAMD's), the
    /// column elimination tree and counts, faer's supernodal structure. (faer's own
    /// `factorize_symbolic_lu` always runs COLAMD, which was 16 % of a dam-break step.)
    fn lu_symbolic(&mut self) -> Result<Arc<LuSymbolic>, SparseError> {
        if let Some(sym) = &self.lu {
            return Ok(sym.clone());
        }
        let n = self.n;
        let a = self.symbolic.as_ref();
        let nnz = a.compute_nnz();
        let fail = |e: faer::sparse::FaerError| SparseError::Factor(format!("{e:?}"));
        let req = StackReq::any_of(&[
            colamd::order_scratch::<usize>(n, n, nnz),
            qr::col_etree_scratch::<usize>(n, n),
            qr::postorder_scratch::<usize>(n),
            qr::column_counts_aat_scratch::<usize>(n, n),
            StackReq::new::<usize>(n),
            factorize_supernodal_symbolic_lu_scratch::<usize>(n, n),
        ]);
        let st = stack(&mut self.scratch, req)?;
        let (mut fwd, mut inv) = (vec![0usize; n], vec![0usize; n]);
        let mut etree = vec![0usize; n];
        let mut post = vec![0usize; n];
        match &self.ordering {
            Some((f, i)) => {
                // A given order is postordered on its column elimination tree, as COLAMD's is,
                // so that the supernodes are contiguous. Postordering renumbers the tree and
                // keeps it (Liu 1990, "The role of elimination trees in sparse
                // factorization"), so the reordered matrix's tree is this one renumbered, and
                // its postorder is the identity: no second tree (it was 1.3 % of a monolithic
                // dam-break step).
                let et = qr::col_etree(a, Some(PermRef::new_checked(f, i, n)), &mut etree, st);
                qr::postorder(&mut post, et, st);
                for (k, &p) in post.iter().enumerate() {
                    fwd[k] = f[p];
                    inv[p] = k; // (`inv` first holds the renumbering)
                }
                let parent: Vec<isize> = et.into_inner().to_vec();
                for (k, &p) in post.iter().enumerate() {
                    etree[k] = match parent[p] {
                        r if r < 0 => r as usize,
                        r => inv[r as usize],
                    };
                }
                for (k, &u) in fwd.iter().enumerate() {
                    inv[u] = k;
                }
                post.iter_mut().enumerate().for_each(|(k, p)| *p = k);
            }
            None => {
                colamd::order(&mut fwd, &mut inv, a, Default::default(), st).map_err(fail)?;
                let perm = PermRef::new_checked(&fwd, &inv, n);
                let et = qr::col_etree(a, Some(perm), &mut etree, st);
                qr::postorder(&mut post, et, st);
            }
        }
        let perm = PermRef::new_checked(&fwd, &inv, n);
        let parent: Vec<isize> = etree.iter().map(|&p| p as isize).collect();
        // SAFETY: `parent` is a column elimination tree of `a` in the order `perm` (computed or
        // renumbered above): each node's parent above it, or a negative root mark.
        let et = unsafe { faer::sparse::linalg::cholesky::simplicial::EliminationTreeRef::from_inner(&parent) };
        // The transpose's pattern, and where each of its entries is in the matrix's values
        // (transposing the entries' indices): the numeric factorisation, which reads the
        // transpose, then gathers it instead of transposing anew.
        let index: Vec<f64> = (0..nnz).map(|k| k as f64).collect();
        let (mut t_val, mut t_ptr, mut t_row) = (vec![0.0f64; nnz], vec![0usize; n + 1], vec![0usize; nnz]);
        faer::sparse::utils::transpose(
            &mut t_val,
            &mut t_ptr,
            &mut t_row,
            faer::sparse::SparseColMatRef::new(a, &index),
            st,
        );
        let t_from: Vec<u32> = t_val.iter().map(|&k| k as u32).collect();
        let at = SymbolicSparseColMat::new_checked(n, n, t_ptr, None, t_row);
        let (mut col_counts, mut min_col) = (vec![0usize; n], vec![0usize; n]);
        qr::column_counts_ata(&mut col_counts, &mut min_col, at.as_ref(), Some(perm), et, &post, st);
        let supernodal =
            factorize_supernodal_symbolic_lu(a, Some(perm), &min_col, et, &col_counts, st, Default::default())
                .map_err(fail)?;
        let sym = Arc::new(LuSymbolic { fwd, inv, at, t_from, supernodal });
        self.lu = Some(sym.clone());
        Ok(sym)
    }

    fn lu_numeric_into(
        &mut self,
        sym: &LuSymbolic,
        values: &[f64],
        numeric: &mut LuNumeric,
    ) -> Result<(), SparseError> {
        let a = Matrix::of(&self.symbolic, self.argsort.as_ref(), self.entries, values)?;
        let a = a.as_ref();
        let n = self.n;
        let req = factorize_supernodal_numeric_lu_scratch::<usize, f64>(&sym.supernodal, Default::default());
        let st = stack(&mut self.scratch, req)?;
        let LuNumeric { lu, row_fwd, row_inv, t_val } = numeric;
        row_fwd.resize(n, 0);
        row_inv.resize(n, 0);
        let val = a.val();
        t_val.clear();
        t_val.extend(sym.t_from.iter().map(|&k| val[k as usize]));
        let at = faer::sparse::SparseColMatRef::new(sym.at.as_ref(), t_val);
        factorize_supernodal_numeric_lu(
            row_fwd,
            row_inv,
            lu,
            a.as_ref(),
            at,
            sym.perm(),
            &sym.supernodal,
            Par::Seq,
            st,
            Default::default(),
        )
        .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
        Ok(())
    }

    /// Factorises a symmetric positive definite matrix with Cholesky (the lower triangle is
    /// read); the symbolic part (the ordering, given or AMD's) is computed on first use.
    /// The analysis is faer's supernodal one, the numeric factorisation [`llt`]'s (faer's kernels
    /// cost more than their work on small meshes' matrices). The matrix is
    /// permuted into the elimination order here, once per pattern (two counting sorts: the
    /// permuted lower triangle, and its transpose for the symbolic analysis), and faer is given
    /// the identity order: given an ordering, faer permutes the matrix in its symbolic
    /// analysis and again in every numeric factorisation, where here a numeric factorisation
    /// only gathers the values: 1.9 % less time per fractional-step dam-break step (median of
    /// 8 pairs run at once, the cores swapped each pair), where the pattern changes every step.
    pub fn cholesky(&mut self, values: &[f64]) -> Result<Factor, SparseError> {
        let a = Matrix::of(&self.symbolic, self.argsort.as_ref(), self.entries, values)?;
        let a = a.as_ref();
        if self.llt.is_none() {
            let (fwd, inv) = elimination_order(&self.ordering, &mut self.scratch, a.symbolic())?;
            let (permuted, symbolic) = symbolic_cholesky(a.symbolic(), fwd, &inv)?;
            let lower = permuted.lower.as_ref();
            let sn = llt::supernodal(&symbolic).map_err(SparseError::Factor)?;
            let structure = llt::Structure::new(sn, lower.col_ptr(), lower.row_idx()).map_err(SparseError::Factor)?;
            self.llt = Some(Arc::new(LltSymbolic { symbolic, permuted, structure }));
        }
        let sym = self.llt.clone().expect("set");
        let sn = llt::supernodal(&sym.symbolic).expect("checked supernodal when analysed");
        let val = a.val();
        let mut l = std::mem::take(&mut self.llt_values);
        llt::factorize(sn, &sym.structure, sym.permuted.from.iter().map(|&k| val[k as usize]), &mut l)
            .map_err(|k| SparseError::Factor(format!("not positive definite (pivot {k} of {})", self.n)))?;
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

    /// Factorises with LU without pivoting (see [`unpivoted`]) and solves `A x = b` in place,
    /// keeping the factors for [`Self::unpivoted_resolve`]. The pattern must be symmetric; the
    /// order is the one given, else AMD's. [`SparseError::ZeroPivot`] when a pivot vanishes
    /// (the matrix then needs the pivoting [`Self::lu_solve`]); no factor is kept then.
    pub fn unpivoted_solve(&mut self, values: &[f64], b: &mut [f64]) -> Result<(), SparseError> {
        if b.len() != self.n {
            return Err(SparseError::Pattern(format!("a right-hand side of {} for a matrix of {}", b.len(), self.n)));
        }
        let a = Matrix::of(&self.symbolic, self.argsort.as_ref(), self.entries, values)?;
        let a = a.as_ref();
        if self.unpivoted.is_none() {
            let (fwd, inv) = elimination_order(&self.ordering, &mut self.scratch, a.symbolic())?;
            self.unpivoted = Some(Arc::new(UnpivotedSymbolic::new(a.symbolic(), fwd, &inv)?));
        }
        let sym = self.unpivoted.clone().expect("set");
        let val = a.val();
        let lower: Vec<f64> = sym.lower_from.iter().map(|&k| val[k as usize]).collect();
        let upper: Vec<f64> = sym.upper_from.iter().map(|&k| val[k as usize]).collect();
        let mut num = self.unpivoted_numeric.take().unwrap_or_default();
        unpivoted::factorize(&sym.structure, &lower, &upper, &mut num)
            .map_err(|k| SparseError::ZeroPivot(sym.fwd[k]))?;
        self.unpivoted_numeric = Some(num);
        self.unpivoted_resolve(b).map(|_| ())
    }

    /// Solves `A x = b` in place with the last [`Self::unpivoted_solve`] factors of this
    /// pattern; `Ok(false)` when there are none.
    pub fn unpivoted_resolve(&mut self, b: &mut [f64]) -> Result<bool, SparseError> {
        let (Some(sym), Some(num)) = (self.unpivoted.as_ref(), self.unpivoted_numeric.as_ref()) else {
            return Ok(false);
        };
        if b.len() != self.n {
            return Err(SparseError::Pattern(format!("a right-hand side of {} for a matrix of {}", b.len(), self.n)));
        }
        let fwd = &sym.fwd;
        let mut x: Vec<f64> = fwd.iter().map(|&u| b[u]).collect();
        unpivoted::solve(&sym.structure, num, &mut x);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(SparseError::NonFinite);
        }
        for (k, &u) in fwd.iter().enumerate() {
            b[u] = x[k];
        }
        Ok(true)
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

/// The symbolic part of the LU without pivoting: the elimination order, the index among the
/// matrix's values of each entry of the permuted lower triangle and of its transpose, and the
/// factors' structure.
struct UnpivotedSymbolic {
    /// `fwd[k]`: the unknown eliminated `k`-th.
    fwd: Vec<usize>,
    lower_from: Vec<u32>,
    upper_from: Vec<u32>,
    structure: unpivoted::Structure,
}

impl UnpivotedSymbolic {
    fn new(a: SymbolicSparseColMatRef<'_, usize>, fwd: Vec<usize>, inv: &[usize]) -> Result<Self, SparseError> {
        let n = a.ncols();
        // The entry (j, i) of each (i, j): column i meets the rows j in ascending order.
        let (col_ptr, row) = (a.col_ptr(), a.row_idx());
        let mut next: Vec<usize> = col_ptr[..n].to_vec();
        if row.len() > u32::MAX as usize {
            return Err(SparseError::Pattern(format!("{} entries: more than u32 indices address", row.len())));
        }
        let mut transpose = vec![0u32; row.len()];
        for j in 0..n {
            for k in a.col_range(j) {
                let i = row[k];
                let t = next[i];
                if t >= col_ptr[i + 1] || row[t] != j {
                    return Err(SparseError::Pattern(format!("the pattern is not symmetric at ({i}, {j})")));
                }
                transpose[k] = t as u32;
                next[i] += 1;
            }
        }
        let (permuted, cholesky) = symbolic_cholesky(a, fwd, inv)?;
        let l = permuted.lower.as_ref();
        let structure = unpivoted::Structure::new(cholesky, l.col_ptr(), l.row_idx()).map_err(SparseError::Factor)?;
        // `Permuted` keeps the lower triangle of `A`; where the order swaps an entry across the
        // diagonal, the permuted lower entry is the transposed one.
        let lr = permuted.lower.as_ref();
        let (mut lower_from, mut upper_from) = (permuted.from.clone(), permuted.from.clone());
        for c in 0..n {
            for k in lr.col_range(c) {
                let orig = permuted.from[k] as usize;
                if inv[row[orig]] != lr.row_idx()[k] {
                    lower_from[k] = transpose[orig];
                } else {
                    upper_from[k] = transpose[orig];
                }
            }
        }
        Ok(Self { fwd: permuted.fwd, lower_from, upper_from, structure })
    }
}

/// The elimination order of the symmetric factorisations (Cholesky, LU without pivoting) of
/// the pattern `a` (forward, inverse): the one `given`, else AMD's.
fn elimination_order(
    given: &Option<(Vec<usize>, Vec<usize>)>,
    scratch: &mut Vec<std::mem::MaybeUninit<u8>>,
    a: SymbolicSparseColMatRef<'_, usize>,
) -> Result<(Vec<usize>, Vec<usize>), SparseError> {
    if let Some(o) = given {
        return Ok(o.clone());
    }
    let n = a.ncols();
    // Every pattern here has its rows sorted (built sorted, or checked so): faer's entry point for
    // sorted patterns skips a sort, 0.89 of the time of its general one on the dam break's
    // pressure matrices, for the same order.
    let req = faer::sparse::linalg::amd::order_scratch::<usize>(n, a.compute_nnz());
    let (mut fwd, mut inv) = (vec![0usize; n], vec![0usize; n]);
    faer::sparse::linalg::amd::order(&mut fwd, &mut inv, a, Default::default(), stack(scratch, req)?)
        .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
    Ok((fwd, inv))
}

/// The lower triangle of `a` permuted into the order `fwd` (`inv` its inverse), and faer's
/// supernodal symbolic Cholesky factorisation of it in the identity order: faer's analysis
/// reads the upper triangle, the permuted lower one's transpose. Supernodal kernels are forced
/// (see [`Pattern::lu`]).
fn symbolic_cholesky(
    a: SymbolicSparseColMatRef<'_, usize>,
    fwd: Vec<usize>,
    inv: &[usize],
) -> Result<(Permuted, SymbolicCholesky<usize>), SparseError> {
    let permuted = Permuted::new(a, fwd, inv);
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
        ..Default::default()
    };
    let upper = permuted.upper();
    let symbolic = factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, params)
        .map_err(|e| SparseError::Factor(format!("{e:?}")))?;
    Ok((permuted, symbolic))
}

/// A symbolic LU: the column order and faer's supernodal structure for it.
struct LuSymbolic {
    fwd: Vec<usize>,
    inv: Vec<usize>,
    /// The transpose's pattern, and for each of its entries the index of the matrix value.
    at: SymbolicSparseColMat<usize>,
    t_from: Vec<u32>,
    supernodal: SymbolicSupernodalLu<usize>,
}

impl LuSymbolic {
    fn perm(&self) -> PermRef<'_, usize> {
        PermRef::new_checked(&self.fwd, &self.inv, self.fwd.len())
    }
}

/// A numeric LU: the factors, the row pivoting, and the values of the matrix's transpose
/// (which faer's numeric factorisation reads).
struct LuNumeric {
    lu: SupernodalLu<usize, f64>,
    row_fwd: Vec<usize>,
    row_inv: Vec<usize>,
    t_val: Vec<f64>,
}

impl Default for LuNumeric {
    fn default() -> Self {
        Self { lu: SupernodalLu::new(), row_fwd: Vec::new(), row_inv: Vec::new(), t_val: Vec::new() }
    }
}

/// A numeric LU factorisation with its symbolic part.
pub struct LuFactor {
    symbolic: Arc<LuSymbolic>,
    numeric: LuNumeric,
}

/// A symbolic Cholesky: faer's analysis of the matrix permuted into its elimination order,
/// and that permutation.
struct LltSymbolic {
    symbolic: SymbolicCholesky<usize>,
    permuted: Permuted,
    /// Where the values go for [`llt::factorize`].
    structure: llt::Structure,
}

/// A numeric Cholesky factorisation with its symbolic part.
pub struct LltFactor {
    symbolic: Arc<LltSymbolic>,
    values: Vec<f64>,
}

/// The lower triangle of a symmetric pattern in an elimination order: `lower` is that of
/// `P A P^T` (rows unsorted within a column), `from[k]` the index, among the values of `A`, of
/// its entry `k`; `fwd[k]` is the unknown eliminated `k`-th.
struct Permuted {
    fwd: Vec<usize>,
    lower: SymbolicSparseColMat<usize>,
    from: Vec<u32>,
}

impl Permuted {
    /// Permutes the lower triangle of `a` (its entries above the diagonal are left out) by a
    /// counting sort on the new columns (`inv`: the inverse of `fwd`).
    fn new(a: SymbolicSparseColMatRef<'_, usize>, fwd: Vec<usize>, inv: &[usize]) -> Self {
        let n = a.ncols();
        let row = a.row_idx();
        let mut col_ptr = vec![0usize; n + 1];
        for j in 0..n {
            for &i in &row[a.col_range(j)] {
                if i >= j {
                    col_ptr[inv[i].min(inv[j]) + 1] += 1;
                }
            }
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        let nnz = col_ptr[n];
        assert!(a.row_idx().len() <= u32::MAX as usize, "value indices are u32");
        let (mut next, mut rows, mut from) = (col_ptr.clone(), vec![0usize; nnz], vec![0u32; nnz]);
        for j in 0..n {
            let pj = inv[j];
            for k in a.col_range(j) {
                let i = row[k];
                if i >= j {
                    let pi = inv[i];
                    let c = pi.min(pj);
                    rows[next[c]] = pi.max(pj);
                    from[next[c]] = k as u32;
                    next[c] += 1;
                }
            }
        }
        let lower = SymbolicSparseColMat::new_unsorted_checked(n, n, col_ptr, None, rows);
        Self { fwd, lower, from }
    }

    /// The pattern of the transpose of `lower` (the upper triangle), for the symbolic analysis.
    fn upper(&self) -> SymbolicSparseColMat<usize> {
        let n = self.fwd.len();
        let l = self.lower.as_ref();
        let mut col_ptr = vec![0usize; n + 1];
        for &i in l.row_idx() {
            col_ptr[i + 1] += 1;
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        let (mut next, mut rows) = (col_ptr.clone(), vec![0usize; l.row_idx().len()]);
        for j in 0..n {
            for i in l.row_idx_of_col(j) {
                rows[next[i]] = j;
                next[i] += 1;
            }
        }
        // Each column's rows are visited in ascending `j`: sorted.
        SymbolicSparseColMat::new_checked(n, n, col_ptr, None, rows)
    }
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
                let sym = &l.symbolic.symbolic;
                let st = stack(&mut scratch, sym.solve_in_place_scratch::<f64>(1, Par::Seq))?;
                // In the elimination order and back.
                let fwd = &l.symbolic.permuted.fwd;
                if b.len() != fwd.len() {
                    return Err(SparseError::Pattern(format!(
                        "a right-hand side of {} for a matrix of {}",
                        b.len(),
                        fwd.len()
                    )));
                }
                let mut y: Vec<f64> = fwd.iter().map(|&u| b[u]).collect();
                let solved = solve_in_place(&mut y, |m| {
                    LltRef::new(sym, &l.values).solve_in_place_with_conj(Conj::No, m, Par::Seq, st)
                });
                for (&u, &v) in fwd.iter().zip(&y) {
                    b[u] = v;
                }
                solved
            }
        }
    }
}

/// Solves with an LU factorisation in place, its scratch in `scratch`.
fn solve_lu(
    sym: &LuSymbolic,
    numeric: &LuNumeric,
    b: &mut [f64],
    scratch: &mut Vec<std::mem::MaybeUninit<u8>>,
) -> Result<(), SparseError> {
    let n = sym.fwd.len();
    let st =
        stack(scratch, faer::sparse::linalg::lu::supernodal::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq))?;
    let rows = PermRef::new_checked(&numeric.row_fwd, &numeric.row_inv, n);
    solve_in_place(b, |m| numeric.lu.solve_in_place_with_conj(rows, sym.perm(), Conj::No, m, Par::Seq, st))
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

    /// A nonsymmetric matrix with the symmetric pattern of a 9-point `m x m` grid, by columns,
    /// `blocks` unknowns per grid node, shaped as a stabilised velocity-pressure matrix: a
    /// symmetric, diagonally dominant "velocity" part, a skew velocity-pressure coupling (a
    /// gradient and its negative transpose, the divergence), a small positive "pressure"
    /// diagonal, and a nonsymmetric perturbation of `skew_noise` (the PSPG acceleration term's
    /// place), from `seed`.
    fn block_grid(m: usize, blocks: usize, skew_noise: f64, seed: u64) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let nodes = m * m;
        let n = nodes * blocks;
        // A value in [-0.5, 0.5) for each key, the same whichever way it is asked.
        let noise = |key: u64| {
            let mut z = key.wrapping_add(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let pressure = |c: usize| c + 1 == blocks && blocks > 1;
        let (mut col_ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
        for u in 0..n {
            let (node, cu) = (u / blocks, u % blocks);
            let (x, y) = (node % m, node / m);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= m as i64 || yy >= m as i64 {
                        continue;
                    }
                    let other = yy as usize * m + xx as usize;
                    for cr in 0..blocks {
                        let r = other * blocks + cr;
                        let pair = (r.min(u) as u64) << 32 | r.max(u) as u64;
                        let v = if r == u {
                            if pressure(cu) { 0.05 } else { 10.0 }
                        } else if pressure(cr) != pressure(cu) {
                            let sign = if pressure(cr) { -1.0 } else { 1.0 };
                            sign * (0.5 + 0.2 * noise(pair))
                        } else {
                            0.3 * noise(pair)
                        };
                        rows.push(r);
                        vals.push(v + skew_noise * noise(((r as u64) << 32 | u as u64) ^ 0x5555));
                    }
                }
            }
            col_ptr.push(rows.len());
        }
        (n, col_ptr, rows, vals)
    }

    #[test]
    fn the_lu_without_pivoting_solves_velocity_pressure_like_systems_as_accurately_as_pivoting() {
        // Error of a solve against the exact solution.
        let error = |y: &[f64], x: &[f64]| y.iter().zip(x).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        for (m, blocks, seed) in [(3, 1, 1), (9, 3, 2), (20, 3, 3), (12, 4, 4)] {
            let (n, col_ptr, rows, vals) = block_grid(m, blocks, 0.1, seed);
            let scaled: Vec<f64> = vals.iter().enumerate().map(|(k, v)| v * (1.0 + 0.01 * (k % 7) as f64)).collect();
            let x: Vec<f64> = (0..n).map(|i| (0.7 * i as f64).sin()).collect();
            // AMD's order of the unknowns, and a node order (each node's "pressure" last), again
            // with other values on the same structure.
            let mut amd = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
            let mut by_node = Pattern::from_columns(n, col_ptr.clone(), rows.clone()).unwrap();
            let order: Vec<usize> = (0..m * m).rev().flat_map(|u| (0..blocks).map(move |c| u * blocks + c)).collect();
            by_node.set_ordering(order).unwrap();
            for (name, v) in [("AMD", &vals), ("node order", &vals), ("again", &scaled)] {
                let p = if name == "AMD" { &mut amd } else { &mut by_node };
                let mut b = vec![0.0; n];
                p.mul(v, &x, &mut b).unwrap();
                let mut lu = b.clone();
                p.lu(v).unwrap().solve(&mut lu).unwrap();
                let mut y = b.clone();
                p.unpivoted_solve(v, &mut y).unwrap();
                let (err, lu_err) = (error(&y, &x), error(&lu, &x));
                eprintln!("{m} x {m} grid, {blocks} per node, {name}: error {err:.2e}, pivoting LU's {lu_err:.2e}");
                // Measured: up to 37 times the pivoting LU's error (its own 2e-16 to 1.3e-11):
                // rounding grows without pivoting, and the fluid's chord iterations, which
                // compute the residual exactly, take it out.
                assert!(err <= 50.0 * lu_err.max(1e-16), "{m} x {m}, {blocks} per node, {name}: {err:e}");
                // The factors are kept: a second solve gives the same solution.
                assert!(p.unpivoted_resolve(&mut b).unwrap());
                assert_eq!(b, y, "{name}: resolve");
            }
        }
    }

    #[test]
    fn the_lu_without_pivoting_sums_repeated_entries_given_in_assembly_order() {
        // The same matrix as (row, column) pairs: every entry given twice (a quarter, then
        // three quarters of its value), in two different orders, as an element assembly does.
        let (n, col_ptr, rows, vals) = block_grid(6, 3, 0.1, 5);
        let (mut pairs, mut split) = (Vec::new(), Vec::new());
        let columns: [(Vec<usize>, f64); 2] = [((0..n).rev().collect(), 0.25), ((0..n).collect(), 0.75)];
        for (order, share) in columns {
            for j in order {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    pairs.push((rows[k], j));
                    split.push(share * vals[k]);
                }
            }
        }
        let mut assembled = Pattern::new(n, &pairs).unwrap();
        let mut direct = Pattern::from_columns(n, col_ptr, rows).unwrap();
        let x: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).cos()).collect();
        let mut b = vec![0.0; n];
        direct.mul(&vals, &x, &mut b).unwrap();
        let (mut y, mut z) = (b.clone(), b.clone());
        direct.unpivoted_solve(&vals, &mut y).unwrap();
        assembled.unpivoted_solve(&split, &mut z).unwrap();
        let gap = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        // Measured: 0 from the direct solve (a quarter and three quarters sum back to each
        // value here; another split could round) and 2.3e-13 from x (no pivoting's rounding).
        assert!(gap(&z, &y) <= 1e-13 && gap(&z, &x) <= 1e-12, "{:e} {:e}", gap(&z, &y), gap(&z, &x));
        // Its product sums the repeats too.
        let mut c = vec![0.0; n];
        assembled.mul(&split, &x, &mut c).unwrap();
        assert!(gap(&c, &b) <= 1e-13, "{:e}", gap(&c, &b));
    }

    #[test]
    fn the_lu_without_pivoting_reports_a_vanishing_pivot_and_an_unsymmetric_pattern() {
        // [[0, 1], [1, 0]]: nonsingular, but its first pivot is 0.
        let mut p = Pattern::from_columns(2, vec![0, 2, 4], vec![0, 1, 0, 1]).unwrap();
        p.set_ordering(vec![0, 1]).unwrap();
        let mut b = vec![1.0, 2.0];
        assert_eq!(p.unpivoted_solve(&[0.0, 1.0, 1.0, 0.0], &mut b), Err(SparseError::ZeroPivot(0)));
        assert!(!p.unpivoted_resolve(&mut b).unwrap(), "no factor kept");
        // The pivoting LU solves it.
        p.lu(&[0.0, 1.0, 1.0, 0.0]).unwrap().solve(&mut b).unwrap();
        assert_eq!(b, vec![2.0, 1.0]);
        let mut q = Pattern::from_columns(2, vec![0, 2, 3], vec![0, 1, 1]).unwrap();
        assert!(matches!(q.unpivoted_solve(&[1.0, 1.0, 1.0], &mut b), Err(SparseError::Pattern(_))));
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
        assert_eq!(again.cholesky_order().unwrap(), (order.clone(), fill));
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
        // LU in a given column order (the nonsymmetric path reads both triangles): the same
        // solution as with COLAMD's.
        let full_vals: Vec<f64> = (0..n)
            .flat_map(|j| full_rows[full_ptr[j]..full_ptr[j + 1]].iter().map(move |&i| if i == j { 5.0 } else { -1.0 }))
            .collect();
        let mut b = vec![0.0; n];
        Pattern::from_columns(n, full_ptr.clone(), full_rows.clone()).unwrap().mul(&full_vals, &x, &mut b).unwrap();
        for given in [None, Some(order.clone()), Some((0..n).rev().collect())] {
            let mut lu = Pattern::from_columns(n, full_ptr.clone(), full_rows.clone()).unwrap();
            if let Some(o) = given {
                lu.set_ordering(o).unwrap();
            }
            let mut y = b.clone();
            lu.lu_solve(&full_vals, &mut y).unwrap();
            assert!(y.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-12));
            let mut z = b.clone();
            assert!(lu.lu_resolve(&mut z).unwrap());
            assert_eq!(y, z);
        }
        // Not a permutation: an error.
        assert!(natural.set_ordering(vec![0; n]).is_err());
        assert!(natural.set_ordering(vec![0]).is_err());
    }
}
