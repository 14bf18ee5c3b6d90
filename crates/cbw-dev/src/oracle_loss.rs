//! Development aid: the CbwLoss of training snippets at a trained run's prediction against its
//! value at other depths, all but the first with ground-truth poses: the ground-truth depth, the
//! per-pixel-mean prior and the run's depth (each median-scaled per frame to the ground truth).
//! If the ground truth scores worse than the prediction, the loss prefers a wrong solution; if
//! the prior scores better than the run's depth, the optimisation fell short of a solution the
//! loss would prefer. The ground-truth column puts sky pixels (no depth) at 1000 m; the scaled
//! columns keep their own depth there. Args: RUN_DIR WORLD_DIR [SNIPPETS].
use burn::tensor::{Tensor, TensorData};
use cbwloss::{
    data::{image_io::read_depth16, sequence::Sequence, SnippetDataset},
    eval::{depth_metrics::median, split::mean_depth_prior},
    geometry::{invert_pose, pose_vec_to_mat},
    losses::LossInputs,
    train::forward_loss,
};
use std::{collections::BTreeMap, path::Path};
type B = cbwloss::CpuBackend;

pub fn main() {
    let mut a = crate::args().skip(1);
    let run = a.next().expect("RUN_DIR");
    let world = a.next().expect("WORLD_DIR");
    let n: usize = a.next().map(|v| v.parse().unwrap()).unwrap_or(24);
    let dev = Default::default();
    let (c, model) = cbwloss::train::checkpoint::load_run::<B>(Path::new(&run), &dev).unwrap();
    let seqs = Sequence::open_split(&Path::new(&world).join("train")).unwrap();
    let (h, w) = seqs[0].size;
    let prior = mean_depth_prior(&seqs, h, w).unwrap();
    let ds = SnippetDataset::new(seqs, 3, h, w).unwrap();
    let loss = c.loss.build();
    const COLUMNS: [&str; 4] = ["prediction", "GT", "prior+GTpose", "net+GTpose"];
    let mut sums: Vec<BTreeMap<String, f64>> = vec![BTreeMap::new(); COLUMNS.len()];
    for k in 0..n {
        let i = k * ds.len() / n;
        let host = ds.load(&[i]).unwrap();
        let batch = host.to_device::<B>(&dev);
        let net = forward_loss(&model, &batch, &loss, c.model.inverse_pose);
        let snip = &ds.snippets[i];
        let seq = &ds.sequences[snip.sequence];
        let refs: Vec<usize> = snip
            .frames
            .iter()
            .copied()
            .filter(|&f| f != snip.target())
            .collect();
        let frames: Vec<usize> = std::iter::once(snip.target())
            .chain(refs.iter().copied())
            .collect();
        // Ground-truth depth per slot of the snippet (0 = target), read once.
        let gt_depths: Vec<Vec<f32>> = frames
            .iter()
            .map(|&f| read_depth16(&seq.depth.as_ref().unwrap()[f]).unwrap().2)
            .collect();
        let tensor =
            |d: Vec<f32>| Tensor::<B, 4>::from_data(TensorData::new(d, [1, 1, h, w]), &dev);
        // `d` scaled so that its median over slot `j`'s valid ground truth matches it.
        let scaled_to_gt = |j: usize, d: Vec<f32>| {
            let g = &gt_depths[j];
            let valid = || d.iter().zip(g).filter(|(_, g)| **g > 0.0);
            let mut gv: Vec<f64> = valid().map(|(_, g)| *g as f64).collect();
            let mut dv: Vec<f64> = valid().map(|(d, _)| *d as f64).collect();
            let r = (median(&mut gv) / median(&mut dv)) as f32;
            tensor(d.iter().map(|v| v * r).collect())
        };
        // The ground truth with sky pixels (no depth) at 1000 m.
        let depth = |j: usize| {
            tensor(
                gt_depths[j]
                    .iter()
                    .map(|v| if *v > 0.0 { *v } else { 1000.0 })
                    .collect(),
            )
        };
        let gt = &host.gt_tgt_to_ref.as_ref().unwrap()[0];
        let mat = |i: usize| {
            let v: Vec<f32> = gt[i].to_vec().map(|x| x as f32).to_vec();
            pose_vec_to_mat(Tensor::<B, 2>::from_data(TensorData::new(v, [1, 6]), &dev))
        };
        let out = model.depth.forward(Tensor::cat(
            std::iter::once(batch.tgt.clone())
                .chain(batch.refs.iter().cloned())
                .collect(),
            0,
        ));
        let feat = |f: usize| out.features.clone().narrow(0, f, 1);
        // The loss with ground-truth poses at the depth `d(slot)` (slot 0 = target).
        let at = |d: &dyn Fn(usize) -> Tensor<B, 4>| {
            let inputs = LossInputs {
                tgt_image: batch.tgt.clone(),
                ref_images: batch.refs.clone(),
                tgt_depth: vec![d(0)],
                ref_depth: (1..frames.len()).map(|j| vec![d(j)]).collect(),
                tgt_features: feat(0),
                ref_features: (1..=refs.len()).map(feat).collect(),
                k: batch.k.clone(),
                k_inv: batch.k_inv.clone(),
                tgt_to_ref: (0..refs.len()).map(mat).collect(),
                ref_to_tgt: (0..refs.len()).map(|i| invert_pose(mat(i))).collect(),
            };
            loss.forward(&inputs).breakdown.values()
        };
        let net_depth = out.depth();
        let values = [
            net.loss.breakdown.values(),
            at(&depth),
            at(&|j| scaled_to_gt(j, prior.clone())),
            at(&|j| {
                let d = net_depth
                    .clone()
                    .narrow(0, j, 1)
                    .into_data()
                    .to_vec::<f32>()
                    .unwrap();
                scaled_to_gt(j, d)
            }),
        ];
        for (sum, vals) in sums.iter_mut().zip(&values) {
            *sum.entry("total".into()).or_default() += vals.total as f64;
            for (t, x) in &vals.terms {
                *sum.entry(t.name().to_string()).or_default() += *x as f64;
            }
        }
    }
    print!("{:<20}", "term");
    for c in COLUMNS {
        print!(" {c:>13}");
    }
    println!();
    for k in sums[0].keys() {
        print!("{k:<20}");
        for s in &sums {
            print!(" {:>13.5}", s.get(k).unwrap_or(&f64::NAN) / n as f64);
        }
        println!();
    }
}
