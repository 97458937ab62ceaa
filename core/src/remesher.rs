//! The PFEM remeshing step (seed sections 2.2.1-2.2.5): tessellate the particles (repairing last
//! step's tessellation when it can), remove particles that came too close to each other or to a
//! wall, recover the domain with the alpha shape, insert particles into elements that grew too
//! large, mark boundary / free-surface / isolated particles, and report what changed.

use crate::alpha_shape::{AlphaParams, LastMesh, LastSimplices, Spacing, alpha_shape};
use crate::delaunay::{Delaunay, DelaunayError, Options, RepairReport};

/// Frame margin (in extents of the particle cloud): the hull never changes while particles
/// move, and frame cells (circumradius of the order of the margin times the extent) are far
/// beyond any alpha times h.
const FRAME_MARGIN: f64 = 2.0;
use crate::math::{Dim, Vector, centroid, gather};
use crate::mesh::{Mesh, total_measure};
use crate::particles::{Flags, ParticleId, Particles, Renumbering};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Where a new particle goes in an element that is too large.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum InsertAt {
    /// The element's centroid (seed Fig. 7b).
    #[default]
    Centroid,
    /// The midpoint of its longest edge (seed Fig. 7c).
    LongestEdge,
}

/// A region of space, for refinement zones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Region {
    /// Axis-aligned box between two corners.
    Box {
        /// Lower corner (one value per axis).
        min: Vec<f64>,
        /// Upper corner.
        max: Vec<f64>,
    },
    /// Disc (2D) or ball (3D).
    Ball {
        /// Centre.
        center: Vec<f64>,
        /// Radius in metres.
        radius: f64,
    },
}

impl Region {
    /// Whether the point with coordinates `c` lies inside (boundary included).
    pub fn contains(&self, c: &[f64]) -> bool {
        match self {
            Region::Box { min, max } => c.iter().enumerate().all(|(k, &x)| x >= min[k] && x <= max[k]),
            Region::Ball { center, radius } => {
                c.iter().enumerate().map(|(k, &x)| (x - center[k]).powi(2)).sum::<f64>() <= radius * radius
            }
        }
    }

    /// Number of coordinates the region expects.
    pub fn dims(&self) -> usize {
        match self {
            Region::Box { min, .. } => min.len(),
            Region::Ball { center, .. } => center.len(),
        }
    }
}

/// Insertion into elements with a free-surface (or isolated) node. A particle inserted there
/// makes the next alpha shape accept elements between it and the surface beyond, which adds
/// volume no fluid carried: on the dam break (h = L/20, to 4 s) the volume grows by 97 % when
/// inserting everywhere, 17 % with `wall-contact`, 9 % with `never`; `never` lets the thin
/// front over the floor thin out (the front at L/20 and L/40 then differs by 6 %, 3 % with
/// `wall-contact`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SurfaceInsertion {
    /// Into any element.
    Everywhere,
    /// Into surface elements only where they touch a wall (a front sliding over a floor).
    WallContact,
    /// Never into surface elements.
    Never,
}

impl SurfaceInsertion {
    fn allows(self, ids: &[u32], flags: &[Flags]) -> bool {
        let surface = ids.iter().any(|&v| flags[v as usize].intersects(Flags::FREE_SURFACE | Flags::ISOLATED));
        let wall = ids.iter().any(|&v| flags[v as usize].contains(Flags::WALL));
        match self {
            SurfaceInsertion::Everywhere => true,
            SurfaceInsertion::WallContact => !surface || wall,
            SurfaceInsertion::Never => !surface,
        }
    }
}

/// A zone with its own spacing or alpha (seed section 2.2.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RefinementZone {
    /// Where the zone applies.
    pub region: Region,
    /// Particle spacing inside the zone, in metres (insertion and removal follow it).
    pub h: Option<f64>,
    /// Alpha inside the zone.
    pub alpha: Option<f64>,
}

/// The particle spacing at `x`: the smallest of `h` and the spacings of the zones holding it
/// (the remesher's, and the tolerance of the planes that fields and remesher share).
pub fn zone_spacing(zones: &[RefinementZone], h: f64, x: &[f64]) -> f64 {
    zones.iter().filter(|z| z.region.contains(x)).filter_map(|z| z.h).fold(h, f64::min)
}

/// Remeshing parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RemeshConfig {
    /// Remesh every this many steps (1: every step, the original PFEM).
    pub every: u64,
    /// Also remesh as soon as an element's quality (radius ratio, 1 for a regular simplex)
    /// falls below this value: an element at or above it after the last remesh, or one not
    /// flat then that is flat or inverted now (slivers and a lattice fill's flat tetrahedra,
    /// below it from the start, do not count).
    pub min_quality: Option<f64>,
    /// Alpha-shape threshold (seed eq. 3): an element is kept when its circumradius is at most
    /// `alpha * h`. At least 1; peers use 1.2-1.25 for fluids.
    pub alpha: f64,
    /// Alpha for elements with a node on last step's boundary (defaults to `alpha`).
    pub alpha_boundary: Option<f64>,
    /// Alpha for bridging elements: new (not in last step's mesh), made only of last step's
    /// boundary, wall and isolated particles, at least two of them not walls. They close a gap
    /// between two free surfaces (a cavity, a splash landing, a drop reaching a pool) and add
    /// volume no fluid carried; a stricter threshold lets a gap close only when it is
    /// narrower (`None` or a value of `alpha` or more: off). Measured on the dam break
    /// (h = L/20, fractional step, inserting everywhere): the volume gained by t = 0.25 s
    /// falls from 4.3 % to 2.0 % with 1.0, and the front is unchanged.
    pub alpha_bridge: Option<f64>,
    /// Remove a particle closer than `remove_distance * h` to another particle (0 disables).
    pub remove_distance: f64,
    /// Remove a fluid particle closer than `remove_wall_distance * h` to a wall particle or wall
    /// facet, which stops fluid leaking through walls (0 disables).
    pub remove_wall_distance: f64,
    /// Insert a particle into an element whose measure exceeds `insert_size` times that of the
    /// largest cell of a cubic lattice of spacing `h` (`h^2 / 2` in 2D; in 3D `h^3 / 3`, the
    /// central tetrahedron of a cube split in five), so that no cell of a lattice fill gets one
    /// (0 disables). The default, 1.386, is 1.6 regular triangles of edge `h` in 2D.
    pub insert_size: f64,
    /// Where inserted particles go.
    pub insert_at: InsertAt,
    /// Which elements at the free surface may receive a particle.
    pub surface_insertion: SurfaceInsertion,
    /// Insert no more particles than were removed in the same remesh.
    pub constant_count: bool,
    /// Repair last step's tessellation instead of rebuilding it.
    pub repair: bool,
    /// Zones with their own spacing or alpha.
    pub zones: Vec<RefinementZone>,
    /// Drop wall tips: elements made of wall particles and one other particle with a free
    /// facet through it (fluid climbing a wall above its surface, or reaching over dry wall
    /// ahead of a front).
    pub trim_wall_tips: bool,
    /// Seed of the tessellation's insertion order (0: the default order). In 2D the order
    /// chooses among equally Delaunay meshes where four or more particles lie on one circle (the
    /// diagonal of each square of a lattice fill), so a few seeds measure how much a result
    /// depends on that choice; in 3D it gives the same tetrahedra, numbered otherwise, so the
    /// results differ by round-off only.
    pub order_seed: u64,
}

impl Default for RemeshConfig {
    fn default() -> Self {
        Self {
            every: 1,
            min_quality: None,
            alpha: 1.25,
            alpha_boundary: None,
            alpha_bridge: Some(1.0),
            remove_distance: 0.3,
            remove_wall_distance: 0.3,
            insert_size: DEFAULT_INSERT_SIZE,
            insert_at: InsertAt::Centroid,
            surface_insertion: SurfaceInsertion::WallContact,
            constant_count: false,
            repair: true,
            zones: Vec::new(),
            trim_wall_tips: true,
            order_seed: 0,
        }
    }
}

/// Diagnostics of one remesh.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RemeshReport {
    /// Elements kept by the alpha shape.
    pub elements: usize,
    /// Smallest radius-ratio quality.
    pub quality_min: f64,
    /// Largest radius-ratio quality.
    pub quality_max: f64,
    /// Domain measure of the previous mesh at the current positions (before remeshing); `None`
    /// on the first remesh or when particles were added or removed outside the remesher.
    pub volume_before: Option<f64>,
    /// Domain measure of the new mesh.
    pub volume_after: f64,
    /// Particles removed (too close to another particle or to a wall).
    pub removed: usize,
    /// Particles inserted into large elements.
    pub inserted: usize,
    /// Particles in no element.
    pub isolated: usize,
    /// What the tessellation repair did (`None` when built from scratch).
    pub repair: Option<RepairReport>,
}

impl RemeshReport {
    /// Measure created (positive) or destroyed by this remesh.
    pub fn volume_change(&self) -> Option<f64> {
        self.volume_before.map(|b| self.volume_after - b)
    }
}

/// How the particle set changed, for fields that keep per-particle state of their own.
#[derive(Debug, Clone, Default)]
pub struct RemeshChange {
    /// Index map of the removal, if particles were removed.
    pub renumbering: Option<Renumbering>,
    /// Indices of inserted particles (after the removal), with attributes already interpolated.
    pub added: Vec<usize>,
}

/// Why remeshing failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RemeshError {
    /// The particles could not be tessellated.
    #[error("tessellation failed: {0}")]
    Delaunay(#[from] DelaunayError),
    /// A parameter is out of range.
    #[error("remesh parameter `{key}` = {value}: {reason}")]
    Parameter {
        /// The parameter.
        key: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// Result of one remesh.
#[derive(Debug, Clone)]
pub struct Remeshed<D: Dim> {
    /// The new mesh.
    pub mesh: Mesh<D>,
    /// Diagnostics.
    pub report: RemeshReport,
    /// Particle-set changes.
    pub change: RemeshChange,
}

/// Runs the remeshing step and keeps the tessellation between steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Remesher<D: Dim> {
    config: RemeshConfig,
    h: f64,
    tess: Option<Delaunay<D>>,
    ids: Vec<ParticleId>,
    previous: Vec<D::Simplex>,
    /// Against gravity (unit), for the 3D climbing-tetrahedron rule of the alpha shape.
    #[serde(default)]
    up: Option<[f64; 3]>,
    /// Mirror planes (see [`Remesher::set_mirrors`]).
    mirrors: Vec<crate::mesh::MirrorPlane>,
}

impl<D: Dim> Remesher<D> {
    /// A remesher for particle spacing `h` (metres).
    pub fn new(config: RemeshConfig, h: f64) -> Result<Self, RemeshError> {
        let bad = |key, value, reason| Err(RemeshError::Parameter { key, value, reason });
        if !positive(h) {
            return bad("h", h, "the particle spacing must be positive");
        }
        if !at_least(config.alpha, 1.0) {
            return bad("alpha", config.alpha, "alpha below 1 removes elements of a perfect lattice");
        }
        if let Some(a) = config.alpha_boundary {
            if !at_least(a, 1.0) {
                return bad("alpha_boundary", a, "alpha below 1 removes elements of a perfect lattice");
            }
        }
        for (key, v) in [
            ("remove_distance", config.remove_distance),
            ("remove_wall_distance", config.remove_wall_distance),
            ("insert_size", config.insert_size),
        ] {
            if !at_least(v, 0.0) {
                return bad(key, v, "must be zero (off) or positive");
            }
        }
        if config.every == 0 {
            return bad("every", 0.0, "remesh at least every N >= 1 steps, or leave out [remesh]");
        }
        if let Some(q) = config.min_quality {
            if !(q.is_finite() && q > 0.0 && q < 1.0) {
                return bad("min_quality", q, "a radius-ratio quality threshold must be in (0, 1)");
            }
        }
        if config.remove_distance >= 1.0 {
            return bad(
                "remove_distance",
                config.remove_distance,
                "removing particles closer than h would empty a lattice",
            );
        }
        for z in &config.zones {
            if z.region.dims() != D::N {
                return bad("zones.region", z.region.dims() as f64, "a zone needs one coordinate per axis");
            }
            if let Some(hz) = z.h {
                if !positive(hz) {
                    return bad("zones.h", hz, "the spacing must be positive");
                }
            }
            if let Some(a) = z.alpha {
                if !at_least(a, 1.0) {
                    return bad("zones.alpha", a, "alpha below 1 removes elements of a perfect lattice");
                }
            }
        }
        Ok(Self { config, h, tess: None, ids: Vec::new(), previous: Vec::new(), up: None, mirrors: Vec::new() })
    }

    /// Sets gravity, whose opposite direction tells the alpha shape which wall particles stand
    /// above the fluid (a zero vector: none).
    pub fn set_gravity(&mut self, g: &D::Point) {
        let n = g.length();
        self.up = (n > 0.0).then(|| {
            let mut u = [0.0; 3];
            for k in 0..D::N {
                u[k] = -g[k] / n;
            }
            u
        });
    }

    /// Sets the mirror (symmetry) planes: boundary facets on them are neither free surface
    /// nor wall, so the alpha shape does not drop the wall tips they seem to make, and their
    /// particles are not flagged free surface.
    pub fn set_mirrors(&mut self, mirrors: Vec<crate::mesh::MirrorPlane>) {
        self.mirrors = mirrors;
    }

    /// The configuration.
    pub fn config(&self) -> &RemeshConfig {
        &self.config
    }

    /// The global spacing.
    pub fn h(&self) -> f64 {
        self.h
    }

    /// The current tessellation (all particles, before the alpha shape).
    pub fn tessellation(&self) -> Option<&Delaunay<D>> {
        self.tess.as_ref()
    }

    /// Forgets the kept tessellation (the next remesh builds from scratch).
    pub fn reset(&mut self) {
        self.tess = None;
        self.previous.clear();
        self.ids.clear();
    }

    /// Spacing and alpha per particle when zones exist.
    fn local_fields(&self, pts: &[D::Point]) -> (Option<Vec<f64>>, Option<Vec<f64>>) {
        if self.config.zones.is_empty() {
            return (None, None);
        }
        let hs = pts.iter().map(|p| zone_spacing(&self.config.zones, self.h, p.coords())).collect();
        let mut alphas = vec![self.config.alpha; pts.len()];
        let mut any_alpha = false;
        for (i, p) in pts.iter().enumerate() {
            for z in self.config.zones.iter().filter(|z| z.region.contains(p.coords())) {
                if let Some(a) = z.alpha {
                    alphas[i] = a;
                    any_alpha = true;
                }
            }
        }
        (Some(hs), any_alpha.then_some(alphas))
    }

    /// One remeshing step over `particles` (positions already moved).
    pub fn remesh(&mut self, particles: &mut Particles<D>) -> Result<Remeshed<D>, RemeshError> {
        let mut report = RemeshReport::default();
        let unchanged = self.tess.is_some() && self.ids.as_slice() == particles.ids();
        if unchanged && !self.previous.is_empty() {
            report.volume_before = Some(total_measure::<D>(particles.positions(), &self.previous));
        }
        // 1. Tessellate.
        let mut tess = match self.tess.take() {
            Some(mut t) if unchanged && self.config.repair => {
                report.repair = Some(t.repair(particles.positions())?);
                t
            }
            _ => Delaunay::<D>::with_options(
                particles.positions(),
                Options { frame: Some(FRAME_MARGIN), order_seed: self.config.order_seed, ..Options::default() },
            )?,
        };
        // Exact duplicates are not vertices: remove them as particles too (a wall particle is
        // kept and its fluid twin dropped).
        let mut remove = vec![false; particles.len()];
        for &(dup, kept) in tess.duplicates() {
            let (d, k) = (dup as usize, kept as usize);
            let victim = if particles.flags()[d].contains(Flags::WALL) { k } else { d };
            if !particles.flags()[victim].contains(Flags::WALL) {
                remove[victim] = true;
            }
        }
        // 2. Remove particles too close to another one or to a wall.
        let (hs, _) = self.local_fields(particles.positions());
        self.mark_removals(&tess, particles, hs.as_deref(), &mut remove);
        let mut change = RemeshChange::default();
        if remove.iter().any(|&r| r) {
            for (v, &r) in remove.iter().enumerate() {
                if r {
                    tess.remove_vertex(v as u32)?;
                }
            }
            let ren = particles.remove(&remove);
            tess.renumber(&ren.new_index, particles.len());
            report.removed = ren.removed.len();
            change.renumbering = Some(ren);
        }
        // 3. Alpha shape.
        let (hs, alphas) = self.local_fields(particles.positions());
        let previous = self.previous_simplices(particles.ids());
        let previous = previous.as_ref();
        let mut mesh = self.shape(&tess, particles, hs.as_deref(), alphas.as_deref(), previous);
        // 4. Insert particles into large elements, then recover the shape again.
        if self.config.insert_size > 0.0 {
            let limit = if self.config.constant_count { report.removed } else { usize::MAX };
            let added = self.insert(&mut tess, particles, &mesh, hs.as_deref(), limit)?;
            if !added.is_empty() {
                report.inserted = added.len();
                change.added = added;
                let (hs, alphas) = self.local_fields(particles.positions());
                mesh = self.shape(&tess, particles, hs.as_deref(), alphas.as_deref(), previous);
            }
        }
        // 5. Flags and diagnostics.
        let materials = particles.materials().to_vec();
        mesh.update_flags(particles.flags_mut(), &materials);
        report.elements = mesh.len();
        (report.quality_min, report.quality_max) = mesh.quality_range(particles.positions());
        report.volume_after = mesh.total_measure(particles.positions());

        report.isolated = particles.flags().iter().filter(|f| f.contains(Flags::ISOLATED)).count();
        self.previous = mesh.elements.clone();
        self.ids = particles.ids().to_vec();
        self.tess = Some(tess);
        Ok(Remeshed { mesh, report, change })
    }

    /// Last step's simplices whose particles all remain, in today's numbering (`ids`), for the
    /// bridging and wall-corner tests (none on the first remesh, which has no last step).
    fn previous_simplices(&self, ids: &[u64]) -> Option<LastSimplices> {
        if self.ids.is_empty() {
            return None;
        }
        Some(LastSimplices::new::<D>(self.previous_nodes(ids), ids.len()))
    }

    /// Last step's simplices whose particles all remain, in today's numbering (`ids`, sorted as
    /// particle ids always are), flat with `D + 1` nodes each.
    fn previous_nodes(&self, ids: &[u64]) -> Vec<u32> {
        // Last step's index -> today's (`GONE`: removed).
        const GONE: u32 = u32::MAX;
        let now = crate::particles::carry_over(&self.ids, ids);
        let mut nodes = Vec::with_capacity(self.previous.len() * D::V);
        for s in &self.previous {
            let mut m = [GONE; 4];
            for (k, &v) in s.as_ref().iter().enumerate() {
                m[k] = now[v as usize];
            }
            if !m[..D::V].contains(&GONE) {
                nodes.extend_from_slice(&m[..D::V]);
            }
        }
        nodes
    }

    fn shape(
        &self,
        tess: &Delaunay<D>,
        particles: &Particles<D>,
        hs: Option<&[f64]>,
        alphas: Option<&[f64]>,
        previous: Option<&LastSimplices>,
    ) -> Mesh<D> {
        let spacing = match hs {
            Some(h) => Spacing::PerNode(h),
            None => Spacing::Global(self.h),
        };
        let params = AlphaParams {
            alpha: self.config.alpha,
            alpha_boundary: self.config.alpha_boundary,
            trim_wall_tips: self.config.trim_wall_tips,
            alpha_per_node: alphas,
            spacing,
            // Without `alpha_bridge` the last step still serves the wall-corner rule.
            last_mesh: previous.map(|simplices| LastMesh {
                bridge_alpha: self.config.alpha_bridge.unwrap_or(f64::INFINITY),
                simplices,
            }),
            up: self.up,
            mirrors: &self.mirrors,
        };
        alpha_shape::<D>(tess, particles.positions(), particles.flags(), &params)
    }

    /// Marks particles closer than `remove_distance * h` to another particle (the interior one
    /// of the two goes, else the younger) or closer than `remove_wall_distance * h` to a wall
    /// particle or a wall facet it faces.
    /// Wall particles are never removed. Nearest neighbours are always Delaunay edges, so the
    /// tessellation's edges are the only pairs to test.
    fn mark_removals(&self, tess: &Delaunay<D>, particles: &Particles<D>, hs: Option<&[f64]>, remove: &mut [bool]) {
        let (pts, flags) = (particles.positions(), particles.flags());
        let h_at = |i: usize| hs.map_or(self.h, |h| h[i]);
        let (gamma, gamma_wall) = (self.config.remove_distance, self.config.remove_wall_distance);
        if gamma == 0.0 && gamma_wall == 0.0 {
            return;
        }
        let wall = |i: usize| flags[i].contains(Flags::WALL);
        let mut r: [&D::Point; 4] = [&pts[0]; 4];
        for (_, s) in tess.simplices() {
            let ids = s.as_ref();
            for a in 0..D::V {
                for b in a + 1..D::V {
                    let (i, j) = (ids[a] as usize, ids[b] as usize);
                    if remove[i] || remove[j] || (wall(i) && wall(j)) {
                        continue;
                    }
                    let d = (pts[i] - pts[j]).length();
                    let victim = match (wall(i), wall(j)) {
                        (true, false) if d < gamma_wall * h_at(j) => j,
                        (false, true) if d < gamma_wall * h_at(i) => i,
                        (false, false) if d < gamma * h_at(i).min(h_at(j)) => {
                            // Removing a free-surface particle takes the surface's elements
                            // with it; an interior one leaves no gap.
                            let surface = |k: usize| flags[k].intersects(Flags::FREE_SURFACE | Flags::ISOLATED);
                            match (surface(i), surface(j)) {
                                (true, false) => j,
                                (false, true) => i,
                                _ if particles.ids()[i] > particles.ids()[j] => i,
                                _ => j,
                            }
                        }
                        _ => continue,
                    };
                    remove[victim] = true;
                }
            }
            // A fluid particle facing a wall facet: its height over the facet.
            if gamma_wall > 0.0 {
                let free: Vec<usize> = ids.iter().map(|&v| v as usize).filter(|&v| !wall(v)).collect();
                if let [v] = free[..] {
                    if remove[v] {
                        continue;
                    }
                    gather::<D>(pts, ids, &mut r);
                    let vol = D::signed_measure(&r[..D::V]).abs();
                    let facet: Vec<&D::Point> =
                        ids.iter().filter(|&&w| w as usize != v).map(|&w| &pts[w as usize]).collect();
                    let area = D::facet_measure(&facet);
                    // Only when the particle faces the facet itself: its foot on the facet's
                    // plane lies inside the facet. A facet slanted across two wall layers or a
                    // corner passes near particles that are far from every wall particle (in 3D
                    // this removed a lattice fill's particles along the walls).
                    let faces = foot_inside::<D>(&pts[v], &facet);
                    if faces && area > 0.0 && D::N as f64 * vol / area < gamma_wall * h_at(v) {
                        remove[v] = true;
                    }
                }
            }
        }
    }

    /// Inserts a particle into each element larger than `insert_size` lattice cells of its
    /// spacing (the largest first, at most `limit`). Returns the new particles' indices.
    fn insert(
        &self,
        tess: &mut Delaunay<D>,
        particles: &mut Particles<D>,
        mesh: &Mesh<D>,
        hs: Option<&[f64]>,
        limit: usize,
    ) -> Result<Vec<usize>, RemeshError> {
        let pts = particles.positions();
        let flags = particles.flags();
        let cell = lattice_cell_measure(D::N);
        let mut big: Vec<(f64, usize)> = Vec::new();
        for (e, s) in mesh.elements.iter().enumerate() {
            let ids = s.as_ref();
            // Walls and inlets keep their own particles (an inlet renews its rows itself).
            if ids.iter().all(|&v| flags[v as usize].intersects(Flags::WALL | Flags::INLET)) {
                continue;
            }
            if !self.config.surface_insertion.allows(ids, flags) {
                continue;
            }
            let h = hs.map_or(self.h, |h| ids.iter().map(|&v| h[v as usize]).sum::<f64>() / D::V as f64);
            let m = mesh.measure(pts, e);
            if m > self.config.insert_size * cell * h.powi(D::N as i32) {
                big.push((m, e));
            }
        }
        big.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        big.truncate(limit);
        let mut added = Vec::with_capacity(big.len());
        for (_, e) in big {
            let s = mesh.elements[e];
            let ids = s.as_ref();
            let pts = particles.positions();
            let (p, weights): (D::Point, Vec<(usize, f64)>) = match self.config.insert_at {
                InsertAt::Centroid => {
                    let mut r: [&D::Point; 4] = [&pts[0]; 4];
                    gather::<D>(pts, ids, &mut r);
                    (centroid::<D>(&r[..D::V]), ids.iter().map(|&v| (v as usize, 1.0 / D::V as f64)).collect())
                }
                InsertAt::LongestEdge => {
                    let mut best = (0.0, 0, 1);
                    for a in 0..D::V {
                        for b in a + 1..D::V {
                            let l = (pts[ids[a] as usize] - pts[ids[b] as usize]).norm_sq();
                            if l > best.0 {
                                best = (l, a, b);
                            }
                        }
                    }
                    let (i, j) = (ids[best.1] as usize, ids[best.2] as usize);
                    ((pts[i] + pts[j]) * 0.5, vec![(i, 0.5), (j, 0.5)])
                }
            };
            // The new particle inherits kind and material from a non-wall node of the element.
            let src = ids
                .iter()
                .map(|&v| v as usize)
                .find(|&v| !particles.flags()[v].contains(Flags::WALL))
                .unwrap_or(ids[0] as usize);
            let kind = particles.flags()[src] & (Flags::FLUID | Flags::SOLID);
            let material = particles.materials()[src];
            let k = particles.add_interpolated(p, kind, material, &weights);
            tess.grow(particles.len());
            tess.insert(particles.positions(), k as u32)?;
            added.push(k);
        }
        Ok(added)
    }
}

/// Whether the orthogonal projection of `p` on the plane of the triangle `facet` lies inside
/// it. In 2D (a wall edge) it answers yes: the plain height test is kept there, the measured
/// dam-break figures were taken with it.
fn foot_inside<D: Dim>(p: &D::Point, facet: &[&D::Point]) -> bool {
    if facet.len() == 2 {
        return true;
    }
    let a = *facet[0];
    let d = *p - a;
    match facet.len() {
        3 => {
            let (e1, e2) = (*facet[1] - a, *facet[2] - a);
            let (g11, g12, g22) = (e1.norm_sq(), e1.dot_with(&e2), e2.norm_sq());
            let (b1, b2) = (d.dot_with(&e1), d.dot_with(&e2));
            let det = g11 * g22 - g12 * g12;
            if det <= 0.0 {
                return false;
            }
            let (c1, c2) = ((b1 * g22 - b2 * g12) / det, (b2 * g11 - b1 * g12) / det);
            c1 >= 0.0 && c2 >= 0.0 && c1 + c2 <= 1.0
        }
        _ => true,
    }
}

/// `v` is finite and at least `lo` (NaN fails).
fn at_least(v: f64, lo: f64) -> bool {
    v.is_finite() && v >= lo
}

/// `v` is finite and positive (NaN fails).
fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

/// The unit of `insert_size`: the measure of the largest Delaunay cell of a cubic lattice of
/// unit spacing, 1/2 in 2D (half a square) and 1/3 in 3D (the central tetrahedron of a cube's
/// five-tetrahedron split). Round-off picks the split of each co-spherical cube of a lattice
/// fill, and against the regular tetrahedron (1/(6 sqrt 2)) the central one is 2.8 times too
/// large: a 3D tank at rest gained 8 % particles at cube centres in 0.5 s.
pub fn lattice_cell_measure(n: usize) -> f64 {
    if n == 2 { 0.5 } else { 1.0 / 3.0 }
}

/// Default `insert_size`: 1.6 regular triangles of edge `h` (sqrt(3)/4 each) in 2D, the
/// threshold the 2D figures were measured with (the same product in floating point).
pub const DEFAULT_INSERT_SIZE: f64 = 1.385_640_646_055_101_8;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};
    use crate::particles::Attr;

    fn block2(nx: usize, ny: usize, h: f64, wall_rows: usize) -> Particles<D2> {
        let mut p = Particles::<D2>::new();
        for j in 0..ny {
            for i in 0..nx {
                let f = if j < wall_rows { Flags::WALL } else { Flags::FLUID };
                p.add(D2::point(&[i as f64 * h, j as f64 * h]), f, 0);
            }
        }
        p
    }

    #[test]
    fn a_resting_block_keeps_its_volume_and_flags_its_surface() {
        let h = 0.1;
        let mut p = block2(11, 11, h, 0);
        let mut r = Remesher::<D2>::new(RemeshConfig::default(), h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        assert!((out.report.volume_after - 1.0).abs() < 1e-12);
        assert_eq!(out.report.volume_before, None);
        assert_eq!((out.report.removed, out.report.inserted, out.report.isolated), (0, 0, 0));
        let surface = p.flags().iter().filter(|f| f.contains(Flags::FREE_SURFACE)).count();
        assert_eq!(surface, 40);
        let again = r.remesh(&mut p).unwrap();
        assert_eq!(again.report.volume_before, Some(again.report.volume_after));
        assert!(again.report.repair.is_some());
    }

    #[test]
    fn a_3d_lattice_moved_by_round_off_gets_no_particle_inserted() {
        // Round-off picks how each co-spherical cube of a lattice fill is split; a split in five
        // has a central tetrahedron of h^3 / 3, 2.8 regular tetrahedra of edge h, which the
        // old unit of insert_size (the regular simplex) filled with a particle at the cube's
        // centre. Against the lattice cell nothing is inserted, while such cells are present.
        let h = 0.1;
        let mut p = Particles::<D3>::new();
        let mut r = crate::point_sets::SplitMix::new(3);
        for k in 0..6 {
            for j in 0..6 {
                for i in 0..6 {
                    p.add(D3::point(&[i as f64 * h, j as f64 * h, k as f64 * h]), Flags::FLUID, 0);
                }
            }
        }
        let mut rm = Remesher::<D3>::new(RemeshConfig::default(), h).unwrap();
        let mut central = 0;
        for _ in 0..5 {
            for q in p.positions_mut() {
                for c in 0..3 {
                    q[c] += 1e-12 * r.symmetric();
                }
            }
            let out = rm.remesh(&mut p).unwrap();
            assert_eq!(out.report.inserted, 0, "{:?}", out.report);
            let pts = p.positions();
            central += (0..out.mesh.len()).filter(|&e| out.mesh.measure(pts, e) > 0.3 * h.powi(3)).count();
        }
        assert!(central > 0, "no five-tetrahedron split: the test proves nothing");
        assert_eq!(p.len(), 216);
    }

    #[test]
    fn a_gap_closing_between_two_surfaces_is_bridged_only_below_alpha_bridge() {
        // Two fluid slabs 4 h apart, then moved to 2.1 h: the elements across the gap have
        // R = (h^2 / 4 + g^2) / (2 g) = 1.11 h, inside alpha = 1.25 but outside alpha_bridge =
        // 1.0, so only the plain alpha shape closes the gap (adding 10 h x 2.1 h of volume).
        let h = 0.1;
        let slabs = |gap: f64| {
            let mut p = Particles::<D2>::new();
            for j in 0..3 {
                for i in 0..11 {
                    p.add(D2::point(&[i as f64 * h, j as f64 * h]), Flags::FLUID, 0);
                }
            }
            for j in 0..3 {
                for i in 0..11 {
                    p.add(D2::point(&[i as f64 * h, (2.0 + gap + j as f64) * h]), Flags::FLUID, 0);
                }
            }
            p
        };
        for (bridge, closes) in [(None, true), (Some(1.0), false)] {
            let cfg = RemeshConfig {
                alpha_bridge: bridge,
                insert_size: 0.0,
                remove_distance: 0.0,
                ..RemeshConfig::default()
            };
            let mut r = Remesher::<D2>::new(cfg, h).unwrap();
            let mut p = slabs(4.0);
            let apart = r.remesh(&mut p).unwrap().report.volume_after;
            // Move the upper slab down by 1.9 h (same particles, so the ids carry over).
            let near = slabs(2.1);
            p.positions_mut().copy_from_slice(near.positions());
            let after = r.remesh(&mut p).unwrap().report.volume_after;
            let gained = after - apart;
            assert_eq!(gained > 0.5 * 10.0 * 2.1 * h * h, closes, "{bridge:?}: gained {gained}");
        }
    }

    #[test]
    fn a_mirror_plane_is_no_boundary_for_the_boundary_alpha() {
        // A block of fluid against the mirror plane x = 0, with a hole beside the plane: the
        // particle at (h, 3h) is missing, the ones above and below it are 0.1 h further away
        // and the one right of it 0.3 h. The hole's Delaunay cells are (0, 3h), (h, 1.9h),
        // (h, 4.1h) with R = 1.105 h, which touches the plane, and (h, 1.9h), (2.3h, 3h),
        // (h, 4.1h) with R = 1.115 h: outside `alpha_boundary` = 1.0, inside `alpha`. In the
        // whole block (the half and its mirror image) the hole is inside the fluid and both
        // stay; the half must keep them too, since the plane continues the domain rather than
        // bounding it. Without the mirror, x = 0 is a free surface and the first cell goes
        // (the control: the boundary alpha is in effect).
        let h = 0.1;
        let block = |whole: bool| {
            let mut p = Particles::<D2>::new();
            let from = if whole { -6 } else { 0 };
            for j in 0..7 {
                for i in from..=6i32 {
                    let (x, y) = match (i.abs(), j) {
                        (1, 3) => continue,
                        (1, 2) => (i as f64, 1.9),
                        (1, 4) => (i as f64, 4.1),
                        (2, 3) => (2.3 * i.signum() as f64, 3.0),
                        _ => (i as f64, j as f64),
                    };
                    p.add(D2::point(&[x * h, y * h]), Flags::FLUID, 0);
                }
            }
            p
        };
        let volume = |whole: bool, mirror: bool| {
            let cfg = RemeshConfig {
                alpha_boundary: Some(1.0),
                insert_size: 0.0,
                remove_distance: 0.0,
                ..RemeshConfig::default()
            };
            let mut r = Remesher::<D2>::new(cfg, h).unwrap();
            if mirror {
                r.set_mirrors(vec![crate::mesh::MirrorPlane { axis: 0, offset: 0.0, within: None }]);
            }
            let mut p = block(whole);
            r.remesh(&mut p).unwrap();
            // Again, with the flags of the first mesh (the alpha for "last step's boundary").
            r.remesh(&mut p).unwrap().report.volume_after
        };
        let (half, whole, open) = (volume(false, true), volume(true, false), volume(false, false));
        assert!((whole - 2.0 * 6.0 * 6.0 * h * h).abs() < 1e-12, "the whole block keeps its hole closed: {whole}");
        assert!((2.0 * half - whole).abs() < 1e-12, "half {half}, whole {whole}");
        assert!((half - open - 1.1 * h * h).abs() < 1e-12, "without the mirror: {open}, with it: {half}");
    }

    #[test]
    fn surface_elements_get_particles_only_where_surface_insertion_allows() {
        // A lattice whose top row has a gap of three particles at the middle: the large
        // elements bridging it have free-surface nodes and no wall node.
        let h = 0.1;
        let build = || -> Particles<D2> {
            let mut p = Particles::<D2>::new();
            for j in 0..5 {
                for i in 0..11 {
                    if j == 4 && (4..=6).contains(&i) {
                        continue;
                    }
                    p.add(D2::point(&[i as f64 * h, j as f64 * h]), Flags::FLUID, 0);
                }
            }
            p
        };
        for (mode, inserts) in [(SurfaceInsertion::Everywhere, true), (SurfaceInsertion::Never, false)] {
            let mut p = build();
            // A first remesh without insertion flags the surface.
            let flagging = RemeshConfig { insert_size: 0.0, alpha: 3.0, ..RemeshConfig::default() };
            Remesher::<D2>::new(flagging, h).unwrap().remesh(&mut p).unwrap();
            let cfg = RemeshConfig { surface_insertion: mode, alpha: 3.0, ..RemeshConfig::default() };
            let out = Remesher::<D2>::new(cfg, h).unwrap().remesh(&mut p).unwrap();
            assert_eq!(out.report.inserted > 0, inserts, "{mode:?}: {:?}", out.report);
        }
    }

    #[test]
    fn a_3d_lattice_in_a_walled_tank_loses_no_particle_to_slanted_wall_facets() {
        // Fluid cells 5 x 5 x 3 at spacing h, walls two layers thick on the floor and the four
        // sides rising above the water, all on one lattice: every fluid particle is at least h
        // from every wall particle, so none is too close to a wall. Tetrahedra of three wall
        // particles from two layers have slanted facets whose planes pass near fluid
        // particles; measuring the height over such a plane removed one here (and 20 of 75 in
        // the 3D tank of tests/fluid.rs).
        let h = 0.1;
        let mut p = Particles::<D3>::new();
        for k in -2..7i32 {
            for j in -2..7i32 {
                for i in -2..7i32 {
                    let inside = (0..5).contains(&i) && (0..5).contains(&j) && (0..3).contains(&k);
                    let x = D3::point(&[(i as f64 + 0.5) * h, (j as f64 + 0.5) * h, (k as f64 + 0.5) * h]);
                    if inside {
                        p.add(x, Flags::FLUID, 0);
                    } else if k < 0 || !(0..5).contains(&i) || !(0..5).contains(&j) {
                        p.add(x, Flags::WALL, 0);
                    }
                }
            }
        }
        let mut r = Remesher::<D3>::new(RemeshConfig { insert_size: 0.0, ..RemeshConfig::default() }, h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        assert_eq!(out.report.removed, 0, "{:?}", out.report);
    }

    #[test]
    fn close_particles_and_particles_at_walls_are_removed_never_walls() {
        let h = 0.1;
        let mut p = block2(11, 6, h, 1);
        let close = p.add(D2::point(&[0.51 + 0.02 * h, 0.3]), Flags::FLUID, 0);
        let near_wall = p.add(D2::point(&[0.25, 0.02]), Flags::FLUID, 0);
        let ids = (p.ids()[close], p.ids()[near_wall]);
        let walls = p.flags().iter().filter(|f| f.contains(Flags::WALL)).count();
        let mut r = Remesher::<D2>::new(RemeshConfig { insert_size: 0.0, ..RemeshConfig::default() }, h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        // The particle next to (0.5, 0.3) is newer than it, so it goes; so does the one at the wall.
        assert!(p.index_of(ids.0).is_none() && p.index_of(ids.1).is_none(), "{:?}", out.report);
        assert_eq!(out.report.removed, 2);
        assert_eq!(p.flags().iter().filter(|f| f.contains(Flags::WALL)).count(), walls);
        let ren = out.change.renumbering.unwrap();
        assert_eq!(ren.removed, vec![ids.0, ids.1]);
        p.check_consistency().unwrap();
        r.tessellation().unwrap().validate(p.positions()).unwrap();
    }

    #[test]
    fn large_elements_get_a_particle_with_interpolated_attributes() {
        let h = 0.1;
        let mut p = Particles::<D2>::new();
        // A lattice with a 3x3 hole in the middle; with a generous alpha the hole is meshed by
        // large elements.
        for j in 0..11 {
            for i in 0..11 {
                if (4..=6).contains(&i) && (4..=6).contains(&j) {
                    continue;
                }
                p.add(D2::point(&[i as f64 * h, j as f64 * h]), Flags::FLUID, 3);
            }
        }
        let f = Attr::<f64>::new("f");
        p.register(&f).unwrap();
        let vals: Vec<f64> = p.positions().iter().map(|x| x.x + 2.0 * x.y).collect();
        p.get_mut(&f).unwrap().copy_from_slice(&vals);
        let n0 = p.len();
        let cfg =
            RemeshConfig { alpha: 3.0, remove_distance: 0.0, remove_wall_distance: 0.0, ..RemeshConfig::default() };
        let mut r = Remesher::<D2>::new(cfg, h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        assert!(out.report.inserted > 0);
        assert_eq!(p.len(), n0 + out.report.inserted);
        for &k in &out.change.added {
            let x = p.positions()[k];
            assert!((p.get(&f).unwrap()[k] - (x.x + 2.0 * x.y)).abs() < 1e-12, "linear fields are reproduced");
            assert_eq!(p.materials()[k], 3);
            assert!(x.x > 0.3 && x.x < 0.7 && x.y > 0.3 && x.y < 0.7);
        }
        r.tessellation().unwrap().validate(p.positions()).unwrap();
        // With a constant particle count nothing is inserted when nothing was removed.
        let mut q = p.clone();
        let mut r2 =
            Remesher::<D2>::new(RemeshConfig { constant_count: true, alpha: 3.0, ..RemeshConfig::default() }, h)
                .unwrap();
        let out2 = r2.remesh(&mut q).unwrap();
        assert_eq!(out2.report.inserted, out2.report.removed.min(out2.report.inserted));
        assert!(q.len() <= p.len());
    }

    #[test]
    fn refinement_zones_insert_only_where_h_is_smaller() {
        let h = 0.1;
        let mut p = block2(11, 11, h, 0);
        let zone = RefinementZone {
            region: Region::Box { min: vec![0.0, 0.0], max: vec![0.3, 0.3] },
            h: Some(0.05),
            alpha: Some(3.0),
        };
        let cfg = RemeshConfig { zones: vec![zone], ..RemeshConfig::default() };
        let mut r = Remesher::<D2>::new(cfg, h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        assert!(out.report.inserted > 0);
        for &k in &out.change.added {
            let x = p.positions()[k];
            assert!(x.x <= 0.3 + 1e-9 && x.y <= 0.3 + 1e-9, "inserted at {x:?}");
        }
    }

    #[test]
    fn repaired_and_rebuilt_remeshes_agree_after_motion() {
        let h = 0.1;
        let mut p = block2(15, 15, h, 0);
        let mut r =
            Remesher::<D2>::new(RemeshConfig { insert_size: 0.0, remove_distance: 0.0, ..RemeshConfig::default() }, h)
                .unwrap();
        r.remesh(&mut p).unwrap();
        let mut rng = crate::point_sets::SplitMix::new(4);
        for x in p.positions_mut() {
            x.x += 0.2 * h * rng.symmetric() + 0.3 * h * (x.y * 3.0).sin();
            x.y += 0.2 * h * rng.symmetric();
        }
        let mut fresh = p.clone();
        let a = r.remesh(&mut p).unwrap();
        let mut r2 = Remesher::<D2>::new(r.config().clone(), h).unwrap();
        let b = r2.remesh(&mut fresh).unwrap();
        let canon = |m: &Mesh<D2>| {
            let mut v: Vec<[u32; 3]> = m
                .elements
                .iter()
                .map(|s| {
                    let mut t = *s;
                    t.sort_unstable();
                    t
                })
                .collect();
            v.sort_unstable();
            v
        };
        assert_eq!(canon(&a.mesh), canon(&b.mesh));
        assert!(a.report.volume_before.is_some());
    }

    #[test]
    fn parameters_out_of_range_are_rejected() {
        let e = Remesher::<D2>::new(RemeshConfig { alpha: 0.9, ..RemeshConfig::default() }, 0.1).unwrap_err();
        assert!(e.to_string().contains("alpha"));
        assert!(Remesher::<D2>::new(RemeshConfig::default(), 0.0).is_err());
        assert!(Remesher::<D3>::new(RemeshConfig { remove_distance: -1.0, ..RemeshConfig::default() }, 0.1).is_err());
        let z = RefinementZone { region: Region::Ball { center: vec![0.0, 0.0], radius: 1.0 }, h: None, alpha: None };
        assert!(Remesher::<D3>::new(RemeshConfig { zones: vec![z], ..RemeshConfig::default() }, 0.1).is_err());
    }

    #[test]
    fn a_3d_block_is_remeshed_and_its_volume_known() {
        let h = 0.1;
        let mut p = Particles::<D3>::new();
        for k in 0..6 {
            for j in 0..6 {
                for i in 0..6 {
                    p.add(D3::point(&[i as f64 * h, j as f64 * h, k as f64 * h]), Flags::FLUID, 0);
                }
            }
        }
        let mut r = Remesher::<D3>::new(RemeshConfig::default(), h).unwrap();
        let out = r.remesh(&mut p).unwrap();
        assert!((out.report.volume_after - 0.125).abs() < 1e-12);
        assert!(out.report.quality_min > 0.0);
    }
}
