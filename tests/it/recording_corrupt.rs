//! Corrupt recordings (issue 14 item 4): truncations at many offsets, every header field of
//! `samples.nc` and `events.nc` set to 0, to a huge value and to its neighbour's value, and
//! random bit flips in the headers with a fixed seed, each given to the export, the analysis
//! and the replay plant (the library functions behind `alc export`, `alc analyze` and
//! `alc-replay`; a few also through the binaries). Each must either refuse the file with a
//! message that names what is wrong (in quotes), or give the result of the intact recording
//! (or of its first part, for a file cut short): never panic, never read header bytes as data.

use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::time::Duration;

use alc::recording::{Analysis, Recorder, ReplayPlant, analyze, export_csv};
use alc_engine::measure::SyncWindow;
use alc_plant::{
    Ack, BLOCK_LEN, CANCELLATION, Command, CommandKind, EXCITATION, Plant, SampleBlock,
};

use crate::recording::{profiles, scratch, shared};

const FILES: [&str; 4] = ["samples.nc", "idle.nc", "events.nc", "meta.json"];

/// A small recording with one run of three stages: 60 blocks with the shakers on, commands
/// and their acknowledgements at samples 0, 2000 and 4000.
fn small_recording(dir: &Path) {
    let info = &shared().info;
    let mut rec = Recorder::create(dir, info, &profiles()).unwrap();
    let rate = info.sample_rate_hz;
    let w = 650.0;
    let mut id = 0;
    let mut send = |rec: &mut Recorder, kind: CommandKind, sample: u64, wall: f64| {
        id += 1;
        rec.record_command(&Command { id, kind }, wall);
        rec.record_ack(&Ack::accepted(id, sample), wall, true);
    };
    send(
        &mut rec,
        CommandKind::SetFrequency { freq_rad_s: w },
        0,
        1.0,
    );
    let exc = CommandKind::Excitation {
        amplitude_n: 100.0,
        phase_deg: 0.0,
        static_n: 0.0,
    };
    send(&mut rec, exc, 0, 1.0);
    for seq in 0..60u64 {
        let stage = seq / 20;
        let cancel = [0.0, 5.0, 3.0][stage as usize];
        if seq % 20 == 0 {
            let kind = CommandKind::Cancellation {
                amplitude_n: cancel,
                phase_deg: 10.0 * stage as f64,
            };
            send(
                &mut rec,
                kind,
                seq * BLOCK_LEN as u64,
                1.0 + seq as f64 * 0.01,
            );
        }
        let mut b = SampleBlock::empty();
        b.header.sample_rate_hz = rate;
        b.header.seq = seq;
        b.header.first_sample = seq * BLOCK_LEN as u64;
        b.header.settings.freq_rad_s = w;
        b.header.settings.excitation_amplitude_n = 100.0;
        b.header.settings.cancellation_amplitude_n = cancel;
        for i in 0..BLOCK_LEN {
            let t = b.time_s(i);
            let c = (w * t).cos();
            b.accel_m_s2[0][i] = (3.0 - stage as f64) * 0.1 * (w * t + 0.3).cos();
            b.shaker_force_n[EXCITATION][i] = 100.0 * c;
            b.shaker_force_n[CANCELLATION][i] = cancel * (w * t + 0.1).cos();
            b.rel_disp_m[0][i] = 1e-5 * (w * t - 0.2).cos();
            b.rel_disp_m[1][i] = 1.1e-5 * (w * t - 0.2).cos();
        }
        rec.record_block(&b, 1.0 + seq as f64 * 0.01);
    }
    rec.finish(&serde_json::json!({"synthetic": true}), 2.0)
        .unwrap();
}

/// The u32 fields of a NetCDF-3 classic header, as (offset, label).
fn header_fields(b: &[u8]) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut pos = 4;
    let u = |p: usize| u32::from_be_bytes([b[p], b[p + 1], b[p + 2], b[p + 3]]) as usize;
    let field = |out: &mut Vec<(usize, String)>, pos: &mut usize, label: String| {
        out.push((*pos, label));
        let v = u(*pos);
        *pos += 4;
        v
    };
    let pad = |n: usize| n.div_ceil(4) * 4;
    field(&mut out, &mut pos, "numrecs".into());
    field(&mut out, &mut pos, "dim tag".into());
    let ndims = field(&mut out, &mut pos, "ndims".into());
    for k in 0..ndims {
        let n = field(&mut out, &mut pos, format!("dim {k} name length"));
        pos += pad(n);
        field(&mut out, &mut pos, format!("dim {k} length"));
    }
    let attrs = |out: &mut Vec<(usize, String)>, pos: &mut usize, owner: &str| {
        field(out, pos, format!("{owner} attr tag"));
        let n = field(out, pos, format!("{owner} nattrs"));
        for k in 0..n {
            let len = field(out, pos, format!("{owner} attr {k} name length"));
            *pos += pad(len);
            let ty = field(out, pos, format!("{owner} attr {k} type"));
            let count = field(out, pos, format!("{owner} attr {k} count"));
            let size = match ty {
                1 | 2 => 1,
                3 => 2,
                4 | 5 => 4,
                _ => 8,
            };
            *pos += pad(count * size);
        }
    };
    attrs(&mut out, &mut pos, "global");
    field(&mut out, &mut pos, "var tag".into());
    let nvars = field(&mut out, &mut pos, "nvars".into());
    for k in 0..nvars {
        let n = field(&mut out, &mut pos, format!("var {k} name length"));
        pos += pad(n);
        let nd = field(&mut out, &mut pos, format!("var {k} ndims"));
        for d in 0..nd {
            field(&mut out, &mut pos, format!("var {k} dimid {d}"));
        }
        attrs(&mut out, &mut pos, &format!("var {k}"));
        field(&mut out, &mut pos, format!("var {k} type"));
        field(&mut out, &mut pos, format!("var {k} vsize"));
        field(&mut out, &mut pos, format!("var {k} begin"));
    }
    out
}

/// What a tool gave for a recording.
#[derive(Debug)]
enum Outcome<T> {
    Refused(String),
    Read(T),
}

/// The outputs of the three tools for the recording in `dir`.
struct Outputs {
    export: Outcome<Vec<String>>,
    analyze: Outcome<Analysis>,
    replay: Outcome<Vec<SampleBlock>>,
}

fn refused<T>(e: impl std::fmt::Display) -> Outcome<T> {
    Outcome::Refused(format!("{e:#}"))
}

fn run_tools(dir: &Path, out: &Path) -> Outputs {
    let _ = std::fs::remove_dir_all(out);
    let export = match export_csv(dir, out) {
        Ok(()) => Outcome::Read(
            ["samples.csv", "idle.csv", "events.csv"]
                .iter()
                .map(|f| std::fs::read_to_string(out.join(f)).unwrap())
                .collect(),
        ),
        Err(e) => refused(anyhow::Error::from(e)),
    };
    let analyze = match analyze(dir, SyncWindow::default()) {
        Ok(a) => Outcome::Read(a),
        Err(e) => refused(anyhow::Error::from(e)),
    };
    let replay = match ReplayPlant::open(dir) {
        Ok(mut p) => {
            let mut blocks = Vec::new();
            let mut b = SampleBlock::empty();
            while p.next_block(&mut b, Duration::ZERO).is_ok() {
                blocks.push(b);
            }
            Outcome::Read(blocks)
        }
        Err(e) => refused(anyhow::Error::from(e)),
    };
    Outputs {
        export,
        analyze,
        replay,
    }
}

/// Whether `got` is `full`, or its first lines (whole lines), header included.
fn is_prefix(got: &str, full: &str) -> bool {
    full.starts_with(got) && (got.is_empty() || got.ends_with('\n')) && got.contains('\n')
}

/// Whether an analysis is the intact one's, or that of a first part of it: every stage but
/// the last the same, the last the same or starting where the intact one's does.
fn same_or_first_part(got: &Analysis, full: &Analysis) -> bool {
    got.runs.len() <= full.runs.len()
        && got.runs.iter().zip(&full.runs).all(|(g, f)| {
            let n = g.stages.len();
            n >= 1
                && n <= f.stages.len()
                && g.stages[..n - 1] == f.stages[..n - 1]
                && (g.stages[n - 1] == f.stages[n - 1]
                    || g.stages[n - 1].start_sample == f.stages[n - 1].start_sample)
        })
}

/// Checks one corrupted recording's outputs against the intact ones; returns (refused, read)
/// counts, or why the outcome is wrong.
fn judge(got: &Outputs, full: &Outputs) -> Result<(u32, u32), String> {
    let (Outcome::Read(fe), Outcome::Read(fa), Outcome::Read(fr)) =
        (&full.export, &full.analyze, &full.replay)
    else {
        return Err("the intact recording is refused".into());
    };
    let mut counts = (0, 0);
    let mut clear = |why: &str| {
        counts.0 += 1;
        if why.contains('\'') && !why.contains("panicked") {
            Ok(())
        } else {
            Err(format!("unclear refusal: {why}"))
        }
    };
    match &got.export {
        Outcome::Refused(why) => clear(why)?,
        Outcome::Read(files) => {
            if !files.iter().zip(fe).all(|(g, f)| is_prefix(g, f)) {
                return Err("export read something the recording does not hold".into());
            }
            counts.1 += 1;
        }
    }
    match &got.analyze {
        Outcome::Refused(why) => clear(why)?,
        Outcome::Read(a) => {
            if !same_or_first_part(a, fa) {
                return Err(format!("analyze gave another result:\n{}", a.report()));
            }
            counts.1 += 1;
        }
    }
    match &got.replay {
        Outcome::Refused(why) => clear(why)?,
        Outcome::Read(blocks) => {
            if blocks.len() > fr.len() || !blocks.iter().zip(fr).all(|(a, b)| same_block(a, b)) {
                return Err("the replay yielded blocks the recording does not hold".into());
            }
            counts.1 += 1;
        }
    }
    Ok(counts)
}

/// Whether two blocks are the same bit for bit (NaN channels included).
fn same_block(a: &SampleBlock, b: &SampleBlock) -> bool {
    let bits = |x: &SampleBlock| {
        let mut v: Vec<u64> = Vec::new();
        for ch in x
            .accel_m_s2
            .iter()
            .chain(&x.gap_m)
            .chain(&x.coil_current_a)
            .chain(&x.rel_disp_m)
            .chain(&x.shaker_force_n)
            .chain([&x.truth_bearing_force_n, &x.truth_housing_accel_m_s2])
        {
            v.extend(ch.iter().map(|f| f.to_bits()));
        }
        v
    };
    a.header == b.header && bits(a) == bits(b)
}

/// One corruption: a file of the recording, changed.
struct Corruption {
    what: String,
    file: &'static str,
    bytes: Vec<u8>,
}

fn corruptions(intact: &Path) -> Vec<Corruption> {
    let mut out = Vec::new();
    for file in ["samples.nc", "events.nc", "idle.nc"] {
        let orig = std::fs::read(intact.join(file)).unwrap();
        let fields = header_fields(&orig);
        let header_len = fields.last().unwrap().0 + 4;
        // Truncations: through the header, and at record boundaries and inside records.
        let mut cuts: Vec<usize> = (0..header_len).step_by(101).collect();
        cuts.extend((header_len..orig.len()).step_by(orig.len() / 25 + 1));
        cuts.push(orig.len() - 1);
        for at in cuts {
            out.push(Corruption {
                what: format!("{file} cut at byte {at}"),
                file,
                bytes: orig[..at].to_vec(),
            });
        }
        // Every header field set to 0, to a huge value and to the previous field's value (in
        // idle.nc, whose header repeats one pattern per channel, every fifth field).
        let step = if file == "idle.nc" { 5 } else { 1 };
        for (k, (at, label)) in fields.iter().enumerate().step_by(step) {
            let neighbour = if k > 0 {
                orig[fields[k - 1].0..fields[k - 1].0 + 4].to_vec()
            } else {
                orig[0..4].to_vec()
            };
            for (how, v) in [
                ("0", vec![0u8; 4]),
                ("huge", vec![0x7f, 0xff, 0xff, 0xf0]),
                ("the neighbour's value", neighbour),
            ] {
                if orig[*at..at + 4] == v[..] {
                    continue;
                }
                let mut b = orig.clone();
                b[*at..at + 4].copy_from_slice(&v);
                out.push(Corruption {
                    what: format!("{file} {label} set to {how}"),
                    file,
                    bytes: b,
                });
            }
        }
        // Random bit flips in the header, with a fixed seed.
        let mut state = 0x2545_f491_4f6c_dd1d_u64 ^ orig.len() as u64;
        for _ in 0..60 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let at = (state % header_len as u64) as usize;
            let bit = (state >> 32) % 8;
            let mut b = orig.clone();
            b[at] ^= 1 << bit;
            out.push(Corruption {
                what: format!("{file} bit {bit} of byte {at} flipped"),
                file,
                bytes: b,
            });
        }
    }
    out
}

fn copy_recording(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for f in FILES.iter().chain(&["result.json"]) {
        let _ = std::fs::copy(from.join(f), to.join(f));
    }
}

#[test]
fn corrupt_recordings_are_refused_clearly_or_read_correctly() {
    let root = scratch("corrupt");
    let intact = root.join("intact");
    small_recording(&intact);
    let full = run_tools(&intact, &root.join("intact-csv"));
    let Outcome::Read(a) = &full.analyze else {
        panic!("the intact recording does not analyse");
    };
    assert_eq!(a.runs.len(), 1);
    assert_eq!(a.runs[0].stages.len(), 3, "{}", a.report());
    let work = root.join("work");
    let (mut refused, mut read, mut cases) = (0, 0, 0);
    let mut wrong = Vec::new();
    for c in corruptions(&intact) {
        copy_recording(&intact, &work);
        std::fs::write(work.join(c.file), &c.bytes).unwrap();
        let got = run_tools(&work, &root.join("work-csv"));
        cases += 1;
        match judge(&got, &full) {
            Ok((r, k)) => {
                refused += r;
                read += k;
            }
            Err(why) => wrong.push(format!("{}: {why}", c.what)),
        }
    }
    eprintln!(
        "corrupt recordings: {cases} corruptions, {} tool runs: {refused} refused, {read} read \
         correctly",
        3 * cases
    );
    assert!(cases >= 100, "only {cases} corruptions");
    assert!(refused > 0 && read > 0);
    assert!(
        wrong.is_empty(),
        "{} wrong:\n{}",
        wrong.len(),
        wrong.join("\n")
    );
}

#[test]
fn the_binaries_refuse_corrupt_recordings_with_a_message_and_no_panic() {
    let root = scratch("corrupt-bins");
    let intact = root.join("intact");
    small_recording(&intact);
    let orig = std::fs::read(intact.join("samples.nc")).unwrap();
    let fields = header_fields(&orig);
    let begin = fields
        .iter()
        .rev()
        .find(|(_, l)| l.ends_with("begin"))
        .unwrap()
        .0;
    type Corrupt = Box<dyn Fn(&mut Vec<u8>)>;
    let cases: [(&str, Corrupt); 4] = [
        ("cut in the header", Box::new(|b| b.truncate(200))),
        ("begin 0", Box::new(move |b| b[begin..begin + 4].fill(0))),
        (
            "begin huge",
            Box::new(move |b| b[begin..begin + 4].fill(0x7f)),
        ),
        ("bad magic", Box::new(|b| b[3] = 2)),
    ];
    let alc = PathBuf::from(env!("CARGO_BIN_EXE_alc"));
    let replay = PathBuf::from(env!("CARGO_BIN_EXE_alc-replay"));
    for (what, corrupt) in cases {
        let dir = root.join("work");
        copy_recording(&intact, &dir);
        let mut b = orig.clone();
        corrupt(&mut b);
        std::fs::write(dir.join("samples.nc"), b).unwrap();
        let runs = [
            Process::new(&alc)
                .arg("export")
                .arg("--csv")
                .arg(root.join("csv"))
                .arg(&dir)
                .output(),
            Process::new(&alc).arg("analyze").arg(&dir).output(),
            Process::new(&replay)
                .args(["--name", &crate::common::unique("corrupt")])
                .arg(&dir)
                .output(),
        ];
        for out in runs {
            let out = out.unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{what}: accepted\n{stderr}");
            assert_ne!(out.status.code(), Some(101), "{what}: panicked\n{stderr}");
            assert!(
                stderr.contains("error") && stderr.contains("samples.nc"),
                "{what}: {stderr}"
            );
        }
    }
    // A recording with no stage to analyse: alc analyze fails, naming why.
    let idle = root.join("idle");
    let mut rec = Recorder::create(&idle, &shared().info, &[]).unwrap();
    let mut b = SampleBlock::empty();
    for seq in 0..30 {
        b.header.seq = seq;
        b.header.first_sample = seq * BLOCK_LEN as u64;
        rec.record_block(&b, 1.0);
    }
    rec.close(2.0);
    let out = Process::new(&alc)
        .arg("analyze")
        .arg(&idle)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("holds no stage to analyze"), "{stderr}");
}
