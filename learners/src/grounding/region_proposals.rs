//! Region proposals of few-shot grounding by an objectness segmenter: the U-Net
//! ([`crate::unet`], the orchard's fruit segmenter architecture) predicts which pixels belong
//! to any landmark at all, whatever its kind; connected components of that mask are the
//! proposals. A component is also the proposal's refined mask, so mask refinement comes
//! from the same network (REFERENCE.md A2 refines each box by a second net; the segmenter
//! route measured well enough on the AR frames not to need one, see BENCHMARKS.md).
//!
//! A proposal's objectness is the mean predicted probability over its pixels.

use burn::tensor::Device;

use crate::LearnError;
use crate::tensors::ImageSize;
use crate::tensors::{rgb_batch, to_vec};
use crate::unet::UNet;

/// Fewest pixels a component needs to be a proposal (smaller ones are noise, and a crop of
/// them would show nothing).
pub const MIN_PIXELS: usize = 12;

/// Most proposals per frame (the largest kept).
pub const MAX_PROPOSALS: usize = 16;

/// One proposal.
#[derive(Debug, Clone, PartialEq)]
pub struct Proposal {
    /// Bounding box `[x0, y0, x1, y1]`, pixels, exclusive upper bounds.
    pub bbox: [u32; 4],
    /// Pixel indices (row-major) of the component: the refined mask.
    pub pixels: Vec<u32>,
    /// Mean objectness probability over the component, in (0.5, 1].
    pub objectness: f32,
}

/// Per-pixel landmark probabilities `[h * w]` for each RGB8 frame of `size`.
pub fn objectness_maps(
    net: &UNet,
    frames: &[&[u8]],
    size: ImageSize,
    device: &Device,
) -> Result<Vec<Vec<f32>>, LearnError> {
    let mut out = Vec::with_capacity(frames.len());
    for chunk in frames.chunks(32) {
        let logits = to_vec(net.forward(rgb_batch(chunk, size, device)))?;
        out.extend(
            logits
                .chunks(size.pixels())
                .map(|c| c.iter().map(|&l| 1.0 / (1.0 + (-l).exp())).collect()),
        );
    }
    Ok(out)
}

/// The proposals of one probability map: 4-connected components of `p > 0.5` with at least
/// [`MIN_PIXELS`] pixels, largest first, at most [`MAX_PROPOSALS`].
pub fn components(prob: &[f32], size: ImageSize) -> Vec<Proposal> {
    let (w, h) = (size.width, size.height);
    let mut label = vec![false; prob.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..prob.len().min(w * h) {
        if label[start] || prob[start] <= 0.5 {
            continue;
        }
        label[start] = true;
        stack.push(start);
        let mut pixels = Vec::new();
        while let Some(i) = stack.pop() {
            pixels.push(i as u32);
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !label[j] && prob[j] > 0.5 {
                    label[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if pixels.len() < MIN_PIXELS {
            continue;
        }
        pixels.sort_unstable();
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        let mut sum = 0.0;
        for &p in &pixels {
            let (x, y) = (p % w as u32, p / w as u32);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x + 1);
            y1 = y1.max(y + 1);
            sum += prob[p as usize];
        }
        out.push(Proposal {
            bbox: [x0, y0, x1, y1],
            objectness: sum / pixels.len() as f32,
            pixels,
        });
    }
    // Largest first; ties by position so the order is a function of the map alone.
    out.sort_by(|a, b| {
        b.pixels
            .len()
            .cmp(&a.pixels.len())
            .then(a.pixels[0].cmp(&b.pixels[0]))
    });
    out.truncate(MAX_PROPOSALS);
    out
}

/// Intersection over union of two boxes.
pub fn box_iou(a: [u32; 4], b: [u32; 4]) -> f64 {
    let ix = f64::from(a[2].min(b[2]).saturating_sub(a[0].max(b[0])));
    let iy = f64::from(a[3].min(b[3]).saturating_sub(a[1].max(b[1])));
    let inter = ix * iy;
    let area =
        |r: [u32; 4]| f64::from(r[2].saturating_sub(r[0])) * f64::from(r[3].saturating_sub(r[1]));
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_are_found_filtered_and_boxed() {
        let size = ImageSize {
            width: 10,
            height: 8,
        };
        let mut p = vec![0.0f32; 80];
        // A 4 x 4 block at (1, 1) of 0.9, a 3 x 5 block at (6, 2) of 0.7, and a lone pixel.
        for y in 1..5 {
            for x in 1..5 {
                p[y * 10 + x] = 0.9;
            }
        }
        for y in 2..7 {
            for x in 6..9 {
                p[y * 10 + x] = 0.7;
            }
        }
        p[79] = 1.0;
        let c = components(&p, size);
        assert_eq!(c.len(), 2, "{c:?}");
        assert_eq!(c[0].bbox, [1, 1, 5, 5]);
        assert_eq!(c[0].pixels.len(), 16);
        assert!((c[0].objectness - 0.9).abs() < 1e-6);
        assert_eq!(c[1].bbox, [6, 2, 9, 7]);
        assert_eq!(c[1].pixels.len(), 15);
        // Diagonal neighbours are not connected.
        let mut d = vec![0.0f32; 80];
        for k in 0..8 {
            d[k * 10 + k] = 1.0;
        }
        assert!(components(&d, size).is_empty());
    }

    #[test]
    fn box_iou_matches_hand_computed_cases() {
        assert_eq!(box_iou([0, 0, 2, 2], [0, 0, 2, 2]), 1.0);
        // Overlap 1 x 2 = 2 of 4 + 4 - 2 = 6.
        assert!((box_iou([0, 0, 2, 2], [1, 0, 3, 2]) - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!(box_iou([0, 0, 1, 1], [5, 5, 6, 6]), 0.0);
    }
}
