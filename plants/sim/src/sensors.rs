//! Sensor models and the error realization (thesis §4.6.2, Table 2; DESIGN §3 "Sensors").
//!
//! Every error source is a field of `alc_plant::ErrorValues`, drawn per Monte Carlo run from an
//! [`ErrorModel`] with a seeded, stream-stable generator (`ChaCha8Rng`), or given explicitly.
//! The functions here turn a body's true motion into readings; they do not integrate anything.

use alc_plant::ErrorValues;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use nalgebra::Complex;

use crate::model::q_matrix;
use crate::profile::{AccelFilter, ErrorModel, GapTiltModel, Range};

/// The ChaCha stream of the sources added after thesis Table 2 (load cells, amplifier
/// bandwidth, actuator z offsets). Stream 0 draws Table 2's sources in their fixed order, so a
/// seed gives every earlier profile the same realization as before those sources existed.
pub const ADDED_SOURCES_STREAM: u64 = 1;

fn draw(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    if r.high > r.low {
        rng.random_range(r.low..=r.high)
    } else {
        r.low
    }
}

impl ErrorModel {
    /// Draws one realization. The draw order is fixed, so a seed gives the same values in every
    /// version that keeps this order. Table 2's sources and the noise seed come from stream 0
    /// of the seed's generator, the added sources from [`ADDED_SOURCES_STREAM`]: adding them
    /// moved no earlier draw.
    pub fn sample(&self, seed: u64) -> ErrorValues {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut e = ErrorValues::default();
        let deg = std::f64::consts::PI / 180.0;
        for i in 0..4 {
            e.gap_gain[i] = draw(&mut rng, self.gap_gain) - 1.0;
            e.gap_offset_m[i] = draw(&mut rng, self.gap_offset_m);
            e.gap_tilt_alpha_rad[i] = draw(&mut rng, self.gap_tilt_deg) * deg;
            e.gap_tilt_beta_rad[i] = draw(&mut rng, self.gap_tilt_deg) * deg;
        }
        e.gap_noise_rms_m = self.gap_noise_rms_m;
        for i in 0..4 {
            e.actuator_offset_x_m[i] = draw(&mut rng, self.actuator_offset_m);
            e.actuator_offset_y_m[i] = draw(&mut rng, self.actuator_offset_m);
        }
        e.accel_gain = draw(&mut rng, self.accel_gain) - 1.0;
        e.accel_phase_lag_deg = draw(&mut rng, self.accel_phase_lag_deg);
        e.accel_noise_rms_m_s2 = self.accel_noise_rms_m_s2;
        e.accel_crosstalk_x = draw(&mut rng, self.accel_crosstalk);
        e.accel_crosstalk_y = draw(&mut rng, self.accel_crosstalk);
        e.accel_tilt_alpha_rad = draw(&mut rng, self.accel_tilt_deg) * deg;
        e.accel_tilt_beta_rad = draw(&mut rng, self.accel_tilt_deg) * deg;
        for i in 0..2 {
            e.rel_disp_gain[i] = draw(&mut rng, self.rel_disp_gain) - 1.0;
        }
        e.rel_disp_noise_rms_m = self.rel_disp_noise_rms_m;
        for i in 0..2 {
            e.shaker_force_gain[i] = draw(&mut rng, self.shaker_force_gain) - 1.0;
        }
        e.noise_seed = rng.random();
        let mut added = ChaCha8Rng::seed_from_u64(seed);
        added.set_stream(ADDED_SOURCES_STREAM);
        for i in 0..2 {
            e.load_cell_gain[i] = draw(&mut added, self.load_cell_gain) - 1.0;
            e.load_cell_phase_lag_deg[i] = draw(&mut added, self.load_cell_phase_lag_deg);
        }
        e.amplifier_bandwidth_error = draw(&mut added, self.amplifier_bandwidth) - 1.0;
        for i in 0..4 {
            e.actuator_offset_z_m[i] = draw(&mut added, self.actuator_offset_z_m);
        }
        e.gap_tilt_geometric = match self.gap_tilt_model {
            GapTiltModel::Gain => 0.0,
            GapTiltModel::Geometric => 1.0,
        };
        e
    }
}

/// Unit measuring axis of a sensor whose z axis is tilted by `alpha_rad` about x, then by
/// `beta_rad` about y.
pub fn tilted_axis(alpha_rad: f64, beta_rad: f64) -> [f64; 3] {
    [
        alpha_rad.cos() * beta_rad.sin(),
        -alpha_rad.sin(),
        alpha_rad.cos() * beta_rad.cos(),
    ]
}

/// A row `c` such that `c · u_body` is `axis · (Q(r) u_body)`: the motion of point `r` of a body
/// read along `axis`.
pub fn point_row(r: [f64; 3], axis: [f64; 3]) -> [f64; 6] {
    let q = q_matrix(r);
    let mut row = [0.0; 6];
    for (j, v) in row.iter_mut().enumerate() {
        *v = axis[0] * q[(0, j)] + axis[1] * q[(1, j)] + axis[2] * q[(2, j)];
    }
    row
}

/// A gap sensor of pair `i`. It sits on the frame, `g0` below the flat underside of the
/// housing's flange at the flange point `r`, and reads along its own axis `n` (tilted by
/// `α_s`, `β_s`, [`tilted_axis`]). Two models (`ErrorValues::gap_tilt_geometric`):
///
/// - gain (0, Table 2 as first read): the normal gap at `r` along the tilted axis,
///   `reading = (1 + gain)(g0 + z)/n_z + offset`, with `z` the flange's z motion at `r`.
///   Sliding the flange in its own plane does not change the gap, so a tilt is a small gain
///   error and lets no lateral motion in (a point-target model would wrongly couple the
///   lateral modes into the levitation).
/// - geometric (1): the distance along the axis from the probe `P = r − g0 ẑ` to the flange
///   plane, which moves and rotates with the housing: with the plane's normal `m = R ẑ` and its
///   point `R r + t`, `s = m·(R r + t − P) / (m·n)`. Linearized about the nominal pose (the rig's
///   readings are linear in the housing's displacement; the dropped terms are of second order in
///   the housing's rotation, under 1e-11 m for µrad rotations), `∂s/∂z = 1/n_z`, `∂s/∂α =
///   r_y/n_z + g0 n_y/n_z²`, `∂s/∂β = −r_x/n_z − g0 n_x/n_z²`, and no x, y or γ term: the tilt
///   moves the spot where the axis meets the flange by `g0 tan(tilt)` (26 µm at 3°), which
///   changes the lever arm of the housing's rotations. The gain model is this without the
///   `g0 n/n_z²` terms.
///
/// Returns the row acting on the housing's 6-vector and the constant.
pub fn gap_sensor(r: [f64; 3], nominal_gap_m: f64, e: &ErrorValues, i: usize) -> ([f64; 6], f64) {
    let axis = tilted_axis(e.gap_tilt_alpha_rad[i], e.gap_tilt_beta_rad[i]);
    let gain = 1.0 + e.gap_gain[i];
    let g = gain / axis[2];
    let mut row = point_row(r, [0.0, 0.0, 1.0]);
    for v in &mut row {
        *v *= g;
    }
    if e.gap_tilt_geometric != 0.0 {
        let lever = gain * nominal_gap_m / (axis[2] * axis[2]);
        row[3] += lever * axis[1];
        row[4] -= lever * axis[0];
    }
    (row, g * nominal_gap_m + e.gap_offset_m[i])
}

/// The accelerometer's row on the housing's acceleration 6-vector: tilt, cross-talk and gain.
/// The row is linear, so it acts on the velocity and displacement 6-vectors alike, which is how
/// [`Acquisition`] uses it. Its anti-alias filter, phase lag, noise and range are applied over
/// time by the rig.
pub fn accelerometer_row(r: [f64; 3], e: &ErrorValues) -> [f64; 6] {
    let n = tilted_axis(e.accel_tilt_alpha_rad, e.accel_tilt_beta_rad);
    let g = 1.0 + e.accel_gain;
    let axis = [
        g * (n[0] + e.accel_crosstalk_x),
        g * (n[1] + e.accel_crosstalk_y),
        g * n[2],
    ];
    point_row(r, axis)
}

impl AccelFilter {
    /// The filter's response `H(ω)`: the reading's phasor over the phasor of the continuous
    /// acceleration it filters, for sample period `dt_s` (T). With `x = ωT`:
    ///
    /// - `sinc1`, the mean over the last period: `H₁ = (1 − e^{−jx})/(jx) = e^{−jx/2}·sin(x/2)/(x/2)`,
    ///   a delay of half a sample and a gain just under 1 (its first null at the sample rate);
    /// - `sinc2`, the triangular mean over the last two periods: `H₂ = H₁²`, a delay of one
    ///   sample (its first null at the sample rate, a double zero).
    ///
    /// At 10 kHz (T = 100 µs) and the thesis frequencies:
    ///
    /// | ω (rad/s) | sinc1 gain | sinc1 phase (°) | sinc2 gain | sinc2 phase (°) |
    /// |---|---|---|---|---|
    /// | 120 | 0.999994 | −0.344 | 0.999988 | −0.688 |
    /// | 205 | 0.999982 | −0.587 | 0.999965 | −1.175 |
    /// | 300 | 0.999963 | −0.859 | 0.999925 | −1.719 |
    /// | 440 | 0.999919 | −1.261 | 0.999839 | −2.521 |
    /// | 650 | 0.999824 | −1.862 | 0.999648 | −3.724 |
    /// | 1280 | 0.999317 | −3.667 | 0.998635 | −7.334 |
    /// | 1800 | 0.998651 | −5.157 | 0.997303 | −10.313 |
    /// | 2340 | 0.997720 | −6.704 | 0.995445 | −13.407 |
    /// | 2750 | 0.996852 | −7.878 | 0.993714 | −15.756 |
    pub fn response(self, freq_rad_s: f64, dt_s: f64) -> Complex<f64> {
        let x = freq_rad_s * dt_s;
        let h1 = if x == 0.0 {
            Complex::new(1.0, 0.0)
        } else {
            Complex::from_polar((0.5 * x).sin() / (0.5 * x), -0.5 * x)
        };
        match self {
            AccelFilter::Sinc1 => h1,
            AccelFilter::Sinc2 => h1 * h1,
        }
    }
}

/// The accelerometers' acquisition (DESIGN §3 "Sensors"; key `sensors.accel_filter`): a real
/// accelerometer senses the continuous acceleration of its point along its axis, and its
/// converter filters that before the sample is taken. Here the filter is an integrating
/// converter of order one or two, which the exactly discretized linear part gives exactly and
/// cheaply: the mean acceleration over the last period is the change of velocity over it,
/// `(v(t_k) − v(t_{k−1}))/T`, and the triangular mean over the last two periods is the second
/// difference of displacement, `(z(t_k) − 2 z(t_{k−1}) + z(t_{k−2}))/T²`. Both are exact
/// however the forces vary within a step (the magnets' force is held over each step, so the
/// housing's acceleration jumps at every sample instant and has no one value there), and both
/// are linear, so each accelerometer's row (tilt, cross-talk, gain) acts on the filtered
/// 6-vector. [`AccelFilter::response`] gives `H(ω)` in closed form.
///
/// The state is the housing's source 6-vector (velocity for `sinc1`, displacement for `sinc2`)
/// at the last sample and its last first difference; a sample costs a dozen flops.
#[derive(Debug, Clone, Copy)]
pub struct Acquisition {
    /// Whether the source is the velocity (`sinc1`) or the displacement (`sinc2`).
    on_velocity: bool,
    /// 1/T (`sinc1`) or 1/T² (`sinc2`).
    scale: f64,
    /// The source at the last sample.
    last: [f64; 6],
    /// The source's last first difference (`sinc2` only).
    last_diff: [f64; 6],
}

impl Acquisition {
    /// A filter for sample period `dt_s`, at rest.
    pub fn new(filter: AccelFilter, dt_s: f64) -> Self {
        let (on_velocity, scale) = match filter {
            AccelFilter::Sinc1 => (true, 1.0 / dt_s),
            AccelFilter::Sinc2 => (false, 1.0 / (dt_s * dt_s)),
        };
        Acquisition {
            on_velocity,
            scale,
            last: [0.0; 6],
            last_diff: [0.0; 6],
        }
    }

    /// Restarts at rest at displacement `q` and velocity `v` (a body at rest: `v` is zero).
    pub fn reset(&mut self, q: &[f64; 6], v: &[f64; 6]) {
        self.last = if self.on_velocity { *v } else { *q };
        self.last_diff = [0.0; 6];
    }

    /// The filtered acceleration 6-vector at one sample instant, from the exact displacement
    /// `q` and velocity `v` at it: [`Self::block`] of one sample (for the tests, which check the
    /// filter one sample at a time against closed forms).
    #[cfg(test)]
    fn step(&mut self, q: &[f64; 6], v: &[f64; 6]) -> [f64; 6] {
        let mut out = [[0.0; 1]; 6];
        self.block(&q.map(|x| [x]), &v.map(|x| [x]), &mut out);
        out.map(|[a]| a)
    }

    /// The filtered acceleration 6-vector at each sample instant of a block, from the exact
    /// displacement and velocity at it: `q[j][n]` and `v[j][n]` are coordinate `j` of sample
    /// `n`, and `out[j][n]` gets the filtered acceleration. Each sample's arithmetic depends only
    /// on it and the one before, so a block gives the bits of its samples fed one by one
    /// (`tests::a_block_reads_as_its_samples_one_by_one`); it is written over the samples of one
    /// coordinate at a time so that it vectorizes across samples.
    #[inline(always)]
    pub fn block<const N: usize>(
        &mut self,
        q: &[[f64; N]; 6],
        v: &[[f64; N]; 6],
        out: &mut [[f64; N]; 6],
    ) {
        if N == 0 {
            return;
        }
        let scale = self.scale;
        if self.on_velocity {
            for j in 0..6 {
                let (src, o) = (&v[j], &mut out[j]);
                o[0] = (src[0] - self.last[j]) * scale;
                for n in 1..N {
                    o[n] = (src[n] - src[n - 1]) * scale;
                }
                self.last[j] = src[N - 1];
            }
        } else {
            for j in 0..6 {
                let (src, o) = (&q[j], &mut out[j]);
                let mut last_diff = self.last_diff[j];
                let mut last = self.last[j];
                for n in 0..N {
                    let diff = src[n] - last;
                    o[n] = (diff - last_diff) * scale;
                    last = src[n];
                    last_diff = diff;
                }
                self.last[j] = last;
                self.last_diff[j] = last_diff;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 1e-4;

    /// Feeds the filter the exact samples of a housing moving as `q(t) = Re(Q e^{jωt})` along
    /// z (and as `0.3 Q` in α), and compares every reading after the first two with
    /// `Re(H(ω)·(−ω²)·Q e^{jωt_k})`.
    fn worst_sinusoid_error(filter: AccelFilter, w: f64) -> f64 {
        let q0 = Complex::new(3e-6, -1e-6);
        let motion = |t: f64, deriv: u32| -> [f64; 6] {
            let p = q0 * Complex::new(0.0, w).powu(deriv) * Complex::from_polar(1.0, w * t);
            [0.0, 0.0, p.re, 0.3 * p.re, 0.0, 0.0]
        };
        let mut acq = Acquisition::new(filter, DT_S);
        acq.reset(&motion(-2.0 * DT_S, 0), &motion(-2.0 * DT_S, 1));
        let h = filter.response(w, DT_S);
        let scale = w * w * q0.norm();
        let mut worst: f64 = 0.0;
        for k in -1..2000 {
            let t = k as f64 * DT_S;
            let a = acq.step(&motion(t, 0), &motion(t, 1));
            if k < 1 {
                continue;
            }
            let expect = (h * (-w * w) * q0 * Complex::from_polar(1.0, w * t)).re;
            worst = worst.max((a[2] - expect).abs() / scale);
            worst = worst.max((a[3] - 0.3 * expect).abs() / scale);
        }
        worst
    }

    /// Blocks of any length, one after the other, give the bits of the same samples fed one by
    /// one: the state a block leaves is the state its last sample leaves.
    #[test]
    fn a_block_reads_as_its_samples_one_by_one() {
        const N: usize = 100;
        let motion = |k: usize, deriv: usize| -> [f64; 6] {
            std::array::from_fn(|j| {
                let t = k as f64 * DT_S;
                let w = 300.0 + 170.0 * j as f64;
                1e-5 * (w * t + j as f64 + 0.7 * deriv as f64).sin() * (1.0 + 0.1 * j as f64)
            })
        };
        for filter in [AccelFilter::Sinc1, AccelFilter::Sinc2] {
            let mut one = Acquisition::new(filter, DT_S);
            let mut blocks = one;
            one.reset(&motion(0, 0), &motion(0, 1));
            blocks.reset(&motion(0, 0), &motion(0, 1));
            for b in 0..3 {
                let cols = |deriv: usize| -> [[f64; N]; 6] {
                    std::array::from_fn(|j| std::array::from_fn(|n| motion(b * N + n, deriv)[j]))
                };
                let mut out = [[0.0; N]; 6];
                blocks.block(&cols(0), &cols(1), &mut out);
                for n in 0..N {
                    let a = one.step(&motion(b * N + n, 0), &motion(b * N + n, 1));
                    for (j, (a, col)) in a.iter().zip(&out).enumerate() {
                        assert_eq!(a.to_bits(), col[n].to_bits(), "{filter:?} {b} {n} {j}");
                    }
                }
                assert!(out[2].iter().any(|x| *x != 0.0));
            }
        }
    }

    #[test]
    fn a_sinusoidal_motion_reads_h_times_its_acceleration() {
        for filter in [AccelFilter::Sinc1, AccelFilter::Sinc2] {
            for w in [120.0, 650.0, 2750.0, 10_000.0] {
                let e = worst_sinusoid_error(filter, w);
                // The second difference of displacement cancels 1 − (ωT)² of its terms.
                let tol = match filter {
                    AccelFilter::Sinc1 => 1e-12,
                    AccelFilter::Sinc2 => 1e-9,
                };
                assert!(e < tol, "{filter:?} at {w} rad/s: worst error {e:e}");
            }
            // Without the filter's delay and gain the reading is off by |1 − H|.
            let w = 2750.0;
            let h = filter.response(w, DT_S);
            assert!((Complex::new(1.0, 0.0) - h).norm() > 0.1);
        }
    }

    #[test]
    fn the_response_is_a_half_sample_delay_times_a_sinc() {
        let w = 2750.0;
        let h1 = AccelFilter::Sinc1.response(w, DT_S);
        let h2 = AccelFilter::Sinc2.response(w, DT_S);
        // The table in the doc comment.
        assert!((h1.norm() - 0.996852).abs() < 5e-7, "{}", h1.norm());
        assert!((h1.arg().to_degrees() + 7.878).abs() < 5e-4);
        assert!((h2.norm() - 0.993714).abs() < 5e-7);
        assert!((h2.arg().to_degrees() + 15.756).abs() < 5e-4);
        assert_eq!(
            AccelFilter::Sinc1.response(0.0, DT_S),
            Complex::new(1.0, 0.0)
        );
        // The first null sits at the sample rate.
        let fs = std::f64::consts::TAU / DT_S;
        assert!(AccelFilter::Sinc1.response(fs, DT_S).norm() < 1e-15);
    }

    #[test]
    fn a_constant_acceleration_reads_exactly_and_rest_reads_zero() {
        let a0 = 2.5;
        for filter in [AccelFilter::Sinc1, AccelFilter::Sinc2] {
            let mut acq = Acquisition::new(filter, DT_S);
            let at = |t: f64| ([0.0, 0.0, 1e-5 + 0.5 * a0 * t * t, 0.0, 0.0, 0.0], a0 * t);
            let (q, _) = at(0.0);
            acq.reset(&q, &[0.0; 6]);
            // At rest before t = 0, then the constant acceleration.
            assert_eq!(acq.step(&q, &[0.0; 6]), [0.0; 6]);
            for k in 1..200 {
                let (q, v) = at(k as f64 * DT_S);
                let r = acq.step(&q, &[0.0, 0.0, v, 0.0, 0.0, 0.0]);
                // The triangular mean over [t_k − 2T, t_k] covers the rest before 0 at k = 1.
                let expect = if filter == AccelFilter::Sinc2 && k == 1 {
                    0.5 * a0
                } else {
                    a0
                };
                assert!(
                    (r[2] - expect).abs() < 1e-6 * a0,
                    "{filter:?} k {k}: {}",
                    r[2]
                );
            }
        }
    }

    #[test]
    fn an_untilted_axis_is_z_and_a_tilt_about_x_reads_minus_y() {
        assert_eq!(tilted_axis(0.0, 0.0), [0.0, 0.0, 1.0]);
        let a = tilted_axis(0.1, 0.0);
        assert!((a[1] + 0.1f64.sin()).abs() < 1e-15 && a[0] == 0.0);
    }

    #[test]
    fn an_ideal_gap_sensor_reads_the_lower_gap_at_its_point() {
        let e = ErrorValues::default();
        let (row, c) = gap_sensor([0.1, -0.2, 0.0], 5e-4, &e, 0);
        assert_eq!(c, 5e-4);
        // z = 1e-5, alpha = 1e-4 rad: the point rises by 1e-5 + y·alpha = 1e-5 − 2e-5.
        let u = [0.0, 0.0, 1e-5, 1e-4, 0.0, 0.0];
        let d: f64 = row.iter().zip(u).map(|(a, b)| a * b).sum();
        assert!((d - (1e-5 - 2e-5)).abs() < 1e-18);
    }
}
