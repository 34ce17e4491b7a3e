//! The OpenVDB bridge: the only module that talks to C++ (`cpp/vdb_bridge.cc`).
//!
//! Writing takes dense grids and produces sparse OpenVDB grids (values within
//! a tolerance of the background become inactive); reading lists any file's
//! grids and loads grids by name into dense [`Grid`](crate::grid::Grid)s. Reads run in a child
//! process ([`sandbox`]), because OpenVDB's reader is not safe on damaged
//! files; writes stay in this process and go through [`crate::output`].
//! What the bridge relies on of OpenVDB 10 (initialisation before reads,
//! Blosc for fog volumes, the `creator` Blender reads) is in
//! docs/conventions.md, OpenVDB.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, ensure, Context, Result};
use serde::Serialize;

pub use crate::grid::NanoValues;
use crate::grid::{check_allocation, GridClass, GridData, Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};

pub mod layout;
mod sandbox;
mod wire;

pub use sandbox::{stop_server as stop_reader, TIMEOUT_ENV};
use wire::Kind;

#[cxx::bridge(namespace = "cumulus")]
mod ffi {
    /// One metadata entry; `kind` says which field holds the value
    /// ("string", "int", "float", "bool", "vec3", or another OpenVDB type
    /// name whose value is only in `text`).
    struct MetaValue {
        key: String,
        kind: String,
        text: String,
        int_value: i64,
        float_value: f64,
        vec3_value: [f64; 3],
    }

    struct GridHeader {
        name: String,
        value_type: String,
        grid_class: String,
        half_float: bool,
        empty: bool,
        bbox_min: [i32; 3],
        bbox_max: [i32; 3],
        active_voxels: u64,
        voxel_size: [f64; 3],
        linear: bool,
        /// Row-major 4x4 matrix taking index coordinates (column vectors) to world.
        index_to_world: [f64; 16],
        background: f64,
        metadata: Vec<MetaValue>,
        has_stats: bool,
        min: f64,
        max: f64,
        mean: f64,
        nonfinite: u64,
    }

    struct FileHeader {
        library_version: String,
        file_version: u32,
        metadata: Vec<MetaValue>,
        grids: Vec<GridHeader>,
    }

    unsafe extern "C++" {
        include!("cumulus/cpp/vdb_bridge.h");

        type VdbWriter;
        type LoadedGrid;

        fn new_writer() -> UniquePtr<VdbWriter>;
        #[allow(clippy::too_many_arguments)]
        fn add_scalar_grid(
            writer: Pin<&mut VdbWriter>,
            name: &str,
            grid_class: &str,
            index_min: [i32; 3],
            dims: [u64; 3],
            data: &[f32],
            voxel_size: f64,
            origin: [f64; 3],
            half: bool,
            background: f32,
            tolerance: f32,
            meta: &[MetaValue],
        ) -> Result<u64>;
        #[allow(clippy::too_many_arguments)]
        fn add_vector_grid(
            writer: Pin<&mut VdbWriter>,
            name: &str,
            grid_class: &str,
            index_min: [i32; 3],
            dims: [u64; 3],
            data: &[f32],
            voxel_size: f64,
            origin: [f64; 3],
            half: bool,
            tolerance: f32,
            meta: &[MetaValue],
        ) -> Result<u64>;
        fn write_file(writer: &VdbWriter, path: &str, compression: u32, meta: &[MetaValue]) -> Result<()>;
        fn write_nanovdb_file(writer: &VdbWriter, path: &str, encodings: &[u8]) -> Result<()>;

        /// Registers OpenVDB's types (idempotent); the reader server calls
        /// it once so that its forked workers start with it done.
        fn initialize();
        fn read_file_header(path: &str, with_stats: bool) -> Result<FileHeader>;
        fn load_grid(path: &str, name: &str) -> Result<UniquePtr<LoadedGrid>>;
        fn loaded_header(grid: &LoadedGrid) -> GridHeader;
        fn copy_scalar(grid: &LoadedGrid, index_min: [i32; 3], dims: [u64; 3], out: &mut [f32])
            -> Result<()>;
        fn copy_vector(grid: &LoadedGrid, index_min: [i32; 3], dims: [u64; 3], out: &mut [f32])
            -> Result<()>;
    }
}

/// Metadata keys that OpenVDB itself writes and rewrites on every save;
/// copying them from one file to another would be wrong or pointless.
pub fn is_reserved_key(key: &str) -> bool {
    matches!(
        key,
        "class" | "name" | "is_saved_as_half_float" | "vector_type" | "is_local_space" | "value_type"
    ) || key.starts_with("file_")
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Compression {
    None,
    Zip,
    Blosc,
}

impl Compression {
    fn flags(self) -> u32 {
        // io::COMPRESS_ZIP = 1, COMPRESS_ACTIVE_MASK = 2, COMPRESS_BLOSC = 4.
        // OpenVDB drops ZIP for fog volumes (io/Archive.cc), so Blosc is the default.
        match self {
            Compression::None => 0,
            Compression::Zip => 1 | 2,
            Compression::Blosc => 4 | 2,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WriteOptions {
    /// Store floats as 16-bit halves (about 3 significant digits).
    pub half: bool,
    pub compression: Compression,
    /// Values within this distance of the background are stored as inactive
    /// (0 keeps every value that differs from the background).
    pub tolerance: f32,
    /// Write NaN and Inf values instead of refusing them.
    pub allow_nonfinite: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions { half: false, compression: Compression::Blosc, tolerance: 0.0, allow_nonfinite: false }
    }
}

/// Writes `grids` and file metadata `file_meta` into one `.vdb` at `path`.
pub fn write(path: &Path, grids: &[NamedGrid], file_meta: &Metadata, options: &WriteOptions) -> Result<()> {
    let ctx = || format!("writing {}", path.display());
    let writer = sparse_grids(grids, options).with_context(ctx)?;
    let meta = to_ffi_meta(file_meta);
    crate::output::write_atomically(path, |tmp| {
        ffi::write_file(&writer, path_str(tmp)?, options.compression.flags(), &meta)
            .map_err(|e| anyhow!("{}", e.what()))
    })
    .with_context(ctx)
}

/// Writes `grids` into one NanoVDB file (`.nvdb`) at `path`, grid `i` stored
/// as `values[i]` (vector grids only as floats). NanoVDB has no file or grid
/// metadata beyond name, class and transform, so `metadata` is not written.
pub fn write_nanovdb(
    path: &Path,
    grids: &[NamedGrid],
    values: &[NanoValues],
    options: &WriteOptions,
) -> Result<()> {
    let ctx = || format!("writing {}", path.display());
    ensure!(values.len() == grids.len(), "one NanoVDB encoding per grid expected");
    for (g, v) in grids.iter().zip(values) {
        if matches!(g.data, GridData::Vector(_)) && *v != NanoValues::Float {
            return Err(anyhow!("grid '{}': NanoVDB quantises only scalar grids; store it as float", g.name))
                .with_context(ctx);
        }
    }
    let writer = sparse_grids(grids, options).with_context(ctx)?;
    let codes: Vec<u8> = values.iter().map(|v| *v as u8).collect();
    crate::output::write_atomically(path, |tmp| {
        ffi::write_nanovdb_file(&writer, path_str(tmp)?, &codes).map_err(|e| anyhow!("{}", e.what()))
    })
    .with_context(ctx)
}

/// The OpenVDB form of `grids`: sparse trees, transforms, metadata.
fn sparse_grids(grids: &[NamedGrid], options: &WriteOptions) -> Result<cxx::UniquePtr<ffi::VdbWriter>> {
    let mut writer = ffi::new_writer();
    for g in grids {
        let meta = to_ffi_meta(&g.metadata);
        let class = g.class.vdb_name();
        let dims = g.data.dims().map(|d| d as u64);
        let half = options.half || g.half_float;
        let index_min = g.index_origin;
        // The transform's translation is the world position of index (0, 0, 0).
        let (h, o) = (g.data.voxel_size(), g.data.origin());
        let translation = [0, 1, 2].map(|a| o[a] - h * index_min[a] as f64);
        // The dense copy reads every value anyway, so it also reports the
        // first non-finite one (u64::MAX: none).
        let first_nonfinite = match &g.data {
            GridData::Scalar(s) => ffi::add_scalar_grid(
                writer.pin_mut(),
                &g.name,
                class,
                index_min,
                dims,
                s.data(),
                h,
                translation,
                half,
                g.background,
                options.tolerance,
                &meta,
            ),
            GridData::Vector(v) => ffi::add_vector_grid(
                writer.pin_mut(),
                &g.name,
                class,
                index_min,
                dims,
                v.flat(),
                h,
                translation,
                half,
                options.tolerance,
                &meta,
            ),
        }
        .map_err(|e| anyhow!("grid '{}': {}", g.name, e.what()))?;
        if first_nonfinite != u64::MAX && !options.allow_nonfinite {
            g.check_finite()?;
        }
    }
    Ok(writer)
}

fn path_str(path: &Path) -> Result<&str> {
    let s = path.to_str().ok_or_else(|| anyhow!("path {} is not valid UTF-8", path.display()))?;
    // C++ would cut the path at a NUL and write or read another file.
    if s.contains('\0') {
        bail!("path {:?} holds a NUL character", s);
    }
    Ok(s)
}

/// OpenVDB's exception text in words a user can act on. Its messages start
/// with the exception's class (`RuntimeError: ...`); the ones a damaged file
/// raises name internals (`Map  is not registered`), said here as what they
/// mean for the file.
fn openvdb_error(e: cxx::Exception) -> anyhow::Error {
    anyhow!(translate_openvdb(e.what()))
}

fn translate_openvdb(what: &str) -> String {
    // "grid 'x' (1 of 2): " prefixes from the bridge stay in front.
    let (context, message) = match what.find("): ") {
        Some(at) if what.starts_with("grid '") => (&what[..at + 3], &what[at + 3..]),
        _ => ("", what),
    };
    const CLASSES: [&str; 10] = [
        "ArithmeticError: ",
        "IndexError: ",
        "IoError: ",
        "KeyError: ",
        "LookupError: ",
        "NotImplementedError: ",
        "ReferenceError: ",
        "RuntimeError: ",
        "TypeError: ",
        "ValueError: ",
    ];
    let bare = CLASSES
        .iter()
        .find_map(|c| {
            message.strip_prefix(c).or_else(|| (message.trim() == c.trim_end_matches(": ")).then_some(""))
        })
        .unwrap_or(message)
        .trim();
    let after = |prefix: &str| bare.strip_prefix(prefix).map(str::trim);
    let said = if let Some(rest) = after("Map ").filter(|_| bare.ends_with("is not registered")) {
        let name = rest.trim_end_matches("is not registered").trim();
        format!("the grid's transform type '{}' is unknown: damaged file", crate::messages::cut(name, 60))
    } else if let Some(rest) = after("Cannot read grid. Grid type ") {
        let name = rest.trim_end_matches("is not registered.").trim();
        format!(
            "grid type '{}' is unknown: damaged file, or a type OpenVDB 10 does not read",
            crate::messages::cut(name, 60)
        )
    } else if bare.starts_with("Expected to decompress") || bare.starts_with("Expected to read a") {
        format!("a compressed block does not hold the bytes it claims ({bare}): damaged file")
    } else if bare == "not a VDB file" || bare.ends_with(" is not a VDB file") {
        "not a VDB file".to_string()
    } else if bare.is_empty() {
        "OpenVDB could not read it: damaged file".to_string()
    } else {
        bare.to_string()
    };
    format!("{context}{said}")
}

/// What a file holds, without loading grids into dense form.
#[derive(Clone, Debug, Serialize)]
pub struct FileInfo {
    pub path: PathBuf,
    pub library_version: String,
    pub file_version: u32,
    pub metadata: Metadata,
    pub grids: Vec<GridInfo>,
}

#[derive(Clone, Debug, Serialize)]
pub struct GridInfo {
    pub name: String,
    /// OpenVDB's value type name: "float", "double", "vec3s", "int32", ...
    pub value_type: String,
    pub class: GridClass,
    pub half_float: bool,
    /// Inclusive active bounding box in index space; None when no voxel is active.
    pub bbox: Option<([i32; 3], [i32; 3])>,
    pub active_voxels: u64,
    pub voxel_size: [f64; 3],
    /// Index (column vector) to world, row-major.
    pub index_to_world: [[f64; 4]; 4],
    pub linear: bool,
    pub background: f64,
    pub metadata: Metadata,
    /// Statistics over active values (vectors: their length); None where
    /// they were not asked for or the type has none.
    pub stats: Option<ValueStats>,
}

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct ValueStats {
    pub min: f64,
    pub max: f64,
    pub mean: f64,
    /// Active values that are NaN or infinite (left out of min, max, mean).
    pub nonfinite: u64,
}

impl GridInfo {
    pub fn is_scalar(&self) -> bool {
        matches!(self.value_type.as_str(), "float" | "double")
    }
    pub fn is_vector(&self) -> bool {
        matches!(self.value_type.as_str(), "vec3s" | "vec3d")
    }
    /// World position of index (0, 0, 0).
    pub fn translation(&self) -> [f64; 3] {
        [self.index_to_world[0][3], self.index_to_world[1][3], self.index_to_world[2][3]]
    }
}

/// Lists the grids of any `.vdb` file; `with_stats` also reads every value
/// for min / max / mean. The file is read by a worker process (see [`sandbox`]).
pub fn inspect(path: &Path, with_stats: bool) -> Result<FileInfo> {
    let ctx = || format!("reading {}", path.display());
    check_readable(path).with_context(ctx)?;
    sandbox::inspect(path, with_stats).with_context(ctx)
}

/// Which voxels to load: the grid's active bounding box, or an explicit one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Active,
    /// Inclusive index-space box.
    Bounds([i32; 3], [i32; 3]),
}

/// Loads scalar grid `name` of `path` into a dense grid over `region`.
pub fn read_scalar(path: &Path, name: &str, region: Region) -> Result<ScalarGrid> {
    match read(path, &[name], Kind::Scalar, region)?.pop().map(|g| g.data) {
        Some(GridData::Scalar(g)) => Ok(g),
        _ => bail!(
            "{}: the reader returned no scalar grid '{name}'",
            crate::messages::cut(&path.display().to_string(), 160)
        ),
    }
}

/// Loads vector grid `name` of `path` into a dense grid over `region`.
pub fn read_vector(path: &Path, name: &str, region: Region) -> Result<VectorGrid> {
    match read(path, &[name], Kind::Vector, region)?.pop().map(|g| g.data) {
        Some(GridData::Vector(g)) => Ok(g),
        _ => bail!(
            "{}: the reader returned no vector grid '{name}'",
            crate::messages::cut(&path.display().to_string(), 160)
        ),
    }
}

/// Loads grid `name` whatever its type (scalar or vector), with its class and metadata.
pub fn read_grid(path: &Path, name: &str, region: Region) -> Result<NamedGrid> {
    read_grids(path, &[name], region)?
        .pop()
        .ok_or_else(|| anyhow!("{}: the reader returned no grid '{name}'", path.display()))
}

/// Loads several grids of one file (scalar or vector each) with one read of the file.
pub fn read_grids(path: &Path, names: &[&str], region: Region) -> Result<Vec<NamedGrid>> {
    read(path, names, Kind::Any, region)
}

/// Loads several grids of one file over each of several regions with one
/// read of the file: one list of grids per region, in order. Sparse files
/// read this way hold only the boxes asked for, not their common bounding
/// box.
pub fn read_grids_over(path: &Path, names: &[&str], regions: &[Region]) -> Result<Vec<Vec<NamedGrid>>> {
    read_over(path, names, Kind::Any, regions)
}

fn read(path: &Path, names: &[&str], kind: Kind, region: Region) -> Result<Vec<NamedGrid>> {
    Ok(read_over(path, names, kind, &[region])?.pop().unwrap_or_default())
}

fn read_over(path: &Path, names: &[&str], kind: Kind, regions: &[Region]) -> Result<Vec<Vec<NamedGrid>>> {
    let ctx = || match names {
        [one] => format!("reading grid '{one}' of {}", path.display()),
        _ => format!("reading {}", path.display()),
    };
    check_readable(path).with_context(ctx)?;
    let per_region = sandbox::load(path, names, kind, regions).with_context(ctx)?;
    Ok(per_region
        .into_iter()
        .map(|grids| {
            grids
                .into_iter()
                .map(|g| NamedGrid {
                    name: g.info.name,
                    class: g.info.class,
                    data: g.data,
                    background: g.info.background as f32,
                    metadata: g.info.metadata.into_iter().filter(|(k, _)| !is_reserved_key(k)).collect(),
                    half_float: g.info.half_float,
                    index_origin: g.index_min,
                })
                .collect()
        })
        .collect())
}

/// [`read_scalar`] without a worker process: OpenVDB reads `path` in this
/// process, unprotected. Only for measuring what the isolation costs
/// (`benches/vdb_io.rs`); never use it on a file cumulus did not write.
#[doc(hidden)]
pub fn read_scalar_in_process_unprotected(path: &Path, name: &str) -> Result<ScalarGrid> {
    let grid = LoadedGrid::open(path, name)?;
    let (min, dims) = grid.dense_box(Region::Active)?;
    check_dense_box(&grid.info, dims, 4)?;
    let mut out = crate::grid::Grid::new(dims, uniform_voxel(&grid.info)?, origin_of(&grid.info, min))?;
    grid.copy(false, min, dims, out.data_mut())?;
    Ok(out)
}

/// Refuses a dense copy that would not fit in memory, or that a damaged file
/// makes absurd: cumulus loads grids densely over their active box, and a
/// flipped coordinate in a damaged file spreads a few voxels over a huge box.
/// Boxes over [`SPARSE_BOX_CELLS`] cells must hold at least one active voxel
/// per [`SPARSE_BOX_RATIO`] cells (`docs/robustness.md`).
pub fn check_dense_box(info: &GridInfo, dims: [usize; 3], bytes_per_cell: u128) -> Result<()> {
    let cells: u128 = dims.iter().map(|&d| d as u128).product();
    let what = format!("grid '{}' ({}x{}x{} voxels as a dense grid)", info.name, dims[0], dims[1], dims[2]);
    let refuse = |message: String| anyhow::Error::new(wire::Refused(message));
    if cells > SPARSE_BOX_CELLS && cells > SPARSE_BOX_RATIO * info.active_voxels as u128 {
        return Err(refuse(format!(
            "{what} holds only {} active voxels in its box: damaged, or too sparse to load densely (more than {SPARSE_BOX_RATIO} empty cells per voxel in a box over {SPARSE_BOX_CELLS} cells)",
            info.active_voxels
        )));
    }
    check_allocation(cells * bytes_per_cell, &what).map_err(|e| refuse(format!("{e:#}")))
}

/// Above this many cells a dense box must be at least 1/[`SPARSE_BOX_RATIO`] full.
pub const SPARSE_BOX_CELLS: u128 = 1 << 27;
pub const SPARSE_BOX_RATIO: u128 = 64;

/// OpenVDB's one-off set-up, done in the reader server before it forks workers.
fn initialize() {
    ffi::initialize();
}

/// What a file holds, read in this process (the reader child's side).
fn inspect_in_process(path: &Path, with_stats: bool) -> Result<FileInfo> {
    let h = ffi::read_file_header(path_str(path)?, with_stats).map_err(openvdb_error)?;
    Ok(FileInfo {
        path: path.to_path_buf(),
        library_version: h.library_version,
        file_version: h.file_version,
        metadata: from_ffi_meta(&h.metadata),
        grids: h.grids.iter().map(grid_info).collect(),
    })
}

/// One grid read into OpenVDB's tree in this process (the reader child's side).
struct LoadedGrid {
    grid: cxx::UniquePtr<ffi::LoadedGrid>,
    info: GridInfo,
}

impl LoadedGrid {
    fn open(path: &Path, name: &str) -> Result<LoadedGrid> {
        // The caller names the file and the grid; OpenVDB's message says what is wrong.
        let grid = ffi::load_grid(path_str(path)?, name).map_err(openvdb_error)?;
        let info = grid_info(&ffi::loaded_header(&grid));
        Ok(LoadedGrid { grid, info })
    }

    /// First index and size of the dense box `region` stands for.
    fn dense_box(&self, region: Region) -> Result<([i32; 3], [usize; 3])> {
        let (min, max) = match region {
            Region::Bounds(min, max) => (min, max),
            // An empty grid loads as one background voxel at the index origin.
            Region::Active => self.info.bbox.unwrap_or(([0; 3], [0; 3])),
        };
        let mut dims = [0usize; 3];
        for a in 0..3 {
            if max[a] < min[a] {
                bail!("grid '{}': region {min:?}..{max:?} is empty", self.info.name);
            }
            dims[a] = (max[a] as i64 - min[a] as i64 + 1) as usize;
        }
        Ok((min, dims))
    }

    fn copy(&self, vector: bool, min: [i32; 3], dims: [usize; 3], out: &mut [f32]) -> Result<()> {
        let dims = dims.map(|d| d as u64);
        if vector {
            ffi::copy_vector(&self.grid, min, dims, out)
        } else {
            ffi::copy_scalar(&self.grid, min, dims, out)
        }
        .map_err(openvdb_error)
        .with_context(|| format!("grid '{}'", self.info.name))
    }
}

fn uniform_voxel(info: &GridInfo) -> Result<f64> {
    let [x, y, z] = info.voxel_size;
    let m = &info.index_to_world;
    let axis_aligned = (0..3).all(|r| (0..3).all(|c| r == c || m[r][c] == 0.0));
    let uniform = ((x - y).abs() <= 1e-9 * x) && ((x - z).abs() <= 1e-9 * x);
    if !info.linear || !axis_aligned || !uniform {
        bail!(
            "grid '{}' has a non-uniform, rotated or non-linear transform (voxel size {:?}); cumulus loads grids with cubic axis-aligned voxels",
            info.name,
            info.voxel_size
        );
    }
    Ok(x)
}

fn origin_of(info: &GridInfo, index_min: [i32; 3]) -> [f64; 3] {
    let t = info.translation();
    let h = info.voxel_size;
    [0, 1, 2].map(|a| t[a] + h[a] * index_min[a] as f64)
}

/// Refuses what is not a whole `.vdb` file before any worker reads it: a
/// folder, FIFO, device or socket (never opened: a FIFO would block), an
/// empty or special file, and a file whose frame does not add up to its
/// length ([`layout::check`]: truncated, extended or with lengths that point
/// outside it).
fn check_readable(path: &Path) -> Result<layout::Layout> {
    use std::io::Read;
    use std::os::unix::fs::FileTypeExt;
    let meta = std::fs::metadata(path).map_err(|e| anyhow!("cannot open: {e}"))?;
    let kind = meta.file_type();
    if kind.is_dir() {
        bail!("is a folder, not a .vdb file");
    }
    if !kind.is_file() {
        let what = if kind.is_fifo() {
            "a FIFO"
        } else if kind.is_char_device() || kind.is_block_device() {
            "a device"
        } else if kind.is_socket() {
            "a socket"
        } else {
            "not a regular file"
        };
        bail!("is {what}, not a .vdb file");
    }
    if meta.len() == 0 {
        let mut head = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(1).read_to_end(&mut head))
            .map_err(|e| anyhow!("cannot read: {e}"))?;
        if head.is_empty() {
            bail!("file is empty (0 bytes), not a .vdb file");
        }
        bail!("has no size but holds data (a special file such as those in /proc), not a .vdb file");
    }
    layout::check(path)
}

fn grid_info(h: &ffi::GridHeader) -> GridInfo {
    let mut m = [[0.0; 4]; 4];
    for (n, v) in h.index_to_world.iter().enumerate() {
        m[n / 4][n % 4] = *v;
    }
    GridInfo {
        name: h.name.clone(),
        value_type: h.value_type.clone(),
        class: GridClass::parse(&h.grid_class),
        half_float: h.half_float,
        bbox: (!h.empty).then_some((h.bbox_min, h.bbox_max)),
        active_voxels: h.active_voxels,
        voxel_size: h.voxel_size,
        index_to_world: m,
        linear: h.linear,
        background: h.background,
        metadata: from_ffi_meta(&h.metadata),
        stats: h.has_stats.then_some(ValueStats {
            min: h.min,
            max: h.max,
            mean: h.mean,
            nonfinite: h.nonfinite,
        }),
    }
}

fn to_ffi_meta(meta: &Metadata) -> Vec<ffi::MetaValue> {
    meta.iter()
        .map(|(key, value)| {
            let mut m = ffi::MetaValue {
                key: key.clone(),
                kind: String::new(),
                text: String::new(),
                int_value: 0,
                float_value: 0.0,
                vec3_value: [0.0; 3],
            };
            match value {
                Meta::String(s) => (m.kind, m.text) = ("string".into(), s.clone()),
                Meta::Int(i) => (m.kind, m.int_value) = ("int".into(), *i),
                Meta::Float(f) => (m.kind, m.float_value) = ("float".into(), *f),
                Meta::Bool(b) => (m.kind, m.int_value) = ("bool".into(), *b as i64),
                Meta::Vec3(v) => (m.kind, m.vec3_value) = ("vec3".into(), *v),
                // Types cumulus cannot rebuild are carried as their text form.
                Meta::Other { type_name, text } => {
                    (m.kind, m.text) = ("string".into(), format!("{type_name}: {text}"))
                }
            }
            m
        })
        .collect()
}

fn from_ffi_meta(meta: &[ffi::MetaValue]) -> Metadata {
    meta.iter()
        .map(|m| {
            let value = match m.kind.as_str() {
                "string" => Meta::String(m.text.clone()),
                "int" => Meta::Int(m.int_value),
                "float" => Meta::Float(m.float_value),
                "bool" => Meta::Bool(m.int_value != 0),
                "vec3" => Meta::Vec3(m.vec3_value),
                other => Meta::Other { type_name: other.to_string(), text: m.text.clone() },
            };
            (m.key.clone(), value)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::translate_openvdb;

    #[test]
    fn openvdbs_internal_messages_are_said_as_what_they_mean_for_the_file() {
        let cases = [
            ("KeyError: Map  is not registered", "the grid's transform type '' is unknown: damaged file"),
            (
                "grid 'density' (1 of 2): KeyError: Map UniformScaleM`p is not registered",
                "grid 'density' (1 of 2): the grid's transform type 'UniformScaleM`p' is unknown: damaged file",
            ),
            (
                "LookupError: Cannot read grid. Grid type Tree_flot_5_4_3 is not registered.",
                "grid type 'Tree_flot_5_4_3' is unknown: damaged file, or a type OpenVDB 10 does not read",
            ),
            ("LookupError", "OpenVDB could not read it: damaged file"),
            (
                "RuntimeError: Expected to decompress 1000 bytes, got -1 bytes",
                "a compressed block does not hold the bytes it claims (Expected to decompress 1000 bytes, got -1 bytes): damaged file",
            ),
            ("IoError: x.vdb is not a VDB file", "not a VDB file"),
            ("ValueError: something new", "something new"),
        ];
        for (openvdb, ours) in cases {
            assert_eq!(translate_openvdb(openvdb), ours, "{openvdb}");
        }
    }
}
