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
//! The identified force is minus the cancellation phasor of the last stage, and the coefficients
//! follow from `F/X = k + jωc` with X the mean relative displacement (thesis §4.5).

use std::path::Path;

use alc_plant::CommandKind;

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

/// The re-analysis of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    pub window: SyncWindow,
    pub stages: Vec<StageAnalysis>,
    /// Minus the last stage's cancellation phasor, in newtons (NaN without stages).
    pub identified_force: Phasor,
    /// From the last stage.
    pub coefficients: Coefficients,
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

/// Re-analyses an open recording with `window`.
pub fn analyze_recording(rec: &Recording, window: SyncWindow) -> Result<Analysis, RecordError> {
    let rate = rec.plant().sample_rate_hz;
    // Accepted commands with their effective samples, in order.
    let mut accepted: Vec<(CommandKind, u64)> = Vec::new();
    let events = rec.events();
    for (k, e) in events.iter().enumerate() {
        let EventKind::Command(Some(kind)) = &e.kind else {
            continue;
        };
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
    let end_of_recording = rec
        .channel("sample_index")
        .and_then(|s| s.last())
        .map_or(0, |&s| s as u64 + 1);
    let recorded = rec.run_record();
    let mut stages = Vec::new();
    let mut freq = f64::NAN;
    for (k, (kind, start)) in accepted.iter().enumerate() {
        if let CommandKind::SetFrequency { freq_rad_s } = kind {
            freq = *freq_rad_s;
        }
        let CommandKind::Cancellation {
            amplitude_n,
            phase_deg,
        } = *kind
        else {
            continue;
        };
        let end = accepted[k + 1..]
            .iter()
            .find(|(c, s)| is_change(c) && *s > *start)
            .map_or(end_of_recording, |(_, s)| *s)
            .min(end_of_recording);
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
        let label = match (stages.len(), &recorded) {
            (i, Some(r)) if i < r.stages.len() => serde_json::to_value(r.stages[i].stage)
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
    let nan = Phasor::new(f64::NAN, f64::NAN);
    let last = stages.last();
    let identified_force = last.map_or(nan, |s| -s.cancellation);
    let kc = last.map_or(nan, |s| identified_force / s.rel_disp);
    let w = last.map_or(f64::NAN, |s| s.freq_rad_s);
    Ok(Analysis {
        window,
        stages,
        identified_force,
        coefficients: Coefficients {
            stiffness_n_m: kc.re,
            damping_n_s_m: kc.im / w,
        },
        recorded,
    })
}

/// Fits the window of `n` samples from absolute sample `first`.
fn fit_window(
    rec: &Recording,
    freq: f64,
    first: u64,
    n: u64,
) -> Result<StageAnalysis, RecordError> {
    let err = |m: String| RecordError::Analyze(m);
    let r0 = rec
        .record_of_sample(first)
        .ok_or_else(|| err(format!("sample '{first}' is not in the recording")))?;
    let r1 = r0 + n as usize;
    let idx = rec.channel("sample_index").unwrap_or(&[]);
    if idx.get(r1 - 1).copied() != Some((first + n - 1) as f64) {
        return Err(err(format!(
            "the recording has a gap in the window from sample '{first}'"
        )));
    }
    let accels = rec.plant().accelerometers;
    let col = |name: &str| -> Result<&[f64], RecordError> {
        rec.channel(name)
            .map(|c| &c[r0..r1])
            .ok_or_else(|| err(format!("the channel '{name}' is missing")))
    };
    let mut chans: Vec<&[f64]> = Vec::new();
    for a in 0..accels {
        chans.push(col(&format!("accel_{a}_m_s2"))?);
    }
    chans.push(col("cancellation_force_n")?);
    chans.push(col("excitation_force_n")?);
    // The mean of the two sensors, formed as the sequence forms it.
    let x1 = col("rel_disp_1_m")?;
    let x2 = col("rel_disp_2_m")?;
    let rel: Vec<f64> = x1.iter().zip(x2).map(|(a, b)| 0.5 * (a + b)).collect();
    chans.push(&rel);
    let mut bank = SyncBank::try_new(freq, rec.plant().sample_rate_hz, chans.len())
        .map_err(|e| err(e.to_string()))?;
    bank.feed_block(first, &chans)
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
    /// A plain-text report: one line per stage, the identified force and the coefficients, and
    /// the recorded values beside them when the recording has a result.
    pub fn report(&self) -> String {
        let mut out = format!(
            "window: at least {} periods and {} s\n",
            self.window.min_periods, self.window.min_seconds
        );
        for (k, s) in self.stages.iter().enumerate() {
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
            if let Some(r) = self.recorded.as_ref().and_then(|r| r.stages.get(k)) {
                let x = Phasor::new(r.x[0], r.x[1]);
                out += &format!("         recorded      accel_0 {} m/s²\n", polar(x));
            }
        }
        out += &format!(
            "identified force {} N\nstiffness_n_m {:.6e}  damping_n_s_m {:.6e}\n",
            polar(self.identified_force),
            self.coefficients.stiffness_n_m,
            self.coefficients.damping_n_s_m
        );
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
