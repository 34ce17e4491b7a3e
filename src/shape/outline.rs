//! Turrets: the box-counting dimension of a silhouette's outline. A smooth
//! or straight-walled outline measures about 1.0; the cauliflower outline
//! of real cumulus 1.3–1.4 (Lovejoy 1982, area–perimeter dimension).
//!
//! - The outline is every inside pixel with an outside 4-neighbour; pixels
//!   beyond the picture's edge count as outside, so a silhouette cut by the
//!   edge is closed along it.
//! - Boxes of side s = 2v, 4v, 8v, … up to a quarter of the picture's
//!   height tile the plane, where v is the pixels per voxel of the density
//!   (the side view's enlargement). A sampled field holds no detail finer
//!   than about two voxels: below that the outline is the bilinear
//!   interpolation's, smooth by construction, and small boxes measure the
//!   interpolation, not the cloud. On a fractal outline sampled at voxels
//!   of 4 pixels (`tests/fast/shape.rs`, `below_two_voxels_…`), boxes from one
//!   voxel read 0.16 below the exact outline's dimension, from two voxels
//!   0.05 below.
//!   N(s) is the number of boxes holding at least one
//!   outline pixel, the least over the tilings shifted by multiples of
//!   max(1, s/4) pixels along each axis (16 tilings, 4 for s = 2). The
//!   dimension is defined by the fewest boxes that cover the set; one fixed
//!   tiling overcounts, more so for large boxes, and biases the slope low
//!   (a disc measures 0.95–0.97 with one tiling, 0.97–0.99 with the least
//!   of 16; a Koch snowflake 1.19–1.24 against 1.23–1.28, log 4/log 3 =
//!   1.262, at 1024 pixels).
//! - The dimension is the least-squares slope of ln N(s) against ln(1/s).

use serde::Serialize;

use super::image::Mask;

/// The smallest box side, in pixels.
pub const MIN_BOX: usize = 2;
/// The smallest box side of a side view, in voxels of the density.
pub const SMALLEST_BOX_VOXELS: usize = 2;
/// The largest box side is the picture's height divided by this.
pub const MAX_BOX_DIVISOR: usize = 4;

/// The box counts of an outline and the dimension they give.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BoxCounting {
    /// Outline pixels.
    pub outline_pixels: usize,
    /// Box sides in pixels, ascending.
    pub box_sizes: Vec<usize>,
    /// Boxes holding outline, per box side (the least over the shifted tilings).
    pub box_counts: Vec<usize>,
    /// Slope of ln N against ln(1/s).
    pub dimension: f64,
}

/// The inside pixels of `mask` with an outside 4-neighbour (or the
/// picture's edge as one).
pub fn outline(mask: &Mask) -> Mask {
    let (w, h) = (mask.width, mask.height);
    let inside = |c: isize, r: isize| {
        c >= 0 && r >= 0 && c < w as isize && r < h as isize && mask.get(c as usize, r as usize)
    };
    let mut data = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            let (ci, ri) = (c as isize, r as isize);
            data[c + w * r] = mask.get(c, r)
                && !(inside(ci - 1, ri) && inside(ci + 1, ri) && inside(ci, ri - 1) && inside(ci, ri + 1));
        }
    }
    Mask { width: w, height: h, data }
}

/// The box sides for a picture `height` rows tall whose data has one value
/// per `smallest` pixels: smallest (at least 2), twice that, … ≤ height/4.
pub fn box_sizes(height: usize, smallest: usize) -> Vec<usize> {
    let largest = height / MAX_BOX_DIVISOR;
    std::iter::successors(Some(smallest.max(MIN_BOX)), |s| s.checked_mul(2))
        .take_while(|&s| s <= largest)
        .collect()
}

/// The inside pixels of `mask` as (column, row).
fn pixels(mask: &Mask) -> Vec<(usize, usize)> {
    (0..mask.height)
        .flat_map(|r| (0..mask.width).map(move |c| (c, r)))
        .filter(|&(c, r)| mask.get(c, r))
        .collect()
}

/// Boxes of side `s` that hold one of `pixels` (inside a `width`×`height`
/// picture), for the tiling whose box corners sit at −`shift` + multiples of s.
fn count_shifted(
    pixels: &[(usize, usize)],
    width: usize,
    height: usize,
    s: usize,
    shift: (usize, usize),
) -> usize {
    let bw = (width + shift.0).div_ceil(s);
    let bh = (height + shift.1).div_ceil(s);
    let mut hit = vec![false; bw * bh];
    let mut n = 0;
    for &(c, r) in pixels {
        let b = (c + shift.0) / s + bw * ((r + shift.1) / s);
        if !hit[b] {
            hit[b] = true;
            n += 1;
        }
    }
    n
}

/// Boxes of side `s` tiling from pixel (0, 0) that hold an inside pixel of `mask`.
pub fn count_boxes(mask: &Mask, s: usize) -> usize {
    count_shifted(&pixels(mask), mask.width, mask.height, s, (0, 0))
}

/// The fewest boxes of side `s` over the tilings shifted by multiples of
/// max(1, s/4) along each axis that hold an inside pixel of `mask`.
pub fn least_boxes(mask: &Mask, s: usize) -> usize {
    let px = pixels(mask);
    let step = (s / 4).max(1);
    let shifts: Vec<usize> = (0..s).step_by(step).collect();
    shifts
        .iter()
        .flat_map(|&a| shifts.iter().map(move |&b| (a, b)))
        .map(|shift| count_shifted(&px, mask.width, mask.height, s, shift))
        .min()
        .unwrap_or(0)
}

/// The box-counting dimension of the outline of `silhouette`, with boxes
/// from `smallest` pixels up; None when the picture is too small for two
/// box sides or the silhouette is empty.
pub fn dimension(silhouette: &Mask, smallest: usize) -> Option<BoxCounting> {
    let line = outline(silhouette);
    let sizes = box_sizes(line.height, smallest);
    let outline_pixels = line.count();
    if sizes.len() < 2 || outline_pixels == 0 {
        return None;
    }
    let counts: Vec<usize> = sizes.iter().map(|&s| least_boxes(&line, s)).collect();
    let points: Vec<(f64, f64)> =
        sizes.iter().zip(&counts).map(|(&s, &n)| ((1.0 / s as f64).ln(), (n as f64).ln())).collect();
    Some(BoxCounting { outline_pixels, box_sizes: sizes, box_counts: counts, dimension: slope(&points) })
}

/// The least-squares slope of y against x (at least two distinct x).
pub fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    sxy / sxx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(w: usize, h: usize, f: impl Fn(usize, usize) -> bool) -> Mask {
        Mask { width: w, height: h, data: (0..w * h).map(|n| f(n % w, n / w)).collect() }
    }

    #[test]
    fn the_outline_of_a_square_is_its_border_and_the_edge_closes_it() {
        let m = mask(10, 10, |c, r| (2..8).contains(&c) && (3..7).contains(&r));
        assert_eq!(outline(&m).count(), 2 * 6 + 2 * 2);
        let full = mask(6, 6, |_, _| true);
        assert_eq!(outline(&full).count(), 20);
    }

    #[test]
    fn box_sizes_run_in_powers_of_two_from_a_voxel_to_a_quarter_of_the_height() {
        assert_eq!(box_sizes(1024, 2), vec![2, 4, 8, 16, 32, 64, 128, 256]);
        assert_eq!(box_sizes(256, 1), vec![2, 4, 8, 16, 32, 64]);
        assert_eq!(box_sizes(266, 7), vec![7, 14, 28, 56]);
        assert_eq!(box_sizes(7, 2), Vec::<usize>::new());
    }

    #[test]
    fn box_counts_of_a_line_and_a_filled_square_give_dimensions_one_and_two() {
        // A filled square's counts grow like 1/s²; one row of pixels like 1/s.
        let filled = mask(256, 256, |_, _| true);
        let counts: Vec<(f64, f64)> = box_sizes(256, 2)
            .iter()
            .map(|&s| ((1.0 / s as f64).ln(), (count_boxes(&filled, s) as f64).ln()))
            .collect();
        assert!((slope(&counts) - 2.0).abs() < 1e-12);
        let line = mask(256, 256, |_, r| r == 100);
        let counts: Vec<(f64, f64)> = box_sizes(256, 2)
            .iter()
            .map(|&s| ((1.0 / s as f64).ln(), (count_boxes(&line, s) as f64).ln()))
            .collect();
        assert!((slope(&counts) - 1.0).abs() < 1e-12);
        assert_eq!(count_boxes(&mask(5, 5, |c, r| c == 4 && r == 4), 2), 1);
        // A 2×2 block straddling the fixed tiling's corner: 4 boxes, 1 when shifted.
        let block = mask(8, 8, |c, r| (3..5).contains(&c) && (3..5).contains(&r));
        assert_eq!((count_boxes(&block, 2), least_boxes(&block, 2)), (4, 1));
        let square = mask(64, 64, |c, r| (6..38).contains(&c) && (10..42).contains(&r));
        assert_eq!((count_boxes(&square, 8), least_boxes(&square, 8)), (25, 16));
    }

    #[test]
    fn an_empty_or_tiny_picture_has_no_dimension() {
        assert!(dimension(&mask(256, 256, |_, _| false), 2).is_none());
        assert!(dimension(&mask(12, 12, |_, _| true), 2).is_none());
        assert!(dimension(&mask(256, 256, |_, _| true), 40).is_none());
    }
}
