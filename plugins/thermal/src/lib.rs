//! Heat in pfem: conduction on the PFEM mesh, carried by the particles (no convective term, so
//! a hot blob keeps its peak where an Eulerian scheme smears it), and the couplers that tie the
//! temperature to the fluid.
//!
//! - [`config`]: the field's scene table (`[[fields]] type = "thermal"`): theta scheme,
//!   constant or CoolProp-table properties, fixed temperature, flux, convection and radiation
//!   on walls or on the free surface (re-selected at every remesh), volumetric sources.
//! - [`field`]: assembly (lumped capacity, P1 conduction, lumped boundary terms), Newton on the
//!   radiation, Picard on the properties, sparse Cholesky, heat flow of the fixed temperatures.
//! - [`couplers`]: Boussinesq buoyancy (a body force the fluid reads), mu(T) and rho(T) (a
//!   viscosity and a density the fluid reads), as transfers.

// Index loops mirror the formulas (nodes a, b; unknowns u) in the assembly.
#![allow(clippy::needless_range_loop)]

pub mod config;
pub mod couplers;
pub mod field;

pub use config::ThermalConfig;
pub use field::Thermal;

use pfem_core::field::Field;
use pfem_core::math::Dim;
use pfem_core::scene::{BuildCtx, ConfigError, FieldSpec};

impl FieldSpec for ThermalConfig {
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        self.check(ctx)
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        Ok(Box::new(Thermal::<D>::new(name, self.clone()).map_err(|e| ConfigError::new("boundary", e))?))
    }
}

pfem_core::register_field!(
    ThermalConfig,
    "thermal",
    "heat conduction carried by the particles (theta scheme; temperature, flux, convection, radiation)"
);

/// Makes sure this crate is linked into a binary (its registrations live in it).
pub fn link() {}
