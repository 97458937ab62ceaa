//! The fluid field: hydrostatics, the dam break's first instants and the checks of its table.

use pfem::core::math::{Dim, Vector};
use pfem::core::particles::{Attr, Flags};
use pfem::core::scene::Scene;
use pfem::core::scene::registry::FromAny;
use pfem::core::{D2, D3};
use std::path::Path;
mod common;
#[path = "common/martin_moyce.rs"]
mod martin_moyce;

fn parse(text: &str) -> Result<Scene, String> {
    pfem::link_plugins();
    Scene::parse(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fluid.toml"), text)
        .map_err(|e| format!("{e:?}"))
}

/// A water tank W x H (cell-centred particles, spacing h) with two layers of wall particles.
fn tank(w: f64, depth: f64, h: f64, extra: &str) -> String {
    format!(
        r#"dim = 2
h = {h}
gravity = [0.0, -9.81]
[time]
end = 2.0
dt = 0.01
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [0.0, 0.0], max = [{w}, {depth}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{wl}, {wl}], max = [0.0, {top}] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.0, {wl}], max = [{w}, 0.0] }}
[[bodies]]
kind = "wall"
box = {{ min = [{w}, {wl}], max = [{wr}, {top}] }}
[[fields]]
type = "fluid"
{extra}
"#,
        wl = -2.0 * h,
        wr = w + 2.0 * h,
        top = depth + 4.0 * h,
    )
}

#[test]
fn a_tank_at_rest_keeps_hydrostatic_pressure_and_no_velocity() {
    hydrostatic_tank("");
}

#[test]
fn a_tank_at_rest_stays_hydrostatic_with_the_fractional_step() {
    hydrostatic_tank("scheme = \"fractional-step\"");
}

#[test]
fn a_tank_moving_at_constant_velocity_carries_its_water_at_rest_relative_to_it() {
    // Galilean invariance: walls moving at a prescribed U = 0.2 m/s with the water started at
    // U, so that the water is at rest relative to the tank. The no-slip walls give the fluid
    // their velocity (not zero): it must keep U and hydrostatic pressure while the tank moves
    // 0.2 m (20 h, remeshed every step) over 1 s. The bounds are the hydrostatic tank's (issue
    // 4: 1 % of rho g depth, 1e-3 m/s). Measured: 4.8e-15 of rho g depth and 3.6e-15 m/s; the
    // fractional step (below) 2.2e-4 and 4.9e-5 m/s, as at rest: one splitting pass per step,
    // the default (`passes = "auto"`) at this viscous number since 11b1a21 (at rest, iterated
    // with `passes = "iterate"`: 4.2e-8 and 7.1e-8 m/s).
    moving_tank("");
}

#[test]
fn a_tank_moving_at_constant_velocity_carries_its_water_with_the_fractional_step() {
    moving_tank("scheme = \"fractional-step\"");
}

/// The moving tank of the two tests above, with `extra` in the fluid table.
fn moving_tank(extra: &str) {
    let (w, depth, h, u, end) = (0.2, 0.1, 0.01, 0.2, 1.0);
    let mut text = tank(w, depth, h, extra)
        .replace("end = 2.0", &format!("end = {end}"))
        .replace("kind = \"wall\"\n", &format!("kind = \"wall\"\nmotion = {{ velocity = [{u}, 0.0] }}\n"));
    text += &format!("[[regions]]\nbox = {{ min = [-1.0, -1.0], max = [1.0, 1.0] }}\nvelocity = [{u}, 0.0]\n");
    assert_eq!(text.matches("motion = ").count(), 3, "every wall moves: {text}");
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let x0 = left_wall_x(&b.sim);
    let (mut worst_p, mut worst_v): (f64, f64) = (0.0, 0.0);
    while !b.sim.finished() {
        b.sim.step().unwrap();
        worst_p = worst_p.max(off_hydrostatic(&b.sim, depth).0);
        worst_v = fluid_velocities(&b.sim).0.iter().map(|v| (v[0] - u).hypot(v[1])).fold(worst_v, f64::max);
    }
    let moved = left_wall_x(&b.sim) - x0;
    println!(
        "moving tank ({extra}): moved {moved:.4} m, worst pressure error {worst_p:.3e} of rho g depth, worst speed relative to the tank {worst_v:.3e} m/s"
    );
    assert!((moved - u * end).abs() < 1e-9, "the walls moved {moved} m");
    assert!(worst_p < 0.01, "pressure error {worst_p}");
    assert!(worst_v < 1e-3, "speed relative to the tank {worst_v}");
}

/// The smallest x of the wall particles.
fn left_wall_x(sim: &pfem::core::simulation::Simulation<D2>) -> f64 {
    let p = &sim.world.particles;
    (0..p.len())
        .filter(|&i| p.flags()[i].contains(Flags::WALL))
        .map(|i| p.positions()[i].x)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn a_tank_with_free_slip_walls_stays_at_rest() {
    // Walls that only hold the normal velocity (the tangential one is an unknown of the wall
    // particles) must still hold the water at rest: x = 0, x = w and y = 0 (tank of 0.2 m).
    // Measured: 9e-15 of rho g depth and 3e-15 m/s, also with the floor or the side walls
    // alone free-slip; fractional step 2.4e-4 and 5.3e-5 m/s (one splitting pass per step, see
    // `hydrostatic_tank`; 2e-8 and 3e-8 iterated, as first measured).
    let walls = "free_slip = [{ point = [0.0, 0.0], normal = [1.0, 0.0] }, { point = [0.2, 0.0], normal = [-1.0, 0.0] }, { point = [0.0, 0.0], normal = [0.0, 1.0] }]";
    hydrostatic_tank(walls);
    hydrostatic_tank(&format!("scheme = \"fractional-step\"\n{walls}"));
}

#[test]
fn a_free_slip_plane_narrowed_by_within_leaves_the_side_walls_no_slip() {
    // A free-slip floor y = 0 under no-slip side walls: the side walls' particles reach below
    // the plane (their two bottom rows), so without `within` they slide too. The floor body
    // holds 2 rows of 20 particles; each side wall adds 2 x 2 below y = h/4.
    let count = |plane: &str| {
        let mut b = parse(&tank(0.2, 0.1, 0.01, &format!("free_slip = [{plane}]"))).unwrap().build::<D2>(None).unwrap();
        b.sim.step().unwrap();
        b.sim.fields[0].figures()["free_slip_particles"]
    };
    assert_eq!(count("{ point = [0.0, 0.0], normal = [0.0, 1.0] }"), 48.0);
    assert_eq!(
        count("{ point = [0.0, 0.0], normal = [0.0, 1.0], within = { min = [0.0, -0.1], max = [0.2, 0.0] } }"),
        40.0
    );
    let e = parse(&tank(
        0.2,
        0.1,
        0.01,
        "free_slip = [{ point = [0.0, 0.0], normal = [0.0, 1.0], within = { min = [0.3, -0.1], max = [0.2, 0.0] } }]",
    ))
    .unwrap_err();
    assert!(e.contains("free_slip[0].within.max"), "{e}");
}

#[test]
fn an_explicit_tank_with_free_slip_walls_settles_at_rest() {
    // The explicit column of `an_explicit_weakly_compressible_column_settles_to_hydrostatic_pressure`
    // (released with p = 0, K = 1e5 Pa, c_L = 0.3) with free-slip walls: after 2 s within issue
    // 4's bounds (1 % of rho g H, 1e-3 m/s). The floor's plane alone also takes the side walls'
    // two bottom rows, whose corner particle then slides along the floor against the side
    // wall: its momentum must take the pressure in gradient form. Measured: all three walls
    // 3.9e-3 and 2.0e-4 m/s, the floor alone 4.3e-3 and 1.6e-4 m/s, the side walls alone
    // 4.3e-3 and 1.7e-4 m/s (no-slip: 3.9e-3, 1.0e-4 m/s). With the divergence form there
    // (`int p grad N`, whose boundary term at that corner is the side wall's reaction) the
    // floor alone rang at 0.84 of rho g H and 0.15 m/s, and the side walls alone diverged.
    let left = "{ point = [0.0, 0.0], normal = [1.0, 0.0] }";
    let right = "{ point = [0.2, 0.0], normal = [-1.0, 0.0] }";
    let floor = "{ point = [0.0, 0.0], normal = [0.0, 1.0] }";
    for (walls, planes) in [
        ("all three walls", format!("{left}, {right}, {floor}")),
        ("the floor", floor.into()),
        ("the side walls", format!("{left}, {right}")),
    ] {
        let figures = explicit_tank_settles(&format!("free-slip {walls}"), &format!("free_slip = [{planes}]"));
        let sliding = figures["free_slip_particles"];
        println!("  {sliding} sliding particles");
        assert!(sliding > 0.0, "{walls}: no particle slides");
    }
}

fn hydrostatic_tank(extra: &str) {
    // Reference: p = rho g (y_s - y) with y_s the free surface (the top row of particles), and
    // v = 0 (issue 4: within 1 % of rho g depth and below 1e-3 m/s over 2 s). The walls rise
    // above the water: without trimming wall tips in the alpha shape the corners drained down
    // the walls at 0.2 m/s. Measured: monolithic 5e-15 of rho g depth and 3e-15 m/s;
    // fractional step 2.2e-4 and 4.9e-5 m/s: one splitting pass per step, its default at this
    // viscous number since 11b1a21; iterated (`passes = "iterate"`, as first measured) 4.2e-8
    // and 7.1e-8 m/s (2e-8 and 3e-8 then).
    let (w, depth, h) = (0.2, 0.1, 0.01);
    let s = parse(&tank(w, depth, h, extra)).unwrap();
    let mut b = s.build::<D2>(None).unwrap();
    let mut worst_p: f64 = 0.0;
    let mut worst_v: f64 = 0.0;
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let (p, v) = off_hydrostatic(&b.sim, depth);
        worst_p = worst_p.max(p);
        worst_v = worst_v.max(v);
    }
    println!(
        "hydrostatic tank ({extra}): worst pressure error {worst_p:.3e} of rho g depth, worst speed {worst_v:.3e} m/s"
    );
    assert!(worst_p < 0.01, "pressure error {worst_p}");
    assert!(worst_v < 1e-3, "speed {worst_v}");
}

#[test]
fn unavailable_options_are_refused_with_the_key() {
    let e = parse(&tank(0.2, 0.1, 0.01, "scheme = \"fractional-step\"\nnonlinear = \"newton\"")).unwrap_err();
    assert!(e.contains("nonlinear") && e.contains("monolithic"), "{e}");
    let e = parse(&tank(0.2, 0.1, 0.01, "scheme = \"explicit\"")).unwrap_err();
    assert!(e.contains("bulk_modulus"), "the explicit scheme needs a bulk modulus: {e}");
    let e = parse(&tank(0.2, 0.1, 0.01, "tolerance = 2.0")).unwrap_err();
    assert!(e.contains("tolerance"), "{e}");
    let e = parse(&tank(0.2, 0.1, 0.01, "passes = 1")).unwrap_err();
    assert!(e.contains("passes") && e.contains("fractional-step"), "{e}");
    let e = parse(&tank(0.2, 0.1, 0.01, "scheme = \"fractional-step\"\npasses = 0")).unwrap_err();
    assert!(e.contains("passes") && e.contains("from 1"), "{e}");
    // A word other than "iterate" names the key, its line and what is accepted.
    let e = parse(&tank(0.2, 0.1, 0.01, "scheme = \"fractional-step\"\npasses = \"iterated\"")).unwrap_err();
    assert!(
        e.contains("fields[0].passes") && e.contains("a number of passes (1, 2, ...), ") && e.contains("line: "),
        "{e}"
    );
    let e = parse(&tank(0.2, 0.1, 0.01, "passes = \"iterate\"")).unwrap_err();
    assert!(e.contains("passes") && e.contains("fractional-step"), "{e}");
    for word in ["auto", "iterate"] {
        assert!(parse(&tank(0.2, 0.1, 0.01, &format!("scheme = \"fractional-step\"\npasses = \"{word}\""))).is_ok());
    }
    // Free-slip walls and symmetry planes take every scheme.
    let plane = "[{ point = [0.0, 0.0], normal = [0.0, 1.0] }]";
    for key in ["free_slip", "symmetry"] {
        let extra = format!("scheme = \"explicit\"\nbulk_modulus = 1e5\n{key} = {plane}");
        assert!(parse(&tank(0.2, 0.1, 0.01, &extra)).is_ok(), "{key}");
    }
    let e = parse(&tank(0.2, 0.1, 0.01, "pressure_solver = \"cg\"")).unwrap_err();
    assert!(e.contains("pressure_solver") && e.contains("fractional-step"), "{e}");
    // `auto` (the default) and `cholesky` mean Cholesky outside the fractional step: accepted.
    for solver in ["auto", "cholesky"] {
        assert!(parse(&tank(0.2, 0.1, 0.01, &format!("pressure_solver = \"{solver}\""))).is_ok(), "{solver}");
    }
}

#[test]
fn a_fluid_material_without_viscosity_is_named() {
    let text = tank(0.2, 0.1, 0.01, "").replace("viscosity = 1.002e-3\n", "");
    let e = parse(&text).unwrap_err();
    assert!(e.contains("water") && e.contains("viscosity"), "{e}");
}

/// Martin and Moyce's (T, Z) points with T in [0.5, `until`]: the issue's comparison starts at
/// T = 0.5 (the reference and its reader: tests/common/martin_moyce.rs).
fn martin_moyce(until: f64) -> Vec<(f64, f64)> {
    let all = martin_moyce::martin_moyce(Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap();
    all.into_iter().filter(|&(t, _)| (0.5..=until).contains(&t)).collect()
}

/// Steps a dam break of column width L = 0.146 m to each reference `(T, Z)` in turn and returns
/// the front over the experiment's there, `Z_sim / Z`, the front interpolated linearly between
/// the two steps around `T = t sqrt(2 g / L)`. The issue's front: the largest x of fluid in the
/// bulk (the largest meshed component), as the scenes' `front` probe reports it.
fn front_against_martin_and_moyce<D: Dim>(
    sim: &mut pfem::core::simulation::Simulation<D>,
    checks: &[(f64, f64)],
) -> Vec<f64> {
    let (l, g): (f64, f64) = (0.146, 9.81);
    let scale = (2.0 * g / l).sqrt();
    let front = |sim: &pfem::core::simulation::Simulation<D>| pfem::core::probes::front(&sim.world, 0, None);
    let mut ratios = Vec::new();
    let mut prev = (0.0, front(sim) / l);
    while ratios.len() < checks.len() {
        sim.step().unwrap();
        let now = (sim.world.time * scale, front(sim) / l);
        let (tt, z) = checks[ratios.len()];
        if now.0 >= tt {
            let zs = prev.1 + (now.1 - prev.1) * (tt - prev.0) / (now.0 - prev.0);
            println!("T = {tt}: Z = {zs:.3} vs {z}, ahead by {:+.1} %", 100.0 * (zs / z - 1.0));
            ratios.push(zs / z);
        }
        prev = now;
    }
    ratios
}

#[test]
fn the_3d_dam_break_front_runs_ahead_of_martin_and_moyce_within_the_band() {
    // scenarios/dam_break_3d.toml: the column in a slice 0.5 L deep (wall to wall) between no-slip side walls,
    // h = L/10, tetrahedra, remeshed every step. Reference and band as in 2D (below): Martin
    // and Moyce's points to T = 1.3, (T, Z) = (0.832, 1.217) and (1.219, 1.474); at most 20 %
    // ahead, at most 5 % behind. Measured (2026-12-15, after the
    // 3D perturbation and collapse threshold): +15.7 % and +19.6 %, the largest volume change
    // 0.66 % to T = 1.22 (the issue's 1 % for the 2D case at L/20). The step sequence moves the
    // T = 1.22 front by about 2 % (docs/validation.md), so this runs close to the band's edge.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dam_break_3d.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    pfem::link_plugins();
    let mut b = Scene::parse(&path, &text).unwrap().build::<D3>(None).unwrap();
    let checks = martin_moyce(1.3);
    assert_eq!(checks, [(0.832, 1.217), (1.219, 1.474)], "the reference's first points");
    for ratio in front_against_martin_and_moyce(&mut b.sim, &checks) {
        println!("3D front {ratio:.4} x the experiment");
        assert!((0.95..=1.20).contains(&ratio), "3D front {ratio} x the experiment");
    }
    println!("largest volume change {:.2} %", 100.0 * b.sim.max_volume_change);
    assert!(b.sim.max_volume_change < 0.01, "volume change {}", b.sim.max_volume_change);
}

#[test]
fn the_dam_break_front_runs_ahead_of_martin_and_moyce_within_the_band() {
    // Reference: Martin and Moyce's points to T = 2.0 (`martin_moyce`), (T, Z) = (0.832, 1.217),
    // (1.219, 1.474) and (1.997, 2.292), T = t sqrt(2 g / L), Z = front / L. Band from issue 4:
    // at most 20 % ahead, at most 5 % behind. Measured at h = L/20 (this scene, its default
    // monolithic scheme): +14.8 %, +15.7 % and +12.5 %.
    let mut b = dam_break("", 0.18);
    let v0 = b.sim.volume();
    let checks = martin_moyce(2.0);
    assert_eq!(checks.len(), 3, "the reference's points to T = 2: {checks:?}");
    for ratio in front_against_martin_and_moyce(&mut b.sim, &checks) {
        assert!((0.95..=1.20).contains(&ratio), "front {ratio} x the experiment");
    }
    let dv = (b.sim.volume() - v0) / v0;
    println!("volume change to t = {:.3} s: {:+.2} %", b.sim.world.time, 100.0 * dv);
    // The continuity is integrated at mid-step, which makes the solver's share of the volume
    // change vanish in 2D (round-off only; measured 1e-10 of the volume): what is left comes
    // from remeshing.
    let solver = b.sim.fields[0].figures()["solver_volume_change"];
    assert!(solver.abs() < 1e-8 * v0, "solver volume change {solver} of {v0}");
}

#[test]
fn a_drop_in_free_flight_does_not_pass_through_the_floor() {
    // One particle (too few to mesh) falls 0.3 m onto a floor of wall particles at dt = 0.02 s:
    // by impact it moves 0.05 m = 5 h per step, so without the contact guard it would jump the
    // two wall layers.
    let text = r#"dim = 2
h = 0.01
gravity = [0.0, -9.81]
[time]
end = 0.6
dt = 0.02
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = { min = [0.1, 0.3], max = [0.1101, 0.3101] }
[[bodies]]
kind = "wall"
box = { min = [0.0, -0.02], max = [0.2, 0.0] }
[[fields]]
type = "fluid"
"#;
    let s = parse(text).unwrap();
    let mut b = s.build::<D2>(None).unwrap();
    let mut lowest = f64::INFINITY;
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let p = &b.sim.world.particles;
        for i in 0..p.len() {
            if p.flags()[i].contains(Flags::FLUID) {
                lowest = lowest.min(p.positions()[i].y);
            }
        }
    }
    let contacts = b.sim.fields[0].figures()["wall_contacts"];
    println!("lowest fluid particle: y = {lowest:.4} m, {contacts} contacts");
    // The top wall row is at y = -0.005; contact stops the particle 0.5 h above it.
    assert!(lowest > -0.005, "the particle went through the floor: y = {lowest}");
    assert!(contacts > 0.0);
}

#[test]
fn an_isolated_particle_falls_ballistically_and_rejoins_the_pool() {
    // One fluid particle (too few to mesh) 0.2 m above a pool 0.05 m deep at dt = 5 ms. While
    // isolated it flies ballistically: with v += dt g, x += dt v (the field's update) it is at
    // y0 - g dt^2 k (k + 1) / 2 after k steps, to rounding. Falling 0.2 m takes
    // sqrt(2 0.2 / g) = 0.20 s, 40 steps, so it must be meshed with the pool again (seed Fig. 5)
    // by then, and stay so, inside the pool, to the end at 0.25 s. Measured: isolated for 39
    // steps, on the ballistic path to 1.1e-16 m, meshed from step 40, at y = 0.037 m at the end
    // (the pool's top particles are at 0.045 m). Later the splash lifts it back to the surface,
    // where at step 67 it is removed as too close to a neighbour (seed section 2.2.4): so the
    // run stops before.
    let (dt, g, h) = (0.005, 9.81, 0.01);
    let text = tank(0.2, 0.05, h, "").replace("end = 2.0", "end = 0.25").replace("dt = 0.01", &format!("dt = {dt}"))
        + "[[bodies]]\nkind = \"fluid\"\nmaterial = \"water\"\nbox = { min = [0.1, 0.25], max = [0.1101, 0.2601] }\n";
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let drop = {
        let p = &b.sim.world.particles;
        let top = (0..p.len()).max_by(|&i, &j| p.positions()[i].y.total_cmp(&p.positions()[j].y)).unwrap();
        p.ids()[top]
    };
    let state = |sim: &pfem::core::simulation::Simulation<D2>| {
        let p = &sim.world.particles;
        let i = p.ids().iter().position(|&id| id == drop).expect("the particle stays in the run");
        (p.positions()[i].y, p.flags()[i].contains(Flags::ISOLATED))
    };
    let y0 = state(&b.sim).0;
    let (mut flight, mut worst): (u64, f64) = (0, 0.0);
    let (mut rejoined, mut isolated_again) = (None, false);
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let (y, isolated) = state(&b.sim);
        match (isolated, rejoined) {
            (true, None) => {
                let k = b.sim.world.step as f64;
                worst = worst.max((y - (y0 - g * dt * dt * k * (k + 1.0) / 2.0)).abs());
                flight = b.sim.world.step;
            }
            (false, None) => rejoined = Some(b.sim.world.step),
            (true, Some(_)) => isolated_again = true,
            (false, Some(_)) => {}
        }
    }
    let (y, _) = state(&b.sim);
    println!(
        "isolated for {flight} steps (off the ballistic path by {worst:.2e} m), meshed from step {rejoined:?}, y = {y:.4} m at the end"
    );
    assert!((35..=41).contains(&flight), "isolated for {flight} steps");
    assert!(worst < 1e-12, "off the ballistic path by {worst} m");
    assert_eq!(rejoined, Some(flight + 1), "meshed again right after the flight");
    assert!(!isolated_again, "isolated again after rejoining");
    assert!(y > 0.0 && y < 0.05, "at the end: y = {y}, not inside the pool");
}

#[test]
fn a_flying_particle_against_a_wall_keeps_no_velocity_it_does_not_move_with() {
    // One particle (too few to mesh) 0.45 h beside a column of wall particles, within the
    // contact reach (h / 2) of each: falling, its path passes within reach of the wall particle
    // below it. The contact used to keep it in place and drop only the velocity towards that
    // wall particle, so gravity's part along the wall grew every step with no motion: in the
    // dam break a splash particle held so on the right wall reached 29 m/s, and its h / |v|
    // set the length of every step to the end (13,825 steps to 4 s instead of about 2,200).
    // Now each step it moves with the velocity it keeps: the velocity left after the contact
    // (sliding) when that path is free, else none. Started level between two wall particles
    // (y = 0.2), and 2 mm above one (y = 0.197: within reach of it from the start).
    for y in [0.2, 0.197] {
        flying_particle_beside_a_wall(y);
    }
}

/// One particle falling from height `y` beside a wall column (see the test above).
fn flying_particle_beside_a_wall(y: f64) {
    let text = format!(
        r#"dim = 2
h = 0.01
gravity = [0.0, -9.81]
[time]
end = 0.3
dt = 0.005
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [-0.0045, {lo}], max = [0.0056, {hi}] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.0, -0.5], max = [0.02, 0.3] }}
[[fields]]
type = "fluid"
"#,
        lo = y - 0.005,
        hi = y + 0.0051,
    );
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let fluid = |b: &pfem::core::scene::build::Built<D2>| {
        let p = &b.sim.world.particles;
        let i = (0..p.len()).find(|&i| p.flags()[i].contains(Flags::FLUID)).expect("the particle is kept");
        let v = p.get(&Attr::<<D2 as Dim>::Point>::new("velocity")).unwrap()[i];
        (p.positions()[i], v)
    };
    let (mut x, _) = fluid(&b);
    let start = x;
    let (mut fastest, mut worst) = (0.0f64, 0.0f64);
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let (y, v) = fluid(&b);
        // The step's displacement against the velocity the particle keeps.
        worst = worst.max(((y - x) - v * 0.005).length());
        fastest = fastest.max(v.length());
        x = y;
    }
    let contacts = b.sim.fields[0].figures()["wall_contacts"];
    eprintln!(
        "from y = {y}: at {x:?} after 0.3 s; fastest {fastest:.3} m/s; displacement off dt v by {worst:.2e} m; {contacts} contacts"
    );
    assert!(contacts > 0.0, "the particle never touched the wall");
    assert!(worst < 1e-12, "it kept a velocity it did not move with (off by {worst:e} m in a step)");
    assert!(fastest <= 9.81 * 0.3 + 1e-9, "faster than free fall: {fastest} m/s");
    // And it slides off instead of hanging on the wall at rest: free fall over 0.3 s is 0.441 m.
    assert!(start.y - x.y > 0.4, "fell only {} m", start.y - x.y);
}

/// The default dam break (`scenarios/dam_break.toml`), built, to run until `end` seconds with
/// `extra` in the fluid table.
fn dam_break(extra: &str, end: f64) -> pfem::core::scene::build::Built<D2> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dam_break.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("end = 0.6 ", &format!("end = {end} "))
        .replace("type = \"fluid\"", &format!("type = \"fluid\"\n{extra}"));
    pfem::link_plugins();
    Scene::parse(&path, &text).unwrap().build::<D2>(None).unwrap()
}

#[test]
fn a_step_too_long_for_the_mesh_stops_with_a_hint_in_local_spacings() {
    // The dam break at a fixed 5 ms step with no halving: the front's particles soon move more
    // than half a spacing per step and an element turns inside out. The diagnostic names the
    // particles and says how far they move per step, in particle spacings (a refinement zone's
    // where one applies). Measured: step 29, "up to 1.4 particle spacings".
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dam_break.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("adaptive = { initial = 1e-3, min = 1e-6, max = 5e-3, safety = 0.5 }", "dt = 5e-3")
        .replace("type = \"fluid\"", "type = \"fluid\"\nmax_cuts = 0");
    pfem::link_plugins();
    let mut b = Scene::parse(&path, &text).unwrap().build::<D2>(None).unwrap();
    let e = loop {
        match b.sim.step() {
            Ok(_) if b.sim.world.time < 0.3 => continue,
            Ok(_) => panic!("no step failed by t = 0.3 s"),
            Err(e) => break e.to_string(),
        }
    };
    println!("{e}");
    let moved: f64 = e
        .split("Particles move up to ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no motion hint in: {e}"));
    assert!(
        e.contains("particle spacings (h, or a refinement zone's) per step") && e.contains("turned inside out"),
        "{e}"
    );
    assert!(moved > 0.5, "{e}");
}

/// The default dam break to t = 0.25 s with `extra` in the fluid table: the largest volume
/// change (share of the first mesh's) and the front (m) at t = 0.05, 0.1, ..., 0.25 s.
fn dam_break_volume(extra: &str) -> (f64, Vec<f64>) {
    let mut b = dam_break(extra, 0.25);
    let mut fronts = Vec::new();
    while !b.sim.finished() {
        b.sim.step().unwrap();
        // The output times (every 5 ms) are stepped on exactly.
        if b.sim.world.time >= 0.05 * (fronts.len() + 1) as f64 - 1e-9 {
            fronts.push(pfem::core::probes::front(&b.sim.world, 0, None));
        }
    }
    (b.sim.max_volume_change, fronts)
}

#[test]
fn the_pressure_by_conjugate_gradients_takes_the_cholesky_step() {
    // `pressure_solver = "cg"` solves with the pressure operator's symmetric part by conjugate
    // gradients (to 1e-4) inside the same GMRES iterations (to 1e-3) that the Cholesky factor
    // preconditions: the step is the same to those tolerances. Measured on the default dam break
    // with `passes = 1` to 0.25 s: fronts equal to 7.4e-9, the same volume change; a
    // hydrostatic tank at rest stays so.
    hydrostatic_tank("scheme = \"fractional-step\"\npressure_solver = \"cg\"");
    let (v_chol, f_chol) = dam_break_volume("scheme = \"fractional-step\"\npasses = 1");
    let (v_cg, f_cg) = dam_break_volume("scheme = \"fractional-step\"\npasses = 1\npressure_solver = \"cg\"");
    let gap = f_cg.iter().zip(&f_chol).map(|(a, b)| (a / b - 1.0).abs()).fold(0.0, f64::max);
    println!("cg vs Cholesky: largest front gap {gap:.2e}, volume {v_cg:.5} vs {v_chol:.5}");
    assert!(gap < 1e-6, "fronts {f_cg:?} vs {f_chol:?}");
    assert!((v_cg - v_chol).abs() < 1e-4, "volume {v_cg} vs {v_chol}");
}

/// A column of liquid `material` (0.05 x 0.1 m, h = 0.01) on a floor against a left wall, run
/// to `end` at a fixed `dt` with `fluid` in the fluid table.
fn column(fluid: &str, material: &str, dt: f64, end: f64) -> String {
    format!(
        r#"dim = 2
h = 0.01
gravity = [0.0, -9.81]
[time]
end = {end}
dt = {dt}
[remesh]
every = 1
[materials.m]
{material}
[[bodies]]
kind = "fluid"
material = "m"
box = {{ min = [0.0, 0.0], max = [0.05, 0.1] }}
[[bodies]]
kind = "wall"
box = {{ min = [-0.02, -0.02], max = [0.0, 0.2] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.0, -0.02], max = [0.3, 0.0] }}
[[fields]]
type = "fluid"
{fluid}
"#
    )
}

/// The [`column`] of a viscous liquid (rho = 998.2, viscosity `mu`) collapsing for 0.1 s at a
/// fixed `dt` with the fractional step's `passes`: the particle positions, the nonlinear
/// iterations per step and the steps retried iterated.
fn viscous_column(mu: f64, dt: f64, passes: &str) -> (Vec<[f64; 2]>, f64, f64) {
    let fluid = format!("scheme = \"fractional-step\"\npasses = {passes}");
    let text = column(&fluid, &format!("density = 998.2\nviscosity = {mu}"), dt, 0.1);
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let x = b.sim.world.particles.positions().iter().map(|q| [q.x, q.y]).collect();
    let f = b.sim.fields[0].figures();
    (x, f["nonlinear_iterations_per_step"], f.get("iterated_retries").copied().unwrap_or(0.0))
}

#[test]
fn the_fractional_step_iterates_where_viscosity_dominates() {
    // One splitting pass solves the momentum with the last pressure and corrects through
    // diag(A)^-1: right while the mass dominates A, wrong once viscosity does. `passes = "auto"`
    // (the default) takes one pass up to viscous number nu dt / h^2 = 0.3 and iterates above.
    // Measured (h = 0.01, dt = 1e-3 and 2.5e-3, viscosity 1 to 100 Pa s): one pass ends within
    // 0.016 h of the iterated run up to 0.25 (5-10 x cheaper); with a fixed single pass, from
    // 0.75 on steps invert and are retried iterated (16 of 100 at viscous number 1), and at 10
    // the column ran off at 6 m/s where the iterated step gives 7e-3.
    let gap = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        assert_eq!(a.len(), b.len(), "particles inserted or removed differently");
        a.iter().zip(b).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).fold(0.0, f64::max) / 0.01
    };
    // Viscous number 0.1: one pass per step, close to the iterated run.
    let (xi, iters_i, _) = viscous_column(10.0, 1e-3, "\"iterate\"");
    let (xa, iters_a, retries) = viscous_column(10.0, 1e-3, "\"auto\"");
    let g = gap(&xa, &xi);
    println!("viscous number 0.1: auto {iters_a} iterations per step (iterated {iters_i:.2}), gap {g:.4} h");
    assert!(iters_a == 1.0 && retries == 0.0, "{iters_a} iterations, {retries} retries");
    assert!(g < 0.05, "one pass is {g} h from the iterated run");
    // Viscous number 1: auto iterates, as "iterate" does (both halve every step three times:
    // the splitting, iterated, converges slowly there too); one fixed pass fails.
    let (xi, iters_i, _) = viscous_column(100.0, 1e-3, "\"iterate\"");
    let (xa, iters_a, _) = viscous_column(100.0, 1e-3, "\"auto\"");
    let (_, _, retries_one) = viscous_column(100.0, 1e-3, "1");
    let g = gap(&xa, &xi);
    println!(
        "viscous number 1: auto {iters_a:.2} iterations per step (iterated {iters_i:.2}), gap {g:.2e} h; one pass: {retries_one} steps retried iterated"
    );
    assert!(g < 1e-3, "auto is {g} h from the iterated run");
    assert!(retries_one > 0.0, "a single pass should fail here");
}

#[test]
fn a_refined_zone_makes_the_fractional_step_iterate_where_its_small_elements_are_viscous() {
    // The viscous number that chooses one pass or iterating is each element's, with its own
    // size: the column above at viscous number 0.1 (one pass everywhere), its lower half
    // refined to h / 2 (0.4 there, above ONE_PASS_VISCOUS_NUMBER = 0.3). Fails with the
    // scene's h in the number (checked): the zoned run then takes one pass per step too.
    let run = |passes: &str, zone: bool| {
        let fluid = format!("scheme = \"fractional-step\"\npasses = {passes}");
        let mut text = column(&fluid, "density = 998.2\nviscosity = 10.0", 1e-3, 0.05);
        if zone {
            let zones =
                "[[remesh.zones]]\nh = 0.005\nregion = { shape = \"box\", min = [0.0, 0.0], max = [0.05, 0.05] }\n";
            text = text.replace("[materials.m]", &format!("{zones}[materials.m]"));
        }
        let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
        while !b.sim.finished() {
            b.sim.step().unwrap();
        }
        let f = b.sim.fields[0].figures();
        (b.sim.world.particles.len(), f["nonlinear_iterations_per_step"])
    };
    let (n_plain, plain) = run("\"auto\"", false);
    let (n_zone, zoned) = run("\"auto\"", true);
    println!("auto: {plain} iterations per step ({n_plain} particles); refined zone: {zoned} ({n_zone} particles)");
    assert!(n_zone > n_plain + 20, "the zone inserted {} particles", n_zone - n_plain);
    assert_eq!(plain, 1.0, "viscous number 0.1 takes one pass");
    assert!(zoned > 1.5, "the refined zone should make the steps iterate: {zoned} iterations per step");
}

#[test]
fn one_fractional_step_pass_per_step_follows_the_iterated_splitting() {
    // `passes = 1`: one momentum solve, one pressure solve and the correction per step (the
    // classic incremental projection) instead of iterating the splitting to the monolithic
    // step. On the default dam break to 0.25 s, measured: fronts within 0.67 % of the iterated
    // run's at t = 0.05, 0.1, 0.15 s (later the front's tip jumps between particles, see the
    // volume test below), largest volume change 0.39 % (0.22 % iterated), 1.8 x cheaper per
    // step (docs/performance.md). Bounds: the issue's 1 % for the volume and a third of the
    // L/20-L/40 convergence gap (3 %) for the fronts.
    let (v_it, f_it) = dam_break_volume("scheme = \"fractional-step\"\npasses = \"iterate\"");
    let (v_one, f_one) = dam_break_volume("scheme = \"fractional-step\"\npasses = 1");
    let gaps: Vec<f64> = f_one.iter().zip(&f_it).take(3).map(|(a, b)| (a / b - 1.0).abs()).collect();
    println!("one pass vs iterated: front gaps {gaps:.4?}, volume {v_one:.4} vs {v_it:.4}");
    assert!(gaps.iter().all(|&g| g < 0.01), "fronts {f_one:?} vs {f_it:?}");
    assert!(v_one <= 0.01, "volume changed by {v_one}");
}

#[test]
fn the_dam_break_keeps_its_volume_within_a_percent_by_giving_back_what_remeshing_creates() {
    // Issue 4: at h = L/20 the volume changes by at most 1 % up to t = 0.25 s. Remeshing alone
    // creates more (measured: 2.2 %, mostly the front's tip wetting the floor under it);
    // given back by a potential displacement of the particles, the largest change is about
    // that of one remesh (measured 0.22 %; up to t = 4 s see docs/validation.md). The fronts
    // are printed, not compared: a maximum over particles, the front jumps when its tip
    // particle changes, and two runs whose steps differ in the least differ by 2-5 % by 0.25 s
    // (with and without: 0.558 and 0.559 m here on 2026-12-25, 0.551 and 0.578 m before; 0.5774
    // and 0.5774 m with probes every 1 ms).
    // The band against the experiment is checked with the correction on (the default) by
    // `the_dam_break_front_runs_ahead_of_martin_and_moyce_within_the_band`.
    let (with, fronts) = dam_break_volume("");
    let (without, fronts_without) = dam_break_volume("volume_correction = false");
    let gaps: Vec<f64> = fronts.iter().zip(&fronts_without).map(|(a, b)| (a / b - 1.0).abs()).collect();
    let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    println!(
        "largest volume change to 0.25 s: {:.2} %, {:.2} % without; fronts {fronts:.4?} m vs {fronts_without:.4?} m, mean gap {:.2} %",
        100.0 * with,
        100.0 * without,
        100.0 * mean
    );
    assert!(with <= 0.01, "volume changed by {with}");
    assert!(without > 0.01, "without the correction the volume changed by only {without}: the test shows nothing");
    assert_eq!(gaps.len(), 5);
}

#[test]
fn the_explicit_scheme_steps_over_a_meshed_wall_corner() {
    // The dam break's lattice corner at the origin is meshed with a wall-only triangle (the
    // alpha shape keeps a wall corner's cell, core/src/alpha_shape.rs); such an element has no
    // fluid material, and the explicit scheme's stable step once took it in and came out 0
    // (every explicit run of `cargo xtask study dam_break` stopped at t = 0.02 s).
    let mut b = dam_break("scheme = \"explicit\"\nbulk_modulus = 3.4e5", 0.01);
    let walls_only = |b: &pfem::core::scene::build::Built<D2>| {
        let f = b.sim.world.particles.flags();
        b.sim.world.mesh.elements.iter().filter(|e| e.iter().all(|&v| f[v as usize].contains(Flags::WALL))).count()
    };
    assert!(walls_only(&b) > 0, "the scene should have a meshed wall corner");
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    assert!(b.sim.world.time >= 0.01 - 1e-12);
}

/// Positions and pressures of the dam break after `end` seconds with `extra` in the fluid table.
/// Positions, pressures and nonlinear iterations per step of the default dam break after
/// `end` seconds, with `extra` in the fluid table.
fn dam_break_state(extra: &str, end: f64) -> (Vec<[f64; 2]>, Vec<f64>, f64) {
    let mut b = dam_break(extra, end);
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let p = &b.sim.world.particles;
    let x = p.positions().iter().map(|q| [q.x, q.y]).collect();
    let iterations = b.sim.fields[0].figures()["nonlinear_iterations_per_step"];
    (x, p.get(&Attr::<f64>::new("pressure")).unwrap().to_vec(), iterations)
}

/// The largest distance between the particles of two dam-break states (m) and the largest
/// difference of their pressures, as a share of rho g 2L; the remeshes must have kept the same
/// particles.
fn state_difference(a: (&[[f64; 2]], &[f64]), b: (&[[f64; 2]], &[f64])) -> (f64, f64) {
    assert_eq!(a.0.len(), b.0.len(), "the remeshes diverged");
    let dx = a.0.iter().zip(b.0).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).fold(0.0, f64::max);
    let dp = a.1.iter().zip(b.1).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max) / (998.2 * 9.81 * 0.292);
    (dx, dp)
}

#[test]
fn the_fractional_step_converges_to_the_monolithic_solution() {
    // Both schemes solve the same discrete equations (the splitting is iterated to the same
    // tolerance), so over the first 20 steps of the dam break they must agree to about the
    // nonlinear tolerance (1e-6): measured 1.3e-8 m in positions and 3.2e-7 of rho g 2L in
    // pressure (2026-12-25; 6e-11 m and 3e-9 when first measured). The rise is the monolithic
    // default's: since 89c33fc it takes chord iterations, which stop at the tolerance 1.3e-8 m
    // from full Picard (the test below); against full Picard (`chord = false`) the fractional
    // step is 2.8e-10 m and 1.1e-8 off (2026-12-25, a temporary run).
    let (xm, pm, _) = dam_break_state("", 0.04);
    let (xf, pf, _) = dam_break_state("scheme = \"fractional-step\"\npasses = \"iterate\"", 0.04);
    let (dx, dp) = state_difference((&xm, &pm), (&xf, &pf));
    println!("fractional vs monolithic after 0.04 s: positions {dx:.2e} m, pressure {dp:.2e} of rho g 2L");
    assert!(dx < 1e-6, "positions differ by {dx} m");
    assert!(dp < 1e-3, "pressures differ by {dp} of rho g 2L");
}

#[test]
fn newton_converges_to_the_picard_solution_in_fewer_iterations() {
    // Same discrete equations, same tolerance (1e-6): over the first 20 steps of the dam break
    // the two agree to about the tolerance. Factorising every iteration (`chord = false`),
    // Newton converges quadratically (measured in one step: changes 2.7e-2, 7.2e-6, 3.6e-11)
    // and takes fewer iterations than Picard's linear convergence. Without the volume
    // correction: a step after it gave volume back starts from moved particles and takes one
    // more iteration with either solver (3.08 per step for Newton here), which is not theirs.
    let (xp, pp, ip) = dam_break_state("chord = false\nvolume_correction = false", 0.04);
    let (xn, pn, inw) = dam_break_state("chord = false\nvolume_correction = false\nnonlinear = \"newton\"", 0.04);
    let (dx, dp) = state_difference((&xp, &pp), (&xn, &pn));
    eprintln!(
        "newton vs picard after 0.04 s: positions {dx:.2e} m, pressure {dp:.2e} of rho g 2L; iterations per step {inw:.2} vs {ip:.2}"
    );
    // Measured: 2.5e-9 m, 2.7e-7 of rho g 2L; 3.00 against 3.57 iterations per step.
    assert!(dx < 1e-6, "positions differ by {dx} m");
    assert!(dp < 1e-3, "pressures differ by {dp} of rho g 2L");
    assert!(inw <= 3.0 + 1e-12 && inw < ip, "newton {inw} iterations per step, picard {ip}");
    // Chord iterations (the default) reuse one factorisation per step and end at the same
    // solution to the tolerance's order.
    let (xc, pc, ic) = dam_break_state("volume_correction = false", 0.04);
    let (dc, _) = state_difference((&xp, &pp), (&xc, &pc));
    eprintln!("chord vs full picard: positions {dc:.2e} m, iterations per step {ic:.2}");
    // Measured: 1.3e-8 m, 3.86 iterations per step with 1.0 factorisations.
    assert!(dc < 1e-6, "chord positions differ by {dc} m");
}

#[test]
fn newton_falls_back_to_picard_where_a_yield_stress_makes_the_residual_rough() {
    // A Bingham mud at rest: the strain-rate norm is not differentiable at zero strain, so
    // Newton's updates can grow; the step then goes on with Picard from the iterate before the
    // growing update, and ends at Picard's solution.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/bingham_collapse.toml");
    let run = |extra: &str| {
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("tolerance = 1e-4\nmax_iterations = 60", "tolerance = 1e-8\nmax_iterations = 300")
            .replace("type = \"fluid\"", &format!("type = \"fluid\"\n{extra}"));
        let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
        for _ in 0..5 {
            b.sim.step().unwrap();
        }
        let x: Vec<[f64; 2]> = b.sim.world.particles.positions().iter().map(|q| [q.x, q.y]).collect();
        (x, b.sim.fields[0].figures())
    };
    // A tight tolerance: Picard's linear convergence stops farther from the solution than the
    // change it tests.
    let (xp, fp) = run("");
    let (xn, fig) = run("nonlinear = \"newton\"");
    assert_eq!(xp.len(), xn.len(), "the remeshes diverged");
    let dx = xp.iter().zip(&xn).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).fold(0.0, f64::max);
    let per_step = |f: &std::collections::BTreeMap<String, f64>| f["nonlinear_iterations_per_step"];
    eprintln!(
        "bingham, newton vs picard after 5 steps: positions {dx:.2e} m, newton fell back in {} steps; iterations per step {:.1} vs {:.1}",
        fig["newton_fallbacks"],
        per_step(&fig),
        per_step(&fp)
    );
    // Measured (tolerance 1e-8, chord iterations): 2.8e-9 m; Newton fell back in 4 of the 5
    // steps and took 88.2 iterations per step against Picard's 129.2; neither halved a step.
    assert_eq!((fig["step_halvings"], fp["step_halvings"]), (0.0, 0.0));
    assert!(fig["newton_fallbacks"] > 0.0);
    assert!(dx < 1e-6, "positions differ by {dx} m");
}

#[test]
fn a_quasi_incompressible_column_settles_with_the_volume_its_pressure_compresses() {
    // Linear compressibility, dp/dt + K div v = 0 (seed eq. 10): a water column at rest under
    // gravity compresses until p = rho g (y_s - y); the volume lost is then int p / K dV (here
    // rho g H / 2K = 0.5 % with K = 1e5 Pa). Measured with both schemes: pressure 4e-4 of
    // rho g H off hydrostatic, volume lost within 0.25 % of int p / K (monolithic exact to the
    // printed digits, BDF2 0.12 %). With BDF2 as well: its
    // pressure once took BDF2's own rate against the step's volume strain, which settles at
    // 1.5 times the pressure of the volume lost (and grew the heated cavity's acoustic modes).
    let (w, depth, h) = (0.2, 0.1, 0.01);
    for (scheme, time) in [("monolithic", ""), ("fractional-step", ""), ("monolithic", "time_integration = \"bdf2\"")] {
        let extra = format!("scheme = \"{scheme}\"\nquasi_incompressible = true\nbulk_modulus = 1e5\n{time}");
        let scheme = format!("{scheme} {time}");
        let b = settle::<D2>(&tank(w, depth, h, &extra));
        let (worst, _) = off_hydrostatic(&b.sim, depth);
        let p = &b.sim.world.particles;
        let (pr, x) = (p.get(&Attr::<f64>::new("pressure")).unwrap(), p.positions());
        // int p dV with the lumped (nodal) volumes of the mesh.
        let mesh = &b.sim.world.mesh;
        let p_volume: f64 = (0..mesh.len())
            .map(|e| mesh.measure(x, e) / 3.0 * mesh.elements[e].iter().map(|&v| pr[v as usize]).sum::<f64>())
            .sum();
        let expected = -p_volume / 1e5;
        let lost = b.sim.fields[0].figures()["solver_volume_change"];
        println!(
            "{scheme}: pressure off hydrostatic by {worst:.2e} of rho g H; volume change {lost:.4e} vs {expected:.4e}"
        );
        assert!(worst < 0.01, "{scheme}: pressure error {worst}");
        assert!((lost - expected).abs() < 0.02 * expected.abs(), "{scheme}: volume {lost} vs {expected}");
    }
}

#[test]
fn an_explicit_weakly_compressible_column_settles_to_hydrostatic_pressure() {
    // The explicit scheme (seed eq. 10) with K = 1e5 Pa (sound speed 10 m/s): released with
    // p = 0, the column rings, and the linear bulk viscosity damps it; after 2 s the pressure
    // must be hydrostatic within 1 % of rho g H and the speed below 1e-3 m/s (issue 4's
    // bounds). The step conserves acoustic energy: with the default c_L = 0.06 the ringing
    // decays slowly (measured 22 % of rho g H left at 2 s), with c_L = 0.3 it settles
    // (measured 4e-3 of rho g H, 1.0e-4 m/s).
    // dt = 0.01 s is about 30 times the acoustic limit: the field sub-cycles on each mesh.
    let sub = explicit_tank_settles("no-slip walls", "")["substeps_per_step"];
    println!("  {sub} sub-steps per step");
    assert!(sub > 10.0, "the step should be sub-cycled: {sub}");
}

/// The 0.2 x 0.1 m water tank with the explicit scheme (K = 1e5 Pa, c_L = 0.3, `extra` added),
/// released with p = 0: after 2 s its pressure must be hydrostatic within 1 % of rho g H and its
/// speed below 1e-3 m/s (issue 4's bounds). Returns the field's figures.
fn explicit_tank_settles(what: &str, extra: &str) -> std::collections::BTreeMap<String, f64> {
    let (w, depth, h) = (0.2, 0.1, 0.01);
    let extra = format!("scheme = \"explicit\"\nbulk_modulus = 1e5\nbulk_viscosity = 0.3\n{extra}");
    let b = settle::<D2>(&tank(w, depth, h, &extra));
    let (worst, speed) = off_hydrostatic(&b.sim, depth);
    println!("explicit tank, {what}, after 2 s: pressure off by {worst:.2e} of rho g H, speed {speed:.2e} m/s");
    assert!(worst < 0.01, "{what}: pressure error {worst}");
    assert!(speed < 1e-3, "{what}: speed {speed}");
    b.sim.fields[0].figures()
}

#[test]
#[ignore = "7 minutes: the 3D lattice's slivers (quality 0.01-0.05) set the acoustic limit on their \
            heights, 2,089 sub-steps per 10 ms step. Measured 2026-12-15 (after the 3D perturbation \
            and collapse threshold): 9.4e-4 of rho g H, 4.5e-5 m/s after 2 s (8.5e-4, 4.8e-5 before)"]
fn an_explicit_3d_column_settles_to_hydrostatic_pressure_with_a_remesh_every_step() {
    // The 2D test above in 3D (the tank of the 3D tests, K = 1e5 Pa, c_L = 0.3, released with
    // p = 0, a remesh every 10 ms): flat tetrahedra take part as in the implicit schemes (their
    // volume rate and the pressure's work only) and do not limit the step. Bounds: issue 4's.
    let extra = "scheme = \"explicit\"\nbulk_modulus = 1e5\nbulk_viscosity = 0.3";
    let b = settle::<D3>(&tank_3d("[time]\nend = 2.0\ndt = 0.01\n[remesh]\nevery = 1", extra));
    let (worst, speed) = off_hydrostatic(&b.sim, 0.05);
    let sub = b.sim.fields[0].figures()["substeps_per_step"];
    println!(
        "explicit 3D tank after 2 s ({sub} sub-steps per step): pressure off by {worst:.2e} of rho g H, speed {speed:.2e} m/s"
    );
    assert!(worst < 0.01, "pressure error {worst}");
    assert!(speed < 1e-3, "speed {speed}");
}

/// Runs a scene to its end.
fn settle<D: Dim + FromAny<D>>(text: &str) -> pfem::core::scene::build::Built<D> {
    let mut b = parse(text).unwrap().build::<D>(None).unwrap();
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    b
}

/// Largest deviation of the fluid pressure from rho g (y_s - y), as a share of rho g `depth`
/// (y the vertical coordinate, the last one; y_s the highest fluid particle), and the largest
/// fluid speed.
fn off_hydrostatic<D: Dim>(sim: &pfem::core::simulation::Simulation<D>, depth: f64) -> (f64, f64) {
    let p = &sim.world.particles;
    let pr = p.get(&Attr::<f64>::new("pressure")).unwrap();
    let v = p.get(&Attr::<D::Point>::new("velocity")).unwrap();
    let up = |i: usize| p.positions()[i].coords()[D::N - 1];
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.flags()[i].contains(Flags::FLUID)).collect();
    let ys = fluid.iter().map(|&i| up(i)).fold(f64::NEG_INFINITY, f64::max);
    let rho_g = 998.2 * 9.81;
    let worst = fluid.iter().map(|&i| (pr[i] - rho_g * (ys - up(i))).abs() / (rho_g * depth)).fold(0.0, f64::max);
    (worst, fluid.iter().map(|&i| v[i].length()).fold(0.0, f64::max))
}

/// Velocities of a sloshing tank after `end` seconds at step `dt`, on the initial mesh (no
/// remeshing: the error is then the time integration's alone).
fn sloshing_velocities(extra: &str, dt: f64, end: f64) -> Vec<[f64; 2]> {
    let text = tank(0.2, 0.1, 0.01, extra)
        .replace("end = 2.0", &format!("end = {end}"))
        .replace("dt = 0.01", &format!("dt = {dt}"))
        .replace("every = 1", "every = 1000000")
        + "[[regions]]\nbox = { min = [0.0, 0.0], max = [0.1, 0.1] }\nvelocity = [0.0, 0.02]\n";
    let b = settle::<D2>(&text);
    let p = &b.sim.world.particles;
    let v = p.get(&Attr::<<D2 as pfem::core::math::Dim>::Point>::new("velocity")).unwrap();
    v.iter().map(|q| [q.x, q.y]).collect()
}

#[test]
fn bdf2_converges_at_second_order_in_time_and_backward_euler_at_first() {
    // Self-convergence on a fixed mesh: e(dt) = |v(dt) - v(dt/2)| over all particles at
    // t = 0.2 s, order log2(e(dt) / e(dt/2)), dt = 4, 2, 1 ms. The PSPG time scale is held at
    // 10 ms so that the discrete operator is the same for every dt (with tau ~ dt the
    // stabilisation error mixes in). Measured: backward Euler 0.91, BDF2 1.87 (the impulsive
    // start keeps both slightly below their asymptotic orders).
    let diff = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        a.iter().zip(b).map(|(x, y)| (x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2)).sum::<f64>().sqrt()
    };
    for (extra, lo, hi) in [("tau_time = 0.01", 0.8, 1.3), ("tau_time = 0.01\ntime_integration = \"bdf2\"", 1.7, 2.4)] {
        let v: Vec<Vec<[f64; 2]>> =
            [0.004, 0.002, 0.001].iter().map(|&dt| sloshing_velocities(extra, dt, 0.2)).collect();
        let (e1, e2) = (diff(&v[0], &v[1]), diff(&v[1], &v[2]));
        let order = (e1 / e2).log2();
        println!("{extra:?}: e(dt) = {e1:.3e}, e(dt/2) = {e2:.3e}, order {order:.2}");
        assert!((lo..=hi).contains(&order), "{extra}: order {order}");
    }
}

/// A body of viscoplastic material on a floor, free on its other sides: the largest x and
/// the largest y of the particles it starts with, at the start and after `end` seconds. (The
/// remesher may insert particles, for instance in the half-spacing gap between a body's foot
/// and the floor, where no face or summit moved: with the 2D lattice's Delaunay ties broken
/// otherwise, one inserted at the standing Bingham block's right foot was 1.2 mm beyond its
/// face, whose own particles had moved 1.1e-4 m.)
fn runout(material: &str, rheology: &str, shape: &str, end: f64) -> ([f64; 2], [f64; 2]) {
    let text = format!(
        r#"dim = 2
h = 0.005
gravity = [0.0, -9.81]
[time]
end = {end}
adaptive = {{ initial = 1e-3, min = 1e-6, max = 5e-3, safety = 0.5 }}
[remesh]
every = 1
[materials.mud]
{material}
[[bodies]]
kind = "fluid"
material = "mud"
{shape}
[[bodies]]
kind = "wall"
box = {{ min = [-0.2, -0.01], max = [0.4, 0.0] }}
[[fields]]
type = "fluid"
rheology = {{ {rheology} }}
tolerance = 1e-4
max_iterations = 60
"#
    );
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let first = b.sim.world.particles.ids().iter().copied().max().expect("a body has particles");
    let front = |sim: &pfem::core::simulation::Simulation<D2>| {
        let p = &sim.world.particles;
        let fluid = (0..p.len()).filter(|&i| p.flags()[i].contains(Flags::FLUID) && p.ids()[i] <= first);
        let x = fluid.clone().map(|i| p.positions()[i].x).fold(f64::NEG_INFINITY, f64::max);
        [x, fluid.map(|i| p.positions()[i].y).fold(f64::NEG_INFINITY, f64::max)]
    };
    let x0 = front(&b.sim);
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    (x0, front(&b.sim))
}

#[test]
fn a_bingham_block_stands_below_its_critical_height_and_slumps_above() {
    // Reference: a vertical free face of a cohesive (Tresca) material stands up to the
    // critical height H_c = 3.83 tau0 / (rho g) (Terzaghi's vertical cut; Bingham's yield
    // stress plays the cohesion). A block 0.1 m wide and 0.05 m high, rho = 1800 kg/m^3:
    // tau0 = 600 Pa gives H_c = 0.13 m (stands), tau0 = 50 Pa gives H_c = 0.011 m (slumps).
    // Measured over 0.3 s: the face moves 1.1e-4 m (Papanastasiou creep) and 0.086 m.
    let shape = "box = { min = [0.0, 0.0025], max = [0.1, 0.0525] }";
    for (tau0, stands) in [(600.0, true), (50.0, false)] {
        let material = format!("density = 1800.0\nviscosity = 1.0\nyield_stress = {tau0}");
        let (start, end) = runout(&material, "model = \"bingham\"", shape, 0.3);
        let (x0, x1) = (start[0], end[0]);
        println!("bingham tau0 = {tau0} Pa: face moved {:.3e} m", x1 - x0);
        if stands {
            assert!(x1 - x0 < 0.1 * 0.005, "tau0 = {tau0}: the block should stand, moved {}", x1 - x0);
        } else {
            assert!(x1 - x0 > 2.0 * 0.005, "tau0 = {tau0}: the block should slump, moved {}", x1 - x0);
        }
    }
}

#[test]
fn a_granular_heap_rests_below_its_friction_angle_and_flows_above() {
    // Reference: a cohesionless slope is stable when its angle is below the friction angle
    // (infinite-slope limit, tan(beta) < mu). Heaps 0.15 m wide at the base with slopes of
    // 10 and 45 degrees, with the frictional law (phi = 25 degrees) and with mu(I) (mu_s =
    // 0.38, i.e. 20.8 degrees, mu_2 = 0.64, 32.6 degrees); the test watches the summit. The
    // toe of a resting heap creeps (0.6 h in 0.3 s): its yield stress p tan(phi) vanishes with
    // the pressure at the free surface, where the regularised law is nearly Newtonian.
    // Measured: the 10 degree summits drop 1.2e-4 m, the 45 degree ones 0.03 m.
    for (model, material) in [
        ("model = \"frictional\"", "density = 1500.0\nviscosity = 0.01\nfriction_angle = 25.0"),
        ("model = \"mu-i\"", "density = 1500.0\nviscosity = 0.01"),
    ] {
        for (slope, rests) in [(10.0f64, true), (45.0, false)] {
            let top = 0.075 * slope.to_radians().tan();
            let shape = format!("polygon = {{ points = [[0.0, 0.0], [0.15, 0.0], [0.075, {top}]] }}");
            let (start, end) = runout(material, model, &shape, 0.3);
            let drop = start[1] - end[1];
            println!("{model}, slope {slope}: summit dropped {drop:.3e} m, toe moved {:.3e} m", end[0] - start[0]);
            if rests {
                assert!(drop < 0.1 * 0.005, "{model}, slope {slope}: the heap should rest, summit dropped {drop}");
            } else {
                assert!(drop > 2.0 * 0.005, "{model}, slope {slope}: the heap should flow, summit dropped {drop}");
            }
        }
    }
}

#[test]
fn extreme_parameters_run_stably_or_stop_with_a_diagnostic_never_writing_nan() {
    // Issue 4: viscosity 1e-6 to 1e3 Pa s, dt from 1e-6 s to 10 x the CFL limit (here
    // h / sqrt(2 g H) = 7 ms, so 0.07 s), yield stress 0 to far above rho g H (1e6 Pa vs
    // 1e3 Pa), density 1 to 13600 kg/m^3, for each scheme; a water column 0.05 x 0.1 m.
    // The implicit schemes run incompressible (their default) and quasi-incompressible
    // (bulk modulus 1e6 Pa, which the explicit scheme needs). Measured: every case runs except
    // these, which stop with a diagnostic that says why: dt = 10 x CFL for both implicit
    // schemes, either way (particles move 9 h per step and leave the mesh behind), tau0 = 1e6
    // Pa with the fractional step, either way (viscous number 5e6), and with the explicit
    // scheme (a viscous stability limit of 2e-11 s).
    let column = |(scheme, bulk): (&str, &str), material: &str, rheology: &str, dt: f64, steps: f64| {
        let fluid = format!("scheme = \"{scheme}\"\n{bulk}\nrheology = {{ {rheology} }}");
        column(&fluid, material, dt, dt * steps)
    };
    let water = "density = 998.2\nviscosity = 1.002e-3";
    let cases: Vec<(String, String, f64, f64)> = vec![
        ("density = 998.2\nviscosity = 1e-6".into(), String::new(), 1e-3, 40.0),
        ("density = 998.2\nviscosity = 1e3".into(), String::new(), 1e-3, 40.0),
        (water.into(), String::new(), 1e-6, 20.0),
        (water.into(), String::new(), 0.07, 5.0),
        ("density = 998.2\nviscosity = 1.002e-3\nyield_stress = 0.0".into(), "model = \"bingham\"".into(), 1e-3, 40.0),
        ("density = 998.2\nviscosity = 1.002e-3\nyield_stress = 1e6".into(), "model = \"bingham\"".into(), 1e-3, 40.0),
        ("density = 1.0\nviscosity = 1.8e-5".into(), String::new(), 1e-3, 40.0),
        ("density = 13600.0\nviscosity = 1.5e-3".into(), String::new(), 1e-3, 40.0),
    ];
    let quasi = "bulk_modulus = 1e6";
    let schemes = [
        ("monolithic", ""),
        ("monolithic", quasi),
        ("fractional-step", ""),
        ("fractional-step", quasi),
        ("explicit", quasi),
    ];
    for scheme in schemes {
        for (material, rheology, dt, steps) in &cases {
            let text = column(scheme, material, rheology, *dt, *steps);
            let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
            let mut outcome = String::from("completed");
            while !b.sim.finished() {
                if let Err(e) = b.sim.step() {
                    outcome = format!("stopped: {e}");
                    break;
                }
            }
            let p = &b.sim.world.particles;
            let v = p.get(&Attr::<<D2 as pfem::core::math::Dim>::Point>::new("velocity")).unwrap();
            let pr = p.get(&Attr::<f64>::new("pressure")).unwrap();
            let finite = p.positions().iter().all(|x| x.x.is_finite() && x.y.is_finite())
                && v.iter().all(|q| q.x.is_finite() && q.y.is_finite())
                && pr.iter().all(|q| q.is_finite());
            let vmax = v.iter().map(|q| q.norm()).fold(0.0, f64::max);
            println!(
                "{:16} {:18} {:40} dt {dt:.0e}: {} (t = {:.2e} s, |v| <= {vmax:.2e} m/s)",
                scheme.0,
                scheme.1,
                material.replace('\n', " "),
                outcome,
                b.sim.world.time
            );
            assert!(finite, "{scheme:?}, {material}, dt {dt}: a non-finite value was written");
            // A run that goes on must stay physical: nothing faster than free fall from the
            // tank's height allows (sqrt(2 g 0.2) = 2 m/s), with margin.
            assert!(vmax < 10.0, "{scheme:?}, {material}, dt {dt}: |v| = {vmax}");
            if outcome != "completed" {
                assert!(outcome.contains("fluid"), "the diagnostic names the field: {outcome}");
            }
            // Which cases stop (above), with or without the bulk modulus.
            let expected_stop = (*dt == 0.07 && scheme.0 != "explicit")
                || (material.contains("yield_stress = 1e6") && scheme.0 != "monolithic");
            assert_eq!(outcome != "completed", expected_stop, "{scheme:?}, {material}, dt {dt}: {outcome}");
        }
    }
}

/// A 0.1 x 0.1 x 0.05 m water tank, h = 0.01 m, two wall layers on the floor and the four
/// sides (rising 4 h above the water), with `time` (its `[time]` and `[remesh]` tables) and
/// `extra` in the fluid table.
fn tank_3d(time: &str, extra: &str) -> String {
    format!(
        r#"dim = 3
h = 0.01
gravity = [0.0, 0.0, -9.81]
{time}
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.05] }}
[[bodies]]
kind = "wall"
box = {{ min = [-0.02, -0.02, -0.02], max = [0.12, 0.12, 0.0] }}
[[bodies]]
kind = "wall"
box = {{ min = [-0.02, -0.02, 0.0], max = [0.0, 0.12, 0.09] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.1, -0.02, 0.0], max = [0.12, 0.12, 0.09] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.0, -0.02, 0.0], max = [0.1, 0.0, 0.09] }}
[[bodies]]
kind = "wall"
box = {{ min = [0.0, 0.1, 0.0], max = [0.1, 0.12, 0.09] }}
[[fields]]
type = "fluid"
{extra}
"#
    )
}

#[test]
fn a_3d_tank_at_rest_keeps_hydrostatic_pressure_with_both_implicit_schemes() {
    // The 3D path end to end (tetrahedra, 4 unknowns per node, the same remeshing rules, a
    // remesh every step): a 0.1 x 0.1 x 0.05 m water tank, h = 0.01 m, two wall layers on the
    // floor and the four sides, 0.5 s at dt = 0.01 s. Reference: p = rho g (z_s - z), v = 0, as
    // in 2D. It used to blow up (10 rho g H, 4 m/s by 0.5 s) on faults each of which alone
    // still moves it: flat tetrahedra (the lattice's co-circular faces) removed from the step
    // when round-off inverted them, and dropped by the alpha shape for their undefined
    // circumsphere, leaving non-conforming cracks; cells of the tank's vertical edges dropped as
    // climbing a wall; a failed tessellation repair losing vertices (particles falling through
    // the water as isolated ones); the wall-only cells of the edges' cubes filled one per cube
    // (the volume correction then moved the surface); and particles inserted at cube centres.
    // Measured: 2e-15 of rho g H and 1e-15 m/s (monolithic), 5.0e-5 and 1.9e-5 m/s (fractional
    // step: one splitting pass per step since 11b1a21, as the 2D tank's; 3e-7 and 3e-6 when
    // first measured, iterated); no particle inserted or removed.
    let text =
        |scheme: &str| tank_3d("[time]\nend = 0.5\ndt = 0.01\n[remesh]\nevery = 1", &format!("scheme = \"{scheme}\""));
    for scheme in ["monolithic", "fractional-step"] {
        let b = settle::<D3>(&text(scheme));
        let (worst, speed) = off_hydrostatic(&b.sim, 0.05);
        println!(
            "3D tank, {scheme}: pressure off by {worst:.2e} of rho g H, speed {speed:.2e} m/s, {} particles",
            b.sim.world.particles.len()
        );
        assert!(worst < 0.01, "{scheme}: pressure error {worst}");
        assert!(speed < 1e-3, "{scheme}: speed {speed}");
        assert_eq!(b.sim.world.particles.len(), 1756, "{scheme}: particles inserted or removed at rest");
    }
}

#[test]
fn an_explicit_step_refused_for_its_sub_steps_stops_at_once() {
    // The explicit scheme refuses a step that needs more than its sub-step limit; halving the
    // step cannot help (the halves need as many sub-steps together), so the run stops at the
    // first step with the diagnostic and no halving.
    let text = tank(0.1, 0.1, 0.01, "scheme = \"explicit\"\nbulk_modulus = 1e12").replace("dt = 0.01", "dt = 0.5");
    let s = parse(&text).unwrap();
    let mut b = s.build::<D2>(None).unwrap();
    let e = b.sim.step().unwrap_err().to_string();
    assert!(e.contains("sub-steps"), "{e}");
    assert_eq!(b.sim.fields[0].figures()["step_halvings"], 0.0, "{e}");
}

/// The half-width L of the symmetric collapse's column (m).
const COLLAPSE_HALF_WIDTH: f64 = 0.146;

/// Max x of the fluid particles at `end` for a water column 2 L wide centred on x = 0 (or its
/// right half against a symmetry plane at x = 0), in a tank from -4 L (or 0) to 4 L.
fn symmetric_collapse(half: bool, end: f64, scheme: &str, safety: f64) -> (f64, f64) {
    let (l, h) = (COLLAPSE_HALF_WIDTH, 0.1 * COLLAPSE_HALF_WIDTH);
    let lo = if half { -0.5 * h } else { -l - 0.5 * h };
    let tank_lo = if half { -0.5 * h } else { -4.0 * l - 0.5 * h };
    let left_wall = if half {
        String::new()
    } else {
        format!(
            "[[bodies]]\nkind = \"wall\"\nbox = {{ min = [{a}, {b}], max = [{c}, {d}] }}\n",
            a = tank_lo - 2.0 * h,
            b = -2.5 * h,
            c = tank_lo,
            d = 2.5 * l
        )
    };
    let symmetry = if half { "symmetry = [{ point = [0.0, 0.0], normal = [1.0, 0.0] }]\n" } else { "" };
    let text = format!(
        r#"dim = 2
h = {h}
gravity = [0.0, -9.81]
[time]
end = {end}
adaptive = {{ initial = 1e-3, min = 1e-6, max = 5e-3, safety = {safety} }}
[remesh]
every = 1
[materials.water]
density = 998.2
viscosity = 1.002e-3
[[bodies]]
kind = "fluid"
material = "water"
box = {{ min = [{lo}, {y0}], max = [{x1}, {y1}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{tank_lo}, {fb}], max = [{tr}, {y0}] }}
[[bodies]]
kind = "wall"
box = {{ min = [{tr}, {fb}], max = [{trw}, {top}] }}
{left_wall}[[fields]]
type = "fluid"
{scheme}
{symmetry}"#,
        y0 = 0.5 * h,
        x1 = l + 0.5 * h,
        y1 = 2.0 * l + 0.5 * h,
        fb = -1.5 * h,
        tr = 4.0 * l + 0.5 * h,
        trw = 4.0 * l + 2.5 * h,
        top = 2.5 * l,
    );
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let p = &b.sim.world.particles;
    let fluid = (0..p.len()).filter(|&i| p.flags()[i].contains(Flags::FLUID));
    let front = fluid.clone().map(|i| p.positions()[i][0]).fold(f64::NEG_INFINITY, f64::max);
    let left = fluid.map(|i| p.positions()[i][0]).fold(f64::INFINITY, f64::min);
    (front, left)
}

#[test]
fn a_symmetry_plane_gives_the_half_of_a_symmetric_collapse() {
    // A column 2 L wide collapsing both ways (h = L/10), and its right half against a symmetry
    // plane: the fronts agree early and at 0.15 s (the explicit scheme's in the median over
    // step sizes), and nothing crosses the plane. The mesh boundary on the plane is a mirror,
    // not a free surface: until the alpha shape knew it, the cell between the plane's lowest
    // fluid particle and the floor looked like a wall tip (two wall particles and a free facet
    // through the third) and went, so that particle fell: 64 times the full run's speed after
    // one step, the front 11 % behind, and at 0.15 s the half runs were -1.23 to +1.20 % off
    // the full ones (one pair per step safety 0.44 ... 0.52; the explicit scheme's +0.06 to
    // +2.23 %). Measured now: -0.56 to +0.23 % (monolithic), -0.06 to +0.25 % (explicit).
    // Early, the half run's run-out (front minus the column's initial half-width) against the
    // full run's mean: with the mirror taken for a free surface (the alpha shape's check
    // removed, 2026-12-25) it was -9.8 % (monolithic) and -6.9 % (explicit) at 0.02 s; as
    // built +0.29 % and +0.00 %; with the lattice's ties broken otherwise, within -0.25..+0.51
    // % (three trial tie rules, docs/performance.md 2026-12-25) and -0.25..+0.29 % (explicit
    // within 0.01 %; `remesh.order_seed` 1-4). Bound 2 %.
    let explicit = "scheme = \"explicit\"\nbulk_modulus = 3.4e5";
    for scheme in ["", explicit] {
        let l0 = COLLAPSE_HALF_WIDTH;
        let (h, _) = symmetric_collapse(true, 0.02, scheme, 0.5);
        let (f, f_left) = symmetric_collapse(false, 0.02, scheme, 0.5);
        let (half_run, full_run) = (h - l0, 0.5 * (f - f_left) - l0);
        let gap = half_run / full_run - 1.0;
        eprintln!(
            "{scheme:?}: run-out at 0.02 s: half {half_run:.5} m against the full run's {full_run:.5}, {:+.2} %",
            100.0 * gap
        );
        assert!(gap.abs() < 0.02, "{scheme:?}: the half run's run-out at 0.02 s is {:+.2} % off", 100.0 * gap);
    }
    // Late, at 0.15 s: one pair per step safety, the half run's front against the mean of the
    // full run's two. A single explicit pair there depends on which of the equally Delaunay
    // meshes of the lattice fill each run takes (the insertion order breaks the ties, and the
    // domain sets the order): over `remesh.order_seed` 1-4 the explicit pair at safety 0.46
    // came out -0.13, -1.83, -1.89 and -3.05 % (the default order: within -0.06..+0.25 %), the
    // other explicit pairs within -0.25..+0.60 %, every monolithic pair within -0.28..+0.49 %.
    // (A trial tie rule, the symbolic perturbation of 2026-12-25, gave a monolithic pair of
    // -0.98 %.) A fault of the mirror shifts every pair; a mesh draw moves one. So each
    // monolithic pair is bounded by 0.75 %; each explicit one by 4 % (the run stays on course),
    // and the explicit pairs' median by 0.75 % (-0.02..+0.25 % over the four seeds).
    let safeties = [0.44, 0.46, 0.48, 0.5, 0.52];
    let mut half_mono = 0.0;
    let pair = |scheme: &str, sf: f64, bound: f64| {
        let (h, h_left) = symmetric_collapse(true, 0.15, scheme, sf);
        let (f, f_left) = symmetric_collapse(false, 0.15, scheme, sf);
        let gap = h / (0.5 * (f - f_left)) - 1.0;
        eprintln!(
            "{scheme:?} safety {sf}: front at 0.15 s: full {f:.5} m (left {f_left:.5}), half {h:.5} m (left {h_left:.5}), {:+.2} %",
            100.0 * gap
        );
        assert!(h_left >= 0.0, "crossed the plane: {h_left}");
        assert!(gap.abs() < bound, "half {h} against full {f} (left {f_left})");
        (h, gap)
    };
    for &sf in &safeties {
        let (h, _) = pair("", sf, 0.0075);
        if sf == 0.5 {
            half_mono = h;
        }
    }
    // The explicit scheme holds the plane's component inside each sub-step.
    let mut gaps: Vec<f64> = safeties.iter().map(|&sf| pair(explicit, sf, 0.04).1).collect();
    gaps.sort_by(f64::total_cmp);
    let median = gaps[gaps.len() / 2];
    eprintln!("explicit: median gap at 0.15 s {:+.2} %", 100.0 * median);
    assert!(median.abs() < 0.0075, "explicit: the median gap at 0.15 s is {:+.2} %", 100.0 * median);
    // The fractional step's half run (its velocity blocks hold the plane's component as an
    // identity row) ends where the monolithic half run does, to its inner tolerances.
    let (half_fs, half_fs_left) =
        symmetric_collapse(true, 0.15, "scheme = \"fractional-step\"\npasses = \"iterate\"", 0.5);
    eprintln!("fractional step: half {half_fs:.7} m against {half_mono:.7}");
    // Measured: the same front to the printed digits.
    assert!(half_fs_left >= 0.0, "crossed the plane: {half_fs_left}");
    assert!((half_fs - half_mono).abs() < 1e-4 * half_mono, "fractional step half {half_fs} vs monolithic {half_mono}");
}

/// Position and velocity of the particle that starts at the origin, on the edge of two symmetry
/// planes (x = 0 and y = 0), after 0.05 s of a free block pulled away from both by a body force,
/// with `scheme` in the fluid table.
fn corner_of_two_symmetry_planes(scheme: &str) -> ([f64; 2], [f64; 2]) {
    let h = 0.01;
    let text = format!(
        r#"dim = 2
h = {h}
gravity = [2.0, 3.0]
[time]
end = 0.05
dt = 0.005
[remesh]
every = 1
[materials.oil]
density = 900.0
viscosity = 0.1
[[bodies]]
kind = "fluid"
material = "oil"
box = {{ min = [{lo}, {lo}], max = [0.055, 0.055] }}
[[fields]]
type = "fluid"
{scheme}
symmetry = [{{ point = [0.0, 0.0], normal = [1.0, 0.0] }}, {{ point = [0.0, 0.0], normal = [0.0, 1.0] }}]
"#,
        lo = -0.5 * h,
    );
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let p = &b.sim.world.particles;
    let corner = (0..p.len()).find(|&i| p.positions()[i].length() < 1e-12).expect("a particle at the origin");
    let id = p.ids()[corner];
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let p = &b.sim.world.particles;
    let i = p.ids().iter().position(|&k| k == id).expect("the corner particle is kept");
    let v = p.get(&Attr::<<D2 as Dim>::Point>::new("velocity")).unwrap()[i];
    let x = p.positions()[i];
    ([x[0], x[1]], [v[0], v[1]])
}

#[test]
fn a_particle_on_the_edge_of_two_symmetry_planes_keeps_to_both() {
    // Pulled away from both planes, the block stretches; the particle where they meet can move
    // along neither normal, so it stays at the corner. (Holding only the first plane's normal
    // let it slide up x = 0: measured y = 1.4e-2 m and 0.41 m/s after 0.05 s, monolithic.)
    for scheme in ["", "scheme = \"fractional-step\"", "scheme = \"explicit\"\nbulk_modulus = 1e5"] {
        let (x, v) = corner_of_two_symmetry_planes(scheme);
        eprintln!("{scheme:?}: corner particle at {x:?}, velocity {v:?}");
        assert!(x[0].abs() < 1e-12 && x[1].abs() < 1e-12, "{scheme:?}: left the corner: {x:?}");
        assert!(v[0].abs() < 1e-12 && v[1].abs() < 1e-12, "{scheme:?}: velocity {v:?}");
    }
}

#[test]
fn a_particle_beside_a_symmetry_plane_in_a_refined_zone_is_not_held_on_it() {
    // A free block pulled away from the plane x = 0 translates as a whole (v = g t). Its first
    // column starts 2 mm from the plane: within a quarter of the scene's h (2.5 mm) but not of
    // the refinement zone's spacing there (1.25 mm), which the remesher takes (its facets
    // there are free surface, not mirror). Taking the scene's h held that column on the plane:
    // it did not move, and held the rest back (2.71 mm instead of 2.75, measured).
    let text = r#"dim = 2
h = 0.01
gravity = [2.0, 0.0]
[time]
end = 0.05
dt = 0.005
[remesh]
every = 1
zones = [{ region = { shape = "box", min = [-0.1, -0.1], max = [0.2, 0.2] }, h = 0.005 }]
[materials.oil]
density = 900.0
viscosity = 0.1
[[bodies]]
kind = "fluid"
material = "oil"
h = 0.005
box = { min = [-0.0005, 0.0], max = [0.0295, 0.02] }
[[fields]]
type = "fluid"
symmetry = [{ point = [0.0, 0.0], normal = [1.0, 0.0] }]
"#;
    let mut b = parse(text).unwrap().build::<D2>(None).unwrap();
    let start: Vec<f64> = b.sim.world.particles.positions().iter().map(|x| x[0]).collect();
    assert!(start.iter().any(|&x| (x - 0.002).abs() < 1e-12), "a column at 2 mm");
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    let p = &b.sim.world.particles;
    assert_eq!(p.len(), start.len(), "no particle inserted or removed");
    let moved: Vec<f64> = p.positions().iter().zip(&start).map(|(x, x0)| x[0] - x0).collect();
    // Backward Euler: dt^2 g (1 + ... + 10) = 2.75 mm.
    let expected = 0.005f64.powi(2) * 2.0 * 55.0;
    let worst = moved.iter().map(|d| (d - expected).abs()).fold(0.0, f64::max);
    eprintln!(
        "moved {:.4e}..{:.4e} m, expected {expected:.4e}",
        moved.iter().cloned().fold(f64::INFINITY, f64::min),
        moved.iter().cloned().fold(0.0, f64::max)
    );
    assert!(worst < 1e-9, "the block does not translate whole: worst deviation {worst:.3e} m");
}

/// Fluid velocities and largest fluid pressure magnitude after 0.1 s of a block (0.1 x 0.05 m,
/// h = 0.01) of a viscous fluid pushed along a floor by a horizontal body force of 2 m/s^2 (no
/// gravity), with `extra` in the fluid table.
fn block_on_floor(extra: &str) -> (Vec<[f64; 3]>, f64) {
    let text = format!(
        r#"dim = 2
h = 0.01
gravity = [2.0, 0.0]
[time]
end = 0.1
dt = 0.01
[remesh]
every = 1
[materials.oil]
density = 900.0
viscosity = 1.0
[[bodies]]
kind = "fluid"
material = "oil"
box = {{ min = [0.0, 0.0], max = [0.1, 0.05] }}
[[bodies]]
kind = "wall"
box = {{ min = [-0.05, -0.02], max = [0.3, 0.0] }}
[[fields]]
type = "fluid"
{extra}
"#
    );
    fluid_velocities(&settle::<D2>(&text).sim)
}

/// The velocities of the fluid particles (a zero third component in 2D), and the largest
/// magnitude of their pressures.
fn fluid_velocities<D: Dim>(sim: &pfem::core::simulation::Simulation<D>) -> (Vec<[f64; 3]>, f64) {
    let p = &sim.world.particles;
    let v = p.get(&Attr::<D::Point>::new("velocity")).unwrap();
    let pr = p.get(&Attr::<f64>::new("pressure")).unwrap();
    let (mut out, mut largest) = (Vec::new(), 0.0f64);
    for i in (0..p.len()).filter(|&i| p.flags()[i].contains(Flags::FLUID)) {
        let mut c = [0.0; 3];
        c[..D::N].copy_from_slice(v[i].coords());
        out.push(c);
        largest = largest.max(pr[i].abs());
    }
    (out, largest)
}

#[test]
fn a_block_on_a_free_slip_floor_slides_as_a_plug() {
    // Exact solution with a free-slip floor: no shear, p = 0, v = g t everywhere (the discrete
    // equations hold it exactly: the lumped mass and PSPG terms see (v - v_n) / dt = g, and the
    // continuity sees the wall particles standing). With the default no-slip floor the viscous
    // layer holds the block back.
    let expected = 2.0 * 0.1;
    // The volume correction is off: the block's leading corner wets the floor each time it
    // passes a wall particle and its trailing corner dries it, so remeshing creates and destroys
    // a few thousandths of the block's volume in turn, and giving each back by moving the
    // particles leaves the plug exact to 6e-4 only (1.3e-4 m/s, measured).
    let plane = "volume_correction = false\nfree_slip = [{ point = [0.0, 0.0], normal = [0.0, 1.0] }]";
    let (stuck, _) = block_on_floor("");
    let slowest = stuck.iter().map(|v| v[0]).fold(f64::INFINITY, f64::min);
    // The pressure's scale: rho g times the block's length.
    let pressure_scale = 900.0 * 2.0 * 0.1;
    for scheme in ["monolithic", "fractional-step", "explicit"] {
        let bulk = if scheme == "explicit" { "bulk_modulus = 1e5\n" } else { "" };
        let (slip, pressure) = block_on_floor(&format!("scheme = \"{scheme}\"\n{bulk}{plane}"));
        let worst = slip.iter().map(|v| (v[0] - expected).abs().max(v[1].abs())).fold(0.0, f64::max);
        eprintln!("{scheme}, free slip: worst deviation {worst:.3e} m/s of {expected}, largest |p| {pressure:.3e} Pa");
        // Measured: monolithic 1.1e-16 m/s; fractional step 3.6e-9 m/s, its inner tolerances
        // (conjugate gradients to 1e-8, pressure to 1e-3), as for its tank at rest; explicit
        // (no solve) 7.8e-16 m/s. The pressure (p = 0 exactly, against rho g L = 180 Pa):
        // 3.2e-14, 6.9e-7 and 1.1e-13 Pa.
        let tolerance = if scheme == "fractional-step" { 1e-7 } else { 1e-9 };
        assert!(worst <= tolerance * expected, "{scheme}: free slip is not a plug: {worst}");
        assert!(pressure <= tolerance * pressure_scale, "{scheme}: the plug carries a pressure of {pressure} Pa");
    }
    eprintln!("no slip: slowest {slowest:.4} m/s");
    // With the no-slip floor the bottom row moves at 0.63 g t.
    assert!(slowest < 0.75 * expected, "the no-slip floor should hold the block's bottom back: {slowest}");
}

#[test]
fn a_3d_block_on_a_free_slip_floor_slides_as_a_plug() {
    // The 2D plug above in 3D: a 0.1 x 0.1 x 0.04 m block of oil (h = 0.02 m) pushed along x by
    // a body force of 2 m/s^2 over a free-slip floor (z = 0) of two wall layers, ten steps of
    // 0.01 s. Exact: v = (g t, 0, 0), p = 0; a no-slip floor holds the bottom layer back.
    let block = |extra: &str| -> (Vec<[f64; 3]>, f64) {
        let text = format!(
            r#"dim = 3
h = 0.02
gravity = [2.0, 0.0, 0.0]
[time]
end = 0.1
dt = 0.01
[remesh]
every = 1
[materials.oil]
density = 900.0
viscosity = 1.0
[[bodies]]
kind = "fluid"
material = "oil"
box = {{ min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.04] }}
[[bodies]]
kind = "wall"
box = {{ min = [-0.06, -0.04, -0.04], max = [0.3, 0.14, 0.0] }}
[[fields]]
type = "fluid"
{extra}
"#
        );
        fluid_velocities(&settle::<D3>(&text).sim)
    };
    let pressure_scale = 900.0 * 2.0 * 0.1;
    let expected = 2.0 * 0.1;
    // Volume correction off, as in 2D (the block's corners wet and dry the floor).
    let plane = "volume_correction = false\nfree_slip = [{ point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }]";
    for scheme in ["monolithic", "fractional-step", "explicit"] {
        let bulk = if scheme == "explicit" { "bulk_modulus = 1e5\n" } else { "" };
        let (slip, pressure) = block(&format!("scheme = \"{scheme}\"\n{bulk}{plane}"));
        let worst = slip.iter().map(|v| (v[0] - expected).abs().max(v[1].abs()).max(v[2].abs())).fold(0.0, f64::max);
        eprintln!(
            "3D, {scheme}, free slip: worst deviation {worst:.3e} m/s of {expected}, largest |p| {pressure:.3e} Pa, {} particles",
            slip.len()
        );
        let tolerance = if scheme == "fractional-step" { 1e-7 } else { 1e-9 };
        assert!(worst <= tolerance * expected, "{scheme}: free slip is not a plug in 3D: {worst}");
        assert!(pressure <= tolerance * pressure_scale, "{scheme}: the 3D plug carries a pressure of {pressure} Pa");
    }
    let (stuck, _) = block("");
    let slowest = stuck.iter().map(|v| v[0]).fold(f64::INFINITY, f64::min);
    eprintln!("3D, no slip: slowest {slowest:.4} m/s");
    // Measured: the bottom layer (h / 2 above the wall particles) at 0.82 g t, the plug's
    // deviations 1.4e-16 m/s (monolithic), 4.8e-9 m/s (fractional step) and 8.3e-17 m/s
    // (explicit), its largest pressures 4.4e-14, 9.8e-7 and 2.7e-13 Pa.
    assert!(slowest < 0.9 * expected, "the no-slip floor should hold the block's bottom back: {slowest}");
}

/// The free jet of `scenarios/free_jet.toml` at a fixed step `dt`: the worst height and
/// velocity of the released particles off the ballistic solution, the particles injected and
/// those that left the domain.
fn free_jet(dt: f64) -> (f64, f64, u64, u64) {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/free_jet.toml"))
        .unwrap()
        .replace("adaptive = { initial = 1e-3, min = 1e-6, max = 2e-3, safety = 0.5 }", &format!("dt = {dt}"));
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    while !b.sim.finished() {
        b.sim.step().unwrap();
    }
    // Inlet x in [0, 3 h], y in [0, 6 h], 1 m/s along x.
    let (u, g, h, exit) = (1.0, 9.81, 0.005, 0.015);
    let p = &b.sim.world.particles;
    let v = p.get(&Attr::<<D2 as Dim>::Point>::new("velocity")).unwrap();
    let (mut worst_y, mut worst_v) = (0.0f64, 0.0f64);
    for i in (0..p.len()).filter(|&i| p.flags()[i].contains(Flags::FLUID) && !p.flags()[i].contains(Flags::INLET)) {
        let x = p.positions()[i];
        let tau = (x[0] - exit) / u;
        let y0 = x[1] + 0.5 * g * tau * tau;
        // The nearest inlet row (0.5 h ... 5.5 h).
        let row = ((y0 / h - 0.5).round().clamp(0.0, 5.0) + 0.5) * h;
        worst_y = worst_y.max((y0 - row).abs());
        worst_v = worst_v.max((v[i][0] - u).abs()).max((v[i][1] + g * tau).abs());
    }
    (worst_y, worst_v, b.sim.open.injected(), b.sim.open.left_domain)
}

#[test]
fn a_free_jet_from_an_inlet_falls_on_its_ballistic_parabola() {
    // Water enters through an inlet at 1 m/s along x with no wall anywhere: a free jet has
    // zero pressure, so every particle past the exit x_e falls ballistically, u = U,
    // v = -g tau, y = y_0 - g tau^2 / 2 with tau = (x - x_e) / U and y_0 its row in the inlet;
    // particles below y = -0.5 m leave the domain. The scheme's error is backward Euler's, first
    // order in dt (it falls g t dt / 2 too far), plus the release at a step's end (within half a
    // step of the crossing).
    let coarse = free_jet(1e-3);
    let fine = free_jet(5e-4);
    eprintln!("free jet (worst height m, velocity m/s, injected, left): dt 1e-3 {coarse:?}, 5e-4 {fine:?}");
    for (injected, left) in [(coarse.2, coarse.3), (fine.2, fine.3)] {
        // 0.5 s at 1 m/s through a face of 6 h: 100 rows of 6 particles born.
        assert_eq!(injected, 600);
        assert!(left > 100, "the jet passes y = -0.5 m by 0.5 s: {left}");
    }
    // Measured: heights 3.02e-3 m (dt 1e-3) and 8.3e-4 m (5e-4): the time error. Velocities
    // 6.0e-3 and 3.0e-3 m/s (2026-12-25). When first measured they were 1.33e-2 and 0.91e-2
    // m/s: the interior rows within 7e-4 m/s, the jet's two surface rows slowed by up to 0.9 %
    // of U when they left the inlet, whose particles are held against gravity (the same with
    // zero viscosity: a pressure at the exit, where the held and the falling fluid meet, as at
    // a nozzle's lip).
    assert!(fine.0 < 0.6 * coarse.0, "the heights do not converge in dt: {coarse:?} {fine:?}");
    assert!(coarse.1 < 0.015 * 1.0 && fine.1 < 0.01 * 1.0, "velocities off the ballistic ones: {coarse:?} {fine:?}");
}

#[test]
fn a_waterfall_reaches_a_steady_state_where_as_much_leaves_as_enters() {
    // scenarios/waterfall.toml: an inlet (0.3 m/s, 4 h deep) feeds a channel floor that ends at
    // x = 0.4 m; the water falls off and leaves the domain at y = -0.3 m. After the transit
    // (the front reaches the edge at 1 s, the water falls 0.3 m in 0.25 s) the particles in the
    // system stay as many: what the inlet brings (0.3 * 4 / h = 120 per second) leaves through
    // the domain's bottom or is merged by the remesher where the falling sheet converges.
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/waterfall.toml")).unwrap();
    let mut b = parse(&text).unwrap().build::<D2>(None).unwrap();
    let fluid = |b: &pfem::core::scene::build::Built<D2>| {
        b.sim.world.particles.flags().iter().filter(|f| f.contains(Flags::FLUID)).count()
    };
    let (mut remeshed_out, mut remeshed_in) = (0, 0);
    let mut at_one = None;
    while !b.sim.finished() {
        b.sim.step().unwrap();
        if let Some(r) = &b.sim.last_remesh {
            (remeshed_out, remeshed_in) = (remeshed_out + r.removed, remeshed_in + r.inserted);
        }
        if at_one.is_none() && b.sim.world.time >= 2.0 - 1e-9 {
            at_one = Some((b.sim.open.injected(), b.sim.open.left_domain, fluid(&b)));
        }
    }
    let (in1, out1, n1) = at_one.unwrap();
    let (in2, out2, n2) = (b.sim.open.injected(), b.sim.open.left_domain, fluid(&b));
    eprintln!(
        "waterfall: at 2 s injected {in1}, left {out1}, fluid {n1}; at 3 s {in2}, {out2}, {n2}; remesher removed {remeshed_out}, inserted {remeshed_in}"
    );
    // Every particle is accounted for: the initial fill of 12, the inlet's, the remesher's.
    assert_eq!(n2 as i64, 12 + in2 as i64 - out2 as i64 - remeshed_out as i64 + remeshed_in as i64);
    assert_eq!(in2, 360, "90 rows of 4 in 3 s");
    // Measured (2026-12-25), from 2 to 3 s: 120 entered, 84 left the domain and the remesher
    // took 35 more than it added (along the floor), so 1 stayed: 1 % of the throughput, 112
    // fluid particles at 2 s. When first measured: 96 left, the remesher took 12 more than it
    // added, 11 stayed (9 %), 128 particles at 2 s and 146 at 5 s (the channel's depth still
    // adjusting).
    let entered = (in2 - in1) as f64;
    assert!(out2 - out1 > 0, "nothing left the domain");
    assert!((n2 as f64 - n1 as f64).abs() < 0.15 * entered, "not steady: {n1} fluid particles at 2 s, {n2} at 3 s");
}

#[test]
fn a_drop_leaving_the_domain_leaves_the_remeshing_volume_known_and_meshed_outflow_does_not() {
    // A tank at rest and one particle falling outside it: when the drop leaves the domain it
    // takes no volume from the mesh, so the remesh's own share stays measured and the volume
    // correction goes on; in the waterfall, meshed fluid leaves and the share is unknown.
    let text = tank(0.2, 0.1, 0.01, "").replace("end = 2.0", "end = 0.5").replace(
        "gravity = [0.0, -9.81]\n",
        "gravity = [0.0, -9.81]\ndomain = { min = [-0.05, -0.1], max = [0.3, 0.5] }\n",
    ) + "[[bodies]]\nkind = \"fluid\"\nmaterial = \"water\"\nbox = { min = [0.25, 0.05], max = [0.2601, 0.0601] }\n";
    let b = settle::<D2>(&text);
    assert_eq!(b.sim.open.left_domain, 1, "the drop falls out of the domain");
    assert_eq!(b.sim.world.unmeasured_remeshes, 0);
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/waterfall.toml"))
        .unwrap()
        .replace("end = 3.0", "end = 1.5");
    let b = settle::<D2>(&text);
    assert!(b.sim.open.left_domain > 0 && b.sim.world.unmeasured_remeshes > 0);
}

/// Runs scene `text` whole and, in another directory under `name`, stopped after `stop` steps
/// and resumed from its checkpoint: whether the two final states agree bit for bit (wall-clock
/// figures and output bookkeeping aside: the stopped run wrote one more probe row, at its stop).
fn resumes_bit_for_bit(text: &str, name: &str, stop: u64) -> bool {
    use pfem::core::output::checkpoint::{Checkpoint, scene_hash};
    use pfem::core::run::{RunOptions, Status, run_scene};
    let s = parse(text).unwrap();
    let dir = common::tmp(name);
    let (full, part) = (dir.join("full"), dir.join("part"));
    run_scene(&s, RunOptions::new(&full)).unwrap();
    let mut o = RunOptions::new(&part);
    o.max_steps = Some(stop);
    assert_eq!(run_scene(&s, o).unwrap().status, Status::StepLimit);
    let mut o = RunOptions::new(&part);
    o.resume = Some(part.join("checkpoint.bin"));
    assert_eq!(run_scene(&s, o).unwrap().status, Status::Completed);
    let state = |d: &Path| {
        let mut ck =
            Checkpoint::<D2>::decode(&std::fs::read(d.join("checkpoint.bin")).unwrap(), scene_hash(text)).unwrap();
        ck.times = Default::default();
        ck.output = Default::default();
        ck.encode(0).unwrap()
    };
    state(&full) == state(&part)
}

#[test]
fn a_resumed_dam_break_ends_where_an_uninterrupted_one_does() {
    // The fluid's own state goes into the checkpoint: the volume correction's debt, and the
    // fractional step's pressure ordering (the factorisation's rounding follows it; without it
    // the fractional step's resumed run differed).
    let scene =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/dam_break.toml")).unwrap();
    for scheme in ["monolithic", "fractional-step"] {
        let text = scene
            .replace("end = 0.6 ", "end = 0.1 ")
            .replace("[[fields]]\ntype = \"fluid\"", &format!("[[fields]]\ntype = \"fluid\"\nscheme = \"{scheme}\""));
        assert!(text.contains(scheme) && text.contains("end = 0.1"), "the scene changed: {text}");
        let name = format!("dam-break-restart-{scheme}");
        assert!(resumes_bit_for_bit(&text, &name, 40), "{scheme}: the resumed run's state differs");
    }
}

#[test]
fn a_resumed_run_with_an_inlet_and_an_outflow_ends_where_an_uninterrupted_one_does() {
    // The inlets' rows and the domain's count are part of the checkpoint.
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/free_jet.toml"))
        .unwrap()
        .replace("end = 0.5", "end = 0.4");
    assert!(resumes_bit_for_bit(&text, "inlet-restart", 150), "the resumed run's state differs");
}

#[test]
fn bad_inlets_and_domains_are_named() {
    let jet = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/free_jet.toml")).unwrap();
    let e = parse(&jet.replace("velocity = [1.0, 0.0]", "velocity = [1.0, 0.5]")).unwrap_err();
    assert!(e.contains("inlets[0].velocity") && e.contains("one axis"), "{e}");
    let e = parse(&jet.replace("material = \"water\"\nbox", "material = \"waterr\"\nbox")).unwrap_err();
    assert!(e.contains("inlets[0].material") && e.contains("water"), "{e}");
    let e = parse(&jet.replace("max = [0.015, 0.03]", "max = [0.015, 0.002]")).unwrap_err();
    assert!(e.contains("inlets[0].box") && e.contains("less than h"), "{e}");
    let e = parse(&jet.replace("max = [0.6, 0.2]", "max = [-0.1, 0.2]")).unwrap_err();
    assert!(e.contains("\"domain.max\"") && e.contains("not above"), "{e}");
    let text = jet.replace("velocity = [1.0, 0.0]", "velocity = [1.0, 0.0]\nvalues = { temperature = 300.0 }");
    let e = match parse(&text).unwrap().build::<D2>(None) {
        Err(e) => format!("{e:?}"),
        Ok(_) => panic!("an attribute no field declares was accepted"),
    };
    assert!(e.contains("inlets[0].values.temperature"), "{e}");
}

#[test]
fn a_3d_tank_rests_on_its_first_mesh_with_no_tetrahedron_climbing_a_wall() {
    // The 3D tank of the ignored test above, on its first mesh (no remesh after). Before the
    // alpha shape's climbing rule, that mesh had 81 tetrahedra holding a wall particle above
    // the water (45 with one fluid particle, shielded from the one-pass tip rule by others, 36
    // with two), whose slanted free facets cannot be in equilibrium: it moved at 1.4e-2 m/s
    // after one step (3.0e-2 of rho g H, 4.4e-2 m/s after five). Removing exactly those by
    // height gave rest to round-off, as the rule now does. Reference: p = rho g (z_s - z), v = 0.
    let text = tank_3d("[time]\nend = 0.05\ndt = 0.01", "");
    let mut b = parse(&text).unwrap().build::<D3>(None).unwrap();
    let (x, fl) = (b.sim.world.particles.positions().to_vec(), b.sim.world.particles.flags().to_vec());
    let above = |v: u32| fl[v as usize].contains(Flags::WALL) && x[v as usize][2] > 0.045 + 1e-9;
    let climbing = b.sim.world.mesh.elements.iter().filter(|s| s.as_ref().iter().any(|&v| above(v))).count();
    let (mut worst_p, mut worst_v) = (0.0f64, 0.0f64);
    while !b.sim.finished() {
        b.sim.step().unwrap();
        let (p, v) = off_hydrostatic(&b.sim, 0.05);
        (worst_p, worst_v) = (worst_p.max(p), worst_v.max(v));
    }
    eprintln!(
        "3D tank, 5 steps on the first mesh: {climbing} climbing tetrahedra, p off {worst_p:.2e} of rho g H, speed {worst_v:.2e} m/s"
    );
    // Measured: none; 3.3e-15 and 1.4e-15 m/s.
    assert_eq!(climbing, 0);
    assert!(worst_p < 1e-9 && worst_v < 1e-9, "the 3D tank does not rest: {worst_p} {worst_v}");
}
