//! Frames over shared memory (iceoryx2): a run publishes, monitors in other processes subscribe.
//!
//! Two services per run, named from its id: `pfem/<run id>/diagnostics` (every step, the header
//! only) and `pfem/<run id>/particles` (output times, header and arrays). Both overflow: when a
//! subscriber's buffer is full the oldest sample is overwritten, so `send` never waits and a
//! dead or slow monitor cannot stall the solver (iceoryx2's blocking mode would hang in `send`
//! when a subscriber dies). A history of one sample gives a monitor that attaches late the
//! latest state at once. Subscribers read the samples in place in shared memory.
//!
//! A third service, `pfem/<run id>/requests`, goes the other way: a monitor asks for the latest
//! state (on attach, or when the user presses `r`) and the run sends a particle frame at the end
//! of its current step, whatever its output interval. The run only polls it: a request never
//! makes the solver wait.

use super::frame::{DecodeError, Frame, Header};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::time::Duration;

type Bytes = ipc::Service;

/// Shared-memory failure (the run goes on without streaming; a monitor reports it).
#[derive(Debug, thiserror::Error)]
#[error("shared memory ({what}): {reason}")]
pub struct ShmError {
    what: String,
    reason: String,
}

fn err(what: &str, e: impl std::fmt::Debug) -> ShmError {
    ShmError { what: what.to_string(), reason: format!("{e:?}") }
}

/// The service name of a run's stream.
pub fn service_name(run_id: &str, stream: &str) -> String {
    format!("pfem/{run_id}/{stream}")
}

fn node() -> Result<Node<Bytes>, ShmError> {
    // iceoryx2 logs warnings on its own; the command reports what matters.
    set_log_level(LogLevel::Error);
    NodeBuilder::new().create::<Bytes>().map_err(|e| err("node", e))
}

/// Monitors that can watch one run at once.
const MAX_MONITORS: usize = 16;

fn open_or_create(node: &Node<Bytes>, name: &str) -> Result<PortFactory<Bytes, [u8], ()>, ShmError> {
    let sn: ServiceName = name.try_into().map_err(|e| err(name, e))?;
    node.service_builder(&sn)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .max_subscribers(MAX_MONITORS)
        .open_or_create()
        .map_err(|e| err(name, e))
}

/// The requests service: many monitors publish, the run subscribes; no history (a request is
/// about now).
fn requests_service(node: &Node<Bytes>, run_id: &str) -> Result<PortFactory<Bytes, [u8], ()>, ShmError> {
    let name = service_name(run_id, "requests");
    let sn: ServiceName = name.as_str().try_into().map_err(|e| err(&name, e))?;
    node.service_builder(&sn)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(4)
        .max_publishers(MAX_MONITORS)
        .max_subscribers(1)
        .open_or_create()
        .map_err(|e| err(&name, e))
}

/// The run's side.
pub struct Publisher {
    _node: Node<Bytes>,
    services: [PortFactory<Bytes, [u8], ()>; 3],
    diagnostics: iceoryx2::port::publisher::Publisher<Bytes, [u8], ()>,
    particles: iceoryx2::port::publisher::Publisher<Bytes, [u8], ()>,
    requests: iceoryx2::port::subscriber::Subscriber<Bytes, [u8], ()>,
    /// Frames sent.
    pub sent: u64,
    /// Bytes sent.
    pub bytes: u64,
}

impl Publisher {
    /// Creates the run's two services.
    pub fn new(run_id: &str) -> Result<Publisher, ShmError> {
        let node = node()?;
        let d = open_or_create(&node, &service_name(run_id, "diagnostics"))?;
        let p = open_or_create(&node, &service_name(run_id, "particles"))?;
        if d.dynamic_config().number_of_publishers() > 0 {
            return Err(ShmError {
                what: service_name(run_id, "diagnostics"),
                reason: "another run streams under this id".into(),
            });
        }
        let publisher = |f: &PortFactory<Bytes, [u8], ()>, initial: usize| {
            f.publisher_builder()
                .initial_max_slice_len(initial)
                // Particle counts change with insertion and removal: the segment grows.
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .create()
                .map_err(|e| err("publisher", e))
        };
        let diagnostics = publisher(&d, 4096)?;
        let particles = publisher(&p, 1 << 16)?;
        let r = requests_service(&node, run_id)?;
        let requests = r.subscriber_builder().create().map_err(|e| err("requests", e))?;
        Ok(Publisher { _node: node, services: [d, p, r], diagnostics, particles, requests, sent: 0, bytes: 0 })
    }

    /// Whether a monitor asked for the latest state since the last call (drains the requests).
    pub fn requested(&self) -> Result<bool, ShmError> {
        let mut any = false;
        while self.requests.receive().map_err(|e| err("requests", e))?.is_some() {
            any = true;
        }
        Ok(any)
    }

    /// Sends a frame on the particles stream when it has arrays, else on the diagnostics one.
    /// Never blocks.
    pub fn send(&mut self, frame: &Frame) -> Result<(), ShmError> {
        let port = if frame.arrays.is_empty() { &self.diagnostics } else { &self.particles };
        let encoding = frame.encoding();
        let n = encoding.len();
        let sample = port.loan_slice_uninit(n).map_err(|e| err("loan", e))?;
        // Written straight into the shared segment.
        let mut sample = sample.write_from_fn(|_| 0u8);
        encoding.write(sample.payload_mut());
        sample.send().map_err(|e| err("send", e))?;
        if frame.arrays.is_empty() {
            // Hands the last particle frame (history) to monitors that attached since.
            self.particles.update_connections().map_err(|e| err("connections", e))?;
        }
        self.sent += 1;
        self.bytes += n as u64;
        Ok(())
    }
}

impl Publisher {
    /// Subscribers attached now.
    pub fn subscribers(&self) -> usize {
        self.services[0].dynamic_config().number_of_subscribers()
    }
}

/// A monitor's side.
pub struct Subscriber {
    _node: Node<Bytes>,
    services: [PortFactory<Bytes, [u8], ()>; 2],
    diagnostics: iceoryx2::port::subscriber::Subscriber<Bytes, [u8], ()>,
    particles: iceoryx2::port::subscriber::Subscriber<Bytes, [u8], ()>,
    request: iceoryx2::port::publisher::Publisher<Bytes, [u8], ()>,
}

/// What a subscriber received.
pub enum Received {
    /// A diagnostics header.
    Diagnostics(Header),
    /// A particle frame.
    Particles(Frame),
}

impl Subscriber {
    /// Attaches to a run (its services must exist).
    pub fn attach(run_id: &str) -> Result<Subscriber, ShmError> {
        let node = node()?;
        let open = |stream: &str| {
            let name = service_name(run_id, stream);
            let sn: ServiceName = name.as_str().try_into().map_err(|e| err(&name, e))?;
            node.service_builder(&sn).publish_subscribe::<[u8]>().open().map_err(|e| err(&name, e))
        };
        let d = open("diagnostics")?;
        let p = open("particles")?;
        let diagnostics = d.subscriber_builder().create().map_err(|e| err("subscriber", e))?;
        let particles = p.subscriber_builder().create().map_err(|e| err("subscriber", e))?;
        let request = requests_service(&node, run_id)?
            .publisher_builder()
            .initial_max_slice_len(1)
            .create()
            .map_err(|e| err("requests", e))?;
        Ok(Subscriber { _node: node, services: [d, p], diagnostics, particles, request })
    }

    /// Asks the run for a particle frame of its latest state (sent at the end of its current
    /// step).
    pub fn request_latest(&self) -> Result<(), ShmError> {
        let sample = self.request.loan_slice_uninit(1).map_err(|e| err("request", e))?;
        sample.write_from_fn(|_| 1u8).send().map_err(|e| err("request", e))?;
        Ok(())
    }

    /// Everything that arrived since the last call, diagnostics first (oldest first).
    pub fn drain(&self) -> Result<Vec<Received>, ShmError> {
        let mut out = Vec::new();
        while let Some(s) = self.diagnostics.receive().map_err(|e| err("receive", e))? {
            out.push(Received::Diagnostics(Frame::decode_header(s.payload()).map_err(|e| decode(&e))?));
        }
        while let Some(s) = self.particles.receive().map_err(|e| err("receive", e))? {
            out.push(Received::Particles(Frame::decode(s.payload()).map_err(|e| decode(&e))?));
        }
        Ok(out)
    }

    /// Whether the run's publisher is still there.
    pub fn run_alive(&self) -> bool {
        self.services[0].dynamic_config().number_of_publishers() > 0
    }
}

fn decode(e: &DecodeError) -> ShmError {
    err("frame", e)
}

/// Run ids with a live stream on this machine (stale services of killed runs are cleaned up
/// first).
pub fn running() -> Result<Vec<String>, ShmError> {
    set_log_level(LogLevel::Error);
    let config = Config::global_config();
    let _ = Node::<Bytes>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
    let mut ids = Vec::new();
    <Bytes as iceoryx2::service::Service>::list(config, |s| {
        let name = s.static_details.name().as_str().to_string();
        if let Some(id) = name.strip_prefix("pfem/").and_then(|r| r.strip_suffix("/diagnostics")) {
            let alive =
                s.dynamic_details.as_ref().is_some_and(|d| d.nodes.iter().any(|n| matches!(n, NodeState::Alive(_))));
            if alive {
                ids.push(id.to_string());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err("list", e))?;
    ids.sort();
    Ok(ids)
}

/// Waits up to `timeout` for a run's stream to appear.
pub fn wait_for(run_id: &str, timeout: Duration) -> Result<Subscriber, ShmError> {
    let t0 = std::time::Instant::now();
    loop {
        match Subscriber::attach(run_id) {
            Ok(s) => return Ok(s),
            Err(e) if t0.elapsed() >= timeout => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}
