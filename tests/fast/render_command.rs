//! `cumulus render` and the preview stage of `cumulus run`, end to end:
//! real `.vdb` files in, PNG / EXR / `.cuspec` out.

use crate::common;

use common::{assert_clean_failure, cumulus, files_in, stderr, stdout};
use cumulus::grid::{self, Metadata, NamedGrid};
use cumulus::light::accuracy;
use cumulus::render::picture;
use cumulus::vdb::{self, WriteOptions};

fn write_density(path: &std::path::Path, grid: cumulus::grid::ScalarGrid, name: &str) {
    vdb::write(path, &[NamedGrid::fog(name, grid)], &Metadata::new(), &WriteOptions::default()).unwrap();
}

/// A lit 12³ sphere, written by `cumulus light`.
fn lit_sphere(dir: &std::path::Path) -> std::path::PathBuf {
    let (bare, lit) = (dir.join("bare.vdb"), dir.join("lit.vdb"));
    write_density(&bare, accuracy::sphere(12, 6.0), "density");
    let o = cumulus(&["light", bare.to_str().unwrap(), lit.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    lit
}

#[test]
fn render_writes_frames_spectra_and_an_orbit() {
    let dir = tempfile::tempdir().unwrap();
    let lit = lit_sphere(dir.path());
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let o = cumulus(&[
        "render",
        lit.to_str().unwrap(),
        "-o",
        &p("view.exr"),
        "--size",
        "64x48",
        "--direction",
        "0.3,1,-0.2",
        "--save-spectra",
        &p("cloud.cuspec"),
        "--reference",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(report["image"], serde_json::json!([64, 48]));
    assert!(report["median_frame_seconds"].as_f64().unwrap() > 0.0);
    // σt, 9 SH volumes for each of 3 light components, the unscattered sun.
    assert_eq!(report["spectra"][0]["volumes"], 1 + 3 * 9 + 1);
    let diff = report["reference_difference"]["relative_rmse"].as_f64().unwrap();
    println!("12³ sphere, 64x48: relative RMSE against the ray-marched reference {diff:.3}");
    assert!(diff < 0.25, "the preview is far from the reference: {diff}");

    let frame = picture::read_exr(&dir.path().join("view.exr")).unwrap();
    let reference = picture::read_exr(&dir.path().join("view_reference.exr")).unwrap();
    assert_eq!((frame.width, frame.height), (64, 48));
    // The corners see the sky behind (the scene's background) exactly; the
    // centre sees the cloud, which is not the background.
    let background = [0.30f32, 0.36, 0.45];
    for px in [frame.rgb[0], frame.rgb[63], frame.rgb[64 * 47]] {
        assert!(px.iter().zip(&background).all(|(a, b)| (a - b).abs() < 1e-6), "{px:?}");
    }
    let centre = frame.rgb[32 + 64 * 24];
    assert!((centre[0] - background[0]).abs() > 0.02, "the cloud is visible: {centre:?}");
    assert!((reference.rgb[32 + 64 * 24][0] - centre[0]).abs() < 0.2);

    // The saved spectra render the same frame without the .vdb.
    let o = cumulus(&[
        "render",
        &p("cloud.cuspec"),
        "-o",
        &p("again.exr"),
        "--size",
        "64x48",
        "--direction",
        "0.3,1,-0.2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = picture::read_exr(&dir.path().join("again.exr")).unwrap();
    let worst = picture::difference(&frame, &again).unwrap().max_abs as f32;
    assert!(worst < 1e-6, "saved spectra differ by {worst}");

    // An orbit: numbered frames, each from its own side.
    let o = cumulus(&[
        "render",
        lit.to_str().unwrap(),
        "-o",
        &p("orbit.png"),
        "--size",
        "32x32",
        "--frames",
        "3",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for i in 0..3 {
        assert!(dir.path().join(format!("orbit_{i:04}.png")).exists(), "frame {i}");
    }
    let a = image::open(dir.path().join("orbit_0000.png")).unwrap().to_rgb8();
    let b = image::open(dir.path().join("orbit_0001.png")).unwrap().to_rgb8();
    assert_eq!(a.dimensions(), (32, 32));
    assert_ne!(a.as_raw(), b.as_raw(), "the orbit turns");
}

/// `--orbit sun`: the camera stays and the sun turns; each frame is lit
/// again from the density. Its first frame is the sun of the scene, so it
/// is the frame of the file `cumulus light` lit with the same scene; the
/// next, with the sun half way round, is not; saved spectra are refused
/// (they hold one light).
#[test]
fn a_sun_orbit_relights_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let lit = lit_sphere(dir.path());
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let (sun, still_path) = (p("sun.exr"), p("still.exr"));
    let view = ["--size", "48x40", "--direction", "0.3,1,-0.2"];
    let mut still_args = vec!["render", lit.to_str().unwrap(), "-o", &still_path];
    still_args.extend(view);
    let o = cumulus(&still_args);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut args =
        vec!["render", lit.to_str().unwrap(), "-o", &sun, "--orbit", "sun", "--frames", "2", "--json"];
    args.extend(view);
    let o = cumulus(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let relit = report["relight_seconds"].as_array().unwrap();
    assert_eq!(relit.len(), 2, "one relight per frame: {report}");
    assert!(relit.iter().all(|s| s.as_f64().unwrap() > 0.0));
    assert_eq!(report["frames"], 2);
    let still = picture::read_exr(&dir.path().join("still.exr")).unwrap();
    let first = picture::read_exr(&dir.path().join("sun_0000.exr")).unwrap();
    let second = picture::read_exr(&dir.path().join("sun_0001.exr")).unwrap();
    let same = picture::difference(&first, &still).unwrap().max_abs;
    assert!(same < 1e-4, "the first frame is the scene's sun: {same}");
    let turned = picture::difference(&second, &still).unwrap().max_abs;
    assert!(turned > 0.01, "the sun turned: {turned}");

    let o = cumulus(&["render", lit.to_str().unwrap(), "-o", &p("x.png"), "--save-spectra", &p("s.cuspec")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cumulus(&["render", &p("s.cuspec"), "-o", &p("y.png"), "--orbit", "sun", "--frames", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("needs .vdb inputs"), "{}", stderr(&o));
}

#[test]
fn a_bare_density_is_lit_before_it_is_rendered() {
    let dir = tempfile::tempdir().unwrap();
    let bare = dir.path().join("bare.vdb");
    write_density(&bare, accuracy::sphere(10, 4.0), "density");
    let out = dir.path().join("bare.png");
    let o = cumulus(&["render", bare.to_str().unwrap(), "-o", out.to_str().unwrap(), "--size", "40x30"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("no SH grids; lighting it"), "{}", stderr(&o));
    assert_eq!(image::open(&out).unwrap().to_rgb8().dimensions(), (40, 30));
}

#[test]
fn a_relative_output_is_relative_to_the_working_folder_not_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let lit = lit_sphere(dir.path());
    let (scenes, here) = (dir.path().join("scenes"), dir.path().join("here"));
    std::fs::create_dir_all(&scenes).unwrap();
    std::fs::create_dir_all(&here).unwrap();
    let scene = scenes.join("s.toml");
    std::fs::write(&scene, stdout(&cumulus(&["scene"]))).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .current_dir(&here)
        .args(["render", lit.to_str().unwrap(), "--scene", scene.to_str().unwrap(), "-o", "view.png"])
        .args(["--size", "32x16"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(here.join("view.png").is_file(), "in the working folder: {:?}", files_in(&here));
    assert!(!scenes.join("view.png").exists());
}

#[test]
fn run_renders_the_preview_of_a_simulated_cloud() {
    let dir = tempfile::tempdir().unwrap();
    let text = common::small_default_scene([32, 32, 16], 200.0, 60, 2, [64, 32]);
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let o = cumulus(&["run", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!(report["render"]["median_frame_seconds"].as_f64().unwrap() > 0.0);
    let png = image::open(dir.path().join("cumulus_default.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (64, 32));
}

#[test]
fn bad_render_inputs_get_clear_errors_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = p("out.png");
    assert_clean_failure(&cumulus(&["render", &p("missing.vdb"), "-o", &out]), &["missing.vdb"]);
    write_density(&dir.path().join("temp.vdb"), accuracy::sphere(4, 1.0), "temperature");
    assert_clean_failure(
        &cumulus(&["render", &p("temp.vdb"), "-o", &out]),
        &["no grid named 'density'", "temperature"],
    );
    let v = cumulus::grid::VectorGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![[1.0, 0.0, 0.0]; 8]).unwrap();
    vdb::write(
        &dir.path().join("vec.vdb"),
        &[NamedGrid::vector("density", v)],
        &Metadata::new(),
        &WriteOptions::default(),
    )
    .unwrap();
    assert_clean_failure(&cumulus(&["render", &p("vec.vdb"), "-o", &out]), &["vec3s", "scalar"]);
    let lit = lit_sphere(dir.path());
    let lit = lit.to_str().unwrap();
    assert_clean_failure(&cumulus(&["render", lit, "-o", &p("out.jpg")]), &["out.jpg", ".png or .exr"]);
    assert_clean_failure(&cumulus(&["render", lit, "-o", &out, "--padding", "3"]), &["render.padding"]);
    assert_clean_failure(&cumulus(&["render", lit, "-o", &out, "--size", "64"]), &["--size", "WIDTHxHEIGHT"]);
    // Damaged spectra: not one, and one cut short.
    std::fs::write(dir.path().join("text.cuspec"), "hello").unwrap();
    assert_clean_failure(
        &cumulus(&["render", &p("text.cuspec"), "-o", &out]),
        &["text.cuspec", "not a cumulus spectra file"],
    );
    let o =
        cumulus(&["render", lit, "-o", &p("ok.png"), "--save-spectra", &p("good.cuspec"), "--size", "16x16"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(dir.path().join("good.cuspec")).unwrap();
    std::fs::write(dir.path().join("short.cuspec"), &bytes[..bytes.len() - 100]).unwrap();
    assert_clean_failure(&cumulus(&["render", &p("short.cuspec"), "-o", &out]), &["short.cuspec", "bytes"]);
    // A SH grid that is not finite names its voxel.
    let mut grids: Vec<NamedGrid> = Vec::new();
    let info = vdb::inspect(std::path::Path::new(lit), false).unwrap();
    for g in &info.grids {
        grids.push(vdb::read_grid(std::path::Path::new(lit), &g.name, vdb::Region::Active).unwrap());
    }
    for g in grids.iter_mut().filter(|g| g.name == "sh_2") {
        if let grid::GridData::Scalar(s) = &mut g.data {
            let n = s.index(5, 6, 6);
            s.data_mut()[n] = f32::INFINITY;
        }
    }
    vdb::write(
        &dir.path().join("inf.vdb"),
        &grids,
        &info.metadata,
        &WriteOptions { allow_nonfinite: true, ..Default::default() },
    )
    .unwrap();
    assert_clean_failure(
        &cumulus(&["render", &p("inf.vdb"), "-o", &out]),
        &["inf.vdb", "sh_2", "not finite"],
    );
    assert!(!dir.path().join("out.png").exists() && !dir.path().join("out.jpg").exists());
    assert!(files_in(dir.path()).iter().all(|f| !f.contains(".tmp")), "{:?}", files_in(dir.path()));
}

/// A file of two clouds far apart is read cloud by cloud, each over its own
/// box (`pieces::read_groups`), and renders exactly as the whole file read
/// over its bounding box does: a sparse file costs its clouds, not the air
/// between them.
#[test]
fn a_sparse_file_is_read_cloud_by_cloud_and_renders_as_a_whole() {
    use cumulus::render::camera::Camera;
    use cumulus::render::cloud::Cloud;
    use cumulus::render::fourier::{self, Settings};
    use cumulus::render::pieces;
    use cumulus::render::spectrum::Plans;
    let dir = tempfile::tempdir().unwrap();
    let ball = accuracy::sphere(12, 6.0);
    let (n, gap) = ([80usize, 14, 14], 66usize);
    let mut data = vec![0.0f32; n.iter().product()];
    for x0 in [1, gap] {
        for k in 0..12 {
            for j in 0..12 {
                for i in 0..12 {
                    data[(x0 + i) + n[0] * ((1 + j) + n[1] * (1 + k))] = ball.data()[ball.index(i, j, k)];
                }
            }
        }
    }
    let (bare, lit) = (dir.path().join("two.vdb"), dir.path().join("two_lit.vdb"));
    write_density(&bare, grid::ScalarGrid::from_vec(n, 1.0, [0.0; 3], data).unwrap(), "density");
    let o = cumulus(&["light", bare.to_str().unwrap(), lit.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = vdb::inspect(&lit, false).unwrap();
    let groups = pieces::read_groups(&lit, &info, 1e-4, &Default::default()).unwrap();
    assert_eq!(groups.len(), 2, "two clouds apart");
    let whole = Cloud::from_file(&lit).unwrap();
    let voxels = |c: &Cloud| c.sigma_t.dims().iter().product::<usize>();
    let (apart, together) = (groups.iter().map(voxels).sum::<usize>(), voxels(&whole));
    assert!(2 * apart < together, "each read over its own box: {apart} voxels against {together}");
    let settings =
        Settings { per_cloud: true, slabs: 4, slab_axis: 1, threshold: 1e-4, ..Settings::default() };
    let mut cam = Camera::framing(
        glam::Vec3::new(0.2, 1.0, -0.3).normalize(),
        glam::Vec3::Z,
        &[whole.bounds()],
        None,
        96,
        48,
        0.0,
        0.05,
    );
    cam.background = [0.3, 0.4, 0.5];
    let render = |clouds: &[Cloud]| {
        let prepared: Vec<_> = clouds.iter().flat_map(|c| fourier::prepare(c, &settings).unwrap()).collect();
        fourier::render(&prepared, &cam, &Plans::default())
    };
    let (a, b) = (render(&groups), render(std::slice::from_ref(&whole)));
    let worst = picture::difference(&a, &b).unwrap().max_abs as f32;
    assert!(worst < 1e-5, "read by groups against whole: largest difference {worst}");
}

/// A Y-up cloud made by an independent writer (pyopenvdb, as Houdini
/// writes one): a wide flat base low in y and a narrow column above it.
/// `--up y` stands it up: in a side view the wide rows are at the bottom
/// of the picture, and `light --up y` lights the column's top more than the
/// base's underside. Without `--up y` the same file lies on its side.
#[test]
fn a_y_up_file_renders_and_lights_upright_with_up_y() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("yup.vdb");
    common::python(
        r#"
import sys, numpy as np, pyopenvdb as vdb
n, c = 32, 15.5
a = np.zeros((n, 28, n), np.float32)   # [x, y, z], y up
for i in range(n):
    for k in range(n):
        r = ((i - c) ** 2 + (k - c) ** 2) ** 0.5
        if r < 14: a[i, 0:4, k] = 0.3
        if r < 4: a[i, 4:24, k] = 0.3
g = vdb.FloatGrid(); g.name = "density"; g.gridClass = vdb.GridClass.FOG_VOLUME
g.copyFromArray(a, ijk=(0, 0, 0))
g.transform = vdb.createLinearTransform(voxelSize=10.0)
vdb.write(sys.argv[1], grids=[g])
"#,
        &[file.to_str().unwrap()],
    );
    // Rows of the picture covered by cloud: pixels unlike the sky at the corner.
    let widths = |png: &std::path::Path| -> Vec<usize> {
        let img = image::open(png).unwrap().to_rgb8();
        let sky = *img.get_pixel(0, 0);
        let differs = |p: &image::Rgb<u8>| (0..3).any(|c| (p[c] as i32 - sky[c] as i32).abs() > 12);
        (0..img.height())
            .map(|y| (0..img.width()).filter(|&x| differs(img.get_pixel(x, y))).count())
            .collect()
    };
    let render = |name: &str, up: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["render", file.to_str().unwrap(), "-o", out.to_str().unwrap()];
        args.extend(["--direction", "0,1,0", "--size", "160x120"]);
        args.extend(up);
        let o = cumulus(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        widths(&out)
    };
    // The widest row of the cloud's upper and lower thirds.
    let thirds = |w: &[usize]| {
        let rows: Vec<usize> = (0..w.len()).filter(|&y| w[y] > 0).collect();
        let (top, bottom) = (rows[0], rows[rows.len() - 1]);
        let third = (bottom - top) / 3;
        let widest = |a: usize, b: usize| *w[a..=b].iter().max().unwrap();
        (widest(top, top + third), widest(bottom - third, bottom))
    };
    let (upper, lower) = thirds(&render("upright.png", &["--up", "y"]));
    assert!(lower > 2 * upper, "upright: the base ({lower} px) is below the narrow column ({upper} px)");
    let (upper, lower) = thirds(&render("lying.png", &[]));
    assert!(lower < 2 * upper, "without --up y the file lies on its side: {upper} and {lower} px");

    // Lit upright, the sun (from above) reaches the column's top, not the base's underside.
    let lit = dir.path().join("lit.vdb");
    let o = cumulus(&["light", file.to_str().unwrap(), lit.to_str().unwrap(), "--up", "y"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = vdb::read_scalar(&lit, "density", vdb::Region::Active).unwrap();
    assert_eq!(d.dims(), [28, 28, 24], "stood up: the file's 24 cells of y are z");
    let t = vdb::read_scalar(&lit, "sun_transmittance", vdb::Region::Active).unwrap();
    assert_eq!(t.dims(), d.dims());
    let layer_mean = |k: usize| {
        let cells: Vec<f32> = (0..28 * 28)
            .filter(|n| d.get(n % 28, n / 28, k) > 0.0)
            .map(|n| t.get(n % 28, n / 28, k))
            .collect();
        cells.iter().sum::<f32>() / cells.len() as f32
    };
    let (top, underside) = (layer_mean(23), layer_mean(0));
    // One voxel is τ 3 thick: a top voxel's centre sees the sun through about τ 1.5.
    assert!(top > 0.1 && underside < 0.1 * top, "sun transmittance: top {top}, underside {underside}");
}
