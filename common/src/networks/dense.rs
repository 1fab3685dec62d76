//! A fully connected tanh network over a batch of rows: forward, forward-mode (JVP)
//! and reverse-mode (VJP) derivatives. The trunk of the MLP policies.
//!
//! Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`; tanh on every hidden layer, the
//! last one linear. Parameters of layer l: W_l (out x in, row-major) then b_l.
//! The products run on [`super::kernels`], which never reassociate a sum: results
//! do not depend on the CPU.

use super::kernels::{axpy_rows, gemm_acc, gemm_tn_acc, repeat_rows, tanh_in_place, transpose};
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
                tanh_in_place(&mut z);
            }
            acts.push(z);
        }
        acts
    }

    /// `params` with every layer's W (out x in) stored transposed (in x out): what
    /// [`forward_one`](Self::forward_one) reads.
    pub fn acting_parameters(&self, params: &[f64]) -> Vec<f64> {
        let mut acting = params.to_vec();
        for l in 0..self.sizes.len() - 1 {
            let (i, o) = (self.sizes[l], self.sizes[l + 1]);
            let (w, _) = self.layer(params, l);
            acting[self.offsets[l]..self.offsets[l] + i * o].copy_from_slice(&transpose(w, o, i));
        }
        acting
    }

    /// One row's output (the single-step act of a policy), from acting parameters:
    /// the bits of `forward` on that row.
    pub fn forward_one(&self, acting: &[f64], input: &[f64]) -> Vec<f64> {
        let mut x = input.to_vec();
        for l in 0..self.sizes.len() - 1 {
            let o = self.sizes[l + 1];
            let (wt, b) = self.layer(acting, l);
            let mut z = b.to_vec();
            axpy_rows(&mut z, &x, wt, o);
            if l + 2 < self.sizes.len() {
                tanh_in_place(&mut z);
            }
            x = z;
        }
        x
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
            let mut dz = repeat_rows(db, rows);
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
    let mut z = repeat_rows(b, rows);
    gemm_acc(&mut z, &x[..rows * i], i, &wt, o);
    z
}
