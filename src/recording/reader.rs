//! The reading side: `Recording::open` and the CSV export.

use std::path::{Path, PathBuf};

use alc_plant::{
    CommandCode, CommandKind, CommandParams, PlantInfo, PlantKind, PlantLimits, SampleBlock,
};
use serde_json::Value;

use super::netcdf::NcFile;
use super::recorder::{EVENT_VARS, FIRST_PARAM_VAR, carried_params, command_row, param_index};
use super::{
    ACK_CODE, BLOCK, Channel, EVENTS_FILE, META_FILE, RESULT_FILE, RecordError, SAMPLES_FILE,
    STAGE_CODE, kind_name,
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
    NcFile::parse(bytes).map_err(|source| RecordError::Netcdf {
        path: path.to_path_buf(),
        source,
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
                // Recordings before these limits were kept read them as unknown.
                freq_min_rad_s: limit("freq_min_rad_s"),
                freq_max_rad_s: limit("freq_max_rad_s"),
                static_min_n: limit("static_min_n"),
                static_max_n: limit("static_max_n"),
                design_preload_n: limit("design_preload_n"),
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
            ACK_CODE => EventKind::Ack {
                accepted: v(4) == 1.0,
                reason: texts[r].clone(),
            },
            STAGE_CODE => EventKind::Stage(texts[r].clone()),
            _ => EventKind::Command(CommandCode::from_code(code).and_then(|c| {
                command_of(
                    c,
                    |name| param_index(name).map_or(f64::NAN, |i| v(FIRST_PARAM_VAR + i)),
                    &texts[r],
                )
            })),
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

/// The command of an event of kind `code`: its parameters from the variables of their names
/// (`var`), the seed from the text (exact where the variable is not). `None` for error values,
/// which a recording does not keep, and for a seed that is not a number.
pub(crate) fn command_of(
    code: CommandCode,
    var: impl Fn(&str) -> f64,
    text: &str,
) -> Option<CommandKind> {
    if code.has_error_values() {
        return None;
    }
    let mut p = CommandParams::default();
    if code.has_flag() {
        p.on = var("levitate_on") == 1.0;
    }
    for (x, name) in p.floats.iter_mut().zip(code.float_params()) {
        *x = var(name);
    }
    if code.has_seed() {
        p.seed = text.parse().ok()?;
    }
    Some(CommandKind::from_params(code, &p))
}

/// A number in Rust's shortest exact form (`NaN` for a missing one).
fn number(v: f64) -> String {
    v.to_string()
}

/// Writes `samples.csv` (one row per sample, one column per channel, headers with SI unit
/// suffixes) and `events.csv` into `out_dir`, with the `csv` crate (a field is quoted only when
/// it holds a comma, a quote or a line break). Numbers are written in Rust's shortest exact
/// form, so they read back bit for bit; missing values are `NaN` in samples and empty in events.
pub fn export_csv(recording_dir: &Path, out_dir: &Path) -> Result<(), RecordError> {
    let rec = Recording::open(recording_dir)?;
    std::fs::create_dir_all(out_dir).map_err(|source| RecordError::Write {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let spath = out_dir.join("samples.csv");
    let mut w = csv_writer(&spath)?;
    let werr = csv_error(&spath);
    w.write_record(rec.channel_names()).map_err(&werr)?;
    let mut row: Vec<String> = Vec::with_capacity(rec.columns.len());
    for r in 0..rec.samples() {
        row.clear();
        row.extend(rec.columns.iter().map(|col| number(col[r])));
        w.write_record(&row).map_err(&werr)?;
    }
    w.flush().map_err(io_error(&spath))?;

    let epath = out_dir.join("events.csv");
    let mut w = csv_writer(&epath)?;
    let werr = csv_error(&epath);
    let header: Vec<&str> = EVENT_VARS
        .iter()
        .map(|(name, _, _)| *name)
        .chain(["text"])
        .collect();
    w.write_record(&header).map_err(&werr)?;
    // A value that does not apply is an empty field.
    let opt = |v: Option<f64>| v.map_or(String::new(), number);
    for e in &rec.events {
        let mut params = [None; 6];
        let mut accepted = None;
        let mut text = String::new();
        match &e.kind {
            EventKind::Command(Some(c)) => {
                let (_, values, t) = command_row(c);
                for ((p, v), carried) in params.iter_mut().zip(values).zip(carried_params(c.code()))
                {
                    *p = carried.then_some(v);
                }
                text = t;
            }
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
        let mut row = vec![
            kind_name(e.code).to_string(),
            e.command_id.to_string(),
            e.sample_index.map_or(String::new(), |s| s.to_string()),
            number(e.wall_time_s),
            opt(accepted),
        ];
        row.extend(params.into_iter().map(opt));
        row.push(text);
        w.write_record(&row).map_err(&werr)?;
    }
    w.flush().map_err(io_error(&epath))
}

/// A CSV writer of a new file at `path`.
fn csv_writer(path: &Path) -> Result<csv::Writer<std::fs::File>, RecordError> {
    csv::Writer::from_path(path).map_err(csv_error(path))
}

/// Wraps a CSV error of the file `path` (writing fails only by I/O; `csv` keeps its error as
/// the I/O error's inner error).
fn csv_error(path: &Path) -> impl Fn(csv::Error) -> RecordError + '_ {
    move |e| RecordError::Write {
        path: path.to_path_buf(),
        source: e.into(),
    }
}

/// Wraps an I/O error of the file `path`.
fn io_error(path: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Write {
        path: path.to_path_buf(),
        source,
    }
}
