//! The C99 codec of `c/` against the Rust one, both ways: compiled with the `cc` crate into a
//! small filter (`c/check_main.c`), it decodes every frame the Rust codec encodes and encodes it
//! again to the same bytes; on the fuzz corpus (random and mutated datagrams, resealed or not)
//! it accepts exactly what the Rust decoder accepts, refuses the rest with the same error, and
//! its SipHash-2-4 and CRC-32C agree with the Rust ones.

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::OnceLock;

use alc_bridge::Key;
use alc_bridge::frame::{self, FrameError};
use proptest::prelude::*;

use super::codec::samples;
use super::fuzz::{apply, mutation, repair};

/// Compiles the filter once per test process.
fn checker() -> &'static PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("c");
        let compiler = cc::Build::new()
            .target(env!("ALC_BUILD_TARGET"))
            .host(env!("ALC_BUILD_HOST"))
            .opt_level(2)
            .cargo_metadata(false)
            .get_compiler();
        let out = std::env::temp_dir().join(format!("alc-codec-check-{}", std::process::id()));
        let status = compiler
            .to_command()
            .args(["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"])
            .arg("-I")
            .arg(&dir)
            .arg(dir.join("alc_codec.c"))
            .arg(dir.join("check_main.c"))
            .arg("-o")
            .arg(&out)
            .status()
            .expect("run the C compiler");
        assert!(status.success(), "the C codec does not compile");
        out
    })
}

/// The running filter.
struct C {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl C {
    fn start() -> Self {
        let mut child = Command::new(checker())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take().unwrap();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        C {
            child,
            stdin,
            stdout,
        }
    }

    fn ask(&mut self, line: &str) -> String {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
        let mut answer = String::new();
        self.stdout.read_line(&mut answer).unwrap();
        answer.trim_end().to_string()
    }

    /// The C codec's decode then encode of `bytes`: the bytes, or its error code.
    fn reencode(&mut self, key: &Key, bytes: &[u8]) -> Result<Vec<u8>, i32> {
        let answer = self.ask(&format!("D {} {}", hex(&key.0), hex(bytes)));
        match answer.split_once(' ') {
            Some(("OK", h)) => Ok(unhex(h)),
            Some(("ERR", code)) => Err(code.parse().unwrap()),
            _ => panic!("the C filter answered '{answer}'"),
        }
    }
}

impl Drop for C {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

/// The C error code of a Rust refusal (`enum alc_error` of `alc_codec.h`).
fn code_of(e: &FrameError) -> i32 {
    match e {
        FrameError::TooShort { .. } => -1,
        FrameError::TooLong { .. } => -2,
        FrameError::BadMagic => -3,
        FrameError::UnsupportedVersion { .. } => -4,
        FrameError::LengthMismatch { .. } => -5,
        FrameError::BadCrc { .. } => -6,
        FrameError::BadMac => -7,
        FrameError::UnknownType { .. } => -8,
        FrameError::Malformed { .. } => -9,
    }
}

/// Both codecs read `bytes` alike: the same refusal, or frames that encode to the same bytes.
fn agree(c: &mut C, key: &Key, bytes: &[u8]) -> Result<(), String> {
    let rust = frame::decode_keyed(bytes, key).map(|f| frame::encode_keyed(&f, key));
    let theirs = c.reencode(key, bytes);
    match (&rust, &theirs) {
        (Ok(a), Ok(b)) if a == b => Ok(()),
        (Err(e), Err(code)) if code_of(e) == *code => Ok(()),
        _ => Err(format!(
            "{}: rust {:?}, C {:?}",
            hex(bytes),
            rust.as_ref().map(|b| hex(b)),
            theirs.as_ref().map(|b| hex(b))
        )),
    }
}

const KEY: Key = Key(*b"a rig's key 16 b");

#[test]
fn every_frame_type_goes_both_ways_with_and_without_a_key() {
    let mut c = C::start();
    let mut frames = samples();
    // And the fragments of a real block, the controller's largest frames.
    let block = frame::encode_block(&alc_plant::SampleBlock::empty());
    for f in frame::fragment_block(7, &block) {
        frames.push(frame::Frame::new(3, 4, frame::Message::SampleBlock(f)));
    }
    for (i, f) in frames.iter_mut().enumerate() {
        f.counter = 1_000_000 + i as u64;
        for key in [Key::default(), KEY] {
            let bytes = frame::encode_keyed(f, &key);
            assert_eq!(c.reencode(&key, &bytes), Ok(bytes.clone()), "frame {i}");
            // The C side's frame, read by the Rust side, is the frame sent.
            let back = frame::decode_keyed(&c.reencode(&key, &bytes).unwrap(), &key).unwrap();
            assert_eq!(frame::encode_keyed(&back, &key), bytes);
        }
        // Sealed with one key, refused under another by both.
        let bytes = frame::encode_keyed(f, &KEY);
        assert_eq!(c.reencode(&Key::default(), &bytes), Err(-7));
    }
}

#[test]
fn siphash_and_crc_agree_with_the_rust_ones() {
    let mut c = C::start();
    let message: Vec<u8> = (0..=255u8).collect();
    for len in [0, 1, 7, 8, 9, 15, 16, 63, 64, 200, 256] {
        let m = &message[..len];
        let tag = alc_bridge::siphash::siphash24(&KEY, m);
        assert_eq!(
            c.ask(&format!("H {} {}", hex(&KEY.0), hex(m))),
            format!("H {tag:016x}")
        );
        let crc = alc_bridge::crc32c(m);
        assert_eq!(c.ask(&format!("C {}", hex(m))), format!("C {crc:08x}"));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2_000))]

    #[test]
    fn random_datagrams_are_read_alike(bytes in proptest::collection::vec(any::<u8>(), 0..1500)) {
        let mut c = C::start();
        prop_assert_eq!(agree(&mut c, &KEY, &bytes), Ok(()));
    }

    #[test]
    fn mutated_frames_are_read_alike(
        pick in any::<usize>(),
        mutations in proptest::collection::vec(mutation(), 1..6),
        fix in any::<bool>(),
    ) {
        let samples = samples();
        let mut bytes = frame::encode(&samples[pick % samples.len()]);
        for m in &mutations {
            apply(&mut bytes, m);
        }
        if fix {
            repair(&mut bytes);
        }
        let mut c = C::start();
        prop_assert_eq!(agree(&mut c, &Key::default(), &bytes), Ok(()));
    }

    #[test]
    fn random_payloads_behind_a_sealed_header_are_read_alike(
        version in 2..5u16,
        type_code in 0..10u8,
        body in proptest::collection::vec(any::<u8>(), 0..1380),
    ) {
        let mut bytes = frame::MAGIC.to_vec();
        bytes.extend_from_slice(&version.to_le_bytes());
        bytes.push(type_code);
        bytes.extend_from_slice(&[0; 17]);
        bytes.extend_from_slice(&body);
        bytes.extend_from_slice(&[0; frame::AUTH_LEN + frame::CRC_LEN]);
        repair(&mut bytes);
        let mut c = C::start();
        prop_assert_eq!(agree(&mut c, &Key::default(), &bytes), Ok(()));
    }
}
