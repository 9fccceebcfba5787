//! The direct convolution's intrinsics, written once and instantiated per vector width: the
//! forward register tile and the weight gradient's implicit product for AVX2 + FMA (8 lanes,
//! 16 registers) and AVX-512F (16 lanes, 32 registers).
//!
//! Each instantiation is a module compiled with its target features; its functions are only
//! called after `simd_level` has found those features on the CPU. The two differ
//! only in the vector type and its five operations, the lane count, and how the weight
//! gradient's register tile is shaped: with 8 lanes, two vectors of output channels x 2 kernel
//! rows x 3 taps (12 of 16 registers); with 16 lanes, one vector (16 channels, the narrowest
//! layer's count) x 3 kernel rows x 3 taps, so the 9 independent accumulators still cover
//! the fused multiply-add's latency.

/// Emits a module `$name` of intrinsics kernels over `$vec` (`$lanes` lanes), compiled for
/// `$features`; `$gv` vectors of output channels and up to `$rows` kernel rows per weight
/// gradient tile.
macro_rules! simd_kernels {
    (
        $name:ident, $features:literal, $lanes:literal, $vec:ty,
        zero: $zero:ident, load: $load:ident, set1: $set1:ident, fmadd: $fmadd:ident,
        store: $store:ident, channel_vectors: $gv:literal, rows: $rows:literal
    ) => {
        #[cfg(target_arch = "x86_64")]
        pub(super) mod $name {
            use std::arch::x86_64::{$fmadd, $load, $set1, $store, $vec, $zero};

            use crate::kernels::conv_geometry::ConvGeometry;
            use crate::kernels::direct_conv::tile::{
                self, Block, CB, Tiles, padded_height, padded_width,
            };

            /// Lanes of one vector.
            const L: usize = $lanes;
            /// Vectors of output channels per weight-gradient tile.
            const GV: usize = $gv;
            /// Output channels per weight-gradient block.
            pub(in super::super) const GB: usize = GV * L;

            /// Loads `L` lanes from the front of `s`.
            #[inline]
            #[target_feature(enable = $features)]
            fn load(s: &[f32]) -> $vec {
                let s: &[f32; L] = s[..L].try_into().unwrap_or(&[0.0; L]);
                // SAFETY: `s` is `L` valid floats; unaligned loads are allowed.
                unsafe { $load(s.as_ptr()) }
            }

            /// The forward tile by these intrinsics.
            pub(in super::super) struct Tile;

            impl Tiles<L> for Tile {
                #[inline(always)]
                fn tile<const V: usize>(
                    b: &Block<'_>,
                    oy: usize,
                    ox0: usize,
                ) -> [[[f32; L]; V]; CB] {
                    #[allow(unsafe_code)]
                    // SAFETY: `Tile` runs only inside this module's `block_rows`, which its
                    // callers enter only on a CPU with these features.
                    unsafe {
                        tile(b, oy, ox0)
                    }
                }
            }

            /// The block's output rows ([`tile::block_rows`]) compiled for these features,
            /// with the tile `T` (this module's, or lane loops LLVM vectorises).
            #[target_feature(enable = $features)]
            pub(in super::super) fn block_rows<T: Tiles<L>>(b: &Block<'_>, out: &mut [f32]) {
                tile::block_rows::<L, T>(b, out);
            }

            /// The forward tile of 6 output channels x `V` vectors at output row `oy`,
            /// column `ox0` (the lane tile of [`tile`] in intrinsics).
            #[inline]
            #[target_feature(enable = $features)]
            fn tile<const V: usize>(b: &Block<'_>, oy: usize, ox0: usize) -> [[[f32; L]; V]; CB] {
                let g = b.g;
                let (hp, wp) = (padded_height(g), padded_width(g));
                let mut acc = [[$zero(); V]; CB];
                let mut xv = [$zero(); V];
                // The same iteration as the lane tile: exact chunks leave no bounds checks in
                // the tap loop.
                for (ci, w_ci) in b.weights.chunks_exact(g.kh * g.kw * CB).enumerate() {
                    let plane = &b.padded[ci * hp * wp..(ci + 1) * hp * wp];
                    for (ky, w_row) in w_ci.chunks_exact(g.kw * CB).enumerate() {
                        let row = &plane[(oy + ky) * wp + ox0..(oy + ky + 1) * wp];
                        for (kx, w) in w_row.chunks_exact(CB).enumerate() {
                            for (v, x) in xv.iter_mut().enumerate() {
                                *x = load(&row[kx + v * L..]);
                            }
                            // Index loops of constant length, as in `rows`.
                            for c in 0..CB {
                                let wb = $set1(w[c]);
                                for v in 0..V {
                                    acc[c][v] = $fmadd(xv[v], wb, acc[c][v]);
                                }
                            }
                        }
                    }
                }
                let mut lanes = [[[0f32; L]; V]; CB];
                for (dst, a) in lanes.iter_mut().zip(&acc) {
                    for (d, v) in dst.iter_mut().zip(a) {
                        // SAFETY: `d` holds `L` floats.
                        unsafe { $store(d.as_mut_ptr(), *v) };
                    }
                }
                lanes
            }

            /// The weight gradient of output channels `co0..co0 + GB` (`dw`: their rows,
            /// added to) for kernel rows `ky0..ky0 + R`, from the transposed output gradient
            /// `gt` (`[pixel, coutp]`).
            #[inline]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            fn rows<const R: usize, const KW: usize>(
                g: &ConvGeometry,
                plane: &[f32],
                gt: &[f32],
                coutp: usize,
                co0: usize,
                ci: usize,
                ky0: usize,
                dw: &mut [f32],
            ) {
                let wp = padded_width(g);
                let mut acc = [[[$zero(); GV]; KW]; R];
                for oy in 0..g.oh {
                    let xrows: [&[f32]; R] = std::array::from_fn(|r| {
                        &plane[(oy + ky0 + r) * wp..(oy + ky0 + r + 1) * wp]
                    });
                    let grow = &gt[oy * g.ow * coutp..(oy + 1) * g.ow * coutp];
                    for ox in 0..g.ow {
                        let gp = &grow[ox * coutp + co0..];
                        let gv: [$vec; GV] = std::array::from_fn(|v| load(&gp[v * L..]));
                        // Index loops of constant length: LLVM unrolls them and keeps `acc` in
                        // registers (iterator chains over the slices left it in memory).
                        for r in 0..R {
                            let xr: &[f32; KW] =
                                xrows[r][ox..ox + KW].try_into().unwrap_or(&[0.0; KW]);
                            for kx in 0..KW {
                                let b = $set1(xr[kx]);
                                for v in 0..GV {
                                    acc[r][kx][v] = $fmadd(b, gv[v], acc[r][kx][v]);
                                }
                            }
                        }
                    }
                }
                let per_co = g.k();
                for (r, a) in acc.iter().enumerate() {
                    for (kx, vs) in a.iter().enumerate() {
                        let mut lanes = [0f32; GB];
                        for (v, vec) in vs.iter().enumerate() {
                            // SAFETY: `lanes[v * L..]` holds at least `L` floats.
                            unsafe { $store(lanes[v * L..].as_mut_ptr(), *vec) };
                        }
                        let tap = (ci * g.kh + ky0 + r) * g.kw + kx;
                        for (c, l) in lanes.iter().enumerate() {
                            if let Some(d) = dw.get_mut(c * per_co + tap) {
                                *d += l;
                            }
                        }
                    }
                }
            }

            #[inline]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            fn rows_kw<const R: usize>(
                g: &ConvGeometry,
                plane: &[f32],
                gt: &[f32],
                coutp: usize,
                co0: usize,
                ci: usize,
                ky0: usize,
                dw: &mut [f32],
            ) {
                match g.kw {
                    1 => rows::<R, 1>(g, plane, gt, coutp, co0, ci, ky0, dw),
                    2 => rows::<R, 2>(g, plane, gt, coutp, co0, ci, ky0, dw),
                    _ => rows::<R, 3>(g, plane, gt, coutp, co0, ci, ky0, dw),
                }
            }

            /// The weight gradient of output channels `co0..co0 + GB`: `dw` holds their rows
            /// (`[<= GB, cin, kh, kw]`), added to.
            #[target_feature(enable = $features)]
            pub(in super::super) fn weight_block(
                g: &ConvGeometry,
                padded: &[f32],
                gt: &[f32],
                coutp: usize,
                co0: usize,
                dw: &mut [f32],
            ) {
                let (hp, wp) = (padded_height(g), padded_width(g));
                for ci in 0..g.cin {
                    let plane = &padded[ci * hp * wp..(ci + 1) * hp * wp];
                    // Kernel rows up to `$rows` at a time, the rest in a smaller last group.
                    let mut ky = 0;
                    while ky < g.kh {
                        let r = (g.kh - ky).min($rows);
                        match r {
                            3 => rows_kw::<3>(g, plane, gt, coutp, co0, ci, ky, dw),
                            2 => rows_kw::<2>(g, plane, gt, coutp, co0, ci, ky, dw),
                            _ => rows_kw::<1>(g, plane, gt, coutp, co0, ci, ky, dw),
                        }
                        ky += r;
                    }
                }
            }
        }
    };
}

simd_kernels!(
    avx2, "avx2,fma", 8, __m256,
    zero: _mm256_setzero_ps, load: _mm256_loadu_ps, set1: _mm256_set1_ps,
    fmadd: _mm256_fmadd_ps, store: _mm256_storeu_ps, channel_vectors: 2, rows: 2
);

simd_kernels!(
    avx512, "avx512f", 16, __m512,
    zero: _mm512_setzero_ps, load: _mm512_loadu_ps, set1: _mm512_set1_ps,
    fmadd: _mm512_fmadd_ps, store: _mm512_storeu_ps, channel_vectors: 1, rows: 3
);
