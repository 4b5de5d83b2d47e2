//! Plants as processes (issue 5): real `alc-sim` and `alc` processes over shared memory.
//!
//! Every test uses its own plant name, so the tests run in parallel.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Proc, alc, json, same_identification, sibling_bin, unique};

use alc_plant::ipc::{ClientConfig, IpcPlant, list_plants};
use alc_plant::{CommandKind, Plant, SampleBlock, StatusFlags};

fn start_sim(name: &str, pace: &str) -> Proc {
    start_sim_from(name, pace, "levitating")
}

/// A plant process started `levitating` or `landed`, once it is listed.
fn start_sim_from(name: &str, pace: &str, start: &str) -> Proc {
    let child = Command::new(sibling_bin("alc-sim"))
        .args(["--name", name, "--pace", pace, "--start", start])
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
    let mut run = run_on(&name)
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
    // The run ends as a failure naming the plant (exit code 5), with its record.
    assert_eq!(status.code(), Some(5), "{status:?}");
    let r = json(&out);
    assert_eq!(r["result"], "failure", "{r}");
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("the plant was lost at stage "),
        "{reason}"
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
    wait_controlled(&name);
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

/// Waits until a client holds the lease of plant `name`.
fn wait_controlled(name: &str) {
    let t0 = Instant::now();
    while !list_plants()
        .unwrap_or_default()
        .iter()
        .any(|p| p.name == name && p.controlled)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no client took control of '{name}'"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `alc run --plant name` at 650 rad/s and 350 N, printing JSON, as a command to spawn.
fn run_on(name: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_alc"));
    c.args([
        "run",
        "--plant",
        name,
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--json",
    ]);
    c
}

/// Waits until the plant process `name` has sat landed and idle for `plant_s` of its time.
fn wait_landed(name: &str, plant_s: f64) {
    let mut watch = IpcPlant::connect(name, ClientConfig::default()).expect("connect");
    let mut b = SampleBlock::empty();
    let t0 = Instant::now();
    loop {
        watch
            .next_block(&mut b, Duration::from_millis(500))
            .unwrap();
        let landed = b.header.flags.has(StatusFlags::TOUCHDOWN)
            && !b.header.flags.has(StatusFlags::LEVITATING);
        if landed && b.header.first_sample as f64 / b.header.sample_rate_hz >= plant_s {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "plant '{name}' never sat landed"
        );
    }
}

/// Issue 12's landed-plant drill: a plant process that has sat landed for longer than the
/// lift-off allowance (counted from the run's start, not the plant's sample 0) is levitated,
/// floats, is excited and measured: "strong", exit code 0.
#[test]
fn a_run_on_a_plant_process_that_sat_landed_lifts_off_and_is_strong() {
    let name = unique("landed");
    let _sim = start_sim_from(&name, "4", "landed");
    wait_landed(&name, 4.0);
    let out = run_on(&name).output().expect("run alc");
    let r = json(&out);
    assert_eq!(out.status.code(), Some(0), "{r}");
    assert_eq!(r["result"], "strong", "{r}");
    // Plant time counts from the run's start: the lift-off, the settling and the stages.
    let s = r["simulated_s"].as_f64().unwrap();
    assert!(s > 0.5 && s < 30.0, "simulated_s {s}");
}

/// Issue 12's lease-lapse drill: the run is paused (SIGSTOP) for longer than the plant's
/// lease, the plant's watchdog ramps the shakers down and flags its blocks; after SIGCONT the
/// run ends as a failure naming the watchdog (exit code 4), never "strong".
#[test]
fn a_run_paused_past_its_lease_fails_naming_the_watchdog() {
    let name = unique("lapse");
    let _sim = start_sim(&name, "realtime");
    let run = run_on(&name)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start alc run");
    let pid = run.id().to_string();
    // Pause once the run commands the plant.
    wait_controlled(&name);
    std::thread::sleep(Duration::from_millis(1300));
    let signal = |sig: &str| {
        let ok = Command::new("kill")
            .args([sig, &pid])
            .status()
            .expect("kill")
            .success();
        assert!(ok, "kill {sig} {pid}");
    };
    signal("-STOP");
    std::thread::sleep(Duration::from_millis(800));
    signal("-CONT");
    let out = run.wait_with_output().unwrap();
    let r = json(&out);
    assert_ne!(r["result"], "strong", "{r}");
    assert_eq!(r["result"], "failure", "{r}");
    assert_eq!(out.status.code(), Some(4), "{r}");
    let reason = r["reason"].as_str().unwrap();
    assert!(reason.contains("watchdog"), "{reason}");
}

/// A test frequency that no run can settle in (`5e-324` rad/s) is refused before anything is
/// sent, at once: exit code 2, the plant's range in the message, and the plant still serves a
/// later run.
#[test]
fn a_subnormal_frequency_is_refused_promptly_and_the_plant_still_answers() {
    let name = unique("tiny");
    let _sim = start_sim(&name, "max");
    let t0 = Instant::now();
    let out = alc(&[
        "run",
        "--plant",
        &name,
        "--freq-rad-s",
        "5e-324",
        "--force-n",
        "350",
        "--json",
    ]);
    let took = t0.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("'5e-324 rad/s'") && stderr.contains("10 to 15708 rad/s"),
        "{stderr}"
    );
    // Generous for a loaded machine; the hang it guards against never returned.
    assert!(took < Duration::from_secs(20), "refused after {took:?}");
    let ok = run_on(&name).output().expect("run alc");
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(json(&ok)["result"], "strong");
}
