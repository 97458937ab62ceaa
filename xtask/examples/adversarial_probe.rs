// Adversarial point sets (co-circular and co-spherical integer points, lattices at extreme
// scales and offsets, mixed magnitudes, near-collinear rows, near-duplicate clusters): each is
// built, validated and, up to 1,500 points, checked against every point's empty sphere.
// `cargo run --release -p xtask --example adversarial_probe`.
use pfem_core::delaunay::{Delaunay, Options, RepairPolicy};
use pfem_core::math::{D2, D3, Dim};
use pfem_core::point_sets::{lattice, pfem_step, spacing};

fn run<D: Dim>(name: &str, pts: &[D::Point]) {
    let t0 = std::time::Instant::now();
    match Delaunay::<D>::new(pts) {
        Err(e) => println!("{name}: {} points: error {e}", pts.len()),
        Ok(t) => {
            let build = t0.elapsed().as_secs_f64();
            let v = t.validate(pts);
            let e = if pts.len() <= 1500 { t.check_empty_spheres() } else { Ok(()) };
            println!(
                "{name}: {} points, {} cells, build {build:.3} s, all {:.3} s, validate {:?}, empty {:?}, dups {}",
                pts.len(),
                t.simplex_count(),
                t0.elapsed().as_secs_f64(),
                v.is_ok(),
                e.is_ok(),
                t.duplicates().len()
            );
            if let Err(m) = v {
                println!("   {m}");
            }
            if let Err(m) = e {
                println!("   {m}");
            }
        }
    }
}

/// A repair after a typical step (0.1 h jitter, 0.3 h shear) of a framed tessellation, with the
/// local-only and the default policies, at the given scale.
fn repair<D: Dim>(name: &str, n: usize, scale: f64) {
    let p0: Vec<_> = lattice::<D>(n, 0.3, 5).iter().map(|&p| p * scale).collect();
    let h = spacing::<D>(n) * scale;
    let p1 = pfem_step::<D>(&p0, h, 0.1, 0.3, 6);
    for (policy, what) in [(RepairPolicy::local_only(), "local only"), (RepairPolicy::default(), "default")] {
        let mut t = match Delaunay::<D>::with_options(&p0, Options { frame: Some(0.5), ..Options::default() }) {
            Ok(t) => t,
            Err(e) => {
                println!("{name} repair x {scale:e}: build error {e}");
                return;
            }
        };
        match t.repair_with(&p1, policy) {
            Err(e) => println!("{name} repair x {scale:e} ({what}): error {e}"),
            Ok(r) => {
                let v = t.validate(&p1);
                let e = t.check_empty_spheres();
                println!("{name} repair x {scale:e} ({what}): {r:?}, validate {:?}, empty {:?}", v.is_ok(), e.is_ok());
            }
        }
    }
}

fn main() {
    // 2D co-circular integer points: x^2 + y^2 = r^2, r = 5*13*17*29.
    let r: i64 = 5 * 13 * 17 * 29;
    let mut c = Vec::new();
    for x in -r..=r {
        let y2 = r * r - x * x;
        let y = (y2 as f64).sqrt().round() as i64;
        if y * y == y2 {
            c.push(D2::point(&[x as f64, y as f64]));
            if y != 0 {
                c.push(D2::point(&[x as f64, -y as f64]));
            }
        }
    }
    run::<D2>("2D co-circular", &c);
    let mut c2 = c.clone();
    c2.push(D2::point(&[0.0, 0.0]));
    run::<D2>("2D co-circular + centre", &c2);
    // 3D co-spherical integer points.
    let r: i64 = 45;
    let mut s = Vec::new();
    for x in -r..=r {
        for y in -r..=r {
            let z2 = r * r - x * x - y * y;
            if z2 < 0 {
                continue;
            }
            let z = (z2 as f64).sqrt().round() as i64;
            if z * z == z2 {
                s.push(D3::point(&[x as f64, y as f64, z as f64]));
                if z != 0 {
                    s.push(D3::point(&[x as f64, y as f64, -z as f64]));
                }
            }
        }
    }
    run::<D3>("3D co-spherical", &s);
    let mut s2 = s.clone();
    s2.push(D3::point(&[0.0, 0.0, 0.0]));
    run::<D3>("3D co-spherical + centre", &s2);
    // Scales.
    for scale in [1e-300, 1e-310, 1e-150, 1e150, 1e300] {
        let p: Vec<_> = lattice::<D2>(900, 0.0, 1).iter().map(|p| p * scale).collect();
        run::<D2>(&format!("2D lattice x {scale:e}"), &p);
        let p: Vec<_> = lattice::<D3>(1000, 0.0, 1).iter().map(|p| p * scale).collect();
        run::<D3>(&format!("3D lattice x {scale:e}"), &p);
        let p: Vec<_> = lattice::<D3>(1000, 0.25, 1).iter().map(|p| p * scale).collect();
        run::<D3>(&format!("3D jittered x {scale:e}"), &p);
    }
    // Offsets.
    for off in [1e6, 1e12, 1e15] {
        let p: Vec<_> = lattice::<D2>(900, 0.0, 1).iter().map(|p| p.add_scalar(off)).collect();
        run::<D2>(&format!("2D lattice + {off:e}"), &p);
        let p: Vec<_> = lattice::<D3>(1000, 0.0, 1).iter().map(|p| p.add_scalar(off)).collect();
        run::<D3>(&format!("3D lattice + {off:e}"), &p);
    }
    // Mixed scales: a lattice plus far points (more than 62 binary orders).
    let mut p: Vec<_> = lattice::<D3>(1000, 0.0, 1);
    p.push(D3::point(&[1e30, 0.5, 0.5]));
    p.push(D3::point(&[-1e30, 0.5, 0.5]));
    p.push(D3::point(&[0.5, 1e-30, 0.5]));
    run::<D3>("3D lattice + far points", &p);
    let mut p: Vec<_> = lattice::<D2>(900, 0.0, 1);
    p.push(D2::point(&[1e30, 0.5]));
    p.push(D2::point(&[0.5, -1e30]));
    run::<D2>("2D lattice + far points", &p);
    // Near-collinear: a line with one-ulp wiggles.
    let p: Vec<_> = (0..2000)
        .map(|i| {
            let x = i as f64 * 0.1;
            D2::point(&[x, if i % 3 == 0 { f64::EPSILON * x } else { 0.0 } + 1.0])
        })
        .collect();
    run::<D2>("2D near-collinear", &p);
    let p: Vec<_> = (0..2000)
        .map(|i| {
            let x = (i % 50) as f64 * 0.1;
            let y = (i / 50) as f64 * 0.1;
            D3::point(&[x, y, if i % 7 == 0 { 1e-17 } else { 0.0 } + 1.0])
        })
        .collect();
    run::<D3>("3D near-coplanar", &p);
    // Many near-duplicates.
    let p: Vec<_> = (0..3000)
        .map(|i| {
            let b = lattice::<D3>(27, 0.0, 1)[i % 27];
            b.add_scalar((i / 27) as f64 * 1e-16)
        })
        .collect();
    run::<D3>("3D near-duplicate clusters", &p);
    for scale in [1.0, 1e-300, 1e-150, 1e150, 1e300] {
        repair::<D2>("2D", 400, scale);
        repair::<D3>("3D", 343, scale);
    }
}
