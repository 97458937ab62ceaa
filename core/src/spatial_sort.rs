//! Spatial sorting for incremental insertion: Hilbert curve order inside BRIO rounds.
//!
//! Inserting points along a space-filling curve keeps consecutive points close, so the walk that
//! locates each new point is a few steps long and the touched memory stays in cache. BRIO
//! (biased randomised insertion order, Amenta, Choi & Rote 2003) groups the points into rounds of
//! doubling size so that each round is a random sample of the next; this bounds the expected
//! cavity sizes on adversarial inputs while keeping the locality of the curve within each round.
//! The "randomness" is a fixed hash of the point index, so the order is deterministic.

use crate::math::Dim;

/// Hilbert index of a point given by `N` coordinates of `bits` bits each (Skilling 2004,
/// "Programming the Hilbert curve"): transpose form, then bit interleaving.
pub fn hilbert_index<const N: usize>(mut x: [u32; N], bits: u32) -> u64 {
    debug_assert!(N as u32 * bits <= 64);
    let m = 1u32 << (bits - 1);
    // Inverse undo excess work.
    let mut q = m;
    while q > 1 {
        let p = q - 1;
        for i in 0..N {
            if x[i] & q != 0 {
                x[0] ^= p;
            } else {
                let t = (x[0] ^ x[i]) & p;
                x[0] ^= t;
                x[i] ^= t;
            }
        }
        q >>= 1;
    }
    // Gray encode.
    for i in 1..N {
        x[i] ^= x[i - 1];
    }
    let mut t = 0;
    q = m;
    while q > 1 {
        if x[N - 1] & q != 0 {
            t ^= q - 1;
        }
        q >>= 1;
    }
    for xi in x.iter_mut() {
        *xi ^= t;
    }
    // Interleave: most significant bit of every axis first.
    let mut key = 0u64;
    for j in (0..bits).rev() {
        for xi in x.iter() {
            key = (key << 1) | ((xi >> j) & 1) as u64;
        }
    }
    key
}

/// A fixed 64-bit mixing function (splitmix64 finaliser), used as deterministic randomness.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Bounding box of points: (min corner, max corner).
pub fn bounding_box<D: Dim>(pts: &[D::Point]) -> (D::Point, D::Point) {
    let mut lo = pts[0];
    let mut hi = pts[0];
    for p in pts {
        for k in 0..D::N {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Hilbert keys of the given points relative to a bounding box.
fn keys<D: Dim>(pts: &[D::Point], ids: &[u32], lo: &D::Point, hi: &D::Point) -> Vec<(u64, u32)> {
    // A cube keeps the curve isotropic.
    let mut ext = 0.0f64;
    for k in 0..D::N {
        ext = ext.max(hi[k] - lo[k]);
    }
    let inv = if ext > 0.0 { 1.0 / ext } else { 1.0 };
    ids.iter()
        .map(|&i| {
            let mut u = pts[i as usize] - *lo;
            for k in 0..D::N {
                u[k] *= inv;
            }
            (D::hilbert_key(&u), i)
        })
        .collect()
}

/// Sorts point ids along the Hilbert curve.
pub fn hilbert_sort<D: Dim>(pts: &[D::Point], ids: &mut [u32]) {
    if ids.len() < 2 {
        return;
    }
    let sub: Vec<D::Point> = ids.iter().map(|&i| pts[i as usize]).collect();
    let (lo, hi) = bounding_box::<D>(&sub);
    let mut k = keys::<D>(pts, ids, &lo, &hi);
    k.sort_unstable();
    for (dst, (_, i)) in ids.iter_mut().zip(k) {
        *dst = i;
    }
}

/// Insertion order for `n` points: BRIO rounds (smallest first), Hilbert-sorted within each
/// round. Rounds smaller than `min_round` are merged into the next one.
pub fn brio_order<D: Dim>(pts: &[D::Point]) -> Vec<u32> {
    const MAX_LEVEL: u32 = 24;
    const MIN_ROUND: usize = 64;
    let n = pts.len();
    if n == 0 {
        return Vec::new();
    }
    let (lo, hi) = bounding_box::<D>(pts);
    // Level of point i: geometric distribution with p = 1/2; higher levels go first.
    let level = |i: usize| (mix64(i as u64).trailing_ones()).min(MAX_LEVEL);
    let mut counts = vec![0usize; MAX_LEVEL as usize + 1];
    for i in 0..n {
        counts[level(i) as usize] += 1;
    }
    // Merge the small top rounds downwards so every round has a useful size.
    let mut round_of_level = vec![0u32; MAX_LEVEL as usize + 1];
    let mut acc = 0usize;
    let mut round = 0u32;
    for l in (0..=MAX_LEVEL as usize).rev() {
        acc += counts[l];
        round_of_level[l] = round;
        if acc >= MIN_ROUND {
            round += 1;
            acc = 0;
        }
    }
    let all: Vec<u32> = (0..n as u32).collect();
    let mut k = keys::<D>(pts, &all, &lo, &hi);
    // Sort by (round, hilbert key): put the round in the top bits of a u128-free composite.
    let mut composite: Vec<(u32, u64, u32)> =
        k.drain(..).map(|(key, i)| (round_of_level[level(i as usize) as usize], key, i)).collect();
    composite.sort_unstable();
    composite.into_iter().map(|(_, _, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};

    #[test]
    fn hilbert_index_is_a_bijection_on_a_small_grid_and_continuous() {
        // 2D, 3 bits: 64 cells, indices are a permutation and consecutive cells are adjacent.
        let mut seen = vec![None; 64];
        for x in 0..8u32 {
            for y in 0..8u32 {
                let h = hilbert_index([x, y], 3) as usize;
                assert!(seen[h].is_none());
                seen[h] = Some((x as i32, y as i32));
            }
        }
        for w in seen.windows(2) {
            let (a, b) = (w[0].unwrap(), w[1].unwrap());
            assert_eq!((a.0 - b.0).abs() + (a.1 - b.1).abs(), 1);
        }
        let mut seen3 = vec![None; 512];
        for x in 0..8u32 {
            for y in 0..8u32 {
                for z in 0..8u32 {
                    let h = hilbert_index([x, y, z], 3) as usize;
                    assert!(seen3[h].is_none());
                    seen3[h] = Some((x as i32, y as i32, z as i32));
                }
            }
        }
        for w in seen3.windows(2) {
            let (a, b) = (w[0].unwrap(), w[1].unwrap());
            assert_eq!((a.0 - b.0).abs() + (a.1 - b.1).abs() + (a.2 - b.2).abs(), 1);
        }
    }

    #[test]
    fn brio_order_is_a_permutation() {
        let pts: Vec<_> = (0..1000).map(|i| D2::point(&[(i % 37) as f64, (i / 37) as f64])).collect();
        let mut o = brio_order::<D2>(&pts);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(i, &v)| i as u32 == v));
        let pts3: Vec<_> =
            (0..500).map(|i| D3::point(&[(i % 7) as f64, (i / 7 % 7) as f64, (i / 49) as f64])).collect();
        assert_eq!(brio_order::<D3>(&pts3).len(), 500);
    }
}
