//! Synchronous measurement: the least-squares fit of `a cos ωt + b sin ωt + c` to sampled
//! channels at one known test frequency (DESIGN §5, thesis §4.5.2 step 2, where it yields the
//! synchronous Fourier coefficients `x` of eq. 4.20).
//!
//! A [`SyncBank`] holds the running sums of the normal equations for several channels that share
//! one time basis: `cos ωt` and `sin ωt` are computed once per sample and fed to every channel.
//! The bank keeps no time series, so its memory does not grow with the number of samples. The fit
//! reports a [`Phasor`] `X = a − j b`, so that a signal `A cos(ωt + φ)` gives `|X| = A` and
//! `arg X = φ`, together with the offset `c` and the noise floor taken from the fit residual.
//!
//! Time is the absolute sample index: `t = n / sample_rate_hz` with `t = 0` at the plant's sample
//! 0, which is the phase reference of every phasor in the project. The angle `ω n / fs` is the
//! seam's phase clock (`alc_plant::PhaseClock`, the one the plant drives its shakers with):
//! formed in double-double arithmetic and reduced modulo 2π before the sine and cosine are taken,
//! so a fit a day into a run is as exact as one at the start.
//!
//! This module is deliberately not a spectrum analyser, a filter or a windowing scheme: it knows
//! one frequency per bank, nothing of plants, blocks or profiles, and it does no I/O. The choice of
//! how many samples to fit is [`SyncWindow`]'s, and the caller decides when to read the fit.

use alc_plant::PhaseClock;
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::TAU;
use thiserror::Error;

/// A complex phasor of the `cos ωt` reference: `A cos(ωt + φ)` is `A e^{jφ}`.
pub type Phasor = nalgebra::Complex<f64>;

/// The smallest ratio of the smallest to the largest eigenvalue of the normal matrix that is still
/// accepted as a well-posed fit.
const MIN_RECIPROCAL_CONDITION: f64 = 1e-10;

/// The number of unknowns of the fit (`a`, `b` and `c`).
const UNKNOWNS: u64 = 3;

/// Returns the amplitude `|X|` of a phasor, in the unit of the channel it came from.
pub fn amplitude(phasor: Phasor) -> f64 {
    phasor.norm()
}

/// Returns the phase `arg X` of a phasor, in degrees in (−180, 180].
pub fn phase_deg(phasor: Phasor) -> f64 {
    phasor.arg().to_degrees()
}

/// Builds the phasor of `amplitude cos(ωt + phase)` from an amplitude and a phase in degrees.
pub fn phasor_from_polar_deg(amplitude: f64, phase_deg: f64) -> Phasor {
    Phasor::from_polar(amplitude, phase_deg.to_radians())
}

/// What can go wrong when setting up or reading a synchronous measurement.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MeasureError {
    /// The test frequency is not positive and finite, or is at or above the Nyquist frequency.
    #[error(
        "test frequency '{freq_rad_s} rad/s' must be positive and below the Nyquist frequency '{nyquist_rad_s} rad/s'"
    )]
    InvalidFrequency {
        /// The frequency asked for, in rad/s.
        freq_rad_s: f64,
        /// The Nyquist frequency π·fs, in rad/s.
        nyquist_rad_s: f64,
    },
    /// The sample rate is not positive and finite.
    #[error("sample rate '{sample_rate_hz} Hz' must be positive and finite")]
    InvalidSampleRate {
        /// The sample rate asked for, in Hz.
        sample_rate_hz: f64,
    },
    /// The window settings cannot give a window.
    #[error("window setting '{key}' is '{value}', {reason}")]
    InvalidWindow {
        /// The name of the setting.
        key: &'static str,
        /// The value of the setting.
        value: f64,
        /// What the setting must be.
        reason: &'static str,
    },
    /// A block holds a different number of channels than the bank.
    #[error("block has '{got}' channels, the bank has '{expected}'")]
    ChannelCount {
        /// The number of channels of the bank.
        expected: usize,
        /// The number of channels in the block.
        got: usize,
    },
    /// The channels of a block have different lengths.
    #[error("channel '{channel}' of the block has '{got}' samples, channel 0 has '{expected}'")]
    BlockLength {
        /// The channel whose length differs.
        channel: usize,
        /// The length of channel 0.
        expected: usize,
        /// The length of the channel.
        got: usize,
    },
    /// A sample is NaN or infinite; the block was not accumulated.
    #[error("sample '{sample_index}' of channel '{channel}' is not finite")]
    NonFiniteSample {
        /// The channel of the sample.
        channel: usize,
        /// The absolute index of the sample.
        sample_index: u64,
    },
    /// The channel index is out of range.
    #[error("channel '{channel}' does not exist, the bank has '{channels}' channels")]
    NoSuchChannel {
        /// The channel asked for.
        channel: usize,
        /// The number of channels of the bank.
        channels: usize,
    },
    /// Too few samples have been accumulated for a fit with a residual.
    #[error("'{samples}' samples accumulated, the fit needs at least '{needed}'")]
    TooFewSamples {
        /// The number of samples accumulated.
        samples: u64,
        /// The number of samples needed.
        needed: u64,
    },
    /// The samples do not separate `cos ωt`, `sin ωt` and the offset, e.g. far less than a period.
    #[error("the samples cover too little of a period to separate cosine, sine and offset")]
    IllConditioned,
}

/// How long a synchronous measurement lasts: whole periods, at least `min_periods` of them and at
/// least `min_seconds` long.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncWindow {
    /// The fewest whole periods of the test frequency in a window.
    pub min_periods: u32,
    /// The shortest window, in seconds.
    pub min_seconds: f64,
}

impl Default for SyncWindow {
    /// Ten periods and 0.1 s, as in DESIGN §5.
    fn default() -> Self {
        Self {
            min_periods: 10,
            min_seconds: 0.1,
        }
    }
}

/// The length of a measurement window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowLength {
    /// The number of whole periods of the test frequency the window spans.
    pub periods: u64,
    /// The number of samples that span those periods, rounded to the nearest sample.
    pub samples: u64,
}

impl SyncWindow {
    /// Returns the window for a test frequency in rad/s and a sample rate in Hz: `k =
    /// max(min_periods, ceil(min_seconds·ω/2π))` periods and `N = round(k·fs·2π/ω)` samples.
    pub fn length(
        &self,
        freq_rad_s: f64,
        sample_rate_hz: f64,
    ) -> Result<WindowLength, MeasureError> {
        check_basis(freq_rad_s, sample_rate_hz)?;
        if self.min_periods == 0 {
            return Err(MeasureError::InvalidWindow {
                key: "min_periods",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if !(self.min_seconds.is_finite() && self.min_seconds >= 0.0) {
            return Err(MeasureError::InvalidWindow {
                key: "min_seconds",
                value: self.min_seconds,
                reason: "must be finite and not negative",
            });
        }
        let periods_for_time = (self.min_seconds * freq_rad_s / TAU).ceil();
        let periods = periods_for_time.max(f64::from(self.min_periods));
        let samples = (periods * sample_rate_hz * TAU / freq_rad_s).round();
        // Both values are finite and positive here, and the casts saturate for absurd ones.
        Ok(WindowLength {
            periods: periods as u64,
            samples: samples as u64,
        })
    }
}

/// Checks a test frequency and a sample rate.
fn check_basis(freq_rad_s: f64, sample_rate_hz: f64) -> Result<(), MeasureError> {
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
        return Err(MeasureError::InvalidSampleRate { sample_rate_hz });
    }
    let nyquist_rad_s = std::f64::consts::PI * sample_rate_hz;
    if !(freq_rad_s.is_finite() && freq_rad_s > 0.0 && freq_rad_s < nyquist_rad_s) {
        return Err(MeasureError::InvalidFrequency {
            freq_rad_s,
            nyquist_rad_s,
        });
    }
    Ok(())
}

/// The result of a synchronous fit on one channel. Amplitudes are in the unit of the channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncFit {
    /// The phasor `X = a − j b` of the fitted sinusoid.
    pub phasor: Phasor,
    /// The fitted offset `c`.
    pub offset: f64,
    /// The residual standard deviation `sqrt(RSS / (N − 3))`.
    pub residual_std: f64,
    /// The phasor noise floor `residual_std · sqrt(2 / N)`: the standard deviation of `a` or `b`.
    pub phasor_noise_floor: f64,
    /// The number of samples `N` in the fit.
    pub samples: u64,
    /// The white-noise level from the second differences of the samples, `sqrt(Σ(Δ²y)² / 6(N−2))`.
    /// Unlike the residual, it is blind to smooth deterministic content (a transient ringing near
    /// the test frequency is suppressed by `(ω Δt)²`), so it measures the sensor's noise. It
    /// assumes the samples were fed in order without gaps.
    pub sensor_noise_std: f64,
    /// `sensor_noise_std · sqrt(2 / N)`: the standard deviation of `a` or `b` due to that noise.
    pub sensor_noise_floor: f64,
}

/// `N` independent sums with Neumaier compensation, so that long runs of small terms keep full
/// precision. The lanes are added together, element by element, so that the compiler can use
/// vector instructions; each lane's arithmetic is that of one scalar compensated sum.
#[derive(Debug, Clone, Copy, PartialEq)]
struct CompensatedSums<const N: usize> {
    sum: [f64; N],
    compensation: [f64; N],
}

impl<const N: usize> Default for CompensatedSums<N> {
    fn default() -> Self {
        Self {
            sum: [0.0; N],
            compensation: [0.0; N],
        }
    }
}

impl<const N: usize> CompensatedSums<N> {
    #[inline(always)]
    fn add(&mut self, values: [f64; N]) {
        for ((sum, compensation), value) in self
            .sum
            .iter_mut()
            .zip(self.compensation.iter_mut())
            .zip(values)
        {
            let total = *sum + value;
            // The larger addend first, chosen without a branch (a select), so that a run of
            // mixed magnitudes costs no mispredicted jumps; the arithmetic is Neumaier's.
            let (large, small) = if sum.abs() >= value.abs() {
                (*sum, value)
            } else {
                (value, *sum)
            };
            *compensation += (large - total) + small;
            *sum = total;
        }
    }

    fn value(&self, lane: usize) -> f64 {
        self.sum[lane] + self.compensation[lane]
    }
}

/// The samples of one partial sum of [`ChunkedSums`]: a power of two, so that an absolute
/// index's place in its chunk is a mask.
const PARTIAL_SAMPLES: u64 = 64;

/// `N` running sums of per-sample terms, in two levels: the terms of the samples of one chunk of
/// [`PARTIAL_SAMPLES`] consecutive absolute indices are added plainly into `partial`, and each
/// chunk's partial is added to the compensated `total` when the chunk ends.
///
/// Why two levels: a compensated add per term cost about 75 instructions per sample and channel
/// (the selects of Neumaier's larger-addend-first, on baseline x86-64), a plain add about 15, and
/// the synchronous sums were a sixth of a campaign's CPU time (issue 17). Precision: a partial of
/// at most 64 terms is within 64 ε of the sum of their magnitudes (1.4e-14 relative, against
/// noise floors of 1e-6 and more), and the compensated total keeps the window's thousands of
/// partials from adding their roundings up.
///
/// The chunks are fixed by the absolute sample index, not by how samples arrive, so a block fed
/// whole and the same samples fed one by one (or in blocks of any length) give the same sums bit
/// for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ChunkedSums<const N: usize> {
    total: CompensatedSums<N>,
    partial: [f64; N],
}

impl<const N: usize> Default for ChunkedSums<N> {
    fn default() -> Self {
        Self {
            total: CompensatedSums::default(),
            partial: [0.0; N],
        }
    }
}

impl<const N: usize> ChunkedSums<N> {
    /// Adds the partial to the total and starts a new one (at the end of a chunk).
    fn flush(&mut self) {
        self.total.add(self.partial);
        self.partial = [0.0; N];
    }

    fn value(&self, lane: usize) -> f64 {
        self.total.value(lane) + self.partial[lane]
    }
}

/// The lengths of the runs of `len` consecutive samples from absolute index `first_index` that
/// stay within one chunk of [`PARTIAL_SAMPLES`], each with whether it ends its chunk.
fn chunk_runs(first_index: u64, len: usize) -> impl Iterator<Item = (usize, usize, bool)> {
    let mut start = 0;
    std::iter::from_fn(move || {
        if start >= len {
            return None;
        }
        let index = first_index.wrapping_add(start as u64);
        // Below PARTIAL_SAMPLES, so it fits.
        let to_end = (PARTIAL_SAMPLES - index % PARTIAL_SAMPLES) as usize;
        let end = len.min(start + to_end);
        let run = (start, end, end - start == to_end);
        start = end;
        Some(run)
    })
}

/// The moments of [`ChannelGroup::moments`].
const Y_COS: usize = 0;
const Y_SIN: usize = 1;
const Y: usize = 2;
const Y_Y: usize = 3;

/// The channels whose sums one pass over the samples adds side by side: the `f64` lanes of a
/// 256-bit vector register.
///
/// Why side by side: each sum is a chain of dependent adds in sample order, so a channel summed
/// alone waits an add's latency (4 cycles) per sample and term. [`LANES`] channels summed
/// together wait the same latency for all of them, and their terms are one vector operation
/// each. Every lane does exactly the scalar arithmetic of its channel in sample order (no sum is
/// reordered, split or fused), so the sums are the bits of summing each channel alone
/// (`tests::channels_side_by_side_give_the_bits_of_one_channel_at_a_time`).
///
/// Cost (issue 17, callgrind, `alc run --bearing soft --freq-rad-s 440 --force-n 350`, five
/// channels, 35,700 samples fed): [`SyncBank::feed_block`] took 255 instructions a sample when
/// each channel was summed alone, the basis rotation called the library's `fma` and the
/// non-finite probe was one chain of adds; 95 with two groups side by side, the basis in the
/// second group's spare lanes and the AVX2+FMA copy. `engine/examples/measure_cost.rs` runs the
/// same feed alone.
const LANES: usize = 4;

/// The running sums of [`LANES`] channels (the bank's channels `LANES·g` to `LANES·g + LANES − 1`
/// of group `g`, lane `k` for channel `LANES·g + k`), of the centred values `y − y_ref`. A bank
/// whose channel count is not a multiple of [`LANES`] sums zeros in the last group's spare lanes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ChannelGroup {
    /// The first value of each channel, subtracted from every value to avoid cancellation.
    reference: [f64; LANES],
    /// The sums of `y cos ωt`, `y sin ωt`, `y` and `y²`, in moments [`Y_COS`], [`Y_SIN`], [`Y`]
    /// and [`Y_Y`], each lane a channel.
    moments: [ChunkedSums<LANES>; 4],
    /// The sums of squared second differences `(y_k − 2 y_{k−1} + y_{k−2})²` over consecutive
    /// samples.
    second_difference_sq: ChunkedSums<LANES>,
    /// The centred value of each channel before the last one, for the second difference.
    before: [f64; LANES],
    /// The last centred value of each channel.
    last: [f64; LANES],
}

/// What the channels of a bank share about the samples fed so far: they are always fed together.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct RunState {
    /// Consecutive samples seen in the current run (a gap in the indices restarts it).
    seen: u64,
    /// Index of the last sample seen.
    last_index: Option<u64>,
    /// Second differences summed, per channel.
    second_difference_terms: u64,
}

/// The running sums of the shared basis `cos ωt`, `sin ωt`, 1.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BasisSums {
    count: u64,
    /// The sums of `cos²`, `sin²`, `cos sin`, `cos` and `sin`, in that order, unless the bank sums
    /// them in two spare lanes (see [`SyncBank::basis_in_lanes`]).
    moments: ChunkedSums<5>,
}

/// The spacing of the anchors of [`Basis`], in samples: a power of two, so that an index splits
/// into its anchor and its offset with a mask. The cost of a window of `N` samples is about
/// `N / ANCHOR_SAMPLES + ANCHOR_SAMPLES` sine-cosine pairs (the anchors and the table), least
/// near `ANCHOR_SAMPLES = √N`; 32 suits the windows of 1,000 to 10,000 samples of DESIGN §5.
const ANCHOR_SAMPLES: u64 = 32;

/// `cos ωt` and `sin ωt` at any absolute sample index, without a sine and a cosine per sample.
///
/// Sample `n` splits into an anchor `m = n − k`, a multiple of [`ANCHOR_SAMPLES`], and an offset
/// `k < ANCHOR_SAMPLES`. The anchor's `e^{jθ(m)}` comes from the exact phase clock (one
/// sine-cosine pair per anchor, cached), the offset's `e^{jθ(k)}` from a table built once from
/// the same clock, and `e^{jθ(n)}` is their complex product: `θ(m) + θ(k) = θ(n)` exactly, since
/// the clock's angle is linear in the index.
///
/// Accuracy: both factors are within about 1.2e-16 (the clock's angle error, near 1e-16 rad for
/// any index below 2^53) plus half an ulp (the sine and cosine) of the exact values, and each
/// component of the product `c_m c_k − s_m s_k` (fused) adds under one ulp, so every value is
/// within about 5e-16 of `sin_cos(angle_rad(n))` — whatever the block length, since nothing is
/// propagated from one sample to the next (a recurrence would let the error grow with the
/// distance from its start). The value of a sample depends on its index alone, so a block fed
/// whole and the same samples fed one by one accumulate the same sums bit for bit.
#[derive(Debug, Clone)]
struct Basis {
    /// The angle of the test frequency at each sample.
    clock: PhaseClock,
    /// `(cos, sin)` of `θ(k)` for every offset `k < ANCHOR_SAMPLES`.
    offsets: Vec<(f64, f64)>,
    /// The last anchor used and its `(cos, sin)`.
    anchor: Option<(u64, f64, f64)>,
}

/// Two bases are equal when their clocks are: the table follows from the clock, and the cached
/// anchor is a cache.
impl PartialEq for Basis {
    fn eq(&self, other: &Self) -> bool {
        self.clock == other.clock
    }
}

impl Basis {
    fn new(clock: PhaseClock) -> Self {
        let offsets = (0..ANCHOR_SAMPLES)
            .map(|k| {
                let (sin, cos) = clock.angle_rad(k).sin_cos();
                (cos, sin)
            })
            .collect();
        Self {
            clock,
            offsets,
            anchor: None,
        }
    }

    /// The `(cos, sin)` of the anchor at absolute index `anchor_index` (a multiple of
    /// [`ANCHOR_SAMPLES`]), from the cache when it is the last one used.
    fn anchor(&mut self, anchor_index: u64) -> (f64, f64) {
        match self.anchor {
            Some((index, cos, sin)) if index == anchor_index => (cos, sin),
            _ => {
                let (sin, cos) = self.clock.angle_rad(anchor_index).sin_cos();
                self.anchor = Some((anchor_index, cos, sin));
                (cos, sin)
            }
        }
    }

    /// Fills `cos` and `sin` with the basis of the consecutive samples from `first_sample`, one
    /// anchor per run of samples that share it. Inlined, so that the FMA copy of
    /// [`SyncBank::accumulate`] fuses [`rotate`]'s products in an instruction rather than calling
    /// the library's `fma` (the same bits: a fused multiply-add is correctly rounded both ways).
    #[inline(always)]
    fn fill(&mut self, first_sample: u64, cos: &mut [f64], sin: &mut [f64]) {
        let len = cos.len().min(sin.len());
        let mut i = 0;
        while i < len {
            let index = first_sample + i as u64;
            // Below ANCHOR_SAMPLES, so it fits and indexes the table.
            let offset = (index % ANCHOR_SAMPLES) as usize;
            let (cos_m, sin_m) = self.anchor(index - offset as u64);
            let run = (ANCHOR_SAMPLES as usize - offset).min(len - i);
            let table = &self.offsets[offset..offset + run];
            for ((c, s), &(cos_k, sin_k)) in cos[i..i + run]
                .iter_mut()
                .zip(&mut sin[i..i + run])
                .zip(table)
            {
                (*c, *s) = rotate(cos_m, sin_m, cos_k, sin_k);
            }
            i += run;
        }
    }
}

/// `e^{j(θm + θk)}` from `e^{jθm}` and `e^{jθk}` (their complex product, each component fused).
#[inline(always)]
fn rotate(cos_m: f64, sin_m: f64, cos_k: f64, sin_k: f64) -> (f64, f64) {
    (
        cos_m.mul_add(cos_k, -(sin_m * sin_k)),
        sin_m.mul_add(cos_k, cos_m * sin_k),
    )
}

/// A synchronous least-squares fit on several channels that share one time basis.
#[derive(Debug, Clone, PartialEq)]
pub struct SyncBank {
    freq_rad_s: f64,
    sample_rate_hz: f64,
    /// `cos ωt` and `sin ωt` of the test frequency at each sample.
    basis_values: Basis,
    basis: BasisSums,
    /// The number of channels.
    channels: usize,
    /// The channels' sums, [`LANES`] channels a group.
    groups: Vec<ChannelGroup>,
    run: RunState,
    /// Whether the basis is summed as two more channels, `cos ωt` in the lane after the last
    /// channel and `sin ωt` in the next, rather than alone in [`BasisSums::moments`]: when the
    /// last group has two spare lanes, which then cost nothing, while the basis alone is a pass
    /// of its own (13 of about 100 instructions a sample for five channels, callgrind). A lane
    /// holding `cos` has `cos − 0 = cos` as its centred value (its reference is 0), so it sums
    /// `cos·cos`, `cos·sin` and `cos` with the arithmetic of [`BasisSums`], in the same order and
    /// chunks: the same bits (`tests::the_basis_sums_give_the_same_bits_in_lanes_and_alone`).
    basis_in_lanes: bool,
}

/// The samples of the basis computed at a time, on the stack, before the channels' sums read
/// them.
const BASIS_CHUNK: usize = 256;

/// The samples of a spare lane of the last [`ChannelGroup`] (as many as a basis chunk holds).
static SPARE_LANE: [f64; BASIS_CHUNK] = [0.0; BASIS_CHUNK];

impl SyncBank {
    /// Creates an empty bank of `channels` channels at a test frequency in rad/s, sampled at a
    /// rate in Hz.
    pub fn try_new(
        freq_rad_s: f64,
        sample_rate_hz: f64,
        channels: usize,
    ) -> Result<Self, MeasureError> {
        check_basis(freq_rad_s, sample_rate_hz)?;
        Ok(Self {
            freq_rad_s,
            sample_rate_hz,
            basis_values: Basis::new(PhaseClock::new(freq_rad_s, sample_rate_hz)),
            basis: BasisSums::default(),
            channels,
            // The basis goes into lanes only where they are spare.
            groups: vec![ChannelGroup::default(); channels.div_ceil(LANES)],
            run: RunState::default(),
            basis_in_lanes: matches!(channels % LANES, 1 | 2),
        })
    }

    /// Returns the test frequency, in rad/s.
    pub fn freq_rad_s(&self) -> f64 {
        self.freq_rad_s
    }

    /// Returns the sample rate, in Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    /// Returns the number of channels.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Returns the number of samples accumulated per channel.
    pub fn samples(&self) -> u64 {
        self.basis.count
    }

    /// Forgets every sample, keeping the frequency, the sample rate and the channel count.
    pub fn reset(&mut self) {
        self.basis = BasisSums::default();
        self.groups.fill(ChannelGroup::default());
        self.run = RunState::default();
    }

    /// Returns the angle `ω n / fs` of absolute sample `n`, reduced to about [−π, π], in radians:
    /// the seam's phase clock, so the plant's phase and the measurement's are one.
    ///
    /// The product is formed in double-double arithmetic and reduced with a two-part 2π, so the
    /// error stays near 1e-16 rad for any index below 2^53.
    pub fn angle_rad(&self, sample_index: u64) -> f64 {
        self.basis_values.clock.angle_rad(sample_index)
    }

    /// Accumulates one sample of every channel, taken at absolute sample index `sample_index`.
    pub fn feed_sample(&mut self, sample_index: u64, values: &[f64]) -> Result<(), MeasureError> {
        if values.len() != self.channels {
            return Err(MeasureError::ChannelCount {
                expected: self.channels,
                got: values.len(),
            });
        }
        if let Some(channel) = values.iter().position(|value| !value.is_finite()) {
            return Err(MeasureError::NonFiniteSample {
                channel,
                sample_index,
            });
        }
        self.accumulate(sample_index, 1, |channel| {
            std::slice::from_ref(&values[channel])
        });
        Ok(())
    }

    /// Accumulates a block: `channels[k][i]` is channel `k` at absolute sample index
    /// `first_sample + i`. The block is checked first and not accumulated at all if it is bad.
    pub fn feed_block(
        &mut self,
        first_sample: u64,
        channels: &[&[f64]],
    ) -> Result<(), MeasureError> {
        if channels.len() != self.channels {
            return Err(MeasureError::ChannelCount {
                expected: self.channels,
                got: channels.len(),
            });
        }
        let len = channels.first().map_or(0, |channel| channel.len());
        for (channel, samples) in channels.iter().enumerate() {
            if samples.len() != len {
                return Err(MeasureError::BlockLength {
                    channel,
                    expected: len,
                    got: samples.len(),
                });
            }
            if let Some(i) = first_non_finite(samples) {
                return Err(MeasureError::NonFiniteSample {
                    channel,
                    sample_index: first_sample + i as u64,
                });
            }
        }
        self.accumulate(first_sample, len, |channel| channels[channel]);
        Ok(())
    }

    /// Adds `len` checked samples of every channel from absolute index `first_sample` to the sums;
    /// `channel(k)` holds channel `k`'s samples (at least `len` of them).
    ///
    /// On an x86-64 CPU with AVX2 and FMA this runs a copy compiled for them, chosen at run time
    /// (so the default build keeps running on any x86-64): the channel groups' lanes fill one
    /// register, and [`rotate`]'s fused multiply-adds are instructions rather than calls of the
    /// library's `fma`. The two copies give the same bits: Rust never fuses or reorders
    /// floating-point operations on its own, and a fused multiply-add is correctly rounded in
    /// software and hardware alike (`tests::the_avx2_copy_gives_the_baseline_bits`).
    fn accumulate<'a>(
        &mut self,
        first_sample: u64,
        len: usize,
        channel: impl Fn(usize) -> &'a [f64] + Copy,
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: `accumulate_avx2` needs AVX2 and FMA, which the CPU has (detected just above).
            unsafe { self.accumulate_avx2(first_sample, len, channel) };
            return;
        }
        self.accumulate_portable(first_sample, len, channel);
    }

    /// [`Self::accumulate`] compiled for AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn accumulate_avx2<'a>(
        &mut self,
        first_sample: u64,
        len: usize,
        channel: impl Fn(usize) -> &'a [f64] + Copy,
    ) {
        self.accumulate_portable(first_sample, len, channel);
    }

    /// [`Self::accumulate`] in the baseline instruction set (inlined into the AVX2 copy).
    ///
    /// The basis is computed in chunks of [`BASIS_CHUNK`] samples on the stack, then added to the
    /// shared sums and each channel group's, run by run of [`PARTIAL_SAMPLES`]: the order of the
    /// terms of every sum is the sample order, however the samples arrive.
    #[inline(always)]
    fn accumulate_portable<'a>(
        &mut self,
        first_sample: u64,
        len: usize,
        channel: impl Fn(usize) -> &'a [f64] + Copy,
    ) {
        if len == 0 {
            return;
        }
        if self.basis.count == 0 {
            for (g, group) in self.groups.iter_mut().enumerate() {
                for (lane, reference) in group.reference.iter_mut().enumerate() {
                    let k = g * LANES + lane;
                    *reference = if k < self.channels {
                        channel(k)[0]
                    } else {
                        0.0
                    };
                }
            }
        }
        // Lost samples (a gap in the indices) restart the chain of second differences; within
        // the block the indices are consecutive.
        let run = &mut self.run;
        if run
            .last_index
            .is_some_and(|last| last.wrapping_add(1) != first_sample)
        {
            run.seen = 0;
        }
        run.last_index = Some(first_sample + len as u64 - 1);
        let (mut cos, mut sin) = ([0.0; BASIS_CHUNK], [0.0; BASIS_CHUNK]);
        for start in (0..len).step_by(BASIS_CHUNK) {
            let end = (start + BASIS_CHUNK).min(len);
            let (cos, sin) = (&mut cos[..end - start], &mut sin[..end - start]);
            let first = first_sample + start as u64;
            self.basis_values.fill(first, cos, sin);
            for (run_start, run_end, ends_chunk) in chunk_runs(first, end - start) {
                let (cos, sin) = (&cos[run_start..run_end], &sin[run_start..run_end]);
                self.basis.count += cos.len() as u64;
                if !self.basis_in_lanes {
                    self.basis.add_run(cos, sin, ends_chunk);
                }
                // The first samples of a run of consecutive samples have no second difference.
                let without_d2 = (2_u64.saturating_sub(self.run.seen) as usize).min(cos.len());
                let (from, to) = (start + run_start, start + run_end);
                for (g, group) in self.groups.iter_mut().enumerate() {
                    let values = std::array::from_fn(|lane| {
                        let k = g * LANES + lane;
                        match k.checked_sub(self.channels) {
                            None => &channel(k)[from..to],
                            Some(0) if self.basis_in_lanes => cos,
                            Some(1) if self.basis_in_lanes => sin,
                            Some(_) => &SPARE_LANE[..to - from],
                        }
                    });
                    group.add_run(values, cos, sin, without_d2, ends_chunk);
                }
                self.run.seen += cos.len() as u64;
                self.run.second_difference_terms += (cos.len() - without_d2) as u64;
            }
        }
    }

    /// Fits channel `channel` from the samples accumulated so far.
    pub fn fit(&self, channel: usize) -> Result<SyncFit, MeasureError> {
        if channel >= self.channels {
            return Err(MeasureError::NoSuchChannel {
                channel,
                channels: self.channels,
            });
        }
        let solver = self.solver()?;
        Ok(self.fit_with(&solver, channel, self.second_difference_gain()))
    }

    /// `(2 − 2 cos ωΔt)²`: how a sinusoid at ω shows in squared second differences.
    fn second_difference_gain(&self) -> f64 {
        let g = 2.0 - 2.0 * (self.freq_rad_s / self.sample_rate_hz).cos();
        g * g
    }

    /// Fits every channel from the samples accumulated so far, in channel order.
    pub fn fit_all(&self) -> Result<Vec<SyncFit>, MeasureError> {
        let solver = self.solver()?;
        let gain = self.second_difference_gain();
        Ok((0..self.channels)
            .map(|channel| self.fit_with(&solver, channel, gain))
            .collect())
    }

    /// Fits channel `channel` (which exists) with the factored normal equations.
    fn fit_with(&self, solver: &Solver, channel: usize, second_difference_gain: f64) -> SyncFit {
        let (group, lane) = (&self.groups[channel / LANES], channel % LANES);
        solver.fit(
            ChannelTotals {
                moments: group.moments.map(|moment| moment.value(lane)),
                reference: group.reference[lane],
                second_difference_sq: group.second_difference_sq.value(lane),
                second_difference_terms: self.run.second_difference_terms,
            },
            second_difference_gain,
        )
    }

    /// The sums of `cos²`, `sin²`, `cos sin`, `cos` and `sin`, from where the bank keeps them.
    fn basis_moments(&self) -> [f64; 5] {
        if !self.basis_in_lanes {
            return std::array::from_fn(|moment| self.basis.moments.value(moment));
        }
        let lane = |k: usize| self.groups[k / LANES].moments.map(|m| m.value(k % LANES));
        let (cos, sin) = (lane(self.channels), lane(self.channels + 1));
        [cos[Y_COS], sin[Y_SIN], cos[Y_SIN], cos[Y], sin[Y]]
    }

    /// Factors the shared normal matrix once for all channels.
    fn solver(&self) -> Result<Solver, MeasureError> {
        let basis = &self.basis;
        let needed = UNKNOWNS + 1;
        if basis.count < needed {
            return Err(MeasureError::TooFewSamples {
                samples: basis.count,
                needed,
            });
        }
        let count = basis.count as f64;
        let [cc, ss, cs, c, s] = self.basis_moments();
        let normal = Matrix3::new(cc, cs, c, cs, ss, s, c, s, count);
        // The scaled matrix has eigenvalues near 1/2, 1/2 and 1 over whole periods.
        let eigen = (normal / count).symmetric_eigenvalues();
        let (low, high) = (eigen.min(), eigen.max());
        // A NaN anywhere must also refuse the fit, hence the positive comparison.
        let well_posed = low > MIN_RECIPROCAL_CONDITION * high;
        if !well_posed {
            return Err(MeasureError::IllConditioned);
        }
        let cholesky = normal.cholesky().ok_or(MeasureError::IllConditioned)?;
        Ok(Solver {
            cholesky,
            count: basis.count,
        })
    }
}

impl BasisSums {
    /// Adds the basis of a run of consecutive samples within one chunk of [`PARTIAL_SAMPLES`] to
    /// the moments (the caller counts the samples), ending the chunk if `ends_chunk`.
    #[inline(always)]
    fn add_run(&mut self, cos: &[f64], sin: &[f64], ends_chunk: bool) {
        let mut p = self.moments.partial;
        for (&cos, &sin) in cos.iter().zip(sin) {
            for (p, term) in p
                .iter_mut()
                .zip([cos * cos, sin * sin, cos * sin, cos, sin])
            {
                *p += term;
            }
        }
        self.moments.partial = p;
        if ends_chunk {
            self.moments.flush();
        }
    }
}

impl ChannelGroup {
    /// Adds a run of consecutive samples within one chunk of [`PARTIAL_SAMPLES`] to the group's
    /// sums, `values[k]` of lane `k` with the basis `cos` and `sin` of the same samples (all of
    /// one length), ending the chunk if `ends_chunk`. The first `without_d2` samples start a
    /// run of consecutive samples and give no second difference.
    #[inline(always)]
    fn add_run(
        &mut self,
        values: [&[f64]; LANES],
        cos: &[f64],
        sin: &[f64],
        without_d2: usize,
        ends_chunk: bool,
    ) {
        // The partials in locals, so that they stay in registers through the run.
        let mut lanes = RunLanes {
            reference: self.reference,
            moments: self.moments.map(|moment| moment.partial),
            second_difference_sq: self.second_difference_sq.partial,
            before: self.before,
            last: self.last,
        };
        // Every slice cut to the run's length, so that the loops index them without checks.
        let len = cos.len();
        let (values, sin) = (values.map(|v| &v[..len]), &sin[..len]);
        for i in 0..without_d2 {
            lanes.add::<false>(values.map(|v| v[i]), cos[i], sin[i]);
        }
        for i in without_d2..len {
            lanes.add::<true>(values.map(|v| v[i]), cos[i], sin[i]);
        }
        for (moment, partial) in self.moments.iter_mut().zip(lanes.moments) {
            moment.partial = partial;
        }
        self.second_difference_sq.partial = lanes.second_difference_sq;
        (self.before, self.last) = (lanes.before, lanes.last);
        if ends_chunk {
            for moment in &mut self.moments {
                moment.flush();
            }
            self.second_difference_sq.flush();
        }
    }
}

/// The partial sums of a [`ChannelGroup`] through a run, lane by lane.
struct RunLanes {
    reference: [f64; LANES],
    moments: [[f64; LANES]; 4],
    second_difference_sq: [f64; LANES],
    /// The centred values of the sample before the last, and of the last.
    before: [f64; LANES],
    last: [f64; LANES],
}

impl RunLanes {
    /// Adds one sample of each lane, with the basis `cos` and `sin` of its index; with its
    /// second difference if `D2`.
    #[inline(always)]
    fn add<const D2: bool>(&mut self, values: [f64; LANES], cos: f64, sin: f64) {
        let centred: [f64; LANES] = std::array::from_fn(|k| values[k] - self.reference[k]);
        for (k, &y) in centred.iter().enumerate() {
            self.moments[Y_COS][k] += y * cos;
            self.moments[Y_SIN][k] += y * sin;
            self.moments[Y][k] += y;
            self.moments[Y_Y][k] += y * y;
            if D2 {
                let d2 = y - 2.0 * self.last[k] + self.before[k];
                self.second_difference_sq[k] += d2 * d2;
            }
        }
        self.before = self.last;
        self.last = centred;
    }
}

/// The index of the first value of `values` that is not finite.
///
/// A sum that meets a NaN or an infinity is not finite (an infinity plus finite values stays
/// infinite, and anything with a NaN or with infinities of both signs is NaN), so a plain sum
/// of the values says in a loop without an early exit whether there may be one; only then is it
/// looked for. A sum of finite values that overflows only costs that search, which then finds
/// none. The values are summed in eight independent lanes (any order keeps the argument), so
/// that the loop runs in vector registers without waiting on one chain of adds: one add per
/// value.
fn first_non_finite(values: &[f64]) -> Option<usize> {
    const PROBES: usize = 8;
    let mut probe = [0.0_f64; PROBES];
    let mut blocks = values.chunks_exact(PROBES);
    for block in &mut blocks {
        for (p, v) in probe.iter_mut().zip(block) {
            *p += v;
        }
    }
    for (p, v) in probe.iter_mut().zip(blocks.remainder()) {
        *p += v;
    }
    if probe.iter().all(|p| p.is_finite()) {
        return None;
    }
    values.iter().position(|value| !value.is_finite())
}

/// A channel's sums, as a fit reads them.
struct ChannelTotals {
    /// The sums of `y cos ωt`, `y sin ωt`, `y` and `y²` of the centred values.
    moments: [f64; 4],
    /// The value subtracted from every sample.
    reference: f64,
    /// The sum of squared second differences.
    second_difference_sq: f64,
    /// The number of second differences summed.
    second_difference_terms: u64,
}

/// The factored normal equations of a bank.
struct Solver {
    cholesky: nalgebra::Cholesky<f64, nalgebra::U3>,
    count: u64,
}

impl Solver {
    fn fit(&self, sums: ChannelTotals, second_difference_gain: f64) -> SyncFit {
        let moments = sums.moments;
        let rhs = Vector3::new(moments[Y_COS], moments[Y_SIN], moments[Y]);
        let coefficients = self.cholesky.solve(&rhs);
        let (a, b, c) = (coefficients[0], coefficients[1], coefficients[2]);
        // For the least-squares solution, RSS = yᵀy − βᵀXᵀy; rounding may make it slightly negative.
        let rss = (moments[Y_Y] - coefficients.dot(&rhs)).max(0.0);
        let count = self.count as f64;
        let residual_std = (rss / (count - UNKNOWNS as f64)).sqrt();
        let sensor_noise_std = if sums.second_difference_terms > 0 {
            // The fitted sinusoid's own second differences are known: take them out.
            let terms = sums.second_difference_terms as f64;
            let synchronous = second_difference_gain * 0.5 * (a * a + b * b) * terms;
            ((sums.second_difference_sq - synchronous).max(0.0) / (6.0 * terms)).sqrt()
        } else {
            0.0
        };
        SyncFit {
            phasor: Phasor::new(a, -b),
            offset: c + sums.reference,
            residual_std,
            phasor_noise_floor: residual_std * (2.0 / count).sqrt(),
            samples: self.count,
            sensor_noise_std,
            sensor_noise_floor: sensor_noise_std * (2.0 / count).sqrt(),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use rand::RngExt;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::Normal;

    /// The low part of 2π: `TAU + TAU_LO` equals 2π to about 1e-32.
    const TAU_LO: f64 = 2.449_293_598_294_706_4e-16;
    const FS_HZ: f64 = 10_000.0;
    const OMEGA_RAD_S: f64 = 650.0;
    const START: u64 = 1_234_567;

    /// The angle 650·n/10000 = 13n/200 rad, reduced to [0, 2π) independently of `angle_rad`:
    /// the whole radians come from integer division of the exact rational, and only they are
    /// reduced, with a two-part 2π.
    fn reference_angle_rad(n: u64) -> f64 {
        let numerator = 13 * n;
        let whole = (numerator / 200) as f64;
        let fraction = (numerator % 200) as f64 / 200.0;
        let turns = (whole / TAU).floor();
        let reduced = (-turns).mul_add(TAU, whole) - turns * TAU_LO;
        reduced + fraction
    }

    fn window_samples() -> u64 {
        match SyncWindow::default().length(OMEGA_RAD_S, FS_HZ) {
            Ok(window) => window.samples,
            Err(err) => panic!("window: {err}"),
        }
    }

    #[test]
    fn angle_matches_the_exact_rational_at_large_indices() {
        let bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
        for n in [0, 1, 199, START, 987_654_321, 86_400 * 10_000, 1 << 40] {
            let got = bank.angle_rad(n);
            let want = reference_angle_rad(n);
            let diff = (got - want).rem_euclid(TAU);
            let diff = diff.min(TAU - diff);
            assert!(diff < 1e-14, "n = {n}: angle off by {diff:e} rad");
        }
    }

    #[test]
    fn the_anchored_basis_matches_a_sine_and_cosine_per_sample() {
        // 10,000 consecutive samples at a late start, an early one and one a day into a run, at
        // every thesis test frequency and two odd ones, against `sin_cos` of the exact clock.
        const TOLERANCE: f64 = 1e-15;
        let mut worst = 0.0_f64;
        for freq_rad_s in [
            120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0, 31_415.9, 0.01,
        ] {
            let clock = PhaseClock::new(freq_rad_s, FS_HZ);
            let mut basis = Basis::new(clock);
            for start in [0, START + 17, 86_400 * 10_000 + 5] {
                let (mut cos, mut sin) = (vec![0.0; 10_000], vec![0.0; 10_000]);
                basis.fill(start, &mut cos, &mut sin);
                for (i, (c, s)) in cos.iter().zip(&sin).enumerate() {
                    let (want_sin, want_cos) = clock.angle_rad(start + i as u64).sin_cos();
                    worst = worst.max((c - want_cos).abs()).max((s - want_sin).abs());
                }
            }
        }
        assert!(worst < TOLERANCE, "basis off by {worst:e}");
    }

    /// Channel `k`'s sample at absolute index `n` in the side-by-side tests: a sinusoid with an
    /// offset and noise of its own, different on every channel.
    fn lane_test_value(k: usize, n: u64) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(n.wrapping_mul(31).wrapping_add(k as u64));
        (k as f64 + 0.5) * (reference_angle_rad(n) + k as f64).cos()
            + 10.0 * k as f64
            + rng.sample(Normal::new(0.0, 0.01).unwrap())
    }

    /// The runs fed in the side-by-side tests, as `(first index, samples)`: uneven blocks that
    /// start off the chunks of `PARTIAL_SAMPLES`, with two gaps (lost samples), one of them of a
    /// single sample, and runs shorter than the two samples a second difference needs.
    const LANE_TEST_RUNS: [(u64, usize); 8] = [
        (START + 5, 1),
        (START + 6, 70),
        (START + 76, 100),
        (START + 177, 1),
        (START + 179, 300),
        (START + 479, 64),
        (START + 600, 2),
        (START + 602, 333),
    ];

    /// The sums of one channel as the bank kept them before its channels were summed side by
    /// side: the channel alone, sample after sample, its four moments and its squared second
    /// differences as the five lanes of one `ChunkedSums`, and its second differences counted.
    fn one_channel_at_a_time(k: usize) -> ([f64; 5], u64) {
        let mut basis = Basis::new(PhaseClock::new(OMEGA_RAD_S, FS_HZ));
        let mut sums = ChunkedSums::<5>::default();
        let (mut reference, mut last_index) = (None, None::<u64>);
        let (mut seen, mut terms, mut before, mut last) = (0_u64, 0_u64, 0.0, 0.0);
        for (first, len) in LANE_TEST_RUNS {
            if last_index.is_some_and(|l| l + 1 != first) {
                seen = 0;
            }
            for n in first..first + len as u64 {
                let (mut cos, mut sin) = ([0.0], [0.0]);
                basis.fill(n, &mut cos, &mut sin);
                let value = lane_test_value(k, n);
                let y = value - *reference.get_or_insert(value);
                let mut terms_of_sample = [y * cos[0], y * sin[0], y, y * y, 0.0];
                if seen >= 2 {
                    let d2 = y - 2.0 * last + before;
                    terms_of_sample[4] = d2 * d2;
                    terms += 1;
                }
                // A lane that adds no second difference adds nothing, not a zero.
                let lanes = if seen >= 2 { 5 } else { 4 };
                for (p, term) in sums.partial.iter_mut().zip(terms_of_sample).take(lanes) {
                    *p += term;
                }
                (before, last, seen) = (last, y, seen + 1);
                if n % PARTIAL_SAMPLES == PARTIAL_SAMPLES - 1 {
                    sums.flush();
                }
            }
            last_index = Some(first + len as u64 - 1);
        }
        (std::array::from_fn(|lane| sums.value(lane)), terms)
    }

    /// A bank of `channels` channels fed `LANE_TEST_RUNS`, by `feed`.
    fn lane_test_bank(channels: usize, feed: impl Fn(&mut SyncBank, u64, &[&[f64]])) -> SyncBank {
        let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, channels).unwrap();
        for (first, len) in LANE_TEST_RUNS {
            let data: Vec<Vec<f64>> = (0..channels)
                .map(|k| {
                    (first..first + len as u64)
                        .map(|n| lane_test_value(k, n))
                        .collect()
                })
                .collect();
            let slices: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
            feed(&mut bank, first, &slices);
        }
        bank
    }

    #[test]
    fn channels_side_by_side_give_the_bits_of_one_channel_at_a_time() {
        // Fewer channels than a group, one group, and groups with one to three spare lanes.
        for channels in [1, 2, 3, 4, 5, 7, 8, 9] {
            let bank = lane_test_bank(channels, |bank, first, slices| {
                bank.feed_block(first, slices).unwrap();
            });
            for k in 0..channels {
                let (want, want_terms) = one_channel_at_a_time(k);
                let (group, lane) = (&bank.groups[k / LANES], k % LANES);
                let got: [f64; 5] = std::array::from_fn(|m| match m {
                    4 => group.second_difference_sq.value(lane),
                    _ => group.moments[m].value(lane),
                });
                assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "channel {k}");
                assert_eq!(bank.run.second_difference_terms, want_terms);
            }
        }
    }

    #[test]
    fn the_basis_sums_give_the_same_bits_in_lanes_and_alone() {
        // One to nine channels: the basis in the last group's spare lanes at 1, 2, 5, 6 and 9.
        let moments: Vec<(bool, [u64; 5])> = (1..=9)
            .map(|channels| {
                let bank = lane_test_bank(channels, |bank, first, slices| {
                    bank.feed_block(first, slices).unwrap();
                });
                (bank.basis_in_lanes, bank.basis_moments().map(f64::to_bits))
            })
            .collect();
        let in_lanes: Vec<bool> = moments.iter().map(|(in_lanes, _)| *in_lanes).collect();
        let want = [true, true, false, false, true, true, false, false, true];
        assert_eq!(in_lanes, want);
        for (channels, (_, bits)) in (1..).zip(&moments) {
            assert_eq!(*bits, moments[3].1, "{channels} channels");
        }
    }

    #[test]
    fn the_avx2_copy_gives_the_baseline_bits() {
        // `feed_block` runs the AVX2 copy where the CPU has it; `accumulate_portable` called
        // here is the baseline copy. Debug output shows every bit of the sums, signs of zeros too.
        for channels in [1, 5, 13] {
            let best = lane_test_bank(channels, |bank, first, slices| {
                bank.feed_block(first, slices).unwrap();
            });
            let baseline = lane_test_bank(channels, |bank, first, slices| {
                bank.accumulate_portable(first, slices[0].len(), |k| slices[k]);
            });
            assert_eq!(format!("{best:?}"), format!("{baseline:?}"));
            assert_eq!(best.fit_all().unwrap(), baseline.fit_all().unwrap());
        }
    }

    #[test]
    fn a_long_block_equals_its_samples_fed_one_by_one() {
        let samples = 10_000_u64;
        let start = 86_400 * 10_000 + 3;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let clock = PhaseClock::new(OMEGA_RAD_S, FS_HZ);
        let ys: Vec<f64> = (start..start + samples)
            .map(|n| 1.5 * (clock.angle_rad(n) - 0.2).cos() + 0.1 + rng.sample(noise))
            .collect();
        let mut by_block = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
        by_block.feed_block(start, &[&ys]).unwrap();
        let mut by_sample = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
        for (i, &y) in ys.iter().enumerate() {
            by_sample.feed_sample(start + i as u64, &[y]).unwrap();
        }
        assert_eq!(by_block.fit(0).unwrap(), by_sample.fit(0).unwrap());
        let fit = by_block.fit(0).unwrap();
        assert!((fit.phasor - Phasor::from_polar(1.5, -0.2)).norm() < 0.01);
    }

    #[test]
    fn fit_is_exact_on_a_pure_sinusoid_at_an_absolute_start() {
        let samples = window_samples();
        // 10000·2π/650 ≈ 96.66 samples per period: not an integer.
        assert!((FS_HZ * TAU / OMEGA_RAD_S).fract() > 0.1);
        for &(amplitude_v, phase, offset_v) in &[
            (1.0, 0.0, 0.0),
            (2.5, 37.0, 0.3),
            (1e-3, -120.0, 5.0),
            (400.0, 179.0, -20.0),
            (0.7, -90.0, 1.0),
        ] {
            let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
            let phase_rad = f64::to_radians(phase);
            let block: Vec<f64> = (START..START + samples)
                .map(|n| amplitude_v * (reference_angle_rad(n) + phase_rad).cos() + offset_v)
                .collect();
            bank.feed_block(START, &[&block]).unwrap();
            let fit = bank.fit(0).unwrap();
            let want = phasor_from_polar_deg(amplitude_v, phase);
            let err = (fit.phasor - want).norm() / amplitude_v;
            assert!(err < 1e-12, "phase {phase}: relative phasor error {err:e}");
            assert!((amplitude(fit.phasor) - amplitude_v).abs() < 1e-12 * amplitude_v);
            let phase_err = (phase_deg(fit.phasor) - phase + 180.0).rem_euclid(360.0) - 180.0;
            assert!(phase_err.abs() < 1e-9, "phase error {phase_err:e} deg");
            assert!((fit.offset - offset_v).abs() < 1e-12 * amplitude_v.max(offset_v.abs()));
            assert!(
                fit.residual_std < 1e-6 * amplitude_v,
                "residual {:e}",
                fit.residual_std
            );
            assert_eq!(fit.samples, samples);
        }
    }

    /// The sums add each chunk's partial to a compensated total: over 100 s of samples (15,625
    /// chunks) the residual of a unit sinusoid with noise of 3e-8 (a residual sum of squares of
    /// 1e-9 against a sum of squares of 5e5, so one part in 5e14) is still measured to 2 %. A
    /// plain running sum of the squares drifts by about √N ε of 5e5, some 5e-8, and would not.
    #[test]
    fn a_long_window_keeps_full_precision() {
        let samples = 1_000_000;
        let (amplitude_v, phase, offset_v, noise_v) = (1.0, 61.0, 0.5, 3e-8);
        let phase_rad = f64::to_radians(phase);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let normal = Normal::new(0.0, noise_v).unwrap();
        let block: Vec<f64> = (START..START + samples)
            .map(|n| {
                amplitude_v * (reference_angle_rad(n) + phase_rad).cos()
                    + offset_v
                    + rng.sample(normal)
            })
            .collect();
        let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
        for (i, part) in block.chunks(999).enumerate() {
            bank.feed_block(START + (i * 999) as u64, &[part]).unwrap();
        }
        let fit = bank.fit(0).unwrap();
        let err = (fit.phasor - phasor_from_polar_deg(amplitude_v, phase)).norm() / amplitude_v;
        // The noise floor of either component is 3e-8 · √(2/N) = 4.2e-11.
        assert!(err < 4e-10, "relative phasor error {err:e}");
        let ratio = fit.residual_std / noise_v;
        assert!(
            (ratio - 1.0).abs() < 0.02,
            "residual {:e}",
            fit.residual_std
        );
    }

    #[test]
    fn sample_zero_is_the_phase_reference() {
        // The same cosine started at two indices must give the same phasor: time is absolute.
        let samples = window_samples();
        let phasor_from = |start: u64| {
            let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
            let block: Vec<f64> = (start..start + samples)
                .map(|n| (reference_angle_rad(n) + 0.5).cos())
                .collect();
            bank.feed_block(start, &[&block]).unwrap();
            bank.fit(0).unwrap().phasor
        };
        let early = phasor_from(0);
        let late = phasor_from(START);
        assert!((early - Phasor::from_polar(1.0, 0.5)).norm() < 1e-12);
        assert!((late - early).norm() < 1e-12);
    }

    #[test]
    fn noise_floor_matches_theory_on_white_noise() {
        let samples = window_samples();
        let sigma_v = 0.1;
        let normal = Normal::new(0.0, sigma_v).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0x05ee_da1c);
        let theory = sigma_v * (2.0 / samples as f64).sqrt();
        let runs = 400;
        let mut a_values = Vec::with_capacity(runs);
        for run in 0..runs {
            let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
            let first = START + run as u64 * samples;
            for n in first..first + samples {
                let signal = 2.0 * (reference_angle_rad(n) + 1.0).cos() + 0.5;
                bank.feed_sample(n, &[signal + rng.sample(normal)]).unwrap();
            }
            let fit = bank.fit(0).unwrap();
            let ratio = fit.phasor_noise_floor / theory;
            assert!(
                (ratio - 1.0).abs() < 0.1,
                "run {run}: floor/theory = {ratio}"
            );
            a_values.push(fit.phasor.re - 2.0 * f64::cos(1.0));
        }
        // The floor must also be the actual scatter of the coefficient `a` over many runs.
        let mean = a_values.iter().sum::<f64>() / runs as f64;
        let var = a_values.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (runs - 1) as f64;
        let ratio = var.sqrt() / theory;
        assert!((ratio - 1.0).abs() < 0.15, "scatter/theory = {ratio}");
        assert!(mean.abs() < 4.0 * theory / (runs as f64).sqrt());
    }

    #[test]
    fn block_feed_equals_sample_feed_on_several_channels() {
        let samples = 1000_u64;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.2).unwrap();
        let channels: Vec<Vec<f64>> = (0..3)
            .map(|k| {
                (START..START + samples)
                    .map(|n| {
                        (k as f64 + 1.0) * (reference_angle_rad(n) + k as f64).sin()
                            + rng.sample(noise)
                    })
                    .collect()
            })
            .collect();
        let mut by_block = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 3).unwrap();
        // Feed in uneven blocks, as a transport would deliver them.
        let mut first = 0_usize;
        for len in [1_usize, 99, 100, 300, 500] {
            let slices: Vec<&[f64]> = channels.iter().map(|c| &c[first..first + len]).collect();
            by_block.feed_block(START + first as u64, &slices).unwrap();
            first += len;
        }
        assert_eq!(first as u64, samples);
        let mut by_sample = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 3).unwrap();
        for i in 0..samples as usize {
            let values: Vec<f64> = channels.iter().map(|c| c[i]).collect();
            by_sample.feed_sample(START + i as u64, &values).unwrap();
        }
        assert_eq!(by_block, by_sample);
        let fits = by_block.fit_all().unwrap();
        assert_eq!(fits, by_sample.fit_all().unwrap());
        assert_eq!(fits.len(), 3);
        // Each channel keeps its own phasor: the amplitudes are about 1, 2 and 3.
        for (k, fit) in fits.iter().enumerate() {
            assert!((amplitude(fit.phasor) - (k as f64 + 1.0)).abs() < 0.05);
        }
    }

    #[test]
    fn window_spans_whole_periods_within_one_sample() {
        for &(freq_rad_s, fs_hz) in &[
            (650.0, 10_000.0),
            (2.0 * std::f64::consts::PI * 10.0, 10_000.0),
            (2.0 * std::f64::consts::PI * 1234.5, 10_000.0),
            (3.3, 5_000.0),
            (20_000.0, 48_000.0),
        ] {
            let window = SyncWindow::default();
            let length = window.length(freq_rad_s, fs_hz).unwrap();
            let exact_samples = length.periods as f64 * fs_hz * TAU / freq_rad_s;
            assert!((length.samples as f64 - exact_samples).abs() <= 0.5);
            assert!(length.periods >= 10);
            let duration_s = length.periods as f64 * TAU / freq_rad_s;
            assert!(
                duration_s >= 0.1 - 1e-12,
                "{duration_s} s at {freq_rad_s} rad/s"
            );
            // One period fewer would be too short or fewer than the minimum.
            let shorter_s = (length.periods - 1) as f64 * TAU / freq_rad_s;
            assert!(length.periods == 10 || shorter_s < 0.1);
        }
        let custom = SyncWindow {
            min_periods: 3,
            min_seconds: 0.0,
        };
        assert_eq!(custom.length(650.0, 10_000.0).unwrap().periods, 3);
        assert_eq!(custom.length(650.0, 10_000.0).unwrap().samples, 290);
    }

    #[test]
    fn bad_input_is_refused_and_leaves_the_bank_unchanged() {
        assert!(matches!(
            SyncBank::try_new(40_000.0, 10_000.0, 1),
            Err(MeasureError::InvalidFrequency { .. })
        ));
        assert!(matches!(
            SyncBank::try_new(650.0, 0.0, 1),
            Err(MeasureError::InvalidSampleRate { .. })
        ));
        let zero = SyncWindow {
            min_periods: 0,
            min_seconds: 0.1,
        };
        assert!(zero.length(650.0, 10_000.0).is_err());
        let mut bank = SyncBank::try_new(650.0, 10_000.0, 2).unwrap();
        assert!(matches!(
            bank.fit(0),
            Err(MeasureError::TooFewSamples { .. })
        ));
        assert!(matches!(
            bank.feed_block(0, &[&[1.0, 2.0], &[1.0]]),
            Err(MeasureError::BlockLength { channel: 1, .. })
        ));
        let err = bank
            .feed_block(10, &[&[1.0, 2.0], &[1.0, f64::NAN]])
            .unwrap_err();
        assert_eq!(
            err,
            MeasureError::NonFiniteSample {
                channel: 1,
                sample_index: 11
            }
        );
        // An infinity of either sign, or a NaN, anywhere in a long block, among huge finite values.
        // The probe sums eight lanes and a remainder: the first sample, one in the lanes and the
        // last, in the remainder.
        for (bad, at) in [
            (f64::INFINITY, 57),
            (f64::NEG_INFINITY, 57),
            (f64::NAN, 57),
            (f64::NAN, 0),
            (f64::NEG_INFINITY, 99),
        ] {
            let mut long = vec![1e308; 100];
            long[at] = bad;
            let err = bank.feed_block(20, &[&[-0.0; 100], &long]).unwrap_err();
            let want = MeasureError::NonFiniteSample {
                channel: 1,
                sample_index: 20 + at as u64,
            };
            assert_eq!(err, want, "{bad}");
        }
        assert_eq!(bank.samples(), 0);
        // Finite values whose sum overflows are accepted: the probe only starts the search.
        bank.feed_block(20, &[&[-0.0; 100], &[f64::MAX; 100]])
            .unwrap();
        assert_eq!(bank.samples(), 100);
        bank.reset();
        assert!(matches!(
            bank.feed_sample(0, &[1.0]),
            Err(MeasureError::ChannelCount { .. })
        ));
        assert!(matches!(
            bank.fit(2),
            Err(MeasureError::NoSuchChannel { .. })
        ));
        bank.feed_block(0, &[&[0.0, 1.0, 2.0, 3.0], &[0.0; 4]])
            .unwrap();
        assert_eq!(bank.samples(), 4);
        assert!(bank.fit(0).is_ok());
        bank.reset();
        assert_eq!(bank.samples(), 0);
        // Four samples within a fifteen-thousandth of a period cannot separate cosine from offset.
        let mut slow = SyncBank::try_new(1.0, 10_000.0, 1).unwrap();
        slow.feed_block(0, &[&[0.0, 1.0, 2.0, 3.0]]).unwrap();
        assert_eq!(slow.fit(0), Err(MeasureError::IllConditioned));
    }

    #[test]
    fn the_second_difference_noise_sees_white_noise_and_not_a_ringing_transient() {
        let sigma = 0.005;
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let normal = Normal::new(0.0, sigma).unwrap();
        let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 2).unwrap();
        for n in 0..20_000u64 {
            let t = n as f64 / FS_HZ;
            // A synchronous signal plus a decaying ring at 580 rad/s.
            let ring = 0.3 * (-2.0 * t).exp() * (580.0 * t).cos();
            let clean = 2.0 * (OMEGA_RAD_S * t + 0.3).cos() + ring;
            let noisy = clean + rng.sample(normal);
            bank.feed_sample(n, &[clean, noisy]).unwrap();
        }
        let clean = bank.fit(0).unwrap();
        let noisy = bank.fit(1).unwrap();
        // The residual sees the ring; the second differences hardly do.
        assert!(clean.residual_std > 0.05, "{}", clean.residual_std);
        assert!(clean.sensor_noise_std < 1e-3, "{}", clean.sensor_noise_std);
        assert!(
            (noisy.sensor_noise_std / sigma - 1.0).abs() < 0.1,
            "{}",
            noisy.sensor_noise_std
        );
    }

    #[test]
    fn lost_blocks_do_not_inflate_the_second_difference_noise() {
        let sigma = 0.01;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let normal = Normal::new(0.0, sigma).unwrap();
        let mut bank = SyncBank::try_new(OMEGA_RAD_S, FS_HZ, 1).unwrap();
        for block in 0..200u64 {
            if block % 2 == 1 {
                continue; // every other block lost in transport
            }
            let first = block * 100;
            let ys: Vec<f64> = (0..100)
                .map(|i| {
                    let t = (first + i) as f64 / FS_HZ;
                    3.0 * (OMEGA_RAD_S * t).cos() + rng.sample(normal)
                })
                .collect();
            bank.feed_block(first, &[&ys]).unwrap();
        }
        let fit = bank.fit(0).unwrap();
        assert!(
            (fit.sensor_noise_std / sigma - 1.0).abs() < 0.1,
            "{}",
            fit.sensor_noise_std
        );
        assert!((fit.phasor.norm() - 3.0).abs() < 0.01);
    }
}
