//! The frame of a `.vdb` file, checked against the file's length before any
//! worker reads it.
//!
//! OpenVDB 10's reader does not check that a stream holds the bytes its
//! lengths promise: read past the end, a stream just fails, and a truncated
//! file reads "successfully" as a different cloud (`docs/robustness.md`,
//! "Exact reads"). The format records, in each grid's descriptor, where the
//! grid's data starts, where its leaf buffers start and where it ends. This
//! module walks the header, the file's metadata and every descriptor with
//! plain bounds-checked reads and refuses a file whose lengths do not add
//! up: every string and metadata value inside the file, a typed value as
//! long as its type, each grid's data right after its descriptor, its end
//! where the next descriptor begins, and the last one where the file ends.
//! What the frame cannot tell (that OpenVDB's read of a grid consumes
//! exactly its bytes) the worker checks after reading (`cpp/vdb_bridge.cc`,
//! `ExactFile`).

use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use anyhow::{anyhow, bail, Result};

/// A grid's place in the file, from its descriptor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GridFrame {
    pub name: String,
    pub type_name: String,
    /// Where the grid's data (compression flags, metadata, transform) starts.
    pub grid_pos: u64,
    /// Where its leaf buffers start.
    pub block_pos: u64,
    /// One past its last byte.
    pub end_pos: u64,
}

/// The checked frame of a file.
#[derive(Clone, Debug)]
pub struct Layout {
    pub file_version: u32,
    /// False for files written to a stream (`io::Stream`): their descriptors
    /// hold no offsets, and the worker checks that the grids end where the file does.
    pub has_grid_offsets: bool,
    pub grids: Vec<GridFrame>,
}

/// Formats OpenVDB 10 reads: `io/Archive.cc` changes layout at these versions.
pub const FIRST_FILE_VERSION: u32 = 213;
pub const LAST_FILE_VERSION: u32 = 224;
const GRID_INSTANCING: u32 = 216;
const BOOST_UUID: u32 = 218;
const SELECTIVE_COMPRESSION: u32 = 220;
const NODE_MASK_COMPRESSION: u32 = 222;

/// Longest name kept for messages; longer names are skipped, not read.
const MAX_KEPT_NAME: u64 = 4096;

/// OPENVDB_MAGIC (0x56444220) as the little-endian int64 that starts every file.
const VDB_MAGIC: [u8; 8] = [0x20, 0x42, 0x44, 0x56, 0, 0, 0, 0];

/// Checks the frame of the `.vdb` file at `path` (already known to be a
/// regular file). Errors say what is short or out of place, and where.
pub fn check(path: &Path) -> Result<Layout> {
    let file = std::fs::File::open(path).map_err(|e| anyhow!("cannot read: {e}"))?;
    let len = file.metadata().map_err(|e| anyhow!("cannot read: {e}"))?.len();
    check_stream(BufReader::with_capacity(64 << 10, file), len)
}

/// [`check`] on any seekable stream of `len` bytes.
pub fn check_stream(stream: impl Read + Seek, len: u64) -> Result<Layout> {
    let mut r = Reader { stream, at: 0, len };
    let magic = r.bytes(8, "the magic number")?;
    if magic != VDB_MAGIC {
        bail!("not a VDB file (it does not start with OpenVDB's magic number)");
    }
    let file_version = r.u32("the file format version")?;
    if !(FIRST_FILE_VERSION..=LAST_FILE_VERSION).contains(&file_version) {
        bail!(
            "unsupported VDB file format version {file_version} (OpenVDB 10 reads {FIRST_FILE_VERSION} to {LAST_FILE_VERSION}): damaged or from a newer OpenVDB"
        );
    }
    r.skip(8, "the library version")?;
    let has_grid_offsets = r.bytes(1, "the grid-offsets flag")?[0] != 0;
    if (SELECTIVE_COMPRESSION..NODE_MASK_COMPRESSION).contains(&file_version) {
        r.skip(1, "the compression flag")?;
    }
    // The UUID: 36 characters of text from format 218 on, 16 bytes before.
    r.skip(if file_version >= BOOST_UUID { 36 } else { 16 }, "the file's UUID")?;
    r.metadata("the file's metadata", len)?;

    let count = r.u32("the grid count")? as u64;
    // A descriptor holds at least three string lengths and three offsets.
    let smallest = 4 * 3 + if has_grid_offsets { 24 } else { 0 };
    if count > (len - r.at) / smallest {
        bail!(
            "truncated or damaged file: it claims {} grids, but its {} remaining bytes hold at most {}",
            big(count),
            r.len - r.at,
            (len - r.at) / smallest
        );
    }
    let mut grids: Vec<GridFrame> = Vec::new();
    for i in 0..count {
        let which = |name: &str| format!("grid {} of {count}{}", i + 1, quoted(name));
        let name = r.string(&format!("the name of grid {} of {count}", i + 1))?;
        let type_name = r.string(&format!("the type of {}", which(&name)))?;
        if file_version >= GRID_INSTANCING {
            r.string(&format!("the instance parent of {}", which(&name)))?;
        }
        let what = which(&name);
        let grid_pos = r.u64(&format!("the offsets of {what}"))?;
        let block_pos = r.u64(&format!("the offsets of {what}"))?;
        let end_pos = r.u64(&format!("the offsets of {what}"))?;
        if !has_grid_offsets {
            // Streamed files: the grid follows its descriptor; its length is
            // known only once it has been read.
            grids.push(GridFrame { name, type_name, grid_pos: r.at, block_pos: r.at, end_pos: r.at });
            break;
        }
        if grid_pos != r.at {
            bail!(
                "damaged file: the descriptor of {what} ends at byte {} but says the grid's data starts at byte {}",
                r.at,
                big(grid_pos)
            );
        }
        if end_pos > len {
            bail!(
                "truncated file: {what} ends at byte {} by its descriptor, but the file has only {len} bytes",
                big(end_pos)
            );
        }
        if !(grid_pos <= block_pos && block_pos <= end_pos) {
            bail!(
                "damaged file: the offsets of {what} are out of order (data at byte {grid_pos}, leaf buffers at {}, end at {end_pos})",
                big(block_pos)
            );
        }
        r.seek(grid_pos)?;
        if file_version >= NODE_MASK_COMPRESSION {
            r.skip_within(4, block_pos, &format!("the compression flags of {what}"))?;
        }
        r.metadata(&format!("the metadata of {what}"), block_pos)?;
        r.seek(end_pos)?;
        grids.push(GridFrame { name, type_name, grid_pos, block_pos, end_pos });
    }
    if has_grid_offsets && r.at != len {
        bail!(
            "damaged file: its last grid ends at byte {} but the file goes on to byte {len} (bytes appended, or a grid count too small)",
            r.at
        );
    }
    Ok(Layout { file_version, has_grid_offsets, grids })
}

/// `" 'name'"`, or nothing for an empty name; a damaged file's name can
/// hold any bytes, so control characters show as U+FFFD.
fn quoted(name: &str) -> String {
    if name.is_empty() {
        String::new()
    } else {
        let shown: String = name.chars().map(|c| if c.is_control() { '\u{fffd}' } else { c }).collect();
        format!(" '{}'", crate::messages::cut(&shown, 80))
    }
}

/// A number that came from a damaged file, readable: large ones in
/// scientific notation.
fn big(v: u64) -> String {
    crate::messages::number(v as f64)
}

/// Bounds-checked little-endian reads that never allocate more than a name.
struct Reader<R> {
    stream: R,
    at: u64,
    len: u64,
}

impl<R: Read + Seek> Reader<R> {
    fn short(&self, n: u64, what: &str) -> anyhow::Error {
        anyhow!(
            "truncated file: {what} needs {} bytes at byte {}, but the file ends at byte {}",
            big(n),
            self.at,
            self.len
        )
    }

    fn bytes(&mut self, n: u64, what: &str) -> Result<Vec<u8>> {
        if n > self.len - self.at {
            return Err(self.short(n, what));
        }
        let mut buf = vec![0; n as usize];
        self.stream.read_exact(&mut buf).map_err(|e| anyhow!("cannot read {what}: {e}"))?;
        self.at += n;
        Ok(buf)
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<()> {
        if n > self.len - self.at {
            return Err(self.short(n, what));
        }
        self.seek(self.at + n)
    }

    /// Skips `n` bytes that must end by `limit` (the file's end, or a grid's leaf buffers).
    fn skip_within(&mut self, n: u64, limit: u64, what: &str) -> Result<()> {
        if n > limit.saturating_sub(self.at) {
            bail!(
                "{}: {what} ({} bytes at byte {}) runs past {}",
                self.kind(limit),
                big(n),
                self.at,
                self.place(limit)
            );
        }
        self.skip(n, what)
    }

    /// What running past `limit` means: a cut file at its end, else damage.
    fn kind(&self, limit: u64) -> &'static str {
        if limit == self.len {
            "truncated or damaged file"
        } else {
            "damaged file"
        }
    }

    fn place(&self, limit: u64) -> String {
        if limit == self.len {
            format!("the end of the file (byte {limit})")
        } else {
            format!("byte {limit}, where its descriptor puts the grid's leaf buffers")
        }
    }

    fn seek(&mut self, to: u64) -> Result<()> {
        self.stream.seek(SeekFrom::Start(to)).map_err(|e| anyhow!("cannot seek to byte {to}: {e}"))?;
        self.at = to;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.bytes(4, what)?.try_into().expect("4 bytes")))
    }

    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.bytes(8, what)?.try_into().expect("8 bytes")))
    }

    /// OpenVDB's string: a u32 length and the bytes (kept when short, for messages).
    fn string(&mut self, what: &str) -> Result<String> {
        let n = self.u32(&format!("the length of {what}"))? as u64;
        if n > self.len - self.at {
            bail!(
                "truncated or damaged file: {what} is {} bytes long by its length field, more than the {} bytes left in the file",
                big(n),
                self.len - self.at
            );
        }
        if n > MAX_KEPT_NAME {
            self.skip(n, what)?;
            return Ok(format!("({n}-byte name)"));
        }
        Ok(String::from_utf8_lossy(&self.bytes(n, what)?).into_owned())
    }

    /// A MetaMap: a count, then (name, type name, u32 size, value) entries,
    /// all before `limit`; a typed value as long as its type.
    fn metadata(&mut self, owner: &str, limit: u64) -> Result<()> {
        let count = self.u32(&format!("the entry count of {owner}"))? as u64;
        // Each entry holds at least two string lengths and a size.
        if count > limit.saturating_sub(self.at) / 12 {
            bail!(
                "{}: {owner} claims {} entries, more than the {} bytes before {} can hold",
                self.kind(limit),
                big(count),
                limit.saturating_sub(self.at),
                self.place(limit)
            );
        }
        for i in 0..count {
            let name = self.string(&format!("entry {} of {owner}", i + 1))?;
            let entry = format!("{owner}, entry{}", quoted(&name));
            let type_name = self.string(&format!("the type of {entry}"))?;
            let size = self.u32(&format!("the size of {entry}"))? as u64;
            if let Some(expected) = fixed_size(&type_name) {
                if size != expected {
                    bail!(
                        "damaged file: {entry} is of type {type_name} ({expected} bytes) but its size field says {}",
                        big(size)
                    );
                }
            }
            self.skip_within(size, limit, &format!("the value of {entry}"))?;
        }
        Ok(())
    }
}

/// The stored size of OpenVDB's fixed-size metadata types
/// (`TypedMetadata<T>::readValue` reads `sizeof(T)` whatever the size field says).
fn fixed_size(type_name: &str) -> Option<u64> {
    Some(match type_name {
        "bool" => 1,
        "int32" | "float" => 4,
        "int64" | "double" | "vec2i" | "vec2s" => 8,
        "vec3i" | "vec3s" => 12,
        "vec2d" | "vec4i" | "vec4s" => 16,
        "vec3d" => 24,
        "vec4d" => 32,
        "mat4s" => 64,
        "mat4d" => 128,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file with one grid and nothing in it but its frame, in the layout
    /// OpenVDB 10 writes.
    fn tiny_file(meta_size: u32) -> Vec<u8> {
        let mut b = VDB_MAGIC.to_vec();
        b.extend(224u32.to_le_bytes());
        b.extend([10u32, 0].iter().flat_map(|v| v.to_le_bytes()));
        b.push(1);
        b.extend(b"0123456789abcdef0123456789abcdef0123");
        // File metadata: one int32 entry.
        b.extend(1u32.to_le_bytes());
        for s in ["creator", "int32"] {
            b.extend((s.len() as u32).to_le_bytes());
            b.extend(s.as_bytes());
        }
        b.extend(meta_size.to_le_bytes());
        b.extend(vec![7u8; meta_size as usize]);
        b.extend(1u32.to_le_bytes());
        for s in ["density", "Tree_float_5_4_3", ""] {
            b.extend((s.len() as u32).to_le_bytes());
            b.extend(s.as_bytes());
        }
        let grid_pos = b.len() as u64 + 24;
        let body = 4 + 4 + 10; // compression flags, empty metadata, ten "tree" bytes
        b.extend(grid_pos.to_le_bytes());
        b.extend((grid_pos + 8).to_le_bytes());
        b.extend((grid_pos + body).to_le_bytes());
        b.extend([0u8; 4]);
        b.extend(0u32.to_le_bytes());
        b.extend([1u8; 10]);
        b
    }

    fn check_bytes(b: &[u8]) -> Result<Layout> {
        check_stream(std::io::Cursor::new(b), b.len() as u64)
    }

    #[test]
    fn a_whole_frame_passes_and_every_truncation_and_extension_is_refused() {
        let b = tiny_file(4);
        let layout = check_bytes(&b).unwrap();
        assert_eq!(layout.grids.len(), 1);
        assert_eq!(layout.grids[0].name, "density");
        assert_eq!(layout.grids[0].end_pos, b.len() as u64);
        for cut in 0..b.len() {
            let e = check_bytes(&b[..cut]).unwrap_err().to_string();
            assert!(e.contains("truncated") || e.contains("not a VDB"), "cut at {cut}: {e}");
        }
        let mut longer = b.clone();
        longer.push(0);
        assert!(check_bytes(&longer).unwrap_err().to_string().contains("goes on to byte"));
    }

    #[test]
    fn a_typed_value_whose_size_field_disagrees_with_its_type_is_refused() {
        let e = check_bytes(&tiny_file(5)).unwrap_err().to_string();
        assert!(e.contains("entry 'creator'") && e.contains("int32 (4 bytes)"), "{e}");
    }

    #[test]
    fn hostile_counts_are_refused_before_they_are_used() {
        let b = tiny_file(4);
        // The grid count sits right after the file metadata.
        let at = 8 + 4 + 8 + 1 + 36 + 4 + (4 + 7) + (4 + 5) + 4 + 4;
        let mut v = b.clone();
        v[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = check_bytes(&v).unwrap_err().to_string();
        assert!(e.contains("claims 4.29e9 grids"), "{e}");
        let mut v = b;
        let meta_count = 8 + 4 + 8 + 1 + 36;
        v[meta_count..meta_count + 4].copy_from_slice(&0x7fff_ffffu32.to_le_bytes());
        let e = check_bytes(&v).unwrap_err().to_string();
        assert!(e.contains("the file's metadata claims 2.15e9 entries"), "{e}");
    }
}
