//! The protocol's messages, converted and checked: a spec must describe a usable
//! environment, and every observation must fit its spec (errors name the field).

use metapolicy_common::domains::external::{EnvironmentSpec, EnvironmentState};
use metapolicy_common::domains::{Action, ActionSpace, MAX_OBSERVATION};

use super::PROTOCOL_VERSION;
use crate::environment_v1 as pb;

/// The longest episode a spec may declare (a config's horizon has the same limit).
const MAX_HORIZON: u32 = 10_000_000;
/// The most discrete actions a spec may declare (a network's output layer).
const MAX_ACTIONS: u32 = 65_536;
/// The largest observation a spec may declare (values, flattened).
const MAX_OBSERVATION_DIM: usize = 1 << 20;

pub fn action_to_message(action: &Action) -> pb::Action {
    pb::Action {
        kind: Some(match action {
            Action::Discrete(a) => pb::action::Kind::Discrete(*a as u32),
            Action::Continuous(u) => pb::action::Kind::Continuous(pb::Vector { values: u.clone() }),
        }),
    }
}

fn action_from_message(action: &pb::Action) -> std::result::Result<Action, String> {
    match &action.kind {
        Some(pb::action::Kind::Discrete(a)) => Ok(Action::Discrete(*a as usize)),
        Some(pb::action::Kind::Continuous(v)) => Ok(Action::Continuous(v.values.clone())),
        None => Err("an action with neither a discrete nor a continuous value".into()),
    }
}

fn check_bounds(field: &str, low: &[f64], high: &[f64]) -> std::result::Result<(), String> {
    if low.is_empty() {
        return Err(format!("{field} has no dimensions"));
    }
    if low.len() != high.len() {
        return Err(format!(
            "{field}.low has {} values, {field}.high {}",
            low.len(),
            high.len()
        ));
    }
    for (i, (lo, hi)) in low.iter().zip(high).enumerate() {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(format!(
                "{field} dimension {i}: [{lo}, {hi}] is not a range"
            ));
        }
    }
    Ok(())
}

/// The spec a server sent, checked.
pub fn spec_from_message(spec: &pb::Spec) -> std::result::Result<EnvironmentSpec, String> {
    if spec.protocol_version != PROTOCOL_VERSION {
        return Err(format!(
            "spec.protocol_version is {}, this worker speaks {PROTOCOL_VERSION}",
            spec.protocol_version
        ));
    }
    let observation = spec
        .observation
        .as_ref()
        .ok_or("spec.observation is missing")?;
    check_bounds("spec.observation", &observation.low, &observation.high)?;
    if observation.low.len() > MAX_OBSERVATION_DIM {
        return Err(format!(
            "spec.observation has {} dimensions: at most {MAX_OBSERVATION_DIM}",
            observation.low.len()
        ));
    }
    let (action, action_low, action_high) = match spec.action.as_ref().and_then(|a| a.kind.as_ref())
    {
        Some(pb::action_space::Kind::Discrete(n)) if (1..=MAX_ACTIONS).contains(n) => {
            (ActionSpace::Discrete { n: *n as usize }, vec![], vec![])
        }
        Some(pb::action_space::Kind::Discrete(n)) => {
            return Err(format!(
                "spec.action.discrete is {n}: between 1 and {MAX_ACTIONS} actions"
            ));
        }
        Some(pb::action_space::Kind::Continuous(b)) => {
            check_bounds("spec.action.continuous", &b.low, &b.high)?;
            if b.low.iter().chain(&b.high).any(|x| !x.is_finite()) {
                return Err("spec.action.continuous: the bounds must be finite".into());
            }
            let max_norm = b
                .low
                .iter()
                .zip(&b.high)
                .map(|(l, h)| l.abs().max(h.abs()).powi(2))
                .sum::<f64>()
                .sqrt();
            (
                ActionSpace::Continuous {
                    dim: b.low.len(),
                    max_norm,
                },
                b.low.clone(),
                b.high.clone(),
            )
        }
        None => return Err("spec.action is missing".into()),
    };
    if !(1..=MAX_HORIZON).contains(&spec.horizon) {
        return Err(format!(
            "spec.horizon is {}: between 1 and {MAX_HORIZON} steps",
            spec.horizon
        ));
    }
    if !(spec.reward_bound.is_finite() && spec.reward_bound >= 0.0) {
        return Err(format!(
            "spec.reward_bound is {}: a finite number >= 0",
            spec.reward_bound
        ));
    }
    if let Some(i) = spec.basis_policies.iter().position(|n| n.trim().is_empty()) {
        return Err(format!("spec.basis_policies[{i}] has no name"));
    }
    Ok(EnvironmentSpec {
        name: spec.name.clone(),
        // Held to the bounds the learner holds remote trajectories to: unbounded
        // sides at the largest observation its statistics take, so local and
        // remote workers refuse the same values.
        observation_low: observation
            .low
            .iter()
            .map(|&x| x.clamp(-MAX_OBSERVATION, MAX_OBSERVATION))
            .collect(),
        observation_high: observation
            .high
            .iter()
            .map(|&x| x.clamp(-MAX_OBSERVATION, MAX_OBSERVATION))
            .collect(),
        action,
        action_low,
        action_high,
        basis_policies: spec.basis_policies.clone(),
        horizon: spec.horizon as usize,
        reward_bound: (spec.reward_bound > 0.0).then_some(spec.reward_bound),
        measures: spec.measures.clone(),
    })
}

/// An observation a server sent, checked against its spec.
pub fn state_from_message(
    spec: &EnvironmentSpec,
    o: pb::Observation,
) -> std::result::Result<EnvironmentState, String> {
    let dim = spec.observation_low.len();
    if o.values.len() != dim {
        return Err(format!(
            "observation.values has {} values, the spec's observation {dim}",
            o.values.len()
        ));
    }
    for (i, x) in o.values.iter().enumerate() {
        let (lo, hi) = (spec.observation_low[i], spec.observation_high[i]);
        let inside = *x >= lo - 1e-9 * (1.0 + lo.abs()) && *x <= hi + 1e-9 * (1.0 + hi.abs());
        if !x.is_finite() || !inside {
            return Err(format!(
                "observation.values[{i}] = {x} is outside the spec's bounds [{lo}, {hi}]"
            ));
        }
    }
    let bound = spec
        .reward_bound
        .unwrap_or(metapolicy_common::domains::MAX_REWARD);
    if !o.reward.is_finite() || o.reward.abs() > bound {
        return Err(format!(
            "observation.reward = {} is beyond the largest reward of a step ({bound})",
            o.reward
        ));
    }
    let ended = o.terminated || o.truncated;
    if !ended && o.basis_actions.len() != spec.basis_policies.len() {
        return Err(format!(
            "observation.basis_actions has {} actions, the spec has {} basis policies",
            o.basis_actions.len(),
            spec.basis_policies.len()
        ));
    }
    let mut basis_actions = Vec::with_capacity(o.basis_actions.len());
    if !ended {
        for (i, a) in o.basis_actions.iter().enumerate() {
            let name = &spec.basis_policies[i];
            let action = action_from_message(a)
                .map_err(|m| format!("observation.basis_actions[{i}] ({name}): {m}"))?;
            spec.admits(&action)
                .map_err(|m| format!("observation.basis_actions[{i}] ({name}): {m}"))?;
            basis_actions.push(action);
        }
    }
    if o.measures.len() != spec.measures.len() {
        return Err(format!(
            "observation.measures has {} values, the spec names {}",
            o.measures.len(),
            spec.measures.len()
        ));
    }
    if let Some(i) = o.measures.iter().position(|x| !x.is_finite()) {
        return Err(format!(
            "observation.measures[{i}] ({}) = {} is not finite",
            spec.measures[i], o.measures[i]
        ));
    }
    let position = match o.position.as_slice() {
        [] => None,
        [x, y] if x.is_finite() && y.is_finite() => Some([*x, *y]),
        other => {
            return Err(format!(
                "observation.position is {other:?}: two finite numbers or none"
            ));
        }
    };
    Ok(EnvironmentState {
        observation: o.values,
        reward: o.reward,
        terminated: o.terminated,
        truncated: o.truncated,
        success: o.success,
        basis_actions,
        measures: o.measures,
        position,
    })
}
