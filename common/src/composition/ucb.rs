//! UCB1 best-in-set: each episode, one basis policy acts for the whole episode,
//! chosen by UCB1 on the returns seen so far (normalised to [0, 1] by the smallest
//! and largest return seen).

use crate::Result;
use crate::domains::Domain;
use crate::evaluation::episode_seed;
use crate::policies::{Policy, run_episode};

/// What UCB1 did over a run of episodes.
#[derive(Clone, Debug, serde::Serialize)]
pub struct UcbTrace {
    /// The policy chosen in each episode.
    pub chosen: Vec<usize>,
    pub returns: Vec<f64>,
    pub steps: Vec<usize>,
    /// Environment steps before the policy with the best mean return became, and
    /// stayed, UCB1's greedy choice (the one with the highest mean); `None` if it
    /// never settled.
    pub steps_to_settle: Option<usize>,
    /// That policy.
    pub settled_on: Option<usize>,
}

/// Runs `episodes` episodes of UCB1 over `basis` on `domain`.
pub fn best_in_set(
    domain: &mut dyn Domain,
    basis: &[&dyn Policy],
    episodes: usize,
    base_seed: u64,
) -> Result<UcbTrace> {
    let k = basis.len();
    let (mut sums, mut counts) = (vec![0.0; k], vec![0usize; k]);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut trace = UcbTrace {
        chosen: Vec::new(),
        returns: Vec::new(),
        steps: Vec::new(),
        steps_to_settle: None,
        settled_on: None,
    };
    let mut greedy = Vec::with_capacity(episodes);
    for t in 0..episodes {
        let arm = match counts.iter().position(|&c| c == 0) {
            Some(untried) => untried,
            None => {
                let span = (hi - lo).max(1e-12);
                let score = |i: usize| {
                    let mean = (sums[i] / counts[i] as f64 - lo) / span;
                    mean + (2.0 * ((t + 1) as f64).ln() / counts[i] as f64).sqrt()
                };
                (0..k)
                    .max_by(|&a, &b| score(a).total_cmp(&score(b)))
                    .unwrap_or(0)
            }
        };
        let r = run_episode(domain, basis[arm], episode_seed(base_seed, t))?;
        sums[arm] += r.undiscounted_return;
        counts[arm] += 1;
        lo = lo.min(r.undiscounted_return);
        hi = hi.max(r.undiscounted_return);
        trace.chosen.push(arm);
        trace.returns.push(r.undiscounted_return);
        trace.steps.push(r.steps);
        let best = (0..k)
            .filter(|&i| counts[i] > 0)
            .max_by(|&a, &b| (sums[a] / counts[a] as f64).total_cmp(&(sums[b] / counts[b] as f64)))
            .unwrap_or(0);
        greedy.push(best);
    }
    if let Some(&last) = greedy.last() {
        // The first episode after which the greedy choice never changed again.
        let from = greedy.iter().rposition(|&g| g != last).map_or(0, |i| i + 1);
        trace.settled_on = Some(last);
        trace.steps_to_settle = Some(trace.steps[..from].iter().sum());
    }
    Ok(trace)
}
