//! UCB1 best-in-set: each episode, one basis policy acts for the whole episode,
//! chosen by UCB1 on the returns seen so far (normalised to [0, 1] by the smallest
//! and largest return seen).

use crate::Result;
use crate::domains::Domain;
use crate::evaluation::evaluation_episode_seed;
use crate::policies::{Policy, run_episode};

/// What UCB1 did over a run of episodes.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UcbTrace {
    /// The policy chosen in each episode.
    pub chosen: Vec<usize>,
    pub returns: Vec<f64>,
    pub steps: Vec<usize>,
    /// Environment steps before the first episode from which UCB1 plays the policy
    /// with the best mean return in >= 90% of the remaining episodes; `None` if it
    /// never does.
    pub steps_to_settle: Option<usize>,
    /// That policy.
    pub settled_on: Option<usize>,
}

/// How long UCB1 plays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UcbBudget {
    /// This many episodes.
    Episodes(usize),
    /// Whole episodes until at least this many env steps (the last one ends past it)
    /// and every policy has had an episode (a choice among the tried alone would
    /// be no best-in-set).
    Steps(usize),
}

/// Runs UCB1 over `basis` on `domain` for `budget`.
pub fn best_in_set(
    domain: &mut dyn Domain,
    basis: &[&dyn Policy],
    budget: UcbBudget,
    base_seed: u64,
) -> Result<UcbTrace> {
    let k = basis.len();
    let mut steps_so_far = 0usize;
    let (mut sums, mut counts) = (vec![0.0; k], vec![0usize; k]);
    let more = |t: usize, steps: usize, counts: &[usize]| match budget {
        UcbBudget::Episodes(n) => t < n,
        UcbBudget::Steps(n) => steps < n || counts.contains(&0),
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut trace = UcbTrace {
        chosen: Vec::new(),
        returns: Vec::new(),
        steps: Vec::new(),
        steps_to_settle: None,
        settled_on: None,
    };
    let mut t = 0;
    while more(t, steps_so_far, &counts) {
        let arm = match counts.iter().position(|&c| c == 0) {
            Some(untried) => untried,
            None => {
                let span = (hi - lo).max(1e-12);
                let score = |i: usize| {
                    let mean = (sums[i] / counts[i] as f64 - lo) / span;
                    mean + (2.0 * crate::math::ln((t + 1) as f64) / counts[i] as f64).sqrt()
                };
                (0..k)
                    .max_by(|&a, &b| score(a).total_cmp(&score(b)))
                    .unwrap_or(0)
            }
        };
        let r = run_episode(domain, basis[arm], evaluation_episode_seed(base_seed, t))?;
        sums[arm] += r.undiscounted_return;
        counts[arm] += 1;
        lo = lo.min(r.undiscounted_return);
        hi = hi.max(r.undiscounted_return);
        trace.chosen.push(arm);
        trace.returns.push(r.undiscounted_return);
        trace.steps.push(r.steps);
        steps_so_far += r.steps;
        t += 1;
    }
    // The policy with the best mean return, and the first episode from which UCB1
    // plays it in >= 90% of the remaining episodes.
    let best = (0..k)
        .filter(|&i| counts[i] > 0)
        .max_by(|&a, &b| (sums[a] / counts[a] as f64).total_cmp(&(sums[b] / counts[b] as f64)));
    if let Some(best) = best {
        let n = trace.chosen.len();
        let mut from_here = 0usize;
        let mut settled_from = None;
        for t in (0..n).rev() {
            from_here += usize::from(trace.chosen[t] == best);
            if from_here as f64 >= 0.9 * (n - t) as f64 {
                settled_from = Some(t);
            }
        }
        trace.settled_on = Some(best);
        trace.steps_to_settle = settled_from.map(|t| trace.steps[..t].iter().sum());
    }
    Ok(trace)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;
    use crate::domains::ActionSpace;
    use crate::policies::random::RandomPolicy;

    /// Car-SD with 60-step episodes.
    fn short_car_sd() -> Box<dyn Domain> {
        let cfg = ExperimentConfig::from_toml(
            "[domain]\nkind = \"car-sd\"\nhorizon = 60\n",
            std::path::Path::new("test"),
        )
        .unwrap();
        cfg.domain.build().unwrap()
    }

    #[test]
    fn ucb_settles_on_the_better_of_two_policies() {
        // Two random policies on a short Car-SD: UCB1 must settle on whichever has
        // the better mean return, and say from when it plays it 90% of the time.
        let mut domain = short_car_sd();
        let a = RandomPolicy::new(domain.obs_dim(), domain.action_space().clone());
        let b = RandomPolicy::new(domain.obs_dim(), ActionSpace::Discrete { n: 9 });
        let trace = best_in_set(domain.as_mut(), &[&a, &b], UcbBudget::Episodes(200), 3).unwrap();
        assert_eq!(trace.chosen.len(), 200);
        assert_eq!(&trace.chosen[..2], &[0, 1], "each policy is tried first");
        let settled = trace.settled_on.unwrap();
        let steps = trace.steps_to_settle.unwrap();
        assert!(steps <= trace.steps.iter().sum::<usize>());
        let t = trace
            .steps
            .iter()
            .scan(0, |acc, s| {
                let before = *acc;
                *acc += s;
                Some(before)
            })
            .position(|before| before == steps)
            .unwrap();
        let rest = &trace.chosen[t..];
        let share = rest.iter().filter(|&&c| c == settled).count() as f64 / rest.len() as f64;
        assert!(share >= 0.9, "{share}");
    }

    #[test]
    fn a_step_budget_ends_with_the_episode_that_crosses_it() {
        let mut domain = short_car_sd();
        let a = RandomPolicy::new(domain.obs_dim(), domain.action_space().clone());
        let trace = best_in_set(domain.as_mut(), &[&a, &a], UcbBudget::Steps(500), 1).unwrap();
        let total: usize = trace.steps.iter().sum();
        let before_last = total - trace.steps.last().unwrap();
        assert!(total >= 500 && before_last < 500, "{total} {before_last}");
        // A budget smaller than one episode still tries every policy once.
        let trace = best_in_set(domain.as_mut(), &[&a, &a, &a], UcbBudget::Steps(1), 1).unwrap();
        assert_eq!(trace.chosen, vec![0, 1, 2]);
    }
}
