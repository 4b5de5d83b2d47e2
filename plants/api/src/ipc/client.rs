//! The console side: [`IpcPlant`], a [`Plant`] whose plant runs in another process.
//!
//! The client holds the control lease when it could create the one client port of the command
//! service; otherwise it observes, and its commands are refused locally with a reason. It renews
//! the lease with heartbeats from `next_block` and `command` (and [`IpcPlant::keep_alive`] for a
//! caller that idles).
//!
//! Liveness: no block for 200 ms (or four block periods of a slow pace) is a lost plant, and so
//! is a plant whose node is found dead once blocks are late (30 ms); the client then drops every port, cleans up what a dead plant left, and on a later call looks for
//! a plant of the same name again. A reconnection is reported once, as an error of the call that
//! made it, and counted ([`IpcPlant::reconnections`]); the command of that call is not sent, and
//! no command is ever replayed: requests carry the plant's instance id, and a new instance
//! refuses those meant for its predecessor.

use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PublishSubscribe;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponse;

use super::discovery::{PlantNode, plant_node};
use super::poll::{Manner, Poll};
use super::server::{MIN_WAIT, TELEMETRY_BUFFER};
use super::wire::{Reply, TelemetryHeader, WireAck, WireCommand, WireInfo, event};
use super::{IpcError, Names, Pace, iox, iox_config, unix_ns};
use crate::{
    Ack, BLOCK_LEN, Command, PROTOCOL_VERSION, Plant, PlantError, PlantInfo, SampleBlock,
    StatusFlags,
};

/// The reason of a command refused because another console commands.
pub const LEASE_TAKEN: &str = "another console holds the control lease";
/// The reason of a command refused by a client configured to observe only.
pub const OBSERVE_ONLY: &str = "this console only observes";

/// How long a connection attempt waits for the plant's description.
const INFO_WAIT: Duration = Duration::from_millis(250);
/// Pause between connection attempts.
const RETRY: Duration = Duration::from_millis(20);
/// Silence (at least three block periods) after which the client looks at the plant's node.
const SUSPICION: Duration = Duration::from_millis(30);
/// How often the client looks at the node of a silent plant.
const NODE_CHECK: Duration = Duration::from_millis(20);
/// A lockstep commander polls for the block it asked for this long before it sleeps: a plant
/// computes a block in tens of microseconds, about what one sleep and wake-up across processes
/// costs. Bounded, so that a slow or stalled plant is waited for without spinning.
const STEP_SPIN: Duration = Duration::from_micros(500);

/// How a client connects and when it gives up.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// How long [`IpcPlant::connect`] waits for the plant to appear.
    pub connect_timeout: Duration,
    /// Silence after which the plant is reported lost (at least four block periods).
    pub liveness: Duration,
    /// How long [`Plant::command`] waits for the acknowledgement.
    pub ack_timeout: Duration,
    /// How often the lease holder renews its lease when it sends nothing else.
    pub heartbeat_interval: Duration,
    /// Never take the control lease.
    pub observe_only: bool,
    /// Name of the client's node: the plant publishes it as the lease holder's (default
    /// `alc/console/<user>@<host>`, see `discovery`).
    pub node_name: String,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            connect_timeout: Duration::from_secs(1),
            liveness: Duration::from_millis(200),
            ack_timeout: Duration::from_millis(500),
            heartbeat_interval: Duration::from_millis(100),
            observe_only: false,
            node_name: super::console_node_name(),
        }
    }
}

/// What the client has seen.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClientStats {
    /// Blocks received and accepted.
    pub blocks: u64,
    /// Blocks the plant sent that this client did not get or refused (seen as gaps in `seq`).
    pub blocks_missed: u64,
    /// Blocks refused as malformed or of another protocol version.
    pub blocks_refused: u64,
    /// Lease renewals sent.
    pub heartbeats: u64,
    /// Blocks the plant published late (more than one block period behind its pace) since it
    /// started, as its last block said; the plant's count, not this client's.
    pub plant_late_blocks: u64,
    /// Publish-to-receive latency of the last block, in seconds (by the wall clocks of both
    /// processes, which are the same clock on one machine).
    pub last_latency_s: f64,
}

/// A plant in another process, reached over iceoryx2.
pub struct IpcPlant {
    // The connection before the node: its ports are dropped first.
    conn: Option<Connection>,
    node: Node<ipc::Service>,
    names: Names,
    config: ClientConfig,
    info: PlantInfo,
    pace: Pace,
    reconnections: u64,
    stats: ClientStats,
}

impl IpcPlant {
    /// Connects to the plant served as `name`, waiting up to `config.connect_timeout` for it, and
    /// takes the control lease if it is free (unless `config.observe_only`).
    pub fn connect(name: &str, config: ClientConfig) -> Result<Self, IpcError> {
        let names = Names::new(name)?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(&config.node_name).map_err(iox("client node name"))?)
            .config(iox_config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(iox("create the client node"))?;
        let deadline = Instant::now() + config.connect_timeout;
        let conn = loop {
            match Connection::open(&node, &names, &config) {
                Ok(conn) => break conn,
                Err(Attempt::Fatal(e)) => return Err(e),
                Err(Attempt::NotYet(_)) if Instant::now() < deadline => std::thread::sleep(RETRY),
                Err(Attempt::NotYet(_)) => {
                    return Err(IpcError::NotRunning {
                        name: name.to_string(),
                    });
                }
            }
        };
        Ok(IpcPlant {
            info: conn.info.clone(),
            pace: conn.pace,
            conn: Some(conn),
            node,
            names,
            config,
            reconnections: 0,
            stats: ClientStats::default(),
        })
    }

    /// The name the plant is served as.
    pub fn name(&self) -> &str {
        &self.names.plant
    }

    /// The plant's pace (of the instance last connected to).
    pub fn pace(&self) -> Pace {
        self.pace
    }

    /// Whether the client is connected (it is not between a loss and the next reconnection).
    pub fn is_connected(&self) -> bool {
        self.conn.is_some()
    }

    /// Whether this client holds the control lease.
    pub fn holds_lease(&self) -> bool {
        self.conn.as_ref().is_some_and(|c| c.client.is_some())
    }

    /// Tries to take the control lease (cleaning up a dead holder first); whether it is held now.
    pub fn take_lease(&mut self) -> bool {
        self.conn.as_mut().is_some_and(Connection::take_lease)
    }

    /// Gives the control lease up; the plant ramps its shakers down. A later command takes it
    /// again if it is free (unless `observe_only`).
    pub fn release_lease(&mut self) {
        if let Some(conn) = &mut self.conn {
            conn.client = None;
            conn.step_token = None;
        }
    }

    /// The instance id of the plant process connected to (it changes with every start of a
    /// plant process); `None` between a loss and the next reconnection. A reconnection to the
    /// same instance (after a stall) finds the same plant state; another instance does not.
    pub fn instance(&self) -> Option<u64> {
        self.conn.as_ref().map(|c| c.instance)
    }

    /// How many times the client reconnected to a plant of its name. Whatever was identified
    /// before a reconnection is stale.
    pub fn reconnections(&self) -> u64 {
        self.reconnections
    }

    /// What the client has seen.
    pub fn stats(&self) -> ClientStats {
        self.stats
    }

    /// Renews the lease if it is due; for a caller that neither commands nor reads for a while.
    pub fn keep_alive(&mut self) {
        if let Some(conn) = &mut self.conn {
            conn.keep_alive(&self.config, &mut self.stats);
        }
    }

    /// Reconnects if the connection was lost, trying until `deadline`.
    ///
    /// A reconnection is an error once: the caller must learn that the plant is another one.
    fn ensure_connected(&mut self, deadline: Instant) -> Result<(), PlantError> {
        if self.conn.is_some() {
            return Ok(());
        }
        loop {
            match Connection::open(&self.node, &self.names, &self.config) {
                Ok(conn) => {
                    self.info = conn.info.clone();
                    self.pace = conn.pace;
                    self.conn = Some(conn);
                    self.reconnections += 1;
                    return Err(PlantError::Lost(format!(
                        "plant '{}' is running again and was reconnected (reconnection {}); \
                         nothing was replayed, and what was identified before is stale",
                        self.names.plant, self.reconnections
                    )));
                }
                Err(Attempt::Fatal(e)) => return Err(e.into()),
                Err(Attempt::NotYet(reason)) => {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(PlantError::Lost(reason));
                    }
                    std::thread::sleep(RETRY.min(deadline - now));
                }
            }
        }
    }

    /// Turns a fault into the caller's error; a lost plant drops the connection.
    fn fault(&mut self, fault: Fault) -> PlantError {
        match fault {
            Fault::Plant(e) => e,
            Fault::Lost(reason) => {
                self.conn = None;
                // The plant's node, if it died, and whatever it left behind.
                self.node.try_cleanup_dead_nodes();
                PlantError::Lost(reason)
            }
        }
    }
}

impl Plant for IpcPlant {
    /// The description of the plant instance last connected to.
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        self.ensure_connected(Instant::now())?;
        let Some(conn) = &mut self.conn else {
            return Err(PlantError::Lost(format!(
                "plant '{}' is not connected",
                self.names.plant
            )));
        };
        if self.config.observe_only {
            return Ok(Ack::refused(command.id, conn.next_sample, OBSERVE_ONLY));
        }
        if conn.client.is_none() {
            conn.take_lease();
        }
        match conn.command(command, &self.config) {
            Ok(ack) => Ok(ack),
            Err(f) => Err(self.fault(f)),
        }
    }

    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        let deadline = Instant::now() + timeout;
        self.ensure_connected(deadline)?;
        let Some(conn) = &mut self.conn else {
            return Err(PlantError::Lost(format!(
                "plant '{}' is not connected",
                self.names.plant
            )));
        };
        match conn.next_block(out, deadline, timeout, &self.config, &mut self.stats) {
            Ok(()) => Ok(()),
            Err(f) => Err(self.fault(f)),
        }
    }
}

/// Why an operation failed.
enum Fault {
    /// The plant is gone, stalled or another instance: drop the connection.
    Lost(String),
    /// The plant is there but the operation failed (a refused block, a timeout).
    Plant(PlantError),
}

/// Why a connection attempt failed.
enum Attempt {
    /// The plant does not run (yet), or is starting: try again.
    NotYet(String),
    /// The plant runs but cannot be used (another protocol version).
    Fatal(IpcError),
}

/// The ports of one connection to one plant instance.
struct Connection {
    // Ports first, then their services.
    client: Option<Client<ipc::Service, WireCommand, (), WireAck, ()>>,
    wake: Notifier<ipc::Service>,
    subscriber: Subscriber<ipc::Service, SampleBlock, TelemetryHeader>,
    listener: Listener<ipc::Service>,
    telemetry: PublishSubscribe<ipc::Service, SampleBlock, TelemetryHeader>,
    command: RequestResponse<ipc::Service, WireCommand, (), WireAck, ()>,
    plant: String,
    names: Names,
    info: PlantInfo,
    pace: Pace,
    instance: u64,
    liveness: Duration,
    /// Silence after which the plant's node is looked at (a dead plant is reported at once).
    suspicion: Duration,
    /// When the plant's node may be looked at next.
    next_node_check: Instant,
    /// The plant's notifier was dropped: the plant is ending cleanly (a plant that dies drops
    /// nothing; whoever cleans up after it removes its ports).
    dropped: bool,
    /// Publisher of the first block received: another one is another plant instance.
    origin: Option<UniquePublisherId>,
    /// When the plant last showed that it works (a block, the connection, a step request).
    last_alive: Instant,
    last_request: Instant,
    last_seq: Option<u64>,
    next_sample: u64,
    /// Lockstep: the token of the step request whose block has not arrived yet.
    step_token: Option<u64>,
    next_token: u64,
    /// How the lockstep poll polls (see `poll`).
    manner: Manner,
}

impl Connection {
    fn open(
        node: &Node<ipc::Service>,
        names: &Names,
        config: &ClientConfig,
    ) -> Result<Self, Attempt> {
        let plant = &names.plant;
        let not_running = || Attempt::NotYet(format!("plant '{plant}' is not running"));
        let fatal = |e: IpcError| Attempt::Fatal(e);
        match plant_node(names).map_err(fatal)? {
            PlantNode::Alive { .. } => {}
            PlantNode::Dead { pid } => {
                node.try_cleanup_dead_nodes();
                return Err(Attempt::NotYet(format!(
                    "plant '{plant}' (process {pid}) died"
                )));
            }
            PlantNode::Absent => return Err(not_running()),
        }
        let incompatible = |what: &str| {
            Attempt::Fatal(IpcError::Incompatible {
                name: plant.clone(),
                reason: format!("its {what} have another layout (another protocol version?)"),
            })
        };
        let pubsub_error = |what: &'static str| {
            move |e: PublishSubscribeOpenError| match e {
                PublishSubscribeOpenError::IncompatibleTypes => incompatible(what),
                PublishSubscribeOpenError::DoesNotExist => not_running(),
                e => Attempt::NotYet(format!("plant '{plant}': cannot open its {what}: {e:?}")),
            }
        };
        let other_error = |what: &'static str| {
            move |e: &dyn std::fmt::Debug| {
                Attempt::NotYet(format!("plant '{plant}': cannot open its {what}: {e:?}"))
            }
        };
        let telemetry = node
            .service_builder(&names.telemetry)
            .publish_subscribe::<SampleBlock>()
            .user_header::<TelemetryHeader>()
            .open()
            .map_err(pubsub_error("blocks"))?;
        let info_service = node
            .service_builder(&names.info)
            .publish_subscribe::<WireInfo>()
            .open()
            .map_err(pubsub_error("descriptions"))?;
        let command = node
            .service_builder(&names.command)
            .request_response::<WireCommand, WireAck>()
            .open()
            .map_err(|e| match e {
                RequestResponseOpenError::IncompatibleRequestOrResponseType => {
                    incompatible("commands")
                }
                e => other_error("command service")(&e),
            })?;
        let events = node
            .service_builder(&names.telemetry)
            .event()
            .open()
            .map_err(|e| other_error("events")(&e))?;
        let command_events = node
            .service_builder(&names.command)
            .event()
            .open()
            .map_err(|e| other_error("command events")(&e))?;
        let listener = events
            .listener_builder()
            .create()
            .map_err(|e| other_error("event listener")(&e))?;
        let wake = command_events
            .notifier_builder()
            .create()
            .map_err(|e| other_error("command notifier")(&e))?;
        let info_subscriber = info_service
            .subscriber_builder()
            .history_request(1)
            .create()
            .map_err(|e| other_error("description subscriber")(&e))?;
        let subscriber = telemetry
            .subscriber_builder()
            .buffer_size(TELEMETRY_BUFFER)
            .create()
            .map_err(|e| other_error("telemetry subscriber")(&e))?;

        // The plant hands its description to a new subscriber on its next pass: wake it.
        let _ = wake.notify();
        let deadline = Instant::now() + INFO_WAIT;
        let wire = loop {
            match info_subscriber.receive() {
                Ok(Some(sample)) => break *sample.payload(),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(1));
                }
                Ok(None) => {
                    return Err(Attempt::NotYet(
                        IpcError::NoInfo {
                            name: plant.clone(),
                            waited: INFO_WAIT,
                        }
                        .to_string(),
                    ));
                }
                Err(e) => return Err(other_error("description")(&e)),
            }
        };
        let info = wire
            .decode()
            .map_err(|e| Attempt::Fatal(IpcError::Plant(e)))?;
        let period = info.pace.block_period(info.info.sample_rate_hz);
        let liveness = period.map_or(config.liveness, |p| config.liveness.max(4 * p));
        let suspicion = period.map_or(SUSPICION, |p| SUSPICION.max(3 * p));
        let now = Instant::now();
        let mut conn = Connection {
            client: None,
            wake,
            subscriber,
            listener,
            telemetry,
            command,
            plant: plant.clone(),
            names: Names::new(plant).map_err(fatal)?,
            info: info.info,
            pace: info.pace,
            instance: info.instance,
            liveness,
            suspicion,
            next_node_check: now,
            dropped: false,
            origin: None,
            last_alive: now,
            last_request: now,
            last_seq: None,
            next_sample: 0,
            step_token: None,
            manner: Manner::default(),
            next_token: (unix_ns() ^ (u64::from(std::process::id()) << 40)) | 1,
        };
        if !config.observe_only {
            conn.take_lease();
        }
        Ok(conn)
    }

    fn take_lease(&mut self) -> bool {
        if self.client.is_some() {
            return true;
        }
        for attempt in 0..2 {
            match self.command.client_builder().create() {
                Ok(client) => {
                    self.client = Some(client);
                    self.step_token = None;
                    return true;
                }
                // A dead holder keeps the slot until its node is cleaned up.
                Err(ClientCreateError::ExceedsMaxSupportedClients)
                    if attempt == 0 && self.command.try_cleanup_dead_nodes().cleanups > 0 => {}
                Err(_) => return false,
            }
        }
        false
    }

    fn keep_alive(&mut self, config: &ClientConfig, stats: &mut ClientStats) {
        let Some(client) = &self.client else {
            return;
        };
        if self.last_request.elapsed() < config.heartbeat_interval {
            return;
        }
        // Fire and forget: the plant does not answer a lease renewal. A failure (the plant is
        // gone) shows up as missing blocks.
        if client.send_copy(WireCommand::lease(self.instance)).is_ok() {
            stats.heartbeats += 1;
        }
        self.last_request = Instant::now();
    }

    fn command(&mut self, command: Command, config: &ClientConfig) -> Result<Ack, Fault> {
        let Some(client) = &self.client else {
            return Ok(Ack::refused(command.id, self.next_sample, LEASE_TAKEN));
        };
        let plant = self.plant.clone();
        let lost = |what: String| Fault::Lost(format!("plant '{plant}': {what}"));
        let pending = client
            .send_copy(WireCommand::command(self.instance, command))
            .map_err(|e| lost(format!("command {} could not be sent ({e:?})", command.id)))?;
        let _ = self.wake.notify();
        self.last_request = Instant::now();
        if pending.number_of_server_connections() == 0 {
            return Err(lost("it has no command server".to_string()));
        }
        let deadline = Instant::now() + config.ack_timeout;
        loop {
            match pending.receive() {
                Ok(Some(response)) => {
                    let wire = *response.payload();
                    return match wire.decode().map_err(Fault::Plant)? {
                        Reply::Ack(ack) if ack.command_id == command.id => Ok(ack),
                        Reply::Ack(ack) => Err(Fault::Plant(PlantError::Malformed(format!(
                            "acknowledgement of command {} for command {}",
                            ack.command_id, command.id
                        )))),
                        Reply::WrongInstance => Err(lost(format!(
                            "it restarted; command {} was not carried out",
                            command.id
                        ))),
                    };
                }
                Ok(None) => {}
                Err(e) => return Err(lost(format!("cannot receive the acknowledgement ({e:?})"))),
            }
            if self.telemetry.dynamic_config().number_of_publishers() == 0 {
                return Err(Fault::Lost(self.stopped()));
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(lost(format!(
                    "no acknowledgement of command {} within {:?}",
                    command.id, config.ack_timeout
                )));
            }
            self.wait(deadline - now);
        }
    }

    fn next_block(
        &mut self,
        out: &mut SampleBlock,
        deadline: Instant,
        timeout: Duration,
        config: &ClientConfig,
        stats: &mut ClientStats,
    ) -> Result<(), Fault> {
        self.keep_alive(config, stats);
        let stepping = self.pace == Pace::Lockstep && self.client.is_some();
        if stepping
            && self.step_token.is_none()
            && let Some(client) = &self.client
        {
            let token = self.next_token;
            self.next_token = self.next_token.wrapping_add(1).max(1);
            client
                .send_copy(WireCommand::step(self.instance, token))
                .map_err(|e| {
                    Fault::Lost(format!(
                        "plant '{}': the step request could not be sent ({e:?})",
                        self.plant
                    ))
                })?;
            let _ = self.wake.notify();
            self.step_token = Some(token);
            self.last_request = Instant::now();
            self.last_alive = self.last_request;
        }
        let mut poll = stepping.then(|| Poll::until(self.last_request + STEP_SPIN, self.manner));
        loop {
            if let Some(done) = self.receive(out, stepping, stats)? {
                if let Some(p) = &poll {
                    self.manner = p.manner();
                }
                return done;
            }
            if self.telemetry.dynamic_config().number_of_publishers() == 0 {
                return Err(Fault::Lost(self.stopped()));
            }
            let now = Instant::now();
            let lost_at = self.last_alive + self.liveness;
            // Late: a plant that died is reported now, not at the liveness deadline.
            let check_at = (self.last_alive + self.suspicion).max(self.next_node_check);
            if now >= check_at && now < lost_at {
                self.next_node_check = now + NODE_CHECK;
                let state = plant_node(&self.names);
                if let Ok(PlantNode::Dead { .. } | PlantNode::Absent) = state {
                    return Err(Fault::Lost(self.diagnose(state)));
                }
            }
            if now >= lost_at {
                let state = plant_node(&self.names);
                // An observer of a lockstep plant sees blocks only when the commander steps.
                if self.pace == Pace::Lockstep
                    && !stepping
                    && matches!(state, Ok(PlantNode::Alive { .. }))
                {
                    self.last_alive = now;
                    continue;
                }
                return Err(Fault::Lost(self.diagnose(state)));
            }
            if now >= deadline {
                return Err(Fault::Plant(PlantError::Timeout(timeout)));
            }
            if let Some(p) = &mut poll {
                // The block asked for takes the plant tens of microseconds: poll rather than
                // pay a sleep and a wake-up across processes (see `poll`), then sleep until the
                // plant notifies.
                if p.pause() {
                    continue;
                }
                self.manner = p.manner();
                poll = None;
            }
            let check_at = (self.last_alive + self.suspicion).max(self.next_node_check);
            let wake = if check_at > now {
                lost_at.min(check_at)
            } else {
                lost_at
            };
            self.wait(wake.min(deadline) - now);
        }
    }

    /// Takes the next block out of the receive buffer: `None` when it is empty.
    fn receive(
        &mut self,
        out: &mut SampleBlock,
        stepping: bool,
        stats: &mut ClientStats,
    ) -> Result<Option<Result<(), Fault>>, Fault> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => return Ok(None),
                Err(e) => {
                    return Err(Fault::Lost(format!(
                        "plant '{}': cannot receive blocks ({e:?})",
                        self.plant
                    )));
                }
            };
            if *self.origin.get_or_insert(sample.origin()) != sample.origin() {
                return Err(Fault::Lost(format!(
                    "plant '{}' restarted (its blocks come from another publisher)",
                    self.plant
                )));
            }
            let header = *sample.user_header();
            // A lockstep commander takes only the block it asked for: history and the blocks of
            // an earlier commander are stale.
            if stepping && Some(header.step_token) != self.step_token {
                continue;
            }
            *out = *sample.payload();
            drop(sample);
            self.last_alive = Instant::now();
            self.step_token = None;
            stats.plant_late_blocks = u64::from(header.late_blocks);
            stats.last_latency_s = unix_ns().saturating_sub(header.sent_unix_ns) as f64 * 1e-9;
            let checked = if header.protocol_version != PROTOCOL_VERSION {
                Err(PlantError::ProtocolMismatch {
                    ours: PROTOCOL_VERSION,
                    theirs: header.protocol_version,
                })
            } else {
                out.validate()
            };
            if let Err(e) = checked {
                stats.blocks_refused += 1;
                return Ok(Some(Err(Fault::Plant(e))));
            }
            let seq = out.header.seq;
            if let Some(last) = self.last_seq
                && seq != last.wrapping_add(1)
            {
                out.header.flags.set(StatusFlags::GAP_BEFORE);
                stats.blocks_missed += seq.saturating_sub(last.wrapping_add(1));
            }
            self.last_seq = Some(seq);
            self.next_sample = out.header.first_sample + BLOCK_LEN as u64;
            stats.blocks += 1;
            return Ok(Some(Ok(())));
        }
    }

    fn diagnose(&mut self, state: Result<PlantNode, IpcError>) -> String {
        let plant = self.plant.clone();
        let silent = self.last_alive.elapsed();
        match state {
            Ok(PlantNode::Alive { pid }) => format!(
                "plant '{plant}' (process {pid}) is alive but sent no block for {} ms",
                silent.as_millis()
            ),
            Ok(PlantNode::Dead { pid }) => format!("plant '{plant}' (process {pid}) died"),
            // Its node is gone: it exited, or it died and someone cleaned up after it.
            Ok(PlantNode::Absent) => self.stopped(),
            Err(e) => format!(
                "plant '{plant}' sent no block for {} ms ({e})",
                silent.as_millis()
            ),
        }
    }

    /// Sleeps until the plant notifies (a block, an acknowledgement, its going) or `timeout`.
    fn wait(&mut self, timeout: Duration) {
        let mut dropped = false;
        let drain = |e: EventActivation| dropped |= e.id == EventId::new(event::DROPPED);
        let result = if timeout < MIN_WAIT {
            self.listener.try_wait(drain)
        } else {
            self.listener.timed_wait(drain, timeout)
        };
        if let Err(ListenerWaitError::InternalFailure | ListenerWaitError::ContractViolation) =
            result
        {
            // Do not spin on a broken listener; the caller's deadlines still hold.
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
        }
        self.dropped |= dropped;
    }

    /// Why the plant's publisher is gone.
    fn stopped(&mut self) -> String {
        // Collect a pending "dropped" event.
        self.wait(Duration::ZERO);
        if self.dropped {
            format!("plant '{}' has stopped", self.plant)
        } else {
            format!("plant '{}' died", self.plant)
        }
    }
}
