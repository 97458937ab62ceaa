//! Checkpoints: the whole state of a run, so that a restarted run continues bit for bit.
//!
//! Saved: particles with every column, the mesh, the remesher with its tessellation (repair
//! depends on it), the fields' and accelerators' internal states, prescribed motions, counters,
//! and the output bookkeeping. Encoded with postcard (compact, exact for f64), prefixed by a
//! magic string and the scene text's hash so that a checkpoint is never resumed with another
//! scene.

use super::ProbeTable;
use crate::math::Dim;
use crate::mesh::Mesh;
use crate::particles::ParticlesState;
use crate::remesher::{RemeshReport, Remesher};
use crate::simulation::{CouplingStats, Motion, PhaseTimes};
use serde::{Deserialize, Serialize};

/// 02: the saved 3D tessellation breaks in-sphere ties by the symbolic perturbation, which the
/// repair relies on (it does not retest facets whose points did not move); a 01 tessellation
/// may break them otherwise. 03: the remesher carries its mirror planes, the fluid's state its
/// pressure order (a 02 checkpoint cannot be decoded). 04: the remesher's configuration and
/// the tessellation's options carry the insertion order's seed (postcard stores fields by
/// position, so a 03 checkpoint cannot be decoded).
const MAGIC: &[u8; 8] = b"PFEMCK04";

/// Output bookkeeping carried across a restart.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OutputState {
    /// Probe rows so far.
    pub probes: ProbeTable,
    /// Frames written: (time, file relative to the output directory).
    pub frames: Vec<(f64, String)>,
    /// Next frame time.
    pub next_frame: f64,
    /// Next probe time.
    pub next_probe: f64,
    /// Next checkpoint time.
    pub next_checkpoint: f64,
    /// Particles at the start of the run.
    pub initial_particles: usize,
    /// Wall seconds of earlier segments.
    pub wall_seconds: f64,
}

/// The full state.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Checkpoint<D: Dim> {
    /// Scene dimension.
    pub dim: usize,
    /// Particles.
    pub particles: ParticlesState<D>,
    /// Mesh.
    pub mesh: Mesh<D>,
    /// Time, step, mesh version.
    pub time: f64,
    /// Steps.
    pub step: u64,
    /// Mesh version.
    pub mesh_version: u64,
    /// Remesher (with its tessellation).
    pub remesher: Remesher<D>,
    /// Field states, in scene order.
    pub fields: Vec<Vec<f64>>,
    /// Accelerator states.
    pub accelerators: Vec<Vec<u8>>,
    /// Motions.
    pub motions: Vec<Motion<D::Point>>,
    /// Inlets and the outflow domain, with their state.
    pub open: crate::open_boundaries::OpenBoundaries<D>,
    /// Coupling counters.
    pub coupling: Vec<CouplingStats>,
    /// Interface history for the predictor.
    pub interface_history: Vec<Option<Vec<f64>>>,
    /// Remeshes.
    pub remeshes: u64,
    /// Last remesh report.
    pub last_remesh: Option<RemeshReport>,
    /// Volume bookkeeping.
    pub initial_volume: f64,
    /// Largest relative volume change.
    pub max_volume_change: f64,
    /// Remeshing volume change.
    pub remesh_volume_change: f64,
    /// Remeshes whose volume change is not known.
    pub unmeasured_remeshes: u64,
    /// Last dt.
    pub last_dt: f64,
    /// Last dt before landing on an output time.
    pub last_free_dt: f64,
    /// Phase times.
    pub times: PhaseTimes,
    /// Output state.
    pub output: OutputState,
}

/// FNV-1a hash of the scene text.
pub fn scene_hash(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

impl<D: Dim> Checkpoint<D> {
    /// Encodes with the scene hash.
    pub fn encode(&self, scene: u64) -> Result<Vec<u8>, String> {
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&scene.to_le_bytes());
        out.extend(postcard::to_allocvec(self).map_err(|e| e.to_string())?);
        Ok(out)
    }

    /// Decodes, refusing another scene's checkpoint.
    pub fn decode(bytes: &[u8], scene: u64) -> Result<Self, String> {
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err("not a pfem checkpoint (or from another version)".into());
        }
        let h = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
        if h != scene {
            return Err("the checkpoint was written for another scene (its text changed)".into());
        }
        postcard::from_bytes(&bytes[16..]).map_err(|e| format!("corrupt checkpoint: {e}"))
    }
}
