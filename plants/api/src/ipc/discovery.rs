//! Which plants run now.
//!
//! A plant runs when its telemetry service exists *and* a live node named `plant/<name>` has it
//! open: a service alone is no proof, since consoles keep the services of a dead plant open, and
//! a crashed plant leaves its node behind as dead until someone cleans it up.

use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Pattern;

use super::wire::{WireAck, WireCommand, WireInfo};
use super::{IpcError, Names, Pace, iox, iox_config, node_name, plant_of_telemetry_service};
use crate::PlantKind;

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
    let node = NodeBuilder::new()
        .name(&NodeName::new("alc/discovery").map_err(iox("node name"))?)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox("create the discovery node"))?;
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
    Some(PlantEntry {
        name: names.plant.clone(),
        kind: info.info.kind,
        sample_rate_hz: info.info.sample_rate_hz,
        pace: info.pace,
        controlled: command.dynamic_config().number_of_clients() > 0,
        pid,
    })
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
