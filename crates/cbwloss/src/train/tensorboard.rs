//! TensorBoard event files (`RUN/tb/events.out.tfevents.*`), written as a run goes: scalars and
//! PNG images, in TensorFlow's `Event` protocol buffers framed as TFRecords. Open them with
//! `tensorboard --logdir runs/`.
//!
//! The format (TensorFlow's `event.proto` / `summary.proto` and its record writer):
//! - a record is `length: u64 LE`, `masked_crc32c(length bytes): u32 LE`, `data`,
//!   `masked_crc32c(data): u32 LE`, with `masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`;
//! - the first event of a file holds `file_version = "brain.Event:2"`;
//! - `Event { double wall_time = 1; int64 step = 2; string file_version = 3; Summary summary = 5; }`,
//!   `Summary { repeated Value value = 1; }`,
//!   `Value { string tag = 1; float simple_value = 2; Image image = 4; }`,
//!   `Image { int32 height = 1; int32 width = 2; int32 colorspace = 3; bytes encoded_image_string = 4; }`.
//!
//! Only these few messages are needed, so they are encoded here (and decoded by
//! [`read_events`], which the tests use with TensorBoard's own reader as the reference).

use std::{
    fs::File,
    io::Write,
    path::{Path, PathBuf},
};

use super::observer::ValidationReport;
use crate::error::{CbwError, Result};

/// The folder of a run's event files.
pub const TB_DIR: &str = "tb";

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

fn masked_crc(bytes: &[u8]) -> u32 {
    let c = CRC32C.checksum(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

// --- protobuf wire format -------------------------------------------------------------------

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, ((field as u64) << 3) | wire as u64);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// One value of a summary.
#[derive(Debug, Clone, PartialEq)]
pub enum ValueKind {
    /// A scalar.
    Scalar(f32),
    /// A PNG image.
    Image {
        /// Height.
        height: u32,
        /// Width.
        width: u32,
        /// The PNG file's bytes.
        png: Vec<u8>,
    },
}

/// A tagged summary value.
#[derive(Debug, Clone, PartialEq)]
pub struct Value {
    /// The tag (`loss/total`, `val/depth_0`, ...).
    pub tag: String,
    /// What it holds.
    pub kind: ValueKind,
}

/// One event of an event file.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The training step.
    pub step: i64,
    /// The file-version header (first event only).
    pub file_version: Option<String>,
    /// The summary values.
    pub values: Vec<Value>,
}

impl Event {
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        key(&mut out, 1, 1);
        out.extend_from_slice(&self.wall_time.to_le_bytes());
        key(&mut out, 2, 0);
        varint(&mut out, self.step as u64);
        if let Some(v) = &self.file_version {
            bytes_field(&mut out, 3, v.as_bytes());
        }
        if !self.values.is_empty() {
            let mut summary = Vec::new();
            for v in &self.values {
                let mut value = Vec::new();
                bytes_field(&mut value, 1, v.tag.as_bytes());
                match &v.kind {
                    ValueKind::Scalar(x) => {
                        key(&mut value, 2, 5);
                        value.extend_from_slice(&x.to_le_bytes());
                    }
                    ValueKind::Image { height, width, png } => {
                        let mut image = Vec::new();
                        key(&mut image, 1, 0);
                        varint(&mut image, *height as u64);
                        key(&mut image, 2, 0);
                        varint(&mut image, *width as u64);
                        key(&mut image, 3, 0);
                        varint(&mut image, 3); // RGB
                        bytes_field(&mut image, 4, png);
                        bytes_field(&mut value, 4, &image);
                    }
                }
                bytes_field(&mut summary, 1, &value);
            }
            bytes_field(&mut out, 5, &summary);
        }
        out
    }
}

/// Appends events to a new event file in `RUN/tb/`.
#[derive(Debug)]
pub struct EventWriter {
    file: File,
    path: PathBuf,
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl EventWriter {
    /// Creates `dir` and a new event file in it (`events.out.tfevents.SECONDS.cbw.PID`: each
    /// start of a run, a resume included, adds a file; TensorBoard reads them all in order),
    /// beginning with the file-version event.
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| CbwError::io(dir, e))?;
        let t = now();
        let path = dir.join(format!(
            "events.out.tfevents.{:010}.cbw.{}",
            t as u64,
            std::process::id()
        ));
        let file = File::create(&path).map_err(|e| CbwError::io(&path, e))?;
        let mut w = Self { file, path };
        w.write(&Event {
            wall_time: t,
            step: 0,
            file_version: Some("brain.Event:2".into()),
            values: Vec::new(),
        })?;
        Ok(w)
    }

    /// The event file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one event (and flushes it: TensorBoard shows it at once, a crash loses nothing
    /// written).
    pub fn write(&mut self, event: &Event) -> Result<()> {
        let data = event.encode();
        let len = (data.len() as u64).to_le_bytes();
        let mut rec = Vec::with_capacity(data.len() + 16);
        rec.extend_from_slice(&len);
        rec.extend_from_slice(&masked_crc(&len).to_le_bytes());
        rec.extend_from_slice(&data);
        rec.extend_from_slice(&masked_crc(&data).to_le_bytes());
        self.file
            .write_all(&rec)
            .and_then(|_| self.file.flush())
            .map_err(|e| CbwError::io(&self.path, e))
    }

    /// Scalars of one step, one event.
    pub fn scalars(&mut self, step: usize, values: &[(&str, f32)]) -> Result<()> {
        self.write(&Event {
            wall_time: now(),
            step: step as i64,
            file_version: None,
            values: values
                .iter()
                .filter(|(_, v)| v.is_finite())
                .map(|(t, v)| Value {
                    tag: t.to_string(),
                    kind: ValueKind::Scalar(*v),
                })
                .collect(),
        })
    }

    /// An RGB picture (`h·w·3` bytes), PNG-encoded.
    pub fn image(&mut self, step: usize, tag: &str, picture: &crate::viz::Picture) -> Result<()> {
        let png =
            crate::data::image_io::encode_png_rgb8(picture.height, picture.width, &picture.rgb)?;
        self.write(&Event {
            wall_time: now(),
            step: step as i64,
            file_version: None,
            values: vec![Value {
                tag: tag.to_string(),
                kind: ValueKind::Image {
                    height: picture.height as u32,
                    width: picture.width as u32,
                    png,
                },
            }],
        })
    }
}

// --- reading (tests, and anyone checking a run) ---------------------------------------------

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

/// A protobuf field: (number, wire type, payload for length-delimited / fixed, value for
/// varints).
type Field<'a> = (u32, u8, &'a [u8], u64);

impl<'a> Cursor<'a> {
    fn varint(&mut self) -> std::result::Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.bytes.get(self.at).ok_or("truncated varint")?;
            self.at += 1;
            v |= ((b & 0x7f) as u64) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err("varint too long".into())
    }
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        let end = self.at.checked_add(n).ok_or("length overflow")?;
        let s = self.bytes.get(self.at..end).ok_or("truncated field")?;
        self.at = end;
        Ok(s)
    }
    /// The next field: (number, wire type, payload for length-delimited / fixed, value for
    /// varints).
    fn field(&mut self) -> std::result::Result<Option<Field<'a>>, String> {
        if self.at >= self.bytes.len() {
            return Ok(None);
        }
        let k = self.varint()?;
        let (field, wire) = ((k >> 3) as u32, (k & 7) as u8);
        Ok(Some(match wire {
            0 => (field, wire, &[][..], self.varint()?),
            1 => (field, wire, self.take(8)?, 0),
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| "length overflow")?;
                (field, wire, self.take(n)?, 0)
            }
            5 => (field, wire, self.take(4)?, 0),
            w => return Err(format!("unsupported wire type {w}")),
        }))
    }
}

fn fields(bytes: &[u8]) -> Cursor<'_> {
    Cursor { bytes, at: 0 }
}

fn decode_value(bytes: &[u8]) -> std::result::Result<Option<Value>, String> {
    let (mut tag, mut kind) = (String::new(), None);
    let mut c = fields(bytes);
    while let Some((f, w, p, _)) = c.field()? {
        match (f, w) {
            (1, 2) => tag = String::from_utf8_lossy(p).into_owned(),
            (2, 5) => {
                kind = Some(ValueKind::Scalar(f32::from_le_bytes([
                    p[0], p[1], p[2], p[3],
                ])))
            }
            (4, 2) => {
                let (mut height, mut width, mut png) = (0, 0, Vec::new());
                let mut ic = fields(p);
                while let Some((f, _, p, v)) = ic.field()? {
                    match f {
                        1 => height = v as u32,
                        2 => width = v as u32,
                        4 => png = p.to_vec(),
                        _ => {}
                    }
                }
                kind = Some(ValueKind::Image { height, width, png });
            }
            _ => {}
        }
    }
    Ok(kind.map(|kind| Value { tag, kind }))
}

fn decode_event(bytes: &[u8]) -> std::result::Result<Event, String> {
    let mut e = Event {
        wall_time: 0.0,
        step: 0,
        file_version: None,
        values: Vec::new(),
    };
    let mut c = fields(bytes);
    while let Some((f, w, p, v)) = c.field()? {
        match (f, w) {
            (1, 1) => e.wall_time = f64::from_le_bytes(p.try_into().map_err(|_| "bad double")?),
            (2, 0) => e.step = v as i64,
            (3, 2) => e.file_version = Some(String::from_utf8_lossy(p).into_owned()),
            (5, 2) => {
                let mut sc = fields(p);
                while let Some((f, w, p, _)) = sc.field()? {
                    if (f, w) == (1, 2) {
                        e.values.extend(decode_value(p)?);
                    }
                }
            }
            _ => {}
        }
    }
    Ok(e)
}

/// Reads every event of an event file, checking both CRCs of every record.
pub fn read_events(path: &Path) -> Result<Vec<Event>> {
    let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
    let err = |at: usize, message: String| CbwError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message: format!("record at byte {at}: {message}"),
    };
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let head = bytes
            .get(at..at + 12)
            .ok_or_else(|| err(at, "truncated header".into()))?;
        let len_bytes = &head[..8];
        let crc = u32::from_le_bytes([head[8], head[9], head[10], head[11]]);
        if masked_crc(len_bytes) != crc {
            return Err(err(at, "length CRC mismatch".into()));
        }
        let len = usize::try_from(u64::from_le_bytes(
            len_bytes
                .try_into()
                .map_err(|_| err(at, "bad length".into()))?,
        ))
        .map_err(|_| err(at, "length overflow".into()))?;
        let start = at + 12;
        let data = start
            .checked_add(len)
            .and_then(|end| bytes.get(start..end))
            .ok_or_else(|| err(at, "truncated data".into()))?;
        let crc = bytes
            .get(start + len..start + len + 4)
            .ok_or_else(|| err(at, "truncated data CRC".into()))?;
        if masked_crc(data) != u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]) {
            return Err(err(at, "data CRC mismatch".into()));
        }
        out.push(decode_event(data).map_err(|m| err(at, m))?);
        at = start + len + 4;
    }
    Ok(out)
}

/// A validation's scalars and pictures as TensorBoard events.
pub fn write_validation_events(tb: &mut EventWriter, r: &ValidationReport) -> Result<()> {
    let mut scalars = vec![("val/loss", r.loss)];
    if let Some(d) = r.depth {
        scalars.extend([
            ("val/abs_rel", d.abs_rel as f32),
            ("val/sq_rel", d.sq_rel as f32),
            ("val/rmse", d.rmse as f32),
            ("val/rmse_log", d.rmse_log as f32),
            ("val/a1", d.a1 as f32),
        ]);
    }
    tb.scalars(r.step, &scalars)?;
    for (tag, picture) in &r.pictures {
        tb.image(r.step, tag, picture)?;
    }
    Ok(())
}

/// A learning-curve point's test scores as TensorBoard scalars.
pub fn write_test_events(
    tb: &mut EventWriter,
    step: usize,
    depth: &crate::eval::split::DepthScores,
    ate: &crate::eval::split::AteScores,
) -> Result<()> {
    let mut scalars = vec![("test/ate_5_frame", ate.mean as f32)];
    if let Some(d) = depth.all {
        scalars.extend([
            ("test/abs_rel", d.abs_rel as f32),
            ("test/rmse", d.rmse as f32),
            ("test/a1", d.a1 as f32),
        ]);
    }
    if let Some(d) = depth.moving_image_scaled {
        scalars.push(("test/moving_abs_rel_image_scaled", d.abs_rel as f32));
    }
    tb.scalars(step, &scalars)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-32C (Castagnoli, reflected, as TFRecord uses) against the published check values:
    /// the CRC catalogue's check of "123456789" and RFC 3720 (iSCSI) appendix B.4's vectors.
    #[test]
    fn crc32c_gives_the_published_check_values() {
        assert_eq!(CRC32C.checksum(b"123456789"), 0xE306_9283);
        assert_eq!(CRC32C.checksum(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(CRC32C.checksum(&[0xFFu8; 32]), 0x62A8_AB43);
        let ascending: Vec<u8> = (0..32).collect();
        assert_eq!(CRC32C.checksum(&ascending), 0x46DD_794E);
        let descending: Vec<u8> = (0..32).rev().collect();
        assert_eq!(CRC32C.checksum(&descending), 0x113F_DB5C);
    }

    /// The mask TFRecord applies (`((c >> 15) | (c << 17)) + 0xa282ead8`), on a value worked
    /// out by hand: c = 1 rotates right by 15 to 1 << 17 = 0x20000.
    #[test]
    fn the_mask_rotates_then_adds_the_constant() {
        assert_eq!(1u32.rotate_right(15), 0x0002_0000);
        assert_eq!(
            masked_crc(b"123456789"),
            0xE306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8)
        );
    }
}
