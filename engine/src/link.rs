//! The one place that sends a command to a plant with its id and hands the acknowledgement back
//! to the sequence (issue 11). The headless driver, the console and the CLI all send through a
//! `CommandLink`, so ids increase by one per command on every path, and a refusal always ends
//! the sequence's run and sends its all-stop.

use std::collections::VecDeque;

use alc_plant::{Ack, Command, CommandKind, Plant, PlantError};

use crate::sequence::Sequence;

/// Numbers the commands of one plant connection.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CommandLink {
    last_id: u64,
}

impl CommandLink {
    /// A link whose first command gets id 1.
    pub fn new() -> Self {
        CommandLink::default()
    }

    /// The id of the last command sent (0 before the first).
    pub fn last_id(&self) -> u64 {
        self.last_id
    }

    /// Sends one command with the next id and returns the plant's acknowledgement.
    pub fn send(&mut self, plant: &mut dyn Plant, kind: CommandKind) -> Result<Ack, PlantError> {
        self.last_id += 1;
        plant.command(Command {
            id: self.last_id,
            kind,
        })
    }

    /// Sends the sequence's commands in order. Each accepted acknowledgement tells the sequence
    /// from which sample the commands are in effect; a refusal ends the run, and the sequence's
    /// all-stop is sent instead of the rest. `seen` is told of every command and its answer
    /// (for logs and recordings). A transport error stops the sending and is returned.
    pub fn send_for(
        &mut self,
        plant: &mut dyn Plant,
        seq: &mut Sequence,
        cmds: Vec<CommandKind>,
        mut seen: impl FnMut(&Command, Result<&Ack, &PlantError>),
    ) -> Result<(), PlantError> {
        let mut queue = VecDeque::from(cmds);
        while let Some(kind) = queue.pop_front() {
            self.last_id += 1;
            let cmd = Command {
                id: self.last_id,
                kind,
            };
            match plant.command(cmd) {
                Ok(ack) => {
                    seen(&cmd, Ok(&ack));
                    if ack.accepted {
                        seq.commands_effective(ack.effective_sample);
                    } else {
                        queue.clear();
                        queue.extend(seq.refused(ack.reason()));
                    }
                }
                Err(e) => {
                    seen(&cmd, Err(&e));
                    return Err(e);
                }
            }
        }
        Ok(())
    }
}
