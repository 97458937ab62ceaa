//! pfem: the command's library. It re-exports the core and links every built-in plugin, so
//! that their field and coupler types are registered in any binary that uses this crate
//! (typetag and inventory only see crates that are linked).

pub use pfem_core as core;

pub mod cases;
pub mod plot;
pub mod tables;

/// The built-in default scene (`pfem run` with no scene).
pub const DEFAULT_SCENE: (&str, &str) = ("scenarios/dam_break.toml", include_str!("../scenarios/dam_break.toml"));

/// Links the built-in plugins. Call once before loading scenes.
pub fn link_plugins() {
    pfem_tracer::link();
    pfem_tube::link();
    pfem_fluid::link();
    #[cfg(feature = "thermal")]
    pfem_thermal::link();
}
