//! The recording file: header, the writer of its records, and the reader
//! (with errors that say what is wrong with a file).

use std::io::{BufWriter, Read, Write};
use std::path::Path;

use super::record::{self, RECORD_BYTES, Record, kind};

/// First 8 bytes of every recording.
pub const MAGIC: &[u8; 8] = b"MFLIGHT\0";

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// Fixed part of the header: magic, version, header bytes, record bytes,
/// JSON bytes.
const FIXED_HEADER: usize = 24;

/// What is wrong with a recording, or why it could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The OS refused.
    #[error("flight recording {path}: {reason}")]
    Io {
        /// File.
        path: String,
        /// What the OS said.
        reason: String,
    },
    /// Not a recording at all.
    #[error(
        "{path} is not a flight recording (it does not start with \"MFLIGHT\\0\"; record one \
         with `controller --flight FILE` or `tools launch --flight FILE`)"
    )]
    NotFlight {
        /// File.
        path: String,
    },
    /// Another format version.
    #[error(
        "{path}: flight format version {found}; this build reads version {supported} only \
         (replay it with the tools of the build that recorded it)"
    )]
    Version {
        /// File.
        path: String,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The header is damaged.
    #[error("{path}: damaged header: {reason}")]
    Header {
        /// File.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A record is damaged.
    #[error(
        "{path}: record {index} (byte {offset}) has kind {kind}; kinds 1..={max} exist \
         (the file is corrupt)"
    )]
    Kind {
        /// File.
        path: String,
        /// Record index.
        index: usize,
        /// Its byte offset.
        offset: usize,
        /// The kind found.
        kind: u32,
        /// Largest kind.
        max: u32,
    },
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> FlightError {
    FlightError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Bytes before the first record for `json_bytes` of JSON: a multiple of
/// the record size.
fn header_bytes(json_bytes: usize) -> usize {
    (FIXED_HEADER + json_bytes).div_ceil(RECORD_BYTES) * RECORD_BYTES
}

/// An open recording being written, and the tally of what went in.
#[derive(Debug)]
pub struct FileWriter {
    out: BufWriter<std::fs::File>,
    header_bytes: u64,
    tally: FlightSummary,
}

/// Create `path` and write the header with `meta`.
pub fn create(path: &Path, meta: &serde_json::Value) -> Result<FileWriter, FlightError> {
    let file = std::fs::File::create(path).map_err(|e| io_err(path, e))?;
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let json = serde_json::to_vec(meta).map_err(|e| io_err(path, e))?;
    let hb = header_bytes(json.len());
    let mut h = Vec::with_capacity(hb);
    h.extend_from_slice(MAGIC);
    h.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    h.extend_from_slice(&(hb as u32).to_le_bytes());
    h.extend_from_slice(&(RECORD_BYTES as u32).to_le_bytes());
    h.extend_from_slice(&(json.len() as u32).to_le_bytes());
    h.extend_from_slice(&json);
    h.resize(hb, 0);
    out.write_all(&h).map_err(|e| io_err(path, e))?;
    out.flush().map_err(|e| io_err(path, e))?;
    Ok(FileWriter {
        out,
        header_bytes: hb as u64,
        tally: FlightSummary {
            path: path.display().to_string(),
            digest: record::DIGEST_START,
            ..FlightSummary::default()
        },
    })
}

impl FileWriter {
    /// Append `r` and count it (after a write error: count nothing more,
    /// keep the first error).
    pub fn write(&mut self, r: &Record) {
        if self.tally.error.is_some() {
            return;
        }
        match r.kind {
            kind::COMMAND => {
                self.tally.commands += 1;
                self.tally.digest = record::digest_command(self.tally.digest, r);
            }
            kind::TICK => self.tally.ticks += 1,
            _ => {}
        }
        if let Err(e) = self.out.write_all(&r.to_bytes()) {
            self.tally.error = Some(e.to_string());
        }
        self.tally.records += 1;
    }

    /// Push what is buffered to the file.
    pub fn flush(&mut self) {
        let _ = self.out.flush();
    }

    /// Append the END record (with `lost` records lost before the writer
    /// saw them), flush and sync; what was written.
    pub fn close(mut self, lost: u64) -> FlightSummary {
        self.tally.lost = lost;
        let t = &self.tally;
        let mut end = Record::new(kind::END, 0, t.ticks, crate::rt::clock::now_ns());
        end.v[0] = t.records + 1;
        end.v[1] = t.lost;
        end.v[2] = t.digest;
        end.v[3] = t.commands;
        self.write(&end);
        if let Err(e) = self
            .out
            .flush()
            .and_then(|()| self.out.get_ref().sync_all())
        {
            self.tally.error.get_or_insert(e.to_string());
        }
        self.tally.bytes = self.header_bytes + self.tally.records * RECORD_BYTES as u64;
        self.tally
    }
}

/// What the writer thread wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FlightSummary {
    /// File.
    pub path: String,
    /// Records written (the END record included).
    pub records: u64,
    /// Records the loop dropped (ring full).
    pub lost: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// Commands recorded.
    pub commands: u64,
    /// Ticks recorded.
    pub ticks: u64,
    /// Digest of the commands ([`record::digest_command`]).
    pub digest: u64,
    /// Write errors (the first one's text).
    pub error: Option<String>,
}

impl FlightSummary {
    /// As JSON for the controller's report.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "path": self.path,
            "records": self.records,
            "lost": self.lost,
            "bytes": self.bytes,
            "commands": self.commands,
            "ticks": self.ticks,
            "commands_digest": format!("{:016x}", self.digest),
            "error": self.error,
        })
    }
}

/// A recording read back.
#[derive(Clone, Debug)]
pub struct FlightFile {
    /// The header's JSON (config and plant files, build id, mode, ...).
    pub meta: serde_json::Value,
    /// The records (the END record included if there is one).
    pub records: Vec<Record>,
    /// Bytes of a partial record at the end (a recording cut short).
    pub trailing_bytes: usize,
    /// Offset of the first record.
    pub header_bytes: usize,
}

impl FlightFile {
    /// The END record, if the recording was closed properly.
    pub fn end(&self) -> Option<&Record> {
        self.records.last().filter(|r| r.kind == kind::END)
    }

    /// Digest of the recorded commands (computed from the records).
    pub fn commands_digest(&self) -> u64 {
        self.records
            .iter()
            .filter(|r| r.kind == kind::COMMAND)
            .fold(record::DIGEST_START, record::digest_command)
    }

    /// Records lost to a full ring (GAP records).
    pub fn lost(&self) -> u64 {
        self.records
            .iter()
            .filter(|r| r.kind == kind::GAP)
            .map(|r| r.v[0])
            .sum()
    }
}

/// Read and check the recording at `path`.
pub fn read(path: &Path) -> Result<FlightFile, FlightError> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| io_err(path, e))?;
    parse(path, &bytes)
}

/// Check a recording's header: its JSON and the offset of its first record.
/// `bytes` starts at the file's start and holds at least the header (or the
/// whole file, if that is shorter); `file_len` is the file's length.
fn parse_header(
    path: &Path,
    bytes: &[u8],
    file_len: usize,
) -> Result<(serde_json::Value, usize), FlightError> {
    let p = || path.display().to_string();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(FlightError::NotFlight { path: p() });
    }
    let header = |reason: String| FlightError::Header { path: p(), reason };
    if bytes.len() < FIXED_HEADER {
        return Err(header(format!(
            "the file is {} bytes, shorter than the {FIXED_HEADER}-byte fixed header",
            bytes.len()
        )));
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(FlightError::Version {
            path: p(),
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let (hb, rb, jb) = (
        u32_at(12) as usize,
        u32_at(16) as usize,
        u32_at(20) as usize,
    );
    if rb != RECORD_BYTES {
        return Err(header(format!(
            "record size {rb} bytes; version {FORMAT_VERSION} has {RECORD_BYTES}-byte records"
        )));
    }
    if hb != header_bytes(jb) || hb > file_len || hb > bytes.len() {
        return Err(header(format!(
            "header length {hb} bytes does not fit {jb} bytes of JSON in a {file_len}-byte file"
        )));
    }
    let meta: serde_json::Value =
        serde_json::from_slice(&bytes[FIXED_HEADER..FIXED_HEADER + jb])
            .map_err(|e| header(format!("the JSON metadata does not parse: {e}")))?;
    Ok((meta, hb))
}

/// A recording's header and last record, read without reading the records
/// between (`tools dump` checks a trace it asked for this way: reading a
/// 100 MB trace whole touches that much fresh memory, and on a virtual
/// machine that stalls the processors the real-time loops run on).
#[derive(Clone, Debug)]
pub struct FlightHead {
    /// The header's JSON.
    pub meta: serde_json::Value,
    /// Whole records in the file (the END record included).
    pub records: u64,
    /// The END record, if the recording was closed properly.
    pub end: Option<Record>,
}

/// Read the header and the last record of the recording at `path`.
pub fn read_head(path: &Path) -> Result<FlightHead, FlightError> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let file_len = f.metadata().map_err(|e| io_err(path, e))?.len() as usize;
    let mut fixed = vec![0u8; FIXED_HEADER.min(file_len)];
    f.read_exact(&mut fixed).map_err(|e| io_err(path, e))?;
    let want = if fixed.len() == FIXED_HEADER {
        let jb = u32::from_le_bytes(fixed[20..24].try_into().expect("4 bytes")) as usize;
        header_bytes(jb).min(file_len)
    } else {
        fixed.len()
    };
    let mut head = fixed;
    head.resize(want.max(head.len()), 0);
    let got = head.len();
    f.read_exact(&mut head[FIXED_HEADER.min(got)..])
        .map_err(|e| io_err(path, e))?;
    let (meta, hb) = parse_header(path, &head, file_len)?;
    let records = ((file_len - hb) / RECORD_BYTES) as u64;
    let end = if records == 0 {
        None
    } else {
        let mut last = [0u8; RECORD_BYTES];
        f.seek(SeekFrom::Start(
            (hb as u64) + (records - 1) * RECORD_BYTES as u64,
        ))
        .and_then(|_| f.read_exact(&mut last))
        .map_err(|e| io_err(path, e))?;
        Some(Record::from_bytes(&last)).filter(|r| r.kind == kind::END)
    };
    Ok(FlightHead { meta, records, end })
}

/// Check and decode a recording's bytes (`path` for messages).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<FlightFile, FlightError> {
    let p = || path.display().to_string();
    let (meta, hb) = parse_header(path, bytes, bytes.len())?;
    let body = &bytes[hb..];
    let mut records = Vec::with_capacity(body.len() / RECORD_BYTES);
    for (index, chunk) in body.chunks_exact(RECORD_BYTES).enumerate() {
        let r = Record::from_bytes(chunk.try_into().expect("exact chunk"));
        if r.kind == 0 || r.kind > kind::MAX {
            return Err(FlightError::Kind {
                path: p(),
                index,
                offset: hb + index * RECORD_BYTES,
                kind: r.kind,
                max: kind::MAX,
            });
        }
        records.push(r);
    }
    Ok(FlightFile {
        meta,
        records,
        trailing_bytes: body.len() % RECORD_BYTES,
        header_bytes: hb,
    })
}

/// FNV-1a of `bytes`, as in the telemetry sidecar.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = record::DIGEST_START;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The build id: the package version and the FNV-1a of this executable.
pub fn build_id() -> String {
    let exe = std::env::current_exe()
        .ok()
        .and_then(|p| std::fs::read(p).ok())
        .map(|b| format!("{:016x}", fnv1a64(&b)))
        .unwrap_or_else(|| "unknown".into());
    format!("controller {} exe-fnv1a64 {exe}", env!("CARGO_PKG_VERSION"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_with(records: &[Record]) -> Vec<u8> {
        let dir = std::env::temp_dir().join(format!("flight-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("f{}.flight", records.len()));
        let mut w = create(&path, &serde_json::json!({"x": 1})).unwrap();
        for r in records {
            w.write(r);
        }
        let s = w.close(0);
        assert_eq!(s.records, records.len() as u64 + 1);
        let b = std::fs::read(&path).unwrap();
        assert_eq!(b.len() as u64, s.bytes);
        let _ = std::fs::remove_file(&path);
        // Other tests of this process may still write theirs.
        let _ = std::fs::remove_dir(&dir);
        b
    }

    #[test]
    fn bad_files_are_named_and_a_cut_file_keeps_its_whole_records() {
        let recs = [
            Record::new(kind::TICK, 0, 0, 5),
            Record::new(kind::TICK, 0, 1, 6),
        ];
        let b = file_with(&recs);
        let p = Path::new("x.flight");
        let f = parse(p, &b).unwrap();
        assert_eq!(f.records.len(), 3);
        assert!(f.end().is_some() && f.trailing_bytes == 0);
        assert_eq!(f.meta["x"], 1);
        // Cut in the middle of the last record: the END is gone.
        let f = parse(p, &b[..b.len() - 50]).unwrap();
        assert_eq!((f.records.len(), f.trailing_bytes), (2, 78));
        assert!(f.end().is_none());
        let e = parse(p, b"hello world, this is not it").unwrap_err();
        assert!(e.to_string().contains("not a flight recording"), "{e}");
        let mut v = b.clone();
        v[8] = 7;
        let e = parse(p, &v).unwrap_err().to_string();
        assert!(
            e.contains("version 7") && e.contains("version 1 only"),
            "{e}"
        );
        let mut v = b.clone();
        let at = f.header_bytes;
        v[at] = 99;
        let e = parse(p, &v).unwrap_err().to_string();
        assert!(e.contains("record 0") && e.contains("kind 99"), "{e}");
        let e = parse(p, &b[..40]).unwrap_err().to_string();
        assert!(e.contains("header length"), "{e}");
        // The head alone: header, record count, END; the same errors.
        let path = std::env::temp_dir().join(format!("head-{}.flight", std::process::id()));
        std::fs::write(&path, &b).unwrap();
        let h = read_head(&path).unwrap();
        assert_eq!((h.records, h.meta["x"].as_i64()), (3, Some(1)));
        assert_eq!(h.end.map(|r| r.v[0]), Some(3));
        std::fs::write(&path, &b[..b.len() - 50]).unwrap();
        let h = read_head(&path).unwrap();
        assert!(h.records == 2 && h.end.is_none());
        for bad in [&b[..40], &b"MFLIGHT\0"[..], &b"hello"[..]] {
            std::fs::write(&path, bad).unwrap();
            let e = read_head(&path).unwrap_err().to_string();
            let want = parse(p, bad).unwrap_err().to_string();
            assert_eq!(
                e.replace(&path.display().to_string(), "x.flight"),
                want,
                "{bad:?}"
            );
        }
        let _ = std::fs::remove_file(&path);
    }
}
