//! Named grids: a dense grid with the name, class and metadata it has in a
//! file, the form in which grids go to every writer and come from every
//! reader ([`crate::vdb`], [`crate::export`]).

use std::collections::BTreeMap;

use anyhow::{bail, Result};
use serde::Serialize;

use super::{ScalarGrid, VectorGrid};

/// A metadata value, as OpenVDB stores it in a file or on a grid.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Meta {
    String(String),
    Int(i64),
    Float(f64),
    Bool(bool),
    Vec3([f64; 3]),
    /// A type cumulus does not interpret (e.g. a matrix), kept as text.
    Other {
        type_name: String,
        text: String,
    },
}

pub type Metadata = BTreeMap<String, Meta>;

/// OpenVDB's grid classes (how a reader should interpret the values).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GridClass {
    FogVolume,
    LevelSet,
    Staggered,
    Unknown,
}

impl GridClass {
    pub fn parse(name: &str) -> GridClass {
        match name {
            "fog volume" | "fog" => GridClass::FogVolume,
            "level set" => GridClass::LevelSet,
            "staggered" => GridClass::Staggered,
            _ => GridClass::Unknown,
        }
    }
    /// The name OpenVDB writes (`GridBase::gridClassToString`).
    pub(crate) fn vdb_name(self) -> &'static str {
        match self {
            GridClass::FogVolume => "fog volume",
            GridClass::LevelSet => "level set",
            GridClass::Staggered => "staggered",
            GridClass::Unknown => "unknown",
        }
    }
}

/// How NanoVDB stores a float grid's values (docs/engines.md, NanoVDB):
/// what [`crate::vdb::write_nanovdb`] writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum NanoValues {
    /// 32-bit floats, exact.
    #[default]
    Float,
    /// NanoVDB's 16-bit quantisation (Fp16): each 8³ block between its own
    /// min and max, error at most (max − min)/65535 / 2.
    Fp16,
    /// NanoVDB's 8-bit quantisation (Fp8): error at most (max − min)/255 / 2 per block.
    Fp8,
}

#[derive(Clone, Debug, PartialEq)]
pub enum GridData {
    Scalar(ScalarGrid),
    Vector(VectorGrid),
}

impl GridData {
    pub fn dims(&self) -> [usize; 3] {
        match self {
            GridData::Scalar(g) => g.dims(),
            GridData::Vector(g) => g.dims(),
        }
    }
    pub fn voxel_size(&self) -> f64 {
        match self {
            GridData::Scalar(g) => g.voxel_size(),
            GridData::Vector(g) => g.voxel_size(),
        }
    }
    pub fn origin(&self) -> [f64; 3] {
        match self {
            GridData::Scalar(g) => g.origin(),
            GridData::Vector(g) => g.origin(),
        }
    }
    /// The first non-finite cell as (i, j, k), if any.
    pub fn first_nonfinite(&self) -> Option<[usize; 3]> {
        match self {
            GridData::Scalar(g) => g.data().iter().position(|v| !v.is_finite()).map(|n| g.coords(n)),
            GridData::Vector(g) => {
                g.data().iter().position(|v| v.iter().any(|c| !c.is_finite())).map(|n| g.coords(n))
            }
        }
    }
}

/// A grid with its name, class and metadata, as it goes into or comes out of a file.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedGrid {
    pub name: String,
    pub class: GridClass,
    pub data: GridData,
    /// Value of the inactive voxels (scalar grids; vectors use zero).
    pub background: f32,
    pub metadata: Metadata,
    /// Store this grid's floats as halves even when `WriteOptions::half` is off.
    pub half_float: bool,
    /// Index of the dense grid's first voxel in the file's index space:
    /// where it was read from, so a rewrite keeps every voxel's index (0 for
    /// grids cumulus makes).
    pub index_origin: [i32; 3],
}

impl NamedGrid {
    /// Errors at the first NaN or infinite value, naming the grid, the voxel
    /// and its world position.
    pub fn check_finite(&self) -> Result<()> {
        let Some([i, j, k]) = self.data.first_nonfinite() else { return Ok(()) };
        let (h, o) = (self.data.voxel_size(), self.data.origin());
        let value = match &self.data {
            GridData::Scalar(s) => format!("{}", s.get(i, j, k)),
            GridData::Vector(v) => format!("{:?}", v.get(i, j, k)),
        };
        let [a, b, c] = self.index_origin.map(|n| n as i64);
        bail!(
            "grid '{}' has the non-finite value {value} at voxel ({}, {}, {}) (world {:?})",
            self.name,
            a + i as i64,
            b + j as i64,
            c + k as i64,
            [o[0] + h * i as f64, o[1] + h * j as f64, o[2] + h * k as f64]
        )
    }

    /// A fog volume (background 0), the class Blender and Cycles expect for `density`.
    pub fn fog(name: &str, grid: ScalarGrid) -> NamedGrid {
        NamedGrid {
            name: name.to_string(),
            class: GridClass::FogVolume,
            data: GridData::Scalar(grid),
            background: 0.0,
            metadata: Metadata::new(),
            half_float: false,
            index_origin: [0; 3],
        }
    }
    pub fn vector(name: &str, grid: VectorGrid) -> NamedGrid {
        NamedGrid {
            name: name.to_string(),
            class: GridClass::Unknown,
            data: GridData::Vector(grid),
            background: 0.0,
            metadata: Metadata::new(),
            half_float: false,
            index_origin: [0; 3],
        }
    }
}
