//! `cargo xtask bench remesh`: the tessellation and remeshing benchmark of docs/performance.md.
//!
//! Every case runs its implementations in this process on the same points, single-threaded,
//! alternated within each of `repeat` rounds, and reports each one's fastest run: these machines
//! are shared and their load drifts, so only ratios measured side by side mean much.

use pfem_core::alpha_shape::{AlphaParams, Spacing, alpha_shape};
use pfem_core::delaunay::{Delaunay, Options};
use pfem_core::math::{D2, D3, Dim};
use pfem_core::particles::Flags;
use pfem_core::point_sets::{lattice, pfem_step, spacing, uniform};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

#[derive(Serialize)]
struct Case {
    case: String,
    points: usize,
    /// Seconds per implementation.
    seconds: BTreeMap<String, f64>,
    /// Named ratios (`a/b` = seconds of a over seconds of b).
    ratios: BTreeMap<String, f64>,
    /// Extra figures (points per second, repair counters).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    notes: BTreeMap<String, serde_json::Value>,
}

fn best<T>(repeat: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut t_best = f64::INFINITY;
    let mut out = None;
    for _ in 0..repeat.max(1) {
        // The previous run's result is freed before the timing starts.
        drop(out.take());
        let t0 = Instant::now();
        let r = f();
        let t = t0.elapsed().as_secs_f64();
        if t < t_best {
            t_best = t;
        }
        out = Some(r);
    }
    (t_best, out.unwrap())
}

/// Fastest time of each of `runs` over `repeat` rounds, the runs alternated within each round
/// (the machine's load drifts: runs of one implementation after another's would compare
/// different loads), with each run's last count. Each run times its own work with [`timed`],
/// so that what it prepares (a copy of its input) and what it does after (its count, the
/// result's deallocation) stay outside the timing.
fn best_alternated(repeat: usize, runs: &mut [&mut dyn FnMut() -> (f64, usize)]) -> Vec<(f64, usize)> {
    let mut out = vec![(f64::INFINITY, 0); runs.len()];
    for _ in 0..repeat.max(1) {
        for (run, o) in runs.iter_mut().zip(out.iter_mut()) {
            let (t, r) = run();
            *o = (o.0.min(t), r);
        }
    }
    out
}

/// The time `work` takes and `count` of its result, which is dropped after the timing.
fn timed<T>(work: impl FnOnce() -> T, count: impl FnOnce(&T) -> usize) -> (f64, usize) {
    let t0 = Instant::now();
    let r = std::hint::black_box(work());
    let t = t0.elapsed().as_secs_f64();
    (t, count(&r))
}

/// Delaunator's triangulation of `points`: its time and its triangles.
fn delaunator_run(points: &[delaunator::Point]) -> (f64, usize) {
    timed(|| delaunator::triangulate(points), |t| t.len())
}

/// Spade's triangulation of `points`: its time and its triangles. Spade takes its points by
/// value: the copy is made before the timing.
fn spade_run(points: &[spade::Point2<f64>]) -> (f64, usize) {
    use spade::Triangulation;
    let points = points.to_vec();
    timed(
        move || spade::DelaunayTriangulation::<spade::Point2<f64>>::bulk_load(points).unwrap(),
        |t| t.num_inner_faces(),
    )
}

/// The point sets: random, a lattice jittered by a quarter spacing, and an exact lattice (the
/// particle fill of the scenes: co-circular or co-spherical everywhere).
fn cloud<D: Dim>(kind: &str, n: usize) -> Vec<D::Point> {
    match kind {
        "random" => uniform::<D>(n, 1),
        "exact-lattice" => lattice::<D>(n, 0.0, 1),
        _ => lattice::<D>(n, 0.25, 1),
    }
}

fn scratch_2d(kind: &str, n: usize, repeat: usize) -> Case {
    let pts = cloud::<D2>(kind, n);
    let mut seconds = BTreeMap::new();
    let dp: Vec<delaunator::Point> = pts.iter().map(|p| delaunator::Point { x: p.x, y: p.y }).collect();
    let sp: Vec<spade::Point2<f64>> = pts.iter().map(|p| spade::Point2::new(p.x, p.y)).collect();
    let times = best_alternated(
        repeat,
        &mut [
            &mut || timed(|| Delaunay::<D2>::new(&pts).unwrap(), |t| t.simplex_count()),
            &mut || delaunator_run(&dp),
            &mut || spade_run(&sp),
        ],
    );
    let [(t_pfem, tri), (t_del, dtri), (t_spade, stri)] = times[..] else { unreachable!("three runs") };
    seconds.insert("pfem".to_string(), t_pfem);
    seconds.insert("delaunator".to_string(), t_del);
    seconds.insert("spade".to_string(), t_spade);
    let mut ratios = BTreeMap::new();
    ratios.insert("pfem/delaunator".into(), seconds["pfem"] / seconds["delaunator"]);
    ratios.insert("pfem/spade".into(), seconds["pfem"] / seconds["spade"]);
    let mut notes = BTreeMap::new();
    notes.insert("triangles".into(), serde_json::json!({"pfem": tri, "delaunator": dtri, "spade": stri}));
    notes.insert("pfem_mpoints_per_s".into(), serde_json::json!(pts.len() as f64 / seconds["pfem"] / 1e6));
    Case { case: format!("2d-scratch-{kind}"), points: pts.len(), seconds, ratios, notes }
}

/// Delaunator's and spade's times on 1e6 jittered-lattice points on this machine class,
/// measured by the issue: the yardsticks that the 3D rate is also given against (see
/// [`scratch_3d`]).
const ISSUE_DELAUNATOR_1E6_JITTERED_S: f64 = 0.58;
const ISSUE_SPADE_1E6_JITTERED_S: f64 = 0.78;

/// The issue's yardstick points (1e6 jittered lattice in 2D), made once for every 3D case.
struct Yardstick {
    delaunator: Vec<delaunator::Point>,
    spade: Vec<spade::Point2<f64>>,
}

impl Yardstick {
    fn new() -> Self {
        let pts = lattice::<D2>(1_000_000, 0.25, 1);
        Self {
            delaunator: pts.iter().map(|p| delaunator::Point { x: p.x, y: p.y }).collect(),
            spade: pts.iter().map(|p| spade::Point2::new(p.x, p.y)).collect(),
        }
    }
}

fn scratch_3d(kind: &str, n: usize, repeat: usize, yard: &Yardstick) -> Case {
    let pts = cloud::<D3>(kind, n);
    // The issue's yardsticks, timed in each round beside the build: a 3D rate has no peer to
    // be divided by, and the machine's load moves it by a third from hour to hour.
    // The build only, as CGAL's figure: the count of the tetrahedra (a pass over every cell)
    // and the deallocation are outside the timing.
    let times = best_alternated(
        repeat,
        &mut [
            &mut || timed(|| Delaunay::<D3>::new(&pts).unwrap(), |t| t.simplex_count()),
            &mut || delaunator_run(&yard.delaunator),
            &mut || spade_run(&yard.spade),
        ],
    );
    let [(t, tets), (t_yard, _), (t_spade, _)] = times[..] else { unreachable!("three runs") };
    let mut seconds = BTreeMap::new();
    seconds.insert("pfem".to_string(), t);
    seconds.insert("yardstick_delaunator_2d_1e6".to_string(), t_yard);
    seconds.insert("yardstick_spade_2d_1e6".to_string(), t_spade);
    let mut notes = BTreeMap::new();
    let rate = pts.len() as f64 / t / 1e6;
    notes.insert("pfem_mpoints_per_s".into(), serde_json::json!(rate));
    // The rate had the machine run as fast as when the issue measured delaunator (both slow
    // down alike under load: one thread each, both bound by memory latency).
    let at_issue_speed = rate * t_yard / ISSUE_DELAUNATOR_1E6_JITTERED_S;
    notes.insert("pfem_mpoints_per_s_at_issue_speed".into(), serde_json::json!(at_issue_speed));
    // The same by spade, a second view of how much the scaling itself varies.
    let by_spade = rate * t_spade / ISSUE_SPADE_1E6_JITTERED_S;
    notes.insert("pfem_mpoints_per_s_at_issue_speed_by_spade".into(), serde_json::json!(by_spade));
    notes.insert("tetrahedra".into(), serde_json::json!(tets));
    let mut ratios = BTreeMap::new();
    // CGAL 5.5 Delaunay_triangulation_3 on this machine class: 0.23 million points per second
    // (figure from the issue, not measured by this program).
    ratios.insert("pfem_rate/cgal_0.23Mpts_per_s".into(), rate / 0.23);
    ratios.insert("rate_at_issue_speed/target_0.5Mpts_per_s".into(), at_issue_speed / 0.5);
    Case { case: format!("3d-scratch-{kind}"), points: pts.len(), seconds, ratios, notes }
}

fn repair_case<D: Dim>(kind: &str, n: usize, jitter: f64, shear: f64, repeat: usize) -> Case {
    let p0 = cloud::<D>(kind, n);
    let h = spacing::<D>(p0.len());
    let p1 = pfem_step::<D>(&p0, h, jitter, shear, 7);
    // The remesher's configuration: a fixed frame around the cloud (the hull never changes).
    let opts = Options { frame: Some(2.0), ..Options::default() };
    let base = Delaunay::<D>::with_options(&p0, opts).unwrap();
    let mut report = None;
    let mut repair = || {
        let mut t = base.clone();
        // As at every step of a run but the first, the tessellation has been repaired before,
        // so the repair reuses its position buffer (a repair to the same positions, which
        // returns at once). Only the repair of the step is timed.
        t.repair(&p0).unwrap();
        let t0 = Instant::now();
        report = Some(t.repair(&p1).unwrap());
        (t0.elapsed().as_secs_f64(), 0)
    };
    let times = best_alternated(
        repeat,
        &mut [&mut repair, &mut || timed(|| Delaunay::<D>::with_options(&p1, opts).unwrap(), |t| t.simplex_count())],
    );
    let (t_rep, t_new) = (times[0].0, times[1].0);
    let mut seconds = BTreeMap::new();
    seconds.insert("pfem_repair".to_string(), t_rep);
    seconds.insert("pfem_scratch".to_string(), t_new);
    let mut ratios = BTreeMap::new();
    ratios.insert("scratch/repair".into(), t_new / t_rep);
    let mut notes = BTreeMap::new();
    notes.insert("repair".into(), serde_json::to_value(report.unwrap()).unwrap());
    let motion = if jitter > 0.0 { format!("jitter{jitter}h-shear{shear}h") } else { format!("shear{shear}h") };
    Case { case: format!("{}d-repair-{kind}-{motion}", D::N), points: p0.len(), seconds, ratios, notes }
}

fn alpha_case(n: usize, repeat: usize) -> Case {
    let pts = lattice::<D2>(n, 0.25, 1);
    let t = Delaunay::<D2>::new(&pts).unwrap();
    let flags = vec![Flags::FLUID; pts.len()];
    let h = spacing::<D2>(pts.len());
    let params = AlphaParams {
        alpha: 1.25,
        alpha_boundary: None,
        alpha_per_node: None,
        spacing: Spacing::Global(h),
        trim_wall_tips: false,
        last_mesh: None,
        up: None,
        mirrors: &[],
    };
    let (secs, m) = best(repeat, || alpha_shape::<D2>(&t, &pts, &flags, &params));
    let mut seconds = BTreeMap::new();
    seconds.insert("pfem".to_string(), secs);
    let mut notes = BTreeMap::new();
    notes.insert("elements".into(), serde_json::json!(m.len()));
    notes.insert("boundary_facets".into(), serde_json::json!(m.boundary.len()));
    let mut ratios = BTreeMap::new();
    let (t_build, _) = best(1, || Delaunay::<D2>::new(&pts).unwrap().simplex_count());
    ratios.insert("alpha/scratch_tessellation".into(), secs / t_build);
    Case { case: "2d-alpha-shape-and-boundary".into(), points: pts.len(), seconds, ratios, notes }
}

fn print(c: &Case) {
    let secs: Vec<String> = c.seconds.iter().map(|(k, v)| format!("{k} {v:.4} s")).collect();
    let rats: Vec<String> = c.ratios.iter().map(|(k, v)| format!("{k} = {v:.2}")).collect();
    println!("{:<44} {:>8}  {}  |  {}", c.case, c.points, secs.join(", "), rats.join(", "));
    if let Some(r) = c.notes.get("repair") {
        println!("{:<44} {:>8}  repair: {r}", "", "");
    }
    if let (Some(r), Some(a)) = (c.notes.get("pfem_mpoints_per_s"), c.notes.get("pfem_mpoints_per_s_at_issue_speed")) {
        let s = c.notes.get("pfem_mpoints_per_s_at_issue_speed_by_spade").and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
        let (r, a) = (r.as_f64().unwrap_or(f64::NAN), a.as_f64().unwrap_or(f64::NAN));
        println!("{:<44} {:>8}  M points/s: {r:.3}, at the issue's machine speed {a:.3} (by spade {s:.3})", "", "");
    }
}

/// Runs the benchmark.
pub fn run(json: Option<&Path>, quick: bool, repeat: usize) -> Result<(), String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().map_err(|e| e.to_string())?;
    let sizes: &[usize] = if quick { &[10_000, 100_000] } else { &[100_000, 1_000_000] };
    println!("pfem remesh benchmark: one thread, fastest of {repeat} alternated runs (at most 2 at 1e6 points)");
    let cases = pool.install(|| {
        let yard = Yardstick::new();
        let mut cases = Vec::new();
        for &n in sizes {
            let r = if n >= 1_000_000 { 1.max(repeat.min(2)) } else { repeat };
            for kind in ["random", "jittered-lattice", "exact-lattice"] {
                let c = scratch_2d(kind, n, r);
                print(&c);
                cases.push(c);
            }
            for kind in ["random", "jittered-lattice", "exact-lattice"] {
                let c = scratch_3d(kind, n, r.min(2), &yard);
                print(&c);
                cases.push(c);
            }
            for kind in ["random", "jittered-lattice"] {
                let c = repair_case::<D2>(kind, n, 0.1, 0.3, r);
                print(&c);
                cases.push(c);
                let c = repair_case::<D3>(kind, n, 0.1, 0.3, r.min(2));
                print(&c);
                cases.push(c);
            }
            // The smooth part of the motion alone: how repair does when neighbours move together.
            let c = repair_case::<D2>("jittered-lattice", n, 0.0, 0.3, r);
            print(&c);
            cases.push(c);
            let c = repair_case::<D3>("jittered-lattice", n, 0.0, 0.3, r.min(2));
            print(&c);
            cases.push(c);
        }
        let c = alpha_case(*sizes.last().unwrap(), repeat.min(2));
        print(&c);
        cases.push(c);
        cases
    });
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&cases).map_err(|e| e.to_string())?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
