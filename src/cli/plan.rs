//! `cumulus plan`: the stages and effects a scene will run, and why the
//! others are skipped, without running anything.

use anyhow::Result;

use super::{load_scene, print_json, PlanArgs};

pub fn run(a: &PlanArgs) -> Result<()> {
    let scene = load_scene(&a.scene.scene)?;
    if a.units {
        let units = crate::units::units(&scene)?;
        if a.scene.json {
            return print_json(&units);
        }
        for u in &units {
            println!(
                "{:>5}  stage {}  {:<40} {:>9}  ~{:.0} s",
                u.index,
                u.stage,
                u.label(),
                crate::plan::human_bytes(u.estimated_bytes),
                u.estimated_seconds
            );
            for o in &u.outputs {
                println!("         {}", o.display());
            }
        }
        return Ok(());
    }
    let plan = crate::plan::make_plan(&scene)?;
    if a.scene.json {
        print_json(&plan)
    } else {
        print!("{}", plan.to_text());
        Ok(())
    }
}
