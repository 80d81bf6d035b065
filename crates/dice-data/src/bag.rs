//! ROS 2 bags in MCAP storage (the default since ROS 2 Iron), read as a stream
//! (records in file order, chunks decompressed one at a time, never the whole
//! bag in memory), for `dice labels`: the frames of an image topic written as
//! PNG files into a data set directory, and two pose topics, the ground truth
//! and the estimate, which are then associated and labelled as a TUM
//! sequence's ([`crate::tum`]; the default mount is `forward`).
//!
//! Messages are CDR-encoded (`ros2msg` schemas, `cdr` message encoding):
//! - images: `sensor_msgs/msg/Image` (mono8, mono16, rgb8, bgr8, rgba8, bgra8)
//!   or `sensor_msgs/msg/CompressedImage` (jpeg, png; its bytes are kept as they are);
//! - poses: `geometry_msgs/msg/PoseStamped`, `nav_msgs/msg/Odometry` (its pose) or
//!   `geometry_msgs/msg/TransformStamped` (parent from child);
//!
//! each stamped with its header's stamp.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use nalgebra::{Isometry3, Quaternion, Translation3};

use crate::tum::{Recording, StampedPose};
use crate::{DataError, FileError};

/// The three topics a bag is read with.
#[derive(Clone, Debug)]
pub struct BagTopics {
    /// The camera's images.
    pub image: String,
    /// The ground-truth poses.
    pub groundtruth: String,
    /// The estimated poses.
    pub estimate: String,
}

/// Image message types dice reads.
pub(crate) const IMAGE_TYPES: [&str; 2] = ["sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"];
/// Pose message types dice reads.
const POSE_TYPES: [&str; 3] =
    ["geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped"];

/// Whether `path` is a bag: an `.mcap` file, or a rosbag2 directory (metadata.yaml, and
/// no sequence's files beside it), whether or not it holds the one `.mcap` file dice
/// reads ([`mcap_file`] says).
pub fn is_bag(path: &Path) -> bool {
    path.is_file() && is_mcap(path)
        || path.is_dir() && path.join("metadata.yaml").is_file() && !crate::tum::is_sequence(path)
}

fn is_mcap(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

/// The MCAP file of `path`: itself, or the one `*.mcap` of a rosbag2 directory.
pub fn mcap_file(path: &Path) -> Result<PathBuf, FileError> {
    if path.is_file() && is_mcap(path) {
        return Ok(path.to_path_buf());
    }
    if path.is_dir() && path.join("metadata.yaml").is_file() {
        let mut found: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| FileError::Io(path.to_path_buf(), e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| is_mcap(p))
            .collect();
        found.sort();
        return match found.len() {
            1 => Ok(found.remove(0)),
            0 => Err(FileError::File(path.to_path_buf(), "a rosbag2 directory without an .mcap file".into())),
            n => Err(FileError::File(path.to_path_buf(), format!("{n} .mcap files; dice reads a bag of one"))),
        };
    }
    Err(FileError::File(path.to_path_buf(), "not a bag (an .mcap file or a rosbag2 directory holding one)".into()))
}

/// A little CDR reader: primitives aligned to their size from the payload's start.
pub(crate) struct Cdr<'a> {
    data: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    pub(crate) fn new(data: &'a [u8]) -> Result<Self, String> {
        match data {
            [0, 0, _, _, ..] => Ok(Cdr { data: &data[4..], pos: 0, little: false }),
            [0, 1, _, _, ..] => Ok(Cdr { data: &data[4..], pos: 0, little: true }),
            _ => Err("not a CDR message (its encapsulation header is not CDR_LE or CDR_BE)".into()),
        }
    }

    pub(crate) fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        self.pos = self.pos.div_ceil(align) * align;
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| format!("the message ends early ({} bytes)", self.data.len() + 4))?;
        let bytes = &self.data[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    /// The offset, from the payload's start, of what comes next when aligned to `align`.
    pub(crate) fn aligned_offset(&self, align: usize) -> usize {
        self.pos.div_ceil(align) * align
    }

    /// Whether the payload is little-endian.
    pub(crate) fn is_little_endian(&self) -> bool {
        self.little
    }

    pub(crate) fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    pub(crate) fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    pub(crate) fn f64(&mut self) -> Result<f64, String> {
        let b: [u8; 8] = self.take(8, 8)?.try_into().expect("8 bytes");
        Ok(if self.little { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    /// A sequence of bytes: its length, then the bytes.
    pub(crate) fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n, 1)
    }

    /// A string: its length with the closing NUL, then the bytes.
    pub(crate) fn string(&mut self) -> Result<String, String> {
        let b = self.bytes()?;
        Ok(String::from_utf8_lossy(b.strip_suffix(&[0]).unwrap_or(b)).into_owned())
    }

    /// std_msgs/Header: the stamp (int32 sec, uint32 nanosec) in seconds; the frame id skipped.
    pub(crate) fn header(&mut self) -> Result<f64, String> {
        let sec = self.u32()? as i32;
        let nanosec = self.u32()?;
        self.string()?;
        Ok(f64::from(sec) + f64::from(nanosec) * 1e-9)
    }

    /// geometry_msgs/Point or Vector3 then Quaternion (x, y, z, w): a pose.
    pub(crate) fn pose(&mut self) -> Result<Isometry3<f64>, String> {
        let t = Translation3::new(self.f64()?, self.f64()?, self.f64()?);
        let (x, y, z, w) = (self.f64()?, self.f64()?, self.f64()?, self.f64()?);
        let q = crate::tum::unit_quaternion(Quaternion::new(w, x, y, z))?;
        if !t.vector.iter().all(|v| v.is_finite()) {
            return Err("its position is not finite".into());
        }
        Ok(Isometry3::from_parts(t, q))
    }
}

/// A stamped pose from a pose message of `schema`.
fn decode_pose(schema: &str, data: &[u8]) -> Result<StampedPose, String> {
    let mut c = Cdr::new(data)?;
    let t = c.header()?;
    if schema != "geometry_msgs/msg/PoseStamped" {
        c.string()?; // Odometry's and TransformStamped's child_frame_id
    }
    Ok(StampedPose { t, pose: c.pose()? })
}

/// A frame from an image message of `schema`: its stamp, the file's extension and bytes.
pub(crate) fn decode_image(schema: &str, data: &[u8]) -> Result<(f64, &'static str, Vec<u8>), String> {
    let mut c = Cdr::new(data)?;
    let t = c.header()?;
    if schema == "sensor_msgs/msg/CompressedImage" {
        let format = c.string()?;
        let bytes = c.bytes()?.to_vec();
        let f = format.to_ascii_lowercase();
        let ext = if f.contains("png") {
            "png"
        } else if f.contains("jpeg") || f.contains("jpg") {
            "jpg"
        } else {
            return Err(format!("compressed image format `{format}`: dice reads jpeg and png"));
        };
        return Ok((t, ext, bytes));
    }
    let (height, width) = (c.u32()? as usize, c.u32()? as usize);
    let encoding = c.string()?;
    let big_endian = c.u8()? != 0;
    let step = c.u32()? as usize;
    let pixels = c.bytes()?;
    let channels = match encoding.as_str() {
        "mono8" => 1,
        "mono16" => 2,
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        other => return Err(format!("image encoding `{other}`: dice reads mono8, mono16, rgb8, bgr8, rgba8, bgra8")),
    };
    let row = width * channels;
    if width == 0 || height == 0 || step < row || pixels.len() < step * (height - 1) + row {
        return Err(format!("a {width}×{height} {encoding} image with step {step} and {} bytes", pixels.len()));
    }
    let mut packed = Vec::with_capacity(row * height);
    for y in 0..height {
        packed.extend_from_slice(&pixels[y * step..y * step + row]);
    }
    let (w, h) = (width as u32, height as u32);
    let image = match encoding.as_str() {
        "mono8" => image::DynamicImage::ImageLuma8(image::GrayImage::from_raw(w, h, packed).expect("sized")),
        "mono16" => {
            let v = packed
                .chunks_exact(2)
                .map(|b| if big_endian { u16::from_be_bytes([b[0], b[1]]) } else { u16::from_le_bytes([b[0], b[1]]) });
            image::DynamicImage::ImageLuma16(image::ImageBuffer::from_raw(w, h, v.collect()).expect("sized"))
        }
        "rgb8" | "bgr8" | "rgba8" | "bgra8" => {
            if encoding.starts_with("bgr") {
                packed.chunks_exact_mut(channels).for_each(|p| p.swap(0, 2));
            }
            if channels == 3 {
                image::DynamicImage::ImageRgb8(image::RgbImage::from_raw(w, h, packed).expect("sized"))
            } else {
                image::DynamicImage::ImageRgba8(image::RgbaImage::from_raw(w, h, packed).expect("sized"))
            }
        }
        _ => unreachable!("checked above"),
    };
    let mut png = Vec::new();
    image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(|e| e.to_string())?;
    Ok((t, "png", png))
}

/// What a topic of the bag is: its message type, and how many messages it has.
#[derive(Debug)]
pub(crate) struct Topic {
    pub(crate) schema: String,
    pub(crate) messages: u64,
}

/// Every record of the MCAP file `path`, in file order, handed to `each` (the records
/// of a chunk in place of the chunk). Every length the file claims is checked before
/// anything is allocated for it: a record against what is left of the file, a record
/// inside a chunk against the bytes its decompressor actually gave and against
/// [`frame_limit`], a chunk's claimed size against [`chunk_limit`] ([`chunk_records`]).
/// A chunk is checked against its CRC and its size before its records are read, and the
/// data and summary sections against theirs.
pub(crate) fn records(
    path: &Path,
    mut each: impl FnMut(mcap::records::Record<'_>) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let mut file = dice_core::open_regular(path)?;
    let err = |m: String| DataError::from(FileError::File(path.to_path_buf(), m));
    let length = file.metadata().map_err(|e| DataError::from(FileError::Io(path.to_path_buf(), e)))?.len();
    let options = LinearReaderOptions::default()
        .with_record_length_limit(usize::try_from(length).unwrap_or(usize::MAX))
        .with_emit_chunks(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true);
    let mut reader = LinearReader::new_with_options(options);
    let mut consumed: u64 = 0;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| err(format!("not a readable MCAP file (truncated?): {e}")))? {
            LinearReadEvent::ReadRequest(need) => {
                let left = length - consumed;
                if need as u64 > left {
                    return Err(err(format!(
                        "not a readable MCAP file: a record needs {need} more bytes at byte {consumed} and the file \
                         has {left} left (truncated, or a length that is not true)"
                    )));
                }
                let n = file
                    .read(reader.insert(need))
                    .map_err(|e| DataError::from(FileError::Io(path.to_path_buf(), e)))?;
                consumed += n as u64;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let malformed = |e| {
                    err(format!(
                        "a malformed record of opcode {opcode:#04x} ({} bytes) before byte {consumed}: {e}",
                        data.len()
                    ))
                };
                match mcap::parse_record(opcode, data).map_err(malformed)? {
                    mcap::records::Record::Chunk { header, data } => {
                        chunk_records(&header, &data, length, &err, &mut each)?
                    }
                    record => each(record)?,
                }
            }
        }
    }
    if consumed < length {
        return Err(err(format!(
            "not a valid MCAP file: {} bytes follow its closing magic at byte {consumed}",
            length - consumed
        )));
    }
    Ok(())
}

/// The largest record a chunk of a bag of `length` bytes may decompress to, and the
/// most bytes a frame of it may decode to: 32 MiB (a raw 4K RGBA frame is 33.2 MB), or
/// 16 times the bag's length where that is more (camera frames compress by a few times,
/// not by thousands), and at most the 512 MiB of any frame: what a record or a frame
/// takes in memory is bounded by its file, not by a decompressor (zstd, or a PNG inside
/// zstd, turns a few bytes into gigabytes).
pub fn frame_limit(length: u64) -> u64 {
    (32u64 << 20).max(length.saturating_mul(16)).min(crate::frames::MAX_DECODED_BYTES)
}

/// The largest size a chunk of a bag of `length` bytes may claim decompressed: 256 MiB
/// (a writer's chunks are a few MiB), or 64 times the bag's length where that is more;
/// checked on the claim, before a byte is decompressed.
fn chunk_limit(length: u64) -> u64 {
    (256u64 << 20).max(length.saturating_mul(64))
}

/// A decoder of a chunk's `compression` (none, `zstd` or `lz4`) over its compressed bytes.
fn chunk_decoder<'a>(compression: &str, data: &'a [u8]) -> Result<Box<dyn Read + 'a>, String> {
    Ok(match compression {
        "" => Box::new(data),
        "zstd" => Box::new(zstd::stream::read::Decoder::with_buffer(data).map_err(|e| format!("zstd: {e}"))?),
        "lz4" => Box::new(Lz4Frames { decoder: Some(lz4::Decoder::new(data).map_err(|e| format!("lz4: {e}"))?) }),
        other => {
            let shown: String = other.chars().take(40).collect();
            let more = if other.chars().count() > 40 { "…" } else { "" };
            return Err(format!("compressed as {shown:?}{more}, which dice does not read (zstd or lz4)"));
        }
    })
}

/// lz4 frames one after another, as a chunk may hold them, decoded as one stream: lz4's
/// decoder reads no byte past its frame's end, where the next frame starts; a frame cut
/// short is an error (its `finish`).
struct Lz4Frames<'a> {
    decoder: Option<lz4::Decoder<&'a [u8]>>,
}

impl Read for Lz4Frames<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while let Some(decoder) = self.decoder.as_mut() {
            let n = decoder.read(buf)?;
            if n > 0 || buf.is_empty() {
                return Ok(n);
            }
            let (rest, finished) = self.decoder.take().expect("decoding").finish();
            finished?;
            if !rest.is_empty() {
                self.decoder = Some(lz4::Decoder::new(rest)?);
            }
        }
        Ok(0)
    }
}

/// The records of one chunk, handed to `each`, read in two passes over its
/// decompressed stream: the first checks the stream's length and CRC against the
/// chunk's header through a fixed 64 KiB buffer, the second reads record by record,
/// each record's bytes read through `Read::take`, so that what is allocated is what the
/// decompressor gave.
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    bag_length: u64,
    err: &impl Fn(String) -> DataError,
    each: &mut impl FnMut(mcap::records::Record<'_>) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let bad = |m: String| {
        err(format!(
            "not a valid MCAP file: the chunk whose messages start at log time {} ns {m}",
            header.message_start_time
        ))
    };
    let at = |e: std::io::Error| bad(format!("does not decompress: {e}"));
    let (size, limit) = (header.uncompressed_size, frame_limit(bag_length));
    if size > chunk_limit(bag_length) {
        return Err(bad(format!(
            "claims {size} bytes decompressed, more than the {} dice decompresses from a bag of this size \
             (64 times the file, at least 256 MiB)",
            chunk_limit(bag_length)
        )));
    }
    let mut decoder = chunk_decoder(&header.compression, data).map_err(bad)?;
    let (mut hasher, mut buffer, mut total) = (crc32fast::Hasher::new(), vec![0u8; 64 << 10], 0u64);
    loop {
        let n = decoder.read(&mut buffer).map_err(at)?;
        if n == 0 {
            break;
        }
        total += n as u64;
        if total > size {
            return Err(bad(format!("decompresses to more than the {size} bytes its header claims")));
        }
        hasher.update(&buffer[..n]);
    }
    if total != size {
        return Err(bad(format!("decompresses to {total} bytes where its header claims {size}")));
    }
    let crc = hasher.finalize();
    if header.uncompressed_crc != 0 && crc != header.uncompressed_crc {
        return Err(bad(format!(
            "has the CRC {crc:#010x} where its header records {:#010x} (corrupt)",
            header.uncompressed_crc
        )));
    }
    let mut decoder = chunk_decoder(&header.compression, data).map_err(bad)?;
    let mut left = size;
    let mut record = Vec::new();
    while left > 0 {
        if left < 9 {
            return Err(bad(format!("ends in {left} bytes that are no record (an opcode and a length take 9)")));
        }
        let mut opcode_len = [0u8; 9];
        decoder.read_exact(&mut opcode_len).map_err(at)?;
        let len = u64::from_le_bytes(opcode_len[1..].try_into().expect("8 bytes"));
        left -= 9;
        if len > left {
            return Err(bad(format!(
                "holds a record of {len} bytes with {left} bytes of the chunk left (a length that is not true)"
            )));
        }
        if len > limit {
            return Err(bad(format!(
                "holds a record of {len} bytes, more than the {limit} dice reads from a bag of this size \
                 (16 times the file, at least 32 MiB, at most 512 MiB)"
            )));
        }
        // The first pass counted the stream's bytes: `len` of them are there to read.
        record.clear();
        record.reserve_exact(len as usize);
        (&mut decoder).take(len).read_to_end(&mut record).map_err(at)?;
        if record.len() as u64 != len {
            return Err(bad(format!("ends inside a record of {len} bytes, {} of them there", record.len())));
        }
        left -= len;
        // A chunk holds schemas, channels and messages (MCAP's specification), and
        // records of opcodes dice does not know; a chunk, header or index inside one is corrupt.
        use mcap::records::Record;
        match mcap::parse_record(opcode_len[0], &record) {
            Ok(r @ (Record::Schema { .. } | Record::Channel(_) | Record::Message { .. } | Record::Unknown { .. })) => {
                each(r)?
            }
            Ok(_) => {
                return Err(bad(format!(
                    "holds a record of opcode {:#04x}, which belongs outside chunks",
                    opcode_len[0]
                )));
            }
            Err(e) => {
                return Err(bad(format!(
                    "holds a malformed record of opcode {:#04x} ({len} bytes): {e}",
                    opcode_len[0]
                )));
            }
        }
    }
    Ok(())
}
/// What streaming a bag found: every topic with its type and message count, in the
/// order the bag declares them, the header's profile and the largest channel id.
pub(crate) struct Streamed {
    pub(crate) topics: Vec<(String, Topic)>,
    pub(crate) profile: String,
    pub(crate) max_channel_id: u16,
    /// The first record of an opcode dice does not know, if any.
    pub(crate) unknown_opcode: Option<u8>,
}

/// Streams the MCAP file `path`, calling `on_message(topic, schema, n, data)` for the
/// n-th message (from 1) of each topic in `wanted`.
pub(crate) fn stream(
    path: &Path,
    wanted: &[&str],
    mut on_message: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), DataError>,
) -> Result<Streamed, DataError> {
    let mut schemas: HashMap<u16, String> = HashMap::new();
    // Channel id → index into `seen`.
    let mut channels: HashMap<u16, usize> = HashMap::new();
    let mut found = Streamed { topics: Vec::new(), profile: String::new(), max_channel_id: 0, unknown_opcode: None };
    let bad = |m: String| DataError::from(FileError::File(path.to_path_buf(), format!("not a valid MCAP file: {m}")));
    records(path, |record| {
        match record {
            mcap::records::Record::Header(h) => found.profile = h.profile,
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            mcap::records::Record::Channel(c) => {
                if c.schema_id != 0 && !schemas.contains_key(&c.schema_id) {
                    return Err(bad(format!(
                        "the channel {} ({}) names the schema {}, which no schema record before it declares",
                        c.id, c.topic, c.schema_id
                    )));
                }
                // The summary section repeats each channel: the same id must say the same.
                if let Some(&k) = channels.get(&c.id)
                    && found.topics[k].0 != c.topic
                {
                    return Err(bad(format!(
                        "the channel id {} is declared twice, for {} and for {}",
                        c.id, found.topics[k].0, c.topic
                    )));
                }
                let seen = &mut found.topics;
                let k = match seen.iter().position(|(t, _)| *t == c.topic) {
                    Some(k) => k,
                    None => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_else(|| "(no schema)".into());
                        seen.push((c.topic.clone(), Topic { schema, messages: 0 }));
                        seen.len() - 1
                    }
                };
                channels.insert(c.id, k);
                found.max_channel_id = found.max_channel_id.max(c.id);
            }
            mcap::records::Record::Message { header, data } => {
                let Some(&k) = channels.get(&header.channel_id) else {
                    return Err(bad(format!(
                        "a message (log time {} ns) on the channel id {}, which no channel record before it declares",
                        header.log_time, header.channel_id
                    )));
                };
                let (topic, info) = &mut found.topics[k];
                info.messages += 1;
                if wanted.contains(&topic.as_str()) {
                    on_message(topic, &info.schema, info.messages, &data)?;
                }
            }
            mcap::records::Record::Unknown { opcode, .. } => {
                found.unknown_opcode.get_or_insert(opcode);
            }
            _ => {}
        }
        Ok(())
    })?;
    Ok(found)
}

/// The topics the summary section of the MCAP file `path` declares, each with its type
/// and, where the summary has statistics, its message count (else `u64::MAX`, unknown),
/// read from the file's end without streaming its data; `None` where the file has no
/// summary section, or one that does not repeat the channels and their schemas, or one
/// over [`SUMMARY_LIMIT`]. The footer (the 29 bytes before the closing magic) gives
/// where it starts; the section is checked against the footer's CRC, and every record
/// length against the section before the record is read.
/// Largest summary section (with its offsets) [`summary_topics`] reads.
const SUMMARY_LIMIT: u64 = 16 << 20;

pub(crate) fn summary_topics(path: &Path) -> Result<Option<Vec<(String, Topic)>>, DataError> {
    use std::io::{Seek, SeekFrom};
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let io = |e: std::io::Error| DataError::from(FileError::Io(path.to_path_buf(), e));
    let bad = |m: String| DataError::from(FileError::File(path.to_path_buf(), format!("not a valid MCAP file: {m}")));
    let mut file = dice_core::open_regular(path)?;
    let length = file.metadata().map_err(io)?.len();
    if length < (MAGIC.len() * 2 + 29) as u64 {
        return Ok(None); // too short for a footer: the stream will say what is wrong
    }
    let footer_at = length - 8 - 29;
    let mut tail = [0u8; 37];
    file.seek(SeekFrom::Start(footer_at)).map_err(io)?;
    file.read_exact(&mut tail).map_err(io)?;
    if tail[0] != 0x02 || &tail[29..] != MAGIC {
        return Ok(None);
    }
    let word = |at: usize| u64::from_le_bytes(tail[at..at + 8].try_into().expect("8 bytes"));
    let (record_length, start, offsets) = (word(1), word(9), word(17));
    let crc = u32::from_le_bytes(tail[25..29].try_into().expect("4 bytes"));
    if record_length != 20 {
        return Err(bad(format!("its footer record is {record_length} bytes long, not 20")));
    }
    if start == 0 {
        return Ok(None);
    }
    let end = if offsets != 0 { offsets } else { footer_at };
    if start > end || end > footer_at {
        return Err(bad(format!("its footer puts the summary section at bytes {start}..{end} of {length}")));
    }
    // A summary is the channels, schemas and indexes: kilobytes. One far larger is left
    // to the stream, which reads the file record by record.
    if footer_at - start > SUMMARY_LIMIT {
        return Ok(None);
    }
    let mut summary = vec![0u8; (footer_at - start) as usize];
    file.seek(SeekFrom::Start(start)).map_err(io)?;
    file.read_exact(&mut summary).map_err(io)?;
    // The CRC runs from the section's start through the footer's summary_offset_start.
    if crc != 0 {
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&summary);
        hasher.update(&tail[..25]);
        if hasher.finalize() != crc {
            return Err(bad("its summary section does not match its CRC".into()));
        }
    }
    let section = &summary[..(end - start) as usize];
    let (mut schemas, mut channels, mut counts) = (HashMap::new(), Vec::new(), None);
    let mut at = 0usize;
    while at < section.len() {
        if section.len() - at < 9 {
            return Err(bad(format!("a record header cut short at byte {}", start + at as u64)));
        }
        let opcode = section[at];
        let len = u64::from_le_bytes(section[at + 1..at + 9].try_into().expect("8 bytes"));
        let body = at + 9;
        if len > (section.len() - body) as u64 {
            return Err(bad(format!(
                "a summary record at byte {} claims {len} bytes and the section has {} left",
                start + at as u64,
                section.len() - body
            )));
        }
        let data = &section[body..body + len as usize];
        match mcap::parse_record(opcode, data).map_err(|e| bad(format!("a malformed summary record: {e}")))? {
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            mcap::records::Record::Channel(c) => channels.push((c.id, c.topic, c.schema_id)),
            mcap::records::Record::Statistics(st) => counts = Some(st.channel_message_counts),
            _ => {}
        }
        at = body + len as usize;
    }
    // The summary repeats channels and schemas only if its writer chose to: without
    // them it says nothing, and without statistics (or with none per channel) nothing
    // of the counts.
    if channels.is_empty() || channels.iter().any(|&(_, _, schema)| schema != 0 && !schemas.contains_key(&schema)) {
        return Ok(None);
    }
    let counts = counts.filter(|c| !c.is_empty());
    let mut topics: Vec<(String, Topic)> = Vec::new();
    for (id, topic, schema_id) in channels {
        let schema = schemas.get(&schema_id).cloned().unwrap_or_else(|| "(no schema)".into());
        let messages = counts.as_ref().map_or(u64::MAX, |c| c.get(&id).copied().unwrap_or(0));
        match topics.iter_mut().find(|(t, _)| *t == topic) {
            Some((_, t)) => t.messages = t.messages.saturating_add(messages),
            None => topics.push((topic, Topic { schema, messages })),
        }
    }
    Ok(Some(topics))
}

/// Fails, with the bag's topics listed, unless each `(topic, what, types)` is in it,
/// of one of `types`, with messages.
pub(crate) fn check_topics(
    file: &Path,
    seen: &[(String, Topic)],
    checks: &[(&String, &str, &[&str])],
) -> Result<(), DataError> {
    for &(wanted, what, types) in checks {
        let problem = match seen.iter().find(|(t, _)| t == wanted) {
            None => format!("no {what} topic `{wanted}`"),
            Some((_, t)) if !types.contains(&t.schema.as_str()) => {
                format!("the {what} topic `{wanted}` is of type {}, not one of {}", t.schema, types.join(", "))
            }
            Some((_, t)) if t.messages == 0 => format!("the {what} topic `{wanted}` has no messages"),
            Some(_) => continue,
        };
        return Err(FileError::File(file.to_path_buf(), format!("{problem}; the bag has {}", seen_list(seen))).into());
    }
    Ok(())
}

/// The topics of the bag at `path`, as `name (type, N messages)`.
pub fn topic_listing(path: &Path) -> Result<String, DataError> {
    Ok(seen_list(&stream(&mcap_file(path)?, &[], |_, _, _, _| Ok(()))?.topics))
}

/// Streams the bag at `path`, writing each frame of `topics.image` as
/// `frames_dir/NNNNNN.EXT` (named `frames/NNNNNN.EXT` in the result), and collects
/// both pose topics. A topic that is missing, of another type or empty is refused
/// with the bag's topics listed.
pub fn read_bag(path: &Path, topics: &BagTopics, frames_dir: &Path) -> Result<Recording, DataError> {
    let file_path = mcap_file(path)?;
    let err = |m: String| DataError::from(FileError::File(file_path.clone(), m));
    let bag_length =
        std::fs::metadata(&file_path).map_err(|e| DataError::from(FileError::Io(file_path.clone(), e)))?.len();
    let checks = [
        (&topics.image, "image", &IMAGE_TYPES[..]),
        (&topics.groundtruth, "ground-truth", &POSE_TYPES[..]),
        (&topics.estimate, "estimate", &POSE_TYPES[..]),
    ];
    // From the summary section, before a frame is read, where the bag has one.
    if let Some(declared) = summary_topics(&file_path)? {
        check_topics(&file_path, &declared, &checks)?;
    }
    let (mut frames, mut truth, mut estimate) = (Vec::new(), Vec::new(), Vec::new());
    let wanted = [topics.image.as_str(), topics.groundtruth.as_str(), topics.estimate.as_str()];
    let seen = stream(&file_path, &wanted, |topic, schema, number, data| {
        let at = |m: String| err(format!("topic {topic}, message {number}: {m}"));
        // A topic of another type is skipped here and refused below, with the bag's topics.
        if topic == topics.image && IMAGE_TYPES.contains(&schema) {
            let (t, ext, bytes) = decode_image(schema, data).map_err(at)?;
            // A compressed frame is kept as its bytes: checked now as a frame is before
            // decoding (its header, its size), not first by `train`.
            if schema == "sensor_msgs/msg/CompressedImage" {
                crate::frames::check_frame_bytes(&bytes, frame_limit(bag_length)).map_err(at)?;
            }
            let name = format!("{:06}.{ext}", frames.len());
            let file = frames_dir.join(&name);
            crate::atomic::write_atomic(&file, &bytes).map_err(|e| DataError::from(FileError::Io(file, e)))?;
            frames.push((number, t, PathBuf::from("frames").join(name)));
        } else if POSE_TYPES.contains(&schema) {
            let pose = decode_pose(schema, data).map_err(at)?;
            if topic == topics.groundtruth {
                truth.push(pose.clone());
            }
            if topic == topics.estimate {
                estimate.push(pose);
            }
        }
        Ok(())
    })?;
    check_topics(&file_path, &seen.topics, &checks)?;
    // REP 103: world frames are z up.
    let up = nalgebra::Vector3::z();
    Ok(Recording {
        source: file_path.clone(),
        estimate_path: file_path,
        frames,
        truth,
        estimate,
        marked_down: false,
        up,
    })
}

/// The bag's topics as `name (type, N messages)`, for error messages.
fn seen_list(seen: &[(String, Topic)]) -> String {
    if seen.is_empty() {
        return "no topics".into();
    }
    let count = |n: u64| if n == u64::MAX { "messages not counted".to_string() } else { format!("{n} messages") };
    let items: Vec<String> = seen.iter().map(|(t, i)| format!("{t} ({}, {})", i.schema, count(i.messages))).collect();
    items.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An MCAP file written by the mcap crate (an independent writer): an image topic of
    /// 3 messages and an odometry topic of 2, its summary repeating channels and schemas
    /// or not.
    fn written_bag(path: &Path, repeat: bool) {
        let file = std::fs::File::create(path).unwrap();
        let options = mcap::WriteOptions::new().repeat_channels(repeat).repeat_schemas(repeat);
        let mut w = options.create(std::io::BufWriter::new(file)).unwrap();
        let image = w.add_schema("sensor_msgs/msg/Image", "ros2msg", b"").unwrap();
        let odom = w.add_schema("nav_msgs/msg/Odometry", "ros2msg", b"").unwrap();
        let none = std::collections::BTreeMap::new();
        let channels =
            [w.add_channel(image, "/cam", "cdr", &none).unwrap(), w.add_channel(odom, "/odom", "cdr", &none).unwrap()];
        for (k, &channel) in [0, 0, 0, 1, 1].iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channels[channel],
                sequence: k as u32,
                log_time: k as u64,
                publish_time: k as u64,
            };
            w.write_to_known_channel(&header, b"not read").unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn the_summary_section_gives_the_topics_their_types_and_counts_without_the_data() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bag.mcap");
        written_bag(&path, true);
        let topics = summary_topics(&path).unwrap().unwrap();
        let listed: Vec<(&str, &str, u64)> =
            topics.iter().map(|(t, i)| (t.as_str(), i.schema.as_str(), i.messages)).collect();
        assert_eq!(listed, [("/cam", "sensor_msgs/msg/Image", 3), ("/odom", "nav_msgs/msg/Odometry", 2)]);
        // A summary that does not repeat the channels says nothing; the stream decides.
        written_bag(&path, false);
        assert!(summary_topics(&path).unwrap().is_none());
        // A summary byte changed: its CRC says so.
        written_bag(&path, true);
        let mut bytes = std::fs::read(&path).unwrap();
        let footer = bytes.len() - 8 - 29;
        let start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap()) as usize;
        let at = start + bytes[start..footer].windows(4).position(|w| w == b"/cam").unwrap() + 1;
        bytes[at] = b'd';
        std::fs::write(&path, &bytes).unwrap();
        let err = summary_topics(&path).unwrap_err().to_string();
        assert!(err.contains("does not match its CRC"), "{err}");
    }

    /// A little-endian CDR message: header (stamp 12.5 s, frame "cam"), then `body`.
    fn message(body: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
        let mut m = vec![0, 1, 0, 0];
        m.extend(12u32.to_le_bytes());
        m.extend(500_000_000u32.to_le_bytes());
        m.extend(4u32.to_le_bytes());
        m.extend(b"cam\0");
        body(&mut m);
        m
    }

    fn image(encoding: &str, width: u32, step: u32, pixels: &[u8], big_endian: bool) -> Vec<u8> {
        message(|m| {
            m.extend(1u32.to_le_bytes()); // height
            m.extend(width.to_le_bytes());
            m.extend((encoding.len() as u32 + 1).to_le_bytes());
            m.extend(encoding.as_bytes());
            m.push(0);
            m.push(u8::from(big_endian));
            while (m.len() - 4) % 4 != 0 {
                m.push(0);
            }
            m.extend(step.to_le_bytes());
            m.extend((pixels.len() as u32).to_le_bytes());
            m.extend(pixels);
        })
    }

    fn decoded(msg: &[u8]) -> image::DynamicImage {
        let (t, ext, png) = decode_image("sensor_msgs/msg/Image", msg).unwrap();
        assert_eq!((t, ext), (12.5, "png"));
        image::load_from_memory(&png).unwrap()
    }

    #[test]
    fn every_listed_image_encoding_decodes_to_its_pixels() {
        // One row of two pixels, red then green, with a padded step.
        let rgb = decoded(&image("rgb8", 2, 8, &[255, 0, 0, 0, 255, 0, 9, 9], false)).to_rgb8();
        let bgr = decoded(&image("bgr8", 2, 6, &[0, 0, 255, 0, 255, 0], false)).to_rgb8();
        let bgra = decoded(&image("bgra8", 2, 8, &[0, 0, 255, 7, 0, 255, 0, 7], false)).to_rgb8();
        assert_eq!(rgb.as_raw(), &[255, 0, 0, 0, 255, 0]);
        assert_eq!(bgr.as_raw(), rgb.as_raw());
        assert_eq!(bgra.as_raw(), rgb.as_raw());
        let rgba = decoded(&image("rgba8", 2, 8, &[255, 0, 0, 7, 0, 255, 0, 7], false)).to_rgba8();
        assert_eq!(rgba.as_raw(), &[255, 0, 0, 7, 0, 255, 0, 7]);
        assert_eq!(decoded(&image("mono8", 2, 2, &[3, 200], false)).to_luma8().as_raw(), &[3, 200]);
        let le = decoded(&image("mono16", 2, 4, &[0x34, 0x12, 0xff, 0x00], false)).to_luma16();
        let be = decoded(&image("mono16", 2, 4, &[0x12, 0x34, 0x00, 0xff], true)).to_luma16();
        assert_eq!((le.as_raw(), be.as_raw()), (&vec![0x1234, 0x00ff], &vec![0x1234, 0x00ff]));
        // Too few bytes for the size, and an encoding not listed, are named.
        let short = decode_image("sensor_msgs/msg/Image", &image("rgb8", 2, 6, &[1, 2, 3], false)).unwrap_err();
        assert!(short.contains("a 2×1 rgb8 image with step 6 and 3 bytes"), "{short}");
        let odd = decode_image("sensor_msgs/msg/Image", &image("bayer_rggb8", 2, 2, &[1, 2], false)).unwrap_err();
        assert!(odd.contains("`bayer_rggb8`"), "{odd}");
    }

    #[test]
    fn compressed_images_keep_their_bytes_and_poses_their_values() {
        let compressed = |format: &str, bytes: &[u8]| {
            message(|m| {
                m.extend((format.len() as u32 + 1).to_le_bytes());
                m.extend(format.as_bytes());
                m.push(0);
                while (m.len() - 4) % 4 != 0 {
                    m.push(0);
                }
                m.extend((bytes.len() as u32).to_le_bytes());
                m.extend(bytes);
            })
        };
        let schema = "sensor_msgs/msg/CompressedImage";
        assert_eq!(decode_image(schema, &compressed("png", b"PNGDATA")).unwrap(), (12.5, "png", b"PNGDATA".to_vec()));
        let jpeg = decode_image(schema, &compressed("rgb8; jpeg compressed bgr8", b"JF")).unwrap();
        assert_eq!((jpeg.1, jpeg.2), ("jpg", b"JF".to_vec()));
        assert!(decode_image(schema, &compressed("theora", b"x")).unwrap_err().contains("`theora`"));
        // A PoseStamped: position (1, 2, 3), a quarter turn about z.
        let pose = message(|m| {
            while (m.len() - 4) % 8 != 0 {
                m.push(0);
            }
            let h = std::f64::consts::FRAC_1_SQRT_2;
            for v in [1.0, 2.0, 3.0, 0.0, 0.0, h, h] {
                m.extend(f64::to_le_bytes(v));
            }
        });
        let p = decode_pose("geometry_msgs/msg/PoseStamped", &pose).unwrap();
        assert_eq!(p.t, 12.5);
        assert!((p.pose.translation.vector - nalgebra::Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        assert!((p.pose.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(decode_pose("geometry_msgs/msg/PoseStamped", &pose[..40]).unwrap_err().contains("ends early"));
    }
}
