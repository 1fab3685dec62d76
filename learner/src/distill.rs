//! Distillation of a composite into one network over the domain's own actions, the
//! first step of fine-tuning (the paper's second open question: a meta-policy's best
//! composite can be worse than the optimal policy; let the policies learn on).
//!
//! Behaviour cloning, then TRPO from the result (`run::fine_tune`):
//!
//! ```text
//!   D = {(s_t, a_t)}: the composite acting for `distill_steps` env steps, the
//!       meta-policy sampling its choice as it was trained, a_t the action of the
//!       basis policy it chose                                                  (D1)
//!   J(theta) = mean_t log pi_theta(a_t | s_t)   the student's log-likelihood     (D2)
//!   theta <- Adam(theta, grad J) for `distill_epochs` full-batch steps           (D3)
//! ```
//!
//! The student starts from the run's seeded parameters; (D2)'s gradient is summed per
//! shard on the compute pool and the shards added in order, as TRPO's are, so the
//! result does not depend on the number of threads.

use metapolicy_common::domains::{Action, Domain};
use metapolicy_common::episode::{self, Actor, observe_others};
use metapolicy_common::evaluation::evaluation_episode_seed;
use metapolicy_common::files::nan_if_null;
use metapolicy_common::networks::distributions::Distribution;
use metapolicy_common::networks::{EpisodeBatch, PolicyNetwork};
use metapolicy_common::policies::{Memory, Policy};
use metapolicy_common::seed::{self, SimRng, stream};
use serde::{Deserialize, Serialize};

use crate::compute_pool::ComputePool;
use crate::error::{Error, Result};
use crate::shards::Shards;
use crate::trpo::action;

/// The composite's states and actions (D1), as a batch of whole episodes.
pub struct Demonstrations {
    pub batch: EpisodeBatch,
    pub episodes: usize,
    /// The composite's mean return over them.
    pub average_return: f64,
}

/// What distillation did. (A non-finite figure, written `null`, reads back as NaN.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DistillStats {
    /// Env steps of the composite (D1).
    pub env_steps: u64,
    pub episodes: usize,
    /// The composite's mean return over those episodes.
    #[serde(deserialize_with = "nan_if_null")]
    pub teacher_average_return: f64,
    /// (D2) before and after (D3).
    #[serde(deserialize_with = "nan_if_null")]
    pub log_likelihood_before: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub log_likelihood_after: f64,
    /// Share of the demonstrations' steps where the student's most likely action is
    /// the composite's (discrete actions; `None` for continuous ones).
    pub agreement: Option<f64>,
    /// The student's mean entropy over the demonstrations after (D3).
    #[serde(deserialize_with = "nan_if_null")]
    pub entropy_after: f64,
}

/// (D1): `steps` env steps (whole episodes) of the composite `meta` (acting
/// parameters `acting`) over `basis` on `domain`, from seeded episodes of `seed`.
pub fn demonstrations(
    domain: &mut dyn Domain,
    meta: &dyn PolicyNetwork,
    acting: &[f64],
    basis: &[Box<dyn Policy>],
    steps: usize,
    seed: u64,
    stop: &dyn Fn() -> bool,
) -> Result<Option<Demonstrations>> {
    let base = seed::derive(seed, &[stream::DISTILL]);
    let mut batch = EpisodeBatch {
        obs_dim: domain.obs_dim(),
        ..Default::default()
    };
    let (mut episodes, mut returns) = (0usize, 0.0);
    while batch.steps() < steps {
        if stop() {
            return Ok(None);
        }
        let episode_seed = evaluation_episode_seed(base, episodes);
        let start = batch.steps();
        let (result, recorded) = episode::retrying_lost(episode_seed, || {
            let mut teacher = Teacher::new(meta, acting, basis, episode_seed);
            let result = episode::run(domain, episode_seed, &mut teacher)?;
            Ok((result, teacher.recorded))
        })?;
        batch.episode_starts.push(start);
        batch.observations.extend_from_slice(&recorded.observations);
        batch
            .discrete_actions
            .extend_from_slice(&recorded.discrete_actions);
        batch
            .continuous_actions
            .extend_from_slice(&recorded.continuous_actions);
        returns += result.undiscounted_return;
        episodes += 1;
    }
    Ok(Some(Demonstrations {
        batch,
        episodes,
        average_return: returns / episodes as f64,
    }))
}

/// (D2) and (D3): fits `params` of `student` to `demos`; `None` when `stop` says so
/// between two steps.
pub fn fit(
    student: &dyn PolicyNetwork,
    params: &mut [f64],
    demos: &Demonstrations,
    epochs: usize,
    learning_rate: f64,
    pool: &ComputePool,
    stop: &dyn Fn() -> bool,
) -> Result<Option<DistillStats>> {
    if demos.batch.steps() == 0 {
        return Err(Error::invalid(
            "train.fine_tune.distill_steps",
            "the composite made no steps to learn from",
        ));
    }
    let unit = vec![1.0; demos.batch.steps()];
    let shards = Shards::split(&demos.batch, &unit, student.is_recurrent());
    let before = log_likelihood(student, params, &shards, pool).0;
    let mut adam = Adam::new(params.len(), learning_rate);
    for _ in 0..epochs {
        if stop() {
            return Ok(None);
        }
        let grad = log_likelihood_gradient(student, params, &shards, pool);
        // Ascent on (D2): Adam minimises -J.
        let descent: Vec<f64> = grad.iter().map(|g| -g).collect();
        adam.step(params, &descent);
    }
    let (after, agreement, entropy_after) = log_likelihood(student, params, &shards, pool);
    Ok(Some(DistillStats {
        env_steps: demos.batch.steps() as u64,
        episodes: demos.episodes,
        teacher_average_return: demos.average_return,
        log_likelihood_before: before,
        log_likelihood_after: after,
        agreement,
        entropy_after,
    }))
}

/// (D2) at `params`, with the agreement and the mean entropy.
fn log_likelihood(
    student: &dyn PolicyNetwork,
    params: &[f64],
    shards: &Shards,
    pool: &ComputePool,
) -> (f64, Option<f64>, f64) {
    let dist = student.distribution();
    let p = dist.parameter_count();
    let sums = pool.map(shards.parts.len(), |s| {
        let batch = &shards.parts[s].0;
        let (out, _) = student.forward(params, batch);
        let dim = crate::shards::action_dim(batch);
        let (mut ll, mut agree, mut entropy) = (0.0, 0usize, 0.0);
        for t in 0..batch.steps() {
            let w = &out[t * p..(t + 1) * p];
            ll += dist.log_prob(w, action(batch, t, dim));
            entropy += dist.entropy(w);
            if let Distribution::Categorical { .. } = dist {
                let best = (0..p).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
                agree += usize::from(best == batch.discrete_actions[t]);
            }
        }
        (ll, agree, entropy)
    });
    let n = shards.steps as f64;
    let (ll, agree, entropy) = sums
        .into_iter()
        .fold((0.0, 0, 0.0), |a, s| (a.0 + s.0, a.1 + s.1, a.2 + s.2));
    let agreement = matches!(dist, Distribution::Categorical { .. }).then(|| agree as f64 / n);
    (ll / n, agreement, entropy / n)
}

/// grad (D2), summed per shard and the shards added in order.
fn log_likelihood_gradient(
    student: &dyn PolicyNetwork,
    params: &[f64],
    shards: &Shards,
    pool: &ComputePool,
) -> Vec<f64> {
    let dist = student.distribution();
    let p = dist.parameter_count();
    let n = shards.steps as f64;
    let parts = pool.map(shards.parts.len(), |s| {
        let batch = &shards.parts[s].0;
        let (out, cache) = student.forward(params, batch);
        let dim = crate::shards::action_dim(batch);
        let mut g = vec![0.0; batch.steps() * p];
        for t in 0..batch.steps() {
            let row = &mut g[t * p..(t + 1) * p];
            dist.log_prob_grad(&out[t * p..(t + 1) * p], action(batch, t, dim), row);
            row.iter_mut().for_each(|x| *x /= n);
        }
        student.vjp(params, batch, &cache, &g)
    });
    let mut total = vec![0.0; params.len()];
    for part in parts {
        for (t, x) in total.iter_mut().zip(part) {
            *t += x;
        }
    }
    total
}

/// Adam (Kingma & Ba 2015) with its usual betas.
struct Adam {
    rate: f64,
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    const BETA1: f64 = 0.9;
    const BETA2: f64 = 0.999;
    const EPSILON: f64 = 1e-8;

    fn new(n: usize, rate: f64) -> Adam {
        Adam {
            rate,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// One step down `grad`.
    fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        self.t += 1;
        let c1 = 1.0 - Self::BETA1.powi(self.t);
        let c2 = 1.0 - Self::BETA2.powi(self.t);
        for i in 0..params.len() {
            self.m[i] = Self::BETA1 * self.m[i] + (1.0 - Self::BETA1) * grad[i];
            self.v[i] = Self::BETA2 * self.v[i] + (1.0 - Self::BETA2) * grad[i] * grad[i];
            params[i] -= self.rate * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + Self::EPSILON);
        }
    }
}

/// What (D1) records of an episode.
#[derive(Default)]
struct Recorded {
    observations: Vec<f64>,
    discrete_actions: Vec<usize>,
    continuous_actions: Vec<f64>,
}

/// The composite acting as in training (the meta-policy samples its choice, the
/// chosen basis policy acts), recording the observation and the executed action.
/// It draws its choices and the basis policies' actions as `rollout`'s `Recorder`
/// does (the same streams of the episode seed), so that the demonstrations are
/// episodes the composite would play; that one records the choice instead.
struct Teacher<'a> {
    meta: &'a dyn PolicyNetwork,
    acting: &'a [f64],
    basis: &'a [Box<dyn Policy>],
    memory: Memory,
    basis_memory: Vec<Memory>,
    choice_rng: SimRng,
    basis_rng: SimRng,
    recorded: Recorded,
}

impl<'a> Teacher<'a> {
    fn new(
        meta: &'a dyn PolicyNetwork,
        acting: &'a [f64],
        basis: &'a [Box<dyn Policy>],
        seed: u64,
    ) -> Self {
        Teacher {
            meta,
            acting,
            basis,
            memory: meta.initial_memory(acting),
            basis_memory: basis.iter().map(|p| p.initial_memory()).collect(),
            choice_rng: seed::rng(seed::derive(seed, &[stream::POLICY, 0])),
            basis_rng: seed::rng(seed::derive(seed, &[stream::POLICY, 1])),
            recorded: Recorded::default(),
        }
    }
}

impl Actor for Teacher<'_> {
    fn act(&mut self, domain: &dyn Domain) -> Action {
        let obs = domain.observation();
        let dist_params = self.meta.step(self.acting, &mut self.memory, obs);
        let j = self
            .meta
            .distribution()
            .sample_discrete(&dist_params, &mut self.choice_rng);
        self.meta.record_action(&mut self.memory, j);
        let action = self.basis[j].act_in(domain, &mut self.basis_memory[j], &mut self.basis_rng);
        observe_others(
            self.basis.iter().map(|b| b.as_ref()),
            &mut self.basis_memory,
            obs,
            j,
            &action,
        );
        self.recorded.observations.extend_from_slice(obs);
        match &action {
            Action::Discrete(a) => self.recorded.discrete_actions.push(*a),
            Action::Continuous(u) => self.recorded.continuous_actions.extend_from_slice(u),
        }
        action
    }
}
