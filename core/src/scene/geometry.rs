//! Shapes of bodies and regions, and filling them with particles.
//!
//! Bodies are filled on a cell-centred lattice: particle `i` of a box sits at
//! `min + (i + 1/2) h`, so each particle stands for one `h^D` cell and two boxes that touch give
//! particles exactly `h` apart across the contact (a wall box below `y = 0` and a fluid box
//! above it put their first rows at `-h/2` and `+h/2`).

use super::gmsh::MshRegion;
use super::spec::Shape;
use crate::math::{Dim, Vector};

/// A shape ready for inside tests, in `D` dimensions.
#[derive(Debug, Clone)]
pub enum Geometry {
    /// Box between two corners.
    Box {
        /// Lower corner.
        min: Vec<f64>,
        /// Upper corner.
        max: Vec<f64>,
    },
    /// Ball.
    Ball {
        /// Centre.
        center: Vec<f64>,
        /// Radius.
        radius: f64,
    },
    /// Polygon (2D).
    Polygon(Vec<[f64; 2]>),
    /// Region from a mesh file.
    Mesh(MshRegion),
}

impl Geometry {
    /// The geometry of the shape keys (exactly one must be set; checked by the loader).
    pub fn from_shape(shape: &Shape, base: &std::path::Path) -> Result<Option<Self>, String> {
        if let Some(b) = &shape.box_ {
            return Ok(Some(Geometry::Box { min: b.min.clone(), max: b.max.clone() }));
        }
        if let Some(b) = &shape.ball {
            return Ok(Some(Geometry::Ball { center: b.center.clone(), radius: b.radius }));
        }
        if let Some(p) = &shape.polygon {
            return Ok(Some(Geometry::Polygon(p.points.clone())));
        }
        if let Some(m) = &shape.mesh {
            let path = base.join(&m.file);
            let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            let region = MshRegion::parse(&text, m.physical).map_err(|e| format!("{}: {e}", path.display()))?;
            return Ok(Some(Geometry::Mesh(region)));
        }
        Ok(None)
    }

    /// Bounding box.
    pub fn bounds(&self, dim: usize) -> (Vec<f64>, Vec<f64>) {
        match self {
            Geometry::Box { min, max } => (min.clone(), max.clone()),
            Geometry::Ball { center, radius } => {
                (center.iter().map(|c| c - radius).collect(), center.iter().map(|c| c + radius).collect())
            }
            Geometry::Polygon(p) => {
                let mut lo = vec![f64::INFINITY; 2];
                let mut hi = vec![f64::NEG_INFINITY; 2];
                for q in p {
                    for k in 0..2 {
                        lo[k] = lo[k].min(q[k]);
                        hi[k] = hi[k].max(q[k]);
                    }
                }
                (lo, hi)
            }
            Geometry::Mesh(m) => m.bounds(dim),
        }
    }

    /// Whether the point with coordinates `c` is inside (boundary included for boxes and balls).
    pub fn contains(&self, c: &[f64]) -> bool {
        match self {
            Geometry::Box { min, max } => c.iter().enumerate().all(|(k, &x)| x >= min[k] && x <= max[k]),
            Geometry::Ball { center, radius } => {
                c.iter().zip(center).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() <= radius * radius
            }
            Geometry::Polygon(p) => point_in_polygon(p, c[0], c[1]),
            Geometry::Mesh(m) => m.contains(c),
        }
    }
}

/// Even-odd test (ray towards +x).
pub fn point_in_polygon(p: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut inside = false;
    let n = p.len();
    for i in 0..n {
        let (a, b) = (p[i], p[(i + 1) % n]);
        if (a[1] > y) != (b[1] > y) {
            let t = (y - a[1]) / (b[1] - a[1]);
            if x < a[0] + t * (b[0] - a[0]) {
                inside = !inside;
            }
        }
    }
    inside
}

/// Cell-centred lattice points of spacing `h` inside `g`.
pub fn fill<D: Dim>(g: &Geometry, h: f64) -> Vec<D::Point> {
    let (lo, hi) = g.bounds(D::N);
    let counts: Vec<usize> = (0..D::N).map(|k| ((hi[k] - lo[k]) / h + 1e-9).floor().max(0.0) as usize).collect();
    let total: usize = counts.iter().product();
    let mut out = Vec::with_capacity(if matches!(g, Geometry::Box { .. }) { total } else { total / 2 });
    let mut idx = vec![0usize; D::N];
    if total == 0 {
        return out;
    }
    // A box edge on the global grid (a multiple of h) puts its points at (n + 1/2) h with n an
    // integer: one rounding, so bodies that meet share bit-identical lattice lines. Computed as
    // lo + (i + 1/2) h, lattices of a fluid and a wall differed in the last bit, and in 3D the
    // exact Delaunay then made flat tetrahedra of nearly coplanar cube faces.
    let origin: Vec<Option<f64>> = (0..D::N)
        .map(|k| {
            let g = lo[k] / h;
            ((g - g.round()).abs() < 1e-9).then(|| g.round())
        })
        .collect();
    loop {
        let mut p = D::Point::zero();
        for k in 0..D::N {
            p[k] = match origin[k] {
                Some(n) => (n + idx[k] as f64 + 0.5) * h,
                None => lo[k] + (idx[k] as f64 + 0.5) * h,
            };
        }
        if g.contains(p.coords()) {
            out.push(p);
        }
        // Next index, x fastest.
        let mut k = 0;
        loop {
            idx[k] += 1;
            if idx[k] < counts[k] {
                break;
            }
            idx[k] = 0;
            k += 1;
            if k == D::N {
                return out;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{D2, D3};

    #[test]
    fn boxes_polygons_and_balls_are_filled_on_the_cell_centred_lattice() {
        let b = Geometry::Box { min: vec![0.0, 0.0], max: vec![0.146, 0.292] };
        let h = 0.146 / 20.0;
        let p = fill::<D2>(&b, h);
        assert_eq!(p.len(), 20 * 40);
        assert!((p[0].x - h / 2.0).abs() < 1e-15 && (p[0].y - h / 2.0).abs() < 1e-15);
        let tri = Geometry::Polygon(vec![[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        let n = fill::<D2>(&tri, 0.01).len();
        assert!((n as f64 - 5000.0).abs() < 120.0, "{n}");
        let ball = Geometry::Ball { center: vec![0.0, 0.0, 0.0], radius: 1.0 };
        let n3 = fill::<D3>(&ball, 0.1).len() as f64;
        let expect = 4.0 / 3.0 * std::f64::consts::PI / 1e-3;
        assert!((n3 - expect).abs() / expect < 0.02, "{n3} vs {expect}");
        assert!(fill::<D2>(&Geometry::Box { min: vec![0.0, 0.0], max: vec![0.5, 0.001] }, 0.01).is_empty());
    }

    #[test]
    fn boxes_that_meet_share_bit_identical_lattice_lines() {
        // A wall box below and beside a fluid box: every coordinate of one lattice is, to the
        // bit, a coordinate of the other (with lo + (i + 1/2) h they differed in the last bit,
        // which made flat tetrahedra of the cubic lattice in 3D).
        let h = 0.02;
        let fluid = fill::<D3>(&Geometry::Box { min: vec![0.0, 0.0, 0.0], max: vec![0.1, 0.1, 0.06] }, h);
        let wall = fill::<D3>(&Geometry::Box { min: vec![-0.04, -0.04, -0.04], max: vec![0.14, 0.14, 0.0] }, h);
        let lines = |pts: &[nalgebra::Vector3<f64>], k: usize| {
            let mut v: Vec<u64> = pts.iter().map(|p| p[k].to_bits()).collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        for k in 0..2 {
            let (f, w) = (lines(&fluid, k), lines(&wall, k));
            assert!(f.iter().all(|x| w.contains(x)), "axis {k}: {f:?} not in {w:?}");
        }
    }
}
