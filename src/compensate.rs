//! Force-frequency compensation (thesis §4.6.1): at each test frequency, the excitation amplitude
//! that gives a target rotor–housing relative displacement amplitude (the thesis's 0.005 mm,
//! within 1 %), found by bisection on the simulated rig.
//!
//! A measurement starts a fresh [`SimRig`] levitating at its static equilibrium, with ideal
//! sensors and no cancellation, sets the test frequency and the excitation through the
//! [`Plant`] trait, and fits the mean of the two relative displacement sensors with a
//! [`SyncBank`] over windows of whole periods ([`SyncWindow`]). The transient is taken as
//! decayed when two successive windows agree to [`SettleOptions::agree_rel`] (relative phasor
//! difference); the later window is the measurement.
//!
//! The rig is linear at these amplitudes, so the first guess `A1 = target / |X(A0)| · A0` from a
//! probe at `A0` is usually already within the tolerance; a bisection in log amplitude between a
//! bracket refines it otherwise. The amplitude never exceeds the shaker rating less the static
//! preload, nor the amplitude at which the housing's uncontrolled motion at ω (the largest of
//! the four gap sensors' phasors, linear in the amplitude, from the probe) would reach
//! [`CompensateOptions::housing_travel_frac`] of its travel to the touchdown bars; a frequency
//! whose target cannot be reached within both is reported with `reached = false` at the largest
//! allowed amplitude.
//!
//! Nor does it exceed the amplitude whose cancellation the shaker could not supply: with the
//! housing held still (the identification's goal) and no magnet force at ω, the cancellation
//! shaker carries the bearing's whole force, `|k + jωc| / |k + k_r − m_r ω² + jω(c + c_r)|`
//! times the excitation (the bearing's z stiffness and damping, the rotor's mass and z rail;
//! [`cancellation_per_excitation`]), 4.4 at 1280 rad/s for the soft bearing. The excitation
//! stops where that force reaches [`CompensateOptions::cancellation_frac`] of the shaker's
//! rating; without the cap the campaign's compensated stiff cells at 1280–2340 rad/s asked
//! 1340–1770 N of a 1110 N shaker on their first step and failed every run.
//!
//! Nor does it exceed the amplitude at which a coil's current at ω (linear in the amplitude,
//! from the probe) would take more than [`CompensateOptions::coil_headroom_frac`] of the room
//! its static current leaves to the 0 A floor or to the amplifier's limit: a coil that reaches
//! either stops acting linearly, and under the error model's gap-sensor offsets, which shift the
//! static currents, the housing then swings out of its controlled motion (the notch controller's
//! stiff/compensated/650 rad/s cell at 804 N drove bottom coils to 0 A and 76 % of its runs
//! touched down or never settled). The thesis's test sequence (§5.1.3, step 1) checks the same:
//! "observe the current requirements of the electromagnetic actuators to make sure they are
//! appropriate (are not approaching saturation)".
//!
//! The travel cap is what a rig operator would do: with the force-free rejection the magnets do
//! not hold the housing at ω, so at low ω the rotor and housing move nearly as one free body
//! (43 kg: 350 N at 120 rad/s moves them 0.56 mm against 0.35 mm of travel) and the relative
//! displacement is small; driving it to the target would put the housing on its bars in the
//! uncontrolled stage. Half the travel leaves room for the identification's test forces and the
//! sensors' errors.
//!
//! The table is saved as CSV with the header `freq_rad_s,excitation_n,rel_disp_m` (floats in
//! round-trip precision, the CSV policy of [`crate::table`], rows by serde) and loaded back by
//! [`CompensationTable::from_csv_str`].
//!
//! This module is not the identification engine (no cancellation is applied) and does not read
//! the wall clock; it knows nothing of campaigns beyond the table they use.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use alc_plant::{CommandKind, Plant, SampleBlock};
use alc_sim::{RigModel, SimRig, Start};
use rayon::prelude::*;

use alc_engine::link::CommandLink;
use alc_engine::measure::{MeasureError, SyncBank, SyncWindow};

/// Why a compensation cannot be made or a table cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum CompensateError {
    #[error("compensation: cannot start the simulated rig")]
    Sim(#[from] alc_sim::SimError),
    #[error("compensation at '{freq_rad_s}' rad/s: the rig refused '{command}': {reason}")]
    Refused {
        freq_rad_s: f64,
        command: String,
        reason: String,
    },
    #[error("compensation at '{freq_rad_s}' rad/s: the rig failed at '{command}'")]
    Plant {
        freq_rad_s: f64,
        command: String,
        #[source]
        source: alc_plant::PlantError,
    },
    #[error("compensation at '{freq_rad_s}' rad/s")]
    Measure {
        freq_rad_s: f64,
        #[source]
        source: MeasureError,
    },
    #[error(
        "compensation at '{freq_rad_s}' rad/s: the relative displacement did not settle within '{max_settle_s}' s"
    )]
    NotSettled { freq_rad_s: f64, max_settle_s: f64 },
    #[error("compensation: option {key} '{value}': {reason}")]
    Option {
        key: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("{}: cannot read or write", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot read or write the CSV", path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error("{}, line 1: the file is empty", path.display())]
    Empty { path: PathBuf },
    #[error("{}, line 1: header '{found}' is not '{COMPENSATION_HEADER}'", path.display())]
    Header { path: PathBuf, found: String },
    #[error("{}, line {line}: '{found}' columns where the table has 3", path.display())]
    Columns {
        path: PathBuf,
        line: u64,
        found: usize,
    },
    #[error("{}, line {line}: {column} '{value}' is not a finite non-negative number", path.display())]
    Value {
        path: PathBuf,
        line: u64,
        column: &'static str,
        value: String,
    },
}

/// When a measurement counts as settled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleOptions {
    /// Two successive window phasors agree when `|X_k − X_{k−1}| ≤ agree_rel · |X_k|`.
    pub agree_rel: f64,
    /// Simulated time after which a measurement that has not settled fails, in seconds.
    pub max_settle_s: f64,
    /// The measurement window (whole periods).
    pub window: SyncWindow,
}

impl Default for SettleOptions {
    /// Agreement to 1e-4, at most 20 s, the default window (10 periods and 0.1 s).
    fn default() -> Self {
        Self {
            agree_rel: 1e-4,
            max_settle_s: 20.0,
            window: SyncWindow::default(),
        }
    }
}

/// Options of [`compensate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompensateOptions {
    /// Target relative displacement amplitude, in metres (thesis: 5e-6 m).
    pub target_m: f64,
    /// Accepted relative deviation from the target, as a fraction (thesis: 0.01).
    pub tolerance_frac: f64,
    /// Static preload of the excitation shaker, in newtons.
    pub static_n: f64,
    /// Amplitude of the first probe, in newtons (limited to the shaker's rating).
    pub probe_n: f64,
    /// Most measurements per frequency after the probe.
    pub max_iterations: usize,
    /// The largest share of the housing's travel to the touchdown bars (the nominal gap less
    /// the bars' clearance) that its uncontrolled motion at ω may take (see the module
    /// documentation); in (0, 1].
    pub housing_travel_frac: f64,
    /// The largest share of the shaker's rating that the cancellation of the excitation may
    /// need (see the module documentation); in (0, 1].
    pub cancellation_frac: f64,
    /// The largest share of a coil's room, from its static current to the 0 A floor or to the
    /// amplifier's current limit, that its current at ω may take (see the module
    /// documentation); in (0, 1].
    pub coil_headroom_frac: f64,
    /// When a measurement counts as settled.
    pub settle: SettleOptions,
}

impl Default for CompensateOptions {
    /// 5e-6 m within 1 %, 175 N static, a 100 N probe, at most 30 refinements, half the
    /// housing's travel, a cancellation within 80 % of the shaker's rating, coil currents at ω
    /// within half of their room.
    fn default() -> Self {
        Self {
            target_m: 5e-6,
            tolerance_frac: 0.01,
            static_n: 175.0,
            probe_n: 100.0,
            max_iterations: 30,
            housing_travel_frac: 0.5,
            cancellation_frac: 0.8,
            coil_headroom_frac: 0.35,
            settle: SettleOptions::default(),
        }
    }
}

/// One row of the force-frequency table (a CSV row by serde, in [`COLUMNS`] order).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CompensationPoint {
    /// Test frequency, in rad/s.
    #[serde(serialize_with = "crate::table::serialize_float")]
    pub freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    #[serde(serialize_with = "crate::table::serialize_float")]
    pub excitation_n: f64,
    /// The relative displacement amplitude it gives, in metres.
    #[serde(serialize_with = "crate::table::serialize_float")]
    pub rel_disp_m: f64,
}

impl CompensationPoint {
    /// Whether the point is within `tolerance_frac` of `target_m`.
    pub fn reached(&self, target_m: f64, tolerance_frac: f64) -> bool {
        ((self.rel_disp_m - target_m) / target_m).abs() <= tolerance_frac
    }
}

/// The force-frequency table of one bearing (thesis Figure 4.14b, Tables 6 and 8).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompensationTable {
    pub points: Vec<CompensationPoint>,
}

/// The CSV header of a compensation table.
pub const COMPENSATION_HEADER: &str = "freq_rad_s,excitation_n,rel_disp_m";

/// The columns of a compensation table, as [`CompensationPoint`]'s fields.
pub const COLUMNS: [&str; 3] = ["freq_rad_s", "excitation_n", "rel_disp_m"];

impl CompensationTable {
    /// The excitation amplitude at exactly `freq_rad_s`, if the table has that frequency.
    pub fn excitation_at(&self, freq_rad_s: f64) -> Option<f64> {
        self.points
            .iter()
            .find(|p| p.freq_rad_s == freq_rad_s)
            .map(|p| p.excitation_n)
    }

    /// The table as CSV, floats in round-trip precision.
    pub fn to_csv_string(&self) -> Result<String, csv::Error> {
        let mut w = crate::table::csv_writer(Vec::new());
        w.write_record(COLUMNS)?;
        for p in &self.points {
            w.serialize(p)?;
        }
        let bytes = w
            .into_inner()
            .map_err(|e| csv::Error::from(e.into_error()))?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    /// Parses a table; `path` names it in messages.
    pub fn from_csv_str(text: &str, path: &Path) -> Result<Self, CompensateError> {
        let csv = |source| CompensateError::Csv {
            path: path.to_path_buf(),
            source,
        };
        let mut reader = crate::table::csv_reader()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header = reader.headers().map_err(csv)?.clone();
        if header.is_empty() {
            return Err(CompensateError::Empty {
                path: path.to_path_buf(),
            });
        }
        if header.iter().ne(COLUMNS) {
            return Err(CompensateError::Header {
                path: path.to_path_buf(),
                found: header.iter().collect::<Vec<_>>().join(","),
            });
        }
        let mut points = Vec::new();
        for record in reader.records() {
            let record = record.map_err(csv)?;
            let line = record.position().map_or(0, csv::Position::line);
            if record.len() != COLUMNS.len() {
                return Err(CompensateError::Columns {
                    path: path.to_path_buf(),
                    line,
                    found: record.len(),
                });
            }
            let bad = |k: usize| CompensateError::Value {
                path: path.to_path_buf(),
                line,
                column: COLUMNS[k % COLUMNS.len()],
                value: record.get(k).unwrap_or_default().to_string(),
            };
            let p: CompensationPoint = record.deserialize(None).map_err(|e| {
                let k = match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => err.field().unwrap_or(0),
                    _ => 0,
                };
                bad(k as usize)
            })?;
            for (k, x) in [p.freq_rad_s, p.excitation_n, p.rel_disp_m]
                .into_iter()
                .enumerate()
            {
                if !(x.is_finite() && x >= 0.0) {
                    return Err(bad(k));
                }
            }
            points.push(p);
        }
        Ok(Self { points })
    }

    /// Loads a table from a file.
    pub fn load(path: &Path) -> Result<Self, CompensateError> {
        let text = std::fs::read_to_string(path).map_err(|source| CompensateError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_csv_str(&text, path)
    }

    /// Saves the table to a file.
    pub fn save(&self, path: &Path) -> Result<(), CompensateError> {
        let text = self
            .to_csv_string()
            .map_err(|source| CompensateError::Csv {
                path: path.to_path_buf(),
                source,
            })?;
        std::fs::write(path, text).map_err(|source| CompensateError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// A settled measurement of the relative displacement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelDispMeasurement {
    /// Amplitude of the mean of the two relative displacement sensors, in metres.
    pub amplitude_m: f64,
    /// Its phase of `cos ωt`, in degrees.
    pub phase_deg: f64,
    /// The housing's motion at ω: the largest amplitude of the four gap sensors' readings, in
    /// metres.
    pub housing_m: f64,
    /// The largest share of a coil's room (from its mean current to 0 A or to the current
    /// limit) that its current's amplitude at ω takes.
    pub coil_headroom_used: f64,
    /// Simulated time until the measurement was settled, in seconds.
    pub simulated_s: f64,
}

fn send(
    rig: &mut SimRig,
    link: &mut CommandLink,
    kind: CommandKind,
    freq_rad_s: f64,
) -> Result<(), CompensateError> {
    let ack = link
        .send(rig, kind)
        .map_err(|source| CompensateError::Plant {
            freq_rad_s,
            command: format!("{kind:?}"),
            source,
        })?;
    if ack.accepted {
        Ok(())
    } else {
        Err(CompensateError::Refused {
            freq_rad_s,
            command: format!("{kind:?}"),
            reason: ack.reason().to_string(),
        })
    }
}

/// Measures the settled relative displacement at `excitation_n` on a fresh rig with ideal sensors
/// and no cancellation.
pub fn measure_rel_disp(
    model: &Arc<RigModel>,
    freq_rad_s: f64,
    excitation_n: f64,
    static_n: f64,
    settle: &SettleOptions,
) -> Result<RelDispMeasurement, CompensateError> {
    let mut rig: SimRig = SimRig::new(Arc::clone(model), "compensation", Start::Levitating)?;
    let mut id = CommandLink::new();
    send(
        &mut rig,
        &mut id,
        CommandKind::SetFrequency { freq_rad_s },
        freq_rad_s,
    )?;
    send(
        &mut rig,
        &mut id,
        CommandKind::Excitation {
            amplitude_n: excitation_n,
            phase_deg: 0.0,
            static_n,
        },
        freq_rad_s,
    )?;
    let rate = model.rig.sample_rate_hz;
    let measure = |source| CompensateError::Measure { freq_rad_s, source };
    let window = settle.window.length(freq_rad_s, rate).map_err(measure)?;
    // Channel 0 the mean relative displacement, 1–4 the gap sensors, then the coil currents.
    const COILS: usize = alc_plant::COIL_CHANNELS;
    let mut bank = SyncBank::try_new(freq_rad_s, rate, 5 + COILS).map_err(measure)?;
    let mut coil_sums = [0.0; COILS];
    let limit_a = model.rig.magnets.current_limit_a;
    let max_samples = (settle.max_settle_s * rate).ceil() as u64;
    let mut block = SampleBlock::empty();
    let mut previous: Option<alc_engine::measure::Phasor> = None;
    loop {
        rig.next_block(&mut block, Duration::ZERO)
            .map_err(|source| CompensateError::Plant {
                freq_rad_s,
                command: "next_block".into(),
                source,
            })?;
        let first = block.header.first_sample;
        for i in 0..alc_plant::BLOCK_LEN {
            let mean = 0.5 * (block.rel_disp_m[0][i] + block.rel_disp_m[1][i]);
            let g = |k: usize| block.gap_m[k][i];
            let mut sample = [0.0; 5 + COILS];
            sample[..5].copy_from_slice(&[mean, g(0), g(1), g(2), g(3)]);
            for (c, sum) in coil_sums.iter_mut().enumerate() {
                sample[5 + c] = block.coil_current_a[c][i];
                *sum += block.coil_current_a[c][i];
            }
            bank.feed_sample(first + i as u64, &sample)
                .map_err(measure)?;
            if bank.samples() == window.samples {
                let fits = bank.fit_all().map_err(measure)?;
                let n = bank.samples() as f64;
                bank.reset();
                let coil_headroom_used = fits[5..]
                    .iter()
                    .zip(&coil_sums)
                    .map(|(f, sum)| {
                        let mean_a = sum / n;
                        let room_a = mean_a.min(limit_a - mean_a);
                        if room_a > 0.0 {
                            f.phasor.norm() / room_a
                        } else {
                            f64::INFINITY
                        }
                    })
                    .fold(0.0, f64::max);
                coil_sums = [0.0; COILS];
                let x = fits[0].phasor;
                if let Some(p) = previous
                    && (x - p).norm() <= settle.agree_rel * x.norm()
                {
                    let housing_m = fits[1..5]
                        .iter()
                        .map(|f| f.phasor.norm())
                        .fold(0.0, f64::max);
                    return Ok(RelDispMeasurement {
                        amplitude_m: x.norm(),
                        phase_deg: x.arg().to_degrees(),
                        housing_m,
                        coil_headroom_used,
                        simulated_s: (first + i as u64 + 1) as f64 / rate,
                    });
                }
                previous = Some(x);
            }
        }
        if rig.sample_index() >= max_samples {
            return Err(CompensateError::NotSettled {
                freq_rad_s,
                max_settle_s: settle.max_settle_s,
            });
        }
    }
}

/// The housing's travel to the touchdown bars, the nominal gap less the bars' clearance, in
/// metres (infinite without bars).
pub fn housing_travel_m(model: &RigModel) -> f64 {
    let t = &model.rig.touchdown;
    if t.enabled {
        model.rig.magnets.nominal_gap_m - t.clearance_m
    } else {
        f64::INFINITY
    }
}

/// The cancellation force per newton of excitation at `freq_rad_s` with the housing held still
/// and no magnet force at ω: the bearing's z force on the housing, `|k + jωc| / |k + k_r − m_r
/// ω² + jω(c + c_r)|`, from the bearing's z stiffness and damping and the rotor's mass and z
/// rail (the planning figure an operator has from the bearing's nominal coefficients).
pub fn cancellation_per_excitation(model: &RigModel, freq_rad_s: f64) -> f64 {
    let w = freq_rad_s;
    let (k, c) = (
        model.bearing.stiffness_n_m[2][2],
        model.bearing.damping_n_s_m[2][2],
    );
    let r = &model.rig.rotor;
    let bearing = k.hypot(w * c);
    let rotor =
        (k + r.support_stiffness[2] - r.mass_kg * w * w).hypot(w * (c + r.support_damping[2]));
    bearing / rotor
}

/// Finds the compensated excitation at one frequency.
pub fn compensate_one(
    model: &Arc<RigModel>,
    freq_rad_s: f64,
    opts: &CompensateOptions,
) -> Result<CompensationPoint, CompensateError> {
    let limit = model.rig.shaker_force_limit_n - opts.static_n.abs();
    if limit.is_nan() || limit <= 0.0 {
        return Err(CompensateError::Option {
            key: "static_n",
            value: opts.static_n,
            reason: "leaves no dynamic force within the shaker rating",
        });
    }
    // The cancellation the shaker can supply.
    let limit = limit.min(
        opts.cancellation_frac * model.rig.shaker_force_limit_n
            / cancellation_per_excitation(model, freq_rad_s),
    );
    let target = opts.target_m;
    let measure_full = |a: f64| measure_rel_disp(model, freq_rad_s, a, opts.static_n, &opts.settle);
    let measure = |a: f64| -> Result<f64, CompensateError> { Ok(measure_full(a)?.amplitude_m) };
    let within = |x: f64| ((x - target) / target).abs() <= opts.tolerance_frac;
    let point = |a: f64, x: f64| CompensationPoint {
        freq_rad_s,
        excitation_n: a,
        rel_disp_m: x,
    };
    let a_probe = opts.probe_n.min(limit);
    let probe = measure_full(a_probe)?;
    // The housing's motion is linear in the amplitude: the travel cap from the probe.
    let travel_m = housing_travel_m(model);
    let limit = if probe.housing_m > 0.0 {
        limit.min(opts.housing_travel_frac * travel_m / probe.housing_m * a_probe)
    } else {
        limit
    };
    // The coils' currents at ω are linear in the amplitude too: the current cap.
    let limit = if probe.coil_headroom_used > 0.0 {
        limit.min(opts.coil_headroom_frac / probe.coil_headroom_used * a_probe)
    } else {
        limit
    };
    let (a0, x0) = if a_probe > limit {
        (limit, measure(limit)?)
    } else {
        (a_probe, probe.amplitude_m)
    };
    if within(x0) {
        return Ok(point(a0, x0));
    }
    // The bracket [lo, hi] in amplitude, with x(lo) < target < x(hi) once both ends are known.
    // Each end is (amplitude in N, relative displacement in m).
    type End = Option<(f64, f64)>;
    let (mut lo, mut hi): (End, End) = if x0 < target {
        (Some((a0, x0)), None)
    } else {
        (None, Some((a0, x0)))
    };
    // The linear guess first; then bisection in log amplitude once bracketed.
    let mut guess = if x0 > 0.0 {
        (target / x0 * a0).min(limit)
    } else {
        limit
    };
    let mut best = (a0, x0);
    for _ in 0..opts.max_iterations {
        let x = measure(guess)?;
        if ((x - target) / target).abs() < ((best.1 - target) / target).abs() {
            best = (guess, x);
        }
        if within(x) {
            return Ok(point(guess, x));
        }
        if x < target {
            lo = Some((guess, x));
            if guess >= limit {
                // The target is beyond the shaker's rating: report the largest amplitude.
                return Ok(point(guess, x));
            }
        } else {
            hi = Some((guess, x));
        }
        guess = match (lo, hi) {
            (Some((a, _)), Some((b, _))) => (0.5 * (a.ln() + b.ln())).exp(),
            (Some((a, xa)), None) => (target / xa * a * 1.05).min(limit),
            (None, Some((b, xb))) => target / xb * b * 0.95,
            (None, None) => guess,
        };
    }
    Ok(point(best.0, best.1))
}

/// The force-frequency table at `freqs_rad_s` (thesis §4.6.1), frequencies computed in parallel
/// on the current rayon pool and returned in the order given.
pub fn compensate(
    model: &Arc<RigModel>,
    freqs_rad_s: &[f64],
    opts: &CompensateOptions,
) -> Result<CompensationTable, CompensateError> {
    for (key, value, ok) in [
        (
            "target_m",
            opts.target_m,
            opts.target_m.is_finite() && opts.target_m > 0.0,
        ),
        (
            "tolerance_frac",
            opts.tolerance_frac,
            opts.tolerance_frac > 0.0 && opts.tolerance_frac < 0.5,
        ),
        (
            "probe_n",
            opts.probe_n,
            opts.probe_n.is_finite() && opts.probe_n > 0.0,
        ),
        (
            "housing_travel_frac",
            opts.housing_travel_frac,
            opts.housing_travel_frac > 0.0 && opts.housing_travel_frac <= 1.0,
        ),
        (
            "cancellation_frac",
            opts.cancellation_frac,
            opts.cancellation_frac > 0.0 && opts.cancellation_frac <= 1.0,
        ),
        (
            "coil_headroom_frac",
            opts.coil_headroom_frac,
            opts.coil_headroom_frac > 0.0 && opts.coil_headroom_frac <= 1.0,
        ),
    ] {
        if !ok {
            return Err(CompensateError::Option {
                key,
                value,
                reason: "is out of range (target and probe positive, tolerance in (0, 0.5), shares in (0, 1])",
            });
        }
    }
    let points = freqs_rad_s
        .par_iter()
        .map(|f| compensate_one(model, *f, opts))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CompensationTable { points })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(bearing: &str) -> Arc<RigModel> {
        model_with(bearing, alc_sim::profile::DEFAULT_REJECTION)
    }

    fn model_with(bearing: &str, rejection: alc_sim::profile::Rejection) -> Arc<RigModel> {
        let dir = alc_sim::profile::profiles_dir();
        let mut rig = alc_sim::profile::RigConfig::load(&dir.join("rig/alctr-2017.toml")).unwrap();
        rig.control.rejection = rejection;
        let b =
            alc_sim::profile::BearingConfig::load(&dir.join(format!("bearings/{bearing}.toml")))
                .unwrap();
        Arc::new(RigModel::new(rig, b, None).unwrap())
    }

    /// Under the notch the stiff bearing's 5 µm at 650 rad/s needs more than the coils can give
    /// linearly: the excitation stops where a coil's current at ω takes the allowed share of its
    /// room, checked on the currents themselves (the sampled minimum of the most loaded coil
    /// stays above the 0 A floor by the rest of its room), and at the capped amplitude the
    /// target is not reached.
    #[test]
    fn the_coil_headroom_caps_the_excitation_before_a_coil_reaches_its_floor() {
        let m = model_with("stiff", alc_sim::profile::Rejection::Notch);
        let opts = CompensateOptions::default();
        let w = 650.0;
        let p = compensate_one(&m, w, &opts).unwrap();
        assert!(!p.reached(opts.target_m, opts.tolerance_frac), "{p:?}");
        let x = measure_rel_disp(&m, w, p.excitation_n, opts.static_n, &opts.settle).unwrap();
        assert!(
            (x.coil_headroom_used / opts.coil_headroom_frac - 1.0).abs() < 0.02,
            "{x:?}"
        );
        // Linear in the amplitude: twice the excitation uses twice the share.
        let y = measure_rel_disp(&m, w, 2.0 * p.excitation_n, opts.static_n, &opts.settle).unwrap();
        assert!(
            (y.coil_headroom_used / (2.0 * x.coil_headroom_used) - 1.0).abs() < 0.05,
            "{y:?} against {x:?}"
        );
    }

    /// With the force-free rejection the magnets leave the housing free at ω: at 120 rad/s the
    /// rotor and housing move nearly as one free 43 kg body, 5 µm of relative displacement is out
    /// of reach before the housing meets its bars, and the excitation stops where the housing's
    /// motion takes half its travel (by the free-body estimate a / ((m_r + m_h) ω²) within 5 %);
    /// at 650 rad/s the target is reached well inside the travel.
    #[test]
    fn the_housing_travel_caps_the_excitation_where_the_target_would_touch_down() {
        let m = model_with("soft", alc_sim::profile::Rejection::ForceFree);
        // The coils' cap alone would stop it first (at 120 rad/s their currents at ω cancel the
        // bias flux's negative stiffness over the free body's large motion): lifted here, so
        // that the travel cap is what binds.
        let opts = CompensateOptions {
            coil_headroom_frac: 1.0,
            ..CompensateOptions::default()
        };
        let travel = housing_travel_m(&m);
        assert!((travel - 3.5e-4).abs() < 1e-9, "{travel}");
        let w = 120.0;
        let p = compensate_one(&m, w, &opts).unwrap();
        assert!(!p.reached(opts.target_m, opts.tolerance_frac), "{p:?}");
        let x = measure_rel_disp(&m, w, p.excitation_n, opts.static_n, &opts.settle).unwrap();
        assert!((x.housing_m / (0.5 * travel) - 1.0).abs() < 0.01, "{x:?}");
        let mass = m.rig.rotor.mass_kg + m.rig.housing.mass_kg;
        let free = p.excitation_n / (mass * w * w);
        assert!(
            (x.housing_m / free - 1.0).abs() < 0.05,
            "{x:?} against {free}"
        );
        let p = compensate_one(&m, 650.0, &opts).unwrap();
        assert!(p.reached(opts.target_m, opts.tolerance_frac), "{p:?}");
        let x = measure_rel_disp(&m, 650.0, p.excitation_n, opts.static_n, &opts.settle).unwrap();
        assert!(x.housing_m < 0.5 * travel, "{x:?}");
    }

    /// The cancellation per newton of excitation agrees with what the campaign's runs asked of
    /// the shaker (soft, 350 N at 1280 rad/s: 1537.3 N on the first step), and the stiff
    /// bearing's 5 µm at 1280 rad/s, whose cancellation would exceed the shaker, is capped at 80 %
    /// of its 1110 N.
    #[test]
    fn the_excitation_stops_where_its_cancellation_would_exceed_the_shaker() {
        let ratio = cancellation_per_excitation(&model("soft"), 1280.0);
        assert!((ratio * 350.0 / 1537.3 - 1.0).abs() < 0.01, "{ratio}");
        let m = model("stiff");
        let opts = CompensateOptions::default();
        let ratio = cancellation_per_excitation(&m, 1280.0);
        let p = compensate_one(&m, 1280.0, &opts).unwrap();
        assert!(!p.reached(opts.target_m, opts.tolerance_frac), "{p:?}");
        assert!(
            (p.excitation_n * ratio / (0.8 * 1110.0) - 1.0).abs() < 1e-9,
            "{p:?}"
        );
    }

    #[test]
    fn table_round_trips_through_csv_bit_for_bit() {
        let t = CompensationTable {
            points: vec![
                CompensationPoint {
                    freq_rad_s: 120.0,
                    excitation_n: 68.612_345_678_9,
                    rel_disp_m: 5.000_1e-6,
                },
                CompensationPoint {
                    freq_rad_s: 2750.0,
                    excitation_n: 1.0 / 3.0,
                    rel_disp_m: 4.99e-6,
                },
            ],
        };
        let text = t.to_csv_string().unwrap();
        assert_eq!(
            text,
            "freq_rad_s,excitation_n,rel_disp_m\n\
             120.0,68.6123456789,5.0001e-6\n\
             2750.0,0.3333333333333333,4.99e-6\n"
        );
        let back = CompensationTable::from_csv_str(&text, Path::new("c.csv")).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.excitation_at(2750.0), Some(1.0 / 3.0));
        assert!(t.points[0].reached(5e-6, 0.01));
    }

    #[test]
    fn a_bad_table_is_refused_with_file_line_and_value() {
        let e = CompensationTable::from_csv_str(
            "freq_rad_s,excitation_n,rel_disp_m\n120,abc,5e-6\n",
            Path::new("dir/compensation-soft.csv"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("compensation-soft.csv, line 2"), "{e}");
        assert!(e.contains("excitation_n 'abc'"), "{e}");
        let e = CompensationTable::from_csv_str("f,a\n", Path::new("x.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("header 'f,a'"), "{e}");
        let e = CompensationTable::from_csv_str(
            "freq_rad_s,excitation_n,rel_disp_m\n120,50,5e-6\n205,-1,5e-6\n",
            Path::new("c.csv"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("c.csv, line 3: excitation_n '-1'"), "{e}");
        let e = CompensationTable::from_csv_str("", Path::new("c.csv")).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
    }
}
