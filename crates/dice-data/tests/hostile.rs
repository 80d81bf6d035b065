//! Property tests: the readers return an error, never panic, on arbitrary input
//! (labels.csv, TUM files, frames). `PROPTEST_CASES` sets how many inputs are
//! tried (default 16000 per property, about half a minute in all; `scripts/fuzz.sh` runs many more).

use dice_data::dataset::read_labelled;
use dice_data::frames::load_frame;
use dice_data::tum::{read_frame_list, read_trajectory};
use proptest::prelude::*;

/// CSV-like text: a plausible header and rows of plausible and hostile tokens.
fn csvish() -> impl Strategy<Value = String> {
    let token = prop_oneof![
        Just("frame".to_string()),
        Just("e0".to_string()),
        Just("e1".to_string()),
        Just("cov_0_0".to_string()),
        Just("cov_0_1".to_string()),
        Just("cov_1_1".to_string()),
        Just("timestamp".to_string()),
        Just("../x.png".to_string()),
        Just("/abs.png".to_string()),
        Just("NaN".to_string()),
        Just("1e308".to_string()),
        Just("-inf".to_string()),
        Just("\"q,uoted\"".to_string()),
        "[a-z0-9./]{0,12}",
        any::<f64>().prop_map(|v| v.to_string()),
    ];
    let row = prop::collection::vec(token, 0..8).prop_map(|t| t.join(","));
    prop::collection::vec(row, 0..12).prop_map(|rows| rows.join("\n"))
}

proptest! {
    #![proptest_config(proptest::test_runner::Config::with_cases(
        std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(16000)
    ))]
    #[test]
    fn labels_reader_never_panics(text in csvish()) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("labels.csv"), &text).unwrap();
        let _ = read_labelled(dir.path());
    }

    #[test]
    fn labels_reader_never_panics_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("labels.csv"), &bytes).unwrap();
        let _ = read_labelled(dir.path());
    }

    #[test]
    fn tum_readers_never_panic(lines in prop::collection::vec("[-0-9.e #a-z/]{0,60}", 0..10)) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.txt");
        std::fs::write(&path, lines.join("\n")).unwrap();
        let _ = read_trajectory(&path);
        let _ = read_frame_list(&path);
    }

    #[test]
    fn image_loader_never_panics(mut bytes in prop::collection::vec(any::<u8>(), 0..600), png_magic in any::<bool>()) {
        if png_magic {
            let mut v = b"\x89PNG\r\n\x1a\n".to_vec();
            v.append(&mut bytes);
            bytes = v;
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.png");
        std::fs::write(&path, &bytes).unwrap();
        let _ = load_frame(&path, 12, 16);
    }
}
