//! One identification on a fresh in-process simulated rig: how campaigns, compensation,
//! `alc run` without `--plant` and the benchmarks build the rig they drive. The engine itself
//! knows only the `Plant` trait; this module is where the simulation meets it.

use std::sync::Arc;
use std::time::Instant;

use alc_engine::link::CommandLink;
use alc_engine::record::{RunRecord, RunSpec};
use alc_engine::run::{EngineError, TestPlan, apply_errors, run_on_plant};
use alc_sim::{RigModel, SimError, SimRig, Start};

/// Why an in-process run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum InProcessError {
    #[error("cannot build the simulated rig")]
    Rig(#[from] SimError),
    #[error(transparent)]
    Engine(#[from] EngineError),
}

/// A fresh in-process rig for a run: levitating at its static equilibrium.
pub fn new_rig(model: &Arc<RigModel>) -> Result<SimRig, SimError> {
    SimRig::new(Arc::clone(model), "in-process", Start::Levitating)
}

/// Runs one identification on a fresh in-process simulated rig.
pub fn run_identification(
    model: &Arc<RigModel>,
    spec: &RunSpec,
    plan: &TestPlan,
) -> Result<RunRecord, InProcessError> {
    let t0 = Instant::now();
    let mut rig = new_rig(model)?;
    let mut link = CommandLink::new();
    apply_errors(&mut rig, spec, &mut link)?;
    Ok(run_on_plant(&mut rig, spec, plan, &mut link, t0)?)
}
