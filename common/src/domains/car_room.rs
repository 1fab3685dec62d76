//! A car in a walled room that must reach a goal: the one implementation behind the
//! `rccar`, `car-sd` and `car-barrier` domains, which differ only in parameters.
//!
//! A step: find the dynamics region of the position before the step, move the car
//! (`car_dynamics`), then decide the outcome in this order: crash (a wall contact or
//! entering the barrier, where the room ends episodes on crashes), goal, ordinary step.
//! The crash and goal steps pay their own reward instead of the step cost.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::car_dynamics::{CAR_ACTIONS, CarBias, CarModel, Rect};
use super::{
    Action, ActionSpace, Domain, ObservationBounds, StepOutcome, ValueRanges, check, domain_error,
};
use crate::Result;
use crate::math::PI;
use crate::seed::{self, SimRng};

/// The cost of an ordinary step as a function of the distance d to the goal after it
/// (the reward-shaping choices of the paper's discussion).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shaping {
    pub kind: ShapingKind,
    /// c in -c, -c d, -c d^2.
    pub scale: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapingKind {
    Constant,
    Linear,
    Quadratic,
}

impl Shaping {
    #[inline]
    pub fn reward(&self, distance: f64) -> f64 {
        match self.kind {
            ShapingKind::Constant => -self.scale,
            ShapingKind::Linear => -self.scale * distance,
            ShapingKind::Quadratic => -self.scale * distance * distance,
        }
    }

    pub fn validate(&self, key: &str) -> Result<()> {
        check::non_negative(key, "scale", self.scale)
    }
}

/// Which car perturbations apply where.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RegionDynamics {
    /// One regime over the whole room (region 0).
    Uniform(CarBias),
    /// `inside` within `radius` of the goal (region 0), `outside` elsewhere (region 1).
    AroundGoal {
        radius: f64,
        inside: CarBias,
        outside: CarBias,
    },
}

/// Everything that defines a car room; shared by all clones of the domain.
#[derive(Clone, Debug, PartialEq)]
pub struct CarRoomSpec {
    pub name: &'static str,
    pub model: CarModel,
    pub start: [f64; 4],
    /// Uniform start jitter half-widths: x, y, heading.
    pub jitter: [f64; 3],
    /// Share of episodes that start anywhere in the room instead (as
    /// `reset_anywhere`): exploring starts for training basis policies.
    pub exploring_starts: f64,
    pub goal: [f64; 2],
    pub goal_radius: f64,
    /// Success also needs |v| below this, when set.
    pub goal_max_speed: Option<f64>,
    pub barrier: Option<Rect>,
    pub shaping: Shaping,
    pub goal_reward: f64,
    /// When set, a wall contact or barrier entry ends the episode with this reward;
    /// when not (RLPy's room), a wall contact only stops the car.
    pub crash_reward: Option<f64>,
    pub dynamics: RegionDynamics,
    pub horizon: usize,
}

/// The layout checks every car room's config shares; each error names `key.<name>`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn validate_layout(
    key: &str,
    room: &Rect,
    dt: f64,
    start: &[f64; 4],
    jitter: &[f64; 3],
    goal: &[f64; 2],
    goal_radius: f64,
    horizon: i64,
) -> Result<()> {
    room.validate(&format!("{key}.room"))?;
    // A step of at most 10 s: the car moves a bounded distance per step.
    if !(dt.is_finite() && dt > 0.0 && dt <= 10.0) {
        return Err(crate::Error::invalid(
            format!("{key}.dt"),
            format!("must be in (0, 10] seconds, got {dt}"),
        ));
    }
    check::finite(key, "start", start)?;
    if !(room.xmin..=room.xmax).contains(&start[0]) || !(room.ymin..=room.ymax).contains(&start[1])
    {
        return Err(crate::Error::invalid(
            format!("{key}.start"),
            format!(
                "({}, {}) lies outside the room {:?}",
                start[0],
                start[1],
                <[f64; 4]>::from(*room)
            ),
        ));
    }
    // A heading (radians) beyond one turn either way is a number that would wrap.
    let turn = 2.0 * std::f64::consts::PI;
    check::within(key, "start[3] (heading, radians)", start[3], -turn, turn)?;
    for (i, j) in jitter.iter().enumerate() {
        check::non_negative(key, &format!("jitter[{i}]"), *j)?;
    }
    check::within(
        key,
        "jitter[2] (heading, radians)",
        jitter[2],
        0.0,
        std::f64::consts::PI,
    )?;
    check::finite(key, "goal", goal)?;
    if !(room.xmin..=room.xmax).contains(&goal[0]) || !(room.ymin..=room.ymax).contains(&goal[1]) {
        return Err(crate::Error::invalid(
            format!("{key}.goal"),
            format!(
                "{goal:?} lies outside the room {:?}",
                <[f64; 4]>::from(*room)
            ),
        ));
    }
    check::positive(key, "goal_radius", goal_radius)?;
    check::horizon(key, horizon)
}

/// A running car-room episode.
#[derive(Clone, Debug)]
pub struct CarRoom {
    spec: Arc<CarRoomSpec>,
    action_space: ActionSpace,
    state: [f64; 4],
    elapsed: usize,
    done: bool,
    succeeded: bool,
}

impl CarRoom {
    pub fn new(spec: CarRoomSpec) -> Self {
        let state = spec.start;
        CarRoom {
            spec: Arc::new(spec),
            action_space: ActionSpace::Discrete { n: CAR_ACTIONS },
            state,
            elapsed: 0,
            done: false,
            succeeded: false,
        }
    }

    pub fn spec(&self) -> &CarRoomSpec {
        &self.spec
    }

    fn distance_to_goal(&self, x: f64, y: f64) -> f64 {
        let (dx, dy) = (x - self.spec.goal[0], y - self.spec.goal[1]);
        (dx * dx + dy * dy).sqrt()
    }

    fn region_of(&self, x: f64, y: f64) -> usize {
        match self.spec.dynamics {
            RegionDynamics::Uniform(_) => 0,
            RegionDynamics::AroundGoal { radius, .. } => {
                usize::from(self.distance_to_goal(x, y) >= radius)
            }
        }
    }

    fn bias_of(&self, x: f64, y: f64) -> CarBias {
        match self.spec.dynamics {
            RegionDynamics::Uniform(b) => b,
            RegionDynamics::AroundGoal {
                radius,
                inside,
                outside,
            } => {
                if self.distance_to_goal(x, y) < radius {
                    inside
                } else {
                    outside
                }
            }
        }
    }

    fn is_success(&self, s: &[f64; 4]) -> bool {
        self.distance_to_goal(s[0], s[1]) < self.spec.goal_radius
            && self.spec.goal_max_speed.is_none_or(|m| s[2].abs() < m)
    }

    fn in_barrier(&self, x: f64, y: f64) -> bool {
        self.spec.barrier.is_some_and(|b| b.contains(x, y))
    }

    fn begin(&mut self, state: [f64; 4]) -> &[f64] {
        self.state = state;
        self.elapsed = 0;
        self.done = false;
        self.succeeded = false;
        &self.state
    }
}

impl Domain for CarRoom {
    fn name(&self) -> &'static str {
        self.spec.name
    }

    fn obs_dim(&self) -> usize {
        4
    }

    fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    fn horizon(&self) -> usize {
        self.spec.horizon
    }

    fn observation_bounds(&self) -> ObservationBounds {
        let r = &self.spec.model.room;
        let c = &self.spec.model.constants;
        ObservationBounds {
            low: vec![r.xmin, r.ymin, c.vmin, -PI],
            high: vec![r.xmax, r.ymax, c.vmax, PI],
            angular: vec![false, false, false, true],
        }
    }

    fn value_ranges(&self) -> ValueRanges {
        let r = &self.spec.model.room;
        let c = &self.spec.model.constants;
        let (s, [jx, jy, _]) = (self.spec.start, self.spec.jitter);
        // A step clamps to the room, but a (jittered) start need not lie in it; a
        // wall contact sets the speed to 0 even when 0 is outside [vmin, vmax].
        let observation_low = vec![
            r.xmin.min(s[0] - jx),
            r.ymin.min(s[1] - jy),
            c.vmin.min(s[2]).min(0.0),
            -PI,
        ];
        let observation_high = vec![
            r.xmax.max(s[0] + jx),
            r.ymax.max(s[1] + jy),
            c.vmax.max(s[2]).max(0.0),
            PI,
        ];
        // Shaping is paid on the state after a step, so inside the room.
        let diagonal = crate::math::hypot(r.xmax - r.xmin, r.ymax - r.ymin);
        let shaping = self
            .spec
            .shaping
            .reward(diagonal)
            .abs()
            .max(self.spec.shaping.scale);
        let reward = shaping
            .max(self.spec.goal_reward.abs())
            .max(self.spec.crash_reward.unwrap_or(0.0).abs());
        ValueRanges {
            observation_low,
            observation_high,
            reward,
        }
        .with_rounding_slack()
    }

    fn reset(&mut self, seed: u64) -> &[f64] {
        // Its own stream, drawn only when on, so the fixed starts stay as they were.
        if self.spec.exploring_starts > 0.0 {
            let mut coin = seed::rng(seed::derive(seed, &[seed::stream::EXPLORING]));
            if seed::uniform(&mut coin, 0.0, 1.0) < self.spec.exploring_starts {
                return self.reset_anywhere(seed);
            }
        }
        let mut rng = seed::rng(seed);
        let [jx, jy, jh] = self.spec.jitter;
        let mut s = self.spec.start;
        // Draw all three even when a half-width is zero, so the streams line up.
        let (dx, dy, dh) = (
            seed::uniform(&mut rng, -1.0, 1.0),
            seed::uniform(&mut rng, -1.0, 1.0),
            seed::uniform(&mut rng, -1.0, 1.0),
        );
        s[0] += jx * dx;
        s[1] += jy * dy;
        s[3] = crate::math::wrap_angle(s[3] + jh * dh);
        self.begin(s)
    }

    fn reset_anywhere(&mut self, seed: u64) -> &[f64] {
        let mut rng: SimRng = seed::rng(seed);
        let r = self.spec.model.room;
        let c = self.spec.model.constants.clone();
        // Keep clear of the walls so a start is never already a crash.
        let margin = 0.05;
        let mut s = self.spec.start;
        for _ in 0..1000 {
            s = [
                seed::uniform(&mut rng, r.xmin + margin, r.xmax - margin),
                seed::uniform(&mut rng, r.ymin + margin, r.ymax - margin),
                seed::uniform(&mut rng, c.vmin, c.vmax),
                seed::uniform(&mut rng, -PI, PI),
            ];
            if !self.in_barrier(s[0], s[1]) && !self.is_success(&s) {
                break;
            }
        }
        self.begin(s)
    }

    fn step(&mut self, action: &Action) -> Result<StepOutcome> {
        if self.done {
            return Err(domain_error(
                self.spec.name,
                "step after the episode ended; call reset first",
            ));
        }
        self.action_space
            .check(action)
            .map_err(|m| domain_error(self.spec.name, m.to_string()))?;
        let Action::Discrete(a) = *action else {
            unreachable!("checked above")
        };
        let [x, y, _, _] = self.state;
        let bias = self.bias_of(x, y);
        let (next, wall) = self.spec.model.step(self.state, a, bias);
        self.state = next;
        self.elapsed += 1;

        let crashed =
            self.spec.crash_reward.is_some() && (wall || self.in_barrier(next[0], next[1]));
        let (reward, terminated) = if crashed {
            (self.spec.crash_reward.unwrap_or_default(), true)
        } else if self.is_success(&next) {
            self.succeeded = true;
            (self.spec.goal_reward, true)
        } else {
            (
                self.spec
                    .shaping
                    .reward(self.distance_to_goal(next[0], next[1])),
                false,
            )
        };
        let truncated = !terminated && self.elapsed >= self.spec.horizon;
        self.done = terminated || truncated;
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.state
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn elapsed(&self) -> usize {
        self.elapsed
    }

    fn succeeded(&self) -> bool {
        self.succeeded
    }

    fn region(&self) -> usize {
        self.region_of(self.state[0], self.state[1])
    }

    fn region_count(&self) -> usize {
        match self.spec.dynamics {
            RegionDynamics::Uniform(_) => 1,
            RegionDynamics::AroundGoal { .. } => 2,
        }
    }

    fn box_clone(&self) -> Box<dyn Domain> {
        Box::new(self.clone())
    }
}
