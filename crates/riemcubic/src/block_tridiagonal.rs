//! Linear systems with square blocks of any size on three diagonals, plain or cyclic, in O(n).

use nalgebra::{DMatrix, DVector};

/// Row `i` reads `lower[i] x[i-1] + diag[i] x[i] + upper[i] x[i+1] = b[i]`. In the cyclic
/// system `x[-1]` is `x[n-1]` and `x[n]` is `x[0]`; otherwise `lower[0]` and `upper[n-1]` are
/// ignored. All blocks are `d x d`.
#[derive(Clone, Debug, Default)]
pub(crate) struct BlockTridiagonal {
    pub lower: Vec<DMatrix<f64>>,
    pub diag: Vec<DMatrix<f64>>,
    pub upper: Vec<DMatrix<f64>>,
}

/// Block Thomas elimination on the rows from `offset` on, for right-hand sides with any number
/// of columns.
fn thomas(
    system: &BlockTridiagonal,
    offset: usize,
    rhs: &[DMatrix<f64>],
) -> Option<Vec<DMatrix<f64>>> {
    let n = rhs.len();
    let mut upper: Vec<DMatrix<f64>> = Vec::with_capacity(n);
    let mut x: Vec<DMatrix<f64>> = Vec::with_capacity(n);
    for i in 0..n {
        let row = offset + i;
        let (pivot, right) = if i == 0 {
            (system.diag[row].clone(), rhs[0].clone())
        } else {
            let l = &system.lower[row];
            (
                &system.diag[row] - l * &upper[i - 1],
                &rhs[i] - l * &x[i - 1],
            )
        };
        let lu = pivot.lu();
        upper.push(lu.solve(&system.upper[row])?);
        x.push(lu.solve(&right)?);
    }
    for i in (0..n.saturating_sub(1)).rev() {
        let next = &upper[i] * &x[i + 1];
        x[i] -= next;
    }
    Some(x)
}

fn columns(v: &[DVector<f64>]) -> Vec<DMatrix<f64>> {
    v.iter()
        .map(|c| DMatrix::from_column_slice(c.len(), 1, c.as_slice()))
        .collect()
}

fn vectors(m: Vec<DMatrix<f64>>) -> Vec<DVector<f64>> {
    m.into_iter().map(|c| c.column(0).into_owned()).collect()
}

impl BlockTridiagonal {
    /// The number of block rows.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// Solves the plain system; `None` if a pivot block is singular.
    pub fn solve(&self, rhs: &[DVector<f64>]) -> Option<Vec<DVector<f64>>> {
        thomas(self, 0, &columns(rhs)).map(vectors)
    }

    /// Solves the cyclic system by bordering: `x[1..] = y - Z x[0]` from two plain solves.
    pub fn solve_cyclic(&self, rhs: &[DVector<f64>]) -> Option<Vec<DVector<f64>>> {
        let n = self.len();
        if n == 1 {
            let x0 = (&self.lower[0] + &self.diag[0] + &self.upper[0])
                .lu()
                .solve(&rhs[0])?;
            return Some(vec![x0]);
        }
        let d = rhs[0].len();
        let y = vectors(thomas(self, 1, &columns(&rhs[1..]))?);
        let mut coupling = vec![DMatrix::zeros(d, d); n - 1];
        coupling[0] += &self.lower[1];
        coupling[n - 2] += &self.upper[n - 1];
        let z = thomas(self, 1, &coupling)?;
        let reduced = &self.diag[0] - &self.upper[0] * &z[0] - &self.lower[0] * &z[n - 2];
        let right = &rhs[0] - &self.upper[0] * &y[0] - &self.lower[0] * &y[n - 2];
        let x0 = reduced.lu().solve(&right)?;
        let mut x = Vec::with_capacity(n);
        x.extend(y.iter().zip(&z).map(|(yi, zi)| yi - zi * &x0));
        x.insert(0, x0);
        Some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    fn system(n: usize, d: usize) -> BlockTridiagonal {
        let r = pseudo_random(3 * d * d * n, 3);
        let b = d * d;
        let block = |i: usize, k: usize| {
            DMatrix::from_iterator(
                d,
                d,
                r[3 * b * i + b * k..3 * b * i + b * k + b].iter().copied(),
            )
        };
        BlockTridiagonal {
            lower: (0..n).map(|i| block(i, 0)).collect(),
            diag: (0..n)
                .map(|i| block(i, 1) + DMatrix::identity(d, d) * 4.0)
                .collect(),
            upper: (0..n).map(|i| block(i, 2)).collect(),
        }
    }

    fn dense(s: &BlockTridiagonal, d: usize, cyclic: bool) -> DMatrix<f64> {
        let n = s.len();
        let mut m = DMatrix::zeros(d * n, d * n);
        for i in 0..n {
            let mut put = |j: usize, b: &DMatrix<f64>| {
                let mut view = m.view_mut((d * i, d * j), (d, d));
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
        for d in [1, 2, 3, 5] {
            for n in 1..8 {
                let s = system(n, d);
                let b: Vec<DVector<f64>> = pseudo_random(d * n, 9)
                    .chunks(d)
                    .map(DVector::from_column_slice)
                    .collect();
                let flat = DVector::from_iterator(d * n, b.iter().flat_map(|v| v.iter().copied()));
                for cyclic in [false, true] {
                    let x = if cyclic {
                        s.solve_cyclic(&b)
                    } else {
                        s.solve(&b)
                    }
                    .unwrap();
                    let reference = dense(&s, d, cyclic).lu().solve(&flat).unwrap();
                    for (i, xi) in x.iter().enumerate() {
                        let err = (xi - reference.rows(d * i, d)).amax();
                        assert!(err < 1e-12, "d = {d}, n = {n}, cyclic = {cyclic}: {err}");
                    }
                }
            }
        }
    }
}
