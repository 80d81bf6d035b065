//! The readers of recorded sequences (MCAP bags, KITTI, EuRoC with its
//! `sensor.yaml`) on inputs whose lengths and counts are drawn at the edges
//! (0, 1, one short, one over, 2³², 2⁶², u64::MAX, NaN, 1e308): each input is
//! refused or read within seconds, never with a panic, and the peak resident
//! memory of the whole run stays under 200 MiB, every input being under 1 MiB
//! (issue 44). The bags include chunks that claim more than they hold, lz4 chunks of two frames, and zstd
//! chunks that decompress to far more than their file (32 and 40 MiB of zeros
//! from a few kilobytes). This binary holds one test, so that the process's
//! peak (`VmHWM`) is this test's. `PROPTEST_CASES` sets the inputs per reader
//! (default 300).

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use dice_data::bag::{BagTopics, read_bag};
use dice_data::euroc::{read_body_from_sensor, read_euroc};
use dice_data::kitti::read_kitti;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// Lengths at the edges of what a record of `actual` bytes could claim.
fn claimed(actual: u64) -> impl Strategy<Value = u64> {
    prop_oneof![
        Just(actual),
        Just(actual.saturating_sub(1)),
        Just(actual + 1),
        Just(0),
        Just(9),
        Just(1 << 32),
        Just(1 << 62),
        Just(u64::MAX),
    ]
}

fn string_field(s: &str) -> Vec<u8> {
    [&(s.len() as u32).to_le_bytes()[..], s.as_bytes()].concat()
}

/// One MCAP record: its opcode, a length claim and the bytes that follow.
fn record(opcode: u8, claim: u64, body: &[u8]) -> Vec<u8> {
    [&[opcode][..], &claim.to_le_bytes(), body].concat()
}

/// A schema, a channel and the head of a message record of `payload` bytes, as a
/// chunk holds them (lengths true).
fn inner_head(payload: u64) -> Vec<u8> {
    let schema =
        [&1u16.to_le_bytes()[..], &string_field("sensor_msgs/msg/Image"), &string_field("ros2msg"), &string_field("")]
            .concat();
    let channel = [
        &1u16.to_le_bytes()[..],
        &1u16.to_le_bytes(),
        &string_field("/camera"),
        &string_field("cdr"),
        &0u32.to_le_bytes(),
    ]
    .concat();
    let message = [&1u16.to_le_bytes()[..], &0u32.to_le_bytes(), &0u64.to_le_bytes(), &0u64.to_le_bytes()].concat();
    [
        record(0x03, schema.len() as u64, &schema),
        record(0x04, channel.len() as u64, &channel),
        record(0x05, message.len() as u64 + payload, &message),
    ]
    .concat()
}

fn inner_records(payload: &[u8]) -> Vec<u8> {
    [inner_head(payload.len() as u64), payload.to_vec()].concat()
}

/// A chunk's records whose message holds `zeros` zero bytes, zstd-compressed as it is
/// made (never whole in memory): the decompressed length, its CRC, the compressed bytes.
fn zstd_bomb(zeros: u64) -> (u64, u32, Vec<u8>) {
    let head = inner_head(zeros);
    let (mut crc, mut encoder) = (crc32fast::Hasher::new(), zstd::stream::Encoder::new(Vec::new(), 3).unwrap());
    crc.update(&head);
    encoder.write_all(&head).unwrap();
    let block = vec![0u8; 1 << 20];
    let mut left = zeros;
    while left > 0 {
        let n = left.min(block.len() as u64) as usize;
        crc.update(&block[..n]);
        encoder.write_all(&block[..n]).unwrap();
        left -= n as u64;
    }
    (head.len() as u64 + zeros, crc.finalize(), encoder.finish().unwrap())
}

/// A chunk record holding `compressed`, claiming `size` bytes decompressed with `crc`.
fn chunk(compression: &str, size: u64, crc: u32, compressed: &[u8], records_claim: u64) -> Vec<u8> {
    let body = [
        &0u64.to_le_bytes()[..],
        &0u64.to_le_bytes(),
        &size.to_le_bytes(),
        &crc.to_le_bytes(),
        &string_field(compression),
        &records_claim.to_le_bytes(),
        compressed,
    ]
    .concat();
    record(0x06, body.len() as u64, &body)
}

/// A bag: the magic, a header, the records, and where `close` a data end record and
/// the closing magic.
fn bag(records: &[Vec<u8>], close: bool) -> Vec<u8> {
    let mut out = b"\x89MCAP0\r\n".to_vec();
    out.extend(record(0x01, 8, &[0u8; 8]));
    for r in records {
        out.extend(r);
    }
    if close {
        out.extend(record(0x0F, 4, &[0u8; 4]));
        out.extend(record(0x02, 20, &[0u8; 20]));
        out.extend(b"\x89MCAP0\r\n");
    }
    out
}

fn zstd(bytes: &[u8]) -> Vec<u8> {
    zstd::stream::encode_all(bytes, 3).unwrap()
}

fn lz4(bytes: &[u8]) -> Vec<u8> {
    let mut encoder = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
    encoder.write_all(bytes).unwrap();
    let (out, result) = encoder.finish();
    result.unwrap();
    out
}

/// Bags of every shape: loose records with lengths at the edges, and chunks (none,
/// zstd, lz4, an unknown compression) whose sizes, CRCs and record lengths are at the
/// edges, some of them decompression bombs.
fn bags(bombs: Vec<(u64, u32, Vec<u8>)>) -> impl Strategy<Value = Vec<u8>> {
    let loose = (
        prop::sample::select(vec![0x00u8, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F, 0x80]),
        prop::collection::vec(any::<u8>(), 0..64),
    )
        .prop_flat_map(|(op, body)| claimed(body.len() as u64).prop_map(move |c| record(op, c, &body)));
    let payload = prop::collection::vec(any::<u8>(), 0..256);
    let chunked = (payload, prop::sample::select(vec!["", "zstd", "lz4", "xz"]), any::<bool>(), 0..4usize)
        .prop_flat_map(move |(p, compression, true_crc, bomb)| {
            let (size, crc, packed) = match bombs.get(bomb) {
                Some(b) if compression == "zstd" => b.clone(),
                _ => {
                    let raw = inner_records(&p);
                    let packed = match compression {
                        "zstd" => zstd(&raw),
                        "lz4" => lz4(&raw),
                        _ => raw.clone(),
                    };
                    (raw.len() as u64, crc32fast::hash(&raw), packed)
                }
            };
            let crc = if true_crc { crc } else { 0xDEAD_BEEF };
            (claimed(size), claimed(packed.len() as u64))
                .prop_map(move |(size, records_claim)| chunk(compression, size, crc, &packed, records_claim))
        });
    (prop::collection::vec(prop_oneof![loose, chunked], 0..4), any::<bool>())
        .prop_map(|(records, close)| bag(&records, close))
}

/// Numbers a pose or time file could hold, at the edges.
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("1".to_string()),
        Just("-1".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("NaN".to_string()),
        Just("inf".to_string()),
        Just("4.9e-324".to_string()),
        Just("18446744073709551616".to_string()),
        Just("x".to_string()),
        (-2.0..2.0f64).prop_map(|v| v.to_string()),
    ]
}

/// Lines of `n` numbers each, `n` drawn about `fields`, the count of lines at the edges.
fn rows(fields: usize, sep: &'static str) -> impl Strategy<Value = String> {
    let row = prop::collection::vec(number(), fields.saturating_sub(1)..fields + 2).prop_map(move |v| v.join(sep));
    prop::collection::vec(row, 0..5).prop_map(|r| r.join("\n"))
}

/// Runs `case` on `cases` inputs of `strategy`, each within 10 s; a panic fails the test.
fn each_input<S: Strategy>(cases: u32, strategy: S, case: impl Fn(&Path, S::Value)) {
    let mut runner = TestRunner::new(Config { cases, failure_persistence: None, ..Config::default() });
    runner
        .run(&strategy, |input| {
            let dir = tempfile::tempdir().unwrap();
            let start = Instant::now();
            case(dir.path(), input);
            prop_assert!(start.elapsed() < Duration::from_secs(10), "an input took {:?}", start.elapsed());
            Ok(())
        })
        .unwrap();
}

/// The process's peak resident memory (`VmHWM`), in bytes.
fn peak_resident() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

#[test]
fn sequence_readers_refuse_edge_inputs_in_bounded_time_and_memory() {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300);
    // Two bombs: a record of 32 MiB minus a little of zeros (at the limit, read) and
    // one of 40 MiB (over it, refused), each from a few kilobytes of zstd.
    let bombs: Vec<_> = [(32u64 << 20) - 4096, 40 << 20].into_iter().map(zstd_bomb).collect();
    assert!(bombs.iter().all(|b| b.2.len() < 64 << 10), "a bomb of more than 64 KiB");
    let topics = BagTopics { image: "/camera".into(), groundtruth: "/truth".into(), estimate: "/odom".into() };
    // Each bomb whole, its CRC true, its size claimed truly and falsely (just under the
    // 1 GiB an earlier reader reserved on the claim alone): the 32 MiB message is read
    // and the 40 MiB one, and every false claim, refused.
    for (size, crc, packed) in &bombs {
        for claim in [*size, size - 1, (1 << 30) - 1, 1 << 62, u64::MAX] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("bag.mcap");
            std::fs::write(&path, bag(&[chunk("zstd", claim, *crc, packed, packed.len() as u64)], true)).unwrap();
            let listing = dice_data::bag::topic_listing(&path);
            let read_whole = claim == *size && *size < 32 << 20;
            assert_eq!(listing.is_ok(), read_whole, "{size} bytes claimed as {claim}: {listing:?}");
            if let Err(e) = listing {
                let e = e.to_string();
                assert!(e.contains("bag.mcap") && e.contains("chunk"), "{e}");
            }
        }
    }
    // An honest chunk of more than 256 MiB in a small bag is refused on its claim, before
    // a byte is decompressed.
    let (size, crc, packed) = zstd_bomb(300 << 20);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    std::fs::write(&path, bag(&[chunk("zstd", size, crc, &packed, packed.len() as u64)], true)).unwrap();
    let started = Instant::now();
    let err = dice_data::bag::topic_listing(&path).unwrap_err().to_string();
    assert!(err.contains(&format!("claims {size} bytes decompressed, more than the")), "{err}");
    assert!(started.elapsed() < Duration::from_millis(500), "decompressed before refusing: {:?}", started.elapsed());
    // Two lz4 frames one after another are one chunk's stream; a frame cut short is refused.
    let raw = inner_records(b"frame");
    let (first, second) = raw.split_at(raw.len() / 2);
    let two = [lz4(first), lz4(second)].concat();
    std::fs::write(&path, bag(&[chunk("lz4", raw.len() as u64, crc32fast::hash(&raw), &two, two.len() as u64)], true))
        .unwrap();
    let listing = dice_data::bag::topic_listing(&path).unwrap();
    assert!(listing.contains("/camera"), "{listing}");
    let one = lz4(&raw);
    let cut = &one[..one.len() - 4]; // without its end mark
    std::fs::write(&path, bag(&[chunk("lz4", raw.len() as u64, crc32fast::hash(&raw), cut, cut.len() as u64)], true))
        .unwrap();
    assert!(dice_data::bag::topic_listing(&path).is_err());
    // A chunk inside a chunk (MCAP's chunks hold schemas, channels and messages) is refused.
    let inner = chunk("", 0, 0, &[], 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    std::fs::write(
        &path,
        bag(&[chunk("", inner.len() as u64, crc32fast::hash(&inner), &inner, inner.len() as u64)], true),
    )
    .unwrap();
    let err = dice_data::bag::topic_listing(&path).unwrap_err().to_string();
    assert!(err.contains("a record of opcode 0x06, which belongs outside chunks"), "{err}");
    each_input(cases, bags(bombs), |dir, bytes| {
        assert!(bytes.len() < 1 << 20);
        let path = dir.join("bag.mcap");
        std::fs::write(&path, &bytes).unwrap();
        let frames = dir.join("frames");
        std::fs::create_dir(&frames).unwrap();
        let _ = read_bag(&path, &topics, &frames);
        let _ = dice_data::bag::topic_listing(&path);
    });
    each_input(
        cases,
        (rows(1, " "), rows(12, " "), rows(12, " "), 0..3usize),
        |dir, (times, poses, estimate, frames)| {
            std::fs::write(dir.join("times.txt"), times).unwrap();
            std::fs::write(dir.join("poses.txt"), poses).unwrap();
            std::fs::write(dir.join("estimate.txt"), estimate).unwrap();
            std::fs::create_dir(dir.join("image_0")).unwrap();
            for i in 0..frames {
                std::fs::write(dir.join(format!("image_0/{i:06}.png")), b"\x89PNG").unwrap();
            }
            let _ = read_kitti(dir, None);
        },
    );
    let yaml = (prop::collection::vec(number(), 14..18), 0..3usize, 0..3usize).prop_map(|(v, rows, cols)| {
        let rows = ["4", "3", "18446744073709551616"][rows];
        let cols = ["4", "0", "-1"][cols];
        format!("sensor_type: camera\nT_BS:\n  cols: {cols}\n  rows: {rows}\n  data: [{}]\n", v.join(", "))
    });
    each_input(cases, (yaml, rows(2, ","), rows(8, ",")), |dir, (yaml, frames, truth)| {
        let cam = dir.join("mav0/cam0");
        std::fs::create_dir_all(cam.join("data")).unwrap();
        std::fs::create_dir_all(dir.join("mav0/state_groundtruth_estimate0")).unwrap();
        std::fs::write(cam.join("sensor.yaml"), &yaml).unwrap();
        std::fs::write(cam.join("data.csv"), format!("#timestamp [ns],filename\n{frames}")).unwrap();
        std::fs::write(dir.join("mav0/state_groundtruth_estimate0/data.csv"), &truth).unwrap();
        std::fs::write(dir.join("estimate.csv"), &truth).unwrap();
        let _ = read_body_from_sensor(&cam.join("sensor.yaml"));
        let _ = read_euroc(dir, None);
    });
    let peak = peak_resident();
    assert!(peak < 200 << 20, "peak resident memory {} MiB", peak >> 20);
}
