//! `rbf-q`: a linear Q-function over Gaussian radial-basis features, acting greedily.
//!
//! Q(s, a) = w_a . phi(s), phi_k(s) = exp(-1/2 sum_d ((s_d - c_kd) / sigma_d)^2), the
//! difference wrapped into [-pi, pi] on angular dimensions (so a heading of pi and -pi
//! are the same). With `normalized`, phi is divided by its sum (a normalised RBF
//! network: Q becomes a weighted average of kernel values, which keeps Q-learning
//! from diverging). Kernels further than `cutoff` widths are treated as zero (most
//! kernels are far from any given state); a grid over the first two dimensions finds
//! the near ones without scanning all kernels.

use serde::{Deserialize, Serialize};

use super::{InvalidParameters, Memory, Policy};
use crate::cpu::dispatched;
use crate::domains::{Action, ActionSpace};
use crate::math::{PI, exp_fast, exp_lanes};
use crate::seed::SimRng;

/// What an `rbf-q` policy file holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RbfQParameters {
    /// Kernel centres, one row per kernel.
    pub centres: Vec<Vec<f64>>,
    /// Kernel width sigma per dimension.
    pub widths: Vec<f64>,
    /// Which dimensions are angles.
    pub angular: Vec<bool>,
    pub normalized: bool,
    /// Kernels further than `cutoff` widths from a state count as zero there.
    pub cutoff: f64,
    pub actions: usize,
    /// Q weights, kernel-major: `weights[k * actions + a]`.
    pub weights: Vec<f64>,
}

impl RbfQParameters {
    /// Checks internal consistency, naming the first problem.
    pub fn check(&self) -> Result<(), InvalidParameters> {
        self.problem().map_err(InvalidParameters)
    }

    fn problem(&self) -> Result<(), String> {
        let d = self.widths.len();
        if d == 0 || self.centres.is_empty() || self.actions == 0 {
            return Err("rbf-q needs at least one kernel, one dimension and one action".into());
        }
        if self.angular.len() != d {
            return Err(format!(
                "rbf-q has {} angular flags for {d} dimensions",
                self.angular.len()
            ));
        }
        if let Some((k, c)) = self.centres.iter().enumerate().find(|(_, c)| c.len() != d) {
            return Err(format!(
                "rbf-q centre {k} has {} coordinates, expected {d}",
                c.len()
            ));
        }
        let expected = self.centres.len() * self.actions;
        if self.weights.len() != expected {
            return Err(format!(
                "rbf-q has {} weights, expected {} kernels x {} actions = {expected}",
                self.weights.len(),
                self.centres.len(),
                self.actions
            ));
        }
        if !(self.cutoff.is_finite() && self.cutoff > 0.0) {
            return Err(format!(
                "rbf-q cutoff must be positive, got {}",
                self.cutoff
            ));
        }
        if self.widths.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err("rbf-q widths must be positive and finite".into());
        }
        if !super::within_scale(self.centres.iter().flatten().chain(&self.weights)) {
            return Err(format!(
                "rbf-q centres and weights must be finite and at most {:e} in magnitude",
                super::MAX_PARAMETER
            ));
        }
        Ok(())
    }
}

/// A cell grid over the first one or two dimensions, one kernel width per cell, with
/// the kernels stored cell by cell, so that a query visits only the cells within the
/// cutoff radius and reads their kernels contiguously.
#[derive(Clone, Debug)]
struct KernelGrid {
    dims: usize,
    origin: [f64; 2],
    inv_cell: [f64; 2],
    shape: [isize; 2],
    /// Cells reached from the query's cell: offsets within the cutoff radius.
    reach: isize,
    /// `cell_start[c]..cell_start[c + 1]` indexes `order` for cell c.
    cell_start: Vec<u32>,
    /// Kernel indices, cell by cell.
    order: Vec<u32>,
    /// Centres divided by the widths, in `order`'s order: one array per dimension
    /// (structure of arrays, so the distance loop vectorises).
    scaled: Vec<Vec<f64>>,
}

impl KernelGrid {
    fn new(centres: &[f64], d: usize, widths: &[f64], cutoff: f64) -> Self {
        let dims = d.min(2);
        let k = centres.len() / d;
        let mut origin = [0.0; 2];
        let mut inv_cell = [1.0; 2];
        let mut shape = [1isize; 2];
        for j in 0..dims {
            let (lo, hi) = (0..k)
                .map(|i| centres[i * d + j])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                    (l.min(x), h.max(x))
                });
            origin[j] = lo;
            // Half-width cells: the cells visited hug the cutoff disc closely.
            inv_cell[j] = 2.0 / widths[j];
            shape[j] = ((((hi - lo) * inv_cell[j]).floor() as isize) + 1).clamp(1, 1 << 12);
        }
        let mut grid = KernelGrid {
            dims,
            origin,
            inv_cell,
            shape,
            reach: (2.0 * cutoff).ceil() as isize,
            cell_start: Vec::new(),
            order: Vec::new(),
            scaled: Vec::new(),
        };
        let cell_of = |i: usize| -> usize {
            let c = &centres[i * d..i * d + d];
            let x = grid.coord(0, c[0]).clamp(0, grid.shape[0] - 1);
            let y = grid.coord(1, c[1]).clamp(0, grid.shape[1] - 1);
            (x * grid.shape[1] + y) as usize
        };
        let cells = (grid.shape[0] * grid.shape[1]) as usize;
        let mut counts = vec![0u32; cells + 1];
        let kernel_cells: Vec<usize> = (0..k).map(cell_of).collect();
        for &c in &kernel_cells {
            counts[c + 1] += 1;
        }
        for c in 0..cells {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        let mut order = vec![0u32; k];
        for (i, &c) in kernel_cells.iter().enumerate() {
            order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid.scaled = (0..d)
            .map(|j| {
                order
                    .iter()
                    .map(|&i| centres[i as usize * d + j] / widths[j])
                    .collect()
            })
            .collect();
        grid.cell_start = counts;
        grid.order = order;
        grid
    }

    #[inline]
    fn coord(&self, j: usize, x: f64) -> isize {
        if j >= self.dims {
            return 0;
        }
        ((x - self.origin[j]) * self.inv_cell[j]).floor() as isize
    }

    /// The runs `order[from..to]` of kernels in cells that come within the cutoff
    /// radius of `s` in the grid's dimensions, column by column. (An iterator, not a
    /// callback: its loop body is then compiled into each vector level's copy of
    /// [`active_features`], where a closure was compiled once, for the portable
    /// level.)
    #[inline(always)]
    fn near(&self, s: &[f64], cutoff: f64) -> NearRuns<'_> {
        let fx = (s[0] - self.origin[0]) * self.inv_cell[0];
        let fy = if self.dims > 1 {
            (s[1] - self.origin[1]) * self.inv_cell[1]
        } else {
            0.0
        };
        // The radius in cells.
        let cutoff = 2.0 * cutoff;
        let (cx, cy) = (fx.floor() as isize, fy.floor() as isize);
        NearRuns {
            grid: self,
            fx,
            fy,
            cx,
            cy,
            ry: if self.dims > 1 { self.reach } else { 0 },
            x: (cx - self.reach).max(0),
            x1: (cx + self.reach).min(self.shape[0] - 1),
            cutoff_sq: cutoff * cutoff,
        }
    }
}

/// [`KernelGrid::near`]'s runs: column `x` next, up to column `x1`.
struct NearRuns<'a> {
    grid: &'a KernelGrid,
    /// The query in cells, and its cell.
    fx: f64,
    fy: f64,
    cx: isize,
    cy: isize,
    /// Rows reached from the query's row.
    ry: isize,
    x: isize,
    x1: isize,
    /// The squared radius in cells.
    cutoff_sq: f64,
}

impl Iterator for NearRuns<'_> {
    type Item = (usize, usize);

    #[inline(always)]
    fn next(&mut self) -> Option<(usize, usize)> {
        let grid = self.grid;
        while self.x <= self.x1 {
            let x = self.x;
            self.x += 1;
            // Distance (in widths) from s to the nearest point of column x.
            let gap_x = if x < self.cx {
                self.fx - (x + 1) as f64
            } else if x > self.cx {
                x as f64 - self.fx
            } else {
                0.0
            };
            let rest = self.cutoff_sq - gap_x * gap_x;
            if rest < 0.0 {
                continue;
            }
            // The rows of this column that come within the radius.
            let span = if grid.dims > 1 { rest.sqrt() } else { 0.0 };
            let y0 = ((self.fy - span).floor() as isize)
                .max(self.cy - self.ry)
                .max(0);
            let y1 = ((self.fy + span).floor() as isize)
                .min(self.cy + self.ry)
                .min(grid.shape[1] - 1);
            if y0 > y1 {
                continue;
            }
            let row = x * grid.shape[1];
            let from = grid.cell_start[(row + y0) as usize] as usize;
            let to = grid.cell_start[(row + y1) as usize + 1] as usize;
            return Some((from, to));
        }
        None
    }
}

/// The feature map phi(s), evaluated sparsely.
#[derive(Clone, Debug)]
pub struct RbfFeatures {
    dim: usize,
    kernels: usize,
    /// Per dimension: 1 / width, and the period in widths (0: not angular).
    inv_widths: Vec<f64>,
    periods: Vec<f64>,
    normalized: bool,
    cutoff: f64,
    cutoff_sq: f64,
    grid: KernelGrid,
}

impl RbfFeatures {
    /// `cutoff`: kernels further than this many widths (in the scaled distance over
    /// all dimensions) count as zero.
    pub fn new(
        centres: &[Vec<f64>],
        widths: &[f64],
        angular: &[bool],
        normalized: bool,
        cutoff: f64,
    ) -> Self {
        let dim = widths.len();
        let flat: Vec<f64> = centres.iter().flatten().copied().collect();
        RbfFeatures {
            dim,
            kernels: centres.len(),
            grid: KernelGrid::new(&flat, dim, widths, cutoff),
            inv_widths: widths.iter().map(|w| 1.0 / w).collect(),
            periods: (0..dim)
                .map(|j| {
                    if angular[j] {
                        2.0 * PI / widths[j]
                    } else {
                        0.0
                    }
                })
                .collect(),
            normalized,
            cutoff,
            cutoff_sq: cutoff * cutoff,
        }
    }

    pub fn kernels(&self) -> usize {
        self.kernels
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Writes the non-negligible features of `s` into `out` as (kernel, value), in
    /// the grid's order of kernels (the order of every sum over them).
    pub fn active(&self, s: &[f64], out: &mut Vec<(u32, f64)>) {
        active_features(self, s, out)
    }
}

dispatched! {
    /// [`RbfFeatures::active`], compiled for each vector level: the distances are
    /// computed lane by lane with the same operations, so every level gives the same
    /// features.
    pub fn active_features / active_features_with(features: &RbfFeatures, s: &[f64], out: &mut Vec<(u32, f64)>) => active_portable
}

#[inline(always)]
fn active_portable(features: &RbfFeatures, s: &[f64], out: &mut Vec<(u32, f64)>) {
    const CHUNK: usize = 64;
    out.clear();
    let grid = &features.grid;
    let cutoff_sq = features.cutoff_sq;
    let mut sum = 0.0;
    let mut r2 = [0.0f64; CHUNK];
    let (mut within, mut packed) = ([0u32; CHUNK], [0.0f64; CHUNK]);
    for (from, to) in grid.near(s, features.cutoff) {
        for start in (from..to).step_by(CHUNK) {
            let n = (to - start).min(CHUNK);
            let r2 = &mut r2[..n];
            // Squared scaled distances of a chunk, one dimension at a time (this is
            // the loop that vectorises). The first dimension's square is stored, not
            // added to zero: the same bits (a square is never -0), one pass fewer.
            for (j, column) in grid.scaled.iter().enumerate() {
                let q = s[j] * features.inv_widths[j];
                let (period, half) = (features.periods[j], 0.5 * features.periods[j]);
                let column = &column[start..start + n];
                let first = j == 0;
                if period > 0.0 {
                    for (r, &c) in r2.iter_mut().zip(column) {
                        // Both lie within one period, so one correction wraps.
                        let z = q - c;
                        let z = if z > half {
                            z - period
                        } else if z < -half {
                            z + period
                        } else {
                            z
                        };
                        *r = if first { z * z } else { *r + z * z };
                    }
                } else if first {
                    for (r, &c) in r2.iter_mut().zip(column) {
                        let z = q - c;
                        *r = z * z;
                    }
                } else {
                    for (r, &c) in r2.iter_mut().zip(column) {
                        let z = q - c;
                        *r += z * z;
                    }
                }
            }
            // The kernels within the cutoff, packed without a branch per kernel (a
            // fifth of them are: a branch would mispredict often), then their values
            // in lanes, then summed and written in the same order as one by one.
            let mut m = 0;
            for (i, &r) in r2.iter().enumerate() {
                within[m] = i as u32;
                packed[m] = r;
                m += usize::from(r <= cutoff_sq);
            }
            let phis = &mut packed[..m];
            // exp_lanes gives exp_fast's bits while every exponent, -1/2 r^2 with
            // r within the cutoff, is at least -708.
            if 0.5 * cutoff_sq <= 708.0 {
                phis.iter_mut().for_each(|r| *r = exp_lanes(-0.5 * *r));
            } else {
                phis.iter_mut().for_each(|r| *r = exp_fast(-0.5 * *r));
            }
            for (&i, &phi) in within[..m].iter().zip(phis.iter()) {
                sum += phi;
                out.push((grid.order[start + i as usize], phi));
            }
        }
    }
    if features.normalized && sum > 0.0 {
        let inv = 1.0 / sum;
        for (_, phi) in out.iter_mut() {
            *phi *= inv;
        }
    }
}

/// Greedy action over Q, ties broken towards the lower index; `q` is scratch space.
#[inline]
pub fn q_values(features: &[(u32, f64)], weights: &[f64], actions: usize, q: &mut [f64]) {
    q.iter_mut().for_each(|x| *x = 0.0);
    for &(k, phi) in features {
        let w = &weights[k as usize * actions..(k as usize + 1) * actions];
        for (qa, wa) in q.iter_mut().zip(w) {
            *qa += phi * wa;
        }
    }
}

#[inline]
pub fn argmax(q: &[f64]) -> usize {
    let mut best = 0;
    for (a, &v) in q.iter().enumerate() {
        if v > q[best] {
            best = a;
        }
    }
    best
}

/// A greedy policy over a trained RBF Q-function.
#[derive(Clone, Debug)]
pub struct RbfQPolicy {
    features: RbfFeatures,
    params: RbfQParameters,
    action_space: ActionSpace,
}

impl RbfQPolicy {
    pub fn from_parameters(params: RbfQParameters) -> Result<Self, InvalidParameters> {
        params.check()?;
        let features = RbfFeatures::new(
            &params.centres,
            &params.widths,
            &params.angular,
            params.normalized,
            params.cutoff,
        );
        let action_space = ActionSpace::Discrete { n: params.actions };
        Ok(RbfQPolicy {
            features,
            params,
            action_space,
        })
    }

    pub fn parameters(&self) -> &RbfQParameters {
        &self.params
    }

    /// The greedy action at `obs`.
    pub fn greedy(&self, obs: &[f64]) -> usize {
        type Scratch = (Vec<(u32, f64)>, Vec<f64>);
        thread_local! {
            // Reused buffers: a greedy action allocates nothing.
            static SCRATCH: std::cell::RefCell<Scratch> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
        }
        SCRATCH.with_borrow_mut(|(active, q)| {
            self.features.active(obs, active);
            q.resize(self.params.actions, 0.0);
            q_values(active, &self.params.weights, self.params.actions, q);
            argmax(q)
        })
    }
}

impl Policy for RbfQPolicy {
    fn kind(&self) -> &'static str {
        "rbf-q"
    }

    fn obs_dim(&self) -> usize {
        self.features.dim()
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn act(&self, obs: &[f64], _memory: &mut Memory, _rng: &mut SimRng) -> Action {
        Action::Discrete(self.greedy(obs))
    }
}
