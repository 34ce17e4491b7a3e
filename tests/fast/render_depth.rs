//! ψ per cloud: a lattice holding several clouds gives each connected
//! cloud its own mean chord (`Cloud::chord_field`), in the Fourier preview
//! and in the ray-marched reference alike.

use cumulus::grid::ScalarGrid;
use cumulus::light::delta_m::Truncation;
use cumulus::render::camera::Camera;
use cumulus::render::cloud::{ChordScope, Cloud, LightVolumes};
use cumulus::render::fourier::{self, Settings};
use cumulus::render::picture::{self, Frame};
use cumulus::render::ray_march::{self, Occlusion};
use cumulus::render::spectrum::Plans;
use glam::Vec3;

/// A blob: centre (voxels), radius (voxels) and peak σt.
type Blob = ([f32; 3], f32, f32);

/// One lattice of `dims` holding the blobs, each a smooth bump
/// `peak·(1 − r²/R²)²` (zero outside R, so blobs apart stay apart), lit by a
/// 2-band field that varies across the lattice.
fn field(dims: [usize; 3], blobs: &[Blob]) -> Cloud {
    let n = dims[0] * dims[1] * dims[2];
    let at = |i: usize| {
        Vec3::new((i % dims[0]) as f32, ((i / dims[0]) % dims[1]) as f32, (i / (dims[0] * dims[1])) as f32)
    };
    let grid = |f: &dyn Fn(Vec3) -> f32| {
        ScalarGrid::from_vec(dims, 1.0, [-5.0, 2.0, 1.0], (0..n).map(|i| f(at(i))).collect()).unwrap()
    };
    let sigma_t = grid(&|p| {
        blobs
            .iter()
            .map(|&(c, r, peak)| {
                let q = (p - Vec3::from_array(c)).length_squared() / (r * r);
                if q < 1.0 {
                    peak * (1.0 - q) * (1.0 - q)
                } else {
                    0.0
                }
            })
            .sum()
    });
    let coefficients = vec![
        grid(&|p| 1.0 + 0.01 * p.x),
        grid(&|p| 0.3 - 0.005 * p.z),
        grid(&|_| 0.4),
        grid(&|p| 0.2 + 0.005 * p.y),
    ];
    Cloud {
        name: "field".into(),
        sigma_t,
        albedo: 0.9,
        g: 0.5,
        truncation: Truncation::none(0.9, 0.5),
        bands: 2,
        sun: None,
        lights: vec![LightVolumes { name: "sun".into(), color: [1.0, 0.9, 0.8], coefficients }],
    }
}

/// Ten blobs of radius 2.5 to 8 voxels and peak σt 0.3 to 1.2, apart.
const TEN: [Blob; 10] = [
    ([8.0, 8.0, 9.0], 7.0, 0.6),
    ([25.0, 9.0, 8.0], 4.0, 1.2),
    ([40.0, 10.0, 10.0], 8.0, 0.4),
    ([10.0, 26.0, 7.0], 3.0, 1.0),
    ([24.0, 27.0, 11.0], 6.0, 0.8),
    ([40.0, 30.0, 8.0], 2.5, 1.2),
    ([8.0, 40.0, 10.0], 5.0, 0.5),
    ([22.0, 42.0, 8.0], 3.5, 0.9),
    ([38.0, 42.0, 9.0], 5.5, 0.3),
    ([30.0, 18.0, 14.0], 2.5, 0.7),
];
const DIMS: [usize; 3] = [50, 50, 22];

fn camera(direction: Vec3, cloud: &Cloud, size: usize) -> Camera {
    let up = if direction.z.abs() > 0.9 { Vec3::Y } else { Vec3::Z };
    let mut cam = Camera::framing(direction, up, &[cloud.bounds()], None, size, size, 0.0, 0.05);
    cam.background = [0.2, 0.3, 0.5];
    cam
}

fn fourier_frame(cloud: &Cloud, cam: &Camera, settings: &Settings) -> Frame {
    let prepared = fourier::prepare(cloud, settings).unwrap();
    fourier::render(&prepared, cam, &Plans::default())
}

/// Relative RMS of the radiance difference over the pixels where the
/// reference's τ is above 0.01 (the clouds).
fn error(got: &Frame, want: &Frame) -> f64 {
    let (mut e, mut n) = (0.0f64, 0.0f64);
    for i in 0..want.rgb.len() {
        if want.tau[i] > 0.01 {
            for c in 0..3 {
                e += ((got.rgb[i][c] - want.rgb[i][c]) as f64).powi(2);
                n += (want.rgb[i][c] as f64).powi(2);
            }
        }
    }
    assert!(n > 0.0, "the camera sees the clouds");
    (e / n).sqrt()
}

const THRESHOLD: f32 = 1e-3;

fn settings(chords: ChordScope) -> Settings {
    Settings { threshold: THRESHOLD, chords, ..Settings::default() }
}

#[test]
fn the_chord_field_tells_the_clouds_apart() {
    let cloud = field(DIMS, &TEN);
    let f = cloud.chord_field(THRESHOLD, ChordScope::Component);
    assert_eq!(f.components.len(), 10, "{:?}", f.components);
    let lattice = cloud.mean_chord(THRESHOLD);
    let (lo, hi) = f.components.iter().fold((f32::MAX, 0.0f32), |(a, b), c| (a.min(c.1), b.max(c.1)));
    println!("10 clouds: chords {lo:.2}..{hi:.2} voxels, lattice-wide {lattice:.2}");
    // Each blob's chord grows with its radius (4/3·R for a ball, less for
    // the smooth bump's threshold surface).
    let mut by_radius: Vec<(f32, f32)> = TEN
        .iter()
        .map(|&(c, r, _)| {
            let idx = c[0] as usize + DIMS[0] * (c[1] as usize + DIMS[1] * c[2] as usize);
            (r, f.chords[idx])
        })
        .collect();
    by_radius.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(by_radius.windows(2).all(|w| w[0].1 <= w[1].1 * 1.05), "{by_radius:?}");
    assert!(lo < lattice && lattice < hi);
    // Every voxel has a chord, one of the clouds'.
    assert!(f.chords.iter().all(|l| f.components.iter().any(|c| c.1 == *l)));
    // The lattice scope is the old single chord everywhere.
    let one = cloud.chord_field(THRESHOLD, ChordScope::Lattice);
    assert!(one.chords.iter().all(|&l| l == lattice));
}

#[test]
fn per_cloud_psi_is_closer_to_exact_transmittance_on_a_field_of_clouds() {
    let cloud = field(DIMS, &TEN);
    let exact = ray_march::Settings { steps_per_voxel: 4, occlusion: Occlusion::Exact };
    let mut gains = Vec::new();
    for dir in [Vec3::new(0.6, 0.7, -0.35), Vec3::new(0.05, 0.1, -1.0)] {
        let cam = camera(dir.normalize(), &cloud, 64);
        let want = ray_march::render(std::slice::from_ref(&cloud), &cam, &exact);
        let lattice = error(&fourier_frame(&cloud, &cam, &settings(ChordScope::Lattice)), &want);
        let component = error(&fourier_frame(&cloud, &cam, &settings(ChordScope::Component)), &want);
        // The references' own ψ (no Fourier error): what ψ itself costs.
        let psi = |scope| {
            let s = ray_march::Settings {
                steps_per_voxel: 4,
                occlusion: Occlusion::PsiField { threshold: THRESHOLD, scope },
            };
            error(&ray_march::render(std::slice::from_ref(&cloud), &cam, &s), &want)
        };
        let (ref_lattice, ref_component) = (psi(ChordScope::Lattice), psi(ChordScope::Component));
        println!(
            "10 clouds, view {dir}: relative RMSE against exact: Fourier lattice chord {lattice:.4}, \
             per cloud {component:.4} ({:.2}x); reference psi lattice {ref_lattice:.4}, per cloud {ref_component:.4}",
            lattice / component
        );
        gains.push((lattice / component, ref_lattice / ref_component));
    }
    // Measured (printed): oblique 1.51x (Fourier) and 1.22x (reference), from
    // above 2.09x and 2.37x. Oblique, the clouds also overlap in the view,
    // and occlusion between clouds is what ψ cannot give, per cloud or not.
    let [(oblique, oblique_ref), (above, above_ref)] = gains[..] else { unreachable!() };
    assert!(oblique > 1.35 && above > 1.8, "Fourier gains {oblique} {above}");
    assert!(oblique_ref > 1.1 && above_ref > 2.0, "reference gains {oblique_ref} {above_ref}");
}

#[test]
fn one_cloud_is_unchanged() {
    let cloud = field([24, 24, 20], &[([12.0, 11.0, 10.0], 8.0, 0.7)]);
    assert_eq!(cloud.chord_field(THRESHOLD, ChordScope::Component).components.len(), 1);
    let cam = camera(Vec3::new(0.6, 0.7, -0.35).normalize(), &cloud, 48);
    let a = fourier_frame(&cloud, &cam, &settings(ChordScope::Lattice));
    let b = fourier_frame(&cloud, &cam, &settings(ChordScope::Component));
    assert!(a.rgb == b.rgb && a.tau == b.tau, "bit for bit");
    let want = ray_march::render(
        std::slice::from_ref(&cloud),
        &cam,
        &ray_march::Settings { steps_per_voxel: 4, occlusion: Occlusion::Exact },
    );
    println!("1 cloud: relative RMSE against exact {:.4} (either scope)", error(&b, &want));
}

/// The Fourier settings of a cut: each connected cloud apart, `slabs` across x.
fn cut(slabs: usize) -> Settings {
    Settings { per_cloud: true, slabs, slab_axis: 0, ..settings(ChordScope::Component) }
}

const EXACT: ray_march::Settings = ray_march::Settings { steps_per_voxel: 4, occlusion: Occlusion::Exact };

/// Two clouds, the nearer hiding half of the farther: composited per cloud,
/// the preview is as far from the exact image as each cloud alone is from
/// its own (only the in-cloud term is left); summed in one volume, the far
/// cloud shines through the near one.
#[test]
fn a_cloud_behind_another_is_hidden_as_the_reference_hides_it() {
    let dims = [44, 30, 22];
    let blobs = [([10.0, 13.0, 11.0], 7.0, 1.0), ([32.0, 17.0, 11.0], 7.0, 0.8)];
    let both = field(dims, &blobs);
    let cam = camera(Vec3::new(1.0, 0.08, -0.05).normalize(), &both, 64);
    let reference = |c: &Cloud| ray_march::render(std::slice::from_ref(c), &cam, &EXACT);
    let want = reference(&both);
    let summed = error(&fourier_frame(&both, &cam, &settings(ChordScope::Component)), &want);
    let composited = error(&fourier_frame(&both, &cam, &cut(1)), &want);
    let alone: Vec<f64> = (0..2)
        .map(|i| {
            let one = field(dims, &blobs[i..=i]);
            error(&fourier_frame(&one, &cam, &cut(1)), &reference(&one))
        })
        .collect();
    let in_cloud = alone.iter().copied().fold(0.0, f64::max);
    println!("two clouds in depth: summed {summed:.4}, composited {composited:.4}, each alone {alone:.4?}");
    assert!(composited <= 1.2 * in_cloud + 0.01, "composited {composited} vs alone {in_cloud}");
    assert!(summed > 1.5 * composited, "summed {summed} vs composited {composited}");
}

/// Slabs across the view: the error falls towards the exact image as K
/// grows, on one thick cloud.
#[test]
fn slabs_converge_towards_the_reference() {
    let cloud = field([40, 30, 26], &[([20.0, 15.0, 13.0], 12.0, 0.8)]);
    let cam = camera(Vec3::new(1.0, 0.1, -0.1).normalize(), &cloud, 64);
    let want = ray_march::render(std::slice::from_ref(&cloud), &cam, &EXACT);
    let errors: Vec<f64> =
        [1, 2, 4, 8, 16].iter().map(|&k| error(&fourier_frame(&cloud, &cam, &cut(k)), &want)).collect();
    println!("one thick cloud, K = 1, 2, 4, 8, 16: {errors:.4?}");
    // Measured (printed): 0.133, 0.026, 0.015, 0.008, 0.005. With ψ of a
    // chord (at most the slab) it was 0.135, 0.177, 0.042, 0.008, 0.004:
    // two halves of a ball were further from a homogeneous layer of one
    // chord than the ball was; ψ of each run's own depth is not.
    assert!(errors.windows(2).all(|w| w[1] < 0.8 * w[0]), "{errors:?}");
    assert!(errors[1] < 0.3 * errors[0] && errors[3] < 0.1 * errors[0], "{errors:?}");
}

/// A thin cloud (τ ≪ 1, so occlusion is nearly nil) cut into slabs renders
/// as it does whole, pixel for pixel, in a view oblique to the cuts: the
/// pieces' emission sums to the whole's, and no seam shows where a cut
/// crosses the image.
#[test]
fn a_cloud_cut_into_slabs_shows_no_seam() {
    let mut cloud = field([40, 30, 26], &[([20.0, 15.0, 13.0], 12.0, 1e-4)]);
    // Bright enough to see, thin enough not to hide itself.
    cloud.lights[0].coefficients.iter_mut().for_each(|g| g.data_mut().iter_mut().for_each(|v| *v *= 1e3));
    let cam = camera(Vec3::new(0.8, 0.45, -0.4).normalize(), &cloud, 64);
    let whole = fourier_frame(&cloud, &cam, &settings(ChordScope::Component));
    let cut4 = fourier_frame(&cloud, &cam, &cut(4));
    let peak = whole.rgb.iter().flatten().fold(0.0f32, |a, &v| a.max(v - 0.5));
    let worst = picture::difference(&whole, &cut4).unwrap().max_abs as f32;
    println!("thin cloud, whole against 4 slabs: largest difference {worst:.2e} of a peak {peak:.3}");
    assert!(peak > 0.05, "the cloud shows ({peak})");
    // Measured: 1.9% of the peak (1.3% before the slabs' padding across
    // fell from 2 to 1.5), the slices' interpolation of pieces whose spectra
    // cover different boxes; a seam of σt or light lost or doubled at a cut
    // would be a quarter of the cloud's depth there.
    assert!(worst < 0.02 * peak, "largest difference {worst} against a peak {peak}");
}

/// An orbit that turns from the scene camera's axis to another gets its
/// slabs cut across the axis it now looks along (seen edge on, a slab's ψ
/// spans its thickness instead of the depth the view crosses): the frame
/// equals a render of spectra cut for that axis, and is closer to the
/// exact image than the scene axis's cut would be.
#[test]
fn an_orbit_recuts_the_slabs_for_the_axis_it_looks_along() {
    use cumulus::render::{camera, preview};
    use cumulus::scene::{PreviewOutput, Renderer, Scene};
    let cloud = field([40, 30, 26], &[([20.0, 15.0, 13.0], 12.0, 0.8)]);
    let mut scene = Scene::default_scene();
    scene.camera.direction = [0.0, 1.0, 0.0];
    scene.camera.image = [64, 64];
    scene.render.per_cloud = true;
    scene.render.slabs = 8;
    let along_y = preview::settings(&scene);
    assert_eq!(along_y.slab_axis, 1);
    let clouds = [cloud];
    let (prepared, _) = preview::prepare_all(&clouds, &along_y).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("orbit.exr");
    let outputs = [PreviewOutput { path: path.clone(), frames: 4, renderer: Renderer::Fourier }];
    let report = preview::write_previews(&scene, &clouds, &prepared, 0.0, &outputs, false).unwrap();
    assert_eq!(report.recut_axes, vec![0], "frames 1 and 3 look along ±x");
    let side = picture::read_exr(&picture::numbered(&path, 1, 4)).unwrap();
    let cam = camera::orbit(&preview::scene_camera(&scene, &[clouds[0].bounds()]), 1, 4);
    let along_x = Settings { slab_axis: 0, ..along_y };
    let want = fourier_frame(&clouds[0], &cam, &along_x);
    let worst = picture::difference(&side, &want).unwrap().max_abs as f32;
    assert!(worst < 1e-5, "the frame is the render of slabs across x (largest difference {worst})");
    let exact = ray_march::render(&clouds, &cam, &EXACT);
    let (recut, kept) = (error(&want, &exact), error(&fourier_frame(&clouds[0], &cam, &along_y), &exact));
    println!("side view of an orbit: slabs across x {recut:.4}, across y (seen edge on) {kept:.4}");
    assert!(recut < 0.5 * kept, "recut {recut} vs kept {kept}");
}

/// Σ(got − want) ÷ Σ want over the reference's cloud pixels (τ > 0.01).
fn mean_difference(got: &Frame, want: &Frame) -> f64 {
    let (mut d, mut n) = (0.0f64, 0.0f64);
    for i in 0..want.rgb.len() {
        if want.tau[i] > 0.01 {
            for c in 0..3 {
                d += (got.rgb[i][c] - want.rgb[i][c]) as f64;
                n += want.rgb[i][c] as f64;
            }
        }
    }
    d / n
}

/// In slabs, ψ takes the optical depth of the run of cloud through each
/// voxel along the slab axis: a view along it then sums the light each run
/// sends out, however σt varies along the run. On a sharp-edged, dense
/// ball (where the light to the eye depends most on the depth ψ assumes),
/// that is closer to the exact image than ψ of a mean chord.
#[test]
fn in_slabs_psi_of_each_run_matches_a_sharp_dense_cloud() {
    let dims = [30, 26, 24];
    let mut cloud = field(dims, &[]);
    let c = Vec3::new(15.0, 12.5, 11.5);
    let data = cloud.sigma_t.data_mut();
    for (i, s) in data.iter_mut().enumerate() {
        let p = Vec3::new((i % 30) as f32, ((i / 30) % 26) as f32, (i / 780) as f32);
        // Denser towards +x: σt varies along the view.
        *s = if (p - c).length() < 8.0 { 0.8 + 0.1 * (p.x - c.x) } else { 0.0 };
    }
    let cam = camera(Vec3::new(1.0, 0.03, -0.02).normalize(), &cloud, 64);
    let want = ray_march::render(std::slice::from_ref(&cloud), &cam, &EXACT);
    let run = fourier_frame(&cloud, &cam, &cut(4));
    let chord = fourier_frame(&cloud, &cam, &Settings { chords: ChordScope::Lattice, ..cut(4) });
    let (e_run, e_chord) = (error(&run, &want), error(&chord, &want));
    let (m_run, m_chord) = (mean_difference(&run, &want), mean_difference(&chord, &want));
    println!(
        "sharp dense ball, 4 slabs along the view: relative RMSE run {e_run:.4}, chord {e_chord:.4}; \
         mean on the cloud run {m_run:+.4}, chord {m_chord:+.4}"
    );
    // Measured (printed): RMSE 0.099 against 0.210, mean −4.2% against
    // −15.7% (the chord is the one cloud's 4V/S, at most a slab, as every
    // scope gave before).
    assert!(e_run < 0.6 * e_chord, "RMSE run {e_run} vs chord {e_chord}");
    assert!(m_run.abs() < 0.07 && m_run.abs() < 0.5 * m_chord.abs(), "mean run {m_run} vs chord {m_chord}");
}
