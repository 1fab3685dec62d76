//! A fully connected tanh network over a batch of rows: forward, forward-mode (JVP)
//! and reverse-mode (VJP) derivatives. The trunk of the MLP policies.
//!
//! Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`; tanh on every hidden layer, the
//! last one linear. Parameters of layer l: W_l (out x in, row-major) then b_l.
//! Inner loops are axpy-shaped (independent lanes) so they vectorise without
//! reassociating any sum: results do not depend on the CPU.

use crate::math::tanh_fast as tanh;
use crate::seed::{self, stream};

/// Shapes and parameter offsets of a dense network.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub sizes: Vec<usize>,
    offsets: Vec<usize>,
}

/// Activations of every layer for a batch (input excluded): `acts[l]` is
/// rows x sizes[l + 1]; the last is the output.
pub type Activations = Vec<Vec<f64>>;

impl Dense {
    pub fn new(sizes: &[usize]) -> Self {
        let mut offsets = vec![0];
        for w in sizes.windows(2) {
            offsets.push(offsets.last().unwrap() + w[0] * w[1] + w[1]);
        }
        Dense {
            sizes: sizes.to_vec(),
            offsets,
        }
    }

    pub fn parameter_count(&self) -> usize {
        *self.offsets.last().unwrap()
    }

    pub fn output_size(&self) -> usize {
        *self.sizes.last().unwrap()
    }

    fn layer<'a>(&self, params: &'a [f64], l: usize) -> (&'a [f64], &'a [f64]) {
        let (i, o) = (self.sizes[l], self.sizes[l + 1]);
        let p = &params[self.offsets[l]..self.offsets[l + 1]];
        (&p[..i * o], &p[i * o..])
    }

    /// Glorot-uniform weights and zero biases, drawn from `seed`.
    pub fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        let mut rng = seed::rng(seed::derive(seed, &[stream::TRAINING]));
        let mut p = vec![0.0; self.parameter_count()];
        for l in 0..self.sizes.len() - 1 {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let bound = (6.0 / (i + o) as f64).sqrt();
            for w in &mut p[self.offsets[l]..self.offsets[l] + i * o] {
                *w = seed::uniform(&mut rng, -bound, bound);
            }
        }
        p
    }

    /// Outputs for `rows` inputs (row-major) and the activations for derivatives.
    pub fn forward(&self, params: &[f64], input: &[f64], rows: usize) -> Activations {
        let mut acts: Activations = Vec::with_capacity(self.sizes.len() - 1);
        for l in 0..self.sizes.len() - 1 {
            let x = if l == 0 { input } else { &acts[l - 1] };
            let mut z = affine(params, self, l, x, rows);
            if l + 2 < self.sizes.len() {
                z.iter_mut().for_each(|v| *v = tanh(*v));
            }
            acts.push(z);
        }
        acts
    }

    /// One row's output (the single-step act of a policy).
    pub fn forward_one(&self, params: &[f64], input: &[f64]) -> Vec<f64> {
        self.forward(params, input, 1).pop().unwrap()
    }

    /// d(output) along the parameter direction `dp` (and, if given, the input
    /// direction `dx`, for networks that feed this one).
    pub fn jvp(
        &self,
        params: &[f64],
        input: &[f64],
        rows: usize,
        acts: &[Vec<f64>],
        dp: &[f64],
        dx: Option<&[f64]>,
    ) -> Vec<f64> {
        let mut d: Option<Vec<f64>> = dx.map(<[f64]>::to_vec);
        for l in 0..self.sizes.len() - 1 {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let x = if l == 0 { input } else { &acts[l - 1] };
            let (dw, db) = self.layer(dp, l);
            // dz = x dW' + db + dx W'
            let mut dz = Vec::with_capacity(rows * o);
            for _ in 0..rows {
                dz.extend_from_slice(db);
            }
            gemm_acc(&mut dz, &x[..rows * i], i, &transpose(dw, o, i), o);
            if let Some(dx) = &d {
                let (w, _) = self.layer(params, l);
                gemm_acc(&mut dz, dx, i, &transpose(w, o, i), o);
            }
            if l + 2 < self.sizes.len() {
                let h = &acts[l];
                for (dzv, hv) in dz.iter_mut().zip(h) {
                    *dzv *= 1.0 - hv * hv;
                }
            }
            d = Some(dz);
        }
        d.unwrap()
    }

    /// Gradient of sum(g . output) with respect to the parameters, added into `grad`.
    pub fn vjp(
        &self,
        params: &[f64],
        input: &[f64],
        rows: usize,
        acts: &[Vec<f64>],
        g: &[f64],
        grad: &mut [f64],
    ) {
        let mut gz = g.to_vec();
        for l in (0..self.sizes.len() - 1).rev() {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            if l + 2 < self.sizes.len() {
                let h = &acts[l];
                for (gv, hv) in gz.iter_mut().zip(h) {
                    *gv *= 1.0 - hv * hv;
                }
            }
            let x = if l == 0 { input } else { &acts[l - 1] };
            {
                let (gw, gb) = grad[self.offsets[l]..self.offsets[l + 1]].split_at_mut(i * o);
                gemm_tn_acc(gw, &gz, o, &x[..rows * i], i);
                for gzr in gz.chunks_exact(o) {
                    for (b, &gj) in gb.iter_mut().zip(gzr) {
                        *b += gj;
                    }
                }
            }
            if l == 0 {
                // The input's gradient is not needed.
                return;
            }
            // gx = gz W
            let (w, _) = self.layer(params, l);
            let mut gx = vec![0.0; rows * i];
            gemm_acc(&mut gx, &gz, o, w, i);
            gz = gx;
        }
    }
}

/// z = x W' + b for layer `l`.
fn affine(params: &[f64], net: &Dense, l: usize, x: &[f64], rows: usize) -> Vec<f64> {
    let (i, o) = (net.sizes[l], net.sizes[l + 1]);
    let (w, b) = net.layer(params, l);
    let wt = transpose(w, o, i);
    let mut z = Vec::with_capacity(rows * o);
    for _ in 0..rows {
        z.extend_from_slice(b);
    }
    gemm_acc(&mut z, &x[..rows * i], i, &wt, o);
    z
}

/// `pub fn $name(args)` that runs `$portable` compiled for AVX2 when the CPU has it,
/// else as it is: the same code either way (no fused multiply-add), so the same bits
/// on every host; only the vector width differs. The one place that dispatches.
macro_rules! with_avx2 {
    ($(#[$meta:meta])* pub fn $name:ident($($arg:ident: $ty:ty),*) => $portable:ident) => {
        $(#[$meta])*
        #[inline]
        pub fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $portable($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    unsafe { avx2($($arg),*) };
                    return;
                }
            }
            $portable($($arg),*)
        }
    };
}

with_avx2! {
    /// out += sum_k coeffs[k] * m[k, :], m having rows of length `width`: the axpy form
    /// of a vector-matrix product, summing over k in order. On x86-64 CPUs with AVX2 the
    /// same loop runs 4 lanes wide; there is no fused multiply-add either way, so the
    /// bits are the same on every host (checked by a test).
    pub fn axpy_rows(out: &mut [f64], coeffs: &[f64], m: &[f64], width: usize) => axpy_rows_portable
}

#[inline(always)]
pub fn axpy_rows_portable(out: &mut [f64], coeffs: &[f64], m: &[f64], width: usize) {
    let out = &mut out[..width];
    for (k, &c) in coeffs.iter().enumerate() {
        let row = &m[k * width..(k + 1) * width];
        for (o, &v) in out.iter_mut().zip(row) {
            *o += c * v;
        }
    }
}

with_avx2! {
    /// out[r, :] += sum_k a[r, k] * m[k, :] for every row r of a (rows x kdim) and out
    /// (rows x width): `axpy_rows` for a whole batch, in 4 x 8 register blocks. Every
    /// output still sums over k in order, so the bits equal the row-by-row loop's.
    pub fn gemm_acc(out: &mut [f64], a: &[f64], kdim: usize, m: &[f64], width: usize) => gemm_acc_portable
}

#[inline(always)]
pub fn gemm_acc_portable(out: &mut [f64], a: &[f64], kdim: usize, m: &[f64], width: usize) {
    const R: usize = 4;
    const C: usize = 8;
    let rows = out.len() / width.max(1);
    let full_cols = width / C * C;
    let mut r = 0;
    while r + R <= rows {
        let ar = &a[r * kdim..(r + R) * kdim];
        // A 4 x 8 block of outputs lives in registers while k runs: each output still
        // adds a[r, k] m[k, c] for k = 0, 1, ... in order.
        let mut c = 0;
        while c < full_cols {
            let mut acc = [[0.0f64; C]; R];
            for (i, row) in acc.iter_mut().enumerate() {
                row.copy_from_slice(&out[(r + i) * width + c..(r + i) * width + c + C]);
            }
            for k in 0..kdim {
                let v: &[f64; C] = m[k * width + c..k * width + c + C]
                    .try_into()
                    .expect("a full chunk");
                for (i, row) in acc.iter_mut().enumerate() {
                    let coeff = ar[i * kdim + k];
                    for j in 0..C {
                        row[j] += coeff * v[j];
                    }
                }
            }
            for (i, row) in acc.iter().enumerate() {
                out[(r + i) * width + c..(r + i) * width + c + C].copy_from_slice(row);
            }
            c += C;
        }
        if full_cols < width {
            for i in 0..R {
                let o = &mut out[(r + i) * width + full_cols..(r + i + 1) * width];
                for k in 0..kdim {
                    let coeff = ar[i * kdim + k];
                    for (x, &v) in o.iter_mut().zip(&m[k * width + full_cols..(k + 1) * width]) {
                        *x += coeff * v;
                    }
                }
            }
        }
        r += R;
    }
    while r < rows {
        axpy_rows_portable(
            &mut out[r * width..(r + 1) * width],
            &a[r * kdim..(r + 1) * kdim],
            m,
            width,
        );
        r += 1;
    }
}

with_avx2! {
    /// out[j, :] += sum_r a[r, j] * b[r, :] (out: adim x bdim; a: rows x adim; b: rows x
    /// bdim), summing over r in order: the weight gradient of a layer.
    pub fn gemm_tn_acc(out: &mut [f64], a: &[f64], adim: usize, b: &[f64], bdim: usize) => gemm_tn_acc_portable
}

#[inline(always)]
pub fn gemm_tn_acc_portable(out: &mut [f64], a: &[f64], adim: usize, b: &[f64], bdim: usize) {
    let rows = a.len() / adim.max(1);
    for r in 0..rows {
        let br = &b[r * bdim..(r + 1) * bdim];
        for (j, &aj) in a[r * adim..(r + 1) * adim].iter().enumerate() {
            for (o, &bv) in out[j * bdim..(j + 1) * bdim].iter_mut().zip(br) {
                *o += aj * bv;
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed;

    fn random(n: usize, s: u64) -> Vec<f64> {
        let mut rng = seed::rng(s);
        (0..n).map(|_| seed::uniform(&mut rng, -1.0, 1.0)).collect()
    }

    #[test]
    fn blocked_and_dispatched_kernels_give_the_row_by_row_bits() {
        for (rows, kdim, width) in [(1, 3, 2), (7, 32, 32), (9, 4, 32), (13, 32, 3), (4, 5, 17)] {
            let a = random(rows * kdim, 1);
            let m = random(kdim * width, 2);
            let start = random(rows * width, 3);
            let mut reference = start.clone();
            for r in 0..rows {
                for k in 0..kdim {
                    for j in 0..width {
                        reference[r * width + j] += a[r * kdim + k] * m[k * width + j];
                    }
                }
            }
            let mut blocked = start.clone();
            gemm_acc(&mut blocked, &a, kdim, &m, width);
            let mut portable = start.clone();
            gemm_acc_portable(&mut portable, &a, kdim, &m, width);
            assert_eq!(blocked, reference);
            assert_eq!(portable, reference);
            let mut rowwise = start.clone();
            for r in 0..rows {
                axpy_rows(
                    &mut rowwise[r * width..(r + 1) * width],
                    &a[r * kdim..(r + 1) * kdim],
                    &m,
                    width,
                );
            }
            assert_eq!(rowwise, reference);
            // The transposed product against its definition.
            let b = random(rows * width, 4);
            let mut tn = vec![0.0; kdim * width];
            gemm_tn_acc(&mut tn, &a, kdim, &b, width);
            let mut tn_ref = vec![0.0; kdim * width];
            for r in 0..rows {
                for j in 0..kdim {
                    for c in 0..width {
                        tn_ref[j * width + c] += a[r * kdim + j] * b[r * width + c];
                    }
                }
            }
            assert_eq!(tn, tn_ref);
        }
    }
}
