//! Development aid: a bare training loop on a generated world, to separate what limits the
//! demo's depth. Env: WORLD (dir), STEPS, POSE (`net` = CameraNet, the normal training; `gt` =
//! ground-truth poses scaled by GT_SCALE, CameraNet unused; `supervised` = DepthNet alone on
//! the ground-truth depth with a scale-invariant log loss; `depth-gt` = CameraNet alone, trained
//! with the target's photometric term at the ground-truth depth scaled by GT_SCALE, DepthNet
//! unused), PRESET, POSE_NET, LR, BATCH, SEED, SMOOTH (overrides both depth-smoothness
//! weights). Prints the test-split scores at the end (no augmentation, no validation).
use burn::module::AutodiffModule;
use burn::optim::{GradientsParams, Optimizer};
use burn::tensor::{backend::Backend, Tensor, TensorData};
use cbwloss::{
    config::Config,
    data::{sequence::Sequence, SnippetDataset},
    eval::{
        split::{evaluate_depth, evaluate_pose, mean_depth_prior, mean_odometry_ate},
        DepthEvalOptions,
    },
    geometry::{invert_pose, pose_vec_to_mat},
    losses::{CbwLoss, LossInputs, LossWeights, Preset},
    train::{
        forward_loss, forward_loss_given_poses, predict_poses, trainer::optimizer, CbwModel,
        PoseOutput,
    },
};
use rand::{seq::SliceRandom, SeedableRng};
use std::{path::PathBuf, time::Instant};
type B = cbwloss::CpuTrainBackend;

fn env<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

pub fn main() {
    let world = PathBuf::from(std::env::var("WORLD").expect("WORLD"));
    let steps: usize = env("STEPS", 400);
    let mode = std::env::var("POSE").unwrap_or("net".into());
    assert!(
        ["net", "gt", "supervised", "depth-gt"].contains(&mode.as_str()),
        "POSE={mode}: expected net, gt, supervised or depth-gt"
    );
    let (gt_pose, supervised, depth_gt) = (mode == "gt", mode == "supervised", mode == "depth-gt");
    let preset: Preset = std::env::var("PRESET")
        .unwrap_or("full".into())
        .parse()
        .expect("PRESET");
    let lr: f64 = env("LR", 5e-4);
    let bs: usize = env("BATCH", 2);
    let seed: u64 = env("SEED", 0);
    let gt_scale: f64 = env("GT_SCALE", 0.05);
    let dev = Default::default();
    let train_seqs = Sequence::open_split(&world.join("train")).unwrap();
    let test = Sequence::open_split(&world.join("test")).unwrap();
    let (h, w) = train_seqs[0].size;
    let ds = SnippetDataset::new(train_seqs.clone(), 3, h, w).unwrap();
    let mut config = Config::default();
    config.loss.preset = preset;
    config.model.pose_net = std::env::var("POSE_NET")
        .unwrap_or("pn7".into())
        .parse()
        .expect("POSE_NET");
    config.train.learning_rate = lr;
    config.train.warmup_steps = 20;
    let mut weights = config.loss.resolved_weights();
    if let Ok(v) = std::env::var("SMOOTH") {
        let v: f64 = v.parse().expect("SMOOTH");
        weights.smooth_depth_tgt = v;
        weights.smooth_depth_ref = v;
    }
    let loss = CbwLoss::new(weights);
    // POSE=depth-gt: the target's photometric term alone (only the target depth is known).
    let photo_only = CbwLoss::new(LossWeights {
        photo_tgt: 1.0,
        smooth_depth_tgt: 0.0,
        ..Preset::Baseline.weights()
    });
    let mut model = CbwModel::<B>::init_seeded(&config, &dev, seed);
    let mut optim = optimizer::<B>(&config);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut order: Vec<usize> = Vec::new();
    let t0 = Instant::now();
    let mut recent = Vec::new();
    for step in 0..steps {
        if order.len() < bs {
            order = (0..ds.len()).collect();
            order.shuffle(&mut rng);
        }
        let idx: Vec<usize> = order.split_off(order.len() - bs);
        let host = ds.load(&idx).unwrap();
        let batch = host.to_device::<B>(&dev);
        let total = if depth_gt {
            let gt = host.gt_depth.as_ref().expect("ground-truth depth");
            let d: Vec<f32> = gt
                .iter()
                .map(|v| (if *v > 0.0 { *v } else { 1000.0 }) * gt_scale as f32)
                .collect();
            let d = Tensor::<B, 4>::from_data(TensorData::new(d, [bs, 1, h, w]), &dev);
            let (net_tgt, net_refs) = batch.network_input();
            let poses = predict_poses(&model.camera, net_tgt, net_refs, config.model.inverse_pose);
            let inputs = LossInputs {
                tgt_image: batch.tgt.clone(),
                ref_images: batch.refs.clone(),
                tgt_depth: vec![d],
                ref_depth: Vec::new(),
                tgt_features: Tensor::zeros([bs, 1, 1, 1], &dev),
                ref_features: Vec::new(),
                k: batch.k.clone(),
                k_inv: batch.k_inv.clone(),
                tgt_to_ref: poses.tgt_to_ref,
                ref_to_tgt: poses.ref_to_tgt,
            };
            photo_only.forward(&inputs).breakdown.total
        } else if supervised {
            // Scale-invariant log loss against the ground-truth depth (an upper bound on
            // what DepthNet learns in this budget).
            let gt = host.gt_depth.as_ref().expect("ground-truth depth");
            let g = Tensor::<B, 4>::from_data(TensorData::new(gt.clone(), [bs, 1, h, w]), &dev);
            let valid = g.clone().greater_elem(0.0).float();
            let out = model.depth.forward(batch.tgt.clone());
            let count = valid.clone().sum() + 1.0;
            let mut total: Option<Tensor<B, 1>> = None;
            for d in out.depths_at(h, w) {
                let diff = (d.log() - (g.clone() + 1e-3).log()) * valid.clone();
                let mean = diff.clone().sum() / count.clone();
                let l = ((diff - mean.reshape([1, 1, 1, 1])) * valid.clone())
                    .powf_scalar(2.0)
                    .sum()
                    / count.clone();
                total = Some(match total {
                    Some(t) => t + l,
                    None => l,
                });
            }
            total.unwrap()
        } else if gt_pose {
            let gt = host.gt_tgt_to_ref.as_ref().expect("ground-truth poses");
            let n = gt[0].len();
            let mat = |i: usize, inv: bool| {
                let v: Vec<f32> = gt
                    .iter()
                    .flat_map(|s| {
                        let mut v = s[i].to_vec();
                        // Metric motion would need depths in the sigmoid's far tail; any
                        // common scale is the same problem up to median scaling.
                        for t in &mut v[..3] {
                            *t *= gt_scale;
                        }
                        v.map(|x| x as f32)
                    })
                    .collect();
                let m =
                    pose_vec_to_mat(Tensor::<B, 2>::from_data(TensorData::new(v, [bs, 6]), &dev));
                if inv {
                    invert_pose(m)
                } else {
                    m
                }
            };
            let poses = PoseOutput {
                vectors: Tensor::zeros([bs, n, 6], &dev),
                tgt_to_ref: (0..n).map(|i| mat(i, false)).collect(),
                ref_to_tgt: (0..n).map(|i| mat(i, true)).collect(),
            };
            forward_loss_given_poses(&model, &batch, &loss, poses)
                .loss
                .breakdown
                .total
        } else {
            forward_loss(&model, &batch, &loss, config.model.inverse_pose)
                .loss
                .breakdown
                .total
        };
        recent.push(cbwloss::host_values(total.clone()).unwrap()[0]);
        let grads = GradientsParams::from_grads(total.backward(), &model);
        model = optim.step(config.train.learning_rate_at(step, steps), model, grads);
        if (step + 1) % 50 == 0 {
            let m = recent.iter().sum::<f32>() / recent.len() as f32;
            eprintln!(
                "step {} loss {:.4} ({:.0} s)",
                step + 1,
                m,
                t0.elapsed().as_secs_f64()
            );
            recent.clear();
        }
    }
    let prior = mean_depth_prior(&train_seqs, h, w).unwrap();
    let o = DepthEvalOptions::default();
    let valid = model.clone().valid();
    let (s, p) = evaluate_depth(
        &valid.depth,
        &test,
        Some(&prior),
        &o,
        &dev.clone(),
        &|_, _| {},
    )
    .unwrap();
    let (sb, _) = evaluate_depth(&model.depth, &test, None, &o, &dev, &|_, _| {}).unwrap();
    let a =
        |s: &Option<cbwloss::eval::DepthMetrics>| s.as_ref().map(|m| m.abs_rel).unwrap_or(f64::NAN);
    let ate = evaluate_pose(&valid.camera, &test, 3, &dev.clone()).unwrap();
    let ate0 = mean_odometry_ate(&train_seqs, &test).unwrap();
    println!(
        "RESULT pose={} preset={} steps={steps} lr={lr} bs={bs}: AbsRel running {:.4} batch-stats {:.4} prior {:.4} | moving(img) {:.4} | ATE {:.4} (mean odo {:.4}) | {:.0} s",
        mode,
        preset,
        a(&s.all),
        a(&sb.all),
        a(&p.unwrap().all),
        a(&s.moving_image_scaled),
        ate.mean,
        ate0.mean,
        t0.elapsed().as_secs_f64()
    );
    let _ = <B as Backend>::name(&dev);
}
