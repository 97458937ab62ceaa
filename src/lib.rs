//! pfem: the command's library. It re-exports the core and links every built-in plugin, so
//! that their field and coupler types are registered in any binary that uses this crate
//! (typetag and inventory only see crates that are linked).

pub use pfem_core as core;

pub mod cases;
pub mod plot;
pub mod tables;

/// The built-in default scene (`pfem run` with no scene).
pub const DEFAULT_SCENE: (&str, &str) = ("scenarios/dam_break.toml", include_str!("../scenarios/dam_break.toml"));

/// Makes the calling thread the first of rayon's workers (the pool's size still follows
/// `RAYON_NUM_THREADS` or the CPU count), so that a parallel loop called from it runs its share
/// in place instead of being handed to a pool thread while this one sleeps: a wake-up and a
/// sleep per parallel call, 8 % of a fractional-step dam-break step on two threads. Call once,
/// from the thread that runs the simulation, before any parallel call. With one thread the
/// pool is this thread alone: work sent to the pool from another thread, or `rayon::spawn`,
/// would not run until this one yields to rayon (pfem does neither).
pub fn init_threads() {
    // An error means a global pool exists already: it is used as it is.
    let _ = rayon::ThreadPoolBuilder::new().use_current_thread().build_global();
}

/// Links the built-in plugins. Call once before loading scenes.
pub fn link_plugins() {
    pfem_tracer::link();
    pfem_tube::link();
    pfem_fluid::link();
    #[cfg(feature = "thermal")]
    pfem_thermal::link();
}
