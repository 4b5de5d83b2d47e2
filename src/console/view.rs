//! Render functions: `view(frame, &App, &Theme)` reads only its arguments (STYLE 21).
//!
//! Each panel is its own function with a sketch of its layout. Only the 16 named ANSI colours
//! are used, never as a background, and state is never shown by colour alone (guide §5.3);
//! [`Theme::mono`] (NO_COLOR) uses no colour at all, only bold, reversed and underline.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Clear, Dataset, GraphType, Paragraph, Wrap};

use super::alarms::{Level, coil_name, current_level, gap_level, shakers_on};
use super::app::{App, CONFIRM_HINT, Conn, Overlay, Pending, mode_name};
use super::form::{self, Field};
use super::keymap::{self, Command};
use super::picker;
use super::ring::minmax;
use alc_engine::sequence::Stage;

/// Smallest screen the panels fit in.
pub const MIN_WIDTH: u16 = 70;
pub const MIN_HEIGHT: u16 = 20;

/// Styles for every role on screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theme {
    pub text: Style,
    pub dim: Style,
    pub title: Style,
    pub ok: Style,
    pub warn: Style,
    pub alarm: Style,
    pub key: Style,
    pub accent: Style,
}

impl Theme {
    /// Named ANSI colours.
    pub fn color() -> Self {
        Theme {
            text: Style::new(),
            dim: Style::new().fg(Color::DarkGray),
            title: Style::new().add_modifier(Modifier::BOLD),
            ok: Style::new().fg(Color::Green),
            warn: Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD),
            alarm: Style::new()
                .fg(Color::Red)
                .add_modifier(Modifier::BOLD | Modifier::REVERSED),
            key: Style::new().fg(Color::Cyan).add_modifier(Modifier::BOLD),
            accent: Style::new().fg(Color::Cyan),
        }
    }

    /// NO_COLOR: modifiers only (crossterm would turn colours into `ESC[;m`, a full reset).
    pub fn mono() -> Self {
        Theme {
            text: Style::new(),
            dim: Style::new(),
            title: Style::new().add_modifier(Modifier::BOLD),
            ok: Style::new(),
            warn: Style::new().add_modifier(Modifier::BOLD),
            alarm: Style::new().add_modifier(Modifier::BOLD | Modifier::REVERSED),
            key: Style::new().add_modifier(Modifier::BOLD),
            accent: Style::new().add_modifier(Modifier::UNDERLINED),
        }
    }

    fn level(&self, l: Level) -> Style {
        match l {
            Level::Ok => self.text,
            Level::Warn => self.warn,
            Level::Abort => self.alarm,
        }
    }
}

/// A bordered panel. A stale one (its data frozen: the plant is lost, or the run it shows
/// belongs to a plant instance or run that is gone) is grey and its title begins with "stale"
/// (first, so that a narrow screen that cuts the title still shows it).
pub(super) fn panel<'a>(title: &str, stale: bool, t: &Theme) -> Block<'a> {
    if stale {
        Block::bordered()
            .title(Span::styled(format!("stale · {title}"), t.dim))
            .border_style(t.dim)
            .style(t.dim)
    } else {
        Block::bordered()
            .title(Span::styled(title.to_string(), t.title))
            .border_style(t.dim)
    }
}

/// The first of `candidates` (longest first) that fits a panel `width` wide as its title with
/// a border cell to spare, counting the "stale · " a stale panel puts before it; else the last.
fn fit(width: u16, stale: bool, candidates: &[String]) -> String {
    let room = (width as usize).saturating_sub(3 + if stale { 8 } else { 0 });
    candidates
        .iter()
        .find(|c| c.chars().count() <= room)
        .or(candidates.last())
        .cloned()
        .unwrap_or_default()
}

/// Whether the run has identified a force: the adaptive stage has measured (before it, a
/// stage measures the residual only, and the force it implies is no identification).
fn force_identified(app: &App) -> bool {
    app.engine
        .convergence
        .iter()
        .any(|(label, _)| label.starts_with("adapt"))
}

/// Whether the plant's readings on screen are frozen: the plant is lost.
fn readings_stale(app: &App) -> bool {
    matches!(app.conn, Conn::Lost(_)) && app.last.is_some()
}

/// Whether the run's results on screen are frozen: the plant is lost, or they belong to a
/// plant instance or run that is gone (until the next start).
fn results_stale(app: &App) -> bool {
    readings_stale(app) || app.stale.is_some()
}

fn fmt(x: f64, prec: usize) -> String {
    if x.is_finite() {
        format!("{x:.prec$}")
    } else {
        "—".into()
    }
}

/// The whole screen.
///
/// ```text
/// ┌ header: plant, connection, sample/time, rtf, lease, stage, mode ───────────┐
/// │ status: latched abort / alarms / stale notice                              │
/// ├ gaps ──────┬ coils ─────┬ acceleration trace + sync amplitude ─────────────┤
/// ├ force ─────┴─────┬ convergence (log) ─────┬ influence T̂ ───────────────────┤
/// ├ events ──────────────────────────────────────────────────────────────────-─┤
/// └ footer: keys ──────────────────────────────────────────────────────────────┘
/// ```
pub fn view(f: &mut Frame, app: &App, t: &Theme) {
    let area = f.area();
    if area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
        too_small(f, area, t);
        return;
    }
    let big = area.height >= 32;
    let mut top_h: u16 = if big { 12 } else { 8 };
    let mut mid_h: u16 = if big { 10 } else { 7 };
    let mut status_text = status_lines(app, area.width, t);
    // A long status takes its rows from the panels (down to 4 rows each), never from itself;
    // the events keep 3 rows (one message).
    let fixed = 1 + 1 + 1 + 3;
    let mut over = (fixed + status_text.len() as u16 + top_h + mid_h).saturating_sub(area.height);
    for h in [&mut top_h, &mut mid_h] {
        let take = over.min(h.saturating_sub(4));
        *h -= take;
        over -= take;
    }
    status_text.truncate(status_text.len().saturating_sub(over as usize).max(1));
    let [header, status, point, top, mid, events, footer] = area.layout(&Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(status_text.len() as u16),
        Constraint::Length(1),
        Constraint::Length(top_h),
        Constraint::Length(mid_h),
        Constraint::Min(3),
        Constraint::Length(1),
    ]));
    header_line(f, header, app, t);
    f.render_widget(Line::styled(header_point(app), t.accent), point);
    f.render_widget(Paragraph::new(status_text), status);
    let [gaps, coils, accel] = top.layout(&Layout::horizontal([
        Constraint::Length(22),
        Constraint::Length(22),
        Constraint::Fill(1),
    ]));
    gaps_panel(f, gaps, app, t);
    coils_panel(f, coils, app, t);
    accel_panel(f, accel, app, t);
    let [force, conv, infl] = mid.layout(&Layout::horizontal([
        Constraint::Length(31),
        Constraint::Fill(1),
        Constraint::Length(24),
    ]));
    force_panel(f, force, app, t);
    convergence_panel(f, conv, app, t);
    influence_panel(f, infl, app, t);
    events_panel(f, events, app, t);
    footer_line(f, footer, app, t);
    match &app.overlay {
        Overlay::None => {}
        Overlay::Help => help(f, area, t),
        Overlay::Confirm(p) => confirm(f, area, app, p, t),
        Overlay::Form(_) => form(f, area, app, t),
        Overlay::Picker { .. } => picker(f, area, app, t),
        Overlay::Report(i) => super::report_view::report(f, area, app, *i, t),
        Overlay::History(v) => super::report_view::history(f, area, app, v, t),
        Overlay::Export(p) => super::report_view::export_prompt(f, area, p, t),
    }
}

/// ```text
///   terminal too small: 60x20
///   the console needs at least 70x20
///   x all-stop and q quit still work
/// ```
fn too_small(f: &mut Frame, area: Rect, t: &Theme) {
    let lines = vec![
        Line::styled(
            format!("terminal too small: {}x{}", area.width, area.height),
            t.warn,
        ),
        Line::raw(format!(
            "the console needs at least {MIN_WIDTH}x{MIN_HEIGHT}"
        )),
        Line::styled("x all-stop and q quit still work", t.key),
    ];
    f.render_widget(Paragraph::new(lines).wrap(Wrap { trim: true }), area);
}

/// ```text
///  ALC sim-42 (sim) ● LIVE │ #123400 12.34 s │ rtf 1.00 │ LEASE
/// ```
fn header_line(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut s = vec![Span::styled(" ALC ", t.title)];
    let name = app.plant_name.clone().unwrap_or_else(|| "no plant".into());
    let kind = app
        .info
        .as_ref()
        .map(|i| format!(" ({})", i.kind))
        .unwrap_or_default();
    s.push(Span::styled(format!("{name}{kind} "), t.accent));
    s.push(match &app.conn {
        Conn::Live => Span::styled("● LIVE", t.ok),
        Conn::Connecting(_) => Span::styled("◌ CONNECTING", t.warn),
        Conn::Lost(_) => Span::styled("▲ PLANT LOST", t.alarm),
        Conn::None => Span::styled("○ NONE", t.dim),
    });
    if let Some(b) = &app.last {
        s.push(Span::raw(format!(
            " │ #{} {:.2} s",
            b.first_sample,
            b.first_sample as f64 / b.sample_rate_hz
        )));
    }
    s.push(Span::raw(format!(
        " │ rtf {} │ ",
        app.rtf.map_or("—".to_string(), |r| format!("{r:.2}"))
    )));
    s.push(if app.lease {
        Span::styled("LEASE", t.ok)
    } else if app.observe {
        Span::styled("OBSERVE", t.warn)
    } else {
        Span::styled("observer · T take over", t.warn)
    });
    f.render_widget(Line::from(s), area);
}

/// ```text
///  soft bearing │ 650 rad/s 103.4 Hz 350 N static 175 N │ miss 0 late 0 drop 0
/// ```
/// The second header line: what the rig serves, the test point (rad/s and Hz), the blocks
/// this console missed (`miss`, the transport's count), the blocks the plant published late
/// (`late`, the plant's own count since it started) and the summaries this console dropped
/// (`drop`, a busy screen).
fn header_point(app: &App) -> String {
    let profile = match (app.sim_bearing, &app.about) {
        (Some(b), _) => format!("{} bearing", b.name()),
        (None, Some(a)) if !a.profile.is_empty() => a.profile.clone(),
        _ => "profile not stated".into(),
    };
    let p = &app.point;
    format!(
        " {profile} │ {:.0} rad/s {:.1} Hz {:.0} N static {:.0} N │ miss {} late {} drop {}",
        p.freq_rad_s,
        p.freq_rad_s / std::f64::consts::TAU,
        p.excitation_n,
        p.static_n,
        app.missed,
        app.plant_late,
        app.dropped
    )
}

/// How long the latest warning of the event log stands in the status line, in milliseconds.
pub const RECENT_MS: u64 = 8000;
/// Most lines the status takes (a long message continues below the first line).
const STATUS_MAX_LINES: usize = 6;

/// What the status line says after the stage, and in which style: a latched abort, the
/// latest warning or refusal of the log (for [`RECENT_MS`]), a lost plant, stale data, the
/// worst alarm, the result, or that the shakers are on or off.
fn status_message(app: &App, t: &Theme) -> (String, Style) {
    let recent = app
        .log
        .back()
        .filter(|e| e.level >= Level::Warn && app.now_ms.saturating_sub(e.at_ms) < RECENT_MS);
    if let Some(l) = &app.latched {
        (format!("■ {l} — LATCHED · a re-arm"), t.alarm)
    } else if let Some(e) = recent {
        (format!("▲ {}", e.text), t.level(e.level))
    } else if let Conn::Lost(why) = &app.conn {
        (format!("▲ plant lost: {why}"), t.alarm)
    } else if let Some(s) = &app.stale {
        (format!("▲ {s}"), t.warn)
    } else if let Some(a) = app.alarms.iter().max_by_key(|a| a.level) {
        let more = if app.alarms.len() > 1 {
            format!(" (+{})", app.alarms.len() - 1)
        } else {
            String::new()
        };
        (format!("▲ {}{more}", a.text), t.level(a.level))
    } else if let Some((class, reason)) = &app.engine.result {
        (
            format!(
                "■ result {class}{}",
                reason
                    .as_ref()
                    .map(|r| format!(": {r}"))
                    .unwrap_or_default()
            ),
            t.text,
        )
    } else if app.last.as_ref().is_some_and(|b| shakers_on(&b.settings)) {
        ("● SHAKERS ON".into(), t.warn)
    } else {
        ("■ SAFE: shakers off".into(), t.ok)
    }
}

/// ```text
///  IDENTIFY 1/2 [HOLD n] manual │ ▲ start: a run is going on           (or ■ SAFE …)
///  … a message too long for one line goes on, in full, on the lines below
/// ```
/// The status: the stage, then [`status_message`], word-wrapped in full onto as many lines
/// as it needs (at most [`STATUS_MAX_LINES`]).
fn status_lines(app: &App, width: u16, t: &Theme) -> Vec<Line<'static>> {
    let mut spans = vec![Span::styled(
        format!(" {}", app.engine.stage.label().to_uppercase()),
        t.title,
    )];
    if let (true, Some(n0), Some(b)) = (app.engine.running(), app.stage_since, &app.last) {
        // The window being measured (of at most so many) and the plant time in the stage.
        let (done, max) = app.engine.windows;
        if max > 0 {
            spans.push(Span::raw(format!(" window {}/{max}", done + 1)));
        }
        spans.push(Span::raw(format!(
            " +{:.1} s",
            b.first_sample.saturating_sub(n0) as f64 / b.sample_rate_hz
        )));
    }
    if app.engine.holding {
        spans.push(Span::styled(" [HOLD n]", t.key));
    }
    spans.push(Span::raw(format!(" {} │ ", mode_name(app.mode))));
    let prefix: usize = spans.iter().map(Span::width).sum();
    let (text, style) = status_message(app, t);
    let width = width as usize;
    let mut parts = wrap_widths(&text, width.saturating_sub(prefix), width.saturating_sub(1));
    parts.truncate(STATUS_MAX_LINES);
    let mut lines = Vec::new();
    for (i, part) in parts.into_iter().enumerate() {
        if i == 0 {
            spans.push(Span::styled(part, style));
            lines.push(Line::from(std::mem::take(&mut spans)));
        } else {
            lines.push(Line::from(vec![Span::raw(" "), Span::styled(part, style)]));
        }
    }
    lines
}

/// ```text
/// ┌gaps mm td 0.15 nom 0.50┐
/// │A 0.498 ▕███████▏       │   bar: touchdown → nominal
/// │B …                     │
/// └────────────────────────┘
/// ```
fn gaps_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut lines = Vec::new();
    if let (Some(b), Some(info)) = (&app.last, &app.info) {
        let l = &info.limits;
        lines.push(Line::styled(
            format!(
                "td {:.2} nom {:.2} mm",
                l.touchdown_gap_m * 1e3,
                l.nominal_gap_m * 1e3
            ),
            t.dim,
        ));
        for k in 0..4 {
            let g = b.gap_m[k];
            let frac =
                ((g - l.touchdown_gap_m) / (l.nominal_gap_m - l.touchdown_gap_m)).clamp(0.0, 1.0);
            let w = 8usize;
            let n = (frac * w as f64).round() as usize;
            let lvl = gap_level(b.gap_min_m[k], l, &app.thresholds);
            lines.push(Line::from(vec![
                Span::raw(format!("{} {} ", (b'A' + k as u8) as char, fmt(g * 1e3, 3))),
                Span::styled(
                    format!("{}{}", "█".repeat(n), "░".repeat(w - n)),
                    t.level(lvl),
                ),
            ]));
        }
        let lev = if b.flags.has(alc_plant::StatusFlags::TOUCHDOWN) {
            "landed"
        } else if b.flags.has(alc_plant::StatusFlags::LEVITATING) {
            "levitating"
        } else {
            "off"
        };
        lines.push(Line::styled(lev.to_string(), t.accent));
    }
    f.render_widget(
        Paragraph::new(lines).block(panel("gaps mm", readings_stale(app), t)),
        area,
    );
}

/// ```text
/// ┌coils A (limit 8.0)─┐
/// │A  4.01   2.99      │  top, bottom of each pair
/// └────────────────────┘
/// ```
fn coils_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut lines = Vec::new();
    let title;
    if let (Some(b), Some(info)) = (&app.last, &app.info) {
        title = fit(
            area.width,
            readings_stale(app),
            &[
                format!("coils A ≤{:.1}", info.limits.coil_current_a),
                "coils A".into(),
            ],
        );
        lines.push(Line::styled("    top    bottom", t.dim));
        for p in 0..4 {
            let mut spans = vec![Span::raw(format!("{} ", (b'A' + p as u8) as char))];
            for c in [2 * p, 2 * p + 1] {
                let lvl = current_level(b.coil_peak_a[c], &info.limits, &app.thresholds);
                let mark = if lvl == Level::Ok { " " } else { "!" };
                spans.push(Span::styled(
                    format!("{:>6}{mark}", fmt(b.coil_a[c], 2)),
                    t.level(lvl),
                ));
            }
            lines.push(Line::from(spans));
        }
        let (i, pk) = b
            .coil_peak_a
            .iter()
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if *v > a.1 { (i, *v) } else { a });
        lines.push(Line::styled(
            format!("peak {} {}", coil_name(i), fmt(pk, 2)),
            t.dim,
        ));
    } else {
        title = "coils A".into();
    }
    f.render_widget(
        Paragraph::new(lines).block(panel(&title, readings_stale(app), t)),
        area,
    );
}

/// ```text
/// ┌acceleration m/s² · sync 1.23 @ 650 rad/s ──────┐
/// │ ⡀⢀⠄⠂ braille min/max trace of the last 0.2 s    │
/// └─────────────────────────────────────────────────┘
/// ```
fn accel_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let freq = app
        .last
        .as_ref()
        .map(|b| b.settings.freq_rad_s)
        .filter(|w| *w > 0.0)
        .unwrap_or(app.point.freq_rad_s);
    let sync = app
        .sync_accel_m_s2
        .map_or("—".into(), |a| format!("{a:.3}"));
    let title = fit(
        area.width,
        readings_stale(app),
        &[
            format!("accel m/s² · sync {sync} @{freq:.0} rad/s"),
            format!("accel m/s² sync {sync} @{freq:.0}"),
            format!("accel m/s² sync {sync}"),
            "accel m/s²".into(),
        ],
    );
    let samples: Vec<f64> = app.trace.iter().collect();
    let buckets = (area.width.saturating_sub(8) as usize * 2).max(1);
    let pts = minmax(&samples, buckets);
    let peak = pts
        .iter()
        .fold(0.0f64, |m, (_, y)| m.max(y.abs()))
        .max(1e-3);
    let span = pts.last().map_or(1.0, |p| p.0.max(1.0));
    let ds = Dataset::default()
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(t.accent)
        .data(&pts);
    let chart = Chart::new(vec![ds])
        .block(panel(&title, readings_stale(app), t))
        .x_axis(Axis::default().bounds([0.0, span]))
        .y_axis(
            Axis::default()
                .bounds([-peak, peak])
                .labels([format!("{:.1}", -peak), format!("{:.1}", peak)])
                .style(t.dim),
        );
    f.render_widget(chart, area);
}

/// ```text
/// ┌force · report──────────────┐
/// │identified  350.12 N -12.3° │
/// │true        350.10 N -12.3° │
/// │error      +0.006 % +0.00°  │
/// │residual 0.001 m/s² 0.0 %   │
/// └────────────────────────────┘
/// ```
fn force_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut lines = Vec::new();
    let title = if app.engine.stage == Stage::Report {
        "force · report"
    } else {
        "force · last stage"
    };
    let measured = app.engine.force.as_ref().filter(|_| !force_identified(app));
    if let Some(v) = measured {
        // Before the adaptive stage: the residual is measured, no force is identified.
        let p = &app.point;
        lines.push(Line::raw(format!(
            "test point {:.0} rad/s {:.0} N",
            p.freq_rad_s, p.excitation_n
        )));
        lines.push(Line::raw(if v.residual_m_s2.is_finite() {
            format!("|x| {:.3e} m/s²", v.residual_m_s2)
        } else {
            "|x| — m/s²".into()
        }));
        lines.push(Line::styled("force: from the adapt stage", t.dim));
    } else if let Some(v) = &app.engine.force {
        lines.push(Line::from(vec![
            Span::raw("identified "),
            Span::styled(
                format!(
                    "{:>7} N {:>+7.2}°",
                    fmt(v.identified_n, 2),
                    v.identified_deg
                ),
                t.title,
            ),
        ]));
        match v.truth {
            Some((a, p)) => lines.push(Line::raw(format!(
                "true       {:>7} N {:>+7.2}°",
                fmt(a, 2),
                p
            ))),
            None => lines.push(Line::styled("true       (no truth)", t.dim)),
        }
        if let Some((e, p)) = v.error {
            let lvl = if e.abs() < 1.0 {
                Level::Ok
            } else {
                Level::Warn
            };
            lines.push(Line::styled(
                format!("error      {e:>+7.3} % {p:>+7.2}°"),
                t.level(lvl),
            ));
        }
        let u = &v.uncertainty;
        if let Some(a) = u.amplitude_pct {
            // The 95 % intervals (`alc_engine::uncertainty`), beside the values they qualify.
            let show = |x: Option<f64>| x.map_or("—".to_string(), |x| format!("{x:.2}"));
            lines.push(Line::styled(
                format!("±95%       {a:>7.3} % {:>7}°", show(u.phase_deg)),
                t.dim,
            ));
            lines.push(Line::styled(
                format!(
                    "±95% k {} % c {} %",
                    show(u.stiffness_pct),
                    show(u.damping_pct)
                ),
                t.dim,
            ));
        }
        lines.push(Line::styled(
            format!(
                "residual {} m/s² {} %",
                fmt(v.residual_m_s2, 4),
                fmt(v.residual_fraction * 100.0, 2)
            ),
            t.dim,
        ));
    } else {
        let p = &app.point;
        lines.push(Line::raw(format!("test point {:.0} rad/s", p.freq_rad_s)));
        lines.push(Line::raw(format!("excitation {:.0} N", p.excitation_n)));
        lines.push(Line::raw(format!("static     {:.0} N", p.static_n)));
        lines.push(Line::styled("no measurement yet", t.dim));
    }
    f.render_widget(
        Paragraph::new(lines).block(panel(title, results_stale(app), t)),
        area,
    );
}

/// ```text
/// ┌convergence |x| m/s² (log)─┐
/// │1e1 ⠁                      │
/// │      ⠂ ⠄                  │
/// │1e-3        ⡀              │
/// └───────────────────────────┘
/// ```
fn convergence_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let pts: Vec<(f64, f64)> = app
        .engine
        .convergence
        .iter()
        .enumerate()
        .filter(|(_, (_, x))| *x > 0.0 && x.is_finite())
        .map(|(i, (_, x))| (i as f64, x.log10()))
        .collect();
    let lo = pts
        .iter()
        .fold(f64::INFINITY, |m, p| m.min(p.1))
        .floor()
        .min(-1.0);
    let hi = pts
        .iter()
        .fold(f64::NEG_INFINITY, |m, p| m.max(p.1))
        .ceil()
        .max(lo + 1.0);
    let n = pts.len().max(2) as f64;
    let title = fit(
        area.width,
        results_stale(app),
        &match app.engine.convergence.last() {
            Some((label, x)) => vec![
                format!("|x| m/s² {label} {x:.1e}"),
                format!("|x| {label} {x:.1e}"),
                format!("|x| {x:.1e}"),
            ],
            None => vec!["convergence |x| m/s² (log)".into(), "|x| m/s² log".into()],
        },
    );
    let ds = Dataset::default()
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(t.accent)
        .data(&pts);
    let chart = Chart::new(vec![ds])
        .block(panel(&title, results_stale(app), t))
        .x_axis(Axis::default().bounds([0.0, n - 1.0]))
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels([format!("1e{lo:.0}"), format!("1e{hi:.0}")])
                .style(t.dim),
        );
    f.render_widget(chart, area);
}

/// ```text
/// ┌influence T̂──────────┐
/// │ -0.0478  0.0001     │  2x2 real representation
/// │ -0.0001 -0.0478     │
/// │|g| 0.0478 ∠ -179.9° │
/// │cond 1.00            │
/// └─────────────────────┘
/// ```
fn influence_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut lines = Vec::new();
    match &app.influence {
        Some(v) => {
            for row in v.rows.iter().take(4) {
                lines.push(Line::raw(
                    row.iter()
                        .map(|x| format!("{x:>+9.5}"))
                        .collect::<Vec<_>>()
                        .join(" "),
                ));
            }
            lines.push(Line::raw(format!(
                "|g| {:.4} ∠{:+.1}°",
                v.gain_abs, v.gain_deg
            )));
            let lvl = if v.condition > 100.0 {
                Level::Warn
            } else {
                Level::Ok
            };
            lines.push(Line::styled(
                format!("cond {:.2}", v.condition),
                t.level(lvl),
            ));
        }
        None => lines.push(Line::styled("not identified", t.dim)),
    }
    f.render_widget(
        Paragraph::new(lines).block(panel("influence T̂", results_stale(app), t)),
        area,
    );
}

/// ```text
/// ┌events · PgUp older────────────────────────┐
/// │ 00:12.3 connected to 'sim-42' (sim, …)    │  newest at the bottom, each message in
/// │         full, wrapped under its text      │  full; PgUp/PgDn scroll back and forth
/// └───────────────────────────────────────────┘
/// ```
fn events_panel(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let rows = area.height.saturating_sub(2) as usize;
    let inner = area.width.saturating_sub(2) as usize;
    const STAMP: usize = 9;
    let shown = app.log.len().saturating_sub(app.log_scroll);
    // From the newest entry shown upwards, until the panel is full.
    let mut lines: Vec<Line> = Vec::new();
    let mut older = false;
    for (i, e) in app.log.iter().take(shown).enumerate().rev() {
        if lines.len() >= rows {
            older = true;
            break;
        }
        let s = e.at_ms / 1000;
        let stamp = format!("{:02}:{:02}.{} ", s / 60, s % 60, (e.at_ms % 1000) / 100);
        let mut entry: Vec<Line> = wrap(&e.text, inner.saturating_sub(STAMP).max(8))
            .into_iter()
            .enumerate()
            .map(|(k, part)| {
                let lead = if k == 0 {
                    Span::styled(format!(" {stamp}"), t.dim)
                } else {
                    Span::raw(" ".repeat(STAMP))
                };
                Line::from(vec![lead, Span::styled(part, t.level(e.level))])
            })
            .collect();
        // An entry taller than what is left shows its beginning; PgUp shows it whole.
        let room = rows - lines.len();
        if entry.len() > room {
            entry.truncate(room);
            older = older || i > 0;
        }
        entry.reverse();
        lines.extend(entry);
    }
    lines.reverse();
    let mut title = String::from("events");
    if older || shown < app.log.len() {
        title.push_str(" · PgUp/PgDn scroll");
    }
    if app.log_scroll > 0 {
        title.push_str(&format!(" · {} newer", app.log_scroll));
    }
    if app.dropped > 0 {
        title.push_str(&format!(" · {} summaries dropped", app.dropped));
    }
    f.render_widget(Paragraph::new(lines).block(panel(&title, false, t)), area);
}

/// ```text
///  x STOP  l levitate  t point  s start  n next  m auto  i re-id  p plant  ? help  q quit
/// ```
/// The keys that apply now, from the keymap.
fn footer_line(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let mut spans = Vec::new();
    for k in keymap::footer(&app.key_state()) {
        let style = if k.command == Command::AllStop {
            t.alarm
        } else {
            t.key
        };
        spans.push(Span::styled(format!(" {}", k.key), style));
        spans.push(Span::raw(format!(" {} ", k.label)));
    }
    f.render_widget(Line::from(spans), area);
}

pub(super) fn popup(f: &mut Frame, area: Rect, w: u16, h: u16) -> Rect {
    let r = area.centered(
        Constraint::Length(w.min(area.width)),
        Constraint::Length(h.min(area.height)),
    );
    f.render_widget(Clear, r);
    r
}

/// ```text
/// ┌help───────────────────────────────────────────────────────────────┐
/// │     x, Ctrl-C  ALL-STOP: shakers to zero, run ended (never asks)  │
/// │             l  levitate / land                                    │
/// │…                                                                  │
/// │ Esc, q, Enter  close this help                                    │
/// └───────────────────────────────────────────────────────────────────┘
/// ```
/// Every binding of the keymap, keys right-aligned in one column.
fn help(f: &mut Frame, area: Rect, t: &Theme) {
    let rows = keymap::help_rows();
    let key_w = rows
        .iter()
        .map(|(k, _)| k.chars().count())
        .max()
        .unwrap_or(0);
    let lines: Vec<Line> = rows
        .into_iter()
        .map(|(k, d)| {
            Line::from(vec![
                Span::styled(format!(" {k:>key_w$}  "), t.key),
                Span::raw(d),
            ])
        })
        .collect();
    // Borders and a margin on the right.
    let w = lines.iter().map(Line::width).max().unwrap_or(0) as u16 + 3;
    let r = popup(f, area, w.max(66), lines.len() as u16 + 2);
    f.render_widget(Paragraph::new(lines).block(panel("help", false, t)), r);
}

/// ```text
/// ┌confirm──────────────────────────────┐
/// │Start the run at 650 rad/s, 350 N?   │
/// │y starts, any other key cancels      │
/// └─────────────────────────────────────┘
/// ```
fn confirm(f: &mut Frame, area: Rect, app: &App, p: &Pending, t: &Theme) {
    let q = match p {
        Pending::Start => format!(
            "Start the run at {:.0} rad/s, {:.0} N, static {:.0} N ({})?",
            app.point.freq_rad_s,
            app.point.excitation_n,
            app.point.static_n,
            mode_name(app.mode)
        ),
        Pending::Switch(name) => {
            format!("Switch to '{name}'? The current plant is all-stopped first.")
        }
        Pending::Quit => "A run was going on: it is all-stopped. Quit the console?".to_string(),
        Pending::TakeLease => format!(
            "Take the lease of '{}' over? Only the lease of a console that is gone can be taken: \
             a live console's (even a silent one's) is refused. The plant's watchdog has ramped \
             its shakers down.",
            app.plant_name.as_deref().unwrap_or("?")
        ),
    };
    let w = 66.min(area.width);
    let inner = w.saturating_sub(2) as usize;
    let mut lines: Vec<Line> = wrap(&q, inner)
        .into_iter()
        .map(|l| Line::styled(l, t.title))
        .collect();
    if let (Pending::Switch(_), Some(warn)) = (p, &app.switch_warning) {
        lines.extend(
            wrap(&format!("▲ {warn}"), inner)
                .into_iter()
                .map(|l| Line::styled(l, t.warn)),
        );
    }
    lines.push(Line::styled(CONFIRM_HINT, t.key));
    let r = popup(f, area, w, lines.len() as u16 + 2);
    f.render_widget(Paragraph::new(lines).block(panel("confirm", false, t)), r);
}

/// `text` word-wrapped into lines of at most `width` characters; a word longer than a line
/// is cut across lines. Nothing is dropped: the lines joined by spaces give the text again
/// (up to runs of spaces).
pub fn wrap(text: &str, width: usize) -> Vec<String> {
    wrap_widths(text, width, width)
}

/// [`wrap`] with a first line of `first` characters and the others of `rest`.
pub fn wrap_widths(text: &str, first: usize, rest: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    let mut len = 0usize;
    for word in text.split_whitespace() {
        let mut chars: Vec<char> = word.chars().collect();
        let mut width = if lines.is_empty() { first } else { rest }.max(1);
        // A word longer than a line is cut across lines.
        while chars.len() > width {
            if len > 0 {
                lines.push(std::mem::take(&mut line));
                len = 0;
            }
            let tail = chars.split_off(width);
            lines.push(chars.into_iter().collect());
            chars = tail;
            width = rest.max(1);
        }
        if len > 0 && len + 1 + chars.len() > width {
            lines.push(std::mem::take(&mut line));
            len = 0;
        }
        if len > 0 {
            line.push(' ');
            len += 1;
        }
        len += chars.len();
        line.extend(chars);
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

/// ```text
/// ┌test point─────────────────────┐
/// │> frequency rad/s  650         │
/// │  force N          350         │
/// │  static load N    175         │
/// │  bearing (sim)    soft        │
/// │Tab next · Enter apply · Esc   │
/// └───────────────────────────────┘
/// ```
fn form(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let Overlay::Form(form) = &app.overlay else {
        return;
    };
    let mut rows = vec![
        (Field::Freq, "frequency rad/s", form.freq.clone()),
        (Field::Force, "force N", form.force.clone()),
        (Field::Static, "static load N", form.static_n.clone()),
    ];
    if let Some(b) = form.bearing {
        rows.push((Field::Bearing, "bearing (sim)", format!("◀ {} ▶", b.name())));
    }
    let mut lines: Vec<Line> = rows
        .into_iter()
        .map(|(fld, label, val)| {
            let focus = fld == form.focus;
            Line::from(vec![
                Span::styled(if focus { "> " } else { "  " }, t.key),
                Span::raw(format!("{label:<16}")),
                Span::styled(
                    val,
                    if focus {
                        t.accent.add_modifier(Modifier::REVERSED)
                    } else {
                        t.text
                    },
                ),
            ])
        })
        .collect();
    let w = 60.min(area.width);
    if let Some(e) = &form.error {
        // Wrapped here, so that the popup grows with it and the hint stays inside.
        for part in wrap(&e.to_string(), w.saturating_sub(2) as usize) {
            lines.push(Line::styled(part, t.warn));
        }
    }
    lines.push(Line::styled(form::HINT, t.dim));
    let r = popup(f, area, w, lines.len() as u16 + 2);
    // Not wrapped nor trimmed: the unfocused rows keep their indent.
    f.render_widget(
        Paragraph::new(lines).block(panel("test point", false, t)),
        r,
    );
}

/// ```text
/// ┌plants──────────────────────────────────────────────────────────────────────┐
/// │> 1 sim-42           sim  realtime  alice@pc pid 42 since 2026-12-15 14:02 UTC│
/// │      rig alctr-2017, bearing soft · lease alice@pc pid 40 (this)           │
/// │  2 rig-b            sim  realtime  bob@pc pid 77 since 2026-12-15 09:10 UTC │
/// │      bearing stiff · lease free                                            │
/// │1-9/Enter pick · r refresh · Esc                                            │
/// └────────────────────────────────────────────────────────────────────────────┘
/// ```
fn picker(f: &mut Frame, area: Rect, app: &App, t: &Theme) {
    let Overlay::Picker(p) = &app.overlay else {
        return;
    };
    let mut lines = Vec::new();
    match &p.entries {
        None => lines.push(Line::styled("listing plants…", t.dim)),
        Some(Err(e)) => lines.push(Line::styled(format!("cannot list plants: {e}"), t.warn)),
        Some(Ok(l)) if l.is_empty() => lines.push(Line::styled("no plant is running", t.dim)),
        Some(Ok(l)) => {
            for (i, e) in l.iter().enumerate() {
                let cur = app.plant_name.as_deref() == Some(e.name.as_str());
                let style = if i == p.selected {
                    t.accent.add_modifier(Modifier::REVERSED)
                } else {
                    t.text
                };
                let (head, detail) = picker::describe(e);
                lines.push(Line::styled(
                    format!(
                        "{} {} {head}",
                        if i == p.selected { ">" } else { " " },
                        i + 1,
                    ),
                    style,
                ));
                let detail = format!("{detail}{}", if cur { " (this)" } else { "" });
                for part in wrap(&detail, area.width.saturating_sub(8) as usize) {
                    lines.push(Line::styled(format!("      {part}"), t.dim));
                }
            }
        }
    }
    lines.push(Line::styled(picker::HINT, t.dim));
    let w = lines.iter().map(Line::width).max().unwrap_or(0) as u16 + 2;
    let r = popup(f, area, w.max(66), lines.len() as u16 + 2);
    f.render_widget(Paragraph::new(lines).block(panel("plants", false, t)), r);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{Msg, update};
    use crate::console::fixtures::{info, key_msg, live, summary};
    use crate::console::summary::{EngineView, ForceView, InfluenceView};
    use alc_engine::sequence::Stage;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    fn staged(stage: Stage) -> App {
        let mut app = live();
        update(&mut app, Msg::Tick { now_ms: 60 });
        let mut v = EngineView::idle(app.point, app.mode);
        v.stage = stage;
        let conv = [
            ("uncontrolled", 12.5),
            ("identify 1/2", 14.1),
            ("identify 2/2", 10.2),
            ("adapt 1", 3.1e-3),
            ("adapt 2", 2.2e-5),
        ];
        let n = match stage {
            Stage::Idle | Stage::Settle | Stage::Uncontrolled => 0,
            Stage::Identify { step, .. } => step as usize,
            Stage::Adapt { iteration } => 2 + iteration as usize,
            Stage::Report | Stage::Aborted => 5,
        };
        v.convergence = conv[..n].iter().map(|(l, x)| (l.to_string(), *x)).collect();
        v.holding = matches!(stage, Stage::Uncontrolled | Stage::Identify { .. });
        if n > 0 {
            v.force = Some(ForceView {
                identified_n: 362.41,
                identified_deg: -3.52,
                truth: Some((362.40, -3.52)),
                error: Some((0.003, 0.001)),
                residual_m_s2: 2.2e-5,
                residual_fraction: 1.3e-6,
                uncertainty: Default::default(),
            });
        }
        if matches!(stage, Stage::Adapt { .. }) {
            v.influence = Some(InfluenceView {
                rows: vec![vec![-0.0479, 0.0001], vec![-0.0001, -0.0479]],
                condition: 1.0,
                gain_abs: 0.0479,
                gain_deg: -179.9,
            });
        }
        if stage == Stage::Report {
            v.result = Some(("strong".into(), None));
        }
        if stage == Stage::Aborted {
            v.result = Some(("failure".into(), Some("aborted by the operator".into())));
        }
        update(&mut app, Msg::Engine(Box::new(v)));
        app
    }

    fn render(app: &App, w: u16, h: u16, theme: &Theme) -> Terminal<TestBackend> {
        let mut term = Terminal::new(TestBackend::new(w, h)).unwrap();
        term.draw(|f| view(f, app, theme)).unwrap();
        term
    }

    fn stages() -> Vec<(&'static str, Stage)> {
        vec![
            ("idle", Stage::Idle),
            ("settle", Stage::Settle),
            ("uncontrolled", Stage::Uncontrolled),
            ("identify", Stage::Identify { step: 1, of: 2 }),
            ("adapt", Stage::Adapt { iteration: 2 }),
            ("report", Stage::Report),
            ("aborted", Stage::Aborted),
        ]
    }

    #[test]
    fn snapshots_of_every_stage_at_80x24_and_120x40() {
        for (name, stage) in stages() {
            let app = staged(stage);
            for (w, h) in [(80, 24), (120, 40)] {
                let term = render(&app, w, h, &Theme::color());
                insta::assert_snapshot!(format!("{name}_{w}x{h}"), term.backend());
            }
        }
    }

    #[test]
    fn snapshots_of_the_overlays_and_a_lost_plant() {
        let mut app = staged(Stage::Idle);
        update(&mut app, key_msg('?'));
        insta::assert_snapshot!(
            "help_80x24",
            render(&app, 80, 24, &Theme::color()).backend()
        );
        update(&mut app, key_msg('?'));
        update(&mut app, key_msg('t'));
        insta::assert_snapshot!(
            "form_80x24",
            render(&app, 80, 24, &Theme::color()).backend()
        );
        update(&mut app, key_msg('x'));
        let mut app = staged(Stage::Idle);
        update(&mut app, key_msg('s'));
        insta::assert_snapshot!(
            "confirm_80x24",
            render(&app, 80, 24, &Theme::color()).backend()
        );
        let mut app = staged(Stage::Idle);
        update(&mut app, Msg::PlantLost("no block for 200 ms".into()));
        insta::assert_snapshot!(
            "lost_80x24",
            render(&app, 80, 24, &Theme::color()).backend()
        );
        let mut app = staged(Stage::Identify { step: 1, of: 2 });
        let mut s = summary(40, true);
        s.coil_peak_a[3] = 7.9;
        update(&mut app, Msg::Block(Box::new(s)));
        insta::assert_snapshot!(
            "latched_80x24",
            render(&app, 80, 24, &Theme::color()).backend()
        );
    }

    /// A plant lost while adapting: every frozen panel is grey and says "stale"; the events
    /// go on.
    #[test]
    fn a_lost_plant_marks_the_frozen_panels_stale() {
        let mut app = staged(Stage::Adapt { iteration: 2 });
        let text = render(&app, 120, 40, &Theme::color()).backend().to_string();
        assert!(!text.contains("stale"), "{text}");
        update(&mut app, Msg::PlantLost("no block for 200 ms".into()));
        let term = render(&app, 120, 40, &Theme::color());
        let text = term.backend().to_string();
        for title in [
            "stale · gaps mm",
            "stale · coils A─",
            "stale · accel m/s²",
            "stale · force · last stage",
            "stale · |x| m/s² adapt 1 3.1e-3",
            "stale · influence T̂",
        ] {
            assert!(text.contains(title), "no '{title}' in:\n{text}");
        }
        assert!(!text.contains("stale · events"), "{text}");
        // Grey: the gap panel's title is drawn in the dim style.
        let buf = term.backend().buffer();
        let (w, h) = (buf.area.width, buf.area.height);
        let title_fg = (0..h).find_map(|y| {
            let row: String = (0..w).map(|x| buf[(x, y)].symbol()).collect();
            let col = row.find("stale · gaps mm")?;
            let x = row[..col].chars().count() as u16;
            Some(buf[(x, y)].fg)
        });
        assert_eq!(title_fg, Some(Color::DarkGray));
    }

    #[test]
    fn the_force_panel_shows_the_95_percent_intervals_when_there_are_some() {
        let mut app = staged(Stage::Report);
        if let Some(f) = app.engine.force.as_mut() {
            f.uncertainty = alc_engine::record::Uncertainty {
                amplitude_pct: Some(0.0027),
                phase_deg: Some(0.0015),
                stiffness_pct: Some(0.21),
                damping_pct: Some(0.44),
            };
        }
        let term = render(&app, 120, 40, &Theme::color());
        let text: String = term
            .backend()
            .buffer()
            .content()
            .iter()
            .map(|c| c.symbol())
            .collect();
        assert!(text.contains("±95%         0.003 %    0.00°"), "{text}");
        assert!(text.contains("±95% k 0.21 % c 0.44 %"), "{text}");
    }

    #[test]
    fn no_color_has_no_colours_and_the_same_text() {
        for (_, stage) in stages() {
            let app = staged(stage);
            let color = render(&app, 80, 24, &Theme::color());
            let mono = render(&app, 80, 24, &Theme::mono());
            assert_eq!(color.backend().to_string(), mono.backend().to_string());
            let buf = mono.backend().buffer();
            for cell in buf.content() {
                assert_eq!(cell.fg, Color::Reset, "{:?}", cell);
                assert_eq!(cell.bg, Color::Reset, "{:?}", cell);
            }
            // And the coloured theme does use colour.
            assert!(
                color
                    .backend()
                    .buffer()
                    .content()
                    .iter()
                    .any(|c| c.fg != Color::Reset)
            );
        }
    }

    #[test]
    fn resizing_down_to_60x20_says_too_small_and_never_panics() {
        let app = staged(Stage::Adapt { iteration: 1 });
        let mut term = Terminal::new(TestBackend::new(120, 40)).unwrap();
        term.draw(|f| view(f, &app, &Theme::color())).unwrap();
        for (w, h) in [
            (80, 24),
            (70, 20),
            (69, 20),
            (60, 20),
            (20, 5),
            (1, 1),
            (0, 0),
            (200, 60),
        ] {
            term.backend_mut().resize(w, h);
            term.draw(|f| view(f, &app, &Theme::color())).unwrap();
            if w == 0 || h == 0 {
                continue; // TestBackend cannot print an empty buffer; drawing it was the test.
            }
            let text = term.backend().to_string();
            if w < MIN_WIDTH || h < MIN_HEIGHT {
                if w >= 30 {
                    assert!(text.contains("too small"), "{w}x{h}:\n{text}");
                }
            } else {
                assert!(!text.contains("too small"), "{w}x{h}");
            }
        }
        term.backend_mut().resize(60, 20);
        term.draw(|f| view(f, &app, &Theme::color())).unwrap();
        insta::assert_snapshot!("too_small_60x20", term.backend());
        let _ = info();
    }

    /// Every rendered title leaves a border cell before its panel's corner: none is cut.
    fn assert_no_cut_title(text: &str, what: &str) {
        for line in text.lines() {
            let chars: Vec<char> = line.chars().collect();
            for (x, c) in chars.iter().enumerate() {
                if *c == '┐' && x > 0 {
                    assert_eq!(chars[x - 1], '─', "a title is cut ({what}):\n{text}");
                }
            }
        }
    }

    #[test]
    fn no_title_is_cut_at_80x24_or_120x40_in_any_stage_stale_or_not() {
        for (name, stage) in stages() {
            for lost in [false, true] {
                let mut app = staged(stage);
                if lost {
                    update(&mut app, Msg::PlantLost("no block for 200 ms".into()));
                }
                for (w, h) in [(80, 24), (120, 40)] {
                    let text = render(&app, w, h, &Theme::mono()).backend().to_string();
                    assert_no_cut_title(&text, &format!("{name} {w}x{h} lost {lost}"));
                }
            }
        }
    }

    #[test]
    fn before_the_adapt_stage_no_force_is_claimed_and_no_inf() {
        let mut app = staged(Stage::Identify { step: 1, of: 2 });
        if let Some(f) = app.engine.force.as_mut() {
            f.identified_n = 0.0;
            f.error = Some((-100.0, 180.0));
            f.residual_fraction = f64::INFINITY;
        }
        let text = render(&app, 80, 24, &Theme::mono()).backend().to_string();
        for bad in ["0.00 N", "-100.000 %", "inf %", "+180.00°"] {
            assert!(!text.contains(bad), "'{bad}' in:\n{text}");
        }
        assert!(text.contains("force: from the adapt stage"), "{text}");
        let mut app = staged(Stage::Report);
        if let Some(f) = app.engine.force.as_mut() {
            f.residual_fraction = f64::INFINITY;
        }
        let text = render(&app, 80, 24, &Theme::mono()).backend().to_string();
        assert!(
            text.contains("identified") && !text.contains("inf %"),
            "{text}"
        );
    }

    #[test]
    fn the_header_shows_the_stage_window_and_the_plants_late_blocks() {
        let mut app = staged(Stage::Identify { step: 1, of: 2 });
        let mut v = app.engine.clone();
        v.windows = (3, 200);
        update(&mut app, Msg::Engine(Box::new(v)));
        update(
            &mut app,
            Msg::Missed {
                missed: 2,
                plant_late: 7,
            },
        );
        let text = render(&app, 80, 24, &Theme::mono()).backend().to_string();
        for want in ["window 4/200", "+", "miss 2 late 7 drop 0", "rad/s", "Hz"] {
            assert!(text.contains(want), "'{want}' missing in:\n{text}");
        }
    }

    #[test]
    fn wrapping_keeps_every_word_and_cuts_only_words_longer_than_a_line() {
        let text = "a refusal: frequency '5000 rad/s' is outside the allowed range";
        let lines = wrap(text, 20);
        assert!(lines.iter().all(|l| l.chars().count() <= 20), "{lines:?}");
        assert_eq!(lines.join(" "), text);
        assert_eq!(wrap("abcdefghij", 4), vec!["abcd", "efgh", "ij"]);
        assert_eq!(wrap("", 4), vec![""]);
        let lines = wrap_widths("one two three four", 3, 9);
        assert_eq!(lines, vec!["one", "two three", "four"]);
    }

    #[test]
    fn a_long_warning_is_in_full_in_the_status_lines_and_the_log() {
        let mut app = staged(Stage::Idle);
        let reason = format!(
            "excite: REFUSED: {}",
            "the allowed range is 10 to 3000 rad/s; ".repeat(8)
        );
        app.log(Level::Warn, reason.clone());
        let text = render(&app, 80, 24, &Theme::mono()).backend().to_string();
        let words: String = text
            .lines()
            .map(|l| l.trim_matches('"').replace(['│'], " "))
            .collect::<Vec<_>>()
            .join(" ")
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        assert!(words.contains(reason.trim()), "{text}");
        assert!(!text.contains("…"), "{text}");
    }

    #[test]
    fn the_form_keeps_its_indent_and_its_hint_under_a_long_error() {
        let mut app = staged(Stage::Idle);
        update(&mut app, key_msg('t'));
        update(&mut app, key_msg('k'));
        let text = render(&app, 80, 24, &Theme::mono()).backend().to_string();
        assert!(text.contains("│  force N"), "{text}");
        assert!(text.contains("'k' is not taken"), "{text}");
        assert!(text.contains(form::HINT), "{text}");
    }
}
