//! A lit cloud as the renderers see it: extinction σt, albedo, phase g and,
//! per light component, its colour and SH coefficient volumes, read from
//! the lit-grid format ([`lit_grid`]) with the sun's beam kept apart. The
//! medium is the one the light was solved in: δ-M scaled when the file
//! says so ([`crate::light::delta_m`]), so that the renderers draw the same
//! medium the light stage lit.
//!
//! The light leaving a voxel towards an eye that looks along `d` is
//! `S(x) = albedo·σt(x)·Σ_c colour_c·J_c(x, d)`, with J as [`lit_grid`]
//! defines it: the SH convolution of the scattered light with the
//! Henyey–Greenstein lobe, and the unscattered sun with the exact lobe (a
//! 3-band HG lobe of g = 0.8 is negative backwards: the sunlit side would
//! render darkest). It is linear in the coefficients and *not* clamped at
//! 0, so the Fourier renderer (which cannot clamp per voxel) and the
//! ray-marched reference render exactly the same field.

use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use glam::Vec3;

use crate::grid::frame::FrameChoice;
use crate::grid::{GridData, Metadata, NamedGrid, ScalarGrid};
use crate::light::delta_m::Truncation;
use crate::light::lit_grid::{self, LitGrids, Scattered};
pub use crate::light::lit_grid::{DirectSun, LightVolumes};
use crate::light::IncidentLight;
use crate::vdb::{self, Region};

/// The file's `density` grid, which every lit cloud has.
pub fn density_info<'a>(info: &'a vdb::FileInfo, source: &str) -> Result<&'a vdb::GridInfo> {
    info.grids
        .iter()
        .find(|g| g.name == lit_grid::DENSITY)
        .with_context(|| format!("{source}: no grid named '{}'", lit_grid::DENSITY))
}

/// The density grid's metadata with the file's over it: the lighting's.
pub fn metadata(info: &vdb::FileInfo, source: &str) -> Result<Metadata> {
    let mut meta = density_info(info, source)?.metadata.clone();
    meta.extend(info.metadata.clone());
    Ok(meta)
}

#[derive(Clone, Debug)]
pub struct Cloud {
    pub name: String,
    /// Extinction in 1/world unit (σt', δ-M scaled); its grid places the
    /// cloud in the world.
    pub sigma_t: ScalarGrid,
    /// The scaled albedo α' and asymmetry g'.
    pub albedo: f32,
    pub g: f32,
    /// The cloud's own albedo and g, and how they were scaled.
    pub truncation: Truncation,
    pub bands: usize,
    /// When present, the `sun` light's coefficients hold only its scattered
    /// light, and this its unscattered share.
    pub sun: Option<DirectSun>,
    pub lights: Vec<LightVolumes>,
}

impl Cloud {
    /// A cloud from its σt grid, its `sh_*` grids and the lighting
    /// metadata (the lit-grid format, [`lit_grid`]); `source` names where
    /// they came from in errors.
    pub fn from_grids(
        name: &str,
        sigma_t: ScalarGrid,
        grids: Vec<NamedGrid>,
        meta: &Metadata,
        source: &str,
    ) -> Result<Cloud> {
        let lit = LitGrids::read(&sigma_t, grids, meta, source)?;
        Ok(Cloud::from_lit(name, sigma_t, lit))
    }

    /// A cloud from its σt grid and its light as written, the sun's beam
    /// then kept apart.
    pub fn from_lit(name: &str, mut sigma_t: ScalarGrid, lit: LitGrids) -> Cloud {
        let (bands, truncation) = (lit.bands, lit.truncation);
        truncation.scale_extinction(sigma_t.data_mut());
        let Scattered { lights, sun } = lit.scattered();
        Cloud {
            name: name.to_string(),
            sigma_t,
            albedo: truncation.albedo(),
            g: truncation.g(),
            truncation,
            bands,
            sun,
            lights,
        }
    }

    /// The cloud just lit by the light stage.
    pub fn from_lighting(name: &str, density: &ScalarGrid, lighting: &IncidentLight) -> Result<Cloud> {
        Ok(Cloud::from_lit(name, density.clone(), LitGrids::from_lighting(density, lighting)?))
    }

    /// A lit `.vdb` (`density` plus the `sh_*` grids and metadata that
    /// `cumulus light` or `cumulus run` write), over density's active box.
    pub fn from_file(path: &Path) -> Result<Cloud> {
        Cloud::from_listed_file(path, &vdb::inspect(path, false)?)
    }

    /// [`Cloud::from_file`] over an index box of the file (a dense grid of
    /// that box, zeros where the file has no active voxels).
    pub fn from_file_in(path: &Path, region: Region) -> Result<Cloud> {
        Cloud::read(path, &vdb::inspect(path, false)?, Some(region), &FrameChoice::default())
    }

    /// [`Cloud::from_file`] for a file already listed (`info`), saving a read;
    /// in the frame the file records (`grid::frame`).
    pub fn from_listed_file(path: &Path, info: &vdb::FileInfo) -> Result<Cloud> {
        Cloud::read(path, info, None, &FrameChoice::default())
    }

    /// [`Cloud::from_listed_file`] in the frame `frame` chooses.
    pub fn from_listed_file_in(path: &Path, info: &vdb::FileInfo, frame: &FrameChoice) -> Result<Cloud> {
        Cloud::read(path, info, None, frame)
    }

    /// The active box of the density, or `region`.
    fn read(path: &Path, info: &vdb::FileInfo, region: Option<Region>, frame: &FrameChoice) -> Result<Cloud> {
        let source = path.display().to_string();
        let region = match (region, density_info(info, &source)?.bbox) {
            (Some(r), _) => r,
            (None, Some((lo, hi))) => Region::Bounds(lo, hi),
            (None, None) => bail!("{source}: grid '{}' has no active voxels", lit_grid::DENSITY),
        };
        let mut clouds = Cloud::read_over(path, info, &[region], frame)?;
        Ok(clouds.pop().expect("one cloud per region"))
    }

    /// The lit cloud of the file over each of `regions` (index boxes of the
    /// file), with one read of the file: one cloud per region, in order,
    /// each stood in cumulus's frame from the file's (`frame`).
    pub fn read_over(
        path: &Path,
        info: &vdb::FileInfo,
        regions: &[Region],
        frame: &FrameChoice,
    ) -> Result<Vec<Cloud>> {
        let source = path.display().to_string();
        let meta = metadata(info, &source)?;
        let frame = frame.resolve(&info.metadata).with_context(|| source.clone())?;
        let light_names: Vec<&str> = info
            .grids
            .iter()
            .filter(|g| lit_grid::is_light_grid(&g.name) && g.is_scalar())
            .map(|g| g.name.as_str())
            .collect();
        ensure!(
            !light_names.is_empty(),
            "{source}: no sh_* grids; light the file with `cumulus light` first"
        );
        let mut names = vec![lit_grid::DENSITY];
        names.extend(&light_names);
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        vdb::read_grids_over(path, &names, regions)?
            .into_iter()
            .map(|grids| {
                let grids = frame.all_to_cumulus(grids, lit_grid::DENSITY)?;
                let mut loaded = grids.into_iter();
                let Some(GridData::Scalar(sigma_t)) = loaded.next().map(|g| g.data) else {
                    bail!(
                        "{source}: grid '{}' holds vectors; a lit cloud needs a scalar density",
                        lit_grid::DENSITY
                    )
                };
                let grids: Vec<NamedGrid> =
                    loaded.map(|g| NamedGrid { metadata: Default::default(), ..g }).collect();
                ensure!(
                    !grids.is_empty(),
                    "{source}: no sh_* grids; light the file with `cumulus light` first"
                );
                Cloud::from_grids(&name, sigma_t, grids, &meta, &source)
            })
            .collect()
    }

    /// The cloud cut down to the voxels with σt above `threshold` plus one
    /// voxel of clear air around them: what the spectra need to cover (a
    /// lattice is mostly clear air). An empty cloud keeps one voxel.
    pub fn cropped(&self, threshold: f32) -> std::borrow::Cow<'_, Cloud> {
        let d = self.sigma_t.dims();
        let (mut lo, mut hi) = ([usize::MAX; 3], [0usize; 3]);
        for (n, v) in self.sigma_t.data().iter().enumerate() {
            if *v > threshold {
                let c = self.sigma_t.coords(n);
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a]);
                    hi[a] = hi[a].max(c[a]);
                }
            }
        }
        if lo[0] == usize::MAX {
            (lo, hi) = ([0; 3], [0; 3]);
        }
        let lo = [0, 1, 2].map(|a| lo[a].saturating_sub(1));
        let hi = [0, 1, 2].map(|a| (hi[a] + 1).min(d[a] - 1));
        if lo == [0; 3] && hi == d.map(|x| x - 1) {
            // Already tight (a cloud read over its own box): no copy.
            return std::borrow::Cow::Borrowed(self);
        }
        std::borrow::Cow::Owned(self.crop_box(lo, hi))
    }

    /// The cloud within the index box `lo..=hi` (inside its grid), every
    /// grid cut to it.
    pub fn crop_box(&self, lo: [usize; 3], hi: [usize; 3]) -> Cloud {
        let dims = [0, 1, 2].map(|a| hi[a] - lo[a] + 1);
        let cut = |g: &ScalarGrid| {
            let mut data = Vec::with_capacity(dims.iter().product());
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    let row = g.index(lo[0], j, k);
                    data.extend_from_slice(&g.data()[row..row + dims[0]]);
                }
            }
            ScalarGrid::from_vec(dims, g.voxel_size(), g.world_position(lo[0], lo[1], lo[2]), data)
                .expect("a box inside the grid")
        };
        Cloud {
            sigma_t: cut(&self.sigma_t),
            // Field by field: `..s.clone()` would copy every grid first.
            sun: self.sun.as_ref().map(|s| DirectSun {
                direction: s.direction,
                color: s.color,
                transmittance: cut(&s.transmittance),
            }),
            lights: self
                .lights
                .iter()
                .map(|l| LightVolumes {
                    name: l.name.clone(),
                    color: l.color,
                    coefficients: l.coefficients.iter().map(cut).collect(),
                })
                .collect(),
            name: self.name.clone(),
            ..*self
        }
    }

    /// A cloud of σt `sigma_t` and no light: the medium alone (to find its
    /// clouds before reading their light, and for tests).
    pub(crate) fn unlit(name: &str, sigma_t: ScalarGrid) -> Cloud {
        Cloud {
            name: name.into(),
            sigma_t,
            albedo: 1.0,
            g: 0.0,
            truncation: Truncation::none(1.0, 0.0),
            bands: 1,
            sun: None,
            lights: vec![],
        }
    }

    pub fn voxel_size(&self) -> f32 {
        self.sigma_t.voxel_size() as f32
    }

    /// World box of the voxels (voxel centres ± h/2).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        grid_bounds(&self.sigma_t)
    }

    /// World position of voxel `dims/2`, the point spectra rotate about.
    pub fn centre(&self) -> Vec3 {
        let [i, j, k] = self.sigma_t.dims().map(|n| n / 2);
        Vec3::from_array(self.sigma_t.world_position(i, j, k).map(|c| c as f32))
    }

    /// ĝ_l·Y_k(d) for every coefficient k: the weight of coefficient k in
    /// the light scattered towards an eye looking along `view`
    /// ([`lit_grid::coefficient_weights`]).
    pub fn phase_weights(&self, view: Vec3) -> Vec<f32> {
        lit_grid::coefficient_weights(self.bands, &self.truncation, view.normalize())
    }

    /// The exact phase function's weight of the unscattered sun for an eye
    /// looking along `view` (0 without a separate sun;
    /// [`lit_grid::beam_weight`]).
    pub fn sun_weight(&self, view: Vec3) -> f32 {
        self.sun
            .as_ref()
            .map_or(0.0, |s| lit_grid::beam_weight(&self.truncation, s.direction, view.normalize()))
    }

    /// The mean chord ℓ of the voxels whose σt exceeds `threshold`, the
    /// depth ψ assumes: 4V/S for any convex body (Cauchy). S is counted as
    /// the faces the voxels share with clearer ones, which overstates a
    /// smooth surface's area by 3/2 on average (the mean of |n|₁), hence
    /// ℓ = 6V/S_faces.
    pub fn mean_chord(&self, threshold: f32) -> f32 {
        let d = self.sigma_t.dims();
        let inside = |i: i64, j: i64, k: i64| {
            i >= 0
                && j >= 0
                && k >= 0
                && (i as usize) < d[0]
                && (j as usize) < d[1]
                && (k as usize) < d[2]
                && self.sigma_t.get(i as usize, j as usize, k as usize) > threshold
        };
        let (mut cells, mut faces) = (0usize, 0usize);
        for k in 0..d[2] as i64 {
            for j in 0..d[1] as i64 {
                for i in 0..d[0] as i64 {
                    if inside(i, j, k) {
                        cells += 1;
                        for (a, b, c) in [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]
                        {
                            faces += usize::from(!inside(i + a, j + b, k + c));
                        }
                    }
                }
            }
        }
        if faces == 0 {
            return self.voxel_size();
        }
        6.0 * cells as f32 / faces as f32 * self.voxel_size()
    }
}

/// Which voxels share a mean chord in ψ ([`Cloud::chord_field`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChordScope {
    /// Each connected cloud (26-connected voxels above the threshold) its
    /// own mean chord; a voxel outside every cloud takes the nearest one's.
    #[default]
    Component,
    /// One mean chord for the whole lattice ([`Cloud::mean_chord`]): what
    /// ψ used before clouds were told apart.
    Lattice,
}

/// The depth ψ assumes at every voxel: the mean chord of the cloud (the
/// connected component of voxels above the threshold) the voxel belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct ChordField {
    /// Per voxel of the σt lattice (its order), the chord in world units.
    pub chords: Vec<f32>,
    /// Per component (in the order of their first voxel), its voxel count
    /// and mean chord. Empty when no voxel is above the threshold (then
    /// every chord is one voxel size, as [`Cloud::mean_chord`]'s).
    pub components: Vec<(usize, f32)>,
}

impl ChordField {
    /// The components' chords weighted by their volume (the lattice's mean
    /// chord without components), the shortest and the longest.
    pub fn summary(&self, fallback: f32) -> (f32, f32, f32) {
        let cells: usize = self.components.iter().map(|c| c.0).sum();
        if cells == 0 {
            return (fallback, fallback, fallback);
        }
        let mean = self.components.iter().map(|&(n, l)| n as f64 * l as f64).sum::<f64>() / cells as f64;
        let min = self.components.iter().map(|c| c.1).fold(f32::MAX, f32::min);
        let max = self.components.iter().map(|c| c.1).fold(0.0, f32::max);
        // One component: exactly its chord, not a round-trip through f64.
        let mean = if self.components.len() == 1 { self.components[0].1 } else { mean as f32 };
        (mean, min, max)
    }
}

/// Offsets of the 26 neighbours (dx, dy, dz).
fn neighbours26() -> impl Iterator<Item = [i64; 3]> {
    (0..27).filter(|&n| n != 13).map(|n| [n % 3 - 1, (n / 3) % 3 - 1, n / 9 - 1])
}

const FACES: [[i64; 3]; 6] = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]];

impl Cloud {
    /// The chord ψ uses at each voxel (see [`ChordScope`]). Both renderers
    /// take their chords from here: the Fourier preview bakes
    /// `ψ(σt, chord)` into each voxel before the FFT, the ray-marched
    /// reference's `Occlusion::PsiField` interpolates the field.
    ///
    /// Components are 26-connected: the renderers reconstruct σt
    /// trilinearly, so two voxels above the threshold that touch at an edge
    /// or a corner are joined by medium along the diagonal; 6-connectivity
    /// would cut a thin diagonal filament into one-voxel clouds of chord
    /// ≈ h (ψ ≈ 1, too bright). Each component's chord is 4V/S counted as
    /// in [`Cloud::mean_chord`], so one component gives exactly the
    /// lattice-wide chord. A voxel at or below the threshold takes the
    /// chord of the nearest component (6-connected breadth-first
    /// distance), so the field is constant around each cloud and a
    /// trilinear sample of it near a cloud is that cloud's chord.
    ///
    /// Labelling is an explicit stack (flood fill, no recursion) and the
    /// nearest-component pass a breadth-first queue: O(N) time, two u32
    /// per voxel besides the chords.
    pub fn chord_field(&self, threshold: f32, scope: ChordScope) -> ChordField {
        let n = self.sigma_t.len();
        let h = self.voxel_size();
        let lattice = |cloud: &Cloud| {
            let chord = cloud.mean_chord(threshold);
            let cells = cloud.sigma_t.data().iter().filter(|&&s| s > threshold).count();
            ChordField {
                chords: vec![chord; n],
                components: if cells == 0 { vec![] } else { vec![(cells, chord)] },
            }
        };
        if scope == ChordScope::Lattice || n >= u32::MAX as usize {
            return lattice(self);
        }
        let (mut label, counts) = self.components(threshold);
        let components: Vec<(usize, f32)> =
            counts.iter().map(|&(cells, faces)| (cells, 6.0 * cells as f32 / faces as f32 * h)).collect();
        if components.len() <= 1 {
            return lattice(self);
        }
        self.spread_labels(&mut label);
        let chords = label.iter().map(|&l| components[l as usize].1).collect();
        ChordField { chords, components }
    }

    /// The 26-connected clouds of voxels with σt above `threshold`: each
    /// voxel's label ([`NO_LABEL`] for the others) and per cloud its voxel
    /// count and its faces towards voxels that are not cloud. An explicit
    /// stack (flood fill, no recursion): O(N) time.
    pub fn components(&self, threshold: f32) -> (Vec<u32>, Vec<(usize, usize)>) {
        let n = self.sigma_t.len();
        let d = self.sigma_t.dims().map(|x| x as i64);
        let data = self.sigma_t.data();
        let index = |c: [i64; 3]| -> Option<usize> {
            ((0..3).all(|a| (0..d[a]).contains(&c[a]))).then(|| (c[0] + d[0] * (c[1] + d[1] * c[2])) as usize)
        };
        let coords = |x: usize| {
            let x = x as i64;
            [x % d[0], (x / d[0]) % d[1], x / (d[0] * d[1])]
        };
        let mut label = vec![NO_LABEL; n];
        let mut stack: Vec<u32> = Vec::new();
        let mut components = Vec::new();
        for start in 0..n {
            if label[start] != NO_LABEL || !(data[start] > threshold) {
                continue;
            }
            let id = components.len() as u32;
            label[start] = id;
            stack.push(start as u32);
            let (mut cells, mut faces) = (0usize, 0usize);
            while let Some(x) = stack.pop() {
                let c = coords(x as usize);
                cells += 1;
                for f in FACES {
                    let y = index([c[0] + f[0], c[1] + f[1], c[2] + f[2]]);
                    faces += usize::from(!y.is_some_and(|y| data[y] > threshold));
                }
                for o in neighbours26() {
                    if let Some(y) = index([c[0] + o[0], c[1] + o[1], c[2] + o[2]]) {
                        if label[y] == NO_LABEL && data[y] > threshold {
                            label[y] = id;
                            stack.push(y as u32);
                        }
                    }
                }
            }
            components.push((cells, faces));
        }
        (label, components)
    }

    /// Gives every unlabelled voxel the label of the nearest labelled one
    /// (6-connected breadth-first distance; nothing changes without any).
    pub fn spread_labels(&self, label: &mut [u32]) {
        let d = self.sigma_t.dims().map(|x| x as i64);
        let index = |c: [i64; 3]| -> Option<usize> {
            ((0..3).all(|a| (0..d[a]).contains(&c[a]))).then(|| (c[0] + d[0] * (c[1] + d[1] * c[2])) as usize)
        };
        // Breadth first, popping from the front: the queue holds the front
        // of the spread, not every voxel it has passed (a sparse lattice is
        // mostly clear air).
        let mut queue: std::collections::VecDeque<u32> =
            (0..label.len() as u32).filter(|&x| label[x as usize] != NO_LABEL).collect();
        while let Some(x) = queue.pop_front() {
            let x = x as i64;
            let c = [x % d[0], (x / d[0]) % d[1], x / (d[0] * d[1])];
            for f in FACES {
                if let Some(y) = index([c[0] + f[0], c[1] + f[1], c[2] + f[2]]) {
                    if label[y] == NO_LABEL {
                        label[y] = label[x as usize];
                        queue.push_back(y as u32);
                    }
                }
            }
        }
    }
}

/// The label of a voxel in no cloud ([`Cloud::components`]).
pub const NO_LABEL: u32 = u32::MAX;

/// The paper's ψ(η), a stand-in for the transmittance to the eye that
/// depends on the local σt only: the mean transmittance across a
/// homogeneous layer of σt and depth `chord`, `(1 − e^{−σt·ℓ})/(σt·ℓ)`.
/// Through such a layer, `ψ·S·ℓ` is exactly the light that leaves it.
pub fn psi(sigma_t: f32, chord: f32) -> f32 {
    let x = sigma_t * chord;
    if x < 1e-4 {
        1.0 - x / 2.0
    } else {
        -(-x).exp_m1() / x
    }
}

/// World box of a grid's voxels (voxel centres ± h/2).
pub fn grid_bounds(grid: &ScalarGrid) -> (Vec3, Vec3) {
    let h = grid.voxel_size() as f32;
    let o = Vec3::from_array(grid.origin().map(|c| c as f32));
    let d = Vec3::from_array(grid.dims().map(|n| n as f32));
    (o - Vec3::splat(h / 2.0), o + (d - Vec3::splat(0.5)) * h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psi_is_the_mean_transmittance_of_a_layer() {
        for (s, l) in [(0.0, 3.0), (1e-6, 1.0), (0.5, 2.0), (10.0, 4.0)] {
            // Midpoint rule for (1/ℓ)∫₀^ℓ e^{−σ t} dt.
            let n = 100_000;
            let mean: f64 =
                (0..n).map(|i| (-(s as f64) * l as f64 * (i as f64 + 0.5) / n as f64).exp()).sum::<f64>()
                    / n as f64;
            assert!((psi(s, l) as f64 - mean).abs() < 1e-6, "σ {s} ℓ {l}: {} vs {mean}", psi(s, l));
        }
    }

    #[test]
    fn mean_chord_of_a_ball_is_near_four_thirds_of_its_radius() {
        let n = 40;
        let r = 15.0f32;
        let data = (0..n * n * n)
            .map(|i| {
                let p =
                    Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32) - Vec3::splat(19.5);
                if p.length() < r {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let cloud = Cloud::unlit("ball", ScalarGrid::from_vec([n; 3], 1.0, [0.0; 3], data).unwrap());
        let chord = cloud.mean_chord(0.5);
        assert!((chord - 4.0 / 3.0 * r).abs() < 0.05 * 4.0 / 3.0 * r, "{chord}");
    }

    fn cubes(dims: [usize; 3], boxes: &[([usize; 3], [usize; 3])]) -> Cloud {
        let n = dims.iter().product();
        let mut data = vec![0.0f32; n];
        for (lo, hi) in boxes {
            for k in lo[2]..hi[2] {
                for j in lo[1]..hi[1] {
                    for i in lo[0]..hi[0] {
                        data[i + dims[0] * (j + dims[1] * k)] = 1.0;
                    }
                }
            }
        }
        Cloud::unlit("cubes", ScalarGrid::from_vec(dims, 2.0, [0.0; 3], data).unwrap())
    }

    #[test]
    fn chord_field_gives_each_cloud_its_own_chord() {
        // A 6³ cube (chord 6V/S = 6·216/216 = 6 voxels) and a 2³ one (2
        // voxels), apart; h = 2.
        let cloud = cubes([16, 10, 10], &[([1, 1, 1], [7, 7, 7]), ([11, 3, 3], [13, 5, 5])]);
        let f = cloud.chord_field(0.5, ChordScope::Component);
        assert_eq!(f.components, vec![(216, 12.0), (8, 4.0)]);
        let at = |i: usize, j: usize, k: usize| f.chords[i + 16 * (j + 10 * k)];
        assert_eq!((at(3, 3, 3), at(12, 4, 4)), (12.0, 4.0));
        // Clear air takes the nearest cloud's chord.
        assert_eq!((at(0, 0, 0), at(15, 9, 9), at(8, 4, 4), at(10, 4, 4)), (12.0, 4.0, 12.0, 4.0));
        assert_eq!(f.summary(2.0), ((216.0 * 12.0 + 8.0 * 4.0) / 224.0, 4.0, 12.0));
        // Touching at one corner only: one cloud (26-connected).
        let corner = cubes([10, 10, 10], &[([0, 0, 0], [3, 3, 3]), ([3, 3, 3], [5, 5, 5])]);
        assert_eq!(corner.chord_field(0.5, ChordScope::Component).components.len(), 1);
        // One cloud, or the lattice scope: the lattice-wide chord everywhere.
        let one = cubes([9, 9, 9], &[([2, 2, 2], [6, 5, 7])]);
        let chord = one.mean_chord(0.5);
        for scope in [ChordScope::Component, ChordScope::Lattice] {
            assert!(one.chord_field(0.5, scope).chords.iter().all(|&l| l == chord));
            assert!(cloud
                .chord_field(0.5, ChordScope::Lattice)
                .chords
                .iter()
                .all(|&l| l == cloud.mean_chord(0.5)));
        }
        // Nothing above the threshold: one voxel size, no components.
        let empty = cubes([3, 3, 3], &[]);
        let f = empty.chord_field(0.5, ChordScope::Component);
        assert!(f.components.is_empty() && f.chords.iter().all(|&l| l == 2.0));
    }
}
