//! What crosses shared memory, and the checks on receipt.
//!
//! The block is [`SampleBlock`] itself: it holds numbers only, so every bit pattern is a value, and
//! a receiver reads it in place and checks it with [`SampleBlock::validate`]. Commands,
//! acknowledgements and the plant description hold enums, `bool`s and strings in the crate's
//! types; on the wire they are plain structs of integers and floats, and decoding checks every
//! discriminant, flag and length, so a malformed or foreign peer is refused with a message
//! instead of producing an invalid value. Each type's cross-process identity is pinned by its
//! `type_name` (`alc::...`); each carries the [`PROTOCOL_VERSION`] of its sender.

use iceoryx2::prelude::ZeroCopySend;

use super::{MAX_NAME_LEN, Pace};
use crate::{
    Ack, BlockHeader, Command, CommandCode, CommandKind, CommandParams, ErrorValues,
    PROTOCOL_VERSION, PlantError, PlantInfo, PlantKind, PlantLimits, REASON_LEN, SampleBlock,
    ShakerSettings, StatusFlags,
};

// SAFETY: `SampleBlock` is `#[repr(C)]` and, as `only_numbers` below proves at compile time,
// made of `u32`, `u64` and `f64` fields and arrays of them only: it holds no pointer and every bit
// pattern is a valid value, so a block written by another process can be read in place.
unsafe impl ZeroCopySend for SampleBlock {
    unsafe fn type_name() -> &'static str {
        "alc::SampleBlock"
    }
}

// SAFETY: `#[repr(C)]`, numbers only (see `only_numbers`).
unsafe impl ZeroCopySend for ErrorValues {
    unsafe fn type_name() -> &'static str {
        "alc::ErrorValues"
    }
}

// SAFETY: `#[repr(C)]`, numbers only (see `only_numbers`).
unsafe impl ZeroCopySend for PlantLimits {
    unsafe fn type_name() -> &'static str {
        "alc::PlantLimits"
    }
}

/// Plain numbers: types for which every bit pattern is a value.
trait Number {}
impl Number for u32 {}
impl Number for u64 {}
impl Number for f64 {}
impl<T: Number, const N: usize> Number for [T; N] {}

fn number<T: Number>(_: &T) {}

/// Fails to compile when a field that is not a plain number is added to a type that crosses
/// shared memory as is (the patterns are exhaustive).
#[allow(dead_code)]
fn only_numbers(block: &SampleBlock, errors: &ErrorValues, limits: &PlantLimits) {
    let SampleBlock {
        header,
        accel_m_s2,
        gap_m,
        coil_current_a,
        rel_disp_m,
        shaker_force_n,
        truth_bearing_force_n,
        truth_housing_accel_m_s2,
    } = block;
    let BlockHeader {
        protocol_version,
        flags: StatusFlags(flags),
        seq,
        first_sample,
        sample_rate_hz,
        last_command_id,
        settings,
    } = header;
    let ShakerSettings {
        freq_rad_s,
        excitation_amplitude_n,
        excitation_phase_deg,
        static_n,
        cancellation_amplitude_n,
        cancellation_phase_deg,
    } = settings;
    number(accel_m_s2);
    number(gap_m);
    number(coil_current_a);
    number(rel_disp_m);
    number(shaker_force_n);
    number(truth_bearing_force_n);
    number(truth_housing_accel_m_s2);
    number(protocol_version);
    number(flags);
    number(seq);
    number(first_sample);
    number(sample_rate_hz);
    number(last_command_id);
    number(freq_rad_s);
    number(excitation_amplitude_n);
    number(excitation_phase_deg);
    number(static_n);
    number(cancellation_amplitude_n);
    number(cancellation_phase_deg);

    let ErrorValues {
        gap_gain,
        gap_offset_m,
        gap_tilt_alpha_rad,
        gap_tilt_beta_rad,
        gap_noise_rms_m,
        actuator_offset_x_m,
        actuator_offset_y_m,
        accel_gain,
        accel_phase_lag_deg,
        accel_noise_rms_m_s2,
        accel_crosstalk_x,
        accel_crosstalk_y,
        accel_tilt_alpha_rad,
        accel_tilt_beta_rad,
        rel_disp_gain,
        rel_disp_noise_rms_m,
        shaker_force_gain,
        load_cell_gain,
        load_cell_phase_lag_deg,
        amplifier_bandwidth_error,
        actuator_offset_z_m,
        gap_tilt_geometric,
        noise_seed,
    } = errors;
    for x in [
        gap_gain,
        gap_offset_m,
        gap_tilt_alpha_rad,
        gap_tilt_beta_rad,
    ] {
        number(x);
    }
    for x in [actuator_offset_x_m, actuator_offset_y_m] {
        number(x);
    }
    for x in [
        gap_noise_rms_m,
        accel_gain,
        accel_phase_lag_deg,
        accel_noise_rms_m_s2,
        accel_crosstalk_x,
        accel_crosstalk_y,
        accel_tilt_alpha_rad,
        accel_tilt_beta_rad,
        rel_disp_noise_rms_m,
    ] {
        number(x);
    }
    number(rel_disp_gain);
    number(shaker_force_gain);
    number(load_cell_gain);
    number(load_cell_phase_lag_deg);
    number(amplifier_bandwidth_error);
    number(actuator_offset_z_m);
    number(gap_tilt_geometric);
    number(noise_seed);

    let PlantLimits {
        shaker_force_n,
        coil_current_a,
        nominal_gap_m,
        touchdown_gap_m,
        accel_range_m_s2,
        housing_mass_kg,
        freq_min_rad_s,
        freq_max_rad_s,
        static_min_n,
        static_max_n,
        design_preload_n,
    } = limits;
    for x in [
        shaker_force_n,
        coil_current_a,
        nominal_gap_m,
        touchdown_gap_m,
        accel_range_m_s2,
        housing_mass_kg,
        freq_min_rad_s,
        freq_max_rad_s,
        static_min_n,
        static_max_n,
        design_preload_n,
    ] {
        number(x);
    }
}

/// Event ids on the telemetry event service (plant → consoles).
pub(super) mod event {
    /// A block was sent.
    pub const BLOCK: usize = 0;
    /// An acknowledgement is ready.
    pub const ACK: usize = 1;
    /// The plant's notifier was created (the plant is up).
    pub const CREATED: usize = 2;
    /// The plant's notifier was dropped (the plant is shutting down).
    pub const DROPPED: usize = 3;
    /// The plant's node was found dead and cleaned up.
    pub const DEAD: usize = 4;
}

/// Header of every telemetry sample.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("alc::TelemetryHeader")]
pub(super) struct TelemetryHeader {
    /// [`PROTOCOL_VERSION`] of the plant.
    pub protocol_version: u32,
    /// Blocks the plant published more than one block period late since it started
    /// (`PaceStats::late_blocks`, held at `u32::MAX` beyond it; 0 for an unpaced plant).
    pub late_blocks: u32,
    /// Lockstep: the token of the step request this block answers (0 otherwise).
    pub step_token: u64,
    /// When the plant sent the block, in nanoseconds since the Unix epoch.
    pub sent_unix_ns: u64,
}

/// What a request asks (the `op` of a [`WireCommand`]).
const OP_COMMAND: u32 = 1;
const OP_STEP: u32 = 2;
const OP_LEASE: u32 = 3;

/// A request to the plant: a command for the wrapped plant, a step (lockstep: compute the next
/// block), or a lease renewal (a heartbeat of the transport, not passed on).
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("alc::Request")]
pub(super) struct WireCommand {
    pub protocol_version: u32,
    pub op: u32,
    /// Instance id of the plant the request is meant for (from its info).
    pub instance: u64,
    /// Step token (steps only).
    pub token: u64,
    /// Command id (commands only).
    pub id: u64,
    /// Command kind, its [`CommandCode`].
    pub kind: u32,
    /// `Levitate::on` as 0 or 1.
    pub flag: u32,
    /// The kind's floats, [`CommandParams::floats`].
    pub values: [f64; 3],
    pub seed: u64,
    pub error_values: ErrorValues,
}

/// A request as the plant understands it.
// Decoded once per request and consumed at once: boxing the command would only allocate.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Request {
    Command(Command),
    Step { token: u64 },
    Lease,
}

/// Why the plant does not carry out a request.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Refusal {
    /// The console speaks another protocol version.
    Protocol { theirs: u32 },
    /// The request was meant for an earlier instance of this plant.
    WrongInstance,
    /// The request does not decode.
    Malformed(String),
}

impl WireCommand {
    fn blank(op: u32, instance: u64) -> Self {
        WireCommand {
            protocol_version: PROTOCOL_VERSION,
            op,
            instance,
            ..WireCommand::default()
        }
    }

    /// A command for the plant instance `instance`.
    pub fn command(instance: u64, command: Command) -> Self {
        let mut w = Self::blank(OP_COMMAND, instance);
        w.id = command.id;
        let p = command.kind.params();
        w.kind = u32::from(command.kind.code().code());
        w.flag = u32::from(p.on);
        w.values = p.floats;
        w.seed = p.seed;
        w.error_values = p.error_values;
        w
    }

    /// A step request (lockstep: compute and publish the next block, tagged with `token`).
    pub fn step(instance: u64, token: u64) -> Self {
        let mut w = Self::blank(OP_STEP, instance);
        w.token = token;
        w
    }

    /// A lease renewal.
    pub fn lease(instance: u64) -> Self {
        Self::blank(OP_LEASE, instance)
    }

    /// Decodes the request for the plant instance `instance`.
    pub fn decode(&self, instance: u64) -> Result<Request, Refusal> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(Refusal::Protocol {
                theirs: self.protocol_version,
            });
        }
        if self.instance != instance {
            return Err(Refusal::WrongInstance);
        }
        match self.op {
            OP_COMMAND => self.decode_command().map(Request::Command),
            OP_STEP => Ok(Request::Step { token: self.token }),
            OP_LEASE => Ok(Request::Lease),
            op => Err(Refusal::Malformed(format!("unknown request '{op}'"))),
        }
    }

    fn decode_command(&self) -> Result<Command, Refusal> {
        let Some(code) = CommandCode::from_code(self.kind) else {
            return Err(Refusal::Malformed(format!(
                "unknown command kind '{}'",
                self.kind
            )));
        };
        let on = match (code.has_flag(), self.flag) {
            (true, 0) | (false, _) => false,
            (true, 1) => true,
            (true, f) => {
                return Err(Refusal::Malformed(format!(
                    "levitate flag '{f}' is neither 0 nor 1"
                )));
            }
        };
        let params = CommandParams {
            on,
            floats: self.values,
            seed: self.seed,
            error_values: self.error_values,
        };
        Ok(Command {
            id: self.id,
            kind: CommandKind::from_params(code, &params),
        })
    }
}

const ACK_ACCEPTED: u32 = 0;
const ACK_REFUSED: u32 = 1;
const ACK_WRONG_INSTANCE: u32 = 2;

/// The plant's answer to a command request.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("alc::Ack")]
pub(super) struct WireAck {
    pub protocol_version: u32,
    pub status: u32,
    pub command_id: u64,
    pub effective_sample: u64,
    pub reason_len: u32,
    pub reserved: u32,
    pub reason: [u8; REASON_LEN],
}

impl Default for WireAck {
    fn default() -> Self {
        WireAck {
            protocol_version: PROTOCOL_VERSION,
            status: ACK_REFUSED,
            command_id: 0,
            effective_sample: 0,
            reason_len: 0,
            reserved: 0,
            reason: [0; REASON_LEN],
        }
    }
}

/// An answer as the console understands it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Reply {
    Ack(Ack),
    /// The plant is another instance than the one the command was meant for.
    WrongInstance,
}

impl WireAck {
    /// The wire form of `ack`.
    pub fn from_ack(ack: &Ack) -> Self {
        let reason = ack.reason().as_bytes();
        let mut w = WireAck {
            status: if ack.accepted {
                ACK_ACCEPTED
            } else {
                ACK_REFUSED
            },
            command_id: ack.command_id,
            effective_sample: ack.effective_sample,
            reason_len: reason.len() as u32,
            ..WireAck::default()
        };
        w.reason[..reason.len()].copy_from_slice(reason);
        w
    }

    /// The answer to a request the plant refuses before it reaches the wrapped plant.
    pub fn refusal(command_id: u64, effective_sample: u64, refusal: &Refusal) -> Self {
        let reason = match refusal {
            Refusal::Protocol { theirs } => format!(
                "protocol version mismatch: the plant's {PROTOCOL_VERSION}, the console's {theirs}"
            ),
            Refusal::WrongInstance => {
                "the command was meant for an earlier instance of this plant".to_string()
            }
            Refusal::Malformed(reason) => format!("malformed command: {reason}"),
        };
        let mut w = Self::from_ack(&Ack::refused(command_id, effective_sample, &reason));
        if *refusal == Refusal::WrongInstance {
            w.status = ACK_WRONG_INSTANCE;
        }
        w
    }

    /// Decodes the answer.
    pub fn decode(&self) -> Result<Reply, PlantError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(PlantError::ProtocolMismatch {
                ours: PROTOCOL_VERSION,
                theirs: self.protocol_version,
            });
        }
        let len = self.reason_len as usize;
        let reason = self
            .reason
            .get(..len)
            .ok_or_else(|| {
                PlantError::Malformed(format!(
                    "acknowledgement reason length '{len}' exceeds {REASON_LEN}"
                ))
            })
            .and_then(|bytes| {
                std::str::from_utf8(bytes).map_err(|_| {
                    PlantError::Malformed("acknowledgement reason is not UTF-8".to_string())
                })
            })?;
        match self.status {
            ACK_ACCEPTED => Ok(Reply::Ack(Ack::accepted(
                self.command_id,
                self.effective_sample,
            ))),
            ACK_REFUSED => Ok(Reply::Ack(Ack::refused(
                self.command_id,
                self.effective_sample,
                reason,
            ))),
            ACK_WRONG_INSTANCE => Ok(Reply::WrongInstance),
            s => Err(PlantError::Malformed(format!(
                "unknown acknowledgement status '{s}'"
            ))),
        }
    }
}

const PACE_REALTIME: u32 = 0;
const PACE_FACTOR: u32 = 1;
const PACE_LOCKSTEP: u32 = 2;

/// The plant's description, pace and instance.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("alc::PlantInfo")]
pub(super) struct WireInfo {
    pub protocol_version: u32,
    pub kind: u32,
    /// Changes with every start of a plant process.
    pub instance: u64,
    pub sample_rate_hz: f64,
    pub pace_factor: f64,
    pub pace: u32,
    pub accelerometers: u32,
    pub has_truth: u32,
    pub name_len: u32,
    pub limits: PlantLimits,
    pub name: [u8; MAX_NAME_LEN],
}

/// A decoded [`WireInfo`].
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Info {
    pub info: PlantInfo,
    pub pace: Pace,
    pub instance: u64,
}

impl WireInfo {
    /// The wire form; a name longer than [`MAX_NAME_LEN`] bytes is cut at a character boundary.
    pub fn new(info: &PlantInfo, pace: Pace, instance: u64) -> Self {
        let mut end = info.name.len().min(MAX_NAME_LEN);
        while !info.name.is_char_boundary(end) {
            end -= 1;
        }
        let mut name = [0; MAX_NAME_LEN];
        name[..end].copy_from_slice(&info.name.as_bytes()[..end]);
        let (pace, pace_factor) = match pace {
            Pace::Realtime => (PACE_REALTIME, 1.0),
            Pace::Factor(f) => (PACE_FACTOR, f),
            Pace::Lockstep => (PACE_LOCKSTEP, 0.0),
        };
        WireInfo {
            protocol_version: PROTOCOL_VERSION,
            kind: match info.kind {
                PlantKind::Sim => 0,
                PlantKind::Hardware => 1,
                PlantKind::Replay => 2,
            },
            instance,
            sample_rate_hz: info.sample_rate_hz,
            pace_factor,
            pace,
            accelerometers: info.accelerometers as u32,
            has_truth: u32::from(info.has_truth),
            name_len: end as u32,
            limits: info.limits,
            name,
        }
    }

    /// Decodes and checks the description.
    pub fn decode(&self) -> Result<Info, PlantError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(PlantError::ProtocolMismatch {
                ours: PROTOCOL_VERSION,
                theirs: self.protocol_version,
            });
        }
        let malformed = |what: String| Err(PlantError::Malformed(format!("plant info: {what}")));
        let kind = match self.kind {
            0 => PlantKind::Sim,
            1 => PlantKind::Hardware,
            2 => PlantKind::Replay,
            k => return malformed(format!("unknown plant kind '{k}'")),
        };
        let pace = match self.pace {
            PACE_REALTIME => Pace::Realtime,
            PACE_FACTOR if self.pace_factor.is_finite() && self.pace_factor > 0.0 => {
                Pace::Factor(self.pace_factor)
            }
            PACE_LOCKSTEP => Pace::Lockstep,
            p => {
                return malformed(format!(
                    "unknown pace '{p}' (factor '{}')",
                    self.pace_factor
                ));
            }
        };
        let rate = self.sample_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return malformed(format!("sample rate '{rate}' is not a positive number"));
        }
        let has_truth = match self.has_truth {
            0 => false,
            1 => true,
            t => return malformed(format!("truth flag '{t}' is neither 0 nor 1")),
        };
        let Some(name) = self
            .name
            .get(..self.name_len as usize)
            .and_then(|b| std::str::from_utf8(b).ok())
        else {
            return malformed(format!("name of length '{}' is not UTF-8", self.name_len));
        };
        Ok(Info {
            info: PlantInfo {
                name: name.to_string(),
                kind,
                sample_rate_hz: rate,
                accelerometers: self.accelerometers as usize,
                has_truth,
                limits: self.limits,
            },
            pace,
            instance: self.instance,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_kind_round_trips() {
        for (i, kind) in crate::every_command_kind().into_iter().enumerate() {
            let command = Command {
                id: i as u64 + 1,
                kind,
            };
            let w = WireCommand::command(9, command);
            assert_eq!(w.kind, u32::from(kind.code().code()), "{kind:?}");
            assert_eq!(w.decode(9), Ok(Request::Command(command)));
        }
        assert_eq!(
            WireCommand::step(9, 77).decode(9),
            Ok(Request::Step { token: 77 })
        );
        assert_eq!(WireCommand::lease(9).decode(9), Ok(Request::Lease));
    }

    #[test]
    fn a_malformed_request_is_refused() {
        let good = WireCommand::command(
            1,
            Command {
                id: 3,
                kind: CommandKind::Levitate { on: true },
            },
        );
        let mut w = good;
        w.kind = 99;
        assert_eq!(
            w.decode(1),
            Err(Refusal::Malformed("unknown command kind '99'".into()))
        );
        let mut w = good;
        w.flag = 2;
        assert!(matches!(w.decode(1), Err(Refusal::Malformed(m)) if m.contains("'2'")));
        let mut w = good;
        w.op = 0;
        assert!(matches!(w.decode(1), Err(Refusal::Malformed(m)) if m.contains("request '0'")));
        let mut w = good;
        w.protocol_version = PROTOCOL_VERSION + 1;
        assert_eq!(
            w.decode(1),
            Err(Refusal::Protocol {
                theirs: PROTOCOL_VERSION + 1
            })
        );
        assert_eq!(good.decode(2), Err(Refusal::WrongInstance));
    }

    #[test]
    fn refusals_explain_themselves_and_keep_the_id() {
        let w = WireAck::refusal(5, 100, &Refusal::Protocol { theirs: 7 });
        let Ok(Reply::Ack(ack)) = w.decode() else {
            panic!("{w:?}")
        };
        assert_eq!((ack.command_id, ack.accepted), (5, false));
        assert!(
            ack.reason().contains("protocol version mismatch"),
            "{ack:?}"
        );
        let w = WireAck::refusal(
            5,
            100,
            &Refusal::Malformed("unknown command kind '99'".into()),
        );
        let Ok(Reply::Ack(ack)) = w.decode() else {
            panic!("{w:?}")
        };
        assert_eq!(ack.reason(), "malformed command: unknown command kind '99'");
        let w = WireAck::refusal(5, 100, &Refusal::WrongInstance);
        assert_eq!(w.decode().ok(), Some(Reply::WrongInstance));
    }

    #[test]
    fn acks_round_trip_and_bad_ones_are_refused() {
        for ack in [
            Ack::accepted(4, 1200),
            Ack::refused(4, 1200, "amplitude over the rating"),
        ] {
            assert_eq!(WireAck::from_ack(&ack).decode().ok(), Some(Reply::Ack(ack)));
        }
        let mut w = WireAck::from_ack(&Ack::accepted(1, 0));
        w.protocol_version = 0;
        let err = w.decode().unwrap_err().to_string();
        assert!(err.contains("protocol version mismatch"), "{err}");
        let mut w = WireAck::from_ack(&Ack::accepted(1, 0));
        w.status = 9;
        let err = w.decode().unwrap_err().to_string();
        assert!(err.contains("status '9'"), "{err}");
        let mut w = WireAck::from_ack(&Ack::accepted(1, 0));
        w.reason_len = REASON_LEN as u32 + 1;
        let err = w.decode().unwrap_err().to_string();
        assert!(err.contains("length"), "{err}");
        let mut w = WireAck::from_ack(&Ack::accepted(1, 0));
        w.reason_len = 1;
        w.reason[0] = 0xff;
        let err = w.decode().unwrap_err().to_string();
        assert!(err.contains("UTF-8"), "{err}");
    }

    fn info() -> PlantInfo {
        PlantInfo {
            name: "ALC sim".to_string(),
            kind: PlantKind::Sim,
            sample_rate_hz: 10_000.0,
            accelerometers: 2,
            has_truth: true,
            limits: PlantLimits {
                shaker_force_n: 500.0,
                coil_current_a: 10.0,
                nominal_gap_m: 0.5e-3,
                touchdown_gap_m: 0.1e-3,
                accel_range_m_s2: 500.0,
                housing_mass_kg: 20.0,
                freq_min_rad_s: 10.0,
                freq_max_rad_s: 15_707.963_267_948_966,
                static_min_n: 0.0,
                static_max_n: 500.0,
                design_preload_n: 175.0,
            },
        }
    }

    #[test]
    fn the_plant_info_travels() {
        for pace in [Pace::Realtime, Pace::Factor(4.0), Pace::Lockstep] {
            let decoded = WireInfo::new(&info(), pace, 11).decode().unwrap();
            assert_eq!(
                decoded,
                Info {
                    info: info(),
                    pace,
                    instance: 11
                }
            );
        }
        let mut long = info();
        long.name = "é".repeat(MAX_NAME_LEN);
        let name = WireInfo::new(&long, Pace::Realtime, 1)
            .decode()
            .unwrap()
            .info
            .name;
        assert_eq!(name, "é".repeat(MAX_NAME_LEN / 2));
    }

    #[test]
    fn a_bad_plant_info_is_refused() {
        let good = WireInfo::new(&info(), Pace::Realtime, 1);
        let mut w = good;
        w.protocol_version = PROTOCOL_VERSION + 1;
        assert!(matches!(
            w.decode(),
            Err(PlantError::ProtocolMismatch { .. })
        ));
        let mut w = good;
        w.kind = 3;
        let err = w.decode().unwrap_err().to_string();
        assert!(
            err.contains("malformed data") && err.contains("kind '3'"),
            "{err}"
        );
        let mut w = good;
        w.sample_rate_hz = f64::NAN;
        assert!(w.decode().unwrap_err().to_string().contains("sample rate"));
        let mut w = good;
        w.name_len = MAX_NAME_LEN as u32 + 1;
        assert!(w.decode().unwrap_err().to_string().contains("name"));
    }
}
