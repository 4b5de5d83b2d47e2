//! The rooms of the `alc` command line: one module per command family, each with its clap
//! arguments and the function that carries the command out. `main.rs` only parses and
//! dispatches; this module holds what several commands share: the thesis's test frequencies,
//! the rig selection and building a rig model from profile names.

// The macros come before the command modules: they are in scope there by textual order.

/// `println!` for the command's output: writes to a locked stdout and returns the `io::Error`
/// (with `?`), so that a closed pipe (`alc check | head -1`) ends the command quietly instead of
/// panicking; `main` turns a broken pipe into exit code 0.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// `print!` for the command's output (see `outln!`).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)?
    }};
}

/// Returns early with a bad-input error (exit code 2): `bad_input!("--seconds '{s}' ...")`.
macro_rules! bad_input {
    ($($arg:tt)*) => {
        return Err($crate::cli::Fault::BadInput(anyhow::anyhow!($($arg)*)).into())
    };
}

pub mod bench;
pub mod budget;
pub mod campaign;
pub mod check;
pub mod compensate;
pub mod console;
pub mod design;
pub mod plants;
pub mod recording;
pub mod report;
pub mod run;
pub mod simulate;

use std::sync::Arc;

use alc_engine::record::ResultClass;
use anyhow::Result;
use clap::Args;

use alc_sim::RigModel;
use alc_sim::profile::resolve;

/// How a command ended, as its exit code (listed in `alc --help`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// Success; for a run, a strong result.
    Ok = 0,
    /// Any other error.
    Error = 1,
    /// Bad input: usage, a profile, a test point.
    BadInput = 2,
    /// A run with a weak result.
    Weak = 3,
    /// A run with a failure result.
    Failure = 4,
    /// A plant lost, unreachable or refusing a command.
    Plant = 5,
}

impl From<Exit> for std::process::ExitCode {
    fn from(e: Exit) -> Self {
        std::process::ExitCode::from(e as u8)
    }
}

impl Exit {
    /// The exit code of a run's result.
    pub fn of_result(r: ResultClass) -> Exit {
        match r {
            ResultClass::Strong => Exit::Ok,
            ResultClass::Weak => Exit::Weak,
            ResultClass::Failure => Exit::Failure,
        }
    }
}

/// An error marked with its kind, for its exit code; it prints as the error it wraps.
#[derive(Debug, thiserror::Error)]
pub enum Fault {
    /// Input the user can fix (exit code 2).
    #[error(transparent)]
    BadInput(anyhow::Error),
    /// A plant lost, unreachable or refusing (exit code 5).
    #[error(transparent)]
    Plant(anyhow::Error),
}

/// Whether the error is a write to a closed pipe (the reader has gone: not an error).
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// The exit code of an error: the kind of the first cause in its chain that has one.
pub fn exit_code_of(e: &anyhow::Error) -> Exit {
    use alc::campaign::CampaignError;
    use alc_engine::run::EngineError;
    use alc_plant::ipc::IpcError;
    for c in e.chain() {
        if let Some(f) = c.downcast_ref::<Fault>() {
            return match f {
                Fault::BadInput(_) => Exit::BadInput,
                Fault::Plant(_) => Exit::Plant,
            };
        }
        if c.is::<alc_plant::LimitError>() || c.is::<alc_sim::profile::ProfileError>() {
            return Exit::BadInput;
        }
        if let Some(alc_sim::SimError::Profile(_)) = c.downcast_ref() {
            return Exit::BadInput;
        }
        if c.is::<alc::procedure::ProcedureError>() {
            return Exit::BadInput;
        }
        if let Some(alc::design::DesignError::Stiffness { .. }) = c.downcast_ref() {
            return Exit::BadInput;
        }
        if c.is::<alc_plant::PlantError>() {
            return Exit::Plant;
        }
        if let Some(i) = c.downcast_ref::<IpcError>() {
            return match i {
                IpcError::InvalidName { .. } | IpcError::InvalidPace(_) => Exit::BadInput,
                _ => Exit::Plant,
            };
        }
        if let Some(x) = c.downcast_ref::<EngineError>() {
            match x {
                EngineError::Plant(_) | EngineError::ErrorsRefused { .. } => return Exit::Plant,
                EngineError::Sequence(_) => return Exit::BadInput,
                _ => {}
            }
        }
        if let Some(
            CampaignError::Parse { .. }
            | CampaignError::Profile { .. }
            | CampaignError::Procedure { .. }
            | CampaignError::Shard { .. }
            | CampaignError::SlurmEnv { .. }
            | CampaignError::Mismatch { .. },
        ) = c.downcast_ref()
        {
            return Exit::BadInput;
        }
    }
    Exit::Error
}

/// The thesis's test frequencies (Table 5), in rad/s.
pub const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];

/// The rig and bearing profiles of a simulated rig.
#[derive(Debug, Args)]
pub struct RigSelect {
    /// Rig profile: a name in profiles/rig or a path.
    #[arg(long, default_value = "alctr-2017")]
    pub rig: String,
    /// Bearing: soft, stiff or a profile path.
    #[arg(long, default_value = "soft")]
    pub bearing: String,
}

/// The rig model of profile names or paths (see `alc_sim::profile::resolve`).
pub fn model(rig: &str, bearing: &str, errors: Option<&str>) -> Result<Arc<RigModel>> {
    let rig = profile_path("rig", rig)?;
    let bearing = profile_path("bearings", bearing)?;
    let errors = errors.map(|e| profile_path("errors", e)).transpose()?;
    Ok(alc_sim::load_model(&rig, &bearing, errors.as_deref())?)
}

/// The path of a profile name or path (`alc_sim::profile::resolve`); a name that is not under
/// `profiles/<kind>/` is bad input, and the message lists the names that are.
pub fn profile_path(kind: &str, name_or_path: &str) -> Result<std::path::PathBuf> {
    let p = resolve(kind, name_or_path);
    let q = std::path::Path::new(name_or_path);
    let is_name = q.extension().is_none() && q.components().count() <= 1;
    if !is_name || p.is_file() {
        return Ok(p);
    }
    let dir = alc_sim::profile::profiles_dir().join(kind);
    let names = alc::procedure::profile_names(kind);
    if names.is_empty() {
        bad_input!(
            "no profile '{name_or_path}': '{}' holds no profiles",
            dir.display()
        );
    }
    bad_input!(
        "no profile '{name_or_path}' in '{}'; the names there are: {}",
        dir.display(),
        names.join(", ")
    );
}
