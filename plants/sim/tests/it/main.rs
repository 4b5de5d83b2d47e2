//! Integration tests of the simulated rig (one binary, STYLE 18).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod accelerometer;
mod common;
mod error_sources;
mod numerics;
mod operating_point;
mod physics;
mod rig;
