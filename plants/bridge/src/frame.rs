//! The frame codec of the controller protocol (PROTOCOL.md §2–§4).
//!
//! A frame is one UDP datagram: a 24-byte header (magic, version, message type, flags, session id,
//! sequence number, payload length), the payload of its message type, the sender's replay
//! counter and a SipHash-2-4 MAC over all of these under the pre-shared key (the all-zero key
//! when there is none), and a CRC-32C over everything before it. Everything is little-endian.
//! [`encode_keyed`] writes a frame, and [`decode_keyed`] checks length, magic, version, CRC and
//! MAC before it reads a payload, and returns a [`FrameError`] for anything it does not accept:
//! it never panics, whatever the bytes (a property test feeds it random and mutated datagrams).
//! [`encode`] and [`decode`] use the all-zero key. Whether a counter is fresh is the receiver's
//! business ([`ReplayWindow`]).
//!
//! A sample block (17 688 bytes) does not fit a datagram: [`encode_block`] writes it, and
//! [`fragment_block`] cuts it into [`FRAGMENTS_PER_BLOCK`] fragments of at most
//! [`FRAGMENT_DATA_LEN`] bytes, which the bridge reassembles.
//!
//! This module does no I/O and knows nothing of sockets, timing or sessions.

use alc_plant::{
    Ack, BLOCK_LEN, BlockHeader, COIL_CHANNELS, Command, CommandCode, CommandKind, CommandParams,
    GAP_CHANNELS, MAX_ACCELEROMETERS, PlantLimits, REASON_LEN, REL_DISP_CHANNELS, SHAKER_CHANNELS,
    SampleBlock, ShakerSettings, StatusFlags,
};

use crate::crc::crc32c;
use crate::siphash::{Key, siphash24};

/// The first four bytes of every frame.
pub const MAGIC: [u8; 4] = *b"ALCB";
/// The protocol version this codec writes. Version 4: SET_ERRORS carries the error sources added
/// in issue 16 (load cells, amplifier bandwidth, actuator z offsets), 47 floats instead of 37.
/// Version 3 put a replay counter and a SipHash-2-4 MAC before every frame's CRC; version 2
/// appended the rig's ranges to HELLO_ACK.
pub const WIRE_VERSION: u16 = 4;
/// The oldest protocol version this codec reads (a version-3 SET_ERRORS has another length).
pub const MIN_WIRE_VERSION: u16 = 4;
/// The newest protocol version this codec reads.
pub const MAX_WIRE_VERSION: u16 = 4;
/// The first version whose frames carry the counter and MAC trailer: an older frame's length
/// fields mean something else, so it is refused before they are read.
const FIRST_AUTHENTICATED_VERSION: u16 = 3;
/// Length of the frame header, in bytes.
pub const HEADER_LEN: usize = 24;
/// Length of the replay counter and the MAC that follow the payload, in bytes.
pub const AUTH_LEN: usize = 16;
/// Length of the CRC trailer, in bytes.
pub const CRC_LEN: usize = 4;
/// Bytes of a frame besides its payload.
pub const OVERHEAD_LEN: usize = HEADER_LEN + AUTH_LEN + CRC_LEN;
/// Largest datagram either side sends or accepts, in bytes.
pub const MAX_DATAGRAM_LEN: usize = 1400;
/// Largest payload of a frame, in bytes.
pub const MAX_PAYLOAD_LEN: usize = MAX_DATAGRAM_LEN - OVERHEAD_LEN;
/// Length of the fragment header inside a SAMPLE_BLOCK payload, in bytes.
pub const FRAGMENT_HEADER_LEN: usize = 16;
/// Largest piece of a block one fragment carries, in bytes.
pub const FRAGMENT_DATA_LEN: usize = MAX_PAYLOAD_LEN - FRAGMENT_HEADER_LEN;
/// Length of an encoded block header, in bytes.
pub const BLOCK_HEADER_WIRE_LEN: usize = 88;
/// Number of per-sample channels of a block.
pub const BLOCK_CHANNELS: usize =
    MAX_ACCELEROMETERS + GAP_CHANNELS + COIL_CHANNELS + REL_DISP_CHANNELS + SHAKER_CHANNELS + 2;
/// Length of an encoded block, in bytes.
pub const BLOCK_WIRE_LEN: usize = BLOCK_HEADER_WIRE_LEN + BLOCK_CHANNELS * BLOCK_LEN * 8;
/// Fragments of one block.
pub const FRAGMENTS_PER_BLOCK: usize = BLOCK_WIRE_LEN.div_ceil(FRAGMENT_DATA_LEN);
/// Longest plant name in a HELLO_ACK, in bytes.
pub const MAX_NAME_LEN: usize = 64;
/// Longest text of a FAULT, in bytes.
pub const MAX_FAULT_TEXT_LEN: usize = 255;

/// Header flag: this frame repeats an earlier one (a retransmitted command or block request).
pub const FLAG_RETRANSMIT: u8 = 1 << 0;

/// The message type codes of the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageType {
    Hello = 1,
    HelloAck = 2,
    SampleBlock = 3,
    Command = 4,
    Ack = 5,
    Heartbeat = 6,
    Fault = 7,
    BlockRequest = 8,
}

impl MessageType {
    /// The type of code `code`, if it is one.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            1 => MessageType::Hello,
            2 => MessageType::HelloAck,
            3 => MessageType::SampleBlock,
            4 => MessageType::Command,
            5 => MessageType::Ack,
            6 => MessageType::Heartbeat,
            7 => MessageType::Fault,
            8 => MessageType::BlockRequest,
            _ => return None,
        })
    }

    /// Whether the payload layout of this type is frozen across versions (only extended at its
    /// end), so that a peer of another version can still read it.
    pub fn is_version_independent(self) -> bool {
        matches!(
            self,
            MessageType::Hello | MessageType::HelloAck | MessageType::Fault
        )
    }
}

/// One datagram of the protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Protocol version of the sender (the negotiated one after HELLO_ACK).
    pub version: u16,
    /// Header flags, see [`FLAG_RETRANSMIT`]; unknown bits are ignored by receivers.
    pub flags: u8,
    /// The controller's session id (the bridge sends the one it connected to, 0 before that).
    pub session_id: u64,
    /// Sequence number of this frame in its direction, wrapping.
    pub seq: u32,
    /// The sender's replay counter: strictly increasing over every frame it sends (PROTOCOL.md
    /// §2a); the MAC covers it.
    pub counter: u64,
    pub message: Message,
}

impl Frame {
    /// A frame of the current version with no flags.
    pub fn new(session_id: u64, seq: u32, message: Message) -> Self {
        Frame {
            version: WIRE_VERSION,
            flags: 0,
            session_id,
            seq,
            counter: 0,
            message,
        }
    }
}

/// The payload of a frame, by message type.
// A command carries the error values (47 floats); a message is decoded once and consumed at
// once, so boxing it would only allocate.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Hello(Hello),
    HelloAck(HelloAck),
    SampleBlock(BlockFragment),
    Command(CommandFrame),
    Ack(AckFrame),
    Heartbeat(Heartbeat),
    Fault(Fault),
    BlockRequest(BlockRequest),
}

impl Message {
    /// The header code of this message.
    pub fn message_type(&self) -> MessageType {
        match self {
            Message::Hello(_) => MessageType::Hello,
            Message::HelloAck(_) => MessageType::HelloAck,
            Message::SampleBlock(_) => MessageType::SampleBlock,
            Message::Command(_) => MessageType::Command,
            Message::Ack(_) => MessageType::Ack,
            Message::Heartbeat(_) => MessageType::Heartbeat,
            Message::Fault(_) => MessageType::Fault,
            Message::BlockRequest(_) => MessageType::BlockRequest,
        }
    }
}

/// HELLO, bridge → controller: the versions the bridge speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    pub min_version: u16,
    pub max_version: u16,
    /// Random per connection attempt of the bridge; echoed in the HELLO_ACK.
    pub bridge_nonce: u64,
}

/// Whether the controller accepted a HELLO.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum HelloStatus {
    Accepted = 0,
    /// No version in the bridge's range is one the controller speaks.
    VersionUnsupported = 1,
}

/// HELLO_ACK, controller → bridge: the chosen version and what the rig is.
#[derive(Debug, Clone, PartialEq)]
pub struct HelloAck {
    pub status: HelloStatus,
    /// The version both sides use from now on (0 when refused).
    pub version: u16,
    /// The oldest version the controller speaks.
    pub min_version: u16,
    /// The newest version the controller speaks.
    pub max_version: u16,
    /// The nonce of the HELLO answered.
    pub bridge_nonce: u64,
    /// Sample rate, in hertz.
    pub sample_rate_hz: f64,
    /// Accelerometers present.
    pub accelerometers: u8,
    /// Whether the truth channels carry values.
    pub has_truth: bool,
    /// Wall-clock time between blocks, in microseconds; 0 when the controller runs in lockstep
    /// (a block per BLOCK_REQUEST).
    pub block_period_us: u32,
    /// Silence of the bridge after which the controller's watchdog ramps the shakers down, in
    /// milliseconds.
    pub watchdog_timeout_ms: u32,
    /// Block sequence number of the next block the controller sends.
    pub next_block_seq: u64,
    pub limits: PlantLimits,
    /// Name of the rig (at most [`MAX_NAME_LEN`] bytes of UTF-8).
    pub name: String,
}

/// SAMPLE_BLOCK, controller → bridge: one fragment of one encoded block.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BlockFragment {
    /// Block sequence number within the controller's session.
    pub block_seq: u64,
    /// Index of this fragment, `0..count`.
    pub index: u16,
    /// Fragments of the block.
    pub count: u16,
    /// Length of the whole encoded block, in bytes.
    pub total_len: u32,
    /// Bytes `index · FRAGMENT_DATA_LEN ..` of the encoded block.
    pub data: Vec<u8>,
}

/// COMMAND, bridge → controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFrame {
    /// The bridge's number of this request, increasing from 1 per connection: the key under which
    /// the controller executes a command at most once.
    pub request_id: u64,
    pub command: Command,
}

/// ACK, controller → bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AckFrame {
    /// The request answered.
    pub request_id: u64,
    pub ack: Ack,
}

/// HEARTBEAT, both ways.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// Time since the sender started, in milliseconds.
    pub uptime_ms: u64,
    /// The controller's watchdog has ramped the shakers down (always false from the bridge).
    pub watchdog_tripped: bool,
}

/// A fault code; unknown codes are kept as they are.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultCode(pub u16);

impl FaultCode {
    /// No version in the bridge's HELLO range is spoken by the controller.
    pub const VERSION_UNSUPPORTED: FaultCode = FaultCode(1);
    /// The frame came from a peer or session that has not said HELLO (e.g. after a restart).
    pub const NOT_CONNECTED: FaultCode = FaultCode(2);
    /// The watchdog ramped the shakers down.
    pub const WATCHDOG_TRIPPED: FaultCode = FaultCode(3);
    /// A frame was refused (bad CRC, length, magic or payload).
    pub const BAD_FRAME: FaultCode = FaultCode(4);
    /// An amplifier reported a fault.
    pub const AMPLIFIER: FaultCode = FaultCode(5);
    /// The rig's own loop failed to produce a block or execute a command.
    pub const PLANT: FaultCode = FaultCode(6);
    /// The controller serves another bridge's session: this HELLO was refused.
    pub const CONTROLLER_TAKEN: FaultCode = FaultCode(7);

    /// A name for logs.
    pub fn name(self) -> &'static str {
        match self.0 {
            1 => "version-unsupported",
            2 => "not-connected",
            3 => "watchdog-tripped",
            4 => "bad-frame",
            5 => "amplifier",
            6 => "plant",
            7 => "controller-taken",
            _ => "unknown",
        }
    }
}

/// FAULT, controller → bridge.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fault {
    pub code: FaultCode,
    /// What happened, for the operator (at most [`MAX_FAULT_TEXT_LEN`] bytes of UTF-8).
    pub text: String,
}

impl Fault {
    /// A fault whose text is cut at a character boundary to fit.
    pub fn new(code: FaultCode, text: &str) -> Self {
        Fault {
            code,
            text: cut(text, MAX_FAULT_TEXT_LEN).to_string(),
        }
    }
}

/// BLOCK_REQUEST, bridge → controller, lockstep only: compute and send one block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockRequest {
    /// Increasing from 1 per connection; a repeated id asks for the same block again.
    pub request_id: u64,
}

/// Why a datagram was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("datagram of {len_bytes} bytes is shorter than a frame header and CRC")]
    TooShort { len_bytes: usize },
    #[error("datagram of {len_bytes} bytes is longer than the {MAX_DATAGRAM_LEN} allowed")]
    TooLong { len_bytes: usize },
    #[error("bad magic: not a frame of the controller protocol")]
    BadMagic,
    #[error("payload length '{declared_bytes}' does not match the {actual_bytes} bytes received")]
    LengthMismatch {
        declared_bytes: usize,
        actual_bytes: usize,
    },
    #[error("bad CRC: frame says {sent:#010x}, bytes give {computed:#010x}")]
    BadCrc { sent: u32, computed: u32 },
    #[error("bad MAC: the frame was not sealed with this side's key")]
    BadMac,
    #[error(
        "unsupported protocol version '{version}' (this side speaks {MIN_WIRE_VERSION}..={MAX_WIRE_VERSION})"
    )]
    UnsupportedVersion { version: u16 },
    #[error("unknown message type '{code}'")]
    UnknownType { code: u8 },
    #[error("malformed {what}: {reason}")]
    Malformed { what: &'static str, reason: String },
}

/// Writes `frame` as one datagram, sealed with the all-zero key (no pre-shared key).
pub fn encode(frame: &Frame) -> Vec<u8> {
    encode_keyed(frame, &Key::default())
}

/// Writes `frame` as one datagram, its MAC under `key`.
///
/// Strings longer than their field allows are cut at a character boundary. A fragment whose data
/// is longer than [`FRAGMENT_DATA_LEN`] gives a datagram that [`decode`] refuses as too long: use
/// [`fragment_block`] to cut blocks.
pub fn encode_keyed(frame: &Frame, key: &Key) -> Vec<u8> {
    let mut out = Vec::with_capacity(MAX_DATAGRAM_LEN);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&frame.version.to_le_bytes());
    out.push(frame.message.message_type() as u8);
    out.push(frame.flags);
    out.extend_from_slice(&frame.session_id.to_le_bytes());
    out.extend_from_slice(&frame.seq.to_le_bytes());
    // The payload length and two reserved bytes are written once the payload is known.
    out.extend_from_slice(&[0; 4]);
    encode_payload(&frame.message, &mut out);
    let payload_len = out.len() - HEADER_LEN;
    // A payload longer than 65535 bytes cannot be declared; its length field then saturates, and
    // `decode` refuses the datagram as too long anyway.
    let declared = u16::try_from(payload_len).unwrap_or(u16::MAX);
    out[20..22].copy_from_slice(&declared.to_le_bytes());
    out.extend_from_slice(&frame.counter.to_le_bytes());
    out.extend_from_slice(&[0; 8 + CRC_LEN]);
    seal(&mut out, key);
    out
}

/// Writes the MAC under `key` and the CRC of an encoded frame again, after its header, payload
/// or counter were changed in place (tests forge frames so). Shorter buffers are left alone.
pub fn seal(bytes: &mut [u8], key: &Key) {
    let n = bytes.len();
    if n < OVERHEAD_LEN {
        return;
    }
    let mac_at = n - CRC_LEN - 8;
    let mac = siphash24(key, &bytes[..mac_at]);
    bytes[mac_at..n - CRC_LEN].copy_from_slice(&mac.to_le_bytes());
    let crc = crc32c(&bytes[..n - CRC_LEN]);
    bytes[n - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
}

/// Reads one datagram sealed with the all-zero key.
pub fn decode(bytes: &[u8]) -> Result<Frame, FrameError> {
    decode_keyed(bytes, &Key::default())
}

/// Reads one datagram, checking its length, magic, version, CRC and MAC under `key` first.
pub fn decode_keyed(bytes: &[u8], key: &Key) -> Result<Frame, FrameError> {
    let len_bytes = bytes.len();
    if len_bytes < OVERHEAD_LEN {
        return Err(FrameError::TooShort { len_bytes });
    }
    if len_bytes > MAX_DATAGRAM_LEN {
        return Err(FrameError::TooLong { len_bytes });
    }
    let mut header = Reader::new(&bytes[..HEADER_LEN], "frame header");
    if header.bytes(4)? != MAGIC {
        return Err(FrameError::BadMagic);
    }
    let version = header.u16()?;
    // Before version 3 a frame had no counter and MAC: its length fields mean something else.
    if version < FIRST_AUTHENTICATED_VERSION {
        return Err(FrameError::UnsupportedVersion { version });
    }
    let type_code = header.u8()?;
    let flags = header.u8()?;
    let session_id = header.u64()?;
    let seq = header.u32()?;
    let declared_bytes = usize::from(header.u16()?);
    let actual_bytes = len_bytes - OVERHEAD_LEN;
    if declared_bytes != actual_bytes {
        return Err(FrameError::LengthMismatch {
            declared_bytes,
            actual_bytes,
        });
    }
    let body_end = HEADER_LEN + actual_bytes;
    let mut trailer = Reader::new(&bytes[body_end..], "trailer");
    let counter = trailer.u64()?;
    let mac = trailer.u64()?;
    let sent = trailer.u32()?;
    let computed = crc32c(&bytes[..len_bytes - CRC_LEN]);
    if sent != computed {
        return Err(FrameError::BadCrc { sent, computed });
    }
    if mac != siphash24(key, &bytes[..body_end + 8]) {
        return Err(FrameError::BadMac);
    }
    let Some(message_type) = MessageType::from_code(type_code) else {
        return Err(FrameError::UnknownType { code: type_code });
    };
    let known = (MIN_WIRE_VERSION..=MAX_WIRE_VERSION).contains(&version);
    if !(known || message_type.is_version_independent()) {
        return Err(FrameError::UnsupportedVersion { version });
    }
    let message = decode_payload(message_type, &bytes[HEADER_LEN..body_end])?;
    Ok(Frame {
        version,
        flags,
        session_id,
        seq,
        counter,
        message,
    })
}

/// Which replay counters of one sender were seen: the highest, and a bitmap of the 64 below it,
/// so that datagrams reordered in transit still pass while a repeated counter never does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplayWindow {
    highest: u64,
    /// Bit `i` set: counter `highest - i` was seen (bit 0 is `highest` itself).
    seen: u64,
}

impl ReplayWindow {
    /// Counters the window remembers below the highest.
    pub const WIDTH: u64 = 64;

    /// A window whose first accepted counter is `first`: nothing at or below it is fresh.
    pub fn starting_at(first: u64) -> Self {
        ReplayWindow {
            highest: first,
            seen: u64::MAX,
        }
    }

    /// Whether `counter` is fresh (and records it): above the highest, or within the window below
    /// it and not seen before.
    pub fn accept(&mut self, counter: u64) -> bool {
        if counter > self.highest {
            let shift = counter - self.highest;
            self.seen = if shift >= Self::WIDTH {
                1
            } else {
                (self.seen << shift) | 1
            };
            self.highest = counter;
            return true;
        }
        let back = self.highest - counter;
        if back >= Self::WIDTH || self.seen & (1 << back) != 0 {
            return false;
        }
        self.seen |= 1 << back;
        true
    }

    /// The highest counter accepted.
    pub fn highest(&self) -> u64 {
        self.highest
    }
}

/// A sender's first replay counter: the wall clock in microseconds since 1970, so that a sender
/// that restarts goes on above the counters it used before (and 1 before 1970).
pub fn initial_counter() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX / 2))
}

fn encode_payload(message: &Message, out: &mut Vec<u8>) {
    let mut w = Writer(out);
    match message {
        Message::Hello(h) => {
            w.u16(h.min_version);
            w.u16(h.max_version);
            w.u64(h.bridge_nonce);
        }
        Message::HelloAck(a) => {
            w.u8(a.status as u8);
            w.u16(a.version);
            w.u16(a.min_version);
            w.u16(a.max_version);
            w.u64(a.bridge_nonce);
            w.f64(a.sample_rate_hz);
            w.u8(a.accelerometers);
            w.bool(a.has_truth);
            w.u32(a.block_period_us);
            w.u32(a.watchdog_timeout_ms);
            w.u64(a.next_block_seq);
            let l = &a.limits;
            for v in [
                l.shaker_force_n,
                l.coil_current_a,
                l.nominal_gap_m,
                l.touchdown_gap_m,
                l.accel_range_m_s2,
                l.housing_mass_kg,
            ] {
                w.f64(v);
            }
            w.text(&a.name, MAX_NAME_LEN);
            // Version 2 appends, after the name (the layout of version 1 is frozen).
            for v in [
                l.freq_min_rad_s,
                l.freq_max_rad_s,
                l.static_min_n,
                l.static_max_n,
                l.design_preload_n,
            ] {
                w.f64(v);
            }
        }
        Message::SampleBlock(f) => {
            w.u64(f.block_seq);
            w.u16(f.index);
            w.u16(f.count);
            w.u32(f.total_len);
            w.0.extend_from_slice(&f.data);
        }
        Message::Command(c) => {
            w.u64(c.request_id);
            w.u64(c.command.id);
            encode_kind(&c.command.kind, &mut w);
        }
        Message::Ack(a) => {
            w.u64(a.request_id);
            w.u64(a.ack.command_id);
            w.bool(a.ack.accepted);
            w.u64(a.ack.effective_sample);
            w.text(a.ack.reason(), REASON_LEN);
        }
        Message::Heartbeat(h) => {
            w.u64(h.uptime_ms);
            w.bool(h.watchdog_tripped);
        }
        Message::Fault(f) => {
            w.u16(f.code.0);
            w.text(&f.text, MAX_FAULT_TEXT_LEN);
        }
        Message::BlockRequest(r) => w.u64(r.request_id),
    }
}

/// Writes a command kind: its code, then the parameters it carries, in the order of
/// `alc_plant::CommandParams` (a flag byte, the floats, a seed, or the error values).
fn encode_kind(k: &CommandKind, w: &mut Writer<'_>) {
    let code = k.code();
    let p = k.params();
    w.u8(code.code());
    if code.has_flag() {
        w.bool(p.on);
    }
    for x in &p.floats[..code.float_params().len()] {
        w.f64(*x);
    }
    if code.has_seed() {
        w.u64(p.seed);
    }
    if code.has_error_values() {
        let v = &p.error_values;
        for x in v
            .gap_gain
            .iter()
            .chain(&v.gap_offset_m)
            .chain(&v.gap_tilt_alpha_rad)
            .chain(&v.gap_tilt_beta_rad)
        {
            w.f64(*x);
        }
        w.f64(v.gap_noise_rms_m);
        for x in v.actuator_offset_x_m.iter().chain(&v.actuator_offset_y_m) {
            w.f64(*x);
        }
        for x in [
            v.accel_gain,
            v.accel_phase_lag_deg,
            v.accel_noise_rms_m_s2,
            v.accel_crosstalk_x,
            v.accel_crosstalk_y,
            v.accel_tilt_alpha_rad,
            v.accel_tilt_beta_rad,
        ] {
            w.f64(x);
        }
        for x in v.rel_disp_gain {
            w.f64(x);
        }
        w.f64(v.rel_disp_noise_rms_m);
        for x in v.shaker_force_gain {
            w.f64(x);
        }
        for x in v.load_cell_gain.iter().chain(&v.load_cell_phase_lag_deg) {
            w.f64(*x);
        }
        w.f64(v.amplifier_bandwidth_error);
        for x in v.actuator_offset_z_m {
            w.f64(x);
        }
        w.f64(v.gap_tilt_geometric);
        w.u64(v.noise_seed);
    }
}

fn decode_payload(t: MessageType, payload: &[u8]) -> Result<Message, FrameError> {
    Ok(match t {
        MessageType::Hello => {
            let mut r = Reader::new(payload, "HELLO");
            let h = Hello {
                min_version: r.u16()?,
                max_version: r.u16()?,
                bridge_nonce: r.u64()?,
            };
            // Later versions may append fields: they are ignored.
            Message::Hello(h)
        }
        MessageType::HelloAck => {
            let mut r = Reader::new(payload, "HELLO_ACK");
            let status = match r.u8()? {
                0 => HelloStatus::Accepted,
                1 => HelloStatus::VersionUnsupported,
                s => return Err(r.malformed(format!("unknown status '{s}'"))),
            };
            let mut a = HelloAck {
                status,
                version: r.u16()?,
                min_version: r.u16()?,
                max_version: r.u16()?,
                bridge_nonce: r.u64()?,
                sample_rate_hz: r.f64()?,
                accelerometers: r.u8()?,
                has_truth: r.bool()?,
                block_period_us: r.u32()?,
                watchdog_timeout_ms: r.u32()?,
                next_block_seq: r.u64()?,
                limits: PlantLimits {
                    shaker_force_n: r.f64()?,
                    coil_current_a: r.f64()?,
                    nominal_gap_m: r.f64()?,
                    touchdown_gap_m: r.f64()?,
                    accel_range_m_s2: r.f64()?,
                    housing_mass_kg: r.f64()?,
                    freq_min_rad_s: f64::NAN,
                    freq_max_rad_s: f64::NAN,
                    static_min_n: f64::NAN,
                    static_max_n: f64::NAN,
                    design_preload_n: f64::NAN,
                },
                name: r.text(MAX_NAME_LEN)?,
            };
            // The fields version 2 appends: required when the controller accepts; a refusal
            // (perhaps of a controller of version 1) may end before them, leaving them NaN.
            if a.status == HelloStatus::Accepted || !r.at_end() {
                let l = &mut a.limits;
                for x in [
                    &mut l.freq_min_rad_s,
                    &mut l.freq_max_rad_s,
                    &mut l.static_min_n,
                    &mut l.static_max_n,
                    &mut l.design_preload_n,
                ] {
                    *x = r.f64()?;
                }
            }
            // Later versions may append fields: they are ignored.
            Message::HelloAck(a)
        }
        MessageType::SampleBlock => {
            let mut r = Reader::new(payload, "SAMPLE_BLOCK");
            let block_seq = r.u64()?;
            let index = r.u16()?;
            let count = r.u16()?;
            let total_len = r.u32()?;
            if count == 0 || index >= count {
                return Err(r.malformed(format!("fragment index '{index}' of count '{count}'")));
            }
            let data = r.rest().to_vec();
            Message::SampleBlock(BlockFragment {
                block_seq,
                index,
                count,
                total_len,
                data,
            })
        }
        MessageType::Command => {
            let mut r = Reader::new(payload, "COMMAND");
            let request_id = r.u64()?;
            let id = r.u64()?;
            let kind = decode_kind(&mut r)?;
            r.finish()?;
            Message::Command(CommandFrame {
                request_id,
                command: Command { id, kind },
            })
        }
        MessageType::Ack => {
            let mut r = Reader::new(payload, "ACK");
            let request_id = r.u64()?;
            let command_id = r.u64()?;
            let accepted = r.bool()?;
            let effective_sample = r.u64()?;
            let reason = r.text(REASON_LEN)?;
            r.finish()?;
            let ack = if accepted {
                if !reason.is_empty() {
                    return Err(r.malformed("an accepted command carries a reason".to_string()));
                }
                Ack::accepted(command_id, effective_sample)
            } else {
                Ack::refused(command_id, effective_sample, &reason)
            };
            Message::Ack(AckFrame { request_id, ack })
        }
        MessageType::Heartbeat => {
            let mut r = Reader::new(payload, "HEARTBEAT");
            let h = Heartbeat {
                uptime_ms: r.u64()?,
                watchdog_tripped: r.bool()?,
            };
            r.finish()?;
            Message::Heartbeat(h)
        }
        MessageType::Fault => {
            let mut r = Reader::new(payload, "FAULT");
            Message::Fault(Fault {
                code: FaultCode(r.u16()?),
                text: r.text(MAX_FAULT_TEXT_LEN)?,
            })
        }
        MessageType::BlockRequest => {
            let mut r = Reader::new(payload, "BLOCK_REQUEST");
            let request_id = r.u64()?;
            r.finish()?;
            Message::BlockRequest(BlockRequest { request_id })
        }
    })
}

fn decode_kind(r: &mut Reader<'_>) -> Result<CommandKind, FrameError> {
    let k = r.u8()?;
    let Some(code) = CommandCode::from_code(u32::from(k)) else {
        return Err(r.malformed(format!("unknown command kind '{k}'")));
    };
    let mut p = CommandParams::default();
    if code.has_flag() {
        p.on = r.bool()?;
    }
    for x in &mut p.floats[..code.float_params().len()] {
        *x = r.f64()?;
    }
    if code.has_seed() {
        p.seed = r.u64()?;
    }
    if code.has_error_values() {
        let v = &mut p.error_values;
        for x in v
            .gap_gain
            .iter_mut()
            .chain(&mut v.gap_offset_m)
            .chain(&mut v.gap_tilt_alpha_rad)
            .chain(&mut v.gap_tilt_beta_rad)
        {
            *x = r.f64()?;
        }
        v.gap_noise_rms_m = r.f64()?;
        for x in v
            .actuator_offset_x_m
            .iter_mut()
            .chain(&mut v.actuator_offset_y_m)
        {
            *x = r.f64()?;
        }
        for x in [
            &mut v.accel_gain,
            &mut v.accel_phase_lag_deg,
            &mut v.accel_noise_rms_m_s2,
            &mut v.accel_crosstalk_x,
            &mut v.accel_crosstalk_y,
            &mut v.accel_tilt_alpha_rad,
            &mut v.accel_tilt_beta_rad,
        ] {
            *x = r.f64()?;
        }
        for x in &mut v.rel_disp_gain {
            *x = r.f64()?;
        }
        v.rel_disp_noise_rms_m = r.f64()?;
        for x in &mut v.shaker_force_gain {
            *x = r.f64()?;
        }
        for x in v
            .load_cell_gain
            .iter_mut()
            .chain(&mut v.load_cell_phase_lag_deg)
        {
            *x = r.f64()?;
        }
        v.amplifier_bandwidth_error = r.f64()?;
        for x in &mut v.actuator_offset_z_m {
            *x = r.f64()?;
        }
        v.gap_tilt_geometric = r.f64()?;
        v.noise_seed = r.u64()?;
    }
    Ok(CommandKind::from_params(code, &p))
}

/// Writes `block` in its wire layout ([`BLOCK_WIRE_LEN`] bytes): the header, then each channel's
/// samples in the order of the struct's fields. Values are written bit for bit, NaNs included.
pub fn encode_block(block: &SampleBlock) -> Vec<u8> {
    let mut out = Vec::with_capacity(BLOCK_WIRE_LEN);
    let mut w = Writer(&mut out);
    let h = &block.header;
    w.u32(h.protocol_version);
    w.u32(h.flags.0);
    w.u64(h.seq);
    w.u64(h.first_sample);
    w.f64(h.sample_rate_hz);
    w.u64(h.last_command_id);
    let s = &h.settings;
    for v in [
        s.freq_rad_s,
        s.excitation_amplitude_n,
        s.excitation_phase_deg,
        s.static_n,
        s.cancellation_amplitude_n,
        s.cancellation_phase_deg,
    ] {
        w.f64(v);
    }
    for channel in channels(block) {
        for v in channel {
            w.f64(*v);
        }
    }
    out
}

/// Reads a block written by [`encode_block`].
pub fn decode_block(bytes: &[u8]) -> Result<SampleBlock, FrameError> {
    let mut r = Reader::new(bytes, "block");
    if bytes.len() != BLOCK_WIRE_LEN {
        return Err(r.malformed(format!(
            "'{}' bytes instead of {BLOCK_WIRE_LEN}",
            bytes.len()
        )));
    }
    let mut block = SampleBlock::empty();
    block.header = BlockHeader {
        protocol_version: r.u32()?,
        flags: StatusFlags(r.u32()?),
        seq: r.u64()?,
        first_sample: r.u64()?,
        sample_rate_hz: r.f64()?,
        last_command_id: r.u64()?,
        settings: ShakerSettings {
            freq_rad_s: r.f64()?,
            excitation_amplitude_n: r.f64()?,
            excitation_phase_deg: r.f64()?,
            static_n: r.f64()?,
            cancellation_amplitude_n: r.f64()?,
            cancellation_phase_deg: r.f64()?,
        },
    };
    for channel in channels_mut(&mut block) {
        for v in channel.iter_mut() {
            *v = r.f64()?;
        }
    }
    r.finish()?;
    Ok(block)
}

/// The per-sample channels of a block, in wire order.
fn channels(b: &SampleBlock) -> impl Iterator<Item = &[f64; BLOCK_LEN]> {
    b.accel_m_s2
        .iter()
        .chain(&b.gap_m)
        .chain(&b.coil_current_a)
        .chain(&b.rel_disp_m)
        .chain(&b.shaker_force_n)
        .chain(std::iter::once(&b.truth_bearing_force_n))
        .chain(std::iter::once(&b.truth_housing_accel_m_s2))
}

/// The per-sample channels of a block, mutably, in wire order.
fn channels_mut(b: &mut SampleBlock) -> impl Iterator<Item = &mut [f64; BLOCK_LEN]> {
    b.accel_m_s2
        .iter_mut()
        .chain(&mut b.gap_m)
        .chain(&mut b.coil_current_a)
        .chain(&mut b.rel_disp_m)
        .chain(&mut b.shaker_force_n)
        .chain(std::iter::once(&mut b.truth_bearing_force_n))
        .chain(std::iter::once(&mut b.truth_housing_accel_m_s2))
}

/// Cuts an encoded block into fragments of at most [`FRAGMENT_DATA_LEN`] bytes.
pub fn fragment_block(block_seq: u64, encoded: &[u8]) -> Vec<BlockFragment> {
    let chunks: Vec<&[u8]> = encoded.chunks(FRAGMENT_DATA_LEN).collect();
    let count = u16::try_from(chunks.len()).unwrap_or(u16::MAX);
    let total_len = u32::try_from(encoded.len()).unwrap_or(u32::MAX);
    chunks
        .into_iter()
        .zip(0..count)
        .map(|(data, index)| BlockFragment {
            block_seq,
            index,
            count,
            total_len,
            data: data.to_vec(),
        })
        .collect()
}

/// `s` cut to at most `max_bytes` bytes at a character boundary.
pub(crate) fn cut(s: &str, max_bytes: usize) -> &str {
    let mut end = s.len().min(max_bytes);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

/// Appends little-endian values.
struct Writer<'a>(&'a mut Vec<u8>);

impl Writer<'_> {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn bool(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    /// A length byte and at most `max_bytes` bytes of UTF-8.
    fn text(&mut self, s: &str, max_bytes: usize) {
        let s = cut(s, max_bytes.min(usize::from(u8::MAX)));
        self.0.push(s.len() as u8);
        self.0.extend_from_slice(s.as_bytes());
    }
}

/// Reads little-endian values, refusing to read past the end.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8], what: &'static str) -> Self {
        Reader { buf, pos: 0, what }
    }

    fn malformed(&self, reason: String) -> FrameError {
        FrameError::Malformed {
            what: self.what,
            reason,
        }
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], FrameError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        match end {
            Some(end) => {
                let s = &self.buf[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.malformed(format!(
                "truncated: {n} more bytes needed at offset {} of {}",
                self.pos,
                self.buf.len()
            ))),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], FrameError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.bytes(N)?);
        Ok(a)
    }

    fn u8(&mut self) -> Result<u8, FrameError> {
        Ok(self.array::<1>()?[0])
    }
    fn bool(&mut self) -> Result<bool, FrameError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(self.malformed(format!("boolean byte '{b}' is neither 0 nor 1"))),
        }
    }
    fn u16(&mut self) -> Result<u16, FrameError> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32, FrameError> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, FrameError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, FrameError> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn text(&mut self, max_bytes: usize) -> Result<String, FrameError> {
        let len = usize::from(self.u8()?);
        if len > max_bytes {
            return Err(self.malformed(format!("text of '{len}' bytes, at most {max_bytes}")));
        }
        let bytes = self.bytes(len)?;
        match std::str::from_utf8(bytes) {
            Ok(s) => Ok(s.to_string()),
            Err(_) => Err(self.malformed("text is not UTF-8".to_string())),
        }
    }
    fn at_end(&self) -> bool {
        self.pos == self.buf.len()
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.buf[self.pos..];
        self.pos = self.buf.len();
        s
    }
    fn finish(&self) -> Result<(), FrameError> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(self.malformed(format!(
                "{} bytes left over after offset {}",
                self.buf.len() - self.pos,
                self.pos
            )))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_those_of_the_protocol_document() {
        assert_eq!(MAX_PAYLOAD_LEN, 1356);
        assert_eq!(FRAGMENT_DATA_LEN, 1340);
        assert_eq!(BLOCK_WIRE_LEN, 17_688);
        assert_eq!(FRAGMENTS_PER_BLOCK, 14);
    }

    #[test]
    fn every_fragment_fits_a_datagram() {
        let encoded = encode_block(&SampleBlock::empty());
        let fragments = fragment_block(9, &encoded);
        assert_eq!(fragments.len(), FRAGMENTS_PER_BLOCK);
        for f in fragments {
            let bytes = encode(&Frame::new(1, 0, Message::SampleBlock(f)));
            assert!(bytes.len() <= MAX_DATAGRAM_LEN, "{}", bytes.len());
            assert!(decode(&bytes).is_ok());
        }
    }

    #[test]
    fn header_fields_sit_at_their_documented_offsets() {
        let frame = Frame {
            version: WIRE_VERSION,
            flags: FLAG_RETRANSMIT,
            session_id: 0x0102_0304_0506_0708,
            seq: 0x0A0B_0C0D,
            counter: 0x1112_1314_1516_1718,
            message: Message::BlockRequest(BlockRequest { request_id: 5 }),
        };
        let key = Key(*b"0123456789abcdef");
        let b = encode_keyed(&frame, &key);
        assert_eq!(&b[0..4], b"ALCB");
        assert_eq!(b[4..6], [4, 0]);
        assert_eq!(b[6], 8);
        assert_eq!(b[7], 1);
        assert_eq!(b[8..16], [8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16..20], [0x0D, 0x0C, 0x0B, 0x0A]);
        assert_eq!(b[20..22], [8, 0]);
        assert_eq!(b[22..24], [0, 0]);
        assert_eq!(b.len(), HEADER_LEN + 8 + AUTH_LEN + CRC_LEN);
        assert_eq!(b[32..40], [0x18, 0x17, 0x16, 0x15, 0x14, 0x13, 0x12, 0x11]);
        let mac = siphash24(&key, &b[..40]);
        assert_eq!(b[40..48], mac.to_le_bytes());
        let crc = crc32c(&b[..48]);
        assert_eq!(b[48..52], crc.to_le_bytes());
        assert_eq!(decode_keyed(&b, &key), Ok(frame.clone()));
        // Another key, or none, refuses it.
        assert_eq!(decode(&b), Err(FrameError::BadMac));
    }

    #[test]
    fn the_replay_window_takes_each_counter_once_and_reordered_ones_late() {
        let mut w = ReplayWindow::starting_at(100);
        assert!(!w.accept(100));
        assert!(w.accept(102));
        assert!(w.accept(101));
        assert!(!w.accept(101));
        assert!(!w.accept(99));
        assert!(w.accept(100 + 200));
        assert!(!w.accept(102));
        assert!(w.accept(300 - 63));
        assert!(!w.accept(300 - 64));
        assert_eq!(w.highest(), 300);
    }

    #[test]
    fn a_hello_of_a_later_version_is_still_read() {
        let mut frame = Frame::new(
            0,
            1,
            Message::Hello(Hello {
                min_version: 4,
                max_version: 5,
                bridge_nonce: 7,
            }),
        );
        frame.version = 5;
        assert_eq!(decode(&encode(&frame)), Ok(frame.clone()));
        frame.message = Message::Heartbeat(Heartbeat {
            uptime_ms: 1,
            watchdog_tripped: false,
        });
        assert_eq!(
            decode(&encode(&frame)),
            Err(FrameError::UnsupportedVersion { version: 5 })
        );
    }
}
