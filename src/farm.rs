//! `cumulus farm`: a scene's work units ([`crate::units`]) as Slurm job
//! arrays, and the check of what they wrote.
//!
//! cumulus schedules nothing itself. [`write_scripts`] writes one `sbatch`
//! script per stage – an array over the stage's units, each task running
//! `cumulus run SCENE --unit $SLURM_ARRAY_TASK_ID` – and [`submit`] hands
//! them to `sbatch`, the second stage depending on the first (`afterok`).
//! [`gather`] checks every unit's outputs (present, readable, finite),
//! writes the scene's manifest (every file with its unit, seed, parameters,
//! size and content hash), the combined report and a contact sheet of the
//! previews, and names the units that must run again. The scene's content
//! hash, recorded at submission, makes gather refuse a scene that changed.
//! What was checked of Slurm and munge on this machine is in
//! docs/conventions.md, "Work units and the farm".

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::scene::Scene;
use crate::units::Unit;

/// FNV-1a (64 bits) of `bytes`, as 16 hex digits: the manifest's content
/// hash and the scene's (not cryptographic; it detects change, not attack).
pub fn fnv1a(bytes: &[u8]) -> String {
    let h =
        bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3));
    format!("{h:016x}")
}

fn hash_file(path: &Path) -> Result<String> {
    Ok(fnv1a(&std::fs::read(path).with_context(|| format!("reading {}", path.display()))?))
}

/// Where the farm's files of `scene_path` go: beside it, named after it.
pub fn beside(scene_path: &Path, suffix: &str) -> PathBuf {
    let stem = scene_path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    scene_path.with_file_name(format!("{stem}{suffix}"))
}

/// How the jobs ask for resources.
#[derive(Clone, Debug, Default)]
pub struct Resources {
    pub partition: Option<String>,
    pub account: Option<String>,
    /// Slurm's time format; default from the units' estimates.
    pub time: Option<String>,
    pub cpus: usize,
    /// The cumulus executable the nodes run (on the shared filesystem).
    pub exe: PathBuf,
}

/// What `farm slurm` wrote and submitted (`SCENE.farm.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Submission {
    pub scene: PathBuf,
    pub scene_hash: String,
    pub units: usize,
    /// Per stage: its script and its units.
    pub stages: Vec<Stage>,
    /// The job ids `sbatch` returned, per stage (empty when not submitted).
    pub jobs: Vec<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Stage {
    pub script: PathBuf,
    pub units: Vec<usize>,
}

/// A time limit in Slurm's `D-HH:MM:SS`.
fn slurm_time(seconds: f64) -> String {
    let s = seconds.ceil() as u64;
    format!("{}-{:02}:{:02}:{:02}", s / 86400, s / 3600 % 24, s / 60 % 60, s % 60)
}

/// Slurm's `--array` list of `units` (ranges where they run on).
pub fn array_list(units: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < units.len() {
        let mut j = i;
        while j + 1 < units.len() && units[j + 1] == units[j] + 1 {
            j += 1;
        }
        parts.push(if i == j { units[i].to_string() } else { format!("{}-{}", units[i], units[j]) });
        i = j + 1;
    }
    parts.join(",")
}

/// Writes one `sbatch` script per stage of `units` beside the scene.
pub fn write_scripts(scene_path: &Path, scene: &Scene, units: &[Unit], r: &Resources) -> Result<Submission> {
    let scene_path = scene_path.canonicalize().with_context(|| format!("{}", scene_path.display()))?;
    let dir = scene_path.parent().expect("a file has a folder").to_path_buf();
    let logs = beside(&scene_path, ".farm-logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let exe = r.exe.canonicalize().with_context(|| format!("the cumulus executable {}", r.exe.display()))?;
    let mut stages = Vec::new();
    for stage in [1, 2] {
        let members: Vec<&Unit> = units.iter().filter(|u| u.stage == stage).collect();
        if members.is_empty() {
            continue;
        }
        let indices: Vec<usize> = members.iter().map(|u| u.index).collect();
        let bytes = members.iter().map(|u| u.estimated_bytes).max().unwrap_or(0);
        // Three times the estimate on one core, at least ten minutes: a
        // unit killed at its limit costs a resubmission.
        let seconds = members.iter().map(|u| u.estimated_seconds).fold(0.0, f64::max);
        let time = r.time.clone().unwrap_or_else(|| slurm_time((3.0 * seconds).max(600.0)));
        let mem_mb = (bytes as f64 * 1.5 / 1048576.0).ceil() as u64 + 512;
        let mut text = String::from("#!/bin/bash\n");
        text += &format!(
            "# Written by `cumulus farm slurm {}`: stage {stage} of its work units.\n",
            scene_path.display()
        );
        text += &format!("#SBATCH --job-name=cumulus-{}-{stage}\n", scene.name);
        text += &format!("#SBATCH --array={}\n", array_list(&indices));
        text += &format!("#SBATCH --cpus-per-task={}\n", r.cpus.max(1));
        text += &format!("#SBATCH --mem={mem_mb}M\n");
        text += &format!("#SBATCH --time={time}\n");
        text += &format!("#SBATCH --chdir={}\n", dir.display());
        text += &format!("#SBATCH --output={}/%x_%A_%a.log\n", logs.display());
        if let Some(p) = &r.partition {
            text += &format!("#SBATCH --partition={p}\n");
        }
        if let Some(a) = &r.account {
            text += &format!("#SBATCH --account={a}\n");
        }
        text += "set -euo pipefail\nexport RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n";
        text +=
            &format!("exec {} run {} --unit \"$SLURM_ARRAY_TASK_ID\"\n", exe.display(), scene_path.display());
        let script = beside(&scene_path, &format!(".stage{stage}.sbatch"));
        crate::output::write_text(&script, &text)?;
        stages.push(Stage { script, units: indices });
    }
    Ok(Submission {
        scene: scene_path.clone(),
        scene_hash: hash_file(&scene_path)?,
        units: units.len(),
        stages,
        jobs: Vec::new(),
    })
}

fn sbatch(args: &[String], script: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .arg(script)
        .output()
        .context("running sbatch (is Slurm installed and this a submit host?)")?;
    if !out.status.success() {
        bail!("sbatch {} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr).trim());
    }
    // "--parsable" prints "jobid" or "jobid;cluster".
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(text.trim().split(';').next().unwrap_or_default().to_string())
}

/// Submits the stages of `s` restricted to `only` (all units when None):
/// stage 2 after stage 1 has succeeded. Returns the job ids.
pub fn submit(s: &Submission, only: Option<&[usize]>) -> Result<Vec<String>> {
    let mut jobs = Vec::new();
    let mut previous: Option<String> = None;
    for stage in &s.stages {
        let units: Vec<usize> =
            stage.units.iter().copied().filter(|u| only.is_none_or(|o| o.contains(u))).collect();
        if units.is_empty() {
            continue;
        }
        let mut args = vec![format!("--array={}", array_list(&units))];
        if let Some(p) = &previous {
            args.push(format!("--dependency=afterok:{p}"));
        }
        let id = sbatch(&args, &stage.script)?;
        previous = Some(id.clone());
        jobs.push(id);
    }
    Ok(jobs)
}

pub fn write_submission(s: &Submission) -> Result<PathBuf> {
    let path = beside(&s.scene, ".farm.json");
    crate::output::write_text(&path, &serde_json::to_string_pretty(s)?)?;
    Ok(path)
}

/// The recorded submission of `scene_path`, checked against the scene as it is now.
pub fn read_submission(scene_path: &Path) -> Result<Option<Submission>> {
    let path = beside(scene_path, ".farm.json");
    if !path.exists() {
        return Ok(None);
    }
    let s: Submission = serde_json::from_str(&std::fs::read_to_string(&path)?)
        .with_context(|| format!("{}: not a cumulus farm submission", path.display()))?;
    let now = hash_file(scene_path)?;
    if now != s.scene_hash {
        bail!(
            "{}: the scene changed since it was submitted (hash {now}, was {}); its units' outputs are of the old scene: submit it again (cumulus farm slurm --submit)",
            scene_path.display(),
            s.scene_hash
        );
    }
    Ok(Some(s))
}

/// What is wrong with one output file, if anything.
fn check_file(path: &Path) -> Option<String> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(_) => return Some("missing".into()),
    };
    if meta.len() == 0 {
        return Some("empty".into());
    }
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    match ext {
        "vdb" => match crate::vdb::inspect(path, true) {
            Err(e) => Some(format!("not readable: {e:#}")),
            Ok(info) => info.grids.iter().find_map(|g| match g.stats {
                Some(s) if s.nonfinite > 0 => {
                    Some(format!("grid '{}' has {} non-finite values", g.name, s.nonfinite))
                }
                Some(s) if !(s.min.is_finite() && s.max.is_finite()) && g.active_voxels > 0 => {
                    Some(format!("grid '{}' is not finite", g.name))
                }
                _ => None,
            }),
        },
        "png" | "exr" => image::open(path).err().map(|e| format!("not a readable image: {e}")),
        "json" => std::fs::read(path)
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).err())
            .map(|e| format!("not JSON: {e}")),
        "glb" | "gltf" => gltf::Gltf::open(path).err().map(|e| format!("not glTF: {e}")),
        _ => None,
    }
}

/// One unit's state after gathering.
#[derive(Clone, Debug, Serialize)]
pub struct UnitCheck {
    pub index: usize,
    pub label: String,
    /// "file: what is wrong", for each output that is not fine.
    pub problems: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ManifestFile {
    pub path: PathBuf,
    pub unit: usize,
    #[serde(flatten)]
    pub kind: crate::units::Kind,
    pub seed: Option<u64>,
    pub parameters: std::collections::BTreeMap<String, serde_json::Value>,
    pub bytes: u64,
    pub fnv1a64: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct Manifest {
    pub scene: PathBuf,
    pub scene_hash: String,
    pub units: usize,
    pub files: Vec<ManifestFile>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Gathered {
    pub units: usize,
    /// The units whose outputs are missing or damaged.
    pub incomplete: Vec<UnitCheck>,
    /// Written when every unit is complete.
    pub manifest: Option<PathBuf>,
    pub report: Option<PathBuf>,
    pub contact_sheet: Option<PathBuf>,
}

/// Checks every unit's outputs; when all are fine, writes the manifest,
/// the combined report and the contact sheet beside the scene.
pub fn gather(scene_path: &Path, scene: &Scene, units: &[Unit]) -> Result<Gathered> {
    let base = scene_path.parent().map(Path::to_path_buf).unwrap_or_default();
    let incomplete: Vec<UnitCheck> = units
        .iter()
        .map(|u| UnitCheck {
            index: u.index,
            label: u.label(),
            problems: u
                .outputs
                .iter()
                .filter_map(|p| check_file(p).map(|why| format!("{}: {why}", p.display())))
                .collect(),
        })
        .filter(|c| !c.problems.is_empty())
        .collect();
    let mut g =
        Gathered { units: units.len(), incomplete, manifest: None, report: None, contact_sheet: None };
    if !g.incomplete.is_empty() {
        return Ok(g);
    }
    let mut files = Vec::new();
    for u in units {
        for p in &u.outputs {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            files.push(ManifestFile {
                path: p.strip_prefix(&base).unwrap_or(p).to_path_buf(),
                unit: u.index,
                kind: u.kind.clone(),
                seed: u.seed,
                parameters: u.parameters.clone(),
                bytes: bytes.len() as u64,
                fnv1a64: fnv1a(&bytes),
            });
        }
    }
    let manifest = Manifest {
        scene: scene_path.to_path_buf(),
        scene_hash: hash_file(scene_path)?,
        units: units.len(),
        files,
    };
    let path = beside(scene_path, ".manifest.json");
    crate::output::write_text(&path, &serde_json::to_string_pretty(&manifest)?)?;
    g.manifest = Some(path);
    // The units' own reports, side by side.
    let reports: Vec<serde_json::Value> = units
        .iter()
        .flat_map(|u| u.outputs.iter().filter(|p| is_report(scene, p)))
        .map(|p| Ok(serde_json::from_slice(&std::fs::read(p)?)?))
        .collect::<Result<_>>()?;
    if !reports.is_empty() {
        let path = beside(scene_path, ".report.json");
        crate::output::write_text(
            &path,
            &serde_json::to_string_pretty(&serde_json::json!({ "units": reports }))?,
        )?;
        g.report = Some(path);
    }
    let previews: Vec<&PathBuf> = units
        .iter()
        .filter_map(|u| u.outputs.iter().find(|p| p.extension().is_some_and(|e| e == "png")))
        .collect();
    if previews.len() > 1 {
        let path = beside(scene_path, "_contact.png");
        contact_sheet(&previews, &path)?;
        g.contact_sheet = Some(path);
    }
    Ok(g)
}

/// Whether `p` is a unit's report file (the scene's `[output.report]`, named for the unit).
fn is_report(scene: &Scene, p: &Path) -> bool {
    let Some(r) = &scene.output.report else { return false };
    let stem = r.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    p.extension().is_some_and(|e| e == "json")
        && p.file_stem().is_some_and(|s| s.to_string_lossy().starts_with(&stem))
}

/// Every preview as a thumbnail, in unit order, on one sheet.
fn contact_sheet(previews: &[&PathBuf], path: &Path) -> Result<()> {
    const THUMB: u32 = 192;
    let images: Vec<image::RgbImage> = previews
        .iter()
        .map(|p| {
            let img = image::open(p).with_context(|| format!("reading {}", p.display()))?.to_rgb8();
            let h = (img.height() as f64 * THUMB as f64 / img.width().max(1) as f64).round().max(1.0) as u32;
            Ok(image::imageops::resize(&img, THUMB, h, image::imageops::FilterType::Triangle))
        })
        .collect::<Result<_>>()?;
    let columns = (images.len() as f64).sqrt().ceil() as u32;
    let rows = (images.len() as u32).div_ceil(columns);
    let cell_h = images.iter().map(|i| i.height()).max().unwrap_or(1);
    let mut sheet =
        image::RgbImage::from_pixel(columns * (THUMB + 4), rows * (cell_h + 4), image::Rgb([255, 255, 255]));
    for (n, img) in images.iter().enumerate() {
        let (c, r) = (n as u32 % columns, n as u32 / columns);
        image::imageops::overlay(
            &mut sheet,
            img,
            (c * (THUMB + 4) + 2) as i64,
            (r * (cell_h + 4) + 2) as i64,
        );
    }
    crate::output::write_atomically(path, |tmp| {
        sheet.save_with_format(tmp, image::ImageFormat::Png).context("encoding PNG")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_lists_join_runs_of_units() {
        assert_eq!(array_list(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_list(&[1, 3, 4, 5, 9]), "1,3-5,9");
        assert_eq!(array_list(&[7]), "7");
    }

    #[test]
    fn time_limits_are_in_slurms_format() {
        assert_eq!(slurm_time(600.0), "0-00:10:00");
        assert_eq!(slurm_time(90061.2), "1-01:01:02");
    }

    #[test]
    fn the_content_hash_is_fnv1a() {
        // FNV-1a 64 of "a", from its specification's test vectors.
        assert_eq!(fnv1a(b"a"), "af63dc4c8601ec8c");
        assert_eq!(fnv1a(b""), "cbf29ce484222325");
    }
}
