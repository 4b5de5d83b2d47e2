//! The iceoryx2 shared-memory transport: a plant served as a process, and a [`Plant`] client of it.
//!
//! This is the only module of the project that names iceoryx2 (DESIGN §4). It does not know what a
//! plant computes: [`serve`] wraps any [`Plant`], and [`IpcPlant`] is a [`Plant`] again, so the
//! engine runs the same code in-process and against a plant process.
//!
//! Services of a plant named `<name>` (node `plant/<name>`):
//!
//! | service | pattern | carries |
//! |---|---|---|
//! | `alc/plant/<name>/telemetry` | publish-subscribe | [`SampleBlock`]s, a header with the step token, history of a few blocks, safe overflow |
//! | `alc/plant/<name>/telemetry` | event | the plant wakes its consoles: a block was sent, an acknowledgement is ready |
//! | `alc/plant/<name>/command` | request-response | command, step and lease requests → acknowledgements; `max_clients(1)`: the one client is the control lease |
//! | `alc/plant/<name>/command` | event | a console wakes the plant after each request |
//! | `alc/plant/<name>/info` | publish-subscribe | the plant's [`PlantInfo`], its pace and its instance id (history 1) |
//! | `alc/plant/<name>/about` | publish-subscribe | who runs it (user, host, pid, start, profile) and who holds its lease (history 1; `discovery`) |
//!
//! Pacing ([`Pace`], of the crate root): [`Pace::Realtime`] and [`Pace::Factor`] compute blocks
//! at a steady rate against the wall clock; [`Pace::Lockstep`] computes a block only when the
//! commanding client asks for one (a step request on the command service), so that the plant
//! sees exactly the sequence of commands and blocks it would see in-process.
//!
//! Liveness and control: the client reports [`PlantError::Lost`] when no block came for 200 ms and
//! reconnects when a plant of that name runs again; it never replays a command. The plant ramps
//! its shakers down (a [`CommandKind::AllStop`] into the wrapped plant, with
//! [`WATCHDOG_COMMAND_ID`]) when the commanding console leaves, dies, or stops its heartbeats for
//! 500 ms.
//!
//! The block crosses shared memory as [`SampleBlock`] itself (numbers only: every bit pattern is a
//! value, and the receiver checks it with [`SampleBlock::validate`]). Commands, acknowledgements
//! and the plant info travel as plain structs of numbers that are decoded and checked on
//! receipt, so a malformed or foreign peer cannot produce an invalid enum or `bool`.

use std::fmt;
use std::sync::{Once, OnceLock};
use std::time::Duration;

use iceoryx2::prelude::{Config, LogLevel, NodeName, ServiceName, set_log_level_from_env_or};

use crate::PlantError;
pub use crate::pace::{Pace, PaceError};
#[cfg(doc)]
use crate::{CommandKind, Plant, PlantInfo, SampleBlock};

mod client;
mod discovery;
mod poll;
mod server;
mod wire;

pub use client::{ClientConfig, ClientStats, IpcPlant, LEASE_TAKEN, OBSERVE_ONLY};
pub use discovery::{
    LeaseHolder, PlantAbout, PlantEntry, console_node_name, lease_holder, list_plants, plant_about,
    this_host, this_user,
};
pub use server::{PaceStats, ServeConfig, Server, serve};

/// Id of the all-stop command the plant's lease watchdog sends into the wrapped plant.
pub const WATCHDOG_COMMAND_ID: u64 = u64::MAX;

/// Longest plant name, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// Errors of setting up the transport: serving, connecting, listing.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("invalid plant name '{name}': {reason}")]
    InvalidName { name: String, reason: &'static str },
    #[error("invalid pace")]
    InvalidPace(#[from] PaceError),
    #[error("a plant named '{name}' is already running (process {pid})")]
    AlreadyRunning { name: String, pid: u32 },
    #[error("no plant named '{name}' is running")]
    NotRunning { name: String },
    #[error("plant '{name}' sent no description within {waited:?}")]
    NoInfo { name: String, waited: Duration },
    #[error("plant '{name}' is incompatible: {reason}")]
    Incompatible { name: String, reason: String },
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: String, detail: String },
    #[error(transparent)]
    Plant(#[from] PlantError),
}

impl From<IpcError> for PlantError {
    fn from(e: IpcError) -> Self {
        match e {
            IpcError::Plant(e) => e,
            IpcError::NotRunning { .. } | IpcError::NoInfo { .. } => {
                PlantError::Lost(e.to_string())
            }
            e => PlantError::Other(e.to_string()),
        }
    }
}

/// Wraps an iceoryx2 error with what was being done.
fn iox<E: fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError {
    move |e| IpcError::Iceoryx {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// Checks a plant name: it becomes part of service and node names, so it is kept simple.
fn check_name(name: &str) -> Result<(), IpcError> {
    let fail = |reason| {
        Err(IpcError::InvalidName {
            name: name.to_string(),
            reason,
        })
    };
    if name.is_empty() {
        return fail("it is empty");
    }
    if name.len() > MAX_NAME_LEN {
        return fail("it is longer than 64 bytes");
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
    {
        return fail("only letters, digits, '-', '_' and '.' are allowed");
    }
    Ok(())
}

/// The names of one plant's services and node.
struct Names {
    plant: String,
    node: NodeName,
    telemetry: ServiceName,
    command: ServiceName,
    info: ServiceName,
}

impl Names {
    fn new(plant: &str) -> Result<Self, IpcError> {
        check_name(plant)?;
        let service = |suffix: &str| {
            let s = format!("alc/plant/{plant}/{suffix}");
            ServiceName::new(&s).map_err(iox(format!("service name '{s}'")))
        };
        Ok(Names {
            plant: plant.to_string(),
            node: node_name(plant)?,
            telemetry: service("telemetry")?,
            command: service("command")?,
            info: service("info")?,
        })
    }
}

/// The node name of plant `plant`.
fn node_name(plant: &str) -> Result<NodeName, IpcError> {
    let s = format!("plant/{plant}");
    NodeName::new(&s).map_err(iox(format!("node name '{s}'")))
}

/// The plant name in a telemetry service name, if it is one.
fn plant_of_telemetry_service(service: &str) -> Option<&str> {
    let plant = service
        .strip_prefix("alc/plant/")?
        .strip_suffix("/telemetry")?;
    check_name(plant).ok().map(|()| plant)
}

/// The iceoryx2 configuration every node and listing of this module uses.
///
/// An explicit configuration keeps iceoryx2 from searching for config files (and warning about
/// it), and iceoryx2's logger is set to errors only, unless `IOX2_LOG_LEVEL` says otherwise: it
/// writes to stderr, which would land on top of a terminal UI.
fn iox_config() -> &'static Config {
    static QUIET: Once = Once::new();
    static CONFIG: OnceLock<Config> = OnceLock::new();
    QUIET.call_once(|| set_log_level_from_env_or(LogLevel::Error));
    CONFIG.get_or_init(Config::default)
}

/// A monotonic-enough wall clock for latency stamps, in nanoseconds since the Unix epoch.
fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_checked() {
        assert!(check_name("rig-1_a.b").is_ok());
        for bad in ["", "a/b", "rig 1", &"x".repeat(65)] {
            let err = check_name(bad).unwrap_err().to_string();
            assert!(err.contains("invalid plant name"), "{err}");
        }
    }

    #[test]
    fn telemetry_service_names_are_parsed() {
        assert_eq!(
            plant_of_telemetry_service("alc/plant/rig1/telemetry"),
            Some("rig1")
        );
        assert_eq!(plant_of_telemetry_service("alc/plant/rig1/command"), None);
        assert_eq!(plant_of_telemetry_service("alc/plant/a/b/telemetry"), None);
        assert_eq!(plant_of_telemetry_service("other/rig1/telemetry"), None);
    }
}
