use super::*;
use crate::math::{D2, D3};
use crate::point_sets::{SplitMix, lattice, pfem_step, spacing, uniform};
use nalgebra::{Vector2, Vector3};

thread_local! {
    /// Builds on this thread skip the static filters (to compare with them on).
    pub(super) static STATIC_FILTERS_OFF: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// A build with the static filters, and one without: the same cells, in the same slots, and
/// the same counters, on sets whose tests are hard for filters (exact lattices and lattices a
/// few ulps off, co-circular and co-spherical points) and on a box of unequal extents far from
/// the origin, without and with a frame.
#[test]
fn static_filters_change_no_tessellation() {
    fn compare<D: Dim>(pts: &[D::Point], what: &str) {
        assert!(static_bounds::<D>(pts).insphere.is_finite(), "{what}: the filters apply");
        for frame in [None, Some(2.0)] {
            let options = Options { frame, ..Options::default() };
            let on = Delaunay::<D>::with_options(pts, options).unwrap();
            STATIC_FILTERS_OFF.with(|off| off.set(true));
            let off = Delaunay::<D>::with_options(pts, options);
            STATIC_FILTERS_OFF.with(|off| off.set(false));
            let off = off.unwrap();
            let first_difference = (0..on.cells.len().max(off.cells.len()))
                .find(|&c| on.cells.get(c).map(|x| (x.v, x.n)) != off.cells.get(c).map(|x| (x.v, x.n)));
            assert_eq!(first_difference, None, "{what} {frame:?}: cells differ from this slot on");
            assert_eq!((on.counters(), on.duplicates()), (off.counters(), off.duplicates()), "{what} {frame:?}");
        }
    }
    let mut r = SplitMix::new(5);
    // Up to 4 units in the last place either way (0 stays 0).
    let mut ulps = |x: f64| x * (1.0 + ((r.uniform() * 9.0).floor() - 4.0) * f64::EPSILON);
    for d in [2, 3] {
        let n = if d == 2 { 4000 } else { 1500 };
        let sets: Vec<(&str, f64, f64)> =
            vec![("random", -1.0, 0.0), ("exact lattice", 0.0, 0.0), ("lattice few ulps off", 0.0, 1.0)];
        for (what, jitter, off) in sets {
            if d == 2 {
                let mut p = if jitter < 0.0 { uniform::<D2>(n, 3) } else { lattice::<D2>(n, jitter, 3) };
                if off > 0.0 {
                    p.iter_mut().for_each(|q| (q.x, q.y) = (ulps(q.x), ulps(q.y)));
                }
                compare::<D2>(&p, what);
                // Unequal extents, far from the origin.
                let far: Vec<_> = p.iter().map(|q| Vector2::new(1e4 + 30.0 * q.x, -7.0 + 0.01 * q.y)).collect();
                compare::<D2>(&far, what);
            } else {
                let mut p = if jitter < 0.0 { uniform::<D3>(n, 3) } else { lattice::<D3>(n, jitter, 3) };
                if off > 0.0 {
                    p.iter_mut().for_each(|q| (q.x, q.y, q.z) = (ulps(q.x), ulps(q.y), ulps(q.z)));
                }
                compare::<D3>(&p, what);
                let far: Vec<_> = p.iter().map(|q| Vector3::new(1e4 + 30.0 * q.x, -7.0 + 0.01 * q.y, q.z)).collect();
                compare::<D3>(&far, what);
            }
        }
    }
}

#[test]
fn a_frame_margin_must_be_positive_and_finite() {
    let p = uniform::<D2>(50, 1);
    for margin in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = Delaunay::<D2>::with_options(&p, Options { frame: Some(margin), ..Options::default() });
        assert!(matches!(e, Err(DelaunayError::BadFrame { .. })), "{margin}");
    }
}

fn certify<D: Dim>(pts: &[D::Point], t: &Delaunay<D>) {
    t.validate(pts).unwrap();
    if pts.len() <= 1500 {
        t.check_empty_spheres().unwrap();
    }
}

fn build_and_certify<D: Dim>(pts: &[D::Point]) -> Delaunay<D> {
    let t = Delaunay::<D>::new(pts).unwrap();
    certify(pts, &t);
    t
}

#[test]
fn random_clouds_2d_and_3d() {
    for seed in 0..5 {
        let p2 = uniform::<D2>(800, seed);
        let t = build_and_certify::<D2>(&p2);
        assert!((t.hull_measure() - 1.0).abs() < 0.05);
        let p3 = uniform::<D3>(600, seed);
        build_and_certify::<D3>(&p3);
    }
}

#[test]
fn exact_lattices_are_tessellated_exactly() {
    // Co-circular / co-spherical everywhere: the hull area is exactly covered.
    let p2 = lattice::<D2>(900, 0.0, 1);
    let t = build_and_certify::<D2>(&p2);
    let side = 30.0f64;
    let expect = ((side - 1.0) / side).powi(2);
    assert!((t.hull_measure() - expect).abs() < 1e-12);
    assert_eq!(t.simplex_count(), 2 * 29 * 29);
    let p3 = lattice::<D3>(512, 0.0, 1);
    let t3 = build_and_certify::<D3>(&p3);
    let expect3 = (7.0f64 / 8.0).powi(3);
    assert!((t3.hull_measure() - expect3).abs() < 1e-12);
}

#[test]
fn collinear_and_coplanar_wall_rows() {
    // A wall of collinear rows plus a few interior points, in 2D.
    let mut p: Vec<_> = (0..50).map(|i| D2::point(&[i as f64 * 0.02, 0.0])).collect();
    p.extend((0..50).map(|i| D2::point(&[0.0, i as f64 * 0.02 + 0.02])));
    p.extend((0..50).map(|i| D2::point(&[1.0, i as f64 * 0.02])));
    p.push(D2::point(&[0.5, 0.5]));
    build_and_certify::<D2>(&p);
    // Coplanar floors in 3D with points on the same plane as hull facets.
    let mut q = Vec::new();
    for i in 0..12 {
        for j in 0..12 {
            q.push(D3::point(&[i as f64 * 0.1, j as f64 * 0.1, 0.0]));
            q.push(D3::point(&[i as f64 * 0.1, 0.0, j as f64 * 0.1]));
        }
    }
    q.push(D3::point(&[0.4, 0.4, 0.4]));
    build_and_certify::<D3>(&q);
}

#[test]
fn duplicates_are_skipped_or_rejected_and_near_duplicates_are_exact() {
    let mut p = uniform::<D2>(300, 7);
    let dup = p[10];
    p.push(dup);
    p.push(p[20]);
    let t = build_and_certify::<D2>(&p);
    assert_eq!(t.duplicates().len(), 2);
    let e = Delaunay::<D2>::with_policy(&p, Duplicates::Reject).unwrap_err();
    assert!(matches!(e, DelaunayError::Duplicate { .. }), "{e}");
    // Near duplicates: one ulp apart.
    let mut q = uniform::<D3>(300, 9);
    for k in 0..20 {
        let mut r = q[k];
        r[0] = f64::from_bits(r[0].to_bits() + 1);
        q.push(r);
    }
    let t3 = build_and_certify::<D3>(&q);
    assert!(t3.duplicates().is_empty());
}

#[test]
fn clouds_at_extreme_scales_are_tessellated_exactly() {
    // Products of five coordinates under- or overflow there, so the adaptive predicates round
    // (a lattice scaled by 1e-300 was "collinear", a jittered cloud scaled by 1e150 had
    // inverted tetrahedra, and one scaled by 1e300 ended in a panic of the walk).
    for scale in [1e-300, 1e-150, 1e150, 1e300] {
        for jitter in [0.0, 0.25] {
            let p2: Vec<_> = lattice::<D2>(144, jitter, 3).iter().map(|p| p * scale).collect();
            build_and_certify::<D2>(&p2);
            let p3: Vec<_> = lattice::<D3>(125, jitter, 3).iter().map(|p| p * scale).collect();
            build_and_certify::<D3>(&p3);
        }
    }
    // Magnitudes some sixty decimal orders apart in one cloud.
    let mut p3 = lattice::<D3>(125, 0.25, 4);
    p3.extend([D3::point(&[1e30, 0.5, 0.5]), D3::point(&[-1e30, 0.5, 0.5]), D3::point(&[0.5, 1e-30, 0.5])]);
    build_and_certify::<D3>(&p3);
    let mut p2 = lattice::<D2>(144, 0.25, 4);
    p2.extend([D2::point(&[1e30, 0.5]), D2::point(&[0.5, -1e30])]);
    build_and_certify::<D2>(&p2);
}

/// A typical step of a framed lattice of `n` points scaled by `scale`, repaired with `policy`
/// and certified.
fn framed_repair_at_scale<D: Dim>(n: usize, scale: f64, policy: RepairPolicy) {
    let mut p0 = lattice::<D>(n, 0.3, 5);
    for p in &mut p0 {
        for k in 0..D::N {
            p[k] *= scale;
        }
    }
    let p1 = pfem_step::<D>(&p0, spacing::<D>(n) * scale, 0.1, 0.3, 6);
    let mut t = Delaunay::<D>::with_options(&p0, Options { frame: Some(0.5), ..Options::default() }).unwrap();
    t.repair_with(&p1, policy).unwrap();
    certify(&p1, &t);
}

#[test]
fn framed_repairs_at_extreme_scales_are_exact() {
    // At 1e-300 the squared displacements are zero, and the repair once pulled the frame's
    // corners back as if they had moved (a panic on their missing caller's index).
    for scale in [1e-300, 1e300] {
        for policy in [RepairPolicy::local_only(), RepairPolicy::default()] {
            framed_repair_at_scale::<D3>(343, scale, policy);
            framed_repair_at_scale::<D2>(400, scale, policy);
        }
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let nan = vec![D2::point(&[0.0, 0.0]), D2::point(&[f64::NAN, 1.0]), D2::point(&[1.0, 0.0])];
    assert!(matches!(Delaunay::<D2>::new(&nan), Err(DelaunayError::NonFinite { index: 1, .. })));
    let inf = vec![D3::point(&[0.0, 0.0, f64::INFINITY]); 5];
    assert!(matches!(Delaunay::<D3>::new(&inf), Err(DelaunayError::NonFinite { index: 0, .. })));
    let few = vec![D3::point(&[0.0, 0.0, 0.0]), D3::point(&[1.0, 0.0, 0.0]), D3::point(&[0.0, 1.0, 0.0])];
    assert!(matches!(Delaunay::<D3>::new(&few), Err(DelaunayError::TooFewPoints { needed: 4, got: 3, .. })));
    let line: Vec<_> = (0..100).map(|i| D2::point(&[i as f64, 2.0 * i as f64])).collect();
    let e = Delaunay::<D2>::new(&line).unwrap_err();
    assert!(matches!(e, DelaunayError::Degenerate { what: "collinear", .. }), "{e}");
    let plane: Vec<_> = (0..100).map(|i| D3::point(&[(i % 10) as f64, (i / 10) as f64, 1.0])).collect();
    assert!(matches!(Delaunay::<D3>::new(&plane), Err(DelaunayError::Degenerate { what: "coplanar", .. })));
    let same = vec![D2::point(&[1.0, 1.0]); 10];
    assert!(matches!(Delaunay::<D2>::new(&same), Err(DelaunayError::Degenerate { what: "coincident", .. })));
}

fn repair_case<D: Dim>(n: usize, jitter: f64, shear: f64, seed: u64) -> RepairReport {
    let p0 = lattice::<D>(n, 0.3, seed);
    let mut t = Delaunay::<D>::new(&p0).unwrap();
    let h = spacing::<D>(p0.len());
    let p1 = pfem_step::<D>(&p0, h, jitter, shear, seed + 1);
    let r = t.repair_with(&p1, RepairPolicy::local_only()).unwrap();
    certify(&p1, &t);
    // Same vertex set as a fresh build and the same covered measure.
    let fresh = Delaunay::<D>::new(&p1).unwrap();
    assert!((t.hull_measure() - fresh.hull_measure()).abs() < 1e-9);
    r
}

#[test]
fn repair_after_typical_step_2d_and_3d() {
    let r2 = repair_case::<D2>(2000, 0.1, 0.3, 3);
    assert!(!r2.full_rebuild, "{r2:?}");
    let r3 = repair_case::<D3>(1500, 0.1, 0.3, 3);
    assert!(!r3.full_rebuild, "{r3:?}");
}

/// The vertices a repair relocates go back in with walks that start next to where they were:
/// a few steps each, where from the last reinsertion along their curve (several spacings away)
/// the walks of this 2D case took 20 steps per vertex.
#[test]
fn relocated_vertices_walk_from_a_former_neighbour() {
    let p0 = uniform::<D2>(20_000, 1);
    let p1 = pfem_step::<D2>(&p0, spacing::<D2>(p0.len()), 0.1, 0.3, 7);
    let mut t = Delaunay::<D2>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    let before = t.counters().walk_steps;
    let r = t.repair(&p1).unwrap();
    certify(&p1, &t);
    assert!(r.relocated > 100 && !r.full_rebuild, "{r:?}");
    let per_vertex = (t.counters().walk_steps - before) as f64 / r.relocated as f64;
    // Measured: 3.9 steps per relocated vertex (19.9 from the curve's last insertion; the test
    // fails without the hint).
    assert!(per_vertex < 6.0, "{per_vertex} walk steps per relocated vertex ({r:?})");
}

/// A repair to the positions the tessellation already has returns at once, unchanged; the
/// step after it (which reuses its buffers) is exact.
fn unmoved_then_moved<D: Dim>(n: usize) {
    let p0 = lattice::<D>(n, 0.3, 5);
    let mut t = Delaunay::<D>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    let before: Vec<_> = t.simplices().collect();
    assert_eq!(t.repair(&p0).unwrap(), RepairReport::default());
    assert_eq!(t.simplices().collect::<Vec<_>>(), before);
    let p1 = pfem_step::<D>(&p0, spacing::<D>(p0.len()), 0.1, 0.3, 6);
    let r = t.repair_with(&p1, RepairPolicy::local_only()).unwrap();
    assert!(r.relocated > 0 && !r.full_rebuild, "{r:?}");
    certify(&p1, &t);
    // And back: every point moved again, to where it started.
    t.repair(&p0).unwrap();
    certify(&p0, &t);
}

#[test]
fn a_repair_without_motion_changes_nothing() {
    unmoved_then_moved::<D2>(3000);
    unmoved_then_moved::<D3>(2000);
}

#[test]
fn a_sheared_3d_lattice_moves_one_vertex_per_inverted_sliver_part_way_back() {
    // Half a spacing of smooth shear inverts a few slivers of a jittered 3D lattice.
    let p0 = lattice::<D3>(8000, 0.25, 1);
    let mut t = Delaunay::<D3>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    let p1 = pfem_step::<D3>(&p0, spacing::<D3>(p0.len()), 0.0, 0.5, 7);
    let r = t.repair(&p1).unwrap();
    // Each goes by one vertex moved part way back, then relocated. All the way back, the first
    // vertex inverted cells of its star whose other vertices had moved with it, which sent
    // theirs back too: 372 vertices were relocated.
    assert!(!r.full_rebuild && r.inverted > 0 && r.relocated <= r.inverted, "{r:?}");
    // Locally Delaunay everywhere (exact); too many points for the all-pairs empty-sphere
    // check, which the next test makes.
    certify(&p1, &t);
}

#[test]
fn vertices_moved_part_way_and_all_the_way_back_leave_an_exact_tessellation() {
    // Jitter and shear, 2D and 3D, with and without a frame (a frameless hull's vertices go all
    // the way back, next to interior ones moved part way): every repair exactly Delaunay, the
    // frameless 3D ones the fresh tessellation itself. Cells left inverted with all their
    // vertices back, whose part-way vertices then go all the way, occur 80 times here (counted
    // once with a print in that branch).
    let mut part_and_all = 0;
    for seed in 0..6 {
        for frame in [None, Some(2.0)] {
            let opts = Options { frame, ..Options::default() };
            let p0 = lattice::<D2>(1200, 0.25, seed);
            let p1 = pfem_step::<D2>(&p0, spacing::<D2>(p0.len()), 0.15, 0.5, seed + 10);
            let mut t = Delaunay::<D2>::with_options(&p0, opts).unwrap();
            let r = t.repair_with(&p1, RepairPolicy::local_only()).unwrap();
            certify(&p1, &t);
            assert!(!r.full_rebuild, "{r:?}");
            let q0 = lattice::<D3>(1000, 0.25, seed);
            let q1 = pfem_step::<D3>(&q0, spacing::<D3>(q0.len()), 0.05, 0.5, seed + 10);
            let mut t3 = Delaunay::<D3>::with_options(&q0, opts).unwrap();
            let r3 = t3.repair_with(&q1, RepairPolicy::local_only()).unwrap();
            certify(&q1, &t3);
            if frame.is_none() {
                // Unique (perturbed) and with the same hull: the fresh tessellation itself.
                let fresh = Delaunay::<D3>::new(&q1).unwrap();
                assert_eq!(tetrahedra_by_coordinates(&q1, &t3), tetrahedra_by_coordinates(&q1, &fresh));
            }
            part_and_all += (r.relocated > 0 && r3.relocated > 0) as usize;
        }
    }
    assert!(part_and_all > 0, "the cases relocate vertices");
}

#[test]
fn default_policy_rebuilds_when_relocation_would_cost_more() {
    let p0 = lattice::<D3>(1000, 0.3, 2);
    let mut t = Delaunay::<D3>::new(&p0).unwrap();
    let p1 = pfem_step::<D3>(&p0, spacing::<D3>(p0.len()), 0.3, 0.0, 3);
    let r = t.repair(&p1).unwrap();
    assert!(r.full_rebuild && r.relocated == 0 && r.inverted > 0, "gives up before relocating: {r:?}");
    certify(&p1, &t);
    // A gentle smooth motion is repaired by flips alone.
    let p2 = pfem_step::<D3>(&p1, spacing::<D3>(p0.len()), 0.0, 0.3, 4);
    let r2 = t.repair(&p2).unwrap();
    assert!(!r2.full_rebuild, "{r2:?}");
    certify(&p2, &t);
}

#[test]
fn a_3d_repair_gives_up_on_a_sample_of_its_cells_and_rebuilds_within_its_frame() {
    let p0 = lattice::<D3>(40_000, 0.25, 3);
    let mut t = Delaunay::<D3>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    let p1 = pfem_step::<D3>(&p0, spacing::<D3>(p0.len()), 0.3, 0.3, 4);
    // Counted over every cell: a policy under which the sample never gives up (and nothing
    // may be relocated, so the full count is followed by a rebuild at once).
    let count_all = RepairPolicy { max_relocated_share: 0.0, max_inverted_share_3d: 1.0 };
    let inverted = t.clone().repair_with(&p1, count_all).unwrap().inverted;
    let allowed = RepairPolicy::default().max_inverted_share_3d * p0.len() as f64;
    assert!(inverted as f64 > 2.0 * allowed, "the step must clearly exceed the policy: {inverted}");
    let r = t.repair(&p1).unwrap();
    assert!(r.full_rebuild && r.relocated == 0, "{r:?}");
    // Estimated from every 64th cell, and close to the count.
    assert!(r.estimated, "{r:?}");
    let err = (r.inverted as f64 - inverted as f64).abs() / inverted as f64;
    assert!(err < 0.15, "estimated {} inverted, counted {inverted}", r.inverted);
    assert!(t.has_frame());
    certify(&p1, &t);
    // The rebuilt tessellation (ids of its own) repairs the next step.
    let p2 = pfem_step::<D3>(&p1, spacing::<D3>(p0.len()), 0.0, 0.2, 5);
    t.repair(&p2).unwrap();
    certify(&p2, &t);
}

#[test]
fn a_framed_repair_that_gives_up_with_fewer_than_a_simplex_of_points_keeps_them() {
    // Two of four points removed: the two left cannot be tessellated on their own, so the
    // rebuild takes the frame's corners as points.
    let p0 = vec![D2::point(&[0.0, 0.0]), D2::point(&[1.0, 0.0]), D2::point(&[0.0, 1.0]), D2::point(&[1.0, 1.0])];
    let mut t = Delaunay::<D2>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    t.remove_vertex(2).unwrap();
    t.remove_vertex(3).unwrap();
    // The two points swap places: every cell between them and the frame inverts.
    let mut p1 = p0.clone();
    p1.swap(0, 1);
    let no_relocation = RepairPolicy { max_relocated_share: 0.0, ..RepairPolicy::default() };
    let r = t.repair_with(&p1, no_relocation).unwrap();
    assert!(r.full_rebuild && r.inverted > 0, "{r:?}");
    assert!(t.is_vertex(0) && t.is_vertex(1) && !t.is_vertex(2) && !t.is_vertex(3));
    t.validate(&p1).unwrap();
}

#[test]
fn repair_survives_large_motion() {
    // Motion of a whole spacing: many inversions; still exactly Delaunay.
    for seed in 0..3 {
        repair_case::<D2>(600, 0.8, 1.0, seed);
        repair_case::<D3>(400, 0.6, 1.0, seed);
    }
}

#[test]
fn insert_and_remove_vertices_keep_delaunay() {
    let mut p = uniform::<D3>(400, 5);
    let mut t = Delaunay::<D3>::new(&p).unwrap();
    let mut r = SplitMix::new(11);
    for _ in 0..50 {
        p.push(D3::point(&[r.uniform(), r.uniform(), r.uniform()]));
        t.insert(&p, (p.len() - 1) as u32).unwrap();
    }
    certify(&p, &t);
    for v in (0..400).step_by(9) {
        t.remove_vertex(v).unwrap();
        assert!(!t.is_vertex(v));
    }
    certify(&p, &t);
    let mut q = lattice::<D2>(400, 0.0, 1);
    let mut t2 = Delaunay::<D2>::new(&q).unwrap();
    for v in (0..400).step_by(7) {
        t2.remove_vertex(v).unwrap();
    }
    certify(&q, &t2);
    q.push(D2::point(&[0.5, 0.5]));
    t2.insert(&q, (q.len() - 1) as u32).unwrap();
    certify(&q, &t2);
}

/// A 3D cavity whose boundary has more vertices than the directed-edge matrix has small ids
/// (31) is linked by the ridge table instead: the centre of points on a sphere conflicts with
/// nearly every cell, and its star (the cavity's boundary) spans the sphere, 40 or 200
/// vertices. Without the fallback, or with its limit past the matrix, the links break.
#[test]
fn a_3d_cavity_of_over_31_boundary_vertices_is_linked_by_the_ridge_table() {
    for n in [40, 200] {
        let mut r = SplitMix::new(3);
        let mut p: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                loop {
                    let q = Vector3::new(2.0 * r.uniform() - 1.0, 2.0 * r.uniform() - 1.0, 2.0 * r.uniform() - 1.0);
                    let norm = q.norm();
                    if norm > 0.1 && norm <= 1.0 {
                        break q / norm;
                    }
                }
            })
            .collect();
        let mut t = Delaunay::<D3>::new(&p).unwrap();
        certify(&p, &t);
        p.push(Vector3::zeros());
        p.push(Vector3::new(0.0, 0.0, 0.97));
        let centre = n as u32;
        for v in [centre, centre + 1] {
            t.insert(&p, v).unwrap();
            certify(&p, &t);
        }
        let mut star = Vec::new();
        t.star(centre, &mut star);
        let mut around: Vec<u32> = star.iter().flat_map(|&c| t.cell(c)).filter(|&w| w != INF && w != centre).collect();
        around.sort_unstable();
        around.dedup();
        assert!(around.len() > 31, "{n} points: the centre's star spans the sphere: {} vertices", around.len());
    }
}

/// A 2D cavity whose boundary has more than 16 edges is linked by the scan of open ridges
/// instead of the cycle's comparisons: the centre of points on a circle conflicts with every
/// triangle.
#[test]
fn a_2d_cavity_of_over_16_boundary_edges_is_linked_by_the_scan() {
    for n in [12, 17, 40] {
        let mut p: Vec<Vector2<f64>> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + 0.1 * (k % 3) as f64) / n as f64;
                Vector2::new(a.cos(), a.sin())
            })
            .collect();
        let mut t = Delaunay::<D2>::new(&p).unwrap();
        certify(&p, &t);
        p.push(Vector2::zeros());
        t.insert(&p, n as u32).unwrap();
        certify(&p, &t);
        let mut star = Vec::new();
        t.star(n as u32, &mut star);
        let finite = star.iter().filter(|&&c| t.is_finite_cell(c)).count();
        assert_eq!(finite, n, "the centre's star is a fan over the whole circle");
    }
}

#[test]
fn regression_3d_repair_with_hull_motion() {
    // Found by proptest: a small degenerate 3D cloud jittered by 0.069.
    let raw: Vec<[f64; 3]> = vec![
        [0.0, 0.30000000000000004, 0.2],
        [0.30000000000000004, 0.1, 0.1],
        [0.1, 0.5, 0.2],
        [0.2, 0.2, 0.0],
        [0.2, 0.0, 0.1],
        [0.2, 0.2, 0.1],
        [0.0, 0.1, 0.0],
        [0.1, 0.4, 0.0],
        [0.1, 0.5, 0.30000000000000004],
        [0.1, 0.1, 0.2],
        [0.2, 0.0, 0.30000000000000004],
        [0.0, 0.0, 0.5],
        [0.4, 0.1, 0.30000000000000004],
        [0.0, 0.0, 0.0],
        [0.30000000000000004, 0.2, 0.4],
        [0.1, 0.2, 0.2],
        [0.2, 0.0, 0.1],
        [0.4, 0.4, 0.5],
        [0.0, 0.2, 0.2],
        [0.4, 0.2, 0.30000000000000004],
        [0.1, 0.2, 0.4],
        [0.0, 0.4, 0.4],
        [0.1, 0.0, 0.0],
        [0.0, 0.2, 0.1],
        [0.1, 0.0, 0.30000000000000004],
        [0.1, 0.1, 0.2],
        [0.1, 0.4, 0.0],
        [0.0, 0.2, 0.4],
        [0.2, 0.1, 0.30000000000000004],
        [0.2, 0.4, 0.1],
        [0.2, 0.4, 0.5],
        [0.1, 0.30000000000000004, 0.1],
        [0.30000000000000004, 0.2, 0.2],
        [0.0, 0.4, 0.0],
        [0.0, 0.5, 0.2],
        [0.5, 0.1, 0.5],
        [0.0, 0.4, 0.5],
        [0.2, 0.0, 0.2],
    ];
    let mut pts: Vec<_> = raw.iter().map(|c| D3::point(c)).collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
    pts.dedup();
    let mut t = Delaunay::<D3>::new(&pts).unwrap();
    let mut r = SplitMix::new(971);
    let moved: Vec<_> = pts
        .iter()
        .map(|p| {
            let mut q = *p;
            for k in 0..3 {
                q[k] += 0.06937901937024431 * r.symmetric();
            }
            q
        })
        .collect();
    let rep = t.repair_with(&moved, RepairPolicy::local_only()).unwrap();
    let fresh = Delaunay::<D3>::new(&moved).unwrap();
    assert!(rep.inverted > 0, "{rep:?}");
    certify(&moved, &t);
    assert!((t.hull_measure() - fresh.hull_measure()).abs() < 1e-12);
    assert!(t.debug_hull_convex(&t.pos).is_none());
}

#[test]
fn a_frame_fixes_the_hull_and_leaves_small_cells_unchanged() {
    let p0 = lattice::<D2>(900, 0.3, 5);
    let framed = Delaunay::<D2>::with_options(&p0, Options { frame: Some(2.0), ..Options::default() }).unwrap();
    certify(&p0, &framed);
    let plain = Delaunay::<D2>::new(&p0).unwrap();
    // Every cell with a small circumradius is in both.
    let small = |t: &Delaunay<D2>| {
        let mut v: Vec<[u32; 3]> = t
            .simplices()
            .filter(|(_, s)| {
                let r: Vec<_> = s.iter().map(|&v| &p0[v as usize]).collect();
                crate::math::circumradius::<D2>(&r) < 0.2
            })
            .map(|(_, mut s)| {
                s.sort_unstable();
                s
            })
            .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(small(&framed), small(&plain));
    // A smooth motion of every point, hull included, is repaired without relocations.
    let mut t = framed.clone();
    let p1 = pfem_step::<D2>(&p0, spacing::<D2>(p0.len()), 0.0, 0.3, 1);
    let r = t.repair(&p1).unwrap();
    assert!(!r.full_rebuild && r.relocated <= r.inverted, "{r:?}");
    certify(&p1, &t);
    // Points leaving the frame's safe box: rebuilt with a new frame.
    let far: Vec<_> = p1.iter().map(|p| p * 5.0).collect();
    let r = t.repair(&far).unwrap();
    assert!(r.full_rebuild);
    certify(&far, &t);
    assert!(t.has_frame());
}

/// The tetrahedra of `t` as sorted coordinate tuples (independent of point order and ids).
fn tetrahedra_by_coordinates(pts: &[<D3 as Dim>::Point], t: &Delaunay<D3>) -> Vec<[[u64; 3]; 4]> {
    let key = |i: u32| -> [u64; 3] { pts[i as usize].map(|c| c.to_bits()).into() };
    let mut out: Vec<[[u64; 3]; 4]> = t
        .simplices()
        .map(|(_, s)| {
            let mut k = s.map(key);
            k.sort_unstable();
            k
        })
        .collect();
    out.sort_unstable();
    out
}

#[test]
fn a_3d_lattice_has_one_tessellation_whatever_the_insertion_order() {
    // Every cube of the lattice has eight co-spherical corners: without the symbolic
    // perturbation which of its Delaunay tessellations came out depended on the order.
    let pts = lattice::<D3>(216, 0.0, 1);
    let reference = tetrahedra_by_coordinates(&pts, &build_and_certify::<D3>(&pts));
    for seed in [2u64, 3, 4] {
        let mut order: Vec<usize> = (0..pts.len()).collect();
        let mut rng = SplitMix::new(seed);
        for i in (1..order.len()).rev() {
            order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
        }
        let shuffled: Vec<_> = order.iter().map(|&i| pts[i]).collect();
        let t = build_and_certify::<D3>(&shuffled);
        assert_eq!(tetrahedra_by_coordinates(&shuffled, &t), reference, "seed {seed}");
    }
}

#[test]
fn removing_a_3d_lattice_vertex_rebuilds_only_its_star() {
    // The local rebuild needs the small tessellation of the star's points to agree with the
    // big one on the star's boundary, which the perturbation makes unique on the lattice.
    let pts = lattice::<D3>(343, 0.0, 1);
    let mut t = build_and_certify::<D3>(&pts);
    let centre = D3::point(&[0.5, 0.5, 0.5]);
    let v = (0..pts.len()).min_by(|&a, &b| (pts[a] - centre).norm().total_cmp(&(pts[b] - centre).norm())).unwrap();
    assert!(!t.remove_vertex(v as u32).unwrap(), "fell back to a full rebuild");
    certify(&pts, &t);
    assert!(!t.is_vertex(v as u32));
}

#[test]
fn removing_2d_vertices_by_flips_leaves_the_tessellation_of_the_rest() {
    // Points in general position have one Delaunay triangulation: after removing every third
    // vertex (by flips where they can go so, hull vertices from a fresh tessellation of their
    // star), the triangles must be exactly those of a build over the remaining points.
    let pts = uniform::<D2>(3000, 17);
    let mut t = build_and_certify::<D2>(&pts);
    let gone: Vec<u32> = (0..pts.len() as u32).step_by(3).collect();
    for &v in &gone {
        assert!(!t.remove_vertex(v).unwrap(), "vertex {v}: fell back to a full rebuild");
    }
    // Measured: 988 of the 1000 by flips, the others on the hull.
    let by_flips = t.counters().removed_by_flips;
    assert!(by_flips >= 950, "only {by_flips} of 1000 removed by flips");
    t.validate(&pts).unwrap();
    assert!(t.is_locally_delaunay());
    let rest: Vec<u32> = (0..pts.len() as u32).filter(|v| !gone.contains(v)).collect();
    let sub: Vec<_> = rest.iter().map(|&v| pts[v as usize]).collect();
    let fresh = Delaunay::<D2>::new(&sub).unwrap();
    let sorted = |mut s: [u32; 3]| {
        s.sort_unstable();
        s
    };
    let mut ours: Vec<[u32; 3]> = t.simplices().map(|(_, s)| sorted(s)).collect();
    let mut theirs: Vec<[u32; 3]> = fresh.simplices().map(|(_, s)| sorted(s.map(|i| rest[i as usize]))).collect();
    ours.sort_unstable();
    theirs.sort_unstable();
    assert_eq!(ours, theirs);
}

#[test]
fn removing_2d_lattice_vertices_by_flips_keeps_the_empty_circles() {
    // An exact lattice: every vertex's neighbours are co-circular in fours, so flips stop half
    // way at some (no edge flippable) and the star's fresh tessellation finishes them; the
    // result must still be exactly Delaunay. Measured: 85 of the 180 removed by flips, 55
    // stopped half way, the rest on the hull.
    let pts = lattice::<D2>(900, 0.0, 1);
    let mut t = build_and_certify::<D2>(&pts);
    for v in (0..pts.len() as u32).step_by(5) {
        assert!(!t.remove_vertex(v).unwrap(), "vertex {v}: fell back to a full rebuild");
        assert!(!t.is_vertex(v));
    }
    certify(&pts, &t);
    let by_flips = t.counters().removed_by_flips;
    println!("{by_flips} of 180 lattice vertices removed by flips");
    assert!(by_flips > 0);
}

/// The triangles of `t` as sorted vertex triples (the caller's ids).
fn triangles(t: &Delaunay<D2>) -> Vec<[u32; 3]> {
    let mut out: Vec<[u32; 3]> = t
        .simplices()
        .map(|(_, mut s)| {
            s.sort_unstable();
            s
        })
        .collect();
    out.sort_unstable();
    out
}

#[test]
fn an_order_seed_picks_another_delaunay_mesh_of_a_2d_lattice_and_renumbers_a_3d_one() {
    // (That seed 0 keeps the order every build has had is checked in spatial_sort.)
    let p2 = lattice::<D2>(900, 0.0, 1);
    let default = Delaunay::<D2>::new(&p2).unwrap();
    let seeded = |seed| Delaunay::<D2>::with_options(&p2, Options { order_seed: seed, ..Options::default() }).unwrap();
    // Other seeds: exactly Delaunay, the same count and area, other diagonals.
    for seed in [1u64, 2] {
        let t = seeded(seed);
        certify(&p2, &t);
        assert_eq!(t.simplex_count(), default.simplex_count());
        assert!((t.hull_measure() / default.hull_measure() - 1.0).abs() < 1e-12);
        let (a, b) = (triangles(&t), triangles(&default));
        let common = a.iter().filter(|x| b.binary_search(x).is_ok()).count();
        assert!(common < a.len() * 9 / 10, "seed {seed}: {common} of {} triangles as with seed 0", a.len());
    }
    // In 3D the symbolic perturbation decides the ties: the same tetrahedra, numbered otherwise.
    let p3 = lattice::<D3>(1331, 0.0, 1);
    let d3 = Delaunay::<D3>::new(&p3).unwrap();
    let t3 = Delaunay::<D3>::with_options(&p3, Options { order_seed: 7, ..Options::default() }).unwrap();
    certify(&p3, &t3);
    assert_eq!(tetrahedra_by_coordinates(&p3, &t3), tetrahedra_by_coordinates(&p3, &d3));
    assert!(t3.simplices().map(|(_, s)| s).ne(d3.simplices().map(|(_, s)| s)), "the cells are numbered otherwise");
}

/// Every 2-3 and 3-2 flip the geometry allows in a 3D tessellation whose points then moved
/// (without and with a frame; ghosts are outer neighbours only, since a hull's convexity allows
/// no flip of a ghost), done in place and by the generic `replace`: the same cells in the same
/// slots, the same neighbours, marks, free list, vertex map, outer facets queued and walk
/// start. After a flip of a facet that was not locally Delaunay, the facets between the new
/// cells, which are not queued, are locally Delaunay.
#[test]
fn in_place_3d_flips_make_what_replace_makes() {
    let pts = uniform::<D3>(300, 3);
    let (mut flips23, mut flips32, mut delaunay_flips) = (0, 0, 0);
    for frame in [None, Some(2.0)] {
        let mut t = Delaunay::<D3>::with_options(&pts, Options { frame, ..Options::default() }).unwrap();
        t.ensure_vertex_cells();
        // Moved a little, so that some facets are no longer locally Delaunay.
        let pos = pfem_step::<D3>(&t.pos, spacing::<D3>(pts.len()), 0.15, 0.0, 11);
        let positive = |c: u32| t.is_ghost(c) || orient_cell::<D3>(&pos, &t.cells[c as usize].v) > 0.0;
        for c in 0..t.cells.len() as u32 {
            for i in 0..4 {
                if !t.is_alive(c) {
                    continue;
                }
                let e = t.cells[c as usize].n[i];
                let (n, b) = (cell_of(e), t.cells[cell_of(e) as usize].v[slot_of(e)]);
                let vc = t.cells[c as usize].v;
                let mut cand = [[0u32; 4]; 4];
                let mut negative = Vec::new();
                let mut flat = false;
                for x in (0..4).filter(|&x| x != i) {
                    cand[x] = vc;
                    cand[x][x] = b;
                    let sign = Delaunay::<D3>::candidate_sign(&pos, &cand[x], vc[x]);
                    flat |= sign == 0.0;
                    if sign < 0.0 {
                        negative.push(x);
                    }
                }
                if b == INF || flat || negative.len() > 1 || !positive(c) || !positive(n) {
                    continue;
                }
                let conflict = conflicts::<D3>(&pos, &vc, &pos[b as usize]);
                let (mut a, mut r) = (t.clone(), t.clone());
                let (mut stack_a, mut stack_r) = (Vec::new(), Vec::new());
                let ids = if negative.is_empty() {
                    flips23 += 1;
                    a.flip23(c, i, &cand, &mut stack_a);
                    let news: Vec<[u32; 4]> = (0..4).filter(|&x| x != i).map(|x| cand[x]).collect();
                    r.replace(&[c, n], &news)
                } else {
                    let x = negative[0];
                    let third = t.neighbor(c, x);
                    if !t.cells[third as usize].v.contains(b) {
                        continue;
                    }
                    flips32 += 1;
                    a.flip32(c, i, x, third, &cand, &mut stack_a);
                    let news: Vec<[u32; 4]> = (0..4).filter(|&y| y != i && y != x).map(|y| cand[y]).collect();
                    r.replace(&[c, n, third], &news)
                };
                let ids = ids.expect("replace links a flip the geometry allows");
                if conflict {
                    delaunay_flips += 1;
                    for &m in &ids {
                        for k in (0..4).filter(|&k| ids.contains(&a.neighbor(m, k))) {
                            assert!(!a.facet_violates(&pos, m, k), "cell {c} facet {i}: new facet {m}/{k}");
                        }
                    }
                }
                for &m in &ids {
                    // The facets between new cells are left out (locally Delaunay by the flip).
                    stack_r.extend((0..4).filter(|&k| !ids.contains(&r.neighbor(m, k))).map(|k| enc(m, k)));
                    for &w in r.cells[m as usize].v.iter().filter(|&&w| w != INF) {
                        r.vertex_cell[w as usize] = m;
                    }
                }
                r.hint = ids[0];
                let cells = |d: &Delaunay<D3>| d.cells.iter().map(|x| (x.v, x.n, x.m)).collect::<Vec<_>>();
                assert_eq!(cells(&a), cells(&r), "cell {c} facet {i} frame {frame:?}");
                assert_eq!((&a.free, &a.vertex_cell, a.hint, a.epoch), (&r.free, &r.vertex_cell, r.hint, r.epoch));
                assert_eq!(stack_a, stack_r);
            }
        }
    }
    assert!(flips23 > 1000 && flips32 > 1000, "{flips23} 2-3 and {flips32} 3-2 flips compared");
    assert!(delaunay_flips > 100, "{delaunay_flips} flips of facets that were not locally Delaunay");
}
