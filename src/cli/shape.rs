//! `cumulus shape`: the shape measures of `.vdb` files (divergence,
//! downdrafts, flat bases, turrets, a field of clouds), as text or JSON.

use crate::grid::names;
use std::fmt::Write;
use std::path::PathBuf;

use anyhow::Result;

use super::{print_json, InputFrameArgs};
use crate::shape::{self, divergence::Units, goals, Measure, Options, Report, View};

#[derive(clap::Args)]
pub struct Args {
    /// The .vdb files (cumulus's or another tool's)
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Print JSON instead of text (with the flux of every layer)
    #[arg(long)]
    json: bool,
    /// The grid holding σt (1/world-unit)
    #[arg(long, value_name = "NAME", default_value = names::DENSITY)]
    density: String,
    /// The velocity grid (world units per second)
    #[arg(long, value_name = "NAME", default_value = names::VELOCITY)]
    velocity: String,
    /// Length of a simulation step, for files without cml_step_seconds metadata; without
    /// either the divergence is in 1/s
    #[arg(long, value_name = "SECONDS")]
    step_seconds: Option<f64>,
    /// A cell holds cloud when its optical depth across, σt·voxel size, exceeds this
    #[arg(long, value_name = "DEPTH", default_value_t = shape::bases::DEFAULT_CELL_DEPTH)]
    cell_depth: f64,
    /// Flat bases: world units either side of the median base
    #[arg(long, value_name = "DISTANCE", default_value_t = shape::DEFAULT_BASE_TOLERANCE)]
    base_tolerance: f64,
    /// The side view's axis: x, y, +x, -x, +y or -y
    #[arg(long, value_name = "AXIS", default_value = "-y", allow_hyphen_values = true)]
    view: View,
    #[command(flatten)]
    input_frame: InputFrameArgs,
}

pub fn run(a: &Args) -> Result<()> {
    let options = Options {
        density: a.density.clone(),
        velocity: a.velocity.clone(),
        step_seconds: a.step_seconds,
        cell_depth: a.cell_depth,
        base_tolerance: a.base_tolerance,
        view: a.view,
        frame: a.input_frame.choice(),
    };
    options.check()?;
    let reports = a.files.iter().map(|f| shape::measure_file(f, &options)).collect::<Result<Vec<_>>>()?;
    if a.json {
        print_json(&reports)
    } else {
        print!("{}", reports.iter().map(to_text).collect::<String>());
        Ok(())
    }
}

fn verdict(met: Option<bool>) -> &'static str {
    match met {
        Some(true) => "met",
        Some(false) => "not met",
        None => "not judged",
    }
}

fn to_text(r: &Report) -> String {
    let mut out = format!("{}:\n", r.path.display());
    let absent = |out: &mut String, what: &str, why: &str| {
        let _ = writeln!(out, "  {what}: absent ({why})");
    };
    match &r.divergence {
        Measure::Present(d) => {
            let units = match (d.units, &r.step) {
                (Units::PerStep, Some(s)) => format!("1/step (step {} s from {})", s.seconds, s.source),
                _ => "1/s (no step length: give --step-seconds for lattice units)".to_string(),
            };
            let _ = writeln!(
                out,
                "  divergence: max |div v| {:.3e} at voxel {:?}, mean {:.3e}, {units}; goal max <= {:e}: {}",
                d.max,
                d.max_voxel,
                d.mean,
                goals::DIVERGENCE_MAX,
                verdict(r.goals.divergence)
            );
            let _ = writeln!(out, "    stencil: {}", d.stencil);
        }
        Measure::Absent { absent: why } => absent(&mut out, "divergence", why),
    }
    match &r.downdrafts {
        Measure::Present(d) => match &d.at_base {
            Measure::Present(l) => {
                let _ = writeln!(
                    out,
                    "  downdrafts: net / gross upward flux at the cloud base (layer {}, height {}) {:.3}; goal <= {}: {}",
                    l.layer,
                    l.height,
                    l.ratio.unwrap_or(f64::NAN),
                    goals::DOWNDRAFT_RATIO_MAX,
                    verdict(r.goals.downdrafts)
                );
            }
            Measure::Absent { absent: why } => absent(&mut out, "downdrafts at the cloud base", why),
        },
        Measure::Absent { absent: why } => absent(&mut out, "downdrafts", why),
    }
    match &r.bases {
        Measure::Present(b) => {
            let _ = writeln!(
                out,
                "  flat bases: {} of {} columns hold cloud (sigma_t*h > {}); median base {} (lowest {}, highest {}); {:.3} within +-{} of it; goal >= {}: {}",
                b.cloudy_columns,
                b.columns,
                b.cell_depth,
                b.median_base,
                b.lowest_base,
                b.highest_base,
                b.share_within,
                b.tolerance,
                goals::BASE_SHARE_MIN,
                verdict(r.goals.bases)
            );
        }
        Measure::Absent { absent: why } => absent(&mut out, "flat bases", why),
    }
    match &r.turrets {
        Measure::Present(t) => {
            let c = &t.counting;
            let _ = writeln!(
                out,
                "  turrets: box-counting dimension {:.3} of the outline of the side view along {} (tau > 1, {}x{} pixels, x{} bilinear, boxes {}..{}); goal >= {}: {}",
                c.dimension,
                t.view,
                t.picture[0],
                t.picture[1],
                t.enlargement,
                c.box_sizes.first().unwrap_or(&0),
                c.box_sizes.last().unwrap_or(&0),
                goals::TURRET_DIMENSION_MIN,
                verdict(r.goals.turrets)
            );
        }
        Measure::Absent { absent: why } => absent(&mut out, "turrets", why),
    }
    match &r.field {
        Measure::Present(f) => {
            let _ = writeln!(
                out,
                "  field: {} clouds in the top view (tau > 1, {}-connected), largest {:.4e}, median {:.4e} world units^2, largest / median {:.2}; goal >= {} clouds and >= {}: {}",
                f.count,
                f.connectivity,
                f.largest,
                f.median,
                f.largest_over_median,
                goals::FIELD_COUNT_MIN,
                goals::FIELD_RATIO_MIN,
                verdict(r.goals.field)
            );
        }
        Measure::Absent { absent: why } => absent(&mut out, "field", why),
    }
    out
}
