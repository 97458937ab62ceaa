//! The finite-element mesh of one step: the simplices the alpha shape kept, their adjacency and
//! the boundary facets, all in particle indices.

use crate::math::{Dim, Vector, gather, quality};
use crate::particles::Flags;

/// "No element" (a boundary facet's outside).
pub const NO_ELEMENT: u32 = u32::MAX;

/// What lies beyond a boundary facet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum FacetKind {
    /// Every node of the facet is a wall node: the domain touches a wall here.
    Wall,
    /// Free surface (or an interface to an unmeshed region).
    Free,
    /// On a mirror plane (a symmetry plane): the domain continues as its mirror image there,
    /// so the facet is neither wall nor free surface.
    Mirror,
}

/// A plane normal to an axis across which the domain continues as its mirror image (a symmetry
/// plane, which a field declares): the mesh's boundary facets on it are not free surface, so
/// the rules for free surfaces (wall tips, free-surface flags) leave them alone.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MirrorPlane {
    /// The axis of its normal.
    pub axis: usize,
    /// Where it crosses that axis, in m.
    pub offset: f64,
    /// Only points inside this box (corners, one value per axis) lie on it: everywhere without
    /// one.
    pub within: Option<(Vec<f64>, Vec<f64>)>,
}

impl MirrorPlane {
    /// Whether `x` lies on the plane within `tol` (and inside its box).
    pub fn holds(&self, x: &[f64], tol: f64) -> bool {
        (x[self.axis] - self.offset).abs() <= tol
            && self.within.as_ref().is_none_or(|(lo, hi)| (0..lo.len()).all(|k| x[k] >= lo[k] && x[k] <= hi[k]))
    }
}

/// Whether the facet nodes `nodes` all lie on one of the mirror planes, within a quarter of
/// the spacing `h_at` gives at each node.
pub fn on_mirror<D: Dim>(
    nodes: &[u32],
    pts: &[D::Point],
    mirrors: &[MirrorPlane],
    h_at: impl Fn(usize) -> f64,
) -> bool {
    mirrors.iter().any(|m| nodes.iter().all(|&v| m.holds(pts[v as usize].coords(), 0.25 * h_at(v as usize))))
}

/// A facet on the boundary of the meshed domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct BoundaryFacet<D: Dim> {
    /// Facet nodes, ordered so that the outward normal follows the right-hand rule (2D: the
    /// domain lies to the left of the directed segment).
    pub nodes: D::Facet,
    /// The element owning the facet.
    pub element: u32,
    /// The local index (vertex of `element` opposite the facet).
    pub local: u8,
    /// Wall, free or mirror.
    pub kind: FacetKind,
}

/// Simplices with adjacency and boundary, over particle indices.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct Mesh<D: Dim> {
    /// Positively oriented simplices.
    pub elements: Vec<D::Simplex>,
    /// Element across the facet opposite vertex `i`, or [`NO_ELEMENT`].
    pub neighbors: Vec<D::Simplex>,
    /// Boundary facets.
    pub boundary: Vec<BoundaryFacet<D>>,
}

/// Vertices of the facet opposite local vertex `i`, ordered for an outward normal.
pub fn facet_of<D: Dim>(s: &D::Simplex, i: usize) -> D::Facet {
    let mut f = D::Facet::default();
    let mut m = 0;
    for j in 0..D::V {
        if j != i {
            f[m] = s[j];
            m += 1;
        }
    }
    if i % 2 == 1 {
        f.as_mut().swap(0, 1);
    }
    f
}

impl<D: Dim> Mesh<D> {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.elements.len()
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.elements.is_empty()
    }

    /// Signed measure (area or volume) of element `e` at positions `pts`.
    pub fn measure(&self, pts: &[D::Point], e: usize) -> f64 {
        element_measure::<D>(pts, &self.elements[e])
    }

    /// Total measure of the elements at positions `pts`.
    pub fn total_measure(&self, pts: &[D::Point]) -> f64 {
        total_measure::<D>(pts, &self.elements)
    }

    /// The radius-ratio quality of each element, in element order (0 for a flat or inverted
    /// one).
    pub fn qualities<'a>(&'a self, pts: &'a [D::Point]) -> impl Iterator<Item = f64> + 'a {
        self.elements.iter().map(move |s| {
            let mut r: [&D::Point; 4] = [&pts[s.as_ref()[0] as usize]; 4];
            gather::<D>(pts, s.as_ref(), &mut r);
            quality::<D>(&r[..D::V])
        })
    }

    /// Smallest and largest radius-ratio quality.
    pub fn quality_range(&self, pts: &[D::Point]) -> (f64, f64) {
        let (lo, hi) = self.qualities(pts).fold((f64::INFINITY, 0.0f64), |(lo, hi), q| (lo.min(q), hi.max(q)));
        if self.elements.is_empty() { (0.0, 0.0) } else { (lo, hi) }
    }

    /// Outward unit normal and measure of a boundary facet.
    pub fn facet_normal(&self, pts: &[D::Point], f: &BoundaryFacet<D>) -> (D::Point, f64) {
        facet_normal::<D>(pts, &f.nodes)
    }

    /// Elements around each node as compressed rows: `(offsets, elements)` with the elements of
    /// node `i` in `elements[offsets[i]..offsets[i + 1]]`.
    pub fn node_elements(&self, nodes: usize) -> (Vec<u32>, Vec<u32>) {
        node_elements::<D>(&self.elements, nodes)
    }

    /// Marks boundary, free-surface, isolated and interface particles (clearing old marks).
    pub fn update_flags(&self, flags: &mut [Flags], materials: &[u16]) {
        let derived = Flags::BOUNDARY | Flags::FREE_SURFACE | Flags::ISOLATED | Flags::INTERFACE;
        let mut in_element = vec![false; flags.len()];
        for f in flags.iter_mut() {
            f.remove(derived);
        }
        for s in &self.elements {
            let mut mat: Option<u16> = None;
            let mut mixed = false;
            for &v in s.as_ref() {
                in_element[v as usize] = true;
                if !flags[v as usize].contains(Flags::WALL) {
                    let m = materials[v as usize];
                    match mat {
                        None => mat = Some(m),
                        Some(x) if x != m => mixed = true,
                        _ => {}
                    }
                }
            }
            if mixed {
                for &v in s.as_ref() {
                    flags[v as usize].insert(Flags::INTERFACE);
                }
            }
        }
        // A facet on a mirror plane bounds the mesh but not the domain, which the mirror image
        // continues: its particles are interior for the alpha shape's boundary rules.
        for b in self.boundary.iter().filter(|b| b.kind != FacetKind::Mirror) {
            for &v in b.nodes.as_ref() {
                let f = &mut flags[v as usize];
                f.insert(Flags::BOUNDARY);
                if b.kind == FacetKind::Free && !f.contains(Flags::WALL) {
                    f.insert(Flags::FREE_SURFACE);
                }
            }
        }
        for (i, f) in flags.iter_mut().enumerate() {
            if !in_element[i] && !f.contains(Flags::WALL) {
                f.insert(Flags::ISOLATED);
            }
        }
    }
}

/// Elements around each node of `elements` as compressed rows (see [`Mesh::node_elements`]).
pub fn node_elements<D: Dim>(elements: &[D::Simplex], nodes: usize) -> (Vec<u32>, Vec<u32>) {
    incidence(elements.iter().map(|s| s.as_ref()), nodes)
}

/// The simplices around each of `nodes` nodes, the simplices given by their node lists, as
/// compressed rows `(offsets, simplices)` (a counting sort: ascending within a node).
pub fn incidence<'a>(simplices: impl Iterator<Item = &'a [u32]> + Clone, nodes: usize) -> (Vec<u32>, Vec<u32>) {
    let mut count = vec![0u32; nodes + 1];
    for s in simplices.clone() {
        for &v in s {
            count[v as usize + 1] += 1;
        }
    }
    for i in 0..nodes {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut list = vec![0u32; count[nodes] as usize];
    for (e, s) in simplices.enumerate() {
        for &v in s {
            list[fill[v as usize] as usize] = e as u32;
            fill[v as usize] += 1;
        }
    }
    (count, list)
}

/// Signed measure of a simplex of particle indices.
pub fn element_measure<D: Dim>(pts: &[D::Point], s: &D::Simplex) -> f64 {
    let mut r: [&D::Point; 4] = [&pts[0]; 4];
    gather::<D>(pts, s.as_ref(), &mut r);
    D::signed_measure(&r[..D::V])
}

/// Total signed measure of simplices.
pub fn total_measure<D: Dim>(pts: &[D::Point], elements: &[D::Simplex]) -> f64 {
    elements.iter().map(|s| element_measure::<D>(pts, s)).sum()
}

/// Outward unit normal (right-hand rule on the facet order) and measure of a facet.
pub fn facet_normal<D: Dim>(pts: &[D::Point], nodes: &D::Facet) -> (D::Point, f64) {
    let mut n = D::Point::zero();
    if D::N == 2 {
        let (a, b) = (pts[nodes[0] as usize], pts[nodes[1] as usize]);
        let t = b - a;
        n[0] = t[1];
        n[1] = -t[0];
    } else {
        let (a, b, c) = (pts[nodes[0] as usize], pts[nodes[1] as usize], pts[nodes[2] as usize]);
        let (u, v) = (b - a, c - a);
        n[0] = 0.5 * (u[1] * v[2] - u[2] * v[1]);
        n[1] = 0.5 * (u[2] * v[0] - u[0] * v[2]);
        n[2] = 0.5 * (u[0] * v[1] - u[1] * v[0]);
    }
    let m = n.length();
    (if m > 0.0 { n * (1.0 / m) } else { n }, m)
}
