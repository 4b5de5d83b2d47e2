//! [`ControllerEmulator`]: the real-time controller's side of the protocol, played over any
//! [`Plant`] (PROTOCOL.md §5–§7).
//!
//! The emulator binds a UDP socket and answers one bridge at a time: HELLO with HELLO_ACK,
//! COMMAND with ACK (executing each request id at most once), and it sends the plant's blocks as
//! SAMPLE_BLOCK fragments, paced against the wall clock ([`Pace::Realtime`], [`Pace::Factor`]) or
//! one per BLOCK_REQUEST ([`Pace::Lockstep`]). Its watchdog ramps the shakers down (an
//! [`CommandKind::AllStop`] into the plant, id [`WATCHDOG_COMMAND_ID`]) when the bridge sends no
//! heartbeat or command for the watchdog timeout, and it flags every block with
//! [`StatusFlags::WATCHDOG_TRIPPED`] until a HELLO, heartbeat or command arrives.
//!
//! It refuses a command whose values are outside the plant's limits
//! (`alc_plant::PlantLimits::check_command`) before it reaches the plant, as the real
//! controller does.
//!
//! For tests it injects faults into what it sends ([`FaultConfig`]: seeded loss, reordering,
//! delay, corruption) and can restart (a new session id and a reset plant).
//!
//! One loop does everything on one thread, like the iceoryx2 server of `alc-plant`: [`run_until`]
//! on the caller's thread, or [`ControllerEmulator::spawn`] onto a thread of its own with an
//! [`EmulatorHandle`]. It does not compute physics: that is the wrapped plant's business.
//!
//! [`run_until`]: ControllerEmulator::run_until

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use alc_plant::pace::{Pace, Schedule};
use alc_plant::{
    Ack, BLOCK_LEN, Command, CommandKind, Plant, PlantError, SampleBlock, StatusFlags,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::frame::{
    self, AckFrame, BlockFragment, BlockRequest, CommandFrame, Fault, FaultCode, Frame, FrameError,
    Heartbeat, Hello, HelloAck, HelloStatus, MAX_WIRE_VERSION, MIN_WIRE_VERSION, Message,
    ReplayWindow,
};
use crate::siphash::Key;
use crate::{BridgeError, io_error};

/// Id of the all-stop command the watchdog sends into the plant.
pub const WATCHDOG_COMMAND_ID: u64 = u64::MAX;
/// Id of the reset command a restart sends into the plant.
pub const RESTART_COMMAND_ID: u64 = u64::MAX - 1;

/// Longest sleep of the loop, so that the watchdog and the control requests are looked at often.
const MAX_WAIT: Duration = Duration::from_millis(5);
/// Shortest socket wait (a zero socket timeout would mean "forever").
const MIN_WAIT: Duration = Duration::from_micros(50);
/// Acknowledgements remembered for retransmitted commands.
const ACK_MEMORY: usize = 64;
/// Shortest interval between two BAD_FRAME faults to one address.
const BAD_FRAME_FAULT_INTERVAL: Duration = Duration::from_millis(100);
/// Shortest interval between two log lines about refused HELLOs.
const REFUSAL_LOG_INTERVAL: Duration = Duration::from_secs(1);
/// A peer silent for this many watchdog timeouts is forgotten: nothing more is sent to it, and
/// another bridge may say HELLO.
const PEER_EXPIRY_WATCHDOGS: u32 = 4;

/// Faults the emulator injects into the datagrams it sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultConfig {
    /// Seed of the fault generator (a `ChaCha8Rng`).
    pub seed: u64,
    /// Fraction of datagrams dropped, in `[0, 1]`.
    pub drop_fraction: f64,
    /// Fraction of datagrams held back and sent after the next one, in `[0, 1]`.
    pub reorder_fraction: f64,
    /// Delay added to every datagram.
    pub delay: Duration,
    /// Fraction of datagrams with one bit flipped, in `[0, 1]`.
    pub corrupt_fraction: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            seed: 0,
            drop_fraction: 0.0,
            reorder_fraction: 0.0,
            delay: Duration::ZERO,
            corrupt_fraction: 0.0,
        }
    }
}

impl FaultConfig {
    fn check(&self) -> Result<(), BridgeError> {
        for (key, v) in [
            ("drop_fraction", self.drop_fraction),
            ("reorder_fraction", self.reorder_fraction),
            ("corrupt_fraction", self.corrupt_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(BridgeError::Config(format!(
                    "{key} '{v}' is not within [0, 1]"
                )));
            }
        }
        Ok(())
    }
}

/// How the emulator runs.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub pace: Pace,
    /// Silence of the bridge (no heartbeat, command or HELLO) after which the shakers ramp down.
    pub watchdog_timeout: Duration,
    /// Interval of the controller's heartbeats to the bridge.
    pub heartbeat_interval: Duration,
    /// Timeout passed to the plant's `next_block`.
    pub plant_timeout: Duration,
    pub faults: FaultConfig,
    /// Write a line to stderr for each connection, watchdog trip and restart.
    pub log: bool,
    /// The rig's pre-shared key (`crate::load_key`): every frame is sealed and checked with it.
    /// Without one the emulator binds loopback only.
    pub key: Option<Key>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            pace: Pace::Realtime,
            watchdog_timeout: Duration::from_millis(250),
            heartbeat_interval: Duration::from_millis(50),
            plant_timeout: Duration::from_secs(1),
            faults: FaultConfig::default(),
            log: false,
            key: None,
        }
    }
}

/// What the emulator has done and seen.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EmulatorStats {
    /// The current session id.
    pub session_id: u64,
    /// Blocks produced and sent.
    pub blocks_sent: u64,
    /// Blocks sent again for a repeated BLOCK_REQUEST (lockstep).
    pub block_resends: u64,
    /// Datagrams handed to the fault injector.
    pub datagrams_sent: u64,
    /// Datagrams the fault injector dropped.
    pub datagrams_dropped: u64,
    /// Datagrams the fault injector held back behind the next one.
    pub datagrams_reordered: u64,
    /// Datagrams the fault injector corrupted.
    pub datagrams_corrupted: u64,
    /// Datagrams received.
    pub frames_received: u64,
    /// Datagrams refused by the decoder (bad CRC included).
    pub bad_frames: u64,
    /// Datagrams refused for a bad CRC.
    pub bad_crc: u64,
    /// Datagrams refused for a MAC that does not match the key.
    pub bad_mac: u64,
    /// Frames of the peer whose replay counter was not fresh, and HELLOs from the peer's address
    /// whose counter is not above its last one (replayed), dropped.
    pub replayed: u64,
    /// HELLOs refused for their version range.
    pub version_refusals: u64,
    /// HELLOs from another address refused while the current bridge's session was alive.
    pub taken_refusals: u64,
    /// Peers forgotten after four watchdog timeouts of silence.
    pub peers_expired: u64,
    /// Frames from a peer or session that had not said HELLO, answered with NOT_CONNECTED.
    pub not_connected: u64,
    /// Frames of a type the controller does not expect (or a BLOCK_REQUEST when paced).
    pub unexpected: u64,
    /// Commands executed by the plant (each request id once).
    pub commands_executed: u64,
    /// Commands refused before reaching the plant, for values outside the plant's limits.
    pub limit_refusals: u64,
    /// Retransmitted commands answered from memory, without executing them again.
    pub duplicate_commands: u64,
    /// Times the watchdog ramped the shakers down.
    pub watchdog_trips: u64,
    /// Silence of the bridge when the watchdog last tripped.
    pub last_trip_silence: Option<Duration>,
    /// Restarts (new session ids).
    pub restarts: u64,
    /// Times the plant timed out producing a block.
    pub plant_timeouts: u64,
    /// Times sending a datagram failed.
    pub send_errors: u64,
}

/// The bridge the emulator talks to.
struct Peer {
    addr: SocketAddr,
    nonce: u64,
    last_heard: Instant,
    /// The highest command request id executed.
    highest_request: u64,
    /// The acknowledgements of the last commands, by request id.
    acks: VecDeque<(u64, Ack)>,
    /// The highest block request id served.
    last_block_request: u64,
    /// The bridge's replay counters seen since its HELLO.
    window: ReplayWindow,
}

/// The fault injector and what it holds back.
struct Faults {
    config: FaultConfig,
    rng: ChaCha8Rng,
    held: Option<(Vec<u8>, SocketAddr)>,
    delayed: VecDeque<(Instant, Vec<u8>, SocketAddr)>,
}

impl Faults {
    fn new(config: FaultConfig) -> Self {
        Faults {
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            held: None,
            delayed: VecDeque::new(),
        }
    }
}

/// Requests of an [`EmulatorHandle`] to its running emulator.
enum Control {
    Restart,
    SetFaults(FaultConfig),
}

/// The controller's side of the protocol over a plant.
pub struct ControllerEmulator<P: Plant> {
    socket: UdpSocket,
    plant: P,
    config: EmulatorConfig,
    session_id: u64,
    started: Instant,
    tx_seq: u32,
    tx_counter: u64,
    key: Key,
    peer: Option<Peer>,
    tripped: bool,
    /// A trip whose flag no block has carried yet (paced blocks stop while tripped).
    trip_unreported: bool,
    /// When a refused HELLO was last logged, and how many were refused since without a line.
    refusal_log: Option<(Instant, u64)>,
    next_block_seq: u64,
    /// First sample of the next block.
    next_sample: u64,
    schedule: Option<Schedule>,
    next_heartbeat: Instant,
    faults: Faults,
    block: Box<SampleBlock>,
    /// The fragments of the last block, for a repeated BLOCK_REQUEST.
    last_block: Vec<BlockFragment>,
    last_bad_frame_fault: Option<(SocketAddr, Instant)>,
    stats: EmulatorStats,
}

impl<P: Plant> ControllerEmulator<P> {
    /// Binds `addr` (e.g. `127.0.0.1:0`) and prepares to serve `plant`.
    pub fn bind(
        plant: P,
        addr: impl ToSocketAddrs,
        config: EmulatorConfig,
    ) -> Result<Self, BridgeError> {
        config.faults.check()?;
        let rate = plant.describe().sample_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(BridgeError::Plant(PlantError::Malformed(format!(
                "the plant's sample rate '{rate}' is not a positive number"
            ))));
        }
        config
            .pace
            .check()
            .map_err(|e| BridgeError::Config(e.to_string()))?;
        let addrs: Vec<SocketAddr> = addr
            .to_socket_addrs()
            .map_err(io_error("resolve the controller's address"))?
            .collect();
        if config.key.is_none()
            && let Some(open) = addrs.iter().find(|a| !a.ip().is_loopback())
        {
            return Err(BridgeError::Config(format!(
                "without a pre-shared key the controller binds loopback only, and '{open}' is \
                 not: give the rig's key file (--key)"
            )));
        }
        let socket = UdpSocket::bind(&addrs[..]).map_err(io_error("bind the controller socket"))?;
        let now = Instant::now();
        let session_id = new_session_id(0);
        let key = config.key;
        Ok(ControllerEmulator {
            socket,
            plant,
            faults: Faults::new(config.faults),
            config,
            session_id,
            started: now,
            tx_seq: 0,
            tx_counter: frame::initial_counter(),
            key: key.unwrap_or_default(),
            peer: None,
            tripped: false,
            trip_unreported: false,
            refusal_log: None,
            next_block_seq: 0,
            next_sample: 0,
            schedule: None,
            next_heartbeat: now,
            block: Box::new(SampleBlock::empty()),
            last_block: Vec::new(),
            last_bad_frame_fault: None,
            stats: EmulatorStats {
                session_id,
                ..EmulatorStats::default()
            },
        })
    }

    /// The address the emulator listens on.
    pub fn local_addr(&self) -> Result<SocketAddr, BridgeError> {
        self.socket
            .local_addr()
            .map_err(io_error("read the controller socket's address"))
    }

    /// What the emulator has done so far.
    pub fn stats(&self) -> EmulatorStats {
        self.stats
    }

    /// The wrapped plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// Ends the emulator and returns the wrapped plant.
    pub fn into_plant(self) -> P {
        self.plant
    }

    /// Replaces the injected faults (the generator restarts from the new seed).
    pub fn set_faults(&mut self, faults: FaultConfig) -> Result<(), BridgeError> {
        faults.check()?;
        self.faults = Faults::new(faults);
        Ok(())
    }

    /// Plays a controller restart: a new session id, the bridge forgotten, datagrams in flight
    /// lost, and the plant reset ([`CommandKind::Reset`], id [`RESTART_COMMAND_ID`]).
    pub fn restart(&mut self) {
        self.session_id = new_session_id(self.session_id);
        self.stats.session_id = self.session_id;
        self.stats.restarts += 1;
        self.peer = None;
        self.tripped = false;
        self.schedule = None;
        self.next_block_seq = 0;
        self.last_block.clear();
        self.faults.held = None;
        self.faults.delayed.clear();
        let reset = Command {
            id: RESTART_COMMAND_ID,
            kind: CommandKind::Reset,
        };
        match self.plant.command(reset) {
            Ok(ack) if ack.accepted => self.next_sample = ack.effective_sample,
            Ok(ack) => self.log(format_args!("restart: reset refused: {}", ack.reason())),
            Err(e) => self.log(format_args!("restart: reset failed: {e}")),
        }
        self.log(format_args!(
            "restarted as session {:#018x}",
            self.session_id
        ));
    }

    /// Ends serving as a controller told to stop does: an all-stop into the plant (id
    /// [`crate::SHUTDOWN_COMMAND_ID`]), then the blocks of `ramp` of rig time, sent to the bridge, so
    /// that the shakers have ramped down before the process ends. Returns what happened, for the
    /// log.
    pub fn shut_down(&mut self, ramp: Duration) -> String {
        let stop = Command {
            id: crate::SHUTDOWN_COMMAND_ID,
            kind: CommandKind::AllStop,
        };
        let outcome = match self.plant.command(stop) {
            Ok(ack) if ack.accepted => "all-stopped".to_string(),
            Ok(ack) => format!("the all-stop was refused: {}", ack.reason()),
            Err(e) => return format!("the all-stop failed: {e}"),
        };
        let block_s = BLOCK_LEN as f64 / self.plant.describe().sample_rate_hz;
        let blocks = (ramp.as_secs_f64() / block_s).ceil() as u64;
        for _ in 0..blocks {
            if let Err(e) = self.send_block() {
                return format!("{outcome}; the ramp's blocks failed: {e}");
            }
        }
        format!("{outcome}, {blocks} blocks of ramp sent")
    }

    /// Runs until `stop` is set (looked at every few milliseconds).
    pub fn run_until(&mut self, stop: &AtomicBool) -> Result<(), BridgeError> {
        while !stop.load(Ordering::Relaxed) {
            self.step()?;
        }
        Ok(())
    }

    /// Runs the emulator on a thread of its own.
    pub fn spawn(mut self) -> Result<EmulatorHandle<P>, BridgeError>
    where
        P: Send + 'static,
    {
        let addr = self.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(self.stats));
        let (control_tx, control_rx) = mpsc::channel::<(Control, mpsc::Sender<()>)>();
        let thread = {
            let stop = Arc::clone(&stop);
            let stats = Arc::clone(&stats);
            std::thread::Builder::new()
                .name("alc-controller-emulator".to_string())
                .spawn(move || -> Result<P, BridgeError> {
                    while !stop.load(Ordering::Relaxed) {
                        while let Ok((request, done)) = control_rx.try_recv() {
                            match request {
                                Control::Restart => self.restart(),
                                Control::SetFaults(f) => self.set_faults(f)?,
                            }
                            // The handle may have stopped waiting: not an error.
                            let _ = done.send(());
                        }
                        self.step()?;
                        if let Ok(mut s) = stats.lock() {
                            *s = self.stats;
                        }
                    }
                    Ok(self.plant)
                })
                .map_err(io_error("start the emulator thread"))?
        };
        Ok(EmulatorHandle {
            thread: Some(thread),
            stop,
            stats,
            control: control_tx,
            addr,
        })
    }

    /// One pass of the loop: wait for a datagram (at most until the next thing due, and at most
    /// 5 ms), handle it, then run the watchdog, the paced blocks, the heartbeat and the delayed
    /// datagrams.
    pub fn step(&mut self) -> Result<(), BridgeError> {
        let now = Instant::now();
        let wait = self.next_wake(now).saturating_duration_since(now);
        self.socket
            .set_read_timeout(Some(wait.clamp(MIN_WAIT, MAX_WAIT)))
            .map_err(io_error("set the controller socket's timeout"))?;
        let mut buf = [0u8; 2048];
        match self.socket.recv_from(&mut buf) {
            Ok((len, from)) => {
                let now = Instant::now();
                // The watchdog looks first: a frame that ends a long silence still finds the
                // shakers ramped down, as a real controller would have done meanwhile.
                self.check_watchdog(now);
                self.handle(&buf[..len], from, now)?;
            }
            Err(e) if is_transient(&e) => {}
            Err(e) => return Err(io_error("receive on the controller socket")(e)),
        }
        let now = Instant::now();
        self.check_watchdog(now);
        self.send_paced_block(now)?;
        self.send_heartbeat(now);
        self.flush_delayed(now);
        Ok(())
    }

    fn next_wake(&self, now: Instant) -> Instant {
        let mut wake = now + MAX_WAIT;
        if let Some(peer) = &self.peer {
            wake = wake.min(self.next_heartbeat);
            if !self.tripped {
                wake = wake.min(peer.last_heard + self.config.watchdog_timeout);
            }
            if let Some(s) = &self.schedule {
                wake = wake.min(s.due());
            }
        }
        if let Some((at, _, _)) = self.faults.delayed.front() {
            wake = wake.min(*at);
        }
        wake
    }

    fn handle(&mut self, bytes: &[u8], from: SocketAddr, now: Instant) -> Result<(), BridgeError> {
        self.stats.frames_received += 1;
        let frame = match frame::decode_keyed(bytes, &self.key) {
            Ok(frame) => frame,
            Err(e) => {
                self.refuse_frame(from, &e, now);
                return Ok(());
            }
        };
        if let Message::Hello(hello) = frame.message {
            self.on_hello(hello, frame.counter, from, now);
            return Ok(());
        }
        let known = self
            .peer
            .as_ref()
            .is_some_and(|p| p.addr == from && frame.session_id == self.session_id);
        if !known {
            self.stats.not_connected += 1;
            let text = format!(
                "no HELLO from this bridge in session {:#018x}: say HELLO first",
                self.session_id
            );
            self.send_to(
                Message::Fault(Fault::new(FaultCode::NOT_CONNECTED, &text)),
                from,
            );
            return Ok(());
        }
        if let Some(peer) = &mut self.peer
            && !peer.window.accept(frame.counter)
        {
            self.stats.replayed += 1;
            return Ok(());
        }
        match frame.message {
            Message::Heartbeat(_) => self.heard(now),
            Message::Command(c) => {
                self.heard(now);
                self.on_command(c);
            }
            Message::BlockRequest(r) => self.on_block_request(r)?,
            _ => self.stats.unexpected += 1,
        }
        Ok(())
    }

    /// Counts a refused datagram and tells its sender, at most every 100 ms.
    fn refuse_frame(&mut self, from: SocketAddr, e: &FrameError, now: Instant) {
        self.stats.bad_frames += 1;
        match e {
            FrameError::BadCrc { .. } => self.stats.bad_crc += 1,
            FrameError::BadMac => self.stats.bad_mac += 1,
            _ => {}
        }
        let recent = self
            .last_bad_frame_fault
            .is_some_and(|(addr, at)| addr == from && now - at < BAD_FRAME_FAULT_INTERVAL);
        if !recent {
            self.last_bad_frame_fault = Some((from, now));
            let text = format!("frame refused: {e}");
            self.send_to(
                Message::Fault(Fault::new(FaultCode::BAD_FRAME, &text)),
                from,
            );
        }
    }

    /// The bridge proved it is alive: the watchdog starts again.
    fn heard(&mut self, now: Instant) {
        if let Some(peer) = &mut self.peer {
            peer.last_heard = now;
        }
        self.tripped = false;
    }

    fn on_hello(&mut self, hello: Hello, counter: u64, from: SocketAddr, now: Instant) {
        let min = hello.min_version.max(MIN_WIRE_VERSION);
        let max = hello.max_version.min(MAX_WIRE_VERSION);
        if min > max {
            self.stats.version_refusals += 1;
            let mut ack = self.hello_ack(hello.bridge_nonce);
            ack.status = HelloStatus::VersionUnsupported;
            ack.version = 0;
            self.send_to(Message::HelloAck(ack), from);
            let text = format!(
                "the bridge speaks versions {}..={}, the controller {MIN_WIRE_VERSION}..={MAX_WIRE_VERSION}",
                hello.min_version, hello.max_version
            );
            self.log_refusal(now, format_args!("refused a HELLO from {from}: {text}"));
            self.send_to(
                Message::Fault(Fault::new(FaultCode::VERSION_UNSUPPORTED, &text)),
                from,
            );
            return;
        }
        // One bridge session at a time: another address is refused while the peer is alive.
        if let Some(peer) = self.peer.as_ref().filter(|p| p.addr != from)
            && now.saturating_duration_since(peer.last_heard) <= self.config.watchdog_timeout
        {
            let current = peer.addr;
            self.stats.taken_refusals += 1;
            let text = format!(
                "the controller is taken: it serves the bridge at {current}, one at a time"
            );
            self.send_to(
                Message::Fault(Fault::new(FaultCode::CONTROLLER_TAKEN, &text)),
                from,
            );
            self.log_refusal(
                now,
                format_args!("refused a HELLO from {from}: serving {current}"),
            );
            return;
        }
        let same_addr = self.peer.as_ref().filter(|p| p.addr == from);
        let repeated = same_addr.is_some_and(|p| p.nonce == hello.bridge_nonce);
        // A bridge's counters only go up, over its restarts too: a HELLO of the peer's address
        // that is not above its last counter is a replay, never a reconnection.
        if same_addr.is_some_and(|p| counter <= p.window.highest()) {
            self.stats.replayed += 1;
            return;
        }
        if let Some(p) = &mut self.peer
            && repeated
        {
            p.window.accept(counter);
        }
        if !repeated {
            self.log(format_args!("bridge {from} connected"));
            self.peer = Some(Peer {
                addr: from,
                nonce: hello.bridge_nonce,
                last_heard: now,
                highest_request: 0,
                acks: VecDeque::new(),
                last_block_request: 0,
                window: ReplayWindow::starting_at(counter),
            });
            self.last_block.clear();
            self.schedule =
                Schedule::new(self.plant.describe().sample_rate_hz, self.config.pace, now);
            self.next_heartbeat = now;
        }
        self.heard(now);
        let mut ack = self.hello_ack(hello.bridge_nonce);
        ack.version = max;
        self.send_to(Message::HelloAck(ack), from);
    }

    fn hello_ack(&self, bridge_nonce: u64) -> HelloAck {
        let info = self.plant.describe();
        let rate = info.sample_rate_hz;
        let block_period_us = self.config.pace.block_period(rate).map_or(0, |p| {
            u32::try_from(p.as_micros()).unwrap_or(u32::MAX).max(1)
        });
        HelloAck {
            status: HelloStatus::Accepted,
            version: MAX_WIRE_VERSION,
            min_version: MIN_WIRE_VERSION,
            max_version: MAX_WIRE_VERSION,
            bridge_nonce,
            sample_rate_hz: rate,
            accelerometers: u8::try_from(info.accelerometers).unwrap_or(u8::MAX),
            has_truth: info.has_truth,
            block_period_us,
            watchdog_timeout_ms: u32::try_from(self.config.watchdog_timeout.as_millis())
                .unwrap_or(u32::MAX),
            next_block_seq: self.next_block_seq,
            limits: info.limits,
            name: frame::cut(&info.name, frame::MAX_NAME_LEN).to_string(),
        }
    }

    fn on_command(&mut self, c: CommandFrame) {
        let Some(peer) = &mut self.peer else {
            return;
        };
        if c.request_id <= peer.highest_request {
            // A retransmission: answer from memory, never execute twice.
            self.stats.duplicate_commands += 1;
            let remembered = peer.acks.iter().find(|(id, _)| *id == c.request_id);
            if let Some(&(request_id, ack)) = remembered {
                self.send(Message::Ack(AckFrame { request_id, ack }));
            }
            return;
        }
        peer.highest_request = c.request_id;
        let next_sample = self.next_sample;
        // A real controller refuses what is outside the rig's limits before it moves anything:
        // the same check, against the limits the rig states.
        let ack = match self.plant.describe().limits.check_command(&c.command.kind) {
            Err(e) => {
                self.stats.limit_refusals += 1;
                Ack::refused(c.command.id, next_sample, &e.to_string())
            }
            Ok(()) => {
                self.stats.commands_executed += 1;
                self.plant
                    .command(c.command)
                    .unwrap_or_else(|e| Ack::refused(c.command.id, next_sample, &e.to_string()))
            }
        };
        if let Some(peer) = &mut self.peer {
            if peer.acks.len() == ACK_MEMORY {
                peer.acks.pop_front();
            }
            peer.acks.push_back((c.request_id, ack));
        }
        self.send(Message::Ack(AckFrame {
            request_id: c.request_id,
            ack,
        }));
    }

    fn on_block_request(&mut self, r: BlockRequest) -> Result<(), BridgeError> {
        let Some(peer) = &mut self.peer else {
            return Ok(());
        };
        if self.schedule.is_some() {
            self.stats.unexpected += 1;
            return Ok(());
        }
        if r.request_id > peer.last_block_request {
            peer.last_block_request = r.request_id;
            self.send_block()?;
        } else if r.request_id == peer.last_block_request && !self.last_block.is_empty() {
            // The bridge did not get the whole block: the same block again, never a new one.
            self.stats.block_resends += 1;
            for f in self.last_block.clone() {
                self.send(Message::SampleBlock(f));
            }
        }
        Ok(())
    }

    fn send_paced_block(&mut self, now: Instant) -> Result<(), BridgeError> {
        let Some(schedule) = &mut self.schedule else {
            return Ok(());
        };
        if !schedule.is_due(now) {
            return Ok(());
        }
        schedule.take(now);
        if self.tripped {
            // The bridge is silent: nothing streams to it (a spoofed HELLO must not buy a flood).
            return Ok(());
        }
        self.send_block()
    }

    /// Asks the plant for its next block and sends it as fragments.
    fn send_block(&mut self) -> Result<(), BridgeError> {
        match self
            .plant
            .next_block(&mut self.block, self.config.plant_timeout)
        {
            Ok(()) => {}
            Err(PlantError::Timeout(_)) => {
                self.stats.plant_timeouts += 1;
                return Ok(());
            }
            Err(e) => {
                let text = format!("the rig produced no block: {e}");
                self.send(Message::Fault(Fault::new(FaultCode::PLANT, &text)));
                return Err(BridgeError::Plant(e));
            }
        }
        if self.tripped || self.trip_unreported {
            self.block.header.flags.set(StatusFlags::WATCHDOG_TRIPPED);
            self.trip_unreported = false;
        }
        self.next_sample = self.block.header.first_sample + BLOCK_LEN as u64;
        let encoded = frame::encode_block(&self.block);
        let fragments = frame::fragment_block(self.next_block_seq, &encoded);
        self.next_block_seq += 1;
        self.stats.blocks_sent += 1;
        for f in &fragments {
            self.send(Message::SampleBlock(f.clone()));
        }
        self.last_block = fragments;
        Ok(())
    }

    fn send_heartbeat(&mut self, now: Instant) {
        if self.peer.is_none() || now < self.next_heartbeat {
            return;
        }
        self.next_heartbeat = now + self.config.heartbeat_interval;
        let uptime_ms = u64::try_from(now.duration_since(self.started).as_millis()).unwrap_or(0);
        self.send(Message::Heartbeat(Heartbeat {
            uptime_ms,
            watchdog_tripped: self.tripped,
        }));
    }

    /// Ramps the shakers down when the bridge has been silent for the watchdog timeout.
    fn check_watchdog(&mut self, now: Instant) {
        let Some(peer) = &self.peer else {
            return;
        };
        let silence = now.saturating_duration_since(peer.last_heard);
        if self.tripped && silence > self.config.watchdog_timeout * PEER_EXPIRY_WATCHDOGS {
            let addr = peer.addr;
            self.peer = None;
            self.schedule = None;
            self.stats.peers_expired += 1;
            self.log(format_args!(
                "bridge {addr} silent for {} ms: forgotten, another bridge may connect",
                silence.as_millis()
            ));
            return;
        }
        if self.tripped || silence <= self.config.watchdog_timeout {
            return;
        }
        self.tripped = true;
        self.trip_unreported = true;
        self.stats.watchdog_trips += 1;
        self.stats.last_trip_silence = Some(silence);
        let stop = Command {
            id: WATCHDOG_COMMAND_ID,
            kind: CommandKind::AllStop,
        };
        let outcome = match self.plant.command(stop) {
            Ok(ack) if ack.accepted => "shakers ramp down, levitation continues".to_string(),
            Ok(ack) => format!("all-stop refused: {}", ack.reason()),
            Err(e) => format!("all-stop failed: {e}"),
        };
        let text = format!(
            "watchdog: no heartbeat or command from the bridge for {} ms: {outcome}",
            silence.as_millis()
        );
        self.log(format_args!("{text}"));
        self.send(Message::Fault(Fault::new(
            FaultCode::WATCHDOG_TRIPPED,
            &text,
        )));
    }

    /// Sends to the connected bridge, if any.
    fn send(&mut self, message: Message) {
        if let Some(addr) = self.peer.as_ref().map(|p| p.addr) {
            self.send_to(message, addr);
        }
    }

    /// Frames `message` and hands it to the fault injector.
    fn send_to(&mut self, message: Message, to: SocketAddr) {
        let mut frame = Frame::new(self.session_id, self.tx_seq, message);
        frame.counter = self.tx_counter;
        self.tx_seq = self.tx_seq.wrapping_add(1);
        self.tx_counter += 1;
        let mut bytes = frame::encode_keyed(&frame, &self.key);
        self.stats.datagrams_sent += 1;
        let f = self.faults.config;
        if self.faults.rng.random_bool(f.drop_fraction) {
            self.stats.datagrams_dropped += 1;
            return;
        }
        if self.faults.rng.random_bool(f.corrupt_fraction) {
            let i = self.faults.rng.random_range(0..bytes.len());
            let bit = self.faults.rng.random_range(0..8u32);
            bytes[i] ^= 1 << bit;
            self.stats.datagrams_corrupted += 1;
        }
        if f.delay > Duration::ZERO {
            self.faults
                .delayed
                .push_back((Instant::now() + f.delay, bytes, to));
        } else {
            self.emit(bytes, to);
        }
    }

    /// Sends the delayed datagrams that are due.
    fn flush_delayed(&mut self, now: Instant) {
        while self
            .faults
            .delayed
            .front()
            .is_some_and(|(at, _, _)| *at <= now)
        {
            if let Some((_, bytes, to)) = self.faults.delayed.pop_front() {
                self.emit(bytes, to);
            }
        }
    }

    /// Sends a datagram, or holds it back behind the next one.
    fn emit(&mut self, bytes: Vec<u8>, to: SocketAddr) {
        if let Some((held, held_to)) = self.faults.held.take() {
            self.raw_send(&bytes, to);
            self.raw_send(&held, held_to);
            return;
        }
        if self
            .faults
            .rng
            .random_bool(self.faults.config.reorder_fraction)
        {
            self.stats.datagrams_reordered += 1;
            self.faults.held = Some((bytes, to));
            return;
        }
        self.raw_send(&bytes, to);
    }

    fn raw_send(&mut self, bytes: &[u8], to: SocketAddr) {
        if self.socket.send_to(bytes, to).is_err() {
            self.stats.send_errors += 1;
        }
    }

    /// Logs a refused HELLO, at most one line per [`REFUSAL_LOG_INTERVAL`], saying how many
    /// went unlogged in between.
    fn log_refusal(&mut self, now: Instant, line: std::fmt::Arguments<'_>) {
        match &mut self.refusal_log {
            Some((at, unlogged)) if now.saturating_duration_since(*at) < REFUSAL_LOG_INTERVAL => {
                *unlogged += 1;
            }
            _ => {
                let unlogged = self.refusal_log.map_or(0, |(_, n)| n);
                let more = if unlogged > 0 {
                    format!(" ({unlogged} more refused HELLOs not logged)")
                } else {
                    String::new()
                };
                self.log(format_args!("{line}{more}"));
                self.refusal_log = Some((now, 0));
            }
        }
    }

    fn log(&self, line: std::fmt::Arguments<'_>) {
        if self.config.log {
            eprintln!("controller emulator: {line}");
        }
    }
}

/// A receive error that only means "nothing this time".
pub(crate) fn is_transient(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::WouldBlock
            | ErrorKind::TimedOut
            | ErrorKind::Interrupted
            // An ICMP "port unreachable" of an earlier send, reported on a later receive.
            | ErrorKind::ConnectionRefused
            | ErrorKind::ConnectionReset
    )
}

/// A random, non-zero session id other than `previous`.
fn new_session_id(previous: u64) -> u64 {
    loop {
        let id: u64 = rand::random();
        if id != 0 && id != previous {
            return id;
        }
    }
}

/// An emulator running on its own thread.
pub struct EmulatorHandle<P: Plant> {
    thread: Option<JoinHandle<Result<P, BridgeError>>>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<EmulatorStats>>,
    control: mpsc::Sender<(Control, mpsc::Sender<()>)>,
    addr: SocketAddr,
}

impl<P: Plant> EmulatorHandle<P> {
    /// The address the emulator listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The emulator's statistics as of its last pass (at most a few milliseconds old).
    pub fn stats(&self) -> EmulatorStats {
        self.stats.lock().map(|s| *s).unwrap_or_default()
    }

    /// Plays a controller restart, see [`ControllerEmulator::restart`]; returns once it happened.
    pub fn restart(&self) -> Result<(), BridgeError> {
        self.request(Control::Restart)
    }

    /// Replaces the injected faults; returns once they apply.
    pub fn set_faults(&self, faults: FaultConfig) -> Result<(), BridgeError> {
        faults.check()?;
        self.request(Control::SetFaults(faults))
    }

    fn request(&self, control: Control) -> Result<(), BridgeError> {
        let (done_tx, done_rx) = mpsc::channel();
        let stopped = || BridgeError::Stopped("the emulator thread has ended".to_string());
        self.control
            .send((control, done_tx))
            .map_err(|_| stopped())?;
        done_rx
            .recv_timeout(Duration::from_secs(10))
            .map_err(|_| stopped())
    }

    /// Stops the emulator and returns its plant.
    pub fn stop(mut self) -> Result<P, BridgeError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(BridgeError::Stopped(
                "the emulator thread panicked".to_string(),
            )),
            None => Err(BridgeError::Stopped("already stopped".to_string())),
        }
    }
}

impl<P: Plant> Drop for EmulatorHandle<P> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // The result is the caller's business only through `stop`.
            let _ = thread.join();
        }
    }
}
