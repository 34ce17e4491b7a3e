//! Raw little-endian `f32` files described by a sidecar.
//!
//! The data file holds the values x-fastest (`index = i + nx·(j + ny·k)`),
//! vectors interleaved `xyzxyz`, and nothing else. Its [`Sidecar`] sits next
//! to it as `PATH.json` or `PATH.toml` (`cloud.raw.json`), for instance
//!
//! ```json
//! { "dims": [64, 64, 32], "components": 1, "voxel_size": 0.1, "origin": [0.0, 0.0, 0.0],
//!   "grid": "density", "layout": "x-fastest", "dtype": "f32le" }
//! ```
//!
//! The same sidecar without `layout` and `dtype` can describe a `.npy`
//! file, whose header gives those ([`Sidecar::for_npy`]).

use std::fs::{self, File};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, ensure, Context, Result};
use serde::{Deserialize, Serialize};

use super::dense::{components, new_grid, read_floats, values, values_mut, write_f32le, LeFloat};
use crate::grid::frame::{Units, Up};
use crate::grid::{cell_count, GridClass, GridData};
use crate::output::write_atomically;

/// What a data file beside it holds, and where it sits in the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    pub dims: [usize; 3],
    /// 1 for a scalar grid, 3 for a vector grid.
    pub components: usize,
    pub voxel_size: f64,
    /// World position of the centre of voxel (0, 0, 0).
    pub origin: [f64; 3],
    /// Grid name, such as `density`.
    pub grid: String,
    /// Required for raw files; absent beside a `.npy`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub layout: Option<Layout>,
    /// Required for raw files; absent beside a `.npy`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtype: Option<Dtype>,
    /// The `.vdb` grid's class (`fog_volume`, `level_set`, …) and the index
    /// of its voxel (0, 0, 0), so that `.vdb` → `.npy` → `.vdb` gives the
    /// same grid back; absent, a scalar is a fog volume at index 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<GridClass>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index_origin: Option<[i32; 3]>,
    /// The axes and unit the voxel size and origin are in, when not
    /// cumulus's (Z-up, metres): what a `.vdb` records as file metadata
    /// (`grid::frame`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub up: Option<Up>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<Units>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Layout {
    /// `index = i + nx·(j + ny·k)`, the components of a vector next to each other.
    #[serde(rename = "x-fastest")]
    XFastest,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Dtype {
    #[serde(rename = "f32le")]
    F32Le,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SidecarFormat {
    #[default]
    Json,
    Toml,
}

impl SidecarFormat {
    fn extension(self) -> &'static str {
        match self {
            SidecarFormat::Json => "json",
            SidecarFormat::Toml => "toml",
        }
    }
}

impl Sidecar {
    /// Describes `grid` stored as a raw file.
    pub fn for_raw(name: &str, grid: &GridData) -> Sidecar {
        Sidecar { layout: Some(Layout::XFastest), dtype: Some(Dtype::F32Le), ..Sidecar::for_npy(name, grid) }
    }

    /// Describes `grid` stored as a `.npy`, whose header gives layout and dtype.
    pub fn for_npy(name: &str, grid: &GridData) -> Sidecar {
        Sidecar {
            dims: grid.dims(),
            components: components(grid),
            voxel_size: grid.voxel_size(),
            origin: grid.origin(),
            grid: name.to_string(),
            layout: None,
            dtype: None,
            class: None,
            index_origin: None,
            up: None,
            units: None,
        }
    }

    /// Fails unless `grid` has the dimensions and components this sidecar gives.
    pub fn check_matches(&self, grid: &GridData) -> Result<()> {
        ensure!(
            grid.dims() == self.dims && components(grid) == self.components,
            "the sidecar describes a {:?} grid of {} component(s) but the data is a {:?} grid of {}",
            self.dims,
            self.components,
            grid.dims(),
            components(grid)
        );
        Ok(())
    }

    fn validate(&self) -> Result<()> {
        cell_count(self.dims)?;
        ensure!(
            matches!(self.components, 1 | 3),
            "\"components\" must be 1 (scalar) or 3 (vector), got {}",
            self.components
        );
        ensure!(
            self.voxel_size.is_finite() && self.voxel_size > 0.0,
            "\"voxel_size\" must be a positive finite number, got {}",
            self.voxel_size
        );
        ensure!(
            self.origin.iter().all(|o| o.is_finite()),
            "\"origin\" must be finite, got {:?}",
            self.origin
        );
        if let Some(o) = self.index_origin {
            // OpenVDB's coordinates are i32: the last voxel must have one too.
            let fits = (0..3).all(|a| (o[a] as i64 + self.dims[a] as i64) < (1 << 30) && o[a] > -(1 << 30));
            ensure!(fits, "\"index_origin\" {o:?} puts the grid's voxels past OpenVDB's coordinate range");
        }
        Ok(())
    }
}

/// The sidecar path of `data` in `format`: `data` with `.json` or `.toml` appended.
pub fn sidecar_path(data: &Path, format: SidecarFormat) -> PathBuf {
    let mut path = data.as_os_str().to_owned();
    path.push(".");
    path.push(format.extension());
    PathBuf::from(path)
}

/// Writes the sidecar of `data` in `format`, and removes one in the other
/// format: it would describe an earlier file (and a JSON one would be read first).
pub fn write_sidecar(data: &Path, sidecar: &Sidecar, format: SidecarFormat) -> Result<()> {
    let path = sidecar_path(data, format);
    let ctx = || format!("writing {}", path.display());
    sidecar.validate().with_context(ctx)?;
    let text = match format {
        SidecarFormat::Json => serde_json::to_string_pretty(sidecar)? + "\n",
        SidecarFormat::Toml => toml::to_string(sidecar)?,
    };
    write_atomically(&path, |tmp| Ok(fs::write(tmp, text)?)).with_context(ctx)?;
    let other = sidecar_path(
        data,
        if format == SidecarFormat::Json { SidecarFormat::Toml } else { SidecarFormat::Json },
    );
    match fs::remove_file(&other) {
        Err(e) if e.kind() != ErrorKind::NotFound => {
            Err(e).with_context(|| format!("removing the outdated sidecar {}", other.display()))
        }
        _ => Ok(()),
    }
}

/// The validated sidecar of `data` and its path: `data.json` if it exists,
/// else `data.toml`; None if neither exists.
pub fn read_sidecar(data: &Path) -> Result<Option<(PathBuf, Sidecar)>> {
    for format in [SidecarFormat::Json, SidecarFormat::Toml] {
        let path = sidecar_path(data, format);
        let text = match fs::read_to_string(&path) {
            Err(e) if e.kind() == ErrorKind::NotFound => continue,
            text => text.with_context(|| format!("reading {}", path.display()))?,
        };
        let sidecar: Sidecar = match format {
            SidecarFormat::Json => serde_json::from_str(&text).map_err(anyhow::Error::from),
            SidecarFormat::Toml => toml::from_str(&text).map_err(anyhow::Error::from),
        }
        .and_then(|s: Sidecar| s.validate().map(|()| s))
        .with_context(|| format!("reading sidecar {}", path.display()))?;
        return Ok(Some((path, sidecar)));
    }
    Ok(None)
}

/// Writes `grid` to `path` as raw `f32le` values and its sidecar, naming the grid `name`.
pub fn write_raw(path: &Path, name: &str, grid: &GridData, format: SidecarFormat) -> Result<()> {
    write_atomically(path, |tmp| Ok(write_f32le(&mut File::create(tmp)?, values(grid))?))
        .with_context(|| format!("writing {}", path.display()))?;
    write_sidecar(path, &Sidecar::for_raw(name, grid), format)
}

/// Reads the raw file `path` as its sidecar describes it; returns the grid name and the grid.
pub fn read_raw(path: &Path) -> Result<(String, GridData)> {
    let ctx = || format!("reading {}", path.display());
    let (sidecar_file, sidecar) = read_sidecar(path).with_context(ctx)?.ok_or_else(|| {
        anyhow!(
            "no sidecar describing it: neither {} nor {} exists",
            sidecar_path(path, SidecarFormat::Json).display(),
            sidecar_path(path, SidecarFormat::Toml).display()
        )
        .context(ctx())
    })?;
    let describe =
        || format!("reading {} as its sidecar {} describes it", path.display(), sidecar_file.display());
    ensure!(
        sidecar.layout == Some(Layout::XFastest) && sidecar.dtype == Some(Dtype::F32Le),
        "{}: a raw file's sidecar must say \"layout\": \"x-fastest\" and \"dtype\": \"f32le\"",
        describe()
    );
    let [nx, ny, nz] = sidecar.dims;
    let expected = nx as u128 * ny as u128 * nz as u128 * sidecar.components as u128 * 4;
    let actual = fs::metadata(path).map_err(|e| anyhow!("cannot open: {e}")).with_context(describe)?.len();
    ensure!(
        actual as u128 == expected,
        "{}: the file has {actual} bytes but {nx}x{ny}x{nz} voxels of {} f32 need {expected}",
        describe(),
        sidecar.components
    );
    let mut grid = new_grid(sidecar.dims, sidecar.components, sidecar.voxel_size, sidecar.origin)
        .with_context(describe)?;
    File::open(path)
        .and_then(|mut file| read_floats(&mut file, LeFloat::F32, values_mut(&mut grid)))
        .with_context(describe)?;
    Ok((sidecar.grid, grid))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;

    fn scalar() -> GridData {
        let mut g = Grid::new([5, 3, 4], 0.1, [1.5, -2.0, 0.25]).unwrap();
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            g.data_mut()[n] = (i + 10 * j + 100 * k) as f32 * 0.5;
        }
        GridData::Scalar(g)
    }

    fn vector() -> GridData {
        let mut g = Grid::new([2, 3, 2], 2.0, [0.0, 0.0, -1.0]).unwrap();
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            let v = (i + 10 * j + 100 * k) as f32;
            g.data_mut()[n] = [v, -v, v + 0.125];
        }
        GridData::Vector(g)
    }

    /// A raw file of `bytes` bytes and a JSON sidecar of `sidecar` text.
    fn files(dir: &Path, bytes: usize, sidecar: &str) -> PathBuf {
        let path = dir.join("cloud.raw");
        fs::write(&path, vec![0u8; bytes]).unwrap();
        fs::write(sidecar_path(&path, SidecarFormat::Json), sidecar).unwrap();
        path
    }

    const GOOD: &str = r#"{"dims": [2, 3, 4], "components": 1, "voxel_size": 0.5, "origin": [0, 0, 0],
        "grid": "density", "layout": "x-fastest", "dtype": "f32le"}"#;

    #[test]
    fn round_trips_with_both_sidecar_formats() {
        let dir = tempfile::tempdir().unwrap();
        for format in [SidecarFormat::Json, SidecarFormat::Toml] {
            for (name, grid) in [("density", scalar()), ("velocity", vector())] {
                let path = dir.path().join(format!("{name}.raw"));
                write_raw(&path, name, &grid, format).unwrap();
                assert!(sidecar_path(&path, format).exists());
                assert_eq!(fs::metadata(&path).unwrap().len(), (values(&grid).len() * 4) as u64);
                assert_eq!(read_raw(&path).unwrap(), (name.to_string(), grid));
            }
        }
    }

    #[test]
    fn writes_x_fastest_data_and_the_documented_sidecar() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.raw");
        write_raw(&path, "velocity", &vector(), SidecarFormat::Json).unwrap();
        let data: Vec<f32> = fs::read(&path)
            .unwrap()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        // Voxel (1, 0, 0) follows voxel (0, 0, 0), each as x, y, z.
        assert_eq!(&data[..6], &[0.0, -0.0, 0.125, 1.0, -1.0, 1.125]);
        let json: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(sidecar_path(&path, SidecarFormat::Json)).unwrap())
                .unwrap();
        assert_eq!(
            json,
            serde_json::json!({ "dims": [2, 3, 2], "components": 3, "voxel_size": 2.0, "origin": [0.0, 0.0, -1.0],
                "grid": "velocity", "layout": "x-fastest", "dtype": "f32le" })
        );
        write_raw(&path, "velocity", &vector(), SidecarFormat::Toml).unwrap();
        let toml = fs::read_to_string(sidecar_path(&path, SidecarFormat::Toml)).unwrap();
        assert!(toml.contains("layout = \"x-fastest\"") && toml.contains("dims = [2, 3, 2]"), "{toml}");
    }

    #[test]
    fn json_sidecar_wins_and_writing_removes_the_other_format() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.raw");
        write_raw(&path, "density", &scalar(), SidecarFormat::Toml).unwrap();
        let mut json = Sidecar::for_raw("renamed", &scalar());
        json.voxel_size = 0.75;
        fs::write(sidecar_path(&path, SidecarFormat::Json), serde_json::to_string(&json).unwrap()).unwrap();
        let (name, grid) = read_raw(&path).unwrap();
        assert_eq!((name.as_str(), grid.voxel_size()), ("renamed", 0.75));

        write_raw(&path, "density", &scalar(), SidecarFormat::Toml).unwrap();
        assert!(!sidecar_path(&path, SidecarFormat::Json).exists());
        assert_eq!(read_raw(&path).unwrap().0, "density");
    }

    #[test]
    fn npy_sidecar_has_no_layout_and_checks_the_grid() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("cloud.npy");
        assert_eq!(read_sidecar(&data).unwrap(), None);
        write_sidecar(&data, &Sidecar::for_npy("density", &scalar()), SidecarFormat::Json).unwrap();
        let text = fs::read_to_string(sidecar_path(&data, SidecarFormat::Json)).unwrap();
        assert!(!text.contains("layout") && !text.contains("dtype"), "{text}");
        let (path, sidecar) = read_sidecar(&data).unwrap().unwrap();
        assert_eq!(path, dir.path().join("cloud.npy.json"));
        assert_eq!(sidecar, Sidecar::for_npy("density", &scalar()));
        sidecar.check_matches(&scalar()).unwrap();
        assert!(sidecar.check_matches(&vector()).is_err());
        // A raw file needs layout and dtype.
        fs::write(dir.path().join("cloud.npy"), vec![0u8; 240]).unwrap();
        let err = format!("{:#}", read_raw(&data).unwrap_err());
        assert!(err.contains("must say \"layout\"") && err.contains("cloud.npy.json"), "{err}");
    }

    #[test]
    fn missing_sidecar_lists_both_paths() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lonely.raw");
        fs::write(&path, [0u8; 4]).unwrap();
        let err = format!("{:#}", read_raw(&path).unwrap_err());
        assert!(err.contains("lonely.raw.json") && err.contains("lonely.raw.toml"), "{err}");
    }

    #[test]
    fn bad_sidecars_are_errors_naming_the_sidecar() {
        let cases = [
            (GOOD.replace("\"components\": 1", "\"components\": 2"), "\"components\" must be 1"),
            (GOOD.replace("0.5", "0"), "positive finite"),
            (GOOD.replace("0.5", "-1.0"), "positive finite"),
            (GOOD.replace("[2, 3, 4]", "[2, 0, 4]"), "at least 1"),
            (GOOD.replace("[2, 3, 4]", "[2, 3]"), "invalid length 2"),
            (GOOD.replace("x-fastest", "z-fastest"), "unknown variant `z-fastest`"),
            (GOOD.replace("f32le", "f64le"), "unknown variant `f64le`"),
            (GOOD.replace("\"grid\"", "\"colour\": 1, \"grid\""), "unknown field `colour`"),
            (GOOD.replace("\"origin\": [0, 0, 0],", ""), "missing field `origin`"),
            (GOOD.replace('}', ""), "EOF"),
        ];
        let dir = tempfile::tempdir().unwrap();
        for (sidecar, expect) in cases {
            let err = format!("{:#}", read_raw(&files(dir.path(), 96, &sidecar)).unwrap_err());
            assert!(err.contains("cloud.raw.json") && err.contains(expect), "{sidecar}: {err}");
        }
        let path = dir.path().join("t.raw");
        fs::write(&path, [0u8; 4]).unwrap();
        let toml =
            "dims = [1, 1, 1]\ncomponents = 1\nvoxel_size = nan\norigin = [0, 0, 0]\ngrid = \"density\"\n";
        fs::write(sidecar_path(&path, SidecarFormat::Toml), toml).unwrap();
        let err = format!("{:#}", read_raw(&path).unwrap_err());
        assert!(err.contains("t.raw.toml") && err.contains("positive finite"), "{err}");
    }

    #[test]
    fn wrong_file_length_gives_both_numbers() {
        let dir = tempfile::tempdir().unwrap();
        for bytes in [95, 100] {
            let err = format!("{:#}", read_raw(&files(dir.path(), bytes, GOOD)).unwrap_err());
            assert!(
                err.contains("cloud.raw")
                    && err.contains(&format!("has {bytes} bytes"))
                    && err.contains("need 96"),
                "{err}"
            );
        }
        let path = files(dir.path(), 96, GOOD);
        fs::remove_file(&path).unwrap();
        let err = format!("{:#}", read_raw(&path).unwrap_err());
        assert!(err.contains("cloud.raw") && err.contains("cannot open"), "{err}");
    }
}
