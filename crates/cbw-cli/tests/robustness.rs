//! Nothing lost, nothing silently wrong: the real `cbw` binary killed inside checkpoint writes
//! and at random moments, two processes on one run, tampered and mismatched checkpoints, runs
//! that never reached a checkpoint, and Ctrl-C. Every case resumes to the losses of an
//! uninterrupted run or fails with a message naming the file, never with a panic.
//!
//! Single-threaded runs (RAYON_NUM_THREADS=1): CPU training is then deterministic whatever else
//! the machine does, so interrupted and uninterrupted runs are compared step by step.

use std::{
    path::{Path, PathBuf},
    process::{Command, Output, Stdio},
    time::{Duration, Instant},
};

mod kit;
use kit::stderr;

fn cbw_cmd(args: &[&str]) -> Command {
    let mut c = kit::command(args);
    c.env("RAYON_NUM_THREADS", "1").env_remove("CBW_FAULT");
    c
}

fn cbw(args: &[&str]) -> Output {
    cbw_cmd(args).output().expect("runs cbw")
}

/// A one-sequence world of 5 frames at 64x128: 3 snippets, one batch of 2 per epoch.
fn world(tmp: &Path) -> PathBuf {
    let dir = tmp.join("world");
    let o = cbw(&[
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        "5",
        "--size",
        "64x128",
    ]);
    assert!(o.status.success(), "synth: {}", stderr(&o));
    dir
}

/// `cbw train` arguments for a fresh run of `steps` steps, a checkpoint after every step.
fn train_args(world: &Path, run: &Path, steps: usize) -> Vec<String> {
    [
        "train",
        "--data",
        world.to_str().unwrap(),
        "--run-dir",
        run.to_str().unwrap(),
        "--size",
        "64x128",
        "--max-steps",
        &steps.to_string(),
        "--set",
        "train.checkpoint_every=1",
    ]
    .map(String::from)
    .to_vec()
}

fn resume_args(run: &Path) -> Vec<String> {
    ["train", "--resume", "--run-dir", run.to_str().unwrap()]
        .map(String::from)
        .to_vec()
}

fn run_args(args: &[String], fault: Option<&str>) -> Output {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut c = cbw_cmd(&a);
    if let Some(f) = fault {
        c.env("CBW_FAULT", f);
    }
    c.output().expect("runs cbw")
}

/// The training loss of every step in the run's metrics log, in step order (each step once).
fn losses(run: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(run.join("metrics.jsonl")).expect("metrics.jsonl");
    let mut out: Vec<(u64, f64)> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["kind"] == "train")
        .map(|v| (v["step"].as_u64().unwrap(), v["total"].as_f64().unwrap()))
        .collect();
    out.sort_by_key(|p| p.0);
    out
}

fn assert_same_losses(reference: &[(u64, f64)], got: &[(u64, f64)], what: &str) {
    let steps: Vec<u64> = got.iter().map(|p| p.0).collect();
    let want: Vec<u64> = reference.iter().map(|p| p.0).collect();
    assert_eq!(steps, want, "{what}: every step logged exactly once");
    // Bit for bit (the metrics log writes each loss with all its digits).
    for ((s, a), (_, b)) in reference.iter().zip(got) {
        assert_eq!(
            a.to_bits(),
            b.to_bits(),
            "{what}: step {s}: uninterrupted {a} vs {b}"
        );
    }
}

/// The checkpoint `latest` names exists and is complete.
fn assert_latest_is_complete(run: &Path, what: &str) {
    let root = run.join("checkpoints");
    if let Ok(name) = std::fs::read_to_string(root.join("latest")) {
        let dir = root.join(name.trim());
        for f in ["model.mpk", "optimizer.mpk", "state.json", "manifest.json"] {
            assert!(
                dir.join(f).exists(),
                "{what}: latest names {} without {f}",
                dir.display()
            );
        }
    }
}

/// Continues a run until it finishes: `--resume` when it has a checkpoint, otherwise the fresh
/// command again (a run that never reached its first checkpoint starts over).
fn finish(fresh: &[String], run: &Path) {
    let has_checkpoint = run.join("checkpoints/latest").exists();
    let args = if has_checkpoint {
        resume_args(run)
    } else {
        fresh.to_vec()
    };
    let o = run_args(&args, None);
    assert!(o.status.success(), "continuing {:?}: {}", args, stderr(&o));
}

#[test]
fn a_crash_inside_any_checkpoint_write_resumes_to_the_uninterrupted_losses() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let steps = 4;
    let reference_run = tmp.path().join("reference");
    let o = run_args(&train_args(&world, &reference_run, steps), None);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = losses(&reference_run);
    assert_eq!(reference.len(), steps);
    for (i, stage) in ["files", "before-rename", "before-latest", "before-prune"]
        .iter()
        .enumerate()
    {
        for step in [1, 2] {
            let run = tmp.path().join(format!("crash-{i}-{step}"));
            let fresh = train_args(&world, &run, steps);
            let crashed = run_args(&fresh, Some(&format!("checkpoint:{stage}:{step}")));
            assert!(
                !crashed.status.success(),
                "{stage}:{step}: the fault must stop the process"
            );
            assert_latest_is_complete(&run, stage);
            finish(&fresh, &run);
            assert_same_losses(
                &reference,
                &losses(&run),
                &format!("{stage} at step {step}"),
            );
            let leftovers: Vec<_> = std::fs::read_dir(run.join("checkpoints"))
                .expect("checkpoints")
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp-"))
                .collect();
            assert!(leftovers.is_empty(), "{stage}: stale temporaries left");
        }
    }
}

#[test]
fn kill_9_at_any_moment_loses_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let steps = 6;
    let reference_run = tmp.path().join("reference");
    let t0 = Instant::now();
    let o = run_args(&train_args(&world, &reference_run, steps), None);
    assert!(o.status.success(), "{}", stderr(&o));
    let full = t0.elapsed();
    let reference = losses(&reference_run);
    // Kills spread over the run's duration (start-up, steps, checkpoint writes), each followed
    // by a resume; the property holds wherever each one lands.
    for (i, frac) in [0.35, 0.55, 0.75, 0.9].iter().enumerate() {
        let run = tmp.path().join(format!("killed-{i}"));
        let fresh = train_args(&world, &run, steps);
        let a: Vec<&str> = fresh.iter().map(String::as_str).collect();
        let mut child = cbw_cmd(&a)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawns");
        std::thread::sleep(full.mul_f64(*frac));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        assert_latest_is_complete(&run, "after kill -9");
        finish(&fresh, &run);
        assert_same_losses(&reference, &losses(&run), &format!("kill at {frac}"));
    }
}

#[test]
fn a_second_process_on_a_run_in_use_is_refused_naming_the_holder() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let run = tmp.path().join("run");
    let fresh = train_args(&world, &run, 200);
    let a: Vec<&str> = fresh.iter().map(String::as_str).collect();
    let mut first = cbw_cmd(&a)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawns");
    // Wait until the first process holds the run (its config is written under the lock).
    let deadline = Instant::now() + Duration::from_secs(120);
    while !run.join("checkpoints/latest").exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let second = run_args(&resume_args(&run), None);
    let _ = first.kill();
    let _ = first.wait();
    assert_eq!(second.status.code(), Some(1), "{}", stderr(&second));
    let msg = stderr(&second);
    assert!(
        msg.contains("in use by process") && msg.contains(&first.id().to_string()),
        "{msg}"
    );
    // Once the holder is gone (killed: the OS released its lock), the run can be taken again:
    // a resume that crashes on purpose at its next checkpoint got past the lock.
    let name = std::fs::read_to_string(run.join("checkpoints/latest")).expect("latest");
    let step = name
        .trim()
        .trim_start_matches("step-")
        .parse::<usize>()
        .expect("a step")
        + 1;
    let logged = losses(&run).len();
    let again = run_args(
        &resume_args(&run),
        Some(&format!("checkpoint:files:{step}")),
    );
    assert!(!stderr(&again).contains("in use by"), "{}", stderr(&again));
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        again.status.signal(),
        Some(6),
        "the resume trained on to the checkpoint of step {step} and aborted there: {}",
        stderr(&again)
    );
    assert!(losses(&run).len() > logged, "the resume logged new steps");
}

/// A finished 2-step run with checkpoints.
fn finished_run(tmp: &Path, world: &Path, name: &str) -> PathBuf {
    let run = tmp.join(name);
    let o = run_args(&train_args(world, &run, 2), None);
    assert!(o.status.success(), "{}", stderr(&o));
    run
}

fn latest_dir(run: &Path) -> PathBuf {
    let name = std::fs::read_to_string(run.join("checkpoints/latest")).expect("latest");
    run.join("checkpoints").join(name.trim())
}

fn flip_bytes(path: &Path) {
    let mut bytes = std::fs::read(path).expect("reads");
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 4] {
        *b ^= 0x5a;
    }
    std::fs::write(path, bytes).expect("writes");
}

fn infer_depth(run: &Path, image: &Path, out: &Path) -> Output {
    cbw(&[
        "infer",
        "depth",
        "--checkpoint",
        run.to_str().unwrap(),
        image.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn tampered_or_mismatched_checkpoints_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let image = world.join("train/seq_000/image/000002.png");
    for file in ["model.mpk", "optimizer.mpk", "state.json", "config.toml"] {
        let run = finished_run(tmp.path(), &world, &format!("tampered-{file}"));
        flip_bytes(&latest_dir(&run).join(file));
        let resumed = run_args(&resume_args(&run), None);
        assert_eq!(
            resumed.status.code(),
            Some(1),
            "{file}: {}",
            stderr(&resumed)
        );
        let msg = stderr(&resumed);
        assert!(
            msg.contains(file) && msg.contains("checksum"),
            "{file}: {msg}"
        );
        // Inference verifies the whole checkpoint too, not only the weights it reads.
        let out = tmp.path().join(format!("out-{file}"));
        let o = infer_depth(&run, &image, &out);
        assert_eq!(o.status.code(), Some(1), "{file}: {}", stderr(&o));
        let msg = stderr(&o);
        assert!(
            msg.contains(file) && msg.contains("checksum"),
            "{file}: {msg}"
        );
        // The log was not touched by the refused resume.
        assert_eq!(losses(&run).len(), 2, "{file}");
    }
    // The weight average, which inference runs, is verified too.
    let run = tmp.path().join("tampered-average");
    let mut args = train_args(&world, &run, 2);
    args.extend(["--set".into(), "train.weight_average=0.9".into()]);
    let o = run_args(&args, None);
    assert!(o.status.success(), "{}", stderr(&o));
    flip_bytes(&latest_dir(&run).join("average.mpk"));
    let o = infer_depth(&run, &image, &tmp.path().join("out-avg"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let msg = stderr(&o);
    assert!(
        msg.contains("average.mpk") && msg.contains("checksum"),
        "{msg}"
    );
    // Without its manifest a checkpoint cannot be verified: refused, naming the manifest;
    // a file the manifest does not list is refused, naming it.
    let run = finished_run(tmp.path(), &world, "no-manifest");
    std::fs::remove_file(latest_dir(&run).join("manifest.json")).expect("rm");
    for o in [
        infer_depth(&run, &image, &tmp.path().join("out-nm")),
        run_args(&resume_args(&run), None),
    ] {
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let msg = stderr(&o);
        assert!(
            msg.contains("manifest.json") && msg.contains("missing"),
            "{msg}"
        );
    }
    let run = finished_run(tmp.path(), &world, "unlisted");
    std::fs::write(
        latest_dir(&run).join("extra.mpk"),
        b"weights from elsewhere",
    )
    .expect("w");
    let o = infer_depth(&run, &image, &tmp.path().join("out-ul"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let msg = stderr(&o);
    assert!(
        msg.contains("extra.mpk") && msg.contains("not listed"),
        "{msg}"
    );
    // `latest` may only name a checkpoint of its own run: a path to another run's checkpoint
    // (which would load and verify) is refused, naming `latest`.
    let other = finished_run(tmp.path(), &world, "other");
    let run = finished_run(tmp.path(), &world, "pointing-away");
    let away = format!("../../other/checkpoints/{}", {
        let d = latest_dir(&other);
        d.file_name().expect("name").to_string_lossy().into_owned()
    });
    std::fs::write(run.join("checkpoints/latest"), &away).expect("w");
    for o in [
        infer_depth(&run, &image, &tmp.path().join("out-away")),
        run_args(&resume_args(&run), None),
    ] {
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let msg = stderr(&o);
        assert!(msg.contains("latest") && msg.contains("only name"), "{msg}");
    }
    // The run's config says another CameraNet: refused before loading, naming tensors.
    let run = finished_run(tmp.path(), &world, "other-architecture");
    let config = run.join("config.toml");
    let text = std::fs::read_to_string(&config).expect("config");
    std::fs::write(
        &config,
        text.replace("pose_net = \"pn7\"", "pose_net = \"resnet18\""),
    )
    .expect("writes");
    for o in [
        infer_depth(&run, &image, &tmp.path().join("out2")),
        run_args(&resume_args(&run), None),
    ] {
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("another architecture"),
            "{}",
            stderr(&o)
        );
    }
}

#[test]
fn a_run_that_never_reached_a_checkpoint_can_be_started_again() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let run = tmp.path().join("run");
    let fresh = train_args(&world, &run, 2);
    // Killed while writing its first checkpoint.
    let crashed = run_args(&fresh, Some("checkpoint:files:1"));
    assert!(!crashed.status.success());
    assert!(run.join("config.toml").exists() && !run.join("checkpoints/latest").exists());
    let resumed = run_args(&resume_args(&run), None);
    assert_eq!(resumed.status.code(), Some(1));
    assert!(
        stderr(&resumed).contains("without --resume"),
        "{}",
        stderr(&resumed)
    );
    let again = run_args(&fresh, None);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        losses(&run).len(),
        2,
        "the first attempt's records are gone"
    );
}

#[test]
fn ctrl_c_checkpoints_and_exits_130() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let run = tmp.path().join("run");
    let fresh = train_args(&world, &run, 500);
    let a: Vec<&str> = fresh.iter().map(String::as_str).collect();
    let child = cbw_cmd(&a)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    let deadline = Instant::now() + Duration::from_secs(120);
    while !run.join("checkpoints/latest").exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let pid = child.id().to_string();
    let kill = Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .expect("kill");
    assert!(kill.success());
    let out = child.wait_with_output().expect("waits");
    assert_eq!(out.status.code(), Some(130), "{}", stderr(&out));
    assert!(stderr(&out).contains("--resume"), "{}", stderr(&out));
    assert_latest_is_complete(&run, "after Ctrl-C");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("reads").flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).expect("copies");
        }
    }
}

fn data_check(world: &Path, dataset: &str) -> Output {
    cbw(&[
        "data",
        "check",
        "--data",
        world.to_str().unwrap(),
        "--dataset",
        dataset,
    ])
}

fn all_output(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn broken_data_is_refused_before_step_0_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let clean = world(tmp.path());
    let case = |name: &str, damage: &dyn Fn(&Path), needle: &str| {
        let w = tmp.path().join(name);
        copy_dir(&clean, &w);
        damage(&w);
        let check = data_check(&w, "synthetic");
        assert_eq!(
            check.status.code(),
            Some(1),
            "{name}: {}",
            all_output(&check)
        );
        assert!(
            all_output(&check).contains(needle),
            "{name}: {}",
            all_output(&check)
        );
        let run = tmp.path().join(format!("run-{name}"));
        let o = run_args(&train_args(&w, &run, 2), None);
        assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{name}: {}", stderr(&o));
        assert!(
            !run.exists(),
            "{name}: nothing written into the run directory"
        );
    };
    // A PNG cut in half: its header reads, its pixels do not.
    case(
        "corrupt-png",
        &|w| {
            let f = w.join("train/seq_000/image/000003.png");
            let bytes = std::fs::read(&f).expect("reads");
            std::fs::write(&f, &bytes[..bytes.len() / 2]).expect("writes");
        },
        "000003.png",
    );
    // A depth map of another size than the frames.
    case(
        "depth-size",
        &|w| {
            let f = w.join("train/seq_000/depth/000001.png");
            image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(7, 5, image::Luma([256u16]))
                .save(&f)
                .expect("png");
        },
        "depth map is 5x7",
    );
    // An unreadable moving-object mask.
    case(
        "moving",
        &|w| {
            std::fs::write(w.join("val/seq_000/moving/000002.png"), b"not a png").expect("w");
        },
        "000002.png",
    );
    // A focal length no camera has.
    case(
        "intrinsics",
        &|w| {
            std::fs::write(
                w.join("train/seq_000/cam.txt"),
                "1e300 0 63.5\n0 1e300 31.5\n0 0 1\n",
            )
            .expect("writes");
        },
        "implausible focal lengths",
    );

    // A truncated JPEG in a folder of frames (the decoder would complete it with grey).
    let folder = tmp.path().join("jpegs");
    std::fs::create_dir_all(&folder).expect("mkdir");
    for i in 0..4 {
        let img = image::RgbImage::from_fn(128, 64, |x, y| {
            image::Rgb([(x * 2) as u8, (y * 4) as u8, (i * 40) as u8])
        });
        img.save(folder.join(format!("{i:06}.jpg"))).expect("jpeg");
    }
    let cut = folder.join("000002.jpg");
    let bytes = std::fs::read(&cut).expect("reads");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("writes");
    std::fs::write(folder.join("cam.txt"), "74 0 63.5\n0 74 31.5\n0 0 1\n").expect("writes");
    let check = data_check(&folder, "folder");
    assert_eq!(check.status.code(), Some(1), "{}", all_output(&check));
    assert!(
        all_output(&check).contains("000002.jpg") && all_output(&check).contains("truncated"),
        "{}",
        all_output(&check)
    );
}

#[test]
fn settings_out_of_range_and_sizes_the_networks_cannot_take_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = world(tmp.path());
    let run = tmp.path().join("run");
    // Flags out of range: refused with the setting named, before the run directory is made.
    for (flag, value, message) in [
        (
            "--batch-size",
            "100000",
            "larger than the training set (3 snippets)",
        ),
        (
            "--set",
            "data.augment.max_scale=3",
            "max_scale = 3 must be in [1, 2]",
        ),
    ] {
        let mut args = train_args(&world, &run, 2);
        args.extend([flag.to_string(), value.to_string()]);
        let o = run_args(&args, None);
        assert_eq!(o.status.code(), Some(1), "{flag} {value}");
        assert!(stderr(&o).contains(message), "{flag}: {}", stderr(&o));
        assert!(
            !run.exists(),
            "{flag}: refused before the run directory was made"
        );
    }
    for (key, value) in [
        ("weight_decay", "nan"),
        ("beta1", "1.0"),
        ("adam_epsilon", "0.0"),
    ] {
        let cfg = tmp.path().join(format!("{key}.toml"));
        std::fs::write(&cfg, format!("[train]\n{key} = {value}\n")).expect("writes");
        let mut args = train_args(&world, &run, 2);
        args.extend(["--config".to_string(), cfg.display().to_string()]);
        let o = run_args(&args, None);
        assert_eq!(o.status.code(), Some(1), "{key}");
        assert!(
            stderr(&o).contains(&format!("train.{key}")),
            "{}",
            stderr(&o)
        );
    }
    // The OS's error text appears once.
    let missing = tmp.path().join("missing.txt");
    let o = cbw(&[
        "eval",
        "pose",
        "--gt",
        missing.to_str().unwrap(),
        "--pred",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(
        stderr(&o).matches("os error 2").count(),
        1,
        "{}",
        stderr(&o)
    );
    // A trained model on frames DepthNet cannot take: an error, not a panic in the padding.
    let trained = finished_run(tmp.path(), &world, "trained");
    let small = tmp.path().join("small");
    let made = cbw(&[
        "synth",
        "--out",
        small.to_str().unwrap(),
        "--sequences",
        "1",
        "--frames",
        "5",
        "--size",
        "32x96",
    ]);
    assert!(made.status.success(), "{}", stderr(&made));
    let o = cbw(&[
        "eval",
        "depth",
        "--checkpoint",
        trained.to_str().unwrap(),
        "--data",
        small.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("cannot run on 32x96"), "{}", stderr(&o));
}
