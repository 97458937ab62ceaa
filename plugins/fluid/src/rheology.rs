//! Apparent viscosity of the rheological laws of seed section 3.4, as a function of the
//! strain-rate norm `|eps| = sqrt(eps:eps / 2)` (seed eq. 16) and the pressure.

use crate::config::{RheologyConfig, RheologyModel};

/// One material's law, with its properties resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Law {
    /// Model.
    pub model: RheologyModel,
    /// The material's density in kg/m^3.
    pub density: f64,
    /// Base (Newtonian) viscosity mu in Pa s.
    pub viscosity: f64,
    /// Yield stress tau0 in Pa (Bingham).
    pub yield_stress: f64,
    /// tan(phi) (frictional).
    pub tan_phi: f64,
    /// Cohesion in Pa (frictional).
    pub cohesion: f64,
    /// Papanastasiou exponent m in s.
    pub m: f64,
    /// mu(I) parameters: mu_s, mu_2, I_0, grain diameter d, grain density rho_s.
    pub mu_i: [f64; 5],
}

impl Law {
    /// The law of a material from the rheology table and the material's properties.
    pub fn new(c: &RheologyConfig, viscosity: f64, yield_stress: f64, friction_deg: f64, density: f64) -> Self {
        Self {
            model: c.model,
            density,
            viscosity,
            yield_stress,
            tan_phi: friction_deg.to_radians().tan(),
            cohesion: c.cohesion,
            m: c.regularisation,
            mu_i: [c.mu_s, c.mu_2, c.i0, c.grain_diameter, c.grain_density.unwrap_or(density)],
        }
    }

    /// Apparent viscosity mu~ with `tau = 2 mu~ eps` at strain-rate norm `e` and pressure `p`,
    /// with `mu` the base viscosity (a material's, or the element's from an attribute).
    pub fn apparent(&self, mu: f64, e: f64, p: f64) -> f64 {
        match self.model {
            RheologyModel::Newtonian => mu,
            // Seed eq. 17: 2 mu~ = 2 mu + tau0 (1 - exp(-m |eps|)) / |eps|.
            RheologyModel::Bingham => mu + 0.5 * self.yield_stress * papanastasiou(self.m, e),
            // Eq. 17 with eq. 18's pressure-dependent yield stress.
            RheologyModel::Frictional => {
                let tau0 = self.cohesion + p.max(0.0) * self.tan_phi;
                mu + 0.5 * tau0 * papanastasiou(self.m, e)
            }
            // mu(I) (Jop, Forterre and Pouliquen 2006): |tau| = mu(I) p with the shear rate
            // gamma = 2 |eps| and I = gamma d / sqrt(p / rho_s), regularised like eq. 17.
            RheologyModel::MuI => {
                let [mu_s, mu_2, i0, d, rho_s] = self.mu_i;
                let p = p.max(0.0);
                let gamma = 2.0 * e;
                let i = if p > 0.0 { gamma * d / (p / rho_s).sqrt() } else { f64::INFINITY };
                let friction = if i.is_finite() { mu_s + (mu_2 - mu_s) * i / (i0 + i) } else { mu_2 };
                mu + 0.5 * friction * p * papanastasiou(self.m, e)
            }
        }
    }
}

/// `(1 - exp(-m e)) / e`, equal to `m` at `e = 0` (and accurate near it).
pub fn papanastasiou(m: f64, e: f64) -> f64 {
    let x = m * e;
    if x < 1e-8 { m * (1.0 - 0.5 * x) } else { -(-x).exp_m1() / e }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law(model: RheologyModel) -> Law {
        let c = RheologyConfig { model, regularisation: 1e4, ..Default::default() };
        Law::new(&c, 0.1, 50.0, 30.0, 2000.0)
    }

    #[test]
    fn bingham_stress_tends_to_yield_plus_viscous_in_simple_shear() {
        // Simple shear: eps_xy = gamma / 2, |eps| = gamma / 2, tau_xy = 2 mu~ eps_xy = mu~ gamma.
        let l = law(RheologyModel::Bingham);
        for gamma in [0.1, 1.0, 10.0] {
            let tau = l.apparent(0.1, gamma / 2.0, 0.0) * gamma;
            let exact = 50.0 + 0.1 * gamma;
            assert!((tau - exact).abs() < 1e-3 * exact, "gamma {gamma}: {tau} vs {exact}");
        }
        // At rest the apparent viscosity is finite: mu + tau0 m / 2.
        assert!((l.apparent(0.1, 0.0, 0.0) - (0.1 + 25.0 * 1e4)).abs() < 1e-6);
    }

    #[test]
    fn frictional_yield_grows_with_pressure_and_ignores_tension() {
        let l = law(RheologyModel::Frictional);
        let gamma = 1.0;
        let tau = |p: f64| l.apparent(0.0, gamma / 2.0, p) * gamma;
        let t = 30f64.to_radians().tan();
        assert!((tau(1000.0) - 1000.0 * t).abs() < 1e-3 * 1000.0 * t);
        assert_eq!(tau(-1000.0), 0.0);
    }

    #[test]
    fn mu_i_friction_lies_between_its_bounds() {
        let l = law(RheologyModel::MuI);
        let p = 1000.0;
        // Above the regularisation's scale (m |eps| >> 1) the friction is mu(I); below it the
        // stress is smoothed towards zero.
        for gamma in [1e-2, 1.0, 1e3, 1e6] {
            let ratio = l.apparent(0.0, gamma / 2.0, p) * gamma / p;
            assert!((0.38 - 1e-3..=0.64 + 1e-9).contains(&ratio), "gamma {gamma}: mu = {ratio}");
        }
        let slow = l.apparent(0.0, 1e-5, p) * 2e-5 / p;
        assert!(slow > 0.0 && slow < 0.38, "{slow}");
    }

    #[test]
    fn the_grain_density_of_mu_i_is_not_the_material_density() {
        let c = RheologyConfig { model: RheologyModel::MuI, grain_density: Some(2650.0), ..Default::default() };
        let l = Law::new(&c, 0.0, 0.0, 0.0, 1500.0);
        assert_eq!((l.density, l.mu_i[4]), (1500.0, 2650.0));
    }

    #[test]
    fn the_regularisation_is_smooth_at_zero() {
        let (a, b) = (papanastasiou(1e3, 0.0), papanastasiou(1e3, 1e-12));
        assert!((a - b).abs() < 1e-6 * a);
        assert!((papanastasiou(2.0, 1.0) - (1.0 - (-2.0f64).exp())).abs() < 1e-15);
    }
}
