//! Open boundaries: inlets that inject fluid particles at a prescribed velocity, and the domain
//! box that fluid particles leave for good (outflow).
//!
//! An inlet is a box the flow enters through, filled with rows of particles on the scene's
//! lattice (spacing h) that move at the inlet's velocity: the fluid sees their velocity as
//! prescribed (flag [`Flags::INLET`]), as at a moving wall, but they are fluid particles of the
//! inlet's material. A particle that passes the downstream face is released: it becomes an
//! ordinary fluid particle carried by the flow. Each time the newest row has moved h from where
//! it was born, a new row is born at the upstream face, so the box stays filled and the inflow
//! is `speed * face area` exactly. (Kratos' PFEM inlets work the same way: a layer of
//! prescribed particles that is renewed.)

use crate::math::{Dim, Vector};
use crate::particles::{Attr, Flags, ParticleId, Particles};
use serde::{Deserialize, Serialize};

/// An inlet and its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Inlet<D: Dim> {
    /// The particles still inside (their velocity is prescribed).
    pub particles: Vec<ParticleId>,
    /// The row born at the upstream face, h/2 inside.
    row: Vec<D::Point>,
    /// The prescribed velocity.
    velocity: D::Point,
    /// Flow axis and direction (+1 towards larger coordinates).
    axis: usize,
    sign: f64,
    /// Coordinate of the downstream face.
    exit: f64,
    /// How far the newest row has moved since it was born.
    newest: f64,
    h: f64,
    material: u16,
    /// Initial values of scalar attributes of the particles it injects.
    values: Vec<(String, f64)>,
    /// Particles injected so far (the initial fill not counted).
    pub injected: u64,
}

impl<D: Dim> Inlet<D> {
    /// An inlet over a box filled on the lattice of spacing `h` (`fill`: its points, as the
    /// scene fills bodies), with a velocity along one axis, injecting particles of
    /// `material` with scalar `values`. [`fill`](Self::fill) adds the initial particles.
    pub fn new(fill: &[D::Point], velocity: D::Point, h: f64, material: u16, values: Vec<(String, f64)>) -> Self {
        let axis = (0..D::N).max_by(|&a, &b| velocity[a].abs().total_cmp(&velocity[b].abs())).unwrap_or(0);
        let sign = if velocity[axis] < 0.0 { -1.0 } else { 1.0 };
        // Upstream-most and downstream-most rows of the fill.
        let along = |p: &D::Point| sign * p[axis];
        let first = fill.iter().map(along).fold(f64::INFINITY, f64::min);
        let last = fill.iter().map(along).fold(f64::NEG_INFINITY, f64::max);
        let row = fill.iter().filter(|p| along(p) < first + 0.25 * h).copied().collect();
        Self {
            particles: Vec::new(),
            row,
            velocity,
            axis,
            sign,
            exit: sign * (last + 0.5 * h),
            newest: 0.0,
            h,
            material,
            values,
            injected: 0,
        }
    }

    /// Adds the initial fill as inlet particles (before the fields register their attributes:
    /// the scene sets the velocity and values afterwards).
    pub fn fill(&mut self, particles: &mut Particles<D>, fill: &[D::Point]) -> std::ops::Range<usize> {
        let start = particles.len();
        for &p in fill {
            particles.add(p, Flags::FLUID | Flags::INLET, self.material);
        }
        self.particles = particles.ids()[start..].to_vec();
        start..particles.len()
    }

    /// The inlet's velocity.
    pub fn velocity(&self) -> D::Point {
        self.velocity
    }

    /// Moves the inlet's particles over a step of `dt` (before the fields: they see the
    /// velocity prescribed, as for walls, which are also moved first) and sets their velocity.
    pub fn prescribe(&self, particles: &mut Particles<D>, dt: f64) {
        let idx: Vec<usize> = self.particles.iter().filter_map(|&id| particles.index_of(id)).collect();
        for &i in &idx {
            particles.positions_mut()[i] += self.velocity * dt;
        }
        if let Ok(v) = particles.get_mut(&Attr::<D::Point>::new("velocity")) {
            for &i in &idx {
                v[i] = self.velocity;
            }
        }
    }

    /// After a step of `dt`: releases the particles that will pass the downstream face within
    /// the first half of the next step (of about `dt`: a particle is then free from half a
    /// step before to half a step after it crosses, on average when it crosses), and injects
    /// the rows born at the upstream face. Returns the indices of the new particles.
    pub fn renew(&mut self, particles: &mut Particles<D>, dt: f64) -> Vec<usize> {
        let (axis, sign) = (self.axis, self.sign);
        let exit = self.exit - 0.5 * self.velocity.length() * dt;
        self.particles.retain(|&id| match particles.index_of(id) {
            Some(i) if sign * particles.positions()[i][axis] > exit => {
                particles.flags_mut()[i].remove(Flags::INLET);
                false
            }
            Some(_) => true,
            None => false, // removed by the remesher
        });
        self.newest += self.velocity.length() * dt;
        let mut added = Vec::new();
        let dir = self.velocity * (1.0 / self.velocity.length().max(f64::MIN_POSITIVE));
        // (A relative slack: steps that add up to h in floating point may fall short of it.)
        while self.newest >= self.h * (1.0 - 1e-9) {
            self.newest = (self.newest - self.h).max(0.0);
            for &p in &self.row {
                added.push(particles.add(p + dir * self.newest, Flags::FLUID | Flags::INLET, self.material));
            }
        }
        if added.is_empty() {
            return added;
        }
        self.particles.extend(added.iter().map(|&i| particles.ids()[i]));
        if let Ok(v) = particles.get_mut(&Attr::<D::Point>::new("velocity")) {
            for &i in &added {
                v[i] = self.velocity;
            }
        }
        for (name, value) in &self.values {
            if let Ok(col) = particles.get_mut(&Attr::<f64>::named(name.clone())) {
                for &i in &added {
                    col[i] = *value;
                }
            }
        }
        self.injected += added.len() as u64;
        added
    }
}

/// The inlets and the domain of a scene, with their counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct OpenBoundaries<D: Dim> {
    /// Inlets.
    pub inlets: Vec<Inlet<D>>,
    /// Fluid particles outside this box (lower and upper corner) are removed after each step.
    pub domain: Option<(D::Point, D::Point)>,
    /// Fluid particles removed for leaving the domain.
    pub left_domain: u64,
}

impl<D: Dim> Default for OpenBoundaries<D> {
    fn default() -> Self {
        Self { inlets: Vec::new(), domain: None, left_domain: 0 }
    }
}

impl<D: Dim> OpenBoundaries<D> {
    /// Whether the scene has any.
    pub fn is_empty(&self) -> bool {
        self.inlets.is_empty() && self.domain.is_none()
    }

    /// Fluid particles outside the domain, to remove.
    pub fn outside(&self, particles: &Particles<D>) -> Option<Vec<bool>> {
        let (lo, hi) = self.domain?;
        let out: Vec<bool> = particles
            .positions()
            .iter()
            .zip(particles.flags())
            .map(|(p, f)| f.contains(Flags::FLUID) && (0..D::N).any(|k| p[k] < lo[k] || p[k] > hi[k]))
            .collect();
        out.iter().any(|&o| o).then_some(out)
    }

    /// Total number of particles injected.
    pub fn injected(&self) -> u64 {
        self.inlets.iter().map(|i| i.injected).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::D2;

    fn lattice(nx: usize, ny: usize, h: f64) -> Vec<[f64; 2]> {
        (0..ny).flat_map(|j| (0..nx).map(move |i| [(i as f64 + 0.5) * h, (j as f64 + 0.5) * h])).collect()
    }

    #[test]
    fn an_inlet_renews_its_rows_on_the_lattice_and_releases_what_passes_its_exit() {
        // A 3 h long inlet moving at +x, speed h per step: every step one row leaves and one
        // is born, on the same lattice lines.
        let h = 0.1;
        let fill: Vec<_> = lattice(3, 4, h).into_iter().map(|c| <D2 as Dim>::point(&c)).collect();
        let mut p = Particles::<D2>::new();
        let mut inlet = Inlet::<D2>::new(&fill, <D2 as Dim>::point(&[2.0, 0.0]), h, 0, Vec::new());
        inlet.fill(&mut p, &fill);
        assert_eq!(inlet.particles.len(), 12);
        for step in 1..=5 {
            inlet.prescribe(&mut p, 0.05);
            let added = inlet.renew(&mut p, 0.05);
            assert_eq!(added.len(), 4, "step {step}");
            assert_eq!(inlet.particles.len(), 12, "step {step}");
            for &i in &added {
                assert!((p.positions()[i][0] - 0.5 * h).abs() < 1e-12);
            }
            let released = p.flags().iter().filter(|f| !f.contains(Flags::INLET)).count();
            assert_eq!(released, 4 * step);
        }
        assert_eq!(inlet.injected, 20);
        // Every particle sits on the lattice x = (i + 1/2) h.
        for q in p.positions() {
            let i = q[0] / h - 0.5;
            assert!((i - i.round()).abs() < 1e-9, "{q:?}");
        }
    }

    #[test]
    fn fluid_particles_outside_the_domain_are_marked_walls_never() {
        let mut p = Particles::<D2>::new();
        p.add(<D2 as Dim>::point(&[0.5, 0.5]), Flags::FLUID, 0);
        p.add(<D2 as Dim>::point(&[1.5, 0.5]), Flags::FLUID, 0);
        p.add(<D2 as Dim>::point(&[1.5, 0.5]), Flags::WALL, 0);
        let ob = OpenBoundaries::<D2> {
            domain: Some((<D2 as Dim>::point(&[0.0, 0.0]), <D2 as Dim>::point(&[1.0, 1.0]))),
            ..Default::default()
        };
        assert_eq!(ob.outside(&p), Some(vec![false, true, false]));
    }
}
