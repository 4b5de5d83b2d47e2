//! The pure core of the console: [`App`], the closed [`Msg`] enum, the [`Effect`]s and
//! [`update`] (The Elm Architecture, guide §2.2).
//!
//! `update` does no I/O and never reads the clock: time arrives as [`Msg::Tick`], the plant as
//! [`Msg::Block`] summaries and [`Msg::Engine`] views, signals as [`Msg::Shutdown`]. So every
//! key and message path is a plain unit test. This module knows nothing of terminals, threads
//! or iceoryx2; it names crossterm only for the key event type.

use std::collections::VecDeque;

use alc_plant::ipc::PlantEntry;
use alc_plant::{CommandKind, PlantInfo, PlantLimits, ShakerSettings, StatusFlags};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

use alc_engine::measure::SyncWindow;
use alc_engine::sequence::{Action, Mode, Stage, TestPoint};

/// Capacity of the acceleration trace, in samples (0.2 s at 10 kHz).
pub const TRACE_LEN: usize = 2048;
/// Entries kept in the event log.
pub const LOG_LEN: usize = 200;
/// Silence after which the console itself calls a connected plant lost, in milliseconds (the
/// transport says so after 200 ms; this catches a plant thread that is stuck).
pub const STALL_MS: u64 = 600;

/// The test point the console starts with (thesis Table 5, 350 N).
pub fn default_point() -> TestPoint {
    TestPoint {
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: 175.0,
    }
}

/// The bearing of a simulated rig the console started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bearing {
    Soft,
    Stiff,
}

impl Bearing {
    pub fn name(self) -> &'static str {
        match self {
            Bearing::Soft => "soft",
            Bearing::Stiff => "stiff",
        }
    }

    fn other(self) -> Self {
        match self {
            Bearing::Soft => Bearing::Stiff,
            Bearing::Stiff => Bearing::Soft,
        }
    }
}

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
        }
    }

    /// Whether a run is going on (not idle, not finished).
    pub fn running(&self) -> bool {
        !matches!(self.stage, Stage::Idle | Stage::Report | Stage::Aborted)
    }
}

/// Everything that happens to the console.
#[derive(Debug, Clone, PartialEq)]
pub enum Msg {
    Key(KeyEvent),
    Tick {
        now_ms: u64,
    },
    Resize,
    /// The plant thread is connecting to this plant.
    Connecting(String),
    /// Connected; `sim_bearing` is set when the console started this plant itself.
    Connected {
        info: PlantInfo,
        lease: bool,
        sim_bearing: Option<Bearing>,
    },
    ConnectFailed(String),
    Block(Box<BlockSummary>),
    Engine(Box<EngineView>),
    /// A command was answered (or could not be sent).
    Ack {
        what: String,
        accepted: bool,
        reason: String,
        effective_sample: u64,
    },
    PlantLost(String),
    /// The plant runs again as a new instance: whatever was identified is stale.
    Reconnected(String),
    PlantList(Result<Vec<PlantEntry>, String>),
    /// A line for the event log from the shell.
    Log(String),
    /// A signal asks the console to leave (the signal thread has all-stopped already).
    Shutdown(&'static str),
    /// The terminal is gone (a draw or read failed).
    TerminalLost(String),
}

/// What `update` asks the shell to do.
// `CommandKind` is a fixed-size wire type with one large variant; effects are few and short-lived.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Send a plain command to the plant.
    Command(CommandKind),
    /// Hand an action to the engine.
    Engine(Action),
    /// Stop the run and ramp both shakers to zero, at once (the reason is logged).
    AllStop(&'static str),
    /// List the running plants (answered by [`Msg::PlantList`]).
    ListPlants,
    /// Connect to this plant (after an `AllStop` of the old one).
    Connect(String),
    /// Restart the console-started simulation with another bearing.
    RestartSim(Bearing),
    /// Leave (after an `AllStop`).
    Quit,
}

/// Severity of a reading or a log entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Ok,
    Warn,
    Abort,
}

/// One reading near a limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Alarm {
    pub level: Level,
    pub text: String,
}

/// The connection to the plant.
#[derive(Debug, Clone, PartialEq)]
pub enum Conn {
    /// No plant chosen yet.
    None,
    Connecting(String),
    Live,
    Lost(String),
}

/// What waits for the operator's `y`.
#[derive(Debug, Clone, PartialEq)]
pub enum Pending {
    Start,
    Switch(String),
}

/// A field of the test point form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    Freq,
    Force,
    Static,
    Bearing,
}

/// The test point form.
#[derive(Debug, Clone, PartialEq)]
pub struct Form {
    pub freq: String,
    pub force: String,
    pub static_n: String,
    /// Only for a simulation the console started.
    pub bearing: Option<Bearing>,
    pub focus: Field,
    /// The next typed character replaces the field (it was just focused).
    pub fresh: bool,
    pub error: Option<String>,
}

impl Form {
    fn fields(&self) -> Vec<Field> {
        let mut f = vec![Field::Freq, Field::Force, Field::Static];
        if self.bearing.is_some() {
            f.push(Field::Bearing);
        }
        f
    }

    fn text_mut(&mut self) -> Option<&mut String> {
        match self.focus {
            Field::Freq => Some(&mut self.freq),
            Field::Force => Some(&mut self.force),
            Field::Static => Some(&mut self.static_n),
            Field::Bearing => None,
        }
    }

    fn step_focus(&mut self, by: isize) {
        let fields = self.fields();
        let i = fields.iter().position(|f| *f == self.focus).unwrap_or(0) as isize;
        let n = fields.len() as isize;
        self.focus = fields[((i + by).rem_euclid(n)) as usize];
        self.fresh = true;
    }
}

/// The overlay on top of the panels, if any.
#[derive(Debug, Clone, PartialEq)]
pub enum Overlay {
    None,
    Help,
    Confirm(Pending),
    Form(Form),
    Picker {
        entries: Option<Result<Vec<PlantEntry>, String>>,
        selected: usize,
    },
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Console time, in milliseconds since start.
    pub at_ms: u64,
    pub level: Level,
    pub text: String,
}

/// A fixed-capacity ring of samples: allocated once, the oldest sample is overwritten.
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    buf: Vec<f64>,
    head: usize,
    len: usize,
}

impl Ring {
    pub fn new(capacity: usize) -> Self {
        Ring {
            buf: vec![0.0; capacity.max(1)],
            head: 0,
            len: 0,
        }
    }

    pub fn push(&mut self, x: f64) {
        let cap = self.buf.len();
        self.buf[(self.head + self.len) % cap] = x;
        if self.len < cap {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % cap;
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The samples, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        let cap = self.buf.len();
        (0..self.len).map(move |i| self.buf[(self.head + i) % cap])
    }
}

/// Min/max per bucket (guide §3.1): a short spike survives the decimation.
pub fn minmax(samples: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    if samples.is_empty() || buckets == 0 {
        return vec![];
    }
    let per = samples.len().div_ceil(buckets);
    samples
        .chunks(per)
        .enumerate()
        .flat_map(|(i, c)| {
            let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            [(i as f64, lo), (i as f64, hi)]
        })
        .collect()
}

/// Fractions of a limit at which a reading warns and at which it aborts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// Gap margin above touchdown, as a fraction of (nominal − touchdown): below it, warn.
    pub gap_warn: f64,
    pub gap_abort: f64,
    /// Coil current, as a fraction of the limit: above it, warn.
    pub current_warn: f64,
    pub current_abort: f64,
    /// |acceleration| as a fraction of the accelerometer range.
    pub accel_warn: f64,
    pub accel_abort: f64,
    /// |shaker force| as a fraction of the shaker rating.
    pub shaker_warn: f64,
    pub shaker_abort: f64,
    /// Plant time levitating before the gap levels count (lift-off passes near touchdown), in s.
    pub gap_arm_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            gap_warn: 0.5,
            gap_abort: 0.2,
            current_warn: 0.85,
            current_abort: 0.97,
            accel_warn: 0.7,
            accel_abort: 0.9,
            shaker_warn: 0.85,
            shaker_abort: 0.97,
            gap_arm_s: 1.0,
        }
    }
}

fn level(fraction: f64, warn: f64, abort: f64) -> Level {
    if fraction >= abort {
        Level::Abort
    } else if fraction >= warn {
        Level::Warn
    } else {
        Level::Ok
    }
}

/// Level of a gap (margin fraction: 1 at nominal, 0 at touchdown).
pub fn gap_level(gap_m: f64, limits: &PlantLimits, th: &Thresholds) -> Level {
    let span = limits.nominal_gap_m - limits.touchdown_gap_m;
    let margin = (gap_m - limits.touchdown_gap_m) / span;
    if margin <= th.gap_abort {
        Level::Abort
    } else if margin <= th.gap_warn {
        Level::Warn
    } else {
        Level::Ok
    }
}

/// Level of a coil current.
pub fn current_level(current_a: f64, limits: &PlantLimits, th: &Thresholds) -> Level {
    level(
        current_a.abs() / limits.coil_current_a,
        th.current_warn,
        th.current_abort,
    )
}

/// Every reading of a block near a limit. `gaps_armed`: the housing has floated long enough for
/// the gap levels to mean something.
pub fn assess(
    s: &BlockSummary,
    limits: &PlantLimits,
    th: &Thresholds,
    gaps_armed: bool,
) -> Vec<Alarm> {
    let mut out = Vec::new();
    let mut push = |lvl: Level, text: String| {
        if lvl != Level::Ok {
            out.push(Alarm { level: lvl, text });
        }
    };
    if gaps_armed {
        for (k, g) in s.gap_min_m.iter().enumerate() {
            let name = (b'A' + k as u8) as char;
            push(
                gap_level(*g, limits, th),
                format!("gap {name} {:.3} mm near touchdown", g * 1e3),
            );
        }
    }
    let (i, peak) = s
        .coil_peak_a
        .iter()
        .copied()
        .enumerate()
        .fold((0, 0.0), |acc, (i, v)| if v > acc.1 { (i, v) } else { acc });
    let mut lvl = current_level(peak, limits, th);
    if s.flags.has(StatusFlags::CURRENT_SATURATED) {
        lvl = Level::Abort;
    }
    push(
        lvl,
        format!("coil {} {:.2} A near the limit", coil_name(i), peak),
    );
    let mut lvl = level(
        s.accel_peak_m_s2 / limits.accel_range_m_s2,
        th.accel_warn,
        th.accel_abort,
    );
    if s.flags.has(StatusFlags::ACCEL_CLIPPED) {
        lvl = Level::Abort;
    }
    push(
        lvl,
        format!("acceleration {:.0} m/s² near the range", s.accel_peak_m_s2),
    );
    push(
        level(
            s.shaker_peak_n / limits.shaker_force_n,
            th.shaker_warn,
            th.shaker_abort,
        ),
        format!("shaker force {:.0} N near the limit", s.shaker_peak_n),
    );
    out
}

/// "At", "Ab", "Bt", … for coil index 0..8.
pub fn coil_name(i: usize) -> String {
    let pair = (b'A' + (i / 2) as u8) as char;
    format!("{pair}{}", if i.is_multiple_of(2) { 't' } else { 'b' })
}

fn shakers_on(s: &ShakerSettings) -> bool {
    s.excitation_amplitude_n != 0.0 || s.static_n != 0.0 || s.cancellation_amplitude_n != 0.0
}

/// The console's whole state.
#[derive(Debug, Clone)]
pub struct App {
    pub now_ms: u64,
    pub dirty: bool,
    pub quit: bool,
    pub conn: Conn,
    /// Name of the plant chosen (connected or being connected to).
    pub plant_name: Option<String>,
    pub info: Option<PlantInfo>,
    pub lease: bool,
    /// The bearing, when the console started this simulation itself.
    pub sim_bearing: Option<Bearing>,
    pub last: Option<BlockSummary>,
    pub last_block_ms: u64,
    /// (arrival ms, first sample) of recent blocks, for the real-time factor.
    arrivals: VecDeque<(u64, u64)>,
    pub rtf: Option<f64>,
    pub trace: Ring,
    pub sync_accel_m_s2: Option<f64>,
    pub dropped: u64,
    /// Plant sample at which the housing was last seen to start levitating.
    levitating_since: Option<u64>,
    pub engine: EngineView,
    /// The last influence matrix seen (the engine shows one only while adapting).
    pub influence: Option<InfluenceView>,
    pub point: TestPoint,
    pub mode: Mode,
    pub thresholds: Thresholds,
    pub alarms: Vec<Alarm>,
    /// An abort level was reached: the adaptive loop is stopped until the operator re-arms.
    pub latched: Option<String>,
    /// What was identified belongs to another plant instance.
    pub stale: Option<String>,
    pub overlay: Overlay,
    pub log: VecDeque<LogEntry>,
}

impl Default for App {
    fn default() -> Self {
        App::new()
    }
}

impl App {
    pub fn new() -> Self {
        let point = default_point();
        App {
            now_ms: 0,
            dirty: true,
            quit: false,
            conn: Conn::None,
            plant_name: None,
            info: None,
            lease: false,
            sim_bearing: None,
            last: None,
            last_block_ms: 0,
            arrivals: VecDeque::new(),
            rtf: None,
            trace: Ring::new(TRACE_LEN),
            sync_accel_m_s2: None,
            dropped: 0,
            levitating_since: None,
            engine: EngineView::idle(point, Mode::Manual),
            influence: None,
            point,
            mode: Mode::Manual,
            thresholds: Thresholds::default(),
            alarms: Vec::new(),
            latched: None,
            stale: None,
            overlay: Overlay::None,
            log: VecDeque::new(),
        }
    }

    pub fn log(&mut self, level: Level, text: impl Into<String>) {
        if self.log.len() == LOG_LEN {
            self.log.pop_front();
        }
        self.log.push_back(LogEntry {
            at_ms: self.now_ms,
            level,
            text: text.into(),
        });
    }

    /// Whether the housing levitates (as the last block says).
    pub fn levitating(&self) -> bool {
        self.last
            .as_ref()
            .is_some_and(|b| b.flags.has(StatusFlags::LEVITATING))
    }

    /// Whether commands can be sent now; otherwise why not.
    fn can_command(&self) -> Result<(), String> {
        match &self.conn {
            Conn::Live if self.lease => Ok(()),
            Conn::Live => Err("this console only observes (another one holds the lease)".into()),
            Conn::Lost(_) => Err("the plant is lost".into()),
            Conn::Connecting(_) => Err("still connecting".into()),
            Conn::None => Err("no plant".into()),
        }
    }

    fn refuse(&mut self, what: &str, why: String) -> Vec<Effect> {
        self.log(Level::Warn, format!("{what}: {why}"));
        vec![]
    }

    fn all_stop(&mut self, why: &'static str) -> Vec<Effect> {
        self.log(Level::Warn, format!("ALL-STOP ({why})"));
        vec![Effect::AllStop(why)]
    }
}

/// Handles one message; returns what the shell must do.
pub fn update(app: &mut App, msg: Msg) -> Vec<Effect> {
    if !matches!(msg, Msg::Tick { .. }) {
        app.dirty = true;
    }
    match msg {
        Msg::Tick { now_ms } => {
            app.now_ms = now_ms;
            if app.conn == Conn::Live && app.last.is_some() {
                let silent = now_ms.saturating_sub(app.last_block_ms);
                if silent > STALL_MS {
                    let why = format!("no block for {:.1} s", silent as f64 / 1e3);
                    app.log(Level::Abort, format!("plant lost: {why}"));
                    app.conn = Conn::Lost(why);
                    app.dirty = true;
                }
            }
            // Live panels change with every block; the frame rate bounds the redraws.
            if app.conn == Conn::Live {
                app.dirty = true;
            }
            vec![]
        }
        Msg::Resize => vec![],
        Msg::Key(k) => key(app, k),
        Msg::Connecting(name) => {
            app.log(Level::Ok, format!("connecting to '{name}'"));
            app.plant_name = Some(name.clone());
            app.conn = Conn::Connecting(name);
            vec![]
        }
        Msg::Connected {
            info,
            lease,
            sim_bearing,
        } => {
            app.log(
                Level::Ok,
                format!(
                    "connected to '{}' ({}, {:.0} Hz){}",
                    info.name,
                    info.kind,
                    info.sample_rate_hz,
                    if lease { ", lease held" } else { ", observing" }
                ),
            );
            app.plant_name = Some(info.name.clone());
            app.info = Some(info);
            app.lease = lease;
            app.sim_bearing = sim_bearing;
            app.conn = Conn::Live;
            app.last = None;
            app.arrivals.clear();
            app.rtf = None;
            app.trace = Ring::new(TRACE_LEN);
            app.sync_accel_m_s2 = None;
            app.levitating_since = None;
            app.influence = None;
            app.stale = None;
            app.alarms.clear();
            app.last_block_ms = app.now_ms;
            app.engine = EngineView::idle(app.point, app.mode);
            vec![]
        }
        Msg::ConnectFailed(why) => {
            app.log(Level::Abort, format!("cannot connect: {why}"));
            app.conn = Conn::Lost(why);
            vec![]
        }
        Msg::Block(s) => block(app, *s),
        Msg::Engine(view) => {
            let view = *view;
            if view.stage != app.engine.stage {
                app.log(Level::Ok, format!("stage {}", view.stage.label()));
                if view.stage == Stage::Report
                    && let Some(f) = &view.force
                {
                    let truth = f
                        .truth
                        .map(|(a, p)| format!(", true {a:.2} N {p:+.2}°"))
                        .unwrap_or_default();
                    app.log(
                        Level::Ok,
                        format!(
                            "report: identified {:.2} N {:+.2}°{truth}",
                            f.identified_n, f.identified_deg
                        ),
                    );
                }
                if let (Stage::Aborted, Some((_, Some(r)))) = (view.stage, &view.result) {
                    app.log(Level::Warn, format!("run ended: {r}"));
                }
            }
            if view.holding && !app.engine.holding {
                app.log(
                    Level::Ok,
                    format!("{} measured: n for next", view.stage.label()),
                );
            }
            if view.influence.is_some() {
                app.influence = view.influence.clone();
            }
            if view.stage == Stage::Settle {
                app.influence = None;
            }
            app.mode = view.mode;
            app.engine = view;
            vec![]
        }
        Msg::Ack {
            what,
            accepted,
            reason,
            effective_sample,
        } => {
            if accepted {
                app.log(Level::Ok, format!("{what}: ack @{effective_sample}"));
            } else {
                app.log(Level::Warn, format!("{what}: REFUSED: {reason}"));
            }
            vec![]
        }
        Msg::PlantLost(why) => {
            if !matches!(app.conn, Conn::Lost(_)) {
                app.log(Level::Abort, format!("plant lost: {why}"));
            }
            app.conn = Conn::Lost(why);
            vec![]
        }
        Msg::Reconnected(why) => {
            app.log(Level::Warn, format!("plant reconnected: {why}"));
            app.log(
                Level::Warn,
                "T̂ and shaker settings are stale: run aborted, a fresh identification is required",
            );
            app.conn = Conn::Live;
            app.last_block_ms = app.now_ms;
            app.influence = None;
            app.stale = Some("plant reconnected: a fresh identification is required".into());
            vec![Effect::Engine(Action::Abort)]
        }
        Msg::PlantList(list) => {
            if let Overlay::Picker { entries, selected } = &mut app.overlay {
                if let Ok(l) = &list
                    && let Some(cur) = &app.plant_name
                {
                    *selected = l.iter().position(|e| &e.name == cur).unwrap_or(0);
                }
                *entries = Some(list);
            }
            vec![]
        }
        Msg::Log(text) => {
            app.log(Level::Ok, text);
            vec![]
        }
        Msg::Shutdown(sig) => {
            app.log(Level::Abort, format!("{sig}: all-stop and leave"));
            app.quit = true;
            vec![Effect::AllStop(sig), Effect::Quit]
        }
        Msg::TerminalLost(why) => {
            app.quit = true;
            let _ = why;
            vec![Effect::AllStop("terminal lost"), Effect::Quit]
        }
    }
}

fn block(app: &mut App, s: BlockSummary) -> Vec<Effect> {
    if app.conn != Conn::Live && matches!(app.conn, Conn::Lost(_)) {
        app.log(Level::Ok, "plant is back: blocks arrive again");
    }
    app.conn = Conn::Live;
    app.last_block_ms = s.arrived_ms.max(app.now_ms);
    app.lease = s.lease;
    app.dropped += s.dropped;
    // Real-time factor over the last second of arrivals.
    app.arrivals.push_back((s.arrived_ms, s.first_sample));
    while app
        .arrivals
        .front()
        .is_some_and(|(t, _)| s.arrived_ms.saturating_sub(*t) > 1000)
    {
        app.arrivals.pop_front();
    }
    if let (Some((t0, n0)), Some((t1, n1))) = (app.arrivals.front(), app.arrivals.back())
        && t1 - t0 >= 200
        && n1 > n0
    {
        app.rtf = Some((n1 - n0) as f64 / s.sample_rate_hz / ((t1 - t0) as f64 / 1e3));
    }
    for &a in &s.accel_m_s2 {
        app.trace.push(a);
    }
    if s.sync_accel_m_s2.is_some() {
        app.sync_accel_m_s2 = s.sync_accel_m_s2;
    }
    let lev = s.flags.has(StatusFlags::LEVITATING) && !s.flags.has(StatusFlags::TOUCHDOWN);
    if lev {
        app.levitating_since.get_or_insert(s.first_sample);
    } else {
        app.levitating_since = None;
    }
    let mut effects = vec![];
    if let Some(info) = &app.info {
        let armed = app.levitating_since.is_some_and(|n0| {
            s.first_sample.saturating_sub(n0) as f64 / s.sample_rate_hz >= app.thresholds.gap_arm_s
        });
        let alarms = assess(&s, &info.limits, &app.thresholds, armed);
        let active = app.engine.running() || shakers_on(&s.settings);
        if let Some(a) = alarms.iter().find(|a| a.level == Level::Abort)
            && active
            && app.latched.is_none()
        {
            let text = format!("ABORT: {}", a.text);
            app.log(Level::Abort, text.clone());
            app.latched = Some(text);
            effects.push(Effect::Engine(Action::Abort));
        }
        for a in &alarms {
            if !app.alarms.iter().any(|b| {
                b.text.split_whitespace().next() == a.text.split_whitespace().next()
                    && b.level >= a.level
            }) && a.level == Level::Warn
            {
                app.log(Level::Warn, format!("warning: {}", a.text));
            }
        }
        app.alarms = alarms;
    }
    app.last = Some(s);
    effects
}

fn is_ctrl_c(k: &KeyEvent) -> bool {
    k.modifiers.contains(KeyModifiers::CONTROL) && matches!(k.code, KeyCode::Char('c'))
}

fn key(app: &mut App, k: KeyEvent) -> Vec<Effect> {
    // All-stop first: in every screen and dialog, never confirmed.
    if is_ctrl_c(&k) || matches!(k.code, KeyCode::Char('x') | KeyCode::Char('X')) {
        if matches!(app.overlay, Overlay::Confirm(_)) {
            app.overlay = Overlay::None;
        }
        return app.all_stop("operator");
    }
    match std::mem::replace(&mut app.overlay, Overlay::None) {
        Overlay::None => main_key(app, k),
        Overlay::Help => {
            if !matches!(
                k.code,
                KeyCode::Char('?') | KeyCode::Esc | KeyCode::Char('q') | KeyCode::Enter
            ) {
                app.overlay = Overlay::Help;
            }
            vec![]
        }
        Overlay::Confirm(p) => {
            if k.code != KeyCode::Char('y') {
                app.log(Level::Ok, "cancelled");
                return vec![];
            }
            match p {
                Pending::Start => {
                    if let Err(why) = start_allowed(app) {
                        return app.refuse("start", why);
                    }
                    app.stale = None;
                    app.log(
                        Level::Ok,
                        format!(
                            "start at {:.0} rad/s, {:.0} N, static {:.0} N ({})",
                            app.point.freq_rad_s,
                            app.point.excitation_n,
                            app.point.static_n,
                            mode_name(app.mode)
                        ),
                    );
                    vec![Effect::Engine(Action::Start)]
                }
                Pending::Switch(name) => {
                    app.log(Level::Ok, format!("switching to '{name}'"));
                    app.conn = Conn::Connecting(name.clone());
                    app.plant_name = Some(name.clone());
                    app.last = None;
                    vec![Effect::AllStop("plant switch"), Effect::Connect(name)]
                }
            }
        }
        Overlay::Form(f) => form_key(app, f, k),
        Overlay::Picker { entries, selected } => picker_key(app, entries, selected, k),
    }
}

pub fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Manual => "manual",
        Mode::Auto => "auto",
    }
}

fn start_allowed(app: &App) -> Result<(), String> {
    app.can_command()?;
    if let Some(l) = &app.latched {
        return Err(format!("{l}; press a to re-arm"));
    }
    if app.engine.running() {
        return Err("a run is going on".into());
    }
    Ok(())
}

fn main_key(app: &mut App, k: KeyEvent) -> Vec<Effect> {
    let KeyCode::Char(c) = k.code else {
        return vec![];
    };
    match c {
        'q' => {
            app.log(Level::Ok, "quit");
            app.quit = true;
            vec![Effect::AllStop("quit"), Effect::Quit]
        }
        '?' => {
            app.overlay = Overlay::Help;
            vec![]
        }
        'l' => {
            if let Err(why) = app.can_command() {
                return app.refuse("levitate", why);
            }
            if app.levitating() {
                if app.engine.running() {
                    return app.refuse("land", "a run is going on: all-stop (x) first".into());
                }
                app.log(Level::Ok, "land");
                vec![
                    Effect::Command(CommandKind::AllStop),
                    Effect::Command(CommandKind::Levitate { on: false }),
                ]
            } else {
                app.log(Level::Ok, "levitate");
                vec![Effect::Command(CommandKind::Levitate { on: true })]
            }
        }
        't' => {
            if app.engine.running() {
                return app.refuse(
                    "test point",
                    "it changes between runs: all-stop (x) first".into(),
                );
            }
            app.overlay = Overlay::Form(Form {
                freq: fmt_num(app.point.freq_rad_s),
                force: fmt_num(app.point.excitation_n),
                static_n: fmt_num(app.point.static_n),
                bearing: app.sim_bearing,
                focus: Field::Freq,
                fresh: true,
                error: None,
            });
            vec![]
        }
        's' => match start_allowed(app) {
            Ok(()) => {
                app.overlay = Overlay::Confirm(Pending::Start);
                vec![]
            }
            Err(why) => app.refuse("start", why),
        },
        'n' => {
            if let Some(l) = app.latched.clone() {
                return app.refuse("next", format!("{l}; press a to re-arm"));
            }
            if !app.engine.holding {
                return app.refuse("next", "the stage is still measuring".into());
            }
            app.log(Level::Ok, "next stage");
            vec![Effect::Engine(Action::Next)]
        }
        'm' => {
            app.mode = match app.mode {
                Mode::Manual => Mode::Auto,
                Mode::Auto => Mode::Manual,
            };
            app.log(Level::Ok, format!("mode {}", mode_name(app.mode)));
            vec![Effect::Engine(Action::SetMode(app.mode))]
        }
        'i' => {
            if let Some(l) = app.latched.clone() {
                return app.refuse("re-identify", format!("{l}; press a to re-arm"));
            }
            if let Err(why) = app.can_command() {
                return app.refuse("re-identify", why);
            }
            if !matches!(app.engine.stage, Stage::Adapt { .. } | Stage::Report) {
                return app.refuse("re-identify", "only while adapting or at the report".into());
            }
            app.log(Level::Ok, "re-identify");
            vec![Effect::Engine(Action::Reidentify)]
        }
        'p' => {
            app.overlay = Overlay::Picker {
                entries: None,
                selected: 0,
            };
            vec![Effect::ListPlants]
        }
        'a' => {
            if app.latched.take().is_some() {
                app.log(Level::Ok, "re-armed");
            }
            vec![]
        }
        _ => vec![],
    }
}

fn fmt_num(x: f64) -> String {
    if x.fract() == 0.0 {
        format!("{x:.0}")
    } else {
        format!("{x}")
    }
}

fn form_key(app: &mut App, mut f: Form, k: KeyEvent) -> Vec<Effect> {
    match k.code {
        KeyCode::Esc => {
            app.log(Level::Ok, "test point unchanged");
            return vec![];
        }
        KeyCode::Tab | KeyCode::Down => f.step_focus(1),
        KeyCode::BackTab | KeyCode::Up => f.step_focus(-1),
        KeyCode::Backspace => {
            f.fresh = false;
            if let Some(t) = f.text_mut() {
                t.pop();
            }
        }
        KeyCode::Left | KeyCode::Right | KeyCode::Char(' ') if f.focus == Field::Bearing => {
            f.bearing = f.bearing.map(Bearing::other);
        }
        KeyCode::Char(c) if c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' => {
            let fresh = std::mem::replace(&mut f.fresh, false);
            if let Some(t) = f.text_mut() {
                if fresh {
                    t.clear();
                }
                if t.len() < 12 {
                    t.push(c);
                }
            }
        }
        KeyCode::Enter => match parse_form(app, &f) {
            Ok(point) => {
                app.point = point;
                app.log(
                    Level::Ok,
                    format!(
                        "test point {:.0} rad/s, {:.0} N, static {:.0} N",
                        point.freq_rad_s, point.excitation_n, point.static_n
                    ),
                );
                let mut out = vec![Effect::Engine(Action::SetTestPoint(point))];
                if let (Some(b), Some(old)) = (f.bearing, app.sim_bearing)
                    && b != old
                {
                    app.log(
                        Level::Ok,
                        format!("restarting the simulation with the {} bearing", b.name()),
                    );
                    out.push(Effect::RestartSim(b));
                }
                return out;
            }
            Err(e) => f.error = Some(e),
        },
        _ => {}
    }
    app.overlay = Overlay::Form(f);
    vec![]
}

fn parse_form(app: &App, f: &Form) -> Result<TestPoint, String> {
    let num = |s: &str, what: &str| -> Result<f64, String> {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{what} '{s}' is not a number"))
    };
    let freq = num(&f.freq, "frequency")?;
    let force = num(&f.force, "force")?;
    let st = num(&f.static_n, "static load")?;
    let rate = app.info.as_ref().map_or(10_000.0, |i| i.sample_rate_hz);
    if let Err(e) = SyncWindow::default().length(freq, rate) {
        return Err(e.to_string());
    }
    let limit = app
        .info
        .as_ref()
        .map_or(f64::INFINITY, |i| i.limits.shaker_force_n);
    if !(0.0..=limit).contains(&force) {
        return Err(format!(
            "force '{force}' N must be between 0 and {limit:.0} N"
        ));
    }
    if !(0.0..=limit).contains(&st) {
        return Err(format!(
            "static load '{st}' N must be between 0 and {limit:.0} N"
        ));
    }
    Ok(TestPoint {
        freq_rad_s: freq,
        excitation_n: force,
        excitation_phase_deg: app.point.excitation_phase_deg,
        static_n: st,
    })
}

fn picker_key(
    app: &mut App,
    entries: Option<Result<Vec<PlantEntry>, String>>,
    mut selected: usize,
    k: KeyEvent,
) -> Vec<Effect> {
    let n = match &entries {
        Some(Ok(l)) => l.len(),
        _ => 0,
    };
    let mut choose = None;
    match k.code {
        KeyCode::Esc | KeyCode::Char('q') => return vec![],
        KeyCode::Down | KeyCode::Char('j') if n > 0 => selected = (selected + 1) % n,
        KeyCode::Up | KeyCode::Char('k') if n > 0 => selected = (selected + n - 1) % n,
        KeyCode::Char('r') => {
            app.overlay = Overlay::Picker {
                entries: None,
                selected,
            };
            return vec![Effect::ListPlants];
        }
        KeyCode::Char(c @ '1'..='9') if (c as usize - '1' as usize) < n => {
            selected = c as usize - '1' as usize;
            choose = Some(selected);
        }
        KeyCode::Enter if n > 0 => choose = Some(selected),
        _ => {}
    }
    if let (Some(i), Some(Ok(list))) = (choose, &entries) {
        let name = list[i].name.clone();
        if Some(&name) == app.plant_name.as_ref() && app.conn == Conn::Live {
            app.log(Level::Ok, format!("already on '{name}'"));
            return vec![];
        }
        app.overlay = Overlay::Confirm(Pending::Switch(name));
        return vec![];
    }
    app.overlay = Overlay::Picker { entries, selected };
    vec![]
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use alc_plant::PlantKind;
    use alc_plant::ipc::Pace;

    pub fn key_msg(c: char) -> Msg {
        Msg::Key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE))
    }

    pub fn code(c: KeyCode) -> Msg {
        Msg::Key(KeyEvent::new(c, KeyModifiers::NONE))
    }

    pub fn info() -> PlantInfo {
        PlantInfo {
            name: "sim-1".into(),
            kind: PlantKind::Sim,
            sample_rate_hz: 10_000.0,
            accelerometers: 1,
            has_truth: true,
            limits: PlantLimits {
                shaker_force_n: 1000.0,
                coil_current_a: 8.0,
                nominal_gap_m: 5e-4,
                touchdown_gap_m: 1.5e-4,
                accel_range_m_s2: 491.0,
                housing_mass_kg: 20.87,
                freq_min_rad_s: 10.0,
                freq_max_rad_s: 15_707.963_267_948_966,
                static_min_n: 0.0,
                static_max_n: 1000.0,
                design_preload_n: 175.0,
            },
        }
    }

    pub fn summary(n: u64, levitating: bool) -> BlockSummary {
        let mut flags = StatusFlags::default();
        if levitating {
            flags.set(StatusFlags::LEVITATING);
        }
        flags.set(StatusFlags::TRUTH_VALID);
        BlockSummary {
            arrived_ms: n * 10,
            seq: n,
            first_sample: n * 100,
            sample_rate_hz: 10_000.0,
            flags,
            settings: ShakerSettings::default(),
            gap_m: [5e-4, 4.9e-4, 5.1e-4, 5e-4],
            gap_min_m: [4.9e-4, 4.8e-4, 5e-4, 4.9e-4],
            coil_a: [4.0, 3.0, 4.1, 2.9, 4.0, 3.0, 3.9, 3.1],
            coil_peak_a: [4.2, 3.2, 4.3, 3.0, 4.1, 3.1, 4.0, 3.2],
            accel_m_s2: (0..100)
                .map(|i| 2.0 * ((n * 100 + i) as f64 * 650.0 / 1e4).cos())
                .collect(),
            accel_peak_m_s2: 2.0,
            shaker_peak_n: 0.0,
            sync_accel_m_s2: Some(2.0),
            lease: true,
            dropped: 0,
        }
    }

    /// A console connected to a live, levitating sim.
    pub fn live() -> App {
        let mut app = App::new();
        update(&mut app, Msg::Connecting("sim-1".into()));
        update(
            &mut app,
            Msg::Connected {
                info: info(),
                lease: true,
                sim_bearing: Some(Bearing::Soft),
            },
        );
        for n in 0..30 {
            update(&mut app, Msg::Block(Box::new(summary(n, true))));
        }
        app
    }

    fn entry(name: &str) -> PlantEntry {
        PlantEntry {
            name: name.into(),
            kind: PlantKind::Sim,
            sample_rate_hz: 1e4,
            pace: Pace::Realtime,
            controlled: false,
            pid: 1,
        }
    }

    fn running(app: &mut App, stage: Stage, holding: bool) {
        let mut v = EngineView::idle(app.point, app.mode);
        v.stage = stage;
        v.holding = holding;
        update(app, Msg::Engine(Box::new(v)));
    }

    #[test]
    fn start_asks_and_only_y_confirms() {
        let mut app = live();
        assert!(update(&mut app, key_msg('s')).is_empty());
        assert_eq!(app.overlay, Overlay::Confirm(Pending::Start));
        assert!(update(&mut app, key_msg('n')).is_empty());
        assert_eq!(app.overlay, Overlay::None);
        update(&mut app, key_msg('s'));
        assert_eq!(
            update(&mut app, key_msg('y')),
            vec![Effect::Engine(Action::Start)]
        );
    }

    #[test]
    fn start_is_refused_without_lease_or_plant_or_during_a_run() {
        let mut app = App::new();
        assert!(update(&mut app, key_msg('s')).is_empty());
        assert_eq!(app.overlay, Overlay::None);
        let mut app = live();
        let mut s = summary(31, true);
        s.lease = false;
        update(&mut app, Msg::Block(Box::new(s)));
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(app.log.back().unwrap().text.contains("observes"));
        let mut app = live();
        running(&mut app, Stage::Settle, false);
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::None);
    }

    #[test]
    fn all_stop_works_everywhere_and_is_never_confirmed() {
        let ctrl_c = Msg::Key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL));
        for open in [key_msg('s'), key_msg('?'), key_msg('t'), key_msg('p')] {
            let mut app = live();
            update(&mut app, open);
            assert_eq!(
                update(&mut app, key_msg('x')),
                vec![Effect::AllStop("operator")]
            );
            assert_eq!(
                update(&mut app, ctrl_c.clone()),
                vec![Effect::AllStop("operator")]
            );
        }
        // Even with no plant: the shell decides what there is to stop.
        let mut app = App::new();
        assert_eq!(update(&mut app, ctrl_c), vec![Effect::AllStop("operator")]);
        assert!(!app.quit);
    }

    #[test]
    fn next_steps_only_when_holding() {
        let mut app = live();
        running(&mut app, Stage::Uncontrolled, false);
        assert!(update(&mut app, key_msg('n')).is_empty());
        running(&mut app, Stage::Uncontrolled, true);
        assert_eq!(
            update(&mut app, key_msg('n')),
            vec![Effect::Engine(Action::Next)]
        );
    }

    #[test]
    fn mode_toggles_between_manual_and_auto() {
        let mut app = live();
        assert_eq!(
            update(&mut app, key_msg('m')),
            vec![Effect::Engine(Action::SetMode(Mode::Auto))]
        );
        assert_eq!(
            update(&mut app, key_msg('m')),
            vec![Effect::Engine(Action::SetMode(Mode::Manual))]
        );
    }

    #[test]
    fn reidentify_only_while_adapting_or_at_the_report() {
        let mut app = live();
        assert!(update(&mut app, key_msg('i')).is_empty());
        running(&mut app, Stage::Adapt { iteration: 1 }, false);
        assert_eq!(
            update(&mut app, key_msg('i')),
            vec![Effect::Engine(Action::Reidentify)]
        );
        running(&mut app, Stage::Report, false);
        assert_eq!(
            update(&mut app, key_msg('i')),
            vec![Effect::Engine(Action::Reidentify)]
        );
    }

    #[test]
    fn levitate_toggles_and_landing_stops_the_shakers_first() {
        let mut app = live();
        assert_eq!(
            update(&mut app, key_msg('l')),
            vec![
                Effect::Command(CommandKind::AllStop),
                Effect::Command(CommandKind::Levitate { on: false })
            ]
        );
        update(&mut app, Msg::Block(Box::new(summary(31, false))));
        assert_eq!(
            update(&mut app, key_msg('l')),
            vec![Effect::Command(CommandKind::Levitate { on: true })]
        );
        update(&mut app, Msg::Block(Box::new(summary(32, true))));
        running(&mut app, Stage::Settle, false);
        assert!(update(&mut app, key_msg('l')).is_empty());
    }

    #[test]
    fn the_form_sets_the_test_point() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        for c in "440".chars() {
            update(&mut app, key_msg(c));
        }
        update(&mut app, code(KeyCode::Tab));
        for c in "50".chars() {
            update(&mut app, key_msg(c));
        }
        update(&mut app, code(KeyCode::Tab));
        update(&mut app, code(KeyCode::Backspace));
        update(&mut app, key_msg('0'));
        let fx = update(&mut app, code(KeyCode::Enter));
        let p = TestPoint {
            freq_rad_s: 440.0,
            excitation_n: 50.0,
            excitation_phase_deg: 0.0,
            static_n: 170.0,
        };
        assert_eq!(fx, vec![Effect::Engine(Action::SetTestPoint(p))]);
        assert_eq!(app.overlay, Overlay::None);
        assert_eq!(app.point, p);
    }

    #[test]
    fn the_form_refuses_bad_values_and_esc_cancels() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        update(&mut app, key_msg('-'));
        update(&mut app, key_msg('5'));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        let Overlay::Form(f) = &app.overlay else {
            panic!("form closed")
        };
        assert!(
            f.error.as_ref().unwrap().contains("frequency"),
            "{:?}",
            f.error
        );
        update(&mut app, code(KeyCode::Tab));
        update(&mut app, key_msg('5'));
        update(&mut app, key_msg('0'));
        update(&mut app, key_msg('0'));
        update(&mut app, key_msg('0'));
        update(&mut app, code(KeyCode::BackTab));
        update(&mut app, key_msg('6'));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        let Overlay::Form(f) = &app.overlay else {
            panic!("form closed")
        };
        assert!(
            f.error.as_ref().unwrap().contains("force '5000'"),
            "{:?}",
            f.error
        );
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
        assert_eq!(app.point, default_point());
        // Not during a run.
        running(&mut app, Stage::Settle, false);
        update(&mut app, key_msg('t'));
        assert_eq!(app.overlay, Overlay::None);
    }

    #[test]
    fn changing_the_bearing_restarts_the_console_sim() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        for _ in 0..3 {
            update(&mut app, code(KeyCode::Tab));
        }
        update(&mut app, key_msg(' '));
        let fx = update(&mut app, code(KeyCode::Enter));
        assert_eq!(fx[1], Effect::RestartSim(Bearing::Stiff));
        // A plant the console did not start has no bearing field.
        app.sim_bearing = None;
        update(&mut app, key_msg('t'));
        let Overlay::Form(f) = &app.overlay else {
            panic!()
        };
        assert_eq!(f.bearing, None);
    }

    #[test]
    fn switching_plants_stops_the_old_one_first() {
        let mut app = live();
        assert_eq!(update(&mut app, key_msg('p')), vec![Effect::ListPlants]);
        update(
            &mut app,
            Msg::PlantList(Ok(vec![entry("other"), entry("sim-1")])),
        );
        let Overlay::Picker { selected, .. } = &app.overlay else {
            panic!()
        };
        assert_eq!(*selected, 1, "the current plant is preselected");
        update(&mut app, code(KeyCode::Down));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        assert_eq!(
            app.overlay,
            Overlay::Confirm(Pending::Switch("other".into()))
        );
        assert_eq!(
            update(&mut app, key_msg('y')),
            vec![
                Effect::AllStop("plant switch"),
                Effect::Connect("other".into())
            ]
        );
        assert_eq!(app.conn, Conn::Connecting("other".into()));
        // A digit picks a row directly; the current plant is not switched to again.
        update(&mut app, key_msg('p'));
        update(
            &mut app,
            Msg::PlantList(Ok(vec![entry("other"), entry("sim-1")])),
        );
        update(&mut app, key_msg('2'));
        assert_eq!(
            app.overlay,
            Overlay::Confirm(Pending::Switch("sim-1".into()))
        );
        update(&mut app, key_msg('n'));
        update(&mut app, key_msg('p'));
        update(&mut app, Msg::PlantList(Err("listing failed".into())));
        update(&mut app, code(KeyCode::Enter));
        assert!(matches!(app.overlay, Overlay::Picker { .. }));
        assert_eq!(update(&mut app, key_msg('r')), vec![Effect::ListPlants]);
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
    }

    #[test]
    fn help_opens_and_closes() {
        let mut app = live();
        update(&mut app, key_msg('?'));
        assert_eq!(app.overlay, Overlay::Help);
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::Help);
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
        update(&mut app, key_msg('?'));
        update(&mut app, key_msg('q'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(!app.quit, "q closes help, it does not quit");
    }

    #[test]
    fn quit_stops_first() {
        let mut app = live();
        assert_eq!(
            update(&mut app, key_msg('q')),
            vec![Effect::AllStop("quit"), Effect::Quit]
        );
        assert!(app.quit);
    }

    #[test]
    fn a_signal_stops_and_quits() {
        let mut app = live();
        assert_eq!(
            update(&mut app, Msg::Shutdown("SIGHUP")),
            vec![Effect::AllStop("SIGHUP"), Effect::Quit]
        );
        assert!(app.quit);
        let mut app = live();
        assert_eq!(
            update(&mut app, Msg::TerminalLost("EIO".into())),
            vec![Effect::AllStop("terminal lost"), Effect::Quit]
        );
    }

    #[test]
    fn an_abort_level_stops_the_run_and_latches_until_rearmed() {
        let mut app = live();
        running(&mut app, Stage::Identify { step: 1, of: 2 }, false);
        let mut s = summary(40, true);
        s.coil_peak_a[3] = 7.9;
        assert_eq!(
            update(&mut app, Msg::Block(Box::new(s.clone()))),
            vec![Effect::Engine(Action::Abort)]
        );
        assert!(app.latched.as_ref().unwrap().contains("coil Bb"));
        // Latched: once only, and start/next/re-identify are refused.
        assert!(update(&mut app, Msg::Block(Box::new(s))).is_empty());
        running(&mut app, Stage::Aborted, false);
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(update(&mut app, key_msg('n')).is_empty());
        assert!(update(&mut app, key_msg('i')).is_empty());
        update(&mut app, key_msg('a'));
        assert!(app.latched.is_none());
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::Confirm(Pending::Start));
    }

    #[test]
    fn warning_levels_warn_and_idle_shakers_do_not_abort() {
        let mut app = live();
        let mut s = summary(40, true);
        s.accel_peak_m_s2 = 400.0;
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        assert_eq!(app.alarms[0].level, Level::Warn);
        s.accel_peak_m_s2 = 480.0;
        // Nothing runs and the shakers are off: the level is shown, nothing to abort.
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        assert_eq!(app.alarms[0].level, Level::Abort);
        s.settings.excitation_amplitude_n = 350.0;
        s.shaker_peak_n = 990.0;
        assert_eq!(
            update(&mut app, Msg::Block(Box::new(s))),
            vec![Effect::Engine(Action::Abort)]
        );
        assert!(app.latched.is_some());
    }

    #[test]
    fn gaps_count_only_after_the_housing_has_floated_a_while() {
        let mut app = live();
        running(&mut app, Stage::Settle, false);
        let mut s = summary(40, true);
        s.gap_min_m[2] = 1.6e-4;
        // Floating for 0.05 s only: lift-off passes near touchdown.
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        s.first_sample += 20_000;
        assert_eq!(
            update(&mut app, Msg::Block(Box::new(s))),
            vec![Effect::Engine(Action::Abort)]
        );
        assert!(app.latched.as_ref().unwrap().contains("gap C"));
    }

    #[test]
    fn a_reconnection_aborts_and_asks_for_a_fresh_identification() {
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 2 }, false);
        assert_eq!(
            update(&mut app, Msg::Reconnected("stale".into())),
            vec![Effect::Engine(Action::Abort)]
        );
        assert!(app.stale.is_some());
        let idle = EngineView::idle(app.point, app.mode);
        update(&mut app, Msg::Engine(Box::new(idle)));
        update(&mut app, key_msg('s'));
        update(&mut app, key_msg('y'));
        assert!(app.stale.is_none());
    }

    #[test]
    fn a_silent_plant_is_lost_and_keys_still_work() {
        let mut app = live();
        update(&mut app, Msg::Tick { now_ms: 300 });
        assert_eq!(app.conn, Conn::Live);
        update(
            &mut app,
            Msg::Tick {
                now_ms: 300 + STALL_MS + 100,
            },
        );
        assert!(matches!(app.conn, Conn::Lost(_)));
        update(&mut app, key_msg('?'));
        assert_eq!(app.overlay, Overlay::Help);
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(
            update(&mut app, key_msg('x')),
            vec![Effect::AllStop("operator")]
        );
        update(&mut app, Msg::PlantLost("no block for 200 ms".into()));
        assert!(matches!(app.conn, Conn::Lost(_)));
        update(&mut app, Msg::Block(Box::new(summary(99, true))));
        assert_eq!(app.conn, Conn::Live);
    }

    #[test]
    fn messages_update_the_state() {
        let mut app = App::new();
        let _ = &mut app;
        update(&mut app, Msg::ConnectFailed("no plant named 'z'".into()));
        assert!(matches!(app.conn, Conn::Lost(_)));
        update(&mut app, Msg::Log("sim started".into()));
        update(
            &mut app,
            Msg::Ack {
                what: "Levitate".into(),
                accepted: false,
                reason: "nope".into(),
                effective_sample: 3,
            },
        );
        assert!(app.log.back().unwrap().text.contains("REFUSED: nope"));
        update(&mut app, Msg::Resize);
        assert!(app.dirty);
        let app = live();
        assert!(
            app.rtf.is_some_and(|r| (r - 1.0).abs() < 1e-9),
            "{:?}",
            app.rtf
        );
        assert_eq!(app.trace.len(), TRACE_LEN);
        assert_eq!(app.sync_accel_m_s2, Some(2.0));
    }

    #[test]
    fn the_ring_keeps_the_newest_and_minmax_keeps_a_spike() {
        let mut r = Ring::new(4);
        for i in 0..6 {
            r.push(i as f64);
        }
        assert_eq!(r.iter().collect::<Vec<_>>(), vec![2.0, 3.0, 4.0, 5.0]);
        let mut s = vec![0.0; 1000];
        s[537] = 9.0;
        let mm = minmax(&s, 10);
        assert_eq!(mm.len(), 20);
        assert!(mm.iter().any(|&(_, hi)| hi == 9.0));
    }
}
