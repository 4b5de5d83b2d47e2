//! Recordings that can run all day (issue 14): their size per minute idle and running, a
//! session of back-to-back runs analysed run by run, and a file-size limit that pauses the
//! recorder of `alc run` without costing the run's result.

use std::path::Path;
use std::process::Command as Process;
use std::time::Instant;

use alc::recording::{Recorder, Recording, RecordingPlant, analyze, wall_clock_s};
use alc_engine::measure::Phasor;
use alc_engine::run::{TestPlan, run_on_plant};
use alc_plant::{BLOCK_LEN, Plant, SampleBlock};
use alc_sim::{SimRig, Start};

use crate::recording::{ANALYZE_TOLERANCE, profiles, scratch, shared, soft_model, spec};

/// Bytes of the recording's NetCDF files.
fn recorded_bytes(dir: &Path) -> u64 {
    ["samples.nc", "idle.nc", "events.nc"]
        .iter()
        .map(|f| std::fs::metadata(dir.join(f)).map_or(0, |m| m.len()))
        .sum()
}

/// MB (10^6 bytes) per minute of plant time for `samples` samples at `rate_hz`.
fn mb_per_minute(bytes: u64, samples: u64, rate_hz: f64) -> f64 {
    bytes as f64 / 1e6 / (samples as f64 / rate_hz / 60.0)
}

#[test]
fn an_idle_minute_takes_at_most_10_mb_and_a_running_one_at_most_60() {
    // Running: the shared recorded identification (shakers on throughout).
    let r = shared();
    let rate = r.info.sample_rate_hz;
    let running = mb_per_minute(
        recorded_bytes(&r.dir),
        (r.blocks.len() * BLOCK_LEN) as u64,
        rate,
    );
    // Idle: a minute of blocks with both shakers off and no command.
    let dir = scratch("idle-minute").join("rec");
    let mut rec = Recorder::create(&dir, &r.info, &profiles()).unwrap();
    let blocks = (60.0 * rate) as u64 / BLOCK_LEN as u64;
    let mut b = SampleBlock::empty();
    b.header.sample_rate_hz = rate;
    for seq in 0..blocks {
        b.header.seq = seq;
        b.header.first_sample = seq * BLOCK_LEN as u64;
        b.accel_m_s2[0] = [seq as f64 * 1e-3; BLOCK_LEN];
        rec.record_block(&b, 1000.0 + seq as f64 * BLOCK_LEN as f64 / rate);
    }
    rec.close(2000.0);
    assert_eq!(rec.paused(), None);
    let idle = mb_per_minute(recorded_bytes(&dir), blocks * BLOCK_LEN as u64, rate);
    eprintln!("recording size: running {running:.1} MB/min, idle {idle:.2} MB/min");
    assert!(running <= 60.0, "running: {running} MB per minute");
    assert!(idle <= 10.0, "idle: {idle} MB per minute");
    let back = Recording::open(&dir).unwrap();
    // The first block and the pre-trigger at the end are at full rate; the rest summarised.
    assert_eq!(back.blocks(), 1 + 200);
    assert_eq!(back.idle_blocks() as u64, blocks - 201);
}

#[test]
fn a_session_of_two_runs_is_analysed_run_by_run() {
    let dir = scratch("two-runs").join("rec");
    let rig: SimRig = SimRig::new(soft_model(), "two", Start::Levitating).unwrap();
    let recorder = Recorder::create(&dir, rig.describe(), &profiles()).unwrap();
    let mut plant = RecordingPlant::new(rig, recorder);
    let mut link = alc_engine::link::CommandLink::new();
    let mut records = Vec::new();
    for freq in [650.0, 440.0] {
        let mut s = spec();
        s.freq_rad_s = freq;
        let record = run_on_plant(
            &mut plant,
            &s,
            &TestPlan::default(),
            &mut link,
            Instant::now(),
        )
        .expect("run");
        records.push(record);
    }
    let (_, mut recorder) = plant.into_parts();
    recorder.close(wall_clock_s());
    let a = analyze(&dir, TestPlan::default().window).unwrap();
    assert_eq!(a.runs.len(), 2, "{}", a.report());
    for (run, record) in a.runs.iter().zip(&records) {
        assert_eq!(run.stages.len(), record.stages.len(), "{}", a.report());
        assert_eq!(run.stages[0].freq_rad_s, record.freq_rad_s);
        let f = record
            .identified_force
            .expect("a strong run identifies a force");
        let expected = Phasor::from_polar(f.amplitude_n, f.phase_deg.to_radians());
        assert!(
            (run.identified_force - expected).norm() <= ANALYZE_TOLERANCE * expected.norm(),
            "{} vs {expected}",
            run.identified_force
        );
    }
    assert!(a.report().contains("run 2: 440 rad/s"), "{}", a.report());
}

#[test]
fn a_file_size_limit_pauses_alc_runs_recorder_and_the_result_is_printed() {
    let dir = scratch("ulimit").join("rec");
    // No `trap`: alc itself ignores SIGXFSZ. 1000 blocks of 1 KiB: about a third of the run.
    let out = Process::new("bash")
        .arg("-c")
        .arg("ulimit -f 1000; exec \"$0\" run --freq-rad-s 650 --force-n 350 --record \"$1\"")
        .arg(env!("CARGO_BIN_EXE_alc"))
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("identified force:"), "{stdout}");
    assert!(
        stderr.contains("warning: recording paused: cannot write"),
        "{stderr}"
    );
    assert!(stderr.contains("File too large"), "{stderr}");
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    let rec = Recording::open(&dir).unwrap();
    assert!(rec.blocks() > 0 && rec.blocks() < shared().blocks.len());
    assert!(rec.run_record().is_some(), "result.json is written");
}

/// Writes a one-hour recording (a run of 36 stages, shakers on throughout) into the directory
/// named by `ALC_HOUR_RECORDING`, through the recorder API and without simulating: the file
/// on which the memory of `alc analyze`, `alc export` and `alc-replay` is measured (README).
/// Run it with `ALC_HOUR_RECORDING=DIR cargo test --test it one_hour -- --ignored`.
#[test]
#[ignore = "writes about 2.8 GB; run by hand to measure memory on an hour's recording"]
fn one_hour_recording_for_the_memory_measurement() {
    let Some(dir) = std::env::var_os("ALC_HOUR_RECORDING") else {
        return;
    };
    let dir = std::path::PathBuf::from(dir);
    let info = &shared().info;
    let rate = info.sample_rate_hz;
    // An hour is about 2.8 GB: above the default cap of 2 GB.
    let limits = alc::recording::RecordLimits::with_max_mb(4000);
    let mut rec = Recorder::create_with(&dir, info, &profiles(), limits).unwrap();
    let w = 650.0;
    let blocks = (3600.0 * rate) as u64 / BLOCK_LEN as u64;
    let per_stage = blocks / 36;
    let mut id = 0;
    let mut send = |rec: &mut Recorder, kind: alc_plant::CommandKind, sample: u64| {
        id += 1;
        rec.record_command(&alc_plant::Command { id, kind }, 1.0);
        rec.record_ack(&alc_plant::Ack::accepted(id, sample), 1.0, true);
    };
    send(
        &mut rec,
        alc_plant::CommandKind::SetFrequency { freq_rad_s: w },
        0,
    );
    let mut b = SampleBlock::empty();
    b.header.sample_rate_hz = rate;
    b.header.settings.excitation_amplitude_n = 100.0;
    for seq in 0..blocks {
        if seq % per_stage == 0 {
            let kind = alc_plant::CommandKind::Cancellation {
                amplitude_n: (seq / per_stage) as f64,
                phase_deg: 0.0,
            };
            send(&mut rec, kind, seq * BLOCK_LEN as u64);
        }
        b.header.seq = seq;
        b.header.first_sample = seq * BLOCK_LEN as u64;
        for i in 0..BLOCK_LEN {
            let c = (w * b.time_s(i)).cos();
            b.accel_m_s2[0][i] = 0.1 * c;
            b.shaker_force_n[alc_plant::CANCELLATION][i] = c;
            b.shaker_force_n[alc_plant::EXCITATION][i] = 100.0 * c;
            b.rel_disp_m[0][i] = 1e-5 * c;
            b.rel_disp_m[1][i] = 1e-5 * c;
        }
        rec.record_block(&b, 1.0 + seq as f64 * BLOCK_LEN as f64 / rate);
    }
    rec.close(4000.0);
    assert_eq!(rec.paused(), None);
    assert_eq!(Recording::open(&dir).unwrap().blocks() as u64, blocks);
    let a = analyze(&dir, TestPlan::default().window).unwrap();
    assert_eq!(a.runs[0].stages.len(), 36);
}
