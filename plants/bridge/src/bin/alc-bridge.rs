//! `alc-bridge`: the rig's real-time controller, reached over UDP (PROTOCOL.md), served to the
//! consoles as a plant over shared memory exactly like `alc-sim` (kind: hardware).

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;

use alc_bridge::{UdpConfig, UdpPlant};
use alc_plant::ipc::{Pace, ServeConfig, serve};

#[derive(Debug, Parser)]
#[command(
    name = "alc-bridge",
    version,
    about = "Serve the rig's real-time controller as a plant"
)]
struct Args {
    /// Plant name (letters, digits, '-', '_', '.').
    #[arg(long)]
    name: String,
    /// The controller's UDP address.
    #[arg(long, value_name = "ADDR:PORT")]
    controller: String,
    /// Silence of the controller after which the plant is reported lost, in milliseconds.
    #[arg(long, default_value_t = 200)]
    liveness_ms: u64,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("alc-bridge: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let config = UdpConfig {
        liveness_timeout: Duration::from_millis(args.liveness_ms),
        ..UdpConfig::default()
    };
    let plant = UdpPlant::connect(args.controller.as_str(), config)
        .with_context(|| format!("cannot reach the controller at '{}'", args.controller))?;
    // A lockstep controller computes a block when asked, so the bridge steps with its
    // commander; a paced controller sets the rate, so the bridge forwards blocks as they come.
    let pace = if plant.is_lockstep() {
        Pace::Lockstep
    } else {
        Pace::Factor(1000.0)
    };
    eprintln!(
        "alc-bridge: '{}' -> controller {} ({:?})",
        args.name, args.controller, pace
    );
    serve(
        plant,
        &args.name,
        ServeConfig {
            pace,
            ..ServeConfig::default()
        },
    )?;
    Ok(())
}
