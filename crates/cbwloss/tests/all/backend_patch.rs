//! The patched CPU backend (`vendor/burn-flex`, see `vendor/patches/PATCHES.md`) against independent
//! references: 2D convolution forward, input gradient, weight gradient and bias gradient
//! against direct f64 loops written here, for strides, paddings (including padding beyond the
//! kernel's reach), dilation, groups, 1x1 and even kernels, multi-tile images and the batched
//! path (deep layers with small planes); and the strided element-wise paths (permuted and
//! broadcast operands) against index arithmetic; 2D max pooling with indices (the direct f32
//! path) and its backward against direct loops; and that the convolution outputs, no longer
//! zeroed first, are written in full.

use burn::tensor::{module::conv2d, ops::ConvOptions, DType, Tensor, TensorData};

use crate::common::{dev, max_abs_diff, pseudo_random, to_vec, tol, Inner, B};

/// `(batch, c_in, c_out, h, w, kernel, stride, padding, dilation, groups)`.
type Case = (
    usize,
    usize,
    usize,
    usize,
    usize,
    usize,
    usize,
    usize,
    usize,
    usize,
);

const CASES: [Case; 22] = [
    (2, 3, 4, 9, 11, 3, 1, 1, 1, 1),
    (1, 3, 5, 13, 12, 7, 2, 3, 1, 1),
    (2, 4, 6, 8, 9, 3, 2, 1, 1, 2),
    (1, 2, 3, 10, 10, 3, 1, 2, 2, 1),
    (2, 5, 3, 7, 6, 3, 1, 0, 1, 1),
    (1, 4, 4, 6, 7, 1, 2, 0, 1, 1),
    (1, 2, 2, 8, 8, 3, 3, 0, 1, 1),
    (1, 2, 2, 5, 6, 2, 1, 0, 1, 1),
    (1, 3, 2, 6, 6, 3, 1, 3, 1, 1),
    // Many row tiles (c_in * 9 * out_w * rows > the 2^18-element tile).
    (1, 64, 2, 6, 500, 3, 1, 1, 1, 1),
    // The batched path (one gemm over all images: output channels per group >= the output
    // plane): stride 1 (whose input gradient, a flipped convolution, is batched too), stride 1
    // with a tiled input gradient, stride 1 with `batch * plane <= c_out` (the input gradient
    // by `dcol = W^T G` instead of the flip), stride 2 with groups, and a strided 1x1.
    (2, 16, 12, 3, 3, 3, 1, 1, 1, 1),
    (3, 8, 16, 3, 4, 3, 1, 1, 1, 1),
    (2, 8, 24, 3, 3, 3, 1, 1, 1, 1),
    (2, 8, 24, 5, 5, 3, 2, 1, 1, 2),
    (3, 8, 16, 6, 6, 1, 2, 0, 1, 1),
    // One image on the batched path (inference of a deep layer: output channels >= plane; the
    // stride-1 one's input gradient by `dcol = W^T G`).
    (1, 8, 16, 3, 4, 3, 1, 1, 1, 1),
    (1, 8, 24, 5, 5, 3, 2, 1, 1, 2),
    // Strided or padded 1x1 kernels (a ResNet's shortcut projection) on the im2col path, one
    // image: tiled, batched, and padded.
    (1, 4, 6, 9, 10, 1, 2, 0, 1, 1),
    (1, 8, 16, 6, 6, 1, 2, 0, 1, 1),
    (2, 3, 5, 4, 5, 1, 1, 1, 1, 1),
    // The plain 1x1 (stride 1, no padding: the crate's direct gemm), with and without groups.
    (2, 6, 5, 4, 7, 1, 1, 0, 1, 1),
    (1, 4, 6, 3, 5, 1, 1, 0, 1, 2),
];

struct Naive {
    y: Vec<f64>,
    dx: Vec<f64>,
    dw: Vec<f64>,
    db: Vec<f64>,
}

/// Direct loops: `y = conv(x, w) + b` and the gradients of `sum(y * r)`.
#[allow(clippy::needless_range_loop)] // index arithmetic is the point of the reference
fn naive(case: Case, x: &[f64], w: &[f64], b: &[f64], r: &[f64]) -> Naive {
    let (n, ci, co, h, wd, k, s, p, d, g) = case;
    let (cpg, opg) = (ci / g, co / g);
    let oh = (h + 2 * p - d * (k - 1) - 1) / s + 1;
    let ow = (wd + 2 * p - d * (k - 1) - 1) / s + 1;
    let mut out = Naive {
        y: vec![0.0; n * co * oh * ow],
        dx: vec![0.0; x.len()],
        dw: vec![0.0; w.len()],
        db: vec![0.0; co],
    };
    for bi in 0..n {
        for o in 0..co {
            let grp = o / opg;
            for i in 0..oh {
                for j in 0..ow {
                    let yi = ((bi * co + o) * oh + i) * ow + j;
                    let mut acc = b[o];
                    for c in 0..cpg {
                        for ki in 0..k {
                            for kj in 0..k {
                                let ih = (i * s + ki * d) as isize - p as isize;
                                let iw = (j * s + kj * d) as isize - p as isize;
                                if ih < 0 || iw < 0 || ih >= h as isize || iw >= wd as isize {
                                    continue;
                                }
                                let xi = ((bi * ci + grp * cpg + c) * h + ih as usize) * wd
                                    + iw as usize;
                                let wi = ((o * cpg + c) * k + ki) * k + kj;
                                acc += x[xi] * w[wi];
                                out.dx[xi] += r[yi] * w[wi];
                                out.dw[wi] += r[yi] * x[xi];
                            }
                        }
                    }
                    out.y[yi] = acc;
                    out.db[o] += r[yi];
                }
            }
        }
    }
    out
}

/// `len` values in [-1, 1) from `seed`.
fn centred(len: usize, seed: u64) -> Vec<f64> {
    pseudo_random(len, seed)
        .into_iter()
        .map(|v| 2.0 * v - 1.0)
        .collect()
}

fn relative(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().map(|v| v.abs()).fold(1e-12, f64::max);
    max_abs_diff(a, b) / scale
}

fn check_conv(dtype: DType, tolerance: f64) {
    for (index, case) in CASES.into_iter().enumerate() {
        let (n, ci, co, h, wd, k, s, p, d, g) = case;
        let seed = index as u64 * 10;
        let x = centred(n * ci * h * wd, seed);
        let w = centred(co * (ci / g) * k * k, seed + 1);
        let b = centred(co, seed + 2);
        let make =
            |v: &[f64], shape: Vec<usize>| TensorData::new(v.to_vec(), shape).convert_dtype(dtype);
        let xt =
            Tensor::<B, 4>::from_data(make(&x, vec![n, ci, h, wd]), (&dev(), dtype)).require_grad();
        let wt = Tensor::<B, 4>::from_data(make(&w, vec![co, ci / g, k, k]), (&dev(), dtype))
            .require_grad();
        let bt = Tensor::<B, 1>::from_data(make(&b, vec![co]), (&dev(), dtype)).require_grad();
        let y = conv2d(
            xt.clone(),
            wt.clone(),
            Some(bt.clone()),
            ConvOptions::new([s, s], [p, p], [d, d], g),
        );
        let r = centred(y.shape().num_elements(), seed + 3);
        let rt = Tensor::<B, 4>::from_data(make(&r, y.dims().to_vec()), (&dev(), dtype));
        let want = naive(case, &x, &w, &b, &r);
        let grads = (y.clone() * rt).sum().backward();
        let got_y = to_vec(y);
        let got_dx = to_vec(xt.grad(&grads).expect("dx"));
        let got_dw = to_vec(wt.grad(&grads).expect("dw"));
        let got_db = to_vec(bt.grad(&grads).expect("db"));
        for (what, got, want) in [
            ("y", &got_y, &want.y),
            ("dx", &got_dx, &want.dx),
            ("dw", &got_dw, &want.dw),
            ("db", &got_db, &want.db),
        ] {
            let err = relative(got, want);
            assert!(
                err < tolerance,
                "{dtype:?} case {case:?}: {what} relative error {err:.2e} (tolerance {tolerance:.0e})"
            );
        }
    }
}

#[test]
fn conv2d_forward_and_gradients_match_direct_loops_f32() {
    check_conv(DType::F32, tol::CONV_F32_REL);
}

#[test]
fn conv2d_forward_and_gradients_match_direct_loops_f64() {
    check_conv(DType::F64, tol::CONV_F64_REL);
}

/// The convolution outputs, the weight gradient (its per-chunk partials and the batched
/// product) and the batched input gradient's `dcol` are not zeroed before their gemms write
/// them (PATCHES.md, "uninitialised outputs"), so every element must be written. Before each
/// op, blocks filled with NaN of the sizes it allocates (its output; the input gradient's
/// `dcol`, `K x batch * plane`) are handed back to the allocator, which gives such a recently
/// freed block to the next allocation of its size: an element left unwritten would read NaN or
/// another case's stale value. Checked on plain Flex for every case, the forward and both
/// gradients against the direct loops.
#[test]
fn conv2d_outputs_are_written_in_full_over_recycled_nan_filled_memory() {
    use burn::tensor::ops::ModuleOps;
    let poison = |lens: &[usize]| {
        let junk: Vec<Vec<f32>> = lens
            .iter()
            .flat_map(|&len| (0..8).map(move |_| vec![f32::NAN; len]))
            .collect();
        drop(junk);
    };
    let f32_tensor = |v: &[f64], shape: [usize; 4]| {
        Tensor::<Inner, 4>::from_data(
            TensorData::new(v.iter().map(|&v| v as f32).collect(), shape),
            &dev(),
        )
        .into_primitive()
        .tensor()
    };
    let values = |t| {
        to_vec(Tensor::<Inner, 4>::from_primitive(
            burn::tensor::TensorPrimitive::Float(t),
        ))
    };
    for (index, case) in CASES.into_iter().enumerate() {
        let (n, ci, co, h, wd, k, s, p, d, g) = case;
        let seed = 500 + index as u64 * 10;
        let x = centred(n * ci * h * wd, seed);
        let w = centred(co * (ci / g) * k * k, seed + 1);
        let oh = (h + 2 * p - d * (k - 1) - 1) / s + 1;
        let ow = (wd + 2 * p - d * (k - 1) - 1) / s + 1;
        let out_len = n * co * oh * ow;
        let r = centred(out_len, seed + 2);
        let want = naive(case, &x, &w, &vec![0.0; co], &r);
        let xt = f32_tensor(&x, [n, ci, h, wd]);
        let wt = f32_tensor(&w, [co, ci / g, k, k]);
        let rt = f32_tensor(&r, [n, co, oh, ow]);
        let options = ConvOptions::new([s, s], [p, p], [d, d], g);
        let dcol_len = (ci / g) * k * k * n * oh * ow;
        poison(&[out_len]);
        let y = values(Inner::conv2d(xt.clone(), wt.clone(), None, options.clone()));
        poison(&[x.len(), dcol_len]);
        let dx = values(Inner::conv2d_x_backward(
            xt.clone(),
            wt.clone(),
            rt.clone(),
            options.clone(),
        ));
        poison(&[w.len()]);
        let dw = values(Inner::conv2d_weight_backward(xt, wt, rt, options));
        for (what, got, want) in [
            ("y", &y, &want.y),
            ("dx", &dx, &want.dx),
            ("dw", &dw, &want.dw),
        ] {
            assert_eq!(got.len(), want.len(), "case {case:?}: {what} length");
            assert!(
                got.iter().all(|v| v.is_finite()),
                "case {case:?}: an element of {what} was not written ({} NaN of {})",
                got.iter().filter(|v| !v.is_finite()).count(),
                got.len()
            );
            let err = relative(got, want);
            assert!(
                err < tol::CONV_F32_REL,
                "case {case:?}: {what} relative error {err:.2e}"
            );
        }
    }
}

#[test]
fn strided_elementwise_ops_match_index_arithmetic() {
    // lhs: [2, 3, 4, 5] viewed as [2, 4, 3, 5] (permuted, not contiguous);
    // rhs: [1, 4, 1, 5] broadcast over dims 0 and 2.
    let a: Vec<f64> = pseudo_random(120, 7);
    let c: Vec<f64> = pseudo_random(20, 8);
    let at =
        Tensor::<B, 4>::from_data(TensorData::new(a.clone(), [2, 3, 4, 5]), &dev()).swap_dims(1, 2);
    let ct = Tensor::<B, 4>::from_data(TensorData::new(c.clone(), [1, 4, 1, 5]), &dev());
    let at_c = at.clone();
    let got_sub = to_vec(at.clone() - ct.clone());
    let got_pow = to_vec(at_c.clone().powf(ct.clone() + 1.0));
    let got_sum = to_vec(at_c.sum_dim(1));
    let mut want_sub = Vec::new();
    let mut want_pow = Vec::new();
    let mut want_sum = vec![0.0; 2 * 3 * 5];
    for n in 0..2 {
        for i in 0..4 {
            for j in 0..3 {
                for k in 0..5 {
                    let av = a[((n * 3 + j) * 4 + i) * 5 + k] as f32 as f64;
                    let cv = c[i * 5 + k] as f32 as f64;
                    want_sub.push(av - cv);
                    want_pow.push(av.powf(cv + 1.0));
                    want_sum[(n * 3 + j) * 5 + k] += av;
                }
            }
        }
    }
    // want_sum is laid out [2, 1, 3, 5] in the order (n, j, k), the same as sum_dim(1).
    assert!(max_abs_diff(&got_sub, &want_sub) < tol::LOSS_F32);
    assert!(max_abs_diff(&got_pow, &want_pow) < 1e-5);
    assert!(max_abs_diff(&got_sum, &want_sum) < 1e-5);
}

/// Large element-wise ops are split across threads in fixed chunks (vendor patch): each must
/// still be exactly the per-element f32 formula, in place (a unique input), allocating (an
/// input still shared) and on an offset view, for a length that is not a multiple of the chunk.
#[test]
fn large_elementwise_ops_split_across_threads_are_exactly_the_per_element_formula() {
    let n = 3 * (1 << 18) + 5;
    let a: Vec<f32> = pseudo_random(n, 21)
        .iter()
        .map(|v| (2.0 * v - 1.0) as f32)
        .collect();
    let b: Vec<f32> = pseudo_random(n, 22)
        .iter()
        .map(|v| (v + 0.5) as f32)
        .collect();
    let t = |v: &[f32]| Tensor::<B, 1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &dev());
    type Binary = fn(Tensor<B, 1>, Tensor<B, 1>) -> Tensor<B, 1>;
    type Formula = fn(f32, f32) -> f32;
    let cases: [(&str, Binary, Formula); 7] = [
        ("add", |x, y| x + y, |x, y| x + y),
        ("sub", |x, y| x - y, |x, y| x - y),
        ("mul", |x, y| x * y, |x, y| x * y),
        ("div", |x, y| x / y, |x, y| x / y),
        ("mul_scalar", |x, _| x * 1.7, |x, _| x * 1.7),
        ("exp", |x, _| x.exp(), |x, _| x.exp()),
        ("abs", |x, _| x.abs(), |x, _| x.abs()),
    ];
    for (name, op, formula) in cases {
        let want = |lo: usize| -> Vec<u32> {
            a[lo..]
                .iter()
                .zip(&b[lo..])
                .map(|(&x, &y)| formula(x, y).to_bits())
                .collect()
        };
        let in_place = f32_bits(op(t(&a), t(&b)));
        let shared = t(&a);
        let allocating = f32_bits(op(shared.clone(), t(&b)));
        drop(shared);
        let offset = f32_bits(op(t(&a).narrow(0, 1, n - 1), t(&b).narrow(0, 1, n - 1)));
        assert_eq!(in_place, want(0), "{name}: in place");
        assert_eq!(allocating, want(0), "{name}: allocating");
        assert_eq!(offset, want(1), "{name}: offset view");
    }
}

/// The bit patterns of an f32 tensor's values, for comparisons that must be exact (NaN and
/// signed zeros included).
fn f32_bits<BK: burn::tensor::backend::Backend, const D: usize>(t: Tensor<BK, D>) -> Vec<u32> {
    t.into_data()
        .to_vec::<f32>()
        .expect("f32 data")
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

/// One max-pooling case: `(batch, channels, h, w, kernel, stride, padding, ceil_mode)`.
type PoolCase = (
    usize,
    usize,
    usize,
    usize,
    [usize; 2],
    [usize; 2],
    [usize; 2],
    bool,
);

/// Max-pooling shapes wide enough for the vectorised columns between the image's edges
/// (`(batch, channels, h, w, kernel, stride, padding, ceil_mode)`): stride 2 at an odd and an
/// even width, stride 1, no padding, an even kernel with ceil mode, and unequal strides.
const MAX_POOL_WIDE_CASES: [PoolCase; 6] = [
    (1, 2, 6, 37, [3, 3], [2, 2], [1, 1], false),
    (2, 1, 7, 40, [3, 3], [2, 2], [1, 1], false),
    (1, 2, 5, 30, [3, 3], [1, 1], [1, 1], false),
    (1, 1, 6, 33, [3, 3], [2, 2], [0, 0], false),
    (1, 1, 7, 40, [2, 2], [2, 2], [0, 0], true),
    (1, 1, 4, 29, [3, 2], [2, 1], [1, 0], true),
];

/// 2D max pooling without dilation by its definition, over `planes` planes of `[h, w]` with
/// output `[oh, ow]`: each window's value and the flat index (in its plane) of its first
/// maximum, taps in row-major order (the first tap inside the image, then a tap where
/// `v > best`); `(-inf, -1)` for a window without a tap inside the image.
fn max_pool_direct(
    x: &[f32],
    planes: usize,
    [h, w]: [usize; 2],
    k: [usize; 2],
    st: [usize; 2],
    pad: [usize; 2],
    [oh, ow]: [usize; 2],
) -> Vec<(f32, i64)> {
    let mut out = Vec::with_capacity(planes * oh * ow);
    for p in 0..planes {
        for y in 0..oh {
            for xo in 0..ow {
                let (mut best, mut at) = (f32::NEG_INFINITY, -1i64);
                for ky in 0..k[0] {
                    for kx in 0..k[1] {
                        let iy = (y * st[0] + ky) as isize - pad[0] as isize;
                        let ix = (xo * st[1] + kx) as isize - pad[1] as isize;
                        if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                            continue;
                        }
                        let q = iy as usize * w + ix as usize;
                        let v = x[p * h * w + q];
                        if at < 0 || v > best {
                            (best, at) = (v, q as i64);
                        }
                    }
                }
                out.push((best, at));
            }
        }
    }
    out
}

#[test]
fn max_pool2d_without_indices_matches_the_direct_loop_bit_for_bit() {
    use burn::tensor::module::{max_pool2d, max_pool2d_with_indices};
    // Inference's pooling (no autodiff: no indices are made) against the definition, bit for
    // bit, with ties, NaN and both zeros in the windows: the first tap's NaN stays, a later
    // NaN never wins, and of 0.0 and -0.0 the first one seen stays.
    let special = [f32::NAN, -0.0, 0.0, 1.0, 1.0, -3.0, 2.0, 2.0];
    for (n, c, h, w, k, st, pad, ceil) in MAX_POOL_WIDE_CASES.into_iter().chain([
        (2, 3, 9, 11, [3, 3], [2, 2], [1, 1], false),
        (1, 2, 8, 9, [3, 2], [2, 2], [0, 0], true),
    ]) {
        let x: Vec<f32> = pseudo_random(n * c * h * w, 11 + w as u64)
            .into_iter()
            .map(|v| special[((v * 8.0).floor() as usize).min(7)])
            .collect();
        let xt = Tensor::<Inner, 4>::from_data(
            TensorData::new(x.clone(), [n, c, h, w]),
            &Default::default(),
        );
        let out = max_pool2d(xt.clone(), k, st, pad, [1, 1], ceil);
        let [_, _, oh, ow] = out.dims();
        let want: Vec<u32> = max_pool_direct(&x, n * c, [h, w], k, st, pad, [oh, ow])
            .iter()
            .map(|(v, _)| v.to_bits())
            .collect();
        let case = (n, c, h, w, k, st, pad, ceil);
        assert_eq!(f32_bits(out), want, "{case:?}: values without indices");
        let (with, _) = max_pool2d_with_indices(xt, k, st, pad, [1, 1], ceil);
        assert_eq!(f32_bits(with), want, "{case:?}: values with indices");
    }
}

#[test]
fn max_pool2d_with_indices_and_its_backward_match_direct_loops() {
    use burn::tensor::module::max_pool2d_with_indices;
    // (batch, channels, h, w, kernel, stride, padding, ceil_mode): the ResNet stem's 3x3 / 2 /
    // 1, a window wider than the stride, windows clipped by ceil mode, and padding only.
    let cases = [
        (2, 3, 9, 11, [3, 3], [2, 2], [1, 1], false),
        (1, 2, 7, 8, [2, 3], [1, 2], [0, 1], false),
        (1, 2, 8, 9, [3, 2], [2, 2], [0, 0], true),
        (2, 1, 5, 5, [3, 3], [1, 1], [1, 1], false),
    ];
    for (n, c, h, w, k, st, pad, ceil) in cases.into_iter().chain(MAX_POOL_WIDE_CASES) {
        // Values on a coarse grid, so windows hold ties (the first maximum must win).
        let x: Vec<f32> = pseudo_random(n * c * h * w, 7 + h as u64)
            .into_iter()
            .map(|v| (v * 6.0).floor() as f32)
            .collect();
        let xt = Tensor::<B, 4>::from_data(TensorData::new(x.clone(), [n, c, h, w]), &dev())
            .require_grad();
        let (out, idx) = max_pool2d_with_indices(xt.clone(), k, st, pad, [1, 1], ceil);
        let [_, _, oh, ow] = out.dims();
        let weights = pseudo_random(n * c * oh * ow, 99);
        let wt = Tensor::<B, 4>::from_data(
            TensorData::new(
                weights.iter().map(|&v| v as f32).collect::<Vec<_>>(),
                [n, c, oh, ow],
            ),
            &dev(),
        );
        let grads = (out.clone() * wt).sum().backward();
        let gx = to_vec(xt.grad(&grads).expect("gradient of the input"));
        let (out, idx) = (
            to_vec(out),
            idx.into_data()
                .convert::<i64>()
                .to_vec::<i64>()
                .expect("i64"),
        );
        let mut want_gx = vec![0f64; n * c * h * w];
        let want = max_pool_direct(&x, n * c, [h, w], k, st, pad, [oh, ow]);
        for p in 0..n * c {
            for y in 0..oh {
                for xo in 0..ow {
                    let o = (p * oh + y) * ow + xo;
                    let (best, at) = want[o];
                    let case = format!("{:?} output {o}", (n, c, h, w, k, st, pad, ceil));
                    assert_eq!(out[o], best as f64, "{case}: value");
                    assert_eq!(idx[o], at, "{case}: index of the first maximum");
                    if at >= 0 {
                        want_gx[p * h * w + at as usize] += weights[o] as f32 as f64;
                    }
                }
            }
        }
        let d = max_abs_diff(&gx, &want_gx);
        assert!(
            d < 1e-5,
            "{:?}: input gradient off by {d:e}",
            (n, c, h, w, k, st, pad, ceil)
        );
    }
}

#[test]
fn the_op_profile_counts_each_outermost_op_once_by_shape_and_phase() {
    use burn_flex::profile;
    // Shapes no other test uses, so ops of tests running alongside are told apart.
    let x = Tensor::<B, 4>::from_data(
        TensorData::new(pseudo_random(3 * 7 * 11, 3), [1, 3, 7, 11]),
        &dev(),
    );
    let w = Tensor::<B, 4>::from_data(
        TensorData::new(pseudo_random(5 * 3 * 3 * 3, 4), [5, 3, 3, 3]),
        &dev(),
    );
    // Off: nothing is recorded.
    profile::set_enabled(false);
    let _ = to_vec(x.clone() + x.clone());
    assert!(!profile::take()
        .iter()
        .any(|r| r.shape == "[1, 3, 7, 11]" && r.op == "float_add"));
    profile::set_enabled(true);
    profile::set_phase("unit-test");
    let y = x.clone() + x.clone();
    let y = y.clone() * y;
    let _ = x.clone() + x.clone();
    let _ = conv2d(
        x.clone(),
        w.clone(),
        None,
        ConvOptions::new([1, 1], [1, 1], [1, 1], 1),
    );
    profile::set_enabled(false);
    profile::set_phase("");
    let rows: Vec<_> = profile::take()
        .into_iter()
        .filter(|r| r.phase == "unit-test" && r.shape.starts_with("[1, 3, 7, 11]"))
        .collect();
    let find = |op: &str| rows.iter().find(|r| r.op == op);
    assert_eq!(find("float_add").map(|r| r.calls), Some(2), "{rows:?}");
    assert_eq!(find("float_mul").map(|r| r.calls), Some(1), "{rows:?}");
    let conv = find("conv2d").expect("conv2d recorded");
    assert_eq!(conv.calls, 1);
    assert_eq!(conv.shape, "[1, 3, 7, 11] w[5, 3, 3, 3]");
    assert!(conv.nanos > 0);
    drop(y);
}

#[test]
fn a_seed_decides_its_own_threads_draws_whatever_other_threads_draw() {
    use burn::tensor::{backend::Backend, Distribution};
    type Cpu = Inner;
    let device = Default::default();
    let draw = || {
        Cpu::seed(&device, 42);
        let a = Tensor::<Cpu, 1>::random([64], Distribution::Default, &device);
        let b = Tensor::<Cpu, 1>::random([64], Distribution::Default, &device);
        (f32_bits(a), f32_bits(b))
    };
    let alone = draw();
    // Another thread seeds and draws all the while (patch 0019: the RNG is per thread).
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                Cpu::seed(&device, 7);
                let _ = Tensor::<Cpu, 1>::random([256], Distribution::Default, &device);
            }
        });
        for _ in 0..200 {
            assert_eq!(draw(), alone, "the same seed, the same draws");
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
    });
    assert_ne!(alone.0, alone.1, "successive draws advance the RNG");
}
