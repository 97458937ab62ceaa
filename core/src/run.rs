//! Running a scene to its end: stepping, probes, VTU frames, checkpoints and the summary, with
//! clean stops (interrupt, step limit) and divergence that keeps the last good checkpoint.

use crate::math::{D2, D3, Dim};
use crate::output::checkpoint::{Checkpoint, OutputState, scene_hash};
use crate::output::summary::{Counts, CouplingSummary, Summary, VolumeSummary};
use crate::output::{ProbeTable, vtu, write_atomic};
use crate::particles::Particles;
use crate::probes::Probe;
use crate::scene::registry::FromAny;
use crate::scene::{Scene, SceneError};
use crate::simulation::Simulation;
use crate::stream::{Frame, FrameSink, Header};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// How a run went.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Reached the end time.
    Completed,
    /// Stopped on request (Ctrl-C) after writing a checkpoint.
    Interrupted,
    /// Reached the step limit.
    StepLimit,
    /// Diverged: the message says where; the last good checkpoint is kept.
    Diverged(String),
}

impl Status {
    fn label(&self) -> &'static str {
        match self {
            Status::Completed => "completed",
            Status::Interrupted => "interrupted",
            Status::StepLimit => "step-limit",
            Status::Diverged(_) => "diverged",
        }
    }
}

/// What the progress callback sees after each step.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Simulated time.
    pub time: f64,
    /// End time.
    pub end: f64,
    /// Steps taken.
    pub step: u64,
    /// Last step size.
    pub dt: f64,
    /// Particles.
    pub particles: usize,
    /// Wall seconds of this segment.
    pub wall: f64,
}

/// Options of a run.
pub struct RunOptions<'a> {
    /// Output directory.
    pub out: PathBuf,
    /// Resume from this checkpoint.
    pub resume: Option<PathBuf>,
    /// Override of the scene's step limit (counted from step 0).
    pub max_steps: Option<u64>,
    /// Set to stop cleanly.
    pub stop: Arc<AtomicBool>,
    /// Schedule shuffle seed (test mode).
    pub shuffle: Option<u64>,
    /// Called after each step.
    pub progress: Option<&'a mut dyn FnMut(&Progress)>,
    /// Run id, in every streamed frame.
    pub run_id: String,
    /// Where frames go: diagnostics every step, particles at output times (shared memory,
    /// recordings). Empty: nothing is built.
    pub sinks: Vec<Box<dyn FrameSink + 'a>>,
    /// Opens more sinks once the scene has built and the checkpoint to resume from (if any)
    /// has been read, so that a run that cannot start announces no live stream and leaves no
    /// recording behind.
    pub open_sinks: Option<OpenSinks<'a>>,
}

/// See [`RunOptions::open_sinks`].
pub type OpenSinks<'a> = Box<dyn FnOnce() -> Result<Vec<Box<dyn FrameSink + 'a>>, RunError> + 'a>;

impl<'a> RunOptions<'a> {
    /// Defaults writing into `out`.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            out: out.into(),
            resume: None,
            max_steps: None,
            stop: Arc::new(AtomicBool::new(false)),
            shuffle: None,
            progress: None,
            run_id: String::new(),
            sinks: Vec::new(),
            open_sinks: None,
        }
    }
}

/// Why a run could not start or finish its bookkeeping.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum RunError {
    /// The scene is wrong.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Scene(#[from] Box<SceneError>),
    /// A file could not be written or read.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        reason: String,
    },
}

fn io(path: &Path, e: impl std::fmt::Display) -> RunError {
    RunError::Io { path: path.display().to_string(), reason: e.to_string() }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// How it went.
    pub status: Status,
    /// The summary (also written to `summary.json`).
    pub summary: Summary,
}

/// Runs a loaded scene.
pub fn run_scene(scene: &Scene, opts: RunOptions) -> Result<RunResult, RunError> {
    match scene.spec.dim {
        2 => Runner::<D2>::new(scene, opts)?.run(),
        _ => Runner::<D3>::new(scene, opts)?.run(),
    }
}

struct Runner<'s, 'a, D: Dim> {
    scene: &'s Scene,
    opts: RunOptions<'a>,
    sim: Simulation<D>,
    probes: Vec<Probe>,
    out: OutputState,
    name: String,
    hash: u64,
}

impl<'s, 'a, D: Dim + FromAny<D>> Runner<'s, 'a, D> {
    fn new(scene: &'s Scene, opts: RunOptions<'a>) -> Result<Self, RunError> {
        let built = scene.build::<D>(opts.shuffle).map_err(Box::new)?;
        let name = scene
            .spec
            .output
            .name
            .clone()
            .unwrap_or_else(|| scene.file.file_stem().and_then(|s| s.to_str()).unwrap_or("scene").to_string());
        let out = OutputState {
            probes: ProbeTable { names: built.probes.iter().map(|p| p.name.clone()).collect(), rows: Vec::new() },
            initial_particles: built.sim.world.particles.len(),
            ..Default::default()
        };
        let mut r =
            Runner { scene, opts, sim: built.sim, probes: built.probes, out, name, hash: scene_hash(&scene.text) };
        if let Some(max) = r.opts.max_steps {
            r.sim.time.max_steps = Some(max);
        }
        Ok(r)
    }

    fn run(mut self) -> Result<RunResult, RunError> {
        std::fs::create_dir_all(&self.opts.out).map_err(|e| io(&self.opts.out, e))?;
        if let Some(ck) = self.opts.resume.clone() {
            self.restore(&ck)?;
            self.open_sinks()?;
            // The output times past the checkpoint's (the steps are sized to land on them).
            self.schedule_next();
        } else {
            self.open_sinks()?;
            self.record_probes();
            self.write_frame()?;
            self.stream(true, Instant::now());
            if self.scene.spec.output.checkpoint_every.is_some() {
                // A first good state to fall back on.
                self.write_checkpoint(Instant::now())?;
            }
            self.schedule_next();
        }
        let t0 = Instant::now();
        let mut status = Status::Completed;
        while !self.sim.finished() {
            if self.opts.stop.load(Ordering::Relaxed) {
                status = Status::Interrupted;
                break;
            }
            if let Err(e) = self.sim.step() {
                status = Status::Diverged(e.to_string());
                break;
            }
            let t = self.sim.world.time;
            let ends = self.sim.finished();
            if t >= self.out.next_probe * (1.0 - 1e-12) || ends {
                self.record_probes();
            }
            let frame_due = t >= self.out.next_frame * (1.0 - 1e-12) && !ends;
            if frame_due {
                self.write_frame()?;
            }
            self.stream(frame_due || ends, t0);
            if t >= self.out.next_checkpoint * (1.0 - 1e-12) && !ends {
                self.write_checkpoint(t0)?;
            }
            self.schedule_next();
            if let Some(cb) = self.opts.progress.as_mut() {
                cb(&Progress {
                    time: t,
                    end: self.sim.time.end,
                    step: self.sim.world.step,
                    dt: self.sim.last_dt,
                    particles: self.sim.world.particles.len(),
                    wall: t0.elapsed().as_secs_f64(),
                });
            }
        }
        if status == Status::Completed && self.sim.world.time < self.sim.time.end * (1.0 - 1e-12) {
            status = Status::StepLimit;
        }
        // The diverged state is not written as a result: frames and the checkpoint stay at the
        // last good state.
        if !matches!(status, Status::Diverged(_)) {
            if self.out.frames.last().is_none_or(|f| f.0 < self.sim.world.time) {
                self.write_frame()?;
            }
            self.write_checkpoint(t0)?;
        }
        self.write_probes()?;
        let summary = self.summary(&status, t0);
        let text = serde_json::to_string_pretty(&summary).expect("summary serialises");
        write_atomic(&self.opts.out.join("summary.json"), text.as_bytes())
            .map_err(|e| io(&self.opts.out.join("summary.json"), e))?;
        // After the results (a monitor sees the end once they are on disk) and outside the wall
        // time: the publisher may linger for its monitors.
        for s in self.opts.sinks.iter_mut() {
            if let Err(e) = s.finish() {
                eprintln!("warning: stream: {e}");
            }
        }
        Ok(RunResult { status, summary })
    }

    /// Sends this step's diagnostics to the sinks that are listening, and the particles to
    /// those for which `particles` (output time) or that asked for them. A sink that fails is
    /// reported once and dropped: streaming never stops the run.
    fn stream(&mut self, particles: bool, t0: Instant) {
        if self.opts.sinks.is_empty() {
            return;
        }
        let t = Instant::now();
        let wants: Vec<bool> = self.opts.sinks.iter_mut().map(|s| s.wants_particles() || particles).collect();
        let listening: Vec<bool> = self.opts.sinks.iter().map(|s| s.listening()).collect();
        if !wants.iter().chain(&listening).any(|&w| w) {
            self.sim.times.output += t.elapsed().as_secs_f64();
            return;
        }
        let wall = self.out.wall_seconds + t0.elapsed().as_secs_f64();
        let header = Header::of(&self.sim, &self.opts.run_id, &self.scene.file.display().to_string(), wall);
        let full = wants.iter().any(|&w| w).then(|| Frame::particles(&self.sim, header.clone()));
        let diagnostics = Frame::diagnostics(header);
        let mut wants = wants.into_iter().zip(listening);
        self.opts.sinks.retain_mut(|s| {
            let (wanted, listens) = wants.next().expect("one per sink");
            let r = match (&full, wanted) {
                (Some(f), true) => s.particles(f),
                _ if listens => s.diagnostics(&diagnostics),
                _ => Ok(()),
            };
            r.map_err(|e| eprintln!("warning: stream stopped: {e}")).is_ok()
        });
        self.sim.times.output += t.elapsed().as_secs_f64();
    }

    /// Sets the next output times past the current time.
    fn schedule_next(&mut self) {
        let t = self.sim.world.time;
        let o = &self.scene.spec.output;
        // The next multiple of the interval after `t` (intervals do not drift with the steps).
        let next = |every: Option<f64>| match every {
            None => f64::INFINITY,
            Some(e) => ((t / e + 1e-9).floor() + 1.0) * e,
        };
        self.out.next_frame = next(o.frames_every);
        self.out.next_checkpoint = next(o.checkpoint_every);
        self.out.next_probe = match o.probes_every {
            None => t, // every step
            e => next(e),
        };
        // Land exactly on output times.
        let stop = self.out.next_frame.min(self.out.next_checkpoint).min(if o.probes_every.is_some() {
            self.out.next_probe
        } else {
            f64::INFINITY
        });
        self.sim.stop_at = stop.is_finite().then_some(stop);
    }

    fn record_probes(&mut self) {
        let mut row = vec![self.sim.world.time];
        row.extend(self.probes.iter().map(|p| p.value(&self.sim)));
        self.out.probes.rows.push(row);
    }

    fn write_probes(&mut self) -> Result<(), RunError> {
        let t0 = Instant::now();
        let path = self.opts.out.join("probes.csv");
        write_atomic(&path, self.out.probes.to_csv().as_bytes()).map_err(|e| io(&path, e))?;
        self.sim.times.output += t0.elapsed().as_secs_f64();
        Ok(())
    }

    fn write_frame(&mut self) -> Result<(), RunError> {
        if !self.scene.spec.output.vtu {
            return Ok(());
        }
        let t0 = Instant::now();
        let k = self.out.frames.len();
        let rel = format!("frames/{}_{k}.vtu", self.name);
        let path = self.opts.out.join(&rel);
        write_atomic(&path, vtu::vtu(&self.sim.world).as_bytes()).map_err(|e| io(&path, e))?;
        self.out.frames.push((self.sim.world.time, rel));
        let pvd = self.opts.out.join(format!("{}.pvd", self.name));
        write_atomic(&pvd, vtu::pvd(&self.out.frames).as_bytes()).map_err(|e| io(&pvd, e))?;
        self.sim.times.output += t0.elapsed().as_secs_f64();
        self.write_probes()
    }

    fn checkpoint(&self, wall: f64) -> Checkpoint<D> {
        let s = &self.sim;
        let mut output = self.out.clone();
        output.wall_seconds += wall;
        Checkpoint {
            dim: D::N,
            particles: s.world.particles.to_state(),
            mesh: s.world.mesh.clone(),
            time: s.world.time,
            step: s.world.step,
            mesh_version: s.world.mesh_version,
            remesher: s.remesher.clone(),
            fields: s.fields.iter().map(|f| f.save_state()).collect(),
            accelerators: s.accelerator_states(),
            motions: s.motions.clone(),
            open: s.open.clone(),
            coupling: s.coupling.clone(),
            interface_history: s.interface_history.clone(),
            remeshes: s.remeshes,
            last_remesh: s.last_remesh.clone(),
            initial_volume: s.initial_volume,
            max_volume_change: s.max_volume_change,
            remesh_volume_change: s.world.remeshed_volume,
            unmeasured_remeshes: s.world.unmeasured_remeshes,
            last_dt: s.last_dt,
            last_free_dt: s.last_free_dt,
            times: s.times,
            output,
        }
    }

    fn write_checkpoint(&mut self, t0: Instant) -> Result<(), RunError> {
        let t = Instant::now();
        let path = self.opts.out.join("checkpoint.bin");
        let bytes = self.checkpoint(t0.elapsed().as_secs_f64()).encode(self.hash).map_err(|e| io(&path, e))?;
        write_atomic(&path, &bytes).map_err(|e| io(&path, e))?;
        self.sim.times.output += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Opens the sinks [`RunOptions::open_sinks`] gives, once the run has what it starts from
    /// (the scene built, a checkpoint read): a run that cannot start announces no stream and
    /// leaves no recording.
    fn open_sinks(&mut self) -> Result<(), RunError> {
        if let Some(open) = self.opts.open_sinks.take() {
            let more = open()?;
            self.opts.sinks.extend(more);
        }
        Ok(())
    }

    fn restore(&mut self, path: &Path) -> Result<(), RunError> {
        let bytes = std::fs::read(path).map_err(|e| io(path, e))?;
        let ck = Checkpoint::<D>::decode(&bytes, self.hash).map_err(|e| io(path, e))?;
        let s = &mut self.sim;
        s.world.particles = Particles::from_state(ck.particles);
        s.world.mesh = ck.mesh;
        s.world.time = ck.time;
        s.world.step = ck.step;
        s.world.mesh_version = ck.mesh_version;
        s.remesher = ck.remesher;
        if ck.fields.len() != s.fields.len() {
            return Err(io(path, "the checkpoint has another number of fields"));
        }
        for (f, st) in s.fields.iter_mut().zip(&ck.fields) {
            f.load_state(st).map_err(|e| io(path, e))?;
        }
        s.load_accelerators(&ck.accelerators).map_err(|e| io(path, e))?;
        s.motions = ck.motions;
        s.open = ck.open;
        s.coupling = ck.coupling;
        s.interface_history = ck.interface_history;
        s.remeshes = ck.remeshes;
        s.last_remesh = ck.last_remesh;
        s.initial_volume = ck.initial_volume;
        s.volume_now = s.volume();
        s.max_volume_change = ck.max_volume_change;
        s.world.remeshed_volume = ck.remesh_volume_change;
        s.world.unmeasured_remeshes = ck.unmeasured_remeshes;
        s.last_dt = ck.last_dt;
        s.last_free_dt = ck.last_free_dt;
        s.times = ck.times;
        self.out = ck.output;
        Ok(())
    }

    fn summary(&self, status: &Status, t0: Instant) -> Summary {
        let s = &self.sim;
        let wall = self.out.wall_seconds + t0.elapsed().as_secs_f64();
        let v = s.volume();
        let v0 = s.initial_volume;
        Summary {
            status: status.label().to_string(),
            message: match status {
                Status::Diverged(m) => Some(m.clone()),
                _ => None,
            },
            scene: self.scene.file.display().to_string(),
            dim: D::N,
            steps: s.world.step,
            remeshes: s.remeshes,
            time: s.world.time,
            wall_seconds: wall,
            phase_seconds: s.times,
            ms_per_step: if s.world.step > 0 { 1e3 * wall / s.world.step as f64 } else { 0.0 },
            particles: Counts {
                initial: self.out.initial_particles,
                r#final: s.world.particles.len(),
                injected: s.open.injected(),
                left_domain: s.open.left_domain,
            },
            volume: VolumeSummary {
                initial: v0,
                r#final: v,
                max_rel_change: s.max_volume_change,
                remesh_rel_change: if v0 > 0.0 { s.world.remeshed_volume / v0 } else { 0.0 },
            },
            fields: s.fields.iter().map(|f| (f.name().to_string(), f.figures())).collect(),
            couplings: s
                .coupling
                .iter()
                .map(|c| {
                    (
                        c.name.clone(),
                        CouplingSummary {
                            mean_iterations: c.mean(),
                            max_iterations: c.max_iterations,
                            unconverged_steps: c.unconverged,
                        },
                    )
                })
                .collect(),
        }
    }
}
