//! The emulator over the mock plant and the `UdpPlant` on loopback give what the mock plant gives
//! in-process: the same blocks bit for bit, and every command effective at the same sample.

use std::f64::consts::TAU;
use std::time::Duration;

use alc_bridge::{
    ControllerEmulator, EmulatorConfig, EmulatorHandle, FaultConfig, Pace, UdpConfig, UdpPlant,
};
use alc_plant::{Ack, Command, CommandKind, Plant, PlantKind, SampleBlock, StatusFlags};

use super::mock::{CommandLog, MockPlant, same_bits};

/// A block wait no loaded machine exceeds, so that a timeout means a bug.
pub const BLOCK_WAIT: Duration = Duration::from_secs(10);

/// Lockstep, with a watchdog far beyond any scheduling stall (its own tests shorten it).
pub fn lockstep() -> EmulatorConfig {
    EmulatorConfig {
        pace: Pace::Lockstep,
        watchdog_timeout: Duration::from_secs(60),
        ..EmulatorConfig::default()
    }
}

/// A client whose timeouts no scheduling stall reaches (the liveness test uses the defaults).
pub fn patient() -> UdpConfig {
    UdpConfig {
        connect_timeout: Duration::from_secs(10),
        liveness_timeout: Duration::from_secs(10),
        ack_timeout: Duration::from_secs(20),
        ..UdpConfig::default()
    }
}

pub fn start(config: EmulatorConfig) -> (EmulatorHandle<MockPlant>, CommandLog) {
    let plant = MockPlant::new();
    let log = plant.log.clone();
    let emulator = ControllerEmulator::bind(plant, "127.0.0.1:0", config).unwrap();
    (emulator.spawn().unwrap(), log)
}

enum Step {
    Block,
    Cmd(Box<CommandKind>),
}

fn script() -> Vec<Step> {
    use Step::Block as B;
    let cmd = |k: CommandKind| Step::Cmd(Box::new(k));
    vec![
        B,
        B,
        cmd(CommandKind::Levitate { on: true }),
        B,
        cmd(CommandKind::SetFrequency {
            freq_rad_s: TAU * 50.0,
        }),
        cmd(CommandKind::Excitation {
            amplitude_n: 10.0,
            phase_deg: 30.0,
            static_n: 2.0,
        }),
        B,
        B,
        B,
        cmd(CommandKind::Cancellation {
            amplitude_n: 9.5,
            phase_deg: -150.0,
        }),
        cmd(CommandKind::ErrorSeed { seed: 4 }),
        B,
        cmd(CommandKind::AllStop),
        B,
        B,
        B,
        cmd(CommandKind::Excitation {
            amplitude_n: 5.0,
            phase_deg: 0.0,
            static_n: 0.0,
        }),
        B,
        cmd(CommandKind::Heartbeat),
        B,
    ]
}

fn drive(plant: &mut dyn Plant) -> (Vec<SampleBlock>, Vec<Ack>) {
    let mut blocks = Vec::new();
    let mut acks = Vec::new();
    let mut id = 0;
    for step in script() {
        match step {
            Step::Block => {
                let mut b = SampleBlock::empty();
                plant.next_block(&mut b, BLOCK_WAIT).unwrap();
                blocks.push(b);
            }
            Step::Cmd(kind) => {
                id += 1;
                let kind = *kind;
                acks.push(plant.command(Command { id, kind }).unwrap());
            }
        }
    }
    (blocks, acks)
}

fn assert_same_run(direct: &(Vec<SampleBlock>, Vec<Ack>), bridged: &(Vec<SampleBlock>, Vec<Ack>)) {
    assert_eq!(direct.1, bridged.1, "acknowledgements differ");
    assert_eq!(direct.0.len(), bridged.0.len());
    for (i, (a, b)) in direct.0.iter().zip(&bridged.0).enumerate() {
        assert!(
            same_bits(a, b),
            "block {i} differs:\n{:?}\nvs\n{:?}",
            a.header,
            b.header
        );
    }
}

#[test]
fn lockstep_gives_the_blocks_and_command_samples_of_in_process() {
    let direct = drive(&mut MockPlant::new());
    // The run is not trivial: a command took effect mid-run, and one was refused.
    assert!(direct.1.iter().any(|a| a.effective_sample == 300));
    assert!(direct.1.iter().any(|a| !a.accepted));

    let (emulator, log) = start(lockstep());
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let info = plant.describe().clone();
    assert_eq!(info.kind, PlantKind::Hardware);
    assert_eq!(info.name, "mock-rig");
    assert_eq!(info.sample_rate_hz, 10_000.0);
    assert_eq!(info.accelerometers, 1);
    assert!(plant.is_lockstep());
    assert_eq!(plant.version(), alc_bridge::frame::WIRE_VERSION);

    let bridged = drive(&mut plant);
    assert_same_run(&direct, &bridged);
    let stats = plant.stats();
    assert_eq!(stats.blocks_lost, 0);
    assert_eq!(stats.gaps, 0);
    assert_eq!(stats.bad_frames, 0);
    // The plant saw exactly the script's commands: no heartbeat reached it as a command, and
    // the watchdog never fired.
    assert_eq!(log.lock().unwrap().len(), direct.1.len());
    assert_eq!(emulator.stats().watchdog_trips, 0);
}

#[test]
fn the_controller_refuses_a_command_outside_the_rigs_limits_before_it_reaches_the_rig() {
    let (emulator, log) = start(lockstep());
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let limits = plant.describe().limits;
    // The limits travelled in the HELLO_ACK.
    assert_eq!(limits, MockPlant::new().describe().limits);
    let over = CommandKind::Excitation {
        amplitude_n: 90.0,
        phase_deg: 0.0,
        static_n: 20.0,
    };
    let ack = plant.command(Command { id: 1, kind: over }).unwrap();
    assert!(!ack.accepted);
    let want = limits.check_command(&over).unwrap_err().to_string();
    assert_eq!(ack.reason(), want);
    assert!(want.contains("shaker limit '100 N'"), "{want}");
    let ok = CommandKind::Excitation {
        amplitude_n: 80.0,
        phase_deg: 0.0,
        static_n: 20.0,
    };
    assert!(plant.command(Command { id: 2, kind: ok }).unwrap().accepted);
    // Only the command within the limits reached the rig.
    let ids: Vec<u64> = log.lock().unwrap().iter().map(|(c, _)| c.id).collect();
    assert_eq!(ids, [2]);
    // The handle's statistics are a copy taken after each pass of the emulator's loop, so they
    // may lag the acknowledgement by a pass: wait for that pass (bounded), then check.
    let counts = || {
        let s = emulator.stats();
        (s.limit_refusals, s.commands_executed)
    };
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while counts() != (1, 1) && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert_eq!(counts(), (1, 1));
}

#[test]
fn lockstep_under_heavy_loss_still_matches_in_process_thanks_to_retransmission() {
    let direct = drive(&mut MockPlant::new());
    let mut config = lockstep();
    config.faults = FaultConfig {
        seed: 11,
        drop_fraction: 0.3,
        reorder_fraction: 0.1,
        ..FaultConfig::default()
    };
    let (emulator, log) = start(config);
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let bridged = drive(&mut plant);
    assert_same_run(&direct, &bridged);

    let stats = plant.stats();
    let emu = emulator.stats();
    assert!(
        emu.datagrams_dropped > 0 && emu.datagrams_reordered > 0,
        "{emu:?}"
    );
    // Lost acknowledgements were answered again from memory: every command ran exactly once.
    assert!(stats.retransmits > 0, "{stats:?}");
    assert!(emu.duplicate_commands > 0, "{emu:?}");
    let ran: Vec<u64> = log.lock().unwrap().iter().map(|(c, _)| c.id).collect();
    assert_eq!(ran, (1..=direct.1.len() as u64).collect::<Vec<_>>());
    // Lost fragments were asked for again, and nothing was delivered twice or interpolated.
    assert!(
        stats.block_rerequests > 0 && emu.block_resends > 0,
        "{stats:?} {emu:?}"
    );
    assert_eq!(stats.blocks_lost, 0);
}

#[test]
fn lockstep_with_a_delay_beyond_the_retry_intervals_still_matches_in_process() {
    // A 30 ms delay makes the bridge repeat block requests and commands that were not lost: the
    // controller answers them from memory, and the bridge drops what it already has.
    let direct = drive(&mut MockPlant::new());
    let mut config = lockstep();
    config.faults = FaultConfig {
        delay: Duration::from_millis(30),
        ..FaultConfig::default()
    };
    let (emulator, log) = start(config);
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let bridged = drive(&mut plant);
    assert_same_run(&direct, &bridged);
    let stats = plant.stats();
    assert!(
        stats.block_rerequests > 0 && stats.late_fragments > 0,
        "{stats:?}"
    );
    assert!(
        stats.retransmits > 0 && stats.duplicate_acks > 0,
        "{stats:?}"
    );
    assert_eq!(log.lock().unwrap().len(), direct.1.len());
    assert_eq!(stats.blocks_lost, 0);
}

#[test]
fn paced_loss_and_reordering_flag_gaps_count_losses_and_commands_still_get_acked() {
    let config = EmulatorConfig {
        pace: Pace::Factor(4.0),
        watchdog_timeout: Duration::from_secs(60),
        faults: FaultConfig {
            seed: 5,
            drop_fraction: 0.05,
            reorder_fraction: 0.05,
            ..FaultConfig::default()
        },
        ..EmulatorConfig::default()
    };
    let (emulator, log) = start(config);
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    assert!(!plant.is_lockstep());

    let mut seqs = Vec::new();
    let mut gap_flags = Vec::new();
    let mut acks = 0;
    let mut block = SampleBlock::empty();
    for i in 0..150u64 {
        plant.next_block(&mut block, BLOCK_WAIT).unwrap();
        let h = block.header;
        // Each delivered block is whole and the one its sequence number says: no mixing, no
        // interpolation.
        assert_eq!(h.first_sample, h.seq * 100);
        for (j, v) in block.gap_m[0].iter().enumerate() {
            assert_eq!(*v, (h.first_sample + j as u64) as f64);
        }
        seqs.push(h.seq);
        gap_flags.push(h.flags.has(StatusFlags::GAP_BEFORE));
        if i % 10 == 0 {
            let kind = CommandKind::SetFrequency {
                freq_rad_s: i as f64,
            };
            let ack = plant.command(Command { id: i + 1, kind }).unwrap();
            assert!(ack.accepted);
            assert_eq!(ack.command_id, i + 1);
            acks += 1;
        }
    }
    let stats = plant.stats();
    let mut missing = 0;
    let mut expected = 0;
    for (seq, gap) in seqs.iter().zip(&gap_flags) {
        assert!(*seq >= expected, "blocks out of order: {seqs:?}");
        assert_eq!(*gap, *seq > expected, "GAP_BEFORE wrong at block {seq}");
        missing += seq - expected;
        expected = seq + 1;
    }
    assert!(missing > 0, "5 % datagram loss lost no block: {stats:?}");
    assert_eq!(stats.blocks_lost, missing);
    assert_eq!(stats.gaps, gap_flags.iter().filter(|g| **g).count() as u64);
    assert_eq!(stats.blocks, 150);
    // Every command ran exactly once, whatever was lost on the way back.
    assert_eq!(log.lock().unwrap().len(), acks);
    let emu = emulator.stats();
    assert!(
        emu.datagrams_dropped > 0 && emu.datagrams_reordered > 0,
        "{emu:?}"
    );
}
