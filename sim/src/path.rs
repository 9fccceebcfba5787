//! Polylines on the ground plane: length, uniform resampling, projection, smoothing.

use crate::math::DVec2;

/// Total length of a polyline, metres.
pub fn length(path: &[DVec2]) -> f64 {
    path.windows(2).map(|w| (w[1] - w[0]).length()).sum()
}

/// Cumulative arc length at every vertex (first entry 0).
pub fn cumulative(path: &[DVec2]) -> Vec<f64> {
    let mut out = Vec::with_capacity(path.len());
    let mut s = 0.0;
    for (i, p) in path.iter().enumerate() {
        if i > 0 {
            s += (*p - path[i - 1]).length();
        }
        out.push(s);
    }
    out
}

/// The point at arc length `s` (clamped to the ends), given `cum = cumulative(path)`.
pub fn point_at(path: &[DVec2], cum: &[f64], s: f64) -> DVec2 {
    if path.is_empty() {
        return DVec2::ZERO;
    }
    if s <= 0.0 || path.len() == 1 {
        return path[0];
    }
    let total = cum[cum.len() - 1];
    if s >= total {
        return path[path.len() - 1];
    }
    let i = cum.partition_point(|c| *c <= s).clamp(1, path.len() - 1);
    let seg = cum[i] - cum[i - 1];
    if seg <= 0.0 {
        return path[i];
    }
    let t = (s - cum[i - 1]) / seg;
    path[i - 1] + (path[i] - path[i - 1]) * t
}

/// Resamples a polyline at uniform arc-length spacing `step`, keeping both end points. A path
/// of zero length resamples to its single start point.
pub fn resample(path: &[DVec2], step: f64) -> Vec<DVec2> {
    if path.is_empty() {
        return Vec::new();
    }
    let cum = cumulative(path);
    let total = cum[cum.len() - 1];
    if total <= 0.0 || step <= 0.0 {
        return vec![path[0]];
    }
    let n = (total / step).ceil().max(1.0) as usize;
    (0..=n)
        .map(|k| point_at(path, &cum, total * k as f64 / n as f64))
        .collect()
}

/// Closest point on the polyline to `p`: `(arc length, distance)`. Searches vertices from
/// index `from` (inclusive) to `to` (exclusive, clamped).
pub fn project(path: &[DVec2], cum: &[f64], p: DVec2, from: usize, to: usize) -> (f64, f64) {
    if path.len() < 2 {
        return (
            0.0,
            path.first().map_or(f64::INFINITY, |q| (p - *q).length()),
        );
    }
    let to = to.min(path.len() - 1);
    let mut best = (0.0, f64::INFINITY);
    for i in from.min(to)..to {
        let (a, b) = (path[i], path[i + 1]);
        let ab = b - a;
        let len2 = ab.length_squared();
        let t = if len2 > 0.0 {
            ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = a + ab * t;
        let d = (p - q).length();
        if d < best.1 {
            best = (cum[i] + t * (cum[i + 1] - cum[i]), d);
        }
    }
    best
}

/// Distance from `p` to the polyline, metres.
pub fn distance_to(path: &[DVec2], p: DVec2) -> f64 {
    let cum = cumulative(path);
    project(path, &cum, p, 0, path.len()).1
}

/// A smooth curve through `control` points (centripetal-free uniform Catmull-Rom), sampled
/// every `step` metres along each span; passes through every control point.
pub fn catmull_rom(control: &[DVec2], step: f64) -> Vec<DVec2> {
    if control.len() < 3 {
        return resample(control, step);
    }
    let n = control.len();
    let mut out = vec![control[0]];
    for i in 0..n - 1 {
        let p0 = if i == 0 {
            control[0] * 2.0 - control[1]
        } else {
            control[i - 1]
        };
        let (p1, p2) = (control[i], control[i + 1]);
        let p3 = if i + 2 < n {
            control[i + 2]
        } else {
            control[n - 1] * 2.0 - control[n - 2]
        };
        let k = ((p2 - p1).length() / step).ceil().max(1.0) as usize;
        for j in 1..=k {
            let t = j as f64 / k as f64;
            let (t2, t3) = (t * t, t * t * t);
            let q = 0.5
                * ((2.0 * p1)
                    + (p2 - p0) * t
                    + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t2
                    + (3.0 * p1 - p0 - 3.0 * p2 + p3) * t3);
            out.push(q);
        }
    }
    out
}

/// Heading of the path's last span, radians (0 when the path has no length).
pub fn end_heading(path: &[DVec2]) -> f64 {
    for w in path.windows(2).rev() {
        let d = w[1] - w[0];
        if d.length() > 1e-9 {
            return d.y.atan2(d.x);
        }
    }
    0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_is_uniform_and_keeps_ends() {
        let p = vec![DVec2::ZERO, DVec2::new(1.0, 0.0), DVec2::new(1.0, 1.0)];
        let r = resample(&p, 0.1);
        assert_eq!(r.len(), 21);
        assert_eq!(r[0], p[0]);
        assert!((r[20] - p[2]).length() < 1e-12);
        for w in r.windows(2) {
            assert!(((w[1] - w[0]).length() - 0.1).abs() < 1e-9 || w[0].x > 0.95);
        }
        assert!((length(&r) - 2.0).abs() < 0.02);
    }

    #[test]
    fn projection_finds_the_nearest_point() {
        let p = vec![DVec2::ZERO, DVec2::new(2.0, 0.0), DVec2::new(2.0, 2.0)];
        let cum = cumulative(&p);
        let (s, d) = project(&p, &cum, DVec2::new(1.0, 0.5), 0, p.len());
        assert!((s - 1.0).abs() < 1e-12 && (d - 0.5).abs() < 1e-12);
        let (s, d) = project(&p, &cum, DVec2::new(2.5, 1.0), 0, p.len());
        assert!((s - 3.0).abs() < 1e-12 && (d - 0.5).abs() < 1e-12);
        assert!((point_at(&p, &cum, 3.0) - DVec2::new(2.0, 1.0)).length() < 1e-12);
    }

    #[test]
    fn catmull_rom_passes_through_control_points() {
        let c = vec![DVec2::ZERO, DVec2::new(1.0, 1.0), DVec2::new(2.0, 0.0)];
        let s = catmull_rom(&c, 0.05);
        for q in &c {
            assert!(s.iter().any(|p| (*p - *q).length() < 1e-9));
        }
        assert!(
            (end_heading(&[DVec2::ZERO, DVec2::new(0.0, 1.0)]) - std::f64::consts::FRAC_PI_2).abs()
                < 1e-12
        );
    }
}
