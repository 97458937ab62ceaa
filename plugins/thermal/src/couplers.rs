//! Thermo-fluid couplers: transfers from the temperature to what the fluid reads.
//!
//! - `buoyancy` (Boussinesq): the body force per unit mass `-beta (T - T_ref) g` on the fluid
//!   particles, a vector attribute the fluid adds to gravity (`body_force_attribute`). The
//!   density stays constant elsewhere in the momentum equation (the Boussinesq approximation).
//! - `viscosity`: mu(T), Arrhenius `mu_ref exp(E/R (1/T - 1/T_ref))` or the CoolProp table of
//!   the particle's material, a scalar attribute the fluid reads (`viscosity_attribute`).
//! - `density`: rho(T), linear or from the table, a scalar attribute the fluid reads
//!   (`density_attribute`) for the fluid's weight and inertia.

use pfem_core::field::{Access, Coupler, CouplingKind, FieldError, StepCtx};
use pfem_core::math::{Dim, Vector};
use pfem_core::particles::{Attr, AttrValue, Flags};
use pfem_core::properties::PropertyTable;
use pfem_core::scene::{BuildCtx, ConfigError, CouplerSpec};
use pfem_core::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Gas constant in J/(mol K).
pub const GAS_CONSTANT: f64 = 8.314462618;

fn temperature() -> String {
    "temperature".into()
}
fn buoyancy_attr() -> String {
    "buoyancy".into()
}
fn viscosity_attr() -> String {
    "viscosity".into()
}

fn setup_err(name: &str, reason: impl Into<String>) -> FieldError {
    FieldError::Setup { field: name.to_string(), reason: reason.into() }
}

/// What the three transfers declare: they read `temperature` and write `attribute`.
fn access_from_temperature<T: AttrValue>(temperature: &str, attribute: &str) -> Access {
    Access::new([Attr::<f64>::named(temperature.to_string()).id()], [Attr::<T>::named(attribute.to_string()).id()])
}

/// Registers the column a transfer writes.
fn register<D: Dim, T: AttrValue>(name: &str, world: &mut World<D>, attribute: &str) -> Result<(), FieldError> {
    world.particles.register(&Attr::<T>::named(attribute.to_string())).map_err(|e| setup_err(name, e.to_string()))
}

/// A setup error naming the first material of a fluid particle for which `has` is false.
fn require_for_fluid<D: Dim>(
    name: &str,
    world: &World<D>,
    has: impl Fn(usize) -> bool,
    why: impl Fn(&str) -> String,
) -> Result<(), FieldError> {
    let p = &world.particles;
    match (0..p.len()).find(|&i| p.flags()[i].contains(Flags::FLUID) && !has(p.materials()[i] as usize)) {
        Some(i) => {
            let material = world.material_names.get(p.materials()[i] as usize).cloned().unwrap_or_default();
            Err(setup_err(name, why(&material)))
        }
        None => Ok(()),
    }
}

/// Writes `attribute` from `temperature`: `value(flags, material, T)` is the new value of a
/// particle (`None`: it keeps its value); an error names the particle and stops the run.
fn transfer_from_temperature<D: Dim, T: AttrValue>(
    name: &str,
    ctx: &StepCtx,
    world: &mut World<D>,
    (temperature, attribute): (&str, &str),
    value: impl Fn(Flags, u16, f64) -> Result<Option<T>, String>,
) -> Result<(), FieldError> {
    let (flags, mats) = (world.particles.flags().to_vec(), world.particles.materials().to_vec());
    let (out, t) = world
        .particles
        .get_pair_mut(&Attr::<T>::named(attribute.to_string()), &Attr::<f64>::named(temperature.to_string()))
        .map_err(|e| setup_err(name, e.to_string()))?;
    for (i, x) in out.iter_mut().enumerate() {
        let v = value(flags[i], mats[i], t[i]).map_err(|reason| FieldError::Diverged {
            field: name.to_string(),
            step: ctx.step,
            time: ctx.time,
            reason: format!("particle {i}: {reason}"),
        })?;
        if let Some(v) = v {
            *x = v;
        }
    }
    Ok(())
}

/// Boussinesq buoyancy: writes `-beta (T - T_ref) g` (m/s^2) on the fluid particles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BuoyancyConfig {
    /// Temperature attribute read (K).
    #[serde(default = "temperature")]
    pub temperature: String,
    /// Vector attribute written (give it to the fluid as `body_force_attribute`).
    #[serde(default = "buoyancy_attr")]
    pub attribute: String,
    /// T_ref in K, where the density is the material's.
    pub reference_temperature: f64,
    /// beta in 1/K (default: each material's `thermal_expansion`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal_expansion: Option<f64>,
}

impl CouplerSpec for BuoyancyConfig {
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        if !(self.reference_temperature.is_finite() && self.reference_temperature > 0.0) {
            return Err(ConfigError::new("reference_temperature", "a temperature in K must be positive"));
        }
        if self.thermal_expansion.is_some_and(|b| !b.is_finite()) {
            return Err(ConfigError::new("thermal_expansion", "must be finite"));
        }
        if ctx.gravity.iter().all(|&g| g == 0.0) {
            return Err(ConfigError::new("", "buoyancy needs the scene's `gravity`"));
        }
        Ok(())
    }
    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Coupler<D>>, ConfigError> {
        Ok(Box::new(Buoyancy { name: name.to_string(), c: self.clone(), beta: Vec::new() }))
    }
}

pfem_core::register_coupler!(
    BuoyancyConfig,
    "buoyancy",
    "Boussinesq buoyancy: body force -beta (T - T_ref) g for the fluid"
);

/// The runtime buoyancy transfer.
pub struct Buoyancy {
    name: String,
    c: BuoyancyConfig,
    /// beta per material (None: the material has none and no particle of it may need one).
    beta: Vec<Option<f64>>,
}

impl<D: Dim> Coupler<D> for Buoyancy {
    fn name(&self) -> &str {
        &self.name
    }
    fn kind(&self) -> CouplingKind {
        CouplingKind::Transfer
    }
    fn access(&self) -> Access {
        access_from_temperature::<D::Point>(&self.c.temperature, &self.c.attribute)
    }
    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        register::<D, D::Point>(&self.name, world, &self.c.attribute)?;
        self.beta = world.materials.iter().map(|m| self.c.thermal_expansion.or(m.thermal_expansion)).collect();
        require_for_fluid(
            &self.name,
            world,
            |m| self.beta.get(m).copied().flatten().is_some(),
            |name| format!("material `{name}` has no `thermal_expansion` (or give the coupler `thermal_expansion`)"),
        )
    }
    fn transfer(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<(), FieldError> {
        let g = world.gravity;
        let t_ref = self.c.reference_temperature;
        let keys = (self.c.temperature.as_str(), self.c.attribute.as_str());
        transfer_from_temperature(&self.name, ctx, world, keys, |flags, m, t| {
            Ok(Some(match self.beta.get(m as usize).copied().flatten() {
                Some(beta) if flags.contains(Flags::FLUID) => g * (-beta * (t - t_ref)),
                _ => D::Point::zero(),
            }))
        })
    }
}

/// How the viscosity depends on the temperature.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ViscosityLaw {
    /// `mu_ref exp(E/R (1/T - 1/T_ref))`.
    #[default]
    Arrhenius,
    /// The CoolProp table of each particle's material `fluid`.
    Table,
}

/// mu(T): writes the dynamic viscosity (Pa s) the fluid reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ViscosityConfig {
    /// Temperature attribute read (K).
    #[serde(default = "temperature")]
    pub temperature: String,
    /// Scalar attribute written (give it to the fluid as `viscosity_attribute`).
    #[serde(default = "viscosity_attr")]
    pub attribute: String,
    /// `arrhenius` or `table`.
    #[serde(default)]
    pub law: ViscosityLaw,
    /// Arrhenius: mu_ref in Pa s at T_ref.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_viscosity: Option<f64>,
    /// Arrhenius: T_ref in K.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_temperature: Option<f64>,
    /// Arrhenius: activation energy E in J/mol.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activation_energy: Option<f64>,
}

impl CouplerSpec for ViscosityConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        if self.law == ViscosityLaw::Arrhenius {
            let need = |k: &str, v: Option<f64>, ok: fn(f64) -> bool| match v {
                Some(x) if x.is_finite() && ok(x) => Ok(()),
                Some(x) => Err(ConfigError::new(k, format!("{x}: out of range"))),
                None => Err(ConfigError::new(k, format!("the Arrhenius law needs `{k}`"))),
            };
            need("reference_viscosity", self.reference_viscosity, |x| x > 0.0)?;
            need("reference_temperature", self.reference_temperature, |x| x > 0.0)?;
            need("activation_energy", self.activation_energy, |x| x >= 0.0)?;
        }
        Ok(())
    }
    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Coupler<D>>, ConfigError> {
        Ok(Box::new(Viscosity { name: name.to_string(), c: self.clone(), tables: Vec::new() }))
    }
}

pfem_core::register_coupler!(ViscosityConfig, "viscosity", "temperature-dependent viscosity mu(T) for the fluid");

/// The runtime mu(T) transfer.
pub struct Viscosity {
    name: String,
    c: ViscosityConfig,
    tables: Vec<Option<&'static PropertyTable>>,
}

impl Viscosity {
    /// mu at temperature `t` for material `m`.
    fn mu(&self, m: u16, t: f64) -> Result<f64, String> {
        match self.c.law {
            ViscosityLaw::Arrhenius => {
                let (mu0, t0, e) = (
                    self.c.reference_viscosity.unwrap_or(0.0),
                    self.c.reference_temperature.unwrap_or(1.0),
                    self.c.activation_energy.unwrap_or(0.0),
                );
                Ok(mu0 * (e / GAS_CONSTANT * (1.0 / t - 1.0 / t0)).exp())
            }
            ViscosityLaw::Table => match self.tables.get(m as usize).copied().flatten() {
                Some(tab) => Ok(tab.at(t)?.viscosity),
                None => Err("no table".into()),
            },
        }
    }
}

impl<D: Dim> Coupler<D> for Viscosity {
    fn name(&self) -> &str {
        &self.name
    }
    fn kind(&self) -> CouplingKind {
        CouplingKind::Transfer
    }
    fn access(&self) -> Access {
        access_from_temperature::<f64>(&self.c.temperature, &self.c.attribute)
    }
    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        register::<D, f64>(&self.name, world, &self.c.attribute)?;
        self.tables =
            world.materials.iter().map(|m| m.fluid.as_deref().and_then(pfem_core::properties::table)).collect();
        if self.c.law == ViscosityLaw::Table {
            require_for_fluid(
                &self.name,
                world,
                |m| self.tables.get(m).copied().flatten().is_some(),
                |name| format!("`law = \"table\"`: material `{name}` names no `fluid`"),
            )?;
        }
        Ok(())
    }
    fn transfer(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<(), FieldError> {
        let keys = (self.c.temperature.as_str(), self.c.attribute.as_str());
        transfer_from_temperature(&self.name, ctx, world, keys, |flags, m, t| {
            if flags.contains(Flags::FLUID) { self.mu(m, t).map(Some) } else { Ok(None) }
        })
    }
}

fn density_attr() -> String {
    "density".into()
}

/// How the density depends on the temperature.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DensityLaw {
    /// `rho_ref (1 - beta (T - T_ref))`, rho_ref and beta from each material (or the coupler).
    #[default]
    Linear,
    /// The CoolProp table of each particle's material `fluid`.
    Table,
}

/// rho(T): writes the density (kg/m^3) the fluid reads (`density_attribute`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DensityConfig {
    /// Temperature attribute read (K).
    #[serde(default = "temperature")]
    pub temperature: String,
    /// Scalar attribute written (give it to the fluid as `density_attribute`).
    #[serde(default = "density_attr")]
    pub attribute: String,
    /// `linear` or `table`.
    #[serde(default)]
    pub law: DensityLaw,
    /// Linear: T_ref in K, where the density is the material's `density`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_temperature: Option<f64>,
    /// Linear: beta in 1/K (default: each material's `thermal_expansion`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thermal_expansion: Option<f64>,
}

impl CouplerSpec for DensityConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        if self.law == DensityLaw::Linear {
            match self.reference_temperature {
                Some(t) if t.is_finite() && t > 0.0 => {}
                Some(t) => return Err(ConfigError::new("reference_temperature", format!("{t}: must be positive"))),
                None => return Err(ConfigError::new("reference_temperature", "the linear law needs it")),
            }
        }
        Ok(())
    }
    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Coupler<D>>, ConfigError> {
        Ok(Box::new(Density { name: name.to_string(), c: self.clone(), laws: Vec::new() }))
    }
}

pfem_core::register_coupler!(DensityConfig, "density", "temperature-dependent density rho(T) for the fluid");

/// A material's rho(T).
#[derive(Debug, Clone, Copy)]
enum Rho {
    Linear {
        rho: f64,
        beta: f64,
    },
    Table(&'static PropertyTable),
    /// Not a fluid material (walls keep what they have).
    None,
}

/// The runtime rho(T) transfer.
pub struct Density {
    name: String,
    c: DensityConfig,
    laws: Vec<Rho>,
}

impl<D: Dim> Coupler<D> for Density {
    fn name(&self) -> &str {
        &self.name
    }
    fn kind(&self) -> CouplingKind {
        CouplingKind::Transfer
    }
    fn access(&self) -> Access {
        access_from_temperature::<f64>(&self.c.temperature, &self.c.attribute)
    }
    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        register::<D, f64>(&self.name, world, &self.c.attribute)?;
        self.laws = world
            .materials
            .iter()
            .map(|m| match self.c.law {
                DensityLaw::Table => {
                    m.fluid.as_deref().and_then(pfem_core::properties::table).map_or(Rho::None, Rho::Table)
                }
                DensityLaw::Linear => match (m.density, self.c.thermal_expansion.or(m.thermal_expansion)) {
                    (Some(rho), Some(beta)) => Rho::Linear { rho, beta },
                    _ => Rho::None,
                },
            })
            .collect();
        require_for_fluid(
            &self.name,
            world,
            |m| !matches!(self.laws.get(m), None | Some(Rho::None)),
            |name| match self.c.law {
                DensityLaw::Table => format!("`law = \"table\"`: material `{name}` names no `fluid`"),
                DensityLaw::Linear => {
                    format!("material `{name}` needs `density` and `thermal_expansion` (or the coupler's)")
                }
            },
        )
    }
    fn transfer(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<(), FieldError> {
        let t_ref = self.c.reference_temperature.unwrap_or(0.0);
        let keys = (self.c.temperature.as_str(), self.c.attribute.as_str());
        transfer_from_temperature(&self.name, ctx, world, keys, |_, m, t| match self.laws.get(m as usize) {
            Some(Rho::Linear { rho, beta }) => Ok(Some(rho * (1.0 - beta * (t - t_ref)))),
            Some(Rho::Table(tab)) => Ok(Some(tab.at(t)?.density)),
            _ => Ok(None),
        })
    }
}
