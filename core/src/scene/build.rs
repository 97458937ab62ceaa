//! From a loaded scene to a ready simulation: particles filled into bodies, materials, fields
//! and couplers built for the scene's dimension, initial values, probes, the first mesh.

use super::errors::{SceneError, closest};
use super::geometry::{Geometry, fill};
use super::load::Scene;
use super::registry::FromAny;
use super::spec::BodyKind;
use crate::math::{Dim, Vector};
use crate::open_boundaries::{Inlet, OpenBoundaries};
use crate::particles::{Attr, AttrKind, Flags};
use crate::probes::Probe;
use crate::remesher::{RemeshConfig, Remesher};
use crate::simulation::{Motion, RemeshPolicy, Simulation, StepSize, TimeControl};
use crate::world::World;

/// A simulation with its probes.
pub struct Built<D: Dim> {
    /// The simulation, started (first mesh built).
    pub sim: Simulation<D>,
    /// The scene's probes, resolved.
    pub probes: Vec<Probe>,
}

impl Scene {
    /// Builds the simulation for dimension `D` (which must be the scene's). `shuffle` breaks
    /// ties in the schedule with a seed (test mode).
    pub fn build<D: Dim + FromAny<D>>(&self, shuffle: Option<u64>) -> Result<Built<D>, SceneError> {
        let s = &self.spec;
        assert_eq!(s.dim as usize, D::N, "build::<D> for the scene's dimension");
        let mut world = World::<D>::new(s.h);
        if let Some(g) = &s.gravity {
            world.gravity = D::point(g);
        }
        world.material_names = s.materials.keys().cloned().collect();
        world.materials = s.materials.values().cloned().collect();
        // Bodies.
        let mut ranges = Vec::new();
        let mut any_velocity = false;
        for (i, b) in s.bodies.iter().enumerate() {
            let p = format!("bodies[{i}]");
            let g = Geometry::from_shape(&b.shape(), &self.base_dir())
                .map_err(|e| self.error(&format!("{p}.mesh.file"), e))?;
            let g = g.ok_or_else(|| self.error(&p, "no shape"))?;
            let h = b.h.unwrap_or(s.h);
            let pts = fill::<D>(&g, h);
            if pts.is_empty() {
                return Err(self.error(
                    &p,
                    format!("no particle fits in this body at spacing h = {h} m (h is larger than the body)"),
                ));
            }
            let flags = match b.kind {
                BodyKind::Fluid => Flags::FLUID,
                BodyKind::Wall => Flags::WALL,
                BodyKind::Solid => Flags::SOLID,
            };
            let material = b
                .material
                .as_ref()
                .and_then(|m| world.material_names.iter().position(|n| n == m))
                .map_or(crate::particles::NO_MATERIAL, |m| m as u16);
            let start = world.particles.len();
            for q in pts {
                world.particles.add(q, flags, material);
            }
            ranges.push(start..world.particles.len());
            any_velocity |= b.velocity.is_some() || b.motion.is_some();
        }
        any_velocity |= s.regions.iter().any(|r| r.velocity.is_some());
        // Inlets: filled like fluid bodies, their particles flagged as inlet particles.
        let mut inlets = Vec::new();
        let mut inlet_ranges = Vec::new();
        for inlet in &s.inlets {
            let g = Geometry::Box { min: inlet.box_.min.clone(), max: inlet.box_.max.clone() };
            let pts = fill::<D>(&g, s.h);
            let material = world.material_names.iter().position(|n| *n == inlet.material).expect("checked") as u16;
            let values = inlet.values.iter().map(|(k, v)| (k.clone(), *v)).collect();
            let mut it = Inlet::<D>::new(&pts, D::point(&inlet.velocity), s.h, material, values);
            inlet_ranges.push(it.fill(&mut world.particles, &pts));
            inlets.push(it);
            any_velocity = true;
        }
        if s.mesh && world.particles.len() < D::V {
            return Err(self.error(
                "bodies",
                format!(
                    "{} particles cannot be meshed: a {}D scene needs at least {} (add bodies)",
                    world.particles.len(),
                    D::N,
                    D::V
                ),
            ));
        }
        // Fields and couplers.
        let ctx = self.build_ctx();
        let mut fields = Vec::new();
        for (i, f) in self.fields.iter().enumerate() {
            let any = f
                .config
                .build(&f.name, &ctx)
                .map_err(|e| self.error(&join(&format!("fields[{i}]"), &e.key), e.reason))?;
            fields.push(D::field(any).expect("built for the scene's dimension"));
        }
        let mut couplers = Vec::new();
        for (i, c) in self.couplers.iter().enumerate() {
            let any = c
                .config
                .build(&c.name, &ctx)
                .map_err(|e| self.error(&join(&format!("couplers[{i}]"), &e.key), e.reason))?;
            couplers.push(D::coupler(any).expect("built for the scene's dimension"));
        }
        let vel = Attr::<D::Point>::new("velocity");
        if any_velocity {
            world.particles.register(&vel).map_err(|e| self.error("bodies", e.to_string()))?;
        }
        // Remeshing and time.
        let (config, every) = match &s.remesh {
            Some(r) => (r.clone(), Some(r.every)),
            None => (RemeshConfig::default(), None),
        };
        let policy = RemeshPolicy { every, min_quality: s.remesh.as_ref().and_then(|r| r.min_quality), mesh: s.mesh };
        let mut remesher = Remesher::<D>::new(config, s.h).map_err(|e| self.error("remesh", e.to_string()))?;
        remesher.set_gravity(&world.gravity);
        let step = match (&s.time.dt, &s.time.adaptive) {
            (Some(dt), _) => StepSize::Fixed(*dt),
            (None, Some(a)) => {
                StepSize::Adaptive { initial: a.initial, min: a.min, max: a.max, safety: a.safety, growth: a.growth }
            }
            (None, None) => unreachable!("checked"),
        };
        let time = TimeControl { end: s.time.end, step, max_steps: s.time.max_steps };
        let mut sim = Simulation::new(world, fields, couplers, remesher, policy, time, shuffle)
            .map_err(|e| self.error("fields", e.to_string()))?;
        // Initial values (the fields have registered their columns now).
        for (i, b) in s.bodies.iter().enumerate() {
            let r = ranges[i].clone();
            self.set_values(&mut sim.world, &format!("bodies[{i}].values"), &b.values, |k| r.contains(&k))?;
            if let Some(v) = &b.velocity {
                let v = D::point(v);
                let col = sim.world.particles.get_mut(&vel).expect("registered");
                col[r.clone()].iter_mut().for_each(|x| *x = v);
            }
            if let Some(m) = &b.motion {
                let zero = D::Point::zero();
                let ids = sim.world.particles.ids()[r.clone()].to_vec();
                let origin = sim.world.particles.positions()[r.clone()].to_vec();
                sim.motions.push(Motion {
                    particles: ids,
                    origin,
                    velocity: m.velocity.as_ref().map_or(zero, |v| D::point(v)),
                    amplitude: m.amplitude.as_ref().map_or(zero, |v| D::point(v)),
                    frequency: m.frequency.unwrap_or(0.0),
                });
            }
        }
        for (i, (inlet, r)) in inlets.iter().zip(&inlet_ranges).enumerate() {
            let values = &s.inlets[i].values;
            self.set_values(&mut sim.world, &format!("inlets[{i}].values"), values, |k| r.contains(&k))?;
            let col = sim.world.particles.get_mut(&vel).expect("registered");
            col[r.clone()].iter_mut().for_each(|x| *x = inlet.velocity());
        }
        sim.open = OpenBoundaries {
            inlets,
            domain: s.domain.as_ref().map(|d| (D::point(&d.min), D::point(&d.max))),
            left_domain: 0,
        };
        for (i, reg) in s.regions.iter().enumerate() {
            let p = format!("regions[{i}]");
            let g = Geometry::from_shape(&reg.shape(), &self.base_dir())
                .map_err(|e| self.error(&format!("{p}.mesh.file"), e))?
                .expect("checked");
            let inside: Vec<bool> = sim.world.particles.positions().iter().map(|q| g.contains(q.coords())).collect();
            self.set_values(&mut sim.world, &format!("{p}.values"), &reg.values, |k| inside[k])?;
            if let Some(v) = &reg.velocity {
                let v = D::point(v);
                let col = sim.world.particles.get_mut(&vel).expect("registered");
                for (k, x) in col.iter_mut().enumerate() {
                    if inside[k] {
                        *x = v;
                    }
                }
            }
        }
        sim.start().map_err(|e| self.error("bodies", e.to_string()))?;
        let mut probes = Vec::new();
        for (i, ps) in s.probes.iter().enumerate() {
            let pr = Probe::resolve(ps, &sim).map_err(|e| {
                let (key, names, given) = match &ps.figure {
                    Some(f) => ("figure", crate::probes::figure_names(&sim), Some(f)),
                    None => {
                        let names = sim.world.particles.attributes().iter().map(|a| a.name.to_string()).collect();
                        ("attribute", names, ps.attribute.as_ref())
                    }
                };
                let sugg = given.and_then(|a| closest(a, names.iter().map(String::as_str)));
                self.error(&format!("probes[{i}].{key}"), e).suggest(sugg)
            })?;
            probes.push(pr);
        }
        Ok(Built { sim, probes })
    }

    fn set_values<D: Dim>(
        &self,
        world: &mut World<D>,
        path: &str,
        values: &std::collections::BTreeMap<String, f64>,
        select: impl Fn(usize) -> bool,
    ) -> Result<(), SceneError> {
        for (name, &v) in values {
            let attrs = world.particles.attributes();
            let known: Vec<String> = attrs.iter().map(|a| a.name.to_string()).collect();
            match attrs.iter().find(|a| a.name == name.as_str()).map(|a| a.kind) {
                Some(AttrKind::Scalar) => {
                    let col = world.particles.get_mut(&Attr::<f64>::named(name.clone())).expect("exists");
                    for (k, x) in col.iter_mut().enumerate() {
                        if select(k) {
                            *x = v;
                        }
                    }
                }
                Some(kind) => {
                    return Err(self.error(
                        &format!("{path}.{name}"),
                        format!("`{name}` is a {kind} attribute; only scalars can be set here"),
                    ));
                }
                None => {
                    return Err(self
                        .error(
                            &format!("{path}.{name}"),
                            format!(
                                "no field declares an attribute `{name}` (registered: {})",
                                if known.is_empty() { "none".into() } else { known.join(", ") }
                            ),
                        )
                        .suggest(closest(name, known.iter().map(String::as_str))));
                }
            }
        }
        Ok(())
    }
}

fn join(a: &str, b: &str) -> String {
    if b.is_empty() { a.to_string() } else { format!("{a}.{b}") }
}

impl Scene {
    /// The schedule of the scene's fields and couplers (built, not set up: no particles).
    pub fn schedule<D: Dim + FromAny<D>>(
        &self,
        shuffle: Option<u64>,
    ) -> Result<crate::coupling::graph::Schedule, SceneError> {
        use crate::coupling::graph::{IteratedCoupler, Node, NodeKind, Schedule};
        use crate::field::CouplingKind;
        let ctx = self.build_ctx();
        let mut nodes = Vec::new();
        for (i, f) in self.fields.iter().enumerate() {
            let any = f
                .config
                .build(&f.name, &ctx)
                .map_err(|e| self.error(&join(&format!("fields[{i}]"), &e.key), e.reason))?;
            let field = D::field(any).expect("built for the scene's dimension");
            nodes.push(Node { name: f.name.clone(), kind: NodeKind::Field, access: field.access() });
        }
        let mut iterated = Vec::new();
        for (i, c) in self.couplers.iter().enumerate() {
            let any = c
                .config
                .build(&c.name, &ctx)
                .map_err(|e| self.error(&join(&format!("couplers[{i}]"), &e.key), e.reason))?;
            let cp = D::coupler(any).expect("built for the scene's dimension");
            match cp.kind() {
                CouplingKind::Transfer => {
                    nodes.push(Node { name: c.name.clone(), kind: NodeKind::Transfer, access: cp.access() })
                }
                CouplingKind::Iterated(_) => {
                    iterated.push(IteratedCoupler { name: c.name.clone(), interface: cp.access().writes })
                }
            }
        }
        Schedule::build(nodes, iterated, shuffle)
            .map_err(|e| self.error(if self.couplers.is_empty() { "fields" } else { "couplers" }, e.to_string()))
    }
}
