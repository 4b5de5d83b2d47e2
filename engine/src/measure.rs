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

/// The lanes of [`ChannelSums::moments`].
const Y_COS: usize = 0;
const Y_SIN: usize = 1;
const Y: usize = 2;
const Y_Y: usize = 3;

/// The running sums of one channel, of the centred value `y − y_ref`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ChannelSums {
    /// The first value seen, subtracted from every value to avoid cancellation.
    reference: Option<f64>,
    /// The sums of `y cos ωt`, `y sin ωt`, `y` and `y²`, in lanes [`Y_COS`], [`Y_SIN`], [`Y`]
    /// and [`Y_Y`].
    moments: ChunkedSums<4>,
    /// The last two centred values, for the second difference.
    previous: [f64; 2],
    /// Consecutive samples seen in the current run (a gap in the indices restarts it).
    seen: u64,
    /// Index of the last sample seen.
    last_index: Option<u64>,
    /// Second differences summed.
    second_difference_terms: u64,
    /// Sum of squared second differences `(y_k − 2 y_{k−1} + y_{k−2})²` over consecutive samples.
    second_difference_sq: ChunkedSums<1>,
}

/// The running sums of the shared basis `cos ωt`, `sin ωt`, 1.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BasisSums {
    count: u64,
    /// The sums of `cos²`, `sin²`, `cos sin`, `cos` and `sin`, in that order.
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

    /// Returns `(cos θ(n), sin θ(n))` of absolute sample `n`.
    fn cos_sin(&mut self, sample_index: u64) -> (f64, f64) {
        let offset = sample_index % ANCHOR_SAMPLES;
        let (cos_m, sin_m) = self.anchor(sample_index - offset);
        // The index is below ANCHOR_SAMPLES, so the table always has it.
        let (cos_k, sin_k) = self.offsets[offset as usize];
        rotate(cos_m, sin_m, cos_k, sin_k)
    }

    /// Fills `cos` and `sin` with the basis of the consecutive samples from `first_sample`: the
    /// values of [`Self::cos_sin`], one anchor per run of samples that share it.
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
    channels: Vec<ChannelSums>,
}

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
            channels: vec![ChannelSums::default(); channels],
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
        self.channels.len()
    }

    /// Returns the number of samples accumulated per channel.
    pub fn samples(&self) -> u64 {
        self.basis.count
    }

    /// Forgets every sample, keeping the frequency, the sample rate and the channel count.
    pub fn reset(&mut self) {
        self.basis = BasisSums::default();
        self.channels.fill(ChannelSums::default());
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
        if values.len() != self.channels.len() {
            return Err(MeasureError::ChannelCount {
                expected: self.channels.len(),
                got: values.len(),
            });
        }
        if let Some(channel) = values.iter().position(|value| !value.is_finite()) {
            return Err(MeasureError::NonFiniteSample {
                channel,
                sample_index,
            });
        }
        let (cos, sin) = self.basis_values.cos_sin(sample_index);
        self.add_basis(sample_index, &[cos], &[sin]);
        for (sums, &value) in self.channels.iter_mut().zip(values) {
            add_channel(sums, sample_index, &[value], &[cos], &[sin]);
        }
        Ok(())
    }

    /// Accumulates a block: `channels[k][i]` is channel `k` at absolute sample index
    /// `first_sample + i`. The block is checked first and not accumulated at all if it is bad.
    pub fn feed_block(
        &mut self,
        first_sample: u64,
        channels: &[&[f64]],
    ) -> Result<(), MeasureError> {
        if channels.len() != self.channels.len() {
            return Err(MeasureError::ChannelCount {
                expected: self.channels.len(),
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
        // The basis in chunks on the stack, then each channel's sums over a chunk: the order of
        // the terms of every sum is the sample order, as in `feed_sample`.
        const CHUNK: usize = 256;
        let (mut cos, mut sin) = ([0.0; CHUNK], [0.0; CHUNK]);
        for start in (0..len).step_by(CHUNK) {
            let end = (start + CHUNK).min(len);
            let (cos, sin) = (&mut cos[..end - start], &mut sin[..end - start]);
            let first = first_sample + start as u64;
            self.basis_values.fill(first, cos, sin);
            self.add_basis(first, cos, sin);
            for (sums, samples) in self.channels.iter_mut().zip(channels) {
                add_channel(sums, first, &samples[start..end], cos, sin);
            }
        }
        Ok(())
    }

    /// Fits channel `channel` from the samples accumulated so far.
    pub fn fit(&self, channel: usize) -> Result<SyncFit, MeasureError> {
        let sums = self
            .channels
            .get(channel)
            .ok_or(MeasureError::NoSuchChannel {
                channel,
                channels: self.channels.len(),
            })?;
        let solver = self.solver()?;
        Ok(solver.fit(sums, self.second_difference_gain()))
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
        Ok(self
            .channels
            .iter()
            .map(|sums| solver.fit(sums, gain))
            .collect())
    }

    /// Adds the basis of consecutive samples, the first at absolute index `first_index`, to the
    /// shared sums.
    fn add_basis(&mut self, first_index: u64, cos: &[f64], sin: &[f64]) {
        let basis = &mut self.basis;
        basis.count += cos.len() as u64;
        for (start, end, ends_chunk) in chunk_runs(first_index, cos.len()) {
            let mut p = basis.moments.partial;
            for (&cos, &sin) in cos[start..end].iter().zip(&sin[start..end]) {
                for (p, term) in p
                    .iter_mut()
                    .zip([cos * cos, sin * sin, cos * sin, cos, sin])
                {
                    *p += term;
                }
            }
            basis.moments.partial = p;
            if ends_chunk {
                basis.moments.flush();
            }
        }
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
        let [cc, ss, cs, c, s] = std::array::from_fn(|lane| basis.moments.value(lane));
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

/// The index of the first value of `values` that is not finite. A NaN or an infinity times 0 is
/// NaN and a finite value times 0 is 0, so the sum of `v · 0` says whether there is one in a loop
/// without an early exit (which vectorizes); only then is it looked for.
fn first_non_finite(values: &[f64]) -> Option<usize> {
    let probe: f64 = values.iter().map(|v| v * 0.0).sum();
    if probe == 0.0 {
        return None;
    }
    values.iter().position(|value| !value.is_finite())
}

/// Adds consecutive centred samples, the first at absolute index `first_index`, to a channel's
/// sums, with the basis `cos` and `sin` of the same samples.
fn add_channel(sums: &mut ChannelSums, first_index: u64, values: &[f64], cos: &[f64], sin: &[f64]) {
    let Some(&first) = values.first() else {
        return;
    };
    let reference = *sums.reference.get_or_insert(first);
    // Lost samples (a gap in the indices) restart the chain of second differences; within the
    // run of values the indices are consecutive.
    if sums
        .last_index
        .is_some_and(|last| last.wrapping_add(1) != first_index)
    {
        sums.seen = 0;
    }
    sums.last_index = Some(first_index + values.len() as u64 - 1);
    let [mut before, mut last] = sums.previous;
    for (start, end, ends_chunk) in chunk_runs(first_index, values.len()) {
        // The partials in locals, so that they stay in registers through the run.
        let mut p = sums.moments.partial;
        let [mut p_d2] = sums.second_difference_sq.partial;
        let mut seen = sums.seen;
        let mut terms = sums.second_difference_terms;
        let run = values[start..end]
            .iter()
            .zip(&cos[start..end])
            .zip(&sin[start..end]);
        for ((&value, &cos), &sin) in run {
            let centred = value - reference;
            let moments = [centred * cos, centred * sin, centred, centred * centred];
            for (p, term) in p.iter_mut().zip(moments) {
                *p += term;
            }
            if seen >= 2 {
                let d2 = centred - 2.0 * last + before;
                p_d2 += d2 * d2;
                terms += 1;
            }
            (before, last) = (last, centred);
            seen += 1;
        }
        sums.moments.partial = p;
        sums.second_difference_sq.partial = [p_d2];
        sums.seen = seen;
        sums.second_difference_terms = terms;
        if ends_chunk {
            sums.moments.flush();
            sums.second_difference_sq.flush();
        }
    }
    sums.previous = [before, last];
}

/// The factored normal equations of a bank.
struct Solver {
    cholesky: nalgebra::Cholesky<f64, nalgebra::U3>,
    count: u64,
}

impl Solver {
    fn fit(&self, sums: &ChannelSums, second_difference_gain: f64) -> SyncFit {
        let moments = &sums.moments;
        let rhs = Vector3::new(moments.value(Y_COS), moments.value(Y_SIN), moments.value(Y));
        let coefficients = self.cholesky.solve(&rhs);
        let (a, b, c) = (coefficients[0], coefficients[1], coefficients[2]);
        // For the least-squares solution, RSS = yᵀy − βᵀXᵀy; rounding may make it slightly negative.
        let rss = (moments.value(Y_Y) - coefficients.dot(&rhs)).max(0.0);
        let count = self.count as f64;
        let residual_std = (rss / (count - UNKNOWNS as f64)).sqrt();
        let sensor_noise_std = if sums.second_difference_terms > 0 {
            // The fitted sinusoid's own second differences are known: take them out.
            let terms = sums.second_difference_terms as f64;
            let synchronous = second_difference_gain * 0.5 * (a * a + b * b) * terms;
            ((sums.second_difference_sq.value(0) - synchronous).max(0.0) / (6.0 * terms)).sqrt()
        } else {
            0.0
        };
        SyncFit {
            phasor: Phasor::new(a, -b),
            offset: c + sums.reference.unwrap_or(0.0),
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
        for bad in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
            let mut long = vec![1e308; 100];
            long[57] = bad;
            let err = bank.feed_block(20, &[&[-0.0; 100], &long]).unwrap_err();
            let want = MeasureError::NonFiniteSample {
                channel: 1,
                sample_index: 77,
            };
            assert_eq!(err, want, "{bad}");
        }
        assert_eq!(bank.samples(), 0);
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
