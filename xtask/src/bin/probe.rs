use pfem_core::delaunay::Delaunay;
use pfem_core::math::{D2, D3, Dim};
use pfem_core::point_sets::*;
use std::time::Instant;

fn stats<D: Dim>(name: &str, pts: Vec<D::Point>) {
    let t0 = Instant::now();
    let mut t = Delaunay::<D>::new(&pts).unwrap();
    let build = t0.elapsed().as_secs_f64();
    let h = spacing::<D>(pts.len());
    let p1 = pfem_step::<D>(&pts, h, 0.1, 0.3, 99);
    let t1 = Instant::now();
    let r = t.repair(&p1).unwrap();
    let rep = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let _f = Delaunay::<D>::new(&p1).unwrap();
    let b2 = t2.elapsed().as_secs_f64();
    println!(
        "{name}: n={} build={build:.3}s ({:.2} Mpts/s) rebuild={b2:.3} repair={rep:.3}s ratio={:.2} {r:?}",
        pts.len(),
        pts.len() as f64 / build / 1e6,
        b2 / rep
    );
}

fn main() {
    let n: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(100_000);
    stats::<D2>("2d random", uniform::<D2>(n, 1));
    stats::<D2>("2d jlattice", lattice::<D2>(n, 0.25, 1));
    stats::<D3>("3d random", uniform::<D3>(n, 1));
    stats::<D3>("3d jlattice", lattice::<D3>(n, 0.25, 1));
    let pts = lattice::<D2>(n, 0.25, 1);
    let dp: Vec<delaunator::Point> = pts.iter().map(|p| delaunator::Point { x: p.x, y: p.y }).collect();
    let t0 = Instant::now();
    let tri = delaunator::triangulate(&dp);
    println!("delaunator jlattice: {:.3}s tris={}", t0.elapsed().as_secs_f64(), tri.len());
}
