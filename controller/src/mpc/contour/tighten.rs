//! Inter-sample constraint tightening (eqs. 4.12-4.14): with constraints
//! checked only at the down-sampled nodes, a node bound of
//! `h / (K_s + beta_dt / beta_DT)`, `K_s = 1 - dt / DT`, keeps the samples
//! between nodes within `h`, with `beta` from the loop's step response of
//! each constrained output.

use nalgebra::DMatrix;

use crate::mpc::prediction::ClosedLoop;

/// Per-family tightening factors `K_s + beta_dt / beta_DT`, between 1
/// and alpha.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tightening {
    /// Contour error (position output).
    pub contour: f64,
    /// Axis velocity.
    pub velocity: f64,
    /// Drive.
    pub drive: f64,
}

impl Tightening {
    /// No tightening (factors 1): the full horizon, or a family that needs
    /// none.
    pub const NONE: Self = Self {
        contour: 1.0,
        velocity: 1.0,
        drive: 1.0,
    };
}

/// Eqs. 4.12-4.14: `K_s + beta_dt / beta_DT` in `[1, alpha]`, `K_s = 1 - dt / DT`,
/// per family from the loop's step responses `beta(t)` (per channel,
/// worst channel of `axes`), for nodes `alpha` periods `dt` apart.
pub(super) fn factors(lp: &ClosedLoop, alpha: usize, axes: &[usize], dt: f64) -> Tightening {
    if alpha <= 1 {
        return Tightening::NONE;
    }
    // Step responses s(k) = D + sum_{i<k} C A^i B for k = 0..=alpha+1.
    let steps = alpha + 2;
    let n = lp.n();
    let mut ai_b = lp.b.clone(); // A^i B
    let mut sum = DMatrix::<f64>::zeros(n, lp.b.ncols()); // sum_{i<k} A^i B
    let mut sy = Vec::with_capacity(steps);
    let mut su = Vec::with_capacity(steps);
    for _ in 0..steps {
        sy.push(&lp.c * &sum);
        su.push(&lp.du + &lp.cu * &sum);
        sum += &ai_b;
        ai_b = &lp.a * &ai_b;
    }
    let ks = 1.0 - 1.0 / alpha as f64;
    // Capped at alpha. Eq. 4.13 trades `dt / DT` for `beta_dt /
    // beta_DT`, which is only informative while `beta_DT` is not small:
    // the velocity step response of a position loop decays once the
    // loop settles, and where it crosses zero (MAPS: alpha = 15, ratio
    // 324) the factor measures the division, not the inter-sample
    // response, and the far nodes' bound would demand a standstill.
    // A cap of alpha lets a node stand for no less than `h / alpha`,
    // the interval's bound spread evenly over its samples; the dense
    // samples keep the exact bound and the plan is re-solved every
    // tick. Uncapped factors of the preset (alpha 13): contour 1.00,
    // velocity 13.9, drive 1.46.
    let cap = alpha as f64;
    let factor = |b_dt: f64, b_big: f64| {
        if b_big.abs() > 0.0 {
            (ks + (b_dt / b_big).abs()).clamp(1.0, cap)
        } else if b_dt == 0.0 {
            1.0
        } else {
            cap
        }
    };
    let mut t = Tightening::NONE;
    for &ax in axes {
        t.contour = t.contour.max(factor(sy[1][(ax, ax)], sy[alpha][(ax, ax)]));
        let v = |k: usize| (sy[k + 1][(ax, ax)] - sy[k][(ax, ax)]) / dt;
        t.velocity = t.velocity.max(factor(v(1), v(alpha)));
    }
    for i in 0..lp.cu.nrows() {
        let row = |k: usize| su[k].row(i).abs().max();
        t.drive = t.drive.max(factor(row(1), row(alpha)));
    }
    t
}
