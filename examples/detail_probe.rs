//! Scratch: re-run the detail stage on a lattice density (a run without [detail]).
use cumulus::grid::{Meta, NamedGrid};
use cumulus::vdb::{self, Region, WriteOptions};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let info = vdb::inspect(a[1].as_ref(), false)?;
    let n = match info.metadata.get("lattice_size") {
        Some(Meta::Vec3(n)) => *n,
        _ => anyhow::bail!("no lattice_size"),
    };
    let d = vdb::read_scalar(a[1].as_ref(), "density", Region::Bounds([0; 3], n.map(|v| v as i32 - 1)))?;
    let detail: cumulus::scene::Detail = toml::from_str(&a[3])?;
    let seed: u64 = a[4].parse()?;
    let fine = cumulus::detail::refine(&d, &detail, seed, [0.4, -0.3, 0.87])?;
    let mut meta = info.metadata.clone();
    meta.extend(cumulus::detail::metadata(&detail));
    vdb::write(a[2].as_ref(), &[NamedGrid::fog("density", fine)], &meta, &WriteOptions::default())?;
    Ok(())
}
