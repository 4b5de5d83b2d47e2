//! Touchdown, determinism, error sources and profile rejections.

use std::path::PathBuf;
use std::sync::Arc;

use alc_plant::{CommandKind, ErrorValues, SampleBlock, StatusFlags};
use alc_sim::profile::{Rejection, RigConfig};
use alc_sim::{RigModel, SimRig, Start};

use crate::common::*;

fn flags_over(r: &mut SimRig, seconds: f64) -> (StatusFlags, SampleBlock) {
    let mut all = StatusFlags::default();
    let mut last = SampleBlock::empty();
    for _ in 0..(seconds * 100.0) as usize {
        last = run(r, 0.01);
        all.set(last.header.flags.0);
    }
    (all, last)
}

#[test]
fn without_levitation_the_housing_lands_and_levitating_lifts_it_off() {
    let mut r = rig("soft");
    let m = r.model().clone();
    let clr = m.rig.touchdown.clearance_m;
    let g0 = m.rig.magnets.nominal_gap_m;
    send(&mut r, 1, CommandKind::Levitate { on: false });
    let (flags, b) = flags_over(&mut r, 0.5);
    assert!(flags.has(StatusFlags::TOUCHDOWN));
    assert!(
        b.header.flags.has(StatusFlags::TOUCHDOWN) && !b.header.flags.has(StatusFlags::LEVITATING)
    );
    // Resting on the bars: every lower gap a little below the clearance, no coil current.
    for i in 0..4 {
        let g = b.gap_m[i][99];
        assert!(g < clr && g > clr - 5e-5, "gap {i} {g}");
        assert_eq!(b.coil_current_a[2 * i][99], 0.0);
    }
    send(&mut r, 2, CommandKind::Levitate { on: true });
    let (_, b) = flags_over(&mut r, 3.0);
    assert!(
        !b.header.flags.has(StatusFlags::TOUCHDOWN) && b.header.flags.has(StatusFlags::LEVITATING)
    );
    for i in 0..4 {
        assert!(
            (b.gap_m[i][99] - g0).abs() < 1e-7,
            "gap {i} {}",
            b.gap_m[i][99]
        );
    }
    // And it has settled: the housing no longer moves.
    let b = run(&mut r, 0.01);
    assert!(
        b.accel_m_s2[0].iter().all(|a| a.abs() < 1e-3),
        "{:?}",
        &b.accel_m_s2[0][..4]
    );
}

#[test]
fn a_rig_started_landed_rests_on_the_bars() {
    let mut r: SimRig = SimRig::new(model("stiff"), "t", Start::Landed).unwrap();
    let b = run(&mut r, 0.2);
    assert!(b.header.flags.has(StatusFlags::TOUCHDOWN));
    assert!(b.accel_m_s2[0].iter().all(|a| a.abs() < 1e-6));
}

#[test]
fn the_same_seed_gives_bit_identical_samples() {
    let go = |seed| {
        let mut r = rig("soft");
        send(&mut r, 1, CommandKind::ErrorSeed { seed });
        send(&mut r, 2, CommandKind::SetFrequency { freq_rad_s: 440.0 });
        send(
            &mut r,
            3,
            CommandKind::Excitation {
                amplitude_n: 350.0,
                phase_deg: 10.0,
                static_n: 175.0,
            },
        );
        (0..50).map(|_| run(&mut r, 0.01)).collect::<Vec<_>>()
    };
    let (a, b, c) = (go(5), go(5), go(6));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
    }
    assert_ne!(format!("{:?}", a[49]), format!("{:?}", c[49]));
}

/// Two rigs, ideal and with one error, fed the same commands; returns their blocks.
fn with_error(
    start: Start,
    set: impl Fn(&mut ErrorValues),
) -> (Vec<SampleBlock>, Vec<SampleBlock>) {
    with_errors(start, |_| {}, set)
}

/// As [`with_error`], both rigs starting from the base errors `base`.
fn with_errors(
    start: Start,
    base: impl Fn(&mut ErrorValues),
    set: impl Fn(&mut ErrorValues),
) -> (Vec<SampleBlock>, Vec<SampleBlock>) {
    let go = |errors: ErrorValues| {
        let mut r: SimRig = SimRig::new(model("soft"), "t", start).unwrap();
        send(&mut r, 1, CommandKind::ErrorValues { values: errors });
        send(&mut r, 2, CommandKind::SetFrequency { freq_rad_s: 650.0 });
        if start == Start::Levitating {
            send(
                &mut r,
                3,
                CommandKind::Excitation {
                    amplitude_n: 200.0,
                    phase_deg: 0.0,
                    static_n: 175.0,
                },
            );
        }
        (0..30).map(|_| run(&mut r, 0.01)).collect::<Vec<_>>()
    };
    let mut b = ErrorValues::default();
    base(&mut b);
    let mut e = b;
    set(&mut e);
    (go(b), go(e))
}

/// Names of the channel groups that differ between the two runs.
fn differing(a: &[SampleBlock], b: &[SampleBlock]) -> Vec<String> {
    let mut out = Vec::new();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in a.iter().zip(b) {
        let groups: Vec<(String, Vec<u64>, Vec<u64>)> = (0..4)
            .map(|i| {
                (
                    format!("accel{i}"),
                    bits(&x.accel_m_s2[i]),
                    bits(&y.accel_m_s2[i]),
                )
            })
            .chain((0..4).map(|i| (format!("gap{i}"), bits(&x.gap_m[i]), bits(&y.gap_m[i]))))
            .chain((0..8).map(|i| {
                (
                    format!("coil{i}"),
                    bits(&x.coil_current_a[i]),
                    bits(&y.coil_current_a[i]),
                )
            }))
            .chain((0..2).map(|i| {
                (
                    format!("rel{i}"),
                    bits(&x.rel_disp_m[i]),
                    bits(&y.rel_disp_m[i]),
                )
            }))
            .chain((0..2).map(|i| {
                (
                    format!("shaker{i}"),
                    bits(&x.shaker_force_n[i]),
                    bits(&y.shaker_force_n[i]),
                )
            }))
            .chain([(
                "truth_force".to_string(),
                bits(&x.truth_bearing_force_n),
                bits(&y.truth_bearing_force_n),
            )])
            .chain([(
                "truth_accel".to_string(),
                bits(&x.truth_housing_accel_m_s2),
                bits(&y.truth_housing_accel_m_s2),
            )])
            .collect();
        for (name, p, q) in groups {
            if p != q && !out.contains(&name) {
                out.push(name);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn each_open_loop_sensor_error_changes_only_its_reading() {
    type Set = fn(&mut ErrorValues);
    let cases: Vec<(&str, Set, Vec<&str>)> = vec![
        ("accel gain", |e| e.accel_gain = 0.03, vec!["accel0"]),
        (
            "accel phase lag",
            |e| e.accel_phase_lag_deg = 1.5,
            vec!["accel0"],
        ),
        (
            "accel noise",
            |e| {
                e.accel_noise_rms_m_s2 = 0.005;
                e.noise_seed = 3
            },
            vec!["accel0"],
        ),
        (
            "accel crosstalk x",
            |e| e.accel_crosstalk_x = 0.04,
            vec!["accel0"],
        ),
        (
            "accel crosstalk y",
            |e| e.accel_crosstalk_y = -0.04,
            vec!["accel0"],
        ),
        (
            "accel tilt alpha",
            |e| e.accel_tilt_alpha_rad = 0.05,
            vec!["accel0"],
        ),
        (
            "accel tilt beta",
            |e| e.accel_tilt_beta_rad = -0.05,
            vec!["accel0"],
        ),
        (
            "rel disp gain",
            |e| e.rel_disp_gain[1] = 0.002,
            vec!["rel1"],
        ),
        (
            "rel disp noise",
            |e| {
                e.rel_disp_noise_rms_m = 1e-8;
                e.noise_seed = 3
            },
            vec!["rel0", "rel1"],
        ),
        // The shaker applies another force than it was told, and its load cell reports the
        // force applied (issue 16: a load cell between each shaker and its body).
        (
            "shaker force gain",
            |e| e.shaker_force_gain[0] = 0.01,
            vec![
                "accel0",
                "rel0",
                "rel1",
                "shaker0",
                "truth_accel",
                "truth_force",
            ],
        ),
    ];
    for (name, set, expect) in cases {
        // An actuator offset in both rigs makes the housing rock, so there is lateral motion for
        // the cross-talk and tilt to read.
        let (a, b) = with_errors(Start::Levitating, |e| e.actuator_offset_y_m[0] = 1e-4, set);
        // The levitated rig reacts to a changed applied force through its loop too.
        let mut got = differing(&a, &b);
        if name == "shaker force gain" {
            got.retain(|g| !g.starts_with("gap") && !g.starts_with("coil"));
        }
        assert_eq!(got, expect, "{name}");
    }
}

#[test]
fn each_gap_sensor_error_changes_only_its_reading_while_landed() {
    type Set = fn(&mut ErrorValues);
    let cases: Vec<(&str, Set)> = vec![
        ("gap gain", |e| e.gap_gain[1] = 0.003),
        ("gap offset", |e| e.gap_offset_m[1] = 1e-4),
        ("gap tilt alpha", |e| e.gap_tilt_alpha_rad[1] = 0.05),
        ("gap tilt beta", |e| e.gap_tilt_beta_rad[1] = 0.05),
    ];
    for (name, set) in cases {
        let (a, b) = with_error(Start::Landed, set);
        // Landed, the loop is open: only sensor B's reading may change. Tilt changes the
        // reading only through the cosine of the tilt here (no lateral motion).
        assert_eq!(differing(&a, &b), vec!["gap1"], "{name}");
    }
    let (a, b) = with_error(Start::Landed, |e| {
        e.gap_noise_rms_m = 1e-8;
        e.noise_seed = 9
    });
    assert_eq!(differing(&a, &b), vec!["gap0", "gap1", "gap2", "gap3"]);
}

#[test]
fn an_actuator_offset_moves_where_its_force_acts() {
    // Levitating, an offset of pair A's force point tilts the housing's moment balance: the
    // controllers answer with different currents, and nothing reads differently at rest except
    // the coils (the housing is held at the same readings).
    let (a, b) = with_error(Start::Levitating, |e| e.actuator_offset_x_m[0] = 1e-4);
    let d = differing(&a, &b);
    assert!(d.iter().any(|g| g.starts_with("coil")), "{d:?}");
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/invalid")
        .join(name)
}

fn rejection(name: &str) -> String {
    let path = fixture(name);
    match RigConfig::load(&path) {
        Err(e) => e.to_string(),
        Ok(rig) => match RigModel::new(rig, bearing("soft"), None) {
            Err(e) => e.to_string(),
            Ok(m) => {
                let m = Arc::new(m);
                THESIS_FREQS
                    .iter()
                    .find_map(|w| m.notch_for(*w).err())
                    .map(|e| e.to_string())
                    .unwrap_or_else(|| panic!("{name} was accepted"))
            }
        },
    }
}

#[test]
fn bad_profiles_are_refused_naming_the_file_the_key_and_the_reason() {
    let cases = [
        ("unknown-key.toml", "mas_kg", "unknown field"),
        ("missing-key.toml", "mass_kg", "missing field"),
        ("negative-mass.toml", "rotor.mass_kg", "greater than zero"),
        ("non-finite.toml", "control.kd_a_s_m", "not a finite number"),
        (
            "unstable-notch.toml",
            "control.notch_depth",
            "not stable enough",
        ),
        (
            "table-too-small.toml",
            "magnets.table_gap_min_m",
            "too small for the operating range",
        ),
    ];
    for (file, key, reason) in cases {
        let msg = rejection(file);
        assert!(msg.contains(file), "{file}: {msg}");
        assert!(msg.contains(key), "{file}: no key '{key}' in: {msg}");
        assert!(
            msg.contains(reason),
            "{file}: no reason '{reason}' in: {msg}"
        );
    }
}

#[test]
fn every_shipped_profile_loads_and_levitates_at_every_thesis_frequency() {
    for b in ["soft", "stiff"] {
        let m = model(b);
        for w in THESIS_FREQS {
            let c = m.notch_for(w).unwrap();
            assert!(
                c.slowest_decay_1_s >= m.rig.control.stability_margin_1_s,
                "{b} {w}: {c:?}"
            );
            let mut r =
                SimRig::<alc_sim::model::BlockStepper>::new(m.clone(), "t", Start::Levitating)
                    .unwrap();
            send(&mut r, 1, CommandKind::SetFrequency { freq_rad_s: w });
            send(
                &mut r,
                2,
                CommandKind::Excitation {
                    amplitude_n: 50.0,
                    phase_deg: 0.0,
                    static_n: 175.0,
                },
            );
            let (flags, _) = flags_over(&mut r, 1.0);
            assert!(
                !flags.has(StatusFlags::TOUCHDOWN) && !flags.has(StatusFlags::CURRENT_SATURATED),
                "{b} {w}: {:?}",
                flags.names()
            );
        }
    }
    error_model();
}

#[test]
fn the_block_stepper_agrees_with_the_dense_reference() {
    let m = model("stiff");
    let mut fast: SimRig = SimRig::new(m.clone(), "t", Start::Levitating).unwrap();
    let mut dense: SimRig<alc_sim::model::DenseStepper> =
        SimRig::new(m, "t", Start::Levitating).unwrap();
    for r in [&mut fast as &mut dyn alc_plant::Plant, &mut dense] {
        send(r, 1, CommandKind::ErrorSeed { seed: 11 });
        send(r, 2, CommandKind::SetFrequency { freq_rad_s: 1280.0 });
        send(
            r,
            3,
            CommandKind::Excitation {
                amplitude_n: 350.0,
                phase_deg: 0.0,
                static_n: 175.0,
            },
        );
        send(
            r,
            4,
            CommandKind::Cancellation {
                amplitude_n: 100.0,
                phase_deg: 45.0,
            },
        );
    }
    let mut worst = 0.0f64;
    for _ in 0..100 {
        let a = run(&mut fast, 0.01);
        let b = run(&mut dense, 0.01);
        for i in 0..100 {
            worst =
                worst.max((a.truth_bearing_force_n[i] - b.truth_bearing_force_n[i]).abs() / 500.0);
            worst = worst.max((a.gap_m[0][i] - b.gap_m[0][i]).abs() / 5e-4);
            worst = worst.max((a.accel_m_s2[0][i] - b.accel_m_s2[0][i]).abs() / 20.0);
        }
    }
    assert!(worst < 1e-9, "fast vs dense differ by {worst:e} of range");
}

#[test]
fn the_rig_states_its_limits_from_the_profile_and_refuses_by_them() {
    use alc_plant::{Command, Plant};
    let mut r = rig("soft");
    let rc = r.model().rig.clone();
    let l = r.describe().limits;
    assert_eq!(l.design_preload_n, rc.design_preload_n);
    assert_eq!(l.shaker_force_n, rc.shaker_force_limit_n);
    assert_eq!(l.freq_min_rad_s, alc_sim::rig::MIN_TEST_FREQ_RAD_S);
    assert_eq!(
        l.freq_max_rad_s,
        std::f64::consts::PI * rc.sample_rate_hz / 2.0
    );
    assert_eq!(
        (l.static_min_n, l.static_max_n),
        (0.0, rc.shaker_force_limit_n)
    );
    for (kind, want) in [
        (
            CommandKind::SetFrequency { freq_rad_s: 5.0 },
            "test frequency '5 rad/s' is outside the plant's range 10 to 15708 rad/s",
        ),
        (
            CommandKind::Excitation {
                amplitude_n: 100.0,
                phase_deg: 0.0,
                static_n: -10.0,
            },
            "static preload '-10 N' is outside the plant's range 0 to 1110 N",
        ),
        (
            CommandKind::Excitation {
                amplitude_n: 1000.0,
                phase_deg: 0.0,
                static_n: 175.0,
            },
            "excitation '1000 N' + static '175 N' exceeds the shaker limit '1110 N'",
        ),
    ] {
        let ack = r.command(Command { id: 9, kind }).unwrap();
        assert!(!ack.accepted, "{kind:?}");
        assert_eq!(ack.reason(), want);
        assert_eq!(
            ack.reason(),
            l.check_command(&kind).unwrap_err().to_string()
        );
    }
    // Nothing of it took effect.
    let b = run(&mut r, 0.01);
    assert_eq!(b.header.last_command_id, 0);
}

#[test]
fn the_shakers_phase_is_the_seams_phase_clock_exact_at_each_block_start() {
    let mut r = rig("soft");
    let (w, amp, ph) = (650.0, 350.0, 30.0_f64);
    send(&mut r, 1, CommandKind::SetFrequency { freq_rad_s: w });
    send(
        &mut r,
        2,
        CommandKind::Excitation {
            amplitude_n: amp,
            phase_deg: ph,
            static_n: 0.0,
        },
    );
    // Past the 20 ms ramp.
    let b = run(&mut r, 0.5);
    let clock = alc_plant::PhaseClock::new(w, b.header.sample_rate_hz);
    let (a, bq) = (amp * ph.to_radians().cos(), -amp * ph.to_radians().sin());
    let mut worst: f64 = 0.0;
    for (i, f) in b.shaker_force_n[alc_plant::EXCITATION].iter().enumerate() {
        let (s, c) = clock.angle_rad(b.header.first_sample + i as u64).sin_cos();
        let exact = 0.0 + (a * c + bq * s);
        if i == 0 {
            assert_eq!(f.to_bits(), exact.to_bits(), "the block's first sample");
        }
        worst = worst.max((f - exact).abs() / amp);
    }
    assert!(worst < 1e-13, "rotation drifted {worst:e} of the amplitude");
}

/// `CURRENT_SATURATED` means a coil asked for more than its amplifier's current limit, and
/// only that; slew limiting is `AMPLIFIER_SLEW_LIMITED` (issue 12). A coil at its 0 A floor
/// (bias and control current cancel for part of a cycle, in nearly every block of a 350 N test
/// with the shipped 1.6 A bottom bias) is neither.
#[test]
fn saturation_and_slew_limiting_are_flagged_apart() {
    let excite = |r: &mut SimRig, amplitude_n: f64| {
        send(r, 1, CommandKind::ErrorSeed { seed: 7 });
        send(r, 2, CommandKind::SetFrequency { freq_rad_s: 650.0 });
        send(
            r,
            3,
            CommandKind::Excitation {
                amplitude_n,
                phase_deg: 0.0,
                static_n: 175.0,
            },
        );
    };
    // Count blocks flagged saturated, slew-limited, and with a coil at its 0 A floor; the
    // peak coil current.
    let watch = |r: &mut SimRig| {
        let (mut sat, mut slew, mut floor, mut peak) = (0, 0, 0, 0.0f64);
        for _ in 0..100 {
            let b = run(r, 0.01);
            sat += usize::from(b.header.flags.has(StatusFlags::CURRENT_SATURATED));
            slew += usize::from(b.header.flags.has(StatusFlags::AMPLIFIER_SLEW_LIMITED));
            floor += usize::from(b.coil_current_a.iter().flatten().any(|i| *i == 0.0));
            peak = b
                .coil_current_a
                .iter()
                .flatten()
                .fold(peak, |m, i| m.max(*i));
        }
        (sat, slew, floor, peak)
    };
    // The notch variant: its PID pushes back on the housing at ω, so 350 N swings a coil to its
    // 0 A floor. The force-free rejection (the default) leaves the housing free at ω and its
    // currents at ω only cancel the bias flux's negative stiffness, far from either limit.
    let notch_rig = |rc: RigConfig| {
        let mut rc = rc;
        rc.control.rejection = Rejection::Notch;
        let m = Arc::new(RigModel::new(rc, bearing("soft"), Some(error_model())).unwrap());
        SimRig::new(m, "t", Start::Levitating).unwrap()
    };
    let mut r = notch_rig(rig_config());
    let imax = r.model().rig.magnets.current_limit_a;
    excite(&mut r, 350.0);
    run(&mut r, 0.5);
    let (sat, slew, floor, peak) = watch(&mut r);
    assert!(floor > 90, "a coil at 0 A in {floor} of 100 blocks");
    assert!(peak < 0.8 * imax, "peak {peak} A");
    assert_eq!((sat, slew), (0, 0));
    // 900 N drives the coils to their 8 A limit: saturated.
    let mut r = notch_rig(rig_config());
    excite(&mut r, 900.0);
    run(&mut r, 0.5);
    let (sat_900, slew_900, _, peak) = watch(&mut r);
    assert!(sat_900 > 50, "saturated in {sat_900} of 100 blocks");
    assert_eq!(slew_900, 0, "saturation is not slew limiting");
    assert_eq!(peak, imax);
    // An amplifier with a slow slew rate (500 A/s) is slew-limited.
    let mut rc = rig_config();
    rc.magnets.amplifier_slew_a_s = 500.0;
    let mut r = notch_rig(rc);
    excite(&mut r, 350.0);
    run(&mut r, 0.5);
    let (_, slew, _, _) = watch(&mut r);
    assert!(slew > 50, "slew-limited in {slew} of 100 blocks");
}
