//! The fixed composition baselines of a meta-policy experiment (`[compare]
//! baselines = true`): each basis policy alone, voting, the transition estimator and
//! UCB1 best-in-set, each evaluated on the task over the same seeded episodes as the
//! final meta-policy, into summary.json's `baselines`.

use metapolicy_common::composition::transition_estimator::TransitionEstimator;
use metapolicy_common::composition::ucb::{UcbBudget, UcbTrace, best_in_set};
use metapolicy_common::composition::voting::Voting;
use metapolicy_common::composition::{self, CompositionRule};
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::Domain;
use metapolicy_common::evaluation::{EvaluationSummary, Threads, evaluate};
use metapolicy_common::policies::Policy;
use metapolicy_common::seed::{self, stream};
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::error::Result;

/// One basis policy acting alone on the task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BasisAlone {
    pub name: String,
    pub evaluation: EvaluationSummary,
}

/// Every baseline's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Baselines {
    pub basis_alone: Vec<BasisAlone>,
    /// `None` for continuous actions (votes need a shared discrete action set).
    pub voting: Option<EvaluationSummary>,
    pub transition_estimator: EvaluationSummary,
    pub ucb: UcbTrace,
    /// UCB1's settled choice over the same evaluation episodes.
    pub ucb_choice: Option<EvaluationSummary>,
}

/// Evaluates the baselines of `cfg` with `basis` (named `names`) on `domain`, over
/// the `episodes` episodes of the final policy's evaluation.
pub fn evaluate_baselines(
    cfg: &ExperimentConfig,
    domain: &dyn Domain,
    basis: &[Box<dyn Policy>],
    names: &[String],
    episodes: usize,
    threads: &dyn Threads,
) -> Result<Baselines> {
    // The same episodes as the final meta-policy evaluation.
    let base = seed::derive(cfg.seed, &[stream::EVALUATION]);
    let policies: Vec<&dyn Policy> = basis.iter().map(|b| b.as_ref()).collect();
    let basis_alone = policies
        .iter()
        .zip(names)
        .map(|(p, name)| {
            Ok(BasisAlone {
                name: name.clone(),
                evaluation: evaluate(domain, *p, episodes, base, threads)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let voting = match domain.action_space().discrete_count() {
        Some(actions) => Some(composition::evaluate(
            domain,
            &policies,
            &Voting { actions },
            episodes,
            base,
            threads,
        )?),
        None => None,
    };
    let mut training = cfg.domain.basis_training_maps(policies.len())?;
    let estimator = TransitionEstimator::fit(
        &policies,
        &mut training,
        cfg.compare.estimator_rollouts,
        seed::derive(cfg.seed, &[stream::TRAINING]),
    )?;
    let transition_estimator = composition::evaluate(
        domain,
        &policies,
        &estimator as &dyn CompositionRule,
        episodes,
        base,
        threads,
    )?;
    let mut d = domain.box_clone();
    let ucb = best_in_set(
        d.as_mut(),
        &policies,
        UcbBudget::Episodes(cfg.compare.ucb_episodes),
        seed::derive(cfg.seed, &[stream::EVALUATION, 0x5543_4231]),
    )?;
    let ucb_choice = match ucb.settled_on {
        Some(i) => Some(evaluate(domain, policies[i], episodes, base, threads)?),
        None => None,
    };
    info!(
        voting = voting.as_ref().map(|v| v.average_return),
        transition_estimator = transition_estimator.average_return,
        ucb_steps_to_settle = ucb.steps_to_settle,
        "baselines evaluated"
    );
    Ok(Baselines {
        basis_alone,
        voting,
        transition_estimator,
        ucb,
        ucb_choice,
    })
}
