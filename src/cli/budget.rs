//! `alc budget`: each error source of a budget profile alone, over N seeds at each frequency,
//! written as a table and a figure of its contribution to the force, k and c errors.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use alc::budget::{BudgetError, BudgetOptions, BudgetProfile};

/// Most seeds per cell `--seeds` takes.
const MAX_SEEDS: u32 = 100_000;

#[derive(Debug, Args)]
pub struct BudgetArgs {
    /// Budget profile: a name in profiles/budgets or a path.
    profile: String,
    /// Output directory: new, empty, or holding this budget (its files are written again).
    #[arg(long)]
    out: PathBuf,
    /// Seeds per cell (default: the profile's runs_per_cell).
    #[arg(long)]
    seeds: Option<u32>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Test frequencies in rad/s, comma separated (default: the profile's).
    #[arg(long, value_delimiter = ',')]
    freqs: Option<Vec<f64>>,
    /// Only these rows, comma separated (`none` and `all` are the generated ones).
    #[arg(long, value_delimiter = ',')]
    sources: Option<Vec<String>>,
    /// Test procedure instead of the profile's: a name in profiles/procedures or a path.
    #[arg(long)]
    procedure: Option<String>,
    /// The levitation's rejection of the test frequency instead of the profile's: notch or
    /// force-free (with force-free, a staged procedure such as alc-strict keeps a free housing
    /// within its travel).
    #[arg(long)]
    rejection: Option<String>,
}

/// A budget error, marked as bad input where the user can fix it (exit code 2).
fn marked(e: BudgetError) -> anyhow::Error {
    if e.is_bad_input() {
        super::Fault::BadInput(e.into()).into()
    } else {
        e.into()
    }
}

pub fn budget(a: BudgetArgs) -> Result<()> {
    if let Some(n) = a.seeds
        && !(1..=MAX_SEEDS).contains(&n)
    {
        bad_input!("--seeds '{n}' is outside 1..={MAX_SEEDS}");
    }
    if let Some(fs) = &a.freqs {
        for (i, f) in fs.iter().enumerate() {
            if !(f.is_finite() && *f > 0.0) {
                bad_input!("--freqs '{f}' must be a finite frequency greater than zero");
            }
            if fs[..i].contains(f) {
                bad_input!("--freqs '{f}' is given twice");
            }
        }
    }
    let threads = super::campaign::threads(a.threads)?;
    let path = super::profile_path("budgets", &a.profile)?;
    let profile = BudgetProfile::load(&path).map_err(marked)?;
    let procedure = a
        .procedure
        .as_deref()
        .map(alc::procedure::ProcedureProfile::by_name)
        .transpose()?;
    let rejection = match a.rejection.as_deref() {
        None => None,
        Some(name) => match alc_sim::profile::Rejection::from_name(name) {
            Ok(r) => Some(r),
            Err(reason) => bad_input!("--rejection: {reason}"),
        },
    };
    let opts = BudgetOptions {
        out_dir: a.out,
        threads,
        seeds: a.seeds,
        freqs_rad_s: a.freqs,
        sources: a.sources,
        procedure,
        rejection,
    };
    let s = alc::budget::run_budget(&profile, &opts).map_err(marked)?;
    for (source, e) in &s.errors {
        eprintln!("  {source}: {e}");
    }
    let failed: usize = s.rows.iter().map(|r| r.failed).sum();
    outln!(
        "budget '{}': {} runs ({} failed or could not run) in {:.1} s wall",
        profile.campaign.name,
        s.runs,
        failed,
        s.wall_s
    );
    for f in &s.files {
        outln!("wrote '{}'", f.display());
    }
    Ok(())
}
