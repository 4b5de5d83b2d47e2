//! Session recording: every sample block, command and acknowledgement of a session, written so
//! that it outlives the session and is read without this project's code (issue 8).
//!
//! A recording is a directory:
//!
//! ```text
//! DIR/
//!   samples.nc   NetCDF-3 classic, record dimension `block`: one record per block kept at full
//!                rate: the block's header once (first_sample_index, first_time_s, wall_time_s,
//!                flags, block_seq, last_command_id, the shaker settings; doubles), then every
//!                sensor channel as a float32 row along `sample_in_block` (block_len samples)
//!   idle.nc      NetCDF-3 classic, record dimension `block`: one record per idle block, its
//!                header and the mean, minimum and maximum of each channel (float32)
//!   events.nc    NetCDF-3 classic, record dimension `event`: commands, acknowledgements and
//!                stage marks, with kind codes listed in the global attribute `kind_codes`
//!   meta.json    the plant's description, the profiles in effect (their text), the stages
//!   result.json  the run's `RunRecord`, written at the end
//! ```
//!
//! Why NetCDF-3 classic, written by hand: it is self-describing (names, units and attributes
//! travel with the data); Python reads it with `scipy.io.netcdf_file` (scipy from PyPI) or
//! netCDF4/xarray, and MATLAB with its built-in `ncread`/`ncinfo`, so researchers need nothing
//! from this project; the format is small enough to write correctly in a few hundred lines, so
//! the project takes on no C library (HDF5) and no crate; and it is crash-safe by construction:
//! records have a fixed size and are only appended, and the header's `numrecs` is patched in
//! place after each flush: after the first block, at every acknowledged command (a stage
//! boundary of the sequence) and at most every [`FLUSH_INTERVAL_S`] of wall time, so after a
//! SIGKILL the file opens and holds everything up to the last patch. A full disk, a file-size
//! limit (SIGXFSZ must be ignored: [`ignore_file_size_signal`]), the size cap or the free-space
//! margin ([`RecordLimits`]) stops the writing: the recorder pauses and says why, with
//! `numrecs` still counting only complete records.
//!
//! Size (format version 2). The block header is stored once per block, not once per sample,
//! and the sensor channels as float32: its rounding (at most 2^-24 ≈ 6e-8 of a value) is far
//! below the noise of every sensor (e.g. an accelerometer's noise floor against its reading),
//! so a re-analysis reproduces a run's phasors to about 1e-9 relative (measured), and
//! `alc analyze` is tested to 1e-7 (the run's own result is computed from the doubles). A block is
//! 100 samples, so a sample costs 4 bytes per channel plus 1/100 of the 96-byte header: with the
//! simulated rig's 19 channels, 77 bytes: 47 MB per minute at 10 kHz while running. Idle time
//! (both shakers off and no command for [`POST_COMMAND_S`]) is kept at full rate only for the
//! [`PRE_TRIGGER_S`] before a command or a commanded block, and otherwise as per-block
//! summaries in `idle.nc` (the header and mean/min/max of each channel): about 2 MB per minute.
//!
//! What it deliberately is not: a general NetCDF library (see `netcdf`), or a database. The
//! recorder does not read the wall clock: callers pass wall time in, and only the
//! [`RecordingPlant`] adapter, which sits behind the clock-less `Plant` trait, reads it.
//! Integers (sample indices, ids, flags) are stored as doubles because NetCDF-3 classic has no
//! 64-bit integer; they are exact below 2^53.

mod analyze;
mod netcdf;
pub use netcdf::NcError;
mod reader;
mod recorder;
mod replay;
pub mod series;

pub use analyze::{Analysis, RunAnalysis, StageAnalysis, analyze, analyze_recording};
pub use reader::{Event, EventKind, Recording, export_csv};
pub use recorder::{
    DEFAULT_MAX_MB, FLUSH_INTERVAL_S, MIN_FREE_MB, POST_COMMAND_S, PRE_TRIGGER_S, RecordLimits,
    Recorder, RecordingPlant, wall_clock_s,
};
pub use replay::ReplayPlant;

use std::path::PathBuf;

use alc_plant::{
    BLOCK_LEN, CANCELLATION, COIL_CHANNELS, CommandCode, EXCITATION, GAP_CHANNELS,
    REL_DISP_CHANNELS, SampleBlock, StatusFlags,
};

/// `run::run_identification` with the run recorded: the same fresh in-process rig, wrapped in a
/// [`RecordingPlant`]. Returns the record and the recorder; finish it with
/// [`Recorder::finish_run`], and check [`Recorder::paused`] for a warning.
pub fn run_identification_recorded(
    model: &std::sync::Arc<alc_sim::RigModel>,
    spec: &alc_engine::record::RunSpec,
    plan: &alc_engine::run::TestPlan,
    recorder: Recorder,
) -> Result<(alc_engine::record::RunRecord, Recorder), crate::in_process::InProcessError> {
    let t0 = std::time::Instant::now();
    let rig = crate::in_process::new_rig(model)?;
    let mut recorder = recorder;
    recorder.record_window(plan.window);
    let mut plant = RecordingPlant::new(rig, recorder);
    let mut link = alc_engine::link::CommandLink::new();
    alc_engine::run::apply_errors(&mut plant, spec, &mut link)?;
    let record = alc_engine::run::run_on_plant(&mut plant, spec, plan, &mut link, t0)?;
    Ok((record, plant.into_parts().1))
}

/// File names inside a recording directory.
pub const SAMPLES_FILE: &str = "samples.nc";
pub const IDLE_FILE: &str = "idle.nc";
pub const EVENTS_FILE: &str = "events.nc";
pub const META_FILE: &str = "meta.json";
pub const RESULT_FILE: &str = "result.json";
/// Version of the recording layout, in the files' `alc_recording_version` attribute.
/// Version 2: one record per block, sensor channels as float32, idle blocks summarised.
pub const FORMAT_VERSION: i32 = 2;
/// The fixed dimension of a block's samples in `samples.nc`.
pub(crate) const SAMPLE_DIM: &str = "sample_in_block";

/// Ignores SIGXFSZ, so that a write past a file-size limit (`ulimit -f`) fails with EFBIG and
/// pauses the recorder, instead of killing the process. Call it first thing in a binary that
/// records or reads recordings.
pub fn ignore_file_size_signal() {
    // SAFETY: setting a signal's disposition to SIG_IGN installs no handler code; it is sound
    // at any time.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}
/// Width of the `text` field of an event, in bytes (longer texts are cut).
pub const EVENT_TEXT_LEN: u32 = 256;

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot write '{path}'")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot read '{path}'")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("'{path}' is not a readable recording")]
    Netcdf { path: PathBuf, source: NcError },
    #[error("'{path}' is not a readable recording: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("cannot analyze the recording: {0}")]
    Analyze(String),
    #[error(
        "'{path}' holds no stage to analyze (no accepted cancellation command with a whole window)"
    )]
    NoStage { path: PathBuf },
}

/// One column of `samples.nc`: which value of a block it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Channel {
    SampleIndex,
    Time,
    WallTime,
    Accel(usize),
    Gap(usize),
    Coil(usize),
    RelDisp(usize),
    ExcitationForce,
    CancellationForce,
    TruthBearingForce,
    TruthHousingAccel,
    Flags,
    BlockSeq,
    LastCommandId,
    /// Shaker setting k: freq, excitation amplitude, phase, static, cancellation amplitude, phase.
    Setting(usize),
}

const PAIRS: [&str; 4] = ["a", "b", "c", "d"];
const SETTINGS: [(&str, &str, &str); 6] = [
    ("freq_rad_s", "rad s-1", "test frequency in effect"),
    (
        "excitation_amplitude_n",
        "N",
        "excitation amplitude in effect",
    ),
    (
        "excitation_phase_deg",
        "degree",
        "excitation phase of cos(w t) in effect",
    ),
    ("static_n", "N", "static preload in effect"),
    (
        "cancellation_amplitude_n",
        "N",
        "cancellation amplitude in effect",
    ),
    (
        "cancellation_phase_deg",
        "degree",
        "cancellation phase of cos(w t) in effect",
    ),
];

impl Channel {
    /// Whether the value is one per block (a header field), not one per sample.
    pub(crate) fn per_block(self) -> bool {
        matches!(
            self,
            Channel::SampleIndex
                | Channel::Time
                | Channel::WallTime
                | Channel::Flags
                | Channel::BlockSeq
                | Channel::LastCommandId
                | Channel::Setting(_)
        )
    }

    /// The NetCDF variable name: the CSV name, but the per-block sample index and time say
    /// they are the block's first sample's.
    pub(crate) fn nc_name(self) -> String {
        match self {
            Channel::SampleIndex => "first_sample_index".into(),
            Channel::Time => "first_time_s".into(),
            other => other.name(),
        }
    }

    /// Every column (of the CSV export), in order, for a plant with `accelerometers` accelerometers.
    pub(crate) fn all(accelerometers: usize) -> Vec<Channel> {
        let mut out = vec![Channel::SampleIndex, Channel::Time, Channel::WallTime];
        out.extend((0..accelerometers).map(Channel::Accel));
        out.extend((0..GAP_CHANNELS).map(Channel::Gap));
        out.extend((0..COIL_CHANNELS).map(Channel::Coil));
        out.extend((0..REL_DISP_CHANNELS).map(Channel::RelDisp));
        out.extend([
            Channel::ExcitationForce,
            Channel::CancellationForce,
            Channel::TruthBearingForce,
            Channel::TruthHousingAccel,
            Channel::Flags,
            Channel::BlockSeq,
            Channel::LastCommandId,
        ]);
        out.extend((0..SETTINGS.len()).map(Channel::Setting));
        out
    }

    /// The variable name (with its SI unit suffix; also the CSV header).
    pub(crate) fn name(self) -> String {
        match self {
            Channel::SampleIndex => "sample_index".into(),
            Channel::Time => "time_s".into(),
            Channel::WallTime => "wall_time_s".into(),
            Channel::Accel(k) => format!("accel_{k}_m_s2"),
            Channel::Gap(k) => format!("gap_{}_m", PAIRS[k % 4]),
            Channel::Coil(k) => format!(
                "coil_{}_{}_a",
                PAIRS[(k / 2) % 4],
                if k % 2 == 0 { "top" } else { "bottom" }
            ),
            Channel::RelDisp(k) => format!("rel_disp_{}_m", k + 1),
            Channel::ExcitationForce => "excitation_force_n".into(),
            Channel::CancellationForce => "cancellation_force_n".into(),
            Channel::TruthBearingForce => "truth_bearing_force_n".into(),
            Channel::TruthHousingAccel => "truth_housing_accel_m_s2".into(),
            Channel::Flags => "flags".into(),
            Channel::BlockSeq => "block_seq".into(),
            Channel::LastCommandId => "last_command_id".into(),
            Channel::Setting(k) => SETTINGS[k % 6].0.into(),
        }
    }

    /// The UDUNITS string of the `units` attribute.
    pub(crate) fn units(self) -> &'static str {
        match self {
            Channel::SampleIndex | Channel::Flags | Channel::BlockSeq | Channel::LastCommandId => {
                "1"
            }
            Channel::Time => "s",
            Channel::WallTime => "s since 1970-01-01 00:00:00 UTC",
            Channel::Accel(_) | Channel::TruthHousingAccel => "m s-2",
            Channel::Gap(_) | Channel::RelDisp(_) => "m",
            Channel::Coil(_) => "A",
            Channel::ExcitationForce | Channel::CancellationForce | Channel::TruthBearingForce => {
                "N"
            }
            Channel::Setting(k) => SETTINGS[k % 6].1,
        }
    }

    /// The `long_name` attribute.
    pub(crate) fn long_name(self) -> String {
        match self {
            Channel::SampleIndex => {
                "index of the block's first sample since the plant's sample 0".into()
            }
            Channel::Time => "time of the block's first sample since the plant's sample 0".into(),
            Channel::WallTime => "wall-clock time at which the sample's block was received".into(),
            Channel::Accel(k) => format!("accelerometer {k}, +z up"),
            Channel::Gap(k) => format!("lower air gap at pair {}", PAIRS[k % 4].to_uppercase()),
            Channel::Coil(k) => format!(
                "coil current, pair {} {} coil",
                PAIRS[(k / 2) % 4].to_uppercase(),
                if k % 2 == 0 { "top" } else { "bottom" }
            ),
            Channel::RelDisp(k) => format!(
                "relative displacement X{}, positive when the rotor-housing gap grows",
                k + 1
            ),
            Channel::ExcitationForce => {
                "excitation shaker force, positive pushes the rotor down".into()
            }
            Channel::CancellationForce => {
                "cancellation shaker force, positive pushes the housing up".into()
            }
            Channel::TruthBearingForce => {
                "truth: z force of the bearing on the housing, +z up (NaN without truth)".into()
            }
            Channel::TruthHousingAccel => {
                "truth: z acceleration of the housing's centre of gravity (NaN without truth)"
                    .into()
            }
            Channel::Flags => {
                "status bits of the sample's block, see the attribute flag_bits".into()
            }
            Channel::BlockSeq => "sequence number of the sample's block".into(),
            Channel::LastCommandId => "id of the last command in effect in the block".into(),
            Channel::Setting(k) => SETTINGS[k % 6].2.into(),
        }
    }

    /// The value of this column at sample `i` of `block`, received at `wall_time_s`.
    pub(crate) fn get(self, b: &SampleBlock, i: usize, wall_time_s: f64) -> f64 {
        let s = &b.header.settings;
        match self {
            Channel::SampleIndex => (b.header.first_sample + i as u64) as f64,
            Channel::Time => b.time_s(i),
            Channel::WallTime => wall_time_s,
            Channel::Accel(k) => b.accel_m_s2[k][i],
            Channel::Gap(k) => b.gap_m[k][i],
            Channel::Coil(k) => b.coil_current_a[k][i],
            Channel::RelDisp(k) => b.rel_disp_m[k][i],
            Channel::ExcitationForce => b.shaker_force_n[EXCITATION][i],
            Channel::CancellationForce => b.shaker_force_n[CANCELLATION][i],
            Channel::TruthBearingForce => b.truth_bearing_force_n[i],
            Channel::TruthHousingAccel => b.truth_housing_accel_m_s2[i],
            Channel::Flags => f64::from(b.header.flags.0),
            Channel::BlockSeq => b.header.seq as f64,
            Channel::LastCommandId => b.header.last_command_id as f64,
            Channel::Setting(k) => [
                s.freq_rad_s,
                s.excitation_amplitude_n,
                s.excitation_phase_deg,
                s.static_n,
                s.cancellation_amplitude_n,
                s.cancellation_phase_deg,
            ][k % 6],
        }
    }

    /// Puts the value of this column at sample `i` back into `block` (the inverse of `get`; the
    /// header columns are taken from the block's first sample).
    pub(crate) fn set(self, b: &mut SampleBlock, i: usize, v: f64) {
        let s = &mut b.header.settings;
        match self {
            Channel::SampleIndex => {
                if i == 0 {
                    b.header.first_sample = v as u64;
                }
            }
            Channel::Time | Channel::WallTime => {}
            Channel::Accel(k) => b.accel_m_s2[k][i] = v,
            Channel::Gap(k) => b.gap_m[k][i] = v,
            Channel::Coil(k) => b.coil_current_a[k][i] = v,
            Channel::RelDisp(k) => b.rel_disp_m[k][i] = v,
            Channel::ExcitationForce => b.shaker_force_n[EXCITATION][i] = v,
            Channel::CancellationForce => b.shaker_force_n[CANCELLATION][i] = v,
            Channel::TruthBearingForce => b.truth_bearing_force_n[i] = v,
            Channel::TruthHousingAccel => b.truth_housing_accel_m_s2[i] = v,
            _ if i != 0 => {}
            Channel::Flags => b.header.flags = StatusFlags(v as u32),
            Channel::BlockSeq => b.header.seq = v as u64,
            Channel::LastCommandId => b.header.last_command_id = v as u64,
            Channel::Setting(k) => match k {
                0 => s.freq_rad_s = v,
                1 => s.excitation_amplitude_n = v,
                2 => s.excitation_phase_deg = v,
                3 => s.static_n = v,
                4 => s.cancellation_amplitude_n = v,
                _ => s.cancellation_phase_deg = v,
            },
        }
    }
}

/// The flag bits, for the `flag_bits` attribute.
pub(crate) fn flag_bits_text() -> String {
    let mut parts = Vec::new();
    for bit in 0..u32::BITS {
        let names = StatusFlags(1 << bit).names();
        if let Some(n) = names.first() {
            parts.push(format!("{}={n}", 1u32 << bit));
        }
    }
    parts.join(" ")
}

/// Kind code of an acknowledgement in `events.nc`.
pub(crate) const ACK_CODE: u32 = 20;
/// Kind code of a stage mark in `events.nc`.
pub(crate) const STAGE_CODE: u32 = 30;

/// Kind codes of `events.nc`, as the attribute `kind_codes` lists them: the seam's command codes
/// (`alc_plant::CommandCode`, with their names), then the acknowledgement and the stage mark.
pub(crate) fn kind_codes() -> Vec<(u32, &'static str)> {
    CommandCode::ALL
        .iter()
        .map(|c| (u32::from(c.code()), c.name()))
        .chain([(ACK_CODE, "ack"), (STAGE_CODE, "stage")])
        .collect()
}

/// The code of an event kind's name.
pub(crate) fn kind_name(code: u32) -> &'static str {
    match code {
        ACK_CODE => "ack",
        STAGE_CODE => "stage",
        _ => CommandCode::from_code(code).map_or("unknown", CommandCode::name),
    }
}

/// Samples per block, as f64 arithmetic needs it.
pub(crate) const BLOCK: usize = BLOCK_LEN;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_name_is_unique_and_carries_a_unit() {
        let all = Channel::all(4);
        let names: std::collections::BTreeSet<String> = all.iter().map(|c| c.name()).collect();
        assert_eq!(names.len(), all.len());
        assert!(names.contains("coil_b_bottom_a"));
        assert!(names.contains("rel_disp_2_m"));
        assert!(flag_bits_text().contains("1=levitating"));
    }
}
