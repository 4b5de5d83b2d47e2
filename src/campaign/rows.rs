//! The rows of `runs.csv`: one finished run each, written as one line with the `csv` crate.
//!
//! Format: a header line ([`header`]) and one line per run, comma separated, in the project's CSV
//! policy ([`crate::table`]). Floats are written with Rust's `{:?}` (shortest round-trip form,
//! e.g. `0.1`, `1e-5`, `350.0`), so a CSV read back gives the same bits and two CSVs of the same
//! runs compare byte for byte. An absent value (no true force on hardware) is an empty cell. The
//! `reason` cell has every `,`, `"`, CR and LF replaced by `;`, `'` and spaces, so that no cell
//! needs quoting and a row stays one line (a killed campaign is detected by its last line). The
//! `stage_accel_m_s2` cell holds the accelerometer phasor magnitude of every stage of the run,
//! `u=…;i=…;a=…` (u = uncontrolled, i = identify, a = adapt), in the order measured: enough for
//! the convergence figure without storing the stages as JSON. A stage measured at a reduced
//! excitation (a staged procedure's uncontrolled and identification stages, issue 16 item 5)
//! says so, its letter followed by `@` and the fraction: `u@0.085=0.70` is 0.70 m/s² measured at
//! 8.5 % of the run's excitation. Dimensionless values carry the
//! suffix `_frac` (a factor minus one, or a fraction); `run` counts from 0.
//!
//! The wall time of a run is deliberately not stored: it differs from run to run and would break
//! the bit-for-bit comparison of campaigns.

use std::cmp::Ordering;
use std::fmt;

use alc_plant::ErrorValues;

use alc_engine::record::{ResultClass, RunRecord, StageName, Uncertainty};

use crate::table::{finite_float, float, opt_float};

/// Why one line of `runs.csv` cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RowError {
    #[error("'{found}' columns where the header has '{expected}'")]
    Columns { found: usize, expected: usize },
    #[error("bearing and load must not be empty")]
    EmptyKey,
    #[error("{column} '{value}' is not a number")]
    Number { column: String, value: String },
    #[error("{column} '{value}' is not a whole number")]
    Whole { column: String, value: String },
    #[error("result '{value}' is not strong, weak or failure")]
    Result { value: String },
    #[error("{column} part '{part}' is not stage=value")]
    StagePart { column: String, part: String },
    #[error("{column} stage '{stage}' is not u, i or a")]
    Stage { column: String, stage: String },
    #[error("the line is not one CSV record")]
    Csv(#[source] csv::Error),
}

/// The coordinates of one run: bearing, load label, test frequency and run index.
#[derive(Debug, Clone, PartialEq)]
pub struct RunKey {
    pub bearing: String,
    /// `compensated` or a fixed amplitude in newtons, e.g. `350`.
    pub load: String,
    /// Test frequency, in rad/s.
    pub freq_rad_s: f64,
    /// Run index within the cell, from 0.
    pub run: u32,
}

impl RunKey {
    /// The canonical order: bearing, then load label (as text), then frequency, then run.
    pub fn canonical_cmp(&self, o: &RunKey) -> Ordering {
        self.bearing
            .cmp(&o.bearing)
            .then_with(|| self.load.cmp(&o.load))
            .then_with(|| self.freq_rad_s.total_cmp(&o.freq_rad_s))
            .then_with(|| self.run.cmp(&o.run))
    }

    /// A name usable as a file name: `bearing_load_freq_run`, e.g. `soft_350_650_7`.
    pub fn file_stem(&self) -> String {
        format!(
            "{}_{}_{}_{}",
            self.bearing, self.load, self.freq_rad_s, self.run
        )
    }

    /// Parses `bearing/load/freq_rad_s/run`, e.g. `soft/compensated/650/3`.
    pub fn parse(text: &str) -> Option<RunKey> {
        let parts: Vec<&str> = text.split('/').collect();
        if parts.len() != 4 || parts[0].is_empty() || parts[1].is_empty() {
            return None;
        }
        Some(RunKey {
            bearing: parts[0].to_string(),
            load: parts[1].to_string(),
            freq_rad_s: parts[2].parse().ok().filter(|f: &f64| f.is_finite())?,
            run: parts[3].parse().ok()?,
        })
    }

    /// Whether two keys name the same run (frequencies compared by bits).
    pub fn same(&self, o: &RunKey) -> bool {
        self.canonical_cmp(o) == Ordering::Equal
    }
}

impl fmt::Display for RunKey {
    /// `bearing/load/freq_rad_s/run`, the form [`RunKey::parse`] reads.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}/{}/{}/{}",
            self.bearing, self.load, self.freq_rad_s, self.run
        )
    }
}

/// One row of `runs.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    pub key: RunKey,
    /// The run's seed (of the error realization).
    pub seed: u64,
    /// Excitation amplitude, in newtons.
    pub excitation_n: f64,
    /// Excitation phase, in degrees.
    pub excitation_phase_deg: f64,
    /// Static preload, in newtons.
    pub static_n: f64,
    /// The error values drawn from the error model with `seed` (ideal when there is no model).
    pub errors: ErrorValues,
    pub attempts: u32,
    pub iterations: u32,
    pub result: ResultClass,
    /// The reason of the result, made safe for one CSV cell; empty when none.
    pub reason: String,
    pub identified_amplitude_n: f64,
    pub identified_phase_deg: f64,
    pub true_amplitude_n: Option<f64>,
    pub true_phase_deg: Option<f64>,
    /// Amplitude error, signed, in percent.
    pub amp_err_pct: Option<f64>,
    /// Phase error, signed, in (−180, 180] degrees.
    pub phase_err_deg: Option<f64>,
    pub stiffness_n_m: f64,
    pub damping_n_s_m: f64,
    /// Identified over true z stiffness minus one, in percent.
    pub stiffness_err_pct: f64,
    /// Identified over true z damping minus one, in percent.
    pub damping_err_pct: f64,
    pub residual_accel_m_s2: f64,
    pub residual_force_frac: f64,
    pub rel_disp_amplitude_m: f64,
    pub rel_disp_phase_deg: f64,
    /// Simulated time of the run, in seconds.
    pub simulated_s: f64,
    /// Accelerometer phasor magnitude of every stage, in m/s², with the stage and the fraction
    /// of the run's excitation it was measured at (1 but in a staged procedure).
    pub stages: Vec<(StageName, f64, f64)>,
    /// The run's 95 % half-widths (`RunRecord::uncertainty`); the last four columns.
    pub uncertainty: Uncertainty,
}

const PAIRS: [&str; 4] = ["a", "b", "c", "d"];

/// The header of `runs.csv`, as one line without its line end.
pub fn header() -> String {
    header_fields().join(",")
}

/// The column names of `runs.csv`, in order.
pub fn header_fields() -> Vec<String> {
    let mut h: Vec<String> = [
        "bearing",
        "load",
        "freq_rad_s",
        "run",
        "seed",
        "excitation_n",
        "excitation_phase_deg",
        "static_n",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for (prefix, suffix) in [
        ("gap_gain_err", "frac"),
        ("gap_offset", "m"),
        ("gap_tilt_alpha", "rad"),
        ("gap_tilt_beta", "rad"),
    ] {
        h.extend(PAIRS.iter().map(|p| format!("{prefix}_{p}_{suffix}")));
    }
    h.push("gap_noise_rms_m".into());
    for prefix in ["actuator_offset_x", "actuator_offset_y"] {
        h.extend(PAIRS.iter().map(|p| format!("{prefix}_{p}_m")));
    }
    for s in [
        "accel_gain_err_frac",
        "accel_phase_lag_deg",
        "accel_noise_rms_m_s2",
        "accel_crosstalk_x_frac",
        "accel_crosstalk_y_frac",
        "accel_tilt_alpha_rad",
        "accel_tilt_beta_rad",
        "rel_disp_gain_err_1_frac",
        "rel_disp_gain_err_2_frac",
        "rel_disp_noise_rms_m",
        "shaker_force_gain_err_excitation_frac",
        "shaker_force_gain_err_cancellation_frac",
        "noise_seed",
    ] {
        h.push(s.into());
    }
    // The sources added in issue 16, after Table 2's (`ErrorValues` declaration order).
    for s in [
        "load_cell_gain_err_excitation_frac",
        "load_cell_gain_err_cancellation_frac",
        "load_cell_phase_lag_excitation_deg",
        "load_cell_phase_lag_cancellation_deg",
        "amplifier_bandwidth_err_frac",
    ] {
        h.push(s.into());
    }
    h.extend(PAIRS.iter().map(|p| format!("actuator_offset_z_{p}_m")));
    h.push("gap_tilt_geometric".into());
    for s in [
        "attempts",
        "iterations",
        "result",
        "reason",
        "identified_amplitude_n",
        "identified_phase_deg",
        "true_amplitude_n",
        "true_phase_deg",
        "amp_err_pct",
        "phase_err_deg",
        "stiffness_n_m",
        "damping_n_s_m",
        "stiffness_err_pct",
        "damping_err_pct",
        "residual_accel_m_s2",
        "residual_force_frac",
        "rel_disp_amplitude_m",
        "rel_disp_phase_deg",
        "simulated_s",
        "stage_accel_m_s2",
        "u95_amplitude_pct",
        "u95_phase_deg",
        "u95_stiffness_pct",
        "u95_damping_pct",
    ] {
        h.push(s.into());
    }
    h
}

/// Makes a reason safe for one CSV cell.
pub fn sanitize(reason: &str) -> String {
    reason
        .chars()
        .map(|c| match c {
            ',' => ';',
            '"' => '\'',
            '\n' | '\r' => ' ',
            c => c,
        })
        .collect()
}

fn stage_letter(s: StageName) -> char {
    match s {
        StageName::Uncontrolled => 'u',
        StageName::Identify => 'i',
        StageName::Adapt => 'a',
    }
}

impl RunRow {
    /// Builds a row from a run's record; `kzz_n_m` and `czz_n_s_m` are the bearing's true z
    /// coefficients.
    #[allow(clippy::too_many_arguments)]
    pub fn from_record(
        key: RunKey,
        seed: u64,
        errors: ErrorValues,
        excitation_n: f64,
        excitation_phase_deg: f64,
        static_n: f64,
        record: &RunRecord,
        kzz_n_m: f64,
        czz_n_s_m: f64,
    ) -> RunRow {
        // Not measured: NaN in the row, an empty cell in the file.
        let none = |x: Option<f64>| x.unwrap_or(f64::NAN);
        let k = record.coefficients.map(|c| c.stiffness_n_m);
        let c = record.coefficients.map(|c| c.damping_n_s_m);
        RunRow {
            key,
            seed,
            excitation_n,
            excitation_phase_deg,
            static_n,
            errors,
            attempts: record.attempts,
            iterations: record.iterations,
            result: record.result,
            reason: record.reason.as_deref().map(sanitize).unwrap_or_default(),
            identified_amplitude_n: none(record.identified_force.map(|f| f.amplitude_n)),
            identified_phase_deg: none(record.identified_force.map(|f| f.phase_deg)),
            true_amplitude_n: record.true_force.map(|f| f.amplitude_n),
            true_phase_deg: record.true_force.map(|f| f.phase_deg),
            amp_err_pct: record.error.map(|e| e.amplitude_pct),
            phase_err_deg: record.error.map(|e| e.phase_deg),
            stiffness_n_m: none(k),
            damping_n_s_m: none(c),
            stiffness_err_pct: none(k.map(|k| 100.0 * (k / kzz_n_m - 1.0))),
            damping_err_pct: none(c.map(|c| 100.0 * (c / czz_n_s_m - 1.0))),
            residual_accel_m_s2: none(record.residual_accel_m_s2),
            residual_force_frac: none(record.residual_force_fraction),
            rel_disp_amplitude_m: none(record.relative_displacement.map(|x| x.amplitude_m)),
            rel_disp_phase_deg: none(record.relative_displacement.map(|x| x.phase_deg)),
            simulated_s: record.simulated_s,
            stages: record
                .stages
                .iter()
                .map(|s| (s.stage, s.x[0].hypot(s.x[1]), s.excitation_fraction))
                .collect(),
            uncertainty: record.uncertainty,
        }
    }

    /// The row as one CSV line, without the line end.
    pub fn to_line(&self) -> Result<String, csv::Error> {
        crate::table::csv_record(self.cells())
    }

    /// The row's cells, in header order.
    pub fn cells(&self) -> Vec<String> {
        let f = float;
        let o = opt_float;
        let e = &self.errors;
        let mut c: Vec<String> = vec![
            self.key.bearing.clone(),
            self.key.load.clone(),
            f(self.key.freq_rad_s),
            self.key.run.to_string(),
            self.seed.to_string(),
            f(self.excitation_n),
            f(self.excitation_phase_deg),
            f(self.static_n),
        ];
        for arr in [
            e.gap_gain,
            e.gap_offset_m,
            e.gap_tilt_alpha_rad,
            e.gap_tilt_beta_rad,
        ] {
            c.extend(arr.iter().map(|x| f(*x)));
        }
        c.push(f(e.gap_noise_rms_m));
        for arr in [e.actuator_offset_x_m, e.actuator_offset_y_m] {
            c.extend(arr.iter().map(|x| f(*x)));
        }
        for x in [
            e.accel_gain,
            e.accel_phase_lag_deg,
            e.accel_noise_rms_m_s2,
            e.accel_crosstalk_x,
            e.accel_crosstalk_y,
            e.accel_tilt_alpha_rad,
            e.accel_tilt_beta_rad,
            e.rel_disp_gain[0],
            e.rel_disp_gain[1],
            e.rel_disp_noise_rms_m,
            e.shaker_force_gain[0],
            e.shaker_force_gain[1],
        ] {
            c.push(f(x));
        }
        c.push(e.noise_seed.to_string());
        for x in e
            .load_cell_gain
            .iter()
            .chain(&e.load_cell_phase_lag_deg)
            .chain(&[e.amplifier_bandwidth_error])
            .chain(&e.actuator_offset_z_m)
            .chain(&[e.gap_tilt_geometric])
        {
            c.push(f(*x));
        }
        c.push(self.attempts.to_string());
        c.push(self.iterations.to_string());
        c.push(self.result.as_str().to_string());
        c.push(sanitize(&self.reason));
        // A value the run did not measure (NaN in the row) is an empty cell.
        let m = finite_float;
        for x in [self.identified_amplitude_n, self.identified_phase_deg] {
            c.push(m(x));
        }
        for x in [
            self.true_amplitude_n,
            self.true_phase_deg,
            self.amp_err_pct,
            self.phase_err_deg,
        ] {
            c.push(o(x));
        }
        for x in [
            self.stiffness_n_m,
            self.damping_n_s_m,
            self.stiffness_err_pct,
            self.damping_err_pct,
            self.residual_accel_m_s2,
            self.residual_force_frac,
            self.rel_disp_amplitude_m,
            self.rel_disp_phase_deg,
        ] {
            c.push(m(x));
        }
        c.push(f(self.simulated_s));
        c.push(
            self.stages
                .iter()
                .map(|(s, x, f)| {
                    if *f == 1.0 {
                        format!("{}={x:?}", stage_letter(*s))
                    } else {
                        format!("{}@{f:?}={x:?}", stage_letter(*s))
                    }
                })
                .collect::<Vec<_>>()
                .join(";"),
        );
        let u = &self.uncertainty;
        for x in [u.amplitude_pct, u.phase_deg, u.stiffness_pct, u.damping_pct] {
            c.push(o(x));
        }
        c
    }

    /// Parses one CSV line (without its line end); the error says which column and why.
    pub fn parse(line: &str) -> Result<RunRow, RowError> {
        let mut reader = crate::table::csv_reader()
            .has_headers(false)
            .from_reader(line.as_bytes());
        let record = reader
            .records()
            .next()
            .transpose()
            .map_err(RowError::Csv)?
            .unwrap_or_default();
        RunRow::from_fields(&record.iter().collect::<Vec<_>>())
    }

    /// Parses the cells of one row, in header order; the error says which column and why.
    pub fn from_fields(cells: &[&str]) -> Result<RunRow, RowError> {
        let names = header_fields();
        if cells.len() != names.len() {
            return Err(RowError::Columns {
                found: cells.len(),
                expected: names.len(),
            });
        }
        let mut it = cells.iter().zip(names.iter());
        let mut next = || it.next().map(|(c, n)| (*c, n.as_str())).unwrap_or(("", ""));
        let float = |(c, n): (&str, &str)| -> Result<f64, RowError> {
            c.parse::<f64>().map_err(|_| RowError::Number {
                column: n.to_string(),
                value: c.to_string(),
            })
        };
        let opt = |(c, n): (&str, &str)| -> Result<Option<f64>, RowError> {
            if c.is_empty() {
                Ok(None)
            } else {
                float((c, n)).map(Some)
            }
        };
        let whole = |c: &str, n: &str| RowError::Whole {
            column: n.to_string(),
            value: c.to_string(),
        };
        let int = |(c, n): (&str, &str)| -> Result<u64, RowError> {
            c.parse::<u64>().map_err(|_| whole(c, n))
        };
        let small = |(c, n): (&str, &str)| -> Result<u32, RowError> {
            c.parse::<u32>().map_err(|_| whole(c, n))
        };
        let bearing = next().0.to_string();
        let load = next().0.to_string();
        if bearing.is_empty() || load.is_empty() {
            return Err(RowError::EmptyKey);
        }
        let key = RunKey {
            bearing,
            load,
            freq_rad_s: float(next())?,
            run: small(next())?,
        };
        let seed = int(next())?;
        let excitation_n = float(next())?;
        let excitation_phase_deg = float(next())?;
        let static_n = float(next())?;
        let mut e = ErrorValues::default();
        for arr in [
            &mut e.gap_gain,
            &mut e.gap_offset_m,
            &mut e.gap_tilt_alpha_rad,
            &mut e.gap_tilt_beta_rad,
        ] {
            for x in arr.iter_mut() {
                *x = float(next())?;
            }
        }
        e.gap_noise_rms_m = float(next())?;
        for arr in [&mut e.actuator_offset_x_m, &mut e.actuator_offset_y_m] {
            for x in arr.iter_mut() {
                *x = float(next())?;
            }
        }
        for x in [
            &mut e.accel_gain,
            &mut e.accel_phase_lag_deg,
            &mut e.accel_noise_rms_m_s2,
            &mut e.accel_crosstalk_x,
            &mut e.accel_crosstalk_y,
            &mut e.accel_tilt_alpha_rad,
            &mut e.accel_tilt_beta_rad,
        ] {
            *x = float(next())?;
        }
        for x in e.rel_disp_gain.iter_mut() {
            *x = float(next())?;
        }
        e.rel_disp_noise_rms_m = float(next())?;
        for x in e.shaker_force_gain.iter_mut() {
            *x = float(next())?;
        }
        e.noise_seed = int(next())?;
        for x in e
            .load_cell_gain
            .iter_mut()
            .chain(&mut e.load_cell_phase_lag_deg)
        {
            *x = float(next())?;
        }
        e.amplifier_bandwidth_error = float(next())?;
        for x in e.actuator_offset_z_m.iter_mut() {
            *x = float(next())?;
        }
        e.gap_tilt_geometric = float(next())?;
        let attempts = small(next())?;
        let iterations = small(next())?;
        let result = match next() {
            ("strong", _) => ResultClass::Strong,
            ("weak", _) => ResultClass::Weak,
            ("failure", _) => ResultClass::Failure,
            (c, _) => {
                return Err(RowError::Result {
                    value: c.to_string(),
                });
            }
        };
        let reason = next().0.to_string();
        // An empty cell is a value the run did not measure (older files wrote NaN).
        let measured =
            |cell: (&str, &str)| -> Result<f64, RowError> { Ok(opt(cell)?.unwrap_or(f64::NAN)) };
        let identified_amplitude_n = measured(next())?;
        let identified_phase_deg = measured(next())?;
        let true_amplitude_n = opt(next())?;
        let true_phase_deg = opt(next())?;
        let amp_err_pct = opt(next())?;
        let phase_err_deg = opt(next())?;
        let mut v = [0.0; 9];
        for x in &mut v[..8] {
            *x = measured(next())?;
        }
        v[8] = float(next())?;
        let (cell, name) = next();
        let mut stages = Vec::new();
        for part in cell.split(';').filter(|p| !p.is_empty()) {
            let (s, x) = part.split_once('=').ok_or_else(|| RowError::StagePart {
                column: name.to_string(),
                part: part.to_string(),
            })?;
            let (s, fraction) = match s.split_once('@') {
                Some((s, f)) => (s, float((f, name))?),
                None => (s, 1.0),
            };
            let stage = match s {
                "u" => StageName::Uncontrolled,
                "i" => StageName::Identify,
                "a" => StageName::Adapt,
                _ => {
                    return Err(RowError::Stage {
                        column: name.to_string(),
                        stage: s.to_string(),
                    });
                }
            };
            stages.push((stage, float((x, name))?, fraction));
        }
        let uncertainty = Uncertainty {
            amplitude_pct: opt(next())?,
            phase_deg: opt(next())?,
            stiffness_pct: opt(next())?,
            damping_pct: opt(next())?,
        };
        Ok(RunRow {
            key,
            seed,
            excitation_n,
            excitation_phase_deg,
            static_n,
            errors: e,
            attempts,
            iterations,
            result,
            reason,
            identified_amplitude_n,
            identified_phase_deg,
            true_amplitude_n,
            true_phase_deg,
            amp_err_pct,
            phase_err_deg,
            stiffness_n_m: v[0],
            damping_n_s_m: v[1],
            stiffness_err_pct: v[2],
            damping_err_pct: v[3],
            residual_accel_m_s2: v[4],
            residual_force_frac: v[5],
            rel_disp_amplitude_m: v[6],
            rel_disp_phase_deg: v[7],
            simulated_s: v[8],
            stages,
            uncertainty,
        })
    }

    /// Whether the run aborted ("failure to identify", or stopped before identifying).
    pub fn aborted(&self) -> bool {
        self.attempts == 0 || self.reason.to_lowercase().contains("failure to identify")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row() -> RunRow {
        RunRow {
            key: RunKey {
                bearing: "soft".into(),
                load: "350".into(),
                freq_rad_s: 650.0,
                run: 7,
            },
            seed: u64::MAX - 3,
            excitation_n: 350.0,
            excitation_phase_deg: 0.0,
            static_n: 175.0,
            errors: ErrorValues {
                gap_gain: [1e-3, -2.5e-4, 0.1, 1.0 / 3.0],
                accel_phase_lag_deg: 1.234_567_890_123,
                noise_seed: 42,
                ..ErrorValues::default()
            },
            attempts: 2,
            iterations: 5,
            result: ResultClass::Weak,
            reason: "slow; converging".into(),
            identified_amplitude_n: 123.456,
            identified_phase_deg: -179.9,
            true_amplitude_n: Some(123.5),
            true_phase_deg: None,
            amp_err_pct: Some(-0.035_627),
            phase_err_deg: None,
            stiffness_n_m: 3.0e7,
            damping_n_s_m: 1500.0,
            stiffness_err_pct: 0.01,
            damping_err_pct: f64::NAN,
            residual_accel_m_s2: 1.5,
            residual_force_frac: 1e-4,
            rel_disp_amplitude_m: 5e-6,
            rel_disp_phase_deg: 12.0,
            simulated_s: 4.2,
            stages: vec![
                (StageName::Uncontrolled, 0.5, 0.05),
                (StageName::Identify, 0.4, 0.05),
                (StageName::Adapt, 0.01, 1.0),
            ],
            uncertainty: Uncertainty {
                amplitude_pct: Some(1.5e-3),
                phase_deg: Some(8.6e-4),
                stiffness_pct: Some(0.01),
                damping_pct: None,
            },
        }
    }

    #[test]
    fn a_row_round_trips_bit_for_bit() {
        let r = row();
        let line = r.to_line().unwrap();
        assert_eq!(line, r.cells().join(","), "no cell needs quoting");
        assert_eq!(line.split(',').count(), header().split(',').count());
        let back = RunRow::parse(&line).unwrap();
        assert_eq!(back.to_line().unwrap(), line);
        assert!(back.damping_err_pct.is_nan());
        assert_eq!(back.uncertainty, r.uncertainty);
        assert!(!line.contains("NaN"), "{line}");
        assert_eq!(back.errors.gap_gain[3].to_bits(), (1.0f64 / 3.0).to_bits());
        assert_eq!(back.true_phase_deg, None);
        assert_eq!(back.stages, r.stages);
        assert!(line.contains(",u@0.05=0.5;i@0.05=0.4;a=0.01,"), "{line}");
    }

    #[test]
    fn header_names_carry_units_and_a_bad_cell_is_named() {
        let h = header();
        assert!(h.contains("gap_offset_c_m,"));
        assert!(h.contains(",amp_err_pct,phase_err_deg,"));
        let line = row().to_line().unwrap().replacen("350.0", "x", 1);
        let e = RunRow::parse(&line).unwrap_err().to_string();
        assert!(e.contains("excitation_n 'x'"), "{e}");
        let e = RunRow::parse("a,b").unwrap_err();
        assert!(
            matches!(e, RowError::Columns { found: 2, expected } if expected == header_fields().len()),
            "{e}"
        );
    }

    #[test]
    fn keys_parse_print_and_sort() {
        let k = RunKey::parse("soft/compensated/650/3").unwrap();
        assert_eq!(k.to_string(), "soft/compensated/650/3");
        assert_eq!(k.file_stem(), "soft_compensated_650_3");
        assert!(RunKey::parse("soft/650/3").is_none());
        let k2 = RunKey {
            run: 10,
            ..k.clone()
        };
        assert_eq!(k.canonical_cmp(&k2), Ordering::Less);
        assert_eq!(sanitize("a,b\n\"c\""), "a;b 'c'");
    }
}
