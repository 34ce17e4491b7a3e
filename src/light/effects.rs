//! The registry of lighting effects: each one's name and when it changes
//! nothing for a scene, in the order the plan and the report list them.
//!
//! An effect is a term of the transport model (`model.rs`) that the methods
//! honour through [`Effects`]; this registry is what the rest of the
//! program knows of it. The plan asks [`idle`] why an enabled effect would
//! change nothing (a black sun, albedo 0, ...) and reports it skipped.

use serde::Serialize;

use crate::scene::{LightEffect, Scene};

/// One lighting effect.
pub struct Effect {
    pub id: LightEffect,
    /// Its name in `lighting.effects`, the plan and the report.
    pub name: &'static str,
    /// Why it changes nothing for this scene, if it does not (it is then
    /// skipped). Enabled or not is the plan's question, not this.
    pub idle: fn(&Scene) -> Option<&'static str>,
}

/// The sun lights the cloud (its intensity and colour are not 0).
fn sun(scene: &Scene) -> bool {
    scene.lighting.effects.contains(&LightEffect::DirectSun)
        && scene.sun.intensity > 0.0
        && scene.sun.color.iter().any(|c| *c > 0.0)
}

/// The sky lights the cloud (some colour is not black).
fn sky(scene: &Scene) -> bool {
    scene.lighting.effects.contains(&LightEffect::Sky)
        && scene.sky.zenith.iter().chain(&scene.sky.horizon).any(|c| *c > 0.0)
}

fn scattering(scene: &Scene) -> Option<&'static str> {
    if scene.lighting.albedo == 0.0 {
        Some("lighting.albedo is 0: nothing scatters")
    } else if !sun(scene) && !sky(scene) {
        Some("no sun or sky light to scatter")
    } else {
        None
    }
}

/// Every lighting effect, in the order the plan lists them.
pub const REGISTRY: &[Effect] = &[
    Effect {
        id: LightEffect::DirectSun,
        name: "direct_sun",
        idle: |s| (!sun(s)).then_some("the sun is black (sun.intensity or sun.color is 0)"),
    },
    Effect { id: LightEffect::ForwardScattering, name: "forward_scattering", idle: scattering },
    Effect { id: LightEffect::BackwardScattering, name: "backward_scattering", idle: scattering },
    Effect { id: LightEffect::Sky, name: "sky", idle: |s| (!sky(s)).then_some("the sky is black") },
    Effect {
        id: LightEffect::Ground,
        name: "ground",
        idle: |s| {
            if s.ground.albedo == 0.0 {
                Some("ground.albedo is 0")
            } else if !sun(s) && !sky(s) {
                Some("no sun or sky light reaches the ground")
            } else {
                None
            }
        },
    },
];

/// The registry's entry of an effect.
pub fn of(effect: LightEffect) -> &'static Effect {
    REGISTRY
        .iter()
        .find(|e| e.id == effect)
        .expect("every LightEffect is registered (test every_effect_is_registered)")
}

impl LightEffect {
    /// Every effect, in the registry's order.
    pub const ALL: [LightEffect; REGISTRY.len()] = {
        let mut all = [LightEffect::DirectSun; REGISTRY.len()];
        let mut n = 0;
        while n < all.len() {
            all[n] = REGISTRY[n].id;
            n += 1;
        }
        all
    };

    pub fn name(self) -> &'static str {
        of(self).name
    }
}

/// Which lighting effects run: the form the methods read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Effects {
    pub direct_sun: bool,
    pub forward_scattering: bool,
    pub backward_scattering: bool,
    pub sky: bool,
    pub ground: bool,
}

impl Effects {
    pub fn from_list(list: &[LightEffect]) -> Effects {
        let has = |e| list.contains(&e);
        Effects {
            direct_sun: has(LightEffect::DirectSun),
            forward_scattering: has(LightEffect::ForwardScattering),
            backward_scattering: has(LightEffect::BackwardScattering),
            sky: has(LightEffect::Sky),
            ground: has(LightEffect::Ground),
        }
    }
    pub fn all() -> Effects {
        Effects::from_list(&LightEffect::ALL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every word a scene may use has one entry, under the same name.
    #[test]
    fn every_effect_is_registered() {
        let words = crate::scene::words::<LightEffect>();
        assert_eq!(words.len(), REGISTRY.len());
        for (v, e) in words {
            let entries: Vec<_> = REGISTRY.iter().filter(|r| r.id == e).collect();
            assert_eq!(entries.len(), 1, "{v} has one entry");
            assert_eq!(entries[0].name, v, "the registry's name is the scene's");
        }
    }

    /// The default scene's sun, sky, albedo and ground make every effect
    /// count; a black sun idles the sun alone while the sky still lights.
    #[test]
    fn idle_follows_the_scene() {
        let mut scene = Scene::default_scene();
        assert!(REGISTRY.iter().all(|e| (e.idle)(&scene).is_none()));
        scene.sun.intensity = 0.0;
        let idle: Vec<_> = REGISTRY.iter().filter(|e| (e.idle)(&scene).is_some()).map(|e| e.name).collect();
        assert_eq!(idle, ["direct_sun"]);
        scene.sky.zenith = [0.0; 3];
        scene.sky.horizon = [0.0; 3];
        assert!(REGISTRY.iter().all(|e| (e.idle)(&scene).is_some()));
    }
}
