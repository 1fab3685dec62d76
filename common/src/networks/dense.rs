//! A fully connected tanh network over a batch of rows: forward, forward-mode (JVP)
//! and reverse-mode (VJP) derivatives. The trunk of the MLP policies.
//!
//! Layers `sizes[0] -> sizes[1] -> ... -> sizes[L]`; tanh on every hidden layer, the
//! last one linear. Parameters of layer l: W_l (out x in, row-major) then b_l.
//! Inner loops are axpy-shaped (independent lanes) so they vectorise without
//! reassociating any sum: results do not depend on the CPU.

use crate::math::tanh;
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
            let mut dz = vec![0.0; rows * o];
            let dwt = transpose(dw, o, i);
            for r in 0..rows {
                let row = &mut dz[r * o..(r + 1) * o];
                row.copy_from_slice(db);
                axpy_rows(row, &x[r * i..(r + 1) * i], &dwt, o);
            }
            if let Some(dx) = &d {
                let (w, _) = self.layer(params, l);
                let wt = transpose(w, o, i);
                for r in 0..rows {
                    axpy_rows(&mut dz[r * o..(r + 1) * o], &dx[r * i..(r + 1) * i], &wt, o);
                }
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

    /// Gradient of sum(g . output) with respect to the parameters (added into
    /// `grad`), and with respect to the input (returned).
    pub fn vjp(
        &self,
        params: &[f64],
        input: &[f64],
        rows: usize,
        acts: &[Vec<f64>],
        g: &[f64],
        grad: &mut [f64],
    ) -> Vec<f64> {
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
            let (start, _) = (self.offsets[l], ());
            {
                let (gw, gb) = grad[start..self.offsets[l + 1]].split_at_mut(i * o);
                for r in 0..rows {
                    let gzr = &gz[r * o..(r + 1) * o];
                    let xr = &x[r * i..(r + 1) * i];
                    for (j, &gj) in gzr.iter().enumerate() {
                        for (w, &xv) in gw[j * i..(j + 1) * i].iter_mut().zip(xr) {
                            *w += gj * xv;
                        }
                    }
                    for (b, &gj) in gb.iter_mut().zip(gzr) {
                        *b += gj;
                    }
                }
            }
            // gx = gz W
            let (w, _) = self.layer(params, l);
            let mut gx = vec![0.0; rows * i];
            for r in 0..rows {
                axpy_rows(&mut gx[r * i..(r + 1) * i], &gz[r * o..(r + 1) * o], w, i);
            }
            gz = gx;
        }
        gz
    }
}

/// z = x W' + b for layer `l`.
fn affine(params: &[f64], net: &Dense, l: usize, x: &[f64], rows: usize) -> Vec<f64> {
    let (i, o) = (net.sizes[l], net.sizes[l + 1]);
    let (w, b) = net.layer(params, l);
    let wt = transpose(w, o, i);
    let mut z = vec![0.0; rows * o];
    for r in 0..rows {
        let row = &mut z[r * o..(r + 1) * o];
        row.copy_from_slice(b);
        axpy_rows(row, &x[r * i..(r + 1) * i], &wt, o);
    }
    z
}

/// out += sum_k coeffs[k] * m[k, :], m having rows of length `width`: the axpy form
/// of a vector-matrix product, summing over k in order.
#[inline]
pub fn axpy_rows(out: &mut [f64], coeffs: &[f64], m: &[f64], width: usize) {
    for (k, &c) in coeffs.iter().enumerate() {
        for (o, &v) in out.iter_mut().zip(&m[k * width..(k + 1) * width]) {
            *o += c * v;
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
