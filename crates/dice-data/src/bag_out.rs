//! The odometry of a ROS 2 bag with dice's covariances written back into a copy of
//! it (`dice predict --bag`): a scan that hands over the image topic's frames and
//! finds the odometry topic's stamps, then a copy of every record of the bag, record
//! by record, with one more topic holding each odometry message again, its twist
//! covariance replaced.
//!
//! The copy keeps every schema, channel (with its id), message (its bytes, times and
//! sequence number), attachment and metadata record; the new channel takes the
//! odometry channel's schema and encoding and the next free id. Chunk compression is
//! the caller's choice. Memory is bounded by a chunk, as for reading.

use std::path::Path;

use mcap::records::{MessageHeader, Record};

use crate::bag::{Cdr, IMAGE_TYPES, check_topics, decode_image, mcap_file, records, stream, summary_topics};
use crate::{DataError, FileError};

/// The message type whose covariance dice writes.
pub const ODOMETRY_TYPE: &str = "nav_msgs/msg/Odometry";

/// The chunk compressions a copy can take.
pub use mcap::Compression;

/// What a scan of the bag found: each odometry message's number (from 1) and stamp,
/// and what the copy needs of the bag.
pub struct OdometryScan {
    /// (message number, header stamp in seconds) of each odometry message, in file order.
    pub odometry: Vec<(u64, f64)>,
    /// Every topic of the bag.
    pub topics: Vec<String>,
    /// The header's profile, kept in the copy.
    profile: String,
    /// The id the new channel takes.
    new_channel_id: u16,
}

/// Streams the bag at `path`, handing each frame of `image_topic` to `on_frame` (its
/// stamp and its file's bytes, as `dice labels` writes them), and collects the stamps
/// of `odometry_topic` (nav_msgs/msg/Odometry). A topic that is missing, of another
/// type or empty is refused with the bag's topics listed.
pub fn scan_odometry(
    path: &Path,
    image_topic: &str,
    odometry_topic: &str,
    mut on_frame: impl FnMut(f64, Vec<u8>) -> Result<(), DataError>,
) -> Result<OdometryScan, DataError> {
    let file = mcap_file(path)?;
    let err = |m: String| DataError::from(FileError::File(file.clone(), m));
    let (image, odom) = (image_topic.to_string(), odometry_topic.to_string());
    let checks = [(&image, "image", &IMAGE_TYPES[..]), (&odom, "odometry", &[ODOMETRY_TYPE][..])];
    // From the summary section, before a frame is predicted, where the bag has one.
    if let Some(declared) = summary_topics(&file)? {
        check_topics(&file, &declared, &checks)?;
    }
    let mut odometry = Vec::new();
    let seen = stream(&file, &[image_topic, odometry_topic], |topic, schema, number, data| {
        let at = |m: String| err(format!("topic {topic}, message {number}: {m}"));
        if topic == image_topic && IMAGE_TYPES.contains(&schema) {
            let (t, _, bytes) = decode_image(schema, data).map_err(at)?;
            on_frame(t, bytes)?;
        } else if topic == odometry_topic && schema == ODOMETRY_TYPE {
            odometry.push((number, twist_covariance_at(data).map_err(at)?.0));
        }
        Ok(())
    })?;
    check_topics(&file, &seen.topics, &checks)?;
    if let Some(opcode) = seen.unknown_opcode {
        return Err(err(format!(
            "holds a record of opcode {opcode:#04x}, which dice does not know and cannot copy: the copy would lose \
             it, so none is written"
        )));
    }
    let new_channel_id = seen.max_channel_id.checked_add(1).ok_or_else(|| err("uses every channel id".into()))?;
    let topics = seen.topics.into_iter().map(|(t, _)| t).collect();
    Ok(OdometryScan { odometry, topics, profile: seen.profile, new_channel_id })
}

/// An Odometry message's stamp, and the byte offset of its twist covariance (36 f64,
/// row-major) in the message with its endianness: std_msgs/Header, child_frame_id,
/// then PoseWithCovariance (7 + 36 f64) and the twist's 6 f64 before it.
fn twist_covariance_at(data: &[u8]) -> Result<(f64, usize, bool), String> {
    let mut c = Cdr::new(data)?;
    let t = c.header()?;
    c.string()?;
    // The pose (7), its covariance (36) and the twist (6): read past, not checked.
    for _ in 0..7 + 36 + 6 {
        c.f64()?;
    }
    let offset = 4 + c.aligned_offset(8);
    if data.len() < offset + 36 * 8 {
        return Err(format!("the message ends early ({} bytes)", data.len()));
    }
    Ok((t, offset, c.is_little_endian()))
}

/// `data`, an Odometry message, with its twist covariance replaced by `covariance`.
fn with_twist_covariance(data: &[u8], covariance: &[f64; 36]) -> Result<Vec<u8>, String> {
    let (_, offset, little) = twist_covariance_at(data)?;
    let mut out = data.to_vec();
    for (k, v) in covariance.iter().enumerate() {
        let bytes = if little { v.to_le_bytes() } else { v.to_be_bytes() };
        out[offset + 8 * k..offset + 8 * (k + 1)].copy_from_slice(&bytes);
    }
    Ok(out)
}

/// Writes to `out` every record of the bag at `path` and, after each message of
/// `odometry_topic` whose number `covariance` gives a twist covariance for, the same
/// message on `new_topic` with that covariance (ROS's row-major 6×6, x, y, z, rotation
/// about x, y, z), at the same times. Returns how many were added.
pub fn copy_with_twist_covariances(
    path: &Path,
    scan: &OdometryScan,
    odometry_topic: &str,
    new_topic: &str,
    compression: Option<Compression>,
    out: &mut std::fs::File,
    mut covariance: impl FnMut(u64) -> Option<[f64; 36]>,
) -> Result<usize, DataError> {
    let file = mcap_file(path)?;
    let err = |m: String| DataError::from(FileError::File(file.clone(), m));
    let options = mcap::WriteOptions::new().profile(scan.profile.clone()).library("dice").compression(compression);
    // mcap's I/O error says only "I/O error from writing": the cause (a full disk) is its source.
    let wrote = |e: mcap::McapError| match e {
        mcap::McapError::Io(io) => err(format!("writing the copy: {io}")),
        other => err(format!("writing the copy: {other}")),
    };
    let mut writer = options.create(std::io::BufWriter::new(out)).map_err(wrote)?;
    let (mut odometry_channel, mut added, mut messages) = (None, 0, 0u64);
    records(&file, |record| {
        match record {
            Record::Schema { header, data } => {
                writer.add_schema_with_id(header.id, &header.name, &header.encoding, &data).map_err(wrote)?;
            }
            Record::Channel(c) => {
                writer
                    .add_channel_with_id(c.id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(wrote)?;
                if c.topic == odometry_topic && odometry_channel.is_none() {
                    let id = scan.new_channel_id;
                    writer
                        .add_channel_with_id(id, c.schema_id, new_topic, &c.message_encoding, &c.metadata)
                        .map_err(wrote)?;
                    odometry_channel = Some((c.id, id));
                }
            }
            Record::Message { header, data } => {
                writer.write_to_known_channel(&header, &data).map_err(wrote)?;
                if let Some((from, to)) = odometry_channel
                    && header.channel_id == from
                {
                    messages += 1;
                    if let Some(cov) = covariance(messages) {
                        let bytes = with_twist_covariance(&data, &cov)
                            .map_err(|m| err(format!("topic {odometry_topic}, message {messages}: {m}")))?;
                        writer
                            .write_to_known_channel(&MessageHeader { channel_id: to, ..header }, &bytes)
                            .map_err(wrote)?;
                        added += 1;
                    }
                }
            }
            Record::Attachment { header, data, .. } => {
                let attachment = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data: std::borrow::Cow::Owned(data.into_owned()),
                };
                writer.attach(&attachment).map_err(wrote)?;
            }
            Record::Metadata(m) => writer.write_metadata(&m).map_err(wrote)?,
            // scan_odometry refused these before the frames were predicted.
            Record::Unknown { opcode, .. } => {
                return Err(err(format!(
                    "a record of opcode {opcode:#04x} the first pass did not see: did the bag change?"
                )));
            }
            // The rest (header, footer, chunks and their indexes, statistics, summary
            // offsets, data end) are the writer's own, written anew.
            _ => {}
        }
        Ok(())
    })?;
    writer.finish().map_err(wrote)?;
    Ok(added)
}
