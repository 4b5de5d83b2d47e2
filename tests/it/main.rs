//! Integration tests of the `alc` package (one binary, STYLE 18).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod architecture;
mod bridge;
mod budget;
mod campaign;
mod cli;
mod common;
mod console;
mod console_pty;
mod console_results;
mod console_trust;
mod engine;
mod error_sources;
mod ipc;
mod readme;
mod recording;
mod recording_corrupt;
mod recording_limits;
