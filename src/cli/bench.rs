//! `alc bench`: benchmark the plant (real-time factor, ns per step) and one identification;
//! with `--ipc`, the transport across processes too.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;

use alc::in_process::run_identification;
use alc_engine::record::RunSpec;
use alc_engine::run::TestPlan;
use alc_plant::{Plant, SampleBlock};

use super::model;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Simulated seconds per repeat, in (0, 60].
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Also measure the transport across processes: block latency and the highest lockstep pace.
    #[arg(long)]
    ipc: bool,
}

pub fn bench(a: BenchArgs) -> Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 60.0) {
        bad_input!("--seconds '{}' is outside (0, 60]", a.seconds);
    }
    let m = model("alctr-2017", "soft", Some("thesis-table2"))?;
    let ff = alc_sim::bench::force_free(&m)?;
    // The three plants' repeats in interleaved rounds, so that each plant's are spread over the
    // whole benchmark (about 1.5 s at the default 10 s a repeat) rather than run back to back
    // within 50 ms: this guest's speed moves by up to half from one second to the next (the
    // unchanged dense stepper with it), and a repeat that ran in a slow moment says what the
    // host did, not what a step costs.
    let mut runs: [Vec<alc_sim::bench::BenchResult>; 3] = Default::default();
    let t0 = Instant::now();
    for _ in 0..PLANT_ROUNDS {
        use alc_sim::model::{BlockStepper, DenseStepper};
        runs[0].push(alc_sim::bench::plant::<BlockStepper>(&m, a.seconds, 1, 1)?);
        runs[1].push(alc_sim::bench::plant::<BlockStepper>(&ff, a.seconds, 1, 1)?);
        runs[2].push(alc_sim::bench::plant::<DenseStepper>(&m, a.seconds, 1, 1)?);
    }
    let spread_s = t0.elapsed().as_secs_f64();
    let names = [
        "plant (full, 10 kHz, one core)",
        "plant with the force-free levitation",
        "plant with the dense reference stepper",
    ];
    for (what, r) in names.iter().zip(&runs) {
        outln!("{}", plant_line(what, r, spread_s));
    }
    let spec = RunSpec {
        bearing: "soft".into(),
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: m.rig.design_preload_n,
        error_seed: Some(1),
    };
    let mut best = f64::INFINITY;
    let mut sim = 0.0;
    for _ in 0..5 {
        let r = run_identification(&m, &spec, &TestPlan::default())?;
        best = best.min(r.wall_s);
        sim = r.simulated_s;
    }
    outln!(
        "one identification at 650 rad/s, 350 N, Table 2 errors: {best:.4} s wall for {sim:.2} s of plant time"
    );
    if a.ipc {
        bench_ipc(&m)?;
    }
    Ok(())
}

/// Rounds of repeats of each plant (see [`bench`]).
const PLANT_ROUNDS: usize = 30;

/// One plant's figures over its repeats: the fastest repeat's wall-clock real-time factor and
/// ns/step (the least disturbed by the host and other load), the median repeat's, and the
/// fastest repeat's from the thread's CPU time where the OS gives it.
fn plant_line(what: &str, runs: &[alc_sim::bench::BenchResult], spread_s: f64) -> String {
    let mut by_time: Vec<&alc_sim::bench::BenchResult> = runs.iter().collect();
    by_time.sort_by(|a, b| a.ns_per_step.total_cmp(&b.ns_per_step));
    let (Some(best), Some(median)) = (by_time.first(), by_time.get(by_time.len() / 2)) else {
        return format!("{what}: no repeat ran");
    };
    let mut s = format!(
        "{what}: {:.0}x real time, {:.1} ns/step (the fastest of {} repeats of {:.2} s over {spread_s:.1} s; median {:.0}x, {:.1} ns/step",
        best.real_time_factor,
        best.ns_per_step,
        runs.len(),
        best.simulated_s,
        median.real_time_factor,
        median.ns_per_step
    );
    let cpu_best = runs
        .iter()
        .filter_map(|r| r.cpu_ns_per_step.map(|cpu| (cpu, r)))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    if let Some((cpu, r)) = cpu_best {
        s.push_str(&format!(
            "; by CPU time at best {:.0}x, {cpu:.1} ns/step",
            r.real_time_factor * r.ns_per_step / cpu
        ));
    }
    s.push(')');
    s
}

/// A plant process started by the benchmark, killed and reaped when dropped.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_sim(name: &str, pace: &str) -> Result<Child> {
    let exe = std::env::current_exe()?;
    let sim = exe.with_file_name(format!("alc-sim{}", std::env::consts::EXE_SUFFIX));
    let child = std::process::Command::new(&sim)
        .args(["--name", name, "--pace", pace, "--start", "levitating"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start '{}' (build the workspace)", sim.display()))?;
    let child = Child(child);
    let t0 = Instant::now();
    while !alc_plant::ipc::list_plants()?
        .iter()
        .any(|p| p.name == name)
    {
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("plant '{name}' did not start");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(child)
}

/// Block latency across processes, and the highest pace of a lockstep plant with one client,
/// beside the in-process figure of the same test point, measured in alternation with it.
fn bench_ipc(m: &std::sync::Arc<alc_sim::RigModel>) -> Result<()> {
    let pid = std::process::id();
    // Latency: a real-time plant and one subscriber; the plant stamps each block when it sends.
    let name = format!("bench-{pid}-rt");
    let _rt = spawn_sim(&name, "realtime")?;
    let observer = alc_plant::ipc::ClientConfig {
        observe_only: true,
        ..Default::default()
    };
    let mut p = alc_plant::ipc::IpcPlant::connect(&name, observer)?;
    let mut b = SampleBlock::empty();
    let mut lat = Vec::new();
    for _ in 0..500 {
        p.next_block(&mut b, Duration::from_millis(500))?;
        lat.push(p.stats().last_latency_s);
    }
    lat.sort_by(f64::total_cmp);
    let q = |f: f64| lat[((lat.len() - 1) as f64 * f).round() as usize] * 1e6;
    outln!(
        "block publish -> receive across processes (500 blocks at 100/s): median {:.1} us, p99 {:.1} us",
        q(0.5),
        q(0.99)
    );
    drop(p);
    // Highest sustained pace: a lockstep plant at the in-process benchmark's test point,
    // stepped as fast as one client asks.
    let name = format!("bench-{pid}-max");
    let max = spawn_sim(&name, "max")?;
    let placement = Placement::of(&max.0);
    let mut p = alc_plant::ipc::IpcPlant::connect(&name, alc_plant::ipc::ClientConfig::default())?;
    if !p.holds_lease() && !p.take_lease() {
        bail!("no lease on the benchmark plant");
    }
    let mut link = alc_engine::link::CommandLink::new();
    for kind in alc_sim::bench::commands(m, 1) {
        let ack = link.send(&mut p, kind)?;
        if !ack.accepted {
            bail!("the benchmark plant refused {kind:?}: {}", ack.reason());
        }
    }
    let rounds = interleaved_rounds(m, &mut p, &mut b, placement.as_ref());
    if let Some(pl) = &placement {
        pl.restore();
    }
    let rounds = rounds?;
    let rate_hz = p.describe().sample_rate_hz;
    let placed = match &placement {
        Some(pl) if !pl.refused.get() => format!(
            "; the plant process and the in-process rounds on CPU {}, this client on CPU {}",
            pl.plant_cpu, pl.client_cpu
        ),
        Some(pl) => format!(
            "; the plant process on CPU {}, but the OS refused to move this client before some rounds",
            pl.plant_cpu
        ),
        None => "; not placed on CPUs (fewer than two allowed, or the OS refused)".into(),
    };
    outln!("{}{placed}", rounds.line(rate_hz, &load_average()));
    Ok(())
}

/// Where the comparison runs: the lockstep plant process on one CPU, the in-process rounds on
/// the same CPU (while the plant process waits), and this client on another.
///
/// Why: a woken process is put on its waker's CPU, so unplaced the plant and this client shared
/// one CPU in most rounds (two task switches a block, 4–14 µs), and the two vCPUs of the guest
/// this was measured on run at different speeds from one minute to the next, so an in-process
/// round on one vCPU against a plant on the other compared the vCPUs as much as the transport
/// (ratios 41–79 % in five runs on idle cores; with the plant and the client held on two CPUs
/// and the in-process rounds on the client's, 95, 55 and 95 %). The plant gets the second CPU of
/// those this process may use, this client the first. A rig PC would likewise hold its plant
/// process on a CPU of its own.
struct Placement {
    plant_cpu: usize,
    client_cpu: usize,
    /// This thread's CPUs before, restored at the end.
    original: rustix::thread::CpuSet,
    /// Whether the OS refused to move this thread before a round (then the line says so).
    refused: std::cell::Cell<bool>,
}

impl Placement {
    /// Puts every thread of the plant process `child` on a CPU of its own; `None` where this
    /// process may use fewer than two CPUs or the OS refuses.
    fn of(child: &std::process::Child) -> Option<Self> {
        use rustix::thread::{CpuSet, Pid, sched_getaffinity, sched_setaffinity};
        let original = sched_getaffinity(None).ok()?;
        let mut cpus = (0..CpuSet::MAX_CPU).filter(|&c| original.is_set(c));
        let (client_cpu, plant_cpu) = (cpus.next()?, cpus.next()?);
        let plant = only(plant_cpu);
        let tasks = std::fs::read_dir(format!("/proc/{}/task", child.id())).ok()?;
        let mut placed = 0;
        for task in tasks.flatten() {
            let tid = task
                .file_name()
                .to_str()
                .and_then(|t| t.parse::<i32>().ok());
            if let Some(tid) = tid.and_then(Pid::from_raw) {
                sched_setaffinity(Some(tid), &plant).ok()?;
                placed += 1;
            }
        }
        (placed > 0).then_some(Placement {
            plant_cpu,
            client_cpu,
            original,
            refused: std::cell::Cell::new(false),
        })
    }

    /// Moves this thread to `cpu` (before a round); a refusal leaves it where it is, and is
    /// remembered for the line.
    fn run_on(&self, cpu: usize) {
        if rustix::thread::sched_setaffinity(None, &only(cpu)).is_err() {
            self.refused.set(true);
        }
    }

    /// Gives this thread back the CPUs it had.
    fn restore(&self) {
        let _ = rustix::thread::sched_setaffinity(None, &self.original);
    }
}

/// The set of the one CPU `cpu`.
fn only(cpu: usize) -> rustix::thread::CpuSet {
    let mut set = rustix::thread::CpuSet::new();
    set.set(cpu);
    set
}

/// Rounds of the interleaved comparison, and blocks per round: 30 × 1000 blocks = 300 s of plant
/// time each way, about 0.4 s of wall time each way.
///
/// Rounds of 1000 blocks, not 100 as before: the plant process, idle through an in-process
/// round, stops polling after the lockstep poll of `alc_plant::ipc` (300 µs) and sleeps, so
/// each round's first block across processes wakes it (tens of microseconds, hundreds now and
/// then): one block in 100 before, one in 1000 now. A commander that steps without pause (a
/// run of the engine) never lets it sleep.
const ROUNDS: usize = 30;
const ROUND_BLOCKS: usize = 1000;

/// A block across processes this much slower than the median block is a slow one: the hand-off
/// fell into a sleep and a wake-up, or a process lost its core for a moment.
const SLOW: Duration = Duration::from_micros(20);

/// Wall time of the same number of blocks in-process and across processes, in alternating rounds,
/// per round and per block.
#[derive(Debug, Default)]
struct Interleaved {
    in_process_s: Vec<f64>,
    ipc_s: Vec<f64>,
    in_process_block_s: Vec<f64>,
    ipc_block_s: Vec<f64>,
}

/// Times [`ROUNDS`] rounds of [`ROUND_BLOCKS`] blocks of the benchmark's test point, alternately
/// on an in-process rig of this thread and on the lockstep plant process `p`.
///
/// On a shared machine the load changes within a second (compilers start and stop), so rounds of
/// a few tens of milliseconds, alternated, let both sides see the same load: the ratio of the
/// summed times is then the price of crossing processes, not of the moment each side ran.
fn interleaved_rounds(
    m: &std::sync::Arc<alc_sim::RigModel>,
    p: &mut alc_plant::ipc::IpcPlant,
    b: &mut SampleBlock,
    placement: Option<&Placement>,
) -> Result<Interleaved> {
    let mut rig: alc_sim::SimRig = alc_sim::SimRig::new(
        std::sync::Arc::clone(m),
        "bench",
        alc_sim::Start::Levitating,
    )?;
    let mut link = alc_engine::link::CommandLink::new();
    for kind in alc_sim::bench::commands(m, 1) {
        let ack = link.send(&mut rig, kind)?;
        if !ack.accepted {
            bail!("the in-process rig refused {kind:?}: {}", ack.reason());
        }
    }
    let mut out = Interleaved::default();
    for _ in 0..ROUNDS {
        if let Some(pl) = placement {
            pl.run_on(pl.plant_cpu);
        }
        let t0 = Instant::now();
        for _ in 0..ROUND_BLOCKS {
            let t = Instant::now();
            rig.next_block(b, Duration::from_millis(500))?;
            out.in_process_block_s.push(t.elapsed().as_secs_f64());
        }
        out.in_process_s.push(t0.elapsed().as_secs_f64());
        if let Some(pl) = placement {
            pl.run_on(pl.client_cpu);
        }
        let t0 = Instant::now();
        for _ in 0..ROUND_BLOCKS {
            let t = Instant::now();
            p.next_block(b, Duration::from_millis(500))?;
            out.ipc_block_s.push(t.elapsed().as_secs_f64());
        }
        out.ipc_s.push(t0.elapsed().as_secs_f64());
    }
    Ok(out)
}

impl Interleaved {
    /// Real-time factor of `seconds` of wall time for `rounds` rounds.
    fn factor(rounds: usize, seconds: f64, rate_hz: f64) -> f64 {
        (rounds * ROUND_BLOCKS * alc_plant::BLOCK_LEN) as f64 / rate_hz / seconds
    }

    /// The summed figures, the median of the per-round ratios, and the transport's share of a
    /// block: the difference of the summed times per block, what the lockstep round trip across
    /// processes (step request, publish, receive and the copy out of shared memory) adds to the
    /// plant's own time, and the median of the rounds' differences, which a burst of load in a
    /// few rounds moves less. It does not shrink with the plant, so it sets the ratio a faster
    /// plant gets: with a 10 µs block, 4 µs of transport is 71 %.
    ///
    /// Then what makes up the transport: a typical block's (the difference of the median blocks),
    /// and what the slow blocks (more than [`SLOW`] over the median) add per block. Measured on
    /// the 2-core development machine (issue 17), in runs of 12,000 blocks each way: a typical
    /// block's transport was 3.2-3.9 µs, and the slow blocks (1-16 % of them) added 1-19 µs per
    /// block, at load averages of 0.5-6 (other sessions built and tested on the same cores).
    /// Measured before on an idle machine, the sums gave 408x against 634x in-process: 8.7 µs
    /// of transport beside 15.8 µs of plant, so most of the transport is in the slow blocks.
    ///
    /// With the spinning hand-off of `alc_plant::ipc` (issue 17), sampling the CPU of both
    /// processes during the rounds: with the plant and this client on two CPUs a typical block's
    /// transport was 2.9 µs (of it about 1 µs the step request's send, 1 µs the copy of the
    /// block out of the other CPU's cache, 1 µs the two hand-offs), with both on one CPU
    /// (which the scheduler chose in most runs while another helper's builds held the other
    /// CPU) 4.6 µs, two task switches a block. The slow blocks are then the other load taking a
    /// CPU from one of the two sides. The in-process rounds run wherever this thread is and the
    /// plant process wherever the scheduler puts it, and the guest's two vCPUs do not run at one
    /// speed (`taskset -c 0 alc bench` gave 155 and 104 ns a step one minute apart): so the
    /// ratio moves with the CPUs too, up to 112 % in one run, with the plant's block at 11 µs in
    /// its process and 19 µs in-process. Pinning the two sides, swapped every round, was tried
    /// and measured worse on both sides (each migration starts a round with cold caches, and a
    /// pinned process cannot move away from other load): not kept. Placed as [`Placement`] says
    /// (the plant process and the in-process rounds on one CPU, this client on the other, never
    /// swapped), five runs on 2 idle cores gave ratios of 66–79 % (transport 3.9–6.0 µs a block),
    /// against 41–79 % unplaced in the same hour.
    fn line(&self, rate_hz: f64, load: &str) -> String {
        let total = |v: &[f64]| v.iter().sum::<f64>();
        let (local_s, ipc_s) = (total(&self.in_process_s), total(&self.ipc_s));
        let rounds = self.ipc_s.len();
        let ipc = Self::factor(rounds, ipc_s, rate_hz);
        let local = Self::factor(rounds, local_s, rate_hz);
        let rounds_of = |f: fn(f64, f64) -> f64| {
            let v = self.in_process_s.iter().zip(&self.ipc_s);
            median(v.map(|(&l, &i)| f(l, i)).collect())
        };
        let ratio = rounds_of(|l, i| l / i);
        let transport_us = rounds_of(|l, i| (i - l) / ROUND_BLOCKS as f64 * 1e6);
        let blocks = (rounds * ROUND_BLOCKS) as f64;
        let typical = median(self.ipc_block_s.clone());
        let typical_us = (typical - median(self.in_process_block_s.clone())) * 1e6;
        let slow: Vec<f64> = self
            .ipc_block_s
            .iter()
            .map(|b| b - typical)
            .filter(|&extra| extra > SLOW.as_secs_f64())
            .collect();
        let slow_us = slow.iter().sum::<f64>() / blocks * 1e6;
        format!(
            "alc-sim --pace max with one subscriber: {:.0} blocks/s = {ipc:.0}x real time; \
             in-process in the same {rounds} alternating rounds of {ROUND_BLOCKS} blocks \
             {local:.0}x; ratio {:.0} % \
             (median of the rounds {:.0} %); transport {:.1} us per block (median of the \
             rounds {transport_us:.1} us) beside {:.1} us of plant: {typical_us:.1} us in a \
             typical block, and {:.1} % of the blocks over {} us slower add {slow_us:.1} us \
             (load average {load})",
            blocks / ipc_s,
            100.0 * ipc / local,
            100.0 * ratio,
            (ipc_s - local_s) / blocks * 1e6,
            local_s / blocks * 1e6,
            100.0 * slow.len() as f64 / blocks,
            SLOW.as_micros(),
        )
    }
}

/// The median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The 1, 5 and 15 minute load averages, as the OS gives them (`?` where it does not).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|text| {
            text.split_whitespace()
                .take(3)
                .collect::<Vec<_>>()
                .join(" ")
        })
        .unwrap_or_else(|| "?".into())
}
