//! Every message type survives `encode` then `decode`, and each kind of damage is refused with
//! its own error.

use alc_bridge::frame::{
    self, AckFrame, BlockFragment, BlockRequest, CommandFrame, FLAG_RETRANSMIT, Fault, FaultCode,
    Frame, FrameError, Heartbeat, Hello, HelloAck, HelloStatus, Message, WIRE_VERSION,
};
use alc_plant::{Ack, Command, CommandKind, ErrorValues, PlantLimits, SampleBlock, StatusFlags};

/// One frame of every message type, and of every command kind.
pub fn samples() -> Vec<Frame> {
    let mut values = ErrorValues {
        accel_gain: 0.01,
        noise_seed: 99,
        ..ErrorValues::default()
    };
    values.gap_gain = [0.1, -0.2, 0.3, -0.4];
    values.shaker_force_gain = [0.02, -0.03];
    values.actuator_offset_y_m = [1e-3, 2e-3, 3e-3, 4e-3];
    values.load_cell_phase_lag_deg = [0.5, -0.25];
    values.amplifier_bandwidth_error = -0.1;
    values.actuator_offset_z_m = [-4e-5, 3e-5, -2e-5, 1e-5];
    values.gap_tilt_geometric = 1.0;
    let kinds = [
        CommandKind::Levitate { on: true },
        CommandKind::Levitate { on: false },
        CommandKind::SetFrequency { freq_rad_s: 251.3 },
        CommandKind::Excitation {
            amplitude_n: 20.0,
            phase_deg: -30.0,
            static_n: 5.0,
        },
        CommandKind::Cancellation {
            amplitude_n: 19.5,
            phase_deg: 150.0,
        },
        CommandKind::AllStop,
        CommandKind::Heartbeat,
        CommandKind::ErrorSeed { seed: u64::MAX },
        CommandKind::ErrorValues { values },
        CommandKind::Reset,
    ];
    let mut messages = vec![
        Message::Hello(Hello {
            min_version: WIRE_VERSION,
            max_version: WIRE_VERSION,
            bridge_nonce: 0xDEAD_BEEF,
        }),
        Message::HelloAck(HelloAck {
            status: HelloStatus::Accepted,
            version: WIRE_VERSION,
            min_version: WIRE_VERSION,
            max_version: WIRE_VERSION,
            bridge_nonce: 0xDEAD_BEEF,
            sample_rate_hz: 10_000.0,
            accelerometers: 4,
            has_truth: true,
            block_period_us: 10_000,
            watchdog_timeout_ms: 250,
            next_block_seq: 12,
            limits: PlantLimits {
                shaker_force_n: 100.0,
                coil_current_a: 5.0,
                nominal_gap_m: 0.5e-3,
                touchdown_gap_m: 0.1e-3,
                accel_range_m_s2: 500.0,
                housing_mass_kg: 12.5,
                freq_min_rad_s: 10.0,
                freq_max_rad_s: 15_707.963_267_948_966,
                static_min_n: 0.0,
                static_max_n: 100.0,
                design_preload_n: 25.0,
            },
            name: "rig-1 ünicode".to_string(),
        }),
        Message::HelloAck(HelloAck {
            status: HelloStatus::VersionUnsupported,
            version: 0,
            min_version: WIRE_VERSION,
            max_version: WIRE_VERSION,
            bridge_nonce: 1,
            sample_rate_hz: 10_000.0,
            accelerometers: 0,
            has_truth: false,
            block_period_us: 0,
            watchdog_timeout_ms: 250,
            next_block_seq: 0,
            limits: PlantLimits {
                shaker_force_n: 0.0,
                coil_current_a: 0.0,
                nominal_gap_m: 0.0,
                touchdown_gap_m: 0.0,
                accel_range_m_s2: 0.0,
                housing_mass_kg: 0.0,
                freq_min_rad_s: 0.0,
                freq_max_rad_s: 0.0,
                static_min_n: 0.0,
                static_max_n: 0.0,
                design_preload_n: 0.0,
            },
            name: String::new(),
        }),
        Message::SampleBlock(BlockFragment {
            block_seq: 77,
            index: 13,
            count: 14,
            total_len: 17_688,
            data: (0..=255u8).cycle().take(60).collect(),
        }),
        Message::Ack(AckFrame {
            request_id: 5,
            ack: Ack::accepted(42, 12_300),
        }),
        Message::Ack(AckFrame {
            request_id: 6,
            ack: Ack::refused(43, 12_300, "excitation above the shaker's rating"),
        }),
        Message::Heartbeat(Heartbeat {
            uptime_ms: 123_456,
            watchdog_tripped: true,
        }),
        Message::Fault(Fault::new(
            FaultCode::AMPLIFIER,
            "amplifier B reports over-temperature",
        )),
        Message::Fault(Fault::new(FaultCode(999), "")),
        Message::BlockRequest(BlockRequest { request_id: 3 }),
    ];
    for (i, kind) in kinds.into_iter().enumerate() {
        messages.push(Message::Command(CommandFrame {
            request_id: 100 + i as u64,
            command: Command {
                id: 7 + i as u64,
                kind,
            },
        }));
    }
    messages
        .into_iter()
        .enumerate()
        .map(|(i, m)| {
            let mut f = Frame::new(
                0x1234_5678_9ABC_DEF0,
                (u32::MAX - 3).wrapping_add(i as u32),
                m,
            );
            if i % 2 == 1 {
                f.flags = FLAG_RETRANSMIT;
            }
            f
        })
        .collect()
}

#[test]
fn every_message_type_round_trips() {
    let frames = samples();
    let mut types: Vec<u8> = frames
        .iter()
        .map(|f| f.message.message_type() as u8)
        .collect();
    types.sort_unstable();
    types.dedup();
    assert_eq!(
        types,
        (1..=8).collect::<Vec<u8>>(),
        "a message type has no sample"
    );
    for f in frames {
        let bytes = frame::encode(&f);
        assert!(bytes.len() <= frame::MAX_DATAGRAM_LEN);
        assert_eq!(frame::decode(&bytes), Ok(f.clone()), "{f:?}");
    }
}

#[test]
fn a_block_round_trips_bit_for_bit_through_its_fragments() {
    let mut block = SampleBlock::empty();
    block.header.seq = 9;
    block.header.first_sample = 900;
    block.header.sample_rate_hz = 10_000.0;
    block.header.flags.set(StatusFlags::LEVITATING);
    block.header.settings.freq_rad_s = 62.8;
    for i in 0..alc_plant::BLOCK_LEN {
        block.accel_m_s2[0][i] = (i as f64).sin();
        block.coil_current_a[7][i] = -(i as f64);
        block.truth_housing_accel_m_s2[i] = f64::from_bits(0x7FF8_0000_0000_0001);
    }
    let encoded = frame::encode_block(&block);
    assert_eq!(encoded.len(), frame::BLOCK_WIRE_LEN);
    let mut joined = Vec::new();
    for f in frame::fragment_block(9, &encoded) {
        let bytes = frame::encode(&Frame::new(1, 0, Message::SampleBlock(f)));
        let Message::SampleBlock(f) = frame::decode(&bytes).unwrap().message else {
            panic!("not a fragment");
        };
        joined.extend_from_slice(&f.data);
    }
    let back = frame::decode_block(&joined).unwrap();
    assert!(super::mock::same_bits(&block, &back));
    // The NaN payload survives, which `==` on f64 could not show.
    assert_eq!(
        back.truth_housing_accel_m_s2[5].to_bits(),
        0x7FF8_0000_0000_0001
    );
}

#[test]
fn damage_is_refused_with_its_own_error() {
    let good = frame::encode(&samples()[0]);
    let mut bad_crc = good.clone();
    *bad_crc.last_mut().unwrap() ^= 1;
    assert!(matches!(
        frame::decode(&bad_crc),
        Err(FrameError::BadCrc { .. })
    ));
    let mut flipped_payload = good.clone();
    flipped_payload[frame::HEADER_LEN] ^= 0x80;
    assert!(matches!(
        frame::decode(&flipped_payload),
        Err(FrameError::BadCrc { .. })
    ));
    let mut bad_magic = good.clone();
    bad_magic[0] = b'X';
    assert_eq!(frame::decode(&bad_magic), Err(FrameError::BadMagic));
    assert_eq!(
        frame::decode(&good[..10]),
        Err(FrameError::TooShort { len_bytes: 10 })
    );
    assert!(matches!(
        frame::decode(&good[..good.len() - 1]),
        Err(FrameError::LengthMismatch { .. })
    ));
    assert!(matches!(
        frame::decode(&vec![0u8; 1401]),
        Err(FrameError::TooLong { len_bytes: 1401 })
    ));
    let msg = frame::decode(&bad_crc).unwrap_err().to_string();
    assert!(msg.contains("bad CRC"), "{msg}");
}

#[test]
fn a_command_of_another_version_is_refused_but_a_hello_is_read() {
    let mut f = samples()
        .into_iter()
        .find(|f| matches!(f.message, Message::Command(_)))
        .unwrap();
    f.version = WIRE_VERSION + 1;
    assert_eq!(
        frame::decode(&frame::encode(&f)),
        Err(FrameError::UnsupportedVersion {
            version: WIRE_VERSION + 1
        })
    );
    let mut hello = samples().remove(0);
    hello.version = WIRE_VERSION + 1;
    assert_eq!(frame::decode(&frame::encode(&hello)), Ok(hello));
}

#[test]
fn every_command_kind_travels_under_the_seams_code() {
    for (i, kind) in alc_plant::every_command_kind().into_iter().enumerate() {
        let f = Frame::new(
            1,
            0,
            Message::Command(CommandFrame {
                request_id: i as u64 + 1,
                command: Command { id: 7, kind },
            }),
        );
        let bytes = frame::encode(&f);
        // The kind byte follows the request id and the command id.
        assert_eq!(
            bytes[frame::HEADER_LEN + 16],
            kind.code().code(),
            "{kind:?}"
        );
        assert_eq!(frame::decode(&bytes), Ok(f));
    }
}

/// The HELLO_ACK of `samples()` at index `i`, encoded, with its last `cut` payload bytes
/// removed (and the length and CRC repaired).
fn hello_ack_cut(i: usize, cut: usize) -> Vec<u8> {
    let mut bytes = frame::encode(&samples()[i]);
    let trailer = bytes.split_off(bytes.len() - frame::AUTH_LEN - frame::CRC_LEN);
    let n = bytes.len() - cut;
    bytes.truncate(n);
    let len = (n - frame::HEADER_LEN) as u16;
    bytes[20..22].copy_from_slice(&len.to_le_bytes());
    bytes.extend_from_slice(&trailer);
    frame::seal(&mut bytes, &alc_bridge::Key::default());
    bytes
}

#[test]
fn a_hello_ack_needs_the_version_2_limits_unless_it_refuses() {
    let accepted = 1;
    let refused = 2;
    assert!(matches!(
        samples()[accepted].message,
        Message::HelloAck(HelloAck {
            status: HelloStatus::Accepted,
            ..
        })
    ));
    // An acceptance without the ranges is malformed.
    let err = frame::decode(&hello_ack_cut(accepted, 40)).unwrap_err();
    assert!(
        matches!(
            err,
            FrameError::Malformed {
                what: "HELLO_ACK",
                ..
            }
        ),
        "{err}"
    );
    // A refusal in the layout of version 1 (no ranges) is read, the ranges unknown.
    let Ok(Frame {
        message: Message::HelloAck(a),
        ..
    }) = frame::decode(&hello_ack_cut(refused, 40))
    else {
        panic!("a version-1 refusal is not read")
    };
    assert_eq!(a.status, HelloStatus::VersionUnsupported);
    assert!(a.limits.freq_min_rad_s.is_nan() && a.limits.design_preload_n.is_nan());
}

#[test]
fn an_unknown_message_type_and_command_kind_are_refused() {
    let mut bytes = frame::encode(&samples()[0]);
    bytes[6] = 200;
    frame::seal(&mut bytes, &alc_bridge::Key::default());
    assert_eq!(
        frame::decode(&bytes),
        Err(FrameError::UnknownType { code: 200 })
    );

    let cmd = samples()
        .into_iter()
        .find(|f| matches!(f.message, Message::Command(_)))
        .unwrap();
    let mut bytes = frame::encode(&cmd);
    // The kind byte follows the request id and the command id.
    bytes[frame::HEADER_LEN + 16] = 77;
    frame::seal(&mut bytes, &alc_bridge::Key::default());
    let err = frame::decode(&bytes).unwrap_err().to_string();
    assert!(err.contains("unknown command kind '77'"), "{err}");
}
