//! Gaussian elimination with partial pivoting for banded systems.
//!
//! Written by hand because the tube's Newton systems are tiny (2 m + 1 unknowns, bandwidth 2 on
//! each side): a dense LU costs O(n^3), a general sparse LU's analysis more than the solve;
//! banded elimination is O(n kl (kl + ku)).

/// A square matrix with `kl` sub- and `ku` super-diagonals, stored densely by rows (simple and
/// small enough for the tube), with pivoting fill up to `kl + ku` super-diagonals.
pub struct Banded {
    n: usize,
    kl: usize,
    ku: usize,
    a: Vec<f64>,
}

impl Banded {
    /// A zero matrix.
    pub fn new(n: usize, kl: usize, ku: usize) -> Self {
        Self { n, kl, ku, a: vec![0.0; n * n] }
    }

    /// Sets entry (i, j), which must lie within the band.
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j + self.kl >= i && j <= i + self.ku, "({i}, {j}) outside the band");
        self.a[i * self.n + j] = v;
    }

    /// Solves `A x = b` in place (A is destroyed). Fails on a zero pivot.
    pub fn solve(&mut self, b: &mut [f64]) -> Result<(), String> {
        let (n, kl) = (self.n, self.kl);
        let upper = self.kl + self.ku;
        for k in 0..n {
            let last = (k + kl).min(n - 1);
            let p =
                (k..=last).max_by(|&x, &y| self.a[x * n + k].abs().total_cmp(&self.a[y * n + k].abs())).unwrap_or(k);
            let piv = self.a[p * n + k];
            if piv == 0.0 || !piv.is_finite() {
                return Err(format!("singular system (pivot {piv} in column {k})"));
            }
            let end = (k + upper).min(n - 1);
            if p != k {
                for j in k..=end {
                    self.a.swap(k * n + j, p * n + j);
                }
                b.swap(k, p);
            }
            for i in k + 1..=last {
                let f = self.a[i * n + k] / self.a[k * n + k];
                if f != 0.0 {
                    for j in k..=end {
                        self.a[i * n + j] -= f * self.a[k * n + j];
                    }
                    b[i] -= f * b[k];
                }
            }
        }
        for i in (0..n).rev() {
            let end = (i + upper).min(n - 1);
            let row = &self.a[i * n + i + 1..=i * n + end];
            let s = b[i] - row.iter().zip(&b[i + 1..=end]).map(|(a, x)| a * x).sum::<f64>();
            b[i] = s / self.a[i * n + i];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)] // the dense reference is indexed like the matrix
    fn solves_a_system_that_needs_pivoting() {
        // Tridiagonal-ish with a zero on the diagonal.
        let n = 6;
        let mut m = Banded::new(n, 2, 2);
        let mut dense = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in i.saturating_sub(2)..(i + 3).min(n) {
                let v = if i == j { if i % 2 == 1 { 0.0 } else { 4.0 } } else { 1.0 + (i + 2 * j) as f64 * 0.1 };
                m.set(i, j, v);
                dense[i][j] = v;
            }
        }
        let x: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let mut b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[i][j] * x[j]).sum()).collect();
        m.solve(&mut b).unwrap();
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12, "{b:?}");
        }
    }
}
