//! Shared helpers: profile paths and models.

use std::path::PathBuf;
use std::sync::Arc;

use alc_sim::RigModel;

pub fn profiles() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles")
}

/// The shipped rig with `bearing` and, if asked, the Table 2 error model.
pub fn model(bearing: &str, errors: bool) -> Arc<RigModel> {
    let p = profiles();
    let e = p.join("errors/thesis-table2.toml");
    alc_sim::load_model(
        &p.join("rig/alctr-2017.toml"),
        &p.join(format!("bearings/{bearing}.toml")),
        errors.then_some(e.as_path()),
    )
    .expect("model")
}

/// The nine test frequencies of thesis Table 5, in rad/s.
pub const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];
