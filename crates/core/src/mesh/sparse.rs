//! A small compressed-sparse-row matrix, enough for mesh Laplacians.

use crate::{Error, Result};
use glam::Vec3;

/// A sparse `n_rows x n_cols` matrix in compressed sparse row form: the
/// entries of row `i` are `col_idx[row_ptr[i]..row_ptr[i + 1]]` (sorted,
/// unique) with their `values`.
#[derive(Clone, Debug, PartialEq)]
pub struct CsrMatrix {
    n_rows: usize,
    n_cols: usize,
    row_ptr: Vec<usize>,
    col_idx: Vec<u32>,
    values: Vec<f32>,
}

impl CsrMatrix {
    /// Builds a matrix from `(row, col, value)` triplets; duplicates are
    /// summed. Errors on an index out of range or a non-finite value.
    pub fn from_triplets(
        n_rows: usize,
        n_cols: usize,
        triplets: impl IntoIterator<Item = (u32, u32, f32)>,
    ) -> Result<Self> {
        let mut t: Vec<(u32, u32, f32)> = triplets.into_iter().collect();
        if let Some(&(r, c, v)) = t
            .iter()
            .find(|(r, c, v)| *r as usize >= n_rows || *c as usize >= n_cols || !v.is_finite())
        {
            return Err(Error::invalid(format!(
                "sparse matrix {n_rows}x{n_cols}: bad entry ({r}, {c}) = {v}"
            )));
        }
        t.sort_unstable_by_key(|&(r, c, _)| (r, c));
        let mut row_ptr = vec![0usize; n_rows + 1];
        let mut col_idx = Vec::with_capacity(t.len());
        let mut values: Vec<f32> = Vec::with_capacity(t.len());
        let mut last: Option<(u32, u32)> = None;
        for (r, c, v) in t {
            if last == Some((r, c)) {
                *values.last_mut().expect("an entry was pushed") += v;
            } else {
                col_idx.push(c);
                values.push(v);
                row_ptr[r as usize + 1] += 1;
                last = Some((r, c));
            }
        }
        for i in 0..n_rows {
            row_ptr[i + 1] += row_ptr[i];
        }
        Ok(CsrMatrix {
            n_rows,
            n_cols,
            row_ptr,
            col_idx,
            values,
        })
    }

    /// Number of rows.
    pub fn n_rows(&self) -> usize {
        self.n_rows
    }

    /// Number of columns.
    pub fn n_cols(&self) -> usize {
        self.n_cols
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// Row offsets (`n_rows + 1` of them), for exporting to other libraries.
    pub fn row_ptr(&self) -> &[usize] {
        &self.row_ptr
    }

    /// Column index of each stored entry.
    pub fn col_idx(&self) -> &[u32] {
        &self.col_idx
    }

    /// Value of each stored entry.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The stored entries of row `i` as `(col, value)`.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f32)> + '_ {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        self.col_idx[r.clone()]
            .iter()
            .zip(&self.values[r])
            .map(|(&c, &v)| (c as usize, v))
    }

    /// Entry `(i, j)` (zero when not stored).
    pub fn get(&self, i: usize, j: usize) -> f32 {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        match self.col_idx[r.clone()].binary_search(&(j as u32)) {
            Ok(k) => self.values[r.start + k],
            Err(_) => 0.0,
        }
    }

    /// `A x` for a vector of 3-vectors (each coordinate independently).
    /// Panics when `x.len() != n_cols`.
    pub fn mul_vec3(&self, x: &[Vec3]) -> Vec<Vec3> {
        assert_eq!(x.len(), self.n_cols, "CsrMatrix::mul_vec3: length");
        (0..self.n_rows)
            .map(|i| self.row(i).fold(Vec3::ZERO, |acc, (j, v)| acc + v * x[j]))
            .collect()
    }

    /// `A x` for a scalar vector. Panics when `x.len() != n_cols`.
    pub fn mul_vec(&self, x: &[f32]) -> Vec<f32> {
        assert_eq!(x.len(), self.n_cols, "CsrMatrix::mul_vec: length");
        (0..self.n_rows)
            .map(|i| self.row(i).map(|(j, v)| v * x[j]).sum())
            .collect()
    }

    /// The sum of each row.
    pub fn row_sums(&self) -> Vec<f32> {
        (0..self.n_rows)
            .map(|i| self.row(i).map(|(_, v)| v).sum())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplets_sum_and_multiply() {
        let a =
            CsrMatrix::from_triplets(2, 3, [(1, 2, 1.0), (0, 0, 2.0), (1, 2, 0.5), (1, 0, -1.0)])
                .unwrap();
        assert_eq!(a.nnz(), 3);
        assert_eq!(a.get(1, 2), 1.5);
        assert_eq!(a.get(0, 1), 0.0);
        assert_eq!(a.mul_vec(&[1.0, 10.0, 2.0]), vec![2.0, 2.0]);
        let y = a.mul_vec3(&[Vec3::X, Vec3::Y, Vec3::Z]);
        assert_eq!(y, vec![2.0 * Vec3::X, Vec3::new(-1.0, 0.0, 1.5)]);
        assert_eq!(a.row_sums(), vec![2.0, 0.5]);
        assert!(CsrMatrix::from_triplets(2, 2, [(2, 0, 1.0)]).is_err());
        assert!(CsrMatrix::from_triplets(2, 2, [(0, 0, f32::NAN)]).is_err());
    }
}
