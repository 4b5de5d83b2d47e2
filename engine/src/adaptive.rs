//! Adaptive open-loop control of the cancellation shaker (thesis §4.5, after Hope & Knospe;
//! DESIGN §5).
//!
//! The housing's synchronous response is modelled as `x = T u + x0` (eq. 4.20–4.23), with `x` the
//! 2n real vector of the n accelerometer phasors (real and imaginary part stacked per sensor, in
//! m/s²) and `u` the 2m real vector of the m cancellation shaker phasors (in N). The influence
//! matrix is identified by least squares from p ≥ 2m+1 measurements, `T̂ = ΔX ΔUᵀ (ΔU ΔUᵀ)⁻¹`
//! (eq. 4.24–4.27), or, with [`Identification::Complex`], from m test forces as the complex n×m
//! matrix that an LTI rig's response at one frequency is (see [`identify_influence_complex`]),
//! and the cancellation is iterated with the weighted least-squares law
//! `u ← u − α (T̂ᵀ W T̂ + R)⁻¹ T̂ᵀ W x` (eq. 4.28–4.29), which is eq. 4.30 for α = 1, W = I, R = 0
//! and n = m. Between iterations T̂ is refined by the secant (Broyden) update from the last
//! `(Δu, Δx)` pair unless [`InfluenceUpdate::Fixed`] is chosen; that refinement is what makes a
//! 30 % / 45° error in T̂ converge in a handful of iterations instead of slowly.
//!
//! [`AdaptiveController`] is a pure state machine: it is fed measured phasors and answers with the
//! cancellation to apply next ([`Step::Apply`]) or the result ([`Step::Done`]). It re-identifies
//! T with a second set of test forces when the acceleration grows (thesis §4.5.2), and aborts with
//! "failure to identify" if that fails too.
//!
//! This module deliberately knows nothing of clocks, sample blocks, profiles, plants or I/O. It
//! does not measure (see `measure`), it does not wait for the rig to settle, and it never panics.

use nalgebra::{Complex, DMatrix, DVector};
use thiserror::Error;

/// A final acceleration below this is a strong result, in m/s².
pub const STRONG_LIMIT_M_S2: f64 = 1.0;
/// A final acceleration up to this is a weak result, and above it a failure, in m/s².
pub const WEAK_LIMIT_M_S2: f64 = 5.0;

/// Singular values of `ΔU ΔUᵀ` below this fraction of the largest count as zero.
const RANK_TOLERANCE: f64 = 1e-10;
/// The convergence threshold never drops below this fraction of the uncontrolled response, so
/// that noise-free data stop at rounding level instead of chasing it.
const RELATIVE_FLOOR: f64 = 1e-12;
/// A control step smaller than this fraction of the current control means the least-squares
/// optimum has been reached (for n > m the acceleration cannot reach the noise floor).
const STALL_FRACTION: f64 = 1e-9;
/// The secant update is used only when `|Δx|` exceeds this many convergence thresholds.
const SECANT_MIN_SNR: f64 = 10.0;

/// Converts phasors to the stacked real vector `[re₀, im₀, re₁, im₁, …]`.
pub fn phasors_to_real(phasors: &[Complex<f64>]) -> DVector<f64> {
    DVector::from_iterator(
        2 * phasors.len(),
        phasors.iter().flat_map(|phasor| [phasor.re, phasor.im]),
    )
}

/// Converts a stacked real vector `[re₀, im₀, …]` back to phasors; an odd last entry is dropped.
pub fn real_to_phasors(real: &DVector<f64>) -> Vec<Complex<f64>> {
    real.as_slice()
        .chunks_exact(2)
        .map(|pair| Complex::new(pair[0], pair[1]))
        .collect()
}

/// Returns the 2n×2m real matrix that acts on stacked vectors as the complex n×m matrix `gain`
/// acts on phasors: each entry `g` becomes the block `[[Re g, −Im g], [Im g, Re g]]`.
pub fn real_representation(gain: &DMatrix<Complex<f64>>) -> DMatrix<f64> {
    let mut real = DMatrix::zeros(2 * gain.nrows(), 2 * gain.ncols());
    for row in 0..gain.nrows() {
        for col in 0..gain.ncols() {
            let g = gain[(row, col)];
            real[(2 * row, 2 * col)] = g.re;
            real[(2 * row, 2 * col + 1)] = -g.im;
            real[(2 * row + 1, 2 * col)] = g.im;
            real[(2 * row + 1, 2 * col + 1)] = g.re;
        }
    }
    real
}

/// What can make an identification or a control gain ill-posed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IdentError {
    /// The test forces do not span every real direction of u, so `ΔU ΔUᵀ` is singular.
    #[error("the test forces span rank '{rank}', the identification needs rank '{needed}'")]
    RankDeficient {
        /// The numerical rank of `ΔU ΔUᵀ`.
        rank: usize,
        /// The rank needed, 2m.
        needed: usize,
    },
    /// The matrices or vectors given do not have matching sizes.
    #[error("{what} has '{got}' entries, expected '{expected}'")]
    Shape {
        /// What has the wrong size.
        what: &'static str,
        /// The size expected.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// `T̂ᵀ W T̂ + R` is singular, so no control step can be computed.
    #[error("the control normal matrix T'WT + R is singular")]
    SingularControl,
}

/// Identifies the influence matrix from p measured pairs `(uᵢ, xᵢ)` by eq. 4.24–4.27:
/// `T̂ = ΔX ΔUᵀ (ΔU ΔUᵀ)⁻¹` with `ΔU = [u₁ − u₂, u₂ − u₃, …]` and `ΔX` likewise.
pub fn identify_influence(
    controls: &[DVector<f64>],
    responses: &[DVector<f64>],
) -> Result<DMatrix<f64>, IdentError> {
    let (dim_u, dim_x) = pair_dims(controls, responses)?;
    let pairs = controls.len().saturating_sub(1);
    let mut delta_u = DMatrix::zeros(dim_u, pairs);
    let mut delta_x = DMatrix::zeros(dim_x, pairs);
    for i in 0..pairs {
        delta_u.set_column(i, &(&controls[i] - &controls[i + 1]));
        delta_x.set_column(i, &(&responses[i] - &responses[i + 1]));
    }
    let gram = &delta_u * delta_u.transpose();
    let rank = numerical_rank(&gram.clone().svd(false, false).singular_values);
    if rank < dim_u {
        return Err(IdentError::RankDeficient {
            rank,
            needed: dim_u,
        });
    }
    let inverse = gram.try_inverse().ok_or(IdentError::RankDeficient {
        rank,
        needed: dim_u,
    })?;
    Ok(delta_x * delta_u.transpose() * inverse)
}

/// The lengths of the control and response vectors of the pairs `(uᵢ, xᵢ)`, checked: as many
/// responses as controls, at least one pair, and every vector as long as the first of its kind.
fn pair_dims(
    controls: &[DVector<f64>],
    responses: &[DVector<f64>],
) -> Result<(usize, usize), IdentError> {
    let shape = |what, expected, got| IdentError::Shape {
        what,
        expected,
        got,
    };
    if controls.len() != responses.len() {
        return Err(shape(
            "the list of responses",
            controls.len(),
            responses.len(),
        ));
    }
    let (Some(first_u), Some(first_x)) = (controls.first(), responses.first()) else {
        return Err(IdentError::RankDeficient { rank: 0, needed: 0 });
    };
    let (dim_u, dim_x) = (first_u.len(), first_x.len());
    for (u, x) in controls.iter().zip(responses) {
        if u.len() != dim_u {
            return Err(shape("a control vector", dim_u, u.len()));
        }
        if x.len() != dim_x {
            return Err(shape("a response vector", dim_x, x.len()));
        }
    }
    Ok((dim_u, dim_x))
}

/// The number of singular values above [`RANK_TOLERANCE`] of the largest.
fn numerical_rank(singular: &DVector<f64>) -> usize {
    let largest = singular.max();
    singular
        .iter()
        .filter(|&&value| largest > 0.0 && value > RANK_TOLERANCE * largest)
        .count()
}

/// Identifies the influence matrix as a complex n×m matrix `G` from p ≥ m + 1 measured pairs
/// `(uᵢ, xᵢ)` (stacked real vectors, as [`identify_influence`] takes them):
/// `G = ΔX ΔUᴴ (ΔU ΔUᴴ)⁻¹` over the phasor differences, returned as its real 2n×2m
/// representation ([`real_representation`]).
///
/// A rig that is linear and time-invariant answers a cancellation phasor `U` at ω with `G U`
/// for one complex `G` per sensor and shaker: turning `U` by a phase turns the response by the
/// same phase. So one test force per shaker identifies what eq. 4.24–4.27 identifies from two
/// (the second, `j` times the first, adds only that rotation), and an identification costs one
/// settled stage less per shaker. A rig whose response is not complex-linear (the thesis's
/// general real model allows it) is then identified only to its complex-linear part; the
/// adaptation's secant update, which acts on the full real matrix, takes up the rest.
pub fn identify_influence_complex(
    controls: &[DVector<f64>],
    responses: &[DVector<f64>],
) -> Result<DMatrix<f64>, IdentError> {
    let (dim_u, dim_x) = pair_dims(controls, responses)?;
    // Stacked phasors: an odd length cannot be one.
    let odd = |what, dim| IdentError::Shape {
        what,
        expected: dim + 1,
        got: dim,
    };
    if dim_u % 2 != 0 {
        return Err(odd("a control vector", dim_u));
    }
    if dim_x % 2 != 0 {
        return Err(odd("a response vector", dim_x));
    }
    let (m, n) = (dim_u / 2, dim_x / 2);
    let phasor = |v: &DVector<f64>, i: usize| Complex::new(v[2 * i], v[2 * i + 1]);
    let pairs = controls.len().saturating_sub(1);
    let delta_u = DMatrix::from_fn(m, pairs, |r, c| {
        phasor(&controls[c], r) - phasor(&controls[c + 1], r)
    });
    let delta_x = DMatrix::from_fn(n, pairs, |r, c| {
        phasor(&responses[c], r) - phasor(&responses[c + 1], r)
    });
    let gram = &delta_u * delta_u.adjoint();
    let rank = numerical_rank(&gram.clone().svd(false, false).singular_values);
    if rank < m {
        return Err(IdentError::RankDeficient { rank, needed: m });
    }
    let inverse = gram
        .try_inverse()
        .ok_or(IdentError::RankDeficient { rank, needed: m })?;
    Ok(real_representation(
        &(delta_x * delta_u.adjoint() * inverse),
    ))
}

/// Returns the control gain `K = (T̂ᵀ W T̂ + R)⁻¹ T̂ᵀ W`, so that one step is `u ← u − α K x`.
pub fn control_gain(
    influence: &DMatrix<f64>,
    weight: &DMatrix<f64>,
    regularisation: &DMatrix<f64>,
) -> Result<DMatrix<f64>, IdentError> {
    let (dim_x, dim_u) = influence.shape();
    if weight.shape() != (dim_x, dim_x) {
        return Err(IdentError::Shape {
            what: "the weight W",
            expected: dim_x * dim_x,
            got: weight.len(),
        });
    }
    if regularisation.shape() != (dim_u, dim_u) {
        return Err(IdentError::Shape {
            what: "the regularisation R",
            expected: dim_u * dim_u,
            got: regularisation.len(),
        });
    }
    let weighted = influence.transpose() * weight;
    let normal = &weighted * influence + regularisation;
    let singular = normal.clone().svd(false, false).singular_values;
    let largest = singular.max();
    if !(largest.is_finite() && largest > 0.0 && singular.min() > RANK_TOLERANCE * largest) {
        return Err(IdentError::SingularControl);
    }
    let inverse = normal.try_inverse().ok_or(IdentError::SingularControl)?;
    Ok(inverse * weighted)
}

/// How T̂ is identified from test forces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Identification {
    /// Eq. 4.24–4.27: two test forces per shaker (the second `j` times the first), T̂ any real
    /// 2n×2m matrix (the thesis's).
    #[default]
    Real,
    /// One test force per shaker, T̂ the real form of a complex n×m matrix
    /// ([`identify_influence_complex`]).
    Complex,
}

impl Identification {
    /// The test forces of one identification with `shakers` shakers.
    pub fn test_forces(self, shakers: usize) -> usize {
        match self {
            Identification::Real => 2 * shakers,
            Identification::Complex => shakers,
        }
    }
}

/// How T̂ evolves between adaptation iterations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InfluenceUpdate {
    /// T̂ stays as identified, as in eq. 4.30.
    Fixed,
    /// T̂ takes the secant (Broyden) update `T̂ += (Δx − T̂Δu) Δuᵀ / (ΔuᵀΔu)` after each iteration.
    #[default]
    Secant,
}

/// When an adaptation attempt has converged: `|x|` (the norm of the stacked accelerometer
/// phasors) at or below a threshold, never below 1e-12 of the uncontrolled `|x0|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopRule {
    /// `|x| ≤ factor × the noise floor of the fitted phasor` given with each measurement (the
    /// ALC procedure, factor 3).
    NoiseFloor {
        /// The multiple of the phasor's noise floor, dimensionless.
        factor: f64,
    },
    /// `|x| ≤ accel_m_s2`, a fixed amplitude: the thesis's "until acceleration converges to the
    /// noise floor" (§5.1.3) read as the accelerometer's RMS noise of Table 2.
    Absolute {
        /// The threshold, in m/s².
        accel_m_s2: f64,
    },
}

impl StopRule {
    /// The threshold for a measurement whose phasor noise floor is `noise_floor_m_s2`, in m/s².
    pub fn threshold_m_s2(&self, noise_floor_m_s2: f64) -> f64 {
        match *self {
            StopRule::NoiseFloor { factor } => factor * noise_floor_m_s2,
            StopRule::Absolute { accel_m_s2 } => accel_m_s2,
        }
    }
}

/// The settings of the adaptive controller.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveConfig {
    /// The number n of accelerometers; x has 2n entries.
    pub sensors: usize,
    /// The number m of cancellation shakers; u has 2m entries.
    pub shakers: usize,
    /// The mass of the bearing housing, in kilograms, used to size the test forces.
    pub housing_mass_kg: f64,
    /// The step gain α, dimensionless; 1 takes the full least-squares step.
    pub alpha: f64,
    /// The 2n×2n weight W of the performance measure `xᵀ W x` (eq. 4.28).
    pub weight: DMatrix<f64>,
    /// The 2m×2m control-effort penalty R, in (m/s²)²/N².
    pub regularisation: DMatrix<f64>,
    /// The most adaptation iterations per identification attempt.
    pub max_iterations: u32,
    /// The most identification attempts before "failure to identify".
    pub max_attempts: u32,
    /// When an attempt has converged.
    pub stop: StopRule,
    /// κ in the test force `δ = κ · m_h · |x0|`, dimensionless.
    pub test_force_factor: f64,
    /// The smallest test force, in newtons.
    pub min_test_force_n: f64,
    /// The largest amplitude any cancellation shaker may be asked for, in newtons.
    pub shaker_limit_n: f64,
    /// The rotation of the second attempt's test forces in each shaker's complex plane, in degrees.
    pub retry_rotation_deg: f64,
    /// The second attempt's test force as a multiple of the first's, dimensionless.
    pub retry_scale: f64,
    /// How T̂ evolves between iterations.
    pub influence_update: InfluenceUpdate,
    /// How T̂ is identified: two test forces per shaker or one.
    pub identification: Identification,
}

impl AdaptiveConfig {
    /// The default settings for n sensors, m shakers and a housing mass in kilograms: α = 1,
    /// W = I, R = 0, 7 iterations, 2 attempts, a stop at 3 phasor noise floors, κ = 0.5, 1 N smallest
    /// test force, 1110 N shaker limit, second attempt rotated 45° and 1.5 times larger.
    pub fn new(sensors: usize, shakers: usize, housing_mass_kg: f64) -> Self {
        Self {
            sensors,
            shakers,
            housing_mass_kg,
            alpha: 1.0,
            weight: DMatrix::identity(2 * sensors, 2 * sensors),
            regularisation: DMatrix::zeros(2 * shakers, 2 * shakers),
            max_iterations: 7,
            max_attempts: 2,
            stop: StopRule::NoiseFloor { factor: 3.0 },
            test_force_factor: 0.5,
            min_test_force_n: 1.0,
            shaker_limit_n: 1110.0,
            retry_rotation_deg: 45.0,
            retry_scale: 1.5,
            influence_update: InfluenceUpdate::Secant,
            identification: Identification::Real,
        }
    }

    /// Checks every setting, naming the first bad one.
    fn validate(&self) -> Result<(), AdaptiveError> {
        let invalid = |key: &'static str, value: f64, reason: &'static str| {
            Err(AdaptiveError::InvalidConfig { key, value, reason })
        };
        let positive = |value: f64| value.is_finite() && value > 0.0;
        if self.sensors == 0 {
            return invalid("sensors", 0.0, "must be at least 1");
        }
        if self.shakers == 0 {
            return invalid("shakers", 0.0, "must be at least 1");
        }
        if !positive(self.housing_mass_kg) {
            return invalid("housing_mass_kg", self.housing_mass_kg, "must be positive");
        }
        if !positive(self.alpha) {
            return invalid("alpha", self.alpha, "must be positive");
        }
        let (dim_x, dim_u) = (2 * self.sensors, 2 * self.shakers);
        if self.weight.shape() != (dim_x, dim_x) || self.weight.iter().any(|w| !w.is_finite()) {
            return invalid(
                "weight",
                self.weight.nrows() as f64,
                "must be a finite 2n×2n matrix",
            );
        }
        if self.regularisation.shape() != (dim_u, dim_u)
            || self.regularisation.iter().any(|r| !r.is_finite())
        {
            return invalid(
                "regularisation",
                self.regularisation.nrows() as f64,
                "must be a finite 2m×2m matrix",
            );
        }
        if self.max_iterations == 0 {
            return invalid("max_iterations", 0.0, "must be at least 1");
        }
        if self.max_attempts == 0 {
            return invalid("max_attempts", 0.0, "must be at least 1");
        }
        match self.stop {
            StopRule::NoiseFloor { factor } if !(factor.is_finite() && factor >= 0.0) => {
                return invalid("stop.factor", factor, "must not be negative");
            }
            StopRule::Absolute { accel_m_s2 } if !(accel_m_s2.is_finite() && accel_m_s2 >= 0.0) => {
                return invalid("stop.accel_m_s2", accel_m_s2, "must not be negative");
            }
            _ => {}
        }
        if !positive(self.test_force_factor) {
            return invalid(
                "test_force_factor",
                self.test_force_factor,
                "must be positive",
            );
        }
        if !positive(self.min_test_force_n) {
            return invalid(
                "min_test_force_n",
                self.min_test_force_n,
                "must be positive",
            );
        }
        if !positive(self.shaker_limit_n) {
            return invalid("shaker_limit_n", self.shaker_limit_n, "must be positive");
        }
        if !self.retry_rotation_deg.is_finite() {
            return invalid(
                "retry_rotation_deg",
                self.retry_rotation_deg,
                "must be finite",
            );
        }
        if !positive(self.retry_scale) {
            return invalid("retry_scale", self.retry_scale, "must be positive");
        }
        Ok(())
    }
}

/// What the caller did wrong when driving the controller.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AdaptiveError {
    /// A setting is out of range.
    #[error("setting '{key}' is '{value}', it {reason}")]
    InvalidConfig {
        /// The name of the setting.
        key: &'static str,
        /// The bad value (a size for matrices).
        value: f64,
        /// What the setting must be.
        reason: &'static str,
    },
    /// A vector or matrix has the wrong size.
    #[error("{what} has '{got}' entries, expected '{expected}'")]
    Shape {
        /// What has the wrong size.
        what: &'static str,
        /// The size expected.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// A measured value or the noise floor is NaN, infinite or negative.
    #[error("{what} is not a finite measurement")]
    NotFinite {
        /// What is not finite.
        what: &'static str,
    },
    /// A measurement arrived when none was asked for.
    #[error("no measurement is expected: the controller is {state}")]
    NotExpecting {
        /// The state the controller is in.
        state: &'static str,
    },
}

/// The class of a result, as in the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutcomeClass {
    /// The final acceleration is below [`STRONG_LIMIT_M_S2`].
    Strong,
    /// The final acceleration is between [`STRONG_LIMIT_M_S2`] and [`WEAK_LIMIT_M_S2`].
    Weak,
    /// The final acceleration is above [`WEAK_LIMIT_M_S2`], or the run was aborted.
    Failure,
}

impl OutcomeClass {
    /// Classifies a final acceleration amplitude in m/s².
    pub fn from_accel_m_s2(accel_m_s2: f64) -> Self {
        if accel_m_s2 < STRONG_LIMIT_M_S2 {
            Self::Strong
        } else if accel_m_s2 <= WEAK_LIMIT_M_S2 {
            Self::Weak
        } else {
            Self::Failure
        }
    }
}

/// The kind of a measured stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageKind {
    /// A point of an identification: its base (step 0) or a test force (steps 1..=2m, or 1..=m
    /// with [`Identification::Complex`]).
    Identify,
    /// An adaptation iteration (steps 1..); step 0 is the start point when T̂ was given.
    Adapt,
}

/// One measured stage of a run, for reports.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// What the stage was.
    pub kind: StageKind,
    /// The identification attempt it belongs to, from 1.
    pub attempt: u32,
    /// The test force number or iteration number within the attempt.
    pub step: u32,
    /// The applied cancellation, stacked real phasors in newtons.
    pub u: DVector<f64>,
    /// The measured acceleration, stacked real phasors in m/s².
    pub x: DVector<f64>,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Strong, weak or failure.
    pub class: OutcomeClass,
    /// Why the run stopped when that was not plain convergence, for the report.
    pub reason: Option<String>,
    /// The identification attempts used.
    pub attempts: u32,
    /// The adaptation iterations done, over all attempts.
    pub iterations: u32,
    /// The last measured cancellation, stacked real phasors in newtons.
    pub u: DVector<f64>,
    /// The acceleration measured at `u`, stacked real phasors in m/s².
    pub x: DVector<f64>,
    /// The amplitude `|x|` of the final acceleration, in m/s².
    pub accel_m_s2: f64,
    /// Every measured stage in order.
    pub history: Vec<Stage>,
}

/// What the controller asks for next.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Apply this cancellation (stacked real phasors in newtons), measure, and call `measured`.
    Apply(DVector<f64>),
    /// The run is over.
    Done(Outcome),
}

/// The phase of a run.
#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Idle,
    Identifying {
        base_u: DVector<f64>,
        base_x: DVector<f64>,
        probes: Vec<DVector<f64>>,
        responses: Vec<DVector<f64>>,
    },
    Adapting(Adaptation),
    Done(Outcome),
}

/// The state of an adaptation attempt between two measurements.
#[derive(Debug, Clone, PartialEq)]
struct Adaptation {
    /// The influence matrix T̂ in use.
    influence: DMatrix<f64>,
    /// The control gain `(T̂ᵀ W T̂ + R)⁻¹ T̂ᵀ W` of `influence`.
    gain: DMatrix<f64>,
    /// The iterations measured so far in this attempt.
    iteration: u32,
    /// The cancellation the pending one was computed from.
    previous_u: DVector<f64>,
    /// The acceleration measured at `previous_u`.
    previous_x: DVector<f64>,
    /// The cancellation asked for and not yet measured.
    pending_u: DVector<f64>,
}

/// The adaptive open-loop controller: a pure state machine fed with measured phasors.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveController {
    config: AdaptiveConfig,
    phase: Phase,
    /// The uncontrolled response x0, which sizes the test forces.
    uncontrolled: DVector<f64>,
    /// The latest noise floor given, in m/s².
    noise_floor_m_s2: f64,
    /// How much of the last change's transient the latest measurement may still hold, in m/s².
    settle_margin_m_s2: f64,
    /// The last measured pair.
    last: Option<(DVector<f64>, DVector<f64>)>,
    /// The measured pair with the smallest `|x|`.
    best: Option<(DVector<f64>, DVector<f64>)>,
    attempt: u32,
    iterations: u32,
    history: Vec<Stage>,
}

impl AdaptiveController {
    /// Creates an idle controller after checking the settings.
    pub fn try_new(config: AdaptiveConfig) -> Result<Self, AdaptiveError> {
        config.validate()?;
        let dim_x = 2 * config.sensors;
        Ok(Self {
            config,
            phase: Phase::Idle,
            uncontrolled: DVector::zeros(dim_x),
            noise_floor_m_s2: 0.0,
            settle_margin_m_s2: 0.0,
            last: None,
            best: None,
            attempt: 0,
            iterations: 0,
            history: Vec::new(),
        })
    }

    /// Returns the settings.
    pub fn config(&self) -> &AdaptiveConfig {
        &self.config
    }

    /// Returns every measured stage so far.
    pub fn history(&self) -> &[Stage] {
        &self.history
    }

    /// Returns the current identification attempt, from 1 (0 before a start).
    pub fn attempt(&self) -> u32 {
        self.attempt
    }

    /// Returns the influence matrix T̂ in use while adapting.
    pub fn influence(&self) -> Option<&DMatrix<f64>> {
        match &self.phase {
            Phase::Adapting(adaptation) => Some(&adaptation.influence),
            _ => None,
        }
    }

    /// Returns the outcome once the run is over.
    pub fn outcome(&self) -> Option<&Outcome> {
        match &self.phase {
            Phase::Done(outcome) => Some(outcome),
            _ => None,
        }
    }

    /// Forgets the run and returns to idle, keeping the settings.
    pub fn reset(&mut self) {
        self.phase = Phase::Idle;
        self.uncontrolled = DVector::zeros(2 * self.config.sensors);
        self.noise_floor_m_s2 = 0.0;
        self.settle_margin_m_s2 = 0.0;
        self.last = None;
        self.best = None;
        self.attempt = 0;
        self.iterations = 0;
        self.history.clear();
    }

    /// Starts a run from the uncontrolled response `x0` measured at u = 0, identifying T first.
    /// `x0` is the base point of the first identification and is not measured again.
    ///
    /// The noise floor is that of `|x|` in m/s²: for sensors measured by `measure`, the root sum
    /// of squares of the `phasor_noise_floor` of each real and imaginary part.
    pub fn start(
        &mut self,
        x0: &DVector<f64>,
        noise_floor_m_s2: f64,
    ) -> Result<Step, AdaptiveError> {
        self.begin(x0, noise_floor_m_s2)?;
        let u0 = DVector::zeros(2 * self.config.shakers);
        self.record(StageKind::Identify, 0, &u0, x0);
        if let Some(step) = self.converged_at_start() {
            return Ok(step);
        }
        Ok(self.begin_identification(u0, x0.clone()))
    }

    /// Starts a run from the uncontrolled response `x0` at u = 0 with a given T̂ (2n×2m), adapting
    /// at once without identification.
    pub fn start_with_influence(
        &mut self,
        x0: &DVector<f64>,
        noise_floor_m_s2: f64,
        influence: &DMatrix<f64>,
    ) -> Result<Step, AdaptiveError> {
        let shape = (2 * self.config.sensors, 2 * self.config.shakers);
        if influence.shape() != shape || influence.iter().any(|t| !t.is_finite()) {
            return Err(AdaptiveError::Shape {
                what: "the influence matrix",
                expected: shape.0 * shape.1,
                got: influence.len(),
            });
        }
        self.begin(x0, noise_floor_m_s2)?;
        let u0 = DVector::zeros(shape.1);
        self.record(StageKind::Adapt, 0, &u0, x0);
        if let Some(step) = self.converged_at_start() {
            return Ok(step);
        }
        Ok(self.begin_adaptation(influence.clone(), u0, x0.clone()))
    }

    /// What the pending `Step::Apply` is for: a test force (`Identify` and its number, from 1 to
    /// 2m) or an adaptive iteration (`Adapt` and its number); `None` when nothing is pending.
    pub fn pending(&self) -> Option<(StageKind, u32)> {
        match &self.phase {
            Phase::Identifying { responses, .. } => {
                Some((StageKind::Identify, responses.len() as u32 + 1))
            }
            Phase::Adapting(a) => Some((StageKind::Adapt, a.iteration + 1)),
            Phase::Idle | Phase::Done(_) => None,
        }
    }

    /// Feeds the acceleration `x` measured at the cancellation last asked for, with the noise floor
    /// of `|x|` in m/s², and returns what to do next.
    pub fn measured(
        &mut self,
        x: &DVector<f64>,
        noise_floor_m_s2: f64,
    ) -> Result<Step, AdaptiveError> {
        self.measured_within(x, noise_floor_m_s2, 0.0)
    }

    /// As [`measured`](Self::measured), for a measurement that may still hold up to
    /// `settle_margin_m_s2` of the transient after the last change (the settle rule's
    /// tolerance). The acceleration counts as grown only when it grew by more than the
    /// convergence threshold plus that margin: a residual transient is not a divergence.
    pub fn measured_within(
        &mut self,
        x: &DVector<f64>,
        noise_floor_m_s2: f64,
        settle_margin_m_s2: f64,
    ) -> Result<Step, AdaptiveError> {
        self.check_measurement(x, noise_floor_m_s2)?;
        if !(settle_margin_m_s2.is_finite() && settle_margin_m_s2 >= 0.0) {
            return Err(AdaptiveError::NotFinite {
                what: "the settle margin",
            });
        }
        self.settle_margin_m_s2 = settle_margin_m_s2;
        let phase = std::mem::replace(&mut self.phase, Phase::Idle);
        match phase {
            Phase::Idle => Err(AdaptiveError::NotExpecting { state: "idle" }),
            Phase::Done(outcome) => {
                self.phase = Phase::Done(outcome);
                Err(AdaptiveError::NotExpecting { state: "done" })
            }
            Phase::Identifying {
                base_u,
                base_x,
                probes,
                mut responses,
            } => {
                self.noise_floor_m_s2 = noise_floor_m_s2;
                let Some(u) = probes.get(responses.len()).cloned() else {
                    return Ok(self.finish(true, Some("internal: no pending test force".into())));
                };
                responses.push(x.clone());
                self.record(StageKind::Identify, responses.len() as u32, &u, x);
                self.note(&u, x);
                if let Some(next) = probes.get(responses.len()).cloned() {
                    self.phase = Phase::Identifying {
                        base_u,
                        base_x,
                        probes,
                        responses,
                    };
                    return Ok(Step::Apply(next));
                }
                let mut controls = vec![base_u.clone()];
                controls.extend(probes);
                let mut measured = vec![base_x.clone()];
                measured.extend(responses);
                let identified = match self.config.identification {
                    Identification::Real => identify_influence(&controls, &measured),
                    Identification::Complex => identify_influence_complex(&controls, &measured),
                };
                match identified {
                    Ok(influence) => Ok(self.begin_adaptation(influence, base_u, base_x)),
                    Err(err) => Ok(self.finish(true, Some(format!("failure to identify: {err}")))),
                }
            }
            Phase::Adapting(mut adaptation) => {
                self.noise_floor_m_s2 = noise_floor_m_s2;
                adaptation.iteration += 1;
                self.iterations += 1;
                let u = adaptation.pending_u.clone();
                self.record(StageKind::Adapt, adaptation.iteration, &u, x);
                self.note(&u, x);
                Ok(self.after_iteration(adaptation, x))
            }
        }
    }

    /// Forces a new identification from the last measured cancellation, with the test force set
    /// of the next attempt, as the operator's manual re-identification.
    pub fn reidentify(&mut self) -> Result<Step, AdaptiveError> {
        let Some((u, x)) = self.last.clone() else {
            return Err(AdaptiveError::NotExpecting { state: "idle" });
        };
        self.attempt += 1;
        Ok(self.begin_identification(u, x))
    }

    /// Checks `x0` and resets the run around it.
    fn begin(&mut self, x0: &DVector<f64>, noise_floor_m_s2: f64) -> Result<(), AdaptiveError> {
        self.check_measurement(x0, noise_floor_m_s2)?;
        self.reset();
        self.uncontrolled = x0.clone();
        self.noise_floor_m_s2 = noise_floor_m_s2;
        self.attempt = 1;
        self.note(&DVector::zeros(2 * self.config.shakers), x0);
        Ok(())
    }

    fn check_measurement(
        &self,
        x: &DVector<f64>,
        noise_floor_m_s2: f64,
    ) -> Result<(), AdaptiveError> {
        let dim_x = 2 * self.config.sensors;
        if x.len() != dim_x {
            return Err(AdaptiveError::Shape {
                what: "the acceleration vector",
                expected: dim_x,
                got: x.len(),
            });
        }
        if x.iter().any(|value| !value.is_finite()) {
            return Err(AdaptiveError::NotFinite {
                what: "the acceleration",
            });
        }
        if !(noise_floor_m_s2.is_finite() && noise_floor_m_s2 >= 0.0) {
            return Err(AdaptiveError::NotFinite {
                what: "the noise floor",
            });
        }
        Ok(())
    }

    /// The acceleration amplitude at or below which the run has converged, in m/s².
    fn threshold_m_s2(&self) -> f64 {
        self.config
            .stop
            .threshold_m_s2(self.noise_floor_m_s2)
            .max(RELATIVE_FLOOR * self.uncontrolled.norm())
    }

    fn converged_at_start(&mut self) -> Option<Step> {
        (self.uncontrolled.norm() <= self.threshold_m_s2()).then(|| self.finish(false, None))
    }

    fn record(&mut self, kind: StageKind, step: u32, u: &DVector<f64>, x: &DVector<f64>) {
        self.history.push(Stage {
            kind,
            attempt: self.attempt,
            step,
            u: u.clone(),
            x: x.clone(),
        });
    }

    /// Remembers a measured pair as the last, and as the best if its `|x|` is the smallest.
    fn note(&mut self, u: &DVector<f64>, x: &DVector<f64>) {
        self.last = Some((u.clone(), x.clone()));
        let better = self
            .best
            .as_ref()
            .is_none_or(|(_, best_x)| x.norm() < best_x.norm());
        if better {
            self.best = Some((u.clone(), x.clone()));
        }
    }

    /// Sizes the test forces of the current attempt around `base_u` and asks for the first.
    fn begin_identification(&mut self, base_u: DVector<f64>, base_x: DVector<f64>) -> Step {
        let config = &self.config;
        let retry = self.attempt >= 2 && self.attempt.is_multiple_of(2);
        let (rotation_rad, scale) = if retry {
            (config.retry_rotation_deg.to_radians(), config.retry_scale)
        } else {
            (0.0, 1.0)
        };
        let sized_n =
            (config.test_force_factor * config.housing_mass_kg * self.uncontrolled.norm())
                .max(config.min_test_force_n)
                * scale;
        // Every shaker must stay within its limit at base + δ in any direction.
        let largest_base_n = real_to_phasors(&base_u)
            .iter()
            .map(|phasor| phasor.norm())
            .fold(0.0, f64::max);
        let room_n = config.shaker_limit_n - largest_base_n;
        let delta_n = sized_n.min(room_n);
        let has_room = delta_n > 1e-9 * config.shaker_limit_n;
        if !has_room {
            let reason = format!(
                "no room for test forces: cancellation force '{largest_base_n:.1} N' is at the shaker limit '{} N'",
                config.shaker_limit_n
            );
            return self.finish(true, Some(reason));
        }
        // The second direction is the first times j, exactly, so the first set lies on the axes.
        let first_direction = Complex::from_polar(delta_n, rotation_rad);
        let directions = [first_direction, first_direction * Complex::i()];
        let per_shaker = config.identification.test_forces(1);
        let mut probes = Vec::with_capacity(config.identification.test_forces(config.shakers));
        for shaker in 0..config.shakers {
            for &direction in &directions[..per_shaker] {
                let mut probe = base_u.clone();
                probe[2 * shaker] += direction.re;
                probe[2 * shaker + 1] += direction.im;
                probes.push(probe);
            }
        }
        let Some(first) = probes.first().cloned() else {
            return self.finish(
                true,
                Some("internal: no test forces for zero shakers".into()),
            );
        };
        self.phase = Phase::Identifying {
            base_u,
            base_x,
            probes,
            responses: Vec::new(),
        };
        Step::Apply(first)
    }

    /// Computes the gain from T̂ and asks for the first step from `(u, x)`.
    fn begin_adaptation(
        &mut self,
        influence: DMatrix<f64>,
        u: DVector<f64>,
        x: DVector<f64>,
    ) -> Step {
        let gain = match control_gain(&influence, &self.config.weight, &self.config.regularisation)
        {
            Ok(gain) => gain,
            Err(err) => return self.finish(true, Some(format!("failure to identify: {err}"))),
        };
        self.step_from(influence, gain, 0, u, x)
    }

    /// Asks for `u − α K x`, unless it exceeds the shaker limit or no longer moves.
    fn step_from(
        &mut self,
        influence: DMatrix<f64>,
        gain: DMatrix<f64>,
        iteration: u32,
        u: DVector<f64>,
        x: DVector<f64>,
    ) -> Step {
        let delta_u = -(&gain * &x) * self.config.alpha;
        if iteration > 0 && delta_u.norm() <= STALL_FRACTION * u.norm() {
            return self.finish(false, None);
        }
        let next = &u + &delta_u;
        let required_n = real_to_phasors(&next)
            .iter()
            .map(|phasor| phasor.norm())
            .fold(0.0, f64::max);
        // A NaN force must also stop the run, hence the positive comparison.
        let within_limit = required_n <= self.config.shaker_limit_n;
        if !within_limit {
            let reason = format!(
                "cancellation force '{required_n:.1} N' exceeds the shaker limit '{} N'",
                self.config.shaker_limit_n
            );
            return self.finish(true, Some(reason));
        }
        self.phase = Phase::Adapting(Adaptation {
            influence,
            gain,
            iteration,
            previous_u: u,
            previous_x: x,
            pending_u: next.clone(),
        });
        Step::Apply(next)
    }

    /// Decides what follows a measured iteration.
    fn after_iteration(&mut self, adaptation: Adaptation, x: &DVector<f64>) -> Step {
        let Adaptation {
            mut influence,
            mut gain,
            iteration,
            previous_u,
            previous_x,
            pending_u: u,
        } = adaptation;
        let threshold_m_s2 = self.threshold_m_s2();
        let (norm, previous_norm) = (x.norm(), previous_x.norm());
        if norm <= threshold_m_s2 {
            return self.finish(false, None);
        }
        if norm > previous_norm + threshold_m_s2 + self.settle_margin_m_s2 {
            if self.attempt < self.config.max_attempts {
                self.attempt += 1;
                let (best_u, best_x) = self.best.clone().unwrap_or((u, x.clone()));
                return self.begin_identification(best_u, best_x);
            }
            let reason = format!(
                "failure to identify: the acceleration grew from '{previous_norm:.4} m/s²' to '{norm:.4} m/s²' in attempt '{}'",
                self.attempt
            );
            return self.finish(true, Some(reason));
        }
        if iteration >= self.config.max_iterations {
            let reason = format!("iteration limit '{}' reached", self.config.max_iterations);
            return self.finish(false, Some(reason));
        }
        if self.config.influence_update == InfluenceUpdate::Secant {
            let delta_u = &u - &previous_u;
            let delta_x = x - &previous_x;
            let delta_u_sq = delta_u.norm_squared();
            if delta_u_sq > 0.0 && delta_x.norm() > SECANT_MIN_SNR * threshold_m_s2 {
                let correction =
                    (&delta_x - &influence * &delta_u) * delta_u.transpose() / delta_u_sq;
                let updated = &influence + correction;
                // An update that makes the gain singular is dropped and the old T̂ kept.
                if let Ok(updated_gain) =
                    control_gain(&updated, &self.config.weight, &self.config.regularisation)
                {
                    influence = updated;
                    gain = updated_gain;
                }
            }
        }
        self.step_from(influence, gain, iteration, u, x.clone())
    }

    /// Ends the run with the last measured pair.
    fn finish(&mut self, aborted: bool, reason: Option<String>) -> Step {
        let (u, x) = self.last.clone().unwrap_or_else(|| {
            (
                DVector::zeros(2 * self.config.shakers),
                self.uncontrolled.clone(),
            )
        });
        let accel_m_s2 = x.norm();
        let class = if aborted {
            OutcomeClass::Failure
        } else {
            OutcomeClass::from_accel_m_s2(accel_m_s2)
        };
        let outcome = Outcome {
            class,
            reason,
            attempts: self.attempt,
            iterations: self.iterations,
            u,
            x,
            accel_m_s2,
            history: self.history.clone(),
        };
        self.phase = Phase::Done(outcome.clone());
        Step::Done(outcome)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use rand::RngExt;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::Normal;

    const HOUSING_MASS_KG: f64 = 10.0;

    /// The plant's complex gain, in m/s² per N: a little less than the free housing's 1/m_h.
    fn plant_gain() -> Complex<f64> {
        Complex::from_polar(0.08, -0.5)
    }

    fn gain_matrix(gain: Complex<f64>) -> DMatrix<f64> {
        real_representation(&DMatrix::from_element(1, 1, gain))
    }

    fn x0() -> DVector<f64> {
        DVector::from_vec(vec![20.0, -15.0])
    }

    fn controller(config: AdaptiveConfig) -> AdaptiveController {
        AdaptiveController::try_new(config).unwrap()
    }

    /// A linear plant `x = T u + x0`.
    fn linear(
        influence: DMatrix<f64>,
        x0: DVector<f64>,
    ) -> impl FnMut(&AdaptiveController, &DVector<f64>) -> DVector<f64> {
        move |_, u| &influence * u + &x0
    }

    /// Applies every step to the plant until the run ends.
    fn drive(
        controller: &mut AdaptiveController,
        mut step: Step,
        mut plant: impl FnMut(&AdaptiveController, &DVector<f64>) -> DVector<f64>,
        noise_floor_m_s2: f64,
    ) -> Outcome {
        for _ in 0..100 {
            match step {
                Step::Done(outcome) => return outcome,
                Step::Apply(u) => {
                    let x = plant(controller, &u);
                    step = controller.measured(&x, noise_floor_m_s2).unwrap();
                }
            }
        }
        panic!("the run did not end within 100 steps");
    }

    fn count(outcome: &Outcome, kind: StageKind) -> usize {
        outcome
            .history
            .iter()
            .filter(|stage| stage.kind == kind)
            .count()
    }

    #[test]
    fn exact_influence_converges_in_one_step() {
        let t = gain_matrix(plant_gain());
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start_with_influence(&x0(), 1e-6, &t).unwrap();
        let outcome = drive(&mut c, step, linear(t, x0()), 1e-6);
        assert_eq!(outcome.iterations, 1);
        assert_eq!(outcome.class, OutcomeClass::Strong);
        assert_eq!(outcome.reason, None);
        assert!(
            outcome.accel_m_s2 < 1e-12 * x0().norm(),
            "{:e}",
            outcome.accel_m_s2
        );
        // The cancellation is −x0 / g, the closed form of eq. 4.30 for a complex scalar.
        let want = -Complex::new(20.0, -15.0) / plant_gain();
        assert!((real_to_phasors(&outcome.u)[0] - want).norm() < 1e-10 * want.norm());
        assert_eq!(count(&outcome, StageKind::Identify), 0);
    }

    /// Two sensors, one shaker: a complex 2 × 1 influence, the free housing's at two points.
    fn two_sensor_gain() -> DMatrix<Complex<f64>> {
        DMatrix::from_column_slice(
            2,
            1,
            &[
                Complex::from_polar(0.08, -0.5),
                Complex::from_polar(0.05, 2.0),
            ],
        )
    }

    #[test]
    fn one_test_force_a_shaker_identifies_a_complex_influence() {
        let g = two_sensor_gain();
        let t = real_representation(&g);
        let x0 = DVector::from_vec(vec![20.0, -15.0, 3.0, 7.0]);
        let base = DVector::from_vec(vec![40.0, -10.0]);
        let probe = DVector::from_vec(vec![40.0 + 25.0, -10.0 + 10.0]);
        let controls = [base.clone(), probe.clone()];
        let responses = [&t * &base + &x0, &t * &probe + &x0];
        let found = identify_influence_complex(&controls, &responses).unwrap();
        assert!((&found - &t).norm() < 1e-13 * t.norm(), "{found}");
        // The real identification of eq. 4.24-4.27 cannot from one test force: it needs two.
        assert_eq!(
            identify_influence(&controls, &responses),
            Err(IdentError::RankDeficient { rank: 1, needed: 2 })
        );
        // No test force at all, and phasors of odd length, are refused.
        assert_eq!(
            identify_influence_complex(&[base.clone(), base.clone()], &responses),
            Err(IdentError::RankDeficient { rank: 0, needed: 1 })
        );
        let odd = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        assert!(matches!(
            identify_influence_complex(&controls, &[odd.clone(), odd]),
            Err(IdentError::Shape {
                what: "a response vector",
                expected: 4,
                got: 3
            })
        ));
    }

    #[test]
    fn the_complex_identification_takes_one_stage_and_converges_as_the_real_one() {
        let t = real_representation(&two_sensor_gain());
        // A response the shaker can cancel exactly (u = [-250, 125] N), so both stop at the floor.
        let x0 = &t * DVector::from_vec(vec![250.0, -125.0]);
        let mut results = Vec::new();
        for identification in [Identification::Real, Identification::Complex] {
            let mut config = AdaptiveConfig::new(2, 1, HOUSING_MASS_KG);
            config.identification = identification;
            let mut c = controller(config);
            let step = c.start(&x0, 1e-6).unwrap();
            let outcome = drive(&mut c, step, linear(t.clone(), x0.clone()), 1e-6);
            assert_eq!(outcome.class, OutcomeClass::Strong, "{identification:?}");
            assert_eq!(
                // The base (step 0) and the test forces.
                count(&outcome, StageKind::Identify),
                1 + identification.test_forces(1),
                "{identification:?}"
            );
            results.push(outcome.u);
        }
        // Both reach the cancellation.
        let want = DVector::from_vec(vec![-250.0, 125.0]);
        for u in &results {
            assert!((u - &want).norm() < 1e-6 * want.norm(), "{u}");
        }
    }

    #[test]
    fn gain_and_phase_errors_converge_with_the_secant_update() {
        for phase_error_deg in [45.0_f64, -45.0] {
            let t = gain_matrix(plant_gain());
            let wrong =
                gain_matrix(plant_gain() * Complex::from_polar(1.3, phase_error_deg.to_radians()));
            let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
            let step = c.start_with_influence(&x0(), 0.0, &wrong).unwrap();
            let outcome = drive(&mut c, step, linear(t, x0()), 0.0);
            assert!(outcome.iterations <= 7, "{} iterations", outcome.iterations);
            assert!(
                outcome.accel_m_s2 < 1e-6 * x0().norm(),
                "{:e}",
                outcome.accel_m_s2
            );
            assert_eq!(outcome.class, OutcomeClass::Strong);
            assert_eq!(outcome.attempts, 1);
            assert_eq!(
                count(&outcome, StageKind::Identify),
                0,
                "no re-identification needed"
            );
        }
    }

    #[test]
    fn fixed_influence_contracts_by_the_predicted_factor() {
        // With T̂ = ĝ fixed, each step multiplies x by 1 − g/ĝ (eq. 4.30 on a complex scalar).
        let error = Complex::from_polar(1.3, 45_f64.to_radians());
        let t = gain_matrix(plant_gain());
        let wrong = gain_matrix(plant_gain() * error);
        let mut config = AdaptiveConfig::new(1, 1, HOUSING_MASS_KG);
        config.influence_update = InfluenceUpdate::Fixed;
        let mut c = controller(config);
        let step = c.start_with_influence(&x0(), 0.0, &wrong).unwrap();
        let outcome = drive(&mut c, step, linear(t, x0()), 0.0);
        let factor = (Complex::new(1.0, 0.0) - error.inv()).norm();
        let norms: Vec<f64> = outcome.history.iter().map(|stage| stage.x.norm()).collect();
        assert_eq!(norms.len(), 8);
        for pair in norms.windows(2) {
            assert!((pair[1] / pair[0] - factor).abs() < 1e-9);
        }
        assert_eq!(outcome.iterations, 7);
        assert_eq!(
            outcome.reason.as_deref(),
            Some("iteration limit '7' reached")
        );
    }

    #[test]
    fn influence_off_by_120_degrees_triggers_reidentification() {
        let t = gain_matrix(plant_gain());
        let wrong = gain_matrix(plant_gain() * Complex::from_polar(1.0, 120_f64.to_radians()));
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start_with_influence(&x0(), 1e-6, &wrong).unwrap();
        let outcome = drive(&mut c, step, linear(t, x0()), 1e-6);
        assert_eq!(outcome.attempts, 2);
        assert_eq!(outcome.class, OutcomeClass::Strong);
        assert!(outcome.accel_m_s2 < 1e-9);
        // The first iteration grew |x| by |1 − e^{−j120°}| = √3.
        let first = &outcome.history[1];
        assert_eq!(
            (first.kind, first.attempt, first.step),
            (StageKind::Adapt, 1, 1)
        );
        assert!((first.x.norm() / x0().norm() - 3_f64.sqrt()).abs() < 1e-9);
        // The second attempt probes from the best point (u = 0) with the rotated, larger set.
        let probes: Vec<&Stage> = outcome
            .history
            .iter()
            .filter(|stage| stage.kind == StageKind::Identify && stage.attempt == 2)
            .collect();
        assert_eq!(probes.len(), 2);
        let delta_n = 1.5 * 0.5 * HOUSING_MASS_KG * x0().norm();
        for (probe, angle_deg) in probes.iter().zip([45.0, 135.0]) {
            let force = real_to_phasors(&probe.u)[0];
            assert!((force.norm() - delta_n).abs() < 1e-9, "{}", force.norm());
            assert!((force.arg().to_degrees() - angle_deg).abs() < 1e-9);
        }
        assert_eq!(
            outcome.history.last().map(|s| (s.kind, s.attempt)),
            Some((StageKind::Adapt, 2))
        );
    }

    #[test]
    fn divergence_after_reidentification_is_failure_to_identify() {
        // The plant turns by 120° whenever the controller adapts, so every identification misleads.
        let t = gain_matrix(plant_gain());
        let turned = gain_matrix(plant_gain() * Complex::from_polar(1.0, 120_f64.to_radians()));
        let plant = move |c: &AdaptiveController, u: &DVector<f64>| {
            let influence = if c.influence().is_some() { &turned } else { &t };
            influence * u + x0()
        };
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start(&x0(), 1e-6).unwrap();
        let outcome = drive(&mut c, step, plant, 1e-6);
        assert_eq!(outcome.class, OutcomeClass::Failure);
        assert_eq!(outcome.attempts, 2);
        let reason = outcome.reason.clone().unwrap_or_default();
        assert!(reason.starts_with("failure to identify"), "{reason}");
        assert_eq!(
            count(&outcome, StageKind::Identify),
            5,
            "base + 2 probes, then 2 more probes"
        );
    }

    #[test]
    fn weak_plant_fails_on_the_shaker_limit() {
        let gain = Complex::new(0.005, 0.0);
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start(&x0(), 1e-6).unwrap();
        let outcome = drive(&mut c, step, linear(gain_matrix(gain), x0()), 1e-6);
        assert_eq!(outcome.class, OutcomeClass::Failure);
        assert_eq!(outcome.iterations, 0);
        let required_n = x0().norm() / gain.norm();
        let reason = outcome.reason.clone().unwrap_or_default();
        assert_eq!(
            reason,
            format!("cancellation force '{required_n:.1} N' exceeds the shaker limit '1110 N'")
        );
        // No test force was ever beyond the limit either.
        assert!(
            outcome
                .history
                .iter()
                .all(|stage| real_to_phasors(&stage.u)[0].norm() <= 1110.0)
        );
    }

    #[test]
    fn two_sensors_one_shaker_identify_exactly_and_minimise_the_residual() {
        let gains = DMatrix::from_vec(2, 1, vec![plant_gain(), Complex::from_polar(0.05, 1.2)]);
        let t = real_representation(&gains);
        assert_eq!(t.shape(), (4, 2));
        let x0 = DVector::from_vec(vec![20.0, -15.0, 4.0, 9.0]);
        // Identification from base + two test forces, and from five scattered forces.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let spread = Normal::new(0.0, 100.0).unwrap();
        for p in [3_usize, 5] {
            let us: Vec<DVector<f64>> = (0..p)
                .map(|_| DVector::from_fn(2, |_, _| rng.sample(spread)))
                .collect();
            let xs: Vec<DVector<f64>> = us.iter().map(|u| &t * u + &x0).collect();
            let identified = identify_influence(&us, &xs).unwrap();
            assert!((&identified - &t).norm() < 1e-12 * t.norm(), "p = {p}");
        }
        // The closed form in complex arithmetic: U* = −(Gᴴ G)⁻¹ Gᴴ X0.
        let x0_c = DVector::from_vec(real_to_phasors(&x0));
        let gh = gains.adjoint();
        let u_star_c = -(&gh * &x0_c)[0] / (&gh * &gains)[0];
        let u_star = phasors_to_real(&[u_star_c]);
        let residual = |u: &DVector<f64>| (&t * u + &x0).norm();
        let mut c = controller(AdaptiveConfig::new(2, 1, HOUSING_MASS_KG));
        let step = c.start_with_influence(&x0, 1e-6, &t).unwrap();
        let Step::Apply(u1) = step.clone() else {
            panic!("expected a step")
        };
        assert!((&u1 - &u_star).norm() < 1e-10 * u_star.norm());
        for direction in [[1.0, 0.0], [0.0, 1.0], [-0.6, 0.8]] {
            let nudged = &u1 + DVector::from_row_slice(&direction) * 0.5;
            assert!(residual(&nudged) > residual(&u1));
        }
        let outcome = drive(&mut c, step, linear(t.clone(), x0.clone()), 1e-6);
        assert!((&outcome.u - &u_star).norm() < 1e-10 * u_star.norm());
        assert!(outcome.iterations <= 2, "stops once the step vanishes");
        assert_eq!(outcome.reason, None);
        // The full run reaches the same optimum through identification.
        let step = c.start(&x0, 1e-6).unwrap();
        let outcome = drive(&mut c, step, linear(t, x0.clone()), 1e-6);
        assert!((&outcome.u - &u_star).norm() < 1e-9 * u_star.norm());
        assert_eq!(count(&outcome, StageKind::Identify), 3);
    }

    #[test]
    fn full_run_identifies_then_converges_strong() {
        let t = gain_matrix(plant_gain());
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start(&x0(), 1e-9).unwrap();
        let outcome = drive(&mut c, step, linear(t, x0()), 1e-9);
        assert_eq!(outcome.class, OutcomeClass::Strong);
        assert!(outcome.iterations >= 1 && outcome.iterations <= 7);
        assert_eq!(outcome.attempts, 1);
        assert_eq!(count(&outcome, StageKind::Identify), 3);
        assert!(outcome.accel_m_s2 < 3e-9);
        // The test forces are δ = κ m_h |x0| along the real and the imaginary axis.
        let delta_n = 0.5 * HOUSING_MASS_KG * x0().norm();
        let probes: Vec<DVector<f64>> = outcome.history[1..3].iter().map(|s| s.u.clone()).collect();
        assert_eq!(probes[0], DVector::from_vec(vec![delta_n, 0.0]));
        assert_eq!(probes[1], DVector::from_vec(vec![0.0, delta_n]));
        assert_eq!(c.outcome(), Some(&outcome));
        assert!(
            c.measured(&x0(), 0.0).is_err(),
            "a finished run takes no measurement"
        );
    }

    #[test]
    fn noisy_run_stops_at_the_noise_floor() {
        let sigma_m_s2 = 1e-3;
        let noise = Normal::new(0.0, sigma_m_s2).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let t = gain_matrix(plant_gain());
        let plant = move |_: &AdaptiveController, u: &DVector<f64>| {
            &t * u + x0() + DVector::from_fn(2, |_, _| rng.sample(noise))
        };
        let floor_m_s2 = sigma_m_s2 * 2_f64.sqrt();
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let step = c.start(&x0(), floor_m_s2).unwrap();
        let outcome = drive(&mut c, step, plant, floor_m_s2);
        assert_eq!(outcome.class, OutcomeClass::Strong);
        assert!(outcome.accel_m_s2 <= 3.0 * floor_m_s2);
        assert!(outcome.iterations <= 7);
        assert_eq!(outcome.reason, None);
    }

    #[test]
    fn test_forces_shrink_to_the_shaker_limit() {
        let mut config = AdaptiveConfig::new(1, 1, HOUSING_MASS_KG);
        config.shaker_limit_n = 100.0;
        let mut c = controller(config);
        let Step::Apply(probe) = c.start(&x0(), 1e-6).unwrap() else {
            panic!("expected a probe")
        };
        assert!((real_to_phasors(&probe)[0].norm() - 100.0).abs() < 1e-12);
    }

    #[test]
    fn manual_reidentification_starts_from_the_current_point() {
        let t = gain_matrix(plant_gain());
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        let Step::Apply(u1) = c.start_with_influence(&x0(), 1e-6, &(&t * 2.0)).unwrap() else {
            panic!("expected a step")
        };
        let x1 = &t * &u1 + x0();
        let step = c.measured(&x1, 1e-6).unwrap();
        assert!(matches!(step, Step::Apply(_)));
        let Step::Apply(probe) = c.reidentify().unwrap() else {
            panic!("expected a probe")
        };
        assert_eq!(c.attempt(), 2);
        let offset = real_to_phasors(&(&probe - &u1))[0];
        assert!((offset.arg().to_degrees() - 45.0).abs() < 1e-9);
        let outcome = drive(&mut c, Step::Apply(probe), linear(t, x0()), 1e-6);
        assert_eq!(outcome.class, OutcomeClass::Strong);
        c.reset();
        assert!(c.history().is_empty());
        assert!(c.reidentify().is_err());
    }

    #[test]
    fn ill_posed_input_is_an_error_not_a_panic() {
        let colinear = [
            DVector::from_vec(vec![0.0, 0.0]),
            DVector::from_vec(vec![1.0, 1.0]),
            DVector::from_vec(vec![2.0, 2.0]),
        ];
        let responses = colinear.clone();
        assert_eq!(
            identify_influence(&colinear, &responses),
            Err(IdentError::RankDeficient { rank: 1, needed: 2 })
        );
        assert_eq!(
            control_gain(
                &DMatrix::zeros(2, 2),
                &DMatrix::identity(2, 2),
                &DMatrix::zeros(2, 2)
            ),
            Err(IdentError::SingularControl)
        );
        let mut config = AdaptiveConfig::new(1, 1, HOUSING_MASS_KG);
        config.alpha = 0.0;
        let err = AdaptiveController::try_new(config).unwrap_err();
        assert_eq!(
            err.to_string(),
            "setting 'alpha' is '0', it must be positive"
        );
        let mut c = controller(AdaptiveConfig::new(1, 1, HOUSING_MASS_KG));
        assert!(matches!(
            c.measured(&x0(), 0.0),
            Err(AdaptiveError::NotExpecting { .. })
        ));
        assert!(matches!(
            c.start(&DVector::zeros(3), 0.0),
            Err(AdaptiveError::Shape {
                expected: 2,
                got: 3,
                ..
            })
        ));
        assert!(
            c.start(&DVector::from_vec(vec![f64::NAN, 0.0]), 0.0)
                .is_err()
        );
        // An already quiet housing needs no cancellation at all.
        let quiet = DVector::from_vec(vec![1e-7, 0.0]);
        let Step::Done(outcome) = c.start(&quiet, 1e-6).unwrap() else {
            panic!("expected done")
        };
        assert_eq!(
            (outcome.class, outcome.iterations),
            (OutcomeClass::Strong, 0)
        );
    }
}
