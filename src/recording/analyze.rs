//! Re-analysis: every stage's phasors, the identified force and the coefficients, recomputed
//! from the recorded blocks alone (issue 8, `alc analyze`).
//!
//! Stages are found from the recorded events: each accepted cancellation command starts a stage
//! at the sample its acknowledgement gives, and the stage lasts until the next accepted command
//! that changes the response (cancellation, excitation, frequency, levitation, all-stop, reset,
//! errors) or the end of the recording. The frequency is the last accepted `SetFrequency` before
//! the stage. Windows of whole periods (`SyncWindow`) are laid end to end from the stage's first
//! sample, as the sequence lays them, and the stage's measurement is the last whole window before
//! the stage ends. The sequence sends its next command in the block where a window settles, and
//! a window is longer than a block, so with the window of the run this is exactly the window the
//! sequence measured, and the phasors agree to rounding. With another window, it is the last
//! whole window of that length in the stage.
//!
//! A run starts at each accepted `SetFrequency`; a recording of a console session holds one
//! run per identification. A recording with no stage to measure is an error.
//!
//! The identified force is minus the cancellation phasor of the last stage, and the coefficients
//! follow from `F/X = k + jωc` with X the mean relative displacement (thesis §4.5).

use std::path::Path;

use alc_plant::{BLOCK_LEN, CANCELLATION, CommandKind, EXCITATION, SampleBlock};

use super::reader::EventKind;
use super::{RecordError, Recording};
use alc_engine::measure::{Phasor, SyncBank, SyncWindow};
use alc_engine::record::{Coefficients, RunRecord};

/// One stage, re-measured.
#[derive(Debug, Clone, PartialEq)]
pub struct StageAnalysis {
    /// Label: `uncontrolled`, then `stage 1`, … (or the run record's stage names).
    pub label: String,
    /// Test frequency, in rad/s.
    pub freq_rad_s: f64,
    /// The commanded cancellation: amplitude in newtons and phase in degrees.
    pub commanded_cancellation: (f64, f64),
    /// First sample of the stage (where its command took effect).
    pub start_sample: u64,
    /// The sample after the stage's last.
    pub end_sample: u64,
    /// First sample of the window fitted.
    pub window_first_sample: u64,
    /// Samples in the window.
    pub window_samples: u64,
    /// Accelerometer phasors, in m/s².
    pub accel: Vec<Phasor>,
    /// Cancellation force phasor as its channel reports it, in newtons.
    pub cancellation: Phasor,
    /// Excitation force phasor, in newtons.
    pub excitation: Phasor,
    /// Mean relative displacement phasor, in metres.
    pub rel_disp: Phasor,
}

/// One run of the recording, re-measured: the stages from one `SetFrequency` to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct RunAnalysis {
    /// The sample at which the run's `SetFrequency` took effect.
    pub start_sample: u64,
    pub stages: Vec<StageAnalysis>,
    /// Minus the last stage's cancellation phasor, in newtons.
    pub identified_force: Phasor,
    /// From the last stage.
    pub coefficients: Coefficients,
}

/// The re-analysis of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    pub window: SyncWindow,
    /// Every run with at least one stage, in order.
    pub runs: Vec<RunAnalysis>,
    /// The recorded result, when the recording has one.
    pub recorded: Option<RunRecord>,
}

fn is_change(kind: &CommandKind) -> bool {
    !matches!(kind, CommandKind::Heartbeat)
}

/// Re-analyses the recording in `dir` with `window`.
pub fn analyze(dir: &Path, window: SyncWindow) -> Result<Analysis, RecordError> {
    let rec = Recording::open(dir)?;
    analyze_recording(&rec, window)
}

/// Re-analyses an open recording with `window`. A recording in which no stage can be measured
/// is an error ([`RecordError::NoStage`]).
///
/// A run starts at each accepted `SetFrequency` (the sequence sends one as it starts a run), so
/// a console session's back-to-back identifications are reported run by run.
pub fn analyze_recording(rec: &Recording, window: SyncWindow) -> Result<Analysis, RecordError> {
    let rate = rec.plant().sample_rate_hz;
    // Accepted commands with their effective samples, in order.
    let mut accepted: Vec<(CommandKind, u64)> = Vec::new();
    let events = rec.events();
    for (k, e) in events.iter().enumerate() {
        let EventKind::Command(Some(kind)) = &e.kind else {
            continue;
        };
        if !is_change(kind) {
            continue;
        }
        let ack = events[k + 1..]
            .iter()
            .find(|a| matches!(a.kind, EventKind::Ack { .. }) && a.command_id == e.command_id);
        if let Some(a) = ack
            && matches!(a.kind, EventKind::Ack { accepted: true, .. })
            && let Some(s) = a.sample_index
        {
            accepted.push((*kind, s));
        }
    }
    let end_of_recording = rec.end_sample();
    let recorded = rec.run_record();
    let runs_in_file = accepted
        .iter()
        .filter(|(c, _)| matches!(c, CommandKind::SetFrequency { .. }))
        .count();
    let mut runs: Vec<RunAnalysis> = Vec::new();
    let mut stages: Vec<StageAnalysis> = Vec::new();
    let mut run_start = 0;
    let mut freq = f64::NAN;
    let close = |stages: &mut Vec<StageAnalysis>, runs: &mut Vec<RunAnalysis>, start: u64| {
        if let Some(last) = stages.last() {
            let identified_force = -last.cancellation;
            let kc = identified_force / last.rel_disp;
            runs.push(RunAnalysis {
                start_sample: start,
                identified_force,
                coefficients: Coefficients {
                    stiffness_n_m: kc.re,
                    damping_n_s_m: kc.im / last.freq_rad_s,
                },
                stages: std::mem::take(stages),
            });
        }
    };
    // A change of the excitation with no change of the cancellation at the same sample: a staged
    // procedure's step from its probe to the uncontrolled stage's fraction (issue 16 item 5).
    let excitation_alone = |at: u64| {
        let here =
            |want: fn(&CommandKind) -> bool| accepted.iter().any(|(c, s)| *s == at && want(c));
        here(|c| matches!(c, CommandKind::Excitation { .. }))
            && !here(|c| matches!(c, CommandKind::Cancellation { .. }))
    };
    let mut in_force = (0.0, 0.0);
    for (k, (kind, start)) in accepted.iter().enumerate() {
        if let CommandKind::SetFrequency { freq_rad_s } = kind {
            close(&mut stages, &mut runs, run_start);
            run_start = *start;
            freq = *freq_rad_s;
            in_force = (0.0, 0.0);
        }
        // A stage starts at each cancellation, and at an excitation changed alone (with the
        // cancellation in force).
        let (amplitude_n, phase_deg) = match *kind {
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => (amplitude_n, phase_deg),
            CommandKind::Excitation { .. } if excitation_alone(*start) => in_force,
            _ => continue,
        };
        in_force = (amplitude_n, phase_deg);
        let end = accepted[k + 1..]
            .iter()
            .find(|(c, s)| is_change(c) && *s > *start)
            .map_or(end_of_recording, |(_, s)| *s)
            .min(end_of_recording);
        if end < end_of_recording && excitation_alone(end) {
            // What ends at an excitation changed alone was the staged procedure's probe, the
            // settle before the uncontrolled stage, not a stage.
            continue;
        }
        let n = window
            .length(freq, rate)
            .map_err(|e| RecordError::Analyze(e.to_string()))?
            .samples;
        let whole = end.saturating_sub(*start) / n;
        if whole == 0 {
            // Too short to hold a window (e.g. cut off by the end of the recording).
            continue;
        }
        let first = start + (whole - 1) * n;
        // The run record names the stages of a recording of one run.
        let named = recorded
            .as_ref()
            .filter(|_| runs_in_file == 1)
            .and_then(|r| r.stages.get(stages.len()));
        let label = match (stages.len(), named) {
            (_, Some(s)) => serde_json::to_value(s.stage)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
            (0, _) => "uncontrolled".into(),
            (i, _) => format!("stage {i}"),
        };
        let mut m = fit_window(rec, freq, first, n)?;
        m.label = label;
        m.commanded_cancellation = (amplitude_n, phase_deg);
        m.start_sample = *start;
        m.end_sample = end;
        stages.push(m);
    }
    close(&mut stages, &mut runs, run_start);
    if runs.is_empty() {
        return Err(RecordError::NoStage {
            path: rec.dir().to_path_buf(),
        });
    }
    Ok(Analysis {
        window,
        runs,
        recorded,
    })
}

/// Fits the window of `n` samples from absolute sample `first`, reading only its blocks.
fn fit_window(
    rec: &Recording,
    freq: f64,
    first: u64,
    n: u64,
) -> Result<StageAnalysis, RecordError> {
    let err = |m: String| RecordError::Analyze(m);
    let gap = || {
        err(format!(
            "the recording has a gap in the window from sample '{first}'"
        ))
    };
    let k0 = rec
        .block_of_sample(first)
        .ok_or_else(|| err(format!("sample '{first}' is not in the recording")))?;
    let accels = rec.plant().accelerometers;
    // Accelerometers, cancellation, excitation, mean relative displacement.
    let mut chans: Vec<Vec<f64>> = vec![Vec::with_capacity(n as usize); accels + 3];
    let mut blocks = vec![SampleBlock::empty(); 16];
    let (mut wall, mut buf) = (Vec::new(), Vec::new());
    let mut k = k0;
    let mut next = first;
    while next < first + n {
        let got = rec.read_blocks(k, &mut blocks, &mut wall, &mut buf)?;
        if got == 0 {
            return Err(gap());
        }
        for b in &blocks[..got] {
            let b0 = b.header.first_sample;
            if next < b0 || next >= b0 + BLOCK_LEN as u64 {
                return Err(gap());
            }
            let from = (next - b0) as usize;
            let to = ((first + n - b0) as usize).min(BLOCK_LEN);
            for i in from..to {
                for (a, c) in chans.iter_mut().take(accels).enumerate() {
                    c.push(b.accel_m_s2[a][i]);
                }
                chans[accels].push(b.shaker_force_n[CANCELLATION][i]);
                chans[accels + 1].push(b.shaker_force_n[EXCITATION][i]);
                // The mean of the two sensors, formed as the sequence forms it.
                chans[accels + 2].push(0.5 * (b.rel_disp_m[0][i] + b.rel_disp_m[1][i]));
            }
            next = b0 + to as u64;
            if next >= first + n {
                break;
            }
        }
        k += got;
    }
    let slices: Vec<&[f64]> = chans.iter().map(Vec::as_slice).collect();
    let mut bank = SyncBank::try_new(freq, rec.plant().sample_rate_hz, slices.len())
        .map_err(|e| err(e.to_string()))?;
    bank.feed_block(first, &slices)
        .map_err(|e| err(e.to_string()))?;
    let fits = bank.fit_all().map_err(|e| err(e.to_string()))?;
    Ok(StageAnalysis {
        label: String::new(),
        freq_rad_s: freq,
        commanded_cancellation: (f64::NAN, f64::NAN),
        start_sample: 0,
        end_sample: 0,
        window_first_sample: first,
        window_samples: n,
        accel: fits[..accels].iter().map(|f| f.phasor).collect(),
        cancellation: fits[accels].phasor,
        excitation: fits[accels + 1].phasor,
        rel_disp: fits[accels + 2].phasor,
    })
}

fn polar(p: Phasor) -> String {
    format!("{:.6e} ∠ {:8.3}°", p.norm(), p.arg().to_degrees())
}

impl Analysis {
    /// A plain-text report: per run, one line per stage, the identified force and the
    /// coefficients; the recorded values beside them when the recording has a result.
    pub fn report(&self) -> String {
        let mut out = format!(
            "window: at least {} periods and {} s\n",
            self.window.min_periods, self.window.min_seconds
        );
        let one_run = self.runs.len() == 1;
        for (r, run) in self.runs.iter().enumerate() {
            let freq = run.stages.first().map_or(f64::NAN, |s| s.freq_rad_s);
            out += &format!(
                "run {}: {freq} rad/s from sample {}\n",
                r + 1,
                run.start_sample
            );
            for (k, s) in run.stages.iter().enumerate() {
                let a = s.accel.first().copied().unwrap_or_default();
                out += &format!(
                    "stage {k:2} {:<13} samples {}..{} (window {} from {})  accel_0 {} m/s²  cancellation {} N\n",
                    s.label,
                    s.start_sample,
                    s.end_sample,
                    s.window_samples,
                    s.window_first_sample,
                    polar(a),
                    polar(s.cancellation),
                );
                if let Some(r) = self
                    .recorded
                    .as_ref()
                    .filter(|_| one_run)
                    .and_then(|r| r.stages.get(k))
                {
                    let x = Phasor::new(r.x[0], r.x[1]);
                    out += &format!("         recorded      accel_0 {} m/s²\n", polar(x));
                }
            }
            // A recording cut before the run's last stage (a killed run, a full disk, a
            // truncated file) holds no identified force: its last stage is an intermediate one.
            let recorded_stages = self
                .recorded
                .as_ref()
                .filter(|_| one_run)
                .map(|r| r.stages.len());
            match recorded_stages {
                Some(n) if run.stages.len() < n => {
                    out += &format!(
                        "the recording ends at stage {} of the run's {n}: no identified force\n",
                        run.stages.len()
                    );
                }
                _ => {
                    out += &format!(
                        "identified force {} N\nstiffness_n_m {:.6e}  damping_n_s_m {:.6e}\n",
                        polar(run.identified_force),
                        run.coefficients.stiffness_n_m,
                        run.coefficients.damping_n_s_m
                    );
                }
            }
        }
        // A recorded run that measured nothing has no identified force or coefficients.
        if let Some((f, c)) = self
            .recorded
            .as_ref()
            .and_then(|r| r.identified_force.zip(r.coefficients))
        {
            out += &format!(
                "recorded: identified force {:.6e} ∠ {:8.3}° N, stiffness_n_m {:.6e}, damping_n_s_m {:.6e}\n",
                f.amplitude_n, f.phase_deg, c.stiffness_n_m, c.damping_n_s_m
            );
        }
        out
    }
}
