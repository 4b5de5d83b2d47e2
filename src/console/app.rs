//! The console's state and its pure core: [`App`], the closed [`Msg`] enum, the [`Effect`]s and
//! [`update`] (The Elm Architecture, guide §2.2).
//!
//! `update` does no I/O and never reads the clock: time arrives as [`Msg::Tick`], the plant as
//! [`Msg::Block`] summaries and [`Msg::Engine`] views, signals as [`Msg::Shutdown`]. So every
//! key and message path is a plain unit test. Keys are read through the keymap
//! ([`keymap::lookup`]); this module carries out the [`Command`] a key gives, the confirm
//! dialog's `y`, and what the form and the picker hand back. It knows nothing of terminals,
//! threads or iceoryx2; it names crossterm only for the key event type.

use std::collections::VecDeque;

use alc_plant::{CommandKind, PlantInfo, StatusFlags};
use crossterm::event::{KeyCode, KeyEvent};

use super::alarms::{Alarm, Level, Thresholds, assess, shakers_on};
use super::form::{Bearing, Form, FormInput};
use super::keymap::{self, Command, Context, KeyState};
use super::picker::{Picker, PickerInput, PlantList};
use super::results::{ExportPrompt, History, HistoryInput, HistoryView, PromptInput, ResultRow};
use super::ring::Ring;
use super::summary::{BlockSummary, EngineView, InfluenceView};
use alc_engine::sequence::{AbortCause, Action, Mode, Stage, TestPoint};

/// Capacity of the acceleration trace, in samples (0.2 s at 10 kHz).
pub const TRACE_LEN: usize = 2048;
/// Entries kept in the event log.
pub const LOG_LEN: usize = 200;
/// Entries one PgUp/PgDn scrolls the event log by.
pub const LOG_PAGE: usize = 3;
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
    PlantList(PlantList),
    /// A line for the event log from the shell.
    Log(String),
    /// A signal asks the console to leave (the signal thread has all-stopped already).
    Shutdown(&'static str),
    /// The terminal is gone (a draw or read failed).
    TerminalLost(String),
    /// A run ended (reached its report or was aborted); the shell has saved it.
    RunEnded(Box<ResultRow>),
    /// The export into `dir` wrote `files`, or failed (`error`, in full).
    Exported {
        dir: std::path::PathBuf,
        files: Vec<std::path::PathBuf>,
        error: Option<String>,
    },
    /// Blocks the plant sent that this console did not get (the transport's count).
    Missed {
        missed: u64,
        plant_late: u64,
    },
    /// Who runs the connected plant, as it publishes it (`None`: it does not say).
    About(Option<alc_plant::ipc::PlantAbout>),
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
    /// End the run for an alarm (naming its trigger) or a plant that is gone; the engine sends
    /// the all-stop for an alarm and nothing to a plant that is gone.
    Abort(AbortCause),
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
    /// Write the session's report into this directory (answered by [`Msg::Exported`]).
    Export(std::path::PathBuf),
    /// Take the control lease of the connected plant over (its holder must be gone).
    TakeLease,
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
    /// Quit during a run (the run was all-stopped when `q` was pressed).
    Quit,
    /// Take the lease over.
    TakeLease,
}

/// The overlay on top of the panels, if any.
#[derive(Debug, Clone, PartialEq)]
pub enum Overlay {
    None,
    Help,
    Confirm(Pending),
    Form(Form),
    Picker(Picker),
    /// The report of this run (an index into `App::results.rows`).
    Report(usize),
    History(HistoryView),
    Export(ExportPrompt),
}

impl Overlay {
    /// Where keys are read while this overlay is up.
    pub fn context(&self) -> Context {
        match self {
            Overlay::None => Context::Main,
            Overlay::Help => Context::Help,
            Overlay::Confirm(_) => Context::Confirm,
            Overlay::Form(_) => Context::Form,
            Overlay::Picker(_) => Context::Picker,
            Overlay::Report(_) => Context::Report,
            Overlay::History(_) => Context::History,
            Overlay::Export(_) => Context::Export,
        }
    }
}

/// The confirm dialog's keys, as its last line shows them.
pub const CONFIRM_HINT: &str = "y confirms, any other key cancels";

/// The key that confirms a pending action; any other cancels it.
const CONFIRM_KEY: KeyCode = KeyCode::Char('y');

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Console time, in milliseconds since start.
    pub at_ms: u64,
    pub level: Level,
    pub text: String,
}

/// Why an operator command is refused; logged as `<what>: <why>`, nothing is sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error(
        "this console only observes (another one holds the lease; T takes it over from a console that is gone)"
    )]
    Observing,
    #[error("observe mode (--observe): this console never commands the plant")]
    ObserveMode,
    #[error("the plant is lost")]
    PlantLost,
    #[error("still connecting")]
    Connecting,
    #[error("no plant")]
    NoPlant,
    /// An abort level latched (the text says which).
    #[error("{0}; press a to re-arm")]
    Latched(String),
    #[error("a run is going on")]
    Running,
    #[error("a run is going on: all-stop (x) first")]
    RunningLand,
    #[error("it changes between runs: all-stop (x) first")]
    PointBetweenRuns,
    #[error("the stage is still measuring")]
    Measuring,
    #[error("only while adapting or at the report")]
    NotAdapting,
    #[error("no run has ended in this session yet")]
    NoRun,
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
    /// The controller-link bits (`CONTROLLER_SILENT`, `CONTROLLER_RESTARTED`) of the last block,
    /// so that each change is logged once.
    link_flags: u32,
    pub overlay: Overlay,
    pub log: VecDeque<LogEntry>,
    /// Every run of the session, across plant switches (the shell names the session).
    pub results: History,
    /// Observe mode (`--observe`): connected without the lease, every command key refused.
    pub observe: bool,
    /// The operator's user name (the shell sets it): a plant another user started is named
    /// so before a switch to it.
    pub user: String,
    /// What the confirm of a plant switch warns of (another user's plant, a held lease).
    pub switch_warning: Option<String>,
    /// How many entries of the event log are scrolled past (0: the newest is at the bottom).
    pub log_scroll: usize,
    /// Blocks the plant sent that this console missed, since the connection.
    pub missed: u64,
    /// Blocks the plant published late since it started (its own count, from its blocks).
    pub plant_late: u64,
    /// Who runs the connected plant and what it serves.
    pub about: Option<alc_plant::ipc::PlantAbout>,
    /// Plant sample at which the engine's current stage began (as far as the console saw).
    pub stage_since: Option<u64>,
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
            link_flags: 0,
            overlay: Overlay::None,
            log: VecDeque::new(),
            results: History::default(),
            observe: false,
            user: String::new(),
            switch_warning: None,
            log_scroll: 0,
            missed: 0,
            plant_late: 0,
            about: None,
            stage_since: None,
        }
    }

    pub fn log(&mut self, level: Level, text: impl Into<String>) {
        if self.log.len() == LOG_LEN {
            self.log.pop_front();
        } else if self.log_scroll > 0 {
            // Scrolled back, the view stays on the entries it shows.
            self.log_scroll += 1;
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

    /// What the keymap looks at: the footer follows it.
    pub fn key_state(&self) -> KeyState {
        KeyState {
            stage: self.engine.stage,
            running: self.engine.running(),
            holding: self.engine.holding,
            latched: self.latched.is_some(),
            levitating: self.levitating(),
            mode: self.mode,
        }
    }

    /// Whether commands can be sent now; otherwise why not.
    fn can_command(&self) -> Result<(), Refusal> {
        if self.observe {
            return Err(Refusal::ObserveMode);
        }
        match &self.conn {
            Conn::Live if self.lease => Ok(()),
            Conn::Live => Err(Refusal::Observing),
            Conn::Lost(_) => Err(Refusal::PlantLost),
            Conn::Connecting(_) => Err(Refusal::Connecting),
            Conn::None => Err(Refusal::NoPlant),
        }
    }

    /// Not latched; otherwise why not.
    fn armed(&self) -> Result<(), Refusal> {
        match &self.latched {
            Some(l) => Err(Refusal::Latched(l.clone())),
            None => Ok(()),
        }
    }

    fn refuse(&mut self, what: &str, why: Refusal) -> Vec<Effect> {
        self.log(Level::Warn, format!("{what}: {why}"));
        vec![]
    }

    /// The plant is lost or stale: a run going on ends as a failure naming it (the engine
    /// sends nothing more), and what the panels show is frozen and marked stale.
    fn plant_gone(&mut self, why: String) -> Vec<Effect> {
        self.conn = Conn::Lost(why.clone());
        if self.last.is_some() || self.engine.running() {
            self.stale = Some(format!("plant lost ({why}): the panels show its last data"));
        }
        if !self.engine.running() {
            return vec![];
        }
        self.end_run(format!("the plant was lost: {why}"));
        vec![Effect::Abort(AbortCause::Plant(why))]
    }

    /// Shows the run as ended at once, before the engine's own view says so.
    fn end_run(&mut self, reason: String) {
        if self.engine.running() {
            self.log(Level::Warn, format!("run ended: {reason}"));
            self.engine.stage = Stage::Aborted;
            self.engine.holding = false;
            self.engine.result = Some(("failure".into(), Some(reason)));
        }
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
                    app.dirty = true;
                    return app.plant_gone(why);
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
            app.about = None;
            app.missed = 0;
            app.plant_late = 0;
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
                app.stage_since = app.last.as_ref().map(|b| b.first_sample);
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
            app.plant_gone(why)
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
            // The plant thread has ended the run (sending nothing to the new instance) and
            // made a fresh engine.
            app.end_run(format!("the plant restarted: {why}"));
            vec![]
        }
        Msg::PlantList(list) => {
            if let Overlay::Picker(p) = &mut app.overlay {
                p.listed(list, app.plant_name.as_deref());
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
        Msg::RunEnded(row) => run_ended(app, *row),
        Msg::Exported { dir, files, error } => exported(app, dir, files, error),
        Msg::Missed { missed, plant_late } => {
            app.missed = missed;
            app.plant_late = plant_late;
            vec![]
        }
        Msg::About(about) => {
            app.about = about;
            vec![]
        }
    }
}

/// A hardware plant reports its link to the real-time controller in the block flags (the bridge
/// sets them on the first block after the event): each new event is logged once.
fn link_events(app: &mut App, flags: StatusFlags) {
    const EVENTS: [(u32, &str); 2] = [
        (
            StatusFlags::CONTROLLER_RESTARTED,
            "the plant's controller restarted (a new session behind the bridge): what it held is lost",
        ),
        (
            StatusFlags::CONTROLLER_SILENT,
            "the plant's controller was silent or stalled: blocks were lost before this one",
        ),
    ];
    for (bit, what) in EVENTS {
        if flags.has(bit) && app.link_flags & bit == 0 {
            app.log(Level::Warn, what);
        }
    }
    app.link_flags = flags.0 & (StatusFlags::CONTROLLER_RESTARTED | StatusFlags::CONTROLLER_SILENT);
}

fn block(app: &mut App, s: BlockSummary) -> Vec<Effect> {
    if app.conn != Conn::Live && matches!(app.conn, Conn::Lost(_)) {
        app.log(Level::Ok, "plant is back: blocks arrive again");
        // The panels are live again; a run that ended stays ended (its result says so).
        if app
            .stale
            .as_deref()
            .is_some_and(|s| s.starts_with("plant lost"))
        {
            app.stale = None;
        }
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
    link_events(app, s.flags);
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
            effects.push(Effect::Abort(AbortCause::Alarm(a.text.clone())));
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

/// A key: the keymap first (the all-stop in every context), then the overlay's own keys.
fn key(app: &mut App, k: KeyEvent) -> Vec<Effect> {
    if let Some(cmd) = keymap::lookup(app.overlay.context(), &k) {
        return command(app, cmd);
    }
    match std::mem::replace(&mut app.overlay, Overlay::None) {
        Overlay::None => vec![],
        // Any other key leaves the help open.
        Overlay::Help => {
            app.overlay = Overlay::Help;
            vec![]
        }
        Overlay::Confirm(p) => confirm_key(app, p, k),
        Overlay::Form(f) => form_key(app, f, k),
        Overlay::Picker(p) => picker_key(app, p, k),
        // The report is read, not typed into: other keys leave it open, as the help's do.
        Overlay::Report(i) => {
            app.overlay = Overlay::Report(i);
            vec![]
        }
        Overlay::History(v) => history_key(app, v, k),
        Overlay::Export(p) => export_key(app, p, k),
    }
}

pub fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Manual => "manual",
        Mode::Auto => "auto",
    }
}

fn start_allowed(app: &App) -> Result<(), Refusal> {
    app.can_command()?;
    app.armed()?;
    if app.engine.running() {
        return Err(Refusal::Running);
    }
    Ok(())
}

/// Carries out what a key of the keymap asks for, or logs why not.
fn command(app: &mut App, cmd: Command) -> Vec<Effect> {
    match cmd {
        Command::AllStop => {
            // Never confirmed; a pending confirmation is dropped with it.
            if matches!(app.overlay, Overlay::Confirm(_)) {
                app.overlay = Overlay::None;
            }
            if app.observe {
                // An observer never commands, not even the all-stop: on a real rig the
                // commanding console, or the rig's own emergency stop, stops it.
                app.log(
                    Level::Abort,
                    "ALL-STOP not sent: this console only observes (--observe); stop the rig \
                     from its commanding console or with its emergency stop",
                );
                return vec![];
            }
            app.all_stop("operator")
        }
        Command::Quit => {
            if app.engine.running() {
                // Stopped at once, as any quit; leaving is asked.
                app.overlay = Overlay::Confirm(Pending::Quit);
                return app.all_stop("quit asked during a run");
            }
            quit(app)
        }
        Command::Help => {
            app.overlay = match app.overlay {
                Overlay::Help => Overlay::None,
                _ => Overlay::Help,
            };
            vec![]
        }
        Command::CloseHelp => {
            app.overlay = Overlay::None;
            vec![]
        }
        Command::Levitate => {
            if let Err(why) = app.can_command() {
                return app.refuse("levitate", why);
            }
            if app.levitating() {
                if app.engine.running() {
                    return app.refuse("land", Refusal::RunningLand);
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
        Command::TestPoint => {
            if app.observe {
                return app.refuse("test point", Refusal::ObserveMode);
            }
            if app.engine.running() {
                return app.refuse("test point", Refusal::PointBetweenRuns);
            }
            app.overlay = Overlay::Form(Form::new(&app.point, app.sim_bearing));
            vec![]
        }
        Command::Start => match start_allowed(app) {
            Ok(()) => {
                app.overlay = Overlay::Confirm(Pending::Start);
                vec![]
            }
            Err(why) => app.refuse("start", why),
        },
        Command::Next => {
            if let Err(why) = app.armed().and_then(|()| app.can_command()) {
                return app.refuse("next", why);
            }
            if !app.engine.holding {
                return app.refuse("next", Refusal::Measuring);
            }
            app.log(Level::Ok, "next stage");
            vec![Effect::Engine(Action::Next)]
        }
        Command::ToggleMode => {
            if app.observe {
                return app.refuse("mode", Refusal::ObserveMode);
            }
            app.mode = match app.mode {
                Mode::Manual => Mode::Auto,
                Mode::Auto => Mode::Manual,
            };
            app.log(Level::Ok, format!("mode {}", mode_name(app.mode)));
            vec![Effect::Engine(Action::SetMode(app.mode))]
        }
        Command::Reidentify => {
            if let Err(why) = app.armed().and_then(|()| app.can_command()) {
                return app.refuse("re-identify", why);
            }
            if !matches!(app.engine.stage, Stage::Adapt { .. } | Stage::Report) {
                return app.refuse("re-identify", Refusal::NotAdapting);
            }
            app.log(Level::Ok, "re-identify");
            vec![Effect::Engine(Action::Reidentify)]
        }
        Command::Plants => {
            app.overlay = Overlay::Picker(Picker::new());
            vec![Effect::ListPlants]
        }
        Command::Rearm => {
            if app.latched.take().is_some() {
                app.log(Level::Ok, "re-armed");
            }
            vec![]
        }
        Command::Report => match app.results.rows.len() {
            0 => app.refuse("report", Refusal::NoRun),
            n => {
                app.overlay = Overlay::Report(n - 1);
                vec![]
            }
        },
        Command::History => {
            app.overlay = match app.overlay {
                Overlay::History(_) => Overlay::None,
                _ => Overlay::History(HistoryView::newest(app.results.rows.len())),
            };
            vec![]
        }
        Command::Export => {
            app.overlay = Overlay::Export(ExportPrompt::new(&app.results.default_export_dir));
            vec![]
        }
        Command::LogOlder => {
            app.log_scroll = (app.log_scroll + LOG_PAGE).min(app.log.len().saturating_sub(1));
            vec![]
        }
        Command::LogNewer => {
            app.log_scroll = app.log_scroll.saturating_sub(LOG_PAGE);
            vec![]
        }
        Command::TakeLease => take_lease(app),
    }
}

/// Leaves: all-stop, then quit.
fn quit(app: &mut App) -> Vec<Effect> {
    app.log(Level::Ok, "quit");
    app.quit = true;
    vec![Effect::AllStop("quit"), Effect::Quit]
}

/// `T`: asks to take the lease over, when this console could command but another holds it.
fn take_lease(app: &mut App) -> Vec<Effect> {
    if app.observe {
        return app.refuse("take-over", Refusal::ObserveMode);
    }
    match &app.conn {
        Conn::Live if app.lease => {
            app.log(Level::Ok, "take-over: this console holds the lease already");
            vec![]
        }
        Conn::Live => {
            app.overlay = Overlay::Confirm(Pending::TakeLease);
            vec![]
        }
        Conn::Lost(_) => app.refuse("take-over", Refusal::PlantLost),
        Conn::Connecting(_) => app.refuse("take-over", Refusal::Connecting),
        Conn::None => app.refuse("take-over", Refusal::NoPlant),
    }
}

/// The confirm dialog: `y` carries out the pending action, any other key cancels it.
fn confirm_key(app: &mut App, p: Pending, k: KeyEvent) -> Vec<Effect> {
    if k.code != CONFIRM_KEY {
        app.log(
            Level::Ok,
            if p == Pending::Quit {
                "quit cancelled: the run stays all-stopped"
            } else {
                "cancelled"
            },
        );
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
        Pending::Quit => quit(app),
        Pending::TakeLease => {
            app.log(Level::Warn, "taking the lease over");
            vec![Effect::TakeLease]
        }
    }
}

/// The test-point form: Enter applies a valid point (and restarts a console-started
/// simulation whose bearing changed), Esc closes it unchanged.
fn form_key(app: &mut App, mut f: Form, k: KeyEvent) -> Vec<Effect> {
    match f.key(k) {
        FormInput::Stay => {}
        FormInput::Cancel => {
            app.log(Level::Ok, "test point unchanged");
            return vec![];
        }
        FormInput::Submit => {
            match f.test_point(app.info.as_ref(), app.point.excitation_phase_deg) {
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
            }
        }
    }
    app.overlay = Overlay::Form(f);
    vec![]
}

/// The plant picker: a pick asks to confirm the switch (not to the plant already live).
fn picker_key(app: &mut App, mut p: Picker, k: KeyEvent) -> Vec<Effect> {
    match p.key(k) {
        PickerInput::Stay => {}
        PickerInput::Close => return vec![],
        PickerInput::Refresh => {
            app.overlay = Overlay::Picker(p);
            return vec![Effect::ListPlants];
        }
        PickerInput::Choose(name) => {
            if Some(&name) == app.plant_name.as_ref() && app.conn == Conn::Live {
                app.log(Level::Ok, format!("already on '{name}'"));
                return vec![];
            }
            app.switch_warning = p.warning(&name, &app.user);
            app.overlay = Overlay::Confirm(Pending::Switch(name));
            return vec![];
        }
    }
    app.overlay = Overlay::Picker(p);
    vec![]
}

/// A run ended: it joins the history, and the report of a run that reached it opens unless a
/// dialog is up (else the log says `r` shows it; an aborted run leaves the frozen panels and
/// the reason in the status line in sight).
fn run_ended(app: &mut App, row: ResultRow) -> Vec<Effect> {
    let r = &row.record;
    let force = r
        .identified_force
        .map(|f| format!(", {:.2} N", f.amplitude_n))
        .unwrap_or_default();
    let saved = row
        .saved
        .as_ref()
        .map(|p| format!(", saved in {}", p.display()))
        .unwrap_or_default();
    let level = match r.result {
        alc_engine::record::ResultClass::Failure => Level::Warn,
        _ => Level::Ok,
    };
    app.log(
        level,
        format!("run {} {}{force}{saved}", row.number, r.result.as_str()),
    );
    app.results.rows.push(row);
    let index = app.results.rows.len() - 1;
    match app.overlay {
        Overlay::None | Overlay::Report(_) if !app.results.rows[index].aborted => {
            app.overlay = Overlay::Report(index)
        }
        _ => app.log(Level::Ok, "r shows the run's report"),
    }
    vec![]
}

/// The export prompt: Enter asks the shell to write (the prompt waits for its answer), Esc
/// closes it.
fn export_key(app: &mut App, mut p: ExportPrompt, k: KeyEvent) -> Vec<Effect> {
    match p.key(k) {
        PromptInput::Stay => {}
        PromptInput::Cancel => {
            app.log(Level::Ok, "export cancelled");
            return vec![];
        }
        PromptInput::Submit(dir) => {
            app.overlay = Overlay::Export(p);
            return vec![Effect::Export(dir)];
        }
    }
    app.overlay = Overlay::Export(p);
    vec![]
}

/// The shell's answer to an export: the files written are logged and the prompt closes; an
/// error is logged and shown in the prompt, in full, for another try.
fn exported(
    app: &mut App,
    dir: std::path::PathBuf,
    files: Vec<std::path::PathBuf>,
    error: Option<String>,
) -> Vec<Effect> {
    match error {
        Some(e) => {
            app.log(Level::Warn, format!("export: {e}"));
            if let Overlay::Export(p) = &mut app.overlay {
                p.busy = false;
                p.error = Some(e);
            }
        }
        None => {
            let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
            app.log(
                Level::Ok,
                format!(
                    "report written into {}: {}",
                    dir.display(),
                    names.join(", ")
                ),
            );
            if matches!(app.overlay, Overlay::Export(_)) {
                app.overlay = Overlay::None;
            }
        }
    }
    vec![]
}

/// The history screen: its own keys scroll; Enter opens a run's report, Esc/`q` close.
fn history_key(app: &mut App, mut v: HistoryView, k: KeyEvent) -> Vec<Effect> {
    if matches!(k.code, KeyCode::Esc | KeyCode::Char('q')) {
        return vec![];
    }
    app.overlay = match v.key(k, app.results.rows.len()) {
        HistoryInput::Stay => Overlay::History(v),
        HistoryInput::Open(i) => Overlay::Report(i),
    };
    vec![]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::fixtures::{code, key_msg, live, running, summary};
    use crossterm::event::KeyModifiers;

    /// The bridge's controller-link flags reach the log once per event, not once per block.
    #[test]
    fn a_controller_restart_or_silence_behind_the_bridge_is_logged_once() {
        let mut app = live();
        let count =
            |app: &App, needle: &str| app.log.iter().filter(|e| e.text.contains(needle)).count();
        let mut s = summary(31, true);
        s.flags.set(StatusFlags::CONTROLLER_SILENT);
        update(&mut app, Msg::Block(Box::new(s.clone())));
        s.first_sample += 100;
        update(&mut app, Msg::Block(Box::new(s)));
        assert_eq!(count(&app, "silent or stalled"), 1);
        update(&mut app, Msg::Block(Box::new(summary(33, true))));
        let mut s = summary(34, true);
        s.flags.set(StatusFlags::CONTROLLER_RESTARTED);
        update(&mut app, Msg::Block(Box::new(s)));
        assert_eq!(count(&app, "controller restarted"), 1);
        assert_eq!(count(&app, "silent or stalled"), 1);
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
    fn a_reconnection_aborts_and_asks_for_a_fresh_identification() {
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 2 }, false);
        // The plant thread has ended the run already: nothing more is asked of the engine.
        assert_eq!(update(&mut app, Msg::Reconnected("stale".into())), vec![]);
        assert!(app.stale.is_some());
        assert_eq!(app.engine.stage, Stage::Aborted);
        let (_, reason) = app.engine.result.clone().unwrap();
        assert!(reason.unwrap().contains("the plant restarted"));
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

    /// A plant lost during a run ends it: the stage leaves ADAPT, the engine is asked to end the
    /// run without sending anything, `n` sends nothing, and the frozen data is marked stale.
    #[test]
    fn a_lost_plant_ends_the_run_and_next_sends_nothing() {
        let why = "plant 'sim-1': no block for 200 ms".to_string();
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 1 }, true);
        assert_eq!(
            update(&mut app, Msg::PlantLost(why.clone())),
            vec![Effect::Abort(AbortCause::Plant(why.clone()))]
        );
        assert_eq!(app.engine.stage, Stage::Aborted);
        assert!(!app.engine.holding && !app.engine.running());
        let (class, reason) = app.engine.result.clone().unwrap();
        assert_eq!(class, "failure");
        assert!(reason.unwrap().contains(&why));
        assert!(app.stale.as_ref().unwrap().contains("plant lost"));
        for k in ['n', 'i', 's', 'l'] {
            assert!(update(&mut app, key_msg(k)).is_empty(), "{k}");
        }
        assert_eq!(app.overlay, Overlay::None);
        // The all-stop is still the operator's to send: the shell decides what there is.
        assert_eq!(
            update(&mut app, key_msg('x')),
            vec![Effect::AllStop("operator")]
        );
        // Even a `Next` that slipped through is refused on a lost plant.
        running(&mut app, Stage::Adapt { iteration: 1 }, true);
        assert!(update(&mut app, key_msg('n')).is_empty());
        assert!(app.log.back().unwrap().text.contains("the plant is lost"));

        // A plant that only went silent (the plant thread is stuck) ends the run the same way.
        let mut app = live();
        running(&mut app, Stage::Identify { step: 1, of: 2 }, false);
        let t = app.last_block_ms + STALL_MS + 100;
        let effects = update(&mut app, Msg::Tick { now_ms: t });
        assert!(
            matches!(&effects[..], [Effect::Abort(AbortCause::Plant(w))] if w.contains("no block")),
            "{effects:?}"
        );
        assert_eq!(app.engine.stage, Stage::Aborted);
        // Idle, a lost plant ends nothing.
        let mut app = live();
        assert!(update(&mut app, Msg::PlantLost(why)).is_empty());
        assert_eq!(app.engine.stage, Stage::Idle);
    }

    #[test]
    fn observe_mode_refuses_every_command_key_and_sends_no_all_stop() {
        let mut app = live();
        app.observe = true;
        for (k, what) in [
            ('l', "levitate"),
            ('s', "start"),
            ('t', "test point"),
            ('m', "mode"),
            ('n', "next"),
            ('i', "re-identify"),
            ('T', "take-over"),
        ] {
            assert!(update(&mut app, key_msg(k)).is_empty(), "{k}");
            assert_eq!(app.overlay, Overlay::None, "{k}");
            let last = &app.log.back().unwrap().text;
            assert_eq!(last, &format!("{what}: {}", Refusal::ObserveMode), "{k}");
        }
        assert!(update(&mut app, key_msg('x')).is_empty());
        assert!(app.log.back().unwrap().text.contains("ALL-STOP not sent"));
    }

    #[test]
    fn quit_during_a_run_all_stops_and_asks() {
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 1 }, false);
        assert_eq!(
            update(&mut app, key_msg('q')),
            vec![Effect::AllStop("quit asked during a run")]
        );
        assert_eq!(app.overlay, Overlay::Confirm(Pending::Quit));
        assert!(!app.quit);
        assert!(update(&mut app, key_msg('n')).is_empty());
        assert!(!app.quit);
        assert!(app.log.back().unwrap().text.contains("quit cancelled"));
        update(&mut app, key_msg('q'));
        assert_eq!(
            update(&mut app, key_msg('y')),
            vec![Effect::AllStop("quit"), Effect::Quit]
        );
        assert!(app.quit);
    }

    #[test]
    fn the_lease_take_over_asks_and_only_without_the_lease() {
        let mut app = live();
        assert!(update(&mut app, key_msg('T')).is_empty());
        assert_eq!(app.overlay, Overlay::None, "the lease is held already");
        let mut s = summary(31, true);
        s.lease = false;
        update(&mut app, Msg::Block(Box::new(s)));
        update(&mut app, key_msg('T'));
        assert_eq!(app.overlay, Overlay::Confirm(Pending::TakeLease));
        assert_eq!(update(&mut app, key_msg('y')), vec![Effect::TakeLease]);
        update(&mut app, Msg::PlantLost("gone".into()));
        update(&mut app, key_msg('T'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(app.log.back().unwrap().text.contains("the plant is lost"));
    }

    #[test]
    fn the_event_log_scrolls_and_stays_on_what_it_shows() {
        let mut app = live();
        for i in 0..10 {
            app.log(Level::Ok, format!("entry {i}"));
        }
        let up = Msg::Key(KeyEvent::from(KeyCode::PageUp));
        let down = Msg::Key(KeyEvent::from(KeyCode::PageDown));
        update(&mut app, up.clone());
        assert_eq!(app.log_scroll, LOG_PAGE);
        app.log(Level::Ok, "newer");
        assert_eq!(app.log_scroll, LOG_PAGE + 1, "anchored on the same entries");
        for _ in 0..100 {
            update(&mut app, up.clone());
        }
        assert_eq!(app.log_scroll, app.log.len() - 1);
        for _ in 0..100 {
            update(&mut app, down.clone());
        }
        assert_eq!(app.log_scroll, 0);
    }

    #[test]
    fn the_footer_says_levitate_first_on_a_landed_plant_between_runs() {
        let mut app = live();
        for (n, levitating, label) in [(31, false, "levitate first"), (32, true, "land")] {
            update(&mut app, Msg::Block(Box::new(summary(n, levitating))));
            let labels: Vec<_> = keymap::footer(&app.key_state())
                .into_iter()
                .map(|k| k.label)
                .collect();
            assert!(labels.contains(&label), "{labels:?}");
        }
    }

    /// Runs join the history across a plant switch; the report opens after each, `r`, `h`
    /// and Enter reach it again, and the history scrolls.
    #[test]
    fn runs_are_kept_across_plant_switches_and_their_reports_reopen() {
        use crate::console::results::tests::{failed_row, strong_row};
        let mut app = live();
        assert!(update(&mut app, key_msg('r')).is_empty());
        assert!(app.log.back().unwrap().text.contains("no run has ended"));
        update(&mut app, Msg::RunEnded(Box::new(strong_row(1, "sim-1"))));
        assert_eq!(app.overlay, Overlay::Report(0));
        assert!(
            app.log
                .back()
                .unwrap()
                .text
                .starts_with("run 1 strong, 351.23 N")
        );
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
        // Another plant: the App stays, and so does the history.
        let mut other = crate::console::fixtures::info();
        other.name = "sim-2".into();
        update(&mut app, Msg::Connecting("sim-2".into()));
        update(
            &mut app,
            Msg::Connected {
                info: other,
                lease: true,
                sim_bearing: None,
            },
        );
        // A run that ends while the picker is up does not hide it; an aborted one's report
        // waits for `r`.
        update(&mut app, key_msg('p'));
        update(&mut app, Msg::RunEnded(Box::new(strong_row(2, "sim-2"))));
        assert!(matches!(app.overlay, Overlay::Picker(_)));
        update(&mut app, code(KeyCode::Esc));
        app.results.rows.pop();
        update(&mut app, Msg::RunEnded(Box::new(failed_row(2, "sim-2"))));
        assert_eq!(app.overlay, Overlay::None);
        assert!(app.log.back().unwrap().text.contains("r shows"));
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.results.rows.len(), 2);
        update(&mut app, key_msg('r'));
        assert_eq!(app.overlay, Overlay::Report(1));
        update(&mut app, key_msg('h'));
        assert_eq!(app.overlay, Overlay::History(HistoryView { selected: 1 }));
        update(&mut app, code(KeyCode::Up));
        update(&mut app, code(KeyCode::Enter));
        assert_eq!(app.overlay, Overlay::Report(0));
        update(&mut app, key_msg('h'));
        update(&mut app, key_msg('h'));
        assert_eq!(app.overlay, Overlay::None, "h closes the history");
        update(&mut app, key_msg('h'));
        update(&mut app, key_msg('q'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(!app.quit, "q closes the history, it does not quit");
        // The all-stop reaches the report and the history.
        for open in ['r', 'h'] {
            update(&mut app, key_msg(open));
            assert_eq!(
                update(&mut app, key_msg('x')),
                vec![Effect::AllStop("operator")]
            );
            update(&mut app, code(KeyCode::Esc));
        }
    }

    /// `e` offers the default directory; Enter asks the shell, whose error stays in the
    /// prompt in full; a success closes it. Letters are typed, Ctrl-C all-stops.
    #[test]
    fn export_asks_for_a_directory_and_shows_the_outcome() {
        let mut app = live();
        app.results = History::new("s", std::path::PathBuf::from("rec/report-s"));
        update(&mut app, key_msg('e'));
        let Overlay::Export(p) = &app.overlay else {
            panic!("{:?}", app.overlay)
        };
        assert_eq!(p.text, "rec/report-s");
        for c in "/x".chars() {
            update(&mut app, key_msg(c));
        }
        let effects = update(&mut app, code(KeyCode::Enter));
        assert_eq!(
            effects,
            vec![Effect::Export(std::path::PathBuf::from("rec/report-s/x"))]
        );
        let long = format!("'{}' is a file, not a directory", "d/".repeat(60));
        update(
            &mut app,
            Msg::Exported {
                dir: "rec/report-s/x".into(),
                files: vec![],
                error: Some(long.clone()),
            },
        );
        let Overlay::Export(p) = &app.overlay else {
            panic!("{:?}", app.overlay)
        };
        assert_eq!(p.error.as_deref(), Some(long.as_str()));
        assert!(!p.busy);
        assert!(app.log.back().unwrap().text.ends_with(&long));
        update(&mut app, code(KeyCode::Enter));
        update(
            &mut app,
            Msg::Exported {
                dir: "d".into(),
                files: vec!["d/report.md".into(), "d/results.csv".into()],
                error: None,
            },
        );
        assert_eq!(app.overlay, Overlay::None);
        assert!(
            app.log
                .back()
                .unwrap()
                .text
                .contains("d/report.md, d/results.csv")
        );
        update(&mut app, key_msg('e'));
        let ctrl_c = Msg::Key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL));
        assert_eq!(update(&mut app, ctrl_c), vec![Effect::AllStop("operator")]);
    }
}
