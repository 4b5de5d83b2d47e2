//! Campaign profiles: TOML in, a validated [`CampaignProfile`] out (STYLE 15).
//!
//! A raw serde struct with `deny_unknown_fields` and unit-suffixed keys is checked by small
//! functions whose messages name the file, the key, the bad value and the allowed range. Paths
//! inside a profile are relative to the profile file. The profile's text is kept verbatim: a
//! campaign directory stores it as `campaign.toml`, and a resumed or merged campaign compares it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use alc_sim::profile::{ProfileError, Rejection, RigConfig};
use alc_sim::{RigModel, SimError};
use serde::Deserialize;

use super::CampaignError;
use crate::procedure::ProcedureProfile;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: String,
    seed: u64,
    rig: String,
    errors: Option<String>,
    runs_per_cell: u32,
    static_n: f64,
    excitation_phase_deg: f64,
    freqs_rad_s: Vec<f64>,
    bearings: Vec<RawBearing>,
    loads: RawLoads,
    compensation: Option<RawCompensation>,
    strong_max_amplitude_pct: Option<f64>,
    procedure: Option<String>,
    rejection: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBearing {
    name: String,
    profile: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoads {
    compensated: bool,
    fixed_amplitudes_n: Vec<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCompensation {
    target_m: f64,
    tolerance_pct: f64,
    probe_n: f64,
}

/// One bearing of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct BearingEntry {
    /// Name used in run keys, file names and reports (letters, digits, `-` and `_`).
    pub name: String,
    /// The bearing profile, resolved against the campaign profile's folder.
    pub profile: PathBuf,
}

/// A load case of a campaign (thesis §5.1.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Load {
    /// The excitation of the bearing's force-frequency table (thesis §4.6.1).
    Compensated,
    /// A fixed excitation amplitude at every frequency, in newtons.
    Fixed { amplitude_n: f64 },
}

impl Load {
    /// The label in run keys, CSVs and reports: `compensated`, or the amplitude in newtons as
    /// Rust's shortest display writes it (`350`, `50`, `12.5`).
    pub fn label(&self) -> String {
        match self {
            Load::Compensated => "compensated".into(),
            Load::Fixed { amplitude_n } => format!("{amplitude_n}"),
        }
    }
}

/// The compensation settings of a campaign.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompensationSettings {
    /// Target relative displacement amplitude, in metres.
    pub target_m: f64,
    /// Accepted deviation from the target, as a fraction.
    pub tolerance_frac: f64,
    /// Amplitude of the first probe, in newtons.
    pub probe_n: f64,
}

/// A validated campaign profile.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignProfile {
    pub name: String,
    /// Where the profile came from.
    pub source: PathBuf,
    /// The profile's text, verbatim.
    pub text: String,
    /// Campaign seed; each run's seed derives from it and the run's coordinates.
    pub seed: u64,
    /// The rig profile.
    pub rig: PathBuf,
    /// The error model profile; `None` runs with ideal sensors.
    pub errors: Option<PathBuf>,
    /// Monte Carlo runs per cell.
    pub runs_per_cell: u32,
    /// Static preload of the excitation shaker, in newtons.
    pub static_n: f64,
    /// Excitation phase of `cos ωt`, in degrees.
    pub excitation_phase_deg: f64,
    /// Test frequencies, in rad/s, in the order of the global enumeration.
    pub freqs_rad_s: Vec<f64>,
    pub bearings: Vec<BearingEntry>,
    /// Load cases, compensated first, then the fixed amplitudes in the order given.
    pub loads: Vec<Load>,
    /// Present when a load is compensated.
    pub compensation: Option<CompensationSettings>,
    /// "Strong" also needs the force amplitude's 95 % half-width at or below this, in percent
    /// (key `strong_max_amplitude_pct`, default the engine's `TestPlan`'s 1 %).
    pub strong_max_amplitude_pct: f64,
    /// The test procedure (key `procedure`: a name under `profiles/procedures/` or a path
    /// relative to this file; default [`crate::procedure::DEFAULT`], the engine's own).
    pub procedure: ProcedureProfile,
    /// The levitation's rejection of the test frequency in place of the rig profile's
    /// `control.rejection` (key `rejection`, "notch" or "force-free"; left out, the rig's).
    pub rejection: Option<Rejection>,
}

/// The TOML parser's error, shown on one line (its snippet lines joined by ` | `) so that a
/// refused profile is one line of a log; the parser's error is kept as it is.
#[derive(Debug)]
pub struct TomlError(pub Box<toml::de::Error>);

impl std::fmt::Display for TomlError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.to_string().trim_end().replace('\n', " | "))
    }
}

impl std::error::Error for TomlError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

fn invalid(path: &Path, key: &str, reason: impl Into<String>) -> CampaignError {
    CampaignError::Profile {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason: reason.into(),
    }
}

fn resolve(base: &Path, p: &str) -> PathBuf {
    let p = PathBuf::from(p);
    if p.is_relative() {
        base.parent().unwrap_or(Path::new(".")).join(p)
    } else {
        p
    }
}

fn positive(path: &Path, key: &str, v: f64) -> Result<f64, CampaignError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(
            path,
            key,
            format!("'{v}' must be a finite number greater than zero"),
        ))
    }
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl CampaignProfile {
    /// Loads and validates a campaign profile.
    pub fn load(path: &Path) -> Result<Self, CampaignError> {
        let text = std::fs::read_to_string(path).map_err(|source| CampaignError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates profile text; `path` names it in messages and anchors its paths.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, CampaignError> {
        let raw: RawCampaign = toml::from_str(text).map_err(|e| CampaignError::Parse {
            path: path.to_path_buf(),
            source: TomlError(Box::new(e)),
        })?;
        if !valid_name(&raw.name) {
            return Err(invalid(
                path,
                "name",
                format!(
                    "'{}' must be letters, digits, '-' or '_' (it names files)",
                    raw.name
                ),
            ));
        }
        if !(1..=1_000_000).contains(&raw.runs_per_cell) {
            return Err(invalid(
                path,
                "runs_per_cell",
                format!(
                    "'{}' is outside the allowed range [1, 1000000]",
                    raw.runs_per_cell
                ),
            ));
        }
        if !(raw.static_n.is_finite() && raw.static_n >= 0.0) {
            return Err(invalid(
                path,
                "static_n",
                format!("'{}' must be a finite number, not negative", raw.static_n),
            ));
        }
        if !(raw.excitation_phase_deg.is_finite() && raw.excitation_phase_deg.abs() <= 360.0) {
            return Err(invalid(
                path,
                "excitation_phase_deg",
                format!(
                    "'{}' is outside the allowed range [-360, 360]",
                    raw.excitation_phase_deg
                ),
            ));
        }
        let strong_max_amplitude_pct = match raw.strong_max_amplitude_pct {
            Some(x) => positive(path, "strong_max_amplitude_pct", x)?,
            None => alc_engine::run::TestPlan::default().strong_max_amplitude_pct,
        };
        if raw.freqs_rad_s.is_empty() {
            return Err(invalid(
                path,
                "freqs_rad_s",
                "at least one frequency is needed",
            ));
        }
        for (i, f) in raw.freqs_rad_s.iter().enumerate() {
            let key = format!("freqs_rad_s[{i}]");
            positive(path, &key, *f)?;
            if raw.freqs_rad_s[..i].contains(f) {
                return Err(invalid(path, &key, format!("'{f}' is given twice")));
            }
        }
        if raw.bearings.is_empty() {
            return Err(invalid(path, "bearings", "at least one bearing is needed"));
        }
        let mut bearings = Vec::new();
        for (i, b) in raw.bearings.iter().enumerate() {
            if !valid_name(&b.name) {
                return Err(invalid(
                    path,
                    &format!("bearings[{i}].name"),
                    format!("'{}' must be letters, digits, '-' or '_'", b.name),
                ));
            }
            if bearings.iter().any(|e: &BearingEntry| e.name == b.name) {
                return Err(invalid(
                    path,
                    &format!("bearings[{i}].name"),
                    format!("'{}' is given twice", b.name),
                ));
            }
            bearings.push(BearingEntry {
                name: b.name.clone(),
                profile: resolve(path, &b.profile),
            });
        }
        let mut loads = Vec::new();
        if raw.loads.compensated {
            loads.push(Load::Compensated);
        }
        for (i, a) in raw.loads.fixed_amplitudes_n.iter().enumerate() {
            let key = format!("loads.fixed_amplitudes_n[{i}]");
            positive(path, &key, *a)?;
            if raw.loads.fixed_amplitudes_n[..i].contains(a) {
                return Err(invalid(path, &key, format!("'{a}' is given twice")));
            }
            loads.push(Load::Fixed { amplitude_n: *a });
        }
        if loads.is_empty() {
            return Err(invalid(
                path,
                "loads",
                "no load case: set compensated = true or give fixed_amplitudes_n",
            ));
        }
        let procedure = {
            let p = raw
                .procedure
                .as_deref()
                .unwrap_or(crate::procedure::DEFAULT);
            let q = Path::new(p);
            let named = q.extension().is_none() && q.components().count() <= 1;
            let loaded = if named {
                ProcedureProfile::by_name(p)
            } else {
                ProcedureProfile::load(&resolve(path, p))
            };
            loaded.map_err(|source| CampaignError::Procedure {
                path: path.to_path_buf(),
                source: Box::new(source),
            })?
        };
        let compensation = match (raw.loads.compensated, raw.compensation) {
            (true, None) => {
                return Err(invalid(
                    path,
                    "compensation",
                    "a compensated load needs a [compensation] table",
                ));
            }
            (_, Some(c)) => {
                let target_m = positive(path, "compensation.target_m", c.target_m)?;
                if !(c.tolerance_pct.is_finite() && c.tolerance_pct > 0.0 && c.tolerance_pct < 50.0)
                {
                    return Err(invalid(
                        path,
                        "compensation.tolerance_pct",
                        format!("'{}' is outside the allowed range (0, 50)", c.tolerance_pct),
                    ));
                }
                Some(CompensationSettings {
                    target_m,
                    tolerance_frac: c.tolerance_pct / 100.0,
                    probe_n: positive(path, "compensation.probe_n", c.probe_n)?,
                })
            }
            (false, None) => None,
        };
        Ok(CampaignProfile {
            name: raw.name,
            source: path.to_path_buf(),
            text: text.to_string(),
            seed: raw.seed,
            rig: resolve(path, &raw.rig),
            errors: raw.errors.as_deref().map(|e| resolve(path, e)),
            runs_per_cell: raw.runs_per_cell,
            static_n: raw.static_n,
            excitation_phase_deg: raw.excitation_phase_deg,
            freqs_rad_s: raw.freqs_rad_s,
            bearings,
            loads,
            compensation,
            strong_max_amplitude_pct,
            procedure,
            rejection: raw
                .rejection
                .as_deref()
                .map(Rejection::from_name)
                .transpose()
                .map_err(|reason| invalid(path, "rejection", reason))?,
        })
    }

    /// The rig profile with this campaign's `rejection`, if it sets one.
    pub fn rig_config(&self) -> Result<RigConfig, ProfileError> {
        let mut rig = RigConfig::load(&self.rig)?;
        if let Some(r) = self.rejection {
            rig.control.rejection = r;
        }
        Ok(rig)
    }

    /// The model of the rig with `bearing` and the campaign's error profile, shared by the
    /// bearing's runs.
    pub fn model(&self, bearing: &BearingEntry) -> Result<Arc<RigModel>, SimError> {
        alc_sim::model_of(self.rig_config()?, &bearing.profile, self.errors.as_deref())
    }

    /// The engine's test plan of every run: the procedure, its stop figure from the error
    /// profile, its settle test, and the bound for strong.
    pub fn test_plan(&self) -> Result<alc_engine::run::TestPlan, CampaignError> {
        self.procedure
            .test_plan_with(self.errors.as_deref(), self.strong_max_amplitude_pct)
            .map_err(|source| CampaignError::Procedure {
                path: self.source.clone(),
                source: Box::new(source),
            })
    }

    /// Number of cells (bearing × load × frequency).
    pub fn cells(&self) -> usize {
        self.bearings.len() * self.loads.len() * self.freqs_rad_s.len()
    }

    /// Number of runs of the whole campaign.
    pub fn total_runs(&self) -> usize {
        self.cells() * self.runs_per_cell as usize
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// The campaign's `rejection` key replaces the rig's: the shipped thesis campaign builds
    /// force-free models (issue 16 item 5); left out, as in `thesis-notch`, the rig's notch; a
    /// bad name is refused naming the file and the key.
    #[test]
    fn the_rejection_key_replaces_the_rigs() {
        let ff_path = alc_sim::profile::resolve("campaigns", "thesis");
        let ff = CampaignProfile::load(&ff_path).unwrap();
        assert_eq!(ff.rejection, Some(Rejection::ForceFree));
        let m = ff.model(&ff.bearings[0]).unwrap();
        assert_eq!(m.rig.control.rejection, Rejection::ForceFree);
        assert!(m.notch_for(650.0).unwrap().rejection.is_some());
        assert_eq!(ff.test_plan().unwrap().settle.tolerance, 1e-6);
        let thesis = CampaignProfile::load(&alc_sim::profile::resolve("campaigns", "thesis-notch"));
        let thesis = thesis.unwrap();
        assert_eq!(thesis.rejection, None);
        let m = thesis.model(&thesis.bearings[0]).unwrap();
        assert_eq!(m.rig.control.rejection, Rejection::Notch);
        assert!(m.notch_for(650.0).unwrap().rejection.is_none());
        let text = std::fs::read_to_string(&ff_path).unwrap();
        let bad = text.replace("rejection = \"force-free\"", "rejection = \"magic\"");
        let err = CampaignProfile::from_toml_str(&bad, &ff_path).unwrap_err();
        let msg = crate::campaign::error_chain(&err);
        let want = format!(
            "{}: key 'rejection': 'magic' is neither \"notch\" nor \"force-free\"",
            ff_path.display()
        );
        assert!(msg.contains(&want), "{msg}");
    }
}
