//! The plant benchmark behind `alc bench` and `cargo bench`: real-time factor and nanoseconds
//! per step of the full plant (both bodies, four magnet pairs with PID + notch + amplifier and
//! two table lookups each, contact, every sensor with the Table 2 errors and noise) on one core.
//!
//! It reads the wall clock, which is its whole point; nothing else in this crate does.

use std::sync::Arc;
use std::time::{Duration, Instant};

use alc_plant::{Command, CommandKind, Plant, SampleBlock};

use crate::model::Stepper;
use crate::rig::{RigModel, SimError, SimRig, Start};

/// One benchmark figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchResult {
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Wall nanoseconds per 100 µs step.
    pub ns_per_step: f64,
    /// Simulated seconds measured.
    pub simulated_s: f64,
}

/// Runs `simulated_s` of the plant at 650 rad/s with 350 N excitation on the design preload, a
/// cancellation and an error realization drawn with `seed` (if the model has an error model),
/// `repeats` times, and returns the fastest repeat (the least disturbed by other load).
pub fn plant<S: Stepper>(
    model: &Arc<RigModel>,
    simulated_s: f64,
    repeats: usize,
    seed: u64,
) -> Result<BenchResult, SimError> {
    let mut best = Duration::MAX;
    let blocks =
        (simulated_s * model.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut out = SampleBlock::empty();
    for _ in 0..repeats.max(1) {
        let mut rig: SimRig<S> = SimRig::new(Arc::clone(model), "bench", Start::Levitating)?;
        let cmds = [
            CommandKind::ErrorSeed { seed },
            CommandKind::SetFrequency { freq_rad_s: 650.0 },
            CommandKind::Excitation {
                amplitude_n: 350.0,
                phase_deg: 0.0,
                static_n: model.rig.design_preload_n,
            },
            CommandKind::Cancellation {
                amplitude_n: 200.0,
                phase_deg: 170.0,
            },
        ];
        for (id, kind) in cmds.into_iter().enumerate() {
            if model.errors.is_none() && matches!(kind, CommandKind::ErrorSeed { .. }) {
                continue;
            }
            let _ = rig.command(Command {
                id: id as u64 + 1,
                kind,
            });
        }
        let t0 = Instant::now();
        for _ in 0..blocks {
            rig.run_block(&mut out);
        }
        best = best.min(t0.elapsed());
        std::hint::black_box(&out);
    }
    let steps = (blocks * alc_plant::BLOCK_LEN) as f64;
    let sim_s = steps / model.rig.sample_rate_hz;
    Ok(BenchResult {
        real_time_factor: sim_s / best.as_secs_f64(),
        ns_per_step: best.as_secs_f64() * 1e9 / steps,
        simulated_s: sim_s,
    })
}
