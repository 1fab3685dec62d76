//! The matrix kernels every network runs on: `axpy_rows` (a vector-matrix product),
//! `gemm_acc` (a batch of them) and `gemm_tn_acc` (a layer's weight gradient).
//!
//! Each output adds its products in order of the summed index, with a separate
//! multiply and add (no fused multiply-add), exactly as the plain triple loop does:
//! blocking only decides which outputs are computed together, never the order of an
//! output's sum. So every path — portable, AVX2, AVX-512 — gives the plain loop's
//! bits (`common/tests/kernels.rs` compares them on every shape the networks use);
//! only the vector width differs. The path is chosen once, at first use, from what
//! the CPU has. `tanh_in_place` is here too: the hidden layers' activation, in lanes.
//!
//! No output falls into a scalar loop because the matrix is narrow: when fewer than
//! 8 columns are left, 8 rows (or 8 weight-gradient rows) become the vector lanes
//! instead (4-5 GFLOP/s for a 32 -> 2 layer, bound by transposing the rows, against
//! ~0.7 measured in issue 13 for the scalar tail they replace; 25 for 32 x 32).

use crate::cpu::dispatched;
pub use crate::cpu::{Level, available_levels, level};

/// Vector lanes of a block (8 f64: one AVX-512 register, two AVX2 ones).
const L: usize = 8;

dispatched! {
    /// out += sum_k coeffs[k] * m[k, :], m having rows of length `width`: the axpy form
    /// of a vector-matrix product, summing over k in order.
    pub fn axpy_rows / axpy_rows_with(out: &mut [f64], coeffs: &[f64], m: &[f64], width: usize) => axpy_rows_portable
}

#[inline(always)]
fn axpy_rows_portable(out: &mut [f64], coeffs: &[f64], m: &[f64], width: usize) {
    // 32 outputs at a time stay in registers while k runs (4 AVX-512 or 8 AVX2
    // registers), instead of a load and a store of each output per k.
    const W: usize = 4 * L;
    let blocked = width / W * W;
    for c in (0..blocked).step_by(W) {
        let mut acc: [f64; W] = out[c..c + W].try_into().expect("a block");
        for (k, &coeff) in coeffs.iter().enumerate() {
            let row: &[f64; W] = m[k * width + c..k * width + c + W]
                .try_into()
                .expect("a block");
            for x in 0..W {
                acc[x] += coeff * row[x];
            }
        }
        out[c..c + W].copy_from_slice(&acc);
    }
    let out = &mut out[blocked..width];
    for (k, &coeff) in coeffs.iter().enumerate() {
        let row = &m[k * width + blocked..(k + 1) * width];
        for (o, &v) in out.iter_mut().zip(row) {
            *o += coeff * v;
        }
    }
}

dispatched! {
    /// out[r, :] += sum_k a[r, k] * m[k, :] for every row r of a (rows x kdim) and out
    /// (rows x width), summing over k in order.
    pub fn gemm_acc / gemm_acc_with(out: &mut [f64], a: &[f64], kdim: usize, m: &[f64], width: usize) => gemm_acc_portable
}

/// Rows per block of `gemm_acc`: 4 x 8 sums in registers. (8 rows under AVX-512 was
/// measured slower on the update's 128-row shards: 14 against 28 GFLOP/s.)
const ROWS_PER_BLOCK: usize = 4;

#[inline(always)]
fn gemm_acc_portable(out: &mut [f64], a: &[f64], kdim: usize, m: &[f64], width: usize) {
    const R: usize = ROWS_PER_BLOCK;
    if width == 0 {
        return;
    }
    let rows = out.len() / width;
    let full = width / L * L;
    let blocked = rows / R * R;
    for r in (0..blocked).step_by(R) {
        for c in (0..full).step_by(L) {
            gemm_block::<R>(out, a, kdim, m, width, r, c);
        }
    }
    let (head, rest) = out.split_at_mut(blocked * width);
    let a_head = &a[..blocked * kdim];
    match width - full {
        0 => {}
        1 => gemm_narrow::<1>(head, a_head, kdim, m, width, full),
        2 => gemm_narrow::<2>(head, a_head, kdim, m, width, full),
        3 => gemm_narrow::<3>(head, a_head, kdim, m, width, full),
        4 => gemm_narrow::<4>(head, a_head, kdim, m, width, full),
        5 => gemm_narrow::<5>(head, a_head, kdim, m, width, full),
        6 => gemm_narrow::<6>(head, a_head, kdim, m, width, full),
        _ => gemm_narrow::<7>(head, a_head, kdim, m, width, full),
    }
    // The last rows (fewer than a block; all of them when a GRU step has one to three
    // episodes running): one at a time, as `axpy_rows` with its 32 outputs in
    // registers, where a one-row block would wait on each sum's previous addition.
    for (r, row) in rest.chunks_exact_mut(width).enumerate() {
        let r = blocked + r;
        axpy_rows_portable(row, &a[r * kdim..(r + 1) * kdim], m, width);
    }
}

/// Rows r..r+R, columns c..c+8 of `gemm_acc` in registers while k runs.
#[inline(always)]
fn gemm_block<const R: usize>(
    out: &mut [f64],
    a: &[f64],
    kdim: usize,
    m: &[f64],
    width: usize,
    r: usize,
    c: usize,
) {
    let mut acc = [[0.0f64; L]; R];
    for (i, row) in acc.iter_mut().enumerate() {
        row.copy_from_slice(&out[(r + i) * width + c..(r + i) * width + c + L]);
    }
    let a = &a[r * kdim..(r + R) * kdim];
    for k in 0..kdim {
        let v: &[f64; L] = m[k * width + c..k * width + c + L]
            .try_into()
            .expect("a full block");
        for (i, row) in acc.iter_mut().enumerate() {
            let coeff = a[i * kdim + k];
            for j in 0..L {
                row[j] += coeff * v[j];
            }
        }
    }
    for (i, row) in acc.iter().enumerate() {
        out[(r + i) * width + c..(r + i) * width + c + L].copy_from_slice(row);
    }
}

/// at[k * 8 + i] = a[i * kdim + k] for the 8 rows of `a`: in 4 x 4 tiles, each row's
/// piece read whole, so the compiler can shuffle in registers instead of scattering
/// (an 8 x 8 tile needs every vector register and spills).
#[inline(always)]
fn transpose_rows(a: &[f64], kdim: usize, at: &mut [f64]) {
    const Q: usize = 4;
    let full = kdim / Q * Q;
    for kb in (0..full).step_by(Q) {
        for ib in (0..L).step_by(Q) {
            let mut tile = [[0.0f64; Q]; Q];
            for (i, row) in tile.iter_mut().enumerate() {
                row.copy_from_slice(&a[(ib + i) * kdim + kb..(ib + i) * kdim + kb + Q]);
            }
            for kk in 0..Q {
                let column: [f64; Q] = [tile[0][kk], tile[1][kk], tile[2][kk], tile[3][kk]];
                at[(kb + kk) * L + ib..(kb + kk) * L + ib + Q].copy_from_slice(&column);
            }
        }
    }
    for k in full..kdim {
        for i in 0..L {
            at[k * L + i] = a[i * kdim + k];
        }
    }
}

/// The register tile both narrow paths share: out[(first + i) * stride + c + t] +=
/// lanes[i] * tail[t] for each (lanes, tail) of `terms` in order, for the 8 lanes i
/// and the T < 8 columns t.
#[inline(always)]
fn lane_tile<'a, const T: usize>(
    out: &mut [f64],
    stride: usize,
    first: usize,
    c: usize,
    terms: impl Iterator<Item = (&'a [f64; L], &'a [f64; T])>,
) {
    let mut acc = [[0.0f64; L]; T];
    for (t, lanes) in acc.iter_mut().enumerate() {
        for (i, x) in lanes.iter_mut().enumerate() {
            *x = out[(first + i) * stride + c + t];
        }
    }
    for (coeffs, tail) in terms {
        for (lanes, &tv) in acc.iter_mut().zip(tail) {
            for i in 0..L {
                lanes[i] += coeffs[i] * tv;
            }
        }
    }
    for (t, lanes) in acc.iter().enumerate() {
        for (i, &x) in lanes.iter().enumerate() {
            out[(first + i) * stride + c + t] = x;
        }
    }
}

/// The last T < 8 columns of `gemm_acc`, from column `c`: 8 rows are the lanes (their
/// coefficients transposed into a small buffer), the T columns the registers.
#[inline(always)]
fn gemm_narrow<const T: usize>(
    out: &mut [f64],
    a: &[f64],
    kdim: usize,
    m: &[f64],
    width: usize,
    c: usize,
) {
    let rows = out.len() / width;
    // Only when there are lanes to fill (a GRU step with fewer than 8 episodes
    // running allocates nothing here).
    let mut at = if rows >= L {
        vec![0.0f64; kdim * L]
    } else {
        Vec::new()
    };
    let mut r = 0;
    while r + L <= rows {
        transpose_rows(&a[r * kdim..(r + L) * kdim], kdim, &mut at);
        let terms = (0..kdim).map(|k| {
            (
                at[k * L..(k + 1) * L].try_into().expect("a lane block"),
                m[k * width + c..k * width + c + T]
                    .try_into()
                    .expect("the tail"),
            )
        });
        lane_tile::<T>(out, width, r, c, terms);
        r += L;
    }
    for r in r..rows {
        for j in c..width {
            let mut x = out[r * width + j];
            for k in 0..kdim {
                x += a[r * kdim + k] * m[k * width + j];
            }
            out[r * width + j] = x;
        }
    }
}

dispatched! {
    /// out[j, :] += sum_r a[r, j] * b[r, :] (out: adim x bdim; a: rows x adim; b: rows x
    /// bdim), summing over r in order: the weight gradient of a layer.
    pub fn gemm_tn_acc / gemm_tn_acc_with(out: &mut [f64], a: &[f64], adim: usize, b: &[f64], bdim: usize) => gemm_tn_acc_portable
}

/// Rows of a and b taken per pass, so the blocks' inputs stay in the L1 cache.
const TN_ROWS: usize = 128;

#[inline(always)]
fn gemm_tn_acc_portable(out: &mut [f64], a: &[f64], adim: usize, b: &[f64], bdim: usize) {
    if adim == 0 || bdim == 0 {
        return;
    }
    let rows = a.len() / adim;
    let full = bdim / L * L;
    // Passes over rows in order: each output still sums r = 0, 1, ... in order.
    for r0 in (0..rows).step_by(TN_ROWS) {
        let r1 = (r0 + TN_ROWS).min(rows);
        for c in (0..full).step_by(L) {
            let mut j = 0;
            while j + 4 <= adim {
                tn_block::<4>(out, a, adim, b, bdim, (r0, r1), j, c);
                j += 4;
            }
            while j < adim {
                tn_block::<1>(out, a, adim, b, bdim, (r0, r1), j, c);
                j += 1;
            }
        }
        let rows = (r0, r1);
        match bdim - full {
            0 => {}
            1 => tn_narrow::<1>(out, a, adim, b, bdim, rows, full),
            2 => tn_narrow::<2>(out, a, adim, b, bdim, rows, full),
            3 => tn_narrow::<3>(out, a, adim, b, bdim, rows, full),
            4 => tn_narrow::<4>(out, a, adim, b, bdim, rows, full),
            5 => tn_narrow::<5>(out, a, adim, b, bdim, rows, full),
            6 => tn_narrow::<6>(out, a, adim, b, bdim, rows, full),
            _ => tn_narrow::<7>(out, a, adim, b, bdim, rows, full),
        }
    }
}

/// Outputs j..j+J, columns c..c+8 of `gemm_tn_acc` in registers over rows r0..r1.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn tn_block<const J: usize>(
    out: &mut [f64],
    a: &[f64],
    adim: usize,
    b: &[f64],
    bdim: usize,
    (r0, r1): (usize, usize),
    j: usize,
    c: usize,
) {
    let mut acc = [[0.0f64; L]; J];
    for (jj, row) in acc.iter_mut().enumerate() {
        row.copy_from_slice(&out[(j + jj) * bdim + c..(j + jj) * bdim + c + L]);
    }
    for r in r0..r1 {
        let v: &[f64; L] = b[r * bdim + c..r * bdim + c + L]
            .try_into()
            .expect("a full block");
        let ar = &a[r * adim + j..r * adim + j + J];
        for (row, &coeff) in acc.iter_mut().zip(ar) {
            for x in 0..L {
                row[x] += coeff * v[x];
            }
        }
    }
    for (jj, row) in acc.iter().enumerate() {
        out[(j + jj) * bdim + c..(j + jj) * bdim + c + L].copy_from_slice(row);
    }
}

/// The last T < 8 columns of `gemm_tn_acc`, from column `c`, over rows r0..r1: 8
/// outputs j (contiguous in a's rows) are the lanes, the T columns the registers.
#[inline(always)]
fn tn_narrow<const T: usize>(
    out: &mut [f64],
    a: &[f64],
    adim: usize,
    b: &[f64],
    bdim: usize,
    (r0, r1): (usize, usize),
    c: usize,
) {
    let mut j = 0;
    while j + L <= adim {
        let terms = (r0..r1).map(|r| {
            (
                a[r * adim + j..r * adim + j + L]
                    .try_into()
                    .expect("a lane block"),
                b[r * bdim + c..r * bdim + c + T]
                    .try_into()
                    .expect("the tail"),
            )
        });
        lane_tile::<T>(out, bdim, j, c, terms);
        j += L;
    }
    for j in j..adim {
        for cc in c..bdim {
            let mut x = out[j * bdim + cc];
            for r in r0..r1 {
                x += a[r * adim + j] * b[r * bdim + cc];
            }
            out[j * bdim + cc] = x;
        }
    }
}

dispatched! {
    /// x = tanh(x) for every element (`math::tanh_lanes`: `tanh_fast`'s bits), in
    /// vector lanes.
    pub fn tanh_in_place / tanh_in_place_with(xs: &mut [f64]) => tanh_in_place_portable
}

#[inline(always)]
fn tanh_in_place_portable(xs: &mut [f64]) {
    for x in xs.iter_mut() {
        *x = crate::math::tanh_lanes(*x);
    }
}

/// The transpose of a rows x cols row-major matrix.
pub fn transpose(m: &[f64], rows: usize, cols: usize) -> Vec<f64> {
    let mut t = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = m[r * cols + c];
        }
    }
    t
}

/// `count` copies of `row`, end to end: a bias for every row of a batch, which the
/// products above then add to.
pub fn repeat_rows(row: &[f64], count: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(count * row.len());
    for _ in 0..count {
        out.extend_from_slice(row);
    }
    out
}
