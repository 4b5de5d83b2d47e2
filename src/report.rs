//! Campaign reports: the thesis's tables and figures from a campaign directory's `runs.csv`, with
//! the thesis's own numbers side by side (thesis §5.2–5.5, Tables 6–10 and 12, Appendix B,
//! Figures 5.4–5.22).
//!
//! Tables, each built once as a [`Table`] value and written as Markdown and CSV in the campaign
//! directory:
//! - `convergence`: per bearing, load and frequency, the share of runs identified at the first
//!   attempt (`run1`), at the second (`run2`) or aborted, and the result classes strong, weak and
//!   failure, in percent. A run counts as aborted when its reason says "failure to identify" or
//!   it stopped before identifying (0 attempts); otherwise by its attempts (1, or 2 and more).
//! - `compensation`: per cell, our excitation beside the thesis's (Tables 6 and 8; the
//!   compensated load's is the force-frequency table of §4.6.1) with the ratio, the median
//!   cancelled (true) force, the median relative displacement at convergence and the failure
//!   share beside the thesis's.
//! - `errors`: the 95 % confidence interval of the median (lower, median, upper; order
//!   statistics, [`crate::stats`]) of the absolute amplitude error in percent and the absolute
//!   phase error in degrees, over the strong and weak runs of each cell.
//! - `overall`: the same over all loads and frequencies of a bearing (Table 10).
//! - `coefficients`: the same for the absolute stiffness and damping errors, per bearing and
//!   frequency, over the compensated and 350 N runs only, as the thesis pooled them (§5.5,
//!   Table 11: "Test Loads: Compensated, 350 N"; Table 12); the 50 N runs are left out.
//! - `uncertainty`: per cell, the coverage of the runs' 95 % intervals (issue 12): the share
//!   of strong and weak runs whose true amplitude, phase, stiffness and damping lie inside the
//!   run's own interval, in percent, with the median half-widths and a note where a coverage is
//!   below 90 %. The intervals cover noise and the measured residual, not calibration bias (see
//!   `alc_engine::uncertainty`), so a cell dominated by bias shows it here.
//!
//! Every table has the thesis's value next to ours (`thesis_…` CSV columns, `ours / thesis`
//! Markdown cells), read from the reference CSVs shipped in `profiles/reference/` (compiled in;
//! [`ReportOptions::reference_dir`] reads other copies). A cell the thesis does not have is
//! blank ("–").
//!
//! - `procedures` (with [`ReportOptions::thesis_procedure_dir`], issue 16): per cell and over
//!   all trials of a bearing, the thesis's median amplitude and phase errors, ours under the
//!   thesis's procedure (that directory's campaign) and ours under this campaign's own
//!   procedure, each with its ratio to the thesis's, the failure shares of both, and `yes` in
//!   `off_3x` where the thesis procedure's amplitude median is off the thesis's by more than 3×.
//!
//! Figures (SVG, [`crate::plot`]): `errors-<bearing>-<load>.svg` (amplitude and phase error
//! against frequency on log axes with the bounds, ours and the thesis's),
//! `histograms-<bearing>.svg`, `error-vs-excitation-<bearing>.svg`, `failure-vs-force.svg`
//! (failure rate against the required cancellation force, the median true force of the cell),
//! `coefficients-<bearing>.svg` and `convergence-run.svg` (the accelerometer amplitude per stage
//! of one run, on a log scale, from the `stage_accel_m_s2` column of `runs.csv`).
//!
//! This module reads only `runs.csv` and writes only into the campaign directory; it runs
//! nothing and knows nothing of the engine. The campaign does not call it: the caller (the CLI's
//! `alc campaign` and `alc report`) writes the report once the runs are in.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::campaign::{CampaignError, RunKey, RunRow, read_runs};
use crate::plot::{Axis, ErrorBars, Figure, Grid, Histogram, LegendPosition, Series};
use crate::stats::{MedianCi, median, median_ci};
use crate::table::{Cell, Column, Section, Table};
use alc_engine::record::ResultClass;

/// Why a report cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{}: cannot read or write", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot read or write the CSV", path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error(transparent)]
    Runs(#[from] CampaignError),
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
    /// A campaign directory of the same campaign run under the thesis's procedure
    /// (`procedure = "thesis"`): the report then writes the `procedures` table, the thesis's
    /// figure beside that campaign's and this one's (`alc report DIR --thesis-procedure DIR2`).
    pub thesis_procedure_dir: Option<PathBuf>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            reference_dir: None,
            convergence_run: None,
            confidence: 0.95,
            histogram_bins: 30,
            thesis_procedure_dir: None,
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
    /// Reads the table (cells trimmed, blank lines skipped); `path` names it in messages.
    fn parse(text: &str, path: &Path) -> Result<Self, ReportError> {
        let csv = |source| ReportError::Csv {
            path: path.to_path_buf(),
            source,
        };
        let mut reader = crate::table::csv_reader()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header = reader
            .headers()
            .map_err(csv)?
            .iter()
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for record in reader.records() {
            rows.push(record.map_err(csv)?.iter().map(str::to_string).collect());
        }
        Ok(Self { header, rows })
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

    /// The values of `columns` in the row of `keys`, each `None` where the table has none.
    fn lookup_all(&self, keys: &[(&str, &str)], columns: &[&str]) -> Vec<Option<String>> {
        columns.iter().map(|c| self.lookup(keys, c)).collect()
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
            None => RefTable::parse(builtin, &Path::new("profiles/reference").join(name)),
            Some(d) => {
                let p = d.join(name);
                let text = std::fs::read_to_string(&p).map_err(|source| ReportError::Io {
                    path: p.clone(),
                    source,
                })?;
                RefTable::parse(&text, &p)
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

fn ci_triplet(ci: &Option<MedianCi>) -> [f64; 3] {
    ci.map_or([f64::NAN; 3], |c| [c.lower, c.median, c.upper])
}

/// Our values beside the thesis's, as cells.
fn versus(ours: &[f64], theirs: &[Option<String>]) -> Vec<Cell> {
    ours.iter()
        .zip(theirs)
        .map(|(o, t)| Cell::Versus {
            ours: *o,
            thesis: t.clone(),
        })
        .collect()
}

/// The lookup keys of a bearing, load and frequency in the reference tables.
fn cell_keys<'a>(b: &'a str, l: &'a str, freq: &'a str) -> [(&'static str, &'a str); 3] {
    [("bearing", b), ("load", l), ("freq_rad_s", freq)]
}

const CONVERGENCE_COLUMNS: [(&str, &str); 7] = [
    ("excitation_n", "exc. force (N)"),
    ("run1_pct", "run 1 (%)"),
    ("run2_pct", "run 2 (%)"),
    ("abort_pct", "abort (%)"),
    ("strong_pct", "strong (%)"),
    ("weak_pct", "weak (%)"),
    ("failure_pct", "failure (%)"),
];

const ERROR_COLUMNS: [(&str, &str); 6] = [
    ("amp_err_lower_pct", "amp. lower (%)"),
    ("amp_err_median_pct", "amp. median (%)"),
    ("amp_err_upper_pct", "amp. upper (%)"),
    ("phase_err_lower_deg", "phase lower (deg)"),
    ("phase_err_median_deg", "phase median (deg)"),
    ("phase_err_upper_deg", "phase upper (deg)"),
];

const COEFFICIENT_COLUMNS: [(&str, &str); 6] = [
    ("stiffness_err_lower_pct", "stiff. lower (%)"),
    ("stiffness_err_median_pct", "stiff. median (%)"),
    ("stiffness_err_upper_pct", "stiff. upper (%)"),
    ("damping_err_lower_pct", "damp. lower (%)"),
    ("damping_err_median_pct", "damp. median (%)"),
    ("damping_err_upper_pct", "damp. upper (%)"),
];

/// Key columns, then one versus column per `(csv, markdown)` pair.
fn columns(keys: Vec<Column>, compared: &[(&str, &str)]) -> Vec<Column> {
    let mut c = keys;
    c.extend(compared.iter().map(|(csv, md)| Column::versus(csv, md)));
    c
}

fn csv_names(compared: &[(&'static str, &str)]) -> Vec<&'static str> {
    compared.iter().map(|(csv, _)| *csv).collect()
}

/// The sections of bearing × load that have runs, in report order.
fn bearing_loads<'c>(cells: &'c Cells<'_>) -> Vec<(&'c str, &'c str)> {
    let mut v = Vec::new();
    for b in &cells.bearings {
        for l in &cells.loads {
            if !cells.of(b, l).is_empty() {
                v.push((b.as_str(), l.as_str()));
            }
        }
    }
    v
}

/// The key columns of a cell table: bearing and load (CSV only), frequency, and the count.
fn key_columns(count: &str) -> Vec<Column> {
    vec![
        Column::csv_only("bearing"),
        Column::csv_only("load"),
        Column::new("freq_rad_s", "freq (rad/s)"),
        Column::new(count, count),
    ]
}

/// The key cells of a cell table's row (see [`key_columns`]).
fn key_cells(bearing: &str, load: &str, freq_rad_s: f64, count: usize) -> Vec<Cell> {
    vec![
        Cell::Text(bearing.into()),
        Cell::Text(load.into()),
        Cell::Key(freq_rad_s),
        Cell::Count(count),
    ]
}

/// Table `convergence` (Tables 6 and 8, Appendix B).
fn convergence_table(cells: &Cells<'_>, refs: &References) -> Table {
    let mut t = Table::new(
        "Convergence (Tables 6 and 8, Appendix B)",
        columns(key_columns("runs"), &CONVERGENCE_COLUMNS),
    );
    let names = csv_names(&CONVERGENCE_COLUMNS);
    for (b, l) in bearing_loads(cells) {
        let mut section = Section {
            heading: Some(format!("Bearing {b}, load {l}")),
            rows: Vec::new(),
        };
        for (f, v) in cells.of(b, l) {
            let c = convergence(v);
            let fs = format!("{f}");
            let theirs = refs.convergence.lookup_all(&cell_keys(b, l, &fs), &names);
            let ours = [
                c.excitation_n,
                c.run1,
                c.run2,
                c.abort,
                c.strong,
                c.weak,
                c.failure,
            ];
            let mut row = key_cells(b, l, f, c.runs);
            row.extend(versus(&ours, &theirs));
            section.rows.push(row);
        }
        t.sections.push(section);
    }
    t
}

/// Table `compensation` (issue 16 item 5): per bearing and frequency of the compensated load,
/// our compensated excitation beside the thesis's (Tables 6 and 8) with the ratio, and for
/// every cell (all loads) the median relative displacement amplitude at convergence, i.e. at the
/// final cancellation (`rel_disp_amplitude_m`, the displacement the coefficients divide by; the
/// compensation sets the *uncontrolled* one to its target, 5 µm in the thesis campaign), the
/// median true force the shaker cancels (both over the strong and weak runs; "–" where all
/// failed) and the failure share.
fn compensation_table(cells: &Cells<'_>, refs: &References) -> Table {
    let mut t = Table::new(
        "Compensated forces (Tables 6 and 8) and relative displacement at convergence",
        key_columns("runs")
            .into_iter()
            .chain([
                Column::versus("excitation_n", "exc. force (N)"),
                Column::new("excitation_ratio", "ours ÷ thesis"),
                Column::new("force_n", "cancelled force (N)"),
                Column::new("rel_disp_converged_um", "rel. disp. at convergence (µm)"),
                Column::versus("failure_pct", "failure (%)"),
            ])
            .collect(),
    );
    for (b, l) in bearing_loads(cells) {
        let mut section = Section {
            heading: Some(format!("Bearing {b}, load {l}")),
            rows: Vec::new(),
        };
        for (f, v) in cells.of(b, l) {
            let c = convergence(v);
            let fs = format!("{f}");
            let theirs = refs
                .convergence
                .lookup_all(&cell_keys(b, l, &fs), &["excitation_n", "failure_pct"]);
            let ratio = theirs[0]
                .as_deref()
                .and_then(|t| t.parse::<f64>().ok())
                .map_or(f64::NAN, |t| c.excitation_n / t);
            // Over the runs that converged: a failure's last measurement is not at convergence.
            let done: Vec<&&RunRow> = v.iter().filter(|r| counted(r)).collect();
            let rel: Vec<f64> = done.iter().map(|r| r.rel_disp_amplitude_m).collect();
            let force: Vec<f64> = done
                .iter()
                .map(|r| r.true_amplitude_n.unwrap_or(r.identified_amplitude_n))
                .collect();
            let mut row = key_cells(b, l, f, c.runs);
            row.push(Cell::Versus {
                ours: c.excitation_n,
                thesis: theirs[0].clone(),
            });
            row.push(Cell::Value(ratio));
            row.push(Cell::Value(median(&force)));
            row.push(Cell::Value(median(&rel) * 1e6));
            row.push(Cell::Versus {
                ours: c.failure,
                thesis: theirs[1].clone(),
            });
            section.rows.push(row);
        }
        t.sections.push(section);
    }
    t
}

/// The errors of one cell: our intervals of the median and the thesis's values.
struct CellErrors {
    freq_rad_s: f64,
    n: usize,
    /// Absolute amplitude error, lower, median and upper, in percent.
    amp_pct: [f64; 3],
    /// Absolute phase error, lower, median and upper, in degrees.
    phase_deg: [f64; 3],
    /// Coverage of the amplitude interval, in percent.
    coverage_pct: f64,
    /// The thesis's values of [`ERROR_COLUMNS`].
    thesis: Vec<Option<String>>,
}

impl CellErrors {
    fn ours(&self) -> Vec<f64> {
        self.amp_pct.into_iter().chain(self.phase_deg).collect()
    }
}

/// The errors of every cell, by bearing × load.
fn cell_errors<'c>(
    cells: &'c Cells<'_>,
    refs: &References,
    conf: f64,
) -> Vec<(&'c str, &'c str, Vec<CellErrors>)> {
    let names = csv_names(&ERROR_COLUMNS);
    bearing_loads(cells)
        .into_iter()
        .map(|(b, l)| {
            let list = cells
                .of(b, l)
                .into_iter()
                .map(|(f, v)| {
                    let a = ci_of(amp_errs(v.iter()), conf);
                    let p = ci_of(phase_errs(v.iter()), conf);
                    let fs = format!("{f}");
                    CellErrors {
                        freq_rad_s: f,
                        n: a.map_or(0, |c| c.n),
                        amp_pct: ci_triplet(&a),
                        phase_deg: ci_triplet(&p),
                        coverage_pct: a.map_or(f64::NAN, |c| 100.0 * c.coverage),
                        thesis: refs.errors.lookup_all(&cell_keys(b, l, &fs), &names),
                    }
                })
                .collect();
            (b, l, list)
        })
        .collect()
}

/// Table `errors` (Tables 7 and 9, Appendix B).
fn errors_table(errors: &[(&str, &str, Vec<CellErrors>)]) -> Table {
    let mut cols = columns(
        vec![
            Column::csv_only("bearing"),
            Column::csv_only("load"),
            Column::new("freq_rad_s", "freq (rad/s)"),
            Column::new("n", "n"),
        ],
        &ERROR_COLUMNS,
    );
    cols.push(Column::csv_only("coverage_pct"));
    let mut t = Table::new(
        "Amplitude and phase errors (Tables 7 and 9, Appendix B)",
        cols,
    );
    for (b, l, list) in errors {
        let rows = list
            .iter()
            .map(|e| {
                let mut row = vec![
                    Cell::Text((*b).into()),
                    Cell::Text((*l).into()),
                    Cell::Key(e.freq_rad_s),
                    Cell::Count(e.n),
                ];
                row.extend(versus(&e.ours(), &e.thesis));
                row.push(Cell::Value(e.coverage_pct));
                row
            })
            .collect();
        t.sections.push(Section {
            heading: Some(format!("Bearing {b}, load {l}")),
            rows,
        });
    }
    t
}

/// Figure `errors-<bearing>-<load>.svg`: amplitude and phase errors against frequency.
fn errors_figure(b: &str, l: &str, list: &[CellErrors]) -> String {
    let freqs: Vec<f64> = list.iter().map(|e| e.freq_rad_s).collect();
    let th: Vec<Vec<f64>> = list.iter().map(|e| reference_values(&e.thesis)).collect();
    let amp: Vec<[f64; 3]> = list.iter().map(|e| e.amp_pct).collect();
    let phase: Vec<[f64; 3]> = list.iter().map(|e| e.phase_deg).collect();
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
    Grid::new(1, 2)
        .title(format!("Errors against frequency, bearing {b}, load {l}"))
        .cell(0, 0, fig("amplitude error", "%", &amp, 0))
        .cell(0, 1, fig("phase error", "deg", &phase, 3))
        .render()
}

/// Table `overall` (Table 10): the errors over all loads and frequencies of each bearing.
fn overall_table(rows: &[RunRow], cells: &Cells<'_>, refs: &References, conf: f64) -> Table {
    let mut t = Table::new(
        "All trials (Table 10)",
        columns(
            vec![Column::new("bearing", "bearing"), Column::new("n", "n")],
            &ERROR_COLUMNS,
        ),
    );
    let names = csv_names(&ERROR_COLUMNS);
    let mut section = Section::default();
    for b in &cells.bearings {
        let mine: Vec<&RunRow> = rows.iter().filter(|r| &r.key.bearing == b).collect();
        let a = ci_of(amp_errs(mine.iter()), conf);
        let p = ci_of(phase_errs(mine.iter()), conf);
        let theirs = refs.overall.lookup_all(&[("bearing", b.as_str())], &names);
        let ours: Vec<f64> = ci_triplet(&a).into_iter().chain(ci_triplet(&p)).collect();
        let mut row = vec![Cell::Text(b.clone()), Cell::Count(a.map_or(0, |c| c.n))];
        row.extend(versus(&ours, &theirs));
        section.rows.push(row);
    }
    t.sections.push(section);
    t
}

/// Figure `histograms-<bearing>.svg` (Figures 5.13–5.14).
fn histograms_figure(b: &str, rows: &[RunRow], bins: usize) -> String {
    let mine: Vec<&RunRow> = rows.iter().filter(|r| r.key.bearing == b).collect();
    let amps = amp_errs(mine.iter());
    let phases = phase_errs(mine.iter());
    let bins = bins.max(1);
    Grid::new(1, 2)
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
        .render()
}

/// Figure `error-vs-excitation-<bearing>.svg` (Figures 5.15–5.18): the cell medians and bounds
/// against the excitation amplitude, one series per load.
fn excitation_figure(b: &str, cells: &Cells<'_>, conf: f64) -> String {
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
        let bars = |xs: Vec<f64>, t: &[[f64; 3]]| {
            let col = |k: usize| t.iter().map(|x| x[k]).collect::<Vec<_>>();
            ErrorBars::new(format!("load {l}"), xs, col(0), col(1), col(2))
        };
        fa = fa.error_bars(bars(xs.clone(), &a));
        fp = fp.error_bars(bars(xs, &p));
    }
    Grid::new(1, 2)
        .title(format!(
            "Errors against excitation amplitude, bearing {b} (Figures 5.15–5.18)"
        ))
        .cell(0, 0, fa)
        .cell(0, 1, fp)
        .render()
}

/// Figure `failure-vs-force.svg` (Figures 5.19–5.20): the failure rate of each cell against the
/// cancellation force it needs.
fn failure_figure(cells: &Cells<'_>) -> String {
    let mut points: BTreeMap<&str, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for (b, l) in bearing_loads(cells) {
        for (_, v) in cells.of(b, l) {
            let c = convergence(v);
            let e = points.entry(b).or_default();
            e.0.push(c.force_n);
            e.1.push(c.failure);
        }
    }
    let mut ff = Figure::new(
        "Failure rate against required cancellation force (Figures 5.19–5.20)",
        640.0,
        420.0,
    )
    .x_axis(Axis::linear(
        "required cancellation force, median true force (N)",
    ))
    .y_axis(Axis::linear("failure (%)"));
    for (b, (xs, ys)) in points {
        ff = ff.scatter(Series::new(format!("bearing {b}"), xs, ys));
    }
    ff.render()
}

/// The loads the coefficient table pools: thesis §5.5, Table 11 ("Test Loads: Compensated,
/// 350 N"), whose Table 12 is over those two; a 50 N run is not in it.
pub const COEFFICIENT_LOADS: [&str; 2] = ["compensated", "350"];

/// Whether a run is in the coefficient table's pool ([`COEFFICIENT_LOADS`], a strong or weak
/// result).
pub fn in_coefficient_pool(r: &RunRow) -> bool {
    counted(r) && COEFFICIENT_LOADS.contains(&r.key.load.as_str())
}

/// The coefficient errors of one bearing and frequency, over the pooled loads.
struct CellCoefficients {
    freq_rad_s: f64,
    n: usize,
    /// Absolute stiffness error, lower, median and upper, in percent.
    stiffness_pct: [f64; 3],
    /// Absolute damping error, lower, median and upper, in percent.
    damping_pct: [f64; 3],
    /// The thesis's values of [`COEFFICIENT_COLUMNS`].
    thesis: Vec<Option<String>>,
}

/// The coefficient errors of every bearing and frequency, by bearing.
fn cell_coefficients<'c>(
    cells: &'c Cells<'_>,
    refs: &References,
    conf: f64,
) -> Vec<(&'c str, Vec<CellCoefficients>)> {
    let names = csv_names(&COEFFICIENT_COLUMNS);
    cells
        .bearings
        .iter()
        .map(|b| {
            let list = cells
                .of_freq(b)
                .into_iter()
                .map(|(fbits, v)| {
                    let f = f64::from_bits(fbits);
                    let good: Vec<&&RunRow> = v.iter().filter(|r| in_coefficient_pool(r)).collect();
                    let k = ci_of(
                        good.iter().map(|r| r.stiffness_err_pct.abs()).collect(),
                        conf,
                    );
                    let c = ci_of(good.iter().map(|r| r.damping_err_pct.abs()).collect(), conf);
                    let fs = format!("{f}");
                    let keys = [("bearing", b.as_str()), ("freq_rad_s", fs.as_str())];
                    CellCoefficients {
                        freq_rad_s: f,
                        n: k.map_or(0, |x| x.n),
                        stiffness_pct: ci_triplet(&k),
                        damping_pct: ci_triplet(&c),
                        thesis: refs.coefficients.lookup_all(&keys, &names),
                    }
                })
                .collect();
            (b.as_str(), list)
        })
        .collect()
}

/// Table `coefficients` (Table 12): stiffness and damping errors, the compensated and 350 N
/// loads pooled as the thesis did ([`COEFFICIENT_LOADS`]).
fn coefficients_table(coefficients: &[(&str, Vec<CellCoefficients>)]) -> Table {
    let mut t = Table::new(
        "Stiffness and damping errors (Table 12), compensated and 350 N loads pooled",
        columns(
            vec![
                Column::new("bearing", "bearing"),
                Column::new("freq_rad_s", "freq (rad/s)"),
                Column::new("n", "n"),
            ],
            &COEFFICIENT_COLUMNS,
        ),
    );
    let mut section = Section::default();
    for (b, list) in coefficients {
        for e in list {
            let ours: Vec<f64> = e.stiffness_pct.into_iter().chain(e.damping_pct).collect();
            let mut row = vec![
                Cell::Text((*b).into()),
                Cell::Key(e.freq_rad_s),
                Cell::Count(e.n),
            ];
            row.extend(versus(&ours, &e.thesis));
            section.rows.push(row);
        }
    }
    t.sections.push(section);
    t
}

/// A procedure's median off the thesis's by more than this factor either way is marked in the
/// `procedures` table (issue 16: each such cell is explained in the README).
pub const PROCEDURE_MARK_FACTOR: f64 = 3.0;

/// The median absolute amplitude (percent) and phase (degrees) errors of strong and weak runs,
/// and the failure share (percent) of all runs.
fn medians(v: &[&RunRow], conf: f64) -> [f64; 3] {
    let m = |x: Option<MedianCi>| x.map_or(f64::NAN, |c| c.median);
    let failures = v.iter().filter(|r| !counted(r)).count();
    [
        m(ci_of(amp_errs(v.iter()), conf)),
        m(ci_of(phase_errs(v.iter()), conf)),
        pct(failures, v.len()),
    ]
}

/// The thesis's figure, the thesis procedure's and ours with their ratios to the thesis's, and
/// the two failure shares: the cells of one `procedures` row after its keys.
fn procedure_cells(thesis: [f64; 2], under_thesis: [f64; 3], ours: [f64; 3]) -> Vec<Cell> {
    let mut row = Vec::new();
    for i in 0..2 {
        row.extend([
            Cell::Value(thesis[i]),
            Cell::Value(under_thesis[i]),
            Cell::Value(under_thesis[i] / thesis[i]),
            Cell::Value(ours[i]),
            Cell::Value(ours[i] / thesis[i]),
        ]);
    }
    row.extend([Cell::Value(under_thesis[2]), Cell::Value(ours[2])]);
    let ratio = under_thesis[0] / thesis[0];
    // A cell the thesis lacks (a NaN ratio) is not marked.
    let off = ratio.is_finite()
        && !(1.0 / PROCEDURE_MARK_FACTOR..=PROCEDURE_MARK_FACTOR).contains(&ratio);
    row.push(Cell::Text(if off { "yes" } else { "" }.into()));
    row
}

/// The runs of one bearing.
fn of_bearing<'r>(rows: &'r [RunRow], bearing: &str) -> Vec<&'r RunRow> {
    rows.iter().filter(|r| r.key.bearing == bearing).collect()
}

/// A number of a reference table (NaN where it has none).
fn reference_number(t: &RefTable, keys: &[(&str, &str)], column: &str) -> f64 {
    reference_values(&[t.lookup(keys, column)])[0]
}

/// Table `procedures` (issue 16): per cell and over all trials of a bearing, the thesis's
/// median amplitude and phase errors, ours under the thesis's procedure (the campaign `under`,
/// run with `procedure = "thesis"`) and ours under this campaign's procedure, each with its
/// ratio to the thesis's; the failure shares; and a mark where the thesis procedure's amplitude
/// median is off the thesis's by more than [`PROCEDURE_MARK_FACTOR`].
fn procedures_table(
    ours: (&[RunRow], &Cells<'_>),
    under: (&[RunRow], &Cells<'_>),
    refs: &References,
    conf: f64,
) -> Table {
    let mut cols = vec![
        Column::csv_only("bearing"),
        Column::csv_only("load"),
        Column::new("freq_rad_s", "freq (rad/s)"),
    ];
    for (q, unit) in [("amp", "%"), ("phase", "deg")] {
        let u = if unit == "%" { "pct" } else { "deg" };
        cols.extend([
            Column::new(
                &format!("thesis_{q}_median_{u}"),
                &format!("{q} thesis ({unit})"),
            ),
            Column::new(
                &format!("thesis_procedure_{q}_median_{u}"),
                &format!("{q} thesis proc. ({unit})"),
            ),
            Column::new(&format!("thesis_procedure_{q}_ratio"), "ratio"),
            Column::new(
                &format!("ours_{q}_median_{u}"),
                &format!("{q} ours ({unit})"),
            ),
            Column::new(&format!("ours_{q}_ratio"), "ratio"),
        ]);
    }
    cols.extend([
        Column::new("thesis_procedure_failure_pct", "fail. thesis proc. (%)"),
        Column::new("ours_failure_pct", "fail. ours (%)"),
        Column::new("off_3x", "off > 3×"),
    ]);
    let mut t = Table::new(
        "Thesis, thesis procedure and ours: median absolute errors (issue 16)",
        cols,
    );
    let (ours_rows, ours_cells) = ours;
    let (under_rows, under_cells) = under;
    for b in &ours_cells.bearings {
        let keys = [("bearing", b.as_str())];
        let thesis = [
            reference_number(&refs.overall, &keys, "amp_err_median_pct"),
            reference_number(&refs.overall, &keys, "phase_err_median_deg"),
        ];
        let mut row = vec![
            Cell::Text(b.clone()),
            Cell::Text("all".into()),
            Cell::Text("all".into()),
        ];
        row.extend(procedure_cells(
            thesis,
            medians(&of_bearing(under_rows, b), conf),
            medians(&of_bearing(ours_rows, b), conf),
        ));
        t.sections.push(Section {
            heading: Some(format!("Bearing {b}, all trials (Table 10)")),
            rows: vec![row],
        });
    }
    for (b, l) in bearing_loads(ours_cells) {
        let mut section = Section {
            heading: Some(format!("Bearing {b}, load {l}")),
            rows: Vec::new(),
        };
        for (f, v) in ours_cells.of(b, l) {
            let fs = format!("{f}");
            let keys = cell_keys(b, l, &fs);
            let thesis = [
                reference_number(&refs.errors, &keys, "amp_err_median_pct"),
                reference_number(&refs.errors, &keys, "phase_err_median_deg"),
            ];
            let key = (b.to_string(), l.to_string(), f.to_bits());
            let under_v: &[&RunRow] = under_cells.cells.get(&key).map_or(&[], |x| x);
            let mut row = vec![Cell::Text(b.into()), Cell::Text(l.into()), Cell::Key(f)];
            row.extend(procedure_cells(
                thesis,
                medians(under_v, conf),
                medians(v, conf),
            ));
            section.rows.push(row);
        }
        t.sections.push(section);
    }
    t
}

/// Coverage below this share, in percent, is noted in the `uncertainty` table (issue 12: the
/// true value must lie inside the 95 % interval in at least 90 % of a cell's runs).
const COVERAGE_NOTE_BELOW_PCT: f64 = 90.0;

/// Whether a signed error `err_pct` (in percent of the true value) lies inside a half-width
/// `u_pct` given in percent of the identified value `true·(1 + err/100)`.
fn relative_inside(err_pct: f64, u_pct: f64) -> bool {
    err_pct.abs() <= u_pct * (1.0 + err_pct / 100.0).abs()
}

/// Whether run `r`'s interval of quantity `i` (amplitude, phase, stiffness, damping) holds the
/// true value, with its half-width; `None` without an interval or a true value.
fn covers(r: &RunRow, i: usize) -> Option<(bool, f64)> {
    let u = &r.uncertainty;
    let finite = |e: f64| e.is_finite().then_some(e);
    match i {
        0 => u
            .amplitude_pct
            .zip(r.amp_err_pct)
            .map(|(u, e)| (relative_inside(e, u), u)),
        1 => u
            .phase_deg
            .zip(r.phase_err_deg)
            .map(|(u, e)| (e.abs() <= u, u)),
        2 => u
            .stiffness_pct
            .zip(finite(r.stiffness_err_pct))
            .map(|(u, e)| (relative_inside(e, u), u)),
        _ => u
            .damping_pct
            .zip(finite(r.damping_err_pct))
            .map(|(u, e)| (relative_inside(e, u), u)),
    }
}

/// One cell's coverage of its 95 % intervals: the share of runs whose true value lies inside,
/// for amplitude, phase, stiffness and damping, in percent, with the runs counted and the
/// median half-widths.
fn cell_coverage(v: &[&RunRow]) -> (usize, [f64; 4], [f64; 4]) {
    let good: Vec<&&RunRow> = v.iter().filter(|r| counted(r)).collect();
    let mut coverage = [f64::NAN; 4];
    let mut widths = [f64::NAN; 4];
    let mut n = 0;
    for i in 0..4 {
        let seen: Vec<(bool, f64)> = good.iter().filter_map(|r| covers(r, i)).collect();
        n = n.max(seen.len());
        coverage[i] = pct(seen.iter().filter(|(ok, _)| *ok).count(), seen.len());
        if !seen.is_empty() {
            widths[i] = median(&seen.iter().map(|(_, u)| *u).collect::<Vec<_>>());
        }
    }
    (n, coverage, widths)
}

/// Table `uncertainty`: per cell, how often the true value lies inside the run's 95 % interval
/// (coverage, over strong and weak runs with a true value), and the median half-widths; a note
/// names the quantities covered in fewer than 90 % of the runs.
fn uncertainty_table(cells: &Cells<'_>) -> Table {
    let mut t = Table::new(
        "Coverage of the 95 % intervals (issue 12): runs whose true value lies inside, in percent",
        key_columns("n")
            .into_iter()
            .chain([
                Column::new("amplitude_coverage_pct", "amplitude (%)"),
                Column::new("phase_coverage_pct", "phase (%)"),
                Column::new("stiffness_coverage_pct", "k (%)"),
                Column::new("damping_coverage_pct", "c (%)"),
                Column::new("median_u95_amplitude_pct", "± amplitude (%)"),
                Column::new("median_u95_phase_deg", "± phase (°)"),
                Column::new("median_u95_stiffness_pct", "± k (%)"),
                Column::new("median_u95_damping_pct", "± c (%)"),
                Column::new("note", "note"),
            ])
            .collect(),
    );
    let names = ["amplitude", "phase", "k", "c"];
    for (b, l) in bearing_loads(cells) {
        let rows = cells
            .of(b, l)
            .into_iter()
            .map(|(f, v)| {
                let (n, coverage, widths) = cell_coverage(v);
                let low: Vec<&str> = names
                    .iter()
                    .zip(coverage)
                    .filter(|(_, c)| *c < COVERAGE_NOTE_BELOW_PCT)
                    .map(|(name, _)| *name)
                    .collect();
                let note = if low.is_empty() {
                    String::new()
                } else {
                    format!("below 90 %: {}", low.join(", "))
                };
                let mut row = key_cells(b, l, f, n);
                row.extend(coverage.iter().chain(&widths).map(|x| Cell::Value(*x)));
                row.push(Cell::Text(note));
                row
            })
            .collect();
        t.sections.push(Section {
            heading: Some(format!("Bearing {b}, load {l}")),
            rows,
        });
    }
    t
}

/// Figure `coefficients-<bearing>.svg` (Figures 5.21–5.22).
fn coefficients_figure(b: &str, list: &[CellCoefficients]) -> String {
    let freqs: Vec<f64> = list.iter().map(|e| e.freq_rad_s).collect();
    let th: Vec<Vec<f64>> = list.iter().map(|e| reference_values(&e.thesis)).collect();
    let ks: Vec<[f64; 3]> = list.iter().map(|e| e.stiffness_pct).collect();
    let cs: Vec<[f64; 3]> = list.iter().map(|e| e.damping_pct).collect();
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
    Grid::new(1, 2)
        .title(format!(
            "Stiffness and damping identification, bearing {b} (Figures 5.21–5.22)"
        ))
        .cell(0, 0, fig("stiffness error", &ks, 0))
        .cell(0, 1, fig("damping error", &cs, 3))
        .render()
}

/// The run whose convergence to plot: the one asked for, else the first with the most stages.
fn convergence_run<'r>(rows: &'r [RunRow], opts: &ReportOptions) -> Option<&'r RunRow> {
    match &opts.convergence_run {
        Some(k) => rows.iter().find(|r| r.key.same(k)),
        None => {
            let most = rows.iter().map(|r| r.stages.len()).max().unwrap_or(0);
            rows.iter().find(|r| r.stages.len() == most)
        }
    }
}

/// Figure `convergence-run.svg`: the accelerometer amplitude per stage of one run.
fn convergence_run_figure(run: Option<&RunRow>) -> String {
    let fig = match run {
        None => Figure::new("Convergence of one run", 640.0, 420.0)
            .x_axis(Axis::linear("stage"))
            .y_axis(Axis::log("accelerometer amplitude |x| (m/s²)")),
        Some(r) => {
            let xs: Vec<f64> = (1..=r.stages.len()).map(|i| i as f64).collect();
            let ys: Vec<f64> = r.stages.iter().map(|(_, x, _)| *x).collect();
            Figure::new(format!("Convergence of run {}", r.key), 640.0, 420.0)
                .x_axis(Axis::linear("stage (uncontrolled, identify…, adapt…)"))
                .y_axis(Axis::log("accelerometer amplitude |x| (m/s²)"))
                .line(Series::new(
                    format!("run {} ({})", r.key, r.result.as_str()),
                    xs,
                    ys,
                ))
        }
    };
    fig.render()
}

/// The files written so far, in order.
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

    /// Writes `<name>.csv` and `<name>.md`, and returns the Markdown.
    fn table(&mut self, name: &str, table: &Table) -> Result<String, ReportError> {
        let csv_name = format!("{name}.csv");
        let csv = table.csv().map_err(|source| ReportError::Csv {
            path: self.dir.join(&csv_name),
            source,
        })?;
        self.write(&csv_name, &csv)?;
        let md = table.markdown();
        self.write(&format!("{name}.md"), &md)?;
        Ok(md)
    }

    /// The file names of the figures written so far.
    fn figures(&self) -> Vec<String> {
        self.paths
            .iter()
            .filter_map(|p| p.file_name().and_then(|n| n.to_str()))
            .filter(|n| n.ends_with(".svg"))
            .map(str::to_string)
            .collect()
    }
}

/// Writes every table and figure of the campaign in `dir` into `dir`, and returns the paths
/// written (see the module documentation).
pub fn report(dir: &Path, opts: &ReportOptions) -> Result<Vec<PathBuf>, ReportError> {
    let mut rows = read_runs(&dir.join("runs.csv"))?.rows;
    rows.sort_by(|a, b| a.key.canonical_cmp(&b.key));
    let refs = load_references(opts.reference_dir.as_deref())?;
    let cells = group(&rows);
    let conf = opts.confidence;
    let mut out = Written {
        dir: dir.to_path_buf(),
        paths: Vec::new(),
    };
    let mut sections = Vec::new();

    sections.push(out.table("convergence", &convergence_table(&cells, &refs))?);
    sections.push(out.table("compensation", &compensation_table(&cells, &refs))?);

    let errors = cell_errors(&cells, &refs, conf);
    for (b, l, list) in &errors {
        out.write(&format!("errors-{b}-{l}.svg"), &errors_figure(b, l, list))?;
    }
    sections.push(out.table("errors", &errors_table(&errors))?);

    for b in &cells.bearings {
        let bins = opts.histogram_bins;
        out.write(
            &format!("histograms-{b}.svg"),
            &histograms_figure(b, &rows, bins),
        )?;
        out.write(
            &format!("error-vs-excitation-{b}.svg"),
            &excitation_figure(b, &cells, conf),
        )?;
    }
    sections.push(out.table("overall", &overall_table(&rows, &cells, &refs, conf))?);

    out.write("failure-vs-force.svg", &failure_figure(&cells))?;

    let coefficients = cell_coefficients(&cells, &refs, conf);
    for (b, list) in &coefficients {
        out.write(
            &format!("coefficients-{b}.svg"),
            &coefficients_figure(b, list),
        )?;
    }
    sections.push(out.table("coefficients", &coefficients_table(&coefficients))?);
    sections.push(out.table("uncertainty", &uncertainty_table(&cells))?);
    if let Some(under_dir) = &opts.thesis_procedure_dir {
        let mut under_rows = read_runs(&under_dir.join("runs.csv"))?.rows;
        under_rows.sort_by(|a, b| a.key.canonical_cmp(&b.key));
        let under_cells = group(&under_rows);
        let table = procedures_table((&rows, &cells), (&under_rows, &under_cells), &refs, conf);
        sections.push(out.table("procedures", &table)?);
    }

    let run = convergence_run(&rows, opts);
    out.write("convergence-run.svg", &convergence_run_figure(run))?;

    // A partial merge says so on the report's first line (`campaign::PARTIAL_FILE`).
    let partial_path = dir.join(crate::campaign::PARTIAL_FILE);
    let title = match std::fs::read_to_string(&partial_path) {
        Ok(note) => format!(
            "# Campaign report: {}",
            note.lines().next().unwrap_or("partial")
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => "# Campaign report".to_string(),
        Err(source) => {
            return Err(ReportError::Io {
                path: partial_path,
                source,
            });
        }
    };
    let mut index = format!(
        "{title}\n\n{} runs from `runs.csv`. Every cell reads `ours / thesis`; the \
         thesis's values come from its Appendix B and Tables 6–10 and 12. Errors are absolute \
         values, over strong and weak runs; intervals are the {:.0} % confidence intervals of the \
         median by order statistics.\n\n",
        rows.len(),
        100.0 * conf
    );
    index.push_str(&sections.join("\n"));
    if let Some(r) = run {
        index.push_str(&format!(
            "\nThe convergence figure shows run `{}`.\n",
            r.key
        ));
    }
    index.push_str("\n## Figures\n\n");
    for name in out.figures() {
        index.push_str(&format!("- [{name}]({name})\n"));
    }
    out.write("report.md", &index)?;
    Ok(out.paths)
}
