//! An example plugin: a passive scalar `c` carried by the particles that decays at a constant
//! rate and diffuses over the mesh,
//!
//!   dc/dt = -lambda c + div(kappa grad c),   zero flux on the boundary.
//!
//! It shows everything a plugin does: a documented config registered with
//! [`pfem_core::register_field!`], a runtime [`Field`] that declares the attribute it writes,
//! reports a stable time step and advances the state, with no change to core.
//!
//! Numerics: the decay is integrated exactly (`c *= exp(-lambda dt)`); diffusion is explicit
//! with P1 elements and a lumped mass matrix, whose stable step is `min h_e^2 / (2 N kappa)`.
//! Both conserve what they should: decay is exact, and diffusion keeps `sum M_i c_i` (the rows of
//! the stiffness matrix sum to zero).

use pfem_core::field::{Access, Field, FieldError, StepCtx, StepInfo};
use pfem_core::math::{Dim, gather};
use pfem_core::particles::Attr;
use pfem_core::scene::{BuildCtx, ConfigError, FieldSpec};
use pfem_core::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A passive scalar carried by the particles that decays at a constant rate and diffuses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TracerConfig {
    /// Attribute holding the tracer.
    #[serde(default = "default_attribute")]
    pub attribute: String,
    /// Decay rate lambda in 1/s: dc/dt = -lambda c.
    pub decay_rate: f64,
    /// Diffusivity kappa in m^2/s (0: no diffusion).
    #[serde(default)]
    pub diffusivity: f64,
    /// Initial value on every particle (bodies' and regions' `values` override it).
    #[serde(default)]
    pub initial: f64,
}

fn default_attribute() -> String {
    "tracer".into()
}

impl FieldSpec for TracerConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        if !(self.decay_rate.is_finite() && self.decay_rate >= 0.0) {
            return Err(ConfigError::new(
                "decay_rate",
                format!("{}: the decay rate cannot be negative", self.decay_rate),
            ));
        }
        if !(self.diffusivity.is_finite() && self.diffusivity >= 0.0) {
            return Err(ConfigError::new(
                "diffusivity",
                format!("{}: the diffusivity cannot be negative", self.diffusivity),
            ));
        }
        if self.attribute.is_empty() {
            return Err(ConfigError::new("attribute", "the attribute needs a name"));
        }
        Ok(())
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        Ok(Box::new(Tracer {
            name: name.to_string(),
            attr: Attr::named(self.attribute.clone()),
            c: self.clone(),
            total0: None,
        }))
    }
}

pfem_core::register_field!(TracerConfig, "tracer", "passive scalar that decays and diffuses (example plugin)");

/// The runtime tracer field.
pub struct Tracer {
    name: String,
    attr: Attr<f64>,
    c: TracerConfig,
    total0: Option<f64>,
}

impl Tracer {
    /// Sum of M_i c_i (the tracer's integral).
    fn integral<D: Dim>(&self, world: &World<D>) -> f64 {
        let c = world.particles.get(&self.attr).expect("registered");
        let pts = world.particles.positions();
        world
            .mesh
            .elements
            .iter()
            .enumerate()
            .map(|(e, s)| {
                world.mesh.measure(pts, e) / D::V as f64 * s.as_ref().iter().map(|&v| c[v as usize]).sum::<f64>()
            })
            .sum()
    }
}

impl<D: Dim> Field<D> for Tracer {
    fn name(&self) -> &str {
        &self.name
    }

    fn access(&self) -> Access {
        Access::new([], [self.attr.id()])
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        world
            .particles
            .register(&self.attr)
            .map_err(|e| FieldError::Setup { field: self.name.clone(), reason: e.to_string() })?;
        let init = self.c.initial;
        world.particles.get_mut(&self.attr).expect("registered").iter_mut().for_each(|x| *x = init);
        Ok(())
    }

    fn stable_dt(&self, world: &World<D>) -> Option<f64> {
        if self.c.diffusivity == 0.0 || world.mesh.is_empty() {
            return None;
        }
        let pts = world.particles.positions();
        let mut hmin = f64::INFINITY;
        let mut r: [&D::Point; 4] = [&pts[0]; 4];
        for s in &world.mesh.elements {
            gather::<D>(pts, s.as_ref(), &mut r);
            // Height-like size: N * measure / largest facet... the shortest edge is a safe proxy.
            for a in 0..D::V {
                for b in a + 1..D::V {
                    let d = *r[a] - *r[b];
                    hmin = hmin.min(pfem_core::math::Vector::length(&d));
                }
            }
        }
        Some(hmin * hmin / (2.0 * D::N as f64 * self.c.diffusivity))
    }

    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        if self.total0.is_none() {
            self.total0 = Some(self.integral(world));
        }
        let t0 = std::time::Instant::now();
        let n = world.particles.len();
        // Explicit diffusion with a lumped mass.
        if self.c.diffusivity > 0.0 {
            let pts = world.particles.positions().to_vec();
            let c = world.particles.get(&self.attr).expect("registered").to_vec();
            let mut mass = vec![0.0; n];
            let mut flux = vec![0.0; n];
            let mut r: [&D::Point; 4] = [&pts[0]; 4];
            let mut g = [D::Point::default(); 4];
            for s in &world.mesh.elements {
                let ids = s.as_ref();
                gather::<D>(&pts, ids, &mut r);
                let vol = D::shape_gradients(&r[..D::V], &mut g[..D::V]).abs();
                let mut grad = D::Point::default();
                for (k, &v) in ids.iter().enumerate() {
                    grad += g[k] * c[v as usize];
                }
                for (k, &v) in ids.iter().enumerate() {
                    mass[v as usize] += vol / D::V as f64;
                    flux[v as usize] -= self.c.diffusivity * vol * pfem_core::math::Vector::dot_with(&g[k], &grad);
                }
            }
            let assemble = t0.elapsed().as_secs_f64();
            let col = world.particles.get_mut(&self.attr).expect("registered");
            for i in 0..n {
                if mass[i] > 0.0 {
                    col[i] += ctx.dt * flux[i] / mass[i];
                }
            }
            let decay = (-self.c.decay_rate * ctx.dt).exp();
            col.iter_mut().for_each(|x| *x *= decay);
            return Ok(StepInfo { assemble_seconds: assemble, ..Default::default() });
        }
        let decay = (-self.c.decay_rate * ctx.dt).exp();
        world.particles.get_mut(&self.attr).expect("registered").iter_mut().for_each(|x| *x *= decay);
        Ok(StepInfo::default())
    }

    fn figures(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        if let Some(t) = self.total0 {
            m.insert("initial_integral".into(), t);
        }
        m
    }

    fn figure_keys(&self) -> Vec<String> {
        // The initial integral is taken at the first step (after the regions set the values).
        vec!["initial_integral".into()]
    }

    fn save_state(&self) -> Vec<f64> {
        self.total0.into_iter().collect()
    }

    fn load_state(&mut self, s: &[f64]) -> Result<(), FieldError> {
        self.total0 = s.first().copied();
        Ok(())
    }
}

/// Makes sure this crate is linked into a binary (its registration lives in it).
pub fn link() {}

/// Moves the fluid particles with a prescribed velocity `velocity + shear_rate * (y, 0, ...)`
/// (example of a field that writes positions; it exercises remeshing in the time loop).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DriftConfig {
    /// Uniform velocity in m/s, one value per axis.
    #[serde(default)]
    pub velocity: Vec<f64>,
    /// Shear rate in 1/s: adds `shear_rate * y` to the x velocity.
    #[serde(default)]
    pub shear_rate: f64,
}

impl FieldSpec for DriftConfig {
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        if !self.velocity.is_empty() && self.velocity.len() != ctx.dim {
            return Err(ConfigError::new(
                "velocity",
                format!("{} values given, the scene is {}D", self.velocity.len(), ctx.dim),
            ));
        }
        if !self.shear_rate.is_finite() {
            return Err(ConfigError::new("shear_rate", "must be finite"));
        }
        Ok(())
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        let mut v = D::Point::default();
        for (k, x) in self.velocity.iter().enumerate() {
            v[k] = *x;
        }
        Ok(Box::new(Drift::<D> { name: name.to_string(), velocity: v, shear: self.shear_rate }))
    }
}

pfem_core::register_field!(
    DriftConfig,
    "drift",
    "moves fluid particles with a prescribed uniform and shear velocity (example plugin)"
);

/// The runtime drift field.
pub struct Drift<D: Dim> {
    name: String,
    velocity: D::Point,
    shear: f64,
}

impl<D: Dim> Field<D> for Drift<D> {
    fn name(&self) -> &str {
        &self.name
    }
    fn access(&self) -> Access {
        Access::new([], [pfem_core::field::position()])
    }
    fn setup(&mut self, _world: &mut World<D>) -> Result<(), FieldError> {
        Ok(())
    }
    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        let fluid: Vec<bool> =
            world.particles.flags().iter().map(|f| f.contains(pfem_core::particles::Flags::FLUID)).collect();
        for (p, &f) in world.particles.positions_mut().iter_mut().zip(&fluid) {
            if f {
                let mut v = self.velocity;
                v[0] += self.shear * p[1];
                *p += v * ctx.dt;
            }
        }
        Ok(StepInfo::default())
    }
}

/// Writes `to = scale * from + offset` every step (example of a one-way transfer coupler).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScaleConfig {
    /// Attribute read.
    pub from: String,
    /// Attribute written (registered by the coupler if no field declares it).
    pub to: String,
    /// Factor.
    #[serde(default = "one")]
    pub scale: f64,
    /// Offset.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

impl pfem_core::scene::CouplerSpec for ScaleConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        if self.from == self.to {
            return Err(ConfigError::new("to", "must differ from `from`"));
        }
        Ok(())
    }
    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn pfem_core::field::Coupler<D>>, ConfigError> {
        Ok(Box::new(Scale { name: name.to_string(), c: self.clone() }))
    }
}

pfem_core::register_coupler!(ScaleConfig, "scale", "one-way transfer: to = scale * from + offset (example plugin)");

/// The runtime transfer.
pub struct Scale {
    name: String,
    c: ScaleConfig,
}

impl<D: Dim> pfem_core::field::Coupler<D> for Scale {
    fn name(&self) -> &str {
        &self.name
    }
    fn kind(&self) -> pfem_core::field::CouplingKind {
        pfem_core::field::CouplingKind::Transfer
    }
    fn access(&self) -> Access {
        Access::new([Attr::<f64>::named(self.c.from.clone()).id()], [Attr::<f64>::named(self.c.to.clone()).id()])
    }
    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        world
            .particles
            .register(&Attr::<f64>::named(self.c.to.clone()))
            .map_err(|e| FieldError::Setup { field: self.name.clone(), reason: e.to_string() })
    }
    fn transfer(&mut self, _ctx: &StepCtx, world: &mut World<D>) -> Result<(), FieldError> {
        let (to, from) = world
            .particles
            .get_pair_mut(&Attr::<f64>::named(self.c.to.clone()), &Attr::<f64>::named(self.c.from.clone()))
            .map_err(|e| FieldError::Setup { field: self.name.clone(), reason: e.to_string() })?;
        for (t, f) in to.iter_mut().zip(from) {
            *t = self.c.scale * f + self.c.offset;
        }
        Ok(())
    }
}
