//! Render functions of the results screens (issue 13 items 2–4): a run's report, the session
//! history and the export prompt. Like `view`, they read only their arguments.
//!
//! The report and the history cover the panels below the header and status lines (so the
//! connection, the stage and any alarm stay in sight); their lines wrap rather than being cut,
//! and their numbers come from `results`, so no NaN or `inf` is shown.

use ratatui::Frame;
use ratatui::layout::Rect;
use ratatui::style::Modifier;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Clear, Paragraph, Wrap};

use super::app::App;
use super::results::{
    ExportPrompt, HISTORY_HINT, HistoryView, PROMPT_HINT, TABLE_HEADER, class_label, report_fields,
    table_cells,
};
use super::view::{Theme, panel, popup};
use alc_engine::record::ResultClass;

/// The report screen's keys, as its last line shows them.
pub const REPORT_HINT: &str = "Esc close · h history · e export · x STOP";

/// Width of the label column of the report.
const LABEL_W: usize = 18;

/// The screen below the header and status lines, cleared.
fn screen_area(f: &mut Frame, area: Rect) -> Rect {
    let r = Rect {
        y: area.y + 2,
        height: area.height.saturating_sub(2),
        ..area
    };
    f.render_widget(Clear, r);
    r
}

/// ```text
/// ┌report · run 2 of 3 · STRONG · sim-42────────────────────────────────────────┐
/// │test point        650 rad/s (103.45 Hz) · 350 N · static 175 N               │
/// │result            STRONG                                                     │
/// │force amplitude   351.23 N ±0.050 % [351.06 … 351.41]                        │
/// │force phase       -12.50° ±0.030°                                            │
/// │stiffness k       1.346e7 N/m ±0.400 % [1.340e7 … 1.351e7]                   │
/// │damping c         1234.5 N s/m ±4.200 % [1182.7 … 1286.3]                    │
/// │rel. displacement · residual accel · attempts · true force · plant · saved   │
/// │Esc close · h history · e export · x STOP                                    │
/// └─────────────────────────────────────────────────────────────────────────────┘
/// ```
pub fn report(f: &mut Frame, area: Rect, app: &App, index: usize, t: &Theme) {
    let r = screen_area(f, area);
    let rows = &app.results.rows;
    let Some(row) = rows.get(index) else {
        return;
    };
    let class = row.record.result;
    let style = match class {
        ResultClass::Strong => t.ok,
        ResultClass::Weak => t.warn,
        ResultClass::Failure => t.alarm,
    };
    let mut lines: Vec<Line> = report_fields(row)
        .into_iter()
        .map(|(label, value)| {
            let value_style = match label {
                "result" => style,
                "force amplitude" | "stiffness k" | "damping c" => t.title,
                _ => t.text,
            };
            Line::from(vec![
                Span::styled(format!("{label:<LABEL_W$}"), t.dim),
                Span::styled(value, value_style),
            ])
        })
        .collect();
    lines.push(Line::raw(""));
    lines.push(Line::styled(REPORT_HINT, t.key));
    let title = format!(
        "report · run {} of {} · {} · {}",
        row.number,
        rows.len(),
        class_label(class),
        row.plant
    );
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: false })
            .block(panel(&title, false, t)),
        r,
    );
}

/// Column widths of the history table, under [`TABLE_HEADER`] (78 with the spaces: the
/// inside of an 80-column screen).
const WIDTHS: [usize; 10] = [3, 8, 11, 7, 5, 4, 7, 7, 9, 8];

/// A cell cut to `w` columns (with `…` when cut) and padded; numbers right-aligned.
fn cell(text: &str, w: usize, right: bool) -> String {
    let n = text.chars().count();
    let text = if n > w {
        let mut s: String = text.chars().take(w.saturating_sub(1)).collect();
        s.push('…');
        s
    } else {
        text.to_string()
    };
    if right {
        format!("{text:>w$}")
    } else {
        format!("{text:<w$}")
    }
}

fn table_line(cells: &[String]) -> String {
    cells
        .iter()
        .zip(WIDTHS)
        .enumerate()
        .map(|(i, (c, w))| cell(c, w, !matches!(i, 1..=3 | 6)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// ```text
/// ┌history · 3 runs · ↑↓ PgUp PgDn · Enter report · e export · Esc──────────────┐
/// │  # time UTC plant       bearing rad/s    N result  force N     k N/m  c N s/m│
/// │  1 15:03:31 sim-42      soft      650  350 strong   351.23   1.346e7   1234.5│
/// │> 2 15:04:10 e2e-b-1234  unknown   650  350 failure       —         —        —│
/// └─────────────────────────────────────────────────────────────────────────────┘
/// ```
/// The selected run is shown reversed; the table scrolls to keep it in sight.
pub fn history(f: &mut Frame, area: Rect, app: &App, v: &HistoryView, t: &Theme) {
    let r = screen_area(f, area);
    let rows = &app.results.rows;
    let title = format!(
        "history · {} run{} · {HISTORY_HINT}",
        rows.len(),
        if rows.len() == 1 { "" } else { "s" }
    );
    let header: Vec<String> = TABLE_HEADER.iter().map(|h| h.to_string()).collect();
    let mut lines = vec![Line::styled(table_line(&header), t.dim)];
    let height = r.height.saturating_sub(3) as usize;
    let offset = v.offset(height, rows.len());
    for (i, row) in rows.iter().enumerate().skip(offset).take(height) {
        let line = table_line(&table_cells(row));
        let style = if i == v.selected {
            t.key.add_modifier(Modifier::REVERSED)
        } else if row.record.result == ResultClass::Failure {
            t.warn
        } else {
            t.text
        };
        lines.push(Line::styled(line, style));
    }
    if rows.is_empty() {
        lines.push(Line::styled("no run has ended in this session yet", t.dim));
    }
    f.render_widget(Paragraph::new(lines).block(panel(&title, false, t)), r);
}

/// ```text
/// ┌export the session report─────────────────────────────────────────┐
/// │directory for report.md and results.csv:                          │
/// │> recordings/report-1797347011-4242_                              │
/// │'…' is a file, not a directory   (an error, in full, wrapped)     │
/// │Enter writes · Esc cancels · Ctrl-U clears · Ctrl-C STOP          │
/// └──────────────────────────────────────────────────────────────────┘
/// ```
pub fn export_prompt(f: &mut Frame, area: Rect, p: &ExportPrompt, t: &Theme) {
    let w = area.width.min(76);
    let inner = w.saturating_sub(2).max(1) as usize;
    // Long texts (a path, an error) are wrapped here, so that the popup is as tall as they
    // need and nothing is cut.
    let mut lines = vec![Line::raw("directory for report.md and results.csv:")];
    let mut add = |text: &str, style| {
        for l in wrap(text, inner) {
            lines.push(Line::styled(l, style));
        }
    };
    add(
        &format!("> {}{}", p.text, if p.busy { "" } else { "_" }),
        t.title,
    );
    if p.busy {
        add("writing…", t.dim);
    }
    if let Some(e) = &p.error {
        add(e, t.warn);
    }
    add(PROMPT_HINT, t.key);
    let r = popup(f, area, w, lines.len() as u16 + 2);
    f.render_widget(
        Paragraph::new(lines).block(panel("export the session report", false, t)),
        r,
    );
}

/// `text` in lines of at most `width` characters, broken at spaces where it can be and inside
/// a word longer than a line.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let width = width.max(1);
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split(' ') {
        let mut word: Vec<char> = word.chars().collect();
        let len = line.chars().count();
        if len > 0 && len + 1 + word.len() > width {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        while line.chars().count() + word.len() > width {
            let room = width - line.chars().count();
            line.extend(word.drain(..room));
            lines.push(std::mem::take(&mut line));
        }
        line.extend(word);
    }
    lines.push(line);
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{Msg, Overlay, update};
    use crate::console::fixtures::{code, key_msg, live};
    use crate::console::results::tests::{failed_row, strong_row};
    use crate::console::view::view;
    use crossterm::event::KeyCode;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    fn screen(app: &App, w: u16, h: u16) -> String {
        let mut term = Terminal::new(TestBackend::new(w, h)).unwrap();
        term.draw(|f| view(f, app, &Theme::color())).unwrap();
        let buf = term.backend().buffer().clone();
        (0..buf.area.height)
            .map(|y| {
                (0..buf.area.width)
                    .map(|x| buf[(x, y)].symbol())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn the_80x24_report_shows_force_stiffness_damping_and_their_intervals() {
        let mut app = live();
        update(&mut app, Msg::RunEnded(Box::new(strong_row(1, "sim-1"))));
        let s = screen(&app, 80, 24);
        for want in [
            "report · run 1 of 1 · STRONG · sim-1",
            "force amplitude   351.23 N ±0.050 % [351.06 … 351.41]",
            "force phase       -12.50° ±0.030°",
            "stiffness k       1.346e7 N/m ±0.400 % [1.340e7 … 1.351e7]",
            "damping c         1234.5 N s/m ±4.200 % [1182.7 … 1286.3]",
            "rel. displacement 2.500e-5 m -20.00°",
            "residual accel    2.100e-3 m/s² · 0.01",
            "attempts          1 · iterations 3",
            REPORT_HINT,
        ] {
            assert!(s.contains(want), "{want:?} not on\n{s}");
        }
        assert!(!s.contains("NaN") && !s.contains("inf"), "{s}");
    }

    #[test]
    fn a_failed_run_s_report_says_why_and_claims_nothing() {
        let mut app = live();
        let mut row = failed_row(1, "sim-1");
        row.record.reason = Some(format!("aborted by an alarm: {}", "coil Bb ".repeat(20)));
        update(&mut app, Msg::RunEnded(Box::new(row)));
        assert_eq!(
            app.overlay,
            Overlay::None,
            "an aborted run's report waits for r"
        );
        update(&mut app, key_msg('r'));
        let s = screen(&app, 80, 24);
        assert!(s.contains("FAILURE: aborted by an alarm"), "{s}");
        // The reason wraps: its end is on screen too.
        assert!(s.contains("coil Bb coil Bb"), "{s}");
        for l in ["force amplitude", "stiffness k", "damping c"] {
            let line = s.lines().find(|x| x.contains(l)).unwrap();
            assert!(line.contains("not identified"), "{line}");
        }
        assert!(s.contains(REPORT_HINT), "the hint is cut:\n{s}");
    }

    #[test]
    fn the_history_fits_80_columns_and_scrolls_to_the_selection() {
        let mut app = live();
        for n in 1..=30 {
            let row = if n % 2 == 0 {
                failed_row(n, "a-plant-with-a-long-name")
            } else {
                strong_row(n, "sim-1")
            };
            update(&mut app, Msg::RunEnded(Box::new(row)));
        }
        update(&mut app, code(KeyCode::Esc));
        update(&mut app, key_msg('h'));
        let s = screen(&app, 80, 24);
        assert!(s.contains("history · 30 runs"), "{s}");
        assert!(s.contains("c N s/m"), "the header is cut:\n{s}");
        let last = s.lines().find(|l| l.contains("│ 30 ")).unwrap();
        assert!(
            last.contains("a-plant-wi…") && last.contains("failure"),
            "{last}"
        );
        assert!(!s.contains("│  1 "), "run 1 is scrolled away:\n{s}");
        for _ in 0..3 {
            update(&mut app, code(KeyCode::PageUp));
        }
        let s = screen(&app, 80, 24);
        assert!(s.contains("│  1 "), "{s}");
        assert!(
            s.lines().any(|l| l.contains(
                "  1 15:03:31 sim-1       soft      650  350 strong   351.23   1.346e7   1234.5"
            )),
            "{s}"
        );
        assert!(matches!(app.overlay, Overlay::History(_)));
    }

    #[test]
    fn wrapping_breaks_at_spaces_and_inside_overlong_words() {
        assert_eq!(
            wrap("is a file, not a directory", 10),
            ["is a file,", "not a", "directory"]
        );
        assert_eq!(wrap("abcdefghij klm", 4), ["abcd", "efgh", "ij", "klm"]);
        assert_eq!(wrap("", 5), [""]);
        let long = format!("x {}", "d/".repeat(30));
        assert!(wrap(&long, 7).iter().all(|l| l.chars().count() <= 7));
        assert_eq!(
            wrap(&long, 7).concat().replace(' ', ""),
            long.replace(' ', "")
        );
    }

    #[test]
    fn the_export_prompt_shows_a_long_error_in_full() {
        let mut app = live();
        update(&mut app, key_msg('e'));
        update(&mut app, code(KeyCode::Enter));
        let long = format!("cannot create the directory '{}': denied", "d/".repeat(70));
        update(
            &mut app,
            Msg::Exported {
                dir: "d".into(),
                files: vec![],
                error: Some(long),
            },
        );
        let s = screen(&app, 80, 24);
        // The words stay whole; the overlong path is broken where it must be, and all of it
        // is there (70 times `d/`, in lines of the popup's width).
        assert!(s.contains("│cannot create the directory "), "{s}");
        assert!(s.contains("│'d/d/d/") && s.contains("/d/':"), "{s}");
        assert!(s.contains("│denied "), "{s}");
        assert!(s.contains(PROMPT_HINT), "{s}");
    }
}
