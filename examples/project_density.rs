//! Writes a quick look at a density grid: transmittance exp(−k·∫σt) along
//! +y, white cloud over a blue sky (a stand-in until the Fourier renderer).
//! Real clouds are optically thick (τ in the hundreds), which would show as
//! a flat white shape: k (default 0.02) thins it so the structure shows.
//!
//! `cargo run --release --example project_density -- IN.vdb OUT.png [k]`

use anyhow::{Context, Result};
use cumulus::grid;
use cumulus::vdb::{self, Region};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() == 3 || args.len() == 4, "usage: project_density IN.vdb OUT.png [k]");
    let k: f32 = args.get(3).map(|a| a.parse()).transpose()?.unwrap_or(0.02);
    // The whole lattice when cumulus wrote the file, else the box of all grids.
    let info = vdb::inspect(args[1].as_ref(), false)?;
    let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
    if let Some(grid::Meta::Vec3(n)) = info.metadata.get("lattice_size") {
        (lo, hi) = ([0; 3], n.map(|v| v as i32 - 1));
    } else {
        for (a, b) in info.grids.iter().filter_map(|g| g.bbox) {
            for i in 0..3 {
                lo[i] = lo[i].min(a[i]);
                hi[i] = hi[i].max(b[i]);
            }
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
            let tau: f32 = k * (0..ny).map(|y| d.get(x, y, z) * h).sum::<f32>();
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
