//! `alc-replay`: a recording served as a plant of kind replay (issue 8).
//!
//! It plays the recorded blocks in order over shared memory (`alc_plant::ipc`), paced at real
//! time or N× real time, and refuses every command with the reason that it is a replay. When the
//! last block has been published it exits with status 0: a replay does not pretend the rig is
//! still there, and a console sees the plant leave.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;

use alc::recording::ReplayPlant;
use alc_plant::Pace;
use alc_plant::ipc::{ServeConfig, Server};

#[derive(Debug, Parser)]
#[command(
    name = "alc-replay",
    version,
    about = "Serve a recorded session as a plant (kind: replay)"
)]
struct Args {
    /// Plant name to serve under (letters, digits, '-', '_', '.').
    #[arg(long)]
    name: String,
    /// realtime, or a factor N (N times real time).
    #[arg(long, default_value = "realtime")]
    pace: Pace,
    /// The recording directory (as written by `alc run --record DIR` or the console).
    dir: PathBuf,
}

fn main() {
    alc::recording::ignore_file_size_signal();
    if let Err(e) = run() {
        eprintln!("alc-replay: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let pace = args.pace;
    if pace == Pace::Lockstep {
        bail!("--pace 'max': a replay is paced at real time or a factor of it");
    }
    let mut plant = ReplayPlant::open(&args.dir)
        .with_context(|| format!("cannot open the recording '{}'", args.dir.display()))?;
    plant.set_name(&args.name);
    let blocks = plant.recording().blocks();
    eprintln!(
        "alc-replay: serving '{}' as '{}': {blocks} blocks at pace {pace}",
        args.dir.display(),
        args.name
    );
    let config = ServeConfig {
        pace,
        profile: format!("replay of {}", args.dir.display()),
        ..ServeConfig::default()
    };
    let mut server = Server::new(plant, &args.name, config)?;
    while !server.plant().ended() {
        if !server.step()? {
            return Ok(());
        }
    }
    // Give subscribed consoles a moment to take the last blocks before the plant goes.
    std::thread::sleep(std::time::Duration::from_millis(300));
    eprintln!("alc-replay: the recording has ended after {blocks} blocks");
    Ok(())
}
