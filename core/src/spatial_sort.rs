//! Spatial sorting for incremental insertion: Hilbert curve order inside BRIO rounds.
//!
//! Inserting points along a space-filling curve keeps consecutive points close, so the walk that
//! locates each new point is a few steps long and the touched memory stays in cache. BRIO
//! (biased randomised insertion order, Amenta, Choi & Rote 2003) groups the points into rounds of
//! doubling size so that each round is a random sample of the next; this bounds the expected
//! cavity sizes on adversarial inputs while keeping the locality of the curve within each round.
//! The "randomness" is a fixed hash of the point index, so the order is deterministic.

use crate::math::{Dim, Vector};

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

/// Hilbert index in 2D (the classic quadrant-rotation form), four levels per step through a
/// table: the sort before every fresh tessellation computes one key per point, and the
/// bit-by-bit form ([`hilbert_index_2d_bitwise`], which defines the curve) was a third of it.
pub fn hilbert_index_2d(x: u32, y: u32, bits: u32) -> u64 {
    let mut state = 0usize;
    let mut d = 0u64;
    let mut level = bits;
    // The levels above a multiple of four one at a time, then four per table entry.
    while level % 4 != 0 {
        level -= 1;
        let (digit, next) = hilbert_level(state, (x >> level) & 1, (y >> level) & 1);
        d = (d << 2) | digit as u64;
        state = next;
    }
    while level > 0 {
        level -= 4;
        let e = HILBERT_2D_TABLE[state << 8 | (((x >> level) & 15) << 4 | ((y >> level) & 15)) as usize];
        d = (d << 8) | (e & 0xFF) as u64;
        state = (e >> 8) as usize;
    }
    d
}

/// One level of the 2D curve: in `state` (bit 0: the quadrant's axes are swapped, bit 1: both
/// complemented; the two commute) the cell bits `(bx, by)` give the index digit and the next
/// state.
const fn hilbert_level(state: usize, bx: u32, by: u32) -> (u32, usize) {
    let (mut rx, mut ry) = (bx, by);
    if state & 2 != 0 {
        rx ^= 1;
        ry ^= 1;
    }
    if state & 1 != 0 {
        (rx, ry) = (ry, rx);
    }
    let digit = (3 * rx) ^ ry;
    // The lower levels are swapped when ry = 0, and complemented too when (rx, ry) = (1, 0).
    let next = if ry == 0 { state ^ 1 ^ if rx == 1 { 2 } else { 0 } } else { state };
    (digit, next)
}

/// Four levels of the 2D curve per entry: index `state << 8 | x4 << 4 | y4` (four bits of each
/// coordinate), entry `next_state << 8 | eight index bits`.
static HILBERT_2D_TABLE: [u16; 1024] = {
    let mut t = [0u16; 1024];
    let mut i = 0;
    while i < 1024 {
        let (mut state, x, y) = (i >> 8, (i >> 4) & 15, i & 15);
        let mut d = 0u32;
        let mut k = 4;
        while k > 0 {
            k -= 1;
            let (digit, next) = hilbert_level(state, ((x >> k) & 1) as u32, ((y >> k) & 1) as u32);
            d = (d << 2) | digit;
            state = next;
        }
        t[i] = ((state as u16) << 8) | d as u16;
        i += 1;
    }
    t
};

/// [`hilbert_index_2d`] one level at a time, branch-free: the definition the table is checked
/// against.
pub fn hilbert_index_2d_bitwise(mut x: u32, mut y: u32, bits: u32) -> u64 {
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

/// Bounding box of finite points: (min corner, max corner).
pub fn bounding_box<D: Dim>(pts: &[D::Point]) -> (D::Point, D::Point) {
    debug_assert!(pts.iter().all(|p| p.is_finite()), "bounding box of non-finite points");
    let mut lo = pts[0];
    let mut hi = pts[0];
    // Comparisons rather than `f64::min`/`max`, whose NaN rules made this loop a tenth of the
    // insertion order's cost (callers pass finite points).
    for p in pts {
        for k in 0..D::N {
            if p[k] < lo[k] {
                lo[k] = p[k];
            }
            if p[k] > hi[k] {
                hi[k] = p[k];
            }
        }
    }
    (lo, hi)
}

/// Sorts point ids along the Hilbert curve.
pub fn hilbert_sort<D: Dim>(pts: &[D::Point], ids: &mut [u32]) {
    if ids.len() < 2 {
        return;
    }
    let sub: Vec<D::Point> = ids.iter().map(|&i| pts[i as usize]).collect();
    let (lo, hi) = bounding_box::<D>(&sub);
    let key = key_fn::<D>(&lo, &hi);
    let mut k: Vec<(u64, u32)> = ids.iter().map(|&i| (key(&pts[i as usize]), i)).collect();
    k.sort_unstable();
    for (dst, (_, i)) in ids.iter_mut().zip(k) {
        *dst = i;
    }
}

/// Insertion order for `n` points: BRIO rounds (smallest first), Hilbert-sorted within each
/// round. Rounds smaller than `MIN_ROUND` are merged into the next one. `seed` chooses the
/// rounds' random draw (0: the default order; at most `MIN_ROUND` points make one round, which
/// no seed changes).
pub fn brio_order<D: Dim>(pts: &[D::Point], seed: u64) -> Vec<u32> {
    const MAX_LEVEL: usize = 24;
    const MIN_ROUND: usize = 64;
    let n = pts.len();
    if n <= MIN_ROUND {
        // Small sets (local re-tessellations): the given order, no sorting overhead.
        return (0..n as u32).collect();
    }
    let (lo, hi) = bounding_box::<D>(pts);
    // Level of point i: geometric (see `brio_level`); higher levels go first.
    let salt = order_salt(seed);
    let level: Vec<u8> = (0..n).map(|i| brio_level::<D>(i, salt).min(MAX_LEVEL) as u8).collect();
    let mut counts = [0usize; MAX_LEVEL + 1];
    for &l in &level {
        counts[l as usize] += 1;
    }
    // Merge the small top rounds downwards so every round has a useful size.
    let mut round_of_level = [0usize; MAX_LEVEL + 1];
    let (mut acc, mut round) = (0usize, 0usize);
    for l in (0..=MAX_LEVEL).rev() {
        acc += counts[l];
        round_of_level[l] = round;
        if acc >= MIN_ROUND {
            round += 1;
            acc = 0;
        }
    }
    // The points by round (ascending index within a round), each packed with its Hilbert key
    // above it: the packed words of a round sort into Hilbert order with ties by index, the
    // order of a stable sort by (round, key).
    let mut start = vec![0usize; round + 2];
    for &l in &level {
        start[round_of_level[l as usize] + 1] += 1;
    }
    for r in 0..=round {
        start[r + 1] += start[r];
    }
    let mut next = start.clone();
    let mut packed = vec![0u64; n];
    let key = key_fn::<D>(&lo, &hi);
    for (i, (p, &l)) in pts.iter().zip(&level).enumerate() {
        let r = round_of_level[l as usize];
        let k = key(p);
        debug_assert!(k >> 32 == 0, "Hilbert keys have at most 32 bits");
        packed[next[r]] = (k << 32) | i as u64;
        next[r] += 1;
    }
    let mut tmp = Vec::new();
    for w in start.windows(2) {
        sort_packed(&mut packed[w[0]..w[1]], &mut tmp);
    }
    packed.into_iter().map(|k| k as u32).collect()
}

/// The BRIO level of point `i` in `D` dimensions: in 3D two trailing one bits of its hash per
/// level, so that the last round holds three quarters of the points, the one before it three
/// quarters of the rest, and so on; in 2D one bit, halving rounds. (Amenta, Choi and Rote's
/// rounds halve; any constant ratio keeps their bound.) A quarter makes fewer rounds, so the
/// cells and points of earlier rounds, which each round revisits along its curve, are fewer
/// streams through memory: a 3D build of 1e6 points had 17 % fewer last-level and 20 % fewer
/// first-level cache misses (cachegrind) for 0.5 % more instructions, and took 5-8 % less
/// time; an eighth was no faster. 2D builds gained about 14 % too, but there the insertion
/// order breaks the lattice fills' Delaunay ties (a point on a circle counts as outside), and
/// that changed the scenes' meshes enough to move the 2D symmetric collapse's half run 1.4 %
/// off its full run at one step size, where the test allows 0.75 % (docs/performance.md,
/// 2026-12-24). The 3D tessellation does not depend on the order (its ties are broken by a
/// symbolic perturbation).
fn brio_level<D: Dim>(i: usize, salt: u64) -> usize {
    let bits = if D::N == 3 { 2 } else { 1 };
    (mix64(i as u64 ^ salt).trailing_ones() / bits) as usize
}

/// What the point indices are hashed with for the order's `seed`: nothing for seed 0, so that
/// the default order is the one every build has had.
fn order_salt(seed: u64) -> u64 {
    if seed == 0 { 0 } else { mix64(seed) }
}

/// The Hilbert key of a point in the cube over the box `lo`..`hi` (a cube keeps the curve
/// isotropic).
fn key_fn<D: Dim>(lo: &D::Point, hi: &D::Point) -> impl Fn(&D::Point) -> u64 {
    let mut ext = 0.0f64;
    for k in 0..D::N {
        ext = ext.max(hi[k] - lo[k]);
    }
    let inv = if ext > 0.0 { 1.0 / ext } else { 1.0 };
    let lo = *lo;
    move |p| {
        let mut u = *p - lo;
        for k in 0..D::N {
            u[k] *= inv;
        }
        D::hilbert_key(&u)
    }
}

/// Sorts words whose upper 32 bits are a key and lower ones a payload that ascends in the given
/// order: by LSD radix passes of at most 13 bits over the key bits in use (stable, so ties
/// stay in payload order) or, when short, by sorting the words; either way the words end
/// ascending. `tmp` is scratch space.
fn sort_packed(v: &mut [u64], tmp: &mut Vec<u64>) {
    if v.len() < 4096 {
        v.sort_unstable();
        return;
    }
    let used = 64 - (v.iter().fold(0u64, |m, &k| m | k) >> 32).leading_zeros() as usize;
    if used == 0 {
        return; // every key zero: already in payload order
    }
    // No more buckets than words (a round just above the threshold needs few).
    let most = 13.min(v.len().ilog2() as usize);
    let passes = used.div_ceil(most);
    let bits = used.div_ceil(passes);
    let buckets = 1usize << bits;
    tmp.clear();
    tmp.resize(v.len(), 0);
    let mut count = vec![0usize; buckets + 1];
    let (mut src, mut dst): (&mut [u64], &mut [u64]) = (v, &mut tmp[..]);
    for pass in 0..passes {
        let shift = 32 + pass * bits;
        count.iter_mut().for_each(|c| *c = 0);
        for &k in src.iter() {
            count[((k >> shift) as usize & (buckets - 1)) + 1] += 1;
        }
        for b in 0..buckets {
            count[b + 1] += count[b];
        }
        for &k in src.iter() {
            let b = (k >> shift) as usize & (buckets - 1);
            dst[count[b]] = k;
            count[b] += 1;
        }
        std::mem::swap(&mut src, &mut dst);
    }
    if passes % 2 == 1 {
        // The sorted words are in the scratch space.
        dst.copy_from_slice(src);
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
    fn packed_words_sort_by_key_then_payload() {
        // Key widths giving no pass (all zero), one, two and three radix passes, and lengths
        // on both sides of the comparison-sort threshold; ties keep their payload order.
        for mask in [0u64, 1, 0x1FFF, 0x3FF_FFFF, 0x3FFF_FFFF, 0xFFFF_FFFF] {
            for n in [100usize, 4095, 4097, 70_000] {
                let mut v: Vec<u64> = (0..n as u64).map(|i| ((mix64(i) >> (i % 40)) & mask) << 32 | i).collect();
                let mut w = v.clone();
                sort_packed(&mut v, &mut Vec::new());
                w.sort_unstable();
                assert_eq!(v, w, "mask {mask:#x}, {n} words");
            }
        }
    }

    #[test]
    fn the_2d_hilbert_table_follows_the_bitwise_curve() {
        // Every cell up to 8 bits per axis, then samples (and the far corner) up to 32.
        for bits in 1..=8u32 {
            for x in 0..1u32 << bits {
                for y in 0..1u32 << bits {
                    assert_eq!(hilbert_index_2d(x, y, bits), hilbert_index_2d_bitwise(x, y, bits), "{x} {y} {bits}");
                }
            }
        }
        for bits in 9..=32u32 {
            let mask = if bits == 32 { u64::from(u32::MAX) } else { (1u64 << bits) - 1 };
            for i in 0..2000u64 {
                let r = mix64(i * 31 + bits as u64);
                let (x, y) = ((r & mask) as u32, ((r >> 32) & mask) as u32);
                assert_eq!(hilbert_index_2d(x, y, bits), hilbert_index_2d_bitwise(x, y, bits), "{x} {y} {bits}");
            }
            let m = mask as u32;
            assert_eq!(hilbert_index_2d(m, m, bits), hilbert_index_2d_bitwise(m, m, bits), "corner, {bits}");
        }
    }

    /// The insertion order as it was first written: one stable sort of (round above the
    /// Hilbert key, index) pairs.
    fn brio_order_reference<D: Dim>(pts: &[D::Point]) -> Vec<u32> {
        let n = pts.len();
        if n <= 64 {
            return (0..n as u32).collect();
        }
        let (lo, hi) = bounding_box::<D>(pts);
        // The levels as first written (one or two trailing one bits of the index's hash per
        // level), not through `brio_level`: seed 0 must keep this order.
        let bits = if D::N == 3 { 2 } else { 1 };
        let level = |i: usize| ((mix64(i as u64).trailing_ones() / bits) as usize).min(24);
        let mut counts = [0usize; 25];
        for i in 0..n {
            counts[level(i)] += 1;
        }
        let mut round_of_level = [0u64; 25];
        let (mut acc, mut round) = (0usize, 0u64);
        for l in (0..=24).rev() {
            acc += counts[l];
            round_of_level[l] = round;
            if acc >= 64 {
                round += 1;
                acc = 0;
            }
        }
        let key = key_fn::<D>(&lo, &hi);
        let mut k: Vec<(u64, u32)> =
            (0..n).map(|i| (round_of_level[level(i)] << 32 | key(&pts[i]), i as u32)).collect();
        k.sort_by_key(|e| e.0);
        k.into_iter().map(|(_, i)| i).collect()
    }

    #[test]
    fn the_insertion_order_is_the_stable_sort_by_round_and_key() {
        for n in [65usize, 4095, 4097, 70_000] {
            let p2: Vec<_> = (0..n).map(|i| D2::point(&[(mix64(i as u64) % 1000) as f64, (i % 97) as f64])).collect();
            assert_eq!(brio_order::<D2>(&p2, 0), brio_order_reference::<D2>(&p2), "2D, {n} points");
            if n > 4096 {
                assert_ne!(brio_order::<D2>(&p2, 1), brio_order::<D2>(&p2, 0), "another seed, another order");
            }
            let p3: Vec<_> = (0..n)
                .map(|i| D3::point(&[(i % 31) as f64, (mix64(i as u64) % 50) as f64, (i / 31 % 17) as f64]))
                .collect();
            assert_eq!(brio_order::<D3>(&p3, 0), brio_order_reference::<D3>(&p3), "3D, {n} points");
            // Every point at one place: all keys equal, the order is by round then index.
            let same = vec![D2::point(&[0.5, 0.5]); n];
            assert_eq!(brio_order::<D2>(&same, 0), brio_order_reference::<D2>(&same), "coincident, {n} points");
        }
    }

    #[test]
    fn each_brio_round_holds_three_quarters_of_the_points_left_in_3d_and_half_in_2d() {
        fn shares<D: Dim>() -> Vec<f64> {
            let n = 400_000;
            let mut counts = [0usize; 4];
            for i in 0..n {
                counts[brio_level::<D>(i, 0).min(3)] += 1;
            }
            let mut left = n;
            counts[..3]
                .iter()
                .map(|&c| {
                    let share = c as f64 / left as f64;
                    left -= c;
                    share
                })
                .collect()
        }
        for (share, expected) in
            shares::<D3>().into_iter().map(|s| (s, 0.75)).chain(shares::<D2>().into_iter().map(|s| (s, 0.5)))
        {
            assert!((share - expected).abs() < 0.01, "{share} against {expected}");
        }
    }

    #[test]
    fn brio_order_is_a_permutation() {
        let pts: Vec<_> = (0..1000).map(|i| D2::point(&[(i % 37) as f64, (i / 37) as f64])).collect();
        let mut o = brio_order::<D2>(&pts, 0);
        o.sort_unstable();
        assert!(o.iter().enumerate().all(|(i, &v)| i as u32 == v));
        let pts3: Vec<_> =
            (0..500).map(|i| D3::point(&[(i % 7) as f64, (i / 7 % 7) as f64, (i / 49) as f64])).collect();
        assert_eq!(brio_order::<D3>(&pts3, 0).len(), 500);
    }
}
