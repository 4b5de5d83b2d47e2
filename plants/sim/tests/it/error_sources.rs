//! The error sources added in issue 16, each against the amount its physics predicts: the load
//! cells, the gap sensors' noise, the amplifiers' bandwidth, the actuators' z offset and the
//! geometric gap-sensor tilt. The error values are set explicitly (`CommandKind::ErrorValues`),
//! each source alone on an otherwise ideal rig.

use std::path::Path;

use alc_plant::{CommandKind, ErrorValues, Plant, SampleBlock};
use alc_sim::profile::{ErrorModel, GapTiltModel};
use alc_sim::sensors::{gap_sensor, tilted_axis};
use alc_sim::stability::closed_loop_poles_with;
use alc_sim::{SimRig, Start};
use nalgebra::{Complex, Rotation3, Vector3};

use crate::common::*;

/// A levitated soft rig with errors `e`, shaking at `w` with both shakers on.
fn shaking_rig(e: ErrorValues, w: f64) -> SimRig {
    let mut r = rig("soft");
    send(&mut r, 1, CommandKind::ErrorValues { values: e });
    send(&mut r, 2, CommandKind::SetFrequency { freq_rad_s: w });
    send(
        &mut r,
        3,
        CommandKind::Excitation {
            amplitude_n: 120.0,
            phase_deg: 20.0,
            static_n: 175.0,
        },
    );
    send(
        &mut r,
        4,
        CommandKind::Cancellation {
            amplitude_n: 80.0,
            phase_deg: -135.0,
        },
    );
    run(&mut r, 0.3);
    r
}

#[test]
fn a_load_cell_reports_its_gain_times_the_applied_force_lagging_by_its_phase() {
    let w = 650.0;
    let fit_forces = |e: ErrorValues| {
        let mut r = shaking_rig(e, w);
        fit(&mut r, w, 0.5, |b, i| {
            [
                b.shaker_force_n[alc_plant::EXCITATION][i],
                b.shaker_force_n[alc_plant::CANCELLATION][i],
            ]
        })
    };
    let ideal = fit_forces(ErrorValues::default());
    // The ideal cells read the commanded phasors.
    assert!(
        (ideal[0] - phasor(120.0, 20.0)).norm() < 1e-9,
        "{}",
        ideal[0]
    );
    assert!(
        (ideal[1] - phasor(80.0, -135.0)).norm() < 1e-9,
        "{}",
        ideal[1]
    );
    let e = ErrorValues {
        load_cell_gain: [-0.02, 0.01],
        load_cell_phase_lag_deg: [0.5, 1.0],
        ..ErrorValues::default()
    };
    let got = fit_forces(e);
    for k in 0..2 {
        // Reported = (1 + gain) e^{−jφ} × applied.
        let predicted = ideal[k]
            * (1.0 + e.load_cell_gain[k])
            * Complex::from_polar(1.0, -e.load_cell_phase_lag_deg[k].to_radians());
        let rel = (got[k] - predicted).norm() / predicted.norm();
        println!(
            "load cell {k}: |F| ratio {:.6} (predicted {:.6}), phase shift {:.6} deg (predicted {:.6})",
            got[k].norm() / ideal[k].norm(),
            1.0 + e.load_cell_gain[k],
            (got[k] / ideal[k]).arg().to_degrees(),
            -e.load_cell_phase_lag_deg[k]
        );
        assert!(
            rel < 1e-9,
            "channel {k}: {} vs {predicted} ({rel:e})",
            got[k]
        );
    }
}

#[test]
fn a_shaker_force_gain_is_read_by_its_load_cell() {
    // The shaker applies 1 % more than commanded; the load cell reads what it applies.
    let w = 650.0;
    let e = ErrorValues {
        shaker_force_gain: [0.0, 0.01],
        ..ErrorValues::default()
    };
    let mut r = shaking_rig(e, w);
    let [f] = fit(&mut r, w, 0.5, |b, i| {
        [b.shaker_force_n[alc_plant::CANCELLATION][i]]
    });
    let want = phasor(80.0 * 1.01, -135.0);
    assert!((f - want).norm() < 1e-9, "{f} vs {want}");
}

/// The mean of the picked channels over `seconds` of blocks.
fn mean_of<const N: usize>(
    r: &mut SimRig,
    seconds: f64,
    pick: impl Fn(&SampleBlock, usize) -> [f64; N],
) -> [f64; N] {
    let blocks = collect(r, seconds);
    let n = (blocks.len() * alc_plant::BLOCK_LEN) as f64;
    let mut s = [0.0; N];
    for b in &blocks {
        for i in 0..alc_plant::BLOCK_LEN {
            for (acc, v) in s.iter_mut().zip(pick(b, i)) {
                *acc += v;
            }
        }
    }
    s.map(|x| x / n)
}

fn collect(r: &mut SimRig, seconds: f64) -> Vec<SampleBlock> {
    let n = (seconds * 100.0).round() as usize;
    (0..n)
        .map(|_| {
            let mut b = SampleBlock::empty();
            r.next_block(&mut b, std::time::Duration::ZERO)
                .expect("block");
            b
        })
        .collect()
}

#[test]
fn gap_noise_has_its_rms_on_a_still_housing_and_drives_the_levitated_housing_in_proportion() {
    // Landed, the housing rests on its bars: each gap channel is a constant plus the noise, so
    // its sample RMS about its mean is the set noise (20 000 samples: the RMS's relative
    // standard deviation is 1/sqrt(2 N) = 0.5 %).
    let sigma = 1.8e-8;
    let mut e = ErrorValues {
        gap_noise_rms_m: sigma,
        noise_seed: 11,
        ..ErrorValues::default()
    };
    let mut r: SimRig = SimRig::new(model("soft"), "t", Start::Landed).unwrap();
    send(&mut r, 1, CommandKind::ErrorValues { values: e });
    let blocks = collect(&mut r, 2.0);
    for g in 0..4 {
        let v: Vec<f64> = blocks
            .iter()
            .flat_map(|b| b.gap_m[g].iter().copied())
            .collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let rms = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        println!("gap {g}: RMS about the mean {rms:.4e} m (set {sigma:.4e} m)");
        assert!((rms / sigma - 1.0).abs() < 0.03, "gap {g}: {rms:e}");
    }
    // Levitated, the loop feeds the noise into the magnets: the housing's noise-driven motion
    // (the truth acceleration against the noiseless rig's, same noise sequence) is linear in
    // the noise, so doubling the noise doubles it.
    let w = 650.0;
    let deviation = |e: ErrorValues| {
        let mut a = shaking_rig(ErrorValues::default(), w);
        let mut b = shaking_rig(e, w);
        let (xa, xb) = (collect(&mut a, 0.5), collect(&mut b, 0.5));
        let sq: f64 = xa
            .iter()
            .zip(&xb)
            .flat_map(|(p, q)| {
                p.truth_housing_accel_m_s2
                    .iter()
                    .zip(&q.truth_housing_accel_m_s2)
                    .map(|(u, v)| (u - v).powi(2))
            })
            .sum();
        (sq / (xa.len() * alc_plant::BLOCK_LEN) as f64).sqrt()
    };
    let d1 = deviation(e);
    e.gap_noise_rms_m = 2.0 * sigma;
    let d2 = deviation(e);
    println!("noise-driven housing acceleration: {d1:.4e} m/s2 at {sigma:e} m, {d2:.4e} at twice");
    assert!(d1 > 0.0);
    assert!((d2 / d1 - 2.0).abs() < 1e-3, "{d1:e} {d2:e}");
}

#[test]
fn the_amplifiers_follow_the_drawn_first_order_bandwidth() {
    let m = model("soft");
    let bw = m.rig.magnets.amplifier_bandwidth_rad_s;
    let dt = m.rig.dt_s();
    for err in [-0.2, 0.0, 0.2] {
        let e = ErrorValues {
            amplifier_bandwidth_error: err,
            ..ErrorValues::default()
        };
        let mut c = m.controllers_with(0.0, 1.0, &e);
        // A 0.1 A step (below the slew limit's 2 A a step): the output after n samples is
        // 1 − exp(−ω_a (1 + err) n dt) of it, the zero-order-hold first-order lag.
        for n in 1..=20 {
            let (out, slewed) = c.amp[0].step(0.1);
            let want = 0.1 * (1.0 - (-bw * (1.0 + err) * n as f64 * dt).exp());
            assert!(!slewed);
            assert!(
                (out - want).abs() < 1e-15,
                "err {err} n {n}: {out} vs {want}"
            );
        }
    }
}

#[test]
fn levitation_stays_stable_at_the_amplifier_bandwidths_range_edges() {
    // The pre-flight designs each frequency's notch for the profile's amplifiers; a run's
    // amplifiers differ. Over the real-rig range (x0.8 to x1.2) every pole of the linearized
    // loop still decays at all nine frequencies; the 0.5 1/s margin holds from x0.9 up, and at
    // x0.8 the 1280 rad/s loop (notch depth 0.5) decays at 0.25 1/s (1.2 1/s at x1.2, 0.83
    // at x1): slower ringing, no instability.
    let m = model("soft");
    let margin = m.rig.control.stability_margin_1_s;
    let profile = ErrorModel::load(&profiles().join("errors/real-rig.toml")).unwrap();
    let (low, high) = (
        profile.amplifier_bandwidth.low,
        profile.amplifier_bandwidth.high,
    );
    for factor in [low, 0.9, high] {
        let e = ErrorValues {
            amplifier_bandwidth_error: factor - 1.0,
            ..ErrorValues::default()
        };
        for w in THESIS_FREQS {
            let depth = m.notch_for(w).unwrap().depth;
            let poles = closed_loop_poles_with(&m, w, depth, &e).unwrap();
            let slowest = poles
                .iter()
                .map(|p| p.decay_1_s)
                .fold(f64::INFINITY, f64::min);
            println!("bandwidth x{factor} at {w} rad/s: slowest decay {slowest:.3} 1/s");
            assert!(
                slowest > 0.2,
                "bandwidth x{factor} at {w} rad/s: {slowest} 1/s"
            );
            if factor >= 0.9 {
                assert!(
                    slowest >= margin,
                    "bandwidth x{factor} at {w} rad/s: {slowest} 1/s"
                );
            }
        }
        // And the simulated rig levitates: 0.3 s after both shakers start at 650 rad/s, the
        // gaps read the nominal gap on average within 0.1 µm (43 nm at x0.8: still settling).
        let mut r = shaking_rig(e, 650.0);
        let g: [f64; 4] = mean_of(&mut r, 0.5, |b, i| std::array::from_fn(|k| b.gap_m[k][i]));
        let g0 = m.rig.magnets.nominal_gap_m;
        let mean = g.iter().sum::<f64>() / 4.0;
        assert!(
            (mean - g0).abs() < 1e-7,
            "bandwidth x{factor}: mean gap {mean:e}"
        );
    }
}

#[test]
fn an_actuator_z_offset_shifts_the_air_gaps_and_currents_as_the_force_law_predicts() {
    let m = model("soft");
    let g0 = m.rig.magnets.nominal_gap_m;
    // The rig at rest, levitating with its design preload: the housing's state and the coil
    // currents of the first sample.
    let at_rest = |e: ErrorValues| {
        let mut r = rig("soft");
        send(&mut r, 1, CommandKind::ErrorValues { values: e });
        let hq: [f64; 6] = std::array::from_fn(|i| r.state(6 + i));
        let b = collect(&mut r, 0.01);
        (
            hq,
            std::array::from_fn::<f64, 8, _>(|k| b[0].coil_current_a[k][0]),
        )
    };
    let (hq0, cur0) = at_rest(ErrorValues::default());
    for offset in [4e-5, -6e-5] {
        // The same offset at every pair: the four pairs keep their nominal (equal) shares of the
        // load, and one control current common to the four, which lies in the loops' rigid-body
        // subspace, restores them. (Different offsets per pair shift the shares within the twist
        // pattern, which the loops' twist projection leaves to the statics.)
        let dz = [offset; 4];
        let (hq, cur) = at_rest(ErrorValues {
            actuator_offset_z_m: dz,
            ..ErrorValues::default()
        });
        // The gap sensors do not see the offset: the housing is held where it was.
        for j in 0..6 {
            assert!(
                (hq[j] - hq0[j]).abs() < 1e-6 * g0,
                "housing q[{j}]: {} vs {}",
                hq[j],
                hq0[j]
            );
        }
        let force = |g: f64, i: f64| m.table.force_n(g, i).0;
        for p in 0..4 {
            let a = m.rig.actuators_m[p];
            let z = hq0[2] + a[1] * hq0[3] - a[0] * hq0[4];
            // The pair's net force at rest, nominal gaps g0 ∓ z.
            let f0 = force(g0 - z, cur0[2 * p]) - force(g0 + z, cur0[2 * p + 1]);
            // With the pole faces δ higher, the top gap is g0 + δ − z and the bottom g0 − δ + z; the
            // controllers move the control current i_c (top bias + i_c, bottom bias − i_c) until
            // the pair's force is its nominal share again: solve for i_c by bisection.
            let top = g0 + dz[p] - z;
            let bot = g0 - dz[p] + z;
            let net = |ic: f64| force(top, m.bias_top_a + ic) - force(bot, m.bias_bottom_a - ic);
            let (mut lo, mut hi) = (-1.5, 1.5);
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if net(mid) < f0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let ic = 0.5 * (lo + hi);
            let (want_top, want_bot) = (m.bias_top_a + ic, m.bias_bottom_a - ic);
            let nominal_ic = cur0[2 * p] - m.bias_top_a;
            println!(
                "pair {p}: offset {:+.0} um, gaps {:.1}/{:.1} um, control current {:+.4} A (nominal {:+.4} A), predicted {:+.4} A, got top {:.4} A bottom {:.4} A",
                dz[p] * 1e6,
                top * 1e6,
                bot * 1e6,
                ic,
                nominal_ic,
                ic,
                cur[2 * p],
                cur[2 * p + 1]
            );
            // A 40 µm offset moves the control current by about 0.2 A; the prediction holds to
            // the Newton solve's tolerance.
            assert!(
                (ic - nominal_ic).abs() > 0.05,
                "pair {p}: the offset moved nothing"
            );
            assert!(
                (cur[2 * p] - want_top).abs() < 1e-6,
                "pair {p} top {} vs {want_top}",
                cur[2 * p]
            );
            assert!(
                (cur[2 * p + 1] - want_bot).abs() < 1e-6,
                "pair {p} bottom {} vs {want_bot}",
                cur[2 * p + 1]
            );
        }
    }
}

/// The exact distance along the tilted axis `n` from the probe `P = r − g0 ẑ` to the flange
/// plane of the housing displaced by `u` (`R` from the rotation vector (α, β, γ), `t` = (x, y, z)).
fn exact_gap(r: [f64; 3], g0: f64, n: [f64; 3], u: [f64; 6]) -> f64 {
    let rot = Rotation3::new(Vector3::new(u[3], u[4], u[5]));
    let r = Vector3::from(r);
    let p = r - Vector3::new(0.0, 0.0, g0);
    let m = rot * Vector3::z();
    let on_plane = rot * r + Vector3::new(u[0], u[1], u[2]);
    m.dot(&(on_plane - p)) / m.dot(&Vector3::from(n))
}

#[test]
fn the_geometric_gap_tilt_matches_the_closed_form_distance_to_the_rotated_flange() {
    let g0 = 5e-4;
    let r = [-0.044, -0.136, -0.0133];
    let mut e = ErrorValues::default();
    e.gap_tilt_alpha_rad[0] = 3f64.to_radians();
    e.gap_tilt_beta_rad[0] = -2f64.to_radians();
    e.gap_gain[0] = 0.002;
    e.gap_offset_m[0] = 1e-5;
    let n = tilted_axis(e.gap_tilt_alpha_rad[0], e.gap_tilt_beta_rad[0]);
    let read = |e: &ErrorValues, u: [f64; 6]| {
        let (row, c) = gap_sensor(r, g0, e, 0);
        c + row.iter().zip(u).map(|(a, b)| a * b).sum::<f64>()
    };
    let mut geo = e;
    geo.gap_tilt_geometric = 1.0;
    let exact = |u: [f64; 6]| (1.0 + e.gap_gain[0]) * exact_gap(r, g0, n, u) + e.gap_offset_m[0];
    // Motions of the size the levitated housing makes (µm, 10 µrad): the linearized reading is
    // the exact one to second order, within |rotation| (|translation| + |rotation| |r|).
    let motions = [
        [0.0; 6],
        [0.0, 0.0, 2e-6, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1e-5, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, -1e-5, 0.0],
        [3e-6, -2e-6, 1e-6, 1e-5, 1e-5, 1e-5],
    ];
    for u in motions {
        let (lin, ex) = (read(&geo, u), exact(u));
        let rot = (u[3] * u[3] + u[4] * u[4] + u[5] * u[5]).sqrt();
        let tr = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        let bound = 2.0 * rot * (tr + rot * 0.15) + 1e-18;
        assert!((lin - ex).abs() < bound, "{u:?}: {lin:e} vs exact {ex:e}");
    }
    // The rotation coupling: the geometric reading's α and β slopes are the closed form's
    // (a central difference of the exact distance), and differ from the gain model's by the
    // lever g0 tan(tilt) of the spot where the axis meets the flange.
    let h = 1e-7;
    for (j, name) in [(3, "alpha"), (4, "beta")] {
        let mut up = [0.0; 6];
        up[j] = h;
        let mut um = [0.0; 6];
        um[j] = -h;
        let slope = (exact(up) - exact(um)) / (2.0 * h);
        let (geo_row, _) = gap_sensor(r, g0, &geo, 0);
        let (gain_row, _) = gap_sensor(r, g0, &e, 0);
        let lever = (1.0 + e.gap_gain[0]) * g0 / (n[2] * n[2]);
        let extra = if j == 3 { lever * n[1] } else { -lever * n[0] };
        println!(
            "{name}: exact slope {slope:.9e} m/rad, geometric {:.9e}, gain model {:.9e}, difference {:.3e} (predicted {extra:.3e})",
            geo_row[j],
            gain_row[j],
            geo_row[j] - gain_row[j]
        );
        assert!(
            (geo_row[j] - slope).abs() < 1e-10,
            "{name}: {} vs {slope}",
            geo_row[j]
        );
        assert!((geo_row[j] - gain_row[j] - extra).abs() < 1e-15);
        assert!(
            extra.abs() > 1e-6,
            "{name}: the geometric model adds nothing"
        );
    }
}

#[test]
fn a_rig_with_the_geometric_tilt_levitates_and_reads_the_rotation_coupling() {
    // The realization of the real-rig profile, which has the geometric tilt and every added
    // source: the rig levitates, and its sensors read as the geometric model says.
    let profile = ErrorModel::load(&profiles().join("errors/real-rig.toml")).unwrap();
    assert_eq!(profile.gap_tilt_model, GapTiltModel::Geometric);
    let e = profile.sample(5);
    assert_eq!(e.gap_tilt_geometric, 1.0);
    let mut r = shaking_rig(e, 650.0);
    let g: [f64; 4] = mean_of(&mut r, 0.5, |b, i| std::array::from_fn(|k| b.gap_m[k][i]));
    let g0 = model("soft").rig.magnets.nominal_gap_m;
    let mean = g.iter().sum::<f64>() / 4.0;
    // The offsets (±0.1 mm) stay in the readings; the loop holds their rigid-body mean.
    let offsets = e.gap_offset_m.iter().sum::<f64>() / 4.0;
    assert!(
        mean.is_finite() && (mean - g0).abs() < 0.2e-3 + offsets.abs(),
        "{mean:e}"
    );
    assert!(r.levitating());
}

#[test]
fn the_added_sources_leave_every_table2_draw_as_it_was() {
    // Same seed, Table 2 alone and with every added source: the Table 2 values and the noise
    // seed are the same bits; the added sources are drawn within their ranges.
    let table2 = error_model();
    let real = ErrorModel::load(&profiles().join("errors/real-rig.toml")).unwrap();
    for seed in [0, 1, 42, u64::MAX] {
        let a = table2.sample(seed);
        let b = real.sample(seed);
        let old_fields = |e: &ErrorValues| ErrorValues {
            load_cell_gain: [0.0; 2],
            load_cell_phase_lag_deg: [0.0; 2],
            amplifier_bandwidth_error: 0.0,
            actuator_offset_z_m: [0.0; 4],
            gap_tilt_geometric: 0.0,
            gap_noise_rms_m: 0.0,
            ..*e
        };
        assert_eq!(old_fields(&a), old_fields(&b), "seed {seed}");
        assert_eq!(a.load_cell_gain, [0.0; 2]);
        assert_eq!(a.amplifier_bandwidth_error, 0.0);
        for k in 0..2 {
            assert!(b.load_cell_gain[k].abs() <= 0.01);
            assert!(b.load_cell_phase_lag_deg[k].abs() <= 1.0);
        }
        assert!(b.amplifier_bandwidth_error.abs() <= 0.2);
        assert!(b.actuator_offset_z_m.iter().all(|z| z.abs() <= 1e-4));
        assert!(b.actuator_offset_z_m.iter().any(|z| *z != 0.0));
    }
}

#[test]
fn an_unknown_tilt_model_and_a_bad_load_cell_phase_are_refused_by_key() {
    let base = std::fs::read_to_string(profiles().join("errors/thesis-table2.toml")).unwrap();
    let path = Path::new("bad.toml");
    let tilt = base.replace("# tilt_model = \"geometric\"", "tilt_model = \"cosine\"");
    let err = ErrorModel::from_toml_str(&tilt, path)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("gap_sensor.tilt_model") && err.contains("'cosine'"),
        "{err}"
    );
    let phase = format!("{base}\n[load_cell]\nphase_lag_deg = [-95.0, 1.0]\n");
    let err = ErrorModel::from_toml_str(&phase, path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("load_cell.phase_lag_deg"), "{err}");
    let amp = format!("{base}\n[amplifier]\nbandwidth = [0.0, 1.2]\n");
    let err = ErrorModel::from_toml_str(&amp, path)
        .unwrap_err()
        .to_string();
    assert!(err.contains("amplifier.bandwidth"), "{err}");
    // Absent keys are ideal.
    let ideal = ErrorModel::from_toml_str(&base, path).unwrap();
    assert_eq!(ideal.gap_tilt_model, GapTiltModel::Gain);
    assert_eq!(
        (ideal.load_cell_gain.low, ideal.load_cell_gain.high),
        (1.0, 1.0)
    );
}
