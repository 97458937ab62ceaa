//! The state every field works on: particles, the current mesh, time, gravity and materials.

use crate::math::{Dim, Vector};
use crate::mesh::Mesh;
use crate::particles::Particles;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A material's properties, as a scene gives them (SI units). Fields read what they need and
/// report a missing property by name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Density in kg/m^3.
    pub density: Option<f64>,
    /// Dynamic viscosity in Pa s.
    pub viscosity: Option<f64>,
    /// Bulk modulus in Pa (weakly compressible and quasi-incompressible fluids).
    pub bulk_modulus: Option<f64>,
    /// Yield stress in Pa (Bingham).
    pub yield_stress: Option<f64>,
    /// Internal friction angle in degrees (frictional viscoplastic).
    pub friction_angle: Option<f64>,
    /// Thermal conductivity in W/(m K).
    pub conductivity: Option<f64>,
    /// Specific heat capacity in J/(kg K).
    pub heat_capacity: Option<f64>,
    /// Volumetric thermal expansion coefficient in 1/K.
    pub thermal_expansion: Option<f64>,
    /// Surface tension in N/m.
    pub surface_tension: Option<f64>,
    /// Young's modulus in Pa (solids).
    pub youngs_modulus: Option<f64>,
    /// Poisson's ratio (solids).
    pub poisson_ratio: Option<f64>,
    /// Reference temperature in K.
    pub temperature: Option<f64>,
    /// A CoolProp fluid (`Water`, `Air`, ...: the committed tables, `core/tables/`): the
    /// constants this material does not give are read from its table at `temperature` (K,
    /// required) and 1 atm. Constants given anyway are kept, with a warning when they differ
    /// from the table by more than 2 %.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<String>,
}

/// Particles, mesh and global state of a simulation.
#[derive(Debug, Clone)]
pub struct World<D: Dim> {
    /// The particles.
    pub particles: Particles<D>,
    /// The mesh of the current step (after the last remesh).
    pub mesh: Mesh<D>,
    /// Simulated time in s.
    pub time: f64,
    /// Steps taken.
    pub step: u64,
    /// Gravity in m/s^2.
    pub gravity: D::Point,
    /// Materials by id (the particles' material ids index this).
    pub materials: Vec<Material>,
    /// Material names by id.
    pub material_names: Vec<String>,
    /// Initial particle spacing h in m.
    pub h: f64,
    /// Incremented whenever the mesh changes.
    pub mesh_version: u64,
    /// Domain measure created (positive) or destroyed by remeshing since the start, summed over
    /// the remeshes whose volume before is known: the particle set is that of the step before,
    /// or only particles in no element left the domain (inlets and meshed outflow change the
    /// volume for real). A field that keeps the volume of its material reads it.
    pub remeshed_volume: f64,
    /// Remeshes after the first whose share of the volume change is not known (particles
    /// entered, or particles of the mesh left, in the same step).
    pub unmeasured_remeshes: u64,
    /// Mirror (symmetry) planes the fields declared in their setup: the remesher treats the
    /// mesh boundary on them as neither free surface nor wall.
    pub mirror_planes: Vec<crate::mesh::MirrorPlane>,
    /// The remesher's refinement zones (set by the simulation before the fields' setup), for
    /// [`World::spacing_at`].
    pub zones: Vec<crate::remesher::RefinementZone>,
}

impl<D: Dim> World<D> {
    /// An empty world with spacing `h`.
    pub fn new(h: f64) -> Self {
        Self {
            particles: Particles::new(),
            mesh: Mesh::default(),
            time: 0.0,
            step: 0,
            gravity: D::Point::zero(),
            materials: Vec::new(),
            material_names: Vec::new(),
            h,
            mesh_version: 0,
            remeshed_volume: 0.0,
            unmeasured_remeshes: 0,
            mirror_planes: Vec::new(),
            zones: Vec::new(),
        }
    }

    /// The particle spacing at `x` (coordinates): `h`, or a refinement zone's smaller one.
    /// Fields take their tolerances on planes from it, as the remesher does.
    pub fn spacing_at(&self, x: &[f64]) -> f64 {
        crate::remesher::zone_spacing(&self.zones, self.h, x)
    }

    /// A material property, or a message naming the material and the property.
    pub fn property(&self, material: u16, name: &str, get: impl Fn(&Material) -> Option<f64>) -> Result<f64, String> {
        let m = self.materials.get(material as usize).ok_or_else(|| format!("no material with id {material}"))?;
        get(m).ok_or_else(|| {
            let mat = self.material_names.get(material as usize).map(String::as_str).unwrap_or("?");
            format!("material `{mat}` has no `{name}`")
        })
    }
}
