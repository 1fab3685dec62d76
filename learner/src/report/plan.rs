//! Which runs a report needs and how they are carried out: every (experiment, seed)
//! of the suite becomes an [`Experiment`] in memory with its own run directory; runs
//! an earlier report finished with the same config are reused; the rest run
//! `--jobs` at once (each with the cores shared out for its TRPO updates, unless its
//! config sets `train.update_threads`), longest expected first, their basis
//! policies made first, `--jobs` experiments at a time.

use std::collections::HashSet;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use metapolicy_common::config::{ExperimentConfig, Overrides};
use tracing::info;

use super::suite::Suite;
use crate::error::{Context, Error, Result};
use crate::experiment::Experiment;
use crate::run::RunOptions;
use crate::service::SharedPort;
use crate::stop::Stop;
use crate::terminal::Bar;

/// One (experiment, seed) of the suite.
pub struct PlannedRun {
    /// Index into the suite's experiments.
    pub experiment: usize,
    pub seed: u64,
    pub name: String,
    pub run: Experiment,
    /// Whether an earlier report finished this run with the same config.
    pub reusable: bool,
}

impl PlannedRun {
    pub fn dir(&self) -> &Path {
        &self.run.run_dir
    }
}

/// Every run of `suite` (`quick`: its quick experiments, fewer iterations), with run
/// directories under `out/runs/`.
pub fn plan(
    suite: &Suite,
    suite_path: &Path,
    quick: bool,
    overrides: &Overrides,
    out: &Path,
) -> Result<Vec<PlannedRun>> {
    let base = suite_path.parent().unwrap_or(Path::new("."));
    let mut plan = Vec::new();
    for (experiment, e) in suite.experiment.iter().enumerate() {
        if quick && !e.quick {
            continue;
        }
        let source = Experiment::load_with(&base.join(&e.config), overrides)
            .context(|| format!("experiment {}", e.name))?;
        let seeds = if quick {
            suite.quick.seeds
        } else {
            e.seeds.unwrap_or(suite.seeds)
        };
        for seed in 0..seeds {
            let mut cfg = source.config.clone();
            cfg.seed = seed;
            if quick {
                let scaled = (cfg.train.iterations as f64 * suite.quick.iterations_scale).round();
                cfg.train.iterations = (scaled as usize).max(5);
                if let Some(f) = cfg.train.fine_tune.as_mut() {
                    let scaled = (f.iterations as f64 * suite.quick.iterations_scale).round();
                    f.iterations = (scaled as usize).max(5);
                }
            }
            let run_dir = out.join("runs").join(&e.name).join(format!("seed-{seed}"));
            cfg.run.dir = Some(
                std::path::absolute(&run_dir)
                    .map_err(|err| Error::io(format!("resolving {}", run_dir.display()), err))?,
            );
            // The same run as a finished one when their results tables agree (the
            // address it served on, its thread counts and its directories do not
            // count): the rule a run's own directory guard applies.
            let results = cfg.results_toml();
            let reusable = ExperimentConfig::load(&run_dir.join("config.toml"))
                .is_ok_and(|done| done.results_toml() == results)
                && crate::run::summary::is_finished_intact(&run_dir)
                    .context(|| format!("experiment {} seed {seed}", e.name))?;
            plan.push(PlannedRun {
                experiment,
                seed,
                name: e.name.clone(),
                run: Experiment::derived(format!("{}-seed-{seed}", e.name), cfg)?,
                reusable,
            });
        }
    }
    Ok(plan)
}

/// An experiment left out of a report because its environment's server does not
/// start on this machine.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Skipped {
    pub experiment: String,
    /// Its runs left unmade (finished ones are still reported).
    pub runs: usize,
    pub reason: String,
}

/// Leaves out the runs still to make of each experiment whose external environment
/// cannot be started or reached here (its Python side not installed, say), so the
/// rest of the report goes on and says what it skipped and why. Any other error
/// (a bad setting, an unknown registered domain) stops the report. Finished runs
/// are kept: reading them needs no environment.
pub fn without_unavailable(plan: Vec<PlannedRun>) -> Result<(Vec<PlannedRun>, Vec<Skipped>)> {
    let mut skipped: Vec<Skipped> = Vec::new();
    let mut probed: HashSet<usize> = HashSet::new();
    for r in plan.iter().filter(|r| !r.reusable) {
        if !probed.insert(r.experiment) {
            continue;
        }
        match r.run.config.domain.build() {
            Ok(_) => {}
            Err(e @ metapolicy_common::Error::Environment { .. }) => {
                tracing::warn!(experiment = %r.name, "skipped: its environment does not start here: {e}");
                skipped.push(Skipped {
                    experiment: r.name.clone(),
                    runs: plan
                        .iter()
                        .filter(|p| !p.reusable && p.experiment == r.experiment)
                        .count(),
                    reason: e.to_string(),
                });
            }
            Err(e) => return Err(Error::from(e)).context(|| format!("experiment {}", r.name)),
        }
    }
    let plan = plan
        .into_iter()
        .filter(|r| r.reusable || !skipped.iter().any(|s| s.experiment == r.name))
        .collect();
    Ok((plan, skipped))
}

/// `--check`: what the plan would run, experiment by experiment.
pub fn describe(plan: &[PlannedRun], out: &Path) -> String {
    let mut experiments: Vec<(&str, usize, usize)> = Vec::new();
    for r in plan {
        match experiments.iter_mut().find(|e| e.0 == r.name) {
            Some(e) => {
                e.1 += 1;
                e.2 += usize::from(r.reusable);
            }
            None => experiments.push((&r.name, 1, usize::from(r.reusable))),
        }
    }
    let mut text = format!(
        "# the suite and its {} experiments' configs are valid; runs go under {}\n",
        experiments.len(),
        out.join("runs").display()
    );
    for (name, runs, reusable) in &experiments {
        text.push_str(&format!(
            "{name}: {runs} seed(s), {} to run, {reusable} finished and reusable\n",
            runs - reusable
        ));
    }
    let reusable = plan.iter().filter(|r| r.reusable).count();
    text.push_str(&format!(
        "# {} run(s) to make, {reusable} to reuse\n",
        plan.len() - reusable
    ));
    text
}

/// Runs the runs that are not reusable, `jobs` at once; remote workers on `listen`
/// help every run going (one port the runs share). The first failure stops the
/// others and is returned.
pub fn execute(
    plan: &[PlannedRun],
    jobs: usize,
    listen: Option<&str>,
    stop: &Stop,
) -> Result<usize> {
    let pending: Vec<&PlannedRun> = plan.iter().filter(|r| !r.reusable).collect();
    // A run that would serve the network without a token is refused before any runs.
    for r in &pending {
        let served = r.run.clone().listening_on(listen.map(String::from))?;
        crate::service::check_exposure(&served.config)
            .context(|| format!("experiment {} seed {}", r.name, r.seed))?;
    }
    let slots = jobs.min(pending.len().max(1));
    // A run that serves remote workers on its config's own address (its `[service]
    // listen`) cannot have it while another such run does; the report's port
    // (`--listen`) replaces it. A run without local workers waits for its own
    // `min_workers`: runs at once would share the workers out and could all wait.
    if slots > 1
        && let Some(r) = pending.iter().find(|r| {
            let c = &r.run.config;
            (listen.is_none() && c.service.listen.is_some()) || c.train.local_workers == 0
        })
    {
        return Err(Error::invalid(
            "--jobs",
            format!(
                "experiment {} serves remote workers on its config's own address, which \
                 runs at once cannot share: run the report with --jobs 1 (or give the \
                 experiments local workers and serve with --listen)",
                r.name
            ),
        ));
    }

    let port = match listen {
        Some(addr) if !pending.is_empty() => Some(Arc::new(shared_port(addr, &pending, slots)?)),
        _ => None,
    };

    // Basis policies first, `slots` experiments at once (runs of one basis set share
    // a cache entry, whose lock makes the second wait for the first).
    let basis = obtain_basis(&pending, slots, stop)?;
    // The longest runs first, so the last ones to finish are short (results do not
    // depend on the order: every run is deterministic).
    let mut pending = pending;
    pending.sort_by(|a, b| {
        let cost = |r: &PlannedRun| super::shard::expected_cost(&r.run.config);
        cost(b).total_cmp(&cost(a))
    });
    // Every run of the report, those reused included, so that "runs k of n" counts
    // as the report does; made after the basis policies, so its ETA is of runs.
    let overall = Bar::runs(plan.len(), plan.len() - pending.len());
    // The cores shared out between the runs at once, so their updates do not
    // oversubscribe them (the results do not depend on it).
    let cores = metapolicy_common::evaluation::available_threads();
    let update_threads = (cores / slots).clamp(1, 256);
    let outcome = at_once(&pending, slots, stop, |slot, r| {
        // On a terminal, the run's bar says so.
        if crate::terminal::shows_bars() {
            tracing::debug!(experiment = %r.name, seed = r.seed, "running");
        } else {
            info!(experiment = %r.name, seed = r.seed, "running");
        }
        let job = JobSlot {
            port: port.clone(),
            update_threads,
            // One port: the runs of the first slot serve the metrics.
            metrics: slot == 0,
        };
        run_one(r, &basis[&r.experiment], &job, stop)?;
        overall.inc();
        Ok(())
    });
    drop(overall);
    outcome?;
    if stop.requested() {
        return Err(Error::Stopped {
            what: "every run finished; run the report again to continue".into(),
        });
    }
    Ok(pending.len())
}

/// The basis policies of each experiment of `pending`, made `slots` at once; the
/// first failure stops the others and is returned.
fn obtain_basis(
    pending: &[&PlannedRun],
    slots: usize,
    stop: &Stop,
) -> Result<std::collections::HashMap<usize, crate::run::BasisPolicies>> {
    let mut seen = HashSet::new();
    let experiments: Vec<&PlannedRun> = pending
        .iter()
        .copied()
        .filter(|r| seen.insert(r.experiment))
        .collect();
    let made = Mutex::new(std::collections::HashMap::new());
    at_once(&experiments, slots, stop, |_, r| {
        info!(experiment = %r.name, "basis policies");
        let set = crate::basis::obtain(&r.run, stop)
            .context(|| format!("basis policies of experiment {}", r.name))?;
        made.lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(r.experiment, set);
        Ok(())
    })?;
    let made = made.into_inner().unwrap_or_else(|p| p.into_inner());
    if made.len() < experiments.len() {
        return Err(Error::Stopped {
            what: "every basis policy was made; run the report again to continue".into(),
        });
    }
    Ok(made)
}

/// `work` on each of `items`, `slots` threads taking the next one (the thread's
/// slot is given) until none is left or `stop` is asked for; the first failure
/// asks the others to stop and is returned.
fn at_once<T: Sync>(
    items: &[T],
    slots: usize,
    stop: &Stop,
    work: impl Fn(usize, &T) -> Result<()> + Sync,
) -> Result<()> {
    let next = AtomicUsize::new(0);
    let failure: Mutex<Option<Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for slot in 0..slots.min(items.len()) {
            let (next, failure, work) = (&next, &failure, &work);
            s.spawn(move || {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(item) = items.get(k) else { break };
                    if stop.requested() {
                        break;
                    }
                    if let Err(e) = work(slot, item) {
                        failure
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .get_or_insert(e);
                        stop.request();
                        break;
                    }
                }
            });
        }
    });
    match failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The port every run of the report takes remote workers on (`--listen`). Runs
/// that share it must ask workers for the same token and TLS identity.
fn shared_port(addr: &str, pending: &[&PlannedRun], slots: usize) -> Result<SharedPort> {
    let first = &pending[0].run.config;
    let wanted = crate::service::credentials(first)?;
    let mut differing = None;
    for r in pending {
        if crate::service::credentials(&r.run.config)? != wanted {
            differing = Some(r);
            break;
        }
    }
    if let Some(other) = differing {
        return Err(Error::invalid(
            "--listen",
            format!(
                "experiments {} and {} ask workers for different [service] tokens or TLS \
                 identities, which one port cannot: give them the same ones",
                pending[0].name, other.name
            ),
        ));
    }
    let parsed: std::net::SocketAddr = addr
        .parse()
        .map_err(|_| Error::invalid("--listen", format!("`{addr}` is not an address")))?;
    // Every job slot's run may take its own max_workers at once.
    let max_workers = pending
        .iter()
        .map(|r| r.run.config.service.max_workers)
        .max()
        .unwrap_or(1)
        * slots;
    let port = SharedPort::bind(parsed, crate::service::tls_of(first)?, max_workers)?;
    info!(addr = %port.addr(), "serving rollout workers for every run of the report");
    Ok(port)
}

/// What a job slot gives the runs it makes.
struct JobSlot {
    /// Take remote workers on the report's port (`--listen`).
    port: Option<Arc<SharedPort>>,
    update_threads: usize,
    /// Serve the config's `service.metrics_listen` (first slot only: runs at once
    /// cannot share its port).
    metrics: bool,
}

fn run_one(
    r: &PlannedRun,
    basis: &crate::run::BasisPolicies,
    slot: &JobSlot,
    stop: &Stop,
) -> Result<()> {
    let what = || format!("experiment {} seed {}", r.name, r.seed);
    // Runs at once log side by side: each line says whose it is.
    let _span = tracing::info_span!("run", experiment = %r.name, seed = r.seed).entered();
    let mut experiment = r.run.clone();
    if slot.port.is_some() {
        // The report's port replaces the config's own.
        experiment.config.service.listen = None;
    }
    experiment
        .config
        .train
        .update_threads
        .get_or_insert(slot.update_threads);
    if !slot.metrics {
        experiment.config.service.metrics_listen = None;
    }
    // Its directory is this code's own (decided not reusable, or a scratch one): a
    // run of this config that an earlier report left unfinished continues, any
    // other is replaced.
    let options = RunOptions {
        resume: crate::run::unless_told(&experiment.run_dir, &experiment.config),
        overwrite: true,
        stop: stop.clone(),
        label: Some(format!("{} seed {}", r.name, r.seed)),
        shared_port: slot.port.clone(),
    };
    let summary = crate::run::run(&experiment, basis, &options).context(what)?;
    match summary.evaluation {
        Some(_) => Ok(()),
        None => Err(Error::Stopped {
            what: format!("{} finished", what()),
        }),
    }
}
