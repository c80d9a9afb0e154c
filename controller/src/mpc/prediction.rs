//! Lifted (condensed) prediction over a horizon, eqs. 3.1 and 4.4.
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

use nalgebra::DMatrix;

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
}
