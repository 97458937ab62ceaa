//! The runtime `fluid` field: one step of the chosen scheme over the current mesh, free flight
//! of isolated particles, and the volume bookkeeping.

use crate::config::FluidConfig;
use crate::config::{
    Nonlinear, ONE_PASS_VISCOUS_NUMBER, Passes, PassesWord, PressureSolver, RheologyModel, Scheme, TimeIntegration,
};
use crate::element::{self, ElementInput};
use crate::fractional::Fractional;
use crate::monolithic::{Dofs, FIXED, Iterate, Local, NONE, System};
use crate::rheology::Law;
use crate::volume;
use pfem_core::field::{Access, Field, FieldError, StepCtx, StepInfo, position};
use pfem_core::math::{Dim, Vector};
use pfem_core::mesh::MirrorPlane;
use pfem_core::node_graph::{Graph, OrderMemory};
use pfem_core::particles::{Attr, Flags, ParticleId, carry_over};
use pfem_core::world::World;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Attribute: velocity in m/s.
pub const VELOCITY: &str = "velocity";
/// Attribute: pressure in Pa.
pub const PRESSURE: Attr<f64> = Attr::new("pressure");

/// BDF2 history attributes: the velocity at the start of the previous step and the displacement
/// over it.
struct VectorAttr(&'static str);
impl VectorAttr {
    fn with<D: Dim>(&self) -> Attr<D::Point> {
        Attr::new(self.0)
    }
}
const VELOCITY_PREVIOUS: VectorAttr = VectorAttr("velocity_previous");
const DISPLACEMENT_PREVIOUS: VectorAttr = VectorAttr("displacement_previous");

/// Particles the flow does not move: walls (fixed or with a prescribed motion) and solid bodies
/// (which only conduct heat, say); both are no-slip for the fluid.
const RIGID: Flags = Flags::WALL.union(Flags::SOLID);
/// Particles whose velocity is prescribed: rigid ones and fluid particles still in an inlet
/// (which the core moves, as it moves walls).
const PRESCRIBED: Flags = RIGID.union(Flags::INLET);

/// Why one attempt at a step failed (it is then retried as two half steps).
#[derive(Debug)]
enum Failure {
    Inverted(usize),
    NotConverged(f64),
    Solver(String),
    /// The explicit scheme cannot take the step.
    Unstable(String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Inverted(e) => write!(f, "element {e} turned inside out"),
            Failure::NotConverged(r) => write!(f, "the nonlinear iterations did not converge (last change {r:.3e})"),
            Failure::Solver(s) => write!(f, "linear solver: {s}"),
            Failure::Unstable(s) => write!(f, "{s}"),
        }
    }
}

/// The linear solver of one mesh and numbering.
enum Linear {
    Monolithic(Box<System>),
    Fractional(Box<Fractional>),
}

/// Everything built per mesh: numbering, element buffers, solver.
struct Cache {
    mesh_version: u64,
    dofs: Dofs,
    local: Local,
    linear: Linear,
}

/// The state of one attempt.
#[derive(Clone)]
struct State {
    x: Vec<[f64; 3]>,
    v: Vec<[f64; 3]>,
    p: Vec<f64>,
    /// The step before (BDF2 only).
    history: Option<History>,
    /// Free-slip walls: the fluid's velocity at their particles (which do not move with it),
    /// the inertia's history there (indexed by particle).
    slip: Option<Vec<[f64; 3]>>,
}

/// What BDF2 needs of the step before: its size, the velocity at its start and the
/// displacement over it. (The pressure needs none: see `ElementInput::p_start`.)
#[derive(Clone)]
struct History {
    dt: f64,
    v: Vec<[f64; 3]>,
    d: Vec<[f64; 3]>,
}

/// Variable-step BDF2 (or backward Euler without history): `dv/dt ~ (a0 v - hist) / dt` with
/// `hist = (1 + w) v_n - c v_(n-1)`, `w = dt / dt_prev`, `a0 = (1 + 2w) / (1 + w)`,
/// `c = w^2 / (1 + w)`; positions `a0 (x - x_n) = dt v + c (x_n - x_(n-1))`.
#[derive(Clone, Copy)]
struct Bdf {
    a0: f64,
    /// Weight of the current value in `hist` (`1 + w`).
    now: f64,
    /// Weight `c` of the previous value and of the previous displacement.
    c: f64,
}

impl Bdf {
    fn new(dt: f64, history: Option<&History>) -> Self {
        match history {
            Some(h) if h.dt > 0.0 => {
                let w = dt / h.dt;
                Self { a0: (1.0 + 2.0 * w) / (1.0 + w), now: 1.0 + w, c: w * w / (1.0 + w) }
            }
            _ => Self { a0: 1.0, now: 1.0, c: 0.0 },
        }
    }
}

/// The fluid field.
pub struct Fluid<D: Dim> {
    name: String,
    c: FluidConfig,
    laws: Vec<Law>,
    /// Per material: `1 / K` when quasi-incompressible (or explicit), else 0.
    inv_bulk: Vec<f64>,
    body: [f64; 3],
    /// The nodal body force of `body_force_attribute` this step (added to `body`).
    nodal_body: Option<Vec<[f64; 3]>>,
    /// Per particle this step: bit `k` set when its velocity component `k` alone is
    /// prescribed (a fluid particle on symmetry planes: zero along each plane's normal, two at
    /// the edge where two meet; a wall particle of a free-slip wall: along the wall's).
    on_plane: Vec<u8>,
    velocity_scale: f64,
    system: Option<Cache>,
    /// A void cache whose buffers the next one reuses.
    spare: Option<Cache>,
    /// The node graph the volume correction built this step, with its elements and node
    /// count: the solver takes it instead of building it again when its mesh is the same.
    volume_graph: Option<(Vec<D::Simplex>, Graph)>,
    /// The volume correction's last potential per unit source, by particle id (its next first
    /// guess).
    volume_guess: (Vec<ParticleId>, Vec<f64>),
    /// The symmetry planes, as the remesher also has them (set up from `c.symmetry`).
    mirrors: Vec<MirrorPlane>,
    elements: Vec<D::Simplex>,
    patterns: u64,
    /// The fractional step's pressure ordering, and, until the current mesh's is recorded
    /// (after its first factorisation), whether it reuses the last one.
    pressure_order: OrderMemory,
    order_pending: Option<bool>,
    /// Inner iterations of the fractional-step scheme (conjugate gradients, pressure).
    cg_iterations: u64,
    pressure_iterations: u64,
    /// Conjugate-gradient iterations inside the pressure iterations (`pressure_solver = "cg"`).
    pressure_cg_iterations: u64,
    assemble_seconds: f64,
    contacts: u64,
    /// Steps whose Newton iterations fell back to Picard.
    newton_fallbacks: u64,
    /// The fractional step iterates the splitting this step: its fixed passes failed.
    iterating: bool,
    /// Steps whose fixed passes failed and were retried iterated.
    iterated_retries: u64,
    /// The last attempt iterated the splitting (retried so, or `passes = "auto"` on a viscous
    /// step): a failure is not that of too few passes.
    attempt_iterated: bool,
    /// LU factorisations of the monolithic scheme (the other iterations reuse one).
    factorisations: u64,
    /// Monolithic patterns whose LU without pivoting met a vanishing pivot (then pivoted).
    pivoting_patterns: u64,
    /// Wall particles of free-slip walls in the last step.
    free_slip_particles: usize,
    /// Counters.
    steps: u64,
    iterations: u64,
    /// Iterations (or substeps) of the last step, for the monitor's time series.
    last_iterations: usize,
    cuts: u64,
    solver_volume_change: f64,
    /// Volume the correction has given back (removed, when positive) since the start.
    corrected_volume: f64,
    /// Wall time of the volume correction, s.
    correction_seconds: f64,
    /// Elements left out of a step (2D) or made flat for it (3D) because they collapsed.
    collapsed: u64,
    /// Size of the last step (BDF2).
    dt_prev: f64,
    _d: std::marker::PhantomData<D>,
}

impl<D: Dim> Fluid<D> {
    /// A fluid field from its configuration.
    pub fn new(name: &str, c: FluidConfig) -> Self {
        Self {
            name: name.to_string(),
            c,
            laws: Vec::new(),
            inv_bulk: Vec::new(),
            body: [0.0; 3],
            nodal_body: None,
            on_plane: Vec::new(),
            velocity_scale: 1e-3,
            system: None,
            spare: None,
            volume_graph: None,
            volume_guess: (Vec::new(), Vec::new()),
            mirrors: Vec::new(),
            elements: Vec::new(),
            patterns: 0,
            pressure_order: OrderMemory::default(),
            order_pending: None,
            cg_iterations: 0,
            pressure_iterations: 0,
            pressure_cg_iterations: 0,
            assemble_seconds: 0.0,
            contacts: 0,
            newton_fallbacks: 0,
            iterating: false,
            iterated_retries: 0,
            attempt_iterated: false,
            factorisations: 0,
            pivoting_patterns: 0,
            free_slip_particles: 0,
            steps: 0,
            iterations: 0,
            last_iterations: 0,
            cuts: 0,
            solver_volume_change: 0.0,
            corrected_volume: 0.0,
            correction_seconds: 0.0,
            collapsed: 0,
            dt_prev: 0.0,
            _d: std::marker::PhantomData,
        }
    }

    fn setup_err(&self, reason: impl Into<String>) -> FieldError {
        FieldError::Setup { field: self.name.clone(), reason: reason.into() }
    }

    fn velocity_attr() -> Attr<D::Point> {
        Attr::new(VELOCITY)
    }

    /// Stores the step's history in the particle attributes (isolated particles: their own
    /// flight), for the next BDF2 step.
    fn keep_history(&mut self, world: &mut World<D>, s0: &State, h: Option<&History>, meshed: &[bool], dt: f64) {
        let p = &mut world.particles;
        let n = p.len();
        let x1: Vec<D::Point> = p.positions().to_vec();
        let point = point::<D>;
        let pick = |i: usize| h.filter(|_| meshed[i]);
        let v: Vec<D::Point> = (0..n).map(|i| point(pick(i).map_or(&s0.v[i], |h| &h.v[i]))).collect();
        let d: Vec<D::Point> = (0..n)
            .map(|i| match pick(i) {
                Some(h) => point(&h.d[i]),
                None => x1[i] - point(&s0.x[i]),
            })
            .collect();
        p.get_mut(&VELOCITY_PREVIOUS.with::<D>()).expect("registered").copy_from_slice(&v);
        p.get_mut(&DISPLACEMENT_PREVIOUS.with::<D>()).expect("registered").copy_from_slice(&d);
        self.dt_prev = h.map_or(dt, |h| h.dt);
    }

    /// The symmetry planes (or free-slip walls) that apply at `x`, as (axis, offset, sign).
    fn planes_at<'a>(
        specs: &'a [crate::config::PlaneSpec],
        x: &'a [f64; 3],
    ) -> impl Iterator<Item = (usize, f64, f64)> + 'a {
        specs.iter().filter(|p| p.covers(x)).filter_map(|p| p.axis())
    }

    /// Per particle, the axes along which alone its velocity is prescribed (bit `k` for axis
    /// `k`): flowing particles on symmetry planes (within h / 4; every plane that holds them, so
    /// a particle on the edge of two keeps to both), and wall particles of one free-slip wall
    /// (on or behind its plane); a wall particle behind two walls of different axes stays
    /// no-slip (0: its whole velocity is prescribed).
    fn on_planes(&self, x: &[[f64; 3]], flags: &[Flags], world: &World<D>) -> Vec<u8> {
        (0..x.len())
            .map(|i| {
                // A quarter of the local spacing, as the remesher's mirror test.
                let h = world.spacing_at(&x[i][..D::N]);
                if !flags[i].intersects(PRESCRIBED) {
                    return self
                        .mirrors
                        .iter()
                        .filter(|m| m.holds(&x[i][..D::N], 0.25 * h))
                        .fold(0, |mask, m| mask | 1 << m.axis);
                }
                if !flags[i].contains(Flags::WALL) {
                    return 0;
                }
                let mut axes = Self::planes_at(&self.c.free_slip, &x[i])
                    .filter(|(k, o, sign)| sign * (x[i][*k] - o) <= 0.25 * h)
                    .map(|p| p.0);
                let Some(first) = axes.next() else { return 0 };
                if axes.all(|k| k == first) { 1 << first } else { 0 }
            })
            .collect()
    }

    /// The fluid's velocity at the particles of free-slip walls at the start of the step: the
    /// mean over the flowing particles they share an element with. (A wall particle has no
    /// history of its own: the fluid slides past it. Free slip means no normal gradient of the
    /// tangential velocity, so the neighbours' mean is second-order close.) Other particles: 0.
    fn slip_history(&self, world: &World<D>, v: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let flags = world.particles.flags();
        let mut sum = vec![[0.0; 3]; v.len()];
        let mut count = vec![0u32; v.len()];
        for el in &world.mesh.elements {
            let ids = el.as_ref();
            for &w in ids.iter().filter(|&&w| self.on_plane[w as usize] != 0 && flags[w as usize].contains(Flags::WALL))
            {
                for &f in ids.iter().filter(|&&f| !flags[f as usize].intersects(RIGID)) {
                    for k in 0..3 {
                        sum[w as usize][k] += v[f as usize][k];
                    }
                    count[w as usize] += 1;
                }
            }
        }
        sum.iter().zip(&count).map(|(s, &c)| if c > 0 { s.map(|x| x / c as f64) } else { [0.0; 3] }).collect()
    }

    /// The nodal viscosity and density other fields or couplers write, when configured.
    fn viscosity(&self, world: &World<D>) -> Nodal {
        let read = |a: &Option<String>| {
            let a = a.as_ref()?;
            world.particles.get(&Attr::<f64>::named(a.clone())).ok().map(|s| s.to_vec())
        };
        Nodal { mu: read(&self.c.viscosity_attribute), rho: read(&self.c.density_attribute) }
    }

    /// One attempt at a step of `dt` from `s0` over the current mesh.
    fn attempt(
        &mut self,
        world: &World<D>,
        elements: &[D::Simplex],
        flat: &[bool],
        s0: &State,
        dt: f64,
    ) -> Result<(State, usize), Failure> {
        let p = &world.particles;
        let (flags, mats) = (p.flags(), p.materials());
        // Rigid particles do not move with the flow; their velocity is prescribed whole, or only
        // along the normal of a free-slip wall.
        let rigid: Vec<bool> = flags.iter().map(|f| f.intersects(PRESCRIBED)).collect();
        let fixed: Vec<bool> = rigid.iter().zip(&self.on_plane).map(|(&r, &k)| r && k == 0).collect();
        let stale = self.elements.len() != elements.len();
        if stale || self.system.as_ref().is_none_or(|c| c.mesh_version != world.mesh_version) {
            // A remesh that changed nothing (the usual case between flips) keeps the pattern
            // and its symbolic factorisation.
            let dofs = Dofs::new::<D>(elements, &fixed, &self.on_plane);
            let same = self.system.as_ref().is_some_and(|c| c.dofs.index == dofs.index)
                && self.elements.as_slice() == elements;
            if same {
                self.system.as_mut().expect("cached").mesh_version = world.mesh_version;
            } else {
                let solver = |e: pfem_core::sparse::SparseError| Failure::Solver(e.to_string());
                let graph = match self.volume_graph.take() {
                    Some((els, g)) if els == elements && g.ptr.len() == p.len() + 1 => g,
                    _ => Graph::new::<D>(elements, p.len()),
                };
                // The last mesh's buffers are reused.
                let (old_local, old_system) = match self.system.take().or(self.spare.take()) {
                    Some(Cache { local, linear: Linear::Monolithic(sys), .. }) => (Some(local), Some(*sys)),
                    Some(Cache { local, .. }) => (Some(local), None),
                    None => (None, None),
                };
                let linear = match self.c.scheme {
                    Scheme::FractionalStep => {
                        let rank = self.pressure_order.rank(p.ids());
                        self.order_pending = Some(rank.is_some());
                        let cg = self.c.pressure_solver.uses_cg(D::N, dofs.pressures());
                        let fs = Fractional::new::<D>(elements, &dofs, graph, rank.as_deref(), cg).map_err(solver)?;
                        Linear::Fractional(Box::new(fs))
                    }
                    _ => Linear::Monolithic(Box::new(
                        System::new::<D>(elements, &dofs, &graph, old_system).map_err(solver)?,
                    )),
                };
                let local = match old_local {
                    Some(l) => l.resized::<D>(elements.len(), dofs.count),
                    None => Local::new::<D>(elements.len(), dofs.count),
                };
                self.system = Some(Cache { mesh_version: world.mesh_version, dofs, local, linear });
                self.elements = elements.to_vec();
                self.patterns += 1;
            }
        }
        let visc = self.viscosity(world);
        let cache = self.system.as_mut().expect("built");
        let (dofs, local) = (&cache.dofs, &mut cache.local);
        let mut assemble_seconds = 0.0;
        let n = p.len();
        let mut s = s0.clone();
        let meshed: Vec<bool> = (0..n).map(|i| dofs.index[i][D::N] != NONE).collect();
        let bdf = Bdf::new(dt, s0.history.as_ref());
        let hist = s0.history.as_ref();
        move_nodes::<D>(&mut s, s0, &meshed, &rigid, dt, bdf);
        let mut x = vec![0.0; dofs.count];
        let cg_tolerance = 1e-2 * self.c.tolerance;
        let nvel = dofs.velocity.len().max(1) as f64;
        let mut last = f64::INFINITY;
        let (body, stab) = (self.body, self.c.stabilisation);
        let tau_time = self.c.tau_time.unwrap_or(dt);
        let (laws, inv_bulk, nodal) = (&self.laws, &self.inv_bulk, self.nodal_body.as_deref());
        // The largest element viscous number nu dt / h^2 of the last assembly, h the element's
        // own size: the side of the square (cube) its measure splits into lattice cells (2 h^2
        // per triangle, 6 h^3 per tetrahedron), so a refinement zone's small elements count as
        // the viscous ones they are, and on a lattice fill h is the spacing that calibrated
        // ONE_PASS_VISCOUS_NUMBER (flat elements, which have no viscous term, are left out).
        // The bits of a non-negative f64 order as its values; tracked only for
        // `passes = "auto"`, which reads it, and a plain load first spares the shared line an
        // atomic write per element.
        let auto = self.c.passes() == Some(Passes::Word(PassesWord::Auto));
        let viscous = AtomicU64::new(0);
        let size_sq = |measure: f64| match D::N {
            2 => 2.0 * measure.abs(),
            _ => (6.0 * measure.abs()).powf(2.0 / 3.0),
        };
        let props = |e: usize, g: &element::Geometry, vk: &[[f64; 3]], pm: f64| -> ElementInput {
            let ids = elements[e].as_ref();
            let mut v_hist = [[0.0; 3]; 4];
            let mut motion = [None; 4];
            let mut p_start = [0.0; 4];
            let mut d_hist = [[0.0; 3]; 4];
            for (a, &v) in ids.iter().enumerate() {
                let v = v as usize;
                v_hist[a] = s0.v[v];
                p_start[a] = s0.p[v];
                if let Some(h) = hist {
                    for k in 0..3 {
                        v_hist[a][k] = bdf.now * s0.v[v][k] - bdf.c * h.v[v][k];
                        d_hist[a][k] = bdf.c * h.d[v][k] / dt;
                    }
                }
                if let Some(slip) = s0.slip.as_ref().filter(|_| rigid[v] && !fixed[v]) {
                    // The fluid sliding over a wall particle: its own history (BDF2 takes
                    // it as constant over the step before, first order there).
                    v_hist[a] = slip[v].map(|c| (bdf.now - bdf.c) * c);
                    motion[a] = Some(s0.v[v]);
                }
            }
            let (rho, mu, inv_bulk) = element_material::<D>(laws, inv_bulk, ids, flags, mats, visc.view(), g, vk, pm);
            if auto && !flat[e] {
                let number = (mu / rho * dt / size_sq(g.measure)).to_bits();
                if number > viscous.load(Ordering::Relaxed) {
                    viscous.fetch_max(number, Ordering::Relaxed);
                }
            }
            let body = element_body(body, nodal, ids, flags);
            let flat = flat[e];
            ElementInput {
                dt,
                a0: bdf.a0,
                rho,
                mu,
                inv_bulk,
                body,
                stab,
                tau_time,
                v_hist,
                motion,
                p_start,
                d_hist,
                flat,
            }
        };
        // Where a node ends the step at velocity `v` (Newton's Jacobian differentiates it).
        let position = |i: usize, v: &[f64; 3]| end_position::<D>(s0, rigid[i], dt, bdf, i, v);
        let mut newton = self.c.nonlinear == Nonlinear::Newton;
        // Newton's difference steps: velocities against the convergence test's scale,
        // pressures against rho |b| h.
        let pressure_scale = self.laws.iter().map(|l| l.density).fold(1.0, f64::max)
            * body.iter().map(|b| b * b).sum::<f64>().sqrt().max(1.0)
            * world.h;
        let scale = [self.velocity_scale, pressure_scale];
        // The first iteration factorises; later ones reuse that factorisation (chord
        // iterations) while they contract the change at least fourfold, else factorise again.
        let mut refactor = true;
        self.attempt_iterated = self.iterating || self.c.passes() == Some(Passes::Word(PassesWord::Iterate));
        for it in 1..=self.c.max_iterations {
            let ta = Instant::now();
            let iterate = Iterate { x0: &s0.x, x: &s.x, v: &s.v, p: &s.p, flat };
            // The fractional step adds each chunk of element matrices into its blocks as it is
            // computed (that time is the solve's).
            let mut scatter_seconds = 0.0;
            match &mut cache.linear {
                Linear::Fractional(fs) => {
                    debug_assert!(!newton, "the fractional step is Picard only (the configuration refuses Newton)");
                    fs.clear();
                    let mut sink = |first, k: &[f64]| {
                        let t = Instant::now();
                        fs.scatter::<D>(first, k);
                        scatter_seconds += t.elapsed().as_secs_f64();
                    };
                    local.assemble::<D, _>(elements, dofs, &s0.v, &iterate, props, Some(&mut sink))
                }
                Linear::Monolithic(_) if newton => {
                    local.assemble_newton::<D, _, _>(elements, dofs, &iterate, scale, refactor, position, props)
                }
                Linear::Monolithic(_) => local.assemble::<D, _>(elements, dofs, &s0.v, &iterate, props, None),
            }
            .map_err(Failure::Inverted)?;
            assemble_seconds += ta.elapsed().as_secs_f64() - scatter_seconds;
            gather_unknowns::<D>(dofs, &s, &mut x);
            match &mut cache.linear {
                Linear::Monolithic(sys) => sys.solve(local, &mut x, refactor, newton).map(|f| {
                    self.factorisations += u64::from(f);
                    self.pivoting_patterns += u64::from(sys.take_fallback());
                }),
                Linear::Fractional(fs) => {
                    let before = (fs.cg_iterations, fs.pressure_iterations, fs.pressure_cg_iterations);
                    let r = fs.solve::<D>(local, &mut x, cg_tolerance);
                    // Recorded once S has been factorised (a solve that failed before keeps the
                    // last order).
                    if let (Some(reused), Some((nodes, fill))) = (self.order_pending, fs.pressure_order()) {
                        let ids = nodes.iter().map(|&u| p.ids()[u as usize]).collect();
                        self.pressure_order.remember(ids, fill, reused);
                        self.order_pending = None;
                    }
                    self.cg_iterations += fs.cg_iterations - before.0;
                    self.pressure_iterations += fs.pressure_iterations - before.1;
                    self.pressure_cg_iterations += fs.pressure_cg_iterations - before.2;
                    r
                }
            }
            .map_err(|e| Failure::Solver(e.to_string()))?;
            let before = newton.then(|| (s.v.clone(), s.p.clone()));
            if newton {
                // The solve gave the update.
                add_unknowns::<D>(dofs, &s, &mut x);
            }
            let (mut dv2, mut v2) = (0.0, 0.0);
            for i in 0..n {
                let idx = dofs.index[i];
                if idx[D::N] == NONE {
                    continue;
                }
                for k in 0..D::N {
                    if idx[k] < FIXED {
                        let new = x[idx[k] as usize];
                        dv2 += (new - s.v[i][k]).powi(2);
                        v2 += new * new;
                        s.v[i][k] = new;
                    }
                }
                s.p[i] = x[idx[D::N] as usize];
            }
            move_nodes::<D>(&mut s, s0, &meshed, &rigid, dt, bdf);
            let scale = v2.sqrt().max(self.velocity_scale * nvel.sqrt());
            let previous = last;
            last = dv2.sqrt() / scale;
            refactor = !self.c.chord || last > 0.25 * previous;
            if it >= 3 && last > 1.0 && last > previous {
                // Diverging: no use iterating on.
                break;
            }
            if newton && it >= 2 && last > previous {
                // Newton's update grew: the residual is not smooth enough here (a yield stress
                // at rest, say). Back to the iterate before it, and Picard for the rest of the
                // step.
                (s.v, s.p) = before.expect("kept");
                move_nodes::<D>(&mut s, s0, &meshed, &rigid, dt, bdf);
                last = previous;
                newton = false;
                self.newton_fallbacks += 1;
                continue;
            }
            // Fixed passes, or one pass where viscosity does not dominate (`passes`), end the
            // step unless it is being retried iterated.
            let passes_done = !self.iterating
                && match self.c.passes() {
                    Some(Passes::Fixed(k)) => it == k,
                    Some(Passes::Word(PassesWord::Auto)) if it == 1 => {
                        let one = f64::from_bits(viscous.load(Ordering::Relaxed)) <= ONE_PASS_VISCOUS_NUMBER;
                        self.attempt_iterated = !one;
                        one
                    }
                    _ => false,
                };
            if last <= self.c.tolerance || passes_done {
                // The geometry the converged velocity gives must be valid too.
                if let Some(e) = element::first_inverted::<D, _>(elements, flat, &s.x) {
                    return Err(Failure::Inverted(e));
                }
                self.assemble_seconds += assemble_seconds;
                // A free-slip wall's particles slide in the solution only: they keep their
                // prescribed motion (a halved step starts from this state).
                for i in (0..n).filter(|&i| rigid[i]) {
                    if let Some(slip) = s.slip.as_mut().filter(|_| !fixed[i]) {
                        slip[i] = s.v[i];
                    }
                    s.v[i] = s0.v[i];
                }
                s.history = self.remember(s0, &s, dt);
                return Ok((s, it));
            }
        }
        self.assemble_seconds += assemble_seconds;
        Err(Failure::NotConverged(last))
    }

    /// Moves the fluid particles to give back the volume remeshing has created and not yet been
    /// given back (see [`crate::volume`]).
    fn give_back_volume(&mut self, world: &mut World<D>) {
        let debt = world.remeshed_volume - self.corrected_volume;
        // Once particles entered, or meshed fluid left, with a remesh, the remeshing's share is
        // not known whole: giving back part of it would drift.
        if debt == 0.0 || world.unmeasured_remeshes > 0 {
            return;
        }
        let t0 = Instant::now();
        let flags = world.particles.flags().to_vec();
        let active = active_elements::<D>(&world.mesh.elements, &flags);
        // Particles on a symmetry plane stay on it (found only when there are planes).
        let plane = (!self.mirrors.is_empty()).then(|| {
            let x: Vec<[f64; 3]> = world.particles.positions().iter().map(to_array::<D>).collect();
            self.on_planes(&x, &flags, world)
        });
        let free =
            |i: usize, c: usize| !flags[i].intersects(PRESCRIBED) && plane.as_ref().is_none_or(|p| p[i] & 1 << c == 0);
        let ids = world.particles.ids().to_vec();
        let (old_ids, old_guess) = std::mem::take(&mut self.volume_guess);
        let mut reuse = volume::Reuse { graph: None, guess: vec![0.0; ids.len()] };
        for (g, j) in old_guess.iter().zip(carry_over(&old_ids, &ids)) {
            if j != u32::MAX {
                reuse.guess[j as usize] = *g;
            }
        }
        let made =
            volume::give_back::<D>(&active, world.particles.positions_mut(), &flags, free, -debt, world.h, &mut reuse);
        self.volume_guess = (ids, reuse.guess);
        self.volume_graph = reuse.graph.map(|g| (active, g));
        self.corrected_volume -= made;
        self.correction_seconds += t0.elapsed().as_secs_f64();
    }

    /// What a failed step suggests: too long a step for the mesh to follow, or a viscosity the
    /// fractional step's splitting cannot handle.
    fn hint(&self, world: &World<D>, s0: &State, dt: f64) -> String {
        let mut out = String::new();
        let g = self.body.iter().map(|b| b * b).sum::<f64>().sqrt();
        // In local spacings (a refinement zone's where there is one).
        let spacing = |x: &[f64; 3]| world.spacing_at(&x[..D::N]);
        let cells =
            s0.v.iter()
                .zip(&s0.x)
                .map(|(v, x)| ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() * dt + 0.5 * g * dt * dt) / spacing(x))
                .fold(0.0, f64::max);
        let h_min = s0.x.iter().map(spacing).fold(world.h, f64::min);
        if cells > 0.5 {
            out += &format!(
                ". Particles move up to {cells:.1} particle spacings (h, or a refinement zone's) per step, more than the mesh (rebuilt once per step) can follow: lower dt or use an adaptive step"
            );
        }
        if self.c.scheme == Scheme::FractionalStep {
            // Largest viscous number nu dt / h^2 (h the smallest spacing in use), with a Bingham
            // law's plastic viscosity at rest.
            let worst = self
                .laws
                .iter()
                .map(|l| (l.viscosity + 0.5 * l.yield_stress * l.m) / l.density * dt / (h_min * h_min))
                .fold(0.0, f64::max);
            if worst > 1.0 {
                out += &format!(
                    ". The viscous number nu dt / h^2 reaches {worst:.1e}: the fractional step's splitting converges poorly when viscosity dominates; scheme = \"monolithic\" has no such limit"
                );
            }
        }
        out
    }

    /// The history the next step needs, when integrating with BDF2.
    fn remember(&self, s0: &State, s: &State, dt: f64) -> Option<History> {
        (self.c.time_integration == TimeIntegration::Bdf2).then(|| History {
            dt,
            v: s0.v.clone(),
            d: s.x.iter().zip(&s0.x).map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]]).collect(),
        })
    }

    /// The input of element `e` for the explicit scheme (velocities `ve` for the rheology).
    #[allow(clippy::too_many_arguments)] // the element's state, each used once
    fn explicit_input(
        &self,
        world: &World<D>,
        visc: NodalRef<'_>,
        ids: &[u32],
        g: &element::Geometry,
        ve: &[[f64; 3]],
        p: &[f64],
        dt: f64,
    ) -> ElementInput {
        let pt = &world.particles;
        let pm = ids.iter().map(|&v| p[v as usize]).sum::<f64>() / D::V as f64;
        let (rho, mu, inv_bulk) =
            element_material::<D>(&self.laws, &self.inv_bulk, ids, pt.flags(), pt.materials(), visc, g, ve, pm);
        ElementInput {
            dt,
            a0: 1.0,
            rho,
            mu,
            inv_bulk,
            body: element_body(self.body, self.nodal_body.as_deref(), ids, pt.flags()),
            stab: self.c.stabilisation,
            tau_time: self.c.tau_time.unwrap_or(dt),
            v_hist: [[0.0; 3]; 4],
            motion: [None; 4],
            p_start: [0.0; 4],
            d_hist: [[0.0; 3]; 4],
            flat: false,
        }
    }

    /// The explicit scheme's stability limit over `elements` at positions `x` and pressures
    /// `p` (the rheology taken at rest).
    #[allow(clippy::too_many_arguments)] // the state the limit depends on, each used once
    fn explicit_limit(
        &self,
        world: &World<D>,
        elements: &[D::Simplex],
        flat: &[bool],
        x: &[[f64; 3]],
        p: &[f64],
        visc: NodalRef<'_>,
        vmax: f64,
        dt: f64,
    ) -> f64 {
        crate::explicit::limit::<D, _>(elements, flat, x, vmax, |e| {
            let ids = elements[e].as_ref();
            let g = element::geometry::<D>(&element::gather::<D>(ids, x)[..D::V]);
            self.explicit_input(world, visc, ids, &g, &[[0.0; 3]; 4][..D::V], p, dt)
        })
    }

    /// The explicit scheme over `dt`, in as many equal sub-steps as its stability limit needs
    /// (on the current mesh): the iterations reported are the sub-steps.
    fn explicit(
        &mut self,
        world: &World<D>,
        elements: &[D::Simplex],
        flat: &[bool],
        s0: &State,
        dt: f64,
    ) -> Result<(State, usize), Failure> {
        let pt = &world.particles;
        let fixed: Vec<bool> = pt.flags().iter().map(|f| f.intersects(PRESCRIBED)).collect();
        let meshed = meshed_nodes::<D>(elements, pt.len());
        let bulk_viscosity = self.c.bulk_viscosity;
        let plane = &self.on_plane;
        let stepper =
            crate::explicit::Explicit::<D> { elements, flat, fixed: &fixed, meshed: &meshed, plane, bulk_viscosity };
        let mut s = s0.clone();
        // The fluid's velocity: the particles', except along a free-slip wall at its particles
        // (the fluid's sliding there, carried from one sub-step to the next).
        let mut u = s0.v.clone();
        if let Some(slip) = &s0.slip {
            for i in (0..u.len()).filter(|&i| stepper.sliding(i)) {
                for k in (0..D::N).filter(|&k| plane[i] & 1 << k == 0) {
                    u[i][k] = slip[i][k];
                }
            }
        }
        let visc = self.viscosity(world);
        let visc = visc.view();
        let vmax = u.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f64::max);
        let lim = self.explicit_limit(world, elements, flat, &s.x, &s.p, visc, vmax, dt);
        let count = if lim.is_finite() && lim > 0.0 { (dt / lim).ceil().max(1.0) as usize } else { 1 };
        if count > MAX_SUBSTEPS {
            return Err(Failure::Unstable(format!(
                "the explicit step {dt:.3e} s needs {count} sub-steps of the stability limit {lim:.3e} s (at most {MAX_SUBSTEPS}); lower dt or the bulk modulus"
            )));
        }
        let h = dt / count as f64;
        for _ in 0..count {
            let next = stepper
                .step(&s.x, &s.v, &u, &s.p, h, |e, g, ve| {
                    self.explicit_input(world, visc, elements[e].as_ref(), g, ve, &s.p, h)
                })
                .map_err(Failure::Inverted)?;
            if let Some(e) = element::first_inverted::<D, _>(elements, flat, &next.x) {
                return Err(Failure::Inverted(e));
            }
            let finite = |v: &[[f64; 3]]| v.iter().all(|v| v.iter().all(|c| c.is_finite()));
            if !finite(&next.u) || next.p.iter().any(|p| !p.is_finite()) {
                return Err(Failure::NotConverged(f64::NAN));
            }
            u = next.u;
            s = State { x: next.x, v: next.v, p: next.p, history: None, slip: None };
        }
        s.slip = s0.slip.as_ref().map(|_| u);
        Ok((s, count))
    }

    /// A step of `dt`, halved on failure at most `cuts_left` times. An element that inverts
    /// after starting the attempt as a sliver (below [`collapsed`]; a collapse the next remesh
    /// would flip away) is left out of the rest of the step instead and the step retried (a
    /// tetrahedron is kept as flat, see [`element::flat`], by every scheme). `flat` flags the
    /// elements.
    fn advance_from(
        &mut self,
        world: &World<D>,
        elements: &mut Vec<D::Simplex>,
        flat: &mut Vec<bool>,
        s0: &State,
        dt: f64,
        cuts_left: u32,
    ) -> Result<(State, usize), Failure> {
        loop {
            let tried = if self.c.scheme == Scheme::Explicit {
                self.explicit(world, elements, flat, s0, dt)
            } else {
                self.attempt(world, elements, flat, s0, dt)
            };
            return match tried {
                Ok(r) => Ok(r),
                Err(Failure::Inverted(e)) if element::quality::<D>(elements[e].as_ref(), &s0.x) < collapsed::<D>() => {
                    if D::N == 3 {
                        flat[e] = true;
                    } else {
                        elements.remove(e);
                        flat.remove(e);
                    }
                    self.collapsed += 1;
                    continue;
                }
                // Halving cannot help a step refused for its sub-step count (the halves need as
                // many sub-steps together): stop at once with the diagnostic.
                Err(e @ Failure::Unstable(_)) => Err(e),
                // Fixed passes fail where the splitting error is large (a viscous number well
                // above 1, a step from a pressure far off: the momentum is solved with the last
                // pressure); iterated, the step is the monolithic one. Retried so before halving.
                Err(_) if self.c.passes().is_some() && !self.attempt_iterated => {
                    self.iterating = true;
                    self.iterated_retries += 1;
                    let r = self.advance_from(world, elements, flat, s0, dt, cuts_left);
                    self.iterating = false;
                    r
                }
                Err(e) if cuts_left == 0 => Err(e),
                Err(_) => {
                    self.cuts += 1;
                    let (mid, i1) = self.advance_from(world, elements, flat, s0, 0.5 * dt, cuts_left - 1)?;
                    let (end, i2) = self.advance_from(world, elements, flat, &mid, 0.5 * dt, cuts_left - 1)?;
                    Ok((end, i1 + i2))
                }
            };
        }
    }
}

/// The elements with a velocity to solve for: those with a particle whose velocity is not
/// prescribed.
fn active_elements<D: Dim>(elements: &[D::Simplex], flags: &[Flags]) -> Vec<D::Simplex> {
    elements.iter().filter(|s| s.as_ref().iter().any(|&v| !flags[v as usize].intersects(PRESCRIBED))).copied().collect()
}

/// Quality (smallest height over longest edge) at the start of a step below which an element that
/// inverts during the step counts as collapsed: a triangle is dropped (the hole it leaves is
/// conforming), a tetrahedron is treated as flat for the rest of the step (see [`element::flat`]),
/// instead of halving the step. Halving only postpones such an element's inversion (the next remesh
/// replaces it) at the cost of the step twice over. The 3D lattice fill makes slivers everywhere:
/// on the 3D dam break (`scenarios/dam_break_3d.toml`, to 0.3 s) the step was halved 81 times in
/// 125 steps at 0.05, every time for a tetrahedron that started below 0.2 (67 below 0.1); 34
/// halvings at 0.1, 1 at 0.2 (26 s -> 21 s -> 20 s, one run each); the fronts against Martin and
/// Moyce at T = 0.83 / 1.22, over the step safeties 0.45 / 0.5 / 0.55, move from +15.0-15.1 /
/// +17.6-18.7 % to +15.5-15.6 / +18.2-19.9 % (systematic, about +0.5 and +0.9 % on the means,
/// likely because a flat step drops a sliver's viscous and PSPG terms; at T = 2.00 the scatter,
/// 12-19 %, hides any shift), still inside the band (at most 20 % ahead); the largest
/// volume change 1.07 % -> 0.88 %. Each collapse retries the whole step (211 on that run, about as
/// many as at 0.05). A regular tetrahedron has 0.82, a lattice cube's corner tetrahedron 0.41. 2D
/// halved no step there.
fn collapsed<D: Dim>() -> f64 {
    if D::N == 3 { 0.2 } else { 0.05 }
}

/// The unit normal (from the wall particle towards the path) of the first wall particle that
/// the straight path `a -> b` approaches within `reach` of, if any: at the path's closest point
/// to it, or at `a` when `a` is within reach already (a particle touching a wall particle then
/// slides around it: a path along that normal's tangent does not approach it). Isolated
/// particles are few, so a scan over the wall particles is cheap enough.
fn wall_contact<D: Dim>(walls: &[D::Point], a: &D::Point, b: &D::Point, reach: f64) -> Option<D::Point> {
    let d = *b - *a;
    let len2 = d.norm_sq();
    let mut best: Option<(f64, D::Point)> = None;
    for w in walls {
        let towards = (*w - *a).dot_with(&d);
        // Moving away from this wall particle, or along its tangent (to rounding).
        if towards <= 1e-12 * (*w - *a).length() * len2.sqrt() {
            continue;
        }
        // Closest point of the segment to w.
        let t = if len2 > 0.0 { (towards / len2).clamp(0.0, 1.0) } else { 0.0 };
        let q = *a + d * t;
        let r = q - *w;
        let dist = r.length();
        if dist < reach && best.as_ref().is_none_or(|(bt, _)| t < *bt) {
            let (at_start, from_start) = (*a - *w, (*a - *w).length());
            let n = if from_start < reach {
                at_start * (1.0 / from_start.max(f64::MIN_POSITIVE))
            } else if dist > 0.0 {
                r * (1.0 / dist)
            } else {
                d * (-1.0 / len2.sqrt().max(f64::MIN_POSITIVE))
            };
            best = Some((t, n));
        }
    }
    best.map(|(_, n)| n)
}

/// Most explicit sub-steps per step before the step is refused.
const MAX_SUBSTEPS: usize = 10_000;

/// The nodes of element `e` for a diagnostic: particle id, kind, position and velocity at the
/// start of the step.
fn describe_element<D: Dim>(world: &World<D>, elements: &[D::Simplex], s0: &State, e: usize) -> String {
    let Some(el) = elements.get(e) else { return String::new() };
    let p = &world.particles;
    let nodes: Vec<String> = el
        .as_ref()
        .iter()
        .map(|&v| {
            let v = v as usize;
            let kind = if p.flags()[v].contains(Flags::WALL) { "wall" } else { "fluid" };
            let (x, u) = (&s0.x[v][..D::N], &s0.v[v][..D::N]);
            format!("particle {} ({kind}) at {x:.4?} m moving {u:.3?} m/s", p.ids()[v])
        })
        .collect();
    format!("; its nodes: {}", nodes.join(", "))
}

/// The first `N` of three coordinates as a point.
fn point<D: Dim>(a: &[f64; 3]) -> D::Point {
    let mut q = D::Point::zero();
    for k in 0..D::N {
        q[k] = a[k];
    }
    q
}

/// A point as three coordinates (zero beyond the dimension).
pub(crate) fn to_array<D: Dim>(q: &D::Point) -> [f64; 3] {
    let mut a = [0.0; 3];
    a[..D::N].copy_from_slice(q.coords());
    a
}

/// Whether each particle is a node of the mesh.
fn meshed_nodes<D: Dim>(elements: &[D::Simplex], n: usize) -> Vec<bool> {
    let mut m = vec![false; n];
    for el in elements {
        for &v in el.as_ref() {
            m[v as usize] = true;
        }
    }
    m
}

/// Calls `f(unknown, value)` for every unknown of state `s` in the numbering `dofs`.
fn for_each_unknown<D: Dim>(dofs: &Dofs, s: &State, mut f: impl FnMut(usize, f64)) {
    for (i, idx) in dofs.index.iter().enumerate() {
        if idx[D::N] == NONE {
            continue;
        }
        for k in 0..D::N {
            if idx[k] < FIXED {
                f(idx[k] as usize, s.v[i][k]);
            }
        }
        f(idx[D::N] as usize, s.p[i]);
    }
}

/// The unknowns of state `s` in the numbering `dofs`.
fn gather_unknowns<D: Dim>(dofs: &Dofs, s: &State, x: &mut [f64]) {
    for_each_unknown::<D>(dofs, s, |d, v| x[d] = v);
}

/// Adds the unknowns of state `s` to `x` (a Newton update becomes the new iterate).
fn add_unknowns<D: Dim>(dofs: &Dofs, s: &State, x: &mut [f64]) {
    for_each_unknown::<D>(dofs, s, |d, v| x[d] += v);
}

/// Positions at the end of the step: meshed fluid nodes by the time integration (`bdf`),
/// rigid nodes with their prescribed velocity (`s0` holds them at the start of the step).
fn move_nodes<D: Dim>(s: &mut State, s0: &State, meshed: &[bool], rigid: &[bool], dt: f64, bdf: Bdf) {
    for i in (0..meshed.len()).filter(|&i| meshed[i]) {
        s.x[i] = end_position::<D>(s0, rigid[i], dt, bdf, i, &s.v[i]);
    }
}

/// Where node `i` ends the step from `s0` at velocity `v` (a rigid node: at its prescribed one).
fn end_position<D: Dim>(s0: &State, rigid: bool, dt: f64, bdf: Bdf, i: usize, v: &[f64; 3]) -> [f64; 3] {
    let mut x = s0.x[i];
    for k in 0..D::N {
        x[k] += if rigid {
            dt * s0.v[i][k]
        } else {
            (dt * v[k] + s0.history.as_ref().map_or(0.0, |h| bdf.c * h.d[i][k])) / bdf.a0
        };
    }
    x
}

/// Density, apparent viscosity (at nodal velocities `v` and mean pressure `pm`) and inverse
/// bulk modulus of an element.
#[allow(clippy::too_many_arguments)] // the element's material inputs, each used once
fn element_material<D: Dim>(
    laws: &[Law],
    inv_bulk: &[f64],
    ids: &[u32],
    flags: &[Flags],
    mats: &[u16],
    visc: NodalRef<'_>,
    g: &element::Geometry,
    v: &[[f64; 3]],
    pm: f64,
) -> (f64, f64, f64) {
    let (rho, mu0, m) = element_props(laws, ids, flags, mats, visc);
    // A Newtonian law needs no strain rate (it was 0.8 % of a dam-break step).
    let mu = match laws.get(m) {
        Some(l) if l.model != RheologyModel::Newtonian => l.apparent(mu0, element::strain_rate_norm::<D>(g, v), pm),
        _ => mu0,
    };
    (rho, mu, inv_bulk.get(m).copied().unwrap_or(0.0))
}

/// The body force of an element: `base` plus the mean nodal body force over its non-wall nodes.
fn element_body(base: [f64; 3], nodal: Option<&[[f64; 3]]>, ids: &[u32], flags: &[Flags]) -> [f64; 3] {
    let Some(f) = nodal else { return base };
    let (mut sum, mut k) = ([0.0; 3], 0usize);
    for &v in ids.iter().filter(|&&v| !flags[v as usize].intersects(RIGID)) {
        for c in 0..3 {
            sum[c] += f[v as usize][c];
        }
        k += 1;
    }
    let k = k.max(1) as f64;
    [base[0] + sum[0] / k, base[1] + sum[1] / k, base[2] + sum[2] / k]
}

/// Nodal material values written by other fields or couplers (viscosity, density).
struct Nodal {
    mu: Option<Vec<f64>>,
    rho: Option<Vec<f64>>,
}

impl Nodal {
    fn view(&self) -> NodalRef<'_> {
        NodalRef { mu: self.mu.as_deref(), rho: self.rho.as_deref() }
    }
}

/// A view of [`Nodal`].
#[derive(Clone, Copy)]
struct NodalRef<'a> {
    mu: Option<&'a [f64]>,
    rho: Option<&'a [f64]>,
}

/// Density, base viscosity and material of an element (means over its non-wall nodes).
fn element_props(laws: &[Law], ids: &[u32], flags: &[Flags], mats: &[u16], visc: NodalRef<'_>) -> (f64, f64, usize) {
    let (mut rho, mut mu, mut k, mut m0) = (0.0, 0.0, 0usize, 0usize);
    for &v in ids {
        let v = v as usize;
        if flags[v].intersects(RIGID) {
            continue;
        }
        let m = mats[v] as usize;
        m0 = m;
        rho += visc.rho.map_or(laws.get(m).map_or(1000.0, |l| l.density), |a| a[v]);
        mu += visc.mu.map_or(laws.get(m).map_or(0.0, |l| l.viscosity), |a| a[v]);
        k += 1;
    }
    let k = k.max(1) as f64;
    (rho / k, mu / k, m0)
}

impl<D: Dim> Field<D> for Fluid<D> {
    fn name(&self) -> &str {
        &self.name
    }

    fn access(&self) -> Access {
        let mut reads = Vec::new();
        if let Some(a) = &self.c.viscosity_attribute {
            reads.push(Attr::<f64>::named(a.clone()).id());
        }
        if let Some(a) = &self.c.body_force_attribute {
            reads.push(Attr::<D::Point>::named(a.clone()).id());
        }
        if let Some(a) = &self.c.density_attribute {
            reads.push(Attr::<f64>::named(a.clone()).id());
        }
        let mut writes = vec![position(), Self::velocity_attr().id(), PRESSURE.id()];
        if self.c.time_integration == TimeIntegration::Bdf2 {
            writes.extend([VELOCITY_PREVIOUS.with::<D>().id(), DISPLACEMENT_PREVIOUS.with::<D>().id()]);
        }
        Access::new(reads, writes)
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        let p = &mut world.particles;
        p.register(&Self::velocity_attr()).map_err(|e| self.setup_err(e.to_string()))?;
        p.register(&PRESSURE).map_err(|e| self.setup_err(e.to_string()))?;
        if self.c.time_integration == TimeIntegration::Bdf2 {
            p.register(&VELOCITY_PREVIOUS.with::<D>()).map_err(|e| self.setup_err(e.to_string()))?;
            p.register(&DISPLACEMENT_PREVIOUS.with::<D>()).map_err(|e| self.setup_err(e.to_string()))?;
        }
        self.laws.clear();
        let compressible = self.c.quasi_incompressible || self.c.scheme == Scheme::Explicit;
        self.inv_bulk = world
            .materials
            .iter()
            .map(|m| match (compressible, self.c.bulk_modulus.or(m.bulk_modulus)) {
                (true, Some(k)) => 1.0 / k,
                _ => 0.0,
            })
            .collect();
        for m in &world.materials {
            self.laws.push(Law::new(
                &self.c.rheology,
                m.viscosity.unwrap_or(0.0),
                m.yield_stress.unwrap_or(0.0),
                m.friction_angle.unwrap_or(0.0),
                m.density.unwrap_or(1000.0),
            ));
        }
        for k in 0..D::N {
            self.body[k] = world.gravity[k] + self.c.body_force.as_ref().map_or(0.0, |b| b[k]);
        }
        let g = (0..D::N).map(|k| self.body[k] * self.body[k]).sum::<f64>().sqrt();
        self.velocity_scale = self.c.velocity_scale.unwrap_or(if g > 0.0 { (g * world.h).sqrt() } else { 1e-3 });
        // The mesh boundary on a symmetry plane is not a free surface (the remesher's rules for
        // free surfaces, such as dropping wall tips, would take the fluid's support there).
        self.mirrors = self
            .c
            .symmetry
            .iter()
            .filter_map(|s| {
                let (axis, offset, _) = s.axis()?;
                Some(MirrorPlane { axis, offset, within: s.within.as_ref().map(|b| (b.min.clone(), b.max.clone())) })
            })
            .collect();
        world.mirror_planes.extend(self.mirrors.iter().cloned());
        Ok(())
    }

    fn stable_dt(&self, world: &World<D>) -> Option<f64> {
        // Particles should not cross an element per step: h / |v|max.
        let v = world.particles.get(&Self::velocity_attr()).ok()?;
        let vmax = v.iter().map(|x| x.length()).fold(0.0, f64::max);
        let transport = (vmax > 0.0).then(|| world.h / vmax);
        if self.c.scheme != Scheme::Explicit {
            return transport;
        }
        // The explicit scheme also has its acoustic and viscous limits.
        let x: Vec<[f64; 3]> = world.particles.positions().iter().map(to_array::<D>).collect();
        let p = world.particles.get(&PRESSURE).ok()?;
        let visc = self.viscosity(world);
        // Elements of walls only (a wall corner's cell) carry no flow and no material.
        let active = active_elements::<D>(&world.mesh.elements, world.particles.flags());
        let flat = element::flat_flags::<D, _>(&active, &x);
        let lim = self.explicit_limit(world, &active, &flat, &x, p, visc.view(), vmax, 1.0);
        Some(transport.map_or(lim, |t| t.min(lim)))
    }

    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        let t0 = Instant::now();
        // Checked here, not in `setup`: couplers register what they write after the fields.
        for (key, a) in
            [("viscosity_attribute", &self.c.viscosity_attribute), ("density_attribute", &self.c.density_attribute)]
        {
            if let Some(a) = a.as_ref().filter(|a| !world.particles.has(a)) {
                return Err(self
                    .setup_err(format!("{key} `{a}`: no field or coupler declares it (add the one that writes it)")));
            }
        }
        self.nodal_body = match &self.c.body_force_attribute {
            Some(a) => Some(
                world
                    .particles
                    .get(&Attr::<D::Point>::named(a.clone()))
                    .map_err(|e| self.setup_err(format!("`body_force_attribute`: {e}")))?
                    .iter()
                    .map(to_array::<D>)
                    .collect(),
            ),
            None => None,
        };
        if self.c.volume_correction {
            self.give_back_volume(world);
        }
        let p = &world.particles;
        let mut s0 = State {
            x: p.positions().iter().map(to_array::<D>).collect(),
            v: p.get(&Self::velocity_attr()).expect("registered").iter().map(to_array::<D>).collect(),
            p: p.get(&PRESSURE).expect("registered").to_vec(),
            history: None,
            slip: None,
        };
        // Moving walls and inlets are already at the end of the step: start them where they
        // were.
        for (i, f) in p.flags().iter().enumerate() {
            if f.intersects(Flags::WALL | Flags::INLET) {
                for k in 0..D::N {
                    s0.x[i][k] -= ctx.dt * s0.v[i][k];
                }
            }
        }
        if self.c.time_integration == TimeIntegration::Bdf2 && self.dt_prev > 0.0 {
            s0.history = Some(History {
                dt: self.dt_prev,
                v: p.get(&VELOCITY_PREVIOUS.with::<D>()).expect("registered").iter().map(to_array::<D>).collect(),
                d: p.get(&DISPLACEMENT_PREVIOUS.with::<D>()).expect("registered").iter().map(to_array::<D>).collect(),
            });
        }
        let v_before = world.mesh.total_measure(p.positions());
        // Particles on a symmetry plane: no velocity across it.
        self.on_plane = self.on_planes(&s0.x, p.flags(), world);
        self.free_slip_particles =
            self.on_plane.iter().zip(p.flags()).filter(|(k, f)| **k != 0 && f.contains(Flags::WALL)).count();
        for (i, &mask) in self.on_plane.iter().enumerate() {
            if p.flags()[i].intersects(PRESCRIBED) {
                continue;
            }
            for k in (0..D::N).filter(|&k| mask & 1 << k != 0) {
                s0.v[i][k] = 0.0;
                if let Some(h) = s0.history.as_mut() {
                    h.d[i][k] = 0.0;
                }
            }
        }
        if !self.c.free_slip.is_empty() {
            s0.slip = Some(self.slip_history(world, &s0.v));
        }
        // Elements whose velocities are all prescribed (walls, solids, an inlet's inside) carry
        // no flow; without them the pressure of an inlet's inside is not sought (with no free
        // particle yet it would be undetermined).
        let mut active = active_elements::<D>(&world.mesh.elements, world.particles.flags());
        let asm0 = self.assemble_seconds;
        let solved = if active.is_empty() {
            Ok((s0.clone(), 0)) // nothing flows in the mesh: all particles fly or are prescribed
        } else {
            let mut flat = element::flat_flags::<D, _>(&active, &s0.x);
            self.advance_from(world, &mut active, &mut flat, &s0, ctx.dt, self.c.max_cuts)
        };
        let (s, iterations) = solved.map_err(|f| FieldError::Diverged {
            field: self.name.clone(),
            step: ctx.step,
            time: ctx.time,
            reason: format!(
                "{f} {} dt = {:.3e} s{}{}",
                match f {
                    Failure::Unstable(_) => "(no halving can help) at".to_string(),
                    _ => format!("after {} halvings of", self.c.max_cuts),
                },
                ctx.dt,
                match f {
                    Failure::Inverted(e) => describe_element::<D>(world, &active, &s0, e),
                    _ => String::new(),
                },
                self.hint(world, &s0, ctx.dt)
            ),
        })?;
        self.iterations += iterations as u64;
        self.last_iterations = iterations;
        self.steps += 1;
        let meshed = meshed_nodes::<D>(&active, world.particles.len());
        let flags = world.particles.flags().to_vec();
        let body = self.body;
        // Write back; isolated particles fly ballistically.
        {
            let pr = world.particles.get_mut(&PRESSURE).expect("registered");
            for i in 0..pr.len() {
                pr[i] = if meshed[i] { s.p[i] } else { 0.0 };
            }
        }
        let mut vel: Vec<D::Point> = world.particles.get(&Self::velocity_attr()).expect("registered").to_vec();
        let reach = self.c.wall_contact * world.h;
        let walls: Vec<D::Point> =
            if reach > 0.0 && meshed.iter().zip(&flags).any(|(m, f)| !m && !f.intersects(PRESCRIBED)) {
                world
                    .particles
                    .positions()
                    .iter()
                    .zip(&flags)
                    .filter(|(_, f)| f.intersects(RIGID))
                    .map(|(x, _)| *x)
                    .collect()
            } else {
                Vec::new()
            };
        let symmetry = self.c.symmetry.clone();
        let pos = world.particles.positions_mut();
        for i in 0..pos.len() {
            if flags[i].intersects(PRESCRIBED) {
                continue;
            }
            if meshed[i] {
                for k in 0..D::N {
                    vel[i][k] = s.v[i][k];
                    pos[i][k] = s.x[i][k];
                }
            } else {
                let start = pos[i];
                let extra = self.nodal_body.as_ref().map_or([0.0; 3], |f| f[i]);
                for k in 0..D::N {
                    vel[i][k] += ctx.dt * (body[k] + extra[k]);
                    pos[i][k] += ctx.dt * vel[i][k];
                }
                if let Some(n) = wall_contact::<D>(&walls, &start, &pos[i], reach) {
                    // An inelastic contact: the velocity towards the wall goes, and the particle
                    // slides with the rest if that path is free, else stays at rest. It always
                    // moves with the velocity it keeps: held in place with the rest kept (as
                    // before), a particle beside a wall gained gravity's share along it every
                    // step without moving (29 m/s on the dam break's right wall, whose h / |v|
                    // then set every step's length).
                    let vn = vel[i].dot_with(&n);
                    if vn < 0.0 {
                        vel[i] -= n * vn;
                    }
                    let slide = start + vel[i] * ctx.dt;
                    if wall_contact::<D>(&walls, &start, &slide, reach).is_some() {
                        pos[i] = start;
                        vel[i] = D::Point::zero();
                    } else {
                        pos[i] = slide;
                    }
                    self.contacts += 1;
                }
            }
            // Nothing crosses a symmetry plane: back onto it, without the crossing velocity.
            let at = to_array::<D>(&pos[i]);
            for (k, offset, sign) in Self::planes_at(&symmetry, &at) {
                if sign * (pos[i][k] - offset) < 0.0 {
                    pos[i][k] = offset;
                    vel[i][k] = 0.0;
                }
            }
        }
        world.particles.get_mut(&Self::velocity_attr()).expect("registered").copy_from_slice(&vel);
        if self.c.time_integration == TimeIntegration::Bdf2 {
            self.keep_history(world, &s0, s.history.as_ref(), &meshed, ctx.dt);
        }
        self.solver_volume_change += world.mesh.total_measure(world.particles.positions()) - v_before;
        let assemble_seconds = self.assemble_seconds - asm0;
        let solve_seconds = t0.elapsed().as_secs_f64() - assemble_seconds;
        Ok(StepInfo { iterations, residual: 0.0, assemble_seconds, solve_seconds })
    }

    fn on_remesh(&mut self, _change: &pfem_core::remesher::RemeshChange, _world: &mut World<D>) {
        // The numbering is void; its buffers are kept for the next one.
        self.spare = self.system.take().or(self.spare.take());
        self.elements.clear();
    }

    fn figures(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        let per_step = self.iterations as f64 / self.steps.max(1) as f64;
        if self.c.scheme == Scheme::Explicit {
            m.insert("substeps_per_step".into(), per_step);
        } else {
            m.insert("nonlinear_iterations_per_step".into(), per_step);
        }
        m.insert("iterations_last_step".into(), self.last_iterations as f64);
        m.insert("step_halvings".into(), self.cuts as f64);
        if self.c.nonlinear == Nonlinear::Newton {
            m.insert("newton_fallbacks".into(), self.newton_fallbacks as f64);
        }
        if !self.c.free_slip.is_empty() {
            m.insert("free_slip_particles".into(), self.free_slip_particles as f64);
        }
        if self.c.scheme == Scheme::FractionalStep {
            let per = |x: u64| x as f64 / self.iterations.max(1) as f64;
            m.insert("cg_iterations_per_iteration".into(), per(self.cg_iterations));
            m.insert("pressure_iterations_per_iteration".into(), per(self.pressure_iterations));
            if self.c.passes() != Some(Passes::Word(PassesWord::Iterate)) {
                m.insert("iterated_retries".into(), self.iterated_retries as f64);
            }
            if self.pressure_cg_iterations > 0 || self.c.pressure_solver == PressureSolver::Cg {
                let per_solve = self.pressure_cg_iterations as f64 / self.pressure_iterations.max(1) as f64;
                m.insert("pressure_cg_iterations_per_solve".into(), per_solve);
            }
        }
        m.insert("sparse_patterns".into(), self.patterns as f64);
        if self.c.scheme == Scheme::Monolithic {
            m.insert("lu_factorisations_per_step".into(), self.factorisations as f64 / self.steps.max(1) as f64);
            m.insert("lu_pivoting_patterns".into(), self.pivoting_patterns as f64);
        }
        m.insert("wall_contacts".into(), self.contacts as f64);
        m.insert("collapsed_elements".into(), self.collapsed as f64);
        m.insert("solver_volume_change".into(), self.solver_volume_change);
        if self.c.volume_correction {
            m.insert("volume_given_back".into(), self.corrected_volume);
            m.insert("volume_correction_seconds".into(), self.correction_seconds);
        }
        m
    }

    fn save_state(&self) -> Vec<f64> {
        let mut s = vec![
            self.steps as f64,
            self.iterations as f64,
            self.cuts as f64,
            self.solver_volume_change,
            self.dt_prev,
            self.corrected_volume,
        ];
        // The pressure's elimination order, which later factorisations start from: a resumed
        // run rounds as an uninterrupted one does.
        self.pressure_order.save(&mut s);
        // And the volume correction's first guess, for the same reason.
        let (ids, guess) = &self.volume_guess;
        s.push(ids.len() as f64);
        s.extend(ids.iter().map(|&i| i as f64));
        s.extend(guess);
        s
    }

    fn load_state(&mut self, s: &[f64]) -> Result<(), FieldError> {
        let bad = || FieldError::Setup {
            field: self.name.clone(),
            reason: "checkpoint: the fluid's state is cut short".into(),
        };
        let [steps, iterations, cuts, solver, dt_prev, corrected, rest @ ..] = s else { return Err(bad()) };
        self.steps = *steps as u64;
        self.iterations = *iterations as u64;
        self.cuts = *cuts as u64;
        self.solver_volume_change = *solver;
        self.dt_prev = *dt_prev;
        self.corrected_volume = *corrected;
        let (order, rest) = OrderMemory::load(rest).ok_or_else(bad)?;
        self.pressure_order = order;
        let (&n, rest) = rest.split_first().ok_or_else(bad)?;
        let n = n as usize;
        let (ids, guess) = rest.split_at_checked(n).filter(|(_, g)| g.len() == n).ok_or_else(bad)?;
        self.volume_guess = (ids.iter().map(|&i| i as ParticleId).collect(), guess.to_vec());
        Ok(())
    }
}
