//! Convolutions on host f32 buffers for CPU inference ([`crate::models::fast::FastDepthNet`]):
//! BatchNorm folded into the weights and bias, the activation (and a residual addition) applied
//! as each output tile is written, the input read through its padding, a nearest x2
//! upsampling and a channel concatenation without materialising any of them, and the 3x3
//! stride-1 layers by Winograd's minimal filtering F(4x4, 3x3).
//!
//! **Layouts.** One image at a time: an input part is `[C, h, w]` planes, the output `[C_out,
//! OH, OW]`. Weights are `[C_out, C_in·k·k]` (PyTorch's order).
//!
//! **im2col + gemm** (any kernel, stride, padding): a tile of output rows becomes `col[C_in·k·k,
//! rows·OW]` (gathered through the padding and the upsampling), then `out = W · col` with the
//! `gemm` crate, then bias and activation on that tile while it is in cache. Tiles run in
//! parallel; a layer with fewer tiles than twice the threads runs as one tile whose gemm is
//! parallel itself (deep layers with small planes).
//!
//! **Winograd F(4x4, 3x3)** (Lavin & Gray 2016; 3x3, stride 1, padding 1): each 6x6 input tile
//! `d` and each 3x3 filter `g` are transformed, `V = Bᵀ d B` and `U = G g Gᵀ` (precomputed once
//! per layer, [`winograd_weights`]), the 36 element-wise products summed over input channels
//! are 36 gemms `M_ξ[C_out, T] = U_ξ[C_out, C_in] · V_ξ[C_in, T]` over a block of `T` tiles, and
//! `Y = Aᵀ M A` gives a 4x4 output tile: 36 multiplications per output tile and channel pair
//! instead of 144. The price is rounding: in f32 its outputs differ from the direct
//! convolution's by a few 1e-6 relative to the layer's output scale (3.3e-6 at most measured)
//! (`tests/all/fast_inference.rs` measures it); CPU inference uses it, training does not.
//! It pays when there are enough tiles for the gemms to be efficient
//! ([`WINOGRAD_MIN_TILES`]); smaller planes take im2col.

use rayon::prelude::*;

/// One input of a convolution: `channels` planes of `(h / up) x (w / up)` values, read as if
/// nearest-upsampled by `up` (1 or 2) to the convolution's logical input size.
#[derive(Debug, Clone, Copy)]
pub struct Part<'a> {
    /// `[channels, h / up, w / up]`.
    pub data: &'a [f32],
    /// Planes in `data`.
    pub channels: usize,
    /// Nearest upsampling factor: 1 (read as is) or 2.
    pub up: usize,
}

/// A convolution's logical input: its parts concatenated along channels, `h x w`.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// The parts, in channel order.
    pub parts: &'a [Part<'a>],
    /// Logical height (after upsampling).
    pub h: usize,
    /// Logical width.
    pub w: usize,
}

impl Input<'_> {
    /// Channels of all parts.
    pub fn channels(&self) -> usize {
        self.parts.iter().map(|p| p.channels).sum()
    }

    /// The source row of logical channel `c` and row `y` (in range) and its upsampling factor.
    #[inline]
    fn row(&self, mut c: usize, y: usize) -> (&[f32], usize) {
        for p in self.parts {
            if c < p.channels {
                let (sh, sw) = (self.h / p.up, self.w / p.up);
                let start = (c * sh + y / p.up) * sw;
                return (&p.data[start..start + sw], p.up);
            }
            c -= p.channels;
        }
        unreachable!("channel beyond the input's parts")
    }
}

/// A convolution's padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pad {
    /// `p` zeros on every side.
    Zero(usize),
    /// One reflected row / column on every side (PyTorch's `ReflectionPad2d(1)`).
    Reflect1,
}

impl Pad {
    fn size(self) -> usize {
        match self {
            Pad::Zero(p) => p,
            Pad::Reflect1 => 1,
        }
    }

    /// The source index of padded coordinate `i` (`-pad ..`) along a side of `n`, or `None`
    /// for a zero (padding, or beyond the padded extent).
    #[inline]
    fn map(self, i: isize, n: usize) -> Option<usize> {
        if i >= 0 && (i as usize) < n {
            return Some(i as usize);
        }
        match self {
            Pad::Reflect1 if i == -1 => Some(1),
            Pad::Reflect1 if i == n as isize => Some(n - 2),
            _ => None,
        }
    }
}

/// What is applied to each output value `v` (bias included) as it is written.
#[derive(Debug, Clone, Copy)]
pub enum Epilogue<'a> {
    /// `v`.
    Linear,
    /// `max(v, 0)`.
    Relu,
    /// `max(v + r, 0)` with `r` the residual at the same place (`[C_out, OH, OW]`).
    AddRelu(&'a [f32]),
    /// ELU (α = 1), as [`crate::kernels::elu`] computes it.
    Elu,
    /// DepthNet's head: `1 / (10·sigmoid(v) + 0.01)`.
    SigmoidDepth,
}

impl Epilogue<'_> {
    /// The epilogue on consecutive outputs `vals`, the first at index `start` of the output.
    #[inline(always)]
    fn apply_slice(&self, vals: &mut [f32], start: usize) {
        match self {
            Epilogue::Linear => {}
            Epilogue::Relu => vals.iter_mut().for_each(|v| *v = v.max(0.0)),
            Epilogue::AddRelu(r) => {
                let n = vals.len();
                vals.iter_mut()
                    .zip(&r[start..start + n])
                    .for_each(|(v, r)| *v = (*v + r).max(0.0))
            }
            // Branch-free, so the loop vectorises (the exponential of min(v, 0) is computed for
            // every value and kept where v <= 0).
            Epilogue::Elu => vals.iter_mut().for_each(|v| {
                let e = super::elu::exp_nonpositive(v.min(0.0)) - 1.0;
                *v = if *v > 0.0 { *v } else { e };
            }),
            Epilogue::SigmoidDepth => vals
                .iter_mut()
                .for_each(|v| *v = 1.0 / (10.0 / (1.0 + (-*v).exp()) + 0.01)),
        }
    }
}

/// Fewest 4x4 output tiles for which a 3x3 stride-1 layer takes Winograd rather than im2col
/// (measured on a 2-core Zen 3, DepthNet at 128x416: research/issue44).
pub const WINOGRAD_MIN_TILES: usize = 12;

/// About how many output tiles a Winograd block has (one block: its input transform, 36 gemms
/// and output transform on one thread); measured on the layers of DepthNet at 128x416.
const WINOGRAD_BLOCK: usize = 64;

/// Elements of one im2col tile (1 MiB of f32).
const COL_ELEMS: usize = 1 << 18;

/// A convolution ready for inference: weights with BatchNorm folded in, bias, geometry.
#[derive(Debug, Clone)]
pub struct ConvLayer {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel side.
    pub k: usize,
    /// Stride (both directions).
    pub stride: usize,
    /// Padding.
    pub pad: Pad,
    /// `[c_out, c_in·k·k]`. Read-only after [`ConvLayer::new`] in effect: Winograd's weights
    /// are computed from it there.
    pub weight: Vec<f32>,
    /// `[c_out]`.
    pub bias: Vec<f32>,
    /// Winograd's transformed weights `[36, c_out, c_in]` (3x3 stride-1 layers with padding 1).
    winograd: Option<Vec<f32>>,
}

impl ConvLayer {
    /// A layer from its weights `[c_out, c_in, k, k]` and bias; Winograd's weights are
    /// computed when the layer can use them (3x3, stride 1, padding 1, at least 8 channels
    /// each side).
    pub fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        stride: usize,
        pad: Pad,
        weight: Vec<f32>,
        bias: Vec<f32>,
    ) -> Self {
        assert_eq!(weight.len(), c_out * c_in * k * k, "conv weight size");
        assert_eq!(bias.len(), c_out, "conv bias size");
        let winograd = (k == 3 && stride == 1 && pad.size() == 1 && c_in >= 8 && c_out >= 8)
            .then(|| winograd_weights(&weight, c_out, c_in));
        Self {
            c_in,
            c_out,
            k,
            stride,
            pad,
            weight,
            bias,
            winograd,
        }
    }

    /// Output size on an `h x w` input.
    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        let p = self.pad.size();
        (
            (h + 2 * p - self.k) / self.stride + 1,
            (w + 2 * p - self.k) / self.stride + 1,
        )
    }

    /// The convolution of `input` with `epilogue` applied: `[c_out, OH, OW]` and `(OH, OW)`.
    pub fn forward(&self, input: Input, epilogue: Epilogue) -> (Vec<f32>, (usize, usize)) {
        self.forward_with(input, epilogue, true)
    }

    /// [`Self::forward`], with Winograd allowed or not (tests compare both).
    pub fn forward_with(
        &self,
        input: Input,
        epilogue: Epilogue,
        allow_winograd: bool,
    ) -> (Vec<f32>, (usize, usize)) {
        assert_eq!(input.channels(), self.c_in, "conv input channels");
        assert!(
            input.parts.iter().all(|p| p.up == 1 || p.up == 2),
            "inputs are upsampled by 1 or 2"
        );
        let (oh, ow) = self.out_size(input.h, input.w);
        let mut out = vec![0.0f32; self.c_out * oh * ow];
        let tiles = oh.div_ceil(4) * ow.div_ceil(4);
        let winograd = allow_winograd && self.winograd.is_some() && tiles >= WINOGRAD_MIN_TILES;
        // A row of `cbw bench --profile-ops`, named like burn's conv2d rows.
        let _scope = burn_flex::profile::Scope::new(
            match (winograd, self.c_out < 8) {
                (true, _) => "cbw_conv_winograd",
                (false, true) => "cbw_conv_direct",
                (false, false) => "cbw_conv_im2col",
            },
            || {
                format!(
                    "[1, {}, {}, {}] w[{}, {}, {}, {}]",
                    self.c_in, input.h, input.w, self.c_out, self.c_in, self.k, self.k
                )
            },
        );
        match &self.winograd {
            Some(u) if winograd => winograd_conv(self, u, input, (oh, ow), &mut out, epilogue),
            _ if self.c_out < 8 => direct_few_outputs(self, input, (oh, ow), &mut out, epilogue),
            _ => im2col(self, input, (oh, ow), &mut out, epilogue),
        }
        (out, (oh, ow))
    }
}

/// A raw pointer that may cross rayon threads (each task writes its own elements).
#[derive(Clone, Copy)]
struct Ptr(*mut f32);
unsafe impl Send for Ptr {}
unsafe impl Sync for Ptr {}

impl Ptr {
    /// The pointer (a method, so a closure captures the whole `Ptr`, which is `Sync`, rather
    /// than its raw field).
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// `dst[m, n] = lhs[m, k] · rhs[k, n]`, all row-major with the given row strides, on the calling
/// thread.
///
/// # Safety
/// The three buffers hold the extents described.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_rm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: usize,
    lhs: *const f32,
    lhs_rs: usize,
    rhs: *const f32,
    rhs_rs: usize,
) {
    // SAFETY: forwarded from the caller.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            lhs,
            1,
            lhs_rs as isize,
            rhs,
            1,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The im2col + gemm path (see the module docs).
fn im2col(l: &ConvLayer, input: Input, (oh, ow): (usize, usize), out: &mut [f32], epi: Epilogue) {
    let kk = l.c_in * l.k * l.k;
    let plane = oh * ow;
    let mut rows = (COL_ELEMS / (kk * ow).max(1)).clamp(1, oh);
    let threads = rayon::current_num_threads();
    if oh.div_ceil(rows) < 2 * threads {
        rows = oh;
    }
    let tiles: Vec<(usize, usize)> = (0..oh)
        .step_by(rows)
        .map(|r0| (r0, (r0 + rows).min(oh)))
        .collect();
    let ptr = Ptr(out.as_mut_ptr());
    // Output channels `cos` of the tile `r0 .. r1` from its `col`: gemm, bias, epilogue.
    let finish = |col: &[f32], (r0, r1): (usize, usize), cos: std::ops::Range<usize>| {
        let n = (r1 - r0) * ow;
        let p = ptr;
        // SAFETY: this (tile, channel range) writes columns r0·ow .. r1·ow of its output rows
        // (disjoint from other tasks); the weight and col extents are as described.
        unsafe {
            gemm_rm(
                cos.len(),
                n,
                kk,
                p.0.add(cos.start * plane + r0 * ow),
                plane,
                l.weight.as_ptr().add(cos.start * kk),
                kk,
                col.as_ptr(),
                n,
            );
        }
        for co in cos {
            let b = l.bias[co];
            let start = co * plane + r0 * ow;
            // SAFETY: the same disjoint region the gemm wrote.
            let dst = unsafe { std::slice::from_raw_parts_mut(p.0.add(start), n) };
            dst.iter_mut().for_each(|v| *v += b);
            epi.apply_slice(dst, start);
        }
    };
    if tiles.len() == 1 {
        // One tile (a small plane): one col, the output channels split across the threads.
        let mut col = vec![0.0f32; kk * oh * ow];
        fill_col(l, input, (0, oh), ow, &mut col);
        let step = l.c_out.div_ceil(2 * threads).next_multiple_of(8);
        let chunks: Vec<_> = (0..l.c_out)
            .step_by(step)
            .map(|a| a..(a + step).min(l.c_out))
            .collect();
        chunks
            .into_par_iter()
            .for_each(|cos| finish(&col, (0, oh), cos));
    } else {
        tiles
            .into_par_iter()
            .for_each_init(Vec::new, |col: &mut Vec<f32>, (r0, r1)| {
                col.resize(kk * (r1 - r0) * ow, 0.0);
                fill_col(l, input, (r0, r1), ow, col);
                finish(col, (r0, r1), 0..l.c_out);
            });
    }
}

/// im2col of output rows `r0 .. r1`: `col[(c·k + ky)·k + kx, (oy - r0)·ow + ox]`, from each
/// input row padded once.
fn fill_col(l: &ConvLayer, input: Input, (r0, r1): (usize, usize), ow: usize, col: &mut [f32]) {
    let (k, s, p) = (l.k, l.stride, l.pad.size());
    let n = (r1 - r0) * ow;
    // x from -p; long enough for the last output's window.
    let width = ((ow - 1) * s + k).max(input.w + 2 * p);
    let mut prow = vec![0.0f32; width];
    for c in 0..l.c_in {
        for ky in 0..k {
            for oy in r0..r1 {
                let iy = (oy * s + ky) as isize - p as isize;
                let zero = match l.pad.map(iy, input.h) {
                    Some(y) => {
                        padded_row(&input, l.pad, c, y, &mut prow);
                        false
                    }
                    None => true,
                };
                for kx in 0..k {
                    let seg = &mut col[((c * k + ky) * k + kx) * n + (oy - r0) * ow..][..ow];
                    if zero {
                        seg.fill(0.0);
                    } else if s == 1 {
                        seg.copy_from_slice(&prow[kx..kx + ow]);
                    } else {
                        for (ox, v) in seg.iter_mut().enumerate() {
                            *v = prow[ox * s + kx];
                        }
                    }
                }
            }
        }
    }
}

/// A direct convolution for layers with few output channels (DepthNet's head, 16 -> 1), where
/// a gemm of one row would be mostly overhead: per output row, each padded input row is
/// multiply-added into the outputs' accumulators, one kernel tap at a time.
fn direct_few_outputs(
    l: &ConvLayer,
    input: Input,
    (oh, ow): (usize, usize),
    out: &mut [f32],
    epi: Epilogue,
) {
    let (k, s, p) = (l.k, l.stride, l.pad.size());
    let plane = oh * ow;
    let width = ((ow - 1) * s + k).max(input.w + 2 * p);
    let ptr = Ptr(out.as_mut_ptr());
    (0..oh).into_par_iter().for_each_init(
        || (vec![0.0f32; width], vec![0.0f32; l.c_out * ow]),
        |(prow, acc), oy| {
            for (co, a) in acc.chunks_mut(ow).enumerate() {
                a.fill(l.bias[co]);
            }
            for c in 0..l.c_in {
                for ky in 0..k {
                    let iy = (oy * s + ky) as isize - p as isize;
                    let Some(y) = l.pad.map(iy, input.h) else {
                        continue;
                    };
                    padded_row(&input, l.pad, c, y, prow);
                    for (co, a) in acc.chunks_mut(ow).enumerate() {
                        let taps = &l.weight[((co * l.c_in + c) * k + ky) * k..][..k];
                        for (kx, &wt) in taps.iter().enumerate() {
                            if s == 1 {
                                for (v, x) in a.iter_mut().zip(&prow[kx..kx + ow]) {
                                    *v += wt * x;
                                }
                            } else {
                                for (ox, v) in a.iter_mut().enumerate() {
                                    *v += wt * prow[ox * s + kx];
                                }
                            }
                        }
                    }
                }
            }
            for (co, a) in acc.chunks_mut(ow).enumerate() {
                let start = co * plane + oy * ow;
                epi.apply_slice(a, start);
                // SAFETY: output row oy of every channel is written by this task only.
                let dst = unsafe { std::slice::from_raw_parts_mut(ptr.get().add(start), ow) };
                dst.copy_from_slice(a);
            }
        },
    );
}

/// `U = G g Gᵀ` for every (output, input) channel pair: `[36, c_out, c_in]` from `[c_out, c_in,
/// 3, 3]` (computed in f64).
pub fn winograd_weights(weight: &[f32], c_out: usize, c_in: usize) -> Vec<f32> {
    const G: [[f64; 3]; 6] = [
        [0.25, 0.0, 0.0],
        [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
        [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
        [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
        [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
        [0.0, 0.0, 1.0],
    ];
    let pairs = c_out * c_in;
    let mut u = vec![0.0f32; 36 * pairs];
    for pair in 0..pairs {
        let g = &weight[pair * 9..pair * 9 + 9];
        // t = G g (6x3), then t Gᵀ (6x6).
        let mut t = [[0.0f64; 3]; 6];
        for (i, gi) in G.iter().enumerate() {
            for j in 0..3 {
                t[i][j] = (0..3).map(|r| gi[r] * g[r * 3 + j] as f64).sum();
            }
        }
        for (i, ti) in t.iter().enumerate() {
            for (j, gj) in G.iter().enumerate() {
                let v: f64 = (0..3).map(|q| ti[q] * gj[q]).sum();
                u[(i * 6 + j) * pairs + pair] = v as f32;
            }
        }
    }
    u
}

/// Tiles transformed together, one per SIMD lane.
const LANES: usize = 8;

/// Eight columns (one per lane) of a 6-row tile.
type Col6 = [[f32; LANES]; 6];

/// `Bᵀ d` for one column `d` (six rows given one by one) of a 6x6 tile, in each lane, into `o`
/// (out-parameters, so no array is moved through memcpy).
#[inline(always)]
fn bt(d: [&[f32; LANES]; 6], o: &mut Col6) {
    for l in 0..LANES {
        let (d0, d1, d2, d3, d4, d5) = (d[0][l], d[1][l], d[2][l], d[3][l], d[4][l], d[5][l]);
        o[0][l] = 4.0 * d0 - 5.0 * d2 + d4;
        o[1][l] = -4.0 * (d1 + d2) + d3 + d4;
        o[2][l] = 4.0 * (d1 - d2) - d3 + d4;
        o[3][l] = -2.0 * (d1 - d3) - d2 + d4;
        o[4][l] = 2.0 * (d1 - d3) - d2 + d4;
        o[5][l] = 4.0 * d1 - 5.0 * d3 + d5;
    }
}

/// `Aᵀ m` for one column `m` (six rows given one by one) of a 6x6 product, in each lane, into
/// `o`.
#[inline(always)]
fn at(m: [&[f32; LANES]; 6], o: &mut [[f32; LANES]; 4]) {
    for l in 0..LANES {
        let (a, b) = (m[1][l] + m[2][l], m[1][l] - m[2][l]);
        let (c, d) = (m[3][l] + m[4][l], m[3][l] - m[4][l]);
        o[0][l] = m[0][l] + a + c;
        o[1][l] = b + 2.0 * d;
        o[2][l] = a + 4.0 * c;
        o[3][l] = b + 8.0 * d + m[5][l];
    }
}

/// The Winograd path (see the module docs).
fn winograd_conv(
    l: &ConvLayer,
    u: &[f32],
    input: Input,
    (oh, ow): (usize, usize),
    out: &mut [f32],
    epi: Epilogue,
) {
    let (ty, tx) = (oh.div_ceil(4), ow.div_ceil(4));
    let tiles = ty * tx;
    let threads = rayon::current_num_threads();
    // At least two blocks per thread where the layer has the tiles for it, whole lanes.
    // Whole tile rows per block (so no run of lanes is cut short inside a row), about
    // WINOGRAD_BLOCK tiles; one block of all tiles when that leaves too few blocks to share.
    let rows = (WINOGRAD_BLOCK / tx).max(1);
    let block = if ty.div_ceil(rows) < 2 * threads && threads > 1 {
        tiles
    } else {
        rows * tx
    };
    let blocks = tiles.div_ceil(block);
    let pad = l.pad;
    // Padded source coordinates of each tile's six rows and columns.
    let map = |t: usize, n: usize| -> [Option<usize>; 6] {
        std::array::from_fn(|r| pad.map((4 * t + r) as isize - 1, n))
    };
    let g = Wino {
        l,
        u,
        input,
        ymaps: (0..ty).map(|t| map(t, input.h)).collect(),
        tx,
        tiles,
        block,
        oh,
        ow,
        out: Ptr(out.as_mut_ptr()),
        epi,
    };
    let avx2 = avx2_fma();
    if blocks < 2 * threads && threads > 1 {
        // Few tiles (a deep layer's small plane): one block of all of them, each phase split
        // across the threads (channels, then the 36 products, then output channels).
        g.wide(avx2);
        return;
    }
    (0..blocks).into_par_iter().for_each(|b| {
        SCRATCH.with(|scratch| {
            let (v, m) = &mut *scratch.borrow_mut();
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU has AVX2 and FMA (checked at run time).
                unsafe { g.block_avx2(b, v, m) };
                return;
            }
            let _ = avx2;
            g.block(b, v, m)
        })
    });
}

/// `dst[..len] = lanes[..len]`, a whole vector when `len` is [`LANES`].
#[inline(always)]
fn store_lanes(dst: &mut [f32], lanes: &[f32; LANES], len: usize) {
    if len == LANES {
        let dst: &mut [f32; LANES] = (&mut dst[..LANES]).try_into().expect("LANES values");
        *dst = *lanes;
    } else {
        for (d, v) in dst[..len].iter_mut().zip(lanes) {
            *d = *v;
        }
    }
}

/// `lanes[..len] = src[..len]`, a whole vector when `len` is [`LANES`].
#[inline(always)]
fn load_lanes(lanes: &mut [f32; LANES], src: &[f32], len: usize) {
    if len == LANES {
        let src: &[f32; LANES] = (&src[..LANES]).try_into().expect("LANES values");
        *lanes = *src;
    } else {
        for (l, v) in lanes[..len].iter_mut().zip(src) {
            *l = *v;
        }
    }
}

/// Whether this CPU has AVX2 and FMA (the transforms are compiled for them too).
fn avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

thread_local! {
    /// Each thread's Winograd block buffers (V and M), kept between blocks and layers.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// One Winograd layer call's shared state.
struct Wino<'a> {
    l: &'a ConvLayer,
    u: &'a [f32],
    input: Input<'a>,
    ymaps: Vec<[Option<usize>; 6]>,
    tx: usize,
    tiles: usize,
    block: usize,
    oh: usize,
    ow: usize,
    out: Ptr,
    epi: Epilogue<'a>,
}

// SAFETY: `out` is written at disjoint places by each block; everything else is shared reads.
unsafe impl Sync for Wino<'_> {}

impl Wino<'_> {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block_avx2(&self, b: usize, v: &mut Vec<f32>, m: &mut Vec<f32>) {
        self.block(b, v, m)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn input_transform_avx2(
        &self,
        cs: std::ops::Range<usize>,
        runs: &[(usize, usize, usize, usize)],
        n: usize,
        v: Ptr,
    ) {
        self.input_transform(cs, runs, n, v)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn output_transform_avx2(
        &self,
        cos: std::ops::Range<usize>,
        runs: &[(usize, usize, usize, usize)],
        n: usize,
        m: Ptr,
    ) {
        self.output_transform(cos, runs, n, m)
    }

    /// All tiles as one block, each phase parallel over its own index (channels, products,
    /// output channels).
    fn wide(&self, avx2: bool) {
        let (c_in, c_out, n) = (self.l.c_in, self.l.c_out, self.tiles);
        let mut v = vec![0.0f32; 36 * c_in * n];
        let mut m = vec![0.0f32; 36 * c_out * n];
        let (vp, mp) = (Ptr(v.as_mut_ptr()), Ptr(m.as_mut_ptr()));
        let runs = self.runs(0, n);
        let chunks = |c: usize| -> Vec<std::ops::Range<usize>> {
            let step = c.div_ceil(4 * rayon::current_num_threads()).max(1);
            (0..c).step_by(step).map(|a| a..(a + step).min(c)).collect()
        };
        chunks(c_in).into_par_iter().for_each(|cs| {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU has AVX2 and FMA (checked at run time).
                unsafe { self.input_transform_avx2(cs, &runs, n, vp) };
                return;
            }
            let _ = avx2;
            self.input_transform(cs, &runs, n, vp)
        });
        (0..36)
            .into_par_iter()
            .for_each(|xi| self.product(xi, n, vp, mp));
        chunks(c_out).into_par_iter().for_each(|cos| {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: as above.
                unsafe { self.output_transform_avx2(cos, &runs, n, mp) };
                return;
            }
            self.output_transform(cos, &runs, n, mp)
        });
        drop((v, m));
    }

    /// Block `b`: input transform, 36 gemms, output transform.
    #[inline(always)]
    fn block(&self, b: usize, v: &mut Vec<f32>, m: &mut Vec<f32>) {
        let (c_in, c_out) = (self.l.c_in, self.l.c_out);
        let t0 = b * self.block;
        let n = self.block.min(self.tiles - t0);
        v.resize(36 * c_in * n, 0.0);
        m.resize(36 * c_out * n, 0.0);
        let runs = self.runs(t0, n);
        let (vp, mp) = (Ptr(v.as_mut_ptr()), Ptr(m.as_mut_ptr()));
        self.input_transform(0..c_in, &runs, n, vp);
        for xi in 0..36 {
            self.product(xi, n, vp, mp);
        }
        self.output_transform(0..c_out, &runs, n, mp);
    }

    /// Tiles `t0 .. t0 + n` as runs along one tile row: (tile row, first tile column, count,
    /// index of the first among the `n`).
    fn runs(&self, t0: usize, n: usize) -> Vec<(usize, usize, usize, usize)> {
        let mut runs = Vec::new();
        let mut tile = t0;
        while tile < t0 + n {
            let (tyi, txi) = (tile / self.tx, tile % self.tx);
            let count = (self.tx - txi).min(t0 + n - tile);
            runs.push((tyi, txi, count, tile - t0));
            tile += count;
        }
        runs
    }

    // Index loops over lanes, rows and columns read like the transforms' formulas.
    #[allow(clippy::needless_range_loop)]
    /// The input transform of channels `cs` over `n` tiles, LANES at a time: `V[ξ, c, t] = (Bᵀ
    /// d B)_ξ` into `v` (`[36, c_in, n]`).
    #[inline(always)]
    fn input_transform(
        &self,
        cs: std::ops::Range<usize>,
        runs: &[(usize, usize, usize, usize)],
        n: usize,
        v: Ptr,
    ) {
        let c_in = self.l.c_in;
        let mut d = [[[0.0f32; LANES]; 6]; 6];
        let mut cols = [[[0.0f32; LANES]; 6]; 6];
        let mut vals = [[0.0f32; LANES]; 6];
        let (w, pad) = (self.input.w, self.l.pad);
        for c in cs {
            for &(tyi, tx0, count, first) in runs {
                // The tile row's six source rows (None: a zero row) and their upsampling.
                let mut up = 1;
                let rows: [Option<&[f32]>; 6] = std::array::from_fn(|r| {
                    self.ymaps[tyi][r].map(|y| {
                        let (src, u) = self.input.row(c, y);
                        up = u;
                        src
                    })
                });
                for g in (0..count).step_by(LANES) {
                    let len = LANES.min(count - g);
                    let x0 = (4 * (tx0 + g)) as isize - 1;
                    if len == LANES && x0 >= 0 && x0 as usize + 4 * LANES + 2 <= w {
                        // Eight interior tiles: fixed offsets into one stretch of each row.
                        let x0 = x0 as usize;
                        for (r, src) in rows.iter().enumerate() {
                            match (src, up) {
                                (None, _) => (0..6).for_each(|q| d[q][r] = [0.0; LANES]),
                                (Some(src), 1) => {
                                    let s: &[f32; 4 * LANES + 2] = src[x0..x0 + 4 * LANES + 2]
                                        .try_into()
                                        .expect("a stretch of the row");
                                    for (q, dq) in d.iter_mut().enumerate() {
                                        for lane in 0..LANES {
                                            dq[r][lane] = s[4 * lane + q];
                                        }
                                    }
                                }
                                (Some(src), _) => {
                                    // Upsampled x2: x0 + 4·lane + q reads source (x0 - 1) / 2
                                    // + 2·lane + [0, 1, 1, 2, 2, 3][q].
                                    const OFF: [usize; 6] = [0, 1, 1, 2, 2, 3];
                                    let b = (x0 - 1) / 2;
                                    let s: &[f32; 2 * LANES + 2] = src[b..b + 2 * LANES + 2]
                                        .try_into()
                                        .expect("a stretch of the row");
                                    for (q, dq) in d.iter_mut().enumerate() {
                                        for lane in 0..LANES {
                                            dq[r][lane] = s[2 * lane + OFF[q]];
                                        }
                                    }
                                }
                            }
                        }
                    } else {
                        // Lanes past `len` keep stale values; their results are not stored.
                        for lane in 0..len {
                            let x0 = (4 * (tx0 + g + lane)) as isize - 1;
                            let inside = x0 >= 0 && x0 as usize + 6 <= w;
                            for (r, src) in rows.iter().enumerate() {
                                match (src, inside, up) {
                                    (None, ..) => (0..6).for_each(|q| d[q][r][lane] = 0.0),
                                    (Some(src), true, 1) => {
                                        let src = &src[x0 as usize..x0 as usize + 6];
                                        (0..6).for_each(|q| d[q][r][lane] = src[q]);
                                    }
                                    (Some(src), true, _) => (0..6).for_each(|q| {
                                        d[q][r][lane] = src[(x0 as usize + q) >> 1];
                                    }),
                                    (Some(src), false, _) => (0..6).for_each(|q| {
                                        d[q][r][lane] = match pad.map(x0 + q as isize, w) {
                                            Some(x) => src[x / up],
                                            None => 0.0,
                                        };
                                    }),
                                }
                            }
                        }
                    }
                    // d[q] is column q; Bᵀ on each column, then Bᵀ on each row of the result.
                    for (q, col) in cols.iter_mut().enumerate() {
                        bt(d[q].each_ref(), col);
                    }
                    let t = first + g;
                    for i in 0..6 {
                        bt(std::array::from_fn(|q| &cols[q][i]), &mut vals);
                        for (j, val) in vals.iter().enumerate() {
                            let at = ((i * 6 + j) * c_in + c) * n + t;
                            // SAFETY: within V, and channel c's values are written by this
                            // call only.
                            let dst = unsafe { std::slice::from_raw_parts_mut(v.0.add(at), len) };
                            store_lanes(dst, val, len);
                        }
                    }
                }
            }
        }
    }

    /// `M_ξ = U_ξ · V_ξ` over `n` tiles.
    #[inline(always)]
    fn product(&self, xi: usize, n: usize, v: Ptr, m: Ptr) {
        let (c_in, c_out) = (self.l.c_in, self.l.c_out);
        // SAFETY: U_ξ is [c_out, c_in], V_ξ [c_in, n], M_ξ [c_out, n], all in bounds; M_ξ is
        // written by this call only.
        unsafe {
            gemm_rm(
                c_out,
                n,
                c_in,
                m.0.add(xi * c_out * n),
                n,
                self.u.as_ptr().add(xi * c_out * c_in),
                c_in,
                v.0.add(xi * c_in * n),
                n,
            );
        }
    }

    #[allow(clippy::needless_range_loop)]
    /// The output transform `Y = Aᵀ M A` of output channels `cos`, LANES tiles at a time, then
    /// bias and epilogue, cropped to the output.
    #[inline(always)]
    fn output_transform(
        &self,
        cos: std::ops::Range<usize>,
        runs: &[(usize, usize, usize, usize)],
        n: usize,
        m: Ptr,
    ) {
        let c_out = self.l.c_out;
        // SAFETY: M was written in full by the products before this runs.
        let m = unsafe { std::slice::from_raw_parts(m.0, 36 * c_out * n) };
        let plane = self.oh * self.ow;
        let mut line = [0.0f32; 4 * LANES];
        let mut mm = [[[0.0f32; LANES]; 6]; 6];
        let mut ocols = [[[0.0f32; LANES]; 4]; 6];
        let mut yi = [[0.0f32; LANES]; 4];
        for co in cos {
            let bias = self.l.bias[co];
            for &(tyi, tx0, count, first) in runs {
                for g in (0..count).step_by(LANES) {
                    let len = LANES.min(count - g);
                    let t = first + g;
                    for (q, col) in mm.iter_mut().enumerate() {
                        for (r, lanes) in col.iter_mut().enumerate() {
                            let at = ((r * 6 + q) * c_out + co) * n + t;
                            load_lanes(lanes, &m[at..], len);
                        }
                    }
                    // mm[q] is column q: Aᵀ on each column, then Aᵀ on each of the 4 rows.
                    for (q, col) in ocols.iter_mut().enumerate() {
                        at(mm[q].each_ref(), col);
                    }
                    let (oy, ox) = (4 * tyi, 4 * (tx0 + g));
                    let cols_out = (4 * len).min(self.ow - ox);
                    for i in 0..4.min(self.oh - oy) {
                        at(std::array::from_fn(|q| &ocols[q][i]), &mut yi);
                        for lane in 0..LANES {
                            for j in 0..4 {
                                line[4 * lane + j] = yi[j][lane] + bias;
                            }
                        }
                        let start = co * plane + (oy + i) * self.ow + ox;
                        self.epi.apply_slice(&mut line[..cols_out], start);
                        // SAFETY: each (co, tile) output is written by this block only.
                        let dst = unsafe {
                            std::slice::from_raw_parts_mut(self.out.0.add(start), cols_out)
                        };
                        if cols_out == 4 * LANES {
                            let dst: &mut [f32; 4 * LANES] =
                                dst.try_into().expect("4 * LANES values");
                            *dst = line;
                        } else {
                            for (d, v) in dst.iter_mut().zip(&line) {
                                *d = *v;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Row `y` (in range) of logical channel `c` of `input`, padded: `dst[i]` is x = i - p with p
/// the padding's size, so `dst` starts with the left padding; positions past the right padding
/// (a Winograd tile's overhang) are zeros.
#[inline(always)]
fn padded_row(input: &Input, pad: Pad, c: usize, y: usize, dst: &mut [f32]) {
    let (src, up) = input.row(c, y);
    let (w, p) = (input.w, pad.size());
    let inner = &mut dst[p..p + w];
    if up == 1 {
        inner.copy_from_slice(&src[..w]);
    } else {
        // up is 2: each source value twice.
        for (pair, v) in inner.chunks_mut(2).zip(src) {
            pair.fill(*v);
        }
    }
    let at = |x: isize| match pad.map(x, w) {
        Some(x) => src[x / up],
        None => 0.0,
    };
    for (i, v) in dst[..p].iter_mut().enumerate() {
        *v = at(i as isize - p as isize);
    }
    for (k, v) in dst[p + w..].iter_mut().enumerate() {
        *v = at((w + k) as isize);
    }
}

/// Max pooling 3x3, stride 2, padding 1 (ResNet's stem): `[c, h, w]` -> `[c, OH, OW]`.
pub fn max_pool_3x3_s2(x: &[f32], c: usize, h: usize, w: usize) -> (Vec<f32>, (usize, usize)) {
    let _scope = burn_flex::profile::Scope::new("cbw_max_pool", || format!("[1, {c}, {h}, {w}]"));
    let (oh, ow) = ((h + 2 - 3) / 2 + 1, (w + 2 - 3) / 2 + 1);
    let mut out = vec![0.0f32; c * oh * ow];
    out.par_chunks_mut(oh * ow)
        .zip(x.par_chunks(h * w))
        .for_each(|(o, src)| {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut best = f32::NEG_INFINITY;
                    for ky in 0..3 {
                        let iy = (2 * oy + ky) as isize - 1;
                        if iy < 0 || iy as usize >= h {
                            continue;
                        }
                        let row = &src[iy as usize * w..][..w];
                        for kx in 0..3 {
                            let ix = (2 * ox + kx) as isize - 1;
                            if ix >= 0 && (ix as usize) < w {
                                best = best.max(row[ix as usize]);
                            }
                        }
                    }
                    o[oy * ow + ox] = best;
                }
            }
        });
    (out, (oh, ow))
}
