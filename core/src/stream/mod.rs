//! Live streaming of a run: frames (diagnostics every step, particle arrays at output times) to
//! whoever listens (shared memory) and to recordings (MCAP). See `frame` for the layout.

pub mod frame;
pub mod mcap;
pub mod shm;

pub use frame::{ArrayLayout, Frame, Header};

/// Where a run sends its frames. A sink must not slow the solver down: it may drop frames,
/// never wait for a reader.
pub trait FrameSink {
    /// A diagnostics frame (every step).
    fn diagnostics(&mut self, frame: &Frame) -> Result<(), String>;
    /// A particle frame (at output times).
    fn particles(&mut self, frame: &Frame) -> Result<(), String>;
    /// Whether this sink asks for a particle frame of the current state now (besides the ones
    /// at output times).
    fn wants_particles(&mut self) -> bool {
        false
    }
    /// Whether anyone receives this sink's diagnostics now: when no sink's are, the run skips
    /// building them (particle frames at output times are sent regardless).
    fn listening(&self) -> bool {
        true
    }
    /// The run ended: flush and close.
    fn finish(&mut self) -> Result<(), String> {
        Ok(())
    }
}

impl FrameSink for shm::Publisher {
    fn diagnostics(&mut self, frame: &Frame) -> Result<(), String> {
        self.send(frame).map_err(|e| e.to_string())
    }
    fn particles(&mut self, frame: &Frame) -> Result<(), String> {
        self.send(frame).map_err(|e| e.to_string())
    }
    fn wants_particles(&mut self) -> bool {
        // A failing request channel only loses requests; the frames still go out.
        self.requested().unwrap_or(false)
    }
    /// Only while monitors are attached. One that attaches later receives the last particle
    /// frame (history) and the diagnostics from its first step on; building them for no one
    /// was 1 % of a fractional-step dam-break step (the kinetic energy's lumped masses, the
    /// figure map).
    fn listening(&self) -> bool {
        self.subscribers() > 0
    }
    /// The run is over and its results written: when monitors are attached, the services stay
    /// up for a moment so that they receive the last frames (samples go with their publisher).
    fn finish(&mut self) -> Result<(), String> {
        if self.subscribers() > 0 {
            std::thread::sleep(std::time::Duration::from_millis(300));
        }
        Ok(())
    }
}

/// A run id: scene name, process id and start time, unique on a machine.
pub fn run_id(scene: &str) -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let clean: String =
        scene.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' }).collect();
    format!("{clean}-{}-{secs}", std::process::id())
}
