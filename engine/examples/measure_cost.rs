//! The cost of the synchronous measurement per sample, as a campaign feeds it: blocks of
//! `alc_plant::BLOCK_LEN` samples of five channels (one accelerometer, the two shaker forces, the
//! relative displacement and the true bearing force) into one `SyncBank`, windows of 0.1 s read
//! and restarted as the test sequence does.
//!
//! `cargo run --release -p alc-engine --example measure_cost -- [SECONDS] [CHANNELS]` prints the
//! wall time per sample; under `valgrind --tool=callgrind` the instruction count of
//! `SyncBank::feed_block` divided by the samples it prints is the measurement's instructions per
//! sample (issue 17). The signals are deterministic sinusoids plus a small hashed dither, so two
//! builds are compared on the same data; the last line is a digest of every fit, which must not
//! change when only the speed of the code does.

use alc_engine::measure::SyncBank;
use alc_plant::BLOCK_LEN;
use std::hint::black_box;
use std::time::Instant;

/// The sample rate of the rig, in Hz.
const SAMPLE_RATE_HZ: f64 = 10_000.0;
/// The test frequency, in rad/s (one of the thesis's).
const FREQ_RAD_S: f64 = 440.0;
/// The window, in samples (0.1 s).
const WINDOW_SAMPLES: u64 = 1_000;

/// A dither in [−0.5, 0.5) from a sample index and a channel (splitmix64), so that no sum is of
/// a too regular signal.
fn dither(index: u64, channel: usize) -> f64 {
    let mut z = index
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(channel as u64);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let channels: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(5);
    let blocks = (seconds * SAMPLE_RATE_HZ / BLOCK_LEN as f64).ceil() as u64;
    let data: Vec<Vec<f64>> = (0..channels)
        .map(|k| {
            (0..BLOCK_LEN as u64 * 8)
                .map(|n| {
                    let t_s = n as f64 / SAMPLE_RATE_HZ;
                    (k as f64 + 1.0) * (FREQ_RAD_S * t_s + k as f64).cos()
                        + 0.3 * k as f64
                        + 1e-3 * dither(n, k)
                })
                .collect()
        })
        .collect();
    let Ok(mut bank) = SyncBank::try_new(FREQ_RAD_S, SAMPLE_RATE_HZ, channels) else {
        eprintln!("the bank cannot be made");
        std::process::exit(1);
    };
    let mut digest = 0u64;
    let started = Instant::now();
    for block in 0..blocks {
        let first = block * BLOCK_LEN as u64;
        // Eight different blocks of data in turn, at absolute indices that keep counting.
        let part = (block % 8) as usize * BLOCK_LEN;
        let slices: Vec<&[f64]> = data.iter().map(|c| &c[part..part + BLOCK_LEN]).collect();
        if let Err(err) = bank.feed_block(first, black_box(&slices)) {
            eprintln!("feed: {err}");
            std::process::exit(1);
        }
        if bank.samples() >= WINDOW_SAMPLES {
            match bank.fit_all() {
                Ok(fits) => {
                    for fit in fits {
                        for value in [fit.phasor.re, fit.phasor.im, fit.residual_std] {
                            digest = digest.rotate_left(5) ^ value.to_bits();
                        }
                    }
                }
                Err(err) => {
                    eprintln!("fit: {err}");
                    std::process::exit(1);
                }
            }
            bank.reset();
        }
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    let samples = blocks * BLOCK_LEN as u64;
    println!("samples {samples}, channels {channels}");
    println!("{:.2} ns per sample", elapsed_s * 1e9 / samples as f64);
    println!("digest {digest:016x}");
}
