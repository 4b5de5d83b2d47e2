//! `alc-engine`: the Active Load Cell test engine.
//!
//! It measures synchronously (`measure`), identifies the influence of the cancellation shaker and
//! adapts it until the housing no longer moves at the test frequency (`adaptive`, thesis §4.5),
//! and runs the test sequence as a pure state machine (`sequence`, thesis §5.1.3) that a thin
//! driver (`run`) feeds from any `alc_plant::Plant`. `link` is the one place that sends a
//! command with its id and hands the acknowledgement back to the sequence; `record` is the run's
//! result as scripts and campaigns read it, and `uncertainty` its 95 % intervals
//! from the measured noise.
//!
//! What it deliberately is not: it knows no simulation, no transport, no terminal and no file
//! format, and it reads no clock (time is the plant's sample index; only the driver's `wall_s`
//! is measured, by the caller). Its dependencies are `alc-plant` (without iceoryx2), nalgebra,
//! serde and thiserror.

pub mod adaptive;
pub mod link;
pub mod measure;
pub mod record;
pub mod run;
pub mod sequence;
pub mod uncertainty;
