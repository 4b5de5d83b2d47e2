//! The pseudo-terminal harness of the console's end-to-end tests (`console`,
//! `console_results`): the real `alc console` in a pty read through a VT100 emulator
//! ([`Tui`]), plants the test starts itself ([`Sim`]), and the picker and screen helpers.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use portable_pty::{CommandBuilder, MasterPty, PtySize, native_pty_system};

pub const WAIT: Duration = Duration::from_secs(40);

pub fn alc_sim() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_BIN_EXE_alc")).with_file_name("alc-sim");
    assert!(
        p.exists(),
        "'{}' is missing: build it with `cargo build -p alc-sim --features bin`",
        p.display()
    );
    p
}

pub fn tmp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("alc-console-{}-{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// A console in a pseudo-terminal.
pub struct Tui {
    pub parser: Arc<Mutex<vt100::Parser>>,
    writer: Option<Box<dyn Write + Send>>,
    master: Option<Box<dyn MasterPty + Send>>,
    child: Box<dyn portable_pty::Child + Send + Sync>,
    hangup: Arc<AtomicBool>,
    reader: Option<thread::JoinHandle<()>>,
}

impl Tui {
    pub fn start(sim: &str, log: &PathBuf) -> Tui {
        Tui::spawn(Some(sim), log)
    }

    /// `sim`: the name of the console's own simulated rig (`ALC_CONSOLE_SPAWN_SIM`); `None`:
    /// the console as an operator starts it, with no plant named.
    pub fn spawn(sim: Option<&str>, log: &PathBuf) -> Tui {
        // The console records by default; keep its recordings out of the home folder.
        Tui::spawn_with(sim, log, &[], (30, 100))
    }

    /// As [`Tui::spawn`] with more arguments of `alc console` and a terminal of `(rows, cols)`.
    pub fn spawn_with(sim: Option<&str>, log: &PathBuf, args: &[&str], size: (u16, u16)) -> Tui {
        let recordings = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("console-recordings");
        Tui::spawn_in(sim, log, args, size, &recordings)
    }

    /// As [`Tui::spawn_with`], recording under `recordings`.
    pub fn spawn_in(
        sim: Option<&str>,
        log: &PathBuf,
        args: &[&str],
        (rows, cols): (u16, u16),
        recordings: &std::path::Path,
    ) -> Tui {
        let pair = native_pty_system()
            .openpty(PtySize {
                rows,
                cols,
                pixel_width: 0,
                pixel_height: 0,
            })
            .unwrap();
        let mut cmd = CommandBuilder::new(env!("CARGO_BIN_EXE_alc"));
        // In the package (the pty would start it in the home folder), as an operator would.
        cmd.cwd(env!("CARGO_MANIFEST_DIR"));
        cmd.arg("console");
        cmd.arg("--record-dir");
        cmd.arg(recordings.as_os_str());
        for a in args {
            cmd.arg(a);
        }
        cmd.env("TERM", "xterm-256color");
        match sim {
            Some(sim) => cmd.env("ALC_CONSOLE_SPAWN_SIM", sim),
            None => cmd.env_remove("ALC_CONSOLE_SPAWN_SIM"),
        }
        cmd.env("ALC_CONSOLE_SAFE_LOG", log);
        cmd.env_remove("NO_COLOR");
        let child = pair.slave.spawn_command(cmd).unwrap();
        drop(pair.slave);
        let parser = Arc::new(Mutex::new(vt100::Parser::new(
            std::num::NonZeroU16::new(rows).unwrap(),
            std::num::NonZeroU16::new(cols).unwrap(),
            0,
        )));
        let hangup = Arc::new(AtomicBool::new(false));
        let mut reader = pair.master.try_clone_reader().unwrap();
        let writer = pair.master.take_writer().unwrap();
        let p = Arc::clone(&parser);
        let h = Arc::clone(&hangup);
        let reader = thread::spawn(move || {
            let mut buf = [0u8; 8192];
            // The console redraws every frame while a plant is live, so a read returns often
            // and the hang-up flag is seen soon; then this last master fd closes.
            while !h.load(Ordering::SeqCst) {
                match reader.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => p.lock().unwrap().process(&buf[..n]),
                }
            }
        });
        Tui {
            parser,
            writer: Some(writer),
            master: Some(pair.master),
            child,
            hangup,
            reader: Some(reader),
        }
    }

    /// Presses `q` and waits for a successful exit (no run going on: nothing to confirm).
    pub fn quit(&mut self) {
        self.press("q");
        let (st, _) = self
            .wait_exit(Duration::from_secs(10))
            .expect("the console did not quit");
        assert!(st.success(), "exit status {st:?}");
    }

    pub fn screen(&self) -> String {
        self.parser.lock().unwrap().screen().contents()
    }

    pub fn wait_for(&self, what: &str) -> String {
        self.wait_until(what, |s| s.contains(what))
    }

    pub fn wait_until(&self, what: &str, pred: impl Fn(&str) -> bool) -> String {
        let deadline = Instant::now() + WAIT;
        loop {
            let s = self.screen();
            if pred(&s) {
                return s;
            }
            if Instant::now() > deadline {
                panic!("timed out waiting for {what:?}; the screen:\n{s}");
            }
            thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn press(&mut self, keys: &str) {
        let w = self.writer.as_mut().unwrap();
        w.write_all(keys.as_bytes()).unwrap();
        w.flush().unwrap();
        thread::sleep(Duration::from_millis(60));
    }

    pub fn pid(&self) -> u32 {
        self.child.process_id().unwrap()
    }

    /// Waits for the console to end; its exit status and how long it took.
    pub fn wait_exit(&mut self, limit: Duration) -> Option<(portable_pty::ExitStatus, Duration)> {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some((st, t0.elapsed()));
            }
            thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// Closes every master fd: the kernel hangs the terminal up (SIGHUP), as when SSH drops.
    pub fn hang_up(&mut self) {
        self.hangup.store(true, Ordering::SeqCst);
        drop(self.writer.take());
        drop(self.master.take());
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A plant the test starts itself.
pub struct Sim(pub Child);

impl Sim {
    pub fn start(name: &str) -> Sim {
        Sim(Command::new(alc_sim())
            .args([
                "--name",
                name,
                "--pace",
                "realtime",
                "--start",
                "levitating",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap())
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        thread::sleep(Duration::from_millis(200));
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig} {pid}");
}

/// The number after `label` on the screen line that holds it.
pub fn number_after(screen: &str, label: &str) -> f64 {
    let line = screen
        .lines()
        .find(|l| l.contains(label))
        .unwrap_or_else(|| panic!("no {label:?} on the screen:\n{screen}"));
    let rest = &line[line.find(label).unwrap() + label.len()..];
    rest.split_whitespace()
        .next()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no number after {label:?} in {line:?}"))
}

/// Picks `name` in the plant picker and confirms the switch.
pub fn switch_to(tui: &mut Tui, name: &str) {
    tui.press("p");
    // The name is on the screen before the listing (in the event log): wait for its row.
    let is_row = |l: &str| l.contains(name) && (l.contains("free") || l.contains("leased"));
    let s = tui.wait_until(&format!("a picker row for {name}"), |s| {
        s.lines().any(is_row)
    });
    let row = s
        .lines()
        .find(|l| is_row(l))
        .unwrap_or_else(|| panic!("no picker row for {name}:\n{s}"));
    let toks: Vec<&str> = row.split_whitespace().collect();
    let i = toks.iter().position(|t| *t == name).unwrap();
    let digit = toks[i - 1].trim_start_matches(['│', '>']);
    tui.press(digit);
    tui.wait_for("Switch to");
    tui.press("y");
    tui.wait_until(&format!("{name} live"), |s| {
        s.lines()
            .next()
            .is_some_and(|l| l.contains(name) && l.contains("● LIVE"))
    });
}
