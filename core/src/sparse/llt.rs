//! Supernodal Cholesky `L L^T`, numeric part, in faer's supernodal structure and value layout.
//!
//! faer's numeric supernodal Cholesky spends most of its time on the pressure matrices of a
//! small 2D PFEM mesh (850-1,450 unknowns, 110-200 supernodes a few columns wide) in the fixed
//! cost of its dense kernels, not in arithmetic: measured on the default dam break (loaded
//! machine), about 4.5 µs per supernode against 0.13 ms per million multiply-adds, so halving
//! the flops with a better ordering took only 10 % off. The left-looking loop here (as in
//! [`super::unpivoted`]) works on the panels with plain loops while a product is small, and
//! calls faer's dense kernels only for the large ones near the root of the elimination tree.
//! The values land where faer's would, so faer's triangular solves use the factor unchanged.

use faer::linalg::matmul::matmul;
use faer::reborrow::ReborrowMut;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};
use faer::{Accum, MatMut, MatRef, Par};

/// Products with more multiply-adds than this go to faer's dense kernels (below it their
/// fixed cost exceeds the work). Measured on 14 pressure matrices of the default dam break
/// (written out every 40th factorisation; in the run's orders; best of 40 passes over the set,
/// one thread, microseconds per factorisation): 256: 535-541; 1024: 510-528; 2048: 542-548;
/// 8192: 566-590; 32768: 569-588; never: 610-638 (faer's own numeric factorisation: 667-717).
const DENSE_KERNEL_FLOPS: usize = 1024;

/// Which supernodes update which, for a left-looking loop over faer's supernodes (this
/// module's and the LU without pivoting's).
pub(super) struct Schedule {
    /// Per supernode `s`, `update[update_ptr[s]..update_ptr[s + 1]]`: the supernodes before it
    /// whose row pattern meets its columns, ascending.
    update_ptr: Vec<u32>,
    update: Vec<u32>,
    /// Largest dense update (rows x columns), for the scratch buffer.
    pub(super) largest_update: usize,
    /// The supernode of each column.
    pub(super) of: Vec<u32>,
}

impl Schedule {
    /// The schedule of faer's supernodal analysis, whose value layout is checked to be one
    /// column-major panel (the diagonal block, then the pattern's rows) per supernode.
    pub(super) fn new(sn: &SymbolicSupernodalCholesky<usize>) -> Result<Self, String> {
        let (n, ns) = (sn.nrows(), sn.n_supernodes());
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let mut of = vec![0u32; n];
        for s in 0..ns {
            let rows_s = end[s] - begin[s] + sn.supernode(s).pattern().len();
            if sn.col_ptr_for_val()[s + 1] - sn.col_ptr_for_val()[s] != rows_s * (end[s] - begin[s]) {
                return Err(format!("supernode {s}: unexpected value layout"));
            }
            of[begin[s]..end[s]].iter_mut().for_each(|o| *o = s as u32);
        }
        // The updates by counting: each descendant `d` meets the supernodes of its pattern's
        // runs in ascending order, and `d` ascends, so each list comes out sorted.
        let mut count = vec![0u32; ns + 1];
        let mut largest_update = 0;
        let runs = |d: usize, f: &mut dyn FnMut(usize, usize, usize)| {
            let pattern = sn.supernode(d).pattern();
            let mut k = 0;
            while k < pattern.len() {
                let s = of[pattern[k]] as usize;
                let mid = pattern[k..].partition_point(|&r| of[r] as usize == s);
                f(s, pattern.len() - k, mid);
                k += mid;
            }
        };
        for d in 0..ns {
            runs(d, &mut |s, all, mid| {
                count[s + 1] += 1;
                largest_update = largest_update.max(all * mid);
            });
        }
        for s in 0..ns {
            count[s + 1] += count[s];
        }
        let mut next = count.clone();
        let mut update = vec![0u32; count[ns] as usize];
        for d in 0..ns {
            runs(d, &mut |s, _, _| {
                update[next[s] as usize] = d as u32;
                next[s] += 1;
            });
        }
        Ok(Self { update_ptr: count, update, largest_update, of })
    }

    /// The supernodes that update supernode `s`, ascending.
    pub(super) fn updates(&self, s: usize) -> &[u32] {
        &self.update[self.update_ptr[s] as usize..self.update_ptr[s + 1] as usize]
    }
}

/// Where each matrix value goes and which supernodes update which.
pub(super) struct Structure {
    schedule: Schedule,
    /// Per entry of the permuted lower triangle, its offset among the factor's values.
    l_at: Vec<u32>,
}

/// Marks the rows of a supernode's pattern with their rows in its panel (`local[r]`, below the
/// `w` rows of its diagonal block), for the loops over that supernode.
pub(super) fn mark_local(local: &mut [u32], w: usize, pattern: &[usize]) {
    for (k, &r) in pattern.iter().enumerate() {
        local[r] = (w + k) as u32;
    }
}

/// Unmarks what [`mark_local`] marked (`u32::MAX`: not in the supernode's structure).
pub(super) fn clear_local(local: &mut [u32], pattern: &[usize]) {
    for &r in pattern {
        local[r] = u32::MAX;
    }
}

/// The supernodal part of a symbolic factorisation (this module's and the LU without
/// pivoting's loops need one; the analyses here force it), or why there is none.
pub(super) fn supernodal(cholesky: &SymbolicCholesky<usize>) -> Result<&SymbolicSupernodalCholesky<usize>, String> {
    match cholesky.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => Ok(s),
        SymbolicCholeskyRaw::Simplicial(_) => Err("the symbolic analysis is not supernodal".into()),
    }
}

impl Structure {
    /// The structure for the permuted lower triangle (`col_ptr`, `rows`: compressed columns,
    /// rows in any order within a column) and faer's supernodal analysis of it.
    pub(super) fn new(
        sn: &SymbolicSupernodalCholesky<usize>,
        col_ptr: &[usize],
        rows: &[usize],
    ) -> Result<Self, String> {
        let (n, ns) = (sn.nrows(), sn.n_supernodes());
        if sn.len_val() >= u32::MAX as usize {
            return Err(format!("{} factor values: more than u32 offsets address", sn.len_val()));
        }
        let schedule = Schedule::new(sn)?;
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let mut local = vec![u32::MAX; n];
        let mut l_at = vec![0u32; rows.len()];
        for s in 0..ns {
            let (s0, s1) = (begin[s], end[s]);
            let w = s1 - s0;
            let pattern = sn.supernode(s).pattern();
            mark_local(&mut local, w, pattern);
            let base = sn.col_ptr_for_val()[s];
            let height = w + pattern.len();
            for j in s0..s1 {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    let i = rows[k];
                    let li = if i < s1 { i - s0 } else { local[i] as usize };
                    if i < j || li == u32::MAX as usize {
                        return Err(format!("entry ({i}, {j}) is outside the factor's structure"));
                    }
                    l_at[k] = (base + (j - s0) * height + li) as u32;
                }
            }
            clear_local(&mut local, pattern);
        }
        Ok(Self { schedule, l_at })
    }
}

/// Factorises: `values[k]` is the value of entry `k` of the permuted lower triangle; `l`
/// receives the factor in faer's layout (resized). On a pivot that is not positive (the matrix
/// is not positive definite) or not finite, returns its (permuted) column.
pub(super) fn factorize(
    sn: &SymbolicSupernodalCholesky<usize>,
    st: &Structure,
    values: impl Iterator<Item = f64>,
    l: &mut Vec<f64>,
) -> Result<(), usize> {
    let n = sn.nrows();
    l.clear();
    l.resize(sn.len_val(), 0.0);
    let mut work = vec![0.0; st.schedule.largest_update.max(1)];
    for (&at, v) in st.l_at.iter().zip(values) {
        l[at as usize] += v;
    }
    let mut local = vec![u32::MAX; n];
    let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
    for s in 0..sn.n_supernodes() {
        let (s0, s1) = (begin[s], end[s]);
        let w = s1 - s0;
        let pattern = sn.supernode(s).pattern();
        let rows = w + pattern.len();
        mark_local(&mut local, w, pattern);
        let at = sn.col_ptr_for_val()[s];
        for &d in st.schedule.updates(s) {
            update(sn, d as usize, s, &local, l, &mut work);
        }
        panel_cholesky(&mut l[at..at + rows * w], rows, w).map_err(|k| s0 + k)?;
        clear_local(&mut local, pattern);
    }
    Ok(())
}

/// Where descendant `d`'s update of supernode `s` reads and writes: `s`'s columns `s0..s1`,
/// its panel's height and value offset, `d`'s width, height and value offset, and the run
/// `a..b` of `d`'s pattern that falls among `s`'s columns (the rows from `a` on all lie in
/// `s`'s structure).
pub(super) struct Overlap {
    pub(super) s0: usize,
    pub(super) s1: usize,
    pub(super) rows_s: usize,
    pub(super) at_s: usize,
    pub(super) wd: usize,
    pub(super) rows_d: usize,
    pub(super) at_d: usize,
    pub(super) a: usize,
    pub(super) b: usize,
}

impl Overlap {
    pub(super) fn new(sn: &SymbolicSupernodalCholesky<usize>, d: usize, s: usize) -> Self {
        let (s0, s1) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
        let wd = sn.supernode_end()[d] - sn.supernode_begin()[d];
        let pattern = sn.supernode(d).pattern();
        let a = pattern.partition_point(|&r| r < s0);
        Self {
            s0,
            s1,
            rows_s: s1 - s0 + sn.supernode(s).pattern().len(),
            at_s: sn.col_ptr_for_val()[s],
            wd,
            rows_d: wd + pattern.len(),
            at_d: sn.col_ptr_for_val()[d],
            a,
            b: a + pattern[a..].partition_point(|&r| r < s1),
        }
    }
}

/// Subtracts descendant `d`'s contribution `L_d L_d^T` from supernode `s`'s panel: the rows of
/// `d`'s pattern from `s`'s first column on, times those among `s`'s columns. `local[r]`: the
/// row of pattern row `r` in `s`'s panel.
fn update(sn: &SymbolicSupernodalCholesky<usize>, d: usize, s: usize, local: &[u32], l: &mut [f64], work: &mut [f64]) {
    let Overlap { s0, s1, rows_s, at_s, wd, rows_d, at_d, a, b } = Overlap::new(sn, d, s);
    let pattern = sn.supernode(d).pattern();
    let (mid, all) = (b - a, pattern.len() - a);
    let map = |r: usize| if r < s1 { r - s0 } else { local[r] as usize };
    // `d` comes before `s`, and so do its values.
    let (head, ls) = l.split_at_mut(at_s);
    let ld = &head[at_d..at_d + rows_d * wd];
    let first = wd + a;
    if all * mid * wd > DENSE_KERNEL_FLOPS {
        let ldm = MatRef::from_column_major_slice(ld, rows_d, wd);
        let rest = ldm.subrows(first, all);
        let mut t = MatMut::from_column_major_slice_mut(&mut work[..all * mid], all, mid);
        matmul(t.rb_mut(), Accum::Replace, rest, rest.subrows(0, mid).transpose(), 1.0, Par::Seq);
        for (jj, &cj) in pattern[a..b].iter().enumerate() {
            let col = &mut ls[(cj - s0) * rows_s..(cj - s0 + 1) * rows_s];
            for (ii, &ri) in pattern[a + jj..].iter().enumerate() {
                col[map(ri)] -= t[(jj + ii, jj)];
            }
        }
        return;
    }
    // Column `jj` of the update, rows `jj..all` (the lower part), gathered in `work` and
    // scattered into the panel.
    for (jj, &cj) in pattern[a..b].iter().enumerate() {
        let len = all - jj;
        let t = &mut work[..len];
        t.iter_mut().for_each(|x| *x = 0.0);
        for k in 0..wd {
            let col = &ld[k * rows_d + first..(k + 1) * rows_d];
            let f = col[jj];
            if f != 0.0 {
                t.iter_mut().zip(&col[jj..]).for_each(|(x, &v)| *x += v * f);
            }
        }
        let col = &mut ls[(cj - s0) * rows_s..(cj - s0 + 1) * rows_s];
        // Rows among `s`'s columns (`jj < mid`), then below them.
        for (&ri, x) in pattern[a + jj..b].iter().zip(t.iter()) {
            col[ri - s0] -= x;
        }
        for (&ri, x) in pattern[b..].iter().zip(&t[mid - jj..]) {
            col[local[ri] as usize] -= x;
        }
    }
}

/// Dense Cholesky of a supernode's panel in place (`rows x w`, column-major): the diagonal
/// block's factor and the rows below it (`L21 = A21 L11^-T`), left-looking by columns (a
/// blocked version with faer's product for the columns right of each 16 measured no faster:
/// the supernodes are narrow). The strict upper part of the diagonal block stays zero.
fn panel_cholesky(p: &mut [f64], rows: usize, w: usize) -> Result<(), usize> {
    for j in 0..w {
        let (done, rest) = p.split_at_mut(j * rows);
        let cj = &mut rest[..rows];
        for k in 0..j {
            let ck = &done[k * rows..(k + 1) * rows];
            let f = ck[j];
            if f != 0.0 {
                cj[j..].iter_mut().zip(&ck[j..]).for_each(|(x, &v)| *x -= v * f);
            }
        }
        let d = cj[j];
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let d = d.sqrt();
        cj[j] = d;
        let inv = 1.0 / d;
        cj[j + 1..].iter_mut().for_each(|x| *x *= inv);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Side;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};

    /// A symmetric positive definite matrix on a grid of `dims` (2 or 3 numbers) with the
    /// neighbours within one step along each axis and diagonal (9 or 27 points), lower triangle
    /// by columns: off-diagonal values in [-1, 0) from a hash, the diagonal their row sum plus
    /// `shift` (diagonally dominant).
    fn grid(dims: &[usize], shift: f64) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let n: usize = dims.iter().product();
        let coord = |u: usize| -> Vec<i64> {
            let mut r = u;
            dims.iter()
                .map(|&d| {
                    let c = (r % d) as i64;
                    r /= d;
                    c
                })
                .collect()
        };
        let hash = |a: usize, b: usize| {
            let z = ((a as u64) << 32 | b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((z ^ (z >> 29)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let near = |a: usize, b: usize| coord(a).iter().zip(coord(b)).all(|(x, y)| (x - y).abs() <= 1);
        let mut diag = vec![shift; n];
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for j in 0..n {
            for i in j + 1..n {
                if near(i, j) {
                    let v = -0.5 - 0.5 * hash(i, j);
                    cols[j].push((i, v));
                    diag[i] -= v;
                    diag[j] -= v;
                }
            }
        }
        let (mut col_ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
        for j in 0..n {
            // Rows in no particular order within a column: the diagonal last.
            for &(i, v) in cols[j].iter().rev() {
                rows.push(i);
                vals.push(v);
            }
            rows.push(j);
            vals.push(diag[j]);
            col_ptr.push(rows.len());
        }
        (n, col_ptr, rows, vals)
    }

    /// This module's factor and faer's of the same matrix in AMD's order, and whether any
    /// update took faer's dense kernel.
    fn both(n: usize, col_ptr: &[usize], rows: &[usize], vals: &[f64]) -> (Result<Vec<f64>, usize>, Vec<f64>, bool) {
        let a = SymbolicSparseColMatRef::new_unsorted_checked(n, n, col_ptr, None, rows);
        // AMD reads both triangles.
        let (mut fp, mut fr) = (vec![0usize; n + 1], Vec::new());
        let mut full: Vec<Vec<usize>> = vec![Vec::new(); n];
        for j in 0..n {
            for &i in &rows[col_ptr[j]..col_ptr[j + 1]] {
                full[j].push(i);
                if i != j {
                    full[i].push(j);
                }
            }
        }
        for (j, mut c) in full.into_iter().enumerate() {
            c.sort_unstable();
            fr.extend(c);
            fp[j + 1] = fr.len();
        }
        let fwd = super::super::amd_order(n, &fp, &fr).unwrap();
        let mut inv = vec![0; n];
        fwd.iter().enumerate().for_each(|(k, &u)| inv[u] = k);
        let (permuted, symbolic) = super::super::symbolic_cholesky(a, fwd, &inv).unwrap();
        let sn = supernodal(&symbolic).expect("forced supernodal");
        let lower = permuted.lower.as_ref();
        let st = Structure::new(sn, lower.col_ptr(), lower.row_idx()).unwrap();
        let pa: Vec<f64> = permuted.from.iter().map(|&k| vals[k as usize]).collect();
        let mut ours = Vec::new();
        let done = factorize(sn, &st, pa.iter().copied(), &mut ours).map(|_| ours);
        let mut theirs = vec![0.0; symbolic.len_val()];
        let req = symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut buf = MemBuffer::new(req);
        let _ = symbolic.factorize_numeric_llt(
            &mut theirs,
            SparseColMatRef::new(lower, &pa),
            Side::Lower,
            Default::default(),
            Par::Seq,
            MemStack::new(&mut buf),
            Default::default(),
        );
        let dense = (0..sn.n_supernodes()).any(|d| {
            let wd = sn.supernode_end()[d] - sn.supernode_begin()[d];
            let p = sn.supernode(d).pattern();
            (0..p.len()).any(|k| {
                let s = (0..sn.n_supernodes()).find(|&s| sn.supernode_end()[s] > p[k]).unwrap();
                let mid = p[k..].iter().take_while(|&&r| r < sn.supernode_end()[s]).count();
                (k == 0 || p[k - 1] < sn.supernode_begin()[s]) && (p.len() - k) * mid * wd > DENSE_KERNEL_FLOPS
            })
        });
        // The factor's entries: each panel's rows from the diagonal down (above it, in the
        // diagonal block, faer leaves what it pleases).
        let lower_part = |v: Vec<f64>| -> Vec<f64> {
            let mut out = Vec::new();
            for s in 0..sn.n_supernodes() {
                let w = sn.supernode_end()[s] - sn.supernode_begin()[s];
                let rows = w + sn.supernode(s).pattern().len();
                let at = sn.col_ptr_for_val()[s];
                for j in 0..w {
                    out.extend_from_slice(&v[at + j * rows + j..at + (j + 1) * rows]);
                }
            }
            out
        };
        (done.map(lower_part), lower_part(theirs), dense)
    }

    #[test]
    fn the_supernodal_factor_equals_faers_in_2d_and_3d_with_small_and_dense_updates() {
        for dims in [vec![1, 1], vec![3, 1], vec![7, 5], vec![40, 30], vec![6, 5, 4], vec![12, 12, 12]] {
            let (n, col_ptr, rows, vals) = grid(&dims, 1e-3);
            let (ours, theirs, dense) = both(n, &col_ptr, &rows, &vals);
            let ours = ours.unwrap_or_else(|k| panic!("{dims:?}: pivot {k} refused"));
            let scale = theirs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let diff = ours.iter().zip(&theirs).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            eprintln!(
                "{dims:?}: {n} unknowns, {} values, largest difference {:.1e} of {scale:.1e}, dense updates {dense}",
                theirs.len(),
                diff
            );
            // Measured: at most 1.3e-14 of the largest value (the 3D grid; rounding in another
            // summation order).
            assert!(diff <= 1e-13 * scale, "{dims:?}: {diff:e}");
            if dims == [12, 12, 12] {
                assert!(dense, "the 3D grid's separators take the dense kernel");
            }
            if dims == [7, 5] {
                assert!(!dense, "a small grid's updates are all small");
            }
        }
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_refused_at_its_pivot() {
        // The grid's Laplacian minus twice the identity: indefinite.
        let (n, col_ptr, rows, vals) = grid(&[6, 6], -2.0);
        let (ours, _, _) = both(n, &col_ptr, &rows, &vals);
        assert!(matches!(ours, Err(k) if k < n), "{ours:?}");
        // A NaN value: refused, never a factor with NaN in it.
        let mut bad = grid(&[4, 4], 1.0);
        bad.3[5] = f64::NAN;
        assert!(both(bad.0, &bad.1, &bad.2, &bad.3).0.is_err());
    }
}
