//! Reading regions from gmsh `.msh` files (format 4.x, ASCII): nodes, entities with their
//! physical groups, and line, triangle and tetrahedron elements.
//!
//! A 2D region is the union of its triangles, or, with only boundary lines, the inside of the
//! closed curves (even-odd rule). A 3D region is the union of its tetrahedra, or the inside of a
//! closed triangulated surface (generalised winding number).

use std::collections::HashMap;

/// A region read from a mesh file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MshRegion {
    /// Node coordinates (x, y, z).
    pub nodes: Vec<[f64; 3]>,
    /// Boundary segments (node indices).
    pub lines: Vec<[usize; 2]>,
    /// Triangles.
    pub triangles: Vec<[usize; 3]>,
    /// Tetrahedra.
    pub tetrahedra: Vec<[usize; 4]>,
}

fn next_line<'a>(it: &mut impl Iterator<Item = (usize, &'a str)>, what: &str) -> Result<(usize, &'a str), String> {
    it.next().ok_or_else(|| format!("unexpected end of file while reading {what}"))
}

fn nums<T: std::str::FromStr>(line: &str, lineno: usize) -> Result<Vec<T>, String> {
    line.split_whitespace()
        .map(|t| t.parse::<T>().map_err(|_| format!("line {}: `{t}` is not a number", lineno + 1)))
        .collect()
}

impl MshRegion {
    /// Parses a `.msh` file; `physical` keeps only elements of entities in that physical group.
    pub fn parse(text: &str, physical: Option<i32>) -> Result<Self, String> {
        let mut it = text.lines().enumerate();
        let mut version_ok = false;
        let mut entity_phys: HashMap<(usize, i32), Vec<i32>> = HashMap::new();
        let mut node_index: HashMap<usize, usize> = HashMap::new();
        let mut region = MshRegion::default();
        while let Some((no, line)) = it.next() {
            match line.trim() {
                "$MeshFormat" => {
                    let (n2, l) = next_line(&mut it, "the mesh format")?;
                    let v: f64 = l
                        .split_whitespace()
                        .next()
                        .and_then(|s| s.parse().ok())
                        .ok_or(format!("line {}: no version", n2 + 1))?;
                    if !(4.0..5.0).contains(&v) {
                        return Err(format!(
                            "line {}: format version {v} is not 4.x (export with `-format msh4`)",
                            n2 + 1
                        ));
                    }
                    if l.split_whitespace().nth(1) != Some("0") {
                        return Err(format!("line {}: binary .msh files are not supported; export ASCII", n2 + 1));
                    }
                    version_ok = true;
                }
                "$Entities" => {
                    let (n2, l) = next_line(&mut it, "entities")?;
                    let counts: Vec<usize> = nums(l, n2)?;
                    if counts.len() < 4 {
                        return Err(format!("line {}: expected four entity counts", n2 + 1));
                    }
                    for (dim, &count) in counts.iter().take(4).enumerate() {
                        for _ in 0..count {
                            let (n3, l) = next_line(&mut it, "an entity")?;
                            let v: Vec<f64> = nums(l, n3)?;
                            let tag = v[0] as i32;
                            // Points: tag x y z nphys phys...; others: tag 6 bbox values nphys phys...
                            let at = if dim == 0 { 4 } else { 7 };
                            let np = *v.get(at).ok_or(format!("line {}: short entity record", n3 + 1))? as usize;
                            let phys =
                                v.get(at + 1..at + 1 + np).ok_or(format!("line {}: short entity record", n3 + 1))?;
                            entity_phys.insert((dim, tag), phys.iter().map(|&p| p as i32).collect());
                        }
                    }
                }
                "$Nodes" => {
                    let (n2, l) = next_line(&mut it, "nodes")?;
                    let h: Vec<usize> = nums(l, n2)?;
                    let blocks = h[0];
                    for _ in 0..blocks {
                        let (n3, l) = next_line(&mut it, "a node block")?;
                        let b: Vec<i64> = nums(l, n3)?;
                        let count = b[3] as usize;
                        if b[2] != 0 {
                            return Err(format!("line {}: parametric nodes are not supported", n3 + 1));
                        }
                        let mut tags = Vec::with_capacity(count);
                        for _ in 0..count {
                            let (n4, l) = next_line(&mut it, "a node tag")?;
                            tags.push(nums::<usize>(l, n4)?[0]);
                        }
                        for t in tags {
                            let (n4, l) = next_line(&mut it, "node coordinates")?;
                            let c: Vec<f64> = nums(l, n4)?;
                            node_index.insert(t, region.nodes.len());
                            region.nodes.push([c[0], c[1], *c.get(2).unwrap_or(&0.0)]);
                        }
                    }
                }
                "$Elements" => {
                    let (n2, l) = next_line(&mut it, "elements")?;
                    let h: Vec<usize> = nums(l, n2)?;
                    for _ in 0..h[0] {
                        let (n3, l) = next_line(&mut it, "an element block")?;
                        let b: Vec<i64> = nums(l, n3)?;
                        let (dim, tag, kind, count) = (b[0] as usize, b[1] as i32, b[2], b[3] as usize);
                        let keep =
                            physical.is_none_or(|p| entity_phys.get(&(dim, tag)).is_some_and(|v| v.contains(&p)));
                        for _ in 0..count {
                            let (n4, l) = next_line(&mut it, "an element")?;
                            if !keep {
                                continue;
                            }
                            let v: Vec<usize> = nums(l, n4)?;
                            let node = |k: usize| -> Result<usize, String> {
                                let t = *v.get(k + 1).ok_or(format!("line {}: short element", n4 + 1))?;
                                node_index.get(&t).copied().ok_or(format!("line {}: unknown node {t}", n4 + 1))
                            };
                            match kind {
                                1 => region.lines.push([node(0)?, node(1)?]),
                                2 => region.triangles.push([node(0)?, node(1)?, node(2)?]),
                                4 => region.tetrahedra.push([node(0)?, node(1)?, node(2)?, node(3)?]),
                                _ => {}
                            }
                        }
                    }
                }
                _ => {
                    let _ = no;
                }
            }
        }
        if !version_ok {
            return Err("no $MeshFormat section: not a gmsh .msh file".into());
        }
        if region.lines.is_empty() && region.triangles.is_empty() && region.tetrahedra.is_empty() {
            return Err("no line, triangle or tetrahedron elements (after the physical-group filter)".into());
        }
        Ok(region)
    }

    /// Bounding box of the nodes used by elements.
    pub fn bounds(&self, dim: usize) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![f64::INFINITY; dim];
        let mut hi = vec![f64::NEG_INFINITY; dim];
        for n in &self.nodes {
            for k in 0..dim {
                lo[k] = lo[k].min(n[k]);
                hi[k] = hi[k].max(n[k]);
            }
        }
        (lo, hi)
    }

    /// Whether a point is inside the region.
    pub fn contains(&self, c: &[f64]) -> bool {
        let p = [c[0], c[1], *c.get(2).unwrap_or(&0.0)];
        let n = &self.nodes;
        if c.len() == 2 {
            if !self.triangles.is_empty() {
                return self.triangles.iter().any(|t| {
                    let (a, b, d) = (n[t[0]], n[t[1]], n[t[2]]);
                    let s = |u: [f64; 3], v: [f64; 3]| (v[0] - u[0]) * (p[1] - u[1]) - (v[1] - u[1]) * (p[0] - u[0]);
                    let (s1, s2, s3) = (s(a, b), s(b, d), s(d, a));
                    (s1 >= 0.0 && s2 >= 0.0 && s3 >= 0.0) || (s1 <= 0.0 && s2 <= 0.0 && s3 <= 0.0)
                });
            }
            let mut inside = false;
            for l in &self.lines {
                let (a, b) = (n[l[0]], n[l[1]]);
                if (a[1] > p[1]) != (b[1] > p[1]) {
                    let t = (p[1] - a[1]) / (b[1] - a[1]);
                    if p[0] < a[0] + t * (b[0] - a[0]) {
                        inside = !inside;
                    }
                }
            }
            return inside;
        }
        if !self.tetrahedra.is_empty() {
            return self.tetrahedra.iter().any(|t| {
                let v: Vec<[f64; 3]> = t.iter().map(|&i| n[i]).collect();
                let o = |a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]| {
                    let (u, w, x) = (
                        [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                        [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
                        [d[0] - a[0], d[1] - a[1], d[2] - a[2]],
                    );
                    u[0] * (w[1] * x[2] - w[2] * x[1]) - u[1] * (w[0] * x[2] - w[2] * x[0])
                        + u[2] * (w[0] * x[1] - w[1] * x[0])
                };
                let full = o(v[0], v[1], v[2], v[3]);
                let parts =
                    [o(p, v[1], v[2], v[3]), o(v[0], p, v[2], v[3]), o(v[0], v[1], p, v[3]), o(v[0], v[1], v[2], p)];
                parts.iter().all(|&s| s * full >= 0.0)
            });
        }
        // Generalised winding number of the closed surface: 1 inside, 0 outside.
        let mut omega = 0.0;
        for t in &self.triangles {
            let a = [n[t[0]][0] - p[0], n[t[0]][1] - p[1], n[t[0]][2] - p[2]];
            let b = [n[t[1]][0] - p[0], n[t[1]][1] - p[1], n[t[1]][2] - p[2]];
            let c = [n[t[2]][0] - p[0], n[t[2]][1] - p[1], n[t[2]][2] - p[2]];
            let len = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
            let det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]);
            let (la, lb, lc) = (len(a), len(b), len(c));
            let den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
            omega += 2.0 * det.atan2(den);
        }
        (omega / (4.0 * std::f64::consts::PI)).abs() > 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit square as gmsh writes it: four boundary lines in physical group 7.
    pub(crate) const SQUARE: &str = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n0 1 0 0\n1 0 0 0 1 1 0 1 7 0\n$EndEntities\n$Nodes\n1 4 1 4\n1 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n$EndNodes\n$Elements\n1 4 1 4\n1 1 1 4\n1 1 2\n2 2 3\n3 3 4\n4 4 1\n$EndElements\n";

    #[test]
    fn a_square_from_boundary_lines() {
        let r = MshRegion::parse(SQUARE, None).unwrap();
        assert_eq!(r.lines.len(), 4);
        assert!(r.contains(&[0.5, 0.5]) && !r.contains(&[1.5, 0.5]));
        assert!(MshRegion::parse(SQUARE, Some(7)).is_ok());
        assert!(MshRegion::parse(SQUARE, Some(8)).unwrap_err().contains("no line"));
        assert!(MshRegion::parse("garbage", None).unwrap_err().contains("$MeshFormat"));
        let v2 = SQUARE.replace("4.1 0 8", "2.2 0 8");
        assert!(MshRegion::parse(&v2, None).unwrap_err().contains("not 4.x"));
    }

    #[test]
    fn a_closed_surface_bounds_a_volume() {
        // Unit tetrahedron surface (outward orientation does not matter for the test).
        let r = MshRegion {
            nodes: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            ..Default::default()
        };
        assert!(r.contains(&[0.1, 0.1, 0.1]));
        assert!(!r.contains(&[0.6, 0.6, 0.6]));
    }
}
