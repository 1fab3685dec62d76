//! `learner train-basis`: make an experiment's basis policies and measure them.
//!
//! - Car-SD: a policy on a D1-only map and one on a D2-only map; each is measured on
//!   its own map and on the split-dynamics task, and so is the oracle composition
//!   (D1's policy inside the slip region, D2's outside).
//! - Car-Barrier: the one viable policy, measured on the room.
//!
//! Car policies are `rbf-q` (Q(lambda), on noiseless maps) or, with `basis.kind =
//! "trpo"`, networks trained by this system's TRPO on the maps as configured, sensing
//! noise included (the GRU basis policies of the noise experiment).
//! - Hybrid Control: the LQR gain of every model; each controller is measured on a map
//!   with its model everywhere and on the partitioned map, and so is the oracle
//!   composition (each region's own controller).
//!
//! Writes `<name>.policy.json` per policy and `summary.json` with every rate.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use common::config::{
    BasisConfig, BasisKind, CompareConfig, ExperimentConfig, PolicyKind, ServiceConfig,
    write_atomically,
};
use common::domains::car_sd::{CarSdConfig, SplitDynamics};
use common::domains::hybrid::{HybridConfig, HybridWorld};
use common::domains::{Domain, DomainConfig};
use common::evaluation::{EvaluationSummary, evaluate, evaluate_region_matched};
use common::policies::Policy;
use common::policies::file::{PolicyFile, PolicyParameters};
use common::policies::lqr::{LqrPolicy, discrete_lqr};
use common::policies::q_lambda;
use common::seed::{self, stream};
use nalgebra::DMatrix;
use serde::Serialize;
use serde_json::json;
use tracing::info;

/// One trained basis policy and its measurements.
#[derive(Serialize)]
struct BasisReport {
    name: String,
    file: String,
    kind: &'static str,
    training_seconds: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    training: Option<serde_json::Value>,
    own_map: EvaluationSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    mixed_task: Option<EvaluationSummary>,
}

#[derive(Serialize)]
struct Summary {
    domain: &'static str,
    seed: u64,
    evaluation_episodes: usize,
    policies: Vec<BasisReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    region_matched_composition: Option<EvaluationSummary>,
    /// The conditions of SPEC 3.2 / 3.4, with whether each holds.
    criteria: Vec<Criterion>,
    total_seconds: f64,
}

#[derive(Serialize)]
struct Criterion {
    what: String,
    measured: f64,
    bound: f64,
    holds: bool,
}

impl Criterion {
    fn at_least(what: impl Into<String>, measured: f64, bound: f64) -> Self {
        Criterion {
            what: what.into(),
            measured,
            bound,
            holds: measured >= bound,
        }
    }

    fn below(what: impl Into<String>, measured: f64, bound: f64) -> Self {
        Criterion {
            what: what.into(),
            measured,
            bound,
            holds: measured < bound,
        }
    }
}

/// `learner train-basis`: trains, then writes the policy files and the summary.
pub fn run(config_path: &Path, out: &Path) -> Result<()> {
    let cfg = ExperimentConfig::load(config_path)?;
    let (files, _) =
        train_and_save(&cfg, out).with_context(|| format!("{}", config_path.display()))?;
    info!(policies = files.len(), dir = %out.display(), "wrote the basis policies");
    Ok(())
}

/// Trains the experiment's basis policies and writes them and `summary.json` to `out`.
pub fn train_and_save(
    cfg: &ExperimentConfig,
    out: &Path,
) -> Result<(Vec<PolicyFile>, serde_json::Value)> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("creating output directory {}", out.display()))?;
    let (files, summary) = train(cfg, out)?;
    for f in &files {
        f.save(&out.join(format!("{}.policy.json", f.name)))?;
    }
    let summary = serde_json::to_value(&summary)?;
    write_atomically(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    Ok((files, summary))
}

/// Trains (or computes, for LQR) the basis policies of `cfg` and measures them;
/// `out` holds the training runs of `trpo` policies.
fn train(cfg: &ExperimentConfig, out: &Path) -> Result<(Vec<PolicyFile>, Summary)> {
    let started = Instant::now();
    let (files, mut summary) = match &cfg.domain {
        DomainConfig::CarSd(sd) => car_sd(cfg, sd, out)?,
        DomainConfig::CarBarrier(_) => car_barrier(cfg, out)?,
        DomainConfig::Hybrid(h) => hybrid(cfg, h)?,
        DomainConfig::Rccar(_) => bail!(
            "train-basis has no basis-policy recipe for `rccar` (it is RLPy's room for cross-checks); use car-sd, car-barrier or hybrid"
        ),
    };
    summary.total_seconds = started.elapsed().as_secs_f64();
    for c in &summary.criteria {
        info!(
            holds = c.holds,
            measured = c.measured,
            bound = c.bound,
            "{}",
            c.what
        );
    }
    Ok((files, summary))
}

/// The basis policies of `cfg`: from `cache/<key>/` when an earlier run trained them
/// with the same domain and basis config, else trained now and stored there. Also
/// returns that directory (its `summary.json` measures the policies).
pub fn load_or_train(
    cfg: &ExperimentConfig,
    cache: &Path,
) -> Result<(Vec<PolicyFile>, std::path::PathBuf)> {
    // The run seed is not part of the key: basis training depends on the basis seed
    // alone, so every meta-policy seed shares one set of basis policies.
    #[derive(Serialize)]
    struct Key<'a> {
        domain: &'a DomainConfig,
        basis: &'a common::config::BasisConfig,
    }
    // Distractors are not trained: the same trained policies serve every count.
    let basis = common::config::BasisConfig {
        distractors: 0,
        ..cfg.basis.clone()
    };
    let text = toml::to_string(&Key {
        domain: &cfg.domain,
        basis: &basis,
    })?;
    let dir = cache.join(format!("{:016x}", fnv1a(text.as_bytes())));
    let index = dir.join("policies.txt");
    // Runs started together (a report, two terminals) wait for the one training
    // these policies instead of training them into the same files at once.
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating basis cache {}", dir.display()))?;
    let lock = std::fs::File::create(dir.join(".lock"))
        .with_context(|| format!("creating {}", dir.join(".lock").display()))?;
    match lock.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            info!(dir = %dir.display(), "another run is making these basis policies: waiting for it");
            lock.lock()
                .with_context(|| format!("locking basis cache {}", dir.display()))?;
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking basis cache {}", dir.display()));
        }
    }
    if let Ok(names) = std::fs::read_to_string(&index) {
        let files: Result<Vec<_>> = names
            .lines()
            .map(|n| Ok(PolicyFile::load(&dir.join(n))?))
            .collect();
        if let Ok(files) = files {
            info!(dir = %dir.display(), "loaded cached basis policies");
            return Ok((files, dir));
        }
    }
    info!(dir = %dir.display(), "training basis policies (not cached yet)");
    let (files, _) = train_and_save(cfg, &dir)?;
    std::fs::write(dir.join("key.toml"), text)?;
    let names: Vec<String> = files
        .iter()
        .map(|f| format!("{}.policy.json", f.name))
        .collect();
    write_atomically(&index, names.join("\n").as_bytes())?;
    Ok((files, dir))
}

/// The dynamics each basis policy of `cfg`'s recipe was trained in, in the recipe's
/// order (for the transition estimator). Car-SD: its D1 and D2 maps; Hybrid: each
/// model's own map; Car-Barrier: its one map, for every policy (the random
/// distractors were trained nowhere).
pub fn training_domains(cfg: &ExperimentConfig, policies: usize) -> Result<Vec<Box<dyn Domain>>> {
    let noiseless = |mut d: DomainConfig| {
        match &mut d {
            DomainConfig::CarSd(c) => c.noise = None,
            DomainConfig::Hybrid(h) => h.noise = None,
            DomainConfig::CarBarrier(b) => b.noise = None,
            DomainConfig::Rccar(_) => {}
        }
        d
    };
    Ok(match &cfg.domain {
        DomainConfig::CarSd(sd) => [SplitDynamics::D1, SplitDynamics::D2]
            .into_iter()
            .cycle()
            .take(policies)
            .map(|dynamics| {
                Box::new(
                    CarSdConfig {
                        dynamics,
                        noise: None,
                        ..sd.clone()
                    }
                    .build(),
                ) as Box<dyn Domain>
            })
            .collect(),
        DomainConfig::Hybrid(h) => (0..policies)
            .map(|i| {
                Box::new(
                    HybridConfig {
                        single_model: Some(i as i64 % h.models.max(1)),
                        noise: None,
                        ..h.clone()
                    }
                    .build(),
                ) as Box<dyn Domain>
            })
            .collect(),
        other => {
            let d = noiseless(other.clone()).build()?;
            (0..policies).map(|_| d.box_clone()).collect()
        }
    })
}

/// FNV-1a, 64 bits: a stable hash for cache keys (std's hasher is not stable).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
/// Trains an rbf-q policy on `domain` and measures it there.
fn train_rbf_q(
    cfg: &ExperimentConfig,
    name: &str,
    domain: &mut dyn Domain,
    salt: u64,
) -> Result<(PolicyFile, Box<dyn Policy>, BasisReport)> {
    // Training depends on the basis seed alone, not on the run seed: the basis
    // policies are the "previously trained" ones that every meta-policy seed shares.
    let mut qcfg = cfg.basis.q_lambda.clone();
    qcfg.seed = seed::derive(qcfg.seed, &[stream::TRAINING, salt]);
    let started = Instant::now();
    let outcome = q_lambda::train(domain, &qcfg)?;
    let seconds = started.elapsed().as_secs_f64();
    info!(name, seconds, steps = outcome.steps, "trained rbf-q");
    let file = PolicyFile::new(
        name,
        domain.obs_dim(),
        domain.action_space().clone(),
        PolicyParameters::RbfQ(outcome.parameters),
    );
    let training =
        json!({ "steps": outcome.steps, "success_share_by_tenth": outcome.success_by_tenth });
    let trained = Trained {
        trainer: "q-lambda",
        training,
        seconds,
    };
    measure_on_own_map(cfg, file, trained, domain, salt)
}

/// How a basis policy was trained, for its file's metadata and its report.
struct Trained {
    trainer: &'static str,
    training: serde_json::Value,
    seconds: f64,
}

/// Stamps `file` with its training and measures it on `own_map` over the basis
/// evaluation episodes.
fn measure_on_own_map(
    cfg: &ExperimentConfig,
    mut file: PolicyFile,
    trained: Trained,
    own_map: &dyn Domain,
    salt: u64,
) -> Result<(PolicyFile, Box<dyn Policy>, BasisReport)> {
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
    )?;
    let report = BasisReport {
        file: format!("{name}.policy.json"),
        name,
        kind: file.policy.kind(),
        training_seconds: trained.seconds,
        training: Some(trained.training),
        own_map,
        mixed_task: None,
    };
    Ok((file, policy, report))
}

/// Trains a new policy by TRPO on `map` and measures it there. The training is an
/// ordinary run of this system (one local worker, so two train at once on two
/// cores) in `out/training-<name>/`, whose final policy becomes the basis policy.
fn train_trpo(
    cfg: &ExperimentConfig,
    name: &str,
    map: DomainConfig,
    salt: u64,
    out: &Path,
) -> Result<(PolicyFile, Box<dyn Policy>, BasisReport)> {
    let t = &cfg.basis.trpo;
    let mut training_map = map.clone();
    match &mut training_map {
        DomainConfig::CarSd(c) => c.exploring_starts = t.exploring_starts,
        DomainConfig::CarBarrier(c) => c.exploring_starts = t.exploring_starts,
        DomainConfig::Hybrid(_) | DomainConfig::Rccar(_) => {}
    }
    let mut run = ExperimentConfig {
        // A TOML integer is an i64, and the run's config is written as TOML.
        seed: seed::derive(t.seed, &[stream::TRAINING, salt]) & i64::MAX as u64,
        domain: training_map,
        basis: BasisConfig::default(),
        compare: CompareConfig::default(),
        service: ServiceConfig::default(),
        ..cfg.clone()
    };
    run.train.policy = PolicyKind::New;
    run.train.network = t.network;
    run.train.iterations = t.iterations;
    run.train.batch_size = t.batch_size;
    run.train.local_workers = 1;
    run.train.map_at.clear();
    run.trpo.step_size = t.step_size;
    let dir = std::path::absolute(out.join(format!("training-{name}")))?;
    run.run.dir = Some(dir.clone());
    let config_path = out.join(format!("training-{name}.toml"));
    write_atomically(&config_path, run.to_toml().as_bytes())?;
    let started = Instant::now();
    let summary = crate::experiment::run(
        &config_path,
        crate::experiment::Resume::No,
        None,
        Arc::new(AtomicBool::new(false)),
    )
    .with_context(|| format!("training basis policy {name} by TRPO"))?;
    let seconds = started.elapsed().as_secs_f64();
    info!(
        name,
        seconds,
        steps = summary.env_steps,
        "trained a trpo basis policy"
    );
    let mut file = PolicyFile::load(&dir.join("policy.json"))?;
    file.name = name.into();
    let training = json!({
        "iterations": summary.iterations,
        "steps": summary.env_steps,
        "final_batch_return": summary.final_average_return,
        "final_batch_success_rate": summary.final_success_rate,
        "network": t.network,
    });
    let trained = Trained {
        trainer: "trpo",
        training,
        seconds,
    };
    // Measured from the map's own starts, not the exploring ones.
    measure_on_own_map(cfg, file, trained, map.build()?.as_ref(), salt)
}

fn car_sd(
    cfg: &ExperimentConfig,
    sd: &CarSdConfig,
    out: &Path,
) -> Result<(Vec<PolicyFile>, Summary)> {
    // rbf-q learns on noiseless maps; trpo policies on the noisy ones, since they
    // are the history-dependent policies of the noise experiment.
    let map = |dynamics| CarSdConfig {
        dynamics,
        noise: match cfg.basis.kind {
            BasisKind::Trpo => sd.noise.clone(),
            _ => None,
        },
        ..sd.clone()
    };
    let train_one = |name: &str, dynamics, salt| match cfg.basis.kind {
        BasisKind::Trpo => train_trpo(cfg, name, DomainConfig::CarSd(map(dynamics)), salt, out),
        _ => train_rbf_q(cfg, name, &mut map(dynamics).build(), salt),
    };
    let mixed = sd.build();
    // The two basis policies train at once, one per core.
    let (first, second) = std::thread::scope(|s| {
        let d1 = s.spawn(|| train_one("car-sd-d1", SplitDynamics::D1, 1));
        let d2 = s.spawn(|| train_one("car-sd-d2", SplitDynamics::D2, 2));
        (d1.join(), d2.join())
    });
    let (f1, p1, mut r1) = first.map_err(|_| anyhow::anyhow!("training thread panicked"))??;
    let (f2, p2, mut r2) = second.map_err(|_| anyhow::anyhow!("training thread panicked"))??;
    let n = cfg.basis.evaluation_episodes;
    let mixed_seed = seed::derive(cfg.seed, &[stream::EVALUATION, 0]);
    r1.mixed_task = Some(evaluate(&mixed, p1.as_ref(), n, mixed_seed)?);
    r2.mixed_task = Some(evaluate(&mixed, p2.as_ref(), n, mixed_seed)?);
    // Region 0 is the slip (D1) region, region 1 the steering-bias (D2) one.
    let composed = evaluate_region_matched(&mixed, &[p1.as_ref(), p2.as_ref()], n, mixed_seed)?;
    let mut criteria = Vec::new();
    for r in [&r1, &r2] {
        criteria.push(Criterion::at_least(
            format!("{} reaches the goal on its own map", r.name),
            r.own_map.success_rate,
            0.9,
        ));
        let mixed = r.mixed_task.as_ref().map_or(0.0, |m| m.success_rate);
        criteria.push(Criterion::below(
            format!("{} alone on the split-dynamics task", r.name),
            mixed,
            0.4,
        ));
    }
    criteria.push(Criterion::at_least(
        "the region-matched composition on the split-dynamics task",
        composed.success_rate,
        0.9,
    ));
    let summary = Summary {
        domain: "car-sd",
        seed: cfg.seed,
        evaluation_episodes: n,
        policies: vec![r1, r2],
        region_matched_composition: Some(composed),
        criteria,
        total_seconds: 0.0,
    };
    Ok((vec![f1, f2], summary))
}

fn car_barrier(cfg: &ExperimentConfig, out: &Path) -> Result<(Vec<PolicyFile>, Summary)> {
    let name = "car-barrier-viable";
    let (file, _, report) = match cfg.basis.kind {
        BasisKind::Trpo => train_trpo(cfg, name, cfg.domain.clone(), 1, out)?,
        _ => train_rbf_q(cfg, name, cfg.domain.build()?.as_mut(), 1)?,
    };
    let criteria = vec![Criterion::at_least(
        "car-barrier-viable reaches the goal",
        report.own_map.success_rate,
        0.9,
    )];
    let summary = Summary {
        domain: "car-barrier",
        seed: cfg.seed,
        evaluation_episodes: cfg.basis.evaluation_episodes,
        policies: vec![report],
        region_matched_composition: None,
        criteria,
        total_seconds: 0.0,
    };
    Ok((vec![file], summary))
}

fn hybrid(cfg: &ExperimentConfig, h: &HybridConfig) -> Result<(Vec<PolicyFile>, Summary)> {
    let world = HybridWorld::generate(h);
    let partitioned = h.build();
    let n = cfg.basis.evaluation_episodes;
    let identity = DMatrix::<f64>::identity(2, 2);
    let mut controllers: Vec<Box<dyn Policy>> = Vec::new();
    let mut files = Vec::new();
    let mut reports = Vec::new();
    let mut criteria = Vec::new();
    let mixed_seed = seed::derive(cfg.seed, &[stream::EVALUATION, 0]);
    for (i, model) in world.models.iter().enumerate() {
        let started = Instant::now();
        let a = DMatrix::from_iterator(2, 2, model.a.iter().copied());
        let b = DMatrix::from_iterator(2, 2, model.b.iter().copied());
        let gain =
            discrete_lqr(&a, &b, &identity, &identity).with_context(|| format!("model {i}"))?;
        let policy = LqrPolicy::new(gain, h.u_max);
        let name = format!("hybrid-lqr-{i}");
        let mut file = PolicyFile::new(
            &name,
            2,
            partitioned.action_space().clone(),
            PolicyParameters::Lqr(policy.parameters()),
        );
        file.metadata =
            json!({ "model": i, "psi_deg": model.psi.to_degrees(), "map_seed": h.map_seed });
        let file_name = format!("{name}.policy.json");
        files.push(file);
        let own = HybridConfig {
            single_model: Some(i as i64),
            noise: None,
            ..h.clone()
        }
        .build();
        let own_map = evaluate(
            &own,
            &policy,
            n,
            seed::derive(cfg.seed, &[stream::EVALUATION, 1 + i as u64]),
        )?;
        let mixed = evaluate(&partitioned, &policy, n, mixed_seed)?;
        criteria.push(Criterion::at_least(
            format!("{name} reaches the goal on its own model's map"),
            own_map.success_rate,
            0.9,
        ));
        criteria.push(Criterion::below(
            format!("{name} alone on the partitioned map (at most 20%)"),
            mixed.success_rate,
            0.2 + 1e-12,
        ));
        reports.push(BasisReport {
            name,
            file: file_name,
            kind: "lqr",
            training_seconds: started.elapsed().as_secs_f64(),
            training: None,
            own_map,
            mixed_task: Some(mixed),
        });
        controllers.push(Box::new(policy));
    }
    let partition = h.partition_psi_deg.len();
    let refs: Vec<&dyn Policy> = controllers
        .iter()
        .take(partition)
        .map(|p| p.as_ref())
        .collect();
    let composed = evaluate_region_matched(&partitioned, &refs, n, mixed_seed)?;
    criteria.push(Criterion::at_least(
        "the region-matched composition on the partitioned map",
        composed.success_rate,
        0.9,
    ));
    let summary = Summary {
        domain: "hybrid",
        seed: cfg.seed,
        evaluation_episodes: n,
        policies: reports,
        region_matched_composition: Some(composed),
        criteria,
        total_seconds: 0.0,
    };
    Ok((files, summary))
}
