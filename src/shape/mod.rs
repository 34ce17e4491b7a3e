//! Shape measures (`cumulus shape`): numbers that say whether a cloud looks
//! like cumulus, for any `.vdb` – cumulus's or another tool's. It reads
//! grids; it is not a stage of the pipeline.
//!
//! - [`divergence`]: max and mean |∇·v| of `velocity`, in lattice units
//!   (1/step) when the step's length is known;
//! - [`downdrafts`]: net ÷ gross upward flux per horizontal layer, and at
//!   the median cloud base;
//! - [`bases`]: each cloudy column's lowest cloudy cell, the median base
//!   and the share of columns within ±100 m of it;
//! - [`outline`]: the box-counting dimension of the side view's outline
//!   (τ > 1, at least 256 pixels tall, [`image`]);
//! - [`field`]: the separate clouds of the top view (τ > 1) and their areas.
//!
//! The goals (issue 14's, from real cumulus) are in [`goals`]. A measure
//! that cannot be computed (a missing grid, no cloud) is
//! [`Measure::Absent`] with the reason; [`file`] reads a `.vdb` for them.
//! What the numbers mean (units, thresholds, connectivity) is in
//! docs/conventions.md, Shape measures.

use crate::grid::names;
use serde::Serialize;

use crate::grid::frame::FrameChoice;
use crate::grid::{ScalarGrid, VectorGrid};

pub mod bases;
pub mod divergence;
pub mod downdrafts;
pub mod field;
pub mod file;
pub mod image;
pub mod outline;

pub use file::measure_file;

/// What the measures aim for (issue 14, "What it must show").
pub mod goals {
    /// Max |∇·v| after the pressure projection, 1/step.
    pub const DIVERGENCE_MAX: f64 = 1e-3;
    /// Net ÷ gross upward flux at the cloud base, at most.
    pub const DOWNDRAFT_RATIO_MAX: f64 = 0.3;
    /// Share of cloudy columns with their base within the tolerance of the median.
    pub const BASE_SHARE_MIN: f64 = 0.8;
    /// Box-counting dimension of the side view's outline, at least.
    pub const TURRET_DIMENSION_MIN: f64 = 1.25;
    /// Separate clouds in the top view, at least.
    pub const FIELD_COUNT_MIN: usize = 8;
    /// Largest ÷ median cloud area, at least.
    pub const FIELD_RATIO_MIN: f64 = 4.0;
}

/// The silhouette's threshold: a pixel is inside where the optical depth
/// along the view exceeds 1 (the cloud hides most of what is behind it).
pub const SILHOUETTE_DEPTH: f32 = 1.0;
/// The side view is enlarged (bilinearly, by a whole factor) to at least this many rows.
pub const MIN_SIDE_ROWS: usize = 256;
/// The default tolerance of the flat-base measure, world units (metres in cumulus's scenes).
pub const DEFAULT_BASE_TOLERANCE: f64 = 100.0;

/// A measure, or why it could not be computed.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Measure<T> {
    Present(T),
    Absent { absent: String },
}

impl<T> Measure<T> {
    pub fn absent(reason: impl Into<String>) -> Self {
        Measure::Absent { absent: reason.into() }
    }
    pub fn present(&self) -> Option<&T> {
        match self {
            Measure::Present(t) => Some(t),
            Measure::Absent { .. } => None,
        }
    }
    /// The reason it is absent.
    pub fn reason(&self) -> Option<&str> {
        match self {
            Measure::Present(_) => None,
            Measure::Absent { absent } => Some(absent),
        }
    }
    fn from_option(value: Option<T>, reason: impl FnOnce() -> String) -> Self {
        value.map_or_else(|| Measure::absent(reason()), Measure::Present)
    }
    fn map<U>(self, f: impl FnOnce(T) -> U) -> Measure<U> {
        match self {
            Measure::Present(t) => Measure::Present(f(t)),
            Measure::Absent { absent } => Measure::Absent { absent },
        }
    }
}

/// The axis a side view looks along: ±x or ±y. The sign only mirrors the
/// picture, which no measure sees; it is kept for the report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct View {
    pub axis: usize,
    pub negative: bool,
}

impl Default for View {
    /// −y: the side a default scene's preview camera looks from (docs/conventions.md, Axes and units).
    fn default() -> Self {
        View { axis: 1, negative: true }
    }
}

impl std::str::FromStr for View {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (negative, name) = match s.as_bytes().first() {
            Some(b'-') => (true, &s[1..]),
            Some(b'+') => (false, &s[1..]),
            _ => (false, s),
        };
        let axis = match name {
            "x" => 0,
            "y" => 1,
            _ => return Err(format!("a side view is along x, y, +x, -x, +y or -y, not {s:?}")),
        };
        Ok(View { axis, negative })
    }
}

impl std::fmt::Display for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}{}", if self.negative { "-" } else { "+" }, ["x", "y"][self.axis])
    }
}

impl Serialize for View {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The settings of the measures.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// The grid holding σt, and the velocity grid.
    pub density: String,
    pub velocity: String,
    /// The step's length, for files that do not record it.
    pub step_seconds: Option<f64>,
    /// σt·h above which a cell holds cloud.
    pub cell_depth: f64,
    /// Flat bases: world units either side of the median.
    pub base_tolerance: f64,
    pub view: View,
    /// The file's axes, units and density scale (the rest from its metadata).
    pub frame: FrameChoice,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            density: names::DENSITY.into(),
            velocity: names::VELOCITY.into(),
            step_seconds: None,
            cell_depth: bases::DEFAULT_CELL_DEPTH,
            base_tolerance: DEFAULT_BASE_TOLERANCE,
            frame: FrameChoice::default(),
            view: View::default(),
        }
    }
}

/// The bounds of a step's length (those of `simulation.step_seconds`).
pub const STEP_SECONDS_RANGE: (f64, f64) = (1e-6, 1e9);

impl Options {
    /// Refuses values no measure can use, naming the option.
    pub fn check(&self) -> anyhow::Result<()> {
        if let Some(s) = self.step_seconds {
            check_step_seconds(s).map_err(|e| anyhow::anyhow!("--step-seconds {e}"))?;
        }
        anyhow::ensure!(
            self.cell_depth.is_finite() && self.cell_depth > 0.0 && self.cell_depth <= 1e6,
            "--cell-depth must be above 0 and at most 1e6, got {}",
            self.cell_depth
        );
        anyhow::ensure!(
            self.base_tolerance.is_finite() && self.base_tolerance >= 0.0 && self.base_tolerance <= 1e12,
            "--base-tolerance must be between 0 and 1e12 world units, got {}",
            self.base_tolerance
        );
        Ok(())
    }
}

/// A step's length is finite and within [`STEP_SECONDS_RANGE`].
pub fn check_step_seconds(s: f64) -> Result<(), String> {
    let (lo, hi) = STEP_SECONDS_RANGE;
    if s.is_finite() && (lo..=hi).contains(&s) {
        Ok(())
    } else {
        Err(format!("must be between {lo} and {hi} seconds, got {s}"))
    }
}

/// The step's length and where it came from.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Step {
    pub seconds: f64,
    /// "metadata cml_step_seconds" or "--step-seconds".
    pub source: String,
}

/// The grids a report is made of; `Err` holds why a grid is missing.
pub struct Inputs<'a> {
    pub density: Result<&'a ScalarGrid, String>,
    /// The file's index of the density grid's cell (0, 0, 0).
    pub density_origin: [i32; 3],
    pub velocity: Result<&'a VectorGrid, String>,
    pub velocity_origin: [i32; 3],
    pub step: Option<Step>,
    /// The lattice's side faces (the file's `cml_boundaries`).
    pub sides: divergence::Sides,
}

/// The side view's outline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Turrets {
    pub view: View,
    /// The projection's size in cells, the enlargement and the picture's size in pixels.
    pub projection: [usize; 2],
    pub enlargement: usize,
    pub picture: [usize; 2],
    /// Pixels with τ > 1.
    pub silhouette_pixels: usize,
    #[serde(flatten)]
    pub counting: outline::BoxCounting,
}

/// Net ÷ gross upward flux at the base and per layer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Downdrafts {
    pub at_base: Measure<downdrafts::Layer>,
    pub layers: Vec<downdrafts::Layer>,
}

/// Whether each measure meets its goal; None where it is absent (or, for
/// the divergence, not in lattice units).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Goals {
    pub divergence: Option<bool>,
    pub downdrafts: Option<bool>,
    pub bases: Option<bool>,
    pub turrets: Option<bool>,
    pub field: Option<bool>,
}

/// Every measure of one file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub path: std::path::PathBuf,
    pub step: Option<Step>,
    pub divergence: Measure<divergence::Divergence>,
    pub downdrafts: Measure<Downdrafts>,
    pub bases: Measure<bases::Bases>,
    pub turrets: Measure<Turrets>,
    pub field: Measure<field::Field>,
    pub goals: Goals,
}

impl Report {
    /// Why each absent measure is absent (empty when all are present).
    pub fn absent(&self) -> Vec<(&'static str, &str)> {
        [
            ("divergence", self.divergence.reason()),
            ("downdrafts", self.downdrafts.reason()),
            ("bases", self.bases.reason()),
            ("turrets", self.turrets.reason()),
            ("field", self.field.reason()),
        ]
        .into_iter()
        .filter_map(|(n, r)| r.map(|r| (n, r)))
        .collect()
    }
    /// True when not one measure could be computed.
    pub fn is_empty(&self) -> bool {
        self.absent().len() == 5
    }
}

/// Every measure of `inputs` (in memory; [`measure_file`] reads a file for it).
pub fn measure(path: &std::path::Path, inputs: &Inputs, options: &Options) -> anyhow::Result<Report> {
    let bases = match inputs.density {
        Ok(d) => Measure::from_option(
            bases::measure(d, inputs.density_origin[2] as i64, options.cell_depth, options.base_tolerance),
            || format!("no column holds cloud (no cell with σt·h > {})", options.cell_depth),
        ),
        Err(ref why) => Measure::absent(why.clone()),
    };
    let divergence = match (&inputs.velocity, &inputs.step) {
        (Ok(v), Some(step)) => Measure::Present(divergence::measure(
            v,
            inputs.velocity_origin,
            step.seconds / v.voxel_size(),
            divergence::Units::PerStep,
            inputs.sides,
        )),
        (Ok(v), None) => Measure::Present(divergence::measure(
            v,
            inputs.velocity_origin,
            1.0 / v.voxel_size(),
            divergence::Units::PerSecond,
            inputs.sides,
        )),
        (Err(why), _) => Measure::absent(why.clone()),
    };
    let downdrafts = match inputs.velocity {
        Ok(v) => {
            let layers = downdrafts::layers(v, inputs.velocity_origin[2] as i64);
            let at_base = match bases.present() {
                None => Measure::absent(format!("no cloud base: {}", bases.reason().unwrap_or_default())),
                Some(b) => match downdrafts::layer_at(v, b.median_base) {
                    None => Measure::absent(format!(
                        "the cloud base (height {}) is outside the velocity grid",
                        b.median_base
                    )),
                    Some(k) if layers[k].ratio.is_none() => Measure::absent(format!(
                        "no air rises through the cloud base's layer (height {})",
                        layers[k].height
                    )),
                    Some(k) => Measure::Present(layers[k].clone()),
                },
            };
            Measure::Present(Downdrafts { at_base, layers })
        }
        Err(ref why) => Measure::absent(why.clone()),
    };
    let (turrets, field) = match inputs.density {
        Ok(d) => (turrets(d, options.view)?, top_view(d)),
        Err(ref why) => (Measure::absent(why.clone()), Measure::absent(why.clone())),
    };
    let goals = Goals {
        divergence: divergence
            .present()
            .filter(|d| d.units == divergence::Units::PerStep)
            .map(|d| d.max <= goals::DIVERGENCE_MAX),
        downdrafts: downdrafts
            .present()
            .and_then(|d| d.at_base.present())
            .and_then(|l| l.ratio)
            .map(|r| r <= goals::DOWNDRAFT_RATIO_MAX),
        bases: bases.present().map(|b| b.share_within >= goals::BASE_SHARE_MIN),
        turrets: turrets.present().map(|t| t.counting.dimension >= goals::TURRET_DIMENSION_MIN),
        field: field
            .present()
            .map(|f| f.count >= goals::FIELD_COUNT_MIN && f.largest_over_median >= goals::FIELD_RATIO_MIN),
    };
    Ok(Report {
        path: path.to_path_buf(),
        step: inputs.step.clone(),
        divergence,
        downdrafts,
        bases,
        turrets,
        field,
        goals,
    })
}

/// The side view: τ along the view, enlarged to at least [`MIN_SIDE_ROWS`]
/// rows, τ > 1, and its outline's box-counting dimension.
fn turrets(density: &ScalarGrid, view: View) -> anyhow::Result<Measure<Turrets>> {
    let tau = image::optical_depth(density, view.axis);
    let factor = image::enlargement(tau.height, MIN_SIDE_ROWS);
    let picture = match image::resample_bilinear(&tau, factor) {
        Ok(p) => p,
        Err(e) => return Ok(Measure::absent(format!("side view: {e:#}"))),
    };
    let silhouette = picture.above(SILHOUETTE_DEPTH);
    let silhouette_pixels = silhouette.count();
    if silhouette_pixels == 0 {
        return Ok(Measure::absent(format!(
            "the side view along {view} has no pixel with τ > {SILHOUETTE_DEPTH}"
        )));
    }
    let smallest = outline::SMALLEST_BOX_VOXELS * factor;
    Ok(Measure::from_option(outline::dimension(&silhouette, smallest), || {
        format!(
            "the side view along {view} ({}x{} pixels, {} per voxel) is too small for box sides of two voxels..its height/{}",
            picture.width,
            picture.height,
            factor,
            outline::MAX_BOX_DIVISOR
        )
    })
    .map(|counting| Turrets {
        view,
        projection: [tau.width, tau.height],
        enlargement: factor,
        picture: [picture.width, picture.height],
        silhouette_pixels,
        counting,
    }))
}

/// The top view: τ along z > 1, its 8-connected clouds.
fn top_view(density: &ScalarGrid) -> Measure<field::Field> {
    let silhouette = image::optical_depth(density, 2).above(SILHOUETTE_DEPTH);
    let h = density.voxel_size();
    Measure::from_option(field::measure(&silhouette, h * h), || {
        format!("the top view has no pixel with τ > {SILHOUETTE_DEPTH}")
    })
}
