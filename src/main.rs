//! `pfem`: run, check and inspect PFEM scenes.

use clap::{Parser, Subcommand};
use pfem::core::coupling::graph::Schedule;
use pfem::core::run::{RunError, RunOptions, Status, run_scene};
use pfem::core::scene::{Scene, registry};
use pfem::core::stream::FrameSink;
use pfem::core::stream::mcap::Recorder;
use pfem::core::stream::shm::Publisher;
use std::path::{Path, PathBuf};

mod monitor;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(name = "pfem", version, about = "Particle Finite Element Method simulations")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs a scene (the built-in default scene when none is given).
    Run {
        /// Scene file (TOML).
        scene: Option<PathBuf>,
        /// Output directory (default: out/<scene name>).
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// Resume from a checkpoint written by an earlier run.
        #[arg(long)]
        resume: Option<PathBuf>,
        /// Stop after this many steps (counted from the start of the simulation).
        #[arg(long)]
        max_steps: Option<u64>,
        /// Break ties between independent fields with this seed (test mode).
        #[arg(long, hide = true)]
        shuffle: Option<u64>,
        /// No progress bar.
        #[arg(short, long)]
        quiet: bool,
        /// Record the run's frames to this MCAP file.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Do not publish frames over shared memory.
        #[arg(long)]
        no_stream: bool,
        /// Run id to stream under (default: <scene>-<pid>-<unix time>), so that a monitor can
        /// wait for a run before it starts.
        #[arg(long)]
        run_id: Option<String>,
    },
    /// Watches a running run live (from another terminal): lists the runs when none is given
    /// and several stream, attaches to the only one, or waits for one to start.
    Monitor {
        /// Run id (printed by `pfem run` at start).
        run: Option<String>,
        /// List the streaming runs and exit.
        #[arg(long)]
        list: bool,
        /// Record what arrives to this MCAP file.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// One line per step instead of the terminal view (also when not in a terminal).
        #[arg(long)]
        lines: bool,
        /// Attribute that colours the particles.
        #[arg(long, default_value = "pressure")]
        color: String,
        /// Seconds to wait for the run to start.
        #[arg(long, default_value_t = 3600.0)]
        wait: f64,
        /// Write a PNG of every particle frame into this directory (particles coloured by
        /// `--color`, with a colour bar and the time).
        #[arg(long, value_name = "DIR")]
        png: Option<PathBuf>,
    },
    /// Plays a recording in the monitor.
    Replay {
        /// MCAP file written by `pfem run --record` or `pfem monitor --record`.
        file: PathBuf,
        /// Times faster than the run went (0: at once).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// One line per step instead of the terminal view.
        #[arg(long)]
        lines: bool,
        /// Attribute that colours the particles.
        #[arg(long, default_value = "pressure")]
        color: String,
        /// Write a PNG of every particle frame into this directory.
        #[arg(long, value_name = "DIR")]
        png: Option<PathBuf>,
    },
    /// Checks a scene and prints it with every default filled in.
    Check {
        /// Scene file.
        scene: PathBuf,
    },
    /// Prints the schedule of a scene's fields and couplers.
    Graph {
        /// Scene file.
        scene: PathBuf,
        /// Graphviz DOT instead of text.
        #[arg(long)]
        dot: bool,
    },
    /// Lists the registered field and coupler types and their parameters.
    Fields,
}

fn load(path: Option<&Path>) -> miette::Result<Scene> {
    let s = match path {
        Some(p) => Scene::load(p).map_err(miette::Report::new)?,
        None => {
            let (name, text) = pfem::DEFAULT_SCENE;
            Scene::parse(Path::new(name), text).map_err(miette::Report::new)?
        }
    };
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    Ok(s)
}

fn main() -> ExitCode {
    pfem::link_plugins();
    pfem::init_threads();
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{e:?}");
            ExitCode::from(2)
        }
    }
}

fn dispatch(cmd: Command) -> miette::Result<ExitCode> {
    match cmd {
        Command::Run { scene, out, resume, max_steps, shuffle, quiet, record, no_stream, run_id } => {
            if let Some(id) = &run_id {
                if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
                    miette::bail!(
                        "--run-id {id:?}: use letters, digits, '-', '_' and '.' only (it names shared-memory services)"
                    );
                }
            }
            let stream = (!no_stream).then(|| run_id.unwrap_or_default());
            run(scene.as_deref(), out, resume, max_steps, shuffle, quiet, record, stream)
        }
        Command::Monitor { run, list, record, lines, color, wait, png } => {
            if list {
                for r in monitor::list().map_err(|e| miette::miette!("{e}"))? {
                    println!("{r}");
                }
                return Ok(ExitCode::SUCCESS);
            }
            let view = view(lines, color, record.as_deref(), png)?;
            monitor::monitor(run, std::time::Duration::from_secs_f64(wait.max(0.0)), view)
                .map_err(|e| miette::miette!("{e}"))?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Replay { file, speed, lines, color, png } => {
            monitor::replay(&file, speed, view(lines, color, None, png)?).map_err(|e| miette::miette!("{e}"))?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { scene } => {
            let s = load(Some(&scene))?;
            let schedule = schedule(&s)?;
            print!("{}", s.resolved_toml());
            println!("\n# schedule\n{}", comment(&schedule.to_text()));
            println!("# {} is valid", scene.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Graph { scene, dot } => {
            let s = load(Some(&scene))?;
            let schedule = schedule(&s)?;
            print!("{}", if dot { schedule.to_dot() } else { schedule.to_text() });
            Ok(ExitCode::SUCCESS)
        }
        Command::Fields => {
            print!("{}", pfem::core::scene::docs::registry_text());
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn view(lines: bool, color: String, record: Option<&Path>, png: Option<PathBuf>) -> miette::Result<monitor::View> {
    let record = match record {
        Some(p) => Some(Recorder::create(p).map_err(|e| miette::miette!("{e}"))?),
        None => None,
    };
    if let Some(dir) = &png {
        std::fs::create_dir_all(dir).map_err(|e| miette::miette!("--png {}: {e}", dir.display()))?;
        if let Err(e) = pfem::plot::register_font() {
            eprintln!("warning: the snapshots will have no labels: {e}");
        }
    }
    Ok(monitor::View { lines, color, record, png })
}

fn comment(s: &str) -> String {
    s.lines().map(|l| format!("# {l}\n")).collect()
}

fn schedule(s: &Scene) -> miette::Result<Schedule> {
    let r = match s.spec.dim {
        2 => s.schedule::<pfem::core::D2>(None),
        _ => s.schedule::<pfem::core::D3>(None),
    };
    r.map_err(miette::Report::new)
}

#[allow(clippy::too_many_arguments)] // one per `pfem run` flag
fn run(
    scene: Option<&Path>,
    out: Option<PathBuf>,
    resume: Option<PathBuf>,
    max_steps: Option<u64>,
    shuffle: Option<u64>,
    quiet: bool,
    record: Option<PathBuf>,
    stream: Option<String>,
) -> miette::Result<ExitCode> {
    let s = load(scene)?;
    let stem = s
        .spec
        .output
        .name
        .clone()
        .unwrap_or_else(|| s.file.file_stem().and_then(|x| x.to_str()).unwrap_or("scene").to_string());
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(&stem));
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed));
    }
    let _ = registry::registered();
    let bar = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(1000) };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40.cyan/blue} {msg} [{elapsed_precise}, ETA {eta}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    println!("pfem: {} -> {}", s.file.display(), out.display());
    let run_id = match stream.as_deref() {
        Some(id) if !id.is_empty() => id.to_string(),
        _ => pfem::core::stream::run_id(&stem),
    };
    // Opened once the scene has built and the checkpoint to resume from (if any) is read.
    let stream_id = run_id.clone();
    let open_sinks = move || -> Result<Vec<Box<dyn FrameSink>>, RunError> {
        let mut sinks: Vec<Box<dyn FrameSink>> = Vec::new();
        if stream.is_some() {
            // Streaming is best effort: without shared memory the run goes on.
            match Publisher::new(&stream_id) {
                Ok(p) => {
                    println!("run id      {stream_id} (watch with `pfem monitor {stream_id}`)");
                    sinks.push(Box::new(p));
                }
                Err(e) => eprintln!("warning: no live stream: {e}"),
            }
        }
        if let Some(path) = &record {
            let r = Recorder::create(path)
                .map_err(|e| RunError::Io { path: path.display().to_string(), reason: e.to_string() })?;
            sinks.push(Box::new(r));
        }
        Ok(sinks)
    };
    let mut last_step = 0u64;
    let mut last_wall = 0.0f64;
    let mut rate = 0.0f64;
    let mut progress = |p: &pfem::core::run::Progress| {
        if p.wall - last_wall > 0.25 {
            rate = (p.step - last_step) as f64 / (p.wall - last_wall);
            last_step = p.step;
            last_wall = p.wall;
        }
        bar.set_position((1000.0 * p.time / p.end).min(1000.0) as u64);
        bar.set_message(format!(
            "t = {:.4e} / {:.4e} s, step {}, dt {:.2e} s, {:.0} steps/s, {} particles",
            p.time, p.end, p.step, p.dt, rate, p.particles
        ));
    };
    let mut opts = RunOptions::new(&out);
    opts.resume = resume;
    opts.max_steps = max_steps;
    opts.stop = stop;
    opts.shuffle = shuffle;
    opts.progress = Some(&mut progress);
    opts.run_id = run_id;
    opts.open_sinks = Some(Box::new(open_sinks));
    let result = run_scene(&s, opts).map_err(miette::Report::new)?;
    bar.finish_and_clear();
    let sm = &result.summary;
    let ph = &sm.phase_seconds;
    println!("status      {}", sm.status);
    if let Some(m) = &sm.message {
        println!("reason      {m}");
    }
    println!("steps       {} (t = {:.6} s)", sm.steps, sm.time);
    println!("remeshes    {}", sm.remeshes);
    let c = &sm.particles;
    if c.injected > 0 || c.left_domain > 0 {
        println!(
            "particles   {} -> {} ({} entered through inlets, {} left the domain)",
            c.initial, c.r#final, c.injected, c.left_domain
        );
    } else {
        println!("particles   {} -> {}", c.initial, c.r#final);
    }
    println!(
        "volume      {:.6e} -> {:.6e} (max change {:.3} %)",
        sm.volume.initial,
        sm.volume.r#final,
        100.0 * sm.volume.max_rel_change
    );
    println!("wall time   {:.3} s ({:.3} ms/step)", sm.wall_seconds, sm.ms_per_step);
    println!("  remesh    {:.3} s", ph.remesh);
    println!("  assemble  {:.3} s", ph.assemble);
    println!("  solve     {:.3} s", ph.solve);
    println!("  couple    {:.3} s", ph.couple);
    println!("  output    {:.3} s", ph.output);
    for (name, c) in &sm.couplings {
        println!(
            "coupling    {name}: {:.2} iterations/step (max {}, {} unconverged)",
            c.mean_iterations, c.max_iterations, c.unconverged_steps
        );
    }
    println!("output      {}", out.display());
    Ok(match result.status {
        Status::Completed | Status::StepLimit => ExitCode::SUCCESS,
        Status::Interrupted => ExitCode::from(130),
        Status::Diverged(_) => ExitCode::from(3),
    })
}
