//! Writes a quick look at a density grid: transmittance exp(−∫σt) along +y,
//! white cloud over a blue sky (a stand-in until the Fourier renderer).
//!
//! `cargo run --release --example project_density -- IN.vdb OUT.png`

use anyhow::{Context, Result};
use cumulus::vdb::{self, Region};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() == 3, "usage: project_density IN.vdb OUT.png");
    // The box of all grids: the whole lattice when the file has a dense grid beside density.
    let info = vdb::inspect(args[1].as_ref(), false)?;
    let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
    for (a, b) in info.grids.iter().filter_map(|g| g.bbox) {
        for i in 0..3 {
            lo[i] = lo[i].min(a[i]);
            hi[i] = hi[i].max(b[i]);
        }
    }
    anyhow::ensure!(lo[0] <= hi[0], "no active voxels");
    let d =
        vdb::read_scalar(args[1].as_ref(), "density", Region::Bounds(lo, hi)).context("reading density")?;
    let [nx, ny, nz] = d.dims();
    let h = d.voxel_size() as f32;
    let scale = 4;
    let mut img = image::RgbImage::new((nx * scale) as u32, (nz * scale) as u32);
    for z in 0..nz {
        for x in 0..nx {
            let tau: f32 = (0..ny).map(|y| d.get(x, y, z) * h).sum();
            let t = (-tau).exp();
            let sky = [110.0, 150.0, 210.0];
            let c = sky.map(|s| (s * t + 255.0 * (1.0 - t)) as u8);
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel((x * scale + dx) as u32, ((nz - 1 - z) * scale + dy) as u32, image::Rgb(c));
                }
            }
        }
    }
    img.save(&args[2])?;
    Ok(())
}
