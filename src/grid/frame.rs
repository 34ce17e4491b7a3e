//! Axes and units of files that come from, or go to, other tools
//! (docs/engines.md, Axes and units).
//!
//! cumulus works Z-up in metres, with density as the extinction
//! coefficient σt per metre (docs/conventions.md, Axes and units). A
//! [`Frame`] says how a file differs: which axis is up (Houdini, Maya,
//! Unity and glTF are Y-up), how many metres one of its units is
//! (centimetres in Unreal), and for densities made elsewhere a factor that
//! turns them into σt (a 0–1 fog has no physical unit).
//!
//! Standing a Y-up file up is a rotation by +90° about x, the one Blender's
//! own importers apply: file (x, y, z) is cumulus (x, −z, y). On a grid that
//! is a permutation of its index axes with one reversed, so it moves every
//! voxel to a new place without changing a value: exact, with no
//! resampling. The transform written stays a scale and a translation, which
//! every reader takes (some engines' importers ignore rotations).
//!
//! Values change where they carry a length: a density (σt per unit length)
//! is divided by the metres per unit, a level set (a distance) and a
//! velocity (`velocity`, `vel`, `v`, or a staggered grid: length per
//! second) multiplied by it. Vectors are rotated with the grid, except
//! colours (`Cd`, `color`, `colour`, `*_color`), which keep their values as
//! every other scalar does (temperature, the SH light).

use std::fmt;
use std::str::FromStr;

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

use super::{Grid, GridClass, GridData, Meta, Metadata, NamedGrid};

/// Which world axis points up in a file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Up {
    /// Houdini, Maya, Unity, glTF.
    Y,
    /// cumulus, Blender, Unreal.
    #[default]
    Z,
}

/// The length of a file's unit, in metres (`m`, `cm`, `mm`, `km`, `ft`,
/// `in`, or a number of metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(into = "String")]
pub struct Units {
    pub metres: f64,
}

/// Units cumulus accepts: a millimetre to a thousand kilometres.
const UNITS_RANGE: (f64, f64) = (1e-3, 1e6);

const NAMED_UNITS: [(&str, f64); 6] =
    [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("km", 1000.0), ("ft", 0.3048), ("in", 0.0254)];

impl Units {
    pub const METRES: Units = Units { metres: 1.0 };
}

impl FromStr for Units {
    type Err = String;
    fn from_str(s: &str) -> Result<Units, String> {
        if let Some((_, m)) = NAMED_UNITS.iter().find(|(n, _)| *n == s) {
            return Ok(Units { metres: *m });
        }
        match s.parse::<f64>() {
            Ok(m) if m.is_finite() && (UNITS_RANGE.0..=UNITS_RANGE.1).contains(&m) => Ok(Units { metres: m }),
            _ => Err(format!(
                "units {s:?}: expected m, cm, mm, km, ft, in or the metres in one unit ({:e} to {:e})",
                UNITS_RANGE.0, UNITS_RANGE.1
            )),
        }
    }
}

impl fmt::Display for Units {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match NAMED_UNITS.iter().find(|(_, m)| *m == self.metres) {
            Some((n, _)) => write!(f, "{n}"),
            None => write!(f, "{}", self.metres),
        }
    }
}

impl From<Units> for String {
    fn from(u: Units) -> String {
        u.to_string()
    }
}

impl<'de> Deserialize<'de> for Units {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Units, D::Error> {
        String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
    }
}

/// Bounds of `--density-scale`: beyond them a fog becomes vacuum or a wall.
pub const DENSITY_SCALE_RANGE: (f64, f64) = (1e-6, 1e6);

/// How a file's axes, units and densities relate to cumulus's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Frame {
    pub up: Up,
    pub units: Units,
    /// σt per file unit of length = `density_scale` × the file's density.
    pub density_scale: f64,
}

/// What a user says of a file's frame; what is left unsaid comes from the
/// file's metadata ([`Frame::of_file`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FrameChoice {
    pub up: Option<Up>,
    pub units: Option<Units>,
    pub density_scale: Option<f64>,
}

impl FrameChoice {
    pub fn resolve(&self, file_meta: &Metadata) -> Result<Frame> {
        Frame::of_file(self.up, self.units, self.density_scale, file_meta)
    }
}

/// File metadata keys recording the frame a file was written in.
pub const UP_KEY: &str = "cumulus_up";
pub const UNITS_KEY: &str = "cumulus_metres_per_unit";

impl Default for Frame {
    fn default() -> Self {
        Frame::CUMULUS
    }
}

impl Frame {
    /// cumulus's own: Z-up, metres, σt.
    pub const CUMULUS: Frame = Frame { up: Up::Z, units: Units::METRES, density_scale: 1.0 };

    /// A file's frame: what the user says, else what the file's metadata
    /// records (a file cumulus wrote for another tool), else cumulus's own.
    pub fn of_file(
        up: Option<Up>,
        units: Option<Units>,
        density_scale: Option<f64>,
        file_meta: &Metadata,
    ) -> Result<Frame> {
        let recorded_up = match file_meta.get(UP_KEY) {
            Some(Meta::String(s)) if s == "y" => Some(Up::Y),
            Some(Meta::String(s)) if s == "z" => Some(Up::Z),
            Some(other) => bail!("metadata {UP_KEY} = {other:?}: expected \"y\" or \"z\""),
            None => None,
        };
        let recorded_units = match file_meta.get(UNITS_KEY) {
            Some(Meta::Float(m)) => Some(m.to_string().parse::<Units>().map_err(|e| anyhow::anyhow!(e))?),
            Some(other) => bail!("metadata {UNITS_KEY} = {other:?}: expected a number of metres"),
            None => None,
        };
        let density_scale = density_scale.unwrap_or(1.0);
        if !(density_scale.is_finite()
            && (DENSITY_SCALE_RANGE.0..=DENSITY_SCALE_RANGE.1).contains(&density_scale))
        {
            bail!(
                "density scale {density_scale}: expected {:e} to {:e}",
                DENSITY_SCALE_RANGE.0,
                DENSITY_SCALE_RANGE.1
            );
        }
        Ok(Frame {
            up: up.or(recorded_up).unwrap_or_default(),
            units: units.or(recorded_units).unwrap_or(Units::METRES),
            density_scale,
        })
    }

    pub fn is_cumulus(&self) -> bool {
        *self == Frame::CUMULUS
    }

    /// Records this frame in the metadata of a file written in it (cumulus's
    /// own is recorded by leaving the keys out, so a record copied from an
    /// input in another frame does not stay).
    pub fn record(&self, meta: &mut Metadata) {
        meta.remove(UP_KEY);
        meta.remove(UNITS_KEY);
        if self.is_cumulus() {
            return;
        }
        meta.insert(UP_KEY.into(), Meta::String(if self.up == Up::Y { "y" } else { "z" }.into()));
        meta.insert(UNITS_KEY.into(), Meta::Float(self.units.metres));
    }

    /// A grid read from a file in this frame, in cumulus's; `density` says
    /// that it is the density (its values become σt per metre).
    pub fn to_cumulus(&self, g: NamedGrid, density: bool) -> Result<NamedGrid> {
        let value_scale = if density { self.density_scale } else { 1.0 };
        self.convert(g, density, value_scale, true)
    }

    /// A cumulus grid as a file in this frame stores it.
    pub fn from_cumulus(&self, g: NamedGrid, density: bool) -> Result<NamedGrid> {
        self.convert(g, density, 1.0 / self.density_scale, false)
    }

    /// [`Frame::to_cumulus`] of every grid; the one named `density` is the density.
    pub fn all_to_cumulus(&self, grids: Vec<NamedGrid>, density: &str) -> Result<Vec<NamedGrid>> {
        grids
            .into_iter()
            .map(|g| {
                let is_density = g.name == density;
                self.to_cumulus(g, is_density)
            })
            .collect()
    }

    /// [`Frame::from_cumulus`] of every grid; the one named `density` is the density.
    pub fn all_from_cumulus(&self, grids: Vec<NamedGrid>, density: &str) -> Result<Vec<NamedGrid>> {
        grids
            .into_iter()
            .map(|g| {
                let is_density = g.name == density;
                self.from_cumulus(g, is_density)
            })
            .collect()
    }

    fn convert(
        &self,
        mut g: NamedGrid,
        density: bool,
        value_scale: f64,
        to_cumulus: bool,
    ) -> Result<NamedGrid> {
        if self.is_cumulus() {
            return Ok(g);
        }
        // Lengths: cumulus = s × file.
        let s = if to_cumulus { self.units.metres } else { 1.0 / self.units.metres };
        let rotate = self.up == Up::Y;
        let scalar_scale = if density {
            value_scale / s
        } else if g.class == GridClass::LevelSet {
            s
        } else {
            1.0
        };
        let kind = VectorKind::of(&g);
        g.data = match g.data {
            GridData::Scalar(grid) => {
                let mut out = if rotate { turned(&grid, to_cumulus)? } else { grid.clone() };
                if scalar_scale != 1.0 {
                    out.data_mut().iter_mut().for_each(|v| *v = (*v as f64 * scalar_scale) as f32);
                }
                GridData::Scalar(placed(out, &grid, s, rotate, to_cumulus)?)
            }
            GridData::Vector(grid) => {
                let mut out = if rotate { turned(&grid, to_cumulus)? } else { grid.clone() };
                if kind != VectorKind::Colour {
                    let scale = if kind == VectorKind::Velocity { s } else { 1.0 };
                    for v in out.data_mut() {
                        let r = if rotate {
                            self.turn([v[0], v[1], v[2]].map(f64::from), to_cumulus)
                        } else {
                            v.map(f64::from)
                        };
                        *v = r.map(|c| (c * scale) as f32);
                    }
                }
                GridData::Vector(placed(out, &grid, s, rotate, to_cumulus)?)
            }
        };
        if rotate {
            let [i, j, k] = g.index_origin;
            let n = g.data.dims().map(|d| d as i32);
            // Index coordinates turn as world coordinates do (the transform
            // is a scale and a translation): the new first voxel is the
            // smallest turned index. `n` is the turned grid's size.
            g.index_origin = if to_cumulus { [i, -(k + n[1] - 1), j] } else { [i, k, -(j + n[2] - 1)] };
        }
        Ok(g)
    }

    /// A direction (unit-free vector) in cumulus's frame, in the file's.
    pub fn direction_from_cumulus(&self, d: [f64; 3]) -> [f64; 3] {
        if self.up == Up::Y {
            self.turn(d, false)
        } else {
            d
        }
    }

    /// +90° about x (file to cumulus), or back.
    fn turn(&self, v: [f64; 3], to_cumulus: bool) -> [f64; 3] {
        if to_cumulus {
            [v[0], -v[2], v[1]]
        } else {
            [v[0], v[2], -v[1]]
        }
    }

    /// A world position in the file's frame, in cumulus's.
    pub fn point_to_cumulus(&self, p: [f64; 3]) -> [f64; 3] {
        let s = self.units.metres;
        let r = if self.up == Up::Y { [p[0], -p[2], p[1]] } else { p };
        r.map(|c| c * s)
    }
}

/// What a vector grid's values are, judged by its name and class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum VectorKind {
    Colour,
    /// Length per second: turned and scaled.
    Velocity,
    /// Anything else (a direction): turned only.
    Direction,
}

impl VectorKind {
    fn of(g: &NamedGrid) -> VectorKind {
        let n = g.name.as_str();
        if matches!(n, "Cd" | "color" | "colour") || n.ends_with("_color") {
            VectorKind::Colour
        } else if matches!(n, "velocity" | "vel" | "v") || g.class == GridClass::Staggered {
            VectorKind::Velocity
        } else {
            VectorKind::Direction
        }
    }
}

/// `g` with its index axes turned as +90° about x turns world axes
/// (`to_cumulus`) or back: cumulus (i, j, k) is file (i, nz − 1 − j… ) –
/// see the module comment.
fn turned<T: Copy + Default>(g: &Grid<T>, to_cumulus: bool) -> Result<Grid<T>> {
    let [nx, ny, nz] = g.dims();
    let mut out: Grid<T> = Grid::new([nx, nz, ny], g.voxel_size(), g.origin())?;
    let data = g.data();
    let mut n = 0;
    // Output voxel (a, b, c), in storage order.
    for c in 0..ny {
        for b in 0..nz {
            for a in 0..nx {
                // To cumulus: file (i, j, k) goes to (i, −k, j), so output
                // (a, b, c) is file (a, c, nz − 1 − b). Back: cumulus (i, j, k)
                // goes to (i, k, −j), so output (a, b, c) is (a, ny − 1 − c, b).
                let (j, k) = if to_cumulus { (c, nz - 1 - b) } else { (ny - 1 - c, b) };
                out.data_mut()[n] = data[a + nx * (j + ny * k)];
                n += 1;
            }
        }
    }
    Ok(out)
}

/// `out` (values in place) given the voxel size and the origin that the
/// original grid `g`'s first output voxel has in the new frame.
fn placed<T: Copy + Default>(
    out: Grid<T>,
    g: &Grid<T>,
    s: f64,
    rotate: bool,
    to_cumulus: bool,
) -> Result<Grid<T>> {
    let (h, o) = (g.voxel_size(), g.origin());
    let [_, ny, nz] = g.dims().map(|d| d as f64);
    let origin = if !rotate {
        o
    } else if to_cumulus {
        // Output's first voxel is file voxel (0, 0, nz − 1): (x, y, z) → (x, −z, y).
        [o[0], -(o[2] + h * (nz - 1.0)), o[1]]
    } else {
        // Output's first voxel is cumulus voxel (0, ny − 1, 0): (x, y, z) → (x, z, −y).
        [o[0], o[2], -(o[1] + h * (ny - 1.0))]
    };
    Grid::from_vec(out.dims(), h * s, origin.map(|c| c * s), out.into_data())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::ScalarGrid;

    fn world_of(g: &NamedGrid, n: usize) -> [f64; 3] {
        let GridData::Scalar(s) = &g.data else { unreachable!() };
        let [i, j, k] = s.coords(n);
        s.world_position(i, j, k)
    }

    /// Every voxel of a Y-up grid lands where the rotation puts its world
    /// position, with its value; the index box turns with it; and back again
    /// gives the grid it started as.
    #[test]
    fn y_up_turns_every_voxel_exactly_and_back() {
        let mut d = ScalarGrid::new([4, 3, 2], 0.5, [1.0, 2.0, -3.0]).unwrap();
        d.data_mut().iter_mut().enumerate().for_each(|(n, v)| *v = n as f32);
        let file = NamedGrid { index_origin: [7, -2, 5], ..NamedGrid::fog("smoke", d) };
        let frame = Frame { up: Up::Y, units: Units { metres: 2.0 }, density_scale: 1.0 };
        let c = frame.to_cumulus(file.clone(), false).unwrap();
        assert_eq!(c.data.dims(), [4, 2, 3]);
        let GridData::Scalar(cs) = &c.data else { unreachable!() };
        for n in 0..file.data.dims().iter().product::<usize>() {
            let want = frame.point_to_cumulus(world_of(&file, n));
            let m = cs.data().iter().position(|v| *v == n as f32).unwrap();
            let got = world_of(&c, m);
            assert!((0..3).all(|a| (got[a] - want[a]).abs() < 1e-12), "voxel {n}: {got:?} vs {want:?}");
        }
        // The index box turns: file index (i, j, k) is cumulus (i, −k, j).
        let [i0, j0, k0] = file.index_origin;
        assert_eq!(c.index_origin, [i0, -(k0 + 1), j0]);
        let back = frame.from_cumulus(c, false).unwrap();
        assert_eq!(back, file);
    }

    #[test]
    fn units_scale_lengths_and_densities() {
        let d = ScalarGrid::from_vec([1, 1, 1], 10.0, [100.0, 0.0, 0.0], vec![0.5]).unwrap();
        let frame = Frame { up: Up::Z, units: "cm".parse().unwrap(), density_scale: 4.0 };
        let c = frame.to_cumulus(NamedGrid::fog("density", d), true).unwrap();
        let GridData::Scalar(s) = &c.data else { unreachable!() };
        assert!((s.voxel_size() - 0.1).abs() < 1e-12 && (s.origin()[0] - 1.0).abs() < 1e-12);
        // 0.5 per cm × 4 = 2 per cm = 200 per metre.
        assert!((s.data()[0] - 200.0).abs() < 1e-3, "{}", s.data()[0]);
        assert!("parsec".parse::<Units>().is_err() && "0".parse::<Units>().is_err());
        assert_eq!("0.3048".parse::<Units>().unwrap().to_string(), "ft");
    }

    #[test]
    fn velocities_turn_and_scale() {
        let v = Grid::from_vec([1, 1, 1], 1.0, [0.0; 3], vec![[1.0f32, 2.0, 3.0]]).unwrap();
        let frame = Frame { up: Up::Y, units: "km".parse().unwrap(), density_scale: 1.0 };
        let c = frame.to_cumulus(NamedGrid::vector("vel", v.clone()), false).unwrap();
        let GridData::Vector(g) = &c.data else { unreachable!() };
        assert_eq!(g.data()[0], [1000.0, -3000.0, 2000.0]);
        // A direction turns without scaling; a colour does neither.
        let c = frame.to_cumulus(NamedGrid::vector("normal", v.clone()), false).unwrap();
        let GridData::Vector(g) = &c.data else { unreachable!() };
        assert_eq!(g.data()[0], [1.0, -3.0, 2.0]);
        let c = frame.to_cumulus(NamedGrid::vector("Cd", v), false).unwrap();
        let GridData::Vector(g) = &c.data else { unreachable!() };
        assert_eq!(g.data()[0], [1.0, 2.0, 3.0]);
    }

    #[test]
    fn the_frame_is_recorded_and_read_back() {
        let frame = Frame { up: Up::Y, units: "cm".parse().unwrap(), density_scale: 1.0 };
        let mut meta = Metadata::new();
        frame.record(&mut meta);
        assert_eq!(Frame::of_file(None, None, None, &meta).unwrap(), frame);
        assert_eq!(Frame::of_file(Some(Up::Z), None, None, &meta).unwrap().up, Up::Z);
        assert!(Frame::of_file(None, None, Some(0.0), &Metadata::new()).is_err());
    }
}
