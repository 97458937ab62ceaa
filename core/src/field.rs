//! The two extension points of pfem: a [`Field`] is one physics on the particles and mesh; a
//! [`Coupler`] links fields (a one-way transfer, or a two-way coupling iterated to convergence
//! on an interface vector). The coupling graph (`coupling::graph`) schedules both from what
//! they declare they read and write.

use crate::math::Dim;
use crate::particles::{AttrId, AttrKind};
use crate::remesher::RemeshChange;
use crate::world::World;
use std::borrow::Cow;
use std::collections::BTreeMap;

/// The particle positions, as an attribute that fields can declare they read or write (a field
/// that moves particles writes it).
pub fn position() -> AttrId {
    AttrId { name: Cow::Borrowed("position"), kind: AttrKind::Vector }
}

/// What a field or coupler reads and writes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Access {
    /// Attributes read.
    pub reads: Vec<AttrId>,
    /// Attributes written.
    pub writes: Vec<AttrId>,
}

impl Access {
    /// An access declaration from two lists.
    pub fn new(reads: impl IntoIterator<Item = AttrId>, writes: impl IntoIterator<Item = AttrId>) -> Self {
        Self { reads: reads.into_iter().collect(), writes: writes.into_iter().collect() }
    }
}

/// What a step (or a coupling iteration) is about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCtx {
    /// Time at the start of the step (s).
    pub time: f64,
    /// Step size (s).
    pub dt: f64,
    /// Step number (0 for the first step).
    pub step: u64,
    /// Coupling iteration within the step (0 outside iterated blocks, or for the first).
    pub iteration: usize,
}

/// What a field reports about one advance.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepInfo {
    /// Nonlinear or linear iterations the field needed.
    pub iterations: usize,
    /// Final residual of those iterations (0 when not applicable).
    pub residual: f64,
    /// Seconds spent assembling systems.
    pub assemble_seconds: f64,
    /// Seconds spent solving them.
    pub solve_seconds: f64,
}

/// Why a field or coupler failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldError {
    /// A required attribute or setting is missing or inconsistent.
    #[error("{field}: {reason}")]
    Setup {
        /// Field name.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The solution stopped making sense (NaN, divergence, solver failure).
    #[error("{field} diverged at step {step}, t = {time:.6e} s: {reason}")]
    Diverged {
        /// Field name.
        field: String,
        /// Step number.
        step: u64,
        /// Time (s).
        time: f64,
        /// What happened and where.
        reason: String,
    },
}

/// One physics.
pub trait Field<D: Dim>: Send {
    /// The field's name in the scene (unique).
    fn name(&self) -> &str;

    /// Attributes it reads and writes (the graph orders fields by these).
    fn access(&self) -> Access;

    /// Registers its columns on the particles and checks the world has what it needs.
    fn setup(&mut self, world: &mut World<D>) -> Result<(), FieldError>;

    /// The largest stable time step it allows now (CFL, Fourier...), if it limits one.
    fn stable_dt(&self, _world: &World<D>) -> Option<f64> {
        None
    }

    /// Advances one step (or one coupling iteration: `ctx.iteration`, restarting from the
    /// state at the start of the step, which the graph restores for declared attributes).
    fn advance(&mut self, ctx: &StepCtx, world: &mut World<D>) -> Result<StepInfo, FieldError>;

    /// The step was accepted (after all iterations): commit internal state.
    fn end_step(&mut self, _world: &World<D>) {}

    /// Particles were added or removed by remeshing (their attributes are already set).
    fn on_remesh(&mut self, _change: &RemeshChange, _world: &mut World<D>) {}

    /// Figures for the run summary.
    fn figures(&self) -> BTreeMap<String, f64> {
        BTreeMap::new()
    }

    /// Every key `figures` reports at some point, also those it has only after a step: `figure`
    /// probes are checked against these before the run starts.
    fn figure_keys(&self) -> Vec<String> {
        self.figures().into_keys().collect()
    }

    /// Internal state not held in particle attributes, for checkpoints.
    fn save_state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// Restores what [`save_state`](Self::save_state) saved.
    fn load_state(&mut self, _state: &[f64]) -> Result<(), FieldError> {
        Ok(())
    }
}

/// How a coupler acts.
#[derive(Debug, Clone, PartialEq)]
pub enum CouplingKind {
    /// Runs once per step like a field, in dependency order.
    Transfer,
    /// Closes a cycle of fields: the block is iterated until the interface vector converges.
    Iterated(IterSettings),
}

/// Settings of an iterated coupling.
#[derive(Debug, Clone, PartialEq)]
pub struct IterSettings {
    /// Convergence test on the interface residual.
    pub convergence: crate::coupling::Convergence,
    /// Iterations per step before giving up.
    pub max_iterations: usize,
    /// Accelerator.
    pub accelerator: crate::coupling::AcceleratorConfig,
    /// Start each step from a linear extrapolation of the last two converged interfaces.
    pub extrapolate: bool,
}

/// A link between fields.
pub trait Coupler<D: Dim>: Send {
    /// The coupler's name in the scene (unique).
    fn name(&self) -> &str;

    /// Transfer or iterated.
    fn kind(&self) -> CouplingKind;

    /// For a transfer: attributes read and written. For an iterated coupling: `writes` holds
    /// the interface attribute(s) the accelerator drives (written by a field of the cycle).
    fn access(&self) -> Access;

    /// Registers columns it needs.
    fn setup(&mut self, _world: &mut World<D>) -> Result<(), FieldError> {
        Ok(())
    }

    /// A transfer's work for one step.
    fn transfer(&mut self, _ctx: &StepCtx, _world: &mut World<D>) -> Result<(), FieldError> {
        Ok(())
    }

    /// Iterated: the interface vector from the world.
    fn gather(&self, _world: &World<D>, _x: &mut Vec<f64>) {}

    /// Iterated: writes the interface vector into the world.
    fn scatter(&self, _x: &[f64], _world: &mut World<D>) {}

    /// Iterated: quantities whose change between iterations must also converge (for instance
    /// the pressure when the accelerator drives the wall position).
    fn monitored(&self, _world: &World<D>, _y: &mut Vec<f64>) {}

    /// Iterated: sizes of the sub-vectors of the interface vector (one per physical quantity),
    /// for per-field scaling by the accelerator. Default: one block.
    fn blocks(&self, world: &World<D>) -> Vec<usize> {
        let mut x = Vec::new();
        self.gather(world, &mut x);
        vec![x.len()]
    }
}
