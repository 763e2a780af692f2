//! Small dense linear algebra the geometry rests on: the symmetric eigen-solver behind the
//! rotation mean ([`average_poses`](super::average_poses)), and in `register` the
//! closed-form point-pair alignment and the plane fits of depth normals.

/// Eigenvalues and eigenvectors (the columns of the returned matrix, `m[row][column]`) of
/// a symmetric `N × N` matrix, by cyclic Jacobi rotations: accurate to rounding for the
/// small matrices used here (3 × 3, 4 × 4).
#[allow(clippy::needless_range_loop)] // two matrices indexed alike: clearer by index
pub(crate) fn symmetric_eigen<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0f64; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    // Stop when the off-diagonal mass is negligible against the diagonal's (at most 32
    // sweeps; Jacobi converges quadratically, so a few suffice).
    for _sweep in 0..32 {
        let off: f64 = (0..N)
            .flat_map(|i| ((i + 1)..N).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..N).map(|i| a[i][i] * a[i][i]).sum::<f64>().max(1e-300);
        if off <= 1e-30 * scale {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                // The rotation in the (p, q) plane that zeroes a[p][q].
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut values = [0.0f64; N];
    for (i, value) in values.iter_mut().enumerate() {
        *value = a[i][i];
    }
    (values, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvectors_reproduce_the_matrix() {
        let m = [
            [4.0, 1.0, -2.0, 0.5],
            [1.0, 3.0, 0.0, 1.5],
            [-2.0, 0.0, -1.0, 2.0],
            [0.5, 1.5, 2.0, 0.0],
        ];
        let (values, v) = symmetric_eigen(m);
        for k in 0..4 {
            for r in 0..4 {
                let mv: f64 = (0..4).map(|c| m[r][c] * v[c][k]).sum();
                assert!(
                    (mv - values[k] * v[r][k]).abs() < 1e-12,
                    "column {k} row {r}"
                );
            }
        }
        // The trace is the sum of the eigenvalues.
        assert!((values.iter().sum::<f64>() - 6.0).abs() < 1e-12);
    }
}
