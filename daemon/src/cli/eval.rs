//! `rigd eval PRED_DIR --gt FILE`: DiLiGenT's figures for a normal map against ground truth.
//!
//! # Output
//! Prints, one per line, `pixels`, `mean_deg` (the mean over mask pixels of each pixel's
//! angular error, DiLiGenT's figure), `median_deg`, `under_10` and `under_20` (fractions of
//! pixels), and writes an error-map PNG (0 to `--max-deg` along a blue-to-red ramp, black
//! outside the mask). The mask is `--mask`, else `mask.png` in PRED_DIR, else `mask.png`
//! beside the ground truth, else wherever the ground truth is non-zero.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use ndarray::Array2;
use rig_diligent::folder::names;
use rig_diligent::{ErrorStats, angular_error_map, npy, png};

/// Arguments of `rigd eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Folder with `normal.npy` (or the `.npy` file itself).
    pub pred_dir: PathBuf,
    /// Ground-truth normals, float32 H x W x 3 `.npy` (e.g. `Normal_gt.npy`).
    #[arg(long)]
    pub gt: PathBuf,
    /// Mask PNG to evaluate over (see above for the default).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// Error-map PNG to write; default: `error.png` beside the prediction.
    #[arg(long)]
    pub error_png: Option<PathBuf>,
    /// Error at the top of the colour ramp, degrees.
    #[arg(long, default_value_t = 45.0)]
    pub max_deg: f32,
}

/// Runs `rigd eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (stats, map) = evaluate(&args)?;
    println!("pixels: {}", stats.pixels);
    println!("mean_deg: {:.4}", stats.mean_deg);
    println!("median_deg: {:.4}", stats.median_deg);
    println!("under_10: {:.4}", stats.under_10);
    println!("under_20: {:.4}", stats.under_20);
    println!("error_png: {}", map.display());
    Ok(())
}

/// Compares and writes the error map; the library half of [`run`].
pub fn evaluate(args: &Args) -> anyhow::Result<(ErrorStats, PathBuf)> {
    let (pred_path, folder) = if args.pred_dir.is_dir() {
        (args.pred_dir.join("normal.npy"), args.pred_dir.clone())
    } else {
        let parent = args
            .pred_dir
            .parent()
            .unwrap_or(Path::new("."))
            .to_path_buf();
        (args.pred_dir.clone(), parent)
    };
    let pred = npy::read_normals(&pred_path)?;
    let gt = npy::read_normals(&args.gt)?;
    if pred.dim() != gt.dim() {
        bail!(
            "{} is {:?} but {} is {:?}",
            pred_path.display(),
            pred.shape(),
            args.gt.display(),
            gt.shape()
        );
    }
    let mask = find_mask(args, &folder, &gt)?;
    if mask.dim() != (gt.dim().0, gt.dim().1) {
        bail!(
            "the mask is {:?}, the normal maps {:?}",
            mask.shape(),
            gt.shape()
        );
    }
    let errors = angular_error_map(&pred, &gt, &mask)?;
    let stats = ErrorStats::from_map(&errors, &mask).context("evaluating")?;
    let map = args
        .error_png
        .clone()
        .unwrap_or_else(|| folder.join("error.png"));
    png::write_error_png(&map, &errors, &mask, args.max_deg)?;
    Ok((stats, map))
}

fn find_mask(
    args: &Args,
    folder: &Path,
    gt: &ndarray::Array3<f32>,
) -> anyhow::Result<Array2<bool>> {
    if let Some(m) = &args.mask {
        return Ok(png::read_mask(m)?);
    }
    let beside_gt = args.gt.parent().map(|p| p.join(names::MASK));
    for candidate in std::iter::once(folder.join(names::MASK)).chain(beside_gt) {
        if candidate.is_file() {
            return Ok(png::read_mask(&candidate)?);
        }
    }
    let (h, w, _) = gt.dim();
    Ok(Array2::from_shape_fn((h, w), |(y, x)| {
        (0..3).any(|c| gt[[y, x, c]] != 0.0)
    }))
}
