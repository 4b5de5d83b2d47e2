//! How fast a served plant computes its blocks, and the wall-clock schedule of a paced one.
//!
//! Both servers of a plant use these: the iceoryx2 server of `alc_plant::ipc` and the UDP
//! controller emulator of `alc-bridge`. [`Pace::Realtime`] and [`Pace::Factor`] compute blocks at
//! a steady rate against the wall clock, on a [`Schedule`]; [`Pace::Lockstep`] computes a block
//! only when the commanding client asks for one, so that the plant sees exactly the sequence of
//! commands and blocks it would see in-process.
//!
//! Nothing here reads the clock: the schedule is told `now` by its server.

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use crate::BLOCK_LEN;

/// A paced server that falls this far behind its schedule starts a new one instead of racing.
pub const RESYNC_AFTER: Duration = Duration::from_secs(1);

/// How fast a served plant computes its blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// One block per block duration of wall-clock time (10 ms at 10 kHz).
    Realtime,
    /// This many times faster than real time (`2.0`: a 10 ms block every 5 ms), at a steady rate.
    Factor(f64),
    /// A block only when the commanding client asks for one ("as fast as the client", `--pace
    /// max`); a command takes effect at the same sample as in-process.
    Lockstep,
}

/// A pace that is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PaceError {
    #[error("pace factor '{0}' is not a positive number")]
    Factor(f64),
    #[error("pace '{0}' is not 'realtime', 'max' or a positive factor")]
    Unknown(String),
}

impl Pace {
    /// How many times faster than real time the plant runs (`None` for lockstep).
    pub fn factor(self) -> Option<f64> {
        match self {
            Pace::Realtime => Some(1.0),
            Pace::Factor(f) => Some(f),
            Pace::Lockstep => None,
        }
    }

    /// The pace itself, if its factor is a positive number.
    pub fn check(self) -> Result<Self, PaceError> {
        match self {
            Pace::Factor(f) if !(f.is_finite() && f > 0.0) => Err(PaceError::Factor(f)),
            pace => Ok(pace),
        }
    }

    /// Wall-clock time between blocks of a plant sampled at `sample_rate_hz` (`None` in
    /// lockstep, or when the period is not a duration).
    pub fn block_period(self, sample_rate_hz: f64) -> Option<Duration> {
        let factor = self.factor()?;
        Duration::try_from_secs_f64(BLOCK_LEN as f64 / sample_rate_hz / factor).ok()
    }
}

impl fmt::Display for Pace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Pace::Realtime => f.write_str("realtime"),
            Pace::Factor(x) => write!(f, "{x}"),
            Pace::Lockstep => f.write_str("max"),
        }
    }
}

impl FromStr for Pace {
    type Err = PaceError;

    /// Parses `realtime`, `max` (lockstep) or a factor such as `10`.
    fn from_str(s: &str) -> Result<Self, PaceError> {
        match s {
            "realtime" => Ok(Pace::Realtime),
            "max" => Ok(Pace::Lockstep),
            _ => match s.parse::<f64>() {
                Ok(f) => Pace::Factor(f).check(),
                Err(_) => Err(PaceError::Unknown(s.to_string())),
            },
        }
    }
}

/// The wall-clock schedule of a paced server: block `count` is due at `start + count · period`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schedule {
    period: Duration,
    start: Instant,
    count: u64,
}

/// A block taken from a [`Schedule`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Due {
    /// When the block was due.
    pub at: Instant,
    /// Whether the schedule had fallen more than [`RESYNC_AFTER`] behind and started anew.
    pub resynced: bool,
}

impl Schedule {
    /// The schedule of a plant sampled at `sample_rate_hz` run at `pace`, its first block due
    /// `now` (`None` in lockstep).
    pub fn new(sample_rate_hz: f64, pace: Pace, now: Instant) -> Option<Self> {
        pace.block_period(sample_rate_hz).map(|period| Schedule {
            period,
            start: now,
            count: 0,
        })
    }

    /// Wall-clock time between blocks.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// When the next block is due.
    pub fn due(&self) -> Instant {
        self.start + self.period.mul_f64(self.count as f64)
    }

    /// Whether the next block is due at `now`.
    pub fn is_due(&self, now: Instant) -> bool {
        now >= self.due()
    }

    /// Takes the next block (call it when [`Schedule::is_due`]): a schedule more than
    /// [`RESYNC_AFTER`] behind starts anew at `now` instead of racing to catch up.
    pub fn take(&mut self, now: Instant) -> Due {
        let resynced = now.saturating_duration_since(self.due()) > RESYNC_AFTER;
        if resynced {
            self.start = now;
            self.count = 0;
        }
        let at = self.due();
        self.count += 1;
        Due { at, resynced }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paces_are_parsed() {
        assert_eq!("realtime".parse::<Pace>().unwrap(), Pace::Realtime);
        assert_eq!("max".parse::<Pace>().unwrap(), Pace::Lockstep);
        assert_eq!("12.5".parse::<Pace>().unwrap(), Pace::Factor(12.5));
        for bad in ["0", "-1", "NaN", "fast"] {
            let err = bad.parse::<Pace>().unwrap_err().to_string();
            assert!(err.contains(&format!("'{bad}'")), "{err}");
        }
    }

    #[test]
    fn block_period_follows_the_pace() {
        assert_eq!(
            Pace::Realtime.block_period(10_000.0),
            Some(Duration::from_millis(10))
        );
        assert_eq!(
            Pace::Factor(10.0).block_period(10_000.0),
            Some(Duration::from_millis(1))
        );
        assert_eq!(Pace::Lockstep.block_period(10_000.0), None);
    }

    #[test]
    fn a_schedule_steps_by_its_period_and_resyncs_when_far_behind() {
        let t0 = Instant::now();
        assert_eq!(Schedule::new(10_000.0, Pace::Lockstep, t0), None);
        let mut s = Schedule::new(10_000.0, Pace::Realtime, t0).unwrap();
        assert!(s.is_due(t0));
        assert_eq!(
            s.take(t0),
            Due {
                at: t0,
                resynced: false
            }
        );
        let next = t0 + Duration::from_millis(10);
        assert_eq!(s.due(), next);
        assert!(!s.is_due(t0 + Duration::from_millis(9)));
        // A little late: the block keeps its slot.
        let late = next + Duration::from_millis(500);
        assert_eq!(
            s.take(late),
            Due {
                at: next,
                resynced: false
            }
        );
        // Far behind: a new schedule from now.
        let far = late + Duration::from_secs(2);
        assert_eq!(
            s.take(far),
            Due {
                at: far,
                resynced: true
            }
        );
        assert_eq!(s.due(), far + Duration::from_millis(10));
    }
}
