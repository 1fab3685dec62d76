//! `car-sd`: the paper's split-dynamics room.
//!
//! 7 x 4 room, dt 0.3; the car starts at (-1.5, 0) (with a seeded jitter) and must
//! stop within 0.2 of (1.5, 0) with |v| < 0.2 (+100). Two dynamics: D1, a position
//! slip inside radius 1 around the goal; D2, a steering bias everywhere else. The
//! basis policies are trained on maps with one of them everywhere (`dynamics = "d1"`
//! or `"d2"`). A wall contact ends the episode with -10.

use serde::{Deserialize, Serialize};

use super::car_dynamics::{CarBias, CarConstants, CarModel, Rect};
use super::car_room::{
    CarRoom, CarRoomSpec, RegionDynamics, Shaping, ShapingKind, validate_layout,
};
use super::check;
use super::sensing_noise::NoiseConfig;
use crate::Result;
use crate::math::PI;

/// Which dynamics apply where.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SplitDynamics {
    /// D1 within `slip_radius` of the goal, D2 elsewhere: the new task.
    Split,
    /// D1 (slip) everywhere: the first basis policy's map.
    D1,
    /// D2 (steering bias) everywhere: the second basis policy's map.
    D2,
    /// Neither.
    None,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CarSdConfig {
    pub room: Rect,
    pub dt: f64,
    pub start: [f64; 4],
    /// Uniform start jitter half-widths (x, y, heading in radians); zeros for none.
    pub jitter: [f64; 3],
    /// Share of episodes that start anywhere in the room: exploring starts, for
    /// training basis policies (`basis.trpo.exploring_starts` sets it on their
    /// maps). 0 for the task itself.
    pub exploring_starts: f64,
    pub goal: [f64; 2],
    pub goal_radius: f64,
    pub goal_max_speed: f64,
    pub goal_reward: f64,
    pub wall_reward: f64,
    pub horizon: i64,
    pub shaping: Shaping,
    pub dynamics: SplitDynamics,
    /// D1's position bias per step (x, y). SPEC's (0, -0.02) and 15 degrees left
    /// the Q(lambda) basis policies robust enough to solve the split task alone
    /// (README, "Where we differ from the SPEC's defaults").
    pub slip: [f64; 2],
    /// Radius of the D1 region around the goal.
    pub slip_radius: f64,
    /// D2's steering bias (degrees).
    pub steer_bias_deg: f64,
    pub car: CarConstants,
    pub noise: Option<NoiseConfig>,
}

impl Default for CarSdConfig {
    fn default() -> Self {
        CarSdConfig {
            room: Rect {
                xmin: -3.5,
                xmax: 3.5,
                ymin: -2.0,
                ymax: 2.0,
            },
            dt: 0.3,
            start: [-1.5, 0.0, 0.0, 0.0],
            jitter: [0.1, 0.1, 0.2],
            exploring_starts: 0.0,
            goal: [1.5, 0.0],
            goal_radius: 0.2,
            goal_max_speed: 0.2,
            goal_reward: 100.0,
            wall_reward: -10.0,
            horizon: 500,
            shaping: Shaping {
                kind: ShapingKind::Linear,
                scale: 0.01,
            },
            dynamics: SplitDynamics::Split,
            slip: [0.0, 0.05],
            slip_radius: 1.0,
            steer_bias_deg: 30.0,
            car: CarConstants::default(),
            noise: None,
        }
    }
}

impl CarSdConfig {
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
        check::positive(key, "goal_max_speed", self.goal_max_speed)?;
        check::finite(key, "goal_reward", &[self.goal_reward])?;
        check::finite(key, "wall_reward", &[self.wall_reward])?;
        self.shaping.validate(&format!("{key}.shaping"))?;
        check::finite(key, "slip", &self.slip)?;
        check::non_negative(key, "slip_radius", self.slip_radius)?;
        // A bias of the steering itself: within a right angle either way.
        check::within(key, "steer_bias_deg", self.steer_bias_deg, -90.0, 90.0)?;
        self.car.validate(key)
    }

    pub fn d1(&self) -> CarBias {
        CarBias {
            slip: self.slip,
            steer: 0.0,
        }
    }

    pub fn d2(&self) -> CarBias {
        CarBias {
            slip: [0.0; 2],
            steer: self.steer_bias_deg * PI / 180.0,
        }
    }

    pub fn build(&self) -> CarRoom {
        let dynamics = match self.dynamics {
            SplitDynamics::Split => RegionDynamics::AroundGoal {
                radius: self.slip_radius,
                inside: self.d1(),
                outside: self.d2(),
            },
            SplitDynamics::D1 => RegionDynamics::Uniform(self.d1()),
            SplitDynamics::D2 => RegionDynamics::Uniform(self.d2()),
            SplitDynamics::None => RegionDynamics::Uniform(CarBias::default()),
        };
        CarRoom::new(CarRoomSpec {
            name: "car-sd",
            model: CarModel::new(self.car.clone(), self.dt, self.room),
            start: self.start,
            jitter: self.jitter,
            exploring_starts: self.exploring_starts,
            goal: self.goal,
            goal_radius: self.goal_radius,
            goal_max_speed: Some(self.goal_max_speed),
            barrier: None,
            shaping: self.shaping,
            goal_reward: self.goal_reward,
            crash_reward: Some(self.wall_reward),
            dynamics,
            horizon: self.horizon as usize,
        })
    }
}
