//! What a run streams: a header of diagnostics and, at output times, the particle arrays.
//!
//! One binary layout serves shared memory, MCAP's raw channel and replay: the bytes `PFEM`, a
//! little-endian `u32` version and `u32` header length, the header as JSON, padding to 8 bytes,
//! then the arrays as little-endian f64, one after another, where the header's `arrays` say.
//! JSON keeps the header readable from any language; the arrays stay raw so a reader can use
//! them in place.

use crate::math::{Dim, Vector};
use crate::particles::AttrKind;
use crate::probes::lumped_mass;
use crate::simulation::Simulation;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

const MAGIC: &[u8; 4] = b"PFEM";
const VERSION: u32 = 1;

/// The diagnostics of one step (every frame has them; particle frames add arrays).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
pub struct Header {
    /// Run id (printed at start; the service names derive from it).
    pub run_id: String,
    /// Scene file.
    pub scene: String,
    /// 2 or 3.
    pub dim: u8,
    /// Step number.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// End time (s).
    pub end: f64,
    /// Last step size (s).
    pub dt: f64,
    /// Particles.
    pub particles: usize,
    /// Mesh elements.
    pub elements: usize,
    /// Meshed volume (m^3, m^2 in 2D).
    pub volume: f64,
    /// Relative volume change since the start.
    pub volume_drift: f64,
    /// Kinetic energy, sum of 1/2 m_i |v_i|^2 over lumped nodal masses (J, J/m in 2D); 0
    /// without a velocity attribute.
    pub kinetic_energy: f64,
    /// Wall seconds since the run started.
    pub wall: f64,
    /// Cumulative seconds per phase (remesh, assemble, solve, couple, output).
    pub phases: BTreeMap<String, f64>,
    /// Field figures (solver iterations and the like) and coupling iterations, by name.
    pub figures: BTreeMap<String, f64>,
    /// The arrays that follow the header (empty for a diagnostics-only frame).
    pub arrays: Vec<ArrayLayout>,
}

/// Where one array lies in the data part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ArrayLayout {
    /// Attribute name (`position`, `velocity`, `pressure`, `material`, `flags`, ...).
    pub name: String,
    /// Components per particle.
    pub components: usize,
    /// Offset in f64 from the start of the data part.
    pub offset: usize,
}

/// A header with its arrays.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Diagnostics and layout.
    pub header: Header,
    /// Array values, in the header's order.
    pub arrays: Vec<Vec<f64>>,
}

/// A frame could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not a pfem frame or a different version.
    #[error("not a pfem frame (version {0} expected)", VERSION)]
    Magic,
    /// Shorter than its header says.
    #[error("truncated frame: {0}")]
    Truncated(String),
    /// The header is not valid JSON.
    #[error("frame header: {0}")]
    Header(#[from] serde_json::Error),
}

impl Header {
    /// The diagnostics of the simulation's current state.
    pub fn of<D: Dim>(sim: &Simulation<D>, run_id: &str, scene: &str, wall: f64) -> Header {
        let w = &sim.world;
        let volume = sim.volume_now;
        let t = &sim.times;
        let phases = [
            ("remesh", t.remesh),
            ("assemble", t.assemble),
            ("solve", t.solve),
            ("couple", t.couple),
            ("output", t.output),
        ];
        let mut figures = BTreeMap::new();
        for f in &sim.fields {
            for (k, v) in f.figures() {
                figures.insert(format!("{}.{k}", f.name()), v);
            }
        }
        for c in &sim.coupling {
            figures.insert(format!("{}.iterations", c.name), c.mean());
            figures.insert(format!("{}.coupling_iterations_last_step", c.name), c.last as f64);
        }
        Header {
            run_id: run_id.to_string(),
            scene: scene.to_string(),
            dim: D::N as u8,
            step: w.step,
            time: w.time,
            end: sim.time.end,
            dt: sim.last_dt,
            particles: w.particles.len(),
            elements: w.mesh.len(),
            volume,
            volume_drift: if sim.initial_volume > 0.0 { volume / sim.initial_volume - 1.0 } else { 0.0 },
            kinetic_energy: kinetic_energy(sim),
            wall,
            phases: phases.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            figures,
            arrays: Vec::new(),
        }
    }
}

/// 1/2 sum m_i |v_i|^2 with the lumped nodal masses of [`lumped_mass`].
fn kinetic_energy<D: Dim>(sim: &Simulation<D>) -> f64 {
    let Some(v) = sim.world.particles.values_f64("velocity") else { return 0.0 };
    let m = lumped_mass(&sim.world);
    m.iter().zip(v.chunks_exact(D::N)).map(|(m, v)| 0.5 * m * v.iter().map(|x| x * x).sum::<f64>()).sum()
}

impl Frame {
    /// A diagnostics-only frame.
    pub fn diagnostics(header: Header) -> Frame {
        Frame { header: Header { arrays: Vec::new(), ..header }, arrays: Vec::new() }
    }

    /// The header plus every particle array: positions, each scalar and vector attribute, the
    /// material and the flags (as f64: exact for these small integers).
    pub fn particles<D: Dim>(sim: &Simulation<D>, header: Header) -> Frame {
        let p = &sim.world.particles;
        let mut named: Vec<(String, usize, Vec<f64>)> = Vec::new();
        named.push(("position".into(), D::N, p.positions().iter().flat_map(|x| x.coords().to_vec()).collect()));
        for a in p.attributes() {
            let components = match a.kind {
                AttrKind::Scalar | AttrKind::Index => 1,
                AttrKind::Vector => D::N,
            };
            if let Some(v) = p.values_f64(&a.name) {
                named.push((a.name.to_string(), components, v));
            }
        }
        named.push(("material".into(), 1, p.materials().iter().map(|&m| m as f64).collect()));
        named.push(("flags".into(), 1, p.flags().iter().map(|f| f.bits() as f64).collect()));
        let mut offset = 0;
        let mut layout = Vec::with_capacity(named.len());
        let mut arrays = Vec::with_capacity(named.len());
        for (name, components, v) in named {
            layout.push(ArrayLayout { name, components, offset });
            offset += v.len();
            arrays.push(v);
        }
        Frame { header: Header { arrays: layout, ..header }, arrays }
    }

    /// The array called `name` with its component count.
    pub fn array(&self, name: &str) -> Option<(&[f64], usize)> {
        let k = self.header.arrays.iter().position(|a| a.name == name)?;
        Some((&self.arrays[k], self.header.arrays[k].components))
    }

    /// The frame ready to be written: the header serialised once, its encoded size known
    /// before the buffer (a loaned shared-memory sample) is taken.
    pub fn encoding(&self) -> Encoding<'_> {
        Encoding { json: serde_json::to_vec(&self.header).expect("a frame header serialises"), arrays: &self.arrays }
    }

    /// Encodes into a new buffer.
    pub fn encode(&self) -> Vec<u8> {
        let e = self.encoding();
        let mut out = vec![0u8; e.len()];
        e.write(&mut out);
        out
    }

    /// Decodes a frame.
    pub fn decode(bytes: &[u8]) -> Result<Frame, DecodeError> {
        let header = Self::decode_header(bytes)?;
        let start = data_start(header_len(bytes)?);
        let mut arrays = Vec::with_capacity(header.arrays.len());
        let total = bytes.len().saturating_sub(start) / 8;
        for a in &header.arrays {
            let end = a.offset + header.particles * a.components;
            if end > total {
                return Err(DecodeError::Truncated(format!("array `{}`", a.name)));
            }
            let v = bytes[start + 8 * a.offset..start + 8 * end]
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect();
            arrays.push(v);
        }
        Ok(Frame { header, arrays })
    }

    /// Decodes only the header (a monitor that shows diagnostics needs no arrays).
    pub fn decode_header(bytes: &[u8]) -> Result<Header, DecodeError> {
        let len = header_len(bytes)?;
        if bytes.len() < 12 + len {
            return Err(DecodeError::Truncated("header".into()));
        }
        Ok(serde_json::from_slice(&bytes[12..12 + len])?)
    }
}

fn header_len(bytes: &[u8]) -> Result<usize, DecodeError> {
    if bytes.len() < 12 || &bytes[..4] != MAGIC || bytes[4..8] != VERSION.to_le_bytes() {
        return Err(DecodeError::Magic);
    }
    Ok(u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize)
}

fn data_start(json_len: usize) -> usize {
    (12 + json_len).div_ceil(8) * 8
}

/// A frame with its header serialised (see [`Frame::encoding`]).
pub struct Encoding<'a> {
    json: Vec<u8>,
    arrays: &'a [Vec<f64>],
}

impl Encoding<'_> {
    /// Encoded size in bytes.
    pub fn len(&self) -> usize {
        data_start(self.json.len()) + 8 * self.arrays.iter().map(Vec::len).sum::<usize>()
    }

    /// Never empty: the magic and the header are always there.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Writes the frame into `out`, exactly [`len`](Self::len) bytes.
    pub fn write(&self, out: &mut [u8]) {
        let json = &self.json;
        out[..4].copy_from_slice(MAGIC);
        out[4..8].copy_from_slice(&VERSION.to_le_bytes());
        out[8..12].copy_from_slice(&(json.len() as u32).to_le_bytes());
        out[12..12 + json.len()].copy_from_slice(json);
        let start = data_start(json.len());
        out[12 + json.len()..start].fill(0);
        let mut at = start;
        for v in self.arrays {
            for x in v {
                out[at..at + 8].copy_from_slice(&x.to_le_bytes());
                at += 8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_survives_encoding_and_decoding() {
        let f = Frame {
            header: Header {
                run_id: "r".into(),
                step: 7,
                time: 0.5,
                arrays: vec![
                    ArrayLayout { name: "position".into(), components: 2, offset: 0 },
                    ArrayLayout { name: "pressure".into(), components: 1, offset: 4 },
                ],
                particles: 2,
                ..Header::default()
            },
            arrays: vec![vec![0.0, 1.0, 2.0, -3.5], vec![f64::MIN_POSITIVE, 1e300]],
        };
        let bytes = f.encode();
        assert_eq!(bytes.len(), f.encoding().len());
        assert_eq!(Frame::decode(&bytes).unwrap(), f);
        assert_eq!(f.array("pressure"), Some((&[f64::MIN_POSITIVE, 1e300][..], 1)));
        assert!(matches!(Frame::decode(b"nope, not a frame"), Err(DecodeError::Magic)));
        assert!(Frame::decode(&bytes[..bytes.len() - 8]).is_err());
    }
}
