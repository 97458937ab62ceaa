//! LU without pivoting, in the supernodal structure of the Cholesky factor of the pattern.
//!
//! faer's sparse LU pivots by rows, so its symbolic analysis bounds the factors by the
//! Cholesky factor of `A^T A`: on the monolithic PFEM matrices (a symmetric pattern, three or
//! four unknowns per node) that bound has about 1.8 times the entries of the Cholesky factor of
//! the pattern itself, which is where an LU without pivoting puts its entries (`L` in it, `U^T`
//! in the same structure). The stabilised velocity-pressure matrices need no pivoting when each
//! node's velocity is eliminated before its pressure: the velocity block is the mass over the
//! step plus viscosity (positive definite), and the PSPG pressure Laplacian keeps the pressure
//! pivots away from zero. No crate offers this factorisation; the symbolic analysis (supernodes
//! and their row patterns) is faer's, the dense kernels are faer's, only the left-looking loop
//! (as in faer's supernodal Cholesky, with a second panel for `U`) is written here. A pivot that
//! vanishes or is not finite is reported, and the caller falls back to the pivoting LU.

use super::llt::{Overlap, Schedule, clear_local, mark_local, supernodal};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_unit_lower_triangular_in_place};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::SymbolicCholesky;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{Accum, MatMut, MatRef, Par};

/// A pivot this small against the largest assembled entry of its column (diagonal block and
/// below) stops the factorisation (the caller then pivots). It catches vanishing pivots only,
/// not growth: rounding that grows stays in the solution, which the fluid's chord iterations
/// (whose residual is exact) remove.
const PIVOT_RATIO: f64 = 1e-12;

/// The structure of the factors: faer's supernodes of the permuted pattern, and where each
/// value of the matrix goes.
pub(super) struct Structure {
    /// Supernodal Cholesky structure of `P A P^T` (identity order: the permutation is done).
    cholesky: SymbolicCholesky<usize>,
    /// Which supernodes update which.
    schedule: Schedule,
    /// Per entry of the permuted lower triangle (in the order of `lower`), its supernode's
    /// value offset, for `L` (and for `U`, whose panels are laid out as `L`'s, transposed).
    l_at: Vec<u32>,
    /// Same, for the transposed entry (`U`); `u32::MAX` on the diagonal.
    u_at: Vec<u32>,
    /// Whether the `U` value of an entry lies in the diagonal block of `L`'s panel.
    u_in_l: Vec<bool>,
}

/// Where the lower-triangle entry `(i, j)` (`i >= j`, permuted) lands in the panels.
fn place(sn: &SymbolicSupernodalCholesky<usize>, of: &[u32], local: &[u32], i: usize, j: usize) -> (u32, u32, bool) {
    let s = of[j] as usize;
    let (s0, s1) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
    let w = s1 - s0;
    let rows = w + sn.supernode(s).pattern().len();
    let base = sn.col_ptr_for_val()[s];
    let li = if i < s1 { i - s0 } else { local[i] as usize };
    let jl = j - s0;
    let l = base + jl * rows + li;
    if i == j {
        return (l as u32, u32::MAX, false);
    }
    if i < s1 {
        // Both in the diagonal block: `U`'s entry is its transpose in `L`'s panel.
        ((l) as u32, (base + (i - s0) * rows + jl) as u32, true)
    } else {
        (l as u32, l as u32, false)
    }
}

impl Structure {
    /// The structure for the permuted lower triangle `lower` (compressed columns, rows in any
    /// order within a column) and faer's supernodal analysis of it.
    pub(super) fn new(cholesky: SymbolicCholesky<usize>, col_ptr: &[usize], rows: &[usize]) -> Result<Self, String> {
        let sn = supernodal(&cholesky)?;
        let n = sn.nrows();
        let ns = sn.n_supernodes();
        // Value offsets are kept as u32 (`u32::MAX` marks the diagonal's missing transpose).
        if sn.len_val() >= u32::MAX as usize {
            return Err(format!("{} factor values: more than u32 offsets address", sn.len_val()));
        }
        let schedule = Schedule::new(sn)?;
        let of = &schedule.of;
        // Local row of each pattern row within its supernode, filled per supernode.
        let mut local = vec![u32::MAX; n];
        let (mut l_at, mut u_at, mut u_in_l) = (vec![0; rows.len()], vec![0; rows.len()], vec![false; rows.len()]);
        for s in 0..ns {
            let (s0, s1) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
            let w = s1 - s0;
            mark_local(&mut local, w, sn.supernode(s).pattern());
            for j in s0..s1 {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    let i = rows[k];
                    if i < j || (i >= s1 && local[i] == u32::MAX) {
                        return Err(format!("entry ({i}, {j}) is outside the factor's structure"));
                    }
                    (l_at[k], u_at[k], u_in_l[k]) = place(sn, of, &local, i, j);
                }
            }
            clear_local(&mut local, sn.supernode(s).pattern());
        }
        Ok(Self { cholesky, schedule, l_at, u_at, u_in_l })
    }

    /// The supernodes (checked to be supernodal when built).
    pub(super) fn sn(&self) -> &SymbolicSupernodalCholesky<usize> {
        supernodal(&self.cholesky).expect("checked in Structure::new")
    }
}

/// The factors' values: `l` holds each supernode's panel (the diagonal block's `L` and `U`,
/// and `L` below it), `u` the panel of `U^T` below the diagonal block (its top unused).
#[derive(Default)]
pub(super) struct Numeric {
    pub(super) l: Vec<f64>,
    pub(super) u: Vec<f64>,
    /// Largest assembled entry of each column's diagonal block and lower part (not of its
    /// upper part), for the pivot test.
    scale: Vec<f64>,
    work: Vec<f64>,
}

/// Factorises: `lower[k]` and `upper[k]` are the values of entry `k` of the permuted lower
/// triangle and of its transpose. Returns the first (permuted) column whose pivot vanished.
pub(super) fn factorize(st: &Structure, lower: &[f64], upper: &[f64], num: &mut Numeric) -> Result<(), usize> {
    let sn = st.sn();
    let n = sn.nrows();
    let len = sn.len_val();
    num.l.clear();
    num.l.resize(len, 0.0);
    num.u.clear();
    num.u.resize(len, 0.0);
    num.scale.clear();
    num.scale.resize(n, 0.0);
    num.work.resize(st.schedule.largest_update.max(1), 0.0);
    for k in 0..lower.len() {
        num.l[st.l_at[k] as usize] += lower[k];
        if st.u_at[k] != u32::MAX {
            let target = if st.u_in_l[k] { &mut num.l } else { &mut num.u };
            target[st.u_at[k] as usize] += upper[k];
        }
    }
    let mut local = vec![u32::MAX; n];
    for s in 0..sn.n_supernodes() {
        let (s0, s1) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
        let w = s1 - s0;
        let pattern = sn.supernode(s).pattern();
        let rows = w + pattern.len();
        mark_local(&mut local, w, pattern);
        let at = sn.col_ptr_for_val()[s];
        let map = |r: usize| if r < s1 { r - s0 } else { local[r] as usize };
        // The assembled column scales, before the updates.
        for j in 0..w {
            let col = &num.l[at + j * rows..at + (j + 1) * rows];
            num.scale[s0 + j] = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        }
        for &d in st.schedule.updates(s) {
            update(sn, d as usize, s, &map, &mut num.l, &mut num.u, &mut num.work);
        }
        let panel = MatMut::from_column_major_slice_mut(&mut num.l[at..at + rows * w], rows, w);
        let (mut top, mut bot) = panel.split_at_row_mut(w);
        lu_in_place(top.rb_mut(), &num.scale[s0..s1]).map_err(|k| s0 + k)?;
        // L21 = A21 U11^-1, by U11^T X^T = A21^T.
        solve_lower_triangular_in_place(top.rb().transpose(), bot.rb_mut().transpose_mut(), Par::Seq);
        // U12 = L11^-1 A12, kept transposed below the diagonal block of `u`.
        let upanel = MatMut::from_column_major_slice_mut(&mut num.u[at..at + rows * w], rows, w);
        let (_, ubot) = upanel.split_at_row_mut(w);
        solve_unit_lower_triangular_in_place(top.rb(), ubot.transpose_mut(), Par::Seq);
        clear_local(&mut local, pattern);
    }
    Ok(())
}

/// Subtracts descendant `d`'s contribution from supernode `s`'s panels: `L_d U_d` over the rows
/// of `d`'s pattern from `s`'s first column on and the columns of `s`.
fn update(
    sn: &SymbolicSupernodalCholesky<usize>,
    d: usize,
    s: usize,
    map: &impl Fn(usize) -> usize,
    l: &mut [f64],
    u: &mut [f64],
    work: &mut [f64],
) {
    let Overlap { s0, s1: _, rows_s, at_s, wd, rows_d, at_d, a, b } = Overlap::new(sn, d, s);
    let pattern = sn.supernode(d).pattern();
    let (mid, all) = (b - a, pattern.len() - a);
    // `d` comes before `s`, and so do its values.
    let (l_head, l_s) = l.split_at_mut(at_s);
    let (u_head, u_s) = u.split_at_mut(at_s);
    let ld = MatRef::from_column_major_slice(&l_head[at_d..at_d + rows_d * wd], rows_d, wd);
    let ud = MatRef::from_column_major_slice(&u_head[at_d..at_d + rows_d * wd], rows_d, wd);
    let (ld_rest, ud_rest) = (ld.subrows(wd + a, all), ud.subrows(wd + a, all));
    let (ld_mid, ud_mid) = (ld_rest.subrows(0, mid), ud_rest.subrows(0, mid));
    // L part: rows a.. of the pattern (the diagonal block of s, then below), columns of s.
    {
        let mut t = MatMut::from_column_major_slice_mut(&mut work[..all * mid], all, mid);
        matmul(t.rb_mut(), Accum::Replace, ld_rest, ud_mid.transpose(), 1.0, Par::Seq);
        for (jj, &cj) in pattern[a..b].iter().enumerate() {
            let col = (cj - s0) * rows_s;
            for (ii, &ri) in pattern[a..].iter().enumerate() {
                l_s[col + map(ri)] -= t[(ii, jj)];
            }
        }
    }
    // U part: rows below s's columns (pattern b..), transposed.
    let below = all - mid;
    if below > 0 && mid > 0 {
        let mut t = MatMut::from_column_major_slice_mut(&mut work[..below * mid], below, mid);
        matmul(t.rb_mut(), Accum::Replace, ud_rest.subrows(mid, below), ld_mid.transpose(), 1.0, Par::Seq);
        for (jj, &cj) in pattern[a..b].iter().enumerate() {
            let col = (cj - s0) * rows_s;
            for (ii, &ri) in pattern[b..].iter().enumerate() {
                u_s[col + map(ri)] -= t[(ii, jj)];
            }
        }
    }
}

/// Dense LU without pivoting, in place (unit lower `L` below the diagonal, `U` on and above),
/// blocked: halves recursively, the off-diagonal blocks by triangular solves and the trailing
/// block by a product. `scale[k]`: the assembled column's largest entry, for the pivot test.
fn lu_in_place(mut a: MatMut<'_, f64>, scale: &[f64]) -> Result<(), usize> {
    let n = a.nrows();
    if n <= 16 {
        for k in 0..n {
            let p = a[(k, k)];
            if !p.is_finite() || p.abs() <= PIVOT_RATIO * scale[k] || p == 0.0 {
                return Err(k);
            }
            let inv = 1.0 / p;
            for i in k + 1..n {
                a[(i, k)] *= inv;
            }
            for j in k + 1..n {
                let akj = a[(k, j)];
                if akj != 0.0 {
                    for i in k + 1..n {
                        let lik = a[(i, k)];
                        a[(i, j)] -= lik * akj;
                    }
                }
            }
        }
        return Ok(());
    }
    let h = n / 2;
    let (mut a11, mut a12, mut a21, mut a22) = a.rb_mut().split_at_mut(h, h);
    lu_in_place(a11.rb_mut(), &scale[..h])?;
    solve_unit_lower_triangular_in_place(a11.rb(), a12.rb_mut(), Par::Seq);
    solve_lower_triangular_in_place(a11.rb().transpose(), a21.rb_mut().transpose_mut(), Par::Seq);
    matmul(a22.rb_mut(), Accum::Add, a21.rb(), a12.rb(), -1.0, Par::Seq);
    lu_in_place(a22, &scale[h..]).map_err(|k| k + h)
}

/// Solves `L U x = b` in place (`b` in the factor's order). Column by column over each
/// panel's slices: a supernode is a few columns wide, where a dense triangular solve's call
/// costs more than its work (measured: the solves took as long as the factorisation).
pub(super) fn solve(st: &Structure, num: &Numeric, x: &mut [f64]) {
    let sn = st.sn();
    let (begin, end, val_at) = (sn.supernode_begin(), sn.supernode_end(), sn.col_ptr_for_val());
    for s in 0..sn.n_supernodes() {
        let (s0, w) = (begin[s], end[s] - begin[s]);
        let pattern = sn.supernode(s).pattern();
        let rows = w + pattern.len();
        let panel = &num.l[val_at[s]..val_at[s] + rows * w];
        for j in 0..w {
            let col = &panel[j * rows..(j + 1) * rows];
            let xj = x[s0 + j];
            if xj == 0.0 {
                continue;
            }
            // Unit lower diagonal block, then the rows below.
            for (i, l) in col[j + 1..w].iter().enumerate() {
                x[s0 + j + 1 + i] -= l * xj;
            }
            for (&r, l) in pattern.iter().zip(&col[w..]) {
                x[r] -= l * xj;
            }
        }
    }
    for s in (0..sn.n_supernodes()).rev() {
        let (s0, w) = (begin[s], end[s] - begin[s]);
        let pattern = sn.supernode(s).pattern();
        let rows = w + pattern.len();
        let (lpanel, upanel) = (&num.l[val_at[s]..val_at[s] + rows * w], &num.u[val_at[s]..val_at[s] + rows * w]);
        for j in 0..w {
            let ucol = &upanel[j * rows + w..(j + 1) * rows];
            let acc: f64 = pattern.iter().zip(ucol).map(|(&r, u)| u * x[r]).sum();
            x[s0 + j] -= acc;
        }
        // Upper diagonal block, by columns from the last.
        for j in (0..w).rev() {
            let col = &lpanel[j * rows..j * rows + w];
            let xj = x[s0 + j] / col[j];
            x[s0 + j] = xj;
            for (i, u) in col[..j].iter().enumerate() {
                x[s0 + i] -= u * xj;
            }
        }
    }
}
