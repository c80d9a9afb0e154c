//! Lifted (condensed) prediction over a horizon, eqs. 3.1 and 4.4, and the
//! closed-loop prediction of section 4.4 (`H1`, `X1`, `C1`, `X2`, `H2`, `R2`,
//! `R3`) for the contour MPC.
//!
//! For `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)` and stacked,
//! time-major vectors `y = [y(0); ...; y(n-1)]`, `u = [u(0); ...; u(n-1)]`:
//!
//! ```text
//! y = H u + X x0,   H = [ D          0   ...  0 ]     X = [ C        ]
//!                       [ CB         D   ...  0 ]         [ CA       ]
//!                       [ ...                   ]         [ ...      ]
//!                       [ CA^(n-2)B  ...  CB  D ]         [ CA^(n-1) ]
//! ```
//!
//! Built once at start-up on the heap; the loop copies them into fixed-size
//! matrices.

use nalgebra::{DMatrix, DVector};

/// `H` and `X` of eq. 3.1 / 4.4 (`H1`, `X1` in chapter 4's names).
#[derive(Clone, Debug, PartialEq)]
pub struct Lifted {
    /// `(n p) x (n m)`: input sequence to output sequence.
    pub h: DMatrix<f64>,
    /// `(n p) x nx`: initial state to output sequence.
    pub x: DMatrix<f64>,
}

/// Lift the discrete system `(a, b, c, d)` over `horizon` steps.
///
/// # Panics
/// If the matrix dimensions do not agree or `horizon` is zero.
pub fn lift(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    horizon: usize,
) -> Lifted {
    let (nx, m, p) = (a.nrows(), b.ncols(), c.nrows());
    assert!(horizon > 0, "horizon must be at least one step");
    assert!(
        a.is_square() && b.nrows() == nx && c.ncols() == nx,
        "inconsistent model dimensions"
    );
    assert!(
        d.nrows() == p && d.ncols() == m,
        "D must be outputs x inputs"
    );
    // Markov parameters: M0 = D, Mk = C A^(k-1) B; and C A^k for X.
    let mut h = DMatrix::zeros(horizon * p, horizon * m);
    let mut x = DMatrix::zeros(horizon * p, nx);
    let mut ca = c.clone(); // C A^k
    let mut markov = Vec::with_capacity(horizon);
    markov.push(d.clone());
    for k in 0..horizon {
        x.view_mut((k * p, 0), (p, nx)).copy_from(&ca);
        if k + 1 < horizon {
            markov.push(&ca * b);
        }
        ca = &ca * a;
    }
    for row in 0..horizon {
        for col in 0..=row {
            h.view_mut((row * p, col * m), (p, m))
                .copy_from(&markov[row - col]);
        }
    }
    Lifted { h, x }
}

/// The loop of section 4.4: plant `P` with feedback `C` acting on the
/// tracking error `e = r - y`, as one discrete system from the reference
/// `r` to the position `y` and to the drive `u`.
///
/// ```text
/// plant:     xp+ = Ap xp + Bp u,      y = Cp xp            (strictly proper)
/// feedback:  xc+ = Ac xc + Bc e,      u = Cc xc + Dc e,    e = r - y
/// loop:      x = [xp; xc],  x+ = A x + B r,  y = C x,  u = Cu x + Du r
///            A = [Ap - Bp Dc Cp, Bp Cc; -Bc Cp, Ac],  B = [Bp Dc; Bc],
///            C = [Cp, 0],  Cu = [-Dc Cp, Cc],  Du = Dc
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedLoop {
    /// Loop state matrix.
    pub a: DMatrix<f64>,
    /// Reference to state.
    pub b: DMatrix<f64>,
    /// State to position (`D = 0`: the position does not see this tick's
    /// reference).
    pub c: DMatrix<f64>,
    /// State to drive.
    pub cu: DMatrix<f64>,
    /// Reference to drive.
    pub du: DMatrix<f64>,
    /// Plant states (the first `np` loop states).
    pub np: usize,
    /// Feedback states (the last `nc` loop states).
    pub nc: usize,
}

impl ClosedLoop {
    /// Close the loop of discrete plant `(ap, bp, cp)` and feedback
    /// `(ac, bc, cc, dc)` (same period).
    ///
    /// # Panics
    /// If the dimensions do not chain (the feedback must take one error per
    /// plant output and give one command per plant input).
    pub fn new(
        (ap, bp, cp): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        (ac, bc, cc, dc): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
    ) -> Self {
        let (np, m, p) = (ap.nrows(), bp.ncols(), cp.nrows());
        let nc = ac.nrows();
        assert!(bp.nrows() == np && cp.ncols() == np, "inconsistent plant");
        assert!(
            bc.nrows() == nc && bc.ncols() == p && cc.nrows() == m && cc.ncols() == nc,
            "feedback must map {p} errors to {m} commands"
        );
        assert!(dc.nrows() == m && dc.ncols() == p, "Dc must be {m} x {p}");
        let n = np + nc;
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((0, 0), (np, np)).copy_from(&(ap - bp * dc * cp));
        a.view_mut((0, np), (np, nc)).copy_from(&(bp * cc));
        a.view_mut((np, 0), (nc, np)).copy_from(&(-(bc * cp)));
        a.view_mut((np, np), (nc, nc)).copy_from(ac);
        let mut b = DMatrix::zeros(n, p);
        b.view_mut((0, 0), (np, p)).copy_from(&(bp * dc));
        b.view_mut((np, 0), (nc, p)).copy_from(bc);
        let mut c = DMatrix::zeros(p, n);
        c.view_mut((0, 0), (p, np)).copy_from(cp);
        let mut cu = DMatrix::zeros(m, n);
        cu.view_mut((0, 0), (m, np)).copy_from(&(-(dc * cp)));
        cu.view_mut((0, np), (m, nc)).copy_from(cc);
        Self {
            a,
            b,
            c,
            cu,
            du: dc.clone(),
            np,
            nc,
        }
    }

    /// Loop states.
    pub fn n(&self) -> usize {
        self.np + self.nc
    }
}

/// Condensed closed-loop prediction of section 4.4 over `n` steps:
///
/// ```text
/// y = H1 r + X1 x0                          (R3 = X1 x0)
/// u = C1 (r - y) + X2 c0 = H2 r - R2,       H2 = C1 (I - H1),  R2 = C1 X1 x0 - X2 c0
/// ```
///
/// with `H1, X1` the lift of the loop `(A, B, C, 0)`, `C1, X2` the lift of
/// the feedback `(Ac, Bc, Cc, Dc)`, `x0` the loop state and `c0` its feedback
/// part.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedLoopLifted {
    /// `(n p) x (n p)`: reference to position.
    pub h1: DMatrix<f64>,
    /// `(n p) x (np + nc)`: loop state to position.
    pub x1: DMatrix<f64>,
    /// `(n m) x (n p)`: tracking error to drive (the lifted feedback).
    pub c1: DMatrix<f64>,
    /// `(n m) x nc`: feedback state to drive.
    pub x2: DMatrix<f64>,
    /// `(n m) x (n p)`: reference to drive, `C1 (I - H1)`.
    pub h2: DMatrix<f64>,
    /// Plant states in `x0`.
    pub np: usize,
}

impl ClosedLoopLifted {
    /// Lift `lp` with its feedback `(ac, bc, cc, dc)` over `horizon` steps.
    pub fn new(
        lp: &ClosedLoop,
        (ac, bc, cc, dc): (&DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>, &DMatrix<f64>),
        horizon: usize,
    ) -> Self {
        let p = lp.c.nrows();
        let y = lift(&lp.a, &lp.b, &lp.c, &DMatrix::zeros(p, p), horizon);
        let fb = lift(ac, bc, cc, dc, horizon);
        let h2 = &fb.h * (DMatrix::identity(horizon * p, horizon * p) - &y.h);
        Self {
            h1: y.h,
            x1: y.x,
            c1: fb.h,
            x2: fb.x,
            h2,
            np: lp.np,
        }
    }

    /// `R3 = X1 x0`: the free response of the position.
    pub fn r3(&self, x0: &DVector<f64>) -> DVector<f64> {
        &self.x1 * x0
    }

    /// `R2 = C1 X1 x0 - X2 c0`: minus the free response of the drive, with
    /// `c0` the feedback part of `x0`.
    pub fn r2(&self, x0: &DVector<f64>) -> DVector<f64> {
        let c0 = x0.rows(self.np, x0.len() - self.np);
        &self.c1 * (&self.x1 * x0) - &self.x2 * c0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lifted_prediction_matches_direct_simulation() {
        // A lightly damped two-mass system, two inputs, two outputs, D != 0.
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.9, 0.1, 0.0, 0.0, //
                -0.2, 0.85, 0.05, 0.0, //
                0.0, 0.0, 0.95, 0.08, //
                0.03, 0.0, -0.1, 0.9,
            ],
        );
        let b = DMatrix::from_row_slice(4, 2, &[0.0, 0.1, 0.2, 0.0, 0.0, 0.3, 0.1, 0.05]);
        let c = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.5, 0.0, 0.0, 0.2, 1.0, 0.0]);
        let d = DMatrix::from_row_slice(2, 2, &[0.01, 0.0, 0.0, 0.02]);
        let n = 7;
        let lifted = lift(&a, &b, &c, &d, n);
        let x0 = nalgebra::DVector::from_column_slice(&[0.3, -0.1, 0.7, 0.2]);
        let u = nalgebra::DVector::from_fn(n * 2, |i, _| ((i as f64) * 0.7).sin());
        let y = &lifted.h * &u + &lifted.x * &x0;
        let mut xk = x0.clone();
        for k in 0..n {
            let uk = u.rows(k * 2, 2);
            let yk = &c * &xk + &d * uk;
            for i in 0..2 {
                assert!((yk[i] - y[k * 2 + i]).abs() < 1e-12, "step {k} output {i}");
            }
            xk = &a * &xk + &b * uk;
        }
    }
    #[test]
    fn closed_loop_prediction_matches_direct_simulation() {
        // Two lightly damped masses coupled through a third state, two
        // inputs, two outputs; a PI-like feedback per axis with a filtered
        // derivative (two states per axis).
        let dt = 1e-3;
        let ap = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.0, dt, 0.0, 0.0, //
                -0.02, 0.97, 0.0, 0.01, //
                0.0, 0.0, 1.0, dt, //
                0.0, 0.015, -0.03, 0.96,
            ],
        );
        let bp = DMatrix::from_row_slice(4, 2, &[0.0, 0.0, 0.05, 0.01, 0.0, 0.0, 0.0, 0.04]);
        let cp = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        let ac = DMatrix::from_row_slice(
            4,
            4,
            &[
                1.0, 0.0, 0.0, 0.0, //
                0.0, 0.6, 0.0, 0.0, //
                0.0, 0.0, 1.0, 0.0, //
                0.0, 0.0, 0.0, 0.5,
            ],
        );
        let bc = DMatrix::from_row_slice(4, 2, &[dt, 0.0, 1.0, 0.0, 0.0, dt, 0.0, 1.0]);
        let cc = DMatrix::from_row_slice(2, 4, &[3.0, -8.0, 0.0, 0.0, 0.0, 0.0, 2.5, -6.0]);
        let dc = DMatrix::from_row_slice(2, 2, &[12.0, 0.0, 0.0, 10.0]);
        let fb = (&ac, &bc, &cc, &dc);
        let lp = ClosedLoop::new((&ap, &bp, &cp), fb);
        let n = 9;
        let lifted = ClosedLoopLifted::new(&lp, fb, n);
        // Direct simulation of plant and feedback with an arbitrary reference.
        let mut xp = DVector::from_column_slice(&[0.1, -0.2, 0.05, 0.3]);
        let mut xc = DVector::from_column_slice(&[0.02, -0.01, 0.0, 0.04]);
        let mut x0 = DVector::zeros(8);
        x0.rows_mut(0, 4).copy_from(&xp);
        x0.rows_mut(4, 4).copy_from(&xc);
        let r = DVector::from_fn(2 * n, |i, _| (0.37 * i as f64).cos());
        let y_pred = &lifted.h1 * &r + lifted.r3(&x0);
        let u_pred = &lifted.h2 * &r - lifted.r2(&x0);
        // The drive is also the lift of the loop's drive output.
        let via_loop = lift(&lp.a, &lp.b, &lp.cu, &lp.du, n);
        assert!((&via_loop.h - &lifted.h2).abs().max() < 1e-12);
        assert!((&via_loop.x * &x0 + lifted.r2(&x0)).abs().max() < 1e-12);
        for k in 0..n {
            let y = &cp * &xp;
            let e = r.rows(2 * k, 2) - &y;
            let u = &cc * &xc + &dc * &e;
            for i in 0..2 {
                assert!((y[i] - y_pred[2 * k + i]).abs() < 1e-12, "y step {k}");
                assert!((u[i] - u_pred[2 * k + i]).abs() < 1e-12, "u step {k}");
            }
            xc = &ac * &xc + &bc * &e;
            xp = &ap * &xp + &bp * &u;
        }
    }
}
