//! In-process video decoding (`cbwloss::data::video`) against ffmpeg's decoding of the same
//! files: `tests/fixtures/video/`, made by `make_fixtures.sh` there (x264 High with B-frames and
//! cropping, Constrained Baseline at full range and BT.709, and an HEVC file for the fallback).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use cbwloss::data::video::{probe, Colour, H264Video, Probe, VideoFrame};
use proptest::prelude::*;
use sha2::{Digest, Sha256};

use crate::common::tol;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/video")
        .join(name)
}

fn open(name: &str) -> H264Video {
    match probe(&fixture(name)).expect("probe") {
        Probe::H264(v) => v,
        Probe::Other(why) => panic!("{name} not taken in-process: {why}"),
    }
}

/// Every frame kept at `fps`, in the order the decoder gives them.
fn frames(v: &mut H264Video, fps: Option<f64>) -> Vec<VideoFrame> {
    let mut out = Vec::new();
    let n = v
        .decode(fps, |f| {
            out.push(f);
            Ok(ControlFlow::Continue(()))
        })
        .expect("decode");
    assert_eq!(n, out.len());
    out
}

fn ffmpeg_hashes(name: &str) -> Vec<String> {
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fixture("ffmpeg_yuv.json")).expect("json"))
            .expect("parse");
    json[name]
        .as_array()
        .expect("list")
        .iter()
        .map(|h| h.as_str().expect("hash").to_string())
        .collect()
}

#[test]
fn h264_planes_are_ffmpegs_byte_for_byte_in_display_order() {
    for (name, size, rate) in [
        ("high.mp4", (120, 208), 10.0),
        ("base709.mp4", (60, 100), 15.0),
    ] {
        let mut v = open(name);
        assert_eq!(
            v.size(),
            size,
            "{name}: the SPS's cropping gives the display size"
        );
        assert!(
            (v.frame_rate() - rate).abs() < 1e-9,
            "{name}: {}",
            v.frame_rate()
        );
        let got = frames(&mut v, None);
        let want = ffmpeg_hashes(name);
        assert_eq!(got.len(), want.len(), "{name}");
        for (i, (f, h)) in got.iter().zip(&want).enumerate() {
            assert_eq!((f.height, f.width), size);
            assert_eq!(f.number, i + 1, "{name}: numbered in display order");
            assert!(
                (f.seconds - i as f64 / rate).abs() < 1e-9,
                "{name}: {}",
                f.seconds
            );
            let mut sha = Sha256::new();
            sha.update(&f.y);
            sha.update(&f.u);
            sha.update(&f.v);
            let hex: String = sha.finalize().iter().map(|b| format!("{b:02x}")).collect();
            assert_eq!(&hex, h, "{name}: frame {} differs from ffmpeg's", i + 1);
        }
    }
}

#[test]
fn rgb_is_ffmpegs_default_conversion_within_its_rounding() {
    // high.mp4: BT.601 limited range (unsignalled); base709.mp4: BT.709 full range (signalled).
    for (name, frame, png) in [
        ("high.mp4", 1, "high_ffmpeg_rgb_1.png"),
        ("high.mp4", 4, "high_ffmpeg_rgb_4.png"),
        ("base709.mp4", 1, "base709_ffmpeg_rgb_1.png"),
    ] {
        let f = &frames(&mut open(name), None)[frame - 1];
        let want = image::open(fixture(png)).expect("png").to_rgb8();
        assert_eq!(
            (want.height() as usize, want.width() as usize),
            (f.height, f.width)
        );
        let worst = f
            .rgb8()
            .iter()
            .zip(want.as_raw())
            .map(|(a, b)| (*a as i32 - *b as i32).abs())
            .max()
            .unwrap_or(0);
        assert!(
            worst <= tol::VIDEO_RGB_LEVELS,
            "{name} frame {frame}: {worst} levels from ffmpeg's RGB"
        );
    }
}

/// One-pixel-per-plane frame of constant samples.
fn flat(y: u8, u: u8, v: u8, colour: Colour) -> VideoFrame {
    VideoFrame {
        number: 1,
        seconds: 0.0,
        height: 2,
        width: 2,
        y: vec![y; 4],
        u: vec![u],
        v: vec![v],
        chroma: (1, 1),
        colour,
    }
}

#[test]
fn colour_matrices_and_ranges_give_their_defining_colours() {
    let bt601 = Colour::from_vui(2, false, 8);
    let bt709_full = Colour::from_vui(1, true, 8);
    // Limited range: 16 is black and 235 white; full range: 0 and 255.
    assert_eq!(flat(16, 128, 128, bt601).rgb8()[..3], [0, 0, 0]);
    assert_eq!(flat(235, 128, 128, bt601).rgb8()[..3], [255, 255, 255]);
    assert_eq!(flat(255, 128, 128, bt709_full).rgb8()[..3], [255, 255, 255]);
    // BT.601's red, green and blue, as BT.601 itself lists their limited-range Y'CbCr: (81, 90,
    // 240), (145, 54, 34), (41, 240, 110).
    for ((y, u, v), rgb) in [
        ((81, 90, 240), [255, 0, 0]),
        ((145, 54, 34), [0, 255, 0]),
        ((41, 240, 110), [0, 0, 255]),
    ] {
        let got = flat(y, u, v, bt601).rgb8();
        for c in 0..3 {
            assert!(
                (got[c] as i32 - rgb[c]).abs() <= 2,
                "({y}, {u}, {v}) -> {:?}, want {rgb:?}",
                &got[..3]
            );
        }
    }
    // BT.709 full-range red: Y' = 0.2126 x 255, Cr at its maximum.
    let got = flat(54, 99, 255, bt709_full).rgb8();
    assert!(
        got[0] >= 253 && got[1] <= 2 && got[2] <= 2,
        "{:?}",
        &got[..3]
    );
    // Ten bits: a sample of 4x the 8-bit value is the same colour.
    let ten = Colour::from_vui(2, false, 10);
    let mut f = flat(0, 0, 0, ten);
    f.y = [940u16; 4].iter().flat_map(|v| v.to_le_bytes()).collect();
    f.u = 512u16.to_le_bytes().to_vec();
    f.v = 512u16.to_le_bytes().to_vec();
    assert_eq!(f.rgb8()[..3], [255, 255, 255]);
}

#[test]
fn a_frame_rate_keeps_the_nearest_frames_and_never_repeats_one() {
    let mut v = open("high.mp4"); // 12 frames at 10 fps: 0.0, 0.1, ..., 1.1 s
    assert_eq!(v.keep(Some(5.0)), vec![0, 2, 4, 6, 8, 10]);
    assert_eq!(v.keep(Some(3.0)), vec![0, 3, 7, 10]);
    assert_eq!(v.keep(Some(30.0)), (0..12).collect::<Vec<_>>());
    assert_eq!(v.keep(None), (0..12).collect::<Vec<_>>());
    let kept = frames(&mut v, Some(5.0));
    assert_eq!(
        kept.iter().map(|f| f.number).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );
    for (f, i) in kept.iter().zip([0, 2, 4, 6, 8, 10]) {
        assert!((f.seconds - i as f64 / 10.0).abs() < 1e-9);
    }
    // The kept frames are the same pictures as in the full decoding.
    let all = frames(&mut v, None);
    assert_eq!(kept[3].y, all[6].y);
}

#[test]
fn decoding_stops_when_asked() {
    let mut v = open("high.mp4");
    let mut seen = 0;
    let n = v
        .decode(None, |_| {
            seen += 1;
            Ok(if seen == 2 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            })
        })
        .expect("decode");
    assert_eq!((n, seen), (2, 2));
}

#[test]
fn other_codecs_and_files_are_left_to_ffmpeg_with_the_reason() {
    let why = |p: &Path| match probe(p).expect("probe") {
        Probe::Other(why) => why,
        Probe::H264(_) => panic!("{} taken in-process", p.display()),
    };
    assert!(
        why(&fixture("hevc.mp4")).contains("hev1"),
        "{}",
        why(&fixture("hevc.mp4"))
    );
    let tmp = tempfile::tempdir().expect("tmp");
    let junk = tmp.path().join("junk.mp4");
    std::fs::write(&junk, b"not a video at all").expect("write");
    assert!(why(&junk).contains("ftyp"));
    // A file cut inside its frames (the index, at the front, lists more than is there).
    let bytes = std::fs::read(fixture("high.mp4")).expect("read");
    let cut = tmp.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() - 2000]).expect("write");
    assert!(why(&cut).contains("cut short"), "{}", why(&cut));
    // A file that is not there is an error naming it.
    let err = probe(&tmp.path().join("gone.mp4")).err().expect("error");
    assert!(err.to_string().contains("gone.mp4"), "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Bytes of the x264 file changed or the file cut: the in-process path never panics out
    /// and never hangs; it decodes, leaves the file to ffmpeg with a reason, or refuses it
    /// naming the file.
    #[test]
    fn a_damaged_video_is_decoded_or_refused_by_name(
        flips in proptest::collection::vec((0usize..10838, any::<u8>()), 1..8),
        cut in proptest::option::of(100usize..10838),
    ) {
        let mut bytes = std::fs::read(fixture("high.mp4")).expect("read");
        for (at, v) in flips {
            bytes[at] = v;
        }
        if let Some(c) = cut {
            bytes.truncate(c);
        }
        let tmp = tempfile::tempdir().expect("tmp");
        let path = tmp.path().join("damaged.mp4");
        std::fs::write(&path, &bytes).expect("write");
        match probe(&path) {
            Ok(Probe::H264(mut v)) => {
                if let Err(e) = v.decode(None, |_| Ok(ControlFlow::Continue(()))) {
                    prop_assert!(e.to_string().contains("damaged.mp4"), "{}", e);
                }
            }
            Ok(Probe::Other(why)) => prop_assert!(!why.is_empty()),
            Err(e) => prop_assert!(e.to_string().contains("damaged.mp4"), "{}", e),
        }
    }
}
