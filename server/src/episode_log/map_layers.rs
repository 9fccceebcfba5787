//! Map layers of an episode log: per-step scalar maps over the ground plane (PVN2's predicted
//! trajectory- and goal-visitation distributions) written as `foxglove.Grid` messages in the
//! `world` frame, so Foxglove's 3D panel overlays them on the scene, and the web viewer draws
//! them beside the first-person frame. Cells carry RGBA (a heat colour whose opacity grows with
//! the probability, normalised per step by its largest cell).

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
}
