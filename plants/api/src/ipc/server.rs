//! The plant side: a [`Plant`] served on its services, paced, with the control lease.
//!
//! One loop does everything, on one thread (the ports are `!Send`): it answers the requests that
//! have arrived, computes a block when one is due (or asked for, in lockstep), looks after the
//! lease every few milliseconds, and sleeps until the next of these or a request, in a WaitSet
//! and `node.wait`. Both report SIGINT and SIGTERM, which end the loop: the ports are dropped
//! cleanly, and consoles see the plant leave at once.

use std::hash::{BuildHasher, RandomState};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueClientId;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::server::Server as Responder;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponse;
use iceoryx2::waitset::WaitSetRunResult;

use super::discovery::{AboutPublisher, LeaseHolder, PlantNode, holder_node, plant_node};
use super::poll::{Manner, Poll};
use super::wire::{Refusal, Request, TelemetryHeader, WireAck, WireCommand, WireInfo, event};
use super::{IpcError, Names, Pace, WATCHDOG_COMMAND_ID, iox, iox_config, unix_ns};
use crate::pace::Schedule;
use crate::{
    Ack, BLOCK_LEN, Command, CommandKind, PROTOCOL_VERSION, Plant, PlantError, SampleBlock,
    StatusFlags,
};

/// Receive buffer of a console's telemetry subscriber, in blocks (0.64 s at real time).
pub(super) const TELEMETRY_BUFFER: usize = 64;
/// Blocks a console that joins late receives at once.
const TELEMETRY_HISTORY: usize = 4;
/// How often the loop looks after the lease and late joiners.
const HOUSEKEEPING: Duration = Duration::from_millis(20);
/// How often dead nodes (of crashed consoles) are cleaned up.
const CLEANUP: Duration = Duration::from_secs(1);
/// In lockstep, how long the loop polls for the commander's next step request after it sent a
/// block, before it sleeps. A commander that steps as fast as it can asks again within
/// microseconds, while a sleep and a wake-up across processes cost tens of microseconds each
/// (`alc bench --ipc` measures what this buys). Bounded so that an idle plant does not spin.
pub(super) const LOCKSTEP_SPIN: Duration = Duration::from_micros(300);
/// Shorter waits are polls (a zero socket timeout would mean "forever"), or are not worth a sleep.
pub(super) const MIN_WAIT: Duration = Duration::from_micros(10);

/// How a plant is served.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    pub pace: Pace,
    /// Silence of the commanding console after which its lease lapses and the shakers ramp down.
    /// Not applied in lockstep, where the plant stands still while the console is silent; a
    /// console that leaves or dies is noticed in every pace.
    pub lease_timeout: Duration,
    /// Length of the window over which the pace statistics are taken.
    pub stats_interval: Duration,
    /// Write a line to stderr for each statistics window and each lease event.
    pub log: bool,
    /// How many consoles may receive the telemetry at once.
    pub max_consoles: usize,
    /// Timeout passed to the wrapped plant's `next_block`.
    pub plant_timeout: Duration,
    /// What the plant serves, for the plant pickers of consoles (a simulation's bearing, a
    /// bridge's controller); published in its about record.
    pub profile: String,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            pace: Pace::Realtime,
            lease_timeout: Duration::from_millis(500),
            stats_interval: Duration::from_secs(10),
            log: true,
            max_consoles: 8,
            plant_timeout: Duration::from_secs(1),
            profile: String::new(),
        }
    }
}

/// How well the plant keeps its pace.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PaceStats {
    /// Blocks published since the plant started.
    pub blocks: u64,
    /// Blocks published in the last completed window.
    pub window_blocks: u64,
    /// Length of that window, in seconds.
    pub window_s: f64,
    /// Plant time over wall time in that window, in multiples of real time.
    pub pace_achieved: f64,
    /// Mean lateness of a block behind its schedule in that window, in seconds (0 in lockstep).
    pub lateness_mean_s: f64,
    /// Largest lateness in that window, in seconds.
    pub lateness_max_s: f64,
    /// RMS deviation of the lateness from its mean in that window, in seconds.
    pub jitter_rms_s: f64,
    /// Blocks published more than one block period late, since the start.
    pub late_blocks: u64,
    /// Times the schedule was restarted after falling behind by more than a second.
    pub resyncs: u64,
    /// Times the wrapped plant timed out producing a block.
    pub plant_timeouts: u64,
    /// Times the lease watchdog ramped the shakers down.
    pub watchdog_trips: u64,
}

/// Serves `plant` as `name` until SIGINT or SIGTERM.
///
/// Ends with an error when the wrapped plant's `next_block` fails other than by timing out (a
/// timeout only skips that block), or when the transport fails.
pub fn serve<P: Plant>(plant: P, name: &str, config: ServeConfig) -> Result<(), IpcError> {
    Server::new(plant, name, config)?.run()
}

/// A served plant. Create it on the thread that runs it (its ports are `!Send`).
pub struct Server<P: Plant> {
    // Ports before their services and the node, so they are dropped first; the notifier first
    // of all, so consoles learn at once that the plant is going.
    notifier: Notifier<ipc::Service>,
    /// The chunk the next block is written into (see `publish_block`).
    loaned: Option<Loaned>,
    publisher: Publisher<ipc::Service, SampleBlock, TelemetryHeader>,
    info_publisher: Publisher<ipc::Service, WireInfo, ()>,
    /// Who runs the plant and who holds its lease (see `discovery`).
    about: AboutPublisher,
    responder: Responder<ipc::Service, WireCommand, (), WireAck, ()>,
    requests: Listener<ipc::Service>,
    waitset: WaitSet<ipc::Service>,
    command: RequestResponse<ipc::Service, WireCommand, (), WireAck, ()>,
    node: Node<ipc::Service>,
    plant: P,
    name: String,
    config: ServeConfig,
    instance: u64,
    /// First sample of the next block (where a command now takes effect).
    next_sample: u64,
    lease: Lease,
    /// `None` in lockstep.
    schedule: Option<Schedule>,
    window: Window,
    stats: PaceStats,
    next_housekeeping: Instant,
    next_cleanup: Instant,
    /// Lockstep: poll for the next step request until then (see [`LOCKSTEP_SPIN`]).
    spin_until: Option<Instant>,
    /// How the lockstep poll polls (see `poll`).
    manner: Manner,
}

/// A loaned telemetry chunk.
type Loaned = SampleMut<ipc::Service, SampleBlock, TelemetryHeader>;

/// Who commands, and since when it was silent.
struct Lease {
    holder: Option<UniqueClientId>,
    last_heard: Instant,
    /// The watchdog ramped the shakers down and no command was accepted since.
    tripped: bool,
}

/// Lateness statistics of the current window.
struct Window {
    start: Instant,
    blocks: u64,
    sum_s: f64,
    sum_sq_s2: f64,
    max_s: f64,
}

impl Window {
    fn new(start: Instant) -> Self {
        Window {
            start,
            blocks: 0,
            sum_s: 0.0,
            sum_sq_s2: 0.0,
            max_s: 0.0,
        }
    }

    fn record(&mut self, lateness_s: f64) {
        self.blocks += 1;
        self.sum_s += lateness_s;
        self.sum_sq_s2 += lateness_s * lateness_s;
        self.max_s = self.max_s.max(lateness_s);
    }
}

impl<P: Plant> Server<P> {
    /// Creates the plant's node, services and ports, and publishes its description.
    pub fn new(plant: P, name: &str, config: ServeConfig) -> Result<Self, IpcError> {
        let names = Names::new(name)?;
        let pace = config.pace.check()?;
        let info = plant.describe().clone();
        let rate = info.sample_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(IpcError::Plant(PlantError::Malformed(format!(
                "the plant's sample rate '{rate}' is not a positive number"
            ))));
        }
        let cfg = iox_config();
        // Creating the node also cleans up what dead nodes (a crashed predecessor) left behind.
        let node = NodeBuilder::new()
            .name(&names.node)
            .config(cfg)
            .create::<ipc::Service>()
            .map_err(iox("create the plant node"))?;
        let already_running = |pid| IpcError::AlreadyRunning {
            name: name.to_string(),
            pid,
        };
        if let PlantNode::Alive { pid } = plant_node(&names)? {
            return Err(already_running(pid));
        }

        // `open_or_create`: a console may still hold the services of a predecessor.
        let telemetry = node
            .service_builder(&names.telemetry)
            .publish_subscribe::<SampleBlock>()
            .user_header::<TelemetryHeader>()
            .max_publishers(1)
            .max_subscribers(config.max_consoles)
            .max_nodes(2 * config.max_consoles + 4)
            .subscriber_max_buffer_size(TELEMETRY_BUFFER)
            .history_size(TELEMETRY_HISTORY)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true) // a stopped console must never stall the plant
            .open_or_create()
            .map_err(iox("open the telemetry service"))?;
        let events = node
            .service_builder(&names.telemetry)
            .event()
            .max_nodes(2 * config.max_consoles + 4)
            .notifier_created_event(EventId::new(event::CREATED))
            .notifier_dropped_event(EventId::new(event::DROPPED))
            .notifier_dead_event(EventId::new(event::DEAD))
            .open_or_create()
            .map_err(iox("open the telemetry event service"))?;
        let command = node
            .service_builder(&names.command)
            .request_response::<WireCommand, WireAck>()
            .max_clients(1) // the control lease
            .max_servers(1)
            .max_nodes(2 * config.max_consoles + 4)
            .max_active_requests_per_client(4)
            .max_response_buffer_size(2)
            .enable_fire_and_forget_requests(true)
            .open_or_create()
            .map_err(iox("open the command service"))?;
        let command_events = node
            .service_builder(&names.command)
            .event()
            .max_nodes(2 * config.max_consoles + 4)
            .open_or_create()
            .map_err(iox("open the command event service"))?;
        let info_service = node
            .service_builder(&names.info)
            .publish_subscribe::<WireInfo>()
            .max_publishers(1)
            .max_subscribers(2 * config.max_consoles)
            .max_nodes(2 * config.max_consoles + 4)
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .open_or_create()
            .map_err(iox("open the info service"))?;

        let exclusive = |what: &'static str| {
            move |e: PublisherCreateError| {
                if e == PublisherCreateError::ExceedsMaxSupportedPublishers {
                    already_running(0)
                } else {
                    iox(what)(e)
                }
            }
        };
        let info_publisher = info_service
            .publisher_builder()
            .create()
            .map_err(exclusive("create the info publisher"))?;
        let instance = RandomState::new().hash_one((std::process::id(), unix_ns(), name)) | 1;
        info_publisher
            .send_copy(WireInfo::new(&info, pace, instance))
            .map_err(iox("publish the plant info"))?;
        let about = AboutPublisher::create(&node, name, &config.profile, config.max_consoles)?;
        let publisher = telemetry
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(exclusive("create the telemetry publisher"))?;
        let responder = command
            .server_builder()
            .create()
            .map_err(iox("create the command server"))?;
        let requests = command_events
            .listener_builder()
            .create()
            .map_err(iox("create the request listener"))?;
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(iox("create the wait set"))?;
        // Last: the "created" event tells waiting consoles that the plant is ready.
        let notifier = events
            .notifier_builder()
            .default_event_id(EventId::new(event::BLOCK))
            .create()
            .map_err(iox("create the telemetry notifier"))?;

        let now = Instant::now();
        let schedule = Schedule::new(rate, pace, now);
        Ok(Server {
            notifier,
            loaned: None,
            publisher,
            info_publisher,
            about,
            responder,
            requests,
            waitset,
            command,
            node,
            plant,
            name: name.to_string(),
            config,
            instance,
            next_sample: 0,
            lease: Lease {
                holder: None,
                last_heard: now,
                tripped: false,
            },
            schedule,
            window: Window::new(now),
            stats: PaceStats::default(),
            next_housekeeping: now,
            next_cleanup: now + CLEANUP,
            spin_until: None,
            manner: Manner::default(),
        })
    }

    /// Runs until SIGINT or SIGTERM.
    pub fn run(&mut self) -> Result<(), IpcError> {
        while self.step()? {}
        Ok(())
    }

    /// Runs until `stop` is set (checked at least every 20 ms), SIGINT or SIGTERM.
    pub fn run_until(&mut self, stop: &AtomicBool) -> Result<(), IpcError> {
        while !stop.load(Ordering::Relaxed) && self.step()? {}
        Ok(())
    }

    /// One pass of the loop: answer requests, publish what is due, look after the lease, then
    /// sleep until the next thing to do (at most 20 ms). Returns `false` on SIGINT or SIGTERM.
    pub fn step(&mut self) -> Result<bool, IpcError> {
        match self.node.wait(Duration::ZERO) {
            Err(NodeWaitFailure::TerminationRequest) => return Ok(false),
            Ok(()) | Err(NodeWaitFailure::Interrupt) => {}
        }
        // Hand the history to consoles that just subscribed (cheap when nothing changed).
        let _ = self.info_publisher.update_connections();
        let _ = self.publisher.update_connections();
        self.handle_requests()?;
        let now = Instant::now();
        if now >= self.next_housekeeping {
            self.housekeeping(now);
        }
        if self.schedule.as_ref().is_some_and(|s| s.is_due(now)) {
            self.publish_paced()?;
        }
        let mut wake = self.next_housekeeping;
        if let Some(s) = &self.schedule {
            wake = wake.min(s.due());
        }
        if let Some(until) = self.spin_until.take() {
            // Lockstep, a block just went out: poll for the next request a moment (see
            // `poll`), then sleep until woken.
            let served = self.stats.blocks;
            let mut poll = Poll::until(until.min(wake), self.manner);
            while self.stats.blocks == served && poll.pause() {
                self.handle_requests()?;
            }
            self.manner = poll.manner();
            if self.stats.blocks != served {
                return Ok(true);
            }
        }
        self.wait_for_requests(wake)
    }

    /// The wrapped plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The wrapped plant, mutably (between steps).
    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.plant
    }

    /// Ends serving and returns the wrapped plant.
    pub fn into_plant(self) -> P {
        self.plant
    }

    /// The name the plant is served as.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether a console holds the control lease.
    pub fn is_controlled(&self) -> bool {
        self.command.dynamic_config().number_of_clients() > 0
    }

    /// Pace statistics: cumulative counters and the last completed window.
    pub fn stats(&self) -> PaceStats {
        self.stats
    }

    fn handle_requests(&mut self) -> Result<(), IpcError> {
        while let Some(request) = self.responder.receive().map_err(iox("receive a request"))? {
            let wire = *request.payload();
            // A new commander does not inherit the shaker settings of the one before.
            if self.lease.holder.is_some_and(|h| h != request.origin()) {
                self.ramp_down("the commanding console was replaced");
            }
            self.lease.holder = Some(request.origin());
            self.lease.last_heard = Instant::now();
            let answer = match wire.decode(self.instance) {
                Ok(Request::Lease) => None,
                Ok(Request::Step { token }) => {
                    if self.schedule.is_none() && self.publish_block(token)? {
                        self.window.record(0.0);
                    }
                    None
                }
                Ok(Request::Command(command)) => {
                    let ack = self.plant.command(command).unwrap_or_else(|e| {
                        Ack::refused(command.id, self.next_sample, &e.to_string())
                    });
                    if ack.accepted && command.kind != CommandKind::Heartbeat {
                        self.lease.tripped = false;
                    }
                    Some(WireAck::from_ack(&ack))
                }
                Err(refusal) => {
                    if let Refusal::Protocol { theirs } = refusal {
                        self.log(format_args!(
                            "refused a request of protocol version {theirs} (ours {PROTOCOL_VERSION})"
                        ));
                    }
                    Some(WireAck::refusal(wire.id, self.next_sample, &refusal))
                }
            };
            if let Some(answer) = answer {
                // The console may have stopped waiting (fire and forget): not an error.
                let _ = request.send_copy(answer);
                let _ = self
                    .notifier
                    .notify_with_custom_event_id(EventId::new(event::ACK));
            }
        }
        Ok(())
    }

    /// Computes and publishes the next block; `false` when the wrapped plant timed out.
    ///
    /// The wrapped plant writes the block straight into a shared-memory chunk loaned (and set to
    /// [`SampleBlock::empty`]) after the previous block went out, while the console read that
    /// one, and the chunk then goes out as it is; a chunk the plant did not fill (a timeout) is
    /// kept for the next block. Measured with timestamps at each stage of the lockstep round
    /// trip on the 2-core development machine: computing into a block of the server's own and
    /// copying it into a chunk loaned then cost 0.7-2.3 µs more per block (the loan 0.2-0.4 µs,
    /// the copy 0.3-1.7 µs, most when the console's core had read the chunk last and every
    /// cache line had to come back), against 4-6 µs for the whole round trip.
    fn publish_block(&mut self, step_token: u64) -> Result<bool, IpcError> {
        let mut sample = match self.loaned.take() {
            Some(sample) => sample,
            None => self.loan()?,
        };
        match self
            .plant
            .next_block(sample.payload_mut(), self.config.plant_timeout)
        {
            Ok(()) => {}
            Err(PlantError::Timeout(_)) => {
                *sample.payload_mut() = SampleBlock::empty();
                self.loaned = Some(sample);
                self.stats.plant_timeouts += 1;
                return Ok(false);
            }
            Err(e) => return Err(IpcError::Plant(e)),
        }
        let block = sample.payload_mut();
        if self.lease.tripped {
            block.header.flags.set(StatusFlags::WATCHDOG_TRIPPED);
        }
        self.next_sample = block.header.first_sample + BLOCK_LEN as u64;
        *sample.user_header_mut() = TelemetryHeader {
            protocol_version: PROTOCOL_VERSION,
            late_blocks: u32::try_from(self.stats.late_blocks).unwrap_or(u32::MAX),
            step_token,
            sent_unix_ns: unix_ns(),
        };
        sample.send().map_err(iox("send a block"))?;
        // Fails only when no console listens.
        let _ = self.notifier.notify();
        // The next block's chunk, while the console reads this one. A failure is reported when
        // that block is due (a loan fails only when every chunk is in use).
        self.loaned = self.loan().ok();
        self.stats.blocks += 1;
        if step_token != 0 {
            self.spin_until = Some(Instant::now() + LOCKSTEP_SPIN);
        }
        Ok(true)
    }

    /// Loans a chunk for a block, set to [`SampleBlock::empty`]: the plant writes a block it has
    /// the cache lines of, and what a plant leaves untouched is NaN, as in a block of its own.
    fn loan(&self) -> Result<Loaned, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(iox("loan a telemetry sample"))?;
        Ok(sample.write_payload(SampleBlock::empty()))
    }

    fn publish_paced(&mut self) -> Result<(), IpcError> {
        let Some(schedule) = &mut self.schedule else {
            return Ok(());
        };
        let due = schedule.take(Instant::now());
        let period = schedule.period();
        if due.resynced {
            self.stats.resyncs += 1;
        }
        if self.publish_block(0)? {
            let lateness = Instant::now().saturating_duration_since(due.at);
            if lateness > period {
                self.stats.late_blocks += 1;
            }
            self.window.record(lateness.as_secs_f64());
        }
        Ok(())
    }

    /// Sleeps until `until` or until a request arrives; `false` on SIGINT or SIGTERM.
    ///
    /// A WaitSet wakes on the request listener at once but times out in whole milliseconds, so
    /// it sleeps the whole milliseconds and `node.wait` (a nanosleep) the rest: blocks go out on
    /// time to a fraction of a millisecond. (A socket timeout would be rounded to scheduler
    /// ticks, 4 ms here.)
    fn wait_for_requests(&self, until: Instant) -> Result<bool, IpcError> {
        let remaining = until.saturating_duration_since(Instant::now());
        let coarse = Duration::from_millis(remaining.as_millis() as u64);
        if coarse > Duration::ZERO {
            let guard = self
                .waitset
                .attach_notification(&self.requests)
                .map_err(iox("attach the request listener"))?;
            let mut woken = false;
            let result = self
                .waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        woken |= id.has_event_from(&guard);
                        CallbackProgression::Continue
                    },
                    coarse,
                )
                .map_err(iox("wait for requests"))?;
            drop(guard);
            self.drain_wakeups()?;
            if result == WaitSetRunResult::TerminationRequest {
                return Ok(false);
            }
            if woken {
                return Ok(true);
            }
        }
        let rest = until.saturating_duration_since(Instant::now());
        let terminated =
            rest >= MIN_WAIT && self.node.wait(rest) == Err(NodeWaitFailure::TerminationRequest);
        Ok(!terminated)
    }

    /// Consumes the pending wake-ups of the request listener (its requests are read anyway).
    fn drain_wakeups(&self) -> Result<(), IpcError> {
        match self.requests.try_wait(|_| {}) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(iox("drain the request listener")(e)),
        }
    }

    fn housekeeping(&mut self, now: Instant) {
        self.next_housekeeping = now + HOUSEKEEPING;
        self.check_lease(now);
        self.about.update_connections();
        if now >= self.next_cleanup {
            self.next_cleanup = now + CLEANUP;
            self.node.try_cleanup_dead_nodes();
        }
        if now.duration_since(self.window.start) >= self.config.stats_interval {
            self.finish_window(now);
        }
    }

    /// Notices a commanding console that left, died or went silent, ramps the shakers down, and
    /// frees the lease of a dead one.
    fn check_lease(&mut self, now: Instant) {
        let mut client = None;
        self.command.dynamic_config().list_clients(|c| {
            client = Some((c.client_id, c.node_id));
            CallbackProgression::Stop
        });
        let mut died = false;
        let mut holder_id = None;
        if let Some((_, node_id)) = client {
            // A failed listing (an interrupt) is retried on the next pass.
            let _ = self.command.nodes(|state| {
                if *state.node_id() == node_id {
                    died = matches!(state, NodeState::Dead(_));
                    holder_id = holder_node(&state, &node_id);
                    CallbackProgression::Stop
                } else {
                    CallbackProgression::Continue
                }
            });
            if died {
                // Frees the command slot, so that another console can take control.
                self.command.try_cleanup_dead_nodes();
                client = None;
                self.command.dynamic_config().list_clients(|c| {
                    client = Some((c.client_id, c.node_id));
                    CallbackProgression::Stop
                });
            }
        }
        match (self.lease.holder, client) {
            (None, None) => {}
            (Some(_), None) => {
                self.ramp_down(if died {
                    "the commanding console died"
                } else {
                    "the commanding console left"
                });
                self.lease.holder = None;
            }
            (Some(holder), Some((id, _))) if holder == id => {
                let silent = now.duration_since(self.lease.last_heard);
                if self.schedule.is_some() && silent > self.config.lease_timeout {
                    let why = format!(
                        "the commanding console sent no heartbeat for {} ms",
                        self.config.lease_timeout.as_millis()
                    );
                    self.ramp_down(&why);
                }
            }
            (holder, Some((id, _))) => {
                if holder.is_some() {
                    self.ramp_down("the commanding console was replaced");
                }
                self.lease.holder = Some(id);
                self.lease.last_heard = now;
            }
        }
        self.publish_holder(client.is_some().then_some(holder_id).flatten(), now);
    }

    /// Publishes who holds the lease (name and pid of its node) and whether it went silent,
    /// when that changed. A holder whose node details cannot be read keeps the last record.
    fn publish_holder(&mut self, node: Option<(String, u32)>, now: Instant) {
        let holder = match node {
            Some((who, pid)) => {
                let silent = self.schedule.is_some()
                    && now.duration_since(self.lease.last_heard) > self.config.lease_timeout;
                Some(LeaseHolder { who, pid, silent })
            }
            None if self.lease.holder.is_some() && self.about.holder().is_some() => return,
            None => None,
        };
        self.about.set_holder(holder);
    }

    /// Ramps the shakers down (once per lapse); levitation goes on.
    fn ramp_down(&mut self, why: &str) {
        if self.lease.tripped {
            return;
        }
        self.lease.tripped = true;
        self.stats.watchdog_trips += 1;
        let stop = Command {
            id: WATCHDOG_COMMAND_ID,
            kind: CommandKind::AllStop,
        };
        match self.plant.command(stop) {
            Ok(ack) if ack.accepted => self.log(format_args!("{why}: shakers ramp down")),
            Ok(ack) => self.log(format_args!("{why}: all-stop refused: {}", ack.reason())),
            Err(e) => self.log(format_args!("{why}: all-stop failed: {e}")),
        }
    }

    fn finish_window(&mut self, now: Instant) {
        let w = &self.window;
        let window_s = now.duration_since(w.start).as_secs_f64();
        let n = w.blocks.max(1) as f64;
        let mean = w.sum_s / n;
        let block_s = BLOCK_LEN as f64 / self.plant.describe().sample_rate_hz;
        self.stats = PaceStats {
            window_blocks: w.blocks,
            window_s,
            pace_achieved: w.blocks as f64 * block_s / window_s,
            lateness_mean_s: mean,
            lateness_max_s: w.max_s,
            jitter_rms_s: (w.sum_sq_s2 / n - mean * mean).max(0.0).sqrt(),
            ..self.stats
        };
        self.window = Window::new(now);
        let s = self.stats;
        self.log(format_args!(
            "{} blocks in {:.1} s ({:.2}x real time); lateness mean {:.3} ms, max {:.3} ms, \
             jitter {:.3} ms rms; {} late, {} resyncs, {} plant timeouts",
            s.window_blocks,
            s.window_s,
            s.pace_achieved,
            s.lateness_mean_s * 1e3,
            s.lateness_max_s * 1e3,
            s.jitter_rms_s * 1e3,
            s.late_blocks,
            s.resyncs,
            s.plant_timeouts,
        ));
    }

    fn log(&self, line: std::fmt::Arguments<'_>) {
        if self.config.log {
            eprintln!("plant '{}': {line}", self.name);
        }
    }
}
