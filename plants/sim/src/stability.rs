//! Levitation stability: the eigenvalues of the linearized discrete-time closed loop with the
//! notch (or the force-free rejection, see `rejection`) in place, the choice of notch depth, and
//! the loop's frequency response: the magnets' force per housing motion at the test frequency
//! (DESIGN §3 warning; thesis §4.4.3).
//!
//! The plant part is the exact discretization of the mechanics; the magnets are linearized at
//! the nominal gap and the bias currents from the force table (current gain and negative
//! stiffness per pair); the controller matrices are read off the implementation itself by
//! probing [`PairControllers::step_linear`], so the analysis cannot drift from the code that runs.

use nalgebra::linalg::Schur;
use nalgebra::{Complex, DMatrix};

use crate::control::{BASE_STATES, CONTROLLER_STATES, PairControllers};
use crate::model::{Input, z_row};
use crate::profile::{NOTCH_LADDER, NotchDepth, Rejection};
use crate::rejection::ForceFreeDesign;
use crate::rig::{EigenvaluesError, RigModel, SimError};
use crate::sensors::gap_sensor;

/// The notch chosen for a test frequency and the closed loop it gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotchChoice {
    /// Gain of the notch at the test frequency (1 = none).
    pub depth: f64,
    /// Decay rate of the slowest closed-loop pole, in 1/s.
    pub slowest_decay_1_s: f64,
    /// Frequency of that pole, in rad/s.
    pub slowest_freq_rad_s: f64,
    /// Decay rate of the slowest pole within ±50 % of the test frequency, in 1/s.
    pub near_decay_1_s: f64,
    /// The force-free rejection at the test frequency (`control.rejection = "force-free"`).
    pub rejection: Option<ForceFreeDesign>,
}

impl NotchChoice {
    pub fn none() -> Self {
        NotchChoice {
            depth: 1.0,
            slowest_decay_1_s: f64::NAN,
            slowest_freq_rad_s: f64::NAN,
            near_decay_1_s: f64::NAN,
            rejection: None,
        }
    }
}

/// A closed-loop pole in continuous-time terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole {
    pub decay_1_s: f64,
    pub freq_rad_s: f64,
}

/// Iteration cap of the Schur decomposition behind [`eigenvalues`]: the shifted QR iteration
/// needs a few iterations per eigenvalue (the closed loop here has 42), so 10 000 in all is
/// generous, and it bounds the time an ill-conditioned matrix can take.
pub const EIGEN_MAX_ITERATIONS: usize = 10_000;

/// The largest entry [`eigenvalues`] accepts: the decomposition's Householder reflections square
/// entries, which stay finite below about 1e154. Real closed loops have entries near 1.
pub const EIGEN_MAX_ENTRY: f64 = 1e150;

/// The largest one-norm of the continuous model times the sample period that is discretized:
/// the matrix exponential squares once per doubling of it (about 65 squarings here), and an
/// overflowing norm would make it square without end. Validated profiles stay below 1e15.
pub const EXP_MAX_NORM: f64 = 1e20;

/// Why the eigenvalues of a matrix could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EigenError {
    #[error("the matrix has a non-finite entry '{value}' at row {row}, column {col}")]
    NonFinite { row: usize, col: usize, value: f64 },
    #[error("the matrix has an entry '{value:e}' at row {row}, column {col}, beyond '{limit:e}'")]
    TooLarge {
        row: usize,
        col: usize,
        value: f64,
        limit: f64,
    },
    #[error("the Schur decomposition did not converge within {max_iterations} iterations")]
    NotConverged { max_iterations: usize },
    #[error(
        "the continuous model's norm times the sample period '{norm:e}' is beyond '{limit:e}', too large for an exact discretization"
    )]
    ExpNorm { norm: f64, limit: f64 },
}

/// The eigenvalues of a square matrix, by the Schur decomposition with an iteration cap.
///
/// nalgebra's plain `complex_eigenvalues` iterates without limit and never ends on some
/// non-finite or badly scaled matrices; this refuses non-finite entries and entries beyond
/// [`EIGEN_MAX_ENTRY`] up front and stops after [`EIGEN_MAX_ITERATIONS`].
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>, EigenError> {
    if let Some((i, v)) = m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(EigenError::NonFinite {
            row: i % m.nrows(),
            col: i / m.nrows(),
            value: *v,
        });
    }
    if let Some((i, v)) = m
        .iter()
        .enumerate()
        .find(|(_, v)| v.abs() > EIGEN_MAX_ENTRY)
    {
        return Err(EigenError::TooLarge {
            row: i % m.nrows(),
            col: i / m.nrows(),
            value: *v,
            limit: EIGEN_MAX_ENTRY,
        });
    }
    let schur = Schur::try_new(m.clone(), f64::EPSILON, EIGEN_MAX_ITERATIONS).ok_or(
        EigenError::NotConverged {
            max_iterations: EIGEN_MAX_ITERATIONS,
        },
    )?;
    let eig: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    // A finite matrix can still overflow inside the iteration.
    if eig.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return Err(EigenError::NotConverged {
            max_iterations: EIGEN_MAX_ITERATIONS,
        });
    }
    Ok(eig)
}

fn eigen_error(model: &RigModel, freq_rad_s: f64, depth: f64, source: EigenError) -> SimError {
    SimError::Eigenvalues(Box::new(EigenvaluesError {
        path: model.rig.source.clone(),
        bearing: model.bearing.name.clone(),
        freq_rad_s,
        depth,
        source,
    }))
}

/// The closed-loop poles at `freq_rad_s` with a notch of `depth`, for ideal sensors.
pub fn closed_loop_poles(
    model: &RigModel,
    freq_rad_s: f64,
    depth: f64,
) -> Result<Vec<Pole>, SimError> {
    closed_loop_poles_with(model, freq_rad_s, depth, &alc_plant::ErrorValues::default())
}

/// The closed-loop poles with the sensor and actuator errors `errors` (gap sensor gains,
/// offsets' effect on nothing linear, tilts; actuator locations).
pub fn closed_loop_poles_with(
    model: &RigModel,
    freq_rad_s: f64,
    depth: f64,
    errors: &alc_plant::ErrorValues,
) -> Result<Vec<Pole>, SimError> {
    let proto = model.controllers_with(freq_rad_s, depth, errors);
    let op = OperatingPoint::nominal(model);
    closed_loop(model, freq_rad_s, depth, &proto, errors, &op)?.poles(model, freq_rad_s, depth)
}

/// The linearized magnets of one pair at the nominal gap and bias currents: the current gain
/// `k_i` (N/A: top current up, bottom current down) and the negative stiffness `k_z` (N/m: z up
/// closes the top gap and opens the bottom one).
pub fn pair_linearization(model: &RigModel) -> (f64, f64) {
    pair_slopes(model, 0.0, model.bias_top_a, model.bias_bottom_a)
}

/// `(k_i, k_z)` of one pair whose actuator sits `z_m` above its nominal gaps (top gap
/// `g0 − z`, bottom `g0 + z`) with coil currents `top_a` and `bottom_a`.
fn pair_slopes(model: &RigModel, z_m: f64, top_a: f64, bottom_a: f64) -> (f64, f64) {
    let g0 = model.rig.magnets.nominal_gap_m;
    let (dfg_t, dfi_t) = model.table.slopes(g0 - z_m, top_a);
    let (dfg_b, dfi_b) = model.table.slopes(g0 + z_m, bottom_a);
    (dfi_t + dfi_b, -dfg_t - dfg_b)
}

/// The magnets linearized at an operating point: per pair, the current gain `k_i` (N/A) and
/// the negative stiffness `k_z` (N/m) of [`pair_linearization`]. The nominal point is the
/// nominal gaps at the bias currents; a rig whose gap sensors read off (Table 2's offsets of
/// ±0.1 mm on a 0.5 mm gap) is held elsewhere, with other static currents, and its slopes
/// differ by tens of percent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Current gain of each pair, in N/A.
    pub k_i_n_a: [f64; 4],
    /// Negative stiffness of each pair, in N/m.
    pub k_z_n_m: [f64; 4],
}

impl OperatingPoint {
    /// The nominal gaps at the bias currents.
    pub fn nominal(model: &RigModel) -> Self {
        let (k_i, k_z) = pair_linearization(model);
        OperatingPoint {
            k_i_n_a: [k_i; 4],
            k_z_n_m: [k_z; 4],
        }
    }

    /// Each pair's actuator `z_m[p]` above its nominal gaps, with coil currents `top_a[p]` and
    /// `bottom_a[p]`.
    pub fn at(model: &RigModel, z_m: &[f64; 4], top_a: &[f64; 4], bottom_a: &[f64; 4]) -> Self {
        let s: [(f64, f64); 4] =
            std::array::from_fn(|p| pair_slopes(model, z_m[p], top_a[p], bottom_a[p]));
        OperatingPoint {
            k_i_n_a: s.map(|(k_i, _)| k_i),
            k_z_n_m: s.map(|(_, k_z)| k_z),
        }
    }
}

/// The linearized discrete closed loop: `[x; ξ]_{k+1} = M [x; ξ]_k` with `x` the mechanics'
/// state and `ξ` the controllers' states in the rigid-body channels (and the rejection's states,
/// if any), plus the rows and columns the frequency responses need.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    /// The closed-loop matrix.
    pub m: DMatrix<f64>,
    /// Number of mechanical states (the first rows of `m`).
    pub n_plant: usize,
    /// Row giving the magnets' total z force on the housing at a sample, in newtons.
    pub force_row: DMatrix<f64>,
    /// Column of a cancellation-shaker force (held over the step), in newtons.
    pub shaker_col: DMatrix<f64>,
}

/// Index of the housing's z displacement in the mechanics' state.
pub const HOUSING_Z_STATE: usize = 8;

/// Number of controller states per rigid channel kept by [`closed_loop`] (PID 3, notch 2,
/// amplifier 1).
const RIGID_CHANNEL_STATES: usize = 6;

/// The closed loop of the mechanics with the controllers `proto` (their matrices read off
/// [`PairControllers::step_linear`]); `depth` only names the notch in errors.
pub fn closed_loop(
    model: &RigModel,
    freq_rad_s: f64,
    depth: f64,
    proto: &PairControllers,
    errors: &alc_plant::ErrorValues,
    op: &OperatingPoint,
) -> Result<ClosedLoop, SimError> {
    let rig = &model.rig;
    let dt = rig.dt_s();
    // The matrix exponential squares once per doubling of the norm: an infinite norm would
    // never end, so a non-finite continuous model (or frequency) stops here.
    if !freq_rad_s.is_finite() {
        return Err(eigen_error(
            model,
            freq_rad_s,
            depth,
            EigenError::NonFinite {
                row: 0,
                col: 0,
                value: freq_rad_s,
            },
        ));
    }
    for m in [&model.a, &model.b] {
        if let Some((i, v)) = m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(eigen_error(
                model,
                freq_rad_s,
                depth,
                EigenError::NonFinite {
                    row: i % m.nrows(),
                    col: i / m.nrows(),
                    value: *v,
                },
            ));
        }
    }
    let norm = (model.a.abs().row_sum().max() + model.b.abs().row_sum().max()) * dt
        + freq_rad_s.abs() * dt;
    if norm.is_nan() || norm > EXP_MAX_NORM {
        return Err(eigen_error(
            model,
            freq_rad_s,
            depth,
            EigenError::ExpNorm {
                norm,
                limit: EXP_MAX_NORM,
            },
        ));
    }
    let held = model.discretized(0.0);
    let (phi, gam) = (&held.0, &held.1);
    let n = phi.nrows();
    // Magnet linearization per pair at the operating point.
    let g0 = rig.magnets.nominal_gap_m;
    let k_i = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&op.k_i_n_a));
    let k_z = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&op.k_z_n_m));
    // Rows over the state: actuator z (4) and gap readings (4).
    let mut c_act = DMatrix::zeros(4, n);
    let mut c_gap = DMatrix::zeros(4, n);
    let mut p = DMatrix::zeros(n, 4); // Γ of the generalized inputs times the pair's z row
    for i in 0..4 {
        let a = rig.actuators_m[i];
        let row = z_row([
            a[0] + errors.actuator_offset_x_m[i],
            a[1] + errors.actuator_offset_y_m[i],
            a[2],
        ]);
        let (srow, _) = gap_sensor(rig.gap_sensors_m[i], g0, errors, i);
        for j in 0..6 {
            c_act[(i, 6 + j)] = row[j];
            c_gap[(i, 6 + j)] = srow[j];
        }
        for r in 0..n {
            p[(r, i)] = gam[(r, Input::HousingZ as usize)] * row[2]
                + gam[(r, Input::HousingAlpha as usize)] * row[3]
                + gam[(r, Input::HousingBeta as usize)] * row[4];
        }
    }
    // Controller (input: gap error = −reading deviation; output: control current).
    let probe = |state: &[f64; CONTROLLER_STATES], e: [f64; 4]| {
        let mut c: PairControllers = proto.clone();
        c.set_state(state);
        let out = c.step_linear(e);
        (c.state(), out)
    };
    // Today's controller has no rejection states: its matrices are exactly those of the base
    // states, as before the rejection existed.
    let nc = if proto.rejection.is_some() {
        CONTROLLER_STATES
    } else {
        BASE_STATES
    };
    let mut ac = DMatrix::zeros(nc, nc);
    let mut cc = DMatrix::zeros(4, nc);
    let mut bc = DMatrix::zeros(nc, 4);
    let mut dc = DMatrix::zeros(4, 4);
    for j in 0..nc {
        let mut s = [0.0; CONTROLLER_STATES];
        s[j] = 1.0;
        let (s1, out) = probe(&s, [0.0; 4]);
        for i in 0..nc {
            ac[(i, j)] = s1[i];
        }
        for i in 0..4 {
            cc[(i, j)] = out[i];
        }
    }
    for j in 0..4 {
        let mut e = [0.0; 4];
        e[j] = 1.0;
        let (s1, out) = probe(&[0.0; CONTROLLER_STATES], e);
        for i in 0..nc {
            bc[(i, j)] = s1[i];
        }
        for i in 0..4 {
            dc[(i, j)] = out[i];
        }
    }
    // Restrict the controller to the rigid-body channels: its twist channel (the + − + −
    // pattern of the four loops) is driven by nothing (rigid motion reads no twist, and its
    // integrator input has the twist removed) and drives nothing (twist forces make no net force
    // or moment), so it only adds the integrator's pole at z = 1, which is not an instability.
    let basis = crate::control::rigid_basis(model.twist);
    // The rejection's states already live in the rigid channels: they are kept as they are.
    let nr = 3 * RIGID_CHANNEL_STATES + (nc - BASE_STATES);
    let mut t = DMatrix::zeros(nc, nr);
    for ch in 0..3 {
        for st in 0..RIGID_CHANNEL_STATES {
            for pair in 0..4 {
                t[(6 * pair + st, 6 * ch + st)] = basis[(pair, ch)];
            }
        }
    }
    for j in BASE_STATES..nc {
        t[(j, j - BASE_STATES + 3 * RIGID_CHANNEL_STATES)] = 1.0;
    }
    let ac = t.transpose() * &ac * &t;
    let bc = t.transpose() * &bc;
    let cc = &cc * &t;
    let nc = nr;
    // e = −C_gap x; i = C_c ξ + D_c e; f = K_i i + K_z C_act x; x' = Φ x + P f.
    let c_e = -&c_gap;
    let force_x = &k_z * &c_act + &k_i * (&dc * &c_e);
    let force_xi = &k_i * &cc;
    let top_left = phi + &p * &force_x;
    let top_right = &p * &force_xi;
    let bottom_left = &bc * &c_e;
    let mut m = DMatrix::zeros(n + nc, n + nc);
    m.view_mut((0, 0), (n, n)).copy_from(&top_left);
    m.view_mut((0, n), (n, nc)).copy_from(&top_right);
    m.view_mut((n, 0), (nc, n)).copy_from(&bottom_left);
    m.view_mut((n, n), (nc, nc)).copy_from(&ac);
    // f = K_z C_act x + K_i (D_c e + C_c ξ), summed over the pairs.
    let ones = DMatrix::from_element(1, 4, 1.0);
    let mut force_row = DMatrix::zeros(1, n + nc);
    force_row
        .view_mut((0, 0), (1, n))
        .copy_from(&(&ones * &force_x));
    force_row
        .view_mut((0, n), (1, nc))
        .copy_from(&(&ones * &force_xi));
    let mut shaker_col = DMatrix::zeros(n + nc, 1);
    shaker_col
        .view_mut((0, 0), (n, 1))
        .copy_from(&gam.columns(Input::CancellationCos as usize, 1));
    Ok(ClosedLoop {
        m,
        n_plant: n,
        force_row,
        shaker_col,
    })
}

impl ClosedLoop {
    /// The closed-loop poles in continuous-time terms (poles at z = 0, pure delays, left out).
    pub fn poles(
        &self,
        model: &RigModel,
        freq_rad_s: f64,
        depth: f64,
    ) -> Result<Vec<Pole>, SimError> {
        let dt = model.rig.dt_s();
        let eig = eigenvalues(&self.m).map_err(|e| eigen_error(model, freq_rad_s, depth, e))?;
        Ok(eig
            .into_iter()
            .filter(|z| z.norm() > 1e-12)
            .map(|z| Pole {
                decay_1_s: -z.norm().ln() / dt,
                freq_rad_s: z.arg().abs() / dt,
            })
            .collect())
    }

    /// The steady-state response `(zI − M)⁻¹ b` to a sinusoidal input column `b` at
    /// `freq_rad_s` (z = e^{jω dt}), or `None` if `zI − M` is singular there.
    pub fn response(
        &self,
        b: &DMatrix<f64>,
        freq_rad_s: f64,
        dt_s: f64,
    ) -> Option<DMatrix<Complex<f64>>> {
        let z = Complex::from_polar(1.0, freq_rad_s * dt_s);
        let n = self.m.nrows();
        let a = DMatrix::from_fn(n, n, |i, j| {
            let d = if i == j { z } else { Complex::new(0.0, 0.0) };
            d - Complex::new(self.m[(i, j)], 0.0)
        });
        let bc = b.map(|v| Complex::new(v, 0.0));
        a.lu().solve(&bc)
    }

    /// The magnets' z force at `freq_rad_s` per metre of housing z motion at `freq_rad_s`, with
    /// the housing shaken by the cancellation shaker (complex: its phase is the force's lead on
    /// the motion), or `None` at a singular frequency.
    pub fn magnet_force_per_z(&self, freq_rad_s: f64, dt_s: f64) -> Option<Complex<f64>> {
        let x = self.response(&self.shaker_col, freq_rad_s, dt_s)?;
        let f: Complex<f64> = (0..x.nrows())
            .map(|i| x[(i, 0)] * self.force_row[(0, i)])
            .sum();
        Some(f / x[(HOUSING_Z_STATE, 0)])
    }
}
/// The slowest pole and the slowest near `freq_rad_s` (within ±50 %), with no rejection.
pub(crate) fn summarize(poles: &[Pole], freq_rad_s: f64, depth: f64) -> NotchChoice {
    let slowest = poles
        .iter()
        .copied()
        .min_by(|a, b| a.decay_1_s.total_cmp(&b.decay_1_s))
        .unwrap_or(Pole {
            decay_1_s: f64::NAN,
            freq_rad_s: f64::NAN,
        });
    let near = poles
        .iter()
        .filter(|p| (p.freq_rad_s - freq_rad_s).abs() <= 0.5 * freq_rad_s)
        .map(|p| p.decay_1_s)
        .fold(f64::INFINITY, f64::min);
    NotchChoice {
        depth,
        slowest_decay_1_s: slowest.decay_1_s,
        slowest_freq_rad_s: slowest.freq_rad_s,
        near_decay_1_s: near,
        rejection: None,
    }
}

/// The levitation's rejection of `freq_rad_s` (see [`RigModel::notch_for`]): the notch, or the
/// force-free rejection, as `control.rejection` says.
///
/// Below about 80 rad/s (the PID's integral corner `ki/kp` is 91 rad/s) no force-free design of
/// the ladder is stable: the loop's response from added current to magnet force is small there,
/// so the gain that inverts it is large and destabilizes the derivative's high-frequency poles
/// (at 10 rad/s the best design has a pole growing at 6590 1/s near 12 400 rad/s). Rather than
/// refuse a frequency the plant declares in its range, the force-free variant falls back there
/// to the notch of eq. 4.19 with the notch's own margins (no force-free rate or phase in
/// `alc check --json`); all thesis frequencies, 120–2750 rad/s, get the force-free loop.
pub fn choose_notch(model: &RigModel, freq_rad_s: f64) -> Result<NotchChoice, SimError> {
    match model.rig.control.rejection {
        Rejection::Notch => choose_notch_depth(model, freq_rad_s),
        Rejection::ForceFree => match crate::rejection::choose_force_free(model, freq_rad_s) {
            Err(SimError::Unstable(_)) => choose_notch_depth(model, freq_rad_s),
            other => other,
        },
    }
}

/// The magnets' z force at `freq_rad_s` per µm of housing z motion at `freq_rad_s`, in N/µm,
/// from the linearized closed loop with `choice` (ideal sensors), the housing shaken by the
/// cancellation shaker.
pub fn magnet_force_n_per_um(
    model: &RigModel,
    freq_rad_s: f64,
    choice: &NotchChoice,
) -> Result<f64, SimError> {
    magnet_force_n_per_um_with(
        model,
        freq_rad_s,
        choice,
        &alc_plant::ErrorValues::default(),
        &OperatingPoint::nominal(model),
    )
}

/// [`magnet_force_n_per_um`] on the rig with `errors` held at `op`, with the notch depth and
/// the rejection of `choice`.
pub fn magnet_force_n_per_um_with(
    model: &RigModel,
    freq_rad_s: f64,
    choice: &NotchChoice,
    errors: &alc_plant::ErrorValues,
    op: &OperatingPoint,
) -> Result<f64, SimError> {
    let mut proto = model.controllers_with(freq_rad_s, choice.depth, errors);
    proto.set_rejection(choice.rejection);
    let cl = closed_loop(model, freq_rad_s, choice.depth, &proto, errors, op)?;
    let f = cl
        .magnet_force_per_z(freq_rad_s, model.rig.dt_s())
        .ok_or_else(|| {
            SimError::Unstable(format!(
                "{}: the levitation loop has a pole on the unit circle at {freq_rad_s} rad/s",
                model.rig.source.display()
            ))
        })?;
    Ok(f.norm() * 1e-6)
}

/// The deepest notch of eq. 4.19 that keeps the margins (`control.rejection = "notch"`).
fn choose_notch_depth(model: &RigModel, freq_rad_s: f64) -> Result<NotchChoice, SimError> {
    let margin = model.rig.control.stability_margin_1_s;
    // Poles near ω ring into the synchronous measurement: the notch must not make them slower
    // than the near margin, or than they are without a notch.
    let bare = summarize(&closed_loop_poles(model, freq_rad_s, 1.0)?, freq_rad_s, 1.0);
    let near_margin = model
        .rig
        .control
        .notch_pole_margin_1_s
        .min(bare.near_decay_1_s);
    let candidates: Vec<f64> = match model.rig.control.notch_depth {
        NotchDepth::Fixed(d) => vec![d],
        NotchDepth::Auto => NOTCH_LADDER.to_vec(),
    };
    let mut best: Option<NotchChoice> = None;
    let mut last = None;
    for d in candidates {
        let choice = summarize(&closed_loop_poles(model, freq_rad_s, d)?, freq_rad_s, d);
        last = Some(choice);
        if choice.slowest_decay_1_s >= margin
            && (choice.depth >= 1.0 || choice.near_decay_1_s >= near_margin)
        {
            best = Some(choice);
        } else if model.rig.control.notch_depth == NotchDepth::Auto {
            break;
        }
    }
    best.ok_or_else(|| {
        let detail = last
            .map(|c| {
                format!(
                    "with notch depth '{}' the slowest closed-loop pole decays at '{:.3} 1/s' (at {:.0} rad/s) and the slowest near the test frequency at '{:.3} 1/s'; the margins are '{margin} 1/s' and '{near_margin:.3} 1/s'",
                    c.depth, c.slowest_decay_1_s, c.slowest_freq_rad_s, c.near_decay_1_s
                )
            })
            .unwrap_or_default();
        SimError::Unstable(format!(
            "{}: key 'control.notch_depth': the levitation loop is not stable enough at {freq_rad_s} rad/s: {detail}",
            model.rig.source.display()
        ))
    })
}
