//! `cargo xtask bench fluid`: how the dam break's step time grows with the particle count (2D or
//! 3D, h = L/n), with the remesh / assemble / solve split from the simulation's own phase
//! counters. Each resolution runs a few steps after the first (which builds the first mesh); one
//! process, the sizes one after the other.

use crate::fluid::{dam_break_scene, scheme_keys};
use pfem_core::scene::Scene;
use pfem_core::{D2, D3};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Serialize)]
struct Row {
    dim: u32,
    scheme: String,
    n: u32,
    particles: usize,
    steps: u64,
    ms_per_step: f64,
    remesh_ms: f64,
    assemble_ms: f64,
    solve_ms: f64,
}

/// The 3D dam break of scenarios/dam_break_3d.toml (a column L wide, 0.4 L deep and 2 L high
/// against the left wall of a tank 4 L long, two wall layers on the floor, the ends and both
/// sides) with spacing `L / n` and the given fluid scheme.
pub fn dam_break_3d_scene(n: u32, scheme: &str) -> String {
    const L: f64 = 0.146;
    let (scheme, keys) = scheme_keys(scheme);
    let h = L / n as f64;
    let w = 0.4 * L;
    let (a, b) = (0.5 * h, 1.5 * h);
    format!(
        r#"dim = 3
h = {h}
gravity = [0.0, 0.0, -9.81]
domain = {{ min = [{m}, {m}, {m}], max = [{rr}, {yy}, 2.0] }}
[time]
end = 10.0
adaptive = {{ initial = {dt0}, min = 1e-8, max = 5e-3, safety = 0.5 }}
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [{a}, {a}, {a}], max = [{fx}, {fy}, {fz}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{mb}, {mb}, {mb}], max = [{a}, {yw}, {top}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{a}, {mb}, {mb}], max = [{rx}, {yw}, {a}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{rx}, {mb}, {mb}], max = [{rr}, {yw}, {top}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{a}, {mb}, {a}], max = [{rx}, {a}, {side}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{a}, {fy}, {a}], max = [{rx}, {yw}, {side}] }}
[[fields]]
type = "fluid"
scheme = "{scheme}"
{keys}"#,
        m = -3.0 * h,
        mb = -b,
        dt0 = 1e-4 * (10.0 / n as f64),
        fx = L + a,
        fy = w + a,
        fz = 2.0 * L + a,
        yw = w + b + h,
        yy = w + 4.0 * h,
        top = 4.0 * L + a,
        side = 2.0 * L + h,
        rx = 4.0 * L - a,
        rr = 4.0 * L + b,
    )
}

/// Runs the benchmark in `dim` dimensions.
pub fn bench(json: Option<&Path>, dim: u32, schemes: &[String], ns: &[u32], steps: u64) -> Result<(), String> {
    pfem::link_plugins();
    // The scheme column as wide as the longest name asked (`fractional-step/passes=iterate`).
    let w = schemes.iter().map(String::len).max().unwrap_or(0).max(6);
    println!(
        "{:<w$} {:>6} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "scheme", "L/n", "particles", "ms/step", "remesh", "assemble", "solve"
    );
    let mut rows = Vec::new();
    for scheme in schemes {
        for &n in ns {
            let row = if dim == 3 {
                measure::<D3>(&dam_break_3d_scene(n, scheme), 3, scheme, n, steps)?
            } else {
                measure::<D2>(&dam_break_scene(n, scheme, 10.0, 0.5), 2, scheme, n, steps)?
            };
            println!(
                "{:<w$} {:>6} {:>10} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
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

/// Times `steps` steps after the first of the scene `text`.
fn measure<D: pfem_core::math::Dim + pfem_core::scene::registry::FromAny<D>>(
    text: &str,
    dim: u32,
    scheme: &str,
    n: u32,
    steps: u64,
) -> Result<Row, String> {
    let scene = Scene::parse(Path::new("cost.toml"), text).map_err(|e| e.to_string())?;
    let mut b = scene.build::<D>(None).map_err(|e| e.to_string())?;
    b.sim.step().map_err(|e| e.to_string())?;
    let t0 = b.sim.times;
    let start = Instant::now();
    for _ in 0..steps {
        b.sim.step().map_err(|e| e.to_string())?;
    }
    let wall = start.elapsed().as_secs_f64();
    let t = &b.sim.times;
    let per = |x: f64| 1e3 * x / steps as f64;
    Ok(Row {
        dim,
        scheme: scheme.to_string(),
        n,
        particles: b.sim.world.particles.len(),
        steps,
        ms_per_step: per(wall),
        remesh_ms: per(t.remesh - t0.remesh),
        assemble_ms: per(t.assemble - t0.assemble),
        solve_ms: per(t.solve - t0.solve),
    })
}
