//! The fixed composition baselines of a meta-policy experiment (`[compare]
//! baselines = true`): each basis policy alone, voting, the transition estimator and
//! UCB1 best-in-set, each evaluated on the task over the same seeded episodes as the
//! final meta-policy, into summary.json's `baselines`.

use anyhow::Result;
use common::composition::transition_estimator::TransitionEstimator;
use common::composition::ucb::{UcbTrace, best_in_set};
use common::composition::voting::Voting;
use common::composition::{self, CompositionRule};
use common::config::ExperimentConfig;
use common::domains::Domain;
use common::evaluation::{EvaluationSummary, evaluate};
use common::policies::Policy;
use common::seed::{self, stream};
use serde::Serialize;
use tracing::info;

use crate::experiment::EVALUATION_EPISODES;

/// One basis policy acting alone on the task.
#[derive(Serialize)]
pub struct BasisAlone {
    pub name: String,
    pub evaluation: EvaluationSummary,
}

/// Every baseline's result.
#[derive(Serialize)]
pub struct Baselines {
    pub basis_alone: Vec<BasisAlone>,
    /// `None` for continuous actions (votes need a shared discrete action set).
    pub voting: Option<EvaluationSummary>,
    pub transition_estimator: EvaluationSummary,
    pub ucb: UcbTrace,
    /// UCB1's settled choice over the same evaluation episodes.
    pub ucb_choice: Option<EvaluationSummary>,
}

/// Evaluates the baselines of `cfg` with `basis` (named `names`) on `domain`.
pub fn evaluate_baselines(
    cfg: &ExperimentConfig,
    domain: &dyn Domain,
    basis: &[Box<dyn Policy>],
    names: &[String],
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
                evaluation: evaluate(domain, *p, EVALUATION_EPISODES, base)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let voting = match domain.action_space().discrete_count() {
        Some(actions) => Some(composition::evaluate(
            domain,
            &policies,
            &Voting { actions },
            EVALUATION_EPISODES,
            base,
        )?),
        None => None,
    };
    let mut training = crate::train_basis::training_domains(cfg, policies.len())?;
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
        EVALUATION_EPISODES,
        base,
    )?;
    let mut d = domain.box_clone();
    let ucb = best_in_set(
        d.as_mut(),
        &policies,
        cfg.compare.ucb_episodes,
        seed::derive(cfg.seed, &[stream::EVALUATION, 0x5543_4231]),
    )?;
    let ucb_choice = match ucb.settled_on {
        Some(i) => Some(evaluate(domain, policies[i], EVALUATION_EPISODES, base)?),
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
