//! Luenberger observer of the loop state for the MPC's initial condition
//! (eq. 4.5).
//!
//! ```text
//! x0^+ = A x0 + B r + L (y - C x0)                                   (eq. 4.5)
//! ```
//!
//! The loop state is `x = [xp; xc]`: plant and feedback. The feedback state
//! is not estimated but replayed exactly: the loop's own feedback runs on
//! the measured `y`, so `xc+ = Ac xc + Bc (r - y)` with the same `y`
//! reproduces it. In eq. 4.5's terms that is the gain `L = [Lp - Bp Dc;
//! -Bc]`, which cancels the model's `C x0` in the feedback path. Only the
//! plant part is corrected, with the steady-state Kalman gain of `(Ap, Cp)`
//! for white input and measurement noise (the "current estimator" form: the
//! measurement of this tick corrects before the MPC predicts from it).
//!
//! Set-up allocates; [`LoopObserver::correct`] and [`LoopObserver::predict`]
//! do not.

use nalgebra::{DMatrix, DVector};

/// Observer of the loop state of a plant under linear feedback.
#[derive(Clone, Debug)]
pub struct LoopObserver {
    ap: DMatrix<f64>,
    bp: DMatrix<f64>,
    cp: DMatrix<f64>,
    ac: DMatrix<f64>,
    bc: DMatrix<f64>,
    cc: DMatrix<f64>,
    dc: DMatrix<f64>,
    /// Filter gain: `xp += M (y - Cp xp)`.
    gain: DMatrix<f64>,
    xp: DVector<f64>,
    xc: DVector<f64>,
    // Scratch.
    e: DVector<f64>,
    u: DVector<f64>,
    tp: DVector<f64>,
    tc: DVector<f64>,
}

/// Steady-state Kalman filter gain `M = P C' (C P C' + V)^-1` of
/// `x+ = A x + w`, `y = C x + v` with `E ww' = W`, `E vv' = V`, by iterating
/// the Riccati recursion to convergence. `None` if it does not converge.
pub fn kalman_gain(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    w: &DMatrix<f64>,
    v: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut p = w.clone() + DMatrix::identity(n, n) * w.diagonal().max().max(1e-30);
    for _ in 0..100_000 {
        let s = c * &p * c.transpose() + v;
        let s_inv = s.try_inverse()?;
        let m = &p * c.transpose() * &s_inv;
        // Posterior, then prior of the next step.
        let post = &p - &m * c * &p;
        let next = a * &post * a.transpose() + w;
        let next = (&next + next.transpose()) * 0.5;
        let change = (&next - &p).abs().max();
        let scale = next.abs().max().max(1e-300);
        p = next;
        if change <= 1e-12 * scale {
            let s = c * &p * c.transpose() + v;
            return Some(&p * c.transpose() * s.try_inverse()?);
        }
    }
    None
}

impl LoopObserver {
    /// Observer for plant `(ap, bp, cp)` under feedback `(ac, bc, cc, dc)`.
    /// `input_noise` (input unit) and `position_noise` (length unit) are the
    /// standard deviations the Kalman gain is designed for: their ratio sets
    /// how fast the observer trusts the measurement.
    ///
    /// # Panics
    /// If the Riccati iteration does not converge (an undetectable plant).
    pub fn new(
        (ap, bp, cp): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        (ac, bc, cc, dc): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        input_noise: f64,
        position_noise: f64,
    ) -> Self {
        let (np, m, p) = (ap.nrows(), bp.ncols(), cp.nrows());
        let nc = ac.nrows();
        let w = bp * bp.transpose() * (input_noise * input_noise)
            + DMatrix::identity(np, np) * (1e-6 * position_noise).powi(2);
        let v = DMatrix::identity(p, p) * (position_noise * position_noise);
        let gain = kalman_gain(ap, cp, &w, &v).expect("plant observer: Riccati iteration diverged");
        Self {
            ap: ap.clone(),
            bp: bp.clone(),
            cp: cp.clone(),
            ac: ac.clone(),
            bc: bc.clone(),
            cc: cc.clone(),
            dc: dc.clone(),
            gain,
            xp: DVector::zeros(np),
            xc: DVector::zeros(nc),
            e: DVector::zeros(p),
            u: DVector::zeros(m),
            tp: DVector::zeros(np),
            tc: DVector::zeros(nc),
        }
    }

    /// The filter gain `M` of the plant part.
    pub fn gain(&self) -> &DMatrix<f64> {
        &self.gain
    }

    /// Start from plant state `xp` and feedback state `xc`.
    pub fn reset(&mut self, xp: &DVector<f64>, xc: &DVector<f64>) {
        self.xp.copy_from(xp);
        self.xc.copy_from(xc);
    }

    /// Correct the plant estimate with this tick's measurement `y`.
    pub fn correct(&mut self, y: &DVector<f64>) {
        // e = y - Cp xp;  xp += M e
        self.e.copy_from(y);
        self.e.gemv(-1.0, &self.cp, &self.xp, 1.0);
        self.xp.gemv(1.0, &self.gain, &self.e, 1.0);
    }

    /// Advance one tick with this tick's reference `r` and measurement `y`
    /// (the loop's feedback acts on `r - y`). Returns nothing; the drive
    /// the model applied is [`LoopObserver::last_drive`].
    pub fn predict(&mut self, r: &DVector<f64>, y: &DVector<f64>) {
        // e = r - y;  u = Cc xc + Dc e
        self.e.copy_from(r);
        self.e -= y;
        self.u.gemv(1.0, &self.cc, &self.xc, 0.0);
        self.u.gemv(1.0, &self.dc, &self.e, 1.0);
        // xc+ = Ac xc + Bc e
        self.tc.gemv(1.0, &self.ac, &self.xc, 0.0);
        self.tc.gemv(1.0, &self.bc, &self.e, 1.0);
        self.xc.copy_from(&self.tc);
        // xp+ = Ap xp + Bp u
        self.tp.gemv(1.0, &self.ap, &self.xp, 0.0);
        self.tp.gemv(1.0, &self.bp, &self.u, 1.0);
        self.xp.copy_from(&self.tp);
    }

    /// The drive of the last [`LoopObserver::predict`].
    pub fn last_drive(&self) -> &DVector<f64> {
        &self.u
    }

    /// Write the loop state `[xp; xc]` into `x`.
    pub fn state(&self, x: &mut DVector<f64>) {
        let np = self.xp.len();
        x.rows_mut(0, np).copy_from(&self.xp);
        x.rows_mut(np, self.xc.len()).copy_from(&self.xc);
    }

    /// Plant part of the estimate.
    pub fn plant_state(&self) -> &DVector<f64> {
        &self.xp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_the_true_state_and_replays_the_feedback_exactly() {
        // Damped mass, position measured; proportional-integral feedback.
        let dt = 1e-3;
        let ap = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 0.98]);
        let bp = DMatrix::from_row_slice(2, 1, &[0.0, 0.02]);
        let cp = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let ac = DMatrix::from_element(1, 1, 1.0);
        let bc = DMatrix::from_element(1, 1, dt);
        let cc = DMatrix::from_element(1, 1, 5.0);
        let dc = DMatrix::from_element(1, 1, 40.0);
        let mut obs = LoopObserver::new((&ap, &bp, &cp), (&ac, &bc, &cc, &dc), 0.1, 1e-3);
        // True loop starts displaced and moving; the observer at rest at 0.
        let mut xp = DVector::from_column_slice(&[0.2, -0.5]);
        let mut xc = DVector::zeros(1);
        obs.reset(&DVector::zeros(2), &DVector::zeros(1));
        for k in 0..400 {
            let y = &cp * &xp;
            obs.correct(&y);
            let r = DVector::from_element(1, (0.01 * k as f64).sin());
            let e = &r - &y;
            let u = &cc * &xc + &dc * &e;
            obs.predict(&r, &y);
            assert!((obs.last_drive()[0] - u[0]).abs() < 1e-12, "drive replay");
            xc = &ac * &xc + &bc * &e;
            xp = &ap * &xp + &bp * &u;
        }
        let y = &cp * &xp;
        obs.correct(&y);
        let mut x = DVector::zeros(3);
        obs.state(&mut x);
        for i in 0..2 {
            // Started 0.2 and 0.5 off: now within 1e-5 relative.
            assert!(
                (x[i] - xp[i]).abs() < 1e-5 * (1.0 + xp[i].abs()),
                "{x} vs {xp}"
            );
        }
        assert!((x[2] - xc[0]).abs() < 1e-12);
    }
}
