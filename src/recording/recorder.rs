//! The writing side: `Recorder` appends records and patches `numrecs`; `RecordingPlant` is the
//! thin adapter that feeds it from everything passing through a plant.

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use alc_plant::{
    Ack, Command, CommandCode, CommandKind, MAX_ACCELEROMETERS, Plant, PlantError, PlantInfo,
    SampleBlock,
};
use serde_json::{Value, json};

use super::netcdf::{Attr, MAX_RECORDS, NUMRECS_OFFSET, NcType, Schema, VarDef};
use super::{
    ACK_CODE, BLOCK, Channel, EVENT_TEXT_LEN, EVENTS_FILE, FORMAT_VERSION, IDLE_FILE, META_FILE,
    RESULT_FILE, RecordError, SAMPLE_DIM, SAMPLES_FILE, STAGE_CODE, flag_bits_text, kind_codes,
};
use alc_engine::record::RunRecord;

/// Longest wall time between two flushes (with their `numrecs` patch), in seconds.
pub const FLUSH_INTERVAL_S: f64 = 0.5;
/// Buffered bytes after which a file is flushed whatever the wall time (a run faster than real
/// time would otherwise buffer a lot).
const MAX_PENDING_BYTES: usize = 4 << 20;

/// The wall clock, in seconds since the Unix epoch.
pub fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
        .as_secs_f64()
}

/// One NetCDF file being appended to.
struct Appender {
    path: PathBuf,
    file: File,
    record_size: usize,
    /// Where the data starts (the header's length).
    data_start: u64,
    /// Complete records on disk, as `numrecs` says.
    records: u64,
    /// Records not written yet, encoded.
    pending: Vec<u8>,
    /// Tests: the file's length beyond which a write fails as on a full disk.
    #[cfg(test)]
    fail_beyond: Option<u64>,
}

impl Appender {
    fn create(path: PathBuf, schema: &Schema) -> Result<Appender, RecordError> {
        let header = schema.header(0);
        let err = |source| RecordError::Write {
            path: path.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(err)?;
        file.write_all(&header).map_err(err)?;
        Ok(Appender {
            record_size: schema.record_size(),
            data_start: header.len() as u64,
            records: 0,
            pending: Vec::new(),
            file,
            path,
            #[cfg(test)]
            fail_beyond: None,
        })
    }

    /// Bytes on disk (header and complete records).
    fn bytes(&self) -> u64 {
        self.data_start + self.records * self.record_size as u64
    }

    fn write_at(&self, buf: &[u8], at: u64) -> std::io::Result<usize> {
        #[cfg(test)]
        if let Some(limit) = self.fail_beyond
            && at + buf.len() as u64 > limit
        {
            let room = limit.saturating_sub(at) as usize;
            if room == 0 {
                return Err(std::io::Error::from_raw_os_error(28));
            }
            return self.file.write_at(&buf[..room], at);
        }
        self.file.write_at(buf, at)
    }

    /// Writes the pending records, then patches `numrecs`. On an error, `numrecs` counts the
    /// records that were written completely, and the error is returned.
    fn flush(&mut self) -> Result<(), String> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let at = self.bytes();
        let mut written = 0usize;
        let mut failure = None;
        while written < self.pending.len() {
            match self.write_at(&self.pending[written..], at + written as u64) {
                Ok(0) => {
                    failure = Some("the disk accepts no more bytes".to_string());
                    break;
                }
                Ok(n) => written += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    failure = Some(e.to_string());
                    break;
                }
            }
        }
        let complete = (written / self.record_size) as u64;
        let records = (self.records + complete).min(MAX_RECORDS);
        if complete > 0 {
            // Patching in place does not grow the file, so it works on a full disk too.
            if let Err(e) = self
                .file
                .write_at(&(records as u32).to_be_bytes(), NUMRECS_OFFSET)
            {
                failure.get_or_insert(e.to_string());
            } else {
                self.records = records;
            }
        }
        self.pending.clear();
        if records >= MAX_RECORDS {
            failure.get_or_insert("the file holds the most records NetCDF-3 can count".into());
        }
        match failure {
            None => Ok(()),
            Some(e) => Err(format!("cannot write '{}': {e}", self.path.display())),
        }
    }
}

fn text_attr(name: &str, text: impl Into<String>) -> (String, Attr) {
    (name.to_string(), Attr::Text(text.into()))
}

fn var(name: &str, ty: NcType, per_sample: bool, units: &str, long_name: &str) -> VarDef {
    VarDef {
        name: name.into(),
        ty,
        inner: per_sample.then(|| (SAMPLE_DIM.to_string(), BLOCK as u32)),
        attrs: vec![text_attr("units", units), text_attr("long_name", long_name)],
    }
}

fn double_var(name: &str, units: &str, long_name: &str) -> VarDef {
    var(name, NcType::Double, false, units, long_name)
}

/// The description of a plant as `meta.json` holds it.
pub(crate) fn plant_json(info: &PlantInfo) -> Value {
    let l = &info.limits;
    json!({
        "name": info.name,
        "kind": info.kind.to_string(),
        "sample_rate_hz": info.sample_rate_hz,
        "accelerometers": info.accelerometers,
        "has_truth": info.has_truth,
        "limits": {
            "shaker_force_n": l.shaker_force_n,
            "coil_current_a": l.coil_current_a,
            "nominal_gap_m": l.nominal_gap_m,
            "touchdown_gap_m": l.touchdown_gap_m,
            "accel_range_m_s2": l.accel_range_m_s2,
            "housing_mass_kg": l.housing_mass_kg,
            "freq_min_rad_s": l.freq_min_rad_s,
            "freq_max_rad_s": l.freq_max_rad_s,
            "static_min_n": l.static_min_n,
            "static_max_n": l.static_max_n,
            "design_preload_n": l.design_preload_n,
        },
    })
}

fn common_attrs(info: &PlantInfo, title: &str) -> Vec<(String, Attr)> {
    let l = &info.limits;
    vec![
        text_attr("title", title),
        text_attr(
            "source",
            "alc (Active Load Cell test rig software), recording module",
        ),
        (
            "alc_recording_version".into(),
            Attr::Int(vec![FORMAT_VERSION]),
        ),
        text_attr("plant_name", info.name.clone()),
        text_attr("plant_kind", info.kind.to_string()),
        (
            "sample_rate_hz".into(),
            Attr::Double(vec![info.sample_rate_hz]),
        ),
        (
            "accelerometers".into(),
            Attr::Int(vec![info.accelerometers as i32]),
        ),
        (
            "has_truth".into(),
            Attr::Int(vec![i32::from(info.has_truth)]),
        ),
        ("block_len".into(), Attr::Int(vec![BLOCK as i32])),
        (
            "shaker_force_limit_n".into(),
            Attr::Double(vec![l.shaker_force_n]),
        ),
        (
            "housing_mass_kg".into(),
            Attr::Double(vec![l.housing_mass_kg]),
        ),
    ]
}

/// The per-block variables (doubles, one per record) of `samples.nc` and `idle.nc`.
fn block_vars(info: &PlantInfo) -> Vec<VarDef> {
    Channel::all(info.accelerometers)
        .into_iter()
        .filter(|c| c.per_block())
        .map(|c| double_var(&c.nc_name(), c.units(), &c.long_name()))
        .collect()
}

pub(crate) fn samples_schema(info: &PlantInfo, profiles: &[(String, String)]) -> Schema {
    let mut attrs = common_attrs(info, "ALC session recording: samples");
    attrs.push(text_attr("flag_bits", flag_bits_text()));
    attrs.push(text_attr(
        "note",
        "one record per block of block_len samples: the block's header once (doubles; \
         integers exact below 2^53), then every sensor channel as a float32 row along \
         sample_in_block (sample j of a block is first_sample_index + j); a NaN channel is one \
         the plant does not have; idle time beyond the pre-trigger is in idle.nc",
    ));
    for (k, (name, text)) in profiles.iter().enumerate() {
        attrs.push(text_attr(&format!("profile_{k}_name"), name.clone()));
        attrs.push(text_attr(&format!("profile_{k}_text"), text.clone()));
    }
    let mut vars = block_vars(info);
    vars.extend(
        Channel::all(info.accelerometers)
            .into_iter()
            .filter(|c| !c.per_block())
            .map(|c| var(&c.nc_name(), NcType::Float, true, c.units(), &c.long_name())),
    );
    Schema {
        record_dim: "block".into(),
        attrs,
        vars,
    }
}

/// The statistics `idle.nc` keeps of each channel of an idle block.
pub(crate) const IDLE_STATS: [&str; 3] = ["mean", "min", "max"];

pub(crate) fn idle_schema(info: &PlantInfo) -> Schema {
    let mut attrs = common_attrs(info, "ALC session recording: idle blocks, summarised");
    attrs.push(text_attr("flag_bits", flag_bits_text()));
    attrs.push(text_attr(
        "note",
        "one record per idle block (both shakers off, no command in the last post_command_s \
         and more than pre_trigger_s before the next one): the block's header, then the mean, \
         minimum and maximum of each channel over the block as float32",
    ));
    attrs.push(("pre_trigger_s".into(), Attr::Double(vec![PRE_TRIGGER_S])));
    attrs.push(("post_command_s".into(), Attr::Double(vec![POST_COMMAND_S])));
    let mut vars = block_vars(info);
    for c in Channel::all(info.accelerometers)
        .into_iter()
        .filter(|c| !c.per_block())
    {
        for stat in IDLE_STATS {
            vars.push(var(
                &format!("{}_{stat}", c.nc_name()),
                NcType::Float,
                false,
                c.units(),
                &format!("{} of {} over the block", stat, c.long_name()),
            ));
        }
    }
    Schema {
        record_dim: "block".into(),
        attrs,
        vars,
    }
}

/// The double variables of `events.nc`, in order, with units and meaning; then `text`.
pub(crate) const EVENT_VARS: [(&str, &str, &str); 11] = [
    (
        "kind",
        "1",
        "event kind code, see the global attribute kind_codes",
    ),
    (
        "command_id",
        "1",
        "id of the command (or of the command an ack answers)",
    ),
    (
        "sample_index",
        "1",
        "command: next sample after the last block seen; ack: sample at which it took effect; \
         stage: next sample",
    ),
    (
        "wall_time_s",
        "s since 1970-01-01 00:00:00 UTC",
        "wall-clock time of the event",
    ),
    ("accepted", "1", "ack: 1 accepted, 0 refused; NaN otherwise"),
    ("levitate_on", "1", "levitate: 1 on, 0 off"),
    ("freq_rad_s", "rad s-1", "set_frequency: test frequency"),
    ("amplitude_n", "N", "excitation or cancellation amplitude"),
    (
        "phase_deg",
        "degree",
        "excitation or cancellation phase of cos(w t)",
    ),
    ("static_n", "N", "excitation: static preload"),
    (
        "seed",
        "1",
        "error_seed: the seed (exact below 2^53; the text holds it in decimal)",
    ),
];

fn events_schema(info: &PlantInfo) -> Schema {
    let mut attrs = common_attrs(info, "ALC session recording: events");
    let codes: Vec<String> = kind_codes()
        .iter()
        .map(|(c, n)| format!("{c}={n}"))
        .collect();
    attrs.push(text_attr("kind_codes", codes.join(" ")));
    attrs.push(text_attr(
        "note",
        "one record per command, acknowledgement or stage; parameters that do not apply are NaN; \
         text: ack reason, stage label, or the command's values",
    ));
    let mut vars: Vec<VarDef> = EVENT_VARS
        .iter()
        .map(|(n, u, l)| double_var(n, u, l))
        .collect();
    vars.push(VarDef {
        name: "text".into(),
        ty: NcType::Char,
        inner: Some((format!("text_len_{EVENT_TEXT_LEN}"), EVENT_TEXT_LEN)),
        attrs: vec![text_attr(
            "long_name",
            "ack reason, stage label or command values (UTF-8, NUL padded)",
        )],
    });
    Schema {
        record_dim: "event".into(),
        attrs,
        vars,
    }
}

/// The values of one event record, before encoding.
pub(crate) struct EventRow {
    pub kind: u32,
    pub command_id: f64,
    pub sample_index: f64,
    pub wall_time_s: f64,
    pub accepted: f64,
    pub params: [f64; 6],
    pub text: String,
}

/// Index in [`EVENT_VARS`] of the first of the variables that hold a command's parameters
/// (`EventRow::params`): the flag, the floats by their seam names
/// (`alc_plant::CommandCode::float_params`), the seed.
pub(crate) const FIRST_PARAM_VAR: usize = 5;

/// Index in `EventRow::params` of the event variable `name`.
pub(crate) fn param_index(name: &str) -> Option<usize> {
    EVENT_VARS[FIRST_PARAM_VAR..]
        .iter()
        .position(|(v, _, _)| *v == name)
}

/// Which of `EventRow::params` a command of kind `code` carries: the flag, the seam's floats by
/// their names (`alc_plant::CommandCode::float_params`), the seed.
pub(crate) fn carried_params(code: CommandCode) -> [bool; 6] {
    let mut carried = [false; 6];
    let names = code
        .has_flag()
        .then_some("levitate_on")
        .into_iter()
        .chain(code.float_params().iter().copied())
        .chain(code.has_seed().then_some("seed"));
    for name in names {
        if let Some(i) = param_index(name) {
            carried[i] = true;
        }
    }
    carried
}

/// The event code, parameters and text of a command: each of the seam's parameters goes to the
/// variable of its name; what the kind does not carry is NaN. The seed is also written as text
/// (a double is exact only below 2^53), and error values, which have no variables, as text.
pub(crate) fn command_row(kind: &CommandKind) -> (u32, [f64; 6], String) {
    let code = kind.code();
    let p = kind.params();
    let mut params = [f64::NAN; 6];
    let mut put = |name: &str, v: f64| {
        if let Some(i) = param_index(name) {
            params[i] = v;
        }
    };
    if code.has_flag() {
        put("levitate_on", f64::from(u8::from(p.on)));
    }
    for (name, v) in code.float_params().iter().zip(p.floats) {
        put(name, v);
    }
    if code.has_seed() {
        put("seed", p.seed as f64);
    }
    let text = if code.has_seed() {
        p.seed.to_string()
    } else if code.has_error_values() {
        format!("{:?}", p.error_values)
    } else {
        String::new()
    };
    (u32::from(code.code()), params, text)
}

fn encode_event(row: &EventRow, out: &mut Vec<u8>) {
    let p = &row.params;
    for v in [
        f64::from(row.kind),
        row.command_id,
        row.sample_index,
        row.wall_time_s,
        row.accepted,
        p[0],
        p[1],
        p[2],
        p[3],
        p[4],
        p[5],
    ] {
        out.extend_from_slice(&v.to_be_bytes());
    }
    let mut end = row.text.len().min(EVENT_TEXT_LEN as usize);
    while !row.text.is_char_boundary(end) {
        end -= 1;
    }
    let start = out.len();
    out.extend_from_slice(&row.text.as_bytes()[..end]);
    out.resize(start + EVENT_TEXT_LEN as usize, 0);
}

/// How much a recording may take. When the next write would pass either bound, the recorder
/// pauses with a warning (see [`Recorder::paused`]); the session goes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordLimits {
    /// The most bytes the recording's files may hold together.
    pub max_bytes: u64,
    /// The free space, in bytes, the recording leaves on its filesystem.
    pub min_free_bytes: u64,
}

/// The default size cap of a recording: 2 GB (2000 MB).
pub const DEFAULT_MAX_MB: u64 = 2000;
/// The free space a recording leaves on its filesystem: 64 MB.
pub const MIN_FREE_MB: u64 = 64;

impl Default for RecordLimits {
    fn default() -> Self {
        RecordLimits::with_max_mb(DEFAULT_MAX_MB)
    }
}

impl RecordLimits {
    /// A cap of `max_mb` megabytes (10^6 bytes) and the default free-space margin.
    pub fn with_max_mb(max_mb: u64) -> Self {
        RecordLimits {
            max_bytes: max_mb.saturating_mul(1_000_000),
            min_free_bytes: MIN_FREE_MB * 1_000_000,
        }
    }
}

/// Bytes free for an unprivileged writer on the filesystem holding `dir` (`None` when the
/// system cannot say).
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `path` is a NUL-terminated string and `st` points to writable memory of the size
    // `statvfs` fills; it is read only when the call succeeds.
    let rc = unsafe { libc::statvfs(path.as_ptr(), st.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: the call succeeded, so it filled `st`.
    let st = unsafe { st.assume_init() };
    // The field types differ between platforms (u32 on some 32-bit ones).
    #[allow(clippy::unnecessary_cast)]
    Some((st.f_bavail as u64).saturating_mul(st.f_frsize as u64))
}

/// Writes a recording. It never panics and never fails after `create`: a write error, the
/// size cap or the free-space margin pauses it (see [`Recorder::paused`]) and what was written
/// before stays readable.
///
/// What is kept at full rate: every block while either shaker is commanded (a non-zero
/// excitation or cancellation amplitude in the block's settings), every block in the
/// [`POST_COMMAND_S`] after a command (not a heartbeat), and the [`PRE_TRIGGER_S`] before
/// such a block or command. Every other block is idle: it goes to `idle.nc` as its header and
/// the mean, minimum and maximum of each channel. The pre-trigger is held in memory until it is
/// known whether it is needed, so a recorder killed while idle loses at most its last
/// [`PRE_TRIGGER_S`] of idle time.
pub struct Recorder {
    dir: PathBuf,
    channels: Vec<Channel>,
    samples: Appender,
    idle: Appender,
    events: Appender,
    meta: Value,
    limits: RecordLimits,
    last_flush_wall_s: Option<f64>,
    paused: Option<String>,
    /// The sample after the last block recorded.
    next_sample: Option<u64>,
    /// Blocks kept at full rate until this sample (the post-command time).
    full_until: u64,
    /// Idle blocks not yet written, with their wall times: the pre-trigger.
    pretrigger: VecDeque<(Box<SampleBlock>, f64)>,
    pretrigger_blocks: usize,
    /// Samples per second, for the pre-trigger and the post-command time.
    rate_hz: f64,
}

/// Seconds of idle time before a command or a commanded block kept at full rate.
pub const PRE_TRIGGER_S: f64 = 2.0;
/// Seconds after a command kept at full rate whatever the shakers do.
pub const POST_COMMAND_S: f64 = 1.0;

impl Recorder {
    /// Creates the recording directory `dir` (which must not hold a recording yet) for a plant
    /// and the profiles in effect, given as (name, text), with the default limits.
    pub fn create(
        dir: &Path,
        info: &PlantInfo,
        profiles: &[(String, String)],
    ) -> Result<Recorder, RecordError> {
        Recorder::create_with(dir, info, profiles, RecordLimits::default())
    }

    /// [`Recorder::create`] with `limits`.
    pub fn create_with(
        dir: &Path,
        info: &PlantInfo,
        profiles: &[(String, String)],
        limits: RecordLimits,
    ) -> Result<Recorder, RecordError> {
        std::fs::create_dir_all(dir).map_err(|source| RecordError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
        // A recording that cannot be started (a full disk) leaves none of its files behind.
        let mut created = Vec::new();
        let made = Recorder::start(dir, info, profiles, limits, &mut created);
        if made.is_err() {
            for path in created {
                let _ = std::fs::remove_file(path);
            }
        }
        made
    }

    fn start(
        dir: &Path,
        info: &PlantInfo,
        profiles: &[(String, String)],
        limits: RecordLimits,
        created: &mut Vec<PathBuf>,
    ) -> Result<Recorder, RecordError> {
        let mut open = |name: &str, schema: &Schema| {
            let path = dir.join(name);
            let a = Appender::create(path.clone(), schema);
            if !matches!(&a, Err(RecordError::Write { source, .. }) if source.kind() == std::io::ErrorKind::AlreadyExists)
            {
                created.push(path);
            }
            a
        };
        let samples = open(SAMPLES_FILE, &samples_schema(info, profiles))?;
        let idle = open(IDLE_FILE, &idle_schema(info))?;
        let events = open(EVENTS_FILE, &events_schema(info))?;
        let meta = json!({
            "format": "alc-recording",
            "alc_recording_version": FORMAT_VERSION,
            "plant": plant_json(info),
            "profiles": profiles
                .iter()
                .map(|(name, text)| json!({ "name": name, "text": text }))
                .collect::<Vec<_>>(),
            "stages": [],
            "finished": false,
            "pre_trigger_s": PRE_TRIGGER_S,
            "post_command_s": POST_COMMAND_S,
            "max_bytes": limits.max_bytes,
        });
        let rate_hz = if info.sample_rate_hz.is_finite() && info.sample_rate_hz > 0.0 {
            info.sample_rate_hz
        } else {
            10_000.0
        };
        let rec = Recorder {
            dir: dir.to_path_buf(),
            channels: Channel::all(info.accelerometers.min(MAX_ACCELEROMETERS)),
            samples,
            idle,
            events,
            meta,
            limits,
            last_flush_wall_s: None,
            paused: None,
            next_sample: None,
            full_until: 0,
            pretrigger: VecDeque::new(),
            pretrigger_blocks: (PRE_TRIGGER_S * rate_hz / BLOCK as f64).ceil() as usize,
            rate_hz,
        };
        created.push(dir.join(META_FILE));
        rec.write_json(META_FILE, &rec.meta)?;
        Ok(rec)
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Why recording is paused (a write failed, e.g. the disk is full), if it is.
    pub fn paused(&self) -> Option<&str> {
        self.paused.as_deref()
    }

    /// Complete sample records on disk (what a reader sees now), in samples.
    pub fn samples_on_disk(&self) -> u64 {
        self.samples.records * BLOCK as u64
    }

    /// Bytes the recording's NetCDF files hold on disk.
    pub fn bytes_on_disk(&self) -> u64 {
        self.samples.bytes() + self.idle.bytes() + self.events.bytes()
    }

    /// Appends a block received at `wall_time_s` (seconds since the Unix epoch).
    pub fn record_block(&mut self, block: &SampleBlock, wall_time_s: f64) {
        if self.paused.is_some() {
            return;
        }
        // A file's sample indices only grow (the reader checks it): a plant that starts again
        // from sample 0 is a new instance, for a new recording.
        if let Some(next) = self.next_sample
            && block.header.first_sample < next
        {
            self.flush(wall_time_s);
            self.paused.get_or_insert(format!(
                "the plant's samples went back from '{next}' to '{}' (a new plant instance): \
                 the recording '{}' ends here",
                block.header.first_sample,
                self.dir.display()
            ));
            return;
        }
        let first = self.next_sample.is_none();
        self.next_sample = Some(block.header.first_sample + BLOCK as u64);
        let s = &block.header.settings;
        let commanded = s.excitation_amplitude_n != 0.0 || s.cancellation_amplitude_n != 0.0;
        if commanded || block.header.first_sample < self.full_until {
            self.release_pretrigger();
            self.encode_full(block, wall_time_s);
        } else {
            self.pretrigger.push_back((Box::new(*block), wall_time_s));
            while self.pretrigger.len() > self.pretrigger_blocks {
                if let Some((b, w)) = self.pretrigger.pop_front() {
                    self.encode_idle(&b, w);
                }
            }
        }
        // The first block reaches the disk at once, so a run killed early still holds it.
        if first {
            self.release_pretrigger();
            self.flush(wall_time_s);
        } else {
            self.maybe_flush(wall_time_s);
        }
    }

    /// Writes the held pre-trigger at full rate.
    fn release_pretrigger(&mut self) {
        while let Some((b, w)) = self.pretrigger.pop_front() {
            self.encode_full(&b, w);
        }
    }

    fn encode_full(&mut self, block: &SampleBlock, wall_time_s: f64) {
        let out = &mut self.samples.pending;
        for c in self.channels.iter().filter(|c| c.per_block()) {
            out.extend_from_slice(&c.get(block, 0, wall_time_s).to_be_bytes());
        }
        for c in self.channels.iter().filter(|c| !c.per_block()) {
            for i in 0..BLOCK {
                out.extend_from_slice(&(c.get(block, i, wall_time_s) as f32).to_be_bytes());
            }
        }
    }

    fn encode_idle(&mut self, block: &SampleBlock, wall_time_s: f64) {
        let out = &mut self.idle.pending;
        for c in self.channels.iter().filter(|c| c.per_block()) {
            out.extend_from_slice(&c.get(block, 0, wall_time_s).to_be_bytes());
        }
        for c in self.channels.iter().filter(|c| !c.per_block()) {
            let (mut sum, mut min, mut max) = (0.0, f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..BLOCK {
                let v = c.get(block, i, wall_time_s);
                sum += v;
                min = min.min(v);
                max = max.max(v);
            }
            let mean = sum / BLOCK as f64;
            if mean.is_nan() {
                (min, max) = (f64::NAN, f64::NAN);
            }
            for v in [mean, min, max] {
                out.extend_from_slice(&(v as f32).to_be_bytes());
            }
        }
    }

    /// Appends a command sent at `wall_time_s`. Any command but a heartbeat keeps the time
    /// around it at full rate.
    pub fn record_command(&mut self, command: &Command, wall_time_s: f64) {
        let (kind, params, text) = command_row(&command.kind);
        if !matches!(command.kind, CommandKind::Heartbeat) {
            self.release_pretrigger();
            let next = self.next_sample.unwrap_or(0);
            self.full_until = next + (POST_COMMAND_S * self.rate_hz).ceil() as u64;
        }
        self.event(EventRow {
            kind,
            command_id: command.id as f64,
            sample_index: self.next_sample_f64(),
            wall_time_s,
            accepted: f64::NAN,
            params,
            text,
        });
    }

    /// Appends an acknowledgement received at `wall_time_s`. The answer to any command but a
    /// heartbeat is a stage boundary of the sequence: everything is flushed and `numrecs`
    /// patched.
    pub fn record_ack(&mut self, ack: &Ack, wall_time_s: f64, boundary: bool) {
        self.event(EventRow {
            kind: ACK_CODE,
            command_id: ack.command_id as f64,
            sample_index: ack.effective_sample as f64,
            wall_time_s,
            accepted: f64::from(u8::from(ack.accepted)),
            params: [f64::NAN; 6],
            text: ack.reason().to_string(),
        });
        if boundary {
            self.flush(wall_time_s);
        }
    }

    /// Marks a stage of the sequence (its label and its results as JSON) at `wall_time_s`: an
    /// event in `events.nc` and an entry in `meta.json`.
    pub fn record_stage(&mut self, label: &str, stage: &Value, wall_time_s: f64) {
        let sample = self.next_sample_f64();
        self.event(EventRow {
            kind: STAGE_CODE,
            command_id: f64::NAN,
            sample_index: sample,
            wall_time_s,
            accepted: f64::NAN,
            params: [f64::NAN; 6],
            text: label.to_string(),
        });
        if let Some(stages) = self.meta.get_mut("stages").and_then(Value::as_array_mut) {
            stages.push(json!({
                "label": label,
                "sample_index": self.next_sample,
                "wall_time_s": wall_time_s,
                "data": stage,
            }));
        }
        self.flush(wall_time_s);
        self.write_meta();
    }

    /// Notes the measurement window of the run in `meta.json`, so that `analyze` can default
    /// to it (see `Recording::window`).
    pub fn record_window(&mut self, window: alc_engine::measure::SyncWindow) {
        if let Some(m) = self.meta.as_object_mut() {
            m.insert(
                "window".into(),
                json!({
                    "min_periods": window.min_periods,
                    "min_seconds": window.min_seconds,
                }),
            );
        }
        self.write_meta();
    }

    fn write_meta(&mut self) {
        if self.paused.is_none()
            && let Err(e) = self.write_json(META_FILE, &self.meta)
        {
            self.paused = Some(format!("{e:#}"));
        }
    }

    /// Writes the held pre-trigger, flushes everything and marks the recording closed in
    /// `meta.json` (a console's recording, which has no result).
    pub fn close(&mut self, wall_time_s: f64) {
        self.end(wall_time_s);
        if let Err(e) = self.write_json(META_FILE, &self.meta) {
            self.paused.get_or_insert(format!("{e:#}"));
        }
    }

    /// Flushes everything, writes `result.json` and marks the recording finished. The result
    /// is written even when recording is paused (it is small and goes to its own file).
    pub fn finish(&mut self, result: &Value, wall_time_s: f64) -> Result<(), RecordError> {
        self.end(wall_time_s);
        self.write_json(RESULT_FILE, result)?;
        self.write_json(META_FILE, &self.meta)
    }

    /// Writes the held pre-trigger and everything buffered, and marks `meta` finished.
    fn end(&mut self, wall_time_s: f64) {
        if self.paused.is_none() {
            self.release_pretrigger();
        }
        self.flush(wall_time_s);
        if let Some(m) = self.meta.as_object_mut() {
            m.insert("finished".into(), Value::Bool(true));
            m.insert("paused".into(), json!(self.paused));
        }
    }

    /// Records every stage of a finished run, then finishes with its record as the result.
    pub fn finish_run(&mut self, run: &RunRecord, wall_time_s: f64) -> Result<(), RecordError> {
        for (k, s) in run.stages.iter().enumerate() {
            let label = format!(
                "{} {k}",
                serde_json::to_value(s.stage)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default()
            );
            let data = serde_json::to_value(s).unwrap_or(Value::Null);
            self.record_stage(label.trim(), &data, wall_time_s);
        }
        let result = serde_json::to_value(run).unwrap_or(Value::Null);
        self.finish(&result, wall_time_s)
    }

    /// Records a run that ended in a console session, where one recording (one connection)
    /// may hold several runs: its stages as stage marks (labelled `run <number> <stage> <k>`),
    /// its record as `run-<number>/result.json` (the JSON `alc run --json` prints) and an entry
    /// in `meta.json`'s `runs`. Returns the result file's path. The result is written even when
    /// recording is paused, as [`Recorder::finish`] does.
    pub fn record_run(
        &mut self,
        number: u32,
        run: &RunRecord,
        wall_time_s: f64,
    ) -> Result<PathBuf, RecordError> {
        for (k, s) in run.stages.iter().enumerate() {
            let stage = serde_json::to_value(s.stage)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default();
            let data = serde_json::to_value(s).unwrap_or(Value::Null);
            self.record_stage(&format!("run {number} {stage} {k}"), &data, wall_time_s);
        }
        let folder = format!("run-{number}");
        let dir = self.dir.join(&folder);
        std::fs::create_dir_all(&dir).map_err(|source| RecordError::Write {
            path: dir.clone(),
            source,
        })?;
        let name = format!("{folder}/{RESULT_FILE}");
        let result = serde_json::to_value(run).unwrap_or(Value::Null);
        self.write_json(&name, &result)?;
        let entry = json!({
            "number": number,
            "result": run.result.as_str(),
            "reason": run.reason,
            "result_json": name,
            "wall_time_s": wall_time_s,
        });
        if let Some(m) = self.meta.as_object_mut() {
            match m.get_mut("runs").and_then(Value::as_array_mut) {
                Some(runs) => runs.push(entry),
                None => {
                    m.insert("runs".into(), json!([entry]));
                }
            }
        }
        // Meta is small and says where the result is: written even when paused.
        self.write_json(META_FILE, &self.meta)?;
        Ok(self.dir.join(name))
    }

    /// Writes what is buffered and patches the headers now, unless that would pass the size
    /// cap or the free-space margin (then recording pauses).
    pub fn flush(&mut self, wall_time_s: f64) {
        self.last_flush_wall_s = Some(wall_time_s);
        if self.paused.is_some() {
            return;
        }
        let pending = (self.samples.pending.len()
            + self.idle.pending.len()
            + self.events.pending.len()) as u64;
        if pending == 0 {
            return;
        }
        if let Some(why) = self.over_limits(pending) {
            self.paused = Some(why);
            return;
        }
        // Events first: they are small, so on a full disk they are the last to be lost.
        for f in [&mut self.events, &mut self.idle, &mut self.samples] {
            if let Err(e) = f.flush() {
                self.paused = Some(e);
                return;
            }
        }
    }

    /// Why writing `pending` more bytes is not allowed, if it is not.
    fn over_limits(&self, pending: u64) -> Option<String> {
        let mb = |b: u64| b as f64 / 1e6;
        if self.bytes_on_disk() + pending > self.limits.max_bytes {
            return Some(format!(
                "the recording '{}' reached its size cap of '{}' MB",
                self.dir.display(),
                mb(self.limits.max_bytes)
            ));
        }
        match free_bytes(&self.dir) {
            Some(free) if free < pending.saturating_add(self.limits.min_free_bytes) => {
                Some(format!(
                    "the free space on the filesystem of '{}' ('{:.1}' MB) would fall below \
                     the margin of '{}' MB",
                    self.dir.display(),
                    mb(free),
                    mb(self.limits.min_free_bytes)
                ))
            }
            _ => None,
        }
    }

    fn next_sample_f64(&self) -> f64 {
        self.next_sample.map_or(f64::NAN, |s| s as f64)
    }

    fn event(&mut self, row: EventRow) {
        if self.paused.is_some() {
            return;
        }
        let wall = row.wall_time_s;
        encode_event(&row, &mut self.events.pending);
        self.maybe_flush(wall);
    }

    fn maybe_flush(&mut self, wall_time_s: f64) {
        let last = *self.last_flush_wall_s.get_or_insert(wall_time_s);
        // A clock that jumps back (or a NaN) flushes rather than waits.
        let due = (wall_time_s - last >= FLUSH_INTERVAL_S)
            || (wall_time_s - last).is_nan()
            || wall_time_s < last;
        if due
            || self.samples.pending.len() > MAX_PENDING_BYTES
            || self.idle.pending.len() > MAX_PENDING_BYTES
            || self.events.pending.len() > MAX_PENDING_BYTES
        {
            self.flush(wall_time_s);
        }
    }

    /// Writes a small JSON file whole, through a temporary file and a rename, so that a crash
    /// leaves the old or the new version; on a failure the temporary file is removed.
    fn write_json(&self, name: &str, value: &Value) -> Result<(), RecordError> {
        let path = self.dir.join(name);
        // `name` may name a sub-folder (`run-1/result.json`): the temporary file sits beside it.
        let file = path.file_name().map(|f| f.to_string_lossy().into_owned());
        let tmp = path.with_file_name(format!(".{}.tmp", file.unwrap_or_default()));
        let text = serde_json::to_string_pretty(value).unwrap_or_default();
        let written = std::fs::write(&tmp, text + "\n").and_then(|()| std::fs::rename(&tmp, &path));
        written.map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            RecordError::Write { path, source }
        })
    }
}

/// A plant that records every block, command and acknowledgement passing through it, and
/// changes none of them. If the recorder pauses, the plant keeps working and says why in
/// [`RecordingPlant::warning`].
///
/// It reads the wall clock (the `Plant` trait carries no time), through a clock function that
/// tests may replace.
pub struct RecordingPlant<P: Plant> {
    inner: P,
    recorder: Recorder,
    clock: fn() -> f64,
    warned: bool,
}

impl<P: Plant> RecordingPlant<P> {
    /// Records `plant` into `recorder`, stamping with the system clock.
    pub fn new(plant: P, recorder: Recorder) -> Self {
        Self::with_clock(plant, recorder, wall_clock_s)
    }

    /// Records with `clock` (seconds since the Unix epoch) as the wall clock.
    pub fn with_clock(plant: P, recorder: Recorder, clock: fn() -> f64) -> Self {
        RecordingPlant {
            inner: plant,
            recorder,
            clock,
            warned: false,
        }
    }

    /// Why recording is paused, if it is.
    pub fn warning(&self) -> Option<&str> {
        self.recorder.paused()
    }

    /// The warning, the first time it is asked for after recording paused (to print it once).
    pub fn take_new_warning(&mut self) -> Option<String> {
        if self.warned {
            return None;
        }
        let w = self
            .recorder
            .paused()
            .map(|w| format!("recording paused: {w}"));
        self.warned = w.is_some();
        w
    }

    pub fn plant(&self) -> &P {
        &self.inner
    }

    pub fn plant_mut(&mut self) -> &mut P {
        &mut self.inner
    }

    pub fn recorder(&self) -> &Recorder {
        &self.recorder
    }

    pub fn recorder_mut(&mut self) -> &mut Recorder {
        &mut self.recorder
    }

    /// The current wall time by this plant's clock.
    pub fn now_s(&self) -> f64 {
        (self.clock)()
    }

    /// Records into `recorder` from now on (a new plant instance: a new recording); returns
    /// the old recorder, to close.
    pub fn replace_recorder(&mut self, recorder: Recorder) -> Recorder {
        self.warned = false;
        std::mem::replace(&mut self.recorder, recorder)
    }

    /// The plant and the recorder (to finish it).
    pub fn into_parts(self) -> (P, Recorder) {
        (self.inner, self.recorder)
    }
}

impl<P: Plant> Plant for RecordingPlant<P> {
    fn describe(&self) -> &PlantInfo {
        self.inner.describe()
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        self.recorder.record_command(&command, (self.clock)());
        let ack = self.inner.command(command)?;
        let boundary = !matches!(command.kind, CommandKind::Heartbeat);
        self.recorder.record_ack(&ack, (self.clock)(), boundary);
        Ok(ack)
    }

    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        self.inner.next_block(out, timeout)?;
        self.recorder.record_block(out, (self.clock)());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alc_plant::{PlantKind, PlantLimits};

    fn info() -> PlantInfo {
        PlantInfo {
            name: "unit".into(),
            kind: PlantKind::Sim,
            sample_rate_hz: 10_000.0,
            accelerometers: 1,
            has_truth: false,
            limits: PlantLimits {
                shaker_force_n: 1000.0,
                coil_current_a: 10.0,
                nominal_gap_m: 1e-3,
                touchdown_gap_m: 2e-4,
                accel_range_m_s2: 500.0,
                housing_mass_kg: 24.0,
                freq_min_rad_s: 10.0,
                freq_max_rad_s: 15_000.0,
                static_min_n: 0.0,
                static_max_n: 1000.0,
                design_preload_n: 100.0,
            },
        }
    }

    fn block(seq: u64) -> SampleBlock {
        let mut b = SampleBlock::empty();
        b.header.sample_rate_hz = 10_000.0;
        b.header.seq = seq;
        b.header.first_sample = seq * BLOCK as u64;
        b.accel_m_s2[0] = [seq as f64; BLOCK];
        b
    }

    #[test]
    fn json_numbers_read_back_bit_for_bit() {
        // A value the default serde_json parser reads one ulp off (an identified force of a run).
        let x = 510.143_372_022_068_04_f64;
        let text = serde_json::to_string(&json!({ "amplitude_n": x })).unwrap();
        let back: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(
            back["amplitude_n"].as_f64().map(f64::to_bits),
            Some(x.to_bits())
        );
    }

    #[test]
    fn every_command_kind_is_recorded_under_the_seams_code_and_read_back() {
        for kind in alc_plant::every_command_kind() {
            let (code, params, text) = command_row(&kind);
            assert_eq!(code, u32::from(kind.code().code()), "{kind:?}");
            assert_eq!(super::super::kind_name(code), kind.code().name());
            let carried = carried_params(kind.code());
            for (v, c) in params.iter().zip(carried) {
                assert_eq!(v.is_nan(), !c, "{kind:?}: {params:?}");
            }
            let var = |name: &str| param_index(name).map_or(f64::NAN, |i| params[i]);
            let back = super::super::reader::command_of(kind.code(), var, &text);
            if kind.code().has_error_values() {
                // A recording keeps error values as text only.
                assert_eq!(back, None);
                assert!(text.contains("accel_gain: 0.01"), "{text}");
            } else {
                assert_eq!(back, Some(kind));
            }
        }
        let codes = super::super::kind_codes();
        assert_eq!(codes.len(), 11);
        assert_eq!(codes[1], (2, "set_frequency"));
        assert_eq!(codes[9], (20, "ack"));
    }

    fn commanded(seq: u64) -> SampleBlock {
        let mut b = block(seq);
        b.header.settings.excitation_amplitude_n = 100.0;
        b
    }

    fn scratch(tag: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("alc-recorder-unit-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    /// A console session: two runs in one recording, each with its own `result.json`, their
    /// stages and entries in `meta.json`, which a clean close marks finished.
    #[test]
    fn a_console_recording_holds_each_run_s_result_and_stages_and_closes_finished() {
        let dir = scratch("console-runs");
        let mut rec = Recorder::create(&dir, &info(), &[]).unwrap();
        rec.record_block(&commanded(0), 100.0);
        let spec = alc_engine::record::RunSpec {
            bearing: "soft".into(),
            freq_rad_s: 650.0,
            excitation_n: 350.0,
            excitation_phase_deg: 0.0,
            static_n: 175.0,
            error_seed: None,
        };
        let refusal = alc_plant::LimitError::NotFinite {
            quantity: "force",
            value: f64::NAN,
            unit: "N",
        };
        let mut run = alc_engine::run::refused_record(&spec, &refusal, 0.5);
        run.stages.push(alc_engine::record::StageRecord {
            stage: alc_engine::record::StageName::Uncontrolled,
            u: [0.0, 0.0],
            x: [1.0, 2.0],
            excitation_fraction: 1.0,
        });
        let first = rec.record_run(1, &run, 101.0).unwrap();
        run.freq_rad_s = 700.0;
        let second = rec.record_run(2, &run, 102.0).unwrap();
        assert_eq!(first, dir.join("run-1").join(RESULT_FILE));
        assert_eq!(second, dir.join("run-2").join(RESULT_FILE));
        let back: RunRecord =
            serde_json::from_str(&std::fs::read_to_string(&second).unwrap()).unwrap();
        assert_eq!(back, run);
        rec.close(103.0);
        let meta: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(META_FILE)).unwrap()).unwrap();
        assert_eq!(meta["finished"], json!(true));
        let labels: Vec<&str> = meta["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["label"].as_str().unwrap())
            .collect();
        assert_eq!(labels, ["run 1 uncontrolled 0", "run 2 uncontrolled 0"]);
        assert_eq!(meta["runs"][1]["result_json"], json!("run-2/result.json"));
        assert_eq!(meta["runs"][0]["result"], json!("failure"));
        // No temporary file is left behind.
        assert!(!dir.join("run-1").join(".result.json.tmp").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn records_reach_the_disk_after_the_first_block_at_the_flush_interval_and_at_finish() {
        let dir = scratch("flush");
        let mut rec = Recorder::create(&dir, &info(), &[]).unwrap();
        rec.record_block(&commanded(0), 100.0);
        assert_eq!(
            rec.samples_on_disk(),
            BLOCK as u64,
            "the first block at once"
        );
        rec.record_block(&commanded(1), 100.4);
        assert_eq!(rec.samples_on_disk(), BLOCK as u64, "not due before 0.5 s");
        rec.record_block(&commanded(2), 100.5);
        assert_eq!(rec.samples_on_disk(), 3 * BLOCK as u64);
        rec.record_block(&commanded(3), 100.6);
        rec.finish(&json!({"ok": true}), 100.7).unwrap();
        assert_eq!(rec.samples_on_disk(), 4 * BLOCK as u64);
        assert_eq!(rec.paused(), None);
        let back = super::super::Recording::open(&dir).unwrap();
        assert_eq!(back.blocks(), 4);
        assert_eq!(back.block(3).unwrap().accel_m_s2[0][7], 3.0);
        // A second recording into the same directory is refused, not mixed in.
        assert!(Recorder::create(&dir, &info(), &[]).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn idle_blocks_are_summarised_but_the_pre_trigger_before_a_command_is_kept() {
        let dir = scratch("idle");
        let mut rec = Recorder::create(&dir, &info(), &[]).unwrap();
        // 300 idle blocks (3 s), a command, 20 more blocks in its post-command time.
        for seq in 0..300 {
            rec.record_block(&block(seq), 100.0 + seq as f64 * 0.01);
        }
        let cmd = Command {
            id: 1,
            kind: CommandKind::SetFrequency { freq_rad_s: 650.0 },
        };
        rec.record_command(&cmd, 103.0);
        for seq in 300..320 {
            rec.record_block(&block(seq), 100.0 + seq as f64 * 0.01);
        }
        rec.finish(&json!({"ok": true}), 104.0).unwrap();
        let back = super::super::Recording::open(&dir).unwrap();
        // The first block, the 2 s pre-trigger (200 blocks) and the 20 after the command.
        assert_eq!(back.blocks(), 1 + 200 + 20);
        assert_eq!(back.idle_blocks(), 99);
        assert_eq!(back.block(1).unwrap().header.seq, 100);
        assert_eq!(back.block(220).unwrap().header.seq, 319);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_full_disk_pauses_the_recorder_and_leaves_no_temporary_file() {
        let dir = scratch("enospc");
        let mut rec = Recorder::create(&dir, &info(), &[]).unwrap();
        // The disk fills up in the middle of the fifth block.
        rec.samples.fail_beyond =
            Some(rec.samples.data_start + 4 * rec.samples.record_size as u64 + 10);
        for seq in 0..10 {
            rec.record_block(&commanded(seq), 100.0 + seq as f64);
        }
        let why = rec.paused().unwrap().to_string();
        assert!(
            why.contains("cannot write") && why.contains("samples.nc"),
            "{why}"
        );
        rec.finish(&json!({"ok": true}), 200.0).unwrap();
        let back = super::super::Recording::open(&dir).unwrap();
        assert_eq!(
            back.blocks(),
            4,
            "the complete blocks before the disk filled"
        );
        assert!(back.result_json().is_some());
        let names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn samples_going_back_end_the_recording_and_it_stays_readable() {
        let dir = scratch("back");
        let mut rec = Recorder::create(&dir, &info(), &[]).unwrap();
        for seq in [0, 1, 2, 0, 1] {
            rec.record_block(&commanded(seq), 100.0);
        }
        let why = rec.paused().unwrap().to_string();
        assert!(why.contains("went back from '300' to '0'"), "{why}");
        rec.close(101.0);
        assert_eq!(super::super::Recording::open(&dir).unwrap().blocks(), 3);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_size_cap_pauses_the_recorder() {
        let dir = scratch("cap");
        let limits = RecordLimits {
            max_bytes: 100_000,
            min_free_bytes: 0,
        };
        let mut rec = Recorder::create_with(&dir, &info(), &[], limits).unwrap();
        for seq in 0..40 {
            rec.record_block(&commanded(seq), 100.0 + seq as f64);
        }
        let why = rec.paused().unwrap().to_string();
        assert!(why.contains("size cap of '0.1' MB"), "{why}");
        assert!(rec.bytes_on_disk() <= 100_000);
        assert!(rec.samples_on_disk() > 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
