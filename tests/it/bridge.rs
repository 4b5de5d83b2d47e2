//! The hardware chain on loopback (issue 7): `alc-sim --controller-udp` plays the rig's
//! real-time controller, `alc-bridge` serves it as a plant, `alc run --plant` drives it.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{Proc, alc, json, same_identification, sibling_bin, unique};

use alc_plant::PlantKind;
use alc_plant::ipc::list_plants;

fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// Starts an emulated controller and a bridge in front of it; returns them and the plant name.
fn chain(pace: &str, faults: &[&str]) -> (Proc, Proc, String) {
    let port = free_udp_port();
    let addr = format!("127.0.0.1:{port}");
    let name = unique(pace);
    let controller = Proc(
        Command::new(sibling_bin("alc-sim"))
            .args([
                "--name",
                &format!("{name}-ctl"),
                "--controller-udp",
                &addr,
                "--pace",
                pace,
                "--start",
                "levitating",
            ])
            .args(faults)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Give the controller a moment to bind, then start the bridge (it retries its HELLO).
    std::thread::sleep(Duration::from_millis(200));
    let bridge = Proc(
        Command::new(sibling_bin("alc-bridge"))
            .args(["--name", &name, "--controller", &addr])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let t0 = Instant::now();
    loop {
        let list = list_plants().unwrap_or_default();
        if let Some(p) = list.iter().find(|p| p.name == name) {
            assert_eq!(p.kind, PlantKind::Hardware);
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "bridge '{name}' did not appear"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    (controller, bridge, name)
}

#[test]
fn through_the_bridge_the_identification_equals_the_in_process_one() {
    let (_c, _b, name) = chain("max", &[]);
    let (r, _) = same_identification(&name, 1e-6);
    assert_eq!(r["blocks_after_gaps"], 0);
}

/// `alc run` on the chain with these controller faults, to its end: the JSON record and the exit
/// code.
fn run_with_faults(faults: &[&str]) -> (serde_json::Value, Option<i32>) {
    let (_c, _b, name) = chain("4", faults);
    let out = alc(&[
        "run",
        "--plant",
        &name,
        "--freq-rad-s",
        "650",
        "--force-n",
        "350",
        "--json",
    ]);
    (json(&out), out.status.code())
}

/// A window never spans lost blocks: at a block flagged `GAP_BEFORE` the window being summed
/// starts again. With 1 % of the datagrams lost (a block is 13 datagrams, so about 12 % of the
/// blocks) and 5 % reordered, whole windows still come through and the force is right.
#[test]
fn with_one_percent_loss_and_reordering_the_identification_completes_and_counts_gaps() {
    let (r, code) = run_with_faults(&["--drop-fraction", "0.01", "--reorder-fraction", "0.05"]);
    assert_eq!(code, Some(0), "{r}");
    assert_eq!(r["result"], "strong", "{r}");
    assert!(
        r["blocks_after_gaps"].as_u64().unwrap() > 0,
        "no gaps were counted: {r}"
    );
    let err = r["error"]["amplitude_pct"].as_f64().unwrap().abs();
    assert!(err < 0.1, "amplitude error {err} %");
}

/// With 5 % of the datagrams lost about half the blocks are: hardly a window of 11 blocks
/// arrives whole, so nothing is measured, and the run ends as a failure naming the link (exit
/// code 4), never as a result measured over lost samples.
#[test]
fn with_five_percent_loss_the_run_fails_naming_the_link() {
    let (r, code) = run_with_faults(&["--drop-fraction", "0.05", "--reorder-fraction", "0.05"]);
    assert_eq!(code, Some(4), "{r}");
    assert_eq!(r["result"], "failure", "{r}");
    let reason = r["reason"].as_str().unwrap();
    assert!(
        reason.ends_with("the link lost blocks in 200 consecutive windows"),
        "{reason}"
    );
    assert!(r["blocks_after_gaps"].as_u64().unwrap() > 100, "{r}");
}

/// Sends SIGTERM to `p` and waits for its end; returns its status and how long it took.
fn terminate(p: &mut Proc) -> (std::process::ExitStatus, Duration) {
    let pid = p.0.id().to_string();
    let t0 = Instant::now();
    let kill = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(kill.success());
    loop {
        if let Some(status) = p.0.try_wait().unwrap() {
            return (status, t0.elapsed());
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn sigterm_ends_bridge_and_emulator_cleanly_after_an_all_stop() {
    let (mut controller, mut bridge, name) = chain("realtime", &[]);
    // The bridge serves at the controller's real time, printed as a word.
    let out = alc(&["plants"]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let line = text.lines().find(|l| l.starts_with(&name)).unwrap();
    assert!(line.contains("pace realtime"), "{line}");
    let (status, took) = terminate(&mut bridge);
    assert!(status.success(), "{status:?}");
    // 0.5 s by design (one block wait, then a 200 ms all-stop); a loaded machine gets slack.
    assert!(took < Duration::from_millis(1500), "{took:?}");
    let (status, _) = terminate(&mut controller);
    assert!(status.success(), "the emulator ended {status:?} on SIGTERM");
}

#[test]
fn the_emulator_needs_no_name_and_refuses_an_open_key_file() {
    let dir = std::env::temp_dir().join(unique("key"));
    std::fs::create_dir_all(&dir).unwrap();
    let key = dir.join("rig.key");
    std::fs::write(&key, "000102030405060708090a0b0c0d0e0f\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let out = Command::new(sibling_bin("alc-sim"))
        .args(["--controller-udp", "127.0.0.1:0", "--key"])
        .arg(&key)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success());
    assert!(err.contains("rig.key") && err.contains("'0644'"), "{err}");
    // Without a key, not on an open interface.
    let out = Command::new(sibling_bin("alc-sim"))
        .args(["--controller-udp", "0.0.0.0:0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success());
    assert!(
        err.contains("loopback only") && !err.contains("--name"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
