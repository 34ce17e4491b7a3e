//! The Fourier renderer against the ray-marched reference of the same model.

use cumulus::grid::ScalarGrid;
use cumulus::render::camera::Camera;
use cumulus::render::cloud::{Cloud, LightVolumes};
use cumulus::render::fourier::{self, Depth, Settings};
use cumulus::render::picture::Frame;
use cumulus::render::ray_march::{self, Occlusion};
use cumulus::render::spectrum::Plans;
use cumulus::scene::Interpolation;
use glam::Vec3;

/// A smooth cloud: a Gaussian of σt (peak `sigma`, width² `s2` voxels²)
/// at `offset` voxels from the lattice centre, lit by one light with a
/// 2-band field that varies across it.
fn blob_cloud(n: usize, origin: Vec3, sigma: f32, s2: f32, albedo: f32) -> Cloud {
    let c = Vec3::splat((n / 2) as f32);
    let at = |i: usize| Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32) - c;
    let grid = |f: &dyn Fn(Vec3) -> f32| {
        ScalarGrid::from_vec(
            [n; 3],
            1.0,
            origin.to_array().map(f64::from),
            (0..n * n * n).map(|i| f(at(i))).collect(),
        )
        .unwrap()
    };
    let sigma_t = grid(&|p| sigma * (-p.length_squared() / s2).exp());
    let coefficients = vec![
        grid(&|p| 1.0 + 0.02 * p.x),
        grid(&|p| 0.3 - 0.01 * p.z),
        grid(&|_| 0.4),
        grid(&|p| 0.2 + 0.01 * p.y),
    ];
    Cloud {
        name: "blob".into(),
        sigma_t,
        albedo,
        g: 0.5,
        truncation: cumulus::light::delta_m::Truncation::none(albedo, 0.5),
        bands: 2,
        sun: None,
        lights: vec![LightVolumes { name: "sun".into(), color: [1.0, 0.9, 0.8], coefficients }],
    }
}

fn camera(direction: Vec3, clouds: &[&Cloud], size: usize) -> Camera {
    let boxes: Vec<_> = clouds.iter().map(|c| c.bounds()).collect();
    let mut cam = Camera::framing(direction, Vec3::Z, &boxes, None, size, size * 3 / 4, 0.0, 0.1);
    cam.background = [0.2, 0.3, 0.5];
    cam
}

fn fourier_frame(clouds: &[&Cloud], cam: &Camera, settings: &Settings) -> Frame {
    let prepared: Vec<_> = clouds.iter().flat_map(|c| fourier::prepare(c, settings).unwrap()).collect();
    fourier::render(&prepared, cam, &Plans::default())
}

/// Relative RMS of the difference over pixels where the reference's τ is
/// above 0.01 (the cloud), for radiance (all channels) and τ.
fn errors(got: &Frame, want: &Frame) -> (f64, f64) {
    let (mut e, mut n, mut et, mut nt) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..want.rgb.len() {
        if want.tau[i] > 0.01 {
            for c in 0..3 {
                e += ((got.rgb[i][c] - want.rgb[i][c]) as f64).powi(2);
                n += (want.rgb[i][c] as f64).powi(2);
            }
            et += ((got.tau[i] - want.tau[i]) as f64).powi(2);
            nt += (want.tau[i] as f64).powi(2);
        }
    }
    assert!(n > 0.0, "the camera sees the cloud");
    ((e / n).sqrt(), (et / nt).sqrt())
}

#[test]
fn fourier_frames_match_the_reference_with_the_same_depth_substitute() {
    // With ψ standing in for the transmittance in both renderers, what is
    // left between them is the Fourier method's interpolation (and the
    // reference's trilinear reconstruction).
    let cloud = blob_cloud(16, Vec3::new(3.0, -2.0, 5.0), 0.6, 10.0, 0.9);
    let dir = Vec3::new(0.5, 0.7, -0.3).normalize();
    let cam = camera(dir, &[&cloud], 48);
    let settings = Settings { threshold: 0.05, ..Settings::default() };
    let chord = cloud.mean_chord(settings.threshold);
    let want = ray_march::render(
        &[cloud.clone()],
        &cam,
        &ray_march::Settings { steps_per_voxel: 8, occlusion: Occlusion::Psi { chords: vec![chord] } },
    );
    let mut failed = Vec::new();
    // Measured (printed) with ~1.5× room. The blob's tails reach the
    // lattice's border, where premultiplication matters at padding 1.
    for (interp, padding, premultiply, bound) in [
        (Interpolation::Nearest, 2, false, 0.08),
        (Interpolation::Trilinear, 1, false, 0.18),
        (Interpolation::Trilinear, 1, true, 0.045),
        (Interpolation::Trilinear, 2, false, 0.045),
        (Interpolation::Tricubic, 1, false, 0.05),
        (Interpolation::Tricubic, 1, true, 0.025),
        (Interpolation::Tricubic, 2, false, 0.015),
    ] {
        let s = Settings { interpolation: interp, padding, premultiply, ..settings };
        let got = fourier_frame(&[&cloud], &cam, &s);
        let (e, et) = errors(&got, &want);
        println!(
            "{:9} padding {padding} premultiplied {premultiply:5}: radiance {e:.4}, τ {et:.4} (relative RMS on the cloud)",
            interp.name()
        );
        if e.max(et) >= bound {
            failed.push(format!("{interp:?} padding {padding} premultiplied {premultiply}: {e} {et}"));
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}

#[test]
fn without_a_depth_substitute_the_thin_limit_equals_exact_transmittance() {
    // Optically thin: exact transmittance is ≈ 1 along every ray, so the
    // X-ray sum is the true image; this also checks the placement of the
    // patch in the frame (an offset or flipped row would show here).
    let cloud = blob_cloud(16, Vec3::new(-4.0, 1.0, 2.0), 0.005, 12.0, 1.0);
    let dir = Vec3::new(-0.3, 0.9, 0.35).normalize();
    // 40 pixels: finer than the voxels (the patch is interpolated into the
    // frame); 12: coarser (the patch is the frame's own pixels).
    for size in [40, 12] {
        let cam = camera(dir, &[&cloud], size);
        let want = ray_march::render(
            &[cloud.clone()],
            &cam,
            &ray_march::Settings { steps_per_voxel: 8, ..Default::default() },
        );
        let s = Settings {
            depth: Depth::None,
            interpolation: Interpolation::Tricubic,
            padding: 2,
            ..Settings::default()
        };
        let got = fourier_frame(&[&cloud], &cam, &s);
        // The in-scattered light alone (the background would hide it).
        let light = |f: &Frame| -> Vec<f32> {
            f.rgb.iter().zip(&f.tau).map(|(p, t)| p[0] - 0.2 * (-t).exp()).collect()
        };
        let (a, b) = (light(&got), light(&want));
        let peak = b.iter().cloned().fold(0.0, f32::max);
        let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / peak;
        let tau_peak = want.tau.iter().cloned().fold(0.0, f32::max);
        let tau_err =
            got.tau.iter().zip(&want.tau).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / tau_peak;
        println!("thin cloud, {size} pixels (pixel {:.2} voxels): max error {err:.4} (light), {tau_err:.4} (τ) of the peak", cam.pixel);
        assert!(err < 0.05 && tau_err < 0.05, "{size} pixels: {err} {tau_err}");
    }
}

#[test]
fn nearer_clouds_hide_farther_ones() {
    // A pure absorber in front of a thin glowing cloud: the Fourier frame
    // must dim the far cloud by the near one's exp(−τ), as the reference
    // does; behind it, the absorber must not dim it.
    let dir = Vec3::Y;
    let glow = blob_cloud(12, Vec3::new(0.0, 30.0, 0.0), 0.01, 8.0, 1.0);
    let mut absorber = blob_cloud(12, Vec3::new(1.0, 0.0, 0.0), 0.5, 8.0, 0.0);
    absorber.name = "absorber".into();
    let s = Settings {
        depth: Depth::None,
        interpolation: Interpolation::Tricubic,
        padding: 2,
        ..Settings::default()
    };
    let mut cam = camera(dir, &[&glow, &absorber], 40);
    cam.background = [0.0; 3];
    let steps = ray_march::Settings { steps_per_voxel: 8, ..Default::default() };
    let front = fourier_frame(&[&glow, &absorber], &cam, &s);
    let want = ray_march::render(&[glow.clone(), absorber.clone()], &cam, &steps);
    let alone = fourier_frame(&[&glow], &cam, &s);
    let centre = cam.width / 2 + cam.width * (cam.height / 2);
    let (f, w, a) = (front.rgb[centre][0], want.rgb[centre][0], alone.rgb[centre][0]);
    println!("glow at the centre: alone {a:.5}, behind the absorber {f:.5} (reference {w:.5})");
    assert!(f < 0.5 * a, "the absorber in front dims the glow");
    assert!((f - w).abs() < 0.05 * w.max(1e-6), "{f} vs {w}");
    // Seen from the other side, the absorber is behind: the glow is not dimmed.
    let mut back = cam;
    back.direction = -cam.direction;
    back.right = -cam.right;
    let behind = fourier_frame(&[&glow, &absorber], &back, &s);
    let alone_back = fourier_frame(&[&glow], &back, &s);
    let c2 = back.width / 2 + back.width * (back.height / 2);
    assert!(
        (behind.rgb[c2][0] - alone_back.rgb[c2][0]).abs() < 1e-4 * alone_back.rgb[c2][0].max(1e-6) + 1e-7
    );
}
