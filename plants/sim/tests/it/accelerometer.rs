//! The accelerometer against independent calculations (issue 16 items 3 and 7): the reading's
//! phasor is the anti-alias filter's closed-form response times the housing's true acceleration
//! at the accelerometer's point, taken from a complex frequency-domain solve of the mechanical
//! model (magnets force-free at ω) and, under the default notch controller, from the gap sensors.

use std::sync::Arc;

use alc_plant::{CommandKind, ErrorValues};
use alc_sim::model::Input;
use alc_sim::profile::{AccelFilter, Rejection, RigConfig};
use alc_sim::{RigModel, SimRig, Start};
use nalgebra::{Complex, DMatrix, DVector};

use crate::common::*;

/// The filter's response written out again from its definition, independently of the crate's:
/// the mean acceleration over the last period, `(v_k − v_{k−1})/T`, is `(1 − e^{−jωT})/(jωT)`
/// of the acceleration; the triangular mean over two periods, `(z_k − 2z_{k−1} + z_{k−2})/T²`,
/// is `(1 − e^{−jωT})²/(jωT)²`.
fn response(filter: AccelFilter, w: f64, dt: f64) -> Complex<f64> {
    let jwt = Complex::new(0.0, w * dt);
    let one = Complex::new(1.0, 0.0);
    let sinc1 = (one - (-jwt).exp()) / jwt;
    match filter {
        AccelFilter::Sinc1 => sinc1,
        AccelFilter::Sinc2 => sinc1 * sinc1,
    }
}

fn model_with(bearing_name: &str, rejection: Rejection, filter: AccelFilter) -> Arc<RigModel> {
    // A test copy of the shipped rig profile with the rejection and the filter set.
    let mut rig = rig_config();
    rig.control.rejection = rejection;
    rig.accel_filter = filter;
    Arc::new(RigModel::new(rig, bearing(bearing_name), None).expect("model"))
}

/// The housing's 6 displacement phasors for an excitation `amp_n cos ωt`, from
/// `(−ω²M + jωC + K) q = F` over the 12 mechanical degrees of freedom (no magnets: with the
/// force-free rejection they exert no force at ω).
fn housing_phasors(model: &RigModel, w: f64, amp_n: f64) -> [Complex<f64>; 6] {
    let m = &model.mech;
    let z = DMatrix::from_fn(12, 12, |i, j| {
        Complex::new(
            m.stiffness[(i, j)] - w * w * m.mass[(i, j)],
            w * m.damping[(i, j)],
        )
    });
    let f = DVector::from_fn(12, |i, _| {
        Complex::new(
            amp_n * m.input_dirs[(i, Input::ExcitationCos as usize)],
            0.0,
        )
    });
    let q = z.lu().solve(&f).expect("complex solve");
    std::array::from_fn(|j| q[6 + j])
}

/// The z motion of body point `r` from the body's 6 displacements (`z + y α − x β`).
fn point_z(r: [f64; 3], u: &[Complex<f64>; 6]) -> Complex<f64> {
    u[2] + u[3] * r[1] - u[4] * r[0]
}

/// Shakes a levitated ideal rig at `w` with `amp_n` and returns the fitted phasors of
/// accelerometer 0, the truth channel and the four gap readings, after `settle_s` of settling.
fn shaken(model: &Arc<RigModel>, w: f64, amp_n: f64, settle_s: f64) -> [Complex<f64>; 6] {
    let mut r: SimRig = SimRig::new(model.clone(), "accel", Start::Levitating).expect("rig");
    assert_eq!(r.errors(), &ErrorValues::default());
    send(&mut r, 1, CommandKind::SetFrequency { freq_rad_s: w });
    send(
        &mut r,
        2,
        CommandKind::Excitation {
            amplitude_n: amp_n,
            phase_deg: 0.0,
            static_n: model.rig.design_preload_n,
        },
    );
    run(&mut r, settle_s);
    // At least 40 periods (a least-squares fit of cos, sin and a constant: exact for a sinusoid
    // over any length; whole blocks of 10 ms).
    let fit_s = (40.0 * std::f64::consts::TAU / w).max(0.5);
    fit(&mut r, w, fit_s, |b, i| {
        [
            b.accel_m_s2[0][i],
            b.truth_housing_accel_m_s2[i],
            b.gap_m[0][i],
            b.gap_m[1][i],
            b.gap_m[2][i],
            b.gap_m[3][i],
        ]
    })
}

fn rel_err(a: Complex<f64>, b: Complex<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

/// An excitation that moves the housing by at most 2 µm at ω (and at most 50 N). The
/// force-free rejection is designed on the linearized magnets; at 10 µm their nonlinearity
/// leaves a force at ω that moves the housing 0.44 % off the mechanical solve at 120 rad/s
/// (0.12 % at 2 µm), the same with either accelerometer model.
fn amplitude(model: &RigModel, w: f64) -> f64 {
    let z = housing_phasors(model, w, 1.0)[2].norm();
    (2e-6 / z).min(50.0)
}

/// Issue 16 item 3: with the magnets force-free at ω, the uncontrolled accelerometer phasor is
/// `H(ω)·(−ω²)·Z` of the accelerometer's point from the independent frequency-domain solve,
/// within 0.5 % at the nine thesis frequencies, both bearings and both filters. The truth
/// channel is the CG's z acceleration through the same filter.
#[test]
fn the_uncontrolled_accelerometer_phasor_matches_an_independent_frequency_solve() {
    let mut failures = Vec::new();
    for (name, filter) in [
        ("soft", AccelFilter::Sinc1),
        ("stiff", AccelFilter::Sinc1),
        ("soft", AccelFilter::Sinc2),
        ("stiff", AccelFilter::Sinc2),
    ] {
        let model = model_with(name, Rejection::ForceFree, filter);
        let dt = model.rig.dt_s();
        let p = model.rig.accelerometers_m[0];
        let cg = [0.0; 3];
        for w in THESIS_FREQS {
            let amp = amplitude(&model, w);
            let q = housing_phasors(&model, w, amp);
            let h = response(filter, w, dt);
            let expect = h * (-w * w) * point_z(p, &q);
            let expect_truth = h * (-w * w) * point_z(cg, &q);
            let [acc, truth, ..] = shaken(&model, w, amp, 4.0);
            let e = rel_err(acc, expect);
            let e_truth = rel_err(truth, expect_truth);
            let e_unfiltered = rel_err(acc, (-w * w) * point_z(p, &q));
            eprintln!(
                "{name} {} {w:6} rad/s: accel {:.4} % truth {:.4} % (against −ω²Z without the filter: {:.4} %)",
                filter.name(),
                100.0 * e,
                100.0 * e_truth,
                100.0 * e_unfiltered
            );
            if e >= 5e-3 || e_truth >= 5e-3 {
                failures.push(format!(
                    "{name} {} at {w} rad/s: accel {acc} expected {expect} rel err {e:.2e}; truth {truth} expected {expect_truth} rel err {e_truth:.2e}", filter.name()
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The drill, kept: under the default notch controller the magnets push at ω and hold
/// their force over each step; the reading is still `H(ω)·(−ω²)·Z` of the accelerometer's point,
/// with `Z` fitted from the four ideal gap sensors (each reads `g0 + z` at its point). The
/// accelerometer used to read the acceleration just after the sample instant, with the magnets'
/// force held over the coming step: 41 % off here at 120 rad/s, 8.2 % (soft) and 3.6 % (stiff) at
/// 650 rad/s.
#[test]
fn under_the_notch_controller_the_reading_is_the_filtered_acceleration_of_its_point() {
    let mut failures = Vec::new();
    for name in ["soft", "stiff"] {
        let filter = AccelFilter::Sinc1;
        let model = model_with(name, Rejection::Notch, filter);
        let dt = model.rig.dt_s();
        let p = model.rig.accelerometers_m[0];
        for w in THESIS_FREQS {
            let [acc, truth, gaps @ ..] = shaken(&model, w, 50.0, 3.0);
            // Least squares for (z, α, β) from the four gap points' rows [1, y, −x].
            let s = &model.rig.gap_sensors_m;
            let a = DMatrix::from_fn(4, 3, |i, j| Complex::new([1.0, s[i][1], -s[i][0]][j], 0.0));
            let g = DVector::from_fn(4, |i, _| gaps[i]);
            let zab = (a.adjoint() * &a)
                .lu()
                .solve(&(a.adjoint() * g))
                .expect("gap fit");
            let zero = Complex::new(0.0, 0.0);
            let u = [zero, zero, zab[0], zab[1], zab[2], zero];
            let h = response(filter, w, dt);
            let expect = h * (-w * w) * point_z(p, &u);
            let expect_truth = h * (-w * w) * u[2];
            let e = rel_err(acc, expect);
            let e_truth = rel_err(truth, expect_truth);
            let e_unfiltered = rel_err(acc, (-w * w) * point_z(p, &u));
            eprintln!(
                "{name} {w:6} rad/s (notch): accel {:.4} % truth {:.4} % (against −ω²Z without the filter: {:.4} %)",
                100.0 * e,
                100.0 * e_truth,
                100.0 * e_unfiltered
            );
            if e >= 5e-3 || e_truth >= 5e-3 {
                failures.push(format!(
                    "{name} at {w} rad/s: accel {acc} expected {expect} rel err {e:.2e}; truth {truth} expected {expect_truth} rel err {e_truth:.2e}"
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_filter_is_a_validated_sensors_key() {
    let path = profiles().join("rig/alctr-2017.toml");
    let text = std::fs::read_to_string(&path).expect("rig profile");
    assert!(text.contains("accel_filter = \"sinc1\""));
    assert_eq!(rig_config().accel_filter, AccelFilter::Sinc1);
    let with = |line: &str| {
        let t = text.replace("accel_filter = \"sinc1\"", line);
        RigConfig::from_toml_str(&t, &path)
    };
    assert_eq!(
        with("accel_filter = \"sinc2\"")
            .expect("sinc2")
            .accel_filter,
        AccelFilter::Sinc2
    );
    // Left out: the default, sinc1.
    assert_eq!(
        with("").expect("no key").accel_filter,
        alc_sim::profile::DEFAULT_ACCEL_FILTER
    );
    let msg = with("accel_filter = \"held\"")
        .expect_err("refused")
        .to_string();
    for part in ["alctr-2017.toml", "sensors.accel_filter", "'held'", "sinc1"] {
        assert!(msg.contains(part), "no '{part}' in: {msg}");
    }
}
