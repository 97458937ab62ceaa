//! The 1D flexible tube (../shared/reference/09_partitioned_fsi_iqn_ils_tube.md): analytic checks
//! of each field, then the coupling: iterations per step of constant relaxation, Aitken and
//! IQN-ILS at a relative tolerance of 1e-5, against the published anchor (preCICE's
//! elastic-tube-1d: 3.9 iterations per time window with IQN-ILS, section 9.5).

use pfem::core::D2;
use pfem::core::particles::Attr;
use pfem::core::scene::Scene;
use std::path::Path;

fn scene(path: &str, edits: &[(&str, &str)]) -> Scene {
    pfem::link_plugins();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let mut text = std::fs::read_to_string(&file).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "`{from}` in {path}");
        text = text.replace(from, to);
    }
    Scene::parse(&file, &text).unwrap()
}

/// Runs a scene; returns (mean, max) iterations per step, and whether it diverged.
fn iterations(s: &Scene) -> (f64, usize, bool) {
    let mut b = s.build::<D2>(None).unwrap();
    let mut diverged = false;
    while !b.sim.finished() {
        if b.sim.step().is_err() {
            diverged = true;
            break;
        }
    }
    let c = &b.sim.coupling[0];
    if !diverged {
        assert_eq!(c.unconverged, 0, "no converging run may hit the iteration limit");
    }
    (c.mean(), c.max_iterations, diverged)
}

const IQN: &str = r#"accelerator = { kind = "iqn-ils", initial_relaxation = 0.01, max_columns = 50, reuse_steps = 8, filter = "qr2", filter_eps = 1e-3 }"#;

#[test]
fn rigid_tube_flow_matches_the_analytic_solution() {
    // Without the wall the area stays A0: the velocity is uniform, v_in(t), and the pressure
    // linear, p(z) = rho dv/dt (L - z) at the outlet pressure 0 (backward Euler: dv/dt is the
    // difference quotient of the inlet velocity over the step).
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/tube.toml")).unwrap();
    let cut = text.find("[[fields]]\ntype = \"tube-wall\"").unwrap();
    let rigid = format!("{}\n", &text[..cut]);
    pfem::link_plugins();
    let s = Scene::parse(Path::new("rigid.toml"), &rigid).unwrap();
    let mut b = s.build::<D2>(None).unwrap();
    let vin = |t: f64| 10.0 + 3.0 * (2.0 * std::f64::consts::PI * 5.0 * t).sin();
    for _ in 0..7 {
        let t0 = b.sim.world.time;
        b.sim.step().unwrap();
        let t1 = b.sim.world.time;
        let dvdt = (vin(t1) - vin(t0)) / (t1 - t0);
        let p = b.sim.world.particles.get(&Attr::<f64>::new("tube_pressure")).unwrap();
        let dz = 10.0 / 100.0;
        for (i, &pi) in p.iter().enumerate() {
            let z = (i as f64 + 0.5) * dz;
            let exact = dvdt * (10.0 - z);
            assert!((pi - exact).abs() < 1e-6 * dvdt.abs().max(1.0) * 10.0, "cell {i}: {pi} vs {exact}");
        }
    }
}

#[test]
fn a_pressure_pulse_travels_at_the_moens_korteweg_speed() {
    // Ring wall (no inertia) with set A's values: c = sqrt(E h / (2 rho r0)) = sqrt(30) m/s.
    let s = scene(
        "scenarios/tube_inertial.toml",
        &[
            (
                "model = { kind = \"inertial\", youngs_modulus = 3e5, thickness = 0.001, density = 1200.0, poisson_ratio = 0.3 }",
                "model = { kind = \"ring\", youngs_modulus = 3e5, thickness = 0.001, fluid_density = 1000.0 }",
            ),
            // A small pulse keeps the wave linear (the law's limit is 2 rho c^2 = 60 kPa).
            ("pressure = 1333.2", "pressure = 100.0"),
        ],
    );
    let mut b = s.build::<D2>(None).unwrap();
    let c = 30f64.sqrt();
    let probe = 60; // cell centre at z = 30.25 mm
    let z = (probe as f64 + 0.5) * 0.05 / 100.0;
    let mut arrival = None;
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let p = b.sim.world.particles.get(&Attr::<f64>::new("tube_pressure")).unwrap()[probe];
        if arrival.is_none() && p > 0.5 * 100.0 {
            arrival = Some(b.sim.world.time);
        }
    }
    let t = arrival.expect("the pulse arrives within the run");
    let expect = z / c;
    // First-order upwind and backward Euler smear the front over a few cells: 10 %.
    assert!((t - expect).abs() < 0.1 * expect, "arrival {t} s vs z / c = {expect} s");
}

#[test]
fn set_c_iqn_ils_beats_the_published_anchor() {
    // preCICE's elastic-tube-1d run (kappa = c_mk / v0 = 100, tau = 0.01): c_mk = 1000 m/s,
    // that is E = 2 rho r0 c^2 / h = 1.128379e6 Pa with h = rho = 1.
    let s = scene("scenarios/tube.toml", &[("youngs_modulus = 10000.0", "youngs_modulus = 1.128379e6")]);
    let (mean, max, diverged) = iterations(&s);
    assert!(!diverged);
    // Measured: 3.84 mean, 5 max. Anchor: 3.9.
    assert!(mean < 3.9 && max <= 6, "IQN-ILS: {mean} mean, {max} max");
    let aitken = scene(
        "scenarios/tube.toml",
        &[
            ("youngs_modulus = 10000.0", "youngs_modulus = 1.128379e6"),
            (IQN, r#"accelerator = { kind = "aitken", max_omega = 0.5 }"#),
        ],
    );
    let (am, _, ad) = iterations(&aitken);
    assert!(!ad && am > mean, "Aitken {am} vs IQN-ILS {mean}");
    let constant = scene(
        "scenarios/tube.toml",
        &[
            ("youngs_modulus = 10000.0", "youngs_modulus = 1.128379e6"),
            (IQN, r#"accelerator = { kind = "constant", omega = 0.1 }"#),
        ],
    );
    let (cm, _, cd) = iterations(&constant);
    assert!(!cd && cm > 5.0 * mean, "constant {cm} vs IQN-ILS {mean}");
}

#[test]
fn flexible_walls_diverge_with_constant_relaxation_but_not_with_iqn_ils() {
    // E = 10000 as the reference lists (c_mk = 94 m/s): a much stronger coupling.
    let (mean, _, diverged) = iterations(&scene("scenarios/tube.toml", &[]));
    assert!(!diverged && mean < 9.0, "IQN-ILS {mean} (measured 8.42)");
    let (_, _, cd) =
        iterations(&scene("scenarios/tube.toml", &[(IQN, r#"accelerator = { kind = "constant", omega = 0.5 }"#)]));
    assert!(cd, "constant relaxation diverges");
}

#[test]
fn set_a_strong_added_mass_converges_with_iqn_ils() {
    let iqn_a = r#"accelerator = { kind = "iqn-ils", initial_relaxation = 0.05, max_columns = 100, reuse_steps = 8, filter = "qr2", filter_eps = 1e-3 }"#;
    let (mean, _, diverged) = iterations(&scene("scenarios/tube_inertial.toml", &[]));
    assert!(!diverged && mean < 6.5, "IQN-ILS {mean} (measured 5.96)");
    let (am, _, ad) = iterations(&scene(
        "scenarios/tube_inertial.toml",
        &[(iqn_a, r#"accelerator = { kind = "aitken", max_omega = 0.5 }"#)],
    ));
    assert!(!ad && am > 4.0 * mean, "Aitken {am} (measured 38.6)");
    let (_, _, cd) = iterations(&scene(
        "scenarios/tube_inertial.toml",
        &[(iqn_a, r#"accelerator = { kind = "constant", omega = 0.05 }"#)],
    ));
    assert!(cd, "constant relaxation diverges (wall denser than the fluid)");
}
