//! Each fused loss kernel timed alone, forward and backward per call, at the shapes a
//! training step of a given size gives it (`cbw bench --kernels`).

use super::*;

/// One fused loss kernel timed alone (`cbw bench --kernels`): forward and backward over raw f32
/// buffers, per call.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct KernelBench {
    /// The kernel's name in the op profile (`cbw_photometric_error`, `cbw_bilinear_sample`, ...).
    pub kernel: String,
    /// The first input's shape `[B, C, H, W]` (the image sampled, or the images compared).
    pub shape: [usize; 4],
    /// What the loss uses this shape for.
    pub role: String,
    /// One forward call.
    pub forward: Timing,
    /// One backward call.
    pub backward: Timing,
}

/// Deterministic image-like values in `[0, 1)`: smooth ramps plus a little hash noise, so the
/// SSIM statistics and the sampling see textured, not constant, input.
pub(super) fn kernel_input(len: usize, salt: u32) -> Vec<f32> {
    (0..len as u32)
        .map(|i| {
            let h = (i ^ salt).wrapping_mul(0x9E37_79B1).rotate_left(13) >> 8;
            let noise = h as f32 / (1u32 << 24) as f32;
            (0.7 * ((i % 97) as f32 / 97.0) + 0.3 * noise).fract()
        })
        .collect()
}

/// Pixel coordinates of a warp near the identity (a shift of a few pixels that grows down the
/// image, as a forward motion gives, so a few samples fall outside the image), laid out as a
/// projection makes them: `[n, 2, h, w]`, the x plane then the y plane of each image.
pub(super) fn kernel_pixel_planes(n: usize, h: usize, w: usize) -> Vec<f32> {
    let mut p = Vec::with_capacity(n * 2 * h * w);
    for i in 0..n {
        let shift = |y: usize| 1.0 + 3.0 * y as f32 / h as f32 + 0.25 * i as f32;
        for y in 0..h {
            p.extend((0..w).map(|x| x as f32 + shift(y) * (x as f32 / w as f32 - 0.5) + 0.37));
        }
        for y in 0..h {
            p.extend((0..w).map(|_| y as f32 + 0.6 * shift(y)));
        }
    }
    p
}

/// Median / min / max of `f` over `iterations` runs after `warmup` untimed ones, milliseconds.
pub(super) fn time_calls<R>(warmup: usize, iterations: usize, mut f: impl FnMut() -> R) -> Timing {
    for _ in 0..warmup {
        std::hint::black_box(f());
    }
    let samples: Vec<f64> = (0..iterations.max(1))
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Timing::from_samples(&samples)
}

/// Times the fused loss kernels alone at the shapes one training step at `height x width` and
/// `batch` snippets uses them (the photometric error on 3-channel frames; bilinear sampling of
/// the frame, the two-channel flow, the depth and the 64-channel stem features at half size),
/// each forward and backward on its own, so a change to a kernel is measured without the
/// networks around it. The inputs are laid out as in a step (the sampling coordinates are the
/// `[B, 2, H, W]` projection permuted to `[B, H, W, 2]`), and each call includes what the
/// autodiff node pays around the loop (reading the inputs, building the outputs).
pub fn bench_kernels(
    height: usize,
    width: usize,
    batch: usize,
    warmup: usize,
    iterations: usize,
) -> Vec<KernelBench> {
    use crate::kernels::{
        feature_error::FeatureError, flex_tensor as flex, photometric::Photometric, sample::Sample,
        smoothness::Smoothness, BinaryKernel,
    };
    use burn::tensor::ops::FloatTensorOps;
    let mut out = Vec::new();
    let d = [batch, 3, height, width];
    let len = d.iter().product();
    let (a, b, g) = (
        flex(kernel_input(len, 1), d),
        flex(kernel_input(len, 2), d),
        flex(
            kernel_input(batch * height * width, 3),
            [batch, 1, height, width],
        ),
    );
    out.push(KernelBench {
        kernel: "cbw_photometric_error".into(),
        shape: d,
        role: "SSIM + Charbonnier of a warped frame against the target".into(),
        forward: time_calls(warmup, iterations, || Photometric::forward(&a, &b)),
        // The target frame is data: only the warped frame takes a gradient.
        backward: time_calls(warmup, iterations, || {
            Photometric::backward(&a, &b, &g, [false, true])
        }),
    });
    // (channels, size, what is sampled, whether it takes a gradient: a frame is data).
    let shapes = [
        (3, height, width, "the frame", false),
        (2, height, width, "the optical flow", true),
        (1, height, width, "the depth", true),
        (
            64,
            height / 2,
            width / 2,
            "the stem features (feature-perception loss)",
            true,
        ),
    ];
    for (c, h, w, role, need_img) in shapes {
        let di = [batch, c, h, w];
        let img = flex(kernel_input(di.iter().product(), 4), di);
        // The projection's layout: x and y planes, permuted to (x, y) pairs.
        let planes = flex(kernel_pixel_planes(batch, h, w), [batch, 2, h, w]);
        let pix = burn_flex::Flex::float_permute(planes, &[0, 2, 3, 1]);
        let grad = flex(kernel_input(batch * c * h * w, 5), di);
        out.push(KernelBench {
            kernel: "cbw_bilinear_sample".into(),
            shape: di,
            role: format!("sampling {role}"),
            forward: time_calls(warmup, iterations, || Sample::forward(&img, &pix)),
            backward: time_calls(warmup, iterations, || {
                Sample::backward(&img, &pix, &grad, [need_img, true])
            }),
        });
    }
    // The feature perception error of the stem features against their warped copy.
    let df = [batch, 64, height / 2, width / 2];
    let (f, warped) = (
        flex(kernel_input(df.iter().product(), 9), df),
        flex(kernel_input(df.iter().product(), 10), df),
    );
    let grad = flex(
        kernel_input(batch * df[2] * df[3], 11),
        [batch, 1, df[2], df[3]],
    );
    out.push(KernelBench {
        kernel: "cbw_feature_error".into(),
        shape: df,
        role: "feature perception error of the stem features".into(),
        forward: time_calls(warmup, iterations, || FeatureError::forward(&f, &warped)),
        backward: time_calls(warmup, iterations, || {
            FeatureError::backward(&f, &warped, &grad, [true, true])
        }),
    });
    // The smoothness of the depth (full size) and of the stem features (half size), guided by
    // the frame (data: no gradient).
    for (c, h, w, role) in [
        (1, height, width, "the depth"),
        (64, height / 2, width / 2, "the stem features"),
    ] {
        let dx = [batch, c, h, w];
        let x = flex(kernel_input(dx.iter().product(), 6), dx);
        let img = flex(kernel_input(batch * 3 * h * w, 7), [batch, 3, h, w]);
        let grad = flex(kernel_input(batch * h * w, 8), [batch, 1, h, w]);
        out.push(KernelBench {
            kernel: "cbw_edge_aware_smoothness".into(),
            shape: dx,
            role: format!("edge-aware smoothness of {role}"),
            forward: time_calls(warmup, iterations, || Smoothness::forward(&x, &img)),
            backward: time_calls(warmup, iterations, || {
                Smoothness::backward(&x, &img, &grad, [true, false])
            }),
        });
    }
    // The camera-flow warp's three results at full size: depth 1-20, a small forward motion
    // with a little rotation, intrinsics of the image's size (the packed camera the node reads:
    // [R | t], K, K⁻¹).
    let dd = [batch, 1, height, width];
    let depth = flex(
        kernel_input(batch * height * width, 12)
            .into_iter()
            .map(|v| 1.0 + 19.0 * v)
            .collect(),
        dd,
    );
    let (fx, fy, cx, cy) = (
        0.58 * width as f32,
        1.92 * height as f32,
        0.5 * width as f32,
        0.5 * height as f32,
    );
    let (ca, sa) = (0.01f32.cos(), 0.01f32.sin());
    let one: [f32; 30] = [
        ca,
        0.0,
        sa,
        0.01,
        0.0,
        1.0,
        0.0,
        -0.005,
        -sa,
        0.0,
        ca,
        0.1, // [R | t]
        fx,
        0.0,
        cx,
        0.0,
        fy,
        cy,
        0.0,
        0.0,
        1.0, // K
        1.0 / fx,
        0.0,
        -cx / fx,
        0.0,
        1.0 / fy,
        -cy / fy,
        0.0,
        0.0,
        1.0, // K⁻¹
    ];
    let camera = flex(one.repeat(batch), [batch, 1, 1, 30]);
    {
        use crate::kernels::warp::{DepthOut, FlowOut, PixelsOut};
        let g2 = flex(
            kernel_input(batch * 2 * height * width, 13),
            [batch, height, width, 2],
        );
        let g2p = flex(
            kernel_input(batch * 2 * height * width, 14),
            [batch, 2, height, width],
        );
        let g1 = flex(kernel_input(batch * height * width, 15), dd);
        let timed = (warmup, iterations);
        out.push(bench_warp::<PixelsOut>(
            "the sampling coordinates",
            &depth,
            &camera,
            &g2,
            timed,
        ));
        out.push(bench_warp::<FlowOut>(
            "the camera flow",
            &depth,
            &camera,
            &g2p,
            timed,
        ));
        out.push(bench_warp::<DepthOut>(
            "the computed depth",
            &depth,
            &camera,
            &g1,
            timed,
        ));
    }
    out
}

/// One camera-flow warp result's node timed alone: forward, and backward with `grad` (the
/// result's shape) into both the depth `[B, 1, H, W]` and the packed camera `[B, 1, 1, 30]`.
pub(super) fn bench_warp<O: crate::kernels::warp::WarpOutput>(
    what: &str,
    depth: &burn_flex::FlexTensor,
    camera: &burn_flex::FlexTensor,
    grad: &burn_flex::FlexTensor,
    (warmup, iterations): (usize, usize),
) -> KernelBench {
    use crate::kernels::{warp::WarpOp, BinaryKernel};
    KernelBench {
        kernel: O::NAME.into(),
        shape: crate::kernels::dims4(depth).unwrap_or_default(),
        role: format!("camera-flow warp: {what}"),
        forward: time_calls(warmup, iterations, || WarpOp::<O>::forward(depth, camera)),
        backward: time_calls(warmup, iterations, || {
            WarpOp::<O>::backward(depth, camera, grad, [true, true])
        }),
    }
}
