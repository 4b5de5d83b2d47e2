//! `alc`: the Active Load Cell test engine and operator tools.
//!
//! The engine measures synchronously, identifies the influence of the cancellation shaker and
//! adapts it until the housing no longer moves at the test frequency (thesis §4.5, DESIGN §5).
//! Everything it knows of a rig comes through the `alc_plant::Plant` trait and the profiles.

pub mod budget;
pub mod campaign;
pub mod compensate;
pub mod console;
pub mod design;
pub mod in_process;
pub mod plot;
pub mod procedure;
pub mod recording;
pub mod report;
pub mod stats;
pub mod table;
