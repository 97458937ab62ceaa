//! Delaunay tessellation in 2D and 3D, written for the PFEM hot loop.
//!
//! Incremental Bowyer–Watson insertion with exact predicates, BRIO/Hilbert insertion order and a
//! visibility walk from the last created simplex. The convex hull is closed with *ghost* simplices
//! through a vertex at infinity ([`INF`]), so every facet has a neighbour and hull points need no
//! special cases. Points on collinear/coplanar rows, exact lattices (co-circular everywhere) and
//! near-duplicates are handled exactly; exact duplicates are skipped and reported (or rejected).
//!
//! Storage is flat: per simplex its vertex ids and its neighbours, a neighbour being encoded as
//! `cell << 2 | mirror_slot` (the slot of this simplex in the neighbour's neighbour array), which
//! makes re-linking after an insertion or a flip a constant-time write.
//!
//! [`Delaunay::repair`] (in `repair.rs`) restores the Delaunay property after the points moved,
//! by flips, local rebuilds where simplices inverted, and a full rebuild only as a last resort.

mod check;
mod repair;
mod topology;

pub use repair::{RepairPolicy, RepairReport};

use crate::math::{Dim, StaticBounds, Vector, VertexArray};
use crate::spatial_sort::brio_order;

/// The vertex at infinity closing the convex hull.
pub const INF: u32 = u32::MAX;
/// Marks a free simplex slot (stored in the first vertex entry).
const DEAD: u32 = u32::MAX - 1;
/// "No cell".
const NONE: u32 = u32::MAX;
/// Cells are addressed with 30 bits in the neighbour encoding.
const MAX_CELLS: usize = 1 << 30;

/// Why a tessellation could not be built or updated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DelaunayError {
    /// Not enough points for one simplex.
    #[error("a {dim} Delaunay tessellation needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// "2D" or "3D".
        dim: &'static str,
        /// D + 1.
        needed: usize,
        /// Points given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("point {index} has a non-finite coordinate {coords:?}")]
    NonFinite {
        /// Index of the point.
        index: usize,
        /// Its coordinates.
        coords: Vec<f64>,
    },
    /// The points do not span the space.
    #[error("all {points} distinct points are {what}: a {dim} tessellation needs {needed} affinely independent points")]
    Degenerate {
        /// "2D" or "3D".
        dim: &'static str,
        /// Number of points.
        points: usize,
        /// "coincident", "collinear" or "coplanar".
        what: &'static str,
        /// D + 1.
        needed: usize,
    },
    /// Two points coincide and duplicates are rejected.
    #[error("point {index} coincides with point {other} at {coords:?}")]
    Duplicate {
        /// The later point.
        index: usize,
        /// The point already in the tessellation.
        other: usize,
        /// The shared coordinates.
        coords: Vec<f64>,
    },
    /// `repair` was given a different number of points than the tessellation holds.
    #[error(
        "the tessellation holds {expected} points but {got} positions were given; insert or remove points explicitly"
    )]
    PointCountMismatch {
        /// Points in the tessellation.
        expected: usize,
        /// Positions given.
        got: usize,
    },
    /// More simplices than the 30-bit cell addressing allows.
    #[error("the tessellation would need more than {MAX_CELLS} simplices")]
    TooLarge,
    /// [`Options::frame`] is not a positive finite margin.
    #[error("the frame margin must be positive and finite, got {margin}")]
    BadFrame {
        /// The margin given.
        margin: f64,
    },
}

/// What to do with points that coincide exactly with an earlier point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Duplicates {
    /// Leave them out of the tessellation and list them in [`Delaunay::duplicates`].
    #[default]
    Skip,
    /// Fail with [`DelaunayError::Duplicate`].
    Reject,
}

/// Counters of the work done, for diagnostics and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Points inserted.
    pub inserted: u64,
    /// Walk steps while locating points.
    pub walk_steps: u64,
    /// Simplices removed by insertion cavities.
    pub cavity_cells: u64,
    /// 2D vertices removed by flips (the others from a fresh tessellation of their star).
    #[serde(default)]
    pub removed_by_flips: u64,
}

/// A Delaunay tessellation over an indexed point set.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct Delaunay<D: Dim> {
    /// Coordinates in insertion order (local vertex ids): walks and predicates touch memory
    /// in the order the curve visits space, whatever the caller's point order.
    pos: Vec<D::Point>,
    /// Local id -> caller's point index.
    to_user: Vec<u32>,
    /// Caller's point index -> local id (NONE when unknown).
    to_local: Vec<u32>,
    /// Cells: vertices, neighbours and a visit mark side by side, so that the walk, the cavity
    /// search and the conflict tests touch one place per cell.
    cells: Vec<Cell<D>>,
    free: Vec<u32>,
    /// Per local vertex: whether it is a vertex of the tessellation now.
    is_vtx: Vec<bool>,
    /// Per local vertex: one live cell having it as a vertex, or NONE when it is not a vertex.
    /// Made lazily (a build does not make it, see `vertex_cells_valid`); once made, flips,
    /// local rebuilds, removals and insertions of known points keep it.
    vertex_cell: Vec<u32>,
    vertex_cells_valid: bool,
    /// Exact duplicates as caller indices: (skipped point, vertex it coincides with).
    duplicates: Vec<(u32, u32)>,
    policy: Duplicates,
    epoch: u32,
    hint: u32,
    rng: u64,
    #[serde(skip)]
    scratch: Scratch<D>,
    counters: Counters,
    options: Options,
    /// Frame corners are the local vertices `0..n_frame` (none without a frame).
    n_frame: u32,
    /// Box the caller's points must stay in for the frame to remain valid.
    frame_safe: Option<Aabb<D>>,
    /// Static filter bounds for the points of a build from scratch (frame corners excepted),
    /// set once the corners are in; disabled outside [`Delaunay::with_frame`], where points may
    /// move or arrive outside their box.
    #[serde(skip)]
    bounds: StaticBounds,
    /// The previous positions' buffer, kept for the next repair's moved positions: a fresh
    /// allocation of that size costs a page fault per 4 KiB (a tenth of a 2D repair at 1e6
    /// points).
    #[serde(skip)]
    spare_pos: Vec<D::Point>,
}

/// Build options.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Options {
    /// What to do with exact duplicates.
    pub duplicates: Duplicates,
    /// Surround the points with a fixed frame: the corners of their bounding box grown by
    /// `margin` times its largest extent are inserted first, so the convex hull is the frame's
    /// box and never changes while points move (repair then has no hull to maintain). Cells
    /// touching the frame are not reported by [`Delaunay::simplices`]; their circumradius is
    /// at least about `margin` times the extent, so no alpha shape keeps them and the PFEM mesh
    /// is the same as without the frame. Points leaving the box grown by `margin / 2` make
    /// [`Delaunay::repair`] rebuild with a new frame. Must be positive (at 0 a point could sit
    /// on a corner) and finite.
    pub frame: Option<f64>,
    /// Seed of the insertion order's random rounds (0, the default, is the order every build
    /// has had; builds of at most 64 points have one round and ignore it). A 2D tessellation
    /// breaks its ties (four or more points on one circle, as in every square of a lattice) by
    /// insertion order, so another seed gives another, equally Delaunay mesh of a lattice: a
    /// way to measure how much a result depends on that choice. A 3D tessellation breaks its
    /// ties by a symbolic perturbation: another seed gives the same tetrahedra, numbered
    /// otherwise (so a run's sums go in another order and its results differ by round-off).
    pub order_seed: u64,
}

/// An axis-aligned box: (lower corner, upper corner).
type Aabb<D> = (<D as Dim>::Point, <D as Dim>::Point);

/// The frame corners for `pts` and the box inside which points keep it valid.
fn frame_corners<D: Dim>(pts: &[D::Point], margin: f64) -> (Vec<D::Point>, Aabb<D>) {
    let (lo, hi) = crate::spatial_sort::bounding_box::<D>(pts);
    let mut ext = 0.0f64;
    for k in 0..D::N {
        ext = ext.max(hi[k] - lo[k]);
    }
    let ext = if ext > 0.0 { ext } else { 1.0 };
    let (mut flo, mut fhi, mut slo, mut shi) = (lo, hi, lo, hi);
    for k in 0..D::N {
        flo[k] = lo[k] - margin * ext;
        fhi[k] = hi[k] + margin * ext;
        slo[k] = lo[k] - 0.5 * margin * ext;
        shi[k] = hi[k] + 0.5 * margin * ext;
    }
    let corners = (0..1usize << D::N)
        .map(|m| {
            let mut c = flo;
            for k in 0..D::N {
                if m >> k & 1 == 1 {
                    c[k] = fhi[k];
                }
            }
            c
        })
        .collect();
    (corners, (slo, shi))
}

/// One cell of the tessellation.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
struct Cell<D: Dim> {
    /// Vertex ids (local), `INF` for the vertex at infinity, `DEAD` in `v[0]` for a free slot.
    v: D::Simplex,
    /// Neighbour across the facet opposite each vertex, encoded `cell << 2 | mirror slot`.
    n: D::Simplex,
    /// Visit mark (compared with the epoch of the current search).
    m: u32,
}

impl<D: Dim> Cell<D> {
    fn new(v: D::Simplex) -> Self {
        Self { v, n: D::Simplex::default(), m: 0 }
    }
}

#[derive(Debug, Clone, Copy)]
struct BoundaryFacet {
    cell: u32,
    slot: u8,
    outer: u32,
}

#[derive(Debug, Clone)]
struct Scratch<D: Dim> {
    /// The depth-first search's stack (2D).
    stack: Vec<u32>,
    cavity: Vec<u32>,
    boundary: Vec<BoundaryFacet>,
    new_verts: Vec<D::Simplex>,
    new_cells: Vec<u32>,
    ridges: RidgeTable,
    /// 3D: the cone's links by directed edges, for cavities of up to 31 boundary vertices.
    cone: ConeLinks,
    /// 2D: the cone's ridges (vertices) seen once so far, with their cell and slot.
    open: Vec<(u32, u32)>,
}

impl<D: Dim> Default for Scratch<D> {
    fn default() -> Self {
        Self {
            stack: Vec::new(),
            cavity: Vec::new(),
            boundary: Vec::new(),
            new_verts: Vec::new(),
            new_cells: Vec::new(),
            ridges: RidgeTable::new(),
            cone: ConeLinks::default(),
            open: Vec::new(),
        }
    }
}

/// Where a point falls in the current tessellation.
enum Location {
    /// Inside or on the boundary of a finite cell.
    Cell(u32),
    /// Strictly outside the convex hull, beyond the hull facet of this ghost cell.
    Hull(u32),
    /// On an existing vertex.
    Vertex(u32),
}

#[inline(always)]
fn enc(cell: u32, slot: usize) -> u32 {
    (cell << 2) | slot as u32
}
#[inline(always)]
fn cell_of(e: u32) -> u32 {
    e >> 2
}
#[inline(always)]
fn slot_of(e: u32) -> usize {
    (e & 3) as usize
}

impl<D: Dim> Delaunay<D> {
    /// Tessellates all points; exact duplicates are skipped and listed.
    pub fn new(pts: &[D::Point]) -> Result<Self, DelaunayError> {
        Self::with_policy(pts, Duplicates::Skip)
    }

    /// Tessellates all points with the given duplicate policy.
    pub fn with_policy(pts: &[D::Point], policy: Duplicates) -> Result<Self, DelaunayError> {
        Self::with_options(pts, Options { duplicates: policy, ..Options::default() })
    }

    /// Tessellates all points with the given options.
    pub fn with_options(pts: &[D::Point], options: Options) -> Result<Self, DelaunayError> {
        if let Some(margin) = options.frame.filter(|m| !(m.is_finite() && *m > 0.0)) {
            return Err(DelaunayError::BadFrame { margin });
        }
        let frame = options.frame.map(|margin| frame_corners::<D>(pts, margin));
        Self::with_frame(pts, options, frame)
    }

    /// [`Delaunay::with_options`] with the frame's corners and safe box given (`frame`, when
    /// `options.frame` is set): a rebuild keeps the frame it had.
    pub(super) fn with_frame(
        pts: &[D::Point],
        options: Options,
        frame: Option<(Vec<D::Point>, Aabb<D>)>,
    ) -> Result<Self, DelaunayError> {
        debug_assert_eq!(options.frame.is_some(), frame.is_some(), "a frame's corners come with its margin");
        check_points::<D>(pts)?;
        if pts.len() < D::V {
            return Err(DelaunayError::TooFewPoints { dim: D::NAME, needed: D::V, got: pts.len() });
        }
        if pts.len() * (D::N * D::N + 4) > MAX_CELLS {
            return Err(DelaunayError::TooLarge);
        }
        let order = brio_order::<D>(pts, options.order_seed);
        let mut t = Self::empty(pts.len(), options.duplicates);
        t.options = options;
        // Frame corners first (local ids 0..): their box is the hull for good.
        if let Some((corners, safe)) = frame {
            t.n_frame = corners.len() as u32;
            t.frame_safe = Some(safe);
            t.pos = corners;
            t.to_user = vec![NONE; t.n_frame as usize];
        }
        let k = t.n_frame;
        t.pos.extend(order.iter().map(|&i| pts[i as usize]));
        for (l, &u) in order.iter().enumerate() {
            t.to_local[u as usize] = l as u32 + k;
        }
        t.to_user.extend(order);
        t.is_vtx = vec![false; t.pos.len()];
        let pos = std::mem::take(&mut t.pos);
        let chosen = t.start(&pos)?;
        for l in 0..pos.len() as u32 {
            if l == k {
                // Past the frame's corners, every point tested is in the box of the others.
                t.bounds = static_bounds::<D>(&pos[k as usize..]);
            }
            if !chosen.contains(&l) {
                t.insert_local(&pos, l)?;
            }
        }
        t.pos = pos;
        t.bounds = StaticBounds::default();
        // The vertex -> cell map is made when first needed (stars, removal, repair).
        t.vertex_cells_valid = false;
        Ok(t)
    }

    fn empty(n: usize, policy: Duplicates) -> Self {
        // Finite cells (2n in 2D, about 6.7n in 3D) plus ghosts on the hull.
        let cap = if D::N == 2 { 2 * n + n / 16 + 64 } else { 7 * n + n / 8 + 64 };
        Self {
            pos: Vec::new(),
            to_user: Vec::new(),
            to_local: vec![NONE; n],
            is_vtx: Vec::new(),
            cells: Vec::with_capacity(cap),
            free: Vec::new(),
            vertex_cell: Vec::new(),
            vertex_cells_valid: false,
            duplicates: Vec::new(),
            policy,
            epoch: 2,
            hint: 0,
            rng: 0x2545_F491_4F6C_DD1D,
            scratch: Scratch::default(),
            counters: Counters::default(),
            options: Options::default(),
            n_frame: 0,
            frame_safe: None,
            bounds: StaticBounds::default(),
            spare_pos: Vec::new(),
        }
    }

    /// Creates the first simplex and its ghosts from the first affinely independent points of
    /// the insertion order (local ids `0..`); returns the chosen local ids.
    fn start(&mut self, pos: &[D::Point]) -> Result<Vec<u32>, DelaunayError> {
        let mut chosen: Vec<u32> = vec![0];
        let mut refs: Vec<&D::Point> = vec![&pos[0]];
        for (l, p) in pos.iter().enumerate().skip(1) {
            refs.push(p);
            if D::affinely_independent(&refs) {
                chosen.push(l as u32);
                if chosen.len() == D::V {
                    break;
                }
            } else {
                refs.pop();
            }
        }
        if chosen.len() < D::V {
            let what = match chosen.len() {
                1 => "coincident",
                2 => "collinear",
                _ => "coplanar",
            };
            return Err(DelaunayError::Degenerate { dim: D::NAME, points: pos.len(), what, needed: D::V });
        }
        let mut s = D::Simplex::default();
        for (k, &v) in chosen.iter().enumerate() {
            s[k] = v;
        }
        if orient_cell::<D>(pos, &s) < 0.0 {
            s.as_mut().swap(0, 1);
        }
        // Cell 0 is the finite simplex; cell 1 + i is the ghost beyond its facet i, ordered so
        // that replacing INF by a point outside that facet gives a positive simplex.
        let mut cells = vec![s];
        for i in 0..D::V {
            let mut g = s;
            g[i] = INF;
            g.as_mut().swap((i + 1) % D::V, (i + 2) % D::V);
            cells.push(g);
        }
        let ids: Vec<u32> = cells.iter().map(|c| self.alloc(*c)).collect();
        self.link_closed(&ids);
        for &v in &chosen {
            self.is_vtx[v as usize] = true;
        }
        self.hint = 0;
        Ok(chosen)
    }

    /// Links every facet among cells that close a complex on their own (the first simplex and
    /// its ghosts), matching facets by their vertex sets.
    fn link_closed(&mut self, cells: &[u32]) {
        let mut facets: Vec<(D::Facet, u32, usize)> = Vec::new();
        for &c in cells {
            for i in 0..D::V {
                facets.push((topology::facet_key::<D>(&self.cells[c as usize].v, i).0, c, i));
            }
        }
        facets.sort_unstable();
        for pair in facets.chunks(2) {
            let ((_, a, i), (_, b, j)) = (pair[0], pair[1]);
            self.cells[a as usize].n[i] = enc(b, j);
            self.cells[b as usize].n[j] = enc(a, i);
        }
    }

    fn alloc(&mut self, s: D::Simplex) -> u32 {
        if let Some(c) = self.free.pop() {
            self.cells[c as usize].v = s;
            c
        } else {
            let c = self.cells.len() as u32;
            self.cells.push(Cell::new(s));
            c
        }
    }

    fn release(&mut self, c: u32) {
        self.cells[c as usize].v[0] = DEAD;
        self.free.push(c);
    }

    /// Inserts the caller's point `v` (position `pts[v]`) into the tessellation. Points not seen
    /// before get a new local id; a point that was removed is inserted again.
    pub fn insert(&mut self, pts: &[D::Point], v: u32) -> Result<(), DelaunayError> {
        let p = pts[v as usize];
        if !p.is_finite() {
            return Err(DelaunayError::NonFinite { index: v as usize, coords: p.coords().to_vec() });
        }
        if self.cells.len() + 4 * D::N * D::N >= MAX_CELLS {
            return Err(DelaunayError::TooLarge);
        }
        self.grow(v as usize + 1);
        let l = match self.to_local[v as usize] {
            NONE => {
                let l = self.pos.len() as u32;
                self.pos.push(p);
                self.to_user.push(v);
                self.is_vtx.push(false);
                self.to_local[v as usize] = l;
                l
            }
            l => {
                if self.is_vtx[l as usize] {
                    return Ok(());
                }
                self.pos[l as usize] = p;
                l
            }
        };
        // (The vertex map may not cover a new local id: it is made again when next needed.)
        self.vertex_cells_valid = false;
        let pos = std::mem::take(&mut self.pos);
        let r = self.insert_local(&pos, l);
        self.pos = pos;
        r
    }

    /// Inserts local vertex `l` (position `pos[l]`).
    fn insert_local(&mut self, pos: &[D::Point], l: u32) -> Result<(), DelaunayError> {
        let p = &pos[l as usize];
        let start = match self.locate(pos, p) {
            Location::Vertex(w) => {
                let (u, o) = (self.to_user[l as usize], self.to_user[w as usize]);
                if self.policy == Duplicates::Reject {
                    return Err(DelaunayError::Duplicate {
                        index: u as usize,
                        other: o as usize,
                        coords: p.coords().to_vec(),
                    });
                }
                self.duplicates.push((u, o));
                self.is_vtx[l as usize] = false;
                return Ok(());
            }
            Location::Cell(c) | Location::Hull(c) => c,
        };
        self.dig_cavity(pos, p, start);
        self.fill_cavity(l);
        self.is_vtx[l as usize] = true;
        self.counters.inserted += 1;
        Ok(())
    }

    #[inline]
    fn next_rand(&mut self) -> u64 {
        // xorshift64: only used to vary the walk's first facet.
        let mut x = self.rng;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.rng = x;
        x
    }

    #[inline(always)]
    fn is_ghost(&self, c: u32) -> bool {
        self.cells[c as usize].v.contains(INF)
    }

    #[inline(always)]
    fn is_alive(&self, c: u32) -> bool {
        (c as usize) < self.cells.len() && self.cells[c as usize].v[0] != DEAD
    }

    /// Does point `p` conflict with cell `c` (lie strictly inside its circumsphere, or for a
    /// ghost, strictly beyond its hull facet or inside the facet's circle when on its hyperplane)?
    #[inline]
    fn conflicts(&self, pos: &[D::Point], c: u32, p: &D::Point) -> bool {
        conflicts::<D>(pos, &self.cells[c as usize].v, p)
    }

    /// [`orient_replace`] through the static filter when it applies (the filter set, no frame
    /// corner among the points; the query is never a corner once it is set).
    #[inline(always)]
    fn orient_replace_filtered(&self, pos: &[D::Point], s: &D::Simplex, i: usize, q: &D::Point) -> f64 {
        let r = points::<D>(pos, s, i, q);
        if self.bounds.orient < f64::INFINITY && (0..D::V).all(|k| k == i || s[k] >= self.n_frame) {
            let det = D::orient_float(&r[..D::V]);
            if det.abs() > self.bounds.orient {
                return det;
            }
        }
        D::orient(&r[..D::V])
    }

    /// Visibility walk from the hint towards `p`.
    fn locate(&mut self, pos: &[D::Point], p: &D::Point) -> Location {
        let mut s = self.hint;
        if !self.is_alive(s) {
            s = self.any_finite_cell();
        }
        if self.is_ghost(s) {
            let k = self.cells[s as usize].v.position(INF).unwrap();
            s = cell_of(self.cells[s as usize].n[k]);
        }
        let mut prev = NONE;
        let limit = 4 * self.cells.len() as u64 + 64;
        let mut steps = 0u64;
        'walk: loop {
            steps += 1;
            if steps > limit {
                // Never reached on a valid tessellation; a guard against an endless walk.
                return self.locate_brute(pos, p);
            }
            let vs = self.cells[s as usize].v;
            let start = (self.next_rand() % D::V as u64) as usize;
            // The orientations across all the cell's facets first, as independent work with no
            // branch between them (in 3D four AVX2 lanes at once, else one facet at a time as
            // before; the one across the facet walked in by is not needed). A value beyond the
            // static bound has the exact sign, and a smaller one goes straight to the exact test,
            // so every facet is decided as before: the walk takes the same steps.
            let bound = self.bounds.orient;
            let filtered = D::FACETS_AT_ONCE && bound < f64::INFINITY && vs.as_ref().iter().all(|&w| w >= self.n_frame);
            let dets =
                if filtered { D::facet_orients_float(&points::<D>(pos, &vs, D::V, p)[..D::V], p) } else { [0.0; 4] };
            for k in 0..D::V {
                let i = (start + k) % D::V;
                let n = cell_of(self.cells[s as usize].n[i]);
                if n == prev {
                    continue;
                }
                let o = if !filtered {
                    self.orient_replace_filtered(pos, &vs, i, p)
                } else if dets[i].abs() > bound {
                    dets[i]
                } else {
                    // (The filter's value for this facet is already known to be uncertain.)
                    orient_replace::<D>(pos, &vs, i, p)
                };
                if o < 0.0 {
                    if self.is_ghost(n) {
                        self.counters.walk_steps += steps;
                        return Location::Hull(n);
                    }
                    prev = s;
                    s = n;
                    continue 'walk;
                }
            }
            self.counters.walk_steps += steps;
            for &w in vs.as_ref() {
                if pos[w as usize] == *p {
                    return Location::Vertex(w);
                }
            }
            return Location::Cell(s);
        }
    }

    fn locate_brute(&self, pos: &[D::Point], p: &D::Point) -> Location {
        for c in 0..self.cells.len() as u32 {
            if !self.is_alive(c) || self.is_ghost(c) {
                continue;
            }
            let vs = self.cells[c as usize].v;
            if (0..D::V).all(|i| orient_replace::<D>(pos, &vs, i, p) >= 0.0) {
                if let Some(&w) = vs.as_ref().iter().find(|&&w| pos[w as usize] == *p) {
                    return Location::Vertex(w);
                }
                return Location::Cell(c);
            }
        }
        for c in 0..self.cells.len() as u32 {
            if self.is_alive(c) && self.is_ghost(c) && self.conflicts(pos, c, p) {
                return Location::Hull(c);
            }
        }
        unreachable!("a point is inside the hull or beyond one of its facets")
    }

    fn any_finite_cell(&self) -> u32 {
        (0..self.cells.len() as u32)
            .find(|&c| self.is_alive(c) && !self.is_ghost(c))
            .expect("tessellation has a finite cell")
    }

    fn bump_epoch(&mut self) {
        if self.epoch >= u32::MAX - 4 {
            self.cells.iter_mut().for_each(|c| c.m = 0);
            self.epoch = 2;
        }
        self.epoch += 2;
    }

    /// Collects the cells in conflict with `p` (connected, starting at `start`) and the facets
    /// bounding them. In 3D breadth first, the cavity list serving as the queue: a cell found
    /// waits longer before its neighbours are read, so their prefetch has time to land (2-3 %
    /// of a build). 2D stays depth first: its cavities are a few triangles, and the order
    /// numbers the new cells, so changing it would renumber every 2D mesh, whose round-off the
    /// dam break grows to 0.5 % of its front by 0.55 s.
    fn dig_cavity(&mut self, pos: &[D::Point], p: &D::Point, start: u32) {
        self.bump_epoch();
        let (inside, outside) = (self.epoch, self.epoch + 1);
        // Disjoint borrows: the scratch space and the cells.
        let (bounds, n_frame) = (self.bounds, self.n_frame);
        let sc = &mut self.scratch;
        let cells = &mut self.cells;
        sc.cavity.clear();
        sc.boundary.clear();
        cells[start as usize].m = inside;
        sc.cavity.push(start);
        if D::N == 2 {
            sc.stack.clear();
            sc.stack.push(start);
        }
        let mut next = 0;
        loop {
            let c = if D::N == 3 {
                let Some(&c) = sc.cavity.get(next) else { break };
                next += 1;
                c
            } else {
                let Some(c) = sc.stack.pop() else { break };
                c
            };
            let around = cells[c as usize].n;
            // One bounds check for the four neighbours, instead of one per read and write below
            // (a fifth of a 3D build's instructions were bounds checks).
            let top = around.as_ref().iter().map(|&e| cell_of(e)).max().unwrap_or(0);
            assert!((top as usize) < cells.len(), "a cell's neighbours are cells");
            let base = cells.as_ptr();
            for i in 0..D::V {
                let e = around[i];
                // SAFETY: `cell_of(e) <= top < cells.len()`, checked above.
                let cell = unsafe { cells.get_unchecked_mut(cell_of(e) as usize) };
                let m = cell.m;
                if m == inside {
                    continue;
                }
                if m != outside {
                    if conflicts_filtered::<D>(pos, &cell.v, p, &bounds, n_frame) {
                        if D::N == 3 {
                            // Its neighbours are read next; a 3D cavity has about 20 cells, and
                            // waiting for each neighbour's line was half of this search's time
                            // (the 2D cavities are too small to gain).
                            for &f in cell.n.as_ref() {
                                prefetch_ptr(base.wrapping_add(cell_of(f) as usize));
                            }
                        }
                        cell.m = inside;
                        sc.cavity.push(cell_of(e));
                        if D::N == 2 {
                            sc.stack.push(cell_of(e));
                        }
                        continue;
                    }
                    cell.m = outside;
                }
                sc.boundary.push(BoundaryFacet { cell: c, slot: i as u8, outer: e });
            }
        }
        self.counters.cavity_cells += sc.cavity.len() as u64;
    }

    /// Replaces the cavity by the cone from local vertex `v` over its boundary. The cavity's
    /// cell ids are reused first.
    fn fill_cavity(&mut self, v: u32) {
        let sc = &mut self.scratch;
        // The boundary cells' vertices, before the cavity's ids are reused; each new cell is
        // its boundary cell with `v` in the boundary facet's slot (in 3D, except in the ridge
        // table's rare cavities, reordered with `v` last: [`ConeLinks`]). (Patching one slot of a
        // copy and reading the copy whole made the processor wait for the patch: 4 % of a
        // 3D build.)
        sc.new_verts.clear();
        sc.new_verts.extend(sc.boundary.iter().map(|b| self.cells[b.cell as usize].v));
        let nb = sc.boundary.len();
        sc.new_cells.clear();
        sc.new_cells.extend(sc.cavity.iter().take(nb));
        for &c in sc.cavity.iter().skip(nb) {
            self.cells[c as usize].v[0] = DEAD;
            self.free.push(c);
        }
        while sc.new_cells.len() < nb {
            let c = match self.free.pop() {
                Some(c) => c,
                None => {
                    self.cells.push(Cell::new(D::Simplex::default()));
                    (self.cells.len() - 1) as u32
                }
            };
            sc.new_cells.push(c);
        }
        let cells = &mut self.cells;
        if D::N == 3 && sc.cone.link::<D>(cells, &sc.boundary, &sc.new_cells, &sc.new_verts, v, self.is_vtx.len()) {
            self.after_fill();
            return;
        }
        if D::N == 2 && nb <= CYCLE_MAX {
            link_cycle::<D>(cells, &sc.boundary, &sc.new_cells, &sc.new_verts, v);
            self.after_fill();
            return;
        }
        if D::N == 3 {
            sc.ridges.reset(nb * D::N);
        } else {
            sc.open.clear();
        }
        for k in 0..nb {
            let b = sc.boundary[k];
            let c = sc.new_cells[k];
            let iv = b.slot as usize;
            let s = sc.new_verts[k];
            cells[c as usize].v = s;
            cells[c as usize].v[iv] = v;
            cells[c as usize].n[iv] = b.outer;
            cells[cell_of(b.outer) as usize].n[slot_of(b.outer)] = enc(c, iv);
            for j in 0..D::V {
                if j == iv {
                    continue;
                }
                let key = ridge_key::<D>(&s, iv, j);
                let other = if D::N == 2 {
                    // A 2D cavity's boundary has about five edges: a scan of the few open
                    // ridges stays in the first-level cache, where the per-vertex table's
                    // entries are spread over the whole point range.
                    let key = key as u32;
                    match sc.open.iter().position(|&(k, _)| k == key) {
                        Some(at) => Some(sc.open.swap_remove(at).1),
                        None => {
                            sc.open.push((key, enc(c, j)));
                            None
                        }
                    }
                } else {
                    sc.ridges.take_or_put(key, enc(c, j))
                };
                if let Some(other) = other {
                    cells[c as usize].n[j] = other;
                    cells[cell_of(other) as usize].n[slot_of(other)] = enc(c, j);
                }
            }
        }
        self.after_fill();
    }

    /// Keeps the vertex map valid over the new cells of a filled cavity, and makes one of them
    /// the next walk's start.
    fn after_fill(&mut self) {
        let (sc, cells) = (&self.scratch, &self.cells);
        // Every vertex of a cavity cell is a vertex of a new cell, so a valid vertex map stays
        // valid (a build's is not made: this costs it one test per insertion).
        if self.vertex_cells_valid {
            for &c in &sc.new_cells {
                for &w in cells[c as usize].v.as_ref() {
                    if w != INF {
                        self.vertex_cell[w as usize] = c;
                    }
                }
            }
        }
        // A new cell as the next walk's start (a finite one when there is one).
        let first = sc.new_cells[0];
        self.hint = sc.new_cells.iter().copied().find(|&c| !cells[c as usize].v.contains(INF)).unwrap_or(first);
    }

    /// Recomputes the vertex -> cell map in one pass over the cells.
    fn refresh_vertex_cells(&mut self) {
        // Sized by the local ids, not by `pos`, which a removal takes out while it works.
        self.vertex_cell.clear();
        self.vertex_cell.resize(self.is_vtx.len(), NONE);
        for (c, s) in self.cells.iter().map(|c| &c.v).enumerate() {
            if s[0] == DEAD {
                continue;
            }
            for &w in s.as_ref() {
                if w != INF {
                    self.vertex_cell[w as usize] = c as u32;
                }
            }
        }
        self.vertex_cells_valid = true;
    }

    fn ensure_vertex_cells(&mut self) {
        if !self.vertex_cells_valid {
            self.refresh_vertex_cells();
        }
    }

    /// Live cells (finite and ghost) around local vertex `l`; the vertex map must be valid.
    fn star_local(&self, l: u32, out: &mut Vec<u32>) {
        debug_assert!(self.vertex_cells_valid, "the vertex map is made by ensure_vertex_cells first");
        out.clear();
        let c0 = self.vertex_cell[l as usize];
        if c0 == NONE {
            return;
        }
        out.push(c0);
        let mut k = 0;
        while k < out.len() {
            let c = out[k];
            k += 1;
            let s = self.cells[c as usize].v;
            for i in 0..D::V {
                if s[i] == l {
                    continue;
                }
                let n = cell_of(self.cells[c as usize].n[i]);
                if !out.contains(&n) {
                    out.push(n);
                }
            }
        }
    }

    #[inline]
    fn user_simplex(&self, s: &D::Simplex) -> D::Simplex {
        let mut u = *s;
        for k in 0..D::V {
            if u[k] != INF {
                u[k] = self.to_user[u[k] as usize];
            }
        }
        u
    }

    // ----- queries (caller's point indices) -----

    /// Number of caller point indices known (vertices, duplicates and removed points).
    pub fn point_count(&self) -> usize {
        self.to_local.len()
    }

    /// Whether the caller's point `v` is a vertex of the tessellation.
    pub fn is_vertex(&self, v: u32) -> bool {
        match self.to_local.get(v as usize) {
            Some(&l) if l != NONE => self.is_vtx[l as usize],
            _ => false,
        }
    }

    /// Exact duplicates left out: (skipped point, the vertex it coincides with).
    pub fn duplicates(&self) -> &[(u32, u32)] {
        &self.duplicates
    }

    /// Work counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Whether a vertex array is a finite simplex of the caller's points (not a ghost, not
    /// touching the frame, not free).
    #[inline]
    fn is_user_simplex(&self, s: &D::Simplex) -> bool {
        s[0] != DEAD && s.as_ref().iter().all(|&v| v != INF && v >= self.n_frame)
    }

    /// Finite simplices of the caller's points as (cell id, vertex ids), in cell order (cells
    /// touching the frame are left out).
    pub fn simplices(&self) -> impl Iterator<Item = (u32, D::Simplex)> + '_ {
        self.cells
            .iter()
            .map(|c| &c.v)
            .enumerate()
            .filter(|(_, s)| self.is_user_simplex(s))
            .map(|(c, s)| (c as u32, self.user_simplex(s)))
    }

    /// Number of finite simplices (see [`simplices`](Self::simplices)).
    pub fn simplex_count(&self) -> usize {
        self.cells.iter().filter(|c| self.is_user_simplex(&c.v)).count()
    }

    /// Whether the tessellation has a frame.
    pub fn has_frame(&self) -> bool {
        self.n_frame > 0
    }

    /// Number of cell slots (live and free, finite and ghost): the range of cell ids.
    pub fn cell_capacity(&self) -> usize {
        self.cells.len()
    }

    /// Vertex ids of a live cell (may contain [`INF`]).
    pub fn cell(&self, c: u32) -> D::Simplex {
        self.user_simplex(&self.cells[c as usize].v)
    }

    /// Whether `c` is a live finite simplex of the caller's points (see
    /// [`simplices`](Self::simplices)).
    pub fn is_finite_cell(&self, c: u32) -> bool {
        (c as usize) < self.cells.len() && self.is_user_simplex(&self.cells[c as usize].v)
    }

    /// The cell across facet `i` of cell `c` (the facet opposite vertex `i`).
    pub fn neighbor(&self, c: u32, i: usize) -> u32 {
        cell_of(self.cells[c as usize].n[i])
    }

    /// Live cells (finite and ghost) around the caller's point `v`.
    pub fn star(&mut self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        if !self.is_vertex(v) {
            return;
        }
        self.ensure_vertex_cells();
        self.star_local(self.to_local[v as usize], out);
    }
}

/// Exact orientation of a finite cell's vertex array.
#[inline(always)]
fn orient_cell<D: Dim>(pos: &[D::Point], s: &D::Simplex) -> f64 {
    D::orient(&points::<D>(pos, s, D::V, &pos[s[0] as usize])[..D::V])
}

/// The points of the vertices of `s`, the one in slot `i` replaced by `q` (none when `i` is
/// `D::V`; `q` also fills the unused fourth entry in 2D).
#[inline(always)]
fn points<'a, D: Dim>(pos: &'a [D::Point], s: &D::Simplex, i: usize, q: &'a D::Point) -> [&'a D::Point; 4] {
    let mut r: [&D::Point; 4] = [q; 4];
    // One bounds check (of the largest id) instead of one per vertex.
    let top = s.as_ref().iter().enumerate().map(|(k, &v)| if k == i { 0 } else { v }).max().unwrap_or(0);
    assert!((top as usize) < pos.len(), "a simplex's vertex ids index the points");
    for k in 0..D::V {
        if k != i {
            // SAFETY: every id but slot i's is at most `top`, checked above.
            r[k] = unsafe { pos.get_unchecked(s[k] as usize) };
        }
    }
    r
}

/// Exact orientation of `s` with its vertex `i` replaced by `q` (all other vertices finite).
#[inline(always)]
fn orient_replace<D: Dim>(pos: &[D::Point], s: &D::Simplex, i: usize, q: &D::Point) -> f64 {
    D::orient(&points::<D>(pos, s, i, q)[..D::V])
}

/// Conflict of point `p` with the cell `s` (see [`Delaunay::conflicts`]).
#[inline]
fn conflicts<D: Dim>(pos: &[D::Point], s: &D::Simplex, p: &D::Point) -> bool {
    match s.position(INF) {
        None => D::conflicts_with(&points::<D>(pos, s, D::V, p)[..D::V], p),
        Some(k) => {
            let o = orient_replace::<D>(pos, s, k, p);
            if o != 0.0 {
                return o > 0.0;
            }
            let mut f: [&D::Point; 3] = [p; 3];
            let mut m = 0;
            for j in 0..D::V {
                if j != k {
                    f[m] = &pos[s[j] as usize];
                    m += 1;
                }
            }
            D::inside_facet_circle(&f[..D::N], p)
        }
    }
}

/// [`conflicts`] deciding a finite cell by the static filter when it can (the filter set, no
/// frame corner among its vertices; the query `p` is never a corner once it is set).
#[inline(always)]
fn conflicts_filtered<D: Dim>(pos: &[D::Point], s: &D::Simplex, p: &D::Point, b: &StaticBounds, n_frame: u32) -> bool {
    let lowest = s.as_ref().iter().copied().min().expect("a simplex has vertices");
    if b.insphere < f64::INFINITY && lowest >= n_frame && !s.contains(INF) {
        let det = D::insphere_float(&points::<D>(pos, s, D::V, p)[..D::V], p);
        if det.abs() > b.insphere {
            return det > 0.0;
        }
    }
    conflicts::<D>(pos, s, p)
}

/// Static filter bounds for points `pts`, disabled when too many tests would fail them: the
/// bounds scale with the box's extent to the power `N + 2`, a typical test with the spacing's,
/// so a fine cloud in a large box (here, over about 1e3 cells per box extent in 2D and 1e2
/// in 3D) would pay for the filter and then the exact path.
fn static_bounds<D: Dim>(pts: &[D::Point]) -> StaticBounds {
    #[cfg(test)]
    if tests::STATIC_FILTERS_OFF.with(|off| off.get()) {
        return StaticBounds::default();
    }
    if pts.is_empty() {
        return StaticBounds::default();
    }
    let (lo, hi) = crate::spatial_sort::bounding_box::<D>(pts);
    let ext = hi - lo;
    let mut volume = 1.0;
    for k in 0..D::N {
        volume *= ext[k];
    }
    let h = (volume / pts.len() as f64).powf(1.0 / D::N as f64);
    let bounds = D::static_bounds(&ext);
    if h.powi(D::N as i32 + 2) > STATIC_FILTER_MARGIN * bounds.insphere { bounds } else { StaticBounds::default() }
}

/// How much larger than the static in-sphere bound a typical test's determinant (the
/// spacing to the power `N + 2`) must be for the static filter to be used.
const STATIC_FILTER_MARGIN: f64 = 4.0;

/// Hints the processor to load `x`'s cache line (reads a search or a sweep will make soon).
#[inline(always)]
pub(super) fn prefetch<T>(x: &T) {
    prefetch_ptr(x as *const T)
}

/// [`prefetch`] of an address that need not be valid (no bounds check to pay for a hint).
#[inline(always)]
pub(super) fn prefetch_ptr<T>(x: *const T) {
    // SAFETY: a prefetch only hints the cache and never faults, whatever the address; SSE,
    // which it needs, is part of every x86_64 target.
    #[cfg(target_arch = "x86_64")]
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(x.cast())
    };
    // Elsewhere no hint (stable Rust has no portable prefetch).
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// Checks that every coordinate is finite.
fn check_points<D: Dim>(pts: &[D::Point]) -> Result<(), DelaunayError> {
    if let Some(i) = pts.iter().position(|p| !p.is_finite()) {
        return Err(DelaunayError::NonFinite { index: i, coords: pts[i].coords().to_vec() });
    }
    Ok(())
}

/// Key of the ridge (the `N - 1` vertices of `s` other than slots `a` and `b`), for linking the
/// cone cells of a cavity: each ridge is shared by exactly two new facets through the new vertex.
#[inline(always)]
fn ridge_key<D: Dim>(s: &D::Simplex, a: usize, b: usize) -> u64 {
    if D::N == 2 {
        // The third slot of a triangle: 0 + 1 + 2 = 3.
        return s[3 - a - b] as u64;
    }
    // The two other slots of a tetrahedron.
    const OTHER: [[(u8, u8); 4]; 4] = [
        [(0, 0), (2, 3), (1, 3), (1, 2)],
        [(2, 3), (0, 0), (0, 3), (0, 2)],
        [(1, 3), (0, 3), (0, 0), (0, 1)],
        [(1, 2), (0, 2), (0, 1), (0, 0)],
    ];
    let (i, j) = OTHER[a][b];
    let (x, y) = (s[i as usize], s[j as usize]);
    let (lo, hi) = if x < y { (x, y) } else { (y, x) };
    ((lo as u64) << 32) | hi as u64
}

/// The largest 2D cavity boundary [`link_cycle`] links (larger ones, rare, go to the scan).
const CYCLE_MAX: usize = 16;

/// Fills a 2D cavity's new cells (`new_cells[k]` is `new_verts[k]` with local vertex `v` in
/// the slot of boundary edge `k`) and links them to the outside and to each other. The
/// boundary is a cycle: going round each new (counter-clockwise) cell from `v`, its edge
/// leaving `v` reaches a boundary vertex the next cell's edge comes back from. So each cell's
/// neighbour across its outgoing edge is the one cell whose incoming edge starts at the same
/// vertex, found by comparing that vertex with all the cells' at once, without the branches
/// of a search that stops when it finds it. The same links as the scan's, in the same slots.
fn link_cycle<D: Dim>(
    cells: &mut [Cell<D>],
    boundary: &[BoundaryFacet],
    new_cells: &[u32],
    new_verts: &[D::Simplex],
    v: u32,
) {
    debug_assert!(D::N == 2 && boundary.len() <= CYCLE_MAX);
    // Per cell, the vertex its incoming edge starts at; `v`, on no boundary, pads.
    let mut from = [v; CYCLE_MAX];
    for (k, (b, c)) in boundary.iter().zip(new_cells).enumerate() {
        let iv = b.slot as usize;
        let cell = &mut cells[*c as usize];
        cell.v = new_verts[k];
        cell.v[iv] = v;
        cell.n[iv] = b.outer;
        cells[cell_of(b.outer) as usize].n[slot_of(b.outer)] = enc(*c, iv);
        from[k & (CYCLE_MAX - 1)] = new_verts[k][(iv + 2) % 3];
    }
    for (k, (b, &c)) in boundary.iter().zip(new_cells).enumerate() {
        let iv = b.slot as usize;
        // The outgoing edge v -> to is opposite slot iv + 2; the neighbour's incoming edge
        // to -> v is opposite its slot iv' + 1.
        let to = new_verts[k][(iv + 1) % 3];
        let mut hit = 0u32;
        for (m, &w) in from.iter().enumerate() {
            hit |= ((w == to) as u32) << m;
        }
        // A valid boundary is a simple cycle: exactly one cell comes back from `to`.
        debug_assert_eq!(hit.count_ones(), 1, "a 2D cavity's boundary is a simple cycle");
        let m = hit.trailing_zeros() as usize & (CYCLE_MAX - 1);
        let (j, jm) = ((iv + 2) % 3, (boundary[m].slot as usize + 1) % 3);
        cells[c as usize].n[j] = enc(new_cells[m], jm);
        cells[new_cells[m] as usize].n[jm] = enc(c, j);
    }
}

/// The links among a 3D cavity's new cells, by directed edges instead of hashed ridges (the
/// scheme of Marot, Pellerin and Remacle's HXT, 2019): no key comparisons, where each probe
/// of [`RidgeTable`] branched on whether its ridge had been seen.
///
/// Each new cell is its boundary facet's three vertices, ordered so that the cell is positive
/// (a ghost by the convention of its hull facet), with the new vertex last. The faces through
/// the new vertex are then those opposite slots 0, 1 and 2, and the one opposite slot `j` holds
/// the edge `(j + 1, j + 2)` (mod 3); the neighbour across it, positive too, holds the same
/// edge reversed. Each cell writes its three faces under their edges in a matrix of the
/// boundary vertices' small ids, then reads its neighbours under the reversed edges. Its
/// arrays are allocated on first use (the scratch space's `Default` allocates nothing).
#[derive(Debug, Clone, Default)]
struct ConeLinks {
    /// Per local vertex, and last the vertex at infinity: `stamp << 6 | small id`.
    ids: Vec<u32>,
    /// The current insertion's stamp (never 0, so fresh entries match none).
    stamp: u32,
    /// Directed edge `(a, b)` of small ids, at `a * 32 + b` -> the encoded (cell, slot) whose
    /// face through the new vertex holds it.
    map: Vec<u32>,
    /// Each new cell's small ids, by slot.
    small: Vec<[u8; 3]>,
}

/// `FACET_ORDER[i]`: the slots other than `i`, ordered so that `(x, y, z, i)` is an even
/// permutation of `(0, 1, 2, 3)`: a positive cell with vertex `i` replaced by the new vertex
/// stays positive when its vertices are read in this order, the new vertex last.
const FACET_ORDER: [[usize; 3]; 4] = [[1, 3, 2], [0, 2, 3], [0, 3, 1], [0, 1, 2]];

impl ConeLinks {
    /// Fills the cavity's new cells (`new_cells[k]` over boundary facet `k` of the cavity cell
    /// whose vertices are `new_verts[k]`, with local vertex `v` last) and links them to the
    /// outside and to each other. Returns false when the boundary has more than 31 vertices
    /// (the vertex at infinity counted), having written no cell. `vertices` is the number of
    /// local vertex ids.
    fn link<D: Dim>(
        &mut self,
        cells: &mut [Cell<D>],
        boundary: &[BoundaryFacet],
        new_cells: &[u32],
        new_verts: &[D::Simplex],
        v: u32,
        vertices: usize,
    ) -> bool {
        debug_assert_eq!(D::N, 3, "2D cones are linked by a scan of their few ridges");
        if self.ids.len() <= vertices {
            self.ids.resize(vertices + 1, 0);
        }
        if self.map.is_empty() {
            self.map = vec![0; 32 * 32];
        }
        self.stamp += 1;
        if self.stamp >= 1 << 26 {
            self.ids.iter_mut().for_each(|e| *e = 0);
            self.stamp = 1;
        }
        let (stamp, tag) = (self.stamp, self.stamp << 6);
        // Small ids for the boundary's vertices, before any cell is written.
        let mut next = 1u32;
        self.small.clear();
        for (b, s) in boundary.iter().zip(new_verts) {
            let order = FACET_ORDER[b.slot as usize & 3];
            let mut l = [0u8; 3];
            for (lk, &k) in l.iter_mut().zip(&order) {
                // The vertex at infinity has the last entry.
                let e = &mut self.ids[(s[k] as usize).min(vertices)];
                let fresh = *e >> 6 != stamp;
                let id = if fresh { next } else { *e & 63 };
                *e = tag | id;
                next += fresh as u32;
                *lk = id as u8;
            }
            // At most 34 ids by now: six bits hold them.
            if next > 32 {
                return false;
            }
            self.small.push(l);
        }
        let map = &mut self.map[..32 * 32];
        // (Debug builds: every edge read below must have been written by this cavity.)
        #[cfg(debug_assertions)]
        map.fill(NONE);
        let at = |a: u8, b: u8| (a as usize * 32 + b as usize) & 1023;
        for ((b, s), (&c, l)) in boundary.iter().zip(new_verts).zip(new_cells.iter().zip(&self.small)) {
            let order = FACET_ORDER[b.slot as usize & 3];
            let cell = &mut cells[c as usize];
            cell.v = D::Simplex::default();
            for (k, &o) in order.iter().enumerate() {
                cell.v[k] = s[o];
            }
            cell.v[3] = v;
            cell.n[3] = b.outer;
            cells[cell_of(b.outer) as usize].n[slot_of(b.outer)] = enc(c, 3);
            map[at(l[1], l[2])] = enc(c, 0);
            map[at(l[2], l[0])] = enc(c, 1);
            map[at(l[0], l[1])] = enc(c, 2);
        }
        for (&c, l) in new_cells.iter().zip(&self.small) {
            let n = &mut cells[c as usize].n;
            n[0] = map[at(l[2], l[1])];
            n[1] = map[at(l[0], l[2])];
            n[2] = map[at(l[1], l[0])];
            debug_assert!((0..3).all(|k| n[k] != NONE), "a 3D cavity's boundary is a closed surface");
        }
        true
    }
}

/// A small open-addressing table from ridge keys to encoded (cell, slot), cleared in O(1) by
/// generation stamps; reused by every insertion (3D; a 2D cavity's few ridges are matched by
/// a scan of `Scratch::open`).
#[derive(Debug, Clone)]
struct RidgeTable {
    /// The hash part, one 16-byte entry per slot (one bounds check and one cache line a probe).
    slots: Vec<RidgeSlot>,
    generation: u32,
    mask: usize,
}

/// One entry of [`RidgeTable`]'s hash part.
#[derive(Debug, Clone, Copy, Default)]
struct RidgeSlot {
    key: u64,
    val: u32,
    stamp: u32,
}

impl RidgeTable {
    /// An empty table; it allocates on the first `reset` (so that the scratch space's
    /// `Default` never allocates).
    fn new() -> Self {
        Self { slots: Vec::new(), generation: 1, mask: 0 }
    }

    /// Starts a new insertion (a new generation) that will store about `expected` ridges.
    /// Stamps are never 0, so fresh arrays and taken entries match no generation.
    fn reset(&mut self, expected: usize) {
        if self.generation == u32::MAX {
            self.slots.iter_mut().for_each(|s| s.stamp = 0);
            self.generation = 1;
        } else {
            self.generation += 1;
        }
        if expected * 2 > self.slots.len() {
            let cap = (expected * 4).next_power_of_two().max(64);
            (self.slots, self.mask) = (vec![RidgeSlot::default(); cap], cap - 1);
        }
    }

    /// Returns and clears the value stored under `key`, or stores `val` under it.
    #[inline]
    fn take_or_put(&mut self, key: u64, val: u32) -> Option<u32> {
        let mut h = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & self.mask;
        loop {
            let slot = &mut self.slots[h];
            if slot.stamp != self.generation {
                *slot = RidgeSlot { key, val, stamp: self.generation };
                return None;
            }
            if slot.key == key {
                // Tombstone: a ridge is shared by exactly two facets, so it is never looked up again.
                slot.key = u64::MAX;
                return Some(slot.val);
            }
            h = (h + 1) & self.mask;
        }
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod proptests;
