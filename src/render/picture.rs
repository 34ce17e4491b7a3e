//! Rendered frames and how they leave cumulus: tone-mapped PNG for display,
//! linear EXR for comparison.

/// A rendered frame: linear, scene-referred RGB radiance and the optical
/// depth along each pixel's ray; `width × height`, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[f32; 3]>,
    pub tau: Vec<f32>,
}

impl Frame {
    /// A frame of `background` radiance and no optical depth.
    pub fn new(width: usize, height: usize, background: [f32; 3]) -> Frame {
        Frame { width, height, rgb: vec![background; width * height], tau: vec![0.0; width * height] }
    }
}

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, ensure, Context, Result};
use image::{ImageFormat, Rgb32FImage, RgbImage};
use serde::Serialize;

use crate::output::write_atomically;

/// The display curve of PNG previews, as a display value in [0, 1].
///
/// Radiance is linear and unbounded, a display is not, so previews need a
/// curve; it is fixed here so that every preview means the same thing:
///
/// 1. `x = exposure · linear`;
/// 2. `y = 1 − exp(−x)`: a soft shoulder that is ≈ x for small x (dim
///    regions keep their linear look) and approaches 1 without clipping, so
///    bright cloud tops keep detail;
/// 3. `y` is clamped to [0, 1] (negative → 0, NaN → 0);
/// 4. the sRGB transfer function (IEC 61966-2-1): `12.92·y` for
///    `y ≤ 0.0031308`, else `1.055·y^(1/2.4) − 0.055`.
///
/// [`tone_map8`] then takes this ×255, rounded, to a byte. The result is for
/// looking at only: comparisons use linear EXR ([`write_exr`], [`difference`]).
pub fn tone_map(linear: f32, exposure: f32) -> f32 {
    // −expm1(−x) is 1 − exp(−x) without the cancellation that costs
    // `1.0 - exp` in f32 for small x (≈0.6% error at x = 1e-5).
    let y = -(-(exposure * linear)).exp_m1();
    // `clamp` keeps NaN, so test for it explicitly.
    let y = if y.is_nan() { 0.0 } else { y.clamp(0.0, 1.0) };
    if y <= 0.003_130_8 {
        12.92 * y
    } else {
        1.055 * y.powf(1.0 / 2.4) - 0.055
    }
}

/// [`tone_map`] quantised to an 8-bit sRGB value: ×255, rounded to nearest,
/// clamped to 0..=255.
pub fn tone_map8(linear: f32, exposure: f32) -> u8 {
    (tone_map(linear, exposure) * 255.0).round().clamp(0.0, 255.0) as u8
}

/// The frame as 8-bit sRGB through [`tone_map8`]: RGB8, row-major, row 0 at
/// the top (the layout PNG and most image libraries expect).
pub fn to_srgb8(frame: &Frame, exposure: f32) -> Vec<u8> {
    frame.rgb.iter().flat_map(|p| p.map(|c| tone_map8(c, exposure))).collect()
}

/// Writes an 8-bit sRGB PNG preview (tone-mapped by [`tone_map`], so not
/// for comparisons). Written to a temporary name and renamed.
pub fn write_png(path: &Path, frame: &Frame, exposure: f32) -> Result<()> {
    let (width, height) = dimensions(frame)?;
    let image = RgbImage::from_raw(width, height, to_srgb8(frame, exposure))
        .ok_or_else(|| anyhow!("frame data does not match {width}×{height}"))?;
    write_atomically(path, |tmp| encode(tmp, |w| image.write_to(w, ImageFormat::Png)))
        .with_context(|| format!("writing PNG {}", path.display()))
}

/// Writes the frame's linear, scene-referred RGB radiance as a 32-bit float
/// EXR, unmodified (no exposure, no curve): the format for comparisons.
/// Optical depth is not written. Written to a temporary name and renamed.
pub fn write_exr(path: &Path, frame: &Frame) -> Result<()> {
    let (width, height) = dimensions(frame)?;
    let data = frame.rgb.iter().flatten().copied().collect();
    let image = Rgb32FImage::from_raw(width, height, data)
        .ok_or_else(|| anyhow!("frame data does not match {width}×{height}"))?;
    write_atomically(path, |tmp| encode(tmp, |w| image.write_to(w, ImageFormat::OpenExr)))
        .with_context(|| format!("writing EXR {}", path.display()))
}

/// Writes `.png` (tone-mapped preview, [`write_png`]) or `.exr` (linear,
/// [`write_exr`]) by the extension, case-insensitive; any other extension is
/// an error and nothing is written.
pub fn write(path: &Path, frame: &Frame, exposure: f32) -> Result<()> {
    let extension = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    match extension.as_deref() {
        Some("png") => write_png(path, frame, exposure),
        Some("exr") => write_exr(path, frame),
        _ => bail!(
            "cannot write a frame to {}: the extension must be .png (tone-mapped preview) or .exr (linear)",
            path.display()
        ),
    }
}

/// Reads an EXR's RGB channels as a linear frame (alpha, if any, is dropped;
/// optical depth is zero, as EXR files here do not hold it).
pub fn read_exr(path: &Path) -> Result<Frame> {
    let read = || -> Result<Frame> {
        let mut reader = image::ImageReader::open(path)?;
        reader.set_format(ImageFormat::OpenExr);
        let image = reader.decode()?.into_rgb32f();
        let (width, height) = (image.width() as usize, image.height() as usize);
        let rgb = image.pixels().map(|p| p.0).collect();
        Ok(Frame { width, height, rgb, tau: vec![0.0; width * height] })
    };
    read().with_context(|| format!("reading EXR {}", path.display()))
}

/// The path of frame `frame` of a sequence of `frames`: `out.png` →
/// `out_0007.png`. The index has as many digits as the last index needs,
/// at least 4, so names sort in frame order and Blender sees a sequence.
pub fn numbered(path: &Path, frame: usize, frames: usize) -> PathBuf {
    let digits = frames.saturating_sub(1).to_string().len().max(4);
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}_{frame:0digits$}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{frame:0digits$}"),
    };
    path.with_file_name(name)
}

/// How far a frame is from a reference, over all three channels of all
/// pixels, in linear radiance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// √(mean of (a − reference)²).
    pub rmse: f64,
    /// `rmse` / √(mean of reference²): scale-free, so references of any
    /// brightness compare alike. 0 if both are 0, infinite if only the
    /// reference is all zero.
    pub relative_rmse: f64,
    /// The largest |a − reference|.
    pub max_abs: f64,
    /// The mean radiance over the pixels where the reference's τ exceeds
    /// 0.01 (the cloud), relative to the reference's: −0.05 is 5% dark.
    pub mean_on_cloud: f64,
}

/// The [`Difference`] of `a` from `reference` (accumulated in f64). Frames of
/// different sizes, and non-finite values (which would silently poison the
/// statistics), are errors naming the pixel.
pub fn difference(a: &Frame, reference: &Frame) -> Result<Difference> {
    ensure!(
        (a.width, a.height) == (reference.width, reference.height),
        "cannot compare a {}×{} frame with a {}×{} reference",
        a.width,
        a.height,
        reference.width,
        reference.height
    );
    dimensions(a)?;
    dimensions(reference)?;
    let (mut sum_sq, mut ref_sq, mut max_abs) = (0.0f64, 0.0f64, 0.0f64);
    let (mut cloud_a, mut cloud_ref) = (0.0f64, 0.0f64);
    for (i, (p, q)) in a.rgb.iter().zip(&reference.rgb).enumerate() {
        if reference.tau[i] > 0.01 {
            cloud_a += p.iter().map(|&v| v as f64).sum::<f64>();
            cloud_ref += q.iter().map(|&v| v as f64).sum::<f64>();
        }
        for (c, (&x, &r)) in p.iter().zip(q).enumerate() {
            if !x.is_finite() || !r.is_finite() {
                bail!(
                    "non-finite value at pixel ({}, {}) channel {c}: {x} vs reference {r}",
                    i % a.width,
                    i / a.width
                );
            }
            let d = x as f64 - r as f64;
            sum_sq += d * d;
            ref_sq += r as f64 * r as f64;
            max_abs = max_abs.max(d.abs());
        }
    }
    let n = (3 * a.rgb.len()).max(1) as f64;
    let (rmse, ref_rms) = ((sum_sq / n).sqrt(), (ref_sq / n).sqrt());
    let relative_rmse = if rmse == 0.0 { 0.0 } else { rmse / ref_rms };
    let mean_on_cloud = if cloud_ref > 0.0 { cloud_a / cloud_ref - 1.0 } else { 0.0 };
    Ok(Difference { rmse, relative_rmse, max_abs, mean_on_cloud })
}

/// The frame's size as image dimensions, checking that its data matches.
fn dimensions(frame: &Frame) -> Result<(u32, u32)> {
    ensure!(
        frame.rgb.len() == frame.width * frame.height,
        "frame is {}×{} but holds {} pixels",
        frame.width,
        frame.height,
        frame.rgb.len()
    );
    Ok((u32::try_from(frame.width)?, u32::try_from(frame.height)?))
}

/// Creates `tmp`, runs `encode` on a buffered writer, and flushes, so that a
/// late write error is not lost in `BufWriter`'s drop.
fn encode(tmp: &Path, encode: impl FnOnce(&mut BufWriter<File>) -> image::ImageResult<()>) -> Result<()> {
    let mut writer =
        BufWriter::new(File::create(tmp).with_context(|| format!("creating {}", tmp.display()))?);
    encode(&mut writer)?;
    writer.flush()?;
    Ok(())
}

/// How bright a frame's cloud is against the sky behind it: the median
/// radiance (mean of the channels) of the pixels whose optical depth
/// exceeds [`CLOUD_DEPTH`], beside the background's, and the medians of the
/// cloud's bottom and top quarters of rows (its base and its tops).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Brightness {
    pub cloud_pixels: usize,
    pub median: f64,
    pub background: f64,
    /// `median / background`.
    pub over_background: f64,
    /// The cloud pixels in the lowest quarter of the cloud's rows.
    pub base_median: f64,
    /// The cloud pixels in the highest quarter of the cloud's rows.
    pub top_median: f64,
}

/// Optical depth above which a pixel counts as cloud in [`brightness`].
pub const CLOUD_DEPTH: f32 = 1.0;

/// The [`Brightness`] of `frame` against a sky of radiance `background`;
/// None when no pixel is cloud. Row 0 is the top of the picture.
pub fn brightness(frame: &Frame, background: [f32; 3]) -> Option<Brightness> {
    let luma = |p: [f32; 3]| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0;
    let cloud: Vec<usize> = (0..frame.rgb.len()).filter(|&i| frame.tau[i] > CLOUD_DEPTH).collect();
    let (first, last) = (cloud.first()? / frame.width, cloud.last()? / frame.width);
    let quarter = (last - first + 1).div_ceil(4);
    let median_of = |rows: std::ops::RangeInclusive<usize>| {
        let mut v: Vec<f64> = cloud
            .iter()
            .filter(|&&i| rows.contains(&(i / frame.width)))
            .map(|&i| luma(frame.rgb[i]))
            .collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let median = median_of(first..=last);
    let background = luma(background);
    Some(Brightness {
        cloud_pixels: cloud.len(),
        median,
        background,
        over_background: median / background.max(f64::MIN_POSITIVE),
        base_median: median_of(last + 1 - quarter..=last),
        top_median: median_of(first..=first + quarter - 1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh folder under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(tag: &str) -> TempDir {
            use std::sync::atomic::{AtomicUsize, Ordering};
            static COUNT: AtomicUsize = AtomicUsize::new(0);
            let n = COUNT.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!("cumulus-picture-{tag}-{}-{n}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            TempDir(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn entries(dir: &Path) -> Vec<PathBuf> {
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect()
    }

    /// A 7×5 frame with distinct values, including 0, 1e-6, 3.5 and 100.
    fn test_frame() -> Frame {
        let mut f = Frame::new(7, 5, [0.0; 3]);
        for (i, p) in f.rgb.iter_mut().enumerate() {
            let t = i as f32;
            *p = [t * 0.1, (t * 0.37).sin().abs(), 1.0 / (t + 1.0)];
        }
        f.rgb[0] = [0.0, 1e-6, 3.5];
        f.rgb[6] = [100.0, 1.0, 0.0];
        f.rgb[34] = [f32::MIN_POSITIVE, 1e30, 0.123_456_79];
        f
    }

    /// The display formula in f64, written out independently of `tone_map`.
    fn expected_byte(linear: f64, exposure: f64) -> u8 {
        let y: f64 = (1.0 - (-exposure * linear).exp()).clamp(0.0, 1.0);
        let v = if y <= 0.0031308 { 12.92 * y } else { 1.055 * y.powf(1.0 / 2.4) - 0.055 };
        (v * 255.0).round() as u8
    }

    #[test]
    fn exr_round_trip_is_bit_exact() {
        let dir = TempDir::new("exr");
        let path = dir.0.join("frame.exr");
        let frame = test_frame();
        write_exr(&path, &frame).unwrap();
        let back = read_exr(&path).unwrap();
        assert_eq!((back.width, back.height), (7, 5));
        for (a, b) in frame.rgb.iter().zip(&back.rgb) {
            assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits));
        }
        assert_eq!(back.tau, vec![0.0; 35]);
        assert_eq!(entries(&dir.0), vec![path], "no temporary file is left");
    }

    #[test]
    fn png_holds_tone_mapped_srgb_bytes_top_row_first() {
        let dir = TempDir::new("png");
        let path = dir.0.join("frame.PNG");
        let mut frame = Frame::new(7, 5, [0.02, 0.2, 0.5]);
        frame.rgb[0] = [2.0, 0.001, 0.0]; // top-left differs from everything
        frame.rgb[7 * 5 - 1] = [0.0, 0.0004, 50.0]; // bottom-right
        let exposure = 1.5f32;
        write(&path, &frame, exposure).unwrap();
        let image = image::open(&path).unwrap().into_rgb8();
        assert_eq!(image.dimensions(), (7, 5));
        for (x, y, linear) in
            [(0, 0, [2.0, 0.001, 0.0]), (6, 4, [0.0, 0.0004, 50.0]), (3, 2, [0.02, 0.2, 0.5])]
        {
            let want = linear.map(|c: f32| expected_byte(c as f64, exposure as f64));
            assert_eq!(image.get_pixel(x, y).0, want, "pixel ({x}, {y})");
        }
        assert_ne!(image.get_pixel(0, 0), image.get_pixel(0, 4), "rows are not flipped");
        assert_eq!(image.into_raw(), to_srgb8(&frame, exposure));
    }

    #[test]
    fn tone_map_is_monotone_from_0_to_255() {
        assert_eq!(tone_map8(0.0, 1.0), 0);
        assert_eq!(tone_map8(1e6, 1.0), 255);
        assert_eq!(tone_map8(f32::INFINITY, 1.0), 255);
        assert_eq!(tone_map8(f32::NAN, 1.0), 0);
        assert_eq!(tone_map8(-1.0, 1.0), 0);
        let mut last = 0.0;
        for i in 0..=20_000 {
            let v = tone_map(i as f32 * 1e-3, 1.0);
            assert!(v >= last, "not monotone at {}", i as f32 * 1e-3);
            last = v;
        }
        // Near zero the curve is linear with the sRGB slope 12.92.
        assert!((tone_map(1e-5, 1.0) / 12.92e-5 - 1.0).abs() < 1e-4);
        assert!((tone_map(1e-5, 2.0) / (2.0 * 12.92e-5) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn other_extensions_are_refused_and_write_nothing() {
        let dir = TempDir::new("ext");
        let path = dir.0.join("x.jpg");
        let err = write(&path, &test_frame(), 1.0).unwrap_err().to_string();
        assert!(err.contains("x.jpg") && err.contains(".png") && err.contains(".exr"), "{err}");
        assert!(entries(&dir.0).is_empty());
    }

    #[test]
    fn missing_folder_is_an_error_naming_the_path() {
        let dir = TempDir::new("missing");
        for name in ["frame.png", "frame.exr"] {
            let path = dir.0.join("no-such-folder").join(name);
            let err = format!("{:#}", write(&path, &test_frame(), 1.0).unwrap_err());
            assert!(err.contains(&path.display().to_string()), "{err}");
        }
        assert!(entries(&dir.0).is_empty());
    }

    #[test]
    fn numbered_pads_to_at_least_four_digits() {
        assert_eq!(numbered(Path::new("out.png"), 7, 10), PathBuf::from("out_0007.png"));
        assert_eq!(numbered(Path::new("a/b/out.exr"), 42, 100_000), PathBuf::from("a/b/out_00042.exr"));
        assert_eq!(numbered(Path::new("out.png"), 9999, 10_000), PathBuf::from("out_9999.png"));
        assert_eq!(numbered(Path::new("out"), 3, 1), PathBuf::from("out_0003"));
    }

    #[test]
    fn difference_of_self_is_zero_and_of_scaled_frame_is_analytic() {
        let mut reference = test_frame();
        reference.rgb[34] = [0.5, 0.25, 0.125]; // keep 1e30 out of the sums
        assert_eq!(
            difference(&reference, &reference).unwrap(),
            Difference { rmse: 0.0, relative_rmse: 0.0, max_abs: 0.0, mean_on_cloud: 0.0 }
        );

        let s = 2.0f32; // exact in f32, so a = 2·r holds bit for bit
        let mut scaled = reference.clone();
        scaled.rgb.iter_mut().for_each(|p| *p = p.map(|c| c * s));
        let values: Vec<f64> = reference.rgb.iter().flatten().map(|&c| c as f64).collect();
        let rms = (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt();
        let max = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let d = difference(&scaled, &reference).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert!(close(d.rmse, (s as f64 - 1.0) * rms), "{d:?}");
        assert!(close(d.relative_rmse, s as f64 - 1.0), "{d:?}");
        assert!(close(d.max_abs, (s as f64 - 1.0) * max), "{d:?}");

        let small = Frame::new(5, 7, [0.0; 3]);
        assert!(difference(&small, &reference).unwrap_err().to_string().contains("5×7"));
        let mut bad = reference.clone();
        bad.rgb[8][1] = f32::NAN;
        assert!(difference(&bad, &reference).unwrap_err().to_string().contains("(1, 1)"));
    }

    #[test]
    fn the_cloud_is_what_is_optically_thick_and_its_base_the_bottom_quarter() {
        // A 4-wide cloud over rows 2..=9 (8 rows: quarters of 2), brighter
        // towards the top; a thin haze (τ 0.5) elsewhere that does not count.
        let mut f = Frame::new(6, 12, [0.3; 3]);
        for r in 0..12 {
            for c in 0..6 {
                let i = c + 6 * r;
                if (2..=9).contains(&r) && (1..=4).contains(&c) {
                    f.tau[i] = 2.0;
                    f.rgb[i] = [1.0 - 0.1 * r as f32; 3];
                } else {
                    f.tau[i] = 0.5;
                }
            }
        }
        let b = brightness(&f, [0.3; 3]).unwrap();
        assert_eq!(b.cloud_pixels, 32);
        // Medians take the upper middle value: rows 2, 3 hold 0.8 and 0.7,
        // rows 8, 9 0.2 and 0.1, all eight rows 0.8 down to 0.1.
        assert!((b.top_median - 0.8).abs() < 1e-6, "{b:?}");
        assert!((b.base_median - 0.2).abs() < 1e-6, "{b:?}");
        assert!((b.median - 0.5).abs() < 1e-6 && (b.over_background - 0.5 / 0.3).abs() < 1e-6, "{b:?}");
        assert_eq!(brightness(&Frame::new(3, 3, [0.3; 3]), [0.3; 3]), None);
    }
}
