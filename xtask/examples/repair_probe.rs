//! Times one repair after a PFEM step against a build from scratch on the moved points:
//! `repair_probe D N SET JITTER SHEAR [REPEAT]` (SET `random` or `lattice`; jitter and shear in
//! spacings, 0.1 and 0.3 by default). With REPEAT, each side is the fastest of that many runs,
//! the repair of a fresh copy of the tessellation each time, as in `cargo xtask bench remesh`.
use pfem_core::delaunay::{Delaunay, Options};
use pfem_core::math::{D2, D3};
use pfem_core::point_sets::{lattice, pfem_step, spacing, uniform};
use std::time::Instant;
fn main() {
    let arg = |k: usize| std::env::args().nth(k);
    let d: usize = arg(1).map(|s| s.parse().unwrap()).unwrap_or(2);
    let n: usize = arg(2).map(|s| s.parse().unwrap()).unwrap_or(100_000);
    let kind = arg(3).unwrap_or("random".into());
    // The step's random jitter and smooth shear, in spacings (0.1 and 0.3: a typical PFEM step).
    let jitter: f64 = arg(4).map(|s| s.parse().unwrap()).unwrap_or(0.1);
    let shear: f64 = arg(5).map(|s| s.parse().unwrap()).unwrap_or(0.3);
    let repeat: usize = arg(6).map(|s| s.parse().unwrap()).unwrap_or(1);
    let opts = Options { frame: Some(2.0), ..Options::default() };
    macro_rules! run {
        ($D:ty) => {{
            let p0 = if kind == "random" { uniform::<$D>(n, 1) } else { lattice::<$D>(n, 0.25, 1) };
            let p1 = pfem_step::<$D>(&p0, spacing::<$D>(p0.len()), jitter, shear, 7);
            let base = Delaunay::<$D>::with_options(&p0, opts).unwrap();
            let (mut repair, mut scratch, mut report) = (f64::INFINITY, f64::INFINITY, None);
            for _ in 0..repeat {
                let mut t = base.clone();
                // A run's tessellation has been repaired before (its buffers are there).
                t.repair(&p0).unwrap();
                let t0 = Instant::now();
                report = Some(t.repair(&p1).unwrap());
                repair = repair.min(t0.elapsed().as_secs_f64());
                let t1 = Instant::now();
                let _fresh = Delaunay::<$D>::with_options(&p1, opts).unwrap();
                scratch = scratch.min(t1.elapsed().as_secs_f64());
            }
            let r = report.unwrap();
            println!("repair {repair:.4} scratch {scratch:.4} ratio {:.2} {r:?}", scratch / repair);
        }};
    }
    if d == 2 { run!(D2) } else { run!(D3) }
}
