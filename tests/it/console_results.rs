//! The console's results end to end (issue 13 items 2–4): on an 80×24 pseudo-terminal, a manual
//! identification on the console's own rig and an automatic one on a plant the test started,
//! reached through the picker; the report screen, the history across the switch, the report
//! `e` writes, and what the session's recording holds after `q`.

use std::path::{Path, PathBuf};
use std::thread;
use std::time::{Duration, Instant};

use serde_json::Value;

use super::console_pty::{Sim, Tui, switch_to, tmp};

/// Long enough for a whole run at real time on a loaded machine.
const RUN_WAIT: Duration = Duration::from_secs(240);

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read '{}': {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// Keeps a screen for the issue's closing note (`target/tmp/console-results-<name>.txt`).
fn keep(name: &str, screen: &str) {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("console-results-{name}.txt"));
    let _ = std::fs::write(&p, screen);
    println!("{name} (80x24):\n{screen}");
}

/// Steps the run with `n` whenever a stage holds, until `until` is on the screen.
fn step_until(tui: &mut Tui, until: &str) -> String {
    let deadline = Instant::now() + RUN_WAIT;
    loop {
        let s = tui.screen();
        if s.contains(until) {
            return s;
        }
        assert!(Instant::now() < deadline, "no {until:?}; the screen:\n{s}");
        if s.contains("[HOLD n]") {
            tui.press("n");
        }
        thread::sleep(Duration::from_millis(150));
    }
}

/// The session's CSV rows as maps of column to field.
fn csv_rows(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            header
                .iter()
                .cloned()
                .zip(rec.iter().map(String::from))
                .collect()
        })
        .collect()
}

/// A field of a CSV row as a number, checked against the run record's value.
fn same_number(row: &std::collections::HashMap<String, String>, col: &str, want: &Value) {
    let got: f64 = row[col]
        .parse()
        .unwrap_or_else(|_| panic!("{col} {:?}", row[col]));
    let want = want.as_f64().unwrap_or_else(|| panic!("{col}: {want}"));
    assert!(
        (got - want).abs() <= 1e-12 * want.abs(),
        "{col}: {got} vs {want}"
    );
}

#[test]
fn an_80x24_session_reports_keeps_history_across_a_switch_and_saves_every_result() {
    let pid = std::process::id();
    let (a, b) = (format!("e2e-ra-{pid}"), format!("e2e-rb-{pid}"));
    let _other = Sim::start(&b);
    let rec = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("console-results-{pid}"));
    let _ = std::fs::remove_dir_all(&rec);
    let log = tmp("results.log");
    let mut tui = Tui::spawn_in(Some(&a), &log, &[], (24, 80), &rec);
    tui.wait_until("the console's own rig live", |s| {
        s.lines()
            .next()
            .is_some_and(|l| l.contains(&a) && l.contains("● LIVE"))
    });
    tui.wait_for("landed");
    // No run yet: `r` says so, `h` shows an empty history.
    tui.press("r");
    tui.wait_for("no run has ended in this session yet");
    tui.press("h");
    tui.wait_for("history · 0 runs");
    tui.press("\x1b");

    // Run 1: manual, on the console's own rig.
    tui.press("l");
    tui.wait_for("levitating");
    tui.press("s");
    tui.wait_for("Start the run");
    tui.press("y");
    step_until(&mut tui, "report · run 1 of 1");
    let report = tui.wait_for("Esc close · h history");
    keep("report", &report);
    assert!(
        report.contains("STRONG") || report.contains("WEAK"),
        "{report}"
    );
    for line in ["force amplitude", "force phase", "stiffness k", "damping c"] {
        let l = report
            .lines()
            .find(|l| l.contains(line))
            .unwrap_or_else(|| panic!("no {line:?} on the report:\n{report}"));
        assert!(l.contains('±'), "no interval on {l:?}");
        assert!(!l.contains('—'), "no value on {l:?}");
    }
    for want in [
        " N ±",
        " N/m ±",
        " N s/m ±",
        "rel. displacement",
        "residual accel",
        "iterations",
    ] {
        assert!(report.contains(want), "{want:?} not on:\n{report}");
    }
    assert!(
        !report.contains("NaN") && !report.contains("inf"),
        "{report}"
    );
    tui.press("\x1b");

    // Run 2: automatic, on the plant the test started, reached through the picker.
    switch_to(&mut tui, &b);
    tui.press("m");
    tui.press("s");
    tui.wait_for("Start the run");
    tui.press("y");
    step_until(&mut tui, "report · run 2 of 2");
    tui.press("h");
    let history = tui.wait_for("history · 2 runs");
    keep("history", &history);
    let row = |n: &str, plant: &str| {
        history
            .lines()
            .find(|l| l.contains(&format!("│> {n} ")) || l.contains(&format!("│  {n} ")))
            .is_some_and(|l| l.contains(plant) && l.contains("650") && l.contains("350"))
    };
    assert!(row("1", "e2e-ra-") && row("2", "e2e-rb-"), "{history}");
    // The second plant was not started by this console: its bearing is the one it publishes.
    assert!(
        history.contains(" soft ") && !history.contains("unknown"),
        "{history}"
    );

    // `e`: a path that is a file is refused, in full; then a directory gets the report.
    let file = rec.join("not-a-dir");
    std::fs::create_dir_all(&rec).unwrap();
    std::fs::write(&file, "x").unwrap();
    tui.press("e");
    tui.wait_for("directory for report.md and results.csv");
    tui.press("\x15");
    // Relative to the console's working directory (the package), so that the message is short.
    let short = file
        .strip_prefix(env!("CARGO_MANIFEST_DIR"))
        .unwrap_or(&file);
    tui.press(&format!("{}\r", short.display()));
    tui.wait_for("is a file, not a directory");
    let out = rec.join("exported");
    tui.press("\x15");
    tui.press(&format!("{}\r", out.display()));
    tui.wait_for("report written into");

    tui.quit();

    // Each connection's recording: closed, with its run's result and stages.
    let recordings: Vec<PathBuf> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("meta.json").is_file())
        .collect();
    let recording = |plant: &str| {
        recordings
            .iter()
            .find(|p| p.file_name().unwrap().to_string_lossy().ends_with(plant))
            .unwrap_or_else(|| panic!("no recording of {plant} in {recordings:?}"))
    };
    let mut results = Vec::new();
    for (n, plant) in [(1, &a), (2, &b)] {
        let dir = recording(plant);
        let meta = json(&dir.join("meta.json"));
        assert_eq!(meta["finished"], Value::Bool(true), "{}", dir.display());
        let runs = meta["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 1, "{meta}");
        assert_eq!(runs[0]["result_json"], format!("run-{n}/result.json"));
        let stages = meta["stages"].as_array().unwrap();
        assert!(
            stages.len() >= 3
                && stages.iter().all(|s| s["label"]
                    .as_str()
                    .unwrap()
                    .starts_with(&format!("run {n} "))),
            "{meta}"
        );
        let profiles = meta["profiles"].as_array().unwrap();
        if n == 1 {
            // The console's own rig: the profiles it was built from, with their text.
            let names: Vec<&str> = profiles
                .iter()
                .map(|p| p["name"].as_str().unwrap())
                .collect();
            assert!(
                names.len() == 3 && names.iter().any(|p| p.ends_with("bearings/soft.toml")),
                "{names:?}"
            );
            assert!(
                profiles
                    .iter()
                    .all(|p| !p["text"].as_str().unwrap().is_empty())
            );
        } else {
            assert!(
                profiles.is_empty(),
                "a plant the console did not start: {meta}"
            );
        }
        let result = json(&dir.join(format!("run-{n}/result.json")));
        assert!(
            result["coefficients"]["stiffness_n_m"].is_number(),
            "{result}"
        );
        results.push(result);
    }
    assert_eq!(results[0]["bearing"], "soft");
    assert_eq!(results[1]["bearing"], "soft", "as the plant publishes it");

    // The session's results.csv, row by row against the run records.
    let session = csv_rows(&rec.join("results.csv"));
    assert_eq!(session.len(), 2);
    for (row, result) in session.iter().zip(&results) {
        same_number(row, "force_n", &result["identified_force"]["amplitude_n"]);
        same_number(
            row,
            "stiffness_n_m",
            &result["coefficients"]["stiffness_n_m"],
        );
        same_number(
            row,
            "damping_n_s_m",
            &result["coefficients"]["damping_n_s_m"],
        );
        same_number(
            row,
            "damping_u95_pct",
            &result["uncertainty"]["damping_pct"],
        );
        assert_eq!(row["result"], result["result"].as_str().unwrap());
    }
    assert_eq!(session[0]["plant"], a);
    assert_eq!(session[1]["plant"], b);

    // The exported report: the same rows, and the Markdown with each run in full.
    let exported = csv_rows(&out.join("results.csv"));
    assert_eq!(exported, session);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    println!("report.md:\n{md}");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    println!("results.csv:\n{csv}");
    for (n, result) in results.iter().enumerate() {
        let class = result["result"].as_str().unwrap();
        assert!(md.contains(&format!("## Run {} — {class}", n + 1)), "{md}");
        let force = result["identified_force"]["amplitude_n"].as_f64().unwrap();
        assert!(
            md.contains(&format!("- force amplitude: {force:.2} N ±")),
            "{md}"
        );
    }
    assert!(
        md.contains("- stiffness k: ") && md.contains("- damping c: "),
        "{md}"
    );
    let _ = std::fs::remove_dir_all(&rec);
}
