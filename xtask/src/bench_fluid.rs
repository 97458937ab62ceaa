//! `cargo xtask bench fluid`: how the dam break's step time grows with the particle count (2D,
//! h = L/n), with the remesh / assemble / solve split from the simulation's own phase counters.
//! Each resolution runs a few steps after the first (which builds the first mesh); one process,
//! the sizes one after the other.

use crate::fluid::dam_break_scene;
use pfem_core::D2;
use pfem_core::scene::Scene;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Serialize)]
struct Row {
    scheme: String,
    n: u32,
    particles: usize,
    steps: u64,
    ms_per_step: f64,
    remesh_ms: f64,
    assemble_ms: f64,
    solve_ms: f64,
}

/// Runs the benchmark.
pub fn bench(json: Option<&Path>, schemes: &[String], ns: &[u32], steps: u64) -> Result<(), String> {
    pfem::link_plugins();
    println!(
        "{:<16} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "scheme", "L/n", "particles", "ms/step", "remesh", "assemble", "solve"
    );
    let mut rows = Vec::new();
    for scheme in schemes {
        for &n in ns {
            let text = dam_break_scene(n, scheme, 10.0, 0.5);
            let s = Scene::parse(Path::new("cost.toml"), &text).map_err(|e| e.to_string())?;
            let mut b = s.build::<D2>(None).map_err(|e| e.to_string())?;
            b.sim.step().map_err(|e| e.to_string())?;
            let t0 = b.sim.times;
            let start = Instant::now();
            for _ in 0..steps {
                b.sim.step().map_err(|e| e.to_string())?;
            }
            let wall = start.elapsed().as_secs_f64();
            let t = &b.sim.times;
            let per = |x: f64| 1e3 * x / steps as f64;
            let row = Row {
                scheme: scheme.clone(),
                n,
                particles: b.sim.world.particles.len(),
                steps,
                ms_per_step: per(wall),
                remesh_ms: per(t.remesh - t0.remesh),
                assemble_ms: per(t.assemble - t0.assemble),
                solve_ms: per(t.solve - t0.solve),
            };
            println!(
                "{:<16} {:>6} {:>10} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
                row.scheme, row.n, row.particles, row.ms_per_step, row.remesh_ms, row.assemble_ms, row.solve_ms
            );
            rows.push(row);
        }
    }
    if let Some(p) = json {
        let text = serde_json::to_string_pretty(&rows).expect("rows serialise");
        std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}
