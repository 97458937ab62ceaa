//! Streaming, monitoring and recording through the `pfem` command (issue 6).

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

fn pfem() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pfem"))
}

fn run_dam_break(out: &Path, steps: u32, extra: &[&str]) -> std::process::Output {
    let o =
        pfem().args(["run", "--quiet", "--max-steps", &steps.to_string(), "-o"]).arg(out).args(extra).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

/// The probes table: column names and rows of numbers.
fn probes(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join("probes.csv")).unwrap();
    let mut lines = text.lines();
    let names = lines.next().unwrap().split(',').map(String::from).collect();
    (names, lines.map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect())
}

#[test]
fn a_recording_has_every_step_and_the_frames_the_run_wrote() {
    let dir = common::tmp("record");
    let file = dir.join("run.mcap");
    run_dam_break(&dir.join("out"), 30, &["--no-stream", "--record", file.to_str().unwrap()]);
    let rec = pfem::core::stream::mcap::read(&file).unwrap();
    // One diagnostics message per step, 0 to 30, in order.
    let steps: Vec<u64> = rec.diagnostics.iter().map(|h| h.step).collect();
    assert_eq!(steps, (0..=30).collect::<Vec<u64>>());
    // As many particle frames as VTU frames, at the same times.
    let vtus = std::fs::read_dir(dir.join("out/frames")).unwrap().count();
    assert_eq!(rec.frames.len(), vtus);
    // The last frame is the run's final state: particle count from summary.json, and the
    // volume of the last probe row (probes.csv writes shortest round-trip decimals).
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap();
    let last = rec.frames.last().unwrap();
    assert_eq!(last.header.particles as u64, summary["particles"]["final"].as_u64().unwrap());
    assert_eq!(last.header.step, 30);
    let (names, table) = probes(&dir.join("out"));
    let vcol = names.iter().position(|n| n == "volume").unwrap();
    let row = table.last().unwrap();
    assert_eq!(row[0], last.header.time);
    assert_eq!(row[vcol], last.header.volume);
    // Every array has one value per particle and component; positions lie in the tank.
    let (pos, dim) = last.array("position").unwrap();
    assert_eq!((pos.len(), dim), (2 * last.header.particles, 2));
    assert!(pos.iter().all(|x| x.is_finite() && (-0.1..0.7).contains(x)));
    for (a, v) in last.header.arrays.iter().zip(&last.arrays) {
        assert_eq!(v.len(), a.components * last.header.particles, "{}", a.name);
    }
    // Replay reads it back.
    let o = pfem().args(["replay", "--lines", "--speed", "0"]).arg(&file).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(text.lines().count(), 31, "{text}");
    assert!(text.lines().last().unwrap().starts_with("step     30"), "{text}");
}

#[test]
fn the_recording_opens_with_the_python_mcap_reader() {
    // Foxglove's own reader (`pip install mcap`, done by .ci/run): topics, schemas and the
    // point clouds' byte layout.
    let dir = common::tmp("record-py");
    let file = dir.join("run.mcap");
    run_dam_break(&dir.join("out"), 5, &["--no-stream", "--record", file.to_str().unwrap()]);
    let script = r#"
import sys, json, base64
from mcap.reader import make_reader
counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/particles":
            assert schema.name == "foxglove.PointCloud" and schema.encoding == "jsonschema"
            m = json.loads(message.data)
            data = base64.b64decode(m["data"])
            assert len(data) % m["point_stride"] == 0 and len(data) > 0
            assert [f["name"] for f in m["fields"]][:3] == ["x", "y", "z"]
        if channel.topic == "/diagnostics":
            assert schema.name == "pfem.Diagnostics"
            json.loads(message.data)["step"]
print(json.dumps(counts, sort_keys=True))
"#;
    let o = Command::new("python3").arg("-c").arg(script).arg(&file).output().expect("python3");
    assert!(o.status.success(), "python mcap reader: {}", String::from_utf8_lossy(&o.stderr));
    let counts: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // Diagnostics for the 6 steps (0 to 5); the 2 particle frames (t = 0 and the end) as a
    // point cloud and a raw frame each.
    assert_eq!(counts["/particles"], 2, "{counts}");
    assert_eq!(counts["/frames"], 2, "{counts}");
    assert_eq!(counts["/diagnostics"], 6, "{counts}");
}

#[test]
fn killing_a_monitor_mid_run_leaves_the_results_bit_identical() {
    let dir = common::tmp("kill");
    let alone = dir.join("alone");
    run_dam_break(&alone, 120, &["--no-stream"]);
    let watched = dir.join("watched");
    let mut run = pfem()
        .args(["run", "--quiet", "--max-steps", "120", "-o"])
        .arg(&watched)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(run.stdout.take().unwrap());
    let mut id = None;
    let mut line = String::new();
    while out.read_line(&mut line).unwrap() > 0 {
        if let Some(rest) = line.strip_prefix("run id") {
            id = rest.split_whitespace().next().map(String::from);
            break;
        }
        line.clear();
    }
    let id = id.expect("the run prints its id");
    let mut monitor = pfem().args(["monitor", "--lines", "--wait", "20", &id]).stdout(Stdio::piped()).spawn().unwrap();
    // Wait until the monitor has received a few steps, then kill -9 it.
    let mut mon_out = BufReader::new(monitor.stdout.take().unwrap());
    let mut seen = 0;
    let mut l = String::new();
    while seen < 5 && mon_out.read_line(&mut l).unwrap() > 0 {
        if l.starts_with("step") {
            seen += 1;
        }
        l.clear();
    }
    assert_eq!(seen, 5, "the monitor received steps");
    monitor.kill().unwrap();
    monitor.wait().unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut out, &mut rest).unwrap();
    assert!(run.wait().unwrap().success(), "{rest}");
    assert!(rest.contains("status      step-limit"), "{rest}");
    // Bit-identical results: probes, every VTU frame.
    assert_eq!(std::fs::read(alone.join("probes.csv")).unwrap(), std::fs::read(watched.join("probes.csv")).unwrap());
    let mut frames: Vec<_> = std::fs::read_dir(alone.join("frames")).unwrap().map(|e| e.unwrap().file_name()).collect();
    frames.sort();
    assert!(frames.len() >= 2);
    for f in frames {
        assert_eq!(
            std::fs::read(alone.join("frames").join(&f)).unwrap(),
            std::fs::read(watched.join("frames").join(&f)).unwrap(),
            "{f:?}"
        );
    }
}

/// Times of the frames a run wrote (its PVD collection).
fn frame_times(out: &Path) -> Vec<f64> {
    let pvd = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "pvd"))
        .expect("a .pvd collection");
    let text = std::fs::read_to_string(pvd).unwrap();
    text.split("timestep=\"").skip(1).map(|s| s.split('"').next().unwrap().parse().unwrap()).collect()
}

/// Width and height of a PNG (its IHDR chunk), after checking the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |k: usize| u32::from_be_bytes(bytes[k..k + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn monitors_wait_for_a_named_run_ask_for_its_latest_state_and_write_pngs() {
    let dir = common::tmp("wait");
    let id = format!("wait-test-{}", std::process::id());
    let png = dir.join("png");
    // The monitor starts first and waits for the run.
    let monitor = pfem()
        .args(["monitor", "--lines", "--wait", "60", "--color", "velocity", "--png"])
        .arg(&png)
        .arg(&id)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A second monitor watches the same run.
    let second = pfem().args(["monitor", "--lines", "--wait", "60", &id]).stdout(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let out = dir.join("out");
    // Long enough (2-3 s) for the monitors to attach mid-run even on a loaded machine: an
    // attach at the last step gets the final frame, which the run writes too (seen once under
    // the full suite with 60 steps).
    run_dam_break(&out, 150, &["--run-id", &id]);
    let o2 = second.wait_with_output().unwrap();
    assert!(o2.status.success());
    assert!(String::from_utf8_lossy(&o2.stdout).lines().any(|l| l.starts_with("step    150 ")), "the last step");
    let o = monitor.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    // Particle frames the monitor received: (step, time).
    let frames: Vec<(u64, f64)> = text
        .lines()
        .filter(|l| l.contains("[frame:"))
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            (w[1].parse().unwrap(), w[3].parse().unwrap())
        })
        .collect();
    assert!(frames.len() >= 2, "{text}");
    // The answer to the request on attach: a frame at a time the run wrote none.
    let written = frame_times(&out);
    let asked: Vec<_> =
        frames.iter().filter(|(_, t)| written.iter().all(|w| (w - t).abs() > 1e-9 * w.max(1e-3))).collect();
    assert!(!asked.is_empty(), "no frame between output times; frames {frames:?}, written {written:?}");
    // One PNG per frame received, named by step, with the colour bar beside the domain.
    for (step, _) in &frames {
        let bytes = std::fs::read(png.join(format!("frame_{step:07}.png"))).unwrap();
        let (w, h) = png_size(&bytes);
        assert_eq!(w, 1100);
        assert!((200..2000).contains(&h), "{h}");
    }
    let pngs = std::fs::read_dir(&png).unwrap().count();
    assert_eq!(pngs, frames.iter().map(|f| f.0).collect::<std::collections::BTreeSet<_>>().len());
}

#[test]
fn a_run_id_must_be_a_service_name_and_not_taken_by_a_live_run() {
    let o = pfem().args(["run", "--quiet", "--max-steps", "1", "--no-stream", "--run-id", "a/b"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--run-id \"a/b\""), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = common::tmp("taken");
    let id = format!("taken-test-{}", std::process::id());
    let mut first = pfem()
        .args(["run", "--quiet", "--max-steps", "400", "--run-id", &id, "-o"])
        .arg(dir.join("first"))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(first.stdout.take().unwrap());
    let mut line = String::new();
    while out.read_line(&mut line).unwrap() > 0 && !line.starts_with("run id") {
        line.clear();
    }
    // The second run goes on without a stream and says why.
    let second = run_dam_break(&dir.join("second"), 1, &["--run-id", &id]);
    first.kill().unwrap();
    first.wait().unwrap();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("another run streams under this id"), "{err}");
}
