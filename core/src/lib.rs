//! pfem-core: particles, simplicial meshes and PFEM remeshing in 2D and 3D.
//!
//! The geometric heart of pfem. Particles carry typed attribute columns; the [`delaunay`] module
//! tessellates them (and repairs last step's tessellation after they moved); [`alpha_shape`]
//! recovers the domain, its free surface and isolated particles; [`remesher`] runs the whole
//! PFEM remeshing step with node insertion and removal and reports what it changed.

pub mod alpha_shape;
pub mod coupling;
pub mod delaunay;
mod exact;
pub mod field;
pub mod math;
pub mod mesh;
pub mod node_graph;
pub mod open_boundaries;
pub mod output;
pub mod particles;
pub mod point_sets;
pub mod probes;
pub mod properties;
pub mod remesher;
pub mod run;
pub mod scene;
pub mod simulation;
pub mod sparse;
pub mod spatial_sort;
pub mod stream;
pub mod world;

pub use math::{D2, D3, Dim};

// Re-exported for the plugin registration macros.
#[doc(hidden)]
pub use inventory;
