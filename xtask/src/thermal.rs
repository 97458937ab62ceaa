//! `cargo xtask validate thermal`: the differentially heated cavity against de Vahl Davis (1983,
//! ../shared/reference/03_de_vahl_davis_cavity.csv): the mean Nusselt number of the hot wall.
//! Writes validation-thermal.json and a picture of the temperature field per Rayleigh number.

use pfem::cases::thermal::CavityCase;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Serialize)]
struct Row {
    ra: f64,
    n: usize,
    dt: f64,
    end: f64,
    scheme: String,
    fluid_extra: String,
    bulk_modulus: f64,
    nu_hot: f64,
    nu_cold: f64,
    nu_hot_mean: f64,
    nu_cold_mean: f64,
    nu_hot_sd: f64,
    reference: f64,
    deviation: f64,
    /// The tolerance at this Ra (1 % at 1e3 and 1e4, 2 % at 1e5, 3 % at 1e6).
    target: f64,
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

/// How the cavity is run: the scheme, the fluid's `passes` (fractional step), a factor on the
/// step rule and the end time (None: the rule's).
pub struct Options {
    /// Fluid scheme.
    pub scheme: String,
    /// The fractional step's pressure-velocity passes (None: the field's default).
    pub passes: Option<String>,
    /// Factor on the step rule.
    pub dt_scale: f64,
    /// End time in L^2 / alpha.
    pub end: Option<f64>,
}

/// The tolerance on Nu at Rayleigh number `ra`.
fn target(ra: f64) -> f64 {
    match ra {
        r if r <= 1e4 => 0.01,
        r if r <= 1e5 => 0.02,
        _ => 0.03,
    }
}

/// Runs the cavity for the given Rayleigh numbers and resolutions. The deviation is that of the
/// hot wall's Nu averaged over the last tenth of the run.
pub fn validate(out: &Path, ra: &[f64], n: &[usize], o: &Options) -> Result<(), String> {
    if o.passes.is_some() && o.scheme != "fractional-step" {
        return Err(format!("--passes is a fractional-step option, and the scheme is {}", o.scheme));
    }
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
            let mut case = CavityCase::new(r, k);
            case.dt *= o.dt_scale;
            case.end = o.end.unwrap_or(case.end);
            case.scheme = o.scheme.clone();
            if let Some(p) = &o.passes {
                case.fluid_extra = format!("passes = {}", crate::fluid::toml_value(p));
            }
            let png = (i + 1 == n.len()).then(|| out.join(format!("cavity-ra{r:.0e}.png")));
            let c = case.run(png.as_deref())?;
            let dev = c.nu_hot_mean / nu_ref - 1.0;
            let target = target(r);
            println!(
                "Ra {r:.0e} h = L/{k:<4} dt {:.2e}: Nu hot {:.4} (sd {:.4}) cold {:.4} over the last tenth, last {:.4} (de Vahl Davis {nu_ref}: {:+.2} %, {} the {} % target)  {} particles, {} steps, {:.1} s",
                case.dt,
                c.nu_hot_mean,
                c.nu_hot_sd,
                c.nu_cold_mean,
                c.nu_hot,
                100.0 * dev,
                if dev.abs() <= target { "within" } else { "outside" },
                100.0 * target,
                c.particles,
                c.steps,
                c.seconds
            );
            rows.push(Row {
                ra: r,
                n: k,
                dt: case.dt,
                end: case.end,
                scheme: case.scheme.clone(),
                fluid_extra: case.fluid_extra.clone(),
                bulk_modulus: case.bulk_modulus,
                nu_hot: c.nu_hot,
                nu_cold: c.nu_cold,
                nu_hot_mean: c.nu_hot_mean,
                nu_cold_mean: c.nu_cold_mean,
                nu_hot_sd: c.nu_hot_sd,
                reference: nu_ref,
                deviation: dev,
                target,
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
