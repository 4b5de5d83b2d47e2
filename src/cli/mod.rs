//! The rooms of the `alc` command line: one module per command family, each with its clap
//! arguments and the function that carries the command out. `main.rs` only parses and
//! dispatches; this module holds what several commands share: the thesis's test frequencies,
//! the rig selection and building a rig model from profile names.

pub mod bench;
pub mod campaign;
pub mod check;
pub mod compensate;
pub mod console;
pub mod design;
pub mod plants;
pub mod recording;
pub mod report;
pub mod run;
pub mod simulate;

use std::sync::Arc;

use anyhow::Result;
use clap::Args;

use alc_sim::RigModel;
use alc_sim::profile::resolve;

/// The thesis's test frequencies (Table 5), in rad/s.
pub const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];

/// The rig and bearing profiles of a simulated rig.
#[derive(Debug, Args)]
pub struct RigSelect {
    /// Rig profile: a name in profiles/rig or a path.
    #[arg(long, default_value = "alctr-2017")]
    pub rig: String,
    /// Bearing: soft, stiff or a profile path.
    #[arg(long, default_value = "soft")]
    pub bearing: String,
}

/// The rig model of profile names or paths (see `alc_sim::profile::resolve`).
pub fn model(rig: &str, bearing: &str, errors: Option<&str>) -> Result<Arc<RigModel>> {
    let rig = resolve("rig", rig);
    let bearing = resolve("bearings", bearing);
    let errors = errors.map(|e| resolve("errors", e));
    Ok(alc_sim::load_model(&rig, &bearing, errors.as_deref())?)
}
