//! The deterministic train/validation split: a seeded permutation (ChaCha8, so
//! the same seed gives the same split on every platform and version) of blocks
//! of consecutive samples. Blocks of one sample give a plain random split; on a
//! sequence, whose neighbouring frames are near copies of each other, blocks of
//! tens of frames keep the validation split honest (a frame's neighbours are
//! not in the training split beside it, except at a block's ends).

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Indices of the training and validation samples, each sorted: a fraction
/// `validation_fraction` of `n` (rounded, at least one when `n` ≥ 2 and the
/// fraction is positive) goes to validation, drawn as whole blocks of `block`
/// consecutive samples in a seeded order (the last block drawn is cut to size).
///
/// Given `clean` (one flag per sample: a clean frame, with no occluder and no
/// blank floor), blocks of at least `block` samples end only between two clean
/// frames, and the last block drawn is cut at the first such seam after the
/// fraction is reached (where none is left, at the fraction): a stretch of other
/// frames (a people crossing, a blank stretch), whose errors are alike, lies
/// whole on one side of the split.
pub fn train_validation_split(
    n: usize,
    validation_fraction: f64,
    seed: u64,
    block: usize,
    clean: Option<&[bool]>,
) -> (Vec<usize>, Vec<usize>) {
    assert!(clean.is_none_or(|c| c.len() == n), "one clean flag per sample");
    let block = block.max(1);
    // A seam before sample i is allowed where the split may cut.
    let seam = |i: usize| clean.is_none_or(|c| c[i - 1] && c[i]);
    let mut starts = vec![0];
    for i in 1..n {
        if i - starts[starts.len() - 1] >= block && seam(i) {
            starts.push(i);
        }
    }
    let mut blocks: Vec<std::ops::Range<usize>> =
        starts.iter().zip(starts.iter().skip(1).chain([&n])).map(|(&a, &b)| a..b).collect();
    blocks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let idx: Vec<usize> = blocks.into_iter().flatten().collect();
    let mut n_val = (n as f64 * validation_fraction).round() as usize;
    if validation_fraction > 0.0 && n >= 2 {
        n_val = n_val.clamp(1, n - 1);
    }
    // Within the last block drawn, move on to a seam (a block's own end is one);
    // where none is left before the end, cut at the fraction itself.
    let mut cut = n_val;
    while cut > 0 && cut < n && idx[cut] == idx[cut - 1] + 1 && !seam(idx[cut]) {
        cut += 1;
    }
    if cut < n {
        n_val = cut;
    }
    let mut val = idx[..n_val].to_vec();
    let mut train = idx[n_val..].to_vec();
    val.sort_unstable();
    train.sort_unstable();
    (train, val)
}

/// The order of the training samples in one epoch, a seeded shuffle of `0..n`.
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    let mix = seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(mix));
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_a_deterministic_partition() {
        for block in [1, 7, 50] {
            let (t, v) = train_validation_split(1000, 0.1, 3, block, None);
            assert_eq!(v.len(), 100);
            let mut all: Vec<usize> = t.iter().chain(&v).copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..1000).collect::<Vec<_>>());
            assert_eq!(train_validation_split(1000, 0.1, 3, block, None), (t.clone(), v.clone()));
            assert_ne!(train_validation_split(1000, 0.1, 4, block, None).1, v);
        }
    }

    #[test]
    fn blocks_keep_neighbours_together() {
        // Blocks of 50: the validation split is two whole blocks, so of the 99
        // neighbouring pairs inside it at most one straddles two blocks' seam.
        let (_, v) = train_validation_split(1000, 0.1, 5, 50, None);
        let runs = 1 + v.windows(2).filter(|w| w[1] != w[0] + 1).count();
        assert!(runs <= 2, "{runs} runs of consecutive samples");
        assert!(v.iter().all(|&i| v.contains(&(i - i % 50))), "a block is cut: {v:?}");
        // Blocks of one sample are a plain random split: many short runs.
        let (_, v) = train_validation_split(1000, 0.1, 5, 1, None);
        assert!(1 + v.windows(2).filter(|w| w[1] != w[0] + 1).count() > 50);
    }

    /// The split as it was drawn before stretches could be kept whole: runs trained
    /// then must split their data as they did.
    fn fixed_blocks_split(n: usize, fraction: f64, seed: u64, block: usize) -> (Vec<usize>, Vec<usize>) {
        let mut blocks: Vec<usize> = (0..n.div_ceil(block)).collect();
        blocks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let idx: Vec<usize> = blocks.iter().flat_map(|&b| b * block..((b + 1) * block).min(n)).collect();
        let n_val = ((n as f64 * fraction).round() as usize).clamp(1, n - 1);
        let (mut val, mut train) = (idx[..n_val].to_vec(), idx[n_val..].to_vec());
        val.sort_unstable();
        train.sort_unstable();
        (train, val)
    }

    #[test]
    fn without_classes_the_split_is_the_fixed_blocks_one() {
        for (n, block, seed) in [(1000, 100, 0), (7000, 100, 3), (999, 7, 5), (50, 1, 1), (6001, 100, 4)] {
            assert_eq!(train_validation_split(n, 0.1, seed, block, None), fixed_blocks_split(n, 0.1, seed, block));
        }
    }

    #[test]
    fn stretches_of_other_frames_lie_whole_on_one_side() {
        // Crossings of 25–45 frames after gaps of 20–120 clean frames, as the simulator draws them.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut clean = Vec::new();
        while clean.len() < 5000 {
            clean.extend(std::iter::repeat_n(true, rand::Rng::random_range(&mut rng, 20..120)));
            clean.extend(std::iter::repeat_n(false, rand::Rng::random_range(&mut rng, 25..45)));
        }
        let n = clean.len();
        for seed in 0..20 {
            let (train, val) = train_validation_split(n, 0.1, seed, 100, Some(&clean));
            let mut side = vec![None; n];
            for &i in &train {
                side[i] = Some(false);
            }
            for &i in &val {
                assert!(side[i].is_none(), "sample {i} on both sides");
                side[i] = Some(true);
            }
            assert!(side.iter().all(Option::is_some), "not a partition");
            // Every neighbouring pair on two sides of the split is a pair of clean frames.
            for i in 1..n {
                if side[i] != side[i - 1] {
                    assert!(clean[i - 1] && clean[i], "seed {seed}: the split cuts between {} and {i}", i - 1);
                }
            }
            // The fraction, up to the rest of one stretch of other frames and its seam.
            let target = (n as f64 * 0.1).round() as usize;
            assert!((target..=target + 45).contains(&val.len()), "seed {seed}: {} validation samples", val.len());
        }
        // With no clean frame there is no seam: cut at the fraction all the same.
        let (train, val) = train_validation_split(300, 0.1, 1, 100, Some(&[false; 300]));
        assert_eq!((train.len(), val.len()), (270, 30));
    }

    #[test]
    fn epoch_orders_differ_between_epochs() {
        assert_ne!(epoch_order(50, 1, 0), epoch_order(50, 1, 1));
        assert_eq!(epoch_order(50, 1, 2), epoch_order(50, 1, 2));
    }
}
