//! NumPy `.npy` files (format: numpy/lib/format.py, "NEP 1").
//!
//! Written as version 1.0, `<f4`, C order, shape `(nx, ny, nz)` for scalars
//! and `(nx, ny, nz, 3)` for vectors, so that `np.load(p)[i, j, k]` is voxel
//! (i, j, k). Read from versions 1.0, 2.0 and 3.0, `<f4` or `<f8` (narrowed
//! to `f32`), C or Fortran order. Voxel size and origin are not part of the
//! format: [`read_npy`] takes them.

use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

use anyhow::{anyhow, bail, ensure, Context, Result};

use super::dense::{components, new_grid, read_floats, values, values_mut, write_f32le, LeFloat, CHUNK};
use crate::grid::GridData;
use crate::output::write_atomically;

const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// Values per slab when transposing between our x-fastest layout and C order.
const SLAB_VALUES: usize = 1 << 20;
/// Cells along k per transposition tile: a cache line of `f32`.
const TILE: usize = 16;

/// Writes `grid` to `path` as a C-order `<f4` array indexed `[i, j, k]` (vectors `[i, j, k, c]`).
pub fn write_npy(path: &Path, grid: &GridData) -> Result<()> {
    let dims = grid.dims();
    let comp = components(grid);
    let mut shape = dims.to_vec();
    if comp == 3 {
        shape.push(3);
    }
    write_atomically(path, |tmp| {
        let mut file = File::create(tmp)?;
        file.write_all(&header(&shape))?;
        let plane = dims[1] * dims[2] * comp;
        let rows = slab_rows(dims, comp);
        let mut slab = vec![0.0; rows * plane];
        for i0 in (0..dims[0]).step_by(rows) {
            let slab = &mut slab[..rows.min(dims[0] - i0) * plane];
            gather_slab(values(grid), dims, comp, i0, slab);
            write_f32le(&mut file, slab)?;
        }
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// Reads the grid in `path`, whose voxel (0, 0, 0) is centred at `origin`.
///
/// A 3-dimensional array is a scalar grid, a 4-dimensional one whose last
/// axis has length 3 a vector grid.
pub fn read_npy(path: &Path, voxel_size: f64, origin: [f64; 3]) -> Result<GridData> {
    read(path, voxel_size, origin).with_context(|| format!("reading {}", path.display()))
}

fn read(path: &Path, voxel_size: f64, origin: [f64; 3]) -> Result<GridData> {
    let mut file = File::open(path).map_err(|e| anyhow!("cannot open: {e}"))?;
    let file_len = file.metadata()?.len();
    let (header, data_start) = read_header(&mut file, file_len)?;
    let (dims, comp) = match header.shape[..] {
        [nx, ny, nz] => ([nx, ny, nz], 1),
        [nx, ny, nz, 3] => ([nx, ny, nz], 3),
        _ => bail!(
            "array of shape {} is not a grid: cumulus reads shape (nx, ny, nz) for a scalar grid and (nx, ny, nz, 3) for a vector grid",
            py_shape(&header.shape)
        ),
    };
    // The declared size is checked against the file before anything is allocated for it.
    let needed = header.shape.iter().fold(header.dtype.size() as u128, |n, &d| n.saturating_mul(d as u128));
    let present = (file_len - data_start) as u128;
    ensure!(
        needed <= present,
        "truncated data: shape {} of {} needs {needed} bytes but the file has {present} after its header",
        py_shape(&header.shape),
        header.descr
    );
    // Only beside a zero dimension, which new_grid refuses, can one exceed usize here.
    let dims = dims.map(|d| usize::try_from(d).unwrap_or(usize::MAX));
    let mut grid = new_grid(dims, comp, voxel_size, origin)?;
    let out = values_mut(&mut grid);
    match (header.fortran_order, comp) {
        // Fortran order of (nx, ny, nz) is our x-fastest layout.
        (true, 1) => read_floats(&mut file, header.dtype, out)?,
        // Fortran order of (nx, ny, nz, 3): the x, y and z planes one after the other.
        (true, _) => {
            let cells = out.len() / 3;
            let mut buf = vec![0.0; CHUNK.min(cells)];
            for c in 0..3 {
                for start in (0..cells).step_by(buf.len()) {
                    let chunk = &mut buf[..CHUNK.min(cells - start)];
                    read_floats(&mut file, header.dtype, chunk)?;
                    for (n, &v) in chunk.iter().enumerate() {
                        out[(start + n) * 3 + c] = v;
                    }
                }
            }
        }
        (false, _) => {
            let plane = dims[1] * dims[2] * comp;
            let rows = slab_rows(dims, comp);
            let mut slab = vec![0.0; rows * plane];
            for i0 in (0..dims[0]).step_by(rows) {
                let slab = &mut slab[..rows.min(dims[0] - i0) * plane];
                read_floats(&mut file, header.dtype, slab)?;
                scatter_slab(slab, dims, comp, i0, out);
            }
        }
    }
    Ok(grid)
}

/// The version 1.0 header for a C-order `<f4` array of `shape`.
fn header(shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}), }}", dims.join(", "));
    // The spec pads with spaces and a final '\n' so that the data starts on a 64-byte boundary.
    let total = (MAGIC.len() + 4 + dict.len() + 1).next_multiple_of(64);
    dict.extend(std::iter::repeat_n(' ', total - MAGIC.len() - 4 - dict.len() - 1));
    dict.push('\n');
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// x-rows per slab: at least [`TILE`], so that the x-fastest side of a tile
/// is whole cache lines too, and about [`SLAB_VALUES`] in all.
fn slab_rows(dims: [usize; 3], comp: usize) -> usize {
    (SLAB_VALUES / (dims[1] * dims[2] * comp)).max(TILE).min(dims[0])
}

/// Copies x-rows `i0..` of the x-fastest `src` into `slab` in C order
/// (i, j, k, component), as many rows as `slab` holds.
fn gather_slab(src: &[f32], dims: [usize; 3], comp: usize, i0: usize, slab: &mut [f32]) {
    // A constant component count makes each cell copy a move, not a memcpy call.
    match comp {
        1 => gather::<1>(src.as_chunks().0, dims, i0, slab.as_chunks_mut().0),
        _ => gather::<3>(src.as_chunks().0, dims, i0, slab.as_chunks_mut().0),
    }
}

fn gather<const C: usize>(src: &[[f32; C]], [nx, ny, nz]: [usize; 3], i0: usize, slab: &mut [[f32; C]]) {
    let rows = slab.len() / (ny * nz);
    // Tiles of TILE k by `rows` i use whole cache lines on both sides (2x faster than runs along x).
    for j in 0..ny {
        for k0 in (0..nz).step_by(TILE) {
            for ii in 0..rows {
                let out = &mut slab[(ii * ny + j) * nz + k0..][..TILE.min(nz - k0)];
                for (dk, cell) in out.iter_mut().enumerate() {
                    *cell = src[i0 + ii + nx * (j + ny * (k0 + dk))];
                }
            }
        }
    }
}

/// The inverse of [`gather_slab`].
fn scatter_slab(slab: &[f32], dims: [usize; 3], comp: usize, i0: usize, dst: &mut [f32]) {
    match comp {
        1 => scatter::<1>(slab.as_chunks().0, dims, i0, dst.as_chunks_mut().0),
        _ => scatter::<3>(slab.as_chunks().0, dims, i0, dst.as_chunks_mut().0),
    }
}

fn scatter<const C: usize>(slab: &[[f32; C]], [nx, ny, nz]: [usize; 3], i0: usize, dst: &mut [[f32; C]]) {
    let rows = slab.len() / (ny * nz);
    // Unlike gather, runs along x measured faster than tiles here (2x on 256^3).
    for j in 0..ny {
        for k in 0..nz {
            let run = &mut dst[i0 + nx * (j + ny * k)..][..rows];
            for (ii, cell) in run.iter_mut().enumerate() {
                *cell = slab[(ii * ny + j) * nz + k];
            }
        }
    }
}

#[derive(Debug, PartialEq)]
struct Header {
    descr: String,
    dtype: LeFloat,
    fortran_order: bool,
    shape: Vec<u64>,
}

/// Reads the magic, version and header dict; returns the header and the data offset.
fn read_header(file: &mut File, file_len: u64) -> Result<(Header, u64)> {
    ensure!(file_len >= 10, "not a .npy file: it is only {file_len} bytes long");
    let mut start = [0u8; 8];
    file.read_exact(&mut start)?;
    ensure!(
        &start[..6] == MAGIC,
        "not a .npy file: it starts with \"{}\" instead of \"\\x93NUMPY\"",
        start[..6].escape_ascii()
    );
    let (major, minor) = (start[6], start[7]);
    let len_size = match major {
        1 => 2,
        2 | 3 => 4,
        _ => bail!("unsupported .npy format version {major}.{minor} (cumulus reads 1.0, 2.0 and 3.0)"),
    };
    let mut len = [0u8; 4];
    file.read_exact(&mut len[..len_size])?;
    let header_len = u32::from_le_bytes(len) as u64;
    let data_start = 8 + len_size as u64 + header_len;
    ensure!(
        data_start <= file_len,
        "truncated header: it claims {header_len} bytes but the file has {file_len} bytes in all"
    );
    let mut raw = vec![0u8; header_len as usize];
    file.read_exact(&mut raw)?;
    // Versions 1 and 2 store the header in latin-1, version 3 in UTF-8.
    let text = if major == 3 {
        String::from_utf8(raw).map_err(|_| anyhow!("the version 3.0 header is not valid UTF-8"))?
    } else {
        raw.iter().map(|&b| b as char).collect()
    };
    Ok((parse_header(&text)?, data_start))
}

fn parse_header(text: &str) -> Result<Header> {
    let dict = Cursor { text, pos: 0 }.dict()?;
    let field = |key: &str| {
        dict.iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
            .ok_or_else(|| anyhow!("malformed .npy header {}: no '{key}' entry", shorten(text)))
    };
    let descr = match field("descr")? {
        Lit::Str(s) => s.clone(),
        Lit::Seq(_) => bail!("structured dtypes are not supported (cumulus reads '<f4' and '<f8')"),
        other => bail!("malformed .npy header {}: 'descr' is {other:?}", shorten(text)),
    };
    let dtype = match descr.as_str() {
        "<f4" => LeFloat::F32,
        "<f8" => LeFloat::F64,
        ">f4" | ">f8" => {
            bail!("big-endian data ('{descr}') is not supported: save it as little-endian, e.g. arr.astype('<f4')")
        }
        _ => bail!("dtype '{descr}' is not supported (cumulus reads '<f4' and '<f8'; convert with arr.astype('<f4'))"),
    };
    let fortran_order = match field("fortran_order")? {
        Lit::Bool(b) => *b,
        other => bail!("malformed .npy header {}: 'fortran_order' is {other:?}", shorten(text)),
    };
    let shape = match field("shape")? {
        Lit::Seq(items) => items
            .iter()
            .map(|d| match d {
                Lit::Int(n) => Ok(*n),
                other => Err(anyhow!("malformed .npy header {}: shape entry {other:?}", shorten(text))),
            })
            .collect::<Result<Vec<u64>>>()?,
        other => bail!("malformed .npy header {}: 'shape' is {other:?}", shorten(text)),
    };
    Ok(Header { descr, dtype, fortran_order, shape })
}

fn py_shape(shape: &[u64]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

fn shorten(text: &str) -> String {
    let text = text.trim_end();
    match text.char_indices().nth(120) {
        Some((at, _)) => format!("{:?}...", &text[..at]),
        None => format!("{text:?}"),
    }
}

/// The Python literals a header dict holds (tuples and lists are both `Seq`).
#[derive(Debug, PartialEq)]
enum Lit {
    Str(String),
    Int(u64),
    Bool(bool),
    None,
    Seq(Vec<Lit>),
}

/// A hand-written reader for the header dict, a Python literal such as
/// `{'descr': '<f4', 'fortran_order': False, 'shape': (4, 5, 6), }`.
struct Cursor<'a> {
    text: &'a str,
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn dict(mut self) -> Result<Vec<(String, Lit)>> {
        self.expect('{')?;
        let mut entries = Vec::new();
        while !self.eat('}') {
            let key = match self.value()? {
                Lit::Str(k) => k,
                other => return Err(self.error(&format!("key {other:?} is not a string"))),
            };
            self.expect(':')?;
            entries.push((key, self.value()?));
            if !self.eat(',') {
                self.expect('}')?;
                break;
            }
        }
        if self.peek().is_some() {
            return Err(self.error("unexpected text after the dict"));
        }
        Ok(entries)
    }

    fn value(&mut self) -> Result<Lit> {
        match self.peek() {
            Some(q @ ('\'' | '"')) => {
                self.pos += 1;
                let mut s = String::new();
                loop {
                    match self.next_char() {
                        None => return Err(self.error("unterminated string")),
                        Some('\\') => s.extend(self.next_char()),
                        Some(c) if c == q => return Ok(Lit::Str(s)),
                        Some(c) => s.push(c),
                    }
                }
            }
            Some(open @ ('(' | '[')) => {
                self.pos += 1;
                let close = if open == '(' { ')' } else { ']' };
                let mut items = Vec::new();
                while !self.eat(close) {
                    items.push(self.value()?);
                    if !self.eat(',') {
                        self.expect(close)?;
                        break;
                    }
                }
                Ok(Lit::Seq(items))
            }
            Some(c) if c.is_ascii_digit() => {
                let digits = self.take_while(|c| c.is_ascii_digit());
                let n = digits.parse().map_err(|_| self.error(&format!("number {digits} is too large")))?;
                // Python 2 wrote long integers with a suffix: (4L, 5L, 6L).
                let _ = self.eat_raw('L') || self.eat_raw('l');
                Ok(Lit::Int(n))
            }
            Some(c) if c.is_alphabetic() => match self.take_while(|c| c.is_alphanumeric() || c == '_') {
                "True" => Ok(Lit::Bool(true)),
                "False" => Ok(Lit::Bool(false)),
                "None" => Ok(Lit::None),
                word => Err(self.error(&format!("unexpected word '{word}'"))),
            },
            Some(c) => Err(self.error(&format!("unexpected '{c}'"))),
            None => Err(self.error("unexpected end")),
        }
    }

    /// The next character after any whitespace, not consumed.
    fn peek(&mut self) -> Option<char> {
        self.take_while(char::is_whitespace);
        self.text[self.pos..].chars().next()
    }

    fn next_char(&mut self) -> Option<char> {
        let c = self.text[self.pos..].chars().next()?;
        self.pos += c.len_utf8();
        Some(c)
    }

    fn take_while(&mut self, pred: impl Fn(char) -> bool) -> &'a str {
        let start = self.pos;
        let rest = &self.text[start..];
        self.pos += rest.find(|c| !pred(c)).unwrap_or(rest.len());
        &self.text[start..self.pos]
    }

    fn eat_raw(&mut self, c: char) -> bool {
        let hit = self.text[self.pos..].starts_with(c);
        if hit {
            self.pos += c.len_utf8();
        }
        hit
    }

    fn eat(&mut self, c: char) -> bool {
        self.peek();
        self.eat_raw(c)
    }

    fn expect(&mut self, c: char) -> Result<()> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(self.error(&format!("expected '{c}'")))
        }
    }

    fn error(&self, what: &str) -> anyhow::Error {
        anyhow!("malformed .npy header {}: {what} at character {}", shorten(self.text), self.pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Grid;

    fn scalar(dims: [usize; 3]) -> GridData {
        let mut g = Grid::new(dims, 0.25, [1.0, -2.0, 3.5]).unwrap();
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            g.data_mut()[n] = (i + 10 * j + 100 * k) as f32;
        }
        GridData::Scalar(g)
    }

    fn vector(dims: [usize; 3]) -> GridData {
        let mut g = Grid::new(dims, 0.5, [0.0, 1.0, 2.0]).unwrap();
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            let v = (i + 10 * j + 100 * k) as f32;
            g.data_mut()[n] = [v, v + 1000.0, v + 2000.0];
        }
        GridData::Vector(g)
    }

    /// A .npy file from its parts, header padded as numpy pads it.
    fn npy_file(version: u8, dict: &str, data: &[u8]) -> Vec<u8> {
        let len_size = if version == 1 { 2 } else { 4 };
        let mut header = dict.to_string();
        while !(8 + len_size + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut out = MAGIC.to_vec();
        out.extend([version, 0]);
        out.extend(&(header.len() as u32).to_le_bytes()[..len_size]);
        out.extend(header.as_bytes());
        out.extend(data);
        out
    }

    fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    fn read_err(path: &Path) -> String {
        let err = read_npy(path, 1.0, [0.0; 3]).unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains(&path.display().to_string()), "error does not name the file: {msg}");
        msg
    }

    #[test]
    fn scalar_and_vector_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        // 300x64x64 spans several slabs, the last one partial.
        for grid in [scalar([5, 3, 4]), scalar([300, 64, 64]), vector([4, 1, 3]), vector([300, 64, 64])] {
            let path = dir.path().join("g.npy");
            write_npy(&path, &grid).unwrap();
            assert_eq!(read_npy(&path, grid.voxel_size(), grid.origin()).unwrap(), grid);
        }
    }

    #[test]
    fn writes_c_order_with_an_aligned_version_1_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.npy");
        write_npy(&path, &scalar([2, 3, 4])).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
        assert!(header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4), }"));
        assert!(header.ends_with(" \n"));
        let data: Vec<f32> = bytes[10 + header_len..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(data.len(), 24);
        // C order: k fastest, i slowest.
        assert_eq!(&data[..5], &[0.0, 100.0, 200.0, 300.0, 10.0]);
        assert_eq!(data[12], 1.0);

        write_npy(&path, &vector([1, 1, 2])).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(String::from_utf8_lossy(&bytes).contains("'shape': (1, 1, 2, 3), }"));
    }

    #[test]
    fn reads_fortran_order_f8_and_versions_2_and_3() {
        let dir = tempfile::tempdir().unwrap();
        let expected = scalar([3, 2, 2]);
        let GridData::Scalar(g) = &expected else { unreachable!() };
        let f4: Vec<u8> = g.data().iter().flat_map(|v| v.to_le_bytes()).collect();
        let f8: Vec<u8> = g.data().iter().flat_map(|&v| (v as f64).to_le_bytes()).collect();
        for (version, descr, data) in [(1, "<f4", &f4), (2, "<f8", &f8), (3, "<f4", &f4)] {
            let dict = format!("{{'descr': '{descr}', 'fortran_order': True, 'shape': (3, 2, 2), }}");
            let path = write_file(dir.path(), "f.npy", &npy_file(version, &dict, data));
            assert_eq!(
                read_npy(&path, 0.25, [1.0, -2.0, 3.5]).unwrap(),
                expected,
                "version {version} {descr}"
            );
        }

        let expected = vector([2, 3, 1]);
        let GridData::Vector(g) = &expected else { unreachable!() };
        let planes: Vec<u8> =
            (0..3).flat_map(|c| g.data().iter().flat_map(move |v| v[c].to_le_bytes())).collect();
        let dict = "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3, 1, 3), }";
        let path = write_file(dir.path(), "v.npy", &npy_file(1, dict, &planes));
        assert_eq!(read_npy(&path, 0.5, [0.0, 1.0, 2.0]).unwrap(), expected);
    }

    #[test]
    fn parses_header_variants() {
        let h = parse_header("{\"shape\":(4L,5L,6L),\"fortran_order\":True,\"descr\":\"<f8\"}  \n").unwrap();
        assert_eq!(
            h,
            Header { descr: "<f8".into(), dtype: LeFloat::F64, fortran_order: true, shape: vec![4, 5, 6] }
        );
        let h = parse_header("{ 'descr' : '<f4' , 'fortran_order' : False , 'shape' : ( 1 , 2 , 3 , 3 ) , }")
            .unwrap();
        assert_eq!(h.shape, vec![1, 2, 3, 3]);
        assert!(!h.fortran_order);
    }

    #[test]
    fn malformed_headers_are_errors() {
        for (text, expect) in [
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 5, 6), ", "unexpected end"),
            ("{'descr': '<f4, 'fortran_order': False}", "expected '}' at character 17"),
            ("{'descr' '<f4', 'fortran_order': False, 'shape': (4, 5, 6)}", "expected ':'"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 5, 6)} x", "unexpected text"),
            ("{'descr': '<f4', 'fortran_order': Maybe, 'shape': (4, 5, 6)}", "unexpected word 'Maybe'"),
            ("{'descr': '<f4', 'shape': (4, 5, 6)}", "no 'fortran_order' entry"),
            ("{'descr': '<f4', 'fortran_order': 0, 'shape': (4, 5, 6)}", "'fortran_order' is Int(0)"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (4, -5, 6)}", "unexpected '-'"),
            ("{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,)}", "too large"),
            ("{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (2,)}", "structured"),
            ("", "expected '{'"),
        ] {
            let err = parse_header(text).unwrap_err().to_string();
            assert!(err.contains(expect), "{text:?}: {err}");
        }
    }

    #[test]
    fn unreadable_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let f4 = vec![0u8; 4 * 24];
        let dict = |descr: &str, shape: &str| {
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}")
        };
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            ("magic.npy", b"\x93NUMPX\x01\x00\x10\x00{}".to_vec(), "not a .npy file"),
            ("short.npy", b"\x93NUM".to_vec(), "only 4 bytes"),
            ("version.npy", npy_file(4, &dict("<f4", "(2, 3, 4)"), &f4), "version 4.0"),
            ("2d.npy", npy_file(1, &dict("<f4", "(4, 6)"), &f4), "shape (4, 6) is not a grid"),
            ("4d.npy", npy_file(1, &dict("<f4", "(2, 3, 2, 2)"), &f4), "shape (2, 3, 2, 2) is not a grid"),
            ("big_endian.npy", npy_file(1, &dict(">f4", "(2, 3, 4)"), &f4), "big-endian"),
            ("int.npy", npy_file(1, &dict("<i4", "(2, 3, 4)"), &f4), "dtype '<i4' is not supported"),
            (
                "truncated.npy",
                npy_file(1, &dict("<f4", "(2, 3, 5)"), &f4),
                "needs 120 bytes but the file has 96",
            ),
            ("f8_truncated.npy", npy_file(1, &dict("<f8", "(2, 3, 4)"), &f4), "needs 192 bytes"),
            // 10^12 cells: refused from the file length, nothing allocated.
            ("huge.npy", npy_file(1, &dict("<f4", "(10000, 10000, 10000)"), &f4), "truncated data"),
            (
                "overflow.npy",
                npy_file(
                    1,
                    &dict("<f4", "(18446744073709551615, 18446744073709551615, 18446744073709551615, 3)"),
                    &f4,
                ),
                "truncated data",
            ),
            ("zero.npy", npy_file(1, &dict("<f4", "(2, 0, 4)"), &[]), "at least 1"),
            ("header.npy", npy_file(1, "{'descr': '<f4'", &[]), "malformed .npy header"),
            ("no_header.npy", b"\x93NUMPY\x01\x00\xff\x00{".to_vec(), "truncated header"),
            (
                "utf8.npy",
                npy_file(3, "{'descr': '?'}", &[])
                    .iter()
                    .map(|&b| if b == b'?' { 0xff } else { b })
                    .collect(),
                "not valid UTF-8",
            ),
        ];
        for (name, bytes, expect) in cases {
            let msg = read_err(&write_file(dir.path(), name, &bytes));
            assert!(msg.contains(expect), "{name}: {msg}");
        }
        let msg = read_err(&dir.path().join("missing.npy"));
        assert!(msg.contains("cannot open"), "{msg}");
    }

    #[test]
    fn write_into_a_missing_folder_names_the_file() {
        let path = Path::new("/nonexistent-cumulus-dir/g.npy");
        let msg = format!("{:#}", write_npy(path, &scalar([1, 1, 1])).unwrap_err());
        assert!(msg.contains("g.npy"), "{msg}");
    }
}
