//! Resuming reproduces an uninterrupted run, bit for bit. In its own test binary (its own
//! process), so that no other test's threads share its rayon pool.

#[path = "all/common.rs"]
mod common;

use std::sync::atomic::{AtomicBool, Ordering};

use cbwloss::{
    config::Config,
    train::{NoopObserver, StepReport, TrainObserver, Trainer},
};

use common::*;

struct StopAt {
    step: usize,
    flag: AtomicBool,
}

impl TrainObserver for StopAt {
    fn on_step(&self, r: &StepReport) {
        if r.step == self.step {
            self.flag.store(true, Ordering::SeqCst);
        }
    }
}

#[test]
fn resuming_gives_the_same_next_losses_as_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let world = tmp.path().join("world");
    tiny_world(&world, 6);
    let c = tiny_config(&world, 4);
    let full = Trainer::<B>::new(c.clone(), &tmp.path().join("a"), dev(), false)
        .expect("trainer")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("runs");
    // Stop after step 2 as Ctrl-C would: a checkpoint is written, the summary says stopped.
    let run_b = tmp.path().join("b");
    let stop = StopAt {
        step: 2,
        flag: AtomicBool::new(false),
    };
    let first = Trainer::<B>::new(c.clone(), &run_b, dev(), false)
        .expect("trainer")
        .run(&stop.flag, &stop)
        .expect("runs");
    assert!(first.stopped && first.steps == 2);
    let resumed_cfg = Config::from_run_dir(&run_b).expect("saved config");
    let rest = Trainer::<B>::new(resumed_cfg, &run_b, dev(), true)
        .expect("resumes")
        .run(&AtomicBool::new(false), &NoopObserver)
        .expect("runs");
    assert_eq!(rest.steps, 4);
    assert_eq!(rest.losses.len(), 2);
    // Bit for bit, as the README promises ("continue after Ctrl-C, exactly").
    for (a, b) in full.losses[2..].iter().zip(&rest.losses) {
        assert_eq!(a.to_bits(), b.to_bits(), "uninterrupted {a} vs resumed {b}");
    }
    // The first two steps agree too (same seed, same data order).
    assert_eq!(&full.losses[..2], &first.losses[..]);
    // A run directory in use is refused without --resume.
    assert!(Trainer::<B>::new(c, &run_b, dev(), false).is_err());
}
