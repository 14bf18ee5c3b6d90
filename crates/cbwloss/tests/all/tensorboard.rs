//! cbw's TensorBoard event files against one written by TensorBoard's own writer
//! (`tests/fixtures/tensorboard/events.out.tfevents.fixture`, made by `make_fixture.py` there
//! with tensorboard 2.21.0's `EventFileWriter`): cbw reads it, and writing the same events
//! gives the same bytes, record for record.

use std::path::Path;

use cbwloss::train::tensorboard::{read_events, Event, EventWriter, ValueKind};

fn fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/tensorboard/events.out.tfevents.fixture")
}

/// The records of an event file: (start, end) byte ranges, from each record's length.
fn records(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let len = u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes")) as usize;
        out.push(at..at + 12 + len + 4);
        at += 12 + len + 4;
    }
    out
}

#[test]
fn tensorboards_own_event_file_reads_and_cbw_writes_it_byte_for_byte() {
    let events = read_events(&fixture()).expect("TensorBoard's file reads");
    assert_eq!(events.len(), 4, "{events:?}");
    assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
    let scalar = |e: &Event, i: usize| match &e.values[i].kind {
        ValueKind::Scalar(v) => (e.values[i].tag.clone(), *v),
        other => panic!("not a scalar: {other:?}"),
    };
    assert_eq!((events[1].step, events[1].wall_time), (7, 1_700_000_000.25));
    assert_eq!(scalar(&events[1], 0), ("loss/total".into(), 0.5));
    assert_eq!(scalar(&events[1], 1), ("train/learning_rate".into(), 1e-4));
    let ValueKind::Image { height, width, png } = &events[2].values[0].kind else {
        panic!("not an image: {:?}", events[2]);
    };
    assert_eq!(
        (events[2].values[0].tag.as_str(), *height, *width),
        ("val/depth", 1, 2)
    );
    let decoded = image::load_from_memory(png).expect("a PNG").to_rgb8();
    assert_eq!(decoded.as_raw(), &[255, 0, 0, 0, 255, 0]);
    assert_eq!(events[3].step, 300);
    assert_eq!(scalar(&events[3], 0), ("val/abs_rel".into(), 0.125));

    // cbw's writer on the same three events: the same records, CRCs included (its own
    // file-version header has the current time, so the first record differs).
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut w = EventWriter::create(tmp.path()).expect("creates");
    for e in &events[1..] {
        w.write(e).expect("writes");
    }
    let ours = std::fs::read(w.path()).expect("reads");
    let theirs = std::fs::read(fixture()).expect("reads");
    let (a, b) = (records(&ours), records(&theirs));
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(&b).enumerate().skip(1) {
        assert_eq!(ours[x.clone()], theirs[y.clone()], "record {i}");
    }
}
