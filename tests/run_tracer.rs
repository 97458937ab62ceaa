//! Running scenes of the example plugin end to end: exact decay, conservation, every output
//! file, bit-for-bit restart, schedule shuffling and the command line.

use pfem::core::D2;
use pfem::core::output::checkpoint::{Checkpoint, scene_hash};
use pfem::core::run::{RunOptions, Status, run_scene};
use pfem::core::scene::Scene;
mod common;

use common::tmp;
use std::path::Path;

fn scene(extra: &str, fields: &str) -> String {
    format!(
        r#"dim = 2
h = 0.05
[time]
end = 0.5
dt = 0.01
{extra}
[materials.m]
density = 1.0
[[bodies]]
kind = "fluid"
material = "m"
box = {{ min = [0.0, 0.0], max = [1.0, 1.0] }}
[[regions]]
ball = {{ center = [0.5, 0.5], radius = 0.25 }}
values = {{ a = 1.0 }}
{fields}
[[probes]]
name = "a_mean"
kind = "mean"
attribute = "a"
[[probes]]
name = "a_center"
kind = "point"
attribute = "a"
at = [0.5, 0.5]
[[probes]]
name = "area"
kind = "volume"
"#
    )
}

const DECAY: &str = "[[fields]]\ntype = \"tracer\"\nname = \"a\"\nattribute = \"a\"\ndecay_rate = 2.0\ninitial = 1.0\n";

fn load(dir: &Path, text: &str) -> Scene {
    pfem::link_plugins();
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    Scene::load(&path).unwrap()
}

fn read_probes(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join("probes.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    (header, rows)
}

#[test]
fn decay_is_exact_and_every_output_file_is_written() {
    let dir = tmp("decay");
    let s = load(&dir, &scene("[output]\nframes_every = 0.1\n[remesh]\nevery = 5\n", DECAY));
    let out = dir.join("out");
    let r = run_scene(&s, RunOptions::new(&out)).unwrap();
    assert_eq!(r.status, Status::Completed);
    let (header, rows) = read_probes(&out);
    assert_eq!(header, ["time", "a_mean", "a_center", "area"]);
    assert_eq!(rows.len(), 51, "one row per step plus t = 0");
    for row in &rows {
        let exact = (-2.0 * row[0]).exp();
        assert!((row[1] - exact).abs() < 1e-12 && (row[2] - exact).abs() < 1e-12, "{row:?} vs {exact}");
    }
    // Summary with the documented keys.
    let sm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in ["steps", "remeshes", "wall_seconds", "phase_seconds", "particles", "volume", "fields"] {
        assert!(sm.get(k).is_some(), "summary.json has `{k}`");
    }
    for k in ["remesh", "assemble", "solve", "couple", "output"] {
        assert!(sm["phase_seconds"].get(k).is_some(), "phase `{k}`");
    }
    assert_eq!(sm["steps"], 50);
    assert_eq!(sm["remeshes"], 11, "the first mesh and every 5th step");
    assert_eq!(sm["particles"]["initial"], 400);
    // Frames at exact output times, listed in the PVD, each a VTU with all attributes.
    let pvd = std::fs::read_to_string(out.join("scene.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 6);
    assert!(pvd.contains("timestep=\"2e-1\""));
    let vtu = std::fs::read_to_string(out.join("frames/scene_5.vtu")).unwrap();
    assert!(vtu.contains("NumberOfPoints=\"400\"") && vtu.contains("Name=\"a\"") && vtu.contains("Name=\"material\""));
    // Nothing half written.
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn diffusion_conserves_the_integral() {
    let dir = tmp("diffusion");
    let f = "[[fields]]\ntype = \"tracer\"\nname = \"a\"\nattribute = \"a\"\ndecay_rate = 0.0\ndiffusivity = 0.005\n";
    let s = load(&dir, &scene("", f));
    let mut b = s.build::<D2>(None).unwrap();
    let integral = |sim: &pfem::core::simulation::Simulation<D2>| {
        let c = sim.world.particles.get(&pfem::core::particles::Attr::<f64>::new("a")).unwrap();
        let pts = sim.world.particles.positions();
        sim.world
            .mesh
            .elements
            .iter()
            .enumerate()
            .map(|(e, s)| sim.world.mesh.measure(pts, e) / 3.0 * s.iter().map(|&v| c[v as usize]).sum::<f64>())
            .sum::<f64>()
    };
    let i0 = integral(&b.sim);
    let peak0 = b.probes[1].value(&b.sim);
    for _ in 0..20 {
        b.sim.step().unwrap();
    }
    let i1 = integral(&b.sim);
    assert!((i1 - i0).abs() < 1e-12 * i0.abs().max(1.0), "{i0} -> {i1}");
    assert!(b.probes[1].value(&b.sim) < peak0, "the peak spreads");
}

/// A checkpoint's simulation state: without wall-clock figures and output bookkeeping (a
/// stopped run writes one more frame, at its stop).
fn state(path: &Path, text: &str) -> Vec<u8> {
    let mut ck = Checkpoint::<D2>::decode(&std::fs::read(path).unwrap(), scene_hash(text)).unwrap();
    ck.times = Default::default();
    ck.output = Default::default();
    ck.encode(0).unwrap()
}

#[test]
fn a_stopped_and_resumed_run_ends_bit_for_bit_where_an_uninterrupted_one_does() {
    let dir = tmp("restart");
    let f = "[[fields]]\ntype = \"tracer\"\nname = \"a\"\nattribute = \"a\"\ndecay_rate = 1.0\ndiffusivity = 0.002\n";
    let text = scene("[output]\nframes_every = 0.25\n[remesh]\nevery = 3\n", f);
    let s = load(&dir, &text);
    let full = dir.join("full");
    run_scene(&s, RunOptions::new(&full)).unwrap();
    let part = dir.join("part");
    let mut o = RunOptions::new(&part);
    o.max_steps = Some(17);
    assert_eq!(run_scene(&s, o).unwrap().status, Status::StepLimit);
    let mut o = RunOptions::new(&part);
    o.resume = Some(part.join("checkpoint.bin"));
    assert_eq!(run_scene(&s, o).unwrap().status, Status::Completed);
    let (a, b) = (state(&full.join("checkpoint.bin"), &text), state(&part.join("checkpoint.bin"), &text));
    assert!(a == b, "the resumed run's state differs from the uninterrupted one");
    assert_eq!(
        std::fs::read_to_string(full.join("probes.csv")).unwrap(),
        std::fs::read_to_string(part.join("probes.csv")).unwrap()
    );
    // A checkpoint of another scene is refused.
    let other = load(&dir, &text.replace("end = 0.5", "end = 0.6"));
    let mut o = RunOptions::new(dir.join("other"));
    o.resume = Some(part.join("checkpoint.bin"));
    let e = run_scene(&other, o).unwrap_err();
    assert!(e.to_string().contains("another scene"), "{e}");
}

#[test]
fn shuffling_independent_fields_does_not_change_the_result() {
    let dir = tmp("shuffle");
    let f = format!(
        "{DECAY}[[fields]]\ntype = \"tracer\"\nname = \"b\"\nattribute = \"b\"\ndecay_rate = 1.0\ndiffusivity = 0.001\ninitial = 0.5\n[[fields]]\ntype = \"tracer\"\nname = \"c\"\nattribute = \"c\"\ndecay_rate = 3.0\n"
    );
    let text = scene("", &f);
    let s = load(&dir, &text);
    let mut states = Vec::new();
    let mut orders = std::collections::BTreeSet::new();
    for seed in [None, Some(1), Some(2), Some(3), Some(7)] {
        let out = dir.join(format!("s{seed:?}"));
        let mut o = RunOptions::new(&out);
        o.shuffle = seed;
        run_scene(&s, o).unwrap();
        states.push(state(&out.join("checkpoint.bin"), &text));
        orders.insert(s.schedule::<D2>(seed).unwrap().to_text());
    }
    assert!(orders.len() > 1, "the seeds gave different orders");
    assert!(states.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn the_command_line_checks_runs_and_reports_errors() {
    let dir = tmp("cli");
    let path = dir.join("scene.toml");
    std::fs::write(&path, scene("", DECAY)).unwrap();
    let pfem = env!("CARGO_BIN_EXE_pfem");
    let run = |args: &[&str]| std::process::Command::new(pfem).args(args).output().unwrap();
    let o = run(&["check", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("decay_rate = 2.0") && text.contains("diffusivity = 0.0"), "defaults filled in:\n{text}");
    let o = run(&["graph", path.to_str().unwrap(), "--dot"]);
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("digraph"));
    let o = run(&["fields"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("field `tracer`"));
    let out = dir.join("out");
    let o = run(&["run", path.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q"]);
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    for k in ["steps", "remeshes", "remesh", "assemble", "solve", "couple", "output"] {
        assert!(stdout.contains(k), "summary table shows `{k}`:\n{stdout}");
    }
    assert!(out.join("summary.json").exists());
    // The default scene runs without arguments.
    let def = dir.join("default");
    let o = run(&["run", "-o", def.to_str().unwrap(), "-q"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A bad scene: exit code 2 and a message naming the file and line.
    std::fs::write(&path, scene("", DECAY).replace("decay_rate", "decay_rat")).unwrap();
    let o = run(&["check", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("scene.toml:") && err.contains("decay_rate"), "{err}");
    // A scene that loads but does not build (its body's mesh file is missing): no live stream
    // is announced and no recording is left behind.
    let text =
        scene("", DECAY).replace("box = { min = [0.0, 0.0], max = [1.0, 1.0] }", "mesh = { file = \"missing.msh\" }");
    std::fs::write(&path, text).unwrap();
    let rec = dir.join("rec.mcap");
    let o = run(&["run", path.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q", "--record", rec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let (stdout, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(err.contains("missing.msh"), "{err}");
    assert!(!stdout.contains("run id"), "a stream announced for a scene that did not build:\n{stdout}");
    assert!(!rec.exists(), "a recording left behind");
    // Nor does a run whose checkpoint to resume from cannot be read.
    std::fs::write(&path, scene("", DECAY)).unwrap();
    let missing = dir.join("missing.bin");
    let o = run(&[
        "run",
        path.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
        "--resume",
        missing.to_str().unwrap(),
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let (stdout, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(err.contains("missing.bin"), "{err}");
    assert!(!stdout.contains("run id"), "a stream announced for a run that did not start:\n{stdout}");
    assert!(!rec.exists(), "a recording left behind by a run that did not start");
}
