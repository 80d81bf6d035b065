//! CELLO query cost against training-set size: predictions per second with
//! 1k, 4k and 16k training samples (k-d tree neighbours, then the kernel
//! estimate), each the median of 7 timed runs after a warm-up, and the ratio to
//! a brute-force scan over all samples measured in the same run.
//!
//! Run with `cargo bench --workspace --bench cello` (or `experiments/speed/bench-cello.sh`).

use std::time::Instant;

use dice_eval::cello::{Cello, N_FEATURES, kernel_estimate};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};

fn cloud(n: usize, rng: &mut impl Rng) -> Vec<[f64; N_FEATURES]> {
    (0..n).map(|_| std::array::from_fn(|_| rng.random_range(0.0..1.0))).collect()
}

fn median_seconds(mut run: impl FnMut()) -> f64 {
    run();
    let mut times: Vec<f64> = (0..7)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[3]
}

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let queries = cloud(2000, &mut rng);
    let prior = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.1, 0.5]);
    println!("{:>8} {:>16} {:>16} {:>12}", "train", "tree pred/s", "brute pred/s", "tree/brute");
    let mut first = None;
    for n in [1_000, 4_000, 16_000] {
        let train = cloud(n, &mut rng);
        let errors: Vec<Vec<f64>> = train.iter().map(|f| vec![f[0] - 0.5, f[1] - 0.5]).collect();
        let mut cello = Cello::fit(&train, &errors, &[], &[], &prior).unwrap();
        cello.k = 32;
        let tree = median_seconds(|| {
            for q in &queries {
                std::hint::black_box(cello.predict(q));
            }
        });
        let brute = median_seconds(|| {
            for q in &queries {
                let z = cello.standardise(q);
                let mut d: Vec<(f64, usize)> = cello
                    .points
                    .iter()
                    .enumerate()
                    .map(|(j, p)| ((0..N_FEATURES).map(|k| (p[k] - z[k]).powi(2)).sum(), j))
                    .collect();
                d.select_nth_unstable_by(31, |a, b| a.0.total_cmp(&b.0));
                std::hint::black_box(kernel_estimate(
                    &d[..32],
                    &cello.errors,
                    cello.bandwidth,
                    cello.prior_weight,
                    &prior,
                ));
            }
        });
        let rate = queries.len() as f64 / tree;
        let base = *first.get_or_insert(rate);
        println!(
            "{n:>8} {rate:>16.0} {:>16.0} {:>12.2}   (tree rate at 1k / here: {:.2}, linear would be {:.0})",
            queries.len() as f64 / brute,
            brute / tree,
            base / rate,
            n as f64 / 1000.0
        );
    }
}
