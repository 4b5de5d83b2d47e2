//! A small deterministic plant: every sample is a closed-form function of its index and of the
//! commands in effect, so that two runs can be compared bit for bit.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use alc_plant::{
    Ack, BLOCK_LEN, Command, CommandKind, EXCITATION, Plant, PlantError, PlantInfo, PlantKind,
    PlantLimits, SampleBlock, ShakerSettings, StatusFlags,
};

/// Samples over which an all-stop ramps the shakers to zero (20 ms at 10 kHz).
pub const RAMP_SAMPLES: u64 = 200;

/// Every command the mock received, with its acknowledgement.
pub type CommandLog = Arc<Mutex<Vec<(Command, Ack)>>>;

pub struct MockPlant {
    info: PlantInfo,
    k: u64,
    seq: u64,
    levitating: bool,
    settings: ShakerSettings,
    last_command_id: u64,
    /// An all-stop in progress: its first sample and the excitation amplitude it ramps from.
    ramp: Option<(u64, f64)>,
    pub log: CommandLog,
}

impl MockPlant {
    pub fn new() -> Self {
        MockPlant {
            info: PlantInfo {
                name: "mock-rig".to_string(),
                kind: PlantKind::Sim,
                sample_rate_hz: 10_000.0,
                accelerometers: 1,
                has_truth: false,
                limits: PlantLimits {
                    shaker_force_n: 100.0,
                    coil_current_a: 5.0,
                    nominal_gap_m: 0.5e-3,
                    touchdown_gap_m: 0.1e-3,
                    accel_range_m_s2: 500.0,
                    housing_mass_kg: 12.5,
                    // The mock takes any frequency, 0 included.
                    freq_min_rad_s: 0.0,
                    freq_max_rad_s: 15_000.0,
                    static_min_n: 0.0,
                    static_max_n: 100.0,
                    design_preload_n: 25.0,
                },
            },
            k: 0,
            seq: 0,
            levitating: false,
            settings: ShakerSettings::default(),
            last_command_id: 0,
            ramp: None,
            log: Arc::new(Mutex::new(Vec::new())),
        }
    }

    /// The excitation amplitude in effect at sample `k`, in newtons.
    fn excitation_n(&self, k: u64) -> f64 {
        match self.ramp {
            Some((start, from)) => {
                let left = 1.0 - (k.saturating_sub(start)) as f64 / RAMP_SAMPLES as f64;
                from * left.max(0.0)
            }
            None => self.settings.excitation_amplitude_n,
        }
    }
}

impl Plant for MockPlant {
    fn describe(&self) -> &PlantInfo {
        &self.info
    }

    fn command(&mut self, command: Command) -> Result<Ack, PlantError> {
        let k = self.k;
        let mut accepted = true;
        match command.kind {
            CommandKind::Levitate { on } => self.levitating = on,
            CommandKind::SetFrequency { freq_rad_s } => self.settings.freq_rad_s = freq_rad_s,
            CommandKind::Excitation {
                amplitude_n,
                phase_deg,
                static_n,
            } => {
                self.ramp = None;
                self.settings.excitation_amplitude_n = amplitude_n;
                self.settings.excitation_phase_deg = phase_deg;
                self.settings.static_n = static_n;
            }
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => {
                self.settings.cancellation_amplitude_n = amplitude_n;
                self.settings.cancellation_phase_deg = phase_deg;
            }
            CommandKind::AllStop => {
                self.ramp = Some((k, self.excitation_n(k)));
                self.settings.excitation_amplitude_n = 0.0;
                self.settings.static_n = 0.0;
                self.settings.cancellation_amplitude_n = 0.0;
            }
            CommandKind::Heartbeat => {}
            CommandKind::ErrorSeed { .. } | CommandKind::ErrorValues { .. } => accepted = false,
            CommandKind::Reset => {
                self.k = 0;
                self.seq = 0;
                self.levitating = false;
                self.settings = ShakerSettings::default();
                self.ramp = None;
            }
        }
        let ack = if accepted {
            self.last_command_id = command.id;
            Ack::accepted(command.id, k)
        } else {
            Ack::refused(command.id, k, "the mock rig has no error model")
        };
        self.log.lock().unwrap().push((command, ack));
        Ok(ack)
    }

    fn next_block(&mut self, out: &mut SampleBlock, _timeout: Duration) -> Result<(), PlantError> {
        *out = SampleBlock::empty();
        let rate = self.info.sample_rate_hz;
        let h = &mut out.header;
        h.seq = self.seq;
        h.first_sample = self.k;
        h.sample_rate_hz = rate;
        h.last_command_id = self.last_command_id;
        h.settings = self.settings;
        if self.levitating {
            h.flags.set(StatusFlags::LEVITATING);
        }
        let s = self.settings;
        for i in 0..BLOCK_LEN {
            let k = self.k + i as u64;
            let t_s = k as f64 / rate;
            let f_n = self.excitation_n(k);
            let phase_rad = s.excitation_phase_deg.to_radians();
            out.accel_m_s2[0][i] = f_n * (s.freq_rad_s * t_s + phase_rad).cos() / 12.5;
            out.gap_m[0][i] = k as f64;
            out.shaker_force_n[EXCITATION][i] = f_n;
        }
        self.k += BLOCK_LEN as u64;
        self.seq += 1;
        Ok(())
    }
}

/// Whether two blocks are the same bit for bit (NaNs included).
pub fn same_bits(a: &SampleBlock, b: &SampleBlock) -> bool {
    let channels = |x: &SampleBlock| -> Vec<u64> {
        x.accel_m_s2
            .iter()
            .chain(&x.gap_m)
            .chain(&x.coil_current_a)
            .chain(&x.rel_disp_m)
            .chain(&x.shaker_force_n)
            .chain([&x.truth_bearing_force_n, &x.truth_housing_accel_m_s2])
            .flat_map(|c| c.iter().map(|v| v.to_bits()))
            .collect()
    };
    let (ha, hb) = (&a.header, &b.header);
    ha.protocol_version == hb.protocol_version
        && ha.flags == hb.flags
        && ha.seq == hb.seq
        && ha.first_sample == hb.first_sample
        && ha.sample_rate_hz.to_bits() == hb.sample_rate_hz.to_bits()
        && ha.last_command_id == hb.last_command_id
        && ha.settings == hb.settings
        && channels(a) == channels(b)
}
