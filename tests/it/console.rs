//! The operator console end to end (issue 6): the real `alc console` in a pseudo-terminal,
//! read through a VT100 emulator, on `alc-sim` plants it or the test started.
//!
//! Each console is made hermetic with `ALC_CONSOLE_SPAWN_SIM=<unique name>`: it starts its own
//! simulation whatever else runs. Waits are for text on the screen, with generous timeouts; the
//! only duration asserted is the 2 s within which a signal must end the console.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use portable_pty::{CommandBuilder, MasterPty, PtySize, native_pty_system};

pub(super) const WAIT: Duration = Duration::from_secs(40);

pub(super) fn alc_sim() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_BIN_EXE_alc")).with_file_name("alc-sim");
    assert!(
        p.exists(),
        "'{}' is missing: build it with `cargo build -p alc-sim --features bin`",
        p.display()
    );
    p
}

pub(super) fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("alc-console-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// A console in a pseudo-terminal.
pub(super) struct Tui {
    parser: Arc<Mutex<vt100::Parser>>,
    writer: Option<Box<dyn Write + Send>>,
    master: Option<Box<dyn MasterPty + Send>>,
    child: Box<dyn portable_pty::Child + Send + Sync>,
    hangup: Arc<AtomicBool>,
    reader: Option<thread::JoinHandle<()>>,
}

impl Tui {
    pub(super) fn start(sim: &str, log: &PathBuf) -> Tui {
        Tui::spawn(Some(sim), log)
    }

    /// `sim`: the name of the console's own simulated rig (`ALC_CONSOLE_SPAWN_SIM`); `None`:
    /// the console as an operator starts it, with no plant named.
    fn spawn(sim: Option<&str>, log: &PathBuf) -> Tui {
        Tui::spawn_with(sim, log, &[], (30, 100))
    }

    /// [`Tui::spawn`] with more arguments of `alc console` and a terminal of `(rows, cols)`.
    pub(super) fn spawn_with(
        sim: Option<&str>,
        log: &PathBuf,
        args: &[&str],
        (rows, cols): (u16, u16),
    ) -> Tui {
        let pair = native_pty_system()
            .openpty(PtySize {
                rows,
                cols,
                pixel_width: 0,
                pixel_height: 0,
            })
            .unwrap();
        let mut cmd = CommandBuilder::new(env!("CARGO_BIN_EXE_alc"));
        cmd.arg("console");
        // The console records by default; keep its recordings out of the home folder.
        let recordings =
            std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("console-recordings");
        cmd.arg("--record-dir");
        cmd.arg(recordings.as_os_str());
        for a in args {
            cmd.arg(a);
        }
        cmd.env("TERM", "xterm-256color");
        match sim {
            Some(sim) => cmd.env("ALC_CONSOLE_SPAWN_SIM", sim),
            None => cmd.env_remove("ALC_CONSOLE_SPAWN_SIM"),
        }
        cmd.env("ALC_CONSOLE_SAFE_LOG", log);
        cmd.env_remove("NO_COLOR");
        let child = pair.slave.spawn_command(cmd).unwrap();
        drop(pair.slave);
        let parser = Arc::new(Mutex::new(vt100::Parser::new(
            std::num::NonZeroU16::new(rows).unwrap(),
            std::num::NonZeroU16::new(cols).unwrap(),
            0,
        )));
        let hangup = Arc::new(AtomicBool::new(false));
        let mut reader = pair.master.try_clone_reader().unwrap();
        let writer = pair.master.take_writer().unwrap();
        let p = Arc::clone(&parser);
        let h = Arc::clone(&hangup);
        let reader = thread::spawn(move || {
            let mut buf = [0u8; 8192];
            // The console redraws every frame while a plant is live, so a read returns often
            // and the hang-up flag is seen soon; then this last master fd closes.
            while !h.load(Ordering::SeqCst) {
                match reader.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => p.lock().unwrap().process(&buf[..n]),
                }
            }
        });
        Tui {
            parser,
            writer: Some(writer),
            master: Some(pair.master),
            child,
            hangup,
            reader: Some(reader),
        }
    }

    pub(super) fn screen(&self) -> String {
        self.parser.lock().unwrap().screen().contents()
    }

    pub(super) fn wait_for(&self, what: &str) -> String {
        self.wait_until(what, |s| s.contains(what))
    }

    pub(super) fn wait_until(&self, what: &str, pred: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + WAIT;
        loop {
            let s = self.screen();
            if pred(&s) {
                return s;
            }
            if Instant::now() > deadline {
                panic!("timed out waiting for {what:?}; the screen:\n{s}");
            }
            thread::sleep(Duration::from_millis(50));
        }
    }

    pub(super) fn press(&mut self, keys: &str) {
        let w = self.writer.as_mut().unwrap();
        w.write_all(keys.as_bytes()).unwrap();
        w.flush().unwrap();
        thread::sleep(Duration::from_millis(60));
    }

    pub(super) fn pid(&self) -> u32 {
        self.child.process_id().unwrap()
    }

    /// Waits for the console to end; its exit status and how long it took.
    pub(super) fn wait_exit(
        &mut self,
        limit: Duration,
    ) -> Option<(portable_pty::ExitStatus, Duration)> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some((st, t0.elapsed()));
            }
            thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// Closes every master fd: the kernel hangs the terminal up (SIGHUP), as when SSH drops.
    fn hang_up(&mut self) {
        self.hangup.store(true, Ordering::SeqCst);
        drop(self.writer.take());
        drop(self.master.take());
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A plant the test starts itself.
pub(super) struct Sim(pub(super) Child);

impl Sim {
    pub(super) fn start(name: &str) -> Sim {
        Sim(Command::new(alc_sim())
            .args([
                "--name",
                name,
                "--pace",
                "realtime",
                "--start",
                "levitating",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap())
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        thread::sleep(Duration::from_millis(200));
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(super) fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig} {pid}");
}

/// The number after `label` on the screen line that holds it.
fn number_after(screen: &str, label: &str) -> f64 {
    let line = screen
        .lines()
        .find(|l| l.contains(label))
        .unwrap_or_else(|| panic!("no {label:?} on the screen:\n{screen}"));
    let rest = &line[line.find(label).unwrap() + label.len()..];
    rest.split_whitespace()
        .next()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no number after {label:?} in {line:?}"))
}

/// Picks `name` in the plant picker and confirms the switch.
fn switch_to(tui: &mut Tui, name: &str) {
    tui.press("p");
    let s = tui.wait_for(name);
    let row = s
        .lines()
        .find(|l| l.contains(name) && (l.contains("free") || l.contains("leased")))
        .unwrap_or_else(|| panic!("no picker row for {name}:\n{s}"));
    let toks: Vec<&str> = row.split_whitespace().collect();
    let i = toks.iter().position(|t| *t == name).unwrap();
    let digit = toks[i - 1].trim_start_matches(['│', '>']);
    tui.press(digit);
    tui.wait_for("Switch to");
    tui.press("y");
    tui.wait_until(&format!("{name} live"), |s| {
        s.lines()
            .next()
            .is_some_and(|l| l.contains(name) && l.contains("● LIVE"))
    });
}

#[test]
fn console_runs_a_manual_identification_switches_plants_and_quits() {
    let pid = std::process::id();
    let (a, b) = (format!("e2e-a-{pid}"), format!("e2e-b-{pid}"));
    let _other = Sim::start(&b);
    let log = tmp("main.log");
    let mut tui = Tui::start(&a, &log);
    tui.wait_until("live console-started sim", |s| {
        s.lines()
            .next()
            .is_some_and(|l| l.contains(&a) && l.contains("● LIVE"))
    });
    tui.wait_for("landed");
    tui.press("l");
    tui.wait_for("levitating");
    tui.press("t");
    tui.wait_for("frequency rad/s");
    tui.press("650\t350\r");
    tui.wait_for("test point 650 rad/s, 350 N");
    tui.press("s");
    tui.wait_for("Start the run");
    tui.press("y");
    tui.wait_for("SETTLE");
    // Manual mode: every stage waits for `n`.
    let deadline = Instant::now() + Duration::from_secs(180);
    let mut steps = 0;
    let screen = loop {
        let s = tui.screen();
        if s.contains("REPORT") && s.contains("force · report") {
            break s;
        }
        assert!(!s.contains("ABORTED"), "the run aborted:\n{s}");
        assert!(Instant::now() < deadline, "no report; the screen:\n{s}");
        if s.contains("[HOLD n]") {
            tui.press("n");
            steps += 1;
            tui.wait_until("the step to be taken", |s| {
                !s.contains("[HOLD n]") || s.contains("REPORT")
            });
        }
        thread::sleep(Duration::from_millis(100));
    };
    assert!(steps >= 4, "{steps} manual steps:\n{screen}");
    let id = number_after(&screen, "identified");
    let truth = number_after(&screen, "true");
    assert!(
        (id - truth).abs() < 0.01 * truth,
        "identified {id} N, true {truth} N:\n{screen}"
    );
    switch_to(&mut tui, &b);
    switch_to(&mut tui, &a);
    tui.press("q");
    let (st, _) = tui
        .wait_exit(Duration::from_secs(10))
        .expect("the console did not quit");
    assert!(st.success(), "exit status {st:?}");
    thread::sleep(Duration::from_millis(100));
    let p = tui.parser.lock().unwrap();
    assert!(
        !p.screen().alternate_screen(),
        "the terminal was not restored"
    );
    let safe = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(safe.contains("SAFE_STOP plant switch"), "{safe}");
    assert!(safe.contains("SAFE_STOP quit"), "{safe}");
}

#[test]
fn sighup_all_stops_and_exits_within_two_seconds() {
    let log = tmp("hup.log");
    let mut tui = Tui::start(&format!("e2e-h-{}", std::process::id()), &log);
    tui.wait_for("● LIVE");
    tui.wait_for("landed");
    tui.hang_up();
    let (_, took) = tui
        .wait_exit(Duration::from_secs(5))
        .expect("the console outlived the hang-up");
    assert!(took < Duration::from_secs(2), "took {took:?}");
    let safe = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(safe.contains("SAFE_STOP SIGHUP accepted"), "{safe:?}");
}

#[test]
fn sigterm_all_stops_restores_the_terminal_and_exits_within_two_seconds() {
    let log = tmp("term.log");
    let mut tui = Tui::start(&format!("e2e-t-{}", std::process::id()), &log);
    tui.wait_for("● LIVE");
    tui.wait_for("landed");
    signal(tui.pid(), "-TERM");
    let (st, took) = tui
        .wait_exit(Duration::from_secs(5))
        .expect("the console outlived SIGTERM");
    assert!(took < Duration::from_secs(2), "took {took:?}");
    assert!(st.success(), "{st:?}");
    let safe = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(safe.contains("SAFE_STOP SIGTERM accepted"), "{safe:?}");
    thread::sleep(Duration::from_millis(100));
    assert!(!tui.parser.lock().unwrap().screen().alternate_screen());
}

#[test]
fn a_stalled_plant_shows_plant_lost_while_keys_still_work() {
    let name = format!("e2e-s-{}", std::process::id());
    let log = tmp("stall.log");
    let mut tui = Tui::start(&name, &log);
    tui.wait_for("● LIVE");
    tui.wait_for("landed");
    let deadline = Instant::now() + WAIT;
    let sim_pid = loop {
        let plants = alc_plant::ipc::list_plants().unwrap_or_default();
        if let Some(e) = plants.iter().find(|e| e.name == name) {
            break e.pid;
        }
        assert!(Instant::now() < deadline, "{name} is not listed");
        thread::sleep(Duration::from_millis(100));
    };
    signal(sim_pid, "-STOP");
    tui.wait_for("plant lost");
    tui.press("?");
    tui.wait_for("close this help");
    tui.press("\x1b");
    tui.wait_until("help closed", |s| !s.contains("close this help"));
    signal(sim_pid, "-CONT");
    tui.press("q");
    let (st, _) = tui
        .wait_exit(Duration::from_secs(10))
        .expect("the console did not quit");
    assert!(st.success(), "{st:?}");
}

#[test]
fn a_console_on_a_replay_shows_the_recording_and_its_commands_are_refused() {
    // A recorded run to play back.
    let rec = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&rec);
    let out = Command::new(env!("CARGO_BIN_EXE_alc"))
        .args(["run", "--freq-rad-s", "650", "--force-n", "350", "--record"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Played back slowly (a fifth of real time), so the console has time to look at it.
    let name = format!("e2e-r-{}", std::process::id());
    let replay = PathBuf::from(env!("CARGO_BIN_EXE_alc")).with_file_name("alc-replay");
    let child = Command::new(replay)
        .args(["--name", &name, "--pace", "0.2"])
        .arg(&rec)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let _replay = Sim(child);
    let log = tmp("replay.log");
    let mut tui = Tui::start(&format!("e2e-rs-{}", std::process::id()), &log);
    tui.wait_for("● LIVE");
    switch_to(&mut tui, &name);
    let s = tui.wait_for("replay");
    assert!(s.lines().next().is_some_and(|l| l.contains(&name)), "{s}");
    // The recorded run as it was: its frequency, its shakers on, its acceleration trace.
    let s = tui.wait_for("@650 rad/s");
    assert!(
        s.contains(&format!("{name} (replay)")) && s.contains("SHAKERS ON"),
        "{s}"
    );
    // Any command is refused with the replay's reason.
    tui.press("l");
    tui.wait_for("cannot be commanded");
    tui.press("q");
    let (st, _) = tui
        .wait_exit(Duration::from_secs(10))
        .expect("the console did not quit");
    assert!(st.success(), "{st:?}");
}

/// Issue 12 in the console: a start on a landed plant (`s`, `y`, no `l`; the footer says
/// "levitate first") lifts off before it excites and runs; the plant killed during the run
/// ends it there: the stage leaves the run (ABORTED), `n` sends nothing, and the frozen panels
/// say "stale".
#[test]
fn a_killed_plant_ends_the_console_run_and_marks_the_panels_stale() {
    let name = format!("e2e-k-{}", std::process::id());
    let log = tmp("killed.log");
    let mut tui = Tui::start(&name, &log);
    tui.wait_for("● LIVE");
    tui.wait_for("levitate first");
    tui.press("m");
    tui.wait_for("mode auto");
    tui.press("s");
    tui.wait_for("Start the run");
    tui.press("y");
    let stage = |s: &str| s.lines().nth(1).unwrap_or_default().to_string();
    tui.wait_until("identify or adapt", |s| {
        let st = stage(s);
        assert!(!st.contains("ABORTED"), "the run aborted:\n{s}");
        st.contains("IDENTIFY") || st.contains("ADAPT")
    });
    let plants = alc_plant::ipc::list_plants().unwrap_or_default();
    let sim_pid = plants.iter().find(|e| e.name == name).unwrap().pid;
    signal(sim_pid, "-KILL");
    tui.wait_until("the run to end", |s| stage(s).contains("ABORTED"));
    let s = tui.wait_for("stale · gaps mm");
    assert!(s.contains("stale · force"), "{s}");
    tui.press("n");
    let s = tui.wait_for("next: the plant is lost");
    assert!(stage(&s).contains("ABORTED"), "{s}");
    tui.press("q");
    let (st, _) = tui
        .wait_exit(Duration::from_secs(10))
        .expect("the console did not quit");
    assert!(st.success(), "{st:?}");
}

/// Started with no `--plant` beside another operator's plant, the console starts and uses its
/// own simulated rig: it never attaches to the plant that is merely running, and that plant's
/// lease stays free.
#[test]
fn a_console_beside_a_foreign_plant_uses_its_own_rig() {
    let foreign = format!("e2e-foreign-{}", std::process::id());
    let _sim = Sim::start(&foreign);
    let deadline = Instant::now() + WAIT;
    while !alc_plant::ipc::list_plants()
        .unwrap_or_default()
        .iter()
        .any(|e| e.name == foreign)
    {
        assert!(Instant::now() < deadline, "the foreign plant did not start");
        thread::sleep(Duration::from_millis(50));
    }
    let log = tmp("foreign.log");
    let mut tui = Tui::spawn(None, &log);
    let s = tui.wait_for("● LIVE");
    let own = format!("sim-{}", tui.pid());
    let header = s.lines().next().unwrap_or_default();
    assert!(
        header.contains(&own),
        "the console is not on its own rig:\n{s}"
    );
    assert!(!header.contains(&foreign), "{s}");
    let plants = alc_plant::ipc::list_plants().unwrap_or_default();
    let f = plants.iter().find(|e| e.name == foreign).unwrap();
    assert!(!f.controlled, "the console took the foreign plant's lease");
    tui.press("q");
    let (st, _) = tui
        .wait_exit(Duration::from_secs(10))
        .expect("the console did not quit");
    assert!(st.success(), "{st:?}");
    // It quit without touching the foreign plant, which still runs, free.
    let plants = alc_plant::ipc::list_plants().unwrap_or_default();
    let f = plants.iter().find(|e| e.name == foreign).unwrap();
    assert!(!f.controlled);
}
