//! `cargo xtask bench stream`: what streaming costs.
//! - Shared memory (iceoryx2): a particle frame of N particles (2D: position, velocity,
//!   pressure, material, flags; 7 f64 per particle) sent back to back to a subscriber in another
//!   process (this program, started with `--subscriber`). The run's side is encode + copy into
//!   the loaned sample + send; the monitor's side reads the frame from shared memory and decodes
//!   it into its own arrays. Frames per second and GB/s on each side.
//! - MCAP: the cost of recording one particle frame (point cloud + raw frame, zstd) and one
//!   diagnostics frame, and the bytes each adds to the file.
//! - The solver: the default scene's ms/step without streaming, streaming with nobody
//!   listening, and with `pfem monitor --lines` attached, alternated so that the machine's drift
//!   hits every variant alike (the pfem binary next to this one is used).

use pfem_core::stream::shm::Publisher;
use pfem_core::stream::{ArrayLayout, Frame, FrameSink, Header, mcap::Recorder};
use serde::Serialize;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Serialize, Default)]
struct Row {
    case: String,
    particles: usize,
    frame_bytes: usize,
    /// Frames per second and GB/s (1e9 bytes) of the run's side.
    send_frames_per_s: f64,
    send_gb_per_s: f64,
    /// The monitor's side (frames it received; some may have been overwritten).
    receive_frames_per_s: f64,
    receive_gb_per_s: f64,
    received: u64,
    sent: u64,
    /// Recording one particle frame and one diagnostics frame.
    mcap_particle_frame_ms: f64,
    mcap_particle_frame_bytes: f64,
    mcap_diagnostics_frame_us: f64,
}

/// A frame of `n` particles with the arrays of a 2D fluid scene (values vary so zstd has work).
fn frame(n: usize, step: u64) -> Frame {
    let names = [("position", 2), ("velocity", 2), ("pressure", 1), ("material", 1), ("flags", 1)];
    let mut arrays = Vec::new();
    let mut layout = Vec::new();
    let mut offset = 0;
    for (k, (name, c)) in names.iter().enumerate() {
        let v: Vec<f64> =
            (0..n * c).map(|i| ((i as f64 + 0.37 * k as f64) * 1.618).sin() + step as f64 * 1e-3).collect();
        layout.push(ArrayLayout { name: name.to_string(), components: *c, offset });
        offset += v.len();
        arrays.push(v);
    }
    let header = Header {
        run_id: "bench".into(),
        scene: "bench".into(),
        dim: 2,
        step,
        time: step as f64 * 1e-3,
        end: 1.0,
        dt: 1e-3,
        particles: n,
        elements: 2 * n,
        volume: 1.0,
        volume_drift: 0.0,
        kinetic_energy: 0.0,
        wall: 0.0,
        phases: Default::default(),
        figures: Default::default(),
        arrays: layout,
    };
    Frame { header, arrays }
}

/// The subscriber process: receives and decodes until the publisher leaves, then prints
/// `frames bytes seconds` (first to last frame).
pub fn subscriber(run_id: &str) -> Result<(), String> {
    let sub = pfem_core::stream::shm::wait_for(run_id, Duration::from_secs(30)).map_err(|e| e.to_string())?;
    println!("attached");
    let (mut frames, mut bytes) = (0u64, 0u64);
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    loop {
        let got = sub.drain().map_err(|e| e.to_string())?;
        for r in &got {
            if let pfem_core::stream::shm::Received::Particles(f) = r {
                first.get_or_insert_with(Instant::now);
                last = Instant::now();
                frames += 1;
                bytes += 8 * f.arrays.iter().map(Vec::len).sum::<usize>() as u64;
            }
        }
        if got.is_empty() && !sub.run_alive() {
            break;
        }
    }
    let secs = first.map_or(0.0, |f| (last - f).as_secs_f64());
    println!("{frames} {bytes} {secs}");
    Ok(())
}

fn shm_case(n: usize, count: usize, row: &mut Row) -> Result<(), String> {
    let id = format!("bench-stream-{}-{n}", std::process::id());
    let mut publisher = Publisher::new(&id).map_err(|e| e.to_string())?;
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let mut child = Command::new(exe)
        .args(["bench", "stream", "--subscriber", &id])
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let mut out = BufReader::new(child.stdout.take().expect("piped"));
    let mut line = String::new();
    out.read_line(&mut line).map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    while publisher.subscribers() == 0 && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let frames: Vec<Frame> = (0..2).map(|k| frame(n, k)).collect();
    row.frame_bytes = frames[0].encoding().len();
    let t = Instant::now();
    for k in 0..count {
        publisher.send(&frames[k % 2]).map_err(|e| e.to_string())?;
    }
    let secs = t.elapsed().as_secs_f64();
    row.sent = count as u64;
    row.send_frames_per_s = count as f64 / secs;
    row.send_gb_per_s = (count * row.frame_bytes) as f64 / secs / 1e9;
    // Let the monitor read what is still in its buffer, then leave.
    std::thread::sleep(Duration::from_millis(300));
    drop(publisher);
    line.clear();
    out.read_line(&mut line).map_err(|e| e.to_string())?;
    child.wait().map_err(|e| e.to_string())?;
    let v: Vec<f64> = line.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    if v.len() != 3 {
        return Err(format!("subscriber said {line:?}"));
    }
    row.received = v[0] as u64;
    if v[2] > 0.0 && v[0] > 1.0 {
        // Rate over the intervals between the first and the last frame received.
        row.receive_frames_per_s = (v[0] - 1.0) / v[2];
        row.receive_gb_per_s = row.receive_frames_per_s * row.frame_bytes as f64 / 1e9;
    }
    Ok(())
}

fn mcap_case(n: usize, count: usize, row: &mut Row) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("pfem-bench-stream-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let path = dir.join("bench.mcap");
    let frames: Vec<Frame> = (0..count as u64).map(|k| frame(n, k)).collect();
    let mut rec = Recorder::create(&path)?;
    let t = Instant::now();
    for f in &frames {
        rec.particles(f)?;
    }
    let particle_secs = t.elapsed().as_secs_f64();
    let diag: Vec<Frame> = frames.iter().map(|f| Frame::diagnostics(f.header.clone())).collect();
    let reps = 2000;
    let t = Instant::now();
    for k in 0..reps {
        rec.diagnostics(&diag[k % diag.len()])?;
    }
    let diag_secs = t.elapsed().as_secs_f64();
    let t = Instant::now();
    rec.finish()?;
    let finish = t.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map_err(|e| e.to_string())?.len();
    let _ = std::fs::remove_dir_all(&dir);
    row.mcap_particle_frame_ms = 1e3 * (particle_secs + finish) / count as f64;
    row.mcap_particle_frame_bytes = bytes as f64 / count as f64;
    row.mcap_diagnostics_frame_us = 1e6 * diag_secs / reps as f64;
    Ok(())
}

/// ms/step of one `pfem run` of the default scene (single thread), from its summary.json.
fn solver_run(pfem: &Path, out: &Path, steps: u32, stream: &str, run_id: &str) -> Result<f64, String> {
    let mut cmd = Command::new(pfem);
    cmd.args(["run", "-q", "--max-steps", &steps.to_string(), "-o"]).arg(out).env("RAYON_NUM_THREADS", "1");
    match stream {
        "off" => {
            cmd.arg("--no-stream");
        }
        _ => {
            cmd.args(["--run-id", run_id]);
        }
    }
    let monitor = (stream == "monitored")
        .then(|| {
            Command::new(pfem)
                .args(["monitor", "--lines", "--wait", "60", run_id])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
        })
        .transpose()
        .map_err(|e| e.to_string())?;
    let o = cmd.stdout(Stdio::null()).output().map_err(|e| e.to_string())?;
    if let Some(mut m) = monitor {
        let _ = m.wait();
    }
    if !o.status.success() {
        return Err(format!("pfem run: {}", String::from_utf8_lossy(&o.stderr)));
    }
    let text = std::fs::read_to_string(out.join("summary.json")).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    v["ms_per_step"].as_f64().ok_or("summary.json has no ms_per_step".into())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the benchmark.
pub fn bench(json: Option<&Path>, sizes: &[usize], solver_repeat: usize) -> Result<(), String> {
    let mut rows = Vec::new();
    println!(
        "{:>10} {:>10} | {:>9} {:>8} | {:>9} {:>8} {:>9} | {:>10} {:>10} {:>9}",
        "particles",
        "frame MB",
        "send f/s",
        "GB/s",
        "recv f/s",
        "GB/s",
        "received",
        "mcap ms/f",
        "mcap MB/f",
        "diag us"
    );
    for &n in sizes {
        let mut row = Row { case: "frame".into(), particles: n, ..Default::default() };
        let count = (1e9 / (56.0 * n as f64)).clamp(20.0, 2000.0) as usize;
        shm_case(n, count, &mut row)?;
        mcap_case(n, (count / 10).clamp(3, 50), &mut row)?;
        println!(
            "{:>10} {:>10.2} | {:>9.1} {:>8.2} | {:>9.1} {:>8.2} {:>4}/{:<4} | {:>10.2} {:>10.2} {:>9.1}",
            n,
            row.frame_bytes as f64 / 1e6,
            row.send_frames_per_s,
            row.send_gb_per_s,
            row.receive_frames_per_s,
            row.receive_gb_per_s,
            row.received,
            row.sent,
            row.mcap_particle_frame_ms,
            row.mcap_particle_frame_bytes / 1e6,
            row.mcap_diagnostics_frame_us
        );
        rows.push(serde_json::to_value(&row).expect("row serialises"));
    }
    if solver_repeat > 0 {
        let pfem = std::env::current_exe().map_err(|e| e.to_string())?.with_file_name("pfem");
        if !pfem.exists() {
            return Err(format!("{} is missing: cargo build --release first", pfem.display()));
        }
        let out: PathBuf = std::env::temp_dir().join(format!("pfem-bench-solver-{}", std::process::id()));
        let variants = ["off", "unwatched", "monitored"];
        let mut ms: Vec<Vec<f64>> = vec![Vec::new(); 3];
        for r in 0..solver_repeat {
            for (k, v) in variants.iter().enumerate() {
                let id = format!("bench-{}-{r}-{v}", std::process::id());
                ms[k].push(solver_run(&pfem, &out.join(v), 200, v, &id)?);
            }
        }
        let _ = std::fs::remove_dir_all(&out);
        let base = median(ms[0].clone());
        println!("\ndefault scene, 200 steps, one thread, {solver_repeat} alternated runs each (median ms/step):");
        for (k, v) in variants.iter().enumerate() {
            let m = median(ms[k].clone());
            let runs: Vec<String> = ms[k].iter().map(|x| format!("{x:.2}")).collect();
            println!("  {v:>10}: {m:7.2} ms/step ({:+.1} % vs off)  runs {}", 100.0 * (m / base - 1.0), runs.join(" "));
            rows.push(serde_json::json!({"case": format!("solver-{v}"), "ms_per_step": ms[k], "median": m, "ratio_to_off": m / base}));
        }
    }
    if let Some(p) = json {
        let text = serde_json::to_string_pretty(&rows).expect("rows serialise");
        std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}
