//! Sensor models and the error realization (thesis §4.6.2, Table 2; DESIGN §3 "Sensors").
//!
//! Every error source is a field of `alc_plant::ErrorValues`, drawn per Monte Carlo run from an
//! [`ErrorModel`] with a seeded, stream-stable generator (`ChaCha8Rng`), or given explicitly.
//! The functions here turn a body's true motion into readings; they do not integrate anything.

use alc_plant::ErrorValues;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::q_matrix;
use crate::profile::{ErrorModel, GapTiltModel, Range};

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
/// Its phase lag, noise and range are applied over time by the rig.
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

#[cfg(test)]
mod tests {
    use super::*;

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
