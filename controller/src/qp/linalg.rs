//! Dense kernels on column-major slices: the algebra the interior-point
//! loop is written on, kept apart from it. Written so LLVM vectorizes them
//! (independent accumulators for reductions, contiguous column access) and
//! so they allocate nothing. A matrix is `(a, lda)`: entry `(i, j)` is
//! `a[i + j * lda]`.

/// `x'y` with eight independent accumulators (vectorizes without
/// reassociating a single sum).
#[inline(always)]
pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut acc = [0.0f64; 8];
    let mut xc = x.chunks_exact(8);
    let mut yc = y.chunks_exact(8);
    for (a, b) in (&mut xc).zip(&mut yc) {
        for k in 0..8 {
            acc[k] += a[k] * b[k];
        }
    }
    let mut tail = 0.0;
    for (a, b) in xc.remainder().iter().zip(yc.remainder()) {
        tail += a * b;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// `y += alpha x`.
#[inline(always)]
pub(crate) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// Largest absolute value (NaN if any entry is NaN; 0 for an empty slice).
#[inline(always)]
pub(crate) fn amax(x: &[f64]) -> f64 {
    // Four lanes and a select (not `f64::max`, whose NaN rule blocks
    // vectorization); NaN is tracked apart.
    let mut m = [0.0f64; 4];
    let mut nan = false;
    let mut c = x.chunks_exact(4);
    for ch in &mut c {
        for k in 0..4 {
            let a = ch[k].abs();
            nan |= a.is_nan();
            m[k] = if a > m[k] { a } else { m[k] };
        }
    }
    for &v in c.remainder() {
        let a = v.abs();
        nan |= a.is_nan();
        m[0] = if a > m[0] { a } else { m[0] };
    }
    let m01 = if m[0] > m[1] { m[0] } else { m[1] };
    let m23 = if m[2] > m[3] { m[2] } else { m[3] };
    if nan {
        f64::NAN
    } else if m01 > m23 {
        m01
    } else {
        m23
    }
}

/// Euclidean norm.
#[inline(always)]
pub(crate) fn nrm2(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// `y += A x` for `A` `rows x cols`.
#[inline(always)]
pub(crate) fn gemv_n(a: &[f64], lda: usize, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
    let y = &mut y[..rows];
    for j in 0..cols {
        let xj = x[j];
        if xj != 0.0 {
            axpy(xj, &a[j * lda..j * lda + rows], y);
        }
    }
}

/// `y += A' x` for `A` `rows x cols` (so `y` has `cols` entries).
#[inline(always)]
pub(crate) fn gemv_t(a: &[f64], lda: usize, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
    let x = &x[..rows];
    for j in 0..cols {
        y[j] += dot(&a[j * lda..j * lda + rows], x);
    }
}

/// Lower triangle of `C += A'A` for `A` `rows x cols` (`C` is `cols x cols`).
#[inline(always)]
pub(crate) fn syrk_lower_t(
    a: &[f64],
    lda: usize,
    rows: usize,
    cols: usize,
    c: &mut [f64],
    ldc: usize,
) {
    if rows == 0 {
        return;
    }
    for j in 0..cols {
        let aj = &a[j * lda..j * lda + rows];
        for i in j..cols {
            c[i + j * ldc] += dot(&a[i * lda..i * lda + rows], aj);
        }
    }
}

/// Outcome of [`cholesky`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum CholError {
    /// A pivot was NaN or infinite.
    NotFinite,
}

/// In-place lower Cholesky `A = L L'` of the `n x n` lower triangle of
/// `a` (the strict upper triangle is not read and not written). Pivots
/// below `floor` (near-singular or indefinite by round-off) are replaced
/// by `floor` — dynamic regularization; returns how many were.
pub(crate) fn cholesky(a: &mut [f64], lda: usize, n: usize, floor: f64) -> Result<u32, CholError> {
    let mut bumped = 0;
    for j in 0..n {
        // Left-looking: column j -= sum_k L[j,k] L[j.., k].
        let (done, rest) = a.split_at_mut(j * lda);
        let col = &mut rest[j..n];
        for k in 0..j {
            let ljk = done[j + k * lda];
            if ljk != 0.0 {
                axpy(-ljk, &done[j + k * lda..n + k * lda], col);
            }
        }
        let mut d = col[0];
        if !d.is_finite() {
            return Err(CholError::NotFinite);
        }
        if d <= floor {
            d = floor;
            bumped += 1;
        }
        let r = d.sqrt();
        col[0] = r;
        let inv = 1.0 / r;
        for v in &mut col[1..] {
            *v *= inv;
        }
    }
    Ok(bumped)
}

/// `inv[j] = 1 / L[j, j]`, so the solves multiply instead of divide (a
/// division on the solve's serial chain costs ~13 cycles per row).
#[inline(always)]
pub(crate) fn inverse_diagonal(l: &[f64], lda: usize, n: usize, inv: &mut [f64]) {
    for j in 0..n {
        inv[j] = 1.0 / l[j + j * lda];
    }
}

/// Solve `L x = b` in place with `inv` from [`inverse_diagonal`].
#[inline(always)]
pub(crate) fn trsv_lower_inv(l: &[f64], lda: usize, n: usize, inv: &[f64], b: &mut [f64]) {
    for j in 0..n {
        let xj = b[j] * inv[j];
        b[j] = xj;
        if xj != 0.0 {
            axpy(-xj, &l[j + 1 + j * lda..n + j * lda], &mut b[j + 1..n]);
        }
    }
}

/// Solve `L' x = b` in place with `inv` from [`inverse_diagonal`].
#[inline(always)]
pub(crate) fn trsv_lower_t_inv(l: &[f64], lda: usize, n: usize, inv: &[f64], b: &mut [f64]) {
    for j in (0..n).rev() {
        let s = dot(&l[j + 1 + j * lda..n + j * lda], &b[j + 1..n]);
        b[j] = (b[j] - s) * inv[j];
    }
}

/// Every entry finite? Vectorized: `x * 0` is NaN exactly for NaN and
/// infinities, and the lanes are summed without short-circuit.
#[inline(always)]
pub(crate) fn all_finite(x: &[f64]) -> bool {
    let mut acc = [0.0f64; 4];
    let mut c = x.chunks_exact(4);
    for ch in &mut c {
        for k in 0..4 {
            acc[k] += ch[k] * 0.0;
        }
    }
    let mut t = 0.0;
    for &v in c.remainder() {
        t += v * 0.0;
    }
    (acc[0] + acc[1] + acc[2] + acc[3] + t) == 0.0
}

/// Solve `L x = b` in place (`L` lower, from [`cholesky`]).
#[inline(always)]
pub(crate) fn trsv_lower(l: &[f64], lda: usize, n: usize, b: &mut [f64]) {
    for j in 0..n {
        let xj = b[j] / l[j + j * lda];
        b[j] = xj;
        if xj != 0.0 {
            axpy(-xj, &l[j + 1 + j * lda..n + j * lda], &mut b[j + 1..n]);
        }
    }
}

/// Solve `L' x = b` in place.
#[inline(always)]
pub(crate) fn trsv_lower_t(l: &[f64], lda: usize, n: usize, b: &mut [f64]) {
    for j in (0..n).rev() {
        let s = dot(&l[j + 1 + j * lda..n + j * lda], &b[j + 1..n]);
        b[j] = (b[j] - s) / l[j + j * lda];
    }
}

/// Solve `L X = B` in place for the `n x k` matrix `B` (leading dim `ldb`).
#[inline(always)]
pub(crate) fn trsm_lower(l: &[f64], lda: usize, n: usize, b: &mut [f64], ldb: usize, k: usize) {
    for c in 0..k {
        trsv_lower(l, lda, n, &mut b[c * ldb..c * ldb + n]);
    }
}

/// Per-`k` weights of [`lower_update`]: all ones, or a slice.
pub(crate) trait Weights: Copy {
    /// Weight of term `k`.
    fn at(self, k: usize) -> f64;
}

/// Unit weights.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Ones;

impl Weights for Ones {
    #[inline(always)]
    fn at(self, _: usize) -> f64 {
        1.0
    }
}

impl Weights for &[f64] {
    #[inline(always)]
    fn at(self, k: usize) -> f64 {
        self[k]
    }
}

/// Register block: `acc[c][r] = sum_k src[i0 + r, k] w_k src[j0 + c, k]`
/// over `k0..k1` (`src` column-major with leading dim `lds`). One column of
/// `src` is read per `k`: `R` rows as vectors, `C` broadcasts.
#[inline(always)]
fn block<const R: usize, const C: usize, W: Weights>(
    src: &[f64],
    lds: usize,
    k0: usize,
    k1: usize,
    i0: usize,
    j0: usize,
    w: W,
) -> [[f64; R]; C] {
    let mut acc = [[0.0f64; R]; C];
    for k in k0..k1 {
        let col = &src[k * lds..];
        let a: &[f64; R] = col[i0..i0 + R].try_into().expect("block rows in range");
        let b: &[f64; C] = col[j0..j0 + C].try_into().expect("block columns in range");
        let wk = w.at(k);
        for c in 0..C {
            let bc = b[c] * wk;
            for r in 0..R {
                acc[c][r] += a[r] * bc;
            }
        }
    }
    acc
}

/// Is the AVX2 + FMA micro-kernel usable on this CPU? (std caches the
/// CPUID answer: one atomic load.)
#[inline(always)]
fn have_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`block`] then [`store`] for `R = 8`, `C = 4` with AVX2 + FMA: eight
/// accumulators of four lanes, two vector loads and four broadcasts per
/// `k`, then `dst += sign * acc` with vector loads and stores.
///
/// # Safety
/// The CPU must support AVX2 and FMA. Bounds are checked on entry.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn update_8x4_avx2<W: Weights>(
    src: &[f64],
    lds: usize,
    k0: usize,
    k1: usize,
    i0: usize,
    j0: usize,
    w: W,
    dst: &mut [f64],
    ldd: usize,
    col0: usize,
    sign: f64,
) {
    use std::arch::x86_64::*;
    if k1 <= k0 {
        return;
    }
    let base = (j0 - col0) * ldd + i0;
    assert!(base + 3 * ldd + 8 <= dst.len(), "block in range");
    // Every load below is at k*lds + (i0..i0+8 or j0..j0+4), k < k1.
    assert!((k1 - 1) * lds + (i0 + 8).max(j0 + 4) <= src.len(), "block in range");
    let p = src.as_ptr();
    let mut acc = [_mm256_setzero_pd(); 8];
    for k in k0..k1 {
        // SAFETY: in bounds by the assertion above; unaligned loads.
        unsafe {
            let col = p.add(k * lds);
            let a0 = _mm256_loadu_pd(col.add(i0));
            let a1 = _mm256_loadu_pd(col.add(i0 + 4));
            let wk = w.at(k);
            for c in 0..4 {
                let b = _mm256_set1_pd(*col.add(j0 + c) * wk);
                acc[2 * c] = _mm256_fmadd_pd(a0, b, acc[2 * c]);
                acc[2 * c + 1] = _mm256_fmadd_pd(a1, b, acc[2 * c + 1]);
            }
        }
    }
    let sv = _mm256_set1_pd(sign);
    let d = dst.as_mut_ptr();
    for c in 0..4 {
        // SAFETY: rows base + c ldd .. + 8 are in bounds by the assertion.
        unsafe {
            let q = d.add(base + c * ldd);
            _mm256_storeu_pd(q, _mm256_fmadd_pd(sv, acc[2 * c], _mm256_loadu_pd(q)));
            let q = q.add(4);
            _mm256_storeu_pd(q, _mm256_fmadd_pd(sv, acc[2 * c + 1], _mm256_loadu_pd(q)));
        }
    }
}

/// [`update_8x4_avx2`] for a block of four rows.
///
/// # Safety
/// The CPU must support AVX2 and FMA. Bounds are checked on entry.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn update_4x4_avx2<W: Weights>(
    src: &[f64],
    lds: usize,
    k0: usize,
    k1: usize,
    i0: usize,
    j0: usize,
    w: W,
    dst: &mut [f64],
    ldd: usize,
    col0: usize,
    sign: f64,
) {
    use std::arch::x86_64::*;
    if k1 <= k0 {
        return;
    }
    let base = (j0 - col0) * ldd + i0;
    assert!(base + 3 * ldd + 4 <= dst.len(), "block in range");
    assert!((k1 - 1) * lds + (i0 + 4).max(j0 + 4) <= src.len(), "block in range");
    let p = src.as_ptr();
    let mut acc = [_mm256_setzero_pd(); 4];
    for k in k0..k1 {
        // SAFETY: in bounds by the assertion above; unaligned loads.
        unsafe {
            let col = p.add(k * lds);
            let a = _mm256_loadu_pd(col.add(i0));
            let wk = w.at(k);
            for c in 0..4 {
                acc[c] = _mm256_fmadd_pd(a, _mm256_set1_pd(*col.add(j0 + c) * wk), acc[c]);
            }
        }
    }
    let sv = _mm256_set1_pd(sign);
    let d = dst.as_mut_ptr();
    for c in 0..4 {
        // SAFETY: rows base + c ldd .. + 4 are in bounds by the assertion.
        unsafe {
            let q = d.add(base + c * ldd);
            _mm256_storeu_pd(q, _mm256_fmadd_pd(sv, acc[c], _mm256_loadu_pd(q)));
        }
    }
}

/// Add `sign * acc` to `dst` at rows `i0..`, columns `j0..` (absolute
/// column `j` at `dst[i + (j - col0) * ldd]`). The whole block is written:
/// a block on the diagonal also touches the strict upper triangle, which
/// every user of these kernels treats as scratch (never read).
#[inline(always)]
fn store<const R: usize, const C: usize>(
    acc: &[[f64; R]; C],
    dst: &mut [f64],
    ldd: usize,
    col0: usize,
    i0: usize,
    j0: usize,
    sign: f64,
) {
    for c in 0..C {
        let base = (j0 + c - col0) * ldd + i0;
        let d: &mut [f64; R] = (&mut dst[base..base + R]).try_into().expect("block in range");
        for r in 0..R {
            d[r] += sign * acc[c][r];
        }
    }
}

/// Columns `j0..j0 + C` of the lower triangle, rows `j0..n`:
/// `dst[i, j] += sign * sum_{k0 <= k < k1} src[i, k] w_k src[j, k]`.
#[inline(always)]
fn panel<const C: usize, W: Weights>(
    src: &[f64],
    lds: usize,
    k0: usize,
    k1: usize,
    w: W,
    dst: &mut [f64],
    ldd: usize,
    col0: usize,
    n: usize,
    j0: usize,
    sign: f64,
) {
    let mut i0 = j0;
    #[cfg(target_arch = "x86_64")]
    if C == 4 && have_avx2_fma() {
        while i0 + 8 <= n {
            // SAFETY: AVX2 and FMA were detected just above.
            unsafe { update_8x4_avx2(src, lds, k0, k1, i0, j0, w, dst, ldd, col0, sign) };
            i0 += 8;
        }
        if i0 + 4 <= n {
            // SAFETY: as above.
            unsafe { update_4x4_avx2(src, lds, k0, k1, i0, j0, w, dst, ldd, col0, sign) };
            i0 += 4;
        }
    }
    while i0 + 8 <= n {
        let acc = block::<8, C, W>(src, lds, k0, k1, i0, j0, w);
        store(&acc, dst, ldd, col0, i0, j0, sign);
        i0 += 8;
    }
    if i0 + 4 <= n {
        let acc = block::<4, C, W>(src, lds, k0, k1, i0, j0, w);
        store(&acc, dst, ldd, col0, i0, j0, sign);
        i0 += 4;
    }
    while i0 < n {
        let acc = block::<1, C, W>(src, lds, k0, k1, i0, j0, w);
        store(&acc, dst, ldd, col0, i0, j0, sign);
        i0 += 1;
    }
}

/// Columns `j0..j0 + width` of the lower triangle of
/// `dst += sign * S W S'` where `S = src[0..n, k0..k1]` (the outer-product
/// form of a weighted `syrk`: every term is a contiguous column of `src`).
/// `dst` holds absolute column `j` at `dst[(j - col0) * ldd..]`.
#[inline(always)]
pub(crate) fn lower_update<W: Weights>(
    src: &[f64],
    lds: usize,
    k0: usize,
    k1: usize,
    w: W,
    dst: &mut [f64],
    ldd: usize,
    col0: usize,
    n: usize,
    j0: usize,
    width: usize,
    sign: f64,
) {
    if k1 <= k0 {
        return;
    }
    let mut j = j0;
    let end = j0 + width;
    while j + 4 <= end {
        panel::<4, W>(src, lds, k0, k1, w, dst, ldd, col0, n, j, sign);
        j += 4;
    }
    while j < end {
        panel::<1, W>(src, lds, k0, k1, w, dst, ldd, col0, n, j, sign);
        j += 1;
    }
}

/// Blocked left-looking Cholesky `A = L L'` in place on the lower
/// triangle (panels of four columns updated by [`lower_update`], then
/// factored unblocked). Same contract as [`cholesky`].
#[inline(always)]
pub(crate) fn cholesky_blocked(a: &mut [f64], lda: usize, n: usize, floor: f64) -> Result<u32, CholError> {
    const NB: usize = 4;
    let mut bumped = 0;
    let mut j0 = 0;
    while j0 < n {
        let w = NB.min(n - j0);
        let (done, rest) = a.split_at_mut(j0 * lda);
        // Panel columns j0..j0+w, rows j0..n, minus the finished columns.
        lower_update(done, lda, 0, j0, Ones, rest, lda, j0, n, j0, w, -1.0);
        // Factor the panel.
        for c in 0..w {
            let j = j0 + c;
            let (pdone, prest) = rest.split_at_mut(c * lda);
            let col = &mut prest[j..n];
            for k in 0..c {
                let ljk = pdone[k * lda + j];
                if ljk != 0.0 {
                    axpy(-ljk, &pdone[k * lda + j..k * lda + n], col);
                }
            }
            let mut d = col[0];
            if !d.is_finite() {
                return Err(CholError::NotFinite);
            }
            if d <= floor {
                d = floor;
                bumped += 1;
            }
            let r = d.sqrt();
            col[0] = r;
            let inv = 1.0 / r;
            for v in &mut col[1..] {
                *v *= inv;
            }
        }
        j0 += w;
    }
    Ok(bumped)
}

/// In-place LU with partial pivoting of the `n x n` matrix `a`; `piv[k]`
/// is the row swapped with row `k`. Returns the smallest pivot magnitude
/// relative to the largest (0 when singular).
pub(crate) fn lu(a: &mut [f64], lda: usize, n: usize, piv: &mut [usize]) -> Result<f64, CholError> {
    let mut pmin = f64::INFINITY;
    let mut pmax = 0.0f64;
    for k in 0..n {
        // Pivot search in column k.
        let mut p = k;
        let mut best = a[k + k * lda].abs();
        for i in k + 1..n {
            let v = a[i + k * lda].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if !best.is_finite() {
            return Err(CholError::NotFinite);
        }
        piv[k] = p;
        if p != k {
            for j in 0..n {
                a.swap(k + j * lda, p + j * lda);
            }
        }
        pmin = pmin.min(best);
        pmax = pmax.max(best);
        if best == 0.0 {
            continue;
        }
        let inv = 1.0 / a[k + k * lda];
        for i in k + 1..n {
            a[i + k * lda] *= inv;
        }
        // Rank-1 update of the trailing block, column by column.
        let (left, right) = a.split_at_mut((k + 1) * lda);
        let lcol = &left[k * lda + k + 1..k * lda + n];
        for j in 0..n - k - 1 {
            let col = &mut right[j * lda..j * lda + n];
            let akj = col[k];
            if akj != 0.0 {
                axpy(-akj, lcol, &mut col[k + 1..n]);
            }
        }
    }
    Ok(if pmax > 0.0 { pmin / pmax } else { 0.0 })
}

/// Solve `A x = b` in place with the factors from [`lu`]. Zero pivots give
/// non-finite entries, which the caller detects.
pub(crate) fn lu_solve(a: &[f64], lda: usize, n: usize, piv: &[usize], b: &mut [f64]) {
    for k in 0..n {
        b.swap(k, piv[k]);
    }
    // Unit lower.
    for j in 0..n {
        let xj = b[j];
        if xj != 0.0 {
            axpy(-xj, &a[j + 1 + j * lda..n + j * lda], &mut b[j + 1..n]);
        }
    }
    // Upper.
    for j in (0..n).rev() {
        let xj = b[j] / a[j + j * lda];
        b[j] = xj;
        if xj != 0.0 {
            axpy(-xj, &a[j * lda..j + j * lda], &mut b[..j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn spd(n: usize) -> DMatrix<f64> {
        let b = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0);
        &b * b.transpose() + DMatrix::identity(n, n)
    }

    #[test]
    fn cholesky_and_triangular_solves_reproduce_a_solve() {
        for n in [1, 3, 8, 17] {
            let a = spd(n);
            let mut l = a.clone();
            assert_eq!(cholesky(l.as_mut_slice(), n, n, 0.0), Ok(0));
            let rhs: Vec<f64> = (0..n).map(|i| i as f64 - 1.5).collect();
            let mut x = rhs.clone();
            trsv_lower(l.as_slice(), n, n, &mut x);
            trsv_lower_t(l.as_slice(), n, n, &mut x);
            let r = &a * nalgebra::DVector::from_vec(x) - nalgebra::DVector::from_vec(rhs);
            assert!(r.amax() < 1e-9 * a.amax(), "n={n} residual {}", r.amax());
        }
    }

    #[test]
    fn blocked_cholesky_matches_unblocked_and_weighted_update_matches_dense() {
        for n in [1, 3, 4, 5, 8, 13, 16, 17, 50] {
            let a = spd(n);
            let mut l1 = a.clone();
            let mut l2 = a.clone();
            cholesky(l1.as_mut_slice(), n, n, 0.0).unwrap();
            cholesky_blocked(l2.as_mut_slice(), n, n, 0.0).unwrap();
            for j in 0..n {
                for i in j..n {
                    assert!((l1[(i, j)] - l2[(i, j)]).abs() < 1e-9 * (1.0 + l1[(i, j)].abs()), "n={n} ({i},{j})");
                }
            }
            // dst += S diag(w) S' with S = n x k
            let k = 7;
            let s = DMatrix::from_fn(n, k, |i, j| ((i * 5 + j * 11) % 7) as f64 - 3.0);
            let w: Vec<f64> = (0..k).map(|i| 0.5 + i as f64).collect();
            let mut dst = DMatrix::zeros(n, n);
            lower_update(s.as_slice(), n, 0, k, w.as_slice(), dst.as_mut_slice(), n, 0, n, 0, n, 1.0);
            let want = &s * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(w.clone())) * s.transpose();
            for j in 0..n {
                for i in j..n {
                    assert!((dst[(i, j)] - want[(i, j)]).abs() < 1e-9, "n={n} ({i},{j})");
                }
            }
            // Solves with the inverse diagonal agree with the dividing ones.
            let inv_d: Vec<f64> = (0..n).map(|j| 1.0 / l2[(j, j)]).collect();
            let mut inv2 = vec![0.0; n];
            inverse_diagonal(l2.as_slice(), n, n, &mut inv2);
            assert_eq!(inv_d, inv2);
            let rhs: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
            let (mut u, mut v) = (rhs.clone(), rhs.clone());
            trsv_lower(l2.as_slice(), n, n, &mut u);
            trsv_lower_t(l2.as_slice(), n, n, &mut u);
            trsv_lower_inv(l2.as_slice(), n, n, &inv2, &mut v);
            trsv_lower_t_inv(l2.as_slice(), n, n, &inv2, &mut v);
            assert!(u.iter().zip(&v).all(|(a, b)| (a - b).abs() <= 1e-9 * (1.0 + a.abs())));
        }
    }

    #[test]
    fn lu_solves_a_nonsymmetric_system() {
        let n = 9;
        let a = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                0.0
            } else {
                (i as f64 + 1.0) / (j as f64 + 2.0) - 0.3
            }
        });
        let mut f = a.clone();
        let mut piv = vec![0; n];
        let rc = lu(f.as_mut_slice(), n, n, &mut piv).unwrap();
        assert!(rc > 0.0);
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        let mut x = rhs.clone();
        lu_solve(f.as_slice(), n, n, &piv, &mut x);
        let r = &a * nalgebra::DVector::from_vec(x) - nalgebra::DVector::from_vec(rhs);
        assert!(r.amax() < 1e-10, "{}", r.amax());
    }

    #[test]
    fn kernels_match_nalgebra() {
        let a = DMatrix::from_fn(13, 5, |i, j| (i as f64 * 0.3 - j as f64).cos());
        let x: Vec<f64> = (0..5).map(|i| i as f64 + 0.5).collect();
        let z: Vec<f64> = (0..13).map(|i| 1.0 - i as f64 * 0.1).collect();
        let mut y = vec![0.0; 13];
        gemv_n(a.as_slice(), 13, 13, 5, &x, &mut y);
        let want = &a * nalgebra::DVector::from_vec(x.clone());
        assert!(
            y.iter()
                .zip(want.iter())
                .all(|(u, v)| (u - v).abs() < 1e-12)
        );
        let mut w = vec![0.0; 5];
        gemv_t(a.as_slice(), 13, 13, 5, &z, &mut w);
        let want = a.transpose() * nalgebra::DVector::from_vec(z.clone());
        assert!(
            w.iter()
                .zip(want.iter())
                .all(|(u, v)| (u - v).abs() < 1e-12)
        );
        let mut c = DMatrix::zeros(5, 5);
        syrk_lower_t(a.as_slice(), 13, 13, 5, c.as_mut_slice(), 5);
        let want = a.transpose() * &a;
        for j in 0..5 {
            for i in j..5 {
                assert!((c[(i, j)] - want[(i, j)]).abs() < 1e-12);
            }
        }
        assert!(amax(&[1.0, f64::NAN, 3.0]).is_nan());
        assert!(all_finite(&[1.0, 2.0, 3.0, 4.0, 5.0]) && all_finite(&[]));
        assert!(!all_finite(&[1.0, 2.0, 3.0, 4.0, f64::INFINITY]) && !all_finite(&[f64::NAN]));
        assert_eq!(amax(&[]), 0.0);
    }
}
