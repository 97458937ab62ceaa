//! The built-in iterated coupler: closes a cycle of fields over named attributes.
//!
//! Its interface vector is the concatenation of the `interface` attributes (vectors flattened),
//! which the accelerator drives; the cycle is iterated until the interface residual and the
//! change of every `monitored` attribute pass the convergence test. Any cycle of fields that
//! communicate through attributes can use it: fluid-structure, thermo-mechanics, the 1D tube.

use super::{AcceleratorConfig, Convergence};
use crate::field::{Access, Coupler, CouplingKind, FieldError, IterSettings};
use crate::math::Dim;
use crate::particles::{Attr, AttrId, AttrKind};
use crate::scene::{BuildCtx, ConfigError, CouplerSpec};
use crate::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// Iterates a cycle of fields until the interface attributes converge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IteratedConfig {
    /// Attributes the accelerator drives (written by a field of the cycle, read by another).
    pub interface: Vec<String>,
    /// Attributes whose change between iterations must also converge.
    #[serde(default)]
    pub monitored: Vec<String>,
    /// Convergence test.
    #[serde(default)]
    pub convergence: Convergence,
    /// Iterations per step before moving on (counted as unconverged).
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// Accelerator.
    pub accelerator: AcceleratorConfig,
    /// Start each step from the linear extrapolation `2 x^n - x^(n-1)` of the last two converged
    /// interfaces instead of `x^n`.
    #[serde(default)]
    pub extrapolate: bool,
}

fn default_max_iterations() -> usize {
    50
}

impl CouplerSpec for IteratedConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        if self.interface.is_empty() {
            return Err(ConfigError::new("interface", "name at least one attribute"));
        }
        if self.max_iterations == 0 {
            return Err(ConfigError::new("max_iterations", "0: at least one iteration"));
        }
        if !(self.convergence.tolerance.is_finite() && self.convergence.tolerance > 0.0) {
            return Err(ConfigError::new(
                "convergence.tolerance",
                format!("{}: must be positive", self.convergence.tolerance),
            ));
        }
        self.accelerator.validate().map_err(|(k, r)| ConfigError::new(format!("accelerator.{k}"), r))
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Coupler<D>>, ConfigError> {
        Ok(Box::new(Iterated::<D> {
            name: name.to_string(),
            c: self.clone(),
            kinds: Vec::new(),
            _d: std::marker::PhantomData,
        }))
    }
}

crate::register_coupler!(
    IteratedConfig,
    "iterated",
    "iterates a cycle of fields until named attributes converge (constant, Aitken or IQN-ILS)"
);

/// The runtime coupler.
pub struct Iterated<D: Dim> {
    name: String,
    c: IteratedConfig,
    kinds: Vec<AttrKind>,
    _d: std::marker::PhantomData<D>,
}

fn gather_attrs<D: Dim>(world: &World<D>, names: &[String], x: &mut Vec<f64>) {
    x.clear();
    for n in names {
        if let Some(v) = world.particles.values_f64(n) {
            x.extend(v);
        }
    }
}

impl<D: Dim> Coupler<D> for Iterated<D> {
    fn name(&self) -> &str {
        &self.name
    }

    fn kind(&self) -> CouplingKind {
        CouplingKind::Iterated(IterSettings {
            convergence: self.c.convergence,
            max_iterations: self.c.max_iterations,
            accelerator: self.c.accelerator.clone(),
            extrapolate: self.c.extrapolate,
        })
    }

    fn access(&self) -> Access {
        // The kind is known after setup; the graph needs names only.
        let id = |n: &String| AttrId { name: Cow::Owned(n.clone()), kind: AttrKind::Scalar };
        Access { reads: self.c.monitored.iter().map(id).collect(), writes: self.c.interface.iter().map(id).collect() }
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        let attrs = world.particles.attributes();
        self.kinds.clear();
        for n in self.c.interface.iter().chain(&self.c.monitored) {
            let a = attrs.iter().find(|a| a.name == n.as_str()).ok_or_else(|| FieldError::Setup {
                field: self.name.clone(),
                reason: format!("no field declares the attribute `{n}` this coupler iterates on"),
            })?;
            if a.kind == AttrKind::Index {
                return Err(FieldError::Setup {
                    field: self.name.clone(),
                    reason: format!("`{n}` holds integers, which cannot be iterated"),
                });
            }
            self.kinds.push(a.kind);
        }
        Ok(())
    }

    fn gather(&self, world: &World<D>, x: &mut Vec<f64>) {
        gather_attrs(world, &self.c.interface, x);
    }

    fn scatter(&self, x: &[f64], world: &mut World<D>) {
        let mut k = 0;
        for (n, kind) in self.c.interface.iter().zip(&self.kinds) {
            match kind {
                AttrKind::Scalar => {
                    if let Ok(col) = world.particles.get_mut(&Attr::<f64>::named(n.clone())) {
                        for v in col.iter_mut() {
                            *v = x[k];
                            k += 1;
                        }
                    }
                }
                AttrKind::Vector => {
                    if let Ok(col) = world.particles.get_mut(&Attr::<D::Point>::named(n.clone())) {
                        for v in col.iter_mut() {
                            for c in 0..D::N {
                                v[c] = x[k];
                                k += 1;
                            }
                        }
                    }
                }
                AttrKind::Index => {}
            }
        }
    }

    fn monitored(&self, world: &World<D>, y: &mut Vec<f64>) {
        gather_attrs(world, &self.c.monitored, y);
    }

    fn blocks(&self, world: &World<D>) -> Vec<usize> {
        self.c.interface.iter().map(|n| world.particles.values_f64(n).map_or(0, |v| v.len())).collect()
    }
}
