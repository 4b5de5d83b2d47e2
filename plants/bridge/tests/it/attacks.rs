//! The attacks of issue 15, each replayed against the bridge or the controller: spoofed
//! fragments far ahead, a heartbeat of a forged session, a forged copy of an old block, a stray
//! HELLO from another socket, two bridges on one controller, and a controller restart.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use alc_bridge::frame::{self, Heartbeat, Message};
use alc_bridge::{ControllerEmulator, UdpPlant};
use alc_plant::{Plant, PlantError, SampleBlock, StatusFlags};

use super::end_to_end::{BLOCK_WAIT, lockstep, patient, start};
use super::faults::{accept, fake_controller};
use super::mock::MockPlant;
use super::raw::{Raw, eventually};

/// Sends `block` as the fragments of block `block_seq`.
pub fn send_block(raw: &mut Raw, to: SocketAddr, block_seq: u64, block: &SampleBlock) {
    for f in frame::fragment_block(block_seq, &frame::encode_block(block)) {
        raw.send(to, Message::SampleBlock(f));
    }
}

/// The mock's first `n` blocks (first samples 0, 100, ...).
fn mock_blocks(n: usize) -> Vec<SampleBlock> {
    let mut plant = MockPlant::new();
    (0..n)
        .map(|_| {
            let mut b = SampleBlock::empty();
            plant.next_block(&mut b, BLOCK_WAIT).unwrap();
            b
        })
        .collect()
}

/// Blocks the bridge delivers within `within`, stopping at `n`.
fn receive(plant: &mut UdpPlant, n: usize, within: Duration) -> Vec<SampleBlock> {
    let deadline = Instant::now() + within;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        let mut b = SampleBlock::empty();
        match plant.next_block(&mut b, Duration::from_millis(50)) {
            Ok(()) => got.push(b),
            Err(PlantError::Timeout(_)) => {}
            Err(e) => panic!("the bridge gave up: {e}"),
        }
    }
    got
}

#[test]
fn fourteen_spoofed_fragments_far_ahead_do_not_wedge_the_bridge() {
    let blocks = mock_blocks(3);
    let (addr, thread) = fake_controller(accept, move |raw, bridge| {
        // A whole, valid block at block_seq 2^64 - 2, from the controller's address.
        send_block(raw, bridge, u64::MAX - 1, &blocks[2]);
        send_block(raw, bridge, 0, &blocks[0]);
        send_block(raw, bridge, 1, &blocks[1]);
    });
    let mut plant = UdpPlant::connect(addr, patient()).unwrap();
    thread.join().unwrap();
    let got = receive(&mut plant, 2, BLOCK_WAIT);
    let firsts: Vec<u64> = got.iter().map(|b| b.header.first_sample).collect();
    assert_eq!(firsts, [0, 100]);
    let stats = plant.stats();
    assert_eq!(stats.out_of_window_fragments, 14, "{stats:?}");
    assert_eq!(stats.blocks_lost, 0, "{stats:?}");
}

#[test]
fn a_heartbeat_of_a_forged_session_is_dropped_and_counted() {
    let blocks = mock_blocks(2);
    let (addr, thread) = fake_controller(accept, move |raw, bridge| {
        let real = raw.session_id;
        raw.session_id = real ^ 1;
        raw.send(
            bridge,
            Message::Heartbeat(Heartbeat {
                uptime_ms: 1,
                watchdog_tripped: false,
            }),
        );
        raw.session_id = real;
        send_block(raw, bridge, 0, &blocks[0]);
        send_block(raw, bridge, 1, &blocks[1]);
    });
    let mut plant = UdpPlant::connect(addr, patient()).unwrap();
    thread.join().unwrap();
    let session = plant.session_id();
    let got = receive(&mut plant, 2, BLOCK_WAIT);
    assert_eq!(got.len(), 2);
    let stats = plant.stats();
    assert_eq!(stats.foreign_session_frames, 1, "{stats:?}");
    assert_eq!(stats.restarts, 0, "{stats:?}");
    assert_eq!(plant.session_id(), session);
    assert!(
        got.iter()
            .all(|b| b.header.flags.0 & StatusFlags::CONTROLLER_RESTARTED == 0)
    );
}

#[test]
fn a_forged_copy_of_an_old_block_is_dropped_and_counted() {
    let blocks = mock_blocks(4);
    let (addr, thread) = fake_controller(accept, move |raw, bridge| {
        send_block(raw, bridge, 0, &blocks[0]);
        send_block(raw, bridge, 1, &blocks[1]);
        // Block 0 again, doctored, under the next block number.
        let mut forged = blocks[0];
        forged.accel_m_s2[0] = [123.0; alc_plant::BLOCK_LEN];
        send_block(raw, bridge, 2, &forged);
        send_block(raw, bridge, 3, &blocks[3]);
    });
    let mut plant = UdpPlant::connect(addr, patient()).unwrap();
    thread.join().unwrap();
    let got = receive(&mut plant, 3, BLOCK_WAIT);
    let firsts: Vec<u64> = got.iter().map(|b| b.header.first_sample).collect();
    assert_eq!(firsts, [0, 100, 300]);
    assert!(got.iter().all(|b| b.accel_m_s2[0][0] != 123.0));
    // Block 2 never came as itself: a gap before block 3.
    assert!(got[2].header.flags.has(StatusFlags::GAP_BEFORE));
    assert_eq!(plant.stats().stale_blocks, 1);
}

#[test]
fn the_bridge_outlives_a_controller_restarted_on_the_same_port() {
    let (emulator, _) = start(lockstep());
    let addr = emulator.local_addr();
    let mut plant = UdpPlant::connect(addr, patient_but_alert()).unwrap();
    let first_session = plant.session_id();
    assert_eq!(receive(&mut plant, 2, BLOCK_WAIT).len(), 2);
    // Killed: nothing answers on the port for a while.
    emulator.stop().unwrap();
    let silent_until = Instant::now() + Duration::from_millis(600);
    while Instant::now() < silent_until {
        let mut b = SampleBlock::empty();
        match plant.next_block(&mut b, Duration::from_millis(50)) {
            Err(PlantError::Timeout(_)) => {}
            other => panic!("a silent controller gave {other:?}"),
        }
    }
    assert_eq!(plant.link_status(), alc_bridge::LinkStatus::Silent);
    assert!(plant.stats().silences >= 1);
    // Restarted on the same port: the bridge finds it and resumes with the new session.
    let again = ControllerEmulator::bind(MockPlant::new(), addr, lockstep())
        .unwrap()
        .spawn()
        .unwrap();
    let got = receive(&mut plant, 2, BLOCK_WAIT);
    assert_eq!(got.len(), 2);
    let flags = got[0].header.flags;
    assert!(
        flags.has(StatusFlags::CONTROLLER_RESTARTED),
        "{:?}",
        flags.names()
    );
    assert!(
        flags.has(StatusFlags::CONTROLLER_SILENT),
        "{:?}",
        flags.names()
    );
    assert!(flags.has(StatusFlags::GAP_BEFORE));
    assert_eq!(got[0].header.first_sample, 0);
    assert_eq!(got[1].header.flags.0 & StatusFlags::CONTROLLER_RESTARTED, 0);
    assert_ne!(plant.session_id(), first_session);
    assert_eq!(plant.session_id(), again.stats().session_id);
    assert_eq!(plant.link_status(), alc_bridge::LinkStatus::Connected);
    eventually("the restart is counted", || plant.stats().restarts == 1);
}

/// Patient for connections and acknowledgements, but with the default liveness timeout.
fn patient_but_alert() -> alc_bridge::UdpConfig {
    alc_bridge::UdpConfig {
        liveness_timeout: alc_bridge::UdpConfig::default().liveness_timeout,
        ..patient()
    }
}

#[test]
fn the_bridge_serves_at_the_controllers_real_time_and_waits_one_block_at_most() {
    use alc_bridge::{EmulatorConfig, Pace};
    for (pace, want, wait) in [
        (Pace::Realtime, Pace::Realtime, Duration::from_millis(10)),
        (
            Pace::Factor(4.0),
            Pace::Factor(4.0),
            Duration::from_micros(2500),
        ),
        (Pace::Lockstep, Pace::Lockstep, Duration::from_millis(77)),
    ] {
        let config = EmulatorConfig { pace, ..lockstep() };
        let (emulator, _) = start(config);
        let plant = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
        let (got, block_wait) = plant.serving_pace(Duration::from_millis(77));
        assert_eq!(got, want);
        assert_eq!(block_wait, wait);
        // Printed as a word, as `alc plants` shows it.
        assert!(!got.to_string().contains("Factor"));
    }
}

/// The frames `raw` receives for `d`, decoded (what does not decode is skipped).
fn frames_for(raw: &Raw, d: Duration) -> Vec<frame::Frame> {
    let deadline = Instant::now() + d;
    let mut buf = [0u8; 2048];
    let mut got = Vec::new();
    while Instant::now() < deadline {
        if let Ok((len, _)) = raw.socket.recv_from(&mut buf)
            && let Ok(f) = frame::decode(&buf[..len])
        {
            got.push(f);
        }
    }
    got
}

fn stray_hello(nonce: u64) -> Message {
    Message::Hello(frame::Hello {
        min_version: frame::WIRE_VERSION,
        max_version: frame::WIRE_VERSION,
        bridge_nonce: nonce,
    })
}

#[test]
fn stray_hellos_from_another_socket_are_refused_while_the_bridge_is_alive() {
    use alc_bridge::frame::{CommandFrame, FaultCode};
    use alc_plant::{Command, CommandKind};
    let (emulator, log) = start(lockstep());
    let to = emulator.local_addr();
    let mut plant = UdpPlant::connect(to, patient()).unwrap();
    let mut stray = Raw::bind();
    for i in 0..30 {
        stray.send(to, stray_hello(1000 + i));
        stray.send(
            to,
            Message::Command(CommandFrame {
                request_id: 1,
                command: Command {
                    id: 77,
                    kind: CommandKind::Levitate { on: true },
                },
            }),
        );
    }
    let got = frames_for(&stray, Duration::from_millis(300));
    assert!(
        got.iter()
            .all(|f| !matches!(f.message, Message::HelloAck(_)))
    );
    let taken = got.iter().find_map(|f| match &f.message {
        Message::Fault(fault) if fault.code == FaultCode::CONTROLLER_TAKEN => {
            Some(fault.text.clone())
        }
        _ => None,
    });
    assert!(taken.unwrap().contains("taken"));
    eventually("every stray HELLO is refused", || {
        emulator.stats().taken_refusals == 30
    });
    assert!(log.lock().unwrap().iter().all(|(c, _)| c.id != 77));
    // The bridge never noticed.
    let mut b = SampleBlock::empty();
    plant.next_block(&mut b, BLOCK_WAIT).unwrap();
    assert_eq!(plant.stats().restarts, 0);
    assert_eq!(plant.link_status(), alc_bridge::LinkStatus::Connected);
}

#[test]
fn a_second_bridge_is_told_the_controller_is_taken() {
    let (emulator, _) = start(lockstep());
    let _first = UdpPlant::connect(emulator.local_addr(), patient()).unwrap();
    let err = UdpPlant::connect(emulator.local_addr(), patient())
        .err()
        .unwrap();
    assert!(
        matches!(err, alc_bridge::BridgeError::Taken { .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(msg.contains("taken by another bridge"), "{msg}");
}

#[test]
fn one_hello_then_silence_buys_no_stream() {
    use alc_bridge::frame::FaultCode;
    let config = alc_bridge::EmulatorConfig {
        pace: alc_bridge::Pace::Realtime,
        ..alc_bridge::EmulatorConfig::default()
    };
    let (emulator, _) = start(config);
    let mut raw = Raw::bind();
    raw.send(emulator.local_addr(), stray_hello(9));
    // Blocks until the watchdog trips (250 ms), then none.
    raw.recv_where(|f| match &f.message {
        Message::Fault(fault) if fault.code == FaultCode::WATCHDOG_TRIPPED => Some(()),
        _ => None,
    });
    let after = frames_for(&raw, Duration::from_millis(400));
    let fragments = after
        .iter()
        .filter(|f| matches!(f.message, Message::SampleBlock(_)))
        .count();
    // At most the block that was on its way when the watchdog looked.
    assert!(
        fragments <= frame::FRAGMENTS_PER_BLOCK,
        "{fragments} fragments"
    );
    // Then the peer is forgotten (four watchdog timeouts): not even heartbeats.
    eventually("the peer expires", || emulator.stats().peers_expired == 1);
    let _ = frames_for(&raw, Duration::from_millis(50));
    assert!(frames_for(&raw, Duration::from_millis(300)).is_empty());
}
