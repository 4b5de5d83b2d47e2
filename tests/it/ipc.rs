//! Plants as processes (issue 5): real `alc-sim` and `alc` processes over shared memory.
//!
//! Every test uses its own plant name, so the tests run in parallel.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Proc, alc, json, same_identification, sibling_bin, unique};

use alc_plant::ipc::{ClientConfig, IpcPlant, list_plants};
use alc_plant::{CommandKind, Plant, SampleBlock, StatusFlags};

fn start_sim(name: &str, pace: &str) -> Proc {
    let child = Command::new(sibling_bin("alc-sim"))
        .args(["--name", name, "--pace", pace, "--start", "levitating"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start alc-sim");
    let sim = Proc(child);
    let t0 = Instant::now();
    while !list_plants()
        .unwrap_or_default()
        .iter()
        .any(|p| p.name == name)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "plant '{name}' did not appear"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    sim
}

#[test]
fn a_run_against_a_plant_process_in_lockstep_matches_the_in_process_run() {
    let name = unique("lockstep");
    let _sim = start_sim(&name, "max");
    let (r, l) = same_identification(&name, 1e-9);
    assert_eq!(r["result"], l["result"]);
    assert_eq!(r["iterations"], l["iterations"]);
}

#[test]
fn a_killed_plant_is_reported_lost_and_a_new_one_of_that_name_is_used() {
    let name = unique("kill");
    let mut sim = start_sim(&name, "realtime");
    let mut run = Command::new(env!("CARGO_BIN_EXE_alc"))
        .args([
            "run",
            "--plant",
            &name,
            "--freq-rad-s",
            "650",
            "--force-n",
            "350",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start alc run");
    // Let the identification get going at real time, then kill the plant.
    std::thread::sleep(Duration::from_millis(800));
    assert!(
        run.try_wait().unwrap().is_none(),
        "the run ended before the kill"
    );
    sim.0.kill().unwrap();
    let killed = Instant::now();
    let _ = sim.0.wait();
    let status = loop {
        if let Some(s) = run.try_wait().unwrap() {
            break s;
        }
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "alc run hangs after the plant died"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let after = killed.elapsed();
    let out = run.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!status.success(), "alc run succeeded without its plant");
    assert!(
        stderr.contains("lost") || stderr.contains("died"),
        "{stderr}"
    );
    // The liveness deadline is 200 ms; allow for process exit on a loaded machine.
    assert!(after < Duration::from_secs(2), "reported after {after:?}");
    drop(sim);
    // A new plant of the same name is found and used, with no manual clean-up.
    let _again = start_sim(&name, "max");
    let ok = alc(&[
        "run",
        "--plant",
        &name,
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--json",
    ]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(json(&ok)["result"], "strong");
}

#[test]
fn a_second_client_observes_until_the_commander_dies_and_the_plant_ramps_down() {
    let name = unique("lease");
    let _sim = start_sim(&name, "realtime");
    // The first client is another process: a long run at 120 rad/s holds the lease.
    let mut first = Command::new(env!("CARGO_BIN_EXE_alc"))
        .args([
            "run",
            "--plant",
            &name,
            "--freq-rad-s",
            "120",
            "--force-n",
            "350",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start the first client");
    // Connect only once the first client holds the lease, or this one could take it first.
    let t0 = Instant::now();
    while !list_plants()
        .unwrap_or_default()
        .iter()
        .any(|p| p.name == name && p.controlled)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the first client never took control"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut second = IpcPlant::connect(&name, ClientConfig::default()).expect("connect");
    let mut b = SampleBlock::empty();
    // Wait until the first client has the excitation on.
    let t0 = Instant::now();
    loop {
        second
            .next_block(&mut b, Duration::from_millis(500))
            .unwrap();
        if b.header.settings.excitation_amplitude_n > 0.0 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the first client never excited the rig"
        );
    }
    assert!(!second.holds_lease());
    let ack = second
        .command(alc_plant::Command {
            id: 1,
            kind: CommandKind::AllStop,
        })
        .unwrap();
    assert!(!ack.accepted && ack.reason().contains("lease"), "{ack:?}");
    // The commander dies: the plant ramps its shakers down and keeps levitating.
    first.kill().unwrap();
    let _ = first.wait();
    let t0 = Instant::now();
    loop {
        second
            .next_block(&mut b, Duration::from_millis(500))
            .unwrap();
        let s = b.header.settings;
        if b.header.flags.has(StatusFlags::WATCHDOG_TRIPPED) && s.excitation_amplitude_n == 0.0 {
            assert!(b.header.flags.has(StatusFlags::LEVITATING));
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no ramp-down after the commander died"
        );
    }
    // And the second client can take control.
    let t0 = Instant::now();
    while !second.take_lease() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the lease was never freed"
        );
        second
            .next_block(&mut b, Duration::from_millis(500))
            .unwrap();
    }
    let ack = second
        .command(alc_plant::Command {
            id: 2,
            kind: CommandKind::SetFrequency { freq_rad_s: 650.0 },
        })
        .unwrap();
    assert!(ack.accepted, "{ack:?}");
}

#[test]
fn alc_plants_lists_a_running_plant() {
    let name = unique("list");
    let _sim = start_sim(&name, "realtime");
    let out = alc(&["plants"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines()
            .any(|l| l.starts_with(&name) && l.contains("sim")),
        "{text}"
    );
}
