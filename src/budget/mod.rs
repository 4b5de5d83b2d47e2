//! Error budgets (issue 16 item 2): each error source alone, over N seeds at each frequency, and
//! its contribution to the force amplitude and phase, stiffness and damping errors.
//!
//! A budget profile ([`profile`]) is a campaign profile plus a list of sources, each a partial
//! error (and rig) profile laid over an ideal base. [`run_budget`] runs every (source, bearing,
//! load, frequency, seed) on a fresh in-process rig ([`crate::in_process`]), in parallel on a
//! bounded pool. The run's seed is the campaign's [`run_seed`] of the budget seed and the run's
//! coordinates without the source, so every source sees the same seeds (common random numbers)
//! and nothing depends on the thread count or order. Every row runs the same test plan: a stop
//! figure the procedure takes from the error profile (the thesis's accelerometer noise floor) is
//! the `all` row's, the whole rig's, so that rows differ by their source, not by their stop rule. A run is scored as a campaign row
//! ([`RunRow::from_record`]): the force error against the rig's true force, and the stiffness and
//! damping the engine identified against the bearing's; the report's rule counts a run with a
//! failure result (or one that could not run) as failed, outside the statistics but in the
//! `failed` column.
//!
//! Files in `DIR` (`--out`): `budget.toml` (the profile's text, verbatim: a directory holds one
//! budget, run again in place), `budget.csv` and `budget.md` (per source × bearing × load ×
//! frequency: runs, failed, and for each of the force amplitude (%), force phase (deg),
//! stiffness (%) and damping (%) errors the signed mean, the median and the 95th percentile of
//! the absolute value), `budget.svg` (median absolute errors against frequency, a line per
//! source, log axes), `runs/<source>.csv` (every run, in the campaign's `runs.csv` format) and,
//! with a compensated load, `compensation-<bearing>.csv`.

pub mod profile;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use alc_engine::record::ResultClass;
use alc_sim::RigModel;
use alc_sim::profile::BearingConfig;
use rayon::prelude::*;

use profile::io_err;
pub use profile::{ALL, BudgetError, BudgetProfile, BudgetSource, NONE};

use crate::campaign::{Load, RunRow, error_chain, header, plan, run_seed, run_spec};
use crate::compensate::CompensationTable;
use crate::plot::{Axis, Figure, Grid, Series};
use crate::table::{Cell, Column, Section, Table};

/// Options of [`run_budget`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BudgetOptions {
    pub out_dir: PathBuf,
    /// Worker threads; `None` uses rayon's default (one per core).
    pub threads: Option<usize>,
    /// Seeds per cell instead of the profile's `runs_per_cell`.
    pub seeds: Option<u32>,
    /// Frequencies instead of the profile's.
    pub freqs_rad_s: Option<Vec<f64>>,
    /// Only these rows (by name, `none` and `all` included); `None`: every row.
    pub sources: Option<Vec<String>>,
    /// The test procedure instead of the profile's.
    pub procedure: Option<crate::procedure::ProcedureProfile>,
    /// The levitation's rejection of the test frequency instead of the profile's (every
    /// source's rig, and the ideal rig the compensation is made on).
    pub rejection: Option<alc_sim::profile::Rejection>,
}

/// The statistics of one error over a cell's counted runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Signed mean (the bias).
    pub bias: f64,
    /// Median of the absolute value.
    pub median_abs: f64,
    /// 95th percentile of the absolute value (nearest rank).
    pub p95_abs: f64,
}

impl ErrorStats {
    /// The statistics of the finite values; NaN when there are none.
    pub fn of(values: &[f64]) -> ErrorStats {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let mut abs: Vec<f64> = v.iter().map(|x| x.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let p95 = if abs.is_empty() {
            f64::NAN
        } else {
            // Nearest rank: the smallest value with at least 95 % of the values at or below it.
            let rank = (0.95 * abs.len() as f64).ceil() as usize;
            abs[rank.clamp(1, abs.len()) - 1]
        };
        ErrorStats {
            bias: if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            },
            median_abs: crate::stats::median(&abs),
            p95_abs: p95,
        }
    }
}

/// One row of the budget: a source in a cell.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetRow {
    pub source: String,
    pub bearing: String,
    pub load: String,
    pub freq_rad_s: f64,
    /// Runs planned.
    pub runs: usize,
    /// Runs with a failure result or that could not be carried out.
    pub failed: usize,
    /// Force amplitude error, in percent.
    pub amplitude_pct: ErrorStats,
    /// Force phase error, in degrees.
    pub phase_deg: ErrorStats,
    /// Stiffness (z) error, in percent.
    pub stiffness_pct: ErrorStats,
    /// Damping (z) error, in percent.
    pub damping_pct: ErrorStats,
}

/// What [`run_budget`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetSummary {
    pub dir: PathBuf,
    pub rows: Vec<BudgetRow>,
    /// Runs carried out (or tried).
    pub runs: usize,
    /// Runs that could not be carried out, with their error.
    pub errors: Vec<(String, String)>,
    /// Files written.
    pub files: Vec<PathBuf>,
    pub wall_s: f64,
}

/// The file that holds the profile's text in a budget directory.
pub const PROFILE_FILE: &str = "budget.toml";

/// Creates `dir`, or accepts it when it is empty or holds this budget (the same `budget.toml`),
/// by the campaign's one `--out` policy.
fn claim_dir(dir: &Path, profile: &BudgetProfile) -> Result<(), BudgetError> {
    let c = &profile.campaign;
    crate::campaign::claim_out_dir(dir, PROFILE_FILE, &c.text, &c.source, "budget", |_| false)
        .map_err(|e| BudgetError::OutDir(Box::new(e)))
}

/// The compensation table of a bearing, made on the nominal rig with ideal sensors (the load is
/// the same for every source, so that a row differs by its source alone), as a campaign makes
/// it: loaded from `DIR` when it covers every frequency, else computed and saved there.
fn compensation(
    dir: &Path,
    entry: &crate::campaign::BearingEntry,
    model: &Arc<RigModel>,
    profile: &crate::campaign::CampaignProfile,
) -> Result<Option<CompensationTable>, BudgetError> {
    match profile.compensation {
        Some(c) if profile.loads.contains(&Load::Compensated) => {
            crate::campaign::compensation_table(dir, entry, model, profile, &c)
                .map(Some)
                .map_err(|e| BudgetError::Compensation(Box::new(e)))
        }
        _ => Ok(None),
    }
}

/// One run's outcome: its row, or why it could not be carried out.
type Outcome = Result<RunRow, String>;

/// Runs a budget into `opts.out_dir` (see the module documentation).
pub fn run_budget(
    profile: &BudgetProfile,
    opts: &BudgetOptions,
) -> Result<BudgetSummary, BudgetError> {
    let t0 = Instant::now();
    let mut campaign = profile.campaign.clone();
    if let Some(n) = opts.seeds {
        campaign.runs_per_cell = n;
    }
    if let Some(f) = &opts.freqs_rad_s {
        campaign.freqs_rad_s = f.clone();
    }
    if let Some(p) = &opts.procedure {
        campaign.procedure = p.clone();
    }
    // Every source's rig with the rejection asked for, if any.
    let with_rejection = |s: &BudgetSource| {
        let mut s = s.clone();
        if let Some(r) = opts.rejection {
            s.rig.control.rejection = r;
        }
        s
    };
    let all: Vec<BudgetSource> = profile.sources.iter().map(with_rejection).collect();
    let sources: Vec<&BudgetSource> = match &opts.sources {
        None => all.iter().collect(),
        Some(names) => {
            let mut v = Vec::new();
            for n in names {
                let s = all.iter().find(|s| &s.name == n).ok_or_else(|| {
                    let known: Vec<&str> =
                        profile.sources.iter().map(|s| s.name.as_str()).collect();
                    BudgetError::Mismatch {
                        path: campaign.source.clone(),
                        reason: format!(
                            "no source '{n}'; the budget's rows are: {}",
                            known.join(", ")
                        ),
                    }
                })?;
                v.push(s);
            }
            v
        }
    };
    let dir = &opts.out_dir;
    claim_dir(dir, profile)?;
    let bearings: Vec<BearingConfig> = campaign
        .bearings
        .iter()
        .map(|b| {
            BearingConfig::load(&b.profile).map_err(|source| BudgetError::Rig {
                path: b.profile.clone(),
                source,
            })
        })
        .collect::<Result<_, _>>()?;
    // One model per (source, bearing), shared by its runs. One test plan for every row: a
    // procedure's stop figure (the thesis's accelerometer noise floor) is that of the whole
    // rig, the `all` row, so that rows differ by their source and not by their stop rule.
    let mut models: Vec<Vec<Arc<RigModel>>> = Vec::new();
    let plan_of_rig = campaign.procedure.test_plan(
        profile.sources.last().map(|s| &s.errors),
        campaign.strong_max_amplitude_pct,
    );
    for s in &sources {
        let mut row = Vec::new();
        for (b, entry) in campaign.bearings.iter().enumerate() {
            let model = RigModel::new(s.rig.clone(), bearings[b].clone(), Some(s.errors.clone()))
                .map_err(|source| BudgetError::Model {
                name: s.name.clone(),
                bearing: entry.name.clone(),
                source,
            })?;
            row.push(Arc::new(model));
        }
        models.push(row);
    }
    let pool = crate::campaign::worker_pool(opts.threads)
        .map_err(|e| BudgetError::Threads(Box::new(e)))?;
    let runs = plan(&campaign);
    let outcomes: Vec<Vec<Outcome>> = pool.install(|| -> Result<_, BudgetError> {
        // The compensated load, made on the ideal rig of each bearing.
        let mut tables = Vec::new();
        for (b, entry) in campaign.bearings.iter().enumerate() {
            let base = RigModel::new(
                all[0].rig.clone(),
                bearings[b].clone(),
                Some(all[0].errors.clone()),
            )
            .map_err(|source| BudgetError::Model {
                name: NONE.into(),
                bearing: entry.name.clone(),
                source,
            })?;
            tables.push(compensation(dir, entry, &Arc::new(base), &campaign)?);
        }
        let jobs: Vec<(usize, &crate::campaign::PlannedRun)> = (0..sources.len())
            .flat_map(|s| runs.iter().map(move |r| (s, r)))
            .collect();
        let flat: Vec<Outcome> = jobs
            .par_iter()
            // One run a job, as in a campaign (see `campaign::run`).
            .with_max_len(1)
            .map(|(s, p)| {
                let model = &models[*s][p.bearing];
                let spec = run_spec(&campaign, p, &tables, true);
                let seed = run_seed(campaign.seed, &p.key);
                let record = crate::in_process::run_identification(model, &spec, &plan_of_rig)
                    .map_err(|e| format!("{}/{}: {}", sources[*s].name, p.key, error_chain(&e)))?;
                Ok(RunRow::from_record(
                    p.key.clone(),
                    seed,
                    sources[*s].errors.sample(seed),
                    spec.excitation_n,
                    campaign.excitation_phase_deg,
                    campaign.static_n,
                    &record,
                    model.bearing.kzz_n_m(),
                    model.bearing.czz_n_s_m(),
                ))
            })
            .collect();
        let mut by_source: Vec<Vec<Outcome>> = vec![Vec::new(); sources.len()];
        for ((s, _), o) in jobs.iter().zip(flat) {
            by_source[*s].push(o);
        }
        Ok(by_source)
    })?;
    let mut files = Vec::new();
    // This budget's directory (claimed above): the runs of an earlier invocation, perhaps of
    // other rows, go, so that `runs/` holds what `budget.csv` was made of.
    let runs_dir = dir.join("runs");
    if runs_dir.exists() {
        std::fs::remove_dir_all(&runs_dir).map_err(io_err(&runs_dir))?;
    }
    std::fs::create_dir_all(&runs_dir).map_err(io_err(&runs_dir))?;
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    for (s, outs) in sources.iter().zip(&outcomes) {
        let path = runs_dir.join(format!("{}.csv", s.name));
        let mut text = header() + "\n";
        for o in outs {
            match o {
                Ok(r) => {
                    let line = r.to_line().map_err(|source| BudgetError::Csv {
                        path: path.clone(),
                        source,
                    })?;
                    text.push_str(&line);
                    text.push('\n');
                }
                Err(e) => errors.push((s.name.clone(), e.clone())),
            }
        }
        std::fs::write(&path, text).map_err(io_err(&path))?;
        rows.extend(cell_rows(&s.name, &runs, outs));
    }
    files.push(runs_dir);
    // The title says what the rows were run under.
    let title = format!(
        "{}, procedure {}, {} levitation",
        campaign.name,
        campaign.procedure.name,
        all[0].rig.control.rejection.name()
    );
    let table = budget_table(&title, &rows);
    for (name, content) in [
        (
            "budget.csv",
            table.csv().map_err(|source| BudgetError::Csv {
                path: dir.join("budget.csv"),
                source,
            })?,
        ),
        ("budget.md", table.markdown()),
        ("budget.svg", budget_figure(&title, &rows)),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, content).map_err(io_err(&path))?;
        files.push(path);
    }
    Ok(BudgetSummary {
        dir: dir.clone(),
        rows,
        runs: sources.len() * runs.len(),
        errors,
        files,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The rows of one source: its runs grouped by cell, in the plan's order.
fn cell_rows(
    source: &str,
    runs: &[crate::campaign::PlannedRun],
    outs: &[Outcome],
) -> Vec<BudgetRow> {
    let mut rows: Vec<BudgetRow> = Vec::new();
    let mut start = 0;
    while start < runs.len() {
        let k = &runs[start].key;
        let end = start
            + runs[start..]
                .iter()
                .take_while(|p| {
                    p.key.bearing == k.bearing
                        && p.key.load == k.load
                        && p.key.freq_rad_s == k.freq_rad_s
                })
                .count();
        let counted: Vec<&RunRow> = outs[start..end]
            .iter()
            .filter_map(|o| o.as_ref().ok())
            .filter(|r| r.result != ResultClass::Failure)
            .collect();
        let stats = |f: &dyn Fn(&RunRow) -> f64| {
            ErrorStats::of(&counted.iter().map(|r| f(r)).collect::<Vec<_>>())
        };
        rows.push(BudgetRow {
            source: source.to_string(),
            bearing: k.bearing.clone(),
            load: k.load.clone(),
            freq_rad_s: k.freq_rad_s,
            runs: end - start,
            failed: end - start - counted.len(),
            amplitude_pct: stats(&|r| r.amp_err_pct.unwrap_or(f64::NAN)),
            phase_deg: stats(&|r| r.phase_err_deg.unwrap_or(f64::NAN)),
            stiffness_pct: stats(&|r| r.stiffness_err_pct),
            damping_pct: stats(&|r| r.damping_err_pct),
        });
        start = end;
    }
    rows
}

/// The quantities of a row, with their CSV stem and Markdown name: the force amplitude error
/// in percent, its phase error in degrees, the stiffness and damping errors in percent.
const QUANTITIES: [(&str, &str, &str); 4] = [
    ("amplitude_pct", "F %", "force amplitude error (%)"),
    ("phase_deg", "φ °", "force phase error (deg)"),
    ("stiffness_pct", "k %", "stiffness error (%)"),
    ("damping_pct", "c %", "damping error (%)"),
];

fn quantities(r: &BudgetRow) -> [ErrorStats; 4] {
    [r.amplitude_pct, r.phase_deg, r.stiffness_pct, r.damping_pct]
}

/// The budget table: a section per bearing and load, a row per source and frequency.
pub fn budget_table(name: &str, rows: &[BudgetRow]) -> Table {
    let mut columns = vec![
        Column::new("source", "source"),
        Column::csv_only("bearing"),
        Column::csv_only("load"),
        Column::new("freq_rad_s", "ω (rad/s)"),
        Column::new("runs", "runs"),
        Column::new("failed", "failed"),
    ];
    for (stem, md, _) in QUANTITIES {
        columns.push(Column::new(&format!("{stem}_bias"), &format!("{md} bias")));
        columns.push(Column::new(
            &format!("{stem}_median_abs"),
            &format!("{md} med |e|"),
        ));
        columns.push(Column::new(
            &format!("{stem}_p95_abs"),
            &format!("{md} p95 |e|"),
        ));
    }
    let mut table = Table::new(format!("Error budget '{name}'"), columns);
    for (b, l) in groups(rows) {
        let mut section = Section {
            heading: Some(format!("bearing {b}, load {l}")),
            rows: Vec::new(),
        };
        for r in rows.iter().filter(|r| r.bearing == b && r.load == l) {
            let mut cells = vec![
                Cell::Text(r.source.clone()),
                Cell::Text(r.bearing.clone()),
                Cell::Text(r.load.clone()),
                Cell::Key(r.freq_rad_s),
                Cell::Count(r.runs),
                Cell::Count(r.failed),
            ];
            for q in quantities(r) {
                cells.extend([q.bias, q.median_abs, q.p95_abs].map(Cell::Value));
            }
            section.rows.push(cells);
        }
        table.sections.push(section);
    }
    table
}

/// The (bearing, load) pairs of the rows, in first-seen order.
fn groups(rows: &[BudgetRow]) -> Vec<(String, String)> {
    let mut g: Vec<(String, String)> = Vec::new();
    for r in rows {
        let k = (r.bearing.clone(), r.load.clone());
        if !g.contains(&k) {
            g.push(k);
        }
    }
    g
}

/// Median absolute errors against frequency, a line per source, log axes: a row of four
/// panels (force amplitude, force phase, k, c) per bearing and load.
pub fn budget_figure(name: &str, rows: &[BudgetRow]) -> String {
    let mut grid = Grid::new(1, QUANTITIES.len()).title(format!(
        "Error budget '{name}': median |error| of each source alone"
    ));
    for (g, (b, l)) in groups(rows).iter().enumerate() {
        for (q, (_, _, long)) in QUANTITIES.iter().enumerate() {
            let mut fig = Figure::new(format!("{long}, {b}, load {l}"), 520.0, 380.0)
                .x_axis(Axis::log("frequency (rad/s)"))
                .y_axis(Axis::log(format!("median |{long}|")));
            let mut names: Vec<&str> = Vec::new();
            for r in rows.iter().filter(|r| &r.bearing == b && &r.load == l) {
                if !names.contains(&r.source.as_str()) {
                    names.push(&r.source);
                }
            }
            for n in names {
                let (xs, ys): (Vec<f64>, Vec<f64>) = rows
                    .iter()
                    .filter(|r| &r.bearing == b && &r.load == l && r.source == n)
                    .map(|r| (r.freq_rad_s, quantities(r)[q].median_abs))
                    .unzip();
                fig = fig.line(Series::new(n, xs, ys));
            }
            grid = grid.cell(g, q, fig);
        }
    }
    grid.render()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_statistics_are_the_signed_mean_and_the_absolute_median_and_95th_percentile() {
        let v: Vec<f64> = (1..=20)
            .map(|i| if i % 2 == 0 { i as f64 } else { -(i as f64) })
            .collect();
        let s = ErrorStats::of(&v);
        assert_eq!(s.bias, 0.5);
        assert_eq!(s.median_abs, 10.5);
        // Nearest rank: ceil(0.95 × 20) = 19th of 1..20.
        assert_eq!(s.p95_abs, 19.0);
        let s = ErrorStats::of(&[f64::NAN, 2.0]);
        assert_eq!((s.bias, s.median_abs, s.p95_abs), (2.0, 2.0, 2.0));
        assert!(ErrorStats::of(&[]).bias.is_nan());
    }

    #[test]
    fn an_overlay_merges_tables_key_by_key_and_replaces_values() {
        let mut base: toml::Table = toml::from_str("a = 1\n[t]\nx = 1\ny = [1, 2]\n").unwrap();
        let over: toml::Table = toml::from_str("[t]\ny = [3, 4]\nz = 'new'\n").unwrap();
        profile::deep_merge(&mut base, &over);
        let want: toml::Table =
            toml::from_str("a = 1\n[t]\nx = 1\ny = [3, 4]\nz = 'new'\n").unwrap();
        assert_eq!(base, want);
    }
}
