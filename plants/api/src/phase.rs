//! The phase clock: the angle `ω n / fs` of the test frequency at absolute sample `n`, the one
//! phase reference of the project (every phase is of `cos(ω t)` with `t = 0` at the plant's
//! sample 0).
//!
//! The plant drives its shakers with it and the measurement fits against it, so the two agree to
//! the last bit. A plain `ω · n · dt` loses the phase as `n` grows (at a day of samples the
//! product is near 1e9 rad, whose last bit is ~1e-7 rad): here the product is formed in
//! double-double arithmetic and reduced with a two-part 2π before anything is rounded to one
//! double, so the angle is within about 1e-16 rad of the exact one for any index below 2^53.

use std::f64::consts::TAU;

/// The low part of 2π: `TAU + TAU_LO` equals 2π to about 1e-32.
const TAU_LO: f64 = 2.449_293_598_294_706_4e-16;

/// The angle step of one test frequency at one sample rate, split in two doubles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseClock {
    /// The high part of the angle step `ω / fs`, in rad per sample.
    step_hi_rad: f64,
    /// The low part, so that `step_hi_rad + step_lo_rad` is `ω / fs` to ~1e-32.
    step_lo_rad: f64,
}

impl PhaseClock {
    /// The clock of `freq_rad_s` (rad/s) sampled at `sample_rate_hz` (Hz). Any pair of doubles
    /// gives a clock; a rate that is not positive and finite gives angles that are not numbers.
    pub fn new(freq_rad_s: f64, sample_rate_hz: f64) -> Self {
        let step_hi_rad = freq_rad_s / sample_rate_hz;
        // The remainder of a correctly rounded quotient is exact under a fused multiply-add.
        let step_lo_rad = (-step_hi_rad).mul_add(sample_rate_hz, freq_rad_s) / sample_rate_hz;
        PhaseClock {
            step_hi_rad,
            step_lo_rad,
        }
    }

    /// The angle `ω n / fs` of absolute sample `n`, reduced to about [−π, π] (beyond it by at
    /// most the rounding of `n · ω / fs`, under 0.1 rad for any index below 2^53), in radians.
    pub fn angle_rad(&self, sample_index: u64) -> f64 {
        // Every index below 2^53 converts exactly.
        let n = sample_index as f64;
        let product = n * self.step_hi_rad;
        let tail = n.mul_add(self.step_hi_rad, -product) + n * self.step_lo_rad;
        let turns = (product / TAU).round();
        (-turns).mul_add(TAU, product) - turns * TAU_LO + tail
    }
}

/// The angle `ω n / fs` of absolute sample `sample_index`, reduced to about [−π, π], in radians
/// (see [`PhaseClock`]; build one to compute many angles of one frequency).
pub fn angle_rad(freq_rad_s: f64, sample_index: u64, sample_rate_hz: f64) -> f64 {
    PhaseClock::new(freq_rad_s, sample_rate_hz).angle_rad(sample_index)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ω n / fs` for `ω = p / q` rad/s (integers) at an integer rate, reduced independently of
    /// the clock: the exact rational `p n / (q fs)` is split into whole radians and a fraction by
    /// integer division in u128, and only the whole radians are reduced, with a two-part 2π
    /// (exact while the whole radians are below 2^53, so for indices up to about 2^50 here).
    fn reference_angle_rad(p: u128, q: u128, fs: u128, n: u64) -> f64 {
        let numerator = p * u128::from(n);
        let denominator = q * fs;
        let whole = (numerator / denominator) as f64;
        let fraction = (numerator % denominator) as f64 / denominator as f64;
        let turns = (whole / TAU).floor();
        let reduced = (-turns).mul_add(TAU, whole) - turns * TAU_LO;
        reduced + fraction
    }

    fn distance_rad(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    }

    #[test]
    fn the_clock_is_exact_at_large_indices() {
        // (p, q): 650 rad/s, 2340 rad/s, 15707.5 rad/s, 120.25 rad/s; at 10 kHz and 8 kHz.
        let freqs = [(650, 1), (2340, 1), (31_415, 2), (481, 4)];
        let indices = [
            0,
            1,
            199,
            1_234_567,
            987_654_321,
            86_400 * 10_000,
            365 * 86_400 * 10_000,
            1 << 40,
            (1 << 50) + 12_345,
        ];
        for fs in [10_000u32, 8_000] {
            for (p, q) in freqs {
                let clock = PhaseClock::new(p as f64 / q as f64, f64::from(fs));
                for n in indices {
                    let got = clock.angle_rad(n);
                    let want = reference_angle_rad(p, q, u128::from(fs), n);
                    assert!(
                        distance_rad(got, want) < 1e-14,
                        "{p}/{q} rad/s at {fs} Hz, n = {n}: {got} vs {want}"
                    );
                    // Reduced: beyond ±π by at most the rounding of the product.
                    assert!(got.abs() < std::f64::consts::PI + 0.1, "{got}");
                }
            }
        }
    }

    #[test]
    fn the_plain_product_drifts_where_the_clock_does_not() {
        // The point of the clock: about a year of samples at 650 rad/s, where ω·n·dt in one
        // double is off by far more than the clock.
        let year = 365 * 86_400 * 10_000u64;
        let mut plain_worst = 0.0f64;
        for n in (0..16).map(|k| year + 12_345 * k + 7) {
            let want = reference_angle_rad(650, 1, 10_000, n);
            let plain = 650.0 * (n as f64 * (1.0 / 10_000.0));
            plain_worst = plain_worst.max(distance_rad(plain, want));
            assert!(distance_rad(angle_rad(650.0, n, 10_000.0), want) < 1e-14);
        }
        assert!(plain_worst > 1e-9, "{plain_worst:e}");
    }

    #[test]
    fn the_function_and_the_clock_agree_bit_for_bit() {
        let clock = PhaseClock::new(2340.0, 10_000.0);
        for n in [0, 7, 123_456_789, 1 << 45] {
            assert_eq!(
                angle_rad(2340.0, n, 10_000.0).to_bits(),
                clock.angle_rad(n).to_bits()
            );
        }
    }
}
