//! `cumulus light-accuracy`: the fast and converged lighting against a Monte
//! Carlo reference on three small clouds.

use anyhow::{bail, Result};

use super::print_json;
use crate::light::accuracy::{self, AccuracySettings};

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Grid size per axis of the test clouds
    #[arg(long, default_value_t = 16)]
    size: usize,
    /// Monte Carlo paths per voxel
    #[arg(long, default_value_t = 4096)]
    paths: usize,
    /// SH bands
    #[arg(long, default_value_t = 3)]
    bands: usize,
    /// Sample directions per voxel
    #[arg(long, default_value_t = 64)]
    directions: usize,
    /// Single-scattering albedo of the clouds
    #[arg(long, default_value_t = 0.9)]
    albedo: f32,
    /// Henyey-Greenstein asymmetry g of the clouds
    #[arg(long, default_value_t = 0.6)]
    g: f32,
    /// Without δ-M truncation (on by default)
    #[arg(long)]
    no_delta_m: bool,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    let Args { size, paths, bands, directions, albedo, g, no_delta_m, json } = *a;
    if !(4..=64).contains(&size) || paths == 0 || !(1..=8).contains(&bands) || directions < 6 {
        bail!("--size must be 4..=64, --paths at least 1, --bands 1..=8, --directions at least 6");
    }
    if !(0.0..=1.0).contains(&albedo) || !(g.abs() < 1.0) {
        bail!("--albedo must be 0..=1 and --g inside (-1, 1), got {albedo} and {g}");
    }
    let s = AccuracySettings {
        size,
        paths,
        bands,
        directions,
        albedo,
        g,
        delta_m: !no_delta_m,
        ..Default::default()
    };
    let results = accuracy::run(&s)?;
    if json {
        print_json(&results)
    } else {
        print!("{}", accuracy::to_text(&s, &results));
        Ok(())
    }
}
