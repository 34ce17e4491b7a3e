//! The accuracy page's plot: relative RMSE against total time on log axes,
//! a colour per cloud, each cloud's Pareto front joined by a line. Drawn
//! pixel by pixel (a plotting crate would bring fonts and a dozen
//! dependencies for one picture); the decade labels use a 3×5 digit font
//! and the page's caption names the axes and colours.

use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage};

use super::Report;

/// The clouds' colours, in the report's order.
pub const COLOURS: [(&str, [u8; 3]); 4] =
    [("blue", [31, 119, 180]), ("green", [44, 160, 44]), ("red", [214, 39, 40]), ("orange", [255, 127, 14])];

const W: u32 = 720;
const H: u32 = 480;
const LEFT: u32 = 60;
const BOTTOM: u32 = 40;
const TOP: u32 = 20;
const RIGHT: u32 = 20;

const DIGITS: [[u8; 5]; 11] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b001, 0b001, 0b001],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
    [0b000, 0b000, 0b000, 0b000, 0b010], // '.'
];

fn text(img: &mut RgbImage, x: i64, y: i64, s: &str) {
    for (n, ch) in s.chars().enumerate() {
        let glyph = match ch {
            '0'..='9' => DIGITS[ch as usize - '0' as usize],
            '.' => DIGITS[10],
            _ => continue,
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3 {
                if bits >> (2 - col) & 1 == 1 {
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        put(img, x + 8 * n as i64 + 2 * col + dx, y + 2 * row as i64 + dy, [0, 0, 0]);
                    }
                }
            }
        }
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if (0..W as i64).contains(&x) && (0..H as i64).contains(&y) {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()) as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        put(img, (x0 + t * (x1 - x0)).round() as i64, (y0 + t * (y1 - y0)).round() as i64, c);
    }
}

/// A decade's label: 0.001, 0.01, ..., 1, 10, 100.
fn decade(k: i32) -> String {
    if k >= 0 {
        format!("{}", 10f64.powi(k))
    } else {
        format!("{:.*}", (-k) as usize, 10f64.powi(k))
    }
}

/// Draws the report's rows with nonzero error (the reference, 0 against
/// itself, has no place on a log axis).
pub fn draw(report: &Report, path: &Path) -> Result<()> {
    let points: Vec<Vec<(f64, f64, bool)>> = report
        .clouds
        .iter()
        .map(|c| {
            c.rows
                .iter()
                .filter(|r| r.vs_reference.relative_rmse > 0.0 && r.seconds.total > 0.0)
                .map(|r| (r.seconds.total.log10(), r.vs_reference.relative_rmse.log10(), r.front))
                .collect()
        })
        .collect();
    let all = points.iter().flatten();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y, _) in all {
        (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (-3.0, 0.0, -3.0, 0.0);
    }
    let (x0, x1) = (x0.floor() as i32, (x1.ceil() as i32).max(x0.floor() as i32 + 1));
    let (y0, y1) = (y0.floor() as i32, (y1.ceil() as i32).max(y0.floor() as i32 + 1));
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let px = |x: f64| LEFT as f64 + (x - x0 as f64) / (x1 - x0) as f64 * pw;
    let py = |y: f64| TOP as f64 + (1.0 - (y - y0 as f64) / (y1 - y0) as f64) * ph;
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let grey = [210, 210, 210];
    for k in x0..=x1 {
        line(&mut img, (px(k as f64), py(y0 as f64)), (px(k as f64), py(y1 as f64)), grey);
        let label = decade(k);
        text(&mut img, px(k as f64) as i64 - 4 * label.len() as i64, (H - BOTTOM + 8) as i64, &label);
    }
    for k in y0..=y1 {
        line(&mut img, (px(x0 as f64), py(k as f64)), (px(x1 as f64), py(k as f64)), grey);
        let label = decade(k);
        text(&mut img, LEFT as i64 - 8 - 8 * label.len() as i64, py(k as f64) as i64 - 5, &label);
    }
    for (cloud, (_, colour)) in points.iter().zip(COLOURS.iter().cycle()) {
        let mut front: Vec<(f64, f64)> = cloud.iter().filter(|p| p.2).map(|p| (px(p.0), py(p.1))).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in front.windows(2) {
            line(&mut img, w[0], w[1], *colour);
        }
        for (x, y, on_front) in cloud {
            let r = if *on_front { 4 } else { 2 };
            for dx in -r..=r {
                for dy in -r..=r {
                    put(&mut img, px(*x) as i64 + dx, py(*y) as i64 + dy, *colour);
                }
            }
        }
    }
    crate::output::write_atomically(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png).context("encoding PNG")
    })
    .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn decades_are_labelled_as_plain_numbers() {
        assert_eq!(super::decade(-3), "0.001");
        assert_eq!(super::decade(0), "1");
        assert_eq!(super::decade(2), "100");
    }
}
