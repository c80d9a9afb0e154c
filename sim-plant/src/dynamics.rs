//! Exact zero-order-hold propagation of the continuous LTI model for any
//! step length (dissertation eq. 2.2 with the input held over the step).
//!
//! `Phi(2^k ns) = e^(A 2^k ns)` and `Gamma(2^k ns) = int_0^(2^k ns) e^(A s) ds B`
//! are tabulated once in [`Dynamics::new`] for `k = 0..=K`. A step of `h`
//! integer nanoseconds is cut into chunks of at most `2^K` ns, and the exact
//! end state of a chunk is the product of the pieces of its binary
//! decomposition ([`Dynamics::pieces`]). So irregular real-time frame steps
//! need no matrix exponential at run time and are exact up to rounding, with
//! no special case for a "nominal" step (which a cache of `e^(A h)` would
//! need, and miss on every jittered frame). `2^K` is the largest power of two
//! with `nu 2^K ns <= 1/2`, `nu` the norm of the balanced `A`, so the Taylor
//! series of the output over one chunk ([`output_series`]) converges fast;
//! the encoder root-finds on that series.

use nalgebra::{DMatrix, DVector};
use shared_msgs::plant::StateSpace;

/// Order of the Taylor polynomial of the output over one chunk. With
/// `nu L <= 1/2` the first omitted term is below `0.5^16 / 17! ~ 4e-20`
/// of the chunk's displacement scale, far below any encoder resolution.
pub(crate) const ORDER: usize = 16;

/// Largest piece exponent: `2^30 ns ~ 1.07 s`.
const MAX_LOG2_PIECE: u32 = 30;

/// The continuous model with its tabulated power-of-two ZOH matrices.
#[derive(Clone, Debug)]
pub(crate) struct Dynamics {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    /// `(Phi, Gamma)` for pieces of `2^k` ns, `k = 0..=log2_piece`.
    table: Vec<(DMatrix<f64>, DMatrix<f64>)>,
    /// `K`: the largest piece is `2^K` ns.
    pub log2_piece: u32,
}

/// Why the dynamics cannot be emulated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum DynamicsError {
    /// `nu` above what 1 ns pieces can resolve.
    TooFast(f64),
    /// An exponential came out non-finite, for a piece of this many ns.
    NonFinite(u64),
}

/// Largest `nu` supported: a 1 ns piece must still satisfy `nu L <= 1/2`.
pub(crate) const MAX_NU: f64 = 0.5e9;

impl Dynamics {
    pub fn new(model: &StateSpace) -> Result<Self, DynamicsError> {
        let nu = balanced_norm(&model.a);
        if nu.is_nan() || nu > MAX_NU {
            return Err(DynamicsError::TooFast(nu));
        }
        let mut log2_piece = MAX_LOG2_PIECE;
        while log2_piece > 0 && nu * (1u64 << log2_piece) as f64 * 1e-9 > 0.5 {
            log2_piece -= 1;
        }
        let mut table = Vec::with_capacity(log2_piece as usize + 1);
        for k in 0..=log2_piece {
            let len = 1u64 << k;
            let z = model.zoh(len as f64 * 1e-9);
            if z.ad.iter().chain(z.bd.iter()).any(|v| !v.is_finite()) {
                return Err(DynamicsError::NonFinite(len));
            }
            table.push((z.ad, z.bd));
        }
        Ok(Self {
            a: model.a.clone(),
            b: model.b.clone(),
            c: model.c.clone(),
            d: model.d.clone(),
            table,
            log2_piece,
        })
    }

    /// `(Phi, Gamma)` of a piece of `2^k` ns.
    pub fn piece(&self, k: u32) -> (&DMatrix<f64>, &DMatrix<f64>) {
        let (p, g) = &self.table[k as usize];
        (p, g)
    }

    /// The power-of-two pieces `k` (of `2^k` ns) of a step of `h_ns`, in
    /// time order: whole largest pieces first, then the remainder's set bits
    /// from the highest down.
    pub fn pieces(&self, h_ns: u64) -> impl Iterator<Item = u32> + use<> {
        let k_max = self.log2_piece;
        let rest = h_ns & ((1u64 << k_max) - 1);
        core::iter::repeat_n(k_max, (h_ns >> k_max) as usize)
            .chain((0..k_max).rev().filter(move |k| rest >> k & 1 == 1))
    }
}

/// Frobenius norm of `D^-1 A D`, with the diagonal power-of-two scaling `D`
/// of Parlett and Reinsch (the balancing of LAPACK `gebal`, without
/// permutations). Balancing matters for models in physical units: the
/// companion form `[[0, 1], [-w^2, -2 z w]]` has norm ~ `w^2` but balances to
/// ~ `w`, its real speed. It bounds `||A^k|| <= ||D|| ||D^-1|| nu^k` in any
/// coordinates, which is what the Taylor series of a chunk needs.
pub(crate) fn balanced_norm(a: &DMatrix<f64>) -> f64 {
    let n = a.nrows();
    let mut m = a.clone();
    const RADIX: f64 = 2.0;
    // Numerical Recipes `balanc`: scale row i by 1/f and column i by f until
    // every row and column have comparable off-diagonal sums. Converges in a
    // few sweeps; the cap only guards against pathological input.
    for _sweep in 0..100 {
        let mut done = true;
        for i in 0..n {
            let mut c = 0.0;
            let mut r = 0.0;
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            while c < r / RADIX {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            while c > r * RADIX {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            // c is now c_original f^2: the new sums are c_original f + r / f.
            if (c + r) / f < 0.95 * s {
                done = false;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    m.norm()
}

/// Taylor polynomial of every output over one chunk of `len_s` seconds, in
/// the normalised time `sigma = t / len_s` in `[0, 1]` and in counts:
/// `coef[i][k] = C_i A^(k-1) x'(0) len^k / (k! res_i)` for `k >= 1`, with
/// `x'(0) = A x + B u` (under a held input every derivative of `x` is
/// `A^(k-1) x'`). `coef[i][0]` is left to the caller (the exact output).
pub(crate) fn output_series(
    dyn_: &Dynamics,
    xdot: &DVector<f64>,
    len_s: f64,
    inv_res: &[f64],
    z: &mut DVector<f64>,
    z2: &mut DVector<f64>,
    cz: &mut DVector<f64>,
    coef: &mut [[f64; ORDER + 1]],
) {
    // z_0 = x' L; coef_k = C z_(k-1) / res; z_k = A z_(k-1) L / (k + 1).
    z.copy_from(xdot);
    *z *= len_s;
    for k in 1..=ORDER {
        cz.gemv(1.0, &dyn_.c, z, 0.0);
        for (i, c) in coef.iter_mut().enumerate() {
            c[k] = cz[i] * inv_res[i];
        }
        if k < ORDER {
            z2.gemv(len_s / (k + 1) as f64, &dyn_.a, z, 0.0);
            core::mem::swap(z, z2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balancing_finds_the_real_speed_of_a_companion_form() {
        let w = 2.0 * core::f64::consts::PI * 1.0e4;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, -0.2 * w]);
        let nu = balanced_norm(&a);
        assert!(nu > 0.9 * w && nu < 3.0 * w, "nu = {nu}, w = {w}");
        assert!(a.norm() > 1e3 * nu);
    }

    #[test]
    fn pieces_cover_the_step_in_order() {
        let m = StateSpace {
            a: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0e4, -20.0]),
            b: DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
            c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            d: DMatrix::zeros(1, 1),
        };
        let d = Dynamics::new(&m).unwrap();
        let nu = balanced_norm(&m.a);
        assert!(nu * (1u64 << d.log2_piece) as f64 * 1e-9 <= 0.5);
        assert!(nu * (2u64 << d.log2_piece) as f64 * 1e-9 > 0.5);
        for h in [0u64, 1, 999, 100_000, 1_000_000, 123_456_789, 5_000_000_000] {
            let ks: Vec<u32> = d.pieces(h).collect();
            assert_eq!(ks.iter().map(|&k| 1u64 << k).sum::<u64>(), h);
            let whole = ks.iter().take_while(|&&k| k == d.log2_piece).count();
            assert_eq!(whole as u64, h >> d.log2_piece);
            assert!(ks[whole..].windows(2).all(|w| w[0] > w[1]), "{ks:?}");
        }
    }
}
