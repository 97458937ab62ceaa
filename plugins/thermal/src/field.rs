//! The runtime thermal field.
//!
//! Weak form on the current PFEM mesh, P1 elements, lumped capacity:
//!
//!   C (T1 - T0) / dt + theta R(T1) + (1 - theta) R(T0) = 0,
//!   R(T) = K(T) T + B(T) - F,
//!
//! with `C_i = sum_e rho c_p |e| / (D + 1)`, `K_ab = sum_e k |e| grad N_a . grad N_b`, `F` the
//! sources and imposed fluxes (lumped on facet nodes), and `B` the convection and radiation
//! losses. The particles carry T, so there is no convective term and no numerical diffusion from
//! transport (seed section 2; the energy equation in the Lagrangian frame). Radiation is
//! linearised about the last iterate (Newton on T^4), temperature-dependent properties are
//! taken at the last iterate (Picard); both iterate to `tolerance`. The matrix is symmetric
//! positive definite (capacity, stiffness, non-negative loss derivatives): sparse Cholesky, with
//! the symbolic factorisation kept while the mesh holds. Fixed temperatures are eliminated
//! symmetrically, and the heat they supply is the residual of their unconstrained rows (the
//! consistent, conservative flux used for the Nusselt number).

use crate::config::{BoundaryKind, PropertySource, Surface, ThermalConfig};
use pfem_core::field::{Access, Field, FieldError, StepCtx, StepInfo, position};
use pfem_core::math::{Dim, Vector, gather};
use pfem_core::mesh::FacetKind;
use pfem_core::node_graph::Graph;
use pfem_core::particles::{Attr, Flags};
use pfem_core::properties::PropertyTable;
use pfem_core::scene::geometry::Geometry;
use pfem_core::sparse::Pattern;
use pfem_core::world::World;
use std::collections::BTreeMap;
use std::time::Instant;

/// Stefan-Boltzmann constant in W/(m^2 K^4) (CODATA 2018, exact).
pub const SIGMA: f64 = 5.670374419e-8;

const NONE: u32 = u32::MAX;

/// A material's thermal properties: constants, or a table at the local temperature.
#[derive(Debug, Clone)]
enum MaterialLaw {
    Constant {
        rho_cp: f64,
        k: f64,
    },
    Table(&'static PropertyTable),
    /// Missing: the message names the material and the property.
    Missing(String),
}

/// The sparse layout of one mesh: unknowns are the meshed particles.
struct System<D: Dim> {
    mesh_version: u64,
    /// The elements laid out (a remesh that changed nothing keeps the layout).
    elements: Vec<D::Simplex>,
    particles: usize,
    /// Particle -> unknown (NONE when not meshed).
    unknown: Vec<u32>,
    /// Unknown -> particle.
    node: Vec<u32>,
    graph: Graph,
    /// Index in `graph.nbr` of each unknown's diagonal.
    diagonal: Vec<usize>,
    pattern: Pattern,
}

/// The thermal field.
pub struct Thermal<D: Dim> {
    name: String,
    c: ThermalConfig,
    attr: Attr<f64>,
    regions: Vec<Option<Geometry>>,
    source_regions: Vec<Option<Geometry>>,
    laws: Vec<MaterialLaw>,
    system: Option<System<D>>,
    steps: u64,
    iterations: u64,
    last_iterations: usize,
    /// Heat into the domain in the last step through each condition (W, or W/m in 2D): for
    /// fixed temperatures the residual of their rows, for the others their law at the new T.
    heat_flow: Vec<f64>,
    /// Thermal energy sum C_i T_i after the last step (J, or J/m in 2D; from T = 0 K).
    energy: f64,
    /// The temperatures at the start of the step (step number, values), for the iterations of
    /// an iterated coupling whose interface is the temperature itself: the graph writes each
    /// iterate into the attribute, and every iteration must restart from the step's start.
    start: Option<(u64, Vec<f64>)>,
    _d: std::marker::PhantomData<D>,
}

/// What an assembly at one temperature gives.
struct Assembly {
    /// Matrix values (conduction + loss derivatives), in the graph's order.
    a: Vec<f64>,
    /// Right-hand side of the linearised R: `R(T) ~ A T - b`.
    b: Vec<f64>,
    /// Lumped capacity per unknown.
    cap: Vec<f64>,
}

impl<D: Dim> Thermal<D> {
    /// A thermal field from its configuration.
    pub fn new(name: &str, c: ThermalConfig) -> Result<Self, String> {
        let geometry = |s: &pfem_core::scene::spec::Shape| {
            Geometry::from_shape(s, std::path::Path::new(".")).map_err(|e| format!("shape: {e}"))
        };
        let regions = c.boundary.iter().map(|b| geometry(&b.shape())).collect::<Result<Vec<_>, _>>()?;
        let source_regions = c.sources.iter().map(|s| geometry(&s.shape())).collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            name: name.to_string(),
            attr: Attr::named(c.attribute.clone()),
            heat_flow: vec![0.0; c.boundary.len()],
            energy: 0.0,
            start: None,
            c,
            regions,
            source_regions,
            laws: Vec::new(),
            system: None,
            steps: 0,
            iterations: 0,
            last_iterations: 0,
            _d: std::marker::PhantomData,
        })
    }

    fn setup_err(&self, reason: impl Into<String>) -> FieldError {
        FieldError::Setup { field: self.name.clone(), reason: reason.into() }
    }

    fn diverged(&self, ctx: &StepCtx, reason: String) -> FieldError {
        FieldError::Diverged { field: self.name.clone(), step: ctx.step, time: ctx.time, reason }
    }

    /// The name of boundary condition `i` in the figures.
    fn boundary_name(&self, i: usize) -> String {
        self.c.boundary[i].name.clone().unwrap_or_else(|| format!("boundary{i}"))
    }

    fn inside(region: &Option<Geometry>, p: &D::Point) -> bool {
        region.as_ref().is_none_or(|g| g.contains(&p.coords()[..D::N]))
    }

    /// (rho c_p, k) of material `m` at temperature `t`.
    fn law(&self, m: u16, t: f64) -> Result<(f64, f64), String> {
        match self.laws.get(m as usize) {
            Some(MaterialLaw::Constant { rho_cp, k }) => Ok((*rho_cp, *k)),
            Some(MaterialLaw::Table(tab)) => {
                let p = tab.at(t)?;
                Ok((p.density * p.heat_capacity, p.conductivity))
            }
            Some(MaterialLaw::Missing(why)) => Err(why.clone()),
            None => Err(format!("no material with id {m}")),
        }
    }

    /// Lays out the system of the current mesh (kept while the mesh holds).
    fn layout(&mut self, world: &World<D>) -> Result<(), String> {
        let els = &world.mesh.elements;
        let n = world.particles.len();
        if let Some(s) = self.system.as_mut().filter(|s| s.particles == n) {
            if s.mesh_version == world.mesh_version || s.elements == *els {
                s.mesh_version = world.mesh_version;
                return Ok(());
            }
        }
        let graph = Graph::new::<D>(els, n);
        let mut unknown = vec![NONE; n];
        let mut node = Vec::new();
        for u in 0..n {
            if !graph.neighbours(u).is_empty() {
                unknown[u] = node.len() as u32;
                node.push(u as u32);
            }
        }
        // Columns of the meshed nodes (unmeshed ones have no entries, so the graph's value order
        // is kept as it is).
        let mut col_ptr = Vec::with_capacity(node.len() + 1);
        col_ptr.push(0);
        let mut rows = Vec::with_capacity(graph.nbr.len());
        let mut diagonal = Vec::with_capacity(node.len());
        for &u in &node {
            let u = u as usize;
            diagonal.push(graph.find(u, u as u32));
            rows.extend(graph.neighbours(u).iter().map(|&v| unknown[v as usize] as usize));
            col_ptr.push(rows.len());
        }
        let pattern = Pattern::from_columns(node.len(), col_ptr, rows).map_err(|e| e.to_string())?;
        self.system = Some(System {
            mesh_version: world.mesh_version,
            elements: els.clone(),
            particles: n,
            unknown,
            node,
            graph,
            diagonal,
            pattern,
        });
        Ok(())
    }

    /// Assembles at temperatures `t` (per particle), radiation linearised about `t`.
    fn assemble(&self, world: &World<D>, t: &[f64]) -> Result<Assembly, String> {
        let sys = self.system.as_ref().expect("laid out");
        let pts = world.particles.positions();
        let (flags, mats) = (world.particles.flags(), world.particles.materials());
        let nu = sys.node.len();
        let v = D::V;
        let mut a = vec![0.0; sys.graph.nbr.len()];
        let mut b = vec![0.0; nu];
        let mut cap = vec![0.0; nu];
        let mut r: [&D::Point; 4] = [&pts[0]; 4];
        let mut g = [D::Point::zero(); 4];
        for (e, s) in world.mesh.elements.iter().enumerate() {
            let ids = s.as_ref();
            gather::<D>(pts, ids, &mut r);
            if pfem_core::math::flat_tetrahedron::<D>(&r[..v]) {
                continue; // no volume to conduct through, and unbounded gradients
            }
            let vol = D::shape_gradients(&r[..v], &mut g[..v]).abs();
            let te = ids.iter().map(|&i| t[i as usize]).sum::<f64>() / v as f64;
            // Interfaces between materials: harmonic mean of k (series conduction), mean of
            // rho c_p; wall nodes take the properties of the material they bound.
            let (mut rc, mut inv_k, mut count) = (0.0, 0.0, 0usize);
            for &i in ids.iter().filter(|&&i| !flags[i as usize].contains(Flags::WALL)) {
                let (x, k) = self.law(mats[i as usize], te)?;
                rc += x;
                inv_k += 1.0 / k;
                count += 1;
            }
            if count == 0 {
                let (x, k) = self.law(mats[ids[0] as usize], te)?;
                (rc, inv_k, count) = (x, 1.0 / k, 1);
            }
            let (rc, k) = (rc / count as f64, count as f64 / inv_k);
            let mut source = 0.0;
            if !self.c.sources.is_empty() {
                let centroid = pfem_core::math::centroid::<D>(&r[..v]);
                for (s, reg) in self.c.sources.iter().zip(&self.source_regions) {
                    if Self::inside(reg, &centroid) {
                        source += s.power;
                    }
                }
            }
            let base = e * v * v;
            for p in 0..v {
                let up = sys.unknown[ids[p] as usize] as usize;
                cap[up] += rc * vol / v as f64;
                b[up] += source * vol / v as f64;
                for q in 0..v {
                    a[sys.graph.slot[base + p * v + q] as usize] += k * vol * g[p].dot_with(&g[q]);
                }
            }
        }
        self.boundary_terms(world, t, &mut a, &mut b);
        Ok(Assembly { a, b, cap })
    }

    /// Flux, convection and radiation on the selected boundary facets (lumped on their nodes).
    fn boundary_terms(&self, world: &World<D>, t: &[f64], a: &mut [f64], b: &mut [f64]) {
        let sys = self.system.as_ref().expect("laid out");
        let pts = world.particles.positions();
        for (bc, reg) in self.c.boundary.iter().zip(&self.regions) {
            if bc.kind == BoundaryKind::Temperature {
                continue;
            }
            for f in self.selected_facets(world, bc.on, reg) {
                let nodes = f.nodes.as_ref();
                let (_, area) = world.mesh.facet_normal(pts, f);
                let share = area / nodes.len() as f64;
                for &i in nodes {
                    let u = sys.unknown[i as usize] as usize;
                    let ti = t[i as usize];
                    let tinf = bc.temperature.unwrap_or(0.0);
                    match bc.kind {
                        BoundaryKind::Flux => b[u] += bc.flux.unwrap_or(0.0) * share,
                        BoundaryKind::Convection => {
                            let h = bc.coefficient.unwrap_or(0.0) * share;
                            a[sys.diagonal[u]] += h;
                            b[u] += h * tinf;
                        }
                        BoundaryKind::Radiation => {
                            let es = bc.emissivity.unwrap_or(0.0) * SIGMA * share;
                            a[sys.diagonal[u]] += 4.0 * es * ti.powi(3);
                            b[u] += es * (3.0 * ti.powi(4) + tinf.powi(4));
                        }
                        BoundaryKind::Temperature => {}
                    }
                }
            }
        }
    }

    /// Heat into the domain through each flux, convection and radiation condition at
    /// temperatures `t` (W, or W/m in 2D), into `out` (fixed-temperature entries untouched).
    fn boundary_heat(&self, world: &World<D>, t: &[f64], out: &mut [f64]) {
        let pts = world.particles.positions();
        for (k, (bc, reg)) in self.c.boundary.iter().zip(&self.regions).enumerate() {
            if bc.kind == BoundaryKind::Temperature {
                continue;
            }
            out[k] = 0.0;
            let tinf = bc.temperature.unwrap_or(0.0);
            for f in self.selected_facets(world, bc.on, reg) {
                let nodes = f.nodes.as_ref();
                let share = world.mesh.facet_normal(pts, f).1 / nodes.len() as f64;
                for &i in nodes {
                    let ti = t[i as usize];
                    out[k] += share
                        * match bc.kind {
                            BoundaryKind::Flux => bc.flux.unwrap_or(0.0),
                            BoundaryKind::Convection => bc.coefficient.unwrap_or(0.0) * (tinf - ti),
                            BoundaryKind::Radiation => {
                                bc.emissivity.unwrap_or(0.0) * SIGMA * (tinf.powi(4) - ti.powi(4))
                            }
                            BoundaryKind::Temperature => 0.0,
                        };
                }
            }
        }
    }

    /// The boundary facets a condition acts on (every node inside its shape).
    fn selected_facets<'w>(
        &self,
        world: &'w World<D>,
        on: Surface,
        reg: &'w Option<Geometry>,
    ) -> impl Iterator<Item = &'w pfem_core::mesh::BoundaryFacet<D>> + 'w {
        let pts = world.particles.positions();
        world.mesh.boundary.iter().filter(move |f| {
            let kind = match on {
                Surface::Walls => f.kind == FacetKind::Wall,
                Surface::FreeSurface => f.kind == FacetKind::Free,
                // A symmetry plane's facets are a mirror: nothing crosses them.
                Surface::All => f.kind != FacetKind::Mirror,
            };
            kind && f.nodes.as_ref().iter().all(|&i| Self::inside(reg, &pts[i as usize]))
        })
    }

    /// The fixed temperatures of this step: per particle, the index of the condition (the last
    /// one that selects it wins).
    fn fixed(&self, world: &World<D>) -> Vec<Option<usize>> {
        let pts = world.particles.positions();
        let flags = world.particles.flags();
        let mut fixed = vec![None; pts.len()];
        for (k, (bc, reg)) in self.c.boundary.iter().zip(&self.regions).enumerate() {
            if bc.kind != BoundaryKind::Temperature {
                continue;
            }
            for (i, f) in fixed.iter_mut().enumerate() {
                let on = match bc.on {
                    Surface::Walls => flags[i].contains(Flags::WALL),
                    Surface::FreeSurface => flags[i].contains(Flags::FREE_SURFACE),
                    Surface::All => true,
                };
                if on && Self::inside(reg, &pts[i]) {
                    *f = Some(k);
                }
            }
        }
        fixed
    }

    /// `y = A x` over the graph (A symmetric, in the graph's order).
    fn apply(sys: &System<D>, a: &[f64], x: &[f64], y: &mut [f64]) {
        for (u, &p) in sys.node.iter().enumerate() {
            let p = p as usize;
            let (lo, hi) = (sys.graph.ptr[p] as usize, sys.graph.ptr[p + 1] as usize);
            y[u] = (lo..hi).map(|k| a[k] * x[sys.unknown[sys.graph.nbr[k] as usize] as usize]).sum();
        }
    }
}

impl<D: Dim> Field<D> for Thermal<D> {
    fn name(&self) -> &str {
        &self.name
    }

    fn access(&self) -> Access {
        let reads = if self.c.after_motion { vec![position()] } else { Vec::new() };
        Access::new(reads, [self.attr.id()])
    }

    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError> {
        world.particles.register(&self.attr).map_err(|e| self.setup_err(e.to_string()))?;
        self.laws = world
            .materials
            .iter()
            .zip(&world.material_names)
            .map(|(m, name)| {
                if self.c.properties == PropertySource::Table {
                    if let Some(tab) = m.fluid.as_deref().and_then(pfem_core::properties::table) {
                        return MaterialLaw::Table(tab);
                    }
                }
                let missing = |key: &str| MaterialLaw::Missing(format!("material `{name}` has no `{key}`"));
                match (m.density, m.heat_capacity, m.conductivity) {
                    (Some(rho), Some(cp), Some(k)) => MaterialLaw::Constant { rho_cp: rho * cp, k },
                    (None, _, _) => missing("density"),
                    (_, None, _) => missing("heat_capacity"),
                    _ => missing("conductivity"),
                }
            })
            .collect();
        let init = self.c.initial;
        let mats: Vec<u16> = world.particles.materials().to_vec();
        let temps: Vec<Option<f64>> = world.materials.iter().map(|m| m.temperature).collect();
        let mut missing = None;
        let col = world.particles.get_mut(&self.attr).expect("registered");
        for (i, x) in col.iter_mut().enumerate() {
            match init.or_else(|| temps.get(mats[i] as usize).copied().flatten()) {
                Some(t) => *x = t,
                None => missing = Some(mats[i]),
            }
        }
        if let Some(m) = missing {
            return Err(self.setup_err(match world.material_names.get(m as usize) {
                Some(name) => {
                    format!("no initial temperature: give the field `initial` or material `{name}` a `temperature`")
                }
                None => "no initial temperature for the particles of bodies without a `material` (walls): give them a material with a `temperature`, or the field `initial`".to_string(),
            }));
        }
        Ok(())
    }

    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError> {
        if world.mesh.is_empty() {
            return Ok(StepInfo::default());
        }
        let ta = Instant::now();
        self.layout(world).map_err(|e| self.diverged(ctx, e))?;
        let now = world.particles.get(&self.attr).expect("registered");
        let t0: Vec<f64> = match &self.start {
            Some((step, t)) if ctx.iteration > 0 && *step == ctx.step && t.len() == now.len() => t.clone(),
            _ => now.to_vec(),
        };
        if ctx.iteration == 0 {
            self.start = Some((ctx.step, t0.clone()));
        }
        let fixed = self.fixed(world);
        let (theta, dt) = (self.c.theta, ctx.dt);
        // R(T0) = A0 T0 - b0, exact (radiation linearised about T0 is exact at T0).
        let at0 = self.assemble(world, &t0).map_err(|e| self.diverged(ctx, e))?;
        let sys = self.system.as_ref().expect("laid out");
        let nu = sys.node.len();
        let x0: Vec<f64> = sys.node.iter().map(|&p| t0[p as usize]).collect();
        let mut r0 = vec![0.0; nu];
        if theta < 1.0 {
            Self::apply(sys, &at0.a, &x0, &mut r0);
            for u in 0..nu {
                r0[u] -= at0.b[u];
            }
        }
        let value = |p: usize| fixed[p].and_then(|k| self.c.boundary[k].temperature);
        let linear = self.c.properties == PropertySource::Constant
            && !self.c.boundary.iter().any(|b| b.kind == BoundaryKind::Radiation);
        let mut t = t0.clone();
        for p in 0..t.len() {
            if let Some(v) = value(p) {
                t[p] = v;
            }
        }
        let mut assemble_seconds = ta.elapsed().as_secs_f64();
        let mut solve_seconds = 0.0;
        let mut iterations = 0;
        let mut converged = false;
        let mut first = Some(at0);
        // The last iteration's matrix and right-hand side before elimination, and capacity.
        let mut last: Option<(Vec<f64>, Vec<f64>, Vec<f64>)> = None;
        let mut change = f64::INFINITY;
        while iterations < self.c.max_iterations {
            iterations += 1;
            let ta = Instant::now();
            // The first iterate is T0 unless fixed temperatures changed it.
            let asm = match first.take() {
                Some(a) if t == t0 => a,
                _ => self.assemble(world, &t).map_err(|e| self.diverged(ctx, e))?,
            };
            let sys = self.system.as_mut().expect("laid out");
            // M = C/dt + theta A; rhs = C/dt T0 - (1 - theta) R0 + theta b.
            let mut m: Vec<f64> = asm.a.iter().map(|x| theta * x).collect();
            let mut rhs = vec![0.0; nu];
            for u in 0..nu {
                m[sys.diagonal[u]] += asm.cap[u] / dt;
                rhs[u] = asm.cap[u] / dt * x0[u] - (1.0 - theta) * r0[u] + theta * asm.b[u];
            }
            // Symmetric elimination of the fixed temperatures.
            let (full, full_rhs) = (m.clone(), rhs.clone());
            for (u, &p) in sys.node.iter().enumerate() {
                let p = p as usize;
                let (lo, hi) = (sys.graph.ptr[p] as usize, sys.graph.ptr[p + 1] as usize);
                if value(p).is_some() {
                    for k in lo..hi {
                        m[k] = 0.0;
                    }
                    m[sys.diagonal[u]] = 1.0;
                    rhs[u] = t[p];
                    continue;
                }
                for k in lo..hi {
                    let q = sys.graph.nbr[k] as usize;
                    if let Some(v) = value(q) {
                        rhs[u] -= m[k] * v;
                        m[k] = 0.0;
                    }
                }
            }
            assemble_seconds += ta.elapsed().as_secs_f64();
            let ts = Instant::now();
            let mut x = rhs;
            sys.pattern.cholesky_solve(&m, &mut x).map_err(|e| FieldError::Diverged {
                field: self.name.clone(),
                step: ctx.step,
                time: ctx.time,
                reason: e.to_string(),
            })?;
            solve_seconds += ts.elapsed().as_secs_f64();
            let sys = self.system.as_ref().expect("laid out");
            change = 0.0;
            let mut scale = 0.0f64;
            for (u, &p) in sys.node.iter().enumerate() {
                let p = p as usize;
                change = f64::max(change, (x[u] - t[p]).abs());
                scale = scale.max(x[u].abs());
                t[p] = x[u];
            }
            if t.iter().any(|x| !x.is_finite()) {
                return Err(self.diverged(ctx, "the temperature is not finite".into()));
            }
            last = Some((full, full_rhs, asm.cap));
            if linear || change <= self.c.tolerance * scale {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(self.diverged(
                ctx,
                format!(
                    "no convergence in {} iterations (last change {change:.3e} K); a smaller time step, or more `max_iterations`",
                    self.c.max_iterations
                ),
            ));
        }
        // The heat each fixed-temperature condition supplies: the residual of its rows.
        let (m, rhs, cap) = last.expect("at least one iteration");
        let sys = self.system.as_ref().expect("laid out");
        let mut heat = vec![0.0; self.c.boundary.len()];
        for (u, &p) in sys.node.iter().enumerate() {
            if let Some(k) = fixed[p as usize] {
                let (lo, hi) = (sys.graph.ptr[p as usize] as usize, sys.graph.ptr[p as usize + 1] as usize);
                heat[k] += (lo..hi).map(|j| m[j] * t[sys.graph.nbr[j] as usize]).sum::<f64>() - rhs[u];
            }
        }
        self.energy = cap.iter().zip(&sys.node).map(|(c, &p)| c * t[p as usize]).sum();
        self.boundary_heat(world, &t, &mut heat);
        self.heat_flow = heat;
        world.particles.get_mut(&self.attr).expect("registered").copy_from_slice(&t);
        self.steps += 1;
        self.iterations += iterations as u64;
        self.last_iterations = iterations;
        Ok(StepInfo { iterations, residual: change, assemble_seconds, solve_seconds })
    }

    fn figures(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("iterations_last_step".into(), self.last_iterations as f64);
        m.insert("nonlinear_iterations_per_step".into(), self.iterations as f64 / self.steps.max(1) as f64);
        m.insert("energy".into(), self.energy);
        for (i, q) in self.heat_flow.iter().enumerate() {
            m.insert(format!("heat_flow.{}", self.boundary_name(i)), *q);
        }
        m
    }
}
