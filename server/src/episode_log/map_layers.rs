//! Map layers of an episode log: per-step scalar maps over the ground plane (PVN2's predicted
//! trajectory- and goal-visitation distributions) written as `foxglove.Grid` messages in the
//! `world` frame, so Foxglove's 3D panel overlays them on the scene, and the web viewer draws
//! them beside the first-person frame. Cells carry RGBA (a heat colour whose opacity grows with
//! the probability, normalised per step by its largest cell).

use aviary_learners::pvn::policy::VisitationTrace;
use foxglove::schemas::packed_element_field::NumericType;
use foxglove::schemas::{Grid, PackedElementField, Pose, Quaternion, Timestamp, Vector2, Vector3};

/// One layer: a topic and its maps over time.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLayer {
    /// The MCAP topic (e.g. `/pvn/visitation`).
    pub topic: &'static str,
    /// Cells along each side.
    pub cells: usize,
    /// The map's lower corner (x, y), metres, world ENU; row 0 is the lowest y, column 0 the
    /// lowest x.
    pub origin: [f64; 2],
    /// Side of a cell, metres.
    pub cell_m: f64,
    /// Heat colour of the layer's most likely cells, RGB.
    pub colour: [u8; 3],
    /// `(sim time s, cells x cells values >= 0, row-major)` per step.
    pub frames: Vec<(f64, Vec<f32>)>,
}

/// The layers of one flight's trace: the two distributions, and a few-shot policy's
/// grounding map (`/grounding/map`).
pub fn visitation_layers(trace: &VisitationTrace) -> Vec<MapLayer> {
    let layer = |topic, colour, pick: &dyn Fn(usize) -> Vec<f32>| MapLayer {
        topic,
        cells: trace.cells,
        origin: trace.origin,
        cell_m: trace.side_m / trace.cells.max(1) as f64,
        colour,
        frames: (0..trace.steps.len())
            .map(|k| (trace.steps[k].t, pick(k)))
            .collect(),
    };
    let mut out = vec![
        layer("/pvn/visitation", [255, 120, 0], &|k| {
            trace.steps[k].trajectory.clone()
        }),
        layer("/pvn/goal", [0, 110, 255], &|k| trace.steps[k].goal.clone()),
    ];
    if trace.steps.iter().any(|s| s.grounding.is_some()) {
        out.push(layer("/grounding/map", [255, 60, 0], &|k| {
            trace.steps[k].grounding.clone().unwrap_or_default()
        }));
    }
    out
}

impl MapLayer {
    /// The RGBA cells of one frame.
    fn rgba(&self, values: &[f32]) -> Vec<u8> {
        let max = values.iter().copied().fold(0.0f32, f32::max);
        let mut out = Vec::with_capacity(values.len() * 4);
        for &v in values {
            let a = if max > 0.0 {
                (v.max(0.0) / max).sqrt()
            } else {
                0.0
            };
            out.extend_from_slice(&self.colour);
            out.push((a * 220.0).round() as u8);
        }
        out
    }

    /// The `foxglove.Grid` of frame `i` at time `t` (stamped by `stamp`).
    pub fn grid(&self, values: &[f32], timestamp: Option<Timestamp>) -> Grid {
        let field = |name: &str, offset: u32| PackedElementField {
            name: name.into(),
            offset,
            r#type: NumericType::Uint8 as i32,
        };
        Grid {
            timestamp,
            frame_id: super::WORLD_FRAME.into(),
            pose: Some(Pose {
                // A centimetre above the ground so the floor does not hide it.
                position: Some(Vector3 {
                    x: self.origin[0],
                    y: self.origin[1],
                    z: 0.01,
                }),
                orientation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                }),
            }),
            column_count: self.cells as u32,
            cell_size: Some(Vector2 {
                x: self.cell_m,
                y: self.cell_m,
            }),
            row_stride: 4 * self.cells as u32,
            cell_stride: 4,
            fields: vec![
                field("red", 0),
                field("green", 1),
                field("blue", 2),
                field("alpha", 3),
            ],
            data: self.rgba(values).into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aviary_learners::pvn::policy::VisitationFrame;

    #[test]
    fn the_most_likely_cell_is_the_most_opaque_and_empty_maps_are_transparent() {
        let layer = MapLayer {
            topic: "/pvn/goal",
            cells: 2,
            origin: [0.0, 0.0],
            cell_m: 0.5,
            colour: [0, 90, 255],
            frames: vec![],
        };
        let g = layer.grid(&[0.0, 0.25, 1.0, 0.5], None);
        assert_eq!(g.column_count, 2);
        assert_eq!(g.data.len(), 16);
        let alpha: Vec<u8> = g.data.chunks(4).map(|c| c[3]).collect();
        assert_eq!(alpha[0], 0);
        assert_eq!(alpha[2], 220);
        assert!(alpha[1] < alpha[3] && alpha[3] < alpha[2]);
        let empty = layer.grid(&[0.0; 4], None);
        assert!(empty.data.chunks(4).all(|c| c[3] == 0));
    }

    fn trace(grounding: Option<Vec<f32>>) -> VisitationTrace {
        VisitationTrace {
            cells: 2,
            origin: [0.0, 0.0],
            side_m: 4.0,
            steps: vec![VisitationFrame {
                t: 0.5,
                trajectory: vec![0.25; 4],
                goal: vec![0.25; 4],
                outside: [0.0, 0.0],
                grounding,
            }],
        }
    }

    #[test]
    fn a_few_shot_trace_adds_the_grounding_map_layer() {
        let plain = visitation_layers(&trace(None));
        let topics: Vec<_> = plain.iter().map(|l| l.topic).collect();
        assert_eq!(topics, ["/pvn/visitation", "/pvn/goal"]);
        let few_shot = visitation_layers(&trace(Some(vec![0.0, 0.9, 0.0, 0.0])));
        let map = few_shot.iter().find(|l| l.topic == "/grounding/map");
        let map = map.map(|l| (l.cells, l.cell_m, l.frames.clone()));
        assert_eq!(map, Some((2, 2.0, vec![(0.5, vec![0.0, 0.9, 0.0, 0.0])])));
    }
}
