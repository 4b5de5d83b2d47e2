//! Every command in the README runs as written (issue 17 item 2).
//!
//! [`COMMANDS`] lists each line of the README's `sh` blocks (its comment cut off) with how this
//! test runs it. The two cannot drift: a README line without an entry, or an entry whose line is
//! not in the README, fails [`every_readme_command_has_an_entry_and_every_entry_is_in_the_readme`].
//! The commands run through `bash -c`, in order, in one scratch directory, with the binaries
//! under test first on the PATH (what the tour's `export PATH=…` line does). An entry may
//! substitute text, and only for small sizes (a shard of 1/500 rather than 1/4, 0.2 s of bench)
//! and for names other runs on this machine must not share (plant names, the UDP port); nothing
//! else about a command changes. The build and test commands are this test's own build and
//! `.ci/run`; the console runs in a pseudo-terminal in `console.rs`, and the Slurm submission on
//! a one-node cluster in `tests/slurm/run.sh`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::unique;

/// How the test runs a README line.
enum How {
    /// Runs it to its end; it must exit with one of these codes (0, or for `alc run` with
    /// errors also 3, a weak result, which is a correct outcome of that command).
    Run(&'static [i32]),
    /// Starts each `&`-separated part as a process that runs until stopped (a plant, or the
    /// controller emulator a bridge talks to), and waits until `alc plants` lists the plants
    /// named (after substitution).
    Serve(&'static [&'static str]),
    /// Run elsewhere, which the text says.
    Elsewhere(&'static str),
}

/// One README line, the substitutions the test makes (`{unique:X}` in a replacement becomes a
/// name no other run uses, `{port}` a UDP port of this process), and how it runs.
struct Entry {
    readme: &'static str,
    subs: &'static [(&'static str, &'static str)],
    how: How,
}

const COMMANDS: &[Entry] = &[
    Entry {
        readme: "cargo build --release --workspace && ./target/release/alc console",
        subs: &[],
        how: How::Elsewhere(
            "the build is this test's own; tests/it/console.rs runs the console in a pty",
        ),
    },
    Entry {
        readme: "cargo test --release --workspace",
        subs: &[],
        how: How::Elsewhere("this test is part of it; .ci/run runs it"),
    },
    Entry {
        readme: "export PATH=\"$PWD/target/release:$PATH\"",
        subs: &[],
        how: How::Elsewhere("tests/it/readme.rs puts the binaries under test first on the PATH"),
    },
    Entry {
        readme: "alc check",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc simulate --bearing soft --freq-rad-s 650 --force-n 350 --seconds 1 --out sim/",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc run --bearing soft --freq-rad-s 650 --force-n 350 [--errors thesis-table2 --seed 3] [--json]",
        subs: &[("[", ""), ("]", "")],
        how: How::Run(&[0, 3]),
    },
    Entry {
        readme: "alc-sim --name rig1 --pace realtime",
        subs: &[("rig1", "{unique:rig1}"), ("realtime", "20")],
        how: How::Serve(&["{unique:rig1}"]),
    },
    Entry {
        readme: "alc plants",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc run --plant rig1 --freq-rad-s 650 --force-n 350",
        subs: &[("rig1", "{unique:rig1}")],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc campaign thesis --out camp/ [--threads 2] [--shard 1/4]",
        subs: &[("[", ""), ("]", ""), ("1/4", "1/500")],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc campaign thesis-notch --out campn/ --shard 1/4",
        subs: &[("1/4", "1/500")],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc campaign quick --out q1/ --shard 1/2; alc campaign quick --out q2/ --shard 2/2",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc campaign merge q1/ q2/ --out q/",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc report camp/",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc run --freq-rad-s 120 --force-n 50 --errors thesis-table2 --procedure thesis",
        subs: &[],
        how: How::Run(&[0, 3]),
    },
    Entry {
        readme: "alc campaign thesis-procedure --out campt/",
        subs: &[("campt/", "campt/ --shard 1/500")],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc report camp/ --thesis-procedure campt/",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc compensate --bearing soft --target-m 5e-6 --out comp.csv",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc design magnets; alc design stiffness --from-masses-kg 60,50 --stiffness-n-m 7e7 --to-masses-kg 22.319,20.870",
        subs: &[],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc bench [--ipc]",
        subs: &[
            ("[", ""),
            ("]", ""),
            ("alc bench", "alc bench --seconds 0.2"),
        ],
        how: How::Run(&[0]),
    },
    Entry {
        readme: "alc-sim --controller-udp 127.0.0.1:9000 & alc-bridge --name hw --controller 127.0.0.1:9000",
        subs: &[("hw", "{unique:hw}"), ("9000", "{port}")],
        how: How::Serve(&["{unique:hw}"]),
    },
    Entry {
        readme: "slurm/submit.sh profiles/campaigns/thesis.toml camp/ 16 --time=00:30:00",
        subs: &[],
        how: How::Elsewhere(
            "tests/slurm/run.sh submits the quick campaign with it on a one-node cluster",
        ),
    },
    Entry {
        readme: "alc budget real-rig --out budget/",
        subs: &[(
            "budget/",
            "budget/ --seeds 1 --freqs 650 --sources none,shaker-force-gain",
        )],
        how: How::Run(&[0]),
    },
];

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap()
}

/// The lines of the README's `sh` blocks, each without its `# comment`, blank lines left out.
fn sh_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with("```") {
            inside = !inside && t == "```sh";
            continue;
        }
        if inside {
            let cmd = t.split(" # ").next().unwrap_or("").trim();
            if !cmd.is_empty() && !cmd.starts_with('#') {
                out.push(cmd.to_string());
            }
        }
    }
    out
}

#[test]
fn every_readme_command_has_an_entry_and_every_entry_is_in_the_readme() {
    let lines = sh_lines(&readme());
    assert!(
        lines.len() >= 15,
        "too few README commands found: {lines:?}"
    );
    for l in &lines {
        assert!(
            COMMANDS.iter().any(|e| e.readme == l),
            "README command without an entry in tests/it/readme.rs: {l}"
        );
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for e in COMMANDS {
        assert!(
            lines.iter().any(|l| l == e.readme),
            "tests/it/readme.rs lists a command the README no longer has: {}",
            e.readme
        );
        // A command run elsewhere names the file that runs it, and that file exists.
        if let How::Elsewhere(why) = &e.how {
            let files: Vec<&str> = why
                .split(|c: char| c.is_whitespace() || c == ';' || c == ',')
                .filter(|w| w.contains('/') || w.starts_with(".ci"))
                .collect();
            assert!(
                !files.is_empty() && files.iter().all(|f| root.join(f).exists()),
                "`{}`: '{why}' must name the files that run it",
                e.readme
            );
        }
    }
}

/// The entry's line with its substitutions made.
fn substituted(e: &Entry, names: &mut Vec<(String, String)>, port: u16) -> String {
    let mut s = e.readme.to_string();
    for (from, to) in e.subs {
        s = s.replace(from, &expand(to, names, port));
    }
    s
}

/// `{unique:X}` → the one unique name for `X` in this run, `{port}` → `port`.
fn expand(text: &str, names: &mut Vec<(String, String)>, port: u16) -> String {
    if let Some(tag) = text
        .strip_prefix("{unique:")
        .and_then(|t| t.strip_suffix('}'))
    {
        if let Some((_, n)) = names.iter().find(|(t, _)| t == tag) {
            return n.clone();
        }
        let n = unique(tag);
        names.push((tag.to_string(), n.clone()));
        return n;
    }
    text.replace("{port}", &port.to_string())
}

fn bash(line: &str, dir: &Path, path: &str) -> Command {
    let mut c = Command::new("bash");
    c.arg("-c").arg(line).current_dir(dir).env("PATH", path);
    c
}

/// Kills and reaps the plant processes when the test ends, passed or not.
struct Servers(Vec<Child>);

impl Drop for Servers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn wait_for_plants(names: &[String], dir: &Path, path: &str) {
    let t0 = Instant::now();
    loop {
        let o = bash("alc plants", dir, path).output().unwrap();
        let listed = String::from_utf8_lossy(&o.stdout).to_string();
        if names.iter().all(|n| listed.contains(n.as_str())) {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "plants {names:?} not listed: {listed}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn show(o: &Output) -> String {
    format!(
        "rc {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn every_readme_command_runs_as_written() {
    let bin_dir = PathBuf::from(env!("CARGO_BIN_EXE_alc"))
        .parent()
        .unwrap()
        .to_path_buf();
    crate::common::sibling_bin("alc-sim");
    crate::common::sibling_bin("alc-bridge");
    let path = format!(
        "{}:{}",
        bin_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let dir = std::env::temp_dir().join(unique("readme"));
    std::fs::create_dir_all(&dir).unwrap();
    let port = 20_000 + (std::process::id() % 20_000) as u16;
    let mut names = Vec::new();
    let mut servers = Servers(Vec::new());
    for e in COMMANDS {
        let line = substituted(e, &mut names, port);
        match &e.how {
            How::Elsewhere(_) => {}
            How::Run(codes) => {
                let o = bash(&line, &dir, &path)
                    .stdin(Stdio::null())
                    .output()
                    .unwrap();
                let code = o.status.code().unwrap_or(-1);
                assert!(codes.contains(&code), "`{line}`: {}", show(&o));
            }
            How::Serve(plants) => {
                for part in line.split(" & ") {
                    let child = bash(&format!("exec {part}"), &dir, &path)
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .stderr(Stdio::null())
                        .spawn()
                        .unwrap();
                    servers.0.push(child);
                }
                let plants: Vec<String> =
                    plants.iter().map(|p| expand(p, &mut names, port)).collect();
                wait_for_plants(&plants, &dir, &path);
            }
        }
    }
    // What the commands wrote is there.
    for f in [
        "sim",
        "camp/runs.csv",
        "q/runs.csv",
        "comp.csv",
        "budget/budget.md",
    ] {
        assert!(
            dir.join(f).exists(),
            "'{f}' missing after the README's commands"
        );
    }
    drop(servers);
    let _ = std::fs::remove_dir_all(&dir);
}
