//! Rig, bearing and error-model profiles: TOML in, validated configuration out.
//!
//! Validation has two stages (STYLE 15): a raw serde struct with `deny_unknown_fields` and
//! unit-suffixed keys, then `validate`, whose messages name the file, the key, the value and the
//! reason. A mistyped gain must stop the rig, not be ignored. This module knows nothing of the
//! dynamics; it only says what the rig is (thesis Appendix A, Table 2, DESIGN §3).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer};

/// A profile that cannot be used. As the project's other errors, a variant's message leaves out
/// its source, which the chain prints after it (`{:#}`, `alc_plant::error_chain`): with the
/// source in the message too, the OS's reason printed twice (issue 17).
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: cannot read")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: key '{key}': {reason}")]
    Invalid {
        path: PathBuf,
        key: String,
        reason: String,
    },
}

impl ProfileError {
    pub(crate) fn invalid(path: &Path, key: &str, reason: impl fmt::Display) -> Self {
        ProfileError::Invalid {
            path: path.to_path_buf(),
            key: key.to_string(),
            reason: reason.to_string(),
        }
    }
}

/// Reads and parses a TOML profile into its raw form.
pub fn read_toml<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, ProfileError> {
    let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_toml(&text, path)
}

/// Parses TOML text; `path` names the source in messages.
pub fn parse_toml<T: for<'de> Deserialize<'de>>(
    text: &str,
    path: &Path,
) -> Result<T, ProfileError> {
    toml::from_str(text).map_err(|e| ProfileError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().replace('\n', " | "),
    })
}

/// An array that must have exactly `N` entries. serde's fixed-size arrays read the first `N`
/// entries of a TOML array and silently drop the rest; a profile with four inertias where three
/// are expected is a mistake, so every raw array goes through this.
struct Exact<T, const N: usize>([T; N]);

impl<'de, T: Deserialize<'de>, const N: usize> Deserialize<'de> for Exact<T, N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<T>::deserialize(d)?;
        let len = v.len();
        v.try_into().map(Exact).map_err(|_| {
            serde::de::Error::invalid_length(len, &format!("an array of {N} entries").as_str())
        })
    }
}

fn exact<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    Exact::<f64, N>::deserialize(d).map(|e| e.0)
}

fn exact_opt<'de, D: Deserializer<'de>, const N: usize>(
    d: D,
) -> Result<Option<[f64; N]>, D::Error> {
    Option::<Exact<f64, N>>::deserialize(d).map(|o| o.map(|e| e.0))
}

fn exact2<'de, D: Deserializer<'de>, const M: usize, const N: usize>(
    d: D,
) -> Result<[[f64; M]; N], D::Error> {
    Exact::<Exact<f64, M>, N>::deserialize(d).map(|e| e.0.map(|row| row.0))
}

fn exact_vec<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<Vec<[f64; N]>, D::Error> {
    Vec::<Exact<f64, N>>::deserialize(d).map(|v| v.into_iter().map(|e| e.0).collect())
}

/// A small checker that names the file and the key in every message.
pub(crate) struct Check<'a> {
    pub path: &'a Path,
}

impl Check<'_> {
    pub fn finite(&self, key: &str, v: f64) -> Result<f64, ProfileError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ProfileError::invalid(
                self.path,
                key,
                format!("'{v}' is not a finite number"),
            ))
        }
    }

    pub fn positive(&self, key: &str, v: f64) -> Result<f64, ProfileError> {
        self.finite(key, v)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(ProfileError::invalid(
                self.path,
                key,
                format!("'{v}' must be greater than zero"),
            ))
        }
    }

    pub fn non_negative(&self, key: &str, v: f64) -> Result<f64, ProfileError> {
        self.finite(key, v)?;
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(ProfileError::invalid(
                self.path,
                key,
                format!("'{v}' must not be negative"),
            ))
        }
    }

    pub fn all_finite<const N: usize>(
        &self,
        key: &str,
        v: [f64; N],
    ) -> Result<[f64; N], ProfileError> {
        for (i, x) in v.iter().enumerate() {
            self.finite(&format!("{key}[{i}]"), *x)?;
        }
        Ok(v)
    }

    pub fn all_non_negative<const N: usize>(
        &self,
        key: &str,
        v: [f64; N],
    ) -> Result<[f64; N], ProfileError> {
        for (i, x) in v.iter().enumerate() {
            self.non_negative(&format!("{key}[{i}]"), *x)?;
        }
        Ok(v)
    }

    pub fn all_positive<const N: usize>(
        &self,
        key: &str,
        v: [f64; N],
    ) -> Result<[f64; N], ProfileError> {
        for (i, x) in v.iter().enumerate() {
            self.positive(&format!("{key}[{i}]"), *x)?;
        }
        Ok(v)
    }

    /// A `[low, high]` range with `low <= high`.
    pub fn range(&self, key: &str, v: [f64; 2]) -> Result<Range, ProfileError> {
        let v = self.all_finite(key, v)?;
        if v[0] > v[1] {
            return Err(ProfileError::invalid(
                self.path,
                key,
                format!(
                    "range '[{}, {}]' has its low end above its high end",
                    v[0], v[1]
                ),
            ));
        }
        Ok(Range {
            low: v[0],
            high: v[1],
        })
    }

    /// `v` within `[low, high]` (see [`bounds`]); the message gives the range with its unit
    /// (none for a dimensionless ratio: pass "").
    pub fn bounded(
        &self,
        key: &str,
        v: f64,
        (low, high): (f64, f64),
        unit: &str,
    ) -> Result<f64, ProfileError> {
        self.finite(key, v)?;
        if (low..=high).contains(&v) {
            Ok(v)
        } else {
            Err(ProfileError::invalid(
                self.path,
                key,
                format!(
                    "'{}' is outside the allowed range [{}, {}]{}{unit}",
                    num(v),
                    num(low),
                    num(high),
                    if unit.is_empty() { "" } else { " " }
                ),
            ))
        }
    }

    /// Every entry of `v` within `[low, high]`.
    pub fn all_bounded<const N: usize>(
        &self,
        key: &str,
        v: [f64; N],
        range: (f64, f64),
        unit: &str,
    ) -> Result<[f64; N], ProfileError> {
        for (i, x) in v.iter().enumerate() {
            self.bounded(&format!("{key}[{i}]"), *x, range, unit)?;
        }
        Ok(v)
    }
}

/// A number for a message: plain when moderate, in exponent form when large or small.
fn num(x: f64) -> String {
    if x != 0.0 && !(1e-2..1e5).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// The physically meaningful ranges of the rig and bearing profiles' magnitudes.
///
/// They are generous (a factor of 100 or more beyond the shipped profiles) and exist to keep
/// every numeric step finite and bounded: a gain of 1e12 A/m or a stiffness of 1e300 N/m is a
/// typo, and would otherwise reach the eigenvalue and matrix exponential computations as
/// overflowing numbers. Each rejection names the file, the key, the value and the range.
pub mod bounds {
    /// Rotor and housing mass, in kg (shipped: about 21 kg each).
    pub const MASS_KG: (f64, f64) = (0.1, 1000.0);
    /// Principal moments of inertia, in kg m² (shipped: 0.05 to 0.21).
    pub const INERTIA_KG_M2: (f64, f64) = (1e-5, 100.0);
    /// Products of inertia, in kg m².
    pub const INERTIA_PRODUCT_KG_M2: (f64, f64) = (-100.0, 100.0);
    /// Translational stiffness of rails, flexures, touchdown bars and the bearing (every entry
    /// of its matrix, cross-coupled terms included), in N/m (shipped: up to 1e8).
    pub const STIFFNESS_N_M: (f64, f64) = (-1e10, 1e10);
    /// Rotational stiffness, in N m/rad (shipped: up to 1e8).
    pub const ROTATIONAL_STIFFNESS_N_M_RAD: (f64, f64) = (-1e10, 1e10);
    /// Translational damping, in N s/m (shipped: up to 7000).
    pub const DAMPING_N_S_M: (f64, f64) = (-1e7, 1e7);
    /// Rotational damping, in N m s/rad (shipped: up to 100).
    pub const ROTATIONAL_DAMPING_N_M_S_RAD: (f64, f64) = (-1e7, 1e7);
    /// Proportional gain, in A/m (shipped: 2.75e4).
    pub const KP_A_M: (f64, f64) = (0.0, 1e7);
    /// Integral gain, in A/(m s) (shipped: 2.5e6).
    pub const KI_A_M_S: (f64, f64) = (0.0, 1e10);
    /// Derivative gain, in A s/m (shipped: 35).
    pub const KD_A_S_M: (f64, f64) = (0.0, 1e4);
    /// Filter corners (derivative filter, amplifier bandwidth), in rad/s; they must also stay
    /// below the Nyquist frequency.
    pub const FILTER_RAD_S: (f64, f64) = (1.0, 1e7);
    /// Stability margins, in 1/s (shipped: 0.5 and 10).
    pub const MARGIN_1_S: (f64, f64) = (0.0, 1e4);
    /// Coil current limit, in A (shipped: 8).
    pub const CURRENT_A: (f64, f64) = (0.0, 1000.0);
    /// Amplifier slew limit, in A/s (shipped: 2e4).
    pub const SLEW_A_S: (f64, f64) = (1.0, 1e9);
    /// Air gaps: nominal gap, touchdown clearance, force table range, in m (shipped: 0.05 to
    /// 0.95 mm).
    pub const GAP_M: (f64, f64) = (1e-6, 0.05);
    /// Shaker command ramp, in s (shipped: 0.02).
    pub const SHAKER_RAMP_S: (f64, f64) = (0.0, 10.0);
    /// Levitation gap reference ramp, in s (shipped: 0.3).
    pub const LEVITATE_RAMP_S: (f64, f64) = (1e-3, 60.0);
    /// Shaker force rating and design preload, in N (shipped: 1110 and 175).
    pub const FORCE_N: (f64, f64) = (0.0, 1e5);
    /// Coil turns (shipped: 200).
    pub const TURNS: (f64, f64) = (1.0, 1e5);
    /// Pole area, in m² (shipped: 4e-4).
    pub const POLE_AREA_M2: (f64, f64) = (1e-6, 1.0);
    /// Saturation flux density, in T (shipped: 1.5).
    pub const SATURATION_T: (f64, f64) = (0.0, 10.0);
    /// Gravity, in m/s².
    pub const GRAVITY_M_S2: (f64, f64) = (0.0, 100.0);
    /// Accelerometer range, in m/s² (shipped: 491).
    pub const ACCEL_RANGE_M_S2: (f64, f64) = (0.0, 1e6);
    /// Every coordinate of a point on a body, from its CG, in m.
    pub const POINT_M: (f64, f64) = (-10.0, 10.0);
}

/// A closed interval from which an error source is drawn uniformly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub low: f64,
    pub high: f64,
}

// ---------------------------------------------------------------------------------------------
// Rig profile
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    name: String,
    sample_rate_hz: f64,
    gravity_m_s2: f64,
    rotor: RawRotor,
    housing: RawHousing,
    points: RawPoints,
    shakers: RawShakers,
    magnets: RawMagnets,
    control: RawControl,
    touchdown: RawTouchdown,
    sensors: RawSensors,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotor {
    mass_kg: f64,
    #[serde(deserialize_with = "exact")]
    inertia_kg_m2: [f64; 3],
    #[serde(deserialize_with = "exact")]
    inertia_products_kg_m2: [f64; 3],
    #[serde(deserialize_with = "exact")]
    rail_stiffness_n_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    rail_stiffness_n_m_rad: [f64; 3],
    #[serde(deserialize_with = "exact")]
    rail_damping_n_s_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    rail_damping_n_m_s_rad: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHousing {
    mass_kg: f64,
    #[serde(deserialize_with = "exact")]
    inertia_kg_m2: [f64; 3],
    #[serde(deserialize_with = "exact")]
    inertia_products_kg_m2: [f64; 3],
    #[serde(deserialize_with = "exact")]
    flexure_stiffness_n_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    flexure_stiffness_n_m_rad: [f64; 3],
    #[serde(deserialize_with = "exact")]
    flexure_damping_n_s_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    flexure_damping_n_m_s_rad: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPoints {
    #[serde(deserialize_with = "exact")]
    bearing_on_rotor_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    bearing_on_housing_m: [f64; 3],
    #[serde(deserialize_with = "exact2")]
    gap_sensors_m: [[f64; 3]; 4],
    #[serde(deserialize_with = "exact2")]
    actuators_m: [[f64; 3]; 4],
    #[serde(deserialize_with = "exact2")]
    rel_disp_targets_m: [[f64; 3]; 2],
    #[serde(deserialize_with = "exact2")]
    rel_disp_probes_m: [[f64; 3]; 2],
    #[serde(deserialize_with = "exact")]
    excitation_shaker_m: [f64; 3],
    #[serde(deserialize_with = "exact")]
    cancellation_shaker_m: [f64; 3],
    #[serde(deserialize_with = "exact_vec")]
    accelerometers_m: Vec<[f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShakers {
    force_limit_n: f64,
    ramp_s: f64,
    design_preload_n: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMagnets {
    enabled: bool,
    nominal_gap_m: f64,
    turns: f64,
    pole_area_m2: f64,
    fringing: f64,
    saturation_t: f64,
    saturation_sharpness: f64,
    bias_ratio: f64,
    table_csv: Option<String>,
    table_gap_min_m: f64,
    table_gap_max_m: f64,
    table_gap_points: usize,
    table_current_points: usize,
    current_limit_a: f64,
    amplifier_bandwidth_rad_s: f64,
    amplifier_slew_a_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawControl {
    kp_a_m: f64,
    ki_a_m_s: f64,
    kd_a_s_m: f64,
    derivative_filter_rad_s: f64,
    notch_width: f64,
    notch_depth: NotchDepthRaw,
    stability_margin_1_s: f64,
    notch_pole_margin_1_s: f64,
    levitate_ramp_s: f64,
    #[serde(default)]
    rejection: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum NotchDepthRaw {
    Fixed(f64),
    Mode(String),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTouchdown {
    enabled: bool,
    clearance_m: f64,
    stiffness_n_m: f64,
    damping_n_s_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensors {
    accel_range_m_s2: f64,
    accel_filter: Option<String>,
}

/// The accelerometers' anti-alias filter: how the acquisition turns the continuous acceleration
/// of the sensor's point into the reading at a sample instant (key `sensors.accel_filter`; the
/// responses, in closed form and at the thesis frequencies, are on `AccelFilter::response` in
/// `sensors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AccelFilter {
    /// `"sinc1"`: an integrating converter, the mean acceleration over the last sample period,
    /// `(v(t_k) − v(t_{k−1}))/T` (the default).
    Sinc1,
    /// `"sinc2"`: two integrating stages, the triangular-weighted mean acceleration over the last
    /// two sample periods, `(z(t_k) − 2 z(t_{k−1}) + z(t_{k−2}))/T²`.
    Sinc2,
}

impl AccelFilter {
    /// The profile spelling.
    pub fn name(self) -> &'static str {
        match self {
            AccelFilter::Sinc1 => "sinc1",
            AccelFilter::Sinc2 => "sinc2",
        }
    }
}

/// The filter used when a rig profile leaves out `sensors.accel_filter`.
pub const DEFAULT_ACCEL_FILTER: AccelFilter = AccelFilter::Sinc1;

/// How deep the notch at the test frequency is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NotchDepth {
    /// The deepest notch from [`NOTCH_LADDER`] that keeps the stability margin.
    Auto,
    /// This depth (gain at the test frequency, 0 < depth ≤ 1); refused if it destabilizes.
    Fixed(f64),
}

/// How the levitation loop keeps the magnets from acting at the test frequency (key
/// `control.rejection`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// `"notch"`: eq. 4.19 on the control current, its depth chosen by the stability pre-flight
    /// (often no notch at all inside the PID's bandwidth).
    Notch,
    /// `"force-free"`: a synchronous loop on the magnets' estimated force at the test frequency
    /// (see `rejection`), designed per frequency by the stability pre-flight.
    ForceFree,
}

impl Rejection {
    /// The profile spelling.
    pub fn name(self) -> &'static str {
        match self {
            Rejection::Notch => "notch",
            Rejection::ForceFree => "force-free",
        }
    }

    /// The variant a profile spells `name`, or the reason it names none.
    pub fn from_name(name: &str) -> Result<Self, String> {
        match name {
            "notch" => Ok(Rejection::Notch),
            "force-free" => Ok(Rejection::ForceFree),
            other => Err(format!("'{other}' is neither \"notch\" nor \"force-free\"")),
        }
    }
}

/// The rejection used when a rig profile leaves out `control.rejection`: still the notch. The
/// force-free loop makes the magnets exert no force at the test frequency, as the thesis requires
/// (§4.4.3), and carried to each rig's operating point it survives Table 2's gap-sensor offsets;
/// but with the housing free at ω, under the default procedure `alc` (unstaged) the thesis
/// campaign failed 1,712 of its 13,500 runs against the notch's 751 (the 350 N cells at 120 and
/// 205 rad/s reach the bars). The thesis campaign sets it with the staged procedure `alc-strict`
/// (750 failures, all beyond the shaker; README, "Compensated forces and failures"). Since the
/// cancellation holds the housing still at convergence, the magnets' force at ω is zero there
/// with either.
pub const DEFAULT_REJECTION: Rejection = Rejection::Notch;

/// Depths tried by [`NotchDepth::Auto`], deepest last. 1 means no notch.
pub const NOTCH_LADDER: [f64; 9] = [1.0, 0.7, 0.5, 0.3, 0.2, 0.1, 0.05, 0.02, 0.01];

/// A rigid body's inertia and supports.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Mass, in kilograms.
    pub mass_kg: f64,
    /// Inertia about the CG, in kg m²: rows/columns α, β, γ (eq. 4.5).
    pub inertia_kg_m2: [[f64; 3]; 3],
    /// Support stiffness to ground in x, y, z (N/m) and α, β, γ (N m/rad).
    pub support_stiffness: [f64; 6],
    /// Support damping to ground in x, y, z (N s/m) and α, β, γ (N m s/rad).
    pub support_damping: [f64; 6],
}

/// The rig: bodies, geometry, shakers, magnets, control and sensors.
#[derive(Debug, Clone, PartialEq)]
pub struct RigConfig {
    pub name: String,
    /// Where the profile came from (for messages).
    pub source: PathBuf,
    /// Sample and control rate, in hertz.
    pub sample_rate_hz: f64,
    /// Gravity, in m/s² (acting along −z).
    pub gravity_m_s2: f64,
    pub rotor: Body,
    pub housing: Body,
    /// Bearing attachment point on the rotor, from the rotor CG, in metres.
    pub bearing_on_rotor_m: [f64; 3],
    /// Bearing attachment point on the housing, from the housing CG, in metres.
    pub bearing_on_housing_m: [f64; 3],
    /// Gap sensor points A–D on the housing, in metres.
    pub gap_sensors_m: [[f64; 3]; 4],
    /// Actuator pair points A–D on the housing (nominal), in metres.
    pub actuators_m: [[f64; 3]; 4],
    /// Relative displacement targets on the rotor, in metres.
    pub rel_disp_targets_m: [[f64; 3]; 2],
    /// Relative displacement probes on the housing, in metres.
    pub rel_disp_probes_m: [[f64; 3]; 2],
    /// Excitation shaker on the rotor, in metres.
    pub excitation_shaker_m: [f64; 3],
    /// Cancellation shaker on the housing, in metres.
    pub cancellation_shaker_m: [f64; 3],
    /// Accelerometers on the housing (1 to 4), in metres.
    pub accelerometers_m: Vec<[f64; 3]>,
    /// Force rating of each shaker (|static| + dynamic amplitude), in newtons.
    pub shaker_force_limit_n: f64,
    /// Time over which shaker command changes are ramped, in seconds.
    pub shaker_ramp_s: f64,
    /// Static preload the bias currents are designed for, in newtons.
    pub design_preload_n: f64,
    pub magnets: MagnetConfig,
    pub control: ControlConfig,
    pub touchdown: TouchdownConfig,
    /// Accelerometer range (readings are clipped and flagged beyond it), in m/s².
    pub accel_range_m_s2: f64,
    /// The accelerometers' anti-alias filter (also the truth channel's).
    pub accel_filter: AccelFilter,
}

/// The magnet pairs and their amplifiers.
#[derive(Debug, Clone, PartialEq)]
pub struct MagnetConfig {
    /// Whether the magnets exist (false gives a rig held by its flexures only, for tests).
    pub enabled: bool,
    /// Nominal air gap of each actuator, in metres.
    pub nominal_gap_m: f64,
    pub turns: f64,
    pub pole_area_m2: f64,
    pub fringing: f64,
    pub saturation_t: f64,
    pub saturation_sharpness: f64,
    /// Bottom bias current over top bias current.
    pub bias_ratio: f64,
    /// A force table to load instead of generating one from the circuit model.
    pub table_csv: Option<PathBuf>,
    pub table_gap_min_m: f64,
    pub table_gap_max_m: f64,
    pub table_gap_points: usize,
    pub table_current_points: usize,
    /// Amplifier current limit per coil, in amperes (coil currents are clamped to [0, limit]).
    pub current_limit_a: f64,
    /// Amplifier small-signal bandwidth, in rad/s.
    pub amplifier_bandwidth_rad_s: f64,
    /// Amplifier slew limit, in A/s.
    pub amplifier_slew_a_s: f64,
}

/// The levitation controller of each pair.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    pub kp_a_m: f64,
    pub ki_a_m_s: f64,
    pub kd_a_s_m: f64,
    /// Corner of the derivative's first-order filter, in rad/s.
    pub derivative_filter_rad_s: f64,
    /// Notch width ζ of eq. 4.19.
    pub notch_width: f64,
    pub notch_depth: NotchDepth,
    /// Every closed-loop pole must decay at least this fast, in 1/s.
    pub stability_margin_1_s: f64,
    /// Poles within ±50 % of the test frequency must decay at least this fast (or as fast as
    /// without the notch, if that is slower), in 1/s: they ring into every measurement.
    pub notch_pole_margin_1_s: f64,
    /// Time over which the gap reference ramps from touchdown to nominal when levitating, in s.
    pub levitate_ramp_s: f64,
    /// How the test frequency is kept out of the magnets' force.
    pub rejection: Rejection,
}

/// The touchdown bars.
#[derive(Debug, Clone, PartialEq)]
pub struct TouchdownConfig {
    pub enabled: bool,
    /// Air gap (lower or upper) at which the housing touches a bar, in metres.
    pub clearance_m: f64,
    /// Contact stiffness per actuator corner, in N/m.
    pub stiffness_n_m: f64,
    /// Contact damping per actuator corner, in N s/m.
    pub damping_n_s_m: f64,
}

fn body(
    c: &Check,
    prefix: &str,
    mass_kg: f64,
    inertia: [f64; 3],
    products: [f64; 3],
    supports: [[f64; 3]; 4],
    names: [&str; 4],
) -> Result<Body, ProfileError> {
    let [stiff_t, stiff_r, damp_t, damp_r] = supports;
    let key = format!("{prefix}.mass_kg");
    let mass_kg = c.positive(&key, mass_kg)?;
    c.bounded(&key, mass_kg, bounds::MASS_KG, "kg")?;
    let key = format!("{prefix}.inertia_kg_m2");
    let i = c.all_positive(&key, inertia)?;
    c.all_bounded(&key, i, bounds::INERTIA_KG_M2, "kg m²")?;
    let key = format!("{prefix}.inertia_products_kg_m2");
    let p = c.all_bounded(&key, products, bounds::INERTIA_PRODUCT_KG_M2, "kg m²")?;
    let inertia_kg_m2 = [[i[0], p[0], p[1]], [p[0], i[1], p[2]], [p[1], p[2], i[2]]];
    let m = nalgebra::Matrix3::from_fn(|r, k| inertia_kg_m2[r][k]);
    if m.cholesky().is_none() {
        return Err(ProfileError::invalid(
            c.path,
            &format!("{prefix}.inertia_products_kg_m2"),
            "the inertia tensor is not positive definite",
        ));
    }
    let support = |i: usize, v: [f64; 3], range: (f64, f64), unit: &str| {
        let key = format!("{prefix}.{}", names[i]);
        c.all_non_negative(&key, v)?;
        c.all_bounded(&key, v, range, unit)
    };
    let ks = support(0, stiff_t, bounds::STIFFNESS_N_M, "N/m")?;
    let kr = support(1, stiff_r, bounds::ROTATIONAL_STIFFNESS_N_M_RAD, "N m/rad")?;
    let cs = support(2, damp_t, bounds::DAMPING_N_S_M, "N s/m")?;
    let cr = support(3, damp_r, bounds::ROTATIONAL_DAMPING_N_M_S_RAD, "N m s/rad")?;
    Ok(Body {
        mass_kg,
        inertia_kg_m2,
        support_stiffness: [ks[0], ks[1], ks[2], kr[0], kr[1], kr[2]],
        support_damping: [cs[0], cs[1], cs[2], cr[0], cr[1], cr[2]],
    })
}

impl RigConfig {
    /// Loads and validates a rig profile.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let raw: RawRig = read_toml(path)?;
        Self::validate(raw, path)
    }

    /// Parses and validates rig profile text; `path` names it in messages and anchors relative
    /// paths inside it.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ProfileError> {
        let raw: RawRig = parse_toml(text, path)?;
        Self::validate(raw, path)
    }

    fn validate(raw: RawRig, path: &Path) -> Result<Self, ProfileError> {
        let c = Check { path };
        let sample_rate_hz = c.bounded(
            "sample_rate_hz",
            raw.sample_rate_hz,
            (1000.0, 100_000.0),
            "Hz",
        )?;
        let gravity_m_s2 = c.bounded(
            "gravity_m_s2",
            raw.gravity_m_s2,
            bounds::GRAVITY_M_S2,
            "m/s²",
        )?;
        let r = raw.rotor;
        let rotor = body(
            &c,
            "rotor",
            r.mass_kg,
            r.inertia_kg_m2,
            r.inertia_products_kg_m2,
            [
                r.rail_stiffness_n_m,
                r.rail_stiffness_n_m_rad,
                r.rail_damping_n_s_m,
                r.rail_damping_n_m_s_rad,
            ],
            [
                "rail_stiffness_n_m",
                "rail_stiffness_n_m_rad",
                "rail_damping_n_s_m",
                "rail_damping_n_m_s_rad",
            ],
        )?;
        let h = raw.housing;
        let housing = body(
            &c,
            "housing",
            h.mass_kg,
            h.inertia_kg_m2,
            h.inertia_products_kg_m2,
            [
                h.flexure_stiffness_n_m,
                h.flexure_stiffness_n_m_rad,
                h.flexure_damping_n_s_m,
                h.flexure_damping_n_m_s_rad,
            ],
            [
                "flexure_stiffness_n_m",
                "flexure_stiffness_n_m_rad",
                "flexure_damping_n_s_m",
                "flexure_damping_n_m_s_rad",
            ],
        )?;
        let p = raw.points;
        let pt = |key: &str, v: [f64; 3]| {
            c.all_bounded(&format!("points.{key}"), v, bounds::POINT_M, "m")
        };
        let pts4 = |key: &str, v: [[f64; 3]; 4]| -> Result<[[f64; 3]; 4], ProfileError> {
            for (i, x) in v.iter().enumerate() {
                c.all_bounded(&format!("points.{key}[{i}]"), *x, bounds::POINT_M, "m")?;
            }
            Ok(v)
        };
        let pts2 = |key: &str, v: [[f64; 3]; 2]| -> Result<[[f64; 3]; 2], ProfileError> {
            for (i, x) in v.iter().enumerate() {
                c.all_bounded(&format!("points.{key}[{i}]"), *x, bounds::POINT_M, "m")?;
            }
            Ok(v)
        };
        if p.accelerometers_m.is_empty() || p.accelerometers_m.len() > alc_plant::MAX_ACCELEROMETERS
        {
            return Err(ProfileError::invalid(
                path,
                "points.accelerometers_m",
                format!(
                    "'{}' accelerometers given; the rig needs 1 to {}",
                    p.accelerometers_m.len(),
                    alc_plant::MAX_ACCELEROMETERS
                ),
            ));
        }
        for (i, a) in p.accelerometers_m.iter().enumerate() {
            c.all_bounded(
                &format!("points.accelerometers_m[{i}]"),
                *a,
                bounds::POINT_M,
                "m",
            )?;
        }
        let s = raw.shakers;
        let m = raw.magnets;
        let nominal_gap_m =
            c.bounded("magnets.nominal_gap_m", m.nominal_gap_m, bounds::GAP_M, "m")?;
        let table_csv = m.table_csv.map(|t| {
            let t = PathBuf::from(t);
            if t.is_relative() {
                path.parent().unwrap_or(Path::new(".")).join(t)
            } else {
                t
            }
        });
        let magnets = MagnetConfig {
            enabled: m.enabled,
            nominal_gap_m,
            turns: c.bounded("magnets.turns", m.turns, bounds::TURNS, "turns")?,
            pole_area_m2: c.bounded(
                "magnets.pole_area_m2",
                m.pole_area_m2,
                bounds::POLE_AREA_M2,
                "m²",
            )?,
            fringing: c.bounded("magnets.fringing", m.fringing, (0.1, 1.0), "")?,
            saturation_t: c
                .positive("magnets.saturation_t", m.saturation_t)
                .and_then(|v| c.bounded("magnets.saturation_t", v, bounds::SATURATION_T, "T"))?,
            saturation_sharpness: c.bounded(
                "magnets.saturation_sharpness",
                m.saturation_sharpness,
                (1.0, 50.0),
                "",
            )?,
            bias_ratio: c.bounded("magnets.bias_ratio", m.bias_ratio, (0.0, 0.99), "")?,
            table_csv,
            table_gap_min_m: c.bounded(
                "magnets.table_gap_min_m",
                m.table_gap_min_m,
                bounds::GAP_M,
                "m",
            )?,
            table_gap_max_m: c.bounded(
                "magnets.table_gap_max_m",
                m.table_gap_max_m,
                bounds::GAP_M,
                "m",
            )?,
            table_gap_points: m.table_gap_points,
            table_current_points: m.table_current_points,
            current_limit_a: c
                .positive("magnets.current_limit_a", m.current_limit_a)
                .and_then(|v| c.bounded("magnets.current_limit_a", v, bounds::CURRENT_A, "A"))?,
            amplifier_bandwidth_rad_s: c.bounded(
                "magnets.amplifier_bandwidth_rad_s",
                m.amplifier_bandwidth_rad_s,
                bounds::FILTER_RAD_S,
                "rad/s",
            )?,
            amplifier_slew_a_s: c.bounded(
                "magnets.amplifier_slew_a_s",
                m.amplifier_slew_a_s,
                bounds::SLEW_A_S,
                "A/s",
            )?,
        };
        for (key, n) in [
            ("magnets.table_gap_points", magnets.table_gap_points),
            ("magnets.table_current_points", magnets.table_current_points),
        ] {
            if !(2..=4096).contains(&n) {
                return Err(ProfileError::invalid(
                    path,
                    key,
                    format!("'{n}' points; allowed 2 to 4096"),
                ));
            }
        }
        if magnets.table_gap_min_m >= magnets.table_gap_max_m {
            return Err(ProfileError::invalid(
                path,
                "magnets.table_gap_max_m",
                format!(
                    "'{}' must be above magnets.table_gap_min_m '{}'",
                    magnets.table_gap_max_m, magnets.table_gap_min_m
                ),
            ));
        }
        let k = raw.control;
        let notch_depth = match k.notch_depth {
            NotchDepthRaw::Mode(m) if m == "auto" => NotchDepth::Auto,
            NotchDepthRaw::Mode(m) => {
                return Err(ProfileError::invalid(
                    path,
                    "control.notch_depth",
                    format!("'{m}' is neither \"auto\" nor a number in (0, 1]"),
                ));
            }
            NotchDepthRaw::Fixed(d) => {
                c.finite("control.notch_depth", d)?;
                if !(d > 0.0 && d <= 1.0) {
                    return Err(ProfileError::invalid(
                        path,
                        "control.notch_depth",
                        format!("'{d}' must be in (0, 1] (1 = no notch)"),
                    ));
                }
                NotchDepth::Fixed(d)
            }
        };
        let rejection = match k.rejection.as_deref() {
            None => DEFAULT_REJECTION,
            Some(name) => Rejection::from_name(name)
                .map_err(|reason| ProfileError::invalid(path, "control.rejection", reason))?,
        };
        let control = ControlConfig {
            rejection,
            kp_a_m: c
                .positive("control.kp_a_m", k.kp_a_m)
                .and_then(|v| c.bounded("control.kp_a_m", v, bounds::KP_A_M, "A/m"))?,
            ki_a_m_s: c.bounded("control.ki_a_m_s", k.ki_a_m_s, bounds::KI_A_M_S, "A/(m s)")?,
            kd_a_s_m: c.bounded("control.kd_a_s_m", k.kd_a_s_m, bounds::KD_A_S_M, "A s/m")?,
            derivative_filter_rad_s: c.bounded(
                "control.derivative_filter_rad_s",
                k.derivative_filter_rad_s,
                bounds::FILTER_RAD_S,
                "rad/s",
            )?,
            notch_width: c.bounded("control.notch_width", k.notch_width, (0.01, 2.0), "")?,
            notch_depth,
            stability_margin_1_s: c.bounded(
                "control.stability_margin_1_s",
                k.stability_margin_1_s,
                bounds::MARGIN_1_S,
                "1/s",
            )?,
            notch_pole_margin_1_s: c.bounded(
                "control.notch_pole_margin_1_s",
                k.notch_pole_margin_1_s,
                bounds::MARGIN_1_S,
                "1/s",
            )?,
            levitate_ramp_s: c.bounded(
                "control.levitate_ramp_s",
                k.levitate_ramp_s,
                bounds::LEVITATE_RAMP_S,
                "s",
            )?,
        };
        let t = raw.touchdown;
        let touchdown = TouchdownConfig {
            enabled: t.enabled,
            clearance_m: c.bounded("touchdown.clearance_m", t.clearance_m, bounds::GAP_M, "m")?,
            stiffness_n_m: c
                .positive("touchdown.stiffness_n_m", t.stiffness_n_m)
                .and_then(|v| {
                    c.bounded("touchdown.stiffness_n_m", v, bounds::STIFFNESS_N_M, "N/m")
                })?,
            damping_n_s_m: c
                .non_negative("touchdown.damping_n_s_m", t.damping_n_s_m)
                .and_then(|v| {
                    c.bounded("touchdown.damping_n_s_m", v, bounds::DAMPING_N_S_M, "N s/m")
                })?,
        };
        if touchdown.clearance_m >= nominal_gap_m {
            return Err(ProfileError::invalid(
                path,
                "touchdown.clearance_m",
                format!(
                    "'{}' must be below the nominal gap '{}' or the housing could never float",
                    touchdown.clearance_m, nominal_gap_m
                ),
            ));
        }
        let nyquist = std::f64::consts::PI * sample_rate_hz;
        if magnets.amplifier_bandwidth_rad_s > nyquist || control.derivative_filter_rad_s > nyquist
        {
            return Err(ProfileError::invalid(
                path,
                "control.derivative_filter_rad_s",
                format!("filters must stay below the Nyquist frequency '{nyquist:.0} rad/s'"),
            ));
        }
        Ok(RigConfig {
            name: raw.name,
            source: path.to_path_buf(),
            sample_rate_hz,
            gravity_m_s2,
            rotor,
            housing,
            bearing_on_rotor_m: pt("bearing_on_rotor_m", p.bearing_on_rotor_m)?,
            bearing_on_housing_m: pt("bearing_on_housing_m", p.bearing_on_housing_m)?,
            gap_sensors_m: pts4("gap_sensors_m", p.gap_sensors_m)?,
            actuators_m: pts4("actuators_m", p.actuators_m)?,
            rel_disp_targets_m: pts2("rel_disp_targets_m", p.rel_disp_targets_m)?,
            rel_disp_probes_m: pts2("rel_disp_probes_m", p.rel_disp_probes_m)?,
            excitation_shaker_m: pt("excitation_shaker_m", p.excitation_shaker_m)?,
            cancellation_shaker_m: pt("cancellation_shaker_m", p.cancellation_shaker_m)?,
            accelerometers_m: p.accelerometers_m,
            shaker_force_limit_n: c
                .positive("shakers.force_limit_n", s.force_limit_n)
                .and_then(|v| c.bounded("shakers.force_limit_n", v, bounds::FORCE_N, "N"))?,
            shaker_ramp_s: c.bounded("shakers.ramp_s", s.ramp_s, bounds::SHAKER_RAMP_S, "s")?,
            design_preload_n: c.bounded(
                "shakers.design_preload_n",
                s.design_preload_n,
                bounds::FORCE_N,
                "N",
            )?,
            magnets,
            control,
            touchdown,
            accel_range_m_s2: c
                .positive("sensors.accel_range_m_s2", raw.sensors.accel_range_m_s2)
                .and_then(|v| {
                    c.bounded(
                        "sensors.accel_range_m_s2",
                        v,
                        bounds::ACCEL_RANGE_M_S2,
                        "m/s²",
                    )
                })?,
            accel_filter: match raw.sensors.accel_filter.as_deref() {
                None => DEFAULT_ACCEL_FILTER,
                Some("sinc1") => AccelFilter::Sinc1,
                Some("sinc2") => AccelFilter::Sinc2,
                Some(other) => {
                    return Err(ProfileError::invalid(
                        path,
                        "sensors.accel_filter",
                        format!("'{other}' is neither \"sinc1\" nor \"sinc2\""),
                    ));
                }
            },
        })
    }

    /// Sample period, in seconds.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }
}

// ---------------------------------------------------------------------------------------------
// Bearing profile
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBearing {
    name: String,
    #[serde(deserialize_with = "exact2")]
    stiffness_n_m: [[f64; 3]; 3],
    #[serde(deserialize_with = "exact")]
    rotational_stiffness_n_m_rad: [f64; 3],
    #[serde(deserialize_with = "exact2")]
    damping_n_s_m: [[f64; 3]; 3],
    #[serde(deserialize_with = "exact")]
    rotational_damping_n_m_s_rad: [f64; 3],
}

/// The test bearing: 6×6 stiffness and damping between the two attachment points (eq. 4.10,
/// Appendix E.3). Cross-coupled terms may be non-symmetric, as a fluid film's are.
#[derive(Debug, Clone, PartialEq)]
pub struct BearingConfig {
    pub name: String,
    /// Translational stiffness, in N/m (rows: force x, y, z; columns: deflection x, y, z).
    pub stiffness_n_m: [[f64; 3]; 3],
    /// Rotational stiffness about α, β, γ, in N m/rad.
    pub rotational_stiffness_n_m_rad: [f64; 3],
    /// Translational damping, in N s/m.
    pub damping_n_s_m: [[f64; 3]; 3],
    /// Rotational damping, in N m s/rad.
    pub rotational_damping_n_m_s_rad: [f64; 3],
}

impl BearingConfig {
    /// Loads and validates a bearing profile.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let raw: RawBearing = read_toml(path)?;
        Self::validate(raw, path)
    }

    /// Parses and validates bearing profile text.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ProfileError> {
        let raw: RawBearing = parse_toml(text, path)?;
        Self::validate(raw, path)
    }

    fn validate(raw: RawBearing, path: &Path) -> Result<Self, ProfileError> {
        let c = Check { path };
        for (name, m, range, unit) in [
            (
                "stiffness_n_m",
                raw.stiffness_n_m,
                bounds::STIFFNESS_N_M,
                "N/m",
            ),
            (
                "damping_n_s_m",
                raw.damping_n_s_m,
                bounds::DAMPING_N_S_M,
                "N s/m",
            ),
        ] {
            for (i, row) in m.iter().enumerate() {
                c.all_finite(&format!("{name}[{i}]"), *row)?;
                c.non_negative(&format!("{name}[{i}][{i}]"), row[i])?;
                c.all_bounded(&format!("{name}[{i}]"), *row, range, unit)?;
            }
        }
        c.positive("stiffness_n_m[2][2]", raw.stiffness_n_m[2][2])?;
        for (name, v, range, unit) in [
            (
                "rotational_stiffness_n_m_rad",
                raw.rotational_stiffness_n_m_rad,
                bounds::ROTATIONAL_STIFFNESS_N_M_RAD,
                "N m/rad",
            ),
            (
                "rotational_damping_n_m_s_rad",
                raw.rotational_damping_n_m_s_rad,
                bounds::ROTATIONAL_DAMPING_N_M_S_RAD,
                "N m s/rad",
            ),
        ] {
            c.all_bounded(name, v, range, unit)?;
        }
        Ok(BearingConfig {
            name: raw.name,
            stiffness_n_m: raw.stiffness_n_m,
            rotational_stiffness_n_m_rad: c.all_non_negative(
                "rotational_stiffness_n_m_rad",
                raw.rotational_stiffness_n_m_rad,
            )?,
            damping_n_s_m: raw.damping_n_s_m,
            rotational_damping_n_m_s_rad: c.all_non_negative(
                "rotational_damping_n_m_s_rad",
                raw.rotational_damping_n_m_s_rad,
            )?,
        })
    }

    /// z stiffness, in N/m.
    pub fn kzz_n_m(&self) -> f64 {
        self.stiffness_n_m[2][2]
    }

    /// z damping, in N s/m.
    pub fn czz_n_s_m(&self) -> f64 {
        self.damping_n_s_m[2][2]
    }
}

// ---------------------------------------------------------------------------------------------
// Error model profile (thesis Table 2)
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawErrors {
    name: String,
    gap_sensor: RawGapErrors,
    actuator: RawActuatorErrors,
    accelerometer: RawAccelErrors,
    rel_disp: RawRelDispErrors,
    shaker: RawShakerErrors,
    #[serde(default)]
    load_cell: Option<RawLoadCellErrors>,
    #[serde(default)]
    amplifier: Option<RawAmplifierErrors>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGapErrors {
    #[serde(deserialize_with = "exact")]
    gain: [f64; 2],
    #[serde(deserialize_with = "exact")]
    offset_m: [f64; 2],
    #[serde(deserialize_with = "exact")]
    tilt_deg: [f64; 2],
    noise_rms_m: f64,
    #[serde(default)]
    tilt_model: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawActuatorErrors {
    #[serde(deserialize_with = "exact")]
    offset_m: [f64; 2],
    #[serde(default, deserialize_with = "exact_opt")]
    offset_z_m: Option<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoadCellErrors {
    #[serde(default, deserialize_with = "exact_opt")]
    gain: Option<[f64; 2]>,
    #[serde(default, deserialize_with = "exact_opt")]
    phase_lag_deg: Option<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAmplifierErrors {
    #[serde(deserialize_with = "exact")]
    bandwidth: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAccelErrors {
    #[serde(deserialize_with = "exact")]
    gain: [f64; 2],
    #[serde(deserialize_with = "exact")]
    phase_lag_deg: [f64; 2],
    noise_rms_m_s2: f64,
    #[serde(deserialize_with = "exact")]
    crosstalk: [f64; 2],
    #[serde(deserialize_with = "exact")]
    tilt_deg: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRelDispErrors {
    #[serde(deserialize_with = "exact")]
    gain: [f64; 2],
    noise_rms_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShakerErrors {
    #[serde(deserialize_with = "exact")]
    force_gain: [f64; 2],
}

/// How a gap sensor's tilt acts on its reading (`gap_sensor.tilt_model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GapTiltModel {
    /// The flange's normal gap read along the tilted axis, `gap / cos(tilt)`: a gain error
    /// (thesis Table 2 as this project first read it; the default).
    #[default]
    Gain,
    /// The tilted axis meets the housing's flange plane, which rotates with the housing: the
    /// reading is the distance along the axis to that plane, so housing rotations α, β couple
    /// in beside the gain (`sensors::gap_sensor`).
    Geometric,
}

/// The ranges each error source is drawn from, uniformly (thesis Table 2, and the sources this
/// project adds: load cells, amplifier bandwidth, actuator z offsets, the geometric tilt).
/// Gains are factors (1 = ideal); the realization stores them as deviations. Every added
/// source is optional in the profile and ideal when absent.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorModel {
    pub name: String,
    pub gap_gain: Range,
    pub gap_offset_m: Range,
    pub gap_tilt_deg: Range,
    pub gap_noise_rms_m: f64,
    pub actuator_offset_m: Range,
    pub accel_gain: Range,
    pub accel_phase_lag_deg: Range,
    pub accel_noise_rms_m_s2: f64,
    pub accel_crosstalk: Range,
    pub accel_tilt_deg: Range,
    pub rel_disp_gain: Range,
    pub rel_disp_noise_rms_m: f64,
    pub shaker_force_gain: Range,
    /// `gap_sensor.tilt_model`.
    pub gap_tilt_model: GapTiltModel,
    /// `actuator.offset_z_m`: each pair's pole faces above nominal, in metres.
    pub actuator_offset_z_m: Range,
    /// `load_cell.gain`: reported over applied shaker force, per shaker.
    pub load_cell_gain: Range,
    /// `load_cell.phase_lag_deg`: the reported force's lag at the test frequency, per shaker.
    pub load_cell_phase_lag_deg: Range,
    /// `amplifier.bandwidth`: the amplifiers' bandwidth over the rig profile's, common to all.
    pub amplifier_bandwidth: Range,
}

impl ErrorModel {
    /// Loads and validates an error model profile.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let raw: RawErrors = read_toml(path)?;
        Self::validate(raw, path)
    }

    /// Parses and validates error model text.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ProfileError> {
        let raw: RawErrors = parse_toml(text, path)?;
        Self::validate(raw, path)
    }

    fn validate(raw: RawErrors, path: &Path) -> Result<Self, ProfileError> {
        let c = Check { path };
        let gain = |key: &str, v: [f64; 2]| -> Result<Range, ProfileError> {
            let r = c.range(key, v)?;
            if r.low <= 0.0 {
                return Err(ProfileError::invalid(
                    path,
                    key,
                    format!("gain '{}' must be positive", r.low),
                ));
            }
            Ok(r)
        };
        let phase = c.range(
            "accelerometer.phase_lag_deg",
            raw.accelerometer.phase_lag_deg,
        )?;
        if phase.low < 0.0 || phase.high >= 90.0 {
            return Err(ProfileError::invalid(
                path,
                "accelerometer.phase_lag_deg",
                "a phase lag must be in [0, 90) degrees",
            ));
        }
        let ideal = |v: f64| Range { low: v, high: v };
        let gap_tilt_model = match raw.gap_sensor.tilt_model.as_deref() {
            None | Some("gain") => GapTiltModel::Gain,
            Some("geometric") => GapTiltModel::Geometric,
            Some(other) => {
                return Err(ProfileError::invalid(
                    path,
                    "gap_sensor.tilt_model",
                    format!("'{other}' is not a tilt model (gain or geometric)"),
                ));
            }
        };
        let actuator_offset_z_m = match raw.actuator.offset_z_m {
            Some(v) => c.range("actuator.offset_z_m", v)?,
            None => ideal(0.0),
        };
        let (load_cell_gain, load_cell_phase_lag_deg) = match &raw.load_cell {
            Some(l) => (
                match l.gain {
                    Some(v) => gain("load_cell.gain", v)?,
                    None => ideal(1.0),
                },
                match l.phase_lag_deg {
                    Some(v) => {
                        let r = c.range("load_cell.phase_lag_deg", v)?;
                        if r.low <= -90.0 || r.high >= 90.0 {
                            return Err(ProfileError::invalid(
                                path,
                                "load_cell.phase_lag_deg",
                                "a load cell's phase lag must be in (-90, 90) degrees",
                            ));
                        }
                        r
                    }
                    None => ideal(0.0),
                },
            ),
            None => (ideal(1.0), ideal(0.0)),
        };
        let amplifier_bandwidth = match &raw.amplifier {
            Some(a) => gain("amplifier.bandwidth", a.bandwidth)?,
            None => ideal(1.0),
        };
        Ok(ErrorModel {
            name: raw.name,
            gap_gain: gain("gap_sensor.gain", raw.gap_sensor.gain)?,
            gap_offset_m: c.range("gap_sensor.offset_m", raw.gap_sensor.offset_m)?,
            gap_tilt_deg: c.range("gap_sensor.tilt_deg", raw.gap_sensor.tilt_deg)?,
            gap_noise_rms_m: c
                .non_negative("gap_sensor.noise_rms_m", raw.gap_sensor.noise_rms_m)?,
            actuator_offset_m: c.range("actuator.offset_m", raw.actuator.offset_m)?,
            accel_gain: gain("accelerometer.gain", raw.accelerometer.gain)?,
            accel_phase_lag_deg: phase,
            accel_noise_rms_m_s2: c.non_negative(
                "accelerometer.noise_rms_m_s2",
                raw.accelerometer.noise_rms_m_s2,
            )?,
            accel_crosstalk: c.range("accelerometer.crosstalk", raw.accelerometer.crosstalk)?,
            accel_tilt_deg: c.range("accelerometer.tilt_deg", raw.accelerometer.tilt_deg)?,
            rel_disp_gain: gain("rel_disp.gain", raw.rel_disp.gain)?,
            rel_disp_noise_rms_m: c
                .non_negative("rel_disp.noise_rms_m", raw.rel_disp.noise_rms_m)?,
            shaker_force_gain: gain("shaker.force_gain", raw.shaker.force_gain)?,
            gap_tilt_model,
            actuator_offset_z_m,
            load_cell_gain,
            load_cell_phase_lag_deg,
            amplifier_bandwidth,
        })
    }
}

/// The directory of the shipped profiles: `$ALC_PROFILES`, else `./profiles`, else a `profiles`
/// folder beside an ancestor of the running executable (a cargo build tree), else the source
/// tree this crate was built from.
pub fn profiles_dir() -> PathBuf {
    let has = |d: &Path| d.join("rig").join("alctr-2017.toml").is_file();
    if let Some(d) = std::env::var_os("ALC_PROFILES").map(PathBuf::from) {
        return d;
    }
    let cwd = PathBuf::from("profiles");
    if has(&cwd) {
        return cwd;
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1) {
            let d = dir.join("profiles");
            if has(&d) {
                return d;
            }
        }
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles")
}

/// A profile given by name (`soft`, looked up in `profiles/<kind>/soft.toml`) or by path.
pub fn resolve(kind: &str, name_or_path: &str) -> PathBuf {
    let p = PathBuf::from(name_or_path);
    if p.extension().is_some() || p.components().count() > 1 {
        p
    } else {
        profiles_dir()
            .join(kind)
            .join(format!("{name_or_path}.toml"))
    }
}
