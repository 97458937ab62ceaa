//! A thin QR factorisation `V = Q R` of a tall matrix whose columns arrive one at a time at the
//! front and leave from anywhere: the least-squares core of IQN-ILS.
//!
//! New columns are orthogonalised by modified Gram–Schmidt with one re-orthogonalisation pass
//! (enough for double precision, Giraud et al. 2005) and the factor is restored to upper
//! triangular form by Givens rotations; removing a column also costs one sweep of rotations.
//! Everything is O(n m) per update for n rows and m columns.

/// Thin QR factor of an n x m matrix.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Qr {
    n: usize,
    /// Columns of Q (orthonormal), each of length n.
    q: Vec<Vec<f64>>,
    /// R stored by rows: `r[i][j]`, m x m, upper triangular.
    r: Vec<Vec<f64>>,
}

impl Qr {
    /// An empty factor for vectors of length `n`.
    pub fn new(n: usize) -> Self {
        Self { n, q: Vec::new(), r: Vec::new() }
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.q.len()
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// The diagonal of R.
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.cols()).map(|i| self.r[i][i]).collect()
    }

    /// Frobenius norm of R (equal to that of V).
    pub fn norm_r(&self) -> f64 {
        self.r.iter().flatten().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// Inserts `v` as the new first column. Rejects it (returns false, nothing changes) when its
    /// part orthogonal to the current columns is below `eps` times its norm.
    pub fn insert_front(&mut self, v: &[f64], eps: f64) -> bool {
        assert_eq!(v.len(), self.n, "column length");
        let m = self.cols();
        let norm_v = norm(v);
        if norm_v == 0.0 || !norm_v.is_finite() {
            return false;
        }
        let mut w = vec![0.0; m];
        let mut u = v.to_vec();
        for _pass in 0..2 {
            for (j, qj) in self.q.iter().enumerate() {
                let c = dot(qj, &u);
                w[j] += c;
                axpy(-c, qj, &mut u);
            }
        }
        let rho = norm(&u);
        if rho <= eps * norm_v {
            return false;
        }
        u.iter_mut().for_each(|x| *x /= rho);
        // R'' = [[w, R], [rho, 0]] with Q'' = [Q, u]; rotate the first column up.
        let mut r2 = vec![vec![0.0; m + 1]; m + 1];
        for i in 0..m {
            r2[i][0] = w[i];
            r2[i][1..(m + 1)].copy_from_slice(&self.r[i][..m]);
        }
        r2[m][0] = rho;
        let mut q2 = std::mem::take(&mut self.q);
        q2.push(u);
        for i in (1..=m).rev() {
            let (a, b) = (r2[i - 1][0], r2[i][0]);
            let (c, s) = givens(a, b);
            rotate_rows(&mut r2, i - 1, i, c, s);
            rotate_cols(&mut q2, i - 1, i, c, s);
            r2[i][0] = 0.0;
        }
        self.q = q2;
        self.r = r2;
        true
    }

    /// Appends `v` as the new last column (no rotations needed). Rejects it like
    /// [`insert_front`](Self::insert_front).
    pub fn push_back(&mut self, v: &[f64], eps: f64) -> bool {
        assert_eq!(v.len(), self.n, "column length");
        let m = self.cols();
        let norm_v = norm(v);
        if norm_v == 0.0 || !norm_v.is_finite() {
            return false;
        }
        let mut w = vec![0.0; m];
        let mut u = v.to_vec();
        for _pass in 0..2 {
            for (j, qj) in self.q.iter().enumerate() {
                let c = dot(qj, &u);
                w[j] += c;
                axpy(-c, qj, &mut u);
            }
        }
        let rho = norm(&u);
        if rho <= eps * norm_v {
            return false;
        }
        u.iter_mut().for_each(|x| *x /= rho);
        for (i, row) in self.r.iter_mut().enumerate() {
            row.push(w[i]);
        }
        let mut last = vec![0.0; m + 1];
        last[m] = rho;
        self.r.push(last);
        self.q.push(u);
        true
    }

    /// Removes column `k`.
    pub fn remove(&mut self, k: usize) {
        let m = self.cols();
        assert!(k < m, "column {k} of {m}");
        for row in self.r.iter_mut() {
            row.remove(k);
        }
        // Rows k+1.. now have one entry below the diagonal: rotate it away.
        for i in k + 1..m {
            let (a, b) = (self.r[i - 1][i - 1], self.r[i][i - 1]);
            let (c, s) = givens(a, b);
            rotate_rows(&mut self.r, i - 1, i, c, s);
            rotate_cols(&mut self.q, i - 1, i, c, s);
            self.r[i][i - 1] = 0.0;
        }
        self.r.pop();
        self.q.pop();
    }

    /// Least-squares solution of `min |V a - b|`: `a = R^-1 Q^T b`.
    pub fn solve(&self, b: &[f64]) -> Vec<f64> {
        let m = self.cols();
        let mut a: Vec<f64> = self.q.iter().map(|qj| dot(qj, b)).collect();
        for i in (0..m).rev() {
            let s = a[i] - self.r[i][i + 1..m].iter().zip(&a[i + 1..m]).map(|(r, x)| r * x).sum::<f64>();
            a[i] = s / self.r[i][i];
        }
        a
    }

    /// `V` rebuilt from the factor (for tests).
    pub fn matrix(&self) -> Vec<Vec<f64>> {
        let m = self.cols();
        (0..m)
            .map(|j| {
                let mut col = vec![0.0; self.n];
                for i in 0..=j {
                    axpy(self.r[i][j], &self.q[i], &mut col);
                }
                col
            })
            .collect()
    }
}

fn givens(a: f64, b: f64) -> (f64, f64) {
    if b == 0.0 {
        return (1.0, 0.0);
    }
    let h = a.hypot(b);
    (a / h, b / h)
}

/// Rows i, j of `r` <- G [row i; row j] with G = [[c, s], [-s, c]].
fn rotate_rows(r: &mut [Vec<f64>], i: usize, j: usize, c: f64, s: f64) {
    for k in 0..r[i].len() {
        let (x, y) = (r[i][k], r[j][k]);
        r[i][k] = c * x + s * y;
        r[j][k] = -s * x + c * y;
    }
}

/// Columns i, j of `q` <- [q_i, q_j] G^T, keeping Q R unchanged.
fn rotate_cols(q: &mut [Vec<f64>], i: usize, j: usize, c: f64, s: f64) {
    let (lo, hi) = q.split_at_mut(j);
    for (x, y) in lo[i].iter_mut().zip(hi[0].iter_mut()) {
        let (a, b) = (*x, *y);
        *x = c * a + s * b;
        *y = -s * a + c * b;
    }
}

/// Dot product.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Euclidean norm.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// y += alpha x.
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[Vec<f64>], b: &[Vec<f64>]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-12))
    }

    #[test]
    fn front_insertion_and_removal_keep_v_equal_to_qr() {
        let cols: Vec<Vec<f64>> =
            (0..5).map(|j| (0..8).map(|i| ((i * 7 + j * 3) % 11) as f64 - 5.0 + 0.1 * j as f64).collect()).collect();
        let mut qr = Qr::new(8);
        let mut v: Vec<Vec<f64>> = Vec::new();
        for c in &cols {
            assert!(qr.insert_front(c, 1e-12));
            v.insert(0, c.clone());
            assert!(close(&qr.matrix(), &v));
        }
        // Orthonormal Q.
        for i in 0..qr.cols() {
            for j in 0..qr.cols() {
                let d = dot(&qr.q[i], &qr.q[j]);
                assert!((d - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        let mut back = Qr::new(8);
        for c in cols.iter().rev() {
            assert!(back.push_back(c, 1e-12));
        }
        assert!(close(&back.matrix(), &v), "appending gives the same matrix");
        for k in [4, 1, 0] {
            qr.remove(k);
            v.remove(k);
            assert!(close(&qr.matrix(), &v), "after removing {k}");
            for i in 0..qr.cols() {
                for j in 0..i {
                    assert_eq!(qr.r[i][j], 0.0);
                }
            }
        }
    }

    #[test]
    fn dependent_columns_are_rejected_and_least_squares_is_exact() {
        let mut qr = Qr::new(3);
        assert!(qr.insert_front(&[1.0, 0.0, 0.0], 1e-10));
        assert!(qr.insert_front(&[1.0, 1.0, 0.0], 1e-10));
        assert!(!qr.insert_front(&[2.0, 3.0, 0.0], 1e-10), "in the span: rejected");
        assert_eq!(qr.cols(), 2);
        // V = [[1,1],[1,0],[0,0]] (columns (1,1,0) and (1,0,0)); b in the span.
        let a = qr.solve(&[3.0, 2.0, 0.0]);
        assert!((a[0] - 2.0).abs() < 1e-14 && (a[1] - 1.0).abs() < 1e-14, "{a:?}");
        // Out of the span: the least-squares part.
        let a = qr.solve(&[3.0, 2.0, 5.0]);
        assert!((a[0] - 2.0).abs() < 1e-14 && (a[1] - 1.0).abs() < 1e-14);
    }
}
