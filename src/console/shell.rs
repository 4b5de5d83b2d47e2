//! The imperative shell: the terminal, the threads and the loop (guide §2.3, §5.5).
//!
//! ```text
//!  plant thread ──Block/Engine/Ack/Lost──┐ (bounded, try_send)
//!  input thread ──Key/Resize─────────────┼─▶ Msg ─▶ update(&mut App) ─▶ Effects ─▶ PlantCmd ─▶ plant thread
//!  signal thread ─Shutdown───────────────┤                                   │
//!  frame deadline ─Tick{now_ms}──────────┘            view(&App) on Tick when dirty
//! ```
//!
//! The plant thread owns the `IpcPlant` (its ports are `!Send`) and the engine, and never waits
//! on the screen. The signal thread raises the shutdown flag, which the plant thread reads
//! between 20 ms waits and answers with an all-stop, then leaves by a watchdog if the loop
//! cannot finish. The terminal is restored with `try_restore` and `Terminal`'s `Drop` is
//! skipped (guide §1.5), so a hung-up tty never turns the exit into a panic.

use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Child, Command as Proc, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, OnceLock};
use std::thread;
use std::time::{Duration, Instant};

use alc_plant::ipc::{ClientConfig, IpcPlant, list_plants};
use alc_plant::{CommandKind, Plant, PlantError, SampleBlock};
use crossterm::event::{self, Event};
use signal_hook::consts::{SIGHUP, SIGINT, SIGQUIT, SIGTERM};
use signal_hook::iterator::Signals;

use super::Settings;
use super::app::{self, App, Effect, Msg, update};
use super::engine::EngineCore;
use super::export::{self, RunSaver};
use super::form::Bearing;
use super::picker::PlantList;
use super::view::{Theme, view};
use crate::recording::{RecordLimits, Recorder, RecordingPlant, wall_clock_s};
use alc_engine::sequence::{AbortCause, Action, Mode};

/// What can keep the console from running, or end it.
#[derive(Debug, thiserror::Error)]
pub enum ConsoleError {
    #[error("cannot find the console's executable")]
    CurrentExe(#[source] std::io::Error),
    #[error("the executable '{}' has no folder", .exe.display())]
    NoFolder { exe: PathBuf },
    #[error("'alc-sim' is not beside '{}': build it with `cargo build -p alc-sim --features bin`", .exe.display())]
    SimMissing { exe: PathBuf },
    #[error("cannot start '{}'", .path.display())]
    SpawnSim {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the {name} thread")]
    Thread {
        name: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot catch signals")]
    Signals(#[source] std::io::Error),
    #[error("cannot put the terminal in raw mode")]
    RawMode(#[source] std::io::Error),
    #[error("cannot enter the alternate screen")]
    AlternateScreen(#[source] std::io::Error),
    #[error("cannot set up the terminal")]
    Terminal(#[source] std::io::Error),
    #[error("the terminal is gone")]
    TerminalGone(#[source] std::io::Error),
}

type Result<T, E = ConsoleError> = std::result::Result<T, E>;

/// An error and its sources, `outer: inner: …`, for the event log.
use alc_plant::error_chain as chain;

/// What the loop asks of the plant thread.
// `CommandKind` is a fixed-size wire type with one large variant; commands are few.
#[allow(clippy::large_enum_variant)]
enum PlantCmd {
    Connect(String),
    AllStop(&'static str),
    Engine(Action),
    /// End the run for an alarm or a lost plant (see `EngineCore::abort`).
    Abort(AbortCause),
    Command(CommandKind),
    Shutdown(&'static str),
    /// Take the lease of the connected plant over.
    TakeLease,
}

/// The simulations the console started, by plant name.
type Sims = Arc<Mutex<HashMap<String, (Child, Bearing)>>>;

/// The bearing each connected plant publishes in its about record (by plant name), for the
/// runs on a plant this console did not start.
type Published = Arc<Mutex<HashMap<String, String>>>;

/// The bearing in a plant's published profile: the word after "bearing " (as `alc-sim`
/// publishes "rig R, bearing B"), else the whole profile; `None` when it is empty.
fn published_bearing(profile: &str) -> Option<String> {
    match profile.split_once("bearing ") {
        Some((_, rest)) => rest.split([',', ' ']).next().map(str::to_string),
        None => Some(profile.trim().to_string()),
    }
    .filter(|b| !b.is_empty())
}

/// Set once a signal, a panic or the loop asks to leave; the plant thread all-stops on it.
static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static SHUTDOWN_WHY: OnceLock<&'static str> = OnceLock::new();
static SAFE_LOG: OnceLock<Option<PathBuf>> = OnceLock::new();
static SIMS: OnceLock<Sims> = OnceLock::new();

/// Appends a line to the safe-stop log (`ALC_CONSOLE_SAFE_LOG`), if one is set.
fn safe_log(line: &str) {
    if let Some(Some(path)) = SAFE_LOG.get()
        && let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
    {
        let _ = writeln!(f, "{line}");
    }
}

/// Asks the plant thread to all-stop at once; idempotent, never touches the terminal.
fn request_shutdown(why: &'static str) {
    let _ = SHUTDOWN_WHY.set(why);
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Stops every simulation the console started (SIGTERM, then SIGKILL) and reaps it.
fn stop_sims() {
    let Some(sims) = SIMS.get() else { return };
    let Ok(mut sims) = sims.lock() else { return };
    for (_, (mut child, _)) in sims.drain() {
        stop_child(&mut child);
    }
}

fn stop_child(child: &mut Child) {
    let _ = Proc::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .stderr(Stdio::null())
        .status();
    let deadline = Instant::now() + Duration::from_millis(500);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// The rig and error-model profiles a console-started simulation is built from (with the
/// bearing the operator picks); the recording keeps their text.
const SIM_RIG: &str = "alctr-2017";
const SIM_ERRORS: &str = "thesis-table2";

/// The profiles a console-started simulation was built from, as (path, text) for its
/// recording's `meta.json` and attributes; none for a plant the console did not start (it
/// cannot know them) or a profile it cannot read.
fn sim_profiles(plant: &str) -> Vec<(String, String)> {
    let Some(bearing) = SIMS
        .get()
        .and_then(|s| s.lock().ok().and_then(|s| s.get(plant).map(|(_, b)| *b)))
    else {
        return Vec::new();
    };
    [
        ("rig", SIM_RIG),
        ("bearings", bearing.name()),
        ("errors", SIM_ERRORS),
    ]
    .into_iter()
    .filter_map(|(kind, name)| {
        let path = alc_sim::profile::resolve(kind, name);
        let text = std::fs::read_to_string(&path).ok()?;
        Some((path.display().to_string(), text))
    })
    .collect()
}

/// Starts `alc-sim` (found beside this executable) as plant `name`.
fn spawn_sim(name: &str, bearing: Bearing, pace: &str) -> Result<Child> {
    let exe = std::env::current_exe().map_err(ConsoleError::CurrentExe)?;
    let dir = exe
        .parent()
        .ok_or_else(|| ConsoleError::NoFolder { exe: exe.clone() })?;
    let mut candidates = vec![dir.join("alc-sim")];
    if let Some(up) = dir.parent() {
        // Test binaries live in target/<profile>/deps.
        candidates.push(up.join("alc-sim"));
    }
    let sim = candidates
        .into_iter()
        .find(|p| p.exists())
        .ok_or_else(|| ConsoleError::SimMissing { exe: exe.clone() })?;
    Proc::new(&sim)
        .args([
            "--name",
            name,
            "--rig",
            SIM_RIG,
            "--errors",
            SIM_ERRORS,
            "--bearing",
            bearing.name(),
            "--pace",
            pace,
            "--start",
            "landed",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|source| ConsoleError::SpawnSim { path: sim, source })
}

/// Runs the console until quit, a signal or a lost terminal.
pub fn run(opts: Settings) -> Result<()> {
    let _ = SAFE_LOG.set(opts.safe_log.clone());
    let sims: Sims = Arc::new(Mutex::new(HashMap::new()));
    let _ = SIMS.set(Arc::clone(&sims));
    let t0 = Instant::now();

    // Which plant: the one asked for, else one of our own. Never a plant that is merely
    // running: it may be another operator's rig (the picker `p` switches, with confirmation).
    let mut sim_count = 0u32;
    let pid = std::process::id();
    let mut start_sim = |bearing: Bearing, name: Option<String>| -> Result<String> {
        sim_count += 1;
        let name = name.unwrap_or_else(|| {
            if sim_count == 1 {
                format!("sim-{pid}")
            } else {
                format!("sim-{pid}-{sim_count}")
            }
        });
        let child = spawn_sim(&name, bearing, &opts.sim_pace)?;
        if let Ok(mut s) = sims.lock() {
            s.insert(name.clone(), (child, bearing));
        }
        Ok(name)
    };
    let first = if let Some(name) = opts.spawn_sim.clone() {
        start_sim(Bearing::Soft, Some(name))?
    } else if let Some(name) = opts.plant.clone() {
        name
    } else {
        start_sim(Bearing::Soft, None)?
    };

    // The session's name: its runs' rows and the default export directory carry it.
    let session = format!("{}-{pid}", wall_clock_s().floor() as u64);
    let saver = RunSaver::new(opts.record_dir.as_deref(), session.clone());

    let (tx, rx) = mpsc::sync_channel::<Msg>(1024);
    let (plant_tx, plant_rx) = mpsc::channel::<PlantCmd>();

    // Rig first on a panic on any thread, then the terminal, then the usual report.
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        request_shutdown("panic");
        thread::sleep(Duration::from_millis(60));
        let _ = ratatui::try_restore();
        prev(info);
    }));

    let plant_done = {
        let tx = tx.clone();
        let (done_tx, done_rx) = mpsc::channel::<()>();
        let sims = Arc::clone(&sims);
        let observe = opts.observe;
        let record_dir = opts
            .record_dir
            .clone()
            .map(|d| (d, RecordLimits::with_max_mb(opts.record_max_mb)));
        thread::Builder::new()
            .name("plant".into())
            .spawn(move || {
                plant_thread(plant_rx, tx, t0, sims, record_dir, saver, observe);
                let _ = done_tx.send(());
            })
            .map_err(|source| ConsoleError::Thread {
                name: "plant",
                source,
            })?;
        done_rx
    };
    let _ = plant_tx.send(PlantCmd::Connect(first));

    // Signals: all-stop at once from here, tell the loop, leave by a watchdog.
    {
        let tx = tx.clone();
        let plant_tx = plant_tx.clone();
        let mut signals =
            Signals::new([SIGHUP, SIGTERM, SIGINT, SIGQUIT]).map_err(ConsoleError::Signals)?;
        thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                if let Some(sig) = signals.forever().next() {
                    let why = match sig {
                        SIGHUP => "SIGHUP",
                        SIGTERM => "SIGTERM",
                        SIGINT => "SIGINT",
                        _ => "SIGQUIT",
                    };
                    request_shutdown(why);
                    let _ = plant_tx.send(PlantCmd::Shutdown(why));
                    let _ = tx.try_send(Msg::Shutdown(why));
                    // Watchdog: the loop may be unable to finish (dead tty). Leave anyway.
                    thread::sleep(Duration::from_millis(1500));
                    stop_sims();
                    std::process::exit(0);
                }
            })
            .map_err(|source| ConsoleError::Thread {
                name: "signal",
                source,
            })?;
    }

    crossterm::terminal::enable_raw_mode().map_err(ConsoleError::RawMode)?;
    crossterm::execute!(std::io::stdout(), crossterm::terminal::EnterAlternateScreen)
        .map_err(ConsoleError::AlternateScreen)?;
    let mut terminal =
        ratatui::Terminal::new(ratatui::backend::CrosstermBackend::new(std::io::stdout()))
            .map_err(ConsoleError::Terminal)?;

    // Input on its own thread: crossterm's poll may spin forever once the tty is gone.
    {
        let tx = tx.clone();
        thread::Builder::new()
            .name("input".into())
            .spawn(move || input_thread(tx))
            .map_err(|source| ConsoleError::Thread {
                name: "input",
                source,
            })?;
    }

    let theme = if opts.no_color {
        Theme::mono()
    } else {
        Theme::color()
    };
    let mut app = App::new();
    let default_export = export::default_export_dir(opts.record_dir.as_deref(), &session);
    app.results = super::results::History::new(session, default_export);
    app.observe = opts.observe;
    app.user = alc_plant::ipc::this_user();
    if opts.observe {
        app.log(
            super::alarms::Level::Warn,
            "observe mode: the lease is never taken and every command key is refused",
        );
    }
    let result = event_loop(
        &mut app,
        &mut terminal,
        &theme,
        &rx,
        &plant_tx,
        opts.fps,
        t0,
        &mut start_sim,
    );

    // Leave: the rig first (the quit path has sent its all-stop already), then the terminal.
    request_shutdown("quit");
    let _ = plant_tx.send(PlantCmd::Shutdown("quit"));
    let _ = plant_done.recv_timeout(Duration::from_millis(1000));
    let _ = ratatui::try_restore();
    let _ = terminal.show_cursor();
    std::mem::forget(terminal);
    stop_sims();
    result
}

#[allow(clippy::too_many_arguments)]
fn event_loop(
    app: &mut App,
    terminal: &mut ratatui::DefaultTerminal,
    theme: &Theme,
    rx: &Receiver<Msg>,
    plant_tx: &Sender<PlantCmd>,
    fps: u32,
    t0: Instant,
    start_sim: &mut dyn FnMut(Bearing, Option<String>) -> Result<String>,
) -> Result<()> {
    let period = Duration::from_millis(1000 / u64::from(fps.clamp(1, 60)));
    let mut next_frame = Instant::now();
    loop {
        let msg = match rx.recv_timeout(next_frame.saturating_duration_since(Instant::now())) {
            Ok(msg) => msg,
            Err(RecvTimeoutError::Timeout) => {
                next_frame = (next_frame + period).max(Instant::now());
                Msg::Tick {
                    now_ms: t0.elapsed().as_millis() as u64,
                }
            }
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        };
        let is_tick = matches!(msg, Msg::Tick { .. });
        let msg = match msg {
            // The shell knows which plants it started, and with which bearing.
            Msg::Connected { info, lease, .. } => {
                let sim_bearing = SIMS.get().and_then(|s| {
                    s.lock()
                        .ok()
                        .and_then(|s| s.get(&info.name).map(|(_, b)| *b))
                });
                Msg::Connected {
                    info,
                    lease,
                    sim_bearing,
                }
            }
            m => m,
        };
        for effect in update(app, msg) {
            match effect {
                Effect::AllStop(why) => {
                    let _ = plant_tx.send(PlantCmd::AllStop(why));
                }
                Effect::Command(k) => {
                    let _ = plant_tx.send(PlantCmd::Command(k));
                }
                Effect::Engine(a) => {
                    let _ = plant_tx.send(PlantCmd::Engine(a));
                }
                Effect::Abort(cause) => {
                    let _ = plant_tx.send(PlantCmd::Abort(cause));
                }
                Effect::Connect(name) => {
                    let _ = plant_tx.send(PlantCmd::Connect(name));
                }
                Effect::ListPlants => list_in_background(),
                Effect::TakeLease => {
                    let _ = plant_tx.send(PlantCmd::TakeLease);
                }
                Effect::RestartSim(bearing) => match start_sim(bearing, None) {
                    Ok(name) => {
                        let old = app.plant_name.clone();
                        let _ = plant_tx.send(PlantCmd::AllStop("bearing change"));
                        let _ = plant_tx.send(PlantCmd::Connect(name));
                        if let Some(old) = old
                            && let Some(sims) = SIMS.get()
                            && let Ok(mut s) = sims.lock()
                            && let Some((mut child, _)) = s.remove(&old)
                        {
                            thread::spawn(move || stop_child(&mut child));
                        }
                    }
                    Err(e) => {
                        update(
                            app,
                            Msg::Log(format!("cannot restart the simulation: {}", chain(&e))),
                        );
                    }
                },
                Effect::Quit => {}
                Effect::Export(dir) => {
                    let (files, error) =
                        match export::write_report(&dir, &app.results, wall_clock_s()) {
                            Ok(files) => (files, None),
                            Err(e) => (Vec::new(), Some(chain(&e))),
                        };
                    update(app, Msg::Exported { dir, files, error });
                }
            }
        }
        if app.quit || SHUTDOWN.load(Ordering::SeqCst) {
            return Ok(());
        }
        if is_tick && app.dirty {
            if let Err(e) = terminal.draw(|f| view(f, app, theme)) {
                request_shutdown("terminal lost");
                let _ = plant_tx.send(PlantCmd::AllStop("terminal lost"));
                return Err(ConsoleError::TerminalGone(e));
            }
            app.dirty = false;
        }
    }
}

/// Lists plants off the loop (a stalled plant makes the listing wait) and hands the result to
/// the plant thread, which forwards it.
fn list_in_background() {
    thread::spawn(move || {
        LISTS.with_sender(list_plants().map_err(Into::into));
    });
}

/// A mailbox for plant lists: the listing thread cannot hold the loop's bounded sender, so
/// the plant thread picks the list up on its next pass.
struct Lists(Mutex<VecDeque<PlantList>>);

impl Lists {
    fn with_sender(&self, list: PlantList) {
        if let Ok(mut q) = self.0.lock() {
            q.push_back(list);
        }
    }

    fn take(&self) -> Option<PlantList> {
        self.0.lock().ok().and_then(|mut q| q.pop_front())
    }
}

static LISTS: Lists = Lists(Mutex::new(VecDeque::new()));

fn input_thread(tx: SyncSender<Msg>) {
    loop {
        if SHUTDOWN.load(Ordering::SeqCst) {
            return;
        }
        match event::poll(Duration::from_millis(100)) {
            Ok(true) => match event::read() {
                Ok(Event::Resize(..)) => {
                    let _ = tx.send(Msg::Resize);
                }
                Ok(ev) => {
                    if let Some(k) = ev.as_key_press_event()
                        && tx.send(Msg::Key(k)).is_err()
                    {
                        return;
                    }
                }
                Err(e) => {
                    let _ = tx.send(Msg::TerminalLost(e.to_string()));
                    return;
                }
            },
            Ok(false) => {}
            Err(e) => {
                let _ = tx.send(Msg::TerminalLost(e.to_string()));
                return;
            }
        }
    }
}

/// The plant's side: connection, engine, blocks out, commands in.
fn plant_thread(
    rx: Receiver<PlantCmd>,
    tx: SyncSender<Msg>,
    t0: Instant,
    sims: Sims,
    record_dir: Option<(PathBuf, RecordLimits)>,
    mut saver: RunSaver,
    observe: bool,
) {
    let mut plant: Option<Link> = None;
    let mut core: Option<EngineCore> = None;
    let mut point = app::default_point();
    let mut mode = Mode::Manual;
    let mut outbox: VecDeque<Msg> = VecDeque::new();
    let mut out: Vec<Msg> = Vec::new();
    let mut dropped = 0u64;
    let mut block = Box::new(SampleBlock::empty());
    let mut reconnections = 0u64;
    // The plant process connected to: a reconnection to the same one (after a stall) is no
    // new plant, and claims nothing.
    let mut instance: Option<u64> = None;
    let mut last_counters = (0u64, 0u64);
    let published: Published = Arc::new(Mutex::new(HashMap::new()));
    let mut lost_reported = false;
    let safe_stop =
        |plant: &mut Option<Link>, core: &mut Option<EngineCore>, out: &mut Vec<Msg>, why: &str| {
            let before = out.len();
            let sent = match (plant.as_mut(), core.as_mut()) {
                (Some(p), Some(c)) => c.all_stop(p.dyn_plant(), out).is_ok(),
                _ => false,
            };
            let accepted = out[before..]
                .iter()
                .any(|m| matches!(m, Msg::Ack { what, accepted: true, .. } if what == "all-stop"));
            let outcome = match (plant.is_some(), sent, accepted) {
                (false, ..) => "no-plant",
                (true, _, true) => "accepted",
                (true, true, false) => "refused",
                (true, false, false) => "failed",
            };
            safe_log(&format!("SAFE_STOP {why} {outcome}"));
        };
    'outer: loop {
        if SHUTDOWN.load(Ordering::SeqCst) {
            let why = SHUTDOWN_WHY.get().copied().unwrap_or("shutdown");
            safe_stop(&mut plant, &mut core, &mut out, why);
            break;
        }
        while let Ok(cmd) = rx.try_recv() {
            match cmd {
                PlantCmd::Shutdown(why) => {
                    safe_stop(&mut plant, &mut core, &mut out, why);
                    break 'outer;
                }
                PlantCmd::AllStop(why) => safe_stop(&mut plant, &mut core, &mut out, why),
                PlantCmd::Engine(a) => {
                    match a {
                        Action::SetTestPoint(p) => point = p,
                        Action::SetMode(m) => mode = m,
                        _ => {}
                    }
                    if let (Some(p), Some(c)) = (plant.as_mut(), core.as_mut()) {
                        let _ = c.action(p.dyn_plant(), a, &mut out);
                    }
                }
                PlantCmd::TakeLease => {
                    if let Some(p) = plant.as_mut() {
                        let msg = take_over(p.ipc_mut());
                        out.push(Msg::Log(msg));
                    }
                }
                PlantCmd::Abort(cause) => {
                    if let (Some(p), Some(c)) = (plant.as_mut(), core.as_mut()) {
                        let _ = c.abort(p.dyn_plant(), cause, &mut out);
                    }
                }
                PlantCmd::Command(k) => {
                    if let (Some(p), Some(c)) = (plant.as_mut(), core.as_mut()) {
                        let _ = c.send(p.dyn_plant(), vec![k], &mut out);
                    }
                }
                PlantCmd::Connect(name) => {
                    // The old plant's last run goes into its own recording.
                    save_runs(
                        plant.as_mut(),
                        core.as_mut(),
                        &mut saver,
                        (&sims, &published),
                        &mut outbox,
                    );
                    // The old plant was all-stopped by the effect before this one; dropping
                    // it releases the lease.
                    if let Some(old) = plant.take() {
                        old.close();
                    }
                    core = None;
                    push(&tx, &mut outbox, Msg::Connecting(name.clone()));
                    flush(&tx, &mut outbox);
                    let spawned = sims.lock().map(|s| s.contains_key(&name)).unwrap_or(false);
                    let deadline =
                        Instant::now() + Duration::from_secs(if spawned { 30 } else { 3 });
                    let cfg = ClientConfig {
                        connect_timeout: Duration::from_millis(300),
                        observe_only: observe,
                        ..ClientConfig::default()
                    };
                    loop {
                        if SHUTDOWN.load(Ordering::SeqCst) {
                            continue 'outer;
                        }
                        match IpcPlant::connect(&name, cfg.clone()) {
                            Ok(p) => {
                                let info = p.describe().clone();
                                match EngineCore::new(&info, point, mode) {
                                    Ok(c) => core = Some(c),
                                    Err(e) => {
                                        push(&tx, &mut outbox, Msg::Log(format!("engine: {e}")))
                                    }
                                }
                                reconnections = p.reconnections();
                                instance = p.instance();
                                lost_reported = false;
                                push(
                                    &tx,
                                    &mut outbox,
                                    Msg::Connected {
                                        info,
                                        lease: p.holds_lease(),
                                        sim_bearing: None,
                                    },
                                );
                                plant = Some(Link::open(p, record_dir.as_ref(), &mut |m| {
                                    push(&tx, &mut outbox, m)
                                }));
                                // Off this thread: the blocks must not wait for it.
                                let about_tx = tx.clone();
                                let about_of = name.clone();
                                let published = Arc::clone(&published);
                                thread::spawn(move || {
                                    let about =
                                        alc_plant::ipc::plant_about(&about_of).ok().flatten();
                                    let bearing =
                                        about.as_ref().and_then(|a| published_bearing(&a.profile));
                                    if let (Some(b), Ok(mut p)) = (bearing, published.lock()) {
                                        p.insert(about_of, b);
                                    }
                                    let _ = about_tx.try_send(Msg::About(about));
                                });
                                break;
                            }
                            Err(e) if Instant::now() >= deadline => {
                                push(&tx, &mut outbox, Msg::ConnectFailed(e.to_string()));
                                break;
                            }
                            Err(_) => thread::sleep(Duration::from_millis(50)),
                        }
                    }
                }
            }
            outbox.extend(out.drain(..));
        }
        if let Some(list) = LISTS.take() {
            push(&tx, &mut outbox, Msg::PlantList(list));
        }
        match (plant.as_mut(), core.as_mut()) {
            (Some(p), Some(c)) => match p
                .dyn_plant()
                .next_block(&mut block, Duration::from_millis(20))
            {
                Ok(()) => {
                    lost_reported = false;
                    if let Some(w) = p.take_warning() {
                        out.push(Msg::Log(format!("warning: {w}; the console goes on")));
                    }
                    let lease = p.ipc().holds_lease();
                    let stats = p.ipc().stats();
                    let counters = (stats.blocks_missed, stats.plant_late_blocks);
                    if counters != last_counters {
                        last_counters = counters;
                        out.push(Msg::Missed {
                            missed: counters.0,
                            plant_late: counters.1,
                        });
                    }
                    let arrived = t0.elapsed().as_millis() as u64;
                    let mut s = c.block(p.dyn_plant(), &block, arrived, lease, &mut out);
                    s.dropped = dropped;
                    outbox.extend(out.drain(..));
                    flush(&tx, &mut outbox);
                    match tx.try_send(Msg::Block(Box::new(s))) {
                        Ok(()) => dropped = 0,
                        Err(TrySendError::Full(_)) => dropped += 1,
                        Err(TrySendError::Disconnected(_)) => break,
                    }
                }
                Err(PlantError::Timeout(_)) => {}
                Err(PlantError::Lost(why)) => {
                    let same = p.ipc().instance() == instance;
                    if p.ipc().reconnections() > reconnections && same {
                        // The same process after a stall: the run ended when it was lost;
                        // blocks arrive again from the plant that was there.
                        reconnections = p.ipc().reconnections();
                        push(
                            &tx,
                            &mut outbox,
                            Msg::Log(
                                "the plant answers again: the same instance, after a stall".into(),
                            ),
                        );
                    } else if p.ipc().reconnections() > reconnections {
                        reconnections = p.ipc().reconnections();
                        instance = p.ipc().instance();
                        // Another instance: what was identified is stale, the run ends and
                        // nothing more of it is sent. A fresh engine.
                        let cause = AbortCause::Plant(format!("it restarted: {why}"));
                        let _ = c.abort(p.dyn_plant(), cause, &mut out);
                        save_runs(
                            Some(&mut *p),
                            Some(&mut *c),
                            &mut saver,
                            (&sims, &published),
                            &mut outbox,
                        );
                        if let Ok(fresh) = EngineCore::new(p.ipc().describe(), point, mode) {
                            *c = fresh;
                        }
                        outbox.extend(out.drain(..));
                        // A new instance starts a new recording: its samples count from 0.
                        p.new_instance(record_dir.as_ref(), &mut |m| push(&tx, &mut outbox, m));
                        push(&tx, &mut outbox, Msg::Reconnected(why));
                    } else if !lost_reported {
                        lost_reported = true;
                        // The run ends as a failure naming the plant; nothing more is sent.
                        let _ = c.abort(p.dyn_plant(), AbortCause::Plant(why.clone()), &mut out);
                        outbox.extend(out.drain(..));
                        push(&tx, &mut outbox, Msg::PlantLost(why));
                    }
                }
                Err(e) => push(&tx, &mut outbox, Msg::Log(format!("plant: {e}"))),
            },
            _ => thread::sleep(Duration::from_millis(20)),
        }
        outbox.extend(out.drain(..));
        save_runs(
            plant.as_mut(),
            core.as_mut(),
            &mut saver,
            (&sims, &published),
            &mut outbox,
        );
        flush(&tx, &mut outbox);
    }
    outbox.extend(out.drain(..));
    // A run the leaving all-stop ended is saved before its recording closes.
    save_runs(
        plant.as_mut(),
        core.as_mut(),
        &mut saver,
        (&sims, &published),
        &mut outbox,
    );
    flush(&tx, &mut outbox);
    if let Some(mut p) = plant {
        p.ipc_mut().release_lease();
        p.close();
    }
}

/// Saves the runs the engine finished (see `export::RunSaver`) into the connection's
/// recording and the session's `results.csv`, and hands them to the loop's history. The
/// bearing is the one the console started the simulation with, else unknown.
fn save_runs(
    link: Option<&mut Link>,
    core: Option<&mut EngineCore>,
    saver: &mut RunSaver,
    (sims, published): (&Sims, &Published),
    outbox: &mut VecDeque<Msg>,
) {
    let Some(core) = core else { return };
    let runs = core.take_finished();
    if runs.is_empty() {
        return;
    }
    let mut link = link;
    let info = core.info().clone();
    let bearing = sims
        .lock()
        .ok()
        .and_then(|s| s.get(&info.name).map(|(_, b)| b.name().to_string()))
        .or_else(|| {
            published
                .lock()
                .ok()
                .and_then(|p| p.get(&info.name).cloned())
        });
    for run in runs {
        let mut record = run.record;
        if let Some(b) = &bearing {
            record.bearing = b.clone();
        }
        let recorder = link.as_deref_mut().and_then(Link::recorder_mut);
        let (row, warnings) = saver.save(record, run.aborted, &info, recorder, wall_clock_s());
        for w in warnings {
            outbox.push_back(Msg::Log(format!("warning: {w}")));
        }
        outbox.push_back(Msg::RunEnded(Box::new(row)));
    }
}

/// Takes the lease of `p` over; what happened, for the event log. The plant frees the lease
/// of a console that died (its node is dead) within its housekeeping period, so a take-over
/// succeeds once the holder is gone; a live holder, even a stopped or silent one, keeps its
/// command port, and the take-over is refused naming it.
fn take_over(p: &mut IpcPlant) -> String {
    if p.take_lease() {
        return "lease taken over: this console commands now".into();
    }
    let name = p.describe().name.clone();
    match alc_plant::ipc::lease_holder(&name) {
        Ok(Some(h)) => format!(
            "take-over refused: the lease is held by {h}, which is alive{}: it must quit or be \
             stopped first",
            if h.silent {
                " but silent (the plant's watchdog has ramped the shakers down)"
            } else {
                " and commanding"
            }
        ),
        Ok(None) => "take-over refused: another console holds the lease".into(),
        Err(e) => format!("take-over refused: {}", chain(&e)),
    }
}

/// The connected plant, recorded when the console records (the default).
enum Link {
    Plain(Box<IpcPlant>),
    Recorded(Box<RecordingPlant<IpcPlant>>),
}

impl Link {
    /// Wraps a new connection in a recording under `dir/<unix time>-<plant>`; if the recording
    /// cannot be created, says why and goes on without it.
    fn open(p: IpcPlant, dir: Option<&(PathBuf, RecordLimits)>, say: &mut dyn FnMut(Msg)) -> Link {
        match dir.and_then(|d| Link::recorder(&p, d, say)) {
            Some(rec) => Link::Recorded(Box::new(RecordingPlant::new(p, rec))),
            None => Link::Plain(Box::new(p)),
        }
    }

    /// A new recording of the plant `p` under `dir`, or `None` (said why).
    fn recorder(
        p: &IpcPlant,
        (dir, limits): &(PathBuf, RecordLimits),
        say: &mut dyn FnMut(Msg),
    ) -> Option<Recorder> {
        let info = p.describe().clone();
        let stamp = wall_clock_s().floor() as u64;
        // A second recording in the same second (a restarted plant) gets a suffix.
        let path = (0..100)
            .map(|k| match k {
                0 => dir.join(format!("{stamp}-{}", info.name)),
                k => dir.join(format!("{stamp}-{}-{k}", info.name)),
            })
            .find(|p| !p.exists())
            .unwrap_or_else(|| dir.join(format!("{stamp}-{}", info.name)));
        match Recorder::create_with(&path, &info, &sim_profiles(&info.name), *limits) {
            Ok(rec) => {
                say(Msg::Log(format!("recording into {}", path.display())));
                Some(rec)
            }
            Err(e) => {
                say(Msg::Log(format!("warning: not recording: {e:#}")));
                None
            }
        }
    }

    /// The plant runs again as a new instance: closes the recording and starts a new one.
    fn new_instance(&mut self, dir: Option<&(PathBuf, RecordLimits)>, say: &mut dyn FnMut(Msg)) {
        if let (Link::Recorded(r), Some(d)) = (&mut *self, dir)
            && let Some(rec) = Link::recorder(r.plant(), d, say)
        {
            r.replace_recorder(rec).close(wall_clock_s());
        }
    }

    /// The connection's recorder, when it records.
    fn recorder_mut(&mut self) -> Option<&mut Recorder> {
        match self {
            Link::Plain(_) => None,
            Link::Recorded(r) => Some(r.recorder_mut()),
        }
    }

    fn ipc(&self) -> &IpcPlant {
        match self {
            Link::Plain(p) => p,
            Link::Recorded(r) => r.plant(),
        }
    }

    fn ipc_mut(&mut self) -> &mut IpcPlant {
        match self {
            Link::Plain(p) => p,
            Link::Recorded(r) => r.plant_mut(),
        }
    }

    fn dyn_plant(&mut self) -> &mut dyn Plant {
        match self {
            Link::Plain(p) => p.as_mut(),
            Link::Recorded(r) => r.as_mut(),
        }
    }

    /// A new warning of the recorder (a full disk), once.
    fn take_warning(&mut self) -> Option<String> {
        match self {
            Link::Plain(_) => None,
            Link::Recorded(r) => r.take_new_warning(),
        }
    }

    /// Ends the connection, flushing the recording.
    fn close(self) {
        if let Link::Recorded(r) = self {
            let (_, mut rec) = r.into_parts();
            rec.close(wall_clock_s());
        }
    }
}

fn push(tx: &SyncSender<Msg>, outbox: &mut VecDeque<Msg>, msg: Msg) {
    outbox.push_back(msg);
    flush(tx, outbox);
}

/// Hands over what the loop must see, in order, without ever waiting for it.
fn flush(tx: &SyncSender<Msg>, outbox: &mut VecDeque<Msg>) {
    while let Some(m) = outbox.pop_front() {
        match tx.try_send(m) {
            Ok(()) => {}
            Err(TrySendError::Full(m)) => {
                outbox.push_front(m);
                return;
            }
            Err(TrySendError::Disconnected(_)) => {
                outbox.clear();
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bearing_of_a_published_profile() {
        assert_eq!(
            published_bearing("rig alctr-2017, bearing soft").as_deref(),
            Some("soft")
        );
        assert_eq!(
            published_bearing("controller 10.0.0.2:5005").as_deref(),
            Some("controller 10.0.0.2:5005")
        );
        assert_eq!(published_bearing("  "), None);
    }

    /// The outer message names what failed and its source says why, once: `{:#}` (as `main`
    /// prints it) and the event log's chain read the same.
    #[test]
    fn a_console_error_keeps_its_source() {
        let e = ConsoleError::SpawnSim {
            path: PathBuf::from("/opt/alc/alc-sim"),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        };
        assert_eq!(e.to_string(), "cannot start '/opt/alc/alc-sim'");
        assert_eq!(chain(&e), "cannot start '/opt/alc/alc-sim': no such file");
        assert_eq!(
            format!("{:#}", anyhow::Error::from(e)),
            "cannot start '/opt/alc/alc-sim': no such file"
        );
    }
}
