use pfem_core::delaunay::{Delaunay, Options};
use pfem_core::math::{D2, D3};
use pfem_core::point_sets::{lattice, pfem_step, spacing, uniform};
use std::time::Instant;
fn main() {
    let d: usize = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(2);
    let n: usize = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(100_000);
    let kind = std::env::args().nth(3).unwrap_or("random".into());
    // The step's random jitter and smooth shear, in spacings (0.1 and 0.3: a typical PFEM step).
    let jitter: f64 = std::env::args().nth(4).map(|s| s.parse().unwrap()).unwrap_or(0.1);
    let shear: f64 = std::env::args().nth(5).map(|s| s.parse().unwrap()).unwrap_or(0.3);
    let opts = Options { frame: Some(2.0), ..Options::default() };
    macro_rules! run {
        ($D:ty) => {{
            let p0 = if kind == "random" { uniform::<$D>(n, 1) } else { lattice::<$D>(n, 0.25, 1) };
            let p1 = pfem_step::<$D>(&p0, spacing::<$D>(p0.len()), jitter, shear, 7);
            let mut t = Delaunay::<$D>::with_options(&p0, opts).unwrap();
            // A run's tessellation has been repaired before (its buffers are there).
            t.repair(&p0).unwrap();
            let t0 = Instant::now();
            let r = t.repair(&p1).unwrap();
            let repair = t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            let _fresh = Delaunay::<$D>::with_options(&p1, opts).unwrap();
            let scratch = t1.elapsed().as_secs_f64();
            println!("repair {repair:.4} scratch {scratch:.4} ratio {:.2} {r:?}", scratch / repair);
        }};
    }
    if d == 2 { run!(D2) } else { run!(D3) }
}
