//! `cumulus shape` and its measures against shapes whose answers are known:
//! the box-counting dimension of a disc (1) and of a Koch snowflake
//! (log 4 / log 3), the divergence of linear fields, the bases of a box and
//! of a tilted slab, the downdraft ratio of an updraft beside a downdraft,
//! the clouds of separated spheres, and a real `.vdb` through the command.

use crate::common;

use std::path::Path;

use common::{assert_clean_failure, cumulus, stderr, stdout};
use cumulus::grid::{Grid, Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use cumulus::shape::divergence::Sides::{self, Faces, Open, Periodic};
use cumulus::shape::image::Mask;
use cumulus::shape::{self, divergence, downdrafts, outline, Inputs, Measure, Options};
use cumulus::vdb::{self, WriteOptions};

/// Fills a `size`² mask from a closed polygon (pixel centres inside, even–odd rule, scanlines).
fn rasterise(polygon: &[(f64, f64)], size: usize) -> Mask {
    let mut data = vec![false; size * size];
    for r in 0..size {
        let y = r as f64 + 0.5;
        let mut xs: Vec<f64> = Vec::new();
        for n in 0..polygon.len() {
            let (a, b) = (polygon[n], polygon[(n + 1) % polygon.len()]);
            if (a.1 <= y) != (b.1 <= y) {
                xs.push(a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0));
            }
        }
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks(2) {
            let [x0, x1] = [pair[0], pair[1]];
            for c in 0..size {
                let x = c as f64 + 0.5;
                if x >= x0 && x < x1 {
                    data[c + size * r] = true;
                }
            }
        }
    }
    Mask { width: size, height: size, data }
}

/// The Koch snowflake after `levels` refinements, a triangle of side `side` centred at `centre`.
fn koch_snowflake(levels: usize, side: f64, centre: (f64, f64)) -> Vec<(f64, f64)> {
    let r = side / 3f64.sqrt();
    let mut pts: Vec<(f64, f64)> = (0..3)
        .map(|n| {
            let a = std::f64::consts::FRAC_PI_2 - n as f64 * 2.0 * std::f64::consts::PI / 3.0;
            (centre.0 + r * a.cos(), centre.1 + r * a.sin())
        })
        .collect();
    for _ in 0..levels {
        let mut next = Vec::with_capacity(pts.len() * 4);
        for n in 0..pts.len() {
            let (a, b) = (pts[n], pts[(n + 1) % pts.len()]);
            let d = ((b.0 - a.0) / 3.0, (b.1 - a.1) / 3.0);
            let p = (a.0 + d.0, a.1 + d.1);
            let q = (a.0 + 2.0 * d.0, a.1 + 2.0 * d.1);
            // The bump points outwards: the vertices run clockwise, so turn d by +60°.
            let (s, c) = (std::f64::consts::FRAC_PI_3.sin(), std::f64::consts::FRAC_PI_3.cos());
            let tip = (p.0 + d.0 * c - d.1 * s, p.1 + d.0 * s + d.1 * c);
            next.extend([a, p, tip, q]);
        }
        pts = next;
    }
    pts
}

#[test]
fn the_outline_of_a_disc_has_dimension_one() {
    let n = 1024;
    let polygon: Vec<(f64, f64)> = (0..4096)
        .map(|k| {
            let a = k as f64 / 4096.0 * std::f64::consts::TAU;
            (512.0 + 400.0 * a.cos(), 512.0 + 400.0 * a.sin())
        })
        .collect();
    let disc = rasterise(&polygon, n);
    let b = outline::dimension(&disc, 2).unwrap();
    assert_eq!(b.box_sizes, vec![2, 4, 8, 16, 32, 64, 128, 256]);
    eprintln!("disc: dimension {:.4}, counts {:?}", b.dimension, b.box_counts);
    assert!((b.dimension - 1.0).abs() <= 0.05, "disc: {b:?}");
}

#[test]
fn the_outline_of_a_koch_snowflake_has_dimension_log4_over_log3() {
    let flake = koch_snowflake(7, 700.0, (512.0, 512.0));
    let mask = rasterise(&flake, 1024);
    // The snowflake's area is 8/5 of its triangle's.
    let triangle = 3f64.sqrt() / 4.0 * 700.0 * 700.0;
    let area = mask.count() as f64;
    assert!((area / (1.6 * triangle) - 1.0).abs() < 0.01, "area {area} vs {}", 1.6 * triangle);
    let b = outline::dimension(&mask, 2).unwrap();
    let want = 4f64.ln() / 3f64.ln();
    eprintln!("snowflake: dimension {:.4} (log 4/log 3 = {want:.4}), counts {:?}", b.dimension, b.box_counts);
    assert!((b.dimension - want).abs() <= 0.06, "snowflake: {:.4} vs {want:.4}: {b:?}", b.dimension);
}

/// A snowflake drawn one value per pixel at 128 pixels and enlarged ×8
/// bilinearly: counted from one original pixel up it keeps its dimension;
/// counted from 2 pixels of the enlargement, the interpolation's smooth
/// curve below a pixel pulls it down. (A binary raster holds edges down to
/// a pixel; a smooth field sampled at voxels does not, which is why the
/// side view counts from two voxels: the test after the sphere's.)
#[test]
fn boxes_from_one_voxel_up_see_through_the_enlargement() {
    let flake = koch_snowflake(5, 88.0, (64.0, 64.0));
    let small = rasterise(&flake, 128);
    let values = cumulus::shape::image::Image {
        width: small.width,
        height: small.height,
        data: small.data.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect(),
    };
    let big = cumulus::shape::image::resample_bilinear(&values, 8).unwrap().above(0.5);
    let want = 4f64.ln() / 3f64.ln();
    let from_voxel = outline::dimension(&big, 8).unwrap();
    let from_two = outline::dimension(&big, 2).unwrap();
    eprintln!(
        "enlarged snowflake: {:.4} from a voxel ({:?}), {:.4} from 2 pixels ({:?})",
        from_voxel.dimension, from_voxel.box_sizes, from_two.dimension, from_two.box_sizes
    );
    assert!((from_voxel.dimension - want).abs() <= 0.08, "{from_voxel:?}");
    assert!(from_two.dimension < from_voxel.dimension - 0.05, "{from_two:?} vs {from_voxel:?}");
}

fn vector_grid(dims: [usize; 3], h: f64, f: impl Fn(usize, usize, usize) -> [f32; 3]) -> VectorGrid {
    let mut g = Grid::new(dims, h, [0.0; 3]).unwrap();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                g.set(i, j, k, f(i, j, k));
            }
        }
    }
    g
}

fn scalar_grid(
    dims: [usize; 3],
    h: f64,
    origin: [f64; 3],
    f: impl Fn(usize, usize, usize) -> f32,
) -> ScalarGrid {
    let mut g = Grid::new(dims, h, origin).unwrap();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                g.set(i, j, k, f(i, j, k));
            }
        }
    }
    g
}

#[test]
fn the_divergence_of_linear_fields_is_exact_inside_and_at_the_faces() {
    let dims = [7, 6, 5];
    let free = vector_grid(dims, 1.0, |i, j, k| [i as f32, j as f32, -2.0 * k as f32]);
    let d = divergence::measure(&free, [0; 3], 1.0, divergence::Units::PerStep, Faces);
    assert_eq!((d.max, d.mean, d.cells), (0.0, 0.0, 7 * 6 * 5));
    let stretch = vector_grid(dims, 1.0, |i, _, _| [i as f32, 0.0, 0.0]);
    for (i, j, k) in [(0, 0, 0), (3, 2, 1), (6, 5, 4)] {
        assert_eq!(divergence::divergence_at(&stretch, i, j, k, Faces), 1.0);
    }
    let d = divergence::measure(&stretch, [0; 3], 1.0, divergence::Units::PerStep, Faces);
    assert_eq!((d.max, d.mean), (1.0, 1.0));
    // World units per second: v_x = c·x with x = h·i is c per second;
    // times a step of 4 s, 4c per step. Here c = 0.5 (h = 2, v_x = i).
    let world = vector_grid(dims, 2.0, |i, _, _| [i as f32, 0.0, 0.0]);
    let per_step = divergence::measure(&world, [0; 3], 4.0 / 2.0, divergence::Units::PerStep, Faces);
    assert_eq!(per_step.max, 2.0);
    // A quadratic shows the stencil: central inside ((i+1)² − (i−1)²)/2 = 2i, one-sided at the ends.
    let square = vector_grid([5, 1, 1], 1.0, |i, _, _| [(i * i) as f32, 0.0, 0.0]);
    let at: Vec<f64> = (0..5).map(|i| divergence::divergence_at(&square, i, 0, 0, Faces)).collect();
    assert_eq!(at, vec![1.0, 2.0, 4.0, 6.0, 7.0]);
    let d = divergence::measure(&square, [10, 20, 30], 1.0, divergence::Units::PerStep, Faces);
    assert_eq!(d.max_voxel, [14, 20, 30]);
}

#[test]
fn periodic_sides_wrap_the_stencil_and_open_sides_leave_out_their_cells() {
    // A sawtooth v_x = i: one-sided at the faces it is 1 everywhere; round a
    // periodic x the first cell sees (1 − (n−1))/2 and the last (0 − (n−2))/2.
    let dims = [6, 4, 3];
    let saw = vector_grid(dims, 1.0, |i, _, _| [i as f32, 0.0, 0.0]);
    assert_eq!(divergence::divergence_at(&saw, 0, 1, 1, Periodic), -2.0);
    assert_eq!(divergence::divergence_at(&saw, 5, 1, 1, Periodic), -2.0);
    assert_eq!(divergence::divergence_at(&saw, 3, 1, 1, Periodic), 1.0);
    // z never wraps: the ground and the top are walls.
    let up = vector_grid(dims, 1.0, |_, _, k| [0.0, 0.0, k as f32]);
    assert_eq!(divergence::divergence_at(&up, 2, 2, 0, Periodic), 1.0);
    let open = divergence::measure(&saw, [0; 3], 1.0, divergence::Units::PerStep, Open);
    assert_eq!((open.cells, open.max), (4 * 2 * 3, 1.0));
    for (value, sides) in
        [(Some("periodic"), Periodic), (Some("open"), Open), (Some("walls"), Faces), (None, Faces)]
    {
        assert_eq!(Sides::from_metadata(value), sides);
    }
}

fn options() -> Options {
    Options::default()
}

fn report_of(density: Option<&ScalarGrid>, velocity: Option<&VectorGrid>) -> shape::Report {
    let inputs = Inputs {
        density: density.ok_or_else(|| "no density".to_string()),
        density_origin: [0; 3],
        velocity: velocity.ok_or_else(|| "no velocity".to_string()),
        velocity_origin: [0; 3],
        step: None,
        sides: Faces,
    };
    shape::measure(Path::new("memory"), &inputs, &options()).unwrap()
}

#[test]
fn a_box_cloud_has_a_flat_base_and_a_tilted_slab_the_share_it_should() {
    // A box: every cloudy column's base is layer 3.
    let boxed = scalar_grid([12, 10, 10], 50.0, [0.0, 0.0, 100.0], |i, j, k| {
        if (2..9).contains(&i) && (3..7).contains(&j) && (3..8).contains(&k) {
            0.01
        } else {
            0.0
        }
    });
    let r = report_of(Some(&boxed), None);
    let b = r.bases.present().unwrap();
    assert_eq!((b.cloudy_columns, b.columns), (7 * 4, 120));
    assert_eq!((b.median_layer, b.median_base, b.share_within), (3, 250.0, 1.0));
    assert_eq!(r.goals.bases, Some(true));
    // A slab whose base climbs one layer every 4 columns: bases 0..9, 4·ny columns each.
    // The lower median of 160 bases is layer 4; ±100 m at 50 m cells is ±2 layers,
    // layers 2..=6: 5 of 10.
    let slab = scalar_grid(
        [40, 4, 20],
        50.0,
        [0.0; 3],
        |i, _, k| if k >= i / 4 && k < i / 4 + 5 { 1.0 } else { 0.0 },
    );
    let b = report_of(Some(&slab), None).bases.present().cloned().unwrap();
    assert_eq!((b.cloudy_columns, b.median_layer, b.lowest_base, b.highest_base), (160, 4, 0.0, 450.0));
    assert_eq!(b.share_within, 0.5);
    // A thinner threshold than the haze: σt·h = 0.5 is not cloud at --cell-depth 1.
    let opts = Options { cell_depth: 1.0, ..options() };
    assert!(shape::bases::measure(&boxed, 0, opts.cell_depth, 100.0).is_none());
}

#[test]
fn the_downdraft_ratio_of_an_updraft_beside_a_downdraft() {
    // A quarter of the columns rise at 3, the rest sink at 0.5:
    // net = N(3/4 − 3/8), gross = 3N/4, ratio 1/2. The top layer only rises: 1.
    let dims = [16, 8, 6];
    let v = vector_grid(dims, 50.0, |i, _, k| {
        let w = if k == 5 || i < 4 { 3.0 } else { -0.5 };
        [0.0, 0.0, w]
    });
    let layers = downdrafts::layers(&v, 0);
    assert_eq!(layers.len(), 6);
    for l in &layers[..5] {
        assert_eq!((l.net, l.gross, l.ratio), (3.0 * 32.0 - 0.5 * 96.0, 96.0, Some(0.5)));
    }
    assert_eq!(layers[5].ratio, Some(1.0));
    // The cloud base picks the layer: a cloud from layer 2 up.
    let cloud = scalar_grid(dims, 50.0, [0.0; 3], |i, j, k| if i > 4 && j > 2 && k >= 2 { 1.0 } else { 0.0 });
    let r = report_of(Some(&cloud), Some(&v));
    let d = r.downdrafts.present().unwrap();
    let at = d.at_base.present().unwrap();
    assert_eq!((at.layer, at.height, at.ratio), (2, 100.0, Some(0.5)));
    assert_eq!(r.goals.downdrafts, Some(false));
    // Without density the per-layer fluxes remain, the base's is absent.
    let r = report_of(None, Some(&v));
    let d = r.downdrafts.present().unwrap();
    assert!(d.at_base.reason().unwrap().contains("no cloud base"), "{:?}", d.at_base);
    assert_eq!(d.layers.len(), 6);
    // The divergence is there, in 1/s without a step.
    assert_eq!(r.divergence.present().unwrap().units, divergence::Units::PerSecond);
    assert_eq!(r.goals.divergence, None);
}

#[test]
fn separated_spheres_are_as_many_clouds_of_their_sizes() {
    // Spheres of radius r (cells) at integer centres, σt·h = 10 per cell, so every
    // column that meets a sphere has τ > 1: its footprint is the disc i² + j² ≤ r².
    let radii = [2usize, 3, 3, 4, 5, 6, 8, 2, 9];
    let h = 25.0;
    let (nx, ny, nz) = (200, 40, 24);
    let centres: Vec<(usize, usize, usize)> =
        radii.iter().enumerate().map(|(n, _)| (11 + 22 * n, 20, 12)).collect();
    let density = scalar_grid([nx, ny, nz], h, [0.0; 3], |i, j, k| {
        let inside = radii.iter().zip(&centres).any(|(&r, &(ci, cj, ck))| {
            let d2 = |a: usize, b: usize| (a as i64 - b as i64).pow(2);
            d2(i, ci) + d2(j, cj) + d2(k, ck) <= (r * r) as i64
        });
        if inside {
            (10.0 / h) as f32
        } else {
            0.0
        }
    });
    let disc = |r: usize| {
        let r = r as i64;
        (-r..=r).flat_map(|a| (-r..=r).map(move |b| (a, b))).filter(|(a, b)| a * a + b * b <= r * r).count()
    };
    let mut want: Vec<f64> = radii.iter().map(|&r| disc(r) as f64 * h * h).collect();
    want.sort_by(|a, b| b.total_cmp(a));
    let r = report_of(Some(&density), None);
    let f = r.field.present().unwrap();
    assert_eq!((f.count, f.connectivity), (radii.len(), 8));
    assert_eq!(f.areas, want);
    assert_eq!(f.median, want[radii.len() / 2]);
    assert_eq!(f.largest_over_median, want[0] / want[radii.len() / 2]);
    assert_eq!(r.goals.field, Some(true), "9 clouds, the largest {} × the median", f.largest_over_median);
    // And the side view of nine spheres has turrets of a kind: round, dimension near 1.
    let t = r.turrets.present().unwrap();
    eprintln!(
        "spheres' side view: dimension {:.4}, counts {:?}",
        t.counting.dimension, t.counting.box_counts
    );
    assert!(t.picture[1] >= 256 && t.enlargement == 11, "{t:?}");
    assert!((t.counting.dimension - 1.0).abs() < 0.15, "{t:?}");
}

/// A 16×16×12 lattice of 2 m cells: a box cloud over layers 3..8, and
/// v = (i, 0, w) world units per second with w = 3 in the first four
/// columns of x and −0.5 elsewhere; a step of 2 s.
fn write_test_file(path: &Path, density_nan: bool, step: Option<Meta>) {
    let (dims, h) = ([16, 16, 12], 2.0);
    let mut density = scalar_grid(dims, h, [0.0; 3], |i, j, k| {
        if (4..12).contains(&i) && (4..12).contains(&j) && (3..9).contains(&k) {
            1.0
        } else {
            0.0
        }
    });
    if density_nan {
        density.set(5, 6, 7, f32::NAN);
    }
    let velocity = vector_grid(dims, h, |i, _, _| [i as f32, 0.0, if i < 4 { 3.0 } else { -0.5 }]);
    let mut meta = Metadata::new();
    meta.insert("lattice_size".into(), Meta::Vec3([16.0, 16.0, 12.0]));
    if let Some(s) = step {
        meta.insert("cml_step_seconds".into(), s);
    }
    let grids = [NamedGrid::fog("density", density), NamedGrid::vector("velocity", velocity)];
    let options = WriteOptions { allow_nonfinite: density_nan, ..Default::default() };
    vdb::write(path, &grids, &meta, &options).unwrap();
}

#[test]
fn the_command_measures_a_real_vdb() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cloud.vdb");
    write_test_file(&path, false, Some(Meta::Float(2.0)));
    let o = cumulus(&["shape", "--json", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let r = &json[0];
    // u = v·step/h = (i, 0, ·): a divergence of 1 per step in every cell of the lattice.
    assert_eq!(r["step"]["seconds"], 2.0);
    assert_eq!(r["step"]["source"], "metadata cml_step_seconds");
    assert_eq!(r["divergence"]["units"], "per_step");
    assert_eq!(r["divergence"]["max"], 1.0);
    assert_eq!(r["divergence"]["mean"], 1.0);
    assert_eq!(r["divergence"]["cells"], 16 * 16 * 12);
    assert_eq!(r["goals"]["divergence"], false);
    assert_eq!(r["bases"]["cloudy_columns"], 64);
    assert_eq!(r["bases"]["median_layer"], 3);
    assert_eq!(r["bases"]["median_base"], 6.0);
    assert_eq!(r["bases"]["share_within"], 1.0);
    // 4 columns of x rise at 3, 12 sink at 0.5: net 6·16, gross 12·16.
    assert_eq!(r["downdrafts"]["at_base"]["ratio"], 0.5);
    assert_eq!(r["downdrafts"]["at_base"]["layer"], 3);
    assert_eq!(r["downdrafts"]["layers"].as_array().unwrap().len(), 12);
    assert_eq!(r["field"]["count"], 1);
    assert_eq!(r["field"]["areas"][0], 8.0 * 8.0 * 4.0);
    // The box's side view is 8 + 2 cells wide and 6 + 2 tall: boxes of 2
    // voxels and up to a quarter of its height leave one side, no slope.
    let absent = r["turrets"]["absent"].as_str().unwrap();
    assert!(
        absent.contains("along -y (320x256 pixels, 32 per voxel)") && absent.contains("two voxels"),
        "{absent}"
    );

    // The text says the same, and a step from the command line is used only without metadata.
    let o = cumulus(&["shape", path.to_str().unwrap(), "--step-seconds", "7", "--view", "+x"]);
    let text = stdout(&o);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(text.contains("max |div v| 1.000e0"), "{text}");
    assert!(text.contains("from metadata cml_step_seconds"), "{text}");
    assert!(text.contains("flat bases: 64 of 100 columns"), "{text}");
    assert!(text.contains("along +x"), "{text}");

    let bare = dir.path().join("bare.vdb");
    write_test_file(&bare, false, None);
    let o = cumulus(&["shape", "--json", bare.to_str().unwrap(), "--step-seconds", "4"]);
    let json: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(json[0]["step"]["source"], "--step-seconds");
    assert_eq!(json[0]["divergence"]["max"], 2.0);
    let o = cumulus(&["shape", bare.to_str().unwrap()]);
    assert!(stdout(&o).contains("1/s (no step length"), "{}", stdout(&o));
}

#[test]
fn missing_grids_are_absent_and_bad_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    // Density alone: the velocity's measures are absent, the rest are there.
    let only = dir.path().join("only_density.vdb");
    let d = scalar_grid([8, 8, 8], 1.0, [0.0; 3], |i, _, k| if i > 2 && k > 1 { 5.0 } else { 0.0 });
    vdb::write(&only, &[NamedGrid::fog("density", d.clone())], &Metadata::new(), &WriteOptions::default())
        .unwrap();
    let o = cumulus(&["shape", "--json", only.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let absent = json[0]["divergence"]["absent"].as_str().unwrap();
    assert!(absent.contains("no grid 'velocity'") && absent.contains("density"), "{absent}");
    assert!(json[0]["downdrafts"]["absent"].is_string());
    assert_eq!(json[0]["bases"]["share_within"], 1.0);

    // Neither grid: an error naming what the file holds.
    let other = dir.path().join("other.vdb");
    vdb::write(&other, &[NamedGrid::fog("smoke", d)], &Metadata::new(), &WriteOptions::default()).unwrap();
    let o = cumulus(&["shape", other.to_str().unwrap()]);
    assert_clean_failure(&o, &["neither a 'density' nor a 'velocity'", "smoke"]);
    // ... unless told which grid holds σt.
    let o = cumulus(&["shape", other.to_str().unwrap(), "--density", "smoke"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // A NaN voxel is refused with the voxel named.
    let nan = dir.path().join("nan.vdb");
    write_test_file(&nan, true, Some(Meta::Float(2.0)));
    let o = cumulus(&["shape", nan.to_str().unwrap()]);
    assert_clean_failure(&o, &["grid 'density'", "NaN", "(5, 6, 7)"]);

    // A step length in the metadata that is no length.
    let bad = dir.path().join("bad_step.vdb");
    write_test_file(&bad, false, Some(Meta::Float(-1.0)));
    assert_clean_failure(&cumulus(&["shape", bad.to_str().unwrap()]), &["cml_step_seconds", "-1"]);
    let bad = dir.path().join("text_step.vdb");
    write_test_file(&bad, false, Some(Meta::String("5 s".into())));
    assert_clean_failure(&cumulus(&["shape", bad.to_str().unwrap()]), &["cml_step_seconds", "not a number"]);

    // Options out of range, an unknown view, a missing file.
    let good = only.to_str().unwrap();
    assert_clean_failure(&cumulus(&["shape", good, "--step-seconds", "NaN"]), &["--step-seconds"]);
    assert_clean_failure(&cumulus(&["shape", good, "--step-seconds", "1e12"]), &["--step-seconds"]);
    assert_clean_failure(&cumulus(&["shape", good, "--cell-depth", "0"]), &["--cell-depth"]);
    assert_clean_failure(&cumulus(&["shape", good, "--base-tolerance", "inf"]), &["--base-tolerance"]);
    let o = cumulus(&["shape", good, "--view", "z"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("a side view is along x, y"), "{}", stderr(&o));
    let missing = dir.path().join("missing.vdb");
    assert_clean_failure(&cumulus(&["shape", missing.to_str().unwrap()]), &["missing.vdb"]);
}

#[test]
fn shape_has_help() {
    let o = cumulus(&["shape", "--help"]);
    assert!(o.status.success());
    let text = stdout(&o);
    for word in [
        "--json",
        "--step-seconds",
        "--view",
        "--cell-depth",
        "--base-tolerance",
        "lattice units",
        "8-connected",
    ] {
        assert!(text.contains(word), "help lacks {word}:\n{text}");
    }
    let o = cumulus(&["--help"]);
    assert!(stdout(&o).contains("shape"), "{}", stdout(&o));
}

#[test]
fn an_empty_density_leaves_only_what_can_be_measured() {
    let empty = scalar_grid([4, 4, 4], 1.0, [0.0; 3], |_, _, _| 0.0);
    let r = report_of(Some(&empty), None);
    assert!(r.is_empty(), "{:?}", r.absent());
    assert!(matches!(r.field, Measure::Absent { .. }));
    assert!(r.bases.reason().unwrap().contains("no column holds cloud"));
}

/// [`outline::slope`] of ln N against ln(1/s) over the box sides up to `largest`.
fn slope_up_to(b: &outline::BoxCounting, largest: f64) -> f64 {
    let points: Vec<(f64, f64)> = (b.box_sizes.iter().zip(&b.box_counts))
        .filter(|(s, _)| **s as f64 <= largest)
        .map(|(&s, &n)| ((1.0 / s as f64).ln(), (n as f64).ln()))
        .collect();
    outline::slope(&points)
}

/// The outline of a sphere's slice displaced by the detail stage's fractal
/// noise (`detail.octaves` of gradient noise, `detail.gain` per octave,
/// lacunarity 2) has the dimension (3 − H)/2 of a level set of a field with
/// Hurst exponent H = −log2(gain) (Kondev & Henley 1995): 1.33 at gain 0.79,
/// 1.25 at 0.71. It holds where the noise, not the sphere, decides the level
/// set – displacements of about 0.4 of the largest octave (docs/conventions.md,
/// Detail beyond the lattice) – and for boxes within the octaves' sizes. Two
/// refinements: the largest octave 32 and 64 pixels across, its octaves down
/// to one pixel; the mean over four seeds.
#[test]
fn a_sphere_displaced_by_fractal_noise_has_the_outline_dimension_its_gain_predicts() {
    use cumulus::noise;
    use rayon::prelude::*;
    let n = 512usize;
    let mut by_gain = Vec::new();
    for gain in [0.79f64, 0.71] {
        let predicted = (3.0 + gain.ln() / 2f64.ln()) / 2.0;
        for octave_pixels in [32.0f64, 64.0] {
            let octaves = (octave_pixels as f64).log2() as usize;
            let norm = noise::amplitude_sum(octaves, gain);
            let fractal = |x: f64, y: f64, seed: u64| {
                let p = [x / octave_pixels, y / octave_pixels, 0.37];
                noise::octave_sum(octaves, gain, 2.0, p, |o, q| noise::gradient(seed + o as u64, q)) / norm
            };
            // The displacement's RMS, in units of the largest octave: 0.4.
            let rms = ((0..4096)
                .map(|m| fractal((m % 64) as f64 * 8.0, (m / 64) as f64 * 8.0, 1).powi(2))
                .sum::<f64>()
                / 4096.0)
                .sqrt();
            let (centre, radius) = (n as f64 / 2.0, 0.3 * n as f64);
            let dims: Vec<f64> = (2..6u64)
                .map(|seed| {
                    let data = (0..n * n)
                        .into_par_iter()
                        .map(|m| {
                            let (x, y) = ((m % n) as f64, (m / n) as f64);
                            let r = ((x - centre).powi(2) + (y - centre).powi(2)).sqrt();
                            (radius - r) / octave_pixels + 0.4 / rms * fractal(x, y, seed) > 0.0
                        })
                        .collect();
                    let b = outline::dimension(&Mask { width: n, height: n, data }, 1).unwrap();
                    slope_up_to(&b, octave_pixels / 2.0)
                })
                .collect();
            let mean = dims.iter().sum::<f64>() / dims.len() as f64;
            println!("gain {gain}, largest octave {octave_pixels} px: D {dims:.3?}, mean {mean:.3}, predicted {predicted:.3}");
            assert!(
                (mean - predicted).abs() <= 0.05,
                "gain {gain}, {octave_pixels} px: {mean:.3} vs {predicted:.3}"
            );
            by_gain.push(mean);
        }
    }
    // The gain, not chance, sets it: the rougher noise measures rougher at both refinements.
    assert!(by_gain[0] > by_gain[2] + 0.03 && by_gain[1] > by_gain[3] + 0.03, "{by_gain:?}");
}

/// A sampled field cannot hold an outline rougher than its samples: below
/// about two voxels the outline of τ > 1 is the bilinear interpolation's,
/// smooth by construction, and boxes that small pull the dimension towards
/// 1 (docs/conventions.md, Turrets). The same fractal sphere as above
/// (gain 0.79, largest octave 64 pixels), measured exactly at every pixel
/// and sampled at voxels of 4 pixels then enlarged as `cumulus shape` does:
/// from two voxels up the sampled outline measures what the exact one
/// does; from one voxel up it measures far smoother.
#[test]
fn below_two_voxels_a_sampled_outline_measures_smooth() {
    use cumulus::noise;
    use cumulus::shape::image::{resample_bilinear, Image};
    use rayon::prelude::*;
    let (n, voxel, gain, octave_pixels) = (512usize, 4usize, 0.79f64, 64.0f64);
    // Octaves down to two voxels, the finest a grid of these voxels holds.
    let octaves = (octave_pixels / (2 * voxel) as f64).log2() as usize + 1;
    let norm = noise::amplitude_sum(octaves, gain);
    let (centre, radius) = (n as f64 / 2.0, 0.3 * n as f64);
    let field = |x: f64, y: f64, seed: u64| {
        let p = [x / octave_pixels, y / octave_pixels, 0.37];
        let f = noise::octave_sum(octaves, gain, 2.0, p, |o, q| noise::gradient(seed + o as u64, q)) / norm;
        let r = ((x - centre).powi(2) + (y - centre).powi(2)).sqrt();
        // RMS displacement about 0.4 of the largest octave, as above.
        (radius - r) / octave_pixels + 2.4 * f
    };
    let slope = |b: &outline::BoxCounting, lo: usize, hi: usize| {
        let points: Vec<(f64, f64)> = (b.box_sizes.iter().zip(&b.box_counts))
            .filter(|(s, _)| (lo..=hi).contains(*s))
            .map(|(&s, &c)| ((1.0 / s as f64).ln(), (c as f64).ln()))
            .collect();
        outline::slope(&points)
    };
    let (mut exact, mut from_two, mut from_one) = (0.0, 0.0, 0.0);
    let seeds = 2..6u64;
    for seed in seeds.clone() {
        let data =
            (0..n * n).into_par_iter().map(|m| field((m % n) as f64, (m / n) as f64, seed) > 0.0).collect();
        let b = outline::dimension(&Mask { width: n, height: n, data }, 1).unwrap();
        exact += slope(&b, 2 * voxel, 8 * voxel);
        let v = n / voxel;
        let at = |c: usize| (c * voxel) as f64 + (voxel as f64 - 1.0) / 2.0;
        let samples = Image {
            width: v,
            height: v,
            data: (0..v * v).map(|m| field(at(m % v), at(m / v), seed) as f32).collect(),
        };
        let picture = resample_bilinear(&samples, voxel).unwrap();
        let b = outline::dimension(&picture.above(0.0), voxel).unwrap();
        from_two += slope(&b, 2 * voxel, 8 * voxel);
        from_one += slope(&b, voxel, 4 * voxel);
    }
    let k = seeds.count() as f64;
    let (exact, from_two, from_one) = (exact / k, from_two / k, from_one / k);
    println!("exact {exact:.3}, sampled from two voxels {from_two:.3}, from one {from_one:.3}");
    assert!((from_two - exact).abs() <= 0.05, "from two voxels {from_two:.3} vs exact {exact:.3}");
    assert!(from_one < exact - 0.1, "from one voxel {from_one:.3} vs exact {exact:.3}");
}
