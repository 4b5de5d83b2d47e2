//! The reading side: `Recording::open` and the CSV export.

use std::path::{Path, PathBuf};

use alc_plant::{
    CommandCode, CommandKind, CommandParams, MAX_ACCELEROMETERS, PlantInfo, PlantKind, PlantLimits,
    SampleBlock,
};
use serde_json::Value;

use super::netcdf::{NcFile, NcType};
use super::recorder::{
    EVENT_VARS, FIRST_PARAM_VAR, IDLE_STATS, carried_params, command_row, param_index,
};
use super::{
    ACK_CODE, BLOCK, Channel, EVENT_TEXT_LEN, EVENTS_FILE, FORMAT_VERSION, IDLE_FILE, META_FILE,
    RESULT_FILE, RecordError, SAMPLES_FILE, STAGE_CODE, kind_name,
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

/// A recording opened for reading. It holds the events (a few per command) and reads blocks
/// one record at a time on demand, so its memory does not grow with the recording's length.
#[derive(Debug)]
pub struct Recording {
    dir: PathBuf,
    info: PlantInfo,
    channels: Vec<Channel>,
    samples: NcFile,
    /// The variable index in `samples.nc` of each channel.
    sample_vars: Vec<usize>,
    idle: NcFile,
    events: Vec<Event>,
    meta: Value,
    result: Option<Value>,
}

fn read_nc(path: &Path) -> Result<NcFile, RecordError> {
    NcFile::open(path).map_err(|source| RecordError::Netcdf {
        path: path.to_path_buf(),
        source,
    })
}

fn num(v: f64) -> Option<u64> {
    (v.is_finite() && v >= 0.0).then_some(v as u64)
}

/// Whether `v` is a whole number a double holds exactly (0 ≤ v < 2^53).
fn whole(v: f64) -> bool {
    (0.0..9_007_199_254_740_992.0).contains(&v) && v.fract() == 0.0
}

/// Records read at a time when scanning or exporting.
pub(crate) const CHUNK_RECORDS: usize = 64;

/// Finds each of `names` in `f` with the type and shape it must have.
fn find_vars(
    f: &NcFile,
    path: &Path,
    wanted: impl Iterator<Item = (String, NcType, Option<usize>)>,
) -> Result<Vec<usize>, RecordError> {
    let mut out = Vec::new();
    for (name, ty, per_record) in wanted {
        let reason = match f.var_index(&name) {
            None => format!("the variable '{name}' is missing"),
            Some(k) => {
                let def = &f.vars[k].0;
                let count = def.inner.as_ref().map(|d| d.1 as usize);
                if def.ty == ty && count == per_record {
                    out.push(k);
                    continue;
                }
                format!("the variable '{name}' has another type or shape than this layout's")
            }
        };
        return Err(RecordError::Format {
            path: path.to_path_buf(),
            reason,
        });
    }
    Ok(out)
}

impl Recording {
    /// Opens the recording in `dir`, checking its headers against the files and the layout,
    /// and every block's sample index (whole, increasing by at least a block). A file whose
    /// last record is partly written reads without it.
    pub fn open(dir: &Path) -> Result<Recording, RecordError> {
        let spath = dir.join(SAMPLES_FILE);
        let samples = read_nc(&spath)?;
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
        let version = attr_num("alc_recording_version")?;
        if version != f64::from(FORMAT_VERSION) {
            return Err(format(format!(
                "the global attribute 'alc_recording_version' is '{version}': this reader reads \
                 version '{FORMAT_VERSION}'"
            )));
        }
        let sample_rate_hz = attr_num("sample_rate_hz")?;
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0 && sample_rate_hz <= 1e7) {
            return Err(format(format!(
                "the global attribute 'sample_rate_hz' is '{sample_rate_hz}'"
            )));
        }
        let accel_attr = attr_num("accelerometers")?;
        if !(1.0..=MAX_ACCELEROMETERS as f64).contains(&accel_attr) || accel_attr.fract() != 0.0 {
            return Err(format(format!(
                "the global attribute 'accelerometers' is '{accel_attr}' (1 to \
                 {MAX_ACCELEROMETERS})"
            )));
        }
        let accelerometers = accel_attr as usize;
        let block_len = attr_num("block_len")?;
        if block_len != BLOCK as f64 {
            return Err(format(format!(
                "the global attribute 'block_len' is '{block_len}', not '{BLOCK}'"
            )));
        }
        let has_truth = attr_num("has_truth")? != 0.0;
        let meta: Value = std::fs::read_to_string(dir.join(META_FILE))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null);
        // The plant's description is in meta.json too: a header that disagrees is corrupt.
        let plant = &meta["plant"];
        if let Some(r) = plant["sample_rate_hz"].as_f64()
            && r.to_bits() != sample_rate_hz.to_bits()
        {
            return Err(format(format!(
                "the global attribute 'sample_rate_hz' is '{sample_rate_hz}' but meta.json says \
                 '{r}'"
            )));
        }
        if let Some(a) = plant["accelerometers"].as_u64()
            && a != accelerometers as u64
        {
            return Err(format(format!(
                "the global attribute 'accelerometers' is '{accelerometers}' but meta.json says \
                 '{a}'"
            )));
        }
        let limit = |key: &str| plant["limits"][key].as_f64().unwrap_or(f64::NAN);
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
                freq_min_rad_s: limit("freq_min_rad_s"),
                freq_max_rad_s: limit("freq_max_rad_s"),
                static_min_n: limit("static_min_n"),
                static_max_n: limit("static_max_n"),
                design_preload_n: limit("design_preload_n"),
            },
        };
        let channels = Channel::all(accelerometers);
        let sample_vars = find_vars(
            &samples,
            &spath,
            channels.iter().map(|c| {
                if c.per_block() {
                    (c.nc_name(), NcType::Double, None)
                } else {
                    (c.nc_name(), NcType::Float, Some(BLOCK))
                }
            }),
        )?;
        let ipath = dir.join(IDLE_FILE);
        let idle = read_nc(&ipath)?;
        find_vars(
            &idle,
            &ipath,
            channels.iter().flat_map(|c| {
                let per_block = c.per_block();
                let name = c.nc_name();
                let stats: Vec<(String, NcType, Option<usize>)> = if per_block {
                    vec![(name, NcType::Double, None)]
                } else {
                    IDLE_STATS
                        .iter()
                        .map(|s| (format!("{name}_{s}"), NcType::Float, None))
                        .collect()
                };
                stats
            }),
        )?;
        let epath = dir.join(EVENTS_FILE);
        let events_nc = read_nc(&epath)?;
        let events = read_events(&events_nc, &epath)?;
        let result = std::fs::read_to_string(dir.join(RESULT_FILE))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        let rec = Recording {
            dir: dir.to_path_buf(),
            info,
            channels,
            samples,
            sample_vars,
            idle,
            events,
            meta,
            result,
        };
        rec.check_sample_indices()?;
        Ok(rec)
    }

    /// Every block's first sample index is whole and at least a block after the previous one.
    fn check_sample_indices(&self) -> Result<(), RecordError> {
        let mut prev: Option<f64> = None;
        let mut buf = Vec::new();
        let mut r = 0u64;
        let var = self.sample_vars[0];
        while r < self.samples.records {
            let n = self
                .samples
                .read_records(r, CHUNK_RECORDS, &mut buf)
                .map_err(|source| self.nc_error(source))?;
            for (k, rec) in buf
                .chunks_exact(self.samples.record_size)
                .take(n)
                .enumerate()
            {
                let s = self.samples.value(rec, var, 0);
                let ok = whole(s) && prev.is_none_or(|p| s >= p + BLOCK as f64);
                if !ok {
                    return Err(RecordError::Format {
                        path: self.dir.join(SAMPLES_FILE),
                        reason: format!(
                            "block '{}' has first_sample_index '{s}' (after '{}')",
                            r + k as u64,
                            prev.unwrap_or(f64::NAN)
                        ),
                    });
                }
                prev = Some(s);
            }
            r += n as u64;
        }
        Ok(())
    }

    fn nc_error(&self, source: super::NcError) -> RecordError {
        RecordError::Netcdf {
            path: self.dir.join(SAMPLES_FILE),
            source,
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The recorded plant's description (its kind as recorded).
    pub fn plant(&self) -> &PlantInfo {
        &self.info
    }

    /// Samples kept at full rate.
    pub fn samples(&self) -> usize {
        self.blocks() * BLOCK
    }

    /// The variable names of the sample channels (of the CSV export), in order.
    pub fn channel_names(&self) -> Vec<String> {
        self.channels.iter().map(|c| c.name()).collect()
    }

    /// Blocks kept at full rate.
    pub fn blocks(&self) -> usize {
        self.samples.records as usize
    }

    /// Idle blocks kept as summaries (`idle.nc`).
    pub fn idle_blocks(&self) -> usize {
        self.idle.records as usize
    }

    /// Blocks `k..k + out.len()` rebuilt into `out` (fewer at the end; returns how many): every
    /// recorded channel as recorded (float32 sensor values widened exactly), the plant's
    /// missing accelerometers NaN, and the wall times of the blocks into `wall_s`.
    pub fn read_blocks(
        &self,
        k: usize,
        out: &mut [SampleBlock],
        wall_s: &mut Vec<f64>,
        buf: &mut Vec<u8>,
    ) -> Result<usize, RecordError> {
        let n = self
            .samples
            .read_records(k as u64, out.len(), buf)
            .map_err(|source| self.nc_error(source))?;
        wall_s.clear();
        for (b, rec) in out
            .iter_mut()
            .zip(buf.chunks_exact(self.samples.record_size))
            .take(n)
        {
            *b = SampleBlock::empty();
            b.header.sample_rate_hz = self.info.sample_rate_hz;
            for (c, &v) in self.channels.iter().zip(&self.sample_vars) {
                if c.per_block() {
                    let x = self.samples.value(rec, v, 0);
                    c.set(b, 0, x);
                    if *c == Channel::WallTime {
                        wall_s.push(x);
                    }
                } else {
                    for i in 0..BLOCK {
                        c.set(b, i, self.samples.value(rec, v, i));
                    }
                }
            }
        }
        Ok(n)
    }

    /// Block `k` rebuilt (see [`Recording::read_blocks`]); `None` past the end.
    pub fn block(&self, k: usize) -> Option<SampleBlock> {
        let mut out = [SampleBlock::empty()];
        match self.read_blocks(k, &mut out, &mut Vec::new(), &mut Vec::new()) {
            Ok(1) => Some(out[0]),
            _ => None,
        }
    }

    /// Wall time at which block `k` was received, in seconds since the Unix epoch.
    pub fn block_wall_time_s(&self, k: usize) -> Option<f64> {
        let mut wall = Vec::new();
        let mut out = [SampleBlock::empty()];
        match self.read_blocks(k, &mut out, &mut wall, &mut Vec::new()) {
            Ok(1) => wall.first().copied(),
            _ => None,
        }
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

    /// The first sample index of block `k`.
    fn first_sample_of(&self, k: usize) -> Option<u64> {
        let mut buf = Vec::new();
        match self.samples.read_records(k as u64, 1, &mut buf) {
            Ok(1) => num(self.samples.value(&buf, self.sample_vars[0], 0)),
            _ => None,
        }
    }

    /// The sample after the last one kept at full rate (0 when there is none).
    pub(crate) fn end_sample(&self) -> u64 {
        self.blocks()
            .checked_sub(1)
            .and_then(|k| self.first_sample_of(k))
            .map_or(0, |s| s + BLOCK as u64)
    }

    /// The block holding absolute sample `sample`, if it was kept at full rate.
    pub(crate) fn block_of_sample(&self, sample: u64) -> Option<usize> {
        // First sample indices increase (checked at open): bisect on them.
        let (mut lo, mut hi) = (0usize, self.blocks());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if self.first_sample_of(mid)? + (BLOCK as u64) <= sample {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let first = self.first_sample_of(lo)?;
        (first <= sample).then_some(lo)
    }
}

fn read_events(f: &NcFile, path: &Path) -> Result<Vec<Event>, RecordError> {
    let mut vars = find_vars(
        f,
        path,
        EVENT_VARS
            .iter()
            .map(|(name, _, _)| (name.to_string(), NcType::Double, None)),
    )?;
    vars.extend(find_vars(
        f,
        path,
        std::iter::once((
            "text".to_string(),
            NcType::Char,
            Some(EVENT_TEXT_LEN as usize),
        )),
    )?);
    let mut out = Vec::new();
    let mut buf = Vec::new();
    let mut r = 0u64;
    while r < f.records {
        let n = f
            .read_records(r, CHUNK_RECORDS, &mut buf)
            .map_err(|source| RecordError::Netcdf {
                path: path.to_path_buf(),
                source,
            })?;
        for (k, rec) in buf.chunks_exact(f.record_size).take(n).enumerate() {
            let v = |i: usize| f.value(rec, vars[i], 0);
            let text = f.text(rec, vars[EVENT_VARS.len()]);
            let code_f = v(0);
            if !whole(code_f) || code_f > f64::from(u32::MAX) {
                return Err(RecordError::Format {
                    path: path.to_path_buf(),
                    reason: format!("event '{}' has kind '{code_f}'", r + k as u64),
                });
            }
            let code = code_f as u32;
            let kind = match code {
                ACK_CODE => EventKind::Ack {
                    accepted: v(4) == 1.0,
                    reason: text,
                },
                STAGE_CODE => EventKind::Stage(text),
                _ => EventKind::Command(CommandCode::from_code(code).and_then(|c| {
                    command_of(
                        c,
                        |name| param_index(name).map_or(f64::NAN, |i| v(FIRST_PARAM_VAR + i)),
                        &text,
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
        r += n as u64;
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

/// Writes `samples.csv` (one row per sample kept at full rate, one column per channel, headers
/// with SI unit suffixes), `idle.csv` (one row per idle block: its header and each channel's
/// mean, minimum and maximum, the variables of `idle.nc`) and `events.csv` into `out_dir`, with
/// the `csv` crate (a field is quoted only when it holds a comma, a quote or a line break).
/// Numbers are written in Rust's shortest exact form, so they read back bit for bit; missing
/// values are `NaN` in samples and empty in events. It reads a few blocks at a time.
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
    let mut row: Vec<String> = Vec::with_capacity(rec.channels.len());
    let mut blocks = vec![SampleBlock::empty(); CHUNK_RECORDS];
    let (mut wall, mut buf) = (Vec::new(), Vec::new());
    let mut k = 0;
    loop {
        let n = rec.read_blocks(k, &mut blocks, &mut wall, &mut buf)?;
        if n == 0 {
            break;
        }
        for (b, &wall_s) in blocks.iter().zip(&wall).take(n) {
            for i in 0..BLOCK {
                row.clear();
                row.extend(rec.channels.iter().map(|c| number(c.get(b, i, wall_s))));
                w.write_record(&row).map_err(&werr)?;
            }
        }
        k += n;
    }
    w.flush().map_err(io_error(&spath))?;

    let ipath = out_dir.join("idle.csv");
    let mut w = csv_writer(&ipath)?;
    let werr = csv_error(&ipath);
    let idle = &rec.idle;
    w.write_record(idle.vars.iter().map(|(v, _)| v.name.as_str()))
        .map_err(&werr)?;
    let mut r = 0u64;
    while r < idle.records {
        let n = idle
            .read_records(r, CHUNK_RECORDS, &mut buf)
            .map_err(|source| RecordError::Netcdf {
                path: recording_dir.join(IDLE_FILE),
                source,
            })?;
        for record in buf.chunks_exact(idle.record_size).take(n) {
            row.clear();
            row.extend((0..idle.vars.len()).map(|v| number(idle.value(record, v, 0))));
            w.write_record(&row).map_err(&werr)?;
        }
        r += n as u64;
    }
    w.flush().map_err(io_error(&ipath))?;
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
