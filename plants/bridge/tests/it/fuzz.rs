//! The decoder never panics: on random datagrams, on random headers that pass the magic, and on
//! valid frames mutated at random, with their length and CRC repaired so that the payload parser
//! itself meets the damage.

use alc_bridge::frame::{self, AUTH_LEN, CRC_LEN, MAGIC, OVERHEAD_LEN};
use proptest::prelude::*;

/// Rewrites the payload length, the MAC and the CRC of a mutated frame so that they match again.
pub fn repair(bytes: &mut [u8]) {
    if bytes.len() < OVERHEAD_LEN {
        return;
    }
    let payload = bytes.len() - OVERHEAD_LEN;
    bytes[20..22].copy_from_slice(&(payload as u16).to_le_bytes());
    frame::seal(bytes, &alc_bridge::Key::default());
}

#[derive(Debug, Clone)]
pub enum Mutation {
    Flip { at: usize, bit: u8 },
    Set { at: usize, value: u8 },
    Truncate { len: usize },
    Insert { at: usize, bytes: Vec<u8> },
}

pub fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0..8u8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Set { at, value }),
        any::<usize>().prop_map(|len| Mutation::Truncate { len }),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..40)
        )
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
    ]
}

pub fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let n = bytes.len().max(1);
    match m {
        Mutation::Flip { at, bit } => {
            if let Some(b) = bytes.get_mut(at % n) {
                *b ^= 1 << bit;
            }
        }
        Mutation::Set { at, value } => {
            if let Some(b) = bytes.get_mut(at % n) {
                *b = *value;
            }
        }
        Mutation::Truncate { len } => bytes.truncate(len % n),
        Mutation::Insert { at, bytes: extra } => {
            let at = at % n;
            bytes.splice(at..at, extra.iter().copied());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10_000))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1600)) {
        let _ = frame::decode(&bytes);
    }

    #[test]
    fn random_bytes_behind_a_valid_header_never_panic(
        version in 0..5u16,
        type_code in 0..10u8,
        body in proptest::collection::vec(any::<u8>(), 0..1380),
    ) {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&version.to_le_bytes());
        bytes.push(type_code);
        bytes.extend_from_slice(&[0; 17]);
        bytes.extend_from_slice(&body);
        bytes.extend_from_slice(&[0; AUTH_LEN + CRC_LEN]);
        repair(&mut bytes);
        // Whatever the payload, the decoder answers; a frame it accepts encodes back to itself
        // (compared as bytes, since a NaN is not equal to itself).
        if let Ok(f) = frame::decode(&bytes) {
            let again = frame::encode(&f);
            let back = frame::decode(&again);
            prop_assert!(back.is_ok());
            prop_assert_eq!(frame::encode(&back.unwrap()), again);
        }
    }

    #[test]
    fn mutated_valid_frames_never_panic(
        pick in any::<usize>(),
        mutations in proptest::collection::vec(mutation(), 1..6),
        fix in any::<bool>(),
    ) {
        let samples = super::codec::samples();
        let mut bytes = frame::encode(&samples[pick % samples.len()]);
        for m in &mutations {
            apply(&mut bytes, m);
        }
        if fix {
            repair(&mut bytes);
        }
        let _ = frame::decode(&bytes);
        let _ = frame::decode_block(&bytes);
    }
}
