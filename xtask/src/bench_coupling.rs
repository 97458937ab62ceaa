//! `cargo xtask bench coupling`: iterations per time step of constant relaxation, Aitken and
//! IQN-ILS on the 1D flexible tube (scenarios/tube.toml, tube_inertial.toml) at relative
//! tolerance 1e-5 on the area and the pressure, for several wall stiffnesses.

use pfem_core::D2;
use pfem_core::scene::Scene;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

#[derive(Serialize)]
struct Row {
    case: String,
    accelerator: String,
    mean_iterations: Option<f64>,
    max_iterations: Option<usize>,
    status: String,
    seconds: f64,
}

fn run(file: &str, edits: &[(String, String)]) -> Result<(f64, usize, Option<String>, f64), String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(file);
    let mut text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    for (a, b) in edits {
        if !text.contains(a.as_str()) {
            return Err(format!("{file}: no `{a}` to replace"));
        }
        text = text.replace(a.as_str(), b);
    }
    let s = Scene::parse(&path, &text).map_err(|e| e.to_string())?;
    let mut b = s.build::<D2>(None).map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let mut err = None;
    while !b.sim.finished() {
        if let Err(e) = b.sim.step() {
            err = Some(e.to_string());
            break;
        }
    }
    let c = &b.sim.coupling[0];
    Ok((
        c.mean(),
        c.max_iterations,
        err.or_else(|| (c.unconverged > 0).then(|| format!("{} steps unconverged", c.unconverged))),
        t0.elapsed().as_secs_f64(),
    ))
}

/// A case: label, scene file, text edits, accelerator name, stiffness.
type Case<'a> = (String, &'a str, Vec<(String, String)>, &'a str, f64);

/// Runs the benchmark.
pub fn bench(json: Option<&Path>) -> Result<(), String> {
    pfem::link_plugins();
    let iqn_c = r#"accelerator = { kind = "iqn-ils", initial_relaxation = 0.01, max_columns = 50, reuse_steps = 8, filter = "qr2", filter_eps = 1e-3 }"#;
    let iqn_a = r#"accelerator = { kind = "iqn-ils", initial_relaxation = 0.05, max_columns = 100, reuse_steps = 8, filter = "qr2", filter_eps = 1e-3 }"#;
    let accels = |iqn: &str, omega: f64| {
        vec![
            (
                format!("constant omega = {omega}"),
                format!("accelerator = {{ kind = \"constant\", omega = {omega} }}"),
                iqn.to_string(),
            ),
            (
                "aitken (max omega 0.5)".to_string(),
                "accelerator = { kind = \"aitken\", max_omega = 0.5 }".to_string(),
                iqn.to_string(),
            ),
            ("iqn-ils".to_string(), iqn.to_string(), iqn.to_string()),
        ]
    };
    let mut rows = Vec::new();
    println!("1D flexible tube, relative tolerance 1e-5 on area and pressure, 100 cells, 100 steps");
    println!("{:<58} {:<24} {:>6} {:>5}  status", "case", "accelerator", "mean", "max");
    let mut cases: Vec<Case> = Vec::new();
    for (label, e) in [
        ("E = 1e4 (c = 94 m/s, as the reference lists)", "10000.0"),
        ("E = 1e5", "1e5"),
        ("E = 1.128e6 (kappa = c/v0 = 100, preCICE run.sh)", "1.128379e6"),
        ("E = 1e7", "1e7"),
    ] {
        cases.push((
            format!("set C, {label}"),
            "scenarios/tube.toml",
            vec![("youngs_modulus = 10000.0".into(), format!("youngs_modulus = {e}"))],
            iqn_c,
            0.1,
        ));
    }
    cases.push(("set A, inertial wall rho_s/rho_f = 1.2".into(), "scenarios/tube_inertial.toml", vec![], iqn_a, 0.05));
    for (case, file, edits, iqn, omega) in &cases {
        for (name, line, base) in accels(iqn, *omega) {
            let mut e = edits.clone();
            e.push((base.clone(), line.clone()));
            let (mean, max, err, secs) = run(file, &e)?;
            let status = err.clone().map_or("converged every step".to_string(), |m| {
                format!("diverged: {}", m.chars().take(70).collect::<String>())
            });
            let ok = err.is_none();
            println!(
                "{:<58} {:<24} {:>6} {:>5}  {}",
                case,
                name,
                if ok { format!("{mean:.2}") } else { "-".into() },
                if ok { max.to_string() } else { "-".into() },
                status
            );
            rows.push(Row {
                case: case.clone(),
                accelerator: name,
                mean_iterations: ok.then_some(mean),
                max_iterations: ok.then_some(max),
                status,
                seconds: secs,
            });
        }
    }
    println!("anchor: preCICE elastic-tube-1d with IQN-ILS, 3.9 iterations per time window (reference 9.5)");
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?;
        pfem_core::output::write_atomic(path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
