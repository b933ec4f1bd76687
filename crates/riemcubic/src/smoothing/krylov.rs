//! GMRES for `A y = b` with `A` known only through products, for the Newton steps of the
//! smoothing iteration (`A` the exact Jacobian times the model's inverse, near the identity).

use nalgebra::{DMatrix, DVector};

/// Approximately solves `A y = b` from `y = 0` with at most `max` products `apply(u) = A u`,
/// stopping once the residual is below `tolerance |b|`. `None` if a product fails.
pub(crate) fn gmres(
    mut apply: impl FnMut(&DVector<f64>) -> Option<DVector<f64>>,
    b: &DVector<f64>,
    tolerance: f64,
    max: usize,
) -> Option<DVector<f64>> {
    let beta = b.norm();
    if beta == 0.0 {
        return Some(DVector::zeros(b.len()));
    }
    let mut basis = vec![b / beta];
    let mut hessenberg = DMatrix::<f64>::zeros(max + 1, max);
    let mut y = DVector::zeros(0);
    for j in 0..max {
        let mut w = apply(&basis[j])?;
        for (i, v) in basis.iter().enumerate() {
            hessenberg[(i, j)] = w.dot(v);
            w -= v * hessenberg[(i, j)];
        }
        let norm = w.norm();
        hessenberg[(j + 1, j)] = norm;
        // The least-squares problem `min |beta e1 - H y|` on the first `j + 1` columns.
        let h = hessenberg.view((0, 0), (j + 2, j + 1)).into_owned();
        let mut e1 = DVector::zeros(j + 2);
        e1[0] = beta;
        y = h.clone().svd(true, true).solve(&e1, 1e-14).ok()?;
        let residual = (&e1 - &h * &y).norm();
        if residual <= tolerance * beta || norm <= 1e-14 * beta {
            break;
        }
        basis.push(w / norm);
    }
    Some(
        basis
            .iter()
            .zip(y.iter())
            .fold(DVector::zeros(b.len()), |acc, (v, c)| acc + v * *c),
    )
}
