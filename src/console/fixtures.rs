//! Test fixtures for the console's unit tests: keys, a plant description, block summaries and
//! a console connected to a live, levitating simulation.

use alc_plant::ipc::{Pace, PlantEntry};
use alc_plant::{PlantInfo, PlantKind, PlantLimits, ShakerSettings, StatusFlags};
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

use super::app::{App, Msg, update};
use super::form::Bearing;
use super::summary::{BlockSummary, EngineView};
use alc_engine::sequence::Stage;

/// A key press of this character.
pub fn key_msg(c: char) -> Msg {
    Msg::Key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE))
}

/// A key press of this key code.
pub fn code(c: KeyCode) -> Msg {
    Msg::Key(KeyEvent::new(c, KeyModifiers::NONE))
}

/// A simulated plant at 10 kHz with a 1000 N shaker and 8 A coils.
pub fn info() -> PlantInfo {
    PlantInfo {
        name: "sim-1".into(),
        kind: PlantKind::Sim,
        sample_rate_hz: 10_000.0,
        accelerometers: 1,
        has_truth: true,
        limits: PlantLimits {
            shaker_force_n: 1000.0,
            coil_current_a: 8.0,
            nominal_gap_m: 5e-4,
            touchdown_gap_m: 1.5e-4,
            accel_range_m_s2: 491.0,
            housing_mass_kg: 20.87,
            freq_min_rad_s: 10.0,
            freq_max_rad_s: 15_707.963_267_948_966,
            static_min_n: 0.0,
            static_max_n: 1000.0,
            design_preload_n: 175.0,
        },
    }
}

/// The summary of block `n`: gaps and currents near nominal, a 2 m/s² sinusoid at 650 rad/s.
pub fn summary(n: u64, levitating: bool) -> BlockSummary {
    let mut flags = StatusFlags::default();
    if levitating {
        flags.set(StatusFlags::LEVITATING);
    }
    flags.set(StatusFlags::TRUTH_VALID);
    BlockSummary {
        arrived_ms: n * 10,
        seq: n,
        first_sample: n * 100,
        sample_rate_hz: 10_000.0,
        flags,
        settings: ShakerSettings::default(),
        gap_m: [5e-4, 4.9e-4, 5.1e-4, 5e-4],
        gap_min_m: [4.9e-4, 4.8e-4, 5e-4, 4.9e-4],
        coil_a: [4.0, 3.0, 4.1, 2.9, 4.0, 3.0, 3.9, 3.1],
        coil_peak_a: [4.2, 3.2, 4.3, 3.0, 4.1, 3.1, 4.0, 3.2],
        accel_m_s2: (0..100)
            .map(|i| 2.0 * ((n * 100 + i) as f64 * 650.0 / 1e4).cos())
            .collect(),
        accel_peak_m_s2: 2.0,
        shaker_peak_n: 0.0,
        sync_accel_m_s2: Some(2.0),
        lease: true,
        dropped: 0,
    }
}

/// A console connected to a live, levitating sim.
pub fn live() -> App {
    let mut app = App::new();
    update(&mut app, Msg::Connecting("sim-1".into()));
    update(
        &mut app,
        Msg::Connected {
            info: info(),
            lease: true,
            sim_bearing: Some(Bearing::Soft),
        },
    );
    for n in 0..30 {
        update(&mut app, Msg::Block(Box::new(summary(n, true))));
    }
    app
}

/// A free simulated plant as the picker lists it.
pub fn entry(name: &str) -> PlantEntry {
    PlantEntry {
        name: name.into(),
        kind: PlantKind::Sim,
        sample_rate_hz: 1e4,
        pace: Pace::Realtime,
        controlled: false,
        pid: 1,
        about: None,
    }
}

/// The engine reports `stage` (holding or not) at the console's test point.
pub fn running(app: &mut App, stage: Stage, holding: bool) {
    let mut v = EngineView::idle(app.point, app.mode);
    v.stage = stage;
    v.holding = holding;
    update(app, Msg::Engine(Box::new(v)));
}
