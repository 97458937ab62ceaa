//! PNG pictures: the monitor's particle snapshots (`pfem monitor --png DIR`) and the font the
//! plots of `cargo xtask` share.
//!
//! plotters draws text with ab_glyph from TrueType bytes and bundles no font, so one is loaded
//! at run time (DejaVu Sans from the system, or `PFEM_FONT`). Without one a snapshot is still
//! drawn, without its labels.

use crate::core::particles::Flags;
use crate::core::stream::Frame;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where a TrueType font is looked for, after `PFEM_FONT`.
const FONTS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the labels' font as plotters' "sans-serif" (once per process).
pub fn register_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let path = std::env::var_os("PFEM_FONT")
            .map(PathBuf::from)
            .or_else(|| FONTS.iter().map(PathBuf::from).find(|p| p.exists()))
            .ok_or("no TrueType font for the plot labels (install fonts-dejavu-core or set PFEM_FONT)")?;
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        // plotters keeps the font for the life of the process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{}: not a TrueType font", path.display()))
    })
    .clone()
}

/// A colour of the map from blue (0) over cyan, green and yellow to red (1).
pub fn colour_map(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] =
        [(0.19, 0.21, 0.58), (0.12, 0.62, 0.84), (0.30, 0.73, 0.37), (0.98, 0.82, 0.22), (0.84, 0.15, 0.16)];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let k = (t as usize).min(STOPS.len() - 2);
    let f = t - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let c = |x: f64, y: f64| (255.0 * (x + f * (y - x))).round() as u8;
    RGBColor(c(a.0, b.0), c(a.1, b.1), c(a.2, b.2))
}

/// Per-particle values of `name` (the magnitude for a vector; None when the frame lacks it).
pub fn values(fr: &Frame, name: &str) -> Option<Vec<f64>> {
    let n = fr.header.particles;
    match fr.array(name)? {
        (v, 1) => Some(v.to_vec()),
        (v, c) => Some((0..n).map(|i| v[i * c..(i + 1) * c].iter().map(|x| x * x).sum::<f64>().sqrt()).collect()),
    }
}

/// Range of the finite values (a unit range around a constant).
fn range(v: &[f64]) -> (f64, f64) {
    let (lo, hi) =
        v.iter().filter(|x| x.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    match (lo.is_finite(), hi > lo) {
        (false, _) => (0.0, 1.0),
        (true, false) => (lo - 0.5, lo + 0.5),
        (true, true) => (lo, hi),
    }
}

/// Pixel sizes of a snapshot.
const WIDTH: u32 = 1100;
const BAR: u32 = 120;
const TITLE: u32 = 40;
const MARGIN: u32 = 20;

/// Writes a PNG of the frame's particles (x against the vertical axis, equal scales): fluid
/// particles coloured by `attr` with a colour bar, walls grey, the time and step in the title.
/// Written as a temporary file and renamed, so a reader never sees half a picture.
pub fn snapshot(path: &Path, fr: &Frame, attr: &str) -> Result<(), String> {
    let labels = register_font().is_ok();
    let n = fr.header.particles;
    let (pos, dim) = fr.array("position").ok_or("the frame has no positions")?;
    let up = dim - 1;
    let vals = values(fr, attr).ok_or_else(|| {
        let names: Vec<&str> = fr.header.arrays.iter().map(|a| a.name.as_str()).collect();
        format!("the run has no particle attribute {attr:?} (it has: {})", names.join(", "))
    })?;
    let flags: Vec<Flags> = fr
        .array("flags")
        .map(|(f, _)| f.iter().map(|&b| Flags::from_bits_truncate(b as u8)).collect())
        .unwrap_or_else(|| vec![Flags::FLUID; n]);
    let coloured: Vec<f64> = (0..n).filter(|&i| !flags[i].contains(Flags::WALL)).map(|i| vals[i]).collect();
    let (lo, hi) = range(&coloured);
    let (x0, x1) = range(&(0..n).map(|i| pos[i * dim]).collect::<Vec<_>>());
    let (y0, y1) = range(&(0..n).map(|i| pos[i * dim + up]).collect::<Vec<_>>());
    // Equal scales: the picture's height follows the domain's aspect.
    let plot_w = WIDTH - BAR - 2 * MARGIN;
    let scale = plot_w as f64 / (x1 - x0);
    let plot_h = ((y1 - y0) * scale).clamp(200.0, 1400.0) as u32;
    let scale = scale.min(plot_h as f64 / (y1 - y0));
    let height = plot_h + TITLE + 2 * MARGIN;
    let radius = (0.5 * scale * ((x1 - x0) * (y1 - y0) / n.max(1) as f64).sqrt()).clamp(1.0, 6.0) as i32;

    let tmp = path.with_extension("part.png");
    {
        let root = BitMapBackend::new(&tmp, (WIDTH, height)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| format!("{}: {e}", path.display());
        root.fill(&WHITE).map_err(e)?;
        let px = |i: usize| {
            let x = MARGIN as f64 + (pos[i * dim] - x0) * scale;
            let y = (TITLE + MARGIN + plot_h) as f64 - (pos[i * dim + up] - y0) * scale;
            (x.round() as i32, y.round() as i32)
        };
        // Walls first, the fluid over them.
        for i in (0..n).filter(|&i| flags[i].contains(Flags::WALL)) {
            root.draw(&Circle::new(px(i), radius, RGBColor(150, 150, 150).filled())).map_err(e)?;
        }
        for i in (0..n).filter(|&i| !flags[i].contains(Flags::WALL)) {
            let t = (vals[i] - lo) / (hi - lo);
            root.draw(&Circle::new(px(i), radius, colour_map(t).filled())).map_err(e)?;
        }
        // The colour bar, low at the bottom.
        let (bx, by0, by1) = ((WIDTH - BAR + 20) as i32, (TITLE + MARGIN + 20) as i32, (height - MARGIN - 20) as i32);
        for y in by0..by1 {
            let t = (by1 - y) as f64 / (by1 - by0) as f64;
            root.draw(&Rectangle::new([(bx, y), (bx + 24, y + 1)], colour_map(t).filled())).map_err(e)?;
        }
        root.draw(&Rectangle::new([(bx, by0), (bx + 24, by1)], BLACK.stroke_width(1))).map_err(e)?;
        if labels {
            let font = ("sans-serif", 18).into_font();
            let small = ("sans-serif", 14).into_font();
            let title = format!(
                "{}   t = {:.4} s   step {}   {} particles   coloured by {attr}",
                fr.header.scene, fr.header.time, fr.header.step, n
            );
            root.draw(&Text::new(title, (MARGIN as i32, 10), font)).map_err(e)?;
            root.draw(&Text::new(format!("{hi:.4e}"), (bx - 10, by0 - 18), small.clone())).map_err(e)?;
            root.draw(&Text::new(format!("{lo:.4e}"), (bx - 10, by1 + 4), small)).map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}
