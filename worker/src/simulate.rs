//! `worker simulate`: episodes of a domain driven by a list of actions, printed as
//! JSON lines, for users to script, debug and cross-check a domain, or to drive it
//! from another program over a pipe (each line is flushed as it is written).
//!
//! The first line (`"t": 0`) is the reset; then one line per action with the true
//! state, what a policy observes, the reward and the end flags. On standard input,
//! `reset [SEED]` starts another episode (without SEED: the last seed plus one).

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{Context, Result, bail};
use metapolicy_common::config::ExperimentConfig;
use metapolicy_common::domains::{Action, ActionSpace, Domain};
use serde_json::json;

pub fn run(config: &Path, seed: u64, actions: Option<&str>) -> Result<()> {
    let cfg = ExperimentConfig::load(config)?;
    let mut domain = cfg.domain.build()?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    domain.reset(seed);
    print_line(&mut out, domain.as_ref(), 0, None, None)?;
    let mut seed = seed;

    // Each action with where it came from, for error messages.
    let sources: Box<dyn Iterator<Item = Result<(String, String)>>> =
        match actions {
            Some(list) => {
                let separator = match domain.action_space() {
                    ActionSpace::Discrete { .. } => ',',
                    ActionSpace::Continuous { .. } => ';',
                };
                let items: Vec<_> = list
                    .split(separator)
                    .enumerate()
                    .filter(|(_, s)| !s.trim().is_empty())
                    .map(|(i, s)| Ok((format!("--actions item {}", i + 1), s.trim().to_string())))
                    .collect();
                Box::new(items.into_iter())
            }
            None => Box::new(std::io::stdin().lock().lines().enumerate().filter_map(
                |(i, line)| match line {
                    Ok(l) if l.trim().is_empty() => None,
                    Ok(l) => Some(Ok((format!("stdin line {}", i + 1), l.trim().to_string()))),
                    Err(e) => Some(Err(
                        anyhow::Error::new(e).context("reading actions from stdin"),
                    )),
                },
            )),
        };

    let mut ended_at = None;
    for source in sources {
        let (origin, text) = source?;
        if let Some(rest) = text.strip_prefix("reset") {
            let rest = rest.trim();
            seed = if rest.is_empty() {
                seed.wrapping_add(1)
            } else {
                rest.parse().with_context(|| {
                    format!("{origin}: `reset {rest}`: a seed is a whole number, 0 or more")
                })?
            };
            domain.reset(seed);
            ended_at = None;
            print_line(&mut out, domain.as_ref(), 0, None, None)?;
            continue;
        }
        if let Some(t) = ended_at {
            bail!(
                "{origin}: the episode already ended at step {t}; send `reset [SEED]` to start another"
            );
        }
        let action = parse_action(&text, domain.action_space())
            .with_context(|| format!("{origin}: `{text}`"))?;
        let outcome = domain
            .step(&action)
            .with_context(|| format!("{origin}: `{text}`"))?;
        print_line(
            &mut out,
            domain.as_ref(),
            domain.elapsed(),
            Some(&action),
            Some(outcome),
        )?;
        if outcome.done() {
            ended_at = Some(domain.elapsed());
        }
    }
    out.flush()?;
    Ok(())
}

fn parse_action(text: &str, space: &ActionSpace) -> Result<Action> {
    match space {
        ActionSpace::Discrete { .. } => {
            let a: i64 = text
                .parse()
                .with_context(|| "a discrete action must be a whole number")?;
            if a < 0 {
                bail!("action {a} is negative");
            }
            Ok(Action::Discrete(a as usize))
        }
        ActionSpace::Continuous { .. } => {
            let parts: Result<Vec<f64>, _> = text
                .split([',', ' '])
                .filter(|s| !s.is_empty())
                .map(str::parse::<f64>)
                .collect();
            Ok(Action::Continuous(parts.context(
                "a continuous action is numbers separated by ',' or spaces",
            )?))
        }
    }
}

fn print_line(
    out: &mut impl Write,
    domain: &dyn Domain,
    t: usize,
    action: Option<&Action>,
    outcome: Option<metapolicy_common::domains::StepOutcome>,
) -> Result<()> {
    let line = json!({
        "t": t,
        "action": action,
        "state": domain.state(),
        "observation": domain.observation(),
        "region": domain.region(),
        "reward": outcome.map(|o| o.reward),
        "terminated": outcome.is_some_and(|o| o.terminated),
        "truncated": outcome.is_some_and(|o| o.truncated),
        "success": domain.succeeded(),
    });
    writeln!(out, "{line}")?;
    // Line by line: a program reading the pipe sees each step as it happens.
    out.flush()?;
    Ok(())
}
