//! The 1D flexible tube (../shared/reference/09_partitioned_fsi_iqn_ils_tube.md): the standard
//! test of partitioned fluid-structure coupling (Degroote et al. 2008, 2009; preCICE's
//! elastic-tube-1d; CoCoNuT's tube), written as two fields that exchange the cross-section
//! `tube_area` and the pressure `tube_pressure` through particle attributes, one particle per
//! cell. The cycle flow -> wall -> flow is closed by the core's `iterated` coupler, so the same
//! constant, Aitken and IQN-ILS accelerators that serve every coupling are measured here.
//!
//! - `tube-flow`: 1D incompressible inviscid flow, `dA/dt + d(A v)/dz = 0` and
//!   `d(A v)/dt + d(A v^2)/dz + (A / rho) dp/dz = 0` (the reference's form, with
//!   `(1/rho)(d(A p)/dz - p dA/dz) = (A/rho) dp/dz`), on a staggered grid (pressures in cells,
//!   velocities on faces: no pressure stabilisation needed), first-order upwind convection,
//!   backward Euler, solved by Newton's method for the given area.
//! - `tube-wall`: the area from the pressure, either the Moens-Korteweg ring law (no inertia,
//!   each ring independent) or a wall with radial inertia, bending and tension, clamped at both
//!   ends (backward Euler).

mod banded;
mod flow;
mod wall;

pub use flow::TubeFlowConfig;
pub use wall::TubeWallConfig;

use pfem_core::field::FieldError;
use pfem_core::math::Dim;
use pfem_core::particles::{Attr, Flags};
use pfem_core::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Attribute: cross-section of each cell in m^2.
pub const AREA: Attr<f64> = Attr::new("tube_area");
/// Attribute: pressure of each cell in Pa.
pub const PRESSURE: Attr<f64> = Attr::new("tube_pressure");

/// The tube's discretisation; give the same in both fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TubeGeometry {
    /// Length in m.
    pub length: f64,
    /// Number of cells.
    pub cells: usize,
    /// Radius at rest in m.
    pub radius: f64,
}

impl TubeGeometry {
    fn validate(&self) -> Result<(), pfem_core::scene::ConfigError> {
        use pfem_core::scene::ConfigError;
        if !(self.length.is_finite() && self.length > 0.0) {
            return Err(ConfigError::new("geometry.length", format!("{}: must be positive", self.length)));
        }
        if self.cells < 2 {
            return Err(ConfigError::new("geometry.cells", format!("{}: at least 2 cells", self.cells)));
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(ConfigError::new("geometry.radius", format!("{}: must be positive", self.radius)));
        }
        Ok(())
    }

    fn area0(&self) -> f64 {
        std::f64::consts::PI * self.radius * self.radius
    }

    fn dz(&self) -> f64 {
        self.length / self.cells as f64
    }

    /// Creates the tube's particles (one per cell along x) unless a field already did, and
    /// registers the two attributes.
    fn setup<D: Dim>(&self, field: &str, world: &mut World<D>) -> Result<(), FieldError> {
        let err = |reason: String| FieldError::Setup { field: field.to_string(), reason };
        let n = world.particles.len();
        if n == 0 {
            for i in 0..self.cells {
                let mut c = [0.0; 3];
                c[0] = (i as f64 + 0.5) * self.dz();
                world.particles.add(D::point(&c[..D::N]), Flags::FLUID, 0);
            }
        } else if n != self.cells {
            return Err(err(format!(
                "the world has {n} particles but the tube has {} cells: the tube fields need a scene without bodies and the same `geometry`",
                self.cells
            )));
        }
        world.particles.register(&AREA).map_err(|e| err(e.to_string()))?;
        world.particles.register(&PRESSURE).map_err(|e| err(e.to_string()))?;
        let a0 = self.area0();
        let area = world.particles.get_mut(&AREA).expect("registered");
        if area.iter().all(|&a| a == 0.0) {
            area.iter_mut().for_each(|a| *a = a0);
        }
        Ok(())
    }
}

pfem_core::register_field!(
    TubeFlowConfig,
    "tube-flow",
    "1D incompressible flow in a flexible tube (coupling benchmark)"
);
pfem_core::register_field!(
    TubeWallConfig,
    "tube-wall",
    "wall of the 1D flexible tube: ring law or inertial wall (coupling benchmark)"
);

/// Makes sure this crate is linked into a binary (its registrations live in it).
pub fn link() {}
