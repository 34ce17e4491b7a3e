//! The orthographic (parallel-projection) camera, its framing, and the
//! camera paths (orbit, the fixed fly-through) that preview sequences use.
//!
//! Pixel `(x, row)` of a `width × height` image, row 0 at the top, has its
//! centre at `centre + (x + ½ − width/2)·p·right + (height/2 − ½ − row)·p·up`
//! (p = `pixel`, world units per pixel). Every ray runs along `direction`.

use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Unit direction the camera looks along.
    pub direction: Vec3,
    /// Unit image +x.
    pub right: Vec3,
    /// Unit image up (towards row 0).
    pub up: Vec3,
    /// World point at the centre of the image.
    pub centre: Vec3,
    pub width: usize,
    pub height: usize,
    /// World units per pixel.
    pub pixel: f32,
    /// Linear RGB radiance behind everything.
    pub background: [f32; 3],
}

impl Camera {
    /// A camera looking along `direction` with `up` as close to the image's
    /// up as the direction allows. `direction` and `up` must not be parallel.
    pub fn looking(
        direction: Vec3,
        up: Vec3,
        centre: Vec3,
        width: usize,
        height: usize,
        pixel: f32,
    ) -> Camera {
        let direction = direction.normalize();
        let right = direction.cross(up).normalize();
        let up = right.cross(direction);
        Camera { direction, right, up, centre, width, height, pixel, background: [0.0; 3] }
    }

    /// A camera looking along `direction` that frames the boxes
    /// (`(min, max)` corners, world units) with `margin` (a fraction of the
    /// view) to spare on the tighter side, `view_width` wide when positive.
    /// Its central ray passes through `centre` when given, else through the
    /// boxes' centre.
    #[allow(clippy::too_many_arguments)]
    pub fn framing(
        direction: Vec3,
        up: Vec3,
        boxes: &[(Vec3, Vec3)],
        centre: Option<Vec3>,
        width: usize,
        height: usize,
        view_width: f32,
        margin: f32,
    ) -> Camera {
        let mut cam = Camera::looking(direction, up, Vec3::ZERO, width, height, 1.0);
        let (lo, hi) = boxes
            .iter()
            .fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(a, b), (l, h)| (a.min(*l), b.max(*h)));
        cam.centre = centre.unwrap_or((lo + hi) * 0.5);
        cam.pixel = if view_width > 0.0 {
            view_width / width as f32
        } else {
            // Extent of the boxes' corners on the image axes.
            let (mut ex, mut ey) = (0.0f32, 0.0f32);
            for (l, h) in boxes {
                for c in 0..8 {
                    let p = Vec3::new(
                        if c & 1 == 0 { l.x } else { h.x },
                        if c & 2 == 0 { l.y } else { h.y },
                        if c & 4 == 0 { l.z } else { h.z },
                    ) - cam.centre;
                    ex = ex.max(p.dot(cam.right).abs());
                    ey = ey.max(p.dot(cam.up).abs());
                }
            }
            (2.0 * ex / width as f32).max(2.0 * ey / height as f32).max(f32::MIN_POSITIVE) * (1.0 + margin)
        };
        cam
    }

    /// World position of the centre of pixel (x, row).
    pub fn pixel_centre(&self, x: usize, row: usize) -> Vec3 {
        self.centre
            + self.right * ((x as f32 + 0.5 - self.width as f32 / 2.0) * self.pixel)
            + self.up * ((self.height as f32 / 2.0 - 0.5 - row as f32) * self.pixel)
    }

    /// The same camera turned by `angle` radians about the world z axis
    /// through `pivot` (an orbit step).
    pub fn orbited(&self, pivot: Vec3, angle: f32) -> Camera {
        let q = glam::Quat::from_rotation_z(angle);
        Camera {
            direction: q * self.direction,
            right: q * self.right,
            up: q * self.up,
            centre: pivot + q * (self.centre - pivot),
            ..*self
        }
    }
}

/// The stretch `(near, far)` of the ray `origin + s·dir` inside the box
/// (slab test), if it has any length.
pub fn slab(origin: Vec3, dir: Vec3, lo: Vec3, hi: Vec3) -> Option<(f32, f32)> {
    let (mut near, mut far) = (f32::NEG_INFINITY, f32::INFINITY);
    for a in 0..3 {
        if dir[a] == 0.0 {
            // Parallel to this pair of faces: inside between them or never.
            if origin[a] < lo[a] || origin[a] > hi[a] {
                return None;
            }
        } else {
            let (t0, t1) = ((lo[a] - origin[a]) / dir[a], (hi[a] - origin[a]) / dir[a]);
            near = near.max(t0.min(t1));
            far = far.min(t0.max(t1));
        }
    }
    (near < far).then_some((near, far))
}

/// The camera of frame `i` of `frames` on a full orbit about the z axis
/// through the start camera's centre.
pub fn orbit(start: &Camera, i: usize, frames: usize) -> Camera {
    start.orbited(start.centre, std::f32::consts::TAU * i as f32 / frames.max(1) as f32)
}

/// The fixed fly-through of the paper's rendering benchmark (section 7):
/// frame `i` of `frames` looks at `target` from a direction that circles it
/// twice while rising from 10° below to 50° above the horizon and back, and
/// drifts across it by up to `drift` world units — every view direction
/// differs, so no frame repeats another's slices.
pub fn fly_through(start: &Camera, target: Vec3, drift: f32, i: usize, frames: usize) -> Camera {
    use std::f32::consts::{PI, TAU};
    let t = i as f32 / frames.max(1) as f32;
    let azimuth = 2.0 * TAU * t;
    let elevation = (-10.0 + 60.0 * (PI * t).sin()).to_radians();
    let towards =
        Vec3::new(azimuth.cos() * elevation.cos(), azimuth.sin() * elevation.cos(), elevation.sin());
    let mut cam = Camera::looking(-towards, Vec3::Z, target, start.width, start.height, start.pixel);
    cam.centre = target + cam.right * (drift * (TAU * t).sin()) + cam.up * (0.5 * drift * (TAU * t).cos());
    cam.background = start.background;
    cam
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_keeps_the_box_inside_and_axes_orthonormal() {
        let boxes = [(Vec3::new(-10.0, -5.0, 0.0), Vec3::new(10.0, 5.0, 8.0))];
        let cam = Camera::framing(Vec3::new(0.3, 1.0, -0.2), Vec3::Z, &boxes, None, 200, 100, 0.0, 0.05);
        assert!((cam.right.dot(cam.up)).abs() < 1e-6 && (cam.right.dot(cam.direction)).abs() < 1e-6);
        assert!(cam.up.z > 0.0, "up stays up");
        for c in 0..8 {
            let (l, h) = boxes[0];
            let p = Vec3::new(
                if c & 1 == 0 { l.x } else { h.x },
                if c & 2 == 0 { l.y } else { h.y },
                if c & 4 == 0 { l.z } else { h.z },
            ) - cam.centre;
            assert!(p.dot(cam.right).abs() <= cam.pixel * 100.0 / 1.05 + 1e-3);
            assert!(p.dot(cam.up).abs() <= cam.pixel * 50.0 / 1.05 + 1e-3);
        }
        // Pixel centres are symmetric about the image centre.
        let a = cam.pixel_centre(0, 0) - cam.centre;
        let b = cam.pixel_centre(199, 99) - cam.centre;
        assert!((a + b).length() < 1e-3);
    }

    #[test]
    fn a_full_orbit_returns_to_the_start() {
        let cam = Camera::looking(Vec3::Y, Vec3::Z, Vec3::new(5.0, 0.0, 0.0), 8, 8, 1.0);
        let back = orbit(&cam, 16, 16);
        assert!((back.direction - cam.direction).length() < 1e-5);
        assert!((orbit(&cam, 4, 16).direction - Vec3::NEG_X).length() < 1e-5);
    }
}
