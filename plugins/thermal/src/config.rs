//! The scene table of the thermal field (`[[fields]] type = "thermal"`).

use pfem_core::scene::spec::{BallShape, BoxShape, PolygonShape, Shape};
use pfem_core::scene::{BuildCtx, ConfigError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Heat conduction on the particles, `rho c_p DT/Dt = div(k grad T) + Q` (no convective term:
/// the particles carry their temperature), P1 elements on the PFEM mesh, theta scheme.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ThermalConfig {
    /// Attribute holding the temperature in K.
    #[serde(default = "default_attribute")]
    pub attribute: String,
    /// Initial temperature in K of every particle (default: its material's `temperature`);
    /// bodies' and regions' `values = { temperature = ... }` override it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<f64>,
    /// Time integration: 1 backward Euler (first order, monotone with the lumped capacity), 0.5
    /// Crank-Nicolson (second order, may oscillate when the Fourier number is far above 1).
    #[serde(default = "one")]
    pub theta: f64,
    /// Where rho, c_p and k come from: `constant` (the materials' `density`, `heat_capacity`,
    /// `conductivity`) or `table` (the CoolProp table of each material's `fluid` at the local
    /// temperature; materials without one stay constant).
    #[serde(default)]
    pub properties: PropertySource,
    /// Nonlinear iterations (temperature-dependent properties, radiation) stop when the largest
    /// change is below `tolerance` times the largest |T|.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Iteration limit per step; a step that does not converge stops the run with a diagnostic.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// Compute the temperature on the configuration the fluid moved to (declares that the field
    /// reads the positions, so it runs after the fluid; when the fluid also reads what the
    /// temperature drives, close that cycle with an `iterated` coupler). Default: on the
    /// configuration at the start of the step (staggered, no cycle).
    #[serde(default)]
    pub after_motion: bool,
    /// Boundary conditions.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub boundary: Vec<BoundarySpec>,
    /// Volumetric heat sources.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sources: Vec<SourceSpec>,
}

/// Where the thermal properties come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PropertySource {
    /// The materials' constants.
    #[default]
    Constant,
    /// The CoolProp table of the material's `fluid` at the local temperature.
    Table,
}

/// What a boundary condition imposes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum BoundaryKind {
    /// Fixed temperature `temperature` (K) on the selected particles.
    Temperature,
    /// Heat flux `flux` (W/m^2, positive into the domain) through the selected facets.
    Flux,
    /// Convection `coefficient (T - temperature)` out of the domain (coefficient in W/(m^2 K)).
    Convection,
    /// Radiation `emissivity sigma (T^4 - temperature^4)` out of the domain.
    Radiation,
}

/// Which part of the boundary a condition acts on. The free surface changes at every remesh,
/// and the selection follows it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Surface {
    /// Walls: wall particles (temperature) or the mesh facets on walls (the others).
    Walls,
    /// The free surface: its particles or facets.
    FreeSurface,
    /// Any particle (temperature) or any boundary facet but those on a symmetry plane (a
    /// mirror: nothing crosses it).
    #[default]
    All,
}

/// One boundary condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BoundarySpec {
    /// Name in the figures (`heat_flow.<name>`; default `boundary<i>`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// What it imposes.
    pub kind: BoundaryKind,
    /// Where: `walls`, `free-surface` or `all`, narrowed by a shape when one is given.
    #[serde(default)]
    pub on: Surface,
    /// Only inside this box (particles, or facets with every node inside).
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub box_: Option<BoxShape>,
    /// Only inside this disc or ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallShape>,
    /// Only inside this polygon (2D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<PolygonShape>,
    /// Temperature in K: the imposed one (`temperature`) or the ambient one (`convection`,
    /// `radiation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// Heat flux in W/m^2 into the domain (`flux`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flux: Option<f64>,
    /// Heat transfer coefficient in W/(m^2 K) (`convection`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coefficient: Option<f64>,
    /// Emissivity in [0, 1] (`radiation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emissivity: Option<f64>,
}

impl BoundarySpec {
    /// The shape keys.
    pub fn shape(&self) -> Shape {
        Shape { box_: self.box_.clone(), ball: self.ball.clone(), polygon: self.polygon.clone(), mesh: None }
    }
}

/// A volumetric heat source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SourceSpec {
    /// Power in W/m^3.
    pub power: f64,
    /// Only in elements whose centroid is inside this box (default: everywhere).
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub box_: Option<BoxShape>,
    /// Only inside this disc or ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallShape>,
    /// Only inside this polygon (2D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<PolygonShape>,
}

impl SourceSpec {
    /// The shape keys.
    pub fn shape(&self) -> Shape {
        Shape { box_: self.box_.clone(), ball: self.ball.clone(), polygon: self.polygon.clone(), mesh: None }
    }
}

fn default_attribute() -> String {
    "temperature".into()
}
fn one() -> f64 {
    1.0
}
fn default_tolerance() -> f64 {
    1e-8
}
fn default_max_iterations() -> usize {
    30
}

fn finite(key: &str, v: f64, ok: bool, why: &str) -> Result<(), ConfigError> {
    if v.is_finite() && ok { Ok(()) } else { Err(ConfigError::new(key, format!("{v}: {why}"))) }
}

impl ThermalConfig {
    /// Checks ranges and that each condition has the values its kind needs.
    pub fn check(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        if self.attribute.is_empty() {
            return Err(ConfigError::new("attribute", "the attribute needs a name"));
        }
        if let Some(t) = self.initial {
            finite("initial", t, t > 0.0, "a temperature in K must be positive")?;
        }
        finite("theta", self.theta, (0.5..=1.0).contains(&self.theta), "theta must be in [0.5, 1] (stable schemes)")?;
        finite("tolerance", self.tolerance, self.tolerance > 0.0, "must be positive")?;
        if self.max_iterations == 0 {
            return Err(ConfigError::new("max_iterations", "at least one iteration"));
        }
        for (i, b) in self.boundary.iter().enumerate() {
            let at = |k: &str| format!("boundary[{i}].{k}");
            let need = |k: &str, v: Option<f64>| {
                v.ok_or_else(|| ConfigError::new(at(k), format!("a `{}` condition needs `{k}`", kind_name(b.kind))))
            };
            let t = match b.kind {
                BoundaryKind::Flux => None,
                _ => Some(need("temperature", b.temperature)?),
            };
            if let Some(t) = t {
                finite(&at("temperature"), t, t > 0.0, "a temperature in K must be positive")?;
            }
            match b.kind {
                BoundaryKind::Temperature => {}
                BoundaryKind::Flux => finite(&at("flux"), need("flux", b.flux)?, true, "must be finite")?,
                BoundaryKind::Convection => {
                    let h = need("coefficient", b.coefficient)?;
                    finite(&at("coefficient"), h, h >= 0.0, "the coefficient cannot be negative")?;
                }
                BoundaryKind::Radiation => {
                    let e = need("emissivity", b.emissivity)?;
                    finite(&at("emissivity"), e, (0.0..=1.0).contains(&e), "the emissivity must be in [0, 1]")?;
                }
            }
            let shapes = [b.box_.is_some(), b.ball.is_some(), b.polygon.is_some()].iter().filter(|&&x| x).count();
            if shapes > 1 {
                return Err(ConfigError::new(at("box"), "give at most one of `box`, `ball`, `polygon`"));
            }
            if b.polygon.is_some() && ctx.dim != 2 {
                return Err(ConfigError::new(at("polygon"), "polygons are 2D only"));
            }
        }
        for (i, s) in self.sources.iter().enumerate() {
            finite(&format!("sources[{i}].power"), s.power, true, "must be finite")?;
        }
        Ok(())
    }
}

/// The scene name of a kind.
pub fn kind_name(k: BoundaryKind) -> &'static str {
    match k {
        BoundaryKind::Temperature => "temperature",
        BoundaryKind::Flux => "flux",
        BoundaryKind::Convection => "convection",
        BoundaryKind::Radiation => "radiation",
    }
}
