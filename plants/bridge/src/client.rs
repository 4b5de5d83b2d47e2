//! [`UdpPlant`]: the bridge's side of the controller protocol, a [`Plant`] (PROTOCOL.md §5–§8).
//!
//! A receiver thread owns the socket's receiving end. It answers nothing itself, but it keeps
//! the link: it sends HELLO until a HELLO_ACK comes, then a HEARTBEAT every 50 ms, whether or not
//! the caller is inside `next_block` (so the controller's watchdog stays fed while the engine
//! computes), reassembles SAMPLE_BLOCK fragments into a bounded queue of blocks, and matches
//! acknowledgements. The [`Plant`] calls run on the caller's thread: `command` retransmits until
//! the ACK of its request id comes, and `next_block` takes the next block from the queue (in
//! lockstep, after asking for it with a BLOCK_REQUEST).
//!
//! Faults, each counted in [`UdpStats`]:
//! - a block with a missing fragment is dropped when a later block completes; the next block
//!   delivered carries [`StatusFlags::GAP_BEFORE`]. Nothing is interpolated.
//! - a frame with a bad CRC, length or payload, or of an unsupported version, is refused.
//! - frames of another session than the current one are dropped and counted (a forged
//!   heartbeat cannot end the link); a FAULT `NOT_CONNECTED` of another session only makes the
//!   bridge say HELLO again (at most every 200 ms). A restart is known from the HELLO_ACK that
//!   answers the bridge's own nonce under a new session id: the queue and every partial block are
//!   dropped, and the first block of the new session carries [`StatusFlags::GAP_BEFORE`] and
//!   [`StatusFlags::CONTROLLER_RESTARTED`]. Nothing is replayed; a command in flight fails with
//!   [`PlantError::Lost`] (it may or may not have run).
//! - no valid frame of the session for the liveness timeout (500 ms), or paced blocks whose
//!   fragments all fall outside the reassembly window for that long (a stalled controller or
//!   bridge): the bridge says HELLO again, which resynchronizes the block sequence, and the next
//!   block carries [`StatusFlags::CONTROLLER_SILENT`]. It never gives up: `next_block` times out
//!   while the controller is away, and only dropping the plant ends the link.
//! - sequence rules (PROTOCOL.md §7): fragments outside [`REASSEMBLY_WINDOW`] blocks ahead of
//!   the last accepted block, and blocks whose `first_sample` does not increase, are dropped and
//!   counted, so that no forged or replayed fragment can wedge the reassembly.
//!
//! This module knows nothing of iceoryx2: the `alc-bridge` binary serves a [`UdpPlant`] with
//! `alc_plant::ipc::serve`.

use std::collections::{BTreeMap, VecDeque};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use alc_plant::{
    Ack, BLOCK_LEN, Command, Pace, Plant, PlantError, PlantInfo, PlantKind, SampleBlock,
    StatusFlags,
};

use crate::emulator::is_transient;
use crate::frame::{
    self, BLOCK_WIRE_LEN, BlockFragment, BlockRequest, CommandFrame, FLAG_RETRANSMIT,
    FRAGMENT_DATA_LEN, FRAGMENTS_PER_BLOCK, Fault, FaultCode, Frame, FrameError, Heartbeat, Hello,
    HelloAck, HelloStatus, MAX_WIRE_VERSION, MIN_WIRE_VERSION, Message, ReplayWindow,
};
use crate::siphash::Key;
use crate::{BridgeError, io_error};

/// How often the receiver thread looks at its timers when nothing arrives.
const POLL: Duration = Duration::from_millis(5);
/// Partial blocks kept while their fragments arrive.
const MAX_PARTIAL_BLOCKS: usize = 8;
/// Fragments are accepted for blocks `next .. next + REASSEMBLY_WINDOW`, where `next` follows the
/// last accepted block: 640 ms of blocks at real time.
pub const REASSEMBLY_WINDOW: u64 = 64;
/// Shortest interval between two handshakes started by a FAULT `NOT_CONNECTED` of another
/// session (a hint that the controller restarted, which anyone could forge without a key).
const HINT_INTERVAL: Duration = Duration::from_millis(200);
/// After a refusal of its versions during a reconnection, the bridge tries again this often.
const REFUSED_RETRY: Duration = Duration::from_secs(1);
/// Shortest condition-variable wait.
const MIN_WAIT: Duration = Duration::from_micros(200);

/// How the bridge connects, and when it gives up.
#[derive(Debug, Clone)]
pub struct UdpConfig {
    /// How long [`UdpPlant::connect`] waits for a HELLO_ACK.
    pub connect_timeout: Duration,
    /// Interval of HELLO retransmissions while connecting.
    pub hello_interval: Duration,
    /// Silence of the controller after which the bridge flags the next block
    /// [`StatusFlags::CONTROLLER_SILENT`] and says HELLO again (it never gives up).
    pub liveness_timeout: Duration,
    /// Interval of the bridge's heartbeats.
    pub heartbeat_interval: Duration,
    /// How long [`Plant::command`] waits for the acknowledgement, over all retransmissions.
    pub ack_timeout: Duration,
    /// Time without acknowledgement after which a command is sent again.
    pub retransmit_interval: Duration,
    /// Lockstep: time without a complete block after which the BLOCK_REQUEST is repeated.
    pub block_retry: Duration,
    /// Blocks kept for a caller that falls behind; older ones are dropped and counted lost.
    pub block_buffer: usize,
    /// The rig's pre-shared key (`crate::load_key`): every frame is sealed and checked with it.
    /// Without one the frames carry the MAC of the all-zero key, which authenticates nothing,
    /// and the bridge talks to a controller on loopback only.
    pub key: Option<Key>,
}

impl Default for UdpConfig {
    fn default() -> Self {
        UdpConfig {
            connect_timeout: Duration::from_secs(1),
            hello_interval: Duration::from_millis(50),
            liveness_timeout: Duration::from_millis(500),
            heartbeat_interval: Duration::from_millis(50),
            ack_timeout: Duration::from_secs(1),
            retransmit_interval: Duration::from_millis(20),
            block_retry: Duration::from_millis(20),
            block_buffer: 64,
            key: None,
        }
    }
}

/// What the bridge has seen, since it was created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UdpStats {
    /// Blocks delivered to the caller.
    pub blocks: u64,
    /// Blocks the controller sent that were not delivered: a missing fragment, a refused block,
    /// or an overflowing queue.
    pub blocks_lost: u64,
    /// Delivered blocks flagged [`StatusFlags::GAP_BEFORE`].
    pub gaps: u64,
    /// Block fragments received.
    pub fragments: u64,
    /// Fragments of blocks already delivered or given up (late, duplicated or resent).
    pub late_fragments: u64,
    /// Datagrams refused: bad CRC, length, magic, type or payload, or unsupported version.
    pub bad_frames: u64,
    /// Of these, datagrams with a bad CRC.
    pub bad_crc: u64,
    /// Of these, datagrams whose MAC does not match the key (forged, or sealed with another key).
    pub bad_mac: u64,
    /// Frames of the session whose replay counter was not fresh (replayed), dropped.
    pub replayed: u64,
    /// Of these, frames or blocks of an unsupported protocol version.
    pub version_refused: u64,
    /// Frames of a session that was left after a restart.
    pub stale_frames: u64,
    /// Frames of a session that is neither the current one nor a retired one (forged, or of a
    /// controller that restarted), dropped.
    pub foreign_session_frames: u64,
    /// Fragments outside the reassembly window ahead of the last accepted block, dropped.
    pub out_of_window_fragments: u64,
    /// Complete blocks whose `first_sample` did not increase (replayed or forged), dropped.
    pub stale_blocks: u64,
    /// Times the controller fell silent for the liveness timeout.
    pub silences: u64,
    /// Times the bridge said HELLO again to resynchronize a stalled block sequence.
    pub resyncs: u64,
    /// Commands sent again for want of an acknowledgement.
    pub retransmits: u64,
    /// Acknowledgements of requests no longer waited for (answers to retransmissions).
    pub duplicate_acks: u64,
    /// Lockstep: BLOCK_REQUESTs sent, and of these, repeated ones.
    pub block_requests: u64,
    pub block_rerequests: u64,
    /// Heartbeats sent.
    pub heartbeats_sent: u64,
    /// FAULT frames received, and of these, watchdog trips.
    pub faults: u64,
    pub watchdog_faults: u64,
    /// Controller restarts detected (new session ids).
    pub restarts: u64,
    /// Times sending a datagram failed.
    pub send_errors: u64,
}

/// Where the link to the controller stands, for the operator ([`UdpPlant::link_status`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkStatus {
    /// Blocks and acknowledgements flow.
    Connected,
    /// The controller fell silent; the bridge says HELLO until it answers.
    Silent,
    /// Saying HELLO again (a restart hint, a stall or a forgotten bridge).
    Reconnecting,
    /// The controller refused the versions the bridge speaks (at its first connection).
    Refused,
}

impl std::fmt::Display for LinkStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LinkStatus::Connected => "connected",
            LinkStatus::Silent => "controller silent",
            LinkStatus::Reconnecting => "reconnecting",
            LinkStatus::Refused => "refused",
        })
    }
}

/// The link to the controller.
#[derive(Debug, Clone)]
enum Link {
    /// Saying HELLO with this nonce, since `since`.
    Handshaking {
        nonce: u64,
        next_hello: Instant,
    },
    Connected,
    /// The controller refused the versions the bridge speaks.
    Refused {
        theirs: u16,
    },
    /// The controller serves another bridge (FAULT `CONTROLLER_TAKEN` at the first connection).
    Taken {
        text: String,
    },
}

/// A block whose fragments are arriving.
struct Partial {
    data: Vec<u8>,
    have: [bool; FRAGMENTS_PER_BLOCK],
    received: usize,
}

/// What the receiver thread and the caller share.
struct State {
    link: Link,
    session_id: u64,
    /// Sessions left after a restart, whose late frames are ignored.
    retired: Vec<u64>,
    hello_ack: Option<HelloAck>,
    last_heard: Instant,
    next_heartbeat: Instant,
    /// Sequence number of the next block to deliver; older fragments are late.
    next_seq: u64,
    partials: BTreeMap<u64, Partial>,
    /// Status bits for the next block delivered (a gap, a silence, a restart).
    flags_pending: u32,
    /// `first_sample` of the last block accepted in this session.
    last_first_sample: Option<u64>,
    /// When the last block was accepted (or the session began).
    last_block_at: Instant,
    /// Fragments refused for the window since the last accepted block.
    refused_since_block: u64,
    /// When the last handshake began.
    last_handshake: Instant,
    /// The controller has been silent for the liveness timeout and not heard since.
    silent: bool,
    /// The controller's replay counters seen in this session.
    rx_window: ReplayWindow,
    ready: VecDeque<Box<SampleBlock>>,
    next_command_request: u64,
    awaiting: Option<u64>,
    ack: Option<Ack>,
    next_block_request: u64,
    outstanding_block_request: Option<(u64, Instant)>,
    last_fault: Option<Fault>,
    stats: UdpStats,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    socket: UdpSocket,
    tx_seq: AtomicU32,
    tx_counter: AtomicU64,
    key: Key,
    stop: AtomicBool,
    config: UdpConfig,
    controller: SocketAddr,
    started: Instant,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A thread that panicked while holding the lock left counters, not invariants: go on.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn send(&self, st: &mut State, message: Message, flags: u8) {
        let mut frame = Frame::new(
            st.session_id,
            self.tx_seq.fetch_add(1, Ordering::Relaxed),
            message,
        );
        if let Some(ack) = &st.hello_ack {
            frame.version = ack.version;
        }
        frame.flags = flags;
        frame.counter = self.tx_counter.fetch_add(1, Ordering::Relaxed);
        if self
            .socket
            .send(&frame::encode_keyed(&frame, &self.key))
            .is_err()
        {
            st.stats.send_errors += 1;
        }
    }

    fn send_hello(&self, st: &mut State, nonce: u64) {
        let hello = Hello {
            min_version: MIN_WIRE_VERSION,
            max_version: MAX_WIRE_VERSION,
            bridge_nonce: nonce,
        };
        self.send(st, Message::Hello(hello), 0);
    }

    /// The receiver thread.
    fn run(&self) {
        let mut buf = [0u8; 2048];
        while !self.stop.load(Ordering::Relaxed) {
            let received = match self.socket.recv(&mut buf) {
                Ok(len) => Some(len),
                Err(e) if is_transient(&e) => None,
                // Another error of a UDP receive is not expected; pause rather than spin.
                Err(_) => {
                    std::thread::sleep(POLL);
                    None
                }
            };
            let mut st = self.lock();
            let now = Instant::now();
            if let Some(len) = received {
                self.handle(&mut st, &buf[..len], now);
                self.wake.notify_all();
            }
            self.timers(&mut st, now);
        }
    }

    fn timers(&self, st: &mut State, now: Instant) {
        let liveness = self.config.liveness_timeout;
        match st.link {
            Link::Handshaking {
                nonce, next_hello, ..
            } if now >= next_hello => {
                self.send_hello(st, nonce);
                if let Link::Handshaking { next_hello, .. } = &mut st.link {
                    *next_hello = now + self.config.hello_interval;
                }
            }
            Link::Connected if now.saturating_duration_since(st.last_heard) > liveness => {
                // Silent: say HELLO again (a restarted controller answers it under its new
                // session), and flag the next block; never give up.
                st.silent = true;
                st.stats.silences += 1;
                st.flags_pending |= StatusFlags::CONTROLLER_SILENT;
                self.start_handshake(st, now);
            }
            Link::Connected
                if st.refused_since_block > 0
                    && now.saturating_duration_since(st.last_block_at) > liveness
                    && !is_lockstep(st) =>
            {
                // Blocks keep coming but none fits the window: a stall left the sequence
                // behind. The HELLO_ACK states the controller's next block sequence number.
                st.stats.resyncs += 1;
                st.flags_pending |= StatusFlags::CONTROLLER_SILENT | StatusFlags::GAP_BEFORE;
                self.start_handshake(st, now);
            }
            Link::Connected if now >= st.next_heartbeat => {
                st.next_heartbeat = now + self.config.heartbeat_interval;
                st.stats.heartbeats_sent += 1;
                let hb = Heartbeat {
                    uptime_ms: u64::try_from(now.duration_since(self.started).as_millis())
                        .unwrap_or(u64::MAX),
                    watchdog_tripped: false,
                };
                self.send(st, Message::Heartbeat(hb), 0);
            }
            _ => {}
        }
    }

    fn handle(&self, st: &mut State, bytes: &[u8], now: Instant) {
        let frame = match frame::decode_keyed(bytes, &self.key) {
            Ok(f) => f,
            Err(e) => {
                st.stats.bad_frames += 1;
                match e {
                    FrameError::BadCrc { .. } => st.stats.bad_crc += 1,
                    FrameError::BadMac => st.stats.bad_mac += 1,
                    FrameError::UnsupportedVersion { .. } => st.stats.version_refused += 1,
                    _ => {}
                }
                return;
            }
        };
        if st.retired.contains(&frame.session_id) {
            st.stats.stale_frames += 1;
            return;
        }
        if let Message::HelloAck(ack) = &frame.message {
            self.on_hello_ack(st, &frame, ack, now);
            return;
        }
        if !matches!(st.link, Link::Connected) {
            // Before the HELLO_ACK only a fault is of interest (a version refusal explains itself).
            if let Message::Fault(f) = frame.message {
                st.stats.faults += 1;
                // Taken at the first connection: this bridge was never the controller's, and
                // says so. Later (a reconnection) it keeps saying HELLO until it is free again.
                if f.code == FaultCode::CONTROLLER_TAKEN && st.hello_ack.is_none() {
                    st.link = Link::Taken {
                        text: f.text.clone(),
                    };
                }
                st.last_fault = Some(f);
            }
            return;
        }
        if frame.session_id != st.session_id {
            // Never accepted: anyone can write a session id. A NOT_CONNECTED of another session
            // may be a restarted controller answering a heartbeat: say HELLO to find out (the
            // HELLO_ACK must echo this bridge's nonce).
            st.stats.foreign_session_frames += 1;
            let hint =
                matches!(&frame.message, Message::Fault(f) if f.code == FaultCode::NOT_CONNECTED);
            if hint && now.saturating_duration_since(st.last_handshake) >= HINT_INTERVAL {
                self.start_handshake(st, now);
            }
            return;
        }
        if !st.rx_window.accept(frame.counter) {
            st.stats.replayed += 1;
            return;
        }
        st.last_heard = now;
        match frame.message {
            Message::SampleBlock(f) => self.on_fragment(st, f, now),
            Message::Ack(a) => {
                if st.awaiting == Some(a.request_id) && st.ack.is_none() {
                    st.ack = Some(a.ack);
                } else {
                    st.stats.duplicate_acks += 1;
                }
            }
            Message::Heartbeat(_) => {}
            Message::Fault(f) => {
                st.stats.faults += 1;
                if f.code == FaultCode::WATCHDOG_TRIPPED {
                    st.stats.watchdog_faults += 1;
                }
                if f.code == FaultCode::NOT_CONNECTED {
                    // The controller forgot this bridge without restarting: say HELLO again.
                    // Its memory of acknowledged requests is gone.
                    self.start_handshake(st, now);
                }
                st.last_fault = Some(f);
            }
            _ => st.stats.bad_frames += 1,
        }
    }

    fn start_handshake(&self, st: &mut State, now: Instant) {
        let nonce = new_nonce();
        st.last_handshake = now;
        st.link = Link::Handshaking {
            nonce,
            next_hello: now + self.config.hello_interval,
        };
        self.send_hello(st, nonce);
    }

    /// The HELLO_ACK of a new session: the controller restarted.
    fn restarted(&self, st: &mut State) {
        let old = st.session_id;
        st.retired.push(old);
        // A bounded memory: the oldest retired sessions are forgotten.
        if st.retired.len() > 16 {
            st.retired.remove(0);
        }
        st.stats.restarts += 1;
        st.ready.clear();
        st.last_first_sample = None;
        st.flags_pending |= StatusFlags::CONTROLLER_RESTARTED | StatusFlags::GAP_BEFORE;
    }

    fn on_hello_ack(&self, st: &mut State, frame: &Frame, ack: &HelloAck, now: Instant) {
        let session_id = frame.session_id;
        let Link::Handshaking { nonce, .. } = st.link else {
            // A HELLO_ACK of a repeated HELLO: the first one counted.
            return;
        };
        if ack.bridge_nonce != nonce {
            st.stats.stale_frames += 1;
            return;
        }
        let version_ok = (MIN_WIRE_VERSION..=MAX_WIRE_VERSION).contains(&ack.version);
        if ack.status != HelloStatus::Accepted || !version_ok {
            st.stats.version_refused += 1;
            if st.hello_ack.is_none() {
                st.link = Link::Refused {
                    theirs: ack.max_version,
                };
            } else if let Link::Handshaking { next_hello, .. } = &mut st.link {
                // A reconnection: the controller may be upgraded again; the bridge stays.
                *next_hello = now + REFUSED_RETRY;
            }
            return;
        }
        let reconnection = st.hello_ack.is_some();
        if reconnection && session_id != st.session_id {
            self.restarted(st);
        }
        if !reconnection || session_id != st.session_id {
            st.rx_window = ReplayWindow::starting_at(frame.counter);
        } else {
            // The same controller: its counters go on.
            st.rx_window.accept(frame.counter);
        }
        st.link = Link::Connected;
        st.session_id = session_id;
        st.hello_ack = Some(ack.clone());
        st.last_heard = now;
        st.last_block_at = now;
        st.refused_since_block = 0;
        st.silent = false;
        st.next_heartbeat = now;
        if reconnection && ack.next_block_seq != st.next_seq {
            st.flags_pending |= StatusFlags::GAP_BEFORE;
        }
        st.next_seq = ack.next_block_seq;
        st.partials.clear();
        st.next_command_request = 1;
        st.next_block_request = 1;
        st.outstanding_block_request = None;
    }

    fn on_fragment(&self, st: &mut State, f: BlockFragment, now: Instant) {
        st.stats.fragments += 1;
        if f.block_seq < st.next_seq {
            st.stats.late_fragments += 1;
            return;
        }
        if f.block_seq - st.next_seq >= REASSEMBLY_WINDOW {
            st.stats.out_of_window_fragments += 1;
            st.refused_since_block += 1;
            return;
        }
        let index = usize::from(f.index);
        let offset = index * FRAGMENT_DATA_LEN;
        let expected_len = BLOCK_WIRE_LEN.saturating_sub(offset).min(FRAGMENT_DATA_LEN);
        if usize::from(f.count) != FRAGMENTS_PER_BLOCK
            || f.total_len as usize != BLOCK_WIRE_LEN
            || index >= FRAGMENTS_PER_BLOCK
            || f.data.len() != expected_len
        {
            st.stats.bad_frames += 1;
            return;
        }
        let partial = st.partials.entry(f.block_seq).or_insert_with(|| Partial {
            data: vec![0; BLOCK_WIRE_LEN],
            have: [false; FRAGMENTS_PER_BLOCK],
            received: 0,
        });
        if partial.have[index] {
            st.stats.late_fragments += 1;
            return;
        }
        partial.have[index] = true;
        partial.received += 1;
        partial.data[offset..offset + expected_len].copy_from_slice(&f.data);
        if partial.received == FRAGMENTS_PER_BLOCK
            && let Some(done) = st.partials.remove(&f.block_seq)
        {
            self.complete(st, f.block_seq, &done.data, now);
        }
        while st.partials.len() > MAX_PARTIAL_BLOCKS {
            st.partials.pop_first();
        }
    }

    fn complete(&self, st: &mut State, seq: u64, bytes: &[u8], now: Instant) {
        let mut block = match frame::decode_block(bytes) {
            Ok(b) => Box::new(b),
            Err(_) => {
                st.stats.bad_frames += 1;
                return;
            }
        };
        match block.validate() {
            Ok(()) => {}
            Err(PlantError::ProtocolMismatch { .. }) => {
                st.stats.version_refused += 1;
                return;
            }
            Err(_) => {
                st.stats.bad_frames += 1;
                return;
            }
        }
        let first = block.header.first_sample;
        if st.last_first_sample.is_some_and(|last| first <= last) {
            // A replayed or forged block: the rig's samples only go forward within a session.
            st.stats.stale_blocks += 1;
            return;
        }
        st.last_first_sample = Some(first);
        st.last_block_at = now;
        st.refused_since_block = 0;
        // Every block before this one that has not completed is given up.
        let lost = seq - st.next_seq;
        st.partials.retain(|&k, _| k > seq);
        if lost > 0 {
            st.stats.blocks_lost += lost;
            st.flags_pending |= StatusFlags::GAP_BEFORE;
        }
        st.next_seq = seq + 1;
        if st.ready.len() >= self.config.block_buffer.max(1) {
            st.ready.pop_front();
            st.stats.blocks_lost += 1;
            match st.ready.front_mut() {
                Some(front) => front.header.flags.set(StatusFlags::GAP_BEFORE),
                None => st.flags_pending |= StatusFlags::GAP_BEFORE,
            }
        }
        block.header.flags.set(st.flags_pending);
        st.flags_pending = 0;
        st.ready.push_back(block);
        st.outstanding_block_request = None;
    }
}

/// Whether the controller produces a block per request.
fn is_lockstep(st: &State) -> bool {
    st.hello_ack
        .as_ref()
        .is_some_and(|a| a.block_period_us == 0)
}

/// The rig's real-time controller, reached over UDP, as a [`Plant`] (kind: hardware).
pub struct UdpPlant {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    info: PlantInfo,
}

impl UdpPlant {
    /// Says HELLO to the controller at `controller` and waits up to `config.connect_timeout` for
    /// its HELLO_ACK.
    pub fn connect(controller: impl ToSocketAddrs, config: UdpConfig) -> Result<Self, BridgeError> {
        let addr = controller
            .to_socket_addrs()
            .map_err(io_error("resolve the controller's address"))?
            .next()
            .ok_or_else(|| {
                BridgeError::Config("the controller's address resolves to nothing".to_string())
            })?;
        if config.key.is_none() && !addr.ip().is_loopback() {
            return Err(BridgeError::Config(format!(
                "without a pre-shared key the bridge reaches a controller on loopback only, and \
                 '{addr}' is not: give the rig's key file (--key)"
            )));
        }
        // A controller on this machine is reached from loopback, any other from any interface.
        let local: SocketAddr = match (addr.ip().is_loopback(), addr.is_ipv4()) {
            (true, true) => ([127, 0, 0, 1], 0).into(),
            (true, false) => (std::net::Ipv6Addr::LOCALHOST, 0).into(),
            (false, true) => ([0, 0, 0, 0], 0).into(),
            (false, false) => (std::net::Ipv6Addr::UNSPECIFIED, 0).into(),
        };
        let socket = UdpSocket::bind(local).map_err(io_error("bind the bridge socket"))?;
        socket
            .connect(addr)
            .map_err(io_error("connect the bridge socket"))?;
        socket
            .set_read_timeout(Some(POLL))
            .map_err(io_error("set the bridge socket's timeout"))?;
        let now = Instant::now();
        let state = State {
            link: Link::Handshaking {
                nonce: new_nonce(),
                next_hello: now,
            },
            session_id: 0,
            retired: Vec::new(),
            hello_ack: None,
            last_heard: now,
            next_heartbeat: now,
            next_seq: 0,
            partials: BTreeMap::new(),
            flags_pending: 0,
            last_first_sample: None,
            last_block_at: now,
            refused_since_block: 0,
            last_handshake: now,
            silent: false,
            rx_window: ReplayWindow::starting_at(0),
            ready: VecDeque::new(),
            next_command_request: 1,
            awaiting: None,
            ack: None,
            next_block_request: 1,
            outstanding_block_request: None,
            last_fault: None,
            stats: UdpStats::default(),
        };
        let shared = Arc::new(Shared {
            state: Mutex::new(state),
            wake: Condvar::new(),
            socket,
            tx_seq: AtomicU32::new(0),
            tx_counter: AtomicU64::new(frame::initial_counter()),
            key: config.key.unwrap_or_default(),
            stop: AtomicBool::new(false),
            config,
            controller: addr,
            started: now,
        });
        let thread = {
            let shared = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("alc-bridge-receiver".to_string())
                .spawn(move || shared.run())
                .map_err(io_error("start the bridge's receiver thread"))?
        };
        let mut plant = UdpPlant {
            shared,
            thread: Some(thread),
            info: placeholder_info(),
        };
        plant.wait_connected()?;
        Ok(plant)
    }

    fn wait_connected(&mut self) -> Result<(), BridgeError> {
        let shared = Arc::clone(&self.shared);
        let deadline = Instant::now() + shared.config.connect_timeout;
        let mut st = shared.lock();
        loop {
            match &st.link {
                Link::Connected => {
                    if let Some(ack) = &st.hello_ack {
                        self.info = info_of(ack);
                    }
                    return Ok(());
                }
                Link::Refused { theirs } => {
                    return Err(BridgeError::Plant(PlantError::ProtocolMismatch {
                        ours: u32::from(MAX_WIRE_VERSION),
                        theirs: u32::from(*theirs),
                    }));
                }
                Link::Taken { text } => {
                    return Err(BridgeError::Taken {
                        controller: shared.controller,
                        text: text.clone(),
                    });
                }
                Link::Handshaking { .. } => {}
            }
            let now = Instant::now();
            if now >= deadline {
                let detail = st
                    .last_fault
                    .as_ref()
                    .map(|f| format!(" (last fault: {}: {})", f.code.name(), f.text))
                    .unwrap_or_default();
                return Err(BridgeError::Plant(PlantError::Lost(format!(
                    "no HELLO_ACK from the controller at {} within {} ms{detail}",
                    shared.controller,
                    shared.config.connect_timeout.as_millis()
                ))));
            }
            st = wait(&shared, st, deadline - now);
        }
    }

    /// What the bridge has seen so far.
    pub fn stats(&self) -> UdpStats {
        self.shared.lock().stats
    }

    /// The last FAULT the controller sent.
    pub fn last_fault(&self) -> Option<Fault> {
        self.shared.lock().last_fault.clone()
    }

    /// The controller's current session id (it changes when the controller restarts).
    pub fn session_id(&self) -> u64 {
        self.shared.lock().session_id
    }

    /// The protocol version negotiated with the controller.
    pub fn version(&self) -> u16 {
        self.shared
            .lock()
            .hello_ack
            .as_ref()
            .map_or(0, |a| a.version)
    }

    /// Whether the controller produces a block per request (lockstep) rather than paced.
    pub fn is_lockstep(&self) -> bool {
        self.shared
            .lock()
            .hello_ack
            .as_ref()
            .is_some_and(|a| a.block_period_us == 0)
    }

    /// Wall-clock time between the controller's blocks (`None` in lockstep).
    pub fn block_period(&self) -> Option<Duration> {
        self.shared
            .lock()
            .hello_ack
            .as_ref()
            .filter(|a| a.block_period_us > 0)
            .map(|a| Duration::from_micros(u64::from(a.block_period_us)))
    }

    /// The pace to serve this controller at, and how long a server should wait for one block:
    /// the controller's own real time (`Realtime` at 10 ms a block, the factor of a faster
    /// controller) and one block period, or `Lockstep` and `lockstep_wait`. A server that waits
    /// no longer than that never holds command acknowledgements up for more than a block.
    pub fn serving_pace(&self, lockstep_wait: Duration) -> (Pace, Duration) {
        let rate_hz = self.info.sample_rate_hz;
        match self.block_period() {
            None => (Pace::Lockstep, lockstep_wait),
            Some(period) => {
                // A controller's rate that gives no duration is served at its own period.
                let real_block =
                    Duration::try_from_secs_f64(BLOCK_LEN as f64 / rate_hz).unwrap_or(period);
                let factor = real_block.as_secs_f64() / period.as_secs_f64();
                let pace = if (factor - 1.0).abs() < 1e-6 {
                    Pace::Realtime
                } else {
                    Pace::Factor(factor)
                };
                (pace, period)
            }
        }
    }

    /// The controller's address.
    pub fn controller_addr(&self) -> SocketAddr {
        self.shared.controller
    }

    /// Where the link stands: connected, silent, or saying HELLO again.
    pub fn link_status(&self) -> LinkStatus {
        let st = self.shared.lock();
        match st.link {
            Link::Connected => LinkStatus::Connected,
            Link::Refused { .. } | Link::Taken { .. } => LinkStatus::Refused,
            Link::Handshaking { .. } if st.silent => LinkStatus::Silent,
            Link::Handshaking { .. } => LinkStatus::Reconnecting,
        }
    }

    /// [`Plant::command`] with its own acknowledgement timeout (the all-stop of a shutdown waits
    /// less than the configured one).
    pub fn command_within(
        &mut self,
        command: Command,
        ack_timeout: Duration,
    ) -> Result<Ack, PlantError> {
        let shared = Arc::clone(&self.shared);
        let config = &shared.config;
        let mut st = shared.lock();

        match st.link {
            Link::Connected => {}
            Link::Refused { theirs } => return Err(Self::refused(theirs)),
            Link::Handshaking { .. } | Link::Taken { .. } => {
                return Err(PlantError::Lost(format!(
                    "not connected to the controller at {}: reconnecting; command {} was not sent",
                    shared.controller, command.id
                )));
            }
        }
        if let Some(ack) = &st.hello_ack {
            self.info = info_of(ack);
        }
        let session = st.session_id;
        let request_id = st.next_command_request;
        st.next_command_request += 1;
        st.awaiting = Some(request_id);
        st.ack = None;
        let message = Message::Command(CommandFrame {
            request_id,
            command,
        });
        shared.send(&mut st, message.clone(), 0);
        let start = Instant::now();
        let deadline = start + ack_timeout;
        let mut last_sent = start;
        let mut transmissions = 1u32;
        loop {
            if let Some(ack) = st.ack.take() {
                st.awaiting = None;
                return Ok(ack);
            }
            if st.session_id != session || !matches!(st.link, Link::Connected) {
                st.awaiting = None;
                let why = if st.session_id == session {
                    format!(
                        "the link to the controller at {} was reset while waiting",
                        shared.controller
                    )
                } else {
                    format!(
                        "the controller at {} restarted (session {session:#018x} became {:#018x}); \
                         nothing was replayed, and everything identified before is stale",
                        shared.controller, st.session_id
                    )
                };
                return Err(PlantError::Lost(format!(
                    "{why}; command {} may or may not have been carried out",
                    command.id
                )));
            }
            let now = Instant::now();
            if now >= deadline {
                st.awaiting = None;
                return Err(PlantError::Lost(format!(
                    "the controller at {} did not acknowledge command {} within {} ms \
                     ({transmissions} transmissions)",
                    shared.controller,
                    command.id,
                    ack_timeout.as_millis()
                )));
            }
            if now >= last_sent + config.retransmit_interval {
                st.stats.retransmits += 1;
                transmissions += 1;
                last_sent = now;
                shared.send(&mut st, message.clone(), FLAG_RETRANSMIT);
            }
            let until = deadline.min(last_sent + config.retransmit_interval);
            st = wait(&shared, st, until.saturating_duration_since(now));
        }
    }

    fn refused(theirs: u16) -> PlantError {
        PlantError::ProtocolMismatch {
            ours: u32::from(MAX_WIRE_VERSION),
            theirs: u32::from(theirs),
        }
    }
}

impl Plant for UdpPlant {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        let timeout = self.shared.config.ack_timeout;
        self.command_within(command, timeout)
    }

    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        let shared = Arc::clone(&self.shared);
        let config = &shared.config;
        let deadline = Instant::now() + timeout;
        let mut st = shared.lock();
        loop {
            if let Some(block) = st.ready.pop_front() {
                *out = *block;
                st.stats.blocks += 1;
                if out.header.flags.has(StatusFlags::GAP_BEFORE) {
                    st.stats.gaps += 1;
                }
                return Ok(());
            }
            let now = Instant::now();
            let mut until = deadline;
            match st.link {
                Link::Refused { theirs } => return Err(Self::refused(theirs)),
                // Reconnecting (the receiver thread says HELLO): no block until it answers; the
                // call times out, and the caller asks again.
                Link::Handshaking { .. } | Link::Taken { .. } => {}
                Link::Connected => {
                    if let Some(ack) = &st.hello_ack {
                        self.info = info_of(ack);
                    }
                    if is_lockstep(&st) {
                        let retry = match st.outstanding_block_request {
                            None => {
                                let id = st.next_block_request;
                                st.next_block_request += 1;
                                st.stats.block_requests += 1;
                                Some((id, 0))
                            }
                            Some((id, at)) if now >= at + config.block_retry => {
                                st.stats.block_rerequests += 1;
                                Some((id, FLAG_RETRANSMIT))
                            }
                            Some(_) => None,
                        };
                        if let Some((request_id, flags)) = retry {
                            st.outstanding_block_request = Some((request_id, now));
                            let message = Message::BlockRequest(BlockRequest { request_id });
                            shared.send(&mut st, message, flags);
                        }
                        if let Some((_, at)) = st.outstanding_block_request {
                            until = until.min(at + config.block_retry);
                        }
                    }
                }
            }
            if now >= deadline {
                return Err(PlantError::Timeout(timeout));
            }
            st = wait(&shared, st, until.saturating_duration_since(now));
        }
    }
}

impl Drop for UdpPlant {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // The receiver thread only ends; it has nothing to report.
            let _ = thread.join();
        }
    }
}

/// Waits on the shared condition variable for at most `d`.
fn wait<'a>(shared: &'a Shared, st: MutexGuard<'a, State>, d: Duration) -> MutexGuard<'a, State> {
    match shared.wake.wait_timeout(st, d.max(MIN_WAIT)) {
        Ok((st, _)) => st,
        Err(poisoned) => poisoned.into_inner().0,
    }
}

/// The plant description a HELLO_ACK gives.
fn info_of(ack: &HelloAck) -> PlantInfo {
    PlantInfo {
        name: ack.name.clone(),
        kind: PlantKind::Hardware,
        sample_rate_hz: ack.sample_rate_hz,
        accelerometers: usize::from(ack.accelerometers),
        has_truth: ack.has_truth,
        limits: ack.limits,
    }
}

/// The description before the HELLO_ACK (never seen by a caller: `connect` waits for it).
fn placeholder_info() -> PlantInfo {
    PlantInfo {
        name: String::new(),
        kind: PlantKind::Hardware,
        sample_rate_hz: 0.0,
        accelerometers: 0,
        has_truth: false,
        limits: alc_plant::PlantLimits {
            shaker_force_n: 0.0,
            coil_current_a: 0.0,
            nominal_gap_m: 0.0,
            touchdown_gap_m: 0.0,
            accel_range_m_s2: 0.0,
            housing_mass_kg: 0.0,
            freq_min_rad_s: 0.0,
            freq_max_rad_s: 0.0,
            static_min_n: 0.0,
            static_max_n: 0.0,
            design_preload_n: 0.0,
        },
    }
}

/// A random nonce for one connection attempt.
fn new_nonce() -> u64 {
    rand::random()
}
