//! Linear systems with 3x3 blocks on three diagonals, plain or cyclic, in O(n).

use nalgebra::{Matrix3, SMatrix, Vector3};

/// Row `i` reads `lower[i] x[i-1] + diag[i] x[i] + upper[i] x[i+1] = b[i]`. In the cyclic
/// system `x[-1]` is `x[n-1]` and `x[n]` is `x[0]`; otherwise `lower[0]` and `upper[n-1]` are
/// ignored.
#[derive(Clone, Debug, Default)]
pub(crate) struct BlockTridiagonal {
    pub lower: Vec<Matrix3<f64>>,
    pub diag: Vec<Matrix3<f64>>,
    pub upper: Vec<Matrix3<f64>>,
}

/// Block Thomas elimination on the rows from `offset` on, for `R` right-hand sides at once.
fn thomas<const R: usize>(
    system: &BlockTridiagonal,
    offset: usize,
    rhs: &[SMatrix<f64, 3, R>],
) -> Option<Vec<SMatrix<f64, 3, R>>> {
    let n = rhs.len();
    let mut upper = Vec::with_capacity(n);
    let mut x = Vec::with_capacity(n);
    for i in 0..n {
        let row = offset + i;
        let (pivot, right) = if i == 0 {
            (system.diag[row], rhs[0])
        } else {
            let l = system.lower[row];
            (system.diag[row] - l * upper[i - 1], rhs[i] - l * x[i - 1])
        };
        let inverse = pivot.try_inverse()?;
        upper.push(inverse * system.upper[row]);
        x.push(inverse * right);
    }
    for i in (0..n.saturating_sub(1)).rev() {
        let next = x[i + 1];
        x[i] -= upper[i] * next;
    }
    Some(x)
}

impl BlockTridiagonal {
    /// The number of block rows.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// Solves the plain system; `None` if a pivot block is singular.
    pub fn solve(&self, rhs: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
        thomas::<1>(self, 0, rhs)
    }

    /// Solves the cyclic system by bordering: `x[1..] = y - Z x[0]` from two plain solves.
    pub fn solve_cyclic(&self, rhs: &[Vector3<f64>]) -> Option<Vec<Vector3<f64>>> {
        let n = self.len();
        if n == 1 {
            let x0 = (self.lower[0] + self.diag[0] + self.upper[0]).try_inverse()? * rhs[0];
            return Some(vec![x0]);
        }
        let y = thomas::<1>(self, 1, &rhs[1..])?;
        let mut coupling = vec![Matrix3::zeros(); n - 1];
        coupling[0] += self.lower[1];
        coupling[n - 2] += self.upper[n - 1];
        let z = thomas::<3>(self, 1, &coupling)?;
        let reduced = self.diag[0] - self.upper[0] * z[0] - self.lower[0] * z[n - 2];
        let right = rhs[0] - self.upper[0] * y[0] - self.lower[0] * y[n - 2];
        let x0 = reduced.try_inverse()? * right;
        let mut x = Vec::with_capacity(n);
        x.push(x0);
        x.extend(y.iter().zip(&z).map(|(yi, zi)| yi - zi * x0));
        Some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    fn system(n: usize) -> BlockTridiagonal {
        let r = pseudo_random(27 * n, 3);
        let block = |i: usize, k: usize| {
            Matrix3::from_iterator(r[27 * i + 9 * k..27 * i + 9 * k + 9].iter().copied())
        };
        BlockTridiagonal {
            lower: (0..n).map(|i| block(i, 0)).collect(),
            diag: (0..n)
                .map(|i| block(i, 1) + Matrix3::identity() * 4.0)
                .collect(),
            upper: (0..n).map(|i| block(i, 2)).collect(),
        }
    }

    fn dense(s: &BlockTridiagonal, cyclic: bool) -> DMatrix<f64> {
        let n = s.len();
        let mut m = DMatrix::zeros(3 * n, 3 * n);
        for i in 0..n {
            let mut put = |j: usize, b: &Matrix3<f64>| {
                let mut view = m.view_mut((3 * i, 3 * j), (3, 3));
                view += b;
            };
            put(i, &s.diag[i]);
            if i > 0 {
                put(i - 1, &s.lower[i]);
            } else if cyclic {
                put(n - 1, &s.lower[0]);
            }
            if i + 1 < n {
                put(i + 1, &s.upper[i]);
            } else if cyclic {
                put(0, &s.upper[n - 1]);
            }
        }
        m
    }

    #[test]
    fn plain_and_cyclic_solves_match_dense_lu() {
        for n in 1..8 {
            let s = system(n);
            let b: Vec<Vector3<f64>> = pseudo_random(3 * n, 9)
                .chunks(3)
                .map(|c| Vector3::new(c[0], c[1], c[2]))
                .collect();
            let flat =
                nalgebra::DVector::from_iterator(3 * n, b.iter().flat_map(|v| v.iter().copied()));
            for cyclic in [false, true] {
                let x = if cyclic {
                    s.solve_cyclic(&b)
                } else {
                    s.solve(&b)
                }
                .unwrap();
                let reference = dense(&s, cyclic).lu().solve(&flat).unwrap();
                for (i, xi) in x.iter().enumerate() {
                    let err = (xi - reference.fixed_rows::<3>(3 * i)).amax();
                    assert!(err < 1e-12, "n = {n}, cyclic = {cyclic}: {err}");
                }
            }
        }
    }
}
