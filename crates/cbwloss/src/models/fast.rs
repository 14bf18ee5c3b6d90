//! DepthNet compiled for CPU inference: the same network as [`DepthNet::forward`]'s finest depth,
//! on host f32 buffers with the layers of [`crate::kernels::infer_conv`].
//!
//! What compiling does, once per loaded model:
//! - every BatchNorm is folded into the convolution before it (`W·s`, `b·s + t` with the
//!   BatchNorm's inference map `y = x·s + t`);
//! - the ReLU after a BatchNorm, the residual addition and ReLU that close a ResNet block, the
//!   decoder's ELU and the head's sigmoid and `1 / (10·x + 0.01)` are applied as each
//!   convolution writes its output;
//! - the decoder's reflection padding, nearest x2 upsampling and skip concatenation are read
//!   by the next convolution's input gather instead of being materialised;
//! - the 3x3 stride-1 layers with enough output take Winograd F(4x4, 3x3), with their
//!   transformed weights computed here;
//! - only the finest head is computed (inference reads only the full-resolution depth).
//!
//! The result differs from the burn forward by rounding only (`tests/all/fast_inference.rs`:
//! relative depth differences of about 1e-5 at most on a random network).

use burn::{
    nn::{conv::Conv2d, BatchNorm, PaddingConfig2d},
    tensor::backend::Backend,
};

use super::{
    depth_decoder::ReflectConv,
    depth_net::{DepthNet, INPUT_MEAN, INPUT_STD},
    resnet::{Block, ResNet},
};
use crate::{
    error::{CbwError, Result},
    kernels::{
        batch_norm::inference_affine,
        infer_conv::{max_pool_3x3_s2, ConvLayer, Epilogue, Input, Pad, Part},
    },
};

/// One residual block, folded.
#[derive(Debug, Clone)]
struct FastBlock {
    conv1: ConvLayer,
    conv2: ConvLayer,
    /// The bottleneck's third (1x1) convolution.
    conv3: Option<ConvLayer>,
    downsample: Option<ConvLayer>,
}

/// DepthNet compiled for CPU inference (see the module docs).
#[derive(Debug, Clone)]
pub struct FastDepthNet {
    stem: ConvLayer,
    stages: [Vec<FastBlock>; 4],
    /// `upconv(i, 0)` for i = 4..0.
    up0: Vec<ConvLayer>,
    /// `upconv(i, 1)` for i = 4..0.
    up1: Vec<ConvLayer>,
    head: ConvLayer,
}

/// A convolution (and the BatchNorm after it, folded in) as a [`ConvLayer`].
fn fold<B: Backend>(conv: &Conv2d<B>, bn: Option<&BatchNorm<B>>, pad: Pad) -> Result<ConvLayer> {
    let [c_out, c_in, kh, kw] = conv.weight.val().dims();
    if kh != kw || conv.stride[0] != conv.stride[1] || conv.groups != 1 || conv.dilation != [1, 1] {
        return Err(CbwError::Invalid(format!(
            "cannot compile a {kh}x{kw} convolution with stride {:?}, dilation {:?} and {} \
             groups for CPU inference",
            conv.stride, conv.dilation, conv.groups
        )));
    }
    let mut weight = crate::host_values(conv.weight.val())?;
    let mut bias = match &conv.bias {
        Some(b) => crate::host_values(b.val())?,
        None => vec![0.0; c_out],
    };
    if let Some(bn) = bn {
        let (s, t) = inference_affine(bn).ok_or_else(|| {
            CbwError::Invalid(format!(
                "cannot fold a BatchNorm into a {c_out}-channel convolution: its parameters \
                 are not {c_out} f32 values"
            ))
        })?;
        let per = c_in * kh * kw;
        for co in 0..c_out {
            weight[co * per..(co + 1) * per]
                .iter_mut()
                .for_each(|w| *w *= s[co]);
            bias[co] = bias[co] * s[co] + t[co];
        }
    }
    Ok(ConvLayer::new(
        c_in,
        c_out,
        kh,
        conv.stride[0],
        pad,
        weight,
        bias,
    ))
}

/// The zero padding a ResNet convolution was built with.
fn zero_pad<B: Backend>(conv: &Conv2d<B>) -> Result<Pad> {
    match conv.padding {
        PaddingConfig2d::Explicit(t, l, b, r) if t == l && l == b && b == r => Ok(Pad::Zero(t)),
        PaddingConfig2d::Valid => Ok(Pad::Zero(0)),
        ref p => Err(CbwError::Invalid(format!(
            "cannot compile a convolution with padding {p:?} for CPU inference"
        ))),
    }
}

fn fold_block<B: Backend>(b: &Block<B>) -> Result<FastBlock> {
    let conv = |c: &Conv2d<B>, bn: &BatchNorm<B>| fold(c, Some(bn), zero_pad(c)?);
    Ok(FastBlock {
        conv1: conv(&b.conv1, &b.bn1)?,
        conv2: conv(&b.conv2, &b.bn2)?,
        conv3: match (&b.conv3, &b.bn3) {
            (Some(c), Some(bn)) => Some(conv(c, bn)?),
            _ => None,
        },
        downsample: b
            .downsample
            .as_ref()
            .map(|d| conv(&d.conv, &d.bn))
            .transpose()?,
    })
}

fn reflect<B: Backend>(c: &ReflectConv<B>) -> Result<ConvLayer> {
    fold(&c.conv, None, Pad::Reflect1)
}

impl FastDepthNet {
    /// Compiles `net` (its weights are read once; later changes to `net` are not seen).
    pub fn new<B: Backend>(net: &DepthNet<B>) -> Result<Self> {
        let e: &ResNet<B> = &net.encoder;
        let stage = |blocks: &[Block<B>]| blocks.iter().map(fold_block).collect::<Result<_>>();
        let d = &net.decoder;
        Ok(Self {
            stem: fold(&e.conv1, Some(&e.bn1), zero_pad(&e.conv1)?)?,
            stages: [
                stage(&e.layer1)?,
                stage(&e.layer2)?,
                stage(&e.layer3)?,
                stage(&e.layer4)?,
            ],
            up0: d.up0.iter().map(reflect).collect::<Result<_>>()?,
            up1: d.up1.iter().map(reflect).collect::<Result<_>>()?,
            head: reflect(&d.heads[0])?,
        })
    }

    /// The finest depth of `n` images `[n, 3, h, w]` in [0, 1] (planar, `h` and `w` multiples of
    /// 32, checked by the caller): `[n, 1, h, w]` values.
    pub fn depth(&self, images: &[f32], n: usize, h: usize, w: usize) -> Vec<f32> {
        images
            .chunks(3 * h * w)
            .take(n)
            .flat_map(|img| self.depth_one(img, h, w))
            .collect()
    }

    fn depth_one(&self, image: &[f32], h: usize, w: usize) -> Vec<f32> {
        let (mean, std) = (INPUT_MEAN as f32, INPUT_STD as f32);
        let x: Vec<f32> = image.iter().map(|v| (v - mean) / std).collect();
        let run = |l: &ConvLayer, data: &[f32], (h, w): (usize, usize), epi: Epilogue| {
            let parts = [Part {
                data,
                channels: l.c_in,
                up: 1,
            }];
            l.forward(
                Input {
                    parts: &parts,
                    h,
                    w,
                },
                epi,
            )
        };
        let (stem, stem_size) = run(&self.stem, &x, (h, w), Epilogue::Relu);
        let pooled = max_pool_3x3_s2(&stem, self.stem.c_out, stem_size.0, stem_size.1);
        let mut features = vec![(stem, stem_size)];
        // A block on `x`: relu(its convolutions + the identity, or the downsampled `x`).
        let block = |b: &FastBlock, x: &[f32], size| -> (Vec<f32>, (usize, usize)) {
            let down = b
                .downsample
                .as_ref()
                .map(|ds| run(ds, x, size, Epilogue::Linear).0);
            let identity = down.as_deref().unwrap_or(x);
            let (a, sa) = run(&b.conv1, x, size, Epilogue::Relu);
            match &b.conv3 {
                Some(c3) => {
                    let (a2, sa2) = run(&b.conv2, &a, sa, Epilogue::Relu);
                    run(c3, &a2, sa2, Epilogue::AddRelu(identity))
                }
                None => run(&b.conv2, &a, sa, Epilogue::AddRelu(identity)),
            }
        };
        for (s, stage) in self.stages.iter().enumerate() {
            let (src, size) = match s {
                0 => (&pooled.0, pooled.1),
                _ => {
                    let (f, size) = &features[s];
                    (f, *size)
                }
            };
            let mut out = block(&stage[0], src, size);
            for b in &stage[1..] {
                out = block(b, &out.0, out.1);
            }
            features.push(out);
        }
        // Decoder: features[4] up to full resolution.
        let (mut x, mut sx) = features.pop().expect("five feature maps");
        for (j, i) in (0..5).rev().enumerate() {
            (x, sx) = run(&self.up0[j], &x, sx, Epilogue::Elu);
            let up = Part {
                data: &x,
                channels: self.up0[j].c_out,
                up: 2,
            };
            let (h2, w2) = (sx.0 * 2, sx.1 * 2);
            let out = if i > 0 {
                let (skip, _) = &features[i - 1];
                let parts = [
                    up,
                    Part {
                        data: skip,
                        channels: self.up1[j].c_in - self.up0[j].c_out,
                        up: 1,
                    },
                ];
                self.up1[j].forward(
                    Input {
                        parts: &parts,
                        h: h2,
                        w: w2,
                    },
                    Epilogue::Elu,
                )
            } else {
                self.up1[j].forward(
                    Input {
                        parts: &[up],
                        h: h2,
                        w: w2,
                    },
                    Epilogue::Elu,
                )
            };
            (x, sx) = out;
        }
        run(&self.head, &x, sx, Epilogue::SigmoidDepth).0
    }
}
