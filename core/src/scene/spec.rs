//! What a scene file says, key by key. Every key is documented here; `cargo xtask scene-docs`
//! renders these doc comments (through their JSON schema) into `docs/scene-reference.md`.

use crate::remesher::RemeshConfig;
use crate::world::Material;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A scene: everything one simulation needs. Fields and couplers (plugins) are given as
/// `[[fields]]` and `[[couplers]]` tables with a `type` key; `pfem fields` lists them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    /// Spatial dimension: 2 or 3.
    pub dim: u8,
    /// Particle spacing h in m: bodies are filled with particles this far apart, and remeshing
    /// measures elements against it.
    pub h: f64,
    /// Gravity in m/s^2, one value per axis (default: no gravity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<Vec<f64>>,
    /// Build a mesh over the particles (false for scenes whose fields need none, such as the 1D
    /// tube, whose fields create their own particles).
    #[serde(default = "yes")]
    pub mesh: bool,
    /// Time control.
    pub time: TimeSpec,
    /// What is written and how often.
    #[serde(default)]
    pub output: OutputSpec,
    /// Remeshing (seed section 2.2). Omit it to keep the first mesh for the whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remesh: Option<RemeshConfig>,
    /// Materials by name (`[materials.water]`); bodies refer to them.
    #[serde(default)]
    pub materials: BTreeMap<String, Material>,
    /// Bodies filled with particles.
    #[serde(default)]
    pub bodies: Vec<BodySpec>,
    /// Regions that set initial attribute values of the particles inside them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub regions: Vec<RegionSpec>,
    /// Inlets: boxes of fluid particles moving at a prescribed velocity, renewed at their
    /// upstream face, released at the downstream one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inlets: Vec<InletSpec>,
    /// Outflow: fluid particles that leave this box are removed after each step (walls are
    /// never removed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub domain: Option<BoxShape>,
    /// Probes: the columns of `probes.csv`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub probes: Vec<ProbeSpec>,
}

/// Time control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// End time in s.
    pub end: f64,
    /// Fixed step in s. Give `dt` or `adaptive`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    /// Adaptive step: the smallest stable step the fields report, times a safety factor, within
    /// bounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<AdaptiveDt>,
    /// Stop after this many steps even before `end`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_steps: Option<u64>,
}

/// Adaptive time stepping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveDt {
    /// First step in s.
    pub initial: f64,
    /// Smallest step in s: needing less stops the run with a diagnostic.
    pub min: f64,
    /// Largest step in s.
    pub max: f64,
    /// Fraction of the fields' stable step taken (0 < safety <= 1).
    #[serde(default = "default_safety")]
    pub safety: f64,
    /// Largest growth factor from one step to the next.
    #[serde(default = "default_growth")]
    pub growth: f64,
}

fn yes() -> bool {
    true
}

fn default_safety() -> f64 {
    0.5
}
fn default_growth() -> f64 {
    1.2
}

/// Output files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSpec {
    /// Base name of `NAME.pvd` and `frames/NAME_<k>.vtu` (default: the scene file's name).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Simulated seconds between VTU frames (default: first and last state only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frames_every: Option<f64>,
    /// Simulated seconds between rows of `probes.csv` (default: every step).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probes_every: Option<f64>,
    /// Simulated seconds between checkpoints (default: only when the run stops or ends).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<f64>,
    /// Write VTU frames at all.
    pub vtu: bool,
}

impl Default for OutputSpec {
    fn default() -> Self {
        Self { name: None, frames_every: None, probes_every: None, checkpoint_every: None, vtu: true }
    }
}

/// What a body's particles are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum BodyKind {
    /// Fluid particles (they move with the flow).
    Fluid,
    /// Wall particles: fixed, or moving with a prescribed motion; never removed.
    Wall,
    /// Solid particles.
    Solid,
}

/// Axis-aligned box (a rectangle in 2D).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BoxShape {
    /// Lower corner in m, one value per axis.
    pub min: Vec<f64>,
    /// Upper corner in m.
    pub max: Vec<f64>,
}

/// Disc (2D) or ball (3D).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BallShape {
    /// Centre in m.
    pub center: Vec<f64>,
    /// Radius in m.
    pub radius: f64,
}

/// Polygon (2D), given by its corners in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PolygonShape {
    /// Corners `[[x, y], ...]` in m (the polygon closes itself).
    pub points: Vec<[f64; 2]>,
}

/// A gmsh `.msh` (format 4) file: in 2D its boundary lines (or surface triangles) bound the
/// region; in 3D its surface triangles must close a volume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshShape {
    /// Path to the `.msh` file, relative to the scene file.
    pub file: String,
    /// Only elements of this physical group tag (default: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physical: Option<i32>,
}

/// The shape keys shared by bodies and regions: give exactly one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Shape {
    /// Axis-aligned box.
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub box_: Option<BoxShape>,
    /// Disc or ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallShape>,
    /// Polygon (2D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<PolygonShape>,
    /// Region read from a gmsh file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<MeshShape>,
}

/// A prescribed motion: displacement `velocity * t + amplitude * sin(2 pi frequency t)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MotionSpec {
    /// Constant velocity in m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// Amplitude of a harmonic displacement in m, one value per axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<Vec<f64>>,
    /// Frequency of the harmonic displacement in Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency: Option<f64>,
}

/// A body: a shape filled with particles of one kind and material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// Fluid, wall or solid.
    pub kind: BodyKind,
    /// Material name (required for fluid and solid bodies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
    /// Axis-aligned box.
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub box_: Option<BoxShape>,
    /// Disc or ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallShape>,
    /// Polygon (2D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<PolygonShape>,
    /// Region read from a gmsh file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<MeshShape>,
    /// Particle spacing of this body in m (default: the scene's `h`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h: Option<f64>,
    /// Initial velocity in m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// Initial attribute values, e.g. `values = { temperature = 300.0 }` (the attribute must be
    /// one a field declares).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub values: BTreeMap<String, f64>,
    /// Prescribed motion (wall bodies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionSpec>,
}

impl BodySpec {
    /// The shape keys of this body.
    pub fn shape(&self) -> Shape {
        Shape {
            box_: self.box_.clone(),
            ball: self.ball.clone(),
            polygon: self.polygon.clone(),
            mesh: self.mesh.clone(),
        }
    }
}

/// An inlet: fluid enters through this box at a prescribed velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InletSpec {
    /// Material of the fluid that enters.
    pub material: String,
    /// The inlet box, filled on the scene's lattice like a body; the fluid enters through its
    /// upstream face and leaves the inlet through the downstream one (its length along the
    /// flow: at least h; 2-3 h is usual).
    #[serde(rename = "box")]
    pub box_: BoxShape,
    /// Velocity of the entering fluid in m/s, along one axis (e.g. `[0.5, 0.0]`).
    pub velocity: Vec<f64>,
    /// Values of scalar attributes of the entering particles, e.g. `{ temperature = 300.0 }`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub values: BTreeMap<String, f64>,
}

/// A region setting initial values of the particles inside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RegionSpec {
    /// Axis-aligned box.
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub box_: Option<BoxShape>,
    /// Disc or ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball: Option<BallShape>,
    /// Polygon (2D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon: Option<PolygonShape>,
    /// Region read from a gmsh file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<MeshShape>,
    /// Attribute values set inside, e.g. `{ tracer = 1.0 }`.
    #[serde(default)]
    pub values: BTreeMap<String, f64>,
    /// Velocity set inside, in m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
}

impl RegionSpec {
    /// The shape keys of this region.
    pub fn shape(&self) -> Shape {
        Shape {
            box_: self.box_.clone(),
            ball: self.ball.clone(),
            polygon: self.polygon.clone(),
            mesh: self.mesh.clone(),
        }
    }
}

/// What a probe measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ProbeKind {
    /// An attribute at a point (`attribute`, `at`), interpolated in the element containing it.
    Point,
    /// Largest coordinate along `axis` of the fluid particles connected to the bulk (the largest
    /// meshed component); isolated drops are left out.
    Front,
    /// Measure (area or volume, m^2 or m^3) of the mesh.
    Volume,
    /// Mass in kg (or kg/m in 2D) of the mesh, from the materials' densities.
    Mass,
    /// Kinetic energy in J (J/m in 2D), with lumped nodal masses.
    KineticEnergy,
    /// Largest value of an attribute.
    Max,
    /// Smallest value of an attribute.
    Min,
    /// Mean value of an attribute over the particles.
    Mean,
    /// Number of particles.
    Count,
    /// A figure a field reports (`figure = "<field>.<key>"`: the field's name, a dot and the
    /// figure's key under `fields.<field>` in summary.json), e.g. `thermal.heat_flow.hot`: its
    /// time series, where summary.json keeps only the last value. NaN while the field has not
    /// computed it yet.
    Figure,
}

/// Coordinate axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// First axis.
    X,
    /// Second axis.
    Y,
    /// Third axis (3D).
    Z,
}

impl Axis {
    /// Index of the axis.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// One column of `probes.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// Column name.
    pub name: String,
    /// What to measure.
    pub kind: ProbeKind,
    /// Attribute (point, max, min and mean probes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attribute: Option<String>,
    /// Component of a vector attribute (default: its magnitude).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub component: Option<usize>,
    /// Position of a point probe in m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<Vec<f64>>,
    /// Axis of a front probe.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<Axis>,
    /// Field figure of a `figure` probe: the field's name, a dot, the figure's key.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub figure: Option<String>,
    /// Only particles of this material (front, max, min, mean, count, kinetic-energy).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material: Option<String>,
}
