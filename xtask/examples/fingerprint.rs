//! A tessellation's fingerprint: a hash of every live finite cell's vertices (the caller's
//! point ids, in slot order) and neighbours, for checking that a change keeps the same cells in
//! the same slots. `cargo run --release -p xtask --example fingerprint D N JITTER` (a negative
//! jitter: uniform random points; 0: an exact lattice) fingerprints a build;
//! `... fingerprint D N JITTER STEP_JITTER STEP_SHEAR [noframe]` the same build (in a frame,
//! as the remesher's, unless `noframe`) after two repairs, each after a PFEM step of that
//! jitter and shear in spacings (the repairs' reports are printed too). The hash is `std`'s
//! default hasher, so compare fingerprints made by one toolchain.
use pfem_core::delaunay::{Delaunay, Options};
use pfem_core::math::{D2, D3, Dim};
use pfem_core::point_sets::{lattice, pfem_step, spacing, uniform};
use std::hash::{Hash, Hasher};

/// The step of the repairs: jitter and shear in spacings, and whether there is a frame.
type Step = Option<(f64, f64, bool)>;

fn fingerprint<D: Dim>(n: usize, jitter: f64, step: Step) -> (usize, u64) {
    let p = if jitter < 0.0 { uniform::<D>(n, 1) } else { lattice::<D>(n, jitter, 1) };
    let t = match step {
        None => Delaunay::<D>::new(&p).unwrap(),
        Some((jitter, shear, frame)) => {
            let frame = frame.then_some(2.0);
            let mut t = Delaunay::<D>::with_options(&p, Options { frame, ..Options::default() }).unwrap();
            let h = spacing::<D>(p.len());
            let p1 = pfem_step::<D>(&p, h, jitter, shear, 7);
            let p2 = pfem_step::<D>(&p1, h, jitter, shear, 8);
            for q in [p1, p2] {
                println!("{:?}", t.repair(&q).unwrap());
            }
            t
        }
    };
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
    let step = arg(4).map(|j| {
        let shear = arg(5).map_or(0.3, |s| s.parse().expect("a shear in spacings"));
        (j.parse().expect("a step jitter in spacings"), shear, arg(6).as_deref() != Some("noframe"))
    });
    let (cells, hash) = if d == 2 { fingerprint::<D2>(n, jitter, step) } else { fingerprint::<D3>(n, jitter, step) };
    println!("{cells} cells, fingerprint {hash:016x}");
}
