//! Exact certification of a tessellation, for tests and for callers that want proof.

use super::{DEAD, Delaunay, INF, NONE, cell_of, orient_cell, slot_of, topology::facet_key};
use crate::math::{Dim, VertexArray};

impl<D: Dim> Delaunay<D> {
    /// Checks the whole structure exactly against the caller's positions `pts`: internal
    /// positions equal `pts`, neighbour links are symmetric and share their facet with opposite
    /// induced orientations, every finite simplex is positive, every facet is locally Delaunay
    /// (for a valid complex, the global empty-sphere property), and every point is a vertex
    /// unless it is a listed duplicate or was removed.
    pub fn validate(&self, pts: &[D::Point]) -> Result<(), String> {
        for (l, &u) in self.to_user.iter().enumerate() {
            if u != NONE && self.is_vtx[l] && self.pos[l] != pts[u as usize] {
                return Err(format!("point {u}: tessellated at {:?}, given {:?}", self.pos[l], pts[u as usize]));
            }
        }
        let pos = &self.pos;
        let mut live = 0usize;
        let mut seen = vec![false; pos.len()];
        for c in 0..self.cells.len() as u32 {
            let s = &self.cells[c as usize].v;
            if s[0] == DEAD {
                continue;
            }
            live += 1;
            for &w in s.as_ref() {
                if w != INF {
                    if !self.is_vtx[w as usize] {
                        return Err(format!("cell {c} uses local vertex {w}, which is not a vertex"));
                    }
                    seen[w as usize] = true;
                }
            }
            for i in 0..D::V {
                let e = self.cells[c as usize].n[i];
                let (n, j) = (cell_of(e), slot_of(e));
                if !self.is_alive(n) {
                    return Err(format!("cell {c} slot {i}: neighbour {n} is not alive"));
                }
                let back = self.cells[n as usize].n[j];
                if cell_of(back) != c || slot_of(back) != i {
                    return Err(format!("cell {c} slot {i}: neighbour {n} does not link back"));
                }
                let (ka, sa) = facet_key::<D>(s, i);
                let (kb, sb) = facet_key::<D>(&self.cells[n as usize].v, j);
                if ka != kb || sa == sb {
                    return Err(format!("cells {c} and {n}: shared facet mismatch ({ka:?} {sa} / {kb:?} {sb})"));
                }
                if self.facet_violates(pos, c, i) {
                    return Err(format!("facet {i} of cell {c} {:?} is not locally Delaunay", self.cell(c)));
                }
            }
            if !s.contains(INF) && orient_cell::<D>(pos, s) <= 0.0 {
                return Err(format!("cell {c} {:?} is not positively oriented", self.cell(c)));
            }
        }
        if live == 0 {
            return Err("no live cells".into());
        }
        if let Some(l) = (0..pos.len()).find(|&l| self.is_vtx[l] && !seen[l]) {
            return Err(format!("point {} is marked a vertex but no cell uses it", self.to_user[l]));
        }
        // The vertex -> cell map, when it claims to be valid, names a live cell of each vertex
        // (stars, removals and the repair's pull-back start from it).
        if self.vertex_cells_valid {
            for l in (0..pos.len()).filter(|&l| self.is_vtx[l]) {
                let c = self.vertex_cell.get(l).copied().unwrap_or(NONE);
                if c == NONE || !self.is_alive(c) || !self.cells[c as usize].v.contains(l as u32) {
                    return Err(format!(
                        "point {}: the vertex map names cell {c}, not one of its own",
                        self.to_user[l]
                    ));
                }
            }
        }
        for &(a, b) in &self.duplicates {
            if self.is_vertex(a) || pts[a as usize] != pts[b as usize] {
                return Err(format!("duplicate record ({a}, {b}) is inconsistent"));
            }
        }
        Ok(())
    }

    /// Brute-force empty-circumsphere check of every finite simplex against every vertex
    /// (quadratic: for tests on small sets).
    pub fn check_empty_spheres(&self) -> Result<(), String> {
        let pos = &self.pos;
        let vs: Vec<u32> = (0..pos.len() as u32).filter(|&l| self.is_vtx[l as usize]).collect();
        for c in 0..self.cells.len() as u32 {
            if !self.is_alive(c) || self.is_ghost(c) {
                continue;
            }
            let s = &self.cells[c as usize].v;
            let r: Vec<&D::Point> = s.as_ref().iter().map(|&v| &pos[v as usize]).collect();
            for &v in &vs {
                if !s.contains(v) && D::insphere(&r, &pos[v as usize]) > 0.0 {
                    return Err(format!(
                        "point {} lies inside the circumsphere of cell {c} {:?}",
                        self.to_user[v as usize],
                        self.cell(c)
                    ));
                }
            }
        }
        Ok(())
    }

    /// Sum of the measures of the finite simplices of the caller's points (the convex hull's
    /// area or volume when there is no frame).
    pub fn hull_measure(&self) -> f64 {
        let pos = &self.pos;
        (0..self.cells.len() as u32)
            .filter(|&c| self.is_finite_cell(c))
            .map(|c| {
                let r: Vec<&D::Point> = self.cells[c as usize].v.as_ref().iter().map(|&v| &pos[v as usize]).collect();
                D::signed_measure(&r)
            })
            .sum()
    }
}

impl<D: Dim> Delaunay<D> {
    /// Global check that every hull facet has every vertex on its inner side (quadratic).
    #[doc(hidden)]
    pub fn debug_hull_convex(&self, pos: &[D::Point]) -> Option<String> {
        for c in 0..self.cells.len() as u32 {
            if !self.is_alive(c) || !self.is_ghost(c) {
                continue;
            }
            let s = self.cells[c as usize].v;
            let k = s.position(INF).unwrap();
            for l in 0..pos.len() {
                if self.is_vtx[l] && !s.contains(l as u32) && super::orient_replace::<D>(pos, &s, k, &pos[l]) > 0.0 {
                    return Some(format!("ghost {c} {s:?} has vertex {l} outside"));
                }
            }
        }
        None
    }
}
