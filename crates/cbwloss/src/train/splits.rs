//! The data a run trains and validates on: the configured dataset checked before step 0 and
//! opened into snippets (with each sequence's frame stride).

use crate::{
    config::Config,
    data::{datasets, SnippetDataset},
    error::{CbwError, Result},
};

/// The check `cbw data check` makes, before a run starts (so a corrupt frame or depth map
/// stops it with the file's name before step 0, not at the step that loads it): every frame
/// decoded once. Real datasets whose static-frame pass decodes every training frame anyway
/// are checked here by their headers (the pass then fails on a corrupt frame, naming it). A
/// video input is decoded by ffmpeg later and not checked here.
pub(super) fn precheck_data(config: &Config) -> Result<()> {
    use crate::data::{check, datasets::DatasetKind};
    let d = &config.data;
    // A video file is decoded (and so checked) when opened; DDAD's root may be its index file.
    if d.path.is_file() && d.dataset != DatasetKind::Ddad {
        return Ok(());
    }
    let decodes_anyway = d.dataset != DatasetKind::Synthetic && d.static_threshold > 0.0;
    tracing::info!(
        "checking {} ({})",
        d.path.display(),
        if decodes_anyway {
            "headers; the static-frame pass decodes the frames"
        } else {
            "decoding every frame"
        }
    );
    let report = check::check(
        d.dataset,
        &d.path,
        &check::CheckOptions {
            snippet_length: d.snippet_length,
            split_file: d.split_file.clone(),
            decode: !decodes_anyway,
            camera: d.camera.clone(),
        },
        &|_| {},
    );
    match report.problems.first() {
        None => Ok(()),
        Some(first) => Err(CbwError::Dataset(format!(
            "{} has {} problem{}; the first: {first} (`cbw data check --data {} --dataset {}` \
             lists them all)",
            d.path.display(),
            report.problems.len(),
            if report.problems.len() == 1 { "" } else { "s" },
            d.path.display(),
            d.dataset
        ))),
    }
}

/// Opens the `train` (required) and `val` (optional) splits of the configured dataset
/// (`data.dataset` picks the reader, [`crate::data::datasets`]).
pub fn open_splits(config: &Config) -> Result<(SnippetDataset, Option<SnippetDataset>)> {
    let d = &config.data;
    let splits = datasets::open(d.dataset, &d.path, &d.open_options())?;
    if splits.train.is_empty() {
        return Err(CbwError::Dataset(format!(
            "{}: no training sequence found for the `{}` layout",
            d.path.display(),
            d.dataset
        )));
    }
    let (h, w, l) = (d.height, d.width, d.snippet_length);
    let strides = |seqs: &[crate::data::sequence::Sequence]| -> Result<Vec<usize>> {
        seqs.iter()
            .map(|s| {
                if d.motion_stride <= 0.0 {
                    return Ok(d.frame_stride);
                }
                // Never so wide that it costs the sequence more than half of its snippets
                // (n - (L-1)·k >= (n - (L-1)) / 2): a short clip keeps consecutive frames.
                let gap = (l - 1).max(1);
                let fits = ((s.frames.len() + gap) / (2 * gap)).max(1);
                let k = datasets::motion_stride(
                    &s.frames,
                    d.motion_stride,
                    datasets::MAX_MOTION_STRIDE.min(fits),
                )?;
                tracing::info!(
                    "{}: frame stride {k} (data.motion_stride = {})",
                    s.label(),
                    d.motion_stride
                );
                Ok(k)
            })
            .collect()
    };
    let train_strides = strides(&splits.train)?;
    let train = SnippetDataset::with_strides(splits.train, l, &train_strides, h, w)?;
    let val = if splits.val.is_empty() {
        None
    } else {
        let val_strides = strides(&splits.val)?;
        Some(SnippetDataset::with_strides(
            splits.val,
            l,
            &val_strides,
            h,
            w,
        )?)
    };
    Ok((train, val))
}
