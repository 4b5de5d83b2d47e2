//! `alc simulate`: simulate the rig for a while and write every channel as CSV (through
//! `alc::recording::series`) and the housing motion as SVG.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Args;

use alc::plot::{Axis, Figure, Grid, Series};
use alc::recording::series::{SampleValue, SeriesWriter, simulate_columns};
use alc_engine::link::CommandLink;
use alc_plant::{CommandKind, Plant, SampleBlock};
use alc_sim::{SimRig, Start};

use super::{RigSelect, model};

#[derive(Debug, Args)]
pub struct SimulateArgs {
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

/// Sends a command through the link and requires the plant to accept it.
fn send(plant: &mut dyn Plant, link: &mut CommandLink, kind: CommandKind) -> Result<()> {
    let ack = link.send(plant, kind)?;
    if !ack.accepted {
        bail!("the plant refused {kind:?}: {}", ack.reason());
    }
    Ok(())
}

/// The housing's z and the first accelerometer against time, as an SVG document.
fn motion_svg(title: &str, ts: Vec<f64>, zs_um: Vec<f64>, accs_m_s2: Vec<f64>) -> String {
    Grid::new(2, 1)
        .title(format!("Housing motion (cf. thesis Figure 5.1): {title}"))
        .cell(
            0,
            0,
            Figure::new("Housing z displacement", 900.0, 320.0)
                .x_axis(Axis::linear("time (s)"))
                .y_axis(Axis::linear("z (um)"))
                .line(Series::new("housing z", ts.clone(), zs_um)),
        )
        .cell(
            1,
            0,
            Figure::new("Housing acceleration", 900.0, 320.0)
                .x_axis(Axis::linear("time (s)"))
                .y_axis(Axis::linear("accelerometer (m/s^2)"))
                .line(Series::new("accel 0", ts, accs_m_s2)),
        )
        .render()
}

pub fn simulate(a: SimulateArgs) -> Result<()> {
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
    let g0 = m.rig.magnets.nominal_gap_m;
    let mut series = SeriesWriter::create(
        &csv_path,
        simulate_columns(m.rig.accelerometers_m.len(), g0),
    )?;
    let housing_z = SampleValue::HousingZ { nominal_gap_m: g0 };
    let blocks = (a.seconds * m.rig.sample_rate_hz / alc_plant::BLOCK_LEN as f64).ceil() as usize;
    let mut b = SampleBlock::empty();
    let (mut ts, mut zs, mut accs) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..blocks {
        rig.run_block(&mut b);
        series.write_block(&b)?;
        for i in 0..alc_plant::BLOCK_LEN {
            ts.push(b.time_s(i));
            zs.push(housing_z.get(&b, i) * 1e6);
            accs.push(b.accel_m_s2[0][i]);
        }
    }
    series.finish()?;
    let title = format!(
        "{} rad/s, {} N, {} bearing",
        a.freq_rad_s, a.force_n, m.bearing.name
    );
    let svg_path = a.out.join("housing-motion.svg");
    std::fs::write(&svg_path, motion_svg(&title, ts, zs, accs))
        .with_context(|| format!("cannot write '{}'", svg_path.display()))?;
    outln!(
        "wrote '{}' and '{}'",
        csv_path.display(),
        svg_path.display()
    );
    Ok(())
}
