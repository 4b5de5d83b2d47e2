//! `alc console`: the operator console (a terminal UI) on a running plant, or on a simulated
//! rig it starts.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

#[derive(Debug, Args)]
pub struct ConsoleArgs {
    /// Connect to this plant (default: start a simulated rig of the console's own; a plant
    /// already running is never taken unless named here or picked with `p`).
    #[arg(long)]
    plant: Option<String>,
    /// Frames per second.
    #[arg(long, default_value_t = 20)]
    fps: u32,
    /// Record each connection into a new folder under this directory.
    #[arg(long, default_value = "recordings")]
    record_dir: PathBuf,
    /// Do not record.
    #[arg(long)]
    no_record: bool,
    /// Size cap of each recording, in MB (10^6 bytes): past it the recorder pauses with a
    /// warning in the event log and the console goes on.
    #[arg(long, default_value_t = alc::recording::DEFAULT_MAX_MB)]
    record_max_mb: u64,
    /// Observe the plant named by --plant without taking its lease: every command key is
    /// refused, the all-stop too (an observer never commands; stop the rig from its
    /// commanding console or its emergency stop).
    #[arg(long, requires = "plant")]
    observe: bool,
}

pub fn console(a: ConsoleArgs) -> Result<()> {
    Ok(alc::console::run(alc::console::ConsoleOptions {
        plant: a.plant,
        fps: a.fps,
        no_color: std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty()),
        record_dir: (!a.no_record).then_some(a.record_dir),
        record_max_mb: a.record_max_mb,
        observe: a.observe,
    })?)
}
