//! `alc-sim`: the simulated Active Load Cell test rig (thesis §3–4, DESIGN §3).
//!
//! Two 6-DOF rigid bodies (rotor and housing) joined by the test bearing, the rotor on its rails
//! and the housing on its flexures, levitated by four magnet pairs under PID + notch control at
//! the sample rate, driven by two shakers, and read by sensors with the thesis's error model.
//! It implements `alc_plant::Plant` in-process; it knows nothing of the test engine, terminals or
//! inter-process transport.
//!
//! Map: [`profile`] (TOML in, validated configs out) · [`model`] (mechanics, exact
//! discretization, steppers) · [`magnet`] (circuit model, force table, design equations) ·
//! [`control`] (PID, notch, amplifier) · [`rejection`] (force-free rejection of the test
//! frequency) · [`sensors`] (readings and error draws) · [`normal`] (the noise's normal draws) ·
//! [`chacha`] (their ChaCha8 word stream) ·
//! [`equilibrium`] (static start) · [`stability`] (closed-loop poles, notch choice) ·
//! [`rig`] (the running rig).

pub mod bench;
pub mod chacha;
pub mod control;
pub mod equilibrium;
pub mod magnet;
pub mod model;
pub mod normal;
pub mod profile;
pub mod rejection;
pub mod rig;
pub mod sensors;
pub mod stability;

pub use rig::{RigModel, SimError, SimRig, Start, load_model, model_of};
