//! Force-free rejection of the test frequency: a synchronous loop on the magnets' estimated force
//! (the generalized notch of Herzog et al. 1996, "Unbalance compensation using generalized notch
//! filters in the multivariable feedback of magnetic bearings"), the `control.rejection =
//! "force-free"` variant of the levitation controller.
//!
//! The thesis asks that the magnets exert no force at the test frequency ω (§4.4.3). A notch on
//! the control current (eq. 4.19) cannot give that: inside the PID's bandwidth (crossover near
//! 900 rad/s) a deep notch destabilizes the loop, so the pre-flight picks no notch at most thesis
//! frequencies, and even a perfect notch leaves the bias flux's negative stiffness `k_z` acting
//! at ω. This loop instead drives the control current at ω so that the linearized pair force
//! `k_i i + k_z z` has no component at ω:
//!
//! - each sample it estimates the force every pair made over the last step from the previous gap
//!   errors (the actuator's z from the four gap sensors by the rigid-body fit) and the delivered
//!   currents, and projects it on the three rigid channels (z, α, β) of the loops;
//! - it passes that estimate `ρ` through a first-order high-pass `H` (corner ω/5, so a constant
//!   force, the static load, moves nothing; a plain difference would lift the high frequencies
//!   by 2/(ωΔt) relative to ω and destabilize the loop at low ω) and integrates it in a rotating
//!   frame: per channel a complex phasor `B`, `B_{k+1} = e^{jωΔt} (B_k + G (Hρ)_k)`, whose real
//!   part is the current it adds to the amplifiers' commands. Its poles are exactly `e^{±jωΔt}`: infinite gain at ω, so in the
//!   closed loop the estimated force at ω is driven to zero;
//! - the 3 × 3 complex gain `G = −2 μ Δt e^{jψ} [H(e^{jωΔt}) T(e^{jωΔt})]⁻¹` comes from the
//!   loop's own response `T` at ω from the added current to the estimated force (with the PID
//!   loop closed: the current gain times the loop's sensitivity). Averaged over a period, every
//!   channel's phasor then converges at the rate `μ cos ψ`, whatever the phase of the
//!   sensitivity at ω: this is what keeps the loop stable with ω inside its bandwidth, where a
//!   plain notch is not. The phase `ψ` steers the rejection's pull on the nearby lightly damped
//!   modes (see [`PHASE_GRID_DEG`]).
//!
//! `T` and the closed loop are read off this implementation by the stability pre-flight
//! (`stability::closed_loop`), which tries the rates of [`RATE_LADDER_1_S`] fastest first, each
//! with the phases of [`PHASE_GRID_DEG`] smallest first, and keeps the first design that meets
//! the profile's margins: every pole decays at `control.stability_margin_1_s` or faster, and the
//! poles within ±50 % of ω (the rejection's own among them) at `control.notch_pole_margin_1_s`
//! or faster (or at [`NEAR_SLACK`] of their rate without rejection, if that is slower). Where no
//! rate keeps the near-ω margin, the stable design whose slowest pole near ω is fastest is kept
//! (the soft bearing at 205–440 rad/s, where the housing's own mode near ω decays at 3.5 1/s);
//! where none is stable, the profile is refused naming `control.rejection`.
//!
//! The loop also takes the shakers' commanded forces forward (issue 16 item 5, issue 17 item 6):
//! the controller that generates the shakers' sinusoids knows them, and in steady state the
//! added current at ω is a linear function of them, `I = −T⁻¹ T_s S` (`T_s`: the loop's response
//! at ω from each shaker's force phasor to the estimated force, with the rejection open). The
//! rig adds that current as the shakers' forces change, so the phasors `B` start each change at
//! their steady state and only trim what the linearization misses. The steady state is the
//! loop's own (the integrator at ω still drives the estimated force to zero); what changes is
//! the transient. Beside the soft bearing's rocking modes (housing tilt about y with x, 284
//! rad/s, and about x with y, 360 rad/s, decaying at 3.5 and 4.5 1/s with the PID alone) the
//! rejection's own poles at 205–440 rad/s decay at only 1.6–3.3 1/s, and without the feedforward
//! every change of the shakers' forces rang in those poles for seconds: a soft 300 rad/s run
//! took 14.9 s of plant time, with it 8.4 s (the thesis campaign: 68,948 s to 52,811 s, the same
//! failures). On a real rig `T_s` would be measured at each frequency as `T` would (the
//! converged rejection current per newton of shaker force); here both are read off the
//! linearized loop at the operating point, errors included ([`at_operating_point`]). The
//! pre-flight's design has no feedforward: it acts as an input of the loop, not on its poles.
//!
//! The pre-flight designs at the nominal gaps and bias currents, the linearization of the
//! stability analysis; on the nominal rig the residual at ω is below 0.001 N/µm (tests below).
//! A rig whose gap sensors read off (Table 2's ±0.1 mm) is held elsewhere, where the slopes
//! differ by tens of percent: there the nominal estimate leaves the magnets pushing 0.16–0.65
//! N/µm at ω, enough to double the housing's motion at 120 rad/s. So the rig carries the design
//! to its operating point when it installs it ([`at_operating_point`]: the estimate at each
//! pair's static gaps and currents, the gain inverted again against the loop's response there,
//! the rate and phase kept); the `operating_point` tests of the crate check it there.

use alc_plant::ErrorValues;
use nalgebra::{Complex, DMatrix};

use crate::control::rigid_basis;
use crate::model::Input;
use crate::rig::{RigModel, SimError};
use crate::stability::{self, NotchChoice, OperatingPoint};

/// Number of states of [`ForceFree`]: a complex phasor per rigid channel, then the last force
/// estimate and the DC blocker's output per channel.
pub const REJECTION_STATES: usize = 12;

/// Corner of the DC blocker on the force estimate, as a fraction of the test frequency: far
/// enough below ω to leave the estimate at ω nearly untouched (its gain there is in `G`), and
/// a plain high-pass, so unlike a difference it does not lift the estimate's high frequencies.
pub const DC_BLOCK_FRACTION: f64 = 0.2;

/// Rates `μ` tried by the design, fastest first, in 1/s. The fastest settles a step of the
/// force at ω to 1e-4 in about 0.1 s; below the near-ω margin (10 1/s) a rate can pass only
/// where the loop's own poles near ω are slower than that margin already.
pub const RATE_LADDER_1_S: [f64; 9] = [100.0, 70.0, 50.0, 30.0, 20.0, 15.0, 10.0, 7.0, 5.0];

/// Phases `ψ` tried at each rate, smallest first, in degrees. With `ψ = 0` the gain inverts the
/// loop's response at ω exactly (Herzog's choice), and the rejection's own poles decay at `μ`;
/// but it pulls the loop's lightly damped modes near ω (the housing on the magnets, 280–600
/// rad/s) by an amount proportional to `μ` in a direction it does not choose, and at 205–650
/// rad/s that pull makes them unstable. Turning the gain by `ψ` turns that pull while the
/// rejection's own poles keep decaying at `μ cos ψ` (and ring at `ω ± μ sin ψ`); the design
/// keeps the smallest phase that meets the margins.
pub const PHASE_GRID_DEG: [f64; 15] = [
    0.0, 10.0, -10.0, 20.0, -20.0, 30.0, -30.0, 40.0, -40.0, 50.0, -50.0, 60.0, -60.0, 70.0, -70.0,
];

/// A pole already slower than the near-ω margin without rejection may be slowed by the
/// rejection to this fraction of its rate, no further.
pub const NEAR_SLACK: f64 = 0.95;

/// A force-free rejection designed for one test frequency (everything fixed; `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceFreeDesign {
    /// The test frequency, in rad/s.
    pub freq_rad_s: f64,
    /// The rate `μ` of the gain, in 1/s (0: open, for the design itself): every channel's
    /// phasor converges at `μ cos ψ` on average.
    pub rate_1_s: f64,
    /// The phase `ψ` added to the gain, in degrees: it turns the rejection's pull on the loop's
    /// lightly damped modes near ω from destabilizing to damping (see [`PHASE_GRID_DEG`]).
    pub phase_deg: f64,
    /// `e^{jωΔt}`.
    rotation: Complex<f64>,
    /// Pole of the DC blocker `(1 − z⁻¹)/(1 − a z⁻¹)`.
    dc_pole: f64,
    /// The complex gain `G`: rows are the phasors' channels, columns the force channels.
    gain: [[Complex<f64>; 3]; 3],
    /// Orthonormal rigid-channel basis of the four pairs (columns).
    basis: [[f64; 3]; 4],
    /// Actuator z from the four sensor z readings, for rigid-body motion.
    z_map: [[f64; 4]; 4],
    /// Current gain of each pair, in N/A, at the operating point the estimate is linearized at.
    k_i_n_a: [f64; 4],
    /// Negative stiffness of each pair, in N/m, at that point.
    k_z_n_m: [f64; 4],
    /// The feedforward from the shakers' commanded forces to the pairs' added currents, in A/N:
    /// `feedforward[p][q]` for pair `p` and shaker input `q` (see [`ShakerInputs`]). Zero in an
    /// open structure and in the pre-flight's design; [`at_operating_point`] sets it.
    feedforward: [[f64; SHAKER_INPUTS]; 4],
}

/// Number of shaker inputs the rejection's feedforward reads (see [`ShakerInputs`]).
pub const SHAKER_INPUTS: usize = 4;

/// The shakers' commanded forces this sample, in newtons, as the rig's step uses them: for a
/// shaker commanded `A cos ωt + B sin ωt`, its force `A cos ωt + B sin ωt` and its quadrature
/// `B cos ωt − A sin ωt` (the force a quarter period later), excitation then cancellation. With
/// the phasor `S = A − jB` the force is `Re(S e^{jωt})` and the quadrature `−Im(S e^{jωt})`.
pub type ShakerInputs = [f64; SHAKER_INPUTS];

impl ForceFreeDesign {
    /// The open structure at `freq_rad_s`: the estimate (linearized at the nominal gaps and bias
    /// currents) and the rotation, no gain.
    pub fn open(model: &RigModel, freq_rad_s: f64) -> Self {
        Self::open_at(model, freq_rad_s, &OperatingPoint::nominal(model))
    }

    /// [`Self::open`] with the estimate linearized at the operating point `op`.
    pub fn open_at(model: &RigModel, freq_rad_s: f64, op: &OperatingPoint) -> Self {
        let b = rigid_basis(model.twist);
        let pattern = |p: &[f64; 3]| [1.0, p[1], -p[0]];
        let s = DMatrix::from_fn(4, 3, |i, j| pattern(&model.rig.gap_sensors_m[i])[j]);
        let a = DMatrix::from_fn(4, 3, |i, j| pattern(&model.rig.actuators_m[i])[j]);
        // Least-squares rigid fit of the sensors' z, then the actuators' z of that motion. The
        // sensors span z, α and β (the profile validation and the twist vector rely on it), so
        // SᵀS is invertible; a degenerate layout falls back to the sensors' own readings.
        let fit = (s.transpose() * &s)
            .try_inverse()
            .map(|inv| &a * inv * s.transpose())
            .unwrap_or_else(|| DMatrix::identity(4, 4));
        ForceFreeDesign {
            freq_rad_s,
            rate_1_s: 0.0,
            phase_deg: 0.0,
            rotation: Complex::from_polar(1.0, freq_rad_s * model.rig.dt_s()),
            dc_pole: (-DC_BLOCK_FRACTION * freq_rad_s * model.rig.dt_s()).exp(),
            gain: [[Complex::new(0.0, 0.0); 3]; 3],
            basis: std::array::from_fn(|i| std::array::from_fn(|c| b[(i, c)])),
            z_map: std::array::from_fn(|i| std::array::from_fn(|j| fit[(i, j)])),
            k_i_n_a: op.k_i_n_a,
            k_z_n_m: op.k_z_n_m,
            feedforward: [[0.0; SHAKER_INPUTS]; 4],
        }
    }

    /// This structure with the gain for rate `rate_1_s` and phase `phase_deg` against the loop
    /// response `t` (3 × 3, from the added channel currents to the estimated channel forces at
    /// ω), or `None` if that response is singular.
    pub fn with_gain(
        &self,
        t: &DMatrix<Complex<f64>>,
        rate_1_s: f64,
        phase_deg: f64,
        dt_s: f64,
    ) -> Option<Self> {
        // The DC blocker's response at ω.
        let back = self.rotation.conj();
        let one = Complex::new(1.0, 0.0);
        let blocker = (one - back) / (one - back * self.dc_pole);
        let inv = (t * blocker).try_inverse()?;
        let g = inv * Complex::from_polar(-2.0 * rate_1_s * dt_s, phase_deg.to_radians());
        Some(ForceFreeDesign {
            rate_1_s,
            phase_deg,
            gain: std::array::from_fn(|r| std::array::from_fn(|c| g[(r, c)])),
            ..*self
        })
    }

    /// This design with the feedforward `k`: `k[c][s]`, the added current phasor of rigid channel
    /// `c` per newton of shaker `s`'s force phasor (excitation, cancellation), in A/N.
    pub fn with_feedforward(&self, k: &[[Complex<f64>; 2]; 3]) -> Self {
        // Channel c's current Re(Σ_s k[c][s] S_s e^{jωt}) = Σ_s Re k · force_s + Im k · quad_s.
        let channel = |c: usize, q: usize| {
            let g = k[c][q / 2];
            if q.is_multiple_of(2) { g.re } else { g.im }
        };
        let feedforward = std::array::from_fn(|p| {
            std::array::from_fn(|q| (0..3).map(|c| self.basis[p][c] * channel(c, q)).sum())
        });
        ForceFreeDesign {
            feedforward,
            ..*self
        }
    }

    /// The feedforward, in A/N: pair `p`'s added current per newton of shaker input `q`
    /// (`[p][q]`, see [`ShakerInputs`]).
    pub fn feedforward_a_n(&self) -> &[[f64; SHAKER_INPUTS]; 4] {
        &self.feedforward
    }

    /// The estimated force of each rigid channel from the gap errors and delivered currents.
    #[inline]
    fn channel_forces(&self, error_m: &[f64; 4], current_a: &[f64; 4]) -> [f64; 3] {
        let mut out = [0.0; 3];
        for (p, ((map, basis), current)) in self
            .z_map
            .iter()
            .zip(&self.basis)
            .zip(current_a)
            .enumerate()
        {
            // The sensor reads g0 + z, the error is the reference minus the reading.
            let z_m: f64 = -map.iter().zip(error_m).map(|(a, e)| a * e).sum::<f64>();
            let f = self.k_i_n_a[p] * current + self.k_z_n_m[p] * z_m;
            for (o, b) in out.iter_mut().zip(basis) {
                *o += b * f;
            }
        }
        out
    }
}

/// The running force-free rejection (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct ForceFree {
    design: ForceFreeDesign,
    phasor: [Complex<f64>; 3],
    last_force_n: [f64; 3],
    /// The DC blocker's output, in newtons.
    blocked_n: [f64; 3],
}

impl ForceFree {
    pub fn new(design: ForceFreeDesign) -> Self {
        ForceFree {
            design,
            phasor: [Complex::new(0.0, 0.0); 3],
            last_force_n: [0.0; 3],
            blocked_n: [0.0; 3],
        }
    }

    /// The design in use.
    pub fn design(&self) -> &ForceFreeDesign {
        &self.design
    }

    /// One sample: the currents to add to the four commands, from the previous sample's gap
    /// errors (twist removed) and delivered control currents. The arithmetic is
    /// [`ForceFreeLanes::step`]'s, the one the rig's step loop runs, so the stability analysis,
    /// which reads the closed loop off this step, sees exactly the loop the rig runs.
    pub fn step(
        &mut self,
        prev_error_m: &[f64; 4],
        current_a: &[f64; 4],
        shakers: &ShakerInputs,
    ) -> [f64; 4] {
        let mut lanes = ForceFreeLanes::new(self);
        let out = lanes.step(prev_error_m, current_a, shakers);
        lanes.put(self);
        out
    }

    /// Starts from the present state: no current at ω, the present force as the last reading.
    pub fn settle(&mut self, prev_error_m: &[f64; 4], current_a: &[f64; 4]) {
        self.phasor = [Complex::new(0.0, 0.0); 3];
        self.blocked_n = [0.0; 3];
        self.last_force_n = self.design.channel_forces(prev_error_m, current_a);
    }

    pub(crate) fn state(&self) -> [f64; REJECTION_STATES] {
        let mut s = [0.0; REJECTION_STATES];
        for c in 0..3 {
            s[2 * c] = self.phasor[c].re;
            s[2 * c + 1] = self.phasor[c].im;
            s[6 + c] = self.last_force_n[c];
            s[9 + c] = self.blocked_n[c];
        }
        s
    }

    pub(crate) fn set_state(&mut self, s: &[f64; REJECTION_STATES]) {
        for c in 0..3 {
            self.phasor[c] = Complex::new(s[2 * c], s[2 * c + 1]);
            self.last_force_n[c] = s[6 + c];
            self.blocked_n[c] = s[9 + c];
        }
    }
}

/// [`ForceFree`] laid out lane by lane for the rig's step loop (inside
/// [`PairBank`](crate::control::PairBank)): the four pairs' estimate side by side, then the three
/// channels side by side in four lanes (the fourth lane computes zeros that nothing reads), so
/// that its step compiles to packed instructions and is inlined into the loop (issue 17: the
/// rejection's step had been a call of its own, 12 % of a force-free campaign's CPU time). It is
/// the one implementation of the step: [`ForceFree::step`] runs it on lanes taken from its state.
#[derive(Debug, Clone, Copy)]
pub struct ForceFreeLanes {
    /// `z_cols[j][p]`: pair `p`'s coefficient of gap error `j` in its actuator z.
    z_cols: [[f64; 4]; 4],
    k_i_n_a: [f64; 4],
    k_z_n_m: [f64; 4],
    /// `basis_rows[p][c]`: pair `p`'s share of channel `c`.
    basis_rows: [[f64; 4]; 4],
    /// `basis_cols[c][p]`, the same by channel.
    basis_cols: [[f64; 4]; 3],
    dc_pole: f64,
    /// `gain_re[j][r]`, `gain_im[j][r]`: the gain from blocked force `j` to phasor `r`.
    gain_re: [[f64; 4]; 3],
    gain_im: [[f64; 4]; 3],
    rotation: Complex<f64>,
    /// `feedforward_cols[q][p]`: pair `p`'s current per newton of shaker input `q`.
    feedforward_cols: [[f64; 4]; SHAKER_INPUTS],
    phasor_re: [f64; 4],
    phasor_im: [f64; 4],
    last_force_n: [f64; 4],
    blocked_n: [f64; 4],
}

impl ForceFreeLanes {
    /// The lanes of `r`, in its present state.
    pub fn new(r: &ForceFree) -> Self {
        let d = &r.design;
        let lane3 =
            |f: &dyn Fn(usize) -> f64| std::array::from_fn(|c| if c < 3 { f(c) } else { 0.0 });
        ForceFreeLanes {
            z_cols: std::array::from_fn(|j| std::array::from_fn(|p| d.z_map[p][j])),
            k_i_n_a: d.k_i_n_a,
            k_z_n_m: d.k_z_n_m,
            basis_rows: std::array::from_fn(|p| lane3(&|c| d.basis[p][c])),
            basis_cols: std::array::from_fn(|c| std::array::from_fn(|p| d.basis[p][c])),
            dc_pole: d.dc_pole,
            gain_re: std::array::from_fn(|j| lane3(&|row| d.gain[row][j].re)),
            gain_im: std::array::from_fn(|j| lane3(&|row| d.gain[row][j].im)),
            rotation: d.rotation,
            feedforward_cols: std::array::from_fn(|q| std::array::from_fn(|p| d.feedforward[p][q])),
            phasor_re: lane3(&|c| r.phasor[c].re),
            phasor_im: lane3(&|c| r.phasor[c].im),
            last_force_n: lane3(&|c| r.last_force_n[c]),
            blocked_n: lane3(&|c| r.blocked_n[c]),
        }
    }

    /// Puts the state back into `r`, the rejection the lanes were taken from.
    pub fn put(&self, r: &mut ForceFree) {
        for c in 0..3 {
            r.phasor[c] = Complex::new(self.phasor_re[c], self.phasor_im[c]);
            r.last_force_n[c] = self.last_force_n[c];
            r.blocked_n[c] = self.blocked_n[c];
        }
    }

    /// One sample of the rejection (see [`ForceFree::step`]). Indexed loops over fixed lanes: the iterator forms compiled to
    /// about 100 more instructions a step (callgrind).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)]
    pub fn step(
        &mut self,
        prev_error_m: &[f64; 4],
        current_a: &[f64; 4],
        shakers: &ShakerInputs,
    ) -> [f64; 4] {
        // ForceFreeDesign::channel_forces: each pair's z (a sum from its first term, as
        // `Iterator::sum` adds to −0) and force, then the channels' sums from +0 in pair order.
        let e = prev_error_m;
        let mut z_m = [0.0; 4];
        for (p, z) in z_m.iter_mut().enumerate() {
            let mut acc = self.z_cols[0][p] * e[0];
            for j in 1..4 {
                acc += self.z_cols[j][p] * e[j];
            }
            *z = -acc;
        }
        let f: [f64; 4] =
            std::array::from_fn(|p| self.k_i_n_a[p] * current_a[p] + self.k_z_n_m[p] * z_m[p]);
        let mut rho = [0.0; 4];
        for (row, fp) in self.basis_rows.iter().zip(f) {
            for (r, b) in rho.iter_mut().zip(row) {
                *r += b * fp;
            }
        }
        // The currents from the phasors' real parts.
        let mut out = [0.0; 4];
        for (i, o) in out.iter_mut().enumerate() {
            let mut acc = self.basis_cols[0][i] * self.phasor_re[0];
            for c in 1..3 {
                acc += self.basis_cols[c][i] * self.phasor_re[c];
            }
            // The feedforward of the shakers' forces.
            for q in 0..SHAKER_INPUTS {
                acc += self.feedforward_cols[q][i] * shakers[q];
            }
            *o = acc;
        }
        for c in 0..4 {
            self.blocked_n[c] = self.dc_pole * self.blocked_n[c] + (rho[c] - self.last_force_n[c]);
        }
        let (rot_re, rot_im) = (self.rotation.re, self.rotation.im);
        for r in 0..4 {
            let (mut re, mut im) = (self.phasor_re[r], self.phasor_im[r]);
            for j in 0..3 {
                re += self.gain_re[j][r] * self.blocked_n[j];
                im += self.gain_im[j][r] * self.blocked_n[j];
            }
            self.phasor_re[r] = rot_re * re - rot_im * im;
            self.phasor_im[r] = rot_re * im + rot_im * re;
        }
        self.last_force_n = rho;
        out
    }
}

/// The linearized closed loop with the rejection `design` (no notch), on the rig with `errors`
/// held at `op`.
fn closed_loop_with(
    model: &RigModel,
    design: &ForceFreeDesign,
    errors: &ErrorValues,
    op: &OperatingPoint,
) -> Result<stability::ClosedLoop, SimError> {
    let w = design.freq_rad_s;
    let mut proto = model.controllers_with(w, 1.0, errors);
    proto.set_rejection(Some(*design));
    stability::closed_loop(model, w, 1.0, &proto, errors, op)
}

/// The loop's response at ω from the rejection's added channel currents to its estimated
/// channel forces (3 × 3), with the PID loop closed and the rejection open, on the rig with
/// `errors` held at `op`; read off the closed loop of the open structure.
pub fn loop_response(
    model: &RigModel,
    open: &ForceFreeDesign,
    errors: &ErrorValues,
    op: &OperatingPoint,
) -> Result<Option<DMatrix<Complex<f64>>>, SimError> {
    Ok(open_responses(model, open, errors, op, false)?.map(|(t, _)| t))
}

type ComplexMatrix = DMatrix<Complex<f64>>;

/// [`loop_response`], and with `shakers` the response at ω from each shaker's commanded force
/// phasor to the estimated channel forces (3 × 2: excitation, cancellation; the shakers'
/// force gains of `errors` included, the sinusoid integrated over each step as the rig's
/// stepper does).
fn open_responses(
    model: &RigModel,
    open: &ForceFreeDesign,
    errors: &ErrorValues,
    op: &OperatingPoint,
    shakers: bool,
) -> Result<Option<(ComplexMatrix, ComplexMatrix)>, SimError> {
    let w = open.freq_rad_s;
    let dt = model.rig.dt_s();
    let cl = closed_loop_with(model, open, errors, op)?;
    let n = cl.m.nrows();
    // The rejection's states are the last ones of the closed loop.
    let r0 = n - REJECTION_STATES;
    let phasor_states = r0..r0 + 6;
    let keep: Vec<usize> = (0..n).filter(|i| !phasor_states.contains(i)).collect();
    let z = Complex::from_polar(1.0, w * dt);
    let ns = keep.len();
    let a = DMatrix::from_fn(ns, ns, |i, j| {
        let d = if i == j { z } else { Complex::new(0.0, 0.0) };
        d - Complex::new(cl.m[(keep[i], keep[j])], 0.0)
    });
    // The added current of channel c is the real part of its phasor; then the shakers' columns:
    // a force Re(S e^{jωt}) enters the step as Γ_cos Re(S e^{jωt}) + Γ_sin Re(jS e^{jωt}).
    let at_w = shakers.then(|| model.discretized(w));
    let gam = at_w.as_ref().map(|d| &d.1);
    let columns = if shakers { 5 } else { 3 };
    let inputs = DMatrix::from_fn(ns, columns, |i, c| {
        let row = keep[i];
        match (c, &gam) {
            (0..3, _) => Complex::new(cl.m[(row, r0 + 2 * c)], 0.0),
            (_, Some(g)) if row < cl.n_plant => {
                let (cos, sin, gain) = if c == 3 {
                    (
                        Input::ExcitationCos,
                        Input::ExcitationSin,
                        errors.shaker_force_gain[0],
                    )
                } else {
                    (
                        Input::CancellationCos,
                        Input::CancellationSin,
                        errors.shaker_force_gain[1],
                    )
                };
                Complex::new(g[(row, cos as usize)], g[(row, sin as usize)]) * (1.0 + gain)
            }
            _ => Complex::new(0.0, 0.0),
        }
    });
    // The last-force states take this sample's estimate: their rows are the estimate's rows.
    let outputs = DMatrix::from_fn(3, ns, |c, j| Complex::new(cl.m[(r0 + 6 + c, keep[j])], 0.0));
    Ok(a.lu().solve(&inputs).map(|x| {
        let y = outputs * x;
        (
            y.columns(0, 3).into_owned(),
            y.columns(3, columns - 3).into_owned(),
        )
    }))
}

/// How good a design's poles are: stable first, then the slower of its slowest pole and its
/// slowest pole near ω, the faster the better.
fn score(c: &NotchChoice, margin_1_s: f64) -> (bool, f64) {
    (
        c.slowest_decay_1_s >= margin_1_s,
        c.near_decay_1_s.min(c.slowest_decay_1_s),
    )
}

/// The closed loop's slowest poles with the rejection `design`, on the rig with `errors` held
/// at `op`.
pub fn evaluate(
    model: &RigModel,
    design: &ForceFreeDesign,
    errors: &ErrorValues,
    op: &OperatingPoint,
) -> Result<NotchChoice, SimError> {
    let w = design.freq_rad_s;
    let cl = closed_loop_with(model, design, errors, op)?;
    let mut c = stability::summarize(&cl.poles(model, w, 1.0)?, w, 1.0);
    c.rejection = Some(*design);
    Ok(c)
}

/// The force-free rejection for `freq_rad_s` (see the module documentation), or why none
/// of the ladder's rates keeps the margins.
pub fn choose_force_free(model: &RigModel, freq_rad_s: f64) -> Result<NotchChoice, SimError> {
    let dt = model.rig.dt_s();
    let margin = model.rig.control.stability_margin_1_s;
    let bare = stability::summarize(
        &stability::closed_loop_poles(model, freq_rad_s, 1.0)?,
        freq_rad_s,
        1.0,
    );
    let near_margin = model
        .rig
        .control
        .notch_pole_margin_1_s
        .min(NEAR_SLACK * bare.near_decay_1_s);
    let open = ForceFreeDesign::open(model, freq_rad_s);
    let unstable = |detail: String| {
        SimError::Unstable(format!(
            "{}: key 'control.rejection': the force-free rejection is not stable enough at {freq_rad_s} rad/s: {detail}",
            model.rig.source.display()
        ))
    };
    let ideal = ErrorValues::default();
    let nominal = OperatingPoint::nominal(model);
    let t = loop_response(model, &open, &ideal, &nominal)?
        .ok_or_else(|| unstable("the loop's response at the test frequency is singular".into()))?;
    let mut best: Option<NotchChoice> = None;
    for rate in RATE_LADDER_1_S {
        // The smallest phase that keeps the margins: a large phase makes the rejection's own
        // poles ring at ω ± μ sin ψ, which the measurement windows see as a slow beat.
        for phase in PHASE_GRID_DEG {
            let d = open.with_gain(&t, rate, phase, dt).ok_or_else(|| {
                unstable(
                    "the loop's response from current to force at the test frequency is singular"
                        .into(),
                )
            })?;
            let c = evaluate(model, &d, &ideal, &nominal)?;
            if c.slowest_decay_1_s >= margin && c.near_decay_1_s >= near_margin {
                return Ok(c);
            }
            if best
                .as_ref()
                .is_none_or(|b| score(&c, margin) > score(b, margin))
            {
                best = Some(c);
            }
        }
    }
    // No rate keeps the near-ω margin: the stable design whose slowest pole near ω is fastest
    // (the measurement there settles more slowly, see the README).
    if let Some(c) = best.filter(|c| c.slowest_decay_1_s >= margin) {
        return Ok(c);
    }
    Err(unstable(
        best.map(|c| {
            format!(
                "at its best (rate '{} 1/s') the slowest closed-loop pole decays at '{:.3} 1/s' (at {:.0} rad/s) and the slowest near the test frequency at '{:.3} 1/s'; the margins are '{margin} 1/s' and '{near_margin:.3} 1/s'",
                c.rejection.map_or(f64::NAN, |d| d.rate_1_s),
                c.slowest_decay_1_s,
                c.slowest_freq_rad_s,
                c.near_decay_1_s
            )
        })
        .unwrap_or_default(),
    ))
}

/// The design `d`, chosen by the pre-flight at the nominal point, carried to a rig with
/// `errors` that holds its housing at the operating point `op`: the force estimate linearized
/// at `op`, the gain inverted again against the loop's response there, with the same rate
/// and phase, and the shakers' feedforward from the loop's response to them there (see the
/// module documentation). `None` if that response is singular.
pub fn at_operating_point(
    model: &RigModel,
    d: &ForceFreeDesign,
    errors: &ErrorValues,
    op: &OperatingPoint,
) -> Result<Option<ForceFreeDesign>, SimError> {
    let open = ForceFreeDesign::open_at(model, d.freq_rad_s, op);
    let Some((t, shakers)) = open_responses(model, &open, errors, op, true)? else {
        return Ok(None);
    };
    let Some(with_gain) = open.with_gain(&t, d.rate_1_s, d.phase_deg, model.rig.dt_s()) else {
        return Ok(None);
    };
    // The added currents that hold the estimated force at ω at zero against the shakers'
    // forces: T I + T_s S = 0.
    let Some(inv) = t.try_inverse() else {
        return Ok(None);
    };
    let k = -inv * shakers;
    Ok(Some(with_gain.with_feedforward(&std::array::from_fn(
        |c| std::array::from_fn(|sh| k[(c, sh)]),
    ))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{BearingConfig, Rejection, RigConfig, profiles_dir};

    /// The nine test frequencies of thesis Table 5, in rad/s.
    const THESIS_FREQS: [f64; 9] = [
        120.0, 205.0, 300.0, 440.0, 650.0, 1280.0, 1800.0, 2340.0, 2750.0,
    ];

    fn model(bearing: &str, rejection: Rejection) -> RigModel {
        let dir = profiles_dir();
        let mut rig = RigConfig::load(&dir.join("rig/alctr-2017.toml")).unwrap();
        rig.control.rejection = rejection;
        let b = BearingConfig::load(&dir.join(format!("bearings/{bearing}.toml"))).unwrap();
        RigModel::new(rig, b, None).unwrap()
    }

    #[test]
    fn the_rejection_key_is_validated_and_defaults_to_the_notch() {
        let dir = profiles_dir();
        let text = std::fs::read_to_string(dir.join("rig/alctr-2017.toml")).unwrap();
        let rig = RigConfig::load(&dir.join("rig/alctr-2017.toml")).unwrap();
        assert_eq!(rig.control.rejection, crate::profile::DEFAULT_REJECTION);
        assert_eq!(rig.control.rejection, Rejection::Notch);
        let path = std::env::temp_dir().join(format!("alc-rejection-{}.toml", std::process::id()));
        for (value, ok) in [
            ("\"force-free\"", true),
            ("\"notch\"", true),
            ("\"synchronous\"", false),
        ] {
            let bad = text.replace("[control]\n", &format!("[control]\nrejection = {value}\n"));
            std::fs::write(&path, bad).unwrap();
            match RigConfig::load(&path) {
                Ok(r) => assert!(ok && r.control.rejection.name() == value.trim_matches('"')),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(!ok, "{msg}");
                    assert!(msg.contains(&*path.to_string_lossy()), "{msg}");
                    assert!(msg.contains("control.rejection"), "{msg}");
                    assert!(msg.contains("'synchronous' is neither"), "{msg}");
                }
            }
        }
        let _ = std::fs::remove_file(&path);
    }

    fn figures(m: &RigModel, w: f64) -> (NotchChoice, f64) {
        let c = m.notch_for(w).unwrap();
        let f = stability::magnet_force_n_per_um(m, w, &c).unwrap();
        (c, f)
    }

    /// The drill of issue 16: today's notch leaves the magnets pushing 10–74 N per µm of housing
    /// motion at ω (it is absent or shallow at most frequencies, and even a full notch would
    /// leave the bias flux's negative stiffness, 4 k_z ≈ 3.8 N/µm).
    #[test]
    fn todays_notch_leaves_the_magnets_pushing_tens_of_newtons_per_um() {
        for b in ["soft", "stiff"] {
            let m = model(b, Rejection::Notch);
            let (_, k_z) = stability::pair_linearization(&m);
            assert!((4.0 * k_z * 1e-6 - 3.8).abs() < 0.2, "{k_z}");
            for w in THESIS_FREQS {
                let (c, f) = figures(&m, w);
                assert!(
                    (6.0..80.0).contains(&f),
                    "{b} {w}: {f} N/um, depth {}",
                    c.depth
                );
            }
        }
    }

    /// Issue 16 item 7 (c): with the force-free rejection the linearized loop's magnet force at
    /// ω is below 1 N/µm at all nine thesis frequencies for both bearings, every closed-loop
    /// pole decaying at 0.5 1/s or faster.
    #[test]
    fn the_force_free_rejection_keeps_the_magnets_below_1_n_per_um_and_the_loop_stable() {
        for b in ["soft", "stiff"] {
            let m = model(b, Rejection::ForceFree);
            for w in THESIS_FREQS {
                let (c, f) = figures(&m, w);
                let d = c.rejection.unwrap();
                assert!(f < 1e-3, "{b} {w}: {f} N/um");
                assert!(c.slowest_decay_1_s >= 0.5, "{b} {w}: {c:?}");
                assert!(d.rate_1_s >= 5.0 && d.phase_deg.abs() <= 70.0, "{d:?}");
                // With 70° at soft 2340 and 2750 the rejection's poles rang at ω ± 94 rad/s and the
                // identification failed on the beat: the smallest phase that passes is kept.
                if b == "soft" && w >= 2340.0 {
                    assert!(d.phase_deg.abs() <= 10.0, "{b} {w}: {d:?}");
                }
            }
        }
    }

    /// Samples of the nonlinear rig shaken at ω by the cancellation shaker: the magnets' total
    /// z force (from the coil currents and the gaps at the actuators, through the force table)
    /// and the housing's z at its CG (the rigid fit of the four gap readings).
    fn shaken(m: RigModel, w: f64, amplitude_n: f64, seconds: f64) -> (Vec<f64>, Vec<f64>) {
        use alc_plant::{BLOCK_LEN, Command, CommandKind, Plant, SampleBlock};
        let m = std::sync::Arc::new(m);
        let g0 = m.rig.magnets.nominal_gap_m;
        let pattern = |p: &[f64; 3]| [1.0, p[1], -p[0]];
        let sm = DMatrix::from_fn(4, 3, |i, j| pattern(&m.rig.gap_sensors_m[i])[j]);
        let fit = (sm.transpose() * &sm).try_inverse().unwrap() * sm.transpose();
        let mut r = crate::SimRig::<crate::model::BlockStepper>::new(
            m.clone(),
            "t",
            crate::Start::Levitating,
        )
        .unwrap();
        for (id, kind) in [
            (1, CommandKind::SetFrequency { freq_rad_s: w }),
            (
                2,
                CommandKind::Cancellation {
                    amplitude_n,
                    phase_deg: 0.0,
                },
            ),
        ] {
            assert!(r.command(Command { id, kind }).unwrap().accepted);
        }
        let mut b = SampleBlock::empty();
        let (mut force, mut z) = (Vec::new(), Vec::new());
        for _ in 0..(seconds * 100.0).round() as usize {
            r.next_block(&mut b, std::time::Duration::ZERO).unwrap();
            for n in 0..BLOCK_LEN {
                let dev = DMatrix::from_fn(4, 1, |i, _| b.gap_m[i][n] - g0);
                let q = &fit * dev;
                let mut f = 0.0;
                for (i, a) in m.rig.actuators_m.iter().enumerate() {
                    let za = q[0] + a[1] * q[1] - a[0] * q[2];
                    let top = b.coil_current_a[2 * i][n];
                    let bot = b.coil_current_a[2 * i + 1][n];
                    f += m.table.force_n(g0 - za, top).0 - m.table.force_n(g0 + za, bot).0;
                }
                force.push(f);
                z.push(q[0]);
            }
        }
        (force, z)
    }

    /// The phasor `a − jb` of `a cos ωt + b sin ωt + c` fitted to samples `k0..k0 + x.len()`.
    fn phasor(x: &[f64], k0: usize, w: f64) -> Complex<f64> {
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = nalgebra::Vector3::<f64>::zeros();
        for (n, v) in x.iter().enumerate() {
            let t = (k0 + n) as f64 * 1e-4;
            let row = nalgebra::Vector3::new((w * t).cos(), (w * t).sin(), 1.0);
            ata += row * row.transpose();
            atb += row * *v;
        }
        let s = ata.lu().solve(&atb).unwrap();
        Complex::new(s[0], -s[1])
    }

    /// Whole periods of ω closest to `seconds`, in samples.
    fn whole_periods(w: f64, seconds: f64) -> usize {
        let period = std::f64::consts::TAU / w / 1e-4;
        ((seconds * 1e4 / period).round() * period).round() as usize
    }

    /// The feedforward of the shakers' forces starts the rejection at its steady state: beside
    /// the soft bearing's rocking modes, where the rejection's own poles decay at 1.6–2.3 1/s
    /// (300 and 440 rad/s), the magnets' force at ω 0.3 s after the cancellation shaker comes
    /// on is already under 2 % of the force today's notch loop makes there (the force the
    /// rejection has to remove: without the feedforward, 0.3 s leaves e^{-0.3 · 1.6} ≈ 60 % of
    /// it).
    #[test]
    fn the_feedforward_starts_the_rejection_at_its_steady_state() {
        for w in [300.0, 440.0] {
            let k0 = 3000;
            let n = whole_periods(w, 0.2);
            let at_w = |v: Rejection| {
                let (force, _) = shaken(model("soft", v), w, 200.0, 0.55);
                phasor(&force[k0..k0 + n], k0, w).norm()
            };
            let (free, notch) = (at_w(Rejection::ForceFree), at_w(Rejection::Notch));
            assert!(notch > 100.0, "{w} rad/s: the notch loop's force {notch} N");
            assert!(free < 0.02 * notch, "{w} rad/s: {free} N against {notch} N");
        }
    }

    /// Issue 16 item 7 (a): the magnets' force per µm from the linearized loop's frequency
    /// response agrees with the nonlinear rig shaken at ω, the phasors fitted over whole
    /// periods: within 1 % for today's notch (6–74 N/µm), within 0.05 N/µm for the force-free
    /// rejection (the table's interpolation and the clamped currents are not in the linear loop).
    #[test]
    fn the_frequency_domain_magnet_force_agrees_with_the_nonlinear_rig() {
        for (b, w) in [("soft", 650.0), ("stiff", 1280.0), ("soft", 2750.0)] {
            for v in [Rejection::Notch, Rejection::ForceFree] {
                let m = model(b, v);
                let (_, linear) = figures(&m, w);
                let (f, z) = shaken(m, w, 50.0, 1.5);
                let n = whole_periods(w, 0.5);
                let k0 = f.len() - n;
                let ratio = phasor(&f[k0..], k0, w) / phasor(&z[k0..], k0, w);
                let td = ratio.norm() * 1e-6;
                eprintln!("{b} {w} {v:?}: linear {linear:.4} time domain {td:.4} N/um");
                match v {
                    Rejection::Notch => assert!((td / linear - 1.0).abs() < 0.01),
                    Rejection::ForceFree => assert!(td < 0.05 && (td - linear).abs() < 0.05),
                }
            }
        }
    }

    /// Issue 16 item 7 (b): after the shaker starts, the magnets' force at ω dies away in the
    /// nonlinear rig at the rate the eigenvalues give the rejection's poles near ω.
    #[test]
    fn the_rejection_converges_at_the_rate_of_its_eigenvalues() {
        let w = 650.0;
        let m = model("soft", Rejection::ForceFree);
        let (c, _) = figures(&m, w);
        let (f, _) = shaken(m, w, 50.0, 0.3);
        // Windows of two periods from 40 ms (after the 20 ms ramp) to 140 ms.
        let win = whole_periods(w, 2.0 * std::f64::consts::TAU / w);
        let (mut ts, mut logs) = (Vec::new(), Vec::new());
        let mut k0 = 400;
        while k0 + win <= 1400 {
            ts.push((k0 as f64 + win as f64 / 2.0) * 1e-4);
            logs.push(phasor(&f[k0..k0 + win], k0, w).norm().ln());
            k0 += win;
        }
        let n = ts.len() as f64;
        let (mt, ml) = (ts.iter().sum::<f64>() / n, logs.iter().sum::<f64>() / n);
        let slope = ts
            .iter()
            .zip(&logs)
            .map(|(t, l)| (t - mt) * (l - ml))
            .sum::<f64>()
            / ts.iter().map(|t| (t - mt).powi(2)).sum::<f64>();
        eprintln!(
            "decay {:.2} 1/s, near-w pole {:.2} 1/s",
            -slope, c.near_decay_1_s
        );
        assert!((-slope / c.near_decay_1_s - 1.0).abs() < 0.1);
    }

    /// Below the force-free loop's reach (about 80 rad/s, under the PID's integral corner) the
    /// force-free variant falls back to the notch (`stability::choose_notch`) instead of
    /// refusing a frequency the plant declares in its range; from 120 rad/s up it is the
    /// force-free loop.
    #[test]
    fn below_its_reach_the_force_free_variant_falls_back_to_the_notch() {
        let m = model("soft", Rejection::ForceFree);
        for w in [10.0, 30.0, 50.0] {
            assert!(choose_force_free(&m, w).is_err(), "{w}");
            let c = m.notch_for(w).unwrap();
            assert!(
                c.rejection.is_none() && c.slowest_decay_1_s >= 0.5,
                "{w}: {c:?}"
            );
        }
        assert!(m.notch_for(120.0).unwrap().rejection.is_some());
    }
}
