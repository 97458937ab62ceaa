//! The thermal field, its couplers and the CoolProp tables (issue 5).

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
    let dir = std::env::temp_dir().join(format!("pfem-check-warn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
