//! Batches for Burn: the prepared frames and scaled errors (and, for the sequence
//! model, each sample's previous error) live as tensors on the device for the whole
//! run (decoded once, never copied per epoch), and a batch is a `select` of sample
//! indices from them.

use burn::tensor::{Device, Int, Tensor, TensorData};

/// A batch of images `[b, c, h, w]` (c = 1, or 2 for a pair) and errors `[b, p]`.
pub struct Batch {
    /// The images.
    pub images: Tensor<4>,
    /// The (scaled) errors.
    pub errors: Tensor<2>,
    /// Each sample's previous (scaled) error, zero where a run starts: for a
    /// carry-over network only.
    pub previous: Option<Tensor<2>>,
}

/// Holds a prepared set on a device and cuts batches from it.
#[derive(Clone)]
pub struct TensorBatcher {
    images: Tensor<4>,
    errors: Tensor<2>,
    previous: Option<Tensor<2>>,
    len: usize,
}

impl TensorBatcher {
    /// Moves `n` samples (`images`, `[n, channels, h, w]` row-major, as
    /// [`dice_data::frames::load_frames`] decodes them), their errors (`[n, p]`
    /// row-major) and, for a carry-over network, their previous errors (`[n, p]`)
    /// onto `device`.
    pub fn new(
        images: Vec<f32>,
        [channels, height, width]: [usize; 3],
        (errors, previous): (Vec<f32>, Option<Vec<f32>>),
        p: usize,
        device: &Device,
    ) -> Self {
        let n = errors.len() / p;
        assert_eq!(images.len(), n * channels * height * width, "one sample per error row");
        assert!(previous.as_ref().is_none_or(|v| v.len() == errors.len()), "one previous error per error");
        Self {
            images: Tensor::from_data(TensorData::new(images, [n, channels, height, width]), device),
            errors: Tensor::from_data(TensorData::new(errors, [n, p]), device),
            previous: previous.map(|v| Tensor::from_data(TensorData::new(v, [n, p]), device)),
            len: n,
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.len
    }

    /// The samples at `indices`, in that order.
    pub fn batch(&self, indices: &[usize]) -> Batch {
        let device = self.errors.device();
        let idx: Vec<i64> = indices.iter().map(|&i| i as i64).collect();
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [indices.len()]), &device);
        Batch {
            images: self.images.clone().select(0, idx.clone()),
            errors: self.errors.clone().select(0, idx.clone()),
            previous: self.previous.clone().map(|v| v.select(0, idx)),
        }
    }

    /// The samples' frames at `indices`, in that order, `[len, c, h, w]` row-major (a copy).
    pub fn frames(&self, indices: &[usize]) -> Vec<f32> {
        self.batch(indices).images.into_data().try_to_vec::<f32>().expect("frames are f32")
    }

    /// Consecutive batches of at most `size` samples covering every sample in order.
    pub fn batches_in_order(&self, size: usize) -> impl Iterator<Item = Batch> + '_ {
        (0..self.len).step_by(size.max(1)).map(move |start| {
            let end = (start + size.max(1)).min(self.len);
            Batch {
                images: self.images.clone().narrow(0, start, end - start),
                errors: self.errors.clone().narrow(0, start, end - start),
                previous: self.previous.clone().map(|v| v.narrow(0, start, end - start)),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_select_the_right_rows() {
        let device = Device::flex();
        let images: Vec<f32> = (0..4 * 2 * 3).map(|v| v as f32).collect();
        let errors = vec![0.0, 1.0, 10.0, 11.0, 20.0, 21.0, 30.0, 31.0];
        let previous: Vec<f32> = errors.iter().map(|e| -e).collect();
        let b = TensorBatcher::new(images, [1, 2, 3], (errors, Some(previous)), 2, &device);
        let batch = b.batch(&[3, 1]);
        assert_eq!(batch.errors.into_data().try_to_vec::<f32>().unwrap(), vec![30.0, 31.0, 10.0, 11.0]);
        let previous = batch.previous.unwrap().into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(previous, vec![-30.0, -31.0, -10.0, -11.0]);
        assert_eq!(batch.images.dims(), [2, 1, 2, 3]);
        assert_eq!(batch.images.into_data().try_to_vec::<f32>().unwrap()[0], 18.0);
        assert_eq!(b.frames(&[2]), (12..18).map(|v| v as f32).collect::<Vec<_>>());
        let sizes: Vec<usize> = b.batches_in_order(3).map(|b| b.errors.dims()[0]).collect();
        assert_eq!(sizes, vec![3, 1]);
    }
}
