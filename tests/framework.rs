//! The frame around the physics: transfer couplers in the schedule, particles moved by a field
//! and remeshed (repair in the loop, quality-triggered remeshing), gmsh bodies, adaptive steps
//! and clean interrupts.

use pfem::core::D2;
use pfem::core::particles::Attr;
use pfem::core::run::{RunOptions, Status, run_scene};
use pfem::core::scene::Scene;
mod common;

use common::tmp;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

fn parse(text: &str) -> Scene {
    pfem::link_plugins();
    Scene::parse(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/scene.toml"), text).unwrap()
}

const BLOCK: &str = r#"dim = 2
h = 0.05
[time]
end = 0.2
dt = 0.01
[materials.m]
density = 2.0
[[bodies]]
kind = "fluid"
material = "m"
box = { min = [0.0, 0.0], max = [1.0, 0.5] }
"#;

#[test]
fn a_transfer_coupler_runs_between_its_writer_and_its_reader() {
    // b = 3 a + 1 from the tracer a, then c decays from its initial value; declared out of
    // order on purpose: the schedule follows the data.
    let text = format!(
        "{BLOCK}[[couplers]]\ntype = \"scale\"\nname = \"link\"\nfrom = \"a\"\nto = \"b\"\nscale = 3.0\noffset = 1.0\n\
         [[fields]]\ntype = \"tracer\"\nname = \"a\"\nattribute = \"a\"\ndecay_rate = 1.0\ninitial = 2.0\n"
    );
    let s = parse(&text);
    let sched = s.schedule::<D2>(None).unwrap().to_text();
    let (ia, il) = (sched.find("field `a`").unwrap(), sched.find("coupler `link`").unwrap());
    assert!(ia < il, "{sched}");
    let mut b = s.build::<D2>(None).unwrap();
    b.sim.step().unwrap();
    let a = b.sim.world.particles.get(&Attr::<f64>::new("a")).unwrap()[0];
    let bb = b.sim.world.particles.get(&Attr::<f64>::new("b")).unwrap()[0];
    assert!((a - 2.0 * (-0.01f64).exp()).abs() < 1e-14);
    assert_eq!(bb, 3.0 * a + 1.0, "the transfer saw this step's a");
}

#[test]
fn moving_particles_are_remeshed_every_step_by_repair() {
    let text =
        format!("{BLOCK}[remesh]\nevery = 1\n[[fields]]\ntype = \"drift\"\nvelocity = [0.1, 0.0]\nshear_rate = 0.5\n");
    let s = parse(&text);
    let mut b = s.build::<D2>(None).unwrap();
    let v0 = b.sim.volume();
    for _ in 0..20 {
        b.sim.step().unwrap();
        let r = b.sim.last_remesh.as_ref().unwrap();
        assert!(r.repair.is_some(), "the tessellation is repaired, not rebuilt");
        // Shear preserves area: the mesh of the sheared block keeps it up to the alpha shape.
        assert!((r.volume_after - v0).abs() < 0.02 * v0, "{} vs {v0}", r.volume_after);
    }
    assert_eq!(b.sim.remeshes, 21);
    let tess = b.sim.remesher.tessellation().unwrap();
    tess.validate(b.sim.world.particles.positions()).unwrap();
}

#[test]
fn remeshing_can_wait_for_the_quality_to_drop() {
    let text =
        format!("{BLOCK}[remesh]\nevery = 1000\nmin_quality = 0.5\n[[fields]]\ntype = \"drift\"\nshear_rate = 4.0\n");
    let s = parse(&text);
    let mut b = s.build::<D2>(None).unwrap();
    let q0 = b.sim.world.mesh.quality_range(b.sim.world.particles.positions()).0;
    assert!(q0 > 0.5);
    for _ in 0..20 {
        b.sim.step().unwrap();
    }
    // Shearing distorts the mesh; remeshing happened only when quality fell below 0.5.
    assert!(b.sim.remeshes > 1 && b.sim.remeshes < 21, "{} remeshes", b.sim.remeshes);
    assert!(b.sim.world.mesh.quality_range(b.sim.world.particles.positions()).0 > 0.0);
}

#[test]
fn remeshing_on_quality_in_3d_waits_for_elements_that_degrade() {
    // A 3D Delaunay mesh of a disordered cloud always has slivers, so the worst element alone
    // called for a remesh at every step, even of a block that only translates (measured: 10
    // remeshes in 10 steps). Only elements that lose quality count now.
    let block = |drift: &str| {
        format!(
            "dim = 3\nh = 0.1\n[time]\nend = 0.1\ndt = 0.01\n[materials.m]\ndensity = 2.0\n[[bodies]]\nkind = \"fluid\"\n\
             material = \"m\"\nbox = {{ min = [0.0, 0.0, 0.0], max = [1.0, 0.5, 0.5] }}\n[remesh]\nevery = 1000\n\
             min_quality = 0.3\n[[fields]]\ntype = \"drift\"\n{drift}\n"
        )
    };
    let remeshes = |drift: &str| {
        let mut b = parse(&block(drift)).build::<pfem::core::D3>(None).unwrap();
        // Disorder the lattice by up to 0.1 h per axis (a fixed sequence) and mesh it again.
        let mut rng = pfem::core::point_sets::SplitMix::new(12345);
        for x in b.sim.world.particles.positions_mut() {
            for k in 0..3 {
                x[k] += 0.01 * rng.symmetric();
            }
        }
        b.sim.remesh().unwrap();
        let q0 = b.sim.world.mesh.quality_range(b.sim.world.particles.positions()).0;
        let before = b.sim.remeshes;
        for _ in 0..10 {
            b.sim.step().unwrap();
        }
        (q0, b.sim.remeshes - before)
    };
    let (q0, translated) = remeshes("velocity = [0.1, 0.0, 0.0]");
    assert!(q0 < 0.3, "the disordered mesh has elements below the threshold (worst {q0})");
    assert_eq!(translated, 0, "a translated mesh keeps its shape: no remesh");
    let (_, sheared) = remeshes("shear_rate = 4.0");
    assert!(sheared > 0 && sheared < 10, "shear distorts the mesh: {sheared} remeshes in 10 steps");
}

#[test]
fn a_body_from_a_gmsh_file() {
    let text =
        BLOCK.replace("box = { min = [0.0, 0.0], max = [1.0, 0.5] }", "mesh = { file = \"square.msh\", physical = 7 }");
    let s = parse(&text);
    let b = s.build::<D2>(None).unwrap();
    // The pentagon (0,0) (1,0) (1,0.5) (0.5,1) (0,1): area 0.875, filled at h = 0.05.
    let n = b.sim.world.particles.len() as f64;
    assert!((n * 0.05 * 0.05 - 0.875).abs() < 0.03, "{n} particles");
    let missing = BLOCK.replace("box = { min = [0.0, 0.0], max = [1.0, 0.5] }", "mesh = { file = \"nope.msh\" }");
    let e = parse(&missing).build::<D2>(None).err().unwrap();
    assert_eq!(e.key, "bodies[0].mesh.file");
    assert!(e.reason.contains("cannot read"));
}

#[test]
fn the_adaptive_step_follows_the_fields_and_lands_on_the_end() {
    let text = format!("{BLOCK}[[fields]]\ntype = \"tracer\"\ndecay_rate = 0.0\ndiffusivity = 0.05\n")
        .replace("dt = 0.01", "adaptive = { initial = 1e-4, min = 1e-8, max = 1.0, safety = 0.5 }");
    let s = parse(&text);
    let mut b = s.build::<D2>(None).unwrap();
    let limit = b.sim.fields[0].stable_dt(&b.sim.world).unwrap();
    while !b.sim.finished() {
        let dt = b.sim.next_dt().unwrap();
        assert!(dt <= 0.5 * limit * (1.0 + 1e-12) || b.sim.world.time + dt >= 0.2 - 1e-12, "dt {dt} vs stable {limit}");
        b.sim.step().unwrap();
    }
    assert_eq!(b.sim.world.time, 0.2);
    // Growth from the small initial step is limited to 1.2 per step.
    assert!(b.sim.world.step > 10);
}

#[test]
fn steps_land_on_output_times_in_equal_steps() {
    // A fixed step of 0.03 s with outputs every 0.1 s: four equal steps of 0.025 s per interval,
    // not three of 0.03 and a sliver of 0.01 (the PSPG time scale follows the step, and a
    // sliver spiked the dam break's pressure in the frames it wrote). A step that divides the
    // interval stays exactly as given.
    let steps = |dt: &str| {
        let text = format!("{BLOCK}[[fields]]\ntype = \"tracer\"\ndecay_rate = 1.0\n").replace("dt = 0.01", dt);
        let mut b = parse(&text).build::<D2>(None).unwrap();
        let mut dts = Vec::new();
        let mut next = 0.1;
        while !b.sim.finished() {
            b.sim.stop_at = Some(next);
            b.sim.step().unwrap();
            dts.push(b.sim.last_dt);
            if (b.sim.world.time - next).abs() < 1e-12 {
                next += 0.1;
            }
        }
        (dts, b.sim.world.time)
    };
    let (dts, end) = steps("dt = 0.03");
    assert_eq!(dts.len(), 8, "{dts:?}");
    assert!(dts.iter().all(|&d| (d - 0.025).abs() < 1e-15), "{dts:?}");
    assert!((end - 0.2).abs() < 1e-15);
    let (dts, _) = steps("dt = 0.025");
    assert_eq!(dts.len(), 8);
    // Exactly, but for the steps that land (the distance left, with the time's round-off).
    assert!(dts.iter().enumerate().all(|(k, &d)| d == 0.025 || (k % 4 == 3 && (d - 0.025).abs() < 1e-15)), "{dts:?}");
}

#[test]
fn an_interrupted_run_stops_cleanly_with_a_checkpoint() {
    let dir = tmp("stop");
    let text = format!("{BLOCK}[[fields]]\ntype = \"tracer\"\ndecay_rate = 1.0\n");
    let s = parse(&text);
    let mut o = RunOptions::new(&dir);
    o.stop = Arc::new(AtomicBool::new(true));
    let r = run_scene(&s, o).unwrap();
    assert_eq!(r.status, Status::Interrupted);
    assert!(dir.join("checkpoint.bin").exists() && dir.join("summary.json").exists());
    let sm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sm["status"], "interrupted");
    let mut o = RunOptions::new(&dir);
    o.resume = Some(dir.join("checkpoint.bin"));
    assert_eq!(run_scene(&s, o).unwrap().status, Status::Completed);
}

#[test]
fn a_diverging_run_keeps_its_last_good_checkpoint_and_says_where() {
    // The tube with a far too flexible wall diverges in its first steps.
    pfem::link_plugins();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/tube.toml");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("youngs_modulus = 10000.0", "youngs_modulus = 1000.0")
        .replace("[output]\nvtu = false", "[output]\nvtu = false\ncheckpoint_every = 0.001");
    let s = Scene::parse(&file, &text).unwrap();
    let dir = tmp("diverge");
    let r = run_scene(&s, RunOptions::new(&dir)).unwrap();
    let Status::Diverged(msg) = &r.status else { panic!("{:?}", r.status) };
    assert!(msg.contains("step") && msg.contains("wall"), "{msg}");
    let sm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sm["status"], "diverged");
    assert!(sm["message"].as_str().unwrap().contains("ring law"));
    // The last good checkpoint is there, from before the divergence.
    let ck = pfem::core::output::checkpoint::Checkpoint::<D2>::decode(
        &std::fs::read(dir.join("checkpoint.bin")).unwrap(),
        pfem::core::output::checkpoint::scene_hash(&text),
    )
    .unwrap();
    assert!(ck.step <= sm["steps"].as_u64().unwrap());
}

#[test]
fn probes_front_mass_and_kinetic_energy() {
    // A block and a detached drop: the front is the block's, not the drop's.
    let text = format!(
        "{BLOCK}[[bodies]]\nkind = \"fluid\"\nmaterial = \"m\"\nball = {{ center = [2.0, 0.25], radius = 0.1 }}\nvelocity = [0.0, 0.0]\n\
         [[regions]]\nbox = {{ min = [-1.0, -1.0], max = [1.5, 1.0] }}\nvelocity = [2.0, 0.0]\n\
         [[probes]]\nname = \"front\"\nkind = \"front\"\naxis = \"x\"\n[[probes]]\nname = \"mass\"\nkind = \"mass\"\n\
         [[probes]]\nname = \"ke\"\nkind = \"kinetic-energy\"\n[[probes]]\nname = \"n\"\nkind = \"count\"\n"
    );
    let s = parse(&text);
    let b = s.build::<D2>(None).unwrap();
    let v = |k: usize| b.probes[k].value(&b.sim);
    // Cell-centred fill: the block's last column of particles is at x = 1 - h/2.
    assert!((v(0) - 0.975).abs() < 1e-12, "front {}", v(0));
    let area = b.sim.volume();
    assert!((v(1) - 2.0 * area).abs() < 1e-12, "mass = rho * area");
    // Only the block moves (2 m/s): KE = 1/2 m v^2 over the lumped masses of the block's
    // particles; the drop's mass is its own.
    assert!(v(2) > 0.0 && v(2) < 0.5 * 2.0 * area * 4.0);
    assert_eq!(v(3) as usize, b.sim.world.particles.len());
}

#[test]
fn a_figure_probe_records_a_field_figure_and_refuses_what_it_cannot_read() {
    // The tracer takes its initial integral at the first step: the column is NaN before, then
    // the figure summary.json reports.
    let tracer = "[[fields]]\ntype = \"tracer\"\nname = \"a\"\nattribute = \"a\"\ndecay_rate = 0.0\ninitial = 2.0\n";
    let probe = "[[probes]]\nname = \"i0\"\nkind = \"figure\"\nfigure = \"a.initial_integral\"\n";
    let mut b = parse(&format!("{BLOCK}{tracer}{probe}")).build::<D2>(None).unwrap();
    assert!(b.probes[0].value(&b.sim).is_nan());
    b.sim.step().unwrap();
    let figure = b.sim.fields[0].figures()["initial_integral"];
    assert!((figure - 2.0 * b.sim.volume()).abs() < 1e-12 && b.probes[0].value(&b.sim) == figure, "{figure}");
    // A figure no field reports, named with the key, the line and the figures there are.
    let e = parse(&format!("{BLOCK}{tracer}{}", probe.replace("initial_integral", "integral")))
        .build::<D2>(None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("probes[0].figure") && e.contains("a.initial_integral") && e.contains(":21:"), "{e}");
    // Keys of other probe kinds on a figure probe, and a figure on another kind.
    let file = Path::new("scene.toml");
    let err = |text: String| Scene::parse(file, &text).err().unwrap().to_string();
    pfem::link_plugins();
    let e = err(format!("{BLOCK}{tracer}{probe}attribute = \"a\"\n"));
    assert!(e.contains("probes[0].attribute") && e.contains("figure only"), "{e}");
    let e = err(format!("{BLOCK}{tracer}{}", probe.replace("kind = \"figure\"", "kind = \"volume\"")));
    assert!(e.contains("probes[0].figure") && e.contains("not a `volume` probe"), "{e}");
    // Figure names split at the field's name, so a field name cannot hold a dot.
    let e = err(format!("{BLOCK}{}", tracer.replace("name = \"a\"", "name = \"a.b\"")));
    assert!(e.contains("fields[0].name") && e.contains("without dots"), "{e}");
}
