//! Coupling of fields: accelerators for iterated couplings (pure linear algebra on the
//! interface vector), their convergence measures, and the coupling graph that schedules fields
//! and couplers every step.

pub mod accel;
pub mod graph;
pub mod iterated;
pub mod qr;

pub use accel::{Accelerator, AcceleratorConfig, IqnIlsConfig};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How the size of a residual is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Measure {
    /// |r| <= tolerance.
    Absolute,
    /// |r| <= tolerance |x~| (x~ the iteration's output).
    Relative,
    /// |r| / sqrt(n) <= tolerance: independent of the number of interface values.
    Rms,
}

/// A convergence test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Convergence {
    /// How the residual is measured.
    pub measure: Measure,
    /// The limit.
    pub tolerance: f64,
}

impl Default for Convergence {
    fn default() -> Self {
        Self { measure: Measure::Relative, tolerance: 1e-5 }
    }
}

impl Convergence {
    /// Whether the residual `r` (with `reference` the output it is relative to) passes.
    pub fn met(&self, r: &[f64], reference: &[f64]) -> bool {
        let nr = qr::norm(r);
        match self.measure {
            Measure::Absolute => nr <= self.tolerance,
            Measure::Relative => nr <= self.tolerance * qr::norm(reference) || nr == 0.0,
            Measure::Rms => r.is_empty() || nr / (r.len() as f64).sqrt() <= self.tolerance,
        }
    }

    /// The measured value (for reports).
    pub fn value(&self, r: &[f64], reference: &[f64]) -> f64 {
        let nr = qr::norm(r);
        match self.measure {
            Measure::Absolute => nr,
            Measure::Relative => {
                let d = qr::norm(reference);
                if d > 0.0 { nr / d } else { nr }
            }
            Measure::Rms => {
                if r.is_empty() {
                    0.0
                } else {
                    nr / (r.len() as f64).sqrt()
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures() {
        let r = [3.0, 4.0];
        let x = [30.0, 40.0];
        assert!(Convergence { measure: Measure::Absolute, tolerance: 5.0 }.met(&r, &x));
        assert!(!Convergence { measure: Measure::Absolute, tolerance: 4.9 }.met(&r, &x));
        assert!(Convergence { measure: Measure::Relative, tolerance: 0.1 }.met(&r, &x));
        assert!(!Convergence { measure: Measure::Relative, tolerance: 0.09 }.met(&r, &x));
        let rms = Convergence { measure: Measure::Rms, tolerance: 3.6 };
        assert!(rms.met(&r, &x) && (rms.value(&r, &x) - 5.0 / 2f64.sqrt()).abs() < 1e-15);
    }
}
