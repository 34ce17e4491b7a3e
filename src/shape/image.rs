//! The 2D pictures the shape measures work on: the optical depth of a
//! density grid projected along an axis, its bilinear enlargement, and the
//! binary masks (silhouettes, outlines) cut from it.
//!
//! Pixel (c, r) is column c, row r, stored row after row; row 0 is the
//! lowest index of the grid's second image axis (the bottom of a side view,
//! docs/conventions.md, Axes and units: z is up). Nothing here depends on
//! which way up the picture is shown.

use anyhow::{ensure, Result};

use crate::grid::ScalarGrid;

/// A float picture: optical depth per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// A binary picture: which pixels are inside.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

/// The largest picture a measure draws (pixels): 2^24, 64 MB of f32. A side
/// view of a lattice 2^20 cells wide and one cell tall would otherwise be
/// enlarged 256 times into 2^36 pixels; a 1024-cell-wide cloudscape 96
/// cells tall needs 2^21.
pub const MAX_PIXELS: usize = 1 << 24;

impl Image {
    pub fn get(&self, c: usize, r: usize) -> f32 {
        self.data[c + self.width * r]
    }

    /// The pixels whose value is above `threshold` (NaN is never above).
    pub fn above(&self, threshold: f32) -> Mask {
        Mask {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&v| v > threshold).collect(),
        }
    }
}

impl Mask {
    pub fn get(&self, c: usize, r: usize) -> bool {
        self.data[c + self.width * r]
    }

    /// Pixels that are inside.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
}

/// The optical depth ∫σt ds of `density` (σt in 1/world-unit) along grid
/// axis `axis` (0 = x, 1 = y, 2 = z): the sum of σt·h over the cells of
/// each line, in index order, in f64. The picture's columns and rows are
/// the other two axes in order (x then z for a view along y; x then y
/// for the top view along z).
pub fn optical_depth(density: &ScalarGrid, axis: usize) -> Image {
    assert!(axis < 3, "axis is 0, 1 or 2");
    let dims = density.dims();
    let (a, b) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let (width, height) = (dims[a], dims[b]);
    let h = density.voxel_size();
    let mut data = vec![0f32; width * height];
    for r in 0..height {
        for c in 0..width {
            let mut tau = 0f64;
            for s in 0..dims[axis] {
                let mut ijk = [0; 3];
                ijk[a] = c;
                ijk[b] = r;
                ijk[axis] = s;
                tau += density.get(ijk[0], ijk[1], ijk[2]) as f64 * h;
            }
            data[c + width * r] = tau as f32;
        }
    }
    Image { width, height, data }
}

/// The smallest whole factor that makes `height` rows at least `min_rows`.
pub fn enlargement(height: usize, min_rows: usize) -> usize {
    min_rows.div_ceil(height.max(1)).max(1)
}

/// `image` enlarged `factor` times in both directions by bilinear
/// interpolation. Pixel centres keep their places: output pixel p samples
/// the input at (p + ½)/factor − ½, clamped to the outermost input pixels'
/// centres (so the border extends flat). Refused past [`MAX_PIXELS`].
pub fn resample_bilinear(image: &Image, factor: usize) -> Result<Image> {
    ensure!(factor >= 1, "the enlargement factor must be at least 1");
    let (width, height) = (image.width * factor, image.height * factor);
    ensure!(
        width.checked_mul(height).is_some_and(|n| n <= MAX_PIXELS),
        "a {}x{} picture enlarged {factor} times would have more than {MAX_PIXELS} pixels",
        image.width,
        image.height
    );
    if factor == 1 {
        return Ok(image.clone());
    }
    // Per output coordinate: the lower input pixel and the weight of the upper one.
    let taps = |n: usize| -> Vec<(usize, usize, f32)> {
        (0..n * factor)
            .map(|p| {
                let u = ((p as f64 + 0.5) / factor as f64 - 0.5).clamp(0.0, (n - 1) as f64);
                let lo = (u.floor() as usize).min(n - 1);
                let hi = (lo + 1).min(n - 1);
                (lo, hi, (u - lo as f64) as f32)
            })
            .collect()
    };
    let (cols, rows) = (taps(image.width), taps(image.height));
    let mut data = vec![0f32; width * height];
    for (r, &(r0, r1, tr)) in rows.iter().enumerate() {
        for (c, &(c0, c1, tc)) in cols.iter().enumerate() {
            let bottom = image.get(c0, r0) * (1.0 - tc) + image.get(c1, r0) * tc;
            let top = image.get(c0, r1) * (1.0 - tc) + image.get(c1, r1) * tc;
            data[c + width * r] = bottom * (1.0 - tr) + top * tr;
        }
    }
    Ok(Image { width, height, data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;

    #[test]
    fn optical_depth_sums_sigma_times_voxel_size_along_the_axis() {
        let mut g = Grid::new([3, 4, 5], 2.0, [0.0; 3]).unwrap();
        g.set(1, 2, 3, 0.5);
        g.set(1, 3, 3, 0.25);
        let side = optical_depth(&g, 1);
        assert_eq!((side.width, side.height), (3, 5));
        assert_eq!(side.get(1, 3), 1.5);
        assert_eq!(side.data.iter().sum::<f32>(), 1.5);
        let top = optical_depth(&g, 2);
        assert_eq!((top.width, top.height), (3, 4));
        assert_eq!(top.get(1, 2), 1.0);
        assert_eq!(top.get(1, 3), 0.5);
        let end = optical_depth(&g, 0);
        assert_eq!((end.width, end.height), (4, 5));
        assert_eq!(end.get(2, 3), 1.0);
    }

    #[test]
    fn bilinear_enlargement_keeps_linear_ramps_and_extends_the_border_flat() {
        // A ramp in x is reproduced exactly between the outer pixel centres.
        let ramp = Image { width: 4, height: 2, data: vec![0.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0] };
        let big = resample_bilinear(&ramp, 4).unwrap();
        assert_eq!((big.width, big.height), (16, 8));
        for c in 2..14 {
            let want = (c as f32 + 0.5) / 4.0 - 0.5;
            assert!((big.get(c, 3) - want).abs() < 1e-6, "pixel {c}: {} vs {want}", big.get(c, 3));
        }
        assert_eq!(big.get(0, 0), 0.0);
        assert_eq!(big.get(15, 7), 3.0);
        assert_eq!(enlargement(64, 256), 4);
        assert_eq!(enlargement(100, 256), 3);
        assert_eq!(enlargement(300, 256), 1);
        assert_eq!(enlargement(0, 256), 256);
    }

    #[test]
    fn a_huge_enlargement_is_refused() {
        let wide = Image { width: 1 << 20, height: 1, data: vec![0.0; 1 << 20] };
        let e = resample_bilinear(&wide, 256).unwrap_err().to_string();
        assert!(e.contains("more than"), "{e}");
    }
}
