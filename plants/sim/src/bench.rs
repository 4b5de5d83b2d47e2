//! The plant benchmark behind `alc bench` and `cargo bench`: real-time factor and nanoseconds
//! per step of the full plant (both bodies, four magnet pairs with PID + notch + amplifier and
//! two table lookups each, contact, every sensor with the Table 2 errors and noise) on one core.
//!
//! It reads the wall clock, which is its whole point; nothing else in this crate does. On Linux
//! it also reads the thread's own CPU time (`/proc/thread-self/schedstat`), which other load on
//! a shared machine inflates far less than the wall time.
//!
//! # Measured cost of a step (issue 17, item 4)
//!
//! The fast stepper at this benchmark's test point, default build (baseline x86-64, no
//! `target-cpu`), on the 2-vCPU KVM guest of the issue (Intel Xeon, Sapphire Rapids). The
//! machine was shared with five other helpers' builds (load average 10 to 17), so the wall
//! figures are mostly the other load's; the instruction count (callgrind, `run_block`
//! inclusive over 20,000 steps; the guest has no hardware counters for `perf stat`) does not
//! change with load, and the thread's CPU time changes much less than the wall time.
//!
//! | | instructions a step | CPU time a step, best (spread over 5 runs) | wall, best |
//! |---|---:|---:|---:|
//! | before (commit 85a71f4) | 2,993 | 159 ns = 628× (159–199 ns) | 192–299 ns (load 1–3), 278 ns (load 10) |
//! | after | 2,556 | 130 ns = 769× (130–158 ns) | 282 ns (load 10), 402 ns (load 16) |
//!
//! Where the step went before, by instructions: the 8 force-table lookups ~590 (the
//! f64 ↔ `usize` conversions alone ~250: baseline x86-64 has no single instruction for them,
//! hence the `i32` cell indices), the output rows ~330 (dense 24-term dot products of rows
//! that reach 4 states), the block kernels ~275 (a quarter of it the per-block `match` and
//! permuted reads), the pair controllers ~210 (PID, notch, amplifier: `control.rs`, not
//! changed here), the Gaussian noise ~100 (the stream is pinned by the golden campaign), the
//! rest the sensors, ramps and contact checks. The state update is already block-diagonal in
//! physical coordinates (z, x–β, y–α, γ: 4 + 8 + 8 + 4 states, ~200 multiply-adds); the modal
//! form of `guides/performance.md` would halve that but would make every sensor and force
//! output a row over whole blocks of modal states, which costs more than it saves here; and
//! computing the next gaps ahead shortens a latency chain this step is not bound by (2,556
//! instructions in 130 ns is about 20 a nanosecond, several a cycle at any clock of this
//! machine). So the target of 1000× (100 ns a step) is not met in the default build: at this
//! rate it needs about 2,000 instructions a step.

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
    /// Nanoseconds of this thread's CPU time per step (fastest repeat), where the OS says.
    pub cpu_ns_per_step: Option<f64>,
}

/// This thread's CPU time so far, in nanoseconds (Linux: the first field of
/// `/proc/thread-self/schedstat`); `None` elsewhere.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// The benchmark's test point, as commands in order: an error realization drawn with `seed` (if
/// the model has an error model), 650 rad/s, 350 N excitation on the design preload, and a
/// 200 N cancellation. `alc bench --ipc` sends the same to the plant process it measures.
pub fn commands(model: &RigModel, seed: u64) -> Vec<CommandKind> {
    let mut out = Vec::new();
    if model.errors.is_some() {
        out.push(CommandKind::ErrorSeed { seed });
    }
    out.extend([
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
    ]);
    out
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
    let mut best_cpu_ns: Option<u64> = None;
    let blocks =
        (simulated_s * model.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut out = SampleBlock::empty();
    for _ in 0..repeats.max(1) {
        let mut rig: SimRig<S> = SimRig::new(Arc::clone(model), "bench", Start::Levitating)?;
        for (id, kind) in commands(model, seed).into_iter().enumerate() {
            let _ = rig.command(Command {
                id: id as u64 + 1,
                kind,
            });
        }
        let cpu0 = thread_cpu_ns();
        let t0 = Instant::now();
        for _ in 0..blocks {
            rig.run_block(&mut out);
        }
        best = best.min(t0.elapsed());
        if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
            let used = b.saturating_sub(a);
            best_cpu_ns = Some(best_cpu_ns.map_or(used, |c| c.min(used)));
        }
        std::hint::black_box(&out);
    }
    let steps = (blocks * alc_plant::BLOCK_LEN) as f64;
    let sim_s = steps / model.rig.sample_rate_hz;
    Ok(BenchResult {
        real_time_factor: sim_s / best.as_secs_f64(),
        ns_per_step: best.as_secs_f64() * 1e9 / steps,
        simulated_s: sim_s,
        cpu_ns_per_step: best_cpu_ns.map(|ns| ns as f64 / steps),
    })
}
