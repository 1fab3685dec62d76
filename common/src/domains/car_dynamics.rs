//! RLPy's RC car (Geramifard et al.): state (x, y, v, theta), 9 discrete actions.
//!
//! One step follows RLPy's `RCCar.step` line by line, with two additions that are zero
//! unless a dynamics regime sets them: a constant position `slip` per step and a
//! `steer_bias` added to the steering angle. With both zero this is exactly RLPy.

use serde::{Deserialize, Serialize};

use super::check;
use crate::Result;
use crate::math::{PI, clamp, cos, sin, tan, wrap_angle};

/// Number of car actions: 3 accelerations x 3 steering angles.
pub const CAR_ACTIONS: usize = 9;

/// The car's physical constants (RLPy's defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CarConstants {
    /// Wheel base L (m).
    pub length: f64,
    /// Steering angle of a full turn (degrees).
    pub turn_deg: f64,
    /// Acceleration per unit of time.
    pub accel: f64,
    pub vmin: f64,
    pub vmax: f64,
}

impl Default for CarConstants {
    fn default() -> Self {
        CarConstants {
            length: 0.3,
            turn_deg: 30.0,
            accel: 0.1,
            vmin: -0.3,
            vmax: 0.3,
        }
    }
}

impl CarConstants {
    pub fn validate(&self, key: &str) -> Result<()> {
        let key = format!("{key}.car");
        check::within(&key, "length", self.length, 1e-3, 1e3)?;
        check::positive(&key, "accel", self.accel)?;
        // A front wheel turns less than a right angle: beyond it "steering" means
        // nothing a car does (the angle would wrap, not saturate).
        check::within(&key, "turn_deg", self.turn_deg, -90.0, 90.0)?;
        if !(self.vmin.is_finite() && self.vmax.is_finite() && self.vmin < self.vmax) {
            return Err(crate::Error::invalid(
                format!("{key}.vmin"),
                format!("vmin ({}) must be below vmax ({})", self.vmin, self.vmax),
            ));
        }
        Ok(())
    }
}

/// An axis-aligned rectangle `[xmin, xmax] x [ymin, ymax]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 4]", into = "[f64; 4]")]
pub struct Rect {
    pub xmin: f64,
    pub xmax: f64,
    pub ymin: f64,
    pub ymax: f64,
}

impl From<[f64; 4]> for Rect {
    fn from([xmin, xmax, ymin, ymax]: [f64; 4]) -> Self {
        Rect {
            xmin,
            xmax,
            ymin,
            ymax,
        }
    }
}

impl From<Rect> for [f64; 4] {
    fn from(r: Rect) -> Self {
        [r.xmin, r.xmax, r.ymin, r.ymax]
    }
}

impl Rect {
    pub fn contains(&self, x: f64, y: f64) -> bool {
        (self.xmin..=self.xmax).contains(&x) && (self.ymin..=self.ymax).contains(&y)
    }

    pub fn validate(&self, key: &str) -> Result<()> {
        check::finite(key, "", &[self.xmin, self.xmax, self.ymin, self.ymax])
            .map_err(|_| crate::Error::invalid(key, "corners must be finite"))?;
        if self.xmin < self.xmax && self.ymin < self.ymax {
            Ok(())
        } else {
            Err(crate::Error::invalid(
                key,
                format!(
                    "[xmin, xmax, ymin, ymax] must have xmin < xmax and ymin < ymax, got {:?}",
                    <[f64; 4]>::from(*self)
                ),
            ))
        }
    }
}

/// The dynamics regime's perturbations for one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CarBias {
    /// Position added every step (x, y).
    pub slip: [f64; 2],
    /// Added to the steering angle (radians).
    pub steer: f64,
}

/// The car in a room: constants, time step and walls.
#[derive(Clone, Debug, PartialEq)]
pub struct CarModel {
    pub constants: CarConstants,
    pub dt: f64,
    pub room: Rect,
    turn_rad: f64,
}

/// Decodes a car action as RLPy's `id2vec(a, [3, 3])`: (acceleration, turn) in {-1, 0, 1}.
#[inline]
pub fn decode_action(a: usize) -> (f64, f64) {
    ((a % 3) as f64 - 1.0, (a / 3) as f64 - 1.0)
}

impl CarModel {
    pub fn new(constants: CarConstants, dt: f64, room: Rect) -> Self {
        let turn_rad = constants.turn_deg * PI / 180.0;
        CarModel {
            constants,
            dt,
            room,
            turn_rad,
        }
    }

    /// One step from `s` under action `a` (< 9). Returns the new state and whether the
    /// car touches a wall after clamping (its speed is then zero).
    #[inline]
    pub fn step(&self, s: [f64; 4], a: usize, bias: CarBias) -> ([f64; 4], bool) {
        let [x, y, v, theta] = s;
        let (acc, turn) = decode_action(a);
        let c = &self.constants;
        let dt = self.dt;
        let nx = x + v * cos(theta) * dt + bias.slip[0];
        let ny = y + v * sin(theta) * dt + bias.slip[1];
        let nv = v + acc * c.accel * dt;
        let ntheta = theta + v / c.length * tan(turn * self.turn_rad + bias.steer) * dt;
        let r = &self.room;
        let nx = clamp(nx, r.xmin, r.xmax);
        let ny = clamp(ny, r.ymin, r.ymax);
        let mut nv = clamp(nv, c.vmin, c.vmax);
        let ntheta = wrap_angle(ntheta);
        let wall = nx == r.xmin || nx == r.xmax || ny == r.ymin || ny == r.ymax;
        if wall {
            nv = 0.0;
        }
        ([nx, ny, nv, ntheta], wall)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_decode_like_rlpy_id2vec() {
        let decoded: Vec<(f64, f64)> = (0..9).map(decode_action).collect();
        assert_eq!(decoded[0], (-1.0, -1.0));
        assert_eq!(decoded[1], (0.0, -1.0));
        assert_eq!(decoded[2], (1.0, -1.0));
        assert_eq!(decoded[4], (0.0, 0.0));
        assert_eq!(decoded[5], (1.0, 0.0));
        assert_eq!(decoded[8], (1.0, 1.0));
    }
}
