//! The simulated rig as a [`Plant`]: the linear part advanced exactly, the magnets, controllers,
//! contact and sensors evaluated once per 100 µs sample and held over the step (DESIGN §3).
//!
//! [`RigModel`] is everything fixed by the profiles (it is shared between the runs of a
//! campaign); [`SimRig`] is one running rig. The step loop allocates nothing.

use std::any::{Any, TypeId};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use alc_plant::{
    Ack, BLOCK_LEN, Command, CommandKind, ErrorValues, PhaseClock, Plant, PlantError, PlantInfo,
    PlantKind, PlantLimits, SampleBlock, ShakerSettings, StatusFlags,
};
use nalgebra::DMatrix;

use crate::chacha::NoiseStream;
use crate::control::{Amplifier, Notch, PairBank, PairControllers, Pid, Rejector, clamp_ordered};
use crate::magnet::{ForceTable, MagnetCircuit};
use crate::model::{BlockStepper, Drive, Mechanics, STATES, Stepper, z_row};
use crate::profile::{BearingConfig, ErrorModel, ProfileError, RigConfig};
use crate::rejection::{ForceFreeLanes, SHAKER_INPUTS};
use crate::sensors::{Acquisition, accelerometer_row, gap_sensor, point_row};
use crate::stability::{self, NotchChoice, OperatingPoint};

/// Why a rig cannot be built or a setting cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error("{0}")]
    Unstable(String),
    #[error("no static equilibrium: {0}")]
    NoEquilibrium(String),
    /// Newton's method on the levitated statics stopped without a solution.
    #[error(
        "{}: the static equilibrium did not converge in {iterations} Newton iterations (residual '{residual:.3e}'); check control.kp_a_m, control.ki_a_m_s, the magnets and the bearing's stiffness_n_m",
        path.display()
    )]
    EquilibriumNotConverged {
        path: PathBuf,
        iterations: usize,
        residual: f64,
    },
    /// The stability analysis could not compute the closed loop's eigenvalues (boxed: it is
    /// the largest variant).
    #[error(transparent)]
    Eigenvalues(#[from] Box<EigenvaluesError>),
}

/// The closed-loop eigenvalues of the levitation loop could not be computed.
#[derive(Debug, thiserror::Error)]
#[error(
    "{}: the levitation loop's closed-loop eigenvalues did not converge for frequency '{freq_rad_s}' rad/s (notch depth '{depth}', bearing '{bearing}'); check control.kp_a_m, control.ki_a_m_s, control.kd_a_s_m and the stiffnesses of the rig and bearing profiles",
    path.display()
)]
pub struct EigenvaluesError {
    pub path: PathBuf,
    pub bearing: String,
    pub freq_rad_s: f64,
    pub depth: f64,
    #[source]
    pub source: stability::EigenError,
}

/// The lowest test frequency the simulated rig accepts, in rad/s.
///
/// A run measures about 22 windows of at least ten periods (settle, uncontrolled, two test
/// forces, up to seven adaptive iterations, each ending when two windows agree); at 10 rad/s a
/// window is 6.3 s and such a run about 140 s of plant time, well within the test plan's
/// 600 s, with room for slow settling. Below it a run would not settle in reasonable time.
pub const MIN_TEST_FREQ_RAD_S: f64 = 10.0;

/// Everything about the rig that the profiles fix.
#[derive(Debug)]
pub struct RigModel {
    pub rig: RigConfig,
    pub bearing: BearingConfig,
    pub errors: Option<ErrorModel>,
    pub mech: Mechanics,
    /// Continuous `A` and `B`.
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub table: ForceTable,
    /// Bias currents of the top and bottom coils, in amperes.
    pub bias_top_a: f64,
    pub bias_bottom_a: f64,
    /// Unit twist vector of the gap readings (see `control`).
    pub twist: [f64; 4],
    /// The bearing's z force on the housing, over the state.
    bearing_row: [f64; STATES],
    notch_cache: Mutex<HashMap<u64, NotchChoice>>,
    /// The steppers built from this model, per stepper type and test frequency
    /// ([`Self::stepper`]).
    stepper_cache: Mutex<HashMap<(TypeId, u64), Box<dyn Any + Send>>>,
    /// The exact discretizations `(Φ, Γ)` of this model, per test frequency
    /// ([`Self::discretized`]).
    discretized_cache: Mutex<HashMap<u64, Arc<Discretized>>>,
}

/// `(Φ, Γ)` of [`crate::model::discretize`].
pub type Discretized = (DMatrix<f64>, DMatrix<f64>);

/// The unit vector orthogonal to the three rigid-body patterns of the four gap readings.
fn twist_vector(sensors: &[[f64; 3]; 4]) -> [f64; 4] {
    let cols: Vec<[f64; 4]> = (0..3)
        .map(|c| {
            let mut v = [0.0; 4];
            for (i, s) in sensors.iter().enumerate() {
                v[i] = [1.0, s[1], -s[0]][c];
            }
            v
        })
        .collect();
    let dot = |a: &[f64; 4], b: &[f64; 4]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut basis: Vec<[f64; 4]> = Vec::new();
    for c in cols.iter().chain(
        [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
        .iter(),
    ) {
        let mut v = *c;
        for b in &basis {
            let d = dot(&v, b);
            for k in 0..4 {
                v[k] -= d * b[k];
            }
        }
        let n = dot(&v, &v).sqrt();
        if n > 1e-9 {
            basis.push(v.map(|x| x / n));
        }
        if basis.len() == 4 {
            break;
        }
    }
    // The fourth vector is orthogonal to the three rigid patterns when they are independent.
    basis.get(3).copied().unwrap_or([0.5, -0.5, 0.5, -0.5])
}

impl RigModel {
    /// Builds the model; `errors` is the error model used by seeded realizations.
    pub fn new(
        rig: RigConfig,
        bearing: BearingConfig,
        errors: Option<ErrorModel>,
    ) -> Result<Self, SimError> {
        let mech = Mechanics::new(&rig, &bearing);
        let (a, b) = mech.continuous();
        let m = &rig.magnets;
        let table = match &m.table_csv {
            Some(p) => ForceTable::from_csv_file(p).map_err(|e| {
                ProfileError::invalid(&rig.source, "magnets.table_csv", e.to_string())
            })?,
            None => ForceTable::generate(
                &MagnetCircuit {
                    turns: m.turns,
                    pole_area_m2: m.pole_area_m2,
                    fringing: m.fringing,
                    saturation_t: m.saturation_t,
                    saturation_sharpness: m.saturation_sharpness,
                },
                m.table_gap_min_m,
                m.table_gap_max_m,
                m.table_gap_points,
                m.current_limit_a,
                m.table_current_points,
            )
            .map_err(|e| ProfileError::invalid(&rig.source, "magnets", e.to_string()))?,
        };
        let clr = rig.touchdown.clearance_m;
        let (gmin, gmax) = (0.5 * clr, 2.0 * m.nominal_gap_m - 0.5 * clr);
        if m.enabled {
            table.covers(gmin, gmax, m.current_limit_a).map_err(|reason| {
                ProfileError::invalid(
                    &rig.source,
                    "magnets.table_gap_min_m",
                    format!(
                        "the force table is too small for the operating range (gaps {gmin:.2e} to {gmax:.2e} m, currents 0 to {} A): {reason}",
                        m.current_limit_a
                    ),
                )
            })?;
        }
        // Top bias: the four pairs carry both bodies' weight and the design preload at the
        // nominal gap, with the bottom bias a fixed fraction of the top.
        let load_n =
            (rig.rotor.mass_kg + rig.housing.mass_kg) * rig.gravity_m_s2 + rig.design_preload_n;
        let per_pair = load_n / 4.0;
        let g0 = m.nominal_gap_m;
        let net = |it: f64| table.force_n(g0, it).0 - table.force_n(g0, m.bias_ratio * it).0;
        let (bias_top_a, bias_bottom_a) = if m.enabled {
            if net(m.current_limit_a) < per_pair {
                return Err(ProfileError::invalid(
                    &rig.source,
                    "magnets.current_limit_a",
                    format!(
                        "the magnets cannot carry the static load '{load_n:.1} N' at the nominal gap within '{} A'",
                        m.current_limit_a
                    ),
                )
                .into());
            }
            let (mut lo, mut hi) = (0.0, m.current_limit_a);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if net(mid) < per_pair {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let top = 0.5 * (lo + hi);
            (top, m.bias_ratio * top)
        } else {
            (0.0, 0.0)
        };
        let bf = mech.bearing_force_row();
        let bearing_row = std::array::from_fn(|i| bf[i]);
        let twist = twist_vector(&rig.gap_sensors_m);
        Ok(RigModel {
            rig,
            bearing,
            errors,
            mech,
            a,
            b,
            table,
            bias_top_a,
            bias_bottom_a,
            twist,
            bearing_row,
            notch_cache: Mutex::new(HashMap::new()),
            stepper_cache: Mutex::new(HashMap::new()),
            discretized_cache: Mutex::new(HashMap::new()),
        })
    }

    /// The notch used at `freq_rad_s`: the profile's fixed depth if it keeps the margin, else the
    /// deepest of the ladder that does. Cached per frequency.
    pub fn notch_for(&self, freq_rad_s: f64) -> Result<NotchChoice, SimError> {
        let key = freq_rad_s.to_bits();
        if let Ok(cache) = self.notch_cache.lock()
            && let Some(c) = cache.get(&key)
        {
            return Ok(*c);
        }
        let choice = stability::choose_notch(self, freq_rad_s)?;
        if let Ok(mut cache) = self.notch_cache.lock() {
            cache.insert(key, choice);
        }
        Ok(choice)
    }

    /// Most steppers [`Self::stepper`] keeps; past it the cache starts again (a console left
    /// open all day may try many frequencies).
    const STEPPER_CACHE_MAX: usize = 64;

    /// The stepper of this model at `freq_rad_s`, in its initial state: `S::new(a, b,
    /// freq_rad_s, dt)`, built once per stepper type and frequency and cloned after. Every run
    /// of a campaign builds a rig at 0 rad/s and moves it to its cell's frequency, and the
    /// block-diagonal discretization (a matrix exponential per block) was about 3 % of a
    /// campaign's CPU (`perf`, issue 17); a clone has the same bits.
    pub fn stepper<S: Stepper>(&self, freq_rad_s: f64) -> S {
        let key = (TypeId::of::<S>(), freq_rad_s.to_bits());
        if let Ok(cache) = self.stepper_cache.lock()
            && let Some(s) = cache.get(&key).and_then(|b| b.downcast_ref::<S>())
        {
            return s.clone();
        }
        let s = S::new(&self.a, &self.b, freq_rad_s, self.rig.dt_s());
        if let Ok(mut cache) = self.stepper_cache.lock() {
            if cache.len() >= Self::STEPPER_CACHE_MAX {
                cache.clear();
            }
            cache.insert(key, Box::new(s.clone()));
        }
        s
    }

    /// `discretize(a, b, freq_rad_s, dt)`, computed once per frequency. The stability analysis
    /// reads it for every closed loop (the pre-flight's designs, and each run's rejection carried
    /// to its operating point, with the shakers' response at ω): a matrix exponential of about
    /// a million instructions each time, about 5 % of a force-free campaign's CPU.
    pub fn discretized(&self, freq_rad_s: f64) -> Arc<Discretized> {
        let key = freq_rad_s.to_bits();
        if let Ok(cache) = self.discretized_cache.lock()
            && let Some(d) = cache.get(&key)
        {
            return Arc::clone(d);
        }
        let d = Arc::new(crate::model::discretize(
            &self.a,
            &self.b,
            freq_rad_s,
            self.rig.dt_s(),
        ));
        if let Ok(mut cache) = self.discretized_cache.lock() {
            if cache.len() >= Self::STEPPER_CACHE_MAX {
                cache.clear();
            }
            cache.insert(key, Arc::clone(&d));
        }
        d
    }

    /// A fresh set of pair controllers with a notch of `depth` at `freq_rad_s`, with the rig
    /// profile's amplifiers (the design the stability pre-flight checks).
    pub fn controllers(&self, freq_rad_s: f64, depth: f64) -> PairControllers {
        self.controllers_with(freq_rad_s, depth, &ErrorValues::default())
    }

    /// [`Self::controllers`] of the realization `e`: the amplifiers' first-order bandwidth is
    /// `magnets.amplifier_bandwidth_rad_s · (1 + e.amplifier_bandwidth_error)`, common to the
    /// four pairs (see `ErrorModel::amplifier_bandwidth`).
    pub fn controllers_with(
        &self,
        freq_rad_s: f64,
        depth: f64,
        e: &ErrorValues,
    ) -> PairControllers {
        let c = &self.rig.control;
        let m = &self.rig.magnets;
        let dt = self.rig.dt_s();
        let pid = Pid::new(
            c.kp_a_m,
            c.ki_a_m_s,
            c.kd_a_s_m,
            c.derivative_filter_rad_s,
            dt,
        );
        let notch = Notch::new(freq_rad_s, c.notch_width, depth, dt);
        let bandwidth_rad_s = m.amplifier_bandwidth_rad_s * (1.0 + e.amplifier_bandwidth_error);
        let amp = Amplifier::new(bandwidth_rad_s, m.amplifier_slew_a_s, dt);
        PairControllers {
            pid: [pid.clone(), pid.clone(), pid.clone(), pid],
            notch: [notch.clone(), notch.clone(), notch.clone(), notch],
            amp: [amp.clone(), amp.clone(), amp.clone(), amp],
            twist: self.twist,
            rejection: None,
        }
    }

    /// The plant's limits as the seam reports them.
    ///
    /// Test frequencies run from [`MIN_TEST_FREQ_RAD_S`] to a quarter of the sample rate
    /// (π·fs/2 rad/s: the notch and the exact discretization are designed for tones well below
    /// the Nyquist frequency π·fs). The static preload runs from 0 (the excitation shaker only
    /// pushes the rotor down) to the shaker's rating; whether the magnets carry it is the
    /// physics' business, seen as a touchdown.
    pub fn limits(&self) -> PlantLimits {
        let shaker_force_n = self.rig.shaker_force_limit_n;
        PlantLimits {
            shaker_force_n,
            coil_current_a: self.rig.magnets.current_limit_a,
            nominal_gap_m: self.rig.magnets.nominal_gap_m,
            touchdown_gap_m: self.rig.touchdown.clearance_m,
            accel_range_m_s2: self.rig.accel_range_m_s2,
            housing_mass_kg: self.rig.housing.mass_kg,
            freq_min_rad_s: MIN_TEST_FREQ_RAD_S,
            freq_max_rad_s: std::f64::consts::PI * self.rig.sample_rate_hz / 2.0,
            static_min_n: 0.0,
            static_max_n: shaker_force_n,
            design_preload_n: self.rig.design_preload_n,
        }
    }
}

/// A linear ramp of one shaker quantity.
#[derive(Debug, Clone, Copy, Default)]
struct Ramp {
    from: f64,
    to: f64,
    start: u64,
    len: u64,
}

impl Ramp {
    /// Whether the ramp has reached its target by sample `k` (it then stays there).
    #[inline]
    fn settled(&self, k: u64) -> bool {
        k >= self.start + self.len || self.len == 0
    }

    #[inline]
    fn value(&self, k: u64) -> f64 {
        if self.settled(k) {
            self.to
        } else if k <= self.start {
            self.from
        } else {
            self.from + (self.to - self.from) * ((k - self.start) as f64 / self.len as f64)
        }
    }

    fn retarget(&mut self, to: f64, k: u64, len: u64) {
        self.from = self.value(k);
        self.to = to;
        self.start = k;
        self.len = len;
    }
}

/// Shaker quantities that ramp: excitation (cos, sin, static), cancellation (cos, sin).
const EXC_A: usize = 0;
const EXC_B: usize = 1;
const EXC_STATIC: usize = 2;
const CAN_A: usize = 3;
const CAN_B: usize = 4;

/// Size of the accelerometer delay line, in samples.
const DELAY_LEN: usize = 1024;

/// The most normal draws a sample takes: its gap sensors', its accelerometers' and its two
/// displacement probes'.
const NORMALS_PER_SAMPLE: usize = alc_plant::GAP_CHANNELS + alc_plant::MAX_ACCELEROMETERS + 2;

/// Quantities derived from an error realization.
#[derive(Debug, Clone)]
struct Derived {
    /// z rows of the (shifted) actuator points: gap and force both use the true point.
    act_rows: [[f64; 6]; 4],
    /// z rows of the nominal actuator corners, where the touchdown bars are.
    bar_rows: [[f64; 6]; 4],
    /// Each pair's pole faces above nominal, in metres (`ErrorValues::actuator_offset_z_m`):
    /// the top air gap is `g0 + δ − z`, the bottom one `g0 − δ + z`.
    act_z_offset_m: [f64; 4],
    /// The load cells of the shaker force channels (excitation, cancellation).
    load_cells: [LoadCell; 2],
    /// The gap sensors' rows over the housing's displacement, by column: `gap_cols[j][i]` is
    /// sensor `i`'s coefficient of displacement `j`, so that the four readings are summed side
    /// by side (they vectorize; one dot product per sensor did not).
    gap_cols: [[f64; 4]; 6],
    gap_consts: [f64; 4],
    /// The accelerometers' rows (tilt, cross-talk, gain) on the housing's filtered acceleration
    /// 6-vector (see [`Acquisition`]).
    accel_rows: Vec<[f64; 6]>,
    /// Accelerometer 0's delay (`None`: no phase lag).
    accel_lag: Option<Lag>,
    rel_rows: [([f64; 6], [f64; 6]); 2],
    /// The bearing's z force on the housing (the truth channel), over the stepper's own state
    /// order.
    bearing_out: OutRow,
}

/// Accelerometer 0's phase lag as a delay of `d` samples, read by cubic Lagrange interpolation
/// through the samples `i − 1`, `i`, `i + 1` and `i + 2` (the last at most the current one),
/// where `i = ⌊k − d⌋ = k − w` with `w = ⌈d⌉`: the interpolation's offset `w − d` and its
/// weights are the same at every sample, so the delay is a fixed four-tap filter over the
/// readings (issue 17: computed sample by sample from `k − d` in floats it cost about 45
/// instructions a step). The first `w + 1` samples after a reset, for which `k − d < 1`,
/// read 0.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Lag {
    /// `w = ⌈d⌉`, at least 1 and below [`DELAY_LEN`] − 3.
    whole: usize,
    /// The Lagrange weights at the offset `w − d` (nodes −1, 0, 1, 2).
    weights: [f64; 4],
}

impl Lag {
    /// The lag of a delay of `d` samples, `None` for none (`d ≤ 0`).
    fn of(d: f64) -> Option<Lag> {
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let w = d.ceil();
        // Exact for `d ≥ 0.5`, where `w` and `d` are within a factor 2 of each other
        // (Sterbenz); below, `1 − d` is rounded once.
        let f = w - d;
        Some(Lag {
            whole: w as usize,
            weights: [
                -f * (f - 1.0) * (f - 2.0) / 6.0,
                (f + 1.0) * (f - 1.0) * (f - 2.0) / 2.0,
                -(f + 1.0) * f * (f - 2.0) / 2.0,
                (f + 1.0) * f * (f - 1.0) / 6.0,
            ],
        })
    }

    /// Accelerometer 0's readings of the block from sample `first`, delayed in place; `ring`
    /// keeps the readings of the last [`DELAY_LEN`] samples, `line` is the scratch line of
    /// readings the taps read.
    #[inline(always)]
    fn delay_block(
        &self,
        ring: &mut [f64; DELAY_LEN],
        first: u64,
        reading: &mut [f64; BLOCK_LEN],
        line: &mut [f64; DELAY_LEN + BLOCK_LEN],
    ) {
        // The line: the `w + 1` readings before the block (from the ring of past readings; 0
        // before the first sample), then the block's, which the ring keeps for the next blocks.
        let back = self.whole + 1;
        for (j, x) in line.iter_mut().take(back).enumerate() {
            let k = (first as usize + DELAY_LEN * 2 + j).wrapping_sub(back);
            *x = ring[k % DELAY_LEN];
        }
        for (n, r) in reading.iter().enumerate() {
            line[back + n] = *r;
            ring[(first as usize + n) % DELAY_LEN] = *r;
        }
        // Sample `first + n` reads the line from `n` (its tap `i − 1`) to `n + last_tap`.
        let [w0, w1, w2, w3] = self.weights;
        let last = self.last_tap();
        if let (Some(l0), Some(l3)) = (line.get(..BLOCK_LEN + 3), line.get(last..last + BLOCK_LEN))
        {
            for (n, (r, p3)) in reading.iter_mut().zip(l3).enumerate() {
                *r = w0 * l0[n] + w1 * l0[n + 1] + w2 * l0[n + 2] + w3 * p3;
            }
        }
        let silent = self.silent();
        if first < silent {
            for (n, r) in reading.iter_mut().enumerate() {
                if first + (n as u64) < silent {
                    *r = 0.0;
                }
            }
        }
    }

    /// The samples before the first interpolated one (`k − d < 1`).
    fn silent(&self) -> u64 {
        self.whole as u64 + 1
    }

    /// The offset of the last tap from the first in a line of readings: `3`, or `2` where the
    /// tap `i + 2` would be a future sample (`w = 1`) and the current one is read instead.
    fn last_tap(&self) -> usize {
        self.whole.min(2) + 1
    }
}

/// A load cell between a shaker and the body it drives: it reports `gain` times the applied
/// force, its dynamic part lagging by `φ` at the test frequency. The lag is exact for the
/// quadrature amplitudes `A cos ωt + B sin ωt` of a settled shaker (`A cos(ωt − φ) + B sin(ωt −
/// φ)`); during a 20 ms ramp it applies to the instantaneous amplitudes. The static preload is
/// reported times the gain (a strain-gauge cell reads it).
#[derive(Debug, Clone, Copy)]
struct LoadCell {
    /// The reported over the commanded force: `(1 + load-cell gain)(1 + shaker force gain)`.
    gain: f64,
    cos_lag: f64,
    sin_lag: f64,
    /// Whether there is a lag at all (none keeps the ideal channel's bits).
    lags: bool,
}

impl LoadCell {
    fn new(e: &ErrorValues, shaker: usize) -> Self {
        let lag = e.load_cell_phase_lag_deg[shaker].to_radians();
        LoadCell {
            gain: (1.0 + e.load_cell_gain[shaker]) * (1.0 + e.shaker_force_gain[shaker]),
            cos_lag: lag.cos(),
            sin_lag: lag.sin(),
            lags: lag != 0.0,
        }
    }

    /// The reading of a commanded force `fixed + a cos θ + b sin θ` (`now` is the commanded
    /// dynamic part, `c`, `s` are `cos θ`, `sin θ`).
    #[inline(always)]
    fn reading(&self, fixed: f64, now: f64, a: f64, b: f64, c: f64, s: f64) -> f64 {
        let dynamic = if self.lags {
            (a * self.cos_lag - b * self.sin_lag) * c + (a * self.sin_lag + b * self.cos_lag) * s
        } else {
            now
        };
        self.gain * (fixed + dynamic)
    }
}

/// One output of the linear part, `c · x`, with `c` over the stepper's own state order.
///
/// The zeros are dropped where most of the row is zero: the bearing's z force reaches only the
/// 4 states of the z block, and the dense 24-term product cost about 80 instructions a row, 8 %
/// of a step (issue 17). The sparse entries sit in fixed arrays (a `Vec` of pairs cost about 50
/// instructions for 4 terms, with a bounds check and a zero per term). Dropping a zero term
/// changes no sum; the sparse sum runs in index order from −0.0, as `Iterator::sum` does, the
/// dense one as [`dot_state`] does.
#[derive(Debug, Clone)]
struct OutRow {
    /// The whole row, when more than [`OutRow::SPARSE_MAX`] entries are non-zero.
    dense: Option<[f64; STATES]>,
    /// The state indices of the non-zero entries, then zeros, when the row is sparse.
    state: [usize; Self::SPARSE_MAX],
    /// Their coefficients, then zeros.
    coef: [f64; Self::SPARSE_MAX],
    /// The groups of four entries that hold the non-zero ones: each group is summed whole (a
    /// zero term adds nothing), so that the sum has no count to test term by term.
    groups: usize,
}

impl OutRow {
    /// Rows with at most this many non-zero entries are summed sparsely.
    const SPARSE_MAX: usize = 8;

    fn new(row: &[f64; STATES]) -> Self {
        let nonzero: Vec<(usize, f64)> = row
            .iter()
            .enumerate()
            .filter(|(_, c)| **c != 0.0)
            .map(|(i, c)| (i, *c))
            .collect();
        let mut out = OutRow {
            dense: None,
            state: [0; Self::SPARSE_MAX],
            coef: [0.0; Self::SPARSE_MAX],
            groups: nonzero.len().div_ceil(4),
        };
        if nonzero.len() > Self::SPARSE_MAX {
            out.dense = Some(*row);
        } else {
            // Padding terms read a state the row reads anyway, so that a NaN state gives the NaN
            // sum it gives without them.
            out.state = [nonzero.first().map_or(0, |(i, _)| *i); Self::SPARSE_MAX];
            for (k, (i, c)) in nonzero.into_iter().enumerate() {
                out.state[k] = i;
                out.coef[k] = c;
            }
        }
        out
    }

    /// The output at state `x` (stepper order).
    #[inline(always)]
    fn at(&self, x: &[f64; STATES]) -> f64 {
        match &self.dense {
            Some(row) => dot_state(row, x),
            None => {
                let mut v = -0.0;
                let terms = self.state.chunks_exact(4).zip(self.coef.chunks_exact(4));
                for (states, coefs) in terms.take(self.groups) {
                    for t in 0..4 {
                        // `states[t]` is an index of `row`, below `STATES`; a padding term is
                        // `0 · x[i]` of a state `i` the row reads.
                        v += coefs[t] * x[states[t]];
                    }
                }
                v
            }
        }
    }
}

/// `a · b` with four partial sums (a fixed order, so results are reproducible).
#[inline(always)]
fn dot_state(a: &[f64; STATES], b: &[f64; STATES]) -> f64 {
    let mut s = [0.0; 4];
    // Constant indices (no bounds checks), so that the loop unrolls and the sums vectorize.
    for c in 0..STATES / 4 {
        for k in 0..4 {
            s[k] += a[4 * c + k] * b[4 * c + k];
        }
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// What the rig does when it is started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Levitating at the static equilibrium with the design preload applied.
    Levitating,
    /// Resting on the touchdown bars, magnets off, no shaker force.
    Landed,
}

/// One running simulated rig.
#[derive(Debug, Clone)]
pub struct SimRig<S: Stepper = BlockStepper> {
    model: Arc<RigModel>,
    info: PlantInfo,
    start: Start,
    stepper: S,
    ctrl: PairControllers,
    errors: ErrorValues,
    derived: Derived,
    rng: NoiseStream,
    k: u64,
    seq: u64,
    freq_rad_s: f64,
    notch: NotchChoice,
    /// The angle of the test frequency at each sample: the seam's phase clock, the one the
    /// measurement fits against.
    clock: PhaseClock,
    ramps: [Ramp; 5],
    settings: ShakerSettings,
    levitating: bool,
    gap_ref: Ramp,
    last_command_id: u64,
    /// The accelerometers' anti-alias filter, shared by every accelerometer and the truth
    /// channel: it filters the housing's 6-vector, which each row then reads.
    acquisition: Acquisition,
    delay: Box<[f64; DELAY_LEN]>,
    /// The step loop's per-block buffers (taken for a block, put back at its end): kept rather
    /// than made and zeroed for each block, which cost a memset of 26 kB a block.
    scratch: Option<Box<BlockScratch>>,
}

/// What the step loop's first pass leaves for its second, sample by sample (see
/// [`SimRig::run_block`]), and the block's normal draws.
#[derive(Debug, Clone)]
struct BlockScratch {
    /// The block's normal draws, in the order the samples use them.
    normals: [f64; BLOCK_LEN * NORMALS_PER_SAMPLE],
    /// The housing's displacement and velocity, coordinate by coordinate.
    hq: [[f64; BLOCK_LEN]; 6],
    hv: [[f64; BLOCK_LEN]; 6],
    /// The rotor's z, α and β.
    rq: [[f64; BLOCK_LEN]; 3],
    /// The housing's filtered acceleration, coordinate by coordinate.
    acc: [[f64; BLOCK_LEN]; 6],
    /// Accelerometer 0's readings before its lag: the ones of earlier blocks its taps reach
    /// back to, then the block's own.
    lag_line: [f64; DELAY_LEN + BLOCK_LEN],
}

impl BlockScratch {
    fn new() -> Box<Self> {
        Box::new(BlockScratch {
            normals: [0.0; BLOCK_LEN * NORMALS_PER_SAMPLE],
            hq: [[0.0; BLOCK_LEN]; 6],
            hv: [[0.0; BLOCK_LEN]; 6],
            rq: [[0.0; BLOCK_LEN]; 3],
            acc: [[0.0; BLOCK_LEN]; 6],
            lag_line: [0.0; DELAY_LEN + BLOCK_LEN],
        })
    }
}

/// The z rows of four points by column, so that their four z motions are computed side by
/// side: `ZRows::z` gives [`z_of`] of each row, operation for operation.
#[derive(Debug, Clone, Copy)]
struct ZRows {
    /// Each row's coefficient of α (`row[3]`).
    alpha: [f64; 4],
    /// Each row's coefficient of β (`row[4]`).
    beta: [f64; 4],
}

impl ZRows {
    fn of(rows: &[[f64; 6]; 4]) -> Self {
        ZRows {
            alpha: rows.map(|r| r[3]),
            beta: rows.map(|r| r[4]),
        }
    }

    #[inline(always)]
    fn z(&self, u: &[f64; 6]) -> [f64; 4] {
        std::array::from_fn(|i| u[2] + self.alpha[i] * u[3] + self.beta[i] * u[4])
    }
}

/// The z motion of a point from its z row `[0, 0, 1, y, −x, 0]` (see `model::z_row`).
#[inline(always)]
fn z_of(row: &[f64; 6], u: &[f64; 6]) -> f64 {
    z_at(row, u[2], u[3], u[4])
}

/// [`z_of`] from a body's z, α and β.
#[inline(always)]
fn z_at(row: &[f64; 6], z: f64, alpha: f64, beta: f64) -> f64 {
    z + row[3] * alpha + row[4] * beta
}

impl<S: Stepper> SimRig<S> {
    /// A rig named `name`, started as `start`.
    pub fn new(model: Arc<RigModel>, name: &str, start: Start) -> Result<Self, SimError> {
        let dt = model.rig.dt_s();
        let stepper = model.stepper::<S>(0.0);
        let info = PlantInfo {
            name: name.to_string(),
            kind: PlantKind::Sim,
            sample_rate_hz: model.rig.sample_rate_hz,
            accelerometers: model.rig.accelerometers_m.len(),
            has_truth: true,
            limits: model.limits(),
        };
        let ctrl = model.controllers(0.0, 1.0);
        let errors = ErrorValues::default();
        let derived = Self::derive(&model, &errors, 0.0, &stepper);
        let mut rig = SimRig {
            info,
            start,
            stepper,
            ctrl,
            rng: NoiseStream::seed_from_u64(errors.noise_seed),
            errors,
            derived,
            k: 0,
            seq: 0,
            freq_rad_s: 0.0,
            notch: NotchChoice::none(),
            clock: PhaseClock::new(0.0, model.rig.sample_rate_hz),
            ramps: [Ramp::default(); 5],
            settings: ShakerSettings::default(),
            levitating: false,
            gap_ref: Ramp::default(),
            last_command_id: 0,
            acquisition: Acquisition::new(model.rig.accel_filter, dt),
            delay: Box::new([0.0; DELAY_LEN]),
            scratch: Some(BlockScratch::new()),
            model,
        };
        rig.reset_state()?;
        Ok(rig)
    }

    /// The shared model.
    pub fn model(&self) -> &Arc<RigModel> {
        &self.model
    }

    /// Index of the next sample.
    pub fn sample_index(&self) -> u64 {
        self.k
    }

    /// The notch in use.
    pub fn notch(&self) -> NotchChoice {
        self.notch
    }

    /// The error values in effect.
    pub fn errors(&self) -> &ErrorValues {
        &self.errors
    }

    /// Physical state `i` (see `model`).
    pub fn state(&self, i: usize) -> f64 {
        self.stepper.get(i)
    }

    /// Integral terms of the four pair controllers, in amperes.
    pub fn integrals_a(&self) -> [f64; 4] {
        std::array::from_fn(|i| self.ctrl.pid[i].integral_a)
    }

    fn derive(model: &RigModel, e: &ErrorValues, freq_rad_s: f64, stepper: &S) -> Derived {
        let rig = &model.rig;
        let g0 = rig.magnets.nominal_gap_m;
        let mut gap_rows = [[0.0; 6]; 4];
        let mut gap_consts = [0.0; 4];
        for i in 0..4 {
            let (row, c) = gap_sensor(rig.gap_sensors_m[i], g0, e, i);
            gap_rows[i] = row;
            gap_consts[i] = c;
        }
        let act_rows = std::array::from_fn(|i| {
            let p = rig.actuators_m[i];
            z_row([
                p[0] + e.actuator_offset_x_m[i],
                p[1] + e.actuator_offset_y_m[i],
                p[2],
            ])
        });
        let bar_rows = std::array::from_fn(|i| z_row(rig.actuators_m[i]));
        let load_cells = [LoadCell::new(e, 0), LoadCell::new(e, 1)];
        let accel_rows: Vec<[f64; 6]> = rig
            .accelerometers_m
            .iter()
            .enumerate()
            .map(|(i, r)| {
                if i == 0 {
                    accelerometer_row(*r, e)
                } else {
                    accelerometer_row(*r, &ErrorValues::default())
                }
            })
            .collect();
        let accel_lag = if freq_rad_s > 0.0 {
            let tau = e.accel_phase_lag_deg.to_radians() / freq_rad_s;
            Lag::of((tau * rig.sample_rate_hz).min((DELAY_LEN - 4) as f64))
        } else {
            None
        };
        let z = [0.0, 0.0, 1.0];
        let rel_rows = std::array::from_fn(|j| {
            (
                point_row(rig.rel_disp_targets_m[j], z),
                point_row(rig.rel_disp_probes_m[j], z),
            )
        });
        // The bearing force's row over the state, permuted into the stepper's order.
        let permute = |phys: &[f64; STATES]| -> [f64; STATES] {
            let mut out = [0.0; STATES];
            for (i, v) in phys.iter().enumerate() {
                out[stepper.index(i)] = *v;
            }
            out
        };
        let bearing_out = OutRow::new(&permute(&model.bearing_row));
        Derived {
            act_rows,
            bar_rows,
            act_z_offset_m: e.actuator_offset_z_m,
            load_cells,
            gap_cols: std::array::from_fn(|j| std::array::from_fn(|i| gap_rows[i][j])),
            gap_consts,
            accel_rows,
            accel_lag,
            rel_rows,
            bearing_out,
        }
    }

    /// Restarts at sample 0 in the start state, keeping the error values and frequency.
    fn reset_state(&mut self) -> Result<(), SimError> {
        self.k = 0;
        self.seq = 0;
        self.delay.fill(0.0);
        self.rng = NoiseStream::seed_from_u64(self.errors.noise_seed);
        let preload = match self.start {
            Start::Levitating => self.model.rig.design_preload_n,
            Start::Landed => 0.0,
        };
        self.settings = ShakerSettings {
            freq_rad_s: self.freq_rad_s,
            static_n: preload,
            ..ShakerSettings::default()
        };
        self.ramps = [Ramp::default(); 5];
        self.ramps[EXC_STATIC] = Ramp {
            from: preload,
            to: preload,
            start: 0,
            len: 0,
        };
        self.levitating = self.start == Start::Levitating && self.model.rig.magnets.enabled;
        let g0 = self.model.rig.magnets.nominal_gap_m;
        self.gap_ref = Ramp {
            from: g0,
            to: g0,
            start: 0,
            len: 0,
        };
        let (x, integrals, errors) = crate::equilibrium::solve(self, preload)?;
        self.stepper.set_state(&x);
        // At rest at the equilibrium: the filter starts from it.
        let hv = std::array::from_fn(|i| self.stepper.get(18 + i));
        self.acquisition.reset(&self.housing_q(), &hv);
        self.ctrl = self
            .model
            .controllers_with(self.freq_rad_s, self.notch.depth, &self.errors);
        if self.levitating {
            self.ctrl.set_steady(errors, integrals);
        }
        self.install_rejection()
    }

    /// The magnets' operating point now: each pair's actuator z above its nominal gaps and its
    /// coils' currents (the biases plus the amplifier's present output, as the coils see them).
    pub fn operating_point(&self) -> OperatingPoint {
        let hq = self.housing_q();
        let z_m = std::array::from_fn(|i| {
            z_of(&self.derived.act_rows[i], &hq) - self.derived.act_z_offset_m[i]
        });
        let ic: [f64; 4] = std::array::from_fn(|i| self.ctrl.amp[i].output_a);
        // The coils' currents as the step clamps them (top, bottom, pair by pair).
        let (_, coils_a, _, _) = self.magnet_forces(&hq, &ic, true);
        let top_a = std::array::from_fn(|i| coils_a[2 * i]);
        let bottom_a = std::array::from_fn(|i| coils_a[2 * i + 1]);
        OperatingPoint::at(&self.model, &z_m, &top_a, &bottom_a)
    }

    /// Installs the pre-flight's rejection for the present frequency. A force-free design is
    /// carried to the rig's operating point while it levitates (`rejection::at_operating_point`):
    /// the pre-flight linearizes at the nominal gaps, and a rig whose gap sensors read off is
    /// held elsewhere.
    fn install_rejection(&mut self) -> Result<(), SimError> {
        let design = match self.notch.rejection {
            Some(d) if self.levitating => {
                let op = self.operating_point();
                crate::rejection::at_operating_point(&self.model, &d, &self.errors, &op)?
                    .or(Some(d))
            }
            other => other,
        };
        self.ctrl.set_rejection(design);
        Ok(())
    }

    /// The readings of the four gap sensors for a housing displacement (no noise).
    pub(crate) fn gap_readings(&self, hq: &[f64; 6]) -> [f64; 4] {
        let mut g = self.derived.gap_consts;
        for (col, q) in self.derived.gap_cols.iter().zip(hq) {
            for (gi, c) in g.iter_mut().zip(col) {
                *gi += c * q;
            }
        }
        g
    }

    /// Whether the rig is levitating (controllers on).
    pub fn levitating(&self) -> bool {
        self.levitating
    }

    /// Net upward force of each pair for housing displacement `hq` and control currents `ic`,
    /// with the clamp flags.
    #[inline(always)]
    pub(crate) fn magnet_forces(
        &self,
        hq: &[f64; 6],
        ic: &[f64; 4],
        on: bool,
    ) -> ([f64; 4], [f64; 8], bool, bool) {
        self.magnet_forces_at::<false>(&ZRows::of(&self.derived.act_rows).z(hq), ic, on)
    }

    /// [`Self::magnet_forces`] from the z motions of the actuator points (`ZRows::z` of the
    /// actuator rows), which the step loop computes side by side. `AVX2`: compiled into
    /// [`Self::run_steps_avx2`].
    #[inline(always)]
    fn magnet_forces_at<const AVX2: bool>(
        &self,
        act_z: &[f64; 4],
        ic: &[f64; 4],
        on: bool,
    ) -> ([f64; 4], [f64; 8], bool, bool) {
        let m = &self.model;
        let g0 = m.rig.magnets.nominal_gap_m;
        let imax = m.rig.magnets.current_limit_a;
        let mut f = [0.0; 4];
        let mut cur = [0.0; 8];
        let mut sat = false;
        if !(on && m.rig.magnets.enabled) {
            return (f, cur, sat, false);
        }
        // The eight lookups in one batch: the top coils' air gaps and currents in lanes 0 to 3,
        // the bottom coils' in lanes 4 to 7.
        let mut gaps = [0.0; 8];
        let mut coils = [0.0; 8];
        for i in 0..4 {
            let z = act_z[i] - self.derived.act_z_offset_m[i];
            let top_cmd = m.bias_top_a + ic[i];
            let bot_cmd = m.bias_bottom_a - ic[i];
            let top = clamp_ordered(top_cmd, 0.0, imax);
            let bot = clamp_ordered(bot_cmd, 0.0, imax);
            // Saturated: a coil asks for more than its amplifier's current limit. A coil held
            // at 0 A (its bias and control current cancel, for part of a cycle) is the
            // unipolar amplifier's normal floor, not saturation: with the shipped 1.6 A bottom
            // bias it happens in nearly every block of a 350 N test.
            sat |= top_cmd > imax || bot_cmd > imax;
            gaps[i] = g0 - z;
            gaps[4 + i] = g0 + z;
            coils[i] = top;
            coils[4 + i] = bot;
            cur[2 * i] = top;
            cur[2 * i + 1] = bot;
        }
        // The currents lie in [0, imax], which the table covers (`RigModel::new`).
        #[cfg(target_arch = "x86_64")]
        let (forces, clamped) = if AVX2 {
            // SAFETY: `AVX2` is true only in the step loop compiled into `run_steps_avx2`, which
            // runs only where the CPU has AVX2 (`run_block_here`).
            unsafe { m.table.forces_n_in_current_range_avx2(&gaps, &coils) }
        } else {
            m.table.forces_n_in_current_range(&gaps, &coils)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (forces, clamped) = m.table.forces_n_in_current_range(&gaps, &coils);
        for i in 0..4 {
            f[i] = forces[i] - forces[4 + i];
        }
        (f, cur, sat, clamped)
    }

    /// Upward contact force of the bars at each corner, and whether any bar touches.
    ///
    /// `bar_z` holds the z motions of the bar corners (`ZRows::z` of the bar rows), which the
    /// step loop computes side by side.
    #[inline(always)]
    fn contact_forces_at(
        &self,
        bar_z: &[f64; 4],
        hq: &[f64; 6],
        hv: &[f64; 6],
    ) -> ([f64; 4], bool) {
        let t = &self.model.rig.touchdown;
        let mut f = [0.0; 4];
        let mut touch = false;
        if !t.enabled {
            return (f, touch);
        }
        let g0 = self.model.rig.magnets.nominal_gap_m;
        // Far from every bar (the usual case while levitating): no contact to compute. Each
        // corner is compared on its own and the answers OR-ed without a branch (packed compares;
        // the maximum of the four took `f64::max`'s NaN handling per corner). A NaN corner is
        // not far, and in the full check below touches nothing, as it did before.
        let reach = g0 - t.clearance_m;
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(|z| < reach)` is true for a NaN too
        let near = bar_z.iter().fold(false, |a, z| a | !(z.abs() < reach));
        if !near {
            return (f, touch);
        }
        for ((fi, row), &z) in f.iter_mut().zip(&self.derived.bar_rows).zip(bar_z) {
            debug_assert_eq!(z.to_bits(), z_of(row, hq).to_bits());
            let zd = z_of(row, hv);
            let bottom_pen = t.clearance_m - (g0 + z);
            if bottom_pen > 0.0 {
                touch = true;
                *fi += (t.stiffness_n_m * bottom_pen - t.damping_n_s_m * zd).max(0.0);
            }
            let top_pen = t.clearance_m - (g0 - z);
            if top_pen > 0.0 {
                touch = true;
                *fi -= (t.stiffness_n_m * top_pen + t.damping_n_s_m * zd).max(0.0);
            }
        }
        (f, touch)
    }

    /// Generalized housing inputs (z, α, β) of the magnet and contact forces.
    #[inline(always)]
    pub(crate) fn generalized(&self, fm: &[f64; 4], fc: &[f64; 4]) -> [f64; 3] {
        let mut g = [0.0; 3];
        for i in 0..4 {
            let a = &self.derived.act_rows[i];
            let b = &self.derived.bar_rows[i];
            g[0] += fm[i] + fc[i];
            g[1] += fm[i] * a[3] + fc[i] * b[3];
            g[2] += fm[i] * a[4] + fc[i] * b[4];
        }
        g
    }

    /// [`Self::generalized`] without contact (every contact force 0, as when no bar touches):
    /// the same sums with their zero terms left out.
    #[inline(always)]
    fn generalized_magnets(&self, fm: &[f64; 4]) -> [f64; 3] {
        let mut g = [0.0; 3];
        for (f, a) in fm.iter().zip(&self.derived.act_rows) {
            g[0] += f;
            g[1] += f * a[3];
            g[2] += f * a[4];
        }
        g
    }

    fn set_frequency(&mut self, freq_rad_s: f64) -> Result<(), SimError> {
        let notch = if freq_rad_s > 0.0 && self.model.rig.magnets.enabled {
            self.model.notch_for(freq_rad_s)?
        } else {
            NotchChoice::none()
        };
        let dt = self.model.rig.dt_s();
        // The model's stepper at the new frequency (Φ and Γ from its cache), the state carried
        // over.
        let state: [f64; STATES] = std::array::from_fn(|i| self.stepper.get(i));
        self.stepper = self.model.stepper::<S>(freq_rad_s);
        self.stepper.set_state(&state);
        self.freq_rad_s = freq_rad_s;
        self.notch = notch;
        self.clock = PhaseClock::new(freq_rad_s, self.model.rig.sample_rate_hz);
        let c = &self.model.rig.control;
        for (n, amp) in self.ctrl.notch.iter_mut().zip(&self.ctrl.amp) {
            // Keep the control current continuous: start the new filter in the steady state of
            // the amplifier's present output (the notch's input, at steady state).
            *n = Notch::new(freq_rad_s, c.notch_width, notch.depth, dt);
            n.set_steady(amp.output_a);
        }
        self.derived = Self::derive(&self.model, &self.errors, freq_rad_s, &self.stepper);
        self.install_rejection()?;
        self.settings.freq_rad_s = freq_rad_s;
        Ok(())
    }

    /// A new error realization is a different rig: it restarts at sample 0 from its own static
    /// equilibrium (the sensors' offsets move where the controllers hold the housing).
    fn set_errors(&mut self, e: ErrorValues) -> Result<(), String> {
        self.errors = e;
        self.derived = Self::derive(&self.model, &self.errors, self.freq_rad_s, &self.stepper);
        self.reset_state().map_err(|e| e.to_string())
    }

    fn ramp_len(&self) -> u64 {
        (self.model.rig.shaker_ramp_s * self.model.rig.sample_rate_hz).round() as u64
    }

    fn apply(&mut self, kind: CommandKind) -> Result<(), String> {
        // The one check of frequencies and shaker settings against the plant's limits.
        self.info
            .limits
            .check_command(&kind)
            .map_err(|e| e.to_string())?;
        let k = self.k;
        let len = self.ramp_len();
        match kind {
            CommandKind::Levitate { on } => {
                if !self.model.rig.magnets.enabled {
                    return Err("this rig has no magnets".into());
                }
                if on && !self.levitating {
                    let hq = self.housing_q();
                    let now = self.gap_readings(&hq);
                    let mean = now.iter().sum::<f64>() / 4.0;
                    let g0 = self.model.rig.magnets.nominal_gap_m;
                    let n = (self.model.rig.control.levitate_ramp_s * self.model.rig.sample_rate_hz)
                        as u64;
                    self.gap_ref = Ramp {
                        from: mean,
                        to: g0,
                        start: k,
                        len: n,
                    };
                    self.ctrl.reset();
                    let e = std::array::from_fn(|i| mean - now[i]);
                    self.ctrl.set_steady(e, [0.0; 4]);
                }
                if !on {
                    self.ctrl.reset();
                }
                self.levitating = on;
            }
            CommandKind::SetFrequency { freq_rad_s } => {
                self.set_frequency(freq_rad_s).map_err(|e| e.to_string())?;
            }
            CommandKind::Excitation {
                amplitude_n,
                phase_deg,
                static_n,
            } => {
                let ph = phase_deg.to_radians();
                self.ramps[EXC_A].retarget(amplitude_n * ph.cos(), k, len);
                self.ramps[EXC_B].retarget(-amplitude_n * ph.sin(), k, len);
                self.ramps[EXC_STATIC].retarget(static_n, k, len);
                self.settings.excitation_amplitude_n = amplitude_n;
                self.settings.excitation_phase_deg = phase_deg;
                self.settings.static_n = static_n;
            }
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => {
                let ph = phase_deg.to_radians();
                self.ramps[CAN_A].retarget(amplitude_n * ph.cos(), k, len);
                self.ramps[CAN_B].retarget(-amplitude_n * ph.sin(), k, len);
                self.settings.cancellation_amplitude_n = amplitude_n;
                self.settings.cancellation_phase_deg = phase_deg;
            }
            CommandKind::AllStop => {
                for r in &mut self.ramps {
                    r.retarget(0.0, k, len);
                }
                self.settings = ShakerSettings {
                    freq_rad_s: self.freq_rad_s,
                    ..ShakerSettings::default()
                };
            }
            CommandKind::Heartbeat => {}
            CommandKind::ErrorSeed { seed } => match &self.model.errors {
                Some(m) => {
                    let e = m.sample(seed);
                    self.set_errors(e)?;
                }
                None => return Err("this rig has no error model to draw from".into()),
            },
            CommandKind::ErrorValues { values } => self.set_errors(values)?,
            CommandKind::Reset => {
                self.reset_state().map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    }

    fn housing_q(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.stepper.get(6 + i))
    }

    /// Computes one block of samples.
    ///
    /// Sample `k` reads the state at its instant `t_k`, before the step that starts there. Each
    /// accelerometer reads the housing's continuous acceleration at its point along its axis
    /// through the profile's anti-alias filter (`sensors.accel_filter`, see
    /// [`crate::sensors::Acquisition`]), then its phase-lag delay, noise and range. The truth
    /// channel `truth_housing_accel_m_s2` is the housing CG's z acceleration through the same
    /// filter, with no error, delay, noise or range: what an ideal accelerometer at the CG reads.
    ///
    /// On an x86-64 CPU with AVX2 and FMA the block runs in a copy of the step loop compiled
    /// for them (chosen at run time, so the default build keeps running on any x86-64). It
    /// gives the same bits as the baseline copy: Rust never fuses a multiply and an add on its
    /// own and never reorders a floating-point sum, and the fused multiply-adds the stepper's
    /// kernels ask for (`f64::mul_add`, one rounding) are correctly rounded whether they run as
    /// an instruction or, in the baseline copy on a CPU without FMA, as libm's `fma`: the
    /// copy only packs the same IEEE operations into wider registers
    /// (`tests::the_avx2_step_loop_gives_the_baseline_bits`). It runs about 25 % fewer
    /// instructions a step (issue 17; see `bench`).
    ///
    /// The fast rig's block ([`BlockStepper`], the one every campaign, console and plant process
    /// runs) goes through one copy of the loop compiled in this crate (`run_fast_block`), so
    /// that every binary runs the same machine code, whichever crate calls it.
    pub fn run_block(&mut self, out: &mut SampleBlock) {
        if let Some(fast) = (self as &mut dyn std::any::Any).downcast_mut::<SimRig<BlockStepper>>()
        {
            run_fast_block(fast, out);
            return;
        }
        self.run_block_here(out);
    }

    /// [`Self::run_block`]'s choice between the AVX2 and the baseline copy of the step loop,
    /// compiled in the crate that calls it.
    #[inline(always)]
    fn run_block_here(&mut self, out: &mut SampleBlock) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: `run_block_avx2` needs AVX2 and FMA, which the CPU has (detected just
            // above).
            unsafe { self.run_block_avx2(out) };
            return;
        }
        self.run_block_portable(out);
    }

    /// [`Self::run_block`]'s step loop compiled for AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn run_block_avx2(&mut self, out: &mut SampleBlock) {
        // The step loop compiled once per rejection, so that the notch's has no test for one,
        // each copy a function of its own (see `run_steps_avx2`).
        match &self.ctrl.rejection {
            None => self.run_steps_avx2(out, PairBank::take(&self.ctrl, ())),
            Some(r) => {
                let lanes = ForceFreeLanes::new(r);
                self.run_steps_avx2(out, PairBank::take(&self.ctrl, lanes));
            }
        }
    }

    /// The step loop for AVX2 and FMA, with the force table's AVX2 lookup, for one rejection.
    /// A function of its own for each: with both loops inlined into one function, the notch's
    /// step took 94–95 ns against 89–90 ns and the force-free levitation's 103 ns against
    /// 93–94 ns, measured in alternation (issue 17, fifth session).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[inline(never)]
    fn run_steps_avx2<R: Rejector>(&mut self, out: &mut SampleBlock, bank: PairBank<R>) {
        self.run_steps::<R, true>(out, bank);
    }

    /// [`Self::run_block`] in the baseline instruction set.
    pub(crate) fn run_block_portable(&mut self, out: &mut SampleBlock) {
        match &self.ctrl.rejection {
            None => self.run_steps::<(), false>(out, PairBank::take(&self.ctrl, ())),
            Some(r) => {
                let lanes = ForceFreeLanes::new(r);
                self.run_steps::<_, false>(out, PairBank::take(&self.ctrl, lanes));
            }
        }
    }

    /// The block's step loop, with the pair controllers lane by lane in `bank` (taken from
    /// `self.ctrl`), put back at its end; the same bits as stepping them one by one.
    #[inline(always)]
    fn run_steps<R: Rejector, const AVX2: bool>(
        &mut self,
        out: &mut SampleBlock,
        mut bank: PairBank<R>,
    ) {
        let m = Arc::clone(&self.model);
        let rig = &m.rig;
        let mut flags = StatusFlags::default();
        flags.set(StatusFlags::TRUTH_VALID);
        let first = self.k;
        let n_acc = self.derived.accel_rows.len();
        let range = rig.accel_range_m_s2;
        let exc_gain = 1.0 + self.errors.shaker_force_gain[0];
        let can_gain = 1.0 + self.errors.shaker_force_gain[1];
        // The shakers' phase: the seam's phase clock (the angle the measurement fits against)
        // exactly at the block's first sample, then rotated by one sample's angle. The clock's
        // angle and `sin_cos` at every sample cost more than the rest of the shaker model (about
        // 150 ns a sample on this machine, against 2 ns for the rotation); the rotation drifts
        // from the clock by a few ulps a sample, under 1e-13 of the amplitude within a block.
        let (mut s, mut c) = self.clock.angle_rad(first).sin_cos();
        let (step_s, step_c) = self.clock.angle_rad(1).sin_cos();
        // Most blocks have no ramp in progress: then the shakers' amplitudes are their targets
        // (the same values `Ramp::value` gives) for the whole block.
        let settled = self.ramps.iter().all(|r| r.settled(first));
        // The actuator points' and the bar corners' z rows by column, for the block.
        let act_z = ZRows::of(&self.derived.act_rows);
        let bar_z = ZRows::of(&self.derived.bar_rows);
        // The channels of accelerometers the rig does not have.
        for ch in out.accel_m_s2.iter_mut().skip(n_acc) {
            *ch = [f64::NAN; BLOCK_LEN];
        }
        let targets = self.ramps.map(|r| r.to);
        // With no ramp in progress the held and sinusoidal inputs enter each step as three
        // vectors set once a block (`Stepper::step_driven`), not as six input columns.
        if settled {
            let [ea, eb, est, ca, cb] = targets;
            self.stepper.set_drive(&Drive {
                preload_n: exc_gain * est,
                excitation_n: [exc_gain * ea, exc_gain * eb],
                cancellation_n: [can_gain * ca, can_gain * cb],
            });
        }
        // The error values the loop reads, once a block (the same values each sample).
        let gap_noise_m = self.errors.gap_noise_rms_m;
        let accel_noise_m_s2 = self.errors.accel_noise_rms_m_s2;
        let rel_noise_m = self.errors.rel_disp_noise_rms_m;
        let rel_gain = self.errors.rel_disp_gain.map(|g| 1.0 + g);
        // The block's normals, drawn first in the order the samples use them: per sample the
        // four gap sensors', then each accelerometer's, then the two displacement probes'
        // (each group only where its noise is on). The same stream, in the same order, as
        // drawing each where it is added; the draws leave the step loop, and with them the
        // generator's refill call, which made the loop reload what it reads from `self`.
        let gap_draws = if gap_noise_m > 0.0 {
            alc_plant::GAP_CHANNELS
        } else {
            0
        };
        let accel_draws = if accel_noise_m_s2 > 0.0 { n_acc } else { 0 };
        let rel_draws = if rel_noise_m > 0.0 { 2 } else { 0 };
        let per_sample = gap_draws + accel_draws + rel_draws;
        let mut scratch = self.scratch.take().unwrap_or_else(BlockScratch::new);
        let BlockScratch {
            normals,
            hq: hq_b,
            hv: hv_b,
            rq: rq_b,
            acc: acc_b,
            lag_line,
        } = &mut *scratch;
        if per_sample > 0 {
            let used = (BLOCK_LEN * per_sample).min(normals.len());
            draw_normals(&mut self.rng, &mut normals[..used]);
        }
        let normal = |n: usize, j: usize| normals.get(n * per_sample + j).copied().unwrap_or(0.0);
        // The first pass: the loop around the state (gaps, controllers, magnets, contact,
        // shakers, the state update), sample by sample.
        for n in 0..BLOCK_LEN {
            let k = self.k;
            let hq: [f64; 6] = std::array::from_fn(|i| self.stepper.get(6 + i));
            let hv: [f64; 6] = std::array::from_fn(|i| self.stepper.get(18 + i));
            for i in 0..6 {
                hq_b[i][n] = hq[i];
                hv_b[i][n] = hv[i];
            }
            for (i, r) in rq_b.iter_mut().enumerate() {
                r[n] = self.stepper.get(2 + i);
            }
            // Gap sensors and the controllers.
            let mut gaps = self.gap_readings(&hq);
            for (j, g) in gaps.iter_mut().enumerate().take(gap_draws) {
                *g += gap_noise_m * normal(n, j);
            }
            let ic = if self.levitating {
                let r = self.gap_ref.value(k);
                let e = std::array::from_fn(|i| r - gaps[i]);
                // The shakers' commanded forces and quadratures, for the force-free rejection's
                // feedforward (computed again below for the step: kept live across the magnets
                // and the contact, they cost the notch's loop 40 instructions a step in spills).
                let shakers = if R::FEEDS_FORWARD {
                    let [ea, eb, _, ca, cb] = if settled {
                        targets
                    } else {
                        self.ramps.map(|r| r.value(k))
                    };
                    [
                        ea * c + eb * s,
                        eb * c - ea * s,
                        ca * c + cb * s,
                        cb * c - ca * s,
                    ]
                } else {
                    [0.0; SHAKER_INPUTS]
                };
                let (ic, slewed) = bank.step(e, &shakers);
                if slewed {
                    flags.set(StatusFlags::AMPLIFIER_SLEW_LIMITED);
                }
                flags.set(StatusFlags::LEVITATING);
                ic
            } else {
                [0.0; 4]
            };
            let (fm, cur, sat, clamped) =
                self.magnet_forces_at::<AVX2>(&act_z.z(&hq), &ic, self.levitating);
            if sat {
                flags.set(StatusFlags::CURRENT_SATURATED);
            }
            if clamped {
                flags.set(StatusFlags::TABLE_CLAMPED);
            }
            let (fc, touch) = self.contact_forces_at(&bar_z.z(&hq), &hq, &hv);
            if touch {
                flags.set(StatusFlags::TOUCHDOWN);
            }
            let g = if touch {
                self.generalized(&fm, &fc)
            } else {
                self.generalized_magnets(&fm)
            };
            // Shakers (ramped quadrature amplitudes), in the order of `EXC_A` to `CAN_B`.
            let [ea, eb, est, ca, cb] = if settled {
                targets
            } else {
                self.ramps.map(|r| r.value(k))
            };
            let exc_now = ea * c + eb * s;
            let can_now = ca * c + cb * s;
            out.truth_bearing_force_n[n] = self.derived.bearing_out.at(self.stepper.raw());
            for (ch, g) in out.gap_m.iter_mut().zip(gaps) {
                ch[n] = g;
            }
            for (ch, i) in out.coil_current_a.iter_mut().zip(cur) {
                ch[n] = i;
            }
            let [exc_cell, can_cell] = &self.derived.load_cells;
            out.shaker_force_n[alc_plant::EXCITATION][n] =
                exc_cell.reading(est, exc_now, ea, eb, c, s);
            out.shaker_force_n[alc_plant::CANCELLATION][n] =
                can_cell.reading(0.0, can_now, ca, cb, c, s);
            if settled {
                self.stepper.step_driven(&g, c, s);
            } else {
                let exc_quad = eb * c - ea * s;
                let can_quad = cb * c - ca * s;
                let u = [
                    1.0,
                    exc_gain * est,
                    g[0],
                    g[1],
                    g[2],
                    exc_gain * exc_now,
                    exc_gain * exc_quad,
                    can_gain * can_now,
                    can_gain * can_quad,
                ];
                self.stepper.step(&u);
            }
            self.k += 1;
            (s, c) = (s * step_c + c * step_s, c * step_c - s * step_s);
        }
        // The second pass: the sensors that read the samples without feeding back, each over
        // the whole block (the same arithmetic per sample as in the loop above, so the same
        // bits). The accelerometers: the housing's continuous acceleration through the
        // anti-alias filter, exact from the displacement and velocity at each sample instant,
        // then each one's row; the truth channel is the CG's z through the same filter.
        self.acquisition.block(hq_b, hv_b, acc_b);
        out.truth_housing_accel_m_s2 = acc_b[2];
        for (a, (row, ch)) in self
            .derived
            .accel_rows
            .iter()
            .zip(&mut out.accel_m_s2)
            .enumerate()
        {
            // `row · acc`, summed from the first term in row order.
            let mut reading = [0.0; BLOCK_LEN];
            for (r, (x, y)) in reading.iter_mut().zip(acc_b[0].iter().zip(&acc_b[1])) {
                *r = row[0] * x + row[1] * y;
            }
            for (j, acc) in acc_b.iter().enumerate().skip(2) {
                for (r, x) in reading.iter_mut().zip(acc) {
                    *r += row[j] * x;
                }
            }
            if a == 0 {
                // Accelerometer 0 has the phase lag.
                if let Some(lag) = &self.derived.accel_lag {
                    lag.delay_block(&mut self.delay, first, &mut reading, lag_line);
                }
            }
            for (n, (c, r)) in ch.iter_mut().zip(reading).enumerate() {
                let noise = (accel_draws > 0).then(|| accel_noise_m_s2 * normal(n, gap_draws + a));
                *c = accel_reading(r, noise, range, &mut flags);
            }
        }
        // The relative displacement probes: the rotor's target minus the housing's probe.
        for (j, ch) in out.rel_disp_m.iter_mut().enumerate() {
            let (t, p) = &self.derived.rel_rows[j];
            for (n, x) in ch.iter_mut().enumerate() {
                let rotor = z_at(t, rq_b[0][n], rq_b[1][n], rq_b[2][n]);
                let housing = z_at(p, hq_b[2][n], hq_b[3][n], hq_b[4][n]);
                let mut rel = rel_gain[j] * (rotor - housing);
                if rel_draws > 0 {
                    rel += rel_noise_m * normal(n, gap_draws + accel_draws + j);
                }
                *x = rel;
            }
        }
        bank.put(&mut self.ctrl);
        self.scratch = Some(scratch);
        out.header = alc_plant::BlockHeader {
            protocol_version: alc_plant::PROTOCOL_VERSION,
            flags,
            seq: self.seq,
            first_sample: first,
            sample_rate_hz: rig.sample_rate_hz,
            last_command_id: self.last_command_id,
            settings: self.settings,
        };
        self.seq += 1;
    }
}

/// [`SimRig::run_block`] of the fast rig, compiled once, in this crate. A generic function is
/// compiled in each crate that calls it, with that crate's code generation: the `alc` binary's
/// copy of the step loop, compiled in the root crate with the rest of the program, ran 5-7 %
/// slower than the copy in `cargo bench`'s small crate (issue 17). Not inlined, so that no other
/// crate compiles it again.
///
/// Each block's loop runs at one of [`STACK_SHIFTS`] stack depths in turn, by the block's
/// sequence number (see [`run_shifted`]).
#[inline(never)]
fn run_fast_block(rig: &mut SimRig<BlockStepper>, out: &mut SampleBlock) {
    match rig.seq % STACK_SHIFTS {
        0 => run_shifted::<0>(rig, out),
        1 => run_shifted::<272>(rig, out),
        2 => run_shifted::<544>(rig, out),
        3 => run_shifted::<816>(rig, out),
        4 => run_shifted::<1088>(rig, out),
        5 => run_shifted::<1360>(rig, out),
        6 => run_shifted::<1632>(rig, out),
        7 => run_shifted::<1904>(rig, out),
        8 => run_shifted::<2176>(rig, out),
        9 => run_shifted::<2448>(rig, out),
        10 => run_shifted::<2720>(rig, out),
        11 => run_shifted::<2992>(rig, out),
        12 => run_shifted::<3264>(rig, out),
        13 => run_shifted::<3536>(rig, out),
        14 => run_shifted::<3808>(rig, out),
        _ => run_shifted::<4080>(rig, out),
    }
}

/// The number of stack depths [`run_fast_block`] runs the loop at in turn.
const STACK_SHIFTS: u64 = 16;

/// The fast rig's block with the loop's stack frame `PAD` bytes deeper than at `PAD = 0`.
///
/// The step loop's speed depends on where its stack frame lies within a 4 KiB page. Measured in
/// one process with the frame moved in 16-byte steps across a page (the rig held in place), 15
/// to 18 of the 256 positions ran the step 5–24 % slower than the median (the notch 86.3 ns,
/// slowest 107 ns; the force-free levitation 88.8 ns, slowest 107 ns), the same positions run
/// after run; moving the rig, the model or the heap did not move them. It is what a load waiting
/// on an earlier store whose address shares its low 12 bits looks like, the loop's stack against
/// data that does not move with it (the binary's constants, say). The process's stack starts at
/// a random position, so about one run of `alc bench` in ten came out that much slower.
///
/// The blocks take 16 depths in turn, 272 bytes apart: they cover the page, and 272 being 17 ×
/// 16, they fall at every 16-byte offset within a cache line too. A process then runs at about
/// the positions' average, whatever position it starts at: over the same scan, every position
/// within 3 % of the median, the notch's median 86.5 ns and the force-free levitation's 89.6 ns.
/// It changes no number, only where the loop's locals lie.
#[inline(never)]
fn run_shifted<const PAD: usize>(rig: &mut SimRig<BlockStepper>, out: &mut SampleBlock) {
    let pad = std::mem::MaybeUninit::<[u8; PAD]>::uninit();
    std::hint::black_box(&pad);
    rig.run_block_here(out);
    std::hint::black_box(&pad);
}

/// Fills `out` with standard normal draws from `rng`, in order ([`crate::normal::fill`]: the
/// bits of `rand_distr::StandardNormal`). Not inlined into the step loop on purpose: a function
/// of its own keeps the generator's state and the ziggurat's tables in registers, which in the
/// step loop's body were spilled to the stack (about 40 instructions a draw there, issue 17).
#[inline(never)]
fn draw_normals(rng: &mut NoiseStream, out: &mut [f64]) {
    crate::normal::fill(rng, out);
}

/// An accelerometer's reading from its filtered (and delayed) value: its noise `noise_m_s2`
/// added (this sample's draw times the RMS; `None` where the noise is off), then its range,
/// flagged in `flags` where it clips.
#[inline(always)]
fn accel_reading(
    mut reading: f64,
    noise_m_s2: Option<f64>,
    range: f64,
    flags: &mut StatusFlags,
) -> f64 {
    if let Some(noise) = noise_m_s2 {
        reading += noise;
    }
    if reading.abs() > range {
        flags.set(StatusFlags::ACCEL_CLIPPED);
        reading = reading.clamp(-range, range);
    }
    reading
}

impl<S: Stepper> Plant for SimRig<S> {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        // A reset or a new error realization restarts the sample count, so the sample at which a
        // command takes effect is read after it is applied.
        Ok(match self.apply(command.kind) {
            Ok(()) => {
                self.last_command_id = command.id;
                Ack::accepted(command.id, self.k)
            }
            Err(reason) => Ack::refused(command.id, self.k, &reason),
        })
    }

    fn next_block(&mut self, out: &mut SampleBlock, _timeout: Duration) -> Result<(), PlantError> {
        self.run_block(out);
        Ok(())
    }
}

/// Builds a model from profile paths (the usual entry point of tools).
pub fn load_model(
    rig: &std::path::Path,
    bearing: &std::path::Path,
    errors: Option<&std::path::Path>,
) -> Result<Arc<RigModel>, SimError> {
    model_of(RigConfig::load(rig)?, bearing, errors)
}

/// [`load_model`] with the rig profile already loaded, and perhaps amended (a campaign's
/// `rejection` replaces the rig's).
pub fn model_of(
    rig: RigConfig,
    bearing: &std::path::Path,
    errors: Option<&std::path::Path>,
) -> Result<Arc<RigModel>, SimError> {
    let bearing = BearingConfig::load(bearing)?;
    let errors = errors.map(ErrorModel::load).transpose()?;
    Ok(Arc::new(RigModel::new(rig, bearing, errors)?))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Accelerometer 0's lag against an independent evaluation: block after block, each
    /// delayed sample is the Lagrange cubic through the samples `i − 1` to `i + 2` (`i = ⌊k −
    /// d⌋`; the last one no later than `k`), evaluated at `k − d` from its basis polynomials, and
    /// 0 until `k − d ≥ 1`. Where no node is clamped (`d ≥ 2`) a sampled sine read so is the
    /// sine at `k − d` to the cubic's error.
    #[test]
    fn the_accelerometer_lag_is_the_signal_at_k_minus_d() {
        let theta = 2.0 * std::f64::consts::PI * 120.0 / 10_000.0;
        let signal = |k: f64| (k * theta).sin();
        for d in [0.3, 1.0, 1.5, 2.7, 17.25, 1019.6] {
            let lag = Lag::of(d).unwrap();
            let mut ring = [0.0; DELAY_LEN];
            let mut line = [0.0; DELAY_LEN + BLOCK_LEN];
            let (mut off_cubic, mut off_sine): (f64, f64) = (0.0, 0.0);
            for block in 0..30u64 {
                let first = block * BLOCK_LEN as u64;
                let mut reading: [f64; BLOCK_LEN] =
                    std::array::from_fn(|n| signal((first + n as u64) as f64));
                lag.delay_block(&mut ring, first, &mut reading, &mut line);
                for (n, r) in reading.iter().enumerate() {
                    let k = (first + n as u64) as f64;
                    let t = k - d;
                    if t < 1.0 {
                        assert_eq!(*r, 0.0, "d {d}, k {k}");
                        continue;
                    }
                    let i = t.floor();
                    let nodes = [i - 1.0, i, i + 1.0, i + 2.0];
                    let cubic: f64 = (0..4)
                        .map(|j| {
                            let basis: f64 = (0..4)
                                .filter(|m| *m != j)
                                .map(|m| (t - nodes[m]) / (nodes[j] - nodes[m]))
                                .product();
                            basis * signal(nodes[j].min(k))
                        })
                        .sum();
                    off_cubic = off_cubic.max((r - cubic).abs());
                    off_sine = off_sine.max((r - signal(t)).abs());
                }
            }
            assert!(off_cubic < 1e-13, "d {d}: '{off_cubic:e}' off the cubic");
            if d >= 2.0 {
                // The cubic's error at 120 Hz and 10 kHz: about θ⁴/24 ≈ 1.4e-6 at most.
                assert!(
                    off_sine < 5e-6,
                    "d {d}: '{off_sine:e}' off the delayed sine"
                );
            }
        }
        assert_eq!(Lag::of(0.0), None);
        assert_eq!(Lag::of(-1.0), None);
        assert_eq!(Lag::of(f64::NAN), None);
    }

    /// The filter's weights are Lagrange's at the fraction `⌈d⌉ − d`: they sum to 1 and an
    /// integer delay reads its sample exactly.
    #[test]
    fn an_integer_lag_reads_its_sample() {
        let lag = Lag::of(3.0).unwrap();
        assert_eq!(lag.weights, [0.0, 1.0, 0.0, 0.0]);
        let lag = Lag::of(2.37).unwrap();
        let sum: f64 = lag.weights.iter().sum();
        assert!((sum - 1.0).abs() < 1e-15, "{sum}");
        let mut ring = [0.0; DELAY_LEN];
        let mut line = [0.0; DELAY_LEN + BLOCK_LEN];
        let mut reading: [f64; BLOCK_LEN] = std::array::from_fn(|n| n as f64 * 0.5 - 3.0);
        Lag::of(3.0)
            .unwrap()
            .delay_block(&mut ring, 0, &mut reading, &mut line);
        for (n, r) in reading.iter().enumerate().skip(4) {
            assert_eq!(*r, (n - 3) as f64 * 0.5 - 3.0, "sample {n}");
        }
    }
}
