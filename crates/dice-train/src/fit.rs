//! The training loop: mini-batch descent on the loss of Eq. 13, the mean over
//! the batch of ½(Σd + eᵀR⁻¹e), in the scaled error units of
//! [`dice_model::ModelMeta::error_scale`].
//!
//! The step size at each mini-batch is the optimiser's `learning_rate` times the
//! config's [`crate::LearningRateSchedule`] factor (constant, or cosine annealing
//! over the whole run).
//!
//! Each epoch shuffles the training split with a seed derived from the run's
//! seed and the epoch, and seeds dropout the same way, so an interrupted run
//! resumed from its checkpoint repeats the uninterrupted one. After each epoch
//! the validation split is scored (NLL, and KLD where true covariances exist),
//! the best model is kept, metrics.csv and the checkpoint are rewritten, and
//! training stops early once the validation NLL has not improved for
//! `patience` epochs.
//!
//! For a carry-over network (the sequence model of issue 47) the loss is taken on
//! the innovation w = e − A e_prev ([`dice_model::ldl::innovation`]): each sample
//! carries its previous error, so the conditional likelihood of e_i given e_{i−1}
//! is exact in any shuffled batch.
//!
//! With `mirror` in the config, each batch is shown mirrored by one of the
//! allowed mirrors (or none), drawn from the run's seed, the epoch and the
//! batch: a mirrored image with its error's signs changed is a sample of the
//! same sensor, four times the appearances for the network to generalise from.

use std::time::Instant;

use crate::batcher::{Batch, TensorBatcher};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use burn::tensor::{Tensor, TensorData};
use dice_core::covariance::{alpha_to_cov, kl_divergence, n_params};
use dice_data::atomic::crash_point;
use dice_data::split::epoch_order;
use dice_model::DiceNet;
use dice_model::ldl::{beta_nll_loss, innovation, ldl_nll, ldl_nll_loss, student_t_nll_loss};
use nalgebra::DMatrix;

use crate::config::{Loss, MirrorSigns};
use crate::run::{TrainState, save_checkpoint};
use crate::{TrainConfig, TrainError};
use dice_data::run::{MetricsRow, RunDir};

/// Progress reported to the caller.
pub enum Event<'a> {
    /// An epoch begins.
    EpochStart {
        /// 1-based epoch.
        epoch: usize,
        /// Last epoch.
        epochs: usize,
        /// Batches in it.
        batches: usize,
    },
    /// A batch is done.
    Batch {
        /// Its loss (Eq. 13, scaled units).
        loss: f64,
    },
    /// An epoch is done and saved.
    EpochEnd(&'a MetricsRow),
}

/// The prepared data of a run.
pub struct FitData {
    /// The training split.
    pub train: TensorBatcher,
    /// The validation split, if any.
    pub valid: Option<TensorBatcher>,
    /// True covariances of the validation split in scaled units, if known.
    pub valid_true_cov: Option<Vec<DMatrix<f64>>>,
    /// ½p ln 2π + Σ ln s_k: added to the scaled loss gives the NLL in data units.
    pub nll_offset: f64,
}

/// Scores `net` (switched to validation mode) on `set`: mean scaled loss and mean KLD.
pub fn validate(
    net: &DiceNet,
    set: &TensorBatcher,
    true_cov: Option<&[DMatrix<f64>]>,
    batch: usize,
) -> (f64, Option<f64>) {
    let net = net.valid();
    let mut total = 0.0;
    let mut alphas: Vec<f32> = Vec::new();
    for b in set.batches_in_order(batch) {
        let (alpha, errors) = loss_inputs(net.forward(b.images), b.errors, b.previous);
        if true_cov.is_some() {
            alphas.extend(alpha.clone().into_data().try_to_vec::<f32>().expect("f32"));
        }
        let nll = ldl_nll(alpha, errors).sum().into_scalar::<f32>() as f64;
        total += nll;
    }
    let kld = true_cov.map(|t| {
        let p = t[0].nrows();
        let q = alphas.len() / t.len();
        let sum: f64 = alphas
            .chunks(q)
            .zip(t)
            .map(|(a, rt)| {
                let a: Vec<f64> = a.iter().map(|&v| v as f64).collect();
                kl_divergence(&alpha_to_cov(&a, p), rt).unwrap_or(f64::INFINITY)
            })
            .sum();
        sum / t.len() as f64
    });
    (total / set.len() as f64, kld)
}

/// The loss's inputs from the network's output `out`: α and the errors, or for a
/// carry-over network (`previous` given) α and the innovation e − A e_prev.
fn loss_inputs(out: Tensor<2>, errors: Tensor<2>, previous: Option<Tensor<2>>) -> (Tensor<2>, Tensor<2>) {
    let Some(previous) = previous else { return (out, errors) };
    let p = errors.dims()[1];
    let q = n_params(p);
    let (alpha, b) = (out.clone().narrow(1, 0, q), out.narrow(1, q, p * p));
    (alpha, innovation(b, errors, previous))
}

/// A 64-bit hash of the seed, the epoch and the batch (SplitMix64's finaliser).
fn mix(seed: u64, epoch: usize, batch: usize) -> u64 {
    let mut z =
        seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (batch as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The batch under the `draw`-th of the mirrors `m` allows (none, left–right,
/// top–bottom, both), its errors' (and previous errors') signs changed to match.
fn mirrored(batch: Batch, m: &MirrorSigns, draw: u64) -> Batch {
    let mut choices: Vec<(bool, bool)> = vec![(false, false)];
    if m.horizontal.is_some() {
        choices.push((true, false));
    }
    if m.vertical.is_some() {
        choices.push((false, true));
    }
    if m.horizontal.is_some() && m.vertical.is_some() {
        choices.push((true, true));
    }
    let (h, v) = choices[(draw % choices.len() as u64) as usize];
    let Batch { mut images, errors, previous } = batch;
    let p = errors.dims()[1];
    let mut signs = vec![1.0f32; p];
    for (on, axis, s) in [(h, 3, &m.horizontal), (v, 2, &m.vertical)] {
        if on {
            images = images.flip([axis]);
            for (a, b) in signs.iter_mut().zip(s.as_deref().expect("chosen only when given")) {
                *a *= *b as f32;
            }
        }
    }
    if signs.iter().all(|&s| s == 1.0) {
        return Batch { images, errors, previous };
    }
    let signs = Tensor::<2>::from_data(TensorData::new(signs, [1, p]), &errors.device());
    Batch { images, errors: errors * signs.clone(), previous: previous.map(|v| v * signs) }
}

/// Batches whose losses are read back to the host at once. Each read waits for the
/// device to finish, so reading one per batch would stall a GPU between batches;
/// the losses stay on the device, one scalar each, until they are read together.
const LOSS_READBACK_BATCHES: usize = 32;

/// Reads the batch losses in `pending` (each with its batch's size), the last of
/// them batch `last` of the epoch, in one transfer; reports each, and returns
/// their size-weighted sum, or the first that is not finite as an error.
fn read_back_losses(
    pending: &mut Vec<(Tensor<1>, usize)>,
    epoch: usize,
    last: usize,
    on: &mut dyn FnMut(Event),
) -> Result<f64, TrainError> {
    let sizes: Vec<usize> = pending.iter().map(|(_, size)| *size).collect();
    let losses = Tensor::cat(pending.drain(..).map(|(loss, _)| loss).collect(), 0);
    let values = losses.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 losses");
    let first = last + 1 - values.len();
    let mut sum = 0.0;
    for (k, (&value, size)) in values.iter().zip(sizes).enumerate() {
        let value = value as f64;
        if !value.is_finite() {
            return Err(TrainError::NonFinite { epoch, batch: first + k, loss: value });
        }
        sum += value * size as f64;
        on(Event::Batch { loss: value });
    }
    Ok(sum)
}

/// Trains `net` (on the autodiff `device`) from `state` to `cfg.epochs`, saving as it goes.
#[allow(clippy::too_many_arguments)]
pub fn fit(
    mut net: DiceNet,
    mut optim: ModuleOptimizer,
    mut state: TrainState,
    data: &FitData,
    cfg: &TrainConfig,
    run: &RunDir,
    device: &Device,
    on: &mut dyn FnMut(Event),
) -> Result<TrainState, TrainError> {
    let n = data.train.len();
    let bs = cfg.batch_size.min(n).max(1);
    let batches = n.div_ceil(bs);
    let lr = cfg.optimizer.learning_rate();
    let steps = cfg.epochs * batches;
    for epoch in state.epochs_done + 1..=cfg.epochs {
        if state.finished(cfg.epochs, cfg.patience) {
            break;
        }
        let started = Instant::now();
        on(Event::EpochStart { epoch, epochs: cfg.epochs, batches });
        device.seed(cfg.seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64));
        let order = epoch_order(n, cfg.seed, epoch);
        let mut loss_sum = 0.0;
        let mut pending = Vec::with_capacity(LOSS_READBACK_BATCHES);
        for (b, idx) in order.chunks(bs).enumerate() {
            let mut batch = data.train.batch(idx);
            if let Some(m) = &cfg.mirror {
                batch = mirrored(batch, m, mix(cfg.seed, epoch, b));
            }
            let (alpha, errors) = loss_inputs(net.forward(batch.images), batch.errors, batch.previous);
            let loss = match cfg.loss {
                Loss::Nll => ldl_nll_loss(alpha, errors),
                Loss::BetaNll { beta } => beta_nll_loss(alpha, errors, beta),
                Loss::StudentT { nu } => student_t_nll_loss(alpha, errors, nu),
            };
            pending.push((loss.clone().inner(), idx.len()));
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            let step = (epoch - 1) * batches + b;
            net = optim.step(lr * cfg.learning_rate_schedule.factor(step, steps), net, grads);
            crash_point("batch");
            if pending.len() == LOSS_READBACK_BATCHES || b + 1 == batches {
                loss_sum += read_back_losses(&mut pending, epoch, b + 1, on)?;
            }
        }
        let train_nll = loss_sum / n as f64 + data.nll_offset;
        let (val_nll, val_kld) = match &data.valid {
            Some(v) => {
                let (nll, kld) = validate(&net, v, data.valid_true_cov.as_deref(), bs.max(256));
                (Some(nll + data.nll_offset), kld)
            }
            None => (None, None),
        };
        let score = val_nll.unwrap_or(train_nll);
        if !score.is_finite() {
            return Err(TrainError::NonFinite { epoch, batch: batches, loss: score });
        }
        let improved = state.best.is_none_or(|(best, _)| score < best);
        if improved {
            state.best = Some((score, epoch));
        }
        let row = MetricsRow { epoch, train_nll, val_nll, val_kld, seconds: started.elapsed().as_secs_f64() };
        state.rows.push(row.clone());
        state.epochs_done = epoch;
        save_checkpoint(run, &net, &optim, &mut state, improved)?;
        run.write_metrics(&state.rows)?;
        on(Event::EpochEnd(&row));
    }
    Ok(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirrors_reverse_the_image_and_change_the_error_signs() {
        let device = Device::flex();
        // One 2×3 image with distinct pixels, and one error (1, 2, 3).
        let images = Tensor::<4>::from_data(
            TensorData::new((0..6).map(|v| v as f32).collect::<Vec<_>>(), [1, 1, 2, 3]),
            &device,
        );
        let errors = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 3]), &device);
        let m = MirrorSigns {
            horizontal: Some(vec![-1.0, 1.0, -1.0]),
            vertical: Some(vec![1.0, -1.0, -1.0]),
            from_mount: false,
        };
        let run = |draw| {
            let previous = Some(errors.clone() * 2.0);
            let b = mirrored(Batch { images: images.clone(), errors: errors.clone(), previous }, &m, draw);
            let (e, prev) = (b.errors.into_data().try_to_vec::<f32>().unwrap(), b.previous.unwrap());
            assert_eq!(prev.into_data().try_to_vec::<f32>().unwrap(), e.iter().map(|v| v * 2.0).collect::<Vec<_>>());
            (b.images.into_data().try_to_vec::<f32>().unwrap(), e)
        };
        assert_eq!(run(0), (vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0], vec![1.0, 2.0, 3.0]));
        assert_eq!(run(1), (vec![2.0, 1.0, 0.0, 5.0, 4.0, 3.0], vec![-1.0, 2.0, -3.0]));
        assert_eq!(run(2), (vec![3.0, 4.0, 5.0, 0.0, 1.0, 2.0], vec![1.0, -2.0, -3.0]));
        assert_eq!(run(3), (vec![5.0, 4.0, 3.0, 2.0, 1.0, 0.0], vec![-1.0, -2.0, 3.0]));
    }

    #[test]
    fn losses_read_back_together_are_weighted_by_batch_size_and_the_first_bad_one_is_named() {
        let device = Device::flex();
        let scalar = |v: f32| Tensor::<1>::from_data(TensorData::new(vec![v], [1]), &device);
        let mut seen = Vec::new();
        let mut pending = vec![(scalar(1.5), 10), (scalar(-2.0), 10), (scalar(4.0), 5)];
        let sum = read_back_losses(&mut pending, 2, 25, &mut |e| {
            if let Event::Batch { loss } = e {
                seen.push(loss)
            }
        })
        .unwrap();
        assert_eq!(sum, 1.5 * 10.0 - 2.0 * 10.0 + 4.0 * 5.0);
        assert_eq!(seen, [1.5, -2.0, 4.0]);
        assert!(pending.is_empty());
        // Batches 23 … 26 of epoch 4: the first non-finite one is 25.
        let mut pending = vec![(scalar(1.0), 8), (scalar(1.0), 8), (scalar(f32::NAN), 8), (scalar(f32::INFINITY), 8)];
        match read_back_losses(&mut pending, 4, 26, &mut |_| {}) {
            Err(TrainError::NonFinite { epoch: 4, batch: 25, loss }) => assert!(loss.is_nan()),
            other => panic!("{:?}", other.map_err(|e| e.to_string())),
        }
    }

    #[test]
    fn mirror_draws_cover_every_choice() {
        let seen: std::collections::BTreeSet<u64> = (0..64).map(|b| mix(7, 3, b) % 4).collect();
        assert_eq!(seen.len(), 4);
        assert_ne!(mix(7, 3, 0), mix(7, 4, 0));
    }
}
