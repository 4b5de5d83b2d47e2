//! Design utilities: sizing the magnet pairs (thesis §3.3.2, eq. 3.3–3.6, Figure 3.10) and
//! matching bearing stiffness between rigs by natural frequency (thesis §5.1.1, eq. 5.1,
//! Tables 3–4).
//!
//! [`design_magnets`] takes a rig profile and the design load, and returns the loads of
//! eq. 3.3–3.4, the minimum pole area of eq. 3.5 with a safety factor, the top and bottom bias
//! currents of eq. 3.6 over a sweep of turn counts with the margin to saturation, a Markdown
//! table, an SVG plot like Figure 3.10 and the force-table CSV that the simulation can load
//! (`magnets.table_csv` of a rig profile). [`design_stiffness`] applies eq. 5.1.
//!
//! This module is deliberately thin: the equations live in `alc_sim::magnet`, and this module
//! only arranges them as the thesis's design utility does. It does no file I/O (the caller
//! writes the strings) and knows nothing of campaigns.

use alc_sim::magnet::{
    self, ActuatorLoads, ForceTable, LoadCase, MagnetCircuit, MagnetError, PairDesign, TurnsDesign,
};
use alc_sim::profile::RigConfig;

use crate::plot::{Axis, Figure, LegendPosition, Series};

/// Why a design cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    /// A design parameter or the rig's magnet data is out of range.
    #[error("magnet design for rig '{rig}'")]
    Magnet {
        rig: String,
        #[source]
        source: MagnetError,
    },
    /// A stiffness-matching input is not physical.
    #[error("stiffness matching: {key} '{value}' must be finite and greater than zero")]
    Stiffness { key: &'static str, value: f64 },
}

/// Options of [`design_magnets`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnetDesignOptions {
    /// Amplitude of the dynamic excitation the magnets must carry, in newtons (thesis: 350 N).
    pub dynamic_amplitude_n: f64,
    /// Static preload of the excitation shaker, in newtons; `None` takes the rig's
    /// `shakers.design_preload_n`.
    pub static_load_n: Option<f64>,
    /// Safety factor η of eq. 3.5, dimensionless.
    pub safety_factor: f64,
    /// Fewest turns of the sweep.
    pub turns_min: f64,
    /// Most turns of the sweep.
    pub turns_max: f64,
    /// Points of the sweep, both ends included.
    pub turns_points: usize,
}

impl Default for MagnetDesignOptions {
    /// 350 N dynamic, the rig's design preload, η = 2, 100 to 400 turns in 31 points.
    fn default() -> Self {
        Self {
            dynamic_amplitude_n: 350.0,
            static_load_n: None,
            safety_factor: 2.0,
            turns_min: 100.0,
            turns_max: 400.0,
            turns_points: 31,
        }
    }
}

/// The result of [`design_magnets`].
#[derive(Debug, Clone, PartialEq)]
pub struct MagnetDesign {
    /// The load case used.
    pub case: LoadCase,
    /// The loads of eq. 3.3–3.4, total and per pair.
    pub loads: ActuatorLoads,
    /// The minimum pole area of one actuator with the safety factor (eq. 3.5), in m².
    pub min_pole_area_m2: f64,
    /// The rig's pole area, in m².
    pub pole_area_m2: f64,
    /// The bias currents (RMS load) and the saturation margin (maximum load) over the sweep.
    pub sweep: Vec<TurnsDesign>,
    /// The same at the rig's own number of turns.
    pub at_rig_turns: TurnsDesign,
    /// The report as a Markdown document (loads, area, and the sweep as a table).
    pub markdown: String,
    /// Bias currents against turns, with the saturation current, as an SVG document.
    pub svg: String,
    /// The force table of the rig's circuit, as CSV the simulation loads (`magnets.table_csv`).
    pub force_table_csv: String,
}

impl MagnetDesign {
    /// The sweep point with the most turns whose margin to saturation at the maximum load is
    /// still positive, if any.
    pub fn saturating_turns_bound(&self) -> Option<&TurnsDesign> {
        self.sweep
            .iter()
            .filter(|d| d.at_max_load.margin > 0.0)
            .max_by(|a, b| a.turns.total_cmp(&b.turns))
    }
}

/// The top coil current at which the linear flux density `μ0 N i / (2 g0)` reaches `B_sat`, in
/// amperes.
pub fn saturation_current_a(pair: &PairDesign, turns: f64) -> f64 {
    2.0 * pair.nominal_gap_m * pair.saturation_t / (magnet::MU0_H_M * turns)
}

/// Designs the magnet pairs of `rig` for the load in `opts` (thesis §3.3.2 and Figure 3.10).
pub fn design_magnets(
    rig: &RigConfig,
    opts: &MagnetDesignOptions,
) -> Result<MagnetDesign, DesignError> {
    let wrap = |source| DesignError::Magnet {
        rig: rig.name.clone(),
        source,
    };
    let m = &rig.magnets;
    let case = LoadCase {
        rotor_mass_kg: rig.rotor.mass_kg,
        housing_mass_kg: rig.housing.mass_kg,
        gravity_m_s2: rig.gravity_m_s2,
        dynamic_amplitude_n: opts.dynamic_amplitude_n,
        static_load_n: opts.static_load_n.unwrap_or(rig.design_preload_n),
        actuator_pairs: rig.actuators_m.len(),
    };
    let loads = magnet::actuator_loads(&case).map_err(wrap)?;
    let min_pole_area_m2 =
        magnet::min_pole_area_m2(loads.max_per_pair_n, m.saturation_t, opts.safety_factor)
            .map_err(wrap)?;
    let pair = PairDesign {
        nominal_gap_m: m.nominal_gap_m,
        pole_area_m2: m.pole_area_m2,
        fringing: m.fringing,
        saturation_t: m.saturation_t,
        bias_ratio: m.bias_ratio,
    };
    let sweep = magnet::bias_sweep(
        &pair,
        &loads,
        opts.turns_min,
        opts.turns_max,
        opts.turns_points,
    )
    .map_err(wrap)?;
    let at_rig_turns = magnet::design_for_turns(&pair, &loads, m.turns).map_err(wrap)?;
    let circuit = MagnetCircuit {
        turns: m.turns,
        pole_area_m2: m.pole_area_m2,
        fringing: m.fringing,
        saturation_t: m.saturation_t,
        saturation_sharpness: m.saturation_sharpness,
    };
    let table = ForceTable::generate(
        &circuit,
        m.table_gap_min_m,
        m.table_gap_max_m,
        m.table_gap_points,
        m.current_limit_a,
        m.table_current_points,
    )
    .map_err(wrap)?;
    let markdown = magnet_markdown(
        rig,
        opts,
        &case,
        &loads,
        min_pole_area_m2,
        &sweep,
        &at_rig_turns,
    );
    let svg = magnet_svg(rig, &pair, &sweep);
    Ok(MagnetDesign {
        case,
        loads,
        min_pole_area_m2,
        pole_area_m2: m.pole_area_m2,
        sweep,
        at_rig_turns,
        markdown,
        svg,
        force_table_csv: table.to_csv_string(),
    })
}

fn magnet_markdown(
    rig: &RigConfig,
    opts: &MagnetDesignOptions,
    case: &LoadCase,
    loads: &ActuatorLoads,
    min_area_m2: f64,
    sweep: &[TurnsDesign],
    at_rig: &TurnsDesign,
) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "# Magnet design for rig '{}' (thesis 3.3.2)\n", rig.name);
    let _ = writeln!(s, "| quantity | value |\n|---|---|");
    let rows = [
        (
            "rotor + housing mass (kg)",
            case.rotor_mass_kg + case.housing_mass_kg,
        ),
        ("dynamic amplitude A_ex (N)", case.dynamic_amplitude_n),
        ("static preload F_st (N)", case.static_load_n),
        ("static load, all pairs (N)", loads.static_total_n),
        ("maximum load, all pairs, eq. 3.3 (N)", loads.max_total_n),
        ("RMS load, all pairs, eq. 3.4 (N)", loads.rms_total_n),
        ("maximum load per pair (N)", loads.max_per_pair_n),
        ("RMS load per pair (N)", loads.rms_per_pair_n),
        ("safety factor η", opts.safety_factor),
        ("minimum pole area, eq. 3.5 (cm²)", min_area_m2 * 1e4),
        ("rig pole area (cm²)", rig.magnets.pole_area_m2 * 1e4),
        ("rig turns", rig.magnets.turns),
        ("rig top bias, eq. 3.6 (A)", at_rig.bias.top_a),
        ("rig bottom bias, eq. 3.6 (A)", at_rig.bias.bottom_a),
        (
            "rig flux at maximum load (T)",
            at_rig.at_max_load.flux_density_t,
        ),
        (
            "rig margin to saturation (%)",
            100.0 * at_rig.at_max_load.margin,
        ),
    ];
    for (k, v) in rows {
        let _ = writeln!(s, "| {k} | {v:.4} |");
    }
    let verdict = if rig.magnets.pole_area_m2 >= min_area_m2 {
        "meets"
    } else {
        "is below"
    };
    let _ = writeln!(
        s,
        "\nThe rig's pole area {verdict} the minimum of eq. 3.5.\n\n\
         | turns | top bias (A) | bottom bias (A) | top current at max load (A) | flux at max load (T) | margin to saturation (%) |\n\
         |---|---|---|---|---|---|"
    );
    for d in sweep {
        let _ = writeln!(
            s,
            "| {:.0} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} |",
            d.turns,
            d.bias.top_a,
            d.bias.bottom_a,
            d.at_max_load.currents.top_a,
            d.at_max_load.flux_density_t,
            100.0 * d.at_max_load.margin
        );
    }
    s
}

fn magnet_svg(rig: &RigConfig, pair: &PairDesign, sweep: &[TurnsDesign]) -> String {
    let turns: Vec<f64> = sweep.iter().map(|d| d.turns).collect();
    let top: Vec<f64> = sweep.iter().map(|d| d.bias.top_a).collect();
    let bottom: Vec<f64> = sweep.iter().map(|d| d.bias.bottom_a).collect();
    let peak: Vec<f64> = sweep.iter().map(|d| d.at_max_load.currents.top_a).collect();
    let sat: Vec<f64> = turns
        .iter()
        .map(|n| saturation_current_a(pair, *n))
        .collect();
    Figure::new(
        format!(
            "Bias currents against turns, rig '{}' (Figure 3.10)",
            rig.name
        ),
        720.0,
        460.0,
    )
    .x_axis(Axis::linear("turns N"))
    .y_axis(Axis::log("current (A)"))
    .line(Series::new("top bias i2 (RMS load)", turns.clone(), top))
    .line(Series::new(
        "bottom bias i1 (RMS load)",
        turns.clone(),
        bottom,
    ))
    .line(Series::new(
        "top current at maximum load",
        turns.clone(),
        peak,
    ))
    .line(Series::new("saturation current", turns, sat))
    .legend(LegendPosition::TopRight)
    .render()
}

/// Stiffness matching by natural frequency (thesis eq. 5.1, `k (m1 + m2) = m1 m2 ωn²`).
///
/// Returns the natural frequency of the two-mass system `from_masses_kg` joined by
/// `stiffness_n_m`, in rad/s, and the stiffness that gives `to_masses_kg` the same natural
/// frequency, in N/m.
pub fn design_stiffness(
    from_masses_kg: (f64, f64),
    stiffness_n_m: f64,
    to_masses_kg: (f64, f64),
) -> Result<(f64, f64), DesignError> {
    for (key, value) in [
        ("from_masses_kg[0]", from_masses_kg.0),
        ("from_masses_kg[1]", from_masses_kg.1),
        ("stiffness_n_m", stiffness_n_m),
        ("to_masses_kg[0]", to_masses_kg.0),
        ("to_masses_kg[1]", to_masses_kg.1),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(DesignError::Stiffness { key, value });
        }
    }
    let (m1, m2) = from_masses_kg;
    let omega_sq = stiffness_n_m * (m1 + m2) / (m1 * m2);
    let (n1, n2) = to_masses_kg;
    Ok((omega_sq.sqrt(), n1 * n2 * omega_sq / (n1 + n2)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// Truncates to two significant digits, as Table 4 prints its stiffnesses (2.77e7 is
    /// printed "2.7E7" and 1.38e8 "1.3E8").
    fn two_digits_truncated(x: f64) -> f64 {
        let e = x.log10().floor() - 1.0;
        (x / 10f64.powf(e)).floor() * 10f64.powf(e)
    }

    #[test]
    fn table_4_is_reproduced() {
        let ffbtr = (60.0, 50.0);
        let alctr = (22.319, 20.870);
        let (w_low, k_low) = design_stiffness(ffbtr, 7.0e7, alctr).unwrap();
        let (w_high, k_high) = design_stiffness(ffbtr, 3.5e8, alctr).unwrap();
        assert_eq!(w_low.round(), 1602.0, "{w_low}");
        assert_eq!(w_high.round(), 3582.0, "{w_high}");
        assert!((two_digits_truncated(k_low) - 2.7e7).abs() < 1.0, "{k_low}");
        assert!(
            (two_digits_truncated(k_high) - 1.3e8).abs() < 1.0,
            "{k_high}"
        );
        // Hand calculation: 7e7 · 110 / 3000 = 2.5667e6 rad²/s²; 22.319 · 20.870 / 43.189 kg.
        let w2: f64 = 7.0e7 * 110.0 / 3000.0;
        assert!((w_low - w2.sqrt()).abs() < 1e-9);
        assert!((k_low - 22.319 * 20.870 / 43.189 * w2).abs() < 1e-3);
        assert!(design_stiffness((0.0, 1.0), 1.0, (1.0, 1.0)).is_err());
    }

    fn rig() -> RigConfig {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles/rig/alctr-2017.toml");
        RigConfig::load(&p).unwrap()
    }

    #[test]
    fn equations_3_3_to_3_6_match_hand_calculations() {
        let rig = rig();
        let d = design_magnets(&rig, &MagnetDesignOptions::default()).unwrap();
        // Eq. 3.3–3.4 by hand: (22.319 + 20.870) · 9.80665 + 175 N static.
        let weight: f64 = (22.319 + 20.870) * 9.80665;
        let st = weight + 175.0;
        let max = st + 350.0;
        let rms = (st * st + 350.0 * 350.0 / 2.0).sqrt();
        assert!((d.loads.max_total_n - max).abs() < 1e-9);
        assert!((d.loads.rms_per_pair_n - rms / 4.0).abs() < 1e-9);
        assert!((max - 948.54).abs() < 0.01, "{max}");
        // Eq. 3.5: η f_max μ0 / B² = 2 · 237.13 · 4π·1e-7 / 1.5² ≈ 2.649 cm².
        let mu0 = 4.0 * std::f64::consts::PI * 1e-7;
        let area = 2.0 * (max / 4.0) * mu0 / (1.5 * 1.5);
        assert!((d.min_pole_area_m2 - area).abs() < 1e-15);
        assert!((area * 1e4 - 2.649).abs() < 1e-3, "{area}");
        // Eq. 3.6 at 200 turns, 4 cm², g0 = 0.5 mm, r = 0.5:
        // ε μ0 A N² / (4 g0²) = 20.106 N/A², i2 = sqrt(F / (20.106 · 0.75)).
        let coef: f64 = mu0 * 4e-4 * 200.0 * 200.0 / (4.0 * 5e-4 * 5e-4);
        let i2 = (rms / 4.0 / (coef * 0.75)).sqrt();
        assert!((coef - 20.106).abs() < 1e-3);
        assert!((d.at_rig_turns.bias.top_a - i2).abs() < 1e-12);
        assert!((d.at_rig_turns.bias.bottom_a - 0.5 * i2).abs() < 1e-12);
        assert!((i2 - 3.277).abs() < 1e-3, "{i2}");
        // Margin: B = μ0 N i2(max) / (2 g0) against 1.5 T.
        let i2_max = (max / 4.0 / (coef * 0.75)).sqrt();
        let b = mu0 * 200.0 * i2_max / (2.0 * 5e-4);
        assert!((d.at_rig_turns.at_max_load.margin - (1.0 - b / 1.5)).abs() < 1e-12);
        // Bias falls as 1/N over the sweep.
        let first = &d.sweep[0];
        let last = &d.sweep[d.sweep.len() - 1];
        assert!((first.bias.top_a * first.turns - last.bias.top_a * last.turns).abs() < 1e-9);
    }

    #[test]
    fn magnet_design_gives_a_table_a_plot_and_a_loadable_force_table() {
        let rig = rig();
        let d = design_magnets(&rig, &MagnetDesignOptions::default()).unwrap();
        assert_eq!(d.sweep.len(), 31);
        assert!(d.markdown.contains("| 200 |"), "{}", d.markdown);
        assert!(d.markdown.contains("eq. 3.5"));
        assert!(d.svg.starts_with("<svg") || d.svg.contains("<svg"));
        assert!(d.svg.contains("saturation current"));
        let table =
            ForceTable::from_csv_str(&d.force_table_csv, std::path::Path::new("t.csv")).unwrap();
        assert_eq!(table.n_gap(), rig.magnets.table_gap_points);
        assert!(d.pole_area_m2 >= d.min_pole_area_m2);
        assert!(d.saturating_turns_bound().is_some());
    }
}
