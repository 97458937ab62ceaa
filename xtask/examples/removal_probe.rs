use pfem_core::delaunay::Delaunay;
use pfem_core::math::{D2, D3};
use pfem_core::point_sets::lattice;
use std::time::Instant;
fn main() {
    let d: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(3);
    let k: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(2000);
    if d == 3 {
        let p = lattice::<D3>(std::env::args().nth(3).map(|s| s.parse().unwrap()).unwrap_or(100_000), 0.25, 1);
        let mut t = Delaunay::<D3>::new(&p).unwrap();
        let t0 = Instant::now();
        let mut full = 0;
        for v in (0..p.len() as u32).step_by(p.len() / k) {
            if t.remove_vertex(v).unwrap() {
                full += 1;
            }
        }
        println!("3d: {:.1} us per removal, full rebuilds {full}", t0.elapsed().as_secs_f64() / k as f64 * 1e6);
    } else {
        let p = lattice::<D2>(100_000, 0.25, 1);
        let mut t = Delaunay::<D2>::new(&p).unwrap();
        let t0 = Instant::now();
        for v in (0..p.len() as u32).step_by(p.len() / k) {
            t.remove_vertex(v).unwrap();
        }
        println!("2d: {:.1} us per removal", t0.elapsed().as_secs_f64() / k as f64 * 1e6);
    }
}
