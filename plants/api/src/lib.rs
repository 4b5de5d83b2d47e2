//! `alc-plant`: the one seam between the ALC test engine and the plants it drives.
//!
//! A plant is a sampled rig. It takes [`Command`]s, answers each with an [`Ack`], and yields
//! [`SampleBlock`]s of [`BLOCK_LEN`] samples (10 ms at 10 kHz). The same types serve the in-process
//! simulation used by campaigns and, in a later layer, the shared-memory transport used by the
//! console, so every wire type is `#[repr(C)]`, `Copy` and fixed-size.
//!
//! The seam owns the protocol's facts, written once: the command codes and parameters
//! ([`CommandCode`], [`CommandParams`]), how fast a served plant runs ([`Pace`]), the phase clock
//! ([`PhaseClock`]) and the plant's limits with the one check of a test point against them
//! ([`PlantLimits::check_test_point`]).
//!
//! This crate deliberately knows nothing about physics, profiles or terminals (DESIGN §4).
//!
//! Phase convention: every phase is the phase of `cos(ω t)`, with `t = 0` at the plant's sample 0;
//! the angle at sample `n` is [`angle_rad`], which the plant and the measurement share.
//! Sign convention: global frame, z up; the cancellation shaker pushes the housing up and the
//! excitation shaker pushes the rotor down (DESIGN §3).

use std::fmt;
use std::time::Duration;

mod command;
#[cfg(feature = "ipc")]
pub mod ipc;
mod limits;
pub mod pace;
mod phase;

pub use command::{CommandCode, CommandParams, MAX_FLOAT_PARAMS, every_command_kind};
pub use limits::{LimitError, PlantLimits};
pub use pace::Pace;
pub use phase::{PhaseClock, angle_rad};

/// Samples per block.
pub const BLOCK_LEN: usize = 100;
/// Version of the block, command and plant-description layout; a peer with another version is
/// refused. Version 2: the plant's limits carry its frequency and static preload ranges and its
/// design preload. Version 3: the error values carry the load cells, the amplifier bandwidth
/// error, the actuators' z offsets and the gap-sensor tilt model.
pub const PROTOCOL_VERSION: u32 = 3;
/// Accelerometer channels in a block (unused ones are NaN).
pub const MAX_ACCELEROMETERS: usize = 4;
/// Gap sensor channels (pairs A–D).
pub const GAP_CHANNELS: usize = 4;
/// Coil current channels: top and bottom coil of pairs A–D, in the order A-top, A-bottom, B-top, …
pub const COIL_CHANNELS: usize = 8;
/// Relative displacement sensors (X1, X2).
pub const REL_DISP_CHANNELS: usize = 2;
/// Shaker force channels: 0 = excitation (on the rotor), 1 = cancellation (on the housing).
pub const SHAKER_CHANNELS: usize = 2;
/// Index of the excitation shaker in [`SampleBlock::shaker_force_n`].
pub const EXCITATION: usize = 0;
/// Index of the cancellation shaker in [`SampleBlock::shaker_force_n`].
pub const CANCELLATION: usize = 1;

/// Status bits of a block; each is the OR over the block's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(transparent)]
pub struct StatusFlags(pub u32);

impl StatusFlags {
    /// The levitation controllers are on.
    pub const LEVITATING: u32 = 1 << 0;
    /// The housing touches a touchdown bar.
    pub const TOUCHDOWN: u32 = 1 << 1;
    /// A coil current reached its amplifier's current limit (or the magnet saturated).
    pub const CURRENT_SATURATED: u32 = 1 << 2;
    /// An accelerometer reading was clipped at its range.
    pub const ACCEL_CLIPPED: u32 = 1 << 3;
    /// A magnet force lookup fell outside its table and was clamped.
    pub const TABLE_CLAMPED: u32 = 1 << 4;
    /// The command watchdog ramped the shakers down.
    pub const WATCHDOG_TRIPPED: u32 = 1 << 5;
    /// The truth channels carry real values (a simulation).
    pub const TRUTH_VALID: u32 = 1 << 6;
    /// A shaker command was limited to the shaker's force rating.
    pub const SHAKER_LIMITED: u32 = 1 << 7;
    /// One or more blocks before this one were lost in transport.
    pub const GAP_BEFORE: u32 = 1 << 8;
    /// A coil amplifier limited the rate of change of its current (slew); the current itself
    /// stayed within its limit.
    pub const AMPLIFIER_SLEW_LIMITED: u32 = 1 << 9;
    /// A hardware plant: the controller was silent (no valid frame of its session) for the
    /// bridge's liveness timeout before this block, or stalled and was resynchronized.
    pub const CONTROLLER_SILENT: u32 = 1 << 10;
    /// A hardware plant: the controller restarted before this block (a new session); what was
    /// identified before is stale.
    pub const CONTROLLER_RESTARTED: u32 = 1 << 11;

    /// Whether every bit of `bit` is set.
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit == bit
    }

    /// Sets `bit`.
    pub fn set(&mut self, bit: u32) {
        self.0 |= bit;
    }

    /// Names of the set bits, for logs and reports.
    pub fn names(self) -> Vec<&'static str> {
        const NAMES: [(u32, &str); 12] = [
            (StatusFlags::LEVITATING, "levitating"),
            (StatusFlags::TOUCHDOWN, "touchdown"),
            (StatusFlags::CURRENT_SATURATED, "current-saturated"),
            (StatusFlags::ACCEL_CLIPPED, "accel-clipped"),
            (StatusFlags::TABLE_CLAMPED, "table-clamped"),
            (StatusFlags::WATCHDOG_TRIPPED, "watchdog-tripped"),
            (StatusFlags::TRUTH_VALID, "truth-valid"),
            (StatusFlags::SHAKER_LIMITED, "shaker-limited"),
            (StatusFlags::GAP_BEFORE, "gap-before"),
            (
                StatusFlags::AMPLIFIER_SLEW_LIMITED,
                "amplifier-slew-limited",
            ),
            (StatusFlags::CONTROLLER_SILENT, "controller-silent"),
            (StatusFlags::CONTROLLER_RESTARTED, "controller-restarted"),
        ];
        NAMES
            .iter()
            .filter(|(bit, _)| self.has(*bit))
            .map(|(_, name)| *name)
            .collect()
    }
}

/// The shaker settings in effect (after ramping has finished, the commanded targets).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct ShakerSettings {
    /// Test frequency, in rad/s (0 when none is set).
    pub freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    pub excitation_amplitude_n: f64,
    /// Excitation phase of `cos(ω t)`, in degrees.
    pub excitation_phase_deg: f64,
    /// Static preload from the excitation shaker, in newtons (pushing the rotor down).
    pub static_n: f64,
    /// Cancellation amplitude, in newtons.
    pub cancellation_amplitude_n: f64,
    /// Cancellation phase of `cos(ω t)`, in degrees.
    pub cancellation_phase_deg: f64,
}

/// Header of a [`SampleBlock`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct BlockHeader {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Status bits, see [`StatusFlags`].
    pub flags: StatusFlags,
    /// Block sequence number since the plant started.
    pub seq: u64,
    /// Index of the block's first sample since the plant started.
    pub first_sample: u64,
    /// Sample rate, in hertz.
    pub sample_rate_hz: f64,
    /// Id of the last command that has taken effect (0 before any).
    pub last_command_id: u64,
    /// Shaker settings in effect.
    pub settings: ShakerSettings,
}

/// One block of samples. Channels a plant does not have are NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct SampleBlock {
    pub header: BlockHeader,
    /// Accelerometer readings, in m/s², +z up.
    pub accel_m_s2: [[f64; BLOCK_LEN]; MAX_ACCELEROMETERS],
    /// Gap sensor readings (lower air gap at each pair's sensor), in metres.
    pub gap_m: [[f64; BLOCK_LEN]; GAP_CHANNELS],
    /// Coil currents, in amperes, see [`COIL_CHANNELS`] for the order.
    pub coil_current_a: [[f64; BLOCK_LEN]; COIL_CHANNELS],
    /// Relative displacement readings (probe on the housing to target on the rotor), in metres,
    /// positive when the gap between rotor and housing grows.
    pub rel_disp_m: [[f64; BLOCK_LEN]; REL_DISP_CHANNELS],
    /// Force each shaker applies as its current sensor reports it, in newtons: excitation
    /// (positive pushes the rotor down) and cancellation (positive pushes the housing up).
    pub shaker_force_n: [[f64; BLOCK_LEN]; SHAKER_CHANNELS],
    /// Truth: the z force the bearing exerts on the housing, in newtons, +z up.
    pub truth_bearing_force_n: [f64; BLOCK_LEN],
    /// Truth: the z acceleration of the housing's centre of gravity, in m/s² (the simulated rig
    /// passes it through its accelerometers' anti-alias filter, as an ideal accelerometer reads).
    pub truth_housing_accel_m_s2: [f64; BLOCK_LEN],
}

impl SampleBlock {
    /// A block with every channel NaN and a zeroed header.
    pub fn empty() -> Self {
        const NAN: [f64; BLOCK_LEN] = [f64::NAN; BLOCK_LEN];
        SampleBlock {
            header: BlockHeader {
                protocol_version: PROTOCOL_VERSION,
                ..BlockHeader::default()
            },
            accel_m_s2: [NAN; MAX_ACCELEROMETERS],
            gap_m: [NAN; GAP_CHANNELS],
            coil_current_a: [NAN; COIL_CHANNELS],
            rel_disp_m: [NAN; REL_DISP_CHANNELS],
            shaker_force_n: [NAN; SHAKER_CHANNELS],
            truth_bearing_force_n: NAN,
            truth_housing_accel_m_s2: NAN,
        }
    }

    /// Time of sample `i` of this block, in seconds since the plant's sample 0.
    pub fn time_s(&self, i: usize) -> f64 {
        (self.header.first_sample + i as u64) as f64 / self.header.sample_rate_hz
    }

    /// Checks what a receiver must check before trusting a block.
    pub fn validate(&self) -> Result<(), PlantError> {
        if self.header.protocol_version != PROTOCOL_VERSION {
            return Err(PlantError::ProtocolMismatch {
                ours: PROTOCOL_VERSION,
                theirs: self.header.protocol_version,
            });
        }
        let rate = self.header.sample_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(PlantError::Malformed(format!(
                "sample rate '{rate}' is not a positive number"
            )));
        }
        Ok(())
    }
}

/// Values of every error source of the simulated rig's sensors and actuators (thesis Table 2).
///
/// All fields are deviations from ideal; `ErrorValues::default()` is the ideal rig.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct ErrorValues {
    /// Gap sensor gain error, as a factor minus one, per pair A–D.
    pub gap_gain: [f64; 4],
    /// Gap sensor offset, in metres, per pair.
    pub gap_offset_m: [f64; 4],
    /// Gap sensor axis tilt about x, in radians, per pair.
    pub gap_tilt_alpha_rad: [f64; 4],
    /// Gap sensor axis tilt about y, in radians, per pair.
    pub gap_tilt_beta_rad: [f64; 4],
    /// Gap sensor noise, RMS, in metres (0 = none).
    pub gap_noise_rms_m: f64,
    /// Actuator location offset in x, in metres, per pair.
    pub actuator_offset_x_m: [f64; 4],
    /// Actuator location offset in y, in metres, per pair.
    pub actuator_offset_y_m: [f64; 4],
    /// Accelerometer gain error, as a factor minus one.
    pub accel_gain: f64,
    /// Accelerometer phase lag at the test frequency, in degrees (modelled as a time delay).
    pub accel_phase_lag_deg: f64,
    /// Accelerometer white noise, RMS at the sample rate, in m/s².
    pub accel_noise_rms_m_s2: f64,
    /// Accelerometer transverse sensitivity to x acceleration, as a fraction.
    pub accel_crosstalk_x: f64,
    /// Accelerometer transverse sensitivity to y acceleration, as a fraction.
    pub accel_crosstalk_y: f64,
    /// Accelerometer axis tilt about x, in radians.
    pub accel_tilt_alpha_rad: f64,
    /// Accelerometer axis tilt about y, in radians.
    pub accel_tilt_beta_rad: f64,
    /// Relative displacement sensor gain error, as a factor minus one, per sensor.
    pub rel_disp_gain: [f64; 2],
    /// Relative displacement sensor noise, RMS, in metres.
    pub rel_disp_noise_rms_m: f64,
    /// Shaker force-constant error (the applied force over the commanded force, minus one):
    /// excitation, cancellation. The force channels report the applied force, through the
    /// load cells below.
    pub shaker_force_gain: [f64; 2],
    /// Load-cell gain error on the reported shaker forces (the reported over the applied force,
    /// minus one): excitation, cancellation.
    pub load_cell_gain: [f64; 2],
    /// Load-cell phase lag of the reported shaker forces behind the applied ones at the test
    /// frequency, in degrees (negative: a lead): excitation, cancellation.
    pub load_cell_phase_lag_deg: [f64; 2],
    /// Relative error of the magnet amplifiers' first-order bandwidth (the actual over the
    /// rig profile's `magnets.amplifier_bandwidth_rad_s`, minus one), common to the four pairs.
    pub amplifier_bandwidth_error: f64,
    /// Actuator pole-face offset in z, in metres, per pair: both pole faces of the pair sit
    /// this much higher than nominal relative to the gap sensors.
    pub actuator_offset_z_m: [f64; 4],
    /// Gap-sensor tilt model: 0 = tilt as a gain (`gap / cos tilt`), 1 = geometric (the
    /// tilted axis meets the housing's flange plane, which rotates with the housing).
    pub gap_tilt_geometric: f64,
    /// Seed of the noise generators.
    pub noise_seed: u64,
}

/// What a command asks of the plant.
// A fixed-size `repr(C)` wire type crosses shared memory as it is, so the large variant cannot
// be boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub enum CommandKind {
    /// Turn levitation on (lift off the touchdown bars and hold the nominal gap) or off.
    Levitate { on: bool },
    /// Set the test frequency, in rad/s. Shaker amplitudes keep their values.
    SetFrequency { freq_rad_s: f64 },
    /// Set the excitation shaker: amplitude and phase of `cos(ω t)`, and the static preload.
    Excitation {
        amplitude_n: f64,
        phase_deg: f64,
        static_n: f64,
    },
    /// Set the cancellation shaker: amplitude and phase of `cos(ω t)`.
    Cancellation { amplitude_n: f64, phase_deg: f64 },
    /// Ramp both shakers to zero (dynamic and static); levitation continues.
    AllStop,
    /// Keep the control lease alive.
    Heartbeat,
    /// Simulation only: draw an error realization from the plant's error model with this seed.
    /// A new realization is a different rig: the plant restarts at sample 0 from its static
    /// equilibrium.
    ErrorSeed { seed: u64 },
    /// Simulation only: use these error values (restarting as for `ErrorSeed`).
    ErrorValues { values: ErrorValues },
    /// Simulation only: restart from the static equilibrium at sample 0, keeping the error values.
    Reset,
}

/// A command with its id (ids are chosen by the client and should increase).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Command {
    pub id: u64,
    pub kind: CommandKind,
}

/// Maximum length of an acknowledgement's reason, in bytes.
pub const REASON_LEN: usize = 160;

/// The plant's answer to a command.
#[derive(Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Ack {
    /// Id of the command answered.
    pub command_id: u64,
    /// Whether the command was accepted.
    pub accepted: bool,
    /// Index of the sample at which the command took effect (the next sample to be computed).
    pub effective_sample: u64,
    reason_len: u32,
    reason: [u8; REASON_LEN],
}

impl Ack {
    /// An acceptance of command `command_id`, effective at `effective_sample`.
    pub fn accepted(command_id: u64, effective_sample: u64) -> Self {
        Ack {
            command_id,
            accepted: true,
            effective_sample,
            reason_len: 0,
            reason: [0; REASON_LEN],
        }
    }

    /// A refusal of command `command_id` with a reason (cut at a character boundary to fit).
    pub fn refused(command_id: u64, effective_sample: u64, reason: &str) -> Self {
        let mut end = reason.len().min(REASON_LEN);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        let mut buf = [0u8; REASON_LEN];
        buf[..end].copy_from_slice(&reason.as_bytes()[..end]);
        Ack {
            command_id,
            accepted: false,
            effective_sample,
            reason_len: end as u32,
            reason: buf,
        }
    }

    /// The reason for a refusal ("" when accepted or when the bytes are not UTF-8).
    pub fn reason(&self) -> &str {
        let len = (self.reason_len as usize).min(REASON_LEN);
        std::str::from_utf8(&self.reason[..len]).unwrap_or("")
    }
}

impl fmt::Debug for Ack {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Ack")
            .field("command_id", &self.command_id)
            .field("accepted", &self.accepted)
            .field("effective_sample", &self.effective_sample)
            .field("reason", &self.reason())
            .finish()
    }
}

/// What kind of rig a plant is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(C)]
pub enum PlantKind {
    Sim,
    Hardware,
    Replay,
}

impl fmt::Display for PlantKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PlantKind::Sim => "sim",
            PlantKind::Hardware => "hardware",
            PlantKind::Replay => "replay",
        })
    }
}

/// What a plant says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantInfo {
    pub name: String,
    pub kind: PlantKind,
    /// Sample rate, in hertz (the one place it is stated; every block repeats it).
    pub sample_rate_hz: f64,
    /// Accelerometers present (their channels come first).
    pub accelerometers: usize,
    /// Whether the truth channels carry values.
    pub has_truth: bool,
    pub limits: PlantLimits,
}

/// Errors of the plant seam.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error("plant lost: {0}")]
    Lost(String),
    #[error("no block within {0:?}")]
    Timeout(Duration),
    #[error("protocol version mismatch: ours {ours}, the plant's {theirs}")]
    ProtocolMismatch { ours: u32, theirs: u32 },
    #[error("malformed data from the plant: {0}")]
    Malformed(String),
    #[error("{0}")]
    Other(String),
}

/// A sampled rig: describe, command, next block (DESIGN §4).
pub trait Plant {
    /// What the plant is.
    fn describe(&self) -> &PlantInfo;

    /// Sends a command and returns the plant's answer. A command takes effect at the next sample
    /// the plant computes, which the acknowledgement reports.
    fn command(&mut self, command: Command) -> Result<Ack, PlantError>;

    /// Fills `out` with the next block, waiting at most `timeout` for it.
    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError>;
}

/// An error and its sources, `outer: inner: …`, each once: what `{:#}` prints for `anyhow`, for
/// the places that must turn an error into text (a log line, a CSV cell, a plant error) without
/// losing its causes.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        next = cause.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusal_reason_is_cut_at_a_char_boundary() {
        let long = "é".repeat(REASON_LEN);
        let ack = Ack::refused(3, 7, &long);
        assert!(!ack.accepted);
        assert!(ack.reason().len() <= REASON_LEN);
        assert!(ack.reason().chars().all(|c| c == 'é'));
        assert_eq!(
            Ack::refused(1, 0, "not the commander").reason(),
            "not the commander"
        );
    }

    #[test]
    fn a_block_of_another_protocol_version_is_refused() {
        let mut block = SampleBlock::empty();
        block.header.sample_rate_hz = 10_000.0;
        assert!(block.validate().is_ok());
        block.header.protocol_version = PROTOCOL_VERSION + 1;
        let err = block.validate().unwrap_err().to_string();
        assert!(err.contains("protocol version mismatch"), "{err}");
    }

    #[test]
    fn flag_names_follow_the_bits() {
        let mut flags = StatusFlags::default();
        flags.set(StatusFlags::LEVITATING);
        flags.set(StatusFlags::TOUCHDOWN);
        assert_eq!(flags.names(), vec!["levitating", "touchdown"]);
    }
}
