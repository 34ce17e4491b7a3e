//! `cumulus plan`: the stages and effects a scene will run, and why the
//! others are skipped, without running anything.

use anyhow::Result;

use super::{load_scene, print_json, SceneArgs};

pub fn run(a: &SceneArgs) -> Result<()> {
    let scene = load_scene(&a.scene)?;
    let plan = crate::plan::make_plan(&scene)?;
    if a.json {
        print_json(&plan)
    } else {
        print!("{}", plan.to_text());
        Ok(())
    }
}
