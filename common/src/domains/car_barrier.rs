//! `car-barrier`: the distractor experiments' room.
//!
//! 5 x 4 room with uniform dynamics; a barrier x in [-0.1, 0.1], y in [-1.2, 1.2]
//! stands between the start (-1.5, 0) and the goal (1.5, 0) (radius 0.4, +500).
//! Entering the barrier or touching a wall costs -100 and ends the episode; every
//! other step costs 1.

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
pub struct CarBarrierConfig {
    pub room: Rect,
    pub dt: f64,
    pub start: [f64; 4],
    pub jitter: [f64; 3],
    /// Share of episodes that start anywhere in the room: exploring starts, for
    /// training basis policies (`basis.trpo.exploring_starts` sets it on their
    /// maps). 0 for the task itself.
    pub exploring_starts: f64,
    pub goal: [f64; 2],
    pub goal_radius: f64,
    pub goal_reward: f64,
    pub crash_reward: f64,
    pub horizon: i64,
    pub shaping: Shaping,
    pub barrier: Rect,
    pub car: CarConstants,
    pub noise: Option<NoiseConfig>,
}

impl Default for CarBarrierConfig {
    fn default() -> Self {
        CarBarrierConfig {
            room: Rect {
                xmin: -2.5,
                xmax: 2.5,
                ymin: -2.0,
                ymax: 2.0,
            },
            dt: 0.3,
            start: [-1.5, 0.0, 0.0, 0.0],
            jitter: [0.1, 0.1, 0.2],
            exploring_starts: 0.0,
            goal: [1.5, 0.0],
            goal_radius: 0.4,
            goal_reward: 500.0,
            crash_reward: -100.0,
            horizon: 200,
            shaping: Shaping {
                kind: ShapingKind::Constant,
                scale: 1.0,
            },
            barrier: Rect {
                xmin: -0.1,
                xmax: 0.1,
                ymin: -1.2,
                ymax: 1.2,
            },
            car: CarConstants::default(),
            noise: None,
        }
    }
}

impl CarBarrierConfig {
    pub fn validate(&self, key: &str) -> Result<()> {
        validate_layout(
            key,
            &self.room,
            self.dt,
            &self.start,
            &self.jitter,
            &self.goal,
            self.goal_radius,
            self.horizon,
        )?;
        check::probability(key, "exploring_starts", self.exploring_starts)?;
        self.barrier.validate(&format!("{key}.barrier"))?;
        check::finite(key, "goal_reward", &[self.goal_reward, self.crash_reward])?;
        self.shaping.validate(&format!("{key}.shaping"))?;
        self.car.validate(key)
    }

    pub fn build(&self) -> CarRoom {
        CarRoom::new(CarRoomSpec {
            name: "car-barrier",
            model: CarModel::new(self.car.clone(), self.dt, self.room),
            start: self.start,
            jitter: self.jitter,
            exploring_starts: self.exploring_starts,
            goal: self.goal,
            goal_radius: self.goal_radius,
            goal_max_speed: None,
            barrier: Some(self.barrier),
            shaping: self.shaping,
            goal_reward: self.goal_reward,
            crash_reward: Some(self.crash_reward),
            dynamics: RegionDynamics::Uniform(CarBias::default()),
            horizon: self.horizon as usize,
        })
    }
}
