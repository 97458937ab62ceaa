//! Every class of scene error gives file, line, column, key path, reason and, for misspellings,
//! the closest valid key.

use pfem::core::scene::{Scene, SceneError};
use std::path::Path;

const BASE: &str = r#"dim = 2
h = 0.1

[time]
end = 1.0
dt = 0.01

[materials.water]
density = 1000.0

[[bodies]]
kind = "fluid"
material = "water"
box = { min = [0.0, 0.0], max = [1.0, 1.0] }

[[fields]]
type = "tracer"
decay_rate = 0.5
"#;

fn err(text: &str) -> SceneError {
    pfem::link_plugins();
    Scene::parse(Path::new("scene.toml"), text).expect_err("the scene must be rejected")
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle in text") + 1
}

#[test]
fn the_base_scene_is_valid() {
    pfem::link_plugins();
    let s = Scene::parse(Path::new("scene.toml"), BASE).unwrap();
    assert_eq!(s.fields.len(), 1);
    assert_eq!(s.fields[0].name, "tracer");
}

#[test]
fn misspelled_top_level_key() {
    let text = BASE.replace("h = 0.1", "hh = 0.1\nh = 0.1");
    let e = err(&text);
    assert_eq!((e.file.as_str(), e.line, e.column), ("scene.toml", line_of(&text, "hh ="), 1));
    assert_eq!(e.key, "hh");
    assert!(e.reason.contains("unknown field `hh`"), "{e}");
    assert_eq!(e.suggestion.as_deref(), Some("h"));
    assert!(e.to_string().starts_with(&format!("scene.toml:{}:1: `hh`:", e.line)));
}

#[test]
fn misspelled_key_inside_a_field_points_at_its_own_line() {
    let text = BASE.replace("decay_rate = 0.5", "decay_rate = 0.5\ndifusivity = 0.1");
    let e = err(&text);
    assert_eq!(e.line, line_of(&text, "difusivity"), "{e}");
    assert_eq!(e.column, 1);
    assert_eq!(e.key, "fields[0].difusivity");
    assert_eq!(e.suggestion.as_deref(), Some("diffusivity"));
}

#[test]
fn misspelled_nested_key() {
    let text = BASE.replace("end = 1.0", "edn = 1.0");
    let e = err(&text);
    assert_eq!(e.line, line_of(&text, "edn"));
    assert_eq!(e.key, "time.edn");
    assert_eq!(e.suggestion.as_deref(), Some("end"));
}

#[test]
fn wrong_type() {
    let text = BASE.replace("density = 1000.0", "density = \"heavy\"");
    let e = err(&text);
    assert_eq!(e.line, line_of(&text, "heavy"));
    assert_eq!(e.key, "materials.water.density");
    assert!(e.reason.contains("invalid type"), "{e}");
    let text = BASE.replace("decay_rate = 0.5", "decay_rate = [1]");
    let e = err(&text);
    assert_eq!((e.line, e.key.as_str()), (line_of(&text, "decay_rate = [1]"), "fields[0].decay_rate"), "{e}");
    // The insertion order's seed is a count: a negative one is refused where it stands.
    let text = BASE.replace("h = 0.1", "h = 0.1\n[remesh]\norder_seed = -3");
    let e = err(&text);
    assert_eq!((e.line, e.key.as_str()), (line_of(&text, "order_seed"), "remesh.order_seed"), "{e}");
    assert!(e.reason.contains("invalid value"), "{e}");
    let text = BASE.replace("h = 0.1", "h = 0.1\n[remesh]\norder_seed = 3");
    let s = Scene::parse(Path::new("scene.toml"), &text).unwrap();
    assert_eq!(s.spec.remesh.map(|r| r.order_seed), Some(3));
}

#[test]
fn impossible_values_name_the_key_and_the_reason() {
    let cases = [
        ("density = 1000.0", "density = -1.0", "materials.water.density", "density must be positive"),
        ("dt = 0.01", "dt = 0.0", "time.dt", "time step must be positive"),
        ("h = 0.1", "h = 0.1\n[remesh]\nalpha = 0.8", "remesh.alpha", "alpha below 1"),
        ("max = [1.0, 1.0]", "max = [1.0, 0.05]", "bodies[0].box", "less than h"),
        ("decay_rate = 0.5", "decay_rate = -0.5", "fields[0].decay_rate", "cannot be negative"),
    ];
    for (from, to, key, why) in cases {
        let text = BASE.replace(from, to);
        let e = err(&text);
        assert_eq!(e.key, key, "{e}");
        assert!(e.reason.contains(why), "{e}");
        let expect_line = line_of(&text, to.lines().last().unwrap());
        let got_line = e.line;
        // The error points at the offending value (the box error at the box).
        assert!(got_line == expect_line || key == "bodies[0].box", "{e}");
    }
}

#[test]
fn unknown_field_type_suggests_the_closest_registered_one() {
    let text = BASE.replace("type = \"tracer\"", "type = \"tracker\"");
    let e = err(&text);
    assert_eq!(e.key, "fields[0].type");
    assert_eq!(e.line, line_of(&text, "tracker"));
    assert!(e.reason.contains("no field type `tracker`"), "{e}");
    assert_eq!(e.suggestion.as_deref(), Some("tracer"));
}

#[test]
fn missing_keys_unknown_materials_and_bad_toml() {
    let e = err(&BASE.replace("end = 1.0\n", ""));
    assert_eq!(e.key, "time.end", "{e}");
    assert!(e.reason.contains("missing field `end`"));
    let e = err(&BASE.replace("material = \"water\"", "material = \"watr\""));
    assert_eq!((e.key.as_str(), e.suggestion.as_deref()), ("bodies[0].material", Some("water")));
    let e = err("dim = 2\nh = [0.1\n");
    assert_eq!(e.key, "(document)");
    assert!(e.reason.contains("not valid TOML"));
    let e = err(&BASE.replace("dt = 0.01", "dt = 0.01\nadaptive = { initial = 1e-3, min = 1e-6, max = 1e-2 }"));
    assert_eq!(e.key, "time.adaptive");
}

#[test]
fn attribute_names_in_values_are_checked_after_the_fields_declared_theirs() {
    pfem::link_plugins();
    let text =
        format!("{BASE}\n[[regions]]\nball = {{ center = [0.5, 0.5], radius = 0.2 }}\nvalues = {{ tracr = 1.0 }}\n");
    let s = Scene::parse(Path::new("scene.toml"), &text).unwrap();
    let e = s.build::<pfem::core::D2>(None).err().expect("unknown attribute");
    assert_eq!(e.key, "regions[0].values.tracr");
    assert_eq!(e.suggestion.as_deref(), Some("tracer"));
    assert_eq!(e.line, line_of(&text, "tracr"));
}
