//! `rig-sim dataset`: training shards for the network (format `rig-sim-dataset/1`, see
//! `model/CONTRACT.md` and this crate's README).
//!
//! # Layout
//! - [`lights`]: light layouts (hemisphere, DiLiGenT-like grid, ring) and intensity spread.
//! - [`sample`]: one sample: random scene, crop, lights and sensor, rendered.
//! - [`npy`]: the streaming `.npy` writer.
//!
//! Sample `i` depends only on the seed and `i` (its random stream is derived from both), so
//! the output is the same for any number of threads and any shard size.

pub mod lights;
pub mod npy;
pub mod sample;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use npy::{Dtype, NpyWriter};

/// The format written.
pub const FORMAT: &str = "rig-sim-dataset/1";

/// Everything that shapes a dataset (recorded in `dataset.json`).
#[derive(Clone, Debug, Serialize)]
pub struct DatasetConfig {
    /// Number of samples.
    pub samples: usize,
    /// Images per sample (Q).
    pub images: usize,
    /// Crop size in pixels (S).
    pub size: usize,
    /// Seed of everything.
    pub seed: u64,
    /// Most samples per shard.
    pub shard_size: usize,
    /// Light layout.
    pub lights: lights::Layout,
    /// Largest polar angle of hemisphere lights, degrees.
    pub max_polar_deg: f32,
    /// LED-to-LED brightness spread (0.3: +-30 %).
    pub intensity_spread: f32,
    /// Colour deviation of the light (0.1: +-10 % per channel).
    pub tint: f32,
    /// Cast shadows.
    pub shadows: bool,
    /// Random sensors with noise (off: the ideal 16-bit sensor).
    pub noise: bool,
    /// Largest ambient level as a fraction of the light level (0: none).
    pub ambient: f32,
    /// Least fraction of a crop inside the mask.
    pub min_mask: f32,
    /// Weights of the material classes: dark, metal, plastic, ceramic, matte.
    pub material_weights: [f32; 5],
    /// Most nodes per side of a shadow grid (coarser shadows on large virtual images).
    pub max_grid: usize,
}

impl Default for DatasetConfig {
    fn default() -> DatasetConfig {
        DatasetConfig {
            samples: 1000,
            images: 32,
            size: 32,
            seed: 1,
            shard_size: 1000,
            lights: lights::Layout::Hemisphere,
            max_polar_deg: 70.0,
            intensity_spread: 0.3,
            tint: 0.1,
            shadows: true,
            noise: true,
            ambient: 0.0,
            min_mask: 0.3,
            material_weights: [0.25, 0.30, 0.20, 0.10, 0.15],
            max_grid: 96,
        }
    }
}

/// What can stop a dataset from being written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The folder already holds a dataset (pass `force` to overwrite it).
    #[error("{0} already holds a dataset (dataset.json); choose another folder or pass --force")]
    Exists(PathBuf),
    /// A setting is out of range.
    #[error("bad setting: {0}")]
    Config(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl DatasetConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |m: &str| Err(DatasetError::Config(m.to_string()));
        if self.samples == 0 || self.images == 0 || self.size < 4 {
            return bad("samples and images must be positive and the size at least 4");
        }
        if self.shard_size == 0 || self.shard_size > 1000 {
            return bad("the shard size must be 1..=1000");
        }
        if !(5.0..=89.0).contains(&self.max_polar_deg) {
            return bad("--max-polar must lie in 5..=89 degrees");
        }
        if !(0.0..0.95).contains(&self.intensity_spread) || !(0.0..0.9).contains(&self.tint) {
            return bad("--intensity-spread must lie in 0..0.95 and --tint in 0..0.9");
        }
        if !(0.0..=1.0).contains(&self.min_mask) || self.ambient < 0.0 {
            return bad("--min-mask must lie in 0..=1 and --ambient be >= 0");
        }
        if self.material_weights.iter().any(|w| *w < 0.0)
            || self.material_weights.iter().sum::<f32>() <= 0.0
        {
            return bad("material weights must be >= 0 and not all zero");
        }
        Ok(())
    }
}

#[derive(Serialize)]
struct ShardEntry {
    path: String,
    samples: usize,
}

#[derive(Serialize)]
struct DatasetJson<'a> {
    format: &'static str,
    samples: usize,
    images: usize,
    size: usize,
    seed: u64,
    shards: Vec<ShardEntry>,
    files: [&'static str; 6],
    generator: String,
    arguments: &'a DatasetConfig,
}

/// Progress after each chunk: samples done, samples in all, seconds since the start.
pub type Progress<'a> = &'a (dyn Fn(usize, usize, f64) + Sync);

/// Samples rendered in parallel before they are appended to the shard's files.
const CHUNK: usize = 64;

/// Writes one shard of samples `start..start + n` into `dir`.
fn write_shard(
    cfg: &DatasetConfig,
    dir: &Path,
    start: usize,
    n: usize,
    done: &mut usize,
    t0: Instant,
    progress: Progress,
) -> Result<(), DatasetError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let (q, s) = (cfg.images, cfg.size);
    let open = |name: &str, dtype, shape: &[usize]| {
        let p = dir.join(name);
        NpyWriter::create(&p, dtype, shape).map_err(|e| DatasetError::Io { path: p, source: e })
    };
    let mut images = open("images.npy", Dtype::F16, &[n, q, 3, s, s])?;
    let mut intensities = open("intensities.npy", Dtype::F32, &[n, q, 3])?;
    let mut lights = open("lights.npy", Dtype::F32, &[n, q, 3])?;
    let mut normals = open("normals.npy", Dtype::F32, &[n, 3, s, s])?;
    let mut mask = open("mask.npy", Dtype::U8, &[n, s, s])?;
    let mut metas = Vec::with_capacity(n);
    let w = |e| DatasetError::Io {
        path: dir.to_path_buf(),
        source: e,
    };
    let mut i = start;
    while i < start + n {
        let end = (i + CHUNK).min(start + n);
        let samples: Vec<sample::Sample> = (i..end)
            .into_par_iter()
            .map(|k| sample::make(cfg, k as u64))
            .collect();
        for smp in samples {
            images.f16(&smp.images).map_err(w)?;
            intensities.f32(&smp.intensities).map_err(w)?;
            lights.f32(&smp.lights).map_err(w)?;
            normals.f32(&smp.normals).map_err(w)?;
            mask.u8(&smp.mask).map_err(w)?;
            metas.push(smp.meta);
        }
        *done += end - i;
        progress(*done, cfg.samples, t0.elapsed().as_secs_f64());
        i = end;
    }
    for f in [images, intensities, lights, normals] {
        f.finish().map_err(w)?;
    }
    mask.finish().map_err(w)?;
    let p = dir.join("samples.json");
    let json = serde_json::to_vec_pretty(&metas).expect("serialisable");
    fs::write(&p, json).map_err(io(&p))?;
    Ok(())
}

/// Writes the dataset into `out` (created if missing). Refuses a folder that already holds a
/// `dataset.json` unless `force`. `dataset.json` is written last, so its presence marks a
/// complete dataset. Runs on rayon's current thread pool.
pub fn generate(
    cfg: &DatasetConfig,
    out: &Path,
    force: bool,
    progress: Progress,
) -> Result<(), DatasetError> {
    cfg.validate()?;
    let index = out.join("dataset.json");
    if index.exists() && !force {
        return Err(DatasetError::Exists(out.to_path_buf()));
    }
    fs::create_dir_all(out).map_err(io(out))?;
    if index.exists() {
        fs::remove_file(&index).map_err(io(&index))?;
    }
    let t0 = Instant::now();
    let mut shards = Vec::new();
    let mut done = 0;
    for (k, start) in (0..cfg.samples).step_by(cfg.shard_size).enumerate() {
        let n = cfg.shard_size.min(cfg.samples - start);
        let name = format!("shard-{k:05}");
        write_shard(cfg, &out.join(&name), start, n, &mut done, t0, progress)?;
        shards.push(ShardEntry {
            path: name,
            samples: n,
        });
    }
    let json = DatasetJson {
        format: FORMAT,
        samples: cfg.samples,
        images: cfg.images,
        size: cfg.size,
        seed: cfg.seed,
        shards,
        files: [
            "images.npy",
            "intensities.npy",
            "lights.npy",
            "normals.npy",
            "mask.npy",
            "samples.json",
        ],
        generator: format!("rig-sim {}", env!("CARGO_PKG_VERSION")),
        arguments: cfg,
    };
    fs::write(
        &index,
        serde_json::to_vec_pretty(&json).expect("serialisable"),
    )
    .map_err(io(&index))?;
    Ok(())
}
