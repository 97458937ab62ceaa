//! `cargo xtask <task>`: benchmarks, validations and generated documentation for pfem.

mod bench_coupling;
mod bench_fluid;
mod bench_remesh;
mod bench_stream;
mod fluid;
mod thermal;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "cargo xtask", about = "pfem developer tasks")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Benchmarks, run side by side in one process.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// Long validations against published data, reported in docs/validation.md.
    Validate {
        #[command(subcommand)]
        what: Validate,
    },
    /// Speed/accuracy studies over schemes, resolutions and time steps.
    Study {
        #[command(subcommand)]
        what: Study,
    },
    /// Regenerates the CoolProp property tables (core/tables/, Python `coolprop` 8.0.0) for
    /// Water, Air and every fluid a scene names; `--check` only reports stale ones.
    CoolpropTables {
        /// Compare with the committed tables instead of writing them.
        #[arg(long)]
        check: bool,
    },
    /// Renders docs/scene-reference.md from the doc comments of the scene structs and the
    /// registered field and coupler types.
    SceneDocs,
}

#[derive(Subcommand)]
enum Validate {
    /// The differentially heated cavity against de Vahl Davis (1983): Nu of the hot wall.
    Thermal {
        /// Rayleigh numbers.
        #[arg(long, value_delimiter = ',', default_value = "1e3,1e4,1e5,1e6")]
        ra: Vec<f64>,
        /// Resolutions n in h = L / n.
        #[arg(long, value_delimiter = ',', default_value = "40")]
        n: Vec<usize>,
        /// Fluid scheme.
        #[arg(long, default_value = "monolithic")]
        scheme: String,
        /// The fractional step's pressure-velocity passes: a number (1, the field's default:
        /// the cheapest step) or `iterate` (to the tolerance); needs `--scheme fractional-step`.
        #[arg(long)]
        passes: Option<String>,
        /// Output directory (default: docs/thermal).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Multiply the step of the default rule (h / (2 u), u = sqrt(Ra) / 4) by this.
        #[arg(long, default_value_t = 1.0)]
        dt_scale: f64,
        /// End time in L^2 / alpha (default 0.3, 0.2 from Ra = 1e5).
        #[arg(long)]
        end: Option<f64>,
    },
    /// Dam break against Martin and Moyce at h = L/20 and L/40 (front, convergence, volume);
    /// writes validation-fluid.json and dam-break-front.png.
    Fluid {
        /// Output directory (default: docs/fluid).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also run the dam break to t = 4 s for the long-time volume.
        #[arg(long)]
        long: bool,
        /// Also measure the L/20 - L/40 front difference over this many insertion orders
        /// (`remesh.order_seed` 0, 1, ...): how much of it the choice among equally Delaunay
        /// meshes of the lattice fill makes. The bound is checked on seed 0.
        #[arg(long, default_value_t = 1)]
        seeds: u64,
    },
}

#[derive(Subcommand)]
enum Study {
    /// The dam break to T = 2.5 over schemes x h x dt: study.csv and study.png.
    #[command(name = "dam_break")]
    DamBreak {
        /// Output directory (default: docs/fluid).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Schemes (`fractional-step/passes=K`: the fractional step with `passes = K`; `/cg`: its
        /// pressure by conjugate gradients; see `scheme_keys`).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "monolithic,fractional-step/passes=iterate,fractional-step/passes=1,explicit"
        )]
        schemes: Vec<String>,
        /// Resolutions n in h = L / n.
        #[arg(long, value_delimiter = ',', default_value = "10,20,40,80")]
        n: Vec<u32>,
        /// The resolutions among `n` the explicit scheme runs at: its stability limit makes its
        /// steps grow 2.5-fold per halving of h (measured L/20 to L/40), so at L/80 it would take
        /// about 95,000 and 180,000 steps (safety 0.5 and 0.25) to T = 2.5, over an hour here.
        #[arg(long, value_delimiter = ',', default_value = "10,20,40")]
        explicit_n: Vec<u32>,
        /// Safety factors of the adaptive step (dt = safety x its stability limit).
        #[arg(long, value_delimiter = ',', default_value = "0.5,0.25")]
        safety: Vec<f64>,
        /// Only redraw study.png from the study.csv in the output directory.
        #[arg(long)]
        replot: bool,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// Tessellation from scratch (pfem vs delaunator and spade), repair vs rebuild, alpha shape.
    Remesh {
        /// Also write the results as JSON (one object per case).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Smaller sizes (1e4 and 1e5 points) for a quick look.
        #[arg(long)]
        quick: bool,
        /// Repetitions per case (the fastest is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
    /// Coupling iterations per step on the 1D flexible tube: constant, Aitken, IQN-ILS.
    Coupling {
        /// Also write the results as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// The dam break's step time against the particle count (h = L/n), remesh/assemble/solve.
    Fluid {
        /// Also write the results as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Schemes, with options after slashes as the study takes them (`fractional-step/passes=1/cg`).
        #[arg(long, value_delimiter = ',', default_value = "fractional-step/passes=iterate,monolithic")]
        schemes: Vec<String>,
        /// Resolutions n in h = L / n.
        #[arg(long, value_delimiter = ',', default_value = "20,40,80,160,320")]
        n: Vec<u32>,
        /// Steps timed per resolution (after the first).
        #[arg(long, default_value_t = 3)]
        steps: u64,
        /// 2 (the dam break of scenarios/dam_break.toml) or 3 (that of dam_break_3d.toml).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(2..=3))]
        dim: u32,
    },
    /// Streaming: frames/s and GB/s through shared memory to another process, MCAP cost per
    /// frame, and the solver's step time without streaming, unwatched and monitored.
    Stream {
        /// Also write the results as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Particle counts of the frames.
        #[arg(long, value_delimiter = ',', default_value = "100000,1000000")]
        particles: Vec<usize>,
        /// Alternated runs of each solver variant (0: skip the solver part).
        #[arg(long, default_value_t = 3)]
        solver_repeat: usize,
        /// Internal: be the subscriber process of run RUN.
        #[arg(long, hide = true, value_name = "RUN")]
        subscriber: Option<String>,
    },
}

fn main() {
    // As `pfem` does, so that in-process runs (bench fluid, validate, study) time the same code.
    pfem::init_threads();
    let cli = Cli::parse();
    let result = match cli.task {
        Task::Bench { what: Bench::Remesh { json, quick, repeat } } => {
            bench_remesh::run(json.as_deref(), quick, repeat)
        }
        Task::Bench { what: Bench::Coupling { json } } => bench_coupling::bench(json.as_deref()),
        Task::Bench { what: Bench::Fluid { json, schemes, n, steps, dim } } => {
            bench_fluid::bench(json.as_deref(), dim, &schemes, &n, steps)
        }
        Task::Bench { what: Bench::Stream { subscriber: Some(run), .. } } => bench_stream::subscriber(&run),
        Task::Bench { what: Bench::Stream { json, particles, solver_repeat, subscriber: None } } => {
            bench_stream::bench(json.as_deref(), &particles, solver_repeat)
        }
        Task::Validate { what: Validate::Thermal { ra, n, scheme, passes, out, dt_scale, end } } => {
            let o = thermal::Options { scheme, passes, dt_scale, end };
            thermal::validate(&out.unwrap_or_else(thermal::default_out), &ra, &n, &o)
        }
        Task::Validate { what: Validate::Fluid { out, long, seeds } } => {
            fluid::validate(&out.unwrap_or_else(fluid::default_out), long, seeds)
        }
        Task::Study { what: Study::DamBreak { out, schemes, n, explicit_n, safety, replot } } => {
            let out = out.unwrap_or_else(fluid::default_out);
            if replot { fluid::replot(&out) } else { fluid::study(&out, &schemes, &n, &explicit_n, &safety) }
        }
        Task::SceneDocs => scene_docs(),
        Task::CoolpropTables { check } => coolprop_tables(check),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn coolprop_tables(check: bool) -> Result<(), String> {
    let mut stale = Vec::new();
    for (path, text) in pfem::tables::expected()? {
        let same = std::fs::read_to_string(&path).is_ok_and(|t| t == text);
        if same {
            continue;
        }
        if check {
            stale.push(path.display().to_string());
        } else {
            pfem_core::output::write_atomic(&path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
            println!("wrote {}", path.display());
        }
    }
    if !stale.is_empty() {
        return Err(format!("stale (run `cargo xtask coolprop-tables`): {}", stale.join(", ")));
    }
    println!("the CoolProp tables are up to date");
    Ok(())
}

fn scene_docs() -> Result<(), String> {
    pfem::link_plugins();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("docs/scene-reference.md");
    let text = pfem_core::scene::docs::reference_markdown();
    pfem_core::output::write_atomic(&path, text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
