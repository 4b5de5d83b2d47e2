//! The protocol's facts about commands, written once: each kind's code, name and parameters.
//!
//! Every wire and file that carries a command writes its [`CommandCode`] and then the kind's
//! [`CommandParams`]: the shared-memory transport (`ipc`), the UDP controller protocol of
//! `alc-bridge` (PROTOCOL.md §4) and the session recordings' `events.nc`. None of them writes a
//! code or a parameter order of its own.

use crate::{CommandKind, ErrorValues};

/// The code of a command kind on every wire and in every file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum CommandCode {
    Levitate = 1,
    SetFrequency = 2,
    Excitation = 3,
    Cancellation = 4,
    AllStop = 5,
    Heartbeat = 6,
    ErrorSeed = 7,
    ErrorValues = 8,
    Reset = 9,
}

/// Most floats a command kind carries (besides the error values).
pub const MAX_FLOAT_PARAMS: usize = 3;

impl CommandCode {
    /// Every code, in order.
    pub const ALL: [CommandCode; 9] = [
        CommandCode::Levitate,
        CommandCode::SetFrequency,
        CommandCode::Excitation,
        CommandCode::Cancellation,
        CommandCode::AllStop,
        CommandCode::Heartbeat,
        CommandCode::ErrorSeed,
        CommandCode::ErrorValues,
        CommandCode::Reset,
    ];

    /// The number on the wire.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The kind of number `code`, if it is one.
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|c| u32::from(c.code()) == code)
    }

    /// The kind's name in files and logs (`set_frequency`).
    pub fn name(self) -> &'static str {
        match self {
            CommandCode::Levitate => "levitate",
            CommandCode::SetFrequency => "set_frequency",
            CommandCode::Excitation => "excitation",
            CommandCode::Cancellation => "cancellation",
            CommandCode::AllStop => "all_stop",
            CommandCode::Heartbeat => "heartbeat",
            CommandCode::ErrorSeed => "error_seed",
            CommandCode::ErrorValues => "error_values",
            CommandCode::Reset => "reset",
        }
    }

    /// The names (with units) of the kind's floats, in the order of [`CommandParams::floats`].
    pub fn float_params(self) -> &'static [&'static str] {
        match self {
            CommandCode::SetFrequency => &["freq_rad_s"],
            CommandCode::Excitation => &["amplitude_n", "phase_deg", "static_n"],
            CommandCode::Cancellation => &["amplitude_n", "phase_deg"],
            _ => &[],
        }
    }

    /// Whether the kind carries the flag [`CommandParams::on`] (`Levitate`).
    pub fn has_flag(self) -> bool {
        self == CommandCode::Levitate
    }

    /// Whether the kind carries [`CommandParams::seed`] (`ErrorSeed`).
    pub fn has_seed(self) -> bool {
        self == CommandCode::ErrorSeed
    }

    /// Whether the kind carries [`CommandParams::error_values`] (`ErrorValues`).
    pub fn has_error_values(self) -> bool {
        self == CommandCode::ErrorValues
    }
}

/// A command's parameters, flat, as wires and files carry them. What the kind does not carry
/// (see the [`CommandCode`] methods) is zero.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CommandParams {
    /// `Levitate`: on or off.
    pub on: bool,
    /// The kind's floats in the order of its fields, named by [`CommandCode::float_params`];
    /// the rest zero.
    pub floats: [f64; MAX_FLOAT_PARAMS],
    /// `ErrorSeed`: the seed.
    pub seed: u64,
    /// `ErrorValues`: the values.
    pub error_values: ErrorValues,
}

impl CommandParams {
    /// The float named `name` (see [`CommandCode::float_params`]) of a command of kind `code`.
    pub fn float(&self, code: CommandCode, name: &str) -> Option<f64> {
        code.float_params()
            .iter()
            .position(|p| *p == name)
            .map(|i| self.floats[i])
    }
}

impl CommandKind {
    /// The kind's code.
    pub fn code(&self) -> CommandCode {
        match self {
            CommandKind::Levitate { .. } => CommandCode::Levitate,
            CommandKind::SetFrequency { .. } => CommandCode::SetFrequency,
            CommandKind::Excitation { .. } => CommandCode::Excitation,
            CommandKind::Cancellation { .. } => CommandCode::Cancellation,
            CommandKind::AllStop => CommandCode::AllStop,
            CommandKind::Heartbeat => CommandCode::Heartbeat,
            CommandKind::ErrorSeed { .. } => CommandCode::ErrorSeed,
            CommandKind::ErrorValues { .. } => CommandCode::ErrorValues,
            CommandKind::Reset => CommandCode::Reset,
        }
    }

    /// The kind's parameters, flat.
    pub fn params(&self) -> CommandParams {
        let mut p = CommandParams::default();
        match *self {
            CommandKind::Levitate { on } => p.on = on,
            CommandKind::SetFrequency { freq_rad_s } => p.floats[0] = freq_rad_s,
            CommandKind::Excitation {
                amplitude_n,
                phase_deg,
                static_n,
            } => p.floats = [amplitude_n, phase_deg, static_n],
            CommandKind::Cancellation {
                amplitude_n,
                phase_deg,
            } => p.floats = [amplitude_n, phase_deg, 0.0],
            CommandKind::ErrorSeed { seed } => p.seed = seed,
            CommandKind::ErrorValues { values } => p.error_values = values,
            CommandKind::AllStop | CommandKind::Heartbeat | CommandKind::Reset => {}
        }
        p
    }

    /// The command of kind `code` with parameters `p` (what the kind does not carry is ignored).
    pub fn from_params(code: CommandCode, p: &CommandParams) -> Self {
        let [a, b, c] = p.floats;
        match code {
            CommandCode::Levitate => CommandKind::Levitate { on: p.on },
            CommandCode::SetFrequency => CommandKind::SetFrequency { freq_rad_s: a },
            CommandCode::Excitation => CommandKind::Excitation {
                amplitude_n: a,
                phase_deg: b,
                static_n: c,
            },
            CommandCode::Cancellation => CommandKind::Cancellation {
                amplitude_n: a,
                phase_deg: b,
            },
            CommandCode::AllStop => CommandKind::AllStop,
            CommandCode::Heartbeat => CommandKind::Heartbeat,
            CommandCode::ErrorSeed => CommandKind::ErrorSeed { seed: p.seed },
            CommandCode::ErrorValues => CommandKind::ErrorValues {
                values: p.error_values,
            },
            CommandCode::Reset => CommandKind::Reset,
        }
    }
}

/// One command of every kind, for the tests of every wire and file that carries commands.
pub fn every_command_kind() -> Vec<CommandKind> {
    vec![
        CommandKind::Levitate { on: true },
        CommandKind::Levitate { on: false },
        CommandKind::SetFrequency { freq_rad_s: 314.0 },
        CommandKind::Excitation {
            amplitude_n: 10.0,
            phase_deg: -30.0,
            static_n: 5.0,
        },
        CommandKind::Cancellation {
            amplitude_n: 2.0,
            phase_deg: 90.0,
        },
        CommandKind::AllStop,
        CommandKind::Heartbeat,
        CommandKind::ErrorSeed { seed: u64::MAX - 3 },
        CommandKind::ErrorValues {
            values: ErrorValues {
                accel_gain: 0.01,
                gap_offset_m: [1e-6, -2e-6, 3e-6, -4e-6],
                noise_seed: 7,
                ..ErrorValues::default()
            },
        },
        CommandKind::Reset,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_those_of_the_protocol_and_round_trip() {
        let numbers: Vec<u8> = CommandCode::ALL.iter().map(|c| c.code()).collect();
        assert_eq!(numbers, (1..=9).collect::<Vec<u8>>());
        for c in CommandCode::ALL {
            assert_eq!(CommandCode::from_code(u32::from(c.code())), Some(c));
        }
        assert_eq!(CommandCode::from_code(0), None);
        assert_eq!(CommandCode::from_code(10), None);
        assert_eq!(CommandCode::from_code(257), None);
        assert_eq!(CommandCode::SetFrequency.name(), "set_frequency");
    }

    #[test]
    fn every_kind_round_trips_through_its_params() {
        let kinds = every_command_kind();
        let codes: std::collections::BTreeSet<CommandCode> =
            kinds.iter().map(CommandKind::code).collect();
        assert_eq!(codes.len(), CommandCode::ALL.len(), "one of every kind");
        for kind in kinds {
            let code = kind.code();
            let p = kind.params();
            assert_eq!(CommandKind::from_params(code, &p), kind);
            // What the kind does not carry is zero.
            for f in &p.floats[code.float_params().len()..] {
                assert_eq!(*f, 0.0, "{kind:?}");
            }
            assert!(code.has_flag() || !p.on, "{kind:?}");
            assert!(code.has_seed() || p.seed == 0, "{kind:?}");
        }
        let exc = CommandKind::Excitation {
            amplitude_n: 1.0,
            phase_deg: 2.0,
            static_n: 3.0,
        };
        assert_eq!(
            exc.params().float(CommandCode::Excitation, "static_n"),
            Some(3.0)
        );
        assert_eq!(
            exc.params().float(CommandCode::Excitation, "freq_rad_s"),
            None
        );
    }
}
