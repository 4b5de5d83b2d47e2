//! Authentication (PROTOCOL.md §2a): with a pre-shared key the chain works, a frame sealed with
//! another key or none is dropped and counted on either side, a replayed frame is dropped, and
//! without a key neither side leaves loopback.

use std::time::Duration;

use alc_bridge::frame::{CommandFrame, Heartbeat, Hello, Message, WIRE_VERSION};
use alc_bridge::{BridgeError, ControllerEmulator, Key, UdpConfig, UdpPlant};
use alc_plant::{Command, CommandKind, Plant, SampleBlock};

use super::end_to_end::{BLOCK_WAIT, lockstep, patient};
use super::faults::{accept, fake_controller_on};
use super::mock::MockPlant;
use super::raw::{Raw, eventually};

const KEY: Key = Key(*b"rig-key-16-bytes");

fn keyed_emulator() -> alc_bridge::EmulatorHandle<MockPlant> {
    let config = alc_bridge::EmulatorConfig {
        key: Some(KEY),
        ..lockstep()
    };
    ControllerEmulator::bind(MockPlant::new(), "127.0.0.1:0", config)
        .unwrap()
        .spawn()
        .unwrap()
}

fn keyed(key: Key) -> UdpConfig {
    UdpConfig {
        key: Some(key),
        ..patient()
    }
}

#[test]
fn with_the_key_blocks_and_commands_flow() {
    let emulator = keyed_emulator();
    let mut plant = UdpPlant::connect(emulator.local_addr(), keyed(KEY)).unwrap();
    let mut block = SampleBlock::empty();
    plant.next_block(&mut block, BLOCK_WAIT).unwrap();
    let ack = plant
        .command(Command {
            id: 1,
            kind: CommandKind::Levitate { on: true },
        })
        .unwrap();
    assert!(ack.accepted);
    assert_eq!(plant.stats().bad_mac, 0);
    assert_eq!(emulator.stats().bad_mac, 0);
}

#[test]
fn a_bridge_with_another_key_is_never_answered_and_is_counted() {
    let emulator = keyed_emulator();
    let config = UdpConfig {
        connect_timeout: Duration::from_millis(300),
        ..keyed(Key(*b"not-the-rig-key!"))
    };
    let err = UdpPlant::connect(emulator.local_addr(), config)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("no HELLO_ACK"), "{err}");
    eventually("the forged HELLOs are counted", || {
        emulator.stats().bad_mac >= 2
    });
    assert_eq!(emulator.stats().commands_executed, 0);
}

#[test]
fn unkeyed_and_replayed_frames_reach_nothing_at_the_controller() {
    let emulator = keyed_emulator();
    let to = emulator.local_addr();
    // A stranger without the key: its frames fail the MAC.
    let mut stranger = Raw::bind();
    stranger.send(to, Message::Hello(hello(5)));
    eventually("the MAC failure is counted", || {
        emulator.stats().bad_mac == 1
    });
    // A keyed bridge; one of its commands recorded and sent again verbatim.
    let mut bridge = Raw::bind();
    bridge.key = KEY;
    bridge.send(to, Message::Hello(hello(6)));
    bridge.session_id = bridge.recv_where(|f| match &f.message {
        Message::HelloAck(_) => Some(f.session_id),
        _ => None,
    });
    let command = bridge.frame(Message::Command(CommandFrame {
        request_id: 1,
        command: Command {
            id: 1,
            kind: CommandKind::Levitate { on: true },
        },
    }));
    bridge.socket.send_to(&command, to).unwrap();
    bridge.socket.send_to(&command, to).unwrap();
    eventually("the replay is counted", || emulator.stats().replayed == 1);
    let stats = emulator.stats();
    assert_eq!(stats.commands_executed, 1, "{stats:?}");
    assert_eq!(stats.duplicate_commands, 0, "{stats:?}");
}

#[test]
fn a_replayed_controller_frame_is_dropped_by_the_bridge() {
    let mut raw = Raw::bind();
    raw.key = KEY;
    let (addr, thread) = fake_controller_on(raw, accept, |raw, bridge| {
        let heartbeat = raw.frame(Message::Heartbeat(Heartbeat {
            uptime_ms: 1,
            watchdog_tripped: false,
        }));
        raw.socket.send_to(&heartbeat, bridge).unwrap();
        raw.socket.send_to(&heartbeat, bridge).unwrap();
    });
    let plant = UdpPlant::connect(addr, keyed(KEY)).unwrap();
    thread.join().unwrap();
    eventually("the replay is counted", || plant.stats().replayed == 1);
    assert_eq!(plant.stats().bad_mac, 0);
}

fn hello(nonce: u64) -> Hello {
    Hello {
        min_version: WIRE_VERSION,
        max_version: WIRE_VERSION,
        bridge_nonce: nonce,
    }
}

#[test]
fn without_a_key_neither_side_leaves_loopback() {
    let err = ControllerEmulator::bind(MockPlant::new(), "0.0.0.0:0", lockstep())
        .err()
        .unwrap();
    assert!(matches!(err, BridgeError::Config(_)));
    let msg = err.to_string();
    assert!(
        msg.contains("loopback only") && msg.contains("'0.0.0.0:0'"),
        "{msg}"
    );
    assert!(msg.contains("--key"), "{msg}");
    let err = UdpPlant::connect("192.0.2.1:9000", patient())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("loopback only") && err.contains("'192.0.2.1:9000'"),
        "{err}"
    );
    // With a key, any interface.
    let config = alc_bridge::EmulatorConfig {
        key: Some(KEY),
        ..lockstep()
    };
    assert!(ControllerEmulator::bind(MockPlant::new(), "0.0.0.0:0", config).is_ok());
}
