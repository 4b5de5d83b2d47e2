//! CRC-32C (Castagnoli), the checksum that closes every frame of the controller protocol.
//!
//! Reflected polynomial `0x82F63B78`, initial value and final XOR `0xFFFF_FFFF`: the variant of
//! iSCSI, SCTP and ext4, whose check value over `b"123456789"` is `0xE306_9283`. A table of 256
//! entries is built at compile time; the controller computes the same table once at start.
//!
//! This module knows nothing of frames: it checksums bytes.

/// The reflected CRC-32C polynomial.
const POLY: u32 = 0x82F6_3B78;

/// The byte-at-a-time lookup table.
const TABLE: [u32; 256] = build_table();

const fn build_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u32;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ POLY
            } else {
                crc >> 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// The CRC-32C of `bytes`.
pub fn crc32c(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc = TABLE[((crc ^ u32::from(b)) & 0xFF) as usize] ^ (crc >> 8);
    }
    crc ^ 0xFFFF_FFFF
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_matches_the_standard() {
        // The published check value of CRC-32C (RFC 3720, appendix B.4 lists the same variant).
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
        // RFC 3720 B.4: 32 bytes of zeros.
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        // RFC 3720 B.4: 32 bytes of 0xFF.
        assert_eq!(crc32c(&[0xFFu8; 32]), 0x62A8_AB43);
    }

    #[test]
    fn a_flipped_bit_changes_the_checksum() {
        let mut data = b"active load cell".to_vec();
        let before = crc32c(&data);
        data[3] ^= 0x10;
        assert_ne!(crc32c(&data), before);
    }
}
