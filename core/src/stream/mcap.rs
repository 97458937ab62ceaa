//! MCAP recordings of a run's frames, zstd-compressed, with three channels:
//! - `/diagnostics`: each step's header as JSON (schema: JSON Schema of [`Header`]);
//! - `/particles`: `foxglove.PointCloud` as JSON, so Foxglove Studio draws the particles
//!   (x, y, z and every scalar attribute as float64 fields);
//! - `/frames`: the raw pfem frame (see `frame`), its layout in the channel metadata, which
//!   `pfem replay` reads back.
//!
//! Log times are simulated times in nanoseconds. The file is written as `FILE.part` and renamed
//! when the recording is finished, so a recording on disk is always complete.

use super::FrameSink;
use super::frame::{Frame, Header};
use base64::Engine;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Topic names.
pub const DIAGNOSTICS: &str = "/diagnostics";
/// Topic names.
pub const PARTICLES: &str = "/particles";
/// Topic names.
pub const FRAMES: &str = "/frames";
/// Message encoding of the raw channel.
pub const FRAME_ENCODING: &str = "pfem.frame.v1";

/// Writes a recording.
pub struct Recorder {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    path: PathBuf,
    part: PathBuf,
    channels: [u16; 3],
    sequence: u32,
    /// Messages written.
    pub messages: u64,
}

fn err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("{}: {e}", path.display())
}

impl Recorder {
    /// Starts a recording at `path`.
    pub fn create(path: &Path) -> Result<Recorder, String> {
        let part = path.with_extension("mcap.part");
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
        }
        let file = std::fs::File::create(&part).map_err(|e| err(&part, e))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("pfem")
            .create(BufWriter::new(file))
            .map_err(|e| err(&part, e))?;
        let schema = serde_json::to_vec(&schemars::schema_for!(Header)).expect("schema serialises");
        let diag_schema = w.add_schema("pfem.Diagnostics", "jsonschema", &schema).map_err(|e| err(&part, e))?;
        let pc_schema = w
            .add_schema("foxglove.PointCloud", "jsonschema", POINT_CLOUD_SCHEMA.as_bytes())
            .map_err(|e| err(&part, e))?;
        let none = BTreeMap::new();
        let diagnostics = w.add_channel(diag_schema, DIAGNOSTICS, "json", &none).map_err(|e| err(&part, e))?;
        let particles = w.add_channel(pc_schema, PARTICLES, "json", &none).map_err(|e| err(&part, e))?;
        let layout = BTreeMap::from([
            (
                "layout".to_string(),
                "bytes 'PFEM', u32 LE version (1), u32 LE header length, the header as JSON, zero \
                 padding to a multiple of 8, then f64 LE arrays: array k starts at f64 offset \
                 header.arrays[k].offset and holds header.particles * components values"
                    .to_string(),
            ),
            ("header_schema".to_string(), "pfem.Diagnostics (channel /diagnostics)".to_string()),
        ]);
        let frames = w.add_channel(0, FRAMES, FRAME_ENCODING, &layout).map_err(|e| err(&part, e))?;
        Ok(Recorder {
            writer: Some(w),
            path: path.to_path_buf(),
            part,
            channels: [diagnostics, particles, frames],
            sequence: 0,
            messages: 0,
        })
    }

    fn write(&mut self, channel: usize, time: f64, data: &[u8]) -> Result<(), String> {
        let Some(w) = self.writer.as_mut() else { return Err(err(&self.path, "recording already finished")) };
        let t = (time.max(0.0) * 1e9).round() as u64;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[channel],
            sequence: self.sequence,
            log_time: t,
            publish_time: t,
        };
        self.sequence = self.sequence.wrapping_add(1);
        w.write_to_known_channel(&header, data).map_err(|e| err(&self.part, e))?;
        self.messages += 1;
        Ok(())
    }
}

impl FrameSink for Recorder {
    fn diagnostics(&mut self, frame: &Frame) -> Result<(), String> {
        let json = serde_json::to_vec(&frame.header).expect("a header serialises");
        self.write(0, frame.header.time, &json)
    }

    fn particles(&mut self, frame: &Frame) -> Result<(), String> {
        self.diagnostics(frame)?;
        self.write(1, frame.header.time, &point_cloud(frame))?;
        self.write(2, frame.header.time, &frame.encode())
    }

    fn finish(&mut self) -> Result<(), String> {
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| err(&self.part, e))?;
            drop(w);
            std::fs::rename(&self.part, &self.path).map_err(|e| err(&self.path, e))?;
        }
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// The frame as a `foxglove.PointCloud` JSON message: x, y, z (z = 0 in 2D) and each scalar
/// array as float64 fields, packed per point.
pub fn point_cloud(frame: &Frame) -> Vec<u8> {
    let h = &frame.header;
    let n = h.particles;
    let (pos, dim) = frame.array("position").unwrap_or((&[], h.dim as usize));
    let scalars: Vec<(&str, &[f64])> = h
        .arrays
        .iter()
        .zip(&frame.arrays)
        .filter(|(a, _)| a.components == 1)
        .map(|(a, v)| (a.name.as_str(), v.as_slice()))
        .collect();
    let stride = 8 * (3 + scalars.len());
    let mut data = Vec::with_capacity(n * stride);
    for i in 0..n {
        for k in 0..3 {
            let x = if k < dim { pos.get(i * dim + k).copied().unwrap_or(0.0) } else { 0.0 };
            data.extend_from_slice(&x.to_le_bytes());
        }
        for (_, v) in &scalars {
            data.extend_from_slice(&v[i].to_le_bytes());
        }
    }
    // Field type 8 is FLOAT64 in foxglove.NumericType.
    let mut fields = vec![
        serde_json::json!({"name": "x", "offset": 0, "type": 8}),
        serde_json::json!({"name": "y", "offset": 8, "type": 8}),
        serde_json::json!({"name": "z", "offset": 16, "type": 8}),
    ];
    for (k, (name, _)) in scalars.iter().enumerate() {
        fields.push(serde_json::json!({"name": name, "offset": 24 + 8 * k, "type": 8}));
    }
    let nanos = (h.time.max(0.0) * 1e9).round() as u64;
    let msg = serde_json::json!({
        "timestamp": {"sec": nanos / 1_000_000_000, "nsec": nanos % 1_000_000_000},
        "frame_id": "pfem",
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "point_stride": stride,
        "fields": fields,
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    });
    serde_json::to_vec(&msg).expect("a point cloud serialises")
}

/// What a recording holds, in log-time order.
pub struct Recording {
    /// Every diagnostics header.
    pub diagnostics: Vec<Header>,
    /// Every particle frame.
    pub frames: Vec<Frame>,
}

/// Reads a recording made by [`Recorder`] (or a monitor).
pub fn read(path: &Path) -> Result<Recording, String> {
    let bytes = std::fs::read(path).map_err(|e| err(path, e))?;
    let mut rec = Recording { diagnostics: Vec::new(), frames: Vec::new() };
    for m in mcap::MessageStream::new(&bytes).map_err(|e| err(path, e))? {
        let m = m.map_err(|e| err(path, e))?;
        match m.channel.topic.as_str() {
            DIAGNOSTICS => rec.diagnostics.push(serde_json::from_slice(&m.data).map_err(|e| err(path, e))?),
            FRAMES => rec.frames.push(Frame::decode(&m.data).map_err(|e| err(path, e))?),
            _ => {}
        }
    }
    Ok(rec)
}

/// JSON Schema of `foxglove.PointCloud` (the fields Foxglove reads), after Foxglove's published
/// schema for that message.
const POINT_CLOUD_SCHEMA: &str = r#"{
  "title": "foxglove.PointCloud",
  "description": "A collection of N-dimensional points, which may contain additional fields with information like normals, intensity, etc.",
  "$comment": "Generated by pfem from the foxglove.PointCloud message definition",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "frame_id": {"type": "string"},
    "pose": {"type": "object", "properties": {
      "position": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
      "orientation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}}},
    "point_stride": {"type": "integer", "minimum": 0},
    "fields": {"type": "array", "items": {"type": "object", "properties": {
      "name": {"type": "string"}, "offset": {"type": "integer", "minimum": 0},
      "type": {"type": "integer", "description": "foxglove.NumericType: 1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 FLOAT32, 8 FLOAT64"}}}},
    "data": {"type": "string", "contentEncoding": "base64"}
  }
}"#;
