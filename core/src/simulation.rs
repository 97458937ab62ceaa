//! The time loop of one simulation: step size, the coupling schedule (with iterated blocks),
//! prescribed wall motion, remeshing, divergence checks and the per-phase wall-time counters.

use crate::coupling::Accelerator;
use crate::coupling::graph::{IteratedCoupler, Node, NodeKind, Schedule, Stage};
use crate::field::{Coupler, CouplingKind, Field, FieldError, StepCtx, position};
use crate::math::{Dim, Vector};
use crate::mesh::total_measure;
use crate::open_boundaries::OpenBoundaries;
use crate::particles::{Attr, AttrKind, Flags, ParticleId};
use crate::remesher::{RemeshChange, RemeshError, RemeshReport, Remesher};
use crate::world::World;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Wall time by phase, in seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// Tessellation, alpha shape, insertion and removal.
    pub remesh: f64,
    /// Assembling systems (as fields report it).
    pub assemble: f64,
    /// Everything else fields do in `advance` (solving, updating).
    pub solve: f64,
    /// Coupling: transfers, gathering, scattering and accelerating interface vectors.
    pub couple: f64,
    /// Writing output.
    pub output: f64,
}

/// Iteration counts of one iterated coupling.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CouplingStats {
    /// Coupler name.
    pub name: String,
    /// Time steps iterated.
    pub steps: u64,
    /// Coupling iterations in all.
    pub iterations: u64,
    /// Most iterations in one step.
    pub max_iterations: usize,
    /// Steps that hit the iteration limit.
    pub unconverged: u64,
    /// Iterations of the last step.
    pub last: usize,
}

impl CouplingStats {
    /// Mean iterations per step.
    pub fn mean(&self) -> f64 {
        if self.steps == 0 { 0.0 } else { self.iterations as f64 / self.steps as f64 }
    }
}

/// Time control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimeControl {
    /// End time in s.
    pub end: f64,
    /// Fixed step, or adaptive.
    pub step: StepSize,
    /// Step limit.
    pub max_steps: Option<u64>,
}

/// How dt is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum StepSize {
    /// Always this step (the last one shortened to end exactly at `end`).
    Fixed(f64),
    /// The fields' smallest stable step times `safety`, within `[min, max]`, growing at most by
    /// `growth` per step.
    Adaptive {
        /// First step.
        initial: f64,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
        /// Safety factor.
        safety: f64,
        /// Growth limit.
        growth: f64,
    },
}

/// When to remesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RemeshPolicy {
    /// Every this many steps (`None`: never after the first mesh).
    pub every: Option<u64>,
    /// Also when an element's quality falls below this: one at or above it after the last
    /// remesh, or one that was not flat then and is now flat or inverted. (Elements already
    /// below it at the remesh do not count: a 3D Delaunay mesh always has slivers, and a
    /// lattice fill flat tetrahedra, so the worst element alone would remesh every step.)
    pub min_quality: Option<f64>,
    /// Whether there is a mesh at all.
    pub mesh: bool,
}

/// A prescribed motion of wall particles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion<P> {
    /// The particles moved.
    pub particles: Vec<ParticleId>,
    /// Their positions at t = 0.
    pub origin: Vec<P>,
    /// Constant velocity.
    pub velocity: P,
    /// Harmonic amplitude.
    pub amplitude: P,
    /// Harmonic frequency in Hz.
    pub frequency: f64,
}

impl<P: Vector> Motion<P> {
    /// Displacement at time t.
    pub fn displacement(&self, t: f64) -> P {
        self.velocity * t + self.amplitude * (2.0 * std::f64::consts::PI * self.frequency * t).sin()
    }
    /// Velocity at time t.
    pub fn speed(&self, t: f64) -> P {
        let w = 2.0 * std::f64::consts::PI * self.frequency;
        self.velocity + self.amplitude * (w * (w * t).cos())
    }
}

/// Why a simulation stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A field, coupler or accelerator failed.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// Remeshing failed.
    #[error("remeshing failed at step {step}, t = {time:.6e} s: {source}")]
    Remesh {
        /// Step.
        step: u64,
        /// Time.
        time: f64,
        /// Cause.
        source: RemeshError,
    },
    /// The adaptive step fell below its minimum.
    #[error(
        "step {step}, t = {time:.6e} s: the fields' stable time step {needed:.3e} s (limited by `{by}`) is below time.adaptive.min = {min:.3e} s"
    )]
    StepTooSmall {
        /// Step.
        step: u64,
        /// Time.
        time: f64,
        /// What was needed.
        needed: f64,
        /// Field that limited it.
        by: String,
        /// The minimum.
        min: f64,
    },
    /// The scene's fields cannot be scheduled.
    #[error(transparent)]
    Graph(#[from] crate::coupling::graph::GraphError),
}

enum NodeRef {
    Field(usize),
    Coupler(usize),
}

/// One simulation.
pub struct Simulation<D: Dim> {
    /// Particles, mesh, time.
    pub world: World<D>,
    /// Fields, in scene order.
    pub fields: Vec<Box<dyn Field<D>>>,
    /// Couplers, in scene order.
    pub couplers: Vec<Box<dyn Coupler<D>>>,
    /// The schedule.
    pub schedule: Schedule,
    node_ref: Vec<NodeRef>,
    iterated_coupler: Vec<usize>,
    accelerators: Vec<Box<dyn Accelerator>>,
    /// The remesher.
    pub remesher: Remesher<D>,
    /// When to remesh.
    pub remesh_policy: RemeshPolicy,
    /// Time control.
    pub time: TimeControl,
    /// Prescribed motions.
    pub motions: Vec<Motion<D::Point>>,
    /// Inlets and the outflow domain.
    pub open: OpenBoundaries<D>,
    /// Wall time by phase.
    pub times: PhaseTimes,
    /// Iterated couplings' counts.
    pub coupling: Vec<CouplingStats>,
    /// Per iterated coupling: the converged interface vector of the step before the last (for
    /// the linear predictor).
    pub interface_history: Vec<Option<Vec<f64>>>,
    /// Remeshes done (the initial mesh included).
    pub remeshes: u64,
    /// Last remesh's report.
    pub last_remesh: Option<RemeshReport>,
    /// Each element's quality right after the last remesh (with a `min_quality` policy).
    remeshed_quality: Vec<f64>,
    /// Domain measure of the first mesh.
    pub initial_volume: f64,
    /// Domain measure after the last step (computed once per step; streams and probes read it).
    pub volume_now: f64,
    /// Largest |V - V0| / V0 seen.
    pub max_volume_change: f64,
    /// Last step size.
    pub last_dt: f64,
    /// A time the next step must not pass (an output time), if any.
    pub stop_at: Option<f64>,
    /// The last step size before it was cut to land on an output or end time (the adaptive
    /// growth limit refers to it, so a cut step does not slow the following ones).
    pub last_free_dt: f64,
}

impl<D: Dim> Simulation<D> {
    /// Schedules the fields and couplers and sets them up (registering their columns); call
    /// [`start`](Self::start) after setting initial values.
    pub fn new(
        mut world: World<D>,
        mut fields: Vec<Box<dyn Field<D>>>,
        mut couplers: Vec<Box<dyn Coupler<D>>>,
        mut remesher: Remesher<D>,
        remesh_policy: RemeshPolicy,
        time: TimeControl,
        shuffle: Option<u64>,
    ) -> Result<Self, SimError> {
        world.zones = remesher.config().zones.clone();
        for f in fields.iter_mut() {
            f.setup(&mut world)?;
        }
        for c in couplers.iter_mut() {
            c.setup(&mut world)?;
        }
        remesher.set_mirrors(world.mirror_planes.clone());
        let mut nodes = Vec::new();
        let mut node_ref = Vec::new();
        for (i, f) in fields.iter().enumerate() {
            nodes.push(Node { name: f.name().to_string(), kind: NodeKind::Field, access: f.access() });
            node_ref.push(NodeRef::Field(i));
        }
        let mut iterated = Vec::new();
        let mut iterated_coupler = Vec::new();
        let mut accelerators = Vec::new();
        let mut coupling = Vec::new();
        for (i, c) in couplers.iter().enumerate() {
            match c.kind() {
                CouplingKind::Transfer => {
                    nodes.push(Node { name: c.name().to_string(), kind: NodeKind::Transfer, access: c.access() });
                    node_ref.push(NodeRef::Coupler(i));
                }
                CouplingKind::Iterated(s) => {
                    iterated.push(IteratedCoupler { name: c.name().to_string(), interface: c.access().writes });
                    iterated_coupler.push(i);
                    accelerators.push(s.accelerator.build());
                    coupling.push(CouplingStats { name: c.name().to_string(), ..Default::default() });
                }
            }
        }
        let schedule = Schedule::build(nodes, iterated, shuffle)?;
        let last_dt = match time.step {
            StepSize::Fixed(dt) => dt,
            StepSize::Adaptive { initial, .. } => initial,
        };
        let sim = Simulation {
            world,
            fields,
            couplers,
            schedule,
            node_ref,
            iterated_coupler,
            accelerators,
            remesher,
            remesh_policy,
            time,
            motions: Vec::new(),
            open: OpenBoundaries::default(),
            times: PhaseTimes::default(),
            interface_history: vec![None; coupling.len()],
            coupling,
            remeshes: 0,
            last_remesh: None,
            remeshed_quality: Vec::new(),
            initial_volume: 0.0,
            volume_now: 0.0,
            max_volume_change: 0.0,
            last_dt,
            stop_at: None,
            last_free_dt: last_dt,
        };
        Ok(sim)
    }

    /// Builds the first mesh.
    pub fn start(&mut self) -> Result<(), SimError> {
        if !self.remesh_policy.mesh {
            return Ok(());
        }
        self.remesh()?;
        self.initial_volume = self.world.mesh.total_measure(self.world.particles.positions());
        self.volume_now = self.initial_volume;
        Ok(())
    }

    /// Whether the run reached its end time or step limit.
    pub fn finished(&self) -> bool {
        self.world.time >= self.time.end * (1.0 - 1e-12) || self.time.max_steps.is_some_and(|m| self.world.step >= m)
    }

    /// The next step size.
    pub fn next_dt(&self) -> Result<f64, SimError> {
        Ok(self.cut(self.free_dt()?))
    }

    /// The step size the time control wants, before landing on output or end times.
    fn free_dt(&self) -> Result<f64, SimError> {
        Ok(match self.time.step {
            StepSize::Fixed(dt) => dt,
            StepSize::Adaptive { min, max, safety, growth, .. } => {
                let mut limit = f64::INFINITY;
                let mut by = String::from("(none)");
                for f in &self.fields {
                    if let Some(d) = f.stable_dt(&self.world) {
                        if d < limit {
                            limit = d;
                            by = f.name().to_string();
                        }
                    }
                }
                let want = (safety * limit).min(max).min(growth * self.last_free_dt);
                if want < min {
                    return Err(SimError::StepTooSmall {
                        step: self.world.step,
                        time: self.world.time,
                        needed: safety * limit,
                        by,
                        min,
                    });
                }
                want
            }
        })
    }

    /// The step size `dt` shortened to reach `end` or the next output time in whole steps of
    /// equal size: `left / ceil(left / dt)`, never below half of `dt`. Cutting only the last
    /// step leaves slivers (1e-3 of `dt` and less), and the PSPG time scale follows the step:
    /// the dam break's pressure spiked to -1e4 Pa in exactly the steps that wrote its frames.
    fn cut(&self, dt: f64) -> f64 {
        let left = self.time.end - self.world.time;
        let left = self.stop_at.map_or(left, |s| left.min(s - self.world.time)).max(0.0);
        if left == 0.0 || !left.is_finite() {
            return dt;
        }
        // One tolerance, 1e-9 of a step: a step within it of the distance left lands (no sliver
        // after it), and a step within it of dividing the distance is kept.
        let x = left / dt;
        let steps = (x - 1e-9).ceil().max(1.0);
        if steps == 1.0 {
            left
        } else if (x - steps).abs() <= 1e-9 {
            // `dt` divides the distance (a fixed step and output times on its multiples): it
            // stays exactly as given.
            dt
        } else {
            left / steps
        }
    }

    /// Advances one step.
    pub fn step(&mut self) -> Result<(), SimError> {
        let free = self.free_dt()?;
        let dt = self.cut(free);
        let ctx = StepCtx { time: self.world.time, dt, step: self.world.step, iteration: 0 };
        self.apply_motions(ctx.time + dt);
        for inlet in &self.open.inlets {
            inlet.prescribe(&mut self.world.particles, dt);
        }
        let stages = self.schedule.stages.clone();
        for st in &stages {
            match st {
                Stage::Single(n) => self.run_node(*n, &ctx)?,
                Stage::Iterated { coupler, members } => self.run_block(*coupler, members, &ctx)?,
            }
        }
        for f in self.fields.iter_mut() {
            f.end_step(&self.world);
        }
        self.world.time += dt;
        self.world.step += 1;
        self.last_dt = dt;
        self.last_free_dt = free;
        self.check_finite()?;
        // Particles that entered or left change the particle set: the mesh is rebuilt over it.
        let (renewed, before) = self.renew_open_boundaries(dt);
        if renewed || self.due_for_remesh() {
            self.remesh_from(before)?;
        }
        let v = self.world.mesh.total_measure(self.world.particles.positions());
        self.volume_now = v;
        if self.initial_volume > 0.0 {
            self.max_volume_change = self.max_volume_change.max((v - self.initial_volume).abs() / self.initial_volume);
        }
        Ok(())
    }

    fn run_node(&mut self, n: usize, ctx: &StepCtx) -> Result<(), SimError> {
        let t0 = Instant::now();
        match self.node_ref[n] {
            NodeRef::Field(i) => {
                let info = self.fields[i].advance(ctx, &mut self.world)?;
                let total = t0.elapsed().as_secs_f64();
                let asm = info.assemble_seconds.min(total);
                self.times.assemble += asm;
                self.times.solve += total - asm;
            }
            NodeRef::Coupler(i) => {
                self.couplers[i].transfer(ctx, &mut self.world)?;
                self.times.couple += t0.elapsed().as_secs_f64();
            }
        }
        Ok(())
    }

    /// Iterates a cycle until the interface converges (or the limit).
    fn run_block(&mut self, j: usize, members: &[usize], ctx: &StepCtx) -> Result<(), SimError> {
        let ci = self.iterated_coupler[j];
        let CouplingKind::Iterated(settings) = self.couplers[ci].kind() else { unreachable!("iterated stage") };
        let t0 = Instant::now();
        let interface: Vec<String> = self.couplers[ci].access().writes.iter().map(|a| a.name.to_string()).collect();
        // Restart every iteration from the state at the start of the step.
        let mut saved: Vec<String> = Vec::new();
        let mut moves = false;
        for &m in members {
            for w in &self.schedule.nodes[m].access.writes {
                if w.name == position().name {
                    moves = true;
                } else if !interface.contains(&w.name.to_string()) {
                    saved.push(w.name.to_string());
                }
            }
        }
        let snapshot = self.world.particles.snapshot(&saved, moves);
        let mut x = Vec::new();
        self.couplers[ci].gather(&self.world, &mut x);
        // Predictor: linear extrapolation from the last two converged interfaces.
        let converged_now = x.clone();
        if settings.extrapolate {
            if let Some(prev) = self.interface_history[j].as_ref().filter(|p| p.len() == x.len()) {
                for (xi, pi) in x.iter_mut().zip(prev) {
                    *xi = 2.0 * *xi - pi;
                }
            }
        }
        self.interface_history[j] = Some(converged_now);
        let blocks = self.couplers[ci].blocks(&self.world);
        self.accelerators[j].set_blocks(&blocks);
        let (mut xt, mut next, mut y) = (Vec::new(), Vec::new(), Vec::new());
        // The first iterate's monitored values are compared with those at the start of the step.
        let mut y_prev = Vec::new();
        self.couplers[ci].monitored(&self.world, &mut y_prev);
        let mut y_prev = Some(y_prev);
        let mut iterations = 0;
        let mut converged = false;
        self.times.couple += t0.elapsed().as_secs_f64();
        for k in 0..settings.max_iterations.max(1) {
            let tc = Instant::now();
            if k > 0 {
                self.world.particles.restore(&snapshot);
            }
            self.couplers[ci].scatter(&x, &mut self.world);
            self.times.couple += tc.elapsed().as_secs_f64();
            let it = StepCtx { iteration: k, ..*ctx };
            for &m in members {
                self.run_node(m, &it)?;
            }
            let tc = Instant::now();
            iterations = k + 1;
            self.couplers[ci].gather(&self.world, &mut xt);
            y.clear();
            self.couplers[ci].monitored(&self.world, &mut y);
            let r: Vec<f64> = xt.iter().zip(&x).map(|(a, b)| a - b).collect();
            let monitored_ok = y.is_empty()
                || y_prev.as_ref().is_some_and(|yp| {
                    let dy: Vec<f64> = y.iter().zip(yp).map(|(a, b)| a - b).collect();
                    settings.convergence.met(&dy, &y)
                });
            if settings.convergence.met(&r, &xt) && monitored_ok {
                converged = true;
                self.times.couple += tc.elapsed().as_secs_f64();
                break;
            }
            if k + 1 < settings.max_iterations {
                self.accelerators[j].accelerate(&x, &xt, &mut next).map_err(|e| FieldError::Diverged {
                    field: self.couplers[ci].name().to_string(),
                    step: ctx.step,
                    time: ctx.time,
                    reason: e.to_string(),
                })?;
                std::mem::swap(&mut x, &mut next);
            }
            y_prev = Some(y.clone());
            self.times.couple += tc.elapsed().as_secs_f64();
        }
        self.accelerators[j].end_time_step();
        let s = &mut self.coupling[j];
        s.steps += 1;
        s.iterations += iterations as u64;
        s.max_iterations = s.max_iterations.max(iterations);
        s.last = iterations;
        if !converged {
            s.unconverged += 1;
        }
        Ok(())
    }

    fn apply_motions(&mut self, t: f64) {
        if self.motions.is_empty() {
            return;
        }
        let vel = Attr::<D::Point>::new("velocity");
        for m in &self.motions {
            let (d, v) = (m.displacement(t), m.speed(t));
            for (k, id) in m.particles.iter().enumerate() {
                if let Some(i) = self.world.particles.index_of(*id) {
                    self.world.particles.positions_mut()[i] = m.origin[k] + d;
                    if let Ok(col) = self.world.particles.get_mut(&vel) {
                        col[i] = v;
                    }
                }
            }
        }
    }

    fn due_for_remesh(&self) -> bool {
        if !self.remesh_policy.mesh {
            return false;
        }
        if self.remesh_policy.every.is_some_and(|n| self.world.step % n == 0) {
            return true;
        }
        if let Some(q) = self.remesh_policy.min_quality {
            let mesh = &self.world.mesh;
            let pts = self.world.particles.positions();
            if pts.is_empty() {
                return false;
            }
            if mesh.elements.is_empty() || self.remeshed_quality.len() != mesh.elements.len() {
                // No element (remeshing may reconnect particles), or no record of this mesh (a
                // resumed run): the worst element decides, as 0 for no element.
                return mesh.quality_range(pts).0 < q;
            }
            return mesh
                .qualities(pts)
                .zip(&self.remeshed_quality)
                .any(|(now, &then)| (now < q && then >= q) || (now <= 0.0 && then > 0.0));
        }
        false
    }

    /// Removes the fluid particles that left the domain and lets the inlets release and inject
    /// theirs; tells the fields. Whether the particle set changed, and when that took no volume
    /// from the mesh (only particles in no element left, none entered) the mesh's measure
    /// before it.
    fn renew_open_boundaries(&mut self, dt: f64) -> (bool, Option<f64>) {
        if self.open.is_empty() {
            return (false, None);
        }
        let t0 = Instant::now();
        let mut change = RemeshChange::default();
        let mut before = None;
        if let Some(out) = self.open.outside(&self.world.particles) {
            let flags = self.world.particles.flags();
            if out.iter().zip(flags).all(|(&o, f)| !o || f.contains(Flags::ISOLATED)) {
                before = Some(self.world.mesh.total_measure(self.world.particles.positions()));
            }
            let ren = self.world.particles.remove(&out);
            self.open.left_domain += ren.removed.len() as u64;
            change.renumbering = Some(ren);
        }
        for inlet in &mut self.open.inlets {
            change.added.extend(inlet.renew(&mut self.world.particles, dt));
        }
        let changed = change.renumbering.is_some() || !change.added.is_empty();
        if changed {
            for f in self.fields.iter_mut() {
                f.on_remesh(&change, &mut self.world);
            }
        }
        self.times.remesh += t0.elapsed().as_secs_f64();
        (changed, before.filter(|_| change.added.is_empty()))
    }

    /// Remeshes now.
    pub fn remesh(&mut self) -> Result<(), SimError> {
        self.remesh_from(None)
    }

    /// Remeshes; `before` is the mesh's measure before the particle set changed, when the
    /// remesher cannot know it but the change took no volume with it (only particles in no
    /// element left the domain, none entered).
    fn remesh_from(&mut self, before: Option<f64>) -> Result<(), SimError> {
        let t0 = Instant::now();
        let out = self.remesher.remesh(&mut self.world.particles).map_err(|source| SimError::Remesh {
            step: self.world.step,
            time: self.world.time,
            source,
        })?;
        self.world.mesh = out.mesh;
        self.world.mesh_version += 1;
        self.remeshed_quality = match self.remesh_policy.min_quality {
            Some(_) => self.world.mesh.qualities(self.world.particles.positions()).collect(),
            None => Vec::new(),
        };
        self.remeshes += 1;
        match out.report.volume_change().or(before.map(|v| out.report.volume_after - v)) {
            Some(dv) => self.world.remeshed_volume += dv,
            None if self.remeshes > 1 => self.world.unmeasured_remeshes += 1,
            None => {}
        }
        if !out.change.added.is_empty() || out.change.renumbering.is_some() {
            for f in self.fields.iter_mut() {
                f.on_remesh(&out.change, &mut self.world);
            }
        }
        self.last_remesh = Some(out.report);
        self.times.remesh += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Stops with a diagnostic when a position or an attribute is not finite.
    fn check_finite(&self) -> Result<(), SimError> {
        let p = &self.world.particles;
        let diverged = |what: String| {
            SimError::Field(FieldError::Diverged {
                field: "(state)".into(),
                step: self.world.step,
                time: self.world.time,
                reason: what,
            })
        };
        if let Some(i) = p.positions().iter().position(|x| !x.is_finite()) {
            return Err(diverged(format!(
                "particle {} (id {}) has position {:?}",
                i,
                p.ids()[i],
                p.positions()[i].coords()
            )));
        }
        for a in p.attributes() {
            if a.kind == AttrKind::Index {
                continue;
            }
            if let Some(v) = p.values_f64(&a.name) {
                if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                    let i = if a.kind == AttrKind::Vector { k / D::N } else { k };
                    return Err(diverged(format!(
                        "attribute `{}` of particle {i} (id {}) is {}",
                        a.name,
                        p.ids()[i],
                        v[k]
                    )));
                }
            }
        }
        Ok(())
    }

    /// Domain measure now.
    pub fn volume(&self) -> f64 {
        total_measure::<D>(self.world.particles.positions(), &self.world.mesh.elements)
    }

    /// Number of particles with a flag.
    pub fn count(&self, flag: Flags) -> usize {
        self.world.particles.flags().iter().filter(|f| f.contains(flag)).count()
    }

    /// The accelerators' states (for checkpoints).
    pub fn accelerator_states(&self) -> Vec<Vec<u8>> {
        self.accelerators.iter().map(|a| a.save()).collect()
    }

    /// Restores accelerator states.
    pub fn load_accelerators(&mut self, states: &[Vec<u8>]) -> Result<(), String> {
        if states.len() != self.accelerators.len() {
            return Err(format!("{} accelerator states for {} couplings", states.len(), self.accelerators.len()));
        }
        for (a, s) in self.accelerators.iter_mut().zip(states) {
            a.load(s)?;
        }
        Ok(())
    }
}
