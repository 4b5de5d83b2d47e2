//! The reading side: `Recording::open` and the CSV export.

use std::io::Write;
use std::path::{Path, PathBuf};

use alc_plant::{CommandKind, PlantInfo, PlantKind, PlantLimits, SampleBlock};
use serde_json::Value;

use super::netcdf::NcFile;
use super::recorder::EVENT_VARS;
use super::{
    BLOCK, Channel, EVENTS_FILE, META_FILE, RESULT_FILE, RecordError, SAMPLES_FILE, kind_name,
};
use alc_engine::record::RunRecord;

/// What an event is.
// A command is kept as the plant seam defines it (the error values make it large); events are
// few, so boxing would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// A command sent; `None` for one whose values a recording does not keep (error values).
    Command(Option<CommandKind>),
    /// The plant's answer to a command.
    Ack { accepted: bool, reason: String },
    /// A stage of the sequence, with its label.
    Stage(String),
}

/// One record of `events.nc`.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub kind: EventKind,
    /// The kind code (see the attribute `kind_codes`).
    pub code: u32,
    pub command_id: u64,
    /// Commands: the sample after the last block seen; acks: the effective sample.
    pub sample_index: Option<u64>,
    /// Seconds since the Unix epoch.
    pub wall_time_s: f64,
}

/// A recording read back.
#[derive(Debug, Clone)]
pub struct Recording {
    dir: PathBuf,
    info: PlantInfo,
    channels: Vec<Channel>,
    /// Column k holds channel k, one value per sample record.
    columns: Vec<Vec<f64>>,
    /// Record index at which each complete block starts.
    block_starts: Vec<usize>,
    events: Vec<Event>,
    meta: Value,
    result: Option<Value>,
}

fn read_nc(path: &Path) -> Result<NcFile, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    NcFile::parse(bytes).map_err(|reason| RecordError::Format {
        path: path.to_path_buf(),
        reason,
    })
}

fn num(v: f64) -> Option<u64> {
    (v.is_finite() && v >= 0.0).then_some(v as u64)
}

impl Recording {
    /// Reads the recording in `dir`. A file whose last record is partly written reads without
    /// it, and a block cut short at the end is left out of [`Recording::blocks`].
    pub fn open(dir: &Path) -> Result<Recording, RecordError> {
        let spath = dir.join(SAMPLES_FILE);
        let samples = read_nc(&spath)?;
        let events = read_nc(&dir.join(EVENTS_FILE))?;
        let format = |reason: String| RecordError::Format {
            path: spath.clone(),
            reason,
        };
        let attr_num = |name: &str| {
            samples
                .attrs
                .get(name)
                .and_then(|a| a.number())
                .ok_or_else(|| format(format!("the global attribute '{name}' is missing")))
        };
        let sample_rate_hz = attr_num("sample_rate_hz")?;
        let accelerometers = attr_num("accelerometers")? as usize;
        let has_truth = attr_num("has_truth")? != 0.0;
        let meta: Value = std::fs::read_to_string(dir.join(META_FILE))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        let limit = |key: &str| meta["plant"]["limits"][key].as_f64().unwrap_or(f64::NAN);
        let info = PlantInfo {
            name: samples
                .attrs
                .get("plant_name")
                .and_then(|a| a.text())
                .unwrap_or("")
                .to_string(),
            kind: match samples.attrs.get("plant_kind").and_then(|a| a.text()) {
                Some("hardware") => PlantKind::Hardware,
                Some("replay") => PlantKind::Replay,
                _ => PlantKind::Sim,
            },
            sample_rate_hz,
            accelerometers,
            has_truth,
            limits: PlantLimits {
                shaker_force_n: attr_num("shaker_force_limit_n")?,
                coil_current_a: limit("coil_current_a"),
                nominal_gap_m: limit("nominal_gap_m"),
                touchdown_gap_m: limit("touchdown_gap_m"),
                accel_range_m_s2: limit("accel_range_m_s2"),
                housing_mass_kg: attr_num("housing_mass_kg")?,
            },
        };
        let channels = Channel::all(accelerometers);
        let mut columns = Vec::with_capacity(channels.len());
        for c in &channels {
            columns.push(
                samples
                    .doubles(&c.name())
                    .ok_or_else(|| format(format!("the variable '{}' is missing", c.name())))?,
            );
        }
        // Complete blocks: BLOCK consecutive records of one block sequence number.
        let seq = &columns[channels
            .iter()
            .position(|c| *c == Channel::BlockSeq)
            .unwrap_or(0)];
        let mut block_starts = Vec::new();
        let mut r = 0;
        while r + BLOCK <= seq.len() {
            if seq[r..r + BLOCK]
                .iter()
                .all(|&s| s.to_bits() == seq[r].to_bits())
            {
                block_starts.push(r);
                r += BLOCK;
            } else {
                r += 1;
            }
        }
        let events = read_events(&events, dir)?;
        let result = std::fs::read_to_string(dir.join(RESULT_FILE))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        Ok(Recording {
            dir: dir.to_path_buf(),
            info,
            channels,
            columns,
            block_starts,
            events,
            meta,
            result,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The recorded plant's description (its kind as recorded).
    pub fn plant(&self) -> &PlantInfo {
        &self.info
    }

    /// Sample records.
    pub fn samples(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// One channel by its variable name (e.g. `accel_0_m_s2`), one value per sample.
    pub fn channel(&self, name: &str) -> Option<&[f64]> {
        self.channels
            .iter()
            .position(|c| c.name() == name)
            .map(|k| self.columns[k].as_slice())
    }

    /// The variable names of the sample channels, in file order.
    pub fn channel_names(&self) -> Vec<String> {
        self.channels.iter().map(|c| c.name()).collect()
    }

    /// Complete blocks recorded.
    pub fn blocks(&self) -> usize {
        self.block_starts.len()
    }

    /// Block `k` rebuilt: every recorded channel bit for bit, the plant's missing
    /// accelerometers NaN.
    pub fn block(&self, k: usize) -> Option<SampleBlock> {
        let r0 = *self.block_starts.get(k)?;
        let mut b = SampleBlock::empty();
        b.header.sample_rate_hz = self.info.sample_rate_hz;
        for (c, col) in self.channels.iter().zip(&self.columns) {
            for i in 0..BLOCK {
                c.set(&mut b, i, col[r0 + i]);
            }
        }
        Some(b)
    }

    /// Wall time at which block `k` was received, in seconds since the Unix epoch.
    pub fn block_wall_time_s(&self, k: usize) -> Option<f64> {
        let r0 = *self.block_starts.get(k)?;
        self.channel("wall_time_s").map(|w| w[r0])
    }

    /// Every event, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// `meta.json` (Null when missing).
    pub fn meta(&self) -> &Value {
        &self.meta
    }

    /// `result.json`, if the recording was finished.
    pub fn result_json(&self) -> Option<&Value> {
        self.result.as_ref()
    }

    /// The measurement window the run used, if the recorder was told (`Recorder::record_window`).
    pub fn window(&self) -> Option<alc_engine::measure::SyncWindow> {
        let w = &self.meta["window"];
        Some(alc_engine::measure::SyncWindow {
            min_periods: u32::try_from(w["min_periods"].as_u64()?).ok()?,
            min_seconds: w["min_seconds"].as_f64()?,
        })
    }

    /// `result.json` as a run record, if it is one.
    pub fn run_record(&self) -> Option<RunRecord> {
        self.result
            .as_ref()
            .and_then(|v| serde_json::from_value(v.clone()).ok())
    }

    /// Index of the record holding absolute sample `sample`, if it was recorded.
    pub(crate) fn record_of_sample(&self, sample: u64) -> Option<usize> {
        let idx = self.channel("sample_index")?;
        let target = sample as f64;
        let r = idx.partition_point(|&s| s < target);
        (idx.get(r) == Some(&target)).then_some(r)
    }
}

fn read_events(f: &NcFile, dir: &Path) -> Result<Vec<Event>, RecordError> {
    let path = dir.join(EVENTS_FILE);
    let mut cols = Vec::new();
    for (name, _, _) in EVENT_VARS {
        cols.push(f.doubles(name).ok_or_else(|| RecordError::Format {
            path: path.clone(),
            reason: format!("the variable '{name}' is missing"),
        })?);
    }
    let texts = f
        .texts("text")
        .unwrap_or_else(|| vec![String::new(); f.records]);
    let mut out = Vec::with_capacity(f.records);
    for r in 0..f.records {
        let v = |k: usize| cols[k][r];
        let code = v(0) as u32;
        let kind = match code {
            20 => EventKind::Ack {
                accepted: v(4) == 1.0,
                reason: texts[r].clone(),
            },
            30 => EventKind::Stage(texts[r].clone()),
            _ => EventKind::Command(match code {
                1 => Some(CommandKind::Levitate { on: v(5) == 1.0 }),
                2 => Some(CommandKind::SetFrequency { freq_rad_s: v(6) }),
                3 => Some(CommandKind::Excitation {
                    amplitude_n: v(7),
                    phase_deg: v(8),
                    static_n: v(9),
                }),
                4 => Some(CommandKind::Cancellation {
                    amplitude_n: v(7),
                    phase_deg: v(8),
                }),
                5 => Some(CommandKind::AllStop),
                6 => Some(CommandKind::Heartbeat),
                7 => texts[r]
                    .parse()
                    .ok()
                    .map(|seed| CommandKind::ErrorSeed { seed }),
                9 => Some(CommandKind::Reset),
                _ => None,
            }),
        };
        out.push(Event {
            kind,
            code,
            command_id: num(v(1)).unwrap_or(0),
            sample_index: num(v(2)),
            wall_time_s: v(3),
        });
    }
    Ok(out)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes `samples.csv` (one row per sample, one column per channel, headers with SI unit
/// suffixes) and `events.csv` into `out_dir`. Numbers are written in Rust's shortest exact
/// form, so they read back bit for bit; missing values are `NaN`.
pub fn export_csv(recording_dir: &Path, out_dir: &Path) -> Result<(), RecordError> {
    let rec = Recording::open(recording_dir)?;
    std::fs::create_dir_all(out_dir).map_err(|source| RecordError::Write {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let spath = out_dir.join("samples.csv");
    let werr = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RecordError::Write { path, source }
    };
    let mut w = std::io::BufWriter::new(std::fs::File::create(&spath).map_err(werr(&spath))?);
    writeln!(w, "{}", rec.channel_names().join(",")).map_err(werr(&spath))?;
    let mut line = String::new();
    for r in 0..rec.samples() {
        line.clear();
        for (k, col) in rec.columns.iter().enumerate() {
            if k > 0 {
                line.push(',');
            }
            line.push_str(&col[r].to_string());
        }
        line.push('\n');
        w.write_all(line.as_bytes()).map_err(werr(&spath))?;
    }
    w.flush().map_err(werr(&spath))?;
    let epath = out_dir.join("events.csv");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&epath).map_err(werr(&epath))?);
    writeln!(
        w,
        "kind,command_id,sample_index,wall_time_s,accepted,levitate_on,freq_rad_s,amplitude_n,\
         phase_deg,static_n,seed,text"
    )
    .map_err(werr(&epath))?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
    for e in &rec.events {
        let (mut on, mut freq, mut amp, mut ph, mut st, mut seed) =
            (None, None, None, None, None, None);
        let mut accepted = None;
        let mut text = String::new();
        match &e.kind {
            EventKind::Command(Some(c)) => match *c {
                CommandKind::Levitate { on: o } => on = Some(f64::from(u8::from(o))),
                CommandKind::SetFrequency { freq_rad_s } => freq = Some(freq_rad_s),
                CommandKind::Excitation {
                    amplitude_n,
                    phase_deg,
                    static_n,
                } => {
                    amp = Some(amplitude_n);
                    ph = Some(phase_deg);
                    st = Some(static_n);
                }
                CommandKind::Cancellation {
                    amplitude_n,
                    phase_deg,
                } => {
                    amp = Some(amplitude_n);
                    ph = Some(phase_deg);
                }
                CommandKind::ErrorSeed { seed: s } => {
                    seed = Some(s as f64);
                    text = s.to_string();
                }
                _ => {}
            },
            EventKind::Command(None) => {}
            EventKind::Ack {
                accepted: a,
                reason,
            } => {
                accepted = Some(f64::from(u8::from(*a)));
                text = reason.clone();
            }
            EventKind::Stage(label) => text = label.clone(),
        }
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            kind_name(e.code),
            e.command_id,
            e.sample_index.map_or(String::new(), |s| s.to_string()),
            e.wall_time_s,
            opt(accepted),
            opt(on),
            opt(freq),
            opt(amp),
            opt(ph),
            opt(st),
            opt(seed),
            csv_field(&text)
        )
        .map_err(werr(&epath))?;
    }
    w.flush().map_err(werr(&epath))
}
