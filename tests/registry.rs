//! The binary links every built-in plugin: their types are registered, listed and documented.

use pfem::core::scene::registry::{ConfigKind, registered};

#[test]
fn every_built_in_type_is_registered() {
    pfem::link_plugins();
    let names: Vec<(ConfigKind, &str)> = registered().iter().map(|t| (t.kind, t.name)).collect();
    // Update this list when a plugin is added: it is the contract of what `pfem` links.
    let expected = [
        (ConfigKind::Field, "drift"),
        (ConfigKind::Field, "fluid"),
        #[cfg(feature = "thermal")]
        (ConfigKind::Field, "thermal"),
        (ConfigKind::Field, "tracer"),
        (ConfigKind::Field, "tube-flow"),
        (ConfigKind::Field, "tube-wall"),
        (ConfigKind::Coupler, "buoyancy"),
        (ConfigKind::Coupler, "density"),
        (ConfigKind::Coupler, "iterated"),
        (ConfigKind::Coupler, "scale"),
        (ConfigKind::Coupler, "viscosity"),
    ];
    assert_eq!(names, expected, "registered types");
    for t in registered() {
        let schema = (t.schema)();
        assert!(schema.as_object().is_some_and(|o| o.contains_key("properties")), "{} has a schema with keys", t.name);
        assert!(!t.summary.is_empty());
    }
}

#[test]
#[cfg(feature = "thermal")] // the committed reference documents every default plugin
fn docs_scene_reference_is_fresh() {
    pfem::link_plugins();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/scene-reference.md");
    let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        on_disk == pfem::core::scene::docs::reference_markdown(),
        "docs/scene-reference.md is stale: run `cargo xtask scene-docs`"
    );
}
