//! ROS 2 bags through `dice labels`: a bag written by an independent writer (the
//! `rosbags` Python library, scripts/make-bag-fixture.py) reads to the labels that
//! writer's script computed, and bad bags and topics are refused by name with
//! nothing written.

mod common;
use common::*;

use std::path::{Path, PathBuf};

fn bag() -> PathBuf {
    fixtures().join("ros2-bag/bag")
}

const TOPICS: [&str; 6] =
    ["--image-topic", "/camera/image_raw", "--groundtruth-topic", "/truth", "--estimate-topic", "/odom"];

fn labels_args<'a>(data: &'a str, out: &'a str, topics: &[&'a str]) -> Vec<&'a str> {
    [&["labels", "--data", data, "-o", out][..], topics].concat()
}

/// Every entry under `dir`, for checking that nothing was written.
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

#[test]
fn a_bag_from_an_independent_writer_reads_to_its_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("set/labels.csv");
    ok(&labels_args(s(&bag()), s(&out), &TOPICS));
    let expected = label_rows(&std::fs::read_to_string(fixtures().join("ros2-bag/expected-labels.csv")).unwrap());
    let read = label_rows(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(read.len(), expected.len());
    for ((f, e), (g, want)) in read.iter().zip(&expected) {
        assert_eq!(f, g);
        assert!(e.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9), "{f}: {e:?} vs {want:?}");
    }
    // The frames are the bag's 17 images, 32×24, and the output is a data set dice trains on.
    let frames = tmp.path().join("set/frames");
    assert_eq!(entries(&frames).len(), 17);
    let first = image::open(frames.join("000000.png")).unwrap();
    assert_eq!((first.width(), first.height()), (32, 24));
    assert_eq!(entries(&tmp.path().join("set")), ["frames", "labels.csv"]);
    let again = ok(&["labels", "--data", s(&tmp.path().join("set"))]);
    assert_eq!(label_rows(&again), read);
    // The .mcap file itself reads the same as its rosbag2 directory.
    let direct = tmp.path().join("direct/labels.csv");
    ok(&labels_args(s(&bag().join("bag.mcap")), s(&direct), &TOPICS));
    assert_eq!(std::fs::read(&direct).unwrap(), std::fs::read(&out).unwrap());
    // Other commands point to `dice labels`.
    let cfg = tiny_config(tmp.path(), 1);
    let err = fails(&["train", "--config", s(&cfg), "--data", s(&bag()), "--out", s(&tmp.path().join("run"))]);
    assert!(err.contains("ROS 2 bag") && err.contains("dice labels"), "{err}");
}

#[test]
fn bad_bags_and_topics_are_named_and_nothing_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("labels.csv");
    let refused = |data: &Path, topics: &[&str]| -> String {
        let err = fails(&labels_args(s(data), s(&out), topics));
        assert_eq!(entries(tmp.path()).into_iter().filter(|e| e != "cut.mcap").count(), 0, "left behind: {err}");
        err
    };
    let with = |flag: &str, topic: &'static str| -> Vec<&'static str> {
        let mut t = TOPICS.to_vec();
        let k = t.iter().position(|f| *f == flag).unwrap();
        t[k + 1] = topic;
        t
    };
    let err = refused(&bag(), &with("--estimate-topic", "/missing"));
    assert!(
        err.contains("no estimate topic `/missing`") && err.contains("/odom (nav_msgs/msg/Odometry, 17 messages)"),
        "{err}"
    );
    let err = refused(&bag(), &with("--estimate-topic", "/chatter"));
    assert!(err.contains("`/chatter` is of type std_msgs/msg/String"), "{err}");
    let err = refused(&bag(), &with("--groundtruth-topic", "/empty"));
    assert!(err.contains("`/empty` has no messages"), "{err}");
    let err = refused(&bag(), &with("--image-topic", "/camera/yuv"));
    assert!(err.contains("/camera/yuv, message 1") && err.contains("image encoding `yuv422`"), "{err}");
    let err = refused(&bag(), &TOPICS[..4]);
    assert!(
        err.contains("needs --image-topic, --groundtruth-topic and --estimate-topic") && err.contains("/truth"),
        "{err}"
    );
    // A rosbag2 folder of two .mcap files (a split bag) is named as one, not read as a labelled set.
    let split = tempfile::tempdir().unwrap();
    for f in ["metadata.yaml", "bag.mcap"] {
        std::fs::copy(bag().join(f), split.path().join(f)).unwrap();
    }
    std::fs::copy(bag().join("bag.mcap"), split.path().join("bag_1.mcap")).unwrap();
    let err = refused(split.path(), &TOPICS);
    assert!(err.contains("2 .mcap files; dice reads a bag of one"), "{err}");
    // A bag cut short.
    let bytes = std::fs::read(bag().join("bag.mcap")).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = refused(&cut, &TOPICS);
    assert!(err.contains("cut.mcap") && err.contains("truncated"), "{err}");
    // Bytes after the closing magic: not a bag a writer made.
    std::fs::write(&cut, [&bytes[..], b"junk"].concat()).unwrap();
    let err = refused(&cut, &TOPICS);
    assert!(err.contains("4 bytes follow its closing magic"), "{err}");
    // A record that claims more than the file holds is refused before anything is
    // allocated for it: 2⁶² bytes (it aborted on the allocation) and 2²⁹ (it took the memory).
    for claim in [1u64 << 62, 1 << 29] {
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        bytes.push(0x01); // the header record: an empty profile and library
        bytes.extend(8u64.to_le_bytes());
        bytes.extend([0u8; 8]);
        bytes.push(0x05); // a message record, and the length it claims
        bytes.extend(claim.to_le_bytes());
        bytes.extend([0u8; 24]);
        let liar = tmp.path().join("cut.mcap");
        std::fs::write(&liar, &bytes).unwrap();
        let err = refused(&liar, &TOPICS);
        assert!(err.contains("cut.mcap") && err.contains("not a readable MCAP file"), "{claim}: {err}");
    }
}
