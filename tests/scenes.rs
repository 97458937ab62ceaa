//! Every fluid scene of scenarios/ runs with `pfem run` and writes probes.csv with the front
//! and the volume (issue 4); here the first steps of each, through the command line.

use std::path::Path;
mod common;

#[test]
fn the_fluid_scenes_run_and_write_front_and_volume_probes() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tmp = common::tmp("scenes");
    for name in [
        "dam_break",
        "dam_break_obstacle",
        "sloshing",
        "bingham_collapse",
        "drop_into_pool",
        "free_jet",
        "waterfall",
        "dam_break_3d",
    ] {
        let scene = root.join("scenarios").join(format!("{name}.toml"));
        let out = tmp.join(name);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_pfem"))
            .args(["run", scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q", "--max-steps", "12"])
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let probes = std::fs::read_to_string(out.join("probes.csv")).unwrap();
        let header: Vec<&str> = probes.lines().next().unwrap().split(',').collect();
        assert!(header.contains(&"front") && header.contains(&"volume"), "{name}: {header:?}");
        // The values are finite numbers.
        let last: Vec<f64> = probes.lines().last().unwrap().split(',').map(|x| x.parse().unwrap()).collect();
        assert!(last.iter().all(|v| v.is_finite()), "{name}: {last:?}");
    }
}
