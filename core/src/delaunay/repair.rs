//! Repairing a tessellation after its points moved, instead of rebuilding it.
//!
//! PFEM moves every particle a fraction of the spacing per step, so last step's tessellation is
//! almost right. Repair keeps its topology:
//! 1. Simplices that inverted under the new positions are made positive again by *pulling
//!    back* some of their vertices to their previous positions (where the tessellation was
//!    valid): one vertex per inverted simplex, the one that moved most, repeated until no
//!    simplex is inverted.
//! 2. Bistellar flips (2-2 in 2D; 2-3 and 3-2 in 3D) make every facet locally Delaunay; a facet
//!    no flip can fix (a degenerate or non-convex configuration in 3D) gets a local rebuild.
//! 3. The pulled-back vertices are relocated: removed (in 2D one by one by flips, see
//!    `remove_by_flips`; otherwise together, their stars re-tessellated from a small fresh
//!    tessellation, which matches the region's boundary because the tessellation is Delaunay
//!    there) and inserted again at their new positions.
//!
//! Every facet is tested after its last change or its points' motion (one none of whose points
//! moved is still locally Delaunay) and every finite simplex is positive, so by the Delaunay
//! lemma the result meets the same exact criterion as a fresh build. A full rebuild is
//! the fallback if local work fails.

use super::{DEAD, Delaunay, DelaunayError, INF, NONE, cell_of, enc, prefetch, slot_of};
use super::{conflicts, orient_cell, orient_replace};
use crate::math::{Dim, Vector, VertexArray, gather, sphere_test};

/// What a repair did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RepairReport {
    /// Finite simplices found inverted or flat after the motion (see `estimated`).
    pub inverted: usize,
    /// Whether `inverted` is an estimate: a 3D repair that gave up on a sample of its cells
    /// (every 64th), which alone showed too many inverted ones.
    #[serde(default)]
    pub estimated: bool,
    /// Vertices pulled back and relocated by removal and re-insertion.
    pub relocated: usize,
    /// Bistellar flips performed (not counting those of 2D vertex removals, see
    /// [`super::Counters::removed_by_flips`]).
    pub flips: usize,
    /// Regions re-tessellated locally (relocation clusters and stuck facets; a 2D vertex
    /// removed by flips is none).
    pub local_rebuilds: usize,
    /// Whether the tessellation had to be rebuilt from scratch.
    pub full_rebuild: bool,
}

/// When repair gives up and rebuilds. Built from [`Default`] or [`RepairPolicy::local_only`]
/// (its fields may grow).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RepairPolicy {
    /// Largest share of the vertices that may be relocated (removed and inserted again) before
    /// a full rebuild is cheaper. Relocating one vertex costs about 16 insertions of a rebuild
    /// (removal by a small fresh tessellation of its star), measured with
    /// `cargo xtask bench remesh`, hence the default 1/16. (Measured before 2D removals went
    /// by flips, at about half that cost: the 2D threshold is not measured again.)
    pub max_relocated_share: f64,
    /// In 3D, the largest share of the vertices that the count of inverted simplices may reach
    /// before the repair gives up at once, default 1/32 (it also gives up on an estimate from
    /// every 64th cell that exceeds 1.25 times this share). Vertices go back only part way, so
    /// about one per inverted simplex is relocated: a jittered 3D lattice of 1e6 points after a
    /// step of 0.1 h of jitter and 0.3 h of shear (52,289 inverted) stayed within 1/16 (58,511
    /// vertices), and its flips at the pulled-back positions alone took 3.4 s, against 4.4 s for
    /// a scratch build, before they stalled and the tessellation was rebuilt anyway.
    pub max_inverted_share_3d: f64,
}

impl Default for RepairPolicy {
    fn default() -> Self {
        Self { max_relocated_share: 1.0 / 16.0, max_inverted_share_3d: 1.0 / 32.0 }
    }
}

impl RepairPolicy {
    /// Never rebuild for cost reasons (only when local work fails).
    pub fn local_only() -> Self {
        Self { max_relocated_share: f64::INFINITY, max_inverted_share_3d: f64::INFINITY }
    }
}

/// A 3D repair first tests the orientation of every `SAMPLE_STRIDE`-th cell slot, and gives up
/// at once when it finds at least `MIN_SAMPLED_INVERTED` inverted cells (a relative error of
/// the estimate of about a tenth) estimating more than `SAMPLE_MARGIN` times the policy's
/// share. The slots follow no spatial order (the insertion rounds and the reuse of freed slots
/// scatter them), so this is close to a uniform sample (the first eighth of the slots instead
/// estimated 12 % low); a wrong estimate costs time only, since a rebuild is always exact.
const SAMPLE_STRIDE: usize = 64;
const MIN_SAMPLED_INVERTED: usize = 100;
const SAMPLE_MARGIN: f64 = 1.25;

/// How many cells ahead the repair's sweeps ask for what they will read (32 measured the same).
const PREFETCH_AHEAD: usize = 16;

/// The flip sweep asks ahead for the points opposite a cell's facets only when the cells take
/// more than this: that prefetch must load the neighbour cells to find the points, and where
/// the cells stay in the last-level cache those loads cost more than they save. Without it,
/// 2D repairs of 2e4 and 1e5 jittered-lattice points took 0.88-0.96 of the time (cells of 1.1
/// and 5.6 MB; 1e5 random points the same), 3D of 2e4 (4.7 MB) the same; with it, 2D at 1e6
/// (56 MB) 0.88-0.94 and 3D at 1e5 (23 MB) 0.92-0.99 (`repair_probe`, alternated, 2026-12-25).
const PREFETCH_APEX_BYTES: usize = 8 << 20;

/// Per local vertex, whether it is where it was, bit for bit (a coordinate turning from 0.0 to
/// -0.0 changes its rank in the perturbation's order, so it counts as moved).
fn unmoved<D: Dim>(now: &[D::Point], before: &[D::Point]) -> Vec<bool> {
    now.iter().zip(before).map(|(a, b)| same_bits::<D>(a, b)).collect()
}

/// Whether two points are the same bit for bit (see [`unmoved`]).
fn same_bits<D: Dim>(a: &D::Point, b: &D::Point) -> bool {
    a.coords().iter().zip(b.coords()).all(|(x, y)| x.to_bits() == y.to_bits())
}

enum Flip {
    NotNeeded,
    Done,
    Stuck,
}

impl<D: Dim> Delaunay<D> {
    /// Restores the Delaunay property for the moved positions `pts` (the caller's points, same
    /// indices as before). Points that are not vertices (duplicates, removed) are ignored. Falls
    /// back to a full rebuild when relocating the inverted vertices would cost more.
    pub fn repair(&mut self, pts: &[D::Point]) -> Result<RepairReport, DelaunayError> {
        self.repair_with(pts, RepairPolicy::default())
    }

    /// [`repair`](Self::repair) with an explicit policy.
    pub fn repair_with(&mut self, pts: &[D::Point], policy: RepairPolicy) -> Result<RepairReport, DelaunayError> {
        if pts.len() != self.to_local.len() {
            return Err(DelaunayError::PointCountMismatch { expected: self.to_local.len(), got: pts.len() });
        }
        super::check_points::<D>(pts)?;
        let mut np = std::mem::take(&mut self.spare_pos);
        np.clear();
        np.extend_from_slice(&self.pos);
        self.scatter_user_points(pts, &mut np);
        let mut report = RepairReport::default();
        // A relocation that fails half way has taken its vertices out of the tessellation: the
        // rebuild that follows must start from the vertex set as it was (it had lost them, and
        // their particles flew as isolated ones through a 3D tank at rest).
        let (was_vertex, duplicates) = (self.is_vtx.clone(), self.duplicates.len());
        if let Some((lo, hi)) = self.frame_safe {
            let outside = np[self.n_frame as usize..].iter().any(|p| (0..D::N).any(|k| p[k] < lo[k] || p[k] > hi[k]));
            if outside {
                self.rebuild_from_caller(pts, true)?;
                self.spare_pos = np;
                report.full_rebuild = true;
                return Ok(report);
            }
        }
        let mut invalid: Vec<u32> = Vec::new();
        // A finite cell none of whose vertices moved is still positive.
        let mut still = unmoved::<D>(&np, &self.pos);
        if still.iter().all(|&s| s) {
            self.spare_pos = std::mem::replace(&mut self.pos, np);
            return Ok(report);
        }
        let vertices = self.is_vtx.iter().filter(|&&v| v).count();
        let max_inverted_3d = policy.max_inverted_share_3d * vertices as f64;
        // In 3D, every 64th cell first: when those alone clearly exceed the policy's share, the
        // full sweep (0.1 s before a 3.2 s rebuild of 1e6 points) is not needed to know it.
        let sampled = if D::N == 3 && max_inverted_3d.is_finite() { self.inverted_in_sample(&np, &still) } else { 0 };
        let give_up_early =
            sampled >= MIN_SAMPLED_INVERTED && (sampled * SAMPLE_STRIDE) as f64 > SAMPLE_MARGIN * max_inverted_3d;
        if give_up_early {
            (report.inverted, report.estimated) = (sampled * SAMPLE_STRIDE, true);
        } else {
            for c in 0..self.cells.len() as u32 {
                self.prefetch_vertices_ahead(&np, &still, c);
                if !self.is_alive(c) {
                    continue;
                }
                if self.is_ghost(c) {
                    if self.hull_reflex(&np, c) {
                        invalid.push(c);
                    }
                } else if self.inverted_at(&np, &still, c) {
                    invalid.push(c);
                    report.inverted += 1;
                }
            }
        }
        // Relocating a vertex costs tens of insertions: past a share of the vertices, building
        // from scratch is cheaper (measured with `cargo xtask bench remesh`), so the pull-back
        // gives up as soon as it exceeds that budget.
        let budget = (policy.max_relocated_share * vertices as f64).min(usize::MAX as f64) as usize;
        let moved_back = if give_up_early {
            None
        } else if invalid.is_empty() {
            Some(Vec::new())
        } else if invalid.len() > budget || (D::N == 3 && report.inverted as f64 > max_inverted_3d) {
            None
        } else {
            self.pull_back(&mut np, &invalid, budget)
        };
        report.relocated = moved_back.as_ref().map_or(0, |m| m.len());
        // `np` now holds the pulled-back positions: the tessellation is valid there.
        let ok = match moved_back {
            Some(back) => {
                // The vertices pulled all the way back are at their last positions again.
                for &l in &back {
                    still[l as usize] = same_bits::<D>(&np[l as usize], &self.pos[l as usize]);
                }
                self.flip_all(&np, &still, &mut report) && self.relocate(&mut np, pts, &back, &mut report)
            }
            None => false,
        };
        if !ok {
            self.is_vtx = was_vertex;
            self.duplicates.truncate(duplicates);
            report.full_rebuild = true;
            match self.rebuild_from_caller(pts, false) {
                // Too few for a build of their own (`self` untouched): `rebuild_all` takes the
                // frame's corners as points.
                Err(DelaunayError::TooFewPoints { .. }) => {
                    self.scatter_user_points(pts, &mut np);
                    self.rebuild_all(&np)?;
                }
                rebuilt => {
                    rebuilt?;
                    self.spare_pos = np;
                    return Ok(report);
                }
            }
        }
        self.spare_pos = std::mem::replace(&mut self.pos, np);
        Ok(report)
    }

    /// Whether finite cell `c`, some of whose vertices moved, is inverted or flat at `np`.
    #[inline(always)]
    fn inverted_at(&self, np: &[D::Point], still: &[bool], c: u32) -> bool {
        let s = &self.cells[c as usize].v;
        !s.as_ref().iter().all(|&w| still[w as usize]) && orient_cell::<D>(np, s) <= 0.0
    }

    /// Inverted or flat finite cells among every `SAMPLE_STRIDE`-th cell slot.
    fn inverted_in_sample(&self, np: &[D::Point], still: &[bool]) -> usize {
        (0..self.cells.len() as u32)
            .step_by(SAMPLE_STRIDE)
            .filter(|&c| self.is_alive(c) && !self.is_ghost(c) && self.inverted_at(np, still, c))
            .count()
    }

    /// Writes the caller's points into `np` at their local ids, in the caller's order: the
    /// reads sequential and the writes scattered, which do not stall (in local order, the
    /// scattered reads took 8.5 ms of a 2D repair at 1e6 points, these writes 3.5).
    fn scatter_user_points(&self, pts: &[D::Point], np: &mut [D::Point]) {
        for (p, &l) in pts.iter().zip(&self.to_local) {
            if l != NONE {
                np[l as usize] = *p;
            }
        }
    }

    /// Whether ghost `c` meets a neighbouring ghost at a reflex hull edge (the hull is no
    /// longer convex there).
    fn hull_reflex(&self, pos: &[D::Point], c: u32) -> bool {
        let s = &self.cells[c as usize].v;
        (0..D::V).any(|i| {
            let e = self.cells[c as usize].n[i];
            s[i] != INF && self.is_ghost(cell_of(e)) && self.facet_violates(pos, c, i)
        })
    }

    /// Whether cell `c` is invalid at positions `pos`: a finite cell that is not positive, or a
    /// ghost at a reflex hull edge.
    fn invalid_at(&self, pos: &[D::Point], c: u32) -> bool {
        if self.is_ghost(c) {
            self.hull_reflex(pos, c)
        } else {
            orient_cell::<D>(pos, &self.cells[c as usize].v) <= 0.0
        }
    }

    /// Moves vertices of invalid cells (inverted simplices, ghosts at reflex hull edges) back
    /// towards their previous positions in `np`, until every cell is valid: then the complex is
    /// a triangulation with a convex hull and flips are safe. Of a finite cell's vertices, the
    /// first (most moved first) whose star some point on its way back makes valid goes there
    /// ([`Self::part_way_back`]); otherwise the one that moved most goes all the way back. A cell
    /// still invalid once all its vertices are back sends those moved part way all the way.
    /// Returns the moved vertices (local ids), or `None` once more than `budget` would have to
    /// move.
    fn pull_back(&mut self, np: &mut [D::Point], invalid: &[u32], budget: usize) -> Option<Vec<u32>> {
        self.ensure_vertex_cells();
        let mut back: Vec<u32> = Vec::new();
        let mut is_back = vec![false; np.len()];
        let mut bad: Vec<u32> = invalid.to_vec();
        let mut star = Vec::new();
        while !bad.is_empty() {
            let mut changed = Vec::new();
            for &c in &bad {
                if !self.invalid_at(np, c) {
                    continue;
                }
                // Candidates: the cell's vertices, and for a ghost its ghost neighbours' too.
                let mut cand: Vec<u32> = self.cells[c as usize].v.as_ref().to_vec();
                if self.is_ghost(c) {
                    for i in 0..D::V {
                        let n = cell_of(self.cells[c as usize].n[i]);
                        if self.is_ghost(n) {
                            cand.extend_from_slice(self.cells[n as usize].v.as_ref());
                        }
                    }
                }
                // Only vertices that moved can go back: the frame's corners never do, and at
                // tiny scales (squared displacements of 1e-600 are zero) the lowest ids, the
                // corners, came first and were relocated as if they were caller's points.
                cand.retain(|&w| {
                    w != INF && !is_back[w as usize] && !same_bits::<D>(&np[w as usize], &self.pos[w as usize])
                });
                // Most moved first (ties: the lower id).
                cand.sort_unstable_by(|&a, &b| {
                    let da = (np[a as usize] - self.pos[a as usize]).norm_sq();
                    let db = (np[b as usize] - self.pos[b as usize]).norm_sq();
                    db.total_cmp(&da).then(a.cmp(&b))
                });
                let Some(&first) = cand.first() else {
                    // Every vertex is back: those only part way go all the way (a neighbour's
                    // later move back can invert a cell their check saw positive); at its last
                    // positions the cell is valid.
                    for &w in self.cells[c as usize].v.as_ref() {
                        if w != INF && !same_bits::<D>(&np[w as usize], &self.pos[w as usize]) {
                            np[w as usize] = self.pos[w as usize];
                            changed.push(w);
                        }
                    }
                    continue;
                };
                let part = if self.is_ghost(c) {
                    None
                } else {
                    cand.iter().find_map(|&w| self.part_way_back(np, w, &mut star).map(|p| (w, p)))
                };
                let (pick, to) = part.unwrap_or((first, self.pos[first as usize]));
                is_back[pick as usize] = true;
                np[pick as usize] = to;
                back.push(pick);
                changed.push(pick);
                if back.len() > budget {
                    return None;
                }
            }
            if changed.is_empty() {
                break;
            }
            bad.clear();
            for &w in &changed {
                self.star_local(w, &mut star);
                for &c in &star {
                    // A ghost's reflexity also depends on its ghost neighbours' vertices.
                    if self.invalid_at(np, c) {
                        bad.push(c);
                    }
                    if self.is_ghost(c) {
                        for i in 0..D::V {
                            let n = cell_of(self.cells[c as usize].n[i]);
                            if self.is_ghost(n) && self.invalid_at(np, n) {
                                bad.push(n);
                            }
                        }
                    }
                }
            }
            bad.sort_unstable();
            bad.dedup();
        }
        Some(back)
    }

    /// A point on vertex `w`'s way back from `np[w]` to its last position at which every cell
    /// of its star is positive (exactly), if there is one. Each cell's measure is affine in the
    /// position of one of its vertices, so along the segment the cells positive at both ends
    /// stay positive, and each other cell bounds the part of the segment where it is: the
    /// middle of their common part is taken. A smooth motion (a shear) that inverts a sliver
    /// leaves such a point; going all the way back instead inverts cells of `w`'s star whose
    /// other vertices moved with it, whose vertices then go back too: one inverted sliver of a
    /// sheared 3D lattice of 1e5 points sent 1,381 vertices back (each then removed and
    /// inserted again).
    fn part_way_back(&self, np: &[D::Point], w: u32, star: &mut Vec<u32>) -> Option<D::Point> {
        let (from, to) = (np[w as usize], self.pos[w as usize]);
        self.star_local(w, star);
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for &c in star.iter() {
            let s = self.cells[c as usize].v;
            if s.contains(INF) {
                return None;
            }
            let measure_with = |q: &D::Point| {
                let mut r: [&D::Point; 4] = [q; 4];
                for j in 0..D::V {
                    if s[j] != w {
                        r[j] = &np[s[j] as usize];
                    }
                }
                D::signed_measure(&r[..D::V])
            };
            // The measure along the way back, t = 0 at `from` and 1 at `to`.
            let (m0, m1) = (measure_with(&from), measure_with(&to));
            match (m0 > 0.0, m1 > 0.0) {
                (true, true) => {}
                (true, false) => hi = hi.min(m0 / (m0 - m1)),
                (false, true) => lo = lo.max(m0 / (m0 - m1)),
                (false, false) => return None,
            }
        }
        if lo >= hi {
            return None;
        }
        let t = 0.5 * (lo + hi);
        let mut p = from;
        for j in 0..D::N {
            p[j] = from[j] + t * (to[j] - from[j]);
        }
        // Decided exactly at the rounded point.
        let positive = star.iter().all(|&c| {
            let s = self.cells[c as usize].v;
            orient_replace::<D>(np, &s, s.position(w).expect("a star cell holds its vertex"), &p) > 0.0
        });
        positive.then_some(p)
    }

    /// For each of the vertices `back` (local ids), a vertex it shares a cell with, as sorted
    /// `(vertex, neighbour)` pairs (`INF` when it has no finite one): where its walk starts
    /// when it goes back in ([`Self::hint_near`]). The vertex map must be valid.
    fn neighbours_of(&self, back: &[u32]) -> Vec<(u32, u32)> {
        let mut near: Vec<(u32, u32)> = back
            .iter()
            .map(|&l| {
                let c = self.vertex_cell[l as usize];
                let w = if c == NONE {
                    None
                } else {
                    self.cells[c as usize].v.as_ref().iter().copied().find(|&w| w != l && w != INF)
                };
                (l, w.unwrap_or(INF))
            })
            .collect();
        near.sort_unstable();
        near
    }

    /// Starts the next walk at a cell of the vertex `l` was a neighbour of before its removal
    /// (see [`Self::neighbours_of`]), when that is still a vertex: a relocated vertex moved
    /// by a fraction of the spacing, where the last insertion along the curve through the
    /// relocated ones is several spacings away (a 2D repair of 1e5 random points walked 19
    /// steps per reinsertion from there).
    fn hint_near(&mut self, near: &[(u32, u32)], l: u32) {
        let Ok(k) = near.binary_search_by_key(&l, |&(v, _)| v) else {
            return;
        };
        let w = near[k].1;
        if w != INF && self.vertex_cells_valid && self.is_vtx[w as usize] && self.vertex_cell[w as usize] != NONE {
            self.hint = self.vertex_cell[w as usize];
        }
    }

    /// Removes the pulled-back vertices cluster by cluster, then inserts them at their new
    /// positions. Returns false when a removal could not be done locally.
    fn relocate(&mut self, np: &mut [D::Point], pts: &[D::Point], back: &[u32], report: &mut RepairReport) -> bool {
        if back.is_empty() {
            return true;
        }
        self.ensure_vertex_cells();
        let near = self.neighbours_of(back);
        // Small clusters go in one local rebuild; vertices of large clusters (whose union of
        // stars would be a big region) one by one, each removal keeping the tessellation
        // Delaunay for the next. In 2D each goes by flips, one by one, where it can.
        const MAX_CLUSTER: usize = 8;
        let mut groups = Vec::new();
        let mut left = back.to_vec();
        if D::N == 2 {
            left.clear();
            for &l in back {
                let (removed, changed) = self.remove_by_flips(np, l);
                if !matches!(self.restore_delaunay_around(np, &changed), Ok(true)) {
                    return false;
                }
                if !removed {
                    left.push(l);
                }
            }
        }
        for cluster in self.vertex_clusters(&left) {
            if cluster.len() <= MAX_CLUSTER {
                groups.push(cluster);
            } else {
                groups.extend(cluster.into_iter().map(|v| vec![v]));
            }
        }
        for group in groups {
            let mut done = false;
            for rings in 0..3 {
                let region = self.region_around(&group, rings);
                if let Some(ids) = self.rebuild_region(np, &region, &group) {
                    report.local_rebuilds += 1;
                    self.hint = ids[0];
                    done = true;
                    break;
                }
            }
            if !done {
                return false;
            }
        }
        for &l in back {
            np[l as usize] = pts[self.to_user[l as usize] as usize];
        }
        // Along a Hilbert curve, so that each walk starts next to the last insertion (in the
        // pull-back's order, 2D walks took 66 steps: a third of the repair's time).
        let mut order = back.to_vec();
        crate::spatial_sort::hilbert_sort::<D>(np, &mut order);
        for &l in &order {
            self.hint_near(&near, l);
            if self.insert_local(np, l).is_err() {
                return false;
            }
        }
        true
    }

    /// Splits local vertices into groups whose stars overlap (share a cell).
    fn vertex_clusters(&mut self, seeds: &[u32]) -> Vec<Vec<u32>> {
        let mut parent: Vec<usize> = (0..seeds.len()).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut owner: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
        let mut star = Vec::new();
        for (k, &v) in seeds.iter().enumerate() {
            self.star_local(v, &mut star);
            for &c in &star {
                match owner.get(&c) {
                    Some(&o) => {
                        let (a, b) = (find(&mut parent, o), find(&mut parent, k));
                        parent[a] = b;
                    }
                    None => {
                        owner.insert(c, k);
                    }
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<u32>> = std::collections::BTreeMap::new();
        for (k, &v) in seeds.iter().enumerate() {
            let r = find(&mut parent, k);
            groups.entry(r).or_default().push(v);
        }
        groups.into_values().collect()
    }

    /// Tests every facet once and flips until all are locally Delaunay. Returns false when a
    /// stuck facet could not be fixed locally.
    ///
    /// `still`: per local vertex, whether `pos` has it where `self.pos` does. The tessellation
    /// is Delaunay at `self.pos`, so a facet none of whose points moved is still locally
    /// Delaunay and needs no test. That is every facet among wall particles, which never move;
    /// their lattice cells are co-circular (co-spherical), so each test there would take the
    /// slow exact path at every repair.
    fn flip_all(&mut self, pos: &[D::Point], still: &[bool], report: &mut RepairReport) -> bool {
        let mut stack: Vec<u32> = Vec::new();
        let mut stuck: Vec<u32> = Vec::new();
        let at_rest = |w: u32| w == INF || still[w as usize];
        let mut c = 0u32;
        while (c as usize) < self.cells.len() {
            self.prefetch_ahead(pos, c);
            if self.facets_clear(pos, still, c) {
                c += 1;
                continue;
            }
            // The cell's in-sphere cofactors serve all its facets (computed on first need; the
            // screen's were measured no cheaper to pass in).
            let mut cof: Option<([f64; 4], f64)> = None;
            for i in 0..D::V {
                if !self.is_alive(c) {
                    break;
                }
                let e = self.cells[c as usize].n[i];
                let n = cell_of(e);
                if n < c {
                    continue;
                }
                let b = self.cells[n as usize].v[slot_of(e)];
                if at_rest(b) && self.cells[c as usize].v.as_ref().iter().all(|&w| at_rest(w)) {
                    continue;
                }
                if !self.is_ghost(c) {
                    if b == INF {
                        continue;
                    }
                    let s = self.cells[c as usize].v;
                    let (k, pm) = *cof.get_or_insert_with(|| {
                        let mut r: [&D::Point; 4] = [&pos[s[0] as usize]; 4];
                        gather::<D>(pos, s.as_ref(), &mut r[..D::V]);
                        D::sphere_cofactors(&r[..D::V])
                    });
                    // A clearly empty sphere needs no further work; otherwise decide exactly.
                    if sphere_test::<D>(&k, pm, &pos[s[0] as usize], &pos[b as usize]) < 0.0 {
                        continue;
                    }
                }
                match self.try_flip(pos, c, i, &mut stack) {
                    Flip::Done => {
                        report.flips += 1;
                        cof = None;
                        self.drain(pos, &mut stack, &mut stuck, report);
                    }
                    Flip::Stuck => stuck.push(enc(c, i)),
                    Flip::NotNeeded => {}
                }
            }
            c += 1;
        }
        self.settle_stuck(pos, &mut stack, &mut stuck, report)
    }

    /// Whether the sweep can pass cell `c` by: a free slot, or a finite cell each of whose
    /// facets is tested from the other side, or has its points at rest, or is clearly locally
    /// Delaunay (a ghost never is passed by). All facets are tested with no branch between them
    /// (whether the neighbour's id is lower is a coin toss in memory order); a cell where any
    /// facet may need work (a flip, an uncertain test) goes through the sweep's per-facet loop.
    #[inline(always)]
    fn facets_clear(&self, pos: &[D::Point], still: &[bool], c: u32) -> bool {
        let cell = &self.cells[c as usize];
        let s = cell.v;
        if s[0] == DEAD {
            return true;
        }
        if s.contains(INF) {
            return false;
        }
        let rest = s.as_ref().iter().all(|&w| still[w as usize]);
        let mut r: [&D::Point; 4] = [&pos[s[0] as usize]; 4];
        gather::<D>(pos, s.as_ref(), &mut r[..D::V]);
        let (k, pm) = D::sphere_cofactors(&r[..D::V]);
        let mut clear = true;
        for i in 0..D::V {
            let e = cell.n[i];
            let n = cell_of(e);
            let b = self.cells[n as usize].v[slot_of(e)];
            let hull = b == INF;
            let q = if hull { s[0] } else { b };
            let t = sphere_test::<D>(&k, pm, r[0], &pos[q as usize]);
            clear &= (n < c) | hull | (t < 0.0) | (rest && still[q as usize]);
        }
        clear
    }

    /// Asks for what the orientation sweep of cell `c + PREFETCH_AHEAD` will read: its
    /// vertices' positions and flags (cells in memory order visit vertices scattered).
    #[inline(always)]
    fn prefetch_vertices_ahead(&self, pos: &[D::Point], still: &[bool], c: u32) {
        if let Some(far) = self.cells.get(c as usize + PREFETCH_AHEAD) {
            for &w in far.v.as_ref() {
                if let (Some(p), Some(s)) = (pos.get(w as usize), still.get(w as usize)) {
                    prefetch(p);
                    prefetch(s);
                }
            }
        }
    }

    /// Asks for what the flip sweep of cell `c + PREFETCH_AHEAD` will read: its neighbour
    /// cells (a sweep in memory order meets them scattered, and waiting for each was most of
    /// the sweep's time), and for the cell half as far ahead, whose neighbours are cached by
    /// now, the points opposite its facets (for large tessellations, see
    /// [`PREFETCH_APEX_BYTES`]).
    #[inline(always)]
    fn prefetch_ahead(&self, pos: &[D::Point], c: u32) {
        if let Some(far) = self.cells.get(c as usize + PREFETCH_AHEAD) {
            for &e in far.n.as_ref() {
                if let Some(n) = self.cells.get(cell_of(e) as usize) {
                    prefetch(n);
                }
            }
        }
        if let Some(near) = self.cells.get(c as usize + PREFETCH_AHEAD / 2) {
            if near.v[0] != DEAD && std::mem::size_of_val(&self.cells[..]) > PREFETCH_APEX_BYTES {
                for &e in near.n.as_ref() {
                    let b = self.cells.get(cell_of(e) as usize).map_or(INF, |n| n.v[slot_of(e)]);
                    if let Some(p) = pos.get(b as usize) {
                        prefetch(p);
                    }
                }
            }
        }
    }

    /// Processes queued facets (encoded cell/slot) until none needs a flip.
    fn drain(&mut self, pos: &[D::Point], stack: &mut Vec<u32>, stuck: &mut Vec<u32>, report: &mut RepairReport) {
        while let Some(e) = stack.pop() {
            let (c, i) = (cell_of(e), slot_of(e));
            if !self.is_alive(c) {
                continue;
            }
            match self.try_flip(pos, c, i, stack) {
                Flip::Done => report.flips += 1,
                Flip::Stuck => stuck.push(e),
                Flip::NotNeeded => {}
            }
        }
    }

    /// Re-tessellates the neighbourhoods of facets no flip could fix, until none is left.
    fn settle_stuck(
        &mut self,
        pos: &[D::Point],
        stack: &mut Vec<u32>,
        stuck: &mut Vec<u32>,
        report: &mut RepairReport,
    ) -> bool {
        let mut rounds = 0;
        while let Some(e) = stuck.pop() {
            let (c, i) = (cell_of(e), slot_of(e));
            if !self.is_alive(c) || !self.facet_violates(pos, c, i) {
                continue;
            }
            rounds += 1;
            if rounds > 64 + self.cells.len() / 16 {
                return false;
            }
            self.ensure_vertex_cells();
            let n = cell_of(self.cells[c as usize].n[i]);
            let mut seeds: Vec<u32> = self.cells[c as usize].v.as_ref().to_vec();
            seeds.extend_from_slice(self.cells[n as usize].v.as_ref());
            seeds.retain(|&v| v != INF);
            seeds.sort_unstable();
            seeds.dedup();
            let mut ok = false;
            for rings in 0..3 {
                let region = self.region_around(&seeds, rings);
                if let Some(ids) = self.rebuild_region(pos, &region, &[]) {
                    report.local_rebuilds += 1;
                    for &m in &ids {
                        for k in 0..D::V {
                            stack.push(enc(m, k));
                        }
                    }
                    ok = true;
                    break;
                }
            }
            if !ok {
                return false;
            }
            self.drain(pos, stack, stuck, report);
        }
        true
    }

    /// Flips around freshly created cells until their neighbourhood is Delaunay again; returns
    /// false (after rebuilding everything) when local work could not finish.
    pub(super) fn restore_delaunay_around(&mut self, pos: &[D::Point], cells: &[u32]) -> Result<bool, DelaunayError> {
        let mut stack: Vec<u32> = cells.iter().flat_map(|&c| (0..D::V).map(move |k| enc(c, k))).collect();
        let mut stuck = Vec::new();
        let mut report = RepairReport::default();
        self.drain(pos, &mut stack, &mut stuck, &mut report);
        if !self.settle_stuck(pos, &mut stack, &mut stuck, &mut report) {
            self.rebuild_all(pos)?;
            return Ok(false);
        }
        Ok(true)
    }

    /// Whether the facet (c, i) violates the empty-sphere criterion.
    pub(super) fn facet_violates(&self, pos: &[D::Point], c: u32, i: usize) -> bool {
        let e = self.cells[c as usize].n[i];
        let b = self.cells[cell_of(e) as usize].v[slot_of(e)];
        b != INF && conflicts::<D>(pos, &self.cells[c as usize].v, &pos[b as usize])
    }

    /// Sign of the orientation of a candidate cell: exact for finite cells; for a ghost, whether
    /// `witness` lies strictly on the inner side of its hull facet.
    pub(super) fn candidate_sign(pos: &[D::Point], s: &D::Simplex, witness: u32) -> f64 {
        match s.position(INF) {
            None => orient_cell::<D>(pos, s),
            Some(k) => {
                if witness == INF {
                    return 0.0;
                }
                -orient_replace::<D>(pos, s, k, &pos[witness as usize])
            }
        }
    }

    /// Tests facet (c, i) and flips it when it is not locally Delaunay.
    fn try_flip(&mut self, pos: &[D::Point], c: u32, i: usize, stack: &mut Vec<u32>) -> Flip {
        let e = self.cells[c as usize].n[i];
        let (n, j) = (cell_of(e), slot_of(e));
        let b = self.cells[n as usize].v[j];
        if b == INF || !conflicts::<D>(pos, &self.cells[c as usize].v, &pos[b as usize]) {
            return Flip::NotNeeded;
        }
        let vc = self.cells[c as usize].v;
        // Candidates: c with each shared-facet vertex x replaced by the far apex b.
        let mut cand = [D::Simplex::default(); 4];
        let mut negative = [0usize; 4];
        let mut n_neg = 0;
        for x in 0..D::V {
            if x == i {
                continue;
            }
            let mut s = vc;
            s[x] = b;
            cand[x] = s;
            let sign = Self::candidate_sign(pos, &s, vc[x]);
            if sign == 0.0 {
                return Flip::Stuck;
            }
            if sign < 0.0 {
                negative[n_neg] = x;
                n_neg += 1;
            }
        }
        match (D::N, n_neg) {
            (2, 0) => self.flip22(c, i, stack),
            // 2-3: the segment between the apexes crosses the shared facet.
            (3, 0) => self.flip23(c, i, &cand, stack),
            // 3-2: the edge opposite x is shared by exactly three cells c, n and t.
            (3, 1) => {
                let x = negative[0];
                let t = self.neighbor(c, x);
                if t == n || !self.cells[t as usize].v.contains(b) {
                    return Flip::Stuck;
                }
                self.flip32(c, i, x, t, &cand, stack);
            }
            _ => return Flip::Stuck,
        }
        Flip::Done
    }

    /// Frees the cells `olds` and allocates `news` in their place as [`Self::replace`] does
    /// (the same ids in the same order, the old cells marked with a new epoch), without linking.
    fn swap_cells<const K: usize, const M: usize>(&mut self, olds: [u32; K], news: [D::Simplex; M]) -> [u32; M] {
        self.bump_epoch();
        for c in olds {
            self.cells[c as usize].m = self.epoch;
        }
        for c in olds {
            self.release(c);
        }
        news.map(|s| self.alloc(s))
    }

    /// Sets neighbour `slot` of the new cell `c` to the outer `e` (encoded), and `e`'s back.
    #[inline(always)]
    fn link_outer(&mut self, c: u32, slot: usize, e: u32) {
        self.cells[c as usize].n[slot] = e;
        self.cells[cell_of(e) as usize].n[slot_of(e)] = enc(c, slot);
    }

    /// After a flip: the vertex map, the new cells' outer facets queued (in `ids`' order) and
    /// the next walk's start. The facets between new cells need no test (half of a 2-3 flip's
    /// twelve): between finite cells, the in-sphere determinant of a new cell against its new
    /// neighbour's apex is the flipped facet's with two rows swapped, so of the opposite sign
    /// (with the 3D perturbation too); a finite cell facing a new ghost has the apex at
    /// infinity, and a ghost facing a new cell is beyond its hull facet by the candidate signs
    /// `try_flip` checked. (Queued as after [`Self::replace`], such an entry could be popped
    /// stale, after its cell id was reused or its neighbour changed, and send a stuck facet
    /// through the flips once more: the flips and local rebuilds, and so the cells' numbers,
    /// can differ from then, never the tessellation.)
    fn after_flip(&mut self, ids: &[u32], stack: &mut Vec<u32>) {
        if self.vertex_cells_valid {
            for &m in ids {
                for &w in self.cells[m as usize].v.as_ref() {
                    if w != INF {
                        self.vertex_cell[w as usize] = m;
                    }
                }
            }
        }
        for &m in ids {
            for k in 0..D::V {
                if !ids.contains(&cell_of(self.cells[m as usize].n[k])) {
                    stack.push(enc(m, k));
                }
            }
        }
        self.hint = ids[0];
    }

    /// The 3D 2-3 flip of facet (c, i) in place: cells `c = (a, f..)` and its neighbour `n`
    /// across the facet `f` opposite `a`, with apex `b`, become the three cells `cand[x]` (c
    /// with `f`'s vertex in slot x replaced by `b`). New cell x keeps c's outer neighbour across
    /// slot x, takes n's across `f[x]` in slot i, and meets new cell y in slot y (their facet
    /// `a b f[z]`). What [`Self::replace`] makes of the same cells, without its sort of twenty
    /// facets and its three allocations per flip (1-2 µs of a 3D flip).
    pub(super) fn flip23(&mut self, c: u32, i: usize, cand: &[D::Simplex; 4], stack: &mut Vec<u32>) {
        let e = self.cells[c as usize].n[i];
        let n = cell_of(e);
        let (vc, cn) = (self.cells[c as usize].v, self.cells[c as usize].n);
        let (vn, nn) = (self.cells[n as usize].v, self.cells[n as usize].n);
        let xs: [usize; 3] = std::array::from_fn(|k| if k < i { k } else { k + 1 });
        let outer_n = xs.map(|x| nn[vn.position(vc[x]).expect("the shared facet")]);
        let ids = self.swap_cells([c, n], xs.map(|x| cand[x]));
        for (k, &x) in xs.iter().enumerate() {
            self.link_outer(ids[k], x, cn[x]);
            self.link_outer(ids[k], i, outer_n[k]);
            for (m, &y) in xs.iter().enumerate() {
                if m != k {
                    self.cells[ids[k] as usize].n[y] = enc(ids[m], x);
                }
            }
        }
        self.after_flip(&ids, stack);
    }

    /// The 3D 3-2 flip in place: cells `c = (a, w, u, v)` (`w` in slot x), its neighbour `n`
    /// across the facet opposite `a`, with apex `b`, and `t`, c's neighbour across slot x, all
    /// around the edge `u v`, become `cand[y]` and `cand[z]` (c with `u` or `v` replaced by
    /// `b`). With `y` `u`'s slot and `z` `v`'s: new cell y keeps c's outer neighbour across
    /// slot y, takes n's across `u` in slot i, t's across `u` in slot x, and meets new cell z
    /// in slot z (their facet `a b w`).
    pub(super) fn flip32(&mut self, c: u32, i: usize, x: usize, t: u32, cand: &[D::Simplex; 4], stack: &mut Vec<u32>) {
        let n = cell_of(self.cells[c as usize].n[i]);
        let (vc, cn) = (self.cells[c as usize].v, self.cells[c as usize].n);
        let (vn, nn) = (self.cells[n as usize].v, self.cells[n as usize].n);
        let (vt, tn) = (self.cells[t as usize].v, self.cells[t as usize].n);
        let mut ys = [0usize; 2];
        for (m, y) in (0..4).filter(|&y| y != i && y != x).enumerate() {
            ys[m] = y;
        }
        let outer = ys.map(|y| {
            let u = vc[y];
            (cn[y], nn[vn.position(u).expect("n holds the edge")], tn[vt.position(u).expect("t holds the edge")])
        });
        let ids = self.swap_cells([c, n, t], ys.map(|y| cand[y]));
        for k in 0..2 {
            let (y, z) = (ys[k], ys[1 - k]);
            let (of_c, of_n, of_t) = outer[k];
            self.link_outer(ids[k], y, of_c);
            self.link_outer(ids[k], i, of_n);
            self.link_outer(ids[k], x, of_t);
            self.cells[ids[k] as usize].n[z] = enc(ids[1 - k], y);
        }
        self.after_flip(&ids, stack);
    }

    /// The 2D edge flip of facet (c, i) in place, for a convex quadrilateral: what
    /// [`Self::replace`] does for it (the same cells under the same ids, the same neighbours,
    /// the outer edges queued in the same order; see [`Self::after_flip`] for the diagonal),
    /// without its sort of the facets and its three allocations per flip. With `a = c[i]`,
    /// `p = c[i+1]`, `q = c[i+2]` and `b` the apex of the neighbour `n` across `pq`, the cells
    /// become `(a, b, q)` and `(a, p, b)`, in `c`'s slots.
    fn flip22(&mut self, c: u32, i: usize, stack: &mut Vec<u32>) {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let e = self.cells[c as usize].n[i];
        let (n, j) = (cell_of(e), slot_of(e));
        let vc = self.cells[c as usize].v;
        let vn = self.cells[n as usize].v;
        let (p, q, b) = (vc[i1], vc[i2], vn[j]);
        let slot_in_n = |w: u32| (0..3).find(|&k| vn[k] == w).expect("shared edge");
        // Outer neighbours: of c across (a, q) and (a, p); of n across (b, q) and (p, b).
        let c_aq = self.cells[c as usize].n[i1];
        let c_ap = self.cells[c as usize].n[i2];
        let n_bq = self.cells[n as usize].n[slot_in_n(p)];
        let n_pb = self.cells[n as usize].n[slot_in_n(q)];
        let (mut va, mut vb) = (vc, vc);
        va[i1] = b;
        vb[i2] = b;
        // `replace` lists the new cells in the order of the slot whose vertex `b` replaces, and
        // its release-then-allocate gives the first n's id, the second c's.
        let (ca, cb) = if i1 < i2 { (n, c) } else { (c, n) };
        let mut na = D::Simplex::default();
        let mut nb = D::Simplex::default();
        na[i] = n_bq;
        na[i1] = c_aq;
        na[i2] = enc(cb, i1);
        nb[i] = n_pb;
        nb[i1] = enc(ca, i2);
        nb[i2] = c_ap;
        self.cells[ca as usize].v = va;
        self.cells[ca as usize].n = na;
        self.cells[cb as usize].v = vb;
        self.cells[cb as usize].n = nb;
        for (cell, slot, outer) in [(ca, i, n_bq), (ca, i1, c_aq), (cb, i, n_pb), (cb, i2, c_ap)] {
            self.cells[cell_of(outer) as usize].n[slot_of(outer)] = enc(cell, slot);
        }
        self.bump_epoch();
        // `replace` lists n's cell first either way; only the four outer edges are queued: after
        // a Delaunay flip the new diagonal `(a, b)` is locally Delaunay (`remove_by_flips`,
        // whose flips are not, ignores the queue).
        self.after_flip(&[n, c], stack);
    }

    /// Removes the interior 2D vertex `l` by flips: edges at `l` whose quadrilateral is convex
    /// are flipped away until three are left, and the three triangles then merge into one.
    /// Returns whether `l` was removed: not when it is on the hull, its star is larger than 64
    /// cells, or no edge at it can be flipped (its neighbours co-circular about it, as at a
    /// lattice cell's centre); the caller then removes it from a fresh tessellation of its star.
    /// Either way the flips leave a valid tessellation whose only edges that may not be locally
    /// Delaunay are those of the cells returned (the ears cut off, the merged cell, and on
    /// failure `l`'s star): [`Self::restore_delaunay_around`] them (Lawson's flips; a collinear
    /// case goes to the stuck-facet rebuild). 3.7-4.8 µs per removal with the
    /// restoring, against 8.3-9.1 from the fresh tessellation (`cargo run --release -p xtask
    /// --example removal_probe 2 2000`, 2D jittered lattice). The vertex map must be valid.
    pub(super) fn remove_by_flips(&mut self, pos: &[D::Point], l: u32) -> (bool, Vec<u32>) {
        debug_assert!(D::N == 2 && self.vertex_cells_valid);
        let mut changed: Vec<u32> = Vec::new();
        let mut star: Vec<u32> = Vec::new();
        let mut ignored = Vec::new();
        loop {
            if self.ccw_star(l, &mut star).is_none() {
                // (A hull or oversized star: no flip was made, since flips keep it so.)
                return (false, changed);
            }
            if star.len() == 3 {
                break;
            }
            // The first edge at `l` whose flip leaves both triangles positive.
            let flip = star.iter().find_map(|&c| {
                let v = self.cells[c as usize].v;
                let k = v.position(l).expect("in the star");
                let i = (k + 1) % 3; // the edge (l, v[k + 2]) lies opposite slot k + 1
                let e = self.cells[c as usize].n[i];
                let apex = self.cells[cell_of(e) as usize].v[slot_of(e)];
                let (mut s1, mut s2) = (v, v);
                s1[(i + 1) % 3] = apex;
                s2[(i + 2) % 3] = apex;
                (orient_cell::<D>(pos, &s1) > 0.0 && orient_cell::<D>(pos, &s2) > 0.0).then_some((c, i))
            });
            let Some((c, i)) = flip else {
                // The flips made so far changed edges between cells of the star too.
                changed.extend_from_slice(&star);
                return (false, changed);
            };
            let n = cell_of(self.cells[c as usize].n[i]);
            self.flip22(c, i, &mut ignored);
            // The cell that no longer holds `l` is final here; Lawson's flips check it below.
            let ear = if self.cells[c as usize].v.contains(l) { n } else { c };
            if !changed.contains(&ear) {
                changed.push(ear);
            }
        }
        // Three triangles (l, u_j, u_j+1) around l: one (u_0, u_1, u_2) in the first's slot,
        // whose edge (u_j, u_j+1), opposite u_j+2 in slot j + 2, is triangle j's outer edge.
        let keep = star[0];
        let mut v = D::Simplex::default();
        let mut nb = D::Simplex::default();
        for (j, &t) in star.iter().enumerate() {
            let vt = self.cells[t as usize].v;
            let k = vt.position(l).expect("in the star");
            v[j] = vt[(k + 1) % 3];
            nb[(j + 2) % 3] = self.cells[t as usize].n[k];
        }
        for &t in &star[1..] {
            self.release(t);
            changed.retain(|&c| c != t);
        }
        self.cells[keep as usize].v = v;
        self.cells[keep as usize].n = nb;
        for slot in 0..3 {
            let e = nb[slot];
            self.cells[cell_of(e) as usize].n[slot_of(e)] = enc(keep, slot);
            self.vertex_cell[v[slot] as usize] = keep;
        }
        self.is_vtx[l as usize] = false;
        self.vertex_cell[l as usize] = NONE;
        self.hint = keep;
        changed.push(keep);
        self.counters.removed_by_flips += 1;
        (true, changed)
    }

    /// The cells around local vertex `l` in counter-clockwise order (2D), or `None` when one
    /// is a ghost (`l` on the hull). The vertex map must be valid.
    fn ccw_star(&self, l: u32, out: &mut Vec<u32>) -> Option<()> {
        out.clear();
        let c0 = self.vertex_cell[l as usize];
        if c0 == NONE {
            return None;
        }
        let mut c = c0;
        loop {
            let v = self.cells[c as usize].v;
            if v.contains(INF) || out.len() > 64 {
                return None;
            }
            out.push(c);
            // In (l, a, b) the next cell counter-clockwise shares (l, b), opposite a.
            let k = v.position(l).expect("the vertex map points at a cell holding l");
            c = cell_of(self.cells[c as usize].n[(k + 1) % 3]);
            if c == c0 {
                return Some(());
            }
        }
    }

    /// Whether every finite cell is positive and every facet locally Delaunay at the internal
    /// positions.
    pub fn is_locally_delaunay(&self) -> bool {
        let pos = &self.pos;
        (0..self.cells.len() as u32).filter(|&c| self.is_alive(c)).all(|c| {
            (self.is_ghost(c) || orient_cell::<D>(pos, &self.cells[c as usize].v) > 0.0)
                && (0..D::V).all(|i| !self.facet_violates(pos, c, i))
        })
    }
}
