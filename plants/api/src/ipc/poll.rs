//! The bounded poll of a lockstep hand-off: spin, yield now and then, and give up (to sleep
//! until woken) when the poll's window has passed or the machine turns out to be busy.
//!
//! In lockstep every block is two hand-offs between processes: the commander's step request to
//! the plant, and the block back. A sleep and a wake-up across processes cost tens of
//! microseconds on the 2-vCPU development guest, and now and then hundreds, against a block the
//! plant computes in about 11 µs; so both sides poll for a moment before they sleep. How they
//! poll decides most of the transport's cost. Measured in `alc bench --ipc` (issue 17) with
//! timestamps at each stage of a block, medians of 30,000 blocks:
//!
//! - Yielding at every check (before): the step request reached the plant 1.0 µs after it was
//!   sent, the block the commander 2.0–2.3 µs after the plant stamped it (its `send` included).
//!   A yield that finds nothing else to run takes 0.19 µs here, but it is a system call, and the
//!   other side's hand-off waited for it.
//! - Spinning ([`std::hint::spin_loop`]) between checks, with the two processes on two CPUs:
//!   0.26 µs and 0.77 µs.
//! - Spinning with both processes on one CPU (the scheduler puts them there now and then, and
//!   whenever other work holds the other CPU): each side spun until its next yield before the
//!   other could run, 21–22 µs a hand-off. So a poller whose yield let another task run
//!   ([`OTHER_RAN`]) yields at every check from then on, as before, until [`ALONE_AGAIN`]
//!   yields in a row found nothing else to run ([`Manner`], carried from poll to poll).
//!   Before, a 50 µs spin ahead of the yields had measured 16–44 µs a step at load 3–6 against
//!   6–21 µs yielding, for the same reason.
//! - A poll ends, and the poller sleeps until woken, once its yields gave away more than
//!   [`BUSY_BUDGET`] to other work: on a busy machine a sleeper gets its core back sooner when
//!   woken than a poller that keeps yielding gets it back from every other runnable task
//!   (measured at load 12–14: 1–3 % of the in-process pace in three runs of five when polling
//!   on, 18–39 % when sleeping at once). Before, the first yield over [`BUSY_YIELD`] ended the
//!   poll; on an idle guest that is a timer interrupt or a kernel worker, and it turned a
//!   hand-off into a sleep and a wake-up (one of the slow blocks of `alc bench --ipc`).
//! - The window is the caller's (hundreds of microseconds), so that a plant nobody steps, or a
//!   commander waiting for a slow plant, does not keep a core busy.

use std::time::{Duration, Instant};

/// A spinning poller yields its core at least this often.
const YIELD_EVERY: Duration = Duration::from_micros(20);
/// A yield that took longer than this let another task run on this core (a yield that finds
/// nothing else to run returns in about 0.2 µs here; two task switches take microseconds).
const OTHER_RAN: Duration = Duration::from_micros(2);
/// A yield that took longer than this gave the core to other work for a while.
const BUSY_YIELD: Duration = Duration::from_micros(20);
/// A poll ends once its yields gave away more than this: the machine is busy.
const BUSY_BUDGET: Duration = Duration::from_micros(100);
/// Yields in a row that found nothing else to run, after which a yielding poller spins again.
const ALONE_AGAIN: u32 = 8;
/// `spin_loop` hints between two checks (a few tens of nanoseconds each).
const SPINS: u32 = 4;

/// How a poller polls, carried from one poll to the next: spinning, or yielding at every check
/// since its core is shared (another task ran when it yielded).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Manner {
    /// Yield at every check.
    shared: bool,
    /// Yields in a row that found nothing else to run.
    alone: u32,
}

impl Manner {
    /// Whether the poller yields at every check (its core is shared).
    #[cfg(test)]
    fn shares_core(self) -> bool {
        self.shared
    }

    /// Learns from a yield that took `took`.
    fn yielded(&mut self, took: Duration) {
        if took > OTHER_RAN {
            self.shared = true;
            self.alone = 0;
        } else if self.shared {
            self.alone += 1;
            if self.alone >= ALONE_AGAIN {
                *self = Manner::default();
            }
        }
    }
}

/// One bounded poll: call [`Poll::pause`] between checks until it says to stop.
#[derive(Debug, Clone)]
pub(super) struct Poll {
    until: Instant,
    last_yield: Instant,
    given_away: Duration,
    manner: Manner,
}

impl Poll {
    /// A poll that lasts until `until` at most, in the `manner` the last poll ended in.
    pub(super) fn until(until: Instant, manner: Manner) -> Self {
        Poll {
            until,
            last_yield: Instant::now(),
            given_away: Duration::ZERO,
            manner,
        }
    }

    /// Pauses before the next check: `false` when the poll is over (its window passed, or its
    /// yields showed the machine busy), and the poller should sleep until woken instead.
    pub(super) fn pause(&mut self) -> bool {
        let now = Instant::now();
        if now >= self.until || self.given_away > BUSY_BUDGET {
            return false;
        }
        if !self.manner.shared && now.duration_since(self.last_yield) < YIELD_EVERY {
            for _ in 0..SPINS {
                std::hint::spin_loop();
            }
            return true;
        }
        std::thread::yield_now();
        let after = Instant::now();
        let took = after.duration_since(now);
        self.manner.yielded(took);
        if took > BUSY_YIELD {
            self.given_away += took;
        }
        self.last_yield = after;
        true
    }

    /// The manner to start the next poll in.
    pub(super) fn manner(&self) -> Manner {
        self.manner
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_poll_ends_when_its_window_has_passed() {
        // The window from `start`, so that the poll cannot end before `start` + 2 ms (with the
        // clock read after the window was set, it could, by the time between the two reads).
        let start = Instant::now();
        let mut poll = Poll::until(start + Duration::from_millis(2), Manner::default());
        let mut pauses = 0u64;
        while poll.pause() {
            pauses += 1;
        }
        // The window ended it, or (on a busy machine) the busy budget.
        let busy = poll.given_away > BUSY_BUDGET;
        assert!(busy || start.elapsed() >= Duration::from_millis(2));
        assert!(busy || pauses > 0);
    }

    #[test]
    fn a_poll_whose_window_has_passed_does_not_pause() {
        let mut poll = Poll::until(Instant::now(), Manner::default());
        assert!(!poll.pause());
        assert_eq!(poll.given_away, Duration::ZERO);
    }

    #[test]
    fn yields_that_gave_the_core_away_end_the_poll() {
        let mut poll = Poll::until(
            Instant::now() + Duration::from_secs(3600),
            Manner::default(),
        );
        poll.given_away = BUSY_BUDGET + Duration::from_nanos(1);
        assert!(!poll.pause());
    }

    #[test]
    fn a_poller_whose_yields_let_others_run_yields_until_it_is_alone_again() {
        let mut manner = Manner::default();
        manner.yielded(Duration::from_micros(1));
        assert!(!manner.shares_core());
        manner.yielded(OTHER_RAN + Duration::from_nanos(1));
        assert!(manner.shares_core());
        for _ in 1..ALONE_AGAIN {
            manner.yielded(Duration::from_nanos(200));
        }
        assert!(manner.shares_core());
        manner.yielded(OTHER_RAN + Duration::from_nanos(1));
        for _ in 1..ALONE_AGAIN {
            manner.yielded(Duration::from_nanos(200));
        }
        assert!(manner.shares_core());
        manner.yielded(Duration::from_nanos(200));
        assert!(!manner.shares_core());
    }
}
