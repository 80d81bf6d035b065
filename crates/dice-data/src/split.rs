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
pub fn train_validation_split(n: usize, validation_fraction: f64, seed: u64, block: usize) -> (Vec<usize>, Vec<usize>) {
    let block = block.max(1);
    let mut blocks: Vec<usize> = (0..n.div_ceil(block)).collect();
    blocks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let idx: Vec<usize> = blocks.iter().flat_map(|&b| b * block..((b + 1) * block).min(n)).collect();
    let mut n_val = (n as f64 * validation_fraction).round() as usize;
    if validation_fraction > 0.0 && n >= 2 {
        n_val = n_val.clamp(1, n - 1);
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
            let (t, v) = train_validation_split(1000, 0.1, 3, block);
            assert_eq!(v.len(), 100);
            let mut all: Vec<usize> = t.iter().chain(&v).copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..1000).collect::<Vec<_>>());
            assert_eq!(train_validation_split(1000, 0.1, 3, block), (t.clone(), v.clone()));
            assert_ne!(train_validation_split(1000, 0.1, 4, block).1, v);
        }
    }

    #[test]
    fn blocks_keep_neighbours_together() {
        // Blocks of 50: the validation split is two whole blocks, so of the 99
        // neighbouring pairs inside it at most one straddles two blocks' seam.
        let (_, v) = train_validation_split(1000, 0.1, 5, 50);
        let runs = 1 + v.windows(2).filter(|w| w[1] != w[0] + 1).count();
        assert!(runs <= 2, "{runs} runs of consecutive samples");
        assert!(v.iter().all(|&i| v.contains(&(i - i % 50))), "a block is cut: {v:?}");
        // Blocks of one sample are a plain random split: many short runs.
        let (_, v) = train_validation_split(1000, 0.1, 5, 1);
        assert!(1 + v.windows(2).filter(|w| w[1] != w[0] + 1).count() > 50);
    }

    #[test]
    fn epoch_orders_differ_between_epochs() {
        assert_ne!(epoch_order(50, 1, 0), epoch_order(50, 1, 1));
        assert_eq!(epoch_order(50, 1, 2), epoch_order(50, 1, 2));
    }
}
