//! The levitation controllers: per pair a PID with filtered derivative, a notch at the test
//! frequency and an amplifier (thesis §4.4.3, eq. 4.19; DESIGN §3 "Levitation control").
//!
//! Each element is a plain struct that knows its math and state and nothing of profiles or
//! plants (STYLE 10). All of them are linear except the amplifier's slew limit, which
//! [`Amplifier::step`] applies and [`Amplifier::step_linear`] skips, so the stability analysis
//! can read the exact discrete-time matrices off the implementation.
//!
//! One deliberate departure from four fully independent loops: each loop acts on the gap error
//! with its twist component removed. Four sensors over-determine the three levitated degrees of
//! freedom (z, α, β); sensor gain, offset and tilt errors leave a twist residual (+ − + − over the
//! corners) that no rigid-body motion can remove. Four independent integrators would wind it up
//! until the coils saturate, and four proportional terms would hold amperes of twist current that
//! make no net force or moment. The loops stay per pair in every other respect.

use nalgebra::{DMatrix, DVector};

use crate::rejection::{
    ForceFree, ForceFreeDesign, ForceFreeLanes, REJECTION_STATES, SHAKER_INPUTS, ShakerInputs,
};

/// PID with a first-order filtered derivative, discretized with the bilinear transform.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    kp_a_m: f64,
    ki_dt: f64,
    d_pole: f64,
    d_gain: f64,
    /// Integral term, in amperes.
    pub integral_a: f64,
    derivative_a: f64,
    prev_error_m: f64,
}

impl Pid {
    /// A PID with gains `kp` (A/m), `ki` (A/(m s)), `kd` (A s/m) and derivative filter corner
    /// `filter_rad_s`, sampled every `dt_s`.
    pub fn new(kp_a_m: f64, ki_a_m_s: f64, kd_a_s_m: f64, filter_rad_s: f64, dt_s: f64) -> Self {
        let wh = filter_rad_s * dt_s;
        Pid {
            kp_a_m,
            ki_dt: ki_a_m_s * dt_s,
            d_pole: (2.0 - wh) / (2.0 + wh),
            d_gain: 2.0 * kd_a_s_m * filter_rad_s / (2.0 + wh),
            integral_a: 0.0,
            derivative_a: 0.0,
            prev_error_m: 0.0,
        }
    }

    /// Output for error `error_m`, then integrates `integrator_input_m`.
    #[inline]
    pub fn step(&mut self, error_m: f64, integrator_input_m: f64) -> f64 {
        self.derivative_a =
            self.d_pole * self.derivative_a + self.d_gain * (error_m - self.prev_error_m);
        self.prev_error_m = error_m;
        let out = self.kp_a_m * error_m + self.integral_a + self.derivative_a;
        self.integral_a += self.ki_dt * integrator_input_m;
        out
    }

    /// Sets the state to a steady state with a constant error and integral.
    pub fn set_steady(&mut self, error_m: f64, integral_a: f64) {
        self.integral_a = integral_a;
        self.derivative_a = 0.0;
        self.prev_error_m = error_m;
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.set_steady(0.0, 0.0);
    }

    pub(crate) fn state(&self) -> [f64; 3] {
        [self.integral_a, self.derivative_a, self.prev_error_m]
    }

    pub(crate) fn set_state(&mut self, s: [f64; 3]) {
        [self.integral_a, self.derivative_a, self.prev_error_m] = s;
    }
}

/// The notch of eq. 4.19, `H(s) = (s² + 2εω s + ω²)/(s² + 2ζω s + ω²)` with depth `ε/ζ`,
/// discretized by the bilinear transform prewarped at ω, so the depth is exact at ω.
#[derive(Debug, Clone, PartialEq)]
pub struct Notch {
    b: [f64; 3],
    a: [f64; 2],
    s: [f64; 2],
}

impl Notch {
    /// A pass-through (no notch).
    pub fn none() -> Self {
        Notch {
            b: [1.0, 0.0, 0.0],
            a: [0.0, 0.0],
            s: [0.0, 0.0],
        }
    }

    /// A notch at `freq_rad_s` of width `zeta` and gain `depth` at the centre (1 = none).
    pub fn new(freq_rad_s: f64, zeta: f64, depth: f64, dt_s: f64) -> Self {
        if freq_rad_s.is_nan() || freq_rad_s <= 0.0 || depth >= 1.0 {
            return Self::none();
        }
        let w = freq_rad_s;
        let eps = depth * zeta;
        let k = w / (w * dt_s / 2.0).tan();
        let (k2, w2) = (k * k, w * w);
        let a0 = k2 + 2.0 * zeta * w * k + w2;
        Notch {
            b: [
                (k2 + 2.0 * eps * w * k + w2) / a0,
                (2.0 * w2 - 2.0 * k2) / a0,
                (k2 - 2.0 * eps * w * k + w2) / a0,
            ],
            a: [
                (2.0 * w2 - 2.0 * k2) / a0,
                (k2 - 2.0 * zeta * w * k + w2) / a0,
            ],
            s: [0.0, 0.0],
        }
    }

    #[inline]
    pub fn step(&mut self, u: f64) -> f64 {
        let y = self.b[0] * u + self.s[0];
        self.s[0] = self.b[1] * u - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * u - self.a[1] * y;
        y
    }

    /// Sets the state to the steady state for a constant input (the DC gain is 1).
    pub fn set_steady(&mut self, u: f64) {
        self.s[1] = (self.b[2] - self.a[1]) * u;
        self.s[0] = (self.b[1] - self.a[0]) * u + self.s[1];
    }

    pub(crate) fn state(&self) -> [f64; 2] {
        self.s
    }

    pub(crate) fn set_state(&mut self, s: [f64; 2]) {
        self.s = s;
    }

    /// Gain at `freq_rad_s` for sampling period `dt_s` (for tests and reports).
    pub fn gain_at(&self, freq_rad_s: f64, dt_s: f64) -> f64 {
        let th = freq_rad_s * dt_s;
        let z1 = nalgebra::Complex::new(th.cos(), -th.sin());
        let z2 = z1 * z1;
        let num = self.b[0] + z1 * self.b[1] + z2 * self.b[2];
        let den = 1.0 + z1 * self.a[0] + z2 * self.a[1];
        (num / den).norm()
    }
}

/// The current amplifier: a first-order bandwidth and a slew limit on the control current.
/// The per-coil limits are applied where the bias is added (see `SimRig`).
#[derive(Debug, Clone, PartialEq)]
pub struct Amplifier {
    gain: f64,
    max_step_a: f64,
    /// Control current delivered, in amperes.
    pub output_a: f64,
}

impl Amplifier {
    pub fn new(bandwidth_rad_s: f64, slew_a_s: f64, dt_s: f64) -> Self {
        Amplifier {
            gain: 1.0 - (-bandwidth_rad_s * dt_s).exp(),
            max_step_a: slew_a_s * dt_s,
            output_a: 0.0,
        }
    }

    /// One step with the slew limit; returns the output and whether the slew limit acted.
    #[inline]
    pub fn step(&mut self, command_a: f64) -> (f64, bool) {
        let delta = self.gain * (command_a - self.output_a);
        // `max_step_a` is a slew rate times a step, not negative.
        let limited = clamp_ordered(delta, -self.max_step_a, self.max_step_a);
        self.output_a += limited;
        (self.output_a, limited != delta)
    }

    /// One step of the linear part only (for the stability analysis).
    pub fn step_linear(&mut self, command_a: f64) -> f64 {
        self.output_a += self.gain * (command_a - self.output_a);
        self.output_a
    }
}

/// Twist projection: removes the component along the unit vector `w` from a 4-vector.
#[inline]
pub fn remove_component(e: [f64; 4], w: [f64; 4]) -> [f64; 4] {
    let d = e[0] * w[0] + e[1] * w[1] + e[2] * w[2] + e[3] * w[3];
    [
        e[0] - d * w[0],
        e[1] - d * w[1],
        e[2] - d * w[2],
        e[3] - d * w[3],
    ]
}

/// An orthonormal basis (4 × 3) of the vectors orthogonal to `w`.
pub fn rigid_basis(w: [f64; 4]) -> DMatrix<f64> {
    let mut basis: Vec<DVector<f64>> = Vec::new();
    let wv = DVector::from_row_slice(&w);
    for k in 0..4 {
        let mut v = DVector::zeros(4);
        v[k] = 1.0;
        v -= &wv * wv.dot(&v);
        for b in &basis {
            let d = b.dot(&v);
            v -= b * d;
        }
        let n = v.norm();
        if n > 1e-9 && basis.len() < 3 {
            basis.push(v / n);
        }
    }
    DMatrix::from_columns(&basis)
}

/// The four pairs' controllers.
#[derive(Debug, Clone, PartialEq)]
pub struct PairControllers {
    pub pid: [Pid; 4],
    pub notch: [Notch; 4],
    pub amp: [Amplifier; 4],
    /// Unit twist vector of the gap readings.
    pub twist: [f64; 4],
    /// The force-free rejection of the test frequency, if the rig uses it (its output adds to
    /// the amplifiers' commands).
    pub rejection: Option<ForceFree>,
}

/// Number of states of the pair loops (3 PID + 2 notch + 1 amplifier per pair).
pub const BASE_STATES: usize = 24;

/// Number of states of [`PairControllers`]: the pair loops, then the rejection's (zero and
/// unused without one).
pub const CONTROLLER_STATES: usize = BASE_STATES + REJECTION_STATES;

impl PairControllers {
    /// Control currents for gap errors `error_m`, with the shakers' commanded forces `shakers`
    /// for the rejection's feedforward; the second value says whether a slew limit acted.
    #[inline(always)]
    pub fn step(&mut self, error_m: [f64; 4], shakers: &ShakerInputs) -> ([f64; 4], bool) {
        let e = remove_component(error_m, self.twist);
        let inject = self.rejection_step(shakers);
        let mut out = [0.0; 4];
        let mut slewed = false;
        for i in 0..4 {
            let u = self.pid[i].step(e[i], e[i]);
            let mut n = self.notch[i].step(u);
            if let Some(a) = inject {
                n += a[i];
            }
            let (y, s) = self.amp[i].step(n);
            out[i] = y;
            slewed |= s;
        }
        (out, slewed)
    }

    /// The linear part of [`Self::step`], the shakers off (the stability analysis's loop: the
    /// feedforward is an input of it, not a part).
    pub fn step_linear(&mut self, error_m: [f64; 4]) -> [f64; 4] {
        let e = remove_component(error_m, self.twist);
        let inject = self.rejection_step(&[0.0; SHAKER_INPUTS]);
        let mut out = [0.0; 4];
        for i in 0..4 {
            let u = self.pid[i].step(e[i], e[i]);
            let mut n = self.notch[i].step(u);
            if let Some(a) = inject {
                n += a[i];
            }
            out[i] = self.amp[i].step_linear(n);
        }
        out
    }

    /// The rejection's currents for this sample, from the previous sample's gap errors and
    /// delivered currents (the force the magnets made over the last step).
    #[inline(always)]
    fn rejection_step(&mut self, shakers: &ShakerInputs) -> Option<[f64; 4]> {
        let r = self.rejection.as_mut()?;
        let prev_error_m = std::array::from_fn(|i| self.pid[i].prev_error_m);
        let current_a = std::array::from_fn(|i| self.amp[i].output_a);
        Some(r.step(&prev_error_m, &current_a, shakers))
    }

    /// Installs the rejection `design` (or none), started from the present state: no current at
    /// the test frequency yet, and the present force as its last reading.
    pub fn set_rejection(&mut self, design: Option<ForceFreeDesign>) {
        self.rejection = design.map(ForceFree::new);
        self.settle_rejection();
    }

    fn settle_rejection(&mut self) {
        let prev_error_m = std::array::from_fn(|i| self.pid[i].prev_error_m);
        let current_a = std::array::from_fn(|i| self.amp[i].output_a);
        if let Some(r) = &mut self.rejection {
            r.settle(&prev_error_m, &current_a);
        }
    }

    /// Sets every element to the steady state for constant errors and integrals.
    pub fn set_steady(&mut self, error_m: [f64; 4], integral_a: [f64; 4]) {
        let error_m = remove_component(error_m, self.twist);
        for i in 0..4 {
            self.pid[i].set_steady(error_m[i], integral_a[i]);
            let u = self.pid[i].kp_a_m * error_m[i] + integral_a[i];
            self.notch[i].set_steady(u);
            self.amp[i].output_a = u;
        }
        self.settle_rejection();
    }

    pub fn reset(&mut self) {
        self.set_steady([0.0; 4], [0.0; 4]);
    }

    pub(crate) fn state(&self) -> [f64; CONTROLLER_STATES] {
        let mut s = [0.0; CONTROLLER_STATES];
        for i in 0..4 {
            let p = self.pid[i].state();
            let n = self.notch[i].state();
            s[6 * i..6 * i + 3].copy_from_slice(&p);
            s[6 * i + 3..6 * i + 5].copy_from_slice(&n);
            s[6 * i + 5] = self.amp[i].output_a;
        }
        if let Some(r) = &self.rejection {
            s[BASE_STATES..].copy_from_slice(&r.state());
        }
        s
    }

    pub(crate) fn set_state(&mut self, s: &[f64; CONTROLLER_STATES]) {
        for i in 0..4 {
            self.pid[i].set_state([s[6 * i], s[6 * i + 1], s[6 * i + 2]]);
            self.notch[i].set_state([s[6 * i + 3], s[6 * i + 4]]);
            self.amp[i].output_a = s[6 * i + 5];
        }
        if let Some(r) = &mut self.rejection {
            let mut x = [0.0; REJECTION_STATES];
            x.copy_from_slice(&s[BASE_STATES..]);
            r.set_state(&x);
        }
    }
}

/// `x.clamp(lo, hi)` for bounds already in order (`lo ≤ hi`), without `f64::clamp`'s check of
/// their order (a branch and a compare a call on the step's path): the same values, NaN
/// included.
#[inline(always)]
pub(crate) fn clamp_ordered(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// [`PairControllers`] laid out lane by lane (each quantity of the four pairs side by side) so
/// that a step of all four compiles to packed instructions: the rig's step loop runs a block of
/// samples on a bank taken from its controllers and puts the state back at the end of the block
/// (issue 17: the four pairs one after the other took about 180 instructions a step, the bank
/// about a third of that). The force-free rejection, if the controllers have one, steps inside
/// the bank, inlined (it was a call of its own, 12 % of a force-free campaign's CPU time).
///
/// [`PairBank::step`] does the arithmetic of [`PairControllers::step`] operation for operation,
/// so it gives the same bits (`tests::the_bank_steps_as_the_pair_controllers_do`, with and
/// without a rejection).
#[derive(Debug, Clone, Copy)]
pub struct PairBank<R: Rejector = ()> {
    twist: [f64; 4],
    kp_a_m: [f64; 4],
    ki_dt: [f64; 4],
    d_pole: [f64; 4],
    d_gain: [f64; 4],
    integral_a: [f64; 4],
    derivative_a: [f64; 4],
    prev_error_m: [f64; 4],
    nb: [[f64; 4]; 3],
    na: [[f64; 4]; 2],
    ns: [[f64; 4]; 2],
    gain: [f64; 4],
    max_step_a: [f64; 4],
    output_a: [f64; 4],
    rejection: R,
}

/// The rejection a [`PairBank`] steps: none (`()`, the notch variant) or the force-free loop.
/// The bank's step is compiled once for each, so that neither tests for the other.
pub trait Rejector: Clone {
    /// Whether [`Self::currents`] reads the shakers' forces (the rig's loop computes them only
    /// then).
    const FEEDS_FORWARD: bool;
    /// The currents to add to the four notch outputs this sample, from the last gap errors
    /// (twist removed) and delivered control currents; `None` without a rejection.
    /// `shakers`: the shakers' commanded forces this sample, for the rejection's feedforward.
    fn currents(
        &mut self,
        prev_error_m: &[f64; 4],
        current_a: &[f64; 4],
        shakers: &ShakerInputs,
    ) -> Option<[f64; 4]>;
    /// Puts this rejection (its state) back into the controllers it was taken from.
    fn put(&self, c: &mut PairControllers);
}

impl Rejector for () {
    const FEEDS_FORWARD: bool = false;

    #[inline(always)]
    fn currents(&mut self, _: &[f64; 4], _: &[f64; 4], _: &ShakerInputs) -> Option<[f64; 4]> {
        None
    }

    fn put(&self, c: &mut PairControllers) {
        c.rejection = None;
    }
}

impl Rejector for ForceFreeLanes {
    const FEEDS_FORWARD: bool = true;

    #[inline(always)]
    fn currents(
        &mut self,
        prev_error_m: &[f64; 4],
        current_a: &[f64; 4],
        shakers: &ShakerInputs,
    ) -> Option<[f64; 4]> {
        Some(self.step(prev_error_m, current_a, shakers))
    }

    fn put(&self, c: &mut PairControllers) {
        if let Some(r) = &mut c.rejection {
            ForceFreeLanes::put(self, r);
        }
    }
}

impl<R: Rejector> PairBank<R> {
    /// The bank of `c` with the rejection `rejection`: `()` where `c` has none, the lanes of its
    /// force-free loop ([`ForceFreeLanes::new`]) where it has one.
    pub fn take(c: &PairControllers, rejection: R) -> Self {
        let (p, n, a) = (&c.pid, &c.notch, &c.amp);
        PairBank {
            twist: c.twist,
            kp_a_m: std::array::from_fn(|i| p[i].kp_a_m),
            ki_dt: std::array::from_fn(|i| p[i].ki_dt),
            d_pole: std::array::from_fn(|i| p[i].d_pole),
            d_gain: std::array::from_fn(|i| p[i].d_gain),
            integral_a: std::array::from_fn(|i| p[i].integral_a),
            derivative_a: std::array::from_fn(|i| p[i].derivative_a),
            prev_error_m: std::array::from_fn(|i| p[i].prev_error_m),
            nb: std::array::from_fn(|k| std::array::from_fn(|i| n[i].b[k])),
            na: std::array::from_fn(|k| std::array::from_fn(|i| n[i].a[k])),
            ns: std::array::from_fn(|k| std::array::from_fn(|i| n[i].s[k])),
            gain: std::array::from_fn(|i| a[i].gain),
            max_step_a: std::array::from_fn(|i| a[i].max_step_a),
            output_a: std::array::from_fn(|i| a[i].output_a),
            rejection,
        }
    }

    /// Puts the bank's state (integrals, derivatives, last errors, notch states, amplifier
    /// outputs, the rejection's state) back into `c`, the controllers it was taken from.
    pub fn put(&self, c: &mut PairControllers) {
        for i in 0..4 {
            c.pid[i].integral_a = self.integral_a[i];
            c.pid[i].derivative_a = self.derivative_a[i];
            c.pid[i].prev_error_m = self.prev_error_m[i];
            c.notch[i].s = [self.ns[0][i], self.ns[1][i]];
            c.amp[i].output_a = self.output_a[i];
        }
        self.rejection.put(c);
    }

    /// [`PairControllers::step`] of the four pairs at once.
    #[inline(always)]
    pub fn step(&mut self, error_m: [f64; 4], shakers: &ShakerInputs) -> ([f64; 4], bool) {
        let e = remove_component(error_m, self.twist);
        // The rejection reads the last errors and delivered currents, before this sample's.
        let inject = self
            .rejection
            .currents(&self.prev_error_m, &self.output_a, shakers);
        let mut slewed = false;
        for (i, &e) in e.iter().enumerate() {
            // Pid::step
            self.derivative_a[i] =
                self.d_pole[i] * self.derivative_a[i] + self.d_gain[i] * (e - self.prev_error_m[i]);
            self.prev_error_m[i] = e;
            let u = self.kp_a_m[i] * e + self.integral_a[i] + self.derivative_a[i];
            self.integral_a[i] += self.ki_dt[i] * e;
            // Notch::step
            let mut y = self.nb[0][i] * u + self.ns[0][i];
            self.ns[0][i] = self.nb[1][i] * u - self.na[0][i] * y + self.ns[1][i];
            self.ns[1][i] = self.nb[2][i] * u - self.na[1][i] * y;
            if let Some(a) = inject {
                y += a[i];
            }
            // Amplifier::step
            let delta = self.gain[i] * (y - self.output_a[i]);
            let m = self.max_step_a[i];
            let limited = clamp_ordered(delta, -m, m);
            self.output_a[i] += limited;
            slewed |= limited != delta;
        }
        (self.output_a, slewed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The force-free rejection the pre-flight designs at 650 rad/s for the shipped rig and the
    /// soft bearing.
    fn force_free_design() -> crate::rejection::ForceFreeDesign {
        use crate::profile::{BearingConfig, Rejection, RigConfig, profiles_dir};
        let dir = profiles_dir();
        let mut rig = RigConfig::load(&dir.join("rig/alctr-2017.toml")).unwrap();
        rig.control.rejection = Rejection::ForceFree;
        let b = BearingConfig::load(&dir.join("bearings/soft.toml")).unwrap();
        let m = crate::RigModel::new(rig, b, None).unwrap();
        let d = m.notch_for(650.0).unwrap().rejection.unwrap();
        // As the rig installs it, with its feedforward (the pre-flight's design has none).
        let op = crate::stability::OperatingPoint::nominal(&m);
        let d = crate::rejection::at_operating_point(&m, &d, &Default::default(), &op)
            .unwrap()
            .unwrap();
        assert!(d.feedforward_a_n().iter().flatten().any(|k| *k != 0.0));
        d
    }

    /// The bank against the pair controllers it was taken from, bit for bit, without and with
    /// the force-free rejection, over errors that drive the slew limit too, and its state put
    /// back equals theirs.
    #[test]
    fn the_bank_steps_as_the_pair_controllers_do() {
        let dt = 1e-4;
        let pid = Pid::new(2.75e4, 2.5e6, 35.0, 12566.0, dt);
        let notch = Notch::new(650.0, 0.3, 0.05, dt);
        let amp = Amplifier::new(12566.0, 2000.0, dt);
        for rejection in [None, Some(force_free_design())] {
            let mut c = PairControllers {
                pid: [pid.clone(), pid.clone(), pid.clone(), pid.clone()],
                notch: [notch.clone(), notch.clone(), notch.clone(), notch.clone()],
                amp: [amp.clone(), amp.clone(), amp.clone(), amp.clone()],
                twist: [0.5, -0.5, 0.5, -0.5],
                rejection: None,
            };
            c.set_steady([1e-6, -2e-6, 3e-6, 0.0], [0.1, 0.2, -0.3, 0.4]);
            c.set_rejection(rejection);
            match c.rejection.clone() {
                None => {
                    let bank = PairBank::take(&c, ());
                    bank_follows(c, bank);
                }
                Some(r) => {
                    let bank = PairBank::take(&c, ForceFreeLanes::new(&r));
                    bank_follows(c, bank);
                }
            }
        }
    }

    /// Steps `c` and `bank`, taken from it, side by side (see the test above).
    fn bank_follows<R: Rejector>(mut c: PairControllers, mut bank: PairBank<R>) {
        let dt = 1e-4;
        let mut slews = 0;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let e = std::array::from_fn(|i| {
                4e-5 * (650.0 * t + i as f64).sin() + if k % 700 < 5 { 2e-4 } else { 0.0 }
            });
            // Shakers at 650 rad/s, 300 N and 80 N, for the rejection's feedforward.
            let (sn, cs) = (650.0 * t).sin_cos();
            let shakers = [300.0 * cs, -300.0 * sn, 80.0 * cs, -80.0 * sn];
            let (a, sa) = c.step(e, &shakers);
            let (b, sb) = bank.step(e, &shakers);
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "step {k}");
            assert_eq!(sa, sb, "step {k}");
            slews += usize::from(sa);
        }
        assert!(slews > 0, "the slew limit never acted");
        let mut back = c.clone();
        back.reset();
        bank.put(&mut back);
        assert_eq!(back, c);
        // The rejection acts: its state moved from the settled start.
        if let Some(r) = &c.rejection {
            assert!(r.state()[..6].iter().any(|x| *x != 0.0));
        }
    }

    #[test]
    fn notch_depth_is_exact_at_its_frequency_and_unity_far_away() {
        let dt = 1e-4;
        for w in [120.0, 650.0, 2750.0] {
            let n = Notch::new(w, 0.3, 0.05, dt);
            assert!(
                (n.gain_at(w, dt) - 0.05).abs() < 1e-9,
                "{}",
                n.gain_at(w, dt)
            );
            assert!((n.gain_at(w * 30.0, dt) - 1.0).abs() < 0.01);
        }
    }

    #[test]
    fn notch_steady_state_passes_a_constant() {
        let mut n = Notch::new(650.0, 0.3, 0.01, 1e-4);
        n.set_steady(2.5);
        for _ in 0..10 {
            assert!((n.step(2.5) - 2.5).abs() < 1e-12);
        }
    }

    #[test]
    fn pid_steady_state_holds_its_output() {
        let mut p = Pid::new(2.75e4, 2.5e6, 35.0, 12566.0, 1e-4);
        p.set_steady(1e-6, 0.3);
        let y = p.step(1e-6, 0.0);
        assert!((y - (2.75e4 * 1e-6 + 0.3)).abs() < 1e-12);
    }

    #[test]
    fn pid_derivative_tends_to_kd_times_slope() {
        let (kd, dt) = (35.0, 1e-4);
        let mut p = Pid::new(0.0, 0.0, kd, 12566.0, dt);
        let slope = 1e-3; // m/s
        let mut y = 0.0;
        for k in 0..2000 {
            y = p.step(slope * k as f64 * dt, 0.0);
        }
        assert!((y - kd * slope).abs() < 1e-9 * kd, "{y}");
    }

    #[test]
    fn twist_is_removed_from_the_integrator_input() {
        let w = [0.5, -0.5, 0.5, -0.5];
        let e = remove_component([1.0, 0.0, 1.0, 0.0], w);
        assert!((e[0] - 0.5).abs() < 1e-15 && (e[1] - 0.5).abs() < 1e-15);
    }

    #[test]
    fn amplifier_slew_limit_acts_on_large_steps_only() {
        let mut a = Amplifier::new(12566.0, 20000.0, 1e-4);
        let (_, slewed) = a.step(0.01);
        assert!(!slewed);
        let (y, slewed) = a.step(100.0);
        assert!(slewed);
        assert!((y - (a.output_a)).abs() < 1e-15 && y <= 0.01 + 2.0 + 1e-12);
    }
}
