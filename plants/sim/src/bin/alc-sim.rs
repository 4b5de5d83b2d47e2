//! `alc-sim`: the simulated rig as a plant process.
//!
//! It serves the rig over shared memory (`alc_plant::ipc`) under the name given, paced at real
//! time, N× real time or in lockstep with the commanding console (`--pace max`); or, with
//! `--controller-udp`, it plays the rig's real-time controller over the bridge protocol, so the
//! whole hardware chain runs on loopback.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use clap::Parser;

use alc_plant::Pace;
use alc_sim::profile::resolve;
use alc_sim::{SimRig, Start};

#[derive(Debug, Parser)]
#[command(
    name = "alc-sim",
    version,
    about = "Serve the simulated Active Load Cell rig as a plant"
)]
struct Args {
    /// Plant name (letters, digits, '-', '_', '.').
    #[arg(long)]
    name: String,
    /// Rig profile (a name in profiles/rig or a path).
    #[arg(long, default_value = "alctr-2017")]
    rig: String,
    /// Bearing: soft, stiff or a profile path.
    #[arg(long, default_value = "soft")]
    bearing: String,
    /// Error model for seeded realizations (a name in profiles/errors or a path).
    #[arg(long, default_value = "thesis-table2")]
    errors: String,
    /// realtime, a factor N (N times real time) or max (lockstep with the commanding console).
    #[arg(long, default_value = "realtime")]
    pace: Pace,
    /// Start levitating at the static equilibrium, or landed on the touchdown bars.
    #[arg(long, default_value = "landed", value_parser = ["levitating", "landed"])]
    start: String,
    /// Play the rig controller's side of the UDP bridge protocol on this address instead.
    #[arg(long, value_name = "ADDR:PORT")]
    controller_udp: Option<String>,
    /// Testing the bridge: drop this fraction of the controller's datagrams.
    #[arg(long, default_value_t = 0.0)]
    drop_fraction: f64,
    /// Testing the bridge: send this fraction of the controller's datagrams out of order.
    #[arg(long, default_value_t = 0.0)]
    reorder_fraction: f64,
}

fn main() {
    if let Err(e) = run() {
        eprintln!("alc-sim: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    let rig_path = resolve("rig", &args.rig);
    let bearing_path = resolve("bearings", &args.bearing);
    let errors_path: PathBuf = resolve("errors", &args.errors);
    let model = alc_sim::load_model(&rig_path, &bearing_path, Some(&errors_path))
        .with_context(|| format!("cannot build the rig from '{}'", rig_path.display()))?;
    let start = if args.start == "levitating" {
        Start::Levitating
    } else {
        Start::Landed
    };
    let rig: SimRig = SimRig::new(Arc::clone(&model), &args.name, start)?;
    let pace = args.pace;
    match args.controller_udp {
        Some(addr) => {
            for (flag, v) in [
                ("--drop-fraction", args.drop_fraction),
                ("--reorder-fraction", args.reorder_fraction),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    bail!("{flag} '{v}' must be in [0, 1]");
                }
            }
            let config = alc_bridge::EmulatorConfig {
                pace,
                log: true,
                faults: alc_bridge::FaultConfig {
                    drop_fraction: args.drop_fraction,
                    reorder_fraction: args.reorder_fraction,
                    ..alc_bridge::FaultConfig::default()
                },
                ..alc_bridge::EmulatorConfig::default()
            };
            let mut emulator = alc_bridge::ControllerEmulator::bind(rig, addr.as_str(), config)
                .with_context(|| format!("cannot listen on '{addr}'"))?;
            eprintln!(
                "alc-sim: controller for '{}' on {}",
                args.name,
                emulator.local_addr()?
            );
            let stop = AtomicBool::new(false);
            emulator.run_until(&stop)?;
        }
        None => {
            let config = alc_plant::ipc::ServeConfig {
                pace,
                ..alc_plant::ipc::ServeConfig::default()
            };
            alc_plant::ipc::serve(rig, &args.name, config)?;
        }
    }
    Ok(())
}
