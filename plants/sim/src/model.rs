//! The linear part of the rig: two 6-DOF rigid bodies, rails, flexures and the bearing, and its
//! exact discretization (thesis §4.2, eq. 4.3–4.18; DESIGN §3 "Numerical method").
//!
//! Coordinates: `q = [u_r; u_h]`, each `u = [x, y, z, α, β, γ]` the small displacement of the
//! body's CG from the nominal position (gaps at nominal, bearing unloaded); the state is
//! `x = [q; q̇]` (24). Gravity, the preload, the magnets and the contact enter as inputs held over
//! each step; the two shakers' sinusoids enter exactly through the per-step response to
//! `cos ωτ` and `sin ωτ`, so a change of test frequency needs new input columns only.
//!
//! Not here: magnets, controllers and sensors (they are inputs and outputs of this model).

use nalgebra::{DMatrix, DVector, Matrix3x6, Matrix6, SMatrix};

use crate::profile::{BearingConfig, Body, RigConfig};

/// Number of mechanical degrees of freedom (two bodies × 6).
pub const DOF: usize = 12;
/// Number of states of the linear part.
pub const STATES: usize = 24;
/// Number of inputs of the discrete model, see [`Input`].
pub const INPUTS: usize = 9;

/// Input columns of the discrete model. Held inputs are constant over a step; the sinusoidal
/// columns multiply `p = a cos ωt_k + b sin ωt_k` (cos column) and `q = b cos ωt_k − a sin ωt_k`
/// (sin column) for a shaker force `a cos ωt + b sin ωt`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(usize)]
pub enum Input {
    /// Gravity on both bodies (multiplier 1).
    Gravity = 0,
    /// Static preload of the excitation shaker, in newtons (pushing the rotor down).
    Preload = 1,
    /// Generalized z force on the housing, in newtons.
    HousingZ = 2,
    /// Generalized moment about x on the housing, in N m.
    HousingAlpha = 3,
    /// Generalized moment about y on the housing, in N m.
    HousingBeta = 4,
    ExcitationCos = 5,
    ExcitationSin = 6,
    CancellationCos = 7,
    CancellationSin = 8,
}

/// The point transform of eq. 4.15: a point at body offset `r` moves by `Q(r) u`.
pub fn q_matrix(r: [f64; 3]) -> Matrix3x6<f64> {
    let [x, y, z] = r;
    Matrix3x6::new(
        1.0, 0.0, 0.0, 0.0, z, -y, //
        0.0, 1.0, 0.0, -z, 0.0, x, //
        0.0, 0.0, 1.0, y, -x, 0.0,
    )
}

/// `Q(r)` stacked over the rotations: the 6-vector of a point's translation and rotation.
pub fn t_matrix(r: [f64; 3]) -> Matrix6<f64> {
    let mut t = Matrix6::zeros();
    t.fixed_view_mut::<3, 6>(0, 0).copy_from(&q_matrix(r));
    t[(3, 3)] = 1.0;
    t[(4, 4)] = 1.0;
    t[(5, 5)] = 1.0;
    t
}

/// The z row of `Q(r)`: how a z force at `r` acts on the body, and how the point's z moves.
pub fn z_row(r: [f64; 3]) -> [f64; 6] {
    [0.0, 0.0, 1.0, r[1], -r[0], 0.0]
}

/// Mass, stiffness and damping of the 12-DOF system and its input directions.
#[derive(Debug, Clone)]
pub struct Mechanics {
    pub mass: DMatrix<f64>,
    pub stiffness: DMatrix<f64>,
    pub damping: DMatrix<f64>,
    /// Bearing deflection map: `u_b = G q` (6 × 12), eq. 4.10 with DESIGN §3's `u_b`.
    pub bearing_map: DMatrix<f64>,
    /// Bearing 6×6 stiffness and damping.
    pub bearing_k: Matrix6<f64>,
    pub bearing_c: Matrix6<f64>,
    /// Generalized force per unit of each input (12 × [`INPUTS`]); the sinusoidal columns hold
    /// the shaker's direction.
    pub input_dirs: DMatrix<f64>,
}

fn body_mass(b: &Body) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for i in 0..3 {
        m[(i, i)] = b.mass_kg;
        for j in 0..3 {
            m[(3 + i, 3 + j)] = b.inertia_kg_m2[i][j];
        }
    }
    m
}

impl Mechanics {
    /// Assembles the model from the rig and the bearing.
    pub fn new(rig: &RigConfig, bearing: &BearingConfig) -> Self {
        let mut mass = DMatrix::zeros(DOF, DOF);
        let mut stiffness = DMatrix::zeros(DOF, DOF);
        let mut damping = DMatrix::zeros(DOF, DOF);
        for (offset, body) in [(0, &rig.rotor), (6, &rig.housing)] {
            mass.view_mut((offset, offset), (6, 6))
                .copy_from(&body_mass(body));
            for i in 0..6 {
                stiffness[(offset + i, offset + i)] = body.support_stiffness[i];
                damping[(offset + i, offset + i)] = body.support_damping[i];
            }
        }
        let mut bearing_k = Matrix6::zeros();
        let mut bearing_c = Matrix6::zeros();
        for i in 0..3 {
            for j in 0..3 {
                bearing_k[(i, j)] = bearing.stiffness_n_m[i][j];
                bearing_c[(i, j)] = bearing.damping_n_s_m[i][j];
            }
            bearing_k[(3 + i, 3 + i)] = bearing.rotational_stiffness_n_m_rad[i];
            bearing_c[(3 + i, 3 + i)] = bearing.rotational_damping_n_m_s_rad[i];
        }
        // u_b = T(r_bh) u_h − T(r_br) u_r; the force on the housing is −(K_b u_b + C_b u̇_b),
        // the opposite on the rotor, so the generalized force is −Gᵀ K_b G q − Gᵀ C_b G q̇.
        let mut g = DMatrix::zeros(6, DOF);
        g.view_mut((0, 0), (6, 6))
            .copy_from(&(-t_matrix(rig.bearing_on_rotor_m)));
        g.view_mut((0, 6), (6, 6))
            .copy_from(&t_matrix(rig.bearing_on_housing_m));
        let kb = DMatrix::from_fn(6, 6, |i, j| bearing_k[(i, j)]);
        let cb = DMatrix::from_fn(6, 6, |i, j| bearing_c[(i, j)]);
        stiffness += g.transpose() * &kb * &g;
        damping += g.transpose() * &cb * &g;

        let mut input_dirs = DMatrix::zeros(DOF, INPUTS);
        let gr = rig.gravity_m_s2;
        input_dirs[(2, Input::Gravity as usize)] = -rig.rotor.mass_kg * gr;
        input_dirs[(8, Input::Gravity as usize)] = -rig.housing.mass_kg * gr;
        let ex = z_row(rig.excitation_shaker_m);
        let can = z_row(rig.cancellation_shaker_m);
        for i in 0..6 {
            // The excitation shaker pushes the rotor down.
            input_dirs[(i, Input::Preload as usize)] = -ex[i];
            input_dirs[(i, Input::ExcitationCos as usize)] = -ex[i];
            input_dirs[(i, Input::ExcitationSin as usize)] = -ex[i];
            // The cancellation shaker pushes the housing up.
            input_dirs[(6 + i, Input::CancellationCos as usize)] = can[i];
            input_dirs[(6 + i, Input::CancellationSin as usize)] = can[i];
        }
        input_dirs[(8, Input::HousingZ as usize)] = 1.0;
        input_dirs[(9, Input::HousingAlpha as usize)] = 1.0;
        input_dirs[(10, Input::HousingBeta as usize)] = 1.0;
        Mechanics {
            mass,
            stiffness,
            damping,
            bearing_map: g,
            bearing_k,
            bearing_c,
            input_dirs,
        }
    }

    /// Continuous-time `ẋ = A x + B u` (24 × 24 and 24 × [`INPUTS`]).
    pub fn continuous(&self) -> (DMatrix<f64>, DMatrix<f64>) {
        let minv = self
            .mass
            .clone()
            .try_inverse()
            .unwrap_or_else(|| DMatrix::zeros(DOF, DOF));
        let mut a = DMatrix::zeros(STATES, STATES);
        a.view_mut((0, DOF), (DOF, DOF)).fill_with_identity();
        a.view_mut((DOF, 0), (DOF, DOF))
            .copy_from(&(-&minv * &self.stiffness));
        a.view_mut((DOF, DOF), (DOF, DOF))
            .copy_from(&(-&minv * &self.damping));
        let mut b = DMatrix::zeros(STATES, INPUTS);
        b.view_mut((DOF, 0), (DOF, INPUTS))
            .copy_from(&(&minv * &self.input_dirs));
        (a, b)
    }

    /// The z force the bearing exerts on the housing, as a row over the state.
    pub fn bearing_force_row(&self) -> DVector<f64> {
        let kz = self.bearing_k.row(2);
        let cz = self.bearing_c.row(2);
        let kb = DMatrix::from_fn(1, 6, |_, j| kz[j]);
        let cb = DMatrix::from_fn(1, 6, |_, j| cz[j]);
        let pos = -(kb * &self.bearing_map);
        let vel = -(cb * &self.bearing_map);
        let mut row = DVector::zeros(STATES);
        for j in 0..DOF {
            row[j] = pos[(0, j)];
            row[DOF + j] = vel[(0, j)];
        }
        row
    }
}

/// Exact zero-order-hold discretization of `(A, B)` over `dt_s`, with the sinusoidal input
/// columns integrated against `cos ωτ` and `sin ωτ` exactly.
///
/// Returns `(Φ, Γ)` with `Γ` of [`INPUTS`] columns, so that one step is `x ← Φ x + Γ u`.
pub fn discretize(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    freq_rad_s: f64,
    dt_s: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let held = [
        Input::Gravity,
        Input::Preload,
        Input::HousingZ,
        Input::HousingAlpha,
        Input::HousingBeta,
    ];
    // Augmented generator: [x, held inputs (constant), oscillator c, s for each shaker].
    let size = n + held.len() + 4;
    let mut m = DMatrix::zeros(size, size);
    m.view_mut((0, 0), (n, n)).copy_from(a);
    for (k, input) in held.iter().enumerate() {
        m.view_mut((0, n + k), (n, 1))
            .copy_from(&b.column(*input as usize));
    }
    let osc = n + held.len();
    for (s, cos_col) in [(0, Input::ExcitationCos), (1, Input::CancellationCos)] {
        let c_idx = osc + 2 * s;
        let s_idx = c_idx + 1;
        // ẋ = A x + b c, ċ = −ω s, ṡ = ω c: with (c, s)(0) = (1, 0) the input is cos ωτ, with
        // (0, 1) it is −sin ωτ.
        m.view_mut((0, c_idx), (n, 1))
            .copy_from(&b.column(cos_col as usize));
        m[(c_idx, s_idx)] = -freq_rad_s;
        m[(s_idx, c_idx)] = freq_rad_s;
    }
    let e = (m * dt_s).exp();
    let phi = e.view((0, 0), (n, n)).into_owned();
    let mut gam = DMatrix::zeros(n, INPUTS);
    for (k, input) in held.iter().enumerate() {
        gam.set_column(*input as usize, &e.view((0, n + k), (n, 1)).column(0));
    }
    for (s, cos_col, sin_col) in [
        (0, Input::ExcitationCos, Input::ExcitationSin),
        (1, Input::CancellationCos, Input::CancellationSin),
    ] {
        let c_idx = osc + 2 * s;
        gam.set_column(cos_col as usize, &e.view((0, c_idx), (n, 1)).column(0));
        gam.set_column(
            sin_col as usize,
            &(-e.view((0, c_idx + 1), (n, 1)).column(0)),
        );
    }
    (phi, gam)
}

/// The inputs of a step that do not feed back, for [`Stepper::step_driven`]: gravity
/// (multiplier 1), the static preload and the two shakers' quadrature amplitudes, each with its
/// force gain applied. While they hold (a block with no ramp in progress), they enter a step as
/// three vectors per block, `r + c p + s q` (`c`, `s` the shakers' phase), instead of six input
/// columns.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Drive {
    /// The excitation shaker's static preload, in newtons ([`Input::Preload`]).
    pub preload_n: f64,
    /// The excitation shaker's force `a cos ωt + b sin ωt` as `[a, b]`, in newtons.
    pub excitation_n: [f64; 2],
    /// The cancellation shaker's force, as [`Self::excitation_n`].
    pub cancellation_n: [f64; 2],
}

impl Drive {
    /// The full input vector of a step at shaker phase `(c, s) = (cos ωt_k, sin ωt_k)` with the
    /// housing's generalized magnet and contact forces `g` ([`Input::HousingZ`] to
    /// [`Input::HousingBeta`]).
    pub fn inputs(&self, g: &[f64; 3], c: f64, s: f64) -> [f64; INPUTS] {
        let [ea, eb] = self.excitation_n;
        let [ca, cb] = self.cancellation_n;
        [
            1.0,
            self.preload_n,
            g[0],
            g[1],
            g[2],
            ea * c + eb * s,
            eb * c - ea * s,
            ca * c + cb * s,
            cb * c - ca * s,
        ]
    }

    /// The three drive vectors of a block of states from its held and sinusoidal input columns
    /// `held` (gravity, preload, excitation cos and sin, cancellation cos and sin): `r`, the
    /// part held over the step, and `p` and `q`, which multiply `cos ωt_k` and `sin ωt_k`.
    /// `Γ u` over those six inputs is `r + c p + s q` (see [`Self::inputs`]).
    fn vectors<const N: usize>(&self, held: &[[f64; N]; 6]) -> [[f64; N]; 3] {
        let [ea, eb] = self.excitation_n;
        let [ca, cb] = self.cancellation_n;
        let [grav, pre, ec, es, cc, cs] = held;
        let r = std::array::from_fn(|i| pre[i].mul_add(self.preload_n, grav[i]));
        let p = std::array::from_fn(|i| {
            ec[i].mul_add(ea, es[i].mul_add(eb, cc[i].mul_add(ca, cs[i] * cb)))
        });
        let q = std::array::from_fn(|i| {
            ec[i].mul_add(eb, (-es[i]).mul_add(ea, cc[i].mul_add(cb, -(cs[i] * ca))))
        });
        [r, p, q]
    }
}

/// The input columns of [`Drive`], in the order of [`Drive::vectors`]'s `held`.
const HELD: [Input; 6] = [
    Input::Gravity,
    Input::Preload,
    Input::ExcitationCos,
    Input::ExcitationSin,
    Input::CancellationCos,
    Input::CancellationSin,
];

/// The input columns of the housing's generalized forces, which feed back.
const FED_BACK: [Input; 3] = [Input::HousingZ, Input::HousingAlpha, Input::HousingBeta];

/// A stepper of the discrete linear part: `x ← Φ x + Γ u`.
pub trait Stepper: Clone + Send + 'static {
    /// Builds the stepper from the continuous model at a test frequency.
    fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, freq_rad_s: f64, dt_s: f64) -> Self;
    /// State `i` in physical order (see the module doc).
    fn get(&self, i: usize) -> f64;
    /// Where physical state `i` sits in [`Stepper::raw`].
    fn index(&self, i: usize) -> usize;
    /// The state in the stepper's own order.
    fn raw(&self) -> &[f64; STATES];
    /// Sets the whole state, in physical order.
    fn set_state(&mut self, x: &[f64; STATES]);
    /// Advances one step.
    fn step(&mut self, u: &[f64; INPUTS]);
    /// Sets the inputs that [`Stepper::step_driven`] holds.
    fn set_drive(&mut self, drive: &Drive);
    /// Advances one step with the inputs of the last [`Stepper::set_drive`] at shaker phase
    /// `(c, s)` and the housing's generalized forces `g`: the step of
    /// `drive.inputs(g, c, s)`, to rounding.
    fn step_driven(&mut self, g: &[f64; 3], c: f64, s: f64);
}

/// The reference stepper: dense Φ and Γ in nalgebra's operator form. It is the test oracle for
/// [`BlockStepper`].
#[derive(Debug, Clone)]
pub struct DenseStepper {
    phi: SMatrix<f64, STATES, STATES>,
    gam: SMatrix<f64, STATES, INPUTS>,
    x: SMatrix<f64, STATES, 1>,
    drive: Drive,
}

impl Stepper for DenseStepper {
    fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, freq_rad_s: f64, dt_s: f64) -> Self {
        let (phi, gam) = discretize(a, b, freq_rad_s, dt_s);
        DenseStepper {
            phi: SMatrix::from_fn(|i, j| phi[(i, j)]),
            gam: SMatrix::from_fn(|i, j| gam[(i, j)]),
            x: SMatrix::zeros(),
            drive: Drive::default(),
        }
    }

    fn get(&self, i: usize) -> f64 {
        self.x[i]
    }

    fn index(&self, i: usize) -> usize {
        i
    }

    fn raw(&self) -> &[f64; STATES] {
        self.x.as_slice().try_into().unwrap_or(&[0.0; STATES])
    }

    fn set_state(&mut self, x: &[f64; STATES]) {
        self.x = SMatrix::from_column_slice(x);
    }

    fn step(&mut self, u: &[f64; INPUTS]) {
        let u = SMatrix::<f64, INPUTS, 1>::from_column_slice(u);
        self.x = self.phi * self.x + self.gam * u;
    }

    fn set_drive(&mut self, drive: &Drive) {
        self.drive = *drive;
    }

    /// The oracle's driven step is its full step of the drive's input vector.
    fn step_driven(&mut self, g: &[f64; 3], c: f64, s: f64) {
        let u = self.drive.inputs(g, c, s);
        self.step(&u);
    }
}

/// One decoupled block of the fast stepper, of compile-time size `N` so that its column-major
/// multiply unrolls and vectorizes without reordering any sum.
#[derive(Debug, Clone)]
struct Fixed<const N: usize> {
    /// Offset of the block in the permuted state.
    offset: usize,
    /// Columns of Φ of the block.
    phi: [[f64; N]; N],
    /// Inputs that reach the block, with their columns of Γ.
    gam: Vec<(usize, [f64; N])>,
    /// The columns of Γ of the [`HELD`] inputs.
    held: [[f64; N]; 6],
    /// The columns of Γ of the [`FED_BACK`] inputs (zero where one does not reach the block:
    /// fixed-length loops cost fewer instructions than skipping them).
    fed_back: [[f64; N]; 3],
    /// The drive vectors `r`, `p`, `q` of [`Drive::vectors`], set by [`Stepper::set_drive`].
    drive: [[f64; N]; 3],
}

impl<const N: usize> Fixed<N> {
    fn new(offset: usize, phi: &DMatrix<f64>, gam: &DMatrix<f64>) -> Self {
        let cols = std::array::from_fn(|j| std::array::from_fn(|i| phi[(i, j)]));
        let gam_cols = (0..INPUTS)
            .filter(|&q| gam.column(q).iter().any(|v| *v != 0.0))
            .map(|q| (q, std::array::from_fn(|i| gam[(i, q)])))
            .collect();
        let column = |q: Input| std::array::from_fn(|i| gam[(i, q as usize)]);
        Fixed {
            offset,
            phi: cols,
            gam: gam_cols,
            held: HELD.map(column),
            fed_back: FED_BACK.map(column),
            drive: [[0.0; N]; 3],
        }
    }

    fn set_drive(&mut self, drive: &Drive) {
        self.drive = drive.vectors(&self.held);
    }

    /// [`Self::step`] with the drive vectors in place of the held and sinusoidal columns.
    #[inline(always)]
    fn step_driven(&self, x: &mut Buf, g: &[f64; 3], c: f64, s: f64) {
        let offset = self.offset & (BUF - 1);
        let Some(ys) = x[offset..].first_chunk_mut::<N>() else {
            return;
        };
        let xs = *ys;
        let [r, p, q] = &self.drive;
        let mut y: [f64; N] = std::array::from_fn(|i| p[i].mul_add(c, q[i].mul_add(s, r[i])));
        for (col, xj) in self.phi.iter().zip(&xs) {
            for (yi, p) in y.iter_mut().zip(col) {
                *yi = p.mul_add(*xj, *yi);
            }
        }
        for (col, gj) in self.fed_back.iter().zip(g) {
            for (yi, b) in y.iter_mut().zip(col) {
                *yi = b.mul_add(*gj, *yi);
            }
        }
        ys.copy_from_slice(&y);
    }

    /// Advances the block in place in `x`: it reads the whole of its own slice before it writes
    /// it, and no other block reads that slice.
    #[inline(always)]
    fn step(&self, x: &mut Buf, u: &[f64; INPUTS]) {
        // The offset masked below `BUF` (it is, `BlockStepper::build`) and `N` at most 8, so the
        // slice lies inside the buffer without a bounds check.
        let offset = self.offset & (BUF - 1);
        let Some(ys) = x[offset..].first_chunk_mut::<N>() else {
            return;
        };
        let xs = *ys;
        let mut y = [0.0; N];
        for (col, xj) in self.phi.iter().zip(&xs) {
            for (yi, p) in y.iter_mut().zip(col) {
                *yi = p.mul_add(*xj, *yi);
            }
        }
        for (q, col) in &self.gam {
            let uq = u[*q];
            for (yi, g) in y.iter_mut().zip(col) {
                *yi = g.mul_add(uq, *yi);
            }
        }
        ys.copy_from_slice(&y);
    }
}

/// A block of any size (cross-coupled bearings merge blocks), row-major.
#[derive(Debug, Clone)]
struct Block {
    offset: usize,
    size: usize,
    phi: Vec<f64>,
    /// Γ of the block: row `i` of the block, column `q` at `i * INPUTS + q` (an input that does
    /// not reach the block adds exact zeros).
    gam: Vec<f64>,
    /// The drive vectors `r`, `p`, `q` ([`Drive::vectors`]) one after another.
    drive: Vec<f64>,
}

impl Block {
    fn new(offset: usize, phi: &DMatrix<f64>, gam: &DMatrix<f64>) -> Self {
        let size = phi.nrows();
        Block {
            offset,
            size,
            phi: (0..size)
                .flat_map(|i| (0..size).map(move |j| phi[(i, j)]))
                .collect(),
            gam: (0..size)
                .flat_map(|i| (0..INPUTS).map(move |q| gam[(i, q)]))
                .collect(),
            drive: vec![0.0; 3 * size],
        }
    }

    fn set_drive(&mut self, drive: &Drive) {
        for i in 0..self.size {
            let row = &self.gam[i * INPUTS..(i + 1) * INPUTS];
            let [[r], [p], [q]] = drive.vectors(&HELD.map(|h| [row[h as usize]]));
            self.drive[i] = r;
            self.drive[self.size + i] = p;
            self.drive[2 * self.size + i] = q;
        }
    }

    fn step_driven(&self, x: &mut Buf, g: &[f64; 3], c: f64, s: f64) {
        let mut old = [0.0; STATES];
        old[..self.size].copy_from_slice(&x[self.offset..self.offset + self.size]);
        let xs = &old[..self.size];
        for i in 0..self.size {
            let row = &self.phi[i * self.size..(i + 1) * self.size];
            let (r, p, q) = (
                self.drive[i],
                self.drive[self.size + i],
                self.drive[2 * self.size + i],
            );
            let mut acc = p.mul_add(c, q.mul_add(s, r));
            for (p, x) in row.iter().zip(xs) {
                acc = p.mul_add(*x, acc);
            }
            let grow = &self.gam[i * INPUTS..(i + 1) * INPUTS];
            for (f, gj) in FED_BACK.iter().zip(g) {
                acc = grow[*f as usize].mul_add(*gj, acc);
            }
            x[self.offset + i] = acc;
        }
    }

    fn step(&self, x: &mut Buf, u: &[f64; INPUTS]) {
        // A copy of the block's states: the rows below overwrite them.
        let mut old = [0.0; STATES];
        old[..self.size].copy_from_slice(&x[self.offset..self.offset + self.size]);
        let xs = &old[..self.size];
        for i in 0..self.size {
            let row = &self.phi[i * self.size..(i + 1) * self.size];
            let mut acc = 0.0;
            for (p, x) in row.iter().zip(xs) {
                acc = p.mul_add(*x, acc);
            }
            let grow = &self.gam[i * INPUTS..(i + 1) * INPUTS];
            for (g, uq) in grow.iter().zip(u) {
                acc = g.mul_add(*uq, acc);
            }
            x[self.offset + i] = acc;
        }
    }
}

/// The kernels of the blocks, one list per size. The fixed-size kernels hold their matrices
/// inline on purpose: the step loop should not chase pointers. One list per size, rather than
/// one list of an enum, spares the step a `match` per block (about 50 instructions of some
/// 2,900 a step; issue 17).
#[derive(Debug, Clone, Default)]
struct Kernels {
    k2: Vec<Fixed<2>>,
    k4: Vec<Fixed<4>>,
    k6: Vec<Fixed<6>>,
    k8: Vec<Fixed<8>>,
    any: Vec<Block>,
}

/// The fast stepper: the state is permuted into the decoupled subsystems of `A` (for the nominal
/// rig: z, x–β, y–α and γ), each discretized exactly on its own, and each step multiplies only
/// within blocks and only by the inputs that reach them. With cross-coupled bearing terms the
/// blocks merge and it degrades gracefully to the dense cost.
#[derive(Debug, Clone)]
pub struct BlockStepper {
    /// `perm[i]` = position of physical state `i` in the permuted state.
    perm: [u8; STATES],
    blocks: Kernels,
    /// The blocks no input reaches (for the nominal rig the rotor's and the housing's γ, 2 states
    /// each): at rest they stay at rest, and they are stepped only while one of them is not
    /// (about 25 instructions a step, issue 17).
    free: Kernels,
    /// Whether a state of a [`Self::free`] block is not zero.
    free_moving: bool,
    /// The block sizes in state order.
    sizes: Vec<usize>,
    /// The drive the blocks' drive vectors were last set from ([`Stepper::set_drive`]).
    drive: Option<Drive>,
    /// The state, in its first [`STATES`] entries; each block advances its own part in place
    /// (two buffers and the choice between them cost about 10 instructions a step).
    x: Buf,
}

/// [`STATES`] rounded up to a power of 2: a fixed-size block's offset is masked with `BUF − 1`.
const BUF: usize = 32;

/// The state buffer of the fast stepper, of 256 entries: a permuted index (a `u8`) then needs
/// neither a bounds check nor a mask (the rig reads 18 states a step, about 18 instructions
/// fewer), and a fixed-size block (at most 8 states) at an offset masked below `BUF` lies
/// inside it. The state is in the first [`STATES`].
type Buf = [f64; 256];

/// Connected components of the coupling graph of `a` (and of the inputs' targets, which do not
/// couple states). Each component is a sorted list of state indices.
fn components(a: &DMatrix<f64>) -> Vec<Vec<usize>> {
    let n = a.nrows();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for i in 0..n {
        for j in 0..n {
            if a[(i, j)] != 0.0 {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                if ri != rj {
                    parent[ri] = rj;
                }
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut root_of_group: Vec<usize> = Vec::new();
    for i in 0..n {
        let r = find(&mut parent, i);
        match root_of_group.iter().position(|&g| g == r) {
            Some(k) => groups[k].push(i),
            None => {
                root_of_group.push(r);
                groups.push(vec![i]);
            }
        }
    }
    groups
}

impl BlockStepper {
    fn build(a: &DMatrix<f64>, b: &DMatrix<f64>, freq_rad_s: f64, dt_s: f64) -> Self {
        let groups = components(a);
        let mut perm = [0u8; STATES];
        let mut blocks = Kernels::default();
        let mut free = Kernels::default();
        let mut sizes = Vec::with_capacity(groups.len());
        let mut offset = 0;
        for g in &groups {
            let size = g.len();
            let sub_a = DMatrix::from_fn(size, size, |i, j| a[(g[i], g[j])]);
            let sub_b = DMatrix::from_fn(size, INPUTS, |i, j| b[(g[i], j)]);
            let (phi, gam) = discretize(&sub_a, &sub_b, freq_rad_s, dt_s);
            for (k, &st) in g.iter().enumerate() {
                // Below `STATES`, so it fits.
                perm[st] = (offset + k) as u8;
            }
            let reached = gam.iter().any(|v| *v != 0.0);
            let kernels = if reached { &mut blocks } else { &mut free };
            match size {
                2 => kernels.k2.push(Fixed::new(offset, &phi, &gam)),
                4 => kernels.k4.push(Fixed::new(offset, &phi, &gam)),
                6 => kernels.k6.push(Fixed::new(offset, &phi, &gam)),
                8 => kernels.k8.push(Fixed::new(offset, &phi, &gam)),
                _ => kernels.any.push(Block::new(offset, &phi, &gam)),
            }
            sizes.push(size);
            offset += size;
        }
        BlockStepper {
            perm,
            blocks,
            free,
            free_moving: false,
            sizes,
            drive: None,
            x: [0.0; 256],
        }
    }

    /// Sizes of the decoupled blocks (for benchmarks and tests).
    pub fn block_sizes(&self) -> Vec<usize> {
        self.sizes.clone()
    }
}

impl Stepper for BlockStepper {
    fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, freq_rad_s: f64, dt_s: f64) -> Self {
        Self::build(a, b, freq_rad_s, dt_s)
    }

    #[inline]
    fn get(&self, i: usize) -> f64 {
        self.x[usize::from(self.perm[i])]
    }

    fn index(&self, i: usize) -> usize {
        usize::from(self.perm[i])
    }

    #[inline]
    fn raw(&self) -> &[f64; STATES] {
        self.x.first_chunk::<STATES>().unwrap_or(&[0.0; STATES])
    }

    fn set_state(&mut self, x: &[f64; STATES]) {
        for (i, v) in x.iter().enumerate() {
            self.x[usize::from(self.perm[i])] = *v;
        }
        self.free_moving = !self.free.at_rest(&self.x);
    }

    /// Sets the blocks' drive vectors, unless they already hold this drive's: most blocks of a
    /// test hold the same amplitudes as the last, and setting them costs about 2,200
    /// instructions, some 20 a step (issue 17).
    fn set_drive(&mut self, drive: &Drive) {
        if self.drive == Some(*drive) {
            return;
        }
        self.blocks.set_drive(drive);
        self.drive = Some(*drive);
    }

    #[inline(always)]
    fn step_driven(&mut self, g: &[f64; 3], c: f64, s: f64) {
        self.blocks.step_driven(&mut self.x, g, c, s);
        if self.free_moving {
            self.free.step_driven(&mut self.x, g, c, s);
        }
    }

    #[inline(always)]
    fn step(&mut self, u: &[f64; INPUTS]) {
        self.blocks.step(&mut self.x, u);
        if self.free_moving {
            self.free.step(&mut self.x, u);
        }
    }
}

impl Kernels {
    fn set_drive(&mut self, drive: &Drive) {
        self.k2.iter_mut().for_each(|f| f.set_drive(drive));
        self.k4.iter_mut().for_each(|f| f.set_drive(drive));
        self.k6.iter_mut().for_each(|f| f.set_drive(drive));
        self.k8.iter_mut().for_each(|f| f.set_drive(drive));
        self.any.iter_mut().for_each(|b| b.set_drive(drive));
    }

    /// Advances every block by [`Stepper::step_driven`], in place in `x`.
    #[inline(always)]
    fn step_driven(&self, x: &mut Buf, g: &[f64; 3], c: f64, s: f64) {
        // Plain loops, as in `step`.
        for f in &self.k2 {
            f.step_driven(x, g, c, s);
        }
        for f in &self.k4 {
            f.step_driven(x, g, c, s);
        }
        for f in &self.k6 {
            f.step_driven(x, g, c, s);
        }
        for f in &self.k8 {
            f.step_driven(x, g, c, s);
        }
        for b in &self.any {
            b.step_driven(x, g, c, s);
        }
    }

    /// Advances every block by [`Stepper::step`], in place in `x`.
    #[inline(always)]
    fn step(&self, x: &mut Buf, u: &[f64; INPUTS]) {
        // Plain loops, not `for_each`: its closure is a function of its own that is not inlined
        // into the AVX2 copy of the rig's step loop (`SimRig::run_block`).
        for f in &self.k2 {
            f.step(x, u);
        }
        for f in &self.k4 {
            f.step(x, u);
        }
        for f in &self.k6 {
            f.step(x, u);
        }
        for f in &self.k8 {
            f.step(x, u);
        }
        for b in &self.any {
            b.step(x, u);
        }
    }

    /// Whether every state of these blocks in `x` is zero.
    fn at_rest(&self, x: &Buf) -> bool {
        let zero = |offset: usize, n: usize| x[offset..offset + n].iter().all(|v| *v == 0.0);
        self.k2.iter().all(|f| zero(f.offset, 2))
            && self.k4.iter().all(|f| zero(f.offset, 4))
            && self.k6.iter().all(|f| zero(f.offset, 6))
            && self.k8.iter().all(|f| zero(f.offset, 8))
            && self.any.iter().all(|b| zero(b.offset, b.size))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast stepper against the dense oracle, in the closed loop of the whole rig, over more
    /// than one identification's plant time (about 2.3 s at 650 rad/s) with both shakers on and
    /// the Table 2 errors: every state at every block boundary and every output channel at every
    /// sample agrees to 1e-9 of that signal's range over the run.
    /// Two rigs of the shipped profiles with the Table 2 errors, each sent the benchmark's
    /// commands with error seed `seed`.
    fn two_rigs<A: Stepper, B: Stepper>(seed: u64) -> (crate::SimRig<A>, crate::SimRig<B>) {
        use alc_plant::{Command, Plant};

        use crate::rig::{SimRig, Start};

        let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles");
        let model = crate::load_model(
            &p.join("rig/alctr-2017.toml"),
            &p.join("bearings/soft.toml"),
            Some(&p.join("errors/thesis-table2.toml")),
        )
        .unwrap();
        let mut a: SimRig<A> = SimRig::new(model.clone(), "a", Start::Levitating).unwrap();
        let mut b: SimRig<B> = SimRig::new(model.clone(), "b", Start::Levitating).unwrap();
        for (id, kind) in crate::bench::commands(&model, seed).into_iter().enumerate() {
            let c = |kind| Command {
                id: id as u64 + 1,
                kind,
            };
            assert!(a.command(c(kind)).unwrap().accepted);
            assert!(b.command(c(kind)).unwrap().accepted);
        }
        (a, b)
    }

    #[test]
    fn a_cached_stepper_steps_as_a_freshly_built_one() {
        let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles");
        let model = crate::load_model(
            &p.join("rig/alctr-2017.toml"),
            &p.join("bearings/soft.toml"),
            None,
        )
        .unwrap();
        let dt = model.rig.dt_s();
        let first: BlockStepper = model.stepper(650.0);
        let mut cached: BlockStepper = model.stepper(650.0);
        let mut fresh = BlockStepper::new(&model.a, &model.b, 650.0, dt);
        let mut other: BlockStepper = model.stepper(120.0);
        let x0: [f64; STATES] = std::array::from_fn(|i| (i as f64 * 0.37).sin() * 1e-5);
        let u: [f64; INPUTS] = std::array::from_fn(|q| (q as f64 * 0.11).cos());
        for s in [&mut cached, &mut fresh, &mut other] {
            s.set_state(&x0);
            for _ in 0..100 {
                s.step(&u);
            }
        }
        for i in 0..STATES {
            assert_eq!(first.get(i), 0.0, "a cached stepper starts at rest");
            assert_eq!(cached.get(i).to_bits(), fresh.get(i).to_bits(), "state {i}");
        }
        // Another frequency is another stepper (its sinusoidal inputs differ).
        assert!((0..STATES).any(|i| other.get(i).to_bits() != fresh.get(i).to_bits()));
    }

    #[test]
    fn the_fast_stepper_follows_the_dense_oracle_over_an_identification() {
        use alc_plant::SampleBlock;

        let (mut fast, mut dense) = two_rigs::<BlockStepper, DenseStepper>(3);
        // Signals: 24 states (block ends), then the output channels (every sample).
        let channels = |b: &SampleBlock| -> Vec<[f64; alc_plant::BLOCK_LEN]> {
            let mut v = b.gap_m.to_vec();
            v.extend(b.coil_current_a);
            v.push(b.accel_m_s2[0]);
            v.extend(b.rel_disp_m);
            v.push(b.truth_bearing_force_n);
            v.push(b.truth_housing_accel_m_s2);
            v
        };
        let (mut bf, mut bd) = (SampleBlock::empty(), SampleBlock::empty());
        let blocks = 300;
        let mut states = vec![(0.0f64, f64::MAX, f64::MIN); STATES];
        let mut outputs: Vec<(f64, f64, f64)> = Vec::new();
        let track = |acc: &mut (f64, f64, f64), a: f64, b: f64| {
            acc.0 = acc.0.max((a - b).abs());
            acc.1 = acc.1.min(b);
            acc.2 = acc.2.max(b);
        };
        for _ in 0..blocks {
            fast.run_block(&mut bf);
            dense.run_block(&mut bd);
            assert_eq!(bf.header.flags, bd.header.flags);
            for (i, acc) in states.iter_mut().enumerate() {
                track(acc, fast.state(i), dense.state(i));
            }
            let (cf, cd) = (channels(&bf), channels(&bd));
            outputs.resize(cf.len(), (0.0, f64::MAX, f64::MIN));
            for ((acc, a), b) in outputs.iter_mut().zip(&cf).zip(&cd) {
                for (x, y) in a.iter().zip(b) {
                    track(acc, *x, *y);
                }
            }
        }
        let worst = |accs: &[(f64, f64, f64)]| {
            accs.iter()
                .enumerate()
                .map(|(i, (d, lo, hi))| {
                    // A signal the loads never reach (the rotor's γ) stays put in both.
                    let range = hi - lo;
                    if range == 0.0 {
                        assert_eq!(*d, 0.0, "signal {i} is constant in the oracle only");
                        return (0.0, i);
                    }
                    (d / range, i)
                })
                .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
        };
        let (ws, is) = worst(&states);
        let (wo, io) = worst(&outputs);
        assert!(ws < 1e-9, "state {is} differs by '{ws:e}' of its range");
        assert!(
            wo < 1e-9,
            "output channel {io} differs by '{wo:e}' of its range"
        );
        // The comparison can fail: nearly all the signals move.
        let moving = states.iter().filter(|(_, lo, hi)| hi - lo > 0.0).count();
        assert!(moving >= 16, "only {moving} states move");
        assert!(outputs.iter().all(|(_, lo, hi)| hi - lo > 0.0));
        eprintln!("fast vs dense: states {ws:e}, outputs {wo:e} of range");
    }

    /// `SimRig::run_block` on an AVX2 CPU runs a copy of the step loop compiled for AVX2; it
    /// must give the baseline copy's bits, sample for sample: over the shakers' ramps and an
    /// identification's worth of settled blocks, with the Table 2 errors and noise, every
    /// channel, every flag and every state. (On a CPU without AVX2 both rigs run the baseline
    /// copy and the test checks nothing new.)
    #[test]
    fn the_avx2_step_loop_gives_the_baseline_bits() {
        use alc_plant::SampleBlock;

        let (mut fast, mut base) = two_rigs::<BlockStepper, BlockStepper>(5);
        let bits = |b: &SampleBlock| -> Vec<u64> {
            let mut v = Vec::new();
            let mut push =
                |ch: &[f64; alc_plant::BLOCK_LEN]| v.extend(ch.iter().map(|x| x.to_bits()));
            b.gap_m.iter().for_each(&mut push);
            b.coil_current_a.iter().for_each(&mut push);
            b.accel_m_s2.iter().for_each(&mut push);
            b.rel_disp_m.iter().for_each(&mut push);
            b.shaker_force_n.iter().for_each(&mut push);
            push(&b.truth_bearing_force_n);
            push(&b.truth_housing_accel_m_s2);
            v
        };
        let (mut bf, mut bb) = (SampleBlock::empty(), SampleBlock::empty());
        for block in 0..250 {
            fast.run_block(&mut bf);
            base.run_block_portable(&mut bb);
            assert_eq!(bf.header.flags, bb.header.flags, "block {block}");
            assert!(bits(&bf) == bits(&bb), "block {block}: the samples differ");
            for i in 0..STATES {
                assert_eq!(
                    fast.state(i).to_bits(),
                    base.state(i).to_bits(),
                    "state {i}"
                );
            }
        }
        // The comparison can fail: the rig moves.
        assert!(
            bf.coil_current_a[0]
                .iter()
                .any(|i| *i != bb.coil_current_a[0][0])
        );
    }

    #[test]
    fn q_matrix_moves_a_point_by_translation_plus_rotation_cross_r() {
        let r = [0.1, -0.2, 0.3];
        let u = nalgebra::Vector6::new(1e-3, 2e-3, 3e-3, 1e-2, -2e-2, 3e-2);
        let d = q_matrix(r) * u;
        let t = nalgebra::Vector3::new(u[0], u[1], u[2]);
        let th = nalgebra::Vector3::new(u[3], u[4], u[5]);
        let rr = nalgebra::Vector3::new(r[0], r[1], r[2]);
        let expect = t + th.cross(&rr);
        assert!((d - expect).norm() < 1e-15);
    }

    /// The rig's continuous model at 650 rad/s, for the stepper tests below.
    fn rig_model() -> std::sync::Arc<crate::RigModel> {
        let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../profiles");
        crate::load_model(
            &p.join("rig/alctr-2017.toml"),
            &p.join("bearings/soft.toml"),
            None,
        )
        .unwrap()
    }

    /// A drive with the preload and both shakers on, for the stepper tests.
    const TEST_DRIVE: Drive = Drive {
        preload_n: 480.0,
        excitation_n: [350.0, -120.0],
        cancellation_n: [-90.0, 200.0],
    };

    /// The fast stepper and the dense oracle of the shipped rig at 650 rad/s, at rest, and the
    /// rig's sample period.
    fn steppers_at_650() -> (BlockStepper, DenseStepper, f64) {
        let model = rig_model();
        let dt = model.rig.dt_s();
        (
            BlockStepper::new(&model.a, &model.b, 650.0, dt),
            DenseStepper::new(&model.a, &model.b, 650.0, dt),
            dt,
        )
    }

    /// Asserts that the fast stepper's state is within 1e-10 of the state's size of the dense
    /// oracle's; `what` names the case in the message.
    fn assert_on_the_oracle(fast: &BlockStepper, dense: &DenseStepper, what: &str) {
        let gap = relative_gap(fast, dense);
        assert!(
            gap < 1e-10,
            "{what} is '{gap:e}' of the state off the oracle"
        );
    }

    /// The largest difference between two steppers' states, over the larger state's size.
    fn relative_gap<A: Stepper, B: Stepper>(a: &A, b: &B) -> f64 {
        let size = (0..STATES).map(|i| b.get(i).abs()).fold(0.0, f64::max);
        assert!(size > 0.0);
        (0..STATES)
            .map(|i| (a.get(i) - b.get(i)).abs())
            .fold(0.0, f64::max)
            / size
    }

    /// `step_driven` is the full step of the drive's inputs: the fast stepper's three drive
    /// vectors against the dense oracle stepping the nine inputs, over 2,000 steps with both
    /// shakers and the preload on and housing forces that change every step.
    #[test]
    fn a_driven_step_is_the_step_of_its_inputs() {
        let (mut fast, mut dense, dt) = steppers_at_650();
        let mut full = fast.clone();
        let drive = TEST_DRIVE;
        fast.set_drive(&drive);
        let w_dt = 650.0 * dt;
        for k in 0..2000 {
            let (s, c) = (k as f64 * w_dt).sin_cos();
            let t = k as f64 * 1e-3;
            let g = [400.0 * t.sin(), 3.0 * t.cos(), -2.0 * (2.0 * t).sin()];
            fast.step_driven(&g, c, s);
            full.step(&drive.inputs(&g, c, s));
            dense.step(&drive.inputs(&g, c, s));
        }
        // The same blocks stepped with the nine inputs: only the sums' order differs.
        let gap = relative_gap(&fast, &full);
        assert!(gap < 1e-13, "the driven step is '{gap:e}' of the state off");
        // The dense oracle (a different product over the whole state).
        assert_on_the_oracle(&fast, &dense, "the fast stepper");
        // The comparison can fail: with another drive the states part.
        let mut other = fast.clone();
        other.set_drive(&Drive {
            preload_n: 481.0,
            ..drive
        });
        for _ in 0..100 {
            other.step_driven(&[0.0; 3], 1.0, 0.0);
            fast.step_driven(&[0.0; 3], 1.0, 0.0);
        }
        assert!(relative_gap(&other, &fast) > 1e-9);
    }

    /// A drive set again is the drive stepped: [`BlockStepper::set_drive`] skips a drive equal
    /// to the last one, and only that. Drives A, A (set again), B, A, B, each over a stretch of
    /// steps, step as the dense oracle set to each in turn.
    #[test]
    fn a_changed_drive_is_stepped_and_a_repeated_one_kept() {
        let (mut fast, mut dense, dt) = steppers_at_650();
        let other = Drive {
            excitation_n: [-40.0, 310.0],
            ..TEST_DRIVE
        };
        let w_dt = 650.0 * dt;
        for (stretch, drive) in [TEST_DRIVE, TEST_DRIVE, other, TEST_DRIVE, other]
            .iter()
            .enumerate()
        {
            fast.set_drive(drive);
            dense.set_drive(drive);
            for k in 0..300 {
                let (s, c) = ((stretch * 300 + k) as f64 * w_dt).sin_cos();
                fast.step_driven(&[10.0, -1.0, 0.5], c, s);
                dense.step_driven(&[10.0, -1.0, 0.5], c, s);
            }
            assert_on_the_oracle(
                &fast,
                &dense,
                &format!("after drive {stretch} the fast stepper"),
            );
        }
    }

    /// A block of any size (here all 24 states, coupled by a small cross-coupling the nominal
    /// rig does not have) steps the full inputs and the drive as the dense oracle does.
    #[test]
    fn a_merged_block_steps_and_drives_as_the_oracle() {
        let model = rig_model();
        let dt = model.rig.dt_s();
        let mut a = model.a.clone();
        // Couple every decoupled subsystem into one: small velocity couplings into the first
        // acceleration row from every velocity, and back.
        for j in DOF..STATES {
            a[(DOF, j)] += 1e-3;
            a[(j, DOF)] += 1e-3;
        }
        let mut fast = BlockStepper::new(&a, &model.b, 650.0, dt);
        assert_eq!(fast.block_sizes(), vec![STATES], "one merged block");
        let mut dense = DenseStepper::new(&a, &model.b, 650.0, dt);
        let drive = TEST_DRIVE;
        fast.set_drive(&drive);
        let w_dt = 650.0 * dt;
        for k in 0..1000 {
            let (s, c) = (k as f64 * w_dt).sin_cos();
            let g = [100.0 * (k as f64 * 1e-2).sin(), 1.0, -0.5];
            if k % 2 == 0 {
                fast.step_driven(&g, c, s);
            } else {
                fast.step(&drive.inputs(&g, c, s));
            }
            dense.step(&drive.inputs(&g, c, s));
        }
        assert_on_the_oracle(&fast, &dense, "the merged block");
    }

    /// The blocks no input reaches (the rotor's and the housing's γ) stay exactly at rest while
    /// they are, and move as the dense oracle's once a state puts them in motion.
    #[test]
    fn a_block_no_input_reaches_rests_until_it_is_set_moving() {
        let (mut fast, mut dense, _) = steppers_at_650();
        let free = fast.free.k2.len() + fast.free.k4.len();
        assert!(free >= 2, "the nominal rig's γ blocks are free");
        let u: [f64; INPUTS] = std::array::from_fn(|q| 10.0 * (q as f64 * 0.7).cos());
        for _ in 0..500 {
            fast.step(&u);
            dense.step(&u);
        }
        // γ is the last coordinate of each body: states 5 and 11, velocities 17 and 23.
        for i in [5, 11, 17, 23] {
            assert_eq!(fast.get(i), 0.0, "state {i}");
            assert_eq!(dense.get(i), 0.0, "state {i}");
        }
        assert!(!fast.free_moving);
        let mut x: [f64; STATES] = std::array::from_fn(|i| fast.get(i));
        x[11] = 1e-4;
        x[23] = -2e-3;
        fast.set_state(&x);
        dense.set_state(&x);
        assert!(fast.free_moving);
        for _ in 0..500 {
            fast.step(&u);
            dense.step(&u);
        }
        assert!(fast.get(11) != 1e-4, "the housing's γ moves");
        let gap = relative_gap(&fast, &dense);
        assert!(gap < 1e-12, "'{gap:e}' of the state off");
    }

    #[test]
    fn discretization_matches_a_closed_form_oscillator() {
        // One mass on a spring: x'' = −ω0² x + f/m, forced by cos ωt; compare one step with the
        // closed-form ZOH and forced solutions.
        let (m, k): (f64, f64) = (2.0, 800.0);
        let w0 = (k / m).sqrt();
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -k / m, 0.0]);
        let mut b = DMatrix::zeros(2, INPUTS);
        b[(1, Input::HousingZ as usize)] = 1.0 / m;
        b[(1, Input::CancellationCos as usize)] = 1.0 / m;
        b[(1, Input::CancellationSin as usize)] = 1.0 / m;
        let (w, h) = (7.0, 0.01);
        let (phi, gam) = discretize(&a, &b, w, h);
        let (c, s) = ((w0 * h).cos(), (w0 * h).sin());
        assert!((phi[(0, 0)] - c).abs() < 1e-14);
        assert!((phi[(0, 1)] - s / w0).abs() < 1e-14);
        // ZOH of a constant force: x(h) = (1 − cos ω0h)/k.
        assert!((gam[(0, Input::HousingZ as usize)] - (1.0 - c) / k).abs() < 1e-16);
        // Response to cos ωτ from rest: x(h) = (cos ωh − cos ω0h) / (m (ω0² − ω²)).
        let xc = ((w * h).cos() - c) / (m * (w0 * w0 - w * w));
        assert!((gam[(0, Input::CancellationCos as usize)] - xc).abs() < 1e-15);
        // Response to sin ωτ from rest: x(h) = (sin ωh − (ω/ω0) sin ω0h) / (m (ω0² − ω²)).
        let xs = ((w * h).sin() - w / w0 * s) / (m * (w0 * w0 - w * w));
        assert!((gam[(0, Input::CancellationSin as usize)] - xs).abs() < 1e-15);
    }
}
