//! Image preprocessing (Sec. V-A/V-C): decode, convert to greyscale (Rec. 709
//! luma), resize to the model's input with a triangle (bilinear, area-aware
//! when shrinking) filter, and scale to [0, 1]. Frames are decoded in parallel,
//! once per run, into one contiguous `[n, frames, height, width]` buffer.

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use image::{ColorType, DynamicImage, ImageDecoder, ImageReader, Limits};
use rayon::prelude::*;

use crate::{DataError, Dataset};

/// Largest width or height accepted: the header is checked before decoding.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// Largest decoded image accepted, in bytes (`image`'s default allocation limit):
/// a 16384×16384 RGBA image is under the side limit and over this one.
pub const MAX_DECODED_BYTES: u64 = 512 << 20;

/// Decodes one image file and returns its `height × width` greyscale pixels in [0, 1].
pub fn load_frame(path: &Path, height: usize, width: usize) -> Result<Vec<f32>, String> {
    let mut out = vec![0.0; height * width];
    load_frame_into(path, height, width, &mut out)?;
    Ok(out)
}

/// Refuses a JPEG file (it starts FF D8 FF) that does not end with the end-of-image
/// marker FF D9 (zero padding after it allowed): a truncated JPEG decodes without an
/// error, its missing rows filled in, so it must be caught here. Leaves the file at its start.
fn check_jpeg_complete(mut file: &std::fs::File) -> Result<(), String> {
    use std::io::{Read, Seek, SeekFrom};
    let io = |e: std::io::Error| format!("cannot read: {e}");
    let mut head = [0u8; 3];
    let n = file.read(&mut head).map_err(io)?;
    if n == 3 && head == [0xFF, 0xD8, 0xFF] {
        let len = file.metadata().map_err(io)?.len();
        let tail_len = len.min(4096);
        file.seek(SeekFrom::Start(len - tail_len)).map_err(io)?;
        let mut tail = vec![0u8; tail_len as usize];
        file.read_exact(&mut tail).map_err(io)?;
        let end = tail.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
        if end < 2 || tail[end - 2..end] != [0xFF, 0xD9] {
            return Err("a truncated JPEG: the file does not end with the end-of-image marker (FF D9)".into());
        }
    }
    file.seek(SeekFrom::Start(0)).map_err(io)?;
    Ok(())
}

thread_local! {
    /// Each thread's decoded 8-bit pixels and resampling rows, reused from frame to frame
    /// (a fresh 640×480 buffer per frame costs more in page faults than the resize).
    static SCRATCH: RefCell<(Vec<u8>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// [`load_frame`] into `out` (`height × width`). An 8-bit greyscale file is decoded
/// into a reused buffer and resampled from its bytes; any other is converted to
/// luma first. Either way the result is `image`'s `to_luma32f` and
/// `resize(…, FilterType::Triangle)`, value for value.
pub fn load_frame_into(path: &Path, height: usize, width: usize, out: &mut [f32]) -> Result<(), String> {
    let file = dice_core::open_regular(path).map_err(|e| match e {
        dice_core::FileError::Io(_, e) => format!("cannot open: {e}"),
        dice_core::FileError::File(_, m) => m,
        other => other.to_string(),
    })?;
    check_jpeg_complete(&file)?;
    let length = file.metadata().map_err(|e| format!("cannot read: {e}"))?.len();
    let (decoder, w, h) = checked_decoder(std::io::BufReader::new(file), length, MAX_DECODED_BYTES)?;
    decode_into(decoder, w, h, height, width, out)
}

/// The `height × width` greyscale pixels in [0, 1] of an image file's bytes held in
/// memory (a bag's frame), exactly as [`load_frame`] gives them for the same file where
/// both read it, the image at most `max_decoded` bytes decoded (a bag's frames are
/// bounded by the bag's size, [`crate::bag::frame_limit`]).
pub fn frame_from_bytes(bytes: &[u8], height: usize, width: usize, max_decoded: u64) -> Result<Vec<f32>, String> {
    let (decoder, w, h) = checked_bytes(bytes, max_decoded)?;
    let mut out = vec![0.0; height * width];
    decode_into(decoder, w, h, height, width, &mut out)?;
    Ok(out)
}

/// Whether an image file's bytes held in memory pass every check [`frame_from_bytes`]
/// makes before decoding its pixels (a decodable header, the size limits, a whole JPEG).
pub fn check_frame_bytes(bytes: &[u8], max_decoded: u64) -> Result<(), String> {
    checked_bytes(bytes, max_decoded).map(|_| ())
}

fn checked_bytes(bytes: &[u8], max_decoded: u64) -> Result<(impl ImageDecoder + '_, usize, usize), String> {
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) && !bytes[..end].ends_with(&[0xFF, 0xD9]) {
        return Err("a truncated JPEG: it does not end with the end-of-image marker (FF D9)".into());
    }
    checked_decoder(std::io::Cursor::new(bytes), bytes.len() as u64, max_decoded)
}

/// Most bytes a PNG of `length` bytes can inflate to: its pixels are one deflate
/// stream, which expands at most 1032:1 (RFC 1951's longest match of 258 bytes for 2 bits).
fn png_inflated_limit(length: u64) -> u64 {
    length.saturating_mul(1032).saturating_add(1 << 16)
}

/// The bytes a PNG's pixels inflate to, from its IHDR (the 8-byte signature, then the
/// chunk's length, type, width, height, bit depth and colour type): each row's
/// ⌈width · bits per pixel / 8⌉ bytes and its filter byte (interlacing adds a little,
/// which the limit's slack covers). `None` for a header that is not one.
fn png_inflated_size(head: &[u8]) -> Option<u64> {
    if head.len() < 26 || &head[12..16] != b"IHDR" {
        return None;
    }
    let (w, h) = (u32::from_be_bytes(head[16..20].try_into().ok()?), u32::from_be_bytes(head[20..24].try_into().ok()?));
    let channels = match head[25] {
        0 | 3 => 1, // grey, palette
        2 => 3,     // RGB
        4 => 2,     // grey and alpha
        6 => 4,     // RGBA
        _ => return None,
    };
    let row = (w as u64 * head[24] as u64 * channels).div_ceil(8) + 1;
    Some(row.saturating_mul(h as u64))
}

/// A decoder of the image `source` (of `length` bytes) holds, and its width and height,
/// once its header has passed the checks: at most [`MAX_IMAGE_SIDE`] a side and
/// `max_decoded` bytes decoded, not empty, and a PNG's pixels no more than its bytes can
/// inflate to.
fn checked_decoder<'a>(
    mut source: impl std::io::BufRead + std::io::Seek + 'a,
    length: u64,
    max_decoded: u64,
) -> Result<(impl ImageDecoder + 'a, usize, usize), String> {
    let inflated = png_inflated_size(source.fill_buf().map_err(|e| format!("cannot read: {e}"))?);
    let reader = ImageReader::new(source).with_guessed_format().map_err(|e| format!("cannot read: {e}"));
    let mut reader = reader?;
    let inflated = inflated.filter(|_| reader.format() == Some(image::ImageFormat::Png));
    // The decoder's own allocations are bounded; the size is checked here, from the
    // header, so that both limits get one message with the image's figures.
    let mut limits = Limits::default();
    limits.max_alloc = Some(max_decoded);
    reader.limits(limits);
    let decoder = reader.into_decoder().map_err(decode_error)?;
    let (w, h) = decoder.dimensions();
    let decoded = decoder.total_bytes();
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || decoded > max_decoded {
        return Err(format!(
            "the image is too large: {w}x{h} pixels, {} MiB decoded; dice reads images of at most \
             {MAX_IMAGE_SIDE} pixels a side and {} MiB decoded{}",
            decoded.div_ceil(1 << 20),
            max_decoded >> 20,
            if max_decoded < MAX_DECODED_BYTES {
                " from a bag of this size (16 times the bag, at least 32 MiB)"
            } else {
                ""
            }
        ));
    }
    if let Some(inflated) = inflated
        && inflated > png_inflated_limit(length)
    {
        return Err(format!(
            "the PNG's header claims {w}x{h} pixels ({} MiB decoded), more than its {length} bytes can hold \
             (deflate expands at most 1032:1): a corrupt header",
            decoded.div_ceil(1 << 20)
        ));
    }
    if w == 0 || h == 0 {
        return Err(format!("the image is empty ({w}x{h} pixels)"));
    }
    Ok((decoder, w as usize, h as usize))
}

fn decode_error(e: image::ImageError) -> String {
    format!("cannot decode the image: {e}")
}

/// Decodes a checked image (`w × h` pixels) into `out` (see [`load_frame_into`]).
fn decode_into(
    decoder: impl ImageDecoder,
    w: usize,
    h: usize,
    height: usize,
    width: usize,
    out: &mut [f32],
) -> Result<(), String> {
    SCRATCH.with_borrow_mut(|(bytes, rows)| {
        if decoder.color_type() == ColorType::L8 {
            bytes.resize(w * h, 0);
            decoder.read_image(bytes).map_err(decode_error)?;
            // image's u8 → f32 conversion: v / 255.
            resample_triangle(|i| bytes[i] as f32 / 255.0, w, h, width, height, rows, out);
        } else {
            let grey = DynamicImage::from_decoder(decoder).map_err(decode_error)?.to_luma32f();
            resample_triangle(|i| grey.as_raw()[i], w, h, width, height, rows, out);
        }
        out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        Ok(())
    })
}

/// A grey frame of `width × height` row-major values in [0, 1] resized to
/// `to_width × to_height` exactly as a frame read from a file is (the triangle
/// filter of [`load_frame_into`], then clamped to [0, 1]).
pub fn resize_grey(
    pixels: &[f32],
    width: usize,
    height: usize,
    to_width: usize,
    to_height: usize,
) -> Result<Vec<f32>, String> {
    if width == 0 || height == 0 {
        return Err(format!("the image is empty ({width}x{height} pixels)"));
    }
    if pixels.len() != width * height {
        return Err(format!("{} values for {width}x{height} pixels", pixels.len()));
    }
    let (mut rows, mut out) = (Vec::new(), vec![0.0; to_width * to_height]);
    resample_triangle(|i| pixels[i], width, height, to_width, to_height, &mut rows, &mut out);
    out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
    Ok(out)
}

/// The first source sample and the normalised weights of each of `to` output samples
/// resampled from `from`, as `image`'s `FilterType::Triangle`: the triangle kernel,
/// widened by the ratio when shrinking (so that it averages the area), in the same
/// f32 arithmetic.
fn triangle_taps(from: usize, to: usize) -> Vec<(usize, Vec<f32>)> {
    let ratio = from as f32 / to as f32;
    let sratio = ratio.max(1.0);
    (0..to)
        .map(|o| {
            let centre = (o as f32 + 0.5) * ratio;
            let left = ((centre - sratio).floor() as i64).clamp(0, from as i64 - 1);
            let right = ((centre + sratio).ceil() as i64).clamp(left + 1, from as i64);
            let centre = centre - 0.5;
            let mut weights: Vec<f32> =
                (left..right).map(|i| (1.0 - ((i as f32 - centre) / sratio).abs()).max(0.0)).collect();
            let sum: f32 = weights.iter().sum();
            weights.iter_mut().for_each(|w| *w /= sum);
            (left as usize, weights)
        })
        .collect()
}

/// Resamples the `w × h` image `at(i)` (row-major) to `out` (`to_w × to_h`): rows
/// first, then columns, as `image::imageops::resize` does (each sum in the same order).
fn resample_triangle(
    at: impl Fn(usize) -> f32,
    w: usize,
    h: usize,
    to_w: usize,
    to_h: usize,
    rows: &mut Vec<f32>,
    out: &mut [f32],
) {
    if (w, h) == (to_w, to_h) {
        out.iter_mut().enumerate().for_each(|(i, o)| *o = at(i));
        return;
    }
    rows.clear();
    rows.resize(to_h * w, 0.0);
    for ((first, weights), row) in triangle_taps(h, to_h).into_iter().zip(rows.chunks_mut(w)) {
        for (j, &wt) in weights.iter().enumerate() {
            let src = (first + j) * w;
            row.iter_mut().enumerate().for_each(|(x, r)| *r += at(src + x) * wt);
        }
    }
    let taps = triangle_taps(w, to_w);
    for (row, dst) in rows.chunks(w).zip(out.chunks_mut(to_w)) {
        for ((first, weights), d) in taps.iter().zip(dst.iter_mut()) {
            *d = weights.iter().zip(&row[*first..]).fold(0.0, |t, (wt, v)| t + v * wt);
        }
    }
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

/// Decodes every sample of `dataset` in parallel into an `[n, frames, height, width]`
/// buffer: with `frames` = 1 its frame, with 2 its frame and then the frame its
/// motion starts from ([`Dataset::previous_path`]), the input of a pair network.
/// Each file is decoded once (in a sequence a frame is also the next sample's
/// previous frame) and copied where it is named again.
/// The first failure is reported with the line of the file that named the frame.
pub fn load_frames(dataset: &Dataset, frames: usize, height: usize, width: usize) -> Result<Vec<f32>, DataError> {
    assert!((1..=2).contains(&frames), "a sample is one frame or a pair");
    let frame = height * width;
    let paths: Vec<PathBuf> = (0..dataset.len() * frames)
        .map(|k| if k % frames == 0 { dataset.frame_path(k / frames) } else { dataset.previous_path(k / frames) })
        .collect();
    // The first slot that names each slot's file.
    let mut first_of = HashMap::with_capacity(paths.len());
    let source: Vec<usize> = paths.iter().enumerate().map(|(k, path)| *first_of.entry(path).or_insert(k)).collect();
    let mut out = vec![0.0_f32; paths.len() * frame];
    out.par_chunks_mut(frame).enumerate().filter(|&(k, _)| source[k] == k).try_for_each(|(k, dst)| {
        let (i, path) = (k / frames, &paths[k]);
        check_inside(&dataset.root, path).and_then(|()| load_frame_into(path, height, width, dst)).map_err(|message| {
            DataError::Frame {
                labels: dataset.source.clone(),
                line: (dataset.samples[i].line > 0).then_some(dataset.samples[i].line),
                frame: path.clone(),
                message,
            }
        })
    })?;
    for (k, &from) in source.iter().enumerate().filter(|&(k, &from)| from != k) {
        out.copy_within(from * frame..(from + 1) * frame, k * frame);
    }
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
        let img =
            image::RgbImage::from_fn(
                8,
                8,
                |x, _| if x < 4 { image::Rgb([0, 0, 0]) } else { image::Rgb([255, 255, 255]) },
            );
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
    fn frames_equal_images_own_greyscale_and_triangle_resize() {
        use image::imageops::{FilterType, resize};
        let dir = tempfile::tempdir().unwrap();
        let mut state = 12345u32;
        let mut byte = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        };
        // (source w, h) → (target w, h): shrinking by 10, by odd ratios, enlarging, mixed.
        for (i, &((sw, sh), (tw, th))) in
            [((640, 480), (64, 48)), ((37, 23), (8, 5)), ((3, 5), (8, 6)), ((20, 7), (6, 9)), ((9, 9), (9, 9))]
                .iter()
                .enumerate()
        {
            let grey = image::GrayImage::from_fn(sw, sh, |_, _| image::Luma([byte()]));
            let colour = image::RgbImage::from_fn(sw, sh, |_, _| image::Rgb([byte(), byte(), byte()]));
            for (kind, img) in
                [("grey", image::DynamicImage::from(grey)), ("colour", image::DynamicImage::from(colour))]
            {
                let path = dir.path().join(format!("{i}-{kind}.png"));
                img.save(&path).unwrap();
                let luma = img.to_luma32f();
                let raw = luma.as_raw().clone();
                let want: Vec<f32> = if (sw, sh) == (tw, th) {
                    luma.into_raw()
                } else {
                    resize(&luma, tw, th, FilterType::Triangle).into_raw()
                };
                let want: Vec<f32> = want.into_iter().map(|v| v.clamp(0.0, 1.0)).collect();
                let got = load_frame(&path, th as usize, tw as usize).unwrap();
                assert_eq!(got, want, "{sw}x{sh} {kind} to {tw}x{th}");
                // A decoded buffer is resized as the file is.
                let buffer = resize_grey(&raw, sw as usize, sh as usize, tw as usize, th as usize).unwrap();
                assert_eq!(buffer, want, "buffer {sw}x{sh} {kind} to {tw}x{th}");
            }
        }
    }

    #[test]
    fn a_buffer_of_the_wrong_size_is_refused() {
        assert!(resize_grey(&[0.5; 11], 4, 3, 2, 2).unwrap_err().contains("11 values for 4x3 pixels"));
        assert!(resize_grey(&[], 0, 3, 2, 2).unwrap_err().contains("empty"));
    }

    #[test]
    fn missing_and_corrupt_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(load_frame(&dir.path().join("none.png"), 2, 2).unwrap_err().contains("cannot open"));
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        assert!(load_frame(&bad, 2, 2).unwrap_err().contains("cannot decode"));
    }

    #[test]
    fn a_truncated_jpeg_is_refused_and_a_whole_one_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.jpg");
        image::GrayImage::from_fn(64, 48, |x, y| image::Luma([(x * 3 + y * 5) as u8])).save(&path).unwrap();
        let whole = std::fs::read(&path).unwrap();
        assert!(load_frame(&path, 12, 16).is_ok());
        // Zero padding after the end marker is allowed.
        std::fs::write(&path, [whole.as_slice(), &[0u8; 7]].concat()).unwrap();
        assert!(load_frame(&path, 12, 16).is_ok());
        for cut in [whole.len() - 2, whole.len() * 2 / 3, whole.len() / 3] {
            std::fs::write(&path, &whole[..cut]).unwrap();
            let err = load_frame(&path, 12, 16).unwrap_err();
            assert!(err.contains("truncated JPEG"), "cut at {cut}: {err}");
        }
    }

    #[test]
    fn a_fifo_is_refused_before_it_is_opened() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.png");
        assert!(std::process::Command::new("mkfifo").arg(&path).status().unwrap().success());
        // Opening a FIFO for reading would wait for a writer forever: the read runs on a
        // thread of its own so that, without the protection, the test fails instead of hanging.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || tx.send(load_frame(&path, 2, 2)).unwrap());
        let result = rx.recv_timeout(std::time::Duration::from_secs(10)).expect("load_frame hung on a FIFO");
        let err = result.unwrap_err();
        assert!(err.contains("not a regular file"), "{err}");
    }

    /// A PNG whose header claims `width × height` pixels of 8-bit `colour` (PNG's
    /// colour type: 0 grey, 6 RGBA), with one empty data chunk: the header reads, the
    /// pixels do not.
    fn png_header_only(width: u32, height: u32, colour: u8) -> Vec<u8> {
        let mut ihdr = width.to_be_bytes().to_vec();
        ihdr.extend(height.to_be_bytes());
        ihdr.extend([8, colour, 0, 0, 0]);
        let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
        for (kind, data) in [(&b"IHDR"[..], &ihdr[..]), (b"IDAT", &[0x78, 0x9c, 0x03, 0x00]), (b"IEND", &[])] {
            let body: Vec<u8> = kind.iter().chain(data).copied().collect();
            png.extend((data.len() as u32).to_be_bytes());
            png.extend(&body);
            png.extend(crc32fast::hash(&body).to_be_bytes());
        }
        png
    }

    #[test]
    fn images_too_large_by_side_or_by_memory_get_one_message_with_their_figures() {
        let dir = tempfile::tempdir().unwrap();
        // 100000² grey passes both limits; 20000 × 10 only the side limit; 16384 × 9000 RGBA
        // is within the side limit and needs 563 MiB decoded.
        for (w, h, colour, mib) in [(100_000, 100_000, 0, 9537), (20_000, 10, 0, 1), (16_384, 9_000, 6, 563)] {
            let path = dir.path().join(format!("{w}x{h}.png"));
            std::fs::write(&path, png_header_only(w, h, colour)).unwrap();
            let started = std::time::Instant::now();
            let err = load_frame(&path, 48, 64).unwrap_err();
            let figures = format!("{w}x{h} pixels, {mib} MiB decoded");
            assert!(err.contains("too large") && err.contains(&figures), "{err}");
            assert!(started.elapsed().as_secs() < 2, "refused from the header, not after allocating");
        }
        // Under both limits the same headers make a decoding error, not a size one.
        let path = dir.path().join("small.png");
        std::fs::write(&path, png_header_only(64, 48, 6)).unwrap();
        let err = load_frame(&path, 48, 64).unwrap_err();
        assert!(err.contains("cannot decode") && !err.contains("too large"), "{err}");
    }

    #[test]
    fn a_png_header_claiming_more_pixels_than_its_bytes_can_hold_is_refused_before_allocating() {
        let dir = tempfile::tempdir().unwrap();
        // 8192² grey, 64 MiB decoded, within both size limits, from a file of some 60 bytes.
        let path = dir.path().join("claims.png");
        let bytes = png_header_only(8192, 8192, 0);
        std::fs::write(&path, &bytes).unwrap();
        let err = load_frame(&path, 48, 64).unwrap_err();
        let want = format!("claims 8192x8192 pixels (64 MiB decoded), more than its {} bytes can hold", bytes.len());
        assert!(err.contains(&want), "{err}");
        assert!(frame_from_bytes(&bytes, 48, 64, MAX_DECODED_BYTES).unwrap_err().contains(&want));
        // A bag's frames are bounded by the bag (a PNG inside zstd can come from a few
        // bytes): from a bag of 1 MiB the same header is over the 32 MiB limit, by its size.
        let err = check_frame_bytes(&bytes, crate::bag::frame_limit(1 << 20)).unwrap_err();
        assert!(
            err.contains("8192x8192 pixels, 64 MiB decoded") && err.contains("and 32 MiB decoded from a bag"),
            "{err}"
        );
        // A 1-bit frame of 4000² (2 MB of pixels, 16 MB decoded to 8 bits) from a file of
        // a few kilobytes: within what its deflate stream can hold, so it reads.
        let one_bit = dir.path().join("one-bit.png");
        let mut png = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut png, 4000, 4000);
            encoder.set_color(png::ColorType::Grayscale);
            encoder.set_depth(png::BitDepth::One);
            encoder.set_compression(png::Compression::High);
            encoder.write_header().unwrap().write_image_data(&vec![0u8; 500 * 4000]).unwrap();
        }
        std::fs::write(&one_bit, &png).unwrap();
        assert!((png.len() as u64) * 1032 < 4000 * 4000, "8-bit pixels would exceed the bound");
        assert!(load_frame(&one_bit, 48, 64).is_ok());
        // A real PNG of a uniform frame (deflate at its best) still reads.
        let uniform = dir.path().join("uniform.png");
        image::GrayImage::from_pixel(2000, 2000, image::Luma([7])).save(&uniform).unwrap();
        assert!(std::fs::metadata(&uniform).unwrap().len() * 1032 > 2000 * 2000);
        assert!(load_frame(&uniform, 48, 64).is_ok());
    }

    #[test]
    fn a_pair_is_the_frame_then_the_one_its_motion_starts_from() {
        let dir = tempfile::tempdir().unwrap();
        for (name, v) in [("a.png", 10u8), ("b.png", 200), ("c.png", 90)] {
            image::GrayImage::from_pixel(3, 2, image::Luma([v])).save(dir.path().join(name)).unwrap();
        }
        std::fs::write(dir.path().join("labels.csv"), "frame,e0,previous\nb.png,1,a.png\nc.png,1,\n").unwrap();
        let ds = crate::dataset::read_labelled(dir.path()).unwrap();
        let pairs = load_frames(&ds, 2, 2, 3).unwrap();
        let value = |v: u8| vec![v as f32 / 255.0; 6];
        assert_eq!(pairs, [value(200), value(10), value(90), value(90)].concat());
        assert_eq!(load_frames(&ds, 1, 2, 3).unwrap(), [value(200), value(90)].concat());
        // A frame that is also another sample's previous frame (decoded once, copied) reads the same.
        std::fs::write(dir.path().join("labels.csv"), "frame,e0,previous\na.png,1,\nb.png,1,a.png\nc.png,1,b.png\n")
            .unwrap();
        let ds = crate::dataset::read_labelled(dir.path()).unwrap();
        let want = [value(10), value(10), value(200), value(10), value(90), value(200)].concat();
        assert_eq!(load_frames(&ds, 2, 2, 3).unwrap(), want);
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
        let err = load_frames(&ds, 1, 4, 4).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("leaves the dataset directory"), "{err}");
        // A link that stays inside is fine.
        std::fs::remove_file(dir.path().join("link.png")).unwrap();
        std::os::unix::fs::symlink(dir.path().join("ok.png"), dir.path().join("link.png")).unwrap();
        assert!(load_frames(&ds, 1, 4, 4).is_ok());
    }
}
