//! `dice-vo` owns the visual-odometry sensor of the paper's Sec. V-A, for a
//! downward-looking camera over a plane (an optical-flow odometer): dense
//! photometric alignment of two greyscale frames for a planar rigid motion
//! (dx, dy, dθ), as DVO restricted to 2-D, with no motion prior, and the
//! alignment's own Cramér–Rao covariance σ̂²(JᵀJ)⁻¹, and a second, robust estimate
//! of the motion (Tukey's biweight), which an occluder does not pull.
//!
//! [`GreyImage`] is the image type (f32 intensities, row-major); [`align`]
//! estimates the motion with Levenberg–Marquardt on an image pyramid.

mod align;
mod image;

pub use align::{AlignConfig, Alignment, align, warp};
pub use image::GreyImage;
