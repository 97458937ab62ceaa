//! The flow in the tube.
//!
//! Staggered finite volumes: pressure `p_i` in cell `i` (i = 0..m-1), velocity `v_j` on face `j`
//! (j = 0..m, face 0 the inlet). With face areas `A_f` (mean of the two cells, the cell's own at
//! the ends) and fluxes `F_j = A_f,j v_j`, backward Euler gives per cell
//!   `(A_i - A_i^n) / dt + (F_{i+1} - F_i) / dz = 0`
//! and per interior face
//!   `(A_f v - A_f^n v^n)_j / dt + (G_j - G_{j-1}) / dz + A_f,j (p_j - p_{j-1}) / (rho dz) = 0`,
//! with the momentum flux `G_i = Fbar_i v_up` of cell `i` (`Fbar` the mean of its face fluxes,
//! `v_up` its upwind face velocity). The end faces use half cells against the prescribed inlet
//! pressure (or the inlet velocity is imposed) and the outlet pressure. Newton's method with a
//! Jacobian by finite differences, five residual evaluations per Jacobian thanks to the
//! bandwidth (unknowns interleaved as v_0, p_0, v_1, ..., v_m; each column touches rows within
//! two of it), and a banded LU.

use crate::banded::Banded;
use crate::{AREA, PRESSURE, TubeGeometry};
use pfem_core::field::{Access, Field, FieldError, StepCtx, StepInfo};
use pfem_core::math::Dim;
use pfem_core::scene::{BuildCtx, ConfigError, FieldSpec};
use pfem_core::world::World;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// 1D incompressible inviscid flow in a flexible tube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TubeFlowConfig {
    /// The tube (the same as the wall's).
    pub geometry: TubeGeometry,
    /// Fluid density in kg/m^3.
    pub density: f64,
    /// Inlet condition.
    pub inlet: Inlet,
    /// Outlet pressure in Pa.
    #[serde(default)]
    pub outlet_pressure: f64,
    /// Initial velocity in m/s.
    #[serde(default)]
    pub initial_velocity: f64,
    /// Newton tolerance on the update, relative to the solution.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

fn default_tolerance() -> f64 {
    1e-10
}

/// Inlet condition of the tube.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Inlet {
    /// Velocity `mean + amplitude sin(2 pi frequency t)` in m/s.
    Velocity {
        /// Mean velocity in m/s.
        mean: f64,
        /// Amplitude in m/s.
        #[serde(default)]
        amplitude: f64,
        /// Frequency in Hz.
        #[serde(default)]
        frequency: f64,
    },
    /// Pressure `pressure` in Pa until `duration` s, then 0 (a pulse).
    PressurePulse {
        /// Pulse pressure in Pa.
        pressure: f64,
        /// Pulse duration in s.
        duration: f64,
    },
}

impl FieldSpec for TubeFlowConfig {
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        self.geometry.validate()?;
        if !(self.density.is_finite() && self.density > 0.0) {
            return Err(ConfigError::new("density", format!("{}: the density must be positive", self.density)));
        }
        if !(self.tolerance > 0.0 && self.tolerance < 1e-2) {
            return Err(ConfigError::new("tolerance", format!("{}: must be in (0, 0.01)", self.tolerance)));
        }
        if let Inlet::PressurePulse { duration, .. } = self.inlet {
            if !(duration.is_finite() && duration >= 0.0) {
                return Err(ConfigError::new("inlet.duration", "cannot be negative"));
            }
        }
        Ok(())
    }

    fn build<D: Dim>(&self, name: &str, _ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError> {
        let m = self.geometry.cells;
        let v0 = self.initial_velocity;
        Ok(Box::new(TubeFlow {
            name: name.to_string(),
            c: self.clone(),
            v_n: vec![v0; m + 1],
            p_n: vec![self.outlet_pressure; m],
            a_n: vec![self.geometry.area0(); m],
            v: vec![v0; m + 1],
            p: vec![self.outlet_pressure; m],
            newton: 0,
            solves: 0,
        }))
    }
}

/// The runtime flow field.
pub struct TubeFlow {
    name: String,
    c: TubeFlowConfig,
    v_n: Vec<f64>,
    p_n: Vec<f64>,
    a_n: Vec<f64>,
    v: Vec<f64>,
    p: Vec<f64>,
    newton: u64,
    solves: u64,
}

impl TubeFlow {
    fn inlet_velocity(&self, t: f64) -> Option<f64> {
        match self.c.inlet {
            Inlet::Velocity { mean, amplitude, frequency } => {
                Some(mean + amplitude * (2.0 * std::f64::consts::PI * frequency * t).sin())
            }
            Inlet::PressurePulse { .. } => None,
        }
    }

    fn inlet_pressure(&self, t: f64) -> f64 {
        match self.c.inlet {
            Inlet::PressurePulse { pressure, duration } => {
                if t <= duration + 1e-12 * duration {
                    pressure
                } else {
                    0.0
                }
            }
            Inlet::Velocity { .. } => 0.0,
        }
    }

    /// Residuals of the discrete equations for unknowns `x` (interleaved v_0, p_0, ..., v_m).
    fn residual(&self, x: &[f64], a: &[f64], dt: f64, t: f64, r: &mut [f64]) {
        let m = self.c.geometry.cells;
        let dz = self.c.geometry.dz();
        let rho = self.c.density;
        let v = |j: usize| x[2 * j];
        let p = |i: usize| x[2 * i + 1];
        let af = |a: &[f64], j: usize| {
            if j == 0 {
                a[0]
            } else if j == m {
                a[m - 1]
            } else {
                0.5 * (a[j - 1] + a[j])
            }
        };
        let flux = |j: usize| af(a, j) * v(j);
        let g = |i: usize| {
            let fbar = 0.5 * (flux(i) + flux(i + 1));
            fbar * if fbar >= 0.0 { v(i) } else { v(i + 1) }
        };
        for i in 0..m {
            r[2 * i + 1] = (a[i] - self.a_n[i]) / dt + (flux(i + 1) - flux(i)) / dz;
        }
        let inertia = |j: usize| (af(a, j) * v(j) - af(&self.a_n, j) * self.v_n[j]) / dt;
        r[0] = match self.inlet_velocity(t) {
            Some(vin) => v(0) - vin,
            None => {
                inertia(0)
                    + (g(0) - flux(0) * v(0)) / (0.5 * dz)
                    + af(a, 0) * (p(0) - self.inlet_pressure(t)) / (rho * 0.5 * dz)
            }
        };
        for j in 1..m {
            r[2 * j] = inertia(j) + (g(j) - g(j - 1)) / dz + af(a, j) * (p(j) - p(j - 1)) / (rho * dz);
        }
        r[2 * m] = inertia(m)
            + (flux(m) * v(m) - g(m - 1)) / (0.5 * dz)
            + af(a, m) * (self.c.outlet_pressure - p(m - 1)) / (rho * 0.5 * dz);
    }

    /// Newton's method from the state at the start of the step.
    fn solve(&mut self, a: &[f64], dt: f64, t: f64, step: u64) -> Result<usize, FieldError> {
        let m = self.c.geometry.cells;
        let n = 2 * m + 1;
        let mut x = vec![0.0; n];
        for j in 0..=m {
            x[2 * j] = self.v_n[j];
        }
        for i in 0..m {
            x[2 * i + 1] = self.p_n[i];
        }
        let (mut r, mut r2) = (vec![0.0; n], vec![0.0; n]);
        for it in 1..=50 {
            self.residual(&x, a, dt, t, &mut r);
            let mut jac = Banded::new(n, 2, 2);
            for color in 0..5 {
                let mut xp = x.clone();
                let mut eps = vec![0.0; n];
                for k in (color..n).step_by(5) {
                    eps[k] = 1e-7 * x[k].abs().max(1.0);
                    xp[k] += eps[k];
                }
                self.residual(&xp, a, dt, t, &mut r2);
                for k in (color..n).step_by(5) {
                    for i in k.saturating_sub(2)..(k + 3).min(n) {
                        jac.set(i, k, (r2[i] - r[i]) / eps[k]);
                    }
                }
            }
            let mut dx: Vec<f64> = r.iter().map(|v| -v).collect();
            jac.solve(&mut dx).map_err(|e| self.diverged(step, t, e))?;
            let (mut dmax, mut xmax) = (0.0f64, 0.0f64);
            for k in 0..n {
                x[k] += dx[k];
                dmax = dmax.max(dx[k].abs());
                xmax = xmax.max(x[k].abs());
            }
            if !dmax.is_finite() {
                return Err(self.diverged(step, t, "the Newton update is not finite".into()));
            }
            if dmax <= self.c.tolerance * (1.0 + xmax) {
                for j in 0..=m {
                    self.v[j] = x[2 * j];
                }
                for i in 0..m {
                    self.p[i] = x[2 * i + 1];
                }
                return Ok(it);
            }
        }
        Err(self.diverged(step, t, "Newton's method did not converge in 50 iterations".into()))
    }

    fn diverged(&self, step: u64, time: f64, reason: String) -> FieldError {
        FieldError::Diverged { field: self.name.clone(), step, time, reason }
    }
}

impl<D: Dim> Field<D> for TubeFlow {
    fn name(&self) -> &str {
        &self.name
    }

    fn access(&self) -> Access {
        Access::new([AREA.id()], [PRESSURE.id()])
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        self.c.geometry.setup(&self.name, world)?;
        let p = world.particles.get_mut(&PRESSURE).expect("registered");
        p.copy_from_slice(&self.p_n);
        Ok(())
    }

    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        let t0 = std::time::Instant::now();
        let a = world.particles.get(&AREA).expect("registered").to_vec();
        if ctx.iteration == 0 {
            // The first iteration of a step starts from the converged area of the last one.
            self.a_n.clone_from(&a);
        }
        let its = self.solve(&a, ctx.dt, ctx.time + ctx.dt, ctx.step)?;
        self.newton += its as u64;
        self.solves += 1;
        world.particles.get_mut(&PRESSURE).expect("registered").copy_from_slice(&self.p);
        Ok(StepInfo {
            iterations: its,
            residual: 0.0,
            assemble_seconds: 0.0,
            solve_seconds: t0.elapsed().as_secs_f64(),
        })
    }

    fn end_step(&mut self, _world: &World<D>) {
        self.v_n.clone_from(&self.v);
        self.p_n.clone_from(&self.p);
    }

    fn figures(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("solves".into(), self.solves as f64);
        m.insert(
            "mean_newton_iterations".into(),
            if self.solves > 0 { self.newton as f64 / self.solves as f64 } else { 0.0 },
        );
        m
    }

    fn save_state(&self) -> Vec<f64> {
        let mut s = Vec::new();
        for v in [&self.v_n, &self.p_n, &self.a_n, &self.v, &self.p] {
            s.extend_from_slice(v);
        }
        s.push(self.newton as f64);
        s.push(self.solves as f64);
        s
    }

    fn load_state(&mut self, s: &[f64]) -> Result<(), FieldError> {
        let m = self.c.geometry.cells;
        let sizes = [m + 1, m, m, m + 1, m];
        if s.len() != sizes.iter().sum::<usize>() + 2 {
            return Err(FieldError::Setup {
                field: self.name.clone(),
                reason: "checkpoint state has the wrong size".into(),
            });
        }
        let mut k = 0;
        for (dst, n) in [&mut self.v_n, &mut self.p_n, &mut self.a_n, &mut self.v, &mut self.p].into_iter().zip(sizes) {
            dst.copy_from_slice(&s[k..k + n]);
            k += n;
        }
        self.newton = s[k] as u64;
        self.solves = s[k + 1] as u64;
        Ok(())
    }
}
