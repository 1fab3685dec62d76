//! `hybrid`: Hybrid Control, a point driven to a goal through regions of different
//! linear dynamics.
//!
//! Position p in [0, 12]^2 from (1.5, 1.5) to g = (10.5, 10.5); the state and the
//! observation are the error e = p - g. A Voronoi partition of 100 random points
//! labels every position with one of 4 partition models; model j moves the error by
//! e' = A_j e + B_j u + w, with B_j a rotation by psi_j, A_j near identity and
//! w ~ N(0, 0.05^2 I). Further models (up to `models`) are random and only serve as
//! extra (distractor) controllers. The map and the models come from `map_seed`; the
//! process noise from the episode seed.

use std::sync::Arc;

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::sensing_noise::NoiseConfig;
use super::{
    Action, ActionSpace, Domain, ObservationBounds, StepOutcome, ValueRanges, check, domain_error,
};
use crate::math::{PI, clamp, cos, sin};
use crate::seed::{self, SimRng, stream};
use crate::{Error, Result};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HybridConfig {
    /// Side of the square map [0, map_size]^2.
    pub map_size: f64,
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub voronoi_points: i64,
    /// Models (and so controllers) in all; the first `partition_psi_deg.len()` label
    /// the partition, the rest are random.
    pub models: i64,
    /// Rotation angle of B for each partition model (degrees), before jitter.
    pub partition_psi_deg: Vec<f64>,
    pub psi_jitter_deg: f64,
    /// Standard deviation of A's entries around the identity.
    pub a_perturbation: f64,
    /// A is redrawn until its spectral radius is at most this. Unchecked, a draw of
    /// I + 0.02 N(0, 1) can grow the 12.7-long start error faster than |u| <= 0.5 can
    /// shrink it, and no controller could solve its own map.
    pub a_max_spectral_radius: f64,
    pub process_noise_std: f64,
    /// Control norm limit |u| <= u_max.
    pub u_max: f64,
    /// Reward -reward_scale |e|^2 per step.
    pub reward_scale: f64,
    pub success_radius: f64,
    pub horizon: i64,
    pub map_seed: u64,
    /// Use model `single_model` on the whole map (a controller's own training map).
    pub single_model: Option<i64>,
    pub noise: Option<NoiseConfig>,
}

impl Default for HybridConfig {
    fn default() -> Self {
        HybridConfig {
            map_size: 12.0,
            start: [1.5, 1.5],
            goal: [10.5, 10.5],
            voronoi_points: 100,
            models: 4,
            partition_psi_deg: vec![0.0, 90.0, 180.0, 270.0],
            psi_jitter_deg: 10.0,
            a_perturbation: 0.02,
            a_max_spectral_radius: 1.0,
            process_noise_std: 0.05,
            u_max: 0.5,
            reward_scale: 0.01,
            success_radius: 0.4,
            horizon: 100,
            map_seed: 0,
            single_model: None,
            noise: None,
        }
    }
}

impl HybridConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        check::within(key, "map_size", self.map_size, 1e-6, 1e6)?;
        for (name, p) in [("start", self.start), ("goal", self.goal)] {
            if !p
                .iter()
                .all(|c| c.is_finite() && (0.0..=self.map_size).contains(c))
            {
                return Err(Error::invalid(
                    format!("{key}.{name}"),
                    format!("must lie in the map [0, {}]^2, got {p:?}", self.map_size),
                ));
            }
        }
        if !(1..=100_000).contains(&self.voronoi_points) {
            return Err(Error::invalid(
                format!("{key}.voronoi_points"),
                format!("must be between 1 and 100000, got {}", self.voronoi_points),
            ));
        }
        let partition = self.partition_psi_deg.len() as i64;
        if partition == 0 {
            return Err(Error::invalid(
                format!("{key}.partition_psi_deg"),
                "needs at least one model",
            ));
        }
        check::finite(key, "partition_psi_deg", &self.partition_psi_deg)?;
        if !(partition..=1000).contains(&self.models) {
            return Err(Error::invalid(
                format!("{key}.models"),
                format!(
                    "must be between {partition} (the partition models) and 1000, got {}",
                    self.models
                ),
            ));
        }
        check::non_negative(key, "psi_jitter_deg", self.psi_jitter_deg)?;
        check::non_negative(key, "a_perturbation", self.a_perturbation)?;
        if !(self.a_max_spectral_radius.is_finite() && self.a_max_spectral_radius >= 0.5) {
            return Err(Error::invalid(
                format!("{key}.a_max_spectral_radius"),
                format!("must be at least 0.5, got {}", self.a_max_spectral_radius),
            ));
        }
        check::non_negative(key, "process_noise_std", self.process_noise_std)?;
        check::positive(key, "u_max", self.u_max)?;
        check::non_negative(key, "reward_scale", self.reward_scale)?;
        check::positive(key, "success_radius", self.success_radius)?;
        check::horizon(key, self.horizon)?;
        if let Some(m) = self.single_model
            && !(0..self.models).contains(&m)
        {
            return Err(Error::invalid(
                format!("{key}.single_model"),
                format!("must name a model in 0..{}, got {m}", self.models),
            ));
        }
        Ok(())
    }

    pub fn build(&self) -> HybridControl {
        HybridControl::new(self.clone(), Arc::new(HybridWorld::generate(self)))
    }
}

/// One linear dynamics model e' = A e + B u.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel {
    /// B's rotation angle (radians).
    pub psi: f64,
    pub a: Matrix2<f64>,
    pub b: Matrix2<f64>,
}

/// The map (Voronoi sites and their labels) and the models, fixed by `map_seed`.
#[derive(Clone, Debug, PartialEq)]
pub struct HybridWorld {
    pub sites: Vec<[f64; 2]>,
    pub labels: Vec<usize>,
    pub models: Vec<LinearModel>,
}

impl HybridWorld {
    pub fn generate(cfg: &HybridConfig) -> Self {
        let mut rng = seed::rng(seed::derive(cfg.map_seed, &[stream::MAP]));
        let partition = cfg.partition_psi_deg.len();
        let mut sites = Vec::with_capacity(cfg.voronoi_points as usize);
        let mut labels = Vec::with_capacity(cfg.voronoi_points as usize);
        for _ in 0..cfg.voronoi_points {
            sites.push([
                seed::uniform(&mut rng, 0.0, cfg.map_size),
                seed::uniform(&mut rng, 0.0, cfg.map_size),
            ]);
            labels.push(
                ((seed::uniform(&mut rng, 0.0, 1.0) * partition as f64) as usize)
                    .min(partition - 1),
            );
        }
        let models = (0..cfg.models as usize)
            .map(|j| {
                let psi_deg = match cfg.partition_psi_deg.get(j) {
                    Some(base) => {
                        base + seed::uniform(&mut rng, -cfg.psi_jitter_deg, cfg.psi_jitter_deg)
                    }
                    None => seed::uniform(&mut rng, 0.0, 360.0),
                };
                let psi = psi_deg * PI / 180.0;
                let mut a = Matrix2::identity();
                for _ in 0..10_000 {
                    a = Matrix2::identity();
                    for entry in a.iter_mut() {
                        *entry += cfg.a_perturbation * seed::standard_normal(&mut rng);
                    }
                    if spectral_radius(&a) <= cfg.a_max_spectral_radius {
                        break;
                    }
                }
                let b = Matrix2::new(cos(psi), -sin(psi), sin(psi), cos(psi));
                LinearModel { psi, a, b }
            })
            .collect();
        HybridWorld {
            sites,
            labels,
            models,
        }
    }

    /// The partition model at position `p` (the label of its nearest site).
    pub fn label_at(&self, p: [f64; 2]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (site, &label) in self.sites.iter().zip(&self.labels) {
            let d = (site[0] - p[0]).powi(2) + (site[1] - p[1]).powi(2);
            if d < best.0 {
                best = (d, label);
            }
        }
        best.1
    }
}

/// The largest eigenvalue modulus of a 2x2 matrix (closed form, so bit-reproducible).
pub fn spectral_radius(a: &Matrix2<f64>) -> f64 {
    let trace = a[(0, 0)] + a[(1, 1)];
    let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
    let disc = trace * trace / 4.0 - det;
    if disc >= 0.0 {
        let r = disc.sqrt();
        (trace / 2.0 + r).abs().max((trace / 2.0 - r).abs())
    } else {
        // Complex pair: |lambda|^2 = det.
        det.sqrt()
    }
}

/// A running Hybrid Control episode.
#[derive(Clone, Debug)]
pub struct HybridControl {
    cfg: HybridConfig,
    world: Arc<HybridWorld>,
    action_space: ActionSpace,
    error: [f64; 2],
    rng: SimRng,
    elapsed: usize,
    done: bool,
}

impl HybridControl {
    pub fn new(cfg: HybridConfig, world: Arc<HybridWorld>) -> Self {
        let error = [cfg.start[0] - cfg.goal[0], cfg.start[1] - cfg.goal[1]];
        HybridControl {
            action_space: ActionSpace::Continuous {
                dim: 2,
                max_norm: cfg.u_max,
            },
            cfg,
            world,
            error,
            rng: seed::rng(0),
            elapsed: 0,
            done: false,
        }
    }

    pub fn world(&self) -> &HybridWorld {
        &self.world
    }

    fn position(&self) -> [f64; 2] {
        [
            self.error[0] + self.cfg.goal[0],
            self.error[1] + self.cfg.goal[1],
        ]
    }

    fn begin(&mut self, error: [f64; 2], seed: u64) -> &[f64] {
        self.error = error;
        self.rng = seed::rng(seed);
        self.elapsed = 0;
        self.done = false;
        &self.error
    }
}

/// `u` with its norm clipped to `max_norm`.
pub fn clip_norm(u: Vector2<f64>, max_norm: f64) -> Vector2<f64> {
    let n = u.norm();
    if n > max_norm { u * (max_norm / n) } else { u }
}

impl Domain for HybridControl {
    fn name(&self) -> &'static str {
        "hybrid"
    }

    fn obs_dim(&self) -> usize {
        2
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn horizon(&self) -> usize {
        self.cfg.horizon as usize
    }

    fn observation_bounds(&self) -> ObservationBounds {
        let g = self.cfg.goal;
        let s = self.cfg.map_size;
        ObservationBounds {
            low: vec![-g[0], -g[1]],
            high: vec![s - g[0], s - g[1]],
            angular: vec![false, false],
        }
    }

    fn value_ranges(&self) -> ValueRanges {
        let (g, s, start) = (self.cfg.goal, self.cfg.map_size, self.cfg.start);
        // A step clamps the position to the map; the start need not lie in it.
        let observation_low = vec![(-g[0]).min(start[0] - g[0]), (-g[1]).min(start[1] - g[1])];
        let observation_high = vec![
            (s - g[0]).max(start[0] - g[0]),
            (s - g[1]).max(start[1] - g[1]),
        ];
        // The reward is paid on the clamped error after a step.
        let (ex, ey) = (
            g[0].abs().max((s - g[0]).abs()),
            g[1].abs().max((s - g[1]).abs()),
        );
        ValueRanges {
            observation_low,
            observation_high,
            reward: self.cfg.reward_scale * (ex * ex + ey * ey),
        }
        .with_rounding_slack()
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        let e = [
            self.cfg.start[0] - self.cfg.goal[0],
            self.cfg.start[1] - self.cfg.goal[1],
        ];
        self.begin(e, seed)
    }

    fn reset_anywhere(&mut self, seed: u64) -> &[f64] {
        let mut rng = seed::rng(seed::derive(seed, &[stream::TRAINING]));
        let s = self.cfg.map_size;
        let p = [
            seed::uniform(&mut rng, 0.0, s),
            seed::uniform(&mut rng, 0.0, s),
        ];
        self.begin([p[0] - self.cfg.goal[0], p[1] - self.cfg.goal[1]], seed)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        if self.done {
            return Err(domain_error(
                "hybrid",
                "step after the episode ended; call reset first",
            ));
        }
        self.action_space
            .check(action)
            .map_err(|m| domain_error("hybrid", m.to_string()))?;
        let Action::Continuous(u) = action else {
            unreachable!("checked above")
        };
        let u = clip_norm(Vector2::new(u[0], u[1]), self.cfg.u_max);
        let model = &self.world.models[self.region()];
        let w = Vector2::new(
            self.cfg.process_noise_std * seed::standard_normal(&mut self.rng),
            self.cfg.process_noise_std * seed::standard_normal(&mut self.rng),
        );
        let e = model.a * Vector2::new(self.error[0], self.error[1]) + model.b * u + w;
        // Positions are clamped to the map.
        let (g, s) = (self.cfg.goal, self.cfg.map_size);
        self.error = [
            clamp(e[0] + g[0], 0.0, s) - g[0],
            clamp(e[1] + g[1], 0.0, s) - g[1],
        ];
        self.elapsed += 1;
        let sq = self.error[0] * self.error[0] + self.error[1] * self.error[1];
        let terminated = sq.sqrt() < self.cfg.success_radius;
        let truncated = !terminated && self.elapsed >= self.horizon();
        self.done = terminated || truncated;
        Ok(StepOutcome {
            reward: -self.cfg.reward_scale * sq,
            terminated,
            truncated,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.error
    }

    fn state(&self) -> &[f64] {
        &self.error
    }

    fn elapsed(&self) -> usize {
        self.elapsed
    }

    fn succeeded(&self) -> bool {
        // Hybrid Control terminates only on success.
        self.done && self.elapsed > 0 && {
            let e = self.error;
            (e[0] * e[0] + e[1] * e[1]).sqrt() < self.cfg.success_radius
        }
    }

    fn region(&self) -> usize {
        match self.cfg.single_model {
            Some(m) => m as usize,
            None => self.world.label_at(self.position()),
        }
    }

    fn region_count(&self) -> usize {
        match self.cfg.single_model {
            Some(_) => 1,
            None => self.cfg.partition_psi_deg.len(),
        }
    }

    fn box_clone(&self) -> Box<dyn Domain> {
        Box::new(self.clone())
    }
}
