//! `rccar`: RLPy's own RCCar room, kept for cross-checks against RLPy.
//!
//! 3 x 2 room centred on 0, dt 0.1, start at the origin, goal (0.5, 0.5) with radius
//! 0.1 (terminal), reward -1 a step and 0 on the step that reaches the goal; walls only
//! stop the car.

use serde::{Deserialize, Serialize};

use super::car_dynamics::{CarBias, CarConstants, CarModel, Rect};
use super::car_room::{
    CarRoom, CarRoomSpec, RegionDynamics, Shaping, ShapingKind, validate_layout,
};
use super::check;
use super::sensing_noise::NoiseConfig;
use crate::Result;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RcCarConfig {
    pub room: Rect,
    pub dt: f64,
    pub start: [f64; 4],
    pub goal: [f64; 2],
    pub goal_radius: f64,
    pub step_reward: f64,
    pub goal_reward: f64,
    pub horizon: i64,
    pub car: CarConstants,
    pub noise: Option<NoiseConfig>,
}

impl Default for RcCarConfig {
    fn default() -> Self {
        RcCarConfig {
            room: Rect {
                xmin: -1.5,
                xmax: 1.5,
                ymin: -1.0,
                ymax: 1.0,
            },
            dt: 0.1,
            start: [0.0; 4],
            goal: [0.5, 0.5],
            goal_radius: 0.1,
            step_reward: -1.0,
            goal_reward: 0.0,
            horizon: 10_000,
            car: CarConstants::default(),
            noise: None,
        }
    }
}

impl RcCarConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        validate_layout(
            key,
            &self.room,
            self.dt,
            &self.start,
            &[0.0; 3],
            &self.goal,
            self.goal_radius,
            self.horizon,
        )?;
        check::finite(key, "step_reward", &[self.step_reward, self.goal_reward])?;
        self.car.validate(key)
    }

    pub fn build(&self) -> CarRoom {
        CarRoom::new(CarRoomSpec {
            name: "rccar",
            model: CarModel::new(self.car.clone(), self.dt, self.room),
            start: self.start,
            jitter: [0.0; 3],
            exploring_starts: 0.0,
            goal: self.goal,
            goal_radius: self.goal_radius,
            goal_max_speed: None,
            barrier: None,
            shaping: Shaping {
                kind: ShapingKind::Constant,
                scale: -self.step_reward,
            },
            goal_reward: self.goal_reward,
            crash_reward: None,
            dynamics: RegionDynamics::Uniform(CarBias::default()),
            horizon: self.horizon as usize,
        })
    }
}
