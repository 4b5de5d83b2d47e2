//! Session recording (issue 8): a recorded run read back by Python, a SIGKILL, a full disk,
//! re-analysis and the replay plant.
//!
//! The reference for every comparison is what passed through the recorder, captured by a tap
//! plant between the simulated rig and the `RecordingPlant`. The SIGKILL and full-disk tests run
//! their recording loop in a child process: this test binary itself, re-run with the ignored test
//! `recording_child` and the environment variable `ALC_RECORDING_CHILD`.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use alc::recording::{
    EventKind, Recorder, Recording, RecordingPlant, ReplayPlant, analyze, export_csv, wall_clock_s,
};
use alc_engine::measure::Phasor;
use alc_engine::record::{ResultClass, RunRecord, RunSpec};
use alc_engine::run::{TestPlan, run_on_plant};
use alc_plant::{
    Ack, BLOCK_LEN, CANCELLATION, Command, CommandKind, EXCITATION, Plant, PlantError, PlantInfo,
    PlantKind, SampleBlock,
};
use alc_sim::{RigModel, SimRig, Start};

use crate::common::*;

/// Passes everything through and keeps a copy.
struct Tap<P: Plant> {
    inner: P,
    blocks: Vec<SampleBlock>,
    commands: Vec<Command>,
    acks: Vec<Ack>,
}

impl<P: Plant> Plant for Tap<P> {
    fn describe(&self) -> &PlantInfo {
        self.inner.describe()
    }
    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        self.commands.push(command);
        let ack = self.inner.command(command)?;
        self.acks.push(ack);
        Ok(ack)
    }
    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        self.inner.next_block(out, timeout)?;
        self.blocks.push(*out);
        Ok(())
    }
}

pub(crate) fn soft_model() -> Arc<RigModel> {
    model("soft", false)
}

pub(crate) fn spec() -> RunSpec {
    RunSpec {
        bearing: "soft".into(),
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: 0.0,
        error_seed: None,
    }
}

pub(crate) fn profiles() -> Vec<(String, String)> {
    let p = crate::common::profiles();
    ["rig/alctr-2017.toml", "bearings/soft.toml"]
        .iter()
        .map(|f| {
            (
                f.to_string(),
                std::fs::read_to_string(p.join(f)).expect("profile"),
            )
        })
        .collect()
}

pub(crate) fn scratch(tag: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("recording-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// A recorded `alc run` at 650 rad/s and 350 N, with what passed through the recorder.
pub(crate) struct Recorded {
    pub dir: PathBuf,
    pub blocks: Vec<SampleBlock>,
    pub commands: Vec<Command>,
    pub acks: Vec<Ack>,
    pub record: RunRecord,
    pub info: PlantInfo,
}

/// Runs the identification recorded into `dir`; returns the tap's copies and the record.
fn recorded_run(dir: &Path) -> (Tap<SimRig>, RunRecord, Option<String>) {
    let rig: SimRig = SimRig::new(soft_model(), "rec", Start::Levitating).expect("rig");
    let tap = Tap {
        inner: rig,
        blocks: Vec::new(),
        commands: Vec::new(),
        acks: Vec::new(),
    };
    let recorder = Recorder::create(dir, tap.describe(), &profiles()).expect("recorder");
    let mut plant = RecordingPlant::new(tap, recorder);
    let mut link = alc_engine::link::CommandLink::new();
    let record = run_on_plant(
        &mut plant,
        &spec(),
        &TestPlan::default(),
        &mut link,
        Instant::now(),
    )
    .expect("run");
    let warning = plant.take_new_warning();
    let (tap, mut recorder) = plant.into_parts();
    recorder
        .finish_run(&record, wall_clock_s())
        .expect("finish");
    (tap, record, warning)
}

pub(crate) fn shared() -> &'static Recorded {
    static R: OnceLock<Recorded> = OnceLock::new();
    R.get_or_init(|| {
        let dir = scratch("shared").join("rec");
        let (tap, record, warning) = recorded_run(&dir);
        assert_eq!(warning, None);
        assert_eq!(record.result, ResultClass::Strong, "{:?}", record.reason);
        // Recording changes nothing that passes through: the same run unrecorded is the same.
        let mut plain =
            alc::in_process::run_identification(&soft_model(), &spec(), &TestPlan::default())
                .expect("unrecorded run");
        let mut recorded = record.clone();
        (plain.wall_s, recorded.wall_s) = (0.0, 0.0);
        assert_eq!(
            serde_json::to_string(&plain).unwrap(),
            serde_json::to_string(&recorded).unwrap()
        );
        Recorded {
            dir,
            info: tap.describe().clone(),
            blocks: tap.blocks,
            commands: tap.commands,
            acks: tap.acks,
            record,
        }
    })
}

/// The value of a `samples.nc` variable at sample `i` of `b`, computed from the block alone.
fn block_value(name: &str, b: &SampleBlock, i: usize) -> f64 {
    let h = &b.header;
    let s = &h.settings;
    let pair = |c: char| (c as u8 - b'a') as usize;
    match name {
        "first_sample_index" => h.first_sample as f64,
        "first_time_s" => b.time_s(0),
        "excitation_force_n" => b.shaker_force_n[EXCITATION][i],
        "cancellation_force_n" => b.shaker_force_n[CANCELLATION][i],
        "truth_bearing_force_n" => b.truth_bearing_force_n[i],
        "truth_housing_accel_m_s2" => b.truth_housing_accel_m_s2[i],
        "flags" => f64::from(h.flags.0),
        "block_seq" => h.seq as f64,
        "last_command_id" => h.last_command_id as f64,
        "freq_rad_s" => s.freq_rad_s,
        "excitation_amplitude_n" => s.excitation_amplitude_n,
        "excitation_phase_deg" => s.excitation_phase_deg,
        "static_n" => s.static_n,
        "cancellation_amplitude_n" => s.cancellation_amplitude_n,
        "cancellation_phase_deg" => s.cancellation_phase_deg,
        "rel_disp_1_m" => b.rel_disp_m[0][i],
        "rel_disp_2_m" => b.rel_disp_m[1][i],
        n if n.starts_with("accel_") => b.accel_m_s2[(n.as_bytes()[6] - b'0') as usize][i],
        n if n.starts_with("gap_") => b.gap_m[pair(n.as_bytes()[4] as char)][i],
        n if n.starts_with("coil_") => {
            let p = pair(n.as_bytes()[5] as char);
            b.coil_current_a[2 * p + usize::from(n.contains("bottom"))][i]
        }
        other => panic!("no such variable '{other}'"),
    }
}

/// Every variable of `samples.nc` but the wall time, for a plant with `accels` accelerometers,
/// and whether it is one value per block (a header field) rather than a row of samples.
fn hashed_names(accels: usize) -> Vec<(String, bool)> {
    let mut v: Vec<(String, bool)> = [
        "first_sample_index",
        "first_time_s",
        "flags",
        "block_seq",
        "last_command_id",
        "freq_rad_s",
        "excitation_amplitude_n",
        "excitation_phase_deg",
        "static_n",
        "cancellation_amplitude_n",
        "cancellation_phase_deg",
    ]
    .iter()
    .map(|n| (n.to_string(), true))
    .collect();
    let mut rows: Vec<String> = (0..accels).map(|k| format!("accel_{k}_m_s2")).collect();
    rows.extend(["a", "b", "c", "d"].map(|p| format!("gap_{p}_m")));
    for p in ["a", "b", "c", "d"] {
        rows.push(format!("coil_{p}_top_a"));
        rows.push(format!("coil_{p}_bottom_a"));
    }
    rows.extend(
        [
            "rel_disp_1_m",
            "rel_disp_2_m",
            "excitation_force_n",
            "cancellation_force_n",
            "truth_bearing_force_n",
            "truth_housing_accel_m_s2",
        ]
        .map(String::from),
    );
    v.extend(rows.into_iter().map(|n| (n, false)));
    v
}

/// A block as a recording keeps it: every sensor channel rounded to float32 (the header is
/// kept exactly).
pub(crate) fn as_recorded(b: &SampleBlock) -> SampleBlock {
    let mut r = *b;
    let round = |x: &mut f64| *x = f64::from(*x as f32);
    for ch in r
        .accel_m_s2
        .iter_mut()
        .chain(r.gap_m.iter_mut())
        .chain(r.coil_current_a.iter_mut())
        .chain(r.rel_disp_m.iter_mut())
        .chain(r.shaker_force_n.iter_mut())
    {
        ch.iter_mut().for_each(round);
    }
    r.truth_bearing_force_n.iter_mut().for_each(round);
    r.truth_housing_accel_m_s2.iter_mut().for_each(round);
    r
}

/// The command columns of `events.nc`, as `read_recording.py` hashes them, from the commands.
fn command_bytes(commands: &[Command]) -> Vec<u8> {
    let n = f64::NAN;
    // kind, levitate_on, freq_rad_s, amplitude_n, phase_deg, static_n, seed
    let rows: Vec<[f64; 8]> = commands
        .iter()
        .map(|c| {
            let id = c.id as f64;
            match c.kind {
                CommandKind::Levitate { on } => [1.0, id, f64::from(u8::from(on)), n, n, n, n, n],
                CommandKind::SetFrequency { freq_rad_s } => [2.0, id, n, freq_rad_s, n, n, n, n],
                CommandKind::Excitation {
                    amplitude_n,
                    phase_deg,
                    static_n,
                } => [3.0, id, n, n, amplitude_n, phase_deg, static_n, n],
                CommandKind::Cancellation {
                    amplitude_n,
                    phase_deg,
                } => [4.0, id, n, n, amplitude_n, phase_deg, n, n],
                CommandKind::AllStop => [5.0, id, n, n, n, n, n, n],
                ref other => panic!("unexpected command {other:?}"),
            }
        })
        .collect();
    let mut out = Vec::new();
    for k in 0..8 {
        for r in &rows {
            out.extend_from_slice(&r[k].to_be_bytes());
        }
    }
    out
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

/// Whether a block read back is the same bit for bit as block `b` as recorded
/// ([`as_recorded`]), in the header and every recorded channel.
pub(crate) fn assert_same_block(a: &SampleBlock, b: &SampleBlock, accels: usize) {
    let b = &as_recorded(b);
    assert_eq!(a.header, b.header);
    for i in 0..BLOCK_LEN {
        for (name, _) in hashed_names(accels) {
            assert!(
                same_bits(block_value(&name, a, i), block_value(&name, b, i)),
                "{name} differs at sample {i} of block {}",
                a.header.seq
            );
        }
    }
}

/// A Python interpreter with scipy, as a researcher reading recordings would have: `ALC_PYTHON`
/// if set, else a virtual environment under the target directory, made on first use with the
/// `python3` on the PATH and `pip install scipy` from PyPI (the OS's own Python refuses a
/// system-wide `pip install`). Fails, rather than skips, when none can be had.
fn python_with_scipy() -> PathBuf {
    let works = |py: &std::path::Path| {
        Process::new(py)
            .args(["-c", "import scipy.io, numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if let Some(py) = std::env::var_os("ALC_PYTHON") {
        let py = PathBuf::from(py);
        assert!(
            works(&py),
            "ALC_PYTHON '{}' cannot import scipy",
            py.display()
        );
        return py;
    }
    let venv = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("py-scipy");
    let py = venv.join("bin/python");
    if works(&py) {
        return py;
    }
    let made = Process::new("python3")
        .args(["-m", "venv", "--clear"])
        .arg(&venv)
        .output()
        .expect("python3 is needed to read a recording back; install it or set ALC_PYTHON");
    assert!(
        made.status.success(),
        "cannot make a virtual environment at '{}' (Debian needs python3-venv): {}",
        venv.display(),
        String::from_utf8_lossy(&made.stderr)
    );
    let pip = Process::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "scipy",
        ])
        .output()
        .expect("run pip");
    assert!(
        pip.status.success() && works(&py),
        "cannot install scipy into '{}' (set ALC_PYTHON to a Python with scipy): {}",
        venv.display(),
        String::from_utf8_lossy(&pip.stderr)
    );
    py
}

#[test]
fn a_recorded_run_reads_back_in_python_bit_for_bit() {
    let python = python_with_scipy();
    let r = shared();
    let hashed = hashed_names(r.info.accelerometers);
    let names: Vec<&str> = hashed.iter().map(|(n, _)| n.as_str()).collect();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/read_recording.py");
    let out = Process::new(&python)
        .arg(&script)
        .arg(&r.dir)
        .args(&names)
        .output()
        .expect("run python3");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let mut bytes = Vec::new();
    for (name, per_block) in &hashed {
        for b in r.blocks.iter().map(as_recorded) {
            let n = if *per_block { 1 } else { BLOCK_LEN };
            for i in 0..n {
                bytes.extend_from_slice(&block_value(name, &b, i).to_be_bytes());
            }
        }
    }
    assert_eq!(got["blocks"], r.blocks.len());
    assert_eq!(got["samples"], r.blocks.len() * BLOCK_LEN);
    assert_eq!(got["samples_sha256"], sha256_hex(&bytes));
    assert_eq!(got["commands"], r.commands.len());
    assert_eq!(got["acks"], r.acks.len());
    assert_eq!(
        got["commands_sha256"],
        sha256_hex(&command_bytes(&r.commands))
    );
    assert_eq!(got["units"]["accel_0_m_s2"], "m s-2");
    assert_eq!(got["units"]["coil_a_top_a"], "A");
}

#[test]
fn a_recording_opens_in_rust_with_every_block_command_and_ack() {
    let r = shared();
    let rec = Recording::open(&r.dir).unwrap();
    assert_eq!(rec.blocks(), r.blocks.len());
    for (k, b) in r.blocks.iter().enumerate() {
        assert_same_block(&rec.block(k).unwrap(), b, r.info.accelerometers);
    }
    let commands: Vec<(u64, CommandKind)> = rec
        .events()
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Command(Some(k)) => Some((e.command_id, *k)),
            _ => None,
        })
        .collect();
    let expected: Vec<(u64, CommandKind)> = r.commands.iter().map(|c| (c.id, c.kind)).collect();
    assert_eq!(commands, expected);
    let acks: Vec<(u64, Option<u64>)> = rec
        .events()
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Ack { .. }))
        .map(|e| (e.command_id, e.sample_index))
        .collect();
    let expected: Vec<(u64, Option<u64>)> = r
        .acks
        .iter()
        .map(|a| (a.command_id, Some(a.effective_sample)))
        .collect();
    assert_eq!(acks, expected);
    assert_eq!(
        rec.run_record().unwrap().identified_force,
        r.record.identified_force
    );
    assert_eq!(rec.meta()["profiles"][1]["name"], "bearings/soft.toml");
    assert_eq!(
        rec.meta()["stages"].as_array().unwrap().len(),
        r.record.stages.len()
    );

    let csv = scratch("csv");
    export_csv(&r.dir, &csv).unwrap();
    let text = std::fs::read_to_string(csv.join("samples.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header[..4],
        ["sample_index", "time_s", "wall_time_s", "accel_0_m_s2"]
    );
    let first: Vec<f64> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(same_bits(
        first[3],
        as_recorded(&r.blocks[0]).accel_m_s2[0][0]
    ));
    assert_eq!(text.lines().count(), 1 + r.blocks.len() * BLOCK_LEN);
    let events = std::fs::read_to_string(csv.join("events.csv")).unwrap();
    assert!(events.starts_with("kind,command_id,sample_index,wall_time_s"));
    assert!(events.contains("\nset_frequency,"), "{events}");
}

/// How closely `alc analyze` of a recording reproduces the run's phasors, relative. The run
/// measured the doubles; the recording keeps the sensor channels as float32, which rounds each
/// sample by at most 2^-24 (6e-8) of its value. That rounding is far below every channel's noise
/// (the accelerometers' noise is about 1e-3 of a reading here), and the fit averages it over a
/// window of thousands of samples, so the phasors move by about 1e-9 (the largest difference
/// measured on this run: 1.3e-9 relative, in stage 1): a re-analysis cannot be told from the run
/// within the measurement's own uncertainty.
pub(crate) const ANALYZE_TOLERANCE: f64 = 1e-7;

#[test]
fn analyze_reproduces_the_recorded_stages() {
    let r = shared();
    let all = analyze(&r.dir, TestPlan::default().window).unwrap();
    assert_eq!(all.runs.len(), 1, "{}", all.report());
    let a = &all.runs[0];
    let close = |x: Phasor, y: Phasor, what: &str| {
        assert!(
            (x - y).norm() <= ANALYZE_TOLERANCE * y.norm(),
            "{what}: analyzed {x} recorded {y}"
        );
    };
    assert_eq!(a.stages.len(), r.record.stages.len(), "{}", all.report());
    for (k, (s, rec)) in a.stages.iter().zip(&r.record.stages).enumerate() {
        close(
            s.accel[0],
            Phasor::new(rec.x[0], rec.x[1]),
            &format!("stage {k}"),
        );
    }
    let f = r.record.identified_force.unwrap();
    let recorded = Phasor::from_polar(f.amplitude_n, f.phase_deg.to_radians());
    close(a.identified_force, recorded, "identified force");
    let k = r.record.coefficients.unwrap().stiffness_n_m;
    assert!((a.coefficients.stiffness_n_m - k).abs() <= ANALYZE_TOLERANCE * k.abs());
    let c = r.record.coefficients.unwrap().damping_n_s_m;
    assert!((a.coefficients.damping_n_s_m - c).abs() <= ANALYZE_TOLERANCE * k.abs() / 650.0);
    // Another window gives a (slightly) different, still finite answer.
    let longer = alc_engine::measure::SyncWindow {
        min_periods: 20,
        min_seconds: 0.2,
    };
    let b = analyze(&r.dir, longer).unwrap();
    assert!(b.runs[0].identified_force.norm().is_finite());
    assert!(all.report().contains("identified force"));
}

/// `alc analyze` of a staged run (issue 16 item 5: `alc-strict` on the force-free rejection,
/// stiff 350 N at 120 rad/s, whose uncontrolled and identification stages run at 8.5 % of the
/// excitation): the probe before the uncontrolled stage is no stage, the uncontrolled stage
/// begins at the change of the excitation alone, and every stage is the recorded one, measured
/// at its fraction.
#[test]
fn analyze_of_a_staged_run_reproduces_the_recorded_stages() {
    let root = scratch("analyze-staged");
    let text =
        std::fs::read_to_string(crate::common::profiles().join("rig/alctr-2017.toml")).unwrap();
    let rig_text = text.replace("# rejection = \"force-free\"", "rejection = \"force-free\"");
    assert_ne!(rig_text, text);
    let rig = root.join("rig-ff.toml");
    std::fs::write(&rig, rig_text).unwrap();
    let dir = root.join("rec");
    let out = alc(&[
        "run",
        "--rig",
        rig.to_str().unwrap(),
        "--bearing",
        "stiff",
        "--freq-rad-s",
        "120",
        "--force-n",
        "350",
        "--procedure",
        "alc-strict",
        "--json",
        "--record",
        dir.to_str().unwrap(),
    ]);
    let v = json(&out);
    assert_eq!(v["result"], "strong", "{v}");
    let record: RunRecord = serde_json::from_value(v).unwrap();
    let f = record.stages[0].excitation_fraction;
    assert!(f > 0.05 && f < 0.1, "{f}");
    let all = analyze(&dir, TestPlan::default().window).unwrap();
    let a = &all.runs[0];
    assert_eq!(a.stages.len(), record.stages.len(), "{}", all.report());
    for (k, (s, rec)) in a.stages.iter().zip(&record.stages).enumerate() {
        let want = Phasor::new(rec.x[0], rec.x[1]);
        assert!(
            (s.accel[0] - want).norm() <= ANALYZE_TOLERANCE * want.norm(),
            "stage {k}: analyzed {} recorded {want}",
            s.accel[0]
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// A recording cut short (here: its samples halved, as a full disk or a killed run leaves it)
/// is analysed as far as it goes, but the cancellation of its last stage is not claimed as the
/// identified force.
#[test]
fn a_recording_cut_before_the_runs_end_claims_no_identified_force() {
    let r = shared();
    let dir = std::env::temp_dir().join(format!("alc-cut-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(&r.dir).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
    }
    let samples = dir.join("samples.nc");
    let len = std::fs::metadata(&samples).unwrap().len();
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(&samples)
        .unwrap();
    f.set_len(len / 2).unwrap();
    let a = analyze(&dir, TestPlan::default().window).unwrap();
    let report = a.report();
    assert!(a.runs[0].stages.len() < r.record.stages.len(), "{report}");
    assert!(report.contains("the recording ends at stage"), "{report}");
    assert!(!report.contains("\nidentified force"), "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_replay_plant_yields_the_recorded_blocks_and_refuses_commands() {
    let r = shared();
    let mut plant = ReplayPlant::open(&r.dir).unwrap();
    assert_eq!(plant.describe().kind, PlantKind::Replay);
    assert_eq!(plant.describe().sample_rate_hz, r.info.sample_rate_hz);
    assert_eq!(
        plant.describe().limits.housing_mass_kg,
        r.info.limits.housing_mass_kg
    );
    let ack = plant
        .command(Command {
            id: 9,
            kind: CommandKind::AllStop,
        })
        .unwrap();
    assert!(!ack.accepted);
    let reason = format!(
        "a replay plant cannot be commanded: it plays back recording '{}'",
        r.dir.display()
    );
    assert_eq!(ack.reason(), reason);
    let mut block = SampleBlock::empty();
    for b in &r.blocks {
        plant.next_block(&mut block, Duration::ZERO).unwrap();
        assert_same_block(&block, b, r.info.accelerometers);
    }
    assert!(plant.ended());
    let err = plant.next_block(&mut block, Duration::ZERO).unwrap_err();
    assert!(err.to_string().contains("has ended"), "{err}");
}

/// Spawns this test binary as a recording child in `mode`, writing into `dir`, optionally
/// through `sh -c` with a file-size limit.
fn spawn_child(mode: &str, dir: &Path, fsize_blocks: Option<u32>) -> std::process::Child {
    let exe = std::env::current_exe().expect("test binary");
    let args = [
        "recording::recording_child",
        "--exact",
        "--ignored",
        "--nocapture",
        "--test-threads=1",
    ];
    let mut cmd = match fsize_blocks {
        // SIGXFSZ is ignored, so a write past the limit fails with EFBIG as on a full disk.
        Some(n) => {
            let mut c = Process::new("sh");
            c.arg("-c")
                .arg(format!("trap '' XFSZ; ulimit -f {n} && exec \"$0\" \"$@\""))
                .arg(exe)
                .args(args);
            c
        }
        None => {
            let mut c = Process::new(exe);
            c.args(args);
            c
        }
    };
    cmd.env("ALC_RECORDING_CHILD", format!("{mode}:{}", dir.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the recording child")
}

/// The recording loop of the SIGKILL and full-disk tests (run only as a child).
#[test]
#[ignore = "run by other tests as a child process"]
fn recording_child() {
    let Ok(spec_env) = std::env::var("ALC_RECORDING_CHILD") else {
        return;
    };
    let (mode, dir) = spec_env.split_once(':').expect("mode:dir");
    let dir = PathBuf::from(dir);
    match mode {
        "paced" => {
            // A free-running rig recorded at real time until killed.
            let rig: SimRig = SimRig::new(soft_model(), "paced", Start::Levitating).expect("rig");
            let rate = rig.describe().sample_rate_hz;
            let recorder = Recorder::create(&dir, rig.describe(), &profiles()).expect("recorder");
            let mut plant = RecordingPlant::new(rig, recorder);
            // A run: the shakers on, so every block is kept at full rate.
            for (id, kind) in [
                (1, CommandKind::SetFrequency { freq_rad_s: 650.0 }),
                (
                    2,
                    CommandKind::Excitation {
                        amplitude_n: 100.0,
                        phase_deg: 0.0,
                        static_n: 0.0,
                    },
                ),
            ] {
                let ack = plant.command(Command { id, kind }).expect("command");
                assert!(ack.accepted, "{}", ack.reason());
            }
            println!("READY");
            let t0 = Instant::now();
            let mut block = SampleBlock::empty();
            let mut n = 0u64;
            // A bound, in case the parent dies without killing it.
            while t0.elapsed() < Duration::from_secs(60) {
                plant.next_block(&mut block, Duration::ZERO).expect("block");
                n += 1;
                let due = Duration::from_secs_f64(n as f64 * BLOCK_LEN as f64 / rate);
                if let Some(wait) = due.checked_sub(t0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
        }
        "run" => {
            let (_, record, warning) = recorded_run(&dir);
            if let Some(w) = warning {
                eprintln!("warning: {w}");
            }
            let mut record = record;
            record.wall_s = 0.0;
            println!("RESULT {}", serde_json::to_string(&record).expect("json"));
        }
        other => panic!("unknown child mode '{other}'"),
    }
}

#[test]
fn a_recording_killed_with_sigkill_opens_with_all_but_the_last_second() {
    let dir = scratch("sigkill").join("rec");
    let mut child = spawn_child("paced", &dir, None);
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = BufReader::new(stdout).lines();
    assert!(
        lines.any(|l| l.map(|l| l.contains("READY")).unwrap_or(false)),
        "the child did not start"
    );
    std::thread::sleep(Duration::from_millis(1100));
    let killed_at = wall_clock_s();
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let rec = Recording::open(&dir).expect("the killed recording opens");
    assert!(rec.blocks() > 0);
    let last = rec.block_wall_time_s(rec.blocks() - 1).unwrap();
    let first = rec.block_wall_time_s(0).unwrap();
    assert!(
        last >= killed_at - 1.0,
        "the last block kept was received {:.2} s before the kill (recording began {:.2} s before it)",
        killed_at - last,
        killed_at - first
    );
    // Every block kept is whole and in order.
    for k in 0..rec.blocks() {
        assert_eq!(rec.block(k).unwrap().header.seq, k as u64);
    }
}

#[test]
fn on_a_full_disk_the_run_completes_warns_and_keeps_what_was_recorded() {
    let dir = scratch("full").join("rec");
    // 2048 blocks of the shell's unit: 1 MiB (dash, 512-byte blocks) or 2 MiB (bash).
    let child = spawn_child("run", &dir, Some(2048));
    let out = child.wait_with_output().expect("child");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stderr}\n{stdout}");
    assert!(
        stderr.contains("warning: recording paused: cannot write"),
        "{stderr}"
    );
    let json = stdout
        .lines()
        .find_map(|l| l.split_once("RESULT ").map(|(_, json)| json))
        .unwrap_or_else(|| panic!("no result from the child:\n{stdout}"));
    let r = shared();
    let mut expected = r.record.clone();
    expected.wall_s = 0.0;
    // Compared as text: serde_json writes floats exactly but may read them back a bit off.
    assert_eq!(
        json,
        serde_json::to_string(&expected).unwrap(),
        "the run is the same with recording paused"
    );
    let rec = Recording::open(&dir).expect("the recording opens");
    assert!(rec.blocks() > 0 && rec.blocks() < r.blocks.len());
    for k in 0..rec.blocks() {
        assert_same_block(&rec.block(k).unwrap(), &r.blocks[k], r.info.accelerometers);
    }
    assert!(rec.samples() < rec.blocks() * BLOCK_LEN + BLOCK_LEN);
    assert!(rec.run_record().is_some(), "result.json is written");
}

/// SHA-256 (FIPS 180-4), so that the test needs no crate to check the Python script's hashes.
fn sha256_hex(data: &[u8]) -> String {
    const K: [u32; 64] = [
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
        0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
        0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
        0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
        0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
        0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
        0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
        0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
        0xc67178f2,
    ];
    let mut h: [u32; 8] = [
        0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
        0x5be0cd19,
    ];
    let mut msg = data.to_vec();
    let bits = (data.len() as u64).wrapping_mul(8);
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&bits.to_be_bytes());
    for chunk in msg.chunks_exact(64) {
        let mut w = [0u32; 64];
        for t in 0..16 {
            w[t] = u32::from_be_bytes([
                chunk[4 * t],
                chunk[4 * t + 1],
                chunk[4 * t + 2],
                chunk[4 * t + 3],
            ]);
        }
        for t in 16..64 {
            let s0 = w[t - 15].rotate_right(7) ^ w[t - 15].rotate_right(18) ^ (w[t - 15] >> 3);
            let s1 = w[t - 2].rotate_right(17) ^ w[t - 2].rotate_right(19) ^ (w[t - 2] >> 10);
            w[t] = w[t - 16]
                .wrapping_add(s0)
                .wrapping_add(w[t - 7])
                .wrapping_add(s1);
        }
        let [mut a, mut b, mut c, mut d, mut e, mut f, mut g, mut hh] = h;
        for t in 0..64 {
            let s1 = e.rotate_right(6) ^ e.rotate_right(11) ^ e.rotate_right(25);
            let ch = (e & f) ^ (!e & g);
            let t1 = hh
                .wrapping_add(s1)
                .wrapping_add(ch)
                .wrapping_add(K[t])
                .wrapping_add(w[t]);
            let s0 = a.rotate_right(2) ^ a.rotate_right(13) ^ a.rotate_right(22);
            let maj = (a & b) ^ (a & c) ^ (b & c);
            let t2 = s0.wrapping_add(maj);
            hh = g;
            g = f;
            f = e;
            e = d.wrapping_add(t1);
            d = c;
            c = b;
            b = a;
            a = t1.wrapping_add(t2);
        }
        for (x, y) in h.iter_mut().zip([a, b, c, d, e, f, g, hh]) {
            *x = x.wrapping_add(y);
        }
    }
    h.iter().map(|x| format!("{x:08x}")).collect()
}

#[test]
fn the_test_sha256_matches_a_known_digest() {
    assert_eq!(
        sha256_hex(b"abc"),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
    assert_eq!(
        sha256_hex(b""),
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
    );
}

/// A replay process killed and reaped when dropped.
struct ReplayProcess(std::process::Child);

impl Drop for ReplayProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn alc_replay_serves_the_recording_over_ipc_and_refuses_commands() {
    use alc_plant::ipc::{ClientConfig, IpcPlant, list_plants};
    let r = shared();
    let name = format!("t{}-replay", std::process::id());
    let child = Process::new(env!("CARGO_BIN_EXE_alc-replay"))
        .args(["--name", &name, "--pace", "realtime"])
        .arg(&r.dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start alc-replay");
    let mut replay = ReplayProcess(child);
    let t0 = Instant::now();
    while !list_plants()
        .unwrap_or_default()
        .iter()
        .any(|p| p.name == name)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "plant '{name}' did not appear"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut plant = IpcPlant::connect(&name, ClientConfig::default()).expect("connect");
    assert_eq!(plant.describe().kind, PlantKind::Replay);
    let ack = plant
        .command(Command {
            id: 1,
            kind: CommandKind::Cancellation {
                amplitude_n: 1.0,
                phase_deg: 0.0,
            },
        })
        .expect("ack");
    assert!(!ack.accepted);
    assert!(
        ack.reason().contains("a replay plant cannot be commanded"),
        "{}",
        ack.reason()
    );
    let mut block = SampleBlock::empty();
    let mut seen = 0;
    while plant.next_block(&mut block, Duration::from_secs(2)).is_ok() {
        let k = block.header.seq as usize;
        let mut expected = r.blocks[k];
        // The transport marks blocks after a loss; the channels are as recorded.
        expected.header.flags = block.header.flags;
        assert_same_block(&block, &expected, r.info.accelerometers);
        seen += 1;
        if k + 1 == r.blocks.len() {
            break;
        }
    }
    assert!(
        seen > r.blocks.len() / 2,
        "only {seen} of {} blocks",
        r.blocks.len()
    );
    let status = replay.0.wait().expect("alc-replay exits");
    assert!(status.success(), "alc-replay ended with {status}");
}

#[test]
fn the_recorded_in_process_run_is_the_plain_run() {
    let dir = scratch("helper").join("rec");
    let recorder = Recorder::create(&dir, &shared().info, &profiles()).unwrap();
    let (mut record, mut recorder) = alc::recording::run_identification_recorded(
        &soft_model(),
        &spec(),
        &TestPlan::default(),
        recorder,
    )
    .unwrap();
    recorder.finish_run(&record, wall_clock_s()).unwrap();
    assert_eq!(recorder.paused(), None);
    let mut expected = shared().record.clone();
    (record.wall_s, expected.wall_s) = (0.0, 0.0);
    assert_eq!(
        serde_json::to_string(&record).unwrap(),
        serde_json::to_string(&expected).unwrap()
    );
    let back = Recording::open(&dir).unwrap();
    assert_eq!(back.blocks(), shared().blocks.len());
    assert_eq!(back.window(), Some(TestPlan::default().window));
}
