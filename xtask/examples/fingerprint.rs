//! A tessellation's fingerprint: a hash of every live finite cell's vertices (the caller's
//! point ids, in slot order) and neighbours, for checking that a change keeps the same cells in
//! the same slots. `cargo run --release -p xtask --example fingerprint D N JITTER` (a negative
//! jitter: uniform random points; 0: an exact lattice). The hash is `std`'s default hasher, so
//! compare fingerprints made by one toolchain.
use pfem_core::delaunay::Delaunay;
use pfem_core::math::{D2, D3, Dim};
use pfem_core::point_sets::{lattice, uniform};
use std::hash::{Hash, Hasher};

fn fingerprint<D: Dim>(n: usize, jitter: f64) -> (usize, u64) {
    let p = if jitter < 0.0 { uniform::<D>(n, 1) } else { lattice::<D>(n, jitter, 1) };
    let t = Delaunay::<D>::new(&p).unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for c in (0..t.cell_capacity() as u32).filter(|&c| t.is_finite_cell(c)) {
        t.cell(c).hash(&mut h);
        (0..D::V).for_each(|i| t.neighbor(c, i).hash(&mut h));
    }
    (t.simplex_count(), h.finish())
}

fn main() {
    let arg = |k: usize| std::env::args().nth(k);
    let d: usize = arg(1).map_or(3, |s| s.parse().expect("dimension 2 or 3"));
    let n: usize = arg(2).map_or(100_000, |s| s.parse().expect("a point count"));
    let jitter: f64 = arg(3).map_or(0.25, |s| s.parse().expect("a jitter in spacings"));
    let (cells, hash) = if d == 2 { fingerprint::<D2>(n, jitter) } else { fingerprint::<D3>(n, jitter) };
    println!("{cells} cells, fingerprint {hash:016x}");
}
