//! `cargo xtask validate fluid` and `cargo xtask study dam_break`: the dam break of
//! scenarios/dam_break.toml at any resolution and scheme, compared with Martin and Moyce
//! (../shared/reference/01b_martin_moyce_n2_2_a2.25in.csv, read from its copy in tests/data/;
//! a = 2.25 in, the same column aspect ratio), with the figures written as JSON, CSV and PNG.

use pfem::core::D2;
use pfem::core::scene::Scene;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Column width L in m.
const L: f64 = 0.146;
const G: f64 = 9.81;

/// The dam break of scenarios/dam_break.toml with spacing `L / n`: the same geometry (inner
/// walls on x = 0, x = 4L and y = 0, column faces on x = L and y = 2L, cell-centred fill),
/// scheme `scheme` (see [`scheme_keys`]), until `end`, with the adaptive step's safety factor
/// `safety`.
pub fn dam_break_scene(n: u32, scheme: &str, end: f64, safety: f64) -> String {
    let (scheme, passes) = scheme_keys(scheme);
    let scheme = scheme.as_str();
    let h = L / n as f64;
    let (a, b) = (0.5 * h, 1.5 * h);
    let compressible = if scheme == "explicit" {
        // Sound speed 10 x sqrt(2 g 2L): the weakly compressible usual choice.
        let c = 10.0 * (4.0 * G * L).sqrt();
        format!("bulk_modulus = {}\n", 998.2 * c * c)
    } else {
        String::new()
    };
    format!(
        r#"dim = 2
h = {h}
gravity = [0.0, -9.81]
domain = {{ min = [{mb}, {mb}], max = [{rr}, 2.0] }}
[time]
end = {end}
adaptive = {{ initial = {dt0}, min = 1e-8, max = 5e-3, safety = {safety} }}
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [{a}, {a}], max = [{fx}, {fy}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{mb}, {mb}], max = [{a}, {top}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{a}, {mb}], max = [{rx}, {a}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{rx}, {mb}], max = [{rr}, {top}] }}
[[fields]]
type = "fluid"
scheme = "{scheme}"
{passes}{compressible}"#,
        dt0 = 1e-4 * (20.0 / n as f64),
        fx = L + a,
        fy = 2.0 * L + a,
        mb = -b,
        top = 4.0 * L + a,
        rx = 4.0 * L - a,
        rr = 4.0 * L + b,
    )
}

/// A scheme name with options after slashes, as the study and the bench take them: the scheme and
/// the fluid table's extra keys. `KEY=VALUE` adds `KEY = VALUE` (`fractional-step/passes=2`; a
/// value that is not a number or a boolean is quoted: `fractional-step/passes=iterate`),
/// `cg` and `cholesky` set `pressure_solver` (the default, `auto`, picks per mesh); they may
/// follow one another (`fractional-step/passes=1/cg`).
pub fn scheme_keys(spec: &str) -> (String, String) {
    let mut parts = spec.split('/');
    let scheme = parts.next().unwrap_or_default().to_string();
    let mut keys = String::new();
    for p in parts.filter(|p| !p.is_empty()) {
        match p.split_once('=') {
            Some((k, v)) => keys += &format!("{k} = {}\n", toml_value(v)),
            None if p == "cg" || p == "cholesky" => keys += &format!("pressure_solver = \"{p}\"\n"),
            // A flag; left to the scene's check, which names an unknown key.
            None => keys += &format!("{p} = true\n"),
        }
    }
    (scheme, keys)
}

/// A command-line value as a TOML value: numbers and booleans as they are, anything else as a
/// string.
pub fn toml_value(v: &str) -> String {
    if v.parse::<f64>().is_ok() || v == "true" || v == "false" { v.to_string() } else { format!("\"{v}\"") }
}

/// One run: the front and volume after every step, and its cost.
pub struct Run {
    /// `(t, front / L, volume)` after every step (and at t = 0).
    pub series: Vec<(f64, f64, f64)>,
    pub steps: u64,
    pub seconds: f64,
    pub particles: usize,
    pub status: String,
}

impl Run {
    /// Z = front / L at `T = t sqrt(2 g / L)` (linear between steps).
    pub fn z_at(&self, tt: f64) -> Option<f64> {
        let t = tt / (2.0 * G / L).sqrt();
        self.series.windows(2).find(|w| w[0].0 <= t && t <= w[1].0).map(|w| {
            let s = if w[1].0 > w[0].0 { (t - w[0].0) / (w[1].0 - w[0].0) } else { 0.0 };
            w[0].1 + s * (w[1].1 - w[0].1)
        })
    }

    /// |Z - Z_other| / Z_other at `T = tt`, when both runs reach it.
    pub fn front_gap(&self, other: &Run, tt: f64) -> Option<f64> {
        let (a, b) = (self.z_at(tt)?, other.z_at(tt)?);
        Some((a - b).abs() / b)
    }

    /// Largest relative volume change up to time `t`.
    pub fn volume_change_until(&self, t: f64) -> f64 {
        let v0 = self.series[0].2;
        self.series.iter().filter(|s| s.0 <= t + 1e-12).map(|s| (s.2 - v0).abs() / v0).fold(0.0, f64::max)
    }

    /// Relative volume change at the end.
    pub fn volume_drift(&self) -> f64 {
        let (v0, v1) = (self.series[0].2, self.series.last().expect("t = 0 recorded").2);
        (v1 - v0) / v0
    }
}

/// Runs a scene text (the dam break) and records the front and the volume.
pub fn run_scene(text: &str) -> Result<Run, String> {
    pfem::link_plugins();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scene = Scene::parse(&root.join("scenarios/dam_break.toml"), text).map_err(|e| format!("{e:?}"))?;
    let mut b = scene.build::<D2>(None).map_err(|e| format!("{e:?}"))?;
    // The issue's front: the largest x of fluid in the bulk (the largest meshed component), as
    // the scene's `front` probe reports it.
    let front = |sim: &pfem::core::simulation::Simulation<D2>| pfem::core::probes::front(&sim.world, 0, None);
    let mut series = vec![(0.0, front(&b.sim) / L, b.sim.volume())];
    let t0 = Instant::now();
    let mut status = "completed".to_string();
    while !b.sim.finished() {
        if let Err(e) = b.sim.step() {
            status = format!("stopped: {e}");
            break;
        }
        series.push((b.sim.world.time, front(&b.sim) / L, b.sim.volume()));
    }
    Ok(Run {
        series,
        steps: b.sim.world.step,
        seconds: t0.elapsed().as_secs_f64(),
        particles: b.sim.world.particles.len(),
        status,
    })
}

#[path = "../../tests/common/martin_moyce.rs"]
mod reference;

/// Martin and Moyce's (T, Z) points (the tests' reader and copy of the reference file).
pub fn martin_moyce() -> Result<Vec<(f64, f64)>, String> {
    reference::martin_moyce(&Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
}

/// Signed deviations `Z_sim / Z_exp - 1` at the experimental times in `[0.5, 2.5]`.
fn deviations(run: &Run, mm: &[(f64, f64)]) -> Vec<(f64, f64)> {
    compared(mm).filter_map(|&(t, z)| run.z_at(t).map(|zs| (t, zs / z - 1.0))).collect()
}

/// The experiment's (T, Z) points the runs are compared at: T in [0.5, 2.5] (issue 4).
fn compared(mm: &[(f64, f64)]) -> impl Iterator<Item = &(f64, f64)> {
    mm.iter().filter(|(t, _)| (0.5..=2.5).contains(t))
}

/// Plots Z(T) of the runs against the experiment.
fn plot_front(path: &Path, runs: &[(String, &Run)], mm: &[(f64, f64)]) -> Result<(), String> {
    pfem::plot::register_font()?;
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Dam break: front position (Martin & Moyce 1952, a = 2.25 in)", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..3.0, 1.0..4.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("T = t sqrt(2g/L)")
        .y_desc("Z = front / L")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    let scale = (2.0 * G / L).sqrt();
    for (k, (name, run)) in runs.iter().enumerate() {
        let c = colours[k % colours.len()];
        chart
            .draw_series(LineSeries::new(run.series.iter().map(|s| (s.0 * scale, s.1)), c.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .draw_series(mm.iter().map(|&(t, z)| Circle::new((t, z), 5, BLACK.filled())))
        .map_err(|e| e.to_string())?
        .label("Martin & Moyce")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.filled()));
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present().map_err(|e| e.to_string())
}

/// The largest front difference between L/20 and L/40 at the experiment's times, both runs
/// meshed with the insertion order's `seed`: which of the equally Delaunay meshes of the
/// lattice fill's co-circular squares each remesh takes.
fn convergence_gap(mm: &[(f64, f64)], end: f64, seed: u64) -> Result<f64, String> {
    let mut z = Vec::new();
    for n in [20u32, 40] {
        let r = run_scene(&validation_scene(n, end, seed)?)?;
        println!("  order seed {seed}, h = L/{n}: {} steps, {}", r.steps, r.status);
        if r.status != "completed" {
            return Err(format!("order seed {seed}, h = L/{n}: {}", r.status));
        }
        z.push(r);
    }
    let mut worst: f64 = 0.0;
    for &(t, _) in compared(mm) {
        let gap = z[0].front_gap(&z[1], t).ok_or_else(|| format!("order seed {seed}: no front at T = {t:.3}"))?;
        worst = worst.max(gap);
    }
    Ok(worst)
}

/// The validation's dam break at h = L/`n` to `end` (fractional step, iterated; step safety
/// 0.5), meshed with the insertion order's `seed` (0: the default order, the scene unchanged).
fn validation_scene(n: u32, end: f64, seed: u64) -> Result<String, String> {
    let base = dam_break_scene(n, "fractional-step/passes=iterate", end, 0.5);
    if seed == 0 {
        return Ok(base);
    }
    let scene = base.replace("[remesh]\nevery = 1\n", &format!("[remesh]\nevery = 1\norder_seed = {seed}\n"));
    if scene == base {
        return Err("the dam break scene has no `[remesh] every = 1` to take the order seed".into());
    }
    Ok(scene)
}

/// `cargo xtask validate fluid`.
pub fn validate(out: &Path, long: bool, seeds: u64) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mm = martin_moyce()?;
    let end = 0.25;
    let mut runs = Vec::new();
    for n in [20u32, 40] {
        println!("dam break h = L/{n}, fractional step (iterated), to t = {end} s ...");
        let r = run_scene(&validation_scene(n, end, 0)?)?;
        println!("  {} steps, {:.1} s, {} particles, {}", r.steps, r.seconds, r.particles, r.status);
        runs.push((n, r));
    }
    let mut json = serde_json::Map::new();
    // The issue's bounds (issue 4): each figure outside one fails the command.
    let mut misses: Vec<String> = Vec::new();
    println!("\n| T | Z (M&M) | Z, h = L/20 | ahead | Z, h = L/40 | ahead | L/20 vs L/40 |");
    println!("|---|---|---|---|---|---|---|");
    let mut worst_conv: f64 = 0.0;
    for &(t, z) in compared(&mm) {
        let (a, b, gap) = (runs[0].1.z_at(t), runs[1].1.z_at(t), runs[0].1.front_gap(&runs[1].1, t));
        if let (Some(a), Some(b), Some(conv)) = (a, b, gap) {
            worst_conv = worst_conv.max(conv);
            println!(
                "| {t:.3} | {z:.3} | {a:.3} | {:+.1} % | {b:.3} | {:+.1} % | {:.1} % |",
                100.0 * (a / z - 1.0),
                100.0 * (b / z - 1.0),
                100.0 * conv
            );
        }
    }
    // The experiment's times the runs must reach.
    let times = compared(&mm).count();
    for (n, r) in &runs {
        let d = deviations(r, &mm);
        let max = d.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        let min = d.iter().map(|x| x.1).fold(f64::INFINITY, f64::min);
        let dv = r.volume_change_until(0.25);
        if r.status != "completed" || d.len() < times || d.iter().any(|x| !x.1.is_finite()) {
            misses.push(format!("h = L/{n}: {}, {} of the {times} experimental times reached", r.status, d.len()));
        }
        println!(
            "h = L/{n}: ahead of the experiment by {:+.1} % to {:+.1} %; volume change up to 0.25 s {:.2} %; {:.1} s wall",
            100.0 * min,
            100.0 * max,
            100.0 * dv,
            r.seconds
        );
        if !(within(max, 0.20) && within(-min, 0.05)) {
            misses.push(format!(
                "h = L/{n}: the front is {:+.1} % to {:+.1} % off the experiment (band: -5 % to +20 %)",
                100.0 * min,
                100.0 * max
            ));
        }
        if *n == 20 && !within(dv, 0.01) {
            misses.push(format!("h = L/20: the volume changed by {:.2} % to 0.25 s (bound 1 %)", 100.0 * dv));
        }
        json.insert(
            format!("L/{n}"),
            serde_json::json!({
                "deviations": d, "min_ahead": min, "max_ahead": max,
                "volume_change_to_0.25s": dv,
                "steps": r.steps, "seconds": r.seconds, "particles": r.particles,
            }),
        );
    }
    println!("largest front difference between L/20 and L/40: {:.1} %", 100.0 * worst_conv);
    json.insert("convergence_l20_l40".into(), serde_json::json!(worst_conv));
    if seeds > 1 {
        let mut gaps = vec![worst_conv];
        for seed in 1..seeds {
            gaps.push(convergence_gap(&mm, end, seed)?);
        }
        let mut sorted = gaps.clone();
        sorted.sort_by(f64::total_cmp);
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        let k = sorted.len();
        let median = if k % 2 == 1 { sorted[k / 2] } else { 0.5 * (sorted[k / 2 - 1] + sorted[k / 2]) };
        println!(
            "over {seeds} insertion orders (remesh.order_seed 0..{}): {} %; mean {:.1} %, median {:.1} %",
            seeds - 1,
            gaps.iter().map(|g| format!("{:.1}", 100.0 * g)).collect::<Vec<_>>().join(", "),
            100.0 * mean,
            100.0 * median
        );
        json.insert("convergence_l20_l40_by_order_seed".into(), serde_json::json!(gaps));
    }
    if !within(worst_conv, 0.03) {
        misses.push(format!("the front at L/20 and L/40 differs by {:.1} % (bound 3 %)", 100.0 * worst_conv));
    }
    if long {
        // With the volume correction (the default) and without it: the share remeshing makes.
        for (key, extra) in [("volume_4s", ""), ("volume_4s_uncorrected", "volume_correction = false\n")] {
            println!("\nvolume to t = 4 s at h = L/20 {extra}...");
            let r = run_scene(&(validation_scene(20, 4.0, 0)? + extra))?;
            let at = |t: f64| r.volume_change_until(t);
            println!(
                "  {}: largest volume change to 0.25 s {:.2} %, to 1 s {:.2} %, to 2 s {:.2} %, to 4 s {:.2} % ({} steps, {:.0} s wall)",
                r.status,
                100.0 * at(0.25),
                100.0 * at(1.0),
                100.0 * at(2.0),
                100.0 * at(4.0),
                r.steps,
                r.seconds
            );
            if extra.is_empty() && !(within(at(4.0), 0.03) && r.status == "completed") {
                misses.push(format!(
                    "h = L/20 to 4 s: {}, volume changed by {:.2} % (bound 3 %)",
                    r.status,
                    100.0 * at(4.0)
                ));
            }
            json.insert(
                key.into(),
                serde_json::json!({"to_0.25s": at(0.25), "to_1s": at(1.0), "to_2s": at(2.0), "to_4s": at(4.0), "steps": r.steps, "status": r.status}),
            );
        }
    }
    let png = out.join("dam-break-front.png");
    let named: Vec<(String, &Run)> = runs.iter().map(|(n, r)| (format!("pfem, h = L/{n}"), r)).collect();
    plot_front(&png, &named, &mm)?;
    let path = out.join("validation-fluid.json");
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    pfem::core::output::write_atomic(&path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    println!("wrote {} and {}", png.display(), path.display());
    if misses.is_empty() {
        println!(
            "every figure within the issue's bounds{}",
            if long { "" } else { " (the 4 s volume not checked: --long)" }
        );
        Ok(())
    } else {
        Err(format!("outside the issue's bounds:\n  {}", misses.join("\n  ")))
    }
}

/// Whether `x` is at most `bound` (false for a NaN, so that a NaN figure fails a check).
fn within(x: f64, bound: f64) -> bool {
    x <= bound
}

/// `cargo xtask study dam_break`: the dam break over `schemes` x `resolutions` x `safeties`
/// (the explicit scheme only at the resolutions also in `explicit`): study.csv and study.png in
/// `out`.
pub fn study(
    out: &Path,
    schemes: &[String],
    resolutions: &[u32],
    explicit: &[u32],
    safeties: &[f64],
) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mm = martin_moyce()?;
    // T = 2.5 is t = 0.216 s.
    let end = 0.22;
    let mut rows: Vec<(String, u32, f64, Run)> = Vec::new();
    for scheme in schemes {
        let is_explicit = scheme_keys(scheme).0 == "explicit";
        for &n in resolutions.iter().filter(|n| !is_explicit || explicit.contains(n)) {
            for &s in safeties {
                println!("{scheme}, h = L/{n}, safety {s} ...");
                let r = run_scene(&dam_break_scene(n, scheme, end, s))?;
                println!("  {} steps, {:.1} s, {}", r.steps, r.seconds, r.status);
                rows.push((scheme.clone(), n, s, r));
            }
        }
    }
    // The finest run: the smallest h, then the smallest safety, preferring the monolithic
    // scheme; the others are compared with it at the experimental times.
    let finest = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.3.status == "completed")
        .max_by(|(_, a), (_, b)| {
            (a.1, -a.2, a.0 == "monolithic").partial_cmp(&(b.1, -b.2, b.0 == "monolithic")).expect("finite")
        })
        .map(|(k, _)| k)
        .ok_or("no run completed")?;
    let times: Vec<f64> = compared(&mm).map(|m| m.0).collect();
    let mut csv = String::from(
        "scheme,h,dt,particles,steps,wall_seconds,front_error_vs_experiment,front_error_vs_finest,volume_drift,status\n",
    );
    let mut points: Vec<(String, f64, f64)> = Vec::new();
    for (k, (scheme, n, _, r)) in rows.iter().enumerate() {
        let d = deviations(r, &mm);
        let vs_exp = d.iter().map(|x| x.1.abs()).sum::<f64>() / d.len().max(1) as f64;
        let vs_fine = times.iter().filter_map(|&t| r.front_gap(&rows[finest].3, t)).fold(0.0, f64::max);
        let dt = r.series.last().map_or(0.0, |s| s.0) / r.steps.max(1) as f64;
        csv += &format!(
            "{scheme},{},{dt:.3e},{},{},{:.3},{vs_exp:.4},{},{:.4},{}\n",
            L / *n as f64,
            r.particles,
            r.steps,
            r.seconds,
            if k == finest { "0 (finest)".to_string() } else { format!("{vs_fine:.4}") },
            r.volume_drift(),
            r.status.split(':').next().unwrap_or("")
        );
        if k != finest && r.status == "completed" {
            points.push((scheme.clone(), r.seconds, vs_fine.max(1e-4)));
        }
    }
    let path = out.join("study.csv");
    pfem::core::output::write_atomic(&path, csv.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    print!("\n{csv}");
    let png = out.join("study.png");
    plot_study(&png, &points)?;
    println!("wrote {} and {}", path.display(), png.display());
    Ok(())
}

/// Redraws study.png from an existing study.csv.
pub fn replot(out: &Path) -> Result<(), String> {
    let path = out.join("study.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut points = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 10 || f[9] != "completed" {
            continue;
        }
        if let (Ok(t), Ok(e)) = (f[5].parse::<f64>(), f[7].parse::<f64>()) {
            points.push((f[0].to_string(), t, e.max(1e-4)));
        }
    }
    let png = out.join("study.png");
    plot_study(&png, &points)?;
    println!("wrote {}", png.display());
    Ok(())
}

/// Error against the finest run vs wall time, one colour per scheme, log-log.
fn plot_study(path: &Path, points: &[(String, f64, f64)]) -> Result<(), String> {
    pfem::plot::register_font()?;
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let tmax = points.iter().map(|p| p.1).fold(1.0, f64::max) * 2.0;
    let tmin = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).min(tmax) * 0.5;
    // A decade of headroom above the largest error holds the legend clear of the points.
    let emax = points.iter().map(|p| p.2).fold(1e-3, f64::max) * 20.0;
    let emin = points.iter().map(|p| p.2).fold(f64::INFINITY, f64::min).min(emax) * 0.5;
    let mut chart = ChartBuilder::on(&root)
        .caption("Dam break to T = 2.5: front error vs wall time", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d((tmin..tmax).log_scale(), (emin..emax).log_scale())
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("wall time [s], 2 threads")
        .y_desc("max |Z - Z_finest| / Z_finest")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())?;
    // One colour per scheme, in the order the study ran them.
    let mut schemes: Vec<&str> = Vec::new();
    for p in points {
        if !schemes.contains(&p.0.as_str()) {
            schemes.push(&p.0);
        }
    }
    let colours = [BLUE, RED, MAGENTA, GREEN, CYAN, BLACK];
    for (k, s) in schemes.iter().enumerate() {
        let c = colours[k % colours.len()];
        let pts: Vec<(f64, f64)> = points.iter().filter(|p| p.0 == *s).map(|p| (p.1, p.2)).collect();
        chart
            .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 6, c.filled())))
            .map_err(|e| e.to_string())?
            .label(*s)
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, c.filled()));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(|e| e.to_string())
}

/// The framed series legend both plots draw.
fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    at: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())
}

/// Where the figures go by default.
pub fn default_out() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/fluid")
}
