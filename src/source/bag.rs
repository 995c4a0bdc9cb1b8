//! ROS 2 bags stored as MCAP: `sensor_msgs/msg/Image` (mono8, mono16, rgb8, bgr8) and
//! `sensor_msgs/msg/CompressedImage` (JPEG, PNG) per camera, CDR-decoded with
//! `cdr-encoding`, paired by header stamp. A truncated bag is read as far as it goes;
//! a message that cannot be decoded is that frame's status.

use super::FrameError;
use crate::vision::colour::GreyFrom;
use crate::vision::image::{GreyFrame, StereoFrame};
use crate::vision::io::{decode_as, grey_from_mat};
use byteorder::{BigEndian, LittleEndian};
use opencv::core::{Mat, Vec3b};
use opencv::prelude::*;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The message types read as images.
pub const IMAGE_TYPE: &str = "sensor_msgs/msg/Image";
pub const COMPRESSED_TYPE: &str = "sensor_msgs/msg/CompressedImage";
/// Raw encodings decoded (others are named in the error).
pub const RAW_ENCODINGS: [&str; 4] = ["mono8", "mono16", "rgb8", "bgr8"];

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("cannot read bag {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file: {reason}")]
    NotMcap { path: String, reason: String },
    #[error("topic {topic} is not in the bag; its topics: {available}")]
    MissingTopic { topic: String, available: String },
    #[error("topic {topic} carries {found}, not {IMAGE_TYPE} or {COMPRESSED_TYPE}")]
    NotImages { topic: String, found: String },
    #[error("the bag has {count} image topics ({available}): name them with --left-topic and --right-topic")]
    AmbiguousTopics { count: usize, available: String },
}

/// One topic of a bag, for `inspect`.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicSummary {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: usize,
    pub first_ns: u64,
    pub last_ns: u64,
}

impl TopicSummary {
    /// Mean message rate over the topic's span (Hz).
    pub fn rate_hz(&self) -> Option<f64> {
        let span = (self.last_ns.saturating_sub(self.first_ns)) as f64 * 1e-9;
        (self.messages > 1 && span > 0.0).then(|| (self.messages - 1) as f64 / span)
    }
}

/// An image message kept encoded until its frame is processed.
#[derive(Debug, Clone)]
pub struct ImageMessage {
    /// Header stamp (ns since the epoch); the log time when the header has none.
    pub stamp_ns: u64,
    pub schema: String,
    /// The CDR payload, encapsulation header included.
    pub cdr: Vec<u8>,
}

/// A stereo pair of a bag, matched by stamp.
#[derive(Debug, Clone)]
pub struct BagPair {
    pub index: usize,
    /// From the first pair's left stamp.
    pub time_s: f64,
    pub stamp_ns: u64,
    pub left: ImageMessage,
    pub right: ImageMessage,
}

/// What a bag's two image topics give.
#[derive(Debug, Clone)]
pub struct Bag {
    pub topics: Vec<TopicSummary>,
    pub left_topic: String,
    pub right_topic: String,
    pub pairs: Vec<BagPair>,
    pub unpaired_left: usize,
    pub unpaired_right: usize,
    /// Where reading stopped early (a truncated or damaged bag), and why.
    pub stopped: Option<String>,
}

#[derive(Deserialize)]
struct Time {
    sec: i32,
    nanosec: u32,
}

/// CDR strings end in a NUL, so they are read owned.
#[derive(Deserialize)]
struct Header {
    stamp: Time,
    #[allow(dead_code)]
    frame_id: String,
}

/// CDR is positional: every field is read, used or not.
#[derive(Deserialize)]
#[allow(dead_code)]
struct RawImage<'a> {
    header: Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: &'a [u8],
}

#[derive(Deserialize)]
#[allow(dead_code)]
struct CompressedImage<'a> {
    header: Header,
    format: String,
    data: &'a [u8],
}

/// Decodes a CDR payload after its 4-byte encapsulation header (byte 1: 0 big-,
/// 1 little-endian).
fn cdr<'a, T: Deserialize<'a>>(payload: &'a [u8]) -> Result<T, String> {
    if payload.len() < 4 {
        return Err("shorter than a CDR header".into());
    }
    let body = &payload[4..];
    let r = match payload[1] {
        0 => cdr_encoding::from_bytes::<T, BigEndian>(body),
        1 => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        k => return Err(format!("CDR representation {k} (only plain CDR is read)")),
    };
    r.map(|(v, _)| v).map_err(|e| e.to_string())
}

fn stamp_ns(h: &Header) -> Option<u64> {
    (h.stamp.sec >= 0).then(|| h.stamp.sec as u64 * 1_000_000_000 + h.stamp.nanosec as u64)
}

/// Lists a bag's topics (as far as it can be read).
pub fn inspect(path: &Path) -> Result<(Vec<TopicSummary>, Option<String>), BagError> {
    let bytes = read(path)?;
    let mut topics: BTreeMap<String, TopicSummary> = BTreeMap::new();
    let stopped = for_each_message(path, &bytes, |m| {
        let t = topics
            .entry(m.topic.to_string())
            .or_insert_with(|| TopicSummary {
                topic: m.topic.to_string(),
                schema: m.schema.to_string(),
                encoding: m.encoding.to_string(),
                messages: 0,
                first_ns: m.log_time,
                last_ns: m.log_time,
            });
        t.messages += 1;
        t.first_ns = t.first_ns.min(m.log_time);
        t.last_ns = t.last_ns.max(m.log_time);
    })?;
    Ok((topics.into_values().collect(), stopped))
}

fn read(path: &Path) -> Result<Vec<u8>, BagError> {
    std::fs::read(path).map_err(|source| BagError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// A chunk declaring more than this uncompressed is not decompressed: a damaged or
/// hostile size field would otherwise be allocated as it stands (petabytes).
/// Recorders write chunks of kilobytes to a few megabytes.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// One message as the bag reader hands it on.
struct BagMessage<'a> {
    topic: &'a str,
    schema: &'a str,
    encoding: &'a str,
    log_time: u64,
    data: &'a [u8],
}

/// What the records so far have declared.
#[derive(Default)]
struct Declared {
    schemas: BTreeMap<u16, String>,
    /// Channel id → (topic, schema id, message encoding).
    channels: BTreeMap<u16, (String, u16, String)>,
}

/// Calls `f` on every message it can read; returns where and why it stopped early.
///
/// Chunks are decompressed here, bounded by their declared size, and their records
/// parsed with `mcap::parse_record` checking every length against what is left:
/// the `mcap` crate's own chunk reader allocates a damaged record length as it
/// stands (a one-byte flip in a chunk aborted the process on 5.9 PB).
fn for_each_message(
    path: &Path,
    bytes: &[u8],
    mut f: impl FnMut(&BagMessage),
) -> Result<Option<String>, BagError> {
    let records = mcap::read::LinearReader::new_with_options(
        bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| BagError::NotMcap {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut declared = Declared::default();
    let mut read = 0usize;
    for r in records {
        let r = match r {
            Ok(r) => r,
            Err(e) => return Ok(Some(format!("after {read} messages: {e}"))),
        };
        if let mcap::records::Record::Chunk { header, data } = &r {
            if header.uncompressed_size > MAX_CHUNK_BYTES {
                return Ok(Some(format!(
                    "after {read} messages: a chunk declares {} bytes uncompressed (over {} MiB)",
                    header.uncompressed_size,
                    MAX_CHUNK_BYTES >> 20
                )));
            }
            let raw = match decompress(&header.compression, data, header.uncompressed_size as usize)
            {
                Ok(raw) => raw,
                Err(e) => return Ok(Some(format!("after {read} messages: chunk: {e}"))),
            };
            let mut at = 0usize;
            while at < raw.len() {
                let Some((op, body, next)) = split_record(&raw, at) else {
                    return Ok(Some(format!(
                        "after {read} messages: a record in a chunk runs past its end"
                    )));
                };
                at = next;
                match mcap::parse_record(op, body) {
                    Ok(inner) => read += take(&mut declared, &inner, &mut f),
                    Err(e) => return Ok(Some(format!("after {read} messages: {e}"))),
                }
            }
        } else {
            read += take(&mut declared, &r, &mut f);
        }
    }
    Ok(None)
}

/// One record: schemas and channels are remembered, a message on a known channel is
/// handed to `f`. Returns the messages handed on (0 or 1).
fn take(
    declared: &mut Declared,
    r: &mcap::records::Record,
    f: &mut impl FnMut(&BagMessage),
) -> usize {
    use mcap::records::Record;
    match r {
        Record::Schema { header, .. } => {
            declared.schemas.insert(header.id, header.name.clone());
            0
        }
        Record::Channel(c) => {
            declared.channels.insert(
                c.id,
                (c.topic.clone(), c.schema_id, c.message_encoding.clone()),
            );
            0
        }
        Record::Message { header, data } => {
            let Some((topic, schema_id, encoding)) = declared.channels.get(&header.channel_id)
            else {
                return 0;
            };
            let schema = declared
                .schemas
                .get(schema_id)
                .map(String::as_str)
                .unwrap_or("");
            f(&BagMessage {
                topic,
                schema,
                encoding,
                log_time: header.log_time,
                data,
            });
            1
        }
        _ => 0,
    }
}

/// The record at `at` of a decompressed chunk: opcode, body, and where the next
/// begins; `None` when its length runs past the end.
fn split_record(raw: &[u8], at: usize) -> Option<(u8, &[u8], usize)> {
    let op = *raw.get(at)?;
    let len = u64::from_le_bytes(raw.get(at + 1..at + 9)?.try_into().ok()?);
    let start = at + 9;
    let end = start.checked_add(usize::try_from(len).ok()?)?;
    Some((op, raw.get(start..end)?, end))
}

/// A chunk's records, decompressed to at most `size` bytes (and exactly that many).
fn decompress(compression: &str, data: &[u8], size: usize) -> Result<Vec<u8>, String> {
    let raw = match compression {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size).map_err(|e| format!("zstd: {e}"))?,
        "lz4" => {
            use std::io::Read;
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(data)
                .map_err(|e| format!("lz4: {e}"))?
                .take(size as u64 + 1)
                .read_to_end(&mut out)
                .map_err(|e| format!("lz4: {e}"))?;
            out
        }
        other => return Err(format!("compression `{other}` is not read")),
    };
    if raw.len() != size {
        return Err(format!("{} bytes decompressed, {size} declared", raw.len()));
    }
    Ok(raw)
}

/// Opens a bag's two image topics (`None`: the two image topics it has, the one
/// named `left` first) and pairs their messages by stamp, exactly or to the nearest
/// within `tolerance_ms`.
pub fn open(
    path: &Path,
    left: Option<&str>,
    right: Option<&str>,
    tolerance_ms: f64,
) -> Result<Bag, BagError> {
    let (topics, _) = inspect(path)?;
    let available = || {
        topics
            .iter()
            .map(|t| format!("{} ({})", t.topic, t.schema))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let images: Vec<&TopicSummary> = topics
        .iter()
        .filter(|t| t.schema == IMAGE_TYPE || t.schema == COMPRESSED_TYPE)
        .collect();
    let (left_topic, right_topic) = match (left, right) {
        (Some(l), Some(r)) => (l.to_string(), r.to_string()),
        _ if images.len() == 2 => {
            let (a, b) = (&images[0].topic, &images[1].topic);
            if b.contains("left") && !a.contains("left") {
                (b.clone(), a.clone())
            } else {
                (a.clone(), b.clone())
            }
        }
        _ => {
            return Err(BagError::AmbiguousTopics {
                count: images.len(),
                available: available(),
            })
        }
    };
    for topic in [&left_topic, &right_topic] {
        match topics.iter().find(|t| &t.topic == topic) {
            None => {
                return Err(BagError::MissingTopic {
                    topic: topic.clone(),
                    available: available(),
                })
            }
            Some(t) if t.schema != IMAGE_TYPE && t.schema != COMPRESSED_TYPE => {
                return Err(BagError::NotImages {
                    topic: topic.clone(),
                    found: t.schema.clone(),
                })
            }
            Some(_) => {}
        }
    }
    let bytes = read(path)?;
    let (mut lefts, mut rights) = (Vec::new(), Vec::new());
    let stopped = for_each_message(path, &bytes, |m| {
        let side = if m.topic == left_topic {
            &mut lefts
        } else if m.topic == right_topic {
            &mut rights
        } else {
            return;
        };
        let stamp = message_stamp(m.data).unwrap_or(m.log_time);
        side.push(ImageMessage {
            stamp_ns: stamp,
            schema: m.schema.to_string(),
            cdr: m.data.to_vec(),
        });
    })?;
    let (pairs, unpaired_left, unpaired_right) = pair(lefts, rights, tolerance_ms);
    Ok(Bag {
        topics,
        left_topic,
        right_topic,
        pairs,
        unpaired_left,
        unpaired_right,
        stopped,
    })
}

/// The header stamp of an image message, if it decodes.
fn message_stamp(payload: &[u8]) -> Option<u64> {
    #[derive(Deserialize)]
    struct HeaderOnly {
        header: Header,
    }
    let h: HeaderOnly = cdr(payload).ok()?;
    stamp_ns(&h.header)
}

/// Matches left and right messages by stamp: each left to the nearest unused right
/// within the tolerance, in time order.
fn pair(
    mut lefts: Vec<ImageMessage>,
    mut rights: Vec<ImageMessage>,
    tolerance_ms: f64,
) -> (Vec<BagPair>, usize, usize) {
    lefts.sort_by_key(|m| m.stamp_ns);
    rights.sort_by_key(|m| m.stamp_ns);
    let tol_ns = (tolerance_ms.max(0.0) * 1e6).round() as u64;
    let mut used = vec![false; rights.len()];
    let mut pairs = Vec::new();
    let mut unpaired_left = 0;
    let mut j = 0;
    let origin = lefts.first().map(|m| m.stamp_ns).unwrap_or(0);
    for l in lefts {
        while j < rights.len() && rights[j].stamp_ns + tol_ns < l.stamp_ns {
            j += 1;
        }
        let best = (j..rights.len())
            .take_while(|&k| rights[k].stamp_ns <= l.stamp_ns + tol_ns)
            .filter(|&k| !used[k])
            .min_by_key(|&k| rights[k].stamp_ns.abs_diff(l.stamp_ns));
        match best {
            Some(k) => {
                used[k] = true;
                pairs.push(BagPair {
                    index: pairs.len(),
                    time_s: (l.stamp_ns.saturating_sub(origin)) as f64 * 1e-9,
                    stamp_ns: l.stamp_ns,
                    left: l,
                    right: rights[k].clone(),
                });
            }
            None => unpaired_left += 1,
        }
    }
    let unpaired_right = used.iter().filter(|u| !**u).count();
    (pairs, unpaired_left, unpaired_right)
}

/// Why an image message cannot be used: the reason names the encoding or the
/// sizes. An image larger than the rig's is `size_mismatch`, as in a folder; any
/// other `unreadable_image`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DecodeError(pub String, pub FrameError);

impl DecodeError {
    fn unreadable(reason: String) -> Self {
        DecodeError(reason, FrameError::UnreadableImage)
    }
}

impl From<DecodeError> for FrameError {
    fn from(e: DecodeError) -> Self {
        e.1
    }
}

/// Decodes one image message to grey, refusing one larger than `max` before its
/// pixels are touched.
pub fn decode(m: &ImageMessage, how: GreyFrom, max: (u32, u32)) -> Result<GreyFrame, DecodeError> {
    let too_large = |w: u32, h: u32| {
        DecodeError(
            format!("{w}x{h} is larger than the rig's {}x{}", max.0, max.1),
            FrameError::TooLarge,
        )
    };
    if m.schema == COMPRESSED_TYPE {
        let c: CompressedImage = cdr(&m.cdr).map_err(DecodeError::unreadable)?;
        let format = c.format.to_ascii_lowercase();
        if !(format.contains("jpeg") || format.contains("jpg") || format.contains("png")) {
            return Err(DecodeError::unreadable(format!(
                "compressed format `{}` (JPEG and PNG are read)",
                c.format
            )));
        }
        return decode_as(c.data, how, max.0, max.1).map_err(|e| {
            let frame = FrameError::from(e);
            DecodeError(e.to_string(), frame)
        });
    }
    let r: RawImage = cdr(&m.cdr).map_err(DecodeError::unreadable)?;
    if r.width > max.0 || r.height > max.1 {
        return Err(too_large(r.width, r.height));
    }
    let (w, h, step) = (r.width as usize, r.height as usize, r.step as usize);
    let bytes_per_pixel = match r.encoding.as_str() {
        "mono8" => 1,
        "mono16" => 2,
        "rgb8" | "bgr8" => 3,
        other => {
            return Err(DecodeError::unreadable(format!(
                "image encoding `{other}` (read: {})",
                RAW_ENCODINGS.join(", ")
            )))
        }
    };
    if step < w * bytes_per_pixel || r.data.len() < step * h {
        return Err(DecodeError::unreadable(format!(
            "{w}x{h} {} needs {} bytes in rows of {step}, got {}",
            r.encoding,
            step * h,
            r.data.len()
        )));
    }
    let row = |y: usize| &r.data[y * step..y * step + w * bytes_per_pixel];
    match r.encoding.as_str() {
        "mono8" if how == GreyFrom::Luminance => Ok(GreyFrame {
            data: (0..h).flat_map(|y| row(y).iter().copied()).collect(),
            width: w,
            height: h,
        }),
        "mono16" if how == GreyFrom::Luminance => {
            // The high byte: 16-bit grey scaled to 8 bits.
            let hi = if r.is_bigendian != 0 { 0 } else { 1 };
            Ok(GreyFrame {
                data: (0..h)
                    .flat_map(|y| row(y).chunks_exact(2).map(move |p| p[hi]))
                    .collect(),
                width: w,
                height: h,
            })
        }
        "mono8" | "mono16" => Err(DecodeError::unreadable(format!(
            "`{}` is grey: --channel and --colour need a colour image",
            r.encoding
        ))),
        _ => {
            // Colour: BGR as OpenCV holds it, then grey as `how` says.
            let mut bgr = Vec::with_capacity(w * h);
            for y in 0..h {
                for p in row(y).chunks_exact(3) {
                    bgr.push(if r.encoding == "rgb8" {
                        Vec3b::from([p[2], p[1], p[0]])
                    } else {
                        Vec3b::from([p[0], p[1], p[2]])
                    });
                }
            }
            let mat = Mat::new_rows_cols_with_data(h as i32, w as i32, &bgr)
                .and_then(|m| m.try_clone())
                .map_err(|e| DecodeError::unreadable(e.to_string()))?;
            grey_from_mat(&mat, how)
                .ok_or_else(|| DecodeError::unreadable("colour conversion failed".into()))
        }
    }
}

/// Both images of a pair.
pub fn decode_pair(
    p: &BagPair,
    how: GreyFrom,
    max: (u32, u32),
) -> Result<StereoFrame, DecodeError> {
    Ok(StereoFrame {
        left: decode(&p.left, how, max)?,
        right: decode(&p.right, how, max)?,
    })
}
