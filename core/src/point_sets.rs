//! Deterministic point clouds for tests and benchmarks: uniform random, exact lattices (the
//! initial particle fill of most scenes, co-circular everywhere) and jittered lattices, plus the
//! "typical PFEM step" motion used to benchmark tessellation repair.

use crate::math::Dim;
use crate::spatial_sort::mix64;

/// A small deterministic generator (splitmix64), so tests and benchmarks need no RNG crate and
/// give the same points on every machine.
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(1);
        mix64(self.0)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform in [-1, 1).
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.uniform() - 1.0
    }
}

/// `n` points uniform in the unit square or cube.
pub fn uniform<D: Dim>(n: usize, seed: u64) -> Vec<D::Point> {
    let mut r = SplitMix::new(seed);
    (0..n)
        .map(|_| {
            let c: Vec<f64> = (0..D::N).map(|_| r.uniform()).collect();
            D::point(&c)
        })
        .collect()
}

/// A lattice of about `n` points with spacing `h = 1 / side` filling the unit square or cube,
/// each coordinate moved by up to `jitter * h` (0 gives the exact lattice).
pub fn lattice<D: Dim>(n: usize, jitter: f64, seed: u64) -> Vec<D::Point> {
    let side = (n as f64).powf(1.0 / D::N as f64).round().max(2.0) as usize;
    let h = 1.0 / side as f64;
    let total = side.pow(D::N as u32);
    let mut r = SplitMix::new(seed);
    (0..total)
        .map(|k| {
            let mut c = [0.0; 3];
            let mut rem = k;
            for ci in c.iter_mut().take(D::N) {
                *ci = (rem % side) as f64 * h + jitter * h * r.symmetric();
                rem /= side;
            }
            D::point(&c[..D::N])
        })
        .collect()
}

/// Typical spacing of a set of `n` points in the unit square or cube.
pub fn spacing<D: Dim>(n: usize) -> f64 {
    (1.0 / n as f64).powf(1.0 / D::N as f64)
}

/// The motion of a typical PFEM step: a random jitter of `jitter * h` per coordinate plus a
/// smooth shear whose largest displacement is `shear * h`.
pub fn pfem_step<D: Dim>(pts: &[D::Point], h: f64, jitter: f64, shear: f64, seed: u64) -> Vec<D::Point> {
    let mut r = SplitMix::new(seed);
    pts.iter()
        .map(|p| {
            let mut q = *p;
            // Shear along x varying smoothly with y.
            q[0] += shear * h * (std::f64::consts::PI * p[1]).sin();
            for k in 0..D::N {
                q[k] += jitter * h * r.symmetric();
            }
            q
        })
        .collect()
}
