//! The ground under the lattice: a height and a surface normal per column,
//! from a height-map image or a glTF mesh, and how strongly each column
//! heats in the sun.

use std::path::Path;

use anyhow::{anyhow, bail, ensure, Context, Result};
use glam::{DMat4, DVec3};
use image::{DynamicImage, ImageBuffer, Pixel};

/// Ground height and slope per lattice column.
#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    /// nx, ny of the lattice.
    pub dims: [usize; 2],
    /// World z of the ground at each column centre, x-fastest.
    pub heights: Vec<f32>,
    /// Unit upward surface normal per column.
    pub normals: Vec<[f32; 3]>,
}

impl Terrain {
    /// A height-map image stretched over the lattice's x-y footprint (the
    /// cells' extent, `origin − h/2` to `origin + h·(n − ½)`, so the world
    /// x-y of `origin` does not matter), grey `g` in 0..1 giving the world
    /// height `base + scale·g`, sampled bilinearly at each column centre
    /// (clamped at the image border).
    ///
    /// Orientation: the image's top row is the +y (north) edge and its
    /// column 0 the −x (west) edge, as the map looks when viewed from above
    /// with +x to the right. An image of nx × ny pixels puts one pixel centre
    /// on each column centre, so heights there are the pixels exactly.
    ///
    /// Grey is the luma of grey images (8 or 16 bit, alpha ignored) and the
    /// red channel of RGB/RGBA ones; PNG is the only format read.
    pub fn from_height_map(
        path: &Path,
        dims: [usize; 2],
        voxel_size: f64,
        origin: [f64; 3],
        base: f64,
        scale: f64,
    ) -> Result<Terrain> {
        height_map(path, dims, voxel_size, origin, base, scale)
            .with_context(|| format!("terrain height map {}", path.display()))
    }

    /// A glTF 2.0 mesh (`.gltf` with embedded or external buffers, or
    /// `.glb`) in world units: every mesh of the default scene (else the
    /// first) with its node transforms applied; triangles, strips and fans
    /// count, points and lines do not.
    ///
    /// Axes: glTF's Y-up points map to cumulus's Z-up world as Blender's
    /// importer maps them ([`crate::gltf`]), so a terrain exported from
    /// Blender comes back where it was.
    ///
    /// The height of a column is that of the highest triangle a vertical
    /// line through its centre meets (overhangs and roofs win over the
    /// ground below). Columns no triangle covers (outside the mesh's
    /// footprint, or in its holes) get the lowest vertex height of the mesh,
    /// so the ground never rises out of nothing at the mesh's rim.
    pub fn from_gltf(path: &Path, dims: [usize; 2], voxel_size: f64, origin: [f64; 3]) -> Result<Terrain> {
        mesh(path, dims, voxel_size, origin).with_context(|| format!("terrain mesh {}", path.display()))
    }

    /// The scene's `[terrain]` under its lattice, or None without one.
    pub fn for_scene(scene: &crate::scene::Scene) -> Result<Option<Terrain>> {
        let Some(t) = &scene.terrain else { return Ok(None) };
        let l = &scene.lattice;
        let dims = [l.size[0], l.size[1]];
        Terrain::load(&scene.resolve(&t.path), dims, l.voxel_size, l.origin, t.base, t.scale).map(Some)
    }

    /// By extension (any case): `.png` is a height map (with `base` and
    /// `scale`), `.gltf` and `.glb` a mesh (which ignores them).
    pub fn load(
        path: &Path,
        dims: [usize; 2],
        voxel_size: f64,
        origin: [f64; 3],
        base: f64,
        scale: f64,
    ) -> Result<Terrain> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Terrain::from_height_map(path, dims, voxel_size, origin, base, scale),
            Some("gltf" | "glb") => Terrain::from_gltf(path, dims, voxel_size, origin),
            _ => bail!("terrain {}: unsupported file type (expected .png, .gltf or .glb)", path.display()),
        }
    }

    /// Relative heating per column, mean 1 over the lattice: sun-facing and
    /// higher ground heats more. Each column gets
    /// `max(0, n·s) · max(0, 1 + elevation_gain·(h − h_min)/(h_max − h_min))`
    /// (the elevation term is 1 on level terrain), divided by the mean.
    /// Flat ground with the sun anywhere above the horizon is therefore all 1.
    ///
    /// `sun` points towards the sun and need not be unit length. With the
    /// sun at or below the horizon (night), or when no column faces it at
    /// all, every weight is 1: no place is preferred. Non-finite input gives
    /// the same.
    pub fn heating_weights(&self, sun: [f64; 3], elevation_gain: f64) -> Vec<f32> {
        let n = self.heights.len();
        let len = sun.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(len.is_finite() && sun[2] > 0.0) {
            return vec![1.0; n];
        }
        let s = sun.map(|c| c / len);
        let lo = self.heights.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
        let hi = self.heights.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
        let w: Vec<f64> = self
            .heights
            .iter()
            .zip(&self.normals)
            .map(|(&h, nrm)| {
                let facing = (0..3).map(|a| nrm[a] as f64 * s[a]).sum::<f64>().max(0.0);
                let rise = if hi > lo { (h as f64 - lo) / (hi - lo) } else { 0.0 };
                facing * (1.0 + elevation_gain * rise).max(0.0)
            })
            .collect();
        let mean = w.iter().sum::<f64>() / n as f64;
        if !(mean.is_finite() && mean > 0.0) {
            return vec![1.0; n];
        }
        w.iter().map(|w| (w / mean) as f32).collect()
    }

    /// Normals from the heights, refusing non-finite ones.
    fn from_heights(heights: Vec<f32>, c: &Columns) -> Result<Terrain> {
        let nx = c.dims[0];
        if let Some(n) = heights.iter().position(|h| !h.is_finite()) {
            bail!("the ground height at column ({}, {}) is not finite ({})", n % nx, n / nx, heights[n]);
        }
        let normals = normals(&heights, c.dims, c.h);
        Ok(Terrain { dims: c.dims, heights, normals })
    }
}

/// Where the column centres are: `origin + h·(i, j)`.
struct Columns {
    dims: [usize; 2],
    h: f64,
    origin: [f64; 2],
}

impl Columns {
    fn new(dims: [usize; 2], voxel_size: f64, origin: [f64; 3]) -> Result<Columns> {
        ensure!(dims[0] > 0 && dims[1] > 0, "the lattice has no columns (size {} x {})", dims[0], dims[1]);
        let n = dims[0].checked_mul(dims[1]).ok_or_else(|| anyhow!("lattice size {dims:?} overflows"))?;
        crate::grid::check_allocation(n as u128 * 16, &format!("the terrain of {dims:?} columns"))?;
        ensure!(
            voxel_size.is_finite() && voxel_size > 0.0,
            "voxel size must be a positive finite number, got {voxel_size}"
        );
        ensure!(origin.iter().all(|o| o.is_finite()), "lattice origin must be finite, got {origin:?}");
        Ok(Columns { dims, h: voxel_size, origin: [origin[0], origin[1]] })
    }
}

/// A clear message for a missing file or a folder, before a decoder's.
fn check_file(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|e| anyhow!("cannot open: {e}"))?;
    ensure!(!meta.is_dir(), "is a folder, not a file");
    Ok(())
}

fn height_map(
    path: &Path,
    dims: [usize; 2],
    voxel_size: f64,
    origin: [f64; 3],
    base: f64,
    scale: f64,
) -> Result<Terrain> {
    let c = Columns::new(dims, voxel_size, origin)?;
    ensure!(base.is_finite() && scale.is_finite(), "base ({base}) and scale ({scale}) must be finite");
    check_file(path)?;
    let img = image::ImageReader::open(path)
        .map_err(|e| anyhow!("cannot open: {e}"))?
        .with_guessed_format()
        .map_err(|e| anyhow!("cannot read: {e}"))?
        .decode()
        .context("cannot decode the image (PNG, 8 or 16 bit, is what cumulus reads)")?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let grey = grey(&img);
    let [nx, ny] = dims;
    let heights = (0..nx * ny)
        .map(|n| {
            let (i, j) = ((n % nx) as f64, (n / nx) as f64);
            // Continuous pixel coordinates (integers at pixel centres), rows from the top.
            let u = (i + 0.5) * w as f64 / nx as f64 - 0.5;
            let v = h as f64 - 0.5 - (j + 0.5) * h as f64 / ny as f64;
            (base + scale * bilinear(&grey, [w, h], u, v)) as f32
        })
        .collect();
    Terrain::from_heights(heights, &c)
}

/// Grey 0..1 per pixel, row-major from the top row.
fn grey(img: &DynamicImage) -> Vec<f32> {
    fn first<P: Pixel>(b: &ImageBuffer<P, Vec<P::Subpixel>>, max: f32) -> Vec<f32>
    where
        P::Subpixel: Into<f32>,
    {
        b.pixels().map(|p| p.channels()[0].into() / max).collect()
    }
    match img {
        DynamicImage::ImageLuma8(b) => first(b, 255.0),
        DynamicImage::ImageLumaA8(b) => first(b, 255.0),
        DynamicImage::ImageRgb8(b) => first(b, 255.0),
        DynamicImage::ImageRgba8(b) => first(b, 255.0),
        DynamicImage::ImageLuma16(b) => first(b, 65535.0),
        DynamicImage::ImageLumaA16(b) => first(b, 65535.0),
        DynamicImage::ImageRgb16(b) => first(b, 65535.0),
        DynamicImage::ImageRgba16(b) => first(b, 65535.0),
        other => other.to_rgba32f().pixels().map(|p| p[0]).collect(),
    }
}

/// Bilinear at continuous pixel coordinates, clamped to the image; written
/// `a·(1 − t) + b·t` so that it returns a pixel exactly at its centre.
fn bilinear(g: &[f32], [w, h]: [usize; 2], u: f64, v: f64) -> f64 {
    let axis = |x: f64, n: usize| {
        let x = x.clamp(0.0, (n - 1) as f64);
        let lo = (x.floor() as usize).min(n.saturating_sub(2));
        (lo, (lo + 1).min(n - 1), x - lo as f64)
    };
    let ((x0, x1, tx), (y0, y1, ty)) = (axis(u, w), axis(v, h));
    let at = |x: usize, y: usize| g[x + w * y] as f64;
    let row = |y: usize| at(x0, y) * (1.0 - tx) + at(x1, y) * tx;
    row(y0) * (1.0 - ty) + row(y1) * ty
}

/// Central differences inside, one-sided at the edges; a lattice one column
/// wide has no slope along that axis.
fn normals(heights: &[f32], [nx, ny]: [usize; 2], h: f64) -> Vec<[f32; 3]> {
    let at = |i: usize, j: usize| heights[i + nx * j] as f64;
    let slope = |lo: usize, hi: usize, f: &dyn Fn(usize) -> f64| {
        if hi > lo {
            (f(hi) - f(lo)) / ((hi - lo) as f64 * h)
        } else {
            0.0
        }
    };
    (0..nx * ny)
        .map(|n| {
            let (i, j) = (n % nx, n / nx);
            let dx = slope(i.saturating_sub(1), (i + 1).min(nx - 1), &|x| at(x, j));
            let dy = slope(j.saturating_sub(1), (j + 1).min(ny - 1), &|y| at(i, y));
            let len = (dx * dx + dy * dy + 1.0).sqrt();
            [(-dx / len) as f32, (-dy / len) as f32, (1.0 / len) as f32]
        })
        .collect()
}

/// A triangle's corners in world space.
type Triangle = [[f64; 3]; 3];

fn mesh(path: &Path, dims: [usize; 2], voxel_size: f64, origin: [f64; 3]) -> Result<Terrain> {
    let c = Columns::new(dims, voxel_size, origin)?;
    let gltf::Gltf { document, blob } = crate::gltf::open(path)?;
    let buffers = gltf::import_buffers(&document, path.parent(), blob).context("cannot load its buffers")?;
    let Some(scene) = crate::gltf::default_scene(&document) else {
        bail!("has no scene, so nothing places its meshes")
    };
    let mut tris = Vec::new();
    crate::gltf::walk(scene, |node, m| triangles(node, m, &buffers, &mut tris))?;
    ensure!(!tris.is_empty(), "has no triangles");
    ensure!(tris.iter().flatten().flatten().all(|x| x.is_finite()), "a vertex is not finite");
    let lowest = tris.iter().flatten().map(|p| p[2]).fold(f64::INFINITY, f64::min);

    let [nx, ny] = dims;
    let mut top = vec![f64::NEG_INFINITY; nx * ny];
    for t in &tris {
        // Corners in column units, where column (i, j) sits at (i, j).
        let q = t.map(|p| [(p[0] - c.origin[0]) / c.h, (p[1] - c.origin[1]) / c.h, p[2]]);
        let Some((i0, i1)) = span(q.map(|p| p[0]), nx) else { continue };
        let Some((j0, j1)) = span(q.map(|p| p[1]), ny) else { continue };
        for j in j0..=j1 {
            for i in i0..=i1 {
                if let Some(z) = hit(&q, i as f64, j as f64) {
                    let n = i + nx * j;
                    top[n] = top[n].max(z);
                }
            }
        }
    }
    let heights = top.iter().map(|&z| if z == f64::NEG_INFINITY { lowest } else { z } as f32).collect();
    Terrain::from_heights(heights, &c)
}

/// Collects a node's triangles in cumulus world space; `m` is the node's
/// world transform (glTF space).
fn triangles(
    node: &gltf::Node,
    m: &DMat4,
    buffers: &[gltf::buffer::Data],
    out: &mut Vec<Triangle>,
) -> Result<()> {
    if let Some(mesh) = node.mesh() {
        for prim in mesh.primitives() {
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(positions) = reader.read_positions() else { continue };
            let pos: Vec<[f64; 3]> = positions
                .map(|p| crate::gltf::z_up(m.transform_point3(DVec3::from(p.map(f64::from)))).to_array())
                .collect();
            let idx: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..pos.len() as u32).collect(),
            };
            let corner = |k: u32| {
                pos.get(k as usize)
                    .copied()
                    .ok_or_else(|| anyhow!("mesh {} refers to vertex {k} of {}", mesh.index(), pos.len()))
            };
            let tri =
                |a: u32, b: u32, c: u32| -> Result<Triangle> { Ok([corner(a)?, corner(b)?, corner(c)?]) };
            // Winding does not matter to a vertical ray, so strips and fans need no reordering.
            match prim.mode() {
                gltf::mesh::Mode::Triangles => {
                    for t in idx.chunks_exact(3) {
                        out.push(tri(t[0], t[1], t[2])?);
                    }
                }
                gltf::mesh::Mode::TriangleStrip => {
                    for t in idx.windows(3) {
                        out.push(tri(t[0], t[1], t[2])?);
                    }
                }
                gltf::mesh::Mode::TriangleFan => {
                    for k in 2..idx.len() {
                        out.push(tri(idx[0], idx[k - 1], idx[k])?);
                    }
                }
                _ => {}
            }
        }
    }
    Ok(())
}

/// Tolerance in column units: a column centre on a shared edge is hit by
/// both triangles rather than falling through the seam.
const EDGE: f64 = 1e-9;

/// The columns `0..n` whose centres lie within the coordinates' range.
fn span(x: [f64; 3], n: usize) -> Option<(usize, usize)> {
    let lo = (x[0].min(x[1]).min(x[2]) - EDGE).ceil().max(0.0);
    let hi = (x[0].max(x[1]).max(x[2]) + EDGE).floor().min((n - 1) as f64);
    (lo <= hi).then_some((lo as usize, hi as usize))
}

/// Height where the vertical line through (x, y) meets the triangle, if it does.
fn hit(t: &Triangle, x: f64, y: f64) -> Option<f64> {
    let [a, b, c] = t;
    let (bx, by, cx, cy) = (b[0] - a[0], b[1] - a[1], c[0] - a[0], c[1] - a[1]);
    let det = bx * cy - by * cx;
    // Seen edge-on from above: the neighbouring triangles carry the height.
    if det.abs() < 1e-12 {
        return None;
    }
    let (px, py) = (x - a[0], y - a[1]);
    let u = (px * cy - py * cx) / det;
    let v = (bx * py - by * px) / det;
    (u >= -EDGE && v >= -EDGE && u + v <= 1.0 + EDGE).then(|| a[2] + u * (b[2] - a[2]) + v * (c[2] - a[2]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Luma, Rgb};
    use serde_json::json;

    fn close(a: f32, b: f64, tol: f64) -> bool {
        (a as f64 - b).abs() <= tol
    }

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / l)
    }

    fn flat(dims: [usize; 2], z: f32) -> Terrain {
        let c = Columns::new(dims, 1.0, [0.0; 3]).unwrap();
        Terrain::from_heights(vec![z; dims[0] * dims[1]], &c).unwrap()
    }

    /// Heights `f(i, j)` on a lattice of unit voxels.
    fn shaped(dims: [usize; 2], f: impl Fn(f64, f64) -> f64) -> Terrain {
        let c = Columns::new(dims, 1.0, [0.0; 3]).unwrap();
        let h = (0..dims[0] * dims[1]).map(|n| f((n % dims[0]) as f64, (n / dims[0]) as f64) as f32);
        Terrain::from_heights(h.collect(), &c).unwrap()
    }

    fn mean(w: &[f32]) -> f64 {
        w.iter().map(|&x| x as f64).sum::<f64>() / w.len() as f64
    }

    #[test]
    fn a_ramp_image_gives_heights_linear_in_x_and_normals_tilted_downhill() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ramp.png");
        // 16 bit, grey c/15 at column c: exact in u16 since 15 divides 65535.
        ImageBuffer::from_fn(16, 3, |x, _| Luma([x as u16 * 4369])).save(&path).unwrap();
        let (nx, ny, h, base, scale) = (8, 4, 10.0, 100.0, 30.0);
        let t = Terrain::from_height_map(&path, [nx, ny], h, [-5.0, 7.0, 0.0], base, scale).unwrap();
        assert_eq!(t.dims, [nx, ny]);
        // Two pixels per column: column i's centre is pixel coordinate 2i + 0.5.
        let rise = scale * 2.0 / 15.0 / h;
        let n = unit([-rise, 0.0, 1.0]);
        for j in 0..ny {
            for i in 0..nx {
                let k = i + nx * j;
                let want = base + scale * (2.0 * i as f64 + 0.5) / 15.0;
                assert!(close(t.heights[k], want, 1e-4), "({i}, {j}): {} vs {want}", t.heights[k]);
                assert!((0..3).all(|a| close(t.normals[k][a], n[a], 1e-6)), "{:?} vs {n:?}", t.normals[k]);
            }
        }
        assert!(t.normals[0][0] < 0.0, "ground rising to +x leans its normal towards −x");
    }

    #[test]
    fn pixel_centres_are_sampled_exactly_top_row_north_red_channel() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.png");
        let (nx, ny) = (5usize, 3usize);
        let red = |x: u32, y: u32| (37 * x + 91 * y * y + 13) as u8;
        // Green and blue differ from red, so taking luminance would show.
        ImageBuffer::from_fn(nx as u32, ny as u32, |x, y| Rgb([red(x, y), 255 - red(x, y), 7]))
            .save(&path)
            .unwrap();
        let (base, scale) = (-20.0, 500.0);
        let t = Terrain::load(&path, [nx, ny], 2.0, [0.0; 3], base, scale).unwrap();
        for j in 0..ny {
            for i in 0..nx {
                let row = (ny - 1 - j) as u32;
                let g = red(i as u32, row) as f32 / 255.0;
                assert_eq!(t.heights[i + nx * j], (base + scale * g as f64) as f32, "column ({i}, {j})");
            }
        }
    }

    fn base64(bytes: &[u8]) -> String {
        const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut s = String::new();
        for c in bytes.chunks(3) {
            let n =
                (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
            for k in 0..4 {
                s.push(if k <= c.len() { ABC[(n >> (18 - 6 * k)) as usize & 63] as char } else { '=' });
            }
        }
        s
    }

    /// In glTF coordinates: the plane y = 0.1x + 0.3z over x, z in [−10, 10],
    /// and a level roof at y = 50 over x, z in [−2, 2]; 8 vertices then 12
    /// u16 indices. A NaN `poison` replaces the first coordinate.
    fn plane_and_roof(poison: bool) -> Vec<u8> {
        let plane = |x: f32, z: f32| [x, 0.1 * x + 0.3 * z, z];
        let mut v = vec![plane(-10.0, -10.0), plane(10.0, -10.0), plane(10.0, 10.0), plane(-10.0, 10.0)];
        v.extend([[-2.0, 50.0, -2.0], [2.0, 50.0, -2.0], [2.0, 50.0, 2.0], [-2.0, 50.0, 2.0]]);
        if poison {
            v[0][0] = f32::NAN;
        }
        let idx: [u16; 12] = [0, 1, 2, 0, 2, 3, 4, 5, 6, 4, 6, 7];
        let mut bin: Vec<u8> = v.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
        bin.extend(idx.iter().flat_map(|i| i.to_le_bytes()));
        bin
    }

    /// A parent node translated by (1, 2, 3) holding a child translated by
    /// (0, 0.5, 0) with the mesh; `uri` None means a GLB's own buffer.
    fn scene_json(bin_len: usize, uri: Option<String>) -> String {
        let mut buffer = json!({ "byteLength": bin_len });
        if let Some(uri) = uri {
            buffer["uri"] = json!(uri);
        }
        json!({
            "asset": { "version": "2.0" },
            "scene": 0,
            "scenes": [{ "nodes": [0] }],
            "nodes": [
                { "translation": [1.0, 2.0, 3.0], "children": [1] },
                { "translation": [0.0, 0.5, 0.0], "mesh": 0 }
            ],
            "meshes": [{ "primitives": [{ "attributes": { "POSITION": 0 }, "indices": 1 }] }],
            "buffers": [buffer],
            "bufferViews": [
                { "buffer": 0, "byteOffset": 0, "byteLength": 96, "target": 34962 },
                { "buffer": 0, "byteOffset": 96, "byteLength": 24, "target": 34963 }
            ],
            "accessors": [
                { "bufferView": 0, "componentType": 5126, "count": 8, "type": "VEC3",
                  "min": [-10.0, -4.0, -10.0], "max": [10.0, 50.0, 10.0] },
                { "bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR" }
            ]
        })
        .to_string()
    }

    fn write_gltf(path: &Path, poison: bool) {
        let bin = plane_and_roof(poison);
        let uri = format!("data:application/octet-stream;base64,{}", base64(&bin));
        std::fs::write(path, scene_json(bin.len(), Some(uri))).unwrap();
    }

    fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
        let pad = |mut b: Vec<u8>, with: u8| {
            b.resize(b.len().next_multiple_of(4), with);
            b
        };
        let (j, b) = (pad(json.as_bytes().to_vec(), b' '), pad(bin.to_vec(), 0));
        let mut out = b"glTF".to_vec();
        for n in [2, 12 + 8 + j.len() + 8 + b.len()] {
            out.extend((n as u32).to_le_bytes());
        }
        out.extend((j.len() as u32).to_le_bytes());
        out.extend(b"JSON");
        out.extend(j);
        out.extend((b.len() as u32).to_le_bytes());
        out.extend(b"BIN\0");
        out.extend(b);
        out
    }

    // Lattice: columns at x = −12, −10, ..., 14 and y = −12, ..., 8.
    const DIMS: [usize; 2] = [14, 11];
    const ORIGIN: [f64; 3] = [-12.0, -12.0, 0.0];

    /// The scene in world space: with (x, y, z)_gltf → (x, −z, y)_world and
    /// the translation (1, 2.5, 3), the plane is z = 1.5 + 0.1x − 0.3y over
    /// x in [−9, 11], y in [−13, 7]; the roof z = 52.5 over x in [−1, 3],
    /// y in [−5, −1]; the lowest vertex z = −1.5.
    fn expected(x: f64, y: f64) -> f64 {
        if (-1.0..=3.0).contains(&x) && (-5.0..=-1.0).contains(&y) {
            52.5
        } else if (-9.0..=11.0).contains(&x) && (-13.0..=7.0).contains(&y) {
            1.5 + 0.1 * x - 0.3 * y
        } else {
            -1.5
        }
    }

    fn check_scene(t: &Terrain) {
        let [nx, ny] = DIMS;
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (ORIGIN[0] + 2.0 * i as f64, ORIGIN[1] + 2.0 * j as f64);
                let got = t.heights[i + nx * j];
                assert!(close(got, expected(x, y), 1e-4), "column ({i}, {j}) at ({x}, {y}): {got}");
            }
        }
        // Well inside the plane, away from the roof: the plane's own normal.
        let n = unit([-0.1, 0.3, 1.0]);
        for (x, y) in [(-6.0, -10.0), (8.0, 4.0), (-6.0, 2.0)] {
            let k = ((x - ORIGIN[0]) / 2.0) as usize + nx * ((y - ORIGIN[1]) / 2.0) as usize;
            assert!((0..3).all(|a| close(t.normals[k][a], n[a], 1e-5)), "{:?} vs {n:?}", t.normals[k]);
        }
    }

    #[test]
    fn a_gltf_plane_with_node_transforms_lands_z_up_with_the_roof_on_top() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hills.gltf");
        write_gltf(&path, false);
        check_scene(&Terrain::from_gltf(&path, DIMS, 2.0, ORIGIN).unwrap());
    }

    #[test]
    fn a_glb_loads_by_extension_like_the_gltf() {
        let dir = tempfile::tempdir().unwrap();
        let bin = plane_and_roof(false);
        let path = dir.path().join("hills.GLB");
        std::fs::write(&path, glb(&scene_json(bin.len(), None), &bin)).unwrap();
        check_scene(&Terrain::load(&path, DIMS, 2.0, ORIGIN, 0.0, 1.0).unwrap());
    }

    #[test]
    fn flat_ground_heats_uniformly_under_any_sun_above_the_horizon() {
        let t = flat([6, 4], 12.0);
        for sun in [[0.0, 0.0, 1.0], [3.0, -2.0, 0.5], [-1.0, 1.0, 40.0]] {
            assert!(t.heating_weights(sun, 2.0).iter().all(|&w| close(w, 1.0, 1e-6)), "sun {sun:?}");
        }
    }

    #[test]
    fn the_slope_facing_the_sun_heats_more() {
        // A ridge along y at x = 5: its +x side faces a sun low in the east.
        let t = shaped([11, 3], |i, _| 20.0 - 2.0 * (i - 5.0).abs());
        let w = t.heating_weights([1.0, 0.0, 0.5], 0.0);
        assert!(close(mean(&w) as f32, 1.0, 1e-6));
        for j in 0..3 {
            for d in 1..=5 {
                let (east, west) = (w[5 + d + 11 * j], w[5 - d + 11 * j]);
                assert!(east > west, "row {j}, {d} from the ridge: east {east} vs west {west}");
            }
        }
    }

    #[test]
    fn higher_ground_heats_more_with_elevation_gain() {
        // One slope, so every column faces the sun alike: only height tells them apart.
        let t = shaped([8, 2], |i, _| 3.0 * i);
        let w = t.heating_weights([0.3, 0.2, 1.0], 1.5);
        assert!(close(mean(&w) as f32, 1.0, 1e-6));
        assert!(w[..8].windows(2).all(|p| p[1] > p[0]), "{w:?}");
        assert!(close(w[7] / w[0], 2.5, 1e-5), "the top gets 1 + gain times the bottom");
        assert!(t.heating_weights([0.3, 0.2, 1.0], 0.0).iter().all(|&w| close(w, 1.0, 1e-6)));
    }

    #[test]
    fn no_sun_means_no_preference() {
        let t = shaped([8, 2], |i, _| 3.0 * i);
        let night = [[1.0, 0.0, -0.2], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [f64::NAN, 0.0, 1.0]];
        for sun in night {
            assert_eq!(t.heating_weights(sun, 2.0), vec![1.0; 16], "sun {sun:?}");
        }
        // Up, but grazing from behind the slope: no column sees it.
        assert_eq!(t.heating_weights([1.0, 0.0, 0.1], 2.0), vec![1.0; 16]);
    }

    #[test]
    fn errors_name_the_file_and_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let p = |name: &str| dir.path().join(name);
        let err = |r: Result<Terrain>| format!("{:#}", r.unwrap_err());
        let png = p("ok.png");
        ImageBuffer::from_fn(4, 4, |x, y| Luma([(x * y) as u8])).save(&png).unwrap();
        std::fs::write(p("garbage.png"), b"not an image").unwrap();
        write_gltf(&p("nan.gltf"), true);
        let empty = json!({ "asset": { "version": "2.0" }, "scenes": [{ "nodes": [0] }], "nodes": [{}] });
        std::fs::write(p("empty.gltf"), empty.to_string()).unwrap();
        std::fs::write(p("hills.obj"), b"v 0 0 0").unwrap();

        let map = |name: &str, dims| Terrain::from_height_map(&p(name), dims, 1.0, [0.0; 3], 0.0, 1.0);
        let mesh = |name: &str| Terrain::from_gltf(&p(name), [4, 4], 1.0, [0.0; 3]);
        let cases = [
            (err(map("missing.png", [4, 4])), "missing.png", "cannot open"),
            (err(mesh("missing.glb")), "missing.glb", "cannot open"),
            (err(map("garbage.png", [4, 4])), "garbage.png", "cannot decode"),
            (err(mesh("empty.gltf")), "empty.gltf", "no triangles"),
            (err(mesh("nan.gltf")), "nan.gltf", "not finite"),
            (err(map("ok.png", [0, 4])), "ok.png", "no columns"),
            (err(Terrain::from_gltf(&p("nan.gltf"), [3, 0], 1.0, [0.0; 3])), "nan.gltf", "no columns"),
            (err(Terrain::from_height_map(&png, [4, 4], 1.0, [0.0; 3], f64::NAN, 1.0)), "ok.png", "finite"),
            (
                err(Terrain::load(&p("hills.obj"), [4, 4], 1.0, [0.0; 3], 0.0, 1.0)),
                "hills.obj",
                "unsupported",
            ),
        ];
        for (msg, file, reason) in cases {
            assert!(
                msg.contains(file) && msg.contains(reason),
                "{msg:?} should name {file} and say {reason}"
            );
        }
    }
}
