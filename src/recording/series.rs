//! Sample series as CSV: the one writer of sample blocks to a CSV file, used by `alc simulate`
//! (`channels.csv`) and by the campaign's recorded runs (`series/<key>.csv`).
//!
//! A series is a list of [`SeriesColumn`]s: a header line of their names (SI unit suffixes, the
//! names of the NetCDF recording's variables where the column is one) and one line per sample.
//! Time is written with six decimals (`0.000100`), every other value in Rust's shortest exponent
//! form (`-4.03613798548994e-3`, `0e0`). The file is written through the `csv` crate with the
//! project's CSV policy ([`crate::table::csv_writer`]).
//!
//! [`SeriesPlant`] wraps any plant and writes every block it hands out, so a run driven through
//! the `Plant` trait leaves its series behind; a write error stops the writing and is returned
//! by [`SeriesPlant::finish`]. This module writes only; it reads no series back.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use alc_plant::{Ack, BLOCK_LEN, Command, GAP_CHANNELS, Plant, PlantError, PlantInfo, SampleBlock};

use super::Channel;

/// Why a series could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SeriesError {
    #[error("cannot create '{}'", path.display())]
    Create {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write '{}'", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
}

/// What a column of a series holds at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleValue {
    /// Time since the plant's sample 0, in seconds.
    Time,
    /// Accelerometer `k`, in m/s².
    Accel(usize),
    /// Gap sensor `k` (pairs a to d), in metres.
    Gap(usize),
    /// Coil current `k` (a top, a bottom, b top, …), in amperes.
    Coil(usize),
    /// Relative displacement sensor `k` (from 0), in metres.
    RelDisp(usize),
    /// Excitation shaker force, in newtons.
    ExcitationForce,
    /// Cancellation shaker force, in newtons.
    CancellationForce,
    /// The housing's z: the mean of the gap sensors (over the rectangle, the centre of gravity's
    /// gap) less the nominal gap, in metres.
    HousingZ { nominal_gap_m: f64 },
    /// Truth: the bearing's z force on the housing, in newtons.
    TruthBearingForce,
    /// Truth: the housing's z acceleration, in m/s².
    TruthHousingAccel,
}

impl SampleValue {
    /// The recording's channel of the same value, if it is one.
    fn channel(self) -> Option<Channel> {
        Some(match self {
            SampleValue::Time => Channel::Time,
            SampleValue::Accel(k) => Channel::Accel(k),
            SampleValue::Gap(k) => Channel::Gap(k),
            SampleValue::Coil(k) => Channel::Coil(k),
            SampleValue::RelDisp(k) => Channel::RelDisp(k),
            SampleValue::ExcitationForce => Channel::ExcitationForce,
            SampleValue::CancellationForce => Channel::CancellationForce,
            SampleValue::TruthBearingForce => Channel::TruthBearingForce,
            SampleValue::TruthHousingAccel => Channel::TruthHousingAccel,
            SampleValue::HousingZ { .. } => return None,
        })
    }

    /// The name with its SI unit suffix (the recording's variable name where there is one).
    pub fn name(self) -> String {
        self.channel()
            .map_or_else(|| "housing_z_m".to_string(), Channel::name)
    }

    /// The value at sample `i` of `block`.
    pub fn get(self, block: &SampleBlock, i: usize) -> f64 {
        match (self, self.channel()) {
            (SampleValue::HousingZ { nominal_gap_m }, _) => {
                (0..GAP_CHANNELS).map(|k| block.gap_m[k][i]).sum::<f64>() / GAP_CHANNELS as f64
                    - nominal_gap_m
            }
            (_, Some(c)) => c.get(block, i, f64::NAN),
            (_, None) => f64::NAN,
        }
    }

    /// The value as a CSV cell.
    fn cell(self, x: f64) -> String {
        match self {
            SampleValue::Time => format!("{x:.6}"),
            _ => format!("{x:e}"),
        }
    }
}

/// One column of a series: its header name and its value.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesColumn {
    pub name: String,
    pub value: SampleValue,
}

impl SeriesColumn {
    /// A column under the value's own name.
    pub fn of(value: SampleValue) -> Self {
        Self {
            name: value.name(),
            value,
        }
    }

    /// A column under another name (which must carry the SI unit too).
    pub fn named(name: &str, value: SampleValue) -> Self {
        Self {
            name: name.to_string(),
            value,
        }
    }
}

/// The columns of `alc simulate`'s `channels.csv`: time, every accelerometer, gap and coil
/// channel, the relative displacements, both shaker forces, the housing's z and the truths.
pub fn simulate_columns(accelerometers: usize, nominal_gap_m: f64) -> Vec<SeriesColumn> {
    let mut v = vec![SampleValue::Time];
    v.extend((0..accelerometers).map(SampleValue::Accel));
    v.extend((0..GAP_CHANNELS).map(SampleValue::Gap));
    v.extend((0..alc_plant::COIL_CHANNELS).map(SampleValue::Coil));
    v.extend((0..alc_plant::REL_DISP_CHANNELS).map(SampleValue::RelDisp));
    v.extend([
        SampleValue::ExcitationForce,
        SampleValue::CancellationForce,
        SampleValue::HousingZ { nominal_gap_m },
        SampleValue::TruthBearingForce,
        SampleValue::TruthHousingAccel,
    ]);
    v.into_iter().map(SeriesColumn::of).collect()
}

/// The columns of a campaign's recorded run (`series/<key>.csv`): time, the first accelerometer
/// (`accel_m_s2`), the cancellation force, both relative displacements and the true bearing
/// force.
pub fn campaign_columns() -> Vec<SeriesColumn> {
    vec![
        SeriesColumn::of(SampleValue::Time),
        SeriesColumn::named("accel_m_s2", SampleValue::Accel(0)),
        SeriesColumn::of(SampleValue::CancellationForce),
        SeriesColumn::of(SampleValue::RelDisp(0)),
        SeriesColumn::of(SampleValue::RelDisp(1)),
        SeriesColumn::of(SampleValue::TruthBearingForce),
    ]
}

/// Writes sample blocks to a CSV file, one line per sample.
pub struct SeriesWriter {
    out: csv::Writer<BufWriter<File>>,
    path: PathBuf,
    columns: Vec<SeriesColumn>,
    rows: u64,
    cells: Vec<String>,
}

impl std::fmt::Debug for SeriesWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SeriesWriter")
            .field("path", &self.path)
            .field("columns", &self.columns)
            .field("rows", &self.rows)
            .finish_non_exhaustive()
    }
}

impl SeriesWriter {
    /// Creates the file (and its folder) and writes the header line.
    pub fn create(path: &Path, columns: Vec<SeriesColumn>) -> Result<Self, SeriesError> {
        let create = |source| SeriesError::Create {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(create)?;
        }
        let file = File::create(path).map_err(create)?;
        let mut w = Self {
            out: crate::table::csv_writer(BufWriter::new(file)),
            path: path.to_path_buf(),
            columns,
            rows: 0,
            cells: Vec::new(),
        };
        let header: Vec<String> = w.columns.iter().map(|c| c.name.clone()).collect();
        w.out.write_record(&header).map_err(|e| w.write_error(e))?;
        Ok(w)
    }

    fn write_error(&self, source: csv::Error) -> SeriesError {
        SeriesError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes every sample of `block`.
    pub fn write_block(&mut self, block: &SampleBlock) -> Result<(), SeriesError> {
        for i in 0..BLOCK_LEN {
            self.cells.clear();
            self.cells.extend(
                self.columns
                    .iter()
                    .map(|c| c.value.cell(c.value.get(block, i))),
            );
            if let Err(e) = self.out.write_record(&self.cells) {
                return Err(self.write_error(e));
            }
            self.rows += 1;
        }
        Ok(())
    }

    /// Sample lines written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes the file; returns the number of sample lines.
    pub fn finish(mut self) -> Result<u64, SeriesError> {
        if let Err(e) = self.out.flush() {
            return Err(self.write_error(e.into()));
        }
        Ok(self.rows)
    }
}

/// A plant whose every block is also written to a series.
#[derive(Debug)]
pub struct SeriesPlant<P> {
    inner: P,
    writer: SeriesWriter,
    error: Option<SeriesError>,
}

impl<P: Plant> SeriesPlant<P> {
    pub fn new(inner: P, writer: SeriesWriter) -> Self {
        Self {
            inner,
            writer,
            error: None,
        }
    }

    /// Ends the series: the first write error if there was one, else the plant and the number
    /// of sample lines.
    pub fn finish(self) -> Result<(P, u64), SeriesError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let rows = self.writer.finish()?;
        Ok((self.inner, rows))
    }
}

impl<P: Plant> Plant for SeriesPlant<P> {
    fn describe(&self) -> &PlantInfo {
        self.inner.describe()
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        self.inner.command(command)
    }

    fn next_block(&mut self, out: &mut SampleBlock, timeout: Duration) -> Result<(), PlantError> {
        self.inner.next_block(out, timeout)?;
        if self.error.is_none()
            && let Err(e) = self.writer.write_block(out)
        {
            self.error = Some(e);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("alc-series-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn block(first_sample: u64) -> SampleBlock {
        let mut b = SampleBlock::empty();
        b.header.first_sample = first_sample;
        b.header.sample_rate_hz = 10_000.0;
        for i in 0..BLOCK_LEN {
            b.accel_m_s2[0][i] = i as f64 * 1e-3;
            for k in 0..GAP_CHANNELS {
                b.gap_m[k][i] = 5e-4 + 1e-6 * k as f64;
            }
            b.shaker_force_n[alc_plant::CANCELLATION][i] = -2.5;
        }
        b
    }

    #[test]
    fn a_series_has_si_headers_and_one_line_per_sample() {
        let dir = scratch("simulate");
        let path = dir.join("sub/channels.csv");
        let mut w = SeriesWriter::create(&path, simulate_columns(2, 5e-4)).unwrap();
        w.write_block(&block(0)).unwrap();
        w.write_block(&block(BLOCK_LEN as u64)).unwrap();
        assert_eq!(w.finish().unwrap(), 2 * BLOCK_LEN as u64);
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header.len(), 1 + 2 + 4 + 8 + 2 + 2 + 1 + 2);
        assert_eq!(header[0], "time_s");
        assert_eq!(header[1], "accel_0_m_s2");
        assert!(header.contains(&"coil_d_bottom_a"));
        assert!(header.contains(&"housing_z_m"));
        for name in &header {
            assert!(
                ["_s", "_m", "_a", "_n", "_m_s2"]
                    .iter()
                    .any(|u| name.ends_with(u)),
                "'{name}' has no SI unit suffix"
            );
        }
        let rows: Vec<&str> = lines.collect();
        assert_eq!(rows.len(), 2 * BLOCK_LEN);
        let second: Vec<&str> = rows[1].split(',').collect();
        assert_eq!(second.len(), header.len());
        assert_eq!(second[0], "0.000100");
        assert_eq!(second[1], "1e-3");
        // The housing's z: the mean gap (5e-4 + 1.5e-6) less the nominal gap.
        let z: f64 = second[header.iter().position(|h| *h == "housing_z_m").unwrap()]
            .parse()
            .unwrap();
        assert!((z - 1.5e-6).abs() < 1e-15, "{z}");
        assert!(rows[BLOCK_LEN].starts_with(&format!("{:.6},", BLOCK_LEN as f64 / 1e4)));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_campaign_series_keeps_its_header() {
        let dir = scratch("campaign");
        let path = dir.join("s.csv");
        let mut w = SeriesWriter::create(&path, campaign_columns()).unwrap();
        w.write_block(&block(0)).unwrap();
        assert_eq!(w.rows(), BLOCK_LEN as u64);
        w.finish().unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with(
            "time_s,accel_m_s2,cancellation_force_n,rel_disp_1_m,rel_disp_2_m,truth_bearing_force_n\n\
             0.000000,0e0,-2.5e0,"
        ));
        assert_eq!(text.lines().count(), 1 + BLOCK_LEN);
        let e = SeriesWriter::create(&dir.join("s.csv/x.csv"), campaign_columns()).unwrap_err();
        assert!(e.to_string().contains("cannot create"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
