//! The deterministic train/validation split: a seeded permutation (ChaCha8, so
//! the same seed gives the same split on every platform and version) of blocks
//! of consecutive samples. Blocks of one sample give a plain random split; on a
//! sequence, whose neighbouring frames are near copies of each other, blocks of
//! tens of frames keep the validation split honest (a frame's neighbours are
//! not in the training split beside it, except at a block's ends).

use std::ops::Range;
use std::str::FromStr;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Indices of the training and validation samples, each sorted: a fraction
/// `validation_fraction` of `n` (rounded, at least one when `n` ≥ 2 and the
/// fraction is positive) goes to validation, drawn as whole blocks of `block`
/// consecutive samples in a seeded order (the last block drawn is cut to size).
pub fn train_validation_split(n: usize, validation_fraction: f64, seed: u64, block: usize) -> (Vec<usize>, Vec<usize>) {
    let block = block.max(1);
    let mut blocks: Vec<std::ops::Range<usize>> = (0..n).step_by(block).map(|a| a..(a + block).min(n)).collect();
    blocks.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let idx: Vec<usize> = blocks.into_iter().flatten().collect();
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

/// A part of a data set's samples, `A..B` (0-based, B excluded; either end may be
/// left out: `A..` to the end, `..B` from the start): a labelled data set's rows in
/// labels.csv order, a sequence's labelled motions in time order (motion i ends at
/// associated frame i + 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    /// A.
    pub start: usize,
    /// B; `None`: the end.
    pub end: Option<usize>,
}

impl FrameRange {
    /// The range among `n` samples, or why it does not fit them.
    pub fn resolve(&self, n: usize) -> Result<Range<usize>, String> {
        let end = self.end.unwrap_or(n);
        if end > n {
            return Err(format!("--frames {self}: the data set has {n} samples (0..{n})"));
        }
        if self.start >= end {
            return Err(format!("--frames {self}: no sample in it (of 0..{n})"));
        }
        Ok(self.start..end)
    }
}

impl std::fmt::Display for FrameRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.end {
            Some(end) => write!(f, "{}..{end}", self.start),
            None => write!(f, "{}..", self.start),
        }
    }
}

impl FromStr for FrameRange {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let bad = || format!("`{text}`: expected A..B, A.. or ..B (sample indices from 0, B excluded)");
        let (a, b) = text.trim().split_once("..").ok_or_else(bad)?;
        let index = |s: &str| s.trim().parse::<usize>().map_err(|_| bad());
        let start = if a.trim().is_empty() { 0 } else { index(a)? };
        let end = if b.trim().is_empty() { None } else { Some(index(b)?) };
        Ok(Self { start, end })
    }
}

/// The samples `--frames` names: one range, or several separated by commas
/// (`0..200,400..600`: the folds either side of a held-out block).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameSelection(Vec<FrameRange>);

impl FrameSelection {
    /// The indices among `n` samples, in order, or why the ranges do not fit them
    /// (one past the end, empty, or two that overlap).
    pub fn indices(&self, n: usize) -> Result<Vec<usize>, String> {
        let mut ranges = self.0.iter().map(|r| r.resolve(n)).collect::<Result<Vec<_>, _>>()?;
        ranges.sort_by_key(|r| r.start);
        if let Some(w) = ranges.windows(2).find(|w| w[1].start < w[0].end) {
            return Err(format!(
                "--frames {self}: {}..{} and {}..{} overlap",
                w[0].start, w[0].end, w[1].start, w[1].end
            ));
        }
        Ok(ranges.into_iter().flatten().collect())
    }

    /// The one range, where there is only one.
    pub fn single(&self) -> Option<FrameRange> {
        match self.0.as_slice() {
            [one] => Some(*one),
            _ => None,
        }
    }
}

impl std::fmt::Display for FrameSelection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.0.iter().map(ToString::to_string).collect();
        f.write_str(&parts.join(","))
    }
}

impl FromStr for FrameSelection {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        text.split(',').map(str::parse).collect::<Result<Vec<FrameRange>, _>>().map(Self)
    }
}

impl serde::Serialize for FrameSelection {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for FrameSelection {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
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

    /// The split written another way, as whole blocks numbered and shuffled: runs
    /// trained before must split their data as they did.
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
    fn the_split_is_a_shuffle_of_fixed_blocks() {
        for (n, block, seed) in [(1000, 100, 0), (7000, 100, 3), (999, 7, 5), (50, 1, 1), (6001, 100, 4)] {
            assert_eq!(train_validation_split(n, 0.1, seed, block), fixed_blocks_split(n, 0.1, seed, block));
        }
    }

    #[test]
    fn frame_ranges_parse_and_fit_or_say_why_not() {
        let r = |s: &str| s.parse::<FrameRange>();
        assert_eq!(r("0..400").unwrap().resolve(1000), Ok(0..400));
        assert_eq!(r("400..").unwrap().resolve(1000), Ok(400..1000));
        assert_eq!(r("..10").unwrap().resolve(20), Ok(0..10));
        assert_eq!(r(" 3 .. 5 ").unwrap().to_string(), "3..5");
        let err = r("0..400").unwrap().resolve(300).unwrap_err();
        assert!(err.contains("0..400") && err.contains("300 samples"), "{err}");
        assert!(r("5..5").unwrap().resolve(10).unwrap_err().contains("no sample"));
        for bad in ["5", "a..b", "-1..3", "1...3"] {
            assert!(r(bad).unwrap_err().contains("expected A..B"), "{bad}");
        }
        // Several ranges, in any order, never overlapping.
        let s = |s: &str| s.parse::<FrameSelection>();
        assert_eq!(s("400..600,0..200").unwrap().indices(600), Ok((0..200).chain(400..600).collect()));
        assert_eq!(s("3..5").unwrap().single(), Some(r("3..5").unwrap()));
        assert_eq!(s("0..2,4..").unwrap().single(), None);
        assert!(s("0..10,5..20").unwrap().indices(30).unwrap_err().contains("0..10 and 5..20 overlap"));
        assert!(s("0..10,").unwrap_err().contains("expected A..B"));
        let json = serde_json::to_string(&s("0..2,7..").unwrap()).unwrap();
        assert_eq!(
            (json.as_str(), serde_json::from_str::<FrameSelection>(&json).unwrap()),
            ("\"0..2,7..\"", s("0..2,7..").unwrap())
        );
    }

    #[test]
    fn epoch_orders_differ_between_epochs() {
        assert_ne!(epoch_order(50, 1, 0), epoch_order(50, 1, 1));
        assert_eq!(epoch_order(50, 1, 2), epoch_order(50, 1, 2));
    }
}
