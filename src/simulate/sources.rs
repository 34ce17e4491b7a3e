//! Heat and vapour entering from the ground: round bubbles in the lowest
//! layer that switch on and off at random (seeded, so runs repeat exactly).

use super::terrain::Terrain;
use crate::rng::SplitMix64;
use crate::scene::Sources;

#[derive(Clone, Debug)]
struct Bubble {
    x: f64,
    y: f64,
    on: bool,
    /// Heating strength relative to `Sources::heat` (terrain weight).
    strength: f32,
    /// Layer the bubble feeds: the first above the ground (or the terrain).
    layer: usize,
}

/// The ground's bubbles, in cell units.
#[derive(Clone, Debug)]
pub struct GroundSources {
    bubbles: Vec<Bubble>,
    radius: f64,
    heat: f32,
    vapor: f32,
    toggle: f64,
    rng: SplitMix64,
}

/// Where the ground heats: per-column weights (mean 1) and the layer just
/// above the ground of each column.
pub struct HeatMap {
    pub weights: Vec<f32>,
    pub layers: Vec<usize>,
}

impl HeatMap {
    /// The terrain's heating weights, each column feeding the first layer
    /// above its ground (at least layer 1, above the ground wall).
    pub fn from_terrain(
        t: &Terrain,
        origin_z: f64,
        voxel_size: f64,
        sun: [f64; 3],
        elevation_gain: f64,
    ) -> HeatMap {
        let layers = t
            .heights
            .iter()
            .map(|h| (((*h as f64 - origin_z) / voxel_size).ceil().max(0.0) as usize).max(1))
            .collect();
        HeatMap { weights: t.heating_weights(sun, elevation_gain), layers }
    }
}

impl GroundSources {
    /// Bubbles uniform over a disc of radius `spread` around the lattice's
    /// centre axis, or, with a terrain's `heat` map, anywhere on the lattice
    /// with probability and strength proportional to the map's weight.
    pub fn new(
        s: &Sources,
        dims: [usize; 3],
        voxel_size: f64,
        seed: u64,
        heat: Option<&HeatMap>,
    ) -> GroundSources {
        let mut rng = SplitMix64::new(seed);
        let (nx, ny) = (dims[0], dims[1]);
        let (cx, cy) = ((nx - 1) as f64 / 2.0, (ny - 1) as f64 / 2.0);
        let spread = s.spread / voxel_size;
        let free_layer = usize::from(dims[2] > 1);
        let bubbles = (0..s.bubbles)
            .map(|_| match heat {
                None => {
                    let r = spread * rng.next_f64().sqrt();
                    let a = std::f64::consts::TAU * rng.next_f64();
                    let (x, y) = (cx + r * a.cos(), cy + r * a.sin());
                    Bubble { x, y, on: rng.next_f64() < 0.5, strength: 1.0, layer: free_layer }
                }
                Some(map) => {
                    let max = map.weights.iter().cloned().fold(0.0f32, f32::max).max(1e-6) as f64;
                    let column = |x: f64, y: f64| x.round() as usize + nx * y.round() as usize;
                    // Rejection sampling, bounded so a map of zeros cannot loop forever.
                    let mut pick = (cx, cy);
                    for _ in 0..10_000 {
                        let (x, y) = (rng.next_f64() * (nx - 1) as f64, rng.next_f64() * (ny - 1) as f64);
                        if rng.next_f64() * max < map.weights[column(x, y)] as f64 {
                            pick = (x, y);
                            break;
                        }
                    }
                    let c = column(pick.0, pick.1);
                    let layer = map.layers[c].min(dims[2] - 1);
                    Bubble { x: pick.0, y: pick.1, on: rng.next_f64() < 0.5, strength: map.weights[c], layer }
                }
            })
            .collect();
        GroundSources {
            bubbles,
            radius: s.radius / voxel_size,
            heat: s.heat as f32,
            vapor: s.vapor as f32,
            toggle: s.toggle,
            rng,
        }
    }

    /// Adds one step of heat and vapour to each bubble's layer: the lowest
    /// that can move (layer 1 on flat ground: layer 0 is the ground wall,
    /// where vertical velocity is zero, so heat put there could only diffuse
    /// away), or the first above the terrain. Returns the vapour added
    /// (summed serially, so it is the same for any thread count).
    pub fn apply(&mut self, theta: &mut [f32], vapor: &mut [f32], dims: [usize; 3]) -> f64 {
        for b in &mut self.bubbles {
            if self.rng.next_f64() < self.toggle {
                b.on = !b.on;
            }
        }
        let [nx, ny, _] = dims;
        let r = self.radius.max(0.5);
        let mut added = 0.0;
        for b in self.bubbles.iter().filter(|b| b.on) {
            let base = nx * ny * b.layer;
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
                    theta[base + x + nx * y] += self.heat * b.strength * w;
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
            let mut g = GroundSources::new(&s, dims, 50.0, seed, None);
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

    #[test]
    fn a_heat_map_places_and_scales_bubbles() {
        let dims = [20, 10, 8];
        // Only the east half heats, twice as strongly in its last column; the
        // terrain there lifts the feeding layer to 3.
        let mut weights = vec![0.0f32; 200];
        for y in 0..10 {
            for x in 10..20 {
                weights[x + 20 * y] = if x == 19 { 2.0 } else { 1.0 };
            }
        }
        let map = HeatMap { weights, layers: vec![3; 200] };
        let s = Sources { bubbles: 40, toggle: 0.0, ..Sources::default() };
        let g = GroundSources::new(&s, dims, 50.0, 3, Some(&map));
        assert!(g.bubbles.iter().all(|b| b.x >= 9.5 && b.layer == 3), "{:?}", g.bubbles);
        assert!(g.bubbles.iter().any(|b| b.strength == 2.0));
    }
}
