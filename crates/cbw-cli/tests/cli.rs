//! The real `cbw` binary on temporary directories: the happy path and bad inputs (a clear
//! message naming the file, a non-zero exit, nothing half-written).

use std::{
    path::{Path, PathBuf},
    process::Output,
};

mod kit;
use kit::{cbw, read_f32_npy, stderr};

fn synth(dir: &Path, frames: &str) {
    let out = cbw(&[
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        frames,
        "--size",
        "64x128",
    ]);
    assert!(out.status.success(), "synth failed: {}", stderr(&out));
}

fn train(data: &Path, run: &Path, extra: &[&str]) -> Output {
    train_sized(data, run, "64x128", extra)
}

fn train_sized(data: &Path, run: &Path, size: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--data",
        data.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--size",
        size,
    ];
    args.extend_from_slice(extra);
    cbw(&args)
}

#[test]
fn presets_prints_all_ten_rows() {
    let out = cbw(&["presets"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["baseline", "lp-bi", "lp-mocc-dsc-waw-feat", "full"] {
        assert!(text.contains(name), "missing {name} in\n{text}");
    }
    assert_eq!(text.lines().count(), 11, "header + 10 rows");
}

/// A run whose depth saturates (forced by a learning rate of 0.1) ends early with a non-zero
/// exit that names the steps, the checkpoint and what to change, its checkpoint written.
#[test]
fn a_saturated_run_exits_with_an_error_that_says_what_to_change() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    synth(&world, "5");
    let run = tmp.path().join("run");
    let out = train(
        &world,
        &run,
        &[
            "--max-steps",
            "200",
            "--learning-rate",
            "0.1",
            "--preset",
            "baseline",
        ],
    );
    assert!(!out.status.success(), "a saturated run must not exit 0");
    let err = stderr(&out);
    assert!(
        err.contains("training stopped at step")
            && err.contains("saturated")
            && err.contains("--learning-rate")
            && err.contains("checkpoints"),
        "{err}"
    );
    assert!(run.join("checkpoints/latest").exists(), "{err}");
}

#[test]
fn synth_then_train_writes_a_self_describing_run_and_resumes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    synth(&world, "5");
    for rel in [
        "dataset.json",
        "train/seq_000/cam.txt",
        "train/seq_000/poses.txt",
        "test/seq_000/depth/000004.png",
    ] {
        assert!(world.join(rel).exists(), "{rel}");
    }
    let run = tmp.path().join("run");
    let out = train(&world, &run, &["--max-steps", "2", "--preset", "baseline"]);
    assert!(out.status.success(), "train failed: {}", stderr(&out));
    let config = std::fs::read_to_string(run.join("config.toml")).expect("resolved config");
    assert!(config.contains("preset = \"baseline\""), "{config}");
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics log");
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("\"kind\":\"train\""))
            .count(),
        2
    );
    assert!(run.join("checkpoints/latest").exists());
    // The loss chart (axes, legend, the run's name; loss, validation, learning-rate panels) and
    // its SVG.
    let curve = image::open(run.join("pictures/loss.png")).expect("loss curve");
    assert_eq!(curve.width(), 800);
    assert!(curve.height() >= 500, "{}", curve.height());
    let svg = std::fs::read_to_string(run.join("pictures/loss.svg")).expect("loss.svg");
    assert!(
        svg.starts_with("<svg") && svg.contains("run: training"),
        "{svg:.300}"
    );
    // Resuming a finished run does nothing more and succeeds; settings with --resume are refused.
    let again = cbw(&["train", "--resume", "--run-dir", run.to_str().unwrap()]);
    assert!(again.status.success(), "{}", stderr(&again));
    let bad = cbw(&[
        "train",
        "--resume",
        "--run-dir",
        run.to_str().unwrap(),
        "--preset",
        "full",
    ]);
    assert!(!bad.status.success() && stderr(&bad).contains("--resume"));
    // --max-steps extends a finished run: one more step, appended to its log, and its
    // config.toml says the new length; fewer steps than it has done are refused.
    let r = run.to_str().unwrap();
    let more = cbw(&["train", "--resume", "--run-dir", r, "--max-steps", "3"]);
    assert!(more.status.success(), "{}", stderr(&more));
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics log");
    let steps: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("\"kind\":\"train\""))
        .collect();
    assert_eq!(steps.len(), 3, "{log}");
    assert!(steps[2].contains("\"step\":2,"), "{}", steps[2]);
    let saved = cbwloss::config::Config::from_run_dir(&run).expect("config");
    assert_eq!(saved.train.max_steps, Some(3));
    let fewer = cbw(&["train", "--resume", "--run-dir", r, "--max-steps", "1"]);
    assert!(
        !fewer.status.success() && stderr(&fewer).contains("3 steps already"),
        "{}",
        stderr(&fewer)
    );
    // Evaluation reads the run's config and newest checkpoint.
    let json = tmp.path().join("depth.json");
    let out = cbw(&[
        "eval",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        world.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "eval depth failed: {}", stderr(&out));
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("| all pixels |") && table.contains("Protocol `synthetic`"),
        "{table}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("valid json");
    assert!(report["scores"]["metrics"]["abs_rel"]
        .as_f64()
        .is_some_and(|v| v > 0.0));
    let plot = tmp.path().join("top.png");
    let out = cbw(&[
        "eval",
        "pose",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        world.join("test/seq_000").to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "eval pose failed: {}", stderr(&out));
    let from_data = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(from_data.contains("5-frame snippet ATE"), "{from_data}");
    let top = image::open(&plot).expect("the trajectory plot is a picture");
    assert!(
        top.width() >= 200 && top.height() >= 200,
        "{:?}",
        (top.width(), top.height())
    );
    // The same from a bare frame folder and a pose file (the KITTI odometry layout's way):
    // the same frames and ground truth, so the same scores.
    let seq = world.join("test/seq_000");
    let out = cbw(&[
        "eval",
        "pose",
        "--checkpoint",
        run.to_str().unwrap(),
        "--frames",
        seq.join("image").to_str().unwrap(),
        "--gt",
        seq.join("poses.txt").to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "eval pose --frames failed: {}",
        stderr(&out)
    );
    let ate_lines = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| l.contains("ATE"))
            .map(str::to_string)
            .collect()
    };
    let from_frames = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(!ate_lines(&from_data).is_empty(), "{from_data}");
    assert_eq!(
        ate_lines(&from_frames),
        ate_lines(&from_data),
        "{from_frames}"
    );
    // A KITTI raw split scored with the eigen protocol (ground truth from the velodyne scan).
    let raw = tmp.path().join("raw");
    kitti_raw(&raw, Some(&world.join("train/seq_000/image/000000.png")));
    let split = tmp.path().join("eigen_test.txt");
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n",
    )
    .unwrap();
    let eval_kitti = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "depth",
            "--checkpoint",
            run.to_str().unwrap(),
            "--data",
            raw.to_str().unwrap(),
            "--split-file",
            split.to_str().unwrap(),
            "--protocol",
            "eigen",
        ];
        args.extend(extra);
        cbw(&args)
    };
    let out = eval_kitti(&[]);
    assert!(
        out.status.success(),
        "eval depth on KITTI raw failed: {}",
        stderr(&out)
    );
    let scored = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(scored.contains("Protocol `eigen`, cap 80 m, 1 images"));
    // The same with a picture per line: the scores do not change, and the picture is a PNG
    // of two panel columns (frame | lidar over predicted depth | error) named after the frame.
    let pictures = tmp.path().join("pictures");
    let out = eval_kitti(&["--pictures", pictures.to_str().unwrap()]);
    assert!(out.status.success(), "--pictures: {}", stderr(&out));
    assert_eq!(String::from_utf8_lossy(&out.stdout), scored);
    let picture = image::open(pictures.join("0000_2011_09_26_drive_0002_sync_0000000069_l.png"))
        .expect("one picture for the split's line")
        .to_rgb8();
    // The fixture's frame is 10 pixels wide (S_rect_02), its panels scaled up as a whole.
    let panel = 10 * cbwloss::viz::panel_scale(10) as u32;
    assert!(
        picture.width() >= 2 * panel && picture.width() < 3 * panel,
        "{}x{}",
        picture.width(),
        picture.height()
    );
    // Pictures need the split's lidar: refused without --split-file, with the flag named.
    let out = cbw(&[
        "eval",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        world.to_str().unwrap(),
        "--pictures",
        pictures.to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("--split-file"),
        "{}",
        stderr(&out)
    );
    infer_on_odd_inputs(tmp.path(), &run, &world);
    // Both networks as ONNX, with check inputs and cbw's outputs for them (onnxruntime's
    // agreement is checked by .ci/run).
    let onnx = tmp.path().join("onnx");
    let out = cbw(&[
        "export",
        "--format",
        "onnx",
        "--checkpoint",
        run.to_str().unwrap(),
        "--out",
        onnx.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "export --format onnx: {}",
        stderr(&out)
    );
    let camera = cbwloss::interop::onnx::read_model(&onnx.join("camera_net.onnx")).expect("ONNX");
    let outputs: Vec<String> = camera
        .graph
        .expect("graph")
        .output
        .iter()
        .filter_map(|o| o.name.clone())
        .collect();
    assert_eq!(outputs, ["pose_vectors", "poses"]);
    let poses = read_f32_npy(&onnx.join("check/poses.npy"));
    assert_eq!(poses.len(), 2 * 2 * 16, "two snippets, two references, 4x4");
    assert!(poses.chunks(16).all(|m| m[12..] == [0.0, 0.0, 0.0, 1.0]));
    // A fine-tuning run starts from this run's networks (the library test checks the weights).
    let tuned = tmp.path().join("tuned");
    let t = tuned.to_str().unwrap();
    let w = world.to_str().unwrap();
    let out = kit::command(&[
        "train",
        "--data",
        w,
        "--run-dir",
        t,
        "--size",
        "64x128",
        "--max-steps",
        "1",
        "--init-from",
        r,
    ])
    .env("RUST_LOG", "info")
    .output()
    .expect("runs cbw");
    assert!(out.status.success(), "--init-from: {}", stderr(&out));
    assert!(stderr(&out).contains("start from"), "{}", stderr(&out));
    let saved = cbwloss::config::Config::from_run_dir(&tuned).expect("config");
    assert_eq!(saved.model.init_from.as_deref(), Some(run.as_path()));
    // The run directory is not reused by accident.
    let reuse = train(&world, &run, &["--max-steps", "1"]);
    assert!(
        !reuse.status.success() && stderr(&reuse).contains("--resume"),
        "{}",
        stderr(&reuse)
    );
}

fn expect_failure_naming(out: &Output, needle: &str, run: &Path) {
    assert!(!out.status.success(), "must fail");
    let e = stderr(out);
    assert!(e.contains(needle), "message should name `{needle}`:\n{e}");
    assert!(
        !run.join("config.toml").exists(),
        "nothing half-written in {}",
        run.display()
    );
}

#[test]
fn bad_inputs_fail_clearly_before_anything_is_written() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    synth(&world, "4");
    let run = tmp.path().join("run");

    let missing: PathBuf = tmp.path().join("no-such-data");
    expect_failure_naming(&train(&missing, &run, &[]), "no-such-data", &run);

    // A frame whose size differs from the rest of its sequence (frames of another size than
    // the configuration's are resized, so only a mixed sequence is an error).
    let odd = world.join("val/seq_000/image/000001.png");
    image::RgbImage::from_fn(40, 30, |x, _| image::Rgb([x as u8, 0, 0]))
        .save(&odd)
        .expect("png");
    expect_failure_naming(&train(&world, &run, &[]), "000001.png", &run);
    std::fs::copy(world.join("val/seq_000/image/000000.png"), &odd).expect("restore");

    // An unknown key in the config file names the key.
    let cfg = tmp.path().join("bad.toml");
    std::fs::write(&cfg, "[train]\nbatchsize = 4\n").expect("write");
    expect_failure_naming(
        &train(&world, &run, &["--config", cfg.to_str().unwrap()]),
        "batchsize",
        &run,
    );

    // Settings that leave nothing to train name their key: no step, no epoch, no term that
    // warps a frame (all fourteen weights 0 panicked in burn's autodiff, exit 101).
    expect_failure_naming(
        &train(&world, &run, &["--max-steps", "0"]),
        "train.max_steps",
        &run,
    );
    let cfg = tmp.path().join("no-epochs.toml");
    std::fs::write(&cfg, "[train]\nepochs = 0\nmax_steps = 2\n").expect("write");
    expect_failure_naming(
        &train(&world, &run, &["--config", cfg.to_str().unwrap()]),
        "train.epochs",
        &run,
    );
    // A size no machine has the memory for is refused before anything is allocated: beyond
    // DepthNet's largest side (2^41 passed the multiple-of-32 check, then aborted allocating
    // 3.4e15 bytes), or within it but larger than the machine's memory (16384x16384 with a
    // batch of 2 would take about 2.7 TiB).
    let out = train_sized(&world, &run, "2199023255552x160", &[]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    expect_failure_naming(&out, "at most 16384", &run);
    let out = train_sized(&world, &run, "16384x16384", &[]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    expect_failure_naming(&out, "GiB of memory", &run);
    expect_failure_naming(&out, "data.height x data.width = 16384x16384", &run);
    assert!(!run.exists(), "no run directory is left behind");
    // An unreadable encoder file is refused naming it, before the run directory exists; in
    // a directory that existed, the failed start leaves nothing (no `.lock`).
    let bad = tmp.path().join("bad-encoder.pth");
    std::fs::write(&bad, b"not a checkpoint").expect("write");
    let weights = format!("model.encoder_weights={}", bad.display());
    let out = train(&world, &run, &["--set", &weights]);
    expect_failure_naming(&out, "bad-encoder.pth", &run);
    assert!(!run.exists(), "no run directory is left behind");
    std::fs::create_dir_all(&run).expect("mkdir");
    let out = train(&world, &run, &["--set", &weights]);
    expect_failure_naming(&out, "bad-encoder.pth", &run);
    assert_eq!(
        std::fs::read_dir(&run).expect("ls").count(),
        0,
        "left as it was"
    );
    std::fs::remove_dir(&run).expect("rmdir");
    let zeros: String = cbwloss::losses::LossWeights::KEYS
        .iter()
        .map(|k| format!("{k} = 0.0\n"))
        .collect();
    let cfg = tmp.path().join("zero-weights.toml");
    std::fs::write(&cfg, format!("[loss.weights]\n{zeros}")).expect("write");
    let out = train(&world, &run, &["--config", cfg.to_str().unwrap()]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "a clean refusal: {}",
        stderr(&out)
    );
    expect_failure_naming(&out, "loss.weights", &run);
    assert!(!run.exists(), "no run directory is left behind");

    // A corrupt frame names the file.
    let seq = world.join("train/seq_000");
    std::fs::write(seq.join("image/000002.png"), b"not a png").expect("write");
    expect_failure_naming(&train(&world, &run, &[]), "000002.png", &run);
    // Restored, so that the data check's first problem below is the intrinsics file.
    std::fs::copy(seq.join("image/000001.png"), seq.join("image/000002.png")).expect("restore");

    // A malformed intrinsics file names the file and line.
    std::fs::write(seq.join("cam.txt"), "100 0 50\n0 100 x\n0 0 1\n").expect("write");
    expect_failure_naming(&train(&world, &run, &[]), "cam.txt:2", &run);

    // A dataset without a single snippet.
    let empty = tmp.path().join("empty/train/seq_000");
    std::fs::create_dir_all(empty.join("image")).expect("mkdir");
    std::fs::copy(world.join("val/seq_000/cam.txt"), empty.join("cam.txt")).expect("copy");
    std::fs::copy(
        world.join("val/seq_000/image/000000.png"),
        empty.join("image/000000.png"),
    )
    .expect("copy");
    expect_failure_naming(
        &train(&tmp.path().join("empty"), &run, &[]),
        "no snippet",
        &run,
    );
}

#[test]
fn synth_refuses_to_overwrite_other_data() {
    let tmp = tempfile::tempdir().expect("tempdir");
    std::fs::write(tmp.path().join("precious.txt"), "keep me").expect("write");
    let out = cbw(&[
        "synth",
        "--out",
        tmp.path().to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        "3",
        "--size",
        "64x128",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("refusing"), "{}", stderr(&out));
    assert_eq!(
        std::fs::read_to_string(tmp.path().join("precious.txt")).expect("kept"),
        "keep me"
    );
}

/// A write that fails part way (here a file-size limit of 8 KiB, which the first picture
/// exceeds: the same error path as a full disk) fails naming the file and leaves nothing: no
/// world and no `.world.partial` scratch folder.
#[cfg(target_os = "linux")]
#[test]
fn synth_that_cannot_write_leaves_nothing_behind() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    let out = std::process::Command::new("bash")
        .args([
            "-c",
            // SIGXFSZ ignored: the write then fails with EFBIG instead of killing the process.
            "trap '' XFSZ; ulimit -f 8; exec \"$0\" \"$@\"",
            env!("CARGO_BIN_EXE_cbw"),
            "synth",
            "--out",
            world.to_str().unwrap(),
            "--sequences",
            "1",
            "--frames",
            "3",
            "--size",
            "128x416",
        ])
        .env("RUST_LOG", "warn")
        .output()
        .expect("runs bash");
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(".png") && err.contains("too large"), "{err}");
    let left: Vec<_> = std::fs::read_dir(tmp.path())
        .expect("tmp")
        .map(|e| e.expect("entry").file_name())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
/// The arguments of `cbw demo` / `cbw ablate` (`command`) on the tests' tiny world (one 8-frame
/// 64x128 training sequence) for `steps` steps, then `extra`.
fn tiny_world_run(
    command: &str,
    out: &Path,
    world: &Path,
    steps: usize,
    extra: &[&str],
) -> Vec<String> {
    let mut args: Vec<String> = [command, "--out"].map(String::from).to_vec();
    args.push(out.display().to_string());
    args.push("--world".into());
    args.push(world.display().to_string());
    args.push("--steps".into());
    args.push(steps.to_string());
    for a in ["--size", "64x128", "--sequences", "1", "--frames", "8"] {
        args.push(a.into());
    }
    args.extend(extra.iter().map(|a| a.to_string()));
    args
}

#[test]
fn demo_writes_a_scored_report_and_pictures() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (out, world) = (tmp.path().join("run"), tmp.path().join("world"));
    let args = tiny_world_run(
        "demo",
        &out,
        &world,
        2,
        &["--pictures", "2", "--eval-every", "1"],
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let first = cbw(&args);
    assert!(first.status.success(), "demo failed: {}", stderr(&first));
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    // The verdict opens the report and closes the terminal output.
    let verdict = md.lines().nth(2).unwrap_or_default();
    assert!(
        verdict.starts_with("**Verdict:** depth ") && verdict.contains("mean odometry"),
        "{md}"
    );
    let printed = String::from_utf8_lossy(&first.stdout);
    assert!(
        printed
            .trim_end()
            .lines()
            .last()
            .is_some_and(|l| l.starts_with("Verdict: ")),
        "{printed}"
    );
    for needle in [
        "AbsRel",
        "per-pixel mean of training depths",
        "Moving-object pixels",
        "mean odometry",
    ] {
        assert!(md.contains(needle), "report lacks {needle}:\n{md}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("json"))
            .expect("parses");
    assert_eq!(json["steps"], 2);
    assert!(json["depth"]["all"]["abs_rel"]
        .as_f64()
        .is_some_and(|v| v.is_finite() && v > 0.0));
    assert!(json["ate"]["mean"].as_f64().is_some_and(|v| v.is_finite()));
    // The learning curve: a test point after step 1 (the probe) and at the end (step 2), the
    // last equal to the report's final scores.
    let curve = json["curve"].as_array().expect("curve");
    let steps: Vec<u64> = curve.iter().filter_map(|p| p["step"].as_u64()).collect();
    assert_eq!(steps, [1, 2], "{curve:?}");
    assert_eq!(curve[1]["test"], json["depth"]["all"]);
    assert_eq!(curve[1]["ate"], json["ate"]["mean"]);
    assert!(curve[0]["test"]["abs_rel"]
        .as_f64()
        .is_some_and(|v| v > 0.0));
    assert!(md.contains("## Learning curve"), "{md}");
    for p in [
        "pictures/depth.png",
        "pictures/masks.png",
        "pictures/learning_curve.png",
        "pictures/learning_curve.svg",
        "pictures/loss.png",
        "pictures/loss.svg",
    ] {
        assert!(out.join(p).exists(), "{p}");
    }
    let listed: Vec<&str> = json["pictures"]
        .as_array()
        .expect("pictures")
        .iter()
        .filter_map(|p| p.as_str())
        .collect();
    assert!(
        listed.contains(&"pictures/learning_curve.svg"),
        "{listed:?}"
    );
    // Titled, colour-barred panels: taller than the bare 2 rows of 64-pixel pictures.
    let depth = image::open(out.join("pictures/depth.png")).expect("depth.png");
    assert!(depth.height() > 2 * 64 * 2 + 2 * 40, "{}", depth.height());
    // Running it again reuses the world and the finished run: nothing is generated or trained
    // again, and the report gives the same scores.
    let world_manifest = std::fs::read(world.join("dataset.json")).expect("dataset.json");
    let log_before = std::fs::read(out.join("metrics.jsonl")).expect("metrics.jsonl");
    let again = cbw(&args);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        std::fs::read(world.join("dataset.json")).expect("dataset.json"),
        world_manifest
    );
    let log_after = std::fs::read(out.join("metrics.jsonl")).expect("metrics.jsonl");
    let train_lines = |log: &[u8]| {
        String::from_utf8_lossy(log)
            .lines()
            .filter(|l| l.contains("\"kind\":\"train\""))
            .count()
    };
    assert_eq!(
        train_lines(&log_after),
        train_lines(&log_before),
        "no step trained again"
    );
    let again_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("json"))
            .expect("parses");
    assert_eq!(again_json["depth"], json["depth"]);
    assert_eq!(again_json["ate"], json["ate"]);
}

#[test]
fn demo_layers_its_recipe_then_the_flags_then_set() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (out, world) = (tmp.path().join("run"), tmp.path().join("world"));
    let args = tiny_world_run(
        "demo",
        &out,
        &world,
        1,
        &[
            "--recipe",
            "long-run",
            "--set",
            "model.pose_net=resnet18",
            "--set",
            "train.weight_decay=0.02",
        ],
    );
    let o = cbw(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "demo failed: {}", stderr(&o));
    let config = cbwloss::config::Config::from_run_dir(&out).expect("config.toml");
    // `--set` reaches any key, after the flags.
    assert_eq!(
        config.model.pose_net,
        cbwloss::models::PoseNetKind::Resnet18
    );
    assert_eq!(config.train.weight_decay, 0.02);
    // The recipe's keys, over the demo's budget (which long-run extends), under the flags.
    assert_eq!(config.loss.automask.and_then(|a| a.until), Some(3000));
    assert!(config.loss.min_reprojection);
    assert_eq!(config.train.learning_rate, 5e-4);
    assert_eq!(config.train.weight_average, 0.99);
    assert_eq!(config.train.max_steps, Some(1));
    assert_eq!((config.data.height, config.data.width), (64, 128));
    let bad = cbw(&["demo", "--set", "train.weight_decy=1"]);
    assert!(
        !bad.status.success() && stderr(&bad).contains("weight_decy"),
        "{}",
        stderr(&bad)
    );
    let bad = cbw(&["demo", "--set", "model.pose_net=pn9"]);
    assert!(
        !bad.status.success() && stderr(&bad).contains("pn9"),
        "{}",
        stderr(&bad)
    );
}

#[test]
fn ablate_prints_a_side_by_side_table() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (out, world) = (tmp.path().join("abl"), tmp.path().join("world"));
    let args = tiny_world_run("ablate", &out, &world, 1, &["--presets", "baseline,full"]);
    let o = cbw(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "ablate failed: {}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("| Baseline |") && table.contains("| full CbwLoss"),
        "{table}"
    );
    assert!(
        out.join("ablation.md").exists()
            && out.join("baseline/report.md").exists()
            && out.join("full/report.md").exists()
    );
    let bad = cbw(&["ablate", "--presets", "baseline,nonsense"]);
    assert!(!bad.status.success() && stderr(&bad).contains("nonsense"));
}

/// A float32 `.npy` written by hand (independently of the library's writer).
fn write_npy(path: &Path, shape: &[usize], data: &[f32]) {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}{}), }}",
        dims.join(", "),
        if shape.len() == 1 { "," } else { "" }
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).expect("write npy");
}

#[test]
fn eval_depth_scores_npy_predictions_and_rejects_bad_input() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let gt_dir = tmp.path().join("gt");
    std::fs::create_dir_all(&gt_dir).unwrap();
    let gt: Vec<f32> = (0..24).map(|i| 2.0 + i as f32).collect();
    write_npy(&gt_dir.join("000000.npy"), &[4, 6], &gt);
    write_npy(&gt_dir.join("000001.npy"), &[4, 6], &gt);
    // A constant factor is removed by per-image median scaling: 3 x gt scores exactly.
    let pred: Vec<f32> = gt.iter().chain(&gt).map(|g| 3.0 * g).collect();
    let preds = tmp.path().join("pred.npy");
    write_npy(&preds, &[2, 4, 6], &pred);
    let json = tmp.path().join("scores.json");
    let out = cbw(&[
        "eval",
        "depth",
        "--pred",
        preds.to_str().unwrap(),
        "--gt",
        gt_dir.to_str().unwrap(),
        "--protocol",
        "synthetic",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("| all pixels | 0.0000 |"),
        "3 x gt, median-scaled, is exact:\n{text}"
    );
    assert!(text.contains("Scaling ratios | med: 0.333"), "{text}");
    assert!(json.exists());
    // Three predictions for two ground-truth maps.
    let three: Vec<f32> = pred.iter().chain(&gt).copied().collect();
    write_npy(&preds, &[3, 4, 6], &three);
    let out = cbw(&[
        "eval",
        "depth",
        "--pred",
        preds.to_str().unwrap(),
        "--gt",
        gt_dir.to_str().unwrap(),
        "--protocol",
        "eigen",
    ]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("pred.npy") && e.contains("3 predictions") && e.contains("gt"),
        "{e}"
    );
    // A NaN names the prediction and pixel.
    let mut bad = pred.clone();
    bad[24 + 5] = f32::NAN;
    write_npy(&preds, &[2, 4, 6], &bad);
    let out = cbw(&[
        "eval",
        "depth",
        "--pred",
        preds.to_str().unwrap(),
        "--gt",
        gt_dir.to_str().unwrap(),
        "--protocol",
        "synthetic",
    ]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("prediction 1, pixel 5") && e.contains("NaN"),
        "{e}"
    );
    // Missing --protocol is explained.
    let out = cbw(&[
        "eval",
        "depth",
        "--pred",
        preds.to_str().unwrap(),
        "--gt",
        gt_dir.to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("--protocol"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn eval_pose_scores_trajectory_files_in_both_formats() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let gt = tmp.path().join("gt.txt");
    let pred = tmp.path().join("pred_tum.txt");
    let mut kitti = String::new();
    let mut tum = String::new();
    for i in 0..150 {
        let z = i as f64 * 1.0;
        let x = (i as f64 * 0.05).sin();
        kitti.push_str(&format!("1 0 0 {x} 0 1 0 0 0 0 1 {z}\n"));
        // Half scale, slight drift: Sim(3) alignment removes the scale.
        tum.push_str(&format!(
            "{:.1} {} 0 {} 0 0 0 1\n",
            i as f64 * 0.1,
            0.5 * x,
            0.5 * z * 1.001
        ));
    }
    std::fs::write(&gt, kitti).unwrap();
    std::fs::write(&pred, tum).unwrap();
    let plot = tmp.path().join("plot.png");
    let json = tmp.path().join("pose.json");
    let out = cbw(&[
        "eval",
        "pose",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("KITTI t_err (%)") && text.contains("scale 1.99"),
        "{text}"
    );
    assert!(plot.exists() && json.exists());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(report["trajectory"]["ate"]["rmse"].as_f64().unwrap() < 0.1);
    // The ground truth's own mean odometry is reported beside it: this path weaves (x = sin),
    // so a constant step misses it, by more than the scaled-down prediction does.
    assert!(text.contains("the same for mean odometry"), "{text}");
    let reference = report["mean_odometry_snippet_ate"]["mean"]
        .as_f64()
        .unwrap();
    let model = report["snippet_ate"]["mean"].as_f64().unwrap();
    assert!(
        reference > model,
        "mean odometry {reference}, prediction {model}"
    );
    // A malformed line names the file and line.
    std::fs::write(&pred, "0.0 0 0 0 0 0 0 1\n0.1 0 0 oops 0 0 0 1\n").unwrap();
    let out = cbw(&[
        "eval",
        "pose",
        "--gt",
        gt.to_str().unwrap(),
        "--pred",
        pred.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains("pred_tum.txt:2") && e.contains("oops"), "{e}");
}

#[test]
fn export_gt_writes_one_map_per_split_line_and_names_missing_scans() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let raw = tmp.path().join("raw");
    kitti_raw(&raw, None);
    let split = tmp.path().join("test_files.txt");
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n",
    )
    .unwrap();
    let out_dir = tmp.path().join("gt");
    let out = cbw(&[
        "eval",
        "export-gt",
        "--raw",
        raw.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let bytes = std::fs::read(out_dir.join("000000.npy")).expect("one map");
    assert!(String::from_utf8_lossy(&bytes[..80]).contains("'shape': (6, 10)"));
    // The scan's two points, 5 m and 7 m ahead, and nothing else: monodepth2's projection
    // (pixel = round(K p / z) - 1). (5, 0, 0) -> camera (0, 0, 5) -> (4.5, 3.5) -> (3, 3)
    // (NumPy rounds half to even); (7, -0.2, 0.1) -> (0.2, -0.1, 7) -> (4.79, 3.36) -> (4, 2).
    let map = read_f32_npy(&out_dir.join("000000.npy"));
    let valid: Vec<(usize, usize, f32)> = map
        .iter()
        .enumerate()
        .filter(|(_, &d)| d > 0.0)
        .map(|(i, &d)| (i / 10, i % 10, d))
        .collect();
    assert_eq!(valid, [(2, 4, 7.0), (3, 3, 5.0)], "{map:?}");
    // A split line whose scan is missing: named, and nothing is written.
    std::fs::write(
        &split,
        "2011_09_26/2011_09_26_drive_0002_sync 0000000070 l\n",
    )
    .unwrap();
    let out_dir2 = tmp.path().join("gt2");
    let out = cbw(&[
        "eval",
        "export-gt",
        "--raw",
        raw.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--out",
        out_dir2.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(e.contains("line 1") && e.contains("0000000070.bin"), "{e}");
    assert!(!out_dir2.exists());
}

/// A one-frame KITTI raw layout (calibration of a 6x10 camera whose velodyne frame maps to
/// camera coordinates as (-y, -z, x), one scan with a point 5 m ahead, and optionally a frame).
fn kitti_raw(raw: &Path, frame: Option<&Path>) {
    let date = raw.join("2011_09_26");
    let drive = date.join("2011_09_26_drive_0002_sync");
    std::fs::create_dir_all(drive.join("velodyne_points/data")).unwrap();
    std::fs::write(
        date.join("calib_cam_to_cam.txt"),
        "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 10 6\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 10 0 4.5 0 0 10 3.5 0 0 0 1 0\n",
    )
    .unwrap();
    std::fs::write(
        date.join("calib_velo_to_cam.txt"),
        "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n",
    )
    .unwrap();
    let points: Vec<u8> = [[5.0f32, 0.0, 0.0, 1.0], [7.0, -0.2, 0.1, 1.0]]
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    std::fs::write(drive.join("velodyne_points/data/0000000069.bin"), &points).unwrap();
    if let Some(f) = frame {
        std::fs::create_dir_all(drive.join("image_02/data")).unwrap();
        std::fs::copy(f, drive.join("image_02/data/0000000069.png")).unwrap();
    }
}

/// `cbw infer` on a checkpoint: every output exists at the input's size, 16-bit depth
/// round-trips, the PLY is well-formed, trajectories parse in both formats; odd inputs work or
/// fail naming the file.
fn infer_on_odd_inputs(tmp: &Path, run: &Path, world: &Path) {
    let inputs = tmp.join("inputs");
    std::fs::create_dir_all(&inputs).unwrap();
    let gray =
        image::GrayImage::from_fn(40, 30, |x, y| image::Luma([((x * 7 + y * 3) % 255) as u8]));
    gray.save(inputs.join("gray.png")).unwrap();
    let rgba = image::RgbaImage::from_fn(50, 20, |x, y| {
        image::Rgba([x as u8 * 5, y as u8 * 9, 100, 200])
    });
    rgba.save(inputs.join("rgba.png")).unwrap();
    let rgb = image::RgbImage::from_fn(1242, 375, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, 60])
    });
    rgb.save(inputs.join("kitti.jpg")).unwrap();
    let tiny = image::RgbImage::from_fn(32, 32, |x, y| image::Rgb([x as u8 * 8, y as u8 * 8, 0]));
    tiny.save(inputs.join("tiny.png")).unwrap();
    let out = tmp.join("depth_out");
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        inputs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--outputs",
        "png,depth16,npy",
    ]);
    assert!(o.status.success(), "infer depth failed: {}", stderr(&o));
    for (stem, w, h) in [
        ("gray", 40, 30),
        ("rgba", 50, 20),
        ("kitti", 1242, 375),
        ("tiny", 32, 32),
    ] {
        let colour = image::open(out.join(format!("{stem}.png"))).expect("colour png");
        assert_eq!((colour.width(), colour.height()), (w, h), "{stem}");
        let d16 = image::open(out.join(format!("{stem}_depth16.png")))
            .expect("16-bit png")
            .to_luma16();
        assert_eq!((d16.width(), d16.height()), (w, h), "{stem}");
        let values = read_f32_npy(&out.join(format!("{stem}.npy")));
        assert_eq!(values.len(), (w * h) as usize);
        for (v, p) in values.iter().zip(d16.as_raw()) {
            assert!(
                (*p as f32 / 256.0 - v).abs() <= 1.0 / 256.0,
                "{stem}: {p} vs {v}"
            );
        }
    }
    // Metric depth from the camera height (the world's camera is 1.65 m above the road): the
    // network's depth times one factor per image, and that factor proportional to the height.
    let depth_with = |name: &str, extra: &[&str]| -> Vec<f32> {
        let out = tmp.join(name);
        let frame = world.join("test/seq_000/image/000000.png");
        let mut args = vec![
            "infer",
            "depth",
            "--checkpoint",
            run.to_str().unwrap(),
            frame.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--outputs",
            "npy",
        ];
        args.extend_from_slice(extra);
        let o = cbw(&args);
        assert!(
            o.status.success(),
            "infer depth {extra:?} failed: {}",
            stderr(&o)
        );
        read_f32_npy(&out.join("000000.npy"))
    };
    let cam_txt = world.join("test/seq_000/cam.txt");
    let cam_txt = cam_txt.to_str().unwrap();
    let relative = depth_with("relative", &[]);
    let metric = depth_with(
        "metric",
        &["--camera-height", "1.65", "--intrinsics", cam_txt],
    );
    let doubled = depth_with(
        "doubled",
        &["--camera-height", "3.3", "--intrinsics", cam_txt],
    );
    let ratios: Vec<f64> = metric
        .iter()
        .zip(&relative)
        .map(|(m, r)| *m as f64 / *r as f64)
        .collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &r| (a.min(r), b.max(r)));
    assert!(
        lo > 0.0 && (hi - lo) / lo < 1e-5,
        "one factor: {lo} .. {hi}"
    );
    for (d, m) in doubled.iter().zip(&metric) {
        assert!((*d as f64 / *m as f64 - 2.0).abs() < 1e-5, "{d} vs 2 x {m}");
    }
    // A point cloud from a world frame and its intrinsics.
    let ply = tmp.join("cloud.ply");
    let frame = world.join("test/seq_000/image/000000.png");
    let cam = world.join("test/seq_000/cam.txt");
    let cloud = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "infer",
            "cloud",
            "--checkpoint",
            run.to_str().unwrap(),
            frame.to_str().unwrap(),
            "--intrinsics",
            cam.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        cbw(&args)
    };
    let o = cloud(&ply, &[]);
    assert!(o.status.success(), "infer cloud failed: {}", stderr(&o));
    let bytes = std::fs::read(&ply).unwrap();
    let end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("header")
        + 11;
    let header = String::from_utf8_lossy(&bytes[..end]);
    assert!(
        header.starts_with("ply\nformat binary_little_endian 1.0"),
        "{header}"
    );
    assert!(
        header.contains(&format!("element vertex {}", 64 * 128)),
        "{header}"
    );
    assert_eq!(bytes.len() - end, 64 * 128 * 15);
    // A stride of 0 keeps no pixel: refused by the parser (exit 2), nothing written.
    let none = tmp.join("none.ply");
    let o = cloud(&none, &["--stride", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--stride"), "{}", stderr(&o));
    assert!(!none.exists());
    // A scale that puts every depth beyond the 16-bit PNG's 256 m is refused, naming the
    // input and the way out, rather than writing an all-zero map.
    let far = tmp.join("far");
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        frame.to_str().unwrap(),
        "--out",
        far.to_str().unwrap(),
        "--outputs",
        "depth16",
        "--scale",
        "1e30",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("000000.png") && e.contains("--outputs npy"),
        "{e}"
    );
    assert!(!far.join("000000_depth16.png").exists());
    // Odometry for a frame folder, in both formats, which parse and agree.
    let traj = tmp.join("traj");
    let o = cbw(&[
        "infer",
        "pose",
        "--checkpoint",
        run.to_str().unwrap(),
        "--frames",
        world.join("test/seq_000/image").to_str().unwrap(),
        "--out",
        traj.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "infer pose failed: {}", stderr(&o));
    assert!(traj.join("trajectory.png").exists());
    let o = cbw(&[
        "eval",
        "pose",
        "--gt",
        traj.join("trajectory_kitti.txt").to_str().unwrap(),
        "--pred",
        traj.join("trajectory_tum.txt").to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "trajectories must parse: {}",
        stderr(&o)
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("Pose over 5 frames"));
    // The paper's figures for one snippet.
    let fig = tmp.join("explain");
    let o = cbw(&[
        "explain",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        world.join("test/seq_000").to_str().unwrap(),
        "--frame",
        "2",
        "--out",
        fig.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "explain failed: {}", stderr(&o));
    for name in [
        "composite",
        "flow_forward",
        "flow_backward",
        "flow_backward_synthesized",
        "occlusion_forward",
        "adaptive_weights",
        "features_pca",
        "abs_rel_error",
    ] {
        let p =
            image::open(fig.join(format!("{name}.png"))).unwrap_or_else(|e| panic!("{name}: {e}"));
        if name != "composite" {
            // The panels are data: unlabelled, at the network's size.
            assert_eq!((p.width(), p.height()), (128, 64), "{name}");
        } else {
            // The composite is labelled: 3 panels a row, scaled up, titles and colour bars.
            assert!(p.width() >= 3 * 256, "{}", p.width());
        }
    }
    let o = cbw(&[
        "explain",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        world.join("test/seq_000").to_str().unwrap(),
        "--frame",
        "0",
        "--out",
        fig.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("frame 0"),
        "{}",
        stderr(&o)
    );
    // A missing checkpoint and an unreadable image are named.
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        tmp.join("nope").to_str().unwrap(),
        frame.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("nope"),
        "{}",
        stderr(&o)
    );
    // A video needs ffmpeg: without it the message says so; with it, a fake video fails by name.
    let video = tmp.join("clip.mp4");
    std::fs::write(&video, b"not a video").unwrap();
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        video.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("clip.mp4"),
        "{}",
        stderr(&o)
    );
    let broken = inputs.join("broken.png");
    std::fs::write(&broken, b"not a png").unwrap();
    let o = cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        broken.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("broken.png"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn data_check_lists_every_problem_with_its_file_and_fails() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    synth(&world, "5");
    let check = || {
        cbw(&[
            "data",
            "check",
            "--data",
            world.to_str().unwrap(),
            "--dataset",
            "synthetic",
        ])
    };
    let clean = check();
    assert!(clean.status.success(), "{}", stderr(&clean));
    let text = String::from_utf8_lossy(&clean.stdout);
    assert!(
        text.contains("no problems") && text.contains("3 sequences"),
        "{text}"
    );

    // Problems in three sequences at once: a corrupt frame, a missing frame, a malformed
    // cam.txt line.
    let seq = world.join("train/seq_000");
    std::fs::write(seq.join("image/000001.png"), b"not a png").expect("corrupt");
    std::fs::remove_file(world.join("val/seq_000/image/000002.png")).expect("rm");
    std::fs::write(
        world.join("test/seq_000/cam.txt"),
        "100 0 50\n0 100 x\n0 0 1\n",
    )
    .expect("cam");
    let out = check();
    assert!(!out.status.success(), "problems give a non-zero exit");
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "train/seq_000/image/000001.png: cannot read image",
        "val/seq_000/image/000002.png: missing frame",
        "test/seq_000/cam.txt:2:",
        // The missing frame also leaves the pose file one line too long.
        "val/seq_000/poses.txt: 5 poses for 4 frames",
        "4 problems",
    ] {
        assert!(text.contains(needle), "`{needle}` in:\n{text}");
    }
    // An unknown layout is refused by clap with the choices.
    let bad = cbw(&["data", "check", "--data", ".", "--dataset", "kitti"]);
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("kitti-raw"), "{}", stderr(&bad));
    // A video is checked as training would read it: without ffmpeg the problem says that
    // ffmpeg is needed (as `cbw infer depth` does), with it the fake video fails by name.
    let video = tmp.path().join("dashcam.mp4");
    std::fs::write(&video, b"not a video").expect("video");
    let out = cbw(&[
        "data",
        "check",
        "--data",
        video.to_str().unwrap(),
        "--dataset",
        "folder",
    ]);
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("dashcam.mp4") && text.contains("ffmpeg"),
        "{text}"
    );
    assert!(!text.contains("no frames in the folder"), "{text}");
}

#[test]
fn train_reads_a_folder_of_frames_with_normalised_intrinsics() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    synth(&world, "5");
    // A user's clip: bare frames (of another size than the training size) + intrinsics.json.
    let clip = tmp.path().join("clip");
    std::fs::create_dir_all(&clip).expect("mkdir");
    for i in 0..5 {
        let f = format!("{i:06}.png");
        let img = image::open(world.join("train/seq_000/image").join(&f)).expect("frame");
        img.resize_exact(150, 70, image::imageops::FilterType::Triangle)
            .save(clip.join(&f))
            .expect("save");
    }
    std::fs::write(
        clip.join("intrinsics.json"),
        r#"{"K": [[0.58, 0, 0.5, 0], [0, 1.92, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#,
    )
    .expect("json");
    let run = tmp.path().join("run");
    let out = train(
        &clip,
        &run,
        &[
            "--dataset",
            "folder",
            "--max-steps",
            "1",
            "--preset",
            "baseline",
            // The five frames of the tiny world barely differ: keep them all.
            "--set",
            "data.static_threshold=0",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let cfg = cbwloss::config::Config::from_run_dir(&run).expect("config");
    assert_eq!(
        cfg.data.dataset,
        cbwloss::data::datasets::DatasetKind::Folder
    );
    // Real data trains with the real-video recipe by default, under the flags (--preset).
    assert!(
        cfg.loss.automask.is_some_and(|a| a.dsc),
        "real-video recipe"
    );
    assert_eq!(cfg.data.motion_stride, 0.07);
    assert_eq!(cfg.loss.preset, cbwloss::losses::Preset::Baseline);
    let log = std::fs::read_to_string(run.join("metrics.jsonl")).expect("log");
    assert!(log.contains("\"data_ms\""), "{log}");
    // `--recipe paper` trains the paper's loss on the same frames.
    let paper = tmp.path().join("paper");
    let out = train(
        &clip,
        &paper,
        &[
            "--dataset",
            "folder",
            "--max-steps",
            "1",
            "--recipe",
            "paper",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let cfg = cbwloss::config::Config::from_run_dir(&paper).expect("config");
    assert!(cfg.loss.automask.is_none() && cfg.data.motion_stride == 0.0);
    // An unknown recipe is refused with the names.
    let out = train(
        &clip,
        &tmp.path().join("x"),
        &["--dataset", "folder", "--recipe", "fast"],
    );
    assert!(
        !out.status.success() && stderr(&out).contains("real-video"),
        "{}",
        stderr(&out)
    );
    assert!(!tmp.path().join("x").exists(), "nothing written");
}

#[test]
fn bench_kernels_times_each_fused_loss_kernel_at_the_steps_shapes() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("kernels.json");
    let out = cbw(&[
        "bench",
        "--kernels",
        "--size",
        "16x40",
        "--batch-size",
        "3",
        "--warmup",
        "0",
        "--iterations",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "bench --kernels failed: {}",
        stderr(&out)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("fused loss kernels at 16x40, batch 3"),
        "{stdout}"
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = rows.as_array().expect("an array of kernel rows");
    let shapes: Vec<(String, Vec<u64>)> = rows
        .iter()
        .map(|r| {
            let shape = r["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap());
            (r["kernel"].as_str().unwrap().to_string(), shape.collect())
        })
        .collect();
    let want: Vec<(String, Vec<u64>)> = [
        ("cbw_photometric_error", [3, 3, 16, 40]),
        ("cbw_bilinear_sample", [3, 3, 16, 40]),
        ("cbw_bilinear_sample", [3, 2, 16, 40]),
        ("cbw_bilinear_sample", [3, 1, 16, 40]),
        ("cbw_bilinear_sample", [3, 64, 8, 20]),
        ("cbw_feature_error", [3, 64, 8, 20]),
        ("cbw_edge_aware_smoothness", [3, 1, 16, 40]),
        ("cbw_edge_aware_smoothness", [3, 64, 8, 20]),
        ("cbw_warp_pixels", [3, 1, 16, 40]),
        ("cbw_warp_flow", [3, 1, 16, 40]),
        ("cbw_warp_depth", [3, 1, 16, 40]),
    ]
    .into_iter()
    .map(|(k, s)| (k.to_string(), s.to_vec()))
    .collect();
    assert_eq!(shapes, want);
    for r in rows {
        for phase in ["forward", "backward"] {
            let t = &r[phase];
            let (min, med) = (
                t["min_ms"].as_f64().unwrap(),
                t["median_ms"].as_f64().unwrap(),
            );
            assert!(min > 0.0 && min <= med, "{phase} timing of {r}");
        }
    }
    // Not with the step's own options.
    let out = cbw(&["bench", "--kernels", "--no-fused"]);
    assert!(
        !out.status.success(),
        "--kernels with --no-fused must be refused"
    );
}

#[test]
fn bench_inference_only_times_depthnet_inference_without_a_step() {
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("inference.json");
    let out = cbw(&[
        "bench",
        "--inference-only",
        "--size",
        "64x160",
        "--warmup",
        "0",
        "--inference-iterations",
        "3",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "bench --inference-only failed: {}",
        stderr(&out)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("64x160, DepthNet resnet18: inference")
            && stdout.contains("no training step before"),
        "{stdout}"
    );
    // No training step ran: no step timing (its phases) is reported.
    assert!(
        !stdout.contains("forward") && !stdout.contains("Cinv"),
        "{stdout}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Three timed runs after at least one warm-up, whatever --warmup says.
    assert_eq!(r["iterations"], 3, "{r}");
    assert_eq!(r["warmup"], 1, "{r}");
    let t = &r["depth_inference"];
    let (min, med, max) = (
        t["min_ms"].as_f64().unwrap(),
        t["median_ms"].as_f64().unwrap(),
        t["max_ms"].as_f64().unwrap(),
    );
    assert!(0.0 < min && min <= med && med <= max, "{t}");
    assert_eq!(r["config"]["data"]["height"], 64, "{r}");
    // Zero timed runs is refused with a message, and so is mixing it with --kernels.
    let out = cbw(&[
        "bench",
        "--inference-only",
        "--size",
        "64x160",
        "--inference-iterations",
        "0",
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("at least one timed inference"),
        "{}",
        stderr(&out)
    );
    let out = cbw(&["bench", "--inference-only", "--kernels"]);
    assert!(
        !out.status.success(),
        "--inference-only with --kernels must be refused"
    );
}

#[test]
fn bench_profiles_the_step_op_by_op() {
    let tmp = tempfile::tempdir().unwrap();
    let md = tmp.path().join("ops.md");
    let json = tmp.path().join("bench.json");
    let out = cbw(&[
        "bench",
        "--size",
        "64x160",
        "--batch-size",
        "1",
        "--inverse-pose",
        "computed",
        "--warmup",
        "0",
        "--iterations",
        "1",
        "--inference-iterations",
        "2",
        "--json",
        json.to_str().unwrap(),
        "--profile-ops",
        md.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "bench failed: {}", stderr(&out));
    let text = std::fs::read_to_string(&md).unwrap();
    // Every phase and the kinds of work (the rows by shape are checked in the JSON below: which
    // of them make the Markdown's top rows depends on timing).
    for needle in [
        "| forward |",
        "| backward |",
        "| optimizer |",
        "| inference |",
        "convolution weight gradient",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("op profile written to"), "{stdout}");
    // The rows as JSON next to it, and the timing JSON.
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("ops.json")).unwrap())
            .unwrap();
    let rows = rows["rows"].as_array().expect("rows");
    // The convolutions by shape (the encoder's first layer).
    assert!(
        rows.iter().any(|r| r["phase"] == "forward"
            && r["op"] == "conv2d"
            && r["shape"] == "[3, 3, 64, 160] w[64, 3, 7, 7]"),
        "no row of the first convolution"
    );
    // The fused kernels are named in both passes, not lumped into the time outside the ops.
    for phase in ["forward", "backward"] {
        for op in [
            "cbw_photometric_error",
            "cbw_bilinear_sample",
            "cbw_reflection_pad",
            "cbw_batch_norm_relu",
            "cbw_upsample_cat_pad",
        ] {
            assert!(
                rows.iter().any(|r| r["phase"] == phase && r["op"] == op),
                "no {phase} row of {op}"
            );
        }
    }
    // And at inference, the layers of the compiled network (batch norms folded, activations
    // fused): Winograd 3x3 layers, im2col ones (the stem), the direct head, the pooling.
    for op in [
        "cbw_conv_winograd",
        "cbw_conv_im2col",
        "cbw_conv_direct",
        "cbw_max_pool",
    ] {
        assert!(
            rows.iter()
                .any(|r| r["phase"] == "inference" && r["op"] == op),
            "no inference row of {op}"
        );
    }
    assert!(text.contains("cbw's fused kernels"), "{text}");
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The peak resident memory of a step (Linux), never below what was resident before it.
    if cfg!(target_os = "linux") {
        let m = &timing[0]["memory"];
        let (before, peak) = (m["before_mib"].as_f64(), m["peak_mib"].as_f64());
        assert!(
            matches!((before, peak), (Some(b), Some(p)) if b > 10.0 && p >= b),
            "memory {m}"
        );
        assert!(stdout.contains("MiB at the peak of a step"), "{stdout}");
        // CPU time over wall time: more than nothing, at most every core the machine has.
        let cpu = timing[0]["cpu_percent"].as_f64().unwrap_or(-1.0);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
        assert!(
            cpu > 1.0 && cpu <= 100.0 * cores + 5.0,
            "cpu {cpu} % on {cores} cores"
        );
    }
    // CUDA is refused up front.
    let out = cbw(&[
        "bench",
        "--device",
        "cuda",
        "--profile-ops",
        md.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
}

#[test]
fn recipes_lists_the_shipped_recipes_and_shows_one() {
    let out = cbw(&["recipes"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("paper") && text.contains("real-video"),
        "{text}"
    );
    let out = cbw(&["recipes", "--show", "real-video"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("[loss.automask]") && text.contains("motion_stride"),
        "{text}"
    );
    let out = cbw(&["recipes", "--show", "fast"]);
    assert!(!out.status.success() && stderr(&out).contains("real-video"));
}

#[test]
fn training_commands_list_about_twenty_flags_and_reach_the_rest_by_key() {
    for command in ["train", "demo", "ablate"] {
        let out = cbw(&[command, "--help"]);
        assert!(out.status.success(), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout);
        let flags: Vec<&str> = text
            .lines()
            .map(str::trim_start)
            .filter(|l| l.starts_with("--") || l.starts_with("-h"))
            .collect();
        assert!(
            flags.len() <= 22,
            "{command}: {} flags\n{}",
            flags.len(),
            flags.join("\n")
        );
        for shared in ["--recipe", "--config", "--set", "--seed", "--max-steps"] {
            assert!(
                flags.iter().any(|f| f.starts_with(shared)),
                "{command} lacks {shared}"
            );
        }
    }
}
