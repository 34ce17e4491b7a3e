//! `cumulus info`: what `.vdb` files hold.

use std::path::PathBuf;

use anyhow::Result;

use super::print_json;

#[derive(clap::Args)]
pub struct Args {
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> Result<()> {
    let infos = crate::info::inspect_files(&a.files)?;
    if a.json {
        print_json(&infos)
    } else {
        print!("{}", crate::info::to_text(&infos));
        Ok(())
    }
}
