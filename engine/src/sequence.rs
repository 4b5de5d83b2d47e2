//! The test sequence: a pure state machine fed with sample blocks and operator actions, returning
//! commands (thesis §4.5.2 and §5.1.3; DESIGN §5).
//!
//! ```text
//! Idle ─start─▶ Settle ─▶ Uncontrolled ─▶ Identify 1..2m ─▶ Adapt 1..k ─▶ Report
//!   ▲                 (manual mode: each arrow waits for `Next`)          │
//!   └──── set test point ◀── Report / Aborted ◀── abort (all-stop) ◀──────┘
//! ```
//!
//! (Identify 1..m with [`Identification::Complex`](crate::adaptive::Identification::Complex).)
//!
//! On a plant that is landed at the start, `Settle` begins with its lift-off part: levitate,
//! wait until the housing floats, then excite.
//!
//! A procedure may stage the excitation ([`Staging`], issue 16 item 5): `Settle` first runs at a
//! small probe fraction of the test point's excitation and measures the housing's motion at ω;
//! the uncontrolled and identification stages are measured at the largest fraction that keeps it
//! within the procedure's travel, and every adaptive iteration runs at the full excitation, its
//! cancellation scaled up with it (see [`Staging`]).
//!
//! Every stage ends with a measurement: consecutive windows of whole periods are fitted
//! synchronously (see `measure`), and the stage's measurement is the first window that agrees
//! with the one before it within the settle tolerance. So the wait after each change is as long
//! as the transient needs and no longer.
//!
//! Every block's status is read (issue 12): a window that holds a block with shaker settings
//! other than those commanded, or a coil current at its amplifier's limit (`CURRENT_SATURATED`),
//! is not a measurement; it is dropped and the stage measures again, and if that persists the
//! run fails naming the cause. A window never spans a transport gap: at a block flagged
//! `GAP_BEFORE` the window being summed starts again, and a link that cuts
//! [`SettleConfig::max_gap_windows`] windows in a row ends the run naming the link. A tripped
//! command watchdog, a touchdown past the lift-off allowance or lost levitation end the run at
//! once; so does a plant that is lost, stale or restarted ([`AbortCause::Plant`], sending
//! nothing more). Every early end says who caused it ([`AbortCause`]). Times
//! count from the run's start, the first block after `Start`. A start on a landed plant
//! levitates first and sends the excitation only once the housing floats (the lift-off part of
//! `Settle`, see [`Sequence::lifting_off`]). The same machine runs headless (`alc run`), in
//! campaigns and under the console. It never reads the wall clock: time is the sample index of
//! the blocks it is fed. It knows nothing of terminals or transports.

use alc_plant::{
    CANCELLATION, CommandKind, EXCITATION, LimitError, PlantInfo, PlantLimits, SampleBlock,
    ShakerSettings, StatusFlags,
};
use nalgebra::Complex;

use crate::adaptive::{
    AdaptiveConfig, AdaptiveController, AdaptiveError, Outcome, OutcomeClass, StageKind, Step,
    phasors_to_real, real_to_phasors,
};
use crate::measure::{MeasureError, Phasor, SyncBank, SyncWindow};

/// The operating point of a test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestPoint {
    /// Test frequency, in rad/s.
    pub freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    pub excitation_n: f64,
    /// Excitation phase of `cos(ω t)`, in degrees.
    pub excitation_phase_deg: f64,
    /// Static preload, in newtons.
    pub static_n: f64,
}

/// Whether the sequence waits for the operator between stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Stop after every stage until `Next`.
    Manual,
    /// Run through.
    Auto,
}

/// How a stage decides that the transient after a change has decayed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleConfig {
    /// Two consecutive windows agree when their phasors differ by at most this fraction of the
    /// scale of the change (the larger of this and the previous stage's |x|).
    pub tolerance: f64,
    /// … or by at most this many noise floors of the difference.
    pub noise_factor: f64,
    /// The tolerance of the uncontrolled and identification stages, if other than `tolerance`.
    /// Their measurements give T̂, whose error the adaptation's secant update corrects; only the
    /// adaptive stages' measurements are the result.
    pub identification_tolerance: Option<f64>,
    /// Windows after which a stage that has not settled fails.
    pub max_windows: u32,
    /// Plant time allowed for the housing to lift off and float after `Start` (counted from the
    /// run's first block), in seconds. A touchdown after it, or at any later stage, ends the run
    /// as a failure.
    pub lift_off_s: f64,
    /// On a landed plant, how long the housing must float without a touchdown before the
    /// excitation is sent, in seconds.
    pub float_before_excitation_s: f64,
    /// The plant's shaker ramp allowed after a command's effective sample before its blocks must
    /// carry the commanded settings, in seconds.
    pub command_ramp_s: f64,
    /// Windows' worth of blocks with other shaker settings, with no whole window between them,
    /// after which a stage
    /// that has not measured fails, naming the cause.
    pub max_spoiled_windows: u32,
    /// Consecutive windows cut short by a transport gap (a block flagged `GAP_BEFORE` while a
    /// window was being summed), with no whole window between them, after which a stage that
    /// has not measured fails: "the link lost blocks in N consecutive windows".
    pub max_gap_windows: u32,
}

impl Default for SettleConfig {
    fn default() -> Self {
        SettleConfig {
            tolerance: 1e-4,
            noise_factor: 3.0,
            identification_tolerance: None,
            max_windows: 200,
            lift_off_s: 3.0,
            float_before_excitation_s: 0.5,
            command_ramp_s: 0.05,
            max_spoiled_windows: 10,
            max_gap_windows: GAP_WINDOWS_DEFAULT,
        }
    }
}

/// Default of [`SettleConfig::max_gap_windows`]. A link that loses a quarter of its blocks (the
/// bridge test's link, 5 % of datagrams lost) cuts a 650 rad/s window of 11 blocks about 16
/// times before one comes through whole, and 200 times in a row with odds of about 4e-6; a link
/// that lets no window through (a longer window on that link, 53 blocks at 120 rad/s) ends the
/// run after 200 cuts, a few seconds of plant time.
pub const GAP_WINDOWS_DEFAULT: u32 = 200;

/// Everything the sequence needs to know.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceConfig {
    pub point: TestPoint,
    pub window: SyncWindow,
    pub settle: SettleConfig,
    pub adaptive: AdaptiveConfig,
    pub mode: Mode,
    /// The staged excitation, if the procedure asks for it (`None`: every stage at the full
    /// excitation, the engine's default).
    pub staging: Option<Staging>,
}

/// The staged excitation (issue 16 item 5): how a sequence keeps a free housing within its travel
/// while it measures without cancellation.
///
/// Why: with the magnets exerting no force at ω (the force-free rejection) the housing is free
/// there, and the uncontrolled stage at the full excitation can move it beyond its travel to the
/// touchdown bars (350 N at 120 rad/s: rotor and housing move as one free body, about 0.56 mm
/// against 0.35 mm of travel). A rig's operator would not excite that: the uncontrolled response
/// and the influence are measured at a reduced excitation, and the full excitation is applied
/// only together with the cancellation predicted for it.
///
/// How: `Settle` first runs at `probe_fraction` of the excitation. Its settled window (the
/// probe) gives the housing's excursion at ω, the larger of the largest gap-sensor phasor
/// amplitude and the accelerometers' `|x|/ω²` (see [`Measurement::excursion_m`]). The stages that
/// measure without the converged cancellation (uncontrolled and identification, of every attempt)
/// then run at the fraction [`Staging::fraction`] chooses, the largest that keeps the uncontrolled
/// excursion at or below `uncontrolled_travel_m` (1 if the full excitation does); the uncontrolled
/// stage begins with that change of excitation and measures once its windows agree, as any stage
/// after a change (in manual mode too: the probe is no stage and does not hold for `Next`). The
/// adaptive controller is fed every measurement divided by its fraction, which is exact for a
/// linear rig (`x = T u + f x0` gives `x/f = T (u/f) + x0`), and asks for cancellations at the
/// full excitation; a stage at fraction f applies f times that. Every adaptive iteration runs at
/// the full excitation: the step into adaptation sends the full excitation and the predicted
/// cancellation in one batch, so the plant ramps both together and the housing sees only the
/// prediction's error; a retry's identification ramps both down again. The converged result is
/// measured at the full excitation, so the identified force carries no bias from the staging.
/// Every stage's measurement says its fraction ([`Measurement::excitation_fraction`]), and the
/// run record gives it per stage with what was applied and measured there, unscaled. No shaker
/// is asked for more than without staging: the excitation never exceeds the test point's, a
/// staged stage's cancellation is the fraction of one the controller checked against the
/// shaker limit, and the adaptive stages are as without staging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Staging {
    /// The excitation of the first settle (the probe), as a fraction of the test point's, in
    /// (0, 1].
    pub probe_fraction: f64,
    /// The largest excursion at ω allowed for the housing in the uncontrolled stage, in metres,
    /// finite and positive. The identification's test forces move it by up to the adaptive
    /// controller's test force factor (0.5, and 0.75 on the second attempt) of that again.
    pub uncontrolled_travel_m: f64,
}

impl Staging {
    /// The excitation fraction for the stages measured without the converged cancellation,
    /// given the housing's excursion at ω measured at `probe_fraction`, in metres: the largest
    /// that keeps the excursion (proportional to the excitation) at or below
    /// `uncontrolled_travel_m`, and 1 when the full excitation does. An excursion that is not a
    /// finite number keeps the probe's fraction, the only one known to be safe.
    pub fn fraction(&self, probe_excursion_m: f64) -> f64 {
        if !(probe_excursion_m.is_finite() && probe_excursion_m >= 0.0) {
            return self.probe_fraction;
        }
        let full_m = probe_excursion_m / self.probe_fraction;
        if full_m <= self.uncontrolled_travel_m {
            1.0
        } else {
            self.uncontrolled_travel_m / full_m
        }
    }

    /// Checks both figures, naming the first bad one.
    fn validate(&self) -> Result<(), SequenceError> {
        let bad = |key: &'static str, value: f64| Err(SequenceError::Staging { key, value });
        if !(self.probe_fraction.is_finite()
            && self.probe_fraction > 0.0
            && self.probe_fraction <= 1.0)
        {
            return bad("probe_fraction", self.probe_fraction);
        }
        if !(self.uncontrolled_travel_m.is_finite() && self.uncontrolled_travel_m > 0.0) {
            return bad("uncontrolled_travel_m", self.uncontrolled_travel_m);
        }
        Ok(())
    }
}

/// A stage of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    Idle,
    /// Levitating and waiting for the excitation's transient to decay. On a landed plant it
    /// begins with the lift-off (see [`Sequence::lifting_off`]): the housing lifts off and floats
    /// before the excitation is sent.
    Settle,
    Uncontrolled,
    /// Test force `step` of `of`.
    Identify {
        step: u32,
        of: u32,
    },
    /// Adaptive iteration `iteration`.
    Adapt {
        iteration: u32,
    },
    Report,
    Aborted,
}

impl Stage {
    /// A short name for logs and screens.
    pub fn label(&self) -> String {
        match self {
            Stage::Idle => "idle".into(),
            Stage::Settle => "settle".into(),
            Stage::Uncontrolled => "uncontrolled".into(),
            Stage::Identify { step, of } => format!("identify {step}/{of}"),
            Stage::Adapt { iteration } => format!("adapt {iteration}"),
            Stage::Report => "report".into(),
            Stage::Aborted => "aborted".into(),
        }
    }
}

/// What the operator (or a script) can do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Levitate, set the test point and begin.
    Start,
    /// Go on to the next stage (manual mode).
    Next,
    /// All-stop: ramp the shakers to zero and end the run.
    Abort,
    /// Identify the influence again from the current cancellation.
    Reidentify,
    /// Change the test point (between runs).
    SetTestPoint(TestPoint),
    SetMode(Mode),
}

/// Who or what ended a run before its report, for the run's reason.
#[derive(Debug, Clone, PartialEq)]
pub enum AbortCause {
    /// The operator (or a script) asked for the all-stop.
    Operator,
    /// An alarm reached its abort level; the text names its trigger (a flag, a coil current, an
    /// acceleration level).
    Alarm(String),
    /// The plant was lost, went stale (no block arrives) or restarted as a new instance; the
    /// text says how. Nothing more is sent to it.
    Plant(String),
}

/// How a run's reason begins when the plant refused a command ([`Sequence::refused`]).
const REFUSED_REASON: &str = "the plant refused a command";
/// How a run's reason begins when the plant was lost, stale or restarted
/// ([`AbortCause::Plant`]).
const PLANT_LOST_REASON: &str = "the plant was lost";

/// The phasors of one settled window.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Accelerometer phasors, in m/s².
    pub accel: Vec<Phasor>,
    /// Noise floor of |accel| from the sensors' white noise (root sum of squares over
    /// components; see `SyncFit::sensor_noise_floor`), in m/s².
    pub accel_noise_m_s2: f64,
    /// Cancellation force phasor as its channel reports it, in newtons.
    pub cancellation: Phasor,
    /// Noise of each part of `cancellation` (`SyncFit::sensor_noise_floor`), in newtons.
    pub cancellation_noise_n: f64,
    /// Excitation force phasor, in newtons.
    pub excitation: Phasor,
    /// Mean relative displacement phasor, in metres.
    pub rel_disp: Phasor,
    /// Noise of each part of `rel_disp` (`SyncFit::sensor_noise_floor`), in metres.
    pub rel_disp_noise_m: f64,
    /// True bearing force phasor (NaN where the plant has no truth), in newtons.
    pub truth_force: Phasor,
    /// Index of the window's first sample.
    pub first_sample: u64,
    /// Samples in the window.
    pub samples: u64,
    /// The excitation the window was measured at, as a fraction of the test point's (1 but in
    /// a staged procedure's probe, uncontrolled and identification stages; see [`Staging`]).
    pub excitation_fraction: f64,
    /// The largest amplitude at ω of the gap sensors' phasors, in metres: the housing's motion
    /// at the sensors. Fitted only in a staged procedure's probe (`None` otherwise, or where
    /// the plant gives no gap readings).
    pub gap_amplitude_m: Option<f64>,
}

impl Measurement {
    /// The housing's excursion at ω at the test frequency `freq_rad_s`, in metres: the larger of
    /// the gap sensors' largest amplitude and the accelerometers' `|x|/ω²` (the motion at the
    /// accelerometers), so that a plant without gap readings is still measured.
    pub fn excursion_m(&self, freq_rad_s: f64) -> f64 {
        let accel_m_s2: f64 = self.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt();
        let at_accel_m = accel_m_s2 / (freq_rad_s * freq_rad_s);
        self.gap_amplitude_m
            .map_or(at_accel_m, |g| g.max(at_accel_m))
    }
}

/// The result of a finished sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceReport {
    pub point: TestPoint,
    pub class: OutcomeClass,
    pub reason: Option<String>,
    pub outcome: Option<Outcome>,
    /// The uncontrolled measurement.
    pub uncontrolled: Option<Measurement>,
    /// The last measurement (at the final cancellation).
    pub last: Option<Measurement>,
    /// Every stage's measurement, in order.
    pub stages: Vec<(Stage, Measurement)>,
    /// Index of the plant sample at which the run ended.
    pub end_sample: u64,
    /// Index of the plant sample at which it started (the first block after `Start`).
    pub start_sample: u64,
    /// The run ended because of the plant, not the rig or the operator: it was lost, stale or
    /// restarted ([`AbortCause::Plant`]) or refused a command ([`Sequence::refused`]).
    pub plant_fault: bool,
}

impl SequenceReport {
    /// Plant time from the run's start to its end, in seconds.
    pub fn duration_s(&self, sample_rate_hz: f64) -> f64 {
        self.end_sample.saturating_sub(self.start_sample) as f64 / sample_rate_hz
    }
}

/// Why a sequence cannot be set up, or why a stage could not be measured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SequenceError {
    #[error(transparent)]
    Measure(#[from] MeasureError),
    #[error(transparent)]
    Adaptive(#[from] AdaptiveError),
    #[error("the test uses '{used}' accelerometers; the plant has {available}")]
    Accelerometers { used: usize, available: usize },
    /// The test point is outside the plant's limits (`PlantLimits::check_test_point`).
    #[error(transparent)]
    Limits(#[from] LimitError),
    /// A staged excitation's figure is out of range (see [`Staging`]).
    #[error(
        "staging '{key}' is '{value}': the probe fraction must be in (0, 1] and the travel finite and positive"
    )]
    Staging { key: &'static str, value: f64 },
}

/// Channels fed to the window fit: accelerometers, then these.
const CH_CANCEL: usize = 0;
const CH_EXC: usize = 1;
const CH_REL: usize = 2;
const CH_TRUTH: usize = 3;
const EXTRA: usize = 4;
/// The settle tolerance of a staged run's probe (see [`Staging`]), or the procedure's if larger:
/// the fraction is chosen from the probe's excursion, which this leaves uncertain by about a
/// percent (more while a slow transient decays: a pole decaying at σ changes by 1 − e^(−σT)
/// from one window of length T to the next), instead of waiting for the uncontrolled stage's
/// figure (1e-6 under `alc-strict`), which took 3 s of plant time at soft 440 rad/s.
const PROBE_SETTLE_TOLERANCE: f64 = 1e-2;
/// Under a staged procedure, the gap sensors follow: [`EXTRA`] plus this many channels.
const GAPS: usize = alc_plant::GAP_CHANNELS;

/// The state machine.
#[derive(Debug, Clone)]
pub struct Sequence {
    cfg: SequenceConfig,
    sample_rate_hz: f64,
    /// The plant's limits, which every test point is checked against.
    limits: PlantLimits,
    has_truth: bool,
    accelerometers: usize,
    stage: Stage,
    /// Manual mode: the stage is done and waits for `Next`.
    holding: bool,
    ctrl: AdaptiveController,
    /// Blocks before this sample belong to the time before the last change.
    measure_from: u64,
    window_len: u64,
    bank: Option<SyncBank>,
    window_start: u64,
    prev_window: Option<Measurement>,
    windows_in_stage: u32,
    /// Scale of the change that started this stage (|x| before it), in m/s².
    change_scale_m_s2: f64,
    pending_step: Option<Step>,
    report: Option<SequenceReport>,
    stages: Vec<(Stage, Measurement)>,
    uncontrolled: Option<Measurement>,
    start_sample: u64,
    /// `Start` was acted on and no block has come since: the next block starts the run's clock.
    start_pending: bool,
    last_sample: u64,
    /// Whether the housing floated in the last block seen (None before any).
    last_floating: Option<bool>,
    /// The shaker settings the sequence has commanded, which measured blocks must carry.
    commanded: ShakerSettings,
    /// Blocks from this sample on must carry the commanded settings (effective sample plus the
    /// plant's ramp).
    settings_from: u64,
    /// Samples of blocks with other settings since this stage's last whole window.
    spoiled_samples: u64,
    /// Windows cut short by a transport gap since this stage's last whole window.
    gap_cut_windows: u32,
    /// Lift-off on a landed plant: the excitation waits until the housing floats.
    lift_off: Option<LiftOff>,
    /// The start's commands take effect at this sample: blocks before it describe the plant
    /// before the run.
    run_from: u64,
    /// `Start` was acted on and its commands' effective sample is not known yet.
    start_effective_pending: bool,
    /// The excitation commanded now, as a fraction of the test point's (1 without staging).
    fraction: f64,
    /// The fraction of the stages measured without the converged cancellation (uncontrolled,
    /// identification): the probe's until the probe has been measured, then the chosen one.
    staged_fraction: f64,
    /// A staged run's first settle, at the probe fraction, is under way.
    probing: bool,
}

/// The lift-off part of `Settle` on a plant that was landed at the start.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LiftOff {
    /// First sample of the current stretch of floating blocks.
    floating_since: Option<u64>,
}

/// Two values agree within 1e-6 of their size (or 1e-6 absolute).
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-6
}

/// Two amplitude/phase pairs (N, degrees) are the same phasor within 1e-6 of their size.
fn same_phasor(a_n: f64, a_deg: f64, b_n: f64, b_deg: f64) -> bool {
    let a = Complex::from_polar(a_n, a_deg.to_radians());
    let b = Complex::from_polar(b_n, b_deg.to_radians());
    (a - b).norm() <= 1e-6 * a_n.abs().max(b_n.abs()) + 1e-6
}

/// Whether the settings a block carries are the commanded ones.
fn settings_match(have: &ShakerSettings, want: &ShakerSettings) -> bool {
    close(have.freq_rad_s, want.freq_rad_s)
        && same_phasor(
            have.excitation_amplitude_n,
            have.excitation_phase_deg,
            want.excitation_amplitude_n,
            want.excitation_phase_deg,
        )
        && close(have.static_n, want.static_n)
        && same_phasor(
            have.cancellation_amplitude_n,
            have.cancellation_phase_deg,
            want.cancellation_amplitude_n,
            want.cancellation_phase_deg,
        )
}

/// The first setting that differs, for a failure's reason.
fn settings_difference(have: &ShakerSettings, want: &ShakerSettings) -> String {
    if !close(have.freq_rad_s, want.freq_rad_s) {
        format!(
            "frequency '{:.6} rad/s' instead of '{:.6} rad/s'",
            have.freq_rad_s, want.freq_rad_s
        )
    } else if !same_phasor(
        have.excitation_amplitude_n,
        have.excitation_phase_deg,
        want.excitation_amplitude_n,
        want.excitation_phase_deg,
    ) || !close(have.static_n, want.static_n)
    {
        format!(
            "excitation '{:.3} N at {:.2}° static {:.3} N' instead of '{:.3} N at {:.2}° static {:.3} N'",
            have.excitation_amplitude_n,
            have.excitation_phase_deg,
            have.static_n,
            want.excitation_amplitude_n,
            want.excitation_phase_deg,
            want.static_n
        )
    } else {
        format!(
            "cancellation '{:.3} N at {:.2}°' instead of '{:.3} N at {:.2}°'",
            have.cancellation_amplitude_n,
            have.cancellation_phase_deg,
            want.cancellation_amplitude_n,
            want.cancellation_phase_deg
        )
    }
}

/// Checks a test point against the plant's limits.
fn check_point(limits: &PlantLimits, p: &TestPoint) -> Result<(), LimitError> {
    limits.check_test_point(p.freq_rad_s, p.excitation_n, p.static_n)
}

fn phasor_to_polar(p: Phasor) -> (f64, f64) {
    (p.norm(), p.arg().to_degrees())
}

impl Sequence {
    /// A sequence for the plant described by `info`. A test point outside the plant's limits is
    /// refused here, before anything moves.
    pub fn new(cfg: SequenceConfig, info: &PlantInfo) -> Result<Self, SequenceError> {
        check_point(&info.limits, &cfg.point)?;
        if let Some(staging) = &cfg.staging {
            staging.validate()?;
        }
        let ctrl = AdaptiveController::try_new(cfg.adaptive.clone())?;
        let n = cfg.adaptive.sensors;
        if n == 0 || n > info.accelerometers {
            return Err(SequenceError::Accelerometers {
                used: n,
                available: info.accelerometers,
            });
        }
        let window_len = cfg
            .window
            .length(cfg.point.freq_rad_s, info.sample_rate_hz)?
            .samples;
        Ok(Sequence {
            sample_rate_hz: info.sample_rate_hz,
            limits: info.limits,
            has_truth: info.has_truth,
            accelerometers: n,
            stage: Stage::Idle,
            holding: false,
            ctrl,
            measure_from: 0,
            window_len,
            bank: None,
            window_start: 0,
            prev_window: None,
            windows_in_stage: 0,
            change_scale_m_s2: 0.0,
            pending_step: None,
            report: None,
            stages: Vec::new(),
            uncontrolled: None,
            start_sample: 0,
            start_pending: false,
            last_sample: 0,
            last_floating: None,
            commanded: ShakerSettings::default(),
            settings_from: 0,
            spoiled_samples: 0,
            gap_cut_windows: 0,
            lift_off: None,
            run_from: 0,
            start_effective_pending: false,
            fraction: 1.0,
            staged_fraction: 1.0,
            probing: false,
            cfg,
        })
    }

    /// Whole windows measured in the current stage so far (the stage fails after
    /// [`SettleConfig::max_windows`] of them without settling).
    pub fn windows_in_stage(&self) -> u32 {
        self.windows_in_stage
    }

    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// Whether the sequence waits for `Next` (manual mode).
    pub fn holding(&self) -> bool {
        self.holding
    }

    pub fn mode(&self) -> Mode {
        self.cfg.mode
    }

    pub fn point(&self) -> TestPoint {
        self.cfg.point
    }

    pub fn config(&self) -> &SequenceConfig {
        &self.cfg
    }

    /// The plant's limits, which every test point is checked against.
    pub fn limits(&self) -> &PlantLimits {
        &self.limits
    }

    /// The report, once the sequence has finished.
    pub fn report(&self) -> Option<&SequenceReport> {
        self.report.as_ref()
    }

    /// Every stage measured so far.
    pub fn stages(&self) -> &[(Stage, Measurement)] {
        &self.stages
    }

    /// The adaptive controller (for its influence matrix and history).
    pub fn controller(&self) -> &AdaptiveController {
        &self.ctrl
    }

    /// Whether the run is in the lift-off part of `Settle`: the plant was landed at the start,
    /// and the excitation waits until the housing floats.
    pub fn lifting_off(&self) -> bool {
        self.lift_off.is_some() && self.stage == Stage::Settle
    }

    /// The stage's name for logs and screens: the stage's label, or "lift-off" while lifting
    /// off.
    pub fn stage_label(&self) -> String {
        if self.lifting_off() {
            "lift-off".into()
        } else {
            self.stage.label()
        }
    }

    /// Plant time since the run's start at sample `n`, in seconds.
    fn since_start_s(&self, n: u64) -> f64 {
        n.saturating_sub(self.start_sample) as f64 / self.sample_rate_hz
    }

    /// Ends the run as a failure with `reason` and returns the all-stop.
    fn fail(&mut self, reason: String) -> Vec<CommandKind> {
        self.finish(OutcomeClass::Failure, Some(reason), None);
        self.stage = Stage::Aborted;
        self.lift_off = None;
        vec![CommandKind::AllStop]
    }

    /// Whether the sequence has finished (report or aborted).
    pub fn finished(&self) -> bool {
        matches!(self.stage, Stage::Report | Stage::Aborted)
    }

    /// Handles an operator action and returns the commands to send.
    pub fn action(&mut self, action: Action) -> Vec<CommandKind> {
        match action {
            Action::Abort => self.abort(AbortCause::Operator),
            Action::SetMode(mode) => {
                self.cfg.mode = mode;
                if mode == Mode::Auto && self.holding {
                    return self.action(Action::Next);
                }
                vec![]
            }
            Action::SetTestPoint(point) => {
                // A point outside the plant's limits is ignored, as one that gives no window;
                // callers check it first with `PlantLimits::check_test_point`.
                if matches!(self.stage, Stage::Idle | Stage::Report | Stage::Aborted)
                    && check_point(&self.limits, &point).is_ok()
                {
                    match self
                        .cfg
                        .window
                        .length(point.freq_rad_s, self.sample_rate_hz)
                    {
                        Ok(w) => {
                            self.cfg.point = point;
                            self.window_len = w.samples;
                            self.stage = Stage::Idle;
                            self.report = None;
                        }
                        Err(_) => return vec![],
                    }
                }
                vec![]
            }
            Action::Start => {
                if !matches!(self.stage, Stage::Idle | Stage::Report | Stage::Aborted) {
                    return vec![];
                }
                self.ctrl.reset();
                self.stages.clear();
                self.uncontrolled = None;
                self.report = None;
                self.holding = false;
                // The run's clock starts at the first block after this.
                self.start_sample = self.last_sample;
                self.start_pending = true;
                self.run_from = self.last_sample;
                self.start_effective_pending = true;
                self.begin_stage(Stage::Settle, f64::INFINITY);
                self.changed();
                self.fraction = self.cfg.staging.map_or(1.0, |s| s.probe_fraction);
                self.staged_fraction = self.fraction;
                self.probing = self.cfg.staging.is_some();
                let p = self.cfg.point;
                self.commanded = ShakerSettings {
                    freq_rad_s: p.freq_rad_s,
                    excitation_amplitude_n: self.excitation_n(),
                    excitation_phase_deg: p.excitation_phase_deg,
                    static_n: p.static_n,
                    cancellation_amplitude_n: 0.0,
                    cancellation_phase_deg: 0.0,
                };
                let mut cmds = vec![
                    CommandKind::Levitate { on: true },
                    CommandKind::SetFrequency {
                        freq_rad_s: p.freq_rad_s,
                    },
                    CommandKind::Cancellation {
                        amplitude_n: 0.0,
                        phase_deg: 0.0,
                    },
                ];
                if self.last_floating == Some(false) {
                    // A landed plant: levitate first, excite once the housing floats.
                    self.lift_off = Some(LiftOff {
                        floating_since: None,
                    });
                } else {
                    self.lift_off = None;
                    cmds.insert(2, self.excitation_command());
                }
                cmds
            }
            Action::Next => {
                if !self.holding {
                    return vec![];
                }
                self.holding = false;
                self.advance()
            }
            Action::Reidentify => {
                if !matches!(self.stage, Stage::Adapt { .. } | Stage::Report)
                    || self.stages.is_empty()
                {
                    return vec![];
                }
                match self.ctrl.reidentify() {
                    Ok(step) => {
                        self.report = None;
                        self.holding = false;
                        self.pending_step = Some(step);
                        self.advance()
                    }
                    Err(_) => vec![],
                }
            }
        }
    }

    /// Ends the run before its report, saying who or what caused it. The all-stop is returned
    /// (whatever the stage) unless the plant is gone: then nothing more is sent. Between runs
    /// (idle) there is no run to end and no failure to report.
    pub fn abort(&mut self, cause: AbortCause) -> Vec<CommandKind> {
        if !self.finished() && self.stage != Stage::Idle {
            let since_start_s = self.since_start_s(self.last_sample);
            let reason = match &cause {
                AbortCause::Operator => "aborted by the operator".to_string(),
                AbortCause::Alarm(trigger) => format!(
                    "aborted by an alarm at stage {}: {trigger}",
                    self.stage_label()
                ),
                AbortCause::Plant(why) => format!(
                    "{PLANT_LOST_REASON} at stage {} ({since_start_s:.2} s after the start): {why}",
                    self.stage_label()
                ),
            };
            self.finish(OutcomeClass::Failure, Some(reason), None);
            self.mark_plant_fault(matches!(cause, AbortCause::Plant(_)));
            self.stage = Stage::Aborted;
            self.lift_off = None;
        }
        self.holding = false;
        match cause {
            AbortCause::Plant(_) => vec![],
            AbortCause::Operator | AbortCause::Alarm(_) => vec![CommandKind::AllStop],
        }
    }

    /// The excitation amplitude commanded now: the test point's times the current fraction, in
    /// newtons.
    fn excitation_n(&self) -> f64 {
        self.cfg.point.excitation_n * self.fraction
    }

    /// The excitation of the test point at the current fraction.
    fn excitation_command(&self) -> CommandKind {
        let p = self.cfg.point;
        CommandKind::Excitation {
            amplitude_n: self.excitation_n(),
            phase_deg: p.excitation_phase_deg,
            static_n: p.static_n,
        }
    }

    /// The plant's ramp allowance, in samples.
    fn ramp_samples(&self) -> u64 {
        (self.cfg.settle.command_ramp_s.max(0.0) * self.sample_rate_hz).ceil() as u64
    }

    /// Tells the sequence that the commands it returned take effect at `effective_sample`:
    /// blocks before it are not measured, and blocks from it plus the plant's ramp on must
    /// carry the commanded settings.
    pub fn commands_effective(&mut self, effective_sample: u64) {
        if std::mem::take(&mut self.start_effective_pending) {
            self.run_from = self.run_from.max(effective_sample);
        }
        self.measure_from = self.measure_from.max(effective_sample);
        self.settings_from = self
            .settings_from
            .max(effective_sample + self.ramp_samples());
    }

    /// Tells the sequence that the plant refused a command: the run ends as a failure.
    pub fn refused(&mut self, reason: &str) -> Vec<CommandKind> {
        if self.finished() {
            return vec![];
        }
        self.finish(
            OutcomeClass::Failure,
            Some(format!("{REFUSED_REASON}: {reason}")),
            None,
        );
        self.mark_plant_fault(true);
        self.stage = Stage::Aborted;
        vec![CommandKind::AllStop]
    }

    /// Records in the report just made whether the plant ended the run.
    fn mark_plant_fault(&mut self, plant: bool) {
        if let Some(r) = &mut self.report {
            r.plant_fault = plant;
        }
    }

    /// Feeds one block and returns the commands to send.
    pub fn block(&mut self, b: &SampleBlock) -> Vec<CommandKind> {
        let first = b.header.first_sample;
        let flags = b.header.flags;
        let len = alc_plant::BLOCK_LEN as u64;
        self.last_sample = first + len;
        let floating = flags.has(StatusFlags::LEVITATING) && !flags.has(StatusFlags::TOUCHDOWN);
        self.last_floating = Some(floating);
        if matches!(self.stage, Stage::Idle | Stage::Report | Stage::Aborted) {
            return vec![];
        }
        if self.start_pending {
            self.start_pending = false;
            self.start_sample = first;
        }
        let since_start_s = self.since_start_s(first);
        // Flags that end a run at once, never recoverable within it: a tripped command watchdog
        // (the shakers are down and stay so) and a controller that restarted behind a bridge (a
        // new session holds none of the run's settings). A block from before the start's
        // commands took effect may still carry the trip of the lease before (a plant whose last
        // commander left): the start's commands clear it. Any later one ends the run, even when
        // a later command has cleared the flag since.
        const FATAL: [(u32, &str); 2] = [
            (
                StatusFlags::WATCHDOG_TRIPPED,
                "the plant's command watchdog ramped the shakers down",
            ),
            (
                StatusFlags::CONTROLLER_RESTARTED,
                "the plant's controller restarted",
            ),
        ];
        if first >= self.run_from
            && let Some((_, what)) = FATAL.iter().find(|(bit, _)| flags.has(*bit))
        {
            return self.fail(format!(
                "{what} at stage {} ({since_start_s:.2} s after the start)",
                self.stage_label()
            ));
        }
        if self.holding {
            return vec![];
        }
        if let Some(lift) = self.lift_off {
            return self.lift_off_block(lift, floating, first);
        }
        if !floating {
            if self.stage != Stage::Settle || since_start_s > self.cfg.settle.lift_off_s {
                let what = if flags.has(StatusFlags::LEVITATING) {
                    "the housing touched down"
                } else {
                    "levitation is off"
                };
                return self.fail(format!(
                    "{what} at stage {} ({since_start_s:.2} s after the start)",
                    self.stage_label()
                ));
            }
            // Still lifting off: nothing to measure.
            self.measure_from = self.measure_from.max(self.last_sample);
            self.bank = None;
            self.prev_window = None;
            return vec![];
        }
        if first + len <= self.measure_from {
            return vec![];
        }
        // A block that is not a measurement spoils the window it falls in: one with shaker
        // settings other than those commanded, or one in which a coil current reached its
        // amplifier's limit (`CURRENT_SATURATED`: the rig is not linear there; slew limiting
        // alone, `AMPLIFIER_SLEW_LIMITED`, happens with sensor noise in every block of a run
        // that measures well and spoils nothing). Such a block is dropped and the settle
        // comparison starts again; within the plant's ramp after a command it is waited out
        // without counting. (A touchdown past the lift-off allowance has ended the run above.)
        let ramping = first < self.settings_from;
        let limit = u64::from(self.cfg.settle.max_spoiled_windows) * self.window_len;
        let spoiled = if !settings_match(&b.header.settings, &self.commanded) {
            Some(format!(
                "the plant's shaker settings differ from those commanded: {}",
                settings_difference(&b.header.settings, &self.commanded)
            ))
        } else if flags.has(StatusFlags::CURRENT_SATURATED) {
            Some("a coil current is at its amplifier's limit (current-saturated)".to_string())
        } else {
            None
        };
        if let Some(cause) = spoiled {
            self.bank = None;
            self.prev_window = None;
            if !ramping {
                self.spoiled_samples += len;
                if self.spoiled_samples >= limit {
                    return self.fail(format!(
                        "no measurement at stage {} for {} windows ({since_start_s:.2} s after the start): {cause}",
                        self.stage_label(),
                        self.cfg.settle.max_spoiled_windows
                    ));
                }
            }
            return vec![];
        }
        // Blocks were lost just before this one: the window being summed ends at the gap (its
        // running sums start again at this block), so no measurement spans lost samples, whose
        // flags and settings nobody saw. The settled window before the gap still counts for the
        // settle comparison: a gap loses samples, it changes nothing on the rig.
        if flags.has(StatusFlags::GAP_BEFORE) && self.bank.as_ref().is_some_and(|b| b.samples() > 0)
        {
            self.bank = None;
            self.gap_cut_windows += 1;
            if self.gap_cut_windows >= self.cfg.settle.max_gap_windows {
                return self.fail(format!(
                    "no measurement at stage {} ({since_start_s:.2} s after the start): the link lost blocks in {} consecutive windows",
                    self.stage_label(),
                    self.gap_cut_windows
                ));
            }
        }
        let mut offset = 0u64;
        if first < self.measure_from {
            offset = self.measure_from - first;
        }
        let mut out = Vec::new();
        while offset < len {
            let start = first + offset;
            if self.bank.is_none() {
                match SyncBank::try_new(
                    self.cfg.point.freq_rad_s,
                    self.sample_rate_hz,
                    self.channels(),
                ) {
                    Ok(bank) => self.bank = Some(bank),
                    Err(e) => return self.fail_measure(e.into()),
                }
                self.window_start = start;
            }
            let have = self.bank.as_ref().map_or(0, |b| b.samples());
            let take = (self.window_len - have).min(len - offset);
            let (o, t) = (offset as usize, (offset + take) as usize);
            let rel: Vec<f64> = (o..t)
                .map(|i| 0.5 * (b.rel_disp_m[0][i] + b.rel_disp_m[1][i]))
                .collect();
            let zeros = vec![0.0; t - o];
            let truth: &[f64] = if self.has_truth {
                &b.truth_bearing_force_n[o..t]
            } else {
                &zeros
            };
            let mut chans: Vec<&[f64]> = (0..self.accelerometers)
                .map(|a| &b.accel_m_s2[a][o..t])
                .collect();
            chans.push(&b.shaker_force_n[CANCELLATION][o..t]);
            chans.push(&b.shaker_force_n[EXCITATION][o..t]);
            chans.push(&rel);
            chans.push(truth);
            // The gap sensors where the window's bank fits them (a staged run's probe).
            if self.bank.as_ref().map(SyncBank::channels) == Some(chans.len() + GAPS) {
                chans.extend(b.gap_m.iter().map(|g| &g[o..t]));
            }
            if let Some(bank) = self.bank.as_mut()
                && let Err(e) = bank.feed_block(start, &chans)
            {
                return self.fail_measure(e.into());
            }
            offset += take;
            if have + take == self.window_len {
                match self.close_window() {
                    Ok(cmds) => out.extend(cmds),
                    Err(e) => return self.fail_measure(e),
                }
                if self.holding || self.finished() || !out.is_empty() {
                    break;
                }
            }
        }
        out
    }

    /// A block of the lift-off on a landed plant: the excitation is sent once the housing has
    /// floated for `float_before_excitation_s`, within the lift-off allowance.
    fn lift_off_block(&mut self, lift: LiftOff, floating: bool, first: u64) -> Vec<CommandKind> {
        let since_start_s = self.since_start_s(first);
        let since = match (floating, lift.floating_since) {
            (false, _) => None,
            (true, None) => Some(first),
            (true, Some(s)) => Some(s),
        };
        let floated_s = since.map_or(0.0, |s| {
            self.last_sample.saturating_sub(s) as f64 / self.sample_rate_hz
        });
        if floated_s >= self.cfg.settle.float_before_excitation_s {
            self.lift_off = None;
            self.begin_stage(Stage::Settle, f64::INFINITY);
            self.changed();
            return vec![self.excitation_command()];
        }
        if since_start_s > self.cfg.settle.lift_off_s {
            return self.fail(format!(
                "the housing did not lift off within {:.1} s",
                self.cfg.settle.lift_off_s
            ));
        }
        self.lift_off = Some(LiftOff {
            floating_since: since,
        });
        vec![]
    }

    /// Channels fitted in a window: the accelerometers, [`EXTRA`], and in a staged run's probe
    /// the gap sensors (only the probe's excursion reads them; fitted in every stage they cost a
    /// third group of four channels in every window, about 3 % of a staged campaign's CPU).
    fn channels(&self) -> usize {
        let gaps = if self.probing { GAPS } else { 0 };
        self.accelerometers + EXTRA + gaps
    }

    fn fail_measure(&mut self, e: SequenceError) -> Vec<CommandKind> {
        self.fail(e.to_string())
    }

    /// The scale against which the settle tolerance is taken: the larger of the window's |x|
    /// and the |x| before the change that started the stage, in m/s².
    fn settle_scale(&self, m: &Measurement) -> f64 {
        let size: f64 = m.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt();
        size.max(if self.change_scale_m_s2.is_finite() {
            self.change_scale_m_s2
        } else {
            size
        })
    }

    fn begin_stage(&mut self, stage: Stage, change_scale_m_s2: f64) {
        self.stage = stage;
        self.windows_in_stage = 0;
        self.spoiled_samples = 0;
        self.gap_cut_windows = 0;
        self.change_scale_m_s2 = change_scale_m_s2;
        self.bank = None;
    }

    /// A change was commanded: measurements restart after it.
    fn changed(&mut self) {
        self.measure_from = self.measure_from.max(self.last_sample);
        self.prev_window = None;
        self.bank = None;
    }

    fn close_window(&mut self) -> Result<Vec<CommandKind>, SequenceError> {
        let Some(bank) = self.bank.take() else {
            return Ok(vec![]);
        };
        let fits = bank.fit_all()?;
        let n = self.accelerometers;
        let accel: Vec<Phasor> = fits[..n].iter().map(|f| f.phasor).collect();
        let noise = fits[..n]
            .iter()
            .map(|f| 2.0 * f.sensor_noise_floor * f.sensor_noise_floor)
            .sum::<f64>()
            .sqrt();
        let truth = if self.has_truth {
            fits[n + CH_TRUTH].phasor
        } else {
            Complex::new(f64::NAN, f64::NAN)
        };
        let m = Measurement {
            accel,
            accel_noise_m_s2: noise,
            cancellation: fits[n + CH_CANCEL].phasor,
            cancellation_noise_n: fits[n + CH_CANCEL].sensor_noise_floor,
            excitation: fits[n + CH_EXC].phasor,
            rel_disp: fits[n + CH_REL].phasor,
            rel_disp_noise_m: fits[n + CH_REL].sensor_noise_floor,
            truth_force: truth,
            first_sample: self.window_start,
            samples: fits[0].samples,
            excitation_fraction: self.fraction,
            gap_amplitude_m: fits
                .get(n + EXTRA..n + EXTRA + GAPS)
                .map(|gaps| {
                    gaps.iter()
                        .map(|f| f.phasor.norm())
                        .fold(f64::NAN, f64::max)
                })
                .filter(|g| g.is_finite()),
        };
        self.windows_in_stage += 1;
        // A whole window came through: what spoiled the ones before did not persist.
        self.spoiled_samples = 0;
        self.gap_cut_windows = 0;
        let settled = match &self.prev_window {
            Some(prev) => {
                let diff: f64 = m
                    .accel
                    .iter()
                    .zip(&prev.accel)
                    .map(|(a, b)| (a - b).norm_sqr())
                    .sum::<f64>()
                    .sqrt();
                let scale = self.settle_scale(&m);
                let floor = self.cfg.settle.noise_factor
                    * std::f64::consts::SQRT_2
                    * m.accel_noise_m_s2.max(prev.accel_noise_m_s2);
                // The probe needs the excursion only to about a percent.
                let tolerance = match self.stage {
                    _ if self.probing => self.cfg.settle.tolerance.max(PROBE_SETTLE_TOLERANCE),
                    Stage::Uncontrolled | Stage::Identify { .. } => self
                        .cfg
                        .settle
                        .identification_tolerance
                        .unwrap_or(self.cfg.settle.tolerance),
                    _ => self.cfg.settle.tolerance,
                };
                diff <= tolerance * scale + floor
            }
            None => false,
        };
        self.prev_window = Some(m.clone());
        if !settled {
            if self.windows_in_stage >= self.cfg.settle.max_windows {
                let secs =
                    self.windows_in_stage as f64 * self.window_len as f64 / self.sample_rate_hz;
                self.finish(
                    OutcomeClass::Failure,
                    Some(format!(
                        "the response did not settle within {secs:.1} s at stage {}",
                        self.stage_label()
                    )),
                    None,
                );
                self.stage = Stage::Aborted;
                return Ok(vec![CommandKind::AllStop]);
            }
            return Ok(vec![]);
        }
        self.stage_measured(m)
    }

    /// The current stage has its measurement.
    fn stage_measured(&mut self, m: Measurement) -> Result<Vec<CommandKind>, SequenceError> {
        let stage = self.stage;
        // The controller sees every measurement at the full excitation: divided by the fraction
        // it was made at (exact for a linear rig; 1 without staging).
        let f = m.excitation_fraction;
        match stage {
            Stage::Settle => {
                self.pending_step = None;
                if let Some(staging) = self.cfg.staging.filter(|_| self.probing) {
                    self.probing = false;
                    let chosen = staging.fraction(m.excursion_m(self.cfg.point.freq_rad_s));
                    self.staged_fraction = chosen;
                    if chosen != self.fraction {
                        // The uncontrolled stage runs at the chosen fraction: it measures on
                        // the first window that agrees with the one before after the change,
                        // as every stage after a change does.
                        self.fraction = chosen;
                        self.commanded.excitation_amplitude_n = self.excitation_n();
                        self.begin_stage(Stage::Uncontrolled, f64::INFINITY);
                        self.changed();
                        return Ok(vec![self.excitation_command()]);
                    }
                }
            }
            Stage::Uncontrolled => {
                self.stages.push((stage, m.clone()));
                self.uncontrolled = Some(m.clone());
                let x0 = phasors_to_real(&m.accel) / f;
                let step = self.ctrl.start(&x0, m.accel_noise_m_s2 / f)?;
                self.pending_step = Some(step);
            }
            Stage::Identify { .. } | Stage::Adapt { .. } => {
                self.stages.push((stage, m.clone()));
                let x = phasors_to_real(&m.accel) / f;
                // A settled window may still hold up to the tolerance of the change's transient.
                let margin_m_s2 = self.cfg.settle.tolerance * self.settle_scale(&m);
                let step =
                    self.ctrl
                        .measured_within(&x, m.accel_noise_m_s2 / f, margin_m_s2 / f)?;
                self.pending_step = Some(step);
            }
            Stage::Idle | Stage::Report | Stage::Aborted => return Ok(vec![]),
        }
        if let Some(Step::Done(outcome)) = &self.pending_step {
            // The run is over: report at once, whatever the mode.
            let outcome = outcome.clone();
            self.pending_step = None;
            self.finish(outcome.class, outcome.reason.clone(), Some(outcome));
            self.stage = Stage::Report;
            return Ok(vec![]);
        }
        if self.cfg.mode == Mode::Manual {
            self.holding = true;
            return Ok(vec![]);
        }
        Ok(self.advance())
    }

    /// Moves to the next stage and returns its commands.
    fn advance(&mut self) -> Vec<CommandKind> {
        if self.stage == Stage::Settle {
            // No change: the settled window carries over as the comparison for Uncontrolled.
            let prev = self.prev_window.clone();
            self.begin_stage(Stage::Uncontrolled, f64::INFINITY);
            self.prev_window = prev;
            return vec![];
        }
        let Some(step) = self.pending_step.take() else {
            return vec![];
        };
        match step {
            Step::Done(outcome) => {
                self.finish(outcome.class, outcome.reason.clone(), Some(outcome));
                self.stage = Stage::Report;
                vec![]
            }
            Step::Apply(u) => {
                let scale = self
                    .stages
                    .last()
                    .map(|(_, m)| m.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt())
                    .unwrap_or(f64::INFINITY);
                let next = match self.ctrl.pending() {
                    Some((StageKind::Identify, k)) => Stage::Identify {
                        step: k,
                        of: self
                            .cfg
                            .adaptive
                            .identification
                            .test_forces(self.cfg.adaptive.shakers)
                            as u32,
                    },
                    Some((StageKind::Adapt, k)) => Stage::Adapt { iteration: k },
                    None => Stage::Adapt { iteration: 0 },
                };
                self.begin_stage(next, scale);
                self.changed();
                // Identification at the staged fraction, adaptation at the full excitation: a
                // change of fraction sends the excitation with the cancellation, in one batch,
                // so that both ramp together.
                let fraction = match next {
                    Stage::Identify { .. } => self.staged_fraction,
                    _ => 1.0,
                };
                let mut cmds = Vec::with_capacity(2);
                if fraction != self.fraction {
                    self.fraction = fraction;
                    self.commanded.excitation_amplitude_n = self.excitation_n();
                    cmds.push(self.excitation_command());
                }
                let phasors = real_to_phasors(&(u * fraction));
                let (amp, ph) = phasor_to_polar(phasors.first().copied().unwrap_or_default());
                self.commanded.cancellation_amplitude_n = amp;
                self.commanded.cancellation_phase_deg = ph;
                cmds.push(CommandKind::Cancellation {
                    amplitude_n: amp,
                    phase_deg: ph,
                });
                cmds
            }
        }
    }

    fn finish(&mut self, class: OutcomeClass, reason: Option<String>, outcome: Option<Outcome>) {
        self.holding = false;
        self.report = Some(SequenceReport {
            point: self.cfg.point,
            class,
            reason,
            outcome,
            uncontrolled: self.uncontrolled.clone(),
            last: self.stages.last().map(|(_, m)| m.clone()),
            stages: self.stages.clone(),
            end_sample: self.last_sample,
            start_sample: self.start_sample,
            plant_fault: false,
        });
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    const STAGING: Staging = Staging {
        probe_fraction: 0.05,
        uncontrolled_travel_m: 50e-6,
    };

    /// The fraction is the travel over the excursion at the full excitation (the probe's
    /// excursion over the probe's fraction), 1 where the full excitation stays within it, and
    /// the probe's own where the excursion is not a number.
    #[test]
    fn the_staged_fraction_keeps_the_uncontrolled_excursion_within_the_travel() {
        // 350 N at 120 rad/s, free body: 28.2 um at the probe's 17.5 N, 564 um at 350 N.
        let f = STAGING.fraction(28.2e-6);
        assert!((f - 50.0 / 564.0).abs() < 1e-12, "{f}");
        assert!((f * 28.2e-6 / 0.05 - 50e-6).abs() < 1e-15);
        // Exactly at the travel, below it and no motion at all: the full excitation.
        assert_eq!(STAGING.fraction(2.5e-6), 1.0);
        assert_eq!(STAGING.fraction(1e-6), 1.0);
        assert_eq!(STAGING.fraction(0.0), 1.0);
        // Just above the travel: just below 1.
        let f = STAGING.fraction(2.6e-6);
        assert!(f < 1.0 && (f - 2.5 / 2.6).abs() < 1e-12, "{f}");
        // A probe that already exceeds the travel: below the probe's fraction.
        assert!(STAGING.fraction(100e-6) < STAGING.probe_fraction);
        for bad in [f64::NAN, f64::INFINITY, -1e-6] {
            assert_eq!(STAGING.fraction(bad), STAGING.probe_fraction, "{bad}");
        }
    }

    #[test]
    fn staging_figures_out_of_range_are_refused_by_name() {
        assert!(STAGING.validate().is_ok());
        for (s, key) in [
            (
                Staging {
                    probe_fraction: 0.0,
                    ..STAGING
                },
                "probe_fraction",
            ),
            (
                Staging {
                    probe_fraction: 1.5,
                    ..STAGING
                },
                "probe_fraction",
            ),
            (
                Staging {
                    uncontrolled_travel_m: f64::NAN,
                    ..STAGING
                },
                "uncontrolled_travel_m",
            ),
        ] {
            let e = s.validate().unwrap_err();
            assert!(
                matches!(e, SequenceError::Staging { key: k, .. } if k == key),
                "{e}"
            );
        }
    }

    /// The excursion is the larger of the gap sensors' and the accelerometers' `|x|/ω²`, and
    /// the accelerometers' alone without gap readings.
    #[test]
    fn the_excursion_is_the_larger_of_the_gap_and_the_accelerometer_figures() {
        let m = |gap: Option<f64>| Measurement {
            accel: vec![Complex::new(3.0, 4.0)],
            accel_noise_m_s2: 0.0,
            cancellation: Complex::new(0.0, 0.0),
            cancellation_noise_n: 0.0,
            excitation: Complex::new(0.0, 0.0),
            rel_disp: Complex::new(0.0, 0.0),
            rel_disp_noise_m: 0.0,
            truth_force: Complex::new(0.0, 0.0),
            first_sample: 0,
            samples: 1,
            excitation_fraction: 1.0,
            gap_amplitude_m: gap,
        };
        // |x| = 5 m/s2 at 100 rad/s: 500 um.
        assert!((m(None).excursion_m(100.0) - 5e-4).abs() < 1e-15);
        assert!((m(Some(6e-4)).excursion_m(100.0) - 6e-4).abs() < 1e-15);
        assert!((m(Some(1e-4)).excursion_m(100.0) - 5e-4).abs() < 1e-15);
    }
}
