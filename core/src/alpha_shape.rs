//! The alpha shape (seed section 2.2.2, eqs. 2-3): which Delaunay simplices form the domain.
//!
//! A simplex `e` is kept when `R_e <= alpha_e * h_e`, where `R_e` is its circumradius and
//! `h_e` the characteristic spacing (one global `h`, or the mean of its nodes' `h(x)`). Simplices
//! touching last step's boundary may use their own, usually smaller, alpha (seed: "a lower value
//! for the elements whose nodes belonged to the boundaries in the previous time step"), and
//! simplices made only of wall particles are dropped: walls are not part of the domain (except
//! where a wall corner's cell is equally Delaunay with the fluid, see [`alpha_shape`]).
//! Bridging simplices (new since last step and made only of its boundary particles) may use a
//! stricter alpha: they close gaps between surfaces, which adds volume no fluid carried.
//! Boundary facets are the facets between a kept simplex and a dropped one (or the hull).

use crate::delaunay::Delaunay;
use crate::math::{Dim, FLAT_QUALITY, Vector, barycentric, centroid, circumradius, gather, quality_with_radius};
use crate::mesh::{BoundaryFacet, FacetKind, Mesh, MirrorPlane, NO_ELEMENT, facet_of, on_mirror};
use crate::particles::Flags;
use rayon::prelude::*;

/// The characteristic spacing `h` the alpha criterion divides by.
#[derive(Debug, Clone, Copy)]
pub enum Spacing<'a> {
    /// One `h` everywhere.
    Global(f64),
    /// `h` per particle; an element uses the mean over its nodes.
    PerNode(&'a [f64]),
}

impl Spacing<'_> {
    /// The spacing at particle `v`.
    pub fn at(&self, v: usize) -> f64 {
        match *self {
            Spacing::Global(h) => h,
            Spacing::PerNode(h) => h[v],
        }
    }
}

/// Parameters of the alpha shape.
#[derive(Debug, Clone, Copy)]
pub struct AlphaParams<'a> {
    /// Threshold `alpha` (seed eq. 3), at least 1.
    pub alpha: f64,
    /// Threshold for simplices with a node on last step's boundary (`None`: same as `alpha`).
    pub alpha_boundary: Option<f64>,
    /// Per-particle alpha overriding `alpha` (refinement zones), if any.
    pub alpha_per_node: Option<&'a [f64]>,
    /// Spacing.
    pub spacing: Spacing<'a>,
    /// Drop wall tips: simplices whose nodes are all wall particles but one, with a free
    /// facet through that one (see [`alpha_shape`]).
    pub trim_wall_tips: bool,
    /// Last step's mesh (none on the first remesh), for two rules: the bridging threshold
    /// (simplices new since last step and made only of its boundary and wall particles close a
    /// gap between two surfaces, or a surface and a wall, and add volume no fluid carried) and
    /// the wall-corner coverage ([`alpha_shape`]).
    pub last_mesh: Option<LastMesh<'a>>,
    /// The upward direction (against gravity, unit), if any: in 3D a tetrahedron holding a wall
    /// particle well above every fluid particle that wall particle touches is fluid climbing a
    /// wall above its surface, and is dropped (with `trim_wall_tips`).
    pub up: Option<[f64; 3]>,
    /// Mirror (symmetry) planes: a boundary facet on one is neither free nor wall.
    pub mirrors: &'a [MirrorPlane],
}

/// Last step's mesh as the bridging and wall-corner rules need it: the bridging threshold and
/// last step's simplices.
#[derive(Debug, Clone, Copy)]
pub struct LastMesh<'a> {
    /// Threshold for bridging simplices (infinite: no bridging rule).
    pub bridge_alpha: f64,
    /// Last step's simplices whose particles all remain.
    pub simplices: &'a LastSimplices,
}

/// Last step's simplices whose particles all remain, in today's particle numbering, and the
/// simplices through each node. The bridging rule asks whether a simplex was there last step,
/// the wall-corner rule which of last step's simplices around a node hold a point: both walk a
/// node's list (a hash set of last step's simplices as particle-id tuples, built at every
/// remesh, was 1 % of a fractional-step dam-break step).
#[derive(Debug, Clone)]
pub struct LastSimplices {
    /// Nodes per simplex.
    v: usize,
    /// `v` nodes per simplex.
    nodes: Vec<u32>,
    /// The simplices through node `u`: `around[start[u]..start[u + 1]]`, ascending.
    start: Vec<u32>,
    around: Vec<u32>,
}

impl LastSimplices {
    /// From the simplices' nodes (`D + 1` each) over `particles` particles.
    pub fn new<D: Dim>(nodes: Vec<u32>, particles: usize) -> Self {
        let (start, around) = crate::mesh::incidence(nodes.chunks_exact(D::V), particles);
        Self { v: D::V, nodes, start, around }
    }

    /// The nodes of simplex `k`.
    fn simplex(&self, k: u32) -> &[u32] {
        &self.nodes[k as usize * self.v..(k as usize + 1) * self.v]
    }

    /// The simplices through node `u` (none for a particle that came after them).
    fn through(&self, u: u32) -> &[u32] {
        match (self.start.get(u as usize), self.start.get(u as usize + 1)) {
            (Some(&a), Some(&b)) => &self.around[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Whether last step had a simplex on the nodes `s` (distinct, in any order).
    fn contains(&self, s: &[u32]) -> bool {
        self.through(s[0]).iter().any(|&k| s.iter().all(|w| self.simplex(k).contains(w)))
    }
}

/// The kept cells' simplices ordered by their lowest node (counting sort, cell order within a
/// node: the same for any thread count), and per cell its element index (`NO_ELEMENT` where not
/// kept). Cell slots are reused as the tessellation changes, so their order drifts from the
/// particles'; in node order, the element loops of the solvers (gathering nodal values,
/// scattering element matrices) touch memory that neighbouring elements share: on the dam
/// break's fractional step (`passes = 1`), 0.7-1.0 % less per step, measured with the two builds
/// running at once on the two cores (this machine's noise hides it otherwise). Both passes read
/// the cells in cell order (at 1e6 points, reading them in element order instead scattered the
/// reads over the whole cell array).
fn by_lowest_node<D: Dim>(tess: &Delaunay<D>, keep: &[bool], nodes: usize) -> (Vec<D::Simplex>, Vec<u32>) {
    let mut start = vec![0u32; nodes + 1];
    let mut element_of = vec![NO_ELEMENT; keep.len()];
    for c in (0..keep.len()).filter(|&c| keep[c]) {
        let l = tess.cell(c as u32).as_ref().iter().copied().min().unwrap_or(0);
        // (The lowest node, until the second pass puts the element index there.)
        element_of[c] = l;
        start[l as usize + 1] += 1;
    }
    for i in 0..nodes {
        start[i + 1] += start[i];
    }
    let mut elements = vec![D::Simplex::default(); start[nodes] as usize];
    for c in (0..keep.len()).filter(|&c| keep[c]) {
        let l = element_of[c] as usize;
        let e = start[l];
        start[l] += 1;
        elements[e as usize] = tess.cell(c as u32);
        element_of[c] = e;
    }
    (elements, element_of)
}

/// Whether every node of `ids` is a wall particle.
fn all_wall(ids: &[u32], flags: &[Flags]) -> bool {
    ids.iter().all(|&v| flags[v as usize].contains(Flags::WALL))
}

/// Keeps the simplices that pass the alpha criterion and builds the mesh with its adjacency and
/// boundary facets. `flags` are last step's flags (for `alpha_boundary` and walls).
pub fn alpha_shape<D: Dim>(tess: &Delaunay<D>, pts: &[D::Point], flags: &[Flags], p: &AlphaParams) -> Mesh<D> {
    let n_cells = tess.cell_capacity();
    // Decide per cell in parallel; collect in cell order, so the result does not depend on the
    // number of threads.
    let keep: Vec<bool> = (0..n_cells as u32)
        .into_par_iter()
        .with_min_len(4096)
        .map(|c| tess.is_finite_cell(c) && keeps::<D>(&tess.cell(c), pts, flags, p))
        .collect();
    let keep = if D::N == 2 {
        let keep = if p.trim_wall_tips { trim_wall_tips(tess, pts, flags, p, keep) } else { keep };
        fill_wall_corners::<D>(tess, pts, flags, p.last_mesh.as_ref(), keep)
    } else {
        // In 3D the wall corners are filled first: a concave edge's cells hold one fluid particle
        // and three wall particles, and with the corner's wall-only cell dropped each looked like
        // a tip and went too, leaving holes along the tank's edges whose free faces carry
        // pressure (a tank at rest moved at 0.12 m/s there). Corner cells no longer joined to a
        // fluid cell (across facets, through other kept wall-only cells) once the tips and
        // climbers are gone go as well.
        let keep = fill_wall_corners::<D>(tess, pts, flags, p.last_mesh.as_ref(), keep);
        let keep = if p.trim_wall_tips { trim_wall_tips(tess, pts, flags, p, keep) } else { keep };
        let keep = match p.up {
            Some(up) if p.trim_wall_tips => trim_climbing::<D>(tess, pts, flags, keep, up, p),
            _ => keep,
        };
        drop_lone_wall_cells(tess, flags, keep)
    };
    let (elements, element_of) = by_lowest_node(tess, &keep, pts.len());
    let mut mesh = Mesh::<D> { elements, ..Mesh::default() };
    // Neighbours in cell order (the cells' reads in memory order), then the boundary facets in
    // element order.
    mesh.neighbors = vec![D::Simplex::default(); mesh.elements.len()];
    for (c, &e) in element_of.iter().enumerate().filter(|(_, e)| **e != NO_ELEMENT) {
        let nb = &mut mesh.neighbors[e as usize];
        for i in 0..D::V {
            nb[i] = element_of[tess.neighbor(c as u32, i) as usize];
        }
    }
    for (e, nb) in mesh.neighbors.iter().enumerate() {
        for i in (0..D::V).filter(|&i| nb[i] == NO_ELEMENT) {
            let nodes = facet_of::<D>(&mesh.elements[e], i);
            let kind = if all_wall(nodes.as_ref(), flags) {
                FacetKind::Wall
            } else if on_mirror::<D>(nodes.as_ref(), pts, p.mirrors, |v| p.spacing.at(v)) {
                FacetKind::Mirror
            } else {
                FacetKind::Free
            };
            mesh.boundary.push(BoundaryFacet { nodes, element: e as u32, local: i as u8, kind });
        }
    }
    mesh
}

/// Drops the simplices made of wall particles and a single other particle that also have a
/// free facet through that particle (one pass over the alpha shape, so the simplices under
/// them stay). Such a tip is fluid "climbing" a wall above its free surface, or reaching
/// ahead of a front over dry wall: its sloped free facet cannot be in equilibrium (a tank at
/// rest drains down its walls) and it adds volume that no particle carries.
fn trim_wall_tips<D: Dim>(
    tess: &Delaunay<D>,
    pts: &[D::Point],
    flags: &[Flags],
    p: &AlphaParams,
    keep: Vec<bool>,
) -> Vec<bool> {
    let wall = |v: u32| flags[v as usize].contains(Flags::WALL);
    let mut out = keep.clone();
    for (c, &k) in keep.iter().enumerate() {
        if !k {
            continue;
        }
        let s = tess.cell(c as u32);
        let ids = s.as_ref();
        let mut free = ids.iter().enumerate().filter(|(_, v)| !wall(**v));
        let (Some((lone, _)), None) = (free.next(), free.next()) else { continue };
        // The facets through the lone particle are those opposite the wall vertices; one on a
        // mirror plane is not free (the mirror image continues the domain there).
        let free_facet = |i: usize| {
            !keep[tess.neighbor(c as u32, i) as usize]
                && !on_mirror::<D>(facet_of::<D>(&s, i).as_ref(), pts, p.mirrors, |v| p.spacing.at(v))
        };
        let tip = (0..D::V).filter(|&i| i != lone).any(free_facet);
        if tip {
            out[c] = false;
        }
    }
    out
}

/// Drops the kept wall-only cells not joined to a kept cell that holds a non-wall particle
/// (across facets, through other kept wall-only cells: a corner cube's cells come in rows).
fn drop_lone_wall_cells<D: Dim>(tess: &Delaunay<D>, flags: &[Flags], keep: Vec<bool>) -> Vec<bool> {
    let wall_only = |c: u32| all_wall(tess.cell(c).as_ref(), flags);
    let mut joined = vec![false; keep.len()];
    let mut stack: Vec<u32> = (0..keep.len() as u32).filter(|&c| keep[c as usize] && !wall_only(c)).collect();
    stack.iter().for_each(|&c| joined[c as usize] = true);
    while let Some(c) = stack.pop() {
        for i in 0..D::V {
            let n = tess.neighbor(c, i);
            if keep[n as usize] && !joined[n as usize] {
                joined[n as usize] = true;
                stack.push(n);
            }
        }
    }
    joined
}

/// Keeps the wall-only simplices at a concave wall corner that the domain covers: those next to
/// a kept simplex (across a facet) that either lie on its circumsphere (the vertex opposite
/// their shared facet within 1e-9 of the radius) or were covered by last step's mesh (the
/// simplex itself, or its centroid inside one of last step's simplices). At a concave wall corner
/// of a lattice (the particle fill of most scenes) the corner cell's two diagonals are equally
/// Delaunay: one makes two simplices with the fluid particle, the other a wall-only simplex that
/// the wall rule drops with its measure, and which one round-off (or the flow's first motion)
/// picks changes from remesh to remesh: a tank at rest gained h^2/2 at its corner after 0.1 s,
/// which the fluid's volume correction then gave back by lowering the surface, and a heated
/// cavity lost its four corners once its flow began. Kept, the corner stays meshed; it carries no
/// flow (its velocities are all prescribed). The layers of a straight wall are neither
/// co-spherical with the fluid next to them nor ever covered, so they stay out. In 3D the
/// co-spherical fill repeats (next to the cells it added), and every wall-only cell with a vertex
/// in a kept cell holding a fluid particle is a candidate for the coverage test.
fn fill_wall_corners<D: Dim>(
    tess: &Delaunay<D>,
    pts: &[D::Point],
    flags: &[Flags],
    last: Option<&LastMesh>,
    keep: Vec<bool>,
) -> Vec<bool> {
    let mut r: [&D::Point; 4] = [&pts[0]; 4];
    // Wall-only cells next to a kept cell: co-spherical with it, or candidates for coverage.
    // In 3D a cube at a concave edge or corner can hold several wall-only cells in a row, each
    // co-spherical with the last: the fill goes on until none is added (in 2D one pass). With
    // one pass a 3D tank's first mesh lacked 0.36 % of its volume at its edges, which later
    // remeshes filled, and the fluid's volume correction lowered the surface for it (1e-3 m/s
    // at rest).
    let mut out = keep.clone();
    let mut candidates = Vec::new();
    loop {
        let now = out.clone();
        candidates.clear();
        let mut added = false;
        for (c, &k) in now.iter().enumerate() {
            if k || !tess.is_finite_cell(c as u32) {
                continue;
            }
            let s = tess.cell(c as u32);
            if !all_wall(s.as_ref(), flags) {
                continue;
            }
            let kept: Vec<u32> = (0..D::V).map(|i| tess.neighbor(c as u32, i)).filter(|&n| now[n as usize]).collect();
            if kept.is_empty() {
                continue;
            }
            gather::<D>(pts, s.as_ref(), &mut r);
            let centre = D::circumcenter(&r[..D::V]);
            let radius = (*r[0] - centre).length();
            let on_sphere = kept.iter().any(|&n| {
                let other = tess.cell(n).as_ref().iter().copied().find(|v| !s.as_ref().contains(v));
                other.is_some_and(|v| ((pts[v as usize] - centre).length() - radius).abs() <= 1e-9 * radius)
            });
            if on_sphere {
                out[c] = true;
                added = true;
            } else if last.is_some() && D::N == 2 {
                candidates.push(c); // (3D takes its own candidates below)
            }
        }
        if D::N == 2 || !added {
            break;
        }
    }
    if D::N == 3 && last.is_some() {
        // Once the particles have drifted from the lattice (1e-9 R is soon passed), the row's
        // further cells are not next to a kept cell: the candidates for coverage are then all the
        // wall-only cells with a vertex in a kept cell that holds a fluid particle (a 3D tank at
        // rest under the fractional step, whose velocities are 1e-7 m/s, lost 0.05 % of its
        // volume at its edges by 0.05 s). A straight wall's layers are never covered, so they
        // stay out.
        let mut touches = vec![false; pts.len()];
        for (c, _) in out.iter().enumerate().filter(|(_, k)| **k) {
            let s = tess.cell(c as u32);
            if !all_wall(s.as_ref(), flags) {
                s.as_ref().iter().for_each(|&v| touches[v as usize] = true);
            }
        }
        candidates = (0..out.len())
            .filter(|&c| !out[c] && tess.is_finite_cell(c as u32))
            .filter(|&c| {
                let s = tess.cell(c as u32);
                all_wall(s.as_ref(), flags) && s.as_ref().iter().any(|&v| touches[v as usize])
            })
            .collect();
    }
    let Some(last) = last.filter(|_| !candidates.is_empty()) else { return out };
    let last = last.simplices;
    let mut q: [&D::Point; 4] = [&pts[0]; 4];
    for c in candidates {
        let s = tess.cell(c as u32);
        if last.contains(s.as_ref()) {
            out[c] = true;
            continue;
        }
        gather::<D>(pts, s.as_ref(), &mut r);
        let centre = centroid::<D>(&r[..D::V]);
        let ids = s.as_ref();
        let covered = ids.iter().enumerate().any(|(j, &v)| {
            last.through(v).iter().any(|&k| {
                let nodes = last.simplex(k);
                // A simplex through an earlier node of the candidate was tested in its row.
                if ids[..j].iter().any(|w| nodes.contains(w)) {
                    return false;
                }
                gather::<D>(pts, nodes, &mut q);
                !outside_box::<D>(&q[..D::V], &centre)
                    && barycentric::<D>(&q[..D::V], &centre)[..D::V].iter().all(|&x| x >= 0.0)
            })
        });
        if covered {
            out[c] = true;
        }
    }
    out
}

/// Whether `q` lies outside the bounding box of the simplex `p` by more than a millionth of the
/// box's extent: such a point is not in the simplex, and the box spares computing its
/// [`barycentric`] coordinates (most of last step's simplices around a node do not hold a given
/// point). For a simplex of any useful shape that is far beyond their rounding, so the answer
/// is theirs; for a (near-)flat one (quality below about 1e-9: last step's 3D mesh keeps flat
/// tetrahedra) the coordinates are rounding noise that could hold a point well outside, and the
/// box rejects it.
fn outside_box<D: Dim>(p: &[&D::Point], q: &D::Point) -> bool {
    (0..D::N).any(|k| {
        let (lo, hi) = p.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x[k]), hi.max(x[k])));
        let margin = 1e-6 * (hi - lo);
        q[k] < lo - margin || q[k] > hi + margin
    })
}

/// In 3D, drops the tetrahedra that hold a dry wall particle: one higher, against gravity, by
/// more than three quarters of the spacing than every fluid (non-wall) particle it shares a kept
/// tetrahedron with (a quarter also caught wetted wall particles half a spacing above a particle
/// inserted at a lattice cube's centre). Those are fluid climbing a wall above its free surface: their slanted free
/// facets cannot be in equilibrium under zero traction (a tank at rest moves), and the 2D tip
/// rule cannot find them all in 3D (they shield one another, and a tetrahedron has room for two
/// surface particles and two wall particles, one above the water). By height, not topology: the
/// tip rule iterated until none is left also erodes the wetted contact line below the surface;
/// and per wall particle, not per tetrahedron: below the surface, tetrahedra with one fluid
/// particle and higher wall particles are wetted ones. A wall particle's wet level is also that
/// of the wall particles it shares a kept cell with (one hop): on a concave edge's diagonal it
/// may share no cell with the fluid at its own height.
fn trim_climbing<D: Dim>(
    tess: &Delaunay<D>,
    pts: &[D::Point],
    flags: &[Flags],
    keep: Vec<bool>,
    up: [f64; 3],
    p: &AlphaParams,
) -> Vec<bool> {
    let wall = |v: u32| flags[v as usize].contains(Flags::WALL);
    let height = |v: u32| (0..D::N).map(|k| pts[v as usize][k] * up[k]).sum::<f64>();
    // The highest fluid particle each wall particle shares a kept tetrahedron with.
    let mut wet = vec![f64::NEG_INFINITY; pts.len()];
    for (c, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        let s = tess.cell(c as u32);
        let ids = s.as_ref();
        let top = ids.iter().filter(|&&v| !wall(v)).map(|&v| height(v)).fold(f64::NEG_INFINITY, f64::max);
        for &w in ids.iter().filter(|&&v| wall(v)) {
            wet[w as usize] = wet[w as usize].max(top);
        }
    }
    // And the highest any wall particle beside it is wet to: a wall particle on a concave edge's
    // diagonal may share no cell with the fluid at its own height (which face diagonals the lattice's
    // cubes take is round-off's choice), while its wall neighbours always do.
    let mut wet_beside = wet.clone();
    for (c, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        let s = tess.cell(c as u32);
        let ids = s.as_ref();
        for &a in ids.iter().filter(|&&v| wall(v)) {
            for &b in ids.iter().filter(|&&v| wall(v)) {
                wet_beside[a as usize] = wet_beside[a as usize].max(wet[b as usize]);
            }
        }
    }
    let wet = wet_beside;
    let spacing = |v: u32| p.spacing.at(v as usize);
    let dry =
        |v: u32| wall(v) && wet[v as usize] > f64::NEG_INFINITY && height(v) > wet[v as usize] + 0.75 * spacing(v);
    keep.iter().enumerate().map(|(c, &k)| k && !tess.cell(c as u32).as_ref().iter().any(|&v| dry(v))).collect()
}

fn keeps<D: Dim>(s: &D::Simplex, pts: &[D::Point], flags: &[Flags], p: &AlphaParams) -> bool {
    let ids = s.as_ref();
    if all_wall(ids, flags) {
        return false;
    }
    let mut r: [&D::Point; 4] = [&pts[0]; 4];
    gather::<D>(pts, ids, &mut r);
    let radius = size_radius::<D>(&r[..D::V]);
    if !radius.is_finite() {
        return false;
    }
    let h = match p.spacing {
        Spacing::Global(h) => h,
        Spacing::PerNode(h) => ids.iter().map(|&v| h[v as usize]).sum::<f64>() / D::V as f64,
    };
    let on_boundary = ids.iter().any(|&v| flags[v as usize].contains(Flags::BOUNDARY));
    let mut alpha = match (p.alpha_boundary, on_boundary, p.alpha_per_node) {
        (Some(ab), true, _) => ab,
        (_, _, Some(a)) => ids.iter().map(|&v| a[v as usize]).sum::<f64>() / D::V as f64,
        _ => p.alpha,
    };
    if let Some(b) = &p.last_mesh {
        if b.bridge_alpha < alpha
            && ids.iter().all(|&v| flags[v as usize].intersects(Flags::BOUNDARY | Flags::WALL | Flags::ISOLATED))
            && ids.iter().filter(|&&v| !flags[v as usize].contains(Flags::WALL)).count() >= 2
            && !b.simplices.contains(ids)
        {
            alpha = b.bridge_alpha;
        }
    }
    radius <= alpha * h
}

/// The radius the alpha test compares: the circumradius, except for a flat tetrahedron (four
/// nearly coplanar particles, which a lattice fill makes at every cube face and diagonal plane,
/// co-circular there): its circumsphere is undefined or set by round-off, so the largest
/// circumradius of its faces stands for it (equal for co-circular points). Dropping such a cell
/// inside the fluid would leave a crack whose two faces triangulate the same quadrilateral
/// differently: a mesh that is not conforming (a tank at rest moved at 1.7e-2 m/s next to one).
fn size_radius<D: Dim>(p: &[&D::Point]) -> f64 {
    let radius = circumradius::<D>(p);
    // The flatness test of `flat_tetrahedron`, on the radius just computed.
    if D::N != 3 || (radius.is_finite() && quality_with_radius::<D>(p, radius) >= FLAT_QUALITY) {
        return radius;
    }
    let mut largest: f64 = 0.0;
    for skip in 0..4 {
        // The face opposite vertex `skip`, on the stack (this runs for every flat cell).
        let mut f = [p[0]; 3];
        for (j, k) in (0..4).filter(|&k| k != skip).enumerate() {
            f[j] = p[k];
        }
        let (a, b, c) = ((*f[1] - *f[0]).length(), (*f[2] - *f[1]).length(), (*f[0] - *f[2]).length());
        // R = abc / (4 area).
        largest = largest.max(a * b * c / (4.0 * D::facet_measure(&f)));
    }
    largest
}

/// The seed's global `h`: mean over the elements of the initial mesh of their shortest edge.
/// Elements whose circumradius exceeds three times the median (those spanning concave gaps of
/// the convex hull, which are not part of any body) are left out of the mean.
pub fn mean_shortest_edge<D: Dim>(tess: &Delaunay<D>, pts: &[D::Point]) -> f64 {
    let mut data: Vec<(f64, f64)> = tess
        .simplices()
        .map(|(_, s)| {
            let ids = s.as_ref();
            let mut r: [&D::Point; 4] = [&pts[0]; 4];
            gather::<D>(pts, ids, &mut r);
            let mut shortest = f64::INFINITY;
            for a in 0..D::V {
                for b in a + 1..D::V {
                    shortest = shortest.min((*r[a] - *r[b]).length());
                }
            }
            (circumradius::<D>(&r[..D::V]), shortest)
        })
        .collect();
    if data.is_empty() {
        return 0.0;
    }
    let mut radii: Vec<f64> = data.iter().map(|d| d.0).collect();
    radii.sort_by(f64::total_cmp);
    let median = radii[radii.len() / 2];
    data.retain(|d| d.0 <= 3.0 * median);
    data.iter().map(|d| d.1).sum::<f64>() / data.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};

    #[test]
    fn last_simplices_are_found_by_their_nodes_in_any_order() {
        // Two triangles sharing the edge 1-2, over 5 particles (4 came later: none through it).
        let last = LastSimplices::new::<D2>(vec![0, 1, 2, 2, 1, 3], 5);
        assert_eq!(last.through(1), &[0, 1]);
        assert_eq!(last.through(3), &[1]);
        assert!(last.through(4).is_empty() && last.through(7).is_empty());
        assert!(last.contains(&[2, 0, 1]) && last.contains(&[3, 2, 1]));
        assert!(!last.contains(&[0, 1, 3]) && !last.contains(&[4, 1, 2]));
        // A tetrahedron in 3D.
        let last = LastSimplices::new::<D3>(vec![5, 2, 9, 4], 10);
        assert!(last.contains(&[4, 9, 2, 5]) && !last.contains(&[4, 9, 2, 1]));
    }

    fn shape<D: Dim>(pts: &[D::Point], alpha: f64, h: f64) -> Mesh<D> {
        let t = Delaunay::<D>::new(pts).unwrap();
        let flags = vec![Flags::FLUID; pts.len()];
        alpha_shape::<D>(
            &t,
            pts,
            &flags,
            &AlphaParams {
                alpha,
                alpha_boundary: None,
                alpha_per_node: None,
                spacing: Spacing::Global(h),
                trim_wall_tips: false,
                up: None,
                last_mesh: None,
                mirrors: &[],
            },
        )
    }

    fn grid2(pred: impl Fn(f64, f64) -> bool, h: f64, n: i32) -> Vec<nalgebra::Vector2<f64>> {
        let mut v = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                let (x, y) = (i as f64 * h, j as f64 * h);
                if pred(x, y) {
                    v.push(D2::point(&[x, y]));
                }
            }
        }
        v
    }

    #[test]
    fn recovers_the_boundary_of_an_l_shape() {
        let h = 0.1;
        // L: [0,2]x[0,1] union [0,1]x[1,2] on a lattice of spacing h.
        let pts = grid2(
            |x, y| {
                x >= -1e-9 && y >= -1e-9 && x <= 2.0 + 1e-9 && y <= 2.0 + 1e-9 && (x <= 1.0 + 1e-9 || y <= 1.0 + 1e-9)
            },
            h,
            20,
        );
        let m = shape::<D2>(&pts, 1.2, h);
        // The alpha shape of the lattice is the L with its re-entrant corner cut by one lattice
        // triangle (circumradius h / sqrt 2 < alpha h): area 3 + h^2 / 2, perimeter
        // 8 - 2h + sqrt(2) h. Nothing else is added or lost.
        let area = m.total_measure(&pts);
        assert!((area - (3.0 + h * h / 2.0)).abs() < 1e-9, "area {area}");
        let perimeter: f64 = m.boundary.iter().map(|b| m.facet_normal(&pts, b).1).sum();
        assert!((perimeter - (8.0 - 2.0 * h + 2f64.sqrt() * h)).abs() < 1e-9, "perimeter {perimeter}");
        // One closed loop: every boundary node is on exactly two boundary facets.
        let mut count = std::collections::HashMap::new();
        for b in &m.boundary {
            for &v in b.nodes.iter() {
                *count.entry(v).or_insert(0) += 1;
            }
        }
        assert!(count.values().all(|&c| c == 2));
        assert_eq!(count.len(), m.boundary.len());
        // The elements come in the order of their lowest node, and the neighbour lists and
        // boundary facets follow that numbering.
        let lowest = |e: &[u32; 3]| *e.iter().min().unwrap();
        assert!(m.elements.windows(2).all(|w| lowest(&w[0]) <= lowest(&w[1])));
        for (e, nb) in m.neighbors.iter().enumerate() {
            for (i, &o) in nb.iter().enumerate().filter(|&(_, &o)| o != NO_ELEMENT) {
                let facet = facet_of::<D2>(&m.elements[e], i);
                assert!(facet.iter().all(|v| m.elements[o as usize].contains(v)), "element {e} facet {i}");
            }
        }
        assert!(
            m.boundary.iter().all(|b| facet_of::<D2>(&m.elements[b.element as usize], b.local as usize) == b.nodes)
        );
        // The far corner (2, 0) is a boundary node, the cut corner (1, 1) is not.
        let at =
            |x: f64, y: f64| pts.iter().position(|p| (p.x - x).abs() < 1e-9 && (p.y - y).abs() < 1e-9).unwrap() as u32;
        assert!(count.contains_key(&at(2.0, 0.0)));
        assert!(!count.contains_key(&at(1.0, 1.0)));
        // Outward normals: on the bottom edge they point down.
        for b in &m.boundary {
            let (n, _) = m.facet_normal(&pts, b);
            let c = (pts[b.nodes[0] as usize] + pts[b.nodes[1] as usize]) * 0.5;
            if c.y.abs() < 1e-9 {
                assert!((n.y + 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn recovers_an_annulus_with_its_hole_and_two_separate_drops() {
        let h = 0.05;
        let ring = |r0: f64, r1: f64, cx: f64| {
            let mut v = Vec::new();
            let mut r = r0;
            while r <= r1 + 1e-9 {
                let k = ((2.0 * std::f64::consts::PI * r / h).round() as usize).max(6);
                for j in 0..k {
                    let a = 2.0 * std::f64::consts::PI * j as f64 / k as f64;
                    v.push(D2::point(&[cx + r * a.cos(), r * a.sin()]));
                }
                r += h;
            }
            v
        };
        let pts = ring(0.5, 0.8, 0.0);
        let m = shape::<D2>(&pts, 1.3, h);
        // Two boundary loops: total length near 2 pi (0.5 + 0.8).
        let len: f64 = m.boundary.iter().map(|b| m.facet_normal(&pts, b).1).sum();
        assert!((len - 2.0 * std::f64::consts::PI * 1.3).abs() < 0.05, "{len}");
        // The hole is not meshed: the centre is in no element.
        let area = m.total_measure(&pts);
        let exact = std::f64::consts::PI * (0.8f64.powi(2) - 0.5f64.powi(2));
        assert!((area - exact).abs() / exact < 0.02, "{area} vs {exact}");
        // Two drops far apart: two components with no element between them.
        let mut drops = ring(0.0001, 0.2, 0.0);
        drops.extend(ring(0.0001, 0.2, 1.0));
        let m2 = shape::<D2>(&drops, 1.3, h);
        assert!(m2.elements.iter().all(|s| {
            let xs: Vec<f64> = s.iter().map(|&v| drops[v as usize].x).collect();
            xs.iter().all(|&x| x < 0.5) || xs.iter().all(|&x| x > 0.5)
        }));
        assert!(!m2.is_empty());
    }

    #[test]
    fn a_wall_tip_on_a_mirror_plane_is_kept_and_its_facet_there_is_no_free_surface() {
        // Wall particles on a floor, two rows of fluid above; the cell of the floor's first two
        // particles and the fluid particle above the first has a boundary facet on x = 0
        // through that fluid particle. A free facet: a wall tip, dropped. On a mirror plane: kept, its facet
        // a mirror, the particle not free surface.
        let h = 1.0;
        let xy = [
            [0.0, 0.0],
            [1.0, 0.0],
            [2.0, 0.0],
            [0.0, 1.0],
            [1.1, 1.05],
            [2.0, 1.0],
            [0.0, 2.0],
            [1.05, 2.02],
            [2.0, 2.0],
        ];
        let pts: Vec<_> = xy.iter().map(|c| D2::point(c)).collect();
        let flags: Vec<Flags> = (0..9).map(|i| if i < 3 { Flags::WALL } else { Flags::FLUID }).collect();
        let t = Delaunay::<D2>::new(&pts).unwrap();
        let mirror = [MirrorPlane { axis: 0, offset: 0.0, within: None }];
        let shape_with = |mirrors: &[MirrorPlane]| {
            let params = AlphaParams {
                alpha: 1.3,
                alpha_boundary: None,
                alpha_per_node: None,
                spacing: Spacing::Global(h),
                trim_wall_tips: true,
                up: None,
                last_mesh: None,
                mirrors,
            };
            alpha_shape::<D2>(&t, &pts, &flags, &params)
        };
        let tip = |m: &Mesh<D2>| m.elements.iter().any(|s| s.contains(&0) && s.contains(&1) && s.contains(&3));
        let free = shape_with(&[]);
        assert!(!tip(&free), "without the mirror the cell is a wall tip");
        let mirrored = shape_with(&mirror);
        assert!(tip(&mirrored), "on the mirror plane it stays");
        let on_plane = mirrored.boundary.iter().find(|b| b.nodes.contains(&0) && b.nodes.contains(&3)).unwrap();
        assert_eq!(on_plane.kind, FacetKind::Mirror);
        let mut f = flags.clone();
        mirrored.update_flags(&mut f, &[0; 9]);
        // A particle on the plane only is interior (the plane continues the domain).
        assert!(!f[3].intersects(Flags::BOUNDARY | Flags::FREE_SURFACE), "{:?}", f[3]);
        // The top corner on the plane is on the free surface too.
        assert!(f[6].contains(Flags::FREE_SURFACE) && f[7].contains(Flags::FREE_SURFACE));
    }

    #[test]
    fn a_particle_separates_and_is_reconnected_when_it_returns() {
        let h = 0.1;
        let mut pts = grid2(|x, y| x >= 0.0 && y >= 0.0 && x <= 1.0 + 1e-9 && y <= 1.0 + 1e-9, h, 10);
        let k = pts.len();
        let flags = vec![Flags::FLUID; k + 1];
        let params = AlphaParams {
            alpha: 1.3,
            alpha_boundary: None,
            alpha_per_node: None,
            spacing: Spacing::Global(h),
            trim_wall_tips: false,
            up: None,
            last_mesh: None,
            mirrors: &[],
        };
        pts.push(D2::point(&[0.5, 1.5]));
        let t = Delaunay::<D2>::new(&pts).unwrap();
        let m = alpha_shape::<D2>(&t, &pts, &flags, &params);
        let mut f = flags.clone();
        m.update_flags(&mut f, &vec![0; k + 1]);
        assert!(f[k].contains(Flags::ISOLATED), "far away: isolated");
        pts[k] = D2::point(&[0.55, 1.0 + 0.8 * h]);
        let t = Delaunay::<D2>::new(&pts).unwrap();
        let m = alpha_shape::<D2>(&t, &pts, &flags, &params);
        m.update_flags(&mut f, &vec![0; k + 1]);
        assert!(!f[k].contains(Flags::ISOLATED), "close again: reconnected");
        assert!(f[k].contains(Flags::FREE_SURFACE));
    }

    #[test]
    fn wall_only_elements_are_dropped_and_h_is_the_mean_shortest_edge() {
        let h = 0.1;
        let pts = grid2(|x, y| x >= 0.0 && y >= 0.0 && x <= 1.0 + 1e-9 && y <= 0.5 + 1e-9, h, 10);
        let t = Delaunay::<D2>::new(&pts).unwrap();
        assert!((mean_shortest_edge::<D2>(&t, &pts) - h).abs() < 1e-12);
        let flags: Vec<Flags> = pts.iter().map(|p| if p.y < 0.15 { Flags::WALL } else { Flags::FLUID }).collect();
        let m = alpha_shape::<D2>(
            &t,
            &pts,
            &flags,
            &AlphaParams {
                alpha: 1.2,
                alpha_boundary: None,
                alpha_per_node: None,
                spacing: Spacing::Global(h),
                trim_wall_tips: false,
                up: None,
                last_mesh: None,
                mirrors: &[],
            },
        );
        assert!(m.elements.iter().all(|s| s.iter().any(|&v| !flags[v as usize].contains(Flags::WALL))));
        assert!(m.boundary.iter().any(|b| b.kind == FacetKind::Wall));
        // 3D: a lattice block keeps its volume exactly.
        let mut q = Vec::new();
        for i in 0..6 {
            for j in 0..6 {
                for k in 0..6 {
                    q.push(D3::point(&[i as f64 * h, j as f64 * h, k as f64 * h]));
                }
            }
        }
        let m3 = shape::<D3>(&q, 1.2, h);
        assert!((m3.total_measure(&q) - 0.125).abs() < 1e-12);
        let (qmin, qmax) = m3.quality_range(&q);
        assert!(qmin > 0.3 && qmax <= 1.0);
    }
}
