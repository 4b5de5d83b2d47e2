//! Test procedures as profiles (issue 16): `profiles/procedures/<name>.toml` in, a validated
//! [`ProcedureProfile`] out, and from it the engine's typed [`Procedure`].
//!
//! The engine crate parses no files (it depends only on alc-plant, nalgebra, serde and
//! thiserror), so the TOML is read here, in the root crate, next to the campaign profile that
//! names a procedure (key `procedure`, default [`DEFAULT`]) and `alc run --procedure NAME`. As
//! for the other profiles (STYLE 15), a raw serde struct with `deny_unknown_fields` is checked by
//! small functions whose messages name the file, the key and the reason; an unknown name lists
//! the valid ones.
//!
//! Three procedures ship:
//! - `alc` (the default): today's engine exactly, [`Procedure::alc`]: the secant update of T̂, a
//!   stop at 3 noise floors of the fitted phasor, 7 iterations, 2 attempts, the thesis's classes
//!   plus the interval bound for strong. Every existing result and the golden campaign are this.
//! - `thesis`: the thesis's procedure (§4.5.1–4.5.2 and §5.1.3): T̂ identified once per attempt
//!   by least squares from the test forces (eq. 4.24–4.27) and then held fixed, `u ← u − T̂⁻¹x`
//!   (eq. 4.30); a stop when the acceleration "converges to the noise floor, or reaches 7
//!   iterations, whichever happens first" (§5.1.3), the noise floor read as the accelerometer's
//!   RMS noise of the error profile (`accelerometer.noise_rms_m_s2`, Table 2: 0.005 m/s² RMS,
//!   spec sheet) compared with `|x|`, the amplitude of the fitted phasor; two attempts
//!   (§5.1.3); and the strong/weak/failure classes of §5.2.2 ("Simulation Convergence": strong
//!   below 1 m/s², weak 1–5 m/s², failure above 5 m/s² or diverged), with no interval bound.
//!   With no error profile (ideal sensors) that noise is 0 and the run stops at rounding level,
//!   on a stalled step or after 7 iterations.
//! - `alc-strict`: `alc` with a stricter settle test (section `[settle]`: 1e-6 of the change
//!   and 1.5 noise floors instead of 1e-4 and 3), for a loop with a slow pole beside ω (the
//!   force-free rejection at soft 440 rad/s); the profile says what it was measured to do.
//!
//! Every profile may set the settle test (`[settle]`, `tolerance` and `noise_factor`, the
//! engine's `SettleConfig` defaults where left out), and may stage the excitation (`[staging]`,
//! `probe_fraction` and `uncontrolled_travel_m`, both required in the section; left out, every
//! stage runs at the full excitation): the uncontrolled and identification stages then run at a
//! reduced excitation that keeps a free housing within its travel (`alc_engine::sequence::
//! Staging`; `alc-strict` stages, for the force-free rejection).

use std::path::{Path, PathBuf};

use alc_engine::adaptive::{Identification, InfluenceUpdate, StopRule};
use alc_engine::run::{ClassRule, Procedure, TestPlan};
use alc_engine::sequence::{SettleConfig, Staging};
use alc_sim::profile::{ErrorModel, ProfileError, profiles_dir};
use serde::Deserialize;

use crate::campaign::TomlError;

/// The procedure used when none is named.
pub const DEFAULT: &str = "alc";

/// The folder of `profiles/` that holds the procedures.
pub const KIND: &str = "procedures";

/// A procedure profile that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ProcedureError {
    #[error("{}: cannot read", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a valid procedure profile", path.display())]
    Parse {
        path: PathBuf,
        #[source]
        source: TomlError,
    },
    #[error("{}: key '{key}': {reason}", path.display())]
    Invalid {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error("unknown procedure '{name}': the valid ones are {valid}")]
    Unknown { name: String, valid: String },
    #[error("the error profile that sets the thesis stop rule's accelerometer noise")]
    Errors(#[from] ProfileError),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProcedure {
    name: String,
    influence_update: String,
    identification: Option<String>,
    max_iterations: u32,
    max_attempts: u32,
    classes: String,
    stop: RawStop,
    settle: Option<RawSettle>,
    staging: Option<RawStaging>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStaging {
    probe_fraction: f64,
    uncontrolled_travel_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSettle {
    tolerance: Option<f64>,
    identification_tolerance: Option<f64>,
    noise_factor: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStop {
    rule: String,
    factor: Option<f64>,
}

/// The stop rule as a profile names it, before an error profile gives its figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopSpec {
    /// `rule = "phasor_noise_floor"`: `|x| ≤ factor ×` the fitted phasor's noise floor.
    PhasorNoiseFloor { factor: f64 },
    /// `rule = "accelerometer_noise_rms"`: `|x| ≤` the error profile's
    /// `accelerometer.noise_rms_m_s2` (0 with ideal sensors).
    AccelerometerNoiseRms,
}

/// A validated procedure profile.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcedureProfile {
    pub name: String,
    /// Where the profile came from.
    pub source: PathBuf,
    pub influence_update: InfluenceUpdate,
    /// How T̂ is identified (key `identification`, "real" where left out).
    pub identification: Identification,
    pub stop: StopSpec,
    pub max_iterations: u32,
    pub max_attempts: u32,
    pub classes: ClassRule,
    /// The settle test of every stage's windows (section `[settle]`, the engine's defaults
    /// where left out).
    pub settle: SettleSpec,
    /// The staged excitation (section `[staging]`; `None` where left out).
    pub staging: Option<Staging>,
}

/// When a stage's window counts as settled: it differs from the one before by at most
/// `tolerance` × the scale of the change plus `noise_factor` noise floors (see
/// `alc_engine::sequence::SettleConfig`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SettleSpec {
    /// Relative to the scale of the change, dimensionless.
    pub tolerance: f64,
    /// Noise floors of the windows' difference, dimensionless.
    pub noise_factor: f64,
    /// The uncontrolled and identification stages' tolerance, if other than `tolerance`.
    pub identification_tolerance: Option<f64>,
}

impl Default for SettleSpec {
    fn default() -> Self {
        let d = SettleConfig::default();
        SettleSpec {
            tolerance: d.tolerance,
            noise_factor: d.noise_factor,
            identification_tolerance: d.identification_tolerance,
        }
    }
}

/// The names of the procedures under `profiles/procedures/`, sorted.
pub fn names() -> Vec<String> {
    profile_names(KIND)
}

/// The names of the profiles under `profiles/<kind>/` (their `.toml` files' stems), sorted;
/// none when the folder cannot be read.
pub fn profile_names(kind: &str) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(profiles_dir().join(kind))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

fn invalid(path: &Path, key: &str, reason: impl Into<String>) -> ProcedureError {
    ProcedureError::Invalid {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason: reason.into(),
    }
}

/// `value` as one of `choices` (its string and its meaning), or the error listing them.
fn one_of<T: Copy>(
    path: &Path,
    key: &str,
    value: &str,
    choices: &[(&str, T)],
) -> Result<T, ProcedureError> {
    match choices.iter().find(|(name, _)| *name == value) {
        Some((_, v)) => Ok(*v),
        None => {
            let valid: Vec<String> = choices.iter().map(|(n, _)| format!("'{n}'")).collect();
            Err(invalid(
                path,
                key,
                format!("'{value}' is not one of {}", valid.join(", ")),
            ))
        }
    }
}

fn in_range(path: &Path, key: &str, v: u32, max: u32) -> Result<u32, ProcedureError> {
    if (1..=max).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(
            path,
            key,
            format!("'{v}' is outside the allowed range [1, {max}]"),
        ))
    }
}

impl ProcedureProfile {
    /// Loads the procedure `name_or_path`: a name under `profiles/procedures/` (an unknown one
    /// lists the valid names), or a path (with an extension or a folder).
    pub fn by_name(name_or_path: &str) -> Result<Self, ProcedureError> {
        let q = Path::new(name_or_path);
        let is_name = q.extension().is_none() && q.components().count() <= 1;
        let path = alc_sim::profile::resolve(KIND, name_or_path);
        if is_name && !path.is_file() {
            let valid = names()
                .iter()
                .map(|n| format!("'{n}'"))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(ProcedureError::Unknown {
                name: name_or_path.to_string(),
                valid,
            });
        }
        Self::load(&path)
    }

    /// Loads and validates a procedure profile.
    pub fn load(path: &Path) -> Result<Self, ProcedureError> {
        let text = std::fs::read_to_string(path).map_err(|source| ProcedureError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates profile text; `path` names it in messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ProcedureError> {
        let raw: RawProcedure = toml::from_str(text).map_err(|e| ProcedureError::Parse {
            path: path.to_path_buf(),
            source: TomlError(Box::new(e)),
        })?;
        let named = !raw.name.is_empty()
            && raw
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !named {
            return Err(invalid(
                path,
                "name",
                format!("'{}' must be letters, digits, '-' or '_'", raw.name),
            ));
        }
        let influence_update = one_of(
            path,
            "influence_update",
            &raw.influence_update,
            &[
                ("fixed", InfluenceUpdate::Fixed),
                ("secant", InfluenceUpdate::Secant),
            ],
        )?;
        let identification = match &raw.identification {
            None => Identification::Real,
            Some(name) => one_of(
                path,
                "identification",
                name,
                &[
                    ("real", Identification::Real),
                    ("complex", Identification::Complex),
                ],
            )?,
        };
        let classes = one_of(
            path,
            "classes",
            &raw.classes,
            &[
                ("thesis", ClassRule::Thesis),
                ("thesis_and_interval", ClassRule::ThesisAndInterval),
            ],
        )?;
        let rule = one_of(
            path,
            "stop.rule",
            &raw.stop.rule,
            &[
                ("phasor_noise_floor", true),
                ("accelerometer_noise_rms", false),
            ],
        )?;
        let stop = match (rule, raw.stop.factor) {
            (true, Some(factor)) if factor.is_finite() && factor >= 0.0 => {
                StopSpec::PhasorNoiseFloor { factor }
            }
            (true, Some(factor)) => {
                return Err(invalid(
                    path,
                    "stop.factor",
                    format!("'{factor}' must be a finite number, not negative"),
                ));
            }
            (true, None) => {
                return Err(invalid(
                    path,
                    "stop.factor",
                    "rule 'phasor_noise_floor' needs a factor",
                ));
            }
            (false, None) => StopSpec::AccelerometerNoiseRms,
            (false, Some(_)) => {
                return Err(invalid(
                    path,
                    "stop.factor",
                    "rule 'accelerometer_noise_rms' takes no factor (its figure is the error \
                     profile's)",
                ));
            }
        };
        Ok(ProcedureProfile {
            name: raw.name,
            source: path.to_path_buf(),
            influence_update,
            identification,
            stop,
            max_iterations: in_range(path, "max_iterations", raw.max_iterations, 100)?,
            max_attempts: in_range(path, "max_attempts", raw.max_attempts, 10)?,
            classes,
            settle: settle_spec(path, raw.settle)?,
            staging: staging_spec(path, raw.staging)?,
        })
    }

    /// The engine's procedure, the stop rule's figure taken from the error model (`None`: ideal
    /// sensors, no noise).
    pub fn procedure(&self, errors: Option<&ErrorModel>) -> Procedure {
        let stop = match self.stop {
            StopSpec::PhasorNoiseFloor { factor } => StopRule::NoiseFloor { factor },
            StopSpec::AccelerometerNoiseRms => StopRule::Absolute {
                accel_m_s2: errors.map_or(0.0, |e| e.accel_noise_rms_m_s2),
            },
        };
        Procedure {
            name: self.name.clone(),
            influence_update: self.influence_update,
            identification: self.identification,
            stop,
            max_iterations: self.max_iterations,
            max_attempts: self.max_attempts,
            classes: self.classes,
            staging: self.staging,
        }
    }

    /// The engine's settle test with this profile's figures.
    pub fn settle_config(&self) -> SettleConfig {
        SettleConfig {
            tolerance: self.settle.tolerance,
            noise_factor: self.settle.noise_factor,
            identification_tolerance: self.settle.identification_tolerance,
            ..SettleConfig::default()
        }
    }

    /// The engine's test plan: this procedure (its stop figure from `errors`), its settle test
    /// and the bound for strong; the engine's defaults otherwise.
    pub fn test_plan(
        &self,
        errors: Option<&ErrorModel>,
        strong_max_amplitude_pct: f64,
    ) -> TestPlan {
        TestPlan {
            strong_max_amplitude_pct,
            procedure: self.procedure(errors),
            settle: self.settle_config(),
            ..TestPlan::default()
        }
    }

    /// As [`test_plan`](Self::test_plan), loading the error profile at `errors` only when the
    /// stop rule needs its figure.
    pub fn test_plan_with(
        &self,
        errors: Option<&Path>,
        strong_max_amplitude_pct: f64,
    ) -> Result<TestPlan, ProcedureError> {
        Ok(self.test_plan(self.stop_errors(errors)?.as_ref(), strong_max_amplitude_pct))
    }

    /// As [`procedure`](Self::procedure), loading the error profile at `errors` only when the
    /// stop rule needs its figure.
    pub fn procedure_with(&self, errors: Option<&Path>) -> Result<Procedure, ProcedureError> {
        Ok(self.procedure(self.stop_errors(errors)?.as_ref()))
    }

    /// The error profile at `errors`, loaded only if the stop rule takes its figure from it.
    fn stop_errors(&self, errors: Option<&Path>) -> Result<Option<ErrorModel>, ProcedureError> {
        Ok(match (self.stop, errors) {
            (StopSpec::AccelerometerNoiseRms, Some(path)) => Some(ErrorModel::load(path)?),
            _ => None,
        })
    }
}

/// The `[staging]` section: the probe fraction in (0, 1], the travel finite and positive.
fn staging_spec(path: &Path, raw: Option<RawStaging>) -> Result<Option<Staging>, ProcedureError> {
    let Some(raw) = raw else {
        return Ok(None);
    };
    let p = raw.probe_fraction;
    if !(p.is_finite() && p > 0.0 && p <= 1.0) {
        return Err(invalid(
            path,
            "staging.probe_fraction",
            format!("'{p}' must be a fraction in (0, 1]"),
        ));
    }
    let t = raw.uncontrolled_travel_m;
    if !(t.is_finite() && t > 0.0) {
        return Err(invalid(
            path,
            "staging.uncontrolled_travel_m",
            format!("'{t}' must be a finite positive number"),
        ));
    }
    Ok(Some(Staging {
        probe_fraction: p,
        uncontrolled_travel_m: t,
    }))
}

/// The `[settle]` section: each figure finite and positive (a zero tolerance with a zero noise
/// factor could never settle on a noisy rig; the stage would fail after its window cap).
fn settle_spec(path: &Path, raw: Option<RawSettle>) -> Result<SettleSpec, ProcedureError> {
    let d = SettleSpec::default();
    let Some(raw) = raw else {
        return Ok(d);
    };
    let positive = |key: &str, v: Option<f64>, default: f64| match v {
        None => Ok(default),
        Some(v) if v.is_finite() && v > 0.0 => Ok(v),
        Some(v) => Err(invalid(
            path,
            key,
            format!("'{v}' must be a finite positive number"),
        )),
    };
    Ok(SettleSpec {
        tolerance: positive("settle.tolerance", raw.tolerance, d.tolerance)?,
        noise_factor: positive("settle.noise_factor", raw.noise_factor, d.noise_factor)?,
        identification_tolerance: raw
            .identification_tolerance
            .map(|v| positive("settle.identification_tolerance", Some(v), v))
            .transpose()?,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    /// The shipped `alc` profile is the engine's default procedure, exactly.
    #[test]
    fn the_alc_profile_is_the_engines_default() {
        let p = ProcedureProfile::by_name("alc").unwrap();
        assert_eq!(p.procedure(None), Procedure::alc());
        assert_eq!(p.procedure(None), Procedure::default());
        assert_eq!(p.settle_config(), SettleConfig::default());
        assert_eq!(p.test_plan(None, 1.0), TestPlan::default());
    }

    /// `alc-strict` is `alc` with the stricter settle test and the staged excitation, and both
    /// reach the plan.
    #[test]
    fn the_strict_profile_differs_from_alc_only_in_its_settle_test_staging_and_identification() {
        let alc = ProcedureProfile::by_name("alc").unwrap();
        let strict = ProcedureProfile::by_name("alc-strict").unwrap();
        let mut p = strict.procedure(None);
        p.name = "alc".into();
        let staging = Staging {
            probe_fraction: 0.05,
            uncontrolled_travel_m: 5e-5,
        };
        assert_eq!(p.staging, Some(staging));
        assert_eq!(alc.procedure(None).staging, None);
        p.staging = None;
        assert_eq!(p.identification, Identification::Complex);
        assert_eq!(alc.procedure(None).identification, Identification::Real);
        p.identification = Identification::Real;
        assert_eq!(p, alc.procedure(None));
        assert_eq!(strict.test_plan(None, 1.0).procedure.staging, Some(staging));
        assert_eq!(
            strict.settle,
            SettleSpec {
                tolerance: 1e-6,
                noise_factor: 1.5,
                identification_tolerance: Some(1e-3),
            }
        );
        let plan = strict.test_plan(None, 1.0);
        assert_eq!(
            (plan.settle.tolerance, plan.settle.noise_factor),
            (1e-6, 1.5)
        );
        assert_eq!(plan.settle.identification_tolerance, Some(1e-3));
        assert_eq!(
            alc.test_plan(None, 1.0).settle.identification_tolerance,
            None
        );
        assert_eq!(plan.settle.max_windows, SettleConfig::default().max_windows);
    }

    /// The shipped `thesis` profile: fixed T̂, the accelerometer's RMS noise of the error
    /// profile (Table 2: 0.005 m/s²), 7 iterations, 2 attempts, the thesis's classes.
    #[test]
    fn the_thesis_profile_takes_its_stop_from_the_error_profile() {
        let p = ProcedureProfile::by_name("thesis").unwrap();
        let errors = alc_sim::profile::resolve("errors", "thesis-table2");
        let proc = p.procedure_with(Some(&errors)).unwrap();
        assert_eq!(proc.influence_update, InfluenceUpdate::Fixed);
        // Eq. 4.24-4.27's two test forces: the key left out.
        assert_eq!(proc.identification, Identification::Real);
        assert_eq!(proc.stop, StopRule::Absolute { accel_m_s2: 0.005 });
        assert_eq!((proc.max_iterations, proc.max_attempts), (7, 2));
        assert_eq!(proc.classes, ClassRule::Thesis);
        let ideal = p.procedure_with(None).unwrap();
        assert_eq!(ideal.stop, StopRule::Absolute { accel_m_s2: 0.0 });
    }

    const GOOD: &str = r#"
name = "p"
influence_update = "fixed"
max_iterations = 7
max_attempts = 2
classes = "thesis"
[stop]
rule = "accelerometer_noise_rms"
"#;

    /// The message of a refused profile text (`replace` applied to [`GOOD`]).
    fn refused(from: &str, to: &str) -> String {
        let text = GOOD.replace(from, to);
        assert_ne!(text, GOOD, "the replacement must change the text");
        let err = ProcedureProfile::from_toml_str(&text, Path::new("x/p.toml")).unwrap_err();
        crate::campaign::error_chain(&err)
    }

    #[test]
    fn a_bad_profile_names_file_key_and_reason() {
        assert!(ProcedureProfile::from_toml_str(GOOD, Path::new("x/p.toml")).is_ok());
        let cases = [
            (
                "\"fixed\"",
                "\"broyden\"",
                "key 'influence_update': 'broyden' is not one of 'fixed', 'secant'",
            ),
            (
                "max_iterations = 7",
                "identification = \"both\"\nmax_iterations = 7",
                "key 'identification': 'both' is not one of 'real', 'complex'",
            ),
            (
                "[stop]",
                "[settle]\nidentification_tolerance = -1.0\n[stop]",
                "key 'settle.identification_tolerance': '-1' must be a finite positive number",
            ),
            (
                "classes = \"thesis\"",
                "classes = \"strict\"",
                "key 'classes': 'strict' is not one of 'thesis', 'thesis_and_interval'",
            ),
            (
                "max_iterations = 7",
                "max_iterations = 0",
                "key 'max_iterations': '0' is outside the allowed range [1, 100]",
            ),
            (
                "max_attempts = 2",
                "max_attempts = 11",
                "key 'max_attempts': '11' is outside the allowed range [1, 10]",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\nfactor = 3.0",
                "key 'stop.factor': rule 'accelerometer_noise_rms' takes no factor",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"phasor_noise_floor\"",
                "key 'stop.factor': rule 'phasor_noise_floor' needs a factor",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"phasor_noise_floor\"\nfactor = -1.0",
                "key 'stop.factor': '-1' must be a finite number, not negative",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"half\"",
                "key 'stop.rule': 'half' is not one of 'phasor_noise_floor', \
                 'accelerometer_noise_rms'",
            ),
            (
                "name = \"p\"",
                "name = \"a b\"",
                "key 'name': 'a b' must be letters",
            ),
            (
                "classes = \"thesis\"",
                "classes = \"thesis\"\nalpha = 0.5",
                "unknown field `alpha`",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[settle]\ntolerance = 0.0",
                "key 'settle.tolerance': '0' must be a finite positive number",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[staging]\nprobe_fraction = 1.5\n\
                 uncontrolled_travel_m = 5e-5",
                "key 'staging.probe_fraction': '1.5' must be a fraction in (0, 1]",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[staging]\nprobe_fraction = 0.05\n\
                 uncontrolled_travel_m = 0.0",
                "key 'staging.uncontrolled_travel_m': '0' must be a finite positive number",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[staging]\nprobe_fraction = 0.05",
                "missing field `uncontrolled_travel_m`",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[settle]\nnoise_factor = nan",
                "key 'settle.noise_factor': 'NaN' must be a finite positive number",
            ),
            (
                "rule = \"accelerometer_noise_rms\"",
                "rule = \"accelerometer_noise_rms\"\n[settle]\nwindows = 3",
                "unknown field `windows`",
            ),
        ];
        for (from, to, want) in cases {
            let got = refused(from, to);
            assert!(got.starts_with("x/p.toml: "), "{got}");
            assert!(got.contains(want), "{to}: {got}");
        }
    }

    #[test]
    fn an_unknown_procedure_lists_the_valid_ones() {
        let err = ProcedureProfile::by_name("nope").unwrap_err();
        assert_eq!(
            err.to_string(),
            "unknown procedure 'nope': the valid ones are 'alc', 'alc-strict', 'thesis', \
             'thesis-staged'"
        );
    }

    /// `thesis-staged` is the thesis's procedure with alc-strict's staged excitation, nothing else.
    #[test]
    fn the_staged_thesis_profile_is_the_thesis_procedure_with_the_staging() {
        let errors = alc_sim::profile::resolve("errors", "thesis-table2");
        let thesis = ProcedureProfile::by_name("thesis").unwrap();
        let staged = ProcedureProfile::by_name("thesis-staged").unwrap();
        let strict = ProcedureProfile::by_name("alc-strict").unwrap();
        let mut p = staged.procedure_with(Some(&errors)).unwrap();
        assert_eq!(p.staging, strict.procedure(None).staging);
        assert!(p.staging.is_some());
        p.staging = None;
        p.name = "thesis".into();
        assert_eq!(p, thesis.procedure_with(Some(&errors)).unwrap());
        assert_eq!(staged.settle, thesis.settle);
    }

    /// A campaign's `procedure` key: default `alc`, a name, and an unknown name refused with
    /// the campaign file, the key and the valid names.
    #[test]
    fn the_campaign_key_selects_the_procedure() {
        let path = alc_sim::profile::resolve("campaigns", "thesis-notch");
        let text = std::fs::read_to_string(&path).unwrap();
        let load = |t: &str| crate::campaign::CampaignProfile::from_toml_str(t, &path);
        let default = load(&text).unwrap();
        assert_eq!(default.procedure.name, "alc");
        assert_eq!(default.test_plan().unwrap().procedure, Procedure::alc());
        let with =
            |name: &str| text.replacen("seed =", &format!("procedure = \"{name}\"\nseed ="), 1);
        let thesis = load(&with("thesis")).unwrap();
        assert_eq!(thesis.runs_per_cell, default.runs_per_cell);
        let plan = thesis.test_plan().unwrap();
        assert_eq!(
            plan.procedure.stop,
            StopRule::Absolute { accel_m_s2: 0.005 }
        );
        assert_eq!(plan.procedure.influence_update, InfluenceUpdate::Fixed);
        assert_eq!(plan.settle, SettleConfig::default());
        let strict = load(&with("alc-strict")).unwrap().test_plan().unwrap();
        assert_eq!(
            (strict.settle.tolerance, strict.settle.noise_factor),
            (1e-6, 1.5)
        );
        let err = crate::campaign::error_chain(&load(&with("nope")).unwrap_err());
        assert_eq!(
            err,
            format!(
                "{}: key 'procedure': unknown procedure 'nope': the valid ones are 'alc', \
                 'alc-strict', 'thesis', 'thesis-staged'",
                path.display()
            )
        );
        // The shipped thesis-procedure campaign is the thesis campaign under the thesis's
        // procedure (staged, on the same force-free levitation), with the same runs.
        let shipped = crate::campaign::CampaignProfile::load(&alc_sim::profile::resolve(
            "campaigns",
            "thesis-procedure",
        ))
        .unwrap();
        let thesis = crate::campaign::CampaignProfile::load(&alc_sim::profile::resolve(
            "campaigns",
            "thesis",
        ))
        .unwrap();
        assert_eq!(shipped.procedure.name, "thesis-staged");
        assert_eq!(thesis.procedure.name, "alc-strict");
        assert_eq!(shipped.rejection, thesis.rejection);
        assert_eq!(shipped.total_runs(), thesis.total_runs());
        assert_eq!(shipped.total_runs(), default.total_runs());
        assert_eq!(shipped.freqs_rad_s, default.freqs_rad_s);
        assert_eq!(shipped.loads, default.loads);
        assert_eq!(shipped.seed, default.seed);
    }
}
