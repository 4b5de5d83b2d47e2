//! Shared helpers: profile paths and rig construction.

use std::path::PathBuf;
use std::sync::Arc;

use alc_sim::profile::{BearingConfig, ErrorModel, RigConfig};
use alc_sim::{RigModel, SimRig, Start};

pub fn profiles() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles")
}

pub fn rig_config() -> RigConfig {
    RigConfig::load(&profiles().join("rig/alctr-2017.toml")).expect("rig profile")
}

pub fn bearing(name: &str) -> BearingConfig {
    BearingConfig::load(&profiles().join(format!("bearings/{name}.toml"))).expect("bearing profile")
}

pub fn error_model() -> ErrorModel {
    ErrorModel::load(&profiles().join("errors/thesis-table2.toml")).expect("error profile")
}

pub fn model(bearing_name: &str) -> Arc<RigModel> {
    Arc::new(
        RigModel::new(rig_config(), bearing(bearing_name), Some(error_model())).expect("model"),
    )
}

pub fn rig(bearing_name: &str) -> SimRig {
    SimRig::new(model(bearing_name), "test", Start::Levitating).expect("rig")
}

/// The nine test frequencies of thesis Table 5, in rad/s.
pub const THESIS_FREQS: [f64; 9] = [
    120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
];

use alc_plant::{Command, CommandKind, Plant, SampleBlock};
use nalgebra::{Complex, Matrix3};
use std::time::Duration;

/// Sends a command and requires that it is accepted.
pub fn send(r: &mut (impl Plant + ?Sized), id: u64, kind: CommandKind) {
    let ack = r.command(Command { id, kind }).expect("command");
    assert!(ack.accepted, "{kind:?} refused: {}", ack.reason());
}

/// Runs `seconds` of blocks, discarding them.
pub fn run(r: &mut (impl Plant + ?Sized), seconds: f64) -> SampleBlock {
    let mut b = SampleBlock::empty();
    let n = (seconds * 100.0).round() as usize;
    for _ in 0..n {
        r.next_block(&mut b, Duration::ZERO).expect("block");
    }
    b
}

/// An independent least-squares fit of `a cos ωt + b sin ωt + c` over the channels picked by
/// `pick` for `seconds` of blocks; returns the phasors `a − j b` per channel.
pub fn fit<const N: usize>(
    r: &mut impl Plant,
    freq_rad_s: f64,
    seconds: f64,
    pick: impl Fn(&SampleBlock, usize) -> [f64; N],
) -> [Complex<f64>; N] {
    let mut b = SampleBlock::empty();
    let mut ata = Matrix3::<f64>::zeros();
    let mut aty = [nalgebra::Vector3::<f64>::zeros(); N];
    let n = (seconds * 100.0).round() as usize;
    for _ in 0..n {
        r.next_block(&mut b, Duration::ZERO).expect("block");
        for i in 0..alc_plant::BLOCK_LEN {
            let t = b.time_s(i);
            let v = nalgebra::Vector3::new((freq_rad_s * t).cos(), (freq_rad_s * t).sin(), 1.0);
            ata += v * v.transpose();
            let ys = pick(&b, i);
            for (k, y) in ys.iter().enumerate() {
                aty[k] += v * *y;
            }
        }
    }
    let inv = ata.try_inverse().expect("normal matrix");
    std::array::from_fn(|k| {
        let p = inv * aty[k];
        Complex::new(p[0], -p[1])
    })
}

/// A phasor `A e^{jφ}` from amplitude and phase in degrees.
pub fn phasor(amplitude: f64, phase_deg: f64) -> Complex<f64> {
    Complex::from_polar(amplitude, phase_deg.to_radians())
}
