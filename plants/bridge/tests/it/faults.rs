//! Each fault of the protocol is refused, counted and reported: bad CRC, foreign versions, a
//! controller restart, a silent controller, and a bridge whose heartbeats stop.

use std::time::Duration;

use alc_bridge::frame::{
    BlockRequest, CommandFrame, FaultCode, Heartbeat, Hello, HelloAck, HelloStatus, Message,
    WIRE_VERSION,
};
use alc_bridge::{
    EmulatorConfig, FaultConfig, Pace, RESTART_COMMAND_ID, UdpConfig, UdpPlant, WATCHDOG_COMMAND_ID,
};
use alc_plant::{
    BLOCK_LEN, Command, CommandKind, EXCITATION, Plant, PlantError, PlantLimits, SampleBlock,
    StatusFlags,
};

use super::end_to_end::{BLOCK_WAIT, lockstep, patient, start};
use super::mock::{RAMP_SAMPLES, same_bits};
use super::raw::{Raw, eventually};

fn hello(nonce: u64) -> Message {
    Message::Hello(Hello {
        min_version: WIRE_VERSION,
        max_version: WIRE_VERSION,
        bridge_nonce: nonce,
    })
}

pub fn accept(nonce: u64) -> HelloAck {
    HelloAck {
        status: HelloStatus::Accepted,
        version: WIRE_VERSION,
        min_version: WIRE_VERSION,
        max_version: WIRE_VERSION,
        bridge_nonce: nonce,
        sample_rate_hz: 10_000.0,
        accelerometers: 1,
        has_truth: false,
        block_period_us: 0,
        watchdog_timeout_ms: 250,
        next_block_seq: 0,
        limits: PlantLimits {
            shaker_force_n: 1.0,
            coil_current_a: 1.0,
            nominal_gap_m: 1.0,
            touchdown_gap_m: 1.0,
            accel_range_m_s2: 1.0,
            housing_mass_kg: 1.0,
            freq_min_rad_s: 1.0,
            freq_max_rad_s: 1.0,
            static_min_n: 0.0,
            static_max_n: 1.0,
            design_preload_n: 0.0,
        },
        name: "fake".to_string(),
    }
}

/// A scripted controller on a raw socket: it answers the first HELLO with `answer(nonce)`, then
/// runs `then` with the bridge's address. Returns the thread.
pub fn fake_controller(
    answer: impl FnOnce(u64) -> HelloAck + Send + 'static,
    then: impl FnOnce(&mut Raw, std::net::SocketAddr) + Send + 'static,
) -> (std::net::SocketAddr, std::thread::JoinHandle<()>) {
    fake_controller_on(Raw::bind(), answer, then)
}

/// [`fake_controller`] on a socket of the test's (with a key of its own, say).
pub fn fake_controller_on(
    mut raw: Raw,
    answer: impl FnOnce(u64) -> HelloAck + Send + 'static,
    then: impl FnOnce(&mut Raw, std::net::SocketAddr) + Send + 'static,
) -> (std::net::SocketAddr, std::thread::JoinHandle<()>) {
    raw.session_id = 0xC0FFEE;
    let addr = raw.addr();
    let thread = std::thread::spawn(move || {
        let (nonce, bridge) = loop {
            let (f, from) = raw.recv();
            if let Message::Hello(h) = f.message {
                break (h.bridge_nonce, from);
            }
        };
        raw.send(bridge, Message::HelloAck(answer(nonce)));
        then(&mut raw, bridge);
    });
    (addr, thread)
}

#[test]
fn the_emulator_refuses_a_bad_crc_and_reports_it() {
    let (emulator, _) = start(lockstep());
    let mut raw = Raw::bind();
    let mut bytes = raw.frame(hello(1));
    bytes[10] ^= 0x04;
    raw.socket.send_to(&bytes, emulator.local_addr()).unwrap();
    let text = raw.recv_where(|f| match &f.message {
        Message::Fault(fault) if fault.code == FaultCode::BAD_FRAME => Some(fault.text.clone()),
        Message::HelloAck(_) => panic!("a corrupted HELLO was answered"),
        _ => None,
    });
    assert!(text.contains("bad CRC"), "{text}");
    eventually("the bad CRC is counted", || emulator.stats().bad_crc == 1);
    assert_eq!(emulator.stats().bad_frames, 1);
}

#[test]
fn the_bridge_refuses_a_bad_crc_and_counts_it() {
    let (addr, thread) = fake_controller(accept, |raw, bridge| {
        let hb = Message::Heartbeat(Heartbeat {
            uptime_ms: 1,
            watchdog_tripped: false,
        });
        let mut bytes = raw.frame(hb);
        bytes[frame_payload_start()] ^= 0x01;
        raw.socket.send_to(&bytes, bridge).unwrap();
        // A fault behind it shows when the bridge has read both.
        raw.send(
            bridge,
            Message::Fault(alc_bridge::frame::Fault::new(FaultCode::AMPLIFIER, "test")),
        );
    });
    let plant = UdpPlant::connect(addr, patient()).unwrap();
    thread.join().unwrap();
    eventually("the fault arrives", || plant.last_fault().is_some());
    let stats = plant.stats();
    assert_eq!(stats.bad_crc, 1, "{stats:?}");
    assert_eq!(stats.bad_frames, 1, "{stats:?}");
    assert_eq!(plant.last_fault().unwrap().code, FaultCode::AMPLIFIER);
}

fn frame_payload_start() -> usize {
    alc_bridge::frame::HEADER_LEN
}

#[test]
fn corrupted_datagrams_are_refused_and_lockstep_recovers_the_blocks() {
    let mut config = lockstep();
    config.faults = FaultConfig {
        seed: 3,
        corrupt_fraction: 0.1,
        ..FaultConfig::default()
    };
    let (emulator, _) = start(config);
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let mut reference = super::mock::MockPlant::new();
    let (mut got, mut want) = (SampleBlock::empty(), SampleBlock::empty());
    for _ in 0..20 {
        plant.next_block(&mut got, BLOCK_WAIT).unwrap();
        reference.next_block(&mut want, BLOCK_WAIT).unwrap();
        assert!(same_bits(&got, &want));
    }
    let stats = plant.stats();
    assert!(stats.bad_crc > 0, "{stats:?}");
    assert!(stats.bad_frames <= emulator.stats().datagrams_corrupted);
}

#[test]
fn a_hello_of_foreign_versions_is_refused_with_a_fault() {
    let (emulator, _) = start(lockstep());
    let mut raw = Raw::bind();
    raw.send(
        emulator.local_addr(),
        Message::Hello(Hello {
            min_version: WIRE_VERSION + 1,
            max_version: WIRE_VERSION + 2,
            bridge_nonce: 8,
        }),
    );
    let ack = raw.recv_where(|f| match &f.message {
        Message::HelloAck(a) => Some(a.clone()),
        _ => None,
    });
    assert_eq!(ack.status, HelloStatus::VersionUnsupported);
    assert_eq!(
        (ack.min_version, ack.max_version),
        (WIRE_VERSION, WIRE_VERSION)
    );
    let fault = raw.recv_where(|f| match &f.message {
        Message::Fault(fault) => Some(fault.clone()),
        _ => None,
    });
    assert_eq!(fault.code, FaultCode::VERSION_UNSUPPORTED);
    let range = format!("{}..={}", WIRE_VERSION + 1, WIRE_VERSION + 2);
    assert!(fault.text.contains(&range), "{}", fault.text);
    eventually("the refusal is counted", || {
        emulator.stats().version_refusals == 1
    });
    // A bridge that never said HELLO gets no blocks, only NOT_CONNECTED.
    raw.send(
        emulator.local_addr(),
        Message::BlockRequest(BlockRequest { request_id: 1 }),
    );
    let code = raw.recv_where(|f| match &f.message {
        Message::Fault(fault) => Some(fault.code),
        Message::SampleBlock(_) => panic!("a block for a bridge that is not connected"),
        _ => None,
    });
    assert_eq!(code, FaultCode::NOT_CONNECTED);
}

#[test]
fn the_bridge_refuses_a_controller_of_another_version() {
    let (addr, thread) = fake_controller(
        |nonce| HelloAck {
            status: HelloStatus::VersionUnsupported,
            version: 0,
            min_version: 4,
            max_version: 5,
            ..accept(nonce)
        },
        |_, _| {},
    );
    let err = UdpPlant::connect(addr, patient()).err().unwrap();
    thread.join().unwrap();
    let msg = err.to_string();
    assert!(msg.contains("protocol version mismatch"), "{msg}");
    assert!(matches!(
        PlantError::from(err),
        PlantError::ProtocolMismatch { ours, theirs: 5 } if ours == u32::from(WIRE_VERSION)
    ));
}

#[test]
fn the_bridge_refuses_frames_of_another_version() {
    let (addr, thread) = fake_controller(accept, |raw, bridge| {
        let mut f = alc_bridge::frame::Frame::new(
            raw.session_id,
            9,
            Message::Heartbeat(Heartbeat {
                uptime_ms: 0,
                watchdog_tripped: false,
            }),
        );
        f.version = 9;
        raw.socket
            .send_to(&alc_bridge::frame::encode(&f), bridge)
            .unwrap();
        raw.send(
            bridge,
            Message::Fault(alc_bridge::frame::Fault::new(FaultCode::PLANT, "marker")),
        );
    });
    let plant = UdpPlant::connect(addr, patient()).unwrap();
    thread.join().unwrap();
    eventually("the marker arrives", || plant.last_fault().is_some());
    let stats = plant.stats();
    assert_eq!(stats.version_refused, 1, "{stats:?}");
    assert_eq!(stats.bad_frames, 1, "{stats:?}");
}

#[test]
fn a_restart_is_flagged_once_and_blocks_continue_from_the_new_session() {
    let (emulator, log) = start(lockstep());
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let first_session = plant.session_id();
    let mut block = SampleBlock::empty();
    for _ in 0..3 {
        plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    }
    assert_eq!(block.header.first_sample, 200);
    emulator.restart().unwrap();

    // Never an error: the first block of the new session, of the reset plant, says so.
    plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    assert_eq!(block.header.first_sample, 0);
    assert!(block.header.flags.has(StatusFlags::GAP_BEFORE));
    assert!(block.header.flags.has(StatusFlags::CONTROLLER_RESTARTED));
    plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    assert_eq!(block.header.first_sample, 100);
    assert!(!block.header.flags.has(StatusFlags::GAP_BEFORE));
    assert!(!block.header.flags.has(StatusFlags::CONTROLLER_RESTARTED));
    let ack = plant
        .command(Command {
            id: 1,
            kind: CommandKind::Levitate { on: true },
        })
        .unwrap();
    assert!(ack.accepted);
    assert_eq!(ack.effective_sample, 200);

    assert_ne!(plant.session_id(), first_session);
    assert_eq!(plant.session_id(), emulator.stats().session_id);
    assert_eq!(plant.stats().restarts, 1);
    let log = log.lock().unwrap();
    assert_eq!(log[0].0.id, RESTART_COMMAND_ID);
    assert_eq!(log[0].0.kind, CommandKind::Reset);
}

#[test]
fn a_silent_controller_is_flagged_and_never_given_up() {
    let config = EmulatorConfig {
        pace: Pace::Realtime,
        watchdog_timeout: Duration::from_secs(60),
        ..EmulatorConfig::default()
    };
    let (emulator, _) = start(config);
    let connect = UdpConfig {
        connect_timeout: Duration::from_secs(10),
        ..UdpConfig::default()
    };
    let mut plant = UdpPlant::connect(emulator.local_addr(), connect).unwrap();
    let mut block = SampleBlock::empty();
    plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    emulator.stop().unwrap();
    // Blocks already queued may still come; then the calls time out, never report the plant
    // lost, and the link says the controller is silent.
    let wait = Duration::from_millis(100);
    let err = loop {
        match plant.next_block(&mut block, wait) {
            Ok(()) => continue,
            Err(e) => break e,
        }
    };
    assert!(matches!(err, PlantError::Timeout(_)), "{err}");
    eventually("the silence is noticed", || {
        plant.link_status() == alc_bridge::LinkStatus::Silent
    });
    assert!(matches!(
        plant.next_block(&mut block, wait),
        Err(PlantError::Timeout(_))
    ));
    assert_eq!(plant.stats().silences, 1);
}

#[test]
fn without_heartbeats_the_controller_ramps_the_shakers_down_and_flags_its_blocks() {
    let config = EmulatorConfig {
        pace: Pace::Lockstep,
        ..EmulatorConfig::default()
    };
    assert_eq!(config.watchdog_timeout, Duration::from_millis(250));
    let (emulator, log) = start(config);
    let to = emulator.local_addr();
    let mut raw = Raw::bind();
    raw.send(to, hello(42));
    let ack = raw.recv_where(|f| match &f.message {
        Message::HelloAck(a) => Some((f.session_id, a.clone())),
        _ => None,
    });
    raw.session_id = ack.0;
    assert_eq!(ack.1.watchdog_timeout_ms, 250);

    // Shakers on, then one block while the bridge is alive.
    let excite = Command {
        id: 1,
        kind: CommandKind::Excitation {
            amplitude_n: 10.0,
            phase_deg: 0.0,
            static_n: 0.0,
        },
    };
    raw.send(
        to,
        Message::Command(CommandFrame {
            request_id: 1,
            command: excite,
        }),
    );
    raw.send(to, Message::BlockRequest(BlockRequest { request_id: 1 }));
    let block = raw.recv_block();
    assert!(!block.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
    assert_eq!(block.shaker_force_n[EXCITATION][99], 10.0);

    // Now the bridge falls silent: no heartbeat, no command.
    let fault = raw.recv_where(|f| match &f.message {
        Message::Fault(fault) if fault.code == FaultCode::WATCHDOG_TRIPPED => Some(fault.clone()),
        _ => None,
    });
    assert!(fault.text.contains("ramp down"), "{}", fault.text);
    // The statistics are published after the pass that sent the fault.
    eventually("the trip is counted", || {
        emulator.stats().watchdog_trips == 1
    });
    let stats = emulator.stats();
    let silence = stats.last_trip_silence.unwrap();
    // Never before the stated 250 ms; the upper bound is generous for a loaded machine.
    assert!(silence > Duration::from_millis(250), "{silence:?}");
    assert!(silence < Duration::from_secs(5), "{silence:?}");
    {
        let log = log.lock().unwrap();
        let (stop, stop_ack) = log.last().unwrap();
        assert_eq!(stop.id, WATCHDOG_COMMAND_ID);
        assert_eq!(stop.kind, CommandKind::AllStop);
        // By sample counting: the all-stop took effect at the first sample after block 0.
        assert_eq!(stop_ack.effective_sample, 100);
    }

    // Every block from then on carries the flag, and the shaker force is zero within 100 ms
    // (1000 samples) of the all-stop: the rig's own 20 ms ramp.
    let mut forces = Vec::new();
    for id in 2..=4 {
        raw.send(to, Message::BlockRequest(BlockRequest { request_id: id }));
        let b = raw.recv_block();
        assert!(
            b.header.flags.has(StatusFlags::WATCHDOG_TRIPPED),
            "block {id}"
        );
        forces.extend_from_slice(&b.shaker_force_n[EXCITATION]);
    }
    assert!(forces[0] > 0.0);
    let zero_from = forces.iter().position(|f| *f == 0.0).unwrap() as u64;
    assert_eq!(zero_from, RAMP_SAMPLES);
    assert!(zero_from < 1000);
    assert!(forces[zero_from as usize..].iter().all(|f| *f == 0.0));
    assert_eq!(forces.len(), 3 * BLOCK_LEN);

    // A heartbeat re-arms the watchdog and clears the flag.
    raw.send(
        to,
        Message::Heartbeat(Heartbeat {
            uptime_ms: 0,
            watchdog_tripped: false,
        }),
    );
    raw.send(to, Message::BlockRequest(BlockRequest { request_id: 5 }));
    let b = raw.recv_block();
    assert!(!b.header.flags.has(StatusFlags::WATCHDOG_TRIPPED));
}

#[test]
fn dropping_the_bridge_trips_the_watchdog_of_a_paced_controller() {
    let config = EmulatorConfig {
        pace: Pace::Realtime,
        ..EmulatorConfig::default()
    };
    let (emulator, log) = start(config);
    let mut plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let mut block = SampleBlock::empty();
    plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    let ack = plant
        .command(Command {
            id: 1,
            kind: CommandKind::Excitation {
                amplitude_n: 3.0,
                phase_deg: 0.0,
                static_n: 0.0,
            },
        })
        .unwrap();
    assert!(ack.accepted);
    drop(plant);
    eventually("the watchdog trips", || {
        emulator.stats().watchdog_trips == 1
    });
    let silence = emulator.stats().last_trip_silence.unwrap();
    assert!(silence > Duration::from_millis(250), "{silence:?}");
    let log = log.lock().unwrap();
    let (stop, _) = log.last().unwrap();
    assert_eq!(
        (stop.id, stop.kind),
        (WATCHDOG_COMMAND_ID, CommandKind::AllStop)
    );
}
