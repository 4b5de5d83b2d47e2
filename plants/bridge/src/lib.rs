//! `alc-bridge`: the rig's real-time controller, reached over UDP, served as a plant (DESIGN §9).
//!
//! On the real rig the 10 kHz magnetic loop and the DAQ run on a real-time controller. This crate
//! speaks the small, versioned binary protocol of `PROTOCOL.md` to it:
//!
//! - [`frame`]: the frame codec, `encode` and `decode` of every message type, with length, magic,
//!   version, CRC-32C and SipHash-2-4 MAC checks ([`siphash`], the key of [`load_key`]); it never
//!   panics on any input; [`frame::ReplayWindow`] tells fresh replay counters from replayed ones;
//! - [`UdpPlant`]: the bridge's side, an `alc_plant::Plant` over the protocol (kind: hardware):
//!   it connects with HELLO, reassembles block fragments within a bounded window, flags gaps with
//!   `GAP_BEFORE` (never interpolating), retransmits commands until they are acknowledged, keeps
//!   the controller's watchdog fed with heartbeats from a thread of its own, refuses bad, forged,
//!   replayed and foreign-session frames, and outlives its controller: a restart, a silence or a
//!   stall is flagged in the blocks (`CONTROLLER_RESTARTED`, `CONTROLLER_SILENT`) and it
//!   reconnects by itself;
//! - [`ControllerEmulator`]: the controller's side over any plant (in-process simulation, or a
//!   mock in tests), paced or lockstep, one bridge session at a time, with its watchdog and
//!   injected faults (loss, reordering, delay, corruption, restart), so that the whole chain runs
//!   on loopback.
//!
//! `c/` holds the controller's codec in C99, which the tests check against [`frame`].
//!
//! This crate knows nothing of iceoryx2 or physics: the `alc-bridge` binary serves a [`UdpPlant`]
//! through `alc_plant::ipc`, and the emulator computes nothing itself.

pub mod client;
mod crc;
pub mod emulator;
pub mod frame;
mod key;
pub mod siphash;

pub use client::{LinkStatus, REASSEMBLY_WINDOW, UdpConfig, UdpPlant, UdpStats};
pub use crc::crc32c;
pub use emulator::{
    ControllerEmulator, EmulatorConfig, EmulatorHandle, EmulatorStats, FaultConfig,
    RESTART_COMMAND_ID, WATCHDOG_COMMAND_ID,
};
pub use key::{KeyError, load_key};
pub use siphash::Key;

/// Id of the all-stop `alc-bridge` sends the controller when it is told to end.
pub const SHUTDOWN_COMMAND_ID: u64 = u64::MAX - 2;

/// How fast the emulator produces blocks: the seam's one `Pace`.
pub use alc_plant::Pace;
use alc_plant::PlantError;

/// Errors of setting up and running either side of the protocol.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{what}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error("the emulator has stopped: {0}")]
    Stopped(String),
    #[error("the controller at {controller} is taken by another bridge: {text}")]
    Taken {
        controller: std::net::SocketAddr,
        text: String,
    },
    #[error(transparent)]
    Plant(#[from] PlantError),
}

impl From<BridgeError> for PlantError {
    fn from(e: BridgeError) -> Self {
        match e {
            BridgeError::Plant(e) => e,
            e => PlantError::Other(alc_plant::error_chain(&e)),
        }
    }
}

/// Wraps an I/O error with what was being done.
fn io_error(what: &str) -> impl FnOnce(std::io::Error) -> BridgeError + '_ {
    move |source| BridgeError::Io {
        what: what.to_string(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An I/O error says what was being done and its cause once, through the source chain
    /// (`{:#}`, `error_chain`) and in the plant error it becomes.
    #[test]
    fn an_io_error_prints_its_cause_once() {
        let e = io_error("bind the controller socket")(std::io::Error::new(
            std::io::ErrorKind::AddrInUse,
            "address in use",
        ));
        let text = alc_plant::error_chain(&e);
        assert_eq!(text, "bind the controller socket: address in use");
        match PlantError::from(e) {
            PlantError::Other(t) => assert_eq!(t, text),
            other => panic!("{other:?}"),
        }
    }
}
