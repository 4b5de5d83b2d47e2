//! The operator console: `alc console` (DESIGN §8, issue 6), a ratatui/crossterm TUI usable over
//! SSH in 80×24.
//!
//! Code map (guide §2.2, The Elm Architecture with effects):
//! - `app`: the pure core: `App`, `Msg`, `Effect`, `update`, and what each command does.
//! - `keymap`: the one table of operator keys; it drives `update`, the help screen and the
//!   footer.
//! - `alarms`: the levels of a block's readings against the plant's limits.
//! - `form`: the test-point form: its state, its keys, its parsing.
//! - `picker`: the plant picker: its state and its keys.
//! - `summary`: what the plant thread reports: block summaries and engine views.
//! - `ring`: the acceleration trace and its min/max decimation.
//! - `engine`: the sequence fed with every block on the plant thread, its commands and
//!   acknowledgements (through `CommandLink`), the block summaries and engine views. Any `Plant`.
//! - `view`: render functions, one per panel; reads only `&App` and the theme.
//! - `results`: the session's runs (history, its scrolling, the export prompt, the CSV and
//!   report rows); `report_view`: the report, history and export screens; `export`: writes
//!   the session's `results.csv` row of each run and the report `e` asks for.
//! - `shell`: terminal setup and restore, the input, signal and plant threads, the loop, the
//!   console-started `alc-sim`.
//!
//! Invariants, stated as absences: `app`, `keymap`, `alarms`, `form`, `picker`, `summary`,
//! `ring`, `results`, `report_view` and `view` do no I/O and never read the clock; only `shell`
//! (and `export`, which it calls to write results) touches files, and only `shell` the
//! terminal, threads or processes; only this module names ratatui. No key is written outside
//! `keymap`'s table but a dialog's own (the confirm's `y`, the form's, the picker's, the
//! history's and the export prompt's keys).
//! Leaving by quit, a signal (SIGHUP, SIGTERM, SIGINT, SIGQUIT), a lost terminal or a panic
//! all-stops the plant first.

use std::path::PathBuf;

pub mod alarms;
pub mod app;
pub mod engine;
pub mod export;
#[cfg(test)]
mod fixtures;
pub mod form;
pub mod keymap;
pub mod picker;
pub mod report_view;
pub mod results;
pub mod ring;
mod shell;
pub mod summary;
pub mod view;

pub use shell::ConsoleError;

/// How the console runs.
///
/// Settings for tests and scripts come from the environment, so that `main` needs to know only
/// these three: `ALC_CONSOLE_SPAWN_SIM=NAME` always starts an `alc-sim` of that name and connects
/// to it, whatever else runs (hermetic tests); `ALC_CONSOLE_SIM_PACE` is the pace of a
/// console-started `alc-sim` (default `realtime`); `ALC_CONSOLE_SAFE_LOG=PATH` appends every
/// all-stop as `SAFE_STOP <why> …`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConsoleOptions {
    /// Connect to this plant; `None`: start an `alc-sim` of the console's own (never attach to
    /// a plant that is merely running).
    pub plant: Option<String>,
    /// Frames per second (20; 10 for slow links).
    pub fps: u32,
    /// Monochrome theme (also when the environment has `NO_COLOR`).
    pub no_color: bool,
    /// Record every connection into a new folder under this directory (`None`: no recording).
    pub record_dir: Option<PathBuf>,
    /// Size cap of each recording, in MB (10^6 bytes).
    pub record_max_mb: u64,
    /// Connect without taking the lease and refuse every command key (the all-stop too: an
    /// observer never commands). Meant with `plant`: without it the console observes the
    /// simulation it started itself, which nobody commands.
    pub observe: bool,
}

impl Default for ConsoleOptions {
    fn default() -> Self {
        ConsoleOptions {
            plant: None,
            fps: 20,
            no_color: false,
            record_dir: Some(PathBuf::from("recordings")),
            record_max_mb: crate::recording::DEFAULT_MAX_MB,
            observe: false,
        }
    }
}

/// Everything the shell needs: the options and what the environment adds.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Settings {
    pub plant: Option<String>,
    pub fps: u32,
    pub no_color: bool,
    pub spawn_sim: Option<String>,
    pub sim_pace: String,
    pub safe_log: Option<PathBuf>,
    pub record_dir: Option<PathBuf>,
    pub record_max_mb: u64,
    pub observe: bool,
}

/// Runs the console until the operator quits or a signal ends it.
pub fn run(opts: ConsoleOptions) -> Result<(), ConsoleError> {
    let env = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    shell::run(Settings {
        plant: opts.plant,
        fps: if opts.fps == 0 { 20 } else { opts.fps },
        no_color: opts.no_color || env("NO_COLOR").is_some(),
        spawn_sim: env("ALC_CONSOLE_SPAWN_SIM"),
        sim_pace: env("ALC_CONSOLE_SIM_PACE").unwrap_or_else(|| "realtime".into()),
        safe_log: env("ALC_CONSOLE_SAFE_LOG").map(PathBuf::from),
        record_dir: opts.record_dir,
        record_max_mb: opts.record_max_mb,
        observe: opts.observe,
    })
}
