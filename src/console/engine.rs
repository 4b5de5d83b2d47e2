//! The engine side of the console: the [`Sequence`] fed with every block, its commands sent
//! with their acknowledgements fed back, and the block summaries and engine views that go to
//! the screen.
//!
//! It runs on the plant thread, beside the `IpcPlant`, so that no block is ever lost to the
//! sequence even when the screen is slow; the screen gets summaries and may drop some. It takes
//! any `&mut dyn Plant`, so a test drives it on the in-process simulation. It knows nothing of
//! terminals and does not read the clock (the arrival time is given).

use alc_plant::{
    BLOCK_LEN, CANCELLATION, COIL_CHANNELS, CommandKind, EXCITATION, GAP_CHANNELS, Plant,
    PlantError, PlantInfo, SampleBlock,
};
use nalgebra::DMatrix;

use super::app::Msg;
use super::summary::{BlockSummary, EngineView, ForceView, InfluenceView};
use alc_engine::link::CommandLink;
use alc_engine::measure::{SyncBank, SyncWindow};
use alc_engine::record::RunRecord;
use alc_engine::run::TestPlan;
use alc_engine::sequence::{AbortCause, Action, Mode, Sequence, SequenceError, Stage, TestPoint};

/// The synchronous amplitude of the first accelerometer over consecutive windows of whole
/// periods (each window is fitted when it is full, then the next one starts).
#[derive(Debug, Clone)]
pub struct SyncTracker {
    freq_rad_s: f64,
    window: u64,
    bank: Option<SyncBank>,
}

impl SyncTracker {
    pub fn new() -> Self {
        SyncTracker {
            freq_rad_s: 0.0,
            window: 0,
            bank: None,
        }
    }

    /// Feeds a block at `freq_rad_s`; the amplitude when a window closed.
    pub fn feed(&mut self, b: &SampleBlock, freq_rad_s: f64) -> Option<f64> {
        let rate = b.header.sample_rate_hz;
        if freq_rad_s != self.freq_rad_s || self.bank.is_none() {
            self.freq_rad_s = freq_rad_s;
            self.window = SyncWindow::default().length(freq_rad_s, rate).ok()?.samples;
            self.bank = SyncBank::try_new(freq_rad_s, rate, 1).ok();
        }
        let bank = self.bank.as_mut()?;
        let chan = &b.accel_m_s2[0];
        if chan.iter().any(|x| !x.is_finite()) {
            bank.reset();
            return None;
        }
        let mut out = None;
        let mut offset = 0usize;
        while offset < BLOCK_LEN {
            let take = ((self.window - bank.samples()) as usize).min(BLOCK_LEN - offset);
            let _ = bank.feed_block(
                b.header.first_sample + offset as u64,
                &[&chan[offset..offset + take]],
            );
            offset += take;
            if bank.samples() >= self.window {
                out = bank.fit(0).ok().map(|f| f.phasor.norm());
                bank.reset();
            }
        }
        out
    }
}

impl Default for SyncTracker {
    fn default() -> Self {
        SyncTracker::new()
    }
}

/// The summary of a block for the screen.
pub fn summarize(
    b: &SampleBlock,
    accelerometers: usize,
    arrived_ms: u64,
    sync: Option<f64>,
    lease: bool,
) -> BlockSummary {
    let mean = |c: &[f64; BLOCK_LEN]| c.iter().sum::<f64>() / BLOCK_LEN as f64;
    let min = |c: &[f64; BLOCK_LEN]| c.iter().copied().fold(f64::INFINITY, f64::min);
    let peak = |c: &[f64; BLOCK_LEN]| c.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut gap_m = [f64::NAN; GAP_CHANNELS];
    let mut gap_min_m = [f64::NAN; GAP_CHANNELS];
    for k in 0..GAP_CHANNELS {
        gap_m[k] = mean(&b.gap_m[k]);
        gap_min_m[k] = min(&b.gap_m[k]);
    }
    let mut coil_a = [f64::NAN; COIL_CHANNELS];
    let mut coil_peak_a = [f64::NAN; COIL_CHANNELS];
    for k in 0..COIL_CHANNELS {
        coil_a[k] = mean(&b.coil_current_a[k]);
        coil_peak_a[k] = peak(&b.coil_current_a[k]);
    }
    let accel_peak_m_s2 = b.accel_m_s2[..accelerometers.clamp(1, 4)]
        .iter()
        .map(peak)
        .fold(0.0, f64::max);
    let shaker_peak_n =
        peak(&b.shaker_force_n[EXCITATION]).max(peak(&b.shaker_force_n[CANCELLATION]));
    BlockSummary {
        arrived_ms,
        seq: b.header.seq,
        first_sample: b.header.first_sample,
        sample_rate_hz: b.header.sample_rate_hz,
        flags: b.header.flags,
        settings: b.header.settings,
        gap_m,
        gap_min_m,
        coil_a,
        coil_peak_a,
        accel_m_s2: b.accel_m_s2[0].to_vec(),
        accel_peak_m_s2,
        shaker_peak_n,
        sync_accel_m_s2: sync,
        lease,
        dropped: 0,
    }
}

/// The screen's view of a 2n×2m real influence matrix.
pub fn influence_view(t: &DMatrix<f64>) -> InfluenceView {
    let sv = t.clone().singular_values();
    let max = sv.iter().copied().fold(0.0, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    // The complex gain of shaker 1 on sensor 1: the 2×2 block [[re, −im], [im, re]], projected
    // onto that form when the estimate is not exactly of it.
    let (re, im) = if t.nrows() >= 2 && t.ncols() >= 2 {
        (0.5 * (t[(0, 0)] + t[(1, 1)]), 0.5 * (t[(1, 0)] - t[(0, 1)]))
    } else {
        (f64::NAN, f64::NAN)
    };
    InfluenceView {
        rows: (0..t.nrows())
            .map(|r| t.row(r).iter().copied().collect())
            .collect(),
        condition: if min > 0.0 { max / min } else { f64::INFINITY },
        gain_abs: re.hypot(im),
        gain_deg: im.atan2(re).to_degrees(),
    }
}

/// The engine of one plant connection.
pub struct EngineCore {
    seq: Sequence,
    info: PlantInfo,
    link: CommandLink,
    sync: SyncTracker,
    last_view: Option<EngineView>,
    /// Runs that ended, for the shell to save and show ([`EngineCore::take_finished`]).
    finished: Vec<FinishedRun>,
    /// The operator started a run whose report has not been made a record yet (a refusal
    /// between runs also makes the sequence report a failure, but that is no run).
    started: bool,
    /// The sequence's current report has been made a record already.
    reported: bool,
    /// Arrival of the run's first block and of the last block, in console milliseconds (the
    /// run's wall time; the engine reads no clock).
    run_started_ms: Option<u64>,
    last_ms: u64,
}

/// A run that ended: its record, and whether it was aborted (the operator, an alarm, the
/// plant) rather than reaching its report.
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedRun {
    pub record: RunRecord,
    pub aborted: bool,
}

/// The bearing of a record whose plant does not say (the shell names it when it knows).
pub const UNKNOWN_BEARING: &str = "unknown";

/// A short name of a command for the event log.
pub fn command_label(kind: &CommandKind) -> String {
    match kind {
        CommandKind::Levitate { on } => format!("levitate {}", if *on { "on" } else { "off" }),
        CommandKind::SetFrequency { freq_rad_s } => format!("frequency {freq_rad_s:.0} rad/s"),
        CommandKind::Excitation {
            amplitude_n,
            phase_deg,
            static_n,
        } => format!("excitation {amplitude_n:.1} N {phase_deg:+.1}° static {static_n:.0} N"),
        CommandKind::Cancellation {
            amplitude_n,
            phase_deg,
        } => format!("cancellation {amplitude_n:.2} N {phase_deg:+.2}°"),
        CommandKind::AllStop => "all-stop".into(),
        CommandKind::Heartbeat => "heartbeat".into(),
        CommandKind::ErrorSeed { seed } => format!("error seed {seed}"),
        CommandKind::ErrorValues { .. } => "error values".into(),
        CommandKind::Reset => "reset".into(),
    }
}

impl EngineCore {
    /// The engine of a connection to the plant `info` describes; the test point and mode
    /// must suit that plant.
    pub fn new(info: &PlantInfo, point: TestPoint, mode: Mode) -> Result<Self, SequenceError> {
        let cfg = TestPlan::default().sequence_config(
            point,
            info.limits.housing_mass_kg,
            info.limits.shaker_force_n,
            mode,
        );
        let seq = Sequence::new(cfg, info)?;
        Ok(EngineCore {
            seq,
            info: info.clone(),
            link: CommandLink::new(),
            sync: SyncTracker::new(),
            last_view: None,
            finished: Vec::new(),
            started: false,
            reported: false,
            run_started_ms: None,
            last_ms: 0,
        })
    }

    pub fn sequence(&self) -> &Sequence {
        &self.seq
    }

    /// The plant this engine runs on.
    pub fn info(&self) -> &PlantInfo {
        &self.info
    }

    /// Sends commands in order; acknowledgements go to the sequence and to `out`. A refusal
    /// ends the run (the sequence's all-stop is sent).
    pub fn send(
        &mut self,
        plant: &mut dyn Plant,
        cmds: Vec<CommandKind>,
        out: &mut Vec<Msg>,
    ) -> Result<(), PlantError> {
        self.link
            .send_for(plant, &mut self.seq, cmds, |cmd, answer| {
                let what = command_label(&cmd.kind);
                out.push(match answer {
                    Ok(ack) => Msg::Ack {
                        what,
                        accepted: ack.accepted,
                        reason: ack.reason().to_string(),
                        effective_sample: ack.effective_sample,
                    },
                    Err(e) => Msg::Ack {
                        what,
                        accepted: false,
                        reason: e.to_string(),
                        effective_sample: 0,
                    },
                });
            })
    }

    /// An operator action.
    pub fn action(
        &mut self,
        plant: &mut dyn Plant,
        action: Action,
        out: &mut Vec<Msg>,
    ) -> Result<(), PlantError> {
        if action == Action::Start && !self.running() {
            self.started = true;
        }
        let cmds = self.seq.action(action);
        self.send_and_show(plant, cmds, out)
    }

    /// Sends the sequence's commands, then pushes the engine view.
    fn send_and_show(
        &mut self,
        plant: &mut dyn Plant,
        cmds: Vec<CommandKind>,
        out: &mut Vec<Msg>,
    ) -> Result<(), PlantError> {
        let r = self.send(plant, cmds, out);
        self.push_view(out);
        r
    }

    /// Ends the run, saying who or what caused it: for the operator or an alarm the all-stop is
    /// sent; a plant that is lost, stale or restarted is sent nothing more.
    pub fn abort(
        &mut self,
        plant: &mut dyn Plant,
        cause: AbortCause,
        out: &mut Vec<Msg>,
    ) -> Result<(), PlantError> {
        let cmds = self.seq.abort(cause);
        self.send_and_show(plant, cmds, out)
    }

    /// The all-stop: the run ends, and both shakers ramp to zero whatever the stage.
    pub fn all_stop(
        &mut self,
        plant: &mut dyn Plant,
        out: &mut Vec<Msg>,
    ) -> Result<(), PlantError> {
        let _ = self.seq.action(Action::Abort);
        self.send_and_show(plant, vec![CommandKind::AllStop], out)
    }

    /// One block: the sequence first (its commands go out at once), then the summary.
    pub fn block(
        &mut self,
        plant: &mut dyn Plant,
        b: &SampleBlock,
        arrived_ms: u64,
        lease: bool,
        out: &mut Vec<Msg>,
    ) -> BlockSummary {
        self.last_ms = arrived_ms;
        if self.running() {
            self.run_started_ms.get_or_insert(arrived_ms);
        }
        let cmds = self.seq.block(b);
        if !cmds.is_empty() {
            let _ = self.send(plant, cmds, out);
        }
        self.push_view(out);
        let freq = if b.header.settings.freq_rad_s > 0.0 {
            b.header.settings.freq_rad_s
        } else {
            self.seq.point().freq_rad_s
        };
        let sync = self.sync.feed(b, freq);
        summarize(b, self.info.accelerometers, arrived_ms, sync, lease)
    }

    /// Pushes the engine view when it changed.
    fn push_view(&mut self, out: &mut Vec<Msg>) {
        self.note_report();
        let v = self.view();
        if self.last_view.as_ref() != Some(&v) {
            self.last_view = Some(v.clone());
            out.push(Msg::Engine(Box::new(v)));
        }
    }

    /// A report the sequence made since the last look becomes a run record (the same
    /// `run::record` as `alc run`'s, so the console's result is the one `alc run --json` would
    /// print), kept until [`EngineCore::take_finished`]. A re-identification at the report
    /// makes a new report, so a new run.
    fn note_report(&mut self) {
        let Some(report) = self.seq.report() else {
            self.reported = false;
            return;
        };
        if self.reported || !std::mem::take(&mut self.started) {
            return;
        }
        self.reported = true;
        let wall_s = self
            .run_started_ms
            .take()
            .map_or(0.0, |t0| self.last_ms.saturating_sub(t0) as f64 / 1e3);
        let record = alc_engine::run::record(
            UNKNOWN_BEARING,
            report,
            &self.seq,
            self.info.limits.housing_mass_kg,
            self.info.sample_rate_hz,
            wall_s,
            None,
            &TestPlan::default(),
        );
        self.finished.push(FinishedRun {
            record,
            aborted: self.seq.stage() == Stage::Aborted,
        });
    }

    /// The runs that ended since the last call, oldest first.
    pub fn take_finished(&mut self) -> Vec<FinishedRun> {
        std::mem::take(&mut self.finished)
    }

    /// What the engine looks like now.
    pub fn view(&self) -> EngineView {
        let seq = &self.seq;
        let norm = |m: &alc_engine::sequence::Measurement| {
            m.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt()
        };
        let convergence = seq
            .stages()
            .iter()
            .map(|(s, m)| (s.label(), norm(m)))
            .collect();
        let last = match seq.report() {
            Some(r) => r.last.as_ref(),
            None => seq.stages().last().map(|(_, m)| m),
        };
        let force = last.map(|m| {
            let id = -m.cancellation;
            let truth = m.truth_force.re.is_finite().then_some(m.truth_force);
            let residual = norm(m);
            ForceView {
                identified_n: id.norm(),
                identified_deg: id.arg().to_degrees(),
                truth: truth.map(|t| (t.norm(), t.arg().to_degrees())),
                error: truth.map(|t| {
                    (
                        (id.norm() - t.norm()) / t.norm() * 100.0,
                        alc_engine::record::wrap_deg((id.arg() - t.arg()).to_degrees()),
                    )
                }),
                residual_m_s2: residual,
                residual_fraction: self.info.limits.housing_mass_kg * residual / id.norm(),
                uncertainty: alc_engine::uncertainty::of_measurement(
                    m,
                    alc_engine::uncertainty::residual_mass_kg(
                        self.info.limits.housing_mass_kg,
                        seq.controller().history(),
                    ),
                    &TestPlan::default().calibration,
                ),
            }
        });
        // "Strong" also needs the amplitude interval within the bound, as in `alc run`.
        let result = seq.report().map(|r| {
            let u = force.map(|f| f.uncertainty).unwrap_or_default();
            let bound = TestPlan::default().strong_max_amplitude_pct;
            let (class, reason) = alc_engine::run::grade(r.class, r.reason.clone(), &u, bound);
            (class.as_str().to_string(), reason)
        });
        EngineView {
            stage: seq.stage(),
            holding: seq.holding(),
            mode: seq.mode(),
            point: seq.point(),
            convergence,
            influence: seq.controller().influence().map(influence_view),
            force,
            result,
            windows: (seq.windows_in_stage(), seq.config().settle.max_windows),
        }
    }

    /// Whether a run is going on.
    pub fn running(&self) -> bool {
        !matches!(
            self.seq.stage(),
            Stage::Idle | Stage::Report | Stage::Aborted
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alc_sim::{SimRig, Start};
    use std::path::PathBuf;
    use std::time::Duration;

    fn sim() -> SimRig {
        sim_from(Start::Levitating)
    }

    /// The shipped rig with the soft bearing, started levitating or landed.
    fn sim_from(start: Start) -> SimRig {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles");
        let model = alc_sim::load_model(
            &p.join("rig/alctr-2017.toml"),
            &p.join("bearings/soft.toml"),
            None,
        )
        .unwrap();
        SimRig::new(model, "sim-test", start).unwrap()
    }

    /// The console's engine, stepped by hand as the operator would, identifies the force on the
    /// in-process simulation within 1 % of the truth.
    #[test]
    fn a_manual_run_reaches_the_report_with_the_true_force() {
        let mut plant = sim();
        let info = plant.describe().clone();
        let point = crate::console::app::default_point();
        let mut core = EngineCore::new(&info, point, Mode::Manual).unwrap();
        let mut out = Vec::new();
        core.action(&mut plant, Action::Start, &mut out).unwrap();
        let mut b = SampleBlock::empty();
        let mut nexts = 0;
        let mut labels = Vec::new();
        for n in 0..100_000u64 {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            let s = core.block(&mut plant, &b, n, true, &mut out);
            assert_eq!(s.first_sample, b.header.first_sample);
            if core.sequence().holding() {
                labels.push(core.sequence().stage().label());
                nexts += 1;
                core.action(&mut plant, Action::Next, &mut out).unwrap();
            }
            if core.sequence().finished() {
                break;
            }
        }
        let v = core.view();
        assert_eq!(v.stage, Stage::Report, "{:?} after {labels:?}", v.result);
        assert!(nexts >= 4, "{labels:?}");
        // The run's record, once: the view's force, class and intervals, and k and c.
        let runs = core.take_finished();
        assert_eq!(runs.len(), 1);
        assert!(!runs[0].aborted);
        let r = &runs[0].record;
        assert_eq!(
            Some(r.result.as_str()),
            v.result.as_ref().map(|c| c.0.as_str())
        );
        let f = v.force.unwrap();
        assert_eq!(r.identified_force.unwrap().amplitude_n, f.identified_n);
        assert_eq!(r.uncertainty, f.uncertainty);
        let kc = r.coefficients.unwrap();
        assert!(
            kc.stiffness_n_m.is_finite() && kc.damping_n_s_m.is_finite(),
            "{kc:?}"
        );
        assert!(r.uncertainty.stiffness_pct.is_some(), "{:?}", r.uncertainty);
        assert!(r.attempts >= 1 && !r.stages.is_empty(), "{r:?}");
        assert_eq!(r.bearing, UNKNOWN_BEARING);
        for _ in 0..10 {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            core.block(&mut plant, &b, 0, true, &mut out);
        }
        assert!(core.take_finished().is_empty(), "a report is one run");
        let f = v.force.unwrap();
        let (t, _) = f.truth.unwrap();
        assert!((f.identified_n - t).abs() < 0.01 * t, "{f:?}");
        assert!(f.error.unwrap().0.abs() < 1.0);
        assert!(!v.convergence.is_empty());
        assert!(
            out.iter()
                .any(|m| matches!(m, Msg::Ack { accepted: true, .. }))
        );
    }

    /// `s`, `y` on a landed plant (no `l` first): the console's engine levitates, waits until
    /// the housing floats, then excites, and the run reaches a strong report with the console's
    /// alarms watching every block (the lift-off latches no abort).
    #[test]
    fn a_start_on_a_landed_plant_lifts_off_then_excites_and_reports() {
        use crate::console::app::{App, Effect, update};
        let mut plant = sim_from(Start::Landed);
        let info = plant.describe().clone();
        let mut app = App::new();
        update(
            &mut app,
            Msg::Connected {
                info: info.clone(),
                lease: true,
                sim_bearing: None,
            },
        );
        let point = crate::console::app::default_point();
        let mut core = EngineCore::new(&info, point, Mode::Auto).unwrap();
        let mut out = Vec::new();
        let mut b = SampleBlock::empty();
        // The plant sits landed for a while before the operator starts.
        for n in 0..50u64 {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            let s = core.block(&mut plant, &b, n, true, &mut out);
            update(&mut app, Msg::Block(Box::new(s)));
        }
        assert!(!app.levitating());
        update(
            &mut app,
            Msg::Key(crossterm::event::KeyEvent::from(
                crossterm::event::KeyCode::Char('s'),
            )),
        );
        let effects = update(
            &mut app,
            Msg::Key(crossterm::event::KeyEvent::from(
                crossterm::event::KeyCode::Char('y'),
            )),
        );
        assert_eq!(effects, vec![Effect::Engine(Action::Start)]);
        core.action(&mut plant, Action::Start, &mut out).unwrap();
        let mut floating_from = None;
        let mut excited_at = None;
        for n in 50..200_000u64 {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            let floating = b.header.flags.has(alc_plant::StatusFlags::LEVITATING)
                && !b.header.flags.has(alc_plant::StatusFlags::TOUCHDOWN);
            if floating {
                floating_from.get_or_insert(b.header.first_sample);
            }
            let s = core.block(&mut plant, &b, n, true, &mut out);
            for m in out.drain(..) {
                if let Msg::Ack {
                    what,
                    effective_sample,
                    ..
                } = &m
                    && what.starts_with("excitation")
                {
                    excited_at.get_or_insert(*effective_sample);
                }
                update(&mut app, m);
            }
            for e in update(&mut app, Msg::Block(Box::new(s))) {
                if let Effect::Abort(cause) = e {
                    core.abort(&mut plant, cause, &mut out).unwrap();
                }
            }
            if core.sequence().finished() {
                break;
            }
        }
        let v = core.view();
        assert_eq!(v.stage, Stage::Report, "{:?}", v.result);
        assert_eq!(v.result.as_ref().map(|r| r.0.as_str()), Some("strong"));
        assert!(app.latched.is_none(), "{:?}", app.latched);
        let (lifted, excited) = (floating_from.unwrap(), excited_at.unwrap());
        assert!(
            excited > lifted,
            "excited at {excited}, floating from {lifted}"
        );
    }

    /// A plant lost during ADAPT: the run ends as a failure naming the plant, and nothing more
    /// is sent.
    #[test]
    fn a_lost_plant_ends_the_run_and_nothing_more_is_sent() {
        let mut plant = sim();
        let info = plant.describe().clone();
        let point = crate::console::app::default_point();
        let mut core = EngineCore::new(&info, point, Mode::Auto).unwrap();
        let mut out = Vec::new();
        core.action(&mut plant, Action::Start, &mut out).unwrap();
        let mut b = SampleBlock::empty();
        while !matches!(core.sequence().stage(), Stage::Adapt { .. }) {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            core.block(&mut plant, &b, 0, true, &mut out);
        }
        out.clear();
        let why = "plant 'sim-test': no block for 200 ms".to_string();
        core.abort(&mut plant, AbortCause::Plant(why.clone()), &mut out)
            .unwrap();
        assert!(!out.iter().any(|m| matches!(m, Msg::Ack { .. })), "{out:?}");
        let v = core.view();
        assert_eq!(v.stage, Stage::Aborted);
        let (class, reason) = v.result.unwrap();
        assert_eq!(class, "failure");
        let reason = reason.unwrap();
        assert!(
            reason.starts_with("the plant was lost at stage adapt") && reason.ends_with(&why),
            "{reason}"
        );
        // The aborted run is a run of the session too: a failure that claims no force.
        let runs = core.take_finished();
        assert_eq!(runs.len(), 1);
        assert!(runs[0].aborted);
        let r = &runs[0].record;
        assert_eq!(r.result, alc_engine::record::ResultClass::Failure);
        assert_eq!(r.reason.as_deref(), Some(reason.as_str()));
        assert!(
            r.identified_force.is_none() && r.coefficients.is_none(),
            "{r:?}"
        );
        assert!(r.plant_fault);
        // Later blocks and actions send nothing either.
        for _ in 0..20 {
            plant.next_block(&mut b, Duration::from_secs(1)).unwrap();
            core.block(&mut plant, &b, 0, true, &mut out);
        }
        core.action(&mut plant, Action::Next, &mut out).unwrap();
        assert!(!out.iter().any(|m| matches!(m, Msg::Ack { .. })), "{out:?}");
    }

    /// A test point or plant the sequence cannot run says why, as the sequence's own error.
    #[test]
    fn an_engine_that_cannot_run_gives_the_sequence_error() {
        let mut info = crate::console::fixtures::info();
        let point = crate::console::app::default_point();
        assert!(EngineCore::new(&info, point, Mode::Manual).is_ok());
        let fast = TestPoint {
            freq_rad_s: 40_000.0,
            ..point
        };
        let e = EngineCore::new(&info, fast, Mode::Manual).err().unwrap();
        assert!(
            matches!(
                e,
                SequenceError::Limits(alc_plant::LimitError::Frequency { .. })
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains("'40000 rad/s'"), "{e}");
        info.accelerometers = 0;
        let e = EngineCore::new(&info, point, Mode::Manual).err().unwrap();
        assert!(
            matches!(e, SequenceError::Accelerometers { available: 0, .. }),
            "{e:?}"
        );
    }

    #[test]
    fn the_sync_tracker_measures_a_sinusoid() {
        let mut t = SyncTracker::new();
        let mut b = SampleBlock::empty();
        b.header.sample_rate_hz = 10_000.0;
        let mut got = None;
        for k in 0..30u64 {
            b.header.first_sample = k * 100;
            for i in 0..BLOCK_LEN {
                let n = (k * 100 + i as u64) as f64;
                b.accel_m_s2[0][i] = 3.0 * (650.0 * n / 1e4 + 0.3).cos();
            }
            if let Some(a) = t.feed(&b, 650.0) {
                got = Some(a);
            }
        }
        assert!((got.unwrap() - 3.0).abs() < 1e-9);
    }

    #[test]
    fn the_influence_view_gives_gain_phase_and_condition() {
        let t = DMatrix::from_row_slice(2, 2, &[0.0, -0.02, 0.02, 0.0]);
        let v = influence_view(&t);
        assert!((v.gain_abs - 0.02).abs() < 1e-12);
        assert!((v.gain_deg - 90.0).abs() < 1e-9);
        assert!((v.condition - 1.0).abs() < 1e-9);
    }
}
