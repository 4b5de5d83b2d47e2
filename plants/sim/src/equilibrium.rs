//! The static equilibrium the rig starts from (DESIGN §3: "solved once").
//!
//! Levitating: Newton's method on the nonlinear statics, with unknowns the 12 displacements and
//! the integral terms in the rigid-body subspace of the four loops (the twist component of the
//! integrators is zero, see `control`). The conditions are force balance on both bodies and a
//! zero rigid-body component of the gap errors, which is where the integrators come to rest.
//! Landed: the housing rests on the four touchdown corners, treated as linear springs.

use nalgebra::{DMatrix, DVector};

use crate::model::{DOF, Input, STATES, Stepper};
use crate::rig::{SimError, SimRig};

/// Iteration cap of the Newton solve: from the initial guess the shipped rigs converge in
/// under ten iterations, so 30 without convergence means there is no nearby solution.
pub const NEWTON_MAX_ITERATIONS: usize = 30;

/// The smallest fraction of a Newton step the solve's line search tries (2⁻²⁰); below it the
/// step is taken as it is, and the iteration cap decides.
const LINE_SEARCH_MIN_SCALE: f64 = 1e-6;

/// A static solution: the state, the integral terms and the steady gap errors.
pub(crate) type Statics = ([f64; STATES], [f64; 4], [f64; 4]);

/// Solves the statics with the excitation shaker's preload `preload_n`.
pub(crate) fn solve<S: Stepper>(rig: &SimRig<S>, preload_n: f64) -> Result<Statics, SimError> {
    let model = rig.model();
    let cfg = &model.rig;
    let f_const = model.mech.input_dirs.column(Input::Gravity as usize)
        + model.mech.input_dirs.column(Input::Preload as usize) * preload_n;
    let k = &model.mech.stiffness;
    if !rig.levitating() {
        // Linear: supports, bearing and (if touchdown is on and there are magnets) the bars as
        // springs at the nominal corners. A bar pushes up by k (clearance − g0 − z): a spring
        // about z = clearance − g0.
        let mut kk = k.clone();
        let mut f = f_const.clone_owned();
        let t = &cfg.touchdown;
        if t.enabled && cfg.magnets.enabled {
            let z0 = t.clearance_m - cfg.magnets.nominal_gap_m;
            for p in &cfg.actuators_m {
                let row = crate::model::z_row(*p);
                for i in 0..6 {
                    for j in 0..6 {
                        kk[(6 + i, 6 + j)] += t.stiffness_n_m * row[i] * row[j];
                    }
                    // Spring force k (z0 − z) up: constant part k z0 along the row.
                    f[6 + i] += t.stiffness_n_m * z0 * row[i];
                }
            }
        }
        let q = kk.lu().solve(&f).ok_or_else(|| {
            SimError::NoEquilibrium(
                "the supports leave a degree of freedom free; without levitation the rig needs \
                 touchdown bars or springs in z, alpha and beta"
                    .into(),
            )
        })?;
        let mut x = [0.0; STATES];
        for i in 0..DOF {
            x[i] = q[i];
        }
        return Ok((x, [0.0; 4], [0.0; 4]));
    }
    let basis = crate::control::rigid_basis(model.twist);
    let kp = cfg.control.kp_a_m;
    let g0 = cfg.magnets.nominal_gap_m;
    let n = DOF + 3;
    let residual = |y: &DVector<f64>| -> DVector<f64> {
        let q = y.rows(0, DOF);
        let integ = &basis * y.rows(DOF, 3);
        let hq: [f64; 6] = std::array::from_fn(|i| q[6 + i]);
        let gaps = rig.gap_readings(&hq);
        let e: [f64; 4] = std::array::from_fn(|i| g0 - gaps[i]);
        let ep = crate::control::remove_component(e, model.twist);
        let ic: [f64; 4] = std::array::from_fn(|i| kp * ep[i] + integ[i]);
        let (fm, _, _, _) = rig.magnet_forces(&hq, &ic, true);
        let g = rig.generalized(&fm, &[0.0; 4]);
        let mut r = DVector::zeros(n);
        let mut force = k * q - &f_const;
        force[8] -= g[0];
        force[9] -= g[1];
        force[10] -= g[2];
        r.rows_mut(0, DOF).copy_from(&force);
        let ev = DVector::from_row_slice(&e);
        let er = basis.transpose() * ev;
        // Scale the gap condition to forces so the Jacobian is balanced.
        r.rows_mut(DOF, 3).copy_from(&(er * 1e6));
        r
    };
    // Initial guess: housing at nominal, rotor on the deflected bearing.
    let mut y = DVector::zeros(n);
    let kzz = model.bearing.kzz_n_m();
    y[2] = -(cfg.rotor.mass_kg * cfg.gravity_m_s2 + preload_n) / kzz;
    let mut r = residual(&y);
    let not_converged = |iterations: usize, residual: f64| SimError::EquilibriumNotConverged {
        path: cfg.source.clone(),
        iterations,
        residual,
    };
    for iteration in 0..NEWTON_MAX_ITERATIONS {
        if r.norm() < 1e-9 {
            break;
        }
        if !r.norm().is_finite() {
            return Err(not_converged(iteration, r.norm()));
        }
        let mut jac = DMatrix::zeros(n, n);
        for j in 0..n {
            let h = if j < DOF { 1e-9 } else { 1e-6 };
            let mut yp = y.clone();
            yp[j] += h;
            let mut ym = y.clone();
            ym[j] -= h;
            let col = (residual(&yp) - residual(&ym)) / (2.0 * h);
            jac.set_column(j, &col);
        }
        let step = jac.lu().solve(&(-&r)).ok_or_else(|| {
            SimError::NoEquilibrium(
                "the statics are singular (is a degree of freedom unsupported?)".into(),
            )
        })?;
        // Damped: halve the step until the residual falls. Near a solution the full step does,
        // so a rig that converged before takes the same iterates; far from one (a realization
        // whose sensor and actuator offsets hold the housing where a pair's table saturates) a
        // full step can overshoot into the table's clamped corner, where Newton diverges
        // (residual 983 N after 30 iterations, soft 350 N 205 rad/s, budget `real-rig` row `all`
        // seed index 4, before this).
        let mut scale = 1.0;
        loop {
            let tried = &y + &step * scale;
            let r_tried = residual(&tried);
            if r_tried.norm() < r.norm() || scale < LINE_SEARCH_MIN_SCALE {
                y = tried;
                r = r_tried;
                break;
            }
            scale *= 0.5;
        }
    }
    if r.norm().is_nan() || r.norm() >= 1e-6 {
        return Err(not_converged(NEWTON_MAX_ITERATIONS, r.norm()));
    }
    let mut x = [0.0; STATES];
    for i in 0..DOF {
        x[i] = y[i];
    }
    let integ = &basis * y.rows(DOF, 3);
    let hq: [f64; 6] = std::array::from_fn(|i| y[6 + i]);
    let gaps = rig.gap_readings(&hq);
    let e: [f64; 4] = std::array::from_fn(|i| g0 - gaps[i]);
    Ok((x, std::array::from_fn(|i| integ[i]), e))
}
