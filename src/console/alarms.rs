//! Alarms: the levels of a block's readings against the plant's limits ([`assess`]) and the
//! [`Thresholds`] at which a reading warns or aborts (DESIGN §8). Pure functions of a
//! [`BlockSummary`]; `app` decides what an abort level does (it latches and aborts the run).

use alc_plant::{PlantLimits, ShakerSettings, StatusFlags};

use super::summary::BlockSummary;

/// Severity of a reading or a log entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Ok,
    Warn,
    Abort,
}

/// One reading near a limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Alarm {
    pub level: Level,
    pub text: String,
}

/// Fractions of a limit at which a reading warns and at which it aborts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// Gap margin above touchdown, as a fraction of (nominal − touchdown): below it, warn.
    pub gap_warn: f64,
    pub gap_abort: f64,
    /// Coil current, as a fraction of the limit: above it, warn.
    pub current_warn: f64,
    pub current_abort: f64,
    /// |acceleration| as a fraction of the accelerometer range.
    pub accel_warn: f64,
    pub accel_abort: f64,
    /// |shaker force| as a fraction of the shaker rating.
    pub shaker_warn: f64,
    pub shaker_abort: f64,
    /// Plant time levitating before the gap levels count (lift-off passes near touchdown), in s.
    pub gap_arm_s: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Thresholds {
            gap_warn: 0.5,
            gap_abort: 0.2,
            current_warn: 0.85,
            current_abort: 0.97,
            accel_warn: 0.7,
            accel_abort: 0.9,
            shaker_warn: 0.85,
            shaker_abort: 0.97,
            gap_arm_s: 1.0,
        }
    }
}

fn level(fraction: f64, warn: f64, abort: f64) -> Level {
    if fraction >= abort {
        Level::Abort
    } else if fraction >= warn {
        Level::Warn
    } else {
        Level::Ok
    }
}

/// Level of a gap (margin fraction: 1 at nominal, 0 at touchdown).
pub fn gap_level(gap_m: f64, limits: &PlantLimits, th: &Thresholds) -> Level {
    let span = limits.nominal_gap_m - limits.touchdown_gap_m;
    let margin = (gap_m - limits.touchdown_gap_m) / span;
    if margin <= th.gap_abort {
        Level::Abort
    } else if margin <= th.gap_warn {
        Level::Warn
    } else {
        Level::Ok
    }
}

/// Level of a coil current.
pub fn current_level(current_a: f64, limits: &PlantLimits, th: &Thresholds) -> Level {
    level(
        current_a.abs() / limits.coil_current_a,
        th.current_warn,
        th.current_abort,
    )
}

/// Every reading of a block near a limit. `gaps_armed`: the housing has floated long enough for
/// the gap levels to mean something.
pub fn assess(
    s: &BlockSummary,
    limits: &PlantLimits,
    th: &Thresholds,
    gaps_armed: bool,
) -> Vec<Alarm> {
    let mut out = Vec::new();
    let mut push = |lvl: Level, text: String| {
        if lvl != Level::Ok {
            out.push(Alarm { level: lvl, text });
        }
    };
    if gaps_armed {
        for (k, g) in s.gap_min_m.iter().enumerate() {
            let name = (b'A' + k as u8) as char;
            push(
                gap_level(*g, limits, th),
                format!("gap {name} {:.3} mm near touchdown", g * 1e3),
            );
        }
    }
    let (i, peak) = s
        .coil_peak_a
        .iter()
        .copied()
        .enumerate()
        .fold((0, 0.0), |acc, (i, v)| if v > acc.1 { (i, v) } else { acc });
    // A flag is its own trigger, named as such: the readings beside it may look harmless.
    if s.flags.has(StatusFlags::CURRENT_SATURATED) {
        push(
            Level::Abort,
            "current-saturated flag: a coil current is at its amplifier's limit".into(),
        );
    }
    push(
        current_level(peak, limits, th),
        format!("coil {} {:.2} A near the limit", coil_name(i), peak),
    );
    if s.flags.has(StatusFlags::ACCEL_CLIPPED) {
        push(
            Level::Abort,
            "accel-clipped flag: an accelerometer reading is clipped at its range".into(),
        );
    }
    push(
        level(
            s.accel_peak_m_s2 / limits.accel_range_m_s2,
            th.accel_warn,
            th.accel_abort,
        ),
        format!("acceleration {:.0} m/s² near the range", s.accel_peak_m_s2),
    );
    push(
        level(
            s.shaker_peak_n / limits.shaker_force_n,
            th.shaker_warn,
            th.shaker_abort,
        ),
        format!("shaker force {:.0} N near the limit", s.shaker_peak_n),
    );
    out
}

/// "At", "Ab", "Bt", … for coil index 0..8.
pub fn coil_name(i: usize) -> String {
    let pair = (b'A' + (i / 2) as u8) as char;
    format!("{pair}{}", if i.is_multiple_of(2) { 't' } else { 'b' })
}

/// Whether either shaker is commanded to anything but zero.
pub fn shakers_on(s: &ShakerSettings) -> bool {
    s.excitation_amplitude_n != 0.0 || s.static_n != 0.0 || s.cancellation_amplitude_n != 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{Effect, Msg, Overlay, Pending, update};
    use crate::console::fixtures::{key_msg, live, running, summary};
    use alc_engine::sequence::{AbortCause, Stage};

    /// The effects of an alarm abort whose trigger text contains `needle`.
    fn alarm_abort(effects: &[Effect], needle: &str) -> bool {
        matches!(effects, [Effect::Abort(AbortCause::Alarm(t))] if t.contains(needle))
    }

    #[test]
    fn an_abort_level_stops_the_run_and_latches_until_rearmed() {
        let mut app = live();
        running(&mut app, Stage::Identify { step: 1, of: 2 }, false);
        let mut s = summary(40, true);
        s.coil_peak_a[3] = 7.9;
        let effects = update(&mut app, Msg::Block(Box::new(s.clone())));
        assert!(alarm_abort(&effects, "coil Bb 7.90 A"), "{effects:?}");
        assert!(app.latched.as_ref().unwrap().contains("coil Bb"));
        // Latched: once only, and start/next/re-identify are refused.
        assert!(update(&mut app, Msg::Block(Box::new(s))).is_empty());
        running(&mut app, Stage::Aborted, false);
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::None);
        assert!(update(&mut app, key_msg('n')).is_empty());
        assert!(update(&mut app, key_msg('i')).is_empty());
        update(&mut app, key_msg('a'));
        assert!(app.latched.is_none());
        update(&mut app, key_msg('s'));
        assert_eq!(app.overlay, Overlay::Confirm(Pending::Start));
    }

    #[test]
    fn warning_levels_warn_and_idle_shakers_do_not_abort() {
        let mut app = live();
        let mut s = summary(40, true);
        s.accel_peak_m_s2 = 400.0;
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        assert_eq!(app.alarms[0].level, Level::Warn);
        s.accel_peak_m_s2 = 480.0;
        // Nothing runs and the shakers are off: the level is shown, nothing to abort.
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        assert_eq!(app.alarms[0].level, Level::Abort);
        s.settings.excitation_amplitude_n = 350.0;
        s.shaker_peak_n = 990.0;
        let effects = update(&mut app, Msg::Block(Box::new(s)));
        assert!(alarm_abort(&effects, "acceleration 480"), "{effects:?}");
        assert!(app.latched.is_some());
    }

    #[test]
    fn gaps_count_only_after_the_housing_has_floated_a_while() {
        let mut app = live();
        running(&mut app, Stage::Settle, false);
        let mut s = summary(40, true);
        s.gap_min_m[2] = 1.6e-4;
        // Floating for 0.05 s only: lift-off passes near touchdown.
        assert!(update(&mut app, Msg::Block(Box::new(s.clone()))).is_empty());
        s.first_sample += 20_000;
        let effects = update(&mut app, Msg::Block(Box::new(s)));
        assert!(alarm_abort(&effects, "gap C"), "{effects:?}");
        assert!(app.latched.as_ref().unwrap().contains("gap C"));
    }

    /// A saturated coil aborts naming the flag, not a coil reading that looks harmless.
    #[test]
    fn a_saturation_flag_aborts_naming_the_flag() {
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 1 }, false);
        let mut s = summary(40, true);
        s.flags.set(StatusFlags::CURRENT_SATURATED);
        let effects = update(&mut app, Msg::Block(Box::new(s)));
        assert!(
            alarm_abort(&effects, "current-saturated flag"),
            "{effects:?}"
        );
        let latched = app.latched.clone().unwrap();
        assert!(latched.contains("current-saturated"), "{latched}");
        assert!(!latched.contains("near the limit"), "{latched}");
        // Slew limiting alone is no alarm.
        let mut app = live();
        running(&mut app, Stage::Adapt { iteration: 1 }, false);
        let mut s = summary(40, true);
        s.flags.set(StatusFlags::AMPLIFIER_SLEW_LIMITED);
        assert!(update(&mut app, Msg::Block(Box::new(s))).is_empty());
        assert!(app.alarms.is_empty(), "{:?}", app.alarms);
    }
}
