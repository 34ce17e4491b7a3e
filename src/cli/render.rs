//! `cumulus render`: previews of lit `.vdb` files (or saved spectra) with
//! the scene's camera and render settings, adjusted by the options.

use std::path::PathBuf;

use anyhow::{anyhow, bail, Result};

use super::{load_scene, print_json};

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Lit .vdb files (density + sh_* grids; a bare density is lit first) or .cuspec spectra; one cloud each
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output image: .png (tone-mapped) or .exr (linear); numbered when --frames > 1
    #[arg(short, long, default_value = "preview.png")]
    output: PathBuf,
    /// Scene whose [camera], [render] and (for bare densities) [lighting] to use (the default scene's without)
    #[arg(long)]
    scene: Option<PathBuf>,
    /// View direction X,Y,Z (the camera looks along it)
    #[arg(long, value_delimiter = ',', value_name = "X,Y,Z", allow_hyphen_values = true)]
    direction: Option<Vec<f64>>,
    /// Image size WIDTHxHEIGHT
    #[arg(long, value_name = "WxH")]
    size: Option<String>,
    /// Width of the view in world units (0 frames the clouds)
    #[arg(long)]
    view_width: Option<f64>,
    #[arg(long, value_enum)]
    interpolation: Option<crate::scene::Interpolation>,
    /// Zero padding of the spectra: 1 or 2
    #[arg(long)]
    padding: Option<usize>,
    /// Divide the volumes by the interpolation kernel's roll-off first
    #[arg(long)]
    premultiply: bool,
    /// Depth cue: psi (the paper's), linear (Totsuka & Levoy) or none
    #[arg(long, value_enum)]
    depth: Option<crate::scene::DepthCue>,
    /// Multiply radiance by this before tone mapping (PNG)
    #[arg(long)]
    exposure: Option<f64>,
    /// Frames of an orbit about the vertical axis (numbered files)
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Also ray-march the first frame (exact transmittance), write it as NAME_reference.EXT and report the difference
    #[arg(long)]
    reference: bool,
    /// Save the spectra to this .cuspec file, to render again without rebuilding them
    #[arg(long)]
    save_spectra: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut scene = load_scene(&a.scene)?;
    if let Some(v) = &a.direction {
        let [x, y, z] = v[..] else { bail!("--direction takes three numbers X,Y,Z, got {}", v.len()) };
        scene.camera.direction = [x, y, z];
    }
    if let Some(s) = &a.size {
        let parsed = s.split_once('x').and_then(|(w, h)| Some([w.parse().ok()?, h.parse().ok()?]));
        scene.camera.image =
            parsed.ok_or_else(|| anyhow!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 512x256"))?;
    }
    if let Some(w) = a.view_width {
        scene.camera.width = w;
    }
    let r = &mut scene.render;
    if let Some(i) = a.interpolation {
        r.interpolation = i;
    }
    if let Some(p) = a.padding {
        r.padding = p;
    }
    if a.premultiply {
        r.premultiply = true;
    }
    if let Some(d) = a.depth {
        r.depth = d;
    }
    if let Some(e) = a.exposure {
        r.exposure = e;
    }
    scene.validate_values().map_err(|e| anyhow!("{e:#}").context("command-line render options"))?;
    let request = crate::render::command::RenderRequest {
        inputs: a.inputs,
        output: a.output,
        frames: a.frames,
        save_spectra: a.save_spectra,
        reference: a.reference,
    };
    let report = crate::render::command::render_files(&scene, &request)?;
    if a.json {
        print_json(&report)?;
    } else {
        print!("{}", report.to_text());
        for p in &report.outputs {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}
