//! Topological surgery on the tessellation: replacing a set of cells by another set covering the
//! same region (used by flips, local rebuilds and vertex removal), and rebuilding a region from a
//! small fresh tessellation of its vertices.

use super::{DEAD, Delaunay, DelaunayError, Duplicates, INF, NONE, Options, cell_of, enc};
use crate::math::Dim;

/// Sorted vertex set of the facet opposite slot `i` of `s`, and the orientation this cell induces
/// on it (+1 or -1). Two cells sharing a facet in a consistently oriented complex induce opposite
/// signs.
#[inline]
pub(super) fn facet_key<D: Dim>(s: &D::Simplex, i: usize) -> (D::Facet, i8) {
    let mut f = D::Facet::default();
    let mut m = 0;
    for j in 0..D::V {
        if j != i {
            f[m] = s[j];
            m += 1;
        }
    }
    // Parity of the sort permutation (insertion sort on at most 3 entries).
    let mut parity = if i % 2 == 0 { 1i8 } else { -1 };
    let a = f.as_mut();
    for x in 1..a.len() {
        let mut y = x;
        while y > 0 && a[y - 1] > a[y] {
            a.swap(y - 1, y);
            parity = -parity;
            y -= 1;
        }
    }
    (f, parity)
}

/// One facet seen while matching old against new cells.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct FacetUse<F> {
    key: F,
    /// 0: external facet of the old region (outer neighbour known), 1: facet of a new cell.
    kind: u8,
    sign: i8,
    /// Old region: encoded outer neighbour; new cells: index in `new` * 4 + slot.
    data: u32,
}

impl<D: Dim> Delaunay<D> {
    /// Replaces the cells `old` (a region of the complex) by cells with the vertex arrays `new`,
    /// which must cover the same region: every external facet of `old` must appear in exactly
    /// one new cell with the same induced orientation, every other new facet must be shared by
    /// two new cells with opposite orientations. On success the new cell ids are returned (old
    /// ids are reused first); on mismatch nothing is changed and `None` is returned.
    pub(super) fn replace(&mut self, old: &[u32], new: &[D::Simplex]) -> Option<Vec<u32>> {
        let mut uses: Vec<FacetUse<D::Facet>> = Vec::with_capacity((old.len() + new.len()) * D::V);
        self.bump_epoch();
        let tag = self.epoch;
        for &c in old {
            self.cells[c as usize].m = tag;
        }
        for &c in old {
            for i in 0..D::V {
                let e = self.cells[c as usize].n[i];
                if self.cells[cell_of(e) as usize].m == tag {
                    continue;
                }
                let (key, sign) = facet_key::<D>(&self.cells[c as usize].v, i);
                uses.push(FacetUse { key, kind: 0, sign, data: e });
            }
        }
        for (k, s) in new.iter().enumerate() {
            for i in 0..D::V {
                let (key, sign) = facet_key::<D>(s, i);
                uses.push(FacetUse { key, kind: 1, sign, data: (k * 4 + i) as u32 });
            }
        }
        uses.sort_unstable();
        // Links: (new index * 4 + slot) -> encoded neighbour, with `NEW_FLAG` marking a new cell.
        const NEW_FLAG: u32 = 1 << 31;
        let mut link = vec![NONE; new.len() * 4];
        let mut g = 0;
        while g < uses.len() {
            let mut h = g + 1;
            while h < uses.len() && uses[h].key == uses[g].key {
                h += 1;
            }
            let group = &uses[g..h];
            match group {
                // An external facet of the old region and one new cell facet with the same sign.
                [a, b] if a.kind == 0 && b.kind == 1 && a.sign == b.sign => link[b.data as usize] = a.data,
                // An internal facet shared by two new cells with opposite signs.
                [a, b] if a.kind == 1 && b.kind == 1 && a.sign != b.sign => {
                    link[a.data as usize] = b.data | NEW_FLAG;
                    link[b.data as usize] = a.data | NEW_FLAG;
                }
                _ => return None,
            }
            g = h;
        }
        // Commit.
        let mut ids = Vec::with_capacity(new.len());
        for &c in old {
            self.release(c);
        }
        for s in new {
            ids.push(self.alloc(*s));
        }
        for (k, &c) in ids.iter().enumerate() {
            for i in 0..D::V {
                let l = link[k * 4 + i];
                if l & NEW_FLAG != 0 {
                    let d = l & !NEW_FLAG;
                    self.cells[c as usize].n[i] = enc(ids[(d / 4) as usize], (d % 4) as usize);
                } else {
                    self.cells[c as usize].n[i] = l;
                    self.cells[cell_of(l) as usize].n[(l & 3) as usize] = enc(c, i);
                }
            }
            if self.vertex_cells_valid {
                for &w in new[k].as_ref() {
                    if w != INF {
                        self.vertex_cell[w as usize] = c;
                    }
                }
            }
        }
        Some(ids)
    }

    /// Cells incident to any of the local vertices `seeds`, grown by `rings` layers of facet
    /// neighbours. The vertex map must be valid.
    pub(super) fn region_around(&mut self, seeds: &[u32], rings: usize) -> Vec<u32> {
        self.bump_epoch();
        let tag = self.epoch;
        let mut region = Vec::new();
        let mut star = Vec::new();
        for &v in seeds {
            self.star_local(v, &mut star);
            for &c in &star {
                if self.cells[c as usize].m != tag {
                    self.cells[c as usize].m = tag;
                    region.push(c);
                }
            }
        }
        for _ in 0..rings {
            let n = region.len();
            for k in 0..n {
                let c = region[k];
                for i in 0..D::V {
                    let m = cell_of(self.cells[c as usize].n[i]);
                    if self.cells[m as usize].m != tag {
                        self.cells[m as usize].m = tag;
                        region.push(m);
                    }
                }
            }
        }
        region
    }

    /// Re-tessellates the region `cells` from a fresh Delaunay tessellation of its vertices
    /// (minus the local vertices `exclude`, which leave the tessellation). Succeeds when the
    /// region's boundary facets are facets of that small tessellation; then the cells it has
    /// inside the boundary replace the region. Returns the new cell ids.
    pub(super) fn rebuild_region(&mut self, pos: &[D::Point], cells: &[u32], exclude: &[u32]) -> Option<Vec<u32>> {
        let mut vs: Vec<u32> = cells.iter().flat_map(|&c| self.cells[c as usize].v.as_ref().to_vec()).collect();
        vs.sort_unstable();
        vs.dedup();
        vs.retain(|&v| v != INF && !exclude.contains(&v));
        if vs.len() < D::V {
            return None;
        }
        let local: Vec<D::Point> = vs.iter().map(|&v| pos[v as usize]).collect();
        let options = Options { duplicates: Duplicates::Reject, frame: None, ..self.options };
        let sub = Delaunay::<D>::with_options(&local, options).ok()?;
        // The small tessellation's cells in our local ids.
        let to_ours = |s: &D::Simplex| {
            let mut g = *s;
            for k in 0..D::V {
                if g[k] != INF {
                    g[k] = vs[sub.to_user[g[k] as usize] as usize];
                }
            }
            g
        };
        // Boundary facets of the region with the orientation the region induces.
        self.bump_epoch();
        let tag = self.epoch;
        for &c in cells {
            self.cells[c as usize].m = tag;
        }
        let mut boundary: Vec<(D::Facet, i8)> = Vec::new();
        for &c in cells {
            for i in 0..D::V {
                if self.cells[cell_of(self.cells[c as usize].n[i]) as usize].m != tag {
                    boundary.push(facet_key::<D>(&self.cells[c as usize].v, i));
                }
            }
        }
        boundary.sort_unstable();
        let find = |k: &D::Facet| boundary.binary_search_by(|(b, _)| b.cmp(k)).ok();
        // Seeds: cells of the small tessellation inducing the region's orientation on a
        // boundary facet; then flood fill without crossing the boundary.
        let n_sub = sub.cells.len();
        let mine: Vec<D::Simplex> =
            sub.cells.iter().map(|c| if c.v[0] == DEAD { c.v } else { to_ours(&c.v) }).collect();
        let mut inside = vec![false; n_sub];
        let mut stack = Vec::new();
        let mut matched = 0usize;
        for c in 0..n_sub {
            if mine[c][0] == DEAD {
                continue;
            }
            for i in 0..D::V {
                let (key, sign) = facet_key::<D>(&mine[c], i);
                if let Some(b) = find(&key) {
                    if boundary[b].1 == sign {
                        matched += 1;
                        if !inside[c] {
                            inside[c] = true;
                            stack.push(c as u32);
                        }
                    }
                }
            }
        }
        if matched != boundary.len() {
            return None;
        }
        while let Some(c) = stack.pop() {
            for i in 0..D::V {
                if find(&facet_key::<D>(&mine[c as usize], i).0).is_some() {
                    continue;
                }
                let n = sub.neighbor(c, i);
                if !inside[n as usize] {
                    inside[n as usize] = true;
                    stack.push(n);
                }
            }
        }
        let fill: Vec<D::Simplex> = (0..n_sub).filter(|&c| inside[c]).map(|c| mine[c]).collect();
        // Every kept vertex of the region must still be a vertex of the fill.
        let mut kept: Vec<u32> = fill.iter().flat_map(|s| s.as_ref().to_vec()).filter(|&v| v != INF).collect();
        kept.sort_unstable();
        kept.dedup();
        if kept != vs {
            return None;
        }
        let ids = self.replace(cells, &fill)?;
        for &v in exclude {
            self.is_vtx[v as usize] = false;
            if self.vertex_cells_valid {
                self.vertex_cell[v as usize] = NONE;
            }
        }
        Some(ids)
    }

    /// Removes the caller's point `v` from the tessellation (it stays indexed but is no longer a
    /// vertex) by re-tessellating its star, growing the region if needed and rebuilding from
    /// scratch as the last resort. Returns whether that full rebuild happened. Fails, leaving
    /// the tessellation unchanged, when the remaining points could not be tessellated.
    pub fn remove_vertex(&mut self, v: u32) -> Result<bool, DelaunayError> {
        if !self.is_vertex(v) {
            return Ok(false);
        }
        let l = self.to_local[v as usize];
        self.ensure_vertex_cells();
        let pos = std::mem::take(&mut self.pos);
        let r = self.remove_local(&pos, l);
        self.pos = pos;
        r
    }

    pub(super) fn remove_local(&mut self, pos: &[D::Point], l: u32) -> Result<bool, DelaunayError> {
        let mut rebuilt = false;
        if D::N == 2 {
            let (removed, changed) = self.remove_by_flips(pos, l);
            rebuilt = !self.restore_delaunay_around(pos, &changed)?;
            if removed {
                return Ok(rebuilt);
            }
            // (A full rebuild by the restoring left the vertex map to be made again.)
            self.ensure_vertex_cells();
        }
        for rings in 0..3 {
            let region = self.region_around(&[l], rings);
            if let Some(ids) = self.rebuild_region(pos, &region, &[l]) {
                self.hint = ids.iter().copied().find(|&c| !self.is_ghost(c)).unwrap_or(ids[0]);
                return Ok(!self.restore_delaunay_around(pos, &ids)? || rebuilt);
            }
        }
        // Last resort: rebuild without the vertex. When the rest cannot be tessellated (too
        // few or degenerate points) the removal is refused and nothing changes.
        self.is_vtx[l as usize] = false;
        if let Err(e) = self.rebuild_all(pos) {
            self.is_vtx[l as usize] = true;
            return Err(e);
        }
        Ok(true)
    }

    /// Rebuilds the whole tessellation from scratch over the current vertices (at `pos`).
    pub(super) fn rebuild_all(&mut self, pos: &[D::Point]) -> Result<(), DelaunayError> {
        let vertices = |from: u32| (from..pos.len() as u32).filter(|&l| self.is_vtx[l as usize]).collect::<Vec<u32>>();
        // With a frame, its corners (local ids 0..k) go in as the fresh build's own frame,
        // first, as in a build from scratch. The build then keeps its static filters: the
        // corners among the points made their box five times as large, and a rebuild 20 %
        // slower than a scratch build of the same points. (Too few other vertices for a build
        // of their own: the corners go in as points.)
        let mut frame = self.frame_safe.map(|safe| (self.n_frame, safe));
        let mut ids = vertices(frame.map_or(0, |f| f.0));
        if frame.is_some() && ids.len() < D::V {
            (frame, ids) = (None, vertices(0));
        }
        let pts: Vec<D::Point> = ids.iter().map(|&l| pos[l as usize]).collect();
        let sub = match frame {
            Some((k, safe)) => {
                let options = Options { duplicates: self.policy, ..self.options };
                Delaunay::<D>::with_frame(&pts, options, Some((pos[..k as usize].to_vec(), safe)))?
            }
            None => {
                let options = Options { duplicates: self.policy, frame: None, ..self.options };
                Delaunay::<D>::with_options(&pts, options)?
            }
        };
        self.adopt(sub, &ids, frame.map_or(0, |f| f.0));
        Ok(())
    }

    /// Takes the cells of `sub`, a fresh build over the points of local vertices `ids` (its
    /// user indices index `ids`) after `frame` corners (local ids `0..frame` in both).
    fn adopt(&mut self, sub: Delaunay<D>, ids: &[u32], frame: u32) {
        let mut cells = sub.cells;
        for s in cells.iter_mut().map(|c| &mut c.v) {
            if s[0] == DEAD {
                continue;
            }
            for k in 0..D::V {
                if s[k] != INF && s[k] >= frame {
                    s[k] = ids[sub.to_user[s[k] as usize] as usize];
                }
            }
        }
        for &(a, b) in &sub.duplicates {
            let la = ids[a as usize];
            self.is_vtx[la as usize] = false;
            // A point on a frame corner (no caller index: `b` is NONE) is left out unlisted;
            // the frame's margin keeps points away from its corners, so it does not happen.
            if b != NONE {
                self.duplicates.push((self.to_user[la as usize], self.to_user[ids[b as usize] as usize]));
            }
        }
        cells.iter_mut().for_each(|c| c.m = 0);
        self.cells = cells;
        self.free = sub.free;
        self.epoch = 2;
        self.vertex_cells_valid = false;
        self.hint = self.any_finite_cell();
    }

    /// Rebuilds from scratch over the caller's points that are vertices, at their positions in
    /// `pts`, with a new frame fitted to them (`new_frame`, when they left the old one's safe
    /// box) or the frame kept. The local ids are those of the fresh build: nothing is mapped
    /// back (mapping every cell's vertices to the old ids took 0.12 s of a 3.4 s rebuild of 1e6
    /// points in 3D). Fails as a build does (fewer than `D::V` vertices, duplicates refused by
    /// the policy, degenerate points without a frame, too many cells), leaving `self` as it was.
    pub(super) fn rebuild_from_caller(&mut self, pts: &[D::Point], new_frame: bool) -> Result<(), DelaunayError> {
        let ids: Vec<u32> = (0..self.to_local.len() as u32).filter(|&u| self.is_vertex(u)).collect();
        let subset: Vec<D::Point> = ids.iter().map(|&u| pts[u as usize]).collect();
        let mut sub = match self.frame_safe {
            Some(safe) if !new_frame => {
                let corners = self.pos[..self.n_frame as usize].to_vec();
                Delaunay::<D>::with_frame(&subset, self.options, Some((corners, safe)))?
            }
            _ => Delaunay::<D>::with_options(&subset, self.options)?,
        };
        for u in sub.to_user.iter_mut() {
            if *u != NONE {
                *u = ids[*u as usize];
            }
        }
        let mut to_local = vec![NONE; self.to_local.len()];
        for (l, &u) in sub.to_user.iter().enumerate() {
            if u != NONE {
                to_local[u as usize] = l as u32;
            }
        }
        sub.to_local = to_local;
        let mut dups = std::mem::take(&mut self.duplicates);
        // (A point on a frame corner, `b` NONE, is left out unlisted, as in `adopt`.)
        dups.extend(sub.duplicates.iter().filter(|d| d.1 != NONE).map(|&(a, b)| (ids[a as usize], ids[b as usize])));
        sub.duplicates = dups;
        sub.counters = self.counters;
        *self = sub;
        Ok(())
    }

    /// Renumbers the caller's point indices after points were removed from the caller's set:
    /// `new_index[v]` is the new index of point `v`, or `u32::MAX` for a point that is gone
    /// (it must not be a vertex: remove it first).
    pub fn renumber(&mut self, new_index: &[u32], new_len: usize) {
        let mut to_local = vec![NONE; new_len];
        for (l, u) in self.to_user.iter_mut().enumerate() {
            if *u == NONE {
                continue;
            }
            let m = new_index[*u as usize];
            debug_assert!(m != NONE || !self.is_vtx[l], "a removed point is still a vertex");
            *u = m;
            if m != NONE {
                to_local[m as usize] = l as u32;
            }
        }
        self.to_local = to_local;
        self.duplicates.retain_mut(|(a, b)| {
            let (na, nb) = (new_index[*a as usize], new_index[*b as usize]);
            *a = na;
            *b = nb;
            na != NONE && nb != NONE
        });
    }

    /// Makes room for caller point indices up to `new_len` (not yet vertices).
    pub fn grow(&mut self, new_len: usize) {
        if new_len > self.to_local.len() {
            self.to_local.resize(new_len, NONE);
        }
    }
}
