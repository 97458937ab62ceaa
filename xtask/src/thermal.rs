//! `cargo xtask validate thermal`: the differentially heated cavity against de Vahl Davis (1983,
//! ../shared/reference/03_de_vahl_davis_cavity.csv): the mean Nusselt number of the hot wall.
//! Writes validation-thermal.json and a picture of the temperature field per Rayleigh number.

use pfem::cases::thermal::cavity;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Serialize)]
struct Row {
    ra: f64,
    n: usize,
    dt: f64,
    end: f64,
    scheme: String,
    nu_hot: f64,
    nu_cold: f64,
    reference: f64,
    deviation: f64,
    particles: usize,
    steps: u64,
    seconds: f64,
}

/// The default output directory.
pub fn default_out() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/thermal")
}

fn reference() -> Result<Vec<(f64, f64)>, String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/reference/03_de_vahl_davis_cavity.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .filter_map(|l| {
            let mut w = l.split(',');
            Some((w.next()?.trim().parse().ok()?, w.next()?.trim().parse().ok()?))
        })
        .collect())
}

/// Runs the cavity for the given Rayleigh numbers and resolutions.
pub fn validate(
    out: &Path,
    ra: &[f64],
    n: &[usize],
    scheme: &str,
    dt_scale: f64,
    end: Option<f64>,
) -> Result<(), String> {
    pfem::link_plugins();
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let refs = reference()?;
    let mut rows = Vec::new();
    for &r in ra {
        let nu_ref = refs
            .iter()
            .find(|x| (x.0 / r - 1.0).abs() < 1e-9)
            .map(|x| x.1)
            .ok_or(format!("no reference for Ra = {r}"))?;
        for (i, &k) in n.iter().enumerate() {
            // The step keeps the particles' motion per step near h / 2 at a quarter of the
            // buoyancy velocity scale alpha / L sqrt(Ra); the stabilisation follows dt.
            let u = 0.25 * r.sqrt();
            let dt = dt_scale * (0.5 / (k as f64 * u)).min(0.01);
            let end = end.unwrap_or(if r >= 1e5 { 0.2 } else { 0.3 });
            let png = (i + 1 == n.len()).then(|| out.join(format!("cavity-ra{r:.0e}.png")));
            let c = cavity(r, k, dt, end, scheme, png.as_deref())?;
            let dev = c.nu_hot / nu_ref - 1.0;
            println!(
                "Ra {r:.0e} h = L/{k:<4} dt {dt:.2e}: Nu hot {:.4} cold {:.4} (de Vahl Davis {nu_ref}: {:+.2} %)  {} particles, {} steps, {:.1} s",
                c.nu_hot,
                c.nu_cold,
                100.0 * dev,
                c.particles,
                c.steps,
                c.seconds
            );
            rows.push(Row {
                ra: r,
                n: k,
                dt,
                end,
                scheme: scheme.to_string(),
                nu_hot: c.nu_hot,
                nu_cold: c.nu_cold,
                reference: nu_ref,
                deviation: dev,
                particles: c.particles,
                steps: c.steps,
                seconds: c.seconds,
            });
            let path = out.join("validation-thermal.json");
            let text = serde_json::to_string_pretty(&rows).expect("rows serialise");
            pfem_core::output::write_atomic(&path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    Ok(())
}
