//! The thermal field, its couplers and the CoolProp tables (issue 5).
#![cfg(feature = "thermal")]

mod common;

use pfem::cases::thermal::{conduction_error, conduction_time_error, erfc, orders};

#[test]
fn erfc_matches_tabulated_values() {
    // Abramowitz and Stegun, table 7.1.
    for (x, v) in [
        (0.0, 1.0),
        (0.5, 0.4795001221869535),
        (1.0, 0.15729920705028513),
        (2.0, 0.004677734981047266),
        (3.0, 2.209049699858544e-5),
        (4.5, 1.966160441542887e-10),
    ] {
        assert!((erfc(x) - v).abs() <= 1e-12 * v, "erfc({x}) = {} vs {v}", erfc(x));
    }
}

#[test]
fn conduction_converges_at_second_order_in_h_and_at_the_scheme_order_in_dt() {
    pfem::link_plugins();
    let hs = [0.1, 0.05, 0.025];
    let eh: Vec<f64> = hs.iter().map(|&h| conduction_error(h, 1e-4, 0.5).unwrap()).collect();
    let dts = [0.01, 0.005, 0.0025];
    let e1: Vec<f64> = dts.iter().map(|&dt| conduction_time_error(0.025, dt, 1.0, 1e-5).unwrap()).collect();
    let e2: Vec<f64> = dts.iter().map(|&dt| conduction_time_error(0.025, dt, 0.5, 1e-5).unwrap()).collect();
    eprintln!("h: {eh:?} orders {:?}", orders(&eh));
    eprintln!("dt, theta = 1: {e1:?} orders {:?}", orders(&e1));
    eprintln!("dt, theta = 0.5: {e2:?} orders {:?}", orders(&e2));
    // Measured: h 2.01, 1.98; theta = 1: 0.95, 0.98; theta = 0.5: 1.82, 2.06.
    assert!(orders(&eh).iter().all(|o| (1.9..2.1).contains(o)), "{eh:?}");
    assert!(orders(&e1).iter().all(|o| (0.9..1.1).contains(o)), "{e1:?}");
    assert!(orders(&e2).iter().all(|o| (1.75..2.25).contains(o)), "{e2:?}");
    // And the level: 1e-4 of the 1 K step at h = L/80 (measured 1.0e-4).
    assert!(eh[2] < 1.2e-4, "{eh:?}");
}

#[test]
fn the_committed_coolprop_tables_are_what_coolprop_gives_now() {
    // Regenerates every table with Python CoolProp (`.ci/run` installs coolprop 8.0.0) and
    // compares byte for byte: a stale table (new CoolProp, new fluid in a scene) fails here.
    let mut stale = Vec::new();
    for (path, text) in pfem::tables::expected().unwrap() {
        if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
            stale.push(path.display().to_string());
        }
    }
    assert!(stale.is_empty(), "stale tables (run `cargo xtask coolprop-tables`): {stale:?}");
}

fn parse(text: &str) -> Result<pfem::core::scene::Scene, String> {
    pfem::link_plugins();
    pfem::core::scene::Scene::parse(std::path::Path::new("materials.toml"), text).map_err(|e| format!("{e:?}"))
}

const BOX: &str = "dim = 2\nh = 0.1\n[time]\nend = 1.0\ndt = 0.1\n";

#[test]
fn a_material_naming_a_fluid_takes_the_tables_constants_and_keeps_its_own() {
    let s = parse(&format!(
        "{BOX}[materials.hot]\nfluid = \"Water\"\ntemperature = 350.0\nviscosity = 4e-4\n[[bodies]]\nkind = \"fluid\"\nmaterial = \"hot\"\nbox = {{ min = [0.0, 0.0], max = [1.0, 1.0] }}\n"
    ))
    .unwrap();
    let m = &s.spec.materials["hot"];
    let table = pfem::core::properties::table("Water").unwrap().at(350.0).unwrap();
    assert_eq!(m.density, Some(table.density));
    assert_eq!(m.conductivity, Some(table.conductivity));
    assert_eq!(m.heat_capacity, Some(table.heat_capacity));
    // Given: kept, and 8.6 % off CoolProp's 3.685e-4 Pa s, so a warning at its line.
    assert_eq!(m.viscosity, Some(4e-4));
    assert!((table.viscosity - 3.685e-4).abs() < 1e-6, "{table:?}");
    assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
    assert!(
        s.warnings[0].contains("materials.hot.viscosity") && s.warnings[0].contains("materials.toml:9"),
        "{:?}",
        s.warnings
    );
}

#[test]
fn check_warns_when_a_constant_is_off_the_table_and_unknown_fluids_are_refused() {
    // Named like a tabled fluid, no temperature: compared at 20 C, and said so.
    let s = parse(&format!("{BOX}[materials.water]\ndensity = 1100.0\nviscosity = 1.002e-3\n")).unwrap();
    assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
    assert!(
        s.warnings[0].contains("materials.water.density = 1100") && s.warnings[0].contains("assumed"),
        "{:?}",
        s.warnings
    );
    // The default scene's water is right.
    let (name, text) = pfem::DEFAULT_SCENE;
    let s = pfem::core::scene::Scene::parse(std::path::Path::new(name), text).unwrap();
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    let e = parse(&format!("{BOX}[materials.w]\nfluid = \"Watr\"\ntemperature = 300.0\n")).unwrap_err();
    assert!(e.contains("materials.w.fluid") && e.contains("Water"), "{e}");
    let e = parse(&format!("{BOX}[materials.w]\nfluid = \"Water\"\n")).unwrap_err();
    assert!(e.contains("needs `temperature`"), "{e}");
    let e = parse(&format!("{BOX}[materials.w]\nfluid = \"Water\"\ntemperature = 500.0\n")).unwrap_err();
    assert!(e.contains("materials.w.temperature") && e.contains("outside the Water table"), "{e}");
    // Through the command.
    let dir = common::tmp("check-warn");
    let file = dir.join("warn.toml");
    std::fs::write(&file, format!("{BOX}[materials.water]\ndensity = 1100.0\n")).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pfem")).arg("check").arg(&file).output().unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("warning:") && err.contains("warn.toml:7: materials.water.density"), "{err}");
}

#[test]
fn a_fluid_only_scene_allocates_no_temperature() {
    let s = parse(pfem::DEFAULT_SCENE.1).unwrap();
    let b = s.build::<pfem::core::D2>(None).unwrap();
    let names: Vec<String> = b.sim.world.particles.attributes().iter().map(|a| a.name.to_string()).collect();
    assert!(!names.iter().any(|n| n.contains("temperature") || n.contains("buoyancy")), "{names:?}");
    assert!(names.iter().any(|n| n == "velocity"), "{names:?}");
}

/// First-order upwind (donor cell) transport with explicit central diffusion on a grid of
/// spacing `h`, zero-flux sides: the Eulerian reference of the hot spot. Nodes sit at
/// `(i + 1/2) h` like the particles of a body, the spot is the same disc, the step is half the
/// advective limit. Returns the peak excess at `end`.
fn upwind_hot_spot(h: f64, u: f64, alpha: f64, radius: f64, center: [f64; 2], size: [f64; 2], end: f64) -> f64 {
    let (nx, ny) = ((size[0] / h).round() as usize, (size[1] / h).round() as usize);
    let mut t = vec![0.0; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let (x, y) = ((i as f64 + 0.5) * h, (j as f64 + 0.5) * h);
            if (x - center[0]).powi(2) + (y - center[1]).powi(2) <= radius * radius {
                t[j * nx + i] = 1.0;
            }
        }
    }
    let dt = (0.5 * h / u).min(0.2 * h * h / alpha);
    let steps = (end / dt).round() as usize;
    let (c, f) = (u * dt / h, alpha * dt / (h * h));
    let mut next = t.clone();
    for _ in 0..steps {
        for j in 0..ny {
            for i in 0..nx {
                let at = |i: usize, j: usize| t[j * nx + i];
                let k = j * nx + i;
                let west = if i > 0 { at(i - 1, j) } else { at(i, j) };
                let east = if i + 1 < nx { at(i + 1, j) } else { at(i, j) };
                let south = if j > 0 { at(i, j - 1) } else { at(i, j) };
                let north = if j + 1 < ny { at(i, j + 1) } else { at(i, j) };
                next[k] = t[k] - c * (t[k] - west) + f * (west + east + south + north - 4.0 * t[k]);
            }
        }
        std::mem::swap(&mut t, &mut next);
    }
    t.iter().fold(0.0, |a: f64, &b| a.max(b))
}

#[test]
fn a_hot_spot_carried_over_ten_diameters_keeps_its_peak() {
    pfem::link_plugins();
    let (moving, n) = pfem::cases::thermal::hot_spot(false).unwrap();
    let (resting, _) = pfem::cases::thermal::hot_spot(true).unwrap();
    // Physical diffusion alone: the centre of a disc of radius R keeps 1 - exp(-R^2 / (4 alpha t)).
    let (r, alpha, t) = (0.05f64, 1e-4, 1.0);
    let exact = 1.0 - (-r * r / (4.0 * alpha * t)).exp();
    let upwind = upwind_hot_spot(0.01, 1.0, alpha, r, [0.15, 0.1], [1.3, 0.2], t);
    eprintln!(
        "hot spot after 10 diameters ({n} particles, h = d/10): PFEM {moving:.4}, PFEM at rest {resting:.4}, exact centre {exact:.4}, upwind {upwind:.4}"
    );
    // Measured: PFEM 0.9935, at rest 0.9933, exact centre 0.9981, upwind 0.4934. Moving and at
    // rest differ only because each remesh picks the diagonals of the lattice's squares anew
    // (co-circular points; the translated positions round differently).
    assert!(moving <= 1.0 + 1e-12, "maximum principle: {moving}");
    assert!(moving > 0.99, "{moving}");
    assert!((moving - resting).abs() < 1e-3, "carrying the spot adds no diffusion: {moving} vs {resting}");
    assert!(upwind < 0.6, "the Eulerian reference smears the spot: {upwind}");
}

#[test]
fn the_heated_cavity_at_ra_1e3_gives_de_vahl_davis_nusselt_number() {
    // ../shared/reference/03_de_vahl_davis_cavity.csv: Nu = 1.118 at Ra = 1e3 (benchmark accuracy
    // 0.1 %). h = L/40, dt = 1.58e-3 (cargo xtask validate thermal's rule), to t = 0.3 L^2/alpha.
    // Measured: 1.1158 hot and cold (-0.20 %; 1.1154 over the last tenth), at L/20 1.1113
    // (-0.60 %). (1.1167 and 1.1125 before last session's remeshing changes picked other
    // diagonals in the lattice's co-circular squares; 1.1145 and 1.1033 before the alpha shape
    // kept the cavity's corner cells.)
    pfem::link_plugins();
    let c = pfem::cases::thermal::CavityCase::new(1e3, 40).run(None).unwrap();
    eprintln!("{c:?}");
    assert!((c.nu_hot / 1.118 - 1.0).abs() < 0.01, "{c:?}");
    assert!((c.nu_cold / c.nu_hot - 1.0).abs() < 1e-3, "steady: the heat in is the heat out: {c:?}");
    // Nearly steady over the last tenth: its mean is the last value, and it hardly varies.
    assert!((c.nu_hot_mean / c.nu_hot - 1.0).abs() < 1e-3 && c.nu_hot_sd < 1e-3 * c.nu_hot, "{c:?}");
    assert!(c.volume_change.abs() < 1e-3, "{c:?}");
}

fn run_to_end(text: &str) -> Result<pfem::core::scene::build::Built<pfem::core::D2>, String> {
    let s = parse(text)?;
    let mut b = s.build::<pfem::core::D2>(None).map_err(|e| e.to_string())?;
    while !b.sim.finished() {
        b.sim.step().map_err(|e| e.to_string())?;
    }
    Ok(b)
}

fn temperatures(b: &pfem::core::scene::build::Built<pfem::core::D2>) -> Vec<f64> {
    b.sim.world.particles.get(&pfem::core::particles::Attr::<f64>::new("temperature")).unwrap().to_vec()
}

/// Materials `a` and `b` of [`strip`] with unit density, capacity and conductivity, at 300 K.
const UNIT_MATERIALS: &str = "[materials.a]\ndensity = 1.0\nheat_capacity = 1.0\nconductivity = 1.0\ntemperature = 300.0\n[materials.b]\ndensity = 1.0\nheat_capacity = 1.0\nconductivity = 1.0\ntemperature = 300.0\n";

/// Steps `b` twice: the energy change over the second step of its field `field` (the thermal
/// one) and that field's figures after it (the first step settles the mesh).
fn second_step_energy(
    b: &mut pfem::core::scene::build::Built<pfem::core::D2>,
    field: usize,
) -> (f64, std::collections::BTreeMap<String, f64>) {
    b.sim.step().unwrap();
    let e1 = b.sim.fields[field].figures()["energy"];
    b.sim.step().unwrap();
    let fig = b.sim.fields[field].figures();
    (fig["energy"] - e1, fig)
}

/// A solid strip [0, 1] x [0, 0.1] at h = 0.025 (particles every h from 0), material `a` up to
/// x = 0.475 and `b` from x = 0.5, with the given materials table and field extras.
fn strip(dt: f64, steps: u32, materials: &str, field: &str) -> String {
    format!(
        "dim = 2\nh = 0.025\n[time]\nend = {}\ndt = {dt}\n[output]\nvtu = false\n{materials}\n[[bodies]]\nkind = \"solid\"\nmaterial = \"a\"\nbox = {{ min = [-0.0125, -0.0125], max = [0.5, 0.1125] }}\n[[bodies]]\nkind = \"solid\"\nmaterial = \"b\"\nbox = {{ min = [0.4875, -0.0125], max = [1.0125, 0.1125] }}\n[[fields]]\ntype = \"thermal\"\n{field}\n",
        dt * steps as f64
    )
}

const ENDS: &str = "[[fields.boundary]]\nname = \"left\"\nkind = \"temperature\"\ntemperature = 400.0\nbox = { min = [-1.0, -1.0], max = [0.006, 1.0] }\n[[fields.boundary]]\nname = \"right\"\nkind = \"temperature\"\ntemperature = 300.0\nbox = { min = [0.994, -1.0], max = [2.0, 1.0] }\n";

#[test]
fn fourier_numbers_far_above_one_stay_bounded() {
    // dt = 100 s on h = 0.025 m with alpha = 1: Fourier number 1.6e5.
    for theta in [1.0, 0.5] {
        let b = run_to_end(&strip(100.0, 5, UNIT_MATERIALS, &format!("theta = {theta}\n{ENDS}"))).unwrap();
        let t = temperatures(&b);
        assert!(t.iter().all(|x| x.is_finite()), "theta {theta}");
        if theta == 1.0 {
            // Backward Euler with the lumped capacity keeps the maximum principle and lands on
            // the steady linear profile.
            assert!(t.iter().all(|&x| (300.0 - 1e-9..=400.0 + 1e-9).contains(&x)), "{t:?}");
            let xs: Vec<f64> = b.sim.world.particles.positions().iter().map(|p| p[0]).collect();
            for (x, v) in xs.iter().zip(&t) {
                assert!((v - (400.0 - 100.0 * x)).abs() < 1e-6, "x {x}: {v}");
            }
        } else {
            // Crank-Nicolson rings (amplification -1 for the stiff modes) but stays bounded.
            assert!(t.iter().all(|&x| (200.0..=500.0).contains(&x)), "{t:?}");
        }
    }
}

#[test]
fn conductivity_varying_by_1e6_gives_the_series_resistance_flux() {
    // Left k = 1e3, right k = 1e-3, the interface midway between the two bodies' particle rows
    // (x = 0.4875): q = dT / (L1/k1 + L2/k2) at steady state.
    let mats = "[materials.a]\ndensity = 1.0\nheat_capacity = 1.0\nconductivity = 1e3\ntemperature = 300.0\n[materials.b]\ndensity = 1.0\nheat_capacity = 1.0\nconductivity = 1e-3\ntemperature = 300.0\n";
    let b = run_to_end(&strip(1e6, 3, mats, ENDS)).unwrap();
    let t = temperatures(&b);
    assert!(t.iter().all(|x| x.is_finite() && (300.0 - 1e-6..=400.0 + 1e-6).contains(x)));
    let fig = b.sim.fields[0].figures();
    let (q_in, q_out) = (fig["heat_flow.left"], -fig["heat_flow.right"]);
    // The elements between the rows mix both materials (harmonic mean of k over their nodes).
    let exact_continuum = 100.0 / (0.4875 / 1e3 + 0.5125 / 1e-3) * 0.1;
    eprintln!("heat flow in {q_in:.6e} out {q_out:.6e}, continuum {exact_continuum:.6e}");
    assert!((q_in / q_out - 1.0).abs() < 1e-6, "steady: {q_in} vs {q_out}");
    // Measured: +0.22 %.
    assert!((q_in / exact_continuum - 1.0).abs() < 5e-3, "{q_in} vs {exact_continuum}");
}

#[test]
fn radiation_at_2000_k_converges_and_balances_the_energy() {
    // A block at 2000 K radiating (emissivity 1) to 300 K surroundings, k large (uniform T):
    // each backward-Euler step must satisfy C (T1 - T0) / dt = -sigma A (T1^4 - 300^4).
    let mats = "[materials.a]\ndensity = 1.0\nheat_capacity = 1000.0\nconductivity = 1e4\ntemperature = 2000.0\n[materials.b]\ndensity = 1.0\nheat_capacity = 1000.0\nconductivity = 1e4\ntemperature = 2000.0\n";
    let rad = "[[fields.boundary]]\nkind = \"radiation\"\nemissivity = 1.0\ntemperature = 300.0\n";
    let one = run_to_end(&strip(1.0, 1, mats, rad)).unwrap();
    let t1 = temperatures(&one);
    let mean = t1.iter().sum::<f64>() / t1.len() as f64;
    let spread = t1.iter().fold(0.0f64, |a, &x| a.max((x - mean).abs()));
    assert!(spread < 1e-3 * mean, "uniform: {spread}");
    let (area, perimeter) = (1.0 * 0.1, 2.0 * (1.0 + 0.1));
    let sigma = pfem_thermal::field::SIGMA;
    let lhs = area * 1000.0 * (mean - 2000.0) / 1.0;
    let rhs = -sigma * perimeter * (mean.powi(4) - 300f64.powi(4));
    assert!((lhs / rhs - 1.0).abs() < 1e-3, "{lhs} vs {rhs}");
    // Huge steps: still converges, never below the surroundings, cools monotonically.
    let long = run_to_end(&strip(1e5, 20, mats, rad)).unwrap();
    let t = temperatures(&long);
    assert!(t.iter().all(|&x| (300.0 - 1e-6..2000.0).contains(&x)), "{:?}", &t[..4]);
}

/// A pool of water at 300 K (h = 0.01) from y = `water_from` to 0.1 m and x = 0 to 0.2 m, in a
/// tank of wall particles, run to `end` in steps of 0.01 s; `extra` adds tables (materials,
/// bodies, regions, fields, couplers).
fn water_tank(end: f64, water_from: f64, extra: &str) -> String {
    format!(
        r#"
dim = 2
h = 0.01
gravity = [0.0, -9.81]
[time]
end = {end}
dt = 0.01
[output]
vtu = false
[materials.water]
fluid = "Water"
temperature = 300.0
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [0.005, {water_from}], max = [0.195, 0.105] }}
[[bodies]]
kind = "wall"
material = "water"
box = {{ min = [-0.015, -0.015], max = [0.005, 0.2] }}
[[bodies]]
kind = "wall"
material = "water"
box = {{ min = [0.195, -0.015], max = [0.215, 0.2] }}
[[bodies]]
kind = "wall"
material = "water"
box = {{ min = [0.005, -0.015], max = [0.195, 0.005] }}
{extra}"#
    )
}

#[test]
fn a_solid_body_only_conducts_under_a_fluid_at_rest() {
    // A hot solid slab (310 K) under a pool of water (300 K) in a tank: the solid's particles
    // do not move, the water stays at rest (no buoyancy coupler), heat flows up into it.
    let text = water_tank(
        0.2,
        0.045,
        r#"[materials.steel]
density = 7850.0
heat_capacity = 490.0
conductivity = 45.0
temperature = 310.0
[[bodies]]
kind = "solid"
material = "steel"
box = { min = [0.005, 0.005], max = [0.195, 0.045] }
[[fields]]
type = "fluid"
[[fields]]
type = "thermal"
"#,
    );
    let s = parse(&text).unwrap();
    let mut b = s.build::<pfem::core::D2>(None).unwrap();
    let solid: Vec<usize> = (0..b.sim.world.particles.len())
        .filter(|&i| b.sim.world.particles.flags()[i].contains(pfem::core::particles::Flags::SOLID))
        .collect();
    let x0: Vec<_> = solid.iter().map(|&i| b.sim.world.particles.positions()[i]).collect();
    b.sim.step().unwrap();
    let e1 = b.sim.fields[1].figures()["energy"];
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    // Insulated: the energy the slab loses, the water gains (the tank's walls carry none).
    let e = b.sim.fields[1].figures()["energy"];
    assert!((e / e1 - 1.0).abs() < 1e-12, "{e} vs {e1}");
    let p = &b.sim.world.particles;
    for (k, &i) in solid.iter().enumerate() {
        assert_eq!(p.positions()[i], x0[k], "solid particle {i} moved");
    }
    let v = p.get(&pfem::core::particles::Attr::<<pfem::core::D2 as pfem::core::Dim>::Point>::new("velocity")).unwrap();
    let vmax = v.iter().map(|x| x.norm()).fold(0.0, f64::max);
    assert!(vmax < 1e-3, "the water stays at rest: {vmax}");
    let t = temperatures(&b);
    // Water just above the slab (y = 0.05) warmed, by what one element layer conducts in 0.2 s
    // (k_eff ~ 0.9 W/(m K) across 1 cm, 10 K, into 4.2e4 J/(m^2 K): 0.004 K); the top not at all.
    let fluid = |i: &usize| p.flags()[*i].contains(pfem::core::particles::Flags::FLUID);
    let warm = (0..p.len()).filter(|&i| (p.positions()[i][1] - 0.05).abs() < 1e-9).filter(fluid);
    let t_low = warm.map(|i| t[i]).fold(f64::INFINITY, f64::min);
    assert!(t_low > 300.003, "{t_low}");
    let top = (0..p.len()).filter(|&i| (p.positions()[i][1] - 0.1).abs() < 1e-9).map(|i| t[i]);
    assert!(top.fold(0.0, f64::max) < 300.0 + 1e-6);
}

#[test]
fn the_thermal_scenes_run_with_pfem_run() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for (name, steps, probe) in [("hot_spot", 5, "peak"), ("heated_cavity", 3, "nu_hot")] {
        let out = common::tmp(name);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_pfem"))
            .args(["run", "--quiet", "--no-stream", "--max-steps", &steps.to_string(), "-o"])
            .arg(&*out)
            .arg(root.join("scenarios").join(format!("{name}.toml")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let probes = std::fs::read_to_string(out.join("probes.csv")).unwrap();
        let header: Vec<&str> = probes.lines().next().unwrap().split(',').collect();
        assert!(header.contains(&probe), "{name}: {header:?}");
        let last: Vec<f64> = probes.lines().last().unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        assert!(last.iter().all(|x| x.is_finite()), "{name}: {last:?}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        if name == "heated_cavity" {
            // The figure probe's last row is the figure summary.json ends with.
            let column = header.iter().position(|&h| h == probe).unwrap();
            let figure = summary["fields"]["thermal"]["heat_flow.hot"].as_f64().unwrap();
            assert!(figure > 0.0 && last[column] == figure, "{} vs {figure}", last[column]);
        }
    }
}

#[test]
fn a_figure_probe_names_the_figures_there_are_when_it_names_none() {
    let probe = "[[probes]]\nname = \"q\"\nkind = \"figure\"\nfigure = \"thermal.heat_flow.middle\"\n";
    let e = run_to_end(&(strip(1.0, 1, UNIT_MATERIALS, ENDS) + probe)).err().unwrap();
    assert!(e.contains("probes[0].figure") && e.contains("thermal.heat_flow.left"), "{e}");
    let e = run_to_end(
        &(strip(1.0, 1, UNIT_MATERIALS, ENDS) + &probe.replace("figure = \"thermal.heat_flow.middle\"\n", "")),
    )
    .err()
    .unwrap();
    assert!(e.contains("probes[0]") && e.contains("needs `figure`"), "{e}");
}

#[test]
fn viscosity_and_buoyancy_couplers_follow_the_temperature() {
    // A resting pool at 320 K: mu(T) by Arrhenius and from Water's table, and the Boussinesq
    // body force, each checked against its formula after one step.
    let scene = |law: &str| {
        format!(
            r#"
dim = 2
h = 0.02
gravity = [0.0, -9.81]
[time]
end = 0.01
dt = 0.01
[output]
vtu = false
[materials.water]
fluid = "Water"
temperature = 320.0
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [0.01, 0.01], max = [0.19, 0.09] }}
[[bodies]]
kind = "wall"
material = "water"
box = {{ min = [-0.03, -0.03], max = [0.01, 0.2] }}
[[bodies]]
kind = "wall"
material = "water"
box = {{ min = [0.01, -0.03], max = [0.23, 0.01] }}
[[fields]]
type = "fluid"
viscosity_attribute = "viscosity"
body_force_attribute = "buoyancy"
[[fields]]
type = "thermal"
[[couplers]]
type = "viscosity"
{law}
[[couplers]]
type = "buoyancy"
reference_temperature = 300.0
"#
        )
    };
    let water = pfem::core::properties::table("Water").unwrap().at(320.0).unwrap();
    for (law, expected) in [
        ("law = \"table\"", water.viscosity),
        (
            "law = \"arrhenius\"\nreference_viscosity = 1e-3\nreference_temperature = 293.15\nactivation_energy = 16000.0",
            1e-3 * (16000.0 / pfem_thermal::couplers::GAS_CONSTANT * (1.0 / 320.0 - 1.0 / 293.15)).exp(),
        ),
    ] {
        let b = run_to_end(&scene(law)).unwrap();
        let p = &b.sim.world.particles;
        let fluid: Vec<usize> =
            (0..p.len()).filter(|&i| p.flags()[i].contains(pfem::core::particles::Flags::FLUID)).collect();
        let mu = p.get(&pfem::core::particles::Attr::<f64>::new("viscosity")).unwrap();
        for &i in &fluid {
            assert!((mu[i] / expected - 1.0).abs() < 1e-12, "{law}: {} vs {expected}", mu[i]);
        }
        let f =
            p.get(&pfem::core::particles::Attr::<<pfem::core::D2 as pfem::core::Dim>::Point>::new("buoyancy")).unwrap();
        // -beta (T - T_ref) g with beta from the material (the table at 320 K), g = -9.81 y.
        let fy = water.thermal_expansion * 20.0 * 9.81;
        for &i in &fluid {
            assert!(f[i][0].abs() < 1e-15 && (f[i][1] / fy - 1.0).abs() < 1e-12, "{:?} vs {fy}", f[i]);
        }
    }
}

#[test]
fn the_strongly_coupled_cavity_iterates_the_thermo_fluid_cycle() {
    // `after_motion = true` makes thermal -> buoyancy -> fluid -> thermal a cycle, closed by the
    // core's iterated coupler on the temperature (Aitken): each step converges, and the Nusselt
    // number agrees with the staggered scheme's (L/20, Ra = 1e3), run beside it: it was a
    // constant, 1.1125, which the staggered run no longer gives since the remeshing picked other
    // lattice diagonals (see the heated cavity's test above). Measured: 2 iterations per step,
    // Nu 1.1126 against the staggered 1.1113 (0.12 %; 1.1127 against 1.1125 when the bound was
    // set).
    pfem::link_plugins();
    let text = pfem::cases::thermal::CavityCase::new(1e3, 20)
        .scene()
        .replace("[[fields]]\ntype = \"thermal\"\n", "[[fields]]\ntype = \"thermal\"\nafter_motion = true\n")
        + "[[couplers]]\ntype = \"iterated\"\ninterface = [\"temperature\"]\nconvergence = { measure = \"relative\", tolerance = 1e-6 }\naccelerator = { kind = \"aitken\", max_omega = 1.0 }\n";
    let s = pfem::core::scene::Scene::parse(std::path::Path::new("strong.toml"), &text).unwrap();
    let schedule = s.schedule::<pfem::core::D2>(None).unwrap().to_text();
    assert!(schedule.contains("iterated"), "{schedule}");
    let mut b = s.build::<pfem::core::D2>(None).unwrap();
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let c = &b.sim.coupling[0];
    eprintln!("{schedule}\nmean iterations {:.2}, max {}, unconverged {}", c.mean(), c.max_iterations, c.unconverged);
    assert_eq!(c.unconverged, 0);
    let nu = b.sim.fields.iter().find(|f| f.name() == "thermal").unwrap().figures()["heat_flow.hot"];
    let nu_staggered = pfem::cases::thermal::CavityCase::new(1e3, 20).run(None).unwrap().nu_hot;
    eprintln!("Nu {nu}, staggered {nu_staggered}");
    assert!((nu / nu_staggered - 1.0).abs() < 2e-3, "{nu} against the staggered {nu_staggered}");
}

#[test]
fn conduction_in_3d_matches_the_erfc_solution() {
    // The 1D problem of the convergence test on a 3D bar (tetrahedra), h = 0.05, from t0 = 0.01
    // for 0.04 s with theta = 0.5: the error is what the 2D strip gives at the same h
    // (measured: 3D 4.10e-4, 2D 3.96e-4).
    pfem::link_plugins();
    let h = 0.05;
    let text = format!(
        "dim = 3\nh = {h}\n[time]\nend = 0.04\ndt = 1e-4\n[output]\nvtu = false\n[remesh]\nevery = 1000000000\n[materials.unit]\ndensity = 1.0\nheat_capacity = 1.0\nconductivity = 1.0\ntemperature = 1.0\n[[bodies]]\nkind = \"solid\"\nmaterial = \"unit\"\nbox = {{ min = [-0.025, -0.025, -0.025], max = [2.025, 0.125, 0.125] }}\n[[fields]]\ntype = \"thermal\"\ntheta = 0.5\n[[fields.boundary]]\nkind = \"temperature\"\ntemperature = 2.0\nbox = {{ min = [-0.01, -1.0, -1.0], max = [0.01, 1.0, 1.0] }}\n"
    );
    let s = parse(&text).unwrap();
    let mut b = s.build::<pfem::core::D3>(None).unwrap();
    let attr = pfem::core::particles::Attr::<f64>::new("temperature");
    let exact = |x: f64, t: f64| 1.0 + erfc(x / (2.0 * f64::sqrt(t)));
    let xs: Vec<f64> = b.sim.world.particles.positions().iter().map(|p| p[0]).collect();
    for (i, t) in b.sim.world.particles.get_mut(&attr).unwrap().iter_mut().enumerate() {
        *t = exact(xs[i], 0.01);
    }
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let t = b.sim.world.particles.get(&attr).unwrap();
    let rms = (xs.iter().zip(t).map(|(&x, &v)| (v - exact(x, 0.05)).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
    let e2d = conduction_error(h, 1e-4, 0.5).unwrap();
    eprintln!("3D rms {rms:.3e}, 2D {e2d:.3e}, {} particles", xs.len());
    assert!(rms < 1.15 * e2d, "{rms} vs 2D {e2d}");
}

#[test]
fn a_heat_flux_enters_through_the_facets_it_names() {
    // 1. A strip (k = 1 W/(m K), 1 m long, 0.1 m high) with 1000 W/m^2 into its left end and
    // 300 K held at its right: at steady state T = 300 + 1000 (1 - x), linear, which P1 elements
    // reproduce, and 100 W/m in at the left and out at the right.
    let bcs = "[[fields.boundary]]\nname = \"left\"\nkind = \"flux\"\nflux = 1000.0\nbox = { min = [-1.0, -1.0], max = [0.006, 1.0] }\n[[fields.boundary]]\nname = \"right\"\nkind = \"temperature\"\ntemperature = 300.0\nbox = { min = [0.994, -1.0], max = [2.0, 1.0] }\n";
    let b = run_to_end(&strip(1e9, 2, UNIT_MATERIALS, bcs)).unwrap();
    let t = temperatures(&b);
    for (p, v) in b.sim.world.particles.positions().iter().zip(&t) {
        assert!((v - (300.0 + 1000.0 * (1.0 - p[0]))).abs() < 1e-6, "x {}: {v}", p[0]);
    }
    let fig = b.sim.fields[0].figures();
    assert!((fig["heat_flow.left"] - 100.0).abs() < 1e-9 && (fig["heat_flow.right"] + 100.0).abs() < 1e-6, "{fig:?}");
    // 2. On walls: 5000 W/m^2 through a tank's floor facets only (the box leaves the side walls
    // out), under water at rest. Backward Euler: the energy gained in a step is that heat times
    // dt, and the heat is the flux times the floor's 0.2 m.
    let text = water_tank(
        0.02,
        0.005,
        r#"[[fields]]
type = "fluid"
[[fields]]
type = "thermal"
[[fields.boundary]]
name = "floor"
kind = "flux"
on = "walls"
flux = 5000.0
box = { min = [-1.0, -1.0], max = [1.0, 0.001] }
"#,
    );
    let mut b = parse(&text).unwrap().build::<pfem::core::D2>(None).unwrap();
    let (de, fig) = second_step_energy(&mut b, 1);
    let q = fig["heat_flow.floor"];
    eprintln!("floor heat {q} W/m, energy change {de:.6e} J/m");
    assert!((q / (5000.0 * 0.2) - 1.0).abs() < 1e-9, "{q}");
    assert!((de / (q * 0.01) - 1.0).abs() < 1e-6, "{de} vs {}", q * 0.01);
}

#[test]
fn convection_on_the_free_surface_cools_only_through_it() {
    // A pool of water at 300 K in a tank, air at 290 K above, h = 1000 W/(m^2 K) on the free
    // surface only: the energy lost is the heat through the surface, and the floor's water does
    // not change.
    let text = water_tank(
        0.01,
        0.005,
        r#"[[fields]]
type = "fluid"
[[fields]]
type = "thermal"
[[fields.boundary]]
kind = "convection"
on = "free-surface"
coefficient = 1000.0
temperature = 290.0
"#,
    );
    let mut b = parse(&text).unwrap().build::<pfem::core::D2>(None).unwrap();
    // Backward Euler: the energy change of the step is the heat through the surface at the new
    // temperatures, times dt.
    let (de, fig) = second_step_energy(&mut b, 1);
    let q = fig["heat_flow.boundary0"];
    eprintln!("energy change {de:.6e} J/m, heat in x dt {:.6e} J/m", q * 0.01);
    assert!((de / (q * 0.01) - 1.0).abs() < 1e-6, "{de} vs {}", q * 0.01);
    // About h A (T - T_inf) with A the pool's width, 0.2 m between the inner wall particles
    // (measured -1998 W/m: the surface has cooled by a few mK).
    assert!((q / (-1000.0 * 0.2 * 10.0) - 1.0).abs() < 0.01, "{q}");
    let t = temperatures(&b);
    let p = &b.sim.world.particles;
    let surface: Vec<usize> =
        (0..p.len()).filter(|&i| p.flags()[i].contains(pfem::core::particles::Flags::FREE_SURFACE)).collect();
    let top = surface.iter().map(|&i| p.positions()[i][1]).fold(f64::INFINITY, f64::min);
    assert!(top > 0.09, "the free surface is the top of the pool: lowest free-surface node at y = {top}");
    let floor = (0..p.len()).filter(|&i| (p.positions()[i][1] - 0.01).abs() < 1e-9).map(|i| (300.0 - t[i]).abs());
    assert!(floor.fold(0.0, f64::max) < 1e-6, "the floor's water keeps its temperature");
}

#[test]
fn table_properties_give_the_kirchhoff_flux_and_sources_heat_as_declared() {
    // Steady conduction through water held at 280 K and 360 K with k(T) from CoolProp's table:
    // q = (1/L) int k(T) dT (Kirchhoff transform), whatever the profile.
    let mats = "[materials.a]\nfluid = \"Water\"\ntemperature = 320.0\n[materials.b]\nfluid = \"Water\"\ntemperature = 320.0\n";
    let ends = ENDS.replace("400.0", "360.0").replace("300.0", "280.0");
    let b = run_to_end(&strip(1e9, 3, mats, &format!("properties = \"table\"\n{ends}"))).unwrap();
    let fig = b.sim.fields[0].figures();
    let table = pfem::core::properties::table("Water").unwrap();
    let n = 8000;
    let integral: f64 = (0..n)
        .map(|i| table.at(280.0 + 80.0 * (i as f64 + 0.5) / n as f64).unwrap().conductivity * 80.0 / n as f64)
        .sum();
    let exact = integral / 1.0 * 0.1;
    let q = fig["heat_flow.left"];
    eprintln!("q {q:.6e} vs Kirchhoff {exact:.6e}; iterations {}", fig["nonlinear_iterations_per_step"]);
    // Measured: 5.055959 vs 5.055939 (4e-6; k is taken at each element's mean temperature).
    assert!((q / exact - 1.0).abs() < 1e-4, "{q} vs {exact}");
    assert!((q / -fig["heat_flow.right"] - 1.0).abs() < 1e-6);
    // A source in an insulated strip: the energy grows by Q V dt per step.
    let src = "[[fields.sources]]\npower = 50.0\nbox = { min = [0.2, -1.0], max = [0.4, 1.0] }\n";
    let text = strip(0.1, 1, UNIT_MATERIALS, src);
    let s = parse(&text).unwrap();
    let mut b = s.build::<pfem::core::D2>(None).unwrap();
    b.sim.time.end = 0.3;
    let (de, _) = second_step_energy(&mut b, 0);
    // Elements with their centroid in [0.2, 0.4] x [0, 0.1]: 0.2 x 0.1 of area (the lattice's
    // columns at 0.2 and 0.4 bound it).
    let power = de / 0.1;
    eprintln!("source power {power:.6e} W/m vs {:.6e}", 50.0 * 0.2 * 0.1);
    assert!((power / (50.0 * 0.2 * 0.1) - 1.0).abs() < 1e-9, "{power}");
}

#[test]
fn a_density_from_the_temperature_weighs_a_stratified_pool() {
    // Warm water (340 K) over cold (290 K), densities from Water's table through the `density`
    // coupler: at rest, the pressure at the bottom row is g times the weight of both layers
    // above it, not that of water at the material's 300 K.
    let text = water_tank(
        0.2,
        0.005,
        r#"[[regions]]
box = { min = [-1.0, -1.0], max = [1.0, 0.055] }
values = { temperature = 290.0 }
[[regions]]
box = { min = [-1.0, 0.055], max = [1.0, 1.0] }
values = { temperature = 340.0 }
[[fields]]
type = "fluid"
density_attribute = "density"
[[fields]]
type = "thermal"
[[couplers]]
type = "density"
law = "table"
"#,
    );
    let b = run_to_end(&text).unwrap();
    let p = &b.sim.world.particles;
    let pressure = p.get(&pfem::core::particles::Attr::<f64>::new("pressure")).unwrap();
    let water = pfem::core::properties::table("Water").unwrap();
    let (cold, warm, room) =
        (water.at(290.0).unwrap().density, water.at(340.0).unwrap().density, water.at(300.0).unwrap().density);
    let expected = 9.81 * (0.045 * cold + 0.045 * warm);
    let constant = 9.81 * 0.09 * room;
    let bottom: Vec<f64> = (0..p.len())
        .filter(|&i| {
            p.flags()[i].contains(pfem::core::particles::Flags::FLUID) && (p.positions()[i][1] - 0.01).abs() < 1e-3
        })
        .map(|i| pressure[i])
        .collect();
    let mean = bottom.iter().sum::<f64>() / bottom.len() as f64;
    eprintln!("bottom pressure {mean:.3} Pa: stratified {expected:.3}, constant density {constant:.3}");
    // Measured: 873.332 vs 873.338 Pa (constant density would give 879.860).
    assert!((mean / expected - 1.0).abs() < 1e-4, "{mean} vs {expected} (constant density: {constant})");
}
