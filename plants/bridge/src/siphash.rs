//! SipHash-2-4 (Aumasson and Bernstein, 2012), the keyed MAC of every frame (PROTOCOL.md §2a).
//!
//! A 128-bit key and any message give a 64-bit tag. It is short to write in C99 (the
//! controller's codec in `c/alc_codec.c` is the same thirty lines), needs no allocation, and is
//! a pseudorandom function: without the key a tag cannot be forged. The tests check the
//! reference vectors of the paper's implementation (key `00 01 .. 0f`, message `00 01 .. len-1`).
//!
//! This module knows nothing of frames: it hashes bytes.

/// A SipHash-2-4 key: 16 bytes, read as two little-endian 64-bit words.
#[derive(Clone, Copy, PartialEq, Eq, Default)]
pub struct Key(pub [u8; 16]);

impl std::fmt::Debug for Key {
    // A key is never printed.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

#[inline]
fn round(v: &mut [u64; 4]) {
    v[0] = v[0].wrapping_add(v[1]);
    v[1] = v[1].rotate_left(13);
    v[1] ^= v[0];
    v[0] = v[0].rotate_left(32);
    v[2] = v[2].wrapping_add(v[3]);
    v[3] = v[3].rotate_left(16);
    v[3] ^= v[2];
    v[0] = v[0].wrapping_add(v[3]);
    v[3] = v[3].rotate_left(21);
    v[3] ^= v[0];
    v[2] = v[2].wrapping_add(v[1]);
    v[1] = v[1].rotate_left(17);
    v[1] ^= v[2];
    v[2] = v[2].rotate_left(32);
}

/// The SipHash-2-4 tag of `message` under `key`.
pub fn siphash24(key: &Key, message: &[u8]) -> u64 {
    let mut k0 = [0u8; 8];
    let mut k1 = [0u8; 8];
    k0.copy_from_slice(&key.0[..8]);
    k1.copy_from_slice(&key.0[8..]);
    let (k0, k1) = (u64::from_le_bytes(k0), u64::from_le_bytes(k1));
    let mut v = [
        k0 ^ 0x736f_6d65_7073_6575,
        k1 ^ 0x646f_7261_6e64_6f6d,
        k0 ^ 0x6c79_6765_6e65_7261,
        k1 ^ 0x7465_6462_7974_6573,
    ];
    let mut chunks = message.chunks_exact(8);
    for chunk in &mut chunks {
        let mut w = [0u8; 8];
        w.copy_from_slice(chunk);
        let m = u64::from_le_bytes(w);
        v[3] ^= m;
        round(&mut v);
        round(&mut v);
        v[0] ^= m;
    }
    let mut last = [0u8; 8];
    let rest = chunks.remainder();
    last[..rest.len()].copy_from_slice(rest);
    // The message length modulo 256 in the top byte.
    last[7] = message.len() as u8;
    let m = u64::from_le_bytes(last);
    v[3] ^= m;
    round(&mut v);
    round(&mut v);
    v[0] ^= m;
    v[2] ^= 0xFF;
    for _ in 0..4 {
        round(&mut v);
    }
    v[0] ^ v[1] ^ v[2] ^ v[3]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference_key() -> Key {
        let mut k = [0u8; 16];
        for (i, b) in k.iter_mut().enumerate() {
            *b = i as u8;
        }
        Key(k)
    }

    #[test]
    fn the_reference_vectors_of_the_paper_hold() {
        // vectors.h of the reference implementation (SipHash-2-4, 64-bit output), by message
        // length; 15 bytes is the worked example of the paper's appendix A.
        let vectors: [(usize, u64); 12] = [
            (0, 0x726f_db47_dd0e_0e31),
            (1, 0x74f8_39c5_93dc_67fd),
            (2, 0x0d6c_8009_d9a9_4f5a),
            (3, 0x8567_6696_d7fb_7e2d),
            (4, 0xcf27_94e0_2771_87b7),
            (5, 0x1876_5564_cd99_a68d),
            (6, 0xcbc9_466e_58fe_e3ce),
            (7, 0xab02_00f5_8b01_d137),
            (8, 0x93f5_f579_9a93_2462),
            (15, 0xa129_ca61_49be_45e5),
            (63, 0x958a_324c_eb06_4572),
            (16, 0x3f2a_cc7f_57c2_9bdb),
        ];
        let message: Vec<u8> = (0..64u8).collect();
        let key = reference_key();
        for (len, want) in vectors {
            assert_eq!(
                siphash24(&key, &message[..len]),
                want,
                "message of {len} bytes"
            );
        }
    }

    #[test]
    fn another_key_or_a_flipped_bit_changes_the_tag() {
        let key = reference_key();
        let tag = siphash24(&key, b"active load cell");
        assert_ne!(siphash24(&Key::default(), b"active load cell"), tag);
        assert_ne!(siphash24(&key, b"active load celm"), tag);
    }
}
