//! The thesis's action encoding: every (waypoint, axis) value is classified into one of 100
//! bins over a fixed range (`p_bin = ((p - min) / (max - min)) * 100`, clamped), and a bin
//! maps back to its centre.

use serde::{Deserialize, Serialize};

use aviary_proto::{FieldError, PoseIncrement};

/// Bins per axis.
pub const BINS: usize = 100;
/// Axes per waypoint: x, y, z, yaw, pitch, roll.
pub const AXES: usize = 6;
/// Waypoints predicted (at +0.5, +1.0, +1.5 s).
pub const WAYPOINTS: usize = 3;
/// Logits of the classifier head: 3 x 6 x 100 = 1800.
pub const LOGITS: usize = WAYPOINTS * AXES * BINS;

/// Value range of each (waypoint, axis): metres for x, y, z and radians for the angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BinRanges {
    /// `min[w][a]`, the lower edge of the first bin.
    #[schema(schema_with = ranges_schema)]
    pub min: [[f64; AXES]; WAYPOINTS],
    /// `max[w][a]`, the upper edge of the last bin.
    #[schema(schema_with = ranges_schema)]
    pub max: [[f64; AXES]; WAYPOINTS],
}

/// The schema of a `[[f64; AXES]; WAYPOINTS]` table: exactly 3 rows of exactly 6 numbers.
fn ranges_schema() -> utoipa::openapi::schema::Array {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Type};
    let row = ArrayBuilder::new()
        .items(ObjectBuilder::new().schema_type(Type::Number))
        .min_items(Some(AXES))
        .max_items(Some(AXES))
        .build();
    ArrayBuilder::new()
        .items(utoipa::openapi::RefOr::T(utoipa::openapi::schema::Schema::Array(row)))
        .min_items(Some(WAYPOINTS))
        .max_items(Some(WAYPOINTS))
        .description(Some("One row per waypoint (+0.5, +1.0, +1.5 s): x, y, z (metres), yaw, pitch, roll (radians)."))
        .build()
}

impl Default for BinRanges {
    /// Ranges that cover the DDP teacher's increments at its cruise speed: translation grows
    /// with the horizon (0.5 s steps), angles do not.
    fn default() -> Self {
        let mut min = [[0.0; AXES]; WAYPOINTS];
        let mut max = [[0.0; AXES]; WAYPOINTS];
        for (w, (lo, hi)) in min.iter_mut().zip(max.iter_mut()).enumerate() {
            let reach = 0.6 * (w + 1) as f64;
            *lo = [-reach, -reach, -0.5 * reach, -0.8, -0.4, -0.4];
            *hi = [reach, reach, 0.5 * reach, 0.8, 0.4, 0.4];
        }
        Self { min, max }
    }
}

impl BinRanges {
    /// Checks that every range is finite and non-empty.
    pub fn validate(&self) -> Result<(), FieldError> {
        for w in 0..WAYPOINTS {
            for a in 0..AXES {
                let (lo, hi) = (self.min[w][a], self.max[w][a]);
                if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                    return Err(FieldError::new(
                        format!("bins.max[{w}][{a}]"),
                        "must be finite and above min",
                    ));
                }
            }
        }
        Ok(())
    }

    /// Width of one bin of (waypoint `w`, axis `a`).
    pub fn bin_width(&self, w: usize, a: usize) -> f64 {
        (self.max[w][a] - self.min[w][a]) / BINS as f64
    }

    /// The bin of value `p` on (waypoint `w`, axis `a`), clamped to `0..BINS`.
    pub fn bin(&self, w: usize, a: usize, p: f64) -> usize {
        let (lo, hi) = (self.min[w][a], self.max[w][a]);
        let x = ((p - lo) / (hi - lo)) * BINS as f64;
        if x.is_nan() {
            0
        } else {
            (x.floor().max(0.0) as usize).min(BINS - 1)
        }
    }

    /// The centre of bin `b` on (waypoint `w`, axis `a`).
    pub fn centre(&self, w: usize, a: usize, b: usize) -> f64 {
        self.min[w][a] + (b as f64 + 0.5) * self.bin_width(w, a)
    }

    /// Class labels (one per (waypoint, axis), in the logits' order) of three increments.
    pub fn encode(&self, increments: &[PoseIncrement; WAYPOINTS]) -> [usize; WAYPOINTS * AXES] {
        let mut out = [0; WAYPOINTS * AXES];
        for (w, inc) in increments.iter().enumerate() {
            for (a, v) in inc.to_array().iter().enumerate() {
                out[w * AXES + a] = self.bin(w, a, *v);
            }
        }
        out
    }

    /// Increments from class labels (bin centres).
    pub fn decode(&self, labels: &[usize; WAYPOINTS * AXES]) -> [PoseIncrement; WAYPOINTS] {
        let mut out = [PoseIncrement::default(); WAYPOINTS];
        for (w, inc) in out.iter_mut().enumerate() {
            let mut v = [0.0; AXES];
            for (a, x) in v.iter_mut().enumerate() {
                *x = self.centre(w, a, labels[w * AXES + a]);
            }
            *inc = PoseIncrement::from_array(v);
        }
        out
    }

    /// Increments from 1800 logits: the most likely bin of every (waypoint, axis).
    pub fn decode_logits(&self, logits: &[f32]) -> Option<[PoseIncrement; WAYPOINTS]> {
        if logits.len() != LOGITS {
            return None;
        }
        let mut labels = [0usize; WAYPOINTS * AXES];
        for (k, l) in labels.iter_mut().enumerate() {
            let row = &logits[k * BINS..(k + 1) * BINS];
            *l = row
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map_or(0, |(i, _)| i);
        }
        Some(self.decode(&labels))
    }

    /// Increments from 1800 logits, refined below the bin width: the probability-weighted
    /// mean of the bin centres within `window` bins of the most likely bin (the argmax picks
    /// the mode; the local mean removes the quantisation and follows a shifting mode
    /// smoothly from frame to frame). `window = 0` is [`BinRanges::decode_logits`].
    pub fn decode_logits_local_mean(
        &self,
        logits: &[f32],
        window: usize,
    ) -> Option<[PoseIncrement; WAYPOINTS]> {
        if logits.len() != LOGITS {
            return None;
        }
        let mut out = [PoseIncrement::default(); WAYPOINTS];
        for (w, inc) in out.iter_mut().enumerate() {
            let mut v = [0.0; AXES];
            for (a, x) in v.iter_mut().enumerate() {
                let k = w * AXES + a;
                let row = &logits[k * BINS..(k + 1) * BINS];
                let (best, top) = row
                    .iter()
                    .enumerate()
                    .max_by(|p, q| p.1.total_cmp(q.1))
                    .map_or((0, 0.0), |(i, v)| (i, *v));
                let lo = best.saturating_sub(window);
                let hi = (best + window).min(BINS - 1);
                let (mut sw, mut sx) = (0.0f64, 0.0f64);
                for (b, l) in row.iter().enumerate().take(hi + 1).skip(lo) {
                    let p = f64::from(l - top).exp();
                    sw += p;
                    sx += p * self.centre(w, a, b);
                }
                *x = if sw > 0.0 {
                    sx / sw
                } else {
                    self.centre(w, a, best)
                };
            }
            *inc = PoseIncrement::from_array(v);
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_local_mean_sits_between_two_equally_likely_bins() {
        let r = BinRanges::default();
        let mut logits = vec![-10.0f32; LOGITS];
        // Axis 0 of waypoint 0: bins 40 and 41 equally likely, a far bin 90 nearly so.
        logits[40] = 2.0;
        logits[41] = 2.0;
        logits[90] = 1.9;
        let m = r.decode_logits_local_mean(&logits, 3).unwrap();
        let mid = 0.5 * (r.centre(0, 0, 40) + r.centre(0, 0, 41));
        assert!((m[0].dx - mid).abs() < 1e-3, "{} vs {mid}", m[0].dx);
        let plain = r.decode_logits(&logits).unwrap();
        let zero = r.decode_logits_local_mean(&logits, 0).unwrap();
        assert_eq!(plain, zero);
    }

    #[test]
    fn value_to_bin_to_value_is_within_half_a_bin() {
        let r = BinRanges::default();
        for w in 0..WAYPOINTS {
            for a in 0..AXES {
                let (lo, hi) = (r.min[w][a], r.max[w][a]);
                for k in 0..=1000 {
                    let p = lo + (hi - lo) * k as f64 / 1000.0;
                    let back = r.centre(w, a, r.bin(w, a, p));
                    assert!(
                        (back - p).abs() <= 0.5 * r.bin_width(w, a) + 1e-12,
                        "{p} -> {back}"
                    );
                }
            }
        }
    }

    #[test]
    fn out_of_range_values_clamp_and_logits_decode() {
        let r = BinRanges::default();
        assert_eq!(r.bin(0, 0, -100.0), 0);
        assert_eq!(r.bin(0, 0, 100.0), BINS - 1);
        assert_eq!(r.bin(0, 0, f64::NAN), 0);
        let inc = [PoseIncrement {
            dx: 0.3,
            dy: -0.1,
            dz: 0.05,
            dyaw: 0.2,
            dpitch: 0.0,
            droll: 0.01,
        }; 3];
        let labels = r.encode(&inc);
        let mut logits = vec![0.0f32; LOGITS];
        for (k, l) in labels.iter().enumerate() {
            logits[k * BINS + l] = 5.0;
        }
        let back = r.decode_logits(&logits).expect("1800 logits");
        assert_eq!(back, r.decode(&labels));
        assert!((back[0].dx - 0.3).abs() <= 0.5 * r.bin_width(0, 0) + 1e-12);
        assert!(r.decode_logits(&logits[1..]).is_none());
    }
}
