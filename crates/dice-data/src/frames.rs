//! Image preprocessing (Sec. V-A/V-C): decode, convert to greyscale (Rec. 709
//! luma), resize to the model's input with a triangle (bilinear, area-aware
//! when shrinking) filter, and scale to [0, 1]. Frames are decoded in parallel,
//! once per run, into one contiguous `[n, height, width]` buffer.

use std::path::Path;

use image::imageops::FilterType;
use image::{ImageBuffer, ImageReader, Limits, Luma};
use rayon::prelude::*;

use crate::{DataError, Dataset};

/// Largest width or height accepted: the header is checked before decoding.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// Decodes one image file and returns its `height × width` greyscale pixels in [0, 1].
pub fn load_frame(path: &Path, height: usize, width: usize) -> Result<Vec<f32>, String> {
    let mut reader = ImageReader::open(path)
        .map_err(|e| format!("cannot open: {e}"))?
        .with_guessed_format()
        .map_err(|e| format!("cannot read: {e}"))?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| format!("cannot decode the image: {e}"))?;
    let grey: ImageBuffer<Luma<f32>, Vec<f32>> = img.to_luma32f();
    let grey = if grey.width() as usize == width && grey.height() as usize == height {
        grey
    } else {
        image::imageops::resize(&grey, width as u32, height as u32, FilterType::Triangle)
    };
    Ok(grey.into_raw().into_iter().map(|v| v.clamp(0.0, 1.0)).collect())
}

/// Refuses a frame that resolves outside `root` (through a symbolic link).
fn check_inside(root: &Path, path: &Path) -> Result<(), String> {
    if root.as_os_str().is_empty() {
        return Ok(()); // a file named on the command line, not part of a dataset
    }
    let (root, real) = match (root.canonicalize(), path.canonicalize()) {
        (Ok(r), Ok(p)) => (r, p),
        _ => return Ok(()), // a missing file is reported by the decoder
    };
    if real.starts_with(&root) {
        Ok(())
    } else {
        Err(format!("resolves to {}, which leaves the dataset directory (a symbolic link)", real.display()))
    }
}

/// Decodes every frame of `dataset` in parallel into a `[n, height, width]` buffer.
/// The first failure is reported with the line of the file that named the frame.
pub fn load_frames(dataset: &Dataset, height: usize, width: usize) -> Result<Vec<f32>, DataError> {
    let frame = height * width;
    let mut out = vec![0.0_f32; dataset.len() * frame];
    out.par_chunks_mut(frame).enumerate().try_for_each(|(i, dst)| {
        let path = dataset.frame_path(i);
        let pixels = check_inside(&dataset.root, &path).and_then(|()| load_frame(&path, height, width)).map_err(|message| DataError::Frame {
            labels: dataset.source.clone(),
            line: (dataset.samples[i].line > 0).then_some(dataset.samples[i].line),
            frame: path.clone(),
            message,
        })?;
        dst.copy_from_slice(&pixels);
        Ok(())
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greyscale_resize_and_range() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        // Left half black, right half white, 8x8 colour image.
        let img = image::RgbImage::from_fn(8, 8, |x, _| if x < 4 { image::Rgb([0, 0, 0]) } else { image::Rgb([255, 255, 255]) });
        img.save(&path).unwrap();
        let px = load_frame(&path, 2, 2).unwrap();
        assert_eq!(px.len(), 4);
        // Shrinking averages (the filter widens with the ratio): dark left, bright
        // right, symmetric about ½, rows alike.
        assert!(px[0] < 0.3 && px[1] > 0.7, "{px:?}");
        assert!((px[0] + px[1] - 1.0).abs() < 1e-5 && (px[0] - px[2]).abs() < 1e-6, "{px:?}");
        let same = load_frame(&path, 8, 8).unwrap();
        assert_eq!(same[0], 0.0);
        assert_eq!(same[7], 1.0);
    }

    #[test]
    fn missing_and_corrupt_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(load_frame(&dir.path().join("none.png"), 2, 2).unwrap_err().contains("cannot open"));
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        assert!(load_frame(&bad, 2, 2).unwrap_err().contains("cannot decode"));
    }

    /// A PNG whose header claims `width × height` greyscale pixels, and no pixel data.
    fn png_header_only(width: u32, height: u32) -> Vec<u8> {
        let mut ihdr = b"IHDR".to_vec();
        ihdr.extend(width.to_be_bytes());
        ihdr.extend(height.to_be_bytes());
        ihdr.extend([8, 0, 0, 0, 0]);
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        png.extend(13u32.to_be_bytes());
        png.extend(&ihdr);
        png.extend(crc32fast::hash(&ihdr).to_be_bytes());
        png
    }

    #[test]
    fn a_huge_image_header_is_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        std::fs::write(&path, png_header_only(100_000, 100_000)).unwrap();
        let started = std::time::Instant::now();
        let err = load_frame(&path, 48, 64).unwrap_err();
        assert!(err.contains("cannot decode") && err.to_lowercase().contains("limit"), "{err}");
        assert!(started.elapsed().as_secs() < 2, "refused from the header, not after allocating 10 GB");
    }

    #[test]
    fn a_symbolic_link_out_of_the_dataset_is_refused() {
        let outside = tempfile::tempdir().unwrap();
        let secret = outside.path().join("secret.png");
        image::GrayImage::new(4, 4).save(&secret).unwrap();
        let dir = tempfile::tempdir().unwrap();
        std::os::unix::fs::symlink(&secret, dir.path().join("link.png")).unwrap();
        image::GrayImage::new(4, 4).save(dir.path().join("ok.png")).unwrap();
        std::fs::write(dir.path().join("labels.csv"), "frame,e0\nok.png,1\nlink.png,1\n").unwrap();
        let ds = crate::dataset::read_labelled(dir.path()).unwrap();
        let err = load_frames(&ds, 4, 4).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("leaves the dataset directory"), "{err}");
        // A link that stays inside is fine.
        std::fs::remove_file(dir.path().join("link.png")).unwrap();
        std::os::unix::fs::symlink(dir.path().join("ok.png"), dir.path().join("link.png")).unwrap();
        assert!(load_frames(&ds, 4, 4).is_ok());
    }
}
