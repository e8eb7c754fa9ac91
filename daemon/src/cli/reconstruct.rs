//! `rigd reconstruct DIR`: normals and depth from a DiLiGenT-layout folder.
//!
//! # Output
//! In `--out` (default: DIR itself):
//! - `normal.npy` (float32 H x W x 3, x right, y up, z toward the camera, zero outside the
//!   mask) and `normal.png` (RGB = (n + 1) / 2);
//! - unless `--no-depth`: `depth.npy` (float32 H x W, depth along the camera axis: mm with
//!   a rig model, else pixels; zero outside the mask) and `mesh.ply` (binary PLY, vertex
//!   normals, faces inside the mask only);
//! - `reconstruction.json`: the lighting used and the near-field rounds (normal change and
//!   mean depth per round).
//! - with `--inspect`: the inspection files (`rig_solve::inspect::files::FILES`: albedo,
//!   gradient, curvature, relief, defect score and list, with their PNG views).
//!
//! Without `--rti` and `--inspect` only the mask's bounding box (grown by
//! [`WINDOW_MARGIN`]) of each frame is kept once decoded, so a small object in a large frame
//! costs memory for the object alone; the outputs are full-frame all the same.
//!
//! When `--out` is another folder, `mask.png` is copied there too so that `rigd eval` finds
//! it. When DIR has `Normal_gt.npy` the mean angular error is printed, and with
//! `depth_gt.npy` the depth's RMS error, whole and with the mean offset taken out (the
//! shape's error: the distance is what shading fixes least well).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use rig_diligent::folder::{names, read_ground_truth};
use rig_diligent::{ErrorStats, NormalMap, Window, npy, png};

use crate::infer::{Encoding, Fallback, RemoteCnn, RemoteConfig};
use rig_solve::nearfield::{self, Lighting};
use rig_solve::{self as solve, CnnExecutor, CnnOptions, LightSelection, Mesh, SolverKind};

/// Arguments of `rigd reconstruct`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A DiLiGenT-layout folder: filenames.txt, light_directions.txt,
    /// light_intensities.txt, mask.png, 16-bit PNG frames (dark.png optional).
    pub dir: PathBuf,
    /// Solver: cnn (MT-PS-CNN, the default), ls (least squares) or robust.
    #[arg(long, default_value_t = SolverKind::Cnn)]
    pub solver: SolverKind,
    /// Lights to use: all, a count N (N spread evenly over the directions), or a 1-based
    /// list like 1,5,9-12.
    #[arg(long, default_value_t = LightSelection::All)]
    pub lights: LightSelection,
    /// ONNX model (its card `.json` beside it) instead of the one built in.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output folder (created if missing); default: DIR.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Threads for the network; default: every core.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Tile side in pixels for the network; default: from the memory the images need.
    #[arg(long)]
    pub tile: Option<usize>,
    /// What runs the network in this process: `auto` (the native executor for the MT-PS-CNN
    /// family, tract for any other graph), `native`, or `tract` (the reference).
    #[arg(long, default_value = "auto", value_parser = parse_executor)]
    pub executor: CnnExecutor,
    /// Run the network on interleaved subsets of about this many images and average the
    /// normals, when there are more lights than that; default: the most images the model
    /// was trained on (its card); 0: one pass over all.
    #[arg(long)]
    pub subset: Option<usize>,
    /// Average the network's normals over the eight flips and transpositions of the image
    /// (lights and normals turned to match): eight passes per subset, eight times the time.
    #[arg(long)]
    pub flips: bool,
    /// Lighting model: auto (near LEDs when DIR has rig_model.json, else distant), distant
    /// (the light files' directions and intensities) or near (the rig model, per pixel).
    #[arg(long, default_value_t = Lighting::Auto)]
    pub lighting: Lighting,
    /// Rounds of the near-field alternation at most.
    #[arg(long, default_value_t = 8)]
    pub max_rounds: usize,
    /// Start the near-field alternation from this depth (H x W float32 `.npy`, millimetres
    /// along the camera axis, the frame's size: an earlier pass's `depth.npy`, another
    /// sensor's, or a render's `depth_gt.npy`) instead of the working-distance plane. With
    /// `--max-rounds 1` the normals are those of the lighting at exactly that depth.
    #[arg(long, value_name = "NPY", conflicts_with = "remote")]
    pub depth_from: Option<PathBuf>,
    /// Normals only: no depth.npy or mesh.ply.
    #[arg(long, conflicts_with = "inspect")]
    pub no_depth: bool,
    /// Also write the inspection outputs: albedo, gradient, curvature, detrended height
    /// (relief) and the defect map and list (defects.json).
    #[arg(long)]
    pub inspect: bool,
    /// Defect threshold, in robust spreads of the relief [default: 5].
    #[arg(long, requires = "inspect")]
    pub defect_threshold: Option<f32>,
    /// The least |relief| of a defect pixel, in the depth's unit (mm with a rig model)
    /// [default: 0].
    #[arg(long, requires = "inspect")]
    pub min_defect_height: Option<f32>,
    /// The smallest defect, pixels [default: 4].
    #[arg(long, requires = "inspect")]
    pub min_defect_area: Option<usize>,
    /// The low-pass the relief removes, pixels [default: 6].
    #[arg(long, requires = "inspect")]
    pub detrend_px: Option<f32>,
    /// Run the network on this inference server (Open Inference Protocol, REST):
    /// `http://host:8000` or `https://...`; the bearer token, if any, from RIGD_REMOTE_TOKEN.
    #[arg(long, value_name = "URL")]
    pub remote: Option<String>,
    /// The model's name on the server [default: mtpscnn].
    #[arg(long, requires = "remote")]
    pub remote_model: Option<String>,
    /// The model's version on the server [default: the server's choice].
    #[arg(long, requires = "remote")]
    pub remote_version: Option<String>,
    /// Longest one request may take, like 30s or 2m [default: 30s].
    #[arg(long, requires = "remote", value_parser = humantime::parse_duration)]
    pub remote_timeout: Option<std::time::Duration>,
    /// A file holding the server's bearer token.
    #[arg(long, requires = "remote")]
    pub remote_token_file: Option<PathBuf>,
    /// A PEM file of the certificate authority to trust for https.
    #[arg(long, requires = "remote")]
    pub remote_ca: Option<PathBuf>,
    /// Tensor encoding: binary (the binary tensor extension) or json [default: binary].
    #[arg(long, requires = "remote", value_parser = parse_encoding)]
    pub remote_encoding: Option<Encoding>,
    /// When the server fails: none (an error), local, ls or robust [default: none].
    #[arg(long, requires = "remote", default_value = "none")]
    pub remote_fallback: Fallback,
    /// Smoothing of the gradient before the curvature, pixels [default: 1.5].
    #[arg(long, requires = "inspect")]
    pub curvature_px: Option<f32>,
    /// The same in millimetres on the part (with a rig model; wins over --curvature-px).
    #[arg(long, requires = "inspect")]
    pub curvature_mm: Option<f32>,
    /// Pixels nearer the outline than this are not scored for defects [default: 12].
    #[arg(long, requires = "inspect")]
    pub rim_px: Option<f32>,
    /// Also write a relightable image (RTI) in Relight's web layout into this folder:
    /// info.json, plane_{j}.jpg, lights.lp and an OpenLIME index.html.
    #[arg(long, value_name = "DIR")]
    pub rti: Option<PathBuf>,
    /// The RTI's basis: hsh (hemispherical harmonics, 9 terms), hsh2 (4) or ptm (6).
    #[arg(long, requires = "rti", default_value = "hsh")]
    pub rti_basis: rig_solve::rti::Basis,
}

fn parse_encoding(s: &str) -> Result<Encoding, String> {
    match s {
        "binary" => Ok(Encoding::Binary),
        "json" => Ok(Encoding::Json),
        _ => Err(format!("{s:?}: binary or json")),
    }
}

impl Args {
    /// The `[remote]` table the `--remote*` flags give, when `--remote` is set.
    pub fn remote_config(&self) -> Option<RemoteConfig> {
        let url = self.remote.clone()?;
        Some(RemoteConfig {
            model: self.remote_model.clone(),
            version: self.remote_version.clone(),
            timeout: self.remote_timeout,
            token: std::env::var("RIGD_REMOTE_TOKEN").ok(),
            token_file: self.remote_token_file.clone(),
            ca: self.remote_ca.clone(),
            encoding: self.remote_encoding,
            fallback: Some(self.remote_fallback),
            ..RemoteConfig::new(url)
        })
    }

    /// The inspection options the flags give, over the defaults.
    pub fn inspect_options(&self) -> rig_solve::inspect::Options {
        let mut o = rig_solve::inspect::Options::default();
        o.threshold = self.defect_threshold.unwrap_or(o.threshold);
        o.min_height = self.min_defect_height.unwrap_or(o.min_height);
        o.min_area_px = self.min_defect_area.unwrap_or(o.min_area_px);
        o.detrend_sigma_px = self.detrend_px.unwrap_or(o.detrend_sigma_px);
        o.curvature_sigma_px = self.curvature_px.unwrap_or(o.curvature_sigma_px);
        o.curvature_sigma_mm = self.curvature_mm.or(o.curvature_sigma_mm);
        o.rim_px = self.rim_px.unwrap_or(o.rim_px);
        o
    }
}

/// What `rigd reconstruct` did.
#[derive(Debug, Clone)]
pub struct Report {
    /// The solver that ran (`cnn`, `ls`, `robust`; `ls` also when `cnn` fell back).
    pub solver: SolverKind,
    /// Where the normals were computed (`local`, `remote: ...`, `local fallback: ...`).
    pub inference: String,
    /// Lights used.
    pub lights: usize,
    /// Seconds spent solving (not reading or writing).
    pub solve_s: f64,
    /// The normal map written.
    pub normal_npy: PathBuf,
    /// Its PNG view.
    pub normal_png: PathBuf,
    /// Error against `Normal_gt.npy` when DIR has one.
    pub error: Option<ErrorStats>,
    /// The lighting used and the near-field rounds.
    pub lighting: nearfield::Report,
    /// Depth against `depth_gt.npy` (millimetres) when DIR has one and depth was integrated
    /// with a rig model.
    pub depth_error: Option<rig_diligent::metrics::DepthError>,
    /// With `--inspect`: what the inspection found.
    pub inspection: Option<rig_solve::inspect::Summary>,
    /// With `--rti`: the folder and the fit's mean absolute residual on the frames it was
    /// fitted to (display units, 0..1 the 8-bit range).
    pub rti: Option<(PathBuf, f64)>,
}

/// Runs `rigd reconstruct`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let r = reconstruct(&args)?;
    println!(
        "{}: {} lights, {:.2} s -> {}",
        r.solver,
        r.lights,
        r.solve_s,
        r.normal_npy.display()
    );
    if r.inference != "local" {
        println!("inference: {}", r.inference);
    }
    if r.lighting.lighting == "near" {
        let last = r.lighting.rounds.last();
        println!(
            "near lighting: {} rounds{}, last change {:.3} deg, mean depth {:.2} mm",
            r.lighting.rounds.len(),
            if r.lighting.converged {
                ""
            } else {
                " (not converged)"
            },
            last.map_or(0.0, |l| l.change_deg),
            last.map_or(0.0, |l| l.mean_depth_mm),
        );
    }
    if let Some(e) = r.error {
        println!(
            "against {}: mean {:.2} deg, median {:.2} deg",
            names::NORMAL_GT,
            e.mean_deg,
            e.median_deg
        );
    }
    if let Some(d) = r.depth_error {
        println!(
            "against depth_gt.npy: rms {:.3} mm; shape {:.3} mm ({:.1} % of its {:.2} mm) once \
             the mean offset {:+.3} mm is taken out",
            d.rms,
            d.shape_rms,
            100.0 * d.shape_rms / d.extent.max(1e-9),
            d.extent,
            d.mean_offset
        );
    }
    if let Some(i) = &r.inspection {
        println!(
            "inspection: {} defects (relief spread {:.4} {}), files in {}",
            i.defect_count,
            i.relief_spread,
            i.length_unit,
            r.normal_npy.parent().unwrap_or(Path::new(".")).display()
        );
    }
    if let Some((dir, residual)) = &r.rti {
        println!(
            "rti: {} -> {} (mean residual on its frames {:.1} % of the 8-bit range)",
            args.rti_basis,
            dir.display(),
            100.0 * residual
        );
    }
    Ok(())
}

fn parse_executor(s: &str) -> Result<CnnExecutor, String> {
    CnnExecutor::parse(s).ok_or_else(|| format!("{s:?} is not auto, native or tract"))
}

/// Pixels kept around the mask's bounding box when a folder is read through a window: more
/// than any solver looks past the object (the CNN: its receptive radius, then rounding up to
/// a multiple of 8), so the window solves exactly as the whole frame.
pub const WINDOW_MARGIN: usize = 32;

/// Reads, solves and writes; the library half of [`run`].
pub fn reconstruct(args: &Args) -> anyhow::Result<Report> {
    // A small object in a large frame costs memory for its window alone; RTI and the
    // inspection maps cover the whole frame, so they read all of it.
    let (stack, window) = if args.rti.is_some() || args.inspect {
        let s = rig_diligent::read_folder(&args.dir);
        s.map(|s| {
            let w = Window::whole(s.height(), s.width());
            (s, w)
        })
    } else {
        rig_diligent::read_folder_window(&args.dir, WINDOW_MARGIN)
    }
    .with_context(|| format!("reading {}", args.dir.display()))?;
    let stack = args.lights.apply(&stack)?;
    let mut options = CnnOptions::default();
    if let Some(t) = args.threads {
        options.threads = t;
    }
    options.tile = args.tile;
    options.subset = args.subset;
    options.flips = args.flips;
    options.executor = args.executor;
    // The network on a server (with its fallback), or a solver in this process.
    enum Run {
        Remote(Box<RemoteCnn>),
        Local(std::sync::Arc<dyn solve::Solver>),
    }
    let run = match args.remote_config() {
        Some(r) if args.solver == SolverKind::Cnn => {
            r.check().map_err(|m| anyhow::anyhow!("--remote: {m}"))?;
            let local = solve::load_cnn(args.model.as_deref(), &options)?.ok_or_else(|| {
                anyhow::anyhow!(
                    "--remote needs the model's card: this build has no model, so give \
                     --model (the ONNX file the server serves, its card beside it)"
                )
            })?;
            Run::Remote(Box::new(RemoteCnn::new(
                std::sync::Arc::new(local),
                r.options()?,
                options.clone(),
                r.fallback(),
            )?))
        }
        Some(_) => anyhow::bail!("--remote runs the network: it needs --solver cnn"),
        None => Run::Local(solve::build(args.solver, args.model.as_deref(), &options)?),
    };
    let started = Instant::now();
    let inspect_options = args.inspect.then(|| args.inspect_options());
    if let Some(o) = &inspect_options {
        o.validate()?;
    }
    let near = nearfield::Options {
        lighting: args.lighting,
        max_iterations: args.max_rounds,
        depth: !args.no_depth,
        ..Default::default()
    };
    let start = match &args.depth_from {
        Some(p) => {
            let d = npy::read_map(p).with_context(|| format!("reading {}", p.display()))?;
            anyhow::ensure!(
                d.dim() == window.full,
                "{}: depth of {:?}, the frames are {:?}",
                p.display(),
                d.dim(),
                window.full
            );
            Some(window.cut2(&d))
        }
        None => None,
    };
    let (rec, computed) = match &run {
        Run::Remote(r) => r.reconstruct(&stack, &near, &|| false)?,
        Run::Local(s) => (
            nearfield::reconstruct_from(s.as_ref(), &stack, &near, start.as_ref(), &|| false)?,
            crate::infer::Computed {
                solver: s.kind(),
                inference: "local".into(),
            },
        ),
    };
    let solve_s = started.elapsed().as_secs_f64();
    let normals = &window.paste3(&rec.normals);
    let mask = window.paste2(&stack.mask);

    let out = args.out.clone().unwrap_or_else(|| args.dir.clone());
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (normal_npy, normal_png) = write_outputs(&out, normals, &mask)?;
    let mut depth_error = None;
    if let Some(depth) = &rec.depth {
        let mesh = Mesh::from_depth(depth, &rec.normals, &stack.mask, &rec.camera);
        let depth = &window.paste2(depth);
        npy::write_map(&out.join("depth.npy"), depth)?;
        let p = out.join("mesh.ply");
        std::fs::write(&p, mesh.to_ply()).with_context(|| format!("writing {}", p.display()))?;
        let gt = args.dir.join("depth_gt.npy");
        if gt.exists() && stack.rig.is_some() {
            let truth = npy::read_map(&gt)?;
            depth_error = Some(rig_diligent::metrics::DepthError::compare(
                depth, &truth, &mask,
            ));
        }
    }
    let inspection = match &inspect_options {
        Some(o) => {
            let i = rig_solve::inspect::inspect_reconstruction(&stack, &rec, o)?;
            i.write_to(&out, &stack.mask)?;
            Some(i.summary)
        }
        None => None,
    };
    let rti = match &args.rti {
        Some(dir) => {
            let fitted = rig_solve::rti::fit(&stack, args.rti_basis)?;
            fitted.write_to(dir, 95)?;
            Some((dir.clone(), rig_solve::rti::residual(&fitted, &stack)?))
        }
        None => None,
    };
    let p = out.join("reconstruction.json");
    std::fs::write(&p, serde_json::to_vec_pretty(&rec.report)?)
        .with_context(|| format!("writing {}", p.display()))?;
    if !same_folder(&out, &args.dir) {
        png::write_mask(&out.join(names::MASK), &mask)?;
    }
    let error = read_ground_truth(&args.dir)?
        .map(|gt| ErrorStats::compare(normals, &gt, &mask))
        .transpose()?;
    Ok(Report {
        solver: computed.solver,
        inference: computed.inference,
        lights: stack.len(),
        solve_s,
        normal_npy,
        normal_png,
        error,
        lighting: rec.report,
        depth_error,
        inspection,
        rti,
    })
}

/// Writes `normal.npy` and `normal.png` into `out`.
pub fn write_outputs(
    out: &Path,
    normals: &NormalMap,
    mask: &ndarray::Array2<bool>,
) -> anyhow::Result<(PathBuf, PathBuf)> {
    let npy_path = out.join("normal.npy");
    let png_path = out.join("normal.png");
    npy::write_normals(&npy_path, normals)?;
    png::write_normal_png(&png_path, normals, mask)?;
    Ok((npy_path, png_path))
}

fn same_folder(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}
