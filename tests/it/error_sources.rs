//! The load cell on the cancellation force moves a converged identification by what its
//! physics predicts (issue 16 items 2 and 7): the engine identifies the bearing force as minus
//! the cancellation channel, which the load cell reports as `(1 + gain) e^{−jφ}` times the
//! force applied. Each case runs one identification on an otherwise ideal rig (no noise), so
//! the ideal run's floor (below 1e-4 %) is the only other error.

use std::time::Instant;

use alc::in_process::new_rig;
use alc_engine::link::CommandLink;
use alc_engine::record::{RunRecord, RunSpec};
use alc_engine::run::{TestPlan, run_on_plant};
use alc_plant::{CommandKind, ErrorValues};
use nalgebra::Complex;

use crate::common::*;

fn identify(e: ErrorValues, w: f64) -> RunRecord {
    let m = model("soft", false);
    let mut rig = new_rig(&m).unwrap();
    let mut link = CommandLink::new();
    let ack = link
        .send(&mut rig, CommandKind::ErrorValues { values: e })
        .unwrap();
    assert!(ack.accepted, "{}", ack.reason());
    let spec = RunSpec {
        bearing: "soft".into(),
        freq_rad_s: w,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: 175.0,
        error_seed: None,
    };
    run_on_plant(
        &mut rig,
        &spec,
        &TestPlan::default(),
        &mut link,
        Instant::now(),
    )
    .unwrap()
}

fn identified(r: &RunRecord) -> Complex<f64> {
    let f = r.identified_force.unwrap();
    Complex::from_polar(f.amplitude_n, f.phase_deg.to_radians())
}

fn rel_disp(r: &RunRecord) -> Complex<f64> {
    let x = r.relative_displacement.unwrap();
    Complex::from_polar(x.amplitude_m, x.phase_deg.to_radians())
}

#[test]
fn a_load_cell_gain_and_phase_move_the_identified_force_k_and_c_as_predicted() {
    let w = 650.0;
    let ideal = identify(ErrorValues::default(), w);
    let e0 = ideal.error.unwrap();
    let gain = identify(
        ErrorValues {
            load_cell_gain: [0.0, 0.01],
            ..ErrorValues::default()
        },
        w,
    );
    let phase = identify(
        ErrorValues {
            load_cell_phase_lag_deg: [0.0, 1.0],
            ..ErrorValues::default()
        },
        w,
    );
    // +1 % gain: the amplitude error is (1.01 (1 + e0) − 1), the phase error stays.
    let eg = gain.error.unwrap();
    let want_pct = (1.01 * (1.0 + e0.amplitude_pct / 100.0) - 1.0) * 100.0;
    println!(
        "gain +1 %: amplitude error {:.6} % (predicted {want_pct:.6} %), phase error {:.2e} deg (ideal {:.2e})",
        eg.amplitude_pct, eg.phase_deg, e0.phase_deg
    );
    assert!((eg.amplitude_pct - want_pct).abs() < 1e-3, "{eg:?}");
    assert!((eg.phase_deg - e0.phase_deg).abs() < 1e-3, "{eg:?}");
    // +1° lag: the phase error moves by −1°, the amplitude error stays.
    let ep = phase.error.unwrap();
    println!(
        "phase lag 1 deg: phase error {:.6} deg (predicted {:.6}), amplitude error {:.2e} % (ideal {:.2e})",
        ep.phase_deg,
        e0.phase_deg - 1.0,
        ep.amplitude_pct,
        e0.amplitude_pct
    );
    assert!((ep.phase_deg - (e0.phase_deg - 1.0)).abs() < 1e-3, "{ep:?}");
    assert!((ep.amplitude_pct - e0.amplitude_pct).abs() < 1e-3, "{ep:?}");
    // k and c: the ideal run's force rotated by −1°, over the run's relative displacement.
    let rotated = identified(&ideal) * Complex::from_polar(1.0, -1f64.to_radians());
    let kc = rotated / rel_disp(&phase);
    let (k_want, c_want) = (kc.re, kc.im / w);
    let got = phase.coefficients.unwrap();
    let k0 = ideal.coefficients.unwrap();
    println!(
        "phase lag 1 deg: k {:.6e} N/m (predicted {k_want:.6e}, ideal {:.6e}), c {:.6e} N s/m (predicted {c_want:.6e}, ideal {:.6e})",
        got.stiffness_n_m, k0.stiffness_n_m, got.damping_n_s_m, k0.damping_n_s_m
    );
    assert!((got.stiffness_n_m - k_want).abs() < 1e-5 * k_want.abs());
    let c_shift = c_want - k0.damping_n_s_m;
    assert!(c_shift.abs() > 1.0, "the lag moved c by only {c_shift}");
    assert!(
        (got.damping_n_s_m - c_want).abs() < 1e-3 * c_shift.abs(),
        "c {} vs {c_want}",
        got.damping_n_s_m
    );
    // And the gain run's k and c are 1.01 times the ideal's over its displacement.
    let kc = identified(&ideal) * 1.01 / rel_disp(&gain);
    let g = gain.coefficients.unwrap();
    assert!((g.stiffness_n_m - kc.re).abs() < 1e-5 * kc.re.abs());
    assert!((g.damping_n_s_m - kc.im / w).abs() < 1e-4 * (kc.im / w).abs().max(1.0));
}

#[test]
fn gap_sensor_noise_moves_the_identified_force_more_the_larger_it_is() {
    // Gap-sensor noise alone: the levitation loop turns it into coil current, and part of it
    // becomes magnet force at the test frequency, which the identification cannot tell from
    // the bearing's (presumably through the magnets' nonlinearity: force ∝ i², and the bottom
    // coils' 0 A floor at 350 N; not traced further). Measured at 650 rad/s, 350 N, three noise seeds: at the documented
    // 1.8e-8 m the force errors are −0.021, −0.019, −0.017 % (the ideal rig: 2e-8 %); with
    // the same sequences 4x larger, +0.470, +0.473, +0.506 %. So the noise mostly biases the
    // result, growing much faster than the noise (not a zero-mean spread), and the spread over
    // the seeds grows too.
    let w = 650.0;
    let errors = |sigma: f64| -> Vec<f64> {
        [3u64, 4, 5]
            .iter()
            .map(|&seed| {
                let r = identify(
                    ErrorValues {
                        gap_noise_rms_m: sigma,
                        noise_seed: seed,
                        ..ErrorValues::default()
                    },
                    w,
                );
                r.error.unwrap().amplitude_pct
            })
            .collect()
    };
    let stats = |e: &[f64]| {
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        (mean, sd)
    };
    let (e1, e4) = (errors(1.8e-8), errors(7.2e-8));
    let ((m1, s1), (m4, s4)) = (stats(&e1), stats(&e4));
    println!("gap noise 1.8e-8 m: force errors {e1:?} %, mean {m1:.3e} %, sd {s1:.3e} %");
    println!("gap noise 7.2e-8 m: force errors {e4:?} %, mean {m4:.3e} %, sd {s4:.3e} %");
    // The ideal rig's floor is below 1e-6 %.
    assert!(m1.abs() > 1e-3, "the noise moved nothing: {m1:e} %");
    assert!(m4.abs() > 4.0 * m1.abs(), "{m1:e} {m4:e}");
    assert!(s1 > 0.0 && s4 > 2.0 * s1, "{s1:e} {s4:e}");
}
