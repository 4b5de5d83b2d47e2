//! `alc design`: design utilities, magnet sizing and stiffness matching.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;

use alc_sim::profile::{RigConfig, resolve};

#[derive(Debug, Subcommand)]
pub enum DesignCmd {
    /// Size the magnet pairs (thesis 3.3.2, Figure 3.10).
    Magnets {
        /// Rig profile.
        profile: Option<String>,
        /// Output directory for the table, the SVG and the force-table CSV.
        #[arg(long, default_value = "design")]
        out: PathBuf,
    },
    /// Match bearing stiffness between rigs by natural frequency (eq. 5.1, Tables 3-4).
    Stiffness {
        /// The masses of the rig measured on, in kg: housing,shaft (`60,50` or `60 50`).
        #[arg(long, required = true, value_delimiter = ',', num_args = 1..=2)]
        from_masses_kg: Vec<f64>,
        /// The bearing stiffness measured on that rig, in N/m.
        #[arg(long)]
        stiffness_n_m: f64,
        /// The masses of the rig to match, in kg: housing,shaft.
        #[arg(long, required = true, value_delimiter = ',', num_args = 1..=2)]
        to_masses_kg: Vec<f64>,
    },
}

fn magnets(profile: Option<&str>, out: &PathBuf) -> Result<()> {
    let path = resolve("rig", profile.unwrap_or("alctr-2017"));
    let rig = RigConfig::load(&path)?;
    let design = alc::design::design_magnets(&rig, &alc::design::MagnetDesignOptions::default())?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create '{}'", out.display()))?;
    for (name, text) in [
        ("magnets.md", &design.markdown),
        ("magnets.svg", &design.svg),
        ("force-table.csv", &design.force_table_csv),
    ] {
        let p = out.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write '{}'", p.display()))?;
    }
    outln!("{}", design.markdown);
    outln!(
        "wrote magnets.md, magnets.svg and force-table.csv into '{}'",
        out.display()
    );
    Ok(())
}

/// The two masses of a `--…-masses-kg` flag.
fn pair(flag: &str, v: &[f64]) -> Result<(f64, f64)> {
    match v {
        [a, b] => Ok((*a, *b)),
        _ => bad_input!(
            "{flag} takes two masses in kg (housing,shaft), e.g. '60,50'; got {}",
            v.len()
        ),
    }
}

pub fn design(d: DesignCmd) -> Result<()> {
    match d {
        DesignCmd::Magnets { profile, out } => magnets(profile.as_deref(), &out),
        DesignCmd::Stiffness {
            from_masses_kg,
            stiffness_n_m,
            to_masses_kg,
        } => {
            let from = pair("--from-masses-kg", &from_masses_kg)?;
            let to = pair("--to-masses-kg", &to_masses_kg)?;
            let (wn, k) = alc::design::design_stiffness(from, stiffness_n_m, to)?;
            outln!("natural frequency {wn:.0} rad/s; equivalent stiffness {k:.3e} N/m");
            Ok(())
        }
    }
}
