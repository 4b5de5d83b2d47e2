//! `alc`: the command-line tool of the Active Load Cell test rig.
//!
//! Arguments are parsed by clap into raw structs, checked into the library's option types, and
//! errors are printed with their whole chain (`{:#}`) and a non-zero exit code.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};

use alc::in_process::run_identification;
use alc_engine::link::CommandLink;
use alc_engine::record::{RunRecord, RunSpec};
use alc_engine::run::TestPlan;
use alc_plant::{Command, CommandKind, Plant, SampleBlock};
use alc_sim::profile::{BearingConfig, ErrorModel, RigConfig, resolve};
use alc_sim::{RigModel, SimRig, Start};

/// The thesis's test frequencies (Table 5), in rad/s.
const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];

#[derive(Debug, Parser)]
#[command(
    name = "alc",
    version,
    about = "Active Load Cell test rig: simulation, identification, campaigns, console"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// The operator console (a terminal UI) on a running plant, or on a simulated rig it starts.
    Console(ConsoleArgs),
    /// Validate profiles; for rig profiles, print the notch and slowest pole at each test frequency.
    Check(CheckArgs),
    /// Simulate the rig for a while and write every channel as CSV and the housing motion as SVG.
    Simulate(SimulateArgs),
    /// One identification, headless: in-process, or against a plant process with --plant.
    Run(RunArgs),
    /// List the plants running now.
    Plants,
    /// Benchmark the plant (real-time factor, ns per step) and one identification.
    Bench(BenchArgs),
    /// Run a Monte Carlo campaign (or merge shards with `campaign merge`).
    Campaign(CampaignArgs),
    /// Write a campaign's tables and figures.
    Report { dir: PathBuf },
    /// The force-frequency table that gives a target relative displacement (thesis 4.6.1).
    Compensate(CompensateArgs),
    /// Design utilities: magnet sizing and stiffness matching.
    #[command(subcommand)]
    Design(DesignCmd),
    /// Write a recording's channels and events as CSV with SI headers.
    Export {
        /// The recording directory.
        recording: PathBuf,
        /// Output directory for samples.csv and events.csv.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Recompute every stage's phasors, the identified force and the coefficients from a
    /// recording's blocks alone.
    Analyze {
        /// The recording directory.
        recording: PathBuf,
        /// Periods per measurement window (default: the recorded run's).
        #[arg(long)]
        min_periods: Option<u32>,
        /// Minimum window length, in seconds (default: the recorded run's).
        #[arg(long)]
        min_seconds: Option<f64>,
    },
}

#[derive(Debug, Args)]
struct ConsoleArgs {
    /// Connect to this plant (default: the only one running, else start a simulated rig).
    #[arg(long)]
    plant: Option<String>,
    /// Frames per second.
    #[arg(long, default_value_t = 20)]
    fps: u32,
    /// Record each connection into a new folder under this directory.
    #[arg(long, default_value = "recordings")]
    record_dir: PathBuf,
    /// Do not record.
    #[arg(long)]
    no_record: bool,
}

#[derive(Debug, Args)]
struct CheckArgs {
    /// Profiles to check (default: every shipped profile).
    profiles: Vec<PathBuf>,
    /// Bearings to pair rig profiles with.
    #[arg(long, default_values = ["soft", "stiff"])]
    bearing: Vec<String>,
}

#[derive(Debug, Args)]
struct RigSelect {
    /// Rig profile: a name in profiles/rig or a path.
    #[arg(long, default_value = "alctr-2017")]
    rig: String,
    /// Bearing: soft, stiff or a profile path.
    #[arg(long, default_value = "soft")]
    bearing: String,
}

#[derive(Debug, Args)]
struct SimulateArgs {
    #[command(flatten)]
    rig: RigSelect,
    /// Test frequency, in rad/s.
    #[arg(long)]
    freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    #[arg(long)]
    force_n: f64,
    /// Static preload, in newtons (default: the rig's design preload).
    #[arg(long)]
    static_n: Option<f64>,
    /// Cancellation amplitude, in newtons.
    #[arg(long, default_value_t = 0.0)]
    cancel_n: f64,
    /// Cancellation phase of cos(wt), in degrees.
    #[arg(long, default_value_t = 0.0)]
    cancel_phase_deg: f64,
    /// Error model profile (a name in profiles/errors or a path); needs --seed.
    #[arg(long)]
    errors: Option<String>,
    /// Seed of the error realization.
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated time, in seconds.
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct RunArgs {
    /// Bearing: soft, stiff or a profile path (in-process runs).
    #[arg(long, default_value = "soft")]
    bearing: String,
    /// Rig profile (in-process runs).
    #[arg(long, default_value = "alctr-2017")]
    rig: String,
    /// Test frequency, in rad/s.
    #[arg(long)]
    freq_rad_s: f64,
    /// Excitation amplitude, in newtons.
    #[arg(long)]
    force_n: f64,
    /// Static preload, in newtons (default: the rig's design preload, 175 N).
    #[arg(long)]
    static_n: Option<f64>,
    /// Excitation phase of cos(wt), in degrees.
    #[arg(long, default_value_t = 0.0)]
    phase_deg: f64,
    /// Error model: none or a profile (a name in profiles/errors or a path).
    #[arg(long, default_value = "none")]
    errors: String,
    /// Seed of the error realization (with --errors).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
    /// Run against this plant process instead of an in-process simulated rig.
    #[arg(long)]
    plant: Option<String>,
    /// Record every block, command and acknowledgement into this directory (NetCDF-3).
    #[arg(long)]
    record: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct BenchArgs {
    /// Simulated seconds per repeat.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Also measure the transport across processes: block latency and the highest lockstep pace.
    #[arg(long)]
    ipc: bool,
}

#[derive(Debug, Args)]
struct CampaignArgs {
    /// Campaign profile (a name in profiles/campaigns or a path), or `merge`.
    profile: String,
    /// With `merge`: the shard directories.
    dirs: Vec<PathBuf>,
    /// Output directory (resumed if it holds the same campaign).
    #[arg(long)]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Run one slice: K/N.
    #[arg(long)]
    shard: Option<String>,
    /// Record the full time series of these runs (bearing/load/freq/run, repeatable).
    #[arg(long = "record")]
    record: Vec<String>,
    /// Skip the report at the end.
    #[arg(long)]
    no_report: bool,
}

#[derive(Debug, Args)]
struct CompensateArgs {
    #[command(flatten)]
    rig: RigSelect,
    /// Target relative displacement amplitude, in metres.
    #[arg(long, default_value_t = 5e-6)]
    target_m: f64,
    /// Output CSV.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Subcommand)]
enum DesignCmd {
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
        #[arg(long, value_delimiter = ',', num_args = 2)]
        from_masses_kg: Vec<f64>,
        #[arg(long)]
        stiffness_n_m: f64,
        #[arg(long, value_delimiter = ',', num_args = 2)]
        to_masses_kg: Vec<f64>,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = dispatch(cli.command) {
        eprintln!("alc: error: {e:#}");
        std::process::exit(1);
    }
}

fn dispatch(cmd: Cmd) -> Result<()> {
    match cmd {
        Cmd::Console(a) => Ok(alc::console::run(alc::console::ConsoleOptions {
            plant: a.plant,
            fps: a.fps,
            no_color: std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty()),
            record_dir: (!a.no_record).then_some(a.record_dir),
        })?),
        Cmd::Check(a) => check(a),
        Cmd::Simulate(a) => simulate(a),
        Cmd::Run(a) => run(a),
        Cmd::Plants => plants(),
        Cmd::Bench(a) => bench(a),
        Cmd::Campaign(a) => campaign(a),
        Cmd::Report { dir } => {
            let paths = alc::report::report(&dir, &alc::report::ReportOptions::default())?;
            println!("wrote {} files into '{}'", paths.len(), dir.display());
            Ok(())
        }
        Cmd::Compensate(a) => compensate(a),
        Cmd::Design(d) => design(d),
        Cmd::Export { recording, csv } => {
            alc::recording::export_csv(&recording, &csv)?;
            println!("wrote samples.csv and events.csv into '{}'", csv.display());
            Ok(())
        }
        Cmd::Analyze {
            recording,
            min_periods,
            min_seconds,
        } => {
            let rec = alc::recording::Recording::open(&recording)?;
            let mut window = rec.window().unwrap_or_default();
            if let Some(p) = min_periods {
                window.min_periods = p;
            }
            if let Some(s) = min_seconds {
                window.min_seconds = s;
            }
            let analysis = alc::recording::analyze(&recording, window)?;
            print!("{}", analysis.report());
            Ok(())
        }
    }
}

fn model(rig: &str, bearing: &str, errors: Option<&str>) -> Result<Arc<RigModel>> {
    let rig = resolve("rig", rig);
    let bearing = resolve("bearings", bearing);
    let errors = errors.map(|e| resolve("errors", e));
    Ok(alc_sim::load_model(&rig, &bearing, errors.as_deref())?)
}

fn shipped_profiles() -> Result<Vec<PathBuf>> {
    let dir = alc_sim::profile::profiles_dir();
    let mut out = Vec::new();
    for kind in ["rig", "bearings", "errors", "campaigns"] {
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

/// What kind of profile a file is, by its folder or, failing that, by trying each parser.
fn kind_of(path: &Path) -> &'static str {
    let parent = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("");
    match parent {
        "rig" => "rig",
        "bearings" => "bearing",
        "errors" => "errors",
        "campaigns" => "campaign",
        _ => {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            if text.contains("[magnets]") {
                "rig"
            } else if text.contains("stiffness_n_m") {
                "bearing"
            } else if text.contains("[accelerometer]") {
                "errors"
            } else {
                "campaign"
            }
        }
    }
}

fn check(a: CheckArgs) -> Result<()> {
    let profiles = if a.profiles.is_empty() {
        shipped_profiles()?
    } else {
        a.profiles
    };
    let mut failed = 0;
    for p in &profiles {
        let outcome: Result<()> = (|| {
            match kind_of(p) {
                "rig" => {
                    let rig = RigConfig::load(p)?;
                    for b in &a.bearing {
                        let bearing = BearingConfig::load(&resolve("bearings", b))?;
                        let m = RigModel::new(rig.clone(), bearing, None)?;
                        println!(
                            "{}: rig '{}' with bearing '{b}': bias {:.3} A top, {:.3} A bottom",
                            p.display(),
                            m.rig.name,
                            m.bias_top_a,
                            m.bias_bottom_a
                        );
                        println!(
                            "  freq_rad_s  notch_depth  slowest_pole_1_s  at_rad_s  near_w_pole_1_s"
                        );
                        for w in THESIS_FREQS {
                            let c = m.notch_for(w)?;
                            println!(
                                "  {w:>10.0}  {:>11.2}  {:>16.2}  {:>8.0}  {:>15.2}",
                                c.depth,
                                c.slowest_decay_1_s,
                                c.slowest_freq_rad_s,
                                c.near_decay_1_s
                            );
                        }
                    }
                }
                "bearing" => {
                    let b = BearingConfig::load(p)?;
                    println!(
                        "{}: bearing '{}': kzz {:.3e} N/m, czz {:.3e} N s/m",
                        p.display(),
                        b.name,
                        b.kzz_n_m(),
                        b.czz_n_s_m()
                    );
                }
                "errors" => {
                    let e = ErrorModel::load(p)?;
                    println!("{}: error model '{}' ok", p.display(), e.name);
                }
                _ => {
                    let c = alc::campaign::CampaignProfile::load(p)?;
                    println!(
                        "{}: campaign '{}': {} runs",
                        p.display(),
                        c.name,
                        alc::campaign::plan(&c).len()
                    );
                }
            }
            Ok(())
        })();
        if let Err(e) = outcome {
            failed += 1;
            eprintln!("alc: refused: {e:#}");
        }
    }
    if failed > 0 {
        bail!("{failed} of {} profiles refused", profiles.len());
    }
    println!("{} profiles ok", profiles.len());
    Ok(())
}

fn send(plant: &mut dyn Plant, link: &mut CommandLink, kind: CommandKind) -> Result<()> {
    let ack = link.send(plant, kind)?;
    if !ack.accepted {
        bail!("the plant refused {kind:?}: {}", ack.reason());
    }
    Ok(())
}

fn simulate(a: SimulateArgs) -> Result<()> {
    if a.seed.is_some() != a.errors.is_some() {
        bail!("--errors and --seed go together");
    }
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 600.0) {
        bail!("--seconds '{}' must be in (0, 600]", a.seconds);
    }
    let m = model(&a.rig.rig, &a.rig.bearing, a.errors.as_deref())?;
    let mut rig: SimRig = SimRig::new(Arc::clone(&m), "simulate", Start::Levitating)?;
    let mut id = CommandLink::new();
    if let Some(seed) = a.seed {
        send(&mut rig, &mut id, CommandKind::ErrorSeed { seed })?;
    }
    send(
        &mut rig,
        &mut id,
        CommandKind::SetFrequency {
            freq_rad_s: a.freq_rad_s,
        },
    )?;
    send(
        &mut rig,
        &mut id,
        CommandKind::Excitation {
            amplitude_n: a.force_n,
            phase_deg: 0.0,
            static_n: a.static_n.unwrap_or(m.rig.design_preload_n),
        },
    )?;
    send(
        &mut rig,
        &mut id,
        CommandKind::Cancellation {
            amplitude_n: a.cancel_n,
            phase_deg: a.cancel_phase_deg,
        },
    )?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create '{}'", a.out.display()))?;
    let csv_path = a.out.join("channels.csv");
    let file = std::fs::File::create(&csv_path)
        .with_context(|| format!("cannot create '{}'", csv_path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let n_acc = m.rig.accelerometers_m.len();
    let mut header = vec!["time_s".to_string()];
    header.extend((0..n_acc).map(|i| format!("accel_{i}_m_s2")));
    header.extend(["a", "b", "c", "d"].iter().map(|p| format!("gap_{p}_m")));
    for p in ["a", "b", "c", "d"] {
        header.push(format!("coil_{p}_top_a"));
        header.push(format!("coil_{p}_bottom_a"));
    }
    header.extend(
        [
            "rel_disp_1_m",
            "rel_disp_2_m",
            "excitation_force_n",
            "cancellation_force_n",
            "housing_z_m",
            "truth_bearing_force_n",
            "truth_housing_accel_m_s2",
        ]
        .map(String::from),
    );
    writeln!(w, "{}", header.join(","))?;
    let g0 = m.rig.magnets.nominal_gap_m;
    let blocks = (a.seconds * m.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut b = SampleBlock::empty();
    let (mut ts, mut zs, mut accs) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..blocks {
        rig.run_block(&mut b);
        for i in 0..alc_plant::BLOCK_LEN {
            // The housing's z from the gap sensors: their mean over the rectangle is the CG's z.
            let z = (0..4).map(|k| b.gap_m[k][i]).sum::<f64>() / 4.0 - g0;
            let mut row = vec![format!("{:.6}", b.time_s(i))];
            row.extend((0..n_acc).map(|k| format!("{:e}", b.accel_m_s2[k][i])));
            row.extend((0..4).map(|k| format!("{:e}", b.gap_m[k][i])));
            row.extend((0..8).map(|k| format!("{:e}", b.coil_current_a[k][i])));
            row.extend((0..2).map(|k| format!("{:e}", b.rel_disp_m[k][i])));
            row.extend((0..2).map(|k| format!("{:e}", b.shaker_force_n[k][i])));
            row.push(format!("{z:e}"));
            row.push(format!("{:e}", b.truth_bearing_force_n[i]));
            row.push(format!("{:e}", b.truth_housing_accel_m_s2[i]));
            writeln!(w, "{}", row.join(","))?;
            ts.push(b.time_s(i));
            zs.push(z * 1e6);
            accs.push(b.accel_m_s2[0][i]);
        }
    }
    w.flush()?;
    use alc::plot::{Axis, Figure, Grid, Series};
    let title = format!(
        "{} rad/s, {} N, {} bearing",
        a.freq_rad_s, a.force_n, m.bearing.name
    );
    let svg = Grid::new(2, 1)
        .title(format!("Housing motion (cf. thesis Figure 5.1): {title}"))
        .cell(
            0,
            0,
            Figure::new("Housing z displacement", 900.0, 320.0)
                .x_axis(Axis::linear("time (s)"))
                .y_axis(Axis::linear("z (um)"))
                .line(Series::new("housing z", ts.clone(), zs)),
        )
        .cell(
            1,
            0,
            Figure::new("Housing acceleration", 900.0, 320.0)
                .x_axis(Axis::linear("time (s)"))
                .y_axis(Axis::linear("accelerometer (m/s^2)"))
                .line(Series::new("accel 0", ts, accs)),
        )
        .render();
    let svg_path = a.out.join("housing-motion.svg");
    std::fs::write(&svg_path, svg)
        .with_context(|| format!("cannot write '{}'", svg_path.display()))?;
    println!(
        "wrote '{}' and '{}'",
        csv_path.display(),
        svg_path.display()
    );
    Ok(())
}

fn spec_of(a: &RunArgs, bearing_name: &str, static_n: f64) -> Result<RunSpec> {
    if !(a.freq_rad_s.is_finite() && a.freq_rad_s > 0.0) {
        bail!("--freq-rad-s '{}' must be a positive number", a.freq_rad_s);
    }
    if !(a.force_n.is_finite() && a.force_n >= 0.0) {
        bail!("--force-n '{}' must not be negative", a.force_n);
    }
    let error_seed = match (a.errors.as_str(), a.seed) {
        ("none", None) => None,
        ("none", Some(_)) => bail!("--seed needs --errors PATH"),
        (_, s) => Some(s.unwrap_or(0)),
    };
    Ok(RunSpec {
        bearing: bearing_name.to_string(),
        freq_rad_s: a.freq_rad_s,
        excitation_n: a.force_n,
        excitation_phase_deg: a.phase_deg,
        static_n,
        error_seed,
    })
}

fn print_record(r: &RunRecord, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(r)?);
        return Ok(());
    }
    println!(
        "bearing {}, {} rad/s, excitation {} N at {} deg, static {} N",
        r.bearing,
        r.freq_rad_s,
        r.excitation.amplitude_n,
        r.excitation.phase_deg,
        r.excitation.static_n
    );
    println!(
        "result: {}{}",
        r.result.as_str(),
        r.reason
            .as_ref()
            .map(|x| format!(" ({x})"))
            .unwrap_or_default()
    );
    println!(
        "attempts {}, iterations {}, residual accel {:.3e} m/s^2 ({:.2e} of the force)",
        r.attempts, r.iterations, r.residual_accel_m_s2, r.residual_force_fraction
    );
    println!(
        "identified force: {:.6} N at {:.6} deg",
        r.identified_force.amplitude_n, r.identified_force.phase_deg
    );
    if let (Some(t), Some(e)) = (r.true_force, r.error) {
        println!(
            "true force:       {:.6} N at {:.6} deg",
            t.amplitude_n, t.phase_deg
        );
        println!(
            "error:            {:+.3e} % amplitude, {:+.3e} deg phase",
            e.amplitude_pct, e.phase_deg
        );
    }
    println!(
        "coefficients: k {:.6e} N/m, c {:.6e} N s/m (relative displacement {:.3e} m)",
        r.coefficients.stiffness_n_m,
        r.coefficients.damping_n_s_m,
        r.relative_displacement.amplitude_m
    );
    if r.blocks_after_gaps > 0 {
        println!(
            "transport: {} blocks followed lost blocks (gaps are flagged, never interpolated)",
            r.blocks_after_gaps
        );
    }
    println!(
        "plant time {:.2} s, wall time {:.3} s",
        r.simulated_s, r.wall_s
    );
    Ok(())
}

/// A recorder for a run, holding the profiles in effect.
fn recorder_for(
    dir: &Path,
    info: &alc_plant::PlantInfo,
    a: &RunArgs,
) -> Result<alc::recording::Recorder> {
    let mut wanted = Vec::new();
    if a.plant.is_none() {
        wanted.push(resolve("rig", &a.rig));
        wanted.push(resolve("bearings", &a.bearing));
    }
    if a.errors != "none" {
        wanted.push(resolve("errors", &a.errors));
    }
    let mut profiles = Vec::new();
    for p in wanted {
        let text = std::fs::read_to_string(&p)
            .with_context(|| format!("cannot read '{}'", p.display()))?;
        profiles.push((p.display().to_string(), text));
    }
    Ok(alc::recording::Recorder::create(dir, info, &profiles)?)
}

/// Closes a recording with the run's result; a paused recording is reported, not fatal.
fn finish_recording(mut rec: alc::recording::Recorder, record: &RunRecord) -> Result<()> {
    if let Some(w) = rec.paused() {
        eprintln!("alc: warning: {w}");
    }
    rec.finish_run(record, alc::recording::wall_clock_s())?;
    eprintln!("recorded into '{}'", rec.dir().display());
    Ok(())
}

fn run(a: RunArgs) -> Result<()> {
    let plan = TestPlan::default();
    let record = match &a.plant {
        None => {
            let errors = (a.errors != "none").then_some(a.errors.as_str());
            let m = model(&a.rig, &a.bearing, errors)?;
            let spec = spec_of(
                &a,
                &m.bearing.name,
                a.static_n.unwrap_or(m.rig.design_preload_n),
            )?;
            match &a.record {
                None => run_identification(&m, &spec, &plan)?,
                Some(dir) => {
                    let info = alc::in_process::new_rig(&m)?.describe().clone();
                    let rec = recorder_for(dir, &info, &a)?;
                    let (record, rec) =
                        alc::recording::run_identification_recorded(&m, &spec, &plan, rec)?;
                    finish_recording(rec, &record)?;
                    record
                }
            }
        }
        Some(name) => {
            let t0 = Instant::now();
            let mut plant =
                alc_plant::ipc::IpcPlant::connect(name, alc_plant::ipc::ClientConfig::default())
                    .with_context(|| format!("cannot connect to plant '{name}'"))?;
            if !plant.holds_lease() && !plant.take_lease() {
                bail!("plant '{name}': another console holds the control lease");
            }
            let spec = spec_of(&a, &a.bearing, a.static_n.unwrap_or(175.0))?;
            let failed = || format!("the run on plant '{name}' failed");
            let mut id = CommandLink::new();
            match &a.record {
                None => {
                    alc_engine::run::apply_errors(&mut plant, &spec, &mut id)?;
                    alc_engine::run::run_on_plant(&mut plant, &spec, &plan, &mut id, t0)
                        .with_context(failed)?
                }
                Some(dir) => {
                    let info = plant.describe().clone();
                    let mut rec = recorder_for(dir, &info, &a)?;
                    rec.record_window(plan.window);
                    let mut rp = alc::recording::RecordingPlant::new(plant, rec);
                    alc_engine::run::apply_errors(&mut rp, &spec, &mut id)?;
                    let record = alc_engine::run::run_on_plant(&mut rp, &spec, &plan, &mut id, t0)
                        .with_context(failed)?;
                    finish_recording(rp.into_parts().1, &record)?;
                    record
                }
            }
        }
    };
    print_record(&record, a.json)
}

fn plants() -> Result<()> {
    let list = alc_plant::ipc::list_plants()?;
    if list.is_empty() {
        println!("no plant is running");
    }
    for p in list {
        println!(
            "{:<24} {:<9} {:>8.0} Hz  pace {:<10} {}  pid {}",
            p.name,
            p.kind.to_string(),
            p.sample_rate_hz,
            format!("{:?}", p.pace),
            if p.controlled { "controlled" } else { "free" },
            p.pid
        );
    }
    Ok(())
}

fn bench(a: BenchArgs) -> Result<()> {
    let m = model("alctr-2017", "soft", Some("thesis-table2"))?;
    let fast = alc_sim::bench::plant::<alc_sim::model::BlockStepper>(&m, a.seconds, 5, 1)?;
    println!(
        "plant (full, 10 kHz, one core): {:.0}x real time, {:.1} ns/step",
        fast.real_time_factor, fast.ns_per_step
    );
    let dense = alc_sim::bench::plant::<alc_sim::model::DenseStepper>(&m, a.seconds, 3, 1)?;
    println!(
        "plant with the dense reference stepper: {:.0}x real time, {:.1} ns/step",
        dense.real_time_factor, dense.ns_per_step
    );
    let spec = RunSpec {
        bearing: "soft".into(),
        freq_rad_s: 650.0,
        excitation_n: 350.0,
        excitation_phase_deg: 0.0,
        static_n: 175.0,
        error_seed: Some(1),
    };
    let mut best = f64::INFINITY;
    let mut sim = 0.0;
    for _ in 0..5 {
        let r = run_identification(&m, &spec, &TestPlan::default())?;
        best = best.min(r.wall_s);
        sim = r.simulated_s;
    }
    println!(
        "one identification at 650 rad/s, 350 N, Table 2 errors: {best:.4} s wall for {sim:.2} s of plant time"
    );
    if a.ipc {
        bench_ipc()?;
    }
    Ok(())
}

/// A plant process started by the benchmark, killed and reaped when dropped.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_sim(name: &str, pace: &str) -> Result<Child> {
    let exe = std::env::current_exe()?;
    let sim = exe.with_file_name(format!("alc-sim{}", std::env::consts::EXE_SUFFIX));
    let child = std::process::Command::new(&sim)
        .args(["--name", name, "--pace", pace, "--start", "levitating"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start '{}' (build the workspace)", sim.display()))?;
    let child = Child(child);
    let t0 = Instant::now();
    while !alc_plant::ipc::list_plants()?
        .iter()
        .any(|p| p.name == name)
    {
        if t0.elapsed() > std::time::Duration::from_secs(30) {
            bail!("plant '{name}' did not start");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Ok(child)
}

/// Block latency across processes, and the highest pace of a lockstep plant with one client.
fn bench_ipc() -> Result<()> {
    use std::time::Duration;
    let pid = std::process::id();
    // Latency: a real-time plant and one subscriber; the plant stamps each block when it sends.
    let name = format!("bench-{pid}-rt");
    let _rt = spawn_sim(&name, "realtime")?;
    let observer = alc_plant::ipc::ClientConfig {
        observe_only: true,
        ..Default::default()
    };
    let mut p = alc_plant::ipc::IpcPlant::connect(&name, observer)?;
    let mut b = SampleBlock::empty();
    let mut lat = Vec::new();
    for _ in 0..500 {
        p.next_block(&mut b, Duration::from_millis(500))?;
        lat.push(p.stats().last_latency_s);
    }
    lat.sort_by(f64::total_cmp);
    let q = |f: f64| lat[((lat.len() - 1) as f64 * f).round() as usize] * 1e6;
    println!(
        "block publish -> receive across processes (500 blocks at 100/s): median {:.1} us, p99 {:.1} us",
        q(0.5),
        q(0.99)
    );
    drop(p);
    // Highest sustained pace: a lockstep plant stepped as fast as one client asks.
    let name = format!("bench-{pid}-max");
    let _max = spawn_sim(&name, "max")?;
    let mut p = alc_plant::ipc::IpcPlant::connect(&name, alc_plant::ipc::ClientConfig::default())?;
    if !p.holds_lease() && !p.take_lease() {
        bail!("no lease on the benchmark plant");
    }
    let n = 3000;
    let t0 = Instant::now();
    for _ in 0..n {
        p.next_block(&mut b, Duration::from_millis(500))?;
    }
    let blocks_per_s = n as f64 / t0.elapsed().as_secs_f64();
    println!(
        "alc-sim --pace max with one subscriber: {blocks_per_s:.0} blocks/s = {:.0}x real time",
        blocks_per_s * alc_plant::BLOCK_LEN as f64 / 10_000.0
    );
    Ok(())
}

fn campaign(a: CampaignArgs) -> Result<()> {
    if a.profile == "merge" {
        let s = alc::campaign::merge(&a.dirs, &a.out)?;
        println!(
            "merged {} runs into '{}' ({} missing)",
            s.rows,
            s.out_dir.display(),
            s.missing
        );
        return Ok(());
    }
    let path = resolve("campaigns", &a.profile);
    let profile = alc::campaign::CampaignProfile::load(&path)?;
    let shard = a
        .shard
        .as_deref()
        .map(alc::campaign::Shard::parse)
        .transpose()?;
    let mut record_series = Vec::new();
    for k in &a.record {
        match alc::campaign::RunKey::parse(k) {
            Some(key) => record_series.push(key),
            None => {
                bail!("--record '{k}': expected bearing/load/freq_rad_s/run, e.g. soft/350/650/0")
            }
        }
    }
    let opts = alc::campaign::CampaignOptions {
        out_dir: a.out,
        threads: a.threads,
        shard,
        progress: alc::campaign::Progress::Auto,
        record_series,
        no_report: a.no_report,
    };
    let plan = TestPlan::default();
    let s = alc::campaign::run_campaign(&profile, &opts, |req| {
        let r = run_identification(&req.model, &req.spec, &plan)?;
        if req.record_series {
            write_series(req, &plan)?;
        }
        Ok(r)
    })?;
    println!(
        "campaign '{}': {} runs planned, {} already done, {} ran, {} failed to run, {:.1} s wall",
        profile.name,
        s.planned,
        s.already_done,
        s.ran,
        s.failed.len(),
        s.wall_s
    );
    for (k, e) in &s.failed {
        eprintln!("  {k}: {e}");
    }
    if !s.failed.is_empty() {
        bail!("{} runs could not be carried out", s.failed.len());
    }
    Ok(())
}

/// Re-runs a campaign run with every block recorded as CSV (the runs themselves keep none).
fn write_series(req: &alc::campaign::RunRequest, plan: &TestPlan) -> Result<()> {
    struct Recording<'a> {
        rig: SimRig,
        out: std::io::BufWriter<std::fs::File>,
        _plan: &'a TestPlan,
    }
    impl Plant for Recording<'_> {
        fn describe(&self) -> &alc_plant::PlantInfo {
            self.rig.describe()
        }
        fn command(&mut self, c: Command) -> Result<alc_plant::Ack, alc_plant::PlantError> {
            self.rig.command(c)
        }
        fn next_block(
            &mut self,
            b: &mut SampleBlock,
            t: std::time::Duration,
        ) -> Result<(), alc_plant::PlantError> {
            self.rig.next_block(b, t)?;
            for i in 0..alc_plant::BLOCK_LEN {
                let _ = writeln!(
                    self.out,
                    "{:.6},{:e},{:e},{:e},{:e},{:e}",
                    b.time_s(i),
                    b.accel_m_s2[0][i],
                    b.shaker_force_n[1][i],
                    b.rel_disp_m[0][i],
                    b.rel_disp_m[1][i],
                    b.truth_bearing_force_n[i]
                );
            }
            Ok(())
        }
    }
    if let Some(dir) = req.series_path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let file = std::fs::File::create(&req.series_path)
        .with_context(|| format!("cannot create '{}'", req.series_path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    writeln!(
        out,
        "time_s,accel_m_s2,cancellation_force_n,rel_disp_1_m,rel_disp_2_m,truth_bearing_force_n"
    )?;
    let mut rec = Recording {
        rig: SimRig::new(Arc::clone(&req.model), "series", Start::Levitating)?,
        out,
        _plan: plan,
    };
    let mut id = CommandLink::new();
    if let Some(seed) = req.spec.error_seed {
        send(&mut rec, &mut id, CommandKind::ErrorSeed { seed })?;
    }
    alc_engine::run::run_on_plant(&mut rec, &req.spec, plan, &mut id, Instant::now())?;
    rec.out.flush()?;
    Ok(())
}

fn compensate(a: CompensateArgs) -> Result<()> {
    let m = model(&a.rig.rig, &a.rig.bearing, None)?;
    let opts = alc::compensate::CompensateOptions {
        target_m: a.target_m,
        ..alc::compensate::CompensateOptions::default()
    };
    let t = alc::compensate::compensate(&m, &THESIS_FREQS, &opts)?;
    t.save(&a.out)?;
    for p in &t.points {
        println!(
            "{:>6.0} rad/s: {:>8.2} N -> {:.4e} m",
            p.freq_rad_s, p.excitation_n, p.rel_disp_m
        );
    }
    println!("wrote '{}'", a.out.display());
    Ok(())
}

fn design(d: DesignCmd) -> Result<()> {
    match d {
        DesignCmd::Magnets { profile, out } => {
            let path = resolve("rig", profile.as_deref().unwrap_or("alctr-2017"));
            let rig = RigConfig::load(&path)?;
            let design =
                alc::design::design_magnets(&rig, &alc::design::MagnetDesignOptions::default())?;
            std::fs::create_dir_all(&out)
                .with_context(|| format!("cannot create '{}'", out.display()))?;
            for (name, text) in [
                ("magnets.md", &design.markdown),
                ("magnets.svg", &design.svg),
                ("force-table.csv", &design.force_table_csv),
            ] {
                let p = out.join(name);
                std::fs::write(&p, text)
                    .with_context(|| format!("cannot write '{}'", p.display()))?;
            }
            println!("{}", design.markdown);
            println!(
                "wrote magnets.md, magnets.svg and force-table.csv into '{}'",
                out.display()
            );
            Ok(())
        }
        DesignCmd::Stiffness {
            from_masses_kg,
            stiffness_n_m,
            to_masses_kg,
        } => {
            let (wn, k) = alc::design::design_stiffness(
                (from_masses_kg[0], from_masses_kg[1]),
                stiffness_n_m,
                (to_masses_kg[0], to_masses_kg[1]),
            )?;
            println!("natural frequency {wn:.0} rad/s; equivalent stiffness {k:.3e} N/m");
            Ok(())
        }
    }
}
