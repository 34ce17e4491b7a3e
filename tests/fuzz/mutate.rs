//! The mutation engine for damaged `.vdb` files, shared by `tests/slow/fuzz.rs`
//! (a short run in the suite) and `benches/fuzz.rs` (a longer campaign).
//!
//! It knows enough of the OpenVDB file layout (header, metadata, grid
//! descriptors, the grid offsets, the compressed blocks' size prefixes) to
//! cut, delete, duplicate and swap whole chunks and to hit the size fields
//! with hostile values; everything else is seeded random damage. Every
//! mutant carries a description that names the base file, the operation and
//! the offsets, so a failure can be rebuilt from its description alone.
#![allow(dead_code)]

use std::fmt;

/// A deterministic RNG: the same seed gives the same mutants on every
/// machine. It is cumulus's SplitMix64, with helpers for picking.
#[derive(Clone, Debug)]
pub struct SplitMix64(cumulus::rng::SplitMix64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(cumulus::rng::SplitMix64::new(seed))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `0..n` (n > 0); the modulo bias is irrelevant here.
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "below(0)");
        (self.next_u64() % n as u64) as usize
    }

    /// Uniform in `lo..hi` (seconds, fractions).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.0.next_f64()
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// `k` distinct items of `items` in their original order (all when k ≥ len).
    pub fn sample<T: Clone>(&mut self, items: &[T], k: usize) -> Vec<T> {
        let mut idx: Vec<usize> = (0..items.len()).collect();
        for i in 0..idx.len() {
            let j = i + self.below(idx.len() - i);
            idx.swap(i, j);
        }
        idx.truncate(k);
        idx.sort_unstable();
        idx.into_iter().map(|i| items[i].clone()).collect()
    }
}

/// A labelled byte range of a file: `start..end`.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    pub start: usize,
    pub end: usize,
    pub what: String,
}

/// A little-endian integer field that holds a size, count or offset.
#[derive(Clone, Debug, PartialEq)]
pub struct SizeField {
    pub at: usize,
    /// 4 or 8 bytes.
    pub width: usize,
    pub what: String,
}

/// What the parser found in a file. Parsing stops quietly at the first thing
/// it does not understand: a partial layout still gives useful boundaries.
#[derive(Clone, Debug, Default)]
pub struct Layout {
    pub chunks: Vec<Chunk>,
    pub size_fields: Vec<SizeField>,
}

impl Layout {
    /// Every offset where a chunk starts or ends, without 0 and the length.
    pub fn boundaries(&self, len: usize) -> Vec<usize> {
        let mut b: Vec<usize> =
            self.chunks.iter().flat_map(|c| [c.start, c.end]).filter(|&o| o > 0 && o < len).collect();
        b.sort_unstable();
        b.dedup();
        b
    }

    /// The chunk names that contain `offset`, innermost (shortest) first.
    pub fn describe(&self, offset: usize) -> String {
        let mut inside: Vec<&Chunk> =
            self.chunks.iter().filter(|c| c.start <= offset && offset < c.end).collect();
        inside.sort_by_key(|c| c.end - c.start);
        match inside.first() {
            Some(c) if c.start == offset => format!("start of {}", c.what),
            Some(c) => format!("in {}", c.what),
            None => "past the last chunk".to_string(),
        }
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
    layout: Layout,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.at.checked_add(n)?;
        let s = self.bytes.get(self.at..end)?;
        self.at = end;
        Some(s)
    }

    fn u32(&mut self, what: &str, size_like: bool) -> Option<u32> {
        let at = self.at;
        let v = u32::from_le_bytes(self.take(4)?.try_into().unwrap());
        if size_like {
            self.layout.size_fields.push(SizeField { at, width: 4, what: what.to_string() });
        }
        Some(v)
    }

    fn u64(&mut self, what: &str) -> Option<u64> {
        let at = self.at;
        let v = u64::from_le_bytes(self.take(8)?.try_into().unwrap());
        self.layout.size_fields.push(SizeField { at, width: 8, what: what.to_string() });
        Some(v)
    }

    /// OpenVDB's string: a u32 length and the bytes.
    fn string(&mut self, what: &str) -> Option<String> {
        let n = self.u32(&format!("length of {what}"), true)? as usize;
        Some(String::from_utf8_lossy(self.take(n)?).into_owned())
    }

    fn chunk(&mut self, start: usize, what: String) {
        self.layout.chunks.push(Chunk { start, end: self.at, what });
    }

    /// A MetaMap: an i32 count, then (name, type name, u32 size + value) entries.
    fn metamap(&mut self, owner: &str) -> Option<()> {
        let start = self.at;
        let count = self.u32(&format!("{owner} metadata count"), true)?;
        if count > 10_000 {
            return None;
        }
        for _ in 0..count {
            let entry = self.at;
            let name = self.string(&format!("{owner} metadata name"))?;
            let _type_name = self.string(&format!("{owner} metadata '{name}' type"))?;
            let n = self.u32(&format!("{owner} metadata '{name}' size"), true)? as usize;
            self.take(n)?;
            self.chunk(entry, format!("{owner} metadata '{name}'"));
        }
        self.chunk(start, format!("{owner} metadata"));
        Some(())
    }
}

/// Parses the layout of an OpenVDB file (format 222+, as OpenVDB 10 writes).
pub fn parse_layout(bytes: &[u8]) -> Layout {
    let mut c = Cursor { bytes, at: 0, layout: Layout::default() };
    let _ = parse_into(&mut c);
    let mut layout = c.layout;
    find_blocks(bytes, &mut layout);
    layout.chunks.sort_by_key(|c| (c.start, std::cmp::Reverse(c.end)));
    layout.size_fields.sort_by_key(|f| f.at);
    layout.size_fields.dedup_by_key(|f| f.at);
    layout
}

fn parse_into(c: &mut Cursor) -> Option<()> {
    let start = c.at;
    c.take(8)?;
    c.chunk(start, "magic".into());
    let start = c.at;
    c.u32("file version", false)?;
    c.chunk(start, "file version".into());
    let start = c.at;
    c.take(8)?;
    c.chunk(start, "library version".into());
    let start = c.at;
    c.take(1)?;
    c.chunk(start, "has-grid-offsets flag".into());
    let start = c.at;
    c.take(36)?;
    c.chunk(start, "UUID".into());
    c.metamap("file")?;
    let start = c.at;
    let grids = c.u32("grid count", true)?;
    c.chunk(start, "grid count".into());
    if grids > 1000 {
        return None;
    }
    for g in 0..grids {
        let desc = c.at;
        let name = c.string(&format!("grid {g} name"))?;
        let label = format!("grid {g} '{name}'");
        c.string(&format!("{label} type"))?;
        c.string(&format!("{label} parent name"))?;
        c.chunk(desc, format!("{label} descriptor names"));
        let offsets = c.at;
        let grid_pos = c.u64(&format!("{label} grid offset"))? as usize;
        let block_pos = c.u64(&format!("{label} block offset"))? as usize;
        let end_pos = c.u64(&format!("{label} end offset"))? as usize;
        c.chunk(offsets, format!("{label} offsets"));
        if !(c.at <= grid_pos && grid_pos <= block_pos && block_pos <= end_pos && end_pos <= c.bytes.len()) {
            return None;
        }
        c.layout.chunks.push(Chunk { start: desc, end: end_pos, what: format!("{label} (all)") });
        c.layout.chunks.push(Chunk { start: grid_pos, end: end_pos, what: format!("{label} data") });
        c.at = grid_pos;
        let start = c.at;
        c.u32(&format!("{label} compression flags"), false)?;
        c.chunk(start, format!("{label} compression flags"));
        c.metamap(&label)?;
        c.layout.chunks.push(Chunk {
            start: c.at,
            end: block_pos,
            what: format!("{label} transform and topology"),
        });
        c.layout.chunks.push(Chunk { start: block_pos, end: end_pos, what: format!("{label} leaf buffers") });
        c.at = end_pos;
    }
    Some(())
}

/// Compressed blocks (Blosc or ZIP) are written as an i64 byte count and the
/// bytes. Finds them heuristically in the grids' data: an i64 whose value is
/// a plausible length that fits before the end of the file. Values of a
/// float grid rarely look like that (their high bytes are not zero), so
/// false positives are few, and a false positive is still a fine place to cut.
fn find_blocks(bytes: &[u8], layout: &mut Layout) {
    let data_start = layout
        .chunks
        .iter()
        .filter(|c| c.what.ends_with(" data"))
        .map(|c| c.start)
        .min()
        .unwrap_or(bytes.len());
    let mut o = data_start;
    let mut found = 0;
    while o + 8 <= bytes.len() {
        let v = u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
        if v >= 16 && v <= (bytes.len() - o - 8) as u64 {
            let end = o + 8 + v as usize;
            layout.size_fields.push(SizeField { at: o, width: 8, what: format!("block size at {o}") });
            layout.chunks.push(Chunk { start: o, end, what: format!("block at {o} ({v} bytes)") });
            // A Blosc block starts with its own header: version, flags,
            // typesize, then u32 nbytes, blocksize and cbytes.
            if v >= 16 && bytes[o + 8] == 2 {
                for (k, name) in [(4, "nbytes"), (8, "blocksize"), (12, "cbytes")] {
                    layout.size_fields.push(SizeField {
                        at: o + 8 + k,
                        width: 4,
                        what: format!("Blosc {name} of block at {o}"),
                    });
                }
            }
            found += 1;
            if found > 2000 {
                break;
            }
            o = end;
        } else {
            o += 1;
        }
    }
}

/// One damaged file and how it was made.
#[derive(Clone)]
pub struct Mutant {
    /// Short kind (`truncate`, `delete`, ...), for the tables.
    pub kind: &'static str,
    /// Enough to rebuild it: base file, operation, offsets, chunk names.
    pub description: String,
    pub bytes: Vec<u8>,
}

impl fmt::Debug for Mutant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({} bytes)", self.description, self.bytes.len())
    }
}

/// A file to mutate: a short name (used in descriptions) and its bytes.
#[derive(Clone)]
pub struct Base {
    pub name: String,
    pub bytes: Vec<u8>,
}

/// The hostile values written into size-like fields.
pub const LARGE_VALUES: [(u64, &str); 7] = [
    (0x7fff_ffff, "0x7fffffff"),
    (0xffff_ffff, "0xffffffff"),
    (0x8000_0000, "0x80000000"),
    (1 << 40, "2^40"),
    (u64::MAX, "-1 (all ones)"),
    (1 << 62, "2^62"),
    (0, "0"),
];

/// How many mutants of each kind to draw per base file.
#[derive(Clone, Copy, Debug)]
pub struct Budget {
    pub truncate: usize,
    pub delete: usize,
    pub duplicate: usize,
    pub swap: usize,
    pub splice: usize,
    pub byte_flip: usize,
    pub bit_flip: usize,
    pub size_field: usize,
    pub zero: usize,
}

impl Budget {
    pub fn uniform(n: usize) -> Self {
        Budget {
            truncate: n,
            delete: n,
            duplicate: n,
            swap: n,
            splice: n,
            byte_flip: n,
            bit_flip: n,
            size_field: n,
            zero: n,
        }
    }
}

/// Every kind of mutant for `base`, drawn with `rng` up to `budget`;
/// `others` are the files to splice with.
pub fn mutants(base: &Base, others: &[Base], budget: &Budget, rng: &mut SplitMix64) -> Vec<Mutant> {
    let bytes = &base.bytes;
    let len = bytes.len();
    let layout = parse_layout(bytes);
    let name = &base.name;
    let mut out = Vec::new();

    // Truncation at chunk boundaries (and one byte either side, where a
    // reader that checks only whole fields goes wrong), plus random offsets
    // inside the header, where the fields are small and dense.
    let mut cuts: Vec<usize> =
        layout.boundaries(len).into_iter().flat_map(|b| [b - 1, b, b + 1]).filter(|&b| b < len).collect();
    let header_end = layout.chunks.iter().find(|c| c.what == "grid count").map(|c| c.end).unwrap_or(64);
    for _ in 0..8 {
        cuts.push(rng.below(header_end.max(1)));
    }
    cuts.sort_unstable();
    cuts.dedup();
    for cut in rng.sample(&cuts, budget.truncate) {
        out.push(Mutant {
            kind: "truncate",
            description: format!("{name}: truncated to {cut} of {len} bytes ({})", layout.describe(cut)),
            bytes: bytes[..cut].to_vec(),
        });
    }

    let chunks: Vec<&Chunk> = layout.chunks.iter().filter(|c| c.end > c.start && c.end <= len).collect();
    for c in rng.sample(&chunks, budget.delete) {
        let mut b = bytes[..c.start].to_vec();
        b.extend_from_slice(&bytes[c.end..]);
        out.push(Mutant {
            kind: "delete",
            description: format!("{name}: deleted {} ({}..{})", c.what, c.start, c.end),
            bytes: b,
        });
    }
    for c in rng.sample(&chunks, budget.duplicate) {
        let mut b = bytes[..c.end].to_vec();
        b.extend_from_slice(&bytes[c.start..]);
        out.push(Mutant {
            kind: "duplicate",
            description: format!("{name}: duplicated {} ({}..{})", c.what, c.start, c.end),
            bytes: b,
        });
    }

    // Swaps of two non-overlapping chunks, the earlier one first.
    let mut pairs = Vec::new();
    for (i, a) in chunks.iter().enumerate() {
        for b in &chunks[i + 1..] {
            if a.end <= b.start {
                pairs.push((*a, *b));
            }
        }
    }
    for (a, b) in rng.sample(&pairs, budget.swap) {
        let mut v = bytes[..a.start].to_vec();
        v.extend_from_slice(&bytes[b.start..b.end]);
        v.extend_from_slice(&bytes[a.end..b.start]);
        v.extend_from_slice(&bytes[a.start..a.end]);
        v.extend_from_slice(&bytes[b.end..]);
        out.push(Mutant {
            kind: "swap",
            description: format!(
                "{name}: swapped {} ({}..{}) with {} ({}..{})",
                a.what, a.start, a.end, b.what, b.start, b.end
            ),
            bytes: v,
        });
    }

    // Splices: this file up to one of its boundaries, then another file from
    // one of its boundaries (the header of one, the grids of the other).
    let mut splices = Vec::new();
    for other in others.iter().filter(|o| o.name != base.name) {
        let theirs = parse_layout(&other.bytes).boundaries(other.bytes.len());
        let ours = layout.boundaries(len);
        if theirs.is_empty() || ours.is_empty() {
            continue;
        }
        for _ in 0..budget.splice {
            splices.push((other, *rng.pick(&ours), *rng.pick(&theirs)));
        }
    }
    for (other, here, there) in rng.sample(&splices, budget.splice) {
        let mut v = bytes[..here].to_vec();
        v.extend_from_slice(&other.bytes[there..]);
        out.push(Mutant {
            kind: "splice",
            description: format!(
                "{name}: first {here} bytes ({}), then {} from byte {there}",
                layout.describe(here),
                other.name
            ),
            bytes: v,
        });
    }

    for _ in 0..budget.byte_flip {
        let at = rng.below(len);
        let n = 1 + rng.below(4).min(len - at - 1);
        let mask = 1 + rng.below(255) as u8;
        let mut v = bytes.clone();
        for b in &mut v[at..at + n] {
            *b ^= mask;
        }
        out.push(Mutant {
            kind: "byte-flip",
            description: format!("{name}: {n} byte(s) at {at} XOR 0x{mask:02x} ({})", layout.describe(at)),
            bytes: v,
        });
    }
    for _ in 0..budget.bit_flip {
        let at = rng.below(len);
        let bit = rng.below(8);
        let mut v = bytes.clone();
        v[at] ^= 1 << bit;
        out.push(Mutant {
            kind: "bit-flip",
            description: format!("{name}: bit {bit} of byte {at} flipped ({})", layout.describe(at)),
            bytes: v,
        });
    }

    let mut field_cases = Vec::new();
    for f in &layout.size_fields {
        for (value, label) in LARGE_VALUES {
            if f.width == 4 && value > u32::MAX as u64 {
                continue;
            }
            field_cases.push((f.clone(), value, label));
        }
    }
    for (f, value, label) in rng.sample(&field_cases, budget.size_field) {
        let mut v = bytes.clone();
        v[f.at..f.at + f.width].copy_from_slice(&value.to_le_bytes()[..f.width]);
        out.push(Mutant {
            kind: "size-field",
            description: format!("{name}: {} ({} bytes at {}) set to {label}", f.what, f.width, f.at),
            bytes: v,
        });
    }

    for i in 0..budget.zero {
        // Alternate zeroing a whole chunk with a random run of bytes, and
        // 0x00 with 0xff (all-ones is the other classic garbage).
        let fill = if i % 3 == 2 { 0xff } else { 0x00 };
        let (start, end, what) = if i % 2 == 0 && !chunks.is_empty() {
            let c = rng.pick(&chunks);
            (c.start, c.end, c.what.clone())
        } else {
            let s = rng.below(len);
            let e = (s + 1 + rng.below(256)).min(len);
            (s, e, layout.describe(s))
        };
        let mut v = bytes.clone();
        v[start..end].fill(fill);
        out.push(Mutant {
            kind: "fill",
            description: format!("{name}: bytes {start}..{end} set to 0x{fill:02x} ({what})"),
            bytes: v,
        });
    }
    // A mutant equal to its base tests nothing.
    out.retain(|m| m.bytes != *bytes);
    out
}

/// One edit, written out by hand: how a failure the random campaign found
/// is replayed as a fixed case (the descriptions hold these numbers).
#[derive(Clone, Debug)]
pub enum Edit {
    Truncate(usize),
    Delete {
        start: usize,
        end: usize,
    },
    Duplicate {
        start: usize,
        end: usize,
    },
    /// This file up to `here`, then `other` from `there`.
    Splice {
        here: usize,
        other: &'static str,
        there: usize,
    },
    Xor {
        at: usize,
        n: usize,
        mask: u8,
    },
    SetField {
        at: usize,
        width: usize,
        value: u64,
    },
    Fill {
        start: usize,
        end: usize,
        byte: u8,
    },
}

impl Edit {
    /// The mutant of `base` (`bases` for splices); None where the edit does
    /// not fit the file (the base files changed shape).
    pub fn apply(&self, base: &Base, bases: &[Base], why: &str) -> Option<Mutant> {
        let b = &base.bytes;
        let bytes = match *self {
            Edit::Truncate(at) => b.get(..at)?.to_vec(),
            Edit::Delete { start, end } => [b.get(..start)?, b.get(end..)?].concat(),
            Edit::Duplicate { start, end } => [b.get(..end)?, b.get(start..)?].concat(),
            Edit::Splice { here, other, there } => {
                let o = bases.iter().find(|x| x.name == other)?;
                [b.get(..here)?, o.bytes.get(there..)?].concat()
            }
            Edit::Xor { at, n, mask } => {
                let mut v = b.clone();
                v.get_mut(at..at + n)?.iter_mut().for_each(|x| *x ^= mask);
                v
            }
            Edit::SetField { at, width, value } => {
                let mut v = b.clone();
                v.get_mut(at..at + width)?.copy_from_slice(&value.to_le_bytes()[..width]);
                v
            }
            Edit::Fill { start, end, byte } => {
                let mut v = b.clone();
                v.get_mut(start..end)?.fill(byte);
                v
            }
        };
        let at = match *self {
            Edit::Truncate(at) | Edit::Xor { at, .. } | Edit::SetField { at, .. } => at,
            Edit::Delete { start, .. } | Edit::Duplicate { start, .. } | Edit::Fill { start, .. } => start,
            Edit::Splice { here, .. } => here,
        };
        // Masks and fill bytes in hex, as the random mutants print them.
        let edit = match *self {
            Edit::Xor { at, n, mask } => format!("Xor {{ at: {at}, n: {n}, mask: 0x{mask:02x} }}"),
            Edit::Fill { start, end, byte } => {
                format!("Fill {{ start: {start}, end: {end}, byte: 0x{byte:02x} }}")
            }
            _ => format!("{self:?}"),
        };
        Some(Mutant {
            kind: "fixed",
            description: format!("{}: {edit} ({}; {why})", base.name, parse_layout(b).describe(at)),
            bytes,
        })
    }
}
