//! Categorical GRU policy (rllab's CategoricalGRUPolicy): the input is the
//! observation and a one-hot of the previous choice (zeros at an episode's first
//! step); a GRU of 32 units with a learned initial state; softmax output.
//!
//! One step, with a_x = W_x x + b and a_h = W_h h split into reset / update /
//! candidate thirds:
//! ```text
//!   r  = sigmoid(a_x[r] + a_h[r])
//!   u  = sigmoid(a_x[u] + a_h[u])
//!   c  = tanh(a_x[c] + r * a_h[c])
//!   h' = (1 - u) * h + u * c
//!   logits = W_o h' + b_o
//! ```
//! Parameters, in order: W_x (3H x in), b (3H), W_h (3H x H), h0 (H), W_o (k x H), b_o (k).
//! `jvp` runs forward mode through time; `vjp` is back-propagation through each
//! whole episode.

use super::kernels::{axpy_rows, gemm_acc, gemm_tn_acc, transpose};
use super::{Cache, Distribution, EpisodeBatch, PolicyNetwork};
use crate::math::{exp_fast, tanh_fast as tanh};
use crate::seed::{self, stream};

#[derive(Clone, Debug)]
pub struct CategoricalGru {
    obs_dim: usize,
    hidden: usize,
    choices: usize,
}

/// Parameter blocks of a flat vector.
struct Blocks<'a> {
    wx: &'a [f64],
    b: &'a [f64],
    wh: &'a [f64],
    h0: &'a [f64],
    wo: &'a [f64],
    bo: &'a [f64],
}

/// What `forward` kept of step t: the state before it, the gates, the candidate and
/// W_h h (the cache rows of step t).
struct StepCache<'a> {
    h: &'a [f64],
    r: &'a [f64],
    u: &'a [f64],
    c: &'a [f64],
    ah: &'a [f64],
}

impl<'a> StepCache<'a> {
    fn at(cache: &'a Cache, t: usize, n: usize) -> Self {
        let row = |k: usize| &cache[k][t * n..(t + 1) * n];
        StepCache {
            h: row(0),
            r: row(1),
            u: row(2),
            c: row(3),
            ah: &cache[4][t * 3 * n..(t + 1) * 3 * n],
        }
    }
}

#[inline]
fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + exp_fast(-x))
}

impl CategoricalGru {
    pub fn new(obs_dim: usize, hidden: usize, choices: usize) -> Self {
        CategoricalGru {
            obs_dim,
            hidden,
            choices,
        }
    }

    fn input_size(&self) -> usize {
        self.obs_dim + self.choices
    }

    fn blocks<'a>(&self, p: &'a [f64]) -> Blocks<'a> {
        let (i, h, k) = (self.input_size(), self.hidden, self.choices);
        let (wx, rest) = p.split_at(3 * h * i);
        let (b, rest) = rest.split_at(3 * h);
        let (wh, rest) = rest.split_at(3 * h * h);
        let (h0, rest) = rest.split_at(h);
        let (wo, bo) = rest.split_at(k * h);
        Blocks {
            wx,
            b,
            wh,
            h0,
            wo,
            bo,
        }
    }

    /// The input of step t: observation, then the one-hot previous choice.
    fn input(&self, batch: &EpisodeBatch, t: usize, first: bool, x: &mut [f64]) {
        x[..self.obs_dim].copy_from_slice(batch.observation(t));
        x[self.obs_dim..].iter_mut().for_each(|v| *v = 0.0);
        if !first {
            x[self.obs_dim + batch.discrete_actions[t - 1]] = 1.0;
        }
    }

    /// One GRU step: returns (h', r, u, c, a_h) given input x and state h.
    fn cell(&self, p: &Blocks, wxt: &[f64], wht: &[f64], x: &[f64], h: &[f64]) -> [Vec<f64>; 5] {
        let n = self.hidden;
        let mut ax = p.b.to_vec();
        axpy_rows(&mut ax, x, wxt, 3 * n);
        let mut ah = vec![0.0; 3 * n];
        axpy_rows(&mut ah, h, wht, 3 * n);
        let mut r = vec![0.0; n];
        let mut u = vec![0.0; n];
        let mut c = vec![0.0; n];
        let mut hn = vec![0.0; n];
        for j in 0..n {
            r[j] = sigmoid(ax[j] + ah[j]);
            u[j] = sigmoid(ax[n + j] + ah[n + j]);
            c[j] = tanh(ax[2 * n + j] + r[j] * ah[2 * n + j]);
            hn[j] = (1.0 - u[j]) * h[j] + u[j] * c[j];
        }
        [hn, r, u, c, ah]
    }
}

impl PolicyNetwork for CategoricalGru {
    fn is_recurrent(&self) -> bool {
        true
    }

    fn parameter_count(&self) -> usize {
        let (i, h, k) = (self.input_size(), self.hidden, self.choices);
        3 * h * i + 3 * h + 3 * h * h + h + k * h + k
    }

    fn distribution(&self) -> Distribution {
        Distribution::Categorical { n: self.choices }
    }

    /// Cache: [h_prev (steps x H), r, u, c, a_h (steps x 3H), h (steps x H), x (steps x in)].
    fn forward(&self, params: &[f64], batch: &EpisodeBatch) -> (Vec<f64>, Cache) {
        let p = self.blocks(params);
        let (n, k, i) = (self.hidden, self.choices, self.input_size());
        let steps = batch.steps();
        let wxt = transpose(p.wx, 3 * n, i);
        let wht = transpose(p.wh, 3 * n, n);
        let wot = transpose(p.wo, k, n);
        let widths = [n, n, n, n, 3 * n, n, i];
        let mut cache: Cache = widths
            .iter()
            .map(|w| Vec::with_capacity(steps * w))
            .collect();
        let mut logits = Vec::with_capacity(steps * k);
        let mut x = vec![0.0; i];
        for ep in batch.episodes() {
            let mut h = p.h0.to_vec();
            for t in ep.clone() {
                self.input(batch, t, t == ep.start, &mut x);
                let [hn, r, u, c, ah] = self.cell(&p, &wxt, &wht, &x, &h);
                let mut out = p.bo.to_vec();
                axpy_rows(&mut out, &hn, &wot, k);
                logits.extend_from_slice(&out);
                cache[0].extend_from_slice(&h);
                cache[1].extend_from_slice(&r);
                cache[2].extend_from_slice(&u);
                cache[3].extend_from_slice(&c);
                cache[4].extend_from_slice(&ah);
                cache[5].extend_from_slice(&hn);
                cache[6].extend_from_slice(&x);
                h = hn;
            }
        }
        (logits, cache)
    }

    fn jvp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        direction: &[f64],
    ) -> Vec<f64> {
        let p = self.blocks(params);
        let d = self.blocks(direction);
        let (n, k, i) = (self.hidden, self.choices, self.input_size());
        let steps = batch.steps();
        let wht = transpose(p.wh, 3 * n, n);
        // The parts that do not depend on the recurrence, for all steps at once:
        // d a_x = dW_x x + db, and the dW_h h part of d a_h.
        let mut dax = Vec::with_capacity(steps * 3 * n);
        for _ in 0..steps {
            dax.extend_from_slice(d.b);
        }
        gemm_acc(&mut dax, &cache[6], i, &transpose(d.wx, 3 * n, i), 3 * n);
        let mut dah = vec![0.0; steps * 3 * n];
        gemm_acc(&mut dah, &cache[0], n, &transpose(d.wh, 3 * n, n), 3 * n);
        // The recurrence: dh_t feeds d a_h of step t + 1 through W_h.
        let mut dhn_all = vec![0.0; steps * n];
        for ep in batch.episodes() {
            let mut dh = d.h0.to_vec();
            for t in ep {
                let StepCache { h, r, u, c, ah } = StepCache::at(cache, t, n);
                let dax = &dax[t * 3 * n..(t + 1) * 3 * n];
                let dah = &mut dah[t * 3 * n..(t + 1) * 3 * n];
                axpy_rows(dah, &dh, &wht, 3 * n);
                let dhn = &mut dhn_all[t * n..(t + 1) * n];
                for j in 0..n {
                    let dr = r[j] * (1.0 - r[j]) * (dax[j] + dah[j]);
                    let du = u[j] * (1.0 - u[j]) * (dax[n + j] + dah[n + j]);
                    let dc = (1.0 - c[j] * c[j])
                        * (dax[2 * n + j] + dr * ah[2 * n + j] + r[j] * dah[2 * n + j]);
                    dhn[j] = -du * h[j] + (1.0 - u[j]) * dh[j] + du * c[j] + u[j] * dc;
                }
                dh.copy_from_slice(dhn);
            }
        }
        // d logits = dW_o h' + db_o + W_o dh', for all steps at once.
        let mut out = Vec::with_capacity(steps * k);
        for _ in 0..steps {
            out.extend_from_slice(d.bo);
        }
        gemm_acc(&mut out, &cache[5], n, &transpose(d.wo, k, n), k);
        gemm_acc(&mut out, &dhn_all, n, &transpose(p.wo, k, n), k);
        out
    }

    fn vjp(
        &self,
        params: &[f64],
        batch: &EpisodeBatch,
        cache: &Cache,
        output_grad: &[f64],
    ) -> Vec<f64> {
        let p = self.blocks(params);
        let (n, k, i) = (self.hidden, self.choices, self.input_size());
        let steps = batch.steps();
        let mut grad = vec![0.0; self.parameter_count()];
        let sizes = [3 * n * i, 3 * n, 3 * n * n, n, k * n, k];
        let mut offsets = [0usize; 7];
        for (j, s) in sizes.iter().enumerate() {
            offsets[j + 1] = offsets[j] + s;
        }
        // What the outputs send back to each h', for all steps at once: g W_o.
        let mut gh_out = vec![0.0; steps * n];
        gemm_acc(&mut gh_out, output_grad, k, p.wo, n);
        // Back-propagation through time, episode by episode; only the recurrence
        // (g a_h W_h into the previous step) is sequential.
        let mut gax_all = vec![0.0; steps * 3 * n];
        let mut gah_all = vec![0.0; steps * 3 * n];
        let mut gh = vec![0.0; n];
        for ep in batch.episodes() {
            let mut gh_next = vec![0.0; n];
            for t in ep.clone().rev() {
                let StepCache { h, r, u, c, ah } = StepCache::at(cache, t, n);
                for j in 0..n {
                    gh[j] = gh_next[j] + gh_out[t * n + j];
                }
                let gax = &mut gax_all[t * 3 * n..(t + 1) * 3 * n];
                let gah = &mut gah_all[t * 3 * n..(t + 1) * 3 * n];
                let mut gh_prev = vec![0.0; n];
                // Through h' = (1 - u) h + u c and the gates.
                for j in 0..n {
                    let gu = gh[j] * (c[j] - h[j]);
                    let gc = gh[j] * u[j];
                    gh_prev[j] = gh[j] * (1.0 - u[j]);
                    let gac = gc * (1.0 - c[j] * c[j]);
                    let gr = gac * ah[2 * n + j];
                    let gar = gr * r[j] * (1.0 - r[j]);
                    let gau = gu * u[j] * (1.0 - u[j]);
                    gax[j] = gar;
                    gax[n + j] = gau;
                    gax[2 * n + j] = gac;
                    gah[j] = gar;
                    gah[n + j] = gau;
                    gah[2 * n + j] = gac * r[j];
                }
                axpy_rows(&mut gh_prev, gah, p.wh, n);
                gh_next = gh_prev;
            }
            for (g, v) in grad[offsets[3]..offsets[4]].iter_mut().zip(&gh_next) {
                *g += v;
            }
        }
        // The weight gradients, for all steps at once.
        gemm_tn_acc(
            &mut grad[offsets[0]..offsets[1]],
            &gax_all,
            3 * n,
            &cache[6],
            i,
        );
        gemm_tn_acc(
            &mut grad[offsets[2]..offsets[3]],
            &gah_all,
            3 * n,
            &cache[0],
            n,
        );
        gemm_tn_acc(
            &mut grad[offsets[4]..offsets[5]],
            output_grad,
            k,
            &cache[5],
            n,
        );
        for t in 0..steps {
            for (g, v) in grad[offsets[1]..offsets[2]]
                .iter_mut()
                .zip(&gax_all[t * 3 * n..(t + 1) * 3 * n])
            {
                *g += v;
            }
            for (g, v) in grad[offsets[5]..offsets[6]]
                .iter_mut()
                .zip(&output_grad[t * k..(t + 1) * k])
            {
                *g += v;
            }
        }
        grad
    }

    fn initial_parameters(&self, seed: u64) -> Vec<f64> {
        let mut rng = seed::rng(seed::derive(seed, &[stream::TRAINING]));
        let (n, k, i) = (self.hidden, self.choices, self.input_size());
        let mut glorot = |count: usize, fan_in: usize, fan_out: usize| -> Vec<f64> {
            let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
            (0..count)
                .map(|_| seed::uniform(&mut rng, -bound, bound))
                .collect()
        };
        let mut p = glorot(3 * n * i, i, n);
        p.extend(std::iter::repeat_n(0.0, 3 * n));
        p.extend(glorot(3 * n * n, n, n));
        p.extend(std::iter::repeat_n(0.0, n));
        p.extend(glorot(k * n, n, k));
        p.extend(std::iter::repeat_n(0.0, k));
        p
    }

    /// Memory: the hidden state (H), then the one-hot previous choice (k).
    fn initial_memory(&self, params: &[f64]) -> Vec<f64> {
        let mut m = self.blocks(params).h0.to_vec();
        m.extend(std::iter::repeat_n(0.0, self.choices));
        m
    }

    /// W_x, W_h and W_o transposed in place; the biases and h0 where they were.
    fn acting_parameters(&self, params: &[f64]) -> Vec<f64> {
        let p = self.blocks(params);
        let (n, k, i) = (self.hidden, self.choices, self.input_size());
        let mut acting = Vec::with_capacity(params.len());
        acting.extend(transpose(p.wx, 3 * n, i));
        acting.extend_from_slice(p.b);
        acting.extend(transpose(p.wh, 3 * n, n));
        acting.extend_from_slice(p.h0);
        acting.extend(transpose(p.wo, k, n));
        acting.extend_from_slice(p.bo);
        acting
    }

    fn step(&self, acting: &[f64], memory: &mut Vec<f64>, obs: &[f64]) -> Vec<f64> {
        // The blocks of the acting parameters: wx, wh and wo hold the transposes.
        let p = self.blocks(acting);
        let (n, k) = (self.hidden, self.choices);
        let mut x = obs.to_vec();
        x.extend_from_slice(&memory[n..]);
        let [hn, ..] = self.cell(&p, p.wx, p.wh, &x, &memory[..n]);
        let mut out = p.bo.to_vec();
        axpy_rows(&mut out, &hn, p.wo, k);
        memory[..n].copy_from_slice(&hn);
        out
    }

    fn record_action(&self, memory: &mut [f64], action: usize) {
        let n = self.hidden;
        memory[n..].iter_mut().for_each(|v| *v = 0.0);
        memory[n + action] = 1.0;
    }
}
