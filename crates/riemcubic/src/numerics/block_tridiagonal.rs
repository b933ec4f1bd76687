//! Linear systems with square blocks of any size on three diagonals, plain or cyclic, in O(n).
//!
//! The block size is a nalgebra dimension: fixed (`Const<3>` for SO(3)), so that the blocks
//! live on the stack, or dynamic (`Dyn`) for the manifolds.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, DimMin, OMatrix, OVector, LU};

/// Row `i` reads `lower[i] x[i-1] + diag[i] x[i] + upper[i] x[i+1] = b[i]`. In the cyclic
/// system `x[-1]` is `x[n-1]` and `x[n]` is `x[0]`; otherwise `lower[0]` and `upper[n-1]` are
/// ignored. All blocks are `d x d`.
pub(crate) struct BlockTridiagonal<D: Dim>
where
    DefaultAllocator: Allocator<D, D>,
{
    pub lower: Vec<OMatrix<f64, D, D>>,
    pub diag: Vec<OMatrix<f64, D, D>>,
    pub upper: Vec<OMatrix<f64, D, D>>,
}

/// Block Thomas elimination of the rows from some offset on: each row's pivot block inverted
/// and its upper block divided by the pivot, so that every solve after it costs only the
/// products with the right-hand side (a Newton iteration takes several steps with one system).
pub(crate) struct Elimination<D: Dim>
where
    DefaultAllocator: Allocator<D, D>,
{
    lower: Vec<OMatrix<f64, D, D>>,
    inverses: Vec<OMatrix<f64, D, D>>,
    upper: Vec<OMatrix<f64, D, D>>,
}

impl<D: DimMin<D, Output = D>> Elimination<D>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// The elimination of the rows of `system` from `offset` on; `None` if a pivot block is
    /// singular, or, if `definite`, not symmetric positive definite.
    fn new(system: &BlockTridiagonal<D>, offset: usize, definite: bool) -> Option<Self> {
        let n = system.len() - offset;
        let mut inverses: Vec<OMatrix<f64, D, D>> = Vec::with_capacity(n);
        let mut upper: Vec<OMatrix<f64, D, D>> = Vec::with_capacity(n);
        for i in 0..n {
            let row = offset + i;
            let pivot = if i == 0 {
                system.diag[row].clone()
            } else {
                &system.diag[row] - &system.lower[row] * &upper[i - 1]
            };
            if definite && !is_definite(&pivot) {
                return None;
            }
            // The inverse of the pivot block: closed form up to 4 x 4 (nalgebra), which costs a
            // fraction of an LU factorisation and its two solves on SO(3)'s 3 x 3 blocks.
            let inverse = pivot.try_inverse()?;
            upper.push(&inverse * &system.upper[row]);
            inverses.push(inverse);
        }
        Some(Self {
            lower: system.lower[offset..].to_vec(),
            inverses,
            upper,
        })
    }

    /// The solution for right-hand sides with any number of columns, one block per row.
    fn solve<C: Dim>(&self, rhs: &[OMatrix<f64, D, C>]) -> Vec<OMatrix<f64, D, C>>
    where
        DefaultAllocator: Allocator<D, C>,
    {
        let mut x: Vec<OMatrix<f64, D, C>> = Vec::with_capacity(rhs.len());
        for (i, right) in rhs.iter().enumerate() {
            x.push(if i == 0 {
                &self.inverses[0] * right
            } else {
                &self.inverses[i] * (right - &self.lower[i] * &x[i - 1])
            });
        }
        for i in (0..rhs.len().saturating_sub(1)).rev() {
            let next = &self.upper[i] * &x[i + 1];
            x[i] -= next;
        }
        x
    }
}

/// A system factored once for solves with many right-hand sides ([`BlockTridiagonal::factor`]).
pub(crate) enum Factored<D: DimMin<D, Output = D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// The plain system.
    Plain(Elimination<D>),
    /// A cyclic system of one block row: `lower + diag + upper`.
    Single(LU<f64, D, D>),
    /// A cyclic system by bordering: `x[1..] = y - Z x[0]`, with `y` the plain solution of rows
    /// `1..` and `Z` that for the couplings of row 0 (`coupling`), and `x[0]` from the
    /// reduced first row.
    Bordered {
        rows: Elimination<D>,
        coupling: Vec<OMatrix<f64, D, D>>,
        first_upper: OMatrix<f64, D, D>,
        first_lower: OMatrix<f64, D, D>,
        reduced: LU<f64, D, D>,
    },
}

impl<D: DimMin<D, Output = D>> Factored<D>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// The solution for `rhs`, one vector per block row; `None` if a cyclic system's reduced
    /// first row is singular.
    pub fn solve(&self, rhs: &[OVector<f64, D>]) -> Option<Vec<OVector<f64, D>>> {
        match self {
            Factored::Plain(elimination) => Some(elimination.solve(rhs)),
            Factored::Single(lu) => Some(vec![lu.solve(&rhs[0])?]),
            Factored::Bordered {
                rows,
                coupling,
                first_upper,
                first_lower,
                reduced,
            } => {
                let n = rhs.len();
                let y = rows.solve(&rhs[1..]);
                let right = &rhs[0] - first_upper * &y[0] - first_lower * &y[n - 2];
                let x0 = reduced.solve(&right)?;
                let mut x = Vec::with_capacity(n);
                x.push(x0.clone());
                x.extend(y.iter().zip(coupling).map(|(yi, zi)| yi - zi * &x0));
                Some(x)
            }
        }
    }
}

impl<D: DimMin<D, Output = D>> BlockTridiagonal<D>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    /// An empty system with room for `n` block rows.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            lower: Vec::with_capacity(n),
            diag: Vec::with_capacity(n),
            upper: Vec::with_capacity(n),
        }
    }

    /// The number of block rows.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// The diagonal blocks of the plain system's inverse, in O(n) with one inversion per
    /// block: with the pivots `F_i` of the elimination from above, block `n - 1` is
    /// `F_{n-1}^-1` and block `i` is `F_i^-1 + F_i^-1 U_i X_{i+1} L_{i+1} F_i^-1` (the inverse
    /// of the Schur complement of the rows before `i`, whose first row is `F_i`). `None` if a
    /// pivot is singular.
    pub fn inverse_diagonal(&self) -> Option<Vec<OMatrix<f64, D, D>>> {
        let Elimination {
            lower,
            inverses: mut blocks,
            upper,
        } = Elimination::new(self, 0, false)?;
        for i in (0..blocks.len().saturating_sub(1)).rev() {
            let correction = &upper[i] * &blocks[i + 1] * (&lower[i + 1] * &blocks[i]);
            blocks[i] += correction;
        }
        Some(blocks)
    }

    /// The plain or `cyclic` system factored for [`Factored::solve`]; `None` if a pivot block
    /// is singular.
    pub fn factor(&self, cyclic: bool) -> Option<Factored<D>> {
        self.eliminate(cyclic, false)
    }

    /// Whether the symmetric part of the plain or `cyclic` system is positive definite. By
    /// Sylvester's law of inertia a symmetric block tridiagonal matrix is, exactly when every
    /// pivot of its block elimination is; a cyclic one when the rows from the second on are
    /// and so is their Schur complement, the reduced first row.
    pub fn is_positive_definite(&self, cyclic: bool) -> bool {
        let n = self.len();
        let symmetric = |a: &OMatrix<f64, D, D>, b: &OMatrix<f64, D, D>| (a + b.transpose()) * 0.5;
        let system = Self {
            lower: (0..n)
                .map(|i| symmetric(&self.lower[i], &self.upper[(i + n - 1) % n]))
                .collect(),
            diag: self.diag.iter().map(|d| symmetric(d, d)).collect(),
            upper: (0..n)
                .map(|i| symmetric(&self.upper[i], &self.lower[(i + 1) % n]))
                .collect(),
        };
        system.eliminate(cyclic, true).is_some()
    }

    /// [`Self::factor`]; if `definite`, `None` also where a pivot block, or a cyclic system's
    /// reduced first row, is not symmetric positive definite.
    fn eliminate(&self, cyclic: bool, definite: bool) -> Option<Factored<D>> {
        let n = self.len();
        let checked = |m: OMatrix<f64, D, D>| (!definite || is_definite(&m)).then_some(m);
        if !cyclic {
            return Some(Factored::Plain(Elimination::new(self, 0, definite)?));
        }
        if n == 1 {
            return Some(Factored::Single(
                checked(&self.lower[0] + &self.diag[0] + &self.upper[0])?.lu(),
            ));
        }
        let rows = Elimination::new(self, 1, definite)?;
        let (d, _) = self.diag[0].shape_generic();
        let mut coupling = vec![OMatrix::<f64, D, D>::zeros_generic(d, d); n - 1];
        coupling[0] += &self.lower[1];
        coupling[n - 2] += &self.upper[n - 1];
        let coupling = rows.solve(&coupling);
        let (first_upper, first_lower) = (self.upper[0].clone(), self.lower[0].clone());
        let reduced =
            checked(&self.diag[0] - &first_upper * &coupling[0] - &first_lower * &coupling[n - 2])?
                .lu();
        Some(Factored::Bordered {
            rows,
            coupling,
            first_upper,
            first_lower,
            reduced,
        })
    }
}

/// Whether the symmetric part of `m` is positive definite (has a Cholesky factor).
fn is_definite<D: Dim>(m: &OMatrix<f64, D, D>) -> bool
where
    DefaultAllocator: Allocator<D, D>,
{
    ((m + m.transpose()) * 0.5).cholesky().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, Dyn, Matrix3, Vector3};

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

    fn system(n: usize, d: usize) -> BlockTridiagonal<Dyn> {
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

    fn dense(s: &BlockTridiagonal<Dyn>, d: usize, cyclic: bool) -> DMatrix<f64> {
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
    fn inverse_diagonal_matches_the_dense_inverse() {
        for d in [1, 2, 3] {
            for n in 1..7 {
                let s = system(n, d);
                let inverse = dense(&s, d, false).try_inverse().unwrap();
                let blocks = s.inverse_diagonal().unwrap();
                for (i, block) in blocks.iter().enumerate() {
                    let expected = inverse.view((d * i, d * i), (d, d));
                    assert!((block - expected).amax() < 1e-12, "d {d} n {n} block {i}");
                }
            }
        }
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
                    let x = s.factor(cyclic).unwrap().solve(&b).unwrap();
                    let reference = dense(&s, d, cyclic).lu().solve(&flat).unwrap();
                    for (i, xi) in x.iter().enumerate() {
                        let err = (xi - reference.rows(d * i, d)).amax();
                        assert!(err < 1e-12, "d = {d}, n = {n}, cyclic = {cyclic}: {err}");
                    }
                    if d == 3 {
                        // The same system in fixed-size blocks.
                        let fixed = |m: &[DMatrix<f64>]| -> Vec<Matrix3<f64>> {
                            m.iter()
                                .map(|b| Matrix3::from_column_slice(b.as_slice()))
                                .collect()
                        };
                        let s3 = BlockTridiagonal {
                            lower: fixed(&s.lower),
                            diag: fixed(&s.diag),
                            upper: fixed(&s.upper),
                        };
                        let b3: Vec<Vector3<f64>> = b
                            .iter()
                            .map(|v| Vector3::from_column_slice(v.as_slice()))
                            .collect();
                        let x3 = s3.factor(cyclic).unwrap().solve(&b3).unwrap();
                        for (xi, yi) in x.iter().zip(&x3) {
                            assert!((xi - yi).amax() < 1e-12, "n = {n}, cyclic = {cyclic}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn positive_definiteness_matches_the_dense_eigenvalues() {
        // Symmetric systems shifted through the point where the smallest eigenvalue crosses
        // zero, and unsymmetric ones whose symmetric part is what is judged.
        let mut seen = [0, 0];
        for d in [1, 2, 3] {
            for n in 1..7 {
                for cyclic in [false, true] {
                    for shift in [-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 3.0] {
                        let s = system(n, d);
                        let m = dense(&s, d, cyclic);
                        let symmetric = (&m + m.transpose()) * 0.5;
                        let smallest = symmetric.symmetric_eigenvalues().min() - 4.0 + shift;
                        if smallest.abs() < 1e-9 {
                            continue;
                        }
                        let shifted = BlockTridiagonal {
                            lower: s.lower.clone(),
                            diag: s
                                .diag
                                .iter()
                                .map(|b| b + DMatrix::identity(d, d) * (shift - 4.0))
                                .collect(),
                            upper: s.upper.clone(),
                        };
                        let expected = smallest > 0.0;
                        seen[usize::from(expected)] += 1;
                        assert_eq!(
                            shifted.is_positive_definite(cyclic),
                            expected,
                            "d {d} n {n} cyclic {cyclic} shift {shift}: smallest {smallest}"
                        );
                    }
                }
            }
        }
        assert!(seen[0] > 20 && seen[1] > 20, "{seen:?}");
    }
}
