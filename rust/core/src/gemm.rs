//! A safe, bounds-checked wrapper over `matrixmultiply`'s `sgemm` for the one layout the
//! distance pass needs: `C = A * Bᵀ` with `A` and `B` row-major (rows are frames, columns are
//! features), `C` row-major with a row stride.
#![allow(
    unsafe_code,
    reason = "the one unsafe call of the core, behind the checks below"
)]

/// `c[r * ldc + q] = Σ_t a[r * lda + t] * b[q * ldb + t]` for `r < m`, `q < n`, `t < k`.
///
/// # Panics
/// If a slice is too short for the extents it is given (a bug in the caller, checked here so
/// that the unsafe call below can never read or write out of bounds).
#[allow(
    clippy::too_many_arguments,
    reason = "BLAS's sgemm signature: extents, then each matrix with its stride"
)]
pub(crate) fn gemm_abt(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    lda: usize,
    b: &[f32],
    ldb: usize,
    c: &mut [f32],
    ldc: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        k <= lda && k <= ldb && n <= ldc,
        "gemm: row strides shorter than rows"
    );
    assert!(a.len() >= (m - 1) * lda + k, "gemm: A is too short");
    assert!(b.len() >= (n - 1) * ldb + k, "gemm: B is too short");
    assert!(c.len() >= (m - 1) * ldc + n, "gemm: C is too short");
    let (lda, ldb, ldc) = (to_isize(lda), to_isize(ldb), to_isize(ldc));
    // SAFETY: the asserts above bound every element that sgemm touches: A rows r < m at stride
    // lda with k columns, B (read as k x n with row stride 1 and column stride ldb) and C rows
    // r < m at stride ldc with n columns. `c` is borrowed mutably, so nothing aliases it.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            lda,
            1,
            b.as_ptr(),
            1,
            ldb,
            0.0,
            c.as_mut_ptr(),
            ldc,
            1,
        );
    }
}

fn to_isize(v: usize) -> isize {
    isize::try_from(v).expect("gemm: stride does not fit isize")
}

#[cfg(test)]
mod tests {
    use super::gemm_abt;

    #[test]
    fn matches_naive_product_with_strides() {
        let (m, n, k, lda, ldb, ldc) = (5, 7, 3, 4, 5, 9);
        let a: Vec<f32> = (0..m * lda).map(|v| (v % 11) as f32 - 5.0).collect();
        let b: Vec<f32> = (0..n * ldb).map(|v| (v % 7) as f32 * 0.5).collect();
        let mut c = vec![-1.0f32; m * ldc];
        gemm_abt(m, n, k, &a, lda, &b, ldb, &mut c, ldc);
        for r in 0..m {
            for q in 0..n {
                let want: f32 = (0..k).map(|t| a[r * lda + t] * b[q * ldb + t]).sum();
                assert!((c[r * ldc + q] - want).abs() < 1e-5, "({r}, {q})");
            }
            // Padding past n in each row is left alone.
            assert!(
                c[r * ldc + n].to_bits() == (-1.0f32).to_bits(),
                "padding touched"
            );
        }
    }
}
