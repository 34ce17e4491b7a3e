//! `docs/accuracy.md`: the sweep's report as a page – which setting each use
//! should pick, the plot, example images along the default cloud's front,
//! and a table per cloud.

use std::fmt::Write;

use super::{
    plot, CloudReport, Error, Report, REFERENCE_BANDS, REFERENCE_DIRECTIONS, REFERENCE_STEPS,
    REFERENCE_TOLERANCE, REPEAT_BUDGET,
};

fn seconds(s: f64) -> String {
    if s == 0.0 {
        "–".into()
    } else if s < 0.1 {
        format!("{:.1} ms", s * 1e3)
    } else {
        format!("{s:.2} s")
    }
}

fn pct(e: f64) -> String {
    format!("{:+.1}%", 100.0 * e)
}

fn err(e: Option<&Error>) -> (String, String) {
    e.map_or(("–".into(), "–".into()), |e| (format!("{:.3}", e.relative_rmse), pct(e.mean_on_cloud)))
}

/// The README's one line: the baseline preview against Cycles path-traced
/// on the default cloud.
pub fn summary(report: &Report) -> Option<String> {
    let c = report.clouds.iter().find(|c| c.name == "default")?;
    let cycles = c.cycles.as_ref()?;
    let base = c.rows.first()?;
    let e = base.vs_cycles?;
    Some(format!(
        "on the default scene a preview frame takes {} against {:.1} s for a Cycles render ({:.0}× faster; a change of light {} in all), at {:.2} relative RMSE from Cycles path-traced ({} on the cloud's mean; Cycles' own noise {:.3})",
        seconds(base.seconds.frame),
        cycles.seconds_per_render,
        cycles.seconds_per_render / base.seconds.frame.max(1e-9),
        seconds(base.seconds.total),
        e.relative_rmse,
        pct(e.mean_on_cloud),
        cycles.noise.relative_rmse
    ))
}

fn cloud_table(out: &mut String, c: &CloudReport) {
    let [x, y, z] = c.dims;
    let _ = writeln!(
        out,
        "### {}\n\n{}; {x}×{y}×{z} voxels, image {}×{}.",
        c.name, c.description, c.image[0], c.image[1]
    );
    if let Some(cy) = &c.cycles {
        let _ = writeln!(
            out,
            "Cycles path-traced at {} samples per pixel and {} volume bounces, {:.1} s per render; its own noise (two seeds against each other): relative RMSE {:.3}, mean on the cloud {}. `cumulus compare`'s preview matched the baseline row to a relative RMSE of {:.1e} (same camera and light).",
            cy.samples,
            cy.bounces,
            cy.seconds_per_render,
            cy.noise.relative_rmse,
            pct(cy.noise.mean_on_cloud),
            cy.preview_check
        );
    }
    out.push_str("\n| setting | knob | lighting | spectra | frame | total | rel. RMSE vs reference | mean on cloud vs reference | rel. RMSE vs Cycles | mean on cloud vs Cycles | front |\n");
    out.push_str("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|:-:|\n");
    for r in &c.rows {
        let (rr, rm) = err(Some(&r.vs_reference));
        let (cr, cm) = err(r.vs_cycles.as_ref());
        let name = if r.unconverged { format!("{} (not converged)", r.setting) } else { r.setting.clone() };
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {rr} | {rm} | {cr} | {cm} | {} |",
            r.knob,
            seconds(r.seconds.lighting),
            seconds(r.seconds.spectra),
            seconds(r.seconds.frame),
            seconds(r.seconds.total),
            if r.front { "●" } else { "" }
        );
    }
    out.push('\n');
}

/// Compares two runs' errors and times (the page's rerun check).
pub fn against_previous(now: &Report, before: &Report) -> String {
    let (mut worst_error, mut ratios) = (0.0f64, Vec::new());
    for (a, b) in now.clouds.iter().zip(&before.clouds) {
        for (r, s) in a.rows.iter().zip(&b.rows) {
            if r.setting == s.setting {
                worst_error =
                    worst_error.max((r.vs_reference.relative_rmse - s.vs_reference.relative_rmse).abs());
                if s.seconds.total > 0.0 && r.seconds.total > 0.0 {
                    ratios.push((r.seconds.total / s.seconds.total - 1.0).abs());
                }
            }
        }
    }
    ratios.sort_by(f64::total_cmp);
    let at = |q: f64| ratios.get(((ratios.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    format!(
        "Against the previous run: the largest change of a relative RMSE is {worst_error:.2e}; total times differ by {:.0}% (median over the settings) and {:.0}% (90th percentile).",
        100.0 * at(0.5),
        100.0 * at(0.9)
    )
}

/// The page; `images` are (cloud, setting, path relative to the page).
pub fn write(
    report: &Report,
    images: &[(String, String, String)],
    plot_path: &str,
    previous: Option<&Report>,
) -> String {
    let mut out = String::new();
    out.push_str("# What accuracy costs in time\n\n");
    let _ = writeln!(
        out,
        "Written by `{}` (the whole run took {:.0} s) on {}. Every figure below is from that run; rerun the command to regenerate the page, its plot and its images.\n",
        report.command, report.seconds, report.machine
    );
    if let Some(s) = summary(report) {
        let _ = writeln!(out, "In one line: {s}.\n");
    }
    let _ = writeln!(
        out,
        "**How it is measured.** Each cloud is lit and previewed with the built-in scene's settings (the *baseline*: fast lighting, 3 SH bands, δ-M, 64 sample directions; the Fourier preview with tricubic interpolation, padding 2 and the ψ depth term), then with one knob turned at a time. The *reference* is the most accurate cumulus can do: converged lighting to an estimated relative error of {REFERENCE_TOLERANCE:.0e} with {REFERENCE_BANDS} bands and {REFERENCE_DIRECTIONS} directions, ray-marched at {REFERENCE_STEPS} steps per voxel with the exact transmittance to the eye. Times are per stage – lighting, the spectra (Fourier only) and one frame – each the median of up to {} runs (a stage stops repeating after {REPEAT_BUDGET:.0} s); *total* is what a change of light costs. Settings that light alike share one lighting run. Errors are over the whole image: the relative RMSE (RMSE over all pixels and channels / RMS of the other image) and the bias of the mean radiance over the cloud's pixels (where the reference differs from the sky by more than 1%). The front (●) holds the settings no other beats in both total time and relative RMSE against the reference; Cycles' rows are measured, not chosen, and stay off it.\n",
        report.repeats
    );
    out.push_str("## Which setting to pick\n\n| use | budget | ");
    for c in &report.clouds {
        let _ = write!(out, "{} | ", c.name);
    }
    out.push_str("\n|---|---|");
    out.push_str(&"---|".repeat(report.clouds.len()));
    out.push('\n');
    if let Some(first) = report.clouds.first() {
        for (i, u) in first.uses.iter().enumerate() {
            let _ = write!(out, "| {} | {} | ", u.name, u.rule);
            for c in &report.clouds {
                let u = &c.uses[i];
                match &u.setting {
                    Some(s) => {
                        let _ =
                            write!(out, "{s}: {}, rel. RMSE {:.3} | ", seconds(u.seconds), u.relative_rmse);
                    }
                    None => out.push_str("nothing fits | "),
                }
            }
            out.push('\n');
        }
    }
    out.push('\n');
    let colours: Vec<String> = report
        .clouds
        .iter()
        .zip(plot::COLOURS)
        .map(|(c, (colour, _))| format!("{} {colour}", c.name))
        .collect();
    let _ = writeln!(
        out,
        "## Error against time\n\n![relative RMSE against the reference (vertical, log) over total seconds (horizontal, log)]({plot_path})\n\nRelative RMSE against the reference (vertical) over total seconds (horizontal), both on decade axes; {}; large dots are on the front, joined by a line. The reference itself (error 0) is not drawn.\n",
        colours.join(", ")
    );
    if !images.is_empty() {
        out.push_str("## The default cloud along its front\n\n");
        for (_, setting, path) in images {
            let _ = writeln!(out, "![{setting}]({path}) ");
        }
        let names: Vec<&str> = images.iter().map(|(_, s, _)| s.as_str()).collect();
        let _ = writeln!(out, "\nLeft to right: {}.\n", names.join(", "));
    }
    out.push_str("## The settings, cloud by cloud\n\n");
    for c in &report.clouds {
        cloud_table(&mut out, c);
    }
    out.push_str("## Timing noise\n\n");
    let mut spreads: Vec<f64> =
        report.clouds.iter().flat_map(|c| c.rows.iter().map(|r| r.seconds.spread)).collect();
    spreads.sort_by(f64::total_cmp);
    let at =
        |q: f64| spreads.get(((spreads.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    if report.repeats < 2 {
        out.push_str("One run per stage: this run did not measure its timing noise (`--repeats 3` does).");
    } else {
        let _ = write!(
            out,
            "The machine is shared: the repeated runs of a setting's slowest stage spread by {:.0}% of their median (median over the settings; 90th percentile {:.0}%).",
            100.0 * at(0.5),
            100.0 * at(0.9)
        );
    }
    out.push_str(" The errors are deterministic: a rerun gives the same figures.\n");
    if let Some(p) = previous {
        let _ = writeln!(out, "\n{}", against_previous(report, p));
    }
    out
}
