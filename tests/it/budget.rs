//! `alc budget`: a tiny budget end to end, a source with a predictable effect, and refused
//! profiles (issue 16 item 2).

use std::path::{Path, PathBuf};

use crate::common::{alc, profiles, scratch};

/// A budget of `sources` (TOML `[[source]]` tables) on the soft bearing at 205 and 650 rad/s,
/// two seeds per cell, written into `dir`.
fn tiny(dir: &Path, sources: &str) -> PathBuf {
    let p = profiles();
    let text = format!(
        r#"name = "tiny"
seed = 5
rig = "{rig}"
errors = "{ideal}"
runs_per_cell = 2
static_n = 175.0
excitation_phase_deg = 0.0
freqs_rad_s = [205.0, 650.0]

[[bearings]]
name = "soft"
profile = "{soft}"

[loads]
compensated = false
fixed_amplitudes_n = [350.0]
{sources}"#,
        rig = p.join("rig/alctr-2017.toml").display(),
        ideal = p.join("budgets/ideal-errors.toml").display(),
        soft = p.join("bearings/soft.toml").display(),
    );
    let path = dir.join("tiny.toml");
    std::fs::write(&path, text).unwrap();
    path
}

const TWO_SOURCES: &str = r#"
[[source]]
name = "load-cell-plus"
reference = "a deterministic +1 % load-cell gain"
[source.errors.load_cell]
gain = [1.01, 1.01]

[[source]]
name = "accel-gain"
reference = "thesis Table 2"
[source.errors.accelerometer]
gain = [0.95, 1.05]
"#;

/// One seed at 650 rad/s, the ideal row and the +1 % load cell: the smallest budget that shows a
/// source's effect.
const SMALL: [&str; 6] = [
    "--seeds",
    "1",
    "--freqs",
    "650",
    "--sources",
    "none,load-cell-plus",
];

/// `alc budget PROFILE --out OUT` with `extra` flags.
fn budget(profile: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "budget",
        profile.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    alc(&args)
}

fn stdout(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The budget.csv rows as column name → value maps.
fn rows(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(dir.join("budget.csv")).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            h.iter()
                .cloned()
                .zip(rec.iter().map(String::from))
                .collect()
        })
        .collect()
}

fn num(row: &std::collections::HashMap<String, String>, col: &str) -> f64 {
    row[col]
        .parse()
        .unwrap_or_else(|_| panic!("{col} '{}'", row[col]))
}

#[test]
fn a_tiny_budget_writes_its_files_and_a_load_cell_gain_gives_its_predicted_bias() {
    let dir = scratch("budget-tiny");
    let profile = tiny(&dir, TWO_SOURCES);
    let out_dir = dir.join("out");
    let out = budget(&profile, &out_dir, &["--threads", "2"]);
    assert!(out.status.success(), "{}{}", stdout(&out), stderr(&out));
    // none, 2 sources, all; 1 bearing, 1 load, 2 frequencies, 2 seeds.
    assert!(
        stdout(&out).contains("budget 'tiny': 16 runs"),
        "{}",
        stdout(&out)
    );
    assert!(out_dir.join("budget.toml").is_file());
    for f in ["budget.csv", "budget.md", "budget.svg"] {
        assert!(out_dir.join(f).is_file(), "{f}");
        assert!(stdout(&out).contains(f), "{}", stdout(&out));
    }
    for s in ["none", "load-cell-plus", "accel-gain", "all"] {
        let runs = std::fs::read_to_string(out_dir.join(format!("runs/{s}.csv"))).unwrap();
        assert_eq!(runs.lines().count(), 1 + 4, "{s}");
    }
    let rows = rows(&out_dir);
    let names: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r["source"].as_str(), r["freq_rad_s"].as_str()))
        .collect();
    let mut want = Vec::new();
    for s in ["none", "load-cell-plus", "accel-gain", "all"] {
        for f in ["205.0", "650.0"] {
            want.push((s, f));
        }
    }
    assert_eq!(names, want);
    for r in &rows {
        assert_eq!((num(r, "runs"), num(r, "failed")), (2.0, 0.0), "{r:?}");
        let bias = num(r, "amplitude_pct_bias");
        match r["source"].as_str() {
            // The ideal rig: the identification's own floor.
            "none" => {
                for q in ["amplitude_pct", "stiffness_pct", "damping_pct"] {
                    let m = num(r, &format!("{q}_p95_abs"));
                    assert!(m < 0.01, "{q} {m} {r:?}");
                }
                assert!(num(r, "phase_deg_p95_abs") < 0.01, "{r:?}");
            }
            // The load cells report 1.01 x the applied force: +1.000 %.
            "load-cell-plus" => {
                assert!((bias - 1.0).abs() < 0.01, "{bias} {r:?}");
                assert!(
                    (num(r, "amplitude_pct_median_abs") - bias).abs() < 0.01,
                    "{r:?}"
                );
            }
            _ => {}
        }
    }
    let md = std::fs::read_to_string(out_dir.join("budget.md")).unwrap();
    assert!(md.contains("### bearing soft, load 350"), "{md}");
    assert!(md.contains("| load-cell-plus | 650 | 2 | 0 |"), "{md}");
    let svg = std::fs::read_to_string(out_dir.join("budget.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") || svg.starts_with("<?xml"),
        "{svg:.80}"
    );
    assert!(svg.contains("load-cell-plus"));
    // One thread gives the same table, byte for byte (seeds from coordinates, not threads).
    let one = dir.join("one");
    let single = budget(&profile, &one, &["--threads", "1"]);
    assert!(single.status.success(), "{}", stderr(&single));
    assert_eq!(
        std::fs::read(one.join("budget.csv")).unwrap(),
        std::fs::read(out_dir.join("budget.csv")).unwrap()
    );
    // The same budget runs again in place; another one is refused there.
    let again = budget(
        &profile,
        &out_dir,
        &["--sources", "none", "--freqs", "650", "--seeds", "1"],
    );
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(stdout(&again).contains("1 runs"), "{}", stdout(&again));
    let left: Vec<String> = std::fs::read_dir(out_dir.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left,
        ["none.csv"],
        "runs/ holds what budget.csv was made of"
    );
    let other = tiny(&dir, "");
    std::fs::write(
        &other,
        std::fs::read_to_string(&other).unwrap() + "\n# changed\n",
    )
    .unwrap();
    let refused = budget(&other, &out_dir, &[]);
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("another budget"),
        "{}",
        stderr(&refused)
    );
}

#[test]
fn bad_budgets_and_bad_flags_exit_2_naming_the_file_the_source_and_the_key() {
    let dir = scratch("budget-bad");
    let cases = [
        (
            "[[source]]\nname = \"typo\"\nreference = \"r\"\n\
             [source.errors.accelerometer]\ngian = [1.0, 1.0]\n",
            &["source 'typo'", "[source.errors]", "gian"][..],
        ),
        (
            "[[source]]\nname = \"typed\"\nreference = \"r\"\n\
             [source.errors.accelerometer]\ngain = \"high\"\n",
            &["source 'typed'", "[source.errors]", "gain", "invalid type"][..],
        ),
        (
            "[[source]]\nname = \"rigged\"\nreference = \"r\"\n\
             [source.rig.magnets]\namplifier_bandwith_rad_s = 1.0\n",
            &[
                "source 'rigged'",
                "[source.rig]",
                "amplifier_bandwith_rad_s",
            ][..],
        ),
        (
            "[[source]]\nname = \"range\"\nreference = \"r\"\n\
             [source.errors.accelerometer]\nphase_lag_deg = [0.0, 95.0]\n",
            &["source 'range'", "accelerometer.phase_lag_deg", "[0, 90)"][..],
        ),
        (
            "[[source]]\nname = \"none\"\nreference = \"r\"\n",
            &["source[0].name", "'none'"][..],
        ),
        (
            "[[source]]\nname = \"x\"\nrefrence = \"r\"\n",
            &["source[0]", "refrence"][..],
        ),
    ];
    for (i, (sources, wants)) in cases.iter().enumerate() {
        let case = dir.join(format!("case{i}"));
        std::fs::create_dir_all(&case).unwrap();
        let profile = tiny(&case, sources);
        let out = budget(&profile, &case.join("out"), &[]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains("tiny.toml"), "case {i}: {err}");
        for w in *wants {
            assert!(err.contains(w), "case {i}: '{w}' in {err}");
        }
        assert!(!case.join("out").exists(), "case {i}: nothing written");
    }
    let profile = tiny(&dir, TWO_SOURCES);
    for (flag, value, want) in [
        ("--seeds", "0", "--seeds '0'"),
        ("--threads", "0", "--threads '0'"),
        ("--freqs", "-5", "--freqs '-5'"),
        ("--sources", "nope", "no source 'nope'"),
    ] {
        let arg = format!("{flag}={value}");
        let out = budget(&profile, &dir.join("flags"), &[&arg]);
        assert_eq!(out.status.code(), Some(2), "{flag}: {}", stderr(&out));
        assert!(stderr(&out).contains(want), "{flag}: {}", stderr(&out));
    }
}

#[test]
fn the_shipped_budget_profile_is_valid_with_none_first_and_all_last() {
    let p = profiles().join("budgets/real-rig.toml");
    let b = alc::budget::BudgetProfile::load(&p).unwrap();
    let names: Vec<&str> = b.sources.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names.first(), Some(&"none"));
    assert_eq!(names.last(), Some(&"all"));
    assert_eq!(b.campaign.freqs_rad_s.len(), 9);
    // The anti-alias variant is a rig overlay kept out of `all`: only its own row has it.
    let filter = |n: &str| {
        b.sources
            .iter()
            .find(|s| s.name == n)
            .unwrap()
            .rig
            .accel_filter
    };
    assert_eq!(
        filter("accel-filter-sinc2"),
        alc_sim::profile::AccelFilter::Sinc2
    );
    assert_eq!(filter("all"), alc_sim::profile::AccelFilter::Sinc1);
    assert_eq!(filter("none"), alc_sim::profile::AccelFilter::Sinc1);
    let all = &b.sources.last().unwrap().errors;
    assert_eq!(all.accel_noise_rms_m_s2, 0.005);
    assert_eq!(all.shaker_force_gain.high, 1.01);
    assert_eq!(all.load_cell_gain.high, 1.01);
    assert_eq!(b.sources[0].errors.accel_noise_rms_m_s2, 0.0);
}

/// A budget's campaign `rejection` reaches every source's rig, under the sources' own rig
/// overlays.
/// The shipped budget's `all` row at soft 350 N 205 rad/s, seed index 4: its realization holds
/// the housing where a full Newton step of the static solve overshot into a pair's saturated
/// table, and the plant refused it ("the static equilibrium did not converge in 30 Newton
/// iterations (residual '9.833e2')"). The solve's line search finds its equilibrium; every run
/// of the cell is a result.
#[test]
fn every_realization_of_the_shipped_budget_at_205_rad_s_has_its_static_equilibrium() {
    let dir = scratch("budget-equilibrium");
    let out = dir.join("b");
    let o = alc(&[
        "budget",
        "real-rig",
        "--out",
        out.to_str().unwrap(),
        "--sources",
        "all",
        "--freqs",
        "205",
        "--seeds",
        "5",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("10 runs (0 failed or could not run)"),
        "{}{}",
        stdout(&o),
        stderr(&o)
    );
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
}

/// `--rejection` runs every row on the levitation asked for, and the table's title says which
/// (and which procedure); a bad name is refused with exit 2.
#[test]
fn the_rejection_flag_runs_the_budget_on_that_levitation() {
    let dir = scratch("budget-rejection-flag");
    let path = tiny(&dir, TWO_SOURCES);
    let small = SMALL;
    let out = dir.join("notch");
    let o = budget(&path, &out, &small);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("budget.md")).unwrap();
    assert!(
        md.contains("'tiny, procedure alc, notch levitation'"),
        "{md}"
    );
    let out = dir.join("free");
    let mut args = small.to_vec();
    args.extend(["--rejection", "force-free", "--procedure", "alc-strict"]);
    let o = budget(&path, &out, &args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("budget.md")).unwrap();
    assert!(
        md.contains("'tiny, procedure alc-strict, force-free levitation'"),
        "{md}"
    );
    // The +1 % load-cell gain gives its +1 % force error on the force-free levitation too.
    let row = rows(&out)
        .into_iter()
        .find(|r| r["source"] == "load-cell-plus")
        .unwrap();
    let bias = num(&row, "amplitude_pct_bias");
    assert!((bias - 1.0).abs() < 0.01, "{bias}");
    let o = budget(&path, &dir.join("bad"), &["--rejection", "magic"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--rejection: 'magic' is neither \"notch\" nor \"force-free\""),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_budgets_campaign_rejection_reaches_every_sources_rig() {
    use alc_sim::profile::Rejection;
    let dir = scratch("budget-rejection");
    let sources = format!(
        "{TWO_SOURCES}\n[[source]]\nname = \"notch-again\"\nreference = \"the rig's own\"\n\
         [source.rig.control]\nrejection = \"notch\"\n"
    );
    let path = tiny(&dir, &sources);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replace("runs_per_cell", "rejection = \"force-free\"\nruns_per_cell"),
    )
    .unwrap();
    let b = alc::budget::BudgetProfile::load(&path).unwrap();
    let of = |n: &str| {
        b.sources
            .iter()
            .find(|s| s.name == n)
            .unwrap()
            .rig
            .control
            .rejection
    };
    assert_eq!(of("none"), Rejection::ForceFree);
    assert_eq!(of("load-cell-plus"), Rejection::ForceFree);
    assert_eq!(of("notch-again"), Rejection::Notch);
}

#[test]
fn a_compensated_load_runs_at_the_table_made_once_per_bearing_on_the_ideal_rig() {
    let dir = scratch("budget-compensated");
    let sources = format!(
        "[compensation]\ntarget_m = 5.0e-6\ntolerance_pct = 1.0\nprobe_n = 100.0\n{TWO_SOURCES}"
    );
    let profile = tiny(&dir, &sources);
    let text = std::fs::read_to_string(&profile)
        .unwrap()
        .replace("compensated = false", "compensated = true");
    std::fs::write(&profile, text).unwrap();
    let out_dir = dir.join("out");
    let out = budget(&profile, &out_dir, &SMALL);
    assert!(out.status.success(), "{}", stderr(&out));
    let table = std::fs::read_to_string(out_dir.join("compensation-soft.csv")).unwrap();
    assert!(
        table.lines().nth(1).unwrap().starts_with("650.0,"),
        "{table}"
    );
    let rows = rows(&out_dir);
    let loads: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r["source"].as_str(), r["load"].as_str()))
        .collect();
    assert_eq!(
        loads,
        [
            ("none", "compensated"),
            ("load-cell-plus", "compensated"),
            ("none", "350"),
            ("load-cell-plus", "350")
        ]
    );
    // Both rows of the compensated load ran at the same excitation, the table's.
    let excitation = |s: &str| {
        let runs = std::fs::read_to_string(out_dir.join(format!("runs/{s}.csv"))).unwrap();
        runs.lines()
            .nth(1)
            .unwrap()
            .split(',')
            .nth(5)
            .unwrap()
            .to_string()
    };
    assert_eq!(excitation("none"), excitation("load-cell-plus"));
    let load_cell = &rows[1];
    assert_eq!(num(load_cell, "failed"), 0.0, "{load_cell:?}");
    assert!(
        (num(load_cell, "amplitude_pct_bias") - 1.0).abs() < 0.01,
        "{load_cell:?}"
    );
}

/// `alc check` checks a budget profile and what it refers to: a source whose rig overlay fixes
/// a notch too deep for the loop is refused with exit 2, naming the budget, the source, the
/// bearing and the frequency; the shipped budget passes.
#[test]
fn alc_check_refuses_a_budget_whose_source_rig_fails_the_preflight() {
    let dir = scratch("budget-check");
    let good = tiny(&dir, TWO_SOURCES);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .args(["check", good.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("budget 'tiny': 4 rows"),
        "{}",
        stdout(&out)
    );
    let sources = format!(
        "{TWO_SOURCES}\n[[source]]\nname = \"deep-notch\"\nreference = \"a notch the loop cannot take\"\nin_all = false\n[source.rig.control]\nnotch_depth = 0.01\nrejection = \"notch\"\n"
    );
    let bad = tiny(&dir, &sources);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .args(["check", bad.to_str().unwrap()])
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("budget 'tiny': source 'deep-notch', bearing 'soft' at"),
        "{err}"
    );
}
