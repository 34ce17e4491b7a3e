//! Structural similarity (SSIM, Wang, Bovik, Sheikh & Simoncelli 2004) of
//! two frames as they are shown: on the luma of the tone-mapped, sRGB-encoded
//! pixels (the PNG's values, 0..1), with the paper's 11 × 11 Gaussian window
//! (σ = 1.5) and constants C1 = (0.01)², C2 = (0.03)².
//!
//! At the image border the window is cut off and its weights renormalised,
//! so every pixel has a value and small images work. The result is the mean
//! over all pixels, 1 for identical frames.

use anyhow::{ensure, Result};

use super::picture::{tone_map, Frame};

const RADIUS: usize = 5;
const SIGMA: f64 = 1.5;
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// Rec. 709 luma of the displayed pixel.
fn luma(frame: &Frame, exposure: f32) -> Vec<f64> {
    frame
        .rgb
        .iter()
        .map(|p| {
            let [r, g, b] = p.map(|c| tone_map(c, exposure) as f64);
            0.2126 * r + 0.7152 * g + 0.0722 * b
        })
        .collect()
}

fn weights() -> [f64; 2 * RADIUS + 1] {
    std::array::from_fn(|i| {
        let d = i as f64 - RADIUS as f64;
        (-d * d / (2.0 * SIGMA * SIGMA)).exp()
    })
}

/// The Gaussian-weighted local mean of `v` at every pixel: separable, the
/// window renormalised where it leaves the image.
fn blur(v: &[f64], width: usize, height: usize) -> Vec<f64> {
    let w = weights();
    let pass = |src: &[f64], along_x: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for y in 0..height {
            for x in 0..width {
                let (mut sum, mut norm) = (0.0, 0.0);
                for (i, wi) in w.iter().enumerate() {
                    let (sx, sy) = if along_x {
                        ((x + i).wrapping_sub(RADIUS), y)
                    } else {
                        (x, (y + i).wrapping_sub(RADIUS))
                    };
                    if sx < width && sy < height {
                        sum += wi * src[sx + width * sy];
                        norm += wi;
                    }
                }
                out[x + width * y] = sum / norm;
            }
        }
        out
    };
    pass(&pass(v, true), false)
}

/// Mean SSIM of `a` against `b`, both tone-mapped with `exposure`.
pub fn ssim(a: &Frame, b: &Frame, exposure: f32) -> Result<f64> {
    ensure!(
        (a.width, a.height) == (b.width, b.height),
        "SSIM of a {}x{} and a {}x{} frame",
        a.width,
        a.height,
        b.width,
        b.height
    );
    let (w, h) = (a.width, a.height);
    ensure!(w > 0 && h > 0, "SSIM of an empty frame");
    let (x, y) = (luma(a, exposure), luma(b, exposure));
    let product = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(p, q)| p * q).collect::<Vec<f64>>();
    let (mx, my) = (blur(&x, w, h), blur(&y, w, h));
    let (mxx, myy, mxy) =
        (blur(&product(&x, &x), w, h), blur(&product(&y, &y), w, h), blur(&product(&x, &y), w, h));
    let total: f64 = (0..w * h)
        .map(|i| {
            let (vx, vy, cxy) = (mxx[i] - mx[i] * mx[i], myy[i] - my[i] * my[i], mxy[i] - mx[i] * my[i]);
            ((2.0 * mx[i] * my[i] + C1) * (2.0 * cxy + C2))
                / ((mx[i] * mx[i] + my[i] * my[i] + C1) * (vx + vy + C2))
        })
        .sum();
    Ok(total / (w * h) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(width: usize, height: usize, f: impl Fn(usize, usize) -> f32) -> Frame {
        let mut fr = Frame::new(width, height, [0.0; 3]);
        for y in 0..height {
            for x in 0..width {
                let v = f(x, y);
                fr.rgb[x + width * y] = [v, v * 0.8, v * 0.5];
            }
        }
        fr
    }

    /// The definition, pixel by pixel: the full 2D window summed directly.
    fn naive(a: &Frame, b: &Frame, exposure: f32) -> f64 {
        let (w, h) = (a.width as i64, a.height as i64);
        let (x, y) = (luma(a, exposure), luma(b, exposure));
        let g = |d: i64| (-(d * d) as f64 / (2.0 * SIGMA * SIGMA)).exp();
        let mut total = 0.0;
        for py in 0..h {
            for px in 0..w {
                let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
                for dy in -(RADIUS as i64)..=RADIUS as i64 {
                    for dx in -(RADIUS as i64)..=RADIUS as i64 {
                        let (qx, qy) = (px + dx, py + dy);
                        if qx < 0 || qy < 0 || qx >= w || qy >= h {
                            continue;
                        }
                        let k = g(dx) * g(dy);
                        let i = (qx + w * qy) as usize;
                        n += k;
                        sx += k * x[i];
                        sy += k * y[i];
                        sxx += k * x[i] * x[i];
                        syy += k * y[i] * y[i];
                        sxy += k * x[i] * y[i];
                    }
                }
                let (mx, my) = (sx / n, sy / n);
                let (vx, vy, c) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
                total +=
                    ((2.0 * mx * my + C1) * (2.0 * c + C2)) / ((mx * mx + my * my + C1) * (vx + vy + C2));
            }
        }
        total / (w * h) as f64
    }

    #[test]
    fn identical_frames_score_one_and_constant_frames_the_luminance_term() {
        let a = frame(20, 13, |x, y| ((x * 7 + y * 3) % 11) as f32 / 5.0);
        assert!((ssim(&a, &a, 1.0).unwrap() - 1.0).abs() < 1e-12);
        // Two flat frames: no structure, so SSIM = (2ab + C1)/(a² + b² + C1).
        let (p, q) = (frame(9, 7, |_, _| 0.3), frame(9, 7, |_, _| 1.2));
        let (lp, lq) = (luma(&p, 1.0)[0], luma(&q, 1.0)[0]);
        let want = (2.0 * lp * lq + C1) / (lp * lp + lq * lq + C1);
        assert!((ssim(&p, &q, 1.0).unwrap() - want).abs() < 1e-12, "{want}");
    }

    #[test]
    fn the_separable_filter_equals_the_direct_window_sum() {
        let a = frame(23, 17, |x, y| (((x * 13 + y * 7) % 17) as f32 / 8.0).powi(2));
        let b = frame(23, 17, |x, y| ((x as f32 * 0.4).sin() + (y as f32 * 0.3).cos() + 2.0) * 0.5);
        let (fast, slow) = (ssim(&a, &b, 1.5).unwrap(), naive(&a, &b, 1.5));
        assert!((fast - slow).abs() < 1e-9, "{fast} vs {slow}");
        assert!(fast < 0.9, "different frames must score below 1: {fast}");
        // Inverting the structure makes it negative-correlated.
        let inv = frame(23, 17, |x, y| 3.0 - (((x * 13 + y * 7) % 17) as f32 / 8.0).powi(2));
        assert!((ssim(&a, &inv, 1.5).unwrap() - naive(&a, &inv, 1.5)).abs() < 1e-9);
        assert!(ssim(&a, &inv, 1.5).unwrap() < 0.0);
        assert!(ssim(&a, &frame(22, 17, |_, _| 0.0), 1.0).is_err());
    }
}
