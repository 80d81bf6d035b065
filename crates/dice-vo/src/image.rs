//! Greyscale images: bilinear sampling, 2×2 down-sampling and gradients.

/// A greyscale image, intensities row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct GreyImage {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height × width` intensities.
    pub data: Vec<f32>,
}

impl GreyImage {
    /// An image from row-major data.
    ///
    /// # Panics
    /// If `data.len() != width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "image data of {width}x{height}");
        Self { width, height, data }
    }

    /// The intensity at column `x`, row `y`.
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear interpolation at (x, y) (pixel centres at integers); `None`
    /// outside `[0, width−1] × [0, height−1]`.
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f64 && y <= (self.height - 1) as f64) {
            return None;
        }
        let (x0, y0) =
            ((x as usize).min(self.width.saturating_sub(2)), (y as usize).min(self.height.saturating_sub(2)));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let bottom = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }

    /// Half the size, each pixel the mean of a 2×2 block (an odd last row or column is dropped).
    pub fn half(&self) -> Self {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (self.at(2 * x, 2 * y), self.at(2 * x + 1, 2 * y));
                let (c, d) = (self.at(2 * x, 2 * y + 1), self.at(2 * x + 1, 2 * y + 1));
                data.push(0.25 * (a + b + c + d));
            }
        }
        Self::new(w, h, data)
    }

    /// Central-difference gradients (∂I/∂x, ∂I/∂y); one-sided at the borders.
    pub fn gradients(&self) -> (Self, Self) {
        let (w, h) = (self.width, self.height);
        let mut gx = vec![0.0; w * h];
        let mut gy = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
                gx[y * w + x] = (self.at(xr, y) - self.at(xl, y)) / (xr - xl).max(1) as f32;
                gy[y * w + x] = (self.at(x, yd) - self.at(x, yu)) / (yd - yu).max(1) as f32;
            }
        }
        (Self::new(w, h, gx), Self::new(w, h, gy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> GreyImage {
        GreyImage::new(4, 3, (0..12).map(|i| (i % 4) as f32 + 10.0 * (i / 4) as f32).collect())
    }

    #[test]
    fn bilinear_is_exact_on_a_linear_ramp() {
        let img = ramp();
        for (x, y) in [(0.0, 0.0), (1.25, 0.5), (3.0, 2.0), (2.9, 1.1)] {
            let v = img.bilinear(x, y).unwrap();
            assert!((v as f64 - (x + 10.0 * y)).abs() < 1e-5, "({x}, {y}): {v}");
        }
        assert!(img.bilinear(3.01, 0.0).is_none() && img.bilinear(-0.01, 0.0).is_none());
    }

    #[test]
    fn gradients_of_a_ramp_are_its_slopes() {
        let (gx, gy) = ramp().gradients();
        assert!(gx.data.iter().all(|&v| (v - 1.0).abs() < 1e-6));
        assert!(gy.data.iter().all(|&v| (v - 10.0).abs() < 1e-6));
    }

    #[test]
    fn half_averages_blocks() {
        let h = ramp().half();
        assert_eq!((h.width, h.height), (2, 1));
        assert_eq!(h.data, vec![5.5, 7.5]);
    }
}
