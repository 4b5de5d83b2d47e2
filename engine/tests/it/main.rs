//! Integration tests of the `alc-engine` package (one binary, STYLE 18). They run the engine
//! against a synthetic plant, never a rig.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod sequence;
mod synthetic;
