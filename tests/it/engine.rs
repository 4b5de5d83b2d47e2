//! The test engine end to end on the in-process simulated rig (issue 3).

use alc::in_process::run_identification;
use alc_engine::record::{ResultClass, RunRecord, RunSpec};
use alc_engine::run::TestPlan;
use alc_plant::{Command, CommandKind, Plant, SampleBlock};
use nalgebra::Complex;
use std::time::Duration;

use crate::common::*;

fn spec(bearing: &str, w: f64, amp: f64, seed: Option<u64>) -> RunSpec {
    RunSpec {
        bearing: bearing.into(),
        freq_rad_s: w,
        excitation_n: amp,
        excitation_phase_deg: 0.0,
        static_n: 175.0,
        error_seed: seed,
    }
}

/// H(ω) = (k + jωc) / (k + jωc − m_r ω²): the bearing force per excitation on a still housing.
fn held_gain(k: f64, c: f64, m: f64, w: f64) -> Complex<f64> {
    let num = Complex::new(k, w * c);
    num / (num - m * w * w)
}

#[test]
fn ideal_identification_is_exact_at_every_thesis_point() {
    use alc_sim::profile::Rejection;
    for (bearing, rejection) in [
        ("soft", Rejection::Notch),
        ("stiff", Rejection::Notch),
        ("soft", Rejection::ForceFree),
        ("stiff", Rejection::ForceFree),
    ] {
        let m = model_with(bearing, false, rejection);
        let (k, c, mr) = (
            m.bearing.kzz_n_m(),
            m.bearing.czz_n_s_m(),
            m.rig.rotor.mass_kg,
        );
        let limit = m.rig.shaker_force_limit_n;
        // With the force-free rejection the magnets leave the housing free at ω:
        // in the uncontrolled stage rotor and housing move as one free body, F / ((m_r + m_h)
        // ω²), and beyond the housing's travel to the bars (nominal gap less the bars'
        // clearance) the run ends in a touchdown (350 N at 120 rad/s: 0.56 mm against 0.35 mm).
        let mass = m.rig.rotor.mass_kg + m.rig.housing.mass_kg;
        let travel = m.rig.magnets.nominal_gap_m - m.rig.touchdown.clearance_m;
        for w in THESIS_FREQS {
            for amp in [50.0, 350.0] {
                let r = run_identification(&m, &spec(bearing, w, amp, None), &TestPlan::default())
                    .unwrap();
                let closed = -amp * held_gain(k, c, mr, w);
                let case = format!("{bearing} {} {w} rad/s {amp} N", rejection.name());
                if closed.norm() > limit {
                    assert_eq!(r.result, ResultClass::Failure, "{case}");
                    let reason = r.reason.clone().unwrap_or_default();
                    assert!(reason.contains("shaker limit"), "{case}: {reason}");
                    continue;
                }
                if rejection == Rejection::ForceFree && amp / (mass * w * w) > travel {
                    assert_eq!(r.result, ResultClass::Failure, "{case}");
                    let reason = r.reason.clone().unwrap_or_default();
                    assert!(reason.contains("touched down"), "{case}: {reason}");
                    continue;
                }
                assert_eq!(r.result, ResultClass::Strong, "{case}: {:?}", r.reason);
                let e = r.error.unwrap();
                assert!(
                    e.amplitude_pct.abs() < 1e-4,
                    "{case}: amplitude error {} %",
                    e.amplitude_pct
                );
                assert!(
                    e.phase_deg.abs() < 1e-4,
                    "{case}: phase error {} deg",
                    e.phase_deg
                );
                let t = r.true_force.unwrap();
                let truth = Complex::from_polar(t.amplitude_n, t.phase_deg.to_radians());
                assert!(
                    (truth - closed).norm() < 1e-6 * closed.norm(),
                    "{case}: truth {truth} vs closed form {closed}"
                );
                let kc = r.coefficients.unwrap();
                let ks = (kc.stiffness_n_m - k) / k;
                let cs = (kc.damping_n_s_m - c) / c;
                assert!(ks.abs() < 1e-6, "{case}: stiffness error {ks:e}");
                assert!(cs.abs() < 1e-2, "{case}: damping error {cs:e}");
            }
        }
    }
}

/// Issue 16 item 4, the drill: with the force-free rejection as the pre-flight designs it (at the
/// nominal gaps), these Table 2 realizations of soft 120 rad/s at the campaign's compensated
/// 65 N touched down as the lift-off allowance ended (8 of a 20-run cell): their gap sensors'
/// offsets hold the housing where the estimate's slopes are off and the magnets still push at ω
/// (`alc-sim`'s `operating_point` test). Carried to each rig's operating point, the rejection
/// lets every one of them identify the force.
#[test]
fn the_force_free_rejection_at_the_operating_point_survives_the_gap_sensor_offsets() {
    let m = model_with("soft", true, alc_sim::profile::Rejection::ForceFree);
    let list =
        std::fs::read_to_string(profiles().join("../tests/data/force-free-offset-seeds.txt"))
            .expect("seed list");
    let seeds: Vec<u64> = list
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.trim().parse().expect("a seed"))
        .collect();
    assert_eq!(seeds.len(), 8);
    for seed in seeds {
        let r = run_identification(
            &m,
            &spec("soft", 120.0, 64.9991548955805, Some(seed)),
            &TestPlan::default(),
        )
        .unwrap();
        assert_eq!(r.result, ResultClass::Strong, "seed {seed}: {:?}", r.reason);
        let e = r.error.unwrap();
        assert!(e.amplitude_pct.abs() < 0.1, "seed {seed}: {e:?}");
    }
}

/// A simulated rig that keeps, per gap sensor, the smallest and largest reading of a run.
struct Watched {
    rig: alc_sim::SimRig,
    low_m: [f64; 4],
    high_m: [f64; 4],
}

impl Plant for Watched {
    fn describe(&self) -> &alc_plant::PlantInfo {
        self.rig.describe()
    }
    fn command(&mut self, command: Command) -> Result<alc_plant::Ack, alc_plant::PlantError> {
        self.rig.command(command)
    }
    fn next_block(
        &mut self,
        out: &mut SampleBlock,
        timeout: Duration,
    ) -> Result<(), alc_plant::PlantError> {
        self.rig.next_block(out, timeout)?;
        for (i, gap) in out.gap_m.iter().enumerate() {
            for &g in gap {
                self.low_m[i] = self.low_m[i].min(g);
                self.high_m[i] = self.high_m[i].max(g);
            }
        }
        Ok(())
    }
}

/// One run on a fresh in-process rig, and the largest half peak-to-peak of a gap sensor's
/// readings over it (the housing's largest excursion at a sensor), in metres.
fn watched_run(
    m: &std::sync::Arc<alc_sim::RigModel>,
    s: &RunSpec,
    plan: &TestPlan,
) -> (RunRecord, f64) {
    let mut plant = Watched {
        rig: alc::in_process::new_rig(m).unwrap(),
        low_m: [f64::INFINITY; 4],
        high_m: [f64::NEG_INFINITY; 4],
    };
    let mut link = alc_engine::link::CommandLink::new();
    alc_engine::run::apply_errors(&mut plant, s, &mut link).unwrap();
    let r =
        alc_engine::run::run_on_plant(&mut plant, s, plan, &mut link, std::time::Instant::now())
            .unwrap();
    let swing_m = (0..4)
        .map(|i| 0.5 * (plant.high_m[i] - plant.low_m[i]))
        .fold(0.0, f64::max);
    (r, swing_m)
}

/// `alc-strict` as shipped (staged) and without its `[staging]` section.
fn strict_plans() -> (TestPlan, TestPlan) {
    let staged = alc::procedure::ProcedureProfile::by_name("alc-strict")
        .unwrap()
        .test_plan(None, 1.0);
    let mut unstaged = staged.clone();
    unstaged.procedure.staging = None;
    (staged, unstaged)
}

/// Issue 16 item 5, the drill: with the force-free rejection the housing is free at ω, and at
/// 350 N and 120 rad/s rotor and housing move as one free body, 0.56 mm against 0.35 mm of
/// travel to the bars: every run of the force-free campaign's cell touched down in the settle
/// stage (this one, seed 14345103645500629673, is its run 0 on the stiff bearing). Staged, the
/// uncontrolled and identification stages run at the fraction that keeps the uncontrolled
/// excursion within the procedure's 50 um, the adaptive iterations at the full 350 N with the
/// cancellation predicted for it, and the run is strong: no gap sensor swings by more than the
/// travel budget with the test forces' half (75 um), and the force error is the campaign's
/// (0.0007 % here).
#[test]
fn a_staged_run_keeps_the_free_housing_within_its_travel_and_identifies_the_force() {
    let m = model_with("stiff", true, alc_sim::profile::Rejection::ForceFree);
    let (staged, unstaged) = strict_plans();
    let budget_m = staged.procedure.staging.unwrap().uncontrolled_travel_m;
    let s = spec("stiff", 120.0, 350.0, Some(14345103645500629673));
    let (before, swing_before_m) = watched_run(&m, &s, &unstaged);
    assert_eq!(before.result, ResultClass::Failure);
    let reason = before.reason.unwrap_or_default();
    assert!(reason.contains("touched down at stage settle"), "{reason}");
    let travel_m = m.rig.magnets.nominal_gap_m - m.rig.touchdown.clearance_m;
    assert!(swing_before_m > travel_m, "{swing_before_m}");
    let (after, swing_m) = watched_run(&m, &s, &staged);
    assert_eq!(after.result, ResultClass::Strong, "{:?}", after.reason);
    println!("swing unstaged {swing_before_m:e} m, staged {swing_m:e} m");
    assert!(swing_m < 1.5 * budget_m, "{swing_m}");
    let e = after.error.unwrap();
    assert!(
        e.amplitude_pct.abs() < 0.01 && e.phase_deg.abs() < 0.01,
        "{e:?}"
    );
    // The record says at which excitation each stage ran: the uncontrolled and identification
    // stages at the staged fraction, measured there (|x| about the budget times ω²), the
    // adaptive ones at the full excitation.
    let f = after.stages[0].excitation_fraction;
    assert!(f > 0.05 && f < 0.1, "{f}");
    for st in &after.stages {
        let want = match st.stage {
            alc_engine::record::StageName::Adapt => 1.0,
            _ => f,
        };
        assert_eq!(st.excitation_fraction, want, "{st:?}");
    }
    let x0 = after.stages[0].x[0].hypot(after.stages[0].x[1]);
    assert!(x0 / (120.0 * 120.0) < budget_m, "{x0}");
}

/// The staging is exact in the linear sense: on ideal sensors, stiff at 205 rad/s and 350 N
/// (a free-body excursion of 0.19 mm, within the travel without Table 2's offsets) the staged
/// run, whose uncontrolled and identification stages ran at about a quarter of the excitation,
/// identifies the force as exactly as the run at the full excitation throughout.
#[test]
fn a_staged_run_identifies_the_force_as_exactly_as_an_unstaged_one() {
    let m = model_with("stiff", false, alc_sim::profile::Rejection::ForceFree);
    let (staged, unstaged) = strict_plans();
    let s = spec("stiff", 205.0, 350.0, None);
    let (full, _) = watched_run(&m, &s, &unstaged);
    let (part, _) = watched_run(&m, &s, &staged);
    for r in [&full, &part] {
        assert_eq!(r.result, ResultClass::Strong, "{:?}", r.reason);
    }
    let f = part.stages[0].excitation_fraction;
    assert!(f < 0.5, "{f}");
    assert!(full.stages.iter().all(|s| s.excitation_fraction == 1.0));
    let (a, b) = (full.error.unwrap(), part.error.unwrap());
    println!("unstaged {a:?}, staged at {f}: {b:?}");
    for e in [a, b] {
        assert!(
            e.amplitude_pct.abs() < 1e-4 && e.phase_deg.abs() < 1e-4,
            "{e:?}"
        );
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[test]
fn table2_errors_keep_the_median_error_within_the_thesis_target() {
    let m = model("soft", true);
    let runs: Vec<RunRecord> = (0..20)
        .map(|seed| {
            run_identification(
                &m,
                &spec("soft", 650.0, 350.0, Some(1000 + seed)),
                &TestPlan::default(),
            )
            .unwrap()
        })
        .collect();
    let ok: Vec<&RunRecord> = runs
        .iter()
        .filter(|r| r.result != ResultClass::Failure)
        .collect();
    for r in &runs {
        assert!(
            r.error.is_some() || r.result == ResultClass::Failure,
            "{r:?}"
        );
    }
    let amp = median(
        ok.iter()
            .map(|r| r.error.unwrap().amplitude_pct.abs())
            .collect(),
    );
    let ph = median(
        ok.iter()
            .map(|r| r.error.unwrap().phase_deg.abs())
            .collect(),
    );
    println!(
        "median |amplitude error| {amp:.4} %, |phase error| {ph:.4} deg, {} of 20 not failed",
        ok.len()
    );
    assert_eq!(ok.len(), 20, "{} failures", 20 - ok.len());
    assert!(amp < 1.0 && ph < 1.0, "medians {amp} % {ph} deg");
}

#[test]
fn the_same_seed_gives_the_same_record() {
    let m = model("stiff", true);
    let s = spec("stiff", 1280.0, 350.0, Some(7));
    let mut a = run_identification(&m, &s, &TestPlan::default()).unwrap();
    let mut b = run_identification(&m, &s, &TestPlan::default()).unwrap();
    a.wall_s = 0.0;
    b.wall_s = 0.0;
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn a_refused_excitation_is_a_failure_with_the_reason() {
    let m = model("soft", false);
    let r =
        run_identification(&m, &spec("soft", 650.0, 1000.0, None), &TestPlan::default()).unwrap();
    assert_eq!(r.result, ResultClass::Failure);
    assert!(r.reason.unwrap().contains("shaker limit"));
}

#[test]
fn the_plant_refuses_a_frequency_outside_its_range() {
    let m = model("soft", false);
    let mut rig: alc_sim::SimRig =
        alc_sim::SimRig::new(m, "t", alc_sim::Start::Levitating).unwrap();
    let ack = rig
        .command(Command {
            id: 1,
            kind: CommandKind::SetFrequency { freq_rad_s: -3.0 },
        })
        .unwrap();
    assert!(!ack.accepted && ack.reason().contains("test frequency"));
    let mut b = SampleBlock::empty();
    rig.next_block(&mut b, Duration::ZERO).unwrap();
    assert_eq!(b.header.last_command_id, 0);
}

/// A sequence on a fresh in-process rig at 650 rad/s / 350 N in `mode`.
fn sequence_on_rig(
    mode: alc_engine::sequence::Mode,
) -> (alc_sim::SimRig, alc_engine::sequence::Sequence) {
    let m = model("soft", false);
    let rig: alc_sim::SimRig = alc_sim::SimRig::new(m, "t", alc_sim::Start::Levitating).unwrap();
    let info = rig.describe().clone();
    let point = alc_engine::sequence::TestPoint {
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: 175.0,
    };
    let cfg = TestPlan::default().sequence_config(
        point,
        info.limits.housing_mass_kg,
        info.limits.shaker_force_n,
        mode,
    );
    (
        rig,
        alc_engine::sequence::Sequence::new(cfg, &info).unwrap(),
    )
}

/// Sends commands to the rig and tells the sequence where they took effect.
fn apply(
    rig: &mut alc_sim::SimRig,
    seq: &mut alc_engine::sequence::Sequence,
    id: &mut u64,
    cmds: Vec<CommandKind>,
) {
    for kind in cmds {
        *id += 1;
        let ack = rig.command(Command { id: *id, kind }).unwrap();
        assert!(ack.accepted, "{kind:?}: {}", ack.reason());
        seq.commands_effective(ack.effective_sample);
    }
}

#[test]
fn in_manual_mode_the_sequence_stops_after_every_stage_until_next() {
    use alc_engine::sequence::{Action, Mode, Stage};
    let (mut rig, mut seq) = sequence_on_rig(Mode::Manual);
    let mut id = 0;
    let mut b = SampleBlock::empty();
    let cmds = seq.action(Action::Start);
    apply(&mut rig, &mut seq, &mut id, cmds);
    let mut seen = Vec::new();
    while !seq.finished() {
        rig.next_block(&mut b, Duration::ZERO).unwrap();
        let cmds = seq.block(&b);
        apply(&mut rig, &mut seq, &mut id, cmds);
        if seq.holding() {
            let stage = seq.stage();
            seen.push(stage);
            // Held: a second of blocks changes nothing and asks for nothing.
            for _ in 0..100 {
                rig.next_block(&mut b, Duration::ZERO).unwrap();
                assert!(
                    seq.block(&b).is_empty(),
                    "commands while holding at {stage:?}"
                );
                assert_eq!(seq.stage(), stage);
            }
            let cmds = seq.action(Action::Next);
            apply(&mut rig, &mut seq, &mut id, cmds);
        }
        assert!(seen.len() < 40, "no end: {seen:?}");
    }
    assert_eq!(seq.stage(), Stage::Report);
    assert!(
        matches!(seen[0], Stage::Settle) && matches!(seen[1], Stage::Uncontrolled),
        "{seen:?}"
    );
    assert!(
        seen.iter()
            .filter(|s| matches!(s, Stage::Identify { .. }))
            .count()
            == 2,
        "{seen:?}"
    );
    assert!(
        seen.iter().any(|s| matches!(s, Stage::Adapt { .. })),
        "{seen:?}"
    );
    assert_eq!(
        seq.report().unwrap().class,
        alc_engine::adaptive::OutcomeClass::Strong
    );
}

#[test]
fn an_abort_at_any_stage_yields_an_all_stop() {
    use alc_engine::sequence::{Action, Mode, Stage};
    // Walk a manual run and abort a fresh copy of it at each stage it reaches.
    let (mut rig, mut seq) = sequence_on_rig(Mode::Manual);
    let mut id = 0;
    let mut b = SampleBlock::empty();
    let cmds = seq.action(Action::Start);
    apply(&mut rig, &mut seq, &mut id, cmds);
    let mut aborted_at = Vec::new();
    while !seq.finished() {
        rig.next_block(&mut b, Duration::ZERO).unwrap();
        let cmds = seq.block(&b);
        apply(&mut rig, &mut seq, &mut id, cmds);
        let mut copy = seq.clone();
        let stop = copy.action(Action::Abort);
        assert_eq!(stop, vec![CommandKind::AllStop], "at {:?}", seq.stage());
        if !seq.finished() {
            assert_eq!(copy.stage(), Stage::Aborted);
        }
        if !aborted_at.contains(&seq.stage()) {
            aborted_at.push(seq.stage());
        }
        if seq.holding() {
            let cmds = seq.action(Action::Next);
            apply(&mut rig, &mut seq, &mut id, cmds);
        }
    }
    assert!(aborted_at.len() >= 5, "{aborted_at:?}");
    // Even after the report, all-stop is always available.
    assert_eq!(seq.action(Action::Abort), vec![CommandKind::AllStop]);
}

/// `alc run --freq-rad-s 20000` used to pass the CLI and fail later as a refused run: the CLI
/// now checks the test point against the plant's limits, before anything moves (issue 11).
#[test]
fn the_cli_refuses_a_test_point_outside_the_plants_limits_before_any_command() {
    for (args, needle) in [
        (
            ["--freq-rad-s", "20000", "--force-n", "350"],
            "outside the plant's range 10 to 15708 rad/s",
        ),
        (
            ["--freq-rad-s", "650", "--force-n", "1000"],
            "exceeds the shaker limit",
        ),
        (
            ["--freq-rad-s", "NaN", "--force-n", "350"],
            "not a finite number",
        ),
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
            .arg("run")
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(err.contains("the test point is refused"), "{err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?} printed a result");
    }
}
