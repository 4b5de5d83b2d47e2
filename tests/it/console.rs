//! The operator console end to end (issue 6): the real `alc console` in a pseudo-terminal,
//! read through a VT100 emulator, on `alc-sim` plants it or the test started.
//!
//! Each console is made hermetic with `ALC_CONSOLE_SPAWN_SIM=<unique name>`: it starts its own
//! simulation whatever else runs. Waits are for text on the screen, with generous timeouts; the
//! only duration asserted is the 2 s within which a signal must end the console.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use super::console_pty::{Sim, Tui, WAIT, number_after, signal, switch_to, tmp};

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
    let mut report_closed = false;
    let screen = loop {
        let s = tui.screen();
        // The report screen opens at the end of the run (console_results checks it), once the
        // shell has saved the run, which may be after the panels show the report stage; Esc
        // shows the panels again. The picker key below must not land on the report screen.
        if s.contains("report · run ") {
            tui.press("\x1b");
            report_closed = true;
            continue;
        }
        if report_closed && s.contains("REPORT") && s.contains("force · report") {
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
    tui.quit();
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
    tui.quit();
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
    tui.quit();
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
    tui.quit();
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
    tui.quit();
    // It quit without touching the foreign plant, which still runs, free.
    let plants = alc_plant::ipc::list_plants().unwrap_or_default();
    let f = plants.iter().find(|e| e.name == foreign).unwrap();
    assert!(!f.controlled);
}
