//! The one integration-test binary of `alc-bridge`: the codec, its fuzzing, and the protocol end
//! to end on loopback between the controller emulator (over a mock plant) and the `UdpPlant`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod attacks;
mod auth;
mod c_codec;
mod codec;
mod end_to_end;
mod faults;
mod fuzz;
mod mock;
mod raw;
