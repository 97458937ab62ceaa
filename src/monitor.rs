//! `pfem monitor` and `pfem replay`: watch a run from another process (shared memory) or from
//! a recording. A terminal view (ratatui) when standing in a terminal, else one line per step
//! (`--lines`, or when the output is not a terminal). `--png DIR` writes a picture of every
//! particle frame. On attach, and when `r` is pressed, the monitor asks the run for a frame of its
//! latest state.

use pfem::core::stream::mcap::{Recorder, Recording};
use pfem::core::stream::shm::{self, Received};
use pfem::core::stream::{Frame, FrameSink, Header};
use ratatui::crossterm::event::{self, Event, KeyCode};
use ratatui::layout::{Constraint, Direction, Layout};
use ratatui::style::{Color, Style};
use ratatui::symbols::Marker;
use ratatui::text::Line;
use ratatui::widgets::canvas::{Canvas, Points};
use ratatui::widgets::{Block, Gauge, Paragraph, Sparkline};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

/// How a monitor shows what it receives.
pub struct View {
    /// Line output instead of the terminal view.
    pub lines: bool,
    /// Attribute that colours the particles.
    pub color: String,
    /// Record what arrives.
    pub record: Option<Recorder>,
    /// Write a PNG of each particle frame here.
    pub png: Option<PathBuf>,
}

/// What the monitor knows.
struct State {
    history: Vec<Header>,
    frame: Option<Frame>,
    frames: u64,
}

impl State {
    fn new() -> Self {
        State { history: Vec::new(), frame: None, frames: 0 }
    }

    fn take(&mut self, r: Received, view: &mut View) -> Result<(), String> {
        match r {
            Received::Diagnostics(h) => {
                if let Some(rec) = view.record.as_mut() {
                    rec.diagnostics(&Frame::diagnostics(h.clone()))?;
                }
                if view.lines {
                    println!("{}", line(&h));
                }
                self.history.push(h);
            }
            Received::Particles(f) => {
                if let Some(rec) = view.record.as_mut() {
                    rec.particles(&f)?;
                }
                if let Some(dir) = &view.png {
                    pfem::plot::snapshot(&dir.join(format!("frame_{:07}.png", f.header.step)), &f, &view.color)?;
                }
                if view.lines {
                    println!("{} [frame: {} particles]", line(&f.header), f.header.particles);
                }
                if self.history.last().is_none_or(|h| h.step < f.header.step) {
                    self.history.push(f.header.clone());
                }
                self.frames += 1;
                self.frame = Some(f);
            }
        }
        Ok(())
    }
}

fn line(h: &Header) -> String {
    format!(
        "step {:6} t {:.5e} s dt {:.3e} s volume drift {:+.3e} kinetic {:.4e} particles {}",
        h.step, h.time, h.dt, h.volume_drift, h.kinetic_energy, h.particles
    )
}

/// Lists the runs streaming on this machine.
pub fn list() -> Result<Vec<String>, String> {
    shm::running().map_err(|e| e.to_string())
}

/// Attaches to `run` (or the only running run, or waits for one to start) and shows it until
/// the run ends or the user quits.
pub fn monitor(run: Option<String>, wait: Duration, mut view: View) -> Result<(), String> {
    let t0 = Instant::now();
    let run_id = match run {
        Some(r) => r,
        None => loop {
            let runs = list()?;
            match runs.len() {
                1 => break runs[0].clone(),
                0 if t0.elapsed() < wait => std::thread::sleep(Duration::from_millis(200)),
                0 => return Err("no pfem run is streaming on this machine".into()),
                _ => return Err(format!("several runs are streaming; name one:\n  {}", runs.join("\n  "))),
            }
        },
    };
    let sub = shm::wait_for(&run_id, wait.saturating_sub(t0.elapsed())).map_err(|e| format!("run {run_id}: {e}"))?;
    eprintln!("pfem monitor: attached to {run_id}");
    view.lines |= !std::io::stdout().is_terminal();
    let sub = Rc::new(sub);
    let ask = sub.clone();
    let request = move || {
        if let Err(e) = ask.request_latest() {
            eprintln!("warning: {e}");
        }
    };
    request();
    let mut state = State::new();
    let mut source = move || -> Result<(Vec<Received>, bool), String> {
        let got = sub.drain().map_err(|e| e.to_string())?;
        Ok((got, sub.run_alive()))
    };
    show(&run_id, &mut state, &mut view, &mut source, &request)?;
    if let Some(mut r) = view.record.take() {
        r.finish()?;
    }
    Ok(())
}

/// Feeds a recording to the view, `speed` times faster than it ran (0: as fast as possible).
pub fn replay(path: &Path, speed: f64, mut view: View) -> Result<(), String> {
    let rec: Recording = pfem::core::stream::mcap::read(path)?;
    view.lines |= !std::io::stdout().is_terminal();
    // Merge by step: a step with a particle frame shows the frame instead of its diagnostics.
    let mut items: Vec<Received> = Vec::new();
    let mut frames = rec.frames.into_iter().peekable();
    let mut framed_step = None;
    for h in rec.diagnostics {
        while frames.peek().is_some_and(|f| f.header.step <= h.step) {
            let f = frames.next().expect("peeked");
            framed_step = Some(f.header.step);
            items.push(Received::Particles(f));
        }
        if framed_step != Some(h.step) {
            items.push(Received::Diagnostics(h));
        }
    }
    items.extend(frames.map(Received::Particles));
    let run_id = path.display().to_string();
    let mut state = State::new();
    let mut queue = items.into_iter();
    let start = Instant::now();
    let mut pending: Option<Received> = None;
    let mut source = move || -> Result<(Vec<Received>, bool), String> {
        let mut out = Vec::new();
        loop {
            let Some(r) = pending.take().or_else(|| queue.next()) else { return Ok((out, false)) };
            let wall = match &r {
                Received::Diagnostics(h) => h.wall,
                Received::Particles(f) => f.header.wall,
            };
            if speed > 0.0 && wall / speed > start.elapsed().as_secs_f64() {
                pending = Some(r);
                return Ok((out, true));
            }
            out.push(r);
        }
    };
    show(&run_id, &mut state, &mut view, &mut source, &|| {})?;
    if let Some(mut r) = view.record.take() {
        r.finish()?;
    }
    Ok(())
}

/// A series shown as a sparkline: its value at a step, given the step before.
type Series<'a> = (&'a str, &'a dyn Fn(&Header, Option<&Header>) -> f64);

type Source<'a> = dyn FnMut() -> Result<(Vec<Received>, bool), String> + 'a;

/// Shows what `source` delivers until it ends (lines) or the user quits; `request` asks for the
/// latest state.
fn show(
    run_id: &str,
    state: &mut State,
    view: &mut View,
    source: &mut Source,
    request: &dyn Fn(),
) -> Result<(), String> {
    if view.lines {
        loop {
            let (got, alive) = source()?;
            let idle = got.is_empty();
            for r in got {
                state.take(r, view)?;
            }
            if idle && !alive {
                break;
            }
            if idle {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        eprintln!("pfem monitor: {run_id} ended ({} steps, {} frames)", state.history.len(), state.frames);
        return Ok(());
    }
    let mut term = ratatui::init();
    let result = (|| -> Result<(), String> {
        let mut ended = false;
        loop {
            let (got, alive) = source()?;
            let idle = got.is_empty();
            for r in got {
                state.take(r, view)?;
            }
            ended |= idle && !alive;
            term.draw(|f| draw(f, run_id, state, view, ended)).map_err(|e| e.to_string())?;
            if event::poll(Duration::from_millis(50)).map_err(|e| e.to_string())? {
                if let Event::Key(k) = event::read().map_err(|e| e.to_string())? {
                    match k.code {
                        KeyCode::Char('q') | KeyCode::Esc => return Ok(()),
                        KeyCode::Char('r') => request(),
                        _ => {}
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result
}

fn draw(f: &mut ratatui::Frame, run_id: &str, s: &State, view: &View, ended: bool) {
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([
            Constraint::Length(3),
            Constraint::Length(7),
            Constraint::Length(7),
            Constraint::Length(7),
            Constraint::Min(8),
        ])
        .split(f.area());
    let last = s.history.last();
    let (progress, eta) = match last {
        Some(h) if h.end > 0.0 => {
            let p = (h.time / h.end).clamp(0.0, 1.0);
            let eta = if p > 0.0 { h.wall * (1.0 - p) / p } else { f64::NAN };
            (p, eta)
        }
        _ => (0.0, f64::NAN),
    };
    let title = format!(" pfem monitor: {run_id}{} (r: latest state, q: quit) ", if ended { ", ended" } else { "" });
    f.render_widget(
        Gauge::default()
            .block(Block::bordered().title(title))
            .gauge_style(Style::default().fg(Color::Cyan))
            .ratio(progress)
            .label(format!("{:.1} %, ETA {:.0} s", 100.0 * progress, eta)),
        rows[0],
    );
    let mut text = vec![];
    if let Some(h) = last {
        text.push(Line::from(format!(
            "step {}  t = {:.5e} / {:.4e} s  dt = {:.3e} s  particles {}  elements {}",
            h.step, h.time, h.end, h.dt, h.particles, h.elements
        )));
        text.push(Line::from(format!(
            "volume {:.6e} (drift {:+.3} %)  kinetic energy {:.4e}  wall {:.1} s",
            h.volume,
            100.0 * h.volume_drift,
            h.kinetic_energy,
            h.wall
        )));
        let figs: Vec<String> = h.figures.iter().map(|(k, v)| format!("{k} {v:.3}")).collect();
        text.push(Line::from(figs.join("  ")));
        let phases: Vec<String> = h.phases.iter().map(|(k, v)| format!("{k} {v:.2} s")).collect();
        text.push(Line::from(format!("phases: {}", phases.join("  "))));
    } else {
        text.push(Line::from("waiting for the first frame..."));
    }
    f.render_widget(Paragraph::new(text).block(Block::bordered().title(" state ")), rows[1]);
    let width = (rows[2].width / 5).saturating_sub(2) as usize;
    let tail: Vec<&Header> = s.history.iter().rev().take(width.max(1)).rev().collect();
    let spark = |name: &str, get: &dyn Fn(&Header, Option<&Header>) -> f64| {
        let v: Vec<f64> =
            tail.iter().enumerate().map(|(i, h)| get(h, if i > 0 { Some(tail[i - 1]) } else { None })).collect();
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        let span = if hi > lo { hi - lo } else { 1.0 };
        let data: Vec<u64> = v.iter().map(|x| (1.0 + 99.0 * (x - lo) / span) as u64).collect();
        (format!(" {name} [{lo:.2e}, {hi:.2e}] "), data)
    };
    // Per step between two headers (the cumulative values are differenced).
    let steps = |h: &Header, p: &Header| h.step.saturating_sub(p.step).max(1) as f64;
    let phase = |name: &'static str| {
        move |h: &Header, p: Option<&Header>| {
            p.map_or(0.0, |p| (h.phases.get(name).unwrap_or(&0.0) - p.phases.get(name).unwrap_or(&0.0)) / steps(h, p))
        }
    };
    let figures = |suffix: &'static str| {
        move |h: &Header, _: Option<&Header>| {
            h.figures.iter().filter(|(k, _)| k.ends_with(suffix)).map(|(_, v)| v).sum()
        }
    };
    let (remesh, assemble, solve, output) = (phase("remesh"), phase("assemble"), phase("solve"), phase("output"));
    let (solver, coupling) = (figures(".iterations_last_step"), figures(".coupling_iterations_last_step"));
    let charts: [[Series; 5]; 2] = [
        [
            ("dt", &|h, _| h.dt),
            ("volume drift", &|h, _| h.volume_drift),
            ("kinetic energy", &|h, _| h.kinetic_energy),
            ("solver iterations", &solver),
            ("coupling iterations", &coupling),
        ],
        [
            ("wall s/step", &|h, p| p.map_or(0.0, |p| (h.wall - p.wall) / steps(h, p))),
            ("remesh s/step", &remesh),
            ("assemble s/step", &assemble),
            ("solve s/step", &solve),
            ("output s/step", &output),
        ],
    ];
    for (row, charts) in charts.iter().enumerate() {
        let cells = Layout::default()
            .direction(Direction::Horizontal)
            .constraints([Constraint::Ratio(1, 5); 5])
            .split(rows[2 + row]);
        for (k, (name, get)) in charts.iter().enumerate() {
            let (title, data) = spark(name, *get);
            f.render_widget(Sparkline::default().block(Block::bordered().title(title)).data(&data), cells[k]);
        }
    }
    draw_particles(f, rows[4], s, view);
}

fn draw_particles(f: &mut ratatui::Frame, area: ratatui::layout::Rect, s: &State, view: &View) {
    let Some(fr) = &s.frame else {
        f.render_widget(Paragraph::new("no particle frame yet").block(Block::bordered()), area);
        return;
    };
    let (pos, dim) = fr.array("position").unwrap_or((&[], 2));
    let n = fr.header.particles;
    let values = pfem::plot::values(fr, &view.color).unwrap_or_else(|| vec![0.0; n]);
    let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let up = dim - 1;
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        xmin = xmin.min(pos[i * dim]);
        xmax = xmax.max(pos[i * dim]);
        ymin = ymin.min(pos[i * dim + up]);
        ymax = ymax.max(pos[i * dim + up]);
    }
    // Eight colour bins from blue to red.
    let palette = [
        Color::Blue,
        Color::LightBlue,
        Color::Cyan,
        Color::Green,
        Color::LightGreen,
        Color::Yellow,
        Color::LightRed,
        Color::Red,
    ];
    let mut bins: Vec<Vec<(f64, f64)>> = vec![Vec::new(); palette.len()];
    for i in 0..n {
        let t = if hi > lo { (values[i] - lo) / (hi - lo) } else { 0.5 };
        let b = ((t * palette.len() as f64) as usize).min(palette.len() - 1);
        bins[b].push((pos[i * dim], pos[i * dim + up]));
    }
    let title =
        format!(" particles at t = {:.4e} s, coloured by {} in [{lo:.3e}, {hi:.3e}] ", fr.header.time, view.color);
    f.render_widget(
        Canvas::default()
            .block(Block::bordered().title(title))
            .marker(Marker::Braille)
            .x_bounds([xmin, xmax.max(xmin + 1e-12)])
            .y_bounds([ymin, ymax.max(ymin + 1e-12)])
            .paint(move |ctx| {
                for (b, pts) in bins.iter().enumerate() {
                    ctx.draw(&Points { coords: pts, color: palette[b] });
                }
            }),
        area,
    );
}
