//! The alignment on a real texture: a frame of the TUM fr1/xyz slice (a desk
//! seen by a Kinect), resampled at known planar motions, must give the motion back.

use dice_vo::{AlignConfig, GreyImage, align, warp};

/// The first frame of the slice, greyscale in [0, 1].
fn texture() -> GreyImage {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data-fixtures/tum-fr1-xyz-37/texture.png");
    let img = image::open(path).expect("the TUM slice in data-fixtures").to_luma32f();
    GreyImage::new(img.width() as usize, img.height() as usize, img.into_raw())
}

/// A `w`×`h` window of `src` at `origin`: pixel p shows src(origin + W(p; motion)).
fn view(src: &GreyImage, origin: (f64, f64), w: usize, h: usize, motion: &[f64; 3]) -> GreyImage {
    let c = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = warp((x as f64, y as f64), c, motion, 1.0);
            data.push(src.bilinear(origin.0 + u, origin.1 + v).expect("inside the source"));
        }
    }
    GreyImage::new(w, h, data)
}

#[test]
fn recovers_known_shifts_and_rotations_of_a_real_texture() {
    let src = texture();
    let origin = (120.0, 90.0);
    let previous = view(&src, origin, 320, 240, &[0.0; 3]);
    for truth in [[3.0, -2.0, 0.0], [-7.5, 4.25, 0.0], [0.0, 0.0, 0.03], [6.0, 5.0, -0.05], [-12.0, 9.0, 0.08]] {
        // current(p) = src(origin + W(p; ξ)) = previous(W(p; ξ)): ξ is the motion to find.
        let current = view(&src, origin, 320, 240, &truth);
        let a = align(&previous, &current, &AlignConfig::default());
        let err = [a.motion[0] - truth[0], a.motion[1] - truth[1], a.motion[2] - truth[2]];
        assert!(err[0].abs() < 0.05 && err[1].abs() < 0.05 && err[2].abs() < 5e-4, "{truth:?}: got {:?}", a.motion);
        assert!(a.overlap > 0.8 && a.rms_residual < 0.02, "{truth:?}: {a:?}");
        // The Cramér–Rao bound of a well-textured frame is tight, and positive definite.
        let c = a.covariance;
        assert!(c.cholesky().is_some() && c[(0, 0)].sqrt() < 0.05 && c[(2, 2)].sqrt() < 1e-3, "{c}");
    }
}

#[test]
fn noise_raises_the_cramer_rao_bound_as_sigma_squared() {
    // With i.i.d. noise of deviation σ added to the current frame, σ̂² ≈ σ² and the
    // bound scales with it: quadrupling σ multiplies the covariance by about 16.
    let src = texture();
    let previous = view(&src, (120.0, 90.0), 320, 240, &[0.0; 3]);
    let truth = [2.0, 1.0, 0.01];
    let clean = view(&src, (120.0, 90.0), 320, 240, &truth);
    let noisy = |sigma: f32| {
        // A fixed pseudo-random sequence (xorshift), uniform with deviation sigma.
        let mut state = 0x9e3779b97f4a7c15u64;
        let data = clean
            .data
            .iter()
            .map(|&v| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5;
                v + sigma * 12f32.sqrt() * u
            })
            .collect();
        GreyImage::new(clean.width, clean.height, data)
    };
    let (a, b) = (
        align(&previous, &noisy(0.01), &AlignConfig::default()),
        align(&previous, &noisy(0.04), &AlignConfig::default()),
    );
    assert!(
        (a.rms_residual - 0.01).abs() < 0.002 && (b.rms_residual - 0.04).abs() < 0.006,
        "{} {}",
        a.rms_residual,
        b.rms_residual
    );
    let ratio = b.covariance[(0, 0)] / a.covariance[(0, 0)];
    assert!((10.0..25.0).contains(&ratio), "{ratio}");
}

#[test]
fn a_blank_frame_gives_a_huge_bound() {
    let flat = GreyImage::new(320, 240, vec![0.5; 320 * 240]);
    let mut noisy = flat.clone();
    for (i, v) in noisy.data.iter_mut().enumerate() {
        *v += 0.01 * ((i * 7919 % 101) as f32 / 101.0 - 0.5);
    }
    let a = align(&flat, &noisy, &AlignConfig::default());
    assert!(a.covariance[(0, 0)] > 1.0, "{}", a.covariance);
}

#[test]
fn the_robust_motion_ignores_an_occluder_that_pulls_least_squares() {
    // An occluder: a quarter of the current frame shows the texture moved by another
    // motion (a person walking across). Least squares splits the difference; Tukey's
    // biweight gives the occluder's pixels no weight and finds the camera's motion.
    let src = texture();
    let origin = (120.0, 90.0);
    let previous = view(&src, origin, 320, 240, &[0.0; 3]);
    let truth = [4.0, -3.0, 0.02];
    let mut current = view(&src, origin, 320, 240, &truth);
    let walker = view(&src, origin, 320, 240, &[7.0, -1.0, 0.02]);
    for y in 60..180 {
        for x in 80..240 {
            current.data[y * 320 + x] = walker.data[y * 320 + x];
        }
    }
    let a = align(&previous, &current, &AlignConfig::default());
    let off = |m: &[f64; 3]| ((m[0] - truth[0]).powi(2) + (m[1] - truth[1]).powi(2)).sqrt();
    assert!(off(&a.motion) > 0.5, "the occluder should pull least squares: {:?}", a.motion);
    assert!(off(&a.robust_motion) < 0.05 && (a.robust_motion[2] - truth[2]).abs() < 5e-4, "{:?}", a.robust_motion);
    // Without the occluder both estimates agree with the truth.
    let clean = align(&previous, &view(&src, origin, 320, 240, &truth), &AlignConfig::default());
    assert!(off(&clean.robust_motion) < 0.05 && off(&clean.motion) < 0.05, "{clean:?}");
}
