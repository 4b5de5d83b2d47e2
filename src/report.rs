//! Campaign reports: the thesis's tables and figures from a campaign directory's `runs.csv`, with
//! the thesis's own numbers side by side (thesis §5.2–5.5, Tables 6–10 and 12, Appendix B,
//! Figures 5.4–5.22).
//!
//! Tables, each as Markdown and CSV in the campaign directory:
//! - `convergence`: per bearing, load and frequency, the share of runs identified at the first
//!   attempt (`run1`), at the second (`run2`) or aborted, and the result classes strong, weak and
//!   failure, in percent. A run counts as aborted when its reason says "failure to identify" or
//!   it stopped before identifying (0 attempts); otherwise by its attempts (1, or 2 and more).
//! - `errors`: the 95 % confidence interval of the median (lower, median, upper; order
//!   statistics, [`crate::stats`]) of the absolute amplitude error in percent and the absolute
//!   phase error in degrees, over the strong and weak runs of each cell.
//! - `overall`: the same over all loads and frequencies of a bearing (Table 10).
//! - `coefficients`: the same for the absolute stiffness and damping errors, per bearing and
//!   frequency, over every load of the campaign (Table 12 pools "compensated" and 350 N, the
//!   loads of the coefficient campaign).
//!
//! Every table has the thesis's value next to ours (`thesis_…` CSV columns, `ours / thesis`
//! Markdown cells), read from the reference CSVs shipped in `profiles/reference/` (compiled in;
//! [`ReportOptions::reference_dir`] reads other copies). A cell the thesis does not have is
//! blank ("–").
//!
//! Figures (SVG, [`crate::plot`]): `errors-<bearing>-<load>.svg` (amplitude and phase error
//! against frequency on log axes with the bounds, ours and the thesis's),
//! `histograms-<bearing>.svg`, `error-vs-excitation-<bearing>.svg`, `failure-vs-force.svg`
//! (failure rate against the required cancellation force, the median true force of the cell),
//! `coefficients-<bearing>.svg` and `convergence-run.svg` (the accelerometer amplitude per stage
//! of one run, on a log scale, from the `stage_accel_m_s2` column of `runs.csv`).
//!
//! This module reads only `runs.csv` and writes only into the campaign directory; it runs
//! nothing and knows nothing of the engine.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::campaign::{RunKey, RunRow, read_runs};
use crate::plot::{Axis, ErrorBars, Figure, Grid, Histogram, LegendPosition, Series};
use crate::stats::{MedianCi, median, median_ci};
use alc_engine::record::ResultClass;

/// Why a report cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}: cannot read or write: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {reason}", path.display())]
    Input { path: PathBuf, reason: String },
}

/// Options of [`report`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOptions {
    /// A folder with `thesis-convergence.csv`, `thesis-errors.csv`, `thesis-overall.csv` and
    /// `thesis-coefficients.csv`; `None` uses the copies compiled in from `profiles/reference/`.
    pub reference_dir: Option<PathBuf>,
    /// The run whose convergence to plot; `None` takes the first run (in canonical order) with
    /// the most stages.
    pub convergence_run: Option<RunKey>,
    /// Confidence of the intervals, as a fraction.
    pub confidence: f64,
    /// Bins of the histograms.
    pub histogram_bins: usize,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            reference_dir: None,
            convergence_run: None,
            confidence: 0.95,
            histogram_bins: 30,
        }
    }
}

/// A small CSV table read by header name.
#[derive(Debug, Clone, Default)]
struct RefTable {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl RefTable {
    fn parse(text: &str) -> Self {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines
            .next()
            .map(|h| h.split(',').map(|s| s.trim().to_string()).collect())
            .unwrap_or_default();
        let rows = lines
            .map(|l| l.split(',').map(|s| s.trim().to_string()).collect())
            .collect();
        Self { header, rows }
    }

    /// The value of `column` in the first row whose `keys` columns equal the values given
    /// (numbers compared as numbers).
    fn lookup(&self, keys: &[(&str, &str)], column: &str) -> Option<String> {
        let idx = |name: &str| self.header.iter().position(|h| h == name);
        let c = idx(column)?;
        let same = |a: &str, b: &str| match (a.parse::<f64>(), b.parse::<f64>()) {
            (Ok(x), Ok(y)) => x == y,
            _ => a == b,
        };
        self.rows
            .iter()
            .find(|r| {
                keys.iter().all(|(k, v)| {
                    idx(k)
                        .and_then(|i| r.get(i))
                        .is_some_and(|cell| same(cell, v))
                })
            })
            .and_then(|r| r.get(c).cloned())
    }
}

struct References {
    convergence: RefTable,
    errors: RefTable,
    overall: RefTable,
    coefficients: RefTable,
}

const REF_CONVERGENCE: &str = include_str!("../profiles/reference/thesis-convergence.csv");
const REF_ERRORS: &str = include_str!("../profiles/reference/thesis-errors.csv");
const REF_OVERALL: &str = include_str!("../profiles/reference/thesis-overall.csv");
const REF_COEFFICIENTS: &str = include_str!("../profiles/reference/thesis-coefficients.csv");

fn load_references(dir: Option<&Path>) -> Result<References, ReportError> {
    let read = |name: &str, builtin: &str| -> Result<RefTable, ReportError> {
        match dir {
            None => Ok(RefTable::parse(builtin)),
            Some(d) => {
                let p = d.join(name);
                let text = std::fs::read_to_string(&p)
                    .map_err(|source| ReportError::Io { path: p, source })?;
                Ok(RefTable::parse(&text))
            }
        }
    };
    Ok(References {
        convergence: read("thesis-convergence.csv", REF_CONVERGENCE)?,
        errors: read("thesis-errors.csv", REF_ERRORS)?,
        overall: read("thesis-overall.csv", REF_OVERALL)?,
        coefficients: read("thesis-coefficients.csv", REF_COEFFICIENTS)?,
    })
}

/// Loads sorted: compensated first, then fixed amplitudes by value.
fn load_order(a: &str, b: &str) -> std::cmp::Ordering {
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) => x.total_cmp(&y),
        (Err(_), Ok(_)) => std::cmp::Ordering::Less,
        (Ok(_), Err(_)) => std::cmp::Ordering::Greater,
        (Err(_), Err(_)) => a.cmp(b),
    }
}

/// A cell: bearing, load, frequency bits (frequencies are positive, so the bits sort).
type CellKey = (String, String, u64);

struct Cells<'a> {
    bearings: Vec<String>,
    loads: Vec<String>,
    cells: BTreeMap<CellKey, Vec<&'a RunRow>>,
}

fn group(rows: &[RunRow]) -> Cells<'_> {
    let mut cells: BTreeMap<CellKey, Vec<&RunRow>> = BTreeMap::new();
    let mut bearings: Vec<String> = Vec::new();
    let mut loads: Vec<String> = Vec::new();
    for r in rows {
        if !bearings.contains(&r.key.bearing) {
            bearings.push(r.key.bearing.clone());
        }
        if !loads.contains(&r.key.load) {
            loads.push(r.key.load.clone());
        }
        cells
            .entry((
                r.key.bearing.clone(),
                r.key.load.clone(),
                r.key.freq_rad_s.to_bits(),
            ))
            .or_default()
            .push(r);
    }
    bearings.sort();
    loads.sort_by(|a, b| load_order(a, b));
    Cells {
        bearings,
        loads,
        cells,
    }
}

impl Cells<'_> {
    /// The cells of one bearing and load, by frequency.
    fn of(&self, bearing: &str, load: &str) -> Vec<(f64, &Vec<&RunRow>)> {
        self.cells
            .iter()
            .filter(|((b, l, _), _)| b == bearing && l == load)
            .map(|((_, _, f), v)| (f64::from_bits(*f), v))
            .collect()
    }

    /// The runs of one bearing and frequency over all loads.
    fn of_freq(&self, bearing: &str) -> BTreeMap<u64, Vec<&RunRow>> {
        let mut m: BTreeMap<u64, Vec<&RunRow>> = BTreeMap::new();
        for ((b, _, f), v) in &self.cells {
            if b == bearing {
                m.entry(*f).or_default().extend(v.iter().copied());
            }
        }
        m
    }
}

fn pct(count: usize, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        100.0 * count as f64 / n as f64
    }
}

fn counted(r: &RunRow) -> bool {
    r.result != ResultClass::Failure
}

#[derive(Debug, Clone, Copy)]
struct Convergence {
    runs: usize,
    excitation_n: f64,
    run1: f64,
    run2: f64,
    abort: f64,
    strong: f64,
    weak: f64,
    failure: f64,
    /// Median true (else identified) force amplitude: the cancellation force the cell needs.
    force_n: f64,
}

fn convergence(v: &[&RunRow]) -> Convergence {
    let n = v.len();
    let count = |f: &dyn Fn(&RunRow) -> bool| v.iter().filter(|r| f(r)).count();
    let forces: Vec<f64> = v
        .iter()
        .map(|r| r.true_amplitude_n.unwrap_or(r.identified_amplitude_n))
        .collect();
    Convergence {
        runs: n,
        excitation_n: median(&v.iter().map(|r| r.excitation_n).collect::<Vec<_>>()),
        run1: pct(count(&|r| !r.aborted() && r.attempts <= 1), n),
        run2: pct(count(&|r| !r.aborted() && r.attempts >= 2), n),
        abort: pct(count(&|r| r.aborted()), n),
        strong: pct(count(&|r| r.result == ResultClass::Strong), n),
        weak: pct(count(&|r| r.result == ResultClass::Weak), n),
        failure: pct(count(&|r| r.result == ResultClass::Failure), n),
        force_n: median(&forces),
    }
}

fn ci_of(values: Vec<f64>, confidence: f64) -> Option<MedianCi> {
    let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
    median_ci(&v, confidence)
}

fn amp_errs<'a>(v: impl IntoIterator<Item = &'a &'a RunRow>) -> Vec<f64> {
    v.into_iter()
        .filter(|r| counted(r))
        .filter_map(|r| r.amp_err_pct.map(f64::abs))
        .collect()
}

fn phase_errs<'a>(v: impl IntoIterator<Item = &'a &'a RunRow>) -> Vec<f64> {
    v.into_iter()
        .filter(|r| counted(r))
        .filter_map(|r| r.phase_err_deg.map(f64::abs))
        .collect()
}

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3}")
    } else {
        "–".into()
    }
}

fn side(ours: f64, thesis: &Option<String>) -> String {
    format!(
        "{} / {}",
        num(ours),
        thesis.clone().unwrap_or_else(|| "–".into())
    )
}

/// Our 95 % intervals of the median against frequency on log axes, beside the thesis's (its
/// lower, median and upper columns start at `off` in each row of `thesis`).
fn vs_frequency(
    title: &str,
    y_label: &str,
    freqs: &[f64],
    ours: &[[f64; 3]],
    thesis: &[Vec<f64>],
    off: usize,
) -> Figure {
    let col = |k: usize| ours.iter().map(|t| t[k]).collect::<Vec<_>>();
    let tcol = |k: usize| thesis.iter().map(|t| t[off + k]).collect::<Vec<_>>();
    Figure::new(title, 560.0, 400.0)
        .x_axis(Axis::log("test frequency (rad/s)"))
        .y_axis(Axis::log(y_label))
        .error_bars(ErrorBars::new(
            "ours (95 % CI of median)",
            freqs.to_vec(),
            col(0),
            col(1),
            col(2),
        ))
        .error_bars(ErrorBars::new(
            "thesis",
            freqs.to_vec(),
            tcol(0),
            tcol(1),
            tcol(2),
        ))
}

/// Appends the cells `ours / thesis` of a Markdown row and ends the row.
fn md_side_by_side(md: &mut String, ours: &[f64], theirs: &[Option<String>]) {
    for (o, t) in ours.iter().zip(theirs) {
        let _ = write!(md, "| {} ", side(*o, t));
    }
    md.push_str("|\n");
}

/// Appends the thesis's cells to a CSV row and ends the row.
fn csv_theirs(csv: &mut String, theirs: &[Option<String>]) {
    for x in theirs {
        let _ = write!(csv, ",{}", x.clone().unwrap_or_default());
    }
    csv.push('\n');
}

/// The thesis's cells as numbers (NaN where it has none).
fn reference_values(theirs: &[Option<String>]) -> Vec<f64> {
    theirs
        .iter()
        .map(|x| {
            x.as_deref()
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        })
        .collect()
}

fn csv_num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:?}")
    } else {
        String::new()
    }
}

fn ci_triplet(ci: &Option<MedianCi>) -> [f64; 3] {
    ci.map_or([f64::NAN; 3], |c| [c.lower, c.median, c.upper])
}

struct Written {
    dir: PathBuf,
    paths: Vec<PathBuf>,
}

impl Written {
    fn write(&mut self, name: &str, content: &str) -> Result<(), ReportError> {
        let p = self.dir.join(name);
        std::fs::write(&p, content).map_err(|source| ReportError::Io {
            path: p.clone(),
            source,
        })?;
        self.paths.push(p);
        Ok(())
    }
}

/// Writes every table and figure of the campaign in `dir` into `dir`, and returns the paths
/// written (see the module documentation).
pub fn report(dir: &Path, opts: &ReportOptions) -> Result<Vec<PathBuf>, ReportError> {
    let runs_path = dir.join("runs.csv");
    let file = read_runs(&runs_path).map_err(|e| ReportError::Input {
        path: runs_path.clone(),
        reason: e.to_string(),
    })?;
    let mut rows = file.rows;
    rows.sort_by(|a, b| a.key.canonical_cmp(&b.key));
    let refs = load_references(opts.reference_dir.as_deref())?;
    let cells = group(&rows);
    let mut out = Written {
        dir: dir.to_path_buf(),
        paths: Vec::new(),
    };
    let conf = opts.confidence;
    let mut index = String::from("# Campaign report\n\n");
    let _ = writeln!(
        index,
        "{} runs from `runs.csv`. Every cell reads `ours / thesis`; the thesis's values come from \
         its Appendix B and Tables 6–10 and 12. Errors are absolute values, over strong and weak \
         runs; intervals are the {:.0} % confidence intervals of the median by order statistics.\n",
        rows.len(),
        100.0 * conf
    );

    // Convergence.
    let mut csv = String::from(
        "bearing,load,freq_rad_s,runs,excitation_n,run1_pct,run2_pct,abort_pct,strong_pct,weak_pct,failure_pct,\
         thesis_excitation_n,thesis_run1_pct,thesis_run2_pct,thesis_abort_pct,thesis_strong_pct,thesis_weak_pct,thesis_failure_pct\n",
    );
    let mut md = String::from("## Convergence (Tables 6 and 8, Appendix B)\n");
    let mut failure_points: BTreeMap<String, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for b in &cells.bearings {
        for l in &cells.loads {
            let list = cells.of(b, l);
            if list.is_empty() {
                continue;
            }
            let _ = writeln!(
                md,
                "\n### Bearing {b}, load {l}\n\n| freq (rad/s) | runs | exc. force (N) | run 1 (%) | run 2 (%) | abort (%) | strong (%) | weak (%) | failure (%) |\n|---|---|---|---|---|---|---|---|---|"
            );
            for (f, v) in list {
                let c = convergence(v);
                let fs = format!("{f}");
                let keys = [
                    ("bearing", b.as_str()),
                    ("load", l.as_str()),
                    ("freq_rad_s", fs.as_str()),
                ];
                let t = |col: &str| refs.convergence.lookup(&keys, col);
                let cols = [
                    "excitation_n",
                    "run1_pct",
                    "run2_pct",
                    "abort_pct",
                    "strong_pct",
                    "weak_pct",
                    "failure_pct",
                ];
                let ours = [
                    c.excitation_n,
                    c.run1,
                    c.run2,
                    c.abort,
                    c.strong,
                    c.weak,
                    c.failure,
                ];
                let theirs: Vec<Option<String>> = cols.iter().map(|c| t(c)).collect();
                let _ = write!(csv, "{b},{l},{f:?},{}", c.runs);
                for x in ours {
                    let _ = write!(csv, ",{}", csv_num(x));
                }
                csv_theirs(&mut csv, &theirs);
                let _ = write!(md, "| {f} | {} ", c.runs);
                md_side_by_side(&mut md, &ours, &theirs);
                let e = failure_points.entry(b.clone()).or_default();
                e.0.push(c.force_n);
                e.1.push(c.failure);
            }
        }
    }
    out.write("convergence.csv", &csv)?;
    out.write("convergence.md", &md)?;
    index.push_str(&md);

    // Errors per cell.
    let mut csv = String::from(
        "bearing,load,freq_rad_s,n,amp_err_lower_pct,amp_err_median_pct,amp_err_upper_pct,phase_err_lower_deg,phase_err_median_deg,phase_err_upper_deg,coverage_pct,\
         thesis_amp_err_lower_pct,thesis_amp_err_median_pct,thesis_amp_err_upper_pct,thesis_phase_err_lower_deg,thesis_phase_err_median_deg,thesis_phase_err_upper_deg\n",
    );
    let mut md = String::from("\n## Amplitude and phase errors (Tables 7 and 9, Appendix B)\n");
    let err_cols = [
        "amp_err_lower_pct",
        "amp_err_median_pct",
        "amp_err_upper_pct",
        "phase_err_lower_deg",
        "phase_err_median_deg",
        "phase_err_upper_deg",
    ];
    for b in &cells.bearings {
        for l in &cells.loads {
            let list = cells.of(b, l);
            if list.is_empty() {
                continue;
            }
            let _ = writeln!(
                md,
                "\n### Bearing {b}, load {l}\n\n| freq (rad/s) | n | amp. lower (%) | amp. median (%) | amp. upper (%) | phase lower (deg) | phase median (deg) | phase upper (deg) |\n|---|---|---|---|---|---|---|---|"
            );
            let mut freqs = Vec::new();
            let mut ours_amp = Vec::new();
            let mut ours_ph = Vec::new();
            let mut th = Vec::new();
            for (f, v) in list {
                let a = ci_of(amp_errs(v.iter()), conf);
                let p = ci_of(phase_errs(v.iter()), conf);
                let fs = format!("{f}");
                let keys = [
                    ("bearing", b.as_str()),
                    ("load", l.as_str()),
                    ("freq_rad_s", fs.as_str()),
                ];
                let theirs: Vec<Option<String>> = err_cols
                    .iter()
                    .map(|c| refs.errors.lookup(&keys, c))
                    .collect();
                let ours: Vec<f64> = ci_triplet(&a).into_iter().chain(ci_triplet(&p)).collect();
                let n = a.map_or(0, |c| c.n);
                let _ = write!(csv, "{b},{l},{f:?},{n}");
                for x in &ours {
                    let _ = write!(csv, ",{}", csv_num(*x));
                }
                let _ = write!(
                    csv,
                    ",{}",
                    csv_num(a.map_or(f64::NAN, |c| 100.0 * c.coverage))
                );
                csv_theirs(&mut csv, &theirs);
                let _ = write!(md, "| {f} | {n} ");
                md_side_by_side(&mut md, &ours, &theirs);
                freqs.push(f);
                ours_amp.push(ci_triplet(&a));
                ours_ph.push(ci_triplet(&p));
                th.push(reference_values(&theirs));
            }
            let fig = |title: &str, unit: &str, ours: &[[f64; 3]], off: usize| {
                vs_frequency(
                    &format!("{title}, bearing {b}, load {l}"),
                    &format!("absolute {title} ({unit})"),
                    &freqs,
                    ours,
                    &th,
                    off,
                )
                .legend(LegendPosition::TopRight)
            };
            let svg = Grid::new(1, 2)
                .title(format!("Errors against frequency, bearing {b}, load {l}"))
                .cell(0, 0, fig("amplitude error", "%", &ours_amp, 0))
                .cell(0, 1, fig("phase error", "deg", &ours_ph, 3))
                .render();
            out.write(&format!("errors-{b}-{l}.svg"), &svg)?;
        }
    }
    out.write("errors.csv", &csv)?;
    out.write("errors.md", &md)?;
    index.push_str(&md);

    // Overall per bearing.
    let mut csv = String::from(
        "bearing,n,amp_err_lower_pct,amp_err_median_pct,amp_err_upper_pct,phase_err_lower_deg,phase_err_median_deg,phase_err_upper_deg,\
         thesis_amp_err_lower_pct,thesis_amp_err_median_pct,thesis_amp_err_upper_pct,thesis_phase_err_lower_deg,thesis_phase_err_median_deg,thesis_phase_err_upper_deg\n",
    );
    let mut md = String::from(
        "\n## All trials (Table 10)\n\n| bearing | n | amp. lower (%) | amp. median (%) | amp. upper (%) | phase lower (deg) | phase median (deg) | phase upper (deg) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for b in &cells.bearings {
        let mine: Vec<&RunRow> = rows.iter().filter(|r| &r.key.bearing == b).collect();
        let amps = amp_errs(mine.iter());
        let phases = phase_errs(mine.iter());
        let a = ci_of(amps.clone(), conf);
        let p = ci_of(phases.clone(), conf);
        let keys = [("bearing", b.as_str())];
        let theirs: Vec<Option<String>> = err_cols
            .iter()
            .map(|c| refs.overall.lookup(&keys, c))
            .collect();
        let ours: Vec<f64> = ci_triplet(&a).into_iter().chain(ci_triplet(&p)).collect();
        let n = a.map_or(0, |c| c.n);
        let _ = write!(csv, "{b},{n}");
        for x in &ours {
            let _ = write!(csv, ",{}", csv_num(*x));
        }
        csv_theirs(&mut csv, &theirs);
        let _ = write!(md, "| {b} | {n} ");
        md_side_by_side(&mut md, &ours, &theirs);
        let bins = opts.histogram_bins.max(1);
        let svg = Grid::new(1, 2)
            .title(format!(
                "Error distribution, bearing {b} (Figures 5.13–5.14)"
            ))
            .cell(
                0,
                0,
                Figure::new("absolute amplitude error", 560.0, 400.0)
                    .x_axis(Axis::linear("absolute amplitude error (%)"))
                    .y_axis(Axis::linear("runs"))
                    .histogram(Histogram::from_values("ours", &amps, bins)),
            )
            .cell(
                0,
                1,
                Figure::new("absolute phase error", 560.0, 400.0)
                    .x_axis(Axis::linear("absolute phase error (deg)"))
                    .y_axis(Axis::linear("runs"))
                    .histogram(Histogram::from_values("ours", &phases, bins)),
            )
            .render();
        out.write(&format!("histograms-{b}.svg"), &svg)?;
        // Error against excitation amplitude: the cell medians and bounds, one series per load.
        let mut fa = Figure::new("amplitude error against excitation", 560.0, 400.0)
            .x_axis(Axis::log("excitation amplitude (N)"))
            .y_axis(Axis::log("absolute amplitude error (%)"));
        let mut fp = Figure::new("phase error against excitation", 560.0, 400.0)
            .x_axis(Axis::log("excitation amplitude (N)"))
            .y_axis(Axis::log("absolute phase error (deg)"));
        for l in &cells.loads {
            let list = cells.of(b, l);
            if list.is_empty() {
                continue;
            }
            let xs: Vec<f64> = list
                .iter()
                .map(|(_, v)| convergence(v).excitation_n)
                .collect();
            let a: Vec<[f64; 3]> = list
                .iter()
                .map(|(_, v)| ci_triplet(&ci_of(amp_errs(v.iter()), conf)))
                .collect();
            let p: Vec<[f64; 3]> = list
                .iter()
                .map(|(_, v)| ci_triplet(&ci_of(phase_errs(v.iter()), conf)))
                .collect();
            let col = |t: &[[f64; 3]], k: usize| t.iter().map(|x| x[k]).collect::<Vec<_>>();
            fa = fa.error_bars(ErrorBars::new(
                format!("load {l}"),
                xs.clone(),
                col(&a, 0),
                col(&a, 1),
                col(&a, 2),
            ));
            fp = fp.error_bars(ErrorBars::new(
                format!("load {l}"),
                xs,
                col(&p, 0),
                col(&p, 1),
                col(&p, 2),
            ));
        }
        let svg = Grid::new(1, 2)
            .title(format!(
                "Errors against excitation amplitude, bearing {b} (Figures 5.15–5.18)"
            ))
            .cell(0, 0, fa)
            .cell(0, 1, fp)
            .render();
        out.write(&format!("error-vs-excitation-{b}.svg"), &svg)?;
    }
    out.write("overall.csv", &csv)?;
    out.write("overall.md", &md)?;
    index.push_str(&md);

    // Failure rate against the required cancellation force.
    let mut ff = Figure::new(
        "Failure rate against required cancellation force (Figures 5.19–5.20)",
        640.0,
        420.0,
    )
    .x_axis(Axis::linear(
        "required cancellation force, median true force (N)",
    ))
    .y_axis(Axis::linear("failure (%)"));
    for (b, (xs, ys)) in &failure_points {
        ff = ff.scatter(Series::new(format!("bearing {b}"), xs.clone(), ys.clone()));
    }
    out.write("failure-vs-force.svg", &ff.render())?;

    // Coefficients.
    let mut csv = String::from(
        "bearing,freq_rad_s,n,stiffness_err_lower_pct,stiffness_err_median_pct,stiffness_err_upper_pct,damping_err_lower_pct,damping_err_median_pct,damping_err_upper_pct,\
         thesis_stiffness_err_lower_pct,thesis_stiffness_err_median_pct,thesis_stiffness_err_upper_pct,thesis_damping_err_lower_pct,thesis_damping_err_median_pct,thesis_damping_err_upper_pct\n",
    );
    let mut md = String::from(
        "\n## Stiffness and damping errors (Table 12), all loads pooled\n\n| bearing | freq (rad/s) | n | stiff. lower (%) | stiff. median (%) | stiff. upper (%) | damp. lower (%) | damp. median (%) | damp. upper (%) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let coef_cols = [
        "stiffness_err_lower_pct",
        "stiffness_err_median_pct",
        "stiffness_err_upper_pct",
        "damping_err_lower_pct",
        "damping_err_median_pct",
        "damping_err_upper_pct",
    ];
    for b in &cells.bearings {
        let mut freqs = Vec::new();
        let mut ks = Vec::new();
        let mut cs = Vec::new();
        let mut th: Vec<Vec<f64>> = Vec::new();
        for (fbits, v) in cells.of_freq(b) {
            let f = f64::from_bits(fbits);
            let good: Vec<&&RunRow> = v.iter().filter(|r| counted(r)).collect();
            let k = ci_of(
                good.iter().map(|r| r.stiffness_err_pct.abs()).collect(),
                conf,
            );
            let c = ci_of(good.iter().map(|r| r.damping_err_pct.abs()).collect(), conf);
            let fs = format!("{f}");
            let keys = [("bearing", b.as_str()), ("freq_rad_s", fs.as_str())];
            let theirs: Vec<Option<String>> = coef_cols
                .iter()
                .map(|col| refs.coefficients.lookup(&keys, col))
                .collect();
            let ours: Vec<f64> = ci_triplet(&k).into_iter().chain(ci_triplet(&c)).collect();
            let n = k.map_or(0, |x| x.n);
            let _ = write!(csv, "{b},{f:?},{n}");
            for x in &ours {
                let _ = write!(csv, ",{}", csv_num(*x));
            }
            csv_theirs(&mut csv, &theirs);
            let _ = write!(md, "| {b} | {f} | {n} ");
            md_side_by_side(&mut md, &ours, &theirs);
            freqs.push(f);
            ks.push(ci_triplet(&k));
            cs.push(ci_triplet(&c));
            th.push(reference_values(&theirs));
        }
        let fig = |title: &str, ours: &[[f64; 3]], off: usize| {
            vs_frequency(
                &format!("{title}, bearing {b}"),
                &format!("absolute {title} (%)"),
                &freqs,
                ours,
                &th,
                off,
            )
        };
        let svg = Grid::new(1, 2)
            .title(format!(
                "Stiffness and damping identification, bearing {b} (Figures 5.21–5.22)"
            ))
            .cell(0, 0, fig("stiffness error", &ks, 0))
            .cell(0, 1, fig("damping error", &cs, 3))
            .render();
        out.write(&format!("coefficients-{b}.svg"), &svg)?;
    }
    out.write("coefficients.csv", &csv)?;
    out.write("coefficients.md", &md)?;
    index.push_str(&md);

    // Convergence of one run.
    let chosen = match &opts.convergence_run {
        Some(k) => rows.iter().find(|r| r.key.same(k)),
        None => {
            let most = rows.iter().map(|r| r.stages.len()).max().unwrap_or(0);
            rows.iter().find(|r| r.stages.len() == most)
        }
    };
    let mut fig = Figure::new("Convergence of one run", 640.0, 420.0)
        .x_axis(Axis::linear("stage"))
        .y_axis(Axis::log("accelerometer amplitude |x| (m/s²)"));
    if let Some(r) = chosen {
        let xs: Vec<f64> = (1..=r.stages.len()).map(|i| i as f64).collect();
        let ys: Vec<f64> = r.stages.iter().map(|(_, x)| *x).collect();
        fig = Figure::new(format!("Convergence of run {}", r.key), 640.0, 420.0)
            .x_axis(Axis::linear("stage (uncontrolled, identify…, adapt…)"))
            .y_axis(Axis::log("accelerometer amplitude |x| (m/s²)"))
            .line(Series::new(
                format!("run {} ({})", r.key, r.result.as_str()),
                xs,
                ys,
            ));
        let _ = writeln!(index, "\nThe convergence figure shows run `{}`.", r.key);
    }
    out.write("convergence-run.svg", &fig.render())?;
    index.push_str("\n## Figures\n\n");
    for p in out.paths.clone() {
        if let Some(name) = p.file_name().and_then(|n| n.to_str())
            && name.ends_with(".svg")
        {
            let _ = writeln!(index, "- [{name}]({name})");
        }
    }
    out.write("report.md", &index)?;
    Ok(out.paths)
}
