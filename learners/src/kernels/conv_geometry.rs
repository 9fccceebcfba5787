//! The sizes and hyper-parameters of one 2-D convolution, shared by every convolution kernel.

/// Sizes and hyper-parameters of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    /// Images in the batch.
    pub batch: usize,
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride `[y, x]`.
    pub stride: [usize; 2],
    /// Zero padding `[y, x]` on both sides.
    pub padding: [usize; 2],
    /// Dilation `[y, x]`.
    pub dilation: [usize; 2],
    /// Output height.
    pub oh: usize,
    /// Output width.
    pub ow: usize,
}

impl ConvGeometry {
    /// The geometry of a convolution of input `x = [b, cin, h, w]` with weight
    /// `[cout, cin, kh, kw]`.
    pub fn new(
        x: [usize; 4],
        weight: [usize; 4],
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
    ) -> Result<Self, String> {
        let [batch, cin, h, w] = x;
        let [cout, wcin, kh, kw] = weight;
        if wcin != cin {
            return Err(format!(
                "weight expects {wcin} input channels, input has {cin}"
            ));
        }
        if stride.contains(&0) || dilation.contains(&0) || kh == 0 || kw == 0 {
            return Err("stride, dilation and kernel size must be positive".into());
        }
        let out = |size: usize, k: usize, s: usize, p: usize, d: usize| -> Option<usize> {
            let span = d * (k - 1) + 1;
            (size + 2 * p).checked_sub(span).map(|v| v / s + 1)
        };
        let (Some(oh), Some(ow)) = (
            out(h, kh, stride[0], padding[0], dilation[0]),
            out(w, kw, stride[1], padding[1], dilation[1]),
        ) else {
            return Err(format!(
                "kernel {kh}x{kw} does not fit the padded {h}x{w} input"
            ));
        };
        Ok(Self {
            batch,
            cin,
            h,
            w,
            cout,
            kh,
            kw,
            stride,
            padding,
            dilation,
            oh,
            ow,
        })
    }

    /// Rows of the im2col matrix (`cin * kh * kw`).
    pub fn k(&self) -> usize {
        self.cin * self.kh * self.kw
    }

    /// Output pixels per channel.
    pub fn n(&self) -> usize {
        self.oh * self.ow
    }

    pub(super) fn input_len(&self) -> usize {
        self.cin * self.h * self.w
    }

    pub(super) fn output_len(&self) -> usize {
        self.cout * self.n()
    }

    /// Threads each image's matrix product gets: all of the pool's when there are fewer
    /// images than threads (batch-1 inference would otherwise run on one core) and the
    /// product is large enough to pay for the split (at 3M multiply-adds, ResNet8's first
    /// layer, splitting made batch-1 ResNet8 slower), else one.
    pub(super) fn intra_image_threads(&self) -> usize {
        const SPLIT_MACS: usize = 8 << 20;
        let threads = rayon::current_num_threads();
        if self.batch < threads && self.cout * self.k() * self.n() >= SPLIT_MACS {
            threads
        } else {
            1
        }
    }

    /// For a stride-1, undilated, non-pointwise convolution: its weight flipped in space and
    /// transposed in channels (`[cin, cout, kh, kw]`) and the geometry of the convolution of
    /// the output gradient with it that gives the input gradient.
    pub(super) fn input_gradient_as_convolution(
        &self,
        weight: &[f32],
    ) -> Option<(Vec<f32>, ConvGeometry)> {
        let (kh, kw) = (self.kh, self.kw);
        let [py, px] = self.padding;
        if self.stride != [1, 1] || self.dilation != [1, 1] || self.pointwise() {
            return None;
        }
        if py + 1 > kh || px + 1 > kw {
            return None;
        }
        let g = ConvGeometry::new(
            [self.batch, self.cout, self.oh, self.ow],
            [self.cin, self.cout, kh, kw],
            [1, 1],
            [kh - 1 - py, kw - 1 - px],
            [1, 1],
        )
        .ok()?;
        if (g.oh, g.ow) != (self.h, self.w) {
            return None;
        }
        let mut flipped = vec![0f32; weight.len()];
        for co in 0..self.cout {
            for ci in 0..self.cin {
                for i in 0..kh {
                    for j in 0..kw {
                        flipped[((ci * self.cout + co) * kh + (kh - 1 - i)) * kw + (kw - 1 - j)] =
                            weight[((co * self.cin + ci) * kh + i) * kw + j];
                    }
                }
            }
        }
        Some((flipped, g))
    }

    /// A 1x1 convolution with stride 1 and no padding: the input is its own im2col matrix.
    pub(super) fn pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == [1, 1] && self.padding == [0, 0]
    }
}
