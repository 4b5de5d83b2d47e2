//! The invariants that ARCHITECTURE.md states and the crate graph alone does not enforce,
//! checked on the sources and at run time (issue 11, item 10).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::time::Duration;

use alc_plant::{Command, CommandKind, Plant, SampleBlock};
use alc_sim::{SimRig, Start};

/// Counts the allocations of the current thread, so that a test can see whether a loop
/// allocates while the other tests of this binary run on other threads.
struct CountingAlloc;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded to `System` unchanged; the counter is a const-initialized
// thread-local `Cell`, which neither allocates nor re-enters the allocator.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, which we pass on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with this layout (see `alloc`).
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocations() -> u64 {
    ALLOCATIONS.with(|n| n.get())
}

#[test]
fn the_simulation_step_loop_allocates_nothing() {
    let mut rig: SimRig = SimRig::new(
        crate::common::model("soft", true),
        "alloc",
        Start::Levitating,
    )
    .expect("rig");
    let commands = [
        CommandKind::ErrorSeed { seed: 5 },
        CommandKind::SetFrequency { freq_rad_s: 650.0 },
        CommandKind::Excitation {
            amplitude_n: 350.0,
            phase_deg: 0.0,
            static_n: 175.0,
        },
        CommandKind::Cancellation {
            amplitude_n: 300.0,
            phase_deg: 10.0,
        },
    ];
    for (id, kind) in commands.into_iter().enumerate() {
        let ack = rig
            .command(Command {
                id: id as u64 + 1,
                kind,
            })
            .expect("command");
        assert!(ack.accepted, "{}", ack.reason());
    }
    let mut block = SampleBlock::empty();
    rig.next_block(&mut block, Duration::ZERO).expect("block");
    let before = allocations();
    // One second of plant time: 10,000 steps with every controller, sensor and error source.
    for _ in 0..100 {
        rig.next_block(&mut block, Duration::ZERO).expect("block");
    }
    assert_eq!(allocations() - before, 0, "allocations in 100 blocks");
    // The counter itself sees an allocation.
    let v = std::hint::black_box(vec![0u8; 64]);
    assert!(
        allocations() > before,
        "the counting allocator counted nothing"
    );
    drop(v);
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, relative to the workspace root.
fn rust_files(dir: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut stack = vec![root().join(dir)];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read_dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p
                    .strip_prefix(root())
                    .expect("under root")
                    .to_string_lossy()
                    .into_owned();
                out.push((rel, std::fs::read_to_string(&p).expect("read")));
            }
        }
    }
    out
}

/// Code lines only, up to the unit tests (`#[cfg(test)]`, at the end of a file by convention):
/// doc and line comments do not count as naming a crate, and tests may build what they like.
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or_default();
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn only_the_seam_names_iceoryx2() {
    for dir in ["src", "engine", "plants/sim", "plants/bridge", "tests"] {
        for (path, text) in rust_files(Path::new(dir)) {
            if path == "tests/it/architecture.rs" {
                continue;
            }
            assert!(
                !code(&text).contains("iceoryx2"),
                "'{path}' names iceoryx2; only plants/api may"
            );
        }
    }
}

#[test]
fn only_the_console_names_ratatui_or_crossterm() {
    for dir in ["src", "engine", "plants"] {
        for (path, text) in rust_files(Path::new(dir)) {
            if path.starts_with("src/console/") {
                continue;
            }
            let text = code(&text);
            assert!(
                !text.contains("ratatui") && !text.contains("crossterm"),
                "'{path}' names ratatui or crossterm; only src/console may"
            );
        }
    }
}

#[test]
fn the_engine_and_the_physics_read_no_clock() {
    // The driver measures `wall_s` from an `Instant` its caller gives it (engine/src/run.rs),
    // and the plant process binaries and the benchmark pace and time themselves.
    let clock = [
        "Instant::now",
        "SystemTime",
        "thread::sleep",
        "UNIX_EPOCH",
        "clock_gettime",
    ];
    for dir in ["engine/src", "plants/sim/src"] {
        for (path, text) in rust_files(Path::new(dir)) {
            if path.contains("/bin/") || path.ends_with("bench.rs") {
                continue;
            }
            let text = code(&text);
            for c in clock {
                assert!(!text.contains(c), "'{path}' reads the clock ('{c}')");
            }
        }
    }
}

#[test]
fn the_engine_depends_on_the_seam_nalgebra_serde_and_thiserror_only() {
    let manifest = std::fs::read_to_string(root().join("engine/Cargo.toml")).expect("manifest");
    let doc: toml::Table = manifest.parse().expect("toml");
    let deps: Vec<&str> = doc["dependencies"]
        .as_table()
        .expect("[dependencies]")
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(deps, ["alc-plant", "nalgebra", "serde", "thiserror"]);
    let plant = &doc["dependencies"]["alc-plant"];
    assert!(
        plant.get("features").is_none(),
        "the engine takes alc-plant without its iceoryx2 feature"
    );
}

#[test]
fn campaigns_do_not_import_reports() {
    for (path, text) in rust_files(Path::new("src/campaign")) {
        let text = code(&text);
        assert!(
            !text.contains("crate::report") && !text.contains("alc::report"),
            "'{path}' imports the report; the CLI writes it after the campaign"
        );
    }
}

#[test]
fn every_command_is_numbered_by_the_command_link() {
    // A `Command { id, kind }` is built in one place of the engine and the tools; plants, the
    // transports and the recorders only pass commands on.
    for dir in ["src", "engine/src"] {
        for (path, text) in rust_files(Path::new(dir)) {
            if path == "engine/src/link.rs" {
                continue;
            }
            for line in code(&text).lines() {
                let builds = line.contains("Command {") && !line.contains("enum Command");
                assert!(
                    !builds,
                    "'{path}' builds a command itself ('{}'); send it through CommandLink",
                    line.trim()
                );
            }
        }
    }
}

/// `unsafe` only where an FFI call, a CPU feature or shared memory needs it, each file named
/// here: the AVX2 copies of the step loop, of its force-table lookup and of the synchronous
/// sums, the AVX-512 kernel of the noise's ChaCha8 stream, the benchmark's thread
/// clock, the recorder's `statvfs` and `SIGXFSZ`, and iceoryx2's `ZeroCopySend` of the
/// hand-checked `repr(C)` wire types.
#[test]
fn unsafe_code_is_confined_to_the_named_files() {
    let allowed = [
        "plants/sim/src/rig.rs",
        "plants/sim/src/magnet.rs",
        "plants/sim/src/chacha.rs",
        "engine/src/measure.rs",
        "plants/sim/src/bench.rs",
        "src/recording/recorder.rs",
        "src/recording/mod.rs",
        "plants/api/src/ipc/wire.rs",
    ];
    for dir in [
        "src",
        "engine/src",
        "plants/api/src",
        "plants/sim/src",
        "plants/bridge/src",
    ] {
        for (path, text) in rust_files(Path::new(dir)) {
            let uses = code(&text).contains("unsafe");
            assert!(
                !uses || allowed.contains(&path.as_str()),
                "'{path}' uses unsafe code"
            );
        }
    }
}
