use pfem_core::delaunay::Delaunay;
use pfem_core::math::{D2, D3};
use pfem_core::point_sets::{lattice, uniform};
use std::time::Instant;
fn main() {
    let d: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(2);
    let n: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(1_000_000);
    // Jitter in spacings (0: an exact lattice, co-circular or co-spherical everywhere; negative:
    // uniform random points).
    let jitter: f64 = std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(0.25);
    if d == 2 {
        let p = if jitter < 0.0 { uniform::<D2>(n, 1) } else { lattice::<D2>(n, jitter, 1) };
        let t0 = Instant::now();
        let t = Delaunay::<D2>::new(&p).unwrap();
        // Timed before the count of simplices, a pass over every cell.
        let secs = t0.elapsed().as_secs_f64();
        println!("{} {secs:.3} {:?}", t.simplex_count(), t.counters());
    } else {
        let p = if jitter < 0.0 { uniform::<D3>(n, 1) } else { lattice::<D3>(n, jitter, 1) };
        let t0 = Instant::now();
        let t = Delaunay::<D3>::new(&p).unwrap();
        // Timed before the count of simplices, a pass over every cell.
        let secs = t0.elapsed().as_secs_f64();
        println!("{} {secs:.3} {:?}", t.simplex_count(), t.counters());
    }
}
