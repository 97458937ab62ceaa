//! Property tests: tessellation, repair, insertion and removal on random clouds drawn from a
//! coarse integer grid, so that duplicates, collinear rows and co-circular / co-spherical
//! subsets are frequent.

use super::*;
use crate::math::{D2, D3};
use proptest::prelude::*;

fn cloud2() -> impl Strategy<Value = Vec<nalgebra::Vector2<f64>>> {
    prop::collection::vec((0i32..12, 0i32..12), 3..120)
        .prop_map(|v| v.into_iter().map(|(x, y)| D2::point(&[x as f64 * 0.1, y as f64 * 0.1])).collect())
}

fn cloud3() -> impl Strategy<Value = Vec<nalgebra::Vector3<f64>>> {
    prop::collection::vec((0i32..6, 0i32..6, 0i32..6), 4..90).prop_map(|v| {
        v.into_iter().map(|(x, y, z)| D3::point(&[x as f64 * 0.1, y as f64 * 0.1, z as f64 * 0.1])).collect()
    })
}

fn check<D: Dim>(t: &Delaunay<D>, pts: &[D::Point]) -> Result<(), TestCaseError> {
    t.validate(pts).map_err(TestCaseError::fail)?;
    t.check_empty_spheres().map_err(TestCaseError::fail)?;
    Ok(())
}

fn jitter<D: Dim>(pts: &[D::Point], amp: f64, seed: u64) -> Vec<D::Point> {
    let mut r = crate::point_sets::SplitMix::new(seed);
    pts.iter()
        .map(|p| {
            let mut q = *p;
            for k in 0..D::N {
                q[k] += amp * r.symmetric();
            }
            q
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn build_is_delaunay_or_a_typed_error_2d(pts in cloud2()) {
        match Delaunay::<D2>::new(&pts) {
            Ok(t) => check(&t, &pts)?,
            Err(DelaunayError::Degenerate { .. }) => {}
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        }
    }

    #[test]
    fn build_is_delaunay_or_a_typed_error_3d(pts in cloud3()) {
        match Delaunay::<D3>::new(&pts) {
            Ok(t) => check(&t, &pts)?,
            Err(DelaunayError::Degenerate { .. }) => {}
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        }
    }

    #[test]
    fn repair_matches_the_empty_sphere_criterion(pts in cloud2(), p3 in cloud3(), amp in 0.0f64..0.08, seed in 0u64..1000) {
        let mut uniq2 = pts.clone();
        uniq2.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        uniq2.dedup();
        if let Ok(mut t) = Delaunay::<D2>::new(&uniq2) {
            let moved = jitter::<D2>(&uniq2, amp, seed);
            let r = t.repair_with(&moved, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &moved)?;
            prop_assert!(r.inverted == 0 || r.relocated > 0 || r.full_rebuild);
            // A second step starts from what the first left (its position buffers, its vertex map).
            let again = jitter::<D2>(&moved, amp, seed + 1);
            t.repair_with(&again, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &again)?;
        }
        let mut uniq3 = p3.clone();
        uniq3.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        uniq3.dedup();
        if let Ok(mut t) = Delaunay::<D3>::new(&uniq3) {
            let moved = jitter::<D3>(&uniq3, amp, seed);
            t.repair_with(&moved, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &moved)?;
            let again = jitter::<D3>(&moved, amp, seed + 1);
            t.repair_with(&again, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &again)?;
        }
    }

    #[test]
    fn repair_of_a_partial_motion_matches_the_empty_sphere_criterion(pts in cloud2(), p3 in cloud3(), amp in 0.0f64..0.08, seed in 0u64..1000, every in 2usize..5) {
        // Only every `every`-th point moves (PFEM's walls stay put): the repair does not retest
        // the facets among the others, which must still be locally Delaunay.
        fn partial<D: Dim>(pts: &[D::Point], amp: f64, seed: u64, every: usize) -> Vec<D::Point> {
            let moved = jitter::<D>(pts, amp, seed);
            pts.iter().zip(moved).enumerate().map(|(i, (p, q))| if i % every == 0 { q } else { *p }).collect()
        }
        let mut uniq2 = pts.clone();
        uniq2.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        uniq2.dedup();
        if let Ok(mut t) = Delaunay::<D2>::new(&uniq2) {
            let moved = partial::<D2>(&uniq2, amp, seed, every);
            t.repair_with(&moved, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &moved)?;
        }
        let mut uniq3 = p3.clone();
        uniq3.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)).then(a.z.total_cmp(&b.z)));
        uniq3.dedup();
        if let Ok(mut t) = Delaunay::<D3>::new(&uniq3) {
            let moved = partial::<D3>(&uniq3, amp, seed, every);
            t.repair_with(&moved, RepairPolicy::local_only()).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            check(&t, &moved)?;
        }
    }

    #[test]
    fn insertion_and_removal_keep_the_criterion(pts in cloud2(), p3 in cloud3(), extra in prop::collection::vec((0.0f64..1.2, 0.0f64..1.2, 0.0f64..0.6), 1..20), remove_every in 2usize..6) {
        if let Ok(mut t) = Delaunay::<D2>::new(&pts) {
            let mut all = pts.clone();
            for &(x, y, _) in &extra {
                all.push(D2::point(&[x, y]));
                t.insert(&all, (all.len() - 1) as u32).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            }
            check(&t, &all)?;
            for v in (0..all.len() as u32).step_by(remove_every) {
                match t.remove_vertex(v) {
                    Ok(_) => prop_assert!(!t.is_vertex(v)),
                    Err(DelaunayError::TooFewPoints { .. } | DelaunayError::Degenerate { .. }) => prop_assert!(t.is_vertex(v)),
                    Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
                }
            }
            check(&t, &all)?;
        }
        if let Ok(mut t) = Delaunay::<D3>::new(&p3) {
            let mut all = p3.clone();
            for &(x, y, z) in &extra {
                all.push(D3::point(&[x * 0.5, y * 0.5, z]));
                t.insert(&all, (all.len() - 1) as u32).map_err(|e| TestCaseError::fail(format!("{e}")))?;
            }
            check(&t, &all)?;
            for v in (0..all.len() as u32).step_by(remove_every) {
                match t.remove_vertex(v) {
                    Ok(_) => prop_assert!(!t.is_vertex(v)),
                    Err(DelaunayError::TooFewPoints { .. } | DelaunayError::Degenerate { .. }) => prop_assert!(t.is_vertex(v)),
                    Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
                }
            }
            check(&t, &all)?;
        }
    }
}
