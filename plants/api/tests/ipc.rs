//! The iceoryx2 transport against a small deterministic plant, served on a thread or in a child
//! process (this test binary, re-run as `child_process`).
//!
//! Every test uses its own plant name (pid and a counter), so the tests run in parallel.
#![cfg(feature = "ipc")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command as Process, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use alc_plant::ipc::{
    ClientConfig, IpcError, IpcPlant, LEASE_TAKEN, OBSERVE_ONLY, Pace, PaceStats, ServeConfig,
    Server, WATCHDOG_COMMAND_ID, list_plants,
};
use alc_plant::{
    Ack, BLOCK_LEN, Command, CommandKind, PROTOCOL_VERSION, Plant, PlantError, PlantInfo,
    PlantKind, PlantLimits, SampleBlock, ShakerSettings, StatusFlags,
};

/// The liveness requirement: a dead or stalled plant is reported within this silence.
const LIVENESS: Duration = Duration::from_millis(200);
/// Slack on [`LIVENESS`] for a loaded 2-core machine.
const TOLERANCE: Duration = Duration::from_millis(100);
/// Generous bound for things that have no timing requirement.
const PATIENCE: Duration = Duration::from_secs(2);

/// A plant name no other test (or concurrent test run) uses.
fn unique(tag: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "t{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A deterministic plant. Sample `k` of channel `c` (counted over all channels in block order)
/// is `k + 1e6 c`, except the truth housing acceleration, which counts the all-stops received.
/// It echoes the shaker settings and the last command's id, and refuses a negative amplitude.
struct Ramp {
    info: PlantInfo,
    next_sample: u64,
    seq: u64,
    settings: ShakerSettings,
    last_command_id: u64,
    all_stops: u64,
    commands: Vec<Command>,
    /// The block with this `seq` carries another protocol version.
    bad_version_at: Option<u64>,
    /// The block with this `seq` carries a sample rate of NaN.
    bad_rate_at: Option<u64>,
    /// While set, the plant produces no block (it times out).
    stalled: Arc<AtomicBool>,
    /// The plant writes neither the NaN of its missing channels nor the truth housing
    /// acceleration: it leaves what the block it is given holds there.
    partial: bool,
}

fn ramp() -> Ramp {
    Ramp {
        info: PlantInfo {
            name: "ramp".to_string(),
            kind: PlantKind::Sim,
            sample_rate_hz: 10_000.0,
            accelerometers: 4,
            has_truth: true,
            limits: PlantLimits {
                shaker_force_n: 100.0,
                coil_current_a: 5.0,
                nominal_gap_m: 0.5e-3,
                touchdown_gap_m: 0.1e-3,
                accel_range_m_s2: 200.0,
                housing_mass_kg: 12.5,
                freq_min_rad_s: 10.0,
                freq_max_rad_s: 15_000.0,
                static_min_n: 0.0,
                static_max_n: 100.0,
                design_preload_n: 25.0,
            },
        },
        next_sample: 0,
        seq: 0,
        settings: ShakerSettings::default(),
        last_command_id: 0,
        all_stops: 0,
        commands: Vec::new(),
        bad_version_at: None,
        bad_rate_at: None,
        stalled: Arc::new(AtomicBool::new(false)),
        partial: false,
    }
}

impl Plant for Ramp {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        self.commands.push(command);
        let s = &mut self.settings;
        match command.kind {
            CommandKind::SetFrequency { freq_rad_s } => s.freq_rad_s = freq_rad_s,
            CommandKind::Excitation { amplitude_n, .. } if amplitude_n < 0.0 => {
                return Ok(Ack::refused(
                    command.id,
                    self.next_sample,
                    "negative amplitude",
                ));
            }
            CommandKind::Excitation {
                amplitude_n,
                phase_deg,
                static_n,
            } => {
                s.excitation_amplitude_n = amplitude_n;
                s.excitation_phase_deg = phase_deg;
                s.static_n = static_n;
            }
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => {
                s.cancellation_amplitude_n = amplitude_n;
                s.cancellation_phase_deg = phase_deg;
            }
            CommandKind::AllStop => {
                s.excitation_amplitude_n = 0.0;
                s.static_n = 0.0;
                s.cancellation_amplitude_n = 0.0;
                self.all_stops += 1;
            }
            _ => {}
        }
        self.last_command_id = command.id;
        Ok(Ack::accepted(command.id, self.next_sample))
    }

    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        if self.stalled.load(Ordering::Relaxed) {
            return Err(PlantError::Timeout(timeout));
        }
        if !self.partial {
            *out = SampleBlock::empty();
        }
        let k0 = self.next_sample;
        let mut c = 0;
        let mut fill = |channel: &mut [f64; BLOCK_LEN]| {
            for (i, x) in channel.iter_mut().enumerate() {
                *x = (k0 + i as u64) as f64 + 1e6 * c as f64;
            }
            c += 1;
        };
        out.accel_m_s2.iter_mut().for_each(&mut fill);
        out.gap_m.iter_mut().for_each(&mut fill);
        out.coil_current_a.iter_mut().for_each(&mut fill);
        out.rel_disp_m.iter_mut().for_each(&mut fill);
        out.shaker_force_n.iter_mut().for_each(&mut fill);
        fill(&mut out.truth_bearing_force_n);
        if !self.partial {
            out.truth_housing_accel_m_s2 = [self.all_stops as f64; BLOCK_LEN];
        }
        let h = &mut out.header;
        h.seq = self.seq;
        h.first_sample = k0;
        h.sample_rate_hz = self.info.sample_rate_hz;
        h.last_command_id = self.last_command_id;
        h.settings = self.settings;
        h.flags
            .set(StatusFlags::LEVITATING | StatusFlags::TRUTH_VALID);
        if self.bad_version_at == Some(self.seq) {
            h.protocol_version = PROTOCOL_VERSION + 1;
        }
        if self.bad_rate_at == Some(self.seq) {
            h.sample_rate_hz = f64::NAN;
        }
        self.seq += 1;
        self.next_sample += BLOCK_LEN as u64;
        Ok(())
    }
}

fn all_stops_in(block: &SampleBlock) -> u64 {
    block.truth_housing_accel_m_s2[0] as u64
}

fn config(pace: Pace) -> ServeConfig {
    ServeConfig {
        pace,
        log: false,
        ..ServeConfig::default()
    }
}

/// A plant served on a thread of this process.
struct Served {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<(Ramp, PaceStats)>>,
}

fn serve_on_thread(name: &str, plant: Ramp, pace: Pace) -> Served {
    serve_with(name, plant, config(pace))
}

fn serve_with(name: &str, plant: Ramp, config: ServeConfig) -> Served {
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let (name, flag) = (name.to_string(), stop.clone());
    let thread = thread::spawn(move || {
        let mut server = match Server::new(plant, &name, config) {
            Ok(server) => server,
            Err(e) => {
                ready_tx.send(Err(e.to_string())).unwrap();
                panic!("serve '{name}'");
            }
        };
        ready_tx.send(Ok(())).unwrap();
        server.run_until(&flag).unwrap();
        let stats = server.stats();
        (server.into_plant(), stats)
    });
    ready_rx.recv().unwrap().unwrap();
    Served {
        stop,
        thread: Some(thread),
    }
}

impl Served {
    /// Stops serving and returns the plant.
    fn stop(self) -> Ramp {
        self.stop_with_stats().0
    }

    /// Stops serving and returns the plant and its pace statistics.
    fn stop_with_stats(mut self) -> (Ramp, PaceStats) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A child process running this test binary as `child_process`.
struct ChildProcess(Child);

impl ChildProcess {
    /// Starts `role` for plant `name` and waits until it says it is ready.
    fn spawn(role: &str, name: &str) -> Self {
        let mut child = Process::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "child_process",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("ALC_IPC_CHILD", role)
            .env("ALC_IPC_NAME", name)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let mut lines = BufReader::new(stdout).lines();
        loop {
            match lines.next() {
                // The harness prints "test child_process ... " before the child's own output.
                Some(Ok(line)) if line.ends_with("ready") => break,
                Some(Ok(_)) => {}
                _ => {
                    let _ = child.kill();
                    panic!("child '{role}' of '{name}' ended before it was ready");
                }
            }
        }
        // Keep draining its output so that it never blocks on a full pipe.
        thread::spawn(move || lines.for_each(drop));
        ChildProcess(child)
    }

    /// `kill -9`, and reap it (an unreaped child can look alive).
    fn kill(mut self) {
        self.0.kill().unwrap();
        self.0.wait().unwrap();
    }

    /// `kill -TERM`, and wait for it to end; whether it ended successfully.
    fn terminate(mut self) -> bool {
        let pid = self.0.id().to_string();
        assert!(
            Process::new("kill")
                .args(["-TERM", &pid])
                .status()
                .unwrap()
                .success()
        );
        self.0.wait().unwrap().success()
    }
}

impl Drop for ChildProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The other side of [`ChildProcess`]: does nothing in a normal test run.
#[test]
fn child_process() {
    let (Ok(role), Ok(name)) = (
        std::env::var("ALC_IPC_CHILD"),
        std::env::var("ALC_IPC_NAME"),
    ) else {
        return;
    };
    // Never outlive a test that forgot this process.
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    thread::spawn(move || {
        thread::sleep(Duration::from_secs(20));
        flag.store(true, Ordering::Relaxed);
    });
    match role.as_str() {
        "plant" => {
            let mut server = Server::new(ramp(), &name, config(Pace::Realtime)).unwrap();
            println!("ready");
            server.run_until(&stop).unwrap();
        }
        "commander" => {
            let mut plant = IpcPlant::connect(&name, ClientConfig::default()).unwrap();
            assert!(plant.holds_lease());
            let ack = plant.command(excitation(1, 10.0)).unwrap();
            assert!(ack.accepted, "{ack:?}");
            println!("ready");
            let mut block = SampleBlock::empty();
            while !stop.load(Ordering::Relaxed) {
                let _ = plant.next_block(&mut block, Duration::from_secs(1));
            }
        }
        role => panic!("unknown role '{role}'"),
    }
}

fn excitation(id: u64, amplitude_n: f64) -> Command {
    Command {
        id,
        kind: CommandKind::Excitation {
            amplitude_n,
            phase_deg: 30.0,
            static_n: 5.0,
        },
    }
}

fn connect(name: &str) -> IpcPlant {
    IpcPlant::connect(name, ClientConfig::default()).unwrap()
}

/// A client that takes the lease of plant `name`, and then one that only observes it.
fn commander_and_observer(name: &str) -> (IpcPlant, IpcPlant) {
    let commander = connect(name);
    let watch_only = ClientConfig {
        observe_only: true,
        ..ClientConfig::default()
    };
    (commander, IpcPlant::connect(name, watch_only).unwrap())
}

/// Reads blocks until `until` holds for one, which is returned.
fn read_until(plant: &mut IpcPlant, mut until: impl FnMut(&SampleBlock) -> bool) -> SampleBlock {
    let deadline = Instant::now() + PATIENCE;
    let mut block = SampleBlock::empty();
    loop {
        assert!(
            Instant::now() < deadline,
            "no such block within {PATIENCE:?}"
        );
        plant.next_block(&mut block, PATIENCE).unwrap();
        if until(&block) {
            return block;
        }
    }
}

#[test]
fn a_client_gets_the_blocks_the_plant_made() {
    let name = unique("blocks");
    let served = serve_on_thread(&name, ramp(), Pace::Realtime);
    let mut client = connect(&name);
    assert_eq!(client.describe(), &ramp().info);
    assert_eq!(client.pace(), Pace::Realtime);

    let mut reference = ramp();
    let mut expected = SampleBlock::empty();
    let mut block = SampleBlock::empty();
    client.next_block(&mut block, PATIENCE).unwrap();
    // The first blocks may be history from before the client connected: start where it starts.
    for _ in 0..=block.header.seq {
        reference.next_block(&mut expected, PATIENCE).unwrap();
    }
    assert_eq!(block, expected);
    for _ in 0..20 {
        client.next_block(&mut block, PATIENCE).unwrap();
        reference.next_block(&mut expected, PATIENCE).unwrap();
        assert_eq!(block, expected, "block {}", expected.header.seq);
    }
    assert_eq!(client.stats().blocks_missed, 0);
    assert_eq!(client.stats().blocks, 21);
    drop(client);
    served.stop();
}

#[test]
fn a_command_round_trips_with_its_effective_sample() {
    let name = unique("command");
    let served = serve_on_thread(&name, ramp(), Pace::Realtime);
    let mut client = connect(&name);
    assert!(client.holds_lease());
    let before = read_until(&mut client, |_| true);

    let ack = client.command(excitation(1, 10.0)).unwrap();
    assert!(ack.accepted, "{ack:?}");
    assert_eq!(ack.command_id, 1);
    assert_eq!(ack.effective_sample % BLOCK_LEN as u64, 0);
    assert!(ack.effective_sample > before.header.first_sample, "{ack:?}");
    let refused = client.command(excitation(2, -1.0)).unwrap();
    assert!(!refused.accepted);
    assert_eq!(refused.reason(), "negative amplitude");

    // The command takes effect at the first sample of the next block the plant computes.
    let after = read_until(&mut client, |b| {
        if b.header.last_command_id == 0 {
            assert!(
                b.header.first_sample < ack.effective_sample,
                "{:?}",
                b.header
            );
        }
        b.header.last_command_id != 0
    });
    assert_eq!(after.header.first_sample, ack.effective_sample);
    assert_eq!(after.header.last_command_id, 1);
    assert_eq!(after.header.settings.excitation_amplitude_n, 10.0);
    drop(client);
    let plant = served.stop();
    assert_eq!(
        plant.commands[..2],
        [excitation(1, 10.0), excitation(2, -1.0)]
    );
}

/// One step of a scripted run: read a block, pause, or send a command.
#[allow(clippy::large_enum_variant)] // a short script of these
#[derive(Clone, Copy)]
enum Step {
    Block,
    Pause,
    Send(Command),
}

#[derive(Debug, PartialEq)]
enum Outcome {
    Block(Box<SampleBlock>),
    Ack(Ack),
}

fn run_script(plant: &mut dyn Plant, script: &[Step]) -> Vec<Outcome> {
    let mut outcomes = Vec::new();
    for step in script {
        match *step {
            Step::Block => {
                let mut block = Box::new(SampleBlock::empty());
                plant.next_block(&mut block, PATIENCE).unwrap();
                outcomes.push(Outcome::Block(block));
            }
            // Longer than a heartbeat interval: lease renewals must not reach the plant.
            Step::Pause => thread::sleep(Duration::from_millis(150)),
            Step::Send(command) => outcomes.push(Outcome::Ack(plant.command(command).unwrap())),
        }
    }
    outcomes
}

#[test]
fn lockstep_gives_the_samples_of_the_in_process_plant() {
    use Step::*;
    let script = [
        Block,
        Block,
        Send(excitation(1, 10.0)),
        Block,
        Pause,
        Block,
        Send(Command {
            id: 2,
            kind: CommandKind::SetFrequency { freq_rad_s: 100.0 },
        }),
        Send(Command {
            id: 3,
            kind: CommandKind::Cancellation {
                amplitude_n: 3.0,
                phase_deg: -90.0,
            },
        }),
        Block,
        Send(excitation(4, -2.0)),
        Pause,
        Send(Command {
            id: 5,
            kind: CommandKind::AllStop,
        }),
        Block,
        Block,
    ];
    let in_process = run_script(&mut ramp(), &script);

    let name = unique("lockstep");
    let served = serve_on_thread(&name, ramp(), Pace::Lockstep);
    let mut client = connect(&name);
    assert_eq!(client.pace(), Pace::Lockstep);
    let over_ipc = run_script(&mut client, &script);
    drop(client);
    let plant = served.stop();

    assert_eq!(over_ipc, in_process);
    let acks: Vec<u64> = over_ipc
        .iter()
        .filter_map(|o| match o {
            Outcome::Ack(ack) => Some(ack.effective_sample),
            Outcome::Block(_) => None,
        })
        .collect();
    assert_eq!(acks, [200, 400, 400, 500, 500]);
    // The plant saw the commands and nothing else; the lease watchdog ramped it down only when
    // the client left, after the script.
    let ids: Vec<u64> = plant.commands.iter().map(|c| c.id).collect();
    assert_eq!(ids[..5], [1, 2, 3, 4, 5]);
    assert!(
        ids[5..].iter().all(|&id| id == WATCHDOG_COMMAND_ID),
        "{ids:?}"
    );
    assert_eq!(plant.seq, 7, "a block was computed that nobody asked for");
}

/// The plant writes each block in place, into a shared-memory chunk that earlier blocks used
/// (the chunks cycle through the telemetry history and the receive buffers): every block a
/// commander asked for, and every block an observer holds, is still the in-process plant's
/// block of its `seq`, bit for bit, and a command sent after block `k` applies from block `k + 1`.
#[test]
fn lockstep_blocks_written_in_place_are_exactly_the_plants_blocks() {
    let name = unique("lockstep-in-place");
    let served = serve_on_thread(&name, ramp(), Pace::Lockstep);
    let (mut commander, mut observer) = commander_and_observer(&name);
    let mut local = ramp();
    let mut expected = Vec::new();
    let mut block = SampleBlock::empty();
    let mut observed = 0;
    for k in 0..300u64 {
        if k % 40 == 7 {
            let command = excitation(1000 + k, k as f64);
            let ack = commander.command(command).unwrap();
            assert_eq!(ack, local.command(command).unwrap(), "block {k}");
        }
        let mut want = SampleBlock::empty();
        local.next_block(&mut want, PATIENCE).unwrap();
        commander.next_block(&mut block, PATIENCE).unwrap();
        assert_eq!(block, want, "block {k}");
        if k % 40 == 8 {
            assert_eq!(block.header.last_command_id, 1000 + k - 1, "block {k}");
        }
        expected.push(want);
        // The observer falls behind (its buffer of 64 overflows) and catches up now and then.
        if k % 100 == 99 {
            while let Ok(()) = observer.next_block(&mut block, Duration::from_millis(5)) {
                let seq = block.header.seq as usize;
                block.header.flags.0 &= !StatusFlags::GAP_BEFORE;
                assert_eq!(block, expected[seq], "the observer's block {seq}");
                observed += 1;
            }
        }
    }
    assert!(observed >= 64, "the observer saw {observed} blocks");
    drop((commander, observer));
    served.stop();
}

/// The lockstep hand-off polls, then sleeps until woken (`ipc::poll`): a commander that pauses
/// between steps for no time, for less than a poll, for longer than the plant's poll (300 µs,
/// after which the plant sleeps) and for longer than its own, gets every block it asks for, in
/// order, each the in-process plant's block of its `seq`, with no gap flagged, and the plant
/// computes no block nobody asked for.
#[test]
fn lockstep_steps_after_pauses_of_every_length_lose_and_reorder_nothing() {
    let pauses = [
        Duration::ZERO,
        Duration::from_micros(5),
        Duration::from_micros(60),
        Duration::from_micros(400),
        Duration::from_millis(3),
    ];
    let name = unique("lockstep-pauses");
    let served = serve_on_thread(&name, ramp(), Pace::Lockstep);
    let mut client = connect(&name);
    let mut local = ramp();
    let mut block = SampleBlock::empty();
    let mut want = SampleBlock::empty();
    let steps = 400u64;
    for k in 0..steps {
        let pause = pauses[(k as usize / 3) % pauses.len()];
        if pause > Duration::ZERO {
            thread::sleep(pause);
        }
        local.next_block(&mut want, PATIENCE).unwrap();
        client.next_block(&mut block, PATIENCE).unwrap();
        assert_eq!(block.header.seq, k);
        assert!(
            !block.header.flags.has(StatusFlags::GAP_BEFORE),
            "block {k}"
        );
        assert_eq!(block, want, "block {k}");
    }
    assert_eq!(client.stats().blocks, steps);
    assert_eq!(client.stats().blocks_missed, 0);
    drop(client);
    let (plant, stats) = served.stop_with_stats();
    assert_eq!(
        plant.seq, steps,
        "a block was computed that nobody asked for"
    );
    assert_eq!(stats.blocks, steps);
}

/// The block a served plant is given to fill is an empty one (every channel NaN), as an
/// in-process caller's fresh block is, not the memory of an earlier block: a plant that leaves a
/// channel untouched sends NaN there, block after block, while the chunks cycle.
#[test]
fn a_served_plant_fills_an_empty_block() {
    let name = unique("lockstep-partial");
    let served = serve_on_thread(
        &name,
        Ramp {
            partial: true,
            ..ramp()
        },
        Pace::Lockstep,
    );
    let mut commander = connect(&name);
    let mut local = ramp();
    let mut block = SampleBlock::empty();
    for k in 0..200 {
        let mut want = SampleBlock::empty();
        local.next_block(&mut want, PATIENCE).unwrap();
        want.truth_housing_accel_m_s2 = [f64::NAN; BLOCK_LEN];
        commander.next_block(&mut block, PATIENCE).unwrap();
        assert!(
            block.truth_housing_accel_m_s2.iter().all(|x| x.is_nan()),
            "block {k}: {:?}",
            &block.truth_housing_accel_m_s2[..3]
        );
        assert_eq!(block.gap_m, want.gap_m, "block {k}");
        assert_eq!(block.header, want.header, "block {k}");
    }
    drop(commander);
    served.stop();
}

#[test]
fn an_observer_of_a_lockstep_plant_sees_the_commanded_blocks_and_waits() {
    let name = unique("lockstep-observer");
    let served = serve_on_thread(&name, ramp(), Pace::Lockstep);
    let (mut commander, mut observer) = commander_and_observer(&name);
    let mut block = SampleBlock::empty();
    for seq in 0..3 {
        commander.next_block(&mut block, PATIENCE).unwrap();
        observer.next_block(&mut block, PATIENCE).unwrap();
        assert_eq!(block.header.seq, seq);
    }
    // The plant stands still while its commander does not step: not a lost plant.
    let err = observer
        .next_block(&mut block, LIVENESS + TOLERANCE)
        .unwrap_err();
    assert!(matches!(err, PlantError::Timeout(_)), "{err}");
    let refused = observer.command(excitation(1, 1.0)).unwrap();
    assert_eq!(refused.reason(), OBSERVE_ONLY);
    drop((commander, observer));
    served.stop();
}

#[test]
fn a_second_client_only_observes_until_the_first_leaves() {
    let name = unique("observer");
    let served = serve_on_thread(&name, ramp(), Pace::Realtime);
    let mut first = connect(&name);
    let mut second = connect(&name);
    assert!(first.holds_lease());
    assert!(!second.holds_lease());

    assert!(first.command(excitation(1, 10.0)).unwrap().accepted);
    let refused = second.command(excitation(1, 50.0)).unwrap();
    assert!(!refused.accepted);
    assert_eq!(refused.reason(), LEASE_TAKEN);
    // The observer reads the blocks, with the commander's settings.
    let block = read_until(&mut second, |b| b.header.last_command_id == 1);
    assert_eq!(block.header.settings.excitation_amplitude_n, 10.0);
    let entry = list_plants().unwrap().into_iter().find(|e| e.name == name);
    assert!(entry.unwrap().controlled);

    // The commander leaves: the plant ramps its shakers down and keeps running.
    drop(first);
    let block = read_until(&mut second, |b| all_stops_in(b) == 1);
    assert!(block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    assert!(block.header.flags.has(StatusFlags::LEVITATING));
    assert_eq!(block.header.settings.excitation_amplitude_n, 0.0);
    assert_eq!(block.header.last_command_id, WATCHDOG_COMMAND_ID);

    // The observer can take control now.
    let ack = second.command(excitation(2, 20.0)).unwrap();
    assert!(ack.accepted, "{ack:?}");
    assert!(second.holds_lease());
    let block = read_until(&mut second, |b| b.header.last_command_id == 2);
    assert!(!block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    drop(second);
    let plant = served.stop();
    let mut stops = plant
        .commands
        .iter()
        .filter(|c| c.kind == CommandKind::AllStop);
    assert!(stops.all(|c| c.id == WATCHDOG_COMMAND_ID));
}

#[test]
fn a_silent_commander_loses_its_shakers_after_500_ms() {
    let name = unique("silent");
    let served = serve_on_thread(&name, ramp(), Pace::Realtime);
    let mut commander = connect(&name);
    let mut observer = connect(&name);
    assert!(commander.command(excitation(1, 10.0)).unwrap().accepted);

    // Reading blocks renews the lease: longer than the lease timeout, and no trip.
    let reading = Instant::now();
    let mut block = SampleBlock::empty();
    while reading.elapsed() < Duration::from_millis(700) {
        commander.next_block(&mut block, PATIENCE).unwrap();
        assert_eq!(all_stops_in(&block), 0);
    }
    // Silence: the plant ramps the shakers down, no earlier than the lease timeout after the
    // last heartbeat (which went out at most a heartbeat interval, 100 ms, before now).
    let silent = Instant::now();
    let block = read_until(&mut observer, |b| all_stops_in(b) == 1);
    assert!(
        silent.elapsed() >= Duration::from_millis(390),
        "{:?}",
        silent.elapsed()
    );
    assert!(block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    assert_eq!(block.header.settings.excitation_amplitude_n, 0.0);

    // A live commander keeps its lease; its next command is carried out.
    assert!(commander.holds_lease());
    assert!(commander.command(excitation(2, 10.0)).unwrap().accepted);
    let block = read_until(&mut commander, |b| b.header.last_command_id == 2);
    assert!(!block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    drop((commander, observer));
    served.stop();
}

#[test]
fn a_killed_commander_frees_the_lease_and_the_plant_ramps_down() {
    let name = unique("killed-commander");
    let served = serve_on_thread(&name, ramp(), Pace::Realtime);
    let commander = ChildProcess::spawn("commander", &name);
    let mut observer = connect(&name);
    assert!(!observer.holds_lease());
    let refused = observer.command(excitation(1, 50.0)).unwrap();
    assert_eq!(refused.reason(), LEASE_TAKEN);
    read_until(&mut observer, |b| {
        b.header.settings.excitation_amplitude_n == 10.0
    });

    commander.kill();
    let killed = Instant::now();
    let block = read_until(&mut observer, |b| all_stops_in(b) == 1);
    println!(
        "ramped down {:?} after the commander was killed",
        killed.elapsed()
    );
    assert!(block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    assert_eq!(block.header.settings.excitation_amplitude_n, 0.0);
    let ack = observer.command(excitation(2, 20.0)).unwrap();
    assert!(ack.accepted, "{ack:?}");
    drop(observer);
    served.stop();
}

#[test]
fn a_stalled_plant_is_reported_lost_within_200_ms_and_found_again() {
    let name = unique("stalled");
    let plant = ramp();
    let stalled = plant.stalled.clone();
    let served = serve_on_thread(&name, plant, Pace::Realtime);
    let mut client = connect(&name);
    let mut block = SampleBlock::empty();
    for _ in 0..3 {
        client.next_block(&mut block, PATIENCE).unwrap();
    }

    stalled.store(true, Ordering::Relaxed);
    let mut last_block = Instant::now();
    let err = loop {
        match client.next_block(&mut block, PATIENCE) {
            Ok(()) => last_block = Instant::now(),
            Err(e) => break e,
        }
    };
    let silent = last_block.elapsed();
    println!("stalled plant reported lost {silent:?} after its last block: {err}");
    assert!(matches!(err, PlantError::Lost(_)), "{err}");
    assert!(
        err.to_string().contains("is alive but sent no block"),
        "{err}"
    );
    assert!(
        silent >= LIVENESS - Duration::from_millis(10),
        "lost after {silent:?}"
    );
    assert!(silent <= LIVENESS + TOLERANCE, "lost after {silent:?}");

    // The plant recovers: the client reports the reconnection once, then reads on.
    stalled.store(false, Ordering::Relaxed);
    let err = client.next_block(&mut block, PATIENCE).unwrap_err();
    assert!(err.to_string().contains("running again"), "{err}");
    assert_eq!(client.reconnections(), 1);
    client.next_block(&mut block, PATIENCE).unwrap();
    drop(client);
    served.stop();
}

#[test]
fn a_killed_plant_is_lost_within_200_ms_and_its_successor_found() {
    let name = unique("killed-plant");
    let plant = ChildProcess::spawn("plant", &name);
    let mut client = connect(&name);
    assert!(client.command(excitation(7, 10.0)).unwrap().accepted);
    let mut block = read_until(&mut client, |b| b.header.last_command_id == 7);
    let mut last_block = Instant::now();
    assert!(list_plants().unwrap().iter().any(|e| e.name == name));

    plant.kill();
    let killed = Instant::now();
    // Its services are still there (this client holds them), but its node is dead.
    assert!(!list_plants().unwrap().iter().any(|e| e.name == name));
    let err = loop {
        match client.next_block(&mut block, PATIENCE) {
            Ok(()) => last_block = Instant::now(),
            Err(e) => break e,
        }
    };
    let silent = last_block.elapsed();
    let dead = killed.elapsed();
    println!("killed plant reported lost {dead:?} after its death: {err}");
    assert!(matches!(err, PlantError::Lost(_)), "{err}");
    assert!(err.to_string().contains("died"), "{err}");
    assert!(silent <= LIVENESS + TOLERANCE, "lost after {silent:?}");
    assert!(dead <= LIVENESS + TOLERANCE, "lost {dead:?} after the kill");
    let err = client
        .next_block(&mut block, Duration::from_millis(50))
        .unwrap_err();
    assert!(matches!(err, PlantError::Lost(_)), "{err}");

    // A new plant of the same name, with no manual clean-up.
    let _successor = ChildProcess::spawn("plant", &name);
    let err = client.next_block(&mut block, PATIENCE).unwrap_err();
    assert!(err.to_string().contains("running again"), "{err}");
    assert_eq!(client.reconnections(), 1);
    // Nothing was replayed onto it.
    client.next_block(&mut block, PATIENCE).unwrap();
    assert_eq!(block.header.last_command_id, 0);
    assert_eq!(block.header.settings, ShakerSettings::default());
    assert!(client.holds_lease());
    assert!(client.command(excitation(8, 10.0)).unwrap().accepted);
    // A new client (the next run) finds it too.
    let next_run = connect(&name);
    assert!(!next_run.holds_lease());
}

#[test]
fn a_plant_ended_by_sigterm_leaves_cleanly() {
    let name = unique("sigterm");
    let plant = ChildProcess::spawn("plant", &name);
    let mut client = connect(&name);
    let mut block = read_until(&mut client, |_| true);
    assert!(plant.terminate(), "the plant did not end cleanly");
    // Its ports are gone at once: no need to wait out the liveness deadline.
    let gone = Instant::now();
    let err = loop {
        match client.next_block(&mut block, PATIENCE) {
            Ok(()) => {}
            Err(e) => break e,
        }
    };
    assert!(err.to_string().contains("has stopped"), "{err}");
    assert!(gone.elapsed() < LIVENESS, "{:?}", gone.elapsed());
    assert!(!list_plants().unwrap().iter().any(|e| e.name == name));
}

#[test]
fn malformed_blocks_and_other_protocol_versions_are_refused() {
    let name = unique("protocol");
    let mut plant = ramp();
    plant.bad_version_at = Some(3);
    plant.bad_rate_at = Some(5);
    let served = serve_on_thread(&name, plant, Pace::Lockstep);
    let mut client = connect(&name);
    let mut block = SampleBlock::empty();
    let mut results = Vec::new();
    for _ in 0..7 {
        results.push(
            client
                .next_block(&mut block, PATIENCE)
                .map(|()| {
                    (
                        block.header.seq,
                        block.header.flags.has(StatusFlags::GAP_BEFORE),
                    )
                })
                .map_err(|e| e.to_string()),
        );
    }
    let mismatch = format!(
        "protocol version mismatch: ours {PROTOCOL_VERSION}, the plant's {}",
        PROTOCOL_VERSION + 1
    );
    let malformed = "malformed data from the plant: sample rate 'NaN' is not a positive number";
    assert_eq!(
        results,
        [
            Ok((0, false)),
            Ok((1, false)),
            Ok((2, false)),
            Err(mismatch),
            Ok((4, true)),
            Err(malformed.to_string()),
            Ok((6, true)),
        ]
    );
    assert_eq!(client.stats().blocks_refused, 2);
    drop(client);
    served.stop();
}

#[test]
fn discovery_lists_the_running_plants_only() {
    let name = unique("discovery");
    let served = serve_on_thread(&name, ramp(), Pace::Factor(2.0));
    let find = || list_plants().unwrap().into_iter().find(|e| e.name == name);
    let entry = find().unwrap();
    assert_eq!(entry.kind, PlantKind::Sim);
    assert_eq!(entry.sample_rate_hz, 10_000.0);
    assert_eq!(entry.pace, Pace::Factor(2.0));
    assert_eq!(entry.pid, std::process::id());
    assert!(!entry.controlled);

    let client = connect(&name);
    assert!(find().unwrap().controlled);
    // A second plant of the same name is refused.
    match Server::new(ramp(), &name, config(Pace::Realtime)) {
        Err(IpcError::AlreadyRunning { pid, .. }) => assert_eq!(pid, std::process::id()),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("a second plant '{name}' was served"),
    }
    drop(client);
    served.stop();
    assert_eq!(find(), None);

    let absent = ClientConfig {
        connect_timeout: Duration::from_millis(50),
        ..ClientConfig::default()
    };
    let err = IpcPlant::connect(&name, absent).err().unwrap().to_string();
    assert_eq!(err, format!("no plant named '{name}' is running"));
}

/// Speed of the transport with the ramp plant; prints, asserts nothing. Run with
/// `cargo test -p alc-plant --features ipc --release --test ipc -- --ignored --nocapture`.
#[test]
#[ignore = "a benchmark"]
fn speed() {
    let blocks = 20_000;
    let name = unique("speed-lockstep");
    let served = serve_on_thread(&name, ramp(), Pace::Lockstep);
    let mut client = connect(&name);
    let mut block = SampleBlock::empty();
    let start = Instant::now();
    for _ in 0..blocks {
        client.next_block(&mut block, PATIENCE).unwrap();
    }
    let wall_s = start.elapsed().as_secs_f64();
    let plant_s = (blocks * BLOCK_LEN) as f64 / 10_000.0;
    println!(
        "lockstep: {blocks} blocks in {wall_s:.2} s: {:.0} blocks/s, {:.0}x real time, {:.1} us per step",
        blocks as f64 / wall_s,
        plant_s / wall_s,
        wall_s / blocks as f64 * 1e6
    );
    drop(client);
    served.stop();

    for factor in [1.0, 100.0] {
        let name = unique("speed-paced");
        let config = ServeConfig {
            stats_interval: Duration::from_millis(500),
            log: true,
            ..ServeConfig::default()
        };
        let config = ServeConfig {
            pace: Pace::Factor(factor),
            ..config
        };
        let served = serve_with(&name, ramp(), config);
        let mut client = connect(&name);
        let mut latencies = Vec::new();
        let n = if factor > 1.0 { 10_000 } else { 300 };
        for _ in 0..n {
            client.next_block(&mut block, PATIENCE).unwrap();
            latencies.push(client.stats().last_latency_s);
        }
        // History blocks from before the client connected are old: skip them.
        let mut latencies = latencies.split_off(8);
        latencies.sort_by(f64::total_cmp);
        let at = |q: f64| latencies[((latencies.len() - 1) as f64 * q) as usize] * 1e6;
        println!(
            "pace {factor}: publish->receive latency median {:.1} us, p99 {:.1} us, max {:.1} us; missed {}",
            at(0.5),
            at(0.99),
            at(1.0),
            client.stats().blocks_missed
        );
        drop(client);
        let (_, stats) = served.stop_with_stats();
        println!("pace {factor}: {stats:?}");
    }
}
