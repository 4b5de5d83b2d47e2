//! The levitation magnets: a magnetic-circuit force model, the gap × current force table the
//! simulation interpolates, and the actuator design equations.
//!
//! What it is:
//! - [`MagnetCircuit`], the force of one horseshoe actuator from a magnetic-circuit model. The
//!   linear flux density `B_lin = μ0 N i / (2 g)` is softened so that it saturates smoothly at
//!   `B_sat`, and the force is `F = ε B² A / μ0`. Below saturation this is thesis eq. 3.1,
//!   `F = ε μ0 N² A i² / (4 g²)`.
//! - [`ForceTable`], the 2-D table `F(gap, current)` on a uniform grid with bilinear interpolation
//!   (thesis 4.4.2). It is generated from a [`MagnetCircuit`] or loaded from CSV, so that a user
//!   with a finite-element solver (FEMM) can bring their own. Inputs outside the table are
//!   clamped to its edge and flagged, never extrapolated silently.
//! - The design equations of thesis 3.3.2: the loads on the actuators (eq. 3.3–3.4), the minimum
//!   pole area (eq. 3.5), the bias currents of a pair for a number of turns (eq. 3.6), and the
//!   margin to saturation at the maximum load.
//!
//! What it is not: it knows nothing of the pairs' geometry on the housing, of the levitation
//! controller, of the amplifier's current limit, or of profiles. It does no I/O except
//! [`ForceTable::from_csv_file`]. It does not model eddy currents, hysteresis or the coil's
//! inductance; the force is a static function of gap and current.
//!
//! Conventions: SI units throughout, the vacuum permeability is [`MU0_H_M`], and "pole area" is
//! the area of one pole face of the horseshoe. The flux crosses two gaps in series (hence the
//! `2 g`), and the two pole faces each pull with `B² A / (2 μ0)`, hence `F = B² A / μ0`.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Vacuum permeability μ0, in henries per metre.
///
/// This is the pre-2019 defined value 4π × 10⁻⁷ H/m, which the thesis uses. The SI 2019 measured
/// value differs from it by about 1e-10 relative, far below every other uncertainty here.
pub const MU0_H_M: f64 = 4.0 * PI * 1e-7;

/// Default exponent `p` of the saturation softening in [`MagnetCircuit`].
///
/// With `p = 6` and `B_sat = 1.5 T`, a circuit whose linear flux density is 0.8 T (the top
/// actuator at its bias in the starting design) gives `B / B_lin = 0.9962`, within 0.5 % of
/// linear, so the force is 0.77 % below eq. 3.1. The incremental slope `dB / dB_lin` is then
/// 2.6 % below linear, which lowers the current gain and the negative stiffness by about as much.
/// At high current `B` tends to `B_sat` from below. A larger `p` gives a sharper knee.
pub const DEFAULT_SATURATION_SHARPNESS: f64 = 6.0;

/// Default ratio `r = i1 / i2` of the bottom to the top bias current of a pair, for eq. 3.6.
pub const DEFAULT_BIAS_RATIO: f64 = 0.5;

/// The first cell of a force table's CSV header, which names the units of both axes.
pub const CSV_CORNER: &str = "gap_m\\current_a";

/// Relative tolerance, on the grid spacing, within which a CSV axis counts as uniform.
const UNIFORM_TOLERANCE: f64 = 1e-9;

/// What can go wrong when building a force table or evaluating a design.
#[derive(Debug, thiserror::Error)]
pub enum MagnetError {
    /// The force-table file could not be read.
    #[error("cannot read force table {}", path.display())]
    Io {
        /// The file that was asked for.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// The force-table CSV is malformed or holds a non-physical value.
    #[error("force table {}, line {line}: {reason}", path.display())]
    Csv {
        /// The file, as given by the caller, for the message.
        path: PathBuf,
        /// The 1-based line number of the offending line.
        line: usize,
        /// What is wrong, with the bad value in single quotes.
        reason: String,
    },
    /// A model or design parameter is out of its allowed range.
    #[error("magnet parameter {key} = '{value}': {reason}")]
    Parameter {
        /// The parameter's name, with its unit suffix.
        key: &'static str,
        /// The value that was given.
        value: String,
        /// The allowed range.
        reason: String,
    },
}

/// Returns a parameter error unless `ok` holds.
fn require(key: &'static str, value: f64, ok: bool, reason: &str) -> Result<(), MagnetError> {
    if ok {
        Ok(())
    } else {
        Err(MagnetError::Parameter {
            key,
            value: value.to_string(),
            reason: reason.to_string(),
        })
    }
}

/// Returns a parameter error unless `value` is finite and strictly positive.
fn require_positive(key: &'static str, value: f64) -> Result<(), MagnetError> {
    require(
        key,
        value,
        value.is_finite() && value > 0.0,
        "must be finite and greater than 0",
    )
}

/// Returns a parameter error unless `value` is finite and not negative.
fn require_non_negative(key: &'static str, value: f64) -> Result<(), MagnetError> {
    require(
        key,
        value,
        value.is_finite() && value >= 0.0,
        "must be finite and at least 0",
    )
}

/// Returns a parameter error unless a grid has at least two points along an axis.
fn require_grid_points(key: &'static str, n: usize) -> Result<(), MagnetError> {
    if n >= 2 {
        Ok(())
    } else {
        Err(MagnetError::Parameter {
            key,
            value: n.to_string(),
            reason: "must be at least 2".to_string(),
        })
    }
}

/// The `k`-th of `n` evenly spaced values from `min` to `max`; the last one is `max` exactly, so
/// that a table written to CSV and read back has bit-identical axes.
fn axis_value(min: f64, max: f64, n: usize, k: usize) -> f64 {
    if k + 1 == n {
        max
    } else {
        min + (max - min) * (k as f64) / ((n - 1) as f64)
    }
}

/// The magnetic-circuit model of one horseshoe actuator (thesis eq. 3.1, with saturation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetCircuit {
    /// Number of turns of the coil, `N`. It is a float because the design sweeps treat it as
    /// continuous.
    pub turns: f64,
    /// Area of one pole face, `A`, in square metres.
    pub pole_area_m2: f64,
    /// Fringing and leakage coefficient `ε` of eq. 3.1, dimensionless, usually at most 1.
    pub fringing: f64,
    /// Saturation flux density of the core, `B_sat`, in teslas.
    pub saturation_t: f64,
    /// Exponent `p` of the saturation softening, dimensionless; see
    /// [`DEFAULT_SATURATION_SHARPNESS`].
    pub saturation_sharpness: f64,
}

impl MagnetCircuit {
    /// The starting numbers of DESIGN.md §3: N = 200, pole area 4 cm², ε = 1, B_sat = 1.5 T and
    /// the default sharpness.
    pub fn starting_design() -> Self {
        Self {
            turns: 200.0,
            pole_area_m2: 4e-4,
            fringing: 1.0,
            saturation_t: 1.5,
            saturation_sharpness: DEFAULT_SATURATION_SHARPNESS,
        }
    }

    /// Checks that every parameter is finite and positive.
    pub fn validate(&self) -> Result<(), MagnetError> {
        require_positive("turns", self.turns)?;
        require_positive("pole_area_m2", self.pole_area_m2)?;
        require_positive("fringing", self.fringing)?;
        require_positive("saturation_t", self.saturation_t)?;
        require_positive("saturation_sharpness", self.saturation_sharpness)
    }

    /// The unsaturated flux density `B_lin = μ0 N i / (2 g)` in the gap, in teslas.
    ///
    /// The current is in amperes; a negative or NaN current counts as 0 because the coils are
    /// unipolar. The gap is in metres; a gap at or below 0 (or NaN) counts as closed, which gives
    /// an infinite linear flux density for any positive current.
    pub fn linear_flux_density_t(&self, gap_m: f64, current_a: f64) -> f64 {
        // `f64::max` returns the other operand when one is NaN, which maps NaN to the bound.
        let current_a = current_a.max(0.0);
        let gap_m = gap_m.max(0.0);
        if current_a == 0.0 {
            return 0.0;
        }
        MU0_H_M * self.turns * current_a / (2.0 * gap_m)
    }

    /// The flux density in the gap, in teslas, softened to saturate smoothly:
    /// `B = B_lin / (1 + (B_lin / B_sat)^p)^(1/p)`.
    ///
    /// It is linear for small `B_lin` and tends to `B_sat` from below as the current grows or the
    /// gap closes. Arguments as in [`Self::linear_flux_density_t`].
    pub fn flux_density_t(&self, gap_m: f64, current_a: f64) -> f64 {
        let b_lin_t = self.linear_flux_density_t(gap_m, current_a);
        let p = self.saturation_sharpness;
        let x = b_lin_t / self.saturation_t;
        // The two forms are the same function; the second avoids overflowing `x^p` when the
        // linear flux density is large or infinite.
        if x <= 1.0 {
            b_lin_t * (1.0 + x.powf(p)).powf(-1.0 / p)
        } else {
            self.saturation_t * (1.0 + x.powf(-p)).powf(-1.0 / p)
        }
    }

    /// The attractive force of the actuator, `F = ε B² A / μ0`, in newtons.
    ///
    /// Below saturation this is thesis eq. 3.1, `F = ε μ0 N² A i² / (4 g²)`. At high current it
    /// tends to `ε B_sat² A / μ0`. A negative current gives 0. Arguments as in
    /// [`Self::linear_flux_density_t`].
    pub fn force_n(&self, gap_m: f64, current_a: f64) -> f64 {
        let b_t = self.flux_density_t(gap_m, current_a);
        self.fringing * b_t * b_t * self.pole_area_m2 / MU0_H_M
    }
}

/// The force of one actuator as a 2-D table over gap × current on a uniform grid, with bilinear
/// interpolation (thesis 4.4.2).
///
/// The gap axis runs from `gap_min_m` to `gap_max_m` in `n_gap` points, the current axis from
/// `current_min_a` (0 for a generated table) to `current_max_a` in `n_current` points, and the
/// forces, in newtons, are stored row-major: the force at gap node `k` and current node `j` is
/// element `k * n_current + j`. The table has at least 2 × 2 nodes, finite non-negative forces,
/// and increasing, evenly spaced axes; its constructors check this.
///
/// CSV format (what [`Self::to_csv_string`] writes and [`Self::from_csv_str`] reads): lines that
/// are blank or start with `#` are comments. The first other line is the header: the corner cell
/// `gap_m\current_a`, then the currents in amperes. Each further line is one gap: the gap in
/// metres, then the force in newtons at each current of the header. For example
///
/// ```text
/// # force of one actuator in newtons (the starting design, rounded)
/// gap_m\current_a,0,4,8
/// 0.0001,0,716.0,716.2
/// 0.0005,0,312.5,679.2
/// 0.0009,0,99.2,376.9
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ForceTable {
    gap_min_m: f64,
    gap_max_m: f64,
    n_gap: usize,
    current_min_a: f64,
    current_max_a: f64,
    n_current: usize,
    /// The inverse of the gap spacing, in nodes per metre, so that the hot path multiplies.
    inv_gap_step_per_m: f64,
    /// The inverse of the current spacing, in nodes per ampere.
    inv_current_step_per_a: f64,
    /// Forces in newtons, row-major with one row per gap.
    force_n: Vec<f64>,
    /// Per cell (row-major, `(n_gap − 1) × (n_current − 1)`), what its bilinear interpolation
    /// needs in one 32-byte record: `[f00, f10, f01 − f00, f11 − f10]`, where `f00` is the force
    /// at the cell's low gap and low current, `f01` at low gap and high current, and so on (the
    /// two gaps side by side, so that both are interpolated along the current at once). The
    /// differences are the ones the interpolation would take, so a lookup gives the same bits
    /// as from the nodes; it reads one record instead of two rows (issue 17: the lookups took
    /// 20 % of a campaign's CPU time).
    cells: Vec<[f64; 4]>,
    /// The index of the last cell along the gap and along the current axis.
    last_cell: [i32; 2],
    /// [`Self::last_cell`] as floats, for [`Self::forces_n_in_current_range`].
    last_cell_f: [f64; 2],
    /// The number of cells along the current axis (`n_current − 1`), as a float.
    row_cells_f: f64,
}

impl ForceTable {
    /// Builds a table from already validated parts.
    fn from_parts(
        (gap_min_m, gap_max_m, n_gap): (f64, f64, usize),
        (current_min_a, current_max_a, n_current): (f64, f64, usize),
        force_n: Vec<f64>,
    ) -> Self {
        Self {
            gap_min_m,
            gap_max_m,
            n_gap,
            current_min_a,
            current_max_a,
            n_current,
            inv_gap_step_per_m: ((n_gap - 1) as f64) / (gap_max_m - gap_min_m),
            inv_current_step_per_a: ((n_current - 1) as f64) / (current_max_a - current_min_a),
            cells: Self::cells(&force_n, n_gap, n_current),
            last_cell: [n_gap - 2, n_current - 2].map(|n| i32::try_from(n).unwrap_or(i32::MAX)),
            last_cell_f: [n_gap - 2, n_current - 2].map(|n| n as f64),
            row_cells_f: (n_current - 1) as f64,
            force_n,
        }
    }

    /// The per-cell records of `cells` from the node forces.
    fn cells(force_n: &[f64], n_gap: usize, n_current: usize) -> Vec<[f64; 4]> {
        let at = |k: usize, j: usize| force_n.get(k * n_current + j).copied().unwrap_or(0.0);
        let mut out = Vec::with_capacity((n_gap - 1) * (n_current - 1));
        for k in 0..n_gap - 1 {
            for j in 0..n_current - 1 {
                let (f00, f01, f10, f11) = (at(k, j), at(k, j + 1), at(k + 1, j), at(k + 1, j + 1));
                out.push([f00, f10, f01 - f00, f11 - f10]);
            }
        }
        out
    }

    /// Generates the table from a magnetic-circuit model, with gaps from `gap_min_m` to
    /// `gap_max_m` in `n_gap` points and currents from 0 to `current_max_a` in `n_current`
    /// points.
    ///
    /// Fails if the circuit is invalid, if `gap_min_m` is not positive, if an axis is empty or
    /// reversed, or if an axis has fewer than 2 points.
    pub fn generate(
        circuit: &MagnetCircuit,
        gap_min_m: f64,
        gap_max_m: f64,
        n_gap: usize,
        current_max_a: f64,
        n_current: usize,
    ) -> Result<Self, MagnetError> {
        circuit.validate()?;
        require_positive("gap_min_m", gap_min_m)?;
        require(
            "gap_max_m",
            gap_max_m,
            gap_max_m.is_finite() && gap_max_m > gap_min_m,
            "must be finite and greater than gap_min_m",
        )?;
        require_grid_points("n_gap", n_gap)?;
        require_positive("current_max_a", current_max_a)?;
        require_grid_points("n_current", n_current)?;

        let mut force_n = Vec::with_capacity(n_gap * n_current);
        for k in 0..n_gap {
            let gap_m = axis_value(gap_min_m, gap_max_m, n_gap, k);
            for j in 0..n_current {
                let current_a = axis_value(0.0, current_max_a, n_current, j);
                force_n.push(circuit.force_n(gap_m, current_a));
            }
        }
        Ok(Self::from_parts(
            (gap_min_m, gap_max_m, n_gap),
            (0.0, current_max_a, n_current),
            force_n,
        ))
    }

    /// Reads a table from a CSV file in the format described on [`ForceTable`].
    pub fn from_csv_file(path: impl AsRef<Path>) -> Result<Self, MagnetError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| MagnetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_csv_str(&text, path)
    }

    /// Parses a table from CSV text in the format described on [`ForceTable`]; `path` only names
    /// the source in error messages.
    ///
    /// Checks that the header has the corner cell `gap_m\current_a`, that every row has as many
    /// fields as the header, that every value is a finite number, that both axes start at 0 or
    /// above, increase, and are evenly spaced to 1e-9 of their spacing, that there are at least
    /// 2 gaps and 2 currents, and that no force is negative.
    pub fn from_csv_str(text: &str, path: &Path) -> Result<Self, MagnetError> {
        let err = |line: usize, reason: String| MagnetError::Csv {
            path: path.to_path_buf(),
            line,
            reason,
        };

        let mut header: Option<(usize, Vec<f64>)> = None;
        let mut gaps_m: Vec<f64> = Vec::new();
        let mut gap_lines: Vec<usize> = Vec::new();
        let mut force_n: Vec<f64> = Vec::new();
        // The line to blame for a short axis or a missing header: the text's last.
        let last_line = text.lines().count().max(1);

        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .comment(Some(b'#'))
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        for record in reader.records() {
            let record = record.map_err(|e| {
                let line = e.position().map_or(last_line, |p| p.line() as usize);
                err(line, format!("not CSV: {e}"))
            })?;
            let line = record.position().map_or(last_line, |p| p.line() as usize);
            // A line of blanks only, or a comment after leading blanks.
            if record.iter().all(str::is_empty) || record[0].starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = record.iter().collect();
            match &header {
                None => {
                    if fields[0] != CSV_CORNER {
                        return Err(err(
                            line,
                            format!(
                                "the header must start with '{CSV_CORNER}' (gaps in metres, \
                                 currents in amperes), found '{}'",
                                fields[0]
                            ),
                        ));
                    }
                    let mut currents_a = Vec::with_capacity(fields.len() - 1);
                    for field in &fields[1..] {
                        currents_a.push(
                            parse_number(field, "current").map_err(|r| err(line, r.to_string()))?,
                        );
                    }
                    header = Some((line, currents_a));
                }
                Some((_, currents_a)) => {
                    if fields.len() != currents_a.len() + 1 {
                        return Err(err(
                            line,
                            format!(
                                "row has '{}' fields, but the header has {}",
                                fields.len(),
                                currents_a.len() + 1
                            ),
                        ));
                    }
                    let gap_m =
                        parse_number(fields[0], "gap").map_err(|r| err(line, r.to_string()))?;
                    for (field, current_a) in fields[1..].iter().zip(currents_a) {
                        let value_n =
                            parse_number(field, "force").map_err(|r| err(line, r.to_string()))?;
                        if value_n < 0.0 {
                            return Err(err(
                                line,
                                format!(
                                    "force '{field}' N at gap {gap_m} m and current \
                                     {current_a} A is negative"
                                ),
                            ));
                        }
                        force_n.push(value_n);
                    }
                    gaps_m.push(gap_m);
                    gap_lines.push(line);
                }
            }
        }

        let Some((header_line, currents_a)) = header else {
            return Err(err(
                last_line,
                format!("no header found: expected '{CSV_CORNER},<current_a>,...'"),
            ));
        };
        let current_lines = vec![header_line; currents_a.len()];
        check_axis(&currents_a, &current_lines, header_line, "current", "A")
            .map_err(|(line, reason)| err(line, reason))?;
        check_axis(&gaps_m, &gap_lines, last_line, "gap", "m")
            .map_err(|(line, reason)| err(line, reason))?;

        let n_gap = gaps_m.len();
        let n_current = currents_a.len();
        Ok(Self::from_parts(
            (gaps_m[0], gaps_m[n_gap - 1], n_gap),
            (currents_a[0], currents_a[n_current - 1], n_current),
            force_n,
        ))
    }

    /// Writes the table as CSV in the format described on [`ForceTable`]. Numbers are written in
    /// Rust's shortest round-trip form, so reading the text back gives an identical table.
    pub fn to_csv_string(&self) -> String {
        let mut out = String::from(
            "# force of one actuator in newtons; rows are gaps in metres, columns are coil \
             currents in amperes\n",
        );
        let mut w = csv::Writer::from_writer(Vec::new());
        let mut row: Vec<String> = Vec::with_capacity(self.n_current + 1);
        row.push(CSV_CORNER.to_string());
        row.extend((0..self.n_current).map(|j| self.current_a(j).to_string()));
        // Writing to memory cannot fail (numbers need no quoting), so the results are ignored.
        let _ = w.write_record(&row);
        for k in 0..self.n_gap {
            row.clear();
            row.push(self.gap_m(k).to_string());
            row.extend((0..self.n_current).map(|j| self.node_force_n(k, j).to_string()));
            let _ = w.write_record(&row);
        }
        let bytes = w.into_inner().unwrap_or_default();
        out.push_str(&String::from_utf8_lossy(&bytes));
        out
    }

    /// The smallest gap of the table, in metres.
    pub fn gap_min_m(&self) -> f64 {
        self.gap_min_m
    }

    /// The largest gap of the table, in metres.
    pub fn gap_max_m(&self) -> f64 {
        self.gap_max_m
    }

    /// The number of gap nodes.
    pub fn n_gap(&self) -> usize {
        self.n_gap
    }

    /// The smallest current of the table, in amperes (0 for a generated table).
    pub fn current_min_a(&self) -> f64 {
        self.current_min_a
    }

    /// The largest current of the table, in amperes.
    pub fn current_max_a(&self) -> f64 {
        self.current_max_a
    }

    /// The number of current nodes.
    pub fn n_current(&self) -> usize {
        self.n_current
    }

    /// The gap at node `k`, in metres. `k` must be below [`Self::n_gap`].
    pub fn gap_m(&self, k: usize) -> f64 {
        axis_value(self.gap_min_m, self.gap_max_m, self.n_gap, k)
    }

    /// The current at node `j`, in amperes. `j` must be below [`Self::n_current`].
    pub fn current_a(&self, j: usize) -> f64 {
        axis_value(self.current_min_a, self.current_max_a, self.n_current, j)
    }

    /// The force at gap node `k` and current node `j`, in newtons.
    ///
    /// # Panics
    ///
    /// If `k` or `j` is outside the table.
    pub fn node_force_n(&self, k: usize, j: usize) -> f64 {
        self.force_n[k * self.n_current + j]
    }

    /// All forces in newtons, row-major with one row of [`Self::n_current`] values per gap.
    pub fn forces_n(&self) -> &[f64] {
        &self.force_n
    }

    /// The interpolated force, in newtons, at a gap in metres and a current in amperes, and
    /// whether either input was outside the table.
    ///
    /// Inputs outside the table are clamped to its edge and the flag is set; a NaN input is
    /// taken as the lower edge and flagged. This is the simulation's hot path: it does not
    /// allocate or divide, and its only branches are the clamps and the index bounds checks.
    #[inline(always)]
    pub fn force_n(&self, gap_m: f64, current_a: f64) -> (f64, bool) {
        // A NaN lands on the lower edge (see `clamp`), and the comparison below flags it because
        // NaN equals nothing.
        let g = Self::clamp(gap_m, self.gap_min_m, self.gap_max_m);
        let i = Self::clamp(current_a, self.current_min_a, self.current_max_a);
        let clamped = g != gap_m || i != current_a;
        (self.interpolate(g, i), clamped)
    }

    /// [`Self::force_n`] for a current the caller has already clamped to the table's current
    /// axis (the rig clamps each coil to `[0, current_limit_a]`, and a rig with magnets checks
    /// that its table covers that range): only the gap is clamped and flagged. It gives the
    /// same force and flag as [`Self::force_n`] for such a current and saves the lookup's
    /// current clamp and compare (issue 17). A current outside the axis is extrapolated from
    /// the edge cell, never indexed out of the table.
    #[inline(always)]
    pub fn force_n_in_current_range(&self, gap_m: f64, current_a: f64) -> (f64, bool) {
        let g = Self::clamp(gap_m, self.gap_min_m, self.gap_max_m);
        (self.interpolate(g, current_a), g != gap_m)
    }

    /// [`Self::force_n_in_current_range`] of `L` points at once, with one flag for all: the same
    /// bits for each point, and whether any gap was clamped.
    ///
    /// This is the rig's hot path (eight lookups a step, issue 17): the per-point work up to the
    /// cell's record is written lane by lane over arrays so that it compiles to packed
    /// instructions, and it never converts a float to an integer but once per point. The cell
    /// indices are found as floats: for `0 ≤ x < 2⁵¹`, `(x + 2⁵²) − 2⁵²` is `x` rounded to the
    /// nearest integer, one less where that rounded up is `⌊x⌋`; the index is clamped to the
    /// table as a float (the scalar lookup clamps the integer, the same value since the bounds
    /// are integers and truncation and floor agree from 0 up), and the record's offset
    /// `k (n_current − 1) + j`, an integer below 2³², is read off the low bits of `offset + 2⁵²`.
    /// Each step is exact, so the fractions and the result have the scalar lookup's bits
    /// (`tests::the_batch_lookup_gives_the_scalar_bits`).
    #[inline(always)]
    pub fn forces_n_in_current_range<const L: usize>(
        &self,
        gap_m: &[f64; L],
        current_a: &[f64; L],
    ) -> ([f64; L], bool) {
        const TWO_52: f64 = 4_503_599_627_370_496.0;
        // `⌊x⌋` of `x` clamped to `[0, hi]` (a NaN becomes 0, as the scalar cast makes it).
        let cell = |x: f64, hi: f64| {
            let x = if x > 0.0 { x } else { 0.0 };
            let x = if x < hi { x } else { hi };
            let r = (x + TWO_52) - TWO_52;
            // One less where `r` rounded up, with bit operations rather than a compare (which
            // LLVM turns into a branch per lane, mispredicted about every other step): the sign
            // of `x − r` (never −0: equal values subtract to +0) as ±1, then `(±1 − 1)/2`.
            let sign = f64::from_bits(((x - r).to_bits() & (1 << 63)) | 1f64.to_bits());
            r + (sign - 1.0) * 0.5
        };
        // Whether a gap was clamped, as the OR of the bits of `g − x` without their signs: it
        // is 0 exactly where `g == x` (two different finite floats never subtract to zero, an
        // infinite or NaN gap gives an infinite or NaN difference), and an integer OR packs.
        let mut moved = 0u64;
        let mut u = [0.0; L];
        let mut v = [0.0; L];
        for l in 0..L {
            let x = gap_m[l];
            let g = Self::clamp(x, self.gap_min_m, self.gap_max_m);
            moved |= (g - x).to_bits() & !(1 << 63);
            u[l] = (g - self.gap_min_m) * self.inv_gap_step_per_m;
            v[l] = (current_a[l] - self.current_min_a) * self.inv_current_step_per_a;
        }
        let mut at = [0.0; L];
        for l in 0..L {
            let k = cell(u[l], self.last_cell_f[0]);
            let j = cell(v[l], self.last_cell_f[1]);
            u[l] -= k;
            v[l] -= j;
            at[l] = (k * self.row_cells_f + j) + TWO_52;
        }
        let mut out = [0.0; L];
        let cells = self.cells.as_slice();
        for l in 0..L {
            // The low 32 bits of the mantissa hold the record's offset, always inside the table.
            let index = at[l].to_bits() as u32 as usize;
            if let Some(&[f00, f10, d0, d1]) = cells.get(index) {
                let low_gap_n = f00 + d0 * v[l];
                let high_gap_n = f10 + d1 * v[l];
                out[l] = low_gap_n + (high_gap_n - low_gap_n) * u[l];
            }
        }
        (out, moved != 0)
    }

    /// [`Self::forces_n_in_current_range`] of 8 points in AVX2 intrinsics, with the same bits:
    /// the clamps as packed min/max and blends, the cell indices by `floor` (exact, as the batch
    /// lookup's float arithmetic is), the records loaded in halves and transposed into lanes,
    /// and the interpolation as the same multiplies and adds lane by lane.
    ///
    /// Not a `#[target_feature]` function, which the compiler would not inline into the step
    /// loop: it is inlined into the loop's AVX2 copy, where its intrinsics compile to AVX2.
    ///
    /// # Safety
    ///
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) unsafe fn forces_n_in_current_range_avx2(
        &self,
        gap_m: &[f64; 8],
        current_a: &[f64; 8],
    ) -> ([f64; 8], bool) {
        use std::arch::x86_64::*;
        let mut out = [0.0; 8];
        let cells = self.cells.as_slice();
        let Some(last) = cells.len().checked_sub(1) else {
            return (out, false);
        };
        let mut moved = 0;
        // SAFETY: the CPU has AVX2 (the caller's contract). The loads and stores read and write
        // lanes `h..h + 4` of arrays of 8. Each record read is `cells[index]` with `index` in
        // `0..=last` (the clamp below, which also catches the conversion's `i32::MIN` for a
        // value it cannot convert; the indices are inside the table anyway, see
        // `forces_n_in_current_range`), 32 bytes of four f64 read as two halves.
        unsafe {
            let zero = _mm256_setzero_pd();
            let (gap_lo, gap_hi) = (
                _mm256_set1_pd(self.gap_min_m),
                _mm256_set1_pd(self.gap_max_m),
            );
            let current_lo = _mm256_set1_pd(self.current_min_a);
            let inv_gap = _mm256_set1_pd(self.inv_gap_step_per_m);
            let inv_current = _mm256_set1_pd(self.inv_current_step_per_a);
            let last_k = _mm256_set1_pd(self.last_cell_f[0]);
            let last_j = _mm256_set1_pd(self.last_cell_f[1]);
            let row = _mm256_set1_pd(self.row_cells_f);
            // Below `cells.len()` ≤ 2³¹ (a table that fits in memory).
            let last_index = _mm_set1_epi32(last as i32);
            let base = cells.as_ptr().cast::<f64>();
            for h in [0, 4] {
                let x = _mm256_loadu_pd(gap_m[h..].as_ptr());
                // `Self::clamp`: `x < hi ? x : hi`, then `x > lo ? that : lo` (a NaN lands on lo).
                let below = _mm256_blendv_pd(gap_hi, x, _mm256_cmp_pd::<_CMP_LT_OQ>(x, gap_hi));
                let g = _mm256_blendv_pd(gap_lo, below, _mm256_cmp_pd::<_CMP_GT_OQ>(x, gap_lo));
                // Clamped: `g ≠ x`, a NaN gap included.
                moved |= _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NEQ_UQ>(g, x));
                let mut u = _mm256_mul_pd(_mm256_sub_pd(g, gap_lo), inv_gap);
                let mut v = _mm256_mul_pd(
                    _mm256_sub_pd(_mm256_loadu_pd(current_a[h..].as_ptr()), current_lo),
                    inv_current,
                );
                // The cell: `x > 0 ? x : 0` (max returns its second operand for a NaN), then
                // `x < hi ? x : hi`, then its floor.
                let k = _mm256_floor_pd(_mm256_min_pd(_mm256_max_pd(u, zero), last_k));
                let j = _mm256_floor_pd(_mm256_min_pd(_mm256_max_pd(v, zero), last_j));
                u = _mm256_sub_pd(u, k);
                v = _mm256_sub_pd(v, j);
                // `k (n_current − 1) + j`, an exact integer below 2³¹.
                let index = _mm_max_epi32(
                    _mm_min_epi32(
                        _mm256_cvttpd_epi32(_mm256_add_pd(_mm256_mul_pd(k, row), j)),
                        last_index,
                    ),
                    _mm_setzero_si128(),
                );
                let at = |l: i32| base.add(4 * l as usize);
                let [i0, i1, i2, i3] = [
                    _mm_cvtsi128_si32(index),
                    _mm_extract_epi32::<1>(index),
                    _mm_extract_epi32::<2>(index),
                    _mm_extract_epi32::<3>(index),
                ];
                // Lanes 0 and 2 in one register, 1 and 3 in the other: `[f00, f10]` halves,
                // then `[d0, d1]` halves; the unpacks make each field a register of 4 lanes.
                let load = |a: i32, b: i32, half: usize| {
                    _mm256_insertf128_pd::<1>(
                        _mm256_castpd128_pd256(_mm_loadu_pd(at(a).add(half))),
                        _mm_loadu_pd(at(b).add(half)),
                    )
                };
                let (a02, a13) = (load(i0, i2, 0), load(i1, i3, 0));
                let (d02, d13) = (load(i0, i2, 2), load(i1, i3, 2));
                let f00 = _mm256_unpacklo_pd(a02, a13);
                let f10 = _mm256_unpackhi_pd(a02, a13);
                let d0 = _mm256_unpacklo_pd(d02, d13);
                let d1 = _mm256_unpackhi_pd(d02, d13);
                let low_gap_n = _mm256_add_pd(f00, _mm256_mul_pd(d0, v));
                let high_gap_n = _mm256_add_pd(f10, _mm256_mul_pd(d1, v));
                let f = _mm256_add_pd(
                    low_gap_n,
                    _mm256_mul_pd(_mm256_sub_pd(high_gap_n, low_gap_n), u),
                );
                _mm256_storeu_pd(out[h..].as_mut_ptr(), f);
            }
        }
        (out, moved != 0)
    }

    /// Clamps `x` to `[lo, hi]` with plain comparisons (cheaper than `f64::clamp`'s NaN rules);
    /// a NaN fails `>` and lands on the lower edge. Written as two selects, each computed
    /// whatever the other gives, so that in the batch lookup it compiles to packed blends (the
    /// nested form became branches: 23–32 % more instructions a step, callgrind).
    #[inline(always)]
    fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
        let below = if x < hi { x } else { hi };
        if x > lo { below } else { lo }
    }

    /// Bilinear interpolation at a point already inside the table.
    #[inline(always)]
    fn interpolate(&self, gap_m: f64, current_a: f64) -> f64 {
        let u = (gap_m - self.gap_min_m) * self.inv_gap_step_per_m;
        let v = (current_a - self.current_min_a) * self.inv_current_step_per_a;
        // The cast truncates towards 0, and `min` keeps the upper edge in the last cell. The
        // cell indices are `i32` because baseline x86-64 has single instructions between f64
        // and signed 32-bit integers, not between f64 and `usize`: the two `usize` casts each
        // way cost about 30 instructions a lookup, half the lookup (issue 17). A clamped `u`
        // lies in [0, n_gap − 1], far inside i32 (a table of 2³¹ nodes per axis would not fit
        // in memory), and the conversions are exact, so the result has the same bits.
        // `max` and `min` keep any input inside the table (a NaN casts to 0); not `clamp`, which
        // checks its bounds' order at every call.
        let k = (u as i32).max(0).min(self.last_cell[0]);
        let j = (v as i32).max(0).min(self.last_cell[1]);
        let tu = u - f64::from(k);
        let tv = v - f64::from(j);
        let [f00, f10, d0, d1] = self.cells[k as usize * (self.n_current - 1) + j as usize];
        let low_gap_n = f00 + d0 * tv;
        let high_gap_n = f10 + d1 * tv;
        low_gap_n + (high_gap_n - low_gap_n) * tu
    }

    /// The partial derivatives of the interpolated force, for linearisation: `∂F/∂g` in newtons
    /// per metre and `∂F/∂i` in newtons per ampere.
    ///
    /// Each is a central difference of the interpolant over one grid spacing on each side of the
    /// point, one-sided at the table's edges. Inputs outside the table are clamped first. For a
    /// force bilinear in gap and current the result is exact.
    pub fn slopes(&self, gap_m: f64, current_a: f64) -> (f64, f64) {
        let g = gap_m.max(self.gap_min_m).min(self.gap_max_m);
        let i = current_a.max(self.current_min_a).min(self.current_max_a);
        let gap_step_m = 1.0 / self.inv_gap_step_per_m;
        let current_step_a = 1.0 / self.inv_current_step_per_a;

        let g_lo = (g - gap_step_m).max(self.gap_min_m);
        let g_hi = (g + gap_step_m).min(self.gap_max_m);
        let df_dgap_n_m = (self.interpolate(g_hi, i) - self.interpolate(g_lo, i)) / (g_hi - g_lo);

        let i_lo = (i - current_step_a).max(self.current_min_a);
        let i_hi = (i + current_step_a).min(self.current_max_a);
        let df_dcurrent_n_a =
            (self.interpolate(g, i_hi) - self.interpolate(g, i_lo)) / (i_hi - i_lo);

        (df_dgap_n_m, df_dcurrent_n_a)
    }

    /// Checks that the table covers an operating range: gaps from `gap_min_m` to `gap_max_m`, in
    /// metres, and currents from 0 to `current_max_a`, in amperes. The message names the axis
    /// that is too short and both ranges.
    pub fn covers(
        &self,
        gap_min_m: f64,
        gap_max_m: f64,
        current_max_a: f64,
    ) -> Result<(), CoverageError> {
        // The gap comparison is negated, and the current one tests for NaN, so that a NaN bound
        // fails the check.
        if !(gap_min_m >= self.gap_min_m && gap_max_m <= self.gap_max_m) {
            return Err(CoverageError::Gap {
                table_min_m: self.gap_min_m,
                table_max_m: self.gap_max_m,
                needed_min_m: gap_min_m,
                needed_max_m: gap_max_m,
            });
        }
        if self.current_min_a > 0.0 {
            return Err(CoverageError::CurrentStart {
                table_min_a: self.current_min_a,
            });
        }
        if current_max_a.is_nan() || current_max_a > self.current_max_a {
            return Err(CoverageError::CurrentEnd {
                table_max_a: self.current_max_a,
                needed_max_a: current_max_a,
            });
        }
        Ok(())
    }

    /// The smallest current, in amperes, at which the interpolated force at `gap_m` equals
    /// `force_n`, or `None` if the gap is outside the table or the force is outside the range the
    /// table reaches at that gap.
    ///
    /// The force is taken to increase with the current. The search bisects over the current
    /// nodes and then solves the linear piece of the interpolant exactly, so the result inverts
    /// [`Self::force_n`] to rounding.
    pub fn current_for_force(&self, gap_m: f64, force_n: f64) -> Option<f64> {
        // A range does not contain NaN, so a NaN gap gives `None` too.
        if !(self.gap_min_m..=self.gap_max_m).contains(&gap_m) || !force_n.is_finite() {
            return None;
        }
        let u = (gap_m - self.gap_min_m) * self.inv_gap_step_per_m;
        let k = (u as usize).min(self.n_gap - 2);
        let tu = u - k as f64;
        // The force at current node `j`, interpolated in gap, exactly as `interpolate` does.
        let at = |j: usize| {
            let low_gap_n = self.force_n[k * self.n_current + j];
            let high_gap_n = self.force_n[(k + 1) * self.n_current + j];
            low_gap_n + (high_gap_n - low_gap_n) * tu
        };
        let last = self.n_current - 1;
        if force_n < at(0) || force_n > at(last) {
            return None;
        }
        // Invariant: at(lo) <= force_n (or lo == 0) and at(hi) >= force_n.
        let (mut lo, mut hi) = (0, last);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if at(mid) < force_n {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (f_lo, f_hi) = (at(lo), at(hi));
        let t = if f_hi > f_lo {
            ((force_n - f_lo) / (f_hi - f_lo)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let current_step_a = 1.0 / self.inv_current_step_per_a;
        Some(self.current_min_a + (lo as f64 + t) * current_step_a)
    }
}

/// Why a force table does not cover an operating range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CoverageError {
    #[error(
        "the force table's gap axis spans '{table_min_m}' to '{table_max_m}' m, but the operating range needs '{needed_min_m}' to '{needed_max_m}' m"
    )]
    Gap {
        table_min_m: f64,
        table_max_m: f64,
        needed_min_m: f64,
        needed_max_m: f64,
    },
    #[error(
        "the force table's current axis starts at '{table_min_a}' A, but the coil currents go down to 0 A"
    )]
    CurrentStart { table_min_a: f64 },
    #[error(
        "the force table's current axis ends at '{table_max_a}' A, but the operating range needs '{needed_max_a}' A"
    )]
    CurrentEnd { table_max_a: f64, needed_max_a: f64 },
}

/// A CSV field that is not a finite number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
enum NumberError {
    #[error("{what} '{field}' is not finite")]
    NotFinite { what: &'static str, field: String },
    #[error("{what} '{field}' is not a number")]
    NotANumber { what: &'static str, field: String },
}

/// Parses one CSV field as a finite number.
fn parse_number(field: &str, what: &'static str) -> Result<f64, NumberError> {
    match field.parse::<f64>() {
        Ok(value) if value.is_finite() => Ok(value),
        Ok(_) => Err(NumberError::NotFinite {
            what,
            field: field.to_string(),
        }),
        Err(_) => Err(NumberError::NotANumber {
            what,
            field: field.to_string(),
        }),
    }
}

/// Checks a CSV axis: at least 2 values, the first at least 0, increasing, and evenly spaced.
/// `lines` gives the line of each value and `end_line` the line to blame for a short axis. The
/// error is the line and the message.
fn check_axis(
    values: &[f64],
    lines: &[usize],
    end_line: usize,
    name: &str,
    unit: &str,
) -> Result<(), (usize, String)> {
    if values.len() < 2 {
        return Err((
            end_line,
            format!(
                "the {name} axis has '{}' values, but a table needs at least 2 gaps and 2 currents",
                values.len()
            ),
        ));
    }
    if values[0] < 0.0 {
        return Err((
            lines[0],
            format!("{name} '{}' {unit} is negative", values[0]),
        ));
    }
    for k in 1..values.len() {
        if values[k] <= values[k - 1] {
            return Err((
                lines[k],
                format!(
                    "{name} '{}' {unit} is not greater than the previous {name} {} {unit}",
                    values[k],
                    values[k - 1]
                ),
            ));
        }
    }
    let n = values.len();
    let (first, last) = (values[0], values[n - 1]);
    let step = (last - first) / ((n - 1) as f64);
    for (k, (&value, &line)) in values.iter().zip(lines).enumerate() {
        let expected = first + step * (k as f64);
        if (value - expected).abs() > UNIFORM_TOLERANCE * step {
            return Err((
                line,
                format!(
                    "the {name} axis is not evenly spaced: {name} '{value}' {unit} should be \
                     {expected} {unit} (spacing {step} {unit} from {first} to {last} {unit})"
                ),
            ));
        }
    }
    Ok(())
}

/// The load case that sizes the actuators (thesis 3.3.2, "Loading Conditions").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadCase {
    /// Rotor mass `m_r`, in kilograms.
    pub rotor_mass_kg: f64,
    /// Housing mass `m_h`, in kilograms.
    pub housing_mass_kg: f64,
    /// Gravitational acceleration `g`, in metres per second squared.
    pub gravity_m_s2: f64,
    /// Amplitude `A_ex` of the sinusoidal excitation force, in newtons.
    pub dynamic_amplitude_n: f64,
    /// Static preload `F_st` of the excitation shaker, in newtons, positive downwards.
    pub static_load_n: f64,
    /// Number `M` of actuator pairs that share the load equally (four on the rig).
    pub actuator_pairs: usize,
}

/// The loads on the actuators, in total and per pair (thesis eq. 3.3–3.4), all in newtons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorLoads {
    /// All static forces, `F_static = (m_r + m_h) g + F_st`.
    pub static_total_n: f64,
    /// The maximum load, `(m_r + m_h) g + A_ex + F_st` (eq. 3.3 with the cosine at 1, times M).
    pub max_total_n: f64,
    /// The RMS load, `sqrt(F_static² + (A_ex / √2)²)` (eq. 3.4 as the thesis writes it).
    pub rms_total_n: f64,
    /// The maximum load of one pair, `max_total_n / M` (eq. 3.3).
    pub max_per_pair_n: f64,
    /// The RMS load of one pair, `rms_total_n / M`.
    pub rms_per_pair_n: f64,
}

/// The loads the actuators must carry (thesis eq. 3.3 and 3.4).
///
/// Eq. 3.3 divides the load by the number of pairs M; the thesis writes eq. 3.4 for the whole
/// rig, without the division. Both totals and both per-pair values are returned, so that nothing
/// is hidden; the per-pair values are the ones eq. 3.5 and 3.6 need.
pub fn actuator_loads(case: &LoadCase) -> Result<ActuatorLoads, MagnetError> {
    require_non_negative("rotor_mass_kg", case.rotor_mass_kg)?;
    require_non_negative("housing_mass_kg", case.housing_mass_kg)?;
    require_non_negative("gravity_m_s2", case.gravity_m_s2)?;
    require_non_negative("dynamic_amplitude_n", case.dynamic_amplitude_n)?;
    require(
        "static_load_n",
        case.static_load_n,
        case.static_load_n.is_finite(),
        "must be finite",
    )?;
    if case.actuator_pairs == 0 {
        return Err(MagnetError::Parameter {
            key: "actuator_pairs",
            value: "0".to_string(),
            reason: "must be at least 1".to_string(),
        });
    }
    let pairs = case.actuator_pairs as f64;
    let weight_n = (case.rotor_mass_kg + case.housing_mass_kg) * case.gravity_m_s2;
    let static_total_n = weight_n + case.static_load_n;
    let max_total_n = static_total_n + case.dynamic_amplitude_n;
    let rms_total_n = static_total_n.hypot(case.dynamic_amplitude_n / 2.0_f64.sqrt());
    Ok(ActuatorLoads {
        static_total_n,
        max_total_n,
        rms_total_n,
        max_per_pair_n: max_total_n / pairs,
        rms_per_pair_n: rms_total_n / pairs,
    })
}

/// The minimum pole area of one actuator, `A'_g = η f_max μ0 / B_sat²`, in square metres
/// (thesis eq. 3.5).
///
/// `max_force_n` is the maximum load of one actuator in newtons (`max_per_pair_n`), `saturation_t`
/// is `B_sat` in teslas and `safety_factor` is `η`. This is the area at which the load would
/// saturate the core (`F = B_sat² A / μ0`), times the safety factor. The thesis's eq. 3.2,
/// `f_sat = B_sat² A g / μ0`, carries a stray `g` that its units do not allow; eq. 3.5 does not.
pub fn min_pole_area_m2(
    max_force_n: f64,
    saturation_t: f64,
    safety_factor: f64,
) -> Result<f64, MagnetError> {
    require_non_negative("max_force_n", max_force_n)?;
    require_positive("saturation_t", saturation_t)?;
    require_positive("safety_factor", safety_factor)?;
    Ok(safety_factor * max_force_n * MU0_H_M / (saturation_t * saturation_t))
}

/// The geometry of a pair of identical actuators, top and bottom, for eq. 3.6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairDesign {
    /// Nominal gap `g0` of both actuators, in metres.
    pub nominal_gap_m: f64,
    /// Area of one pole face, `A_g`, in square metres.
    pub pole_area_m2: f64,
    /// Fringing and leakage coefficient `ε`, dimensionless.
    pub fringing: f64,
    /// Saturation flux density `B_sat`, in teslas.
    pub saturation_t: f64,
    /// Ratio `r = i1 / i2` of the bottom to the top bias current, dimensionless, in [0, 1).
    pub bias_ratio: f64,
}

impl PairDesign {
    /// The starting numbers of DESIGN.md §3: g0 = 0.5 mm, pole area 4 cm², ε = 1, B_sat = 1.5 T
    /// and the default bias ratio 0.5.
    pub fn starting_design() -> Self {
        Self {
            nominal_gap_m: 5e-4,
            pole_area_m2: 4e-4,
            fringing: 1.0,
            saturation_t: 1.5,
            bias_ratio: DEFAULT_BIAS_RATIO,
        }
    }

    /// The magnetic circuit of one actuator of this pair with `turns` turns and the default
    /// saturation sharpness, for generating the force table.
    pub fn circuit(&self, turns: f64) -> MagnetCircuit {
        MagnetCircuit {
            turns,
            pole_area_m2: self.pole_area_m2,
            fringing: self.fringing,
            saturation_t: self.saturation_t,
            saturation_sharpness: DEFAULT_SATURATION_SHARPNESS,
        }
    }

    /// Checks the pair's parameters and `turns`.
    fn validate(&self, turns: f64) -> Result<(), MagnetError> {
        require_positive("nominal_gap_m", self.nominal_gap_m)?;
        require_positive("pole_area_m2", self.pole_area_m2)?;
        require_positive("fringing", self.fringing)?;
        require_positive("saturation_t", self.saturation_t)?;
        require(
            "bias_ratio",
            self.bias_ratio,
            self.bias_ratio.is_finite() && (0.0..1.0).contains(&self.bias_ratio),
            "must be at least 0 and less than 1",
        )?;
        require_positive("turns", turns)
    }

    /// The coefficient `ε μ0 A N² / (4 g0²)` of eq. 3.1 and 3.6, in newtons per square ampere.
    fn force_coefficient_n_a2(&self, turns: f64) -> f64 {
        self.fringing * MU0_H_M * self.pole_area_m2 * turns * turns
            / (4.0 * self.nominal_gap_m * self.nominal_gap_m)
    }
}

/// The bias currents of a pair, in amperes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasCurrents {
    /// Current `i2` of the top actuator, in amperes.
    pub top_a: f64,
    /// Current `i1` of the bottom actuator, in amperes.
    pub bottom_a: f64,
}

/// The bias currents with which a pair carries a net upward force at the nominal gap
/// (thesis eq. 3.6): `F = (ε μ0 A N² / (4 g0²)) (i2² − i1²)`.
///
/// One equation cannot fix two currents, so the bottom current is `i1 = r i2` with the pair's
/// `bias_ratio` r, which gives `i2 = sqrt(K / (1 − r²))` with `K = 4 g0² F / (ε μ0 A N²)`.
/// `net_force_n` is the pair's load in newtons, upwards and not negative (`rms_per_pair_n` for
/// the thesis's design point). The model is linear, as eq. 3.6 is.
pub fn bias_currents(
    pair: &PairDesign,
    turns: f64,
    net_force_n: f64,
) -> Result<BiasCurrents, MagnetError> {
    pair.validate(turns)?;
    require_non_negative("net_force_n", net_force_n)?;
    let k_a2 = net_force_n / pair.force_coefficient_n_a2(turns);
    let top_a = (k_a2 / (1.0 - pair.bias_ratio * pair.bias_ratio)).sqrt();
    Ok(BiasCurrents {
        top_a,
        bottom_a: pair.bias_ratio * top_a,
    })
}

/// How close the top actuator comes to saturation at the maximum load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaturationMargin {
    /// The currents that carry the maximum load with the pair's bias ratio, in amperes.
    pub currents: BiasCurrents,
    /// The linear flux density `μ0 N i2 / (2 g0)` in the top actuator's gap, in teslas.
    pub flux_density_t: f64,
    /// The margin `1 − B / B_sat`, dimensionless; negative when the load would saturate.
    pub margin: f64,
}

/// The margin to saturation of the top actuator at the pair's maximum load `max_force_n`, in
/// newtons (`max_per_pair_n`): the top current is solved from eq. 3.6 with the same bias ratio,
/// and its linear flux density is compared with `B_sat`.
pub fn saturation_margin(
    pair: &PairDesign,
    turns: f64,
    max_force_n: f64,
) -> Result<SaturationMargin, MagnetError> {
    let currents = bias_currents(pair, turns, max_force_n)?;
    let flux_density_t = MU0_H_M * turns * currents.top_a / (2.0 * pair.nominal_gap_m);
    Ok(SaturationMargin {
        currents,
        flux_density_t,
        margin: 1.0 - flux_density_t / pair.saturation_t,
    })
}

/// One point of the design sweep over the number of turns (thesis Figure 3.10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnsDesign {
    /// Number of turns `N`.
    pub turns: f64,
    /// The bias currents for the RMS load of one pair.
    pub bias: BiasCurrents,
    /// The top actuator's margin to saturation at the maximum load of one pair.
    pub at_max_load: SaturationMargin,
}

/// The bias currents for the per-pair RMS load and the margin to saturation at the per-pair
/// maximum load, for one number of turns.
pub fn design_for_turns(
    pair: &PairDesign,
    loads: &ActuatorLoads,
    turns: f64,
) -> Result<TurnsDesign, MagnetError> {
    Ok(TurnsDesign {
        turns,
        bias: bias_currents(pair, turns, loads.rms_per_pair_n)?,
        at_max_load: saturation_margin(pair, turns, loads.max_per_pair_n)?,
    })
}

/// [`design_for_turns`] for `n_points` evenly spaced numbers of turns from `turns_min` to
/// `turns_max`, both included.
pub fn bias_sweep(
    pair: &PairDesign,
    loads: &ActuatorLoads,
    turns_min: f64,
    turns_max: f64,
    n_points: usize,
) -> Result<Vec<TurnsDesign>, MagnetError> {
    require_positive("turns_min", turns_min)?;
    require(
        "turns_max",
        turns_max,
        turns_max.is_finite() && turns_max > turns_min,
        "must be finite and greater than turns_min",
    )?;
    require_grid_points("n_points", n_points)?;
    (0..n_points)
        .map(|k| design_for_turns(pair, loads, axis_value(turns_min, turns_max, n_points, k)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative difference of `actual` from `expected`.
    fn rel(actual: f64, expected: f64) -> f64 {
        ((actual - expected) / expected).abs()
    }

    /// Eq. 3.1 written out independently of the model: `ε μ0 N² A i² / (4 g²)`.
    fn eq_3_1_n(c: &MagnetCircuit, gap_m: f64, current_a: f64) -> f64 {
        c.fringing * MU0_H_M * c.turns * c.turns * c.pole_area_m2 * current_a * current_a
            / (4.0 * gap_m * gap_m)
    }

    /// A fine table around the starting design: gaps 0.1 mm to 1.0 mm in 5 µm steps (0.5 mm is
    /// node 80), currents 0 to 8 A in 20 mA steps (1.6 A is node 80 and 3.2 A node 160).
    fn fine_table() -> ForceTable {
        let table =
            ForceTable::generate(&MagnetCircuit::starting_design(), 1e-4, 1e-3, 181, 8.0, 401);
        match table {
            Ok(table) => table,
            Err(e) => panic!("{e}"),
        }
    }

    fn parse(text: &str) -> Result<ForceTable, MagnetError> {
        ForceTable::from_csv_str(text, Path::new("tables/bad.csv"))
    }

    /// Asserts that parsing fails with a message naming the file, the line and the reason.
    fn check_rejected(text: &str, line: usize, reason: &str) {
        let message = match parse(text) {
            Ok(_) => panic!("table was accepted:\n{text}"),
            Err(e) => e.to_string(),
        };
        assert!(message.contains("tables/bad.csv"), "{message}");
        assert!(message.contains(&format!("line {line}:")), "{message}");
        assert!(message.contains(reason), "{message}");
    }

    #[test]
    fn below_saturation_force_is_eq_3_1() {
        let c = MagnetCircuit {
            fringing: 0.9,
            ..MagnetCircuit::starting_design()
        };
        // B_lin = 0.2 T at g = 0.5 mm needs i = 0.2 · 2 · 0.0005 / (μ0 · 200) = 0.7958 A.
        let gap_m = 5e-4;
        let current_a = 0.2 * 2.0 * gap_m / (MU0_H_M * 200.0);
        assert!(rel(c.linear_flux_density_t(gap_m, current_a), 0.2) < 1e-12);
        // (0.2/1.5)^6 = 5.6e-6, so the softening lowers the force by 1.9e-6 relative.
        assert!(rel(c.force_n(gap_m, current_a), eq_3_1_n(&c, gap_m, current_a)) < 1e-3);
        assert!(rel(c.force_n(gap_m, current_a), eq_3_1_n(&c, gap_m, current_a)) > 1e-7);
    }

    #[test]
    fn force_tends_to_the_saturation_force() {
        let c = MagnetCircuit {
            fringing: 0.9,
            ..MagnetCircuit::starting_design()
        };
        // ε B_sat² A / μ0 = 0.9 · 2.25 · 4e-4 / 1.2566e-6 = 0.9 · 716.197 = 644.577 N.
        let saturated_n = 0.9 * 1.5 * 1.5 * 4e-4 / MU0_H_M;
        assert!((saturated_n - 644.577).abs() < 1e-3);
        assert!(rel(c.force_n(5e-4, 1e4), saturated_n) < 1e-9);
        // At 20 A, B_lin = 5.027 T, x^-6 = (1.5/5.027)^6 = 7.06e-4, and the force approaches the
        // limit from below: F = 644.577 · (1 + 7.06e-4)^(-1/3) = 644.426 N.
        let force_20_a_n = c.force_n(5e-4, 20.0);
        assert!(force_20_a_n < saturated_n);
        assert!((force_20_a_n - 644.426).abs() < 2e-3, "{force_20_a_n}");
        // A closed gap saturates the core at any positive current, and stays finite.
        assert!(rel(c.flux_density_t(0.0, 1.0), 1.5) < 1e-12);
        assert!(rel(c.force_n(-1e-3, 1.0), saturated_n) < 1e-12);
        assert_eq!(c.flux_density_t(0.0, 0.0), 0.0);
    }

    #[test]
    fn negative_current_gives_no_force() {
        let c = MagnetCircuit::starting_design();
        assert_eq!(c.force_n(5e-4, -2.0), 0.0);
        assert_eq!(c.force_n(5e-4, f64::NAN), 0.0);
    }

    #[test]
    fn default_sharpness_is_within_half_a_percent_of_linear_at_0_8_tesla() {
        let c = MagnetCircuit::starting_design();
        let gap_m = 5e-4;
        let current_a = 0.8 * 2.0 * gap_m / (MU0_H_M * 200.0);
        // Hand: (0.8/1.5)^6 = 0.022970, (1.022970)^(-1/6) = 0.996215.
        let ratio = c.flux_density_t(gap_m, current_a) / 0.8;
        assert!((ratio - 0.996_215).abs() < 1e-6, "{ratio}");
    }

    #[test]
    fn starting_design_force_at_top_bias() {
        let c = MagnetCircuit::starting_design();
        // Hand: B_lin = μ0 · 200 · 3.2 / (2 · 0.0005) = 0.804248 T, and
        // F_lin = B² A / μ0 = 0.646815 · 4e-4 / 1.256637e-6 = 205.887 N.
        // Softening: x^6 = (0.804248/1.5)^6 = 0.023757, F = 205.887 · 1.023757^(-1/3) = 204.282 N.
        let force_n = c.force_n(5e-4, 3.2);
        assert!((eq_3_1_n(&c, 5e-4, 3.2) - 205.887).abs() < 1e-3);
        assert!((force_n - 204.282).abs() < 1e-3, "{force_n}");
        assert!(rel(force_n, 206.0) < 0.01);
    }

    #[test]
    fn starting_design_pair_gain_and_stiffness_from_the_table() {
        let table = fine_table();
        let (g0, top_a, bottom_a) = (5e-4, 3.2, 1.6);
        let (dtop_dg, dtop_di) = table.slopes(g0, top_a);
        let (dbot_dg, dbot_di) = table.slopes(g0, bottom_a);
        // The pair's force is F(g0 − z, ib_top + ic) − F(g0 + z, ib_bot − ic), so the current gain
        // is ∂F/∂i(top) + ∂F/∂i(bottom) and the negative stiffness is −∂F/∂g(top) − ∂F/∂g(bottom).
        let gain_n_a = dtop_di + dbot_di;
        let stiffness_n_m = -dtop_dg - dbot_dg;

        // Independent closed form of the softened model, with F_lin = ε B_lin² A / μ0 and
        // x = B_lin / B_sat: dB/dB_lin = (1 + x^p)^(−1/p − 1), so
        // ∂F/∂i = 2 F_lin / i · (1 + x^p)^(−2/p − 1) and ∂F/∂g = −2 F_lin / g · (1 + x^p)^(−2/p − 1).
        // Top (3.2 A): F_lin = 205.887 N, x^6 = 0.023757, factor 0.969180:
        //   ∂F/∂i = 124.714 N/A, ∂F/∂g = −798 167 N/m.
        // Bottom (1.6 A): F_lin = 51.472 N, x^6 = 0.000371, factor 0.999505:
        //   ∂F/∂i = 64.308 N/A, ∂F/∂g = −205 786 N/m.
        // Tolerance 1e-3: the central difference over ±5 µm of a 1/g² force is off by 2 h²/g² =
        // 2e-4 relative; in current the force is nearly quadratic, which differences exactly.
        assert!(rel(gain_n_a, 124.714 + 64.308) < 1e-3, "{gain_n_a}");
        assert!(
            rel(stiffness_n_m, 798_167.0 + 205_786.0) < 1e-3,
            "{stiffness_n_m}"
        );
        // The linear model (eq. 3.1) gives 2 k (3.2 + 1.6) = 193.0 N/A with k = 20.106 N/A², and
        // 2 (205.887 + 51.472) / 0.0005 = 1.0294e6 N/m; the softening lowers both by 2–3 %.
        assert!(rel(gain_n_a, 193.0) < 0.03, "{gain_n_a}");
        assert!(rel(stiffness_n_m, 1.0294e6) < 0.03, "{stiffness_n_m}");
    }

    #[test]
    fn interpolation_is_exact_at_generated_nodes() {
        let c = MagnetCircuit::starting_design();
        let table = fine_table();
        for &(k, j) in &[
            (0, 0),
            (0, 400),
            (80, 160),
            (80, 80),
            (37, 251),
            (180, 400),
            (180, 1),
        ] {
            let (gap_m, current_a) = (table.gap_m(k), table.current_a(j));
            let (force_n, clamped) = table.force_n(gap_m, current_a);
            assert!(!clamped);
            let expected_n = c.force_n(gap_m, current_a);
            assert!(
                (force_n - expected_n).abs() <= 1e-12 * expected_n.max(1.0),
                "{k} {j}"
            );
        }
    }

    /// A force bilinear in gap and current, which bilinear interpolation reproduces exactly.
    fn bilinear_n(gap_m: f64, current_a: f64) -> f64 {
        3.0 + 2.0e4 * gap_m + 5.0 * current_a + 7.0e4 * gap_m * current_a
    }

    /// CSV text for `bilinear_n` on gaps 0.1, 0.2, …, 0.5 mm and currents 0, 0.5, …, 2 A.
    fn bilinear_csv() -> String {
        let currents_a = [0.0, 0.5, 1.0, 1.5, 2.0];
        let mut text = String::from("# a bilinear test table\n\ngap_m\\current_a");
        for i in currents_a {
            text.push_str(&format!(",{i}"));
        }
        text.push('\n');
        for gap_text in ["0.0001", "0.0002", "0.0003", "0.0004", "0.0005"] {
            let gap_m: f64 = gap_text.parse().unwrap_or(f64::NAN);
            text.push_str(gap_text);
            for i in currents_a {
                text.push_str(&format!(",{}", bilinear_n(gap_m, i)));
            }
            text.push('\n');
        }
        text
    }

    #[test]
    fn interpolation_is_exact_for_a_bilinear_function() {
        let table = match parse(&bilinear_csv()) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        assert_eq!((table.n_gap(), table.n_current()), (5, 5));
        for &(gap_m, current_a) in &[
            (1e-4, 0.0),
            (3e-4, 1.0),
            (5e-4, 2.0),
            (1.37e-4, 0.11),
            (2.5e-4, 1.75),
            (4.999e-4, 1.999),
            (3.3e-4, 0.6),
        ] {
            let (force_n, clamped) = table.force_n(gap_m, current_a);
            assert!(!clamped);
            assert!(
                rel(force_n, bilinear_n(gap_m, current_a)) < 1e-12,
                "{gap_m} {current_a}"
            );
            // ∂F/∂g = 2e4 + 7e4 i and ∂F/∂i = 5 + 7e4 g, exactly, also at the edges.
            let (dg, di) = table.slopes(gap_m, current_a);
            assert!(rel(dg, 2.0e4 + 7.0e4 * current_a) < 1e-9, "{dg}");
            assert!(rel(di, 5.0 + 7.0e4 * gap_m) < 1e-9, "{di}");
        }
    }

    #[test]
    fn out_of_range_inputs_are_clamped_and_flagged() {
        let table = fine_table();
        let edge = |g, i| table.force_n(g, i).0;
        let cases = [
            (5e-5, 3.2, edge(1e-4, 3.2)),
            (2e-3, 3.2, edge(1e-3, 3.2)),
            (5e-4, 9.0, edge(5e-4, 8.0)),
            (5e-4, -1.0, 0.0),
            (0.0, 10.0, edge(1e-4, 8.0)),
            (f64::NAN, 3.2, edge(1e-4, 3.2)),
            (5e-4, f64::NAN, 0.0),
        ];
        for (gap_m, current_a, expected_n) in cases {
            let (force_n, clamped) = table.force_n(gap_m, current_a);
            assert!(clamped, "{gap_m} {current_a}");
            assert_eq!(force_n, expected_n, "{gap_m} {current_a}");
        }
        assert!(!table.force_n(1e-3, 8.0).1);
        assert!(!table.force_n(1e-4, 0.0).1);
        assert!(!table.force_n(7.3e-4, 2.345).1);
    }

    /// The rig's batch lookup against the scalar one, bit for bit, over a table from 0 A and
    /// one whose current axis starts above 0 (a CSV table): points inside, on nodes and cell
    /// edges, on and beyond the table's edges, and NaNs, in every lane of a batch of 8.
    #[test]
    fn the_batch_lookup_gives_the_scalar_bits() {
        // (Also its AVX2 copy, `forces_n_in_current_range_avx2`.)
        use rand::{RngExt, SeedableRng};
        let mut offset_csv = String::from("gap_m\\current_a,0.25,0.75,1.25,1.75\n");
        for gap_m in ["0.0001", "0.0003", "0.0005", "0.0007"] {
            offset_csv.push_str(gap_m);
            for i in [0.25, 0.75, 1.25, 1.75] {
                let g: f64 = gap_m.parse().unwrap_or(f64::NAN);
                offset_csv.push_str(&format!(",{}", 1e-7 * i * i / (g * g)));
            }
            offset_csv.push('\n');
        }
        let shifted = match parse(&offset_csv) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(shifted.current_min_a(), 0.25);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        for table in [fine_table(), shifted] {
            let (g0, g1) = (table.gap_min_m(), table.gap_max_m());
            let (i0, i1) = (table.current_min_a(), table.current_max_a());
            let (dg, di) = (
                (g1 - g0) / (table.n_gap() - 1) as f64,
                (i1 - i0) / (table.n_current() - 1) as f64,
            );
            let mut points: Vec<(f64, f64)> = vec![
                (g0, i0),
                (g1, i1),
                (g0 + 3.0 * dg, i0 + 2.0 * di),
                (g1 - dg, i1 - di),
                (g0 - 1e-5, i0),
                (g1 + 1e-5, i1),
                (0.5 * (g0 + g1), i1 + 0.7),
                (0.5 * (g0 + g1), i0 - 0.3),
                (f64::NAN, 0.5 * (i0 + i1)),
                (0.5 * (g0 + g1), f64::NAN),
                (f64::INFINITY, i0),
                (f64::NEG_INFINITY, i1),
            ];
            for _ in 0..4000 {
                let g = g0 + (g1 - g0) * rng.random_range(-0.05..1.05);
                let i = i0 + (i1 - i0) * rng.random_range(-0.05..1.05);
                points.push((g, i));
            }
            for batch in points.chunks(8) {
                let mut gaps = [0.5 * (g0 + g1); 8];
                let mut currents = [i0; 8];
                for (l, &(g, i)) in batch.iter().enumerate() {
                    gaps[l] = g;
                    currents[l] = i;
                }
                let (forces, clamped) = table.forces_n_in_current_range(&gaps, &currents);
                let mut any = false;
                for l in 0..8 {
                    let (f, c) = table.force_n_in_current_range(gaps[l], currents[l]);
                    assert_eq!(
                        forces[l].to_bits(),
                        f.to_bits(),
                        "gap {} current {}: {} against {f}",
                        gaps[l],
                        currents[l],
                        forces[l]
                    );
                    any |= c;
                }
                assert_eq!(clamped, any);
                // The AVX2 copy of the batch, where the CPU has AVX2: the same bits and flag.
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2 (detected just above).
                    let (fast, fast_clamped) =
                        unsafe { table.forces_n_in_current_range_avx2(&gaps, &currents) };
                    for l in 0..8 {
                        assert_eq!(
                            fast[l].to_bits(),
                            forces[l].to_bits(),
                            "AVX2: gap {} current {}: {} against {}",
                            gaps[l],
                            currents[l],
                            fast[l],
                            forces[l]
                        );
                    }
                    assert_eq!(fast_clamped, clamped);
                }
            }
        }
    }

    #[test]
    fn csv_round_trip_is_identical() {
        let table = fine_table();
        let text = table.to_csv_string();
        let back = match parse(&text) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(back, table);
        assert_eq!(back.to_csv_string(), text);
        let header = text.lines().nth(1).unwrap_or("");
        assert!(
            header.starts_with("gap_m\\current_a,0,0.02,0.04,"),
            "{header}"
        );
    }

    #[test]
    fn csv_file_is_read_and_a_missing_file_is_named() {
        let path = std::env::temp_dir().join(format!("alc-magnet-{}.csv", std::process::id()));
        if let Err(e) = std::fs::write(&path, bilinear_csv()) {
            panic!("{e}");
        }
        let read = ForceTable::from_csv_file(&path);
        let _ = std::fs::remove_file(&path);
        match read {
            Ok(t) => assert_eq!(t.n_gap(), 5),
            Err(e) => panic!("{e}"),
        }
        let missing = Path::new("/nonexistent/alc/force.csv");
        match ForceTable::from_csv_file(missing) {
            Ok(_) => panic!("missing file was read"),
            Err(e) => assert!(e.to_string().contains("/nonexistent/alc/force.csv"), "{e}"),
        }
    }

    #[test]
    fn csv_rejections_name_file_line_and_reason() {
        let header = "gap_m\\current_a,0,1,2";
        // Non-uniform gap axis: with ends 0.1 and 0.4 mm the middle gap 0.2 mm should be 0.25 mm.
        check_rejected(
            &format!("{header}\n0.0001,0,1,2\n0.0002,0,1,2\n0.0004,0,1,2\n"),
            3,
            "gap axis is not evenly spaced: gap '0.0002' m",
        );
        // Non-uniform current axis.
        check_rejected(
            "gap_m\\current_a,0,1,3\n0.0001,0,1,2\n0.0002,0,1,2\n",
            1,
            "current axis is not evenly spaced: current '1' A",
        );
        check_rejected(
            &format!("# c\n{header}\n0.0001,0,NaN,2\n0.0002,0,1,2\n"),
            3,
            "force 'NaN' is not finite",
        );
        check_rejected(
            &format!("{header}\n0.0001,0,1,2\n0.0002,0,-1,2\n"),
            3,
            "force '-1' N at gap 0.0002 m and current 1 A is negative",
        );
        check_rejected(
            &format!("{header}\n0.0001,0,1,2\n"),
            2,
            "the gap axis has '1' values, but a table needs at least 2",
        );
        check_rejected(
            "gap_m\\current_a,0\n0.0001,0\n0.0002,0\n",
            1,
            "the current axis has '1' values",
        );
        check_rejected(
            &format!("{header}\n0.0001,0,1,2\n0.0002,0,1\n"),
            3,
            "row has '3' fields, but the header has 4",
        );
        check_rejected(
            "gap_mm\\current_a,0,1\n0.1,0,1\n0.2,0,1\n",
            1,
            "the header must start with 'gap_m\\current_a'",
        );
        check_rejected(
            &format!("{header}\n0.0001,0,1,2\n0.0002,0,x1,2\n"),
            3,
            "force 'x1' is not a number",
        );
        check_rejected(
            "gap_m\\current_a,-1,0,1\n0.0001,0,1,2\n0.0002,0,1,2\n",
            1,
            "current '-1' A is negative",
        );
        check_rejected(
            &format!("{header}\n0.0002,0,1,2\n0.0001,0,1,2\n"),
            3,
            "gap '0.0001' m is not greater than the previous gap",
        );
        check_rejected("# only a comment\n\n", 2, "no header found");
    }

    #[test]
    fn coverage_check_names_the_short_axis() {
        let table = fine_table();
        assert_eq!(table.covers(1e-4, 1e-3, 8.0), Ok(()));
        assert_eq!(table.covers(2e-4, 9e-4, 5.0), Ok(()));
        let short_gap = table.covers(5e-5, 1e-3, 8.0).unwrap_err().to_string();
        assert!(
            short_gap.contains("gap axis spans '0.0001' to '0.001' m"),
            "{short_gap}"
        );
        assert!(short_gap.contains("'0.00005' to '0.001' m"), "{short_gap}");
        let short_current = table.covers(1e-4, 1e-3, 10.0).unwrap_err().to_string();
        assert!(
            short_current.contains("current axis ends at '8' A"),
            "{short_current}"
        );
        assert!(short_current.contains("'10' A"), "{short_current}");
        assert!(table.covers(f64::NAN, 1e-3, 8.0).is_err());
    }

    #[test]
    fn current_for_force_inverts_the_table() {
        let table = fine_table();
        for &(gap_m, current_a) in &[
            (5e-4, 3.2),
            (5e-4, 1.6),
            (3.3e-4, 0.013),
            (7.77e-4, 5.4321),
            (1e-4, 7.99),
            (1e-3, 8.0),
            (2.2e-4, 0.0),
        ] {
            let (force_n, _) = table.force_n(gap_m, current_a);
            let back_a = table.current_for_force(gap_m, force_n);
            match back_a {
                Some(a) => assert!((a - current_a).abs() < 1e-9, "{gap_m} {current_a} {a}"),
                None => panic!("no current for {force_n} N at {gap_m} m"),
            }
        }
        // More than the table's largest current gives, a negative force, or a gap off the table.
        let (max_n, _) = table.force_n(5e-4, 8.0);
        assert_eq!(table.current_for_force(5e-4, max_n * 1.001), None);
        assert_eq!(table.current_for_force(5e-4, -1.0), None);
        assert_eq!(table.current_for_force(2e-3, 100.0), None);
    }

    /// The thesis's load case with the starting design's four pairs.
    fn thesis_loads() -> ActuatorLoads {
        let case = LoadCase {
            rotor_mass_kg: 22.319,
            housing_mass_kg: 20.870,
            gravity_m_s2: 9.81,
            dynamic_amplitude_n: 350.0,
            static_load_n: 175.0,
            actuator_pairs: 4,
        };
        match actuator_loads(&case) {
            Ok(l) => l,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn loads_eq_3_3_and_3_4() {
        let loads = thesis_loads();
        // Hand: weight (22.319 + 20.870) · 9.81 = 43.189 · 9.81 = 423.684 09 N.
        // F_static = 423.684 09 + 175 = 598.684 09 N; F_max = 598.684 09 + 350 = 948.684 09 N,
        // per pair 237.171 02 N.
        // F_RMS = sqrt(598.684 09² + (350/√2)²) = sqrt(358 422.65 + 61 250) = 647.821 46 N,
        // per pair 161.955 36 N.
        assert!((loads.static_total_n - 598.684_09).abs() < 1e-6);
        assert!((loads.max_total_n - 948.684_09).abs() < 1e-6);
        assert!((loads.max_per_pair_n - 237.171_022_5).abs() < 1e-6);
        assert!((loads.rms_total_n - 647.821_46).abs() < 1e-4);
        assert!((loads.rms_per_pair_n - 161.955_36).abs() < 1e-4);
    }

    #[test]
    fn min_pole_area_eq_3_5() {
        let loads = thesis_loads();
        // Hand: A'_g = 2 · 237.171 02 · 1.256 637e-6 / 1.5² = 5.960 77e-4 / 2.25 = 2.649 23e-4 m²,
        // so the starting design's 4 cm² has margin.
        let area_m2 = match min_pole_area_m2(loads.max_per_pair_n, 1.5, 2.0) {
            Ok(a) => a,
            Err(e) => panic!("{e}"),
        };
        assert!(rel(area_m2, 2.649_23e-4) < 1e-5, "{area_m2}");
    }

    #[test]
    fn bias_currents_eq_3_6() {
        let pair = PairDesign::starting_design();
        let loads = thesis_loads();
        // Hand: ε μ0 A N² / (4 g0²) = 1.256 637e-6 · 4e-4 · 40 000 / (4 · 2.5e-7) = 20.106 19 N/A².
        // K = 161.955 36 / 20.106 19 = 8.055 00 A², i2 = sqrt(8.055 00 / 0.75) = 3.277 19 A,
        // i1 = 0.5 · 3.277 19 = 1.638 60 A.
        let bias = match bias_currents(&pair, 200.0, loads.rms_per_pair_n) {
            Ok(b) => b,
            Err(e) => panic!("{e}"),
        };
        assert!((bias.top_a - 3.277_19).abs() < 1e-5, "{}", bias.top_a);
        assert!((bias.bottom_a - 1.638_60).abs() < 1e-5, "{}", bias.bottom_a);
        // Putting the currents back into eq. 3.6 gives the load.
        let back_n = 20.106_19 * (bias.top_a.powi(2) - bias.bottom_a.powi(2));
        assert!(rel(back_n, loads.rms_per_pair_n) < 1e-6);
    }

    #[test]
    fn saturation_margin_at_max_load() {
        let pair = PairDesign::starting_design();
        let loads = thesis_loads();
        // Hand: K = 237.171 02 / 20.106 19 = 11.795 92 A², i2 = sqrt(11.795 92 / 0.75) = 3.965 84 A,
        // B = μ0 · 200 · 3.965 84 / (2 · 0.0005) = 0.996 72 T, margin = 1 − 0.996 72 / 1.5 = 0.335 52.
        let m = match saturation_margin(&pair, 200.0, loads.max_per_pair_n) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        assert!(
            (m.currents.top_a - 3.965_84).abs() < 1e-5,
            "{}",
            m.currents.top_a
        );
        assert!(
            (m.flux_density_t - 0.996_72).abs() < 1e-5,
            "{}",
            m.flux_density_t
        );
        assert!((m.margin - 0.335_52).abs() < 1e-5, "{}", m.margin);
    }

    #[test]
    fn sweep_scales_currents_inversely_with_turns() {
        let pair = PairDesign::starting_design();
        let loads = thesis_loads();
        let sweep = match bias_sweep(&pair, &loads, 100.0, 400.0, 4) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        let turns: Vec<f64> = sweep.iter().map(|d| d.turns).collect();
        assert_eq!(turns, vec![100.0, 200.0, 300.0, 400.0]);
        // Eq. 3.6 makes i2 proportional to 1/N: 3.277 19 A at N = 200 gives 6.554 39 A at 100
        // and 1.638 60 A at 400. The flux density at the maximum load, μ0 N i2 / (2 g0), does not
        // depend on N.
        assert!((sweep[0].bias.top_a - 6.554_39).abs() < 1e-4);
        assert!((sweep[3].bias.top_a - 1.638_60).abs() < 1e-4);
        for d in &sweep {
            assert!((d.at_max_load.flux_density_t - 0.996_72).abs() < 1e-5);
        }
    }

    #[test]
    fn ill_posed_inputs_are_refused_with_the_key() {
        let pair = PairDesign {
            bias_ratio: 1.0,
            ..PairDesign::starting_design()
        };
        let message = bias_currents(&pair, 200.0, 100.0)
            .err()
            .map(|e| e.to_string());
        assert_eq!(
            message.as_deref(),
            Some("magnet parameter bias_ratio = '1': must be at least 0 and less than 1")
        );
        let c = MagnetCircuit {
            saturation_t: -1.0,
            ..MagnetCircuit::starting_design()
        };
        let message = ForceTable::generate(&c, 1e-4, 1e-3, 10, 8.0, 10)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.contains("saturation_t = '-1'"), "{message}");
        let message =
            ForceTable::generate(&MagnetCircuit::starting_design(), 1e-4, 1e-3, 1, 8.0, 10)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
        assert!(
            message.contains("n_gap = '1': must be at least 2"),
            "{message}"
        );
        let case = LoadCase {
            actuator_pairs: 0,
            ..LoadCase {
                rotor_mass_kg: 1.0,
                housing_mass_kg: 1.0,
                gravity_m_s2: 9.81,
                dynamic_amplitude_n: 0.0,
                static_load_n: 0.0,
                actuator_pairs: 4,
            }
        };
        assert!(actuator_loads(&case).is_err());
    }
}
