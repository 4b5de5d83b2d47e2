//! The `alc` command line as a user meets it: the real binary on broken pipes, missing and bad
//! values, the documented exit codes, campaign directories and shard merges (issue 17 item 2,
//! issue 12 item 4).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common::profiles;

fn alc() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_alc"));
    c.env("ALC_PROFILES", profiles());
    c
}

/// Runs `alc ARGS` to the end.
fn run(args: &[&str]) -> Output {
    alc().args(args).output().expect("run alc")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Asserts the exit code and that nothing panicked.
fn assert_code(o: &Output, code: i32, what: &str) {
    let err = stderr(o);
    assert!(!err.contains("panicked"), "{what}: a panic: {err}");
    assert_eq!(
        o.status.code(),
        Some(code),
        "{what}: stdout {} stderr {err}",
        stdout(o)
    );
}

/// A fresh scratch directory for one test, under the target folder.
fn scratch(name: &str) -> PathBuf {
    super::common::scratch(&format!("alc-cli-{name}"))
}

/// Starts `alc ARGS` with its stdout a pipe whose reader has gone, and waits for it.
fn with_closed_stdout(args: &[&str]) -> Output {
    let mut child = alc()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    child.wait_with_output().unwrap()
}

#[test]
fn a_closed_output_pipe_ends_each_command_quietly() {
    for args in [
        &["check", "--bearing", "soft"][..],
        &["plants"][..],
        &["run", "--freq-rad-s", "650", "--force-n", "350"][..],
        &["design", "magnets", "--out"][..],
    ] {
        let out_s = scratch("pipe-design").display().to_string();
        let mut args = args.to_vec();
        if args.last() == Some(&"--out") {
            args.push(&out_s);
        }
        let o = with_closed_stdout(&args);
        assert_code(&o, 0, &format!("alc {}", args.join(" ")));
        assert!(stderr(&o).is_empty(), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn reading_one_line_and_closing_the_pipe_is_not_an_error() {
    // `alc check | head -1`: the reader takes the first line and goes.
    use std::io::BufRead;
    let mut child = alc()
        .arg("check")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.contains("rig '"), "{first}");
    let o = child.wait_with_output().unwrap();
    assert_code(&o, 0, "alc check | head -1");
}

#[test]
fn design_stiffness_takes_the_readme_form_and_names_a_missing_flag() {
    let o = run(&[
        "design",
        "stiffness",
        "--from-masses-kg",
        "60,50",
        "--stiffness-n-m",
        "7e7",
        "--to-masses-kg",
        "22.319,20.870",
    ]);
    assert_code(&o, 0, "the README's form");
    assert!(
        stdout(&o).contains("equivalent stiffness"),
        "{}",
        stdout(&o)
    );
    let spaced = run(&[
        "design",
        "stiffness",
        "--from-masses-kg",
        "60",
        "50",
        "--stiffness-n-m",
        "7e7",
        "--to-masses-kg",
        "22.319",
        "20.870",
    ]);
    assert_code(&spaced, 0, "masses as two values");
    assert_eq!(stdout(&spaced), stdout(&o));
    let o = run(&["design", "stiffness", "--stiffness-n-m", "7e7"]);
    assert_code(&o, 2, "missing masses");
    assert!(stderr(&o).contains("--from-masses-kg"), "{}", stderr(&o));
    let o = run(&[
        "design",
        "stiffness",
        "--from-masses-kg",
        "60",
        "--stiffness-n-m",
        "7e7",
        "--to-masses-kg",
        "22.319,20.870",
    ]);
    assert_code(&o, 2, "one mass");
    assert!(stderr(&o).contains("--from-masses-kg"), "{}", stderr(&o));
}

#[test]
fn help_lists_the_exit_codes() {
    let o = run(&["--help"]);
    assert_code(&o, 0, "alc --help");
    let help = stdout(&o);
    for line in [
        "Exit codes:",
        "  2  bad input",
        "  3  ",
        "  4  ",
        "  5  a plant",
    ] {
        assert!(help.contains(line), "'{line}' missing from {help}");
    }
}

#[test]
fn a_strong_run_exits_0_and_a_failure_4() {
    let o = run(&["run", "--freq-rad-s", "650", "--force-n", "350"]);
    assert_code(&o, 0, "a strong run");
    assert!(stdout(&o).contains("result: strong"), "{}", stdout(&o));
    // At 1280 rad/s the soft bearing's cancellation needs more than the shaker's 1110 N.
    let args = [
        "run",
        "--freq-rad-s",
        "1280",
        "--force-n",
        "350",
        "--bearing",
        "soft",
    ];
    let o = run(&args);
    assert_code(&o, 4, "a failure");
    assert!(stdout(&o).contains("result: failure"), "{}", stdout(&o));
    let mut json = args.to_vec();
    json.push("--json");
    let o = run(&json);
    assert_code(&o, 4, "a failure, --json");
    assert!(
        stdout(&o).contains(r#""result":"failure""#),
        "{}",
        stdout(&o)
    );
    // A failure identified nothing: the force last applied is not claimed as the bearing's,
    // while what was measured (the residual, the relative displacement) is still reported.
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    for key in ["identified_force", "error", "coefficients"] {
        assert!(v[key].is_null(), "{key}: {v}");
    }
    for key in ["amplitude_pct", "phase_deg", "stiffness_pct", "damping_pct"] {
        assert!(v["uncertainty"][key].is_null(), "uncertainty.{key}: {v}");
    }
    assert!(v["residual_accel_m_s2"].as_f64().is_some(), "{v}");
    assert!(!stdout(&o).contains("NaN"));
}

#[test]
fn bad_input_exits_2_before_anything_runs() {
    for (args, says) in [
        (
            &["run", "--freq-rad-s", "5", "--force-n", "350"][..],
            "refused",
        ),
        (
            &["run", "--freq-rad-s", "nan", "--force-n", "350"][..],
            "finite",
        ),
        (&["run", "--force-n", "350"][..], "--freq-rad-s"),
        (
            &[
                "run",
                "--freq-rad-s",
                "650",
                "--force-n",
                "350",
                "--seed",
                "3",
            ][..],
            "--seed",
        ),
        (
            &["run", "--freq-rad-s", "5e-324", "--force-n", "350"][..],
            "test frequency '5e-324 rad/s' is outside the plant's range 10 to 15708 rad/s",
        ),
        (
            &["run", "--freq-rad-s", "5", "--force-n", "350"][..],
            "test frequency '5 rad/s' is outside the plant's range 10 to 15708 rad/s",
        ),
        (
            &["run", "--freq-rad-s", "650", "--force-n", "1000"][..],
            "excitation '1000 N' + static '175 N' exceeds the shaker limit '1110 N'",
        ),
        (
            &[
                "run",
                "--freq-rad-s",
                "650",
                "--force-n",
                "350",
                "--static-n=-1",
            ][..],
            "static preload '-1 N' is outside the plant's range 0 to 1110 N",
        ),
        (
            &["run", "--freq-rad-s", "650", "--force-n", "inf"][..],
            "excitation amplitude 'inf N' is not a finite number",
        ),
        (
            &[
                "run",
                "--freq-rad-s",
                "650",
                "--force-n",
                "350",
                "--static-n",
                "NaN",
            ][..],
            "static preload 'NaN N' is not a finite number",
        ),
        (
            &["run", "--freq-rad-s", "inf", "--force-n", "350"][..],
            "test frequency 'inf rad/s' is not a finite number",
        ),
        (
            &[
                "run",
                "--freq-rad-s",
                "650",
                "--force-n",
                "350",
                "--phase-deg",
                "nan",
            ][..],
            "--phase-deg 'NaN' is not a finite number",
        ),
        (&["bench", "--seconds", "1e12"][..], "(0, 60]"),
        (&["bench", "--seconds", "0"][..], "(0, 60]"),
    ] {
        let o = run(args);
        assert_code(&o, 2, &args.join(" "));
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn an_unknown_profile_name_lists_the_valid_ones() {
    let o = run(&[
        "run",
        "--bearing",
        "sofft",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
    ]);
    assert_code(&o, 2, "--bearing sofft");
    let err = stderr(&o);
    assert!(
        err.contains("'sofft'") && err.contains("soft, stiff"),
        "{err}"
    );
    let o = run(&["campaign", "quik", "--out", "never-written"]);
    assert_code(&o, 2, "campaign quik");
    assert!(stderr(&o).contains("quick"), "{}", stderr(&o));
    assert!(!Path::new("never-written").exists());
}

#[test]
fn a_plant_that_is_not_running_exits_5() {
    let name = crate::common::unique("absent");
    let o = run(&[
        "run",
        "--plant",
        &name,
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
    ]);
    assert_code(&o, 5, "--plant of no running plant");
    assert!(stderr(&o).contains(&name), "{}", stderr(&o));
}

#[test]
fn campaign_out_refuses_a_foreign_directory_and_threads_are_bounded() {
    let dir = scratch("foreign");
    std::fs::write(dir.join("notes.txt"), "mine\n").unwrap();
    let d = dir.display().to_string();
    let o = run(&["campaign", "quick", "--out", &d, "--no-report"]);
    assert_code(&o, 2, "a non-empty directory");
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    assert!(!dir.join("campaign.toml").exists());
    assert!(!dir.join("runs.csv").exists());
    let empty = scratch("threads");
    let e = empty.display().to_string();
    for t in ["0", "100000"] {
        let o = run(&["campaign", "quick", "--out", &e, "--threads", t]);
        assert_code(&o, 2, &format!("--threads {t}"));
        assert!(stderr(&o).contains("outside 1..="), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read_dir(&empty).unwrap().count(), 0);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}

/// A campaign of two runs at one test point, without errors or compensation.
fn tiny_campaign(dir: &Path) -> PathBuf {
    let p = profiles();
    let text = format!(
        r#"name = "tiny"
seed = 5
rig = "{rig}"
runs_per_cell = 2
static_n = 175.0
excitation_phase_deg = 0.0
freqs_rad_s = [650.0]
[[bearings]]
name = "soft"
profile = "{soft}"
[loads]
compensated = false
fixed_amplitudes_n = [350.0]
"#,
        rig = p.join("rig/alctr-2017.toml").display(),
        soft = p.join("bearings/soft.toml").display(),
    );
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn merge_refuses_missing_shards_unless_partial() {
    let root = scratch("merge");
    let profile = tiny_campaign(&root);
    let profile = profile.display().to_string();
    let shard = |k: u32| {
        let d = root.join(format!("s{k}")).display().to_string();
        let o = run(&[
            "campaign",
            &profile,
            "--out",
            &d,
            "--shard",
            &format!("{k}/2"),
            "--threads",
            "1",
            "--no-report",
        ]);
        assert_code(&o, 0, &format!("shard {k}/2"));
        d
    };
    let s1 = shard(1);
    let half = root.join("half").display().to_string();
    let o = run(&["campaign", "merge", &s1, "--out", &half]);
    assert_code(&o, 2, "merge of 1 of 2 shards");
    assert!(
        stderr(&o).contains("1 of 2 runs are missing, of shard 2/2 (not given)"),
        "{}",
        stderr(&o)
    );
    assert!(!Path::new(&half).join("runs.csv").exists());
    let o = run(&["campaign", "merge", &s1, "--out", &half, "--partial"]);
    assert_code(&o, 0, "merge --partial");
    assert!(stdout(&o).contains("partial, 1 missing"), "{}", stdout(&o));
    let marker = std::fs::read_to_string(Path::new(&half).join("PARTIAL")).unwrap();
    assert!(marker.starts_with("partial campaign: 1 of 2"), "{marker}");
    let o = run(&["report", &half]);
    assert_code(&o, 0, "report of a partial campaign");
    let report = std::fs::read_to_string(Path::new(&half).join("report.md")).unwrap();
    let first = report.lines().next().unwrap();
    assert!(
        first.contains("partial campaign: 1 of 2 runs are missing"),
        "{first}"
    );
    let s2 = shard(2);
    let all = root.join("all").display().to_string();
    let o = run(&["campaign", "merge", &s1, &s2, "--out", &all]);
    assert_code(&o, 0, "merge of every shard");
    assert!(!Path::new(&all).join("PARTIAL").exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// Each run reports its 95 % intervals, and "strong" needs the amplitude interval within the
/// bound: a tighter `--strong-max-amplitude-pct` than the run's interval makes it weak (exit 3).
#[test]
fn a_run_reports_its_uncertainty_and_the_strong_bound_makes_it_weak() {
    let args = [
        "run",
        "--bearing",
        "soft",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--errors",
        "thesis-table2",
        "--seed",
        "1",
        "--json",
    ];
    let strong = run(&args);
    assert_code(&strong, 0, "a strong run");
    let v: serde_json::Value = serde_json::from_str(&stdout(&strong)).unwrap();
    assert_eq!(v["result"], "strong");
    let u = &v["uncertainty"];
    for key in ["amplitude_pct", "phase_deg", "stiffness_pct", "damping_pct"] {
        let x = u[key].as_f64().unwrap_or(f64::NAN);
        assert!(x > 0.0 && x < 5.0, "{key}: {u}");
    }
    let bound = format!("{}", u["amplitude_pct"].as_f64().unwrap_or(0.0) / 2.0);
    let mut tight = args.to_vec();
    tight.extend(["--strong-max-amplitude-pct", bound.as_str()]);
    let weak = run(&tight);
    assert_code(&weak, 3, "a run above the strong bound");
    let v: serde_json::Value = serde_json::from_str(&stdout(&weak)).unwrap();
    assert_eq!(v["result"], "weak");
    let reason = v["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("above the bound for strong"), "{reason}");
    let text = run(&args[..args.len() - 1]);
    assert!(stdout(&text).contains(" ± "), "{}", stdout(&text));
    let bad = run(&[&args[..], &["--strong-max-amplitude-pct", "0"]].concat());
    assert_code(&bad, 2, "a bound that is not positive");
}

/// `alc check` on a campaign checks what it refers to: a missing rig, bearing or error file, and
/// a test frequency or load outside the plant's limits, are each refused (exit 2) by name.
/// `alc check` knows procedure profiles, shipped (by their folder) or anywhere (by their
/// contents), and refuses a bad settle figure naming the file and the key.
#[test]
fn check_validates_procedure_profiles() {
    let strict = profiles().join("procedures/alc-strict.toml");
    let o = run(&["check", strict.to_str().unwrap()]);
    assert_code(&o, 0, "alc-strict");
    assert!(
        stdout(&o).contains("procedure 'alc-strict': 7 iterations, 2 attempts, settle at 1e-6"),
        "{}",
        stdout(&o)
    );
    let root = scratch("check-procedure");
    let bad = root.join("p.toml");
    let text = std::fs::read_to_string(&strict).unwrap();
    std::fs::write(
        &bad,
        text.replace("noise_factor = 1.5", "noise_factor = -1.0"),
    )
    .unwrap();
    let o = run(&["check", bad.to_str().unwrap()]);
    assert_code(&o, 2, "a negative noise factor");
    let want = format!(
        "{}: key 'settle.noise_factor': '-1' must be a finite positive number",
        bad.display()
    );
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));
}

/// `alc run --rejection force-free` runs on the thesis campaign's levitation, and the JSON says
/// what it identified; a bad name and a plant process (which has its own levitation) are refused
/// with exit 2.
#[test]
fn run_rejection_selects_the_levitation_in_process_only() {
    let o = run(&[
        "run",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--rejection",
        "force-free",
        "--procedure",
        "alc-strict",
        "--json",
    ]);
    assert_code(&o, 0, "alc run --rejection force-free");
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["result"], "strong", "{v}");
    let err = v["error"]["amplitude_pct"].as_f64().unwrap();
    assert!(err.abs() < 1e-4, "{v}");
    let o = run(&[
        "run",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--rejection",
        "magic",
    ]);
    assert_code(&o, 2, "a bad rejection");
    assert!(
        stderr(&o).contains("--rejection: 'magic' is neither \"notch\" nor \"force-free\""),
        "{}",
        stderr(&o)
    );
    let o = run(&[
        "run",
        "--plant",
        "nope",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--rejection",
        "force-free",
    ]);
    assert_code(&o, 2, "--rejection with --plant");
    assert!(
        stderr(&o).contains("applies to in-process runs"),
        "{}",
        stderr(&o)
    );
}

/// Issue 16 items 4 and 5: `alc check --json` on a campaign prints its own levitation's figures
/// at its frequencies: the thesis campaign's force-free loop keeps the magnets below 1 N/µm at ω
/// with every pole decaying at 0.5 1/s or faster; `thesis-notch`'s notch pushes 6-74 N/µm.
#[test]
fn check_json_on_a_campaign_prints_its_levitations_rejection() {
    let p = profiles();
    for (name, rejection) in [("thesis", "force-free"), ("thesis-notch", "notch")] {
        let path = p.join(format!("campaigns/{name}.toml"));
        let o = run(&["check", "--json", path.to_str().unwrap()]);
        assert_code(&o, 0, name);
        let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
        let rows = v.as_array().unwrap();
        assert_eq!(rows.len(), 18, "{name}: 2 bearings x 9 frequencies");
        for r in rows {
            assert_eq!(r["rejection"], rejection, "{name}: {r}");
            let n_per_um = r["magnet_force_n_per_um"].as_f64().unwrap();
            let decay = r["slowest_decay_1_s"].as_f64().unwrap();
            assert!(decay >= 0.5, "{name}: {r}");
            if rejection == "force-free" {
                assert!(n_per_um < 1.0, "{name}: {r}");
            } else {
                assert!(n_per_um > 5.0, "{name}: {r}");
            }
        }
    }
}

#[test]
fn check_on_a_campaign_checks_every_file_and_value_it_names() {
    let root = scratch("check-campaign");
    let good = tiny_campaign(&root);
    let text = std::fs::read_to_string(&good).unwrap();
    let o = run(&["check", good.to_str().unwrap()]);
    assert_code(&o, 0, "the tiny campaign");
    assert!(
        stdout(&o).contains("campaign 'tiny': 2 runs; rig, 1 bearings"),
        "{}",
        stdout(&o)
    );
    let p = profiles();
    let rig = p.join("rig/alctr-2017.toml").display().to_string();
    let soft = p.join("bearings/soft.toml").display().to_string();
    let cases: [(&str, String, &str); 5] = [
        (
            "missing rig",
            text.replace(&rig, "/nonexistent/rig.toml"),
            "rig '/nonexistent/rig.toml'",
        ),
        (
            "missing bearing",
            text.replace(&soft, "/nonexistent/soft.toml"),
            "bearing 'soft' '/nonexistent/soft.toml'",
        ),
        (
            "missing error model",
            text.replace(
                "runs_per_cell",
                "errors = \"/nonexistent/e.toml\"\nruns_per_cell",
            ),
            "error model '/nonexistent/e.toml'",
        ),
        (
            "a frequency past the plant's limit",
            text.replace("[650.0]", "[650.0, 40000.0]"),
            "at 40000 rad/s",
        ),
        (
            "a load above the shaker's rating",
            text.replace("[350.0]", "[350.0, 1e6]"),
            "load '1000000'",
        ),
    ];
    for (what, text, needle) in cases {
        let f = root.join("case.toml");
        std::fs::write(&f, text).unwrap();
        let o = run(&["check", f.to_str().unwrap()]);
        assert_code(&o, 2, what);
        assert!(stderr(&o).contains(needle), "{what}: {}", stderr(&o));
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// A profile file that cannot be read is named with the OS's reason, and the reason is printed
/// once (issue 17: the chain had printed `(os error 2): No such file or directory (os error 2)`),
/// for a bearing given to `alc run` and a rig named by a campaign given to `alc check`.
#[test]
fn a_missing_profile_names_the_file_and_its_reason_once() {
    let o = run(&[
        "run",
        "--bearing",
        "/nonexistent/soft.toml",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
    ]);
    assert_code(&o, 2, "a missing bearing file");
    let err = stderr(&o);
    assert!(err.contains("/nonexistent/soft.toml: cannot read"), "{err}");
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    let root = scratch("missing-profile");
    let text = std::fs::read_to_string(tiny_campaign(&root)).unwrap();
    let rig = profiles().join("rig/alctr-2017.toml").display().to_string();
    let f = root.join("case.toml");
    std::fs::write(&f, text.replace(&rig, "/nonexistent/rig.toml")).unwrap();
    let o = run(&["check", f.to_str().unwrap()]);
    assert_code(&o, 2, "a campaign's missing rig file");
    let err = stderr(&o);
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// `alc run --procedure thesis`, end to end: the thesis's fixed T̂ stops at the first
/// adaptation at or below the accelerometer's RMS noise of Table 2 (0.005 m/s²), and its
/// classes ignore the interval bound that makes the ALC procedure's run weak; an unknown
/// procedure is bad input that lists the valid ones.
#[test]
fn alc_run_procedure_thesis_stops_at_the_accelerometer_noise() {
    let base = [
        "run",
        "--bearing",
        "soft",
        "--freq-rad-s",
        "120",
        "--force-n",
        "50",
        "--errors",
        "thesis-table2",
        "--seed",
        "2",
        "--json",
        "--strong-max-amplitude-pct",
        "1e-6",
    ];
    let with = |procedure: &str| {
        let mut args = base.to_vec();
        args.extend(["--procedure", procedure]);
        let o = run(&args);
        let v: serde_json::Value =
            serde_json::from_str(&stdout(&o)).unwrap_or_else(|e| panic!("{e}: {}", stderr(&o)));
        (o, v)
    };
    let (o, thesis) = with("thesis");
    assert_code(&o, 0, "thesis procedure");
    assert_eq!(thesis["result"], "strong", "{thesis}");
    let adapt: Vec<f64> = thesis["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["stage"] == "adapt")
        .map(|s| {
            let x = &s["x"];
            x[0].as_f64().unwrap().hypot(x[1].as_f64().unwrap())
        })
        .collect();
    let iterations = thesis["iterations"].as_u64().unwrap() as usize;
    assert!(iterations < 7, "{thesis}");
    assert_eq!(adapt.len(), iterations, "{thesis}");
    let (last, before) = (adapt[iterations - 1], &adapt[..iterations - 1]);
    assert!(last <= 0.005, "{adapt:?}");
    assert!(before.iter().all(|x| *x > 0.005), "{adapt:?}");
    let (o, alc) = with("alc");
    assert_code(&o, 3, "alc procedure, weak by the interval bound");
    assert_eq!(alc["result"], "weak", "{alc}");
    let residual = |v: &serde_json::Value| v["residual_accel_m_s2"].as_f64().unwrap();
    assert!(residual(&alc) < residual(&thesis), "{alc} {thesis}");
    let o = run(&[
        "run",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--procedure",
        "nope",
    ]);
    assert_code(&o, 2, "an unknown procedure");
    assert!(
        stderr(&o)
            .contains("unknown procedure 'nope': the valid ones are 'alc', 'alc-strict', 'thesis'"),
        "{}",
        stderr(&o)
    );
}
