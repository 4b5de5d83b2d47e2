//! Physics against independent calculations: a complex frequency-domain solve of the linear
//! model, the closed form for a rotor on a motionless housing, and the statics.

use std::sync::Arc;

use alc_plant::CommandKind;
use alc_sim::profile::{Body, RigConfig};
use alc_sim::{RigModel, SimRig, Start};
use nalgebra::{Complex, DMatrix, DVector};

use crate::common::*;

/// The point transform written out again, independently of the crate's.
fn q_rows(r: [f64; 3]) -> [[f64; 6]; 3] {
    let [x, y, z] = r;
    [
        [1.0, 0.0, 0.0, 0.0, z, -y],
        [0.0, 1.0, 0.0, -z, 0.0, x],
        [0.0, 0.0, 1.0, y, -x, 0.0],
    ]
}

fn t6(r: [f64; 3]) -> DMatrix<f64> {
    let q = q_rows(r);
    DMatrix::from_fn(6, 6, |i, j| {
        if i < 3 {
            q[i][j]
        } else if i == j {
            1.0
        } else {
            0.0
        }
    })
}

fn body_blocks(b: &Body) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let m = DMatrix::from_fn(6, 6, |i, j| {
        if i < 3 {
            if i == j { b.mass_kg } else { 0.0 }
        } else if j >= 3 {
            b.inertia_kg_m2[i - 3][j - 3]
        } else {
            0.0
        }
    });
    let k = DMatrix::from_diagonal(&DVector::from_row_slice(&b.support_stiffness));
    let c = DMatrix::from_diagonal(&DVector::from_row_slice(&b.support_damping));
    (m, k, c)
}

/// Solves (−ω²M + jωC + K) U = F for the rig and returns (bearing force on the housing, housing
/// acceleration at accelerometer 0, mean relative displacement), as phasors.
fn complex_solve(
    rig: &RigConfig,
    kb3: [[f64; 3]; 3],
    cb3: [[f64; 3]; 3],
    w: f64,
    exc: Complex<f64>,
    can: Complex<f64>,
) -> (Complex<f64>, Complex<f64>, Complex<f64>) {
    let (mr, kr, cr) = body_blocks(&rig.rotor);
    let (mh, kh, ch) = body_blocks(&rig.housing);
    let mut m = DMatrix::<f64>::zeros(12, 12);
    let mut k = DMatrix::<f64>::zeros(12, 12);
    let mut c = DMatrix::<f64>::zeros(12, 12);
    m.view_mut((0, 0), (6, 6)).copy_from(&mr);
    m.view_mut((6, 6), (6, 6)).copy_from(&mh);
    k.view_mut((0, 0), (6, 6)).copy_from(&kr);
    k.view_mut((6, 6), (6, 6)).copy_from(&kh);
    c.view_mut((0, 0), (6, 6)).copy_from(&cr);
    c.view_mut((6, 6), (6, 6)).copy_from(&ch);
    // Bearing between the two attachment points (rotational terms zero in these profiles).
    let kb = DMatrix::from_fn(6, 6, |i, j| if i < 3 && j < 3 { kb3[i][j] } else { 0.0 });
    let cb = DMatrix::from_fn(6, 6, |i, j| if i < 3 && j < 3 { cb3[i][j] } else { 0.0 });
    let mut g = DMatrix::<f64>::zeros(6, 12);
    g.view_mut((0, 0), (6, 6))
        .copy_from(&(-t6(rig.bearing_on_rotor_m)));
    g.view_mut((0, 6), (6, 6))
        .copy_from(&t6(rig.bearing_on_housing_m));
    k += g.transpose() * &kb * &g;
    c += g.transpose() * &cb * &g;
    let jw = Complex::new(0.0, w);
    let z = DMatrix::from_fn(12, 12, |i, j| {
        Complex::new(k[(i, j)] - w * w * m[(i, j)], 0.0) + jw * c[(i, j)]
    });
    let mut f = DVector::<Complex<f64>>::zeros(12);
    let qe = q_rows(rig.excitation_shaker_m);
    let qc = q_rows(rig.cancellation_shaker_m);
    for j in 0..6 {
        f[j] += -exc * qe[2][j];
        f[6 + j] += can * qc[2][j];
    }
    let u = z.lu().solve(&f).expect("complex solve");
    let uc = |i: usize| u[i];
    let ub: Vec<Complex<f64>> = (0..6)
        .map(|i| (0..12).map(|j| uc(j) * g[(i, j)]).sum::<Complex<f64>>())
        .collect();
    let fb: Complex<f64> = -(0..6)
        .map(|j| (kb[(2, j)] + jw * cb[(2, j)]) * ub[j])
        .sum::<Complex<f64>>();
    let qa = q_rows(rig.accelerometers_m[0]);
    let acc: Complex<f64> = (0..6).map(|j| uc(6 + j) * qa[2][j]).sum::<Complex<f64>>() * (-w * w);
    let mut rel = Complex::new(0.0, 0.0);
    for s in 0..2 {
        let qt = q_rows(rig.rel_disp_targets_m[s]);
        let qp = q_rows(rig.rel_disp_probes_m[s]);
        for j in 0..6 {
            rel += uc(j) * qt[2][j] - uc(6 + j) * qp[2][j];
        }
    }
    (fb, acc, rel / 2.0)
}

fn rel_err(a: Complex<f64>, b: Complex<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

#[test]
fn frequency_response_matches_an_independent_complex_solve() {
    let rig = RigConfig::load(
        &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/spring-rig.toml"),
    )
    .expect("spring profile");
    let b = bearing("soft");
    let model = Arc::new(RigModel::new(rig.clone(), b.clone(), None).expect("model"));
    let (exc, can) = (phasor(350.0, 30.0), phasor(120.0, -40.0));
    for w in [120.0, 400.0, 900.0, 1700.0, 2750.0] {
        let mut r: SimRig = SimRig::new(model.clone(), "spring", Start::Levitating).expect("rig");
        send(&mut r, 1, CommandKind::SetFrequency { freq_rad_s: w });
        send(
            &mut r,
            2,
            CommandKind::Excitation {
                amplitude_n: exc.norm(),
                phase_deg: exc.arg().to_degrees(),
                static_n: 0.0,
            },
        );
        send(
            &mut r,
            3,
            CommandKind::Cancellation {
                amplitude_n: can.norm(),
                phase_deg: can.arg().to_degrees(),
            },
        );
        run(&mut r, 2.0);
        let [fb, acc, rel] = fit(&mut r, w, 0.5, |b, i| {
            [
                b.truth_bearing_force_n[i],
                b.accel_m_s2[0][i],
                0.5 * (b.rel_disp_m[0][i] + b.rel_disp_m[1][i]),
            ]
        });
        let (fb0, acc0, rel0) = complex_solve(&rig, b.stiffness_n_m, b.damping_n_s_m, w, exc, can);
        // The accelerometer reads its point's acceleration through the anti-alias filter
        // (`sensors.accel_filter`, checked against its definition in tests/it/accelerometer.rs).
        let acc0 = acc0 * model.rig.accel_filter.response(w, model.rig.dt_s());
        for (name, sim, exact) in [
            ("bearing force", fb, fb0),
            ("housing accel", acc, acc0),
            ("relative displacement", rel, rel0),
        ] {
            let e = rel_err(sim, exact);
            assert!(
                e < 1e-6,
                "{name} at {w} rad/s: sim {sim} exact {exact} rel err {e:.2e}"
            );
        }
    }
}

/// H(ω) = (k + jωc) / (k + jωc − m_r ω²): bearing force per excitation on a motionless housing.
fn held_gain(k: f64, c: f64, m: f64, w: f64) -> Complex<f64> {
    let num = Complex::new(k, w * c);
    num / (num - m * w * w)
}

#[test]
fn closed_form_cancellation_holds_the_levitated_housing_still() {
    for name in ["soft", "stiff"] {
        let model = model(name);
        let (k, c) = (model.bearing.kzz_n_m(), model.bearing.czz_n_s_m());
        let mr = model.rig.rotor.mass_kg;
        let limit = model.rig.shaker_force_limit_n;
        for w in THESIS_FREQS {
            let h = held_gain(k, c, mr, w);
            let Some(amp) = [350.0, 50.0].into_iter().find(|a| a * h.norm() <= limit) else {
                continue;
            };
            let accel_at = |cancel: bool| {
                let mut r: SimRig =
                    SimRig::new(model.clone(), "held", Start::Levitating).expect("rig");
                send(&mut r, 1, CommandKind::SetFrequency { freq_rad_s: w });
                send(
                    &mut r,
                    2,
                    CommandKind::Excitation {
                        amplitude_n: amp,
                        phase_deg: 0.0,
                        static_n: model.rig.design_preload_n,
                    },
                );
                if cancel {
                    // F_b = −A H, so the cancellation is +A H.
                    let f = h * amp;
                    send(
                        &mut r,
                        3,
                        CommandKind::Cancellation {
                            amplitude_n: f.norm(),
                            phase_deg: f.arg().to_degrees(),
                        },
                    );
                }
                run(&mut r, 6.0);
                let [a] = fit(&mut r, w, 1.0, |b, i| [b.truth_housing_accel_m_s2[i]]);
                a.norm()
            };
            let free = accel_at(false);
            let held = accel_at(true);
            assert!(
                held < 1e-6 * free,
                "{name} at {w} rad/s, {amp} N: held {held:.3e} vs free {free:.3e} m/s2"
            );
        }
    }
}

#[test]
fn the_rig_starts_at_the_static_equilibrium() {
    for name in ["soft", "stiff"] {
        let mut r = rig(name);
        let m = r.model().clone();
        let b = run(&mut r, 0.01);
        let g0 = m.rig.magnets.nominal_gap_m;
        for i in 0..4 {
            assert!(
                (b.gap_m[i][0] - g0).abs() < 1e-12,
                "gap {i} {}",
                b.gap_m[i][0]
            );
            assert!((b.coil_current_a[2 * i][0] - m.bias_top_a).abs() < 1e-9);
            assert!((b.coil_current_a[2 * i + 1][0] - m.bias_bottom_a).abs() < 1e-9);
        }
        let load = m.rig.rotor.mass_kg * m.rig.gravity_m_s2 + m.rig.design_preload_n;
        let deflection = r.state(8) - r.state(2);
        assert!(
            (deflection - load / m.bearing.kzz_n_m()).abs() < 1e-12 * 1e3,
            "{deflection}"
        );
        // The bearing force on the housing is the rotor's weight plus the preload, downwards.
        assert!(
            (b.truth_bearing_force_n[0] + load).abs() < 1e-6,
            "{}",
            b.truth_bearing_force_n[0]
        );
        // Nothing moves.
        let b2 = run(&mut r, 0.5);
        assert!(b2.accel_m_s2[0].iter().all(|a| a.abs() < 1e-9));
    }
}
