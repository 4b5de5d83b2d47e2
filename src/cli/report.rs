//! `alc report`: write a campaign's tables and figures (also called by `alc campaign` once its
//! runs are in).

use std::path::{Path, PathBuf};

use anyhow::Result;

/// Writes the report of the campaign in `dir` with the default options; returns the paths.
pub fn write_report(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(alc::report::report(
        dir,
        &alc::report::ReportOptions::default(),
    )?)
}

pub fn report(dir: &Path) -> Result<()> {
    let paths = write_report(dir)?;
    outln!("wrote {} files into '{}'", paths.len(), dir.display());
    Ok(())
}
