//! Budget profiles (`profiles/budgets/`): TOML in, a validated [`BudgetProfile`] out.
//!
//! A budget profile is a campaign profile (the keys of `profiles/campaigns/*.toml`, checked by
//! [`CampaignProfile`] itself, so the two cannot drift) plus a list of `[[source]]` tables. Its
//! `errors` key is required: it is the *ideal base*, an error profile with every source off,
//! that each source's overlay is laid over. A source is data, not code:
//!
//! - `name` (letters, digits, `-`, `_`; `none` and `all` are the generated rows) and
//!   `reference` (where its range comes from: a spec sheet, a thesis table);
//! - `[source.errors]`: a partial error profile in the exact schema of `profiles/errors/*.toml`;
//! - `[source.rig]`: optionally, a partial rig profile (`magnets.amplifier_bandwidth_rad_s`),
//!   applied at that fixed value;
//! - `in_all` (default `true`): whether the source is part of the `all` row.
//!
//! An overlay is deep-merged into its base's TOML table (a table merges key by key, anything
//! else replaces), and the merged text goes through the base's own parser
//! ([`ErrorModel::from_toml_str`], [`RigConfig::from_toml_str`]), so every check of those
//! profiles applies to an overlay, unknown keys and wrong types included; the message names the
//! budget file, the source and the overlay, then the parser's key and reason.
//!
//! Two rows are generated: `none` (the ideal base and the rig as profiled) first, and `all`
//! (every source with `in_all`, overlays merged in profile order) last. Two sources of the `all`
//! row that set the same key to different values are refused (a named variant of another
//! source must say `in_all = false`).

use std::path::{Path, PathBuf};

use alc_sim::profile::{ErrorModel, ProfileError, RigConfig};

use crate::campaign::{CampaignError, CampaignProfile, TomlError};

/// Why a budget profile cannot be used, or a budget cannot run.
#[derive(Debug, thiserror::Error)]
pub enum BudgetError {
    #[error("{}: cannot read or write", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a valid budget profile", path.display())]
    Parse {
        path: PathBuf,
        #[source]
        source: TomlError,
    },
    #[error("{}: key '{key}': {reason}", path.display())]
    Profile {
        path: PathBuf,
        key: String,
        reason: String,
    },
    /// The campaign keys of the budget (its `CampaignError` names the file and key).
    #[error("the campaign keys of the budget")]
    Campaign(#[source] Box<CampaignError>),
    #[error(
        "{}: source '{name}' ({at}): [source.{overlay}] laid over '{}'",
        path.display(),
        base.display()
    )]
    Overlay {
        path: PathBuf,
        name: String,
        /// `source[i]`, or `generated` for the `none` and `all` rows.
        at: String,
        overlay: &'static str,
        base: PathBuf,
        #[source]
        source: Box<ProfileError>,
    },
    #[error("{}: cannot read the rig or bearing profile", path.display())]
    Rig {
        path: PathBuf,
        #[source]
        source: ProfileError,
    },
    #[error("source '{name}', bearing '{bearing}': cannot build the rig model")]
    Model {
        name: String,
        bearing: String,
        #[source]
        source: alc_sim::SimError,
    },
    /// The compensated load's table, made as a campaign makes it.
    #[error("the budget's compensated load")]
    Compensation(#[source] Box<CampaignError>),
    #[error("{}: cannot write the CSV", path.display())]
    Csv {
        path: PathBuf,
        #[source]
        source: csv::Error,
    },
    #[error("{}: {reason}", path.display())]
    Mismatch { path: PathBuf, reason: String },
    #[error("the budget's workers")]
    Threads(#[source] Box<CampaignError>),
    /// The `--out` directory (the campaign's policy names the directory and the reason).
    #[error("the --out directory")]
    OutDir(#[source] Box<CampaignError>),
}

impl BudgetError {
    /// Whether the user can fix it in the profile or the command line (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        match self {
            BudgetError::Campaign(c) | BudgetError::Compensation(c) => matches!(
                **c,
                CampaignError::Parse { .. }
                    | CampaignError::Profile { .. }
                    | CampaignError::Procedure { .. }
                    | CampaignError::Mismatch { .. }
            ),
            BudgetError::Io { .. }
            | BudgetError::Parse { .. }
            | BudgetError::Profile { .. }
            | BudgetError::Overlay { .. }
            | BudgetError::Rig { .. }
            | BudgetError::Mismatch { .. }
            | BudgetError::OutDir(_) => true,
            _ => false,
        }
    }
}

/// One row of a budget: a source's merged error model and rig.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetSource {
    pub name: String,
    /// Where the source's range comes from.
    pub reference: String,
    /// The ideal base with the source's `[source.errors]` laid over it.
    pub errors: ErrorModel,
    /// The rig profile with the source's `[source.rig]` laid over it.
    pub rig: RigConfig,
}

/// A validated budget profile.
#[derive(Debug, Clone, PartialEq)]
pub struct BudgetProfile {
    /// The campaign part: name, seed, rig, ideal base (`errors`), runs (seeds) per cell, loads,
    /// frequencies, bearings, procedure.
    pub campaign: CampaignProfile,
    /// The ideal base error profile (the campaign part's `errors`).
    pub errors_base: PathBuf,
    /// The rows: `none`, the profile's sources in order, `all`.
    pub sources: Vec<BudgetSource>,
}

/// The generated rows' names.
pub const NONE: &str = "none";
pub const ALL: &str = "all";

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSource {
    name: String,
    reference: String,
    in_all: Option<bool>,
    errors: Option<toml::Table>,
    rig: Option<toml::Table>,
}

fn invalid(path: &Path, key: &str, reason: impl Into<String>) -> BudgetError {
    BudgetError::Profile {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason: reason.into(),
    }
}

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> BudgetError + '_ {
    move |source| BudgetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn parse_table(text: &str, path: &Path) -> Result<toml::Table, BudgetError> {
    toml::from_str(text).map_err(|e| BudgetError::Parse {
        path: path.to_path_buf(),
        source: TomlError(Box::new(e)),
    })
}

/// Lays `over` into `base`: a table into a table key by key, anything else replaces.
pub fn deep_merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => deep_merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// The leaves of a table as dotted keys (`accelerometer.gain`) and their values.
fn leaves(t: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => leaves(sub, &key, out),
            other => out.push((key, other.clone())),
        }
    }
}

/// The two overlays of a row, as given.
#[derive(Debug, Clone, Default)]
struct Overlays {
    errors: toml::Table,
    rig: toml::Table,
}

/// What a budget needs of its bases to build each row.
struct Bases<'a> {
    path: &'a Path,
    errors_path: &'a Path,
    errors: toml::Table,
    rig_path: &'a Path,
    rig: toml::Table,
}

impl Bases<'_> {
    fn row(
        &self,
        at: &str,
        name: &str,
        reference: &str,
        o: &Overlays,
    ) -> Result<BudgetSource, BudgetError> {
        let wrap = |overlay, base: &Path| {
            let path = self.path.to_path_buf();
            let base = base.to_path_buf();
            move |source| BudgetError::Overlay {
                path,
                name: name.to_string(),
                at: at.to_string(),
                overlay,
                base,
                source: Box::new(source),
            }
        };
        let mut errors = self.errors.clone();
        deep_merge(&mut errors, &o.errors);
        let errors = ErrorModel::from_toml_str(&errors.to_string(), self.errors_path)
            .map_err(wrap("errors", self.errors_path))?;
        let mut rig = self.rig.clone();
        deep_merge(&mut rig, &o.rig);
        let rig = RigConfig::from_toml_str(&rig.to_string(), self.rig_path)
            .map_err(wrap("rig", self.rig_path))?;
        Ok(BudgetSource {
            name: name.to_string(),
            reference: reference.to_string(),
            errors,
            rig,
        })
    }
}

fn read(path: &Path) -> Result<String, BudgetError> {
    std::fs::read_to_string(path).map_err(io_err(path))
}

impl BudgetProfile {
    /// Loads and validates a budget profile.
    pub fn load(path: &Path) -> Result<Self, BudgetError> {
        Self::from_toml_str(&read(path)?, path)
    }

    /// Parses and validates budget text; `path` names it in messages and anchors its paths.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, BudgetError> {
        let mut table = parse_table(text, path)?;
        let raw_sources = table.remove("source");
        let campaign = CampaignProfile::from_toml_str(&table.to_string(), path)
            .map_err(|e| BudgetError::Campaign(Box::new(e)))?;
        // The verbatim text, so that `--out` recognizes the same budget.
        let campaign = CampaignProfile {
            text: text.to_string(),
            ..campaign
        };
        let errors_base = campaign.errors.clone().ok_or_else(|| {
            invalid(
                path,
                "errors",
                "a budget needs its ideal base: an error profile with every source off",
            )
        })?;
        let raw: Vec<RawSource> = match raw_sources {
            None => Vec::new(),
            Some(toml::Value::Array(list)) => list
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    v.try_into().map_err(|e: toml::de::Error| {
                        invalid(path, &format!("source[{i}]"), e.message().to_string())
                    })
                })
                .collect::<Result<_, _>>()?,
            Some(_) => {
                return Err(invalid(
                    path,
                    "source",
                    "must be a list of [[source]] tables",
                ));
            }
        };
        let mut rig = parse_table(&read(&campaign.rig)?, &campaign.rig)?;
        // The campaign's `rejection` replaces the rig's, under every source's overlay.
        if let Some(r) = campaign.rejection {
            let mut set = toml::Table::new();
            set.insert("rejection".into(), toml::Value::String(r.name().into()));
            let mut control = toml::Table::new();
            control.insert("control".into(), toml::Value::Table(set));
            deep_merge(&mut rig, &control);
        }
        let bases = Bases {
            path,
            errors_path: &errors_base,
            errors: parse_table(&read(&errors_base)?, &errors_base)?,
            rig_path: &campaign.rig,
            rig,
        };
        let mut sources = vec![bases.row(
            "generated",
            NONE,
            "the ideal rig: every source off",
            &Overlays::default(),
        )?];
        let mut all = Overlays::default();
        let mut set_by: Vec<(String, toml::Value, String)> = Vec::new();
        for (i, s) in raw.into_iter().enumerate() {
            let key = |k: &str| format!("source[{i}].{k}");
            let valid = !s.name.is_empty()
                && s.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            if !valid {
                return Err(invalid(
                    path,
                    &key("name"),
                    format!("'{}' must be letters, digits, '-' or '_'", s.name),
                ));
            }
            if s.name == NONE || s.name == ALL || sources.iter().any(|r| r.name == s.name) {
                return Err(invalid(
                    path,
                    &key("name"),
                    format!(
                        "'{}' is given twice (or is a generated row: none, all)",
                        s.name
                    ),
                ));
            }
            if s.reference.trim().is_empty() {
                return Err(invalid(
                    path,
                    &key("reference"),
                    "say where the source's range comes from",
                ));
            }
            let o = Overlays {
                errors: s.errors.unwrap_or_default(),
                rig: s.rig.unwrap_or_default(),
            };
            sources.push(bases.row(&format!("source[{i}]"), &s.name, &s.reference, &o)?);
            if s.in_all.unwrap_or(true) {
                for (kind, t) in [("errors", &o.errors), ("rig", &o.rig)] {
                    let mut l = Vec::new();
                    leaves(t, kind, &mut l);
                    for (k, v) in l {
                        if let Some((_, _, other)) =
                            set_by.iter().find(|(kk, vv, _)| *kk == k && *vv != v)
                        {
                            return Err(invalid(
                                path,
                                &key("in_all"),
                                format!(
                                    "'{k}' is also set, to another value, by source '{other}'; \
                                     set in_all = false on one of them"
                                ),
                            ));
                        }
                        set_by.push((k, v, s.name.clone()));
                    }
                }
                deep_merge(&mut all.errors, &o.errors);
                deep_merge(&mut all.rig, &o.rig);
            }
        }
        sources.push(bases.row("generated", ALL, "every source with in_all, together", &all)?);
        Ok(BudgetProfile {
            campaign,
            errors_base,
            sources,
        })
    }
}
