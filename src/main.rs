//! `alc`: the command-line tool of the Active Load Cell test rig.
//!
//! This file only parses the arguments (clap) and dispatches to the command's room in `cli/`;
//! an error is printed once with its whole chain (`{:#}`) and gives the exit code of its kind
//! (see `EXIT_CODES`); a closed output pipe ends the command quietly with 0.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use cli::Exit;
use cli::bench::BenchArgs;
use cli::budget::BudgetArgs;
use cli::campaign::CampaignArgs;
use cli::check::CheckArgs;
use cli::compensate::CompensateArgs;
use cli::console::ConsoleArgs;
use cli::design::DesignCmd;
use cli::run::RunArgs;
use cli::simulate::SimulateArgs;

/// The exit codes, as `alc --help` prints them (and the README lists them).
const EXIT_CODES: &str = "\
Exit codes:
  0  success; for `alc run`, a strong result
  1  any other error
  2  bad input: usage, a profile, a test point outside the plant's limits
  3  `alc run`: a weak result
  4  `alc run`: a failure result
  5  a plant that is lost (before or during a run), cannot be reached or refuses a command

Negative values go with `=`: `--phase-deg=-30`.";

#[derive(Debug, Parser)]
#[command(
    name = "alc",
    version,
    about = "Active Load Cell test rig: simulation, identification, campaigns, console",
    after_help = EXIT_CODES
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// The operator console (a terminal UI) on a running plant, or on a simulated rig it starts.
    Console(ConsoleArgs),
    /// Validate profiles; for rig profiles, print the notch and slowest pole at each test frequency.
    Check(CheckArgs),
    /// Simulate the rig for a while and write every channel as CSV and the housing motion as SVG.
    Simulate(SimulateArgs),
    /// One identification, headless: in-process, or against a plant process with --plant.
    Run(RunArgs),
    /// List the plants running now.
    Plants,
    /// Benchmark the plant (real-time factor, ns per step) and one identification.
    Bench(BenchArgs),
    /// Run a Monte Carlo campaign (or merge shards with `campaign merge`).
    Campaign(CampaignArgs),
    /// Each error source of a budget alone over N seeds: its contribution to the force, k and c errors.
    Budget(BudgetArgs),
    /// Write a campaign's tables and figures.
    Report {
        dir: PathBuf,
        /// The same campaign run under the thesis's procedure (`procedure = "thesis"`): adds
        /// the `procedures` table, thesis vs thesis procedure vs this campaign, per cell.
        #[arg(long)]
        thesis_procedure: Option<PathBuf>,
    },
    /// The force-frequency table that gives a target relative displacement (thesis 4.6.1).
    Compensate(CompensateArgs),
    /// Design utilities: magnet sizing and stiffness matching.
    #[command(subcommand)]
    Design(DesignCmd),
    /// Write a recording's channels and events as CSV with SI headers.
    Export {
        /// The recording directory.
        recording: PathBuf,
        /// Output directory for samples.csv and events.csv.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Recompute every stage's phasors, the identified force and the coefficients from a
    /// recording's blocks alone.
    Analyze {
        /// The recording directory.
        recording: PathBuf,
        /// Periods per measurement window (default: the recorded run's).
        #[arg(long)]
        min_periods: Option<u32>,
        /// Minimum window length, in seconds (default: the recorded run's).
        #[arg(long)]
        min_seconds: Option<f64>,
    },
}

fn main() -> ExitCode {
    // A file-size limit pauses a recording (EFBIG) instead of killing alc.
    alc::recording::ignore_file_size_signal();
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(code) => code.into(),
        Err(e) if cli::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("alc: error: {e:#}");
            cli::exit_code_of(&e).into()
        }
    }
}

fn dispatch(cmd: Cmd) -> Result<Exit> {
    let done = |r: Result<()>| r.map(|()| Exit::Ok);
    match cmd {
        Cmd::Run(a) => cli::run::run(a),
        other => done(dispatch_other(other)),
    }
}

fn dispatch_other(cmd: Cmd) -> Result<()> {
    match cmd {
        Cmd::Console(a) => cli::console::console(a),
        Cmd::Check(a) => cli::check::check(a),
        Cmd::Simulate(a) => cli::simulate::simulate(a),
        Cmd::Run(a) => cli::run::run(a).map(|_| ()),
        Cmd::Plants => cli::plants::plants(),
        Cmd::Bench(a) => cli::bench::bench(a),
        Cmd::Campaign(a) => cli::campaign::campaign(a),
        Cmd::Budget(a) => cli::budget::budget(a),
        Cmd::Report {
            dir,
            thesis_procedure,
        } => cli::report::report(&dir, thesis_procedure.as_deref()),
        Cmd::Compensate(a) => cli::compensate::compensate(a),
        Cmd::Design(d) => cli::design::design(d),
        Cmd::Export { recording, csv } => cli::recording::export(&recording, &csv),
        Cmd::Analyze {
            recording,
            min_periods,
            min_seconds,
        } => cli::recording::analyze(&recording, min_periods, min_seconds),
    }
}
