//! Inference on user images: depth at the input's own size (the network runs at its trained
//! size; the disparity is resized back bilinearly, as evaluation does), coloured point clouds
//! (binary little-endian PLY), and camera trajectories of frame sequences.

use std::path::Path;

use burn::tensor::{backend::Backend, Device, Tensor, TensorData};

use crate::{
    data::image_io::{self, RgbImage},
    error::{CbwError, Result},
    eval::protocol::resize_bilinear_half_pixel,
    geometry::Intrinsics,
    models::{DepthNet, FastDepthNet},
};

/// DepthNet ready for inference. On the CPU backends (with the fused kernels on, the default)
/// it is compiled once into a [`FastDepthNet`] (BatchNorm folded, activations fused into the
/// convolutions, Winograd 3x3 layers, only the finest head; see [`crate::models::fast`]);
/// elsewhere (CUDA, or `CBW_FUSED=0`) the burn module runs.
#[derive(Debug)]
pub struct DepthPredictor<B: Backend> {
    net: DepthNet<B>,
    fast: Option<FastDepthNet>,
}

impl<B: Backend> DepthPredictor<B> {
    /// Prepares `net` for inference (compiling it on the CPU backends; the module itself is
    /// shared, not copied).
    pub fn new(net: &DepthNet<B>) -> Result<Self> {
        let fast = (crate::kernels::enabled() && crate::kernels::serves::<B>())
            .then(|| FastDepthNet::new(net))
            .transpose()?;
        Ok(Self {
            net: net.clone(),
            fast,
        })
    }

    /// Whether the compiled CPU network runs (rather than the burn module).
    pub fn is_compiled(&self) -> bool {
        self.fast.is_some()
    }

    /// The burn module.
    pub fn net(&self) -> &DepthNet<B> {
        &self.net
    }

    /// DepthNet's finest depth of `n` images already at the network's input size `(h, w)`
    /// (planar RGB in [0, 1], `n·3·h·w` values): `n·h·w` values at that size.
    pub fn depth(
        &self,
        planar: Vec<f32>,
        n: usize,
        (h, w): (usize, usize),
        device: &Device<B>,
    ) -> Result<Vec<f32>> {
        if planar.len() != n * 3 * h * w {
            return Err(CbwError::Invalid(format!(
                "{} values are not {n} RGB images of {h}x{w}",
                planar.len()
            )));
        }
        crate::models::depth_net::check_input_size(h, w)?;
        if let Some(fast) = &self.fast {
            return Ok(fast.depth(&planar, n, h, w));
        }
        let x = Tensor::<B, 4>::from_data(TensorData::new(planar, [n, 3, h, w]), device);
        crate::host_values(self.net.forward(x).depth())
    }
}

/// Depth (metres up to the model's unknown scale, times `scale`) of an image at the image's own
/// size: `h·w` values. The image is resized to `model_size` `(h, w)` for the network.
pub fn predict_depth<B: Backend>(
    net: &DepthPredictor<B>,
    image: &RgbImage,
    model_size: (usize, usize),
    scale: f32,
    device: &Device<B>,
) -> Result<Vec<f32>> {
    let (mh, mw) = model_size;
    let depth = depth_at_input_size(net, resize_planar(image, mh, mw), model_size, device)?;
    let disp: Vec<f32> = depth.iter().map(|d| 1.0 / d).collect();
    let disp = resize_bilinear_half_pixel(&disp, mh, mw, image.height, image.width);
    Ok(disp.iter().map(|d| scale / d).collect())
}

/// DepthNet's finest depth of one image already at the network's input size `(h, w)` (planar
/// RGB in [0, 1], `3·h·w` values): `h·w` values at that size. The one prediction path of
/// inference, the KITTI lidar evaluation and the DDAD evaluation.
pub fn depth_at_input_size<B: Backend>(
    net: &DepthPredictor<B>,
    planar: Vec<f32>,
    size: (usize, usize),
    device: &Device<B>,
) -> Result<Vec<f32>> {
    net.depth(planar, 1, size, device)
}

/// Bilinear (half-pixel) resize of a planar RGB image to `h x w`, channel by channel.
fn resize_planar(image: &RgbImage, h: usize, w: usize) -> Vec<f32> {
    let n = image.height * image.width;
    (0..3)
        .flat_map(|c| {
            resize_bilinear_half_pixel(
                &image.data[c * n..(c + 1) * n],
                image.height,
                image.width,
                h,
                w,
            )
        })
        .collect()
}

/// Back-projects every `stride`-th pixel of a depth map into a coloured point cloud (camera
/// coordinates: x right, y down, z forward, metres). Pixels without a positive finite depth
/// are skipped.
pub fn point_cloud(
    image: &RgbImage,
    depth: &[f32],
    k: &Intrinsics,
    stride: usize,
) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    let (h, w) = (image.height, image.width);
    let n = h * w;
    let stride = stride.max(1);
    let mut points = Vec::new();
    let mut colours = Vec::new();
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            let i = y * w + x;
            let z = depth[i];
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let px = ((x as f64 - k.cx) / k.fx) as f32 * z;
            let py = ((y as f64 - k.cy) / k.fy) as f32 * z;
            points.push([px, py, z]);
            colours.push(
                [0, 1, 2].map(|c| (image.data[c * n + i].clamp(0.0, 1.0) * 255.0).round() as u8),
            );
        }
    }
    (points, colours)
}

/// Writes a binary little-endian PLY of coloured vertices (`x y z` float, `red green blue`
/// uchar), atomically.
pub fn write_ply(path: &Path, points: &[[f32; 3]], colours: &[[u8; 3]]) -> Result<()> {
    if points.len() != colours.len() {
        return Err(CbwError::Invalid(format!(
            "{} points but {} colours",
            points.len(),
            colours.len()
        )));
    }
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by cbw (CbwLoss)\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    )
    .into_bytes();
    for (p, c) in points.iter().zip(colours) {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(c);
    }
    crate::io::write_atomic(path, &out)
}

/// Reads an image for inference (any size; grey and RGBA become RGB).
pub fn read_image(path: &Path) -> Result<RgbImage> {
    image_io::read_rgb(path)
}

/// The factor that makes a depth map metric from a known camera height above a flat road:
/// the pixels of the bottom fifth of the image's central half are taken as road, their height
/// below the camera `Y = (y - cy) / fy · z` estimated by the median, and `known / median`
/// returned. `None` when no such pixel lies below the horizon.
pub fn camera_height_scale(
    depth: &[f32],
    h: usize,
    w: usize,
    k: &Intrinsics,
    known_height: f64,
) -> Option<f32> {
    let mut heights: Vec<f64> = (h * 4 / 5..h)
        .flat_map(|y| (w / 4..w * 3 / 4).map(move |x| (y, x)))
        .filter_map(|(y, x)| {
            let z = depth[y * w + x] as f64;
            let below = (y as f64 - k.cy) / k.fy * z;
            (z.is_finite() && z > 0.0 && below > 0.0).then_some(below)
        })
        .collect();
    if heights.is_empty() {
        return None;
    }
    let med = crate::eval::depth_metrics::median(&mut heights);
    (med > 0.0).then(|| (known_height / med) as f32)
}
