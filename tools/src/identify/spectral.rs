//! Non-parametric frequency-response estimation (Welch averaging, H1 estimator).
//!
//! [`welch`] takes sampled input and output records (samples are rows), cuts
//! them into Hann-windowed segments with 50 % overlap, removes each segment's
//! mean, and evaluates the discrete-time Fourier transform of every segment
//! *only at the requested frequencies* (direct O(N x F) sums, no FFT).
//! Averaged cross-spectra give the multi-input H1 estimate
//! `H = S_yu S_uu^-1` and the multiple coherence of each output.
//!
//! The estimate is the frequency response of the *sampled* system, i.e. the
//! discrete transfer function evaluated at `z = exp(j 2 pi f / fs)`.

use nalgebra::{Complex, DMatrix};
use std::fmt;

/// Result of [`welch`]: frequency response and coherence at each requested frequency.
#[derive(Debug, Clone)]
pub struct Spectral {
    /// Frequencies in Hz at which the estimate was evaluated (as requested).
    pub freqs: Vec<f64>,
    /// H1 frequency-response estimate per frequency, `p x m` (outputs x inputs).
    pub h: Vec<DMatrix<Complex<f64>>>,
    /// Multiple coherence per frequency and output, `coherence[f][output]`, in `[0, 1]`.
    pub coherence: Vec<Vec<f64>>,
}

/// Errors of [`welch`] and [`log_freqs`] style parameter checks.
#[derive(Debug, Clone, PartialEq)]
pub enum SpectralError {
    /// The record is too short for two 50 %-overlapped segments.
    TooShort {
        /// Number of samples (rows) supplied.
        samples: usize,
        /// Segment length requested.
        segment: usize,
        /// Minimum number of samples required.
        required: usize,
    },
    /// `u` and `y` disagree in the number of samples, or a matrix has no columns.
    Shape(String),
    /// A sample is NaN or infinite.
    NonFinite {
        /// `"u"` or `"y"`.
        signal: &'static str,
        /// Sample index (row).
        row: usize,
        /// Channel index (column).
        col: usize,
    },
    /// A scalar parameter (sampling rate, segment length, frequency) is invalid.
    BadParameter(String),
    /// The input cross-spectral matrix is singular at this frequency.
    SingularInput {
        /// Frequency in Hz.
        freq_hz: f64,
        /// Ratio of smallest to largest eigenvalue of `S_uu` at that frequency.
        rcond: f64,
    },
}

impl fmt::Display for SpectralError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SpectralError::TooShort {
                samples,
                segment,
                required,
            } => write!(
                f,
                "record too short: {samples} samples, but segment length {segment} with 50 % overlap \
                 needs at least {required} samples (2 segments); use a shorter segment or a longer record"
            ),
            SpectralError::Shape(s) => write!(f, "shape error: {s}"),
            SpectralError::NonFinite { signal, row, col } => write!(
                f,
                "non-finite sample in {signal} at row {row}, column {col}; all samples must be finite"
            ),
            SpectralError::BadParameter(s) => write!(f, "invalid parameter: {s}"),
            SpectralError::SingularInput { freq_hz, rcond } => write!(
                f,
                "input cross-spectrum S_uu is singular at {freq_hz} Hz (eigenvalue ratio {rcond:.3e}): \
                 the inputs do not excite this frequency independently; use inputs with a broader band \
                 (independent, e.g. random binary) or drop this frequency"
            ),
        }
    }
}

impl std::error::Error for SpectralError {}

/// `n` logarithmically spaced frequencies from `lo` to `hi` inclusive.
///
/// Returns an empty vector for `n == 0`, `[lo]` for `n == 1`. Non-positive or
/// non-finite bounds give an empty vector (no panic).
pub fn log_freqs(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if n == 0 || !(lo > 0.0 && hi > 0.0 && lo.is_finite() && hi.is_finite()) {
        return Vec::new();
    }
    if n == 1 {
        return vec![lo];
    }
    let (l0, l1) = (lo.ln(), hi.ln());
    (0..n)
        .map(|i| (l0 + (l1 - l0) * i as f64 / (n - 1) as f64).exp())
        .collect()
}

/// Relative eigenvalue ratio below which `S_uu` counts as singular.
const RCOND_MIN: f64 = 1e-9;
/// `S_uu` largest eigenvalue below this fraction of the largest over all frequencies counts as "no excitation".
const POWER_MIN: f64 = 1e-14;

/// Welch-averaged H1 frequency-response and multiple-coherence estimate.
///
/// * `u`: `N x m` input samples (rows are samples), `y`: `N x p` outputs.
/// * `fs`: sampling rate in Hz; `segment`: segment length in samples (Hann
///   window, 50 % overlap, mean removed per segment).
/// * `freqs`: frequencies in Hz, each in `(0, fs/2]`.
///
/// Per frequency, `H = S_yu S_uu^-1` (`p x m`) and the multiple coherence of
/// output `i` is `(S_yu S_uu^-1 S_uy)_ii / S_yy_ii` (ordinary coherence when
/// `m = 1`); an output with zero power gets coherence 0.
///
/// Errors: fewer than two segments fit (`N < segment + segment/2`), shape
/// mismatch, non-finite data, invalid `fs`/`segment`/`freqs`, or `S_uu`
/// singular at some frequency (eigenvalue ratio below 1e-9, or no input
/// power there).
pub fn welch(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    fs: f64,
    segment: usize,
    freqs: &[f64],
) -> Result<Spectral, SpectralError> {
    let n = u.nrows();
    let (m, p) = (u.ncols(), y.ncols());
    if y.nrows() != n {
        return Err(SpectralError::Shape(format!(
            "u has {n} samples (rows) but y has {}; both must have the same number of rows",
            y.nrows()
        )));
    }
    if m == 0 || p == 0 {
        return Err(SpectralError::Shape(format!(
            "u has {m} and y has {p} columns; at least one input and one output are required"
        )));
    }
    if !(fs.is_finite() && fs > 0.0) {
        return Err(SpectralError::BadParameter(format!(
            "sampling rate fs = {fs}; must be finite and > 0"
        )));
    }
    if segment < 4 {
        return Err(SpectralError::BadParameter(format!(
            "segment length {segment}; must be at least 4 samples"
        )));
    }
    let hop = segment / 2;
    let required = segment + hop;
    if n < required {
        return Err(SpectralError::TooShort {
            samples: n,
            segment,
            required,
        });
    }
    for (sig, mat) in [("u", u), ("y", y)] {
        for c in 0..mat.ncols() {
            for r in 0..n {
                if !mat[(r, c)].is_finite() {
                    return Err(SpectralError::NonFinite {
                        signal: sig,
                        row: r,
                        col: c,
                    });
                }
            }
        }
    }
    for &f in freqs {
        if !(f.is_finite() && f > 0.0 && f <= fs / 2.0) {
            return Err(SpectralError::BadParameter(format!(
                "frequency {f} Hz; each frequency must be in (0, fs/2] = (0, {}]",
                fs / 2.0
            )));
        }
    }

    let nf = freqs.len();
    let nseg = (n - segment) / hop + 1;
    // Hann window (periodic form) times the complex exponential, per frequency.
    let window: Vec<f64> = (0..segment)
        .map(|k| {
            let s = (std::f64::consts::PI * k as f64 / segment as f64).sin();
            s * s
        })
        .collect();
    let wsum: f64 = window.iter().sum();
    // kernel[fi * segment + k] = w_k exp(-j 2 pi f k / fs); split in re/im for speed.
    let mut kre = vec![0.0; nf * segment];
    let mut kim = vec![0.0; nf * segment];
    for (fi, &f) in freqs.iter().enumerate() {
        let w = 2.0 * std::f64::consts::PI * f / fs;
        for k in 0..segment {
            let (s, c) = (w * k as f64).sin_cos();
            kre[fi * segment + k] = window[k] * c;
            kim[fi * segment + k] = -window[k] * s;
        }
    }
    // Windowed-DFT of the mean-removed segment, both signals, all frequencies.
    let nch = m + p;
    let mut suu = vec![DMatrix::<Complex<f64>>::zeros(m, m); nf];
    let mut syu = vec![DMatrix::<Complex<f64>>::zeros(p, m); nf];
    let mut syy = vec![vec![0.0_f64; p]; nf];
    let mut buf = vec![0.0; segment];
    let mut x = vec![Complex::new(0.0, 0.0); nf * nch];
    for s in 0..nseg {
        let start = s * hop;
        for ch in 0..nch {
            let (mat, col) = if ch < m { (u, ch) } else { (y, ch - m) };
            let mut mean = 0.0;
            for k in 0..segment {
                buf[k] = mat[(start + k, col)];
                mean += buf[k];
            }
            mean /= segment as f64;
            for v in buf.iter_mut() {
                *v -= mean;
            }
            for fi in 0..nf {
                let kr = &kre[fi * segment..(fi + 1) * segment];
                let ki = &kim[fi * segment..(fi + 1) * segment];
                let (mut re, mut im) = (0.0, 0.0);
                for k in 0..segment {
                    re += kr[k] * buf[k];
                    im += ki[k] * buf[k];
                }
                x[fi * nch + ch] = Complex::new(re / wsum, im / wsum);
            }
        }
        for fi in 0..nf {
            let xf = &x[fi * nch..(fi + 1) * nch];
            for i in 0..m {
                for j in 0..m {
                    suu[fi][(i, j)] += xf[i] * xf[j].conj();
                }
            }
            for i in 0..p {
                for j in 0..m {
                    syu[fi][(i, j)] += xf[m + i] * xf[j].conj();
                }
                syy[fi][i] += xf[m + i].norm_sqr();
            }
        }
    }

    // Largest input power over all frequencies, for the "no excitation" test.
    let mut lam_max_all = Vec::with_capacity(nf);
    let mut lam_min_all = Vec::with_capacity(nf);
    for s in &suu {
        let eig = s.clone().symmetric_eigen().eigenvalues;
        let lmax = eig.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lmin = eig.iter().cloned().fold(f64::INFINITY, f64::min);
        lam_max_all.push(lmax);
        lam_min_all.push(lmin);
    }
    let global_max = lam_max_all.iter().cloned().fold(0.0, f64::max);

    let mut h = Vec::with_capacity(nf);
    let mut coherence = Vec::with_capacity(nf);
    for fi in 0..nf {
        let (lmin, lmax) = (lam_min_all[fi], lam_max_all[fi]);
        let rcond = if lmax > 0.0 { lmin / lmax } else { 0.0 };
        let excited = rcond > RCOND_MIN && lmax > POWER_MIN * global_max && global_max > 0.0;
        if !excited {
            return Err(SpectralError::SingularInput {
                freq_hz: freqs[fi],
                rcond,
            });
        }
        let chol = suu[fi]
            .clone()
            .cholesky()
            .ok_or(SpectralError::SingularInput {
                freq_hz: freqs[fi],
                rcond,
            })?;
        // S_uu X = S_uy  =>  H = X^H  (S_uu Hermitian).
        let suy = syu[fi].adjoint();
        let xsol = chol.solve(&suy);
        let hf = xsol.adjoint();
        let hsuy = &hf * &suy; // p x p, diagonal = explained output power
        let coh: Vec<f64> = (0..p)
            .map(|i| {
                let pyy = syy[fi][i];
                if pyy > 0.0 {
                    (hsuy[(i, i)].re / pyy).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect();
        h.push(hf);
        coherence.push(coh);
    }
    Ok(Spectral {
        freqs: freqs.to_vec(),
        h,
        coherence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Small deterministic generator (xorshift64*).
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        fn uniform(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn binary(&mut self) -> f64 {
            if self.next_u64() >> 63 == 1 {
                1.0
            } else {
                -1.0
            }
        }
        /// Approximately standard normal (sum of 12 uniforms).
        fn gauss(&mut self) -> f64 {
            (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
        }
    }

    const DT: f64 = 1e-3;

    /// Two coupled second-order sections (15 Hz, zeta 0.15; 45 Hz, zeta 0.1),
    /// mixed through B and C and a weak state coupling: x+ = A x + B u, y = C x.
    fn system() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let sec = |f: f64, zeta: f64| {
            let w = 2.0 * std::f64::consts::PI * f;
            let re = (-zeta * w * DT).exp();
            let th = w * (1.0 - zeta * zeta).sqrt() * DT;
            let (a1, a2) = (2.0 * re * th.cos(), -re * re);
            let g = (1.0 - a1 - a2) / 2.0; // unit DC gain for numerator g (z^-1 + z^-2)
            (a1, a2, g)
        };
        let (a1, a2, g1) = sec(15.0, 0.15);
        let (b1, b2, g2) = sec(45.0, 0.1);
        let a = DMatrix::from_row_slice(
            4,
            4,
            &[
                a1, a2, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, b1, b2, 0.0, 0.0, 1.0, 0.0,
            ],
        );
        let b = DMatrix::from_row_slice(4, 2, &[1.0, 0.5, 0.0, 0.0, -2.0, -1.5, 0.0, 0.0]);
        let c = DMatrix::from_row_slice(
            2,
            4,
            &[g1, g1, g2, g2, 0.6 * g1, 0.6 * g1, 0.8 * g2, 0.8 * g2],
        );
        (a, b, c)
    }

    fn truth(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        f: f64,
    ) -> DMatrix<Complex<f64>> {
        let w = 2.0 * std::f64::consts::PI * f * DT;
        let z = Complex::new(w.cos(), w.sin());
        let n = a.nrows();
        let ac = a.map(|v| Complex::new(v, 0.0));
        let zi = DMatrix::<Complex<f64>>::identity(n, n) * z - ac;
        let bc = b.map(|v| Complex::new(v, 0.0));
        let cc = c.map(|v| Complex::new(v, 0.0));
        let x = zi.lu().solve(&bc).expect("z not an eigenvalue");
        cc * x
    }

    fn simulate(n: usize, noise: f64, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
        let (a, b, c) = system();
        let mut rng = Rng(seed);
        let mut u = DMatrix::zeros(n, 2);
        let mut y = DMatrix::zeros(n, 2);
        let mut x = nalgebra::DVector::<f64>::zeros(4);
        for k in 0..n {
            u[(k, 0)] = rng.binary();
            u[(k, 1)] = rng.binary();
            let yk = &c * &x;
            y[(k, 0)] = yk[0] + noise * rng.gauss();
            y[(k, 1)] = yk[1] + noise * rng.gauss();
            x = &a * &x + &b * u.row(k).transpose();
        }
        (u, y)
    }

    #[test]
    fn mimo_h1_matches_truth() {
        let (a, b, c) = system();
        let (u, y) = simulate(240_000, 0.02, 7);
        let f = log_freqs(1.0, 100.0, 60);
        let s = welch(&u, &y, 1.0 / DT, 4000, &f).expect("welch");
        let (mut worst_mag, mut worst_ph, mut used) = (0.0_f64, 0.0_f64, 0);
        let mut min_coh = 1.0_f64;
        for (fi, &fr) in s.freqs.iter().enumerate() {
            let ht = truth(&a, &b, &c, fr);
            for i in 0..2 {
                let coh = s.coherence[fi][i];
                min_coh = min_coh.min(coh);
                if coh <= 0.9 {
                    continue;
                }
                for j in 0..2 {
                    let (e, t) = (s.h[fi][(i, j)], ht[(i, j)]);
                    worst_mag = worst_mag.max((e.norm() / t.norm() - 1.0).abs());
                    worst_ph = worst_ph.max((e / t).arg().abs().to_degrees());
                    used += 1;
                }
            }
        }
        eprintln!(
            "H1 2x2: {used} entries, worst |H| err {:.4}, worst phase err {:.3} deg, min coh {min_coh:.4}",
            worst_mag, worst_ph
        );
        assert!(used > 200);
        assert!(worst_mag < 0.03, "magnitude error {worst_mag}");
        assert!(worst_ph < 3.0, "phase error {worst_ph}");
    }

    #[test]
    fn coherence_tracks_noise() {
        let f = log_freqs(1.0, 100.0, 30);
        let (u, y) = simulate(80_000, 0.0, 3);
        let clean = welch(&u, &y, 1.0 / DT, 4000, &f).expect("clean");
        let min_clean = clean
            .coherence
            .iter()
            .flatten()
            .cloned()
            .fold(1.0, f64::min);
        let (u, y) = simulate(80_000, 2.0, 3);
        let noisy = welch(&u, &y, 1.0 / DT, 4000, &f).expect("noisy");
        let v: Vec<f64> = noisy.coherence.iter().flatten().cloned().collect();
        let mean_noisy = v.iter().sum::<f64>() / v.len() as f64;
        eprintln!("coherence: clean min {min_clean:.5}, heavy-noise mean {mean_noisy:.3}");
        assert!(min_clean > 0.99, "clean coherence {min_clean}");
        assert!(mean_noisy < 0.6, "noisy coherence {mean_noisy}");
        assert!(v.iter().all(|c| (0.0..=1.0).contains(c)));
    }

    #[test]
    fn siso_ordinary_coherence() {
        // y = 0.5 u[k-1]: H = 0.5 z^-1 exactly, coherence 1.
        let mut rng = Rng(11);
        let n = 8000;
        let u = DMatrix::from_fn(n, 1, |_, _| rng.binary());
        let y = DMatrix::from_fn(n, 1, |r, _| if r > 0 { 0.5 * u[(r - 1, 0)] } else { 0.0 });
        let s = welch(&u, &y, 1000.0, 500, &[10.0, 123.4]).expect("welch");
        for (fi, &f) in s.freqs.iter().enumerate() {
            let w = 2.0 * std::f64::consts::PI * f / 1000.0;
            let t = Complex::new(w.cos(), -w.sin()) * 0.5;
            assert!((s.h[fi][(0, 0)] - t).norm() < 1e-3, "{}", s.h[fi][(0, 0)]);
            assert!(s.coherence[fi][0] > 0.999);
        }
    }

    #[test]
    fn errors_are_named() {
        let u = DMatrix::from_fn(100, 2, |r, c| ((r * 7 + c * 3) % 5) as f64);
        let y = DMatrix::from_fn(100, 1, |r, _| r as f64);
        let e = welch(&u, &y, 1000.0, 80, &[10.0]).unwrap_err();
        assert!(
            matches!(e, SpectralError::TooShort { required: 120, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("too short"));

        let mut rng = Rng(5);
        let mut u = DMatrix::from_fn(4000, 2, |_, _| rng.binary());
        for r in 0..4000 {
            u[(r, 1)] = 2.0 * u[(r, 0)]; // second input not independent
        }
        let y = DMatrix::from_fn(4000, 1, |r, _| u[(r, 0)]);
        let e = welch(&u, &y, 1000.0, 400, &[10.0, 20.0]).unwrap_err();
        assert!(
            matches!(e, SpectralError::SingularInput { freq_hz, .. } if freq_hz == 10.0),
            "{e}"
        );
        assert!(e.to_string().contains("broader band"));

        let mut u1 = DMatrix::from_fn(4000, 1, |_, _| rng.binary());
        let y1 = u1.clone();
        let e = welch(&u1, &y1, 1000.0, 400, &[600.0]).unwrap_err();
        assert!(matches!(e, SpectralError::BadParameter(_)), "{e}");
        let e = welch(&u1, &DMatrix::zeros(3999, 1), 1000.0, 400, &[6.0]).unwrap_err();
        assert!(matches!(e, SpectralError::Shape(_)), "{e}");
        u1[(17, 0)] = f64::NAN;
        let e = welch(&u1, &y1, 1000.0, 400, &[6.0]).unwrap_err();
        assert_eq!(
            e,
            SpectralError::NonFinite {
                signal: "u",
                row: 17,
                col: 0
            }
        );
        let e = welch(&DMatrix::zeros(4000, 1), &y1, 1000.0, 400, &[6.0]).unwrap_err();
        assert!(matches!(e, SpectralError::SingularInput { .. }), "{e}");
    }

    #[test]
    fn log_freqs_spacing() {
        let f = log_freqs(1.0, 100.0, 3);
        assert!(
            (f[0] - 1.0).abs() < 1e-12 && (f[1] - 10.0).abs() < 1e-9 && (f[2] - 100.0).abs() < 1e-9
        );
        assert!(log_freqs(0.0, 1.0, 5).is_empty());
        assert_eq!(log_freqs(2.0, 3.0, 1), vec![2.0]);
    }
}
