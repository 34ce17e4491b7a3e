//! The scene's range checks: what serde cannot say about a scene's values.

use anyhow::{anyhow, Result};

use super::*;

impl Scene {
    /// The range checks of [`Scene::load`], for a scene changed after loading
    /// (e.g. by command-line options); the error names the key.
    pub fn validate_values(&self) -> Result<()> {
        self.validate().map_err(|(key, msg)| anyhow!("{key}: {msg}"))
    }

    /// Range checks serde cannot express; the error names the key (dotted path).
    ///
    /// Every number a scene carries is bounded here, before any work: sizes
    /// and counts that drive allocation or time have stated limits (see the
    /// `MAX_*` constants), and every real number is finite and small enough
    /// that it and the positions, products and f32 casts made from it stay
    /// finite.
    pub(super) fn validate(&self) -> std::result::Result<(), (String, String)> {
        let err = |key: &str, msg: String| Err((key.to_string(), msg));
        let l = &self.lattice;
        let sizes = |key: &str, size: [usize; 3]| -> std::result::Result<(), (String, String)> {
            if size.iter().any(|&n| n == 0 || n > MAX_LATTICE_AXIS) {
                return err(
                    key,
                    format!("every size must be between 1 and {MAX_LATTICE_AXIS}, got {size:?}"),
                );
            }
            Ok(())
        };
        sizes("lattice.size", l.size)?;
        if !(l.voxel_size.is_finite() && l.voxel_size > 0.0) {
            return err("lattice.voxel_size", format!("must be a positive number, got {}", l.voxel_size));
        }
        if !(VOXEL_SIZE_RANGE.0..=VOXEL_SIZE_RANGE.1).contains(&l.voxel_size) {
            return err(
                "lattice.voxel_size",
                format!(
                    "must be between {:e} and {:e} world units, got {:e}",
                    VOXEL_SIZE_RANGE.0, VOXEL_SIZE_RANGE.1, l.voxel_size
                ),
            );
        }
        placed("lattice.origin", l.origin, l.size, l.voxel_size)?;
        let mut names = std::collections::BTreeSet::new();
        for (n, c) in self.clouds.iter().enumerate() {
            let ok = !c.name.is_empty()
                && c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
            if !ok || !names.insert(c.name.as_str()) {
                return err(
                    &format!("clouds.{n}.name"),
                    format!("{:?} must be unique, non-empty letters, digits, - or _", c.name),
                );
            }
            if let Some(s) = c.size {
                sizes(&format!("clouds.{n}.size"), s)?;
            }
            placed(&format!("clouds.{n}.origin"), c.origin, c.size.unwrap_or(l.size), l.voxel_size)?;
        }
        if let Some(lib) = &self.library {
            lib.check()?;
            if !self.clouds.is_empty() {
                return err("library", "a library varies one cloud: it cannot also hold [[clouds]]".into());
            }
        }
        if self.clouds.len() > MAX_CLOUDS {
            return err("clouds", format!("at most {MAX_CLOUDS} clouds, got {}", self.clouds.len()));
        }
        let sim = &self.simulation;
        let unit = |key: &str, v: f64| -> std::result::Result<(), (String, String)> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                err(key, format!("must be between 0 and 1, got {v}"))
            }
        };
        // A non-negative number at most `max`.
        let upto = |key: &str, v: f64, max: f64| -> std::result::Result<(), (String, String)> {
            if v.is_finite() && v >= 0.0 && v <= max {
                Ok(())
            } else {
                err(key, format!("must be a number between 0 and {max:e}, got {v}"))
            }
        };
        let within = |key: &str, v: f64, max: f64| -> std::result::Result<(), (String, String)> {
            if v.is_finite() && v.abs() <= max {
                Ok(())
            } else {
                err(key, format!("must be a number between {:e} and {max:e}, got {v}", -max))
            }
        };
        if sim.steps > MAX_STEPS {
            return err("simulation.steps", format!("must be at most {MAX_STEPS}, got {}", sim.steps));
        }
        if sim.write_every > 0 && sim.steps / sim.write_every > MAX_FILES {
            return err(
                "simulation.write_every",
                format!(
                    "{} steps written every {} step(s) would write {} numbered files per output; at most {MAX_FILES}",
                    sim.steps,
                    sim.write_every,
                    sim.steps / sim.write_every
                ),
            );
        }
        // `unknown` also holds the effects' keys: serde's nested flatten
        // hands each struct a copy of the table.
        let known: Vec<&str> = SimulationSettings::KEYS.into_iter().chain(effects::Effects::keys()).collect();
        if let Some(key) = sim.unknown.keys().find(|k| !known.contains(&k.as_str())) {
            return err(
                &format!("simulation.{key}"),
                format!("unknown field `{key}`, expected one of {}", known.join(", ")),
            );
        }
        effects::Check::check(&sim.effect)?;
        upto("simulation.extinction", sim.extinction, MAX_EXTINCTION)?;
        if !(sim.step_seconds.is_finite() && sim.step_seconds >= 1e-6 && sim.step_seconds <= 1e9) {
            return err(
                "simulation.step_seconds",
                format!("must be between 1e-6 and 1e9, got {}", sim.step_seconds),
            );
        }
        let atm = &self.atmosphere;
        unit("atmosphere.ground_humidity", atm.ground_humidity)?;
        unit("atmosphere.top_humidity", atm.top_humidity)?;
        within("atmosphere.ground_temperature", atm.ground_temperature, 1e3)?;
        within("atmosphere.lapse_rate", atm.lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.inversion_lapse_rate", atm.inversion_lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.dry_lapse_rate", atm.dry_lapse_rate, MAX_LAPSE_RATE)?;
        within("atmosphere.inversion_height", atm.inversion_height, MAX_LENGTH)?;
        if !(atm.units_per_km.is_finite() && atm.units_per_km >= 1e-6 && atm.units_per_km <= 1e12) {
            return err(
                "atmosphere.units_per_km",
                format!("must be between 1e-6 and 1e12, got {}", atm.units_per_km),
            );
        }
        if atm.wind.len() > MAX_WIND_ROWS {
            return err("atmosphere.wind", format!("at most {MAX_WIND_ROWS} rows, got {}", atm.wind.len()));
        }
        for (n, &[height, speed, direction]) in atm.wind.iter().enumerate() {
            // Speeds become cells per step in f32: at most 1e15 · 1e9 s / 1e-6.
            let bad = if !(height.is_finite() && height.abs() <= MAX_LENGTH) {
                Some(format!("height {height} must be within ±{MAX_LENGTH:e}"))
            } else if !(speed.is_finite() && (0.0..=MAX_LENGTH).contains(&speed)) {
                Some(format!("speed {speed} must be between 0 and {MAX_LENGTH:e} world units per second"))
            } else if !(direction.is_finite() && (0.0..=360.0).contains(&direction)) {
                Some(format!("direction {direction} must be between 0 and 360 degrees"))
            } else if n > 0 && height <= atm.wind[n - 1][0] {
                Some(format!("height {height} must be above the row before's ({})", atm.wind[n - 1][0]))
            } else {
                None
            };
            if let Some(why) = bad {
                return err("atmosphere.wind", format!("row {n} ([height, speed, direction]): {why}"));
            }
        }
        if sim.effects.contains(&SimEffect::Wind) && atm.wind.is_empty() {
            return err(
                "simulation.effects",
                "lists wind, but atmosphere.wind is empty: give the profile as [[height, speed, direction], ...]".into(),
            );
        }
        if !(-60.0..=60.0).contains(&atm.ground_temperature) {
            return err(
                "atmosphere.ground_temperature",
                format!("must be between -60 and 60 °C, got {}", atm.ground_temperature),
            );
        }
        // The saturation curve A·exp(−B/(T + C)) has a pole at T = −237 °C
        // (past it saturation overflows), and the state is f32: the ambient
        // air must stay above −150 °C over every lattice's heights. Hot air
        // is only unphysical, not a numerical hazard: its bound is loose.
        for (name, s) in self.per_cloud() {
            let l = &s.lattice;
            let heights = [l.origin[2], l.origin[2] + l.voxel_size * (l.size[2] - 1) as f64];
            for z in &heights {
                // In f32, as the simulation's ambient profile holds them.
                let (t, dry) = atm.ambient(*z);
                let (theta, dry) = ((t + dry) as f32, dry as f32);
                let t = theta - dry;
                if !(t.is_finite() && (-150.0..=1e4).contains(&t) && theta.abs() <= 1e6) {
                    let at = name.as_ref().map_or(String::new(), |n| format!(" of cloud '{n}'"));
                    return err(
                        "atmosphere.lapse_rate",
                        format!(
                            "the ambient air at height {z}{at} would be {t:.1} °C (potential temperature {theta:.1} °C); \
                             keep it within -150..=10000 °C (atmosphere.lapse_rate, inversion_height, inversion_lapse_rate, \
                             dry_lapse_rate and units_per_km set it)"
                        ),
                    );
                }
            }
        }
        let src = &self.sources;
        if src.bubbles > MAX_BUBBLES {
            return err("sources.bubbles", format!("must be at most {MAX_BUBBLES}, got {}", src.bubbles));
        }
        unit("sources.toggle", src.toggle)?;
        upto("sources.radius", src.radius, MAX_LENGTH)?;
        upto("sources.spread", src.spread, MAX_LENGTH)?;
        upto("sources.heat", src.heat, MAX_SOURCE)?;
        upto("sources.vapor", src.vapor, MAX_SOURCE)?;
        // The turbulent ground (simulate/sources.rs): every key 0 or its
        // default leaves the sources as they were.
        upto("sources.noise", src.noise, 10.0)?;
        if !(src.noise_scale.is_finite() && (1e-6..=MAX_LENGTH).contains(&src.noise_scale)) {
            return err(
                "sources.noise_scale",
                format!("must be between 1e-6 and {MAX_LENGTH:e} world units, got {}", src.noise_scale),
            );
        }
        if !(1..=MAX_NOISE_OCTAVES).contains(&src.noise_octaves) {
            return err(
                "sources.noise_octaves",
                format!("must be between 1 and {MAX_NOISE_OCTAVES}, got {}", src.noise_octaves),
            );
        }
        upto("sources.noise_speed", src.noise_speed, MAX_LENGTH)?;
        upto("sources.perturbation", src.perturbation, MAX_SOURCE)?;
        within("sources.boundary_layer", src.boundary_layer, MAX_LENGTH)?;
        upto("sources.radius_spread", src.radius_spread, MAX_SPREAD)?;
        upto("sources.strength_spread", src.strength_spread, MAX_SPREAD)?;
        if let Some(t) = &self.terrain {
            within("terrain.base", t.base, MAX_LENGTH)?;
            within("terrain.scale", t.scale, MAX_LENGTH)?;
            within("terrain.elevation_gain", t.elevation_gain, MAX_COEFFICIENT)?;
        }
        let lt = &self.lighting;
        if !(1..=8).contains(&lt.bands) {
            return err("lighting.bands", format!("must be between 1 and 8, got {}", lt.bands));
        }
        if !(0.0..=1.0).contains(&lt.albedo) {
            return err("lighting.albedo", format!("must be between 0 and 1, got {}", lt.albedo));
        }
        if !(lt.phase_g > -1.0 && lt.phase_g < 1.0) {
            return err("lighting.phase_g", format!("must be strictly between -1 and 1, got {}", lt.phase_g));
        }
        if !(6..=4096).contains(&lt.directions) {
            return err("lighting.directions", format!("must be between 6 and 4096, got {}", lt.directions));
        }
        if !(lt.tolerance >= 1e-9 && lt.tolerance < 1.0) {
            return err(
                "lighting.tolerance",
                format!("must be at least 1e-9 and below 1, got {}", lt.tolerance),
            );
        }
        if !(1..=MAX_ITERATIONS).contains(&lt.max_iterations) {
            return err(
                "lighting.max_iterations",
                format!("must be between 1 and {MAX_ITERATIONS}, got {}", lt.max_iterations),
            );
        }
        if !(lt.noise >= 1e-4 && lt.noise <= 1.0) {
            return err("lighting.noise", format!("must be between 1e-4 and 1, got {}", lt.noise));
        }
        if !(lt.time_budget > 0.0 && lt.time_budget <= 86400.0) {
            return err(
                "lighting.time_budget",
                format!("must be above 0 and at most 86400 seconds, got {}", lt.time_budget),
            );
        }
        if !(1..=1u64 << 40).contains(&lt.max_photons) {
            return err(
                "lighting.max_photons",
                format!("must be between 1 and 2^40, got {}", lt.max_photons),
            );
        }
        upto("lighting.threshold", lt.threshold, MAX_EXTINCTION)?;
        if let Err(msg) = direction(self.sun.direction) {
            return err("sun.direction", msg);
        }
        for (key, c) in [
            ("sun.color", self.sun.color),
            ("sky.zenith", self.sky.zenith),
            ("sky.horizon", self.sky.horizon),
            ("camera.background", self.camera.background),
        ] {
            if !c.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= MAX_LIGHT) {
                return err(key, format!("colours must be between 0 and {MAX_LIGHT:e}, got {c:?}"));
            }
        }
        upto("sun.intensity", self.sun.intensity, MAX_LIGHT)?;
        if !(0.0..=1.0).contains(&self.ground.albedo) {
            return err("ground.albedo", format!("must be between 0 and 1, got {}", self.ground.albedo));
        }
        let c = &self.camera;
        if let Err(msg) = direction(c.direction) {
            return err("camera.direction", msg);
        }
        if direction(c.up).is_err() || parallel(c.direction, c.up) {
            return err(
                "camera.up",
                "must be a finite non-zero vector (largest component between 1e-18 and 1e18), not parallel to camera.direction".into(),
            );
        }
        if c.image.iter().any(|&n| n == 0 || n > MAX_IMAGE_SIDE) {
            return err(
                "camera.image",
                format!("sizes must be between 1 and {MAX_IMAGE_SIDE}, got {:?}", c.image),
            );
        }
        upto("camera.width", c.width, MAX_LENGTH)?;
        if let Some(centre) = c.centre {
            if !centre.iter().all(|v| v.is_finite() && v.abs() <= MAX_LENGTH) {
                return err(
                    "camera.centre",
                    format!("must be finite, within ±{MAX_LENGTH:e}, got {centre:?}"),
                );
            }
        }
        for (n, out) in self.output.vdb.iter().enumerate() {
            if out.grids.is_empty() {
                return err(&format!("output.vdb.{n}.grids"), "lists no grid".into());
            }
        }
        for (n, out) in self.output.nvdb.iter().enumerate() {
            if out.grids.is_empty() {
                return err(&format!("output.nvdb.{n}.grids"), "lists no grid".into());
            }
            if !out.path.extension().is_some_and(|e| e.eq_ignore_ascii_case("nvdb")) {
                return err(
                    &format!("output.nvdb.{n}.path"),
                    format!("must end in .nvdb, got {:?}", out.path),
                );
            }
        }
        for (n, out) in self.output.preview.iter().enumerate() {
            let ext = out.path.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !matches!(ext, "png" | "exr") {
                return err(
                    &format!("output.preview.{n}.path"),
                    format!("must end in .png or .exr, got {:?}", out.path),
                );
            }
            if !(1..=MAX_FRAMES).contains(&out.frames) {
                return err(
                    &format!("output.preview.{n}.frames"),
                    format!("must be between 1 and {MAX_FRAMES}, got {}", out.frames),
                );
            }
        }
        if let Some(d) = &self.detail {
            if !(2..=4).contains(&d.refine) {
                return err("detail.refine", format!("must be 2, 3 or 4, got {}", d.refine));
            }
            if !(0.0..=1.0).contains(&d.billow) {
                return err("detail.billow", format!("must be within 0..=1, got {}", d.billow));
            }
            if !(0.0..=1.0).contains(&d.wisp) {
                return err("detail.wisp", format!("must be within 0..=1, got {}", d.wisp));
            }
            if !(0.5..=16.0).contains(&d.scale) {
                return err(
                    "detail.scale",
                    format!("must be within 0.5..=16 lattice cells, got {}", d.scale),
                );
            }
            if !(0.3..=0.95).contains(&d.gain) {
                return err("detail.gain", format!("must be within 0.3..=0.95, got {}", d.gain));
            }
            if !(1.5..=3.0).contains(&d.lacunarity) {
                return err("detail.lacunarity", format!("must be within 1.5..=3, got {}", d.lacunarity));
            }
            if !(0.0..=0.8).contains(&d.sharpen) {
                return err("detail.sharpen", format!("must be within 0..=0.8, got {}", d.sharpen));
            }
            if !(1..=8).contains(&d.octaves) {
                return err("detail.octaves", format!("must be 1 to 8, got {}", d.octaves));
            }
        }
        let r = &self.render;
        if !(1..=MAX_SLABS).contains(&r.slabs) {
            return err("render.slabs", format!("must be between 1 and {}, got {}", MAX_SLABS, r.slabs));
        }
        if !(1..=2).contains(&r.padding) {
            return err("render.padding", format!("must be 1 or 2, got {}", r.padding));
        }
        if !(0.0..=1.0).contains(&r.cue_strength) {
            return err("render.cue_strength", format!("must be within 0..=1, got {}", r.cue_strength));
        }
        if !(r.exposure.is_finite() && r.exposure >= 1e-9 && r.exposure <= 1e9) {
            return err("render.exposure", format!("must be between 1e-9 and 1e9, got {}", r.exposure));
        }
        Ok(())
    }
}

/// A lattice placed at `origin` must keep every voxel centre representable:
/// its far corner within [`MAX_VOXELS_FROM_ZERO`] voxels of world 0.
fn placed(
    key: &str,
    origin: [f64; 3],
    size: [usize; 3],
    voxel_size: f64,
) -> std::result::Result<(), (String, String)> {
    if !origin.iter().all(|v| v.is_finite()) {
        return Err((key.into(), format!("must be finite, got {origin:?}")));
    }
    let far = (0..3).map(|a| origin[a].abs() + voxel_size * (size[a] - 1) as f64).fold(0.0, f64::max);
    if far > MAX_VOXELS_FROM_ZERO * voxel_size {
        return Err((
            key.into(),
            format!(
                "{origin:?} puts the lattice {:.3e} voxels from world 0; at most {MAX_VOXELS_FROM_ZERO:e} (f32 positions must still tell its voxels apart): move the origin closer or use larger voxels",
                far / voxel_size
            ),
        ));
    }
    Ok(())
}

/// A direction whose f32 form can be normalised: finite, non-zero, its
/// largest component within 1e-18..=1e18 (squares stay within f32).
fn direction(v: [f64; 3]) -> std::result::Result<(), String> {
    let largest = v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if nonzero_finite(v) && (1e-18..=1e18).contains(&largest) {
        Ok(())
    } else {
        Err(format!(
            "must be a finite, non-zero vector with its largest component between 1e-18 and 1e18, got {v:?}"
        ))
    }
}

fn nonzero_finite(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite()) && v.iter().any(|x| *x != 0.0)
}

fn parallel(a: [f64; 3], b: [f64; 3]) -> bool {
    let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let n = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    n(c) <= 1e-9 * n(a) * n(b)
}
