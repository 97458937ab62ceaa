//! Accelerators for fixed-point iterations `x = H(x)` on an interface vector: pure linear
//! algebra, implemented once and reused by every iterated coupling.
//!
//! Notation (Degroote et al. 2009; preCICE; CoCoNuT): iteration k takes `x^k`, the block of
//! fields returns `x~^k = H(x^k)`, the residual is `r^k = x~^k - x^k`.
//! - constant relaxation: `x^{k+1} = x^k + omega r^k`;
//! - Aitken: `omega^k = -omega^{k-1} (r^{k-1} . (r^k - r^{k-1})) / |r^k - r^{k-1}|^2`, the first
//!   omega of a step being the last one, capped at `max_omega` (in the very first step,
//!   `max_omega`);
//! - IQN-ILS: least-squares model of the inverse Jacobian from the differences of residuals `V`
//!   and of outputs `W` (newest first, never across the first iteration of a step), reused from
//!   the last `reuse_steps` time steps: `x^{k+1} = x~^k + W a` with `a = argmin |V a + r^k|`,
//!   computed from an incrementally updated QR of the (scaled) `V`; nearly dependent columns are
//!   filtered (QR1: `|R_ii| < eps |R|_F`; QR2: a column whose part orthogonal to the newer ones
//!   is below `eps` of its norm), the number of columns is capped, and sub-vectors can be scaled
//!   by the norm of their values so that quantities of different size weigh alike. Without
//!   usable columns it relaxes with `initial_relaxation`.

use super::qr::{Qr, axpy, norm};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Which accelerator an iterated coupling uses, and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum AcceleratorConfig {
    /// Constant under-relaxation.
    Constant {
        /// Relaxation factor omega (0 < omega <= 1 is the usual range).
        omega: f64,
    },
    /// Aitken's dynamic relaxation.
    Aitken {
        /// Largest |omega|, and omega in the very first iteration.
        #[serde(default = "default_max_omega")]
        max_omega: f64,
    },
    /// Interface quasi-Newton with an inverse Jacobian from a least-squares model.
    IqnIls(IqnIlsConfig),
}

fn default_max_omega() -> f64 {
    0.5
}

/// Parameters of IQN-ILS (defaults follow preCICE's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IqnIlsConfig {
    /// Relaxation when no columns are available (first iteration of the first step).
    pub initial_relaxation: f64,
    /// Largest number of difference columns kept.
    pub max_columns: usize,
    /// Time steps whose columns are reused (0: only the current step's).
    pub reuse_steps: usize,
    /// Filter for nearly dependent columns.
    pub filter: Filter,
    /// Filter threshold.
    pub filter_eps: f64,
    /// Scale each sub-vector by the norm of its values at the first iteration of the step.
    pub scaling: bool,
}

impl Default for IqnIlsConfig {
    fn default() -> Self {
        Self {
            initial_relaxation: 0.1,
            max_columns: 100,
            reuse_steps: 10,
            filter: Filter::Qr2,
            filter_eps: 1e-2,
            scaling: true,
        }
    }
}

/// QR filters of IQN-ILS.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Filter {
    /// No filtering (a column exactly in the span is still skipped).
    None,
    /// Drop columns whose diagonal entry of R is below eps times the norm of R.
    Qr1,
    /// Drop a column whose part orthogonal to the newer columns is below eps of its norm.
    Qr2,
}

/// Why an acceleration step could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AccelError {
    /// The residual or the update is not finite.
    #[error("the coupling iteration produced a non-finite value (residual norm {0})")]
    NonFinite(f64),
    /// Vectors of different lengths.
    #[error("interface vector changed length from {expected} to {got}")]
    Length {
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
}

/// An accelerator: given the input `x` and output `x_tilde` of one iteration, proposes the
/// next input.
pub trait Accelerator: Send {
    /// Writes the next input into `next`.
    fn accelerate(&mut self, x: &[f64], x_tilde: &[f64], next: &mut Vec<f64>) -> Result<(), AccelError>;
    /// The time step ended (converged or not): keep or drop history.
    fn end_time_step(&mut self);
    /// Forget everything (for instance after the interface changed shape).
    fn reset(&mut self);
    /// Sizes of the sub-vectors (for per-field scaling); called before the first iteration of a
    /// step.
    fn set_blocks(&mut self, _blocks: &[usize]) {}
    /// Its state, for checkpoints.
    fn save(&self) -> Vec<u8>;
    /// Restores [`save`](Self::save)'s state.
    fn load(&mut self, bytes: &[u8]) -> Result<(), String>;
}

macro_rules! persist {
    () => {
        fn save(&self) -> Vec<u8> {
            postcard::to_allocvec(self).unwrap_or_default()
        }
        fn load(&mut self, bytes: &[u8]) -> Result<(), String> {
            *self = postcard::from_bytes(bytes).map_err(|e| e.to_string())?;
            Ok(())
        }
    };
}

impl AcceleratorConfig {
    /// The accelerator this configuration describes.
    pub fn build(&self) -> Box<dyn Accelerator> {
        match self {
            AcceleratorConfig::Constant { omega } => Box::new(Constant { omega: *omega }),
            AcceleratorConfig::Aitken { max_omega } => Box::new(Aitken::new(*max_omega)),
            AcceleratorConfig::IqnIls(c) => Box::new(IqnIls::new(c.clone())),
        }
    }

    /// Checks the parameters; returns the offending key and the reason.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        match self {
            AcceleratorConfig::Constant { omega } if !pos(*omega) || *omega > 2.0 => {
                Err(("omega", format!("{omega}: the relaxation factor must be in (0, 2]")))
            }
            AcceleratorConfig::Aitken { max_omega } if !pos(*max_omega) || *max_omega > 2.0 => {
                Err(("max_omega", format!("{max_omega}: must be in (0, 2]")))
            }
            AcceleratorConfig::IqnIls(c) => {
                if !pos(c.initial_relaxation) || c.initial_relaxation > 2.0 {
                    return Err(("initial_relaxation", format!("{}: must be in (0, 2]", c.initial_relaxation)));
                }
                if c.max_columns == 0 {
                    return Err(("max_columns", "0: at least one column is needed".into()));
                }
                if !(c.filter_eps.is_finite() && (0.0..1.0).contains(&c.filter_eps)) {
                    return Err(("filter_eps", format!("{}: must be in [0, 1)", c.filter_eps)));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// Constant relaxation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Constant {
    /// Relaxation factor.
    pub omega: f64,
}

impl Accelerator for Constant {
    fn accelerate(&mut self, x: &[f64], xt: &[f64], next: &mut Vec<f64>) -> Result<(), AccelError> {
        check(x, xt)?;
        next.clear();
        next.extend(x.iter().zip(xt).map(|(a, b)| a + self.omega * (b - a)));
        finite(next, x, xt)
    }
    fn end_time_step(&mut self) {}
    fn reset(&mut self) {}
    persist!();
}

/// Aitken's dynamic relaxation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Aitken {
    max_omega: f64,
    omega: f64,
    last_omega: Option<f64>,
    previous: Option<Vec<f64>>,
}

impl Aitken {
    /// With the given cap (and first-step factor).
    pub fn new(max_omega: f64) -> Self {
        Self { max_omega, omega: max_omega, last_omega: None, previous: None }
    }
}

impl Accelerator for Aitken {
    fn accelerate(&mut self, x: &[f64], xt: &[f64], next: &mut Vec<f64>) -> Result<(), AccelError> {
        check(x, xt)?;
        let r: Vec<f64> = xt.iter().zip(x).map(|(a, b)| a - b).collect();
        self.omega = match &self.previous {
            None => match self.last_omega {
                None => self.max_omega,
                Some(w) => w.signum() * w.abs().min(self.max_omega),
            },
            Some(rp) => {
                let dr: Vec<f64> = r.iter().zip(rp).map(|(a, b)| a - b).collect();
                let den = dr.iter().map(|v| v * v).sum::<f64>();
                if den > 0.0 {
                    -self.omega * rp.iter().zip(&dr).map(|(a, b)| a * b).sum::<f64>() / den
                } else {
                    self.omega
                }
            }
        };
        next.clear();
        next.extend(x.iter().zip(&r).map(|(a, ri)| a + self.omega * ri));
        self.previous = Some(r);
        finite(next, x, xt)
    }
    fn end_time_step(&mut self) {
        self.last_omega = Some(self.omega);
        self.previous = None;
    }
    fn reset(&mut self) {
        *self = Aitken::new(self.max_omega);
    }
    persist!();
}

/// IQN-ILS (see the module documentation).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IqnIls {
    c: IqnIlsConfig,
    /// Unscaled residual differences, newest first.
    v: Vec<Vec<f64>>,
    /// Output differences, newest first.
    w: Vec<Vec<f64>>,
    /// Columns contributed by each kept time step, newest first (the current step first).
    per_step: Vec<usize>,
    qr: Qr,
    /// Current scaling factors per entry (1 when scaling is off).
    scale: Vec<f64>,
    blocks: Vec<usize>,
    /// Residual and output of the previous iteration of this step.
    previous: Option<(Vec<f64>, Vec<f64>)>,
    first_of_step: bool,
}

impl IqnIls {
    /// A fresh accelerator.
    pub fn new(c: IqnIlsConfig) -> Self {
        Self {
            c,
            v: Vec::new(),
            w: Vec::new(),
            per_step: vec![0],
            qr: Qr::new(0),
            scale: Vec::new(),
            blocks: Vec::new(),
            previous: None,
            first_of_step: true,
        }
    }

    /// Number of difference columns in use.
    pub fn columns(&self) -> usize {
        self.qr.cols()
    }

    fn scaled(&self, v: &[f64]) -> Vec<f64> {
        v.iter().zip(&self.scale).map(|(a, s)| a * s).collect()
    }

    /// Scaling factors from the outputs' block norms.
    fn update_scale(&mut self, xt: &[f64]) {
        let n = xt.len();
        let blocks = if self.blocks.iter().sum::<usize>() == n { self.blocks.clone() } else { vec![n] };
        self.scale = vec![1.0; n];
        if !self.c.scaling {
            return;
        }
        let mut start = 0;
        for b in blocks {
            let nb = norm(&xt[start..start + b]);
            // A zero sub-vector would give an infinite weight: leave it unscaled.
            let f = if nb > 0.0 && nb.is_finite() { (b as f64).sqrt() / nb } else { 1.0 };
            self.scale[start..start + b].iter_mut().for_each(|s| *s = f);
            start += b;
        }
    }

    /// Rebuilds the QR from the stored columns (after the scaling changed), newest to oldest,
    /// dropping with QR2 a column nearly in the span of the newer ones.
    fn rebuild(&mut self) {
        let n = self.scale.len();
        self.qr = Qr::new(n);
        let eps = if self.c.filter == Filter::Qr2 { self.c.filter_eps } else { 0.0 };
        let (v, w) = (std::mem::take(&mut self.v), std::mem::take(&mut self.w));
        let old_steps = std::mem::take(&mut self.per_step);
        let mut k = 0;
        for count in old_steps {
            let mut kept = 0;
            for _ in 0..count {
                if v[k].len() == n && self.qr.push_back(&self.scaled(&v[k]), eps) {
                    self.v.push(v[k].clone());
                    self.w.push(w[k].clone());
                    kept += 1;
                }
                k += 1;
            }
            self.per_step.push(kept);
        }
        if self.per_step.is_empty() {
            self.per_step.push(0);
        }
        self.apply_qr1();
        self.enforce_cap();
    }

    /// QR1: drop columns with a small diagonal entry of R.
    fn apply_qr1(&mut self) {
        if self.c.filter != Filter::Qr1 {
            return;
        }
        loop {
            let limit = self.c.filter_eps * self.qr.norm_r();
            let Some(k) = self.qr.diagonal().iter().position(|d| d.abs() < limit) else { break };
            self.remove_column(k);
        }
    }

    fn remove_column(&mut self, k: usize) {
        self.qr.remove(k);
        self.v.remove(k);
        self.w.remove(k);
        let mut acc = 0;
        for s in self.per_step.iter_mut() {
            if k < acc + *s {
                *s -= 1;
                break;
            }
            acc += *s;
        }
    }

    fn enforce_cap(&mut self) {
        while self.qr.cols() > self.c.max_columns {
            let last = self.qr.cols() - 1;
            self.remove_column(last);
        }
    }
}

impl Accelerator for IqnIls {
    fn set_blocks(&mut self, blocks: &[usize]) {
        self.blocks = blocks.to_vec();
    }

    fn accelerate(&mut self, x: &[f64], xt: &[f64], next: &mut Vec<f64>) -> Result<(), AccelError> {
        check(x, xt)?;
        let n = x.len();
        if self.qr.rows() != n && !self.v.is_empty() {
            // The interface changed size: history is meaningless.
            self.reset();
        }
        let r: Vec<f64> = xt.iter().zip(x).map(|(a, b)| a - b).collect();
        if self.first_of_step {
            self.first_of_step = false;
            self.update_scale(xt);
            self.rebuild();
        } else if let Some((rp, xtp)) = &self.previous {
            let dv: Vec<f64> = r.iter().zip(rp).map(|(a, b)| a - b).collect();
            let dw: Vec<f64> = xt.iter().zip(xtp).map(|(a, b)| a - b).collect();
            let eps = if self.c.filter == Filter::Qr2 { self.c.filter_eps } else { 1e-14 };
            if self.qr.insert_front(&self.scaled(&dv), eps) {
                self.v.insert(0, dv);
                self.w.insert(0, dw);
                self.per_step[0] += 1;
                self.apply_qr1();
                self.enforce_cap();
            }
        }
        next.clear();
        if self.qr.cols() == 0 {
            next.extend(x.iter().zip(&r).map(|(a, ri)| a + self.c.initial_relaxation * ri));
        } else {
            let rhs: Vec<f64> = self.scaled(&r).iter().map(|v| -v).collect();
            let a = self.qr.solve(&rhs);
            next.extend_from_slice(xt);
            for (ak, wk) in a.iter().zip(&self.w) {
                axpy(*ak, wk, next);
            }
        }
        self.previous = Some((r, xt.to_vec()));
        finite(next, x, xt)
    }

    fn end_time_step(&mut self) {
        self.previous = None;
        self.first_of_step = true;
        // Keep the columns of the last `reuse_steps` steps (plus the current one, which is
        // about to become the newest old one).
        self.per_step.insert(0, 0);
        while self.per_step.len() > self.c.reuse_steps + 1 {
            let drop = self.per_step.pop().unwrap_or(0);
            for _ in 0..drop {
                self.v.pop();
                self.w.pop();
            }
        }
        // The factor is rebuilt (with fresh scaling) at the next step's first iteration.
    }

    fn reset(&mut self) {
        *self = IqnIls::new(self.c.clone()).with_blocks(&self.blocks);
    }
    persist!();
}

impl IqnIls {
    fn with_blocks(mut self, b: &[usize]) -> Self {
        self.blocks = b.to_vec();
        self
    }
}

fn check(x: &[f64], xt: &[f64]) -> Result<(), AccelError> {
    if x.len() != xt.len() {
        return Err(AccelError::Length { expected: x.len(), got: xt.len() });
    }
    Ok(())
}

fn finite(next: &[f64], x: &[f64], xt: &[f64]) -> Result<(), AccelError> {
    if next.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        let r: f64 = x.iter().zip(xt).map(|(a, b)| (b - a) * (b - a)).sum::<f64>().sqrt();
        Err(AccelError::NonFinite(r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Iterates x = H(x) with an accelerator until |r| < tol |x~| or max iterations.
    fn solve(acc: &mut dyn Accelerator, h: &dyn Fn(&[f64]) -> Vec<f64>, x0: &[f64], tol: f64) -> (Vec<f64>, usize) {
        let mut x = x0.to_vec();
        let mut next = Vec::new();
        for k in 1..=200 {
            let xt = h(&x);
            let r = norm(&xt.iter().zip(&x).map(|(a, b)| a - b).collect::<Vec<_>>());
            if r <= tol * norm(&xt) {
                return (xt, k);
            }
            acc.accelerate(&x, &xt, &mut next).unwrap();
            x = next.clone();
        }
        (x, 201)
    }

    /// A linear fixed-point map x = A x + b with one eigenvalue near -1.5, like a strongly
    /// added-mass coupling: plain iteration diverges, under-relaxation converges slowly.
    const A: [[f64; 3]; 3] = [[-1.5, 0.1, 0.0], [0.1, 0.5, 0.1], [0.0, 0.1, 0.3]];

    fn linear_map(x: &[f64]) -> Vec<f64> {
        let a = A;
        let b = [1.0, -2.0, 0.5];
        (0..3).map(|i| (0..3).map(|j| a[i][j] * x[j]).sum::<f64>() + b[i]).collect()
    }

    fn exact() -> Vec<f64> {
        // Solve (I - A) x = b.
        let mut m = A;
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = if i == j { 1.0 } else { 0.0 } - *v;
            }
        }
        let b = [1.0, -2.0, 0.5];
        // Cramer's rule on 3x3.
        let det = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det(m);
        (0..3)
            .map(|k| {
                let mut mk = m;
                for i in 0..3 {
                    mk[i][k] = b[i];
                }
                det(mk) / d
            })
            .collect()
    }

    #[test]
    fn iqn_ils_solves_a_linear_problem_in_n_plus_one_iterations() {
        // For a linear map in n unknowns, the least-squares model is exact after n differences.
        let mut acc = IqnIls::new(IqnIlsConfig { scaling: false, filter: Filter::None, ..Default::default() });
        let (x, k) = solve(&mut acc, &linear_map, &[0.0; 3], 1e-10);
        let e = exact();
        assert!(x.iter().zip(&e).all(|(a, b)| (a - b).abs() < 1e-8), "{x:?} vs {e:?}");
        assert!(k <= 3 + 2, "{k} iterations");
    }

    #[test]
    fn constant_relaxation_diverges_where_aitken_and_iqn_converge() {
        let (_, k) = solve(&mut Constant { omega: 1.0 }, &linear_map, &[0.0; 3], 1e-8);
        assert_eq!(k, 201, "plain iteration diverges (|lambda| > 1)");
        let (x, k) = solve(&mut Constant { omega: 0.5 }, &linear_map, &[0.0; 3], 1e-8);
        assert!(k < 201 && (x[0] - exact()[0]).abs() < 1e-5, "under-relaxation converges slowly ({k})");
        let (x, ka) = solve(&mut Aitken::new(0.5), &linear_map, &[0.0; 3], 1e-8);
        assert!(ka < k && (x[0] - exact()[0]).abs() < 1e-5, "Aitken {ka} vs constant {k}");
    }

    #[test]
    fn aitken_factor_follows_the_formula() {
        let mut a = Aitken::new(0.5);
        let mut next = Vec::new();
        // First iteration: omega = max_omega.
        a.accelerate(&[0.0], &[2.0], &mut next).unwrap();
        assert_eq!(next, vec![1.0]);
        // r0 = 2, r1 = (1.5 - 1) = 0.5: omega = -0.5 * 2 * (0.5 - 2) / (1.5^2) = 2/3.
        a.accelerate(&[1.0], &[1.5], &mut next).unwrap();
        assert!((next[0] - (1.0 + 2.0 / 3.0 * 0.5)).abs() < 1e-15);
        a.end_time_step();
        // Next step starts from the last omega (capped at 0.5).
        a.accelerate(&[0.0], &[1.0], &mut next).unwrap();
        assert_eq!(next, vec![0.5]);
    }

    #[test]
    fn reuse_of_past_steps_speeds_up_a_slowly_changing_problem() {
        // A sequence of linear problems with the same matrix and a drifting right-hand side:
        // with reuse, later steps converge in one or two iterations.
        let run = |reuse: usize| {
            let mut acc = IqnIls::new(IqnIlsConfig { reuse_steps: reuse, scaling: false, ..Default::default() });
            let mut total = 0;
            let mut x = vec![0.0; 3];
            for step in 0..10 {
                let shift = 0.1 * step as f64;
                let h = |y: &[f64]| {
                    let mut v = linear_map(y);
                    v[1] += shift;
                    v
                };
                let (xs, k) = solve(&mut acc, &h, &x, 1e-9);
                total += k;
                x = xs;
                acc.end_time_step();
            }
            total
        };
        let (with, without) = (run(8), run(0));
        assert!(with < without, "reuse {with} vs none {without}");
    }

    #[test]
    fn filters_drop_dependent_columns_and_the_cap_holds() {
        let mut acc = IqnIls::new(IqnIlsConfig {
            max_columns: 2,
            filter: Filter::Qr1,
            filter_eps: 1e-3,
            scaling: true,
            ..Default::default()
        });
        acc.set_blocks(&[2, 1]);
        let mut next = Vec::new();
        let mut x = vec![0.0; 3];
        for _ in 0..6 {
            let xt = linear_map(&x);
            acc.accelerate(&x, &xt, &mut next).unwrap();
            assert!(acc.columns() <= 2);
            x = next.clone();
        }
        // Zero sub-vector: scaling leaves it alone instead of dividing by zero.
        let mut z = IqnIls::new(IqnIlsConfig::default());
        z.set_blocks(&[2, 1]);
        z.accelerate(&[0.0, 0.0, 0.0], &[1.0, 1.0, 0.0], &mut next).unwrap();
        assert!(next.iter().all(|v| v.is_finite()));
        let bad = z.accelerate(&[0.0, 0.0, 0.0], &[f64::NAN, 1.0, 0.0], &mut next);
        assert!(matches!(bad, Err(AccelError::NonFinite(_))));
    }
}
