//! `alc check`: validate profiles; for rig profiles (at the thesis's frequencies) and campaign
//! profiles (at theirs, with the campaign's levitation), print at each test frequency the
//! levitation's rejection of it (notch depth or force-free rate and phase), the magnets' force
//! per µm of housing motion at it, and the slowest closed-loop pole. `--json` prints those
//! figures as one JSON array (one object per profile, bearing and frequency) and validates the
//! other profiles silently.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use alc_sim::RigModel;
use alc_sim::profile::{BearingConfig, ErrorModel, RigConfig};

use super::THESIS_FREQS;

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Profiles to check (default: every shipped profile).
    profiles: Vec<PathBuf>,
    /// Bearings to pair rig profiles with.
    #[arg(long, default_values = ["soft", "stiff"])]
    bearing: Vec<String>,
    /// Print the rig and campaign profiles' rejection figures as a JSON array instead of the
    /// tables.
    #[arg(long)]
    json: bool,
}

/// The rejection of one test frequency by one rig and bearing, as `--json` prints it.
#[derive(Debug, serde::Serialize)]
struct RejectionFigures {
    profile: String,
    bearing: String,
    freq_rad_s: f64,
    /// `notch` or `force-free` (`control.rejection`).
    rejection: &'static str,
    /// Notch gain at ω (1 = none; the force-free variant has none).
    notch_depth: f64,
    /// The force-free loop's rate and phase (absent for the notch).
    rate_1_s: Option<f64>,
    phase_deg: Option<f64>,
    /// The magnets' z force at ω per µm of housing z motion at ω (linearized loop).
    magnet_force_n_per_um: f64,
    slowest_decay_1_s: f64,
    slowest_freq_rad_s: f64,
    near_decay_1_s: f64,
}

fn shipped_profiles() -> Result<Vec<PathBuf>> {
    let dir = alc_sim::profile::profiles_dir();
    let mut out = Vec::new();
    for kind in [
        "rig",
        "bearings",
        "errors",
        "procedures",
        "campaigns",
        "budgets",
    ] {
        let d = dir.join(kind);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&d)
            .with_context(|| format!("cannot list '{}'", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        out.extend(files);
    }
    Ok(out)
}

/// What kind of profile a file is, by its folder or, failing that, by its contents. The
/// `budgets` folder holds budget profiles and their ideal base error profile.
fn kind_of(path: &Path) -> &'static str {
    let parent = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("");
    let text = || std::fs::read_to_string(path).unwrap_or_default();
    match parent {
        "rig" => "rig",
        "bearings" => "bearing",
        "errors" => "errors",
        "campaigns" => "campaign",
        "procedures" => "procedure",
        "budgets" if text().contains("[[source]]") => "budget",
        "budgets" => "errors",
        _ => {
            let text = text();
            if text.contains("[[source]]") {
                "budget"
            } else if text.contains("[magnets]") {
                "rig"
            } else if text.contains("stiffness_n_m") {
                "bearing"
            } else if text.contains("[accelerometer]") {
                "errors"
            } else if text.contains("influence_update") {
                "procedure"
            } else {
                "campaign"
            }
        }
    }
}

/// Checks a rig profile with each bearing: its rejection figures at each thesis frequency,
/// printed as a table unless `json` collects them.
fn check_rig(
    p: &Path,
    bearings: &[String],
    json: Option<&mut Vec<RejectionFigures>>,
) -> Result<()> {
    let rig = RigConfig::load(p)?;
    let mut rows = Vec::new();
    for b in bearings {
        let bearing = BearingConfig::load(&super::profile_path("bearings", b)?)?;
        let m = RigModel::new(rig.clone(), bearing, None)?;
        let head = format!("{}: rig '{}' with bearing '{b}'", p.display(), m.rig.name);
        rows.extend(rejection_rows(
            p,
            &head,
            b,
            &m,
            &THESIS_FREQS,
            json.is_none(),
        )?);
    }
    if let Some(out) = json {
        out.extend(rows);
    }
    Ok(())
}

/// The rejection figures of `model` (a rig with bearing `bearing`, from profile `p`) at each of
/// `freqs_rad_s`, printed as a table under `head` if `print`.
fn rejection_rows(
    p: &Path,
    head: &str,
    bearing: &str,
    m: &RigModel,
    freqs_rad_s: &[f64],
    print: bool,
) -> Result<Vec<RejectionFigures>> {
    let rejection = m.rig.control.rejection.name();
    if print {
        outln!(
            "{head}: bias {:.3} A top, {:.3} A bottom; rejection '{rejection}'",
            m.bias_top_a,
            m.bias_bottom_a
        );
        outln!(
            "  freq_rad_s  notch_depth  rate_1_s  phase_deg  magnet_n_per_um  slowest_pole_1_s  at_rad_s  near_w_pole_1_s"
        );
    }
    let mut rows = Vec::with_capacity(freqs_rad_s.len());
    for &w in freqs_rad_s {
        let c = m.notch_for(w)?;
        let f = RejectionFigures {
            profile: p.display().to_string(),
            bearing: bearing.to_string(),
            freq_rad_s: w,
            rejection,
            notch_depth: c.depth,
            rate_1_s: c.rejection.map(|d| d.rate_1_s),
            phase_deg: c.rejection.map(|d| d.phase_deg),
            magnet_force_n_per_um: alc_sim::stability::magnet_force_n_per_um(m, w, &c)?,
            slowest_decay_1_s: c.slowest_decay_1_s,
            slowest_freq_rad_s: c.slowest_freq_rad_s,
            near_decay_1_s: c.near_decay_1_s,
        };
        if print {
            let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
            outln!(
                "  {w:>10.0}  {:>11.2}  {:>8}  {:>9}  {:>15.3}  {:>16.2}  {:>8.0}  {:>15.2}",
                f.notch_depth,
                opt(f.rate_1_s),
                opt(f.phase_deg),
                f.magnet_force_n_per_um,
                f.slowest_decay_1_s,
                f.slowest_freq_rad_s,
                f.near_decay_1_s
            );
        }
        rows.push(f);
    }
    Ok(rows)
}

/// Checks one profile of any kind and prints what it holds.
fn check_one(
    p: &Path,
    bearings: &[String],
    json: Option<&mut Vec<RejectionFigures>>,
) -> Result<()> {
    let quiet = json.is_some();
    match kind_of(p) {
        "rig" => check_rig(p, bearings, json)?,
        "bearing" => {
            let b = BearingConfig::load(p)?;
            if quiet {
                return Ok(());
            }
            outln!(
                "{}: bearing '{}': kzz {:.3e} N/m, czz {:.3e} N s/m",
                p.display(),
                b.name,
                b.kzz_n_m(),
                b.czz_n_s_m()
            );
        }
        "errors" => {
            let e = ErrorModel::load(p)?;
            if !quiet {
                outln!("{}: error model '{}' ok", p.display(), e.name);
            }
        }
        "procedure" => {
            let pr = alc::procedure::ProcedureProfile::load(p)?;
            if !quiet {
                outln!(
                    "{}: procedure '{}': {} iterations, {} attempts, settle at {:e} of the change and {} noise floors ok",
                    p.display(),
                    pr.name,
                    pr.max_iterations,
                    pr.max_attempts,
                    pr.settle.tolerance,
                    pr.settle.noise_factor
                );
            }
        }
        "budget" => check_budget(p, quiet)?,
        _ => check_campaign(p, json)?,
    }
    Ok(())
}

/// Checks a campaign profile and everything it refers to: the rig, each bearing and the error
/// model load and validate, each bearing builds a rig model with that rig, every test frequency
/// has a notch and lies within the plant's limits, and every load case (each fixed amplitude on
/// the static preload, and the compensation's first probe) passes the plant's test-point check.
/// The first problem found is the error, naming the file or the value.
fn check_campaign(p: &Path, json: Option<&mut Vec<RejectionFigures>>) -> Result<()> {
    let c = alc::campaign::CampaignProfile::load(p)?;
    let models = check_campaign_parts(&c)?;
    // The rejection figures of the campaign's own levitation (its `rejection` key, or its rig's),
    // at its frequencies, from the models the check built (their pre-flight choices cached).
    let mut rows = Vec::new();
    for (b, m) in c.bearings.iter().zip(&models) {
        let head = format!(
            "{}: campaign '{}' with bearing '{}'",
            p.display(),
            c.name,
            b.name
        );
        rows.extend(rejection_rows(
            p,
            &head,
            &b.name,
            m,
            &c.freqs_rad_s,
            json.is_none(),
        )?);
    }
    if let Some(out) = json {
        out.extend(rows);
        return Ok(());
    }
    outln!(
        "{}: campaign '{}': {} runs; rig, {} bearings{}, {} frequencies and {} loads ok",
        p.display(),
        c.name,
        alc::campaign::plan(&c).len(),
        c.bearings.len(),
        if c.errors.is_some() {
            ", error model"
        } else {
            ""
        },
        c.freqs_rad_s.len(),
        c.loads.len()
    );
    Ok(())
}

/// Checks a budget profile: its campaign part as a campaign is checked (with the ideal base as
/// its error model), every source's overlays (they parse and validate on load, naming the
/// source), and, for a source that changes the rig, the pre-flight of that rig with each
/// bearing and the source's errors at each frequency.
fn check_budget(p: &Path, quiet: bool) -> Result<()> {
    let b = alc::budget::BudgetProfile::load(p)?;
    let c = &b.campaign;
    check_campaign_parts(c)?;
    let base_rig = RigConfig::load(&c.rig)?;
    for s in b.sources.iter().filter(|s| s.rig != base_rig) {
        for bearing in &c.bearings {
            let at = |w: f64| {
                format!(
                    "budget '{}': source '{}', bearing '{}' at {w} rad/s",
                    c.name, s.name, bearing.name
                )
            };
            let bc = BearingConfig::load(&bearing.profile)?;
            let m = alc_sim::RigModel::new(s.rig.clone(), bc, Some(s.errors.clone()))
                .with_context(|| at(0.0))?;
            for &w in &c.freqs_rad_s {
                m.notch_for(w).with_context(|| at(w))?;
            }
        }
    }
    if !quiet {
        outln!(
            "{}: budget '{}': {} rows, {} bearings, {} frequencies, {} seeds per cell ok",
            p.display(),
            c.name,
            b.sources.len(),
            c.bearings.len(),
            c.freqs_rad_s.len(),
            c.runs_per_cell
        );
    }
    Ok(())
}

/// The checks of a campaign profile's parts, shared by campaign and budget profiles; the model
/// of each bearing, in order.
fn check_campaign_parts(
    c: &alc::campaign::CampaignProfile,
) -> Result<Vec<std::sync::Arc<RigModel>>> {
    let file = |what: &str, f: &Path| format!("campaign '{}': {what} '{}'", c.name, f.display());
    RigConfig::load(&c.rig).with_context(|| file("rig", &c.rig))?;
    if let Some(e) = &c.errors {
        ErrorModel::load(e).with_context(|| file("error model", e))?;
    }
    let mut models = Vec::with_capacity(c.bearings.len());
    for b in &c.bearings {
        let what = format!("bearing '{}'", b.name);
        BearingConfig::load(&b.profile).with_context(|| file(&what, &b.profile))?;
        let m = c
            .model(b)
            .with_context(|| format!("campaign '{}': {what} with its rig", c.name))?;
        let limits = m.limits();
        for &w in &c.freqs_rad_s {
            let at = || format!("campaign '{}': {what} at {w} rad/s", c.name);
            limits.check_frequency(w).with_context(at)?;
            m.notch_for(w).with_context(at)?;
            for load in &c.loads {
                let amplitude_n = match load {
                    alc::campaign::Load::Fixed { amplitude_n } => *amplitude_n,
                    alc::campaign::Load::Compensated => {
                        c.compensation.as_ref().map_or(0.0, |s| s.probe_n)
                    }
                };
                limits
                    .check_test_point(w, amplitude_n, c.static_n)
                    .with_context(|| format!("{}, load '{}'", at(), load.label()))?;
            }
        }
        models.push(m);
    }
    Ok(models)
}

pub fn check(a: CheckArgs) -> Result<()> {
    let profiles = if a.profiles.is_empty() {
        shipped_profiles()?
    } else {
        a.profiles
    };
    let mut failed = 0;
    let mut figures = Vec::new();
    for p in &profiles {
        let json = a.json.then_some(&mut figures);
        if let Err(e) = check_one(p, &a.bearing, json) {
            if super::is_broken_pipe(&e) {
                return Err(e);
            }
            failed += 1;
            eprintln!("alc: refused: {e:#}");
        }
    }
    if failed > 0 {
        bad_input!("{failed} of {} profiles refused", profiles.len());
    }
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&figures)?);
    } else {
        outln!("{} profiles ok", profiles.len());
    }
    Ok(())
}
