//! Heat and vapour entering from the ground: round bubbles in the lowest
//! layer that switch on and off at random (seeded, so runs repeat exactly).

use crate::scene::Sources;

/// SplitMix64: small, fast, and the same on every machine.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[derive(Clone, Debug)]
struct Bubble {
    x: f64,
    y: f64,
    on: bool,
}

/// The ground's bubbles, in cell units.
#[derive(Clone, Debug)]
pub struct Ground {
    bubbles: Vec<Bubble>,
    radius: f64,
    heat: f32,
    vapor: f32,
    toggle: f64,
    rng: Rng,
}

impl Ground {
    pub fn new(s: &Sources, dims: [usize; 3], voxel_size: f64, seed: u64) -> Ground {
        let mut rng = Rng::new(seed);
        let (cx, cy) = ((dims[0] - 1) as f64 / 2.0, (dims[1] - 1) as f64 / 2.0);
        let spread = s.spread / voxel_size;
        let bubbles = (0..s.bubbles)
            .map(|_| {
                // Uniform over the disc of radius `spread`.
                let r = spread * rng.next_f64().sqrt();
                let a = std::f64::consts::TAU * rng.next_f64();
                Bubble { x: cx + r * a.cos(), y: cy + r * a.sin(), on: rng.next_f64() < 0.5 }
            })
            .collect();
        Ground {
            bubbles,
            radius: s.radius / voxel_size,
            heat: s.heat as f32,
            vapor: s.vapor as f32,
            toggle: s.toggle,
            rng,
        }
    }

    /// Adds one step of heat and vapour to the lowest layer that can move
    /// (layer 1: layer 0 is the ground wall, where vertical velocity is
    /// zero, so heat put there could only diffuse away); returns the vapour
    /// added (summed serially, so it is the same for any thread count).
    pub fn apply(&mut self, theta: &mut [f32], vapor: &mut [f32], dims: [usize; 3]) -> f64 {
        for b in &mut self.bubbles {
            if self.rng.next_f64() < self.toggle {
                b.on = !b.on;
            }
        }
        let [nx, ny, nz] = dims;
        let base = nx * ny * usize::from(nz > 1);
        let r = self.radius.max(0.5);
        let mut added = 0.0;
        for b in self.bubbles.iter().filter(|b| b.on) {
            let (x0, x1) = ((b.x - r).floor().max(0.0) as usize, ((b.x + r).ceil() as usize).min(nx - 1));
            let (y0, y1) = ((b.y - r).floor().max(0.0) as usize, ((b.y + r).ceil() as usize).min(ny - 1));
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let d2 = ((x as f64 - b.x).powi(2) + (y as f64 - b.y).powi(2)) / (r * r);
                    if d2 >= 1.0 {
                        continue;
                    }
                    // A smooth bump: (1 − d²)² vanishes with its slope at the rim.
                    let w = ((1.0 - d2) * (1.0 - d2)) as f32;
                    theta[base + x + nx * y] += self.heat * w;
                    vapor[base + x + nx * y] += self.vapor * w;
                    added += (self.vapor * w) as f64;
                }
            }
        }
        added
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_sources() {
        let s = Sources::default();
        let dims = [64, 64, 4];
        let run = |seed| {
            let mut g = Ground::new(&s, dims, 50.0, seed);
            let (mut t, mut v) = (vec![0.0; 64 * 64 * 4], vec![0.0; 64 * 64 * 4]);
            let added: f64 = (0..100).map(|_| g.apply(&mut t, &mut v, dims)).sum();
            (t, v, added)
        };
        let a = run(7);
        assert_eq!(a, run(7));
        assert_ne!(a.0, run(8).0);
        let total: f64 = a.1.iter().map(|x| *x as f64).sum();
        assert!((total - a.2).abs() < 1e-3 * a.2, "reported budget = vapour added");
        assert!(a.2 > 0.0);
    }
}
