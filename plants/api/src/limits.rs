//! The plant's limits, and the one check of a test point and of a command against them.
//!
//! A plant states its limits in [`PlantInfo`](crate::PlantInfo); the CLI, the console's form,
//! the test sequence and the plant itself all check with [`PlantLimits::check_test_point`] (or
//! [`PlantLimits::check_command`], which applies the same rules to one command), so a test
//! point is refused once, before anything moves, with the same message everywhere.

/// Limits a plant enforces, which the engine and console respect.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct PlantLimits {
    /// Force rating of each shaker (peak dynamic plus static), in newtons.
    pub shaker_force_n: f64,
    /// Maximum coil current, in amperes.
    pub coil_current_a: f64,
    /// Nominal air gap, in metres.
    pub nominal_gap_m: f64,
    /// Lower air gap at which the housing touches down, in metres.
    pub touchdown_gap_m: f64,
    /// Accelerometer range, in m/s².
    pub accel_range_m_s2: f64,
    /// Housing mass, in kilograms (sizes test forces and reports the residual force).
    pub housing_mass_kg: f64,
    /// Lowest test frequency, in rad/s.
    pub freq_min_rad_s: f64,
    /// Highest test frequency, in rad/s (below the Nyquist frequency π·fs of the sample rate).
    pub freq_max_rad_s: f64,
    /// Lowest static preload, in newtons (pushing the rotor down).
    pub static_min_n: f64,
    /// Highest static preload, in newtons.
    pub static_max_n: f64,
    /// The static preload the rig is designed for (its magnet bias carries it), in newtons: the
    /// preload of a test that names none.
    pub design_preload_n: f64,
}

/// A quantity refused by a plant's limits.
///
/// Messages name the quantity, the value (as given: exactly, so a value just past a bound does not
/// read as the bound) and the allowed range (rounded to six significant digits), with units.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitError {
    /// A value is NaN or infinite.
    #[error("{quantity} '{}' is not a finite number", with_unit(*.value, .unit))]
    NotFinite {
        quantity: &'static str,
        value: f64,
        unit: &'static str,
    },
    /// The test frequency is outside the plant's range.
    #[error(
        "test frequency '{}' is outside the plant's range {} to {} rad/s",
        with_unit(*.freq_rad_s, "rad/s"),
        rounded(*.min_rad_s),
        rounded(*.max_rad_s)
    )]
    Frequency {
        freq_rad_s: f64,
        min_rad_s: f64,
        max_rad_s: f64,
    },
    /// The static preload is outside the plant's range.
    #[error(
        "static preload '{}' is outside the plant's range {} to {} N",
        with_unit(*.static_n, "N"),
        rounded(*.min_n),
        rounded(*.max_n)
    )]
    Static {
        static_n: f64,
        min_n: f64,
        max_n: f64,
    },
    /// A shaker amplitude is negative.
    #[error("{quantity} '{}' is negative", with_unit(*.amplitude_n, "N"))]
    NegativeAmplitude {
        quantity: &'static str,
        amplitude_n: f64,
    },
    /// The excitation's amplitude and static preload together exceed the shaker's rating.
    #[error(
        "excitation '{}' + static '{}' exceeds the shaker limit '{}'",
        with_unit(*.excitation_n, "N"),
        with_unit(*.static_n, "N"),
        with_unit(*.limit_n, "N")
    )]
    ExcitationAboveShakerLimit {
        excitation_n: f64,
        static_n: f64,
        limit_n: f64,
    },
    /// The cancellation amplitude exceeds the shaker's rating.
    #[error(
        "cancellation '{}' exceeds the shaker limit '{}'",
        with_unit(*.cancellation_n, "N"),
        with_unit(*.limit_n, "N")
    )]
    CancellationAboveShakerLimit { cancellation_n: f64, limit_n: f64 },
}

/// `value` rounded to six significant digits, without trailing zeros (`15708`, `0.5`, `1.2e-7`).
fn rounded(value: f64) -> String {
    if !value.is_finite() || value == 0.0 {
        return format!("{value}");
    }
    let magnitude = value.abs().log10().floor();
    if !(-3.0..6.0).contains(&magnitude) {
        let s = format!("{value:.5e}");
        // `1.500e-7` → `1.5e-7`.
        return match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        };
    }
    let decimals = (5.0 - magnitude).max(0.0) as usize;
    let s = format!("{value:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// `value` as given (Rust's shortest exact form), with its unit.
/// `value` exactly (its shortest round-trip form) with its unit: plain where that is short,
/// in exponent form for the very small and the very large (`5e-324 rad/s`, not 324 digits).
fn with_unit(value: f64, unit: &str) -> String {
    let magnitude = value.abs();
    if value == 0.0 || !value.is_finite() || (1e-4..1e15).contains(&magnitude) {
        format!("{value} {unit}")
    } else {
        format!("{value:e} {unit}")
    }
}

fn finite(quantity: &'static str, value: f64, unit: &'static str) -> Result<(), LimitError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(LimitError::NotFinite {
            quantity,
            value,
            unit,
        })
    }
}

impl PlantLimits {
    /// Checks a test point: its frequency (rad/s), excitation amplitude and static preload (N).
    ///
    /// Refused: a value that is not finite; a frequency outside
    /// `[freq_min_rad_s, freq_max_rad_s]`; a static preload outside `[static_min_n,
    /// static_max_n]` (a negative one, for every plant that starts its range at 0); a negative
    /// excitation; an excitation that with the static preload exceeds the shaker's rating.
    pub fn check_test_point(
        &self,
        freq_rad_s: f64,
        excitation_n: f64,
        static_n: f64,
    ) -> Result<(), LimitError> {
        self.check_frequency(freq_rad_s)?;
        self.check_excitation(excitation_n, static_n)
    }

    /// Checks a test frequency, in rad/s.
    pub fn check_frequency(&self, freq_rad_s: f64) -> Result<(), LimitError> {
        finite("test frequency", freq_rad_s, "rad/s")?;
        if !(self.freq_min_rad_s..=self.freq_max_rad_s).contains(&freq_rad_s) {
            return Err(LimitError::Frequency {
                freq_rad_s,
                min_rad_s: self.freq_min_rad_s,
                max_rad_s: self.freq_max_rad_s,
            });
        }
        Ok(())
    }

    /// Checks an excitation amplitude and a static preload, in newtons.
    pub fn check_excitation(&self, excitation_n: f64, static_n: f64) -> Result<(), LimitError> {
        finite("excitation amplitude", excitation_n, "N")?;
        finite("static preload", static_n, "N")?;
        if !(self.static_min_n..=self.static_max_n).contains(&static_n) {
            return Err(LimitError::Static {
                static_n,
                min_n: self.static_min_n,
                max_n: self.static_max_n,
            });
        }
        if excitation_n < 0.0 {
            return Err(LimitError::NegativeAmplitude {
                quantity: "excitation amplitude",
                amplitude_n: excitation_n,
            });
        }
        if excitation_n + static_n.abs() > self.shaker_force_n {
            return Err(LimitError::ExcitationAboveShakerLimit {
                excitation_n,
                static_n,
                limit_n: self.shaker_force_n,
            });
        }
        Ok(())
    }

    /// Checks a cancellation amplitude, in newtons.
    pub fn check_cancellation(&self, cancellation_n: f64) -> Result<(), LimitError> {
        finite("cancellation amplitude", cancellation_n, "N")?;
        if cancellation_n < 0.0 {
            return Err(LimitError::NegativeAmplitude {
                quantity: "cancellation amplitude",
                amplitude_n: cancellation_n,
            });
        }
        if cancellation_n > self.shaker_force_n {
            return Err(LimitError::CancellationAboveShakerLimit {
                cancellation_n,
                limit_n: self.shaker_force_n,
            });
        }
        Ok(())
    }

    /// Checks what a command sets against the limits: the frequency of `SetFrequency`, the
    /// excitation of `Excitation` (with the same rules as [`PlantLimits::check_test_point`]),
    /// the cancellation of `Cancellation`, and that their phases are finite. Other kinds pass.
    pub fn check_command(&self, kind: &crate::CommandKind) -> Result<(), LimitError> {
        use crate::CommandKind;
        match *kind {
            CommandKind::SetFrequency { freq_rad_s } => self.check_frequency(freq_rad_s),
            CommandKind::Excitation {
                amplitude_n,
                phase_deg,
                static_n,
            } => {
                self.check_excitation(amplitude_n, static_n)?;
                finite("excitation phase", phase_deg, "deg")
            }
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => {
                self.check_cancellation(amplitude_n)?;
                finite("cancellation phase", phase_deg, "deg")
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_extreme_value_is_named_exactly_and_briefly() {
        let e = LimitError::Frequency {
            freq_rad_s: 5e-324,
            min_rad_s: 10.0,
            max_rad_s: 15_707.963_267_948_966,
        }
        .to_string();
        assert_eq!(
            e,
            "test frequency '5e-324 rad/s' is outside the plant's range 10 to 15708 rad/s"
        );
        // Short enough for an acknowledgement's reason, with the range and the units.
        assert!(e.len() <= crate::REASON_LEN, "{}", e.len());
        assert_eq!(with_unit(1e300, "N"), "1e300 N");
        assert_eq!(with_unit(1110.5, "N"), "1110.5 N");
    }

    use super::*;
    use crate::CommandKind;

    fn limits() -> PlantLimits {
        PlantLimits {
            shaker_force_n: 1110.0,
            coil_current_a: 10.0,
            nominal_gap_m: 0.5e-3,
            touchdown_gap_m: 0.1e-3,
            accel_range_m_s2: 500.0,
            housing_mass_kg: 20.87,
            freq_min_rad_s: 10.0,
            freq_max_rad_s: std::f64::consts::PI * 10_000.0 / 2.0,
            static_min_n: 0.0,
            static_max_n: 1110.0,
            design_preload_n: 175.0,
        }
    }

    fn refused(freq_rad_s: f64, excitation_n: f64, static_n: f64) -> String {
        match limits().check_test_point(freq_rad_s, excitation_n, static_n) {
            Ok(()) => panic!("{freq_rad_s} rad/s, {excitation_n} N, {static_n} N passed"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_test_point_within_the_limits_passes() {
        let l = limits();
        assert_eq!(l.check_test_point(650.0, 350.0, 175.0), Ok(()));
        // The bounds themselves are inside.
        assert_eq!(l.check_test_point(10.0, 935.0, 175.0), Ok(()));
        assert_eq!(l.check_test_point(l.freq_max_rad_s, 0.0, 0.0), Ok(()));
        assert_eq!(l.check_test_point(650.0, 0.0, 1110.0), Ok(()));
    }

    #[test]
    fn each_refusal_names_the_value_and_the_range_with_units() {
        assert_eq!(
            refused(20_000.0, 350.0, 175.0),
            "test frequency '20000 rad/s' is outside the plant's range 10 to 15708 rad/s"
        );
        assert_eq!(
            refused(9.99, 350.0, 175.0),
            "test frequency '9.99 rad/s' is outside the plant's range 10 to 15708 rad/s"
        );
        assert_eq!(
            refused(-3.0, 350.0, 175.0),
            "test frequency '-3 rad/s' is outside the plant's range 10 to 15708 rad/s"
        );
        assert_eq!(
            refused(650.0, 350.0, -5.0),
            "static preload '-5 N' is outside the plant's range 0 to 1110 N"
        );
        assert_eq!(
            refused(650.0, 350.0, 1200.0),
            "static preload '1200 N' is outside the plant's range 0 to 1110 N"
        );
        assert_eq!(
            refused(650.0, -1.5, 175.0),
            "excitation amplitude '-1.5 N' is negative"
        );
        assert_eq!(
            refused(650.0, 1000.0, 175.0),
            "excitation '1000 N' + static '175 N' exceeds the shaker limit '1110 N'"
        );
        // The value as given, so one just past the bound does not read as the bound.
        assert_eq!(
            refused(650.0, 935.000001, 175.0),
            "excitation '935.000001 N' + static '175 N' exceeds the shaker limit '1110 N'"
        );
        assert_eq!(
            refused(15_708.0, 350.0, 175.0),
            "test frequency '15708 rad/s' is outside the plant's range 10 to 15708 rad/s"
        );
    }

    #[test]
    fn values_that_are_not_numbers_are_refused() {
        assert_eq!(
            refused(f64::NAN, 350.0, 175.0),
            "test frequency 'NaN rad/s' is not a finite number"
        );
        assert_eq!(
            refused(f64::INFINITY, 350.0, 175.0),
            "test frequency 'inf rad/s' is not a finite number"
        );
        assert_eq!(
            refused(650.0, f64::NAN, 175.0),
            "excitation amplitude 'NaN N' is not a finite number"
        );
        assert_eq!(
            refused(650.0, 350.0, f64::NEG_INFINITY),
            "static preload '-inf N' is not a finite number"
        );
    }

    #[test]
    fn refusals_are_typed() {
        assert_eq!(
            limits().check_test_point(650.0, 1000.0, 175.0),
            Err(LimitError::ExcitationAboveShakerLimit {
                excitation_n: 1000.0,
                static_n: 175.0,
                limit_n: 1110.0
            })
        );
        assert!(matches!(
            limits().check_frequency(0.0),
            Err(LimitError::Frequency { .. })
        ));
    }

    #[test]
    fn commands_are_checked_with_the_same_rules() {
        let l = limits();
        let check = |kind: CommandKind| l.check_command(&kind).map_err(|e| e.to_string());
        assert_eq!(
            check(CommandKind::SetFrequency { freq_rad_s: 650.0 }),
            Ok(())
        );
        assert_eq!(
            check(CommandKind::SetFrequency {
                freq_rad_s: 20_000.0
            }),
            Err(refused(20_000.0, 0.0, 0.0))
        );
        assert_eq!(
            check(CommandKind::Excitation {
                amplitude_n: 1000.0,
                phase_deg: 0.0,
                static_n: 175.0
            }),
            Err(refused(650.0, 1000.0, 175.0))
        );
        assert_eq!(
            check(CommandKind::Excitation {
                amplitude_n: 10.0,
                phase_deg: f64::NAN,
                static_n: 175.0
            }),
            Err("excitation phase 'NaN deg' is not a finite number".to_string())
        );
        // A static preload alone, with no dynamic excitation, is a test point too.
        assert_eq!(
            check(CommandKind::Excitation {
                amplitude_n: 0.0,
                phase_deg: 0.0,
                static_n: 0.0
            }),
            Ok(())
        );
        assert_eq!(
            check(CommandKind::Cancellation {
                amplitude_n: 1110.5,
                phase_deg: 0.0
            }),
            Err("cancellation '1110.5 N' exceeds the shaker limit '1110 N'".to_string())
        );
        assert_eq!(
            check(CommandKind::Cancellation {
                amplitude_n: -1.0,
                phase_deg: 0.0
            }),
            Err("cancellation amplitude '-1 N' is negative".to_string())
        );
        assert_eq!(check(CommandKind::AllStop), Ok(()));
        assert_eq!(check(CommandKind::Levitate { on: true }), Ok(()));
    }

    #[test]
    fn bounds_are_rounded_to_six_significant_digits() {
        for (v, want) in [
            (15_707.963_267_948_966, "15708"),
            (31_415.926_535_897_93, "31415.9"),
            (10.0, "10"),
            (0.5, "0.5"),
            (1110.5, "1110.5"),
            (0.001_234_567_8, "0.00123457"),
            (1.5e-7, "1.5e-7"),
            (2.5e6, "2.5e6"),
            (0.0, "0"),
            (-3.0, "-3"),
        ] {
            assert_eq!(rounded(v), want, "{v}");
        }
    }
}
