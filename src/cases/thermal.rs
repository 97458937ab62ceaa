//! Thermal validation cases (issue 5).

use crate::core::D2;
use crate::core::particles::Attr;
use crate::core::scene::Scene;
use std::path::Path;

/// The complementary error function: the Maclaurin series of erf below 2.5, the continued
/// fraction of erfc (modified Lentz) above; relative error below 1e-12 on [0, 6] (tested against
/// Abramowitz and Stegun's table), far below the discretisation errors it is compared with.
pub fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.5 {
        // Maclaurin series of erf.
        let (mut term, mut sum, mut n) = (x, x, 0.0);
        while term.abs() > 1e-17 * sum.abs() {
            n += 1.0;
            term *= -x * x / n;
            sum += term / (2.0 * n + 1.0);
        }
        1.0 - 2.0 / std::f64::consts::PI.sqrt() * sum
    } else {
        // Continued fraction (Lentz) for erfc.
        let mut f = x;
        let (mut c, mut d) = (x, 0.0);
        for k in 1..200 {
            let a = k as f64 / 2.0;
            d = 1.0 / (x + a * d);
            c = x + a / c;
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
    }
}

/// A 2D thermal-only scene of a solid strip `[0, length] x [0, 4h]` with unit properties.
fn strip(h: f64, length: f64, dt: f64, end: f64, theta: f64, boundary: &str) -> Result<Scene, String> {
    let text = format!(
        r#"
dim = 2
h = {h}
[time]
end = {end}
dt = {dt}
[output]
vtu = false
[remesh]
every = 1000000000
[materials.unit]
density = 1.0
heat_capacity = 1.0
conductivity = 1.0
temperature = 1.0
[[bodies]]
kind = "solid"
material = "unit"
box = {{ min = [{x0}, {x0}], max = [{x1}, {y1}] }}
[[fields]]
type = "thermal"
theta = {theta}
{boundary}
"#,
        x0 = -0.5 * h,
        x1 = length + 0.5 * h,
        y1 = 3.5 * h,
    );
    Scene::parse(Path::new("conduction.toml"), &text).map_err(|e| e.to_string())
}

/// 1D transient conduction: T = 2 held at x = 0 of a strip at T = 1, unit diffusivity. The
/// exact solution `T = 2 - erf(x / (2 sqrt(t)))` is the initial state at t0 = 0.01 (a smooth
/// start, so the time error is the scheme's and not the start's), run for 0.04 s. Returns the
/// root-mean-square nodal error against the exact solution at the end.
pub fn conduction_error(h: f64, dt: f64, theta: f64) -> Result<f64, String> {
    let (xs, t, t_end) = conduction(h, dt, theta)?;
    let sq: f64 = xs.iter().zip(&t).map(|(&x, &v)| (v - exact_conduction(x, t_end)).powi(2)).sum();
    Ok((sq / xs.len() as f64).sqrt())
}

/// The time error alone: root-mean-square difference from the same mesh run with a step
/// `reference_dt` (at least 16 times smaller), so the spatial error cancels.
pub fn conduction_time_error(h: f64, dt: f64, theta: f64, reference_dt: f64) -> Result<f64, String> {
    let (_, t, _) = conduction(h, dt, theta)?;
    let (_, r, _) = conduction(h, reference_dt, theta)?;
    let sq: f64 = t.iter().zip(&r).map(|(a, b)| (a - b).powi(2)).sum();
    Ok((sq / t.len() as f64).sqrt())
}

fn exact_conduction(x: f64, t: f64) -> f64 {
    1.0 + erfc(x / (2.0 * t.sqrt()))
}

/// The conduction run: node x, final T, final time.
fn conduction(h: f64, dt: f64, theta: f64) -> Result<(Vec<f64>, Vec<f64>, f64), String> {
    let (t0, span, length) = (0.01, 0.04, 2.0);
    let exact = exact_conduction;
    let boundary = format!(
        "[[fields.boundary]]\nkind = \"temperature\"\ntemperature = 2.0\nbox = {{ min = [{a}, -1.0], max = [{b}, 1.0] }}",
        a = -0.25 * h,
        b = 0.25 * h
    );
    let scene = strip(h, length, dt, span, theta, &boundary)?;
    let mut b = scene.build::<D2>(None).map_err(|e| e.to_string())?;
    let attr = Attr::<f64>::new("temperature");
    let xs: Vec<f64> = b.sim.world.particles.positions().iter().map(|p| p[0]).collect();
    for (i, t) in b.sim.world.particles.get_mut(&attr).map_err(|e| e.to_string())?.iter_mut().enumerate() {
        *t = exact(xs[i], t0);
    }
    while !b.sim.finished() {
        b.sim.step().map_err(|e| e.to_string())?;
    }
    let t = b.sim.world.particles.get(&attr).map_err(|e| e.to_string())?.to_vec();
    Ok((xs, t, t0 + b.sim.world.time))
}

/// Observed orders of convergence between successive errors at refinement ratio 2.
pub fn orders(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

/// The hot spot of `scenarios/hot_spot.toml` (or the same at rest when `at_rest`): the peak
/// temperature excess at the end, as a share of the initial 1 K, and the number of particles.
pub fn hot_spot(at_rest: bool) -> Result<(f64, usize), String> {
    let path = crate::tables::root().join("scenarios/hot_spot.toml");
    let mut text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    if at_rest {
        text = text.replace("velocity = [1.0, 0.0]", "velocity = [0.0, 0.0]");
    }
    let scene = Scene::parse(&path, &text).map_err(|e| e.to_string())?;
    let mut b = scene.build::<D2>(None).map_err(|e| e.to_string())?;
    while !b.sim.finished() {
        b.sim.step().map_err(|e| e.to_string())?;
    }
    let t = b.sim.world.particles.get(&Attr::<f64>::new("temperature")).map_err(|e| e.to_string())?;
    Ok((t.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)) - 300.0, t.len()))
}

/// The differentially heated cavity of `scenarios/heated_cavity.toml` at Rayleigh number `ra`
/// and spacing `L / n`, in units where L = rho = c_p = k = dT = 1 (so alpha = 1, nu = Pr = 0.71).
#[derive(Debug, Clone, PartialEq)]
pub struct CavityCase {
    /// Rayleigh number.
    pub ra: f64,
    /// Resolution: h = L / n.
    pub n: usize,
    /// Step in L^2 / alpha.
    pub dt: f64,
    /// End time in L^2 / alpha.
    pub end: f64,
    /// Fluid scheme.
    pub scheme: String,
    /// Bulk modulus in rho alpha^2 / L^2.
    pub bulk_modulus: f64,
    /// Extra keys for the fluid field (for instance `passes = 1`).
    pub fluid_extra: String,
}

impl CavityCase {
    /// The validation's defaults: the step `h / (2 u)` with `u = sqrt(Ra) / 4` (the particles move
    /// about h / 2 per step at a quarter of the buoyancy velocity scale), to t = 0.3 (0.2 from
    /// Ra = 1e5), monolithic, the bulk modulus of [`cavity_bulk_modulus`].
    pub fn new(ra: f64, n: usize) -> Self {
        Self {
            ra,
            n,
            dt: (0.5 / (n as f64 * 0.25 * ra.sqrt())).min(0.01),
            end: if ra >= 1e5 { 0.2 } else { 0.3 },
            scheme: "monolithic".into(),
            bulk_modulus: cavity_bulk_modulus(ra),
            fluid_extra: String::new(),
        }
    }

    /// The scene text.
    pub fn scene(&self) -> String {
        let Self { ra, n, dt, end, ref scheme, bulk_modulus, ref fluid_extra } = *self;
        let h = 1.0 / n as f64;
        let (a, b) = (0.5 * h, 1.0 - 0.5 * h);
        let (w0, w1) = (-1.5 * h, 1.0 + 1.5 * h);
        let beta = ra * 0.71;
        format!(
            r#"
dim = 2
h = {h}
gravity = [0.0, -1.0]
[time]
end = {end}
dt = {dt}
[output]
vtu = false
[remesh]
every = 1
alpha = 10.0
constant_count = true
[materials.fluid]
density = 1.0
viscosity = 0.71
heat_capacity = 1.0
conductivity = 1.0
thermal_expansion = {beta}
bulk_modulus = {bulk_modulus:e}
temperature = 300.5
[[bodies]]
kind = "fluid"
material = "fluid"
box = {{ min = [{a}, {a}], max = [{b}, {b}] }}
[[bodies]]
kind = "wall"
material = "fluid"
box = {{ min = [{w0}, {w0}], max = [{a}, {w1}] }}
[[bodies]]
kind = "wall"
material = "fluid"
box = {{ min = [{b}, {w0}], max = [{w1}, {w1}] }}
[[bodies]]
kind = "wall"
material = "fluid"
box = {{ min = [{a}, {w0}], max = [{b}, {a}] }}
[[bodies]]
kind = "wall"
material = "fluid"
box = {{ min = [{a}, {b}], max = [{b}, {w1}] }}
[[fields]]
type = "fluid"
scheme = "{scheme}"
quasi_incompressible = true
body_force_attribute = "buoyancy"
{fluid_extra}
[[fields]]
type = "thermal"
[[fields.boundary]]
name = "hot"
kind = "temperature"
on = "walls"
temperature = 301.0
box = {{ min = [-1.0, -1.0], max = [{q}, 2.0] }}
[[fields.boundary]]
name = "cold"
kind = "temperature"
on = "walls"
temperature = 300.0
box = {{ min = [{r}, -1.0], max = [2.0, 2.0] }}
[[couplers]]
type = "buoyancy"
reference_temperature = 300.5
"#,
            q = 0.25 * h,
            r = 1.0 - 0.25 * h,
        )
    }

    /// Runs the case; `png`: a picture of the final temperature field.
    pub fn run(&self, png: Option<&Path>) -> Result<Cavity, String> {
        cavity_text(&self.scene(), self.ra, self.n, png)
    }
}

/// The cavity's bulk modulus: 10 Ra in rho alpha^2 / L^2, at least 1e5. The pressure of a closed
/// cavity needs a finite one, and it sets the sound speed c = sqrt(10 Ra) against the largest
/// velocity, about 0.22 sqrt(Ra) (de Vahl Davis): a Mach number near 0.07 from Ra = 1e4 up (less
/// below). A fixed 1e5 let the flow compress at Ra = 1e6 (Mach 0.7): over the second half of a
/// run at L/40, Nu 7.66 against 7.86-7.87 with 1e6, 1e7 or 1e8 (docs/validation.md).
pub fn cavity_bulk_modulus(ra: f64) -> f64 {
    (10.0 * ra).max(1e5)
}

/// What a cavity run gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cavity {
    /// Mean Nusselt number of the hot wall (its heat flow over k dT).
    pub nu_hot: f64,
    /// Of the cold wall (minus its heat flow): equal to `nu_hot` at steady state.
    pub nu_cold: f64,
    /// `nu_hot` averaged over the last tenth of the run (by time). At Ra = 1e6 the flow does not
    /// settle: Nu wanders by about 0.6 % at L/40 and 0.1 % at L/80 (one standard deviation) about
    /// a mean that holds from t = 0.05 on, so the mean is the figure to compare. A longer window
    /// would catch the slow approach to steady state at low Ra (at Ra = 1e3, L/40, Nu still rises
    /// by 0.5 % from t = 0.2 to 0.3; the last tenth's mean is 0.03 % below the last value).
    pub nu_hot_mean: f64,
    /// `nu_cold` averaged the same way.
    pub nu_cold_mean: f64,
    /// Standard deviation of `nu_hot` over the last tenth.
    pub nu_hot_sd: f64,
    /// Particles.
    pub particles: usize,
    /// Steps.
    pub steps: u64,
    /// Wall time in s.
    pub seconds: f64,
    /// Relative change of the mesh area over the run.
    pub volume_change: f64,
}

/// Runs a cavity scene text (see [`CavityCase::scene`]).
pub fn cavity_text(text: &str, ra: f64, n: usize, png: Option<&Path>) -> Result<Cavity, String> {
    let scene = Scene::parse(Path::new("cavity.toml"), text).map_err(|e| e.to_string())?;
    let mut b = scene.build::<D2>(None).map_err(|e| e.to_string())?;
    let thermal = b.sim.fields.iter().position(|f| f.name() == "thermal").ok_or("no thermal field")?;
    let flows = |b: &crate::core::scene::build::Built<D2>| -> Result<(f64, f64), String> {
        let fig = b.sim.fields[thermal].figures();
        let q = |k: &str| fig.get(k).copied().ok_or(format!("no figure {k}"));
        Ok((q("heat_flow.hot")?, -q("heat_flow.cold")?))
    };
    let from = 0.9 * b.sim.time.end;
    let (mut hot, mut cold) = (WindowMean::new(from), WindowMean::new(from));
    let t0 = std::time::Instant::now();
    while !b.sim.finished() {
        let before = b.sim.world.time;
        b.sim.step().map_err(|e| e.to_string())?;
        if b.sim.world.time > from {
            let (q_hot, q_cold) = flows(&b)?;
            hot.add(before, b.sim.world.time, q_hot);
            cold.add(before, b.sim.world.time, q_cold);
        }
    }
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(p) = png {
        use crate::core::stream::{Frame, Header};
        let header = Header::of(&b.sim, "", &format!("heated cavity, Ra = {ra:.0e}, h = L/{n}"), seconds);
        crate::plot::snapshot(p, &Frame::particles(&b.sim, header), "temperature")?;
    }
    let (nu_hot, nu_cold) = flows(&b)?;
    let (Some((nu_hot_mean, nu_hot_sd)), Some((nu_cold_mean, _))) = (hot.finish(), cold.finish()) else {
        return Err(format!("the run stopped at t = {} before the last tenth of its time", b.sim.world.time));
    };
    Ok(Cavity {
        nu_hot,
        nu_cold,
        nu_hot_mean,
        nu_cold_mean,
        nu_hot_sd,
        particles: b.sim.world.particles.len(),
        steps: b.sim.world.step,
        seconds,
        volume_change: b.sim.volume() / b.sim.initial_volume - 1.0,
    })
}

/// The time-weighted mean and standard deviation of a quantity sampled at the end of each step,
/// over the part of the run from `from` on: a step is weighted by its time after `from` (a step
/// that crosses it counts only that part).
#[derive(Debug, Clone, Copy)]
struct WindowMean {
    from: f64,
    weight: f64,
    sum: f64,
    sum_sq: f64,
}

impl WindowMean {
    fn new(from: f64) -> Self {
        Self { from, weight: 0.0, sum: 0.0, sum_sq: 0.0 }
    }

    /// The value `x` at the end of the step from `t0` to `t1`.
    fn add(&mut self, t0: f64, t1: f64, x: f64) {
        let w = (t1 - t0.max(self.from)).max(0.0);
        self.weight += w;
        self.sum += w * x;
        self.sum_sq += w * x * x;
    }

    /// Mean and standard deviation; None when no step reached the window.
    fn finish(&self) -> Option<(f64, f64)> {
        (self.weight > 0.0).then(|| {
            let mean = self.sum / self.weight;
            (mean, (self.sum_sq / self.weight - mean * mean).max(0.0).sqrt())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::WindowMean;

    #[test]
    fn the_window_mean_weights_steps_by_their_time_inside_it() {
        let mut m = WindowMean::new(1.0);
        assert_eq!(m.finish(), None);
        m.add(0.0, 0.5, 100.0); // before the window: no weight
        m.add(0.5, 1.5, 2.0); // half inside
        m.add(1.5, 3.0, 4.0); // inside, three times the weight of the last
        let (mean, sd) = m.finish().unwrap();
        // Weights 0.5 and 1.5: mean (1 + 6) / 2, variance (0.5 * 4 + 1.5 * 16) / 2 - mean^2.
        assert!((mean - 3.5).abs() < 1e-15, "{mean}");
        assert!((sd - (13.0f64 - 12.25).sqrt()).abs() < 1e-12, "{sd}");
    }
}
