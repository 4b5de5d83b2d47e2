//! What the plant thread reports to the screen: a [`BlockSummary`] per block and an
//! [`EngineView`] whenever the engine changes (with its [`ForceView`] and [`InfluenceView`]).
//!
//! Plain data: `engine` fills these on the plant thread, `app` keeps the latest, `view` shows
//! them. No I/O, no clock.

use alc_plant::{ShakerSettings, StatusFlags};

use alc_engine::record::Uncertainty;
use alc_engine::sequence::{Mode, Stage, TestPoint};

/// What the plant thread reports of one block: everything the screen and the alarms need, and
/// nothing more (a block is 17 kB; a summary is about 1 kB).
#[derive(Debug, Clone, PartialEq)]
pub struct BlockSummary {
    /// When the block arrived, in milliseconds since the console started (stamped by the shell).
    pub arrived_ms: u64,
    pub seq: u64,
    pub first_sample: u64,
    pub sample_rate_hz: f64,
    pub flags: StatusFlags,
    pub settings: ShakerSettings,
    /// Mean gap of pairs A–D over the block, in metres.
    pub gap_m: [f64; 4],
    /// Smallest gap of each pair over the block, in metres.
    pub gap_min_m: [f64; 4],
    /// Mean coil currents over the block, in amperes (A-top, A-bottom, B-top, …).
    pub coil_a: [f64; 8],
    /// Largest |current| of each coil over the block, in amperes.
    pub coil_peak_a: [f64; 8],
    /// The first accelerometer's samples of the block, in m/s².
    pub accel_m_s2: Vec<f64>,
    /// Largest |acceleration| over the block and the accelerometers present, in m/s².
    pub accel_peak_m_s2: f64,
    /// Largest |force| of either shaker over the block, in newtons.
    pub shaker_peak_n: f64,
    /// Synchronous amplitude of the first accelerometer at the test frequency, when a window
    /// of whole periods closed with this block, in m/s².
    pub sync_accel_m_s2: Option<f64>,
    /// Whether this console holds the control lease.
    pub lease: bool,
    /// Summaries the plant thread could not hand over since the last one (channel full).
    pub dropped: u64,
}

/// The influence matrix T̂ as the screen shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct InfluenceView {
    /// Rows of the 2n×2m real representation.
    pub rows: Vec<Vec<f64>>,
    /// Ratio of the largest to the smallest singular value.
    pub condition: f64,
    /// Magnitude of the complex gain of the first shaker on the first sensor, in m/s² per N.
    pub gain_abs: f64,
    /// Phase of that gain, in degrees.
    pub gain_deg: f64,
}

/// The force the engine has identified so far (from the last measured stage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceView {
    /// Amplitude of the identified bearing force, in newtons.
    pub identified_n: f64,
    pub identified_deg: f64,
    /// The true force (plants with truth), amplitude in newtons and phase in degrees.
    pub truth: Option<(f64, f64)>,
    /// Amplitude error in percent and phase error in degrees.
    pub error: Option<(f64, f64)>,
    /// Residual acceleration |x| at that stage, in m/s².
    pub residual_m_s2: f64,
    /// The residual as a force `m_h·|a|`, as a fraction of the identified force.
    pub residual_fraction: f64,
    /// 95 % half-widths of amplitude, phase, stiffness and damping at that stage (the same
    /// `alc_engine::uncertainty` as `alc run`'s), `None` where they could not be formed.
    pub uncertainty: Uncertainty,
}

/// What the engine (the sequence in the plant thread) looks like now.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineView {
    pub stage: Stage,
    pub holding: bool,
    pub mode: Mode,
    pub point: TestPoint,
    /// |x| of every measured stage, with its label.
    pub convergence: Vec<(String, f64)>,
    pub influence: Option<InfluenceView>,
    pub force: Option<ForceView>,
    /// Result class and reason once the run has finished.
    pub result: Option<(String, Option<String>)>,
    /// Whole windows measured in the current stage, and the most it may take to settle.
    pub windows: (u32, u32),
}

impl EngineView {
    /// The view of a fresh sequence.
    pub fn idle(point: TestPoint, mode: Mode) -> Self {
        EngineView {
            stage: Stage::Idle,
            holding: false,
            mode,
            point,
            convergence: Vec::new(),
            influence: None,
            force: None,
            result: None,
            windows: (0, 0),
        }
    }

    /// Whether a run is going on (not idle, not finished).
    pub fn running(&self) -> bool {
        !matches!(self.stage, Stage::Idle | Stage::Report | Stage::Aborted)
    }
}
