//! Our model on one camera of a DDAD split, scored with a depth protocol (the `ddad` one by
//! default) against the lidar projected at each image's full size
//! ([`crate::data::ddad::ground_truth_samples`]). One image at a time: DDAD's maps are
//! 1216 x 1936, so a split's maps are not held in memory together.

use burn::tensor::{backend::Backend, Device};

use super::protocol::{
    GroundTruthMap, PredictionMap, ProtocolOptions, ProtocolScorer, ProtocolScores,
};
use crate::{
    data::{ddad::GroundTruthSample, image_io},
    error::{CbwError, Result},
    infer::depth_at_input_size,
    models::DepthNet,
};

/// Scores `net`'s depth on `samples` at the network's input size `(h, w)`: each image resized
/// to it, its depth scored against the sample's projected lidar. `progress(done)` is called
/// after each sample. An image or point cloud that cannot be read, or a sample the protocol
/// leaves no valid pixel in, is an error naming the image and the point cloud.
pub fn score_samples<B: Backend>(
    net: &DepthNet<B>,
    device: &Device<B>,
    samples: &[GroundTruthSample],
    (h, w): (usize, usize),
    opts: ProtocolOptions,
    mut progress: impl FnMut(usize),
) -> Result<ProtocolScores> {
    let mut scorer = ProtocolScorer::new(opts);
    let net = crate::infer::DepthPredictor::new(net)?;
    for (i, s) in samples.iter().enumerate() {
        let named = |e: CbwError| {
            CbwError::Dataset(format!(
                "{} against the lidar {}: {e}",
                s.sample.image.display(),
                s.point_cloud.display()
            ))
        };
        let img = image_io::read_rgb_resized(&s.sample.image, h, w)?;
        let pred = depth_at_input_size(&net, img.data, (h, w), device)?;
        let gt = s.depth_map()?;
        scorer
            .add(
                &PredictionMap {
                    height: h,
                    width: w,
                    values: &pred,
                    disparity: false,
                },
                &GroundTruthMap {
                    height: s.projection.height,
                    width: s.projection.width,
                    values: &gt,
                },
            )
            .map_err(named)?;
        progress(i + 1);
    }
    scorer.finish()
}
