//! The replay plant: a recording played back as a plant of kind replay.

use std::path::{Path, PathBuf};
use std::time::Duration;

use alc_plant::{Ack, BLOCK_LEN, Command, Plant, PlantError, PlantInfo, PlantKind, SampleBlock};

use super::{RecordError, Recording};

/// Yields a recording's blocks in order, rebuilt bit for bit, and refuses every command.
///
/// After the last block, `next_block` fails with `PlantError::Lost` and [`ReplayPlant::ended`]
/// is true. It does no pacing: the IPC server paces it like any plant.
#[derive(Debug, Clone)]
pub struct ReplayPlant {
    recording: Recording,
    info: PlantInfo,
    next: usize,
    refusal: String,
}

impl ReplayPlant {
    /// Opens the recording in `dir`.
    pub fn open(dir: &Path) -> Result<ReplayPlant, RecordError> {
        Ok(ReplayPlant::new(Recording::open(dir)?))
    }

    /// Plays `recording`; the plant keeps the recorded name, with kind replay.
    pub fn new(recording: Recording) -> ReplayPlant {
        let mut info = recording.plant().clone();
        info.kind = PlantKind::Replay;
        let refusal = format!(
            "a replay plant cannot be commanded: it plays back recording '{}'",
            recording.dir().display()
        );
        ReplayPlant {
            recording,
            info,
            next: 0,
            refusal,
        }
    }

    /// Names the plant (e.g. after the name it is served under).
    pub fn set_name(&mut self, name: &str) {
        self.info.name = name.to_string();
    }

    /// Whether every block has been played.
    pub fn ended(&self) -> bool {
        self.next >= self.recording.blocks()
    }

    /// Blocks played so far.
    pub fn played(&self) -> usize {
        self.next
    }

    pub fn recording(&self) -> &Recording {
        &self.recording
    }

    fn dir(&self) -> PathBuf {
        self.recording.dir().to_path_buf()
    }

    /// The sample at which a command would take effect: the next block's first sample.
    fn next_sample(&self) -> u64 {
        match self.recording.block(self.next) {
            Some(b) => b.header.first_sample,
            None => self
                .recording
                .block(self.next.saturating_sub(1))
                .map_or(0, |b| b.header.first_sample + BLOCK_LEN as u64),
        }
    }
}

impl Plant for ReplayPlant {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        Ok(Ack::refused(command.id, self.next_sample(), &self.refusal))
    }

    fn next_block(&mut self, out: &mut SampleBlock, _timeout: Duration) -> Result<(), PlantError> {
        match self.recording.block(self.next) {
            Some(b) => {
                *out = b;
                self.next += 1;
                Ok(())
            }
            None => Err(PlantError::Lost(format!(
                "the recording '{}' has ended",
                self.dir().display()
            ))),
        }
    }
}
