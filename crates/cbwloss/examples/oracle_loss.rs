//! Development aid: the CbwLoss of training snippets at the ground truth (depth and pose) against
//! its value at a trained run's prediction. If the ground truth scores worse, the loss prefers a
//! wrong solution; if better, the optimisation falls short. Args: RUN_DIR WORLD_DIR [SNIPPETS].
use burn::tensor::{Tensor, TensorData};
use cbwloss::{
    data::{image_io::read_depth16, sequence::Sequence, SnippetDataset},
    geometry::{invert_pose, pose_vec_to_mat},
    losses::{CbwLoss, LossInputs},
    train::forward_loss,
};
use std::{collections::BTreeMap, path::Path};
type B = cbwloss::CpuBackend;

fn main() {
    let mut a = std::env::args().skip(1);
    let run = a.next().expect("RUN_DIR");
    let world = a.next().expect("WORLD_DIR");
    let n: usize = a.next().map(|v| v.parse().unwrap()).unwrap_or(24);
    let dev = Default::default();
    let (c, model) = cbwloss::train::checkpoint::load_run::<B>(Path::new(&run), &dev).unwrap();
    let seqs = Sequence::open_split(&Path::new(&world).join("train")).unwrap();
    let (h, w) = seqs[0].size;
    let ds = SnippetDataset::new(seqs, 3, h, w).unwrap();
    let loss = CbwLoss::new(c.loss.resolved_weights());
    let mut net_sum: BTreeMap<String, f64> = BTreeMap::new();
    let mut gt_sum: BTreeMap<String, f64> = BTreeMap::new();
    for k in 0..n {
        let i = k * ds.len() / n;
        let host = ds.load(&[i]).unwrap();
        let batch = host.to_device::<B>(&dev);
        let net = forward_loss(&model, &batch, &loss, c.model.inverse_pose);
        let snip = &ds.snippets[i];
        let seq = &ds.sequences[snip.sequence];
        let depth = |f: usize| {
            let (_, _, d) = read_depth16(&seq.depth.as_ref().unwrap()[f]).unwrap();
            let d: Vec<f32> = d
                .iter()
                .map(|v| if *v > 0.0 { *v } else { 1000.0 })
                .collect();
            Tensor::<B, 4>::from_data(TensorData::new(d, [1, 1, h, w]), &dev)
        };
        let refs: Vec<usize> = snip
            .frames
            .iter()
            .copied()
            .filter(|&f| f != snip.target())
            .collect();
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
        let inputs = LossInputs {
            tgt_image: batch.tgt.clone(),
            ref_images: batch.refs.clone(),
            tgt_depth: vec![depth(snip.target())],
            ref_depth: refs.iter().map(|&f| vec![depth(f)]).collect(),
            tgt_features: feat(0),
            ref_features: (1..=refs.len()).map(feat).collect(),
            k: batch.k.clone(),
            k_inv: batch.k_inv.clone(),
            tgt_to_ref: (0..refs.len()).map(mat).collect(),
            ref_to_tgt: (0..refs.len()).map(|i| invert_pose(mat(i))).collect(),
        };
        let g = loss.forward(&inputs).breakdown.values();
        let v = net.loss.breakdown.values();
        for (sum, vals) in [(&mut net_sum, &v), (&mut gt_sum, &g)] {
            *sum.entry("total".into()).or_default() += vals.total as f64;
            for (t, x) in &vals.terms {
                *sum.entry(t.name().to_string()).or_default() += *x as f64;
            }
        }
    }
    println!("{:<20} {:>10} {:>10}", "term", "prediction", "ground truth");
    for (k, v) in &net_sum {
        println!(
            "{:<20} {:>10.5} {:>10.5}",
            k,
            v / n as f64,
            gt_sum.get(k).unwrap_or(&f64::NAN) / n as f64
        );
    }
}
