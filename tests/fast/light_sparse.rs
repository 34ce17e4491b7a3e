//! The fast mode's sparse sweep against its dense reference
//! (`light::fast::dense`, `Kernel::Dense`): the same coefficients, within f32 rounding, at
//! every voxel with medium, on clouds made to catch a skipped tile that
//! mattered — several clouds whose shadows and scattered light cross clear
//! air into each other, a cloud touching the grid's faces, a single voxel,
//! an empty grid — and the same bits on one and two threads.

use cumulus::light::fast::{self, Backward, Kernel};
use cumulus::light::model::{Component, Environment, Medium};
use cumulus::light::{sh, Effects, Lit};
use glam::Vec3;

const COMPONENTS: [Component; 3] = [Component::Sun, Component::SkyZenith, Component::SkyHorizon];

fn field(dims: [usize; 3], f: impl Fn([usize; 3]) -> f32) -> Vec<f32> {
    (0..dims.iter().product())
        .map(|n| f([n % dims[0], (n / dims[0]) % dims[1], n / (dims[0] * dims[1])]))
        .collect()
}

/// Balls of σt 0.6 (centre, radius).
fn balls(dims: [usize; 3], balls: &[([f32; 3], f32)]) -> Vec<f32> {
    field(dims, |p| {
        let p = Vec3::from(p.map(|v| v as f32 + 0.5));
        if balls.iter().any(|(c, r)| p.distance(Vec3::from(*c)) < *r) {
            0.6
        } else {
            0.0
        }
    })
}

fn light(sigma: &[f32], dims: [usize; 3], sun: Vec3, backward: Backward, dense: bool) -> Vec<Lit> {
    let medium = Medium { sigma_t: sigma, dims, voxel_size: 1.0, albedo: 0.95, g: 0.7 };
    let env = Environment { sun, ground_albedo: Some(0.3) };
    let dirs = sh::Quadrature::fibonacci(64);
    let kernel = if dense { Kernel::Dense } else { Kernel::Sparse };
    fast::light(kernel, backward, &medium, &env, &COMPONENTS, &Effects::all(), 3, &dirs)
}

/// Compares the sparse sweep with the dense one at every voxel with medium.
fn agree(name: &str, sigma: &[f32], dims: [usize; 3], sun: Vec3) {
    for backward in [Backward::Reflected, Backward::Background] {
        let sparse = light(sigma, dims, sun, backward, false);
        let dense = light(sigma, dims, sun, backward, true);
        let cells: Vec<usize> = (0..sigma.len()).filter(|&c| sigma[c] > 0.0).collect();
        for (c, (s, d)) in sparse.iter().zip(&dense).enumerate() {
            assert_eq!(s.voxels.as_deref(), Some(&cells[..]), "{name}: the voxels with medium are held");
            let peak = d.diffuse.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for &cell in &cells {
                let (mut a, mut b) = ([0.0f32; 9], [0.0f32; 9]);
                s.coefficients(cell, &mut a);
                d.coefficients(cell, &mut b);
                for k in 0..9 {
                    assert!(
                        (a[k] - b[k]).abs() <= 1e-5 * peak,
                        "{name} {backward:?} component {c} cell {cell} k {k}: sparse {} dense {}",
                        a[k],
                        b[k]
                    );
                }
                assert_eq!(s.tau(cell), d.tau(cell), "{name}: the sun's optical depth");
            }
        }
    }
}

#[test]
fn several_clouds_whose_light_crosses_clear_air_agree_with_the_dense_sweep() {
    let dims = [40, 36, 30];
    let sigma = balls(
        dims,
        &[
            ([10.0, 10.0, 22.0], 5.0),
            ([26.0, 20.0, 14.0], 6.5),
            ([14.0, 26.0, 8.0], 4.0),
            ([33.0, 8.0, 24.0], 2.5),
        ],
    );
    // The sun along each axis's dominant direction, and obliquely: the
    // upper clouds shade and light the lower ones through clear air.
    for sun in [Vec3::new(0.4, -0.3, 0.87), Vec3::new(-0.9, 0.2, 0.3), Vec3::new(0.1, 0.8, -0.5), Vec3::Z] {
        agree("balls", &sigma, dims, sun.normalize());
    }
}

#[test]
fn a_cloud_touching_the_faces_agrees_with_the_dense_sweep() {
    let dims = [17, 23, 19];
    // A slab across the whole grid with a hole, and a ball cut by two faces.
    let sigma = field(dims, |[i, j, k]| {
        let slab = (6..10).contains(&k) && !((5..9).contains(&i) && (8..14).contains(&j));
        let corner = Vec3::new(i as f32, j as f32, k as f32).distance(Vec3::new(16.0, 0.0, 18.0)) < 7.0;
        if slab || corner {
            0.3 + 0.05 * ((i + 2 * j + 3 * k) % 7) as f32
        } else {
            0.0
        }
    });
    agree("faces", &sigma, dims, Vec3::new(0.4, -0.3, 0.87).normalize());
    agree("faces", &sigma, dims, Vec3::new(0.7, 0.7, 0.1).normalize());
}

#[test]
fn a_single_voxel_and_an_empty_grid_agree_with_the_dense_sweep() {
    let dims = [9, 9, 9];
    agree(
        "voxel",
        &field(dims, |p| if p == [4, 4, 4] { 2.0 } else { 0.0 }),
        dims,
        Vec3::new(0.2, 0.3, 0.9).normalize(),
    );
    let empty = vec![0.0; 729];
    agree("empty", &empty, dims, Vec3::Z);
    assert!(light(&empty, dims, Vec3::Z, Backward::Reflected, false).iter().all(|l| l.diffuse.is_empty()));
}

#[test]
fn the_sparse_sweep_gives_the_same_bits_on_one_and_two_threads() {
    let dims = [40, 36, 30];
    let sigma = balls(dims, &[([10.0, 10.0, 22.0], 5.0), ([26.0, 20.0, 14.0], 6.5)]);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            light(&sigma, dims, Vec3::new(0.4, -0.3, 0.87).normalize(), Backward::Reflected, false)
        })
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.iter().zip(&two) {
        assert!(a.diffuse.iter().zip(&b.diffuse).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
