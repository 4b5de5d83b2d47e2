//! One identification, driven headless: the thin adapter between a `Plant` and the pure
//! [`Sequence`] (issue 3, `alc run`). The same loop drives the in-process simulation, a plant
//! process over shared memory and the hardware bridge.
//!
//! This adapter reads the wall clock only to report `wall_s`; the engine does not.

use std::time::{Duration, Instant};

use alc_plant::{CommandKind, LimitError, Plant, PlantError, SampleBlock};

use crate::adaptive::{
    AdaptiveConfig, Identification, InfluenceUpdate, OutcomeClass, StageKind, StopRule,
};
use crate::link::CommandLink;
use crate::measure::{Phasor, SyncWindow};
use crate::record::{
    Coefficients, Excitation, ForceError, PolarDisplacement, PolarForce, ResultClass, RunRecord,
    RunSpec, StageName, StageRecord, Uncertainty, wrap_deg,
};
use crate::sequence::{
    AbortCause, Action, Mode, Sequence, SequenceConfig, SequenceError, SequenceReport,
    SettleConfig, Staging, TestPoint,
};
use crate::uncertainty::{self, CalibrationBounds};

/// Why a run could not be carried out (a failed identification is a result, not an error).
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error(transparent)]
    Plant(#[from] PlantError),
    #[error("the test cannot be set up")]
    Sequence(#[from] SequenceError),
    #[error("the plant refused the error realization: {reason}")]
    ErrorsRefused { reason: String },
    #[error("the sequence finished without a report")]
    NoReport,
    #[error("the run did not finish within {0:.0} s of plant time")]
    TooLong(f64),
}

/// How the final acceleration and the identified force's interval give the result class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClassRule {
    /// The thesis's classes (§5.2.2, "Simulation Convergence", under Table 6's heading): strong
    /// below 1 m/s² of final acceleration, weak from 1 to 5 m/s², failure above 5 m/s² or
    /// diverged (an aborted run: failure to identify, the shaker limit).
    Thesis,
    /// The thesis's classes, and "strong" also needs the identified force amplitude's 95 %
    /// half-width at or below the plan's `strong_max_amplitude_pct` (issue 12); above it, or
    /// with no interval, the run is weak.
    ThesisAndInterval,
}

/// A test procedure: how T̂ evolves, when an attempt stops, how many iterations and attempts,
/// and how a run is classed (profiles in `profiles/procedures/`, parsed by the root crate's
/// `procedure` module; issue 16).
#[derive(Debug, Clone, PartialEq)]
pub struct Procedure {
    /// The procedure's name (`alc`, `thesis`), for reports.
    pub name: String,
    /// Fixed T̂ (eq. 4.30 as the thesis ran it) or the secant update.
    pub influence_update: InfluenceUpdate,
    /// How T̂ is identified: two test forces per shaker (eq. 4.24–4.27) or one.
    pub identification: Identification,
    /// When an attempt has converged.
    pub stop: StopRule,
    /// The most adaptation iterations per identification attempt.
    pub max_iterations: u32,
    /// The most identification attempts.
    pub max_attempts: u32,
    /// How a finished run is classed.
    pub classes: ClassRule,
    /// The staged excitation that keeps a free housing within its travel (`None`: every stage
    /// at the full excitation; see [`Staging`]).
    pub staging: Option<Staging>,
}

impl Procedure {
    /// The ALC procedure, every default of the engine: the secant update of T̂, a stop at 3
    /// noise floors of the fitted phasor, 7 iterations, 2 attempts, the thesis's classes and
    /// the interval bound for strong (`profiles/procedures/alc.toml` says the same).
    pub fn alc() -> Self {
        Procedure {
            name: "alc".into(),
            influence_update: InfluenceUpdate::Secant,
            identification: Identification::Real,
            stop: StopRule::NoiseFloor { factor: 3.0 },
            max_iterations: 7,
            max_attempts: 2,
            classes: ClassRule::ThesisAndInterval,
            staging: None,
        }
    }
}

impl Default for Procedure {
    fn default() -> Self {
        Self::alc()
    }
}

/// The engine's settings for a test (what a test plan profile holds).
#[derive(Debug, Clone, PartialEq)]
pub struct TestPlan {
    pub window: SyncWindow,
    pub settle: SettleConfig,
    /// Relaxation α of the control law.
    pub alpha: f64,
    /// The test procedure (T̂ update, stop rule, iterations, attempts, classes).
    pub procedure: Procedure,
    /// Accelerometers used (the first n of the plant's).
    pub accelerometers: usize,
    /// Plant time after which a run is abandoned, in seconds.
    pub max_plant_s: f64,
    /// How long to wait for a block, in milliseconds.
    pub block_timeout_ms: u64,
    /// Read one block before `Start`, so that the sequence knows whether the plant levitates
    /// and, on a landed plant, levitates first and excites only once the housing floats. For a
    /// plant that runs on its own (a plant process, hardware: `alc run --plant` turns it on); a
    /// fresh in-process rig computes its blocks on demand and starts levitating, so it leaves
    /// this off and keeps its timing (and the golden campaign its rows).
    pub observe_before_start: bool,
    /// "Strong" also needs the identified force amplitude's 95 % half-width at or below this,
    /// in percent (issue 12; campaign profile key `strong_max_amplitude_pct`, `alc run
    /// --strong-max-amplitude-pct`).
    pub strong_max_amplitude_pct: f64,
    /// Calibration tolerances added to the uncertainty as bias terms (none by default: the
    /// interval covers the measured noise and residual; see `uncertainty`).
    pub calibration: CalibrationBounds,
}

impl Default for TestPlan {
    fn default() -> Self {
        TestPlan {
            window: SyncWindow::default(),
            settle: SettleConfig::default(),
            alpha: 1.0,
            procedure: Procedure::alc(),
            accelerometers: 1,
            max_plant_s: 600.0,
            block_timeout_ms: 1000,
            observe_before_start: false,
            strong_max_amplitude_pct: 1.0,
            calibration: CalibrationBounds::default(),
        }
    }
}

impl TestPlan {
    /// The sequence configuration for a test point on a plant with these limits.
    pub fn sequence_config(
        &self,
        point: TestPoint,
        housing_mass_kg: f64,
        shaker_limit_n: f64,
        mode: Mode,
    ) -> SequenceConfig {
        let mut adaptive = AdaptiveConfig::new(self.accelerometers, 1, housing_mass_kg);
        adaptive.alpha = self.alpha;
        adaptive.max_iterations = self.procedure.max_iterations;
        adaptive.max_attempts = self.procedure.max_attempts;
        adaptive.influence_update = self.procedure.influence_update;
        adaptive.identification = self.procedure.identification;
        adaptive.stop = self.procedure.stop;
        adaptive.shaker_limit_n = shaker_limit_n;
        SequenceConfig {
            point,
            window: self.window,
            settle: self.settle,
            adaptive,
            mode,
            staging: self.procedure.staging,
        }
    }
}

/// Runs a sequence in auto mode to its end on any plant and returns its report.
pub fn drive(
    plant: &mut dyn Plant,
    seq: &mut Sequence,
    plan: &TestPlan,
    link: &mut CommandLink,
) -> Result<SequenceReport, EngineError> {
    drive_counting(plant, seq, plan, link, &mut DriveStats::default())
}

/// What a drive saw of the transport.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveStats {
    /// Blocks received.
    pub blocks: u64,
    /// Blocks that followed lost ones (flagged `GAP_BEFORE`; never interpolated).
    pub blocks_after_gaps: u64,
    /// The plant was lost, went stale or restarted during the run, which ended as a failure
    /// saying so ([`AbortCause::Plant`]); nothing more was sent to it.
    pub plant_gone: bool,
}

/// A plant that is gone ends the run as a failure naming it, and is sent nothing more; any
/// other plant error is the caller's.
fn end_if_gone(
    seq: &mut Sequence,
    stats: &mut DriveStats,
    e: PlantError,
) -> Result<(), EngineError> {
    if !plant_gone(&e) {
        return Err(e.into());
    }
    stats.plant_gone = true;
    seq.abort(AbortCause::Plant(e.to_string()));
    Ok(())
}

/// Whether a plant error means the plant is gone for this run: lost or restarted (a new
/// instance), or stale (no block within the timeout).
fn plant_gone(e: &PlantError) -> bool {
    matches!(e, PlantError::Lost(_) | PlantError::Timeout(_))
}

/// As [`drive`], counting blocks and transport gaps into `stats`.
pub fn drive_counting(
    plant: &mut dyn Plant,
    seq: &mut Sequence,
    plan: &TestPlan,
    link: &mut CommandLink,
    stats: &mut DriveStats,
) -> Result<SequenceReport, EngineError> {
    let timeout = Duration::from_millis(plan.block_timeout_ms);
    let rate = plant.describe().sample_rate_hz;
    let mut block = SampleBlock::empty();
    if plan.observe_before_start {
        plant.next_block(&mut block, timeout)?;
        block.validate()?;
        stats.blocks += 1;
        if block.header.flags.has(alc_plant::StatusFlags::GAP_BEFORE) {
            stats.blocks_after_gaps += 1;
        }
        // An idle sequence only notes the plant's state; it sends nothing.
        let cmds = seq.block(&block);
        link.send_for(plant, seq, cmds, |_, _| {})?;
    }
    let cmds = seq.action(Action::Start);
    link.send_for(plant, seq, cmds, |_, _| {})?;
    let mut start: Option<u64> = None;
    while !seq.finished() {
        if let Err(e) = plant.next_block(&mut block, timeout) {
            end_if_gone(seq, stats, e)?;
            break;
        }
        block.validate()?;
        stats.blocks += 1;
        if block.header.flags.has(alc_plant::StatusFlags::GAP_BEFORE) {
            stats.blocks_after_gaps += 1;
        }
        let first = *start.get_or_insert(block.header.first_sample);
        let cmds = seq.block(&block);
        if let Err(e) = link.send_for(plant, seq, cmds, |_, _| {}) {
            end_if_gone(seq, stats, e)?;
            break;
        }
        let elapsed_s = (block.header.first_sample - first) as f64 / rate;
        if !seq.finished() && elapsed_s > plan.max_plant_s {
            // Best effort: the run is abandoned either way, and the caller reports why.
            let _ = link.send(plant, CommandKind::AllStop);
            return Err(EngineError::TooLong(plan.max_plant_s));
        }
    }
    seq.report().cloned().ok_or(EngineError::NoReport)
}

fn polar(p: Phasor) -> PolarForce {
    PolarForce {
        amplitude_n: p.norm(),
        phase_deg: p.arg().to_degrees(),
    }
}

/// Builds the run record from a sequence report. A run that measured nothing has `None` for
/// every measured quantity; a "strong" run whose amplitude interval exceeds the plan's bound
/// is "weak" (see [`grade`]).
#[allow(clippy::too_many_arguments)]
pub fn record(
    bearing: &str,
    report: &SequenceReport,
    seq: &Sequence,
    housing_mass_kg: f64,
    sample_rate_hz: f64,
    wall_s: f64,
    error_seed: Option<u64>,
    plan: &TestPlan,
) -> RunRecord {
    let p = report.point;
    let last = report.last.as_ref();
    let identified = last.map(|m| -m.cancellation);
    let truth = last.map(|m| m.truth_force).filter(|t| t.re.is_finite());
    let residual = last.map(|m| m.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt());
    let rel = last.map(|m| m.rel_disp);
    let error = identified.zip(truth).map(|(f, t)| ForceError {
        amplitude_pct: (f.norm() - t.norm()) / t.norm() * 100.0,
        phase_deg: wrap_deg((f.arg() - t.arg()).to_degrees()),
    });
    let coefficients = identified.zip(rel).map(|(f, x)| {
        let kc = f / x;
        Coefficients {
            stiffness_n_m: kc.re,
            damping_n_s_m: kc.im / p.freq_rad_s,
        }
    });
    let residual_mass_kg =
        uncertainty::residual_mass_kg(housing_mass_kg, seq.controller().history());
    let uncertainty = last
        .map(|m| uncertainty::of_measurement(m, residual_mass_kg, &plan.calibration))
        .unwrap_or_default();
    // The controller's history is at the full excitation (a staged stage's measurement divided
    // by its fraction); the record gives what was applied and measured, at the stage's fraction.
    // Each measured stage is one entry of both, in order.
    let fractions = seq
        .stages()
        .iter()
        .map(|(_, m)| m.excitation_fraction)
        .chain(std::iter::repeat(1.0));
    let stages = seq
        .controller()
        .history()
        .iter()
        .zip(fractions)
        .map(|(s, f)| StageRecord {
            stage: match (s.kind, s.step) {
                (StageKind::Identify, 0) => StageName::Uncontrolled,
                (StageKind::Identify, _) => StageName::Identify,
                (StageKind::Adapt, _) => StageName::Adapt,
            },
            u: [
                s.u.get(0).copied().unwrap_or(0.0) * f,
                s.u.get(1).copied().unwrap_or(0.0) * f,
            ],
            x: [
                s.x.get(0).copied().unwrap_or(0.0) * f,
                s.x.get(1).copied().unwrap_or(0.0) * f,
            ],
            excitation_fraction: f,
        })
        .collect();
    let outcome = report.outcome.as_ref();
    let (result, reason) = classify(
        plan.procedure.classes,
        report.class,
        report.reason.clone(),
        &uncertainty,
        plan.strong_max_amplitude_pct,
    );
    // A failure identified nothing: the cancellation force last applied is not the bearing's
    // force (the run stopped before it converged, or it exceeded the shaker), so no force, error,
    // coefficients or intervals are claimed. What was measured (the residual, the relative
    // displacement, the stages) stays.
    let failed = result == ResultClass::Failure;
    let identified = identified.filter(|_| !failed);
    let error = error.filter(|_| !failed);
    let coefficients = coefficients.filter(|_| !failed);
    let uncertainty = if failed {
        Uncertainty::default()
    } else {
        uncertainty
    };
    RunRecord {
        bearing: bearing.to_string(),
        freq_rad_s: p.freq_rad_s,
        excitation: Excitation {
            amplitude_n: p.excitation_n,
            phase_deg: p.excitation_phase_deg,
            static_n: p.static_n,
        },
        result,
        reason,
        attempts: outcome.map_or(0, |o| o.attempts),
        iterations: outcome.map_or(0, |o| o.iterations),
        identified_force: identified.map(polar),
        true_force: truth.map(polar),
        error,
        residual_accel_m_s2: residual,
        residual_force_fraction: residual
            .zip(identified)
            .map(|(a, f)| housing_mass_kg * a / f.norm()),
        relative_displacement: rel.map(|x| PolarDisplacement {
            amplitude_m: x.norm(),
            phase_deg: x.arg().to_degrees(),
        }),
        coefficients,
        uncertainty,
        // Plant time from the run's start (its first block), not from the plant's sample 0.
        simulated_s: report.duration_s(sample_rate_hz),
        wall_s,
        error_seed,
        blocks_after_gaps: 0,
        plant_fault: report.plant_fault,
        stages,
    }
}

/// The result class of a finished sequence given its uncertainty: "strong" also needs the
/// force amplitude's 95 % half-width at or below `strong_max_amplitude_pct` (issue 12); above
/// it, or with no interval at all, the run is "weak" and the reason says why.
pub fn grade(
    class: OutcomeClass,
    reason: Option<String>,
    uncertainty: &Uncertainty,
    strong_max_amplitude_pct: f64,
) -> (ResultClass, Option<String>) {
    match class {
        OutcomeClass::Strong => match uncertainty.amplitude_pct {
            Some(u) if u <= strong_max_amplitude_pct => (ResultClass::Strong, reason),
            u => {
                let why = match u {
                    Some(u) => format!(
                        "the force amplitude's 95 % interval '±{u:.3} %' is above the bound for \
                         strong '{strong_max_amplitude_pct} %'"
                    ),
                    None => "the force amplitude's 95 % interval is unknown".to_string(),
                };
                let reason = match reason {
                    Some(r) => format!("{r}; {why}"),
                    None => why,
                };
                (ResultClass::Weak, Some(reason))
            }
        },
        other => grade_by_acceleration(other, reason),
    }
}

/// The result class of a finished sequence by the procedure's rule: [`grade`] for
/// [`ClassRule::ThesisAndInterval`], [`grade_by_acceleration`] for [`ClassRule::Thesis`].
pub fn classify(
    rule: ClassRule,
    class: OutcomeClass,
    reason: Option<String>,
    uncertainty: &Uncertainty,
    strong_max_amplitude_pct: f64,
) -> (ResultClass, Option<String>) {
    match rule {
        ClassRule::ThesisAndInterval => grade(class, reason, uncertainty, strong_max_amplitude_pct),
        ClassRule::Thesis => grade_by_acceleration(class, reason),
    }
}

/// The result class of a finished sequence by the thesis's rule alone ([`ClassRule::Thesis`]):
/// the final acceleration's class, whatever the force's interval.
pub fn grade_by_acceleration(
    class: OutcomeClass,
    reason: Option<String>,
) -> (ResultClass, Option<String>) {
    let result = match class {
        OutcomeClass::Strong => ResultClass::Strong,
        OutcomeClass::Weak => ResultClass::Weak,
        OutcomeClass::Failure => ResultClass::Failure,
    };
    (result, reason)
}

/// The record of a run whose test point the plant's limits refuse: a failure with the reason,
/// nothing measured.
pub fn refused_record(spec: &RunSpec, refusal: &LimitError, wall_s: f64) -> RunRecord {
    RunRecord {
        bearing: spec.bearing.clone(),
        freq_rad_s: spec.freq_rad_s,
        excitation: Excitation {
            amplitude_n: spec.excitation_n,
            phase_deg: spec.excitation_phase_deg,
            static_n: spec.static_n,
        },
        result: ResultClass::Failure,
        reason: Some(format!(
            "the test point is outside the plant's limits: {refusal}"
        )),
        attempts: 0,
        iterations: 0,
        identified_force: None,
        true_force: None,
        error: None,
        residual_accel_m_s2: None,
        residual_force_fraction: None,
        relative_displacement: None,
        coefficients: None,
        uncertainty: Uncertainty::default(),
        simulated_s: 0.0,
        wall_s,
        error_seed: spec.error_seed,
        blocks_after_gaps: 0,
        plant_fault: false,
        stages: Vec::new(),
    }
}

/// Sends the run's error realization to a simulated plant (nothing for ideal sensors).
pub fn apply_errors(
    plant: &mut dyn Plant,
    spec: &RunSpec,
    link: &mut CommandLink,
) -> Result<(), EngineError> {
    if let Some(seed) = spec.error_seed {
        let ack = link.send(plant, CommandKind::ErrorSeed { seed })?;
        if !ack.accepted {
            return Err(EngineError::ErrorsRefused {
                reason: ack.reason().to_string(),
            });
        }
    }
    Ok(())
}

/// Runs one identification on any plant.
pub fn run_on_plant(
    plant: &mut dyn Plant,
    spec: &RunSpec,
    plan: &TestPlan,
    link: &mut CommandLink,
    t0: Instant,
) -> Result<RunRecord, EngineError> {
    let info = plant.describe().clone();
    let point = TestPoint {
        freq_rad_s: spec.freq_rad_s,
        excitation_n: spec.excitation_n,
        excitation_phase_deg: spec.excitation_phase_deg,
        static_n: spec.static_n,
    };
    let cfg = plan.sequence_config(
        point,
        info.limits.housing_mass_kg,
        info.limits.shaker_force_n,
        Mode::Auto,
    );
    let mut seq = match Sequence::new(cfg, &info) {
        Ok(seq) => seq,
        // A test point outside the plant's limits is refused before anything moves; the run is
        // a failure with the reason, as when the plant refuses a command.
        Err(SequenceError::Limits(e)) => {
            return Ok(refused_record(spec, &e, t0.elapsed().as_secs_f64()));
        }
        Err(e) => return Err(e.into()),
    };
    let mut stats = DriveStats::default();
    let report = drive_counting(plant, &mut seq, plan, link, &mut stats)?;
    // Leave the rig safe: shakers ramp to zero, levitation continues (a plant that is gone is
    // sent nothing).
    if !stats.plant_gone {
        link.send(plant, CommandKind::AllStop)?;
    }
    let mut r = record(
        &spec.bearing,
        &report,
        &seq,
        info.limits.housing_mass_kg,
        info.sample_rate_hz,
        t0.elapsed().as_secs_f64(),
        spec.error_seed,
        plan,
    );
    r.blocks_after_gaps = stats.blocks_after_gaps;
    Ok(r)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use alc_plant::{Ack, Command, PlantInfo, PlantKind, PlantLimits};

    /// A plant that counts the commands it gets and has no blocks.
    struct Counting {
        info: PlantInfo,
        commands: Vec<Command>,
    }

    impl Plant for Counting {
        fn describe(&self) -> &PlantInfo {
            &self.info
        }
        fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
            self.commands.push(command);
            Ok(Ack::accepted(command.id, 0))
        }
        fn next_block(&mut self, _: &mut SampleBlock, t: Duration) -> Result<(), PlantError> {
            Err(PlantError::Timeout(t))
        }
    }

    fn plant() -> Counting {
        Counting {
            info: PlantInfo {
                name: "counting".into(),
                kind: PlantKind::Sim,
                sample_rate_hz: 10_000.0,
                accelerometers: 1,
                has_truth: false,
                limits: PlantLimits {
                    shaker_force_n: 1110.0,
                    coil_current_a: 10.0,
                    nominal_gap_m: 5e-4,
                    touchdown_gap_m: 1.5e-4,
                    accel_range_m_s2: 500.0,
                    housing_mass_kg: 20.87,
                    freq_min_rad_s: 10.0,
                    freq_max_rad_s: 15_707.963_267_948_966,
                    static_min_n: 0.0,
                    static_max_n: 1110.0,
                    design_preload_n: 175.0,
                },
            },
            commands: Vec::new(),
        }
    }

    fn spec(freq_rad_s: f64, excitation_n: f64, static_n: f64) -> RunSpec {
        RunSpec {
            bearing: "soft".into(),
            freq_rad_s,
            excitation_n,
            excitation_phase_deg: 0.0,
            static_n,
            error_seed: None,
        }
    }

    #[test]
    fn a_test_point_outside_the_limits_fails_before_anything_moves() {
        for (s, reason) in [
            (spec(650.0, 1000.0, 175.0), "shaker limit '1110 N'"),
            (spec(20_000.0, 350.0, 175.0), "test frequency '20000 rad/s'"),
            (spec(650.0, 350.0, -1.0), "static preload '-1 N'"),
            (spec(f64::NAN, 350.0, 175.0), "not a finite number"),
        ] {
            let mut p = plant();
            let r = run_on_plant(
                &mut p,
                &s,
                &TestPlan::default(),
                &mut CommandLink::new(),
                Instant::now(),
            )
            .unwrap();
            assert_eq!(r.result, ResultClass::Failure);
            let got = r.reason.unwrap_or_default();
            assert!(
                got.starts_with("the test point is outside the plant's limits: ")
                    && got.contains(reason),
                "{got}"
            );
            assert!(p.commands.is_empty(), "{:?}", p.commands);
        }
    }

    #[test]
    fn strong_needs_the_amplitude_interval_within_the_bound() {
        let u = |a: Option<f64>| Uncertainty {
            amplitude_pct: a,
            ..Uncertainty::default()
        };
        assert_eq!(
            grade(OutcomeClass::Strong, None, &u(Some(0.5)), 1.0),
            (ResultClass::Strong, None)
        );
        let (class, reason) = grade(OutcomeClass::Strong, None, &u(Some(1.5)), 1.0);
        assert_eq!(class, ResultClass::Weak);
        let reason = reason.unwrap_or_default();
        assert!(
            reason.contains("'±1.500 %' is above the bound for strong '1 %'"),
            "{reason}"
        );
        assert_eq!(
            grade(OutcomeClass::Strong, None, &u(None), 1.0).0,
            ResultClass::Weak
        );
        // Weak and failure stay as they are.
        let kept = grade(OutcomeClass::Failure, Some("x".into()), &u(Some(9.0)), 1.0);
        assert_eq!(kept, (ResultClass::Failure, Some("x".into())));
        // TestPlan's default bound is 1 %.
        assert_eq!(TestPlan::default().strong_max_amplitude_pct, 1.0);
    }

    /// The thesis's classes (§5.2.2): strong below 1 m/s², weak from 1 to 5 m/s², failure
    /// above 5 m/s² or aborted, whatever the force's interval; the ALC rule also demotes a
    /// strong run whose interval is wider than the bound.
    #[test]
    fn the_class_rules_on_constructed_cases() {
        let wide = Uncertainty {
            amplitude_pct: Some(3.0),
            ..Uncertainty::default()
        };
        let narrow = Uncertainty {
            amplitude_pct: Some(0.2),
            ..Uncertainty::default()
        };
        let by_accel = [
            (0.0, ResultClass::Strong),
            (0.999, ResultClass::Strong),
            (1.0, ResultClass::Weak),
            (4.999, ResultClass::Weak),
            (5.0, ResultClass::Weak),
            (5.001, ResultClass::Failure),
            (80.0, ResultClass::Failure),
        ];
        for (accel_m_s2, want) in by_accel {
            let class = OutcomeClass::from_accel_m_s2(accel_m_s2);
            for u in [&wide, &narrow] {
                let got = classify(ClassRule::Thesis, class, None, u, 1.0).0;
                assert_eq!(got, want, "thesis rule at {accel_m_s2} m/s², {u:?}");
            }
            let alc = classify(ClassRule::ThesisAndInterval, class, None, &wide, 1.0).0;
            let demoted = if want == ResultClass::Strong {
                ResultClass::Weak
            } else {
                want
            };
            assert_eq!(alc, demoted, "alc rule at {accel_m_s2} m/s²");
            let alc = classify(ClassRule::ThesisAndInterval, class, None, &narrow, 1.0).0;
            assert_eq!(alc, want, "alc rule, narrow, at {accel_m_s2} m/s²");
        }
        // An aborted run (a diverged identification, the shaker limit) is a failure either way.
        for rule in [ClassRule::Thesis, ClassRule::ThesisAndInterval] {
            let why = Some("failure to identify".to_string());
            let got = classify(rule, OutcomeClass::Failure, why.clone(), &narrow, 1.0);
            assert_eq!(got, (ResultClass::Failure, why));
        }
    }

    /// The default plan is the ALC procedure, which is the adaptive controller's defaults.
    #[test]
    fn the_default_procedure_is_the_controllers_defaults() {
        let plan = TestPlan::default();
        assert_eq!(plan.procedure, Procedure::alc());
        let point = TestPoint {
            freq_rad_s: 650.0,
            excitation_n: 100.0,
            excitation_phase_deg: 0.0,
            static_n: 175.0,
        };
        let cfg = plan.sequence_config(point, 20.87, 1110.0, Mode::Auto);
        let mut want = AdaptiveConfig::new(1, 1, 20.87);
        want.shaker_limit_n = 1110.0;
        assert_eq!(cfg.adaptive, want);
    }

    #[test]
    fn the_sequence_refuses_such_a_point_with_the_typed_error() {
        let p = plant();
        let point = TestPoint {
            freq_rad_s: 650.0,
            excitation_n: 1000.0,
            excitation_phase_deg: 0.0,
            static_n: 175.0,
        };
        let cfg = TestPlan::default().sequence_config(point, 20.87, 1110.0, Mode::Auto);
        let err = Sequence::new(cfg.clone(), &p.info).unwrap_err();
        assert!(matches!(
            err,
            SequenceError::Limits(LimitError::ExcitationAboveShakerLimit { .. })
        ));
        // A good point, then a bad one is ignored between runs: the good one stays.
        let good = TestPoint {
            excitation_n: 350.0,
            ..point
        };
        let mut seq = Sequence::new(SequenceConfig { point: good, ..cfg }, &p.info).unwrap();
        assert_eq!(seq.action(Action::SetTestPoint(point)), vec![]);
        assert_eq!(seq.point(), good);
        let other = TestPoint {
            freq_rad_s: 440.0,
            ..good
        };
        seq.action(Action::SetTestPoint(other));
        assert_eq!(seq.point(), other);
    }
}
