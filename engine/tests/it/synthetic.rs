//! A synthetic plant for the engine's tests: the housing acceleration of the linear model
//! `x = T u + x0` at the test frequency (thesis eq. 4.20–4.23), with no rig behind it.
//!
//! Each accelerometer reads `Re(X e^{jωt})`, where the phasor `X` follows its steady state
//! `T u + G F` (u the cancellation phasor last commanded, F the excitation phasor, so that
//! `x0 = G F`) through a first-order transient after every command: `X(t) = X_ss + (X(t_c) −
//! X_ss) e^{−(t − t_c)/τ}`. Optional white noise comes from a seeded ChaCha8 generator, so every
//! run is reproducible. The plant can also misbehave on purpose: rest on the touchdown bars for a
//! while after `Levitate`, touch down or drop levitation at given samples, let its phasor drift
//! so that it never settles, refuse cancellations above a rating, trip its command watchdog
//! (ramp both shakers to zero and flag `WATCHDOG_TRIPPED` until the next command), lose blocks
//! in transport (the next block is flagged `GAP_BEFORE`), report shaker settings other than
//! those it was commanded, or flag a coil current at its limit (`CURRENT_SATURATED`).
//!
//! What it deliberately is not: a rig. It has no magnets, no rotor and no truth channels
//! (`has_truth` is false), and it knows nothing of the sequence it serves except the seam.

use std::f64::consts::TAU;
use std::ops::Range;
use std::time::Duration;

use alc_engine::measure::Phasor;
use alc_plant::{
    Ack, BLOCK_LEN, CANCELLATION, Command, CommandKind, EXCITATION, Plant, PlantError, PlantInfo,
    PlantKind, PlantLimits, REL_DISP_CHANNELS, SampleBlock, ShakerSettings, StatusFlags,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;

/// Sample rate of the synthetic plant, in hertz.
pub const SAMPLE_RATE_HZ: f64 = 10_000.0;
/// Housing mass it reports, in kilograms (sizes the test forces `κ · m_h · |x0|`).
pub const HOUSING_MASS_KG: f64 = 10.0;
/// Force rating of its shakers, in newtons.
pub const SHAKER_LIMIT_N: f64 = 1110.0;

/// A phase drift of the response from a given sample on: the phasor turns at `rate_rad_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    pub from_sample: u64,
    pub rate_rad_s: f64,
}

/// What the synthetic plant is and how it misbehaves.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Influence T of the cancellation on each accelerometer, in m/s² per N.
    pub influence: Vec<Phasor>,
    /// Response G of each accelerometer to the excitation, `x0 = G F`, in m/s² per N.
    pub excitation_gain: Vec<Phasor>,
    /// Time constant τ of the transient after each command, in seconds (0: none).
    pub transient_s: f64,
    /// White noise on each accelerometer, RMS, in m/s² (0: none).
    pub noise_rms_m_s2: f64,
    /// Seed of the noise generator.
    pub noise_seed: u64,
    /// After `Levitate`, the housing rests on the touchdown bars for this long, in seconds.
    pub lift_off_s: f64,
    /// Samples at which the housing touches down again.
    pub touchdown: Option<Range<u64>>,
    /// Sample from which levitation is off.
    pub levitation_lost_at: Option<u64>,
    /// A drift that keeps the response from settling.
    pub drift: Option<Drift>,
    /// Cancellation amplitudes above this are refused, in newtons.
    pub cancellation_rating_n: f64,
    /// From the first block at or after this sample, the command watchdog trips: both shakers
    /// go to zero and blocks are flagged `WATCHDOG_TRIPPED` until a command is accepted.
    pub watchdog_at: Option<u64>,
    /// First samples of blocks lost in transport (computed, never delivered).
    pub lost_blocks: Vec<u64>,
    /// Blocks starting in this range report a cancellation 1 N larger than the one in effect.
    pub settings_off: Option<Range<u64>>,
    /// Samples at which a coil current is at its amplifier's limit (`CURRENT_SATURATED`).
    pub saturated: Option<Range<u64>>,
    /// From the n-th accepted cancellation command on (counting from 1), the influence is
    /// this instead of `influence`: a T that moved after the test forces identified it, so
    /// that a fixed T̂ is off by a known factor.
    pub influence_change: Option<(usize, Vec<Phasor>)>,
}

impl Default for Model {
    /// One accelerometer, `T = 0.08∠−30° m/s²/N` (a little less than the free housing's
    /// `1/m_h`), `G = 0.1∠150° m/s²/N`, a 50 ms transient, 0.02 m/s² RMS of noise, a 0.3 s
    /// lift-off.
    fn default() -> Self {
        Model {
            influence: vec![Phasor::from_polar(0.08, (-30.0_f64).to_radians())],
            excitation_gain: vec![Phasor::from_polar(0.1, 150.0_f64.to_radians())],
            transient_s: 0.05,
            noise_rms_m_s2: 0.02,
            noise_seed: 7,
            lift_off_s: 0.3,
            touchdown: None,
            levitation_lost_at: None,
            drift: None,
            cancellation_rating_n: f64::INFINITY,
            watchdog_at: None,
            lost_blocks: Vec::new(),
            settings_off: None,
            saturated: None,
            influence_change: None,
        }
    }
}

/// One command the plant received and what it answered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    pub command: Command,
    pub ack: Ack,
}

/// The synthetic plant.
#[derive(Debug, Clone)]
pub struct Synthetic {
    model: Model,
    info: PlantInfo,
    next_sample: u64,
    seq: u64,
    last_command_id: u64,
    /// Sample at which levitation was turned on.
    levitating_since: Option<u64>,
    freq_rad_s: f64,
    excitation: Phasor,
    static_n: f64,
    cancellation: Phasor,
    /// The response phasors at the last change, and the sample of that change.
    from: Vec<Phasor>,
    changed_at: u64,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    /// The watchdog has tripped (once) and no command was accepted since.
    tripped: Option<bool>,
    /// The influence T in effect (the model's, or its change once due), in m/s² per N.
    influence: Vec<Phasor>,
    /// Cancellation commands accepted so far.
    cancellations: usize,
    /// Every command received, in order.
    pub log: Vec<Received>,
}

impl Synthetic {
    pub fn new(model: Model) -> Self {
        assert_eq!(model.influence.len(), model.excitation_gain.len());
        let sensors = model.influence.len();
        assert!((1..=alc_plant::MAX_ACCELEROMETERS).contains(&sensors));
        let noise = Normal::new(0.0, model.noise_rms_m_s2).unwrap();
        Synthetic {
            info: plant_info(sensors),
            next_sample: 0,
            seq: 0,
            last_command_id: 0,
            levitating_since: None,
            freq_rad_s: 0.0,
            excitation: Phasor::new(0.0, 0.0),
            static_n: 0.0,
            cancellation: Phasor::new(0.0, 0.0),
            from: vec![Phasor::new(0.0, 0.0); sensors],
            changed_at: 0,
            rng: ChaCha8Rng::seed_from_u64(model.noise_seed),
            noise,
            tripped: None,
            log: Vec::new(),
            influence: model.influence.clone(),
            cancellations: 0,
            model,
        }
    }

    /// The uncontrolled response `x0 = G F` at the excitation in effect, in m/s².
    pub fn x0(&self) -> Vec<Phasor> {
        self.model
            .excitation_gain
            .iter()
            .map(|g| g * self.excitation)
            .collect()
    }

    /// The steady response `T u + x0` to a cancellation phasor u, in m/s², with the T in
    /// effect.
    pub fn steady_at(&self, u: Phasor) -> Vec<Phasor> {
        self.influence
            .iter()
            .zip(self.x0())
            .map(|(t, x0)| t * u + x0)
            .collect()
    }

    /// The cancellation that minimises `|T u + x0|` (closed form): `−x0/T` for one sensor and
    /// `−Tᴴ x0 / Tᴴ T` for several, in newtons.
    pub fn optimal_cancellation(&self) -> Phasor {
        let t = &self.influence;
        let num: Phasor = t.iter().zip(self.x0()).map(|(t, x0)| t.conj() * x0).sum();
        let den: f64 = t.iter().map(|t| t.norm_sqr()).sum();
        -num / den
    }

    /// The cancellation phasor in effect, in newtons.
    pub fn cancellation(&self) -> Phasor {
        self.cancellation
    }

    /// The sample at which the housing has lifted off, once levitation is on.
    pub fn lifted_off_at(&self) -> Option<u64> {
        self.levitating_since
            .map(|s| s + (self.model.lift_off_s * SAMPLE_RATE_HZ).round() as u64)
    }

    /// The response phasors at sample n, before any drift, in m/s².
    fn response_at(&self, n: u64) -> Vec<Phasor> {
        let steady = self.steady_at(self.cancellation);
        let decay = if self.model.transient_s > 0.0 {
            let dt_s = n.saturating_sub(self.changed_at) as f64 / SAMPLE_RATE_HZ;
            (-dt_s / self.model.transient_s).exp()
        } else {
            0.0
        };
        steady
            .iter()
            .zip(&self.from)
            .map(|(ss, from)| ss + (from - ss) * decay)
            .collect()
    }

    fn flags_at(&self, n: u64) -> u32 {
        let Some(since) = self.levitating_since else {
            return 0;
        };
        if self.model.levitation_lost_at.is_some_and(|lost| n >= lost) {
            return 0;
        }
        let lifting = self.lifted_off_at().is_some_and(|at| n >= since && n < at);
        let bumped = self
            .model
            .touchdown
            .as_ref()
            .is_some_and(|r| r.contains(&n));
        let saturated = self
            .model
            .saturated
            .as_ref()
            .is_some_and(|r| r.contains(&n));
        let mut flags = StatusFlags::LEVITATING;
        if lifting || bumped {
            flags |= StatusFlags::TOUCHDOWN;
        }
        if saturated {
            flags |= StatusFlags::CURRENT_SATURATED;
        }
        flags
    }

    fn settings(&self, first: u64) -> ShakerSettings {
        let off = self
            .model
            .settings_off
            .as_ref()
            .is_some_and(|r| r.contains(&first));
        ShakerSettings {
            freq_rad_s: self.freq_rad_s,
            excitation_amplitude_n: self.excitation.norm(),
            excitation_phase_deg: self.excitation.arg().to_degrees(),
            static_n: self.static_n,
            cancellation_amplitude_n: self.cancellation.norm() + if off { 1.0 } else { 0.0 },
            cancellation_phase_deg: self.cancellation.arg().to_degrees(),
        }
    }

    /// Whether the watchdog has tripped and no command was accepted since.
    pub fn tripped(&self) -> bool {
        self.tripped == Some(true)
    }

    /// Both shakers to zero, as an all-stop does.
    fn shakers_off(&mut self) {
        let now = self.next_sample;
        self.from = self.response_at(now);
        self.changed_at = now;
        self.excitation = Phasor::new(0.0, 0.0);
        self.static_n = 0.0;
        self.cancellation = Phasor::new(0.0, 0.0);
    }
}

/// What the synthetic plant says about itself.
pub fn plant_info(accelerometers: usize) -> PlantInfo {
    PlantInfo {
        name: "synthetic".into(),
        kind: PlantKind::Sim,
        sample_rate_hz: SAMPLE_RATE_HZ,
        accelerometers,
        has_truth: false,
        limits: PlantLimits {
            shaker_force_n: SHAKER_LIMIT_N,
            coil_current_a: 10.0,
            nominal_gap_m: 0.5e-3,
            touchdown_gap_m: 0.1e-3,
            accel_range_m_s2: 500.0,
            housing_mass_kg: HOUSING_MASS_KG,
            freq_min_rad_s: 1.0,
            freq_max_rad_s: std::f64::consts::PI * SAMPLE_RATE_HZ / 2.0,
            static_min_n: 0.0,
            static_max_n: SHAKER_LIMIT_N,
            design_preload_n: 0.0,
        },
    }
}

impl Plant for Synthetic {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        let now = self.next_sample;
        let ack = match command.kind {
            CommandKind::Cancellation { amplitude_n, .. }
                if amplitude_n > self.model.cancellation_rating_n =>
            {
                Ack::refused(
                    command.id,
                    now,
                    &format!(
                        "cancellation '{amplitude_n:.1} N' is above the rating '{} N'",
                        self.model.cancellation_rating_n
                    ),
                )
            }
            kind => {
                // The response carries on from where it is towards the new steady state.
                self.from = self.response_at(now);
                self.changed_at = now;
                match kind {
                    CommandKind::Levitate { on } => {
                        self.levitating_since = on.then_some(now);
                    }
                    CommandKind::SetFrequency { freq_rad_s } => self.freq_rad_s = freq_rad_s,
                    CommandKind::Excitation {
                        amplitude_n,
                        phase_deg,
                        static_n,
                    } => {
                        self.excitation = Phasor::from_polar(amplitude_n, phase_deg.to_radians());
                        self.static_n = static_n;
                    }
                    CommandKind::Cancellation {
                        amplitude_n,
                        phase_deg,
                    } => {
                        self.cancellation = Phasor::from_polar(amplitude_n, phase_deg.to_radians());
                        self.cancellations += 1;
                        if let Some((from, t)) = &self.model.influence_change
                            && self.cancellations >= *from
                        {
                            self.influence = t.clone();
                        }
                    }
                    CommandKind::AllStop => {
                        self.excitation = Phasor::new(0.0, 0.0);
                        self.static_n = 0.0;
                        self.cancellation = Phasor::new(0.0, 0.0);
                    }
                    CommandKind::Heartbeat => {}
                    CommandKind::ErrorSeed { .. }
                    | CommandKind::ErrorValues { .. }
                    | CommandKind::Reset => {
                        return Ok(Ack::refused(
                            command.id,
                            now,
                            "a synthetic plant has no errors",
                        ));
                    }
                }
                self.last_command_id = command.id;
                if self.tripped() {
                    self.tripped = Some(false);
                }
                Ack::accepted(command.id, now)
            }
        };
        self.log.push(Received { command, ack });
        Ok(ack)
    }

    fn next_block(&mut self, out: &mut SampleBlock, _timeout: Duration) -> Result<(), PlantError> {
        let mut lost = false;
        while self.model.lost_blocks.contains(&self.next_sample) {
            self.compute_block(out);
            lost = true;
        }
        self.compute_block(out);
        if lost {
            out.header.flags.set(StatusFlags::GAP_BEFORE);
        }
        Ok(())
    }
}

impl Synthetic {
    /// Computes the next block, delivered or not.
    fn compute_block(&mut self, out: &mut SampleBlock) {
        if self.tripped.is_none()
            && self
                .model
                .watchdog_at
                .is_some_and(|at| self.next_sample >= at)
        {
            self.tripped = Some(true);
            self.shakers_off();
        }
        *out = SampleBlock::empty();
        let first = self.next_sample;
        let mut flags = StatusFlags::default();
        let w = self.freq_rad_s;
        for i in 0..BLOCK_LEN {
            let n = first + i as u64;
            flags.set(self.flags_at(n));
            // The angle in turns, reduced to one turn: within ~1e-12 rad for runs of minutes.
            let turns = (w * n as f64 / SAMPLE_RATE_HZ / TAU).fract();
            let carrier = Phasor::from_polar(1.0, turns * TAU);
            let mut x = self.response_at(n);
            if let Some(d) = self.model.drift
                && n >= d.from_sample
            {
                let turn = d.rate_rad_s * (n - d.from_sample) as f64 / SAMPLE_RATE_HZ;
                x.iter_mut()
                    .for_each(|p| *p *= Phasor::from_polar(1.0, turn));
            }
            for (a, p) in x.iter().enumerate() {
                let noise = if self.model.noise_rms_m_s2 > 0.0 {
                    self.rng.sample(self.noise)
                } else {
                    0.0
                };
                out.accel_m_s2[a][i] = (p * carrier).re + noise;
            }
            // The housing moves with its acceleration over −ω²; the rotor is taken as still.
            let disp = if w > 0.0 { x[0] / (-w * w) } else { x[0] * 0.0 };
            for r in 0..REL_DISP_CHANNELS {
                out.rel_disp_m[r][i] = -(disp * carrier).re;
            }
            out.shaker_force_n[EXCITATION][i] = (self.excitation * carrier).re + self.static_n;
            out.shaker_force_n[CANCELLATION][i] = (self.cancellation * carrier).re;
        }
        if self.tripped() {
            flags.set(StatusFlags::WATCHDOG_TRIPPED);
        }
        out.header.flags = flags;
        out.header.seq = self.seq;
        out.header.first_sample = first;
        out.header.sample_rate_hz = SAMPLE_RATE_HZ;
        out.header.last_command_id = self.last_command_id;
        out.header.settings = self.settings(first);
        self.seq += 1;
        self.next_sample += BLOCK_LEN as u64;
    }
}
