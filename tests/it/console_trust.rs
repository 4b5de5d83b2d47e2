//! The console an operator trusts with a rig (issue 13): observe mode, who runs and commands a
//! plant, messages in full, `q` during a run, the lease take-over, no claim of a reconnection
//! after a stall (and a new recording folder when the plant really restarted), panel titles
//! that fit. The real `alc console` in a pseudo-terminal, with the helpers of `console_pty.rs`.

use std::thread;
use std::time::{Duration, Instant};

use alc_plant::ipc::{ClientConfig, IpcPlant, list_plants, this_host, this_user};

use super::console_pty::{Sim, Tui, WAIT, signal, tmp};

/// The screen as one line of words: borders gone, runs of blanks one space.
fn words(screen: &str) -> String {
    screen
        .lines()
        .map(|l| l.replace(['│', '┌', '┐', '└', '┘', '─'], " "))
        .collect::<Vec<_>>()
        .join(" ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

/// Waits until plant `name` is listed; its entry.
fn listed(name: &str) -> alc_plant::ipc::PlantEntry {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(e) = list_plants()
            .unwrap_or_default()
            .into_iter()
            .find(|e| e.name == name)
        {
            return e;
        }
        assert!(Instant::now() < deadline, "{name} is not listed");
        thread::sleep(Duration::from_millis(50));
    }
}

/// Waits until the header line holds every one of `words`.
fn header(tui: &Tui, words: &[&str]) {
    tui.wait_until(&format!("a header with {words:?}"), |s| {
        s.lines()
            .next()
            .is_some_and(|l| words.iter().all(|w| l.contains(w)))
    });
}

/// A reason of more than 300 characters (the transport refuses a plant name of 260 bytes)
/// reads in full at 80×24: the status line goes on below its first line.
#[test]
fn a_300_character_refusal_reason_is_shown_in_full() {
    let name = "the shared rig in lab two that nobody may take without asking the lab \
                manager first because it carries the customer bearing of the week and a \
                wrong frequency on it costs a whole day of work to set up again so please \
                ask and wait for the answer before any test";
    let log = tmp("long.log");
    let mut tui = Tui::spawn_with(None, &log, &["--plant", name], (24, 80));
    let reason = format!("cannot connect: invalid plant name '{name}': it is longer than 64 bytes");
    assert!(reason.len() > 300, "{}", reason.len());
    let s = tui.wait_for("longer than 64 bytes");
    assert!(words(&s).contains(&reason), "not in full:\n{s}");
    tui.quit();
}

/// `q` during a run all-stops at once and asks; any other key stays (the run stays stopped),
/// and `q` then quits.
#[test]
fn q_during_a_run_all_stops_and_asks_to_confirm() {
    let log = tmp("quit-run.log");
    let mut tui = Tui::start(&format!("e2e-tq-{}", std::process::id()), &log);
    tui.wait_for("● LIVE");
    tui.wait_for("levitate first");
    tui.press("m");
    tui.wait_for("mode auto");
    tui.press("s");
    tui.wait_for("Start the run");
    tui.press("y");
    tui.wait_until("a running stage", |s| {
        let st = s.lines().nth(1).unwrap_or_default();
        ["SETTLE", "UNCONTROLLED", "IDENTIFY", "ADAPT"]
            .iter()
            .any(|w| st.contains(w))
    });
    tui.press("q");
    tui.wait_for("Quit the console?");
    let safe = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        safe.contains("SAFE_STOP quit asked during a run accepted"),
        "{safe}"
    );
    tui.press("n");
    tui.wait_for("quit cancelled");
    assert!(tui.wait_exit(Duration::from_millis(300)).is_none());
    tui.wait_until("the run stopped", |s| {
        s.lines().nth(1).unwrap_or_default().contains("ABORTED")
    });
    tui.quit();
}

/// `--observe` connects without the lease; a command key and the all-stop are refused with a
/// message, and the plant's lease stays free.
#[test]
fn observe_mode_refuses_a_command() {
    let name = format!("e2e-to-{}", std::process::id());
    let _sim = Sim::start(&name);
    listed(&name);
    let log = tmp("observe.log");
    let mut tui = Tui::spawn_with(None, &log, &["--plant", &name, "--observe"], (30, 100));
    header(&tui, &[&name, "● LIVE", "OBSERVE"]);
    tui.press("l");
    tui.wait_for("levitate: observe mode (--observe)");
    tui.press("x");
    tui.wait_for("ALL-STOP not sent");
    assert!(!listed(&name).controlled, "the observer took the lease");
    tui.quit();
    assert!(!listed(&name).controlled);
}

/// The picker shows who started a foreign plant (user@host, pid) and who holds its lease; the
/// switch asks and says so; the take-over of a live holder is refused naming it, and succeeds
/// once the holder is gone.
#[test]
fn the_picker_names_a_foreign_plants_owner_and_lease_holder_and_the_take_over_waits_for_it() {
    let name = format!("e2e-tp-{}", std::process::id());
    let sim = Sim::start(&name);
    listed(&name);
    let holder = IpcPlant::connect(&name, ClientConfig::default()).unwrap();
    assert!(holder.holds_lease());
    let me = format!("{}@{}", this_user(), this_host());
    let log = tmp("picker.log");
    let mut tui = Tui::start(&format!("e2e-tps-{}", std::process::id()), &log);
    tui.wait_for("● LIVE");
    tui.press("p");
    let s = tui.wait_for(&name);
    let w = words(&s);
    let owner = format!("{me} pid {}", sim.0.id());
    assert!(w.contains(&owner), "no '{owner}':\n{s}");
    let lease = format!("lease {me} pid {}", std::process::id());
    assert!(w.contains(&lease), "no '{lease}':\n{s}");
    assert!(w.contains("bearing soft"), "{s}");
    let row = s.lines().find(|l| l.contains(&name)).unwrap();
    let toks: Vec<&str> = row.split_whitespace().collect();
    let i = toks.iter().position(|t| *t == name).unwrap();
    tui.press(toks[i - 1].trim_start_matches(['│', '>']));
    let s = tui.wait_for("Switch to");
    assert!(words(&s).contains("its lease is held by"), "{s}");
    tui.press("y");
    header(&tui, &[&name, "● LIVE", "observer"]);
    tui.press("T");
    tui.wait_for("Take the lease");
    tui.press("y");
    let s = tui.wait_for("take-over refused");
    assert!(
        words(&s).contains(&format!("held by {me} pid {}", std::process::id())),
        "{s}"
    );
    drop(holder);
    thread::sleep(Duration::from_millis(300));
    tui.press("T");
    tui.wait_for("Take the lease");
    tui.press("y");
    tui.wait_for("lease taken over");
    header(&tui, &["LEASE"]);
    tui.quit();
}

/// A plant stopped (SIGSTOP) and continued is the same process instance: the console says it
/// was lost and that it answers again, never that it reconnected.
#[test]
fn a_stall_of_the_same_plant_is_not_called_a_reconnection() {
    let name = format!("e2e-ts-{}", std::process::id());
    let log = tmp("stall2.log");
    let mut tui = Tui::start(&name, &log);
    tui.wait_for("● LIVE");
    tui.wait_for("landed");
    let pid = listed(&name).pid;
    signal(pid, "-STOP");
    tui.wait_for("plant lost");
    thread::sleep(Duration::from_millis(300));
    signal(pid, "-CONT");
    let s = tui.wait_for("answers again");
    assert!(!s.contains("reconnected"), "{s}");
    header(&tui, &["● LIVE"]);
    thread::sleep(Duration::from_millis(500));
    let s = tui.screen();
    assert!(!s.contains("reconnected") && !s.contains("stale"), "{s}");
    tui.quit();
}

/// No panel title runs into its corner at 80×24 and 120×40, on the live screen of a
/// levitating rig.
#[test]
fn no_panel_title_is_cut_at_80x24_or_120x40() {
    for (rows, cols) in [(24, 80), (40, 120)] {
        let log = tmp(&format!("titles-{cols}.log"));
        let sim = format!("e2e-tt{cols}-{}", std::process::id());
        let mut tui = Tui::spawn_with(Some(&sim), &log, &[], (rows, cols));
        tui.wait_for("● LIVE");
        tui.wait_for("landed");
        tui.press("l");
        let s = tui.wait_for("levitating");
        thread::sleep(Duration::from_millis(500));
        let s = if s.contains("sync") { tui.screen() } else { s };
        for line in s.lines() {
            let chars: Vec<char> = line.chars().collect();
            for (x, c) in chars.iter().enumerate() {
                if *c == '┐' && x > 0 {
                    assert_eq!(chars[x - 1], '─', "a title is cut at {cols}x{rows}:\n{s}");
                }
            }
        }
        tui.quit();
    }
}

/// A plant killed and started again under its name is a new instance: the console says it
/// reconnected (the identification is stale) and records the new instance in a new folder.
#[test]
fn a_restarted_plant_is_a_reconnection_and_gets_a_new_recording_folder() {
    let name = format!("e2e-tr-{}", std::process::id());
    let mut first = Sim::start(&name);
    let old_pid = listed(&name).pid;
    let rec = std::env::temp_dir().join(format!("alc-console-reconnect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&rec);
    let folders = || {
        std::fs::read_dir(&rec).map_or(0, |d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().contains(&name))
                .count()
        })
    };
    let log = tmp("reconnect.log");
    let mut tui = Tui::spawn_in(None, &log, &["--plant", &name], (30, 100), &rec);
    header(&tui, &["● LIVE"]);
    tui.wait_for("recording into");
    assert_eq!(folders(), 1);
    first.0.kill().unwrap();
    first.0.wait().unwrap();
    tui.wait_for("plant lost");
    let _second = Sim::start(&name);
    let deadline = Instant::now() + WAIT;
    while listed(&name).pid == old_pid {
        assert!(
            Instant::now() < deadline,
            "the second instance did not start"
        );
        thread::sleep(Duration::from_millis(50));
    }
    let s = tui.wait_for("plant reconnected");
    assert!(!s.contains("answers again"), "{s}");
    let deadline = Instant::now() + WAIT;
    while folders() < 2 {
        assert!(
            Instant::now() < deadline,
            "no new recording folder:\n{}",
            tui.screen()
        );
        thread::sleep(Duration::from_millis(50));
    }
    tui.quit();
    let _ = std::fs::remove_dir_all(&rec);
}
