//! The free-surface fluid of pfem: updated-Lagrangian Navier-Stokes on the PFEM mesh with
//! linear simplices for velocity and pressure (seed section 3).
//!
//! - [`config`]: the scene table (`[[fields]] type = "fluid"`).
//! - [`element`]: the stabilised P1/P1 element (PSPG, lumped mass).
//! - [`monolithic`]: the unknowns, the element buffers, the coupled system and its sparse LU.
//! - [`fractional`]: the velocity-pressure splitting (conjugate gradients and a pressure
//!   Cholesky) of the same system.
//! - [`explicit`]: the weakly compressible explicit scheme.
//! - [`rheology`]: apparent viscosities (Newtonian, Bingham-Papanastasiou, frictional, mu(I)).
//! - [`field`]: the runtime field: nonlinear iterations on the geometry, step halving on
//!   failure, free flight of isolated particles, volume bookkeeping.

// Index loops mirror the formulas (components i, j, nodes a, b) in the element kernels.
#![allow(clippy::needless_range_loop)]

pub mod config;
pub mod element;
pub mod explicit;
pub mod field;
pub mod fractional;
pub mod monolithic;
pub mod rheology;
pub mod volume;

pub use config::FluidConfig;
pub use field::Fluid;

use pfem_core::field::Field;
use pfem_core::math::Dim;
use pfem_core::scene::{BuildCtx, ConfigError, FieldSpec};

impl FieldSpec for FluidConfig {
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        self.check(ctx)
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        Ok(Box::new(Fluid::<D>::new(name, self.clone())))
    }
}

pfem_core::register_field!(
    FluidConfig,
    "fluid",
    "free-surface Lagrangian Navier-Stokes (P1/P1, PSPG), Newtonian and viscoplastic"
);

/// Makes sure this crate is linked into a binary (its registration lives in it).
pub fn link() {}
