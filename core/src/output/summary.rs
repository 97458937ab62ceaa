//! `summary.json`: what a run did, with the figures every issue asks for.

use crate::simulation::PhaseTimes;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Particle counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// At the start.
    pub initial: usize,
    /// At the end.
    pub r#final: usize,
    /// Injected by inlets.
    #[serde(default)]
    pub injected: u64,
    /// Removed for leaving the domain.
    #[serde(default)]
    pub left_domain: u64,
}

/// Domain measure (area in 2D, volume in 3D).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VolumeSummary {
    /// Of the first mesh.
    pub initial: f64,
    /// Of the last mesh.
    pub r#final: f64,
    /// Largest |V - V0| / V0 over the run.
    pub max_rel_change: f64,
    /// Change created or destroyed by remeshing (sum over remeshes, signed), relative to V0;
    /// the rest of `final/initial - 1` is the solver's.
    pub remesh_rel_change: f64,
}

/// One iterated coupling.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CouplingSummary {
    /// Mean coupling iterations per step.
    pub mean_iterations: f64,
    /// Most in one step.
    pub max_iterations: usize,
    /// Steps that hit the limit.
    pub unconverged_steps: u64,
}

/// The run summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// `completed`, `interrupted`, `step-limit` or `diverged`.
    pub status: String,
    /// Why it stopped early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// The scene file.
    pub scene: String,
    /// Dimension.
    pub dim: usize,
    /// Steps taken.
    pub steps: u64,
    /// Remeshes (the first mesh included).
    pub remeshes: u64,
    /// Simulated time reached in s.
    pub time: f64,
    /// Wall time in s (all segments of a resumed run).
    pub wall_seconds: f64,
    /// Wall time by phase.
    pub phase_seconds: PhaseTimes,
    /// Mean wall time per step in ms.
    pub ms_per_step: f64,
    /// Particle counts.
    pub particles: Counts,
    /// Domain measure.
    pub volume: VolumeSummary,
    /// Per-field figures.
    pub fields: BTreeMap<String, BTreeMap<String, f64>>,
    /// Iterated couplings.
    pub couplings: BTreeMap<String, CouplingSummary>,
}
