//! `alc-sim`: the simulated rig as a plant process.
//!
//! It serves the rig over shared memory (`alc_plant::ipc`) under the name given, paced at real
//! time, N× real time or in lockstep with the commanding console (`--pace max`); or, with
//! `--controller-udp`, it plays the rig's real-time controller over the bridge protocol, so the
//! whole hardware chain runs on loopback. In that mode `--name` is optional (it only names the
//! rig in the HELLO_ACK; default 'alc-sim-controller'), `--key` gives the rig's pre-shared key
//! (without one it binds loopback only), and SIGTERM or SIGINT all-stop the rig and exit 0.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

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
    /// Plant name (letters, digits, '-', '_', '.'); optional with --controller-udp.
    #[arg(long)]
    name: Option<String>,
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
    /// With --controller-udp: the rig's pre-shared key file (32 hex digits, mode 0600).
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
    /// Testing the bridge: drop this fraction of the controller's datagrams.
    #[arg(long, default_value_t = 0.0)]
    drop_fraction: f64,
    /// Testing the bridge: send this fraction of the controller's datagrams out of order.
    #[arg(long, default_value_t = 0.0)]
    reorder_fraction: f64,
}

/// Rig time the all-stop of a shutdown is given to ramp the shakers down (the rig's ramp is
/// 20 ms).
const SHUTDOWN_RAMP: Duration = Duration::from_millis(30);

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
    let name = match (&args.name, &args.controller_udp) {
        (Some(name), _) => name.clone(),
        (None, Some(_)) => "alc-sim-controller".to_string(),
        (None, None) => {
            bail!("--name is required to serve a plant (it is optional only with --controller-udp)")
        }
    };
    let rig: SimRig = SimRig::new(Arc::clone(&model), &name, start)?;
    let pace = args.pace;
    match args.controller_udp {
        Some(addr) => {
            let key = match &args.key {
                Some(path) => Some(alc_bridge::load_key(path)?),
                None => None,
            };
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
                key,
                ..alc_bridge::EmulatorConfig::default()
            };
            let mut emulator = alc_bridge::ControllerEmulator::bind(rig, addr.as_str(), config)
                .with_context(|| format!("cannot listen on '{addr}'"))?;
            eprintln!(
                "alc-sim: controller for '{name}' on {}",
                emulator.local_addr()?
            );
            let stop = Arc::new(AtomicBool::new(false));
            for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(signal, Arc::clone(&stop))
                    .context("cannot watch for SIGTERM and SIGINT")?;
            }
            emulator.run_until(&stop)?;
            eprintln!("alc-sim: controller: {}", emulator.shut_down(SHUTDOWN_RAMP));
        }
        None => {
            if args.key.is_some() {
                bail!("--key is for --controller-udp: a plant served over shared memory has none");
            }
            let config = alc_plant::ipc::ServeConfig {
                pace,
                profile: format!("rig {}, bearing {}", args.rig, args.bearing),
                ..alc_plant::ipc::ServeConfig::default()
            };
            alc_plant::ipc::serve(rig, &name, config)?;
        }
    }
    Ok(())
}
