//! The session's results (issue 13 items 2–4): one [`ResultRow`] per run that ended (its
//! [`RunRecord`] as `alc run --json` prints it, the plant, when), the [`History`] of the
//! session, its scrolling ([`HistoryView`]), the export prompt ([`ExportPrompt`]), the CSV
//! columns ([`CSV_HEADER`], [`csv_fields`]) and the number formats the report screen, the
//! history and the exported report share.
//!
//! Pure: no I/O, no clock (the shell stamps the wall time; `export` writes the files). The
//! [`History`] lives in the `App`, which outlives plant switches, so it keeps every run of the
//! session whatever plant it ran on.

use std::path::PathBuf;

use alc_engine::record::{ResultClass, RunRecord};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// One run that ended (reached its report or was aborted), as the session keeps it.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// The run's number in the session, from 1.
    pub number: u32,
    /// When the run ended, in seconds since the Unix epoch (UTC).
    pub ended_unix_s: f64,
    /// The plant it ran on, and its kind (`sim`, `bridge`).
    pub plant: String,
    pub plant_kind: String,
    /// The run's record; its `bearing` is the console-started simulation's bearing, or
    /// `unknown` for a plant the console did not start.
    pub record: RunRecord,
    /// Where its `result.json` was saved, if it was (the console records).
    pub saved: Option<PathBuf>,
    /// Ended by an abort (the operator, an alarm, the plant) rather than at its report: its
    /// report screen does not open by itself, so that the frozen panels stay in sight.
    pub aborted: bool,
}

/// Every run of the session, oldest first.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct History {
    pub rows: Vec<ResultRow>,
    /// The session's name (`<unix start time>-<pid>`), a column of the CSV files.
    pub session: String,
    /// Where `e` offers to write the report: beside the recordings (`<record dir>/report-
    /// <session>`), or `alc-report-<session>` in the working directory when not recording.
    pub default_export_dir: PathBuf,
}

impl History {
    pub fn new(session: impl Into<String>, default_export_dir: PathBuf) -> Self {
        History {
            rows: Vec::new(),
            session: session.into(),
            default_export_dir,
        }
    }

    /// The number the next run gets.
    pub fn next_number(&self) -> u32 {
        self.rows.last().map_or(1, |r| r.number + 1)
    }
}

/// Rows a PgUp/PgDn moves in the history (the 80×24 table shows 17).
pub const PAGE_ROWS: usize = 10;

/// The history screen's keys, as its title shows them.
pub const HISTORY_HINT: &str = "↑↓ PgUp PgDn · Enter report · e export · Esc";

/// What a key did in the history screen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistoryInput {
    Stay,
    /// Enter: show this run's report (an index into `History::rows`).
    Open(usize),
}

/// The history screen: which run is selected (the table scrolls to keep it in sight).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HistoryView {
    pub selected: usize,
}

impl HistoryView {
    /// The view with the newest of `rows` runs selected.
    pub fn newest(rows: usize) -> Self {
        HistoryView {
            selected: rows.saturating_sub(1),
        }
    }

    /// ↑/↓ (and `k`/`j`) move one run, PgUp/PgDn [`PAGE_ROWS`], Home/End to the ends, Enter opens
    /// the selected run's report.
    pub fn key(&mut self, k: KeyEvent, rows: usize) -> HistoryInput {
        let last = rows.saturating_sub(1);
        let s = self.selected.min(last);
        self.selected = match k.code {
            KeyCode::Up | KeyCode::Char('k') => s.saturating_sub(1),
            KeyCode::Down | KeyCode::Char('j') => (s + 1).min(last),
            KeyCode::PageUp => s.saturating_sub(PAGE_ROWS),
            KeyCode::PageDown => (s + PAGE_ROWS).min(last),
            KeyCode::Home => 0,
            KeyCode::End => last,
            KeyCode::Enter if rows > 0 => return HistoryInput::Open(s),
            _ => s,
        };
        HistoryInput::Stay
    }

    /// The first row shown in a table of `height` rows: the selected row stays in sight.
    pub fn offset(&self, height: usize, rows: usize) -> usize {
        let height = height.max(1);
        let sel = self.selected.min(rows.saturating_sub(1));
        sel.saturating_sub(height - 1)
            .min(rows.saturating_sub(height))
    }
}

/// The export prompt: the directory the report goes to, as typed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExportPrompt {
    pub text: String,
    /// Why the last export failed, in full.
    pub error: Option<String>,
    /// Submitted; waiting for the shell to say how it went.
    pub busy: bool,
}

/// The prompt's keys, as its last line shows them.
pub const PROMPT_HINT: &str = "Enter writes · Esc cancels · Ctrl-U clears · Ctrl-C STOP";

/// What a key did in the export prompt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PromptInput {
    Stay,
    Cancel,
    /// Enter: write the report into this directory.
    Submit(PathBuf),
}

impl ExportPrompt {
    pub fn new(default: &std::path::Path) -> Self {
        ExportPrompt {
            text: default.display().to_string(),
            error: None,
            busy: false,
        }
    }

    /// Typing edits the path; Enter submits a non-empty one, Esc cancels.
    pub fn key(&mut self, k: KeyEvent) -> PromptInput {
        if self.busy {
            return PromptInput::Stay;
        }
        match k.code {
            KeyCode::Esc => return PromptInput::Cancel,
            KeyCode::Enter => {
                let t = self.text.trim();
                if t.is_empty() {
                    self.error = Some("name a directory".into());
                } else {
                    self.error = None;
                    self.busy = true;
                    return PromptInput::Submit(PathBuf::from(t));
                }
            }
            KeyCode::Backspace => {
                self.text.pop();
            }
            KeyCode::Char('u') if k.modifiers.contains(KeyModifiers::CONTROL) => self.text.clear(),
            KeyCode::Char(c) if !k.modifiers.contains(KeyModifiers::CONTROL) => self.text.push(c),
            _ => {}
        }
        PromptInput::Stay
    }
}

/// A value with `prec` decimals, or `—` when it is missing or not finite (never NaN or inf).
pub fn num(x: Option<f64>, prec: usize) -> String {
    match x {
        Some(x) if x.is_finite() => format!("{x:.prec$}"),
        _ => "—".into(),
    }
}

/// A value in 4 significant digits, plain between 0.01 and 10^4, else in e-notation.
pub fn sig(x: Option<f64>) -> String {
    match x {
        Some(x) if x.is_finite() => {
            let a = x.abs();
            if a == 0.0 || (0.01..10_000.0).contains(&a) {
                let prec = if a >= 1000.0 {
                    1
                } else if a >= 100.0 {
                    2
                } else {
                    3
                };
                format!("{x:.prec$}")
            } else {
                format!("{x:.3e}")
            }
        }
        _ => "—".into(),
    }
}

/// A half-width with 3 decimals, or in e-notation below 0.01 (an ideal sensor's interval is
/// not shown as zero): `±0.123`, `±2.1e-5`; `± —` when there is none.
fn half_width(u: Option<f64>, unit: &str) -> String {
    match u {
        Some(u) if u.is_finite() && u.abs() >= 0.01 => format!("±{u:.3}{unit}"),
        Some(0.0) => format!("±0{unit}"),
        Some(u) if u.is_finite() => format!("±{u:.1e}{unit}"),
        _ => "± —".into(),
    }
}

/// A 95 % half-width in percent: `±0.123 %`, or `± —` when there is none.
pub fn pct(u: Option<f64>) -> String {
    half_width(u, " %")
}

/// A 95 % half-width of a phase, in degrees.
pub fn deg(u: Option<f64>) -> String {
    half_width(u, "°")
}

/// The 95 % interval `[lo … hi]` of `x` with a relative half-width of `u` percent.
pub fn interval(x: Option<f64>, u: Option<f64>) -> String {
    match (x, u) {
        (Some(x), Some(u)) if x.is_finite() && u.is_finite() => {
            let h = x.abs() * u / 100.0;
            format!("[{} … {}]", sig(Some(x - h)), sig(Some(x + h)))
        }
        _ => String::new(),
    }
}

/// The result class in capitals, as the report and the history show it.
pub fn class_label(c: ResultClass) -> &'static str {
    match c {
        ResultClass::Strong => "STRONG",
        ResultClass::Weak => "WEAK",
        ResultClass::Failure => "FAILURE",
    }
}

/// The UTC date and time of a Unix time: `2026-12-15 15:04:05`.
pub fn utc(unix_s: f64) -> String {
    let s = if unix_s.is_finite() && unix_s > 0.0 {
        unix_s.floor() as i64
    } else {
        0
    };
    let (days, secs) = (s.div_euclid(86_400), s.rem_euclid(86_400));
    // Civil from days (H. Hinnant's algorithm), proleptic Gregorian.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        secs / 3600,
        (secs % 3600) / 60,
        secs % 60
    )
}

/// The time of day (UTC) of a Unix time: `15:04:05`.
pub fn utc_time(unix_s: f64) -> String {
    utc(unix_s).split_off(11)
}

/// The columns of `results.csv` (the session's, and the exported one).
pub const CSV_HEADER: [&str; 33] = [
    "session",
    "run",
    "ended_utc",
    "plant",
    "plant_kind",
    "bearing",
    "freq_rad_s",
    "freq_hz",
    "excitation_n",
    "static_n",
    "result",
    "reason",
    "attempts",
    "iterations",
    "force_n",
    "force_u95_pct",
    "force_phase_deg",
    "force_phase_u95_deg",
    "stiffness_n_m",
    "stiffness_u95_pct",
    "damping_n_s_m",
    "damping_u95_pct",
    "rel_disp_m",
    "rel_disp_phase_deg",
    "residual_accel_m_s2",
    "residual_force_fraction",
    "true_force_n",
    "true_force_phase_deg",
    "error_pct",
    "error_phase_deg",
    "simulated_s",
    "wall_s",
    "result_json",
];

/// A run's row of `results.csv`, in [`CSV_HEADER`]'s order: full precision, an empty field
/// where the run measured nothing (never NaN).
pub fn csv_fields(session: &str, row: &ResultRow) -> Vec<String> {
    let r = &row.record;
    let f = |x: Option<f64>| match x {
        Some(x) if x.is_finite() => format!("{x}"),
        _ => String::new(),
    };
    let force = r.identified_force;
    let kc = r.coefficients;
    let u = r.uncertainty;
    vec![
        session.to_string(),
        row.number.to_string(),
        utc(row.ended_unix_s),
        row.plant.clone(),
        row.plant_kind.clone(),
        r.bearing.clone(),
        f(Some(r.freq_rad_s)),
        f(Some(r.freq_rad_s / std::f64::consts::TAU)),
        f(Some(r.excitation.amplitude_n)),
        f(Some(r.excitation.static_n)),
        r.result.as_str().to_string(),
        r.reason.clone().unwrap_or_default(),
        r.attempts.to_string(),
        r.iterations.to_string(),
        f(force.map(|p| p.amplitude_n)),
        f(u.amplitude_pct),
        f(force.map(|p| p.phase_deg)),
        f(u.phase_deg),
        f(kc.map(|c| c.stiffness_n_m)),
        f(u.stiffness_pct),
        f(kc.map(|c| c.damping_n_s_m)),
        f(u.damping_pct),
        f(r.relative_displacement.map(|x| x.amplitude_m)),
        f(r.relative_displacement.map(|x| x.phase_deg)),
        f(r.residual_accel_m_s2),
        f(r.residual_force_fraction),
        f(r.true_force.map(|p| p.amplitude_n)),
        f(r.true_force.map(|p| p.phase_deg)),
        f(r.error.map(|e| e.amplitude_pct)),
        f(r.error.map(|e| e.phase_deg)),
        f(Some(r.simulated_s)),
        f(Some(r.wall_s)),
        row.saved
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default(),
    ]
}

/// The history table's header and a run's cells, as the history screen and the Markdown
/// report show them (short numbers; the CSV has them in full).
pub const TABLE_HEADER: [&str; 10] = [
    "#", "time UTC", "plant", "bearing", "rad/s", "N", "result", "force N", "k N/m", "c N s/m",
];

/// A run's cells under [`TABLE_HEADER`].
pub fn table_cells(row: &ResultRow) -> [String; 10] {
    let r = &row.record;
    [
        row.number.to_string(),
        utc_time(row.ended_unix_s),
        row.plant.clone(),
        r.bearing.clone(),
        format!("{:.0}", r.freq_rad_s),
        format!("{:.0}", r.excitation.amplitude_n),
        r.result.as_str().to_string(),
        num(r.identified_force.map(|p| p.amplitude_n), 2),
        sig(r.coefficients.map(|c| c.stiffness_n_m)),
        sig(r.coefficients.map(|c| c.damping_n_s_m)),
    ]
}

/// The report of one run as (label, value) lines, for the report screen and the Markdown
/// report. A failure identified nothing: its force, stiffness and damping say so, and the
/// result line says why.
pub fn report_fields(row: &ResultRow) -> Vec<(&'static str, String)> {
    let r = &row.record;
    let u = r.uncertainty;
    let failed = r.result == ResultClass::Failure;
    let mut out = vec![(
        "test point",
        format!(
            "{:.0} rad/s ({:.2} Hz) · {:.0} N · static {:.0} N",
            r.freq_rad_s,
            r.freq_rad_s / std::f64::consts::TAU,
            r.excitation.amplitude_n,
            r.excitation.static_n
        ),
    )];
    let result = match &r.reason {
        Some(why) => format!("{}: {why}", class_label(r.result)),
        None => class_label(r.result).to_string(),
    };
    out.push(("result", result));
    let missing = |what: &str| {
        if failed {
            format!("— (not identified: the run failed){what}")
        } else {
            format!("—{what}")
        }
    };
    match r.identified_force {
        Some(f) => {
            let a = Some(f.amplitude_n);
            out.push((
                "force amplitude",
                format!(
                    "{} N {} {}",
                    num(a, 2),
                    pct(u.amplitude_pct),
                    interval(a, u.amplitude_pct)
                ),
            ));
            out.push((
                "force phase",
                format!("{:+.2}° {}", f.phase_deg, deg(u.phase_deg)),
            ));
        }
        None => out.push(("force amplitude", missing(""))),
    }
    match r.coefficients {
        Some(c) => {
            let (k, d) = (Some(c.stiffness_n_m), Some(c.damping_n_s_m));
            out.push((
                "stiffness k",
                format!(
                    "{} N/m {} {}",
                    sig(k),
                    pct(u.stiffness_pct),
                    interval(k, u.stiffness_pct)
                ),
            ));
            out.push((
                "damping c",
                format!(
                    "{} N s/m {} {}",
                    sig(d),
                    pct(u.damping_pct),
                    interval(d, u.damping_pct)
                ),
            ));
        }
        None => {
            out.push(("stiffness k", missing(" N/m")));
            out.push(("damping c", missing(" N s/m")));
        }
    }
    out.push((
        "rel. displacement",
        match r.relative_displacement {
            Some(x) => format!("{} m {:+.2}°", sig(Some(x.amplitude_m)), x.phase_deg),
            None => "—".into(),
        },
    ));
    let fraction = r
        .residual_force_fraction
        .filter(|x| x.is_finite())
        .map(|x| format!(" · {} % of the force", sig(Some(x * 100.0))))
        .unwrap_or_default();
    out.push((
        "residual accel",
        format!("{} m/s²{fraction}", sig(r.residual_accel_m_s2)),
    ));
    out.push((
        "attempts",
        format!(
            "{} · iterations {} · plant time {:.1} s · wall {:.1} s",
            r.attempts, r.iterations, r.simulated_s, r.wall_s
        ),
    ));
    if let Some(t) = r.true_force {
        let err = r
            .error
            .map(|e| format!(" · error {:+.3} % {:+.2}°", e.amplitude_pct, e.phase_deg))
            .unwrap_or_default();
        out.push((
            "true force",
            format!(
                "{} N {:+.2}°{err}",
                num(Some(t.amplitude_n), 2),
                t.phase_deg
            ),
        ));
    }
    out.push((
        "plant",
        format!("{} ({}) · bearing {}", row.plant, row.plant_kind, r.bearing),
    ));
    out.push((
        "saved",
        match &row.saved {
            Some(p) => p.display().to_string(),
            None => "not saved (the console does not record)".into(),
        },
    ));
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use alc_engine::record::{
        Coefficients, Excitation, PolarDisplacement, PolarForce, Uncertainty,
    };

    /// A strong run at 650 rad/s on the soft bearing (numbers of the shipped rig's order).
    pub(crate) fn strong_row(number: u32, plant: &str) -> ResultRow {
        ResultRow {
            number,
            ended_unix_s: 1_797_347_011.5,
            plant: plant.into(),
            plant_kind: "sim".into(),
            record: RunRecord {
                bearing: "soft".into(),
                freq_rad_s: 650.0,
                excitation: Excitation {
                    amplitude_n: 350.0,
                    phase_deg: 0.0,
                    static_n: 175.0,
                },
                result: ResultClass::Strong,
                reason: None,
                attempts: 1,
                iterations: 3,
                identified_force: Some(PolarForce {
                    amplitude_n: 351.234,
                    phase_deg: -12.5,
                }),
                true_force: Some(PolarForce {
                    amplitude_n: 351.2,
                    phase_deg: -12.49,
                }),
                error: Some(alc_engine::record::ForceError {
                    amplitude_pct: 0.0097,
                    phase_deg: -0.01,
                }),
                residual_accel_m_s2: Some(0.0021),
                residual_force_fraction: Some(0.000125),
                relative_displacement: Some(PolarDisplacement {
                    amplitude_m: 2.5e-5,
                    phase_deg: -20.0,
                }),
                coefficients: Some(Coefficients {
                    stiffness_n_m: 1.3456e7,
                    damping_n_s_m: 1234.5,
                }),
                uncertainty: Uncertainty {
                    amplitude_pct: Some(0.05),
                    phase_deg: Some(0.03),
                    stiffness_pct: Some(0.4),
                    damping_pct: Some(4.2),
                },
                simulated_s: 12.3,
                wall_s: 12.5,
                error_seed: None,
                blocks_after_gaps: 0,
                plant_fault: false,
                stages: Vec::new(),
            },
            saved: Some(PathBuf::from("rec/1-sim/run-1/result.json")),
            aborted: false,
        }
    }

    /// A failure: nothing identified, and why.
    pub(crate) fn failed_row(number: u32, plant: &str) -> ResultRow {
        let mut r = strong_row(number, plant);
        let rec = &mut r.record;
        rec.result = ResultClass::Failure;
        rec.reason = Some("aborted by the operator".into());
        rec.identified_force = None;
        rec.error = None;
        rec.coefficients = None;
        rec.uncertainty = Uncertainty::default();
        rec.residual_force_fraction = None;
        r.saved = None;
        r.aborted = true;
        r
    }

    fn k(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    #[test]
    fn numbers_never_show_nan_or_inf() {
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(num(Some(x), 2), "—");
            assert_eq!(sig(Some(x)), "—");
            assert_eq!(pct(Some(x)), "± —");
            assert_eq!(interval(Some(x), Some(1.0)), "");
        }
        assert_eq!(num(None, 2), "—");
        assert_eq!(sig(Some(1.3456e7)), "1.346e7");
        assert_eq!(sig(Some(1234.5)), "1234.5");
        assert_eq!(sig(Some(351.234)), "351.23");
        assert_eq!(sig(Some(0.0)), "0.000");
        assert_eq!(pct(Some(0.4)), "±0.400 %");
        assert_eq!(pct(Some(2.08e-5)), "±2.1e-5 %");
        assert_eq!(pct(Some(0.0)), "±0 %");
        assert_eq!(deg(Some(0.03)), "±0.030°");
        assert_eq!(interval(Some(1000.0), Some(1.0)), "[990.00 … 1010.0]");
        assert_eq!(class_label(ResultClass::Weak), "WEAK");
    }

    #[test]
    fn utc_dates_are_civil() {
        assert_eq!(utc(0.0), "1970-01-01 00:00:00");
        assert_eq!(utc(951_782_400.0), "2000-02-29 00:00:00");
        assert_eq!(utc(1_797_347_011.9), "2026-12-15 15:03:31");
        assert_eq!(utc_time(1_797_347_011.9), "15:03:31");
        assert_eq!(utc(f64::NAN), "1970-01-01 00:00:00");
    }

    #[test]
    fn history_scrolls_by_line_and_page_and_keeps_the_selection_in_sight() {
        let rows = 25;
        let mut v = HistoryView::newest(rows);
        assert_eq!(v.selected, 24);
        assert_eq!(v.offset(10, rows), 15);
        v.key(k(KeyCode::PageUp), rows);
        assert_eq!(v.selected, 14);
        assert_eq!(v.offset(10, rows), 5);
        v.key(k(KeyCode::PageUp), rows);
        v.key(k(KeyCode::PageUp), rows);
        assert_eq!(v.selected, 0);
        assert_eq!(v.offset(10, rows), 0);
        v.key(k(KeyCode::Up), rows);
        assert_eq!(v.selected, 0);
        v.key(k(KeyCode::Down), rows);
        v.key(k(KeyCode::Char('j')), rows);
        assert_eq!(v.selected, 2);
        v.key(k(KeyCode::PageDown), rows);
        v.key(k(KeyCode::PageDown), rows);
        v.key(k(KeyCode::PageDown), rows);
        assert_eq!(v.selected, 24);
        v.key(k(KeyCode::Home), rows);
        assert_eq!(v.selected, 0);
        v.key(k(KeyCode::End), rows);
        assert_eq!(v.key(k(KeyCode::Enter), rows), HistoryInput::Open(24));
        // A table taller than the history starts at its first row.
        assert_eq!(v.offset(40, rows), 0);
        // No runs: nothing to open, nothing moves.
        let mut e = HistoryView::newest(0);
        assert_eq!(e.key(k(KeyCode::Enter), 0), HistoryInput::Stay);
        assert_eq!(e.key(k(KeyCode::Down), 0), HistoryInput::Stay);
        assert_eq!(e.selected, 0);
    }

    #[test]
    fn the_prompt_edits_submits_and_cancels() {
        let mut p = ExportPrompt::new(std::path::Path::new("rec/report-1"));
        assert_eq!(p.text, "rec/report-1");
        p.key(k(KeyCode::Backspace));
        p.key(k(KeyCode::Char('x')));
        assert_eq!(p.text, "rec/report-x");
        p.key(KeyEvent::new(KeyCode::Char('u'), KeyModifiers::CONTROL));
        assert_eq!(p.text, "");
        assert_eq!(p.key(k(KeyCode::Enter)), PromptInput::Stay);
        assert!(p.error.is_some());
        for c in "out".chars() {
            p.key(k(KeyCode::Char(c)));
        }
        assert_eq!(
            p.key(k(KeyCode::Enter)),
            PromptInput::Submit(PathBuf::from("out"))
        );
        assert!(p.busy);
        // While the shell writes, keys wait.
        assert_eq!(p.key(k(KeyCode::Char('z'))), PromptInput::Stay);
        assert_eq!(p.text, "out");
        p.busy = false;
        assert_eq!(p.key(k(KeyCode::Esc)), PromptInput::Cancel);
    }

    #[test]
    fn csv_rows_follow_the_header_and_leave_unmeasured_fields_empty() {
        let strong = csv_fields("s1", &strong_row(1, "sim-a"));
        assert_eq!(strong.len(), CSV_HEADER.len());
        let col = |name: &str| CSV_HEADER.iter().position(|h| *h == name).unwrap();
        assert_eq!(strong[col("run")], "1");
        assert_eq!(strong[col("result")], "strong");
        assert_eq!(strong[col("stiffness_n_m")], "13456000");
        assert_eq!(strong[col("damping_u95_pct")], "4.2");
        assert_eq!(strong[col("ended_utc")], "2026-12-15 15:03:31");
        let failed = csv_fields("s1", &failed_row(2, "sim-b"));
        assert_eq!(failed.len(), CSV_HEADER.len());
        for name in ["force_n", "stiffness_n_m", "damping_n_s_m", "force_u95_pct"] {
            assert_eq!(failed[col(name)], "", "{name}");
        }
        assert_eq!(failed[col("reason")], "aborted by the operator");
        assert!(
            failed
                .iter()
                .all(|f| !f.contains("NaN") && !f.contains("inf"))
        );
        let cells = table_cells(&failed_row(2, "sim-b"));
        assert_eq!(cells[7], "—");
        assert_eq!(cells[8], "—");
    }

    #[test]
    fn a_failure_reports_no_force_stiffness_or_damping_and_says_why() {
        let f = report_fields(&failed_row(3, "sim-a"));
        let get = |l: &str| f.iter().find(|(k, _)| *k == l).unwrap().1.clone();
        assert!(get("result").contains("FAILURE: aborted by the operator"));
        for l in ["force amplitude", "stiffness k", "damping c"] {
            assert!(get(l).contains("not identified"), "{l}: {}", get(l));
        }
        let s = report_fields(&strong_row(1, "sim-a"));
        let get = |l: &str| s.iter().find(|(k, _)| *k == l).unwrap().1.clone();
        assert_eq!(
            get("stiffness k"),
            "1.346e7 N/m ±0.400 % [1.340e7 … 1.351e7]"
        );
        assert_eq!(get("damping c"), "1234.5 N s/m ±4.200 % [1182.7 … 1286.3]");
        assert_eq!(
            get("force amplitude"),
            "351.23 N ±0.050 % [351.06 … 351.41]"
        );
        assert_eq!(get("force phase"), "-12.50° ±0.030°");
        assert!(
            s.iter()
                .all(|(_, v)| !v.contains("NaN") && !v.contains("inf"))
        );
    }

    #[test]
    fn run_numbers_follow_the_history() {
        let mut h = History::new("s", PathBuf::from("r"));
        assert_eq!(h.next_number(), 1);
        h.rows.push(strong_row(1, "a"));
        h.rows.push(strong_row(2, "b"));
        assert_eq!(h.next_number(), 3);
    }
}
