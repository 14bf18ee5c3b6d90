//! Snippets (consecutive frames, target in the middle) and batches of them.

use burn::tensor::{backend::Backend, Device, Tensor, TensorData};
use rayon::prelude::*;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{
    augment::{AugmentConfig, SnippetAugment},
    image_io,
    sequence::Sequence,
};
use crate::{
    error::{CbwError, Result},
    geometry::{Intrinsics, Se3},
};

/// One snippet: `L` consecutive frames of one sequence; the target is the middle one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SnippetRef {
    /// Index of the sequence in the dataset.
    pub sequence: usize,
    /// The frame indices, in temporal order (`L` of them).
    pub frames: Vec<usize>,
}

impl SnippetRef {
    /// The target frame index (the middle one).
    pub fn target(&self) -> usize {
        self.frames[self.frames.len() / 2]
    }
}

/// Every snippet of a set of sequences, at a fixed image size.
#[derive(Debug, Clone)]
pub struct SnippetDataset {
    /// The sequences.
    pub sequences: Vec<Sequence>,
    /// All snippets (none crosses a sequence boundary).
    pub snippets: Vec<SnippetRef>,
    /// Frames per snippet (odd, >= 3).
    pub snippet_len: usize,
    /// Image height every frame must have.
    pub height: usize,
    /// Image width every frame must have.
    pub width: usize,
}

/// A batch on the host: planar images per snippet slot, intrinsics, optional ground truth.
#[derive(Debug, Clone)]
pub struct HostBatch {
    /// Number of snippets.
    pub batch: usize,
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// Per snippet slot (temporal order), `B·3·H·W` planar f32 in [0, 1]: what the losses see.
    pub frames: Vec<Vec<f32>>,
    /// The colour-jittered copies the networks see instead, when augmentation jittered any
    /// snippet of the batch (same layout as `frames`).
    pub net_frames: Option<Vec<Vec<f32>>>,
    /// Intrinsics per snippet.
    pub intrinsics: Vec<Intrinsics>,
    /// Ground-truth depth of the targets, `B·H·W` metres (0 = none), when every snippet has it.
    pub gt_depth: Option<Vec<f32>>,
    /// Moving-object masks of the targets, `B·H·W`, when every snippet has them.
    pub gt_moving: Option<Vec<bool>>,
    /// Ground-truth `T_tgt_to_ref` per snippet and reference, when every snippet has poses.
    pub gt_tgt_to_ref: Option<Vec<Vec<Se3>>>,
}

/// A batch on a device.
#[derive(Debug, Clone)]
pub struct DeviceBatch<B: Backend> {
    /// Targets, `[B, 3, H, W]`.
    pub tgt: Tensor<B, 4>,
    /// References in temporal order, `N_ref × [B, 3, H, W]`.
    pub refs: Vec<Tensor<B, 4>>,
    /// Intrinsics, `[B, 3, 3]`.
    pub k: Tensor<B, 3>,
    /// Inverse intrinsics, `[B, 3, 3]`.
    pub k_inv: Tensor<B, 3>,
    /// Colour-jittered network inputs (target, references), when augmentation drew jitter.
    pub net_input: Option<(Tensor<B, 4>, Vec<Tensor<B, 4>>)>,
}

impl<B: Backend> DeviceBatch<B> {
    /// What the networks see: the jittered frames when there are any, else the clean ones.
    pub fn network_input(&self) -> (&Tensor<B, 4>, &[Tensor<B, 4>]) {
        match &self.net_input {
            Some((t, r)) => (t, r),
            None => (&self.tgt, &self.refs),
        }
    }
}

impl HostBatch {
    /// The slot index of the target.
    pub fn target_slot(&self) -> usize {
        self.frames.len() / 2
    }

    /// Copies the batch to a device.
    pub fn to_device<B: Backend>(&self, device: &Device<B>) -> DeviceBatch<B> {
        let shape = [self.batch, 3, self.height, self.width];
        let t = |v: &Vec<f32>| Tensor::<B, 4>::from_data(TensorData::new(v.clone(), shape), device);
        let tgt_slot = self.target_slot();
        let split = |frames: &Vec<Vec<f32>>| {
            let refs = (0..frames.len())
                .filter(|&s| s != tgt_slot)
                .map(|s| t(&frames[s]))
                .collect::<Vec<_>>();
            (t(&frames[tgt_slot]), refs)
        };
        let (tgt, refs) = split(&self.frames);
        let (k, k_inv) = Intrinsics::batch_tensors::<B>(&self.intrinsics, device);
        DeviceBatch {
            tgt,
            refs,
            k,
            k_inv,
            net_input: self.net_frames.as_ref().map(split),
        }
    }
}

impl SnippetDataset {
    /// Builds the snippets of `sequences` for `height x width` training frames. Every frame of
    /// a sequence must have the sequence's size (`Sequence::size`); frames of another size are
    /// resized when loaded and their intrinsics scaled with them.
    ///
    /// Errors: an even or too short snippet length, a frame whose size differs from the rest of
    /// its sequence (naming the file), no snippet at all (an empty dataset).
    pub fn new(
        sequences: Vec<Sequence>,
        snippet_len: usize,
        height: usize,
        width: usize,
    ) -> Result<Self> {
        Self::with_stride(sequences, snippet_len, 1, height, width)
    }

    /// [`Self::new`] with `stride` frames between a snippet's neighbours (1: consecutive
    /// frames): a 3-frame snippet of stride 2 around frame `t` is `t-2, t, t+2`. A slow camera
    /// moves too little between consecutive frames for the warp to see its motion; a stride
    /// widens the baseline of every snippet.
    pub fn with_stride(
        sequences: Vec<Sequence>,
        snippet_len: usize,
        stride: usize,
        height: usize,
        width: usize,
    ) -> Result<Self> {
        let strides = vec![stride; sequences.len()];
        Self::with_strides(sequences, snippet_len, &strides, height, width)
    }

    /// [`Self::with_stride`] with a stride per sequence (`strides[i]` for `sequences[i]`).
    pub fn with_strides(
        sequences: Vec<Sequence>,
        snippet_len: usize,
        strides: &[usize],
        height: usize,
        width: usize,
    ) -> Result<Self> {
        if strides.len() != sequences.len() || strides.contains(&0) {
            return Err(CbwError::Invalid(format!(
                "{} snippet frame strides (each >= 1) for {} sequences",
                strides.len(),
                sequences.len()
            )));
        }
        if snippet_len < 3 || snippet_len.is_multiple_of(2) {
            return Err(CbwError::Invalid(format!(
                "snippet length must be odd and >= 3 (3 or 5), got {snippet_len}"
            )));
        }
        let sizes: Vec<Result<()>> = sequences
            .par_iter()
            .flat_map_iter(|s| s.frames.iter().map(move |f| (s.size, f)))
            .map(|((sh, sw), f)| {
                let (h, w) = image_io::image_size(f)?;
                if (h, w) != (sh, sw) {
                    return Err(CbwError::Dataset(format!(
                        "{}: image is {h}x{w} but the other frames of its sequence are {sh}x{sw}",
                        f.display()
                    )));
                }
                Ok(())
            })
            .collect();
        sizes.into_iter().collect::<Result<Vec<()>>>()?;
        let mut snippets = Vec::new();
        for (si, s) in sequences.iter().enumerate() {
            let stride = strides[si];
            let span = (snippet_len - 1) * stride + 1;
            if s.frames.len() < span {
                continue;
            }
            for start in 0..=(s.frames.len() - span) {
                snippets.push(SnippetRef {
                    sequence: si,
                    frames: (0..snippet_len).map(|k| start + k * stride).collect(),
                });
            }
        }
        if snippets.is_empty() {
            let dirs: Vec<String> = sequences
                .iter()
                .map(|s| s.dir.display().to_string())
                .collect();
            return Err(CbwError::Dataset(format!(
                "no snippet of {snippet_len} frames (stride {}) in [{}]: the dataset is empty or its sequences are too short",
                strides
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                dirs.join(", ")
            )));
        }
        Ok(Self {
            sequences,
            snippets,
            snippet_len,
            height,
            width,
        })
    }

    /// Number of snippets.
    pub fn len(&self) -> usize {
        self.snippets.len()
    }

    /// True when there is no snippet (never, after [`Self::new`]).
    pub fn is_empty(&self) -> bool {
        self.snippets.is_empty()
    }

    /// Decodes the snippets at `indices` into a batch (images decoded in parallel, resized to
    /// the training size where needed), without augmentation.
    pub fn load(&self, indices: &[usize]) -> Result<HostBatch> {
        self.load_impl(indices, None)
    }

    /// Like [`Self::load`], with augmentation: snippet `i` of the batch draws its parameters
    /// from a generator seeded with `seed` and `i`, so a batch is reproducible (and a resumed
    /// run sees the same augmentation).
    pub fn load_augmented(
        &self,
        indices: &[usize],
        augment: &AugmentConfig,
        seed: u64,
    ) -> Result<HostBatch> {
        self.load_impl(indices, Some((augment, seed)))
    }

    /// The intrinsics of sequence `si` at the training size.
    pub fn intrinsics_at_training_size(&self, si: usize) -> Intrinsics {
        let s = &self.sequences[si];
        s.intrinsics.resized(s.size, (self.height, self.width))
    }

    fn load_impl(
        &self,
        indices: &[usize],
        augment: Option<(&AugmentConfig, u64)>,
    ) -> Result<HostBatch> {
        let (h, w, l) = (self.height, self.width, self.snippet_len);
        let snips: Vec<&SnippetRef> = indices.iter().map(|&i| &self.snippets[i]).collect();
        let augs: Vec<SnippetAugment> = (0..snips.len())
            .map(|b| match augment {
                Some((cfg, seed)) => {
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        seed ^ (b as u64 + 1).wrapping_mul(0xD6E8_FEB8_6659_FD93),
                    );
                    cfg.sample(&mut rng, h, w)
                }
                None => SnippetAugment::identity(),
            })
            .collect();
        let jobs: Vec<(usize, usize, &std::path::Path)> = snips
            .iter()
            .enumerate()
            .flat_map(|(b, s)| {
                let seq = &self.sequences[s.sequence];
                s.frames
                    .iter()
                    .enumerate()
                    .map(move |(slot, &f)| (b, slot, seq.frames[f].as_path()))
            })
            .collect();
        type Decoded = (usize, usize, Vec<f32>, Option<Vec<f32>>);
        let images: Vec<Result<Decoded>> = jobs
            .par_iter()
            .map(|&(b, slot, path)| {
                let img = image_io::read_rgb_resized(path, h, w)?;
                let data = augs[b].warp_planar(img.data, 3, h, w);
                let jittered = augs[b].jittered(&data, h, w);
                Ok((b, slot, data, jittered))
            })
            .collect();
        let n = 3 * h * w;
        let mut frames = vec![vec![0.0f32; snips.len() * n]; l];
        let any_jitter = augs.iter().any(|a| a.jitter.is_some());
        let mut net_frames = any_jitter.then(|| vec![vec![0.0f32; snips.len() * n]; l]);
        for r in images {
            let (b, slot, data, jittered) = r?;
            if let Some(nf) = net_frames.as_mut() {
                nf[slot][b * n..(b + 1) * n].copy_from_slice(jittered.as_deref().unwrap_or(&data));
            }
            frames[slot][b * n..(b + 1) * n].copy_from_slice(&data);
        }
        let intrinsics = snips
            .iter()
            .zip(&augs)
            .map(|(s, a)| a.intrinsics(&self.intrinsics_at_training_size(s.sequence), w))
            .collect();
        // Ground truth only where it is at the training size (the built-in world); it goes
        // through the same geometric augmentation as the frames.
        let gt_depth = self.gather_targets(
            &snips,
            |seq| seq.depth.as_ref(),
            |b, p| {
                let (dh, dw, d) = image_io::read_depth16(p)?;
                check_size(p, (dh, dw), (h, w))?;
                Ok(augs[b].warp_nearest(&d, h, w))
            },
        )?;
        let gt_moving = self.gather_targets(
            &snips,
            |seq| seq.moving.as_ref(),
            |b, p| {
                let (mh, mw, m) = image_io::read_mask(p)?;
                check_size(p, (mh, mw), (h, w))?;
                Ok(augs[b].warp_nearest(&m, h, w))
            },
        )?;
        let gt_tgt_to_ref = snips
            .iter()
            .zip(&augs)
            .map(|(s, a)| {
                let poses = self.sequences[s.sequence].poses.as_ref()?;
                let tgt = poses[s.target()];
                Some(
                    s.frames
                        .iter()
                        .filter(|&&f| f != s.target())
                        .map(|&f| a.pose(&poses[f].inverse().compose(&tgt)))
                        .collect(),
                )
            })
            .collect();
        Ok(HostBatch {
            batch: snips.len(),
            height: h,
            width: w,
            frames,
            net_frames,
            intrinsics,
            gt_depth,
            gt_moving,
            gt_tgt_to_ref,
        })
    }

    fn gather_targets<T: Send>(
        &self,
        snips: &[&SnippetRef],
        files: impl Fn(&Sequence) -> Option<&Vec<std::path::PathBuf>> + Sync,
        read: impl Fn(usize, &std::path::Path) -> Result<Vec<T>> + Sync,
    ) -> Result<Option<Vec<T>>> {
        let paths: Option<Vec<&std::path::PathBuf>> = snips
            .iter()
            .map(|s| {
                let seq = &self.sequences[s.sequence];
                if seq.size != (self.height, self.width) {
                    return None;
                }
                files(seq).map(|f| &f[s.target()])
            })
            .collect();
        let Some(paths) = paths else { return Ok(None) };
        let parts: Vec<Result<Vec<T>>> = paths
            .par_iter()
            .enumerate()
            .map(|(b, p)| read(b, p))
            .collect();
        let mut out = Vec::new();
        for p in parts {
            out.extend(p?);
        }
        Ok(Some(out))
    }
}

fn check_size(path: &std::path::Path, got: (usize, usize), want: (usize, usize)) -> Result<()> {
    if got != want {
        return Err(CbwError::Dataset(format!(
            "{}: is {}x{} but the frames are {}x{}",
            path.display(),
            got.0,
            got.1,
            want.0,
            want.1
        )));
    }
    Ok(())
}
