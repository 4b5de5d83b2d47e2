//! `cargo bench -p alc-sim`: the plant's real-time factor with the fast stepper (notch and force-free
//! levitation) and the dense stepper.

use std::path::PathBuf;

use alc_sim::model::{BlockStepper, DenseStepper};

fn main() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles");
    let errors = p.join("errors/thesis-table2.toml");
    let model = match alc_sim::load_model(
        &p.join("rig/alctr-2017.toml"),
        &p.join("bearings/soft.toml"),
        Some(&errors),
    ) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    // `cargo bench -p alc-sim -- block` runs the fast stepper only (`-- notch`, `-- force-free`:
    // one levitation).
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let wanted = |n: &str| only.is_empty() || only.iter().any(|o| n.contains(o.as_str()));
    // `ALC_BENCH_DIGEST=1`: the digest of each levitation's bits instead of the timing, to check
    // that a change of the step keeps them (`alc_sim::bench::digest`).
    if std::env::var_os("ALC_BENCH_DIGEST").is_some() {
        let digests = alc_sim::bench::force_free(&model).and_then(|ff| {
            Ok([
                alc_sim::bench::digest::<BlockStepper>(&model, 3.0, 1)?,
                alc_sim::bench::digest::<BlockStepper>(&ff, 3.0, 1)?,
            ])
        });
        match digests {
            Ok([notch, ff]) => println!("digest: notch {notch:016x}, force-free {ff:016x}"),
            Err(e) => eprintln!("digest: {e}"),
        }
        return;
    }
    let mut runs = Vec::new();
    // `ALC_BENCH_SECONDS=1` shortens the run (for instruction counting under valgrind).
    let secs: f64 = std::env::var("ALC_BENCH_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    let reps = if secs < 10.0 { 1 } else { 5 };
    if wanted("block stepper, notch") {
        runs.push((
            "block stepper, notch",
            alc_sim::bench::plant::<BlockStepper>(&model, secs, reps, 1),
        ));
    }
    if wanted("block stepper, force-free") {
        runs.push((
            "block stepper, force-free",
            alc_sim::bench::force_free(&model)
                .and_then(|m| alc_sim::bench::plant::<BlockStepper>(&m, secs, reps, 1)),
        ));
    }
    if wanted("dense stepper") {
        runs.push((
            "dense stepper",
            alc_sim::bench::plant::<DenseStepper>(&model, 10.0, 3, 1),
        ));
    }
    for (name, r) in runs {
        match r {
            Ok(b) => {
                let cpu = b
                    .cpu_ns_per_step
                    .map(|c| {
                        format!(
                            "; CPU time {:.0}x, {c:.1} ns/step",
                            b.real_time_factor * b.ns_per_step / c
                        )
                    })
                    .unwrap_or_default();
                println!(
                    "{name}: {:.0}x real time, {:.1} ns/step ({} s simulated, best of repeats{cpu})",
                    b.real_time_factor, b.ns_per_step, b.simulated_s
                )
            }
            Err(e) => eprintln!("{name}: {e}"),
        }
    }
}
