//! Campaigns, compensation, reports and design utilities (issue 4).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use alc::campaign::{
    CampaignOptions, CampaignProfile, Progress, RunKey, RunRequest, RunnerError, Shard,
    canonical_runs_csv, error_chain, merge, read_runs, run_campaign,
};
use alc::compensate::{CompensateOptions, CompensationPoint, CompensationTable, compensate};
use alc_engine::record::{
    Coefficients, Excitation, ForceError, PolarDisplacement, PolarForce, ResultClass, RunRecord,
    StageName, StageRecord, Uncertainty,
};
use alc_plant::{Command, CommandKind, Plant, SampleBlock};
use alc_sim::{RigModel, SimRig, Start};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn profiles() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles")
}

fn soft_model() -> Arc<RigModel> {
    let p = profiles();
    alc_sim::load_model(
        &p.join("rig/alctr-2017.toml"),
        &p.join("bearings/soft.toml"),
        None,
    )
    .unwrap()
}

/// An independent amplitude of the mean relative displacement: a fixed 3 s settle, then a
/// direct least-squares fit of `a cos ωt + b sin ωt + c` over whole periods (normal equations
/// solved by Cramer's rule), without `SyncBank` or the settle detection.
fn resimulate_rel_disp_m(model: &Arc<RigModel>, freq_rad_s: f64, excitation_n: f64) -> f64 {
    let mut rig: SimRig = SimRig::new(Arc::clone(model), "check", Start::Levitating).unwrap();
    for (id, kind) in [
        CommandKind::SetFrequency { freq_rad_s },
        CommandKind::Excitation {
            amplitude_n: excitation_n,
            phase_deg: 0.0,
            static_n: 175.0,
        },
    ]
    .into_iter()
    .enumerate()
    {
        let ack = rig
            .command(Command {
                id: id as u64 + 1,
                kind,
            })
            .unwrap();
        assert!(ack.accepted, "{}", ack.reason());
    }
    let fs = model.rig.sample_rate_hz;
    let mut block = SampleBlock::empty();
    let settle_blocks = (3.0 * fs / 100.0) as usize;
    for _ in 0..settle_blocks {
        rig.next_block(&mut block, Duration::ZERO).unwrap();
    }
    let periods = (20.0_f64).max((0.2 * freq_rad_s / std::f64::consts::TAU).ceil());
    let n = (periods * fs * std::f64::consts::TAU / freq_rad_s).round() as usize;
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    let mut taken = 0;
    while taken < n {
        rig.next_block(&mut block, Duration::ZERO).unwrap();
        for i in 0..alc_plant::BLOCK_LEN {
            if taken == n {
                break;
            }
            let t = block.time_s(i);
            let y = 0.5 * (block.rel_disp_m[0][i] + block.rel_disp_m[1][i]);
            let basis = [(freq_rad_s * t).cos(), (freq_rad_s * t).sin(), 1.0];
            for (j, bj) in basis.iter().enumerate() {
                r[j] += bj * y;
                for (k, bk) in basis.iter().enumerate() {
                    m[j][k] += bj * bk;
                }
            }
            taken += 1;
        }
    }
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let solve = |col: usize| {
        let mut a = m;
        for row in 0..3 {
            a[row][col] = r[row];
        }
        det(a) / d
    };
    solve(0).hypot(solve(1))
}

#[test]
fn compensation_gives_the_target_within_one_percent_by_independent_resimulation() {
    let model = soft_model();
    let freqs = [205.0, 650.0, 2340.0];
    let opts = CompensateOptions::default();
    let table = compensate(&model, &freqs, &opts).unwrap();
    assert_eq!(table.points.len(), 3);
    for p in &table.points {
        assert!(p.excitation_n > 0.0 && p.excitation_n <= 1110.0 - 175.0);
        let x = resimulate_rel_disp_m(&model, p.freq_rad_s, p.excitation_n);
        let rel = (x - 5e-6) / 5e-6;
        assert!(
            rel.abs() <= 0.01,
            "{} rad/s, {} N: {x} m is {:.3} % off the target",
            p.freq_rad_s,
            p.excitation_n,
            100.0 * rel
        );
        eprintln!(
            "{} rad/s: {:.2} N, table {:.4e} m, re-simulated {x:.4e} m",
            p.freq_rad_s, p.excitation_n, p.rel_disp_m
        );
    }
}

/// A fresh, empty scratch directory under the target folder.
fn scratch(name: &str) -> PathBuf {
    super::common::scratch(&format!("alc-campaign-{name}"))
}

/// A small campaign (2 bearings × {compensated, 350 N} × {120, 205} rad/s × 5 runs = 40 runs)
/// written into `dir`, with absolute paths to the shipped rig, bearing and error profiles.
fn small_profile(dir: &Path, runs_per_cell: u32) -> CampaignProfile {
    let p = profiles();
    let text = format!(
        r#"name = "small"
seed = 99
rig = "{rig}"
errors = "{errors}"
runs_per_cell = {runs_per_cell}
static_n = 175.0
excitation_phase_deg = 0.0
freqs_rad_s = [120.0, 205.0]
[[bearings]]
name = "soft"
profile = "{soft}"
[[bearings]]
name = "stiff"
profile = "{stiff}"
[loads]
compensated = true
fixed_amplitudes_n = [350.0]
[compensation]
target_m = 5.0e-6
tolerance_pct = 1.0
probe_n = 100.0
"#,
        rig = p.join("rig/alctr-2017.toml").display(),
        errors = p.join("errors/thesis-table2.toml").display(),
        soft = p.join("bearings/soft.toml").display(),
        stiff = p.join("bearings/stiff.toml").display(),
    );
    let path = dir.join("small.toml");
    std::fs::write(&path, &text).unwrap();
    CampaignProfile::load(&path).unwrap()
}

/// Puts precomputed compensation tables into a campaign directory, so that the fake-runner
/// tests do not simulate (the compensation itself is tested above).
fn seed_compensation(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    for (b, amps) in [("soft", [68.6, 59.1]), ("stiff", [236.0, 213.0])] {
        let table = CompensationTable {
            points: [120.0, 205.0]
                .iter()
                .zip(amps)
                .map(|(f, a)| CompensationPoint {
                    freq_rad_s: *f,
                    excitation_n: a,
                    rel_disp_m: 5e-6,
                })
                .collect(),
        };
        table
            .save(&alc::campaign::compensation_path(dir, b))
            .unwrap();
    }
}

/// A deterministic stand-in for the identification: every number comes from the run's seed and
/// its sampled error values, so any difference between two campaigns is the campaign layer's.
fn fake_runner(req: &RunRequest) -> Result<RunRecord, RunnerError> {
    let seed = req.spec.error_seed.unwrap_or(0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let u: f64 = rng.random();
    let result = if u < 0.8 {
        ResultClass::Strong
    } else if u < 0.9 {
        ResultClass::Weak
    } else {
        ResultClass::Failure
    };
    let attempts = if rng.random::<f64>() < 0.85 { 1 } else { 2 };
    let true_amp = req.spec.excitation_n * (1.0 + 0.1 * rng.random::<f64>());
    let amp_err_pct = 100.0 * req.errors.accel_gain * rng.random::<f64>();
    let phase_err_deg = req.errors.accel_phase_lag_deg * (rng.random::<f64>() - 0.5);
    let kzz = req.model.bearing.kzz_n_m();
    let czz = req.model.bearing.czz_n_s_m();
    let stages = (0..3 + (seed % 4) as usize)
        .map(|i| StageRecord {
            stage: match i {
                0 => StageName::Uncontrolled,
                1 | 2 => StageName::Identify,
                _ => StageName::Adapt,
            },
            u: [0.0, 0.0],
            x: [10.0 * 0.1f64.powi(i as i32), 0.0],
            excitation_fraction: 1.0,
        })
        .collect();
    Ok(RunRecord {
        bearing: req.spec.bearing.clone(),
        freq_rad_s: req.spec.freq_rad_s,
        excitation: Excitation {
            amplitude_n: req.spec.excitation_n,
            phase_deg: req.spec.excitation_phase_deg,
            static_n: req.spec.static_n,
        },
        result,
        reason: (result == ResultClass::Failure)
            .then(|| "failure to identify: the acceleration grew, twice".to_string()),
        attempts,
        iterations: 1 + (seed % 7) as u32,
        identified_force: Some(PolarForce {
            amplitude_n: true_amp * (1.0 + amp_err_pct / 100.0),
            phase_deg: 10.0 + phase_err_deg,
        }),
        true_force: Some(PolarForce {
            amplitude_n: true_amp,
            phase_deg: 10.0,
        }),
        error: Some(ForceError {
            amplitude_pct: amp_err_pct,
            phase_deg: phase_err_deg,
        }),
        residual_accel_m_s2: Some(0.01),
        residual_force_fraction: Some(1e-3),
        relative_displacement: Some(PolarDisplacement {
            amplitude_m: 5e-6,
            phase_deg: 0.0,
        }),
        coefficients: Some(Coefficients {
            stiffness_n_m: kzz * (1.0 + 0.004 * (rng.random::<f64>() - 0.5)),
            damping_n_s_m: czz * (1.0 + 0.2 * (rng.random::<f64>() - 0.5)),
        }),
        // Wide enough for every run but the phase: the report's coverage table shows it.
        uncertainty: Uncertainty {
            amplitude_pct: Some(100.0),
            phase_deg: Some(0.0),
            stiffness_pct: Some(1.0),
            damping_pct: Some(50.0),
        },
        simulated_s: 3.0 + rng.random::<f64>(),
        wall_s: 0.0,
        error_seed: req.spec.error_seed,
        blocks_after_gaps: 0,
        plant_fault: false,
        stages,
    })
}

fn options(dir: &Path, threads: usize, shard: Option<Shard>) -> CampaignOptions {
    CampaignOptions {
        out_dir: dir.to_path_buf(),
        threads: Some(threads),
        shard,
        progress: Progress::Never,
        record_series: Vec::new(),
    }
}

#[test]
fn campaign_is_bit_identical_on_1_and_2_threads_and_as_3_merged_shards() {
    let root = scratch("determinism");
    let profile = small_profile(&root, 5);
    let one = root.join("one");
    seed_compensation(&one);
    let s1 = run_campaign(&profile, &options(&one, 1, None), fake_runner).unwrap();
    assert_eq!((s1.planned, s1.ran, s1.already_done), (40, 40, 0));
    assert!(s1.failed.is_empty());
    let two = root.join("two");
    seed_compensation(&two);
    run_campaign(&profile, &options(&two, 2, None), fake_runner).unwrap();
    let mut shard_dirs = Vec::new();
    for k in 1..=3 {
        let d = root.join(format!("shard{k}"));
        seed_compensation(&d);
        let s = run_campaign(
            &profile,
            &options(&d, 2, Some(Shard { index: k, count: 3 })),
            fake_runner,
        )
        .unwrap();
        assert!(s.planned == 13 || s.planned == 14, "{}", s.planned);
        shard_dirs.push(d);
    }
    let merged = root.join("merged");
    let m = merge(&shard_dirs, &merged).unwrap();
    assert_eq!((m.rows, m.missing), (40, 0));
    let c1 = canonical_runs_csv(&one.join("runs.csv")).unwrap();
    let c2 = canonical_runs_csv(&two.join("runs.csv")).unwrap();
    let merged_text = std::fs::read_to_string(merged.join("runs.csv")).unwrap();
    assert_eq!(c1, c2);
    assert_eq!(c1, merged_text, "the merge writes the canonical order");
    assert_eq!(c1.lines().count(), 41);
    // The rows carry the seeded error values of the Table 2 model, and differ between runs.
    let rows = read_runs(&one.join("runs.csv")).unwrap().rows;
    let gains: std::collections::HashSet<u64> =
        rows.iter().map(|r| r.errors.accel_gain.to_bits()).collect();
    assert_eq!(gains.len(), 40);
    assert!(
        rows.iter()
            .all(|r| (-0.05..=0.05).contains(&r.errors.accel_gain))
    );
    // The compensated runs used the table's amplitudes.
    assert!(
        rows.iter()
            .any(|r| r.key.load == "compensated" && r.excitation_n == 236.0)
    );
    // Merging a shard twice is refused, naming the run.
    let e = merge(
        &[shard_dirs[0].clone(), shard_dirs[0].clone()],
        &root.join("dup"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("is also in"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn an_interrupted_campaign_resumes_to_the_same_runs_with_none_lost_or_doubled() {
    let root = scratch("resume");
    let profile = small_profile(&root, 5);
    let full = root.join("full");
    seed_compensation(&full);
    run_campaign(&profile, &options(&full, 2, None), fake_runner).unwrap();
    let reference = canonical_runs_csv(&full.join("runs.csv")).unwrap();

    // A "killed" campaign: the runner gives up after 17 runs and one panics.
    let cut = root.join("cut");
    seed_compensation(&cut);
    let calls = AtomicUsize::new(0);
    let s = run_campaign(&profile, &options(&cut, 2, None), |req: &RunRequest| {
        let n = calls.fetch_add(1, Ordering::SeqCst);
        if n == 3 {
            panic!("simulated crash");
        }
        if n >= 17 {
            return Err("killed".into());
        }
        fake_runner(req)
    })
    .unwrap();
    assert_eq!(s.ran, 16);
    assert_eq!(s.failed.len(), 24);
    assert!(s.failed.iter().any(|(_, e)| e.contains("simulated crash")));
    // A kill in the middle of a write leaves half a line.
    let runs = cut.join("runs.csv");
    let half = {
        let text = std::fs::read_to_string(full.join("runs.csv")).unwrap();
        let last = text.lines().last().unwrap().to_string();
        last[..last.len() / 2].to_string()
    };
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&runs)
        .unwrap();
    std::io::Write::write_all(&mut f, half.as_bytes()).unwrap();
    drop(f);
    assert!(read_runs(&runs).unwrap().truncated);

    let s = run_campaign(&profile, &options(&cut, 1, None), fake_runner).unwrap();
    assert!(s.dropped_truncated_line);
    assert_eq!((s.already_done, s.ran), (16, 24));
    let resumed = read_runs(&runs).unwrap();
    assert!(!resumed.truncated);
    assert_eq!(resumed.rows.len(), 40);
    assert_eq!(canonical_runs_csv(&runs).unwrap(), reference);
    // A third start has nothing to do.
    let s = run_campaign(&profile, &options(&cut, 2, None), fake_runner).unwrap();
    assert_eq!((s.already_done, s.ran), (40, 0));
    // Another campaign in the same directory is refused.
    let other_dir = root.join("other");
    std::fs::create_dir_all(&other_dir).unwrap();
    let other = small_profile(&other_dir, 4);
    let e = run_campaign(&other, &options(&cut, 1, None), fake_runner)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("campaign.toml") && e.contains("another campaign"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn report_writes_every_table_and_figure_with_the_thesis_values_beside_ours() {
    let root = scratch("report");
    let profile = small_profile(&root, 6);
    let dir = root.join("run");
    seed_compensation(&dir);
    let mut opts = options(&dir, 2, None);
    opts.record_series = vec![RunKey::parse("soft/350/205/2").unwrap()];
    run_campaign(&profile, &opts, |req: &RunRequest| {
        if req.record_series {
            std::fs::write(&req.series_path, "t_s,accel_m_s2\n0.0,0.0\n")?;
        }
        fake_runner(req)
    })
    .unwrap();
    // The campaign writes no report of its own: the caller writes it from the directory.
    assert!(!dir.join("report.md").exists());
    let report = alc::report::report(&dir, &alc::report::ReportOptions::default()).unwrap();
    let names: Vec<String> = report
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "convergence.csv",
        "convergence.md",
        "errors.csv",
        "errors.md",
        "overall.csv",
        "overall.md",
        "coefficients.csv",
        "coefficients.md",
        "compensation.csv",
        "compensation.md",
        "uncertainty.csv",
        "uncertainty.md",
        "errors-soft-compensated.svg",
        "errors-stiff-350.svg",
        "histograms-soft.svg",
        "error-vs-excitation-stiff.svg",
        "failure-vs-force.svg",
        "coefficients-soft.svg",
        "convergence-run.svg",
        "report.md",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
    }
    for p in &report {
        assert!(p.exists(), "{}", p.display());
        if p.extension().is_some_and(|e| e == "svg") {
            assert!(std::fs::read_to_string(p).unwrap().contains("<svg"));
        }
    }
    assert!(dir.join("series/soft_350_205_2.csv").exists());
    assert!(dir.join("runs/soft_350_205_2.json").exists());
    let read = |n: &str| std::fs::read_to_string(dir.join(n)).unwrap();
    // Thesis values side by side: Table 6 (68.6 N at 120 rad/s), Table 7 (1.63 % median),
    // Table 8 (236 N), Table 10 (0.3510 %, 0.0635 deg) and Table 12 (68.100 % damping).
    let conv = read("convergence.md");
    assert!(conv.contains("/ 68.6 |"), "{conv}");
    assert!(conv.contains("/ 236 |"), "{conv}");
    let conv_csv = read("convergence.csv");
    assert!(
        conv_csv
            .lines()
            .any(|l| l.starts_with("soft,compensated,120.0,6,68.6,")),
        "{conv_csv}"
    );
    // Our compensated forces beside Tables 6 and 8 with the ratio, and the relative displacement
    // at convergence (the fake runs' 5 µm).
    let comp = read("compensation.md");
    assert!(comp.contains("| 68.600 / 68.6 | 1.000 |"), "{comp}");
    assert!(comp.contains("| 213.000 / 213 | 1.000 |"), "{comp}");
    assert!(comp.contains("| 5.000 |"), "{comp}");
    assert!(read("errors.md").contains("/ 1.63 |"));
    assert!(read("errors.csv").contains(",1.6,1.63,1.66,0.444,0.461,0.495"));
    let overall = read("overall.md");
    assert!(
        overall.contains("/ 0.3510 |") && overall.contains("/ 0.0635 |"),
        "{overall}"
    );
    assert!(read("coefficients.md").contains("/ 68.100 |"));
    // Coverage of the runs' 95 % intervals: the fake runs' intervals hold every amplitude,
    // stiffness and damping error and no phase error (a zero half-width), and the note says so.
    let coverage = read("uncertainty.csv");
    let cell: Vec<&str> = coverage
        .lines()
        .find(|l| l.starts_with("soft,350,205.0,"))
        .unwrap_or_else(|| panic!("{coverage}"))
        .split(',')
        .collect();
    assert_eq!(cell[4..8], ["100.0", "0.0", "100.0", "100.0"], "{coverage}");
    assert_eq!(cell.last(), Some(&"below 90 %: phase"), "{coverage}");
    assert!(read("report.md").contains("Coverage of the 95 % intervals"));
    // Our numbers are the order-statistics interval of the runs: check one cell by hand.
    let rows = read_runs(&dir.join("runs.csv")).unwrap().rows;
    let mut v: Vec<f64> = rows
        .iter()
        .filter(|r| r.key.bearing == "soft" && r.key.load == "350" && r.key.freq_rad_s == 205.0)
        .filter(|r| r.result != ResultClass::Failure)
        .map(|r| r.amp_err_pct.unwrap().abs())
        .collect();
    v.sort_by(f64::total_cmp);
    let ci = alc::stats::median_ci(&v, 0.95).unwrap();
    let line = read("errors.csv")
        .lines()
        .find(|l| l.starts_with("soft,350,205.0,"))
        .unwrap()
        .to_string();
    assert!(
        line.contains(&format!(",{:?},{:?},{:?},", ci.lower, ci.median, ci.upper)),
        "{line}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn shipped_campaign_profiles_load_and_bad_ones_are_refused_with_file_key_and_value() {
    let dir = profiles().join("campaigns");
    let thesis = CampaignProfile::load(&dir.join("thesis.toml")).unwrap();
    assert_eq!(thesis.total_runs(), 13_500);
    assert_eq!(thesis.cells(), 54);
    assert_eq!(thesis.freqs_rad_s.len(), 9);
    assert_eq!(thesis.static_n, 175.0);
    assert!(thesis.rig.exists() && thesis.errors.as_ref().unwrap().exists());
    assert!(thesis.bearings.iter().all(|b| b.profile.exists()));
    let labels: Vec<String> = thesis.loads.iter().map(|l| l.label()).collect();
    assert_eq!(labels, ["compensated", "350", "50"]);
    assert_eq!(thesis.compensation.unwrap().target_m, 5e-6);
    let quick = CampaignProfile::load(&dir.join("quick.toml")).unwrap();
    assert!(quick.total_runs() <= 60);
    let coef = CampaignProfile::load(&dir.join("coefficients.toml")).unwrap();
    assert_eq!(coef.freqs_rad_s, [205.0, 650.0, 2340.0]);
    assert_eq!(coef.cells(), 12);

    let text = std::fs::read_to_string(dir.join("quick.toml")).unwrap();
    let bad = |from: &str, to: &str| {
        assert!(text.contains(from), "{from}");
        let e = CampaignProfile::from_toml_str(
            &text.replacen(from, to, 1),
            Path::new("bad/quick.toml"),
        )
        .unwrap_err();
        error_chain(&e)
    };
    let e = bad("runs_per_cell = 3", "runs_per_cell = 3\nrun_count = 4");
    assert!(
        e.contains("bad/quick.toml") && e.contains("run_count"),
        "{e}"
    );
    let e = bad("[205.0,", "[-205.0,");
    assert!(
        e.contains("key 'freqs_rad_s[0]'") && e.contains("'-205'"),
        "{e}"
    );
    let e = bad("tolerance_pct = 1.0", "tolerance_pct = 80.0");
    assert!(
        e.contains("compensation.tolerance_pct") && e.contains("'80'"),
        "{e}"
    );
    let e = bad("name = \"stiff\"", "name = \"soft\"");
    assert!(e.contains("bearings[1].name") && e.contains("twice"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// The real CLI with real runs: SIGKILL and resume, threads and shards.
// ---------------------------------------------------------------------------------------------

fn fixture_profile() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/campaigns/small.toml")
}

fn alc_campaign(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .arg("campaign")
        .arg(fixture_profile())
        .arg("--out")
        .arg(out)
        .arg("--no-report")
        .args(extra)
        .output()
        .unwrap()
}

fn canonical(dir: &std::path::Path) -> String {
    alc::campaign::canonical_runs_csv(&dir.join("runs.csv")).unwrap()
}

#[test]
fn a_campaign_killed_with_sigkill_resumes_to_the_same_runs() {
    let tmp = scratch("cli-kill");
    let whole = tmp.join("whole");
    let out = alc_campaign(&whole, &["--threads", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let killed = tmp.join("killed");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .arg("campaign")
        .arg(fixture_profile())
        .arg("--out")
        .arg(&killed)
        .args(["--no-report", "--threads", "2"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once a few runs are in the file.
    let t0 = std::time::Instant::now();
    loop {
        let rows = std::fs::read_to_string(killed.join("runs.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows > 6 {
            break;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(120),
            "no rows appeared"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the campaign ended before it could be killed"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    let _ = child.wait();
    let partial = std::fs::read_to_string(killed.join("runs.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(partial < 24, "the campaign finished before the kill");
    let out = alc_campaign(&killed, &["--threads", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resumed = canonical(&killed);
    assert_eq!(
        resumed.lines().count(),
        25,
        "header + 24 runs, no duplicate, none missing"
    );
    assert_eq!(resumed, canonical(&whole));
}

#[test]
fn real_runs_are_bit_identical_with_one_or_two_threads_and_as_merged_shards() {
    let tmp = scratch("cli-shards");
    let one = tmp.join("one");
    let two = tmp.join("two");
    assert!(alc_campaign(&one, &["--threads", "1"]).status.success());
    assert!(alc_campaign(&two, &["--threads", "2"]).status.success());
    let mut shards = Vec::new();
    for k in 1..=3 {
        let d = tmp.join(format!("shard{k}"));
        let out = alc_campaign(&d, &["--threads", "1", "--shard", &format!("{k}/3")]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        shards.push(d);
    }
    let merged = tmp.join("merged");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .args(["campaign", "merge"])
        .args(&shards)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference = canonical(&one);
    assert_eq!(reference.lines().count(), 25);
    assert_eq!(canonical(&two), reference);
    assert_eq!(canonical(&merged), reference);
}

/// The numbers of one field: the field itself, or each `name=value` of a `;`-separated list
/// (the stage accelerations). `None` for a field that is not numeric.
fn numbers(field: &str) -> Option<Vec<f64>> {
    field
        .split(';')
        .map(|part| part.rsplit('=').next().unwrap_or(part).parse::<f64>().ok())
        .collect()
}

/// Refactorings must not move a number: the golden campaign's rows, from the real CLI, equal the
/// rows the code gave before the restructuring of issue 11 (tests/data/golden). Text fields,
/// seeds, classes, attempts and iterations must be identical; every float within 1e-8 relative
/// (1e-9 absolute near zero). That tolerance admits the one intended change since the file was
/// made: the shakers' phase now comes from the seam's exact phase clock at every sample instead
/// of a per-block rotation, which moved forces and phases by about 1e-14 relative and the small
/// error percentages by up to 5e-9 relative (6e-12 absolute). `ALC_BLESS=1` rewrites the file,
/// for a change meant to move the numbers (say why in the commit).
#[test]
fn the_golden_campaign_gives_the_pinned_rows() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let fixture = root.join("tests/data/campaigns/golden.toml");
    let pinned_path = root.join("tests/data/golden/campaign-runs.csv");
    let out_dir = scratch("golden").join("out");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .arg("campaign")
        .arg(&fixture)
        .arg("--out")
        .arg(&out_dir)
        .args(["--no-report", "--threads", "2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = canonical(&out_dir);
    if std::env::var_os("ALC_BLESS").is_some() {
        std::fs::write(&pinned_path, &rows).unwrap();
    }
    let pinned = std::fs::read_to_string(&pinned_path).unwrap();
    let records = |text: &str| -> Vec<csv::StringRecord> {
        csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(text.as_bytes())
            .records()
            .map(|r| r.unwrap())
            .collect()
    };
    let (got, want) = (records(&rows), records(&pinned));
    assert_eq!(got.len(), 9, "header + 8 runs");
    assert_eq!(got.len(), want.len());
    assert_eq!(got[0], want[0], "the header");
    let header = &want[0];
    let integer_columns = ["seed", "noise_seed", "attempts", "iterations", "run"];
    for (g, w) in got.iter().zip(&want).skip(1) {
        let key = w.iter().take(4).collect::<Vec<_>>().join(",");
        for ((name, a), b) in header.iter().zip(g).zip(w) {
            let exact = integer_columns.contains(&name);
            match (numbers(a), numbers(b)) {
                (Some(x), Some(y)) if !exact && x.len() == y.len() => {
                    for (x, y) in x.iter().zip(&y) {
                        let tol = 1e-8 * x.abs().max(y.abs()) + 1e-9;
                        assert!(
                            (x - y).abs() <= tol || (x.is_nan() && y.is_nan()),
                            "{name}: {x} vs pinned {y} (row {key})"
                        );
                    }
                }
                _ => assert_eq!(a, b, "{name} (row {key})"),
            }
        }
    }
}

/// The small campaign with a third load, 50 N, so that the coefficient pool has a load to
/// leave out.
fn three_load_profile(dir: &Path, runs_per_cell: u32) -> CampaignProfile {
    let small = small_profile(dir, runs_per_cell);
    let text = small.text.replace(
        "fixed_amplitudes_n = [350.0]",
        "fixed_amplitudes_n = [350.0, 50.0]",
    );
    assert_ne!(text, small.text);
    let path = dir.join("three.toml");
    std::fs::write(&path, &text).unwrap();
    CampaignProfile::load(&path).unwrap()
}

#[test]
fn the_coefficient_table_pools_the_compensated_and_350_n_runs_only() {
    let root = scratch("pooling");
    let profile = three_load_profile(&root, 6);
    assert_eq!(profile.loads.len(), 3);
    let dir = root.join("run");
    seed_compensation(&dir);
    run_campaign(&profile, &options(&dir, 2, None), fake_runner).unwrap();
    alc::report::report(&dir, &alc::report::ReportOptions::default()).unwrap();
    let rows = read_runs(&dir.join("runs.csv")).unwrap().rows;
    let coefficients = std::fs::read_to_string(dir.join("coefficients.csv")).unwrap();
    for bearing in ["soft", "stiff"] {
        for freq in [120.0, 205.0] {
            let of_cell = |loads: &[&str]| {
                rows.iter()
                    .filter(|r| r.key.bearing == bearing && r.key.freq_rad_s == freq)
                    .filter(|r| loads.contains(&r.key.load.as_str()))
                    .filter(|r| r.result != ResultClass::Failure)
                    .count()
            };
            let pooled = of_cell(&["compensated", "350"]);
            let all = of_cell(&["compensated", "350", "50"]);
            assert!(pooled < all, "the 50 N runs must be there to leave out");
            let prefix = format!("{bearing},{freq:?},");
            let line = coefficients
                .lines()
                .find(|l| l.starts_with(&prefix))
                .unwrap_or_else(|| panic!("{prefix} in {coefficients}"));
            let n: usize = line.split(',').nth(2).unwrap().parse().unwrap();
            assert_eq!(n, pooled, "{line}");
            for r in rows
                .iter()
                .filter(|r| r.key.bearing == bearing && r.key.freq_rad_s == freq)
            {
                let want = r.result != ResultClass::Failure && r.key.load != "50";
                assert_eq!(alc::report::in_coefficient_pool(r), want, "{}", r.key);
            }
        }
    }
    let md = std::fs::read_to_string(dir.join("coefficients.md")).unwrap();
    assert!(md.contains("compensated and 350 N loads pooled"), "{md}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_procedures_table_sets_the_thesis_beside_both_procedures() {
    let root = scratch("procedures");
    let profile = small_profile(&root, 6);
    let ours = root.join("ours");
    let under = root.join("under");
    for d in [&ours, &under] {
        seed_compensation(d);
        run_campaign(&profile, &options(d, 2, None), fake_runner).unwrap();
    }
    let opts = alc::report::ReportOptions {
        thesis_procedure_dir: Some(under.clone()),
        ..alc::report::ReportOptions::default()
    };
    let written = alc::report::report(&ours, &opts).unwrap();
    assert!(written.iter().any(|p| p.ends_with("procedures.csv")));
    let csv = std::fs::read_to_string(ours.join("procedures.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // Soft, compensated, 120 rad/s: the thesis's Table 7 median is 1.63 %.
    let cell = rows
        .iter()
        .find(|r| r[0] == "soft" && r[1] == "compensated" && r[2] == "120.0")
        .unwrap_or_else(|| panic!("{csv}"));
    assert_eq!(cell[col("thesis_amp_median_pct")], "1.63");
    // Both campaigns are the same fake runs: the two medians and ratios agree, and the
    // ratio is the median over the thesis's figure.
    let get = |r: &Vec<&str>, c: &str| r[col(c)].parse::<f64>().unwrap();
    for r in &rows {
        let theirs = get(r, "thesis_amp_median_pct");
        let under_m = get(r, "thesis_procedure_amp_median_pct");
        assert_eq!(under_m, get(r, "ours_amp_median_pct"), "{r:?}");
        assert_eq!(
            get(r, "thesis_procedure_amp_ratio"),
            get(r, "ours_amp_ratio")
        );
        assert!((get(r, "thesis_procedure_amp_ratio") - under_m / theirs).abs() < 1e-12);
        let ratio = under_m / theirs;
        let off = ratio.is_finite() && !(1.0 / 3.0..=3.0).contains(&ratio);
        assert_eq!(r[col("off_3x")] == "yes", off, "{r:?}");
    }
    // The overall rows per bearing use Table 10.
    let all = rows
        .iter()
        .find(|r| r[0] == "stiff" && r[1] == "all")
        .unwrap();
    assert_eq!(all[col("thesis_amp_median_pct")], "0.32");
    assert!(
        std::fs::read_to_string(ours.join("report.md"))
            .unwrap()
            .contains("thesis proc.")
    );
    let _ = std::fs::remove_dir_all(&root);
}
