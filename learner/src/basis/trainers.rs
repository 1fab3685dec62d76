//! How one basis policy is made on its map, and measured there:
//!
//! - `rbf-q`: Q(lambda) over Gaussian RBFs on the noiseless map;
//! - `trpo`: a new policy trained by this system's TRPO on the map as configured
//!   (sensing noise included, with exploring starts): an ordinary run in
//!   `<out>/training-<name>/` whose final policy becomes the basis policy;
//! - `lqr`: the discrete-time LQR gain of a Hybrid Control model.
//!
//! Training depends on the basis seeds alone, never on the run seed: the basis
//! policies are the "previously trained" ones that every meta-policy seed shares.
//! Their measurements (own map, mixed task) draw episodes from the run seed of the
//! experiment that made them, which the cache entry's `summary.json` records.

use std::path::Path;
use std::time::Instant;

use metapolicy_common::config::{
    BasisConfig, BasisKind, CompareConfig, ExperimentConfig, PolicyKind, ServiceConfig,
    TrainConfig, TrpoConfig,
};
use metapolicy_common::domains::{BasisMap, Domain, LqrTarget};
use metapolicy_common::evaluation::{OwnThreads, evaluate};
use metapolicy_common::policies::file::{PolicyFile, PolicyParameters};
use metapolicy_common::policies::lqr::{LqrPolicy, discrete_lqr};
use metapolicy_common::policies::q_lambda;
use metapolicy_common::seed::{self, stream};
use nalgebra::DMatrix;
use serde_json::json;
use tracing::info;

use super::train::{BasisReport, Made};
use crate::error::{Context, Error, Result};
use crate::experiment::Experiment;
use crate::run::BasisPolicies;
use crate::run::{Resume, RunOptions};
use crate::stop::Stop;
use crate::terminal::Bar;

/// Makes the basis policy `target` of `cfg` (LQR where the domain has a linear model,
/// else by `basis.kind`).
pub(super) fn make(
    cfg: &ExperimentConfig,
    target: &BasisMap,
    out: &Path,
    stop: &Stop,
) -> Result<Made> {
    match (&target.linear_model, cfg.basis.kind) {
        (Some(lqr), _) => make_lqr(cfg, target, lqr),
        (None, BasisKind::Trpo) => train_trpo(cfg, target, out, stop),
        (None, _) => train_rbf_q(cfg, target, stop),
    }
}

/// How a basis policy was made, for its file's metadata and its report.
struct Trained {
    trainer: &'static str,
    training: serde_json::Value,
    seconds: f64,
}

fn train_rbf_q(cfg: &ExperimentConfig, target: &BasisMap, stop: &Stop) -> Result<Made> {
    let mut domain = target.map.without_noise().build()?;
    let mut qcfg = cfg.basis.q_lambda.clone();
    qcfg.seed = seed::derive(qcfg.seed, &[stream::TRAINING, target.salt]);
    let started = Instant::now();
    let bar = Bar::episodes(&format!("basis {}", target.name), qcfg.episodes);
    let outcome = q_lambda::train_until(domain.as_mut(), &qcfg, &|episodes| {
        bar.set_position(episodes);
        stop.requested()
    })?;
    drop(bar);
    let seconds = started.elapsed().as_secs_f64();
    info!(name = %target.name, seconds, steps = outcome.steps, "trained rbf-q");
    let file = PolicyFile::new(
        target.name.clone(),
        domain.obs_dim(),
        domain.action_space().clone(),
        PolicyParameters::RbfQ(outcome.parameters),
    );
    let trained = Trained {
        trainer: "q-lambda",
        training: json!({ "steps": outcome.steps, "success_share_by_tenth": outcome.success_by_tenth }),
        seconds,
    };
    measure_on_own_map(cfg, file, trained, domain.as_ref(), target.salt)
}

/// The new-policy run that trains basis policy `target`.
fn trpo_basis_run(cfg: &ExperimentConfig, target: &BasisMap) -> ExperimentConfig {
    let t = &cfg.basis.trpo;
    ExperimentConfig {
        // A TOML integer is an i64, and the run's config is written as TOML.
        seed: seed::derive(t.seed, &[stream::TRAINING, target.salt]) & i64::MAX as u64,
        domain: target.map.with_exploring_starts(t.exploring_starts),
        basis: BasisConfig::default(),
        compare: CompareConfig::default(),
        service: ServiceConfig::default(),
        train: TrainConfig {
            policy: PolicyKind::New,
            network: t.network,
            iterations: t.iterations,
            batch_size: t.batch_size,
            local_workers: 1,
            // Speed only: any number of threads gives the same bits.
            update_threads: cfg.train.update_threads,
            ..TrainConfig::default()
        },
        trpo: TrpoConfig {
            step_size: t.step_size,
            ..TrpoConfig::default()
        },
        ..cfg.clone()
    }
}

/// Trains a new policy by TRPO on the target's map (one local worker, so two train
/// at once on two cores). Everything that shapes the policy comes from `[domain]` and
/// `[basis]`, the basis cache's key, and TRPO's defaults, never from the experiment's
/// own `[train]` or `[trpo]` (a meta run's `fvp_subsample` must not reach a cached
/// basis policy that another experiment then loads).
fn train_trpo(cfg: &ExperimentConfig, target: &BasisMap, out: &Path, stop: &Stop) -> Result<Made> {
    let t = &cfg.basis.trpo;
    let mut run = trpo_basis_run(cfg, target);
    let name = format!("training-{}", target.name);
    let dir = std::path::absolute(out.join(&name))
        .map_err(|e| Error::io(format!("resolving {}", out.display()), e))?;
    run.run.dir = Some(dir.clone());
    let experiment = Experiment::derived(name, run)?;
    let started = Instant::now();
    // Its directory is this code's own (decided not reusable, or a scratch one).
    let options = RunOptions {
        resume: Resume::No,
        overwrite: true,
        stop: stop.clone(),
        label: Some(format!("basis {}", target.name)),
        shared_port: None,
    };
    let summary = crate::run::run(&experiment, &BasisPolicies::default(), &options)
        .context(|| format!("training basis policy {} by TRPO", target.name))?;
    if summary.evaluation.is_none() {
        // Stopped by a signal: the policy is not trained, and is not kept.
        return Err(Error::Stopped {
            what: format!("basis policy {} was trained", target.name),
        });
    }
    let seconds = started.elapsed().as_secs_f64();
    info!(
        name = %target.name,
        seconds,
        steps = summary.env_steps,
        "trained a trpo basis policy"
    );
    let mut file = PolicyFile::load(&dir.join("policy.json"))?;
    file.name = target.name.clone();
    let trained = Trained {
        trainer: "trpo",
        training: json!({
            "iterations": summary.iterations,
            "steps": summary.env_steps,
            "final_batch_return": summary.final_average_return,
            "final_batch_success_rate": summary.final_success_rate,
            "network": t.network,
        }),
        seconds,
    };
    // Measured from the map's own starts, not the exploring ones.
    measure_on_own_map(
        cfg,
        file,
        trained,
        target.map.build()?.as_ref(),
        target.salt,
    )
}

/// Stamps `file` with its training and measures it on `own_map` over the basis
/// evaluation episodes.
fn measure_on_own_map(
    cfg: &ExperimentConfig,
    mut file: PolicyFile,
    trained: Trained,
    own_map: &dyn Domain,
    salt: u64,
) -> Result<Made> {
    let name = file.name.clone();
    file.metadata = json!({
        "trained_on": name,
        "trainer": trained.trainer,
        "training": trained.training,
    });
    let policy = file.build()?;
    let own_map = evaluate(
        own_map,
        policy.as_ref(),
        cfg.basis.evaluation_episodes,
        seed::derive(cfg.seed, &[stream::EVALUATION, salt]),
        &OwnThreads::all(),
    )?;
    let report = BasisReport {
        file: format!("{name}.policy.json"),
        name,
        kind: file.policy.kind().to_string(),
        training_seconds: trained.seconds,
        training: Some(trained.training),
        own_map,
        mixed_task: None,
    };
    Ok(Made {
        file,
        policy,
        report,
    })
}

/// The LQR controller of one Hybrid Control model, measured on a noiseless map with
/// that model everywhere.
fn make_lqr(cfg: &ExperimentConfig, target: &BasisMap, lqr: &LqrTarget) -> Result<Made> {
    let started = Instant::now();
    let a = DMatrix::from_iterator(2, 2, lqr.model.a.iter().copied());
    let b = DMatrix::from_iterator(2, 2, lqr.model.b.iter().copied());
    let identity = DMatrix::<f64>::identity(2, 2);
    let gain = discrete_lqr(&a, &b, &identity, &identity)
        .map_err(|e| Error::invalid(format!("the LQR gain of {}", target.name), e.to_string()))?;
    let policy = LqrPolicy::new(gain, lqr.u_max);
    let own = target.map.without_noise().build()?;
    let mut file = PolicyFile::new(
        target.name.clone(),
        own.obs_dim(),
        own.action_space().clone(),
        PolicyParameters::Lqr(policy.parameters()),
    );
    file.metadata = lqr.metadata.clone();
    let own_map = evaluate(
        own.as_ref(),
        &policy,
        cfg.basis.evaluation_episodes,
        seed::derive(cfg.seed, &[stream::EVALUATION, target.salt]),
        &OwnThreads::all(),
    )?;
    let report = BasisReport {
        name: target.name.clone(),
        file: format!("{}.policy.json", target.name),
        kind: "lqr".into(),
        training_seconds: started.elapsed().as_secs_f64(),
        training: None,
        own_map,
        mixed_task: None,
    };
    Ok(Made {
        file,
        policy: Box::new(policy),
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trpo_basis_run_takes_nothing_from_the_experiments_train_or_trpo() {
        let text = |extra: &str| {
            format!(
                "[domain]\nkind = \"car-sd\"\n[domain.noise]\nkind = \"gaussian\"\nprobability = 0.5\nstd = [0.2, 0.2, 0.03, 0.3142]\n[basis]\nkind = \"trpo\"\n{extra}"
            )
        };
        let parse = |t: &str| ExperimentConfig::from_toml(t, Path::new("x.toml")).unwrap();
        let plain = parse(&text(""));
        let tuned = parse(&text(
            "[train]\ndiscount = 0.9\ngae_lambda = 0.5\nhidden_sizes = [8]\nupdate_threads = 1\n[trpo]\nfvp_subsample = 0.25\ncg_damping = 0.1\nstep_size = 0.05\n",
        ));
        let recipe = plain.domain.basis_recipe().unwrap();
        for target in &recipe.policies {
            let (a, b) = (
                trpo_basis_run(&plain, target),
                trpo_basis_run(&tuned, target),
            );
            assert_eq!(a.trpo, b.trpo, "{}", target.name);
            assert_eq!(a.trpo.step_size, plain.basis.trpo.step_size);
            assert_eq!(b.train.update_threads, Some(1));
            let speed_only = TrainConfig {
                update_threads: None,
                ..b.train.clone()
            };
            assert_eq!(a.train, speed_only, "{}", target.name);
        }
    }
}
