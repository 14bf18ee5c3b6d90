//! Video from the one binary: `cbw data check`, `cbw train` and `cbw infer depth` on an MP4 /
//! H.264 file with no ffmpeg on PATH. The test writes its own video (a synthetic world's frames
//! as lossless PCM H.264 pictures, muxed into MP4); other codecs are left to ffmpeg, and without
//! it the message says so.

use std::path::{Path, PathBuf};
use std::process::Output;

use less_avc::ycbcr_image::{DataPlane, Planes, YCbCrImage};

mod kit;
use kit::{command, stderr, text};

/// `cbw` with `args` and a PATH that holds no program (so no ffmpeg).
fn cbw_no_ffmpeg(args: &[&str], empty: &Path) -> Output {
    command(args).env("PATH", empty).output().expect("runs cbw")
}

/// Writes `frames` (8-bit RGB PNGs of one size, width and height multiples of 16) as an MP4 of
/// PCM H.264 pictures at `fps`: BT.601 limited range, 4:2:0 (each chroma sample the mean of
/// its 2x2 pixels).
fn write_mp4(frames: &[PathBuf], fps: f64, out: &Path) {
    let mut encoder: Option<less_avc::LessEncoder> = None;
    let file = std::fs::File::create(out).expect("create mp4");
    let first = image::open(&frames[0]).expect("frame").to_rgb8();
    let (w, h) = (first.width(), first.height());
    let mut mux = muxide::api::MuxerBuilder::new(file)
        .video(muxide::api::VideoCodec::H264, w, h, fps)
        .build()
        .expect("muxer");
    for (i, f) in frames.iter().enumerate() {
        let rgb = image::open(f).expect("frame").to_rgb8();
        let (mut y, mut cb, mut cr) = (
            vec![0u8; (w * h) as usize],
            vec![0u8; (w * h / 4) as usize],
            vec![0u8; (w * h / 4) as usize],
        );
        let luma =
            |p: &image::Rgb<u8>| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
        for (x, yy, p) in rgb.enumerate_pixels() {
            y[(yy * w + x) as usize] = (16.0 + 219.0 / 255.0 * luma(p)).round() as u8;
        }
        for cy in 0..h / 2 {
            for cx in 0..w / 2 {
                let (mut b, mut r) = (0.0f32, 0.0f32);
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let p = rgb.get_pixel(2 * cx + dx, 2 * cy + dy);
                    b += (p[2] as f32 - luma(p)) / 1.772 / 4.0;
                    r += (p[0] as f32 - luma(p)) / 1.402 / 4.0;
                }
                let at = (cy * w / 2 + cx) as usize;
                cb[at] = (128.0 + 224.0 / 255.0 * b).round() as u8;
                cr[at] = (128.0 + 224.0 / 255.0 * r).round() as u8;
            }
        }
        let img = YCbCrImage {
            planes: Planes::YCbCr((
                plane(&y, w as usize),
                plane(&cb, w as usize / 2),
                plane(&cr, w as usize / 2),
            )),
            width: w,
            height: h,
        };
        let annex_b: Vec<u8> = match &mut encoder {
            None => {
                let (initial, e) = less_avc::LessEncoder::new(&img).expect("encoder");
                encoder = Some(e);
                initial
                    .into_iter()
                    .flat_map(|n| n.to_annex_b_data())
                    .collect()
            }
            Some(e) => e.encode(&img).expect("encode").to_annex_b_data(),
        };
        mux.write_video(i as f64 / fps, &annex_b, true)
            .expect("write frame");
    }
    mux.finish().expect("finish mp4");
}

fn plane(data: &[u8], stride: usize) -> DataPlane<'_> {
    DataPlane {
        data,
        stride,
        bit_depth: less_avc::BitDepth::Depth8,
    }
}

#[test]
fn an_h264_mp4_is_checked_trained_on_and_inferred_without_ffmpeg() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let empty = tmp.path().join("no-programs");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let world = tmp.path().join("world");
    let out = command(&[
        "synth",
        "--out",
        world.to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        "8",
        "--size",
        "64x128",
    ])
    .output()
    .expect("synth");
    assert!(out.status.success(), "{}", stderr(&out));
    let seq = world.join("train/seq_000");
    let mut frames: Vec<PathBuf> = std::fs::read_dir(seq.join("image"))
        .expect("frames")
        .map(|e| e.expect("entry").path())
        .collect();
    frames.sort();
    assert_eq!(frames.len(), 8);
    let clips = tmp.path().join("clips");
    std::fs::create_dir_all(&clips).expect("mkdir");
    let video = clips.join("dashcam.mp4");
    write_mp4(&frames, 10.0, &video);
    std::fs::copy(seq.join("cam.txt"), clips.join("cam.txt")).expect("cam.txt");

    let check = cbw_no_ffmpeg(
        &[
            "data",
            "check",
            "--data",
            video.to_str().unwrap(),
            "--dataset",
            "folder",
        ],
        &empty,
    );
    assert!(check.status.success(), "{}", text(&check));

    let run = tmp.path().join("run");
    let out = cbw_no_ffmpeg(
        &[
            "train",
            "--dataset",
            "folder",
            "--data",
            video.to_str().unwrap(),
            "--run-dir",
            run.to_str().unwrap(),
            "--size",
            "64x128",
            "--max-steps",
            "1",
            "--preset",
            "baseline",
        ],
        &empty,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(run.join("metrics.jsonl").exists());

    // Depth for every frame, named by frame number; at 5 fps every other frame.
    for (fps, want) in [(None, 8), (Some("5"), 4)] {
        let depth = tmp.path().join(format!("depth-{}", fps.unwrap_or("all")));
        let mut args = vec![
            "infer",
            "depth",
            "--checkpoint",
            run.to_str().unwrap(),
            video.to_str().unwrap(),
            "--out",
            depth.to_str().unwrap(),
            "--outputs",
            "png",
        ];
        if let Some(f) = fps {
            args.extend(["--fps", f]);
        }
        let out = cbw_no_ffmpeg(&args, &empty);
        assert!(out.status.success(), "{}", stderr(&out));
        let mut names: Vec<String> = std::fs::read_dir(&depth)
            .expect("depth")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let expected: Vec<String> = (1..=want).map(|i| format!("{i:06}.png")).collect();
        assert_eq!(names, expected, "fps {fps:?}");
        let d = image::open(depth.join("000001.png")).expect("depth png");
        assert_eq!((d.width(), d.height()), (128, 64));
    }

    // Two inputs: each video's frames are named after it.
    let second = clips.join("second.mp4");
    std::fs::copy(&video, &second).expect("copy");
    let depth = tmp.path().join("depth-two");
    let out = cbw_no_ffmpeg(
        &[
            "infer",
            "depth",
            "--checkpoint",
            run.to_str().unwrap(),
            video.to_str().unwrap(),
            second.to_str().unwrap(),
            "--out",
            depth.to_str().unwrap(),
            "--outputs",
            "png",
        ],
        &empty,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    for name in [
        "dashcam_000001.png",
        "dashcam_000008.png",
        "second_000008.png",
    ] {
        assert!(depth.join(name).exists(), "{name}");
    }

    // HEVC is left to ffmpeg; without it both commands say so, naming the file and its codec.
    let hevc =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../cbwloss/tests/fixtures/video/hevc.mp4");
    let out = cbw_no_ffmpeg(
        &[
            "infer",
            "depth",
            "--checkpoint",
            run.to_str().unwrap(),
            hevc.to_str().unwrap(),
            "--out",
            tmp.path().join("depth-hevc").to_str().unwrap(),
        ],
        &empty,
    );
    let err = stderr(&out);
    assert!(
        !out.status.success()
            && err.contains("hevc.mp4")
            && err.contains("ffmpeg")
            && err.contains("hev1"),
        "{err}"
    );
    let check = cbw_no_ffmpeg(
        &[
            "data",
            "check",
            "--data",
            hevc.to_str().unwrap(),
            "--dataset",
            "folder",
        ],
        &empty,
    );
    let report = text(&check);
    assert!(
        !check.status.success() && report.contains("hevc.mp4") && report.contains("ffmpeg"),
        "{report}"
    );
}
