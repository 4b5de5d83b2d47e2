//! The result of one identification run, as `alc run --json` prints it and campaigns store it.
//!
//! The field names and meanings are fixed by issue 3 (extra fields are allowed). Phases are of
//! `cos(ω t)` with `t = 0` at the plant's sample 0, in degrees; the identified force is the force
//! the bearing exerts on the housing, +z up.

use serde::{Deserialize, Serialize};

/// What one run asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Bearing name for reports (the model carries the bearing itself).
    pub bearing: String,
    /// Test frequency, in rad/s.
    pub freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    pub excitation_n: f64,
    /// Excitation phase, in degrees.
    pub excitation_phase_deg: f64,
    /// Static preload, in newtons.
    pub static_n: f64,
    /// Seed of the error realization drawn from the model's error model; `None` = ideal sensors.
    pub error_seed: Option<u64>,
}

/// Result class of a run (thesis §5.2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResultClass {
    Strong,
    Weak,
    Failure,
}

impl ResultClass {
    pub fn as_str(self) -> &'static str {
        match self {
            ResultClass::Strong => "strong",
            ResultClass::Weak => "weak",
            ResultClass::Failure => "failure",
        }
    }
}

/// The excitation applied.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Excitation {
    pub amplitude_n: f64,
    pub phase_deg: f64,
    pub static_n: f64,
}

/// A force phasor in polar form.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolarForce {
    pub amplitude_n: f64,
    pub phase_deg: f64,
}

/// A displacement phasor in polar form.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolarDisplacement {
    pub amplitude_m: f64,
    pub phase_deg: f64,
}

/// Identified minus true force: the amplitude error signed, the phase error in (−180, 180].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForceError {
    pub amplitude_pct: f64,
    pub phase_deg: f64,
}

/// Bearing coefficients from `F/X = k + jωc`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Coefficients {
    pub stiffness_n_m: f64,
    pub damping_n_s_m: f64,
}

/// 95 % half-widths of the identification's uncertainty (see `uncertainty`): amplitude,
/// stiffness and damping in percent of the identified value, the phase in degrees. They cover
/// the measured noise and residual, not calibration bias; `None` (JSON `null`) where nothing
/// was measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Uncertainty {
    pub amplitude_pct: Option<f64>,
    pub phase_deg: Option<f64>,
    pub stiffness_pct: Option<f64>,
    pub damping_pct: Option<f64>,
}

/// Which stage a measurement belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageName {
    Uncontrolled,
    Identify,
    Adapt,
}

/// One measured stage: the cancellation phasor applied (re, im, in newtons) and the
/// accelerometer phasor measured (re, im, in m/s²), both at the stage's excitation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: StageName,
    pub u: [f64; 2],
    pub x: [f64; 2],
    /// The excitation the stage ran at, as a fraction of the run's: below 1 only for the
    /// uncontrolled and identification stages of a staged procedure (issue 16 item 5), which
    /// measured there and not at the full excitation. Absent in JSON when 1.
    #[serde(
        default = "full_excitation",
        skip_serializing_if = "is_full_excitation"
    )]
    pub excitation_fraction: f64,
}

/// The full excitation, a fraction of 1.
fn full_excitation() -> f64 {
    1.0
}

fn is_full_excitation(f: &f64) -> bool {
    *f == 1.0
}

/// The result of one run. A quantity the run did not measure (a refused test point, a failure
/// before the first measurement) is `None`, which JSON prints as `null`: never NaN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub bearing: String,
    pub freq_rad_s: f64,
    pub excitation: Excitation,
    pub result: ResultClass,
    pub reason: Option<String>,
    /// Identification attempts used (1 or 2; 0 when the run stopped before identifying).
    pub attempts: u32,
    /// Adaptive iterations done.
    pub iterations: u32,
    pub identified_force: Option<PolarForce>,
    pub true_force: Option<PolarForce>,
    pub error: Option<ForceError>,
    /// Amplitude of the accelerometer phasor at the end, in m/s².
    pub residual_accel_m_s2: Option<f64>,
    /// The force the residual acceleration stands for, `m_h |a_res|`, over the identified force.
    pub residual_force_fraction: Option<f64>,
    pub relative_displacement: Option<PolarDisplacement>,
    pub coefficients: Option<Coefficients>,
    /// 95 % half-widths of the identified values (absent in records written before issue 12).
    #[serde(default)]
    pub uncertainty: Uncertainty,
    /// Simulated (plant) time the run took, in seconds.
    pub simulated_s: f64,
    /// Wall-clock time the run took, in seconds.
    pub wall_s: f64,
    /// Seed of the error realization, if any.
    pub error_seed: Option<u64>,
    /// Blocks that followed blocks lost in transport (counted, never interpolated).
    #[serde(default)]
    pub blocks_after_gaps: u64,
    /// The plant ended the run (lost, stale, restarted, or it refused a command): for a
    /// script, a fault of the plant rather than of the rig or the test point.
    #[serde(default)]
    pub plant_fault: bool,
    pub stages: Vec<StageRecord>,
}

/// Wraps a phase difference into (−180, 180] degrees.
pub fn wrap_deg(d: f64) -> f64 {
    let mut x = d % 360.0;
    if x <= -180.0 {
        x += 360.0;
    } else if x > 180.0 {
        x -= 360.0;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_wraps_into_the_half_open_interval() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert!((wrap_deg(359.0) + 1.0).abs() < 1e-12);
        assert!((wrap_deg(-721.0) + 1.0).abs() < 1e-12);
    }
}
