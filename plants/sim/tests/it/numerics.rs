//! Bounded numerics: out-of-range profiles are refused with their allowed range, and the
//! eigenvalue and stability steps return an error instead of iterating forever.

use std::path::PathBuf;

use alc_plant::{Command, CommandKind, Plant};
use alc_sim::profile::{BearingConfig, RigConfig};
use alc_sim::stability::{self, EigenError};
use alc_sim::{RigModel, SimRig, Start};
use nalgebra::DMatrix;

use crate::common::*;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/invalid")
        .join(name)
}

#[test]
fn out_of_range_profiles_are_refused_naming_the_key_the_value_and_the_range() {
    let rigs = [
        (
            "huge-gain.toml",
            "control.kp_a_m",
            "'1e12' is outside the allowed range [0, 1e7] A/m",
        ),
        (
            "huge-ramp.toml",
            "shakers.ramp_s",
            "'1e9' is outside the allowed range [0, 10] s",
        ),
        (
            "long-array.toml",
            "inertia_kg_m2",
            "invalid length 4, expected an array of 3 entries",
        ),
        (
            "short-array.toml",
            "actuators_m",
            "invalid length 2, expected an array of 4 entries",
        ),
    ];
    for (file, key, reason) in rigs {
        assert_refused(file, key, reason, RigConfig::load(&fixture(file)));
    }
    let bearings = [
        (
            "huge-stiffness-bearing.toml",
            "stiffness_n_m[2][2]",
            "'1e300' is outside the allowed range [-1e10, 1e10] N/m",
        ),
        (
            "nan-bearing.toml",
            "damping_n_s_m[1][1]",
            "'NaN' is not a finite number",
        ),
    ];
    for (file, key, reason) in bearings {
        assert_refused(file, key, reason, BearingConfig::load(&fixture(file)));
    }
}

/// The profile `file` was refused with a message that names the file, the key and the reason.
fn assert_refused<T, E: std::fmt::Display>(file: &str, key: &str, reason: &str, r: Result<T, E>) {
    let msg = match r {
        Ok(_) => panic!("{file} was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(msg.contains(file), "{file}: {msg}");
    assert!(msg.contains(key), "{file}: no key '{key}' in: {msg}");
    assert!(msg.contains(reason), "{file}: no '{reason}' in: {msg}");
}

/// A well-conditioned test matrix: a rotation-like block diagonal with known eigenvalues.
fn test_matrix() -> DMatrix<f64> {
    DMatrix::from_fn(42, 42, |i, j| {
        if i == j {
            0.5 + 0.01 * i as f64
        } else if j == i + 1 {
            0.1
        } else {
            0.0
        }
    })
}

#[test]
fn the_eigenvalue_step_refuses_a_nan_or_a_huge_entry_instead_of_iterating() {
    let ok = stability::eigenvalues(&test_matrix()).unwrap();
    assert_eq!(ok.len(), 42);
    assert!(
        ok.iter()
            .all(|z| (z.re - 0.5).abs() < 0.5 && z.im.abs() < 1e-6)
    );

    let mut nan = test_matrix();
    nan[(3, 5)] = f64::NAN;
    match stability::eigenvalues(&nan) {
        Err(EigenError::NonFinite { row, col, value }) => {
            assert_eq!((row, col), (3, 5));
            assert!(value.is_nan());
        }
        other => panic!("a NaN entry gave {other:?}"),
    }
    let mut inf = test_matrix();
    inf[(0, 0)] = f64::INFINITY;
    assert!(matches!(
        stability::eigenvalues(&inf),
        Err(EigenError::NonFinite { .. })
    ));
    let mut huge = test_matrix();
    huge[(2, 2)] = 1e300;
    let e = stability::eigenvalues(&huge).unwrap_err();
    assert!(
        matches!(e, EigenError::TooLarge { row: 2, col: 2, .. }),
        "{e:?}"
    );
    assert!(e.to_string().contains("'1e300'"), "{e}");
}

#[test]
fn a_non_finite_model_gives_a_typed_stability_error_naming_the_frequency_and_the_gains() {
    let mut m = RigModel::new(rig_config(), bearing("soft"), None).unwrap();
    m.a[(20, 8)] = f64::NAN;
    let e = m.notch_for(650.0).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("closed-loop eigenvalues did not converge for frequency '650' rad/s"),
        "{msg}"
    );
    assert!(msg.contains("control.kp_a_m"), "{msg}");
    assert!(msg.contains("alctr-2017.toml"), "{msg}");
    let source = std::error::Error::source(&e).map(|s| s.to_string());
    assert!(
        source.as_deref().is_some_and(|s| s.contains("non-finite")),
        "{source:?}"
    );
}

#[test]
fn the_plant_refuses_a_frequency_below_its_range_before_any_numerics() {
    let mut r: SimRig = SimRig::new(model("soft"), "t", Start::Levitating).unwrap();
    for (id, w) in [(1, 5e-324), (2, 1e-307), (3, 0.1), (4, f64::NAN)] {
        let ack = r
            .command(Command {
                id,
                kind: CommandKind::SetFrequency { freq_rad_s: w },
            })
            .unwrap();
        assert!(!ack.accepted, "{w} accepted");
        assert!(
            ack.reason().contains("test frequency"),
            "{w}: {}",
            ack.reason()
        );
    }
    // The lowest allowed frequency is accepted and gets a notch.
    send(
        &mut r,
        5,
        CommandKind::SetFrequency {
            freq_rad_s: alc_sim::rig::MIN_TEST_FREQ_RAD_S,
        },
    );
}

#[test]
fn the_corners_of_the_allowed_ranges_end_with_a_result_or_an_error() {
    // The largest gains and stiffnesses validation admits: the stability analysis and the
    // static equilibrium must finish (typically refusing the rig), never iterate forever.
    let text = std::fs::read_to_string(profiles().join("rig/alctr-2017.toml")).unwrap();
    let path = PathBuf::from("corner.toml");
    let corners = [
        ("kp_a_m = 2.75e4", "kp_a_m = 1.0e7"),
        ("ki_a_m_s = 2.5e6", "ki_a_m_s = 1.0e10"),
        ("kd_a_s_m = 35.0", "kd_a_s_m = 1.0e4"),
    ];
    let stiff = BearingConfig::from_toml_str(
        "name = \"corner\"\n\
         stiffness_n_m = [[1e10, 1e10, 1e10], [-1e10, 1e10, 1e10], [1e10, -1e10, 1e10]]\n\
         rotational_stiffness_n_m_rad = [1e10, 1e10, 1e10]\n\
         damping_n_s_m = [[1e7, 0.0, 0.0], [0.0, 1e7, 0.0], [0.0, 0.0, 1e7]]\n\
         rotational_damping_n_m_s_rad = [1e7, 1e7, 1e7]\n",
        &PathBuf::from("corner-bearing.toml"),
    )
    .unwrap();
    for (from, to) in corners {
        let rig = RigConfig::from_toml_str(&text.replace(from, to), &path).unwrap();
        for b in [bearing("soft"), stiff.clone()] {
            let name = b.name.clone();
            let m = std::sync::Arc::new(RigModel::new(rig.clone(), b, None).unwrap());
            let notch = m.notch_for(650.0);
            if let Err(e) = &notch {
                let msg = e.to_string();
                assert!(msg.contains("corner.toml"), "{to} {name}: {msg}");
            }
            // The statics (Newton's method) finish too, with a solution or a named error.
            if let Err(e) = SimRig::<alc_sim::model::BlockStepper>::new(m, "t", Start::Levitating) {
                assert!(e.to_string().contains("corner.toml"), "{to} {name}: {e}");
            }
        }
    }
}

#[test]
fn the_old_hangs_end_in_an_error_even_past_validation() {
    // The values that used to hang, put into a built model behind validation's back.
    let mut m = RigModel::new(rig_config(), bearing("soft"), None).unwrap();
    m.rig.control.kp_a_m = 1e12;
    let e = m.notch_for(650.0).unwrap_err();
    assert!(e.to_string().contains("alctr-2017.toml"), "{e}");

    let mut m = RigModel::new(rig_config(), bearing("soft"), None).unwrap();
    // A bearing z stiffness of 1e300 N/m over the rotor's mass.
    m.a[(20, 2)] = -1e300 / 22.319;
    let e = m.notch_for(650.0).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("did not converge for frequency '650' rad/s"),
        "{msg}"
    );
    let source = std::error::Error::source(&e).map(|s| s.to_string());
    assert!(
        source
            .as_deref()
            .is_some_and(|s| s.contains("exact discretization")),
        "{source:?}"
    );
}
