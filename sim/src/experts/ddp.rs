//! The orchard teacher: differential dynamic programming (iLQR) with privileged state.
//!
//! The model is the translational dynamics of the quadrotor with heading: state
//! `x = (p, v, yaw)` (7), control `u = (a, yaw_rate)` (4), integrated exactly for controls
//! held over each knot interval. A quadrotor is differentially flat in position and yaw, so a
//! smooth trajectory of this model with bounded acceleration is one the real vehicle can fly;
//! the position tracker then follows it with the full dynamics.
//!
//! The cost is the thesis's (REFERENCE.md B):
//! `J = 1/2 dxf' Qf dxf + sum dt [1/2 dx' Q dx + 1/2 u' R u + b c(x) + y(x)]`
//! with `c` a quadratic penalty for entering a tree's keep-out cylinder or flying too low,
//! whose gain `b` ramps up over the solve (a continuation method: early iterations may pass
//! through trees while the path takes shape, later ones may not), and `y` the squared heading
//! error towards the fruit.

use std::time::Instant;

use rapier3d_f64::na::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::control::{Reference, ReferenceKnot, ReferenceSample};
use crate::math::{DVec2, DVec3, wrap_angle};

type Vx = SVector<f64, 7>;
type Vu = SVector<f64, 4>;
type Mxx = SMatrix<f64, 7, 7>;
type Mux = SMatrix<f64, 4, 7>;
type Mxu = SMatrix<f64, 7, 4>;

/// Teacher parameters. Weights are per second of trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
#[schema(default)]
pub struct DdpParams {
    /// Knot interval, seconds.
    pub dt: f64,
    /// Nominal cruise speed used to choose the horizon, m/s.
    pub cruise_speed: f64,
    /// Shortest and longest horizon, seconds.
    pub horizon_min_s: f64,
    /// Longest horizon, seconds.
    pub horizon_max_s: f64,
    /// Terminal weights on position, velocity and heading error.
    pub qf_position: f64,
    /// Terminal velocity weight.
    pub qf_velocity: f64,
    /// Terminal heading weight.
    pub qf_yaw: f64,
    /// Running weight on position error (small: it only pulls gently towards the goal).
    pub q_position: f64,
    /// Running weight on speed.
    pub q_velocity: f64,
    /// Control effort weight on acceleration.
    pub r_accel: f64,
    /// Control effort weight on yaw rate.
    pub r_yaw_rate: f64,
    /// Weight of the heading-towards-fruit term `y(x)`.
    pub w_yaw_align: f64,
    /// Barrier gain at the start of the solve and its final value.
    pub barrier_gain_start: f64,
    /// Final barrier gain.
    pub barrier_gain_end: f64,
    /// Keep-out margin added to each obstacle radius, metres.
    pub barrier_margin: f64,
    /// Lowest allowed height, metres.
    pub min_height: f64,
    /// Largest horizontal acceleration, m/s^2.
    pub max_accel_xy: f64,
    /// Largest vertical acceleration magnitude, m/s^2.
    pub max_accel_z: f64,
    /// Largest yaw rate, rad/s.
    pub max_yaw_rate: f64,
    /// Iteration limit per barrier gain.
    pub max_iterations: usize,
}

impl Default for DdpParams {
    fn default() -> Self {
        Self {
            dt: 0.1,
            cruise_speed: 0.7,
            horizon_min_s: 4.0,
            horizon_max_s: 14.0,
            qf_position: 400.0,
            qf_velocity: 60.0,
            qf_yaw: 40.0,
            q_position: 0.15,
            q_velocity: 0.2,
            r_accel: 0.6,
            r_yaw_rate: 0.3,
            w_yaw_align: 1.5,
            barrier_gain_start: 20.0,
            barrier_gain_end: 20000.0,
            barrier_margin: 0.12,
            min_height: 0.5,
            max_accel_xy: 3.0,
            max_accel_z: 2.5,
            max_yaw_rate: 1.2,
            max_iterations: 60,
        }
    }
}

/// A vertical keep-out cylinder (a tree: trunk and canopy core, drone radius included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder {
    /// Axis position on the ground plane, metres.
    pub centre: DVec2,
    /// Keep-out radius, metres.
    pub radius: f64,
}

/// What the teacher knows: the privileged state.
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherProblem {
    /// Start position, metres.
    pub position: DVec3,
    /// Start velocity, m/s.
    pub velocity: DVec3,
    /// Start heading, radians.
    pub yaw: f64,
    /// Goal (pre-grasp) position, metres.
    pub goal: DVec3,
    /// Goal heading, radians.
    pub goal_yaw: f64,
    /// Point the camera should face (the fruit), metres.
    pub look_at: DVec3,
    /// Trees to keep out of.
    pub obstacles: Vec<Cylinder>,
}

/// The teacher's answer.
#[derive(Debug, Clone)]
pub struct TeacherPlan {
    /// The trajectory to track, starting at time `t0` given to [`solve`].
    pub reference: Reference,
    /// Final cost.
    pub cost: f64,
    /// iLQR iterations used.
    pub iterations: usize,
    /// Wall-clock solve time, seconds.
    pub solve_time_s: f64,
    /// Smallest signed distance from the plan to any keep-out cylinder, metres (negative:
    /// the plan enters one).
    pub min_obstacle_distance: f64,
}

#[derive(Clone, Copy)]
struct Weights {
    barrier_gain: f64,
}

fn dynamics(dt: f64) -> (Mxx, Mxu) {
    let mut a = Mxx::identity();
    let mut b = Mxu::zeros();
    for i in 0..3 {
        a[(i, i + 3)] = dt;
        b[(i, i)] = 0.5 * dt * dt;
        b[(i + 3, i)] = dt;
    }
    b[(6, 3)] = dt;
    (a, b)
}

struct Problem<'a> {
    p: &'a DdpParams,
    goal: Vx,
    look_at: DVec3,
    obstacles: &'a [Cylinder],
}

impl Problem<'_> {
    /// Running cost (times dt) with gradient and Gauss-Newton Hessian with respect to x; the
    /// control part is quadratic and handled separately.
    fn state_cost(
        &self,
        x: &Vx,
        w: Weights,
        terminal: bool,
        grad: Option<(&mut Vx, &mut Mxx)>,
    ) -> f64 {
        let p = self.p;
        let dt = p.dt;
        let dx = x - self.goal;
        let (qp, qv, qy) = if terminal {
            (p.qf_position, p.qf_velocity, p.qf_yaw)
        } else {
            (p.q_position * dt, p.q_velocity * dt, 0.0)
        };
        let mut cost = 0.0;
        let mut g = Vx::zeros();
        let mut h = Mxx::zeros();
        for i in 0..3 {
            cost += 0.5 * qp * dx[i] * dx[i] + 0.5 * qv * dx[i + 3] * dx[i + 3];
            g[i] += qp * dx[i];
            g[i + 3] += qv * dx[i + 3];
            h[(i, i)] += qp;
            h[(i + 3, i + 3)] += qv;
        }
        let yaw_err = wrap_angle(x[6] - self.goal[6]);
        cost += 0.5 * qy * yaw_err * yaw_err;
        g[6] += qy * yaw_err;
        h[(6, 6)] += qy;
        if !terminal {
            // Barrier: quadratic penalty on entering keep-out cylinders and the floor.
            let b = w.barrier_gain * dt;
            for c in self.obstacles {
                let rel = DVec2::new(x[0] - c.centre.x, x[1] - c.centre.y);
                let d = rel.length().max(1e-6);
                let s = c.radius + p.barrier_margin - d;
                if s > 0.0 {
                    let n = rel / d;
                    cost += b * s * s;
                    g[0] -= 2.0 * b * s * n.x;
                    g[1] -= 2.0 * b * s * n.y;
                    h[(0, 0)] += 2.0 * b * n.x * n.x;
                    h[(0, 1)] += 2.0 * b * n.x * n.y;
                    h[(1, 0)] += 2.0 * b * n.x * n.y;
                    h[(1, 1)] += 2.0 * b * n.y * n.y;
                }
            }
            let s = p.min_height - x[2];
            if s > 0.0 {
                cost += b * s * s;
                g[2] -= 2.0 * b * s;
                h[(2, 2)] += 2.0 * b;
            }
            // Heading towards the fruit.
            let f = DVec2::new(self.look_at.x - x[0], self.look_at.y - x[1]);
            let rho2 = f.length_squared();
            if rho2 > 0.04 {
                let e = wrap_angle(x[6] - f.y.atan2(f.x));
                let wy = p.w_yaw_align * dt;
                cost += 0.5 * wy * e * e;
                // de/dp = -d(atan2)/dp; d(atan2(fy, fx))/dpx = fy / rho2, /dpy = -fx / rho2.
                let j = [-(f.y / rho2), f.x / rho2, 1.0];
                let idx = [0usize, 1, 6];
                for a in 0..3 {
                    g[idx[a]] += wy * e * j[a];
                    for bb in 0..3 {
                        h[(idx[a], idx[bb])] += wy * j[a] * j[bb];
                    }
                }
            }
        }
        if let Some((gg, hh)) = grad {
            *gg = g;
            *hh = h;
        }
        cost
    }

    fn control_weights(&self) -> Vu {
        let p = self.p;
        Vu::new(p.r_accel, p.r_accel, p.r_accel, p.r_yaw_rate) * p.dt
    }

    fn clamp(&self, u: &mut Vu) {
        let p = self.p;
        let h = (u[0] * u[0] + u[1] * u[1]).sqrt();
        if h > p.max_accel_xy {
            u[0] *= p.max_accel_xy / h;
            u[1] *= p.max_accel_xy / h;
        }
        u[2] = u[2].clamp(-p.max_accel_z, p.max_accel_z);
        u[3] = u[3].clamp(-p.max_yaw_rate, p.max_yaw_rate);
    }

    fn total_cost(&self, xs: &[Vx], us: &[Vu], w: Weights) -> f64 {
        let r = self.control_weights();
        let mut c = 0.0;
        for (x, u) in xs.iter().zip(us) {
            c += self.state_cost(x, w, false, None);
            c += 0.5 * (0..4).map(|i| r[i] * u[i] * u[i]).sum::<f64>();
        }
        c + self.state_cost(&xs[xs.len() - 1], w, true, None)
    }
}

fn state_of(p: DVec3, v: DVec3, yaw: f64) -> Vx {
    Vx::from_column_slice(&[p.x, p.y, p.z, v.x, v.y, v.z, yaw])
}

/// Geometric first guess: straight to the goal, or around the tree when the straight line
/// would cross a keep-out cylinder.
fn initial_route(prob: &TeacherProblem, p: &DdpParams) -> Vec<DVec3> {
    let a = prob.position;
    let b = prob.goal;
    let blocking = prob.obstacles.iter().find(|c| {
        let (a2, b2) = (a.truncate(), b.truncate());
        let ab = b2 - a2;
        let t = if ab.length_squared() > 0.0 {
            ((c.centre - a2).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (a2 + ab * t - c.centre).length() < c.radius + p.barrier_margin + 0.1
    });
    let Some(c) = blocking else {
        return vec![a, b];
    };
    let ra = (a.truncate() - c.centre).length();
    let rb = (b.truncate() - c.centre).length();
    let r = (c.radius + p.barrier_margin + 0.35).max(rb).min(ra.max(rb));
    let th_a = (a.y - c.centre.y).atan2(a.x - c.centre.x);
    let th_b = (b.y - c.centre.y).atan2(b.x - c.centre.x);
    let sweep = wrap_angle(th_b - th_a);
    let n = ((sweep.abs() * r) / 0.25).ceil().max(2.0) as usize;
    let mut pts = vec![a];
    for i in 1..n {
        let s = i as f64 / n as f64;
        let th = th_a + sweep * s;
        let rr = if i == 1 { 0.5 * (ra + r) } else { r };
        pts.push(DVec3::new(
            c.centre.x + rr * th.cos(),
            c.centre.y + rr * th.sin(),
            a.z + (b.z - a.z) * s,
        ));
    }
    pts.push(b);
    pts
}

/// Solves the teacher's problem; the returned reference starts at sim time `t0`.
pub fn solve(prob: &TeacherProblem, params: &DdpParams, t0: f64) -> TeacherPlan {
    let started = Instant::now();
    let p = params;
    let route = initial_route(prob, p);
    let route_len: f64 = route.windows(2).map(|w| (w[1] - w[0]).length()).sum();
    let horizon = (route_len / p.cruise_speed + 2.5).clamp(p.horizon_min_s, p.horizon_max_s);
    let n = (horizon / p.dt).round().max(2.0) as usize;
    let model = dynamics(p.dt);

    let goal_yaw = prob.yaw + wrap_angle(prob.goal_yaw - prob.yaw);
    let problem = Problem {
        p,
        goal: state_of(prob.goal, DVec3::ZERO, goal_yaw),
        look_at: prob.look_at,
        obstacles: &prob.obstacles,
    };

    let (mut xs, mut us) = first_guess(prob, &problem, &route, horizon, n, model, goal_yaw);
    let r = problem.control_weights();
    let mut gain = p.barrier_gain_start;
    let mut w = Weights { barrier_gain: gain };
    let mut cost = problem.total_cost(&xs, &us, w);
    let mut iterations = 0;
    let mut mu = 1e-6;
    loop {
        for _ in 0..p.max_iterations {
            iterations += 1;
            let Some((ks, kk, expected)) = backward_pass(&problem, &xs, &us, w, r, mu, model)
            else {
                mu = (mu * 10.0).max(1e-4);
                continue;
            };
            let mut converged = false;
            match forward_pass(&problem, &xs, &us, &ks, &kk, cost, w, model) {
                Some(step) => {
                    xs = step.xs;
                    us = step.us;
                    cost = step.cost;
                    converged = step.converged;
                    mu = (mu * 0.3).max(1e-6);
                }
                None => {
                    mu = (mu * 10.0).max(1e-4);
                    if mu > 1e3 || expected.abs() < 1e-9 {
                        converged = true;
                    }
                }
            }
            if converged {
                break;
            }
        }
        if gain >= p.barrier_gain_end {
            break;
        }
        gain = (gain * 10.0).min(p.barrier_gain_end);
        w = Weights { barrier_gain: gain };
        cost = problem.total_cost(&xs, &us, w);
        mu = 1e-6;
    }

    let (reference, min_dist) = reference_of(prob, &xs, &us, t0, p.dt, goal_yaw);
    TeacherPlan {
        reference,
        cost,
        iterations,
        solve_time_s: started.elapsed().as_secs_f64(),
        min_obstacle_distance: min_dist,
    }
}

/// The first guess: a feedback rollout of the model along the route, timed by minimum jerk
/// in arc length. Returns the `n + 1` states and `n` controls.
fn first_guess(
    prob: &TeacherProblem,
    problem: &Problem<'_>,
    route: &[DVec3],
    horizon: f64,
    n: usize,
    (a_mat, b_mat): (Mxx, Mxu),
    goal_yaw: f64,
) -> (Vec<Vx>, Vec<Vu>) {
    let p = problem.p;
    let route_len: f64 = route.windows(2).map(|w| (w[1] - w[0]).length()).sum();
    let cum: Vec<f64> = std::iter::once(0.0)
        .chain(route.windows(2).scan(0.0, |s, w| {
            *s += (w[1] - w[0]).length();
            Some(*s)
        }))
        .collect();
    let route_at = |s: f64| -> DVec3 {
        let i = cum.partition_point(|c| *c <= s).clamp(1, route.len() - 1);
        let seg = (cum[i] - cum[i - 1]).max(1e-9);
        route[i - 1] + (route[i] - route[i - 1]) * ((s - cum[i - 1]) / seg).clamp(0.0, 1.0)
    };
    let mut xs = vec![state_of(prob.position, prob.velocity, prob.yaw)];
    let mut us = Vec::with_capacity(n);
    let t_move = (horizon - 1.5).max(1.0);
    for k in 0..n {
        let tau = ((k + 1) as f64 * p.dt / t_move).min(1.0);
        let sigma = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let target = route_at(sigma * route_len);
        let x = xs[k];
        let pos = DVec3::new(x[0], x[1], x[2]);
        let vel = DVec3::new(x[3], x[4], x[5]);
        let acc = (target - pos) * 4.0 - vel * 3.0;
        let f = prob.look_at - pos;
        let want_yaw = if f.truncate().length() > 0.2 {
            f.y.atan2(f.x)
        } else {
            goal_yaw
        };
        let mut u = Vu::new(acc.x, acc.y, acc.z, 1.5 * wrap_angle(want_yaw - x[6]));
        problem.clamp(&mut u);
        us.push(u);
        xs.push(a_mat * x + b_mat * u);
    }
    (xs, us)
}

/// DDP's backward pass around `(xs, us)` with regularisation `mu`: the feed-forward and
/// feedback gains of every step and the expected cost decrease, or `None` where `Q_uu` is
/// not positive definite.
fn backward_pass(
    problem: &Problem<'_>,
    xs: &[Vx],
    us: &[Vu],
    w: Weights,
    r: Vu,
    mu: f64,
    (a_mat, b_mat): (Mxx, Mxu),
) -> Option<(Vec<Vu>, Vec<Mux>, f64)> {
    let n = us.len();
    let mut ks = vec![Vu::zeros(); n];
    let mut kk = vec![Mux::zeros(); n];
    let mut gx = Vx::zeros();
    let mut hx = Mxx::zeros();
    problem.state_cost(&xs[n], w, true, Some((&mut gx, &mut hx)));
    let (mut vx, mut vxx) = (gx, hx);
    let mut expected = 0.0;
    let mut ok = true;
    for k in (0..n).rev() {
        problem.state_cost(&xs[k], w, false, Some((&mut gx, &mut hx)));
        let lu = Vu::from_fn(|i, _| r[i] * us[k][i]);
        let qx = gx + a_mat.transpose() * vx;
        let qu = lu + b_mat.transpose() * vx;
        let qxx = hx + a_mat.transpose() * vxx * a_mat;
        let mut quu = b_mat.transpose() * vxx * b_mat;
        for i in 0..4 {
            quu[(i, i)] += r[i] + mu;
        }
        let qux = b_mat.transpose() * vxx * a_mat;
        let Some(chol) = quu.cholesky() else {
            ok = false;
            break;
        };
        let kff = -chol.solve(&qu);
        let kfb = -chol.solve(&qux);
        expected += kff.dot(&qu) + 0.5 * kff.dot(&(quu * kff));
        vx = qx + kfb.transpose() * quu * kff + kfb.transpose() * qu + qux.transpose() * kff;
        vxx = qxx + kfb.transpose() * quu * kfb + kfb.transpose() * qux + qux.transpose() * kfb;
        vxx = 0.5 * (vxx + vxx.transpose());
        ks[k] = kff;
        kk[k] = kfb;
    }
    ok.then_some((ks, kk, expected))
}

/// One accepted step of [`forward_pass`].
struct ForwardStep {
    xs: Vec<Vx>,
    us: Vec<Vu>,
    cost: f64,
    converged: bool,
}

/// DDP's forward pass with a backtracking line search: the first step size (1, 1/2, ...,
/// ten tries) whose rollout costs less than `cost`, or `None`.
#[allow(clippy::too_many_arguments)]
fn forward_pass(
    problem: &Problem<'_>,
    xs: &[Vx],
    us: &[Vu],
    ks: &[Vu],
    kk: &[Mux],
    cost: f64,
    w: Weights,
    (a_mat, b_mat): (Mxx, Mxu),
) -> Option<ForwardStep> {
    let n = us.len();
    let mut alpha = 1.0;
    for _ in 0..10 {
        let mut nx = Vec::with_capacity(n + 1);
        let mut nu = Vec::with_capacity(n);
        nx.push(xs[0]);
        for k in 0..n {
            let mut u = us[k] + alpha * ks[k] + kk[k] * (nx[k] - xs[k]);
            problem.clamp(&mut u);
            nu.push(u);
            nx.push(a_mat * nx[k] + b_mat * u);
        }
        let c = problem.total_cost(&nx, &nu, w);
        if c < cost {
            let improvement = cost - c;
            let rel = improvement / cost.abs().max(1e-9);
            return Some(ForwardStep {
                xs: nx,
                us: nu,
                cost: c,
                converged: rel < 1e-5 || improvement < 1e-7,
            });
        }
        alpha *= 0.5;
    }
    None
}

/// The plan's reference: knots (position, velocity, acceleration, heading) from `t0` every
/// `dt`, and a final settling knot exactly at the goal so the tracker converges even if the
/// terminal cost left a small residual; with the plan's least distance to an obstacle.
fn reference_of(
    prob: &TeacherProblem,
    xs: &[Vx],
    us: &[Vu],
    t0: f64,
    dt: f64,
    goal_yaw: f64,
) -> (Reference, f64) {
    let n = us.len();
    let mut knots = Vec::with_capacity(n + 2);
    let mut min_dist = f64::INFINITY;
    for k in 0..=n {
        let x = xs[k];
        let u = if k < n { us[k] } else { Vu::zeros() };
        let pos = DVec3::new(x[0], x[1], x[2]);
        for c in &prob.obstacles {
            min_dist = min_dist.min((pos.truncate() - c.centre).length() - c.radius);
        }
        knots.push(ReferenceKnot {
            t: t0 + k as f64 * dt,
            sample: ReferenceSample {
                position: pos,
                velocity: DVec3::new(x[3], x[4], x[5]),
                acceleration: DVec3::new(u[0], u[1], u[2]),
                yaw: x[6],
                yaw_rate: u[3],
            },
        });
    }
    if let Some(last) = knots.last_mut() {
        last.sample.acceleration = DVec3::ZERO;
        last.sample.yaw_rate = 0.0;
    }
    knots.push(ReferenceKnot {
        t: t0 + n as f64 * dt + 1.5,
        sample: ReferenceSample {
            position: prob.goal,
            yaw: goal_yaw,
            ..Default::default()
        },
    });
    (Reference::from_knots(knots), min_dist)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(goal_angle: f64) -> TeacherProblem {
        let tree = DVec2::ZERO;
        let goal = DVec3::new(1.3 * goal_angle.cos(), 1.3 * goal_angle.sin(), 1.8);
        TeacherProblem {
            position: DVec3::new(0.0, -3.0, 1.7),
            velocity: DVec3::ZERO,
            yaw: std::f64::consts::FRAC_PI_2,
            goal,
            goal_yaw: (-goal.y).atan2(-goal.x),
            look_at: DVec3::new(0.9 * goal_angle.cos(), 0.9 * goal_angle.sin(), 1.8),
            obstacles: vec![Cylinder {
                centre: tree,
                radius: 0.7,
            }],
        }
    }

    #[test]
    fn head_on_plan_reaches_the_goal() {
        let prob = problem(-std::f64::consts::FRAC_PI_2);
        let plan = solve(&prob, &DdpParams::default(), 0.0);
        let end = plan.reference.sample(plan.reference.end_time() - 1.5);
        assert!(
            (end.position - prob.goal).length() < 0.05,
            "ends {:?}",
            end.position
        );
        assert!(end.velocity.length() < 0.05);
        assert!(plan.min_obstacle_distance > 0.0);
    }

    #[test]
    fn far_side_plan_goes_around_the_tree() {
        for angle in [std::f64::consts::FRAC_PI_2, 2.0, 1.1] {
            let prob = problem(angle);
            let plan = solve(&prob, &DdpParams::default(), 0.0);
            assert!(
                plan.min_obstacle_distance > 0.0,
                "enters the tree: {}",
                plan.min_obstacle_distance
            );
            let end = plan.reference.sample(plan.reference.end_time() - 1.5);
            assert!(
                (end.position - prob.goal).length() < 0.08,
                "angle {angle}: ends {:?}",
                end.position
            );
            // Accelerations stay within the vehicle's comfortable range.
            let mut t = 0.0;
            while t < plan.reference.end_time() {
                let a = plan.reference.sample(t).acceleration;
                assert!(
                    a.truncate().length() < 3.5 && a.z.abs() < 3.0,
                    "accel {a:?} at {t}"
                );
                t += 0.05;
            }
        }
    }
}
