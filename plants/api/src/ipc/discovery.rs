//! Which plants run now, and who runs and commands them.
//!
//! A plant runs when its telemetry service exists *and* a live node named `plant/<name>` has it
//! open: a service alone is no proof, since consoles keep the services of a dead plant open, and
//! a crashed plant leaves its node behind as dead until someone cleans it up.
//!
//! Each plant also publishes who it is on `alc/plant/<name>/about` (history 1, [`PlantAbout`]):
//! the user and host it runs as, its process id and start time, the profile it serves (the
//! bearing of a simulation), and who holds its control lease ([`LeaseHolder`]: the node name
//! and process id of the commanding console, and whether the plant's watchdog found it silent).
//! The server publishes a new record whenever the holder or its silence changes. A console
//! names its node `alc/console/<user>@<host>` ([`console_node_name`]), so the holder's user
//! and host come from the plant's own view of its command port. A plant that publishes no
//! record (an older build) is listed without one.

use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Pattern;

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;

use super::wire::{WireAck, WireCommand, WireInfo};
use super::{IpcError, Names, Pace, iox, iox_config, node_name, plant_of_telemetry_service};
use crate::{PROTOCOL_VERSION, PlantError, PlantKind};

/// How long discovery waits for a plant's description.
const INFO_WAIT: Duration = Duration::from_millis(100);

/// A running plant, as [`list_plants`] finds it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantEntry {
    /// The name it is served as (`alc/plant/<name>/…`).
    pub name: String,
    pub kind: PlantKind,
    /// Sample rate, in hertz.
    pub sample_rate_hz: f64,
    pub pace: Pace,
    /// Whether a console holds the control lease.
    pub controlled: bool,
    /// Process id of the plant.
    pub pid: u32,
    /// Who runs and commands it; `None` when the plant publishes no record.
    pub about: Option<PlantAbout>,
}

/// Who runs a plant and who commands it, as the plant publishes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlantAbout {
    /// The user the plant process runs as.
    pub user: String,
    /// The host it runs on.
    pub host: String,
    pub pid: u32,
    /// When it started, in seconds since the Unix epoch.
    pub started_unix_s: u64,
    /// What it serves: a simulation's bearing, a bridge's controller (free text).
    pub profile: String,
    /// The console that holds the control lease, if one does.
    pub holder: Option<LeaseHolder>,
}

/// The console that holds a plant's control lease, as the plant sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeaseHolder {
    /// `user@host` of the console (its node name without `alc/console/`; a client that named
    /// its node otherwise shows that name).
    pub who: String,
    pub pid: u32,
    /// The plant's watchdog found it silent (no heartbeat within the lease timeout) and
    /// ramped the shakers down; it still holds the command port.
    pub silent: bool,
}

impl std::fmt::Display for LeaseHolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} pid {}", self.who, self.pid)?;
        if self.silent {
            write!(f, " (silent)")?;
        }
        Ok(())
    }
}

/// The node-name prefix of a console; the rest is `user@host`.
const CONSOLE_NODE: &str = "alc/console/";

/// The user this process runs as: `$USER`, `$LOGNAME`, else `uid <n>`.
pub fn this_user() -> String {
    let env = |k| std::env::var(k).ok().filter(|v: &String| !v.is_empty());
    env("USER").or_else(|| env("LOGNAME")).unwrap_or_else(|| {
        std::fs::read_to_string("/proc/self/status")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("Uid:"))
                    .and_then(|l| l.split_whitespace().next().map(|u| format!("uid {u}")))
            })
            .unwrap_or_else(|| "unknown".into())
    })
}

/// The name of this host (`/proc/sys/kernel/hostname`, `/etc/hostname`, else `localhost`).
pub fn this_host() -> String {
    ["/proc/sys/kernel/hostname", "/etc/hostname"]
        .iter()
        .find_map(|p| {
            std::fs::read_to_string(p)
                .ok()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
        })
        .unwrap_or_else(|| "localhost".into())
}

/// The node name a console connects with: `alc/console/<user>@<host>`, cut to what a node
/// name holds, so that a plant can say who holds its lease.
pub fn console_node_name() -> String {
    let mut s = format!("{CONSOLE_NODE}{}@{}", this_user(), this_host());
    cut(&mut s, NodeName::max_len());
    s
}

/// Who holds the lease, from the holder's node name.
fn who_of(node: &str) -> String {
    node.strip_prefix(CONSOLE_NODE).unwrap_or(node).to_string()
}

/// Cuts `s` to at most `n` bytes, at a character boundary.
fn cut(s: &mut String, n: usize) {
    let mut end = s.len().min(n);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s.truncate(end);
}

const ABOUT_USER: usize = 32;
const ABOUT_HOST: usize = 64;
const ABOUT_TEXT: usize = 96;
const HOLDER_NONE: u32 = 0;
const HOLDER_HEARD: u32 = 1;
const HOLDER_SILENT: u32 = 2;

/// [`PlantAbout`] on the wire: numbers and byte strings with their lengths, checked on receipt.
/// No padding: the `u64` first, then eight `u32`, then byte arrays of a multiple of 8 bytes.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("alc::PlantAbout")]
pub(super) struct WireAbout {
    pub started_unix_s: u64,
    pub protocol_version: u32,
    pub pid: u32,
    pub holder_state: u32,
    pub holder_pid: u32,
    pub user_len: u32,
    pub host_len: u32,
    pub profile_len: u32,
    pub holder_len: u32,
    pub user: [u8; ABOUT_USER],
    pub host: [u8; ABOUT_HOST],
    pub profile: [u8; ABOUT_TEXT],
    pub holder: [u8; ABOUT_TEXT],
}

/// `s` into `N` bytes (cut at a character boundary) and its length.
fn bytes<const N: usize>(s: &str) -> ([u8; N], u32) {
    let mut s = s.to_string();
    cut(&mut s, N);
    let mut out = [0; N];
    out[..s.len()].copy_from_slice(s.as_bytes());
    (out, s.len() as u32)
}

/// The text of `len` bytes of `b`, checked.
fn text(what: &str, b: &[u8], len: u32) -> Result<String, PlantError> {
    b.get(..len as usize)
        .and_then(|b| std::str::from_utf8(b).ok())
        .map(str::to_string)
        .ok_or_else(|| {
            PlantError::Malformed(format!("plant about: {what} of length '{len}' is not text"))
        })
}

impl WireAbout {
    pub fn new(about: &PlantAbout) -> Self {
        let (user, user_len) = bytes(&about.user);
        let (host, host_len) = bytes(&about.host);
        let (profile, profile_len) = bytes(&about.profile);
        let (holder, holder_len) = bytes(about.holder.as_ref().map_or("", |h| &h.who));
        WireAbout {
            started_unix_s: about.started_unix_s,
            protocol_version: PROTOCOL_VERSION,
            pid: about.pid,
            holder_state: match &about.holder {
                None => HOLDER_NONE,
                Some(h) if h.silent => HOLDER_SILENT,
                Some(_) => HOLDER_HEARD,
            },
            holder_pid: about.holder.as_ref().map_or(0, |h| h.pid),
            user_len,
            host_len,
            profile_len,
            holder_len,
            user,
            host,
            profile,
            holder,
        }
    }

    pub fn decode(&self) -> Result<PlantAbout, PlantError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(PlantError::ProtocolMismatch {
                ours: PROTOCOL_VERSION,
                theirs: self.protocol_version,
            });
        }
        let silent = match self.holder_state {
            HOLDER_NONE => None,
            HOLDER_HEARD => Some(false),
            HOLDER_SILENT => Some(true),
            s => {
                return Err(PlantError::Malformed(format!(
                    "plant about: unknown holder state '{s}'"
                )));
            }
        };
        let who = text("holder", &self.holder, self.holder_len)?;
        Ok(PlantAbout {
            user: text("user", &self.user, self.user_len)?,
            host: text("host", &self.host, self.host_len)?,
            pid: self.pid,
            started_unix_s: self.started_unix_s,
            profile: text("profile", &self.profile, self.profile_len)?,
            holder: silent.map(|silent| LeaseHolder {
                who,
                pid: self.holder_pid,
                silent,
            }),
        })
    }
}

/// The name of a plant's about service.
fn about_service(plant: &str) -> Result<ServiceName, IpcError> {
    let s = format!("alc/plant/{plant}/about");
    ServiceName::new(&s).map_err(iox(format!("service name '{s}'")))
}

/// The server's side of the about record: publishes it, and again when the holder changes.
pub(super) struct AboutPublisher {
    publisher: Publisher<ipc::Service, WireAbout, ()>,
    about: PlantAbout,
}

impl AboutPublisher {
    /// Opens the about service of `plant` and publishes the record with no holder.
    pub fn create(
        node: &Node<ipc::Service>,
        plant: &str,
        profile: &str,
        max_consoles: usize,
    ) -> Result<Self, IpcError> {
        let service = node
            .service_builder(&about_service(plant)?)
            .publish_subscribe::<WireAbout>()
            .max_publishers(1)
            .max_subscribers(2 * max_consoles)
            .max_nodes(2 * max_consoles + 4)
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .open_or_create()
            .map_err(iox("open the about service"))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(iox("create the about publisher"))?;
        let started_unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let about = PlantAbout {
            user: this_user(),
            host: this_host(),
            pid: std::process::id(),
            started_unix_s,
            profile: profile.to_string(),
            holder: None,
        };
        publisher
            .send_copy(WireAbout::new(&about))
            .map_err(iox("publish the about record"))?;
        Ok(AboutPublisher { publisher, about })
    }

    /// Hands the record to consoles that just subscribed.
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }

    /// The lease holder is now `holder`: published when it changed.
    pub fn set_holder(&mut self, holder: Option<LeaseHolder>) {
        if self.about.holder != holder {
            self.about.holder = holder;
            let _ = self.publisher.send_copy(WireAbout::new(&self.about));
        }
    }

    /// Whether the record names a holder.
    pub fn holder(&self) -> Option<&LeaseHolder> {
        self.about.holder.as_ref()
    }
}

/// The holder of node `node_id` among `nodes` (of the command service): its name and pid.
pub(super) fn holder_node(
    state: &NodeState<ipc::Service>,
    node_id: &UniqueNodeId,
) -> Option<(String, u32)> {
    match state {
        NodeState::Alive(view) if view.id() == node_id => view
            .details()
            .as_ref()
            .map(|d| (who_of(d.name().as_str()), d.process_id().value() as u32)),
        _ => None,
    }
}

/// Lists the plants that run now, sorted by name.
///
/// A plant that is starting or stopping while the list is taken may be missing.
pub fn list_plants() -> Result<Vec<PlantEntry>, IpcError> {
    let cfg = iox_config();
    let mut running = Vec::new();
    ipc::Service::list(cfg, |service| {
        let name = service.static_details.name().as_str();
        if let (Pattern::PublishSubscribe(_), Some(plant)) = (
            service.static_details.messaging_pattern(),
            plant_of_telemetry_service(name),
        ) && let Ok(node) = node_name(plant)
            && let Some(pid) = service
                .dynamic_details
                .as_ref()
                .and_then(|d| alive_pid(&d.nodes, &node))
        {
            running.push((plant.to_string(), pid));
        }
        CallbackProgression::Continue
    })
    .map_err(iox("list the services"))?;
    if running.is_empty() {
        return Ok(Vec::new());
    }
    let node = discovery_node()?;
    let mut entries = Vec::new();
    for (plant, pid) in running {
        if let Some(entry) = entry(&node, &Names::new(&plant)?, pid) {
            entries.push(entry);
        }
    }
    entries.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(entries)
}

/// Reads a running plant's description and lease state; `None` when it went away meanwhile.
fn entry(node: &Node<ipc::Service>, names: &Names, pid: u32) -> Option<PlantEntry> {
    let info = node
        .service_builder(&names.info)
        .publish_subscribe::<WireInfo>()
        .open()
        .ok()?;
    let subscriber = info.subscriber_builder().history_request(1).create().ok()?;
    let command = node
        .service_builder(&names.command)
        .request_response::<WireCommand, WireAck>()
        .open()
        .ok()?;
    // Subscribed before the plant is woken, so that its about record arrives while its
    // description is waited for.
    let about = about_subscriber(node, &names.plant);
    // Wake the plant: it hands its description to new subscribers on its next pass.
    if let Ok(events) = node.service_builder(&names.command).event().open()
        && let Ok(notifier) = events.notifier_builder().create()
    {
        let _ = notifier.notify();
    }
    let deadline = Instant::now() + INFO_WAIT;
    let wire = loop {
        if let Ok(Some(sample)) = subscriber.receive() {
            break *sample.payload();
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let info = wire.decode().ok()?;
    let about = about.and_then(|s| receive_about(&s, Instant::now() + ABOUT_WAIT));
    Some(PlantEntry {
        name: names.plant.clone(),
        kind: info.info.kind,
        sample_rate_hz: info.info.sample_rate_hz,
        pace: info.pace,
        controlled: command.dynamic_config().number_of_clients() > 0,
        pid,
        about,
    })
}

/// Who holds the lease of the running plant `name`, as its about record says; `None` when
/// no console does or the plant publishes no record.
pub fn lease_holder(name: &str) -> Result<Option<LeaseHolder>, IpcError> {
    Ok(plant_about(name)?.and_then(|a| a.holder))
}

/// The about record of the running plant `name`; `None` when it publishes none.
pub fn plant_about(name: &str) -> Result<Option<PlantAbout>, IpcError> {
    let names = Names::new(name)?;
    Ok(read_about(&discovery_node()?, &names.plant))
}

/// The node a listing reads the plants' services with.
fn discovery_node() -> Result<Node<ipc::Service>, IpcError> {
    NodeBuilder::new()
        .name(&NodeName::new("alc/discovery").map_err(iox("node name"))?)
        .config(iox_config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("create the discovery node"))
}

/// How long a listing waits for an about record once the description came (the plant hands
/// it to new subscribers every 20 ms).
const ABOUT_WAIT: Duration = Duration::from_millis(40);

/// Reads a plant's about record; `None` when it publishes none (or it is malformed).
fn read_about(node: &Node<ipc::Service>, plant: &str) -> Option<PlantAbout> {
    receive_about(&about_subscriber(node, plant)?, Instant::now() + INFO_WAIT)
}

/// A subscriber of a plant's about record; `None` when it publishes none.
fn about_subscriber(
    node: &Node<ipc::Service>,
    plant: &str,
) -> Option<iceoryx2::port::subscriber::Subscriber<ipc::Service, WireAbout, ()>> {
    let service = node
        .service_builder(&about_service(plant).ok()?)
        .publish_subscribe::<WireAbout>()
        .open()
        .ok()?;
    service
        .subscriber_builder()
        .history_request(1)
        .create()
        .ok()
}

/// The about record `subscriber` receives by `deadline`.
fn receive_about(
    subscriber: &iceoryx2::port::subscriber::Subscriber<ipc::Service, WireAbout, ()>,
    deadline: Instant,
) -> Option<PlantAbout> {
    loop {
        if let Ok(Some(sample)) = subscriber.receive() {
            return sample.payload().decode().ok();
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The state of the node of a plant, as its telemetry service sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum PlantNode {
    Alive { pid: u32 },
    Dead { pid: u32 },
    Absent,
}

/// Looks up the plant's node among the nodes of its telemetry service.
pub(super) fn plant_node(names: &Names) -> Result<PlantNode, IpcError> {
    let details = ipc::Service::details(
        &names.telemetry,
        iox_config(),
        MessagingPattern::PublishSubscribe,
    )
    .map_err(iox("read the telemetry service"))?;
    let Some(nodes) = details.and_then(|d| d.dynamic_details).map(|d| d.nodes) else {
        return Ok(PlantNode::Absent);
    };
    if let Some(pid) = alive_pid(&nodes, &names.node) {
        return Ok(PlantNode::Alive { pid });
    }
    Ok(nodes
        .iter()
        .find_map(|state| match state {
            NodeState::Dead(view) => pid_if_named(view.details(), &names.node),
            _ => None,
        })
        .map_or(PlantNode::Absent, |pid| PlantNode::Dead { pid }))
}

fn alive_pid(nodes: &[NodeState<ipc::Service>], name: &NodeName) -> Option<u32> {
    nodes.iter().find_map(|state| match state {
        NodeState::Alive(view) => pid_if_named(view.details(), name),
        _ => None,
    })
}

fn pid_if_named(details: &Option<iceoryx2::node::NodeDetails>, name: &NodeName) -> Option<u32> {
    details
        .as_ref()
        .filter(|d| d.name() == name)
        .map(|d| d.process_id().value() as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn about(holder: Option<LeaseHolder>) -> PlantAbout {
        PlantAbout {
            user: "alice".into(),
            host: "rig-pc".into(),
            pid: 4242,
            started_unix_s: 1_800_000_000,
            profile: "bearing soft".into(),
            holder,
        }
    }

    #[test]
    fn the_about_record_round_trips_and_is_checked() {
        for holder in [
            None,
            Some(LeaseHolder {
                who: "bob@desk".into(),
                pid: 7,
                silent: false,
            }),
            Some(LeaseHolder {
                who: "bob@desk".into(),
                pid: 7,
                silent: true,
            }),
        ] {
            let a = about(holder);
            assert_eq!(WireAbout::new(&a).decode().unwrap(), a);
        }
        let mut w = WireAbout::new(&about(None));
        w.holder_state = 9;
        assert!(w.decode().unwrap_err().to_string().contains("'9'"));
        let mut w = WireAbout::new(&about(None));
        w.user_len = 200;
        assert!(w.decode().unwrap_err().to_string().contains("user"));
        let mut w = WireAbout::new(&about(None));
        w.protocol_version += 1;
        assert!(matches!(
            w.decode(),
            Err(PlantError::ProtocolMismatch { .. })
        ));
        // Too long a text is cut at a character boundary.
        let mut long = about(None);
        long.profile = "é".repeat(100);
        let back = WireAbout::new(&long).decode().unwrap();
        assert_eq!(back.profile, "é".repeat(ABOUT_TEXT / 2));
    }

    #[test]
    fn a_console_names_its_node_by_user_and_host() {
        let n = console_node_name();
        assert!(n.starts_with(CONSOLE_NODE) && n.contains('@'), "{n}");
        assert!(NodeName::new(&n).is_ok());
        assert_eq!(who_of(&n), format!("{}@{}", this_user(), this_host()));
        assert_eq!(who_of("alc/console"), "alc/console");
        let h = LeaseHolder {
            who: "bob@desk".into(),
            pid: 7,
            silent: true,
        };
        assert_eq!(h.to_string(), "bob@desk pid 7 (silent)");
    }
}
