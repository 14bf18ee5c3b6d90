//! The U-Net depth decoder: five blocks of (3x3 conv with reflection padding + ELU, nearest x2
//! upsampling, skip connection, 3x3 conv + ELU), and sigmoid disparity heads at the last three
//! scales (full, 1/2, 1/4 resolution).

use burn::{
    module::Module,
    nn::conv::Conv2d,
    tensor::{activation::sigmoid, backend::Backend, Device, Tensor},
};

use crate::kernels::upsample::upsample_cat_pad;

use super::conv;

/// Decoder channels per level (level 0 = full resolution).
pub const DECODER_CHANNELS: [usize; 5] = [16, 32, 64, 128, 256];
/// Number of disparity scales produced (full, 1/2, 1/4).
pub const NUM_SCALES: usize = 3;

/// A 3x3 convolution with reflection padding, optionally followed by ELU.
#[derive(Module, Debug)]
pub struct ReflectConv<B: Backend> {
    pub(crate) conv: Conv2d<B>,
}

impl<B: Backend> ReflectConv<B> {
    fn new(c_in: usize, c_out: usize, device: &Device<B>) -> Self {
        Self {
            conv: conv(c_in, c_out, 3, 1, 0, true, device),
        }
    }

    fn forward(&self, x: Tensor<B, 4>) -> Tensor<B, 4> {
        self.conv.forward(crate::kernels::pad::reflection_pad1(x))
    }

    /// The convolution of an input padded already.
    fn forward_padded(&self, padded: Tensor<B, 4>) -> Tensor<B, 4> {
        self.conv.forward(padded)
    }
}

/// The depth decoder.
#[derive(Module, Debug)]
pub struct DepthDecoder<B: Backend> {
    /// `upconv(i, 0)` for i = 4..0 (index 4 - i).
    pub(crate) up0: Vec<ReflectConv<B>>,
    /// `upconv(i, 1)` for i = 4..0.
    pub(crate) up1: Vec<ReflectConv<B>>,
    /// Disparity heads for scales 0..NUM_SCALES.
    pub(crate) heads: Vec<ReflectConv<B>>,
}

impl<B: Backend> DepthDecoder<B> {
    /// A decoder over encoder features with channels `enc` (stem, layer1..layer4).
    pub fn new(enc: [usize; 5], device: &Device<B>) -> Self {
        let mut up0 = Vec::new();
        let mut up1 = Vec::new();
        for i in (0..5).rev() {
            let c_in = if i == 4 {
                enc[4]
            } else {
                DECODER_CHANNELS[i + 1]
            };
            up0.push(ReflectConv::new(c_in, DECODER_CHANNELS[i], device));
            let skip = if i > 0 { enc[i - 1] } else { 0 };
            up1.push(ReflectConv::new(
                DECODER_CHANNELS[i] + skip,
                DECODER_CHANNELS[i],
                device,
            ));
        }
        let heads = (0..NUM_SCALES)
            .map(|s| ReflectConv::new(DECODER_CHANNELS[s], 1, device))
            .collect();
        Self { up0, up1, heads }
    }

    /// Decodes the five encoder features into sigmoid disparities, finest first:
    /// `[B, 1, H, W]`, `[B, 1, H/2, W/2]`, `[B, 1, H/4, W/4]`.
    pub fn forward(&self, features: &[Tensor<B, 4>; 5]) -> Vec<Tensor<B, 4>> {
        let mut x = features[4].clone();
        let mut disps = vec![None; NUM_SCALES];
        for (j, i) in (0..5).rev().enumerate() {
            x = super::elu(self.up0[j].forward(x));
            // Nearest x2 upsampling, the skip connection and the next conv's padding, one op.
            let skip = (i > 0).then(|| features[i - 1].clone());
            x = super::elu(self.up1[j].forward_padded(upsample_cat_pad(x, skip)));
            if i < NUM_SCALES {
                disps[i] = Some(sigmoid(self.heads[i].forward(x.clone())));
            }
        }
        disps.into_iter().flatten().collect()
    }
}
