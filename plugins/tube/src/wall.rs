//! The wall of the tube: the cross-section from the pressure.
//!
//! - Ring law (Moens-Korteweg, no inertia): `A = A0 ((p0/rho_f - 2 c^2) / (p/rho_f - 2 c^2))^2`
//!   with `c^2 = E h / (2 rho_f r0)` (the reference's structure A).
//! - Inertial wall (the reference's structure B): `rho_s h w'' + b1 w'''' - b2 w_zz + b3 w = p - p0`
//!   for the radial displacement `w = r - r0`, with `b1 = h E / (1 - nu^2) h^2 / 12`,
//!   `b2 = b1 2 nu / r0^2`, `b3 = h E / (1 - nu^2) / r0^2`, clamped ends (`w = w_z = 0`), on the
//!   m + 1 cell faces with central differences, backward Euler in time (advised by CoCoNuT
//!   against spurious pressure oscillations). Node loads are the mean of the two adjacent cells'
//!   pressures; a cell's radius is the mean of its two nodes'.

use crate::banded::Banded;
use crate::{AREA, PRESSURE, TubeGeometry};
use pfem_core::field::{Access, Field, FieldError, StepCtx, StepInfo};
use pfem_core::math::Dim;
use pfem_core::scene::{BuildCtx, ConfigError, FieldSpec};
use pfem_core::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The wall of the 1D flexible tube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TubeWallConfig {
    /// The tube (the same as the flow's).
    pub geometry: TubeGeometry,
    /// Wall model.
    pub model: WallModel,
}

/// How the wall responds to the pressure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum WallModel {
    /// Independent elastic rings without inertia.
    Ring {
        /// Young's modulus in Pa.
        youngs_modulus: f64,
        /// Wall thickness in m.
        thickness: f64,
        /// Fluid density in kg/m^3 (the law uses the kinematic pressure).
        fluid_density: f64,
        /// Pressure at rest (radius r0) in Pa.
        #[serde(default)]
        reference_pressure: f64,
    },
    /// An elastic wall with radial inertia, bending and tension, clamped at both ends.
    Inertial {
        /// Young's modulus in Pa.
        youngs_modulus: f64,
        /// Wall thickness in m.
        thickness: f64,
        /// Wall density in kg/m^3.
        density: f64,
        /// Poisson's ratio.
        poisson_ratio: f64,
        /// Pressure at rest in Pa.
        #[serde(default)]
        reference_pressure: f64,
    },
}

impl FieldSpec for TubeWallConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        self.geometry.validate()?;
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::new(format!("model.{k}"), format!("{v}: must be positive")))
            }
        };
        match &self.model {
            WallModel::Ring { youngs_modulus, thickness, fluid_density, .. } => {
                pos("youngs_modulus", *youngs_modulus)?;
                pos("thickness", *thickness)?;
                pos("fluid_density", *fluid_density)
            }
            WallModel::Inertial { youngs_modulus, thickness, density, poisson_ratio, .. } => {
                pos("youngs_modulus", *youngs_modulus)?;
                pos("thickness", *thickness)?;
                pos("density", *density)?;
                if !(*poisson_ratio > -1.0 && *poisson_ratio < 0.5) {
                    return Err(ConfigError::new(
                        "model.poisson_ratio",
                        format!("{poisson_ratio}: must be in (-1, 0.5)"),
                    ));
                }
                Ok(())
            }
        }
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        let nodes = self.geometry.cells + 1;
        Ok(Box::new(TubeWall {
            name: name.to_string(),
            c: self.clone(),
            w_n: vec![0.0; nodes],
            u_n: vec![0.0; nodes],
            w: vec![0.0; nodes],
            dt: 0.0,
        }))
    }
}

/// The runtime wall field.
pub struct TubeWall {
    name: String,
    c: TubeWallConfig,
    /// Radial displacement at the nodes at the start of the step, and its rate.
    w_n: Vec<f64>,
    u_n: Vec<f64>,
    /// The latest displacement.
    w: Vec<f64>,
    /// The step size of the latest advance.
    dt: f64,
}

impl<D: Dim> Field<D> for TubeWall {
    fn name(&self) -> &str {
        &self.name
    }

    fn access(&self) -> Access {
        Access::new([PRESSURE.id()], [AREA.id()])
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        self.c.geometry.setup(&self.name, world)
    }

    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        let g = &self.c.geometry;
        let (m, r0, a0) = (g.cells, g.radius, g.area0());
        let p = world.particles.get(&PRESSURE).expect("registered").to_vec();
        let mut area = vec![0.0; m];
        self.dt = ctx.dt;
        match self.c.model {
            WallModel::Ring { youngs_modulus, thickness, fluid_density, reference_pressure } => {
                let c2 = youngs_modulus * thickness / (2.0 * fluid_density * r0);
                let num = reference_pressure / fluid_density - 2.0 * c2;
                for i in 0..m {
                    let den = p[i] / fluid_density - 2.0 * c2;
                    if den >= 0.0 || !den.is_finite() {
                        return Err(FieldError::Diverged {
                            field: self.name.clone(),
                            step: ctx.step,
                            time: ctx.time,
                            reason: format!(
                                "cell {i}: pressure {} Pa reaches the ring law's limit 2 rho c^2 = {} Pa",
                                p[i],
                                2.0 * c2 * fluid_density
                            ),
                        });
                    }
                    area[i] = a0 * (num / den).powi(2);
                }
            }
            WallModel::Inertial { youngs_modulus, thickness: h, density, poisson_ratio: nu, reference_pressure } => {
                let e = youngs_modulus / (1.0 - nu * nu);
                let b1 = h * e * h * h / 12.0;
                let b2 = b1 * 2.0 * nu / (r0 * r0);
                let b3 = h * e / (r0 * r0);
                let (dz, dt) = (g.dz(), ctx.dt);
                let mass = density * h / (dt * dt);
                // Interior nodes 1..m-1 as unknowns 0..m-2.
                let n = m - 1;
                let mut k = Banded::new(n, 2, 2);
                let d4 = 1.0 / dz.powi(4);
                let d2 = 1.0 / (dz * dz);
                for q in 0..n {
                    // Clamped ends: w_0 = w_m = 0 and ghosts mirror (w_-1 = w_1): +1 on the
                    // diagonal of the first and last rows of the fourth difference.
                    let end = q == 0 || q == n - 1;
                    k.set(q, q, mass + b3 + b1 * d4 * if end { 7.0 } else { 6.0 } + 2.0 * b2 * d2);
                    if q + 1 < n {
                        k.set(q, q + 1, -4.0 * b1 * d4 - b2 * d2);
                        k.set(q + 1, q, -4.0 * b1 * d4 - b2 * d2);
                    }
                    if q + 2 < n {
                        k.set(q, q + 2, b1 * d4);
                        k.set(q + 2, q, b1 * d4);
                    }
                }
                let mut rhs: Vec<f64> = (1..m)
                    .map(|node| {
                        0.5 * (p[node - 1] + p[node]) - reference_pressure
                            + mass * (self.w_n[node] + dt * self.u_n[node])
                    })
                    .collect();
                k.solve(&mut rhs).map_err(|e| FieldError::Diverged {
                    field: self.name.clone(),
                    step: ctx.step,
                    time: ctx.time,
                    reason: e,
                })?;
                self.w[0] = 0.0;
                self.w[m] = 0.0;
                self.w[1..m].copy_from_slice(&rhs);
                for (a, w) in area.iter_mut().zip(self.w.windows(2)) {
                    let r = r0 + 0.5 * (w[0] + w[1]);
                    *a = std::f64::consts::PI * r * r;
                }
            }
        }
        world.particles.get_mut(&AREA).expect("registered").copy_from_slice(&area);
        Ok(StepInfo::default())
    }

    fn end_step(&mut self, _world: &World<D>) {
        // Rate from the accepted displacement (backward Euler), then commit it.
        if self.dt > 0.0 {
            for k in 0..self.w.len() {
                self.u_n[k] = (self.w[k] - self.w_n[k]) / self.dt;
            }
        }
        self.w_n.clone_from(&self.w);
    }

    fn save_state(&self) -> Vec<f64> {
        let mut s = self.w_n.clone();
        s.extend_from_slice(&self.u_n);
        s.extend_from_slice(&self.w);
        s.push(self.dt);
        s
    }

    fn load_state(&mut self, s: &[f64]) -> Result<(), FieldError> {
        let n = self.w.len();
        if s.len() != 3 * n + 1 {
            return Err(FieldError::Setup {
                field: self.name.clone(),
                reason: "checkpoint state has the wrong size".into(),
            });
        }
        self.w_n.copy_from_slice(&s[..n]);
        self.u_n.copy_from_slice(&s[n..2 * n]);
        self.w.copy_from_slice(&s[2 * n..3 * n]);
        self.dt = s[3 * n];
        Ok(())
    }
}
