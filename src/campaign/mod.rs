//! Monte Carlo campaigns: many identification runs over bearings × loads × frequencies × run
//! index, run in parallel, appended to `runs.csv` as they finish, resumable, shardable and
//! mergeable (thesis §4.6.2 and §5, DESIGN §6, issue 4).
//!
//! A *cell* is bearing × load × frequency; a *run* is a cell and a run index. The **global
//! enumeration** orders runs by bearing (profile order), load (compensated first, then the fixed
//! amplitudes in profile order), frequency (profile order) and run index; its position is the
//! run's global index.
//!
//! Determinism contract (STYLE 20): the seed of a run is [`run_seed`], a hash of the campaign
//! seed and the run's coordinates alone, so results do not depend on the thread count, the
//! order of completion or the sharding. The error values of a run are `ErrorModel::sample(seed)`
//! from the campaign's error model, computed here and written into the row; the runner receives
//! the same seed in `RunSpec::error_seed`.
//!
//! Files in a campaign directory `DIR`:
//! - `campaign.toml`: the profile's text, verbatim. A resumed or merged campaign must match it.
//! - `runs.csv`: one row per finished run, in completion order (format in [`rows`]). Each row is
//!   written with one `write` call and the file is unbuffered, so a killed process leaves at
//!   most a truncated last line; the next start detects it (no line end), cuts it off and runs
//!   that run again. Runs already in the file are skipped.
//! - `compensation-<bearing>.csv`: the force-frequency table of the compensated load, computed
//!   once per campaign directory (or loaded if present), see [`crate::compensate`].
//! - `SHARD`: only in a shard's directory, `K/N`: the shard it holds (a merge names the missing
//!   shards from it; a directory holds one shard).
//! - `runs/<key>.json` and `series/<key>.csv`: only for the runs asked for in
//!   [`CampaignOptions::record_series`]: the full run record, and whatever time series the runner
//!   writes to [`RunRequest::series_path`].
//!
//! Sharding: `--shard K/N` runs the runs whose global index `i` has `i mod N = K − 1`
//! (interleaved, so every shard gets a fair share of slow and fast cells); `--shard slurm` takes
//! K and N from a Slurm array task's environment ([`Shard::from_slurm`]; `slurm/` has the
//! `sbatch` scripts). [`merge`] joins the
//! shards' directories, and [`canonical_runs_csv`] sorts a `runs.csv` by coordinates, so that a
//! campaign run on one thread, on many, or in shards compares byte for byte.
//!
//! This module does not identify anything: the runner closure does (in the product it is
//! `run::run_identification`). It knows nothing of terminals beyond a plain-text progress line.

pub mod profile;
pub mod rows;

use std::collections::HashSet;
use std::fs::{File, OpenOptions};
use std::io::{IsTerminal, Write};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use alc_plant::ErrorValues;
use alc_sim::RigModel;
use rayon::prelude::*;

pub use profile::{BearingEntry, CampaignProfile, CompensationSettings, Load, TomlError};
pub use rows::{RowError, RunKey, RunRow, header, header_fields};

use crate::compensate::{CompensateError, CompensateOptions, CompensationTable, compensate};
use crate::table::csv_reader;
use alc_engine::record::{RunRecord, RunSpec};

/// Why a campaign cannot run, resume or merge.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{}: cannot read or write", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a valid campaign profile", path.display())]
    Parse {
        path: PathBuf,
        #[source]
        source: TomlError,
    },
    #[error("{}: key '{key}': {reason}", path.display())]
    Profile {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error("{}: key 'procedure'", path.display())]
    Procedure {
        path: PathBuf,
        #[source]
        source: Box<crate::procedure::ProcedureError>,
    },
    #[error("{}, line 1: header '{found}…' is not this version's runs.csv header", path.display())]
    Header { path: PathBuf, found: String },
    #[error("{}, line {line}", path.display())]
    Row {
        path: PathBuf,
        line: usize,
        #[source]
        source: RowError,
    },
    #[error("{}: cannot read or write the CSV", path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error("{}: {reason}", path.display())]
    Mismatch { path: PathBuf, reason: String },
    #[error("shard '{value}': {reason}")]
    Shard { value: String, reason: String },
    #[error("--shard slurm: {var} {reason}")]
    SlurmEnv { var: &'static str, reason: String },
    #[error("bearing '{bearing}': cannot build the rig model")]
    Model {
        bearing: String,
        #[source]
        source: alc_sim::SimError,
    },
    #[error("bearing '{bearing}': cannot make the compensation table")]
    Compensation {
        bearing: String,
        #[source]
        source: CompensateError,
    },
    #[error("cannot start '{threads}' worker threads")]
    Threads {
        threads: usize,
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
}

/// The error of one run, as the runner returns it: any error that can cross threads (in the
/// product an `alc::in_process::InProcessError` or a series write error), its chain kept.
pub type RunnerError = Box<dyn std::error::Error + Send + Sync>;

/// An error and its sources, `: `-separated, each once (the seam's one helper).
pub use alc_plant::error_chain;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CampaignError + '_ {
    move |source| CampaignError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The seed of a run: FNV-1a (64 bit) over the bytes of the campaign seed (little endian), the
/// bearing name, a 0 byte, the load label, a 0 byte, the frequency's IEEE-754 bits (little
/// endian) and the run index (u32, little endian), then the SplitMix64 finalizer to spread the
/// bits. It depends on nothing else, and is stable across platforms and versions.
pub fn run_seed(campaign_seed: u64, key: &RunKey) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(&campaign_seed.to_le_bytes());
    eat(key.bearing.as_bytes());
    eat(&[0]);
    eat(key.load.as_bytes());
    eat(&[0]);
    eat(&key.freq_rad_s.to_bits().to_le_bytes());
    eat(&key.run.to_le_bytes());
    let mut z = h.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// One slice of a campaign: shard `index` (from 1) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `K/N` with `1 ≤ K ≤ N`.
    pub fn parse(text: &str) -> Result<Shard, CampaignError> {
        let bad = |reason: &str| CampaignError::Shard {
            value: text.to_string(),
            reason: reason.to_string(),
        };
        let (k, n) = text
            .split_once('/')
            .ok_or_else(|| bad("must be K/N, e.g. 2/8"))?;
        let k: usize = k
            .trim()
            .parse()
            .map_err(|_| bad("K is not a whole number"))?;
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| bad("N is not a whole number"))?;
        if n == 0 || k == 0 || k > n {
            return Err(bad("needs 1 <= K <= N"));
        }
        Ok(Shard { index: k, count: n })
    }

    /// The shard of a Slurm array task: `--shard slurm`. Reads `SLURM_ARRAY_TASK_ID`,
    /// `SLURM_ARRAY_TASK_COUNT`, `SLURM_ARRAY_TASK_MIN` and (if set) `SLURM_ARRAY_TASK_STEP`
    /// through `var`, so that task ids `MIN, MIN+STEP, …` become shards `1/N, 2/N, …` with
    /// `N = COUNT`. An array with gaps (`--array=0,2,5`) has no such numbering and is refused,
    /// as is any variable missing or not a whole number.
    pub fn from_slurm(var: impl Fn(&str) -> Option<String>) -> Result<Shard, CampaignError> {
        let get = |name: &'static str| -> Result<usize, CampaignError> {
            let text = var(name).ok_or(CampaignError::SlurmEnv {
                var: name,
                reason: "is not set; run inside an `sbatch --array` job, or give --shard K/N"
                    .into(),
            })?;
            text.trim().parse().map_err(|_| CampaignError::SlurmEnv {
                var: name,
                reason: format!("'{text}' is not a whole number"),
            })
        };
        let id = get("SLURM_ARRAY_TASK_ID")?;
        let count = get("SLURM_ARRAY_TASK_COUNT")?;
        let min = get("SLURM_ARRAY_TASK_MIN")?;
        let optional = |name: &'static str| var(name).map(|_| get(name)).transpose();
        let step = optional("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1);
        if let Some(max) = optional("SLURM_ARRAY_TASK_MAX")?
            && (step == 0 || max < min || (max - min) / step + 1 != count)
        {
            return Err(CampaignError::SlurmEnv {
                var: "SLURM_ARRAY_TASK_COUNT",
                reason: format!(
                    "'{count}' tasks do not fill {min}-{max}:{step}; \
                     submit a contiguous array such as --array=1-{count}"
                ),
            });
        }
        if step == 0 || count == 0 || id < min || (id - min) % step != 0 {
            return Err(CampaignError::SlurmEnv {
                var: "SLURM_ARRAY_TASK_ID",
                reason: format!("'{id}' is not in the array {min}..:{step} of {count} tasks"),
            });
        }
        let index = (id - min) / step + 1;
        if index > count {
            return Err(CampaignError::SlurmEnv {
                var: "SLURM_ARRAY_TASK_ID",
                reason: format!("'{id}' is past the array's {count} tasks from {min}"),
            });
        }
        Ok(Shard { index, count })
    }

    /// `--shard`: `slurm` (see [`Shard::from_slurm`], from the process environment) or `K/N`.
    pub fn from_arg(text: &str) -> Result<Shard, CampaignError> {
        if text == "slurm" {
            Shard::from_slurm(|name| std::env::var(name).ok())
        } else {
            Shard::parse(text)
        }
    }

    /// Whether the run of global index `global_index` belongs to this shard.
    pub fn contains(&self, global_index: usize) -> bool {
        global_index % self.count == self.index - 1
    }
}

/// One run of the global enumeration.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    /// Position in the global enumeration, from 0.
    pub index: usize,
    /// Index of the bearing in the profile.
    pub bearing: usize,
    pub load: Load,
    pub key: RunKey,
}

/// The global enumeration of a campaign's runs (see the module documentation).
pub fn plan(profile: &CampaignProfile) -> Vec<PlannedRun> {
    let mut out = Vec::with_capacity(profile.total_runs());
    for (b, bearing) in profile.bearings.iter().enumerate() {
        for load in &profile.loads {
            for f in &profile.freqs_rad_s {
                for run in 0..profile.runs_per_cell {
                    out.push(PlannedRun {
                        index: out.len(),
                        bearing: b,
                        load: *load,
                        key: RunKey {
                            bearing: bearing.name.clone(),
                            load: load.label(),
                            freq_rad_s: *f,
                            run,
                        },
                    });
                }
            }
        }
    }
    out
}

/// When to draw the progress line on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Progress {
    /// Only when stderr is a terminal.
    #[default]
    Auto,
    Always,
    Never,
}

/// Options of [`run_campaign`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CampaignOptions {
    /// The campaign directory (created if missing; resumed if it holds runs).
    pub out_dir: PathBuf,
    /// Worker threads; `None` uses rayon's default (one per core).
    pub threads: Option<usize>,
    /// Run only this slice.
    pub shard: Option<Shard>,
    pub progress: Progress,
    /// Runs whose full record and time series to keep.
    pub record_series: Vec<RunKey>,
}

/// What the runner closure is asked to do for one run.
#[derive(Debug, Clone)]
pub struct RunRequest {
    pub key: RunKey,
    /// The run as `run::run_identification` takes it; `error_seed` is the run's seed.
    pub spec: RunSpec,
    /// The error values `ErrorModel::sample(seed)` gives (what the row records).
    pub errors: ErrorValues,
    /// The rig model of the run's bearing, shared by all runs of that bearing.
    pub model: Arc<RigModel>,
    /// Whether this run's full time series is wanted.
    pub record_series: bool,
    /// Where to write the time series when `record_series` is set (`DIR/series/<key>.csv`).
    pub series_path: PathBuf,
}

/// What [`run_campaign`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignSummary {
    pub dir: PathBuf,
    /// Runs of the campaign (or of the shard).
    pub planned: usize,
    /// Runs found finished in `runs.csv` at the start.
    pub already_done: usize,
    /// Runs finished now.
    pub ran: usize,
    /// Whether a truncated last line was found and dropped.
    pub dropped_truncated_line: bool,
    /// Runs whose runner returned an error or panicked (not written; a restart retries them).
    pub failed: Vec<(RunKey, String)>,
    /// Compensated points whose target could not be reached within the shaker's rating.
    pub unreachable: Vec<(String, crate::compensate::CompensationPoint)>,
    /// Wall time of this invocation, in seconds.
    pub wall_s: f64,
}

/// The contents of a `runs.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunsFile {
    pub rows: Vec<RunRow>,
    /// Byte length of the complete lines (what stays when a truncated line is cut off).
    pub valid_len: u64,
    /// Whether the last line had no line end and was dropped.
    pub truncated: bool,
}

/// Reads a `runs.csv`: checks the header, parses every complete line, and drops a last line
/// without a line end (a run killed mid-write).
pub fn read_runs(path: &Path) -> Result<RunsFile, CampaignError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    parse_runs(&text, path)
}

fn parse_runs(text: &str, path: &Path) -> Result<RunsFile, CampaignError> {
    let (complete, truncated) = match text.rfind('\n') {
        Some(end) => (&text[..=end], end + 1 < text.len()),
        None => ("", !text.is_empty()),
    };
    match complete.lines().next() {
        None => {
            return Ok(RunsFile {
                rows: Vec::new(),
                valid_len: 0,
                truncated,
            });
        }
        Some(h) if h == header() => {}
        Some(h) => {
            return Err(CampaignError::Header {
                path: path.to_path_buf(),
                found: h.chars().take(60).collect(),
            });
        }
    }
    let mut reader = csv_reader().from_reader(complete.as_bytes());
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|source| CampaignError::Csv {
            path: path.to_path_buf(),
            source,
        })?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let fields: Vec<&str> = record.iter().collect();
        rows.push(
            RunRow::from_fields(&fields).map_err(|source| CampaignError::Row {
                path: path.to_path_buf(),
                line,
                source,
            })?,
        );
    }
    Ok(RunsFile {
        rows,
        valid_len: complete.len() as u64,
        truncated,
    })
}

/// The canonical form of a `runs.csv`: the header and the complete rows sorted by coordinates
/// ([`RunKey::canonical_cmp`]), each line ending in `\n`.
pub fn canonical_runs_csv(path: &Path) -> Result<String, CampaignError> {
    let mut f = read_runs(path)?;
    f.rows.sort_by(|a, b| a.key.canonical_cmp(&b.key));
    render_runs(&f.rows, path)
}

/// A `runs.csv` of `rows` in their order; `path` names it in messages.
fn render_runs(rows: &[RunRow], path: &Path) -> Result<String, CampaignError> {
    let mut s = header();
    s.push('\n');
    for r in rows {
        s.push_str(&r.to_line().map_err(|source| CampaignError::Csv {
            path: path.to_path_buf(),
            source,
        })?);
        s.push('\n');
    }
    Ok(s)
}

type KeyId = (String, String, u64, u32);

fn key_id(k: &RunKey) -> KeyId {
    (
        k.bearing.clone(),
        k.load.clone(),
        k.freq_rad_s.to_bits(),
        k.run,
    )
}

/// The progress line: `\r[####......] 1234/13500  9.1 %  52.3 runs/s  eta 3m 54s`.
struct ProgressLine {
    enabled: bool,
    total: usize,
    done: usize,
    start: Instant,
    last: Option<Instant>,
}

fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h {:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m {:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

impl ProgressLine {
    fn tick(&mut self) {
        self.done += 1;
        if !self.enabled {
            return;
        }
        let now = Instant::now();
        let due = self
            .last
            .is_none_or(|t| now.duration_since(t).as_secs_f64() >= 0.2);
        if !due && self.done < self.total {
            return;
        }
        self.last = Some(now);
        let elapsed = now.duration_since(self.start).as_secs_f64();
        let rate = self.done as f64 / elapsed.max(1e-9);
        let eta = (self.total - self.done.min(self.total)) as f64 / rate.max(1e-9);
        let frac = self.done as f64 / self.total.max(1) as f64;
        let width = 30;
        let filled = ((frac * width as f64).round() as usize).min(width);
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        let mut err = std::io::stderr().lock();
        let _ = write!(
            err,
            "\r[{bar}] {}/{} {:5.1} % {:7.1} runs/s eta {:>8}",
            self.done,
            self.total,
            100.0 * frac,
            rate,
            fmt_duration(eta)
        );
        if self.done >= self.total {
            let _ = writeln!(err);
        }
        let _ = err.flush();
    }
}

struct Writer {
    file: File,
    path: PathBuf,
    progress: ProgressLine,
    error: Option<CampaignError>,
}

/// Runs a campaign into `opts.out_dir`, resuming what is there (see the module documentation).
///
/// The runner is called once per run not yet in `runs.csv`, from several threads. A runner
/// error or panic is counted in [`CampaignSummary::failed`] and the run is not written, so a
/// restart tries it again. At the end the wall time is printed on stderr. The report is not
/// this module's: the caller writes it from the directory afterwards (`crate::report`).
pub fn run_campaign<F>(
    profile: &CampaignProfile,
    opts: &CampaignOptions,
    runner: F,
) -> Result<CampaignSummary, CampaignError>
where
    F: Fn(&RunRequest) -> Result<RunRecord, RunnerError> + Sync,
{
    let t0 = Instant::now();
    let dir = &opts.out_dir;
    // The same campaign, or none yet; a campaign may be given its compensation tables ahead.
    claim_out_dir(
        dir,
        "campaign.toml",
        &profile.text,
        &profile.source,
        "campaign",
        |name| name.starts_with("compensation-") && name.ends_with(".csv"),
    )?;
    if let Some(shard) = opts.shard {
        mark_shard(dir, shard)?;
    }
    // Models: one per bearing, shared by its runs.
    let mut models = Vec::new();
    for b in &profile.bearings {
        let model = profile.model(b).map_err(|source| CampaignError::Model {
            bearing: b.name.clone(),
            source,
        })?;
        models.push(model);
    }
    // What is done already.
    let runs_path = dir.join("runs.csv");
    let all = plan(profile);
    let (done, dropped) = if runs_path.exists() {
        let f = read_runs(&runs_path)?;
        if f.truncated || f.valid_len == 0 {
            let file = OpenOptions::new()
                .write(true)
                .open(&runs_path)
                .map_err(io_err(&runs_path))?;
            file.set_len(f.valid_len).map_err(io_err(&runs_path))?;
        }
        let planned: HashSet<KeyId> = all.iter().map(|p| key_id(&p.key)).collect();
        let mut done = HashSet::new();
        for r in &f.rows {
            let id = key_id(&r.key);
            if !planned.contains(&id) || r.seed != run_seed(profile.seed, &r.key) {
                return Err(CampaignError::Mismatch {
                    path: runs_path.clone(),
                    reason: format!("run '{}' does not belong to this campaign", r.key),
                });
            }
            if !done.insert(id) {
                return Err(CampaignError::Mismatch {
                    path: runs_path.clone(),
                    reason: format!("run '{}' is in the file twice", r.key),
                });
            }
        }
        (done, f.truncated)
    } else {
        (HashSet::new(), false)
    };
    {
        let needs_header = std::fs::metadata(&runs_path).map_or(true, |m| m.len() == 0);
        if needs_header {
            std::fs::write(&runs_path, format!("{}\n", header())).map_err(io_err(&runs_path))?;
        }
    }
    let mine: Vec<&PlannedRun> = all
        .iter()
        .filter(|p| opts.shard.is_none_or(|s| s.contains(p.index)))
        .collect();
    let todo: Vec<&PlannedRun> = mine
        .iter()
        .copied()
        .filter(|p| !done.contains(&key_id(&p.key)))
        .collect();
    let already_done = mine.len() - todo.len();
    if !opts.record_series.is_empty() {
        for sub in ["series", "runs"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
    }
    let pool = worker_pool(opts.threads)?;
    let file = OpenOptions::new()
        .append(true)
        .open(&runs_path)
        .map_err(io_err(&runs_path))?;
    let enabled = match opts.progress {
        Progress::Always => true,
        Progress::Never => false,
        Progress::Auto => std::io::stderr().is_terminal(),
    };
    let writer = Mutex::new(Writer {
        file,
        path: runs_path.clone(),
        progress: ProgressLine {
            enabled,
            total: todo.len(),
            done: 0,
            start: Instant::now(),
            last: None,
        },
        error: None,
    });
    let failed = Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    let mut unreachable = Vec::new();
    let ran = pool.install(|| -> Result<usize, CampaignError> {
        // Compensation tables for the bearings that have compensated runs still to do.
        let mut tables: Vec<Option<CompensationTable>> = vec![None; profile.bearings.len()];
        if let Some(c) = profile.compensation
            && profile.loads.contains(&Load::Compensated)
        {
            for (b, entry) in profile.bearings.iter().enumerate() {
                let needed = todo
                    .iter()
                    .any(|p| p.bearing == b && p.load == Load::Compensated);
                if !needed {
                    continue;
                }
                let table = compensation_table(dir, entry, &models[b], profile, &c)?;
                for p in &table.points {
                    if !p.reached(c.target_m, c.tolerance_frac) {
                        unreachable.push((entry.name.clone(), *p));
                    }
                }
                tables[b] = Some(table);
            }
        }
        let ran = std::sync::atomic::AtomicUsize::new(0);
        // One run a job: rayon's default splitting leaves pieces of up to a quarter of the
        // list to run one after another on one thread, which a thread that has run out of work
        // cannot take a share of. Runs take 1-20 s of plant time each, so that piece left one
        // of two cores idle for the last 15 s of a 50 s campaign.
        todo.par_iter().with_max_len(1).for_each(|p| {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let model = &models[p.bearing];
            let spec = run_spec(profile, p, &tables, model.errors.is_some());
            let excitation_n = spec.excitation_n;
            let seed = run_seed(profile.seed, &p.key);
            let errors = model
                .errors
                .as_ref()
                .map_or_else(ErrorValues::default, |m| m.sample(seed));
            let record_series = opts.record_series.iter().any(|k| k.same(&p.key));
            let request = RunRequest {
                key: p.key.clone(),
                spec,
                errors,
                model: Arc::clone(model),
                record_series,
                series_path: dir
                    .join("series")
                    .join(format!("{}.csv", p.key.file_stem())),
            };
            let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| runner(&request)))
                .unwrap_or_else(|panic| {
                    let msg = panic
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| panic.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "the runner panicked".into());
                    Err(format!("runner panicked: {msg}").into())
                });
            let record = match outcome {
                Ok(r) => r,
                Err(e) => {
                    if let Ok(mut f) = failed.lock() {
                        f.push((p.key.clone(), error_chain(e.as_ref())));
                    }
                    return;
                }
            };
            if record_series {
                let path = dir.join("runs").join(format!("{}.json", p.key.file_stem()));
                if let Ok(json) = serde_json::to_string_pretty(&record) {
                    let _ = std::fs::write(path, json);
                }
            }
            let row = RunRow::from_record(
                p.key.clone(),
                seed,
                errors,
                excitation_n,
                profile.excitation_phase_deg,
                profile.static_n,
                &record,
                model.bearing.kzz_n_m(),
                model.bearing.czz_n_s_m(),
            );
            if let Ok(mut w) = writer.lock() {
                let line = match row.to_line() {
                    Ok(line) => line + "\n",
                    Err(source) => {
                        let path = w.path.clone();
                        w.error.get_or_insert(CampaignError::Csv { path, source });
                        stop.store(true, Ordering::Relaxed);
                        return;
                    }
                };
                match w.file.write_all(line.as_bytes()) {
                    Ok(()) => {
                        ran.fetch_add(1, Ordering::Relaxed);
                        w.progress.tick();
                    }
                    Err(source) => {
                        let path = w.path.clone();
                        w.error.get_or_insert(CampaignError::Io { path, source });
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
        });
        Ok(ran.into_inner())
    })?;
    let w = writer.into_inner().map_err(|_| CampaignError::Mismatch {
        path: runs_path.clone(),
        reason: "a worker panicked while writing".into(),
    })?;
    if let Some(e) = w.error {
        return Err(e);
    }
    let mut failed = failed.into_inner().unwrap_or_default();
    failed.sort_by(|a, b| a.0.canonical_cmp(&b.0));
    let wall_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "campaign '{}': {ran} runs in {wall_s:.1} s wall ({} already done, {} failed, {} planned)",
        profile.name,
        already_done,
        failed.len(),
        mine.len()
    );
    Ok(CampaignSummary {
        dir: dir.clone(),
        planned: mine.len(),
        already_done,
        ran,
        dropped_truncated_line: dropped,
        failed,
        unreachable,
        wall_s,
    })
}

/// What a planned run is run with: its excitation (a fixed amplitude, or the compensated load
/// from its bearing's table in `tables`, NaN without one), the profile's phase and preload, and,
/// when the rig has an error model (`with_errors`), its [`run_seed`] as the error seed.
pub fn run_spec(
    profile: &CampaignProfile,
    p: &PlannedRun,
    tables: &[Option<CompensationTable>],
    with_errors: bool,
) -> RunSpec {
    let excitation_n = match p.load {
        Load::Fixed { amplitude_n } => amplitude_n,
        Load::Compensated => tables[p.bearing]
            .as_ref()
            .and_then(|t| t.excitation_at(p.key.freq_rad_s))
            .unwrap_or(f64::NAN),
    };
    RunSpec {
        bearing: p.key.bearing.clone(),
        freq_rad_s: p.key.freq_rad_s,
        excitation_n,
        excitation_phase_deg: profile.excitation_phase_deg,
        static_n: profile.static_n,
        error_seed: with_errors.then(|| run_seed(profile.seed, &p.key)),
    }
}

/// The pool of a campaign's workers: `threads`, or rayon's default (one per core).
pub fn worker_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, CampaignError> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n);
    }
    builder.build().map_err(|source| CampaignError::Threads {
        threads: threads.unwrap_or(0),
        source,
    })
}

/// The file name of a bearing's compensation table in a campaign directory.
pub fn compensation_path(dir: &Path, bearing: &str) -> PathBuf {
    dir.join(format!("compensation-{bearing}.csv"))
}

/// The file in a shard's directory that says which shard it holds (`K/N`), so that a merge
/// can name the shards that are missing.
pub const SHARD_FILE: &str = "SHARD";

/// Writes `DIR/SHARD`, or checks that the one there names the same shard (a directory holds
/// one shard; resuming it as another would mix two slices).
fn mark_shard(dir: &Path, shard: Shard) -> Result<(), CampaignError> {
    let p = dir.join(SHARD_FILE);
    let text = format!("{}/{}\n", shard.index, shard.count);
    match std::fs::read_to_string(&p) {
        Ok(old) if old == text => Ok(()),
        Ok(old) => Err(CampaignError::Mismatch {
            path: p,
            reason: format!(
                "this directory holds shard '{}', not '{}/{}'; use a directory per shard",
                old.trim(),
                shard.index,
                shard.count
            ),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::write(&p, text).map_err(io_err(&p))
        }
        Err(e) => Err(io_err(&p)(e)),
    }
}

/// The shard a directory holds, from its `SHARD` file; `None` without one (or an unreadable
/// one: the merge then counts missing runs without naming shards).
fn read_shard(dir: &Path) -> Option<Shard> {
    let text = std::fs::read_to_string(dir.join(SHARD_FILE)).ok()?;
    Shard::parse(text.trim()).ok()
}

/// Names the shards that hold the `missing` runs (global indices), when every directory says
/// which shard of the same count it is: "shards 3/4 (not given), 4/4 (2 of 14 runs missing)".
fn missing_shards(dirs: &[PathBuf], missing: &[usize], total: usize) -> Option<String> {
    let shards: Option<Vec<Shard>> = dirs.iter().map(|d| read_shard(d)).collect();
    let shards = shards?;
    let count = shards.first()?.count;
    if shards.iter().any(|s| s.count != count) {
        return None;
    }
    let mut lacking = vec![0usize; count];
    for i in missing {
        lacking[i % count] += 1;
    }
    let parts: Vec<String> = (1..=count)
        .filter(|k| lacking[k - 1] > 0)
        .map(|k| {
            let of = (0..total).filter(|i| i % count == k - 1).count();
            if shards.iter().any(|s| s.index == k) {
                format!("{k}/{count} ({} of {of} runs missing)", lacking[k - 1])
            } else {
                format!("{k}/{count} (not given)")
            }
        })
        .collect();
    let noun = if parts.len() == 1 { "shard" } else { "shards" };
    Some(format!("{noun} {}", parts.join(", ")))
}

/// Makes `dir` the `--out` directory of the profile whose text is `text` (loaded from
/// `source`), kept there as `stored`: creates it, or accepts it when its `stored` holds that
/// same text (a rerun or resume), or when it is empty but for files that `allowed` accepts, and
/// then writes `stored`. A directory of another profile, or with any other file, is refused: a
/// campaign or budget (`what`) must not write its files among someone else's.
pub fn claim_out_dir(
    dir: &Path,
    stored: &str,
    text: &str,
    source: &Path,
    what: &str,
    allowed: impl Fn(&str) -> bool,
) -> Result<(), CampaignError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let stored_path = dir.join(stored);
    if stored_path.exists() {
        let held = std::fs::read_to_string(&stored_path).map_err(io_err(&stored_path))?;
        if held != text {
            return Err(CampaignError::Mismatch {
                path: stored_path,
                reason: format!(
                    "this directory holds another {what} than '{}'; use a new --out directory",
                    source.display()
                ),
            });
        }
        return Ok(());
    }
    for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let e = e.map_err(io_err(dir))?;
        let name = e.file_name();
        let name = name.to_string_lossy();
        if !allowed(&name) {
            return Err(CampaignError::Mismatch {
                path: dir.to_path_buf(),
                reason: format!(
                    "the directory is not empty ('{name}') and holds no {stored}; \
                     use a new or empty --out directory"
                ),
            });
        }
    }
    std::fs::write(&stored_path, text).map_err(io_err(&stored_path))
}

/// Loads `DIR/compensation-<bearing>.csv` if it covers every frequency, else computes and
/// saves it.
pub fn compensation_table(
    dir: &Path,
    entry: &BearingEntry,
    model: &Arc<RigModel>,
    profile: &CampaignProfile,
    c: &CompensationSettings,
) -> Result<CompensationTable, CampaignError> {
    let path = compensation_path(dir, &entry.name);
    let wrap = |source| CampaignError::Compensation {
        bearing: entry.name.clone(),
        source,
    };
    if path.exists() {
        let table = CompensationTable::load(&path).map_err(wrap)?;
        if let Some(f) = profile
            .freqs_rad_s
            .iter()
            .find(|f| table.excitation_at(**f).is_none())
        {
            return Err(CampaignError::Mismatch {
                path,
                reason: format!("the table has no row for '{f}' rad/s; delete it to recompute"),
            });
        }
        return Ok(table);
    }
    let opts = CompensateOptions {
        target_m: c.target_m,
        tolerance_frac: c.tolerance_frac,
        static_n: profile.static_n,
        probe_n: c.probe_n,
        ..CompensateOptions::default()
    };
    let table = compensate(model, &profile.freqs_rad_s, &opts).map_err(wrap)?;
    table.save(&path).map_err(wrap)?;
    Ok(table)
}

/// What [`merge`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeSummary {
    pub out_dir: PathBuf,
    /// Rows written.
    pub rows: usize,
    /// Runs of the campaign that no shard has.
    pub missing: usize,
}

/// Joins the campaign directories `dirs` (shards of one campaign) into `out_dir`: checks that
/// every `campaign.toml` is the same, refuses a run found twice, writes `runs.csv` in canonical
/// order, and copies `campaign.toml`, the compensation tables (which must agree) and the
/// `runs/` and `series/` files. `out_dir` must not hold a `runs.csv` yet.
pub fn merge(dirs: &[PathBuf], out_dir: &Path) -> Result<MergeSummary, CampaignError> {
    merge_with(dirs, out_dir, MergeOptions::default())
}

/// How `merge_with` treats an incomplete set of shards.
#[derive(Debug, Clone, Copy, Default)]
pub struct MergeOptions {
    /// Merge even if runs of the campaign are missing; the merged directory then holds a
    /// `PARTIAL` file saying how many (see `PARTIAL_FILE`).
    pub partial: bool,
}

/// The file in a merged directory that marks it as partial: its first line says how many runs
/// of the campaign are missing.
pub const PARTIAL_FILE: &str = "PARTIAL";

/// `merge`, with the options: an incomplete set of shards is refused (naming how many runs are
/// missing and the first of them) unless `opts.partial`.
pub fn merge_with(
    dirs: &[PathBuf],
    out_dir: &Path,
    opts: MergeOptions,
) -> Result<MergeSummary, CampaignError> {
    let first = dirs.first().ok_or_else(|| CampaignError::Mismatch {
        path: out_dir.to_path_buf(),
        reason: "no directories to merge".into(),
    })?;
    let toml_path = first.join("campaign.toml");
    let text = std::fs::read_to_string(&toml_path).map_err(io_err(&toml_path))?;
    let profile = CampaignProfile::from_toml_str(&text, &toml_path)?;
    let mut rows: Vec<RunRow> = Vec::new();
    let mut seen: std::collections::HashMap<KeyId, PathBuf> = std::collections::HashMap::new();
    let mut tables: std::collections::BTreeMap<String, (String, PathBuf)> = Default::default();
    for d in dirs {
        let t = d.join("campaign.toml");
        let other = std::fs::read_to_string(&t).map_err(io_err(&t))?;
        if other != text {
            return Err(CampaignError::Mismatch {
                path: t,
                reason: format!(
                    "another campaign than '{}'; only shards of one campaign merge",
                    toml_path.display()
                ),
            });
        }
        let runs = d.join("runs.csv");
        let f = read_runs(&runs)?;
        for r in f.rows {
            if let Some(prev) = seen.insert(key_id(&r.key), runs.clone()) {
                return Err(CampaignError::Mismatch {
                    path: runs,
                    reason: format!("run '{}' is also in '{}'", r.key, prev.display()),
                });
            }
            rows.push(r);
        }
        for b in &profile.bearings {
            let p = compensation_path(d, &b.name);
            if p.exists() {
                let content = std::fs::read_to_string(&p).map_err(io_err(&p))?;
                if let Some((c, from)) = tables.get(&b.name) {
                    if *c != content {
                        return Err(CampaignError::Mismatch {
                            path: p,
                            reason: format!("differs from '{}'", from.display()),
                        });
                    }
                } else {
                    tables.insert(b.name.clone(), (content, p));
                }
            }
        }
    }
    let missing: Vec<PlannedRun> = plan(&profile)
        .into_iter()
        .filter(|p| !seen.contains_key(&key_id(&p.key)))
        .collect();
    let indices: Vec<usize> = missing.iter().map(|p| p.index).collect();
    let which = missing_shards(dirs, &indices, profile.total_runs())
        .map(|s| format!(", of {s}"))
        .unwrap_or_default();
    if !missing.is_empty() && !opts.partial {
        let first: Vec<String> = missing
            .iter()
            .take(3)
            .map(|p| format!("'{}'", p.key))
            .collect();
        return Err(CampaignError::Mismatch {
            path: out_dir.to_path_buf(),
            reason: format!(
                "the shards are incomplete: {} of {} runs are missing{which} (first {}); \
                 give every shard, or --partial to merge them anyway",
                missing.len(),
                profile.total_runs(),
                first.join(", ")
            ),
        });
    }
    std::fs::create_dir_all(out_dir).map_err(io_err(out_dir))?;
    let out_runs = out_dir.join("runs.csv");
    if out_runs.exists() {
        return Err(CampaignError::Mismatch {
            path: out_runs,
            reason: "the merge target already holds runs; merge into a new directory".into(),
        });
    }
    rows.sort_by(|a, b| a.key.canonical_cmp(&b.key));
    let out_toml = out_dir.join("campaign.toml");
    std::fs::write(&out_toml, &text).map_err(io_err(&out_toml))?;
    for (name, (content, _)) in &tables {
        let p = compensation_path(out_dir, name);
        std::fs::write(&p, content).map_err(io_err(&p))?;
    }
    for d in dirs {
        for sub in ["runs", "series"] {
            let src = d.join(sub);
            let Ok(entries) = std::fs::read_dir(&src) else {
                continue;
            };
            let dst = out_dir.join(sub);
            std::fs::create_dir_all(&dst).map_err(io_err(&dst))?;
            for e in entries.flatten() {
                let to = dst.join(e.file_name());
                std::fs::copy(e.path(), &to).map_err(io_err(&to))?;
            }
        }
    }
    let text = render_runs(&rows, &out_runs)?;
    std::fs::write(&out_runs, text).map_err(io_err(&out_runs))?;
    if !missing.is_empty() {
        let p = out_dir.join(PARTIAL_FILE);
        let note = format!(
            "partial campaign: {} of {} runs are missing{which}\n",
            missing.len(),
            profile.total_runs()
        );
        std::fs::write(&p, note).map_err(io_err(&p))?;
    }
    Ok(MergeSummary {
        out_dir: out_dir.to_path_buf(),
        rows: rows.len(),
        missing: missing.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_depend_on_every_coordinate_and_nothing_else() {
        let k = RunKey {
            bearing: "soft".into(),
            load: "350".into(),
            freq_rad_s: 650.0,
            run: 3,
        };
        let s = run_seed(7, &k);
        assert_eq!(s, run_seed(7, &k.clone()));
        assert_ne!(s, run_seed(8, &k));
        for other in [
            RunKey {
                bearing: "stiff".into(),
                ..k.clone()
            },
            RunKey {
                load: "50".into(),
                ..k.clone()
            },
            RunKey {
                freq_rad_s: 650.000_000_1,
                ..k.clone()
            },
            RunKey {
                run: 4,
                ..k.clone()
            },
        ] {
            assert_ne!(s, run_seed(7, &other));
        }
        // An independent write-out of the documented hash over the explicit bytes.
        let mut bytes = 7u64.to_le_bytes().to_vec();
        bytes.extend_from_slice(b"soft\x00350\x00");
        bytes.extend_from_slice(&650.0f64.to_bits().to_le_bytes());
        bytes.extend_from_slice(&3u32.to_le_bytes());
        let mut h: u64 = 14_695_981_039_346_656_037;
        for b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(1_099_511_628_211);
        }
        let mut z = h.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        assert_eq!(s, z ^ (z >> 31));
        // The stream is fixed for good: a campaign rerun next year must draw the same errors.
        assert_eq!(s, GOLDEN_SEED, "{s}");
    }

    const GOLDEN_SEED: u64 = 10_790_948_131_766_642_696;

    #[test]
    fn shards_partition_the_enumeration() {
        let s = Shard::parse("2/3").unwrap();
        assert!(s.contains(1) && s.contains(4) && !s.contains(0));
        for bad in ["0/3", "4/3", "x/3", "3", "1/0"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains(&format!("'{bad}'")), "{e}");
        }
        let counts: Vec<usize> = (1..=3)
            .map(|k| {
                let s = Shard { index: k, count: 3 };
                (0..100).filter(|i| s.contains(*i)).count()
            })
            .collect();
        assert_eq!(counts.iter().sum::<usize>(), 100);
    }

    #[test]
    fn a_slurm_array_task_is_a_shard_and_a_missing_variable_is_named() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| {
                pairs
                    .iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v.to_string())
            }
        };
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
        ]))
        .unwrap();
        assert_eq!(s, Shard { index: 4, count: 4 });
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "15"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_STEP", "5"),
            ("SLURM_ARRAY_TASK_MAX", "20"),
        ]))
        .unwrap();
        assert_eq!(s, Shard { index: 2, count: 3 });
        let e = Shard::from_slurm(env(&[("SLURM_ARRAY_TASK_ID", "1")]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("SLURM_ARRAY_TASK_COUNT is not set"), "{e}");
        let e = Shard::from_slurm(env(&[])).unwrap_err().to_string();
        assert!(e.contains("SLURM_ARRAY_TASK_ID is not set"), "{e}");
        let e = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "x"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
        ]))
        .unwrap_err()
        .to_string();
        assert!(e.contains("'x' is not a whole number"), "{e}");
        // An array with gaps (--array=0,2,5: min 0, max 5, count 3) has no shard numbering.
        let e = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "5"),
        ]))
        .unwrap_err()
        .to_string();
        assert!(e.contains("do not fill 0-5:1"), "{e}");
    }

    #[test]
    fn a_truncated_last_line_is_dropped_and_a_bad_line_is_named() {
        let h = header();
        let f = parse_runs(&format!("{h}\nsoft,35"), Path::new("r.csv")).unwrap();
        assert!(f.truncated);
        assert_eq!(f.valid_len as usize, h.len() + 1);
        assert!(f.rows.is_empty());
        let e = parse_runs(&format!("{h}\nsoft,35\n"), Path::new("d/runs.csv")).unwrap_err();
        let text = error_chain(&e);
        assert!(text.contains("d/runs.csv, line 2: '2' columns"), "{text}");
        let e = parse_runs("a,b\n", Path::new("r.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("header"), "{e}");
    }
}
