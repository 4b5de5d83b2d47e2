//! Writing the session's results (issue 13 item 4): the row a run adds to the session's
//! `results.csv` as it ends ([`append_session_csv`]) and the report the `e` key writes into a
//! directory the operator names ([`write_report`]: `report.md` and `results.csv`).
//!
//! The only console module besides `shell` that touches files; the shell calls it. Rows and
//! numbers come from `results`, so the screen, the Markdown and the CSV say the same.
//! Decisions where the issue is silent: the session's `results.csv` sits in the recording
//! directory (`--record-dir`), beside the recordings, and holds every session's runs with a
//! `session` column (the header is written when the file is new); each row is written with
//! one `write` and no buffering, so a killed console loses no finished run. The export
//! overwrites `report.md` and `results.csv` in the directory it is given (each export holds
//! the whole session so far) and refuses a path that is a file.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use alc_engine::record::RunRecord;
use alc_plant::PlantInfo;

use super::results::{CSV_HEADER, History, ResultRow, TABLE_HEADER, csv_fields, report_fields};
use super::results::{class_label, utc};
use crate::recording::Recorder;

/// The report's Markdown file, in the export directory.
pub const REPORT_MD: &str = "report.md";
/// The runs as CSV, in the export directory and in the recording directory (the session's).
pub const RESULTS_CSV: &str = "results.csv";

/// Why results could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("'{}' is a file, not a directory", .0.display())]
    NotADirectory(PathBuf),
    #[error("cannot create the directory '{}'", .path.display())]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write '{}'", .path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot format a CSV row for '{}'", .path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
}

/// Where `e` offers to write the report: `<record dir>/report-<session>` beside the
/// recordings, or `alc-report-<session>` in the working directory when the console does not
/// record.
pub fn default_export_dir(record_dir: Option<&Path>, session: &str) -> PathBuf {
    match record_dir {
        Some(d) => d.join(format!("report-{session}")),
        None => PathBuf::from(format!("alc-report-{session}")),
    }
}

/// Saves each run as it ends, on the plant thread: numbers it in the session, writes its
/// `result.json` into the connection's recording and its row into the session's
/// `results.csv` in the recording directory.
#[derive(Debug, Clone)]
pub struct RunSaver {
    session: String,
    session_csv: Option<PathBuf>,
    next: u32,
}

impl RunSaver {
    /// A saver for the session `session`; `record_dir`: the recording directory, if the
    /// console records.
    pub fn new(record_dir: Option<&Path>, session: impl Into<String>) -> Self {
        RunSaver {
            session: session.into(),
            session_csv: record_dir.map(|d| d.join(RESULTS_CSV)),
            next: 1,
        }
    }

    /// The run's row (numbered, `saved` where its `result.json` went) and what could not be
    /// saved, as warnings for the event log (the run is shown and kept either way).
    pub fn save(
        &mut self,
        record: RunRecord,
        aborted: bool,
        plant: &PlantInfo,
        recorder: Option<&mut Recorder>,
        now_unix_s: f64,
    ) -> (ResultRow, Vec<String>) {
        let number = self.next;
        self.next += 1;
        let mut warnings = Vec::new();
        let saved = recorder.and_then(|rec| match rec.record_run(number, &record, now_unix_s) {
            Ok(path) => Some(path),
            Err(e) => {
                warnings.push(format!(
                    "run {number}'s result is not in the recording: {}",
                    alc_plant::error_chain(&e)
                ));
                None
            }
        });
        let row = ResultRow {
            number,
            ended_unix_s: now_unix_s,
            plant: plant.name.clone(),
            plant_kind: plant.kind.to_string(),
            record,
            saved,
            aborted,
        };
        if let Some(csv) = &self.session_csv
            && let Err(e) = append_session_csv(csv, &self.session, &row)
        {
            warnings.push(format!(
                "run {number} is not in the session's results: {}",
                alc_plant::error_chain(&e)
            ));
        }
        (row, warnings)
    }
}

/// CSV lines of `rows` (with the header when `header`), as one text.
fn csv_text<'a>(
    path: &Path,
    session: &str,
    rows: impl IntoIterator<Item = &'a ResultRow>,
    header: bool,
) -> Result<Vec<u8>, ExportError> {
    let err = |source| ExportError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
    if header {
        w.write_record(CSV_HEADER).map_err(err)?;
    }
    for row in rows {
        w.write_record(csv_fields(session, row)).map_err(err)?;
    }
    w.into_inner().map_err(|e| ExportError::Write {
        path: path.to_path_buf(),
        source: e.into_error(),
    })
}

/// Appends a run's row to the session's CSV at `path` (the header first when the file is new
/// or empty), in one write.
pub fn append_session_csv(path: &Path, session: &str, row: &ResultRow) -> Result<(), ExportError> {
    let new = std::fs::metadata(path).map_or(true, |m| m.len() == 0);
    let text = csv_text(path, session, [row], new)?;
    let write_err = |source| ExportError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(write_err)?;
    f.write_all(&text).map_err(write_err)?;
    f.flush().map_err(write_err)
}

/// The session's report in Markdown: a table of every run, then each run's results in full.
pub fn markdown(history: &History, written_unix_s: f64) -> String {
    let mut md = String::from("# ALC console session report\n\n");
    md.push_str(&format!(
        "Session `{}`, {} run(s), written {} UTC. Intervals are 95 % half-widths of the \
         measured noise and residual (not calibration bias); `—` marks what a run did not \
         measure. The same runs, in full precision: `{RESULTS_CSV}`.\n\n",
        history.session,
        history.rows.len(),
        utc(written_unix_s)
    ));
    if history.rows.is_empty() {
        md.push_str("No run has ended in this session yet.\n");
        return md;
    }
    md.push_str(&format!("| {} |\n", TABLE_HEADER.join(" | ")));
    md.push_str(&format!("|{}\n", "---|".repeat(TABLE_HEADER.len())));
    for row in &history.rows {
        let cells = super::results::table_cells(row);
        md.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    for row in &history.rows {
        md.push_str(&format!(
            "\n## Run {} — {} ({} UTC)\n\n",
            row.number,
            class_label(row.record.result).to_lowercase(),
            utc(row.ended_unix_s)
        ));
        for (label, value) in report_fields(row) {
            md.push_str(&format!("- {label}: {value}\n"));
        }
    }
    md
}

/// Writes `report.md` and `results.csv` of the session into `dir` (created if need be; a path
/// that is a file is refused). Returns the files written.
pub fn write_report(
    dir: &Path,
    history: &History,
    written_unix_s: f64,
) -> Result<Vec<PathBuf>, ExportError> {
    if dir.exists() && !dir.is_dir() {
        return Err(ExportError::NotADirectory(dir.to_path_buf()));
    }
    std::fs::create_dir_all(dir).map_err(|source| ExportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let md_path = dir.join(REPORT_MD);
    let csv_path = dir.join(RESULTS_CSV);
    let csv = csv_text(&csv_path, &history.session, &history.rows, true)?;
    for (path, bytes) in [
        (&md_path, markdown(history, written_unix_s).into_bytes()),
        (&csv_path, csv),
    ] {
        std::fs::write(path, bytes).map_err(|source| ExportError::Write {
            path: path.clone(),
            source,
        })?;
    }
    Ok(vec![md_path, csv_path])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::results::tests::{failed_row, strong_row};

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("alc-export-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_file(&d);
        d
    }

    fn history() -> History {
        let mut h = History::new("1797347000-42", PathBuf::from("rec/report"));
        h.rows.push(strong_row(1, "sim-a"));
        h.rows.push(failed_row(2, "sim-b"));
        h
    }

    #[test]
    fn the_session_csv_gets_a_header_once_and_a_row_per_run() {
        let dir = scratch("session");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(RESULTS_CSV);
        let h = history();
        for row in &h.rows {
            append_session_csv(&path, &h.session, row).unwrap();
        }
        let mut r = csv::Reader::from_path(&path).unwrap();
        assert_eq!(r.headers().unwrap().iter().collect::<Vec<_>>(), CSV_HEADER);
        let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(&rows[0][1], "1");
        assert_eq!(&rows[0][3], "sim-a");
        assert_eq!(&rows[1][10], "failure");
        assert_eq!(&rows[1][14], "", "a failure has no force");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_report_holds_every_run_and_refuses_a_file() {
        let dir = scratch("report");
        let files = write_report(&dir, &history(), 1_797_347_100.0).unwrap();
        assert_eq!(files, vec![dir.join(REPORT_MD), dir.join(RESULTS_CSV)]);
        let md = std::fs::read_to_string(&files[0]).unwrap();
        assert!(md.contains("## Run 1 — strong"), "{md}");
        assert!(md.contains("## Run 2 — failure"), "{md}");
        assert!(md.contains("- stiffness k: 1.346e7 N/m ±0.400 %"), "{md}");
        assert!(md.contains("| 2 | 15:03:31 | sim-b |"), "{md}");
        assert!(!md.contains("NaN") && !md.contains("inf"), "{md}");
        let csv = std::fs::read_to_string(&files[1]).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        // Again into the same directory: the whole session, overwritten.
        write_report(&dir, &history(), 1_797_347_200.0).unwrap();
        let csv = std::fs::read_to_string(&files[1]).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        let file = dir.join(REPORT_MD);
        let e = write_report(&file, &history(), 0.0).unwrap_err();
        assert!(matches!(e, ExportError::NotADirectory(_)), "{e}");
        assert!(e.to_string().contains("is a file, not a directory"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn an_empty_session_still_writes_a_report_that_says_so() {
        let dir = scratch("empty");
        let h = History::new("s", dir.clone());
        let files = write_report(&dir, &h, 0.0).unwrap();
        let md = std::fs::read_to_string(&files[0]).unwrap();
        assert!(md.contains("No run has ended"), "{md}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
