//! A recurrent basis policy that does not act still follows the trajectory: it sees
//! the observation and the action that was executed, and its state becomes exactly
//! the state it would have had if it had acted and chosen that action.

use metapolicy_common::domains::Action;
use metapolicy_common::policies::Policy;
use metapolicy_common::policies::network::{Architecture, NetworkParameters, NetworkPolicy};

fn gru_policy() -> (NetworkPolicy, Architecture, Vec<f64>) {
    let architecture = Architecture::CategoricalGru {
        obs_dim: 4,
        hidden: 8,
        choices: 9,
    };
    let parameters = architecture.build().initial_parameters(7);
    let policy = NetworkPolicy::from_parameters(&NetworkParameters {
        architecture: architecture.clone(),
        input_scaling: None,
        parameters: parameters.clone(),
    })
    .unwrap();
    (policy, architecture, parameters)
}

#[test]
fn an_observing_gru_takes_the_executed_action_as_its_previous_action() {
    let (policy, architecture, params) = gru_policy();
    assert!(policy.is_recurrent());
    let obs = [0.3, -1.2, 0.1, 2.0];
    let mut observed = policy.initial_memory();
    policy.observe(&obs, &Action::Discrete(3), &mut observed);

    // The same network, acting and choosing action 3 itself.
    let network = architecture.build();
    let acting = network.acting_parameters(&params);
    let mut acted = network.initial_memory(&acting);
    network.step(&acting, &mut acted, &obs);
    network.record_action(&mut acted, 3);
    assert_eq!(observed, acted);

    // Another executed action gives another state.
    let mut other = policy.initial_memory();
    policy.observe(&obs, &Action::Discrete(5), &mut other);
    assert_ne!(observed, other);
    // And the state moved on from the initial one.
    assert_ne!(observed, policy.initial_memory());
}
