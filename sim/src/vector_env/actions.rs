//! Each task's action space as a flat vector of numbers, and its conversion to a command.

use aviary_proto::world::ArenaConfig;
use aviary_proto::{Action, FieldError, PoseIncrement, VelocityCommand, WorldKind};

use crate::episode::Command;

/// Largest orchard translation per action period, metres (2 m/s at the 0.1 s period: above
/// the teacher's cruise speed).
pub const ORCHARD_MAX_STEP_M: f32 = 0.2;
/// Largest orchard yaw change per action period, radians.
pub const ORCHARD_MAX_YAW_STEP_RAD: f32 = 0.5;

/// A box action space: one row of `low.len()` numbers per sub-environment.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionSpace {
    /// What each component is (with its unit).
    pub names: Vec<&'static str>,
    /// Lower bounds.
    pub low: Vec<f32>,
    /// Upper bounds.
    pub high: Vec<f32>,
}

impl ActionSpace {
    /// The space of `kind`: drif's velocity command in arenas
    /// (`[v_forward m/s, yaw_rate rad/s, stop]`, stopping when `stop > 0.5`), the thesis's
    /// pose increment in the orchard (`[dx, dy, dz m, dyaw rad]` in the heading frame,
    /// reached at the end of the action period).
    pub fn of(kind: WorldKind, arena: Option<&ArenaConfig>) -> Self {
        match (kind, arena) {
            (WorldKind::Orchard, _) | (_, None) => Self {
                names: vec!["dx_m", "dy_m", "dz_m", "dyaw_rad"],
                low: vec![
                    -ORCHARD_MAX_STEP_M,
                    -ORCHARD_MAX_STEP_M,
                    -ORCHARD_MAX_STEP_M,
                    -ORCHARD_MAX_YAW_STEP_RAD,
                ],
                high: vec![
                    ORCHARD_MAX_STEP_M,
                    ORCHARD_MAX_STEP_M,
                    ORCHARD_MAX_STEP_M,
                    ORCHARD_MAX_YAW_STEP_RAD,
                ],
            },
            (_, Some(a)) => Self {
                names: vec!["v_forward_mps", "yaw_rate_radps", "stop"],
                low: vec![0.0, -(a.max_yaw_rate as f32), 0.0],
                high: vec![a.max_forward_speed as f32, a.max_yaw_rate as f32, 1.0],
            },
        }
    }

    /// Numbers per action.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// The command for `row` (the action of sub-environment `env`), clipped to the bounds as
    /// Gymnasium's spaces promise. Non-finite numbers are refused, naming the entry.
    pub fn command(&self, env: usize, row: &[f32]) -> Result<Command, FieldError> {
        if row.len() != self.dim() {
            return Err(FieldError::new(
                format!("actions[{env}]"),
                format!("needs {} numbers, got {}", self.dim(), row.len()),
            ));
        }
        let mut a = [0f64; 4];
        for (j, &v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(FieldError::new(
                    format!("actions[{env}][{j}]"),
                    format!("{} must be finite, got {v}", self.names[j]),
                ));
            }
            a[j] = v.clamp(self.low[j], self.high[j]) as f64;
        }
        Ok(Command::Action(if self.dim() == 3 {
            Action::Velocity(VelocityCommand {
                v_forward: a[0],
                yaw_rate: a[1],
                stop: a[2] > 0.5,
            })
        } else {
            Action::PoseIncrement(PoseIncrement {
                dx: a[0],
                dy: a[1],
                dz: a[2],
                dyaw: a[3],
                dpitch: 0.0,
                droll: 0.0,
            })
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arena_actions_clip_and_stop() {
        let space = ActionSpace::of(WorldKind::ArenaCage, Some(&ArenaConfig::cage()));
        assert_eq!(space.dim(), 3);
        let Command::Action(Action::Velocity(v)) = space.command(0, &[9.0, -9.0, 0.7]).unwrap()
        else {
            panic!("not a velocity command");
        };
        assert_eq!(
            v.v_forward,
            ArenaConfig::cage().max_forward_speed as f32 as f64
        );
        assert_eq!(
            v.yaw_rate,
            -(ArenaConfig::cage().max_yaw_rate as f32) as f64
        );
        assert!(v.stop);
        let e = space.command(3, &[0.1, f32::NAN, 0.0]).unwrap_err();
        assert_eq!(e.field, "actions[3][1]");
        assert_eq!(space.command(1, &[0.1]).unwrap_err().field, "actions[1]");
    }

    #[test]
    fn orchard_actions_are_pose_increments() {
        let space = ActionSpace::of(WorldKind::Orchard, None);
        let Command::Action(Action::PoseIncrement(p)) =
            space.command(0, &[0.1, -0.5, 0.0, 0.2]).unwrap()
        else {
            panic!("not a pose increment");
        };
        assert!((p.dx - 0.1).abs() < 1e-7 && (p.dy + 0.2).abs() < 1e-7);
        assert!((p.dyaw - 0.2).abs() < 1e-7);
    }
}
