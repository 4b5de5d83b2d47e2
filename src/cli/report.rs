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

/// `alc report DIR [--thesis-procedure DIR2]`: with DIR2, the same campaign run under the
/// thesis's procedure, the report also compares the thesis, DIR2 and DIR cell by cell.
pub fn report(dir: &Path, thesis_procedure: Option<&Path>) -> Result<()> {
    let opts = alc::report::ReportOptions {
        thesis_procedure_dir: thesis_procedure.map(Path::to_path_buf),
        ..alc::report::ReportOptions::default()
    };
    let paths = alc::report::report(dir, &opts)?;
    outln!("wrote {} files into '{}'", paths.len(), dir.display());
    Ok(())
}
