//! The plant benchmark behind `alc bench` and `cargo bench`: real-time factor and nanoseconds
//! per step of the full plant (both bodies, four magnet pairs with PID + notch + amplifier and
//! two table lookups each, contact, every sensor with the Table 2 errors and noise) on one core.
//!
//! It reads the wall clock, which is its whole point; nothing else in this crate does. On Linux
//! it also reads the thread's own CPU time (`CLOCK_THREAD_CPUTIME_ID`), which other load on
//! a shared machine inflates far less than the wall time.
//!
//! # Measured cost of a step (issue 17, item 4)
//!
//! The fast stepper at this benchmark's test point, default build (no `RUSTFLAGS`), on the
//! 2-vCPU KVM guest of the issue (Intel Xeon, Sapphire Rapids, about 3.5 GHz, AVX2 + FMA +
//! AVX-512), shared with another helper's builds and tests. Instructions: callgrind,
//! `SimRig::run_block` inclusive over 10,000 steps (`ALC_BENCH_SECONDS=1 valgrind
//! --tool=callgrind target/release/deps/plant-* block`; the guest has no hardware counters), which
//! load does not change (since the second session `... plant-* notch` and `... plant-* force-free`,
//! one levitation each). Times: `alc bench`, whose first line is the wall figure (the second, since
//! the second session, the force-free levitation's), and `cargo bench -p alc-sim -- block`; the
//! thread's CPU time comes from `CLOCK_THREAD_CPUTIME_ID` (exact; it replaced schedstat's 4 ms
//! ticks).
//!
//! | | instructions a step | `alc bench`, wall | load average |
//! |---|---:|---:|---:|
//! | before (commit ae0a4f2) | 2,405 | 150–159 ns = 630–680× (the figures); 223 ns (CPU 151 ns) measured here | 2.4 |
//! | batch table lookup, AVX2 copy of the step loop | 1,747 | | |
//! | Lagrange weights cached, clamps as selects | 1,692 | | |
//! | lookup interpolates in place, 32-wide state buffers | 1,558 | 112–143 ns (10 s) | 1.6–4.9 |
//! | branch-free floor in the lookup | 1,470 | 111–115 ns (60 s) | 1.6 |
//! | pair controllers lane by lane (`PairBank`) | 1,318 | 95–98 ns = 1,020–1,050× (`cargo bench`); 101–102 ns = 976–994× (`alc bench --seconds 60`) | 1.7–3.7 |
//! | actuator and bar z motions side by side (`ZRows`) | 1,303 | 104–161 ns (10 s), 105–111 ns (60 s) | 3.2–3.4 |
//!
//! The second session (issue 17, item 4 again: ≥ 1000× reliably, and the force-free levitation
//! as fast). Instructions for the notch and the force-free levitation; times from `cargo bench -p
//! alc-sim -- block` (10 s a repeat, best of 5), the start's binary (commit c5ba76c: 7d7bd8b's
//! step, the same digest, and the bench with both levitations) run alternately with the new one,
//! eight pairs in a row:
//!
//! | | notch | force-free | `cargo bench`, best of the pairs | load average |
//! |---|---:|---:|---:|---:|
//! | start (commit 7d7bd8b) | 1,303 | 1,679 (`ForceFree::step` a call of its own, no `PairBank`) | notch 101.9–103.8 ns = 964–981× (7 of 8 runs); force-free 135.2–139.2 ns = 718–740× (7 of 8) | 3.4 |
//! | force-free in the bank, its rejection lane by lane and inlined (`ForceFreeLanes`) | 1,318 | 1,423 | | |
//! | noise generator and noise levels as locals of the block | 1,307 | 1,412 | | |
//! | contact check's far test as packed compares | 1,290 | 1,392 | | |
//! | `sinc1` stores no difference | 1,269 | 1,374 | | |
//! | accelerometer 0 out of the loop | 1,260 | 1,367 | | |
//! | one state buffer, blocks in place, no slice checks | 1,237 | 1,348 | | |
//! | state buffer of 256, reads without mask | 1,222 | 1,334 | notch 95.5–96.5 ns = 1,036–1,047× (6 of 8); force-free 97.8–101.1 ns = 989–1,022× (8 of 8) | 3.4 |
//! | two passes: the loop around the state, then the sensors that do not feed back over the block; the block's normals drawn first, by a function of their own; block buffers kept in the rig | 1,184 | 1,302 | | |
//! | the fast rig's loop compiled once, in this crate ([`run_fast_block`](crate::rig::SimRig::run_block)) | 1,187 | 1,308 | `alc bench`: see below | 0.2 |
//!
//! The other runs of the eight pairs were slowed by the other load (old notch 119.7 ns, new
//! 112.4 and 178.4 ns); at load 1.4–2.4 minutes earlier the same binaries took 98–157 ns (new)
//! and 102–164 ns (old) in five pairs: the guest's speed moves by half from one 50 ms run to the
//! next, so only the best of many runs compares two steps (here about 6 % apart for the notch,
//! as the instructions are, and 28 % for the force-free levitation). The target of 85 ns a step
//! at an idle moment was not reached: at best about 96 ns = 1,040×, so 1000× holds at the good
//! moments only, for both levitations. At the end (load 0.3–0.5, the other helpers idle) `alc
//! bench --seconds 60`, six runs, gave 101.4–209.1 ns = 478–986× for the notch and
//! 108.2–239.4 ns = 418–924× for the force-free levitation (its second line), and `--seconds 10`
//! 100.5–204.4 ns: the guest ran at half speed for minutes at a time with nothing else running.
//! The `alc` binary's copy of the step (compiled in the root crate) was 5–7 % slower than `cargo
//! bench`'s in the same minutes.
//!
//! The two last rows. The draws had run inside the step loop at about 40 instructions each, most
//! of them loads and stores of the generator's state and the loop's counters, spilled by the
//! loop's register pressure; in a loop of their own, in the same order, they cost the same
//! ziggurat and refill but the step loop keeps more in registers. A generic function is
//! compiled in each crate that calls it, so the `alc` binary ran a copy of the step loop
//! compiled in the root crate; the fast rig's block now always runs the copy compiled in this
//! crate (`alc bench --seconds 1`: 796.9 to 782.2 million instructions, callgrind). The bits
//! did not move (the digest, and 24 digests over both error profiles, both bearings, both
//! levitations and both accelerometer filters). Then, on 2 idle cores (load 0.2), six runs of
//! `alc bench` printed 1,016–1,041× (96.1–98.4 ns) for the notch in five and 723× (138.3 ns) in
//! one, and 918–1,006× (99.4–108.9 ns) for the force-free levitation.
//!
//! The third session (issue 17 item 4 again, and the force-free campaign's CPU time).
//! Instructions a step as above (`run_block_avx2` inclusive, so the normals' function too):
//!
//! | | notch | force-free |
//! |---|---:|---:|
//! | start (commit 542dc2d) | 1,193 | 1,309 |
//! | the normals through [`crate::normal::fill`] (`rand_distr`'s ziggurat on words taken from the stream in chunks; the same draws) | 1,148 | |
//! | the bearing's truth row from fixed arrays | 1,128 | |
//! | the normals' word count in a register | 1,125 | 1,257 |
//! | the stepper's kernels as fused multiply-adds, the fast copy compiled for AVX2 + FMA | 1,078 | 1,232 |
//!
//! Every row but the last kept the bits (the digest); the last changed the rounding, nothing
//! else (the golden campaign's rows hold at 1e-8). Tried and left out: `Γ u` as one dense
//! product over the whole state (1,106), the inputs' loop unrolled for each block's count
//! (1,119), a copy of the loop compiled for AVX-512 (the same bits, but 160 ns a step against
//! 96 ns). The single thread's time did not follow the instructions: the best of 12 alternating
//! runs of `cargo bench`'s binary (5 s simulated each, load 0.5) was 96.8–100.3 ns a step at
//! the start and 98.8–101.9 ns at the end, within the guest's noise, and a run with the gap
//! sensors and actuator gaps read one sample late (an experiment to shorten the serial chain
//! state → gaps → controllers → forces → state, not kept) was no faster (98.4 ns); without the
//! normal draws (another experiment) 88.7 ns. So the step is not bound by the instructions
//! this session removed or by that chain alone, and 1000× still holds only at the guest's good
//! moments. Whether the fewer instructions pay where two threads share the guest's two vCPUs
//! (a campaign) was not measured apart from the session's other changes.
//!
//! The wall figures move with the other load far more than the instruction counts do: when the
//! other helper's campaign ran on both vCPUs (load 3 to 5) the thread's CPU time rose with the
//! wall time (from about 80 ns to 106–160 ns a step), as it does when the two vCPUs share a
//! physical core, so only the figures taken at the lowest load say what a step costs. At the
//! end (load 0.4, nothing else running) `taskset -c 1 alc bench --seconds 60` gave 106–109 ns
//! (920–940×) and `taskset -c 0` 109–155 ns: the guest's two vCPUs do not run at the same speed
//! from one minute to the next, and at the best moment (load 1.7) the same code took 95–98 ns.
//!
//! What changed, in order of the instructions it saved:
//! - The step loop runs in a copy compiled for AVX2 (and, since the third session, FMA),
//!   chosen at run time (`is_x86_feature_detected!`,
//!   [`SimRig::run_block`](crate::rig::SimRig::run_block)), with the hot callees inlined into
//!   it. Rust never contracts `a * b + c` on its own and never reorders a sum; the stepper's
//!   kernels ask for fused multiply-adds explicitly (`f64::mul_add`), which are correctly
//!   rounded as an instruction or as libm's `fma` in the baseline copy, so the copy gives the
//!   baseline copy's bits (`model::tests::the_avx2_step_loop_gives_the_baseline_bits`), and a
//!   run is the same on every machine and thread count (on an x86-64 without FMA the baseline
//!   copy's `fma` calls make it slow, not different).
//! - The eight force-table lookups run as one batch
//!   ([`ForceTable::forces_n_in_current_range`](crate::magnet::ForceTable::forces_n_in_current_range)):
//!   the cell indices are found with exact float arithmetic instead of saturating `f64 → i32`
//!   casts, branch-free (a compare became a branch per lane, mispredicted about every other
//!   step), and each point is interpolated where its 32-byte cell record is loaded. Same bits as
//!   the scalar lookup (`magnet::tests::the_batch_lookup_gives_the_scalar_bits`).
//! - The four PID + notch + amplifier loops step lane by lane
//!   ([`PairBank`](crate::control::PairBank), taken for a block and put back at its end), with
//!   the force-free rejection, if the rig has one, lane by lane inside it
//!   ([`ForceFreeLanes`](crate::rejection::ForceFreeLanes)); the step loop is compiled once per
//!   rejection (`PairBank<()>`, `PairBank<ForceFreeLanes>`). Same bits
//!   (`control::tests::the_bank_steps_as_the_pair_controllers_do`, with and without the
//!   rejection).
//! - Smaller: the accelerometer delay's Lagrange weights computed once per block (their offset
//!   changes only where `k − d` crosses a power of 2), `f64::clamp`'s bounds check out of the
//!   slew limit and the coil clamps, the fast stepper's state reads masked instead of
//!   bounds-checked (buffers of 32), the NaN channels of missing accelerometers filled once a
//!   block. In the second session: the fast stepper's one state buffer of 256 entries, each
//!   block advanced in place (a `u8` index needs no check, a block's slice none either), the
//!   noise generator a local of the block (its refill is a call, after which the loop reloaded
//!   what it reads from the rig), the contact check's far test as packed compares, `sinc1`
//!   without the difference only `sinc2` reads, accelerometer 0 out of the loop over the others.
//!   Every change kept the bits: `ALC_BENCH_DIGEST=1 cargo bench -p alc-sim` prints a digest of
//!   3 s of both levitations' samples, flags and states ([`digest`]), the same before and after
//!   each (`38d6b5a8f55b0bb1` notch, `0742ef3c0a7963c5` force-free, on this machine), until
//!   the third session's fused multiply-adds in the stepper's kernels changed the rounding
//!   (`e4b22bc42f56d9c3` and `f22efb90a0e22a57` since; every other change of that session kept
//!   the bits, before and after it).
//! - Tried in the second session and left out, each no better or a few instructions worse
//!   (callgrind): the input columns of Γ held dense (unrolled, zeros included; 1,319 against
//!   1,318), the table records' bounds checks dropped through a clamped index (+20), the records
//!   gathered into lane arrays before interpolating (+27), the gap readings over their three
//!   non-zero columns only (+13), the sample index as a local (+10), the iterator forms of
//!   [`ForceFreeLanes`](crate::rejection::ForceFreeLanes)'s loops (+98). The compiler's register
//!   allocation moves a step by ±10 instructions with such changes.
//!
//! Where the 1,222 instructions of a step go now (callgrind's attribution of inlined code to
//! source files, so approximate): the Gaussian noise about 100 (three normals a step: ChaCha's
//! block refill about 30, the block buffer's index about 30, the ziggurat about 35; the stream is
//! pinned by the golden campaign), the force-table batch about 190 plus 30 for its gaps and
//! currents, the block kernels and state reads about 125, the pair controllers about 60, the
//! accelerometer filter and delay about 60, and the rest (sensor rows, shaker phase and inputs,
//! the bearing's truth row, contact check, the 20 stores of a sample, loop and bounds code)
//! about 600; the force-free rejection adds about 110. The instruction mix has about 130 stack
//! loads and stores a step (the loop's arrays live on the stack) and about 100 compares and
//! branches. The state update is already block-diagonal in physical coordinates
//! (z, x–β, y–α, γ: 4 + 8 + 8 + 4 states); the modal form of `guides/performance.md` would make
//! every sensor and force output a row over whole blocks of modal states, and computing the
//! next gaps ahead pays only with FMA (guides/performance.md), which this build uses only in
//! the stepper's kernels (since the third session).
//!
//! The fourth session added the force-free rejection's feedforward of the shakers' forces
//! (16 multiply-adds a step, `rejection`): 1,229 instructions a step for the force-free
//! levitation (1,232 before), 1,076 for the notch (1,078), with the shakers' forces computed for
//! the feedforward only where the rejection reads them (`Rejector::FEEDS_FORWARD`: computed once
//! and kept live across the magnets and the contact they cost the notch's loop 40 instructions in
//! spills). The notch's digest is unchanged; the force-free levitation's is `80546e8c657128ef`.
//!
//! The fifth session (issue 17 item 4 again). Instructions a step as above (`run_block_avx2`
//! inclusive; since this session it calls one function per rejection, `run_steps_avx2`):
//!
//! | | notch | force-free |
//! |---|---:|---:|
//! | start (commit 777c4f4) | 1,076 | 1,229 |
//! | held and sinusoidal inputs as three drive vectors a block ([`Drive`](crate::model::Drive), `Stepper::step_driven`) | 1,034 | 1,181 |
//! | accelerometer 0's lag a fixed four-tap filter over the block; blocks no input reaches stepped only while they move | 960 | 1,110 |
//! | the force-table batch in AVX2 intrinsics in the AVX2 copy; each rejection's step loop a function of its own | 865 | 1,016 |
//!
//! - While no ramp is in progress (nearly every block), gravity, the preload and the two
//!   shakers' quadrature amplitudes are fixed, so their six input columns of Γ reduce to three
//!   vectors a block: `r + p cos ωt_k + q sin ωt_k`, set once a block; each step multiplies
//!   only by the three housing forces that feed back. A ramp block steps the nine inputs as
//!   before (`model::tests::a_driven_step_is_the_step_of_its_inputs`: 1e-13 apart).
//! - The lag's Lagrange weights depend on `⌈d⌉ − d` only, so the delay is a fixed four-tap filter
//!   (it had been computed from `k − d` sample by sample, whose float fraction also drifted by
//!   ulps with the binade of `k`); `rig::tests::the_accelerometer_lag_is_the_signal_at_k_minus_d`
//!   checks it against the Lagrange cubic evaluated from its basis polynomials.
//! - The rotor's and the housing's γ blocks (2 states each) are reached by no input: at rest they
//!   stay at rest and are skipped.
//! - [`ForceTable::forces_n_in_current_range_avx2`](crate::magnet::ForceTable): the clamps as
//!   packed min/max and blends, the cells by `floor` (one rounding instruction for the float
//!   arithmetic of the portable batch), the record offsets converted four at a time, the records
//!   loaded in halves and transposed into lanes; the same bits
//!   (`magnet::tests::the_batch_lookup_gives_the_scalar_bits` checks it too). A copy of the
//!   batch run twice a step had shown what the lookups cost: 22 ns of a 96 ns step.
//! - The notch's and the force-free levitation's loops had been inlined into one function;
//!   each in a function of its own, the compiler's code for both improved.
//!
//! The first two rows moved the bits (the digests are now `3a15c367f02a477e` notch and
//! `a85d2f9f5c918c91` force-free; the last two kept them); the thesis campaign's 13,500 rows
//! moved by at most 4.9e-11 percentage points of amplitude error and 1.3e-9 of damping error,
//! with the same results, iterations and attempts and the same tables.
//!
//! The time. The first two rows did not move it: measured in alternation (processes of 1,000
//! chunks of 2,000 steps each, the guest in its fast state), the notch's fastest chunks took
//! 94.0–94.9 ns against 92.9–93.4 ns at the start, the force-free levitation's 95.4–96.3 ns
//! against 96.8–97.6 ns, though the thesis campaign on 2 threads, where both vCPUs are busy,
//! went from 80.0 s to 75.1 s of CPU. The AVX2 lookup, measured against the portable batch in
//! one process (both loops compiled in one crate, alternating), took the notch's step from
//! 97.2 to 90.5 ns; in this crate's copy it gained nothing until each rejection's loop had a
//! function of its own. With all four rows, in alternation with the start's code: the notch
//! 89.2–90.3 ns against 92.7–93.6 ns, the force-free levitation 92.7–94.1 ns against
//! 96.9–97.5 ns. Tried and left out: the records read by AVX2 gathers (829 instructions for the
//! notch but 99.5 ns against 95 ns, and 108 ns against 98 ns for the force-free levitation: a
//! gather is several micro-ops); the bearing's truth row dense (+35 instructions: it does not
//! vectorize in the loop); one codegen unit (97–100 ns, slower for the old code and the new);
//! and, as a probe only, the housing forces fed to the stepper a step late, which breaks the
//! loop's longest chain (state, gaps, controllers, table, forces, state) and was no faster. How
//! much a change gains shows only in time measured in alternation: the instruction counts do not
//! predict it, and this guest has no hardware counters.
//!
//! `alc bench` now runs its three plants in 30 interleaved rounds, one repeat each a round, so
//! that each plant's repeats spread over about 1.5 s instead of 50 ms, and prints the fastest and
//! the median repeat. Over seconds the guest runs at one of two speeds, about 1.5 apart, with the
//! dense stepper moving as the fast one does.
//!
//! The sixth session. [`BlockStepper::set_drive`](crate::model::BlockStepper) keeps the drive
//! vectors when the drive is the last one's: setting them had cost about 2,200 instructions a
//! block, every block (callgrind, `run_block_avx2` inclusive: 860 to 851 a step for the notch,
//! 1,014 to 998 for the force-free levitation; same bits). In alternation with the build before
//! it (the fastest chunks of 2,000 steps, seven processes each): the notch 85.5–86.5 ns against
//! 89.4–90.6 ns, the force-free levitation 88.0–89.0 ns against 92.0–92.5 ns, more than the
//! instructions saved would say (any change moves the binary's code and constants, and with
//! them where the loop's accesses meet, below).
//!
//! Where the step loop's stack frame lies matters as much. A scan in one process (a scratch
//! harness, not kept: the frame moved in 16-byte steps across a 4 KiB page by `sub rsp` before
//! the call, the page itself aligned, the rig held in place, the fastest of 11 rounds of 10
//! blocks at each position) found 15–18 of the 256 positions 5–24 % slower than the median
//! (notch: median 86.3 ns, slowest 107 ns; force-free: 88.8 and 107 ns), the same positions run
//! after run. Moving the rig across a page instead moved little (3 slow positions of 256), and
//! padding the heap before the model or the rig was built did not move the slow frame
//! positions, nor did putting the force table on the heap (`MALLOC_MMAP_THRESHOLD_`). That is
//! what a load waiting on an earlier store whose address shares its low 12 bits looks like, the
//! loop's stack against data that does not move with it (the binary's constants, say). The
//! process's stack starts at a random position, so about one run of `alc bench` in ten came out
//! 5–10 % slower with the dense stepper unchanged: of twelve runs of the build before the fix,
//! ten printed 1053–1092× for the notch and 1012–1099× for the force-free levitation, one 952×
//! and 932×, and one 912× and 1012×, with the dense stepper at 435–472× throughout (377× once).
//!
//! The fix ([`run_fast_block`](crate::rig::SimRig::run_block)): block `k` runs its loop at depth
//! `(k mod 16) · 272` bytes, so every process runs at the average of 16 positions spread over
//! the page, whatever position its stack starts at. Over the same scan, every position is then
//! within 3 % of the median (notch 86.5 ns, force-free 89.6 ns). Tried and left out: the
//! stepper moved onto the loop's own frame for the block (slower in every case, 88–98 ns).
//!
//! The noise's words ([`NoiseStream`](crate::chacha::NoiseStream)): `ChaCha8Rng`'s stream
//! computed eight blocks side by side with AVX-512VL where the CPU has it (its rotations one
//! instruction each, and 32 registers for the 16 state words): 0.89 ns a word against 2.04 ns
//! through `ChaCha8Rng` (a scratch harness, 64-word chunks), and the step draws three. The same
//! words, so the same bits. In one process over the 256 frame positions, four scans each in
//! alternation with the build before it (medians over the positions): the notch 84.0–85.2 ns
//! against 87.6–90.6 ns, the force-free levitation 86.7–88.0 ns against 90.5–90.9 ns (the
//! slowest of each in a round where the guest was busy). (Valgrind has no AVX-512, so callgrind counts the fallback.)
//!
//! `alc bench`, five runs of the session's start (3382777) and of its end in alternation:
//! notch 1085×, 1065×, 1074×, 1027×, 1074× against 1166×, 1134×, 1122×, 856× (the dense
//! stepper at 325×: a slow spell of the guest) and 1141×; force-free 995×, 1020×, 1031×, 994×,
//! 1042× against 1097×, 1080×, 1083×, 811× and 1117×.
//!
//! The dense stepper stays the oracle: the fast one follows it to 3.5e-11 of each state's range
//! and 1.5e-12 of each output's over an identification
//! (`model::tests::the_fast_stepper_follows_the_dense_oracle_over_an_identification`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use alc_plant::{Command, CommandKind, Plant, SampleBlock};

use crate::model::Stepper;
use crate::rig::{RigModel, SimError, SimRig, Start};

/// One benchmark figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchResult {
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Wall nanoseconds per 100 µs step.
    pub ns_per_step: f64,
    /// Simulated seconds measured.
    pub simulated_s: f64,
    /// Nanoseconds of this thread's CPU time per step (fastest repeat), where the OS says.
    pub cpu_ns_per_step: Option<f64>,
}

/// This thread's CPU time so far, in nanoseconds (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`,
/// exact to the nanosecond); `None` where the OS has no such clock. The first field of
/// `/proc/thread-self/schedstat`, read before, moves only at the scheduler's 4 ms ticks while the
/// thread runs, so a 10 ms run read 0 to 3 ticks and printed `infx` or a figure off by tens of
/// percent.
#[cfg(unix)]
fn thread_cpu_ns() -> Option<u64> {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec that outlives the call.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    if rc != 0 {
        return None;
    }
    let s = u64::try_from(t.tv_sec).ok()?;
    let ns = u64::try_from(t.tv_nsec).ok()?;
    s.checked_mul(1_000_000_000)?.checked_add(ns)
}

#[cfg(not(unix))]
fn thread_cpu_ns() -> Option<u64> {
    None
}

/// The benchmark's test point, as commands in order: an error realization drawn with `seed` (if
/// the model has an error model), 650 rad/s, 350 N excitation on the design preload, and a
/// 200 N cancellation. `alc bench --ipc` sends the same to the plant process it measures.
pub fn commands(model: &RigModel, seed: u64) -> Vec<CommandKind> {
    let mut out = Vec::new();
    if model.errors.is_some() {
        out.push(CommandKind::ErrorSeed { seed });
    }
    out.extend([
        CommandKind::SetFrequency { freq_rad_s: 650.0 },
        CommandKind::Excitation {
            amplitude_n: 350.0,
            phase_deg: 0.0,
            static_n: model.rig.design_preload_n,
        },
        CommandKind::Cancellation {
            amplitude_n: 200.0,
            phase_deg: 170.0,
        },
    ]);
    out
}

/// The benchmark's model with the force-free levitation (`control.rejection = "force-free"`,
/// see [`crate::rejection`]) in place of the rig profile's rejection: `alc bench` and `cargo
/// bench` measure that levitation too, at the same test point.
pub fn force_free(model: &RigModel) -> Result<Arc<RigModel>, SimError> {
    let mut rig = model.rig.clone();
    rig.control.rejection = crate::profile::Rejection::ForceFree;
    Ok(Arc::new(RigModel::new(
        rig,
        model.bearing.clone(),
        model.errors.clone(),
    )?))
}

/// Runs `simulated_s` of the plant at 650 rad/s with 350 N excitation on the design preload, a
/// cancellation and an error realization drawn with `seed` (if the model has an error model),
/// `repeats` times, and returns the fastest repeat (the least disturbed by other load).
pub fn plant<S: Stepper>(
    model: &Arc<RigModel>,
    simulated_s: f64,
    repeats: usize,
    seed: u64,
) -> Result<BenchResult, SimError> {
    let mut best = Duration::MAX;
    let mut best_cpu_ns: Option<u64> = None;
    let blocks =
        (simulated_s * model.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut out = SampleBlock::empty();
    for _ in 0..repeats.max(1) {
        let mut rig: SimRig<S> = SimRig::new(Arc::clone(model), "bench", Start::Levitating)?;
        for (id, kind) in commands(model, seed).into_iter().enumerate() {
            let _ = rig.command(Command {
                id: id as u64 + 1,
                kind,
            });
        }
        let cpu0 = thread_cpu_ns();
        let t0 = Instant::now();
        for _ in 0..blocks {
            rig.run_block(&mut out);
        }
        best = best.min(t0.elapsed());
        if let (Some(a), Some(b)) = (cpu0, thread_cpu_ns()) {
            let used = b.saturating_sub(a);
            best_cpu_ns = Some(best_cpu_ns.map_or(used, |c| c.min(used)));
        }
        std::hint::black_box(&out);
    }
    let steps = (blocks * alc_plant::BLOCK_LEN) as f64;
    let sim_s = steps / model.rig.sample_rate_hz;
    Ok(BenchResult {
        real_time_factor: sim_s / best.as_secs_f64(),
        ns_per_step: best.as_secs_f64() * 1e9 / steps,
        simulated_s: sim_s,
        cpu_ns_per_step: best_cpu_ns.map(|ns| ns as f64 / steps),
    })
}

/// A digest of the bits of every sample, flag and state of `simulated_s` of the plant at the
/// benchmark's test point (see [`commands`]): two runs give the same digest exactly when they
/// give the same bits, so an optimization of the step that must keep the bits can be checked
/// against the code before it (`ALC_BENCH_DIGEST=1 cargo bench -p alc-sim`).
pub fn digest<S: Stepper>(
    model: &Arc<RigModel>,
    simulated_s: f64,
    seed: u64,
) -> Result<u64, SimError> {
    use std::hash::{DefaultHasher, Hasher};

    let blocks =
        (simulated_s * model.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut rig: SimRig<S> = SimRig::new(Arc::clone(model), "digest", Start::Levitating)?;
    for (id, kind) in commands(model, seed).into_iter().enumerate() {
        let _ = rig.command(Command {
            id: id as u64 + 1,
            kind,
        });
    }
    let mut h = DefaultHasher::new();
    let mut out = SampleBlock::empty();
    for _ in 0..blocks {
        rig.run_block(&mut out);
        h.write_u32(out.header.flags.0);
        let channels = out
            .accel_m_s2
            .iter()
            .chain(&out.gap_m)
            .chain(&out.coil_current_a)
            .chain(&out.rel_disp_m)
            .chain(&out.shaker_force_n)
            .chain([&out.truth_bearing_force_n, &out.truth_housing_accel_m_s2]);
        for ch in channels {
            for x in ch {
                h.write_u64(x.to_bits());
            }
        }
        for i in 0..crate::model::STATES {
            h.write_u64(rig.state(i).to_bits());
        }
    }
    Ok(h.finish())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// The thread clock moves with this thread's work, to well under a scheduler tick, and
    /// never faster than the wall clock.
    #[cfg(unix)]
    #[test]
    fn the_thread_cpu_clock_counts_this_threads_work() {
        let wall0 = Instant::now();
        let cpu0 = thread_cpu_ns().unwrap();
        let mut x = 0u64;
        let mut cpu = cpu0;
        // Work until the thread has run 2 ms (a tick is 4 ms), for at most 10 s of wall time.
        while cpu - cpu0 < 2_000_000 && wall0.elapsed() < Duration::from_secs(10) {
            for i in 0..10_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
            std::hint::black_box(x);
            cpu = thread_cpu_ns().unwrap();
        }
        let wall_ns = wall0.elapsed().as_nanos() as u64;
        assert!(cpu - cpu0 >= 2_000_000, "{} ns", cpu - cpu0);
        assert!(
            cpu - cpu0 <= wall_ns + 1_000_000,
            "{} > {wall_ns}",
            cpu - cpu0
        );
    }
}
