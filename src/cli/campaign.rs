//! `alc campaign`: run a Monte Carlo campaign (then its report), or merge shards with
//! `alc campaign merge`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;

use alc::campaign::{CampaignOptions, Progress, RunKey, RunRequest, RunnerError, Shard};
use alc::in_process::{new_rig, run_identification};
use alc::recording::series::{SeriesPlant, SeriesWriter, campaign_columns};
use alc_engine::link::CommandLink;
use alc_engine::record::RunRecord;
use alc_engine::run::{TestPlan, apply_errors, run_on_plant};

#[derive(Debug, Args)]
pub struct CampaignArgs {
    /// Campaign profile (a name in profiles/campaigns or a path), or `merge`.
    profile: String,
    /// With `merge`: the shard directories.
    dirs: Vec<PathBuf>,
    /// Output directory (resumed if it holds the same campaign).
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Run one slice: K/N, or `slurm` for the slice of this Slurm array task
    /// (SLURM_ARRAY_TASK_ID, _COUNT and _MIN).
    #[arg(long)]
    shard: Option<String>,
    /// Record the full time series of these runs (bearing/load/freq/run, repeatable).
    #[arg(long = "record")]
    record: Vec<String>,
    /// Skip the report at the end.
    #[arg(long)]
    no_report: bool,
    /// With `merge`: merge an incomplete set of shards (the merged directory is marked partial).
    #[arg(long)]
    partial: bool,
}

/// The worker threads asked for, bounded to 1..=4 × the available cores.
pub(super) fn threads(asked: Option<usize>) -> Result<Option<usize>> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match asked {
        Some(n) if !(1..=4 * cores).contains(&n) => {
            bad_input!(
                "--threads '{n}' is outside 1..={} (4 x the {cores} cores)",
                4 * cores
            )
        }
        other => Ok(other),
    }
}

fn merge(a: &CampaignArgs) -> Result<()> {
    let opts = alc::campaign::MergeOptions { partial: a.partial };
    let s = alc::campaign::merge_with(&a.dirs, &a.out, opts)?;
    if s.missing == 0 {
        outln!("merged {} runs into '{}'", s.rows, s.out_dir.display());
    } else {
        outln!(
            "merged {} runs into '{}': partial, {} missing (marked in '{}')",
            s.rows,
            s.out_dir.display(),
            s.missing,
            alc::campaign::PARTIAL_FILE
        );
    }
    Ok(())
}

/// One campaign run: the identification on a fresh in-process rig, and, when asked, the run
/// again with every block written to its series.
fn run_one(req: &RunRequest, plan: &TestPlan) -> Result<RunRecord, RunnerError> {
    let record = run_identification(&req.model, &req.spec, plan)?;
    if req.record_series {
        write_series(req, plan)?;
    }
    Ok(record)
}

/// Re-runs a campaign run with every block written to `req.series_path` (the runs themselves
/// keep none).
fn write_series(req: &RunRequest, plan: &TestPlan) -> Result<(), RunnerError> {
    let writer = SeriesWriter::create(&req.series_path, campaign_columns())?;
    let mut plant = SeriesPlant::new(new_rig(&req.model)?, writer);
    let mut link = CommandLink::new();
    apply_errors(&mut plant, &req.spec, &mut link)?;
    run_on_plant(&mut plant, &req.spec, plan, &mut link, Instant::now())?;
    plant.finish()?;
    Ok(())
}

pub fn campaign(a: CampaignArgs) -> Result<()> {
    if a.profile == "merge" {
        return merge(&a);
    }
    let path = super::profile_path("campaigns", &a.profile)?;
    let profile = alc::campaign::CampaignProfile::load(&path)?;
    let shard = a.shard.as_deref().map(Shard::from_arg).transpose()?;
    let mut record_series = Vec::new();
    for k in &a.record {
        match RunKey::parse(k) {
            Some(key) => record_series.push(key),
            None => {
                bad_input!(
                    "--record '{k}': expected bearing/load/freq_rad_s/run, e.g. soft/350/650/0"
                )
            }
        }
    }
    let opts = CampaignOptions {
        out_dir: a.out,
        threads: threads(a.threads)?,
        shard,
        progress: Progress::Auto,
        record_series,
    };
    let plan = profile.test_plan()?;
    let s = alc::campaign::run_campaign(&profile, &opts, |req| run_one(req, &plan))?;
    if !a.no_report {
        super::report::write_report(&opts.out_dir)?;
    }
    outln!(
        "campaign '{}': {} runs planned, {} already done, {} ran, {} failed to run, {:.1} s wall",
        profile.name,
        s.planned,
        s.already_done,
        s.ran,
        s.failed.len(),
        s.wall_s
    );
    for (k, e) in &s.failed {
        eprintln!("  {k}: {e}");
    }
    if !s.failed.is_empty() {
        bail!("{} runs could not be carried out", s.failed.len());
    }
    Ok(())
}
