//! The byte format between cumulus and its `.vdb` reader child
//! ([`super::sandbox`]): little-endian numbers, length-prefixed strings.
//!
//! The parent trusts nothing it reads here: every length is checked against
//! what is left of a budget before anything is allocated for it.

use std::io::Read;
use std::os::unix::ffi::{OsStrExt, OsStringExt};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Result};

use super::{FileInfo, GridInfo, Region, ValueStats};
use crate::grid::{GridClass, Meta, Metadata};

const MAGIC: &[u8; 4] = b"CVR1";

/// What a worker is asked to do.
pub(super) enum Request {
    Inspect {
        with_stats: bool,
    },
    /// Load these grids densely over each of `regions`; `kind` says which
    /// types are acceptable.
    Load {
        names: Vec<String>,
        kind: Kind,
        regions: Vec<Region>,
    },
}

/// Regions one load may ask for.
pub(super) const MAX_REGIONS: usize = 4096;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Scalar,
    Vector,
    Any,
}

/// An error the parent raised about what the child sent (a box too large
/// for memory), as opposed to a failure of the child.
#[derive(Debug)]
pub struct Refused(pub String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for Refused {}

/// The raw bytes of f32 values, for writing without a copy.
pub fn f32_bytes(values: &[f32]) -> &[u8] {
    // SAFETY: f32 has no padding and any byte is a valid u8; the length is the slice's size in bytes.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values)) }
}

#[derive(Default)]
pub struct WireWriter {
    buf: Vec<u8>,
}

impl WireWriter {
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.u8(v as u8);
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn len(&mut self, n: usize) {
        self.u64(n as u64);
    }
    fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.buf.extend_from_slice(b);
    }
    fn str(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    pub fn i32x3(&mut self, v: [i32; 3]) {
        v.iter().for_each(|&x| self.buf.extend_from_slice(&x.to_le_bytes()));
    }
    pub fn u64x3(&mut self, v: [u64; 3]) {
        v.iter().for_each(|&x| self.u64(x));
    }
    fn f64s(&mut self, v: &[f64]) {
        v.iter().for_each(|&x| self.f64(x));
    }

    pub fn ok(&mut self) {
        self.buf.extend_from_slice(MAGIC);
        self.u8(0);
    }
    pub fn error(&mut self, message: &str) {
        self.buf.extend_from_slice(MAGIC);
        self.u8(1);
        self.str(message);
    }

    pub fn request(&mut self, path: &Path, request: &Request) {
        self.buf.extend_from_slice(MAGIC);
        self.bytes(path.as_os_str().as_bytes());
        match request {
            Request::Inspect { with_stats } => {
                self.u8(0);
                self.bool(*with_stats);
            }
            Request::Load { names, kind, regions } => {
                self.u8(1);
                self.len(names.len());
                names.iter().for_each(|n| self.str(n));
                self.u8(match kind {
                    Kind::Scalar => 0,
                    Kind::Vector => 1,
                    Kind::Any => 2,
                });
                self.len(regions.len());
                for region in regions {
                    match region {
                        Region::Active => self.u8(0),
                        Region::Bounds(min, max) => {
                            self.u8(1);
                            self.i32x3(*min);
                            self.i32x3(*max);
                        }
                    }
                }
            }
        }
    }

    pub fn file_info(&mut self, f: &FileInfo) {
        self.str(&f.library_version);
        self.u32(f.file_version);
        self.metadata(&f.metadata);
        self.len(f.grids.len());
        f.grids.iter().for_each(|g| self.grid_info(g));
    }

    pub fn grid_info(&mut self, g: &GridInfo) {
        self.str(&g.name);
        self.str(&g.value_type);
        self.u8(g.class as u8);
        self.bool(g.half_float);
        match g.bbox {
            None => self.bool(false),
            Some((min, max)) => {
                self.bool(true);
                self.i32x3(min);
                self.i32x3(max);
            }
        }
        self.u64(g.active_voxels);
        self.f64s(&g.voxel_size);
        self.f64s(g.index_to_world.as_flattened());
        self.bool(g.linear);
        self.f64(g.background);
        self.metadata(&g.metadata);
        match g.stats {
            None => self.bool(false),
            Some(s) => {
                self.bool(true);
                self.f64s(&[s.min, s.max, s.mean]);
                self.u64(s.nonfinite);
            }
        }
    }

    fn metadata(&mut self, m: &Metadata) {
        self.len(m.len());
        for (key, value) in m {
            self.str(key);
            match value {
                Meta::String(s) => {
                    self.u8(0);
                    self.str(s);
                }
                Meta::Int(i) => {
                    self.u8(1);
                    self.i64(*i);
                }
                Meta::Float(f) => {
                    self.u8(2);
                    self.f64(*f);
                }
                Meta::Bool(b) => {
                    self.u8(3);
                    self.bool(*b);
                }
                Meta::Vec3(v) => {
                    self.u8(4);
                    self.f64s(v);
                }
                Meta::Other { type_name, text } => {
                    self.u8(5);
                    self.str(type_name);
                    self.str(text);
                }
            }
        }
    }
}

/// Reads the wire format from `inner`, refusing any header that would take
/// more than `budget` bytes in all.
pub struct WireReader<R> {
    inner: R,
    budget: u64,
}

impl<R: Read> WireReader<R> {
    pub fn new(inner: R, budget: u64) -> Self {
        WireReader { inner, budget }
    }

    fn take(&mut self, n: u64) -> Result<()> {
        if n > self.budget {
            bail!("the reader's reply is larger than any header can be");
        }
        self.budget -= n;
        Ok(())
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        self.take(N as u64)?;
        let mut b = [0u8; N];
        self.inner.read_exact(&mut b).map_err(|_| anyhow!("the reader's reply was cut short"))?;
        Ok(b)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.array::<1>()?[0])
    }
    pub fn bool(&mut self) -> Result<bool> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            b => bail!("malformed reply from the reader (boolean {b})"),
        }
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn i32(&mut self) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array()?))
    }
    fn i64(&mut self) -> Result<i64> {
        Ok(i64::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    /// A count, at most `max`.
    pub fn len(&mut self, max: u64) -> Result<usize> {
        let n = self.u64()?;
        if n > max {
            bail!("malformed reply from the reader (count {n}, at most {max} expected)");
        }
        Ok(n as usize)
    }
    fn bytes(&mut self) -> Result<Vec<u8>> {
        let n = self.u64()?;
        self.take(n)?;
        let mut b = vec![0u8; n as usize];
        self.inner.read_exact(&mut b).map_err(|_| anyhow!("the reader's reply was cut short"))?;
        Ok(b)
    }
    fn str(&mut self) -> Result<String> {
        // OpenVDB's strings are bytes; a damaged name is shown, not refused.
        Ok(String::from_utf8_lossy(&self.bytes()?).into_owned())
    }
    pub fn i32x3(&mut self) -> Result<[i32; 3]> {
        Ok([self.i32()?, self.i32()?, self.i32()?])
    }
    pub fn u64x3(&mut self) -> Result<[u64; 3]> {
        Ok([self.u64()?, self.u64()?, self.u64()?])
    }
    fn f64x3(&mut self) -> Result<[f64; 3]> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
    /// Fills `out` with voxel data (not counted against the header budget:
    /// the caller has already allocated `out` after checking its size).
    pub fn f32s(&mut self, out: &mut [f32]) -> Result<()> {
        // SAFETY: every bit pattern is a valid f32; the length is the slice's size in bytes.
        let bytes = unsafe {
            std::slice::from_raw_parts_mut(out.as_mut_ptr().cast::<u8>(), std::mem::size_of_val(out))
        };
        self.inner.read_exact(bytes).map_err(|_| anyhow!("the reader's reply was cut short"))?;
        if cfg!(target_endian = "big") {
            out.iter_mut().for_each(|v| *v = f32::from_bits(u32::from_le(v.to_bits())));
        }
        Ok(())
    }
    /// True when nothing follows.
    pub fn at_end(&mut self) -> bool {
        let mut b = [0u8; 1];
        matches!(self.inner.read(&mut b), Ok(0))
    }

    fn magic(&mut self) -> Result<()> {
        if &self.array::<4>()? != MAGIC {
            bail!("malformed reply from the reader (no magic number)");
        }
        Ok(())
    }
    /// `Ok(Ok(()))` when a reply follows, `Ok(Err(message))` when the reader refused the file.
    pub fn status(&mut self) -> Result<std::result::Result<(), String>> {
        self.magic()?;
        match self.u8()? {
            0 => Ok(Ok(())),
            1 => Ok(Err(self.str()?)),
            s => bail!("malformed reply from the reader (status {s})"),
        }
    }

    pub fn request(&mut self) -> Result<(PathBuf, Request)> {
        self.magic()?;
        let path = PathBuf::from(std::ffi::OsString::from_vec(self.bytes()?));
        let request = match self.u8()? {
            0 => Request::Inspect { with_stats: self.bool()? },
            1 => {
                let count = self.len(1 << 16)?;
                let names = (0..count).map(|_| self.str()).collect::<Result<_>>()?;
                let kind = match self.u8()? {
                    0 => Kind::Scalar,
                    1 => Kind::Vector,
                    _ => Kind::Any,
                };
                let count = self.len(MAX_REGIONS as u64)?;
                let regions = (0..count)
                    .map(|_| {
                        Ok(match self.u8()? {
                            0 => Region::Active,
                            _ => Region::Bounds(self.i32x3()?, self.i32x3()?),
                        })
                    })
                    .collect::<Result<_>>()?;
                Request::Load { names, kind, regions }
            }
            op => bail!("unknown request {op}"),
        };
        Ok((path, request))
    }

    pub fn file_info(&mut self) -> Result<FileInfo> {
        let library_version = self.str()?;
        let file_version = self.u32()?;
        let metadata = self.metadata()?;
        // Each grid takes well over 100 bytes, so the budget bounds the count too.
        let count = self.len(self.budget / 100)?;
        let grids = (0..count).map(|_| self.grid_info()).collect::<Result<_>>()?;
        Ok(FileInfo { path: PathBuf::new(), library_version, file_version, metadata, grids })
    }

    pub fn grid_info(&mut self) -> Result<GridInfo> {
        let name = self.str()?;
        let value_type = self.str()?;
        let class = match self.u8()? {
            0 => GridClass::FogVolume,
            1 => GridClass::LevelSet,
            2 => GridClass::Staggered,
            _ => GridClass::Unknown,
        };
        let half_float = self.bool()?;
        let bbox = if self.bool()? { Some((self.i32x3()?, self.i32x3()?)) } else { None };
        let active_voxels = self.u64()?;
        let voxel_size = self.f64x3()?;
        let mut index_to_world = [[0.0; 4]; 4];
        for row in &mut index_to_world {
            for v in row.iter_mut() {
                *v = self.f64()?;
            }
        }
        let linear = self.bool()?;
        let background = self.f64()?;
        let metadata = self.metadata()?;
        let stats = if self.bool()? {
            let [min, max, mean] = self.f64x3()?;
            Some(ValueStats { min, max, mean, nonfinite: self.u64()? })
        } else {
            None
        };
        Ok(GridInfo {
            name,
            value_type,
            class,
            half_float,
            bbox,
            active_voxels,
            voxel_size,
            index_to_world,
            linear,
            background,
            metadata,
            stats,
        })
    }

    fn metadata(&mut self) -> Result<Metadata> {
        let count = self.len(self.budget / 9)?;
        let mut m = Metadata::new();
        for _ in 0..count {
            let key = self.str()?;
            let value = match self.u8()? {
                0 => Meta::String(self.str()?),
                1 => Meta::Int(self.i64()?),
                2 => Meta::Float(self.f64()?),
                3 => Meta::Bool(self.bool()?),
                4 => Meta::Vec3(self.f64x3()?),
                5 => Meta::Other { type_name: self.str()?, text: self.str()? },
                t => bail!("malformed reply from the reader (metadata type {t})"),
            };
            m.insert(key, value);
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> FileInfo {
        let mut metadata = Metadata::new();
        metadata.insert("name".into(), Meta::String("cloud ☁".into()));
        metadata.insert("n".into(), Meta::Int(-7));
        metadata.insert("nan".into(), Meta::Float(f64::NAN));
        metadata.insert("flag".into(), Meta::Bool(true));
        metadata.insert("v".into(), Meta::Vec3([1.0, -2.5, f64::INFINITY]));
        metadata.insert("m".into(), Meta::Other { type_name: "mat4d".into(), text: "[[1]]".into() });
        let grid = GridInfo {
            name: "density".into(),
            value_type: "float".into(),
            class: GridClass::FogVolume,
            half_float: true,
            bbox: Some(([-3, 0, 2], [10, 11, 12])),
            active_voxels: 123,
            voxel_size: [0.5; 3],
            index_to_world: [
                [0.5, 0.0, 0.0, 1.0],
                [0.0, 0.5, 0.0, 2.0],
                [0.0, 0.0, 0.5, 3.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            linear: true,
            background: 0.0,
            metadata: metadata.clone(),
            stats: Some(ValueStats { min: 0.0, max: 2.0, mean: 1.0, nonfinite: 4 }),
        };
        let empty =
            GridInfo { name: "v".into(), bbox: None, stats: None, metadata: Metadata::new(), ..grid.clone() };
        FileInfo {
            path: PathBuf::new(),
            library_version: "10.0".into(),
            file_version: 224,
            metadata,
            grids: vec![grid, empty],
        }
    }

    fn encoded(info: &FileInfo) -> Vec<u8> {
        let mut w = WireWriter::default();
        w.ok();
        w.file_info(info);
        w.into_bytes()
    }

    #[test]
    fn file_info_round_trips_with_nonfinite_metadata() {
        let info = sample();
        let bytes = encoded(&info);
        let mut r = WireReader::new(&bytes[..], 1 << 20);
        assert_eq!(r.status().unwrap(), Ok(()));
        let back = r.file_info().unwrap();
        // Debug text compares NaN as equal to itself.
        assert_eq!(format!("{back:?}"), format!("{info:?}"));
        assert!(r.at_end());
    }

    #[test]
    fn a_cut_reply_is_an_error_at_every_length() {
        let bytes = encoded(&sample());
        for cut in 0..bytes.len() {
            let mut r = WireReader::new(&bytes[..cut], 1 << 20);
            assert!(r.status().and_then(|_| r.file_info()).is_err(), "cut at {cut} decoded");
        }
    }

    #[test]
    fn a_huge_length_is_refused_before_allocating() {
        let mut w = WireWriter::default();
        w.ok();
        w.len(1 << 60); // a string length in place of the library version
        let bytes = w.into_bytes();
        let mut r = WireReader::new(&bytes[..], 1 << 20);
        r.status().unwrap().unwrap();
        let e = r.file_info().unwrap_err();
        assert!(format!("{e}").contains("larger than any header"), "{e}");
    }

    #[test]
    fn requests_round_trip() {
        let path = Path::new("/tmp/a b/ü.vdb");
        let mut w = WireWriter::default();
        w.request(
            path,
            &Request::Load {
                names: vec!["density".into(), "sh_0".into()],
                kind: Kind::Any,
                regions: vec![Region::Bounds([-1, 2, 3], [4, 5, 6]), Region::Active],
            },
        );
        let bytes = w.into_bytes();
        let (p, r) = WireReader::new(&bytes[..], 1 << 20).request().unwrap();
        assert_eq!(p, path);
        let Request::Load { names, kind, regions } = r else { panic!("not a load") };
        assert_eq!(names, ["density", "sh_0"]);
        assert_eq!(kind, Kind::Any);
        assert_eq!(regions, [Region::Bounds([-1, 2, 3], [4, 5, 6]), Region::Active]);
    }
}
