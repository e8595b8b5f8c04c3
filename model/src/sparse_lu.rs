//! `α I - J` factorised for the linearly implicit solver: a fill-reducing order, threshold
//! pivoting, sparse factors. The guidance system's Jacobian is 6 % full (797 of 116²) and its
//! factors in this order about 10 %, so a solve costs ~1.5 k multiply-adds instead of 13.5 k.

/// An elimination order for `α I - J` that keeps its factors sparse: greedy minimum degree on
/// the Jacobian's symmetric pattern (ties to the lower index, so the order is deterministic).
pub(crate) fn fill_reducing_order(jac: &[f64], n: usize) -> Vec<usize> {
    assert!(n <= 128, "the pattern is kept as one u128 a row");
    let mut adj = vec![0u128; n];
    for c in 0..n {
        for r in 0..n {
            if r != c && jac[c * n + r] != 0.0 {
                adj[r] |= 1 << c;
                adj[c] |= 1 << r;
            }
        }
    }
    let mut left: u128 = if n == 128 {
        u128::MAX
    } else {
        (1u128 << n) - 1
    };
    let mut order = Vec::with_capacity(n);
    while left != 0 {
        let mut best = usize::MAX;
        let mut best_deg = u32::MAX;
        let mut m = left;
        while m != 0 {
            let i = m.trailing_zeros() as usize;
            m &= m - 1;
            let d = (adj[i] & left).count_ones();
            if d < best_deg {
                best_deg = d;
                best = i;
            }
        }
        let nb = adj[best] & left & !(1 << best);
        let mut m = nb;
        while m != 0 {
            let i = m.trailing_zeros() as usize;
            m &= m - 1;
            adj[i] |= nb & !(1 << i);
        }
        left &= !(1 << best);
        order.push(best);
    }
    order
}

/// `α I - J` factorised by Gaussian elimination in a fill-reducing order with threshold
/// partial pivoting (the diagonal kept while within 10x of the column's largest), its factors
/// kept sparse: a solve costs their non-zeros, not n².
pub(crate) struct Factorised {
    n: usize,
    /// `rows[k]`: the original row (and unknown) eliminated k-th, rows pivoted included.
    rows: Vec<usize>,
    cols: Vec<usize>,
    /// L below the diagonal, by column: (row, multiplier), in pivot order.
    l: Vec<(u32, f64)>,
    l_start: Vec<usize>,
    /// U above the diagonal, by column: (row, value); its diagonal apart.
    u: Vec<(u32, f64)>,
    u_start: Vec<usize>,
    diag: Vec<f64>,
}

impl Factorised {
    pub(crate) fn new(jac: &[f64], n: usize, alpha: f64, order: &[usize]) -> Self {
        // Dense column-major work matrix in the elimination order; rows swapped as pivoted.
        let mut a = vec![0.0; n * n];
        for (cj, &c) in order.iter().enumerate() {
            for (ri, &r) in order.iter().enumerate() {
                a[cj * n + ri] = -jac[c * n + r] + if r == c { alpha } else { 0.0 };
            }
        }
        let mut perm: Vec<usize> = (0..n).collect();
        for k in 0..n {
            let col = &a[k * n..(k + 1) * n];
            let mut p = k;
            for r in k + 1..n {
                if col[r].abs() > col[p].abs() {
                    p = r;
                }
            }
            if col[k].abs() >= 0.1 * col[p].abs() {
                p = k;
            }
            if p != k {
                perm.swap(k, p);
                for c in 0..n {
                    a.swap(c * n + k, c * n + p);
                }
            }
            let inv = 1.0 / a[k * n + k];
            let mut below = 0u128;
            for r in k + 1..n {
                if a[k * n + r] != 0.0 {
                    a[k * n + r] *= inv;
                    below |= 1 << r;
                }
            }
            if below == 0 {
                continue;
            }
            let (left, right) = a.split_at_mut((k + 1) * n);
            let lk = &left[k * n..];
            for c in 0..n - k - 1 {
                let colj = &mut right[c * n..(c + 1) * n];
                let ukj = colj[k];
                if ukj != 0.0 {
                    let mut m = below;
                    while m != 0 {
                        let r = m.trailing_zeros() as usize;
                        m &= m - 1;
                        colj[r] -= lk[r] * ukj;
                    }
                }
            }
        }
        let (mut l, mut l_start, mut u, mut u_start) = (vec![], vec![0], vec![], vec![0]);
        let mut diag = vec![0.0; n];
        for c in 0..n {
            for r in 0..n {
                let v = a[c * n + r];
                if v == 0.0 {
                    continue;
                }
                match r.cmp(&c) {
                    std::cmp::Ordering::Less => u.push((r as u32, v)),
                    std::cmp::Ordering::Equal => diag[c] = v,
                    std::cmp::Ordering::Greater => l.push((r as u32, v)),
                }
            }
            l_start.push(l.len());
            u_start.push(u.len());
        }
        Factorised {
            n,
            rows: perm.iter().map(|&k| order[k]).collect(),
            cols: order.to_vec(),
            l,
            l_start,
            u,
            u_start,
            diag,
        }
    }

    /// x = (α I - J)⁻¹ b, with `z` as scratch.
    pub(crate) fn solve(&self, b: &[f64], z: &mut [f64], x: &mut [f64]) {
        let n = self.n;
        let z = &mut z[..n];
        for k in 0..n {
            z[k] = b[self.rows[k]];
        }
        for c in 0..n {
            let zc = z[c];
            if zc != 0.0 {
                for &(r, v) in &self.l[self.l_start[c]..self.l_start[c + 1]] {
                    // SAFETY: every row index of the factors is below n (`new` keeps only
                    // entries of the n x n work matrix), and z is n long.
                    unsafe { *z.get_unchecked_mut(r as usize) -= v * zc };
                }
            }
        }
        for c in (0..n).rev() {
            let zc = z[c] / self.diag[c];
            z[c] = zc;
            if zc != 0.0 {
                for &(r, v) in &self.u[self.u_start[c]..self.u_start[c + 1]] {
                    // SAFETY: as above.
                    unsafe { *z.get_unchecked_mut(r as usize) -= v * zc };
                }
            }
        }
        for k in 0..n {
            x[self.cols[k]] = z[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic sparse matrix: a diagonal that is zero in places (so rows must be
    /// pivoted), a band and scattered entries.
    fn sparse_jacobian(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut jac = vec![0.0; n * n];
        for c in 0..n {
            for r in 0..n {
                let band = r.abs_diff(c) == 1 || (r + c) % 11 == 0;
                if (r == c && c % 3 != 0) || band || next() < 0.03 {
                    jac[c * n + r] = (next() - 0.5) * 1e4;
                }
            }
        }
        jac
    }

    #[test]
    fn solves_agree_with_a_dense_solve_whatever_the_order() {
        for (n, seed, alpha) in [(5, 1, 1.0), (40, 7, 30.0), (116, 11, 460.0), (128, 3, 0.0)] {
            let jac = sparse_jacobian(n, seed);
            let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
            for c in 0..n {
                for r in 0..n {
                    m[(r, c)] = -jac[c * n + r] + if r == c { alpha } else { 0.0 };
                }
            }
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let want = m
                .clone()
                .lu()
                .solve(&nalgebra::DVector::from_vec(b.clone()))
                .unwrap();
            let fill = fill_reducing_order(&jac, n);
            let natural: Vec<usize> = (0..n).collect();
            for order in [fill, natural] {
                let f = Factorised::new(&jac, n, alpha, &order);
                let (mut z, mut x) = (vec![0.0; n], vec![0.0; n]);
                f.solve(&b, &mut z, &mut x);
                // Against the residual, which the pivoting bounds: |M x - b| ≤ 1e-9 |M| |x|.
                let scale = m.amax() * want.amax();
                let resid = (&m * nalgebra::DVector::from_vec(x.clone())
                    - nalgebra::DVector::from_vec(b.clone()))
                .amax();
                assert!(resid < 1e-9 * scale, "n {n}: residual {resid} of {scale}");
                let diff = x
                    .iter()
                    .zip(want.iter())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    diff < 1e-6 * want.amax(),
                    "n {n}: differs from the dense solve by {diff}"
                );
            }
        }
    }

    #[test]
    fn minimum_degree_eliminates_an_arrow_matrix_without_fill() {
        // Node 0 is joined to every other, the others only to it: eliminated first it would
        // fill the whole matrix; minimum degree leaves it to the last two (with one leaf left,
        // both have degree 1) and nothing fills.
        let n = 9;
        let mut jac = vec![0.0; n * n];
        for i in 1..n {
            jac[i] = 1.0; // column 0, row i
            jac[i * n] = 2.0; // column i, row 0
            jac[i * n + i] = -3.0;
        }
        let order = fill_reducing_order(&jac, n);
        assert!(!order[..n - 2].contains(&0), "{order:?}");
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..n).collect::<Vec<_>>(), "a permutation");
        let f = Factorised::new(&jac, n, 10.0, &order);
        // Strictly lower and upper entries: the arrow's 2(n-1) and none more.
        assert_eq!(f.l.len() + f.u.len(), 2 * (n - 1));
    }
}
