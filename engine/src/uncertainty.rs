//! 95 % uncertainty of an identification (issue 12 item 7): how far the identified force
//! amplitude and phase, the stiffness and the damping may lie from the truth because of what the
//! measurement itself shows of its noise, by first-order (linearized) propagation of the phasor
//! covariances.
//!
//! The model, and what it assumes:
//! - **Phasor fits.** Each channel's phasor comes from `measure`'s least-squares fit over a
//!   window of whole periods, where `cos ωt`, `sin ωt` and 1 are orthogonal: white noise of
//!   standard deviation σ on the samples gives the real and imaginary parts independent errors of
//!   standard deviation `σ·√(2/N)` each (a circular Gaussian). σ is estimated from the samples
//!   themselves (second differences, `SyncFit::sensor_noise_floor`, the floor the adaptive stop
//!   rule uses), so the noise is assumed white over the window; with N ≥ ~300 samples per window
//!   the normal quantile 1.96 stands for Student's t.
//! - **Independence.** The channels' noises are independent of each other (separate sensors).
//! - **The identified force** is the cancellation force applied, `F̂ = −C` (see `run::record`),
//!   known exactly from the command. The bearing's force differs from it by what the housing's
//!   residual motion takes up: its inertia *and* its suspension (the levitation's magnetic
//!   forces and the bearing's own coupling), `a / T` with T the cancellation's influence on the
//!   acceleration. At low frequency the suspension dominates: at 205 rad/s `1/|T|` is several
//!   times `m_h`, and a residual converted with `m_h` alone left the interval up to 9 times too
//!   narrow (quick campaign: 3 of 18 amplitudes and 2 of 18 phases covered at 205 rad/s). So the residual is converted with the apparent
//!   mass `max(m_h, 1/|T̂|)` ([`residual_mass_kg`], T̂ from the run's own identification stages);
//!   its measured size is a deviation of unknown direction (added in full, conservative), and
//!   the noise of `â` (and of the cancellation channel, zero when it reports the command) is
//!   noise.
//! - **The coefficients** `k + jωc = F/X`, with X the relative displacement phasor and its own
//!   fit noise. To first order `δZ = Z (δF/F − δX/X)`; with circular errors both `δk` and
//!   `ω δc` have the standard deviation `|Z|·s`, `s² = (σ_F/|F|)² + (σ_X/|X|)²`. So the damping,
//!   a small imaginary part beside a large real one at low frequency, is the least certain.
//! - **Calibration bias is not noise.** Static gain, phase, crosstalk and tilt errors of the
//!   sensors (Table 2) move the result by a fixed amount that no window reveals. One of them
//!   reaches the result directly through the formula: the relative displacement sensor's gain
//!   (±0.2 %, the CPL190's linearity) scales X and so k and c by as much (without it, k was
//!   covered in 7 of 16 runs at 650 rad/s); [`CalibrationBounds`] adds it (and a force channel
//!   gain tolerance, 0 by default) in full. The accelerometer's static errors hardly reach the
//!   result: the cancellation drives its reading to zero, where its gain and phase do not
//!   matter, and runs with its crosstalk and tilt set to zero had errors of the same size,
//!   while runs without sensor noise had none; so no bias term is added for them.
//!
//! Half-widths are relative (percent of the identified value) for amplitude, stiffness and
//! damping, and absolute for the phase (degrees). A quantity that was not measured, or whose
//! value is zero so that a relative width has no meaning, is `None`.

use crate::adaptive::{Stage, StageKind};
use crate::measure::Phasor;
use crate::record::Uncertainty;
use crate::sequence::Measurement;

/// The two-sided 95 % quantile of the standard normal distribution.
pub const Z95: f64 = 1.959_963_984_540_054;

/// A measured phasor with its noise and two deviations that are not noise, added in full.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoisyPhasor {
    /// The estimate.
    pub value: Phasor,
    /// Standard deviation of each of its real and imaginary parts (independent, equal).
    pub sigma: f64,
    /// Size of a deviation of unknown direction (in the phasor's unit).
    pub bias: f64,
    /// Bound on a gain error (a fraction): it scales the amplitude and leaves the phase.
    pub gain_bias: f64,
}

impl NoisyPhasor {
    /// The relative noise `σ/|X|` and relative bias `b/|X|`, or `None` for a zero or
    /// non-finite phasor.
    fn relative(&self) -> Option<(f64, f64)> {
        let size = self.value.norm();
        let finite = self.sigma.is_finite() && self.bias.is_finite() && self.gain_bias.is_finite();
        (size > 0.0 && size.is_finite() && finite).then(|| (self.sigma / size, self.bias / size))
    }

    /// 95 % half-widths of the amplitude (as a fraction of it) and of the phase (in radians).
    pub fn polar_half_widths(&self) -> Option<(f64, f64)> {
        let (noise, bias) = self.relative()?;
        let deviation = Z95 * noise + bias;
        // A deviation as large as the phasor leaves the phase undetermined.
        let phase = if deviation < 1.0 {
            deviation.asin()
        } else {
            std::f64::consts::PI
        };
        Some((deviation + self.gain_bias, phase))
    }
}

/// 95 % half-widths of `k` and `c` from `F/X = k + jωc`, as fractions of `|k|` and `|c|`.
///
/// Noise and deviations of unknown direction move `Z = F/X` by up to `|Z|·(1.96 s + b)` in any
/// direction, which is all of it for `k` and for `ωc`; gain errors scale Z, so they move `k`
/// and `c` by the same fraction.
pub fn coefficient_half_widths(force: &NoisyPhasor, disp: &NoisyPhasor) -> Option<(f64, f64)> {
    let (f_noise, f_bias) = force.relative()?;
    let (x_noise, x_bias) = disp.relative()?;
    let z = force.value / disp.value;
    let noise = f_noise.hypot(x_noise);
    let any_direction = z.norm() * (Z95 * noise + f_bias + x_bias);
    let gain = force.gain_bias + disp.gain_bias;
    let relative = |part: f64| (part != 0.0).then(|| any_direction / part.abs() + gain);
    Some((relative(z.re)?, relative(z.im)?))
}

/// Known calibration tolerances of the rig, added as worst-case gain errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationBounds {
    /// Bound on the cancellation force channel's gain error, in percent.
    pub force_gain_pct: f64,
    /// Bound on the relative displacement sensor's gain error, in percent.
    pub displacement_gain_pct: f64,
}

impl Default for CalibrationBounds {
    /// The relative displacement sensor's linearity (Lion Precision CPL190, 0.2 % of full
    /// scale, thesis Appendix G and Table 2 of the error model): it scales X and so k and c by
    /// up to 0.2 %, and it is the one calibration error that reaches the result directly
    /// through the coefficient formula. The force channel reports the command (the thesis
    /// leaves shaker calibration as future work): 0.
    fn default() -> Self {
        Self {
            force_gain_pct: 0.0,
            displacement_gain_pct: 0.2,
        }
    }
}

/// The mass that turns the residual acceleration into the force it stands for, in kg: the
/// housing's apparent mass at the test frequency `1/|T̂|`, from the last attempt's stages
/// (`|Δu| / |Δx|` against its first measurement, root sum of squares over the stages), and
/// never less than the housing's mass `housing_mass_kg`.
pub fn residual_mass_kg(housing_mass_kg: f64, history: &[Stage]) -> f64 {
    let apparent = history.iter().map(|s| s.attempt).max().and_then(|last| {
        let mut stages = history.iter().filter(|s| s.attempt == last);
        let base = stages.next().filter(|s| s.kind == StageKind::Identify)?;
        let (du2, dx2) = stages.fold((0.0, 0.0), |(du2, dx2), s| {
            (
                du2 + (&s.u - &base.u).norm_squared(),
                dx2 + (&s.x - &base.x).norm_squared(),
            )
        });
        (du2 > 0.0 && dx2 > 0.0).then(|| (du2 / dx2).sqrt())
    });
    apparent.map_or(housing_mass_kg, |m| m.max(housing_mass_kg))
}

/// The uncertainty of the identification a measurement gives: force `F̂ = −C`, displacement X.
///
/// `residual_mass_kg` turns the residual acceleration into the force it stands for (see
/// [`residual_mass_kg`]).
pub fn of_measurement(
    m: &Measurement,
    residual_mass_kg: f64,
    calibration: &CalibrationBounds,
) -> Uncertainty {
    let residual_m_s2 = m.accel.iter().map(|a| a.norm_sqr()).sum::<f64>().sqrt();
    // `accel_noise_m_s2` is the root sum of squares over every real and imaginary part; the
    // residual force's direction is one of them, so per part it is the mean square.
    let parts = (2 * m.accel.len()).max(1) as f64;
    let accel_sigma_m_s2 = m.accel_noise_m_s2 / parts.sqrt();
    let force = NoisyPhasor {
        value: -m.cancellation,
        sigma: m
            .cancellation_noise_n
            .hypot(residual_mass_kg * accel_sigma_m_s2),
        bias: residual_mass_kg * residual_m_s2,
        gain_bias: calibration.force_gain_pct / 100.0,
    };
    let disp = NoisyPhasor {
        value: m.rel_disp,
        sigma: m.rel_disp_noise_m,
        bias: 0.0,
        gain_bias: calibration.displacement_gain_pct / 100.0,
    };
    let polar = force.polar_half_widths();
    let coefficients = coefficient_half_widths(&force, &disp);
    Uncertainty {
        amplitude_pct: polar.map(|(a, _)| 100.0 * a),
        phase_deg: polar.map(|(_, p)| p.to_degrees()),
        stiffness_pct: coefficients.map(|(k, _)| 100.0 * k),
        damping_pct: coefficients.map(|(_, c)| 100.0 * c),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::measure::SyncBank;
    use rand::RngExt;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::Normal;

    const FS_HZ: f64 = 10_000.0;
    const OMEGA_RAD_S: f64 = 650.0;

    /// Whether `got` lies within `half_width_frac` (relative) of `truth`.
    fn inside(got: f64, truth: f64, half_width_frac: f64) -> bool {
        (got - truth).abs() <= half_width_frac * got.abs()
    }

    /// The analytical interval, with σ estimated from each trial's own samples, covers the truth
    /// in 95 % of independent trials of a sinusoid in Gaussian noise of known σ: an independent
    /// check of the propagation through the fit, the polar form and `F/X`.
    #[test]
    fn monte_carlo_coverage_of_the_fit_interval_is_95_percent() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x95_c0_7e_12);
        let samples = 1000_u64; // about ten periods at 650 rad/s
        // A force of 10 N at 40° over 0.02 N noise, a displacement of 2e-6 m over 4e-8 m: the
        // relative errors (~1e-4 and ~1e-3) are small enough for the linearization.
        let force_true = Phasor::from_polar(10.0, 40_f64.to_radians());
        let k_n_m = 3.0e6;
        let c_n_s_m = 2000.0;
        let z_true = Phasor::new(k_n_m, OMEGA_RAD_S * c_n_s_m);
        let disp_true = force_true / z_true;
        let (force_noise, disp_noise) = (
            Normal::new(0.0, 0.5).unwrap(),
            Normal::new(0.0, 2e-7).unwrap(),
        );
        let trials = 2000;
        let mut covered = [0_u32; 4];
        for trial in 0..trials {
            let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 2).unwrap();
            let first = 1_000_000 + trial * samples;
            for n in first..first + samples {
                let angle = bank.angle_rad(n);
                let signal = |p: Phasor| p.norm() * (angle + p.arg()).cos();
                let values = [
                    signal(force_true) + 3.0 + rng.sample(force_noise),
                    signal(disp_true) - 1e-4 + rng.sample(disp_noise),
                ];
                bank.feed_sample(n, &values).unwrap();
            }
            let fits = bank.fit_all().unwrap();
            let noisy = |k: usize| NoisyPhasor {
                value: fits[k].phasor,
                sigma: fits[k].sensor_noise_floor,
                bias: 0.0,
                gain_bias: 0.0,
            };
            let (force, disp) = (noisy(0), noisy(1));
            let (amplitude, phase_rad) = force.polar_half_widths().unwrap();
            let (k, c) = coefficient_half_widths(&force, &disp).unwrap();
            let z = force.value / disp.value;
            let phase_err = (force.value / force_true).arg().abs();
            let checks = [
                inside(force.value.norm(), force_true.norm(), amplitude),
                phase_err <= phase_rad,
                inside(z.re, k_n_m, k),
                inside(z.im / OMEGA_RAD_S, c_n_s_m, c),
            ];
            for (count, ok) in covered.iter_mut().zip(checks) {
                *count += u32::from(ok);
            }
        }
        for (name, count) in ["amplitude", "phase", "stiffness", "damping"]
            .iter()
            .zip(covered)
        {
            let coverage = f64::from(count) / trials as f64;
            assert!(
                (0.93..=0.97).contains(&coverage),
                "{name}: coverage {coverage}"
            );
        }
    }

    #[test]
    fn the_residual_mass_is_the_apparent_mass_of_the_last_attempt_and_at_least_the_housing() {
        let stage = |attempt: u32, step: u32, kind: StageKind, u: f64, x: f64| Stage {
            kind,
            attempt,
            step,
            u: nalgebra::DVector::from_vec(vec![u, 0.0]),
            x: nalgebra::DVector::from_vec(vec![x, 0.0]),
        };
        // Attempt 1 sees 10 kg, attempt 2 (the one that counts) 100 kg: 1 N moves 0.01 m/s².
        let history = vec![
            stage(1, 0, StageKind::Identify, 0.0, 5.0),
            stage(1, 1, StageKind::Identify, 10.0, 6.0),
            stage(2, 0, StageKind::Identify, 0.0, 5.0),
            stage(2, 1, StageKind::Identify, 100.0, 4.0),
            stage(2, 1, StageKind::Adapt, 500.0, 0.0),
        ];
        assert!((residual_mass_kg(20.0, &history) - 100.0).abs() < 1e-9);
        assert_eq!(residual_mass_kg(200.0, &history), 200.0);
        assert_eq!(residual_mass_kg(20.0, &history[..1]), 20.0);
        assert_eq!(residual_mass_kg(20.0, &[]), 20.0);
    }

    #[test]
    fn a_known_deviation_widens_the_interval_in_full_and_zero_values_have_none() {
        let force = NoisyPhasor {
            value: Phasor::new(0.0, 100.0),
            sigma: 0.0,
            bias: 1.0,
            gain_bias: 0.0,
        };
        let (amplitude, phase) = force.polar_half_widths().unwrap();
        assert!((amplitude - 0.01).abs() < 1e-15);
        assert!((phase - 0.01_f64.asin()).abs() < 1e-15);
        // A gain error widens the amplitude and the coefficients by its fraction, not the phase.
        let gain = NoisyPhasor {
            bias: 0.0,
            gain_bias: 0.002,
            ..force
        };
        assert_eq!(gain.polar_half_widths(), Some((0.002, 0.0)));
        let disp = NoisyPhasor {
            value: Phasor::new(1e-6, -1e-8),
            ..gain
        };
        let (k, c) = coefficient_half_widths(&gain, &disp).unwrap();
        assert!(
            (k - 0.004).abs() < 1e-15 && (c - 0.004).abs() < 1e-15,
            "{k} {c}"
        );
        let zero = NoisyPhasor {
            value: Phasor::new(0.0, 0.0),
            ..force
        };
        assert_eq!(zero.polar_half_widths(), None);
        let nan = NoisyPhasor {
            value: Phasor::new(f64::NAN, 0.0),
            ..force
        };
        assert_eq!(coefficient_half_widths(&nan, &force), None);
        // A displacement in phase with the force: no damping to be relative to.
        let disp = NoisyPhasor {
            value: Phasor::new(0.0, 1e-6),
            sigma: 1e-9,
            bias: 0.0,
            gain_bias: 0.0,
        };
        assert_eq!(coefficient_half_widths(&force, &disp), None);
    }
}
