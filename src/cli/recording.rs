//! `alc export` and `alc analyze`: a recording's channels and events as CSV, and every stage
//! recomputed from a recording's blocks alone.

use std::path::Path;

use anyhow::Result;

pub fn export(recording: &Path, csv: &Path) -> Result<()> {
    alc::recording::export_csv(recording, csv)?;
    outln!(
        "wrote samples.csv, idle.csv and events.csv into '{}'",
        csv.display()
    );
    Ok(())
}

pub fn analyze(recording: &Path, min_periods: Option<u32>, min_seconds: Option<f64>) -> Result<()> {
    let rec = alc::recording::Recording::open(recording)?;
    let mut window = rec.window().unwrap_or_default();
    if let Some(p) = min_periods {
        window.min_periods = p;
    }
    if let Some(s) = min_seconds {
        window.min_seconds = s;
    }
    let analysis = alc::recording::analyze_recording(&rec, window)?;
    out!("{}", analysis.report());
    Ok(())
}
