//! The on-disk format of metric training data (`*.glmd`, version 1), written by
//! `glint metric-data` and read by `training/glint_metric/data.py`.
//!
//! ```text
//! file    = magic header_len header record*            (all integers little-endian)
//! magic   = b"GLINTMD\n"                               8 bytes
//! header  = UTF-8 JSON, header_len: u32 bytes          MetricDataHeader
//! record  = meta_len: u32, meta (UTF-8 JSON, WindowMeta), payload_len: u32, payload
//! payload = zlib( gray, then for each sample j = 0..K−1: depth[j], shade[j] )
//!   gray     u8[S·S]       the camera's gray crop I_g (row-major)
//!   depth[j] u16-LE[S·S]   rendered depth codes of sample j (0 = background)
//!   shade[j] u8[S·S]       rendered n·v shading of sample j (0 = background)
//! ```
//! K = `samples_per_window` = k' + 1: sample 0 renders T⁰, samples 1..K−1 the perturbations.
//! Samples 1.. are stored as wrapping differences from sample 0 (`u16`/`u8` modular
//! arithmetic), since a perturbation moves one object and leaves most pixels unchanged: the
//! differences are mostly zero and deflate to a few per cent. Depth codes and shading follow
//! the pinned contract `training/metric_io.json` (`crop.depth`, `crop.shade`), so the training
//! side prepares crops exactly as inference will.
//!
//! The windows are stored at their native S×S resolution (not resized to 128×128): the
//! resize is part of the crop preparation that training and inference must share, so it is
//! done by the reader, and a part with S < 128 stores fewer bytes than its network input.
//! For the zigzag bracket (S = 92) a window of 33 samples takes about 80 kB after deflate
//! (846 kB raw), so a few hundred windows are a few tens of MB.
//!
//! The file is written to `PATH.tmp` and renamed, so a reader never sees half a file; the
//! header's `records` count is checked against the records found.

use std::io::{Read, Write};
use std::path::Path;

use flate2::read::ZlibDecoder;
use flate2::write::ZlibEncoder;
use flate2::Compression;
use serde::{Deserialize, Serialize};

use super::{MetricDataError, Variant, WindowMeta, WindowRecord};

/// First bytes of every file.
pub const MAGIC: &[u8; 8] = b"GLINTMD\n";
/// `format` field of the header.
pub const FORMAT_NAME: &str = "glint-metric-data";
/// The version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// zlib level of the payloads (fixed, so files are byte-reproducible).
pub const ZLIB_LEVEL: u32 = 6;
/// The layout, as stored in every header's `doc` field.
pub const LAYOUT_DOC: &str = "magic b'GLINTMD\\n'; u32-LE header_len; header JSON; then \
records: u32-LE meta_len, meta JSON, u32-LE payload_len, zlib payload = gray u8[S*S], then per \
sample j = 0..K-1: depth u16-LE[S*S], shade u8[S*S]; samples 1.. are wrapping differences from \
sample 0. Depth codes: z = code * depth_unit_m (0 = background). See src/metric/data/format.rs.";

/// One array of a record, described in the header.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlaneSpec {
    /// Name (`gray`, `depth`, `shade`).
    pub name: String,
    /// NumPy dtype string (`|u1`, `<u2`).
    pub dtype: String,
    /// Shape per record.
    pub shape: Vec<usize>,
}

/// The file header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricDataHeader {
    /// [`FORMAT_NAME`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub version: u32,
    /// [`LAYOUT_DOC`].
    pub doc: String,
    /// Multi-object windows or single-object crops ('Ours-s').
    pub variant: Variant,
    /// Where T⁰ came from (`mopr` or `gt`).
    pub pose_source: String,
    /// The generating command line.
    pub command: String,
    /// The seed.
    pub seed: u64,
    /// glint version that wrote the file.
    pub glint_version: String,
    /// BOP object id of the part.
    pub obj_id: u32,
    /// Model diameter l_max, metres.
    pub diameter_m: f64,
    /// Window side S, px.
    pub window_px: u32,
    /// Camera image width, px.
    pub image_width: u32,
    /// Camera image height, px.
    pub image_height: u32,
    /// k', perturbations per window.
    pub perturbations: usize,
    /// K = k' + 1 samples per window (sample 0 = T⁰).
    pub samples_per_window: usize,
    /// ẽ.
    pub e_tilde: f64,
    /// Largest perturbation translation, metres.
    pub translation_max_m: f64,
    /// Largest perturbation rotation, radians.
    pub rotation_max_rad: f64,
    /// Fewest visible pixels of an object inside a window for it to count as contained.
    pub min_object_px: u32,
    /// Grid passes per image (each with its own seeded origin).
    pub grid_passes: u32,
    /// Metres per depth code.
    pub depth_unit_m: f64,
    /// The arrays of each record.
    pub planes: Vec<PlaneSpec>,
    /// Number of records.
    pub records: usize,
}

impl MetricDataHeader {
    /// The plane list of a file with window side `s` and `k` samples per window.
    pub fn planes_for(s: u32, k: usize) -> Vec<PlaneSpec> {
        let s = s as usize;
        vec![
            PlaneSpec { name: "gray".into(), dtype: "|u1".into(), shape: vec![s, s] },
            PlaneSpec { name: "depth".into(), dtype: "<u2".into(), shape: vec![k, s, s] },
            PlaneSpec { name: "shade".into(), dtype: "|u1".into(), shape: vec![k, s, s] },
        ]
    }

    fn pixels(&self) -> usize {
        self.window_px as usize * self.window_px as usize
    }
}

fn format_err(path: &Path, problem: impl Into<String>) -> MetricDataError {
    MetricDataError::Format { path: path.to_path_buf(), problem: problem.into() }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> MetricDataError + '_ {
    move |source| MetricDataError::Io { path: path.to_path_buf(), source }
}

fn push_u32(out: &mut Vec<u8>, n: usize, path: &Path, what: &str) -> Result<(), MetricDataError> {
    let n = u32::try_from(n).map_err(|_| format_err(path, format!("{what} over 4 GiB")))?;
    out.extend_from_slice(&n.to_le_bytes());
    Ok(())
}

/// Collects encoded records and writes the file on [`MetricDataWriter::finish`].
#[derive(Debug)]
pub struct MetricDataWriter {
    header: MetricDataHeader,
    path: std::path::PathBuf,
    records: Vec<u8>,
    count: usize,
}

impl MetricDataWriter {
    /// A writer of `header` (its `records` field is set on finish) to `path`.
    pub fn new(path: &Path, header: MetricDataHeader) -> Self {
        Self { header, path: path.to_path_buf(), records: Vec::new(), count: 0 }
    }

    /// The header being written.
    pub fn header(&self) -> &MetricDataHeader {
        &self.header
    }

    /// Encodes and appends one record.
    ///
    /// # Errors
    /// [`MetricDataError::Format`] when the record does not match the header's shapes.
    pub fn push(&mut self, record: &WindowRecord) -> Result<(), MetricDataError> {
        let (path, h) = (&self.path, &self.header);
        let (n, k) = (h.pixels(), h.samples_per_window);
        let shapes_ok = record.gray.len() == n
            && record.depth.len() == k
            && record.shade.len() == k
            && record.meta.samples.len() == k
            && record.depth.iter().all(|d| d.len() == n)
            && record.shade.iter().all(|s| s.len() == n);
        if !shapes_ok {
            return Err(format_err(path, "record does not match the header's window and samples"));
        }
        let mut raw = Vec::with_capacity(n * (1 + 3 * k));
        raw.extend_from_slice(&record.gray);
        for (j, (depth, shade)) in record.depth.iter().zip(&record.shade).enumerate() {
            if j == 0 {
                raw.extend(depth.iter().flat_map(|d| d.to_le_bytes()));
                raw.extend_from_slice(shade);
            } else {
                let d0 = record.depth[0].iter();
                raw.extend(
                    depth.iter().zip(d0).flat_map(|(d, b)| d.wrapping_sub(*b).to_le_bytes()),
                );
                raw.extend(shade.iter().zip(&record.shade[0]).map(|(s, b)| s.wrapping_sub(*b)));
            }
        }
        let mut enc = ZlibEncoder::new(Vec::new(), Compression::new(ZLIB_LEVEL));
        enc.write_all(&raw).map_err(io_err(path))?;
        let payload = enc.finish().map_err(io_err(path))?;
        let meta = serde_json::to_vec(&record.meta)
            .map_err(|e| format_err(path, format!("record meta: {e}")))?;
        push_u32(&mut self.records, meta.len(), path, "record meta")?;
        self.records.extend_from_slice(&meta);
        push_u32(&mut self.records, payload.len(), path, "record payload")?;
        self.records.extend_from_slice(&payload);
        self.count += 1;
        Ok(())
    }

    /// Records pushed so far.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether no record was pushed.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Writes `PATH.tmp` and renames it to the path; returns the bytes written.
    ///
    /// # Errors
    /// I/O, naming the file.
    pub fn finish(mut self) -> Result<u64, MetricDataError> {
        self.header.records = self.count;
        let header = serde_json::to_vec(&self.header)
            .map_err(|e| format_err(&self.path, format!("header: {e}")))?;
        let mut bytes = Vec::with_capacity(MAGIC.len() + 4 + header.len() + self.records.len());
        bytes.extend_from_slice(MAGIC);
        push_u32(&mut bytes, header.len(), &self.path, "header")?;
        bytes.extend_from_slice(&header);
        bytes.extend_from_slice(&self.records);
        let mut tmp = self.path.clone().into_os_string();
        tmp.push(".tmp");
        let tmp = std::path::PathBuf::from(tmp);
        std::fs::write(&tmp, &bytes).map_err(io_err(&tmp))?;
        std::fs::rename(&tmp, &self.path).map_err(io_err(&self.path))?;
        Ok(bytes.len() as u64)
    }
}

/// Reads bytes at a cursor, failing with the file's name on truncation.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], MetricDataError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| {
            format_err(self.path, format!("truncated: {what} at byte {} needs {n} bytes", self.at))
        })?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn u32(&mut self, what: &str) -> Result<usize, MetricDataError> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }
}

fn decode_payload(
    path: &Path,
    header: &MetricDataHeader,
    payload: &[u8],
    meta: WindowMeta,
) -> Result<WindowRecord, MetricDataError> {
    let (n, k) = (header.pixels(), header.samples_per_window);
    let expected = n * (1 + 3 * k);
    let mut raw = Vec::with_capacity(expected);
    ZlibDecoder::new(payload)
        .read_to_end(&mut raw)
        .map_err(|e| format_err(path, format!("record payload: {e}")))?;
    if raw.len() != expected {
        return Err(format_err(
            path,
            format!("payload has {} bytes, expected {expected}", raw.len()),
        ));
    }
    let gray = raw[..n].to_vec();
    let (mut depth, mut shade) = (Vec::with_capacity(k), Vec::with_capacity(k));
    for j in 0..k {
        let at = n + j * 3 * n;
        let d: Vec<u16> =
            raw[at..at + 2 * n].chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        let s = raw[at + 2 * n..at + 3 * n].to_vec();
        if j == 0 {
            depth.push(d);
            shade.push(s);
        } else {
            depth.push(d.iter().zip(&depth[0]).map(|(d, b)| d.wrapping_add(*b)).collect());
            shade.push(s.iter().zip(&shade[0]).map(|(s, b)| s.wrapping_add(*b)).collect());
        }
    }
    if meta.samples.len() != k {
        return Err(format_err(
            path,
            format!("record has {} samples, expected {k}", meta.samples.len()),
        ));
    }
    Ok(WindowRecord { meta, gray, depth, shade })
}

/// Reads a whole file.
///
/// # Errors
/// I/O; a wrong magic, format or version; truncation; shapes or counts that disagree with the
/// header — each naming the file.
pub fn read_metric_data(
    path: &Path,
) -> Result<(MetricDataHeader, Vec<WindowRecord>), MetricDataError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    let mut cur = Cursor { bytes: &bytes, at: 0, path };
    if cur.take(MAGIC.len(), "magic")? != MAGIC {
        return Err(format_err(path, "not a glint metric data file (bad magic)"));
    }
    let len = cur.u32("header length")?;
    let header: MetricDataHeader = serde_json::from_slice(cur.take(len, "header")?)
        .map_err(|e| format_err(path, format!("header: {e}")))?;
    if header.format != FORMAT_NAME || header.version != FORMAT_VERSION {
        return Err(format_err(
            path,
            format!(
                "{} version {} (this build reads {FORMAT_NAME} version {FORMAT_VERSION})",
                header.format, header.version
            ),
        ));
    }
    let mut records = Vec::with_capacity(header.records);
    while cur.at < bytes.len() {
        let len = cur.u32("record meta length")?;
        let meta: WindowMeta = serde_json::from_slice(cur.take(len, "record meta")?)
            .map_err(|e| format_err(path, format!("record {}: meta: {e}", records.len())))?;
        let len = cur.u32("record payload length")?;
        let payload = cur.take(len, "record payload")?;
        records.push(decode_payload(path, &header, payload, meta)?);
    }
    if records.len() != header.records {
        return Err(format_err(
            path,
            format!("header says {} records, file has {}", header.records, records.len()),
        ));
    }
    Ok((header, records))
}
