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
//! whole episode. Each recurrence ends at its next step when a stop is asked inside
//! `interrupt::abandonable` (which then discards the output): a large GRU's pass over
//! a batch takes seconds.

use super::kernels::{axpy_rows, gemm_acc, gemm_tn_acc, repeat_rows, transpose};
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

/// The gates of one step from a_x and a_h (3H each) and the state h: writes r, u,
/// c and h' (H each).
#[inline]
fn gates(ax: &[f64], ah: &[f64], h: &[f64], [r, u, c, hn]: [&mut [f64]; 4]) {
    let n = h.len();
    for j in 0..n {
        r[j] = sigmoid(ax[j] + ah[j]);
        u[j] = sigmoid(ax[n + j] + ah[n + j]);
        c[j] = tanh(ax[2 * n + j] + r[j] * ah[2 * n + j]);
        hn[j] = (1.0 - u[j]) * h[j] + u[j] * c[j];
    }
}

/// A batch's episodes advanced together, one step at a time: sorted longest first, so
/// the episodes still running at step s are the first `running(s)`, and each step's
/// recurrence is one matrix product over their rows instead of one vector product
/// per episode. Each row's sum runs over the same terms in the same order as it did
/// episode by episode, so the bits do not depend on which episodes share a step.
struct Lockstep {
    /// (first step, length, index in the batch) of each episode, longest first.
    episodes: Vec<(usize, usize, usize)>,
}

impl Lockstep {
    fn new(batch: &EpisodeBatch) -> Self {
        let mut episodes: Vec<_> = batch
            .episodes()
            .enumerate()
            .map(|(e, r)| (r.start, r.len(), e))
            .collect();
        // Stable: episodes of equal length keep batch order.
        episodes.sort_by_key(|&(_, len, _)| std::cmp::Reverse(len));
        Lockstep { episodes }
    }

    fn count(&self) -> usize {
        self.episodes.len()
    }

    fn longest(&self) -> usize {
        self.episodes.first().map_or(0, |e| e.1)
    }

    /// How many episodes have a step s.
    fn running(&self, s: usize) -> usize {
        self.episodes.partition_point(|&(_, len, _)| len > s)
    }

    /// (row, batch step) of step s of each running episode.
    fn rows(&self, s: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.episodes[..self.running(s)]
            .iter()
            .enumerate()
            .map(move |(row, &(start, _, _))| (row, start + s))
    }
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

    /// The input of every step: observation, then the one-hot previous choice
    /// (zeros at an episode's first step). Known before the recurrence runs, which is
    /// what lets the input products be hoisted out of it.
    fn inputs(&self, batch: &EpisodeBatch) -> Vec<f64> {
        let (i, d) = (self.input_size(), self.obs_dim);
        let mut x = vec![0.0; batch.steps() * i];
        for ep in batch.episodes() {
            for t in ep.clone() {
                let row = &mut x[t * i..(t + 1) * i];
                row[..d].copy_from_slice(batch.observation(t));
                if t != ep.start {
                    row[d + batch.discrete_actions[t - 1]] = 1.0;
                }
            }
        }
        x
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
        let x = self.inputs(batch);
        // a_x = W_x x + b for all steps at once (the input product, hoisted).
        let mut ax = repeat_rows(p.b, steps);
        gemm_acc(&mut ax, &x, i, &transpose(p.wx, 3 * n, i), 3 * n);
        let wht = transpose(p.wh, 3 * n, n);
        let mut h_prev = vec![0.0; steps * n];
        let [mut r, mut u, mut c, mut h_all] = [0; 4].map(|_| vec![0.0; steps * n]);
        let mut ah_all = vec![0.0; steps * 3 * n];
        // The recurrence, all episodes in lockstep: a_h = W_h h for the running rows.
        let lock = Lockstep::new(batch);
        let mut h = repeat_rows(p.h0, lock.count());
        let mut ah = vec![0.0; lock.count() * 3 * n];
        for s in 0..lock.longest() {
            if crate::interrupt::abandon_now() {
                break;
            }
            let running = lock.running(s);
            let ah = &mut ah[..running * 3 * n];
            ah.fill(0.0);
            gemm_acc(ah, &h[..running * n], n, &wht, 3 * n);
            for (row, t) in lock.rows(s) {
                let (hr, ahr) = (
                    &mut h[row * n..(row + 1) * n],
                    &ah[row * 3 * n..(row + 1) * 3 * n],
                );
                let at = t * n..(t + 1) * n;
                gates(
                    &ax[t * 3 * n..(t + 1) * 3 * n],
                    ahr,
                    hr,
                    [
                        &mut r[at.clone()],
                        &mut u[at.clone()],
                        &mut c[at.clone()],
                        &mut h_all[at],
                    ],
                );
                h_prev[t * n..(t + 1) * n].copy_from_slice(hr);
                ah_all[t * 3 * n..(t + 1) * 3 * n].copy_from_slice(ahr);
                hr.copy_from_slice(&h_all[t * n..(t + 1) * n]);
            }
        }
        // logits = W_o h' + b_o for all steps at once.
        let mut logits = repeat_rows(p.bo, steps);
        gemm_acc(&mut logits, &h_all, n, &transpose(p.wo, k, n), k);
        (logits, vec![h_prev, r, u, c, ah_all, h_all, x])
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
        let mut dax = repeat_rows(d.b, steps);
        gemm_acc(&mut dax, &cache[6], i, &transpose(d.wx, 3 * n, i), 3 * n);
        let mut dah_all = vec![0.0; steps * 3 * n];
        gemm_acc(
            &mut dah_all,
            &cache[0],
            n,
            &transpose(d.wh, 3 * n, n),
            3 * n,
        );
        // The recurrence, in lockstep: dh_t feeds d a_h of step t + 1 through W_h.
        let lock = Lockstep::new(batch);
        let mut dh = repeat_rows(d.h0, lock.count());
        let mut dah = vec![0.0; lock.count() * 3 * n];
        let mut dhn_all = vec![0.0; steps * n];
        for s in 0..lock.longest() {
            if crate::interrupt::abandon_now() {
                break;
            }
            let running = lock.running(s);
            for (row, t) in lock.rows(s) {
                dah[row * 3 * n..(row + 1) * 3 * n]
                    .copy_from_slice(&dah_all[t * 3 * n..(t + 1) * 3 * n]);
            }
            gemm_acc(
                &mut dah[..running * 3 * n],
                &dh[..running * n],
                n,
                &wht,
                3 * n,
            );
            for (row, t) in lock.rows(s) {
                let StepCache { h, r, u, c, ah } = StepCache::at(cache, t, n);
                let dax = &dax[t * 3 * n..(t + 1) * 3 * n];
                let dah = &dah[row * 3 * n..(row + 1) * 3 * n];
                let dh = &mut dh[row * n..(row + 1) * n];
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
        let mut out = repeat_rows(d.bo, steps);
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
        // Back-propagation through time, all episodes in lockstep from their last
        // steps; only the recurrence (g a_h W_h into the previous step) is sequential.
        // An episode's row is zero until its last step comes up.
        let lock = Lockstep::new(batch);
        let mut gax_all = vec![0.0; steps * 3 * n];
        let mut gah_all = vec![0.0; steps * 3 * n];
        let mut gh_next = vec![0.0; lock.count() * n];
        let mut gh_prev = vec![0.0; lock.count() * n];
        let mut gah = vec![0.0; lock.count() * 3 * n];
        let mut gh = vec![0.0; n];
        for s in (0..lock.longest()).rev() {
            if crate::interrupt::abandon_now() {
                break;
            }
            let running = lock.running(s);
            for (row, t) in lock.rows(s) {
                let StepCache { h, r, u, c, ah } = StepCache::at(cache, t, n);
                for j in 0..n {
                    gh[j] = gh_next[row * n + j] + gh_out[t * n + j];
                }
                let gax = &mut gax_all[t * 3 * n..(t + 1) * 3 * n];
                let gah = &mut gah[row * 3 * n..(row + 1) * 3 * n];
                let gh_prev = &mut gh_prev[row * n..(row + 1) * n];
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
                gah_all[t * 3 * n..(t + 1) * 3 * n].copy_from_slice(gah);
            }
            gemm_acc(
                &mut gh_prev[..running * n],
                &gah[..running * 3 * n],
                3 * n,
                p.wh,
                n,
            );
            gh_next[..running * n].copy_from_slice(&gh_prev[..running * n]);
        }
        // What reaches each episode's initial state, added in batch order.
        let mut by_episode = vec![0; lock.count()];
        for (row, &(_, _, e)) in lock.episodes.iter().enumerate() {
            by_episode[e] = row;
        }
        for row in by_episode {
            for (g, v) in grad[offsets[3]..offsets[4]]
                .iter_mut()
                .zip(&gh_next[row * n..(row + 1) * n])
            {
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
        let (h, prev_choice) = memory.split_at_mut(n);
        // The same sums as `forward`'s rows: a_x = b + W_x x, a_h = 0 + W_h h.
        let mut ax = p.b.to_vec();
        axpy_rows(&mut ax, obs, &p.wx[..self.obs_dim * 3 * n], 3 * n);
        axpy_rows(&mut ax, prev_choice, &p.wx[self.obs_dim * 3 * n..], 3 * n);
        let mut ah = vec![0.0; 3 * n];
        axpy_rows(&mut ah, h, p.wh, 3 * n);
        let mut rucn = vec![0.0; 4 * n];
        let (r, rest) = rucn.split_at_mut(n);
        let (u, rest) = rest.split_at_mut(n);
        let (c, hn) = rest.split_at_mut(n);
        gates(&ax, &ah, h, [r, u, c, hn]);
        h.copy_from_slice(hn);
        let mut out = p.bo.to_vec();
        axpy_rows(&mut out, hn, p.wo, k);
        out
    }

    fn record_action(&self, memory: &mut [f64], action: usize) {
        let n = self.hidden;
        memory[n..].iter_mut().for_each(|v| *v = 0.0);
        memory[n + action] = 1.0;
    }
}
