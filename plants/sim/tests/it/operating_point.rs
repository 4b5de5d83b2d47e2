//! The force-free rejection on rigs whose gap sensors read off. Table 2's offsets (±0.1 mm on
//! a 0.5 mm gap) hold the housing away from the nominal gaps, at other static currents, where
//! the magnets' slopes differ by tens of percent. The rig carries the pre-flight's design to
//! its operating point when it levitates (`rejection::at_operating_point`); here both designs
//! are checked on the linearized closed loop at each realization's static equilibrium, with
//! its sensor and actuator errors.

use std::sync::Arc;

use alc_plant::CommandKind;
use alc_sim::profile::Rejection;
use alc_sim::rejection::{at_operating_point, evaluate};
use alc_sim::stability::{HOUSING_Z_STATE, NotchChoice, closed_loop, magnet_force_n_per_um_with};
use alc_sim::{RigModel, SimRig, Start};

use crate::common::*;

fn force_free_model(bearing_name: &str) -> Arc<RigModel> {
    let mut rig = rig_config();
    rig.control.rejection = Rejection::ForceFree;
    Arc::new(RigModel::new(rig, bearing(bearing_name), Some(error_model())).expect("model"))
}

/// Realizations of the thesis campaign (soft, compensated, 120 rad/s) that touched down with
/// the rejection designed at the nominal gaps (`tests/data/force-free-offset-seeds.txt`).
fn seeds() -> Vec<u64> {
    let path = profiles().join("../tests/data/force-free-offset-seeds.txt");
    let text = std::fs::read_to_string(&path).expect("seed list");
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.trim().parse().expect("a seed"))
        .collect()
}

/// One design at a realization's operating point: its slowest pole (1/s) and the magnets' force
/// at ω per µm of housing motion at ω.
#[derive(Debug, Clone, Copy)]
struct AtPoint {
    slowest_decay_1_s: f64,
    magnet_force_n_per_um: f64,
    /// The housing's z motion at ω per newton of cancellation-shaker force at ω, in µm/N.
    housing_um_per_n: f64,
}

/// The pre-flight's design (designed at the nominal gaps) and the one the rig carries to the
/// operating point, both at the operating point of realization `seed`.
fn designs_at(m: &Arc<RigModel>, w: f64, seed: u64) -> (AtPoint, AtPoint) {
    let e = m.errors.as_ref().expect("error model").sample(seed);
    let mut r: SimRig = SimRig::new(m.clone(), "t", Start::Levitating).expect("rig");
    send(&mut r, 1, CommandKind::ErrorValues { values: e });
    send(&mut r, 2, CommandKind::SetFrequency { freq_rad_s: w });
    let op = r.operating_point();
    let nominal = r.notch().rejection.expect("a force-free design");
    let carried = at_operating_point(m, &nominal, &e, &op)
        .expect("closed loop")
        .expect("a regular loop response");
    let at = |d| {
        let c = evaluate(m, &d, &e, &op).expect("poles");
        let choice = NotchChoice {
            rejection: Some(d),
            ..c
        };
        let mut proto = m.controllers_with(w, 1.0, &e);
        proto.set_rejection(Some(d));
        let cl = closed_loop(m, w, 1.0, &proto, &e, &op).expect("closed loop");
        let x = cl
            .response(&cl.shaker_col, w, m.rig.dt_s())
            .expect("a regular response");
        AtPoint {
            housing_um_per_n: x[(HOUSING_Z_STATE, 0)].norm() * 1e6,
            slowest_decay_1_s: c.slowest_decay_1_s,
            magnet_force_n_per_um: magnet_force_n_per_um_with(m, w, &choice, &e, &op)
                .expect("response"),
        }
    };
    (at(nominal), at(carried))
}

/// Designed at the nominal gaps, the rejection's force estimate has the wrong slopes at these
/// realizations' operating points: it nulls its estimate while the magnets still push 0.16–0.65
/// N per µm of housing motion at ω, against the housing's own inertia of 0.72 N/µm at 120 rad/s,
/// so at 120 rad/s the housing moves 1.3–7.4 times as far per newton as it should (2.2–12 µm/N
/// against 1.6), and at the campaign's 65 N it reached the bars; one loop (stiff, 120 rad/s) is
/// even unstable. Carried to the operating point, every pole decays at 0.5 1/s or faster, the
/// magnets stay below 0.1 N/µm at ω (what is left is the gap sensors' gain and tilt errors in
/// the estimate's z; the target is 1 N/µm), and every realization's housing moves within 2 % of
/// the others.
#[test]
fn carried_to_the_operating_point_the_force_free_rejection_is_stable_and_force_free() {
    for b in ["soft", "stiff"] {
        let m = force_free_model(b);
        for w in [120.0, 205.0, 300.0] {
            let mut nominal_ratio: f64 = 0.0;
            let mut carried_um_per_n = Vec::new();
            for seed in seeds() {
                let (nominal, carried) = designs_at(&m, w, seed);
                eprintln!("{b} {w} seed {seed}: nominal design {nominal:?}, carried {carried:?}");
                assert!(
                    carried.slowest_decay_1_s >= 0.5,
                    "{b} {w} {seed}: {carried:?}"
                );
                assert!(
                    carried.magnet_force_n_per_um < 0.1,
                    "{b} {w} {seed}: {carried:?}"
                );
                nominal_ratio =
                    nominal_ratio.max(nominal.housing_um_per_n / carried.housing_um_per_n);
                carried_um_per_n.push(carried.housing_um_per_n);
            }
            let mean = carried_um_per_n.iter().sum::<f64>() / carried_um_per_n.len() as f64;
            for c in &carried_um_per_n {
                assert!(
                    (c / mean - 1.0).abs() < 0.02,
                    "{b} {w}: {carried_um_per_n:?}"
                );
            }
            if w == 120.0 {
                assert!(nominal_ratio > 3.0, "{b} {w}: {nominal_ratio}");
            }
        }
    }
    let (nominal, carried) = designs_at(&force_free_model("stiff"), 120.0, seeds()[4]);
    assert!(
        nominal.slowest_decay_1_s < 0.0 && carried.slowest_decay_1_s > 1.0,
        "{nominal:?} {carried:?}"
    );
}
