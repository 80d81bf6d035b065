//! Speed of the paper's network (Sec. V-C: two 5×5×32 convolutions with 2×2
//! pooling, 256 hidden units, 50 % dropout, 6 outputs for p = 3, on 48×64
//! frames) on the CPU backend dice uses (burn-flex): training samples per
//! second at mini-batch 500 (forward, Eq. 13 loss, backward and a Nesterov SGD
//! step), and inference frames per second at batch 1 and 256; each the median
//! of 7 timed runs after a warm-up; and the familiarity guard's search (4096
//! reference frames of this network's guard features) at batch 256, beside the
//! forward pass it follows. With `DICE_BENCH_FRAMES=DIR` it also times
//! decoding DIR's PNG files alone (`image::open`, greyscale), on one thread and
//! on every core.
//!
//! Run with `cargo bench --workspace --bench speed`, or `scripts/bench.sh`,
//! which runs the same network in JAX beside it and prints the ratios.

use std::time::Instant;

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use dice_model::inference::FastNet;
use dice_model::ldl::ldl_nll_loss;
use dice_model::network::NetworkConfig;
use dice_model::{DiceNet, Familiarity};
use dice_train::OptimizerConfig;
use rayon::prelude::*;

/// The `dice` binary's allocator (see crates/dice-cli/src/main.rs).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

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

/// Deterministic pseudo-random values in [−1, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

fn main() {
    let device = Device::flex();
    let cfg = NetworkConfig::default();
    let (h, w, p) = (cfg.input_height, cfg.input_width, 3);
    let images = |b: usize, d: &Device| Tensor::<4>::from_data(TensorData::new(values(b * h * w, 1), [b, 1, h, w]), d);

    let ad = device.clone().autodiff();
    ad.seed(0);
    let mut net = DiceNet::new(&cfg, p, &ad);
    let optimizer = OptimizerConfig::default();
    let mut optim = optimizer.build(None);
    let batch = 500;
    let (x, e) = (images(batch, &ad), Tensor::<2>::from_data(TensorData::new(values(batch * p, 2), [batch, p]), &ad));
    let train = median_seconds(|| {
        let loss = ldl_nll_loss(net.forward(x.clone()), e.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(optimizer.learning_rate(), net.clone(), grads);
        std::hint::black_box(loss.into_scalar::<f32>());
    });
    println!("train_samples_per_s {:.1}", batch as f64 / train);

    // Inference as `dice predict` runs it (FastNet), and through Burn's own forward.
    let net = DiceNet::new(&cfg, p, &device).valid();
    let fast = FastNet::from_net(&net, &cfg, p);
    for b in [1, 256] {
        // Many batches of one, so that a timed run is not a single call.
        let reps = if b == 1 { 64 } else { 1 };
        let pixels = values(b * h * w, 1);
        let t = median_seconds(|| {
            for _ in 0..reps {
                std::hint::black_box(fast.forward(&pixels, b, false));
            }
        });
        println!("infer_batch{b}_frames_per_s {:.1}", (b * reps) as f64 / t);
        let x = images(b, &device);
        let t = median_seconds(|| {
            for _ in 0..reps {
                std::hint::black_box(net.forward(x.clone()).into_data());
            }
        });
        println!("infer_burn_batch{b}_frames_per_s {:.1}", (b * reps) as f64 / t);
    }

    // The guard's features: each conv block's channel means and the penultimate layer.
    let r: usize = cfg.guard_feature_blocks().iter().sum();
    let features = |n: usize, seed: u64| values(n * r, seed).chunks(r).map(<[f32]>::to_vec).collect::<Vec<_>>();
    let guard =
        Familiarity::fit(&features(4096, 3), &features(256, 4), &cfg.guard_feature_blocks(), "bench", 5, 0.99, 4096)
            .expect("a guard");
    let queries = features(256, 5);
    let t = median_seconds(|| {
        std::hint::black_box(guard.familiarity(&queries));
    });
    println!("guard_batch256_frames_per_s {:.1}", 256.0 / t);

    if let Ok(dir) = std::env::var("DICE_BENCH_FRAMES") {
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .expect("DICE_BENCH_FRAMES is a directory")
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "png"))
            .collect();
        files.sort();
        let t = median_seconds(|| {
            for f in &files {
                std::hint::black_box(image::open(f).expect("a PNG").to_luma8());
            }
        });
        println!("decode_png_frames_per_s {:.1}", files.len() as f64 / t);
        // The same on every core, as `dice predict` decodes.
        let t = median_seconds(|| {
            files.par_iter().for_each(|f| {
                std::hint::black_box(image::open(f).expect("a PNG").to_luma8());
            });
        });
        println!("decode_png_parallel_frames_per_s {:.1}", files.len() as f64 / t);
    }
}
