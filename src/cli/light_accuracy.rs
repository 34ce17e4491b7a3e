//! `cumulus light-accuracy`: the fast and converged lighting against a Monte
//! Carlo reference on three small clouds.

use anyhow::{bail, Result};

use super::print_json;
use crate::light::accuracy::{self, AccuracySettings};

#[derive(clap::Args)]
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
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    let Args { size, paths, bands, directions, json } = *a;
    if !(4..=64).contains(&size) || paths == 0 || !(1..=8).contains(&bands) || directions < 6 {
        bail!("--size must be 4..=64, --paths at least 1, --bands 1..=8, --directions at least 6");
    }
    let s = AccuracySettings { size, paths, bands, directions, ..Default::default() };
    let results = accuracy::run(&s)?;
    if json {
        print_json(&results)
    } else {
        print!("{}", accuracy::to_text(&s, &results));
        Ok(())
    }
}
