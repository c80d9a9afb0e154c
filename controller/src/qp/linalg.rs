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

/// `y += A x` for `A` with `cols = lo.len()` columns, column `j` zero
/// outside rows `lo[j]..hi[j]`.
#[inline(always)]
pub(crate) fn gemv_n_ranged(
    a: &[f64],
    lda: usize,
    lo: &[usize],
    hi: &[usize],
    x: &[f64],
    y: &mut [f64],
) {
    for (j, (&l, &h)) in lo.iter().zip(hi).enumerate() {
        let xj = x[j];
        if xj != 0.0 && l < h {
            axpy(xj, &a[j * lda + l..j * lda + h], &mut y[l..h]);
        }
    }
}

/// `y += A' x` for `A` as in [`gemv_n_ranged`].
#[inline(always)]
pub(crate) fn gemv_t_ranged(
    a: &[f64],
    lda: usize,
    lo: &[usize],
    hi: &[usize],
    x: &[f64],
    y: &mut [f64],
) {
    for (j, (&l, &h)) in lo.iter().zip(hi).enumerate() {
        if l < h {
            y[j] += dot(&a[j * lda + l..j * lda + h], &x[l..h]);
        }
    }
}

/// Rows `i..i + R` of `A[.., k0..k1] A[j, k0..k1]'`: `R` accumulators per
/// parity of `k`, so the sums vectorize across rows with no reduction and
/// two independent add chains.
#[inline(always)]
fn rows_times_row<const R: usize>(
    a: &[f64],
    lda: usize,
    i: usize,
    j: usize,
    k0: usize,
    k1: usize,
) -> [f64; R] {
    let (mut e, mut o) = ([0.0f64; R], [0.0f64; R]);
    let col = |k: usize| -> &[f64; R] { a[i + k * lda..][..R].try_into().unwrap() };
    let mut k = k0;
    while k + 1 < k1 {
        let (w0, w1) = (a[j + k * lda], a[j + (k + 1) * lda]);
        let (c0, c1) = (col(k), col(k + 1));
        for t in 0..R {
            e[t] += c0[t] * w0;
            o[t] += c1[t] * w1;
        }
        k += 2;
    }
    if k < k1 {
        let (w0, c0) = (a[j + k * lda], col(k));
        for t in 0..R {
            e[t] += c0[t] * w0;
        }
    }
    for t in 0..R {
        e[t] += o[t];
    }
    e
}

/// Column `j` of the lower triangle of `alpha A A'` over the columns
/// `k0..k1` of `A` (`n` rows): `c[i - j] += alpha sum_k A[i, k] A[j, k]`
/// for `i` in `j..n`. The rows go in register blocks of 8 and 4 and the
/// columns of `A` are read contiguously: the update of one column of a
/// left-looking Cholesky, and one column of `M = G' W^-2 G` from
/// `A = (W^-1 G)'`.
#[inline(always)]
pub(crate) fn lower_col_update(
    a: &[f64],
    lda: usize,
    n: usize,
    j: usize,
    (k0, k1): (usize, usize),
    alpha: f64,
    c: &mut [f64],
) {
    let mut i = j;
    while i + 8 <= n {
        let v = rows_times_row::<8>(a, lda, i, j, k0, k1);
        for (ct, vt) in c[i - j..i - j + 8].iter_mut().zip(v) {
            *ct += alpha * vt;
        }
        i += 8;
    }
    if i + 4 <= n {
        let v = rows_times_row::<4>(a, lda, i, j, k0, k1);
        for (ct, vt) in c[i - j..i - j + 4].iter_mut().zip(v) {
            *ct += alpha * vt;
        }
        i += 4;
    }
    while i < n {
        c[i - j] += alpha * rows_times_row::<1>(a, lda, i, j, k0, k1)[0];
        i += 1;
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
/// by `floor` — dynamic regularization; returns how many were. The
/// diagonal is stored inverted (`1 / L[j, j]`), so the triangular solves
/// multiply instead of dividing on their serial chain; read the factor
/// only through [`trsv_lower`], [`trsv_lower_t`] and [`trsm_lower`].
#[inline(always)]
pub(crate) fn cholesky(a: &mut [f64], lda: usize, n: usize, floor: f64) -> Result<u32, CholError> {
    cholesky_scaled(a, lda, n, 0.0, floor)
}

/// [`cholesky`] with a per-column floor `rel * a_jj + abs`, `a_jj` the
/// column's own diagonal before factoring. A floor relative to the whole
/// matrix's largest diagonal is not scale-invariant: when a few diagonal
/// entries are huge (interior-point weights `z_i / s_i` of active bounds
/// grow like 1 / gap) it overrides every well-conditioned pivot of the
/// other columns, and the factor is then wrong by O(1).
#[inline(always)]
pub(crate) fn cholesky_scaled(
    a: &mut [f64],
    lda: usize,
    n: usize,
    rel: f64,
    abs: f64,
) -> Result<u32, CholError> {
    // Left-looking by panels of `PANEL` columns: the update of a panel by
    // all finished columns is one register-tiled product
    // (`lower_panel_update`: each loaded entry of `L` feeds `PANEL`
    // multiply-adds instead of one, 1.7x faster at n = 50 than column by
    // column), then the panel's columns are finished one by one (pivot,
    // scale, update by the panel's own earlier columns).
    let mut bumped = 0;
    let mut j0 = 0;
    while j0 < n {
        let w = (n - j0).min(PANEL);
        let mut floor = [0.0f64; PANEL];
        for (c, f) in floor.iter_mut().enumerate().take(w) {
            *f = rel * a[j0 + c + (j0 + c) * lda].abs() + abs;
        }
        // A narrow last panel goes column by column from the start.
        let k0 = if w == PANEL {
            let (done, rest) = a.split_at_mut(j0 * lda);
            lower_panel_update(done, lda, n, j0, (0, j0), -1.0, rest, lda);
            j0
        } else {
            0
        };
        for (c, &floor) in floor.iter().enumerate().take(w) {
            let j = j0 + c;
            let (done, rest) = a.split_at_mut(j * lda);
            let col = &mut rest[j..n];
            lower_col_update(done, lda, n, j, (k0, j), -1.0, col);
            let mut d = col[0];
            if !d.is_finite() {
                return Err(CholError::NotFinite);
            }
            if d <= floor {
                d = floor;
                bumped += 1;
            }
            let inv = 1.0 / d.sqrt();
            col[0] = inv;
            for v in &mut col[1..] {
                *v *= inv;
            }
        }
        j0 += w;
    }
    Ok(bumped)
}

/// Columns per panel of [`cholesky_scaled`]: an `8 x 4` tile is eight
/// AVX2 accumulators, leaving registers for the loads.
pub(crate) const PANEL: usize = 4;

/// The lower part of panel `j0..j0 + PANEL` of `C += alpha A A'` over the
/// columns `k0..k1` of `A` (`n` rows): `c` holds the panel (column `j0` of
/// `C` at `c[0..]`, leading dim `ldc`), and only entries on or below the
/// diagonal are written. Rows go in register tiles of `8 x PANEL`, so each
/// loaded entry of `A` feeds `PANEL` multiply-adds: the panel update of
/// [`cholesky_scaled`] and four columns of `G' W^-2 G` at once.
#[inline(always)]
pub(crate) fn lower_panel_update(
    a: &[f64],
    lda: usize,
    n: usize,
    j0: usize,
    k: (usize, usize),
    alpha: f64,
    c: &mut [f64],
    ldc: usize,
) {
    let mut i = j0;
    while i + 8 <= n {
        panel_tile::<8>(a, lda, i, j0, k, alpha, c, ldc);
        i += 8;
    }
    if i + 4 <= n {
        panel_tile::<4>(a, lda, i, j0, k, alpha, c, ldc);
        i += 4;
    }
    while i < n {
        panel_tile::<1>(a, lda, i, j0, k, alpha, c, ldc);
        i += 1;
    }
}

/// Rows `i..i + R` of [`lower_panel_update`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn panel_tile<const R: usize>(
    a: &[f64],
    lda: usize,
    i: usize,
    j0: usize,
    (k0, k1): (usize, usize),
    alpha: f64,
    c: &mut [f64],
    ldc: usize,
) {
    let mut acc = [[0.0f64; R]; PANEL];
    for k in k0..k1 {
        let col: &[f64; R] = a[i + k * lda..][..R].try_into().unwrap();
        let w: &[f64; PANEL] = a[j0 + k * lda..][..PANEL].try_into().unwrap();
        for cc in 0..PANEL {
            for t in 0..R {
                acc[cc][t] += col[t] * w[cc];
            }
        }
    }
    for (cc, acc) in acc.iter().enumerate() {
        let col = &mut c[cc * ldc + i..][..R];
        for (t, (v, a)) in col.iter_mut().zip(acc).enumerate() {
            if i + t >= j0 + cc {
                *v += alpha * a;
            }
        }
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

/// Solve `L x = b` in place (`L` lower, from [`cholesky`]: inverted diagonal).
///
/// By blocks of [`PANEL`] columns: the block's own triangle serially, then
/// the rows below from all of its columns at once, so the serial chain is
/// a few scalar steps per block instead of a dependent vector update per
/// column.
#[inline(always)]
pub(crate) fn trsv_lower(l: &[f64], lda: usize, n: usize, b: &mut [f64]) {
    let mut j0 = 0;
    while j0 + PANEL <= n {
        let mut x = [0.0f64; PANEL];
        for c in 0..PANEL {
            let j = j0 + c;
            let mut v = b[j];
            for (e, xe) in x.iter().enumerate().take(c) {
                v -= l[j + (j0 + e) * lda] * xe;
            }
            x[c] = v * l[j + j * lda];
        }
        b[j0..j0 + PANEL].copy_from_slice(&x);
        let below = &mut b[j0 + PANEL..n];
        for (c, &xc) in x.iter().enumerate() {
            let col = &l[j0 + PANEL + (j0 + c) * lda..n + (j0 + c) * lda];
            axpy(-xc, col, below);
        }
        j0 += PANEL;
    }
    for j in j0..n {
        let xj = b[j] * l[j + j * lda];
        b[j] = xj;
        axpy(-xj, &l[j + 1 + j * lda..n + j * lda], &mut b[j + 1..n]);
    }
}

/// Solve `L' x = b` in place (`L` from [`cholesky`]), by blocks of
/// [`PANEL`] rows from the bottom: the block's dot products with the
/// solved part are independent of each other, then its own triangle.
#[inline(always)]
pub(crate) fn trsv_lower_t(l: &[f64], lda: usize, n: usize, b: &mut [f64]) {
    let tail = n % PANEL;
    for j in (n - tail..n).rev() {
        let s = dot(&l[j + 1 + j * lda..n + j * lda], &b[j + 1..n]);
        b[j] = (b[j] - s) * l[j + j * lda];
    }
    let mut j0 = n - tail;
    while j0 >= PANEL {
        j0 -= PANEL;
        let e = j0 + PANEL;
        let mut v = [0.0f64; PANEL];
        for (c, vc) in v.iter_mut().enumerate() {
            let j = j0 + c;
            *vc = b[j] - dot(&l[e + j * lda..n + j * lda], &b[e..n]);
        }
        for c in (0..PANEL).rev() {
            let j = j0 + c;
            let mut t = v[c];
            for r in c + 1..PANEL {
                t -= l[j0 + r + j * lda] * b[j0 + r];
            }
            b[j] = t * l[j + j * lda];
        }
    }
}

/// Solve `L X = B` in place for the `n x k` matrix `B` (leading dim `ldb`).
#[inline(always)]
pub(crate) fn trsm_lower(l: &[f64], lda: usize, n: usize, b: &mut [f64], ldb: usize, k: usize) {
    for c in 0..k {
        trsv_lower(l, lda, n, &mut b[c * ldb..c * ldb + n]);
    }
}

/// `B := B L'^-1` in place for the `m x n` matrix `B` (leading dim `ldb`,
/// `L` from [`cholesky`]): column `j` of the result is column `j` of `B`
/// less the earlier result columns weighted by row `j` of `L`, scaled by
/// its inverted diagonal. Every step is an `axpy` down `m` contiguous
/// rows, so the `m` right-hand sides of `L X' = B'` vectorize together
/// (one [`trsv_lower`] per row of `B` walks strided short rows instead).
///
/// `rows(j)` is how many leading rows of column `j` can be nonzero (`m`
/// for a dense `B`; nondecreasing in `j`; the entries below are zero and
/// stay zero): rows sorted by their first nonzero column then skip the
/// zeros before it. Earlier columns are taken four at a time, so column
/// `j` is read and written once per four instead of once per column.
#[inline(always)]
pub(crate) fn trsm_right_lower_t(
    l: &[f64],
    lda: usize,
    n: usize,
    b: &mut [f64],
    ldb: usize,
    rows: impl Fn(usize) -> usize,
) {
    for j in 0..n {
        let (done, rest) = b.split_at_mut(j * ldb);
        let col = &mut rest[..rows(j)];
        let mut i = 0;
        while i + 4 <= j {
            let r = rows(i + 3);
            if r > 0 {
                let a = [0, 1, 2, 3].map(|d| l[j + (i + d) * lda]);
                let c = [0, 1, 2, 3].map(|d| &done[(i + d) * ldb..(i + d) * ldb + r]);
                for ((((x, &p0), &p1), &p2), &p3) in
                    col[..r].iter_mut().zip(c[0]).zip(c[1]).zip(c[2]).zip(c[3])
                {
                    *x -= (a[0] * p0 + a[1] * p1) + (a[2] * p2 + a[3] * p3);
                }
            }
            i += 4;
        }
        for i in i..j {
            let lji = l[j + i * lda];
            let r = rows(i);
            if lji != 0.0 && r > 0 {
                axpy(-lji, &done[i * ldb..i * ldb + r], &mut col[..r]);
            }
        }
        let d = l[j + j * lda];
        for v in col.iter_mut() {
            *v *= d;
        }
    }
}

/// In-place LU with partial pivoting of the `n x n` matrix `a`; `piv[k]`
/// is the row swapped with row `k`. Returns the smallest pivot magnitude
/// relative to the largest (0 when singular).
#[inline(always)]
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
#[inline(always)]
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
        for n in [1, 3, 4, 8, 17, 50, 51] {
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
    fn per_column_floor_keeps_small_pivots_next_to_huge_ones() {
        // An interior-point M late in a solve: one variable whose bound is
        // active carries a weight z/s ~ 1e16, the others curvature ~1. A
        // floor relative to the largest diagonal (1e-13 * 1e16 = 1e3)
        // would replace every O(1) pivot; the per-column floor keeps them.
        let n = 6;
        let mut a = spd(n) * 1e-2;
        a[(0, 0)] += 1e16;
        let rhs: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
        let solve = |rel: f64, abs: f64| {
            let mut l = a.clone();
            let bumped = cholesky_scaled(l.as_mut_slice(), n, n, rel, abs).unwrap();
            let mut x = rhs.clone();
            trsv_lower(l.as_slice(), n, n, &mut x);
            trsv_lower_t(l.as_slice(), n, n, &mut x);
            let r = &a * nalgebra::DVector::from_vec(x) - nalgebra::DVector::from_vec(rhs.clone());
            (bumped, r.amax())
        };
        let (bumped, res) = solve(1e-13, 1e-13);
        assert_eq!(bumped, 0);
        assert!(res < 1e-9, "per-column floor: residual {res}");
        let (bumped, res) = solve(0.0, 1e-13 * 1e16);
        assert!(
            bumped > 0 && res > 1e-3,
            "global floor: {bumped} pivots, residual {res}"
        );
    }

    #[test]
    fn ranged_kernels_match_the_dense_ones() {
        // Lower block-triangular rows (row k uses the columns before k),
        // plus a full column, in a scrambled row order.
        let (rows, cols) = (11, 6);
        let mut a = DMatrix::zeros(rows, cols);
        for i in 0..rows {
            let k = (i * 7) % rows;
            for j in 0..cols - 1 {
                if j * 2 < k {
                    a[(i, j)] = (i as f64 + 0.5 * j as f64).sin();
                }
            }
            a[(i, cols - 1)] = -1.0;
        }
        let mut lo = vec![0; cols];
        let mut hi = vec![0; cols];
        for j in 0..cols {
            let nz: Vec<usize> = (0..rows).filter(|&i| a[(i, j)] != 0.0).collect();
            if let (Some(f), Some(l)) = (nz.first(), nz.last()) {
                (lo[j], hi[j]) = (*f, l + 1);
            }
        }
        let x: Vec<f64> = (0..cols).map(|j| 0.3 * j as f64 - 0.4).collect();
        let z: Vec<f64> = (0..rows).map(|i| (i as f64).cos()).collect();
        let (mut y1, mut y2) = (vec![0.0; rows], vec![0.0; rows]);
        gemv_n(a.as_slice(), rows, rows, cols, &x, &mut y1);
        gemv_n_ranged(a.as_slice(), rows, &lo, &hi, &x, &mut y2);
        assert!(y1.iter().zip(&y2).all(|(u, v)| (u - v).abs() < 1e-14));
        let (mut w1, mut w2) = (vec![0.0; cols], vec![0.0; cols]);
        gemv_t(a.as_slice(), rows, rows, cols, &z, &mut w1);
        gemv_t_ranged(a.as_slice(), rows, &lo, &hi, &z, &mut w2);
        assert!(w1.iter().zip(&w2).all(|(u, v)| (u - v).abs() < 1e-14));
        // A'A column by column from A' over each column's range of rows.
        let (mut c1, mut c2) = (DMatrix::zeros(cols, cols), DMatrix::zeros(cols, cols));
        syrk_lower_t(a.as_slice(), rows, rows, cols, c1.as_mut_slice(), cols);
        let at = a.transpose();
        for j in 0..cols {
            let c = &mut c2.as_mut_slice()[j * cols + j..(j + 1) * cols];
            lower_col_update(at.as_slice(), cols, cols, j, (lo[j], hi[j]), 1.0, c);
        }
        assert!((c1 - c2).amax() < 1e-14);
    }

    #[test]
    fn lower_column_updates_match_a_dense_product() {
        // 8-, 4- and 1-row blocks, odd and even column counts.
        for (n, k) in [(19, 7), (13, 6), (3, 1), (8, 0)] {
            let a = DMatrix::from_fn(n, k, |i, j| ((i * 5 + j * 11) % 7) as f64 - 3.0);
            let want = &a * a.transpose() * -0.5;
            let mut c = DMatrix::from_element(n, n, 1.0);
            for j in 0..n {
                let col = &mut c.as_mut_slice()[j * n + j..(j + 1) * n];
                lower_col_update(a.as_slice(), n, n, j, (0, k), -0.5, col);
            }
            for j in 0..n {
                for i in j..n {
                    assert!(
                        (c[(i, j)] - 1.0 - want[(i, j)]).abs() < 1e-12,
                        "{n}x{k} ({i},{j})"
                    );
                }
            }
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
        assert_eq!(amax(&[]), 0.0);
    }

    #[test]
    fn right_triangular_solve_matches_one_solve_per_row() {
        let (n, m) = (11, 7);
        let mut l = spd(n);
        cholesky(l.as_mut_slice(), n, n, 0.0).unwrap();
        let b = DMatrix::from_fn(m, n, |i, j| ((i * 5 + j * 3) % 7) as f64 - 2.5);
        let mut got = b.clone();
        trsm_right_lower_t(l.as_slice(), n, n, got.as_mut_slice(), m, |_| m);
        for i in 0..m {
            let mut row: Vec<f64> = b.row(i).iter().copied().collect();
            trsv_lower(l.as_slice(), n, n, &mut row);
            for j in 0..n {
                assert!((got[(i, j)] - row[j]).abs() < 1e-12, "({i}, {j})");
            }
        }
    }
}
