//! Damaged and edited PyTorch checkpoints (issue 43): each hostile layout the probe found is
//! refused with the file named, and arbitrary mutations of the fixtures either are refused
//! naming the file or give exactly the intact weights. Fixtures: `tests/fixtures/monodepth2/`
//! (see `interop.rs`): `depth.pth` is a legacy-format `torch.save` (PyTorch < 1.6, as
//! monodepth2's released models), `dispnet_model_best.pth.tar` a zip-format one.

use std::{
    io::{Read, Write},
    path::{Path, PathBuf},
};

use burn_store::ModuleSnapshot;
use cbwloss::{
    interop::{monodepth2, sc_sfmlearner, TensorFile},
    models::DepthNet,
};
use proptest::prelude::*;

use crate::common::Inner;

fn fixture_bytes(name: &str) -> Vec<u8> {
    let gz = std::fs::File::open(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/monodepth2")
            .join(format!("{name}.gz")),
    )
    .expect("fixture");
    let mut bytes = Vec::new();
    flate2::read::GzDecoder::new(gz)
        .read_to_end(&mut bytes)
        .expect("gunzip");
    bytes
}

fn dev() -> burn::tensor::Device<Inner> {
    Default::default()
}

fn find(hay: &[u8], needle: &[u8]) -> usize {
    hay.windows(needle.len())
        .position(|w| w == needle)
        .unwrap_or_else(|| panic!("{needle:?} not in the fixture"))
}

fn replace_first(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let at = find(bytes, from);
    [&bytes[..at], to, &bytes[at + from.len()..]].concat()
}

/// The legacy `depth.pth`: its bytes and where its storages begin (the first storage's 8-byte
/// element count: 1179648, the 256x512x3x3 `decoder.0.conv.conv.weight`).
fn legacy_depth() -> (Vec<u8>, usize) {
    let bytes = fixture_bytes("depth.pth");
    let start = find(&bytes, &1_179_648i64.to_le_bytes());
    // Found by `pickletools` on the fixture: the four pickles and the key list end here.
    assert_eq!(start, 5585, "the fixture's data section moved");
    (bytes, start)
}

/// The byte ranges of the legacy file that describe rather than hold data: the pickles and
/// every storage's element count.
fn legacy_structure(bytes: &[u8], start: usize) -> Vec<std::ops::Range<usize>> {
    let mut ranges = Vec::new();
    ranges.push(0..start);
    let mut pos = start;
    while pos < bytes.len() {
        let count = i64::from_le_bytes(bytes[pos..pos + 8].try_into().expect("8 bytes"));
        ranges.push(pos..pos + 8);
        pos += 8 + 4 * count as usize;
    }
    assert_eq!(pos, bytes.len(), "the intact fixture's storages fill it");
    ranges
}

/// Reads `bytes` as `dir/name`; the error text when it is refused.
fn refusal(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let path = dir.join(name);
    std::fs::write(&path, bytes).expect("writes");
    let err = TensorFile::read(&path, None)
        .map(|f| format!("read with {} tensors", f.len()))
        .expect_err(&format!("{name} is refused"))
        .to_string();
    assert!(
        err.contains(name),
        "{name}: the message names the file: {err}"
    );
    err
}

#[test]
fn hostile_legacy_checkpoints_are_refused_naming_the_file_and_the_fault() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let t = tmp.path();
    let (bytes, start) = legacy_depth();
    TensorFile::read(
        &{
            let p = t.join("intact.pth");
            std::fs::write(&p, &bytes).expect("writes");
            p
        },
        None,
    )
    .expect("the intact fixture reads");
    let with_count = |count: i64| {
        let mut b = bytes.clone();
        b[start..start + 8].copy_from_slice(&count.to_le_bytes());
        b
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        // Issue 43's panics and aborts: counts of -1 and 2^40.
        ("count_minus_one.pth", with_count(-1), "says -1 elements"),
        (
            "count_2_40.pth",
            with_count(1 << 40),
            "says 1099511627776 elements",
        ),
        ("count_zero.pth", with_count(0), "says 0 elements"),
        // Cut inside the pickles, right after them, inside a storage, one byte short.
        ("cut_4989.pth", bytes[..4989].to_vec(), "runs past the end"),
        ("cut_5585.pth", bytes[..start].to_vec(), "before storage"),
        (
            "cut_storage.pth",
            bytes[..start + 108].to_vec(),
            "cut short",
        ),
        (
            "cut_last.pth",
            bytes[..bytes.len() - 1].to_vec(),
            "cut short",
        ),
        (
            "trailing.pth",
            [bytes.as_slice(), b"x"].concat(),
            "1 bytes follow",
        ),
        // Every storage relabelled (one GLOBAL, memoised): the sizes no longer fill the file.
        (
            "half.pth",
            replace_first(&bytes, b"torch\nFloatStorage\n", b"torch\nHalfStorage\n"),
            "storage",
        ),
        (
            "bfloat16.pth",
            replace_first(
                &bytes,
                b"torch\nFloatStorage\n",
                b"torch\nBFloat16Storage\n",
            ),
            "storage",
        ),
        (
            "double.pth",
            replace_first(&bytes, b"torch\nFloatStorage\n", b"torch\nDoubleStorage\n"),
            "storage",
        ),
        // The first tensor's size (256, 512, 3, 3) as (257, ...): more than its storage.
        (
            "shape_over_storage.pth",
            replace_first(
                &bytes,
                b"(M\x00\x01M\x00\x02K\x03K\x03t",
                b"(M\x01\x01M\x00\x02K\x03K\x03t",
            ),
            "runs past its storage",
        ),
        // Its stride (4608, 9, 3, 1) with -1, 0 or 2^40 first.
        (
            "stride_minus_one.pth",
            replace_first(
                &bytes,
                b"(M\x00\x12K\tK\x03K\x01t",
                b"(J\xff\xff\xff\xffK\tK\x03K\x01t",
            ),
            "only contiguous tensors are read",
        ),
        (
            "stride_zero.pth",
            replace_first(&bytes, b"(M\x00\x12K\tK\x03K\x01t", b"(K\x00K\tK\x03K\x01t"),
            "only contiguous tensors are read",
        ),
        (
            "stride_2_40.pth",
            replace_first(
                &bytes,
                b"(M\x00\x12K\tK\x03K\x01t",
                b"(\x8a\x06\x00\x00\x00\x00\x00\x01K\tK\x03K\x01t",
            ),
            "only contiguous tensors are read",
        ),
        // Its storage offset 0 as -5 or 2^40.
        (
            "offset_minus_5.pth",
            replace_first(&bytes, b"QK\x00(", b"QJ\xfb\xff\xff\xff("),
            "a negative storage offset -5",
        ),
        (
            "offset_2_40.pth",
            replace_first(&bytes, b"QK\x00(", b"Q\x8a\x06\x00\x00\x00\x00\x00\x01("),
            "runs past its storage",
        ),
        // The system-info pickle saying big-endian.
        (
            "big_endian.pth",
            replace_first(&bytes, b"little_endianq\x02\x88", b"little_endianq\x02\x89"),
            "big-endian",
        ),
    ];
    for (name, b, needle) in cases {
        let err = refusal(t, name, &b);
        assert!(err.contains(needle), "{name}: `{needle}` not in: {err}");
        if name.starts_with("shape") || name.starts_with("stride") || name.starts_with("offset") {
            assert!(
                err.contains("decoder.0.conv.conv.weight"),
                "{name}: the tensor is named: {err}"
            );
        }
    }
}

/// Rewrites a zip-format checkpoint entry by entry: `edit(name, bytes)` gives the new bytes,
/// or `None` to leave the entry out.
fn rewrite_zip(src: &[u8], dst: &Path, mut edit: impl FnMut(&str, Vec<u8>) -> Option<Vec<u8>>) {
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(src)).expect("zip fixture");
    let mut out = zip::ZipWriter::new(std::fs::File::create(dst).expect("create"));
    let stored =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).expect("entry");
        let name = entry.name().to_string();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).expect("read");
        if let Some(b) = edit(&name, bytes) {
            out.start_file(name, stored).expect("start");
            out.write_all(&b).expect("write");
        }
    }
    out.finish().expect("finish");
}

#[test]
fn zip_checkpoints_with_missing_empty_or_cut_storages_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let src = fixture_bytes("dispnet_model_best.pth.tar");
    let is_storage_0 = |n: &str| n.ends_with("/data/0");
    type Edit = Box<dyn Fn(Vec<u8>) -> Option<Vec<u8>>>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        ("missing.pth.tar", Box::new(|_| None), "has no entry"),
        (
            "empty.pth.tar",
            Box::new(|_| Some(Vec::new())),
            "holds 0 bytes",
        ),
        (
            "cut.pth.tar",
            Box::new(|b: Vec<u8>| Some(b[..1000].to_vec())),
            "holds 1000 bytes",
        ),
        (
            "longer.pth.tar",
            Box::new(|b: Vec<u8>| Some([b, vec![0; 4]].concat())),
            "bytes where storage `0`",
        ),
    ];
    for (name, edit, needle) in cases {
        let path = tmp.path().join(name);
        rewrite_zip(
            &src,
            &path,
            |n, b| if is_storage_0(n) { edit(b) } else { Some(b) },
        );
        let err = sc_sfmlearner::read_depth_net::<Inner>(&path, &dev())
            .map(|_| ())
            .expect_err(name)
            .to_string();
        assert!(err.contains(name), "{name}: the file is named: {err}");
        assert!(err.contains(needle), "{name}: `{needle}` not in: {err}");
    }
    // The same entries, untouched, read.
    let same = tmp.path().join("same.pth.tar");
    rewrite_zip(&src, &same, |_, b| Some(b));
    sc_sfmlearner::read_depth_net::<Inner>(&same, &dev()).expect("a rewritten intact file reads");
}

/// Every parameter of a DepthNet, by path.
fn weights(net: &DepthNet<Inner>) -> Vec<(String, Vec<f32>)> {
    net.collect(None, None, false)
        .into_iter()
        .map(|s| {
            let data = s.to_data().expect("data");
            (s.full_path(), data.to_vec::<f32>().expect("f32"))
        })
        .collect()
}

/// What a (possibly damaged) file gives: the weights, or the refusal's text.
type Outcome = Result<Vec<(String, Vec<f32>)>, String>;

struct Fixtures {
    dir: tempfile::TempDir,
    encoder: PathBuf,
    legacy: Vec<u8>,
    legacy_structure: Vec<std::ops::Range<usize>>,
    legacy_intact: Vec<(String, Vec<f32>)>,
    zip: Vec<u8>,
    zip_intact: Vec<(String, Vec<f32>)>,
}

fn fixtures() -> &'static Fixtures {
    static F: std::sync::OnceLock<Fixtures> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let encoder = dir.path().join("encoder.pth");
        std::fs::write(&encoder, fixture_bytes("encoder.pth")).expect("writes");
        let (legacy, start) = legacy_depth();
        let depth = dir.path().join("depth.pth");
        std::fs::write(&depth, &legacy).expect("writes");
        let (net, ..) = monodepth2::read_depth_net::<Inner>(&encoder, &depth, &dev())
            .expect("the intact pair reads");
        let zip = fixture_bytes("dispnet_model_best.pth.tar");
        let disp = dir.path().join("dispnet.pth.tar");
        std::fs::write(&disp, &zip).expect("writes");
        let (znet, ..) =
            sc_sfmlearner::read_depth_net::<Inner>(&disp, &dev()).expect("the intact file reads");
        Fixtures {
            legacy_structure: legacy_structure(&legacy, start),
            legacy_intact: weights(&net),
            zip_intact: weights(&znet),
            encoder,
            legacy,
            zip,
            dir,
        }
    })
}

/// Applies `flips` (a position in [0, 1) of `ranges`' total length, a byte) and then cuts the
/// file at `cut` of its length (`cut >= 1`: not cut) or appends `extra` bytes.
fn mutate(
    bytes: &[u8],
    ranges: &[std::ops::Range<usize>],
    flips: &[(f64, u8)],
    cut: f64,
    extra: usize,
) -> Vec<u8> {
    let total: usize = ranges.iter().map(|r| r.len()).sum();
    let mut b = bytes.to_vec();
    for &(at, v) in flips {
        let mut k = ((total as f64 * at) as usize).min(total - 1);
        for r in ranges {
            if k < r.len() {
                b[r.start + k] = v;
                break;
            }
            k -= r.len();
        }
    }
    if cut < 1.0 {
        b.truncate((b.len() as f64 * cut) as usize);
    } else {
        b.extend(std::iter::repeat_n(0x2e, extra));
    }
    b
}

/// Asserts the property: refused naming `name`, or exactly the intact weights.
fn refused_or_intact(name: &str, outcome: Outcome, intact: &[(String, Vec<f32>)]) {
    match outcome {
        Err(msg) => assert!(msg.contains(name), "the refusal names {name}: {msg}"),
        Ok(w) => {
            assert_eq!(w.len(), intact.len());
            for ((p, a), (q, b)) in w.iter().zip(intact) {
                assert_eq!(p, q);
                assert!(
                    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{name} was read with other weights in `{p}`"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// Bytes of the pickles and storage headers of the legacy file changed, the file cut or
    /// lengthened: refused naming it, or read as the intact file. (A changed data byte is
    /// undetectable: the legacy format holds no checksum.)
    #[test]
    fn a_mutated_legacy_checkpoint_is_refused_or_read_exactly(
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..4),
        cut in 0.0f64..1.6,
        extra in 0usize..3,
    ) {
        let f = fixtures();
        let bytes = mutate(&f.legacy, &f.legacy_structure, &flips, cut, extra);
        let path = f.dir.path().join("mutated_depth.pth");
        std::fs::write(&path, &bytes).expect("writes");
        let outcome = monodepth2::read_depth_net::<Inner>(&f.encoder, &path, &dev())
            .map(|(net, ..)| weights(&net))
            .map_err(|e| e.to_string());
        refused_or_intact("mutated_depth.pth", outcome, &f.legacy_intact);
    }

    /// Any byte of the zip-format file changed (its entries carry CRC-32s), the file cut or
    /// lengthened: refused naming it, or read as the intact file.
    #[test]
    fn a_mutated_zip_checkpoint_is_refused_or_read_exactly(
        flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 0..4),
        cut in 0.0f64..1.6,
        extra in 0usize..3,
    ) {
        let f = fixtures();
        let whole = std::iter::once(0..f.zip.len()).collect::<Vec<_>>();
        let bytes = mutate(&f.zip, &whole, &flips, cut, extra);
        let path = f.dir.path().join("mutated_dispnet.pth.tar");
        std::fs::write(&path, &bytes).expect("writes");
        let outcome = sc_sfmlearner::read_depth_net::<Inner>(&path, &dev())
            .map(|(net, ..)| weights(&net))
            .map_err(|e| e.to_string());
        refused_or_intact("mutated_dispnet.pth.tar", outcome, &f.zip_intact);
    }
}
