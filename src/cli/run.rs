//! `cumulus run` and `cumulus simulate`: the whole pipeline of a scene, or
//! only the outputs its simulation makes.

use anyhow::Result;

use super::{load_scene, print_json, RunArgs};
use crate::units::{self, Selection};
use crate::{pipeline, plan};

pub fn run(a: &RunArgs, simulate_only: bool) -> Result<()> {
    let mut scene = load_scene(&a.scene.scene)?;
    if simulate_only {
        scene.simulation_outputs_only();
    }
    let selection = match (a.unit, &a.shard) {
        (Some(i), _) => Selection::One(i),
        (None, Some(s)) => Selection::parse_shard(s)?,
        (None, None) => Selection::All,
    };
    let chosen = units::select(&scene, selection)?;
    let whole = matches!(selection, Selection::All)
        && matches!(chosen.as_slice(), [u] if u.kind == units::Kind::Scene);
    if !whole {
        // Several units (a library, clouds, a sequence's frames) or a slice of them.
        let reports = units::run_units(&scene, &chosen)?;
        if let (Selection::All, Some(r)) = (selection, &scene.output.report) {
            // The scene's report: every unit's, in order.
            let json = serde_json::to_string_pretty(&serde_json::json!({ "units": reports }))?;
            crate::output::write_text(&scene.resolve(&r.path), &json)?;
        }
        if a.scene.json {
            return print_json(&reports);
        }
        for r in &reports {
            println!("{}: {:.1} s", r.unit.label(), r.seconds);
            for p in &r.unit.outputs {
                println!("  wrote {}", p.display());
            }
        }
        return Ok(());
    }
    let plan = plan::make_plan(&scene)?;
    if !a.scene.json {
        eprint!("{}", plan.to_text());
    }
    let report = pipeline::run(&scene, plan)?;
    if a.scene.json {
        return print_json(&report);
    }
    for t in &report.times {
        println!("{:<9} {:.3} s", t.stage.name(), t.seconds);
    }
    for sim in &report.simulation {
        let [x, y, z] = sim.dims;
        println!("simulation {x}x{y}x{z}, {} steps, time per step:", sim.steps);
        for e in sim.effects.iter().filter(|e| e.runs > 0) {
            println!("  {:<20} {:8.2} ms", e.effect, e.ms_per_step);
        }
        println!(
            "  water: {:.1} initial + {:.1} from sources = {:.1} at the end; max cloud water {:.2} g/kg",
            sim.water_initial, sim.water_injected, sim.water_final, sim.max_cloud_water
        );
        if let Some(p) = &sim.projection {
            println!(
                "  projection ({} sides): {} iterations (at most {}), max |div v| {:.1e} (at most {:.1e}, from {:.2} before)",
                p.boundaries, p.last.iterations, p.worst.iterations, p.last.divergence, p.worst.divergence, p.last.divergence_before
            );
        }
    }
    for l in &report.lighting {
        print!("{}", l.to_text());
    }
    if let Some(r) = &report.render {
        print!("{}", r.to_text());
    }
    for p in &report.outputs {
        println!("wrote {}", p.display());
    }
    Ok(())
}
