//! The simulated visual-odometry sensor end to end: its files agree with each
//! other through dice's own readers, and its errors come from what is in view.

use dice_data::tum::{ReadOptions, read_sequence};
use dice_sim::vo::{Scenario, VoConfig, simulate_vo};

fn simulate(scenario: Scenario, n: usize, seed: u64) -> (tempfile::TempDir, dice_sim::vo::VoSummary) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = VoConfig { n, seed, scenario, ..Default::default() };
    let summary = simulate_vo(&cfg, dir.path()).unwrap();
    (dir, summary)
}

#[test]
fn labels_tum_files_and_cramer_rao_agree() {
    let (dir, summary) = simulate(Scenario::Dynamic, 90, 5);
    let labels = dice_data::dataset::read_labelled(dir.path()).unwrap();
    assert_eq!((labels.p, labels.len(), summary.n), (3, 90, 90));
    // The TUM files give the same errors: the estimate chains the measured motions,
    // so its relative motions are the measurements, and the ground truth's are z*.
    let tum = read_sequence(&dir.path().join("tum"), &ReadOptions::default()).unwrap();
    assert_eq!(tum.len(), labels.len());
    for (a, b) in labels.samples.iter().zip(&tum.samples) {
        assert_eq!(a.frame.file_name(), b.frame.file_name());
        for (x, y) in a.error.iter().zip(&b.error) {
            assert!((x - y).abs() < 1e-7, "{}: {:?} vs {:?}", a.frame.display(), a.error, b.error);
        }
    }
    let (p, covs) = dice_data::covcsv::read_covariances(&dir.path().join("cramer-rao.csv")).unwrap();
    assert_eq!((p, covs.len()), (3, 90));
    // A second run into the same directory is refused.
    let again = simulate_vo(&VoConfig { n: 10, ..Default::default() }, dir.path());
    assert!(again.unwrap_err().to_string().contains("is not empty"));
}

/// Mean squared translation error of the labelled frames for which `pick` holds.
fn mean_sq(dir: &std::path::Path, pick: impl Fn(f64, f64) -> bool) -> (f64, usize) {
    let mut reader = csv::Reader::from_path(dir.join("labels.csv")).unwrap();
    let rows: Vec<Vec<f64>> =
        reader.records().map(|r| r.unwrap().iter().skip(1).take(8).map(|v| v.parse().unwrap()).collect()).collect();
    let chosen: Vec<&Vec<f64>> = rows.iter().filter(|r| pick(r[6], r[7])).collect();
    (chosen.iter().map(|r| r[0] * r[0] + r[1] * r[1]).sum::<f64>() / chosen.len().max(1) as f64, chosen.len())
}

#[test]
fn errors_grow_with_occluders_and_blank_floor_and_are_small_on_texture() {
    let (clean, s) = simulate(Scenario::Static, 60, 1);
    // On textured floor the alignment is good to a fraction of a pixel (2.5 mm),
    // what is left coming from the lens distortion and bounce it does not model.
    assert!(s.rms_clean.0[0] < 1e-3 && s.rms_clean.0[1] < 1e-3 && s.rms_clean.0[2] < 1e-3, "{s:?}");
    let (textured, _) = mean_sq(clean.path(), |_, _| true);
    for (scenario, column) in [(Scenario::Dynamic, 0), (Scenario::WhiteWall, 1), (Scenario::UnseenDynamic, 0)] {
        let (dir, s) = simulate(scenario, 150, 2);
        let (bad, n) = mean_sq(dir.path(), |occluded, blank| if column == 0 { occluded > 0.1 } else { blank > 0.5 });
        assert!(n > 5, "{scenario:?}: {s:?}");
        assert!(
            bad > 10.0 * textured,
            "{scenario:?}: mean squared error {bad:e} on {n} hard frames, {textured:e} on texture"
        );
    }
}
