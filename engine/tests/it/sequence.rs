//! The test sequence on synthetic blocks (issue 11, item 9): settle, every stage transition,
//! manual and auto, a refused command, a touchdown, a settle timeout, re-identification, abort
//! and a rejected test point.
//!
//! Every scenario runs through one `check`, which drives the sequence on the synthetic plant
//! either headless (`run::drive` over a `CommandLink`) or by hand (`Sequence::block` and
//! `Sequence::action`, with the acknowledgements fed back here, and a script of operator actions),
//! and returns what happened. The golden values are closed forms of the linear plant `x = T u +
//! x0`: the steady state `T u + x0` of each stage and the cancellation `−x0/T`.

use std::collections::VecDeque;
use std::f64::consts::PI;
use std::time::Duration;

use alc_engine::adaptive::{
    Identification, InfluenceUpdate, OutcomeClass, StageKind, StopRule, real_to_phasors,
};
use alc_engine::link::CommandLink;
use alc_engine::measure::{MeasureError, Phasor};
use alc_engine::run::{self, ClassRule, EngineError, Procedure, TestPlan};
use alc_engine::sequence::{
    AbortCause, Action, Mode, Sequence, SequenceError, SequenceReport, SettleConfig, Stage,
    TestPoint,
};
use alc_plant::{BLOCK_LEN, Command, CommandKind, LimitError, Plant, SampleBlock, StatusFlags};

use crate::synthetic::{
    Drift, HOUSING_MASS_KG, Model, SAMPLE_RATE_HZ, SHAKER_LIMIT_N, Synthetic, plant_info,
};

/// The test frequency, in rad/s: 50 Hz, so a period is 200 samples and a window (ten periods,
/// at least 0.1 s) is 2000 samples.
const FREQ_RAD_S: f64 = 100.0 * PI;
/// Samples in a measurement window at [`FREQ_RAD_S`].
const WINDOW_SAMPLES: u64 = 2000;
/// How close the default plant's converged cancellation comes to `−x0/T`, as a fraction of its
/// 250 N. Noise of σ = 0.02 m/s² gives a window of N = 2000 samples a noise floor of `2σ/√N` =
/// 8.9e-4 m/s² on |x| (1.1e-3 at N = 1250); convergence stops at |x| ≤ 3 floors, and the final
/// measurement is off by about one more, so `|Δu| ≲ 4 · 1.1e-3 / 0.08 = 0.055 N`, 2.2e-4 of u.
const REL_TOL: f64 = 5e-4;

fn point() -> TestPoint {
    TestPoint {
        freq_rad_s: FREQ_RAD_S,
        excitation_n: 200.0,
        excitation_phase_deg: 30.0,
        static_n: 175.0,
    }
}

/// How `check` drives the sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Driver {
    /// `run::drive` over a `CommandLink`, in auto mode, with no script.
    Headless,
    /// `Sequence::block` and `Sequence::action` called here, following the script.
    ByHand,
}

/// When a scripted operator action happens.
#[derive(Debug, Clone, Copy, PartialEq)]
enum When {
    /// Before `Start`.
    BeforeStart,
    /// After the first block (or action) that leaves the sequence in this stage.
    Entered(Stage),
    /// Manual mode: instead of the `Next` that ends the hold at this stage.
    Held(Stage),
}

/// A scripted operator action, or a refusal told to the sequence as the link would.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Do {
    Act(Action),
    Refused(&'static str),
}

struct Scenario {
    model: Model,
    plan: TestPlan,
    point: TestPoint,
    mode: Mode,
    driver: Driver,
    script: Vec<(When, Do)>,
    /// Manual mode: blocks fed while holding before the hold ends.
    hold_blocks: u32,
    /// Blocks fed to the idle sequence before `Start` (a run started late).
    blocks_before_start: u32,
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            model: Model::default(),
            plan: TestPlan::default(),
            point: point(),
            mode: Mode::Auto,
            driver: Driver::ByHand,
            script: Vec::new(),
            hold_blocks: 30,
            blocks_before_start: 0,
        }
    }
}

/// A manual-mode hold: the stage, the blocks fed during it, the commands they returned, and
/// whether anything changed (stage, holding, measured stages).
#[derive(Debug, Clone, PartialEq)]
struct Hold {
    stage: Stage,
    blocks: u32,
    commands: usize,
    changed: bool,
}

/// What a scripted action (or the `Next` ending a hold) returned.
#[derive(Debug, Clone, PartialEq)]
struct Answer {
    when: When,
    did: Do,
    commands: Vec<CommandKind>,
}

/// What happened in a scenario.
struct Trace {
    report: Option<SequenceReport>,
    error: Option<EngineError>,
    /// The stages in the order they were seen, once per visit (by hand only).
    visited: Vec<Stage>,
    holds: Vec<Hold>,
    answers: Vec<Answer>,
    seq: Sequence,
    plant: Synthetic,
}

impl Trace {
    fn report(&self) -> &SequenceReport {
        match &self.report {
            Some(r) => r,
            None => panic!("no report: {:?}", self.error),
        }
    }

    /// The converged cancellation of the outcome, in newtons.
    fn cancellation(&self) -> Phasor {
        let outcome = self.report().outcome.as_ref().expect("an outcome");
        real_to_phasors(&outcome.u)[0]
    }

    /// The commands the plant accepted, in order.
    fn accepted(&self) -> Vec<CommandKind> {
        self.plant
            .log
            .iter()
            .filter(|r| r.ack.accepted)
            .map(|r| r.command.kind)
            .collect()
    }

    fn answer(&self, when: When) -> &Answer {
        self.answers
            .iter()
            .find(|a| a.when == when)
            .unwrap_or_else(|| panic!("no answer at {when:?}: {:?}", self.answers))
    }
}

/// Runs a scenario and returns what happened.
fn check(sc: &Scenario) -> Trace {
    let mut plant = Synthetic::new(sc.model.clone());
    let info = plant.describe().clone();
    let cfg = sc.plan.sequence_config(
        sc.point,
        info.limits.housing_mass_kg,
        info.limits.shaker_force_n,
        sc.mode,
    );
    let mut seq = Sequence::new(cfg, &info).unwrap();
    let mut block = SampleBlock::empty();
    for _ in 0..sc.blocks_before_start {
        plant.next_block(&mut block, Duration::ZERO).unwrap();
        assert!(
            seq.block(&block).is_empty(),
            "an idle sequence sends nothing"
        );
    }
    let mut trace = match sc.driver {
        Driver::Headless => {
            assert!(sc.script.is_empty(), "the headless driver takes no script");
            assert_eq!(sc.mode, Mode::Auto, "the headless driver runs in auto mode");
            let mut link = CommandLink::new();
            let result = run::drive(&mut plant, &mut seq, &sc.plan, &mut link);
            assert_eq!(link.last_id(), plant.log.len() as u64);
            let (report, error) = match result {
                Ok(r) => (Some(r), None),
                Err(e) => (None, Some(e)),
            };
            Trace {
                report,
                error,
                visited: Vec::new(),
                holds: Vec::new(),
                answers: Vec::new(),
                seq,
                plant,
            }
        }
        Driver::ByHand => by_hand(sc, plant, seq),
    };
    if trace.report.is_none() {
        trace.report = trace.seq.report().cloned();
    }
    trace
}

/// Drives the sequence by hand: blocks in, commands out, acknowledgements back, the script's
/// actions at their moments, and in manual mode `Next` after `hold_blocks` blocks of each hold.
fn by_hand(sc: &Scenario, mut plant: Synthetic, mut seq: Sequence) -> Trace {
    let max_blocks = (sc.plan.max_plant_s * SAMPLE_RATE_HZ) as u64 / BLOCK_LEN as u64;
    let mut id = 0u64;
    let mut visited = vec![seq.stage()];
    let mut holds = Vec::new();
    let mut answers = Vec::new();
    let mut fired = vec![false; sc.script.len()];
    let mut act = |plant: &mut Synthetic, seq: &mut Sequence, id: &mut u64, when, did| {
        let commands = match did {
            Do::Act(action) => seq.action(action),
            Do::Refused(reason) => seq.refused(reason),
        };
        send(plant, seq, id, commands.clone());
        answers.push(Answer {
            when,
            did,
            commands,
        });
    };
    for (i, (when, did)) in sc.script.iter().enumerate() {
        if *when == When::BeforeStart {
            fired[i] = true;
            act(&mut plant, &mut seq, &mut id, *when, *did);
        }
    }
    act(
        &mut plant,
        &mut seq,
        &mut id,
        When::BeforeStart,
        Do::Act(Action::Start),
    );
    visit(&mut visited, seq.stage());
    let mut block = SampleBlock::empty();
    let mut hold: Option<Hold> = None;
    for _ in 0..max_blocks {
        // A finished sequence is done unless the script still waits to act on its end.
        let waiting = sc.script.iter().zip(&fired).any(|((when, _), fired)| {
            !fired && matches!(when, When::Entered(Stage::Report | Stage::Aborted))
        });
        if seq.finished() && !waiting {
            break;
        }
        plant.next_block(&mut block, Duration::ZERO).unwrap();
        let (stage, measured) = (seq.stage(), seq.stages().len());
        let commands = seq.block(&block);
        if let Some(h) = hold.as_mut() {
            h.blocks += 1;
            h.commands += commands.len();
            h.changed |= seq.stage() != stage || !seq.holding() || seq.stages().len() != measured;
        }
        send(&mut plant, &mut seq, &mut id, commands);
        visit(&mut visited, seq.stage());
        for (i, (when, did)) in sc.script.iter().enumerate() {
            if !fired[i] && *when == When::Entered(seq.stage()) {
                fired[i] = true;
                act(&mut plant, &mut seq, &mut id, *when, *did);
                visit(&mut visited, seq.stage());
            }
        }
        if seq.holding() {
            let stage = seq.stage();
            let h = hold.get_or_insert(Hold {
                stage,
                blocks: 0,
                commands: 0,
                changed: false,
            });
            if h.blocks >= sc.hold_blocks {
                holds.push(h.clone());
                hold = None;
                let when = When::Held(stage);
                let scripted = (0..sc.script.len()).find(|&i| !fired[i] && sc.script[i].0 == when);
                let did = match scripted {
                    Some(i) => {
                        fired[i] = true;
                        sc.script[i].1
                    }
                    None => Do::Act(Action::Next),
                };
                act(&mut plant, &mut seq, &mut id, when, did);
                visit(&mut visited, seq.stage());
            }
        }
    }
    assert!(
        fired.iter().all(|f| *f),
        "script steps never reached: {:?}",
        sc.script
            .iter()
            .zip(&fired)
            .filter(|(_, f)| !**f)
            .collect::<Vec<_>>()
    );
    Trace {
        report: None,
        error: None,
        visited,
        holds,
        answers,
        seq,
        plant,
    }
}

/// Sends commands as `CommandLink::send_for` does, written out here so that this path does not
/// depend on the link: each acceptance tells the sequence when the command took effect, and a
/// refusal ends the run and sends the sequence's all-stop instead of the rest.
fn send(plant: &mut Synthetic, seq: &mut Sequence, id: &mut u64, commands: Vec<CommandKind>) {
    let mut queue = VecDeque::from(commands);
    while let Some(kind) = queue.pop_front() {
        *id += 1;
        let ack = plant.command(Command { id: *id, kind }).unwrap();
        if ack.accepted {
            seq.commands_effective(ack.effective_sample);
        } else {
            queue = seq.refused(ack.reason()).into();
        }
    }
}

fn visit(visited: &mut Vec<Stage>, stage: Stage) {
    if visited.last() != Some(&stage) {
        visited.push(stage);
    }
}

/// The stages of a run that adapts `iterations` times: Idle, Settle, Uncontrolled, Identify
/// 1..2m (m = 1), Adapt 1..k, Report.
fn every_stage(iterations: u32) -> Vec<Stage> {
    let mut stages = vec![
        Stage::Idle,
        Stage::Settle,
        Stage::Uncontrolled,
        Stage::Identify { step: 1, of: 2 },
        Stage::Identify { step: 2, of: 2 },
    ];
    stages.extend((1..=iterations).map(|iteration| Stage::Adapt { iteration }));
    stages.push(Stage::Report);
    stages
}

fn identify(step: u32) -> Stage {
    Stage::Identify { step, of: 2 }
}

/// Asserts that the converged cancellation is the closed form within `rel_tol` of its size.
fn assert_cancels(t: &Trace, rel_tol: f64, case: &str) {
    let want = t.plant.optimal_cancellation();
    let got = t.cancellation();
    assert!(
        (got - want).norm() <= rel_tol * want.norm(),
        "{case}: cancellation {got} N, closed form {want} N, relative error {:e}",
        (got - want).norm() / want.norm()
    );
    // The plant holds the cancellation the outcome reports (the last one commanded).
    let held = t.plant.cancellation();
    assert!(
        (held - got).norm() <= 1e-9 * got.norm(),
        "{case}: the plant holds {held} N, the outcome reports {got} N"
    );
}

/// A failure whose reason contains `needle`, after which the last command was an all-stop.
fn assert_failed_safe(t: &Trace, needle: &str, case: &str) {
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Failure, "{case}: {:?}", r.reason);
    let reason = r.reason.clone().unwrap_or_default();
    assert!(reason.contains(needle), "{case}: reason '{reason}'");
    assert_eq!(t.seq.stage(), Stage::Aborted, "{case}");
    assert_eq!(
        t.accepted().last(),
        Some(&CommandKind::AllStop),
        "{case}: {:?}",
        t.plant.log.last()
    );
}

/// The sample at which the first test force takes effect in the default auto run.
fn first_test_force_sample() -> u64 {
    let t = check(&Scenario::default());
    t.plant
        .log
        .iter()
        .filter(|r| matches!(r.command.kind, CommandKind::Cancellation { amplitude_n, .. } if amplitude_n > 0.0))
        .map(|r| r.ack.effective_sample)
        .next()
        .expect("a test force")
}

/// The cancellation commands the plant received, in order (the first is the start's zero).
fn cancellations(t: &Trace) -> Vec<&crate::synthetic::Received> {
    t.plant
        .log
        .iter()
        .filter(|r| matches!(r.command.kind, CommandKind::Cancellation { .. }))
        .collect()
}

#[test]
fn the_identification_tolerance_shortens_only_the_uncontrolled_and_identification_stages() {
    // τ = 0.2 s: with the default 1e-4 each stage waits for its transient; with 1e-2 for the
    // uncontrolled and identification stages those are measured sooner and within 1e-2 of the
    // closed form, the adaptive stages as before within 1e-4, and the run cancels as before.
    let run = |identification_tolerance: Option<f64>| {
        check(&Scenario {
            model: Model {
                transient_s: 0.2,
                noise_rms_m_s2: 0.0,
                ..Model::default()
            },
            plan: TestPlan {
                settle: SettleConfig {
                    identification_tolerance,
                    ..SettleConfig::default()
                },
                ..TestPlan::default()
            },
            ..Scenario::default()
        })
    };
    // Samples from each stage's change to its measurement, and its error against the closed form
    // relative to the stage's scale (as in the test below).
    let waits = |t: &Trace| -> Vec<(Stage, u64, f64)> {
        let r = t.report();
        let lifted_off = t.plant.lifted_off_at().unwrap();
        let changes = cancellations(t);
        let mut previous_m_s2 = f64::INFINITY;
        r.stages
            .iter()
            .enumerate()
            .map(|(i, (stage, m))| {
                let CommandKind::Cancellation {
                    amplitude_n,
                    phase_deg,
                } = changes[i].command.kind
                else {
                    unreachable!()
                };
                let u = Phasor::from_polar(amplitude_n, phase_deg.to_radians());
                let want = t.plant.steady_at(u)[0];
                let size = m.accel[0].norm();
                let scale = size.max(if previous_m_s2.is_finite() {
                    previous_m_s2
                } else {
                    size
                });
                previous_m_s2 = size;
                let from = changes[i].ack.effective_sample.max(lifted_off);
                (
                    *stage,
                    m.first_sample - from,
                    (m.accel[0] - want).norm() / scale,
                )
            })
            .collect()
    };
    let (strict, loose) = (run(None), run(Some(1e-2)));
    assert_cancels(&strict, 1e-6, "default tolerance");
    assert_cancels(&loose, 1e-6, "identification tolerance 1e-2");
    let (strict, loose) = (waits(&strict), waits(&loose));
    let mut shortened = 0;
    for ((stage, wait, err), (loose_stage, loose_wait, loose_err)) in strict.iter().zip(&loose) {
        assert_eq!(stage, loose_stage);
        assert!(*err <= 1e-4, "{stage:?}: {err:e}");
        match stage {
            Stage::Uncontrolled | Stage::Identify { .. } => {
                assert!(loose_wait <= wait, "{stage:?}: {loose_wait} > {wait}");
                shortened += usize::from(loose_wait < wait);
                assert!(*loose_err <= 1e-2, "{stage:?}: {loose_err:e}");
            }
            _ => assert!(*loose_err <= 1e-4, "{stage:?}: {loose_err:e}"),
        }
    }
    assert!(shortened >= 2, "{strict:?} against {loose:?}");
}

#[test]
fn each_stage_is_measured_after_its_transient_at_the_closed_form_steady_state() {
    // The settle rule takes the first window that differs from the one before by at most 1e-4 of
    // the change's scale. With a first-order transient of time constant τ and windows of length
    // L, what is left of it is that difference times 1 / (e^{L/τ} − 1), which is below 1 for
    // τ ≤ L / ln 2 = 0.29 s; so each stage's phasor is the closed-form steady state `T u + x0`
    // within 1e-4 of that scale.
    let mut first_windows = Vec::new();
    for transient_s in [0.0, 0.02, 0.05, 0.1, 0.2] {
        let case = format!("τ = {transient_s} s");
        let t = check(&Scenario {
            model: Model {
                transient_s,
                noise_rms_m_s2: 0.0,
                ..Model::default()
            },
            ..Scenario::default()
        });
        // Only the measurements matter here, not how the run ends (see the test below).
        let r = t.report();
        let lifted_off = t.plant.lifted_off_at().unwrap();
        let cancellations = cancellations(&t);
        // Stage i (0 = uncontrolled) is measured at the i-th cancellation (0 = the start's zero).
        let mut previous_m_s2 = f64::INFINITY;
        for (i, (stage, m)) in r.stages.iter().enumerate() {
            let commanded = cancellations[i];
            let CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } = commanded.command.kind
            else {
                unreachable!()
            };
            let u = Phasor::from_polar(amplitude_n, phase_deg.to_radians());
            let from = commanded.ack.effective_sample.max(lifted_off);
            assert!(
                m.first_sample >= from,
                "{case}: {stage:?} measured from sample {} before its change at {from}",
                m.first_sample
            );
            if let Some(next) = cancellations.get(i + 1) {
                assert!(
                    m.first_sample + m.samples <= next.ack.effective_sample,
                    "{case}: {stage:?} window overlaps the next change"
                );
            }
            assert_eq!(m.samples, WINDOW_SAMPLES, "{case}: {stage:?}");
            let want = t.plant.steady_at(u)[0];
            let size = m.accel[0].norm();
            let scale = if previous_m_s2.is_finite() {
                size.max(previous_m_s2)
            } else {
                size
            };
            assert!(
                (m.accel[0] - want).norm() <= 1e-4 * scale,
                "{case}: {stage:?} measured {} m/s², closed form {want} m/s², error {:e} of {scale:e}",
                m.accel[0],
                (m.accel[0] - want).norm() / scale
            );
            previous_m_s2 = size;
        }
        first_windows.push(r.stages[0].1.first_sample);
        if transient_s == 0.0 {
            // No transient: settle needs two agreeing windows after lift-off and the
            // uncontrolled stage one more, so it is measured from exactly two windows on.
            assert_eq!(r.stages[0].1.first_sample, lifted_off + 2 * WINDOW_SAMPLES);
        }
    }
    // A slower transient is waited for longer, never shorter.
    assert!(
        first_windows.windows(2).all(|w| w[0] <= w[1]) && first_windows[0] < first_windows[4],
        "uncontrolled windows start at {first_windows:?}"
    );
}

#[test]
fn auto_mode_visits_every_stage_in_order_and_cancels_the_closed_form() {
    let two_sensors = {
        let t1 = Phasor::from_polar(0.08, (-30.0_f64).to_radians());
        let t2 = Phasor::from_polar(0.05, 20.0_f64.to_radians());
        let g1 = Phasor::from_polar(0.1, 150.0_f64.to_radians());
        // Nearly the same excitation path, so that one shaker can almost cancel both sensors.
        let g2 = t2 * (g1 / t1) * Phasor::from_polar(1.02, 1.0_f64.to_radians());
        Model {
            influence: vec![t1, t2],
            excitation_gain: vec![g1, g2],
            ..Model::default()
        }
    };
    // Tolerances: noise-free, the result is limited by the settle residual (a fraction of 1e-4
    // of each change, shrinking with every iteration) and stops when a step is 1e-9 of u; with
    // noise, see [`REL_TOL`], which scales with σ.
    let rows = [
        (
            "noise-free, 20 ms transient",
            Model {
                noise_rms_m_s2: 0.0,
                transient_s: 0.02,
                ..Model::default()
            },
            1,
            1e-6,
        ),
        (
            "0.02 m/s² of noise, 50 ms transient",
            Model::default(),
            1,
            REL_TOL,
        ),
        (
            "0.05 m/s² of noise",
            Model {
                noise_rms_m_s2: 0.05,
                ..Model::default()
            },
            1,
            2.5 * REL_TOL,
        ),
        ("two accelerometers", two_sensors, 2, REL_TOL),
    ];
    for (case, model, accelerometers, rel_tol) in rows {
        let plan = TestPlan {
            accelerometers,
            ..TestPlan::default()
        };
        let by_hand = check(&Scenario {
            model: model.clone(),
            plan: plan.clone(),
            ..Scenario::default()
        });
        let r = by_hand.report();
        assert_eq!(r.class, OutcomeClass::Strong, "{case}: {:?}", r.reason);
        let outcome = r.outcome.as_ref().unwrap();
        assert!(outcome.iterations >= 1, "{case}");
        assert_eq!(
            by_hand.visited,
            every_stage(outcome.iterations),
            "{case}: stages"
        );
        assert_eq!(outcome.attempts, 1, "{case}");
        assert_cancels(&by_hand, rel_tol, case);
        // The headless driver over a CommandLink runs the same sequence to the same report.
        let headless = check(&Scenario {
            model,
            plan,
            driver: Driver::Headless,
            ..Scenario::default()
        });
        assert_eq!(
            format!("{:?}", headless.report()),
            format!("{r:?}"),
            "{case}: headless and by hand differ"
        );
        assert_eq!(headless.plant.log, by_hand.plant.log, "{case}: commands");
    }
}

#[test]
fn manual_mode_holds_after_every_stage_until_next() {
    // Manual: every stage but the last waits for `Next`, through 30 blocks (1.5 windows) of
    // data; a `Next` while measuring is ignored.
    let t = check(&Scenario {
        mode: Mode::Manual,
        script: vec![(When::Entered(identify(1)), Do::Act(Action::Next))],
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    let k = r.outcome.as_ref().unwrap().iterations;
    assert_eq!(t.visited, every_stage(k));
    // The last adaptation reports at once: no hold at it, and none at the report.
    let held: Vec<Stage> = t.holds.iter().map(|h| h.stage).collect();
    assert_eq!(held, every_stage(k)[1..every_stage(k).len() - 2].to_vec());
    for h in &t.holds {
        assert_eq!(h.blocks, 30, "{h:?}");
        assert_eq!(h.commands, 0, "commands while holding: {h:?}");
        assert!(!h.changed, "something changed while holding: {h:?}");
    }
    for a in &t.answers {
        let want = match a.when {
            When::Entered(_) | When::BeforeStart => continue,
            // Settle changes nothing; every later stage applies its cancellation.
            When::Held(Stage::Settle) => 0,
            When::Held(_) => 1,
        };
        assert_eq!(a.commands.len(), want, "{a:?}");
    }
    assert!(
        t.answer(When::Entered(identify(1))).commands.is_empty(),
        "a `Next` while measuring must do nothing"
    );
    assert_eq!(t.seq.mode(), Mode::Manual);
    assert_cancels(&t, REL_TOL, "manual");

    // Switching to auto while holding goes on at once and runs to the end without holds.
    let t = check(&Scenario {
        mode: Mode::Manual,
        script: vec![(
            When::Held(Stage::Uncontrolled),
            Do::Act(Action::SetMode(Mode::Auto)),
        )],
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    let held: Vec<Stage> = t.holds.iter().map(|h| h.stage).collect();
    assert_eq!(held, vec![Stage::Settle, Stage::Uncontrolled]);
    let switched = t.answer(When::Held(Stage::Uncontrolled));
    assert!(
        matches!(switched.commands[..], [CommandKind::Cancellation { amplitude_n, .. }] if amplitude_n > 0.0),
        "{switched:?}"
    );
    assert_eq!(t.seq.mode(), Mode::Auto);
    assert_eq!(
        t.visited,
        every_stage(r.outcome.as_ref().unwrap().iterations)
    );
    assert_cancels(&t, REL_TOL, "manual then auto");
}

#[test]
fn a_refused_command_ends_the_run_with_its_reason_and_an_all_stop() {
    // The first test force is κ · m_h · |x0| = 0.5 · 10 kg · 20 m/s² = 100 N, above a 50 N rating.
    let rated = Model {
        cancellation_rating_n: 50.0,
        ..Model::default()
    };
    let mut reports = Vec::new();
    for driver in [Driver::Headless, Driver::ByHand] {
        let case = format!("{driver:?}");
        let t = check(&Scenario {
            model: rated.clone(),
            driver,
            ..Scenario::default()
        });
        assert_failed_safe(
            &t,
            "the plant refused a command: cancellation '100.0 N' is above the rating '50 N'",
            &case,
        );
        let refused: Vec<_> = t.plant.log.iter().filter(|r| !r.ack.accepted).collect();
        assert_eq!(refused.len(), 1, "{case}: {refused:?}");
        assert!(
            matches!(refused[0].command.kind, CommandKind::Cancellation { .. }),
            "{case}"
        );
        // Nothing but the all-stop was sent after the refusal.
        assert_eq!(
            t.plant.log.last().map(|r| r.command.id),
            Some(refused[0].command.id + 1),
            "{case}"
        );
        assert_eq!(
            t.report().stages.len(),
            1,
            "{case}: only the uncontrolled stage"
        );
        reports.push(format!("{:?}", t.report()));
    }
    assert_eq!(reports[0], reports[1], "headless and by hand differ");

    // A refusal told by the link mid-stage answers with an all-stop; a second one, nothing.
    let t = check(&Scenario {
        script: vec![
            (When::Entered(identify(2)), Do::Refused("interlock open")),
            (
                When::Entered(Stage::Aborted),
                Do::Refused("interlock still open"),
            ),
        ],
        ..Scenario::default()
    });
    assert_failed_safe(
        &t,
        "the plant refused a command: interlock open",
        "by the link",
    );
    assert_eq!(
        t.answer(When::Entered(identify(2))).commands,
        vec![CommandKind::AllStop]
    );
    assert!(t.answer(When::Entered(Stage::Aborted)).commands.is_empty());
}

#[test]
fn a_touchdown_after_the_lift_off_allowance_ends_the_run() {
    let test_force = first_test_force_sample();
    let allowance_samples = (TestPlan::default().settle.lift_off_s * SAMPLE_RATE_HZ) as u64;
    // The identification row means "before the allowance but past settle".
    assert!(test_force + 600 < allowance_samples, "{test_force}");
    let rows: [(&str, Model, f64, Option<&str>); 6] = [
        (
            "a 1 s lift-off within the 3 s allowance",
            Model {
                lift_off_s: 1.0,
                ..Model::default()
            },
            3.0,
            None,
        ),
        (
            "a bump while settling within the allowance",
            Model {
                touchdown: Some(5000..5100),
                ..Model::default()
            },
            3.0,
            None,
        ),
        (
            "a 1 s lift-off past a 0.5 s allowance",
            Model {
                lift_off_s: 1.0,
                ..Model::default()
            },
            0.5,
            Some("the housing touched down at stage settle (0.51 s after the start)"),
        ),
        (
            "a bump while settling past the allowance",
            Model {
                touchdown: Some(5000..5100),
                ..Model::default()
            },
            0.4,
            Some("the housing touched down at stage settle (0.50 s after the start)"),
        ),
        (
            "a bump during the identification, within the allowance",
            Model {
                touchdown: Some(test_force + 500..test_force + 600),
                ..Model::default()
            },
            3.0,
            Some("the housing touched down at stage identify 1/2"),
        ),
        (
            "levitation lost during the identification",
            Model {
                levitation_lost_at: Some(test_force + 500),
                ..Model::default()
            },
            3.0,
            Some("levitation is off at stage identify 1/2"),
        ),
    ];
    for (case, model, lift_off_s, failure) in rows {
        let mut plan = TestPlan::default();
        plan.settle.lift_off_s = lift_off_s;
        let last_flagged = model
            .touchdown
            .as_ref()
            .map_or(0, |r| r.end)
            .max((model.lift_off_s * SAMPLE_RATE_HZ) as u64);
        let t = check(&Scenario {
            model,
            plan,
            driver: Driver::Headless,
            ..Scenario::default()
        });
        match failure {
            None => {
                let r = t.report();
                assert_eq!(r.class, OutcomeClass::Strong, "{case}: {:?}", r.reason);
                // Nothing from before the housing floated freely was measured.
                assert!(
                    r.stages[0].1.first_sample >= last_flagged,
                    "{case}: measured from {}",
                    r.stages[0].1.first_sample
                );
                assert_cancels(&t, REL_TOL, case);
            }
            Some(needle) => assert_failed_safe(&t, needle, case),
        }
    }
}

#[test]
fn a_response_that_never_settles_times_out_naming_the_stage() {
    let test_force = first_test_force_sample();
    // A phase drift of 0.05 rad/s moves the phasor by 1e-2 of its size per 0.2 s window, a
    // hundred times the settle tolerance.
    let rows = [
        (
            0,
            "the response did not settle within 1.0 s at stage settle",
        ),
        (
            test_force,
            "the response did not settle within 1.0 s at stage identify 1/2",
        ),
    ];
    for (from_sample, needle) in rows {
        let mut plan = TestPlan::default();
        plan.settle.max_windows = 5;
        let t = check(&Scenario {
            model: Model {
                drift: Some(Drift {
                    from_sample,
                    rate_rad_s: 0.05,
                }),
                ..Model::default()
            },
            plan,
            driver: Driver::Headless,
            ..Scenario::default()
        });
        assert_failed_safe(&t, needle, needle);
        let r = t.report();
        // It gave up after exactly five windows of the stage.
        let stage_began = if from_sample == 0 {
            t.plant.lifted_off_at().unwrap()
        } else {
            test_force
        };
        assert_eq!(r.end_sample, stage_began + 5 * WINDOW_SAMPLES, "{needle}");
    }
}

#[test]
fn reidentification_identifies_again_and_still_converges() {
    let rows = [
        (
            "during adapt",
            vec![
                // Before adaptation there is nothing to re-identify: ignored.
                (When::Entered(identify(1)), Do::Act(Action::Reidentify)),
                (
                    When::Entered(Stage::Adapt { iteration: 1 }),
                    Do::Act(Action::Reidentify),
                ),
            ],
            When::Entered(Stage::Adapt { iteration: 1 }),
        ),
        (
            "after the report",
            vec![(When::Entered(Stage::Report), Do::Act(Action::Reidentify))],
            When::Entered(Stage::Report),
        ),
    ];
    for (case, script, when) in rows {
        let t = check(&Scenario {
            script,
            ..Scenario::default()
        });
        let r = t.report();
        assert_eq!(r.class, OutcomeClass::Strong, "{case}: {:?}", r.reason);
        let outcome = r.outcome.as_ref().unwrap();
        assert_eq!(outcome.attempts, 2, "{case}");
        if when != When::Entered(Stage::Report) {
            assert!(
                t.answer(When::Entered(identify(1))).commands.is_empty(),
                "{case}"
            );
        }
        let again = t.answer(when);
        assert!(
            matches!(again.commands[..], [CommandKind::Cancellation { .. }]),
            "{case}: {again:?}"
        );
        // After the request, a whole identification and an adaptation follow, to a report.
        let at = t
            .visited
            .iter()
            .position(|s| When::Entered(*s) == when)
            .unwrap();
        let after = &t.visited[at + 1..];
        assert_eq!(after[..2], [identify(1), identify(2)], "{case}: {after:?}");
        assert_eq!(after[2], Stage::Adapt { iteration: 1 }, "{case}: {after:?}");
        assert_eq!(after.last(), Some(&Stage::Report), "{case}: {after:?}");
        let identified = r
            .stages
            .iter()
            .filter(|(s, _)| matches!(s, Stage::Identify { .. }))
            .count();
        assert_eq!(
            identified, 4,
            "{case}: both identifications are in the report"
        );
        assert_cancels(&t, REL_TOL, case);
    }
}

#[test]
fn an_abort_at_any_stage_returns_an_all_stop() {
    // Before the start.
    let info = plant_info(1);
    let plan = TestPlan::default();
    let cfg = plan.sequence_config(point(), HOUSING_MASS_KG, SHAKER_LIMIT_N, Mode::Auto);
    let mut idle = Sequence::new(cfg, &info).unwrap();
    assert_eq!(idle.action(Action::Abort), vec![CommandKind::AllStop]);
    // Between runs there is no run to end: the all-stop goes out, nothing is reported, and a
    // lost plant ends nothing.
    assert_eq!(idle.stage(), Stage::Idle);
    assert!(idle.report().is_none());
    assert!(idle.abort(AbortCause::Plant("gone".into())).is_empty());
    assert_eq!(idle.stage(), Stage::Idle);

    let rows = [
        (Mode::Auto, When::Entered(Stage::Settle)),
        (Mode::Auto, When::Entered(Stage::Uncontrolled)),
        (Mode::Auto, When::Entered(identify(1))),
        (Mode::Auto, When::Entered(identify(2))),
        (Mode::Auto, When::Entered(Stage::Adapt { iteration: 1 })),
        (Mode::Manual, When::Held(identify(1))),
        (Mode::Auto, When::Entered(Stage::Report)),
    ];
    for (mode, when) in rows {
        let case = format!("{mode:?} {when:?}");
        let t = check(&Scenario {
            mode,
            script: vec![(when, Do::Act(Action::Abort))],
            ..Scenario::default()
        });
        assert_eq!(
            t.answer(when).commands,
            vec![CommandKind::AllStop],
            "{case}"
        );
        if when == When::Entered(Stage::Report) {
            // A finished run keeps its result; the all-stop is still sent.
            assert_eq!(t.seq.stage(), Stage::Report, "{case}");
            assert_eq!(t.report().class, OutcomeClass::Strong, "{case}");
            assert_eq!(t.accepted().last(), Some(&CommandKind::AllStop), "{case}");
        } else {
            assert_failed_safe(&t, "aborted by the operator", &case);
            assert!(!t.seq.holding(), "{case}");
        }
    }
}

#[test]
fn a_test_point_whose_window_cannot_be_formed_is_rejected() {
    let info = plant_info(1);
    let plan = TestPlan::default();
    let nyquist_rad_s = PI * SAMPLE_RATE_HZ;
    for freq_rad_s in [
        nyquist_rad_s,
        2.0 * nyquist_rad_s,
        f64::NAN,
        f64::INFINITY,
        0.0,
        -FREQ_RAD_S,
    ] {
        let bad = TestPoint {
            freq_rad_s,
            ..point()
        };
        let cfg = plan.sequence_config(bad, HOUSING_MASS_KG, SHAKER_LIMIT_N, Mode::Auto);
        let err = Sequence::new(cfg, &info).unwrap_err();
        // The plant's limits refuse it first, in the seam's words.
        assert!(
            matches!(err, SequenceError::Limits(LimitError::Frequency { .. }))
                || matches!(err, SequenceError::Limits(LimitError::NotFinite { .. })),
            "{freq_rad_s}: {err:?}"
        );
    }
    // A plant that claims a range up to the Nyquist frequency and beyond: the window still
    // cannot be formed there, and the measurement says why.
    let mut wide = plant_info(1);
    wide.limits.freq_max_rad_s = 4.0 * nyquist_rad_s;
    for freq_rad_s in [nyquist_rad_s, 2.0 * nyquist_rad_s] {
        let bad = TestPoint {
            freq_rad_s,
            ..point()
        };
        let cfg = plan.sequence_config(bad, HOUSING_MASS_KG, SHAKER_LIMIT_N, Mode::Auto);
        let err = Sequence::new(cfg, &wide).unwrap_err();
        assert!(
            matches!(
                err,
                SequenceError::Measure(MeasureError::InvalidFrequency { .. })
            ),
            "{freq_rad_s}: {err:?}"
        );
        assert!(
            err.to_string()
                .contains("must be positive and below the Nyquist"),
            "{err}"
        );
    }

    // Between runs a bad point is ignored and a good one taken, with its own window; during a
    // run no point is taken.
    let good = TestPoint {
        freq_rad_s: 160.0 * PI,
        ..point()
    };
    let mid_run = TestPoint {
        freq_rad_s: 3.0 * FREQ_RAD_S,
        ..point()
    };
    let bad = TestPoint {
        freq_rad_s: f64::NAN,
        ..point()
    };
    let t = check(&Scenario {
        script: vec![
            (When::BeforeStart, Do::Act(Action::SetTestPoint(bad))),
            (When::BeforeStart, Do::Act(Action::SetTestPoint(good))),
            (
                When::Entered(Stage::Settle),
                Do::Act(Action::SetTestPoint(mid_run)),
            ),
        ],
        ..Scenario::default()
    });
    assert!(t.answers.iter().all(|a| match a.did {
        Do::Act(Action::SetTestPoint(_)) => a.commands.is_empty(),
        _ => true,
    }));
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    assert_eq!(r.point, good);
    assert_eq!(t.seq.point(), good);
    let frequencies: Vec<f64> = t
        .accepted()
        .iter()
        .filter_map(|k| match k {
            CommandKind::SetFrequency { freq_rad_s } => Some(*freq_rad_s),
            _ => None,
        })
        .collect();
    assert_eq!(frequencies, vec![good.freq_rad_s]);
    // 80 Hz: ten periods of 125 samples.
    assert!(
        r.stages.iter().all(|(_, m)| m.samples == 1250),
        "{:?}",
        r.stages
    );
    assert_cancels(&t, REL_TOL, "a new test point");
}

#[test]
fn a_noise_free_plant_with_a_slow_transient_is_not_a_failure_to_identify() {
    // Found by these tests; fails today. The settle rule leaves up to 1e-4 of the previous
    // stage's |x| (times 1 / (e^{L/τ} − 1)) of the transient in a stage's measurement, but the
    // controller's convergence and growth thresholds are 3 sensor noise floors, which on a
    // noise-free plant are near zero. With τ = 50 ms the first adaptation is measured 2.7e-5
    // m/s² off its steady state (what is left of the 17 m/s² change); the step built on it
    // lands at 2.7e-5 m/s² against 2.0e-5 measured before, which counts as growth, so the
    // controller identifies again and ends with "failure to identify" at a residual 4e4 times
    // below the strong limit.
    for transient_s in [0.05, 0.1] {
        let t = check(&Scenario {
            model: Model {
                transient_s,
                noise_rms_m_s2: 0.0,
                ..Model::default()
            },
            ..Scenario::default()
        });
        let r = t.report();
        assert_eq!(
            r.class,
            OutcomeClass::Strong,
            "τ = {transient_s} s: {:?}",
            r.reason
        );
        assert_cancels(&t, 1e-6, "noise-free");
    }
}

/// The effective samples of the cancellations the plant accepted in the default auto run
/// (0: the start's zero, 1–2: the test forces, 3…: the adaptations).
fn default_cancellation_samples() -> Vec<u64> {
    let t = check(&Scenario::default());
    t.plant
        .log
        .iter()
        .filter(|r| r.ack.accepted && matches!(r.command.kind, CommandKind::Cancellation { .. }))
        .map(|r| r.ack.effective_sample)
        .collect()
}

/// Whether a stage's window holds any sample of `range`.
fn window_touches(r: &SequenceReport, range: std::ops::Range<u64>) -> Option<Stage> {
    r.stages
        .iter()
        .find(|(_, m)| m.first_sample < range.end && range.start < m.first_sample + m.samples)
        .map(|(s, _)| *s)
}

#[test]
fn a_watchdog_trip_mid_adaptation_ends_the_run_naming_the_watchdog() {
    let adapt_1 = default_cancellation_samples()[3];
    let trip = adapt_1 + 500;
    for driver in [Driver::Headless, Driver::ByHand] {
        let case = format!("{driver:?}");
        let t = check(&Scenario {
            model: Model {
                watchdog_at: Some(trip),
                ..Model::default()
            },
            driver,
            ..Scenario::default()
        });
        let r = t.report();
        assert_ne!(r.class, OutcomeClass::Strong, "{case}");
        assert_failed_safe(
            &t,
            "the plant's command watchdog ramped the shakers down at stage adapt 1 (",
            &case,
        );
        // Nothing after the trip but the all-stop.
        let after: Vec<CommandKind> = t
            .plant
            .log
            .iter()
            .filter(|l| l.ack.effective_sample >= trip)
            .map(|l| l.command.kind)
            .collect();
        assert_eq!(after, vec![CommandKind::AllStop], "{case}");
        // No measurement holds a block of the tripped plant.
        assert_eq!(window_touches(r, trip..u64::MAX), None, "{case}");
        assert!(r.outcome.is_none(), "{case}: {:?}", r.outcome);
    }
    // After the trip, nothing but a new start commands the shakers again.
    let mut t = check(&Scenario {
        model: Model {
            watchdog_at: Some(trip),
            ..Model::default()
        },
        ..Scenario::default()
    });
    for action in [
        Action::Next,
        Action::Reidentify,
        Action::SetMode(Mode::Auto),
    ] {
        assert_eq!(t.seq.action(action), vec![], "{action:?}");
    }
    let mut block = SampleBlock::empty();
    for _ in 0..50 {
        t.plant.next_block(&mut block, Duration::ZERO).unwrap();
        assert_eq!(t.seq.block(&block), vec![]);
    }
    assert!(matches!(
        t.seq.action(Action::Start)[..],
        [CommandKind::Levitate { on: true }, ..]
    ));
}

#[test]
fn lost_blocks_inside_windows_still_converge_to_the_closed_form() {
    let c = default_cancellation_samples();
    // A block lost 0.1 s into the first identification and one into the first adaptation.
    let lost = vec![c[1] + 1000, c[3] + 1000];
    for driver in [Driver::Headless, Driver::ByHand] {
        let case = format!("{driver:?}");
        let t = check(&Scenario {
            model: Model {
                lost_blocks: lost.clone(),
                ..Model::default()
            },
            driver,
            ..Scenario::default()
        });
        let r = t.report();
        assert_eq!(r.class, OutcomeClass::Strong, "{case}: {:?}", r.reason);
        // No measurement spans a gap: the window being summed ended at it, and the stage
        // measured again from the block after it.
        for &at in &lost {
            assert_eq!(
                window_touches(r, at..at + BLOCK_LEN as u64),
                None,
                "{case}: gap at {at}"
            );
        }
        let (_, m) = r.stages.iter().find(|(s, _)| *s == identify(1)).unwrap();
        assert!(m.first_sample >= lost[0] + BLOCK_LEN as u64, "{case}");
        assert_cancels(&t, REL_TOL, &case);
    }
}

#[test]
fn a_link_that_loses_blocks_in_every_window_ends_the_run_naming_the_link() {
    let c = default_cancellation_samples();
    // From the first identification on, every fourth block is lost: no window is ever whole.
    let lost: Vec<u64> = (0..2000u64).map(|k| c[1] + 400 * k).collect();
    let mut plan = TestPlan::default();
    plan.settle.max_gap_windows = 5;
    for driver in [Driver::Headless, Driver::ByHand] {
        let case = format!("{driver:?}");
        let t = check(&Scenario {
            model: Model {
                lost_blocks: lost.clone(),
                ..Model::default()
            },
            plan: plan.clone(),
            driver,
            ..Scenario::default()
        });
        assert_failed_safe(&t, "no measurement at stage identify 1/2", &case);
        let reason = t.report().reason.clone().unwrap();
        assert!(
            reason.ends_with("the link lost blocks in 5 consecutive windows"),
            "{case}: {reason}"
        );
        assert_eq!(window_touches(t.report(), c[1]..u64::MAX), None, "{case}");
    }
}

#[test]
fn blocks_with_other_shaker_settings_are_not_measured() {
    let c = default_cancellation_samples();
    // The plant reports another cancellation for 0.3 s of the first identification.
    let off = c[1] + 500..c[1] + 3500;
    let t = check(&Scenario {
        model: Model {
            settings_off: Some(off.clone()),
            ..Model::default()
        },
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    let blocks = off.start..off.end + BLOCK_LEN as u64;
    assert_eq!(window_touches(r, blocks), None);
    assert_cancels(&t, REL_TOL, "settings off for a while");

    // Settings that are never restored end the run, naming them.
    let t = check(&Scenario {
        model: Model {
            settings_off: Some(c[1] + 500..u64::MAX),
            ..Model::default()
        },
        driver: Driver::Headless,
        ..Scenario::default()
    });
    assert_failed_safe(
        &t,
        "no measurement at stage identify 1/2 for 10 windows",
        "never restored",
    );
    let reason = t.report().reason.clone().unwrap();
    let (amplitude_n, phase_deg) = t
        .plant
        .log
        .iter()
        .find_map(|l| match l.command.kind {
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } if amplitude_n > 0.0 => Some((amplitude_n, phase_deg)),
            _ => None,
        })
        .unwrap();
    let want = format!(
        "the plant's shaker settings differ from those commanded: cancellation '{:.3} N at \
         {phase_deg:.2}°' instead of '{amplitude_n:.3} N at {phase_deg:.2}°'",
        amplitude_n + 1.0
    );
    assert!(reason.ends_with(&want), "{reason}");
    assert_eq!(window_touches(t.report(), c[1] + 500..u64::MAX), None);

    // Within the plant's ramp after a command, other settings are waited out, not counted: with
    // a 0.3 s ramp, 0.29 s of them (more than one window) do not end the run; with the default
    // 0.05 s ramp they do.
    for (ramp_s, ends) in [(0.3, false), (0.05, true)] {
        let mut plan = TestPlan::default();
        plan.settle.max_spoiled_windows = 1;
        plan.settle.command_ramp_s = ramp_s;
        let t = check(&Scenario {
            model: Model {
                settings_off: Some(c[1]..c[1] + 2900),
                ..Model::default()
            },
            plan,
            ..Scenario::default()
        });
        let r = t.report();
        if ends {
            assert_failed_safe(&t, "shaker settings differ", "ramp 0.05 s");
        } else {
            assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
            assert_eq!(window_touches(r, c[1]..c[1] + 2900), None);
        }
    }
}

#[test]
fn a_run_started_late_on_a_landed_plant_lifts_off_then_excites() {
    // Five seconds of a landed plant's blocks before the start.
    let late = 500;
    let start = late as u64 * BLOCK_LEN as u64;
    let mut first_force = None;
    for driver in [Driver::Headless, Driver::ByHand] {
        let case = format!("{driver:?}");
        let t = check(&Scenario {
            driver,
            blocks_before_start: late,
            ..Scenario::default()
        });
        let r = t.report();
        assert_eq!(r.class, OutcomeClass::Strong, "{case}: {:?}", r.reason);
        assert_eq!(r.start_sample, start, "{case}");
        assert!(r.duration_s(SAMPLE_RATE_HZ) < (r.end_sample as f64 / SAMPLE_RATE_HZ) - 4.9);
        // The start levitates and sets the frequency; the excitation waits for the lift-off and
        // half a second of floating.
        let kinds = t.accepted();
        assert!(
            matches!(
                kinds[..3],
                [
                    CommandKind::Levitate { on: true },
                    CommandKind::SetFrequency { .. },
                    CommandKind::Cancellation { .. }
                ]
            ),
            "{case}: {kinds:?}"
        );
        let excitation = t
            .plant
            .log
            .iter()
            .find(|l| matches!(l.command.kind, CommandKind::Excitation { .. }))
            .unwrap();
        let lifted = t.plant.lifted_off_at().unwrap();
        assert!(lifted > start, "{case}");
        assert!(
            excitation.ack.effective_sample >= lifted + 5000,
            "{case}: excited at {} before lift-off at {lifted} plus 0.5 s",
            excitation.ack.effective_sample
        );
        assert!(r.stages[0].1.first_sample >= excitation.ack.effective_sample);
        assert_cancels(&t, REL_TOL, &case);
        first_force = t
            .plant
            .log
            .iter()
            .filter(|l| matches!(l.command.kind, CommandKind::Cancellation { amplitude_n, .. } if amplitude_n > 0.0))
            .map(|l| l.ack.effective_sample)
            .next();
    }
    // The headless driver that looks at one block before the start does the same on a plant
    // it has not seen before.
    let t = check(&Scenario {
        plan: TestPlan {
            observe_before_start: true,
            ..TestPlan::default()
        },
        driver: Driver::Headless,
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    assert_eq!(r.start_sample, BLOCK_LEN as u64);
    let excitation = t
        .plant
        .log
        .iter()
        .find(|l| matches!(l.command.kind, CommandKind::Excitation { .. }))
        .unwrap();
    assert!(excitation.ack.effective_sample >= t.plant.lifted_off_at().unwrap() + 5000);
    assert_cancels(&t, REL_TOL, "observed before the start");

    // Messages name plant time from the run's start.
    let lost = first_force.unwrap() + 500;
    let t = check(&Scenario {
        model: Model {
            levitation_lost_at: Some(lost),
            ..Model::default()
        },
        blocks_before_start: late,
        ..Scenario::default()
    });
    let want = format!(
        "levitation is off at stage identify 1/2 ({:.2} s after the start)",
        (lost - start) as f64 / SAMPLE_RATE_HZ
    );
    assert_failed_safe(&t, &want, "levitation lost late");
    // A housing that does not lift off within the allowance: no excitation was ever sent.
    let t = check(&Scenario {
        model: Model {
            lift_off_s: 10.0,
            ..Model::default()
        },
        blocks_before_start: late,
        driver: Driver::Headless,
        ..Scenario::default()
    });
    assert_failed_safe(
        &t,
        "the housing did not lift off within 3.0 s",
        "no lift-off",
    );
    assert!(
        !t.accepted()
            .iter()
            .any(|k| matches!(k, CommandKind::Excitation { .. })),
        "{:?}",
        t.accepted()
    );
    let r = t.report();
    let waited_s = r.duration_s(SAMPLE_RATE_HZ);
    assert!((3.0..3.05).contains(&waited_s), "{waited_s}");
}

#[test]
fn the_lift_off_is_a_part_of_settle_with_its_own_label() {
    let info = plant_info(1);
    let plan = TestPlan::default();
    let cfg = plan.sequence_config(point(), HOUSING_MASS_KG, SHAKER_LIMIT_N, Mode::Auto);
    let mut plant = Synthetic::new(Model::default());
    let mut seq = Sequence::new(cfg, &info).unwrap();
    let mut block = SampleBlock::empty();
    plant.next_block(&mut block, Duration::ZERO).unwrap();
    seq.block(&block);
    let cmds = seq.action(Action::Start);
    assert!(
        !cmds
            .iter()
            .any(|k| matches!(k, CommandKind::Excitation { .. })),
        "{cmds:?}"
    );
    assert_eq!(seq.stage(), Stage::Settle);
    assert!(seq.lifting_off());
    assert_eq!(seq.stage_label(), "lift-off");
}

#[test]
fn a_window_with_a_coil_current_at_its_limit_is_measured_again() {
    let c = default_cancellation_samples();
    // A coil current is at its limit for 0.2 s of the first identification.
    let sat = c[1] + 600..c[1] + 2600;
    let t = check(&Scenario {
        model: Model {
            saturated: Some(sat.clone()),
            ..Model::default()
        },
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    assert_eq!(
        window_touches(r, sat.start..sat.end + BLOCK_LEN as u64),
        None
    );
    assert_cancels(&t, REL_TOL, "saturated for a while");

    // A current that stays at its limit ends the run, naming the flag.
    let t = check(&Scenario {
        model: Model {
            saturated: Some(c[1] + 600..u64::MAX),
            ..Model::default()
        },
        driver: Driver::Headless,
        ..Scenario::default()
    });
    assert_failed_safe(
        &t,
        "no measurement at stage identify 1/2 for 10 windows",
        "saturated for good",
    );
    let reason = t.report().reason.clone().unwrap();
    assert!(
        reason.ends_with("a coil current is at its amplifier's limit (current-saturated)"),
        "{reason}"
    );
    assert_eq!(window_touches(t.report(), c[1] + 600..u64::MAX), None);
}

/// A plant whose last commander left carries `WATCHDOG_TRIPPED` until the next command: the
/// blocks computed before the start's commands took effect still say so, and do not end the
/// run; a trip after them does.
#[test]
fn a_trip_from_before_the_start_does_not_end_the_run() {
    let info = plant_info(1);
    let cfg = TestPlan::default().sequence_config(
        point(),
        info.limits.housing_mass_kg,
        info.limits.shaker_force_n,
        Mode::Auto,
    );
    let mut seq = Sequence::new(cfg, &info).unwrap();
    let mut b = SampleBlock::empty();
    b.header.sample_rate_hz = SAMPLE_RATE_HZ;
    b.header.flags = StatusFlags(StatusFlags::LEVITATING | StatusFlags::WATCHDOG_TRIPPED);
    b.header.first_sample = 0;
    assert!(seq.block(&b).is_empty());
    assert!(!seq.action(Action::Start).is_empty());
    // The commands take effect three blocks on (a plant process computes ahead).
    let len = BLOCK_LEN as u64;
    seq.commands_effective(4 * len);
    for k in 1..4 {
        b.header.first_sample = k * len;
        assert!(seq.block(&b).is_empty(), "block {k}");
        assert!(!seq.finished(), "block {k}: {:?}", seq.report());
    }
    b.header.first_sample = 4 * len;
    assert_eq!(seq.block(&b), vec![CommandKind::AllStop]);
    let reason = seq.report().unwrap().reason.clone().unwrap();
    assert!(reason.contains("command watchdog"), "{reason}");
}

/// A controller restart behind a bridge (`CONTROLLER_RESTARTED`) during a run ends it as a
/// failure that names it, with an all-stop and nothing else.
#[test]
fn a_controller_restart_during_a_run_ends_it() {
    let info = plant_info(1);
    let cfg = TestPlan::default().sequence_config(
        point(),
        info.limits.housing_mass_kg,
        info.limits.shaker_force_n,
        Mode::Auto,
    );
    let mut seq = Sequence::new(cfg, &info).unwrap();
    let mut b = SampleBlock::empty();
    b.header.sample_rate_hz = SAMPLE_RATE_HZ;
    b.header.flags = StatusFlags(StatusFlags::LEVITATING);
    b.header.first_sample = 0;
    assert!(seq.block(&b).is_empty());
    assert!(!seq.action(Action::Start).is_empty());
    let len = BLOCK_LEN as u64;
    seq.commands_effective(len);
    b.header.first_sample = len;
    assert!(seq.block(&b).is_empty());
    assert!(!seq.finished());
    b.header.first_sample = 2 * len;
    b.header.flags = StatusFlags(
        StatusFlags::LEVITATING | StatusFlags::GAP_BEFORE | StatusFlags::CONTROLLER_RESTARTED,
    );
    assert_eq!(seq.block(&b), vec![CommandKind::AllStop]);
    let reason = seq.report().unwrap().reason.clone().unwrap();
    assert!(reason.contains("controller restarted"), "{reason}");
}

/// The thesis's procedure as `profiles/procedures/thesis.toml` gives it with Table 2's
/// accelerometer noise (the root crate's `procedure` tests check that the profile gives this).
fn thesis_procedure(stop_m_s2: f64) -> Procedure {
    Procedure {
        name: "thesis".into(),
        influence_update: InfluenceUpdate::Fixed,
        identification: Identification::Real,
        stop: StopRule::Absolute {
            accel_m_s2: stop_m_s2,
        },
        max_iterations: 7,
        max_attempts: 2,
        classes: ClassRule::Thesis,
        staging: None,
    }
}

/// |x| of every adaptation stage of a run, in order, in m/s².
fn adapt_norms(t: &Trace) -> Vec<f64> {
    let outcome = t.report().outcome.as_ref().expect("an outcome");
    outcome
        .history
        .iter()
        .filter(|s| s.kind == StageKind::Adapt)
        .map(|s| s.x.norm())
        .collect()
}

#[test]
fn the_thesis_procedure_with_an_exact_influence_converges_in_one_step() {
    // Noise-free and linear, the test forces identify T̂ = T exactly (eq. 4.27), so the first
    // step u = −T̂⁻¹ x0 (eq. 4.30) cancels x0 = G F = 0.1 · 200 = 20 m/s² to the settle
    // residual, far below the stop at 0.005 m/s².
    let t = check(&Scenario {
        model: Model {
            noise_rms_m_s2: 0.0,
            transient_s: 0.02,
            ..Model::default()
        },
        plan: TestPlan {
            procedure: thesis_procedure(0.005),
            ..TestPlan::default()
        },
        ..Scenario::default()
    });
    let r = t.report();
    assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
    let outcome = r.outcome.as_ref().unwrap();
    assert_eq!((outcome.iterations, outcome.attempts), (1, 1));
    assert_eq!(outcome.reason, None);
    assert!(outcome.accel_m_s2 <= 0.005, "{}", outcome.accel_m_s2);
    assert_cancels(&t, 1e-6, "thesis procedure, exact T̂");
}

#[test]
fn the_complex_identification_measures_one_test_force_and_converges_in_one_step() {
    // The synthetic plant is complex-linear (x = G u + x0 per phasor), so one test force
    // identifies T̂ = T exactly, and the first step cancels x0 as the two of eq. 4.24-4.27 do.
    for identification in [Identification::Real, Identification::Complex] {
        let mut procedure = thesis_procedure(0.005);
        procedure.identification = identification;
        let t = check(&Scenario {
            model: Model {
                noise_rms_m_s2: 0.0,
                transient_s: 0.02,
                ..Model::default()
            },
            plan: TestPlan {
                procedure,
                ..TestPlan::default()
            },
            ..Scenario::default()
        });
        let r = t.report();
        assert_eq!(r.class, OutcomeClass::Strong, "{:?}", r.reason);
        let tests = identification.test_forces(1) as u32;
        let identify: Vec<Stage> = r
            .stages
            .iter()
            .map(|(s, _)| *s)
            .filter(|s| matches!(s, Stage::Identify { .. }))
            .collect();
        let want: Vec<Stage> = (1..=tests)
            .map(|step| Stage::Identify { step, of: tests })
            .collect();
        assert_eq!(identify, want, "{identification:?}");
        assert_eq!(r.outcome.as_ref().unwrap().iterations, 1);
        assert_cancels(&t, 1e-6, "complex identification");
    }
}

#[test]
fn the_thesis_procedure_with_an_influence_error_contracts_by_one_minus_t_over_t_hat() {
    // The test forces (cancellation commands 2 and 3) see T; from the first adaptation
    // (command 4) on the plant's influence is r·T, so the fixed T̂ = T is off and each step
    // multiplies x by 1 − r·T/T̂ = 1 − r (eq. 4.30 on a complex scalar): |x_k| = |1 − r|^k |x0|.
    let t_phasor = Phasor::from_polar(0.08, (-30.0_f64).to_radians());
    let x0_m_s2 = 20.0;
    for (r, stop_m_s2, iterations, reason) in [
        // |1 − r| = 0.1: 2, 0.2, 0.02, 0.002 m/s²; the 4th is the first at or below 0.005.
        (Phasor::new(0.9, 0.0), 0.005, 4, None),
        // |1 − r| ≈ 0.417: 20 · 0.417⁷ = 0.043 m/s² > 0.005 at the limit of 7 iterations.
        (
            Phasor::from_polar(0.7, 20.0_f64.to_radians()),
            0.005,
            7,
            Some("iteration limit '7' reached"),
        ),
    ] {
        let factor = (Phasor::new(1.0, 0.0) - r).norm();
        let model = Model {
            noise_rms_m_s2: 0.0,
            transient_s: 0.02,
            influence_change: Some((4, vec![t_phasor * r])),
            ..Model::default()
        };
        let t = check(&Scenario {
            model: model.clone(),
            plan: TestPlan {
                procedure: thesis_procedure(stop_m_s2),
                ..TestPlan::default()
            },
            ..Scenario::default()
        });
        let report = t.report();
        let outcome = report.outcome.as_ref().unwrap();
        assert_eq!(report.class, OutcomeClass::Strong, "{:?}", report.reason);
        assert_eq!(outcome.iterations, iterations, "|1 − r| = {factor}");
        assert_eq!(outcome.reason.as_deref(), reason);
        let norms = adapt_norms(&t);
        assert_eq!(norms.len(), iterations as usize);
        for (k, norm) in norms.iter().enumerate() {
            let want = x0_m_s2 * factor.powi(k as i32 + 1);
            assert!(
                (norm - want).abs() <= 1e-4 * want + 1e-6,
                "iteration {}: |x| {norm} against the closed form {want}",
                k + 1
            );
        }
        // The ALC procedure's secant update learns r·T from the first step and gets there in
        // fewer iterations.
        let alc = check(&Scenario {
            model,
            ..Scenario::default()
        });
        let alc_iterations = alc.report().outcome.as_ref().unwrap().iterations;
        assert!(alc_iterations < iterations, "{alc_iterations}");
    }
}
