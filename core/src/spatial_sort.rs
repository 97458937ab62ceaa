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
    // Inverse undo excess work (branch-free: the bit tested is random, a branch mispredicts).
    let mut q = m;
    while q > 1 {
        let p = q - 1;
        for i in 0..N {
            let set = 0u32.wrapping_sub((x[i] & q != 0) as u32);
            let t = (x[0] ^ x[i]) & p & !set;
            x[0] ^= (p & set) | t;
            x[i] ^= t;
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
    // Interleave: most significant bit of every axis first (axis 0 leads within a level).
    let mut key = 0u64;
    for (i, &xi) in x.iter().enumerate() {
        key |= spread::<N>(xi) << (N - 1 - i);
    }
    key
}

/// Spreads the low bits of `v` so that bit `j` lands at bit `N * j` (N = 2 or 3; at most 32 or
/// 21 input bits), by the usual mask-and-shift steps.
#[inline(always)]
fn spread<const N: usize>(v: u32) -> u64 {
    let mut x = v as u64;
    if N == 2 {
        x = (x | (x << 16)) & 0x0000_FFFF_0000_FFFF;
        x = (x | (x << 8)) & 0x00FF_00FF_00FF_00FF;
        x = (x | (x << 4)) & 0x0F0F_0F0F_0F0F_0F0F;
        x = (x | (x << 2)) & 0x3333_3333_3333_3333;
        x = (x | (x << 1)) & 0x5555_5555_5555_5555;
    } else {
        x &= 0x1F_FFFF;
        x = (x | (x << 32)) & 0x001F_0000_0000_FFFF;
        x = (x | (x << 16)) & 0x001F_0000_FF00_00FF;
        x = (x | (x << 8)) & 0x100F_00F0_0F00_F00F;
        x = (x | (x << 4)) & 0x10C3_0C30_C30C_30C3;
        x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    }
    x
}

/// Hilbert index in 2D (the classic quadrant-rotation form, branch-free): about three times
/// cheaper than the general [`hilbert_index`] for the same curve family.
pub fn hilbert_index_2d(mut x: u32, mut y: u32, bits: u32) -> u64 {
    let mut d = 0u64;
    for level in (0..bits).rev() {
        let rx = (x >> level) & 1;
        let ry = (y >> level) & 1;
        d = (d << 2) | ((3 * rx) ^ ry) as u64;
        // Rotate the lower bits: flip both when (rx, ry) = (1, 0), swap when ry = 0.
        let flip = 0u32.wrapping_sub(rx & (ry ^ 1));
        x ^= flip;
        y ^= flip;
        let t = (x ^ y) & 0u32.wrapping_sub(ry ^ 1);
        x ^= t;
        y ^= t;
    }
    d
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
/// round. Rounds smaller than `MIN_ROUND` are merged into the next one.
pub fn brio_order<D: Dim>(pts: &[D::Point]) -> Vec<u32> {
    const MAX_LEVEL: u32 = 24;
    const MIN_ROUND: usize = 64;
    let n = pts.len();
    if n <= MIN_ROUND {
        // Small sets (local re-tessellations): the given order, no sorting overhead.
        return (0..n as u32).collect();
    }
    let (lo, hi) = bounding_box::<D>(pts);
    // Level of point i: geometric distribution with p = 1/2; higher levels go first.
    let level = |i: usize| (mix64(i as u64).trailing_ones()).min(MAX_LEVEL);
    let mut counts = [0usize; MAX_LEVEL as usize + 1];
    for i in 0..n {
        counts[level(i) as usize] += 1;
    }
    // Merge the small top rounds downwards so every round has a useful size.
    let mut round_of_level = [0u64; MAX_LEVEL as usize + 1];
    let (mut acc, mut round) = (0usize, 0u64);
    for l in (0..=MAX_LEVEL as usize).rev() {
        acc += counts[l];
        round_of_level[l] = round;
        if acc >= MIN_ROUND {
            round += 1;
            acc = 0;
        }
    }
    // Composite key: round above the Hilbert key (at most 30 bits).
    let all: Vec<u32> = (0..n as u32).collect();
    let mut k = keys::<D>(pts, &all, &lo, &hi);
    for (key, i) in k.iter_mut() {
        *key |= round_of_level[level(*i as usize) as usize] << 30;
    }
    radix_sort(&mut k);
    k.into_iter().map(|(_, i)| i).collect()
}

/// LSD radix sort of (key, payload) pairs by key, 11 bits per pass; skips passes whose digit is
/// the same for every key. Stable, so equal keys keep their order.
fn radix_sort(v: &mut Vec<(u64, u32)>) {
    if v.len() < 4096 {
        v.sort_by_key(|e| e.0);
        return;
    }
    const BITS: u32 = 12;
    const BUCKETS: usize = 1 << BITS;
    let max = v.iter().fold(0u64, |m, &(k, _)| m | k);
    let passes = (64 - max.leading_zeros()).div_ceil(BITS);
    let mut tmp = vec![(0u64, 0u32); v.len()];
    for pass in 0..passes {
        let shift = pass * BITS;
        let mut count = vec![0usize; BUCKETS + 1];
        for &(k, _) in v.iter() {
            count[((k >> shift) as usize & (BUCKETS - 1)) + 1] += 1;
        }
        if count.contains(&v.len()) {
            continue;
        }
        for b in 0..BUCKETS {
            count[b + 1] += count[b];
        }
        for &e in v.iter() {
            let b = (e.0 >> shift) as usize & (BUCKETS - 1);
            tmp[count[b]] = e;
            count[b] += 1;
        }
        std::mem::swap(v, &mut tmp);
    }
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
        let mut seen2 = vec![None; 1024];
        for x in 0..32u32 {
            for y in 0..32u32 {
                let h = hilbert_index_2d(x, y, 5) as usize;
                assert!(seen2[h].is_none());
                seen2[h] = Some((x as i32, y as i32));
            }
        }
        for w in seen2.windows(2) {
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
    fn spreading_matches_a_bit_loop() {
        for v in [0u32, 1, 2, 3, 0x1234, 0xFFFF, 0x1F_FFFF, 0xABCDE] {
            let slow2: u64 = (0..16).map(|j| (((v >> j) & 1) as u64) << (2 * j)).sum();
            assert_eq!(spread::<2>(v & 0xFFFF), slow2);
            let slow3: u64 = (0..21).map(|j| (((v >> j) & 1) as u64) << (3 * j)).sum();
            assert_eq!(spread::<3>(v & 0x1F_FFFF), slow3);
        }
    }

    #[test]
    fn radix_sort_sorts() {
        let mut v: Vec<(u64, u32)> = (0..5000u32).map(|i| (mix64(i as u64) >> (i % 40), i)).collect();
        let mut w = v.clone();
        radix_sort(&mut v);
        w.sort_by_key(|e| e.0);
        assert_eq!(v.iter().map(|e| e.0).collect::<Vec<_>>(), w.iter().map(|e| e.0).collect::<Vec<_>>());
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
