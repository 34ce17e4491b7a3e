//! `cumulus convert`: `.vdb` ⇄ `.vdb`, raw f32 (+ sidecar) and `.npy`.
//!
//! Grids pass through dense form: a `.vdb` grid is loaded over its active
//! bounding box, optionally resampled, checked for NaN / Inf, and written
//! back. World positions are kept, and so are index coordinates, unless the
//! grid is resampled to another voxel size (then they start at its first voxel).

use crate::grid::names;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::export::{npy, raw, raw::SidecarFormat};
use crate::grid::frame::{Frame, FrameChoice, Units};
use crate::grid::{GridClass, GridData, Metadata, NamedGrid};
use crate::light::lit_grid::DENSITY;
use crate::vdb::{self, Compression, NanoValues, Region, WriteOptions};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Vdb,
    Raw,
    Npy,
    /// NanoVDB, written only.
    Nvdb,
}

impl Format {
    pub fn of(path: &Path) -> Result<Format> {
        match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
            Some("vdb") => Ok(Format::Vdb),
            Some("raw") => Ok(Format::Raw),
            Some("npy") => Ok(Format::Npy),
            Some("nvdb") => Ok(Format::Nvdb),
            _ => {
                bail!("{}: unknown format (the extension must be .vdb, .nvdb, .raw or .npy)", path.display())
            }
        }
    }
}

#[derive(Clone, Debug)]
pub struct ConvertOptions {
    /// Grids to keep (all when empty).
    pub grids: Vec<String>,
    /// Grids to leave out.
    pub drop: Vec<String>,
    /// (old, new) names.
    pub rename: Vec<(String, String)>,
    /// Half floats on (Some(true)) or off; None keeps each grid's own setting.
    pub half: Option<bool>,
    pub compression: Compression,
    /// Values within this of the background become inactive.
    pub tolerance: f32,
    /// Resample every grid to this voxel size.
    pub voxel_size: Option<f64>,
    /// Or by this factor of its resolution (0.5: half the voxels per axis).
    pub resample: Option<f64>,
    pub allow_nonfinite: bool,
    /// Allow the output to be the input file.
    pub overwrite_input: bool,
    pub sidecar: SidecarFormat,
    /// Voxel size and origin for `.npy` input without a sidecar.
    pub npy_voxel_size: f64,
    pub npy_origin: [f64; 3],
    /// How a `.nvdb` output stores float grids, and per grid by name.
    pub nano_values: NanoValues,
    pub nano_grid_values: Vec<(String, NanoValues)>,
    /// The input's axes, units and density scale (the rest from its metadata).
    pub input_frame: FrameChoice,
    /// The output's axes and units.
    pub output_frame: Frame,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            grids: vec![],
            drop: vec![],
            rename: vec![],
            half: None,
            compression: Compression::Blosc,
            tolerance: 0.0,
            voxel_size: None,
            resample: None,
            allow_nonfinite: false,
            overwrite_input: false,
            sidecar: SidecarFormat::Json,
            npy_voxel_size: 1.0,
            npy_origin: [0.0; 3],
            nano_values: NanoValues::Float,
            nano_grid_values: vec![],
            input_frame: FrameChoice::default(),
            output_frame: Frame::CUMULUS,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct ConvertedGrid {
    pub name: String,
    pub dims: [usize; 3],
    pub voxel_size: f64,
    pub half: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct ConvertSummary {
    pub input: PathBuf,
    pub output: PathBuf,
    pub grids: Vec<ConvertedGrid>,
}

pub fn convert(input: &Path, output: &Path, opt: &ConvertOptions) -> Result<ConvertSummary> {
    let in_format = Format::of(input)?;
    if in_format == Format::Nvdb {
        bail!(
            "{}: cumulus writes NanoVDB but does not read it (nanovdb_convert IN.nvdb OUT.vdb makes a .vdb of it)",
            input.display()
        );
    }
    let out_format = Format::of(output)?;
    refuse_overwriting_input(input, output, opt.overwrite_input)?;

    let (grids, mut file_meta) = read_input(input, in_format, opt)?;
    // Through cumulus's frame: resampling and NaN checks see metres, Z-up.
    let frame = opt.input_frame.resolve(&file_meta).with_context(|| input.display().to_string())?;
    let mut grids = frame.all_to_cumulus(grids, DENSITY)?;
    // A raw file and its sidecar appear together, or neither.
    let files = crate::output::OutputSet::begin();
    for g in &mut grids {
        let h = opt.voxel_size.or(opt.resample.map(|f| g.data.voxel_size() / f));
        if let Some(h) = h {
            g.data = match &g.data {
                GridData::Scalar(s) => GridData::Scalar(s.resample(h)?),
                GridData::Vector(v) => GridData::Vector(v.resample(h)?),
            };
            g.index_origin = [0; 3];
        }
        if let Some((_, new)) = opt.rename.iter().find(|(old, _)| *old == g.name) {
            g.name = new.clone();
        }
    }

    if !opt.output_frame.is_cumulus() {
        grids = opt.output_frame.all_from_cumulus(grids, DENSITY)?;
    }
    opt.output_frame.record(&mut file_meta);
    match out_format {
        Format::Vdb => {
            for g in &mut grids {
                g.half_float = opt.half.unwrap_or(g.half_float);
            }
            let options = WriteOptions {
                half: false,
                compression: opt.compression,
                tolerance: opt.tolerance,
                allow_nonfinite: opt.allow_nonfinite,
            };
            vdb::write(output, &grids, &file_meta, &options)?;
        }
        Format::Nvdb => {
            for (name, _) in &opt.nano_grid_values {
                if !grids.iter().any(|g| g.name == *name) {
                    bail!("--values {name}=…: no grid '{name}' is converted");
                }
            }
            let values: Vec<NanoValues> = grids
                .iter()
                .map(|g| {
                    let named = opt.nano_grid_values.iter().find(|(n, _)| *n == g.name).map(|(_, v)| *v);
                    match (&g.data, named) {
                        (_, Some(v)) => v,
                        (GridData::Scalar(_), None) if opt.half == Some(true) => NanoValues::Fp16,
                        (GridData::Scalar(_), None) => opt.nano_values,
                        (GridData::Vector(_), None) => NanoValues::Float,
                    }
                })
                .collect();
            let options = WriteOptions {
                tolerance: opt.tolerance,
                allow_nonfinite: opt.allow_nonfinite,
                ..Default::default()
            };
            vdb::write_nanovdb(output, &grids, &values, &options)?;
            for (g, v) in grids.iter_mut().zip(&values) {
                g.half_float = *v == NanoValues::Fp16;
            }
        }
        Format::Raw | Format::Npy => {
            if !opt.nano_grid_values.is_empty() {
                bail!("--values applies only to a .nvdb output");
            }
            let [g] = grids.as_mut_slice() else {
                let names: Vec<_> = grids.iter().map(|g| g.name.as_str()).collect();
                bail!(
                    "{} holds one grid, but {} are selected ({}): choose one with --grid",
                    output.display(),
                    grids.len(),
                    names.join(", ")
                );
            };
            if out_format == Format::Raw {
                raw::write_raw(output, &g.name, &g.data, opt.sidecar)?;
            } else {
                // The sidecar keeps what the .npy cannot: name, place, class.
                npy::write_npy(output, &g.data)?;
                let recorded = !opt.output_frame.is_cumulus();
                let sidecar = raw::Sidecar {
                    class: Some(g.class),
                    index_origin: Some(g.index_origin),
                    up: recorded.then_some(opt.output_frame.up),
                    units: recorded.then_some(opt.output_frame.units),
                    ..raw::Sidecar::for_npy(&g.name, &g.data)
                };
                raw::write_sidecar(output, &sidecar, opt.sidecar)?;
            }
            g.half_float = false;
        }
    }
    files.commit()?;
    Ok(ConvertSummary {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        grids: grids
            .iter()
            .map(|g| ConvertedGrid {
                name: g.name.clone(),
                dims: g.data.dims(),
                voxel_size: g.data.voxel_size(),
                half: g.half_float,
            })
            .collect(),
    })
}

fn refuse_overwriting_input(input: &Path, output: &Path, allowed: bool) -> Result<()> {
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same && !allowed {
        bail!("{} would overwrite the input; pass --overwrite-input to allow it", output.display());
    }
    Ok(())
}

fn read_input(input: &Path, format: Format, opt: &ConvertOptions) -> Result<(Vec<NamedGrid>, Metadata)> {
    let mut grids = Vec::new();
    let mut file_meta = Metadata::new();
    match format {
        Format::Vdb => {
            let info = vdb::inspect(input, false)?;
            file_meta = info.metadata.into_iter().filter(|(k, _)| !vdb::is_reserved_key(k)).collect();
            let names: Vec<String> = info.grids.iter().map(|g| g.name.clone()).collect();
            for wanted in opt.grids.iter().chain(&opt.drop) {
                if !names.contains(wanted) {
                    bail!(
                        "{}: no grid named '{wanted}' (grids in file: {})",
                        input.display(),
                        names.join(", ")
                    );
                }
            }
            let mut names = Vec::new();
            for g in &info.grids {
                let keep =
                    (opt.grids.is_empty() || opt.grids.contains(&g.name)) && !opt.drop.contains(&g.name);
                if !keep {
                    continue;
                }
                if !g.is_scalar() && !g.is_vector() {
                    bail!(
                        "{}: grid '{}' holds {} values; cumulus converts float and vec3 grids (drop it with --drop {})",
                        input.display(),
                        g.name,
                        g.value_type,
                        g.name
                    );
                }
                names.push(g.name.as_str());
            }
            if !names.is_empty() {
                grids = vdb::read_grids(input, &names, Region::Active)?;
            }
        }
        Format::Raw => {
            let (name, data) = raw::read_raw(input)?;
            grids.push(plain_grid(name, data));
        }
        Format::Npy => {
            let grid = match raw::read_sidecar(input)? {
                Some((path, s)) => {
                    let data = npy::read_npy(input, s.voxel_size, s.origin)?;
                    s.check_matches(&data).with_context(|| format!("sidecar {}", path.display()))?;
                    let mut g = plain_grid(s.grid, data);
                    g.class = s.class.unwrap_or(g.class);
                    g.index_origin = s.index_origin.unwrap_or_default();
                    // Recorded as a .vdb records it, so the frame resolves alike.
                    let frame = Frame {
                        up: s.up.unwrap_or_default(),
                        units: s.units.unwrap_or(Units::METRES),
                        density_scale: 1.0,
                    };
                    frame.record(&mut file_meta);
                    g
                }
                None => plain_grid(
                    names::DENSITY.into(),
                    npy::read_npy(input, opt.npy_voxel_size, opt.npy_origin)?,
                ),
            };
            grids.push(grid);
        }
        Format::Nvdb => bail!("{}: cumulus does not read NanoVDB", input.display()),
    }
    if grids.is_empty() {
        bail!("{}: no grid left to convert", input.display());
    }
    if !opt.allow_nonfinite {
        for g in &grids {
            g.check_finite().with_context(|| {
                format!("{} (pass --allow-nonfinite to keep such values)", input.display())
            })?;
        }
    }
    Ok((grids, file_meta))
}

fn plain_grid(name: String, data: GridData) -> NamedGrid {
    let class = if matches!(data, GridData::Scalar(_)) { GridClass::FogVolume } else { GridClass::Unknown };
    NamedGrid {
        name,
        class,
        data,
        background: 0.0,
        metadata: Metadata::new(),
        half_float: false,
        index_origin: [0; 3],
    }
}
