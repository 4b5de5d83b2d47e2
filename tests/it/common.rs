//! Shared helpers: profile paths and models.

use std::path::PathBuf;
use std::sync::Arc;

use alc_sim::RigModel;

pub fn profiles() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles")
}

/// The shipped rig with `bearing` and, if asked, the Table 2 error model.
pub fn model(bearing: &str, errors: bool) -> Arc<RigModel> {
    let p = profiles();
    let e = p.join("errors/thesis-table2.toml");
    alc_sim::load_model(
        &p.join("rig/alctr-2017.toml"),
        &p.join(format!("bearings/{bearing}.toml")),
        errors.then_some(e.as_path()),
    )
    .expect("model")
}

/// The rig model with the rejection structure named, whatever the profile's default.
pub fn model_with(
    bearing: &str,
    errors: bool,
    rejection: alc_sim::profile::Rejection,
) -> Arc<RigModel> {
    let p = profiles();
    let mut rig = alc_sim::profile::RigConfig::load(&p.join("rig/alctr-2017.toml")).expect("rig");
    rig.control.rejection = rejection;
    let bearing =
        alc_sim::profile::BearingConfig::load(&p.join(format!("bearings/{bearing}.toml")))
            .expect("bearing");
    let e = errors.then(|| {
        alc_sim::profile::ErrorModel::load(&p.join("errors/thesis-table2.toml")).expect("errors")
    });
    Arc::new(RigModel::new(rig, bearing, e).expect("model"))
}

/// The nine test frequencies of thesis Table 5, in rad/s.
pub const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];

/// A binary beside the `alc` binary under test (`cargo test --workspace` builds them all).
pub fn sibling_bin(bin: &str) -> PathBuf {
    let alc = PathBuf::from(env!("CARGO_BIN_EXE_alc"));
    let p = alc.with_file_name(format!("{bin}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        p.is_file(),
        "'{}' is missing: run the tests with `cargo test --workspace`",
        p.display()
    );
    p
}

/// A plant or service name no other test (or test run) uses.
pub fn unique(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A child process, killed and reaped when dropped.
pub struct Proc(pub std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs `alc` with `args` to its end.
pub fn alc(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_alc"))
        .args(args)
        .output()
        .expect("run alc")
}

/// The JSON that `alc run --json` printed.
pub fn json(out: &std::process::Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim())
        .unwrap_or_else(|e| panic!("{e}: {text} / {}", String::from_utf8_lossy(&out.stderr)))
}

/// Runs the same seeded identification (650 rad/s, 350 N, Table 2 errors, seed 7) on plant
/// `name` and in-process, requires the identified force to agree to `rel_tol`, and returns both
/// JSON records (plant, in-process). `alc run --plant` reads one block before its start (to
/// know whether the plant has landed, `TestPlan::observe_before_start`), so the in-process run
/// it is compared with does the same.
pub fn same_identification(name: &str, rel_tol: f64) -> (serde_json::Value, serde_json::Value) {
    let remote = alc(&[
        "run",
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--errors",
        "thesis-table2",
        "--seed",
        "7",
        "--json",
        "--plant",
        name,
    ]);
    assert!(
        remote.status.success(),
        "{}",
        String::from_utf8_lossy(&remote.stderr)
    );
    let m = model("soft", true);
    let spec = alc_engine::record::RunSpec {
        bearing: "soft".into(),
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: m.rig.design_preload_n,
        error_seed: Some(7),
    };
    let plan = alc_engine::run::TestPlan {
        observe_before_start: true,
        ..alc_engine::run::TestPlan::default()
    };
    let local = alc::in_process::run_identification(&m, &spec, &plan).expect("in-process run");
    let (r, l) = (
        json(&remote),
        serde_json::to_value(&local).expect("record as JSON"),
    );
    for key in ["amplitude_n", "phase_deg"] {
        let a = r["identified_force"][key].as_f64().unwrap();
        let b = l["identified_force"][key].as_f64().unwrap();
        assert!(
            (a - b).abs() <= rel_tol * b.abs(),
            "{key}: plant '{name}' {a} vs in-process {b}"
        );
    }
    (r, l)
}

/// A fresh, empty scratch directory `<tag>-<pid>` under the target folder's tmp
/// (`CARGO_TARGET_TMPDIR` is set when the tests are compiled, not when they run).
pub fn scratch(tag: &str) -> PathBuf {
    let d =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}
