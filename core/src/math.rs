//! Dimension abstraction: one source for 2D and 3D.
//!
//! Everything geometric in pfem is generic over a sealed [`Dim`] (`D2` or `D3`). The trait carries
//! the point type (a nalgebra vector), the vertex arrays of simplices and facets, and the handful
//! of geometric kernels that differ between dimensions: exact orientation and in-sphere tests
//! (Shewchuk's adaptive predicates via the `robust` crate), measures, circumradii and the Hilbert
//! key used for spatial sorting. Generic code loops over `0..D::V`; after monomorphisation these
//! are constant-trip loops over fixed-size arrays.
//!
//! Orientation convention: a simplex is *positive* when `det[x1-x0, x2-x0(, x3-x0)] > 0`
//! (counter-clockwise triangles, right-handed tetrahedra). [`Dim::insphere`] is positive when the
//! query point lies strictly inside the circumsphere of a positive simplex.

use nalgebra::{Vector2, Vector3};
use std::fmt::Debug;
use std::hash::Hash;
use std::ops::{Add, AddAssign, Index, IndexMut, Mul, Sub, SubAssign};

mod sealed {
    pub trait Sealed {}
    impl Sealed for super::D2 {}
    impl Sealed for super::D3 {}
}

/// A fixed-size array of vertex ids (a simplex or a facet).
pub trait VertexArray:
    Copy
    + Clone
    + serde::Serialize
    + serde::de::DeserializeOwned
    + Debug
    + Default
    + PartialEq
    + Eq
    + Hash
    + Ord
    + Send
    + Sync
    + AsRef<[u32]>
    + AsMut<[u32]>
    + Index<usize, Output = u32>
    + IndexMut<usize>
    + 'static
{
    /// Number of entries.
    const LEN: usize;
    /// Whether `v` is one of the entries.
    #[inline]
    fn contains(&self, v: u32) -> bool {
        self.as_ref().contains(&v)
    }
    /// Position of `v`, if present.
    #[inline]
    fn position(&self, v: u32) -> Option<usize> {
        self.as_ref().iter().position(|&x| x == v)
    }
}

macro_rules! vertex_array {
    ($($n:literal),*) => {$(
        impl VertexArray for [u32; $n] {
            const LEN: usize = $n;
        }
    )*};
}
vertex_array!(2, 3, 4);

/// Point (and vector) operations that generic code needs beyond the operators.
pub trait Vector:
    Copy
    + Clone
    + serde::Serialize
    + serde::de::DeserializeOwned
    + Debug
    + Default
    + PartialEq
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<f64, Output = Self>
    + AddAssign
    + SubAssign
    + Index<usize, Output = f64>
    + IndexMut<usize>
    + 'static
{
    /// The zero vector.
    fn zero() -> Self;
    /// Euclidean dot product.
    fn dot_with(&self, other: &Self) -> f64;
    /// Squared Euclidean norm.
    #[inline]
    fn norm_sq(&self) -> f64 {
        self.dot_with(self)
    }
    /// Euclidean norm.
    #[inline]
    fn length(&self) -> f64 {
        self.norm_sq().sqrt()
    }
    /// Whether every coordinate is finite.
    fn is_finite(&self) -> bool;
    /// Coordinates as a slice.
    fn coords(&self) -> &[f64];
}

impl Vector for Vector2<f64> {
    #[inline]
    fn zero() -> Self {
        Vector2::zeros()
    }
    #[inline]
    fn dot_with(&self, o: &Self) -> f64 {
        self.x * o.x + self.y * o.y
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
    #[inline]
    fn coords(&self) -> &[f64] {
        self.as_slice()
    }
}

impl Vector for Vector3<f64> {
    #[inline]
    fn zero() -> Self {
        Vector3::zeros()
    }
    #[inline]
    fn dot_with(&self, o: &Self) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
    #[inline]
    fn coords(&self) -> &[f64] {
        self.as_slice()
    }
}

/// The spatial dimension of a scene: [`D2`] or [`D3`].
pub trait Dim: sealed::Sealed + Copy + Clone + Debug + Default + Send + Sync + 'static {
    /// Spatial dimension.
    const N: usize;
    /// Vertices per simplex (`N + 1`).
    const V: usize = Self::N + 1;
    /// `"2D"` or `"3D"`, for messages.
    const NAME: &'static str;
    /// A point or vector.
    type Point: Vector + crate::particles::AttrValue;
    /// Vertex ids of a simplex (`[u32; N + 1]`).
    type Simplex: VertexArray;
    /// Vertex ids of a facet (`[u32; N]`).
    type Facet: VertexArray;

    /// Builds a point from its coordinates (`c.len() == N`).
    fn point(c: &[f64]) -> Self::Point;

    /// Exact sign of the orientation of the `V` points `p` (positive, negative or zero); the
    /// magnitude is a multiple of the simplex measure and not meaningful when tiny.
    fn orient(p: &[&Self::Point]) -> f64;

    /// Exact in-sphere test: positive when `q` lies strictly inside the circumsphere of the
    /// positive simplex `p`, zero when on it.
    fn insphere(p: &[&Self::Point], q: &Self::Point) -> f64;

    /// The orientation determinant in plain floating point (the sign of [`Dim::orient`] when
    /// its magnitude exceeds [`StaticBounds::orient`] for a box holding the points).
    fn orient_float(p: &[&Self::Point]) -> f64;

    /// Whether the walk computes [`Dim::facet_orients_float`] before deciding a cell's facets:
    /// where it is cheaper than the one-facet tests it runs ahead of (measured: in 2D, and in 3D
    /// with the AVX2 lanes; four scalar 3D orientations cost more than the branches they save).
    const FACETS_AT_ONCE: bool;

    /// [`Dim::orient_float`] of the simplex `p` with each vertex in turn replaced by `q` (entry
    /// `i` for vertex `i`; entries past `N` unused): the signs of a walk's tests across all the
    /// facets at once, each the exact sign when its magnitude exceeds [`StaticBounds::orient`]
    /// (its value may round otherwise than [`Dim::orient_float`]'s, each within that bound of
    /// the exact one).
    #[inline(always)]
    fn facet_orients_float(p: &[&Self::Point], q: &Self::Point) -> [f64; 4] {
        facet_orients_by_slot::<Self>(p, q)
    }

    /// The in-sphere determinant in plain floating point, positive inside (the sign of
    /// [`Dim::insphere`] when its magnitude exceeds [`StaticBounds::insphere`]).
    fn insphere_float(p: &[&Self::Point], q: &Self::Point) -> f64;

    /// Rounding-error bounds of [`Dim::orient_float`] and [`Dim::insphere_float`] for points in
    /// a box of extents `ext` (disabled when the extents are not within `1e-50..1e50`).
    fn static_bounds(ext: &Self::Point) -> StaticBounds;

    /// The Delaunay conflict test of the tessellations: is `q` inside the circumsphere of the
    /// positive simplex `p`? A point exactly on the sphere is decided by a symbolic
    /// perturbation in 3D (below), and counts as outside in 2D.
    fn conflicts_with(p: &[&Self::Point], q: &Self::Point) -> bool;

    /// Cofactors of the lifted in-sphere determinant of a positive simplex relative to its first
    /// vertex, and a bound `pmax` on their permanents: with `z = q - p[0]`,
    /// `Q(q) = k . (z, |z|^2)` is negative exactly when `q` is inside the circumsphere.
    /// Computed once per simplex, each in-sphere test becomes a short dot product
    /// ([`sphere_test`]); `pmax` scales its rounding-error bound.
    fn sphere_cofactors(p: &[&Self::Point]) -> ([f64; 4], f64);

    /// Exact test for a point `q` lying in the affine hull of the facet `f` (`N` points): is it
    /// strictly inside the facet's circumsphere within that hull? (2D: strictly between the two
    /// endpoints; 3D: strictly inside the circumcircle of the triangle.)
    fn inside_facet_circle(f: &[&Self::Point], q: &Self::Point) -> bool;

    /// Whether the `k <= N` points are affinely independent (exact).
    fn affinely_independent(p: &[&Self::Point]) -> bool;

    /// Signed measure (area or volume) of the simplex, positive for positive simplices.
    fn signed_measure(p: &[&Self::Point]) -> f64;

    /// Measure (length or area) of a facet given by `N` points.
    fn facet_measure(f: &[&Self::Point]) -> f64;

    /// Circumcentre of a simplex (non-degenerate input).
    fn circumcenter(p: &[&Self::Point]) -> Self::Point;

    /// Hilbert curve key of a point normalised to `[0, 1]^N`, of at most 32 bits (the insertion
    /// order packs it with a point index into one word).
    fn hilbert_key(unit: &Self::Point) -> u64;

    /// Gradients of the linear shape functions of a simplex, one per vertex, and its signed measure.
    fn shape_gradients(p: &[&Self::Point], grads: &mut [Self::Point]) -> f64;
}

/// The plane.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct D2;
/// Space.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct D3;

#[inline(always)]
fn c2(p: &Vector2<f64>) -> robust::Coord<f64> {
    robust::Coord { x: p.x, y: p.y }
}
#[inline(always)]
fn c3(p: &Vector3<f64>) -> robust::Coord3D<f64> {
    robust::Coord3D { x: p.x, y: p.y, z: p.z }
}

// Shewchuk's adaptive predicates (`robust`) where they are exact, big integers elsewhere (see
// `exact::adaptive_is_exact`: at scales beyond about 1e-42..1e42 `robust` under- or
// overflows, and a lattice scaled by 1e-300 was "collinear", one jittered by 1e150 had
// inverted tetrahedra).

/// Orientation of the triangle abc, positive counter-clockwise (a value of that sign). Out of
/// line: the callers' filters decide nearly every test, and inlined it made the 2D walk's loop
/// larger (3.5 % more instructions in a 2D build).
#[inline(never)]
fn adaptive_orient2(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> f64 {
    if crate::exact::adaptive_is_exact(&[a.x, a.y, b.x, b.y, c.x, c.y]) {
        robust::orient2d(c2(a), c2(b), c2(c))
    } else {
        crate::exact::big::orient2(a, b, c)
    }
}

/// In-circle determinant, positive when `d` is inside the circle of the counter-clockwise abc.
fn adaptive_incircle(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>, d: &Vector2<f64>) -> f64 {
    if crate::exact::adaptive_is_exact(&[a.x, a.y, b.x, b.y, c.x, c.y, d.x, d.y]) {
        robust::incircle(c2(a), c2(b), c2(c), c2(d))
    } else {
        crate::exact::big::incircle(a, b, c, d)
    }
}

/// Our orientation (positive right-handed); Shewchuk's orient3d is positive for left-handed
/// tetrahedra, so negated.
fn adaptive_orient3(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
    if crate::exact::adaptive_is_exact(&[a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z, d.x, d.y, d.z]) {
        -robust::orient3d(c3(a), c3(b), c3(c), c3(d))
    } else {
        crate::exact::big::orient3(a, b, c, d)
    }
}

/// In-sphere determinant, positive when `e` is inside the sphere of the positive (our
/// orientation) tetrahedron abcd; Shewchuk's insphere expects his positive orientation, our
/// negative one: negated.
fn adaptive_insphere(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>, e: &Vector3<f64>) -> f64 {
    let coords = [a.x, a.y, a.z, b.x, b.y, b.z, c.x, c.y, c.z, d.x, d.y, d.z, e.x, e.y, e.z];
    if crate::exact::adaptive_is_exact(&coords) {
        -robust::insphere(c3(a), c3(b), c3(c), c3(d), c3(e))
    } else {
        crate::exact::big::insphere(a, b, c, d, e)
    }
}

impl Dim for D2 {
    const N: usize = 2;
    const NAME: &'static str = "2D";
    const FACETS_AT_ONCE: bool = true;
    type Point = Vector2<f64>;
    type Simplex = [u32; 3];
    type Facet = [u32; 2];

    #[inline]
    fn point(c: &[f64]) -> Self::Point {
        Vector2::new(c[0], c[1])
    }

    #[inline]
    fn sphere_cofactors(p: &[&Self::Point]) -> ([f64; 4], f64) {
        let (u, v) = (p[1] - p[0], p[2] - p[0]);
        let (lu, lv) = (u.norm_squared(), v.norm_squared());
        let k = [u.y * lv - lu * v.y, lu * v.x - u.x * lv, u.x * v.y - u.y * v.x, 0.0];
        let perm = [
            (u.y * lv).abs() + (lu * v.y).abs(),
            (u.x * lv).abs() + (lu * v.x).abs(),
            (u.x * v.y).abs() + (u.y * v.x).abs(),
        ];
        (k, perm[0].max(perm[1]).max(perm[2]))
    }

    #[inline(always)]
    fn orient(p: &[&Self::Point]) -> f64 {
        let r = filters::orient2(p[0], p[1], p[2]);
        if r != 0.0 {
            return r;
        }
        adaptive_orient2(p[0], p[1], p[2])
    }

    #[inline(always)]
    fn orient_float(p: &[&Self::Point]) -> f64 {
        let (u, v) = (p[0] - p[2], p[1] - p[2]);
        u.x * v.y - u.y * v.x
    }

    #[inline(always)]
    fn insphere_float(p: &[&Self::Point], q: &Self::Point) -> f64 {
        filters::incircle_det(&(p[0] - q), &(p[1] - q), &(p[2] - q))
    }

    fn static_bounds(ext: &Self::Point) -> StaticBounds {
        let (x, y) = (ext.x, ext.y);
        // robust's orient2d bound is 3.3e-16 (|u.x v.y| + |u.y v.x|) <= 6.7e-16 x y.
        StaticBounds::checked(ext.min(), ext.max(), 1e-15 * x * y, 2e-14 * (x * x + y * y) * x * y)
    }

    #[inline(always)]
    fn insphere(p: &[&Self::Point], q: &Self::Point) -> f64 {
        let r = filters::incircle(p[0], p[1], p[2], q);
        if r != 0.0 {
            return r;
        }
        // Exact, in integers where the coordinates allow (see `crate::exact`).
        crate::exact::incircle(p[0], p[1], p[2], q).unwrap_or_else(|| adaptive_incircle(p[0], p[1], p[2], q))
    }

    /// Strict in 2D: the 2D repair never needed the tie broken (its local rebuilds succeed
    /// on co-circular lattices), and the 2D meshes stay those measured so far.
    #[inline(always)]
    fn conflicts_with(p: &[&Self::Point], q: &Self::Point) -> bool {
        Self::insphere(p, q) > 0.0
    }

    fn inside_facet_circle(f: &[&Self::Point], q: &Self::Point) -> bool {
        // q is collinear with the segment: strictly between along the dominant axis (exact).
        let (a, b) = (f[0], f[1]);
        let axis = if (b.x - a.x).abs() >= (b.y - a.y).abs() { 0 } else { 1 };
        let (lo, hi) = if a[axis] < b[axis] { (a[axis], b[axis]) } else { (b[axis], a[axis]) };
        q[axis] > lo && q[axis] < hi
    }

    fn affinely_independent(p: &[&Self::Point]) -> bool {
        match p.len() {
            0 | 1 => true,
            2 => p[0] != p[1],
            _ => Self::orient(p) != 0.0,
        }
    }

    #[inline]
    fn signed_measure(p: &[&Self::Point]) -> f64 {
        let (a, b) = (p[1] - p[0], p[2] - p[0]);
        0.5 * (a.x * b.y - a.y * b.x)
    }

    #[inline]
    fn facet_measure(f: &[&Self::Point]) -> f64 {
        (f[1] - f[0]).norm()
    }

    fn circumcenter(p: &[&Self::Point]) -> Self::Point {
        let (a, b) = (p[1] - p[0], p[2] - p[0]);
        let d = 2.0 * (a.x * b.y - a.y * b.x);
        let (a2, b2) = (a.norm_squared(), b.norm_squared());
        p[0] + Vector2::new(b.y * a2 - a.y * b2, a.x * b2 - b.x * a2) / d
    }

    fn hilbert_key(unit: &Self::Point) -> u64 {
        // 2^13 cells per axis (6.7e7 cells): finer than the spacing of 1e7 points; fewer bits
        // make the key cheaper.
        const BITS: u32 = 13;
        let scale = ((1u64 << BITS) - 1) as f64;
        let q = |v: f64| (v.clamp(0.0, 1.0) * scale) as u32;
        crate::spatial_sort::hilbert_index_2d(q(unit.x), q(unit.y), BITS)
    }

    fn shape_gradients(p: &[&Self::Point], g: &mut [Self::Point]) -> f64 {
        let (a, b) = (p[1] - p[0], p[2] - p[0]);
        let det = a.x * b.y - a.y * b.x;
        let inv = 1.0 / det;
        g[1] = Vector2::new(b.y, -b.x) * inv;
        g[2] = Vector2::new(-a.y, a.x) * inv;
        g[0] = -(g[1] + g[2]);
        0.5 * det
    }
}

/// The symbolic perturbation's decision for a point `q` exactly on the sphere (or circle) of
/// `vertices` (see `D3::conflicts_with`): the largest of the points in lexicographic (x, y, z)
/// order decides; `q` itself means outside, vertex `k` means inside when `sign_with_q_at(k)`
/// (the sign of `q`'s barycentric coordinate `k`) is positive, and a zero defers to the next.
fn perturbed_inside(vertices: &[&Vector3<f64>], q: &Vector3<f64>, sign_with_q_at: impl Fn(usize) -> f64) -> bool {
    let lexicographic =
        |a: &Vector3<f64>, b: &Vector3<f64>| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z));
    let m = vertices.len();
    let at = |r: usize| if r == m { q } else { vertices[r] };
    // Roles 0..m: the vertices; m: q. Largest point first, picked one at a time: the first
    // or second usually decides, so sorting all of them would be wasted.
    let mut left = (1u32 << (m + 1)) - 1;
    while left != 0 {
        let mut r = left.trailing_zeros() as usize;
        for k in r + 1..=m {
            if left & 1 << k != 0 && lexicographic(at(k), at(r)).is_gt() {
                r = k;
            }
        }
        if r == m {
            return false;
        }
        let o = sign_with_q_at(r);
        if o != 0.0 {
            return o > 0.0;
        }
        left &= !(1 << r);
    }
    false
}

impl Dim for D3 {
    const N: usize = 3;
    const NAME: &'static str = "3D";
    const FACETS_AT_ONCE: bool = cfg!(all(target_arch = "x86_64", target_feature = "avx2"));
    type Point = Vector3<f64>;
    type Simplex = [u32; 4];
    type Facet = [u32; 3];

    #[inline]
    fn point(c: &[f64]) -> Self::Point {
        Vector3::new(c[0], c[1], c[2])
    }

    #[inline]
    fn sphere_cofactors(p: &[&Self::Point]) -> ([f64; 4], f64) {
        let (u, v, w) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
        let (lu, lv, lw) = (u.norm_squared(), v.norm_squared(), w.norm_squared());
        // 3x3 determinant of rows (a_i, b_i, c_i) and its permanent.
        let det = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
            let t = [
                a[0] * (b[1] * c[2]),
                a[0] * (b[2] * c[1]),
                a[1] * (b[0] * c[2]),
                a[1] * (b[2] * c[0]),
                a[2] * (b[0] * c[1]),
                a[2] * (b[1] * c[0]),
            ];
            ((t[0] - t[1]) - (t[2] - t[3]) + (t[4] - t[5]), t.iter().map(|x| x.abs()).sum::<f64>())
        };
        let (d0, p0) = det([u.y, v.y, w.y], [u.z, v.z, w.z], [lu, lv, lw]);
        let (d1, p1) = det([u.x, v.x, w.x], [u.z, v.z, w.z], [lu, lv, lw]);
        let (d2, p2) = det([u.x, v.x, w.x], [u.y, v.y, w.y], [lu, lv, lw]);
        let (d3, p3) = det([u.x, v.x, w.x], [u.y, v.y, w.y], [u.z, v.z, w.z]);
        ([-d0, d1, -d2, d3], p0.max(p1).max(p2).max(p3))
    }

    #[inline(always)]
    fn orient(p: &[&Self::Point]) -> f64 {
        let r = filters::orient3(p[0], p[1], p[2], p[3]);
        if r != 0.0 {
            return r;
        }
        // Exact, in integers where the coordinates allow (see `crate::exact`), else adaptive.
        crate::exact::orient3(p[0], p[1], p[2], p[3]).unwrap_or_else(|| adaptive_orient3(p[0], p[1], p[2], p[3]))
    }

    #[inline(always)]
    fn orient_float(p: &[&Self::Point]) -> f64 {
        filters::orient3_det(&(p[1] - p[0]), &(p[2] - p[0]), &(p[3] - p[0]))
    }

    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[inline(always)]
    fn facet_orients_float(p: &[&Self::Point], q: &Self::Point) -> [f64; 4] {
        filters::avx2::facet_orients([p[0], p[1], p[2], p[3]], q)
    }

    #[inline(always)]
    fn insphere_float(p: &[&Self::Point], q: &Self::Point) -> f64 {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        return filters::avx2::insphere_det([p[0], p[1], p[2], p[3]], q);
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        {
            let lanes = |k: usize| [p[0][k] - q[k], p[1][k] - q[k], p[2][k] - q[k], p[3][k] - q[k]];
            filters::insphere_det_lanes(lanes(0), lanes(1), lanes(2))
        }
    }

    fn static_bounds(ext: &Self::Point) -> StaticBounds {
        let (x, y, z) = (ext.x, ext.y, ext.z);
        StaticBounds::checked(ext.min(), ext.max(), 1e-14 * x * y * z, 2e-13 * (x * x + y * y + z * z) * x * y * z)
    }

    #[inline(always)]
    fn insphere(p: &[&Self::Point], q: &Self::Point) -> f64 {
        let r = filters::insphere(p[0], p[1], p[2], p[3], q);
        if r != 0.0 {
            return r;
        }
        // Exact, in integers where the coordinates allow (see `crate::exact`: the lattice fills'
        // co-spherical points), else adaptive.
        crate::exact::insphere(p[0], p[1], p[2], p[3], q)
            .unwrap_or_else(|| adaptive_insphere(p[0], p[1], p[2], p[3], q))
    }

    /// Co-spherical points (every cube of a lattice fill: eight on one sphere) have many
    /// Delaunay tessellations, and which one an insertion order makes is arbitrary; the repair's
    /// local rebuilds need the small fresh tessellation of a region to agree with the big one on
    /// the region's boundary, and on the walls' lattice they mostly did not (28 of 31 repairs of
    /// the 3D dam break fell back to a full rebuild). The symbolic perturbation of Devillers and
    /// Teillaud (2011, "Perturbations for Delaunay and weighted Delaunay 3D triangulations")
    /// makes the tessellation unique: each point's lifted coordinate `|x|^2` is raised by
    /// `eps^r`, `r` its rank in the lexicographic order of the coordinates, so the largest of the
    /// five points decides. Raising `q` puts it outside; raising vertex `k` raises the lifted
    /// plane by `eps^r` times `q`'s barycentric coordinate `k`, so `q` is inside when that
    /// coordinate is positive (the simplex with `p_k` replaced by `q` is positive), and a zero
    /// coordinate defers to the next point. The rank depends on the coordinates only, so any
    /// sub-tessellation decides the same way.
    fn conflicts_with(p: &[&Self::Point], q: &Self::Point) -> bool {
        let s = Self::insphere(p, q);
        if s != 0.0 {
            return s > 0.0;
        }
        perturbed_inside(&p[..4], q, |r| {
            let mut t = [p[0], p[1], p[2], p[3]];
            t[r] = q;
            Self::orient(&t)
        })
    }

    fn inside_facet_circle(f: &[&Self::Point], q: &Self::Point) -> bool {
        // q is coplanar with the triangle. Any sphere through the triangle meets its plane in the
        // circumcircle, so lift with an off-plane apex and use the exact in-sphere test. The apex
        // is moved along the first axis for which it leaves the plane, tested exactly (a normal
        // computed in floating point can vanish for a nearly collinear triangle).
        let extent = (f[1] - f[0]).abs().max().max((f[2] - f[0]).abs().max()).max(1e-300);
        for k in 0..3 {
            let mut apex = *f[0];
            apex[k] += extent;
            let o = Self::orient(&[f[0], f[1], f[2], &apex]);
            if o != 0.0 {
                let s = Self::insphere(&[f[0], f[1], f[2], &apex], q);
                if s != 0.0 {
                    return if o > 0.0 { s > 0.0 } else { s < 0.0 };
                }
                // On the circle: the tie broken as `conflicts_with` breaks it for every cell
                // on this facet (the apex of such a cell never decides, `q` being in the
                // facet's plane), so that a hull facet and the cell behind it agree: the largest
                // of the four points decides, `q` outside, a vertex by `q`'s barycentric
                // coordinate in the triangle.
                return perturbed_inside(&f[..3], q, |r| {
                    let mut t = [f[0], f[1], f[2], &apex];
                    t[r] = q;
                    Self::orient(&t) * o.signum()
                });
            }
        }
        false
    }

    fn affinely_independent(p: &[&Self::Point]) -> bool {
        match p.len() {
            0 | 1 => true,
            2 => p[0] != p[1],
            3 => {
                // Not collinear: some coordinate-plane projection has non-zero orientation.
                let proj = |i: usize, j: usize| {
                    let q = |v: &Vector3<f64>| Vector2::new(v[i], v[j]);
                    adaptive_orient2(&q(p[0]), &q(p[1]), &q(p[2])) != 0.0
                };
                proj(0, 1) || proj(1, 2) || proj(0, 2)
            }
            _ => Self::orient(p) != 0.0,
        }
    }

    #[inline]
    fn signed_measure(p: &[&Self::Point]) -> f64 {
        let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
        a.dot(&b.cross(&c)) / 6.0
    }

    #[inline]
    fn facet_measure(f: &[&Self::Point]) -> f64 {
        0.5 * (f[1] - f[0]).cross(&(f[2] - f[0])).norm()
    }

    fn circumcenter(p: &[&Self::Point]) -> Self::Point {
        let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
        let d = 2.0 * a.dot(&b.cross(&c));
        let num = b.cross(&c) * a.norm_squared() + c.cross(&a) * b.norm_squared() + a.cross(&b) * c.norm_squared();
        p[0] + num / d
    }

    fn hilbert_key(unit: &Self::Point) -> u64 {
        // 2^10 cells per axis (1.1e9 cells).
        const BITS: u32 = 10;
        let scale = ((1u64 << BITS) - 1) as f64;
        let q = |v: f64| (v.clamp(0.0, 1.0) * scale) as u32;
        crate::spatial_sort::hilbert_index([q(unit.x), q(unit.y), q(unit.z)], BITS)
    }

    fn shape_gradients(p: &[&Self::Point], g: &mut [Self::Point]) -> f64 {
        let (a, b, c) = (p[1] - p[0], p[2] - p[0], p[3] - p[0]);
        let det = a.dot(&b.cross(&c));
        let inv = 1.0 / det;
        g[1] = b.cross(&c) * inv;
        g[2] = c.cross(&a) * inv;
        g[3] = a.cross(&b) * inv;
        g[0] = -(g[1] + g[2] + g[3]);
        det / 6.0
    }
}

/// [`Dim::facet_orients_float`] one slot at a time, by [`Dim::orient_float`].
#[inline(always)]
fn facet_orients_by_slot<D: Dim>(p: &[&D::Point], q: &D::Point) -> [f64; 4] {
    std::array::from_fn(|i| {
        if i > D::N {
            return 0.0;
        }
        let mut r = [q; 4];
        for (k, slot) in r.iter_mut().enumerate().take(D::V) {
            if k != i {
                *slot = p[k];
            }
        }
        D::orient_float(&r[..D::V])
    })
}

/// Static filters: bounds on the rounding error of [`Dim::orient_float`] and
/// [`Dim::insphere_float`] valid for every set of points inside one box, so that a
/// tessellation built over known points can decide most tests without the per-test bound of the
/// semi-static filters below (its absolute values and maxima were a third of an in-sphere
/// test's work). The constants are those of the semi-static filters with the box's extents in
/// place of the largest differences, which they bound. `Default` is disabled (infinite bounds:
/// every test goes to the exact path).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StaticBounds {
    /// Trust [`Dim::orient_float`] when its magnitude exceeds this.
    pub orient: f64,
    /// Trust [`Dim::insphere_float`] when its magnitude exceeds this.
    pub insphere: f64,
}

impl Default for StaticBounds {
    fn default() -> Self {
        Self { orient: f64::INFINITY, insphere: f64::INFINITY }
    }
}

impl StaticBounds {
    /// The bounds, or disabled when the smallest extent is tiny (products could underflow) or
    /// the largest huge (they could overflow).
    fn checked(min_ext: f64, max_ext: f64, orient: f64, insphere: f64) -> Self {
        if min_ext > 1e-50 && max_ext < 1e50 { Self { orient, insphere } } else { Self::default() }
    }
}

/// Semi-static floating-point filters for the predicates: the determinant is evaluated in
/// plain floating point on coordinate differences and trusted when it exceeds a static bound on
/// its rounding error computed from the largest difference per axis (the approach of CGAL's
/// static filters, after Devillers & Pion 2003). They return 0 when uncertain, and the callers
/// then run the exact predicates (integer, adaptive or big), so the combined result is exact.
///
/// Error bounds, by forward error analysis with u = 2^-53 and gamma_k = k u / (1 - k u), for
/// per-axis bounds m_x, m_y, m_z on the |differences| and L = m_x^2 + m_y^2 (+ m_z^2):
/// - orient3 (det of three difference rows): terms <= 6 m_x m_y m_z, relative error <= gamma_8
///   (the rounded differences counted): bound 5.3e-15 m_x m_y m_z; we use 1e-14.
/// - incircle (3x3 with a lifted column): terms <= 6 L m_x m_y, error <= gamma_8: bound
///   5.4e-15 L m_x m_y; we use 2e-14.
/// - insphere (4x4 with a lifted column): terms <= 24 L m_x m_y m_z, error <= gamma_13: bound
///   3.5e-14 L m_x m_y m_z; we use 2e-13.
///
/// Below `TINY` (where products could underflow) and above `HUGE` (where a sum of products
/// near the largest double could overflow to an infinity of the wrong sign while the bound
/// stays finite) the filters always defer to the exact path.
mod filters {
    use nalgebra::{Vector2, Vector3};

    const TINY: f64 = 1e-60;
    const HUGE: f64 = 1e60;

    /// `robust`'s orientation of the triangle abc (positive counter-clockwise), or 0 when
    /// uncertain: its bound, 3.3e-16 (|u.x v.y| + |u.y v.x|) <= 6.7e-16 m_x m_y; we use 1e-15.
    #[inline(always)]
    pub fn orient2(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> f64 {
        let (u, v) = (a - c, b - c);
        let mx = u.x.abs().max(v.x.abs());
        let my = u.y.abs().max(v.y.abs());
        let det = u.x * v.y - u.y * v.x;
        let eps = 1e-15 * mx * my;
        if mx.min(my) > TINY && mx.max(my) < HUGE && det.abs() > eps { det } else { 0.0 }
    }

    /// Our orientation (positive right-handed) of a tetrahedron, or 0 when uncertain.
    #[inline(always)]
    pub fn orient3(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let (u, v, w) = (b - a, c - a, d - a);
        let mx = u.x.abs().max(v.x.abs()).max(w.x.abs());
        let my = u.y.abs().max(v.y.abs()).max(w.y.abs());
        let mz = u.z.abs().max(v.z.abs()).max(w.z.abs());
        let det = orient3_det(&u, &v, &w);
        let eps = 1e-14 * mx * my * mz;
        if mx.min(my).min(mz) > TINY && mx.max(my).max(mz) < HUGE && det.abs() > eps { det } else { 0.0 }
    }

    /// The orientation determinant of the edge vectors `u, v, w` from one vertex.
    #[inline(always)]
    pub fn orient3_det(u: &Vector3<f64>, v: &Vector3<f64>, w: &Vector3<f64>) -> f64 {
        u.x * (v.y * w.z - v.z * w.y) - u.y * (v.x * w.z - v.z * w.x) + u.z * (v.x * w.y - v.y * w.x)
    }

    /// Positive when `d` is strictly inside the circle of the counter-clockwise triangle abc,
    /// negative outside, 0 when uncertain.
    #[inline(always)]
    pub fn incircle(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>, d: &Vector2<f64>) -> f64 {
        let (ad, bd, cd) = (a - d, b - d, c - d);
        let mx = ad.x.abs().max(bd.x.abs()).max(cd.x.abs());
        let my = ad.y.abs().max(bd.y.abs()).max(cd.y.abs());
        let det = incircle_det(&ad, &bd, &cd);
        let eps = 2e-14 * (mx * mx + my * my) * mx * my;
        if mx.min(my) > TINY && mx.max(my) < HUGE && det.abs() > eps { det } else { 0.0 }
    }

    /// The in-circle determinant of the vertices relative to the query point.
    #[inline(always)]
    pub fn incircle_det(ad: &Vector2<f64>, bd: &Vector2<f64>, cd: &Vector2<f64>) -> f64 {
        let (adx, ady, bdx, bdy, cdx, cdy) = (ad.x, ad.y, bd.x, bd.y, cd.x, cd.y);
        let alift = adx * adx + ady * ady;
        let blift = bdx * bdx + bdy * bdy;
        let clift = cdx * cdx + cdy * cdy;
        alift * (bdx * cdy - cdx * bdy) + blift * (cdx * ady - adx * cdy) + clift * (adx * bdy - bdx * ady)
    }

    /// Positive when `e` is strictly inside the sphere of the positive (right-handed)
    /// tetrahedron abcd, negative outside, 0 when uncertain.
    #[inline(always)]
    pub fn insphere(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, d: &Vector3<f64>, e: &Vector3<f64>) -> f64 {
        let (p, q, r, s) = (a - e, b - e, c - e, d - e);
        let mx = p.x.abs().max(q.x.abs()).max(r.x.abs()).max(s.x.abs());
        let my = p.y.abs().max(q.y.abs()).max(r.y.abs()).max(s.y.abs());
        let mz = p.z.abs().max(q.z.abs()).max(r.z.abs()).max(s.z.abs());
        let det = insphere_det(&p, &q, &r, &s);
        let eps = 2e-13 * (mx * mx + my * my + mz * mz) * mx * my * mz;
        if mx.min(my).min(mz) > TINY && mx.max(my).max(mz) < HUGE && det.abs() > eps { det } else { 0.0 }
    }

    /// [`insphere_det`] with the four points' coordinates as lanes (`x[i]` of point `i`), each
    /// step one operation over the four lanes, which the compiler can give to vector
    /// instructions; rounded exactly as [`insphere_det`] (the same products, summed in the same
    /// order; only a zero's sign may differ), so a filter's decisions do not depend on which
    /// one ran.
    #[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
    #[inline(always)]
    pub fn insphere_det_lanes(x: [f64; 4], y: [f64; 4], z: [f64; 4]) -> f64 {
        // Lanes rotated by k: lane i takes lane (i + k) % 4.
        let rot = |v: [f64; 4], k: usize| [v[k % 4], v[(k + 1) % 4], v[(k + 2) % 4], v[(k + 3) % 4]];
        let lane = |f: &dyn Fn(usize) -> f64| [f(0), f(1), f(2), f(3)];
        // [ab, bc, cd, da] and [ac, bd, -ac, -bd].
        let (x1, y1, x2, y2) = (rot(x, 1), rot(y, 1), rot(x, 2), rot(y, 2));
        let m1 = lane(&|i| x[i] * y1[i] - x1[i] * y[i]);
        let m2 = lane(&|i| x[i] * y2[i] - x2[i] * y[i]);
        // [abc, bcd, cda, dab].
        let (z1, z2, n1) = (rot(z, 1), rot(z, 2), rot(m1, 1));
        let t = lane(&|i| (z[i] * n1[i] - z1[i] * m2[i]) + z2[i] * m1[i]);
        let lift = lane(&|i| x[i] * x[i] + y[i] * y[i] + z[i] * z[i]);
        // [dlift, alift, blift, clift].
        let l3 = rot(lift, 3);
        let w = lane(&|i| t[i] * l3[i]);
        -((w[0] - w[3]) + (w[2] - w[1]))
    }

    /// Four-lane AVX2 forms of the 3D determinants (lane `i` for point `i`), where the compiler
    /// gives the lane form only two-lane operations.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    pub mod avx2 {
        use nalgebra::Vector3;
        use std::arch::x86_64::*;

        /// Lane `i` takes lane `(i + k) % 4`, for `k` = 1, 2, 3.
        const ROT1: i32 = 0b00_11_10_01;
        const ROT2: i32 = 0b01_00_11_10;
        const ROT3: i32 = 0b10_01_00_11;

        /// The points `p` relative to `q` as x, y and z lanes.
        #[inline(always)]
        fn lanes(p: [&Vector3<f64>; 4], q: &Vector3<f64>) -> [__m256d; 3] {
            // SAFETY: AVX2 is enabled at compile time (this module's `cfg`); each 16-byte load
            // reads a point's x and y, which are contiguous in a `Vector3<f64>`.
            unsafe {
                let xy = |v: &Vector3<f64>| _mm_loadu_pd(v.as_ptr());
                // [x0, y0, x2, y2] and [x1, y1, x3, y3], then unpacked into x and y lanes.
                let t02 = _mm256_set_m128d(xy(p[2]), xy(p[0]));
                let t13 = _mm256_set_m128d(xy(p[3]), xy(p[1]));
                [
                    _mm256_sub_pd(_mm256_unpacklo_pd(t02, t13), _mm256_set1_pd(q.x)),
                    _mm256_sub_pd(_mm256_unpackhi_pd(t02, t13), _mm256_set1_pd(q.y)),
                    _mm256_sub_pd(_mm256_set_pd(p[3].z, p[2].z, p[1].z, p[0].z), _mm256_set1_pd(q.z)),
                ]
            }
        }

        /// [`super::insphere_det_lanes`] of the points `p` relative to `q`: the same operations
        /// in the same order, without fused multiply-adds, so the same values.
        #[inline(always)]
        pub fn insphere_det(p: [&Vector3<f64>; 4], q: &Vector3<f64>) -> f64 {
            let [x, y, z] = lanes(p, q);
            // SAFETY: AVX2 is enabled at compile time (this module's `cfg`); no memory is read.
            unsafe {
                let (mul, sub, add) = (_mm256_mul_pd, _mm256_sub_pd, _mm256_add_pd);
                let (x1, y1) = (_mm256_permute4x64_pd::<ROT1>(x), _mm256_permute4x64_pd::<ROT1>(y));
                let (x2, y2) = (_mm256_permute4x64_pd::<ROT2>(x), _mm256_permute4x64_pd::<ROT2>(y));
                let m1 = sub(mul(x, y1), mul(x1, y));
                let m2 = sub(mul(x, y2), mul(x2, y));
                let (z1, z2) = (_mm256_permute4x64_pd::<ROT1>(z), _mm256_permute4x64_pd::<ROT2>(z));
                let n1 = _mm256_permute4x64_pd::<ROT1>(m1);
                let t = add(sub(mul(z, n1), mul(z1, m2)), mul(z2, m1));
                let lift = add(add(mul(x, x), mul(y, y)), mul(z, z));
                let w = mul(t, _mm256_permute4x64_pd::<ROT3>(lift));
                // -((w0 - w3) + (w2 - w1)).
                let (lo, hi) = (_mm256_castpd256_pd128(w), _mm256_extractf128_pd::<1>(w));
                let d = _mm_sub_pd(_mm_unpacklo_pd(lo, hi), _mm_shuffle_pd::<0b11>(hi, lo));
                -(_mm_cvtsd_f64(d) + _mm_cvtsd_f64(_mm_unpackhi_pd(d, d)))
            }
        }

        /// The orientations of the tetrahedron `p` with each vertex in turn replaced by `q`.
        /// With `u_j = p_j - q`, replacing vertex `i` gives `(-1)^i` times the determinant of
        /// the other three `u` in ascending order, which is `det(u_{i+1}, u_{i+2}, u_{i+3})`
        /// (indices mod 4: a cyclic, even reordering of them for every `i`). Each lane's
        /// determinant is a triple product of differences of points of the box, like
        /// [`super::orient3_det`]'s, so the same static bound holds for it.
        #[inline(always)]
        pub fn facet_orients(p: [&Vector3<f64>; 4], q: &Vector3<f64>) -> [f64; 4] {
            let [x, y, z] = lanes(p, q);
            // SAFETY: AVX2 is enabled at compile time (this module's `cfg`); the store writes
            // the four lanes into a four-entry array.
            unsafe {
                let (mul, sub, add) = (_mm256_mul_pd, _mm256_sub_pd, _mm256_add_pd);
                let r1 = |v| _mm256_permute4x64_pd::<ROT1>(v);
                let r2 = |v| _mm256_permute4x64_pd::<ROT2>(v);
                let r3 = |v| _mm256_permute4x64_pd::<ROT3>(v);
                // u = lanes + 1, v = lanes + 2, w = lanes + 3: u . (v x w).
                let (ux, uy, uz) = (r1(x), r1(y), r1(z));
                let (vx, vy, vz) = (r2(x), r2(y), r2(z));
                let (wx, wy, wz) = (r3(x), r3(y), r3(z));
                let cx = sub(mul(vy, wz), mul(vz, wy));
                let cy = sub(mul(vz, wx), mul(vx, wz));
                let cz = sub(mul(vx, wy), mul(vy, wx));
                let det = add(add(mul(ux, cx), mul(uy, cy)), mul(uz, cz));
                // (-1)^i: the sign bit of lanes 1 and 3 flipped (exact).
                let signed = _mm256_xor_pd(det, _mm256_set_pd(-0.0, 0.0, -0.0, 0.0));
                let mut out = [0.0; 4];
                _mm256_storeu_pd(out.as_mut_ptr(), signed);
                out
            }
        }
    }

    /// The in-sphere determinant of the vertices relative to the query point, positive inside.
    #[inline(always)]
    pub fn insphere_det(p: &Vector3<f64>, q: &Vector3<f64>, r: &Vector3<f64>, s: &Vector3<f64>) -> f64 {
        let ab = p.x * q.y - q.x * p.y;
        let bc = q.x * r.y - r.x * q.y;
        let cd = r.x * s.y - s.x * r.y;
        let da = s.x * p.y - p.x * s.y;
        let ac = p.x * r.y - r.x * p.y;
        let bd = q.x * s.y - s.x * q.y;
        let abc = p.z * bc - q.z * ac + r.z * ab;
        let bcd = q.z * cd - r.z * bd + s.z * bc;
        let cda = r.z * da + s.z * ac + p.z * cd;
        let dab = s.z * ab + p.z * bd + q.z * da;
        let alift = p.norm_squared();
        let blift = q.norm_squared();
        let clift = r.norm_squared();
        let dlift = s.norm_squared();
        // Shewchuk's sign convention (positive inside for his positive orientation, which is
        // our negative one): negate.
        -((dlift * abc - clift * dab) + (blift * cda - alift * bcd))
    }
}

/// In-sphere test from cached cofactors ([`Dim::sphere_cofactors`] of a positive simplex with
/// first vertex `a`): positive when `q` is strictly inside, negative outside, 0 when rounding
/// could decide the sign (the caller then runs the exact predicate).
///
/// Error bound: every entry of the lifted determinant carries a relative error of at most
/// gamma_5 (rounded difference, squares and sums), a cofactor (a 3x3 or 2x2 determinant with
/// one lifted column) at most gamma_20 of its permanent, and the final dot product adds
/// gamma_9: |error| <= gamma_30 * sum_j perm_j |z_j| <= 3.4e-15 * pmax * sum_j |z_j|. We use
/// 1e-14 (three times that). Tiny magnitudes, where products could underflow, defer to the
/// exact predicate.
#[inline(always)]
pub fn sphere_test<D: Dim>(k: &[f64; 4], pmax: f64, a: &D::Point, q: &D::Point) -> f64 {
    let z = *q - *a;
    let lz = z.norm_sq();
    let mut dot = k[D::N] * lz;
    let mut mag = lz;
    for j in 0..D::N {
        dot += k[j] * z[j];
        mag += z[j].abs();
    }
    let eps = 1e-14 * pmax * mag;
    if eps > 1e-250 && dot.abs() > eps { -dot } else { 0.0 }
}

/// Gathers the points of a vertex array into a fixed buffer of references.
#[inline(always)]
pub fn gather<'a, D: Dim>(pts: &'a [D::Point], ids: &[u32], out: &mut [&'a D::Point]) {
    for (o, &i) in out.iter_mut().zip(ids) {
        *o = &pts[i as usize];
    }
}

/// Centroid of a simplex given by its points.
pub fn centroid<D: Dim>(p: &[&D::Point]) -> D::Point {
    let mut c = D::Point::zero();
    for q in p {
        c += **q;
    }
    c * (1.0 / p.len() as f64)
}

/// Barycentric coordinates of `q` in the simplex given by its points (`N_i(q)`; not finite when
/// the simplex is degenerate).
pub fn barycentric<D: Dim>(p: &[&D::Point], q: &D::Point) -> [f64; 4] {
    let mut g = [D::Point::zero(); 4];
    D::shape_gradients(p, &mut g[..p.len()]);
    // N_i(q) = delta_i0 + grad N_i . (q - x_0).
    let d = *q - *p[0];
    let mut w = [0.0; 4];
    for (i, wi) in w.iter_mut().enumerate().take(p.len()) {
        *wi = if i == 0 { 1.0 } else { 0.0 } + g[i].dot_with(&d);
    }
    w
}

/// Circumradius of a simplex given by its points.
pub fn circumradius<D: Dim>(p: &[&D::Point]) -> f64 {
    let c = D::circumcenter(p);
    (c - *p[0]).length()
}

/// Radius-ratio quality below which a tetrahedron is flat (see [`flat_tetrahedron`]).
pub const FLAT_QUALITY: f64 = 1e-2;

/// Whether a simplex is a flat tetrahedron: four nearly coplanar points, as a lattice fill has
/// at every cube face and diagonal plane (co-circular there). It holds next to no volume and its
/// shape gradients grow without bound, yet the mesh needs it to stay conforming. Never true in
/// 2D.
pub fn flat_tetrahedron<D: Dim>(p: &[&D::Point]) -> bool {
    D::N == 3 && quality::<D>(p) < FLAT_QUALITY
}

/// Radius-ratio quality `N r_in / R` of a simplex: 1 for the regular simplex, 0 when degenerate.
pub fn quality<D: Dim>(p: &[&D::Point]) -> f64 {
    quality_with_radius::<D>(p, circumradius::<D>(p))
}

/// [`quality`] of a simplex whose circumradius `r` the caller has already computed.
pub fn quality_with_radius<D: Dim>(p: &[&D::Point], r: f64) -> f64 {
    let vol = D::signed_measure(p);
    if vol <= 0.0 {
        return 0.0;
    }
    let mut area = 0.0;
    let mut f: [&D::Point; 3] = [p[0]; 3];
    for skip in 0..D::V {
        let mut k = 0;
        for (j, q) in p.iter().enumerate().take(D::V) {
            if j != skip {
                f[k] = q;
                k += 1;
            }
        }
        area += D::facet_measure(&f[..D::N]);
    }
    let r_in = D::N as f64 * vol / area;
    if !r.is_finite() || r <= 0.0 {
        return 0.0;
    }
    (D::N as f64 * r_in / r).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lane form of the in-sphere determinant rounds exactly as the scalar one, and the AVX2
    /// form as the lane form, on random points of every scale and on points rounded to a coarse
    /// grid (exact zeros and ties).
    #[test]
    fn the_in_sphere_lanes_round_as_the_scalar_determinant() {
        let mut r = crate::point_sets::SplitMix::new(9);
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        let mut rq = crate::point_sets::SplitMix::new(10);
        for k in 0..20_000 {
            let scale = 10f64.powi(k % 9 - 4);
            let mut p = [Vector3::zeros(); 4];
            for q in &mut p {
                *q = Vector3::new(r.uniform() - 0.5, r.uniform() - 0.5, r.uniform() - 0.5) * scale;
                if k % 3 == 0 {
                    // On a lattice of the scale: exact ties.
                    *q = q.map(|c| (c / scale * 4.0).round() * scale / 4.0);
                }
            }
            let lanes = |c: usize| [p[0][c], p[1][c], p[2][c], p[3][c]];
            let scalar = filters::insphere_det(&p[0], &p[1], &p[2], &p[3]);
            let lane = filters::insphere_det_lanes(lanes(0), lanes(1), lanes(2));
            // (Equal as numbers: a zero's sign may differ, and no caller reads it.)
            assert!(scalar == lane && !scalar.is_nan(), "{p:?}: {scalar:e} {lane:e}");
            // The AVX2 form, relative to a query point (the lanes' differences made first).
            #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
            {
                // (Its own generator: the cases above are the same in every build.)
                let rq = &mut rq;
                let mut q = Vector3::new(rq.uniform() - 0.5, rq.uniform() - 0.5, rq.uniform() - 0.5) * scale;
                if k % 3 == 0 {
                    q = q.map(|c| (c / scale * 4.0).round() * scale / 4.0);
                }
                let diff = |c: usize| [p[0][c] - q[c], p[1][c] - q[c], p[2][c] - q[c], p[3][c] - q[c]];
                let lane = filters::insphere_det_lanes(diff(0), diff(1), diff(2));
                let avx = filters::avx2::insphere_det([&p[0], &p[1], &p[2], &p[3]], &q);
                assert!(avx == lane && !avx.is_nan(), "{p:?} {q:?}: {avx:e} {lane:e}");
            }
        }
    }

    #[test]
    fn orientation_conventions_agree_with_measures() {
        let (a, b, c) = (Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0));
        assert!(D2::orient(&[&a, &b, &c]) > 0.0);
        assert!(D2::signed_measure(&[&a, &b, &c]) > 0.0);
        assert!(D2::insphere(&[&a, &b, &c], &Vector2::new(0.4, 0.4)) > 0.0);
        assert!(D2::insphere(&[&a, &b, &c], &Vector2::new(2.0, 2.0)) < 0.0);
        assert_eq!(D2::insphere(&[&a, &b, &c], &Vector2::new(1.0, 1.0)), 0.0);

        let o = Vector3::zeros();
        let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
        assert!(D3::orient(&[&o, &x, &y, &z]) > 0.0);
        assert!((D3::signed_measure(&[&o, &x, &y, &z]) - 1.0 / 6.0).abs() < 1e-15);
        assert!(D3::insphere(&[&o, &x, &y, &z], &Vector3::new(0.2, 0.2, 0.2)) > 0.0);
        assert!(D3::insphere(&[&o, &x, &y, &z], &Vector3::new(2.0, 2.0, 2.0)) < 0.0);
        assert_eq!(D3::insphere(&[&o, &x, &y, &z], &Vector3::new(1.0, 1.0, 1.0)), 0.0);
    }

    /// The walk's orientations across all facets at once have the exact sign wherever they
    /// clear the static bound of the points' box, and stay within it at exact zeros: random
    /// points, points of a coarse lattice (coplanar and collinear sets) and that lattice nudged
    /// by 1e-15 to 1e-12, in 3D (AVX2 where built for it, and the portable form) and 2D.
    #[test]
    fn the_facet_orientations_have_the_exact_sign_beyond_the_static_bound() {
        let mut r = crate::point_sets::SplitMix::new(17);
        let b3 = D3::static_bounds(&Vector3::new(1.0, 1.0, 1.0)).orient;
        let b2 = D2::static_bounds(&Vector2::new(1.0, 1.0)).orient;
        let (mut zeros, mut near, mut decided) = (0, 0, 0);
        for k in 0..30_000 {
            // Random points; a coarse lattice (exact zeros, computed exactly in floating point);
            // that lattice moved by 1e-15 to 1e-12 (near zero, where rounding matters).
            let (lattice, nudge) = (k % 3 != 0, if k % 3 == 2 { 10f64.powi(-12 - k / 3 % 4) } else { 0.0 });
            let mut c = || {
                if lattice { (r.uniform() * 4.0).floor() / 4.0 + nudge * (r.uniform() - 0.5) } else { r.uniform() }
            };
            let p: Vec<Vector3<f64>> = (0..5).map(|_| Vector3::new(c(), c(), c())).collect();
            let q2: Vec<Vector2<f64>> = p.iter().map(|v| Vector2::new(v.x, v.y)).collect();
            let f3 = D3::facet_orients_float(&[&p[0], &p[1], &p[2], &p[3]], &p[4]);
            let g3 = facet_orients_by_slot::<D3>(&[&p[0], &p[1], &p[2], &p[3]], &p[4]);
            let f2 = D2::facet_orients_float(&[&q2[0], &q2[1], &q2[2]], &q2[4]);
            for i in 0..4 {
                let mut t = [&p[0], &p[1], &p[2], &p[3]];
                t[i] = &p[4];
                let exact = D3::orient(&t);
                zeros += (exact == 0.0) as usize;
                near += (exact != 0.0 && f3[i].abs() <= b3) as usize;
                decided += (f3[i].abs() > b3) as usize;
                let sure = |f: f64, b: f64, exact: f64| f.abs() <= b || (exact != 0.0 && f.signum() == exact.signum());
                assert!(sure(f3[i], b3, exact), "3D {k} {i}: {:e} {exact:e}", f3[i]);
                assert!(sure(g3[i], b3, exact), "3D by slot {k} {i}: {:e} {exact:e}", g3[i]);
                if i < 3 {
                    let mut t = [&q2[0], &q2[1], &q2[2]];
                    t[i] = &q2[4];
                    let exact = D2::orient(&t);
                    assert!(sure(f2[i], b2, exact), "2D {k} {i}: {:e} {exact:e}", f2[i]);
                }
            }
        }
        // Every kind of case occurred: exact zeros, near zeros left to the exact path, and
        // decided tests.
        assert!(zeros > 1000 && near > 1000 && decided > 40_000, "{zeros} zeros, {near} near, {decided} decided");
    }

    #[test]
    fn filtered_predicates_agree_with_the_exact_ones() {
        let mut r = crate::point_sets::SplitMix::new(3);
        let mut pt3 = |scale: f64, off: f64| {
            Vector3::new(off + scale * r.uniform(), off + scale * r.uniform(), off + scale * r.uniform())
        };
        for k in 0..20000 {
            // Mix well-conditioned and nearly degenerate configurations far from the origin.
            let (scale, off) = if k % 2 == 0 { (1.0, 0.0) } else { (1e-7, 1e3) };
            let (a, b, c, d, e) = (pt3(scale, off), pt3(scale, off), pt3(scale, off), pt3(scale, off), pt3(scale, off));
            let exact_o = -robust::orient3d(c3(&a), c3(&b), c3(&c), c3(&d));
            let fo = filters::orient3(&a, &b, &c, &d);
            assert!(fo == 0.0 || fo.signum() == exact_o.signum());
            let exact_s = -robust::insphere(c3(&a), c3(&b), c3(&c), c3(&d), c3(&e));
            let fs = filters::insphere(&a, &b, &c, &d, &e);
            assert!(fs == 0.0 || fs.signum() == exact_s.signum(), "{k}");
        }
        // Exactly co-spherical lattice points: the filter must defer.
        let (a, b, c, d) = (
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
        );
        assert_eq!(filters::insphere(&a, &b, &c, &d, &Vector3::new(1.0, 1.0, 1.0)), 0.0);
        assert_eq!(D3::insphere(&[&a, &b, &c, &d], &Vector3::new(1.0, 1.0, 1.0)), 0.0);
        let mut pt2 = |scale: f64, off: f64| Vector2::new(off + scale * r.uniform(), off + scale * r.uniform());
        for k in 0..20000 {
            let (scale, off) = if k % 2 == 0 { (1.0, 0.0) } else { (1e-8, 1e4) };
            let (a, b, c, d) = (pt2(scale, off), pt2(scale, off), pt2(scale, off), pt2(scale, off));
            let o = robust::orient2d(c2(&a), c2(&b), c2(&c));
            let (a, b) = if o > 0.0 { (a, b) } else { (b, a) };
            let exact = robust::incircle(c2(&a), c2(&b), c2(&c), c2(&d));
            let f = filters::incircle(&a, &b, &c, &d);
            assert!(f == 0.0 || f.signum() == exact.signum());
        }
    }

    /// The static filters on points of one box, per-axis extents unequal: random points (the
    /// filters must decide nearly all) and points a few ulps off the corners of a cube inside
    /// the box (co-spherical and coplanar within rounding: the hard cases), each decided sign
    /// against `robust`'s.
    #[test]
    fn static_filters_agree_with_the_exact_predicates() {
        let mut r = crate::point_sets::SplitMix::new(21);
        let (lo, ext) = (Vector3::new(1e3, -2.0, 0.5), Vector3::new(1.0, 1e-3, 10.0));
        let s3 = D3::static_bounds(&ext);
        let s2 = D2::static_bounds(&ext.xy());
        let (mut decided, mut near_decided) = (0, 0);
        for k in 0..40000 {
            let near = k % 2 == 1;
            let pt = |r: &mut crate::point_sets::SplitMix| {
                let mut p = Vector3::zeros();
                for a in 0..3 {
                    // Near: a corner of the box, so the differences are the extents (the
                    // bound at its tightest).
                    let u = if near { (r.uniform() < 0.5) as u8 as f64 } else { r.uniform() };
                    let x = lo[a] + u * ext[a];
                    let ulps = (r.uniform() * 9.0) as i64 - 4;
                    p[a] = f64::from_bits((x.to_bits() as i64 + ulps) as u64);
                }
                p
            };
            let (a, b, c, d, e) = (pt(&mut r), pt(&mut r), pt(&mut r), pt(&mut r), pt(&mut r));
            let exact_o = -robust::orient3d(c3(&a), c3(&b), c3(&c), c3(&d));
            let fo = D3::orient_float(&[&a, &b, &c, &d]);
            if fo.abs() > s3.orient {
                assert!(exact_o != 0.0 && fo.signum() == exact_o.signum(), "orient3 case {k}");
            }
            let exact_s = -robust::insphere(c3(&a), c3(&b), c3(&c), c3(&d), c3(&e));
            let fs = D3::insphere_float(&[&a, &b, &c, &d], &e);
            let trusted = fs.abs() > s3.insphere;
            if trusted {
                assert!(exact_s != 0.0 && fs.signum() == exact_s.signum(), "insphere case {k}");
                // The static bound is at least the semi-static one, which then decides too.
                assert_ne!(filters::insphere(&a, &b, &c, &d, &e), 0.0, "insphere case {k}");
            }
            let (a2, b2, c2_, d2) = (a.xy(), b.xy(), c.xy(), d.xy());
            let exact_o2 = robust::orient2d(c2(&a2), c2(&b2), c2(&c2_));
            let fo2 = D2::orient_float(&[&a2, &b2, &c2_]);
            if fo2.abs() > s2.orient {
                assert!(exact_o2 != 0.0 && fo2.signum() == exact_o2.signum(), "orient2 case {k}");
            }
            let (a2, b2) = if exact_o2 > 0.0 { (a2, b2) } else { (b2, a2) };
            let exact_c = robust::incircle(c2(&a2), c2(&b2), c2(&c2_), c2(&d2));
            let fc = D2::insphere_float(&[&a2, &b2, &c2_], &d2);
            let trusted2 = fc.abs() > s2.insphere && exact_o2 != 0.0;
            if trusted2 {
                assert!(exact_c != 0.0 && fc.signum() == exact_c.signum(), "incircle case {k}");
                assert_ne!(filters::incircle(&a2, &b2, &c2_, &d2), 0.0, "incircle case {k}");
            }
            if near {
                near_decided += trusted as usize + trusted2 as usize;
            } else {
                decided += trusted as usize;
            }
        }
        assert!(decided > 19000, "random cases decided by the static filter: {decided} of 20000");
        // The box-corner cases are near ties (co-spherical, co-circular, coplanar, collinear
        // within a few ulps): a sign the filters decide there is right (checked above) only if
        // the bound covers the rounding; most are left to the exact path.
        assert!(near_decided < 20000, "near ties decided: {near_decided} of 40000");
        assert_eq!(D3::static_bounds(&Vector3::new(1.0, 1e-60, 1.0)), StaticBounds::default());
        assert_eq!(D2::static_bounds(&Vector2::new(1e60, 1.0)), StaticBounds::default());
    }

    #[test]
    fn cached_sphere_tests_agree_with_the_exact_predicate() {
        let mut r = crate::point_sets::SplitMix::new(8);
        let mut decided = 0;
        for k in 0..20000 {
            let (scale, off) = if k % 2 == 0 { (1.0, 0.0) } else { (1e-6, 1e3) };
            let mut q =
                || Vector3::new(off + scale * r.uniform(), off + scale * r.uniform(), off + scale * r.uniform());
            let (mut a, mut b, c, d, e) = (q(), q(), q(), q(), q());
            if D3::orient(&[&a, &b, &c, &d]) < 0.0 {
                std::mem::swap(&mut a, &mut b);
            }
            let (kc, pm) = D3::sphere_cofactors(&[&a, &b, &c, &d]);
            let f = sphere_test::<D3>(&kc, pm, &a, &e);
            let exact = -robust::insphere(c3(&a), c3(&b), c3(&c), c3(&d), c3(&e));
            assert!(f == 0.0 || f.signum() == exact.signum(), "case {k}");
            decided += (f != 0.0) as usize;
            let (a2, b2, c2_, d2) =
                (Vector2::new(a.x, a.y), Vector2::new(b.x, b.y), Vector2::new(c.x, c.y), Vector2::new(e.x, e.y));
            let (a2, b2) = if D2::orient(&[&a2, &b2, &c2_]) > 0.0 { (a2, b2) } else { (b2, a2) };
            let (kc, pm) = D2::sphere_cofactors(&[&a2, &b2, &c2_]);
            let f = sphere_test::<D2>(&kc, pm, &a2, &d2);
            let exact = robust::incircle(c2(&a2), c2(&b2), c2(&c2_), c2(&d2));
            assert!(f == 0.0 || f.signum() == exact.signum(), "2d case {k}");
        }
        assert!(decided > 15000, "the filter decides almost every random case ({decided})");
        let (a, b, c, d) = (
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
        );
        let (kc, pm) = D3::sphere_cofactors(&[&a, &b, &c, &d]);
        assert_eq!(sphere_test::<D3>(&kc, pm, &a, &Vector3::new(1.0, 1.0, 1.0)), 0.0, "co-spherical: defer");
        assert!(sphere_test::<D3>(&kc, pm, &a, &Vector3::new(0.2, 0.2, 0.2)) > 0.0);
    }

    #[test]
    fn facet_circle_tests_are_exact_on_the_boundary() {
        let (a, b) = (Vector2::new(0.0, 0.0), Vector2::new(2.0, 2.0));
        assert!(D2::inside_facet_circle(&[&a, &b], &Vector2::new(1.0, 1.0)));
        assert!(!D2::inside_facet_circle(&[&a, &b], &Vector2::new(2.0, 2.0)));
        assert!(!D2::inside_facet_circle(&[&a, &b], &Vector2::new(3.0, 3.0)));
        let (p, q, r) = (Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 1.0), Vector3::new(0.0, 1.0, 1.0));
        assert!(D3::inside_facet_circle(&[&p, &q, &r], &Vector3::new(0.5, 0.4, 1.0)));
        assert!(!D3::inside_facet_circle(&[&p, &q, &r], &Vector3::new(1.0, 1.0, 1.0)));
        assert!(!D3::inside_facet_circle(&[&p, &q, &r], &Vector3::new(2.0, 1.0, 1.0)));
        // Regression: a nearly collinear triangle whose floating-point normal is zero.
        let (a, b, c) =
            (Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.5, 0.4, 0.0), Vector3::new(0.4, 0.30000000000000004, 0.0));
        assert_eq!((b - a).cross(&(c - a)), Vector3::zeros());
        assert!(D3::inside_facet_circle(&[&a, &b, &c], &Vector3::new(0.30000000000000004, 0.1, 0.0)));
    }

    #[test]
    fn quality_is_one_for_regular_simplices_and_gradients_sum_to_zero() {
        let (a, b, c) = (Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(0.5, 3f64.sqrt() / 2.0));
        assert!((quality::<D2>(&[&a, &b, &c]) - 1.0).abs() < 1e-12);
        let s = [
            Vector3::new(1.0, 1.0, 1.0),
            Vector3::new(1.0, -1.0, -1.0),
            Vector3::new(-1.0, 1.0, -1.0),
            Vector3::new(-1.0, -1.0, 1.0),
        ];
        let r = [&s[0], &s[1], &s[2], &s[3]];
        let q = if D3::orient(&r) > 0.0 { quality::<D3>(&r) } else { quality::<D3>(&[r[1], r[0], r[2], r[3]]) };
        assert!((q - 1.0).abs() < 1e-12);
        let mut g = [Vector3::zeros(); 4];
        let vol = D3::shape_gradients(&r, &mut g);
        assert!((vol.abs() - 8.0 / 3.0).abs() < 1e-12);
        let sum = g.iter().fold(Vector3::zeros(), |a, b| a + b);
        assert!(sum.norm() < 1e-14);
        // grad N_i . (x_j - x_0) = delta_ij - delta_i0
        for (i, gi) in g.iter().enumerate().skip(1) {
            for j in 1..4 {
                let e = gi.dot(&(s[j] - s[0]));
                assert!((e - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    /// Near the largest doubles a sum of the filters' products can overflow to an infinity of
    /// the wrong sign while their bound stays finite: they defer there (and below `TINY`), and
    /// the exact path decides.
    #[test]
    fn the_filters_defer_on_coordinates_beyond_their_range() {
        for scale in [1e61, 1e100, 1e-61] {
            let v3 = |x: f64, y: f64, z: f64| Vector3::new(x, y, z) * scale;
            let (a, b, c, d) = (v3(0.0, 0.0, 0.0), v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0));
            let (inside, outside) = (v3(0.3, 0.3, 0.3), v3(2.0, 2.0, 2.0));
            assert_eq!(filters::orient3(&a, &b, &c, &d), 0.0, "{scale}");
            assert_eq!(filters::insphere(&a, &b, &c, &d, &inside), 0.0, "{scale}");
            assert!(D3::orient(&[&a, &b, &c, &d]) > 0.0);
            assert!(D3::insphere(&[&a, &b, &c, &d], &inside) > 0.0);
            assert!(D3::insphere(&[&a, &b, &c, &d], &outside) < 0.0);
            let v2 = |x: f64, y: f64| Vector2::new(x, y) * scale;
            let (p, q, r) = (v2(0.0, 0.0), v2(1.0, 0.0), v2(0.0, 1.0));
            assert_eq!(filters::orient2(&p, &q, &r), 0.0, "{scale}");
            assert_eq!(filters::incircle(&p, &q, &r, &v2(0.3, 0.3)), 0.0, "{scale}");
            assert!(D2::orient(&[&p, &q, &r]) > 0.0);
            assert!(D2::insphere(&[&p, &q, &r], &v2(0.3, 0.3)) > 0.0);
            assert!(D2::insphere(&[&p, &q, &r], &v2(2.0, 2.0)) < 0.0);
        }
    }
}
