//! Smooth reference trajectories: knots joined by quintic Hermite segments (position,
//! velocity and acceleration continuous) and cubic Hermite heading.

use std::sync::Arc;

use crate::math::{DVec3, wrap_angle};

/// A reference state at one instant (world frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    /// Position, metres.
    pub position: DVec3,
    /// Velocity, m/s.
    pub velocity: DVec3,
    /// Acceleration, m/s^2.
    pub acceleration: DVec3,
    /// Heading, radians (unwrapped along the trajectory).
    pub yaw: f64,
    /// Heading rate, rad/s.
    pub yaw_rate: f64,
}

/// A knot: a reference sample at time `t` (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceKnot {
    /// Time, seconds.
    pub t: f64,
    /// The state at that time.
    pub sample: ReferenceSample,
}

#[derive(Debug, Clone)]
struct Segment {
    t0: f64,
    duration: f64,
    c: [DVec3; 6],
    yaw: [f64; 4],
}

/// A piecewise-polynomial reference. Before the first knot it holds the first knot's state;
/// after the last it holds the last knot's position and heading at rest. Cloning is cheap
/// (shared storage): policies hand the same reference to the episode every action.
#[derive(Debug, Clone)]
pub struct Reference {
    knots: Arc<[ReferenceKnot]>,
    segments: Arc<[Segment]>,
}

impl Reference {
    /// Hold `position` and `yaw` forever.
    pub fn hold(position: DVec3, yaw: f64) -> Self {
        let sample = ReferenceSample {
            position,
            yaw,
            ..Default::default()
        };
        Self::from_knots(vec![ReferenceKnot { t: 0.0, sample }])
    }

    /// Joins `knots` (times strictly increasing; at least one knot). Headings are unwrapped
    /// so that each segment turns the short way.
    pub fn from_knots(mut knots: Vec<ReferenceKnot>) -> Self {
        for i in 1..knots.len() {
            let prev = knots[i - 1].sample.yaw;
            knots[i].sample.yaw = prev + wrap_angle(knots[i].sample.yaw - prev);
        }
        let segments = knots
            .windows(2)
            .filter(|w| w[1].t > w[0].t)
            .map(|w| Segment::new(&w[0], &w[1]))
            .collect();
        Self {
            knots: knots.into(),
            segments,
        }
    }

    /// Minimum-jerk motion from `start` (at time `t0`) to rest at `target` at `t0 + duration`.
    pub fn min_jerk(
        t0: f64,
        start: ReferenceSample,
        target: DVec3,
        target_yaw: f64,
        duration: f64,
    ) -> Self {
        let end = ReferenceSample {
            position: target,
            yaw: target_yaw,
            ..Default::default()
        };
        Self::from_knots(vec![
            ReferenceKnot {
                t: t0,
                sample: start,
            },
            ReferenceKnot {
                t: t0 + duration.max(1e-3),
                sample: end,
            },
        ])
    }

    /// A trajectory from `start` through `waypoints` (`(time, position, yaw)`, times
    /// increasing and after `t0`). Interior velocities are central differences (Catmull-Rom),
    /// the last one a backward difference; interior accelerations are zero.
    pub fn through_waypoints(
        t0: f64,
        start: ReferenceSample,
        waypoints: &[(f64, DVec3, f64)],
    ) -> Self {
        let mut times = vec![t0];
        let mut points = vec![start.position];
        let mut yaws = vec![start.yaw];
        for &(t, p, y) in waypoints {
            times.push(t);
            points.push(p);
            yaws.push(y);
        }
        // Unwrap yaw before differencing.
        for i in 1..yaws.len() {
            yaws[i] = yaws[i - 1] + wrap_angle(yaws[i] - yaws[i - 1]);
        }
        let n = times.len();
        let mut knots = vec![ReferenceKnot {
            t: t0,
            sample: start,
        }];
        for i in 1..n {
            let (v, w) = if i + 1 < n {
                let dt = times[i + 1] - times[i - 1];
                (
                    (points[i + 1] - points[i - 1]) / dt,
                    (yaws[i + 1] - yaws[i - 1]) / dt,
                )
            } else {
                let dt = times[i] - times[i - 1];
                (
                    (points[i] - points[i - 1]) / dt,
                    (yaws[i] - yaws[i - 1]) / dt,
                )
            };
            knots.push(ReferenceKnot {
                t: times[i],
                sample: ReferenceSample {
                    position: points[i],
                    velocity: v,
                    acceleration: DVec3::ZERO,
                    yaw: yaws[i],
                    yaw_rate: w,
                },
            });
        }
        Self::from_knots(knots)
    }

    /// The knots.
    pub fn knots(&self) -> &[ReferenceKnot] {
        &self.knots
    }

    /// Time of the last knot, seconds.
    pub fn end_time(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.t)
    }

    /// The reference at time `t`.
    pub fn sample(&self, t: f64) -> ReferenceSample {
        let Some(first) = self.knots.first() else {
            return ReferenceSample::default();
        };
        if t <= first.t || self.segments.is_empty() {
            if self.segments.is_empty() {
                let s = first.sample;
                return ReferenceSample {
                    position: s.position,
                    yaw: s.yaw,
                    ..Default::default()
                };
            }
            return first.sample;
        }
        let idx = self.segments.partition_point(|s| s.t0 + s.duration <= t);
        match self.segments.get(idx) {
            Some(seg) => seg.eval(t),
            None => {
                let last = self.knots[self.knots.len() - 1].sample;
                ReferenceSample {
                    position: last.position,
                    yaw: last.yaw,
                    ..Default::default()
                }
            }
        }
    }
}

impl Segment {
    fn new(a: &ReferenceKnot, b: &ReferenceKnot) -> Self {
        let t = b.t - a.t;
        let (p0, v0, a0) = (
            a.sample.position,
            a.sample.velocity * t,
            a.sample.acceleration * (t * t),
        );
        let (p1, v1, a1) = (
            b.sample.position,
            b.sample.velocity * t,
            b.sample.acceleration * (t * t),
        );
        let c0 = p0;
        let c1 = v0;
        let c2 = 0.5 * a0;
        let pp = p1 - (c0 + c1 + c2);
        let vv = v1 - (c1 + 2.0 * c2);
        let aa = a1 - 2.0 * c2;
        let c3 = 10.0 * pp - 4.0 * vv + 0.5 * aa;
        let c4 = -15.0 * pp + 7.0 * vv - aa;
        let c5 = 6.0 * pp - 3.0 * vv + 0.5 * aa;
        // Cubic Hermite heading in the normalised time s: y(s) = d0 + d1 s + d2 s^2 + d3 s^3.
        let (y0, y1) = (a.sample.yaw, b.sample.yaw);
        let (w0, w1) = (a.sample.yaw_rate * t, b.sample.yaw_rate * t);
        let d2 = 3.0 * (y1 - y0) - 2.0 * w0 - w1;
        let d3 = 2.0 * (y0 - y1) + w0 + w1;
        Self {
            t0: a.t,
            duration: t,
            c: [c0, c1, c2, c3, c4, c5],
            yaw: [y0, w0, d2, d3],
        }
    }

    fn eval(&self, t: f64) -> ReferenceSample {
        let s = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
        let c = &self.c;
        let p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
        let dp = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
        let ddp = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
        let y = &self.yaw;
        let yaw = y[0] + s * (y[1] + s * (y[2] + s * y[3]));
        let dyaw = y[1] + s * (2.0 * y[2] + s * 3.0 * y[3]);
        let inv = 1.0 / self.duration;
        ReferenceSample {
            position: p,
            velocity: dp * inv,
            acceleration: ddp * inv * inv,
            yaw,
            yaw_rate: dyaw * inv,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_segments_match_their_knots() {
        let a = ReferenceSample {
            position: DVec3::new(0.0, 0.0, 1.0),
            velocity: DVec3::new(0.5, 0.0, 0.0),
            acceleration: DVec3::new(0.0, 0.2, 0.0),
            yaw: 0.1,
            yaw_rate: 0.0,
        };
        let b = ReferenceSample {
            position: DVec3::new(2.0, 1.0, 1.5),
            velocity: DVec3::new(0.0, 0.3, 0.0),
            acceleration: DVec3::new(-0.1, 0.0, 0.0),
            yaw: 1.0,
            yaw_rate: 0.2,
        };
        let r = Reference::from_knots(vec![
            ReferenceKnot { t: 1.0, sample: a },
            ReferenceKnot { t: 3.0, sample: b },
        ]);
        for (t, k) in [(1.0 + 1e-12, a), (3.0 - 1e-12, b)] {
            let s = r.sample(t);
            assert!((s.position - k.position).length() < 1e-9);
            assert!((s.velocity - k.velocity).length() < 1e-9);
            assert!((s.acceleration - k.acceleration).length() < 1e-6);
            assert!((s.yaw - k.yaw).abs() < 1e-9 && (s.yaw_rate - k.yaw_rate).abs() < 1e-9);
        }
        // Velocity is the derivative of position.
        let h = 1e-5;
        let fd = (r.sample(2.0 + h).position - r.sample(2.0 - h).position) / (2.0 * h);
        assert!((fd - r.sample(2.0).velocity).length() < 1e-6);
        // Past the end the reference holds the last position at rest.
        let s = r.sample(10.0);
        assert_eq!(s.position, b.position);
        assert_eq!(s.velocity, DVec3::ZERO);
    }

    #[test]
    fn headings_turn_the_short_way() {
        let a = ReferenceSample {
            yaw: 3.0,
            ..Default::default()
        };
        let b = ReferenceSample {
            yaw: -3.0,
            ..Default::default()
        };
        let r = Reference::from_knots(vec![
            ReferenceKnot { t: 0.0, sample: a },
            ReferenceKnot { t: 1.0, sample: b },
        ]);
        let mid = r.sample(0.5).yaw;
        assert!(
            (wrap_angle(mid) - std::f64::consts::PI).abs() < 0.01,
            "{mid}"
        );
    }
}
