//! `alc-bridge`: the rig's real-time controller, reached over UDP (PROTOCOL.md), served to the
//! consoles as a plant over shared memory exactly like `alc-sim` (kind: hardware).
//!
//! It outlives its controller: a restart, a silence or a stall is flagged in the blocks
//! (`controller-restarted`, `controller-silent`, `gap-before`) and logged as a change of the link
//! status, and the bridge reconnects by itself. Only SIGINT or SIGTERM end it: it then sends the
//! controller an all-stop (waiting at most 200 ms for the acknowledgement) and exits 0.
//!
//! It serves at the controller's pace (`realtime` for a controller at 10 ms a block, the factor of
//! a faster emulator, lockstep for one that computes a block per request), waiting for a block at
//! most one block period, so that command acknowledgements are never held up longer.

use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;

use alc_bridge::{LinkStatus, SHUTDOWN_COMMAND_ID, UdpConfig, UdpPlant};
use alc_plant::ipc::{ServeConfig, Server};
use alc_plant::{Command, CommandKind};

/// How long the all-stop of a shutdown waits for its acknowledgement.
const SHUTDOWN_ACK_TIMEOUT: Duration = Duration::from_millis(200);
/// In lockstep, how long the server waits for the block it asked for.
const LOCKSTEP_BLOCK_WAIT: Duration = Duration::from_millis(100);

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
    /// Silence of the controller after which the next block is flagged controller-silent and the
    /// bridge says HELLO again, in milliseconds.
    #[arg(long, default_value_t = 500)]
    liveness_ms: u64,
    /// The rig's pre-shared key file (32 hex digits, mode 0600); without it the controller must
    /// be on loopback.
    #[arg(long, value_name = "FILE")]
    key: Option<std::path::PathBuf>,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("alc-bridge: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let key = match &args.key {
        Some(path) => Some(alc_bridge::load_key(path)?),
        None => None,
    };
    let config = UdpConfig {
        liveness_timeout: Duration::from_millis(args.liveness_ms),
        key,
        ..UdpConfig::default()
    };
    let plant = UdpPlant::connect(args.controller.as_str(), config)
        .with_context(|| format!("cannot reach the controller at '{}'", args.controller))?;
    let (pace, block_wait) = plant.serving_pace(LOCKSTEP_BLOCK_WAIT);
    eprintln!(
        "alc-bridge: '{}' -> controller {} (pace {pace})",
        args.name, args.controller
    );
    let mut server = Server::new(
        plant,
        &args.name,
        ServeConfig {
            pace,
            plant_timeout: block_wait,
            profile: format!("controller {}", args.controller),
            ..ServeConfig::default()
        },
    )?;
    let mut status = LinkStatus::Connected;
    while server.step()? {
        let now = server.plant().link_status();
        if now != status {
            eprintln!("alc-bridge: controller {}: {now}", args.controller);
            status = now;
        }
    }
    let mut plant = server.into_plant();
    let stop = Command {
        id: SHUTDOWN_COMMAND_ID,
        kind: CommandKind::AllStop,
    };
    match plant.command_within(stop, SHUTDOWN_ACK_TIMEOUT) {
        Ok(ack) if ack.accepted => eprintln!("alc-bridge: stopped, shakers all-stopped"),
        Ok(ack) => eprintln!(
            "alc-bridge: stopped; the all-stop was refused: {}",
            ack.reason()
        ),
        Err(e) => eprintln!("alc-bridge: stopped; the all-stop was not acknowledged: {e}"),
    }
    Ok(())
}
