//! `alc run`: one identification, headless: in-process, or against a plant process with
//! `--plant`; optionally recorded.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use alc::in_process::run_identification;
use alc_engine::link::CommandLink;
use alc_engine::record::{PolarForce, ResultClass, RunRecord, RunSpec};
use alc_engine::run::{TestPlan, apply_errors, run_on_plant};
use alc_plant::Plant;
use alc_sim::profile::resolve;

use super::model;
use super::{Exit, Fault};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Bearing: soft, stiff or a profile path (in-process runs).
    #[arg(long, default_value = "soft")]
    bearing: String,
    /// Rig profile (in-process runs).
    #[arg(long, default_value = "alctr-2017")]
    rig: String,
    /// The levitation's rejection of the test frequency instead of the rig profile's: notch or
    /// force-free (in-process runs; the thesis campaign's is force-free, staged by a procedure
    /// such as alc-strict or thesis-staged).
    #[arg(long)]
    rejection: Option<String>,
    /// Test frequency, in rad/s.
    #[arg(long)]
    freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    #[arg(long)]
    force_n: f64,
    /// Static preload, in newtons (default: the plant's design preload).
    #[arg(long)]
    static_n: Option<f64>,
    /// Excitation phase of cos(wt), in degrees.
    #[arg(long, default_value_t = 0.0)]
    phase_deg: f64,
    /// Error model: none or a profile (a name in profiles/errors or a path).
    #[arg(long, default_value = "none")]
    errors: String,
    /// Test procedure: a name in profiles/procedures (alc, alc-strict, thesis) or a path. The thesis's stop
    /// rule takes its figure, the accelerometer's RMS noise, from --errors (0 with none).
    #[arg(long, default_value = alc::procedure::DEFAULT)]
    procedure: String,
    /// Seed of the error realization (with --errors).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// Run against this plant process instead of an in-process simulated rig.
    #[arg(long)]
    plant: Option<String>,
    /// Record every block, command and acknowledgement into this directory (NetCDF-3).
    #[arg(long)]
    record: Option<PathBuf>,
    /// "Strong" also needs the identified force amplitude's 95 % interval at or below this
    /// half-width, in percent.
    #[arg(long, default_value_t = TestPlan::default().strong_max_amplitude_pct)]
    strong_max_amplitude_pct: f64,
    /// Size cap of the recording, in MB (10^6 bytes): past it the recorder pauses with a
    /// warning and the run goes on.
    #[arg(long, default_value_t = alc::recording::DEFAULT_MAX_MB)]
    record_max_mb: u64,
}

/// The run's spec, its test point checked against the plant's limits before anything moves
/// (the same check the sequence and the plant make).
fn spec_of(a: &RunArgs, bearing_name: &str, limits: &alc_plant::PlantLimits) -> Result<RunSpec> {
    let static_n = a.static_n.unwrap_or(limits.design_preload_n);
    if !a.phase_deg.is_finite() {
        bad_input!("--phase-deg '{}' is not a finite number", a.phase_deg);
    }
    limits
        .check_test_point(a.freq_rad_s, a.force_n, static_n)
        .context("the test point is refused")
        .map_err(Fault::BadInput)?;
    let error_seed = match (a.errors.as_str(), a.seed) {
        ("none", None) => None,
        ("none", Some(_)) => bad_input!("--seed needs --errors PATH"),
        (_, s) => Some(s.unwrap_or(0)),
    };
    Ok(RunSpec {
        bearing: bearing_name.to_string(),
        freq_rad_s: a.freq_rad_s,
        excitation_n: a.force_n,
        excitation_phase_deg: a.phase_deg,
        static_n,
        error_seed,
    })
}

/// Prints a run's record: as JSON, or as the lines an operator reads.
pub fn print_record(r: &RunRecord, json: bool) -> Result<()> {
    if json {
        outln!("{}", serde_json::to_string(r)?);
    } else {
        out!("{}", text_of(r));
    }
    Ok(())
}

/// The lines an operator reads. A quantity the run did not measure is left out or shown as
/// "none", never as NaN.
fn text_of(r: &RunRecord) -> String {
    let mut lines = vec![
        format!(
            "bearing {}, {} rad/s, excitation {} N at {} deg, static {} N",
            r.bearing,
            r.freq_rad_s,
            r.excitation.amplitude_n,
            r.excitation.phase_deg,
            r.excitation.static_n
        ),
        format!(
            "result: {}{}",
            r.result.as_str(),
            r.reason
                .as_ref()
                .map(|x| format!(" ({x})"))
                .unwrap_or_default()
        ),
        format!("attempts {}, iterations {}", r.attempts, r.iterations),
    ];
    match (r.identified_force, r.residual_accel_m_s2) {
        (Some(f), Some(a)) => measured_lines(r, f, a, &mut lines),
        (None, Some(a)) => {
            // A failure: measured, but no force identified.
            lines.push(format!("no force identified; residual accel {a:.3e} m/s^2"));
            if let Some(x) = r.relative_displacement {
                lines.push(format!("relative displacement {:.3e} m", x.amplitude_m));
            }
        }
        _ => lines.push("nothing was measured".to_string()),
    }
    if r.blocks_after_gaps > 0 {
        lines.push(format!(
            "transport: {} blocks followed lost blocks (gaps are flagged, never interpolated)",
            r.blocks_after_gaps
        ));
    }
    lines.push(format!(
        "plant time {:.2} s, wall time {:.3} s",
        r.simulated_s, r.wall_s
    ));
    lines.iter().map(|l| format!("{l}\n")).collect()
}

/// The lines of what a run measured: the force `f`, the residual `a` and what follows.
fn measured_lines(r: &RunRecord, f: PolarForce, a: f64, lines: &mut Vec<String>) {
    let u = &r.uncertainty;
    lines.push(format!(
        "residual accel {a:.3e} m/s^2 ({} of the force)",
        or_none(r.residual_force_fraction, |x| format!("{x:.2e}"))
    ));
    lines.push(format!(
        "identified force: {:.6} N {} at {:.6} deg {}",
        f.amplitude_n,
        plus_minus(u.amplitude_pct, "%"),
        f.phase_deg,
        plus_minus(u.phase_deg, "deg")
    ));
    if let (Some(t), Some(e)) = (r.true_force, r.error) {
        lines.push(format!(
            "true force:       {:.6} N at {:.6} deg",
            t.amplitude_n, t.phase_deg
        ));
        lines.push(format!(
            "error:            {:+.3e} % amplitude, {:+.3e} deg phase",
            e.amplitude_pct, e.phase_deg
        ));
    }
    if let Some(c) = r.coefficients {
        lines.push(format!(
            "coefficients: k {:.6e} N/m {}, c {:.6e} N s/m {} (relative displacement {} m)",
            c.stiffness_n_m,
            plus_minus(u.stiffness_pct, "%"),
            c.damping_n_s_m,
            plus_minus(u.damping_pct, "%"),
            or_none(r.relative_displacement, |x| format!(
                "{:.3e}",
                x.amplitude_m
            ))
        ));
    }
    lines.push(
        "(± are 95 % intervals: measured noise and residual, and the displacement sensor's gain \
         tolerance; not the accelerometer's calibration bias)"
            .to_string(),
    );
}

/// A value, or "none" where it was not measured.
fn or_none<T>(x: Option<T>, show: impl Fn(T) -> String) -> String {
    x.map_or_else(|| "none".to_string(), show)
}

/// A 95 % half-width as "± 1.20e-3 %", or "± none" where it could not be formed.
fn plus_minus(half_width: Option<f64>, unit: &str) -> String {
    format!("± {}", or_none(half_width, |x| format!("{x:.2e} {unit}")))
}

/// A recorder for a run, holding the profiles in effect.
fn recorder_for(
    dir: &Path,
    info: &alc_plant::PlantInfo,
    a: &RunArgs,
) -> Result<alc::recording::Recorder> {
    let mut wanted = Vec::new();
    if a.plant.is_none() {
        wanted.push(resolve("rig", &a.rig));
        wanted.push(resolve("bearings", &a.bearing));
    }
    if a.errors != "none" {
        wanted.push(resolve("errors", &a.errors));
    }
    let mut profiles = Vec::new();
    for p in wanted {
        let text = std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read '{}'", p.display()))?;
        profiles.push((p.display().to_string(), text));
    }
    // What replaced the rig profile's rejection, so that the recording says what ran.
    if let Some(r) = &a.rejection {
        profiles.push((
            "alc run --rejection".to_string(),
            format!("[control]\nrejection = \"{r}\"\n"),
        ));
    }
    let limits = alc::recording::RecordLimits::with_max_mb(a.record_max_mb);
    Ok(alc::recording::Recorder::create_with(
        dir, info, &profiles, limits,
    )?)
}

/// Closes a recording with the run's result. A paused recording, or one whose result cannot be
/// written (a full disk), is a warning, never a failure: the run's result is printed anyway.
fn finish_recording(mut rec: alc::recording::Recorder, record: &RunRecord) {
    let finished = rec.finish_run(record, alc::recording::wall_clock_s());
    if let Some(w) = rec.paused() {
        eprintln!("alc: warning: recording paused: {w}");
    }
    match finished {
        Ok(()) => eprintln!("recorded into '{}'", rec.dir().display()),
        Err(e) => eprintln!("alc: warning: the recording is incomplete: {e:#}"),
    }
}

/// The run on a fresh in-process simulated rig.
fn run_in_process(a: &RunArgs, plan: &TestPlan) -> Result<RunRecord> {
    let errors = (a.errors != "none").then_some(a.errors.as_str());
    let m = match a.rejection.as_deref() {
        None => model(&a.rig, &a.bearing, errors)?,
        Some(name) => {
            let rejection = match alc_sim::profile::Rejection::from_name(name) {
                Ok(r) => r,
                Err(reason) => bad_input!("--rejection: {reason}"),
            };
            let mut rig = alc_sim::profile::RigConfig::load(&super::profile_path("rig", &a.rig)?)?;
            rig.control.rejection = rejection;
            let errors = errors
                .map(|e| super::profile_path("errors", e))
                .transpose()?;
            alc_sim::model_of(
                rig,
                &super::profile_path("bearings", &a.bearing)?,
                errors.as_deref(),
            )?
        }
    };
    let limits = alc::in_process::new_rig(&m)?.describe().limits;
    let spec = spec_of(a, &m.bearing.name, &limits)?;
    match &a.record {
        None => Ok(run_identification(&m, &spec, plan)?),
        Some(dir) => {
            let info = alc::in_process::new_rig(&m)?.describe().clone();
            let rec = recorder_for(dir, &info, a)?;
            let (record, rec) = alc::recording::run_identification_recorded(&m, &spec, plan, rec)?;
            finish_recording(rec, &record);
            Ok(record)
        }
    }
}

/// The run on the plant process `name`.
fn run_on_plant_process(a: &RunArgs, name: &str, plan: &TestPlan) -> Result<RunRecord> {
    let t0 = Instant::now();
    let mut plant =
        alc_plant::ipc::IpcPlant::connect(name, alc_plant::ipc::ClientConfig::default())
            .with_context(|| format!("cannot connect to plant '{name}'"))?;
    if !plant.holds_lease() && !plant.take_lease() {
        return Err(Fault::Plant(anyhow::anyhow!(
            "plant '{name}': another console holds the control lease"
        ))
        .into());
    }
    let limits = plant.describe().limits;
    let spec = spec_of(a, &a.bearing, &limits)?;
    let failed = || format!("the run on plant '{name}' failed");
    let mut id = CommandLink::new();
    match &a.record {
        None => {
            apply_errors(&mut plant, &spec, &mut id)?;
            run_on_plant(&mut plant, &spec, plan, &mut id, t0).with_context(failed)
        }
        Some(dir) => {
            let info = plant.describe().clone();
            let mut rec = recorder_for(dir, &info, a)?;
            rec.record_window(plan.window);
            let mut rp = alc::recording::RecordingPlant::new(plant, rec);
            apply_errors(&mut rp, &spec, &mut id)?;
            let record = run_on_plant(&mut rp, &spec, plan, &mut id, t0).with_context(failed)?;
            finish_recording(rp.into_parts().1, &record);
            Ok(record)
        }
    }
}

/// The exit code of a finished run: its result's, or 5 when the plant refused a command or
/// was lost, stale or restarted during the run.
fn exit_of(r: &RunRecord) -> Exit {
    if r.plant_fault && r.result == ResultClass::Failure {
        Exit::Plant
    } else {
        Exit::of_result(r.result)
    }
}

/// Runs, prints the record, and returns the run's exit code (see `Exit`).
pub fn run(a: RunArgs) -> Result<Exit> {
    let bound = a.strong_max_amplitude_pct;
    if !(bound.is_finite() && bound > 0.0) {
        bad_input!("--strong-max-amplitude-pct '{bound}' must be a positive number");
    }
    if a.plant.is_some() && a.rejection.is_some() {
        bad_input!(
            "--rejection applies to in-process runs; a plant process runs its own levitation"
        );
    }
    let errors = match a.errors.as_str() {
        "none" => None,
        e => Some(super::profile_path("errors", e)?),
    };
    let plan = alc::procedure::ProcedureProfile::by_name(&a.procedure)
        .and_then(|p| p.test_plan_with(errors.as_deref(), bound))?;
    let record = match &a.plant {
        None => run_in_process(&a, &plan)?,
        // A plant process's state is unknown until its first block: one that has landed is
        // levitated, and excited only once the housing floats (`observe_before_start`).
        Some(name) => {
            let plan = TestPlan {
                observe_before_start: true,
                ..plan
            };
            run_on_plant_process(&a, name, &plan)?
        }
    };
    print_record(&record, a.json)?;
    Ok(exit_of(&record))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use alc_engine::run::refused_record;
    use alc_plant::LimitError;

    /// A run refused before anything moved: JSON has `null` where nothing was measured and no
    /// NaN; the text gives the reason and no numbers for what was not measured.
    #[test]
    fn a_refused_run_prints_null_and_no_nan() {
        let spec = RunSpec {
            bearing: "soft".into(),
            freq_rad_s: 650.0,
            excitation_n: 1000.0,
            excitation_phase_deg: 0.0,
            static_n: 175.0,
            error_seed: None,
        };
        let refusal = LimitError::ExcitationAboveShakerLimit {
            excitation_n: 1000.0,
            static_n: 175.0,
            limit_n: 1110.0,
        };
        let r = refused_record(&spec, &refusal, 0.0);
        let json = serde_json::to_string(&r).unwrap();
        assert!(!json.contains("NaN"), "{json}");
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        for key in [
            "identified_force",
            "residual_accel_m_s2",
            "residual_force_fraction",
            "relative_displacement",
            "coefficients",
            "error",
        ] {
            assert!(v[key].is_null(), "{key}: {}", v[key]);
        }
        for key in ["amplitude_pct", "phase_deg", "stiffness_pct", "damping_pct"] {
            assert!(v["uncertainty"][key].is_null(), "{key}");
        }
        let back: RunRecord = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
        let text = text_of(&r);
        assert!(
            text.contains("result: failure (the test point is outside"),
            "{text}"
        );
        assert!(text.contains("nothing was measured"), "{text}");
        assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
    }
}
