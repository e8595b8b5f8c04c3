//! The weighted normal equations `J'WJ`, `J'Wr` of a calibration's tall Jacobian (tens of
//! thousands of rows, a few dozen columns), in one pass over the rows by blocks: each IRLS
//! iteration forms them anew, and nalgebra's `tr_mul` (a dot product per entry, each over the
//! whole column) read the matrix p times from memory where this reads it once.

use nalgebra::{DMatrix, DVector};

/// Rows per block (a multiple of 4): a block's columns, p x 64 f64, stay in the first-level
/// cache.
const BLOCK: usize = 64;

/// `(J' W J, J' W r)` for the diagonal weights `w` (one per row).
///
/// The triangle's rows (entries `(a, b)`, `b >= a`) are split in two halves of equal work,
/// each summed on a core of its own: every entry is still summed by the same lanes in the same
/// order, so the bits do not depend on the split (an IRLS step forms these tens of times while
/// the other core waits for the next simulation).
pub(super) fn weighted_normal(
    jac: &DMatrix<f64>,
    w: &[f64],
    r: &[f64],
) -> (DMatrix<f64>, DVector<f64>) {
    assert!(
        w.len() == jac.nrows() && r.len() == jac.nrows(),
        "a weight and a residual per row"
    );
    let p = jac.ncols();
    let split = half_of_the_triangle(p);
    let (upper, lower) = if jac.nrows() * p * p >= PARALLEL_WORK {
        rayon::join(
            || triangle_rows(jac, w, r, 0..split),
            || triangle_rows(jac, w, r, split..p),
        )
    } else {
        (
            triangle_rows(jac, w, r, 0..split),
            triangle_rows(jac, w, r, split..p),
        )
    };
    assemble(p, [upper, lower])
}

/// Below this many products (rows x columns^2) a second thread costs more than it saves.
const PARALLEL_WORK: usize = 1 << 20;

/// The first row of the triangle's second half: rows `a` hold `p - a` entries each.
fn half_of_the_triangle(p: usize) -> usize {
    let total = p * (p + 1) / 2;
    let mut done = 0;
    for a in 0..p {
        if 2 * done >= total {
            return a;
        }
        done += p - a;
    }
    p
}

/// The sums of the triangle's rows `rows`: each entry's `(J'WJ)_ab` (and `(J'Wr)_a`), in the
/// layout of [`assemble`].
type Partial = (std::ops::Range<usize>, Vec<f64>, Vec<f64>);

fn triangle_rows(
    jac: &DMatrix<f64>,
    w: &[f64],
    r: &[f64],
    rows: std::ops::Range<usize>,
) -> Partial {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { triangle_rows_avx2(jac, w, r, rows) };
    }
    triangle_rows_portable(jac, w, r, rows)
}

/// The entries of `parts` (each a range of the triangle's rows) in one symmetric matrix.
fn assemble(p: usize, parts: [Partial; 2]) -> (DMatrix<f64>, DVector<f64>) {
    let mut jtj = DMatrix::<f64>::zeros(p, p);
    let mut jtr = DVector::<f64>::zeros(p);
    for (rows, tri, rhs) in parts {
        for a in rows.clone() {
            jtr[a] = rhs[a - rows.start];
            for b in a..p {
                let v = tri[(a - rows.start) * p + b];
                jtj[(a, b)] = v;
                jtj[(b, a)] = v;
            }
        }
    }
    (jtj, jtr)
}

/// The same code compiled for AVX2: four lanes a register instead of two. No FMA, and every
/// sum in a fixed order: both builds give the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn triangle_rows_avx2(
    jac: &DMatrix<f64>,
    w: &[f64],
    r: &[f64],
    rows: std::ops::Range<usize>,
) -> Partial {
    triangle_rows_portable(jac, w, r, rows)
}

#[inline(always)]
fn triangle_rows_portable(
    jac: &DMatrix<f64>,
    w: &[f64],
    r: &[f64],
    rows: std::ops::Range<usize>,
) -> Partial {
    let (n, p) = jac.shape();
    let data = jac.as_slice();
    let (first, m) = (rows.start, rows.len());
    // Four running sums (lanes) per entry of the triangle's rows and of `J'Wr`, kept across
    // blocks and added in a fixed order at the end; a row block's columns stay in L1 while
    // four entries of a row of the triangle are summed at once (each weighted value read once
    // for four products).
    let mut acc = vec![[0.0f64; 4]; m * p];
    let mut acc_r = vec![[0.0f64; 4]; m];
    let mut weighted = vec![0.0; BLOCK * m];
    let whole = n / 4 * 4;
    for r0 in (0..whole).step_by(BLOCK) {
        let len = BLOCK.min(whole - r0);
        let (wb, rb) = (&w[r0..r0 + len], &r[r0..r0 + len]);
        for a in rows.clone() {
            let col = &data[a * n + r0..a * n + r0 + len];
            let at = (a - first) * BLOCK;
            let dst = &mut weighted[at..at + len];
            for ((d, c), wi) in dst.iter_mut().zip(col).zip(wb) {
                *d = c * wi;
            }
        }
        let col = |b: usize| &data[b * n + r0..b * n + r0 + len];
        for a in rows.clone() {
            let (i, at) = (a - first, (a - first) * BLOCK);
            let wa = &weighted[at..at + len];
            lanes1(&mut acc_r[i], wa, rb);
            let mut b = a;
            while b + 4 <= p {
                let mut s = [
                    acc[i * p + b],
                    acc[i * p + b + 1],
                    acc[i * p + b + 2],
                    acc[i * p + b + 3],
                ];
                lanes4(&mut s, wa, [col(b), col(b + 1), col(b + 2), col(b + 3)]);
                acc[i * p + b..i * p + b + 4].copy_from_slice(&s);
                b += 4;
            }
            for b in b..p {
                lanes1(&mut acc[i * p + b], wa, col(b));
            }
        }
    }
    let sum = |l: &[f64; 4]| (l[0] + l[1]) + (l[2] + l[3]);
    let mut tri = vec![0.0; m * p];
    let mut rhs = vec![0.0; m];
    for a in rows.clone() {
        let i = a - first;
        // The last rows, fewer than four, one at a time.
        let tail = |b: &[f64]| -> f64 { (whole..n).map(|k| data[a * n + k] * w[k] * b[k]).sum() };
        rhs[i] = sum(&acc_r[i]) + tail(r);
        for b in a..p {
            tri[i * p + b] = sum(&acc[i * p + b]) + tail(&data[b * n..(b + 1) * n]);
        }
    }
    (rows, tri, rhs)
}

/// `s[l] += x[k] y[k]` over the rows `k = l mod 4`.
#[inline(always)]
fn lanes1(s: &mut [f64; 4], x: &[f64], y: &[f64]) {
    for (a, b) in x.chunks_exact(4).zip(y.chunks_exact(4)) {
        for l in 0..4 {
            s[l] += a[l] * b[l];
        }
    }
}

/// [`lanes1`] for four columns at once, each weighted value read once.
#[inline(always)]
fn lanes4(s: &mut [[f64; 4]; 4], x: &[f64], ys: [&[f64]; 4]) {
    let len = x.len();
    let [y0, y1, y2, y3] = ys.map(|y| &y[..len]);
    for k in (0..len).step_by(4) {
        let xa = &x[k..k + 4];
        let (b0, b1, b2, b3) = (&y0[k..k + 4], &y1[k..k + 4], &y2[k..k + 4], &y3[k..k + 4]);
        for l in 0..4 {
            s[0][l] += xa[l] * b0[l];
            s[1][l] += xa[l] * b1[l];
            s[2][l] += xa[l] * b2[l];
            s[3][l] += xa[l] * b3[l];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blocked_normal_equations_are_the_textbook_ones() {
        // Sizes off every block and lane boundary, weights of all kinds (0, Huber's, 1).
        for (n, p) in [(1, 1), (3, 2), (255, 3), (257, 5), (1031, 7), (40_000, 9)] {
            let jac = DMatrix::from_fn(n, p, |i, j| {
                ((i * 7 + j * 13) % 17) as f64 - 8.0 + 0.1 * j as f64
            });
            let w: Vec<f64> = (0..n).map(|i| [1.0, 0.0, 0.37, 1.0][i % 4]).collect();
            let r: Vec<f64> = (0..n).map(|i| ((i * 5) % 11) as f64 * 0.3 - 1.5).collect();
            let (jtj, jtr) = weighted_normal(&jac, &w, &r);
            // W J by rows (a dense n x n diagonal would not fit at 40,000 rows).
            let wj = DMatrix::from_fn(n, p, |i, j| w[i] * jac[(i, j)]);
            let want_jtj = jac.transpose() * &wj;
            let want_jtr = wj.transpose() * DVector::from_column_slice(&r);
            let scale = want_jtj.amax().max(1.0);
            assert!((&jtj - &want_jtj).amax() <= 1e-12 * scale, "{n}x{p}");
            assert!(
                (&jtr - &want_jtr).amax() <= 1e-12 * want_jtr.amax().max(1.0),
                "{n}x{p}"
            );
            assert_eq!(jtj, jtj.transpose(), "symmetric");
            // The AVX2 build (where this CPU runs it) and the portable one, the triangle split
            // anywhere (or not at all): the same bits.
            let bits = |m: &[f64]| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for split in 0..=p {
                let (pj, pr) = assemble(
                    p,
                    [
                        triangle_rows_portable(&jac, &w, &r, 0..split),
                        triangle_rows_portable(&jac, &w, &r, split..p),
                    ],
                );
                assert_eq!(
                    bits(pj.as_slice()),
                    bits(jtj.as_slice()),
                    "{n}x{p} at {split}"
                );
                assert_eq!(
                    bits(pr.as_slice()),
                    bits(jtr.as_slice()),
                    "{n}x{p} at {split}"
                );
            }
        }
    }
}
