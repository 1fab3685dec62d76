//! Voting: each basis policy picks its action; the action taken is drawn in
//! proportion to the number of policies that picked it (discrete actions only).

use super::{CompositionRule, draw_proportional};
use crate::domains::{Action, Domain};
use crate::policies::{Memory, Policy};
use crate::seed::SimRng;

/// The voting ensemble over a discrete action set of `actions` choices.
pub struct Voting {
    pub actions: usize,
}

impl CompositionRule for Voting {
    fn act(
        &self,
        basis: &[&dyn Policy],
        memories: &mut [Memory],
        _state: &mut Vec<f64>,
        domain: &dyn Domain,
        rng: &mut SimRng,
    ) -> Action {
        let mut votes = vec![0.0; self.actions];
        for (p, memory) in basis.iter().zip(memories.iter_mut()) {
            if let Action::Discrete(a) = p.act_in(domain, memory, rng)
                && a < self.actions
            {
                votes[a] += 1.0;
            }
        }
        if votes.iter().all(|&v| v == 0.0) {
            votes.iter_mut().for_each(|v| *v = 1.0);
        }
        Action::Discrete(draw_proportional(&votes, rng))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domains::ActionSpace;

    /// Always picks the same action.
    struct Fixed(usize, ActionSpace);

    impl Policy for Fixed {
        fn kind(&self) -> &'static str {
            "fixed"
        }
        fn obs_dim(&self) -> usize {
            1
        }
        fn action_space(&self) -> &ActionSpace {
            &self.1
        }
        fn act(&self, _: &[f64], _: &mut Memory, _: &mut SimRng) -> Action {
            Action::Discrete(self.0)
        }
    }

    #[test]
    fn actions_are_drawn_in_proportion_to_votes() {
        let space = ActionSpace::Discrete { n: 3 };
        let (a, b, c) = (
            Fixed(2, space.clone()),
            Fixed(2, space.clone()),
            Fixed(0, space),
        );
        let basis: Vec<&dyn Policy> = vec![&a, &b, &c];
        let mut memories = vec![Memory::new(); 3];
        let mut rng = crate::seed::rng(4);
        let mut counts = [0usize; 3];
        // Any domain: the fixed policies do not look at it.
        let domain = crate::domains::DomainConfig::Hybrid(Default::default())
            .build()
            .unwrap();
        for _ in 0..30_000 {
            let Action::Discrete(x) = Voting { actions: 3 }.act(
                &basis,
                &mut memories,
                &mut Vec::new(),
                domain.as_ref(),
                &mut rng,
            ) else {
                unreachable!()
            };
            counts[x] += 1;
        }
        assert_eq!(counts[1], 0, "nobody voted for action 1");
        let share = counts[2] as f64 / 30_000.0;
        assert!(
            (share - 2.0 / 3.0).abs() < 0.01,
            "share of action 2: {share}"
        );
    }
}
