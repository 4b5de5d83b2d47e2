//! Dependency-free SVG plots for the engineering reports of the test rig.
//!
//! This module turns plain `f64` slices into the figures of the thesis: time traces of the
//! housing motion, error against frequency on a log axis with 95 % confidence bounds,
//! histograms, scatter of error against excitation amplitude, failure rate against force and
//! the convergence of the adaptive iterations on a log scale. A [`Figure`] is built with chained
//! calls and rendered to an SVG string, and a [`Grid`] puts several figures into one document,
//! for example amplitude and phase side by side.
//!
//! What it does for the caller: linear axes get "nice" ranges with 1-2-5 tick steps, log10 axes
//! get decade ticks, every figure has a title, axis titles and a legend, and the colour cycle
//! pairs each colour with a dash pattern and a marker shape so that series stay distinguishable
//! in monochrome print. Every text is escaped for XML. Long line series are decimated to the
//! first, minimum, maximum and last sample of each pixel column, so a 100k-sample trace stays
//! small without losing a single spike. Points that cannot be drawn (NaN, infinities,
//! non-positive values on a log axis) are skipped, a line breaks at them, and a small note on
//! the figure says how many were left out. Rendering never panics, and it is deterministic: the
//! same input gives byte-identical output, because every number is written with a fixed
//! precision and nothing depends on hashing, time or the locale.
//!
//! What it deliberately is not: an interactive or general plotting library. It does no file
//! I/O (the caller writes the string), measures no fonts (text widths are estimated from the
//! character count), and knows no dates, colour maps, contours or 3-D. It knows nothing of the
//! engine, the profiles or the campaigns.

use std::collections::BTreeSet;
use std::fmt::Write as _;

/// How an axis maps data values to positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    /// Equal distances for equal differences.
    Linear,
    /// Equal distances for equal ratios (base 10); only positive values can be shown.
    Log10,
}

/// One axis of a figure: its title, its scale and, optionally, a fixed range.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    title: String,
    scale: Scale,
    range: Option<(f64, f64)>,
}

impl Axis {
    /// A linear axis whose range is fitted to the data with 1-2-5 tick steps.
    pub fn linear(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            scale: Scale::Linear,
            range: None,
        }
    }

    /// A log10 axis whose range is fitted to whole decades of the data.
    pub fn log(title: impl Into<String>) -> Self {
        Self {
            title: title.into(),
            scale: Scale::Log10,
            range: None,
        }
    }

    /// Fixes the range, in data units, instead of fitting it to the data.
    ///
    /// Data outside the range is clipped. A range that cannot be used (not finite, empty, or
    /// not positive on a log axis) is ignored, and the figure says so in a note.
    pub fn with_range(mut self, min: f64, max: f64) -> Self {
        self.range = Some((min, max));
        self
    }

    /// The scale of this axis.
    pub fn scale(&self) -> Scale {
        self.scale
    }
}

impl Default for Axis {
    fn default() -> Self {
        Self::linear("")
    }
}

/// A named set of (x, y) points, drawn as a line or as markers.
///
/// If `xs` and `ys` differ in length, the extra values of the longer one are ignored.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    label: String,
    xs: Vec<f64>,
    ys: Vec<f64>,
}

impl Series {
    /// A series from matching x and y values; an empty label keeps it out of the legend.
    pub fn new(label: impl Into<String>, xs: impl Into<Vec<f64>>, ys: impl Into<Vec<f64>>) -> Self {
        Self {
            label: label.into(),
            xs: xs.into(),
            ys: ys.into(),
        }
    }

    /// A series whose x values are the sample indices 0, 1, 2, … (e.g. iteration numbers).
    pub fn from_y(label: impl Into<String>, ys: impl Into<Vec<f64>>) -> Self {
        let ys: Vec<f64> = ys.into();
        let xs = (0..ys.len()).map(|i| i as f64).collect();
        Self {
            label: label.into(),
            xs,
            ys,
        }
    }
}

/// Points with an interval each, e.g. the median and the 95 % confidence bounds of a measured
/// error at each test frequency.
///
/// Each point draws a marker at `mid` and a capped bar from `lower` to `upper`. If the vectors
/// differ in length, the shortest one sets the number of points.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorBars {
    label: String,
    xs: Vec<f64>,
    lower: Vec<f64>,
    mid: Vec<f64>,
    upper: Vec<f64>,
}

impl ErrorBars {
    /// Error bars from x positions and the lower bound, central value and upper bound at each.
    pub fn new(
        label: impl Into<String>,
        xs: impl Into<Vec<f64>>,
        lower: impl Into<Vec<f64>>,
        mid: impl Into<Vec<f64>>,
        upper: impl Into<Vec<f64>>,
    ) -> Self {
        Self {
            label: label.into(),
            xs: xs.into(),
            lower: lower.into(),
            mid: mid.into(),
            upper: upper.into(),
        }
    }

    fn len(&self) -> usize {
        self.xs
            .len()
            .min(self.lower.len())
            .min(self.mid.len())
            .min(self.upper.len())
    }
}

/// Bars between consecutive bin edges, with a height each (a count, a rate or a density).
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    label: String,
    edges: Vec<f64>,
    heights: Vec<f64>,
    /// Number of input values left out because they were not finite.
    skipped: usize,
}

impl Histogram {
    /// Counts `values` into `bins` equal bins spanning their finite range.
    ///
    /// Non-finite values are left out and reported in the figure's note. Zero bins is treated
    /// as one bin, and values that are all equal get one bin around them.
    pub fn from_values(label: impl Into<String>, values: &[f64], bins: usize) -> Self {
        let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let skipped = values.len() - finite.len();
        let label = label.into();
        let Some((lo, hi)) = min_max(finite.iter().copied()) else {
            return Self {
                label,
                edges: Vec::new(),
                heights: Vec::new(),
                skipped,
            };
        };
        let bins = if hi > lo { bins.max(1) } else { 1 };
        let (lo, hi) = if hi > lo {
            (lo, hi)
        } else {
            let pad = if lo == 0.0 { 0.5 } else { 0.05 * lo.abs() };
            (lo - pad, hi + pad)
        };
        let n = bins as f64;
        // Dividing before subtracting keeps the width finite even for ±1e308.
        let width = hi / n - lo / n;
        let mut edges: Vec<f64> = (0..bins).map(|i| lo + i as f64 * width).collect();
        edges.push(hi);
        let mut heights = vec![0.0; bins];
        for v in finite {
            let index = (v / width - lo / width).floor();
            // The float-to-integer cast saturates, so negative rounding errors land in bin 0.
            let index = (index as usize).min(bins - 1);
            heights[index] += 1.0;
        }
        Self {
            label,
            edges,
            heights,
            skipped,
        }
    }

    /// Bars from explicit bin edges and heights; bar `i` spans `edges[i]` to `edges[i + 1]`.
    ///
    /// Extra edges or heights beyond a consistent pair are ignored.
    pub fn bars(
        label: impl Into<String>,
        edges: impl Into<Vec<f64>>,
        heights: impl Into<Vec<f64>>,
    ) -> Self {
        Self {
            label: label.into(),
            edges: edges.into(),
            heights: heights.into(),
            skipped: 0,
        }
    }

    /// The bin edges, in data units.
    pub fn edges(&self) -> &[f64] {
        &self.edges
    }

    /// The bar heights (counts for [`Histogram::from_values`]).
    pub fn heights(&self) -> &[f64] {
        &self.heights
    }

    fn bins(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.edges
            .windows(2)
            .zip(&self.heights)
            .map(|(pair, &h)| (pair[0], pair[1], h))
    }
}

/// Where the legend sits inside the plot area.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendPosition {
    /// Upper right corner of the plot area.
    #[default]
    TopRight,
    /// Upper left corner of the plot area.
    TopLeft,
    /// Lower right corner of the plot area.
    BottomRight,
    /// Lower left corner of the plot area.
    BottomLeft,
    /// No legend.
    Hidden,
}

/// One tick mark on an axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Position, in data units.
    pub value: f64,
    /// Label text, or `None` for an unlabelled minor tick.
    pub label: Option<String>,
}

/// The resolved range and ticks of an axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisTicks {
    /// Lower end of the axis, in data units.
    pub min: f64,
    /// Upper end of the axis, in data units.
    pub max: f64,
    /// Ticks in increasing order, major and minor.
    pub ticks: Vec<Tick>,
}

impl AxisTicks {
    /// The labels of the major ticks, in order.
    pub fn labels(&self) -> Vec<&str> {
        self.ticks
            .iter()
            .filter_map(|t| t.label.as_deref())
            .collect()
    }
}

/// Widens `[lo, hi]` to multiples of a 1-2-5 step, giving about five intervals.
///
/// A zero-width range is padded by 10 % of its value (or to ±1 around zero), and a range that
/// is not finite becomes 0 to 1. For 0 to 7.3 this gives 0, 2, 4, 6, 8.
pub fn nice_ticks(lo: f64, hi: f64) -> AxisTicks {
    linear_ticks(lo, hi, true)
}

/// Widens `[lo, hi]` to whole decades and puts a labelled tick on each decade.
///
/// Labels read 1e-3, 0.01, 0.1, 1, 10, 100, 1000, 1e4: plain decimals from 0.01 to 1000 and
/// exponents outside. Up to six decades get unlabelled minor ticks at 2…9; beyond eight
/// decades only every second, fifth, … decade is labelled. A range that is not positive and
/// finite becomes 1 to 10. For 0.003 to 40 this gives 1e-3 to 100.
pub fn decade_ticks(lo: f64, hi: f64) -> AxisTicks {
    log_ticks(lo, hi, true)
}

/// The number of intervals a linear axis aims for.
const LINEAR_TARGET_INTERVALS: f64 = 5.0;
/// The most labelled decades a log axis shows before it labels only every n-th decade.
const MAX_DECADE_LABELS: i32 = 8;
/// The most decades that still get minor ticks at 2…9.
const MAX_MINOR_DECADES: i32 = 6;
/// Magnitudes beyond this are clamped so that no range or step overflows.
const LARGEST_VALUE: f64 = 1e300;

/// A tick step of `mantissa × 10^exponent`, with a mantissa of 1, 2 or 5.
#[derive(Debug, Clone, Copy)]
struct Step {
    mantissa: f64,
    exponent: i32,
}

impl Step {
    /// The value `k` steps from zero, computed from exact integers so that 3 × 0.1 is 0.3.
    fn multiple(self, k: f64) -> f64 {
        scale10(k * self.mantissa, self.exponent)
    }
}

/// The power of ten `10^e`, correctly rounded.
fn pow10(e: i32) -> f64 {
    // Parsing gives the correctly rounded value on every platform, where `powi` may differ in
    // the last bit; this keeps tick positions and therefore the output bit-identical.
    format!("1e{e}").parse().unwrap_or(1.0)
}

/// `n × 10^e`, dividing for negative `e` so that exact decimals stay exact.
fn scale10(n: f64, e: i32) -> f64 {
    if e >= 0 { n * pow10(e) } else { n / pow10(-e) }
}

/// The smallest 1-2-5 step that is at least `raw`.
fn nice_step(raw: f64) -> Step {
    if !(raw.is_finite() && raw > 0.0) {
        return Step {
            mantissa: 1.0,
            exponent: 0,
        };
    }
    let mut exponent = raw.log10().floor() as i32;
    let fraction = scale10(raw, -exponent);
    let tolerance = 1e-9;
    let mantissa = if fraction <= 1.0 + tolerance {
        1.0
    } else if fraction <= 2.0 + tolerance {
        2.0
    } else if fraction <= 5.0 + tolerance {
        5.0
    } else {
        exponent += 1;
        1.0
    };
    Step { mantissa, exponent }
}

/// Makes a linear range finite, ordered and of non-zero width.
fn sanitize_linear(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() {
        (
            lo.clamp(-LARGEST_VALUE, LARGEST_VALUE),
            hi.clamp(-LARGEST_VALUE, LARGEST_VALUE),
        )
    } else {
        (0.0, 1.0)
    };
    let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
    let magnitude = lo.abs().max(hi.abs());
    if hi - lo > 1e-9 * magnitude && hi - lo > 1e-200 {
        (lo, hi)
    } else if magnitude < 1e-200 {
        (-1.0, 1.0)
    } else {
        let pad = 0.1 * magnitude;
        (lo - pad, hi + pad)
    }
}

/// Ticks of a linear axis; `expand` widens the range to whole steps, otherwise it is kept.
fn linear_ticks(lo: f64, hi: f64, expand: bool) -> AxisTicks {
    let (lo, hi) = sanitize_linear(lo, hi);
    let step = nice_step((hi - lo) / LINEAR_TARGET_INTERVALS);
    let size = step.multiple(1.0);
    let tolerance = 1e-9;
    let (k_min, k_max) = if expand {
        (
            (lo / size + tolerance).floor(),
            (hi / size - tolerance).ceil(),
        )
    } else {
        (
            (lo / size - tolerance).ceil(),
            (hi / size + tolerance).floor(),
        )
    };
    let (min, max) = if expand {
        (step.multiple(k_min), step.multiple(k_max))
    } else {
        (lo, hi)
    };
    let scientific = min.abs().max(max.abs()) >= 1e6 || step.exponent <= -5;
    let decimals = usize::try_from(-step.exponent).unwrap_or(0);
    // The step is at most 2/5 of the range, so there are a handful of ticks; the cap only
    // guards against a pathological range.
    let count = if k_max >= k_min {
        ((k_max - k_min) as usize).min(1000)
    } else {
        0
    };
    let ticks = (0..=count)
        .map(|i| step.multiple(k_min + i as f64))
        .filter(|v| *v >= min - 1e-9 * size && *v <= max + 1e-9 * size)
        .map(|value| Tick {
            value,
            label: Some(linear_label(value, decimals, scientific)),
        })
        .collect();
    AxisTicks { min, max, ticks }
}

/// A linear tick label with a fixed number of decimals, or in exponent form for extreme values.
fn linear_label(value: f64, decimals: usize, scientific: bool) -> String {
    if value == 0.0 {
        "0".to_owned()
    } else if scientific {
        format!("{value:e}")
    } else {
        format!("{value:.decimals$}")
    }
}

/// A log tick label for `mantissa × 10^exponent`.
fn log_label(mantissa: u32, exponent: i32) -> String {
    if (-2..=3).contains(&exponent) {
        let decimals = usize::try_from(-exponent).unwrap_or(0);
        let value = scale10(f64::from(mantissa), exponent);
        format!("{value:.decimals$}")
    } else {
        format!("{mantissa}e{exponent}")
    }
}

/// Makes a log range positive, finite and ordered.
fn sanitize_log(lo: f64, hi: f64) -> (f64, f64) {
    let usable = |v: f64| v.is_finite() && v > 0.0;
    let (lo, hi) = if usable(lo) && usable(hi) {
        (
            lo.clamp(1.0 / LARGEST_VALUE, LARGEST_VALUE),
            hi.clamp(1.0 / LARGEST_VALUE, LARGEST_VALUE),
        )
    } else {
        (1.0, 10.0)
    };
    if lo <= hi { (lo, hi) } else { (hi, lo) }
}

/// Ticks of a log axis; `expand` widens the range to whole decades, otherwise it is kept.
fn log_ticks(lo: f64, hi: f64, expand: bool) -> AxisTicks {
    let (lo, hi) = sanitize_log(lo, hi);
    let tolerance = 1e-9;
    if expand {
        let e_lo = (lo.log10() + tolerance).floor() as i32;
        let e_hi = ((hi.log10() - tolerance).ceil() as i32).max(e_lo + 1);
        let stride = decade_stride(e_hi - e_lo);
        let e_lo = e_lo.div_euclid(stride) * stride;
        let e_hi = -((-e_hi).div_euclid(stride)) * stride;
        let minors = stride == 1 && e_hi - e_lo <= MAX_MINOR_DECADES;
        let mut ticks = Vec::new();
        for e in e_lo..=e_hi {
            if e.rem_euclid(stride) == 0 {
                ticks.push(Tick {
                    value: pow10(e),
                    label: Some(log_label(1, e)),
                });
            }
            if minors && e < e_hi {
                ticks.extend((2..=9).map(|m| Tick {
                    value: scale10(f64::from(m), e),
                    label: None,
                }));
            }
        }
        return AxisTicks {
            min: pow10(e_lo),
            max: pow10(e_hi),
            ticks,
        };
    }
    // A fixed range keeps its ends; decades inside it are labelled, and if fewer than two are,
    // the intermediate ticks are labelled too.
    let inside = |v: f64| v >= lo * (1.0 - tolerance) && v <= hi * (1.0 + tolerance);
    let e_lo = (lo.log10() - tolerance).floor() as i32;
    let e_hi = (hi.log10() + tolerance).ceil() as i32;
    let stride = decade_stride(e_hi - e_lo);
    let mut candidates: Vec<(u32, i32)> = Vec::new();
    for e in e_lo..=e_hi {
        for m in 1..=9 {
            if m > 1 && stride > 1 {
                break;
            }
            if m == 1 && e.rem_euclid(stride) != 0 {
                continue;
            }
            if inside(scale10(f64::from(m), e)) {
                candidates.push((m, e));
            }
        }
    }
    let decades = candidates.iter().filter(|(m, _)| *m == 1).count();
    let label_minors = decades < 2;
    let ticks: Vec<Tick> = candidates
        .iter()
        .map(|&(m, e)| Tick {
            value: scale10(f64::from(m), e),
            label: (m == 1 || label_minors).then(|| log_label(m, e)),
        })
        .collect();
    if ticks.iter().filter(|t| t.label.is_some()).count() < 2 {
        // Less than a decade with at most one tick: linear positions read better.
        let linear = linear_ticks(lo, hi, false);
        return AxisTicks {
            min: lo,
            max: hi,
            ticks: linear.ticks,
        };
    }
    AxisTicks {
        min: lo,
        max: hi,
        ticks,
    }
}

/// How many decades lie between labelled ticks for a span of `decades`.
fn decade_stride(decades: i32) -> i32 {
    if decades <= MAX_DECADE_LABELS {
        1
    } else {
        let step = nice_step(f64::from(decades) / f64::from(MAX_DECADE_LABELS));
        (step.multiple(1.0).round() as i32).max(1)
    }
}

/// The smallest and largest of some values, or `None` if there are none.
fn min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Escapes text for XML content and attribute values, dropping characters XML 1.0 forbids.
fn escape_xml(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(' '),
            c if c < ' ' || c == '\u{FFFE}' || c == '\u{FFFF}' => {}
            c => out.push(c),
        }
    }
    out
}

/// Writes a coordinate in SVG user units with two decimals, trimming trailing zeros.
fn num(v: f64) -> String {
    let v = if v.is_finite() { v } else { 0.0 };
    let mut s = format!("{v:.2}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" { "0".to_owned() } else { s }
}

/// "1 value" or "3 values".
fn plural(n: usize, word: &str) -> String {
    if n == 1 {
        format!("{n} {word}")
    } else {
        format!("{n} {word}s")
    }
}

/// A marker shape of the colour cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Marker {
    Circle,
    Square,
    Triangle,
    Diamond,
    Cross,
    Plus,
    TriangleDown,
}

/// One entry of the colour cycle: a colour, a dash pattern and a marker.
#[derive(Debug, Clone, Copy)]
struct Style {
    colour: &'static str,
    /// The SVG dash array, or `None` for a solid line.
    dash: Option<&'static str>,
    marker: Marker,
    /// Whether closed markers are drawn with a white fill instead of the colour.
    hollow: bool,
}

/// The colour cycle. The colours are the Okabe-Ito palette, which stays distinguishable for
/// colour-blind readers; each also has its own dash pattern and marker for monochrome print.
const STYLES: [Style; 7] = [
    Style {
        colour: "#0072b2",
        dash: None,
        marker: Marker::Circle,
        hollow: false,
    },
    Style {
        colour: "#d55e00",
        dash: Some("6 3"),
        marker: Marker::Square,
        hollow: true,
    },
    Style {
        colour: "#009e73",
        dash: Some("2 2"),
        marker: Marker::Triangle,
        hollow: false,
    },
    Style {
        colour: "#cc79a7",
        dash: Some("8 3 2 3"),
        marker: Marker::Diamond,
        hollow: true,
    },
    Style {
        colour: "#e69f00",
        dash: Some("4 2 1 2 1 2"),
        marker: Marker::Cross,
        hollow: false,
    },
    Style {
        colour: "#56b4e9",
        dash: Some("10 4"),
        marker: Marker::Plus,
        hollow: false,
    },
    Style {
        colour: "#000000",
        dash: Some("1 3"),
        marker: Marker::TriangleDown,
        hollow: true,
    },
];

/// Marker radius, in SVG user units.
const MARKER_RADIUS: f64 = 3.5;

/// Appends the path commands of one marker centred on (x, y).
fn marker_path(d: &mut String, marker: Marker, x: f64, y: f64, r: f64) {
    // Writing to a `String` cannot fail, so the `fmt::Result`s here and below are ignored.
    let _ = match marker {
        Marker::Circle => write!(
            d,
            "M{},{}a{r},{r} 0 1 0 {},0a{r},{r} 0 1 0 {},0Z",
            num(x - r),
            num(y),
            num(2.0 * r),
            num(-2.0 * r),
            r = num(r)
        ),
        Marker::Square => {
            let s = 0.85 * r;
            write!(
                d,
                "M{},{}h{}v{}h{}Z",
                num(x - s),
                num(y - s),
                num(2.0 * s),
                num(2.0 * s),
                num(-2.0 * s)
            )
        }
        Marker::Triangle | Marker::TriangleDown => {
            let sign = if marker == Marker::Triangle {
                1.0
            } else {
                -1.0
            };
            write!(
                d,
                "M{},{}L{},{}L{},{}Z",
                num(x),
                num(y - sign * 1.15 * r),
                num(x + r),
                num(y + sign * 0.8 * r),
                num(x - r),
                num(y + sign * 0.8 * r)
            )
        }
        Marker::Diamond => write!(
            d,
            "M{},{}L{},{}L{},{}L{},{}Z",
            num(x),
            num(y - 1.2 * r),
            num(x + r),
            num(y),
            num(x),
            num(y + 1.2 * r),
            num(x - r),
            num(y)
        ),
        Marker::Cross => {
            let s = 0.85 * r;
            write!(
                d,
                "M{},{}L{},{}M{},{}L{},{}",
                num(x - s),
                num(y - s),
                num(x + s),
                num(y + s),
                num(x - s),
                num(y + s),
                num(x + s),
                num(y - s)
            )
        }
        Marker::Plus => write!(
            d,
            "M{},{}H{}M{},{}V{}",
            num(x - r),
            num(y),
            num(x + r),
            num(x),
            num(y - r),
            num(y + r)
        ),
    };
}

/// Writes a `<path>` of markers in a style, if there are any.
fn marker_element(out: &mut String, d: &str, style: Style) {
    if d.is_empty() {
        return;
    }
    let open = !matches!(style.marker, Marker::Cross | Marker::Plus);
    let fill = match (open, style.hollow) {
        (false, _) => "none",
        (true, true) => "#ffffff",
        (true, false) => style.colour,
    };
    let _ = writeln!(
        out,
        "<path d=\"{d}\" fill=\"{fill}\" stroke=\"{}\" stroke-width=\"1.2\"/>",
        style.colour
    );
}

/// The stroke attributes of a line in a style.
fn line_attributes(style: Style, width: f64) -> String {
    let mut attributes = format!(
        "fill=\"none\" stroke=\"{}\" stroke-width=\"{}\" stroke-linejoin=\"round\"",
        style.colour,
        num(width)
    );
    if let Some(dash) = style.dash {
        let _ = write!(attributes, " stroke-dasharray=\"{dash}\"");
    }
    attributes
}

/// Thins a run of screen points to at most four per pixel column: the first, the lowest, the
/// highest and the last, in their original order.
///
/// Consecutive points are grouped by the integer part of their x coordinate, so a trace keeps
/// its envelope and every spike, while a series that doubles back in x is thinned less but
/// stays correct.
fn decimate_columns(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len().min(4096));
    let mut start = 0;
    while start < points.len() {
        let column = points[start].0.floor();
        let mut end = start + 1;
        while end < points.len() && points[end].0.floor() == column {
            end += 1;
        }
        let run = &points[start..end];
        if run.len() <= 4 {
            out.extend_from_slice(run);
        } else {
            let mut lowest = 0;
            let mut highest = 0;
            for (i, p) in run.iter().enumerate() {
                if p.1 < run[lowest].1 {
                    lowest = i;
                }
                if p.1 > run[highest].1 {
                    highest = i;
                }
            }
            let keep: BTreeSet<usize> = [0, lowest, highest, run.len() - 1].into_iter().collect();
            out.extend(keep.into_iter().map(|i| run[i]));
        }
        start = end;
    }
    out
}

/// One thing drawn in a figure, in the order it was added.
#[derive(Debug, Clone, PartialEq)]
enum Layer {
    Line(Series),
    Scatter(Series),
    ErrorBars(ErrorBars),
    Histogram(Histogram),
}

impl Layer {
    fn label(&self) -> &str {
        match self {
            Layer::Line(s) | Layer::Scatter(s) => &s.label,
            Layer::ErrorBars(e) => &e.label,
            Layer::Histogram(h) => &h.label,
        }
    }
}

/// A figure with one plot area: title, axes, data layers, legend and notes.
///
/// Sizes are in SVG user units, which viewers show as CSS pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    title: String,
    width: f64,
    height: f64,
    x_axis: Axis,
    y_axis: Axis,
    layers: Vec<Layer>,
    notes: Vec<String>,
    legend: LegendPosition,
}

/// The smallest figure side, in SVG user units; smaller or non-finite sizes are raised to it.
const MIN_FIGURE_SIDE: f64 = 120.0;
/// The largest figure side, in SVG user units.
const MAX_FIGURE_SIDE: f64 = 20_000.0;
const TITLE_FONT: f64 = 14.0;
const LABEL_FONT: f64 = 12.0;
const TICK_FONT: f64 = 10.0;
const LEGEND_FONT: f64 = 11.0;
const NOTE_FONT: f64 = 9.0;
const TICK_LENGTH: f64 = 5.0;
/// Estimated width of one character relative to the font size, for layout only.
const CHAR_WIDTH: f64 = 0.6;

/// Counts what a figure could not draw while it fits its axes to the data.
struct Fit {
    x_scale: Scale,
    y_scale: Scale,
    x: Option<(f64, f64)>,
    y: Option<(f64, f64)>,
    non_finite: usize,
    non_positive_x: usize,
    non_positive_y: usize,
}

impl Fit {
    fn new(x_scale: Scale, y_scale: Scale) -> Self {
        Self {
            x_scale,
            y_scale,
            x: None,
            y: None,
            non_finite: 0,
            non_positive_x: 0,
            non_positive_y: 0,
        }
    }

    /// Whether a point can be drawn; if not, counts why.
    fn check(&mut self, x: f64, y: f64) -> bool {
        if !x.is_finite() || !y.is_finite() {
            self.non_finite += 1;
            false
        } else if self.x_scale == Scale::Log10 && x <= 0.0 {
            self.non_positive_x += 1;
            false
        } else if self.y_scale == Scale::Log10 && y <= 0.0 {
            self.non_positive_y += 1;
            false
        } else {
            true
        }
    }

    fn add_x(&mut self, v: f64) {
        self.x = Some(self.x.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))));
    }

    fn add_y(&mut self, v: f64) {
        self.y = Some(self.y.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))));
    }

    fn point(&mut self, x: f64, y: f64) {
        if self.check(x, y) {
            self.add_x(x);
            self.add_y(y);
        }
    }
}

/// A scale with its range, mapping data values to a fraction along the axis.
#[derive(Debug, Clone, Copy)]
struct AxisMap {
    scale: Scale,
    /// The lower end, as a value or as its log10.
    lo: f64,
    /// The upper end, as a value or as its log10.
    hi: f64,
}

impl AxisMap {
    fn new(scale: Scale, ticks: &AxisTicks) -> Self {
        match scale {
            Scale::Linear => Self {
                scale,
                lo: ticks.min,
                hi: ticks.max,
            },
            Scale::Log10 => Self {
                scale,
                lo: ticks.min.log10(),
                hi: ticks.max.log10(),
            },
        }
    }

    /// The fraction along the axis, or `None` if the value cannot be shown on this scale.
    fn unit(&self, v: f64) -> Option<f64> {
        if !v.is_finite() {
            return None;
        }
        let t = match self.scale {
            Scale::Linear => v,
            Scale::Log10 if v > 0.0 => v.log10(),
            Scale::Log10 => return None,
        };
        let span = self.hi - self.lo;
        Some(if span > 0.0 {
            (t - self.lo) / span
        } else {
            0.5
        })
    }
}

/// The plot area of a figure and its two axis maps.
#[derive(Debug, Clone, Copy)]
struct PlotArea {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    x: AxisMap,
    y: AxisMap,
}

impl PlotArea {
    /// Screen positions are clamped so that far-off points of a fixed range stay printable.
    fn px(&self, x: f64) -> Option<f64> {
        self.x
            .unit(x)
            .map(|t| (self.left + t * self.width).clamp(-1e6, 1e6))
    }

    fn py(&self, y: f64) -> Option<f64> {
        self.y
            .unit(y)
            .map(|t| (self.top + (1.0 - t) * self.height).clamp(-1e6, 1e6))
    }

    fn point(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        Some((self.px(x)?, self.py(y)?))
    }

    fn bottom(&self) -> f64 {
        self.top + self.height
    }

    fn right(&self) -> f64 {
        self.left + self.width
    }
}

/// The axes and notes of a figure, fitted to its data.
struct Resolved {
    x: AxisTicks,
    y: AxisTicks,
    notes: Vec<String>,
}

impl Figure {
    /// A figure of `width` × `height` SVG user units with a title and two linear axes.
    pub fn new(title: impl Into<String>, width: f64, height: f64) -> Self {
        Self {
            title: title.into(),
            width,
            height,
            x_axis: Axis::default(),
            y_axis: Axis::default(),
            layers: Vec::new(),
            notes: Vec::new(),
            legend: LegendPosition::default(),
        }
    }

    /// Sets the horizontal axis.
    pub fn x_axis(mut self, axis: Axis) -> Self {
        self.x_axis = axis;
        self
    }

    /// Sets the vertical axis.
    pub fn y_axis(mut self, axis: Axis) -> Self {
        self.y_axis = axis;
        self
    }

    /// Adds a series drawn as a polyline, decimated per pixel column and broken at gaps.
    pub fn line(mut self, series: Series) -> Self {
        self.layers.push(Layer::Line(series));
        self
    }

    /// Adds a series drawn as markers; markers that fall on the same pixel are drawn once.
    pub fn scatter(mut self, series: Series) -> Self {
        self.layers.push(Layer::Scatter(series));
        self
    }

    /// Adds points with capped interval bars.
    pub fn error_bars(mut self, bars: ErrorBars) -> Self {
        self.layers.push(Layer::ErrorBars(bars));
        self
    }

    /// Adds histogram bars.
    pub fn histogram(mut self, histogram: Histogram) -> Self {
        self.layers.push(Layer::Histogram(histogram));
        self
    }

    /// Moves or hides the legend.
    pub fn legend(mut self, position: LegendPosition) -> Self {
        self.legend = position;
        self
    }

    /// Adds a line of small print below the axes, e.g. the rig and the date of the run.
    pub fn note(mut self, text: impl Into<String>) -> Self {
        self.notes.push(text.into());
        self
    }

    /// Renders the figure as a standalone SVG document.
    pub fn render(&self) -> String {
        let (width, height) = self.size();
        let mut out = String::new();
        open_document(&mut out, width, height);
        self.render_body(&mut out, "f");
        out.push_str("</svg>\n");
        out
    }

    /// The figure size after clamping to a drawable range.
    fn size(&self) -> (f64, f64) {
        let side = |v: f64, default: f64| {
            if v.is_finite() {
                v.clamp(MIN_FIGURE_SIDE, MAX_FIGURE_SIDE)
            } else {
                default
            }
        };
        (side(self.width, 640.0), side(self.height, 400.0))
    }

    /// Fits both axes to the data and collects the notes on what was left out.
    fn resolve(&self) -> Resolved {
        let mut fit = Fit::new(self.x_axis.scale, self.y_axis.scale);
        for layer in &self.layers {
            match layer {
                Layer::Line(s) | Layer::Scatter(s) => {
                    for (&x, &y) in s.xs.iter().zip(&s.ys) {
                        fit.point(x, y);
                    }
                }
                Layer::ErrorBars(e) => {
                    for i in 0..e.len() {
                        for y in [e.lower[i], e.mid[i], e.upper[i]] {
                            fit.point(e.xs[i], y);
                        }
                    }
                }
                Layer::Histogram(h) => {
                    fit.non_finite += h.skipped;
                    for (a, b, height) in h.bins() {
                        if fit.y_scale == Scale::Log10 && height == 0.0 {
                            // An empty bin draws nothing on any axis, so it is not reported.
                            if fit.check(a, 1.0) && fit.check(b, 1.0) {
                                fit.add_x(a);
                                fit.add_x(b);
                            }
                        } else if fit.check(a, height) && fit.check(b, height) {
                            fit.add_x(a);
                            fit.add_x(b);
                            fit.add_y(height);
                            if fit.y_scale == Scale::Linear {
                                fit.add_y(0.0);
                            }
                        }
                    }
                }
            }
        }

        let mut notes = Vec::new();
        if fit.x.is_none() || fit.y.is_none() {
            notes.push("no data to show".to_owned());
        }
        if fit.non_finite > 0 {
            notes.push(format!(
                "{} not shown",
                plural(fit.non_finite, "non-finite value")
            ));
        }
        if fit.non_positive_x > 0 {
            notes.push(format!(
                "log x axis: {} not shown",
                plural(fit.non_positive_x, "non-positive value")
            ));
        }
        if fit.non_positive_y > 0 {
            notes.push(format!(
                "log y axis: {} not shown",
                plural(fit.non_positive_y, "non-positive value")
            ));
        }
        let x = axis_ticks(&self.x_axis, fit.x, "x", &mut notes);
        let y = axis_ticks(&self.y_axis, fit.y, "y", &mut notes);
        notes.extend(self.notes.iter().cloned());
        Resolved { x, y, notes }
    }

    /// Draws the figure into `out` with its top left corner at the origin.
    ///
    /// `id` must be unique within the document; it names the clip paths.
    ///
    /// ```text
    /// +----------------------------------------------+
    /// |                 figure title                 |
    /// |      +---------------------------------+     |
    /// |  y   | ......grid...........  legend   |     |
    /// |  a  -|  layers, clipped to the area    |     |
    /// |  x   |                                 |     |
    /// |  i  -|                                 |     |
    /// |  s   +---------------------------------+     |
    /// |       |    |    |    |    |    |    |        |
    /// |      0    1    2    3    4    5    6         |
    /// |                 x axis title                 |
    /// | note: what was left out, user notes          |
    /// +----------------------------------------------+
    /// ```
    fn render_body(&self, out: &mut String, id: &str) {
        let (width, height) = self.size();
        let resolved = self.resolve();
        let area = self.layout(&resolved, width, height);
        let id = escape_xml(id);

        let _ = writeln!(
            out,
            "<defs><clipPath id=\"{id}-clip\"><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/></clipPath><clipPath id=\"{id}-clip-markers\"><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/></clipPath></defs>",
            num(area.left),
            num(area.top),
            num(area.width),
            num(area.height),
            num(area.left - 2.0 * MARKER_RADIUS),
            num(area.top - 2.0 * MARKER_RADIUS),
            num(area.width + 4.0 * MARKER_RADIUS),
            num(area.height + 4.0 * MARKER_RADIUS),
        );
        draw_grid(out, &area, &resolved);
        self.draw_layers(out, &area, &id);
        draw_axes(out, &area, &resolved);
        self.draw_titles(out, &area, width);
        self.draw_legend(out, &area);
        draw_notes(out, &resolved.notes, height);
    }

    /// Places the plot area, leaving room for the title, tick labels, axis titles and notes.
    fn layout(&self, resolved: &Resolved, width: f64, height: f64) -> PlotArea {
        let label_chars = |ticks: &AxisTicks| {
            ticks
                .ticks
                .iter()
                .filter_map(|t| t.label.as_ref())
                .map(|l| l.chars().count())
                .max()
                .unwrap_or(0) as f64
        };
        let y_title = if self.y_axis.title.is_empty() {
            0.0
        } else {
            LABEL_FONT + 6.0
        };
        let x_title = if self.x_axis.title.is_empty() {
            0.0
        } else {
            LABEL_FONT + 6.0
        };
        let top = if self.title.is_empty() {
            12.0
        } else {
            TITLE_FONT + 18.0
        };
        let left =
            8.0 + y_title + label_chars(&resolved.y) * TICK_FONT * CHAR_WIDTH + TICK_LENGTH + 4.0;
        let last_x_label = resolved
            .x
            .ticks
            .iter()
            .rev()
            .find_map(|t| t.label.as_ref())
            .map_or(0, |l| l.chars().count()) as f64;
        // Real fonts run a little wider than the estimate, so the margin keeps some slack.
        let right = (last_x_label * TICK_FONT * CHAR_WIDTH / 2.0 + 10.0).max(20.0);
        let bottom = TICK_LENGTH
            + 4.0
            + TICK_FONT
            + x_title
            + 8.0
            + resolved.notes.len() as f64 * (NOTE_FONT + 3.0);
        PlotArea {
            left,
            top,
            width: (width - left - right).max(10.0),
            height: (height - top - bottom).max(10.0),
            x: AxisMap::new(self.x_axis.scale, &resolved.x),
            y: AxisMap::new(self.y_axis.scale, &resolved.y),
        }
    }

    /// Draws every layer in the order it was added, clipped to the plot area.
    fn draw_layers(&self, out: &mut String, area: &PlotArea, id: &str) {
        let _ = writeln!(out, "<g clip-path=\"url(#{id}-clip)\">");
        for (index, layer) in self.layers.iter().enumerate() {
            let style = STYLES[index % STYLES.len()];
            match layer {
                Layer::Line(s) => draw_line(out, area, s, style),
                Layer::Histogram(h) => draw_histogram(out, area, h, style),
                Layer::Scatter(_) | Layer::ErrorBars(_) => {}
            }
        }
        out.push_str("</g>\n");
        // Markers get a slightly larger clip so that those on the frame are not cut in half.
        let _ = writeln!(out, "<g clip-path=\"url(#{id}-clip-markers)\">");
        for (index, layer) in self.layers.iter().enumerate() {
            let style = STYLES[index % STYLES.len()];
            match layer {
                Layer::Scatter(s) => draw_scatter(out, area, s, style),
                Layer::ErrorBars(e) => draw_error_bars(out, area, e, style),
                Layer::Line(_) | Layer::Histogram(_) => {}
            }
        }
        out.push_str("</g>\n");
    }

    /// Draws the figure title and the two axis titles.
    fn draw_titles(&self, out: &mut String, area: &PlotArea, width: f64) {
        if !self.title.is_empty() {
            let _ = writeln!(
                out,
                "<text x=\"{}\" y=\"{}\" font-size=\"{}\" font-weight=\"bold\" text-anchor=\"middle\">{}</text>",
                num(width / 2.0),
                num(TITLE_FONT + 6.0),
                num(TITLE_FONT),
                escape_xml(&self.title)
            );
        }
        if !self.x_axis.title.is_empty() {
            let _ = writeln!(
                out,
                "<text x=\"{}\" y=\"{}\" font-size=\"{}\" text-anchor=\"middle\">{}</text>",
                num(area.left + area.width / 2.0),
                num(area.bottom() + TICK_LENGTH + 4.0 + TICK_FONT + 4.0 + LABEL_FONT),
                num(LABEL_FONT),
                escape_xml(&self.x_axis.title)
            );
        }
        if !self.y_axis.title.is_empty() {
            let x = 8.0 + LABEL_FONT;
            let y = area.top + area.height / 2.0;
            let _ = writeln!(
                out,
                "<text x=\"{x}\" y=\"{y}\" font-size=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 {x} {y})\">{}</text>",
                num(LABEL_FONT),
                escape_xml(&self.y_axis.title),
                x = num(x),
                y = num(y)
            );
        }
    }

    /// Draws the legend box in a corner of the plot area.
    ///
    /// ```text
    /// +---------------------------+
    /// | --o--  first series       |
    /// | - -[]- second series      |
    /// +---------------------------+
    /// ```
    fn draw_legend(&self, out: &mut String, area: &PlotArea) {
        if self.legend == LegendPosition::Hidden {
            return;
        }
        let entries: Vec<(usize, &Layer)> = self
            .layers
            .iter()
            .enumerate()
            .filter(|(_, layer)| !layer.label().is_empty())
            .collect();
        if entries.is_empty() {
            return;
        }
        let row = LEGEND_FONT + 5.0;
        let sample = 26.0;
        let chars = entries
            .iter()
            .map(|(_, layer)| layer.label().chars().count())
            .max()
            .unwrap_or(0) as f64;
        let box_width = 8.0 + sample + 6.0 + chars * LEGEND_FONT * CHAR_WIDTH + 8.0;
        let box_height = entries.len() as f64 * row + 8.0;
        let inset = 8.0;
        let x0 = match self.legend {
            LegendPosition::TopLeft | LegendPosition::BottomLeft => area.left + inset,
            _ => area.right() - inset - box_width,
        };
        let y0 = match self.legend {
            LegendPosition::BottomLeft | LegendPosition::BottomRight => {
                area.bottom() - inset - box_height
            }
            _ => area.top + inset,
        };
        let _ = writeln!(
            out,
            "<g font-size=\"{}\"><rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"#ffffff\" fill-opacity=\"0.85\" stroke=\"#999999\" stroke-width=\"0.8\"/>",
            num(LEGEND_FONT),
            num(x0),
            num(y0),
            num(box_width),
            num(box_height)
        );
        for (row_index, (index, layer)) in entries.iter().enumerate() {
            let style = STYLES[index % STYLES.len()];
            let cy = y0 + 4.0 + (row_index as f64 + 0.5) * row;
            let sx = x0 + 8.0;
            let cx = sx + sample / 2.0;
            match layer {
                Layer::Line(_) => {
                    let _ = writeln!(
                        out,
                        "<path d=\"M{},{}H{}\" {}/>",
                        num(sx),
                        num(cy),
                        num(sx + sample),
                        line_attributes(style, 1.5)
                    );
                }
                Layer::Scatter(_) => {
                    let mut d = String::new();
                    marker_path(&mut d, style.marker, cx, cy, MARKER_RADIUS);
                    marker_element(out, &d, style);
                }
                Layer::ErrorBars(_) => {
                    let r = MARKER_RADIUS;
                    let _ = writeln!(
                        out,
                        "<path d=\"M{},{}V{}M{},{}h{}M{},{}h{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1\"/>",
                        num(cx),
                        num(cy - 2.0 * r),
                        num(cy + 2.0 * r),
                        num(cx - r),
                        num(cy - 2.0 * r),
                        num(2.0 * r),
                        num(cx - r),
                        num(cy + 2.0 * r),
                        num(2.0 * r),
                        style.colour
                    );
                    let mut d = String::new();
                    marker_path(&mut d, style.marker, cx, cy, r);
                    marker_element(out, &d, style);
                }
                Layer::Histogram(_) => {
                    let _ = writeln!(
                        out,
                        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" {}/>",
                        num(sx + 4.0),
                        num(cy - 4.5),
                        num(sample - 8.0),
                        num(9.0),
                        bar_attributes(style)
                    );
                }
            }
            let _ = writeln!(
                out,
                "<text x=\"{}\" y=\"{}\">{}</text>",
                num(sx + sample + 6.0),
                num(cy + LEGEND_FONT * 0.35),
                escape_xml(layer.label())
            );
        }
        out.push_str("</g>\n");
    }
}

/// Resolves one axis: a valid fixed range is kept, otherwise the range is fitted to `data`.
fn axis_ticks(
    axis: &Axis,
    data: Option<(f64, f64)>,
    name: &str,
    notes: &mut Vec<String>,
) -> AxisTicks {
    if let Some((lo, hi)) = axis.range {
        let usable = lo.is_finite()
            && hi.is_finite()
            && lo < hi
            && (axis.scale == Scale::Linear || lo > 0.0);
        if usable {
            return match axis.scale {
                Scale::Linear => linear_ticks(lo, hi, false),
                Scale::Log10 => log_ticks(lo, hi, false),
            };
        }
        notes.push(format!("{name} axis range '{lo}' to '{hi}' ignored"));
    }
    match (axis.scale, data) {
        (Scale::Linear, Some((lo, hi))) => nice_ticks(lo, hi),
        (Scale::Linear, None) => nice_ticks(0.0, 1.0),
        (Scale::Log10, Some((lo, hi))) => decade_ticks(lo, hi),
        (Scale::Log10, None) => decade_ticks(1.0, 10.0),
    }
}

/// Opens an SVG document and paints its white background.
fn open_document(out: &mut String, width: f64, height: f64) {
    let _ = writeln!(
        out,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"Helvetica, Arial, sans-serif\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>",
        w = num(width),
        h = num(height)
    );
}

/// Draws the grid lines behind the data: solid at labelled ticks, fainter at minor ones.
fn draw_grid(out: &mut String, area: &PlotArea, resolved: &Resolved) {
    let mut major = String::new();
    let mut minor = String::new();
    for tick in &resolved.x.ticks {
        if let Some(x) = area.px(tick.value) {
            let d = if tick.label.is_some() {
                &mut major
            } else {
                &mut minor
            };
            let _ = write!(d, "M{},{}V{}", num(x), num(area.top), num(area.bottom()));
        }
    }
    for tick in &resolved.y.ticks {
        if let Some(y) = area.py(tick.value) {
            let d = if tick.label.is_some() {
                &mut major
            } else {
                &mut minor
            };
            let _ = write!(d, "M{},{}H{}", num(area.left), num(y), num(area.right()));
        }
    }
    if !minor.is_empty() {
        let _ = writeln!(
            out,
            "<path d=\"{minor}\" fill=\"none\" stroke=\"#eeeeee\" stroke-width=\"0.6\"/>"
        );
    }
    if !major.is_empty() {
        let _ = writeln!(
            out,
            "<path d=\"{major}\" fill=\"none\" stroke=\"#d9d9d9\" stroke-width=\"0.8\"/>"
        );
    }
}

/// Draws the frame, the tick marks and the tick labels.
fn draw_axes(out: &mut String, area: &PlotArea, resolved: &Resolved) {
    let _ = writeln!(
        out,
        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>",
        num(area.left),
        num(area.top),
        num(area.width),
        num(area.height)
    );
    let mut marks = String::new();
    let mut labels = String::new();
    for tick in &resolved.x.ticks {
        let Some(x) = area.px(tick.value) else {
            continue;
        };
        let length = if tick.label.is_some() {
            TICK_LENGTH
        } else {
            TICK_LENGTH * 0.6
        };
        let _ = write!(marks, "M{},{}v{}", num(x), num(area.bottom()), num(length));
        if let Some(label) = &tick.label {
            let _ = writeln!(
                labels,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
                num(x),
                num(area.bottom() + TICK_LENGTH + 3.0 + TICK_FONT),
                escape_xml(label)
            );
        }
    }
    for tick in &resolved.y.ticks {
        let Some(y) = area.py(tick.value) else {
            continue;
        };
        let length = if tick.label.is_some() {
            TICK_LENGTH
        } else {
            TICK_LENGTH * 0.6
        };
        let _ = write!(marks, "M{},{}h{}", num(area.left), num(y), num(-length));
        if let Some(label) = &tick.label {
            let _ = writeln!(
                labels,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
                num(area.left - TICK_LENGTH - 3.0),
                num(y + TICK_FONT * 0.35),
                escape_xml(label)
            );
        }
    }
    if !marks.is_empty() {
        let _ = writeln!(
            out,
            "<path d=\"{marks}\" fill=\"none\" stroke=\"#000000\" stroke-width=\"1\"/>"
        );
    }
    let _ = writeln!(
        out,
        "<g font-size=\"{}\" fill=\"#000000\">\n{labels}</g>",
        num(TICK_FONT)
    );
}

/// Draws the notes in small print at the bottom left, one per line.
fn draw_notes(out: &mut String, notes: &[String], height: f64) {
    let count = notes.len();
    for (i, note) in notes.iter().enumerate() {
        let y = height - 5.0 - (count - 1 - i) as f64 * (NOTE_FONT + 3.0);
        let _ = writeln!(
            out,
            "<text x=\"6\" y=\"{}\" font-size=\"{}\" fill=\"#555555\">{}</text>",
            num(y),
            num(NOTE_FONT),
            escape_xml(note)
        );
    }
}

/// Draws a line series as one path, broken where a point cannot be drawn.
fn draw_line(out: &mut String, area: &PlotArea, series: &Series, style: Style) {
    let mut d = String::new();
    let mut segment: Vec<(f64, f64)> = Vec::new();
    let flush = |segment: &mut Vec<(f64, f64)>, d: &mut String| {
        match segment.as_slice() {
            [] => {}
            [(x, y)] => {
                // A lone point between gaps would vanish as a zero-length path; a dot keeps it.
                marker_path(d, Marker::Circle, *x, *y, 1.0);
            }
            points => {
                for (i, (x, y)) in decimate_columns(points).into_iter().enumerate() {
                    let command = if i == 0 { 'M' } else { 'L' };
                    let _ = write!(d, "{command}{},{}", num(x), num(y));
                }
            }
        }
        segment.clear();
    };
    for (&x, &y) in series.xs.iter().zip(&series.ys) {
        match area.point(x, y) {
            Some(p) => segment.push(p),
            None => flush(&mut segment, &mut d),
        }
    }
    flush(&mut segment, &mut d);
    if !d.is_empty() {
        let _ = writeln!(out, "<path d=\"{d}\" {}/>", line_attributes(style, 1.5));
    }
}

/// Draws a scatter series; markers landing on an already marked pixel are skipped.
fn draw_scatter(out: &mut String, area: &PlotArea, series: &Series, style: Style) {
    let mut d = String::new();
    let mut drawn: BTreeSet<(i64, i64)> = BTreeSet::new();
    for (&x, &y) in series.xs.iter().zip(&series.ys) {
        if let Some((px, py)) = area.point(x, y) {
            // The cast saturates; positions are clamped to ±1e6 anyway.
            if drawn.insert((px.round() as i64, py.round() as i64)) {
                marker_path(&mut d, style.marker, px, py, MARKER_RADIUS);
            }
        }
    }
    marker_element(out, &d, style);
}

/// Draws error bars: a capped vertical bar from lower to upper and a marker at the middle.
fn draw_error_bars(out: &mut String, area: &PlotArea, bars: &ErrorBars, style: Style) {
    let mut bar_path = String::new();
    let mut marks = String::new();
    let cap = MARKER_RADIUS;
    for i in 0..bars.len() {
        let Some(x) = area.px(bars.xs[i]) else {
            continue;
        };
        if let (Some(lower), Some(upper)) = (area.py(bars.lower[i]), area.py(bars.upper[i])) {
            let _ = write!(
                bar_path,
                "M{x},{lo}V{up}M{left},{lo}h{w}M{left},{up}h{w}",
                x = num(x),
                lo = num(lower),
                up = num(upper),
                left = num(x - cap),
                w = num(2.0 * cap)
            );
        }
        if let Some(mid) = area.py(bars.mid[i]) {
            marker_path(&mut marks, style.marker, x, mid, MARKER_RADIUS);
        }
    }
    if !bar_path.is_empty() {
        let _ = writeln!(
            out,
            "<path d=\"{bar_path}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1\"/>",
            style.colour
        );
    }
    marker_element(out, &marks, style);
}

/// The fill and stroke attributes of histogram bars in a style.
fn bar_attributes(style: Style) -> String {
    let mut attributes = format!(
        "fill=\"{c}\" fill-opacity=\"0.35\" stroke=\"{c}\" stroke-width=\"1\"",
        c = style.colour
    );
    if let Some(dash) = style.dash {
        let _ = write!(attributes, " stroke-dasharray=\"{dash}\"");
    }
    attributes
}

/// Draws histogram bars from the baseline (zero, or the bottom of a log axis) to their height.
fn draw_histogram(out: &mut String, area: &PlotArea, histogram: &Histogram, style: Style) {
    let base = match area.y.scale {
        Scale::Linear => area.py(0.0).unwrap_or(area.bottom()),
        Scale::Log10 => area.bottom(),
    };
    let mut d = String::new();
    for (a, b, height) in histogram.bins() {
        if let (Some(x0), Some(x1), Some(y)) = (area.px(a), area.px(b), area.py(height)) {
            let _ = write!(
                d,
                "M{},{}V{}H{}V{}Z",
                num(x0),
                num(base),
                num(y),
                num(x1),
                num(base)
            );
        }
    }
    if !d.is_empty() {
        let _ = writeln!(out, "<path d=\"{d}\" {}/>", bar_attributes(style));
    }
}

/// Figures laid out in rows and columns of one SVG document, e.g. amplitude beside phase.
///
/// Every cell is as large as the largest figure in the grid; a smaller figure sits in the top
/// left of its cell, and an empty cell stays blank.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    rows: usize,
    cols: usize,
    title: String,
    cells: Vec<(usize, usize, Figure)>,
}

impl Grid {
    /// An empty grid of `rows` × `cols` cells.
    pub fn new(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            title: String::new(),
            cells: Vec::new(),
        }
    }

    /// Sets a title over the whole grid.
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = title.into();
        self
    }

    /// Puts a figure into a cell, counted from zero; it replaces any figure already there.
    ///
    /// A cell beyond the current size grows the grid instead of being dropped.
    pub fn cell(mut self, row: usize, col: usize, figure: Figure) -> Self {
        self.cells.retain(|(r, c, _)| (*r, *c) != (row, col));
        self.cells.push((row, col, figure));
        self.rows = self.rows.max(row + 1);
        self.cols = self.cols.max(col + 1);
        self
    }

    /// Renders all figures as one SVG document.
    ///
    /// ```text
    /// +---------------------------------+
    /// |           grid title            |
    /// +----------------+----------------+
    /// | figure (0, 0)  | figure (0, 1)  |
    /// +----------------+----------------+
    /// | figure (1, 0)  | (empty)        |
    /// +----------------+----------------+
    /// ```
    pub fn render(&self) -> String {
        let (cell_width, cell_height) = self
            .cells
            .iter()
            .map(|(_, _, f)| f.size())
            .fold(None, |acc: Option<(f64, f64)>, (w, h)| {
                Some(acc.map_or((w, h), |(aw, ah)| (aw.max(w), ah.max(h))))
            })
            .unwrap_or((400.0, 300.0));
        let title_height = if self.title.is_empty() {
            0.0
        } else {
            TITLE_FONT + 16.0
        };
        let rows = self.rows.max(1) as f64;
        let cols = self.cols.max(1) as f64;
        let width = cols * cell_width;
        let height = title_height + rows * cell_height;
        let mut out = String::new();
        open_document(&mut out, width, height);
        if !self.title.is_empty() {
            let _ = writeln!(
                out,
                "<text x=\"{}\" y=\"{}\" font-size=\"{}\" font-weight=\"bold\" text-anchor=\"middle\">{}</text>",
                num(width / 2.0),
                num(TITLE_FONT + 8.0),
                num(TITLE_FONT + 2.0),
                escape_xml(&self.title)
            );
        }
        // Cells are drawn in row-major order, whatever order they were added in.
        let mut order: Vec<&(usize, usize, Figure)> = self.cells.iter().collect();
        order.sort_by_key(|(r, c, _)| (*r, *c));
        for (row, col, figure) in order {
            let _ = writeln!(
                out,
                "<g transform=\"translate({},{})\">",
                num(*col as f64 * cell_width),
                num(title_height + *row as f64 * cell_height)
            );
            figure.render_body(&mut out, &format!("r{row}c{col}"));
            out.push_str("</g>\n");
        }
        out.push_str("</svg>\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks that `doc` is well-formed XML as far as this module writes it: one root element,
    /// balanced and properly nested tags, quoted and unique attributes, and no raw `<` or bare
    /// `&` in text or attribute values.
    fn check_well_formed(doc: &str) -> Result<(), String> {
        fn check_text(text: &str) -> Result<(), String> {
            let mut rest = text;
            while let Some(amp) = rest.find('&') {
                rest = &rest[amp + 1..];
                let end = rest
                    .find(';')
                    .ok_or_else(|| format!("bare '&' in {text:?}"))?;
                let entity = &rest[..end];
                let known = ["amp", "lt", "gt", "quot", "apos"].contains(&entity)
                    || entity.starts_with('#');
                if !known {
                    return Err(format!("unknown entity '&{entity};'"));
                }
                rest = &rest[end + 1..];
            }
            Ok(())
        }
        fn check_attributes(text: &str) -> Result<(), String> {
            let mut names = BTreeSet::new();
            let mut rest = text.trim();
            while !rest.is_empty() {
                let eq = rest
                    .find('=')
                    .ok_or_else(|| format!("attribute without value in {text:?}"))?;
                let name = rest[..eq].trim();
                if name.is_empty() || name.contains(char::is_whitespace) {
                    return Err(format!("bad attribute name {name:?}"));
                }
                if !names.insert(name.to_owned()) {
                    return Err(format!("duplicate attribute {name:?}"));
                }
                let after = rest[eq + 1..].trim_start();
                let quote = after
                    .chars()
                    .next()
                    .filter(|c| *c == '"' || *c == '\'')
                    .ok_or_else(|| format!("unquoted attribute {name:?}"))?;
                let close = after[1..]
                    .find(quote)
                    .ok_or_else(|| format!("unterminated attribute {name:?}"))?;
                let value = &after[1..1 + close];
                if value.contains('<') {
                    return Err(format!("'<' in attribute {name:?}"));
                }
                check_text(value)?;
                rest = after[close + 2..].trim_start();
            }
            Ok(())
        }

        let mut stack: Vec<&str> = Vec::new();
        let mut roots = 0;
        let mut rest = doc;
        while let Some(lt) = rest.find('<') {
            let text = &rest[..lt];
            if stack.is_empty() && !text.trim().is_empty() {
                return Err(format!("text outside the root: {text:?}"));
            }
            check_text(text)?;
            rest = &rest[lt..];
            if let Some(after) = rest.strip_prefix("<?") {
                let end = after.find("?>").ok_or("unterminated declaration")?;
                rest = &after[end + 2..];
                continue;
            }
            if let Some(after) = rest.strip_prefix("<!--") {
                let end = after.find("-->").ok_or("unterminated comment")?;
                rest = &after[end + 3..];
                continue;
            }
            let gt = rest.find('>').ok_or("unterminated tag")?;
            let tag = &rest[1..gt];
            rest = &rest[gt + 1..];
            if let Some(name) = tag.strip_prefix('/') {
                let open = stack.pop().ok_or_else(|| format!("stray </{name}>"))?;
                if open != name.trim() {
                    return Err(format!("<{open}> closed by </{name}>"));
                }
            } else {
                if stack.is_empty() {
                    roots += 1;
                }
                let self_closing = tag.ends_with('/');
                let body = tag.strip_suffix('/').unwrap_or(tag);
                let (name, attributes) = body.split_once(char::is_whitespace).unwrap_or((body, ""));
                if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric()) {
                    return Err(format!("bad element name {name:?}"));
                }
                check_attributes(attributes)?;
                if !self_closing {
                    stack.push(name);
                }
            }
        }
        if !rest.trim().is_empty() {
            return Err(format!("text after the root: {rest:?}"));
        }
        if let Some(open) = stack.last() {
            return Err(format!("<{open}> never closed"));
        }
        if roots != 1 {
            return Err(format!("{roots} root elements"));
        }
        Ok(())
    }

    fn assert_well_formed(doc: &str) {
        if let Err(e) = check_well_formed(doc) {
            panic!("not well-formed: {e}\n{doc}");
        }
    }

    fn values(ticks: &AxisTicks) -> Vec<f64> {
        ticks
            .ticks
            .iter()
            .filter(|t| t.label.is_some())
            .map(|t| t.value)
            .collect()
    }

    #[test]
    fn checker_rejects_broken_documents() {
        assert!(check_well_formed("<svg><g></svg>").is_err());
        assert!(check_well_formed("<svg><text>a < b</text></svg>").is_err());
        assert!(check_well_formed("<svg><text>a & b</text></svg>").is_err());
        assert!(check_well_formed("<svg a=\"1\" a=\"2\"/>").is_err());
        assert!(check_well_formed("<svg/><svg/>").is_err());
        assert!(check_well_formed("<?xml version=\"1.0\"?>\n<svg><g/></svg>\n").is_ok());
    }

    #[test]
    fn nice_ticks_use_one_two_five_steps() {
        let ticks = nice_ticks(0.0, 7.3);
        assert_eq!(values(&ticks), vec![0.0, 2.0, 4.0, 6.0, 8.0]);
        assert_eq!(ticks.labels(), vec!["0", "2", "4", "6", "8"]);
        assert_eq!((ticks.min, ticks.max), (0.0, 8.0));

        // Each row is (data min, data max, expected labels), worked out by hand.
        let cases: [(f64, f64, &[&str]); 6] = [
            (0.0, 1.0, &["0", "0.2", "0.4", "0.6", "0.8", "1.0"]),
            (-3.0, 3.0, &["-4", "-2", "0", "2", "4"]),
            (0.13, 0.41, &["0.1", "0.2", "0.3", "0.4", "0.5"]),
            (0.0, 100.0, &["0", "20", "40", "60", "80", "100"]),
            (1.0, 1.0, &["0.90", "0.95", "1.00", "1.05", "1.10"]),
            (0.0, 0.0, &["-1.0", "-0.5", "0", "0.5", "1.0"]),
        ];
        for (lo, hi, expected) in cases {
            assert_eq!(nice_ticks(lo, hi).labels(), expected, "range {lo} to {hi}");
        }
    }

    #[test]
    fn nice_ticks_survive_hostile_ranges() {
        for (lo, hi) in [
            (f64::NAN, 1.0),
            (f64::NEG_INFINITY, f64::INFINITY),
            (-f64::MAX, f64::MAX),
            (5.0, -5.0),
            (1e-250, 1e-250),
            (1e12, 1e12 + 1.0),
        ] {
            let ticks = nice_ticks(lo, hi);
            assert!(ticks.min < ticks.max, "range {lo} to {hi}");
            assert!(ticks.ticks.len() >= 2 && ticks.ticks.len() < 20);
        }
    }

    #[test]
    fn decade_ticks_cover_whole_decades() {
        let ticks = decade_ticks(0.003, 40.0);
        assert_eq!(
            ticks.labels(),
            vec!["1e-3", "0.01", "0.1", "1", "10", "100"]
        );
        assert_eq!(values(&ticks), vec![1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0]);
        assert_eq!((ticks.min, ticks.max), (1e-3, 100.0));
        // Five decades get eight minor ticks each.
        assert_eq!(ticks.ticks.len(), 6 + 5 * 8);

        assert_eq!(
            decade_ticks(1.0, 1000.0).labels(),
            vec!["1", "10", "100", "1000"]
        );
        assert_eq!(decade_ticks(5.0, 5.0).labels(), vec!["1", "10"]);
        assert_eq!(decade_ticks(2e3, 3e4).labels(), vec!["1000", "1e4", "1e5"]);
        let wide = decade_ticks(1e-12, 1e3);
        assert_eq!(
            wide.labels(),
            vec![
                "1e-12", "1e-10", "1e-8", "1e-6", "1e-4", "0.01", "1", "100", "1e4"
            ]
        );
    }

    #[test]
    fn fixed_log_range_within_a_decade_labels_intermediate_ticks() {
        let ticks = log_ticks(2.0, 8.0, false);
        assert_eq!((ticks.min, ticks.max), (2.0, 8.0));
        assert_eq!(ticks.labels(), vec!["2", "3", "4", "5", "6", "7", "8"]);
    }

    #[test]
    fn text_is_escaped_for_xml() {
        assert_eq!(
            escape_xml("a & b < c > d \"e\" 'f'\u{1}"),
            "a &amp; b &lt; c &gt; d &quot;e&quot; &apos;f&apos;"
        );
        let svg = Figure::new("<script>&\"'", 400.0, 300.0)
            .x_axis(Axis::linear("f < 10 Hz & \"x\""))
            .y_axis(Axis::linear("it's > 0"))
            .line(Series::new("a<b>", vec![0.0, 1.0], vec![0.0, 1.0]))
            .note("R&D")
            .render();
        assert_well_formed(&svg);
        assert!(svg.contains("&lt;script&gt;&amp;&quot;&apos;"));
        assert!(svg.contains("f &lt; 10 Hz &amp; &quot;x&quot;"));
        assert!(svg.contains("a&lt;b&gt;"));
        assert!(!svg.contains("<script>"));
    }

    #[test]
    fn lines_break_at_non_finite_points() {
        let xs = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let ys = vec![0.0, 1.0, f64::NAN, 3.0, f64::INFINITY, 5.0];
        let svg = Figure::new("gaps", 400.0, 300.0)
            .line(Series::new("y", xs, ys))
            .render();
        assert_well_formed(&svg);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert!(svg.contains("2 non-finite values not shown"));
        let line = svg
            .lines()
            .find(|l| l.contains("stroke-linejoin"))
            .unwrap_or_default();
        // The segments (0, 1) and (3) and (5) start with a move each.
        assert_eq!(line.matches('M').count(), 3, "{line}");
    }

    #[test]
    fn rendering_is_deterministic() {
        let build = || {
            let xs: Vec<f64> = (0..500).map(|i| f64::from(i) * 0.01).collect();
            let ys: Vec<f64> = xs.iter().map(|x| (7.0 * x).sin()).collect();
            let frequencies = vec![10.0, 20.0, 50.0, 100.0];
            let amplitude = Figure::new("amplitude", 400.0, 300.0)
                .x_axis(Axis::log("frequency (Hz)"))
                .y_axis(Axis::log("error (%)"))
                .error_bars(ErrorBars::new(
                    "95 % CI of median",
                    frequencies.clone(),
                    vec![0.1, 0.05, 0.02, 0.0],
                    vec![0.2, 0.1, 0.04, 0.01],
                    vec![0.4, 0.2, 0.08, 0.03],
                ));
            let trace = Figure::new("trace", 400.0, 300.0)
                .line(Series::new("z_h", xs.clone(), ys.clone()))
                .scatter(Series::new("runs", xs, ys.clone()))
                .histogram(Histogram::from_values("errors", &ys, 12));
            Grid::new(1, 2)
                .title("run 7")
                .cell(0, 0, amplitude)
                .cell(0, 1, trace)
                .render()
        };
        let first = build();
        assert_well_formed(&first);
        assert_eq!(first, build());
    }

    #[test]
    fn decimation_keeps_a_single_spike() {
        let n = 100_000;
        let mut ys = vec![0.0; n];
        ys[54_321] = 1.0;
        ys[77_777] = -0.5;
        let points: Vec<(f64, f64)> = ys
            .iter()
            .enumerate()
            .map(|(i, &y)| (i as f64 * 700.0 / n as f64, 300.0 - 200.0 * y))
            .collect();
        let kept = decimate_columns(&points);
        assert!(kept.len() <= 4 * 700, "{} points kept", kept.len());
        assert!(kept.contains(&points[54_321]));
        assert!(kept.contains(&points[77_777]));
        assert_eq!(kept.first(), points.first());
        assert_eq!(kept.last(), points.last());

        let xs: Vec<f64> = (0..n).map(|i| i as f64 * 1e-4).collect();
        let svg = Figure::new("Housing z displacement", 800.0, 400.0)
            .x_axis(Axis::linear("time (s)"))
            .y_axis(Axis::linear("z_h (m)"))
            .line(Series::new("z_h", xs, ys))
            .render();
        assert_well_formed(&svg);
        assert!(svg.len() < 200_000, "{} bytes", svg.len());
        // The spike reaches the top of the axis range 1.0, which is the top of the plot area.
        let area_top = num(TITLE_FONT + 18.0);
        assert!(svg.contains(&format!(",{area_top}L")), "spike lost");
    }

    #[test]
    fn empty_input_renders_a_valid_document() {
        let empty = Figure::new("", 0.0, f64::NAN).render();
        assert_well_formed(&empty);
        assert!(empty.contains("no data to show"));

        let svg = Figure::new("empty series", 400.0, 300.0)
            .x_axis(Axis::log("f (Hz)"))
            .line(Series::new("none", Vec::new(), Vec::new()))
            .scatter(Series::from_y("none either", Vec::new()))
            .error_bars(ErrorBars::new("", [], [], [], []))
            .histogram(Histogram::from_values("nothing", &[], 0))
            .histogram(Histogram::bars("mismatched", vec![1.0], vec![1.0, 2.0]))
            .render();
        assert_well_formed(&svg);

        assert_well_formed(&Grid::new(0, 0).render());
        assert_well_formed(
            &Grid::new(2, 2)
                .cell(1, 1, Figure::new("one", 300.0, 200.0))
                .render(),
        );
    }

    #[test]
    fn zero_width_and_constant_data_are_padded() {
        let svg = Figure::new("constant", 400.0, 300.0)
            .scatter(Series::new("c", vec![2.0, 2.0], vec![5.0, 5.0]))
            .histogram(Histogram::from_values("same", &[3.0, 3.0, 3.0], 10))
            .render();
        assert_well_formed(&svg);
        let h = Histogram::from_values("same", &[3.0, 3.0, 3.0], 10);
        assert_eq!(h.heights(), &[3.0]);
        assert!(h.edges()[0] < 3.0 && h.edges()[1] > 3.0);
    }

    #[test]
    fn histogram_counts_every_finite_value_once() {
        let values = [0.0, 0.5, 1.0, 1.5, 2.0, f64::NAN, 10.0];
        let h = Histogram::from_values("v", &values, 5);
        assert_eq!(h.edges(), &[0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(h.heights(), &[4.0, 1.0, 0.0, 0.0, 1.0]);
        let svg = Figure::new("h", 400.0, 300.0).histogram(h).render();
        assert!(svg.contains("1 non-finite value not shown"));
    }

    #[test]
    fn log_axis_with_non_positive_values_adds_a_note() {
        let svg = Figure::new("convergence", 400.0, 300.0)
            .x_axis(Axis::linear("iteration"))
            .y_axis(Axis::log("residual (m)"))
            .line(Series::from_y("residual", vec![1.0, 0.1, 0.0, -1e-3, 1e-4]))
            .render();
        assert_well_formed(&svg);
        assert!(svg.contains("log y axis: 2 non-positive values not shown"));

        let svg = Figure::new("all bad", 400.0, 300.0)
            .x_axis(Axis::log("f (Hz)"))
            .scatter(Series::new("s", vec![0.0, -1.0], vec![1.0, 2.0]))
            .render();
        assert_well_formed(&svg);
        assert!(svg.contains("log x axis: 2 non-positive values not shown"));
        assert!(svg.contains("no data to show"));
    }

    #[test]
    fn unusable_fixed_range_is_ignored_with_a_note() {
        let svg = Figure::new("r", 400.0, 300.0)
            .y_axis(Axis::log("y").with_range(-1.0, 10.0))
            .line(Series::new("s", vec![1.0, 2.0], vec![1.0, 2.0]))
            .render();
        assert_well_formed(&svg);
        assert!(svg.contains("y axis range &apos;-1&apos; to &apos;10&apos; ignored"));
    }

    #[test]
    fn fixed_linear_range_keeps_its_ends() {
        let ticks = linear_ticks(0.0, 5.0, false);
        assert_eq!((ticks.min, ticks.max), (0.0, 5.0));
        assert_eq!(ticks.labels(), vec!["0", "1", "2", "3", "4", "5"]);
        let svg = Figure::new("zoom", 400.0, 300.0)
            .x_axis(Axis::linear("t (s)").with_range(0.0, 5.0))
            .line(Series::from_y(
                "y",
                vec![0.0, 1.0, 4.0, 9.0, 16.0, 25.0, 36.0],
            ))
            .render();
        assert_well_formed(&svg);
        assert!(!svg.contains("ignored"));
    }

    #[test]
    fn grid_cells_have_unique_clip_ids() {
        let figure = || Figure::new("cell", 300.0, 200.0).line(Series::from_y("y", vec![1.0, 2.0]));
        let svg = Grid::new(1, 2)
            .cell(0, 0, figure())
            .cell(0, 1, figure())
            .cell(0, 1, figure())
            .render();
        assert_well_formed(&svg);
        assert_eq!(svg.matches("id=\"r0c0-clip\"").count(), 1);
        assert_eq!(svg.matches("id=\"r0c1-clip\"").count(), 1);
        assert!(svg.contains("width=\"600\" height=\"200\""));
    }

    #[test]
    fn styles_differ_in_dash_and_marker() {
        let dashes: BTreeSet<Option<&str>> = STYLES.iter().map(|s| s.dash).collect();
        assert_eq!(dashes.len(), STYLES.len());
        for (i, a) in STYLES.iter().enumerate() {
            for b in &STYLES[i + 1..] {
                assert_ne!(a.marker, b.marker);
            }
        }
    }
}
