//! `alc compensate`: the force-frequency table that gives a target relative displacement
//! (thesis 4.6.1).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use super::{RigSelect, THESIS_FREQS, model};

#[derive(Debug, Args)]
pub struct CompensateArgs {
    #[command(flatten)]
    rig: RigSelect,
    /// Target relative displacement amplitude, in metres.
    #[arg(long, default_value_t = 5e-6)]
    target_m: f64,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

pub fn compensate(a: CompensateArgs) -> Result<()> {
    let m = model(&a.rig.rig, &a.rig.bearing, None)?;
    let opts = alc::compensate::CompensateOptions {
        target_m: a.target_m,
        ..alc::compensate::CompensateOptions::default()
    };
    let t = alc::compensate::compensate(&m, &THESIS_FREQS, &opts)?;
    t.save(&a.out)?;
    for p in &t.points {
        outln!(
            "{:>6.0} rad/s: {:>8.2} N -> {:.4e} m",
            p.freq_rad_s,
            p.excitation_n,
            p.rel_disp_m
        );
    }
    outln!("wrote '{}'", a.out.display());
    Ok(())
}
