//! The replay plant: a recording played back as a plant of kind replay.

use std::collections::VecDeque;
use std::path::Path;
use std::time::Duration;

use alc_plant::{Ack, BLOCK_LEN, Command, Plant, PlantError, PlantInfo, PlantKind, SampleBlock};

use super::reader::CHUNK_RECORDS;
use super::{RecordError, Recording};

/// Yields a recording's full-rate blocks in order, rebuilt as recorded, and refuses every
/// command. Idle time kept only as summaries (`idle.nc`) is not played: the blocks' sample
/// indices show the gap.
///
/// It reads a few blocks ahead of the one it yields, never the whole recording. After the
/// last block, `next_block` fails with `PlantError::Lost` and [`ReplayPlant::ended`] is true;
/// a block that cannot be read ends the replay the same way, with the reason. It does no
/// pacing: the IPC server paces it like any plant.
#[derive(Debug)]
pub struct ReplayPlant {
    recording: Recording,
    info: PlantInfo,
    /// Blocks read ahead, in order.
    ahead: VecDeque<SampleBlock>,
    /// The index of the next block to read from the file.
    next_read: usize,
    played: usize,
    /// The sample after the last block played.
    after_last: u64,
    refusal: String,
    failure: Option<String>,
}

impl ReplayPlant {
    /// Opens the recording in `dir`; a recording with no block at full rate is refused.
    pub fn open(dir: &Path) -> Result<ReplayPlant, RecordError> {
        let rec = Recording::open(dir)?;
        if rec.blocks() == 0 {
            return Err(RecordError::Format {
                path: dir.join(super::SAMPLES_FILE),
                reason: "it holds no block to play".into(),
            });
        }
        Ok(ReplayPlant::new(rec))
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
            ahead: VecDeque::new(),
            next_read: 0,
            played: 0,
            after_last: 0,
            refusal,
            failure: None,
        }
    }

    /// Names the plant (e.g. after the name it is served under).
    pub fn set_name(&mut self, name: &str) {
        self.info.name = name.to_string();
    }

    /// Whether every block has been played (or reading one failed).
    pub fn ended(&self) -> bool {
        self.failure.is_some() || self.played >= self.recording.blocks()
    }

    /// Blocks played so far.
    pub fn played(&self) -> usize {
        self.played
    }

    pub fn recording(&self) -> &Recording {
        &self.recording
    }

    /// Reads the next few blocks if none is held.
    fn fill(&mut self) {
        if !self.ahead.is_empty() || self.failure.is_some() {
            return;
        }
        let mut blocks = vec![SampleBlock::empty(); CHUNK_RECORDS];
        match self.recording.read_blocks(
            self.next_read,
            &mut blocks,
            &mut Vec::new(),
            &mut Vec::new(),
        ) {
            Ok(n) => {
                self.next_read += n;
                self.ahead.extend(blocks.into_iter().take(n));
            }
            Err(e) => self.failure = Some(format!("{e:#}")),
        }
    }

    /// The sample at which a command would take effect: the next block's first sample.
    fn next_sample(&mut self) -> u64 {
        self.fill();
        self.ahead
            .front()
            .map_or(self.after_last, |b| b.header.first_sample)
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
        self.fill();
        match self.ahead.pop_front() {
            Some(b) => {
                *out = b;
                self.played += 1;
                self.after_last = b.header.first_sample + BLOCK_LEN as u64;
                Ok(())
            }
            None => Err(PlantError::Lost(match &self.failure {
                Some(why) => format!(
                    "the recording '{}' cannot be read on: {why}",
                    self.recording.dir().display()
                ),
                None => format!(
                    "the recording '{}' has ended",
                    self.recording.dir().display()
                ),
            })),
        }
    }
}
