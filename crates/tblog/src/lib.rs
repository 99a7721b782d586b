//! TensorBoard event files for scalar curves: [`EventWriter`] writes them as a run goes, and
//! [`read_events`] / [`read_scalars`] read them back (the tests' check, and a way to inspect a
//! run without Python).
//!
//! # Format
//! An event file (`events.out.tfevents.<secs>.<host>…`; TensorBoard picks files whose name
//! holds `tfevents`) is a sequence of TFRecords, each
//!
//! ```text
//! u64 length (little endian) | u32 masked_crc32c(length bytes) | data | u32 masked_crc32c(data)
//! ```
//!
//! where `masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8` (wrapping) and CRC32C is the
//! Castagnoli CRC (reflected polynomial `0x82F63B78`). Each record's data is one serialised
//! `tensorflow.Event` protobuf (`tensorflow/core/util/event.proto`); this crate writes and
//! reads only these fields:
//!
//! ```text
//! Event      { double wall_time = 1; int64 step = 2; string file_version = 3;
//!              Summary summary = 5; SessionLog session_log = 7; }
//! Summary    { repeated Value value = 1; }
//! Value      { string tag = 1; float simple_value = 2; }
//! SessionLog { SessionStatus status = 1; }   // START = 1
//! ```
//!
//! The first record of a file is an event with `file_version = "brain.Event:2"`. A scalar is an
//! event whose summary holds `Value { tag, simple_value }` (the legacy scalar form every
//! TensorBoard still reads and shows under *Scalars*). A `SessionLog START` at step `s` tells
//! TensorBoard to drop the events of steps `≥ s` it read before (a resumed run restarts after
//! its checkpoint; [`EventWriter::session_start`]).
//!
//! Must not know: anything of the simulator, the learner or the report (a leaf: std and
//! thiserror only).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Errors of the event writer and reader.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TblogError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {what}")]
    Corrupt { path: PathBuf, what: String },
}

pub type Result<T> = std::result::Result<T, TblogError>;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TblogError + '_ {
    move |source| TblogError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The CRC32C (Castagnoli) table, reflected polynomial `0x82F63B78`.
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x82F6_3B78
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC32C of `data` (`crc32c(b"123456789") == 0xE3069283`).
pub fn crc32c(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c = CRC_TABLE[((c ^ u32::from(b)) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

/// TFRecord's masked CRC32C.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// One TFRecord around `data`.
pub fn frame_record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

// --- protobuf encoding (the few wire types used) ---

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn put_key(out: &mut Vec<u8>, field: u32, wire: u8) {
    put_varint(out, (u64::from(field) << 3) | u64::from(wire));
}

fn put_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(out, field, 2);
    put_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// What an event carries besides its time and step.
#[derive(Debug, Clone, PartialEq)]
pub enum EventWhat {
    /// `file_version` (the first event of a file).
    FileVersion(String),
    /// Scalars `(tag, value)`.
    Scalars(Vec<(String, f32)>),
    /// `SessionLog` with this status (1 = START).
    SessionLog(i32),
    /// A field this crate does not decode (its number).
    Other(u32),
}

/// One decoded event.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub wall_time: f64,
    pub step: i64,
    pub what: EventWhat,
}

/// The protobuf bytes of `event`.
pub fn encode_event(event: &Event) -> Vec<u8> {
    let mut out = Vec::new();
    put_key(&mut out, 1, 1);
    out.extend_from_slice(&event.wall_time.to_le_bytes());
    put_key(&mut out, 2, 0);
    // int64 is encoded as the two's-complement u64 varint
    put_varint(&mut out, event.step as u64);
    match &event.what {
        EventWhat::FileVersion(v) => put_bytes(&mut out, 3, v.as_bytes()),
        EventWhat::Scalars(vals) => {
            let mut summary = Vec::new();
            for (tag, v) in vals {
                let mut value = Vec::new();
                put_bytes(&mut value, 1, tag.as_bytes());
                put_key(&mut value, 2, 5);
                value.extend_from_slice(&v.to_le_bytes());
                put_bytes(&mut summary, 1, &value);
            }
            put_bytes(&mut out, 5, &summary);
        }
        EventWhat::SessionLog(status) => {
            let mut log = Vec::new();
            put_key(&mut log, 1, 0);
            put_varint(&mut log, *status as u64);
            put_bytes(&mut out, 7, &log);
        }
        EventWhat::Other(_) => {}
    }
    out
}

/// The `file_version` of the files this crate writes.
pub const FILE_VERSION: &str = "brain.Event:2";

/// Writes one event file; every [`EventWriter::scalars`] call is one event, flushed to disk
/// at once (TensorBoard shows a run as it trains).
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// Creates a new event file in `dir` (created if missing), named
    /// `events.out.tfevents.<unix secs>.socnav.<pid>.<n>` with `n` the first free number, and
    /// writes its `file_version` event.
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let secs = now_s() as u64;
        let pid = std::process::id();
        let mut n = 0u32;
        let (path, f) = loop {
            let p = dir.join(format!("events.out.tfevents.{secs:010}.socnav.{pid}.{n}"));
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)
            {
                Ok(f) => break (p, f),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => n += 1,
                Err(e) => return Err(io_err(&p)(e)),
            }
        };
        let mut w = Self {
            path,
            file: BufWriter::new(f),
        };
        w.write_event(&Event {
            wall_time: now_s(),
            step: 0,
            what: EventWhat::FileVersion(FILE_VERSION.into()),
        })?;
        Ok(w)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes and flushes one event.
    pub fn write_event(&mut self, event: &Event) -> Result<()> {
        let rec = frame_record(&encode_event(event));
        self.file.write_all(&rec).map_err(io_err(&self.path))?;
        self.file.flush().map_err(io_err(&self.path))
    }

    /// Scalars of one step (one event, flushed). Values are stored as `f32` (TensorBoard's
    /// `simple_value`); non-finite values are written as they are (TensorBoard skips them).
    pub fn scalars(&mut self, step: i64, values: &[(&str, f64)]) -> Result<()> {
        self.write_event(&Event {
            wall_time: now_s(),
            step,
            what: EventWhat::Scalars(
                values
                    .iter()
                    .map(|(t, v)| ((*t).to_string(), *v as f32))
                    .collect(),
            ),
        })
    }

    /// A `SessionLog START` at `step`: TensorBoard drops what it read of steps `≥ step` in this
    /// folder's earlier files (a resumed run's rows after its checkpoint).
    pub fn session_start(&mut self, step: i64) -> Result<()> {
        self.write_event(&Event {
            wall_time: now_s(),
            step,
            what: EventWhat::SessionLog(1),
        })
    }
}

// --- decoding ---

struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.buf.get(self.pos)?;
            self.pos += 1;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let s = self.buf.get(self.pos..self.pos.checked_add(n)?)?;
        self.pos += n;
        Some(s)
    }

    fn done(&self) -> bool {
        self.pos >= self.buf.len()
    }

    /// `(field, wire, payload)`: for wire types 0 the value in `u64`, 1/5 the raw bytes, 2 the
    /// length-delimited bytes.
    fn field(&mut self) -> Option<(u32, Field<'a>)> {
        let key = self.varint()?;
        let field = u32::try_from(key >> 3).ok()?;
        let f = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => Field::Fixed(self.take(8)?),
            2 => {
                let n = usize::try_from(self.varint()?).ok()?;
                Field::Bytes(self.take(n)?)
            }
            5 => Field::Fixed(self.take(4)?),
            _ => return None,
        };
        Some((field, f))
    }
}

enum Field<'a> {
    Varint(u64),
    Fixed(&'a [u8]),
    Bytes(&'a [u8]),
}

fn fields(buf: &[u8]) -> Option<Vec<(u32, Field<'_>)>> {
    let mut c = Cursor { buf, pos: 0 };
    let mut out = Vec::new();
    while !c.done() {
        out.push(c.field()?);
    }
    Some(out)
}

/// Decodes one `Event` (the fields of this crate's format; others become [`EventWhat::Other`]).
pub fn decode_event(buf: &[u8]) -> Option<Event> {
    let mut e = Event {
        wall_time: 0.0,
        step: 0,
        what: EventWhat::Other(0),
    };
    for (num, f) in fields(buf)? {
        match (num, f) {
            (1, Field::Fixed(b)) => e.wall_time = f64::from_le_bytes(b.try_into().ok()?),
            (2, Field::Varint(v)) => e.step = v as i64,
            (3, Field::Bytes(b)) => {
                e.what = EventWhat::FileVersion(String::from_utf8(b.to_vec()).ok()?);
            }
            (5, Field::Bytes(b)) => {
                let mut vals = Vec::new();
                for (vn, vf) in fields(b)? {
                    let (1, Field::Bytes(vb)) = (vn, vf) else {
                        continue;
                    };
                    let (mut tag, mut val) = (String::new(), None);
                    for (k, f) in fields(vb)? {
                        match (k, f) {
                            (1, Field::Bytes(t)) => tag = String::from_utf8(t.to_vec()).ok()?,
                            (2, Field::Fixed(x)) => {
                                val = Some(f32::from_le_bytes(x.try_into().ok()?));
                            }
                            _ => {}
                        }
                    }
                    if let Some(v) = val {
                        vals.push((tag, v));
                    }
                }
                e.what = EventWhat::Scalars(vals);
            }
            (7, Field::Bytes(b)) => {
                let mut status = 0;
                for (k, f) in fields(b)? {
                    if let (1, Field::Varint(v)) = (k, f) {
                        status = v as i32;
                    }
                }
                e.what = EventWhat::SessionLog(status);
            }
            (n @ 4..=10, _) => e.what = EventWhat::Other(n),
            _ => {}
        }
    }
    Some(e)
}

/// Every event of one file, checking each record's framing and both CRCs.
pub fn read_events(path: &Path) -> Result<Vec<Event>> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let corrupt = |what: String| TblogError::Corrupt {
        path: path.to_path_buf(),
        what,
    };
    let mut out = Vec::new();
    let mut pos = 0usize;
    while pos < bytes.len() {
        let head = bytes
            .get(pos..pos + 12)
            .ok_or_else(|| corrupt(format!("truncated record header at byte {pos}")))?;
        let (len_b, crc_b) = head.split_at(8);
        let crc = u32::from_le_bytes(crc_b.try_into().unwrap_or_default());
        if masked_crc32c(len_b) != crc {
            return Err(corrupt(format!("length crc mismatch at byte {pos}")));
        }
        let len = usize::try_from(u64::from_le_bytes(len_b.try_into().unwrap_or_default()))
            .map_err(|_| corrupt(format!("record length too large at byte {pos}")))?;
        let start = pos + 12;
        let data = bytes
            .get(start..start.saturating_add(len))
            .ok_or_else(|| corrupt(format!("truncated record at byte {pos}")))?;
        let crc_d = bytes
            .get(start + len..start + len + 4)
            .ok_or_else(|| corrupt(format!("truncated record crc at byte {pos}")))?;
        if masked_crc32c(data).to_le_bytes() != crc_d {
            return Err(corrupt(format!("data crc mismatch at byte {pos}")));
        }
        out.push(
            decode_event(data)
                .ok_or_else(|| corrupt(format!("undecodable event at byte {pos}")))?,
        );
        pos = start + len + 4;
    }
    Ok(out)
}

/// The event files directly in `dir` (not its subfolders), in name order (TensorBoard's).
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(std::result::Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.contains("tfevents"))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// The scalar series of a folder's event files as TensorBoard reads them: `(tag, step,
/// value)` in file and record order, with a `SessionLog START` at step `s` dropping the
/// points of steps `≥ s` read before it.
pub fn read_scalars(dir: &Path) -> Result<Vec<(String, i64, f32)>> {
    let mut out: Vec<(String, i64, f32)> = Vec::new();
    for f in event_files(dir)? {
        for e in read_events(&f)? {
            match e.what {
                EventWhat::Scalars(vals) => {
                    out.extend(vals.into_iter().map(|(t, v)| (t, e.step, v)));
                }
                EventWhat::SessionLog(1) => out.retain(|(_, s, _)| *s < e.step),
                _ => {}
            }
        }
    }
    Ok(out)
}
